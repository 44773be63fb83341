//! Interoperability with MAVProxy, driven as a user drives it: `tests/interop/mavproxy_session.py`
//! types commands into `mavproxy.py`'s stdin (`--master=udpout:` the vehicle's GCS link, no
//! `--out`, state and home in a temporary folder) and reads what it prints: the vehicle
//! detected, every parameter received within seconds of its start (its MAVFTP request gets
//! a NAK at once and it falls back to the parameter protocol),
//! `param set`/`param show`, `wp load` of a QGC WPL 110 mission and `fence load` of a polygon
//! and a circle, each listed back (`wp list`, `fence list`) as loaded, OFFBOARD refused
//! without setpoints, `arm throttle`,
//! `long DO_SET_MODE 1 4 2` then `long NAV_TAKEOFF` to LOITER at MIS_TAKEOFF_ALT,
//! `long DO_SET_MODE 1 6 0` with MAVProxy's own `velocity` setpoints typed at 5 Hz and the
//! vehicle flying along its heading, `long NAV_LAND` to the ground and automatic disarm;
//! `long NAV_RETURN_TO_LAUNCH` home; a second `wp load` flown in AUTO.MISSION
//! (`long DO_SET_MODE 1 4 4`), MAVProxy announcing each waypoint, then returned home.
//! With three vehicles pushing to one `--master=udpin:` port, MAVProxy sees each under its
//! own system id, `vehicle N` switches between them, and `arm throttle` plus NAV_TAKEOFF
//! for vehicle 2 fly only vehicle 2 (the others watched from their own telemetry).
//!
//! The venv (`target/interop-venv-mavproxy`: pymavlink and MAVProxy, pinned) is made once;
//! without PyPI this test fails with pip's output rather than skip.

use rendezvous_tests::load;
use rendezvous_tests::process::{VehicleProcess, free_udp_port};
use rendezvous_tests::python::{self, ScriptRun};
use serde_json::Value;
use std::time::Duration;

/// The session takes about 37 s.
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(100);
const SPEED: &str = "2";
/// What the session checks, in order; all must pass.
const CHECKS: [&str; 12] = [
    "connects_and_reports_posctl",
    "receives_every_parameter",
    "param_set_and_show",
    "wp_load_then_list_returns_the_items",
    "fence_load_then_list_returns_the_items",
    "offboard_refused_without_setpoints",
    "arm_throttle",
    "do_set_mode_takeoff_then_loiter_at_mis_takeoff_alt",
    "offboard_by_do_set_mode_with_velocity_stream",
    "nav_land_lands_and_disarms",
    "rtl_returns_home_lands_and_disarms",
    "wp_load_auto_mission_flies_and_returns",
];

/// What the several-vehicle session checks, in order.
const SEVERAL_CHECKS: [&str; 4] = [
    "detects_every_vehicle_under_its_sysid",
    "vehicle_n_switches_target_and_parameters",
    "arm_and_takeoff_of_one_moves_only_it",
    "nav_land_lands_and_disarms_only_it",
];

/// Asserts that the session passed exactly `checks`, in order; its result lines.
fn assert_passed(run: &ScriptRun, checks: &[&str], what: &str) -> Vec<Value> {
    let lines = run.json_lines();
    let results: Vec<Value> = lines.iter().filter(|l| l.get("name").is_some()).cloned().collect();
    let passed: Vec<&str> =
        results.iter().filter(|r| r["ok"] == true).filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(
        passed,
        checks,
        "{what}: {} of {} checks passed\n{}\n--- stderr (MAVProxy's transcript) ---\n{}",
        passed.len(),
        checks.len(),
        results.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success(what);
    let version = lines.iter().find_map(|l| l["mavproxy"].as_str().map(str::to_owned));
    eprintln!(
        "interop: {what} with MAVProxy {} at speed {SPEED}: {} checks passed in {:.1} s",
        version.as_deref().unwrap_or("?"),
        passed.len(),
        run.elapsed.as_secs_f64()
    );
    for r in &results {
        eprintln!("  {r}");
    }
    results
}

#[test]
fn a_mavproxy_session_connects_reads_parameters_and_flies() {
    // Its OFFBOARD stream is `velocity` typed into MAVProxy five times a wall second, 2.5 Hz
    // of sim time at speed 2, against the vehicle's floor of 2 Hz: a starved MAVProxy falls
    // below it. Alone.
    let _heavy = load::heavy();
    let env = python::mavproxy();
    let vehicle = VehicleProcess::spawn(&["--speed", SPEED]);
    assert!(vehicle.gcs.ip().is_loopback(), "MAVProxy only ever talks to loopback: {}", vehicle.gcs);
    let args: Vec<String> = vec![
        "--gcs".into(),
        vehicle.gcs.to_string(),
        "--sysid".into(),
        vehicle.system_id.to_string(),
        "--speed".into(),
        SPEED.into(),
    ];
    let run = env.run_script("mavproxy_session.py", &args, SCRIPT_TIMEOUT);
    drop(vehicle);
    let results = assert_passed(&run, &CHECKS, "MAVProxy session");
    let params = &results[1]["detail"];
    // Every parameter of the vehicle's table, none twice.
    let table = rendezvous_vehicle::ParamTable::new().count();
    assert_eq!(params["received"].as_u64(), Some(table as u64), "the vehicle has {table}: {params}");
    eprintln!(
        "interop: MAVProxy received {} parameters {} s after it started, {} s after it detected the vehicle",
        params["received"], params["seconds_from_start"], params["seconds_from_detection"]
    );
    // `wp load`, then AUTO.MISSION: MAVProxy announced each new MISSION_CURRENT in turn and
    // last saw item 3 reached, before NAV_RETURN_TO_LAUNCH brought the vehicle home.
    let mission = &results[11]["detail"];
    assert_eq!(mission["waypoints_announced"], serde_json::json!([1, 2, 3]), "{mission}");
    assert_eq!(mission["last_reached"], 3, "{mission}");
}

/// Three vehicles (system ids 1, 2, 3) push their GCS links to one MAVProxy
/// (`--master=udpin:127.0.0.1:PORT`, as QGC listens on 14550); the script watches each on
/// its API link with pymavlink.
#[test]
fn one_mavproxy_sees_three_vehicles_and_flies_only_the_chosen_one() {
    let _light = load::light();
    let env = python::mavproxy();
    let port = free_udp_port();
    let target = format!("127.0.0.1:{port}");
    let vehicles = VehicleProcess::spawn_in_a_row(&[0, 1, 2], SPEED, "gcs", &target);
    let ids: Vec<u8> = vehicles.iter().map(|v| v.system_id).collect();
    assert_eq!(ids, [1, 2, 3]);
    let mut args = vec!["--listen".to_string(), port.to_string(), "--speed".into(), SPEED.into()];
    for v in &vehicles {
        assert!(v.api.ip().is_loopback(), "{}", v.api);
        args.extend(["--observe".into(), format!("{}:{}", v.api, v.system_id)]);
    }
    let run = env.run_script("mavproxy_session.py", &args, SCRIPT_TIMEOUT);
    drop(vehicles);
    let results = assert_passed(&run, &SEVERAL_CHECKS, "MAVProxy with three vehicles");
    let takeoff = &results[2]["detail"];
    assert!(takeoff["flown"]["2"].as_f64().is_some_and(|h| h > 1.0), "{takeoff}");
    let stayed = takeoff["stayed"].as_object().expect("the others' heights");
    assert_eq!(stayed.keys().map(String::as_str).collect::<Vec<_>>(), ["1", "3"], "{takeoff}");
}
