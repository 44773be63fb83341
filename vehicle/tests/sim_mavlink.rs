//! The sim's MAVLink behaviour, item by item of docs/interop.md: commands and their ACKs,
//! parameters, missions, PING, addressing, telemetry rates and consistency, and robustness
//! against arbitrary input.

mod harness;

use harness::*;
use mavlink::MessageData;
use mavlink::dialects::common::{
    AVAILABLE_MODES_DATA, COMMAND_INT_DATA, COMPONENT_METADATA_DATA, GPS_GLOBAL_ORIGIN_DATA,
    MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_REQUEST_LIST_DATA, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavMissionType, MavParamType, MavSysStatusSensor, PARAM_REQUEST_LIST_DATA,
    PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;
use proptest::prelude::*;
use rendezvous_common::proto::command::{COMMAND_INT_ID, COMMAND_LONG_ID};
use rendezvous_common::proto::mask::{bits, masks};
use rendezvous_common::proto::{CommandAck, CommandInt, Encoder, Px4Mode, RawMessage, decode_datagram};
use rendezvous_vehicle::local_origin::LocalOriginMode;
use rendezvous_vehicle::sim::{FORCE_ARM_MAGIC, cmd};
use rendezvous_vehicle::telemetry::ids;
use rendezvous_vehicle::{Destination, OutMessage, Outbound, Sim, SimConfig};
use std::sync::OnceLock;

fn only_mav(out: &[Outbound<Peer>]) -> Vec<(Destination<Peer>, MavMessage)> {
    out.iter()
        .filter_map(|o| match &o.message {
            OutMessage::Mav(m) => Some((o.to.clone(), m.clone())),
            OutMessage::Ack(_) => None,
        })
        .collect()
}

/// Messages of id `id` in one tick's output.
fn of_id(out: &[Outbound<Peer>], id: u32) -> Vec<(Destination<Peer>, MavMessage)> {
    only_mav(out).into_iter().filter(|(_, m)| mavlink::Message::message_id(m) == id).collect()
}

#[test]
fn every_command_gets_exactly_one_ack_echoing_it() {
    let mut h = Harness::default_vehicle();
    // Unknown to the crate (31999) and unknown to us (e.g. DO_SET_SERVO): UNSUPPORTED.
    for c in [31_999u16, MavCmd::MAV_CMD_DO_SET_SERVO as u16, 0, 65_535] {
        let ack = h.ack_of(command(c, [0.0; 7], 0));
        assert_eq!((ack.command, ack.result), (c, result::UNSUPPORTED));
        assert_eq!((ack.target_system, ack.target_component), (GCS_SYS, GCS_COMP), "addressed to the sender");
    }
    // Known ones through the crate's decoded COMMAND_LONG as well.
    let ack = h.ack_of(crate_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    assert_eq!((ack.command, ack.result), (cmd::COMPONENT_ARM_DISARM, result::ACCEPTED));
    // Several commands in one tick: one ack each, in order.
    let out = h.tick(vec![
        command(31_999, [0.0; 7], 0),
        disarm_cmd(false),
        command(cmd::REQUEST_MESSAGE, [ids::AUTOPILOT_VERSION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0),
    ]);
    let a = acks(&out);
    assert_eq!(
        a.iter().map(|a| (a.command, a.result)).collect::<Vec<_>>(),
        vec![
            (31_999, result::UNSUPPORTED),
            (cmd::COMPONENT_ARM_DISARM, result::ACCEPTED),
            (cmd::REQUEST_MESSAGE, result::ACCEPTED),
        ]
    );
}

#[test]
fn a_resend_is_acknowledged_again_but_acts_once() {
    let mut h = Harness::default_vehicle();
    let arm =
        |confirmation| command(cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], confirmation);
    assert_eq!(h.ack_of(arm(0)).result, result::ACCEPTED);
    assert_eq!(h.ack_of(disarm_cmd(false)).result, result::ACCEPTED);
    assert!(!h.sim.armed());
    // The ARM above, resent (its ACK was lost, say): acknowledged, not redone.
    let ack = h.ack_of(arm(1));
    assert_eq!((ack.command, ack.result), (cmd::COMPONENT_ARM_DISARM, result::ACCEPTED));
    assert!(!h.sim.armed(), "the resend did not arm again");
    // A refused command resent gets the same refusal.
    let unknown = h.ack_of(command(31_999, [1.0; 7], 0));
    assert_eq!(h.ack_of(command(31_999, [1.0; 7], 1)).result, unknown.result);
    // A new command (confirmation 0) acts.
    h.ack_of(arm(0));
    assert!(h.sim.armed());
    // A "resend" whose original never arrived acts.
    let mut fresh = Harness::default_vehicle();
    assert_eq!(fresh.ack_of(arm(2)).result, result::ACCEPTED);
    assert!(fresh.sim.armed());
}

#[test]
fn command_int_is_handled_like_command_long() {
    let mut h = Harness::default_vehicle();
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -1.0]));
    h.run_for(0.2);
    let m = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: 1.0,
        param2: 6.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        ..COMMAND_INT_DATA::DEFAULT
    });
    let ack = h.ack_of(msg(&m));
    assert_eq!((ack.command, ack.result), (cmd::DO_SET_MODE, result::ACCEPTED));
    assert_eq!(h.sim.mode(), Px4Mode::Offboard);
    // An unknown command number in a hand-built COMMAND_INT.
    let c = CommandInt {
        target_system: 1,
        target_component: 1,
        frame: 0,
        command: 31_999,
        current: 0,
        autocontinue: 0,
        params: [0.0; 4],
        x: 0,
        y: 0,
        z: 0.0,
    };
    let ack = h.ack_of(raw(COMMAND_INT_ID, c.to_payload().to_vec()));
    assert_eq!((ack.command, ack.result), (31_999, result::UNSUPPORTED));
}

