//! The auto modes flown in closed loop through MAVLink, as a ground station commands them:
//! AUTO.RTL (NAV_RETURN_TO_LAUNCH, and as a failsafe action), DO_REPOSITION (go to, pause,
//! change altitude) and DO_CHANGE_SPEED. Expectations come from geometry and the parameters
//! (docs/interop.md items 25 and 26), measured on the simulated vehicle's own state.

mod harness;

use harness::*;
use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMessage, MavMissionType};
use nalgebra::Vector3;
use rendezvous_common::proto::command::COMMAND_INT_ID;
use rendezvous_common::proto::{CommandInt, Px4Mode};
use rendezvous_vehicle::autopilot::LandedState;
use rendezvous_vehicle::autopilot::rtl::RtlPhase;
use rendezvous_vehicle::params::ParamOverride;
use rendezvous_vehicle::sim::cmd;
use rendezvous_vehicle::{Sim, SimConfig};

const NAN: f32 = f32::NAN;
/// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE.
const CHANGE_MODE: f32 = 1.0;

fn with_params(params: &[(&str, f64)]) -> Harness {
    let mut c = SimConfig::new(1);
    c.param_overrides = params.iter().map(|(n, v)| ParamOverride::new(n, *v)).collect();
    Harness::new(c)
}

/// Armed, taken off to MIS_TAKEOFF_ALT (2.5 m) and holding in AUTO.LOITER.
fn airborne(h: &mut Harness) {
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert_eq!(h.ack_of(takeoff_cmd()).result, result::ACCEPTED);
    assert!(h.run_until(15.0, |s| s.mode() == Px4Mode::AutoLoiter), "takeoff completes");
    h.run_for(1.0);
}

/// DO_REPOSITION by COMMAND_INT, GLOBAL_RELATIVE_ALT_INT, to the ENU point `enu_m` [m]
/// (z above home), the way MAVSDK's `goto_location` and QGroundControl's Go-to send it.
fn goto_int(sim: &Sim, enu_m: Vector3<f64>, ground_speed_mps: f32) -> Incoming {
    let (lat, lon, _) = sim.origin().to_geodetic(&enu_m);
    let c = CommandInt {
        target_system: 1,
        target_component: 1,
        frame: 6,
        command: cmd::DO_REPOSITION,
        current: 0,
        autocontinue: 0,
        params: [ground_speed_mps, CHANGE_MODE, 0.0, NAN],
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: enu_m.z as f32,
    };
    raw(COMMAND_INT_ID, c.to_payload().to_vec())
}

type Incoming = rendezvous_vehicle::Incoming<Peer>;

fn horizontal_speed_mps(s: &Sim) -> f64 {
    s.state().velocity_mps.xy().norm()
}

#[test]
fn goto_flies_to_the_point_at_the_cruise_speed_and_holds_there() {
    let mut h = Harness::default_vehicle();
    airborne(&mut h);
    let target = Vector3::new(15.0, -8.0, 6.0);
    let ack = h.ack_of(goto_int(&h.sim, target, -1.0));
    assert_eq!((ack.command, ack.result), (cmd::DO_REPOSITION, result::ACCEPTED));
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
    let mut fastest = 0.0f64;
    let arrived = h.run_until(30.0, |s| {
        fastest = fastest.max(horizontal_speed_mps(s));
        (s.position_enu_m() - target).norm() < 0.2 && s.state().velocity_mps.norm() < 0.1
    });
    assert!(arrived, "at {:?}", h.sim.position_enu_m());
    // MPC_XY_CRUISE 5 m/s capped by MPC_XY_VEL_MAX 3 m/s; measured 3.04 m/s at most (the
    // tracking overshoots its feedforward by a few cm/s): 0.1 m/s either side.
    assert!((fastest - 3.0).abs() < 0.1, "fastest {fastest} m/s");
    h.run_for(3.0);
    // Measured 5 mm off; 5 cm allowed.
    let off = (h.sim.position_enu_m() - target).norm();
    assert!(off < 0.05, "holds the point: {off} m off");
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
}

