//! Interoperability with MAVSDK's own client code: `tests/interop/mavsdk_checks.py` flies
//! `vehicle` processes with PyPI `mavsdk` (the native binding over libcmavsdk), as a MAVSDK
//! application flies PX4 SITL: MAVSDK listens on `udpin://127.0.0.1:PORT` and each vehicle
//! pushes its API link there (`--api-target`).
//!
//! `mavsdk_grpc_checks.py` flies one with the classic gRPC API (PyPI `mavsdk-grpc`, module
//! `mavsdk_grpc`) through its bundled `mavsdk_server`.
//!
//! The venvs (`target/interop-venv-mavsdk`, `target/interop-venv-mavsdk-grpc`, pinned) are
//! made once; without PyPI these tests fail with pip's output rather than skip.

use rendezvous_tests::load;
use rendezvous_tests::process::{VehicleProcess, free_udp_port, row_spawn_m};
use rendezvous_tests::python::{self, ScriptRun};
use serde_json::Value;
use std::net::TcpListener;
use std::time::Duration;

/// The longest one run may take (they take 8 to 20 s).
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(100);
/// Sim seconds per wall second for the vehicles (and the script's waits).
const SPEED: &str = "2";

/// Runs the script's `group` against `vehicles`, all pushing to one MAVSDK port; asserts
/// every check but the known deviations passed and returns the results.
fn run_group(group: &str, instances: &[u8]) -> Vec<Value> {
    run_group_with(group, instances, &[])
}

/// [`run_group`] with `extra` arguments for the script.
fn run_group_with(group: &str, instances: &[u8], extra: &[String]) -> Vec<Value> {
    let env = python::mavsdk();
    let port = free_udp_port();
    let target = format!("127.0.0.1:{port}");
    let vehicles = VehicleProcess::spawn_in_a_row(instances, SPEED, "api", &target);
    let mut args = vec!["--port".to_string(), port.to_string(), "--speed".into(), SPEED.into()];
    args.extend(["--group".into(), group.into()]);
    for v in &vehicles {
        args.extend(["--sysid".into(), v.system_id.to_string()]);
    }
    args.extend(extra.iter().cloned());
    let run: ScriptRun = env.run_script("mavsdk_checks.py", &args, SCRIPT_TIMEOUT);
    drop(vehicles);
    let lines = run.json_lines();
    let version = lines.iter().find_map(|l| l["mavsdk_version"].as_str().map(str::to_owned));
    let results: Vec<&Value> = lines.iter().filter(|l| l.get("name").is_some()).collect();
    let failed: Vec<&&Value> =
        results.iter().filter(|r| r["ok"] != true && r.get("xfail").is_none()).collect();
    assert!(
        failed.is_empty() && !results.is_empty(),
        "MAVSDK group {group}: {} of {} checks failed:\n{}\n--- stderr ---\n{}",
        failed.len(),
        results.len(),
        failed.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success(&format!("mavsdk_checks.py --group {group}"));
    let known: Vec<&&Value> = results.iter().filter(|r| r.get("xfail").is_some()).collect();
    eprintln!(
        "interop: MAVSDK {} group {group} with {} vehicle(s) at speed {SPEED}: {} checks passed in {:.1} s",
        version.as_deref().unwrap_or("?"),
        instances.len(),
        results.len() - known.len(),
        run.elapsed.as_secs_f64()
    );
    for r in &results {
        eprintln!("  {r}");
    }
    for r in &known {
        let state = if r["ok"] == true { "XPASS (drop its xfail)" } else { "xfail" };
        eprintln!("  {state}: {}: {}\n    {}", r["name"], r["xfail"], r["detail"]);
    }
    results.into_iter().cloned().collect()
}

fn check<'a>(results: &'a [Value], name: &str) -> &'a Value {
    results.iter().find(|r| r["name"] == name).unwrap_or_else(|| panic!("no check {name}"))
}

