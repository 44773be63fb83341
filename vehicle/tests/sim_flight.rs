//! The sim flown through MAVLink as a ground station would: takeoff, landing, OFFBOARD and
//! its type masks, the failsafes. Expectations come from docs/interop.md and from the tracking
//! law itself (a = a_ff + kp·(p_des − p) + kd·(v_des − v)), not from the code under test.

mod harness;

use harness::*;
use mavlink::dialects::common::{MavMessage, MavParamType, MavSeverity};
use nalgebra::Vector3;
use rendezvous_common::frames::wrap_pi;
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::mask::{bits, masks};
use rendezvous_common::time::SimTime;
use rendezvous_vehicle::autopilot::LandedState;
use rendezvous_vehicle::params::ParamOverride;
use rendezvous_vehicle::sim::{FORCE_ARM_MAGIC, cmd};
use rendezvous_vehicle::{Sim, SimConfig};
use std::f64::consts::FRAC_PI_2;

fn with_params(params: &[(&str, f64)]) -> Harness {
    let mut c = SimConfig::new(1);
    c.param_overrides = params.iter().map(|(n, v)| ParamOverride::new(n, *v)).collect();
    Harness::new(c)
}

/// Heartbeat custom modes in the log, deduplicated in order.
fn heartbeat_modes(h: &Harness) -> Vec<u32> {
    let mut v: Vec<u32> = Vec::new();
    for (_, o) in &h.log {
        if let rendezvous_vehicle::OutMessage::Mav(MavMessage::HEARTBEAT(hb)) = &o.message
            && v.last() != Some(&hb.custom_mode)
        {
            v.push(hb.custom_mode);
        }
    }
    v
}

/// EXTENDED_SYS_STATE landed states in the log, deduplicated in order.
fn landed_states(h: &Harness) -> Vec<u8> {
    let mut v: Vec<u8> = Vec::new();
    for (_, o) in &h.log {
        if let rendezvous_vehicle::OutMessage::Mav(MavMessage::EXTENDED_SYS_STATE(e)) = &o.message
            && v.last() != Some(&(e.landed_state as u8))
        {
            v.push(e.landed_state as u8);
        }
    }
    v
}

fn take_off(h: &mut Harness) {
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    let ack = h.ack_of(takeoff_cmd());
    assert_eq!((ack.command, ack.result), (cmd::NAV_TAKEOFF, result::ACCEPTED));
    assert_eq!(h.sim.mode(), Px4Mode::AutoTakeoff);
    assert!(h.run_until(15.0, |s| s.mode() == Px4Mode::AutoLoiter), "takeoff completes");
}

#[test]
fn takeoff_climbs_to_mis_takeoff_alt_then_loiters() {
    let mut h = Harness::default_vehicle();
    h.run_for(0.5);
    take_off(&mut h);
    h.run_for(3.0);
    let z = h.sim.position_enu_m().z;
    assert!((z - 2.5).abs() < 0.1, "hover at MIS_TAKEOFF_ALT 2.5 m, got {z}");
    assert!(h.sim.position_enu_m().xy().norm() < 0.05, "straight up");
    assert_eq!(h.sim.landed_state(), LandedState::InAir);
    // docs/interop.md item 12: ON_GROUND → TAKEOFF → IN_AIR; POSCTL → AUTO.TAKEOFF → AUTO.LOITER.
    assert_eq!(landed_states(&h), vec![1, 3, 2]);
    assert_eq!(heartbeat_modes(&h), vec![196_608, 33_816_576, 50_593_792]);
}

#[test]
fn a_higher_mis_takeoff_alt_hovers_higher() {
    let mut h = Harness::default_vehicle();
    let out = h.send(param_set("MIS_TAKEOFF_ALT", 5.0, MavParamType::MAV_PARAM_TYPE_REAL32));
    let echo: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.message {
            rendezvous_vehicle::OutMessage::Mav(MavMessage::PARAM_VALUE(p)) => {
                Some((o.to.clone(), p.clone()))
            }
            _ => None,
        })
        .collect();
    assert_eq!(echo.len(), 1);
    assert_eq!(echo[0].0, rendezvous_vehicle::Destination::All, "a change is broadcast");
    assert_eq!((echo[0].1.param_id.to_str().unwrap(), echo[0].1.param_value), ("MIS_TAKEOFF_ALT", 5.0));
    take_off(&mut h);
    h.run_for(3.0);
    let z = h.sim.position_enu_m().z;
    assert!((z - 5.0).abs() < 0.1, "hover at 5 m, got {z}");
}

#[test]
fn takeoff_while_disarmed_selects_auto_takeoff_and_arming_climbs() {
    // QGroundControl's Takeoff button: NAV_TAKEOFF (here to 494 m AMSL: 6 m above the
    // 488 m home), then ARM (docs/interop.md item 22).
    let mut h = Harness::default_vehicle();
    let ack =
        h.ack_of(command(cmd::NAV_TAKEOFF, [f32::NAN, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 494.0], 0));
    assert_eq!((ack.command, ack.result), (cmd::NAV_TAKEOFF, result::ACCEPTED));
    assert_eq!((h.sim.mode(), h.sim.armed()), (Px4Mode::AutoTakeoff, false));
    h.run_for(1.0);
    assert_eq!(h.sim.position_enu_m().z, 0.0, "no climb while disarmed");
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert!(h.run_until(15.0, |s| s.mode() == Px4Mode::AutoLoiter), "takeoff completes");
    h.run_for(2.0);
    let z = h.sim.position_enu_m().z;
    assert!((z - 6.0).abs() < 0.1, "hover at the commanded 6 m, got {z}");
}