#[test]
fn pause_stops_short_and_change_altitude_keeps_the_horizontal_position() {
    let mut h = Harness::default_vehicle();
    airborne(&mut h);
    let target = Vector3::new(40.0, 0.0, 2.5);
    assert_eq!(h.ack_of(goto_int(&h.sim, target, -1.0)).result, result::ACCEPTED);
    assert!(h.run_until(20.0, |s| horizontal_speed_mps(s) > 2.95), "up to cruise speed");
    let x_at_pause = h.sim.position_enu_m().x;
    // QGroundControl's Pause: DO_REPOSITION with everything NaN.
    let pause = command(cmd::DO_REPOSITION, [-1.0, CHANGE_MODE, 0.0, NAN, NAN, NAN, NAN], 0);
    assert_eq!(h.ack_of(pause).result, result::ACCEPTED);
    assert!(h.run_until(10.0, |s| s.state().velocity_mps.norm() < 0.05), "stops");
    h.run_for(2.0);
    let stopped = h.sim.position_enu_m();
    // Braking from 3 m/s at MPC_ACC_HOR 3 m/s² takes v²/2a = 1.5 m (measured 1.45 m: the
    // pause is read a step after the speed sample); 0.2 m either side.
    let braking_m = stopped.x - x_at_pause;
    assert!((1.3..1.7).contains(&braking_m), "braked over {braking_m} m");
    assert!(stopped.x < target.x - 30.0, "far short of the goto target");
    assert!((stopped.z - 2.5).abs() < 0.1);
    // QGroundControl's Change Altitude: only param7, AMSL (488 m origin + 7 m).
    let climb = command(cmd::DO_REPOSITION, [-1.0, CHANGE_MODE, 0.0, NAN, NAN, NAN, 495.0], 0);
    assert_eq!(h.ack_of(climb).result, result::ACCEPTED);
    assert!(h.run_until(15.0, |s| (s.position_enu_m().z - 7.0).abs() < 0.05));
    h.run_for(2.0);
    let now = h.sim.position_enu_m();
    assert!((now.xy() - stopped.xy()).norm() < 0.1, "x/y kept: {now:?} vs {stopped:?}");
}

#[test]
fn reposition_is_refused_on_the_ground_and_without_the_change_mode_flag() {
    let mut h = Harness::default_vehicle();
    let ack = h.ack_of(goto_int(&h.sim, Vector3::new(5.0, 0.0, 3.0), -1.0));
    assert_eq!(ack.result, result::TEMPORARILY_REJECTED, "disarmed on the ground");
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    let ack = h.ack_of(goto_int(&h.sim, Vector3::new(5.0, 0.0, 3.0), -1.0));
    assert_eq!(ack.result, result::TEMPORARILY_REJECTED, "armed on the ground");
    h.run_for(1.0);
    assert!(h.sim.position_enu_m().norm() < 1e-6, "nothing moved");
    // PX4 answers UNSUPPORTED when param2 does not ask for the mode change.
    let mut h = Harness::default_vehicle();
    airborne(&mut h);
    let no_flag = command(cmd::DO_REPOSITION, [-1.0, 0.0, 0.0, NAN, NAN, NAN, 495.0], 0);
    assert_eq!(h.ack_of(no_flag).result, result::UNSUPPORTED);
    // NaN and absurd values: one ACK each, and the vehicle keeps holding.
    let absurd = command(cmd::DO_REPOSITION, [1e30, CHANGE_MODE, 0.0, 1e30, 1e30, 1e30, 1e30], 0);
    assert_eq!(h.ack_of(absurd).result, result::DENIED);
    h.run_for(2.0);
    assert!((h.sim.position_enu_m() - Vector3::new(0.0, 0.0, 2.5)).norm() < 0.1);
}

