//! Plans uploaded over the mission protocol and flown in closed loop (docs/interop.md
//! items 24 and 30): a MISSION upload becomes what AUTO.MISSION flies, a FENCE upload with
//! GF_ACTION 3 returns the vehicle home. Where each item is comes from its latitude and
//! longitude through a flat-earth projection written here, not the vehicle's own.

mod harness;

use harness::*;
use mavlink::dialects::common::{
    MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
};
use nalgebra::Vector3;
use rendezvous_common::proto::Px4Mode;
use rendezvous_vehicle::autopilot::LandedState;
use rendezvous_vehicle::params::ParamOverride;
use rendezvous_vehicle::telemetry::GeoOrigin;
use rendezvous_vehicle::{OutMessage, SimConfig};

/// The mean Earth radius PX4's local projection uses [m].
const EARTH_RADIUS_M: f64 = 6_371_000.0;
/// Height of the waypoints above home [m].
const CRUISE_HEIGHT_M: f64 = 5.0;
/// The waypoints' own acceptance radius (param2) [m].
const ACCEPTANCE_M: f32 = 1.0;
/// NAV_MC_ALT_RAD as set for these flights [m].
const ALTITUDE_ACCEPTANCE_M: f64 = 0.5;

fn with_params(params: &[(&str, f64)]) -> Harness {
    let mut c = SimConfig::new(1);
    c.param_overrides = params.iter().map(|(n, v)| ParamOverride::new(n, *v)).collect();
    Harness::new(c)
}

/// East and north [m] of an item's latitude/longitude from the default origin, on a flat
/// earth: over the few metres flown here it differs from any spherical projection by well
/// under a millimetre.
fn item_east_north_m(item: &MISSION_ITEM_INT_DATA) -> [f64; 2] {
    let origin = GeoOrigin::default();
    let lat_deg = f64::from(item.x) * 1e-7;
    let lon_deg = f64::from(item.y) * 1e-7;
    let north_m = (lat_deg - origin.latitude_deg).to_radians() * EARTH_RADIUS_M;
    let east_m = (lon_deg - origin.longitude_deg).to_radians()
        * EARTH_RADIUS_M
        * origin.latitude_deg.to_radians().cos();
    [east_m, north_m]
}

fn waypoint(seq: u16, east_north_m: [f64; 2]) -> MISSION_ITEM_INT_DATA {
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let [east_m, north_m] = east_north_m;
    MISSION_ITEM_INT_DATA {
        param2: ACCEPTANCE_M,
        ..global_item(seq, MavCmd::MAV_CMD_NAV_WAYPOINT, mission, 0.0, [east_m, north_m, CRUISE_HEIGHT_M])
    }
}

fn return_item(seq: u16) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        seq,
        command: MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        frame: MavFrame::MAV_FRAME_MISSION,
        target_system: 1,
        target_component: 1,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..MISSION_ITEM_INT_DATA::DEFAULT
    }
}

/// Ticks until disarmed (or `max_s` of sim time); returns each MISSION_ITEM_REACHED's seq
/// with the vehicle's ENU position [m] in the tick that sent it, and the highest point
/// reached in AUTO.RTL.
fn fly_until_disarmed(h: &mut Harness, max_s: f64) -> (Vec<(u16, Vector3<f64>)>, f64) {
    let mut reached = Vec::new();
    let mut rtl_top_m = f64::NEG_INFINITY;
    let end_s = h.sim.now().as_secs_f64() + max_s;
    while h.sim.armed() && h.sim.now().as_secs_f64() < end_s {
        let out = h.tick(Vec::new());
        for m in mav(&out) {
            if let MavMessage::MISSION_ITEM_REACHED(r) = m {
                reached.push((r.seq, h.sim.position_enu_m()));
            }
        }
        if h.sim.mode() == Px4Mode::AutoRtl {
            rtl_top_m = rtl_top_m.max(h.sim.position_enu_m().z);
        }
    }
    assert!(!h.sim.armed(), "still armed after {max_s} s, at {:?}", h.sim.position_enu_m());
    (reached, rtl_top_m)
}