#[test]
fn takeoff_altitude_from_param7_is_amsl_and_never_below_mis_takeoff_alt() {
    let mut h = Harness::default_vehicle();
    h.ack_of(arm_cmd());
    // Origin 488 m AMSL, home on the ground: 494 m AMSL is 6 m up.
    let ack =
        h.ack_of(command(cmd::NAV_TAKEOFF, [f32::NAN, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 494.0], 0));
    assert_eq!(ack.result, result::ACCEPTED);
    assert!(h.run_until(15.0, |s| s.mode() == Px4Mode::AutoLoiter));
    h.run_for(2.0);
    assert!((h.sim.position_enu_m().z - 6.0).abs() < 0.1);
    let mut low = Harness::default_vehicle();
    low.ack_of(arm_cmd());
    low.ack_of(command(cmd::NAV_TAKEOFF, [0.0; 7], 0)); // 0 m AMSL: below home
    assert!(low.run_until(15.0, |s| s.mode() == Px4Mode::AutoLoiter));
    low.run_for(2.0);
    assert!((low.sim.position_enu_m().z - 2.5).abs() < 0.1);
}

#[test]
fn land_descends_at_mpc_land_speed_touches_down_and_disarms_after_com_disarm_land() {
    let mut h = Harness::default_vehicle();
    take_off(&mut h);
    h.run_for(1.0);
    let ack = h.ack_of(land_cmd());
    assert_eq!((ack.command, ack.result), (cmd::NAV_LAND, result::ACCEPTED));
    assert_eq!(h.sim.mode(), Px4Mode::AutoLand);
    h.run_for(1.5);
    assert_eq!(h.sim.landed_state(), LandedState::Landing);
    let vz = h.sim.state().velocity_mps.z;
    assert!((vz + 0.7).abs() < 0.05, "descends at MPC_LAND_SPEED 0.7 m/s, got {vz}");
    assert!(h.run_until(10.0, |s| s.landed_state() == LandedState::OnGround), "touchdown");
    let touchdown = h.sim.now().as_secs_f64();
    assert!(h.sim.armed());
    assert!(h.run_until(5.0, |s| !s.armed()), "auto-disarm");
    let delay = h.sim.now().as_secs_f64() - touchdown;
    assert!((delay - 2.0).abs() < 0.05, "COM_DISARM_LAND 2 s, got {delay}");
    assert_eq!(h.sim.position_enu_m().z, 0.0);
    assert_eq!(landed_states(&h), vec![1, 3, 2, 4, 1]);
    // The next HEARTBEAT shows it disarmed (base_mode without SAFETY_ARMED, STANDBY).
    h.run_for(1.0);
    let last_hb = h.log.iter().rev().find_map(|(_, o)| match &o.message {
        rendezvous_vehicle::OutMessage::Mav(MavMessage::HEARTBEAT(hb)) => Some(hb.clone()),
        _ => None,
    });
    let hb = last_hb.unwrap();
    assert_eq!((hb.base_mode.bits() & 128, hb.system_status as u8), (0, 3));
}

#[test]
fn com_disarm_land_is_honoured() {
    let mut h = with_params(&[("COM_DISARM_LAND", 0.5)]);
    take_off(&mut h);
    h.ack_of(land_cmd());
    assert!(h.run_until(10.0, |s| s.landed_state() == LandedState::OnGround));
    let t = h.sim.now().as_secs_f64();
    assert!(h.run_until(2.0, |s| !s.armed()));
    assert!((h.sim.now().as_secs_f64() - t - 0.5).abs() < 0.01);
}

#[test]
fn armed_without_takeoff_disarms_after_com_disarm_prflt() {
    let mut h = with_params(&[("COM_DISARM_PRFLT", 1.0)]);
    h.ack_of(arm_cmd());
    let armed_at = h.sim.now().as_secs_f64();
    assert!(h.run_until(3.0, |s| !s.armed()));
    let delay = h.sim.now().as_secs_f64() - armed_at;
    assert!((delay - 1.0).abs() < 0.01, "{delay}");
    assert!(h.statustexts_since(SimTime::ZERO).iter().any(|(_, t)| t.contains("no takeoff")));
    // Idle on the ground never lifted it.
    assert_eq!(h.sim.position_enu_m().z, 0.0);
}

