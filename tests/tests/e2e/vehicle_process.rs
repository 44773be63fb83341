//! The `vehicle` binary over loopback UDP, as a ground station sees it: its links, pacing,
//! peers and process life. The sim's behaviour in depth is tested without sockets in the
//! vehicle crate; here each test checks what only a real process can show.

use mavlink::dialects::common::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, MISSION_REQUEST_LIST_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage,
    MavMissionType, MavModeFlag, MavParamType, MavProtocolCapability, MavResult, MavSeverity, MavState,
    MavType, PARAM_REQUEST_LIST_DATA, PARAM_SET_DATA, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA, SYS_STATUS_DATA,
};
use mavlink::{MavlinkVersion, MessageData};
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::command::COMMAND_ACK_ID;
use rendezvous_common::proto::mask::masks;
use rendezvous_ground::link::{
    self, AUTOPILOT_COMPONENT_ID, GROUND_COMPONENT_ID, GROUND_SYSTEM_ID, VehicleMessage,
};
use rendezvous_tests::gcs::{TestGcs, set_mode_params};
use rendezvous_tests::load;
use rendezvous_tests::process::{VehicleProcess, binary};
use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::time::Duration;

const ARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
const TAKEOFF: u16 = MavCmd::MAV_CMD_NAV_TAKEOFF as u16;
const LAND: u16 = MavCmd::MAV_CMD_NAV_LAND as u16;
const SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
const REQUEST_MESSAGE: u16 = MavCmd::MAV_CMD_REQUEST_MESSAGE as u16;
/// A command number MAVLink does not define.
const UNKNOWN_COMMAND: u16 = 31_999;
const ACCEPTED: u8 = MavResult::MAV_RESULT_ACCEPTED as u8;
const TEMPORARILY_REJECTED: u8 = MavResult::MAV_RESULT_TEMPORARILY_REJECTED as u8;
const UNSUPPORTED: u8 = MavResult::MAV_RESULT_UNSUPPORTED as u8;
/// PX4's custom modes (the numbers are checked against PX4's in
/// `rendezvous_common::proto::mode`'s tests).
const POSCTL: u32 = Px4Mode::Posctl.custom_mode();
const OFFBOARD: u32 = Px4Mode::Offboard.custom_mode();
const AUTO_LOITER: u32 = Px4Mode::AutoLoiter.custom_mode();

fn nan7() -> [f32; 7] {
    [f32::NAN; 7]
}

fn heartbeat(
    frame: &rendezvous_common::proto::wire::Frame,
) -> Option<mavlink::dialects::common::HEARTBEAT_DATA> {
    match &frame.message {
        Some(MavMessage::HEARTBEAT(h)) => Some(h.clone()),
        _ => None,
    }
}

