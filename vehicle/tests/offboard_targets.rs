//! OFFBOARD from SET_POSITION_TARGET_GLOBAL_INT and SET_ATTITUDE_TARGET (docs/interop.md
//! item 27): a stream of either enters OFFBOARD and keeps it, as a local one does; the
//! vehicle flies to the geodetic point (derived here independently of the projection), holds
//! a commanded attitude, climbs on thrust above hover and turns at commanded body rates.

mod harness;

use harness::*;
use mavlink::dialects::common::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_GLOBAL_INT_DATA,
};
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::mask::masks;
use rendezvous_vehicle::telemetry::EARTH_RADIUS_M;

#[allow(deprecated)] // the *_INT frames: superseded upstream, what PX4 v1.14/1.15 reads
fn global(time_boot_ms: u32, lat_int: i32, lon_int: i32, alt_m: f32, frame: MavFrame) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms,
        lat_int,
        lon_int,
        alt: alt_m,
        yaw: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(masks::POSITION_YAW),
        target_system: 1,
        target_component: 1,
        coordinate_frame: frame,
        ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
    })
}

#[test]
#[allow(deprecated)]
fn a_global_stream_enters_offboard_and_flies_to_the_point() {
    let mut h = Harness::default_vehicle();
    let origin = *h.sim.origin();
    // 12 m north, 6 m east of the spawn (the world origin), 4 m above home: to first order
    // in distance/R, Δlat = north/R and Δlon = east/(R cos lat) [rad].
    let (north_m, east_m, up_m) = (12.0, 6.0, 4.0);
    let lat = origin.latitude_deg + (north_m / EARTH_RADIUS_M).to_degrees();
    let lon = origin.longitude_deg
        + (east_m / (EARTH_RADIUS_M * origin.latitude_deg.to_radians().cos())).to_degrees();
    let (lat_int, lon_int) = ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32);
    h.stream(20.0, move |t| {
        global(t.time_boot_ms(), lat_int, lon_int, up_m as f32, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    });
    h.run_for(0.2);
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::ACCEPTED, "global setpoints count");
    h.run_for(10.0);
    assert_eq!(h.sim.mode(), Px4Mode::Offboard);
    let p = h.sim.position_enu_m();
    // The 1e-7° rounding is 1.1 cm at most; measured: 1.1 mm east, 2.1 mm north, 0 up.
    assert!((p.x - east_m).abs() < 0.02 && (p.y - north_m).abs() < 0.02, "{p}");
    assert!((p.z - up_m).abs() < 0.02, "{p}");
    // The same point as an AMSL altitude (home is 488 m AMSL) holds it.
    h.stream(20.0, move |t| {
        global(t.time_boot_ms(), lat_int, lon_int, 488.0 + up_m as f32, MavFrame::MAV_FRAME_GLOBAL_INT)
    });
    h.run_for(2.0);
    assert!((h.sim.position_enu_m() - p).norm() < 0.02);
    // Stopping the stream is a setpoint loss, as for local setpoints.
    h.stop_stream();
    h.run_for(2.0);
    assert_ne!(h.sim.mode(), Px4Mode::Offboard, "setpoint loss left OFFBOARD");
}

#[test]
#[allow(deprecated)]
fn a_global_setpoint_in_another_frame_is_refused_with_a_reason() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(2.0);
    let t = h.sim.now().time_boot_ms() + 1;
    let out = h.send(msg(&global(t, 473_977_420, 85_455_940, 5.0, MavFrame::MAV_FRAME_LOCAL_NED)));
    let texts = statustexts(&out);
    assert_eq!(texts.len(), 1);
    assert!(texts[0].contains("coordinate frame 1"), "{texts:?}");
}

/// SET_ATTITUDE_TARGET for roll, pitch, yaw [rad] (NED, ZYX Euler: the quaternion written
/// out by hand, as MAVSDK builds it) and normalised thrust.
fn attitude_target(time_boot_ms: u32, roll: f64, pitch: f64, yaw: f64, thrust: f32) -> MavMessage {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    let q = [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ];
    MavMessage::SET_ATTITUDE_TARGET(mavlink::dialects::common::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: q.map(|c| c as f32),
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: mavlink::dialects::common::AttitudeTargetTypemask::from_bits_retain(0x07),
        ..Default::default()
    })
}

fn body_rates_target(time_boot_ms: u32, rates_frd: [f32; 3], thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(mavlink::dialects::common::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: rates_frd[0],
        body_pitch_rate: rates_frd[1],
        body_yaw_rate: rates_frd[2],
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: mavlink::dialects::common::AttitudeTargetTypemask::from_bits_retain(0x80),
        ..Default::default()
    })
}

