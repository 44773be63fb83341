//! `ground fly` end to end: the ground and real vehicle processes over loopback UDP.

use rendezvous_tests::load;
use rendezvous_tests::process::{binary, free_udp_port, private_copy, processes_of, wait_within};
use rendezvous_tests::scratch::{number, read_report, scratch_dir};
use rendezvous_tests::versus_plan::assert_flown_as_planned;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub(crate) fn repo_file(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(relative)
}

pub(crate) fn ground_fly(dir: &Path, scenario: Option<&Path>, extra: &[&str]) -> Command {
    let mut command = Command::new(binary("ground"));
    command.arg("fly");
    if let Some(scenario) = scenario {
        command.arg(scenario);
    }
    // A copy of the vehicle binary under a unique name, so that the test can find exactly
    // the vehicle processes its ground started.
    let vehicle = private_copy("vehicle", dir, "vehicle-under-test");
    command
        .args(["--free-ports", "--gcs-target", "none"])
        .arg("--vehicle-bin")
        .arg(&vehicle)
        .arg("--report")
        .arg(dir.join("report.json"))
        .arg("--rrd")
        .arg(dir.join("flight.rrd"))
        .args(extra)
        .stdin(Stdio::null());
    // The machine is shared: a flight testing something else only warns when a busy
    // neighbour starves its ground (the report still says so); the overload tests choose.
    if !extra.contains(&"--on-overload") {
        command.args(["--on-overload", "warn"]);
    }
    command
}

pub(crate) fn assert_ran(output: &Output) {
    assert!(
        output.status.success(),
        "ground fly failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn the_papers_vehicles_arrive_together_at_real_time() {
    let _light = load::light();
    let dir = scratch_dir("fly", "paper");
    let output = ground_fly(&dir, None, &[]).output().unwrap();
    assert_ran(&output);
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed");
    let flown = assert_flown_as_planned("paper", &report);
    // Worst vehicle's RMS measured 0.21 and 0.21 cm in two runs beside the other e2e tests
    // (arrivals 6.2, 6.3 ms early); 3x.
    flown.assert_tracking_rms_at_most(0.0065);
    // Calm: the CMs' ETAs stay together, so the team never re-coordinates.
    assert_eq!(report["recoordinations"].as_array().unwrap().len(), 0, "{report}");
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed");
        assert!(number(&vehicle["final_error_m"]) <= 0.05, "{vehicle}");
        // How far its CM saw it behind its plan: measured 13.3 to 14.2 ms (vehicle 1) and
        // 5.9 to 8.2 ms (vehicle 2) in 24 flights of this test; 3x.
        assert!(number(&vehicle["max_lag_s"]) <= 0.045, "{vehicle}");
        // Arrival happens near θ*: within the last second of the plan.
        let arrival = number(&vehicle["arrival_time_s"]);
        let theta_star = number(&report["theta_star_s"]);
        assert!(
            arrival <= theta_star + 0.1 && arrival >= theta_star - 1.0,
            "arrival {arrival} s, θ* {theta_star}"
        );
    }
    // A recording is written (its contents are checked by the ground's recording test).
    let recording = std::fs::metadata(dir.join("flight.rrd")).expect("the recording is written");
    assert!(recording.len() > 100_000, "{} bytes", recording.len());
    // The plan table and the summary reach stdout.
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("θ* = 9.301 s") && stdout.contains("completed"), "{stdout}");
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty(), "vehicles left running");
}

#[test]
fn without_coordination_the_arrivals_are_over_a_second_apart() {
    let _light = load::light();
    let dir = scratch_dir("fly", "uncoordinated");
    let scenario = repo_file("scenarios/paper-two-uav-uncoordinated.json");
    let output = ground_fly(&dir, Some(&scenario), &["--speed", "2", "--hold-s", "1"]).output().unwrap();
    assert_ran(&output);
    let report = read_report(&dir);
    let spread = number(&report["arrival_spread_s"]);
    assert!(spread > 1.0, "arrival spread {spread} s");
    // Apart as their plans are: each vehicle still flies its own. Worst RMS measured 0.22 and
    // 0.22 cm; 3x.
    assert_flown_as_planned("uncoordinated", &report).assert_tracking_rms_at_most(0.0065);
}