#[test]
fn arming_refusals_come_with_a_reason() {
    // Battery below BAT_CRIT_THR: DENIED.
    let mut h = Harness::default_vehicle();
    h.sim.set_state_of_charge(0.05);
    let before = h.sim.now();
    let ack = h.ack_of(arm_cmd());
    assert_eq!((ack.command, ack.result), (cmd::COMPONENT_ARM_DISARM, result::DENIED));
    let texts = h.statustexts_since(before);
    assert!(
        texts.iter().any(|(sev, t)| *sev == MavSeverity::MAV_SEVERITY_CRITICAL && t.contains("battery")),
        "{texts:?}"
    );
    assert!(!h.sim.armed());
    // Forced arming bypasses the checks.
    let ack =
        h.ack_of(command(cmd::COMPONENT_ARM_DISARM, [1.0, FORCE_ARM_MAGIC, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    assert_eq!(ack.result, result::ACCEPTED);
    assert!(h.sim.armed());

    // Already in the air (falling after a forced disarm): TEMPORARILY_REJECTED.
    let mut h = Harness::default_vehicle();
    take_off(&mut h);
    let ack = h.ack_of(disarm_cmd(false));
    assert_eq!(ack.result, result::TEMPORARILY_REJECTED, "no disarm in the air without force");
    assert!(h.sim.armed());
    assert_eq!(h.ack_of(disarm_cmd(true)).result, result::ACCEPTED);
    assert!(!h.sim.armed());
    h.run_for(0.05);
    let before = h.sim.now();
    let ack = h.ack_of(arm_cmd());
    assert_eq!(ack.result, result::TEMPORARILY_REJECTED);
    assert!(h.statustexts_since(before).iter().any(|(_, t)| t.contains("not landed")));
    assert!(h.run_until(5.0, |s| s.landed_state() == LandedState::OnGround), "falls and lands");
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
}

#[test]
fn offboard_entry_needs_setpoints_at_two_hertz() {
    // None at all.
    let mut h = Harness::default_vehicle();
    let ack = h.ack_of(mode_cmd(Px4Mode::Offboard));
    assert_eq!((ack.command, ack.result), (cmd::DO_SET_MODE, result::TEMPORARILY_REJECTED));
    assert_eq!(h.sim.mode(), Px4Mode::Posctl);
    // One setpoint 0.6 s ago is not a stream ...
    h.send(msg(&hold_ned(10, [0.0, 0.0, -1.0])));
    h.run_for(0.6);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::TEMPORARILY_REJECTED);
    // ... but one just sent starts one (MAVSDK's flow: set a setpoint, start offboard).
    let mut first = Harness::default_vehicle();
    first.send(msg(&hold_ned(10, [0.0, 0.0, -1.0])));
    assert_eq!(first.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::ACCEPTED);
    // 1 Hz is too slow.
    let mut slow = Harness::default_vehicle();
    slow.stream(1.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -1.0]));
    slow.run_for(3.0);
    assert_eq!(slow.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::TEMPORARILY_REJECTED);
    // 2 Hz is enough; the HEARTBEAT shows OFFBOARD within 1 s.
    let mut ok = Harness::default_vehicle();
    ok.stream(2.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -1.0]));
    ok.run_for(1.2);
    assert_eq!(ok.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::ACCEPTED);
    let t0 = ok.sim.now();
    ok.run_for(1.0);
    let shown = ok.log.iter().any(|(t, o)| {
        *t > t0 && matches!(&o.message, rendezvous_vehicle::OutMessage::Mav(MavMessage::HEARTBEAT(hb)) if hb.custom_mode == Px4Mode::Offboard.custom_mode())
    });
    assert!(shown);
    // A stream that stopped more than 0.5 s ago no longer qualifies.
    let mut stale = Harness::default_vehicle();
    stale.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -1.0]));
    stale.run_for(1.0);
    stale.stop_stream();
    stale.run_for(0.6);
    assert_eq!(stale.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::TEMPORARILY_REJECTED);
}

#[test]
fn offboard_flies_the_stream_and_takes_off_from_the_ground() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(1.5);
    assert_eq!(h.sim.mode(), Px4Mode::Offboard);
    assert_eq!(h.sim.landed_state(), LandedState::InAir);
    // NED (2, 1, -3): 1 m east, 2 m north, 3 m up.
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [2.0, 1.0, -3.0]));
    h.run_for(4.0);
    let p = h.sim.position_enu_m();
    assert!((p - Vector3::new(1.0, 2.0, 3.0)).norm() < 0.02, "{p}");
}

/// Hovering at 2 m in OFFBOARD, then the stream stops: COM_OBL_RC_ACT decides.
fn loss_case(action: i32) -> (Harness, f64) {
    let mut h = with_params(&[("COM_OBL_RC_ACT", f64::from(action))]);
    h.hover_offboard(2.0);
    h.stop_stream();
    let last = h.last_stream_time_s(0.02);
    let before = h.sim.now();
    assert!(h.run_until(3.0, |s| s.mode() != Px4Mode::Offboard), "failsafe for {action}");
    let after = h.sim.now().as_secs_f64() - last;
    let warnings = h.statustexts_since(before);
    assert!(
        warnings
            .iter()
            .any(|(sev, t)| *sev == MavSeverity::MAV_SEVERITY_WARNING && t.starts_with("Offboard lost")),
        "{warnings:?}"
    );
    (h, after)
}

