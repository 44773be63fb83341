//! An overloaded ground says so and lands everyone; a healthy flight reports no overload.

use crate::ground_fly::{ground_fly, repo_file};
use rendezvous_tests::load;
use rendezvous_tests::process::{processes_of, wait_within};
use rendezvous_tests::scratch::{number, read_report, scratch_dir};
use std::process::Stdio;
use std::time::Duration;

/// The paper's two vehicles at 1 kHz of setpoints, flown at twice real time: 2000 setpoints
/// a wall second per vehicle, from an executor that sends at most one per tick and ticks at
/// most every millisecond (the timer's resolution). It cannot stream more than 500 Hz of
/// mission time, half the rate asked: an overload by construction, on any machine, for
/// two light vehicles.
#[test]
fn an_overloaded_ground_holds_and_lands_everyone_and_names_the_measure() {
    let _light = load::light();
    let dir = scratch_dir("overload", "setpoint-rate");
    let mut scenario: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo_file("scenarios/paper-two-uav.json")).unwrap())
            .unwrap();
    scenario["setpoint_rate_hz"] = 1000.0.into();
    let path = dir.join("paper-1khz.json");
    std::fs::write(&path, scenario.to_string()).unwrap();

    let mut ground = ground_fly(&dir, Some(&path), &["--speed", "2", "--on-overload", "abort"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let status = wait_within(&mut ground, Duration::from_secs(120), "the overloaded ground");
    assert_eq!(status.code(), Some(1), "an overloaded flight fails");

    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted", "{report}");
    let overload = &report["overload"];
    assert_eq!(overload["action"], "abort", "{overload}");
    let (value, threshold) = (number(&overload["value"]), number(&overload["threshold"]));
    match overload["measure"].as_str().unwrap() {
        // At most 500 Hz against a floor of 90 % of 1 kHz.
        "setpoint_rate" => {
            assert_eq!(threshold, 900.0);
            assert!(value <= 520.0, "{overload}");
            assert_eq!(overload["unit"], "Hz");
        }
        // Two 1 ms setpoint periods of mission time.
        "event_loop_lag" => assert!(threshold == 0.002 && value > threshold, "{overload}"),
        other => panic!("overload measured by {other}: {overload}"),
    }
    // Found within the first seconds of the 9.3 s flight: a second of window, a second
    // sustained, and the timer's slack.
    let at_s = number(&overload["at_s"]);
    assert!((1.0..=4.0).contains(&at_s), "found at t = {at_s} s");
    let description = overload["description"].as_str().unwrap();
    let reason = report["reason"].as_str().unwrap();
    assert_eq!(reason, format!("overload: {description}"));
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "aborted", "{vehicle}");
        assert_eq!(vehicle["reason"], reason);
        // Landed: disarmed at the end, as its last HEARTBEAT said.
        assert_eq!(vehicle["landed"], true, "{vehicle}");
    }
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty(), "vehicles left running");
}

/// Five vehicles at real time, the ground at ease: no overload, everyone lands. Alone on
/// the machine (`load::heavy`): beside another flight and a build, a starved ground was
/// measured streaming 30 Hz of 50 to two vehicles, which is an overload.
#[test]
fn a_small_flight_reports_no_overload() {
    let _heavy = load::heavy();
    let dir = scratch_dir("overload", "none");
    let scenario = repo_file("scenarios/five-vehicles.json");
    let output =
        ground_fly(&dir, Some(&scenario), &["--hold-s", "1", "--on-overload", "abort"]).output().unwrap();
    crate::ground_fly::assert_ran(&output);
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed");
    assert!(report["overload"].is_null(), "{}", report["overload"]);
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["landed"], true, "{vehicle}");
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("OVERLOAD"), "{stderr}");
}