#[test]
fn five_vehicles_at_twice_real_time_arrive_together() {
    let _light = load::light();
    let dir = scratch_dir("fly", "five");
    let scenario = repo_file("scenarios/five-vehicles.json");
    let output = ground_fly(&dir, Some(&scenario), &["--speed", "2", "--hold-s", "1"]).output().unwrap();
    assert_ran(&output);
    let report = read_report(&dir);
    assert_eq!(report["vehicles"].as_array().unwrap().len(), 5);
    let flown = assert_flown_as_planned("five", &report);
    // Worst RMS measured 0.37 and 0.31 cm at twice real time; 3x.
    flown.assert_tracking_rms_at_most(0.011);
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert!(number(&vehicle["final_error_m"]) <= 0.05, "{vehicle}");
    }
}

#[test]
fn a_bad_scenario_exits_2_and_starts_no_vehicle() {
    let _light = load::light();
    let dir = scratch_dir("fly", "bad");
    let scenario = dir.join("bad.json");
    std::fs::write(&scenario, r#"{"name": "bad", "time_allocation": {"method": "uniform"}, "vehicles": []}"#)
        .unwrap();
    let output = ground_fly(&dir, Some(&scenario), &[]).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("bad.json") && stderr.contains("time_allocation"), "{stderr}");
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty());

    // An id the vehicles would refuse (PX4's MAV_SYS_ID stops at 250) is refused first.
    let scenario = dir.join("id-251.json");
    std::fs::write(
        &scenario,
        r#"{"name": "id", "time_allocation": {"method": "uniform", "v_pre_mps": 0.5},
            "vehicles": [{"id": 251, "waypoints_m": [[0,0,0],[0,0,1]]}]}"#,
    )
    .unwrap();
    let output = ground_fly(&dir, Some(&scenario), &[]).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("id-251.json: vehicles[0].id: 251 is outside"), "{stderr}");
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty());
}

#[test]
fn a_missing_vehicle_binary_says_how_to_build_it() {
    let _light = load::light();
    let dir = scratch_dir("fly", "nobinary");
    let output = Command::new(binary("ground"))
        .args(["fly", "--free-ports", "--gcs-target", "none", "--vehicle-bin"])
        .arg(dir.join("no-such-vehicle"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("cargo build -p rendezvous-vehicle"), "{stderr}");
}

#[test]
fn a_vehicle_killed_mid_flight_makes_the_other_land_and_the_ground_fail() {
    let _light = load::light();
    let dir = scratch_dir("fly", "killed");
    let vehicle_binary = dir.join("vehicle-under-test");
    let mut ground: Child = ground_fly(&dir, None, &["--hold-s", "1"]).stdout(Stdio::null()).spawn().unwrap();
    // Wait for both vehicles, then for the flight to be under way.
    let deadline = Instant::now() + Duration::from_secs(20);
    let vehicles = loop {
        let pids = processes_of(&vehicle_binary);
        if pids.len() == 2 {
            break pids;
        }
        assert!(Instant::now() < deadline, "the vehicles never started");
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_secs(6));
    let victim = *vehicles.iter().min().unwrap();
    Command::new("kill").args(["-KILL", &victim.to_string()]).status().unwrap();

    let status = wait_within(
        &mut ground,
        deadline.saturating_duration_since(Instant::now()) + Duration::from_secs(40),
        "the ground",
    );
    assert!(!status.success(), "the ground must fail when a vehicle dies");
    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted");
    let statuses: Vec<&str> =
        report["vehicles"].as_array().unwrap().iter().map(|v| v["status"].as_str().unwrap()).collect();
    assert!(statuses.contains(&"failed") && statuses.contains(&"aborted"), "{statuses:?}");
    // Everything recorded up to the failure is kept, in the report and the recording.
    assert!(std::fs::metadata(dir.join("flight.rrd")).unwrap().len() > 10_000);
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert!(vehicle["samples"].as_u64().unwrap() > 100, "{vehicle}");
    }
    assert!(processes_of(&vehicle_binary).is_empty(), "vehicles left running");
}