#[test]
fn setpoint_loss_triggers_com_obl_rc_act_after_com_of_loss_t() {
    let last_setpoint_tolerance = 0.0025; // the loss shows after the tick that finds it
    for (action, mode) in
        [(0, Px4Mode::Posctl), (4, Px4Mode::AutoLand), (5, Px4Mode::AutoLoiter), (7, Px4Mode::AutoLand)]
    {
        let (mut h, after) = loss_case(action);
        assert!(after > 1.0 && after <= 1.0 + last_setpoint_tolerance, "{action}: after {after} s");
        assert_eq!(h.sim.mode(), mode, "COM_OBL_RC_ACT {action}");
        match action {
            0 | 5 => {
                // Holds where it was.
                let p = h.sim.position_enu_m();
                h.run_for(2.0);
                assert!((h.sim.position_enu_m() - p).norm() < 0.05);
                assert!((h.sim.position_enu_m().z - 2.0).abs() < 0.05);
                assert!(h.sim.armed());
            }
            _ => {
                // Lands, then disarms.
                assert!(h.run_until(10.0, |s| !s.armed()));
                assert_eq!(h.sim.position_enu_m().z, 0.0);
            }
        }
    }
}

#[test]
fn setpoint_loss_on_the_ground_with_action_7_disarms() {
    let mut h = with_params(&[("COM_OBL_RC_ACT", 7.0)]);
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, 0.0]));
    h.run_for(0.1);
    h.ack_of(arm_cmd());
    h.ack_of(mode_cmd(Px4Mode::Offboard));
    h.run_for(0.5);
    h.stop_stream();
    assert!(h.run_until(2.0, |s| !s.armed()));
    assert_ne!(h.sim.mode(), Px4Mode::Offboard);
}

#[test]
fn com_of_loss_t_sets_the_timeout() {
    let mut h = with_params(&[("COM_OF_LOSS_T", 0.3)]);
    h.hover_offboard(1.0);
    h.stop_stream();
    let t0 = h.last_stream_time_s(0.02);
    assert!(h.run_until(2.0, |s| s.mode() != Px4Mode::Offboard));
    let dt = h.sim.now().as_secs_f64() - t0;
    assert!(dt > 0.3 && dt <= 0.3025, "{dt}");
}

/// What a supported mask means, derived from the bit table of docs/interop.md item 15:
/// (position, velocity, acceleration, yaw, yaw rate) or None if refused.
fn meaning(mask: u16) -> Option<(bool, bool, bool, bool, bool)> {
    let group = |bits: u16| match mask & bits {
        0 => Some(true),
        b if b == bits => Some(false),
        _ => None,
    };
    let (p, v, a) = (group(0x007)?, group(0x038)?, group(0x1C0)?);
    if mask & 0xF000 != 0 || !(p || v || a) || (a && mask & 0x200 != 0) {
        return None;
    }
    Some((p, v, a, mask & 0x400 == 0, mask & 0x800 == 0))
}

const SP_POS_NED: [f32; 3] = [1.0, -1.0, -2.5];
const SP_VEL_NED: [f32; 3] = [0.5, 0.3, -0.2];
const SP_ACC_NED: [f32; 3] = [1.0, -2.0, 0.5];
const SP_YAW_NED: f32 = 0.5;
const SP_YAW_RATE_NED: f32 = 0.3;

fn mask_setpoint(time_boot_ms: u32, mask: u16) -> MavMessage {
    setpoint(time_boot_ms, mask, SP_POS_NED, SP_VEL_NED, SP_ACC_NED, SP_YAW_NED, SP_YAW_RATE_NED)
}

fn ned(v: [f32; 3]) -> Vector3<f64> {
    // NED → ENU by the definition (x_enu = y_ned, y_enu = x_ned, z_enu = −z_ned).
    Vector3::new(f64::from(v[1]), f64::from(v[0]), -f64::from(v[2]))
}

fn hovering() -> Harness {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(2.0);
    h.stop_stream();
    h.clear_log();
    h
}

/// What a mask makes of the `SP_*` setpoint, read from MAVLink's bit table as PX4 reads it
/// (field i of x..az used iff bit i is clear), in ENU with NaN where a used group's axis is
/// not set; `None` if PX4 refuses it (nothing used, or FORCE_SET with an acceleration axis).
type Expected = (Option<Vector3<f64>>, Option<Vector3<f64>>, Option<Vector3<f64>>, bool, bool);

fn px4_reading(mask: u16) -> Option<Expected> {
    let used = |i: u32| mask >> i & 1 == 0;
    let translation = (0..9).any(used);
    if !translation || (mask & 0x200 != 0 && (6..9).any(used)) {
        return None;
    }
    let group = |first: u32, v: [f32; 3]| -> Option<Vector3<f64>> {
        let axes = [used(first), used(first + 1), used(first + 2)];
        if !axes.iter().any(|&u| u) {
            return None;
        }
        let ned = |k: usize| if axes[k] { f64::from(v[k]) } else { f64::NAN };
        // ENU x = NED y, ENU y = NED x, ENU z = −NED z.
        Some(Vector3::new(ned(1), ned(0), -ned(2)))
    };
    Some((group(0, SP_POS_NED), group(3, SP_VEL_NED), group(6, SP_ACC_NED), used(10), used(11)))
}

/// Equal, NaN matching NaN.
fn same(a: Option<Vector3<f64>>, b: Option<Vector3<f64>>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => a.iter().zip(b.iter()).all(|(x, y)| (x.is_nan() && y.is_nan()) || x == y),
        _ => false,
    }
}

