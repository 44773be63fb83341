//! Interoperability with pymavlink's own client code: `tests/interop/pymavlink_checks.py`
//! checks MAVLINK.md's observable items against a `vehicle` process, one group of items per
//! test and per vehicle so the groups run in parallel; `pymavlink_own_ground.py` flies two
//! vehicles as a user's own pymavlink ground would, without ours.
//!
//! The venv (pymavlink from PyPI, pinned) is made once under `target/interop-venv`; without
//! PyPI these tests fail with pip's output rather than skip.

use rendezvous_tests::process::VehicleProcess;
use rendezvous_tests::python::{self, PythonEnv};
use serde_json::Value;
use std::collections::BTreeSet;
use std::time::Duration;

/// The longest one group may take (they take 3 to 30 s).
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(120);
/// Flight groups run at three times real time (`--speed`); the script scales its waits.
const FAST: &str = "3";

/// Runs the check script's `group` against a fresh vehicle and asserts every non-xfail result
/// ok; returns the results.
fn run_group(group: &str, mavlink: u8, speed: &str) -> Vec<Value> {
    let env: PythonEnv = python::pymavlink();
    let vehicle = VehicleProcess::spawn(&["--speed", speed]);
    let args: Vec<String> = [
        "--gcs",
        &vehicle.gcs.to_string(),
        "--sysid",
        &vehicle.system_id.to_string(),
        "--group",
        group,
        "--mavlink",
        &mavlink.to_string(),
        "--speed",
        speed,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let run = env.run_script("pymavlink_checks.py", &args, SCRIPT_TIMEOUT);
    let results = run.json_lines();
    let failed: Vec<&Value> =
        results.iter().filter(|r| r["ok"] != true && r.get("xfail").is_none()).collect();
    let expected: Vec<&Value> = results.iter().filter(|r| r.get("xfail").is_some()).collect();
    assert!(
        failed.is_empty() && !results.is_empty(),
        "group {group} (MAVLink {mavlink}): {} of {} checks failed:\n{}\n--- stderr ---\n{}",
        failed.len(),
        results.len(),
        failed.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success(&format!("pymavlink_checks.py --group {group}"));
    let items: BTreeSet<u64> = results.iter().filter_map(|r| r["item"].as_u64()).collect();
    eprintln!(
        "pymavlink group {group} (MAVLink {mavlink}, speed {speed}): {} checks of MAVLINK.md items {items:?} \
         passed in {:.1} s",
        results.len() - expected.len(),
        run.elapsed.as_secs_f64()
    );
    for r in &expected {
        let state = if r["ok"] == true { "XPASS (drop its xfail)" } else { "xfail" };
        eprintln!("  {state}: item {} {}: {}\n    {}", r["item"], r["name"], r["xfail"], r["detail"]);
    }
    results
}

fn names(results: &[Value]) -> BTreeSet<String> {
    results.iter().filter_map(|r| r["name"].as_str().map(str::to_owned)).collect()
}

/// Items 1 to 5 in MAVLink 1, as pymavlink (and QGC) start: the wire, the heartbeat, the
/// default rates and SET_MESSAGE_INTERVAL, SYS_STATUS sensors, position consistency.
#[test]
fn identity_and_streams_in_mavlink_1() {
    let results = run_group("identity", 1, "1");
    assert!(names(&results).contains("set_message_interval_is_honoured"));
}

/// Items 1, 6, 8, 9, 13, 19 in MAVLink 1: targets, one ACK per command, unknown commands,
/// AUTOPILOT_VERSION and HOME_POSITION on request, PING, no FTP.
#[test]
fn commands_and_addressing_in_mavlink_1() {
    let results = run_group("commands", 1, "1");
    assert!(names(&results).contains("ping_is_answered"));
}

/// Items 1, 7, 8, 17, 18 in MAVLink 2: one ACK per command, a second GCS on the same port,
/// the parameter protocol (list, read by name and index, set, bytewise integers) and the
/// mission protocol per mission_type.
#[test]
fn parameters_and_missions_in_mavlink_2() {
    let results = run_group("params_missions", 2, "1");
    assert!(names(&results).contains("mission_protocol_per_mission_type"));
}

/// Items 10, 11, 12 (with 4 and 5 along the way) in MAVLink 2 at three times real time:
/// arming and its refusal (PREARM_CHECK cleared meanwhile), every PX4 mode by DO_SET_MODE,
/// takeoff to AUTO.LOITER (position consistency at altitude), landing and automatic disarm.
#[test]
fn arming_modes_takeoff_and_landing() {
    let results = run_group("flight", 2, FAST);
    assert!(names(&results).contains("takeoff_loiter_land_and_auto_disarm"));
}

/// Items 14, 15, 16 in MAVLink 2 at three times real time: offboard entry, type masks flown,
/// setpoint loss.
#[test]
fn offboard_entry_type_masks_and_setpoint_loss() {
    let results = run_group("offboard", 2, FAST);
    assert!(names(&results).contains("setpoint_loss_triggers_com_obl_rc_act"));
}

/// A user's own pymavlink ground flies instances 0 and 1 (system ids 1 and 2): arms both in
/// OFFBOARD, streams each its setpoints, reads their telemetry, lands them.
#[test]
fn a_pymavlink_ground_flies_two_vehicles_without_ours() {
    let env = python::pymavlink();
    let first = VehicleProcess::spawn(&["--instance", "0", "--speed", FAST, "--spawn", "0,0,0"]);
    let second = VehicleProcess::spawn(&["--instance", "1", "--speed", FAST, "--spawn", "3,0,0"]);
    assert_eq!((first.system_id, second.system_id), (1, 2));
    let args: Vec<String> = vec![
        "--vehicle".into(),
        format!("{}:{}", first.gcs, first.system_id),
        "--vehicle".into(),
        format!("{}:{}", second.gcs, second.system_id),
        "--speed".into(),
        FAST.into(),
    ];
    let run = env.run_script("pymavlink_own_ground.py", &args, SCRIPT_TIMEOUT);
    run.assert_success("pymavlink_own_ground.py");
    let lines = run.json_lines();
    assert_eq!(lines.last(), Some(&serde_json::json!({"ok": true})), "{}", run.stdout);
    let vehicles: Vec<&Value> = lines.iter().filter(|l| l.get("sysid").is_some()).collect();
    assert_eq!(vehicles.len(), 2, "{}", run.stdout);
    let mut uids = BTreeSet::new();
    for v in &vehicles {
        assert_eq!(v["armed_in_offboard"], true, "{v}");
        let target: Vec<f64> = serde_json::from_value(v["target_ned"].clone()).unwrap();
        let reached: Vec<f64> = serde_json::from_value(v["reached_ned"].clone()).unwrap();
        let error = target.iter().zip(&reached).map(|(t, r)| (t - r).powi(2)).sum::<f64>().sqrt();
        assert!(error <= 0.15, "vehicle {}: {error} m from its target: {v}", v["sysid"]);
        // MAVLINK.md item 5 from a user's point of view: height above home = −z.
        let relative_alt = v["relative_alt_m"].as_f64().unwrap();
        assert!((relative_alt + reached[2]).abs() <= 0.1, "{v}");
        // OFFBOARD, then AUTO.LAND; landed → in air → landing → landed.
        let modes: Vec<u64> = serde_json::from_value(v["modes_seen"].clone()).unwrap();
        assert!(modes.contains(&393_216) && modes.contains(&100_925_440), "{v}");
        let states: Vec<u64> = serde_json::from_value(v["landed_states_seen"].clone()).unwrap();
        assert_eq!(states.last(), Some(&1), "{v}");
        uids.insert(v["uid"].as_u64().unwrap());
    }
    // MAVLINK.md item 9: uid unique per instance; the two vehicles in one shared frame stand
    // 3 m apart in the world, so their GLOBAL_POSITION_INT differ.
    assert_eq!(uids.len(), 2, "uids {uids:?}");
    assert_ne!(vehicles[0]["lat_lon_1e7"], vehicles[1]["lat_lon_1e7"]);
    eprintln!(
        "pymavlink own ground: 2 vehicles armed, flown and landed in {:.1} s\n{}",
        run.elapsed.as_secs_f64(),
        vehicles.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("\n")
    );
}