#[test]
fn the_ground_attaches_to_vehicles_that_are_already_running() {
    use rendezvous_tests::process::VehicleProcess;
    let _light = load::light();
    let dir = scratch_dir("fly", "attach");
    // The paper's vehicles, started by hand at their first waypoints, pushing their API
    // telemetry where the ground will listen.
    let ports = [free_udp_port(), free_udp_port()];
    let _first = VehicleProcess::spawn(&[
        "--instance",
        "0",
        "--spawn",
        "0,1,0",
        "--api-target",
        &format!("127.0.0.1:{}", ports[0]),
    ]);
    let _second = VehicleProcess::spawn(&[
        "--instance",
        "1",
        "--spawn",
        "-1,1,0",
        "--api-target",
        &format!("127.0.0.1:{}", ports[1]),
    ]);
    let output = Command::new(binary("ground"))
        .args(["fly", "--attach", "--hold-s", "0.5"])
        .args([
            "--listen",
            &format!("127.0.0.1:{}", ports[0]),
            "--listen",
            &format!("127.0.0.1:{}", ports[1]),
        ])
        .arg("--report")
        .arg(dir.join("report.json"))
        .arg("--rrd")
        .arg(dir.join("flight.rrd"))
        .args(["--speed", "1"])
        .output()
        .unwrap();
    assert_ran(&output);
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed");
    // Worst RMS measured 0.30 and 0.22 cm; 3x.
    assert_flown_as_planned("attach", &report).assert_tracking_rms_at_most(0.009);
}

#[test]
fn ctrl_c_mid_flight_lands_everyone_and_keeps_the_record() {
    let _light = load::light();
    let dir = scratch_dir("fly", "interrupt");
    let vehicle_binary = dir.join("vehicle-under-test");
    let mut ground = ground_fly(&dir, None, &[]).stdout(Stdio::null()).spawn().unwrap();
    // Well into the flight (vehicles up, plans running), then Ctrl-C.
    std::thread::sleep(Duration::from_secs(8));
    Command::new("kill").args(["-INT", &ground.id().to_string()]).status().unwrap();
    let status = wait_within(&mut ground, Duration::from_secs(40), "the ground after Ctrl-C");
    assert!(!status.success(), "an interrupted flight is not a success");
    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted");
    assert_eq!(report["reason"], "interrupted");
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "aborted", "{vehicle}");
        assert!(vehicle["samples"].as_u64().unwrap() > 100, "{vehicle}");
    }
    assert!(std::fs::metadata(dir.join("flight.rrd")).unwrap().len() > 10_000);
    assert!(processes_of(&vehicle_binary).is_empty(), "vehicles left running");
}

/// `ground plan --json` of a scenario.
fn plan_json(scenario: &Path) -> serde_json::Value {
    let output = Command::new(binary("ground")).arg("plan").arg(scenario).arg("--json").output().unwrap();
    assert!(output.status.success(), "ground plan failed: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).expect("ground plan --json prints JSON")
}

/// The limit named `name` in a plan summary's vehicle: (value, source).
fn limit(vehicle: &serde_json::Value, name: &str) -> (f64, String) {
    let entry = vehicle["limits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in {vehicle}"));
    (number(&entry["value"]), entry["source"].as_str().unwrap().to_owned())
}