#[test]
fn set_mode_follows_px4() {
    let mut h = Harness::default_vehicle();
    for (mode, want) in [
        (Px4Mode::AutoLoiter, result::ACCEPTED),
        (Px4Mode::Posctl, result::ACCEPTED),
        (Px4Mode::AutoLand, result::ACCEPTED),
        (Px4Mode::AutoTakeoff, result::ACCEPTED),
        (Px4Mode::Manual, result::TEMPORARILY_REJECTED),
        (Px4Mode::Stabilized, result::TEMPORARILY_REJECTED),
        (Px4Mode::Altctl, result::TEMPORARILY_REJECTED),
        (Px4Mode::Acro, result::TEMPORARILY_REJECTED),
        (Px4Mode::AutoMission, result::DENIED),
        (Px4Mode::AutoRtl, result::ACCEPTED),
        (Px4Mode::Offboard, result::TEMPORARILY_REJECTED),
    ] {
        let before = h.sim.mode();
        let out = h.send(mode_cmd(mode));
        let a = acks(&out);
        assert_eq!(a.len(), 1);
        assert_eq!(a[0].result, want, "{mode}");
        if want == result::ACCEPTED {
            assert_eq!(h.sim.mode(), mode);
        } else {
            assert_eq!(h.sim.mode(), before, "{mode} refused: mode unchanged");
            assert_eq!(statustexts(&out).len(), 1, "{mode}: the reason");
        }
    }
    // Not a custom mode, or nonsense: DENIED.
    assert_eq!(
        h.ack_of(command(cmd::DO_SET_MODE, [0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::DENIED
    );
    assert_eq!(
        h.ack_of(command(cmd::DO_SET_MODE, [1.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::DENIED
    );
    assert_eq!(h.ack_of(command(cmd::DO_SET_MODE, [f32::NAN; 7], 0)).result, result::DENIED);
    // ARM with param1 neither 0 nor 1.
    assert_eq!(
        h.ack_of(command(cmd::COMPONENT_ARM_DISARM, [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::DENIED
    );
}

#[test]
fn messages_for_other_systems_or_components_are_ignored() {
    let mut h = Harness::default_vehicle();
    for (sys, comp) in [(2, 1), (2, 0), (1, 190), (0, 100), (255, 1)] {
        let out =
            h.send(command_to(sys, comp, cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
        assert!(acks(&out).is_empty(), "({sys}, {comp})");
        assert!(!h.sim.armed());
        let out = h.send(msg(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: sys,
            target_component: comp,
        })));
        assert!(of_id(&out, PARAM_VALUE_DATA::ID).is_empty(), "({sys}, {comp}) param list");
    }
    // Broadcast (0, 0) and exact (1, 1) are ours.
    for (sys, comp) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
        let out = h.send(command_to(sys, comp, 31_999, [0.0; 7], 0));
        assert_eq!(acks(&out).len(), 1, "({sys}, {comp})");
    }
    // Setpoints for another vehicle do not feed our stream.
    for i in 0..20 {
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut d) = hold_ned(i * 20, [0.0, 0.0, -1.0]) else {
            unreachable!()
        };
        d.target_system = 2;
        h.send(msg(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)));
    }
    assert!(h.sim.autopilot().offboard().last_setpoint().is_none());
    // Frames that claim to come from us are dropped.
    let out = h.send(msg_from(
        GCS,
        1,
        1,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
    ));
    assert!(of_id(&out, PARAM_VALUE_DATA::ID).is_empty());
}

#[test]
fn parameter_list_read_set() {
    let mut h = Harness::default_vehicle();
    let n = h.sim.params().count();
    let out = h.send(msg(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    })));
    let values: Vec<_> = of_id(&out, PARAM_VALUE_DATA::ID)
        .into_iter()
        .map(|(to, m)| {
            assert_eq!(to, Destination::Peer(GCS), "list replies go to the requester");
            let MavMessage::PARAM_VALUE(p) = m else { unreachable!() };
            p
        })
        .collect();
    assert_eq!(values.len(), n);
    for (i, p) in values.iter().enumerate() {
        assert_eq!((p.param_count as usize, p.param_index as usize), (n, i));
    }
    let names: std::collections::HashSet<_> =
        values.iter().map(|p| p.param_id.to_str().unwrap().to_owned()).collect();
    assert_eq!(names.len(), n);
    for required in [
        "MIS_TAKEOFF_ALT",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "MAV_SYS_ID",
        "SYS_AUTOSTART",
        "MPC_XY_P",
        "GF_MAX_HOR_DIST",
        "BAT_LOW_THR",
    ] {
        assert!(names.contains(required), "{required}");
    }
    // INT32 bytewise: SYS_AUTOSTART 10015 is the bit pattern 0x0000271F in the float.
    let autostart = values.iter().find(|p| p.param_id.to_str().unwrap() == "SYS_AUTOSTART").unwrap();
    assert_eq!(autostart.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(autostart.param_value.to_bits(), 10_015);
    let sysid = values.iter().find(|p| p.param_id.to_str().unwrap() == "MAV_SYS_ID").unwrap();
    assert_eq!(sysid.param_value.to_bits(), 1);
    let takeoff = values.iter().find(|p| p.param_id.to_str().unwrap() == "MIS_TAKEOFF_ALT").unwrap();
    assert_eq!((takeoff.param_type, takeoff.param_value), (MavParamType::MAV_PARAM_TYPE_REAL32, 2.5));

    // Read by name and by index.
    let read = |h: &mut Harness, name: &str, index: i16| {
        let out = h.send(msg(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        })));
        of_id(&out, PARAM_VALUE_DATA::ID)
    };
    let by_name = read(&mut h, "COM_OF_LOSS_T", -1);
    assert_eq!(by_name.len(), 1);
    let MavMessage::PARAM_VALUE(p) = &by_name[0].1 else { unreachable!() };
    assert_eq!((p.param_id.to_str().unwrap(), p.param_value), ("COM_OF_LOSS_T", 1.0));
    let by_index = read(&mut h, "", p.param_index as i16);
    assert_eq!(by_index[0].1, by_name[0].1);
    assert!(read(&mut h, "NO_SUCH_PARAM", -1).is_empty());
    assert!(read(&mut h, "", n as i16).is_empty());

    // Set INT32 bytewise: echoed to everyone, and it takes effect.
    let out = h.send(param_set("COM_OBL_RC_ACT", f32::from_bits(4), MavParamType::MAV_PARAM_TYPE_INT32));
    let echo = of_id(&out, PARAM_VALUE_DATA::ID);
    assert_eq!(echo.len(), 1);
    assert_eq!(echo[0].0, Destination::All);
    let MavMessage::PARAM_VALUE(e) = &echo[0].1 else { unreachable!() };
    assert_eq!((e.param_id.to_str().unwrap(), e.param_value.to_bits()), ("COM_OBL_RC_ACT", 4));
    assert_eq!(
        h.sim.params().get_by_name("COM_OBL_RC_ACT"),
        Some(rendezvous_vehicle::params::ParamValue::Int32(4))
    );
    // Out of range: the unchanged value goes back to the sender, with the reason.
    let out = h.send(param_set("MIS_TAKEOFF_ALT", 1e6, MavParamType::MAV_PARAM_TYPE_REAL32));
    let echo = of_id(&out, PARAM_VALUE_DATA::ID);
    assert_eq!(echo.len(), 1);
    assert_eq!(echo[0].0, Destination::Peer(GCS));
    let MavMessage::PARAM_VALUE(e) = &echo[0].1 else { unreachable!() };
    assert_eq!(e.param_value, 2.5);
    h.run_for(0.001);
    assert!(
        h.statustexts_since(rendezvous_common::time::SimTime::ZERO)
            .iter()
            .any(|(_, t)| t.contains("MIS_TAKEOFF_ALT"))
    );
    // Unknown names are not answered with a value.
    let out = h.send(param_set("NO_SUCH_PARAM", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32));
    assert!(of_id(&out, PARAM_VALUE_DATA::ID).is_empty());
}

#[test]
fn missions_are_empty_per_type() {
    let mut h = Harness::default_vehicle();
    for t in [
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_RALLY,
        MavMissionType::MAV_MISSION_TYPE_ALL,
    ] {
        let out = h.send(msg(&MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        })));
        let counts = of_id(&out, 44);
        assert_eq!(counts.len(), 1);
        let (to, MavMessage::MISSION_COUNT(c)) = &counts[0] else { panic!() };
        assert_eq!(*to, Destination::Peer(GCS));
        assert_eq!((c.count, c.mission_type, c.target_system, c.target_component), (0, t, GCS_SYS, GCS_COMP));
        // The GCS's MISSION_ACK ends the transfer, silently.
        let out = h.send(msg(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: 1,
            target_component: 1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: t,
            opaque_id: 0,
        })));
        assert!(
            only_mav(&out).iter().all(|(to, _)| !matches!(to, Destination::Peer(_))),
            "no reply to MISSION_ACK"
        );
        let out = h.send(msg(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        })));
        let acks = of_id(&out, 47);
        assert_eq!(acks.len(), 1);
        let (_, MavMessage::MISSION_ACK(a)) = &acks[0] else { panic!() };
        assert_eq!((a.mavtype, a.mission_type), (MavMissionResult::MAV_MISSION_ACCEPTED, t));
    }
}

