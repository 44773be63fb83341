//! `ground generate ring`: deterministic files that parse, plan and keep their vehicles apart.

use rendezvous_ground::planning::team::plan_team;
use rendezvous_ground::scenario::Scenario;
use rendezvous_ground::scenario::generate::{
    RING_MIN_SEPARATION_M, RingSettings, ring, ring_geometry, ring_json,
};
use std::process::Command;

fn distance_m(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    for n in [2, 10, 100] {
        let first = ring_json(&RingSettings::new(n, 7)).unwrap();
        assert_eq!(first, ring_json(&RingSettings::new(n, 7)).unwrap(), "N = {n}");
        assert_ne!(first, ring_json(&RingSettings::new(n, 8)).unwrap(), "N = {n}");
    }
}

#[test]
fn the_binary_writes_what_the_library_generates() {
    let path = std::env::temp_dir().join(format!("rendezvous-generate-{}.json", std::process::id()));
    let output = Command::new(env!("CARGO_BIN_EXE_ground"))
        .args(["generate", "ring", "--vehicles", "10", "--seed", "3", "--output", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(output.status.success(), "stderr: {}", String::from_utf8_lossy(&output.stderr));
    let written = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(written, ring_json(&RingSettings::new(10, 3)).unwrap());
    Scenario::from_json(&written, "generated.json").expect("the written file is a valid scenario");

    let stdout = Command::new(env!("CARGO_BIN_EXE_ground"))
        .args(["generate", "ring", "--vehicles", "10", "--seed", "3"])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8(stdout.stdout).unwrap(), written);
}

#[test]
fn the_shipped_ring_is_what_the_generator_writes() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ring-10-seed-1.json");
    let shipped = std::fs::read_to_string(&path).unwrap();
    assert_eq!(shipped, ring_json(&RingSettings::new(10, 1)).unwrap(), "regenerate {}", path.display());
}