#[test]
fn change_speed_sets_the_flown_speed_mid_leg_and_minus_one_restores_it() {
    let mut h = Harness::default_vehicle();
    airborne(&mut h);
    // MAVSDK's set_current_speed: param1 1 (ground speed), param2 [m/s], param3 −1.
    let speed = |v: f32| command(cmd::DO_CHANGE_SPEED, [1.0, v, -1.0, 0.0, 0.0, 0.0, 0.0], 0);
    assert_eq!(h.ack_of(speed(1.5)).result, result::ACCEPTED);
    assert_eq!(h.ack_of(goto_int(&h.sim, Vector3::new(60.0, 0.0, 2.5), -1.0)).result, result::ACCEPTED);
    h.run_for(5.0);
    let mut fastest = 0.0f64;
    h.run_until(3.0, |s| {
        fastest = fastest.max(horizontal_speed_mps(s));
        false
    });
    // Cruising at the commanded 1.5 m/s: within 0.05 m/s (measured 1.500).
    assert!((fastest - 1.5).abs() < 0.05, "{fastest}");
    assert_eq!(h.ack_of(speed(2.5)).result, result::ACCEPTED);
    h.run_for(2.0);
    // Measured 2.502, 3.000 and 1.000 m/s for the three changes below; 0.05 m/s allowed.
    let v = horizontal_speed_mps(&h.sim);
    assert!((v - 2.5).abs() < 0.05, "the change acts on the leg being flown: {v}");
    assert_eq!(h.ack_of(speed(-1.0)).result, result::ACCEPTED);
    h.run_for(2.0);
    let v = horizontal_speed_mps(&h.sim);
    assert!((v - 3.0).abs() < 0.05, "back to the cruise speed: {v}");
    // DO_REPOSITION's own param1 speed is for that move only.
    assert_eq!(h.ack_of(goto_int(&h.sim, Vector3::new(-20.0, 0.0, 2.5), 1.0)).result, result::ACCEPTED);
    h.run_for(6.0);
    let v = horizontal_speed_mps(&h.sim);
    assert!((v - 1.0).abs() < 0.05, "{v}");
    let unknown = command(cmd::DO_CHANGE_SPEED, [7.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0], 0);
    assert_eq!(h.ack_of(unknown).result, result::DENIED);
}

/// Samples the RTL phase and the vehicle position each tick until disarmed; returns the
/// phases in order, each with the vehicle position where it began.
fn fly_rtl(h: &mut Harness, max_s: f64) -> Vec<(RtlPhase, Vector3<f64>)> {
    let mut seen: Vec<(RtlPhase, Vector3<f64>)> = Vec::new();
    let disarmed = h.run_until(max_s, |s| {
        if let Some(p) = s.autopilot().rtl_phase()
            && seen.last().is_none_or(|(q, _)| std::mem::discriminant(q) != std::mem::discriminant(&p))
        {
            seen.push((p, s.position_enu_m()));
        }
        !s.armed()
    });
    assert!(disarmed, "never disarmed; phases {seen:?}, at {:?}", h.sim.position_enu_m());
    seen
}

#[test]
fn return_to_launch_climbs_returns_descends_waits_lands_at_home_and_disarms() {
    let mut h = with_params(&[("RTL_RETURN_ALT", 8.0), ("RTL_DESCEND_ALT", 4.0), ("RTL_LAND_DELAY", 2.0)]);
    airborne(&mut h);
    let away = Vector3::new(18.0, 12.0, 2.5);
    assert_eq!(h.ack_of(goto_int(&h.sim, away, -1.0)).result, result::ACCEPTED);
    assert!(h.run_until(30.0, |s| (s.position_enu_m() - away).norm() < 0.2));
    h.clear_log();
    let ack = h.ack_of(command(cmd::NAV_RETURN_TO_LAUNCH, [0.0; 7], 0));
    assert_eq!((ack.command, ack.result), (cmd::NAV_RETURN_TO_LAUNCH, result::ACCEPTED));
    assert_eq!(h.sim.mode(), Px4Mode::AutoRtl);
    let mut top_m = 0.0f64;
    let mut landing_seen = false;
    let mut seen: Vec<(RtlPhase, Vector3<f64>)> = Vec::new();
    let mut loiter_started_s = 0.0;
    let mut land_started_s = 0.0;
    let disarmed = h.run_until(90.0, |s| {
        top_m = top_m.max(s.position_enu_m().z);
        landing_seen |= s.landed_state() == LandedState::Landing;
        if let Some(p) = s.autopilot().rtl_phase()
            && seen.last().is_none_or(|(q, _)| std::mem::discriminant(q) != std::mem::discriminant(&p))
        {
            match p {
                RtlPhase::Loiter { .. } => loiter_started_s = s.now().as_secs_f64(),
                RtlPhase::Land => land_started_s = s.now().as_secs_f64(),
                _ => {}
            }
            seen.push((p, s.position_enu_m()));
        }
        !s.armed()
    });
    assert!(disarmed, "never disarmed; phases {seen:?} at {:?}", h.sim.position_enu_m());
    let order: Vec<_> = seen.iter().map(|(p, _)| std::mem::discriminant(p)).collect();
    let want: Vec<_> = [
        RtlPhase::Climb,
        RtlPhase::Return,
        RtlPhase::Descend,
        RtlPhase::Loiter { until: None },
        RtlPhase::Land,
    ]
    .iter()
    .map(std::mem::discriminant)
    .collect();
    assert_eq!(order, want, "{seen:?}");
    // Climbed over the start point to RTL_RETURN_ALT (measured 8.06 m at the top).
    assert!((top_m - 8.0).abs() < 0.15, "top {top_m}");
    let return_start = seen[1].1;
    assert!((return_start.xy() - away.xy()).norm() < 0.3 && (return_start.z - 8.0).abs() < 0.8);
    // The descent began above home, the loiter at RTL_DESCEND_ALT, for RTL_LAND_DELAY.
    assert!(seen[2].1.xy().norm() < 0.3 && (seen[2].1.z - 8.0).abs() < 0.8, "{:?}", seen[2]);
    assert!(seen[3].1.xy().norm() < 0.3 && (seen[3].1.z - 4.0).abs() < 0.8, "{:?}", seen[3]);
    assert!((land_started_s - loiter_started_s - 2.0).abs() < 0.01);
    // Landed at home and disarmed by itself (COM_DISARM_LAND).
    assert!(landing_seen, "LANDING while it came down");
    let end = h.sim.position_enu_m();
    assert!(end.xy().norm() < 0.3 && end.z.abs() < 0.05, "landed at {end:?}");
    assert_eq!(h.sim.landed_state(), LandedState::OnGround);
}