/// (roll, pitch, yaw) NED [rad] and body rates FRD [rad/s] from the vehicle's truth state.
fn euler_ned(h: &Harness) -> (f64, f64, f64, [f64; 3]) {
    let s = h.sim.state();
    let q = rendezvous_common::frames::attitude_enu_flu_to_ned_frd(&s.attitude);
    let (roll, pitch, yaw) = q.euler_angles();
    let w = s.angular_velocity_radps;
    (roll, pitch, yaw, [w.x, -w.y, -w.z])
}

#[test]
fn an_attitude_stream_enters_offboard_and_holds_the_commanded_attitude() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(5.0);
    // Back to a position mode, then OFFBOARD again on attitude setpoints alone.
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::AutoLoiter)).result, result::ACCEPTED);
    h.stop_stream();
    h.run_for(1.0);
    // Roll 0.2 rad right, pitch −0.1 rad (nose up), yaw 0.3 rad; thrust that keeps the
    // vertical part of the thrust at the weight: hover / (cos roll · cos pitch).
    let (roll, pitch, yaw): (f64, f64, f64) = (0.2, -0.1, 0.3);
    let thrust = (0.5 / (roll.cos() * pitch.cos())) as f32;
    h.stream(50.0, move |t| attitude_target(t.time_boot_ms(), roll, pitch, yaw, thrust));
    h.run_for(0.1);
    assert_eq!(h.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::ACCEPTED, "attitude setpoints count");
    h.run_for(1.0);
    let z_before = h.sim.position_enu_m().z;
    let mut worst_rad: f64 = 0.0;
    for _ in 0..100 {
        h.run_for(0.01);
        let (r, p, y, _) = euler_ned(&h);
        worst_rad = worst_rad.max((r - roll).abs()).max((p - pitch).abs()).max((y - yaw).abs());
    }
    println!("attitude hold: worst error {worst_rad:.5} rad over 1 s");
    // Measured: 6e-5 rad; the bound leaves a factor 16.
    assert!(worst_rad < 1e-3, "{worst_rad}");
    // The vertical thrust balances the weight: the height holds within centimetres.
    assert!((h.sim.position_enu_m().z - z_before).abs() < 0.1, "{}", h.sim.position_enu_m().z - z_before);
    assert_eq!(h.sim.mode(), Px4Mode::Offboard);
    h.stop_stream();
    h.run_for(2.0);
    assert_ne!(h.sim.mode(), Px4Mode::Offboard, "setpoint loss left OFFBOARD");
}

#[test]
fn thrust_above_hover_climbs_and_body_rates_turn() {
    let mut h = Harness::default_vehicle();
    h.hover_offboard(3.0);
    // Level, thrust 0.6 against a hover thrust of 0.5: (0.6/0.5 − 1)·g = 1.96 m/s² up.
    h.stream(50.0, |t| attitude_target(t.time_boot_ms(), 0.0, 0.0, 0.0, 0.6));
    // After the motors' lag (0.1 s), over 0.2 s while the climb is still slow (under
    // 0.6 m/s), so that body drag takes little.
    h.run_for(0.1);
    let v0 = h.sim.state().velocity_mps.z;
    h.run_for(0.2);
    let acceleration_mps2 = (h.sim.state().velocity_mps.z - v0) / 0.2;
    println!("climb: {acceleration_mps2:.3} m/s² at {:.2} m/s", h.sim.state().velocity_mps.z);
    // Measured 1.83 m/s² (drag at 0.57 m/s and the lag's tail): within 10 %.
    assert!((acceleration_mps2 - 1.962).abs() < 0.1 * 1.962, "{acceleration_mps2}");
    h.run_for(1.0);
    // Body rates: yaw 0.5 rad/s clockwise seen from above, thrust at hover.
    h.stream(50.0, |t| body_rates_target(t.time_boot_ms(), [0.0, 0.0, 0.5], 0.5));
    h.run_for(1.0);
    let (roll, pitch, _, rates) = euler_ned(&h);
    println!("rates: {rates:?}, roll {roll:.4} pitch {pitch:.4}");
    // Measured: 0.5 rad/s to 1e-12 once settled; 0.02 rad/s allows a slower rate loop.
    assert!((rates[2] - 0.5).abs() < 0.02 && rates[0].abs() < 0.02 && rates[1].abs() < 0.02, "{rates:?}");
}