#[test]
fn bad_settings_exit_with_status_2_and_name_the_setting() {
    let output = Command::new(env!("CARGO_BIN_EXE_ground"))
        .args(["generate", "ring", "--vehicles", "251", "--seed", "1"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    // One past PX4's MAV_SYS_ID maximum (250), which the vehicles would refuse.
    assert!(stderr.contains("vehicles: 251 given, a scenario holds at most 250"), "{stderr}");
}

#[test]
fn targets_are_distinct_and_starts_apart_on_the_ground() {
    for (n, varied_paths) in [2, 10, 100, 250].into_iter().flat_map(|n| [(n, false), (n, true)]) {
        let geometry = ring_geometry(&RingSettings { varied_paths, ..RingSettings::new(n, 11) }).unwrap();
        let targets: Vec<[f64; 3]> = geometry.waypoints_m.iter().map(|w| *w.last().unwrap()).collect();
        let starts: Vec<[f64; 3]> = geometry.waypoints_m.iter().map(|w| w[0]).collect();
        for a in 0..n {
            assert_eq!(starts[a][2], 0.0, "vehicle {a} starts on the ground");
            assert!((targets[a][2] - RingSettings::DEFAULT_ALTITUDE_M).abs() < 1e-12);
            for b in a + 1..n {
                let apart = distance_m(&targets[a], &targets[b]);
                assert!(apart >= 2.0 * RING_MIN_SEPARATION_M, "N = {n}: targets {a}, {b} {apart} m apart");
                let apart = distance_m(&starts[a], &starts[b]);
                assert!(apart >= 2.0 * RING_MIN_SEPARATION_M, "N = {n}: starts {a}, {b} {apart} m apart");
            }
        }
    }
}

#[test]
fn every_vehicle_stays_in_its_own_vertical_half_plane() {
    // What the separation argument rests on: all waypoints of a vehicle at one bearing.
    let geometry = ring_geometry(&RingSettings { varied_paths: true, ..RingSettings::new(100, 5) }).unwrap();
    for (index, waypoints) in geometry.waypoints_m.iter().enumerate() {
        let bearing = waypoints[0][1].atan2(waypoints[0][0]);
        for point in waypoints {
            let off_plane_m = point[1] * bearing.cos() - point[0] * bearing.sin();
            assert!(off_plane_m.abs() < 2e-4, "vehicle {index}: {off_plane_m} m off its half-plane");
            assert!(point[0] * bearing.cos() + point[1] * bearing.sin() > 0.0, "vehicle {index}");
        }
        // Start, one or two climbing waypoints, target.
        assert!(matches!(waypoints.len(), 3 | 4), "vehicle {index}: {} waypoints", waypoints.len());
    }
}

#[test]
fn generated_rings_plan_coordinate_and_keep_their_separation() {
    for (n, varied_paths) in [(2, false), (10, false), (10, true), (100, false), (100, true)] {
        let scenario = ring(&RingSettings { varied_paths, ..RingSettings::new(n, 42) }).unwrap();
        assert_eq!(scenario.vehicles.len(), n);
        assert_eq!(scenario.min_separation_m, Some(RING_MIN_SEPARATION_M));
        // plan_team refuses plans closer than min_separation_m; check its answer below too.
        let team = plan_team(&scenario).unwrap_or_else(|err| panic!("N = {n}: {err}"));
        let theta_star = team.theta_star_s.unwrap();
        let closest = team.closest_approach.unwrap();
        assert!(closest.distance_m >= RING_MIN_SEPARATION_M, "N = {n}: {closest:?}");
        // An independent coarse check: every pair at 50 ms steps over the mission.
        let steps = (theta_star / 0.05).ceil() as usize;
        let mut closest_sampled_m = f64::INFINITY;
        for k in 0..=steps {
            let t = theta_star * k as f64 / steps as f64;
            let positions: Vec<_> = team.vehicles.iter().map(|v| v.coordinated.eval(t).position_m).collect();
            for a in 0..n {
                for b in a + 1..n {
                    closest_sampled_m = closest_sampled_m.min((positions[a] - positions[b]).norm());
                }
            }
        }
        assert!(closest_sampled_m >= RING_MIN_SEPARATION_M, "N = {n}: {closest_sampled_m} m");
        assert!(closest.distance_m <= closest_sampled_m + 1e-9, "N = {n}");
        // Coordination by the maximum: everybody arrives at θ*, at its own target.
        for (plan, spec) in team.vehicles.iter().zip(&scenario.vehicles) {
            assert!((plan.coordinated.total_time_s() - theta_star).abs() < 1e-9);
            let end = plan.coordinated.eval(theta_star).position_m;
            let target = spec.waypoints_m.last().unwrap();
            assert!(distance_m(&[end.x, end.y, end.z], target) < 1e-9, "N = {n}");
        }
    }
}

/// When a plan comes within `radius_m` of its end for good, on a 1 ms grid. [s]
fn entry_time_s(plan: &rendezvous_ground::planning::plan::Trajectory, radius_m: f64) -> f64 {
    let end_s = plan.total_time_s();
    let target = plan.eval(end_s).position_m;
    let steps = (end_s / 1e-3).ceil() as usize;
    let outside = |k: usize| (plan.eval((k as f64 * 1e-3).min(end_s)).position_m - target).norm() > radius_m;
    (0..=steps).rev().find(|&k| outside(k)).map_or(0.0, |k| (k + 1) as f64 * 1e-3)
}

#[test]
fn by_default_the_paths_are_rotations_of_one_another_and_arrive_together() {
    let scenario = ring(&RingSettings::new(50, 9)).unwrap();
    // Rotation about the ring's axis keeps every leg's length, so the legs (hence the
    // uniform allocations and θ_i) agree up to the files' 0.1 mm rounding.
    let legs_m = |index: usize| -> Vec<f64> {
        let w = &scenario.vehicles[index].waypoints_m;
        w.windows(2).map(|p| distance_m(&p[0], &p[1])).collect()
    };
    for index in 1..scenario.vehicles.len() {
        let (first, this) = (legs_m(0), legs_m(index));
        assert_eq!(first.len(), this.len(), "vehicle {index}");
        for (a, b) in first.iter().zip(&this) {
            assert!((a - b).abs() < 5e-4, "vehicle {index}: leg {a} m against {b} m");
        }
    }
    let team = plan_team(&scenario).unwrap();
    let entries: Vec<f64> = team.vehicles.iter().map(|v| entry_time_s(&v.coordinated, 0.05)).collect();
    let spread_s =
        entries.iter().copied().fold(f64::MIN, f64::max) - entries.iter().copied().fold(f64::MAX, f64::min);
    assert!(spread_s <= 2e-3, "planned spread {spread_s} s");
    // With varied paths the plans still end together but enter the radius apart.
    let varied = ring(&RingSettings { varied_paths: true, ..RingSettings::new(50, 9) }).unwrap();
    let team = plan_team(&varied).unwrap();
    let entries: Vec<f64> = team.vehicles.iter().map(|v| entry_time_s(&v.coordinated, 0.05)).collect();
    let spread_s =
        entries.iter().copied().fold(f64::MIN, f64::max) - entries.iter().copied().fold(f64::MAX, f64::min);
    assert!(spread_s > 0.05, "varied planned spread {spread_s} s");
}