/// What both slow-climber flights check: both arrive, vehicle 1 was planned within the
/// climb rate it reported, θ* is later than the calm flight's, and each vehicle arrives as
/// its plan does (their arrival radii are entered 183 ms apart). Returns (θ*, calm θ*,
/// spread, planned spread).
fn assert_the_slow_climber_arrives(report: &serde_json::Value) -> (f64, f64, f64, f64) {
    assert_eq!(report["ending"], "completed", "{report}");
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed", "{vehicle}");
    }
    let plan = &report["plan"];
    let slow = &plan["vehicles"][0];
    assert_eq!(slow["theta_min_set_by"], "climb rate", "{slow}");
    assert_eq!(slow["theta_min_param"], "MPC_Z_VEL_MAX_UP", "{slow}");
    let (climb, source) = limit(slow, "MPC_Z_VEL_MAX_UP");
    assert_eq!((climb, source.as_str()), (0.25, "vehicle"));
    // The other vehicle reported the model's limits.
    assert_eq!(limit(&plan["vehicles"][1], "MPC_Z_VEL_MAX_UP"), (2.0, "vehicle".to_owned()));
    // θ* is raised to the slow climber's θ_min, beyond the calm paper's θ*, planned here.
    let theta_star = number(&report["theta_star_s"]);
    let theta_min = number(&slow["feasible_theta_s"][0]);
    assert!((theta_star - theta_min).abs() < 1e-6, "θ* {theta_star} vs θ_min {theta_min}");
    let calm = number(&plan_json(&repo_file("scenarios/paper-two-uav.json"))["theta_star_s"]);
    assert!(theta_star > calm, "θ* {theta_star} s, calm {calm} s");
    let flown = assert_flown_as_planned("slow climber", report);
    // A slow flight: worst RMS measured 0.03 to 0.05 cm in four flights (both tests, two runs); 3x.
    flown.assert_tracking_rms_at_most(0.0015);
    let (spread, planned) = (flown.spread_s, flown.planned_spread_s);
    for vehicle in report["vehicles"].as_array().unwrap() {
        eprintln!(
            "limits: vehicle {} tracking RMS {:.2} cm, max {:.2} cm",
            vehicle["id"],
            number(&vehicle["tracking_rms_m"]) * 100.0,
            number(&vehicle["tracking_max_m"]) * 100.0
        );
    }
    eprintln!(
        "limits: θ* {theta_star:.3} s (calm {calm:.3} s), arrival spread {:.1} ms (planned {:.1} ms)",
        spread * 1000.0,
        planned * 1000.0
    );
    (theta_star, calm, spread, planned)
}

#[test]
fn a_slow_climber_is_planned_within_the_climb_rate_it_reports_and_arrives_with_the_other() {
    let _light = load::light();
    let dir = scratch_dir("fly", "slow-climber");
    let scenario = repo_file("scenarios/paper-two-uav-slow-climber.json");
    let output = ground_fly(&dir, Some(&scenario), &["--speed", "2", "--hold-s", "1"]).output().unwrap();
    assert_ran(&output);
    assert_the_slow_climber_arrives(&read_report(&dir));
    // The plan table says where the limit came from.
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("θ_min set by its climb rate (MPC_Z_VEL_MAX_UP 0.25 m/s, from the vehicle)"),
        "{stdout}"
    );
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty(), "vehicles left running");
}

#[test]
fn attached_the_ground_sets_the_scenarios_params_and_plans_within_them() {
    use rendezvous_tests::process::VehicleProcess;
    let _light = load::light();
    let dir = scratch_dir("fly", "attach-slow-climber");
    // Started by hand without the scenario's params: vehicle 1 climbs at the default 2 m/s
    // until the ground sets MPC_Z_VEL_MAX_UP.
    let ports = [free_udp_port(), free_udp_port()];
    let target = |i: usize| format!("127.0.0.1:{}", ports[i]);
    let _first = VehicleProcess::spawn(&[
        "--instance",
        "0",
        "--spawn",
        "0,1,0",
        "--speed",
        "2",
        "--api-target",
        &target(0),
    ]);
    let _second = VehicleProcess::spawn(&[
        "--instance",
        "1",
        "--spawn",
        "-1,1,0",
        "--speed",
        "2",
        "--api-target",
        &target(1),
    ]);
    let output = Command::new(binary("ground"))
        .args(["fly", "--attach", "--hold-s", "1", "--speed", "2"])
        .arg(repo_file("scenarios/paper-two-uav-slow-climber.json"))
        .args(["--listen", &target(0), "--listen", &target(1)])
        .arg("--report")
        .arg(dir.join("report.json"))
        .arg("--rrd")
        .arg(dir.join("flight.rrd"))
        .output()
        .unwrap();
    assert_ran(&output);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("setting the scenario's params"), "{stderr}");
    assert_the_slow_climber_arrives(&read_report(&dir));
}