#[test]
fn every_type_mask_is_applied_field_by_field_or_refused_whole() {
    let base = hovering();
    let mut accepted = 0;
    for mask in 0..=0x0FFFu16 {
        let mut h = Harness::from_sim(base.sim.clone());
        let t = h.sim.now().time_boot_ms() + 1;
        let out = h.send(msg(&mask_setpoint(t, mask)));
        let last = *h.sim.autopilot().offboard().last_setpoint().unwrap();
        match px4_reading(mask) {
            Some((p, v, a, yaw, rate)) => {
                accepted += 1;
                assert!(statustexts(&out).is_empty(), "0x{mask:03X} accepted silently");
                assert!(same(last.position_m, p), "0x{mask:03X}: {:?} vs {p:?}", last.position_m);
                assert!(same(last.velocity_mps, v), "0x{mask:03X}: {:?} vs {v:?}", last.velocity_mps);
                assert!(
                    same(last.acceleration_mps2, a),
                    "0x{mask:03X}: {:?} vs {a:?}",
                    last.acceleration_mps2
                );
                assert_eq!(last.yaw_rad.is_some(), yaw, "0x{mask:03X}");
                if yaw {
                    let want = wrap_pi(FRAC_PI_2 - f64::from(SP_YAW_NED));
                    assert!((last.yaw_rad.unwrap() - want).abs() < 1e-6);
                }
                assert_eq!(last.yaw_rate_radps.is_some(), rate, "0x{mask:03X}");
            }
            None => {
                // Still the hover setpoint: nothing of it applied.
                assert_eq!(last.position_m, Some(Vector3::new(0.0, 0.0, 2.0)), "0x{mask:03X} refused");
                assert_eq!(last.velocity_mps, None);
                let texts = statustexts(&out);
                assert_eq!(texts.len(), 1, "0x{mask:03X}: one STATUSTEXT, got {texts:?}");
                // Sent again: no second STATUSTEXT.
                let out = h.send(msg(&mask_setpoint(t + 1, mask)));
                assert!(statustexts(&out).is_empty(), "0x{mask:03X}: repeated refusal is quiet");
            }
        }
    }
    // 0..=0x0FFF: (511 · 2 − 448) translation and force patterns · 4 yaw combinations.
    assert_eq!(accepted, 574 * 4);
}

#[test]
fn a_partial_mask_flies_the_axes_it_sets() {
    let base = hovering();
    let mut h = Harness::from_sim(base.sim.clone());
    // North and east positions, a climb rate instead of a height, yaw: PX4 flies exactly that.
    let mask = bits::Z_IGNORE
        | bits::VX_IGNORE
        | bits::VY_IGNORE
        | bits::ACCELERATION_IGNORE
        | bits::YAW_RATE_IGNORE;
    h.stream(50.0, move |t| {
        setpoint(t.time_boot_ms(), mask, [1.0, -1.0, 0.0], [0.0, 0.0, -0.3], [0.0; 3], 0.0, 0.0)
    });
    h.run_for(4.0);
    let s = h.sim.state();
    // ENU: north 1 is y = 1, east −1 is x = −1 (measured: within 10 µm after 4 s); up at
    // 0.3 m/s (NED vz −0.3).
    assert!((s.position_m.x + 1.0).abs() < 1e-3 && (s.position_m.y - 1.0).abs() < 1e-3, "{}", s.position_m);
    assert!((s.velocity_mps.z - 0.3).abs() < 0.02, "{}", s.velocity_mps);
    assert!(s.position_m.z > 2.0 + 0.3 * 3.0, "climbing from 2 m: {}", s.position_m.z);
}