#[test]
fn return_flies_to_the_closest_rally_point_and_a_negative_delay_never_lands() {
    let mut h = with_params(&[("RTL_RETURN_ALT", 5.0), ("RTL_DESCEND_ALT", 3.0), ("RTL_LAND_DELAY", -1.0)]);
    let rally: Vec<_> = [Vector3::new(30.0, 0.0, 0.0), Vector3::new(-12.0, 4.0, 0.0)]
        .iter()
        .map(|p| {
            let (lat, lon, _) = h.sim.origin().to_geodetic(p);
            #[allow(deprecated)] // the frame QGroundControl still sends
            MISSION_ITEM_INT_DATA {
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command: MavCmd::MAV_CMD_NAV_RALLY_POINT,
                x: (lat * 1e7).round() as i32,
                y: (lon * 1e7).round() as i32,
                z: 0.0,
                mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
                ..MISSION_ITEM_INT_DATA::DEFAULT
            }
        })
        .collect();
    h.sim.set_rally_points(rally);
    airborne(&mut h);
    let away = Vector3::new(-9.0, 2.0, 2.5);
    assert_eq!(h.ack_of(goto_int(&h.sim, away, -1.0)).result, result::ACCEPTED);
    assert!(h.run_until(20.0, |s| (s.position_enu_m() - away).norm() < 0.2));
    // By DO_SET_MODE this time: AUTO (4), RTL (5).
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoRtl)).result, result::ACCEPTED);
    h.run_for(30.0);
    // From (−9, 2) the rally point at (−12, 4) is closer (3.6 m) than home (9.2 m) and the
    // other one (39 m); RTL_DESCEND_ALT 3 m above it, holding there with RTL_LAND_DELAY −1.
    // Measured 4 mm off; 0.1 m allowed.
    let at = h.sim.position_enu_m();
    assert!((at - Vector3::new(-12.0, 4.0, 3.0)).norm() < 0.1, "loitering at {at:?}");
    assert!(matches!(h.sim.autopilot().rtl_phase(), Some(RtlPhase::Loiter { until: None })));
    assert!(h.sim.armed());
}

#[test]
fn offboard_loss_with_com_obl_rc_act_3_returns_and_lands_at_home() {
    let mut h = with_params(&[("COM_OBL_RC_ACT", 3.0), ("RTL_RETURN_ALT", 4.0), ("RTL_DESCEND_ALT", 3.0)]);
    h.hover_offboard(2.0);
    h.stop_stream();
    assert!(h.run_until(3.0, |s| s.mode() == Px4Mode::AutoRtl), "failsafe to AUTO.RTL");
    let warnings = h.statustexts_since(rendezvous_common::time::SimTime::ZERO);
    assert!(warnings.iter().any(|(_, t)| t == "Offboard lost: return (AUTO.RTL)"), "{warnings:?}");
    let seen = fly_rtl(&mut h, 60.0);
    assert_eq!(seen.last().map(|(p, _)| *p), Some(RtlPhase::Land), "{seen:?}");
    let end = h.sim.position_enu_m();
    assert!(end.xy().norm() < 0.3 && end.z.abs() < 0.05, "landed at {end:?}");
}

