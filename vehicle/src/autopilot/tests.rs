//! The state machine alone, with observations made up by hand and time as an argument: no
//! physics, so every transition is checked at the exact step it is due.

use super::*;
use rendezvous_common::proto::SetpointFrame;

fn t(ms: u64) -> SimTime {
    SimTime::from_nanos(ms * 1_000_000)
}

fn home() -> Home {
    Home { position_m: Vector3::zeros(), yaw_rad: 0.0 }
}

/// Still, on the ground at time `ms`.
fn ground(ms: u64) -> Observation {
    Observation {
        now: t(ms),
        position_m: Vector3::zeros(),
        velocity_mps: Vector3::zeros(),
        yaw_rad: 0.0,
        on_ground: true,
        height_above_ground_m: 0.0,
        state_finite: true,
        battery_soc: 1.0,
    }
}

/// Still, `z` m up at time `ms`.
fn air(ms: u64, z: f64) -> Observation {
    Observation {
        position_m: Vector3::new(0.0, 0.0, z),
        on_ground: false,
        height_above_ground_m: z,
        ..ground(ms)
    }
}

fn hold_sp(z_ned: f32) -> LocalSetpoint {
    LocalSetpoint {
        frame: SetpointFrame::LocalNed,
        position_m: Some([0.0, 0.0, z_ned]),
        velocity_m_s: None,
        acceleration_m_s2: None,
        yaw_rad: None,
        yaw_rate_rad_s: None,
    }
}

const GCS: SenderId = (255, 190);

/// Armed in OFFBOARD, flying at 2 m, the last setpoint at `last_ms`.
fn flying_offboard(s: &Settings, last_ms: u64) -> Autopilot {
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), s, false).unwrap();
    let mut ms = 0;
    while ms <= last_ms {
        ap.on_setpoint(&air(ms, 2.0), s, &hold_sp(-2.0), GCS, ms as u32 + 1).unwrap();
        ap.update(&air(ms, 2.0), s);
        if ms == 20 {
            ap.set_mode(&air(ms, 2.0), s, Px4Mode::Offboard).unwrap();
        }
        ms += 20;
    }
    assert_eq!(ap.mode(), Px4Mode::Offboard);
    ap.drain_notices();
    ap
}

