//! Streams per link and the further PX4 streams (docs/interop.md item 28): each link keeps
//! its own schedule, and the fields of ALTITUDE, ODOMETRY, HIGHRES_IMU, ESTIMATOR_STATUS,
//! VIBRATION and SYSTEM_TIME agree with the truth state, derived here by hand.

mod harness;

use harness::*;
use mavlink::dialects::common::{EstimatorStatusFlags, MavFrame, MavMessage};
use nalgebra::{UnitQuaternion, Vector3};
use rendezvous_common::proto::mask::{bits, masks};
use rendezvous_common::time::SimTime;
use rendezvous_vehicle::sim::cmd;
use rendezvous_vehicle::streams::ids as more;
use rendezvous_vehicle::telemetry::ids;
use rendezvous_vehicle::{Destination, Incoming, OutMessage, Sim, SimConfig};

/// A peer on link `link` (0 GCS, 1 API), as the shell's handles are.
type LinkPeer = (usize, u32);

fn on_link(link: usize, incoming: Incoming<Peer>) -> Incoming<LinkPeer> {
    Incoming::new((link, incoming.from), incoming.frame)
}

fn interval_cmd(id: u32, interval_us: f32) -> Incoming<Peer> {
    command(cmd::SET_MESSAGE_INTERVAL, [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0], 0)
}

/// How many `id` each link's peers got in `seconds` of ticks.
fn count_per_link(sim: &mut Sim, id: u32, seconds: f64) -> [usize; 2] {
    let mut counts = [0; 2];
    let ticks = (seconds / sim.step().as_secs_f64()).round() as usize;
    for _ in 0..ticks {
        for o in sim.tick::<LinkPeer>(&[]) {
            if let (Destination::Link(link), true) = (&o.to, o.message.message_id() == id) {
                counts[*link] += 1;
            }
        }
    }
    counts
}