/// A mission item at ENU `enu_m` [m] (z above home), as QGroundControl uploads it.
#[allow(deprecated)] // MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, as clients still send it
fn item(
    sim: &Sim,
    seq: u16,
    command: MavCmd,
    params: [f32; 4],
    enu_m: Vector3<f64>,
) -> MISSION_ITEM_INT_DATA {
    let (lat, lon, _) = sim.origin().to_geodetic(&enu_m);
    let frame = if command as u32 >= 176 {
        MavFrame::MAV_FRAME_MISSION
    } else {
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    };
    MISSION_ITEM_INT_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: enu_m.z as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// (sim time [s], seq) of a logged message.
type Stamped = Vec<(f64, u16)>;

/// Every MISSION_ITEM_REACHED, and every MISSION_CURRENT, logged.
fn mission_messages(h: &Harness) -> (Stamped, Stamped) {
    let (mut reached, mut current) = (Vec::new(), Vec::new());
    for (t, o) in &h.log {
        match &o.message {
            rendezvous_vehicle::OutMessage::Mav(MavMessage::MISSION_ITEM_REACHED(r)) => {
                reached.push((t.as_secs_f64(), r.seq))
            }
            rendezvous_vehicle::OutMessage::Mav(MavMessage::MISSION_CURRENT(c)) => {
                current.push((t.as_secs_f64(), c.seq))
            }
            _ => {}
        }
    }
    (reached, current)
}

#[test]
fn a_mission_runs_its_items_in_order_with_holds_jumps_speed_and_a_landing() {
    let mut h = Harness::default_vehicle();
    let v = |x, y, z| Vector3::new(x, y, z);
    let s = &h.sim;
    let nan = f32::NAN;
    // Acceptance radius 1 m on every waypoint (param2), NAV_ACC_RAD's 10 m otherwise.
    let items = vec![
        item(s, 0, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, nan], v(0.0, 0.0, 5.0)),
        item(s, 1, MavCmd::MAV_CMD_NAV_WAYPOINT, [2.0, 1.0, 0.0, nan], v(20.0, 0.0, 5.0)),
        item(s, 2, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 1.0, 0.0, nan], v(20.0, 12.0, 5.0)),
        item(s, 3, MavCmd::MAV_CMD_DO_JUMP, [1.0, 1.0, 0.0, 0.0], v(0.0, 0.0, 0.0)),
        item(s, 4, MavCmd::MAV_CMD_DO_CHANGE_SPEED, [1.0, 2.0, -1.0, 0.0], v(0.0, 0.0, 0.0)),
        item(s, 5, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 1.0, 0.0, nan], v(0.0, 12.0, 5.0)),
        item(s, 6, MavCmd::MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, nan], v(0.0, 0.0, 0.0)),
    ];
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::DENIED, "no mission yet");
    h.sim.set_mission(items);
    h.run_for(1.5);
    let (_, current) = mission_messages(&h);
    assert!(current.len() >= 2 && current.iter().all(|(_, s)| *s == 0), "1 Hz while set: {current:?}");
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    let mut fastest_to_c = 0.0f64;
    let mut first_within_a = None;
    let mut landing_seen = false;
    let disarmed = h.run_until(150.0, |s| {
        let p = s.position_enu_m();
        landing_seen |= s.landed_state() == LandedState::Landing;
        if first_within_a.is_none() && (p - v(20.0, 0.0, 5.0)).norm() < 1.0 {
            first_within_a = Some(s.now().as_secs_f64());
        }
        // The leg to item 5 runs from x = 20 m to 0; from x = 12 m the turn at item 2 (entered
        // still braking, 1 m short) has settled (2.14 m/s at x = 15 m, 2.00 from x = 13 m).
        if s.autopilot().mission().is_some_and(|m| m.current_seq() == 5) && (4.0..12.0).contains(&p.x) {
            fastest_to_c = fastest_to_c.max(horizontal_speed_mps(s));
        }
        !s.armed()
    });
    assert!(
        disarmed,
        "mission never ended in a landing: at {:?}, mode {}",
        h.sim.position_enu_m(),
        h.sim.mode()
    );
    let (reached, current) = mission_messages(&h);
    let seqs: Vec<u16> = reached.iter().map(|(_, s)| *s).collect();
    // The jump (item 3) repeats 1 → 2 once (PX4's count), is never itself reached.
    assert_eq!(seqs, [0, 1, 2, 1, 2, 4, 5, 6], "{reached:?}");
    // MISSION_CURRENT follows among its periodic repeats; DO items pass within a step, so
    // only navigation items are ever current; the last stays current once landed.
    let mut changes: Vec<u16> = current.iter().map(|(_, s)| *s).collect();
    changes.dedup();
    assert_eq!(changes, [0, 1, 2, 1, 2, 5, 6], "{current:?}");
    // Item 1's 2 s hold began when the vehicle came within its 1 m (the reached event
    // comes 2 s later, within the step).
    let hold = reached[1].0 - first_within_a.unwrap();
    assert!((hold - 2.0).abs() < 0.01, "held {hold} s");
    // DO_CHANGE_SPEED 2 m/s (below the 3 m/s cruise) on the leg to item 5: measured 2.00.
    assert!((fastest_to_c - 2.0).abs() < 0.05, "{fastest_to_c}");
    let end = h.sim.position_enu_m();
    assert!(end.xy().norm() < 0.2 && end.z.abs() < 0.05, "landed at {end:?}");
    assert!(landing_seen, "LANDING while the land item came down");
    assert_eq!(h.sim.mode(), Px4Mode::AutoMission);
}