#[test]
fn a_mission_uploads_downloads_and_refuses_through_the_sim() {
    use mavlink::dialects::common::{MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA};
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let mut h = Harness::default_vehicle();
    let items: Vec<_> = (0..3)
        .map(|i| global_item(i, MavCmd::MAV_CMD_NAV_WAYPOINT, mission, 0.0, [10.0 * f64::from(i), 5.0, 10.0]))
        .collect();
    let ack = upload_items(&mut h, mission, &items);
    assert_eq!(
        (ack.mavtype, ack.target_system, ack.target_component),
        (MavMissionResult::MAV_MISSION_ACCEPTED, GCS_SYS, GCS_COMP)
    );
    assert_eq!(h.sim.mission_generation(mission), 1);
    let stored = h.sim.mission_items(mission);
    assert_eq!(
        stored.iter().map(|i| (i.seq, i.x, i.y, i.z)).collect::<Vec<_>>(),
        items.iter().map(|i| (i.seq, i.x, i.y, i.z)).collect::<Vec<_>>()
    );

    // Download: every answer goes to the one that asked.
    let out = h.send(msg(&MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: mission,
    })));
    let counts = of_id(&out, MISSION_COUNT_DATA::ID);
    let [(Destination::Peer(GCS), MavMessage::MISSION_COUNT(c))] = counts.as_slice() else {
        panic!("{counts:?}")
    };
    assert_eq!((c.count, c.opaque_id), (3, ack.opaque_id));
    for seq in 0..3u16 {
        let out = h.send(msg(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: mission,
        })));
        let got = of_id(&out, MISSION_ITEM_INT_DATA::ID);
        let [(Destination::Peer(GCS), MavMessage::MISSION_ITEM_INT(i))] = got.as_slice() else {
            panic!("{got:?}")
        };
        assert_eq!(
            (i.seq, i.x, i.y, i.target_system),
            (seq, items[usize::from(seq)].x, items[usize::from(seq)].y, GCS_SYS)
        );
    }
    h.send(msg(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
        mission_type: mission,
        opaque_id: 0,
    })));

    // An upload for another system is not ours; one to us starts, and its lost request is
    // sent again after PX4's 500 ms to every peer.
    let count_to = |target_system, count| {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system,
            target_component: 1,
            mission_type: mission,
            opaque_id: 0,
        })
    };
    assert!(mav(&h.send(msg(&count_to(2, 2)))).is_empty());
    let first = h.send(msg(&count_to(1, 2)));
    assert_eq!(of_id(&first, MISSION_REQUEST_INT_DATA::ID).len(), 1);
    let mut retries = Vec::new();
    for _ in 0..600 {
        retries.extend(of_id(&h.tick(Vec::new()), MISSION_REQUEST_INT_DATA::ID));
    }
    let [(Destination::All, MavMessage::MISSION_REQUEST_INT(r))] = retries.as_slice() else {
        panic!("{retries:?}")
    };
    assert_eq!((r.seq, r.target_system), (0, GCS_SYS));
    // A second client meanwhile: MAV_MISSION_ERROR, to it.
    let other = msg_from(9, 254, 1, &count_to(1, 1));
    let refused = of_id(&h.send(other), MISSION_ACK_DATA::ID);
    let [(Destination::Peer(9), MavMessage::MISSION_ACK(a))] = refused.as_slice() else {
        panic!("{refused:?}")
    };
    assert_eq!((a.mavtype, a.target_system), (MavMissionResult::MAV_MISSION_ERROR, 254));
    // An item whose command the dialect lacks (12345): MAV_MISSION_UNSUPPORTED, and the old
    // plan stays.
    let mut payload = vec![0u8; 38];
    payload[30..32].copy_from_slice(&12_345u16.to_le_bytes());
    payload[32] = 1;
    payload[33] = 1;
    payload[34] = 6;
    let out = h.send(raw(MISSION_ITEM_INT_DATA::ID, payload));
    let acks = of_id(&out, MISSION_ACK_DATA::ID);
    let [(Destination::Peer(GCS), MavMessage::MISSION_ACK(a))] = acks.as_slice() else { panic!("{acks:?}") };
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    assert!(
        statustexts(&out).iter().any(|t| t.contains("command 12345 unsupported")),
        "{:?}",
        statustexts(&out)
    );
    assert_eq!(h.sim.mission_items(mission).len(), 3);
    assert_eq!(h.sim.mission_generation(mission), 1);
}