#[test]
fn supported_masks_fly_what_they_mean() {
    let base = hovering();
    let g = rendezvous_vehicle::control::position::PositionGains::default();
    let (kp, kd) = (
        Vector3::new(g.kp_xy_per_s2, g.kp_xy_per_s2, g.kp_z_per_s2),
        Vector3::new(g.kd_xy_per_s, g.kd_xy_per_s, g.kd_z_per_s),
    );
    for mask in (0..=0x0FFFu16).filter(|m| meaning(*m).is_some()) {
        let (p, v, a, yaw, rate) = meaning(mask).unwrap();
        let mut h = Harness::from_sim(base.sim.clone());
        h.stream(50.0, move |t| mask_setpoint(t.time_boot_ms(), mask));
        let yaw0 = h.sim.state().yaw_rad();
        // Acceleration alone keeps accelerating (downwards too, here): look at it in the
        // 1.3 s before it reaches the ground; the others settle in 3 s.
        let accelerating = !p && !v;
        h.run_for(if accelerating { 0.3 } else { 3.0 });
        let yaw_before = h.sim.state().yaw_rad();
        let velocity_before = h.sim.state().velocity_mps;
        h.run_for(1.0);
        let s = h.sim.state();
        let v_ff = if v { ned(SP_VEL_NED) } else { Vector3::zeros() };
        let a_ff = if a { ned(SP_ACC_NED) } else { Vector3::zeros() };
        if p {
            // At rest where a_ff + kp·(p − x) + kd·v_ff = 0 (the setpoint is re-sent, so it
            // does not run away).
            let x_eq = ned(SP_POS_NED) + (a_ff + kd.component_mul(&v_ff)).component_div(&kp);
            assert!((s.position_m - x_eq).norm() < 0.05, "0x{mask:03X}: {} vs {x_eq}", s.position_m);
        } else if v {
            // Steady velocity where a_ff + kd·(v_ff − v) = 0.
            let v_eq = v_ff + a_ff.component_div(&kd);
            assert!((s.velocity_mps - v_eq).norm() < 0.05, "0x{mask:03X}: {} vs {v_eq}", s.velocity_mps);
        } else {
            // Acceleration alone is applied as it is: the velocity grows by it each second,
            // less what body drag takes at up to 2.5 m/s (about a tenth on the Crazyflie).
            // Damping it as a velocity hold would gain only a/kd.
            let gained = s.velocity_mps - velocity_before;
            assert!(
                (gained - a_ff).norm() < 0.15 * a_ff.norm(),
                "0x{mask:03X}: gained {gained} in 1 s, sent {a_ff}"
            );
        }
        let turned = wrap_pi(s.yaw_rad() - yaw_before);
        if yaw {
            // A yaw rate sent with a fixed yaw is a contradiction the attitude loop settles
            // as a small offset: the target turns between resends, the rate feeds forward.
            let tolerance = if rate { 0.1 } else { 0.02 };
            let want = wrap_pi(FRAC_PI_2 - f64::from(SP_YAW_NED));
            assert!(wrap_pi(s.yaw_rad() - want).abs() < tolerance, "0x{mask:03X} yaw {}", s.yaw_rad());
        } else if rate {
            // Clockwise 0.3 rad/s (NED) is −0.3 rad/s ENU.
            assert!((turned + f64::from(SP_YAW_RATE_NED)).abs() < 0.03, "0x{mask:03X} turned {turned}");
        } else {
            assert!(wrap_pi(s.yaw_rad() - yaw0).abs() < 0.02, "0x{mask:03X} heading held");
        }
    }
}

#[test]
fn between_setpoints_the_last_one_is_extrapolated() {
    let mut h = hovering();
    // A straight line at 1 m/s north, sent at 5 Hz only.
    let start = h.sim.now().as_secs_f64();
    h.stream(5.0, move |t| {
        let dt = (t.as_secs_f64() - start) as f32;
        setpoint(
            t.time_boot_ms(),
            masks::POS_VEL_YAW | bits::YAW_IGNORE,
            [dt, 0.0, -2.0],
            [1.0, 0.0, 0.0],
            [0.0; 3],
            0.0,
            0.0,
        )
    });
    h.run_for(3.0);
    // Without extrapolation the vehicle would lag and stop between setpoints; with it, it
    // tracks the line to millimetres (PD with velocity feedforward).
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        h.tick(Vec::new());
        let t = h.sim.now().as_secs_f64() - start;
        let want = Vector3::new(0.0, t, 2.0);
        worst = worst.max((h.sim.position_enu_m() - want).norm());
    }
    assert!(worst < 0.03, "tracking error {worst} m");
}

#[test]
fn older_setpoints_never_move_the_target_back() {
    let mut h = hovering();
    let t = h.sim.now().time_boot_ms();
    h.send(msg(&hold_ned(t + 2000, [0.0, 2.0, -2.0])));
    // Duplicates and an overtaken one (older time_boot_ms) arrive afterwards.
    for _ in 0..100 {
        h.send(msg(&hold_ned(t + 1000, [0.0, -2.0, -2.0])));
        h.send(msg(&hold_ned(t + 2000, [0.0, -5.0, -2.0])));
        h.run_for(0.02);
    }
    // Time to settle: MPC_ACC_HOR (3 m/s²) makes a 2 m step take over 2 s.
    h.run_for(2.0);
    let p = h.sim.position_enu_m();
    assert!((p - Vector3::new(2.0, 0.0, 2.0)).norm() < 0.05, "{p}");
}

#[test]
fn body_ned_velocity_follows_the_heading() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard_facing(2.0, FRAC_PI_2 as f32); // facing east
    // BODY_NED forward 1 m/s, heading unchanged (yaw ignored): should fly east, where
    // LOCAL_NED would fly north.
    h.stream(50.0, |t| {
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut d) = setpoint(
            t.time_boot_ms(),
            masks::VELOCITY_YAW | bits::YAW_IGNORE,
            [0.0; 3],
            [1.0, 0.0, 0.0],
            [0.0; 3],
            0.0,
            0.0,
        ) else {
            unreachable!()
        };
        #[allow(deprecated)]
        {
            d.coordinate_frame = mavlink::dialects::common::MavFrame::MAV_FRAME_BODY_NED;
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)
    });
    h.run_for(2.0);
    let v = h.sim.state().velocity_mps;
    assert!((v - Vector3::new(1.0, 0.0, 0.0)).norm() < 0.05, "{v}");
}