#[test]
fn an_uploaded_mission_takes_off_flies_three_waypoints_in_order_and_returns_home() {
    let mut h = with_params(&[
        ("NAV_MC_ALT_RAD", ALTITUDE_ACCEPTANCE_M),
        ("RTL_RETURN_ALT", 6.0),
        ("RTL_DESCEND_ALT", 3.0),
        ("RTL_LAND_DELAY", 0.0),
    ]);
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let items = vec![
        global_item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, mission, 0.0, [0.0, 0.0, CRUISE_HEIGHT_M]),
        waypoint(1, [10.0, 0.0]),
        waypoint(2, [10.0, 8.0]),
        waypoint(3, [0.0, 8.0]),
        return_item(4),
    ];
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::DENIED, "no mission yet");
    let ack = upload_items(&mut h, mission, &items);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    // Refused before the upload, AUTO.MISSION is taken now that a mission is stored.
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    h.clear_log();

    let (reached, rtl_top_m) = fly_until_disarmed(&mut h, 120.0);

    let seqs: Vec<u16> = reached.iter().map(|(s, _)| *s).collect();
    assert_eq!(seqs, [0, 1, 2, 3, 4], "every item reached once, in order");
    // The takeoff is done within NAV_MC_ALT_RAD of its altitude, straight above home.
    let takeoff_at = reached[0].1;
    assert!(
        (takeoff_at.z - CRUISE_HEIGHT_M).abs() <= ALTITUDE_ACCEPTANCE_M + 0.05,
        "takeoff done at {takeoff_at}"
    );
    assert!(takeoff_at.xy().norm() < 0.2, "took off straight up: {takeoff_at}");
    // Each waypoint within its own acceptance radius horizontally and NAV_MC_ALT_RAD
    // vertically; 5 cm for the one 1 ms step between the check and the message.
    for (seq, at) in &reached[1..4] {
        let [east_m, north_m] = item_east_north_m(&items[usize::from(*seq)]);
        let off_m = (at.xy() - nalgebra::Vector2::new(east_m, north_m)).norm();
        assert!(off_m <= f64::from(ACCEPTANCE_M) + 0.05, "item {seq} reached {off_m:.3} m off, at {at}");
        assert!((at.z - CRUISE_HEIGHT_M).abs() <= ALTITUDE_ACCEPTANCE_M + 0.05, "item {seq} at {at}");
    }
    // MISSION_CURRENT only ever rose, to the last item.
    let current: Vec<u16> = h
        .log
        .iter()
        .filter_map(|(_, o)| match &o.message {
            OutMessage::Mav(MavMessage::MISSION_CURRENT(c)) => Some(c.seq),
            _ => None,
        })
        .collect();
    assert!(current.windows(2).all(|w| w[0] <= w[1]), "MISSION_CURRENT {current:?}");
    assert_eq!(current.last(), Some(&4));
    // The RTL item climbed to RTL_RETURN_ALT from the 5 m of the last waypoint (0.15 m
    // allowed for the overshoot; the navigation tests measured 0.06 m), landed at home
    // and disarmed by itself.
    assert!((rtl_top_m - 6.0).abs() < 0.15, "RTL top {rtl_top_m}");
    let end = h.sim.position_enu_m();
    assert!(end.xy().norm() < 0.3 && end.z.abs() < 0.05, "landed at {end}");
    assert_eq!(h.sim.landed_state(), LandedState::OnGround);
}

#[test]
fn a_new_upload_during_auto_mission_restarts_at_the_first_new_item() {
    let mut h = with_params(&[("NAV_MC_ALT_RAD", ALTITUDE_ACCEPTANCE_M)]);
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let first = [
        global_item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, mission, 0.0, [0.0, 0.0, CRUISE_HEIGHT_M]),
        waypoint(1, [20.0, 0.0]),
    ];
    assert_eq!(upload_items(&mut h, mission, &first).mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    assert!(h.run_until(60.0, |s| s.position_enu_m().x > 5.0), "on the way east");
    // A second plan, west, while the first one's waypoint is being flown.
    let second = [waypoint(0, [-6.0, 0.0]), waypoint(1, [-6.0, 6.0])];
    h.clear_log();
    assert_eq!(upload_items(&mut h, mission, &second).mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(h.sim.mode(), Px4Mode::AutoMission, "still flying the mission");
    assert!(h.run_until(60.0, |s| s.mode() != Px4Mode::AutoMission), "the new mission ends");
    let reached: Vec<u16> = h
        .log
        .iter()
        .filter_map(|(_, o)| match &o.message {
            OutMessage::Mav(MavMessage::MISSION_ITEM_REACHED(r)) => Some(r.seq),
            _ => None,
        })
        .collect();
    assert_eq!(reached, [0, 1], "the new items from the first on");
    // The mission's end: holding at its last point.
    assert_eq!(h.sim.mode(), Px4Mode::AutoLoiter);
    let [east_m, north_m] = item_east_north_m(&second[1]);
    let at = h.sim.position_enu_m();
    assert!(
        (at.xy() - nalgebra::Vector2::new(east_m, north_m)).norm() <= f64::from(ACCEPTANCE_M) + 0.05,
        "at {at}"
    );
}

#[test]
fn flying_out_of_an_uploaded_fence_with_gf_action_3_returns_home_and_lands() {
    let mut h = with_params(&[
        ("GF_ACTION", 3.0),
        ("RTL_RETURN_ALT", 4.0),
        ("RTL_DESCEND_ALT", 3.0),
        ("RTL_LAND_DELAY", 0.0),
    ]);
    // An inclusion circle of 6 m around home; the mission's waypoint is 12 m east.
    let fence_type = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let fence =
        [global_item(0, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, fence_type, 6.0, [0.0, 0.0, 0.0])];
    assert_eq!(upload_items(&mut h, fence_type, &fence).mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let items = [
        global_item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, mission, 0.0, [0.0, 0.0, 3.0]),
        MISSION_ITEM_INT_DATA { z: 3.0, ..waypoint(1, [12.0, 0.0]) },
    ];
    assert_eq!(upload_items(&mut h, mission, &items).mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoMission)).result, result::ACCEPTED);
    let before = h.sim.now();
    assert!(h.run_until(60.0, |s| s.mode() != Px4Mode::AutoMission), "the fence ends the mission");
    assert_eq!(h.sim.mode(), Px4Mode::AutoRtl);
    let at_breach = h.sim.position_enu_m();
    let [east_m, north_m] = item_east_north_m(&fence[0]);
    let from_centre_m = (at_breach.xy() - nalgebra::Vector2::new(east_m, north_m)).norm();
    // Checked every 1 ms step at the cruise speed: within a few centimetres of the circle,
    // plus the 1e-7° rounding of its centre (about 1 cm); 5 cm leaves room for both.
    assert!((from_centre_m - 6.0).abs() < 0.05, "breached {from_centre_m:.3} m from the centre");
    let texts = h.statustexts_since(before);
    assert!(texts.iter().any(|(_, t)| t == "Geofence breached: returning"), "{texts:?}");
    let (_, rtl_top_m) = fly_until_disarmed(&mut h, 60.0);
    assert!((rtl_top_m - 4.0).abs() < 0.15, "RTL top {rtl_top_m}");
    let end = h.sim.position_enu_m();
    assert!(end.xy().norm() < 0.3 && end.z.abs() < 0.05, "landed at {end}");
}