#[test]
fn pause_by_auto_loiter_resume_by_auto_mission_and_set_current() {
    let mut h = Harness::default_vehicle();
    let v = |x, y, z| Vector3::new(x, y, z);
    let s = &h.sim;
    let nan = f32::NAN;
    let items = vec![
        item(s, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 1.0, 0.0, nan], v(30.0, 0.0, 2.5)),
        item(s, 1, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 1.0, 0.0, nan], v(0.0, 10.0, 2.5)),
        item(s, 2, MavCmd::MAV_CMD_NAV_LOITER_UNLIM, [0.0, 0.0, 0.0, nan], v(-10.0, 0.0, 2.5)),
    ];
    h.sim.set_mission(items);
    airborne(&mut h);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    assert!(h.run_until(10.0, |s| s.position_enu_m().x > 10.0));
    // Pause: AUTO.LOITER holds short of item 0; the mission keeps it current.
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoLoiter)).result, result::ACCEPTED);
    h.run_for(4.0);
    let paused = h.sim.position_enu_m();
    assert!(paused.x < 25.0 && h.sim.state().velocity_mps.norm() < 0.05, "holding at {paused:?}");
    assert_eq!(h.sim.autopilot().mission().map(|m| m.current_seq()), Some(0));
    // Resume: on to item 0, then 1.
    h.clear_log();
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    assert!(h.run_until(30.0, |s| s.autopilot().mission().is_some_and(|m| m.current_seq() == 1)));
    assert!((h.sim.position_enu_m() - v(30.0, 0.0, 2.5)).norm() < 1.0, "item 0 reached");
    assert_eq!(mission_messages(&h).0.first().map(|(_, s)| *s), Some(0));
    // DO_SET_MISSION_CURRENT to item 2 (the unlimited loiter), then MISSION_SET_CURRENT to 1.
    h.clear_log();
    let set = command(cmd::DO_SET_MISSION_CURRENT, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
    assert_eq!(h.ack_of(set).result, result::ACCEPTED);
    let bad = command(cmd::DO_SET_MISSION_CURRENT, [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
    assert_eq!(h.ack_of(bad).result, result::DENIED, "no item 3");
    assert!(h.run_until(40.0, |s| (s.position_enu_m() - v(-10.0, 0.0, 2.5)).norm() < 0.1));
    h.run_for(5.0);
    assert_eq!(h.sim.mode(), Px4Mode::AutoMission, "an unlimited loiter never ends");
    assert!((h.sim.position_enu_m() - v(-10.0, 0.0, 2.5)).norm() < 0.1);
    let (_, current) = mission_messages(&h);
    assert_eq!(current.first().map(|(_, s)| *s), Some(2), "MISSION_CURRENT at once: {current:?}");
    #[allow(deprecated)] // superseded upstream, still what QGroundControl sends
    let msc = MavMessage::MISSION_SET_CURRENT(mavlink::dialects::common::MISSION_SET_CURRENT_DATA {
        seq: 1,
        target_system: 1,
        target_component: 1,
    });
    h.send(msg(&msc));
    assert!(h.run_until(30.0, |s| (s.position_enu_m() - v(0.0, 10.0, 2.5)).norm() < 1.0));
    assert!(h.run_until(30.0, |s| s.autopilot().mission().is_some_and(|m| m.current_seq() == 2)));
}