#[test]
fn geofence_refuses_setpoints_outside_and_holds() {
    let mut h = with_params(&[("GF_MAX_HOR_DIST", 5.0), ("GF_MAX_VER_DIST", 4.0)]);
    h.hover_offboard(2.0);
    let before = h.sim.now();
    // 10 m north: outside the 5 m radius.
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [10.0, 0.0, -2.0]));
    h.run_for(2.0);
    let p = h.sim.position_enu_m();
    assert!((p - Vector3::new(0.0, 0.0, 2.0)).norm() < 0.05, "held at {p}");
    assert_eq!(h.sim.mode(), Px4Mode::Offboard, "refused setpoints keep the stream alive");
    let texts = h.statustexts_since(before);
    assert_eq!(texts.iter().filter(|(_, t)| t.starts_with("Geofence")).count(), 1, "{texts:?}");
    // Too high: refused as well.
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -6.0]));
    h.run_for(1.0);
    assert!((h.sim.position_enu_m().z - 2.0).abs() < 0.05);
    // Inside: accepted again.
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [3.0, 0.0, -3.0]));
    // MPC_ACC_HOR (3 m/s²) paces the 3 m step: about 3 s, then settling.
    h.run_for(5.0);
    assert!((h.sim.position_enu_m() - Vector3::new(0.0, 3.0, 3.0)).norm() < 0.05);
}

#[test]
fn geofence_breach_applies_gf_action() {
    for (action, mode) in [(1, Px4Mode::Offboard), (2, Px4Mode::AutoLoiter), (5, Px4Mode::AutoLand)] {
        let mut h = with_params(&[("GF_ACTION", f64::from(action))]);
        h.hover_offboard(2.0);
        h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [4.0, 0.0, -2.0]));
        h.run_for(3.0);
        // The fence closes around home with the vehicle 4 m out: a breach.
        let before = h.sim.now();
        h.send(param_set("GF_MAX_HOR_DIST", 3.0, MavParamType::MAV_PARAM_TYPE_REAL32));
        h.run_for(0.01);
        assert_eq!(h.sim.mode(), mode, "GF_ACTION {action}");
        let texts = h.statustexts_since(before);
        assert!(texts.iter().any(|(_, t)| t.starts_with("Geofence breached")), "{texts:?}");
        if action == 1 {
            // Warn: OFFBOARD holds where it is and refuses the outside setpoints.
            assert!(h.sim.autopilot().fence_holding());
            let p = h.sim.position_enu_m();
            h.run_for(1.0);
            assert!((h.sim.position_enu_m() - p).norm() < 0.05);
        }
    }
}

#[test]
fn flying_into_an_uploaded_exclusion_polygon_applies_gf_action() {
    use mavlink::dialects::common::{MavCmd, MavMissionResult, MavMissionType};
    // GF_ACTION 2 (the default): hold in AUTO.LOITER at the polygon's edge.
    let mut h = Harness::default_vehicle();
    h.hover_offboard(2.0);
    // A 2 m × 4 m exclusion box 3 m to 5 m east of home, across the path east.
    let corners = [[3.0, -2.0, 0.0], [5.0, -2.0, 0.0], [5.0, 2.0, 0.0], [3.0, 2.0, 0.0]];
    let fence: Vec<_> = corners
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let exclusion = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
            global_item(i as u16, exclusion, MavMissionType::MAV_MISSION_TYPE_FENCE, 4.0, c)
        })
        .collect();
    let ack = upload_items(&mut h, MavMissionType::MAV_MISSION_TYPE_FENCE, &fence);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    let before = h.sim.now();
    // 8 m east (NED y): outside the box, so the setpoint itself is taken; the path is not.
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 8.0, -2.0]));
    assert!(h.run_until(10.0, |s| s.mode() != Px4Mode::Offboard), "the breach ends OFFBOARD");
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
    let at_breach = h.sim.position_enu_m();
    // Checked every 1 ms step at under 3 m/s: the breach is within 1 cm of the edge at
    // x = 3 m, plus the 1e-7° vertex rounding (about 1 cm); 5 cm leaves room for both.
    assert!((at_breach.x - 3.0).abs() < 0.05 && at_breach.y.abs() < 0.05, "breached at {at_breach}");
    let texts = h.statustexts_since(before);
    assert!(texts.iter().any(|(_, t)| t == "Geofence breached: holding"), "{texts:?}");
    // Clearing the fence lifts it: the vehicle may fly on.
    let out =
        h.send(msg(&MavMessage::MISSION_CLEAR_ALL(mavlink::dialects::common::MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        })));
    assert_eq!(mav(&out).iter().filter(|m| matches!(m, MavMessage::MISSION_ACK(_))).count(), 1);
    h.send(mode_cmd(Px4Mode::Offboard));
    h.run_for(6.0);
    let p = h.sim.position_enu_m();
    assert!((p - Vector3::new(8.0, 0.0, 2.0)).norm() < 0.1, "flew on to {p}");
}

