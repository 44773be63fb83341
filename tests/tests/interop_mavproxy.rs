//! Interoperability with MAVProxy, driven as a user drives it: `tests/interop/mavproxy_session.py`
//! types commands into `mavproxy.py`'s stdin (`--master=udpout:` the vehicle's GCS link, no
//! `--out`, state and home in a temporary folder) and reads what it prints: the vehicle
//! detected, every parameter received (after MAVProxy's MAVFTP attempt goes unanswered),
//! `param set`/`param show`, OFFBOARD refused without setpoints, `arm throttle`,
//! `long DO_SET_MODE 1 4 2` then `long NAV_TAKEOFF` to LOITER at MIS_TAKEOFF_ALT,
//! `long DO_SET_MODE 1 6 0` with MAVProxy's own `velocity` setpoints typed at 5 Hz and the
//! vehicle flying along its heading, `long NAV_LAND` to the ground and automatic disarm.
//!
//! The venv (`target/interop-venv-mavproxy`: pymavlink and MAVProxy, pinned) is made once;
//! without PyPI this test fails with pip's output rather than skip.

use rendezvous_tests::process::VehicleProcess;
use rendezvous_tests::python;
use serde_json::Value;
use std::time::Duration;

/// The session takes about 25 s, half of it MAVProxy waiting for MAVFTP.
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(100);
const SPEED: &str = "2";
/// What the session checks, in order; all must pass.
const CHECKS: [&str; 8] = [
    "connects_and_reports_posctl",
    "receives_every_parameter",
    "param_set_and_show",
    "offboard_refused_without_setpoints",
    "arm_throttle",
    "do_set_mode_takeoff_then_loiter_at_mis_takeoff_alt",
    "offboard_by_do_set_mode_with_velocity_stream",
    "nav_land_lands_and_disarms",
];

#[test]
fn a_mavproxy_session_connects_reads_parameters_and_flies() {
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
    let lines = run.json_lines();
    let results: Vec<&Value> = lines.iter().filter(|l| l.get("name").is_some()).collect();
    let passed: Vec<&str> =
        results.iter().filter(|r| r["ok"] == true).filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(
        passed,
        CHECKS,
        "MAVProxy session: {} of {} checks passed\n{}\n--- stderr (MAVProxy's transcript) ---\n{}",
        passed.len(),
        CHECKS.len(),
        results.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success("mavproxy_session.py");
    let version = lines.iter().find_map(|l| l["mavproxy"].as_str().map(str::to_owned));
    let params = &results[1]["detail"];
    assert!(params["received"].as_u64().unwrap() >= 10, "{params}");
    eprintln!(
        "MAVProxy {} session at speed {SPEED}: {} checks passed in {:.1} s",
        version.as_deref().unwrap_or("?"),
        passed.len(),
        run.elapsed.as_secs_f64()
    );
    for r in &results {
        eprintln!("  {r}");
    }
}