#[tokio::test]
async fn heartbeat_and_telemetry_arrive_at_their_rates_in_mavlink_2() {
    // Rates and frames per datagram, which a busy machine changes: alone.
    let _heavy = load::heavy();
    let vehicle = VehicleProcess::spawn(&[]);
    let gcs = TestGcs::bind().await;
    gcs.hello(vehicle.gcs).await;
    // Skip the first half second: the vehicle learns of us with our hello.
    gcs.collect(Duration::from_millis(500)).await;
    let window = Duration::from_secs(4);
    let datagrams_before = gcs.stats().datagrams_received;
    let frames = gcs.collect(window).await;
    let datagrams = gcs.stats().datagrams_received - datagrams_before;
    let from_vehicle: Vec<_> =
        frames.iter().filter(|(from, _)| *from == vehicle.gcs).map(|(_, f)| f).collect();
    // What one wake-up produces leaves in one datagram: the four 50 Hz streams fall due at
    // the same step, so a datagram carries four frames or more on average.
    let seconds = window.as_secs_f64();
    println!(
        "telemetry: {:.1} frames/s in {:.1} datagrams/s ({:.2} frames per datagram)",
        from_vehicle.len() as f64 / seconds,
        datagrams as f64 / seconds,
        from_vehicle.len() as f64 / datagrams as f64
    );
    assert!(
        from_vehicle.len() as f64 >= 3.5 * datagrams as f64,
        "{} frames in {datagrams} datagrams",
        from_vehicle.len()
    );

    let count = |id: u32| from_vehicle.iter().filter(|f| f.message_id == id).count() as f64;
    let heartbeats = count(HEARTBEAT_DATA::ID);
    assert!((3.0..=5.0).contains(&heartbeats), "{heartbeats} heartbeats in {seconds} s");
    for (id, rate_hz) in [
        (LOCAL_POSITION_NED_DATA::ID, 50.0),
        (ATTITUDE_DATA::ID, 50.0),
        (GLOBAL_POSITION_INT_DATA::ID, 50.0),
        (EXTENDED_SYS_STATE_DATA::ID, 5.0),
        (SYS_STATUS_DATA::ID, 1.0),
    ] {
        let measured = count(id) / seconds;
        assert!(
            (measured - rate_hz).abs() <= 0.1 * rate_hz + 0.5,
            "message {id}: {measured} Hz, expected {rate_hz}"
        );
    }

    // docs/interop.md 1: MAVLink 2 from S/C, sequence up by one frame to frame.
    assert!(from_vehicle.iter().all(|f| f.version == MavlinkVersion::V2));
    assert!(from_vehicle.iter().all(|f| link::from_autopilot(f, vehicle.system_id)));
    for pair in from_vehicle.windows(2) {
        assert_eq!(pair[1].sequence, pair[0].sequence.wrapping_add(1), "a gap in the sequence");
    }
    // docs/interop.md 2: a disarmed PX4 quadrotor in POSCTL.
    let h = from_vehicle.iter().find_map(|f| heartbeat(f)).unwrap();
    assert_eq!((h.mavtype, h.autopilot), (MavType::MAV_TYPE_QUADROTOR, MavAutopilot::MAV_AUTOPILOT_PX4));
    assert_eq!((h.base_mode, h.custom_mode), (MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL));
    assert_eq!((h.system_status, h.mavlink_version), (MavState::MAV_STATE_STANDBY, 3));
}

#[tokio::test]
async fn push_targets_get_telemetry_without_speaking_first() {
    let _light = load::light();
    let gcs = TestGcs::bind().await;
    let target = gcs.local_addr().to_string();
    let vehicle = VehicleProcess::spawn(&["--api-target", &target]);
    let h = gcs
        .wait_for(Duration::from_secs(3), |from, f| if from == vehicle.api { heartbeat(f) } else { None })
        .await;
    assert!(h.is_some(), "no heartbeat pushed to the API target");
}

#[tokio::test]
async fn arms_takes_off_to_the_takeoff_altitude_lands_and_disarms() {
    let _light = load::light();
    // Three times real time: the whole flight takes a few wall seconds.
    let vehicle = VehicleProcess::spawn(&["--speed", "3"]);
    let gcs = TestGcs::bind().await;
    let to = vehicle.gcs;
    let id = vehicle.system_id;

    // QGroundControl's order: NAV_TAKEOFF while disarmed selects AUTO.TAKEOFF, arming climbs.
    let ack = gcs.command(to, id, TAKEOFF, nan7()).await.expect("takeoff acknowledged");
    assert_eq!(ack.result, ACCEPTED, "takeoff while disarmed");
    let ack = gcs.command(to, id, ARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await.expect("arm acknowledged");
    assert_eq!(ack.result, ACCEPTED);
    assert_eq!(
        (ack.target_system, ack.target_component),
        (GROUND_SYSTEM_ID, GROUND_COMPONENT_ID),
        "the ACK is addressed to its sender"
    );

    // AUTO.LOITER at MIS_TAKEOFF_ALT (2.5 m) within 20 s of sim time.
    let hovering = gcs
        .wait_message(to, Duration::from_secs(8), |m| match m {
            MavMessage::HEARTBEAT(h) if h.custom_mode == AUTO_LOITER => Some(()),
            _ => None,
        })
        .await;
    assert!(hovering.is_some(), "never reached AUTO.LOITER");
    // Let the climb settle (3 s of sim time), then read the height above home.
    gcs.collect(Duration::from_secs(1)).await;
    let altitude_m = gcs
        .wait_message(to, Duration::from_secs(2), |m| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some(g.relative_alt as f64 / 1000.0),
            _ => None,
        })
        .await
        .unwrap();
    assert!((altitude_m - 2.5).abs() <= 0.1, "hovering at {altitude_m} m");

    let ack = gcs.command(to, id, LAND, nan7()).await.expect("land acknowledged");
    assert_eq!(ack.result, ACCEPTED);
    let disarmed = gcs
        .wait_message(to, Duration::from_secs(10), |m| match m {
            MavMessage::HEARTBEAT(h) if !h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) => {
                Some(())
            }
            _ => None,
        })
        .await;
    assert!(disarmed.is_some(), "never disarmed after landing");
}