#[test]
fn offboard_loss_fires_exactly_after_com_of_loss_t_for_each_action() {
    for (action, mode, armed_after) in [
        (OffboardLossAction::PositionHold, Px4Mode::Posctl, true),
        (OffboardLossAction::Land, Px4Mode::AutoLand, true),
        (OffboardLossAction::Hold, Px4Mode::AutoLoiter, true),
        (OffboardLossAction::DisarmWhenLanded, Px4Mode::AutoLand, true),
    ] {
        let s = Settings { offboard_loss_action: action, ..Settings::default() };
        let mut ap = flying_offboard(&s, 1000);
        // 1.000 s after the last setpoint: still fine.
        ap.update(&air(2000, 2.0), &s);
        assert_eq!(ap.mode(), Px4Mode::Offboard, "{action:?}");
        assert!(ap.drain_notices().is_empty());
        ap.update(&air(2001, 2.0), &s);
        assert_eq!(ap.mode(), mode, "{action:?}");
        assert_eq!(ap.armed(), armed_after);
        let n = ap.drain_notices();
        assert_eq!(n.len(), 1, "{n:?}");
        assert_eq!(n[0].severity, MavSeverity::MAV_SEVERITY_WARNING);
        // Once: the next steps do not repeat it.
        ap.update(&air(2002, 2.0), &s);
        assert!(ap.drain_notices().is_empty());
    }
    // Action 7 on the ground disarms at once.
    let s = Settings { offboard_loss_action: OffboardLossAction::DisarmWhenLanded, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    for ms in [0, 20, 40] {
        ap.on_setpoint(&ground(ms), &s, &hold_sp(0.0), GCS, ms as u32 + 1).unwrap();
    }
    ap.set_mode(&ground(40), &s, Px4Mode::Offboard).unwrap();
    ap.update(&ground(1040), &s);
    assert!(ap.armed());
    ap.update(&ground(1041), &s);
    assert!(!ap.armed());
    assert_ne!(ap.mode(), Px4Mode::Offboard);
}

#[test]
fn the_land_detector_debounces_contact() {
    let s = Settings::default();
    let mut ap = Autopilot::new(home(), false);
    ap.update(&air(0, 1.0), &s);
    assert_eq!(ap.landed_state(), LandedState::InAir);
    ap.update(&ground(100), &s);
    ap.update(&ground(349), &s);
    assert!(!ap.landed(), "249 ms of contact");
    // A bounce restarts the count.
    ap.update(&air(350, 0.2), &s);
    ap.update(&ground(360), &s);
    ap.update(&ground(609), &s);
    assert!(!ap.landed());
    ap.update(&ground(610), &s);
    assert!(ap.landed(), "250 ms of contact");
    assert_eq!(ap.landed_state(), LandedState::OnGround);
    // Hovering a hair above the ground, still: landed as well.
    let mut ap = Autopilot::new(home(), false);
    ap.update(&air(0, 0.01), &s);
    ap.update(&air(250, 0.01), &s);
    assert!(ap.landed());
    // Leaving is immediate.
    ap.update(&air(251, 0.06), &s);
    assert!(!ap.landed());
}

#[test]
fn auto_disarm_after_landing_and_before_takeoff() {
    let s =
        Settings { disarm_after_landing_s: Some(2.0), disarm_preflight_s: Some(10.0), ..Settings::default() };
    // Never took off: COM_DISARM_PRFLT from arming.
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(1000), &s, false).unwrap();
    ap.update(&ground(10_999), &s);
    assert!(ap.armed());
    ap.update(&ground(11_000), &s);
    assert!(!ap.armed());
    // Flew, landed: COM_DISARM_LAND from touchdown (detected 250 ms after contact).
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.update(&air(100, 1.0), &s);
    ap.update(&ground(5000), &s);
    ap.update(&ground(5250), &s);
    assert!(ap.landed());
    ap.update(&ground(7249), &s);
    assert!(ap.armed());
    ap.update(&ground(7250), &s);
    assert!(!ap.armed());
    // Disabled: never.
    let never = Settings { disarm_after_landing_s: None, disarm_preflight_s: None, ..s };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &never, false).unwrap();
    ap.update(&ground(1_000_000), &never);
    assert!(ap.armed());
}