/// One vehicle: discovered as a PX4 multicopter, `health_all_ok` within 5 s, MIS_TAKEOFF_ALT
/// by Param and Action, a MissionRaw upload and download of four items (the same items back)
/// and a Geofence upload (an inclusion polygon and an exclusion circle, five FENCE items),
/// arm → takeoff (TAKEOFF, then HOLD at the altitude, IN_AIR) → land
/// (LAND, on the ground, disarmed); then offboard: start() refused without a setpoint, an
/// initial pos+vel+acc setpoint, OFFBOARD, a climb and a 1.5 m square of held corners, and a
/// circle streamed with velocity and acceleration feed-forward, followed within 22 cm; then
/// set_position_global (a climb above home, 2 m north by latitude) and set_attitude (10° of
/// roll held) in OFFBOARD, and land.
#[test]
fn mavsdk_flies_takeoff_land_and_offboard() {
    let _light = load::light();
    let results = run_group("flight", &[0]);
    let mission = &check(&results, "mission_raw_upload_download_round_trip")["detail"]["1"];
    assert_eq!(mission["commands"], serde_json::json!([22, 16, 16, 20]), "{mission}");
    let fence = &check(&results, "geofence_upload")["detail"]["1"];
    assert_eq!(fence["commands"], serde_json::json!([5001, 5001, 5001, 5001, 5004]), "{fence}");
    let flight = &check(&results, "arm_takeoff_hold_land")["detail"]["1"];
    let modes: Vec<&str> = flight["modes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(modes.ends_with(&["TAKEOFF", "HOLD", "LAND"]), "{flight}");
    let offboard = &check(&results, "offboard_pos_vel_acc_pattern")["detail"]["1"];
    let worst_m = offboard["circle_worst_error_m"].as_f64().unwrap();
    eprintln!("interop: MAVSDK's circle followed within {:.1} cm", worst_m * 100.0);
    // Measured 5.2 to 7.3 cm in five runs at speed 2 beside other tests (MAVSDK streams at 20 Hz of
    // wall time, 10 Hz of sim time, and reads telemetry as it comes); 3x.
    assert!(worst_m < 0.22, "{offboard}");
    assert!(offboard["modes"].as_array().unwrap().iter().any(|m| m == "OFFBOARD"), "{offboard}");
    // docs/interop.md item 27: set_position_global and set_attitude flown in OFFBOARD.
    let targets = &check(&results, "offboard_global_and_attitude")["detail"]["1"];
    eprintln!("interop: MAVSDK global and attitude setpoints: {targets}");
    assert!((targets["roll_deg"].as_f64().unwrap() - 10.0).abs() < 1.0, "{targets}");
}

/// MAVSDK's Action calls for PX4's navigation modes (docs/interop.md items 22, 25, 26):
/// takeoff before arming, goto_location, set_current_speed, return_to_launch.
#[test]
fn mavsdk_flies_goto_speed_change_and_return_to_launch() {
    let _light = load::light();
    let results = run_group("navigation", &[0]);
    let rtl = &check(&results, "return_to_launch")["detail"];
    let modes: Vec<&str> = rtl["modes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(modes.ends_with(&["RETURN_TO_LAUNCH"]), "{rtl}");
    let speed = check(&results, "set_current_speed")["detail"]["mean_mps"].as_f64().unwrap();
    assert!((speed - 1.5).abs() < 0.1, "{speed}");
}

/// MAVSDK's Mission plugin (docs/interop.md items 23 and 24): upload_mission of a takeoff
/// and three waypoints, start_mission, subscribe_mission_progress to the end (4 of 4, each
/// waypoint passed within its 1 m acceptance radius, HOLD at the last); then Action's
/// return_to_launch lands at home and disarms.
#[test]
fn mavsdk_uploads_and_flies_a_mission_then_returns_to_launch() {
    let _light = load::light();
    let results = run_group("mission", &[0]);
    let mission = &check(&results, "mission_upload_start_and_progress")["detail"];
    let progress: Vec<i64> =
        mission["progress"].as_array().unwrap().iter().filter_map(|p| p[0].as_i64()).collect();
    assert_eq!(progress.last(), Some(&4), "{mission}");
    assert!(progress.windows(2).all(|w| w[0] <= w[1]), "{mission}");
    let modes: Vec<&str> = mission["modes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(modes.ends_with(&["MISSION", "HOLD"]), "{mission}");
    let rtl = &check(&results, "return_to_launch")["detail"];
    let modes: Vec<&str> = rtl["modes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(modes.ends_with(&["RETURN_TO_LAUNCH"]), "{rtl}");
    let landed = rtl["landed_ned"].as_array().unwrap();
    let (north_m, east_m) = (landed[0].as_f64().unwrap(), landed[1].as_f64().unwrap());
    assert!(north_m.hypot(east_m) < 0.5, "{rtl}");
}

/// Three instances pushing to one MAVSDK: each is its own system (ids 1, 2, 3), healthy, and
/// takes commands meant for it alone (system 2 arms and takes off while 1 and 3, armed, stay
/// on the ground by their own telemetry; then they follow, and all land).
#[test]
fn mavsdk_sees_three_vehicles_under_their_own_system_ids() {
    let _light = load::light();
    let results = run_group("several", &[0, 1, 2]);
    let found = check(&results, "discovered_each_under_its_sysid")["detail"].as_object().unwrap();
    let mut ids: Vec<&String> = found.keys().collect();
    ids.sort();
    assert_eq!(ids, ["1", "2", "3"]);
    let one = &check(&results, "takeoff_of_one_moves_only_it")["detail"];
    assert_eq!(one["flown"], 2, "{one}");
    let stayed: Vec<&String> = one["stayed_z_m"].as_object().unwrap().keys().collect();
    assert_eq!(stayed, ["1", "3"], "{one}");
    assert_eq!(check(&results, "several_fly_independently")["ok"], true);
}

/// docs/interop.md item 21: three vehicles spawned 3 m apart each report from their own boot
/// point, as PX4's EKF does: MAVSDK's `position_velocity_ned` about zero at spawn, and
/// `get_gps_global_origin` each spawn point's geodetic position (the script derives it from
/// the world origin with the great-circle formulas).
#[test]
fn mavsdk_sees_each_vehicle_in_its_own_local_frame() {
    let _light = load::light();
    let instances = [0, 1, 2];
    let mut extra = Vec::new();
    for i in instances {
        let [x, y, z] = row_spawn_m(i);
        extra.extend(["--spawn-m".to_string(), format!("{x},{y},{z}")]);
    }
    // The vehicles' default origin: PX4 SITL's home.
    extra.extend(["--world-origin".to_string(), "47.397742,8.545594,488".to_string()]);
    let results = run_group_with("frames", &instances, &extra);
    let frames = check(&results, "each_in_its_own_local_frame")["detail"].as_object().unwrap();
    assert_eq!(frames.len(), 3, "{frames:?}");
    let longitudes: Vec<f64> = frames.values().map(|f| f["origin"][1].as_f64().unwrap()).collect();
    assert!(longitudes.windows(2).all(|w| w[0] != w[1]), "three distinct origins: {longitudes:?}");
}

/// The classic gRPC API and `mavsdk_server`, on a free port (it serves gRPC on every
/// interface, `*:PORT`, with no option to bind loopback only; it sends MAVLink only to the
/// loopback vehicle): connection state, `health_all_ok` within 5 s,
/// arm → takeoff → HOLD at the takeoff altitude → land and disarm; offboard with
/// pos+vel+acc setpoints to two points (within 0.1 m), land.
#[test]
fn mavsdk_grpc_and_mavsdk_server_fly_one_vehicle() {
    let _light = load::light();
    let env = python::mavsdk_grpc();
    let port = free_udp_port();
    let grpc_port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback TCP port")
        .port();
    let target = format!("127.0.0.1:{port}");
    let vehicle = VehicleProcess::spawn(&["--speed", SPEED, "--api-target", &target]);
    let args: Vec<String> = [
        "--port",
        &port.to_string(),
        "--grpc-port",
        &grpc_port.to_string(),
        "--sysid",
        &vehicle.system_id.to_string(),
        "--speed",
        SPEED,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let run = env.run_script("mavsdk_grpc_checks.py", &args, SCRIPT_TIMEOUT);
    drop(vehicle);
    let results: Vec<Value> = run.json_lines().into_iter().filter(|l| l.get("name").is_some()).collect();
    let passed = results.iter().filter(|r| r["ok"] == true).count();
    assert!(
        passed == 4 && results.len() == 4,
        "mavsdk-grpc: {passed} of 4 checks passed\n{}\n--- stderr ---\n{}",
        results.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success("mavsdk_grpc_checks.py");
    eprintln!(
        "interop: mavsdk-grpc (mavsdk_server) at speed {SPEED}: {passed} checks passed in {:.1} s",
        run.elapsed.as_secs_f64()
    );
    for r in &results {
        eprintln!("  {r}");
    }
}