#[test]
fn low_and_critical_battery() {
    // COM_LOW_BAT_ACT 2: land at critical.
    let mut h = with_params(&[("COM_LOW_BAT_ACT", 2.0)]);
    take_off(&mut h);
    let t0 = h.sim.now();
    h.sim.set_state_of_charge(0.14);
    h.run_for(0.1);
    let texts = h.statustexts_since(t0);
    assert!(
        texts.iter().any(|(s, t)| *s == MavSeverity::MAV_SEVERITY_WARNING && t.contains("Low battery")),
        "{texts:?}"
    );
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter, "low only warns");
    let t1 = h.sim.now();
    h.sim.set_state_of_charge(0.06);
    h.run_for(0.1);
    assert_eq!(h.sim.mode(), Px4Mode::AutoLand);
    assert!(h.statustexts_since(t1).iter().any(|(s, _)| *s == MavSeverity::MAV_SEVERITY_CRITICAL));
    assert!(h.run_until(10.0, |s| !s.armed()), "lands and disarms");

    // COM_LOW_BAT_ACT 0 (default): warning only.
    let mut h = Harness::default_vehicle();
    take_off(&mut h);
    let t1 = h.sim.now();
    h.sim.set_state_of_charge(0.06);
    h.run_for(0.5);
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
    assert!(
        h.statustexts_since(t1)
            .iter()
            .any(|(s, t)| *s == MavSeverity::MAV_SEVERITY_CRITICAL && t.contains("Critical"))
    );
}

#[test]
fn gains_from_parameters_change_the_flight() {
    // A softer MPC_XY_P makes a 1 m step slower: compare the distance covered in 0.5 s,
    // with MPC_ACC_HOR at its largest so that the gain, not the acceleration limit, paces it.
    let covered = |p: f64| {
        let mut h = with_params(&[("MPC_XY_P", p), ("MPC_ACC_HOR", 15.0)]);
        h.hover_offboard(2.0);
        h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [1.0, 0.0, -2.0]));
        h.run_for(0.5);
        h.sim.position_enu_m().y
    };
    let (stiff, soft) = (covered(2.5), covered(0.5));
    assert!(stiff > soft + 0.2, "stiff {stiff} soft {soft}");
    // MPC_XY_VEL_MAX caps the speed of a long step.
    let mut h = with_params(&[("MPC_XY_VEL_MAX", 1.0)]);
    h.hover_offboard(2.0);
    h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [20.0, 0.0, -2.0]));
    let mut top: f64 = 0.0;
    for _ in 0..4000 {
        h.tick(Vec::new());
        top = top.max(h.sim.state().velocity_mps.xy().norm());
    }
    let cruise = h.sim.state().velocity_mps.xy().norm();
    assert!((cruise - 1.0).abs() < 0.02, "cruise {cruise}");
    // The attitude loop's lag lets the speed overshoot its limit briefly, never by much.
    assert!(top < 1.1, "top speed {top}");
}

#[test]
fn acceleration_limits_from_parameters_pace_a_step() {
    // A long step, so that the speed limit does not act before the acceleration limit: the
    // largest horizontal acceleration seen follows MPC_ACC_HOR (the attitude loop's lag
    // lets it overshoot a little; 15 % margin).
    let peak_accel = |limit: f64| {
        let mut h = with_params(&[("MPC_ACC_HOR", limit)]);
        h.hover_offboard(2.0);
        h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [20.0, 0.0, -2.0]));
        // Velocity differences over 20 ms windows: the mean acceleration in each.
        let window_s = 0.02;
        let (mut peak, mut last_v) = (0.0f64, h.sim.state().velocity_mps);
        for _ in 0..50 {
            h.run_for(window_s);
            let v = h.sim.state().velocity_mps;
            peak = peak.max(((v - last_v) / window_s).xy().norm());
            last_v = v;
        }
        peak
    };
    for limit in [2.0, 5.0] {
        let peak = peak_accel(limit);
        assert!(peak <= limit * 1.15 && peak >= limit * 0.85, "MPC_ACC_HOR {limit}: peak {peak} m/s²");
    }
}

#[test]
fn a_sim_is_deterministic() {
    let run = || {
        let mut c = SimConfig::new(1);
        c.wind = rendezvous_vehicle::WindModel {
            mean_mps: [1.0, 0.0, 0.0],
            gust_std_mps: [0.5; 3],
            gust_time_constant_s: 2.0,
        };
        c.seed = 42;
        let mut h = Harness::new(c);
        h.hover_offboard(1.0);
        h.run_for(1.0);
        (h.sim.state().clone(), h.log.len())
    };
    assert_eq!(run(), run());
}

#[test]
fn construction_errors_are_reported() {
    let mut c = SimConfig::new(1);
    c.physics_rate_hz = 5.0;
    assert!(Sim::new(c).unwrap_err().to_string().contains("physics rate"));
    assert!(Sim::new(SimConfig::new(0)).unwrap_err().to_string().contains("system id 0"));
    let mut c = SimConfig::new(1);
    c.param_overrides =
        vec![ParamOverride { name: "MIS_TAKEOFF_ALT".into(), value: -3.0, origin: "p.json:4".into() }];
    let e = Sim::new(c).unwrap_err().to_string();
    assert!(e.starts_with("p.json:4: parameter MIS_TAKEOFF_ALT"), "{e}");
    let mut c = SimConfig::new(1);
    c.param_overrides = vec![ParamOverride::new("MAV_SYS_ID", 9.0)];
    assert_eq!(Sim::new(c).unwrap().address().system_id, 9, "MAV_SYS_ID override sets the id");
    // Another physics rate runs too.
    let mut c = SimConfig::new(1);
    c.physics_rate_hz = 400.0;
    let mut h = Harness::new(c);
    take_off(&mut h);
    assert!((h.sim.position_enu_m().z - 2.5).abs() < 0.1);
}