#[test]
#[allow(deprecated)]
fn ping_with_target_zero_is_answered() {
    use mavlink::dialects::common::PING_DATA;
    let mut h = Harness::default_vehicle();
    let out = h.send(msg(&MavMessage::PING(PING_DATA {
        time_usec: 123_456_789,
        seq: 42,
        target_system: 0,
        target_component: 0,
    })));
    let pings = of_id(&out, ids::PING);
    assert_eq!(pings.len(), 1);
    let (to, MavMessage::PING(p)) = &pings[0] else { panic!() };
    assert_eq!(*to, Destination::Peer(GCS));
    assert_eq!(
        (p.time_usec, p.seq, p.target_system, p.target_component),
        (123_456_789, 42, GCS_SYS, GCS_COMP)
    );
    // A ping reply addressed to us is not a request.
    let out = h.send(msg(&MavMessage::PING(PING_DATA {
        time_usec: 1,
        seq: 1,
        target_system: 1,
        target_component: 1,
    })));
    assert!(of_id(&out, ids::PING).is_empty());
}

#[test]
fn requested_messages() {
    let mut h = Harness::default_vehicle();
    let out = h.send(command(
        cmd::REQUEST_MESSAGE,
        [ids::AUTOPILOT_VERSION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    // ACK first, then the message, both to the requester.
    assert!(matches!(
        out[0].message,
        OutMessage::Ack(CommandAck { command: cmd::REQUEST_MESSAGE, result: result::ACCEPTED, .. })
    ));
    let v = of_id(&out, ids::AUTOPILOT_VERSION);
    assert_eq!(v.len(), 1);
    assert_eq!(v[0].0, Destination::Peer(GCS));
    let MavMessage::AUTOPILOT_VERSION(a1) = &v[0].1 else { unreachable!() };
    let caps = a1.capabilities.bits();
    assert_eq!(caps & (8192 | 4 | 8 | 16 | 128), 8192 | 4 | 8 | 16 | 128);
    assert_eq!(caps & 32, 0, "no MAVFTP");
    let (major, minor) = (a1.flight_sw_version >> 24, (a1.flight_sw_version >> 16) & 0xFF);
    assert!((major, minor) >= (1, 15));
    // REQUEST_AUTOPILOT_CAPABILITIES too; another system id has another uid.
    let mut other = Harness::new(SimConfig::new(2));
    let out = other.send(command_to(
        2,
        1,
        cmd::REQUEST_AUTOPILOT_CAPABILITIES,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    assert_eq!(acks(&out)[0].result, result::ACCEPTED);
    let MavMessage::AUTOPILOT_VERSION(a2) = &of_id(&out, ids::AUTOPILOT_VERSION)[0].1 else { panic!() };
    assert_ne!(a1.uid, a2.uid);
    // HOME_POSITION on request.
    let out =
        h.send(command(cmd::REQUEST_MESSAGE, [ids::HOME_POSITION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    assert_eq!(acks(&out)[0].result, result::ACCEPTED);
    assert_eq!(of_id(&out, ids::HOME_POSITION).len(), 1);
    // What we do not produce: UNSUPPORTED at once and nothing else.
    #[allow(deprecated)]
    let not_produced = [
        COMPONENT_METADATA_DATA::ID,
        mavlink::dialects::common::COMPONENT_INFORMATION_DATA::ID,
        AVAILABLE_MODES_DATA::ID,
        12_345,
    ];
    for id in not_produced.map(|id| id as f32) {
        let out = h.send(command(cmd::REQUEST_MESSAGE, [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
        let a = acks(&out);
        assert_eq!((a.len(), a[0].result), (1, result::UNSUPPORTED), "{id}");
        assert!(
            only_mav(&out).iter().all(|(to, _)| !matches!(to, Destination::Peer(_))),
            "{id}: no reply message"
        );
    }
    assert_eq!(
        h.ack_of(command(cmd::REQUEST_MESSAGE, [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::DENIED
    );
}

#[test]
fn default_rates_hold_over_ten_seconds_within_one_percent() {
    let mut h = Harness::default_vehicle();
    h.run_for(10.0);
    for (id, hz) in [
        (ids::HEARTBEAT, 1.0),
        (ids::LOCAL_POSITION_NED, 50.0),
        (ids::ATTITUDE, 50.0),
        (ids::ATTITUDE_QUATERNION, 50.0),
        (ids::GLOBAL_POSITION_INT, 50.0),
        (ids::EXTENDED_SYS_STATE, 5.0),
        (ids::SYS_STATUS, 1.0),
        (ids::BATTERY_STATUS, 1.0),
        (ids::HOME_POSITION, 1.0),
        (ids::GPS_RAW_INT, 1.0),
    ] {
        let n = h.count(id) as f64;
        let want = hz * 10.0;
        // The boot message is one extra for the 1 Hz streams over exactly 10 s.
        assert!((n - want).abs() <= (want * 0.01).max(1.0), "{id}: {n} in 10 s, want {want}");
        assert!(
            h.log
                .iter()
                .filter(|(_, o)| o.message.message_id() == id)
                .all(|(_, o)| matches!(o.to, Destination::Link(_)))
        );
    }
    // HEARTBEAT from the first second.
    let first = h.log.iter().find(|(_, o)| o.message.message_id() == ids::HEARTBEAT).unwrap().0;
    assert!(first.as_secs_f64() < 1.0);
}

#[test]
fn set_message_interval_is_honoured() {
    let mut h = Harness::default_vehicle();
    let ack = h.ack_of(command(
        cmd::SET_MESSAGE_INTERVAL,
        [ids::LOCAL_POSITION_NED as f32, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    )); // 100 Hz
    assert_eq!(ack.result, result::ACCEPTED);
    assert_eq!(
        h.ack_of(command(
            cmd::SET_MESSAGE_INTERVAL,
            [ids::ATTITUDE as f32, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0
        ))
        .result,
        result::ACCEPTED
    ); // off
    assert_eq!(
        h.ack_of(command(
            cmd::SET_MESSAGE_INTERVAL,
            [ids::SYS_STATUS as f32, 200_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0
        ))
        .result,
        result::ACCEPTED
    ); // 5 Hz
    assert_eq!(
        h.ack_of(command(cmd::SET_MESSAGE_INTERVAL, [9_999.0, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::UNSUPPORTED
    );
    assert_eq!(
        h.ack_of(command(
            cmd::SET_MESSAGE_INTERVAL,
            [ids::LOCAL_POSITION_NED as f32, -7.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0
        ))
        .result,
        result::DENIED
    );
    h.clear_log();
    h.run_for(10.0);
    let n32 = h.count(ids::LOCAL_POSITION_NED) as f64;
    assert!((n32 - 1000.0).abs() <= 10.0, "{n32}");
    assert_eq!(h.count(ids::ATTITUDE), 0);
    let n1 = h.count(ids::SYS_STATUS) as f64;
    assert!((n1 - 50.0).abs() <= 1.0, "{n1}");
    // 0 restores the default; GET_MESSAGE_INTERVAL reports it.
    h.ack_of(command(cmd::SET_MESSAGE_INTERVAL, [ids::ATTITUDE as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    let out =
        h.send(command(cmd::GET_MESSAGE_INTERVAL, [ids::ATTITUDE as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    let MavMessage::MESSAGE_INTERVAL(mi) = &of_id(&out, ids::MESSAGE_INTERVAL)[0].1 else { panic!() };
    assert_eq!((u32::from(mi.message_id), mi.interval_us), (ids::ATTITUDE, 20_000));
}

#[test]
fn telemetry_is_consistent_and_in_sim_time() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(3.0);
    h.stream(50.0, |t| {
        setpoint(
            t.time_boot_ms(),
            masks::VELOCITY_YAW | bits::YAW_IGNORE,
            [0.0; 3],
            [1.0, -0.5, -0.3],
            [0.0; 3],
            0.0,
            0.0,
        )
    });
    h.run_for(2.0);
    h.clear_log();
    h.run_for(1.0);
    // docs/interop.md item 5: global is local projected about the local origin.
    let origin = *h.sim.local_origin().geodetic();
    let mut local = None;
    let mut checked = 0;
    for (t, o) in h.log.iter().filter(|(_, o)| reaches_gcs(&o.to)) {
        let OutMessage::Mav(m) = &o.message else { continue };
        match m {
            MavMessage::LOCAL_POSITION_NED(l) => {
                assert_eq!(l.time_boot_ms, t.time_boot_ms(), "sim time");
                local = Some(l.clone());
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                let l = local.clone().expect("LOCAL_POSITION_NED first in the same tick");
                assert_eq!(g.time_boot_ms, l.time_boot_ms);
                // docs/interop.md item 5: relative_alt ≈ −z within 0.1 m (home on the origin plane).
                assert!((f64::from(g.relative_alt) * 1e-3 + f64::from(l.z)).abs() < 0.1);
                let back =
                    origin.to_enu(f64::from(g.lat) * 1e-7, f64::from(g.lon) * 1e-7, f64::from(g.alt) * 1e-3);
                let want = Vector3::new(f64::from(l.y), f64::from(l.x), -f64::from(l.z));
                assert!((back - want).norm() < 0.05, "{back} vs {want}");
                assert!((f64::from(g.vx) - 100.0 * f64::from(l.vx)).abs() <= 1.0);
                assert!((f64::from(g.vy) - 100.0 * f64::from(l.vy)).abs() <= 1.0);
                assert!((f64::from(g.vz) - 100.0 * f64::from(l.vz)).abs() <= 1.0);
                checked += 1;
            }
            MavMessage::ATTITUDE(a) => {
                assert_eq!(a.time_boot_ms, t.time_boot_ms());
                // Heading north (yaw 0 NED) held from the hover.
                assert!(a.yaw.abs() < 0.05, "{}", a.yaw);
            }
            MavMessage::GPS_RAW_INT(g) => assert_eq!(g.time_usec, t.time_usec()),
            _ => {}
        }
    }
    assert_eq!(checked, 50);
    // Velocity NED (1, −0.5, −0.3) flown.
    let l = local.unwrap();
    assert!((l.vx - 1.0).abs() < 0.05 && (l.vy + 0.5).abs() < 0.05 && (l.vz + 0.3).abs() < 0.05);
}

#[test]
fn sys_status_prearm_check_follows_arming_checks() {
    let prearm = |h: &mut Harness| {
        h.clear_log();
        h.run_for(1.0);
        h.log
            .iter()
            .rev()
            .find_map(|(_, o)| match &o.message {
                OutMessage::Mav(MavMessage::SYS_STATUS(s)) => Some(s.clone()),
                _ => None,
            })
            .map(|s| {
                let bits = [
                    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO,
                    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG,
                    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS,
                    MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK,
                ];
                for b in bits {
                    assert!(
                        s.onboard_control_sensors_present.contains(b)
                            && s.onboard_control_sensors_enabled.contains(b)
                    );
                }
                s.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK)
            })
            .unwrap()
    };
    let mut h = Harness::default_vehicle();
    assert!(prearm(&mut h));
    h.sim.set_state_of_charge(0.05);
    assert!(!prearm(&mut h), "arming would be refused");
    assert_eq!(h.ack_of(arm_cmd()).result, result::DENIED);
}

#[test]
fn do_set_home_moves_home() {
    let mut h = Harness::default_vehicle();
    let origin = *h.sim.origin();
    let (lat, lon, alt) = origin.to_geodetic(&Vector3::new(10.0, 20.0, 0.0));
    let ack =
        h.ack_of(command(cmd::DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, lat as f32, lon as f32, alt as f32], 0));
    assert_eq!(ack.result, result::ACCEPTED);
    // f32 latitude has metre resolution.
    assert!((h.sim.autopilot().home().position_m - Vector3::new(10.0, 20.0, 0.0)).norm() < 2.0);
    assert_eq!(
        h.ack_of(command(cmd::DO_SET_HOME, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)).result,
        result::ACCEPTED
    );
    assert_eq!(h.sim.autopilot().home().position_m, Vector3::zeros());
    assert_eq!(
        h.ack_of(command(cmd::DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 91.0, 0.0, 0.0], 0)).result,
        result::DENIED
    );
}

// docs/interop.md item 21: PX4's local frame, its origin the boot point.

/// [m] PX4's projection radius, restated here for the second method below.
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The point `north_m`, `east_m` from (`lat_deg`, `lon_deg`) along a great circle (the
/// spherical "destination point" formulas): what an azimuthal equidistant projection about
/// the first point maps (north, east) to, derived without it.
fn destination_deg(lat_deg: f64, lon_deg: f64, north_m: f64, east_m: f64) -> (f64, f64) {
    let (phi1, lambda1) = (lat_deg.to_radians(), lon_deg.to_radians());
    let delta = north_m.hypot(east_m) / EARTH_RADIUS_M;
    let bearing = east_m.atan2(north_m);
    let phi2 = (phi1.sin() * delta.cos() + phi1.cos() * delta.sin() * bearing.cos()).asin();
    let lambda2 =
        lambda1 + (bearing.sin() * delta.sin() * phi1.cos()).atan2(delta.cos() - phi1.sin() * phi2.sin());
    (phi2.to_degrees(), lambda2.to_degrees())
}

fn spawned_at(spawn_enu_m: Vector3<f64>, local_origin: LocalOriginMode) -> Harness {
    let mut config = SimConfig::new(1);
    config.spawn_position_m = spawn_enu_m;
    config.local_origin = local_origin;
    Harness::new(config)
}

fn last_local(h: &Harness) -> mavlink::dialects::common::LOCAL_POSITION_NED_DATA {
    h.log
        .iter()
        .rev()
        .find_map(|(_, o)| match &o.message {
            OutMessage::Mav(MavMessage::LOCAL_POSITION_NED(l)) => Some(l.clone()),
            _ => None,
        })
        .expect("a LOCAL_POSITION_NED")
}

fn gps_global_origins(out: &[Outbound<Peer>]) -> Vec<(Destination<Peer>, GPS_GLOBAL_ORIGIN_DATA)> {
    of_id(out, ids::GPS_GLOBAL_ORIGIN)
        .into_iter()
        .filter_map(|(to, m)| match m {
            MavMessage::GPS_GLOBAL_ORIGIN(g) => Some((to, g)),
            _ => None,
        })
        .collect()
}

#[test]
fn away_from_the_world_origin_a_vehicle_reads_zero_and_names_its_spawn_point_as_origin() {
    let spawn = Vector3::new(150.0, -80.0, 4.0);
    let mut h = spawned_at(spawn, LocalOriginMode::Boot);
    let world = *h.sim.origin();
    // Announced at boot, once on each of the vehicle's links (GCS and API).
    let first = h.tick(Vec::new());
    let announced = gps_global_origins(&first);
    let to: Vec<_> = announced.iter().map(|(to, _)| to.clone()).collect();
    assert_eq!(to, [Destination::Link(0), Destination::Link(1)], "{first:?}");
    let g = announced[0].1.clone();
    // The spawn point 80 m south and 150 m east, 4 m up, by the great-circle formulas; rounded
    // to 1e-7 deg on the wire (and 1 mm).
    let (lat, lon) = destination_deg(world.latitude_deg, world.longitude_deg, -80.0, 150.0);
    assert!((f64::from(g.latitude) - lat * 1e7).abs() <= 0.5 + 1e-3, "{} vs {}", g.latitude, lat * 1e7);
    assert!((f64::from(g.longitude) - lon * 1e7).abs() <= 0.5 + 1e-3, "{} vs {}", g.longitude, lon * 1e7);
    assert_eq!(g.altitude, 492_000, "488 m + 4 m, in mm");
    h.run_for(0.5);
    // At rest on its spawn point: zero, but for the origin's rounding (1e-7 deg ≤ 1.1 cm).
    let l = last_local(&h);
    assert!(Vector3::new(l.x, l.y, l.z).norm() < 0.012, "{l:?}");
    // Home is the spawn point: zero locally, the origin's latitude and longitude.
    let out =
        h.send(command(cmd::REQUEST_MESSAGE, [ids::HOME_POSITION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    let MavMessage::HOME_POSITION(home) = &of_id(&out, ids::HOME_POSITION)[0].1 else { panic!() };
    assert!(Vector3::new(home.x, home.y, home.z).norm() < 0.012, "{home:?}");
    assert!((home.latitude - g.latitude).abs() <= 1 && (home.longitude - g.longitude).abs() <= 1);
    assert!((home.altitude - g.altitude).abs() <= 1);
    // REQUEST_MESSAGE 49: ACCEPTED, and the same origin to the requester.
    let out = h.send(command(
        cmd::REQUEST_MESSAGE,
        [ids::GPS_GLOBAL_ORIGIN as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    assert_eq!(acks(&out)[0].result, result::ACCEPTED);
    let answered = gps_global_origins(&out);
    assert_eq!(answered.len(), 1);
    assert_eq!(answered[0].0, Destination::Peer(GCS));
    assert_eq!(
        (answered[0].1.latitude, answered[0].1.longitude, answered[0].1.altitude),
        (g.latitude, g.longitude, g.altitude)
    );
    // A stream, as PX4's: every 10 s by default, SET_MESSAGE_INTERVAL sets it (1 Hz here).
    assert_eq!(h.sim.link_streams(0).and_then(|s| s.interval_us(ids::GPS_GLOBAL_ORIGIN)), Some(10_000_000));
    let ack = h.ack_of(command(
        cmd::SET_MESSAGE_INTERVAL,
        [ids::GPS_GLOBAL_ORIGIN as f32, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    assert_eq!(ack.result, result::ACCEPTED);
    h.clear_log();
    h.run_for(3.0);
    assert!((3..=4).contains(&h.count(ids::GPS_GLOBAL_ORIGIN)), "{}", h.count(ids::GPS_GLOBAL_ORIGIN));
}

#[test]
fn local_setpoints_are_flown_in_the_vehicles_own_frame() {
    let spawn = Vector3::new(60.0, 40.0, 0.0);
    let mut h = spawned_at(spawn, LocalOriginMode::Boot);
    // Local (0, 0, −3): 3 m above the spawn point, not above the world origin.
    h.hover_offboard(3.0);
    let p = h.sim.position_enu_m();
    // Hover tolerance 2 cm (the harness's) plus the origin's rounding.
    assert!((p - Vector3::new(60.0, 40.0, 3.0)).norm() < 0.035, "{p}");
}

#[test]
fn set_gps_global_origin_moves_local_positions_not_the_vehicle() {
    let mut h = Harness::default_vehicle();
    h.run_for(0.2);
    let world = *h.sim.origin();
    let before = h.sim.position_enu_m();
    let set = |target_system, latitude_deg: f64, altitude_m: f64| {
        #[allow(deprecated)]
        let m = MavMessage::SET_GPS_GLOBAL_ORIGIN(mavlink::dialects::common::SET_GPS_GLOBAL_ORIGIN_DATA {
            latitude: (latitude_deg * 1e7).round() as i32,
            longitude: (world.longitude_deg * 1e7).round() as i32,
            altitude: (altitude_m * 1e3).round() as i32,
            target_system,
            time_usec: 0,
        });
        msg(&m)
    };
    // For another system: ignored.
    let out = h.send(set(2, world.latitude_deg + 1e-3, world.altitude_m + 10.0));
    assert!(gps_global_origins(&out).is_empty());
    // 0.001° north and 10 m up: announced to everyone at once.
    let out = h.send(set(1, world.latitude_deg + 1e-3, world.altitude_m + 10.0));
    let announced = gps_global_origins(&out);
    assert_eq!(announced.len(), 1);
    assert_eq!(announced[0].0, Destination::All);
    let want_lat_e7 = ((world.latitude_deg + 1e-3) * 1e7).round() as i32;
    assert_eq!((announced[0].1.latitude, announced[0].1.altitude), (want_lat_e7, 498_000));
    h.run_for(0.2);
    assert!((h.sim.position_enu_m() - before).norm() < 1e-3, "the vehicle stays");
    // 0.001° of latitude is R·π/180·0.001 m: the vehicle is that far south, 10 m below.
    let north_m = 1e-3_f64.to_radians() * EARTH_RADIUS_M;
    let l = last_local(&h);
    assert!((f64::from(l.x) + north_m).abs() < 0.01, "{} vs {}", l.x, -north_m);
    assert!(f64::from(l.y).abs() < 0.01 && (f64::from(l.z) - 10.0).abs() < 0.01, "{l:?}");
    // A latitude off the globe: refused, said why, origin unchanged.
    let since = h.sim.now();
    let out = h.send(set(1, 91.0, world.altitude_m));
    assert!(gps_global_origins(&out).is_empty());
    h.run_for(0.05);
    assert!(h.statustexts_since(since).iter().any(|(_, t)| t.contains("GPS global origin refused")));
    let out = h.send(command(
        cmd::REQUEST_MESSAGE,
        [ids::GPS_GLOBAL_ORIGIN as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    assert_eq!(gps_global_origins(&out)[0].1.latitude, want_lat_e7);
}

#[test]
fn with_the_world_local_origin_positions_are_in_the_shared_frame() {
    let mut h = spawned_at(Vector3::new(60.0, 40.0, 0.0), LocalOriginMode::World);
    let world = *h.sim.origin();
    let first = h.tick(Vec::new());
    let g = gps_global_origins(&first)[0].1.clone();
    assert_eq!(
        (g.latitude, g.longitude, g.altitude),
        ((world.latitude_deg * 1e7).round() as i32, (world.longitude_deg * 1e7).round() as i32, 488_000)
    );
    h.run_for(0.5);
    // ENU (60, 40, 0) is NED (40, 60, 0) from the world origin.
    let l = last_local(&h);
    assert!((Vector3::new(l.x, l.y, l.z) - Vector3::new(40.0, 60.0, 0.0)).norm() < 1e-3, "{l:?}");
}

/// A vehicle hovering in OFFBOARD, built once: the robustness cases start from it.
fn flying() -> &'static Sim {
    static SIM: OnceLock<Sim> = OnceLock::new();
    SIM.get_or_init(|| {
        let mut h = Harness::default_vehicle();
        h.hover_offboard(2.0);
        h.sim
    })
}

/// A CRC-valid frame with random payload for a random known message id: reaches the
/// crate's decoders and our handlers, which random bytes alone rarely do.
fn valid_frame(id_index: prop::sample::Index, payload: Vec<u8>) -> Vec<u8> {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    let ids = IDS.get_or_init(|| {
        (0..=u16::MAX as u32).filter(|&id| rendezvous_common::proto::wire::is_known_message(id)).collect()
    });
    let id = ids[id_index.index(ids.len())];
    Encoder::new(GCS_SYS, GCS_COMP).encode(0, &RawMessage { message_id: id, payload }).unwrap_or_default()
}

#[test]
fn a_setpoint_in_an_unknown_frame_is_refused_with_a_reason() {
    let mut h = Harness::default_vehicle();
    let mut payload = vec![0u8; 53];
    payload[50..53].copy_from_slice(&[1, 1, 99]);
    payload[48..50].copy_from_slice(&masks::POSITION_YAW.to_le_bytes());
    let out = h.send(raw(SET_POSITION_TARGET_LOCAL_NED_DATA::ID, payload.clone()));
    assert_eq!(statustexts(&out), vec!["Setpoint refused: frame 99 unsupported".to_owned()]);
    assert!(h.sim.autopilot().offboard().last_setpoint().is_none());
    // For another vehicle: not our business.
    payload[50] = 2;
    payload[52] = 98;
    assert!(statustexts(&h.send(raw(SET_POSITION_TARGET_LOCAL_NED_DATA::ID, payload))).is_empty());
}

fn feed(sim: &mut Sim, bytes: &[u8]) {
    let frames = decode_datagram(bytes).frames;
    let inbox: Vec<_> = frames.into_iter().map(|f| rendezvous_vehicle::Incoming::new(GCS, f)).collect();
    let out = sim.tick(&inbox);
    // Every command got its one ACK.
    let commands =
        inbox.iter().filter(|i| matches!(i.frame.message_id, COMMAND_INT_ID | COMMAND_LONG_ID)).count();
    let acks = out.iter().filter(|o| matches!(o.message, OutMessage::Ack(_))).count();
    assert!(acks <= commands);
    for _ in 0..20 {
        sim.tick::<Peer>(&[]);
    }
    assert!(sim.state().is_finite(), "state finite");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_or_break_the_state(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut sim = flying().clone();
        feed(&mut sim, &bytes);
    }

    #[test]
    fn arbitrary_decodable_messages_never_panic_or_break_the_state(
        frames in proptest::collection::vec((any::<prop::sample::Index>(), proptest::collection::vec(any::<u8>(), 0..=255)), 1..8)
    ) {
        let mut sim = flying().clone();
        let mut bytes = Vec::new();
        for (i, p) in frames {
            bytes.extend(valid_frame(i, p));
        }
        feed(&mut sim, &bytes);
    }

    #[test]
    fn arbitrary_commands_never_panic_or_break_the_state(
        command in prop_oneof![
            Just(cmd::COMPONENT_ARM_DISARM),
            Just(cmd::DO_SET_MODE),
            Just(cmd::NAV_TAKEOFF),
            Just(cmd::NAV_LAND),
            Just(cmd::SET_MESSAGE_INTERVAL),
            Just(cmd::REQUEST_MESSAGE),
            Just(cmd::DO_SET_HOME),
            Just(cmd::NAV_LOITER_UNLIM),
            any::<u16>(),
        ],
        params in proptest::array::uniform7(prop_oneof![any::<f32>(), -1e6f32..1e6, Just(f32::NAN), Just(FORCE_ARM_MAGIC), 0.0f32..10.0]),
        confirmation in 0u8..3,
    ) {
        let mut sim = flying().clone();
        let c = rendezvous_common::proto::CommandLong { target_system: 1, target_component: 1, command, confirmation, params };
        let bytes = Encoder::new(GCS_SYS, GCS_COMP).encode(0, &c.to_raw()).unwrap();
        let inbox = vec![rendezvous_vehicle::Incoming::new(GCS, decode_datagram(&bytes).frames.remove(0))];
        let out = sim.tick(&inbox);
        prop_assert_eq!(out.iter().filter(|o| matches!(o.message, OutMessage::Ack(_))).count(), 1);
        for _ in 0..50 {
            sim.tick::<Peer>(&[]);
        }
        prop_assert!(sim.state().is_finite());
    }

    #[test]
    fn arbitrary_setpoints_never_break_the_state(
        mask in 0u16..=0xFFFF,
        v in proptest::array::uniform11(prop_oneof![any::<f32>(), -1e4f32..1e4, -10.0f32..10.0, Just(f32::NAN)]),
        frame in prop_oneof![Just(1u8), Just(8), any::<u8>()],
    ) {
        let mut sim = flying().clone();
        let mut payload = Vec::new();
        payload.extend(1000u32.to_le_bytes());
        for x in v {
            payload.extend(x.to_le_bytes());
        }
        payload.extend(mask.to_le_bytes());
        payload.extend([1, 1, frame]);
        let bytes = Encoder::new(GCS_SYS, GCS_COMP).encode(0, &RawMessage { message_id: SET_POSITION_TARGET_LOCAL_NED_DATA::ID, payload }).unwrap();
        let inbox: Vec<_> = decode_datagram(&bytes).frames.into_iter().map(|f| rendezvous_vehicle::Incoming::new(GCS, f)).collect();
        // No faster, and no further in its 0.2 s, than its speed limits allow, whatever the
        // setpoint asks (the harness's envelope panics, naming the speed or distance).
        let mut envelope = rendezvous_vehicle::fuzzing::SpeedEnvelope::starting(&sim);
        for _ in 0..200 {
            sim.tick(&inbox);
            prop_assert!(sim.state().is_finite());
            envelope.check(&sim);
        }
    }
}

#[test]
#[allow(deprecated)] // PROTOCOL_VERSION: deprecated upstream in 2025, answered by PX4
fn protocol_version_is_answered_by_command_and_by_request_message() {
    let mut h = Harness::default_vehicle();
    // MAVLink guide: version = active version · 100; PX4 supports 1.0 to 2.0.
    let want = mavlink::dialects::common::PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        spec_version_hash: [0; 8],
        library_version_hash: [0; 8],
    };
    let request_protocol_version =
        command(cmd::REQUEST_PROTOCOL_VERSION, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
    let protocol_version_id = 300.0;
    let request_message =
        command(cmd::REQUEST_MESSAGE, [protocol_version_id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
    for (request, command_number) in
        [(request_protocol_version, cmd::REQUEST_PROTOCOL_VERSION), (request_message, cmd::REQUEST_MESSAGE)]
    {
        let out = h.send(request);
        let a = acks(&out);
        assert_eq!((a.len(), a[0].command, a[0].result), (1, command_number, result::ACCEPTED));
        let v = of_id(&out, 300);
        assert_eq!(v, [(Destination::Peer(GCS), MavMessage::PROTOCOL_VERSION(want.clone()))]);
    }
}

#[test]
#[allow(deprecated)] // SET_MODE: superseded upstream, still sent by tools
fn set_mode_message_acts_as_do_set_mode_and_is_acknowledged_as_one() {
    use mavlink::dialects::common::{MavModeFlag, SET_MODE_DATA};
    let mut h = Harness::default_vehicle();
    let set_mode = |target_system: u8, base_mode: u8, custom_mode: u32| {
        msg(&MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode,
            target_system,
            base_mode: MavModeFlag::from_bits_retain(base_mode),
        }))
    };
    // AUTO.LOITER = 4 << 16 | 3 << 24, with the armed flag, which PX4 ignores here.
    let ack = h.ack_of(set_mode(1, 129, 50_593_792));
    assert_eq!((ack.command, ack.result), (cmd::DO_SET_MODE, result::ACCEPTED));
    assert_eq!((ack.target_system, ack.target_component), (GCS_SYS, GCS_COMP));
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
    assert!(!h.sim.armed(), "SAFETY_ARMED in base_mode does not arm");
    // POSCTL = 3 << 16, broadcast to system 0.
    assert_eq!(h.ack_of(set_mode(0, 1, 196_608)).result, result::ACCEPTED);
    assert_eq!(h.sim.mode(), Px4Mode::Posctl);
    // OFFBOARD without setpoints: refused as the command is.
    assert_eq!(h.ack_of(set_mode(1, 1, 393_216)).result, result::TEMPORARILY_REJECTED);
    // No CUSTOM_MODE_ENABLED flag, or an unknown main mode: DENIED, mode unchanged.
    assert_eq!(h.ack_of(set_mode(1, 0, 50_593_792)).result, result::DENIED);
    assert_eq!(h.ack_of(set_mode(1, 1, 9 << 16)).result, result::DENIED);
    assert_eq!(h.sim.mode(), Px4Mode::Posctl);
    // Another system's: ignored, no ack.
    let out = h.send(set_mode(2, 1, 50_593_792));
    assert!(acks(&out).is_empty());
    assert_eq!(h.sim.mode(), Px4Mode::Posctl);
}

#[test]
fn stored_parameters_are_read_and_set_over_mavlink_like_the_others() {
    let mut h = Harness::default_vehicle();
    let read = |h: &mut Harness, name: &str| {
        let out = h.send(msg(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        })));
        let values = of_id(&out, PARAM_VALUE_DATA::ID);
        assert_eq!(values.len(), 1, "{name}");
        let MavMessage::PARAM_VALUE(p) = &values[0].1 else { unreachable!() };
        p.clone()
    };
    // PX4's SITL accelerometer id 1310988 = 0x0014_010C, bytewise in the float field.
    let acc = read(&mut h, "CAL_ACC0_ID");
    assert_eq!(
        (acc.param_type, acc.param_value.to_bits()),
        (MavParamType::MAV_PARAM_TYPE_INT32, 0x0014_010C)
    );
    let loss = read(&mut h, "COM_RC_LOSS_T");
    assert_eq!((loss.param_type, loss.param_value), (MavParamType::MAV_PARAM_TYPE_REAL32, 0.5));
    // Its index follows every acted-on parameter's.
    assert!(acc.param_index as usize >= rendezvous_vehicle::params::Param::ALL.len());

    let settings = *h.sim.settings();
    // NAV_DLL_ACT 2 (return) is one of PX4's values: set, echoed to everyone.
    let out = h.send(param_set("NAV_DLL_ACT", f32::from_bits(2), MavParamType::MAV_PARAM_TYPE_INT32));
    let echo = of_id(&out, PARAM_VALUE_DATA::ID);
    assert_eq!(echo.len(), 1);
    assert_eq!(echo[0].0, Destination::All);
    assert_eq!(read(&mut h, "NAV_DLL_ACT").param_value.to_bits(), 2);
    // 4 is not (PX4 has no action 4): refused, the old value back to the sender.
    let out = h.send(param_set("NAV_DLL_ACT", f32::from_bits(4), MavParamType::MAV_PARAM_TYPE_INT32));
    let echo = of_id(&out, PARAM_VALUE_DATA::ID);
    assert_eq!(echo.len(), 1);
    assert_eq!(echo[0].0, Destination::Peer(GCS));
    let MavMessage::PARAM_VALUE(e) = &echo[0].1 else { unreachable!() };
    assert_eq!(e.param_value.to_bits(), 2);
    // Stored only: nothing the autopilot reads changed.
    assert_eq!(*h.sim.settings(), settings);
}