#[test]
fn a_rate_set_on_one_link_leaves_the_other_links_rate() {
    let mut sim = Sim::new(SimConfig::new(1)).unwrap();
    // Past the boot, when every stream is due at once.
    count_per_link(&mut sim, ids::LOCAL_POSITION_NED, 0.5);
    let out = sim.tick(&[on_link(0, interval_cmd(ids::LOCAL_POSITION_NED, 200_000.0))]);
    let acks: Vec<_> = out.iter().filter(|o| matches!(o.message, OutMessage::Ack(_))).collect();
    assert_eq!(acks.len(), 1);
    assert_eq!(acks[0].to, Destination::Peer((0, GCS)), "the ack goes back on the link it came from");
    // 5 Hz on the GCS link, the default 50 Hz on the API link, over 2 s.
    assert_eq!(count_per_link(&mut sim, ids::LOCAL_POSITION_NED, 2.0), [10, 100]);
    // The API link turns ODOMETRY off; the GCS link (normal mode: off) turns it on at 2 Hz.
    sim.tick(&[
        on_link(1, interval_cmd(more::ODOMETRY, -1.0)),
        on_link(0, interval_cmd(more::ODOMETRY, 500_000.0)),
    ]);
    assert_eq!(count_per_link(&mut sim, more::ODOMETRY, 2.0), [4, 0]);
    // GET_MESSAGE_INTERVAL answers for the asking link.
    let interval_on = |sim: &mut Sim, link: usize, id: u32| {
        let get = command(cmd::GET_MESSAGE_INTERVAL, [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
        sim.tick(&[on_link(link, get)])
            .into_iter()
            .find_map(|o| match o.message {
                OutMessage::Mav(MavMessage::MESSAGE_INTERVAL(m)) => Some(m.interval_us),
                _ => None,
            })
            .unwrap()
    };
    assert_eq!(interval_on(&mut sim, 0, ids::LOCAL_POSITION_NED), 200_000);
    assert_eq!(interval_on(&mut sim, 1, ids::LOCAL_POSITION_NED), 20_000);
    assert_eq!(interval_on(&mut sim, 1, more::ODOMETRY), -1);
    // 0 restores the link's default: off in normal mode, PX4's 30 Hz in onboard mode.
    sim.tick(&[on_link(0, interval_cmd(more::ODOMETRY, 0.0)), on_link(1, interval_cmd(more::ODOMETRY, 0.0))]);
    assert_eq!(interval_on(&mut sim, 0, more::ODOMETRY), -1);
    assert_eq!(interval_on(&mut sim, 1, more::ODOMETRY), 33_333);
}

#[test]
fn each_link_starts_with_its_modes_streams_at_px4s_rates() {
    let mut sim = Sim::new(SimConfig::new(1)).unwrap();
    count_per_link(&mut sim, ids::HEARTBEAT, 0.5);
    // PX4 `configure_streams_to_default`: normal mode (GCS) and onboard mode (API), over 10 s.
    for (id, gcs_hz, api_hz) in [
        (more::ALTITUDE, 1.0, 10.0),
        (more::ODOMETRY, 0.0, 30.0),
        (more::HIGHRES_IMU, 0.0, 50.0),
        (more::ESTIMATOR_STATUS, 0.5, 1.0),
        (more::VIBRATION, 0.1, 0.5),
        (more::SYSTEM_TIME, 0.0, 1.0),
        (ids::LOCAL_POSITION_NED, 50.0, 50.0),
        (ids::HEARTBEAT, 1.0, 1.0),
    ] {
        let mut probe = sim.clone();
        let [gcs, api] = count_per_link(&mut probe, id, 10.0);
        // A stream whose next time falls in the window's last step may or may not count.
        assert!((gcs as f64 - gcs_hz * 10.0).abs() <= 1.0, "{id} on GCS: {gcs}");
        assert!((api as f64 - api_hz * 10.0).abs() <= 1.0, "{id} on API: {api}");
    }
}

/// The message `id` the vehicle answers REQUEST_MESSAGE with, and the state it was built
/// from (the one before the tick's step: frames are handled first).
fn requested(h: &mut Harness, id: u32) -> (MavMessage, rendezvous_vehicle::State) {
    let before = h.sim.state().clone();
    let out = h.send(command(cmd::REQUEST_MESSAGE, [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0));
    let m = mav(&out)
        .into_iter()
        .find(|m| mavlink::Message::message_id(*m) == id)
        .cloned()
        .unwrap_or_else(|| panic!("{id} answered"));
    (m, before)
}

/// Hovering 3 m up facing 0.5 rad east of north (NED yaw), spawned at the origin.
fn hovering() -> Harness {
    let mut h = Harness::default_vehicle();
    h.hover_offboard_facing(3.0, 0.5);
    // Settled: the hover check passes while the last few mm/s² still fade.
    h.run_for(3.0);
    h
}

#[test]
fn altitude_agrees_with_the_position_and_home() {
    let mut h = hovering();
    let (m, s) = requested(&mut h, more::ALTITUDE);
    let MavMessage::ALTITUDE(a) = m else { unreachable!() };
    // Spawned at the origin, 488 m AMSL (PX4 SITL's home), ground at z = 0, home there.
    let up_m = s.position_m.z;
    let close = |got: f32, want: f64| (f64::from(got) - want).abs() < 1e-3;
    assert!(close(a.altitude_local, up_m), "{a:?}");
    assert!(close(a.altitude_relative, up_m));
    assert!(close(a.altitude_amsl, 488.0 + up_m) && close(a.altitude_monotonic, 488.0 + up_m));
    assert!(close(a.bottom_clearance, up_m) && close(a.altitude_terrain, 0.0));
    assert_eq!(a.time_usec, h.sim.now().time_usec() - 1000, "stamped at the step's start");
}

#[test]
fn odometry_is_the_local_ned_pose_with_body_frd_velocity() {
    let mut h = hovering();
    // Fly NED (1, −0.5, −0.3) m/s so that the body velocity has all three components.
    h.stream(50.0, |t: SimTime| {
        setpoint(t.time_boot_ms(), masks::VELOCITY_YAW, [0.0; 3], [1.0, -0.5, -0.3], [0.0; 3], 0.5, 0.0)
    });
    h.run_for(2.0);
    let (m, s) = requested(&mut h, more::ODOMETRY);
    let MavMessage::ODOMETRY(o) = m else { unreachable!() };
    assert_eq!((o.frame_id, o.child_frame_id), (MavFrame::MAV_FRAME_LOCAL_NED, MavFrame::MAV_FRAME_BODY_FRD));
    // NED position: north = ENU y, east = ENU x, down = −z.
    let p = &s.position_m;
    assert!((f64::from(o.x) - p.y).abs() < 1e-4 && (f64::from(o.y) - p.x).abs() < 1e-4);
    assert!((f64::from(o.z) + p.z).abs() < 1e-4);
    // The message's own attitude takes its body velocity back to the NED velocity.
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(o.q[0]),
        f64::from(o.q[1]),
        f64::from(o.q[2]),
        f64::from(o.q[3]),
    ));
    let v_ned = q * Vector3::new(f64::from(o.vx), f64::from(o.vy), f64::from(o.vz));
    let v = &s.velocity_mps;
    let want_ned = Vector3::new(v.y, v.x, -v.z);
    assert!((v_ned - want_ned).norm() < 1e-4, "{v_ned} vs {want_ned}");
    assert!((want_ned - Vector3::new(1.0, -0.5, -0.3)).norm() < 0.05, "flying the setpoint");
    // Heading: NED yaw = π/2 − ENU yaw (DESIGN's frames), the commanded 0.5 rad.
    let (_, _, yaw_ned) = q.euler_angles();
    assert!((yaw_ned - (std::f64::consts::FRAC_PI_2 - s.yaw_rad())).abs() < 1e-4);
    assert!((yaw_ned - 0.5).abs() < 0.02);
    // Body rates FRD: y and z negated from FLU.
    let w = &s.angular_velocity_radps;
    assert!((f64::from(o.rollspeed) - w.x).abs() < 1e-5 && (f64::from(o.pitchspeed) + w.y).abs() < 1e-5);
    assert!((f64::from(o.yawspeed) + w.z).abs() < 1e-5);
    assert!(o.pose_covariance[0].is_nan() && o.velocity_covariance[0].is_nan(), "unknown covariance");
}

#[test]
fn highres_imu_reads_minus_g_at_hover_the_earth_field_and_the_standard_atmosphere() {
    let mut h = hovering();
    let (m, s) = requested(&mut h, more::HIGHRES_IMU);
    let MavMessage::HIGHRES_IMU(imu) = m else { unreachable!() };
    // At rest in the air an accelerometer reads the reaction to gravity: −g on body z (FRD).
    // Hover holds within a few mm/s², measured; 0.02 m/s² bounds it.
    assert!(f64::from(imu.xacc).abs() < 0.02 && f64::from(imu.yacc).abs() < 0.02, "{imu:?}");
    assert!((f64::from(imu.zacc) + 9.81).abs() < 0.02, "{}", imu.zacc);
    // Level, heading ψ = 0.5 rad: body x = N cos ψ + E sin ψ, body y = −N sin ψ + E cos ψ.
    let (n, e, d) = (0.2137, 0.0112, 0.4296);
    let psi = std::f64::consts::FRAC_PI_2 - s.yaw_rad();
    let want = [n * psi.cos() + e * psi.sin(), -n * psi.sin() + e * psi.cos(), d];
    for (got, want) in [imu.xmag, imu.ymag, imu.zmag].into_iter().zip(want) {
        // Hover tilt below 0.01 rad moves a 0.48 G field by under 0.005 G.
        assert!((f64::from(got) - want).abs() < 0.005, "{imu:?} vs {want:?}");
    }
    // Barometric formula, exponential form with an 8.43 km scale height: within 0.5 hPa of the
    // ISA at 500 m.
    let amsl_m = 488.0 + s.position_m.z;
    assert!((f64::from(imu.pressure_alt) - amsl_m).abs() < 1e-3);
    let exponential_hpa = 1013.25 * (-amsl_m / 8434.0).exp();
    assert!((f64::from(imu.abs_pressure) - exponential_hpa).abs() < 0.5, "{}", imu.abs_pressure);
    assert!((f64::from(imu.temperature) - (15.0 - 0.0065 * amsl_m)).abs() < 1e-3);
    let gyro = Vector3::new(f64::from(imu.xgyro), f64::from(imu.ygyro), f64::from(imu.zgyro));
    let w = &s.angular_velocity_radps;
    assert!((gyro - Vector3::new(w.x, -w.y, -w.z)).norm() < 1e-5);
}

#[test]
fn highres_imu_feels_a_climbs_acceleration() {
    let mut h = hovering();
    // Acceleration setpoint straight up (NED −z) at 2 m/s².
    h.stream(50.0, |t: SimTime| {
        setpoint(
            t.time_boot_ms(),
            masks::ACCELERATION | bits::YAW_IGNORE,
            [0.0; 3],
            [0.0; 3],
            [0.0, 0.0, -2.0],
            0.0,
            0.0,
        )
    });
    h.run_for(0.5);
    // The acceleration of one step from the truth state's velocities, then the reading.
    let v0 = h.sim.state().velocity_mps;
    h.tick(Vec::new());
    let v1 = h.sim.state().velocity_mps;
    let acceleration_enu = (v1 - v0) / h.sim.step().as_secs_f64();
    let (m, s) = requested(&mut h, more::HIGHRES_IMU);
    let MavMessage::HIGHRES_IMU(imu) = m else { unreachable!() };
    // Specific force = acceleration − gravity, in the body: R⁻¹ (a + g ẑ), then FLU → FRD.
    let flu = s.attitude.inverse() * (acceleration_enu + Vector3::new(0.0, 0.0, 9.81));
    let want_frd = Vector3::new(flu.x, -flu.y, -flu.z);
    let got = Vector3::new(f64::from(imu.xacc), f64::from(imu.yacc), f64::from(imu.zacc));
    assert!((got - want_frd).norm() < 1e-3, "{got} vs {want_frd}");
    // And it is a climb the accelerometer feels: more than g + 1 m/s² (2 m/s² asked, less
    // as the climb's drag grows: measured 1.7 m/s² at 0.5 s).
    assert!(got.z < -10.81, "{}", got.z);
}

#[test]
fn estimator_status_vibration_and_system_time_say_what_the_truth_state_is() {
    let mut h = hovering();
    let (m, _) = requested(&mut h, more::ESTIMATOR_STATUS);
    let MavMessage::ESTIMATOR_STATUS(e) = m else { unreachable!() };
    for flag in [
        EstimatorStatusFlags::ESTIMATOR_ATTITUDE,
        EstimatorStatusFlags::ESTIMATOR_VELOCITY_HORIZ,
        EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS,
        EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS,
    ] {
        assert!(e.flags.contains(flag), "{flag:?}");
    }
    assert!(!e.flags.contains(EstimatorStatusFlags::ESTIMATOR_GPS_GLITCH));
    let (m, _) = requested(&mut h, more::VIBRATION);
    let MavMessage::VIBRATION(v) = m else { unreachable!() };
    assert_eq!(
        (v.vibration_x, v.vibration_y, v.vibration_z, v.clipping_0),
        (0.0, 0.0, 0.0, 0),
        "no noise modelled"
    );
    let at = h.sim.now();
    let (m, _) = requested(&mut h, more::SYSTEM_TIME);
    let MavMessage::SYSTEM_TIME(t) = m else { unreachable!() };
    assert_eq!(t.time_boot_ms, at.time_boot_ms());
}

#[test]
#[allow(deprecated)] // MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, what mission items still carry
fn mission_current_streams_at_1_hz_per_link_while_a_mission_is_set_and_is_requestable() {
    use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavCmd};
    const MISSION_CURRENT: u32 = 42;
    let mut sim = Sim::new(SimConfig::new(1)).unwrap();
    count_per_link(&mut sim, ids::HEARTBEAT, 0.5);
    let request = command(cmd::REQUEST_MESSAGE, [MISSION_CURRENT as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
    let ack_of = |out: &[rendezvous_vehicle::Outbound<LinkPeer>]| {
        out.iter()
            .find_map(|o| match &o.message {
                OutMessage::Ack(a) => Some(a.result),
                _ => None,
            })
            .unwrap()
    };
    // No mission: nothing streamed, nothing to answer a request with.
    assert_eq!(count_per_link(&mut sim.clone(), MISSION_CURRENT, 5.0), [0, 0]);
    let out = sim.tick(&[on_link(0, request.clone())]);
    assert_eq!(ack_of(&out), result::UNSUPPORTED);
    // One waypoint 10 m up: PX4's 1 Hz on both links.
    let (lat, lon, _) = sim.origin().to_geodetic(&Vector3::new(0.0, 0.0, 10.0));
    sim.set_mission(vec![MISSION_ITEM_INT_DATA {
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: 10.0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        autocontinue: 1,
        ..MISSION_ITEM_INT_DATA::DEFAULT
    }]);
    let [gcs, api] = count_per_link(&mut sim.clone(), MISSION_CURRENT, 10.0);
    assert!((gcs as i64 - 10).abs() <= 1 && (api as i64 - 10).abs() <= 1, "{gcs}, {api} in 10 s");
    // SET_MESSAGE_INTERVAL works for it, on its own link only: 5 Hz on GCS, API unchanged.
    sim.tick(&[on_link(0, interval_cmd(MISSION_CURRENT, 200_000.0))]);
    let [gcs, api] = count_per_link(&mut sim, MISSION_CURRENT, 10.0);
    assert!((gcs as i64 - 50).abs() <= 1 && (api as i64 - 10).abs() <= 1, "{gcs}, {api} in 10 s");
    // REQUEST_MESSAGE: ACCEPTED and the message, to the sender.
    let out = sim.tick(&[on_link(1, request)]);
    assert_eq!(ack_of(&out), result::ACCEPTED);
    let answered = out.iter().find_map(|o| match &o.message {
        OutMessage::Mav(MavMessage::MISSION_CURRENT(m)) if o.to == Destination::Peer((1, GCS)) => {
            Some(m.clone())
        }
        _ => None,
    });
    assert!(matches!(&answered, Some(m) if m.seq == 0 && m.total == 1), "{answered:?}");
}
