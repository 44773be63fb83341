//! Interoperability with pymavlink's own client code: `tests/interop/pymavlink_checks.py`
//! checks every docs/interop.md item that can be seen from outside (1 to 19, 23, 25, 26, 28
//! and 29), one test per item, each against a vehicle of its own on free ports, so the items
//! run in parallel;
//! `pymavlink_own_ground.py` flies two vehicles as a user's own pymavlink ground would,
//! without ours; `qgc_replay.py` replays QGroundControl's connect sequence and Fly view.
//!
//! Each item test prints `interop: item N (title) checked` with the checks it ran; the last
//! one to finish also prints how many of the 24 items the run checked. The venv
//! (pymavlink from PyPI, pinned) is made once under `target/interop-venv`; without PyPI
//! these tests fail with pip's output rather than skip.

use mavlink::dialects::common::MavLandedState;
use rendezvous_common::proto::Px4Mode;
use rendezvous_tests::load;
use rendezvous_tests::process::VehicleProcess;
use rendezvous_tests::python::{self, PythonEnv};
use serde_json::Value;
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// The longest one item's run may take (they take 2 to 40 s).
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(150);
/// Flying items run at three times real time (`--speed`); the script scales its waits.
const FAST: &str = "3";
/// docs/interop.md items 1 to 19, 23, 25, 26, 28 and 29, all checked here.
const ITEMS: usize = 24;
/// Items checked so far by this run.
static ITEMS_CHECKED: AtomicUsize = AtomicUsize::new(0);

/// How one docs/interop.md item is checked: its title, the protocol versions the script speaks
/// to the vehicle (one run each, MAVLink 1 as pymavlink and QGC start), and the speed.
struct Item {
    number: u64,
    title: &'static str,
    mavlink: &'static [u8],
    speed: &'static str,
}