#[test]
fn arming_checks_say_why() {
    let s = Settings::default();
    let ap = Autopilot::new(home(), true);
    assert!(ap.prearm_ok(&ground(0), &s));
    let broken = Observation { state_finite: false, ..ground(0) };
    assert_eq!(
        ap.arming_refusal(&broken, &s, true).unwrap().result,
        MavResult::MAV_RESULT_DENIED,
        "even forced"
    );
    let low = Observation { battery_soc: 0.05, ..ground(0) };
    let r = ap.arming_refusal(&low, &s, false).unwrap();
    assert_eq!(r.result, MavResult::MAV_RESULT_DENIED);
    assert!(r.reason.contains("battery"));
    assert!(ap.arming_refusal(&low, &s, true).is_none(), "force skips it");
    let flying = Autopilot::new(home(), false);
    let r = flying.arming_refusal(&air(0, 3.0), &s, false).unwrap();
    assert_eq!(r.result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(!flying.prearm_ok(&air(0, 3.0), &s));
    // Refusals are announced.
    let mut ap = Autopilot::new(home(), true);
    assert!(ap.arm(&low, &s, false).is_err());
    let n = ap.drain_notices();
    assert_eq!(n.len(), 1);
    assert_eq!(n[0].severity, MavSeverity::MAV_SEVERITY_CRITICAL);
    assert!(n[0].text.starts_with("Arming denied"));
    // In OFFBOARD without a live stream (it was alive when the mode was set).
    let mut ap = Autopilot::new(home(), true);
    for ms in [0, 20] {
        ap.on_setpoint(&ground(ms), &s, &hold_sp(0.0), GCS, 0).unwrap();
    }
    ap.set_mode(&ground(20), &s, Px4Mode::Offboard).unwrap();
    let r = ap.arming_refusal(&ground(600), &s, false).unwrap();
    assert!(r.reason.contains("offboard"), "{}", r.reason);
}

#[test]
fn takeoff_ramps_at_mpc_tko_speed_and_hands_over_to_loiter() {
    let s = Settings { takeoff_altitude_m: 3.0, takeoff_speed_mps: 1.5, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.takeoff(&ground(0), &s, None).unwrap();
    let z_sp = |d: Demand| match d {
        Demand::Track(sp) => (sp.position_m[2].unwrap(), sp.velocity_mps[2].unwrap()),
        other => panic!("{other:?}"),
    };
    assert_eq!(z_sp(ap.update(&ground(0), &s)), (0.0, 1.5));
    let (z, vz) = z_sp(ap.update(&air(1000, 1.4), &s));
    assert!((z - 1.5).abs() < 1e-12 && vz == 1.5);
    assert_eq!(ap.landed_state(), LandedState::Takeoff);
    let (z, vz) = z_sp(ap.update(&air(2500, 2.85), &s));
    assert_eq!((z, vz), (3.0, 0.0));
    assert_eq!(ap.mode(), Px4Mode::AutoTakeoff, "0.15 m short");
    ap.update(&air(2600, 2.95), &s);
    assert_eq!(ap.mode(), Px4Mode::AutoLoiter);
    assert_eq!(ap.landed_state(), LandedState::InAir);
    // Loiter holds the takeoff target, not where the vehicle happened to be.
    let Demand::Track(sp) = ap.update(&air(2601, 2.95), &s) else { panic!() };
    assert_eq!(sp.position_m, [Some(0.0), Some(0.0), Some(3.0)]);
    // Commanded while higher already: holds the altitude.
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.update(&air(10, 7.0), &s);
    ap.takeoff(&air(10, 7.0), &s, None).unwrap();
    assert_eq!(z_sp(ap.update(&air(20, 7.0), &s)), (7.0, 0.0));
    ap.update(&air(30, 7.0), &s);
    assert_eq!(ap.mode(), Px4Mode::AutoLoiter);
    // The geofence caps the takeoff altitude.
    let fenced = Settings { fence_height_m: Some(2.0), ..s };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &fenced, false).unwrap();
    ap.takeoff(&ground(0), &fenced, Some(10.0)).unwrap();
    let (z, _) = z_sp(ap.update(&air(10_000, 1.0), &fenced));
    assert_eq!(z, 2.0);
}

#[test]
fn landing_descends_at_mpc_land_speed_then_idles() {
    let s = Settings { land_speed_mps: 0.5, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.update(&air(10, 2.0), &s);
    ap.land(&air(10, 2.0), &s).unwrap();
    let Demand::Track(sp) = ap.update(&air(20, 2.0), &s) else { panic!() };
    assert_eq!(sp.position_m, [Some(0.0), Some(0.0), None]);
    assert_eq!(sp.velocity_mps, [Some(0.0), Some(0.0), Some(-0.5)]);
    assert_eq!(ap.landed_state(), LandedState::Landing);
    ap.update(&ground(3000), &s);
    assert_eq!(ap.update(&ground(3250), &s), Demand::Idle);
    assert_eq!(ap.landed_state(), LandedState::OnGround);
}

#[test]
fn battery_levels_are_announced_once_and_critical_lands_if_asked() {
    let s = Settings { land_on_critical_battery: true, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.set_mode(&air(0, 2.0), &s, Px4Mode::AutoLoiter).unwrap();
    ap.drain_notices();
    let at = |ms, soc| Observation { battery_soc: soc, ..air(ms, 2.0) };
    ap.update(&at(10, 0.5), &s);
    assert!(ap.drain_notices().is_empty());
    ap.update(&at(20, 0.149), &s);
    ap.update(&at(30, 0.149), &s);
    let n = ap.drain_notices();
    assert_eq!(n.len(), 1);
    assert_eq!((n[0].severity, ap.battery_level()), (MavSeverity::MAV_SEVERITY_WARNING, BatteryLevel::Low));
    assert_eq!(ap.mode(), Px4Mode::AutoLoiter);
    ap.update(&at(40, 0.069), &s);
    assert_eq!(ap.mode(), Px4Mode::AutoLand);
    assert_eq!(ap.drain_notices()[0].severity, MavSeverity::MAV_SEVERITY_CRITICAL);
    // Warn-only setting.
    let warn = Settings::default();
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &warn, false).unwrap();
    ap.set_mode(&air(0, 2.0), &warn, Px4Mode::AutoLoiter).unwrap();
    ap.update(&at(10, 0.01), &warn);
    assert_eq!(ap.mode(), Px4Mode::AutoLoiter);
}

#[test]
fn geofence_refuses_outside_setpoints_and_acts_on_breaches() {
    let s = Settings { fence_radius_m: Some(10.0), fence_height_m: Some(5.0), ..Settings::default() };
    let mut ap = flying_offboard(&s, 100);
    let far = LocalSetpoint { position_m: Some([11.0, 0.0, -2.0]), ..hold_sp(-2.0) };
    assert!(ap.on_setpoint(&air(120, 2.0), &s, &far, GCS, 500).is_err());
    assert!(ap.fence_holding());
    let high = hold_sp(-5.5);
    assert!(ap.on_setpoint(&air(140, 2.0), &s, &high, GCS, 501).is_err());
    assert_eq!(ap.drain_notices().len(), 1, "one announcement for a refused stream");
    // Velocity-only: refused when it leads out within the look-ahead.
    let out = LocalSetpoint { position_m: None, velocity_m_s: Some([0.0, 0.0, -4.0]), ..hold_sp(0.0) };
    assert!(ap.on_setpoint(&air(160, 2.0), &s, &out, GCS, 502).is_err());
    let ok = LocalSetpoint { position_m: Some([5.0, 5.0, -4.0]), ..hold_sp(0.0) };
    assert!(ap.on_setpoint(&air(180, 2.0), &s, &ok, GCS, 503).is_ok());
    assert!(!ap.fence_holding());
    // A breach by the vehicle itself.
    for (action, mode) in [(FenceAction::Hold, Px4Mode::AutoLoiter), (FenceAction::Land, Px4Mode::AutoLand)] {
        let s = Settings { fence_action: action, ..s };
        let mut ap = flying_offboard(&s, 100);
        ap.update(&air(120, 5.01), &s);
        assert_eq!(ap.mode(), mode);
    }
    // Off: nothing is refused.
    let off = Settings { fence_action: FenceAction::Off, ..s };
    let mut ap = flying_offboard(&off, 100);
    assert!(ap.on_setpoint(&air(120, 2.0), &off, &far, GCS, 500).is_ok());
}

#[test]
fn mode_requests_as_px4_answers_them() {
    let s = Settings::default();
    let mut ap = Autopilot::new(home(), true);
    use MavResult::*;
    for (mode, want) in [
        (Px4Mode::Manual, MAV_RESULT_TEMPORARILY_REJECTED),
        (Px4Mode::Altctl, MAV_RESULT_TEMPORARILY_REJECTED),
        (Px4Mode::Stabilized, MAV_RESULT_TEMPORARILY_REJECTED),
        (Px4Mode::Acro, MAV_RESULT_TEMPORARILY_REJECTED),
        (Px4Mode::Offboard, MAV_RESULT_TEMPORARILY_REJECTED),
        (Px4Mode::AutoMission, MAV_RESULT_DENIED),
        (Px4Mode::AutoReady, MAV_RESULT_DENIED),
    ] {
        assert_eq!(ap.set_mode(&ground(0), &s, mode).unwrap_err().result, want, "{mode}");
    }
    assert_eq!(ap.mode(), Px4Mode::Posctl);
    for mode in
        [Px4Mode::AutoLoiter, Px4Mode::AutoLand, Px4Mode::AutoTakeoff, Px4Mode::AutoRtl, Px4Mode::Posctl]
    {
        ap.set_mode(&ground(0), &s, mode).unwrap();
        assert_eq!(ap.mode(), mode);
    }
    // Disarmed: motors off whatever the mode; armed on the ground in a hold mode: idle.
    assert_eq!(ap.update(&ground(1), &s), Demand::Off);
    ap.arm(&ground(1), &s, false).unwrap();
    assert_eq!(ap.update(&ground(2), &s), Demand::Idle);
}

#[test]
fn a_landing_failsafe_holds_for_com_fail_act_t_first() {
    for action in [OffboardLossAction::Land, OffboardLossAction::DisarmWhenLanded] {
        let s = Settings { offboard_loss_action: action, failsafe_delay_s: 3.0, ..Settings::default() };
        let mut ap = flying_offboard(&s, 1000);
        // Loss at 2.001 s (COM_OF_LOSS_T = 1 s after the last setpoint): hold first.
        ap.update(&air(2001, 2.0), &s);
        assert_eq!(ap.mode(), Px4Mode::AutoLoiter, "{action:?}");
        let n = ap.drain_notices();
        assert!(n.len() == 1 && n[0].text.contains("landing in 3.0 s"), "{n:?}");
        // Still holding just before 2.001 + 3 s, landing from then on.
        ap.update(&air(5000, 2.0), &s);
        assert_eq!(ap.mode(), Px4Mode::AutoLoiter, "{action:?}");
        ap.update(&air(5001, 2.0), &s);
        assert_eq!(ap.mode(), Px4Mode::AutoLand, "{action:?}");
        assert_eq!(ap.drain_notices().len(), 1);
        ap.update(&air(5002, 2.0), &s);
        assert_eq!(ap.mode(), Px4Mode::AutoLand);
        assert!(ap.drain_notices().is_empty());
    }
    // A mode chosen during the hold (an operator taking over) cancels the landing.
    let s = Settings {
        offboard_loss_action: OffboardLossAction::Land,
        failsafe_delay_s: 3.0,
        ..Settings::default()
    };
    let mut ap = flying_offboard(&s, 1000);
    ap.update(&air(2001, 2.0), &s);
    ap.set_mode(&air(2500, 2.0), &s, Px4Mode::Posctl).unwrap();
    ap.update(&air(6000, 2.0), &s);
    assert_eq!(ap.mode(), Px4Mode::Posctl);
    // Without a delay (the default) the action is immediate, as before.
    assert_eq!(Settings::default().failsafe_delay_s, 0.0);
}

#[test]
fn takeoff_while_disarmed_on_the_ground_selects_auto_takeoff_and_arming_climbs_to_its_altitude() {
    let s = Settings { takeoff_altitude_m: 2.5, takeoff_speed_mps: 1.5, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.takeoff(&ground(0), &s, Some(4.0)).unwrap();
    assert_eq!((ap.mode(), ap.armed()), (Px4Mode::AutoTakeoff, false));
    assert_eq!(ap.update(&ground(10), &s), Demand::Off, "nothing spins before arming");
    ap.arm(&ground(1000), &s, false).unwrap();
    // 2 s after arming at 1.5 m/s: 3 m up the ramp, bound for 4 m (not MIS_TAKEOFF_ALT).
    let Demand::Track(sp) = ap.update(&air(3000, 2.9), &s) else { panic!("climbs once armed") };
    assert!((sp.position_m[2].unwrap() - 3.0).abs() < 1e-9, "{sp:?}");
    let Demand::Track(sp) = ap.update(&air(5000, 3.9), &s) else { panic!() };
    assert_eq!(sp.position_m[2], Some(4.0));
    // Disarmed and falling (not landed): still refused.
    let mut falling = Autopilot::new(home(), false);
    let r = falling.takeoff(&air(0, 3.0), &s, None).unwrap_err();
    assert_eq!(r.result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // A mode chosen in between forgets the requested altitude, as a new takeoff would.
    let mut ap = Autopilot::new(home(), true);
    ap.takeoff(&ground(0), &s, Some(4.0)).unwrap();
    ap.set_mode(&ground(0), &s, Px4Mode::AutoLoiter).unwrap();
    ap.set_mode(&ground(0), &s, Px4Mode::AutoTakeoff).unwrap();
    ap.arm(&ground(0), &s, false).unwrap();
    let Demand::Track(sp) = ap.update(&air(10_000, 2.5), &s) else { panic!() };
    assert_eq!(sp.position_m[2], Some(2.5));
}

#[test]
fn return_is_a_failsafe_action_for_the_fence_and_the_critical_battery() {
    // GF_ACTION 3: a breach enters AUTO.RTL.
    let s = Settings { fence_height_m: Some(5.0), fence_action: FenceAction::Return, ..Settings::default() };
    let mut ap = flying_offboard(&s, 100);
    ap.update(&air(120, 5.01), &s);
    assert_eq!(ap.mode(), Px4Mode::AutoRtl);
    assert!(ap.drain_notices().iter().any(|n| n.text == "Geofence breached: returning"));
    // The return climbs straight up from where the vehicle is, toward RTL_RETURN_ALT (60 m).
    let Demand::Track(sp) = ap.update(&air(121, 5.01), &s) else { panic!("flies") };
    let [x, y, z] = sp.position_m.map(Option::unwrap);
    assert!(x == 0.0 && y == 0.0 && z > 5.01, "{sp:?}");
    assert_eq!(ap.rtl_phase(), Some(RtlPhase::Climb));
    // COM_LOW_BAT_ACT 3: the critical level returns, once.
    let s = Settings { return_on_critical_battery: true, ..Settings::default() };
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.set_mode(&air(0, 2.0), &s, Px4Mode::AutoLoiter).unwrap();
    ap.update(&Observation { battery_soc: 0.06, ..air(10, 2.0) }, &s);
    assert_eq!(ap.mode(), Px4Mode::AutoRtl);
    let n = ap.drain_notices();
    assert!(n.iter().any(|n| n.text == "Critical battery level: returning"), "{n:?}");
    // On the ground it only warns.
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.update(&Observation { battery_soc: 0.06, ..ground(10) }, &s);
    assert_eq!(ap.mode(), Px4Mode::Posctl);
}

#[test]
fn rtl_on_the_ground_idles_and_a_disarm_forgets_the_speed_change() {
    let s = Settings::default();
    let mut ap = Autopilot::new(home(), true);
    ap.arm(&ground(0), &s, false).unwrap();
    ap.set_mode(&ground(0), &s, Px4Mode::AutoRtl).unwrap();
    assert_eq!(ap.update(&ground(1), &s), Demand::Idle, "PX4 does not take off to return");
    assert_eq!(ap.rtl_phase(), None);
    ap.change_speed(SpeedType::Horizontal, 1.0);
    ap.change_speed(SpeedType::Climb, f64::NAN);
    assert_eq!(ap.speed_overrides().horizontal_mps, Some(1.0));
    assert_eq!(ap.speed_overrides().climb_mps, None, "NaN is the default");
    ap.disarm(&ground(2), false).unwrap();
    assert_eq!(ap.speed_overrides(), SpeedOverrides::default());
}