fn hold_setpoint(time_boot_ms: u32, target: u8) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: 0.0,
        y: 0.0,
        z: -1.0,
        type_mask: PositionTargetTypemask::from_bits_retain(masks::POSITION_YAW),
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    })
}

#[tokio::test]
async fn offboard_needs_a_setpoint_stream_and_falls_back_when_it_stops() {
    let _light = load::light();
    let vehicle = VehicleProcess::spawn(&[]);
    let gcs = TestGcs::bind().await;
    let (to, id) = (vehicle.gcs, vehicle.system_id);
    let offboard = set_mode_params(Px4Mode::Offboard);

    let ack = gcs.command(to, id, SET_MODE, offboard).await.unwrap();
    assert_eq!(ack.result, TEMPORARILY_REJECTED, "OFFBOARD without setpoints");

    assert_eq!(gcs.command(to, id, ARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await.unwrap().result, ACCEPTED);
    for k in 0..12 {
        gcs.send(to, &hold_setpoint(k * 50, id)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let ack = gcs.command(to, id, SET_MODE, offboard).await.unwrap();
    assert_eq!(ack.result, ACCEPTED, "OFFBOARD with a 20 Hz stream");
    // Keep streaming for a second: the heartbeat shows OFFBOARD.
    let mut saw_offboard = false;
    for k in 12..32 {
        gcs.send(to, &hold_setpoint(k * 50, id)).await;
        saw_offboard |= gcs
            .wait_message(to, Duration::from_millis(50), |m| match m {
                MavMessage::HEARTBEAT(h) if h.custom_mode == OFFBOARD => Some(()),
                _ => None,
            })
            .await
            .is_some();
    }
    assert!(saw_offboard, "the heartbeat never showed OFFBOARD");

    // Stop: after COM_OF_LOSS_T (1 s) the vehicle leaves OFFBOARD and says so.
    let warning = gcs
        .wait_message(to, Duration::from_secs(3), |m| match m {
            MavMessage::STATUSTEXT(t) if (t.severity as u8) <= MavSeverity::MAV_SEVERITY_WARNING as u8 => {
                Some(t.text.to_str().unwrap_or("").to_owned())
            }
            _ => None,
        })
        .await;
    assert!(warning.is_some(), "no warning on setpoint loss");
    let left = gcs
        .wait_message(to, Duration::from_secs(2), |m| match m {
            MavMessage::HEARTBEAT(h) if h.custom_mode != OFFBOARD => Some(h.custom_mode),
            _ => None,
        })
        .await;
    assert!(left.is_some(), "still in OFFBOARD after the stream stopped");
}

#[tokio::test]
async fn the_whole_parameter_list_arrives_and_a_set_is_echoed() {
    let _light = load::light();
    let vehicle = VehicleProcess::spawn(&[]);
    let gcs = TestGcs::bind().await;
    let (to, id) = (vehicle.gcs, vehicle.system_id);
    gcs.send(
        to,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: id,
            target_component: AUTOPILOT_COMPONENT_ID,
        }),
    )
    .await;
    let mut indices = BTreeSet::new();
    let mut count = None;
    let mut names = BTreeSet::new();
    let _ = gcs
        .wait_message(to, Duration::from_secs(2), |m| {
            if let MavMessage::PARAM_VALUE(p) = m {
                count = Some(p.param_count);
                indices.insert(p.param_index);
                names.insert(p.param_id.to_str().unwrap_or("").to_owned());
            }
            count.filter(|&n| indices.len() == usize::from(n)).map(|_| ())
        })
        .await;
    let count = count.expect("PARAM_VALUE arrived");
    assert_eq!(indices, (0..count).collect::<BTreeSet<_>>(), "every index once, within 2 s");
    for required in ["MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "SYS_AUTOSTART"] {
        assert!(names.contains(required), "{required} missing from {names:?}");
    }

    gcs.send(
        to,
        &MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 3.5,
            target_system: id,
            target_component: AUTOPILOT_COMPONENT_ID,
            param_id: "MIS_TAKEOFF_ALT".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
    )
    .await;
    let echoed = gcs
        .wait_message(to, Duration::from_secs(2), |m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str().unwrap_or("") == "MIS_TAKEOFF_ALT" => {
                Some(p.param_value)
            }
            _ => None,
        })
        .await;
    assert_eq!(echoed, Some(3.5));
}

