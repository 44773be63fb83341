//! Coordination kept closed in flight, end to end: disturbed scenarios flown with
//! re-coordination off (the disturbance is real) and on (the team arrives together anyway).

use crate::ground_fly::{assert_ran, ground_fly, repo_file};
use rendezvous_tests::load;
use rendezvous_tests::scratch::{number, read_report, scratch_dir};
use rendezvous_tests::versus_plan::{ARRIVAL_TOLERANCE_S, FlightVersusPlan, SPREAD_TOLERANCE_S};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A copy of a shipped scenario in `dir` with re-coordination turned on or off.
fn with_recoordination(scenario: &str, enabled: bool, dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo_file(scenario)).unwrap();
    let mut value: Value = serde_json::from_str(&text).unwrap();
    value["recoordination"] = serde_json::json!({ "enabled": enabled });
    let path = dir.join("scenario.json");
    std::fs::write(&path, serde_json::to_string_pretty(&value).unwrap()).unwrap();
    path
}

fn fly(name: &str, scenario: &str, enabled: bool) -> Value {
    let _light = load::light();
    let dir = scratch_dir("coordination-in-flight", name);
    let scenario = with_recoordination(scenario, enabled, &dir);
    let output = ground_fly(&dir, Some(&scenario), &["--hold-s", "1"]).output().unwrap();
    assert_ran(&output);
    read_report(&dir)
}

fn recoordinations(report: &Value) -> usize {
    report["recoordinations"].as_array().unwrap().len()
}

/// The headwind's flights against their (last) plans: vehicle 2, in calm air, arrives within
/// [`ARRIVAL_TOLERANCE_S`] of its plan; vehicle 1, pushed back all the way, arrives late by
/// more than 80 ms (measured +104 and +106 ms, with re-coordination off and on: the
/// re-coordinated plans wait for its ETA, they do not take its lag out).
fn assert_only_the_wind_makes_vehicle_1_late(name: &str, report: &Value) -> FlightVersusPlan {
    let flown = FlightVersusPlan::of(report);
    eprintln!("versus plan, {name}: {flown}");
    let late_s = |id: u64| flown.vehicles.iter().find(|v| v.id == id).unwrap().arrival_error_s();
    assert!(late_s(2).abs() <= ARRIVAL_TOLERANCE_S, "{flown}");
    assert!(late_s(1) > 0.08, "{flown}");
    flown
}

#[test]
fn in_a_headwind_without_recoordination_the_arrivals_spread() {
    let report = fly("headwind-off", "scenarios/paper-two-uav-headwind.json", false);
    assert_eq!(report["ending"], "completed", "{report}");
    assert_eq!(recoordinations(&report), 0);
    // Vehicle 1 is pushed 2 to 5 cm downwind of its plan and enters the arrival radius late
    // (measured: 174.5, 180.0 and 178.4 ms apart, against 68 ms planned): the disturbance is
    // real, far beyond the 30 ms apart that re-coordination must bring the arrivals within.
    let spread = number(&report["arrival_spread_s"]);
    let planned = number(&report["planned_arrival_spread_s"]);
    assert!(spread > planned + 0.08, "arrival spread {spread} s, planned {planned} s");
    assert_only_the_wind_makes_vehicle_1_late("headwind, not re-coordinated", &report);
}

#[test]
fn in_a_headwind_recoordination_brings_the_arrivals_together() {
    let report = fly("headwind-on", "scenarios/paper-two-uav-headwind.json", true);
    assert_eq!(report["ending"], "completed", "{report}");
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed", "{vehicle}");
    }
    // The team waits for vehicle 1 (measured: 5 re-coordinations, θ* 9.301 → 9.558 s).
    assert!(recoordinations(&report) >= 1, "{report}");
    let theta_star = number(&report["theta_star_s"]);
    let first = &report["recoordinations"][0];
    assert!(theta_star > number(&first["theta_star_before_s"]) + 0.1, "θ* {theta_star}");
    // Together, closer than the calm plans' own 68 ms (measured 7.3 and 10.3 ms apart).
    let flown = assert_only_the_wind_makes_vehicle_1_late("headwind, re-coordinated", &report);
    assert!(flown.spread_s <= SPREAD_TOLERANCE_S, "{flown}");
}