/// Runs the script's checks for `item` against a fresh vehicle, once per protocol version,
/// and asserts that every planned check ran and passed.
fn check_item(item: Item) {
    let env: PythonEnv = python::pymavlink();
    let mut summary = Vec::new();
    for &mavlink in item.mavlink {
        let vehicle = VehicleProcess::spawn(&["--speed", item.speed]);
        let args: Vec<String> = [
            "--gcs",
            &vehicle.gcs.to_string(),
            "--api",
            &vehicle.api.to_string(),
            "--sysid",
            &vehicle.system_id.to_string(),
            "--item",
            &item.number.to_string(),
            "--mavlink",
            &mavlink.to_string(),
            "--speed",
            item.speed,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let run = env.run_script("pymavlink_checks.py", &args, SCRIPT_TIMEOUT);
        drop(vehicle);
        let lines = run.json_lines();
        let plan: Vec<String> = lines
            .iter()
            .find_map(|l| l.get("plan").and_then(|p| serde_json::from_value(p.clone()).ok()))
            .unwrap_or_default();
        let results: Vec<&Value> = lines.iter().filter(|l| l.get("name").is_some()).collect();
        let ran: Vec<&str> = results.iter().filter_map(|r| r["name"].as_str()).collect();
        let failed: Vec<&&Value> = results.iter().filter(|r| r["ok"] != true).collect();
        assert!(
            !plan.is_empty() && ran == plan && failed.is_empty(),
            "item {} ({}), MAVLink {mavlink}: planned {plan:?}, ran {ran:?}, {} failed:\n{}\n--- stderr ---\n{}",
            item.number,
            item.title,
            failed.len(),
            failed.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
            run.stderr
        );
        run.assert_success(&format!("pymavlink_checks.py --item {}", item.number));
        // At least one check of the item itself, not only the ones it builds on.
        let own = results.iter().filter(|r| r["item"].as_u64() == Some(item.number)).count();
        assert!(own > 0, "item {}: no check of its own in {ran:?}", item.number);
        summary.push(format!(
            "MAVLink {mavlink}: {} checks in {:.1} s",
            ran.len(),
            run.elapsed.as_secs_f64()
        ));
        for r in &results {
            eprintln!("  {r}");
        }
    }
    let done = ITEMS_CHECKED.fetch_add(1, Ordering::SeqCst) + 1;
    eprintln!(
        "interop: item {} ({}) checked with pymavlink at speed {}: {}",
        item.number,
        item.title,
        item.speed,
        summary.join("; ")
    );
    if done == ITEMS {
        eprintln!(
            "interop: pymavlink checked all {ITEMS} observable docs/interop.md items (1 to 19, 23, 25, 26, 28, 29)"
        );
    }
}

/// One test per docs/interop.md item: `item!(test_name, number, title, [versions], speed)`.
macro_rules! item {
    ($(#[$doc:meta])* $name:ident, $number:expr, $title:expr, $mavlink:expr, $speed:expr) => {
        $(#[$doc])*
        #[test]
        fn $name() {
            let _light = load::light();
            check_item(Item { number: $number, title: $title, mavlink: $mavlink, speed: $speed });
        }
    };
}

item!(
    /// Every frame MAVLink 2 from S/C with consecutive sequence numbers; a command and a PING
    /// in MAVLink 1 and in MAVLink 2 are both answered.
    item_01_mavlink2_out_v1_and_v2_in, 1, "MAVLink 2 out, v1 and v2 in, sequence", &[1, 2], "1"
);
item!(
    /// HEARTBEAT type, autopilot, base_mode, system_status, mavlink_version, PX4 custom mode
    /// as pymavlink reads it, and 1 Hz.
    item_02_heartbeat_fields_and_rate, 2, "HEARTBEAT fields and rate", &[1], "1"
);
item!(
    /// The default rate of every stream; SET_MESSAGE_INTERVAL to 5 Hz, off and back.
    item_03_default_rates_and_set_message_interval, 3, "default rates, SET_MESSAGE_INTERVAL", &[1], "1"
);
item!(
    /// SYS_STATUS sensor bits present, enabled and healthy; PREARM_CHECK cleared while arming
    /// would be refused.
    item_04_sys_status_bits_and_prearm_check, 4, "SYS_STATUS sensor bits, PREARM_CHECK", &[1], "1"
);
item!(
    /// GLOBAL_POSITION_INT against LOCAL_POSITION_NED and HOME_POSITION on the ground and
    /// hovering after a takeoff.
    item_05_global_position_matches_local, 5, "GLOBAL_POSITION_INT consistent with LOCAL_POSITION_NED", &[1], FAST
);
item!(
    /// Commands and parameter requests for another system or component are ignored;
    /// broadcasts are answered.
    item_06_target_filtering, 6, "target filtering", &[1], "1"
);
item!(
    /// A second GCS on the same port gets telemetry too.
    item_07_two_gcs_on_one_port, 7, "two GCS on one port", &[2], "1"
);
item!(
    /// One COMMAND_ACK within 100 ms addressed to the sender, COMMAND_LONG and COMMAND_INT;
    /// UNSUPPORTED for unknown commands; a resend acknowledged again and acted on once.
    item_08_one_ack_per_command, 8, "one ACK per command, UNSUPPORTED, resends", &[1, 2], "1"
);
item!(
    /// AUTOPILOT_VERSION by REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES, HOME_POSITION
    /// by REQUEST_MESSAGE, unsupported message requests UNSUPPORTED.
    item_09_autopilot_version_and_home_position, 9, "AUTOPILOT_VERSION, HOME_POSITION, unsupported requests", &[1], "1"
);
item!(
    /// Arming and disarming shown by the HEARTBEAT; a refused arming with a reason.
    item_10_arming_and_its_refusal, 10, "arming and its refusal", &[2], FAST
);
item!(
    /// Every PX4 mode by DO_SET_MODE: the ones a vehicle without RC or missions can fly
    /// accepted and shown, the rest refused with a reason; pymavlink's set_mode_px4.
    item_11_every_mode_by_do_set_mode, 11, "every PX4 mode by DO_SET_MODE", &[2], FAST
);
item!(
    /// NAV_TAKEOFF while disarmed, then arming: AUTO.TAKEOFF to AUTO.LOITER at MIS_TAKEOFF_ALT;
    /// NAV_LAND through LANDING to ON_GROUND and an automatic disarm.
    item_12_takeoff_land_and_auto_disarm, 12, "takeoff, land, auto-disarm", &[2], FAST
);
item!(
    /// PING with target 0 answered with its seq and time_usec, addressed to the sender.
    item_13_ping, 13, "PING", &[1], "1"
);
item!(
    /// OFFBOARD refused without setpoints and with stale ones, accepted with a stream and
    /// shown within 1 s; a restarted client with an earlier clock enters it too.
    item_14_offboard_entry_rules, 14, "OFFBOARD entry rules, a restarted client", &[2], FAST
);
item!(
    /// Type masks flown in LOCAL_NED: position and yaw, velocity and yaw, position, velocity,
    /// acceleration and yaw, acceleration alone, and position, velocity and yaw; velocity and
    /// yaw in BODY_NED (along the heading); a partial mask (x and y position alone) flown
    /// axis by axis. A force mask, a NaN and an unsupported frame refused without moving
    /// the vehicle.
    item_15_type_masks, 15, "type masks flown field by field, refused ones refused whole", &[2], FAST
);
item!(
    /// Setpoint loss in OFFBOARD after COM_OF_LOSS_T: COM_OBL_RC_ACT 0 (position hold),
    /// 5 (hold), 4 (land, then disarm) in the air and 7 (disarm) on the ground.
    item_16_setpoint_loss_failsafe, 16, "setpoint-loss failsafe", &[2], FAST
);
item!(
    /// PARAM_REQUEST_LIST count and indices within 2 s, reads by name and index, PARAM_SET
    /// echoed, integers bytewise.
    item_17_parameter_protocol, 17, "parameter protocol, bytewise integers", &[2], "1"
);
item!(
    /// MISSION_REQUEST_LIST, MISSION_ACK and MISSION_CLEAR_ALL for each mission type.
    item_18_mission_protocol, 18, "mission protocol per mission type", &[2], "1"
);
item!(
    /// No FTP capability; every MAVFTP request for us answered at once with a NAK that says
    /// why, others ignored.
    item_19_mavftp_nak, 19, "no MAVFTP: a NAK at once", &[1], "1"
);
item!(
    /// An old client's upload in float MISSION_ITEMs (asked for with MISSION_REQUEST once it
    /// sends them), downloaded the same way; a NaN latitude refused with INVALID_PARAM5_X.
    item_23_float_mission_items, 23, "mission transfers in the float form", &[2], "1"
);
item!(
    /// NAV_TAKEOFF disarmed then arm; a DO_REPOSITION 15 m away; NAV_RETURN_TO_LAUNCH: AUTO.RTL
    /// climbs to RTL_RETURN_ALT, lands at home (LANDING, then ON_GROUND) and disarms.
    item_25_return_to_launch, 25, "AUTO.RTL", &[2], FAST
);
item!(
    /// DO_REPOSITION (COMMAND_INT, relative altitude) refused without the change-mode flag,
    /// flown at a DO_CHANGE_SPEED speed to the point, then a pause with every field NaN.
    item_26_reposition_and_change_speed, 26, "DO_REPOSITION, DO_CHANGE_SPEED", &[2], FAST
);
item!(
    /// SET_MESSAGE_INTERVAL on the GCS link leaves the API link's rate (a second pymavlink
    /// connection, to the API link); GET_MESSAGE_INTERVAL answers per link.
    item_28_message_rates_per_link, 28, "message rates per link", &[2], "1"
);
item!(
    /// PROTOCOL_VERSION for MAV_CMD_REQUEST_PROTOCOL_VERSION; the setpoint capabilities
    /// claimed; SET_MODE acknowledged and acted on as DO_SET_MODE.
    item_29_protocol_version_capabilities_set_mode, 29, "PROTOCOL_VERSION, capabilities, SET_MODE", &[2], "1"
);

/// A user's own pymavlink ground flies instances 0 and 1 (system ids 1 and 2): arms both in
/// OFFBOARD, streams each its setpoints, reads their telemetry, lands them.
#[test]
fn a_pymavlink_ground_flies_two_vehicles_without_ours() {
    let _light = load::light();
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
        // docs/interop.md item 5 from a user's point of view: height above home = −z.
        let relative_alt = v["relative_alt_m"].as_f64().unwrap();
        assert!((relative_alt + reached[2]).abs() <= 0.1, "{v}");
        // OFFBOARD, then AUTO.LAND; landed → in air → landing → landed.
        let modes: Vec<u64> = serde_json::from_value(v["modes_seen"].clone()).unwrap();
        let (offboard, auto_land) = (Px4Mode::Offboard.custom_mode(), Px4Mode::AutoLand.custom_mode());
        assert!(modes.contains(&u64::from(offboard)) && modes.contains(&u64::from(auto_land)), "{v}");
        let states: Vec<u64> = serde_json::from_value(v["landed_states_seen"].clone()).unwrap();
        let on_ground = MavLandedState::MAV_LANDED_STATE_ON_GROUND as u64;
        assert_eq!(states.last(), Some(&on_ground), "{v}");
        uids.insert(v["uid"].as_u64().unwrap());
    }
    // docs/interop.md item 9: uid unique per instance; the two vehicles in one shared frame stand
    // 3 m apart in the world, so their GLOBAL_POSITION_INT differ.
    assert_eq!(uids.len(), 2, "uids {uids:?}");
    assert_ne!(vehicles[0]["lat_lon_1e7"], vehicles[1]["lat_lon_1e7"]);
    eprintln!(
        "pymavlink own ground: 2 vehicles armed, flown and landed in {:.1} s\n{}",
        run.elapsed.as_secs_f64(),
        vehicles.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("\n")
    );
}

/// The checks of `qgc_replay.py` that record a known deviation from PX4 (docs/interop.md,
/// "QGroundControl's connect and Fly view"): anything else must pass.
const QGC_KNOWN_DEVIATIONS: [&str; 2] = ["component_metadata", "parameter_download"];

/// QGroundControl's connect sequence and Fly-view actions (its 4.4 to 5.x sources), replayed message by message
/// (`qgc_replay.py`) on the vehicle's GCS link at speed 3: AUTOPILOT_VERSION, PROTOCOL_VERSION,
/// standard modes, component metadata, the parameter list, mission, fence and rally downloads,
/// then Takeoff, Pause, Go to, Change altitude, RTL, a second Takeoff and Land.
#[test]
fn qgroundcontrol_connect_and_fly_view_replay() {
    let _light = load::light();
    let env = python::pymavlink();
    let vehicle = VehicleProcess::spawn(&["--speed", FAST]);
    let args: Vec<String> = vec![
        "--gcs".into(),
        vehicle.gcs.to_string(),
        "--sysid".into(),
        vehicle.system_id.to_string(),
        "--speed".into(),
        FAST.into(),
    ];
    let run = env.run_script("qgc_replay.py", &args, SCRIPT_TIMEOUT);
    drop(vehicle);
    let lines = run.json_lines();
    let plan: Vec<String> = lines
        .iter()
        .find_map(|l| l.get("plan").and_then(|p| serde_json::from_value(p.clone()).ok()))
        .unwrap_or_default();
    let results: Vec<&Value> = lines.iter().filter(|l| l.get("name").is_some()).collect();
    let ran: Vec<&str> = results.iter().filter_map(|r| r["name"].as_str()).collect();
    let failed: Vec<&&Value> =
        results.iter().filter(|r| r["ok"] != true && r.get("xfail").is_none()).collect();
    assert!(
        plan.len() >= 15 && ran == plan && failed.is_empty(),
        "QGC replay: planned {plan:?}, ran {ran:?}, failed:\n{}\n--- stderr ---\n{}",
        failed.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("\n"),
        run.stderr
    );
    run.assert_success("qgc_replay.py");
    // Exactly the deviations docs/interop.md records: a new one fails, a fixed one is named.
    let known: Vec<&str> =
        results.iter().filter(|r| r.get("xfail").is_some()).filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(known, QGC_KNOWN_DEVIATIONS, "known deviations changed: update docs/interop.md");
    // Every step says which QGroundControl function it replays.
    for r in &results {
        let replays = r["detail"].get("replays").and_then(Value::as_str).unwrap_or("");
        assert!(replays.contains("::"), "no QGC function named: {r}");
    }
    eprintln!("interop: QGroundControl replay, {} steps in {:.1} s", ran.len(), run.elapsed.as_secs_f64());
    for r in &results {
        eprintln!("  {r}");
    }
}