#[tokio::test]
async fn missions_unknown_commands_and_autopilot_version_are_answered() {
    let _light = load::light();
    let vehicle = VehicleProcess::spawn(&[]);
    let gcs = TestGcs::bind().await;
    let (to, id) = (vehicle.gcs, vehicle.system_id);
    for mission_type in [MavMissionType::MAV_MISSION_TYPE_MISSION, MavMissionType::MAV_MISSION_TYPE_FENCE] {
        gcs.send(
            to,
            &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system: id,
                target_component: AUTOPILOT_COMPONENT_ID,
                mission_type,
            }),
        )
        .await;
        let count = gcs
            .wait_message(to, Duration::from_secs(2), |m| match m {
                MavMessage::MISSION_COUNT(c) => Some((c.count, c.mission_type)),
                _ => None,
            })
            .await;
        assert_eq!(count, Some((0, mission_type)));
    }

    let ack =
        gcs.command(to, id, UNKNOWN_COMMAND, [0.0; 7]).await.expect("an unknown command is acknowledged");
    assert_eq!(ack.result, UNSUPPORTED);

    let autopilot_version = AUTOPILOT_VERSION_DATA::ID as f32;
    let ack = gcs
        .command(to, id, REQUEST_MESSAGE, [autopilot_version, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .await
        .unwrap();
    assert_eq!(ack.result, ACCEPTED);
    let version = gcs
        .wait_message(to, Duration::from_secs(2), |m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some((v.capabilities, v.flight_sw_version)),
            _ => None,
        })
        .await
        .expect("AUTOPILOT_VERSION");
    // MAV_PROTOCOL_CAPABILITY: MISSION_INT, COMMAND_INT, PARAM_ENCODE_BYTEWISE,
    // SET_POSITION_TARGET_LOCAL_NED, MAVLINK2; and no FTP.
    for capability in [
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ] {
        assert!(version.0.contains(capability), "capability {capability:?} missing");
    }
    assert!(
        !version.0.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_FTP),
        "FTP must not be offered"
    );
    assert!(version.1 >= (1 << 24 | 15 << 16), "flight_sw_version {:#x}", version.1);
}

