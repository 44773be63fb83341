//! OFFBOARD from SET_POSITION_TARGET_GLOBAL_INT (docs/interop.md item 27): a stream of them
//! enters OFFBOARD and keeps it, as a local one does, and the vehicle flies to the geodetic
//! point, derived here independently of the projection.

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