/// Two vehicles spawned 100 m apart, meeting 1 m apart at (0, 0, 2), at rest at both ends:
/// the model's 3 m/s (planned to 90 %) makes it about 33 s of flight.
const FAR_APART_SCENARIO: &str = r#"{
  "name": "far-apart",
  "description": "Two vehicles spawned 100 m apart meet 1 m apart at (0, 0, 2).",
  "time_allocation": { "method": "uniform", "v_pre_mps": 1.5 },
  "coordination": { "function": "max" },
  "vehicles": [
    { "id": 1, "waypoints_m": [[-50, 0, 0], [-37, 0, 1.5], [-25, 0, 2], [-13, 0, 2], [-0.5, 0, 2]],
      "start": { "velocity_mps": [0, 0, 0], "acceleration_mps2": [0, 0, 0] },
      "end": { "velocity_mps": [0, 0, 0], "acceleration_mps2": [0, 0, 0] } },
    { "id": 2, "waypoints_m": [[50, 0, 0], [37, 0, 1.5], [25, 0, 2], [13, 0, 2], [0.5, 0, 2]],
      "start": { "velocity_mps": [0, 0, 0], "acceleration_mps2": [0, 0, 0] },
      "end": { "velocity_mps": [0, 0, 0], "acceleration_mps2": [0, 0, 0] } }
  ]
}"#;

#[test]
fn vehicles_spawned_far_apart_each_in_its_own_local_frame_still_meet() {
    let _light = load::light();
    let dir = scratch_dir("fly", "far-apart");
    let scenario = dir.join("far-apart.json");
    std::fs::write(&scenario, FAR_APART_SCENARIO).unwrap();
    let output = ground_fly(&dir, Some(&scenario), &["--speed", "2", "--hold-s", "1"]).output().unwrap();
    assert_ran(&output);
    // Each vehicle reads about zero at its spawn point (its own boot origin); the ground
    // placed their frames 100 m apart in the world from their GPS_GLOBAL_ORIGIN.
    let stderr = String::from_utf8_lossy(&output.stderr);
    let frame_of = |vehicle: &str| -> Vec<f64> {
        let line = stderr
            .lines()
            .find(|line| line.contains("local frame at") && line.ends_with(&format!("vehicle={vehicle}")))
            .unwrap_or_else(|| panic!("no frame for vehicle {vehicle}: {stderr}"));
        println!("far-apart: {line}");
        let inside = line.split_once("at (").unwrap().1.split_once(')').unwrap().0;
        inside.split(", ").map(|c| c.parse().unwrap()).collect()
    };
    // Each origin rounded to 1e-7 deg (7.5 mm of longitude here): within 1 cm.
    for (vehicle, east_m) in [("1", -50.0), ("2", 50.0)] {
        let offset = frame_of(vehicle);
        assert!(
            (offset[0] - east_m).abs() < 0.01 && offset[1].abs() < 0.01 && offset[2].abs() < 0.01,
            "{offset:?}"
        );
    }
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed", "{report}");
    // Flown in the world as planned: a frame off by its offset would be off by 50 m.
    // Worst RMS measured 0.17 cm; 3x.
    let flown = assert_flown_as_planned("far-apart", &report);
    flown.assert_tracking_rms_at_most(0.005);
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed", "{vehicle}");
        assert!(number(&vehicle["final_error_m"]) <= 0.05, "{vehicle}");
    }
}

#[test]
fn a_vehicle_whose_origin_is_never_heard_fails_the_flight_before_arming_and_is_named() {
    use rendezvous_tests::attached::ProxiedTeam;
    use rendezvous_tests::proxy::{Direction, FaultModel};
    let _light = load::light();
    let dir = scratch_dir("fly", "no-origin");
    let team = ProxiedTeam::paper(FaultModel::PERFECT, 1);
    // GPS_GLOBAL_ORIGIN (49) of the second vehicle never reaches the ground.
    team.vehicles[1].proxy.strip_message(Direction::ToGround, Some(49));
    let output = team.ground_fly(&dir, &["--hold-s", "1"]).output().unwrap();
    assert!(!output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted", "{report}");
    let reason = report["reason"].as_str().unwrap();
    println!("no-origin: {reason}");
    assert!(reason.contains("vehicle 2") && reason.contains("no GPS_GLOBAL_ORIGIN"), "{reason}");
    assert!(!reason.contains("vehicle 1 "), "{reason}");
    // It ended while connecting: the executor never reached arming (it says "arming" as it
    // starts to).
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.lines().any(|line| line.ends_with(" arming")), "{stderr}");
    assert!(reason.starts_with("after 15 s still waiting for"), "{reason}");
}