#[tokio::test]
async fn two_vehicles_push_to_one_gcs_port_and_each_obeys_only_its_own_commands() {
    let _light = load::light();
    let gcs = TestGcs::bind().await;
    let port = gcs.local_addr().to_string();
    let first = VehicleProcess::spawn(&["--instance", "0", "--gcs-target", &port]);
    let second = VehicleProcess::spawn(&["--instance", "1", "--gcs-target", &port]);
    assert_eq!((first.system_id, second.system_id), (1, 2));

    // Both heartbeats reach the one port.
    let mut seen = BTreeSet::new();
    let _ = gcs
        .wait_for(Duration::from_secs(3), |_, f| {
            if f.message_id == HEARTBEAT_DATA::ID {
                seen.insert(f.system_id);
            }
            (seen.len() == 2).then_some(())
        })
        .await;
    assert_eq!(seen, BTreeSet::from([1, 2]));

    // An ARM for system 2 sent to both vehicles: only vehicle 2 answers and arms.
    let arm = link::command(2, ARM, 0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    gcs.send(first.gcs, &arm).await;
    gcs.send(second.gcs, &arm).await;
    let frames = gcs.collect(Duration::from_millis(1500)).await;
    let acks_from = |addr: SocketAddr| {
        frames.iter().filter(|(from, f)| *from == addr && f.message_id == COMMAND_ACK_ID).count()
    };
    assert_eq!(acks_from(second.gcs), 1, "exactly one ACK from vehicle 2");
    assert_eq!(acks_from(first.gcs), 0, "vehicle 1 must ignore a command for system 2");
    let armed = |addr: SocketAddr| {
        frames.iter().rev().filter(|(from, _)| *from == addr).find_map(|(_, f)| match link::read(f) {
            Some(VehicleMessage::Heartbeat { armed, .. }) => Some(armed),
            _ => None,
        })
    };
    assert_eq!(armed(second.gcs), Some(true));
    assert_eq!(armed(first.gcs), Some(false));
}

#[test]
fn a_port_in_use_is_named_and_the_vehicle_exits_non_zero() {
    let _light = load::light();
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let output = std::process::Command::new(binary("vehicle"))
        .args(["--bind-ip", "127.0.0.1", "--gcs-port", &port, "--api-port", "0"])
        .args(["--gcs-target", "none", "--api-target", "none"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(&port) && stderr.contains("gcs"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn sigterm_ends_the_vehicle_cleanly() {
    let _light = load::light();
    let vehicle = VehicleProcess::spawn(&[]);
    std::thread::sleep(Duration::from_millis(300));
    let status = vehicle.terminate();
    assert!(status.success(), "{status:?}");
}

#[test]
fn bad_flags_are_refused_with_a_message() {
    let _light = load::light();
    for args in [
        &["--spawn", "1,2"][..],
        &["--model", "no-such-model"],
        &["--speed", "0"],
        &["--origin", "95,0,0"],
        &["--local-origin", "home"],
    ] {
        let output = std::process::Command::new(binary("vehicle"))
            .args(["--bind-ip", "127.0.0.1", "--gcs-port", "0", "--api-port", "0"])
            .args(["--gcs-target", "none", "--api-target", "none"])
            .args(args)
            .output()
            .unwrap();
        assert!(!output.status.success(), "{args:?} accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("error"), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[tokio::test]
async fn a_message_interval_set_on_the_gcs_link_leaves_the_api_links_rate() {
    // Rates over a window, which a busy machine changes: alone.
    let _heavy = load::heavy();
    let vehicle = VehicleProcess::spawn(&[]);
    let (on_gcs, on_api) = (TestGcs::bind().await, TestGcs::bind().await);
    on_gcs.hello(vehicle.gcs).await;
    on_api.hello(vehicle.api).await;
    const SET_MESSAGE_INTERVAL: u16 = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16;
    let local_position = LOCAL_POSITION_NED_DATA::ID as f32;
    // 2 Hz on the GCS link only.
    let ack = on_gcs
        .command(
            vehicle.gcs,
            vehicle.system_id,
            SET_MESSAGE_INTERVAL,
            [local_position, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await
        .expect("acknowledged");
    assert_eq!(ack.result, ACCEPTED);
    let window = Duration::from_secs(3);
    let (gcs_frames, api_frames) = tokio::join!(on_gcs.collect(window), on_api.collect(window));
    let rate_hz =
        |frames: &[(SocketAddr, rendezvous_common::proto::wire::Frame)], from: SocketAddr, id: u32| {
            frames.iter().filter(|(sender, f)| *sender == from && f.message_id == id).count() as f64
                / window.as_secs_f64()
        };
    let odometry = mavlink::dialects::common::ODOMETRY_DATA::ID;
    let (gcs_hz, api_hz) = (
        rate_hz(&gcs_frames, vehicle.gcs, LOCAL_POSITION_NED_DATA::ID),
        rate_hz(&api_frames, vehicle.api, LOCAL_POSITION_NED_DATA::ID),
    );
    println!("LOCAL_POSITION_NED: GCS link {gcs_hz:.1} Hz, API link {api_hz:.1} Hz");
    // 2 Hz is 6 in 3 s, give or take the one at each end of the window.
    assert!((gcs_hz - 2.0).abs() <= 0.34, "GCS link: {gcs_hz} Hz");
    // The API link keeps its 50 Hz (the same 10 % + 0.5 Hz as the default-rate test).
    assert!((api_hz - 50.0).abs() <= 5.5, "API link: {api_hz} Hz");
    // PX4's onboard mode streams ODOMETRY at 30 Hz; its normal mode does not.
    assert!((rate_hz(&api_frames, vehicle.api, odometry) - 30.0).abs() <= 3.5);
    assert_eq!(rate_hz(&gcs_frames, vehicle.gcs, odometry), 0.0);
}
