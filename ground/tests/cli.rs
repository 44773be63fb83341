//! `ground plan` as a user runs it: the binary, its output and its exit codes.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ground(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ground")).args(args).output().expect("the ground binary runs")
}

fn repo_file(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(relative)
}

fn scratch_file(name: &str, contents: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rendezvous-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn plan_json_reports_the_papers_coordination_variables() {
    let path = repo_file("scenarios/paper-two-uav.json");
    let output = ground(&["plan", path.to_str().unwrap(), "--json"]);
    assert!(output.status.success(), "stderr: {}", String::from_utf8_lossy(&output.stderr));
    let plan: Value = serde_json::from_slice(&output.stdout).expect("stdout is one JSON object");

    // θ_i = L(w_i)/v_pre from Table 1's waypoints, computed here.
    let uav1 = [[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0], [0.5, 1.0, 3.0], [0.0, 2.0, 3.0]];
    let uav2 = [[-1.0, 1.0, 0.0], [-1.0, 1.5, 1.0], [-0.5, 1.5, 2.0], [0.0, 1.5, 2.0], [0.0, 2.0, 3.0]];
    let theta = |w: &[[f64; 3]]| w.windows(2).map(|p| distance(&p[0], &p[1])).sum::<f64>() / 0.5;
    let expected = [theta(&uav1), theta(&uav2)];
    let theta_star = plan["theta_star_s"].as_f64().unwrap();
    assert!((theta_star - expected[0].max(expected[1])).abs() < 1e-9, "θ* = {theta_star}");

    let vehicles = plan["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 2);
    for (vehicle, expected_theta) in vehicles.iter().zip(expected) {
        assert!((vehicle["theta_s"].as_f64().unwrap() - expected_theta).abs() < 1e-9);
        let initial: f64 = vehicle["initial"]["segment_times_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_f64().unwrap())
            .sum();
        let coordinated: f64 = vehicle["coordinated"]["segment_times_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_f64().unwrap())
            .sum();
        assert!((initial - expected_theta).abs() < 1e-9);
        assert!((coordinated - theta_star).abs() < 1e-9);
        // Slowing down by α lowers the snap cost by α⁷.
        let alpha = theta_star / expected_theta;
        let before = vehicle["initial"]["snap_cost"]["total"].as_f64().unwrap();
        let after = vehicle["coordinated"]["snap_cost"]["total"].as_f64().unwrap();
        assert!((after - before / alpha.powi(7)).abs() <= 1e-8 * after, "{before} → {after}, α = {alpha}");
        for axis in ["x", "y", "z"] {
            assert!(vehicle["coordinated"]["snap_cost"][axis].as_f64().unwrap() >= 0.0);
        }
        assert!(vehicle["coordinated"]["max_speed_mps"].as_f64().unwrap() > 0.0);
        assert!(vehicle["coordinated"]["max_accel_mps2"].as_f64().unwrap() > 0.0);
    }
    // Both end at (0, 2, 3) at θ*: that is where, and when, they are closest.
    let separation = &plan["min_separation"];
    assert!(separation["distance_m"].as_f64().unwrap() < 1e-6);
    assert_eq!(separation["pair"], serde_json::json!([1, 2]));
}

#[test]
fn plan_without_a_file_plans_the_embedded_paper_scenario() {
    let embedded = ground(&["plan", "--json"]);
    let path = repo_file("scenarios/paper-two-uav.json");
    let from_file = ground(&["plan", path.to_str().unwrap(), "--json"]);
    assert!(embedded.status.success() && from_file.status.success());
    assert_eq!(embedded.stdout, from_file.stdout);
}

#[test]
fn plan_prints_a_readable_table() {
    let output = ground(&["plan"]);
    assert!(output.status.success());
    let table = String::from_utf8(output.stdout).unwrap();
    for expected in ["vehicle 1", "vehicle 2", "initial", "coordinated", "θ* = 9.301 s", "closest approach"]
    {
        assert!(table.contains(expected), "missing {expected:?} in\n{table}");
    }
}

#[test]
fn a_bad_scenario_exits_2_naming_the_file_and_field() {
    let path = scratch_file(
        "bad-speed.json",
        r#"{"name": "bad", "time_allocation": {"method": "uniform", "v_pre_mps": -0.5},
            "vehicles": [{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}]}"#,
    );
    let output = ground(&["plan", path.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(path.to_str().unwrap()), "{stderr}");
    assert!(stderr.contains("time_allocation.v_pre_mps"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(output.stdout.is_empty());
}

#[test]
fn a_syntax_error_exits_2_with_line_and_column() {
    let path = scratch_file("syntax.json", "{\n  \"name\": \"bad\",,\n}");
    let output = ground(&["plan", path.to_str().unwrap(), "--json"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(&format!("{}:2:", path.display())), "{stderr}");
}

#[test]
fn a_missing_file_exits_2() {
    let output = ground(&["plan", "/nonexistent/scenario.json"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("/nonexistent/scenario.json"));
}

#[test]
fn plans_closer_than_the_minimum_separation_exit_2() {
    let text = std::fs::read_to_string(repo_file("scenarios/paper-two-uav.json")).unwrap();
    let mut scenario: Value = serde_json::from_str(&text).unwrap();
    scenario["min_separation_m"] = serde_json::json!(0.25);
    let path = scratch_file("too-close.json", &scenario.to_string());
    let output = ground(&["plan", path.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("min_separation_m"), "{stderr}");
}

#[test]
fn every_shipped_scenario_plans() {
    let dir = repo_file("scenarios");
    let mut planned = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|ext| ext != "json") {
            continue;
        }
        let output = ground(&["plan", path.to_str().unwrap(), "--json"]);
        assert!(output.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&output.stderr));
        let plan: Value = serde_json::from_slice(&output.stdout).unwrap();
        for vehicle in plan["vehicles"].as_array().unwrap() {
            // Every vehicle flies θ* plus its offset, or its own θ_i without coordination.
            let flown = vehicle["coordinated"]["total_time_s"].as_f64().unwrap();
            let expected = match plan["theta_star_s"].as_f64() {
                Some(theta_star) => theta_star + vehicle["arrival_offset_s"].as_f64().unwrap(),
                None => vehicle["theta_s"].as_f64().unwrap(),
            };
            assert!((flown - expected).abs() < 1e-9, "{}: {flown} vs {expected}", path.display());
        }
        planned += 1;
    }
    assert!(planned >= 6, "only {planned} scenarios in {}", dir.display());
}

#[test]
fn the_uncoordinated_paper_variant_arrives_at_two_different_times() {
    let path = repo_file("scenarios/paper-two-uav-uncoordinated.json");
    let output = ground(&["plan", path.to_str().unwrap(), "--json"]);
    let plan: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(plan["theta_star_s"].is_null());
    let times: Vec<f64> = plan["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["coordinated"]["total_time_s"].as_f64().unwrap())
        .collect();
    // (L₁ − L₂)/v_pre, from the waypoints: 2(√2 − √1.25 + 0.5) s.
    let expected_spread = 2.0 * (2f64.sqrt() - 1.25f64.sqrt() + 0.5);
    assert!(((times[0] - times[1]).abs() - expected_spread).abs() < 1e-9, "{times:?}");
}
