//! Per-link stream schedules and the messages PX4 streams beyond the core set of
//! [`crate::telemetry`], and PROTOCOL_VERSION (docs/interop.md items 28 and 29).
//!
//! PX4 runs one mavlink instance per link, each with its own stream set and rates, chosen by
//! its mode (`mavlink_main.cpp`, `configure_streams_to_default`): SITL's GCS link is in
//! "normal" mode, its offboard API link in "onboard" mode. SET_MESSAGE_INTERVAL and
//! REQUEST_MESSAGE act on the instance they arrived on. So does the vehicle: one
//! [`Streams`] per link, picked by the link a command came from ([`PeerLink`]).
//!
//! Simplified from PX4: the core streams (HEARTBEAT to EXTENDED_SYS_STATE, docs/interop.md
//! item 3) run at the same rates on both links, because the ground and tools read position
//! and attitude at 50 Hz on either; PX4's normal mode sends LOCAL_POSITION_NED at 1 Hz,
//! GLOBAL_POSITION_INT at 5 Hz and ATTITUDE at 15 Hz. The streams this module adds start at
//! PX4's rate for the link's mode, or off where that mode does not send them.

use std::net::SocketAddr;

#[allow(deprecated)]
use mavlink::dialects::common::{
    ALTITUDE_DATA, ESTIMATOR_STATUS_DATA, EstimatorStatusFlags, HIGHRES_IMU_DATA, HighresImuUpdatedFlags,
    MavEstimatorType, MavFrame, MavMessage, ODOMETRY_DATA, PROTOCOL_VERSION_DATA, SYSTEM_TIME_DATA,
    VIBRATION_DATA,
};
use nalgebra::Vector3;
use rendezvous_common::frames::{attitude_enu_flu_to_ned_frd, enu_to_ned, flu_to_frd};

use crate::model::GRAVITY_MPS2;
use crate::telemetry::{self, Snapshot, Streams};

/// Message ids of this module's messages.
pub mod ids {
    pub const SYSTEM_TIME: u32 = 2;
    pub const MISSION_CURRENT: u32 = 42;
    pub const HIGHRES_IMU: u32 = 105;
    pub const ALTITUDE: u32 = 141;
    pub const ESTIMATOR_STATUS: u32 = 230;
    pub const VIBRATION: u32 = 241;
    pub const PROTOCOL_VERSION: u32 = 300;
    pub const ODOMETRY: u32 = 331;
}

/// Every message the vehicle can send on its own: each may be streamed and requested.
pub const STREAMABLE: [u32; 21] = {
    use telemetry::ids as t;
    [
        t::HEARTBEAT,
        t::SYS_STATUS,
        ids::SYSTEM_TIME,
        t::GPS_RAW_INT,
        t::ATTITUDE,
        ids::MISSION_CURRENT,
        t::ATTITUDE_QUATERNION,
        t::LOCAL_POSITION_NED,
        t::GLOBAL_POSITION_INT,
        t::VFR_HUD,
        ids::HIGHRES_IMU,
        ids::ALTITUDE,
        t::BATTERY_STATUS,
        t::AUTOPILOT_VERSION,
        ids::ESTIMATOR_STATUS,
        ids::VIBRATION,
        t::HOME_POSITION,
        t::EXTENDED_SYS_STATE,
        ids::PROTOCOL_VERSION,
        ids::ODOMETRY,
        t::GPS_GLOBAL_ORIGIN,
    ]
};

/// What a link is for, as PX4's `mavlink start -m` modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkMode {
    /// A ground station (PX4 SITL's GCS link, UDP 18570 + i).
    Normal,
    /// An offboard API such as MAVSDK or the ground (PX4 SITL's API link, UDP 14580 + i).
    Onboard,
}

impl LinkMode {
    /// PX4 SITL's links in the shell's order: GCS, then API.
    pub const PX4_SITL: [LinkMode; 2] = [LinkMode::Normal, LinkMode::Onboard];

    /// The streams this mode starts with [Hz]; the rest of [`STREAMABLE`] is off.
    pub fn default_rates_hz(self) -> Vec<(u32, f64)> {
        let mut rates = telemetry::DEFAULT_RATES_HZ.to_vec();
        // Sent only while a mission is set; its events also go out at once.
        rates.push((ids::MISSION_CURRENT, crate::autopilot::mission_exec::MISSION_CURRENT_RATE_HZ));
        // PX4 `configure_streams_to_default`, normal and onboard modes.
        rates.extend_from_slice(match self {
            LinkMode::Normal => {
                &[(ids::ALTITUDE, 1.0), (ids::ESTIMATOR_STATUS, 0.5), (ids::VIBRATION, 0.1)][..]
            }
            LinkMode::Onboard => &[
                (ids::HIGHRES_IMU, 50.0),
                (ids::ALTITUDE, 10.0),
                (ids::ODOMETRY, 30.0),
                (ids::ESTIMATOR_STATUS, 1.0),
                (ids::SYSTEM_TIME, 1.0),
                (ids::VIBRATION, 0.5),
            ][..],
        });
        rates
    }

    /// A fresh schedule for a link in this mode.
    pub fn schedule(self) -> Streams {
        Streams::with_rates(&STREAMABLE, &self.default_rates_hz())
    }
}

/// The link (index into the vehicle's links, in the shell's order) a peer handle belongs
/// to. A bare address is a peer of the first link, for single-link tools and tests.
pub trait PeerLink {
    fn link_index(&self) -> usize;
}

impl<T> PeerLink for (usize, T) {
    fn link_index(&self) -> usize {
        self.0
    }
}

macro_rules! first_link_peer {
    ($($t:ty),*) => {$(
        impl PeerLink for $t {
            fn link_index(&self) -> usize {
                0
            }
        }
    )*};
}
first_link_peer!(u8, u16, u32, u64, usize, SocketAddr);

/// What this module's messages need beyond a [`Snapshot`].
#[derive(Debug, Clone, Copy)]
pub struct StreamInputs {
    pub system_id: u8,
    /// [m/s²] ENU, the body's acceleration over the last step.
    pub acceleration_enu_mps2: Vector3<f64>,
    /// [m] ENU height of the ground under the vehicle.
    pub ground_height_m: f64,
}

/// [m] NED position in the vehicle's local frame, the one place new messages take it from.
pub fn local_position_ned_m(snap: &Snapshot<'_>) -> Vector3<f64> {
    enu_to_ned(&snap.origin.to_local_enu(&snap.state.position_m))
}

/// [m] NED position of home in the vehicle's local frame.
pub fn local_home_ned_m(snap: &Snapshot<'_>) -> Vector3<f64> {
    enu_to_ned(&snap.origin.to_local_enu(&snap.home.position_m))
}

/// [gauss] The Earth's field the magnetometer reads, NED: a fixed field of about 0.48 G,
/// inclination 63.5°, declination 3° (the world model's value near PX4 SITL's home).
pub const EARTH_FIELD_NED_GAUSS: [f64; 3] = [0.2137, 0.0112, 0.4296];

/// [hPa] Pressure of the ISA standard atmosphere at `altitude_m` [m] AMSL (troposphere).
pub fn isa_pressure_hpa(altitude_m: f64) -> f64 {
    1013.25 * (1.0 - 2.255_77e-5 * altitude_m).powf(5.255_88)
}

/// [°C] ISA temperature at `altitude_m` [m] AMSL (troposphere: 15 °C, −6.5 K/km).
pub fn isa_temperature_c(altitude_m: f64) -> f64 {
    15.0 - 6.5e-3 * altitude_m
}

/// [m/s²] What an accelerometer fixed to the body reads, body FRD: the acceleration minus
/// gravity, so −g on z at rest.
pub fn specific_force_frd_mps2(snap: &Snapshot<'_>, acceleration_enu_mps2: &Vector3<f64>) -> Vector3<f64> {
    let gravity_enu = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
    let body_flu = snap.state.attitude.inverse_transform_vector(&(acceleration_enu_mps2 - gravity_enu));
    flu_to_frd(&body_flu)
}

/// This module's message `id` as of `snap`, or `None` if it is not one of them.
#[allow(deprecated)] // PROTOCOL_VERSION: deprecated upstream in 2025, still answered by PX4
pub fn build(id: u32, snap: &Snapshot<'_>, inputs: &StreamInputs) -> Option<MavMessage> {
    let s = snap.state;
    let time_usec = snap.now.time_usec();
    Some(match id {
        telemetry::ids::AUTOPILOT_VERSION => telemetry::autopilot_version(inputs.system_id),
        ids::PROTOCOL_VERSION => protocol_version(),
        ids::SYSTEM_TIME => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            // The core has sim time only, no calendar: 0, as PX4 sends before it knows UTC.
            time_unix_usec: 0,
            time_boot_ms: snap.now.time_boot_ms(),
        }),
        ids::ALTITUDE => {
            // As PX4's ALTITUDE stream: local = −z, relative to home, terrain from the
            // distance to the ground below; no barometer drift, so monotonic = AMSL.
            let local_m = -local_position_ned_m(snap).z;
            let (_, _, amsl_m) = snap.origin.to_geodetic(&s.position_m);
            let bottom_clearance_m = s.position_m.z - inputs.ground_height_m;
            MavMessage::ALTITUDE(ALTITUDE_DATA {
                time_usec,
                altitude_monotonic: amsl_m as f32,
                altitude_amsl: amsl_m as f32,
                altitude_local: local_m as f32,
                altitude_relative: (local_m + local_home_ned_m(snap).z) as f32,
                altitude_terrain: (local_m - bottom_clearance_m) as f32,
                bottom_clearance: bottom_clearance_m as f32,
            })
        }
        ids::ODOMETRY => {
            // As PX4's ODOMETRY stream: pose in local NED, velocity and rates in body FRD.
            let p = local_position_ned_m(snap);
            let q = attitude_enu_flu_to_ned_frd(&s.attitude);
            let velocity_frd = flu_to_frd(&s.attitude.inverse_transform_vector(&s.velocity_mps));
            let rates_frd = flu_to_frd(&s.angular_velocity_radps);
            let mut unknown_covariance = [0.0; 21];
            unknown_covariance[0] = f32::NAN;
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                vx: velocity_frd.x as f32,
                vy: velocity_frd.y as f32,
                vz: velocity_frd.z as f32,
                rollspeed: rates_frd.x as f32,
                pitchspeed: rates_frd.y as f32,
                yawspeed: rates_frd.z as f32,
                pose_covariance: unknown_covariance,
                velocity_covariance: unknown_covariance,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
                quality: 0,
            })
        }
        ids::HIGHRES_IMU => {
            let f = specific_force_frd_mps2(snap, &inputs.acceleration_enu_mps2);
            let gyro = flu_to_frd(&s.angular_velocity_radps);
            let q = attitude_enu_flu_to_ned_frd(&s.attitude);
            let field_ned = Vector3::from(EARTH_FIELD_NED_GAUSS);
            let mag = q.inverse_transform_vector(&field_ned);
            let (_, _, amsl_m) = snap.origin.to_geodetic(&s.position_m);
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec,
                xacc: f.x as f32,
                yacc: f.y as f32,
                zacc: f.z as f32,
                xgyro: gyro.x as f32,
                ygyro: gyro.y as f32,
                zgyro: gyro.z as f32,
                xmag: mag.x as f32,
                ymag: mag.y as f32,
                zmag: mag.z as f32,
                abs_pressure: isa_pressure_hpa(amsl_m) as f32,
                diff_pressure: 0.0,
                pressure_alt: amsl_m as f32,
                temperature: isa_temperature_c(amsl_m) as f32,
                // No airspeed sensor: every field but the differential pressure.
                fields_updated: HighresImuUpdatedFlags::all()
                    - HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_DIFF_PRESSURE,
                id: 0,
            })
        }
        ids::ESTIMATOR_STATUS => {
            // The truth state is the estimate: every solution valid, no innovation, the
            // accuracies GPS_RAW_INT claims (eph 0.8 m, epv 1.2 m).
            let flags = EstimatorStatusFlags::ESTIMATOR_ATTITUDE
                | EstimatorStatusFlags::ESTIMATOR_VELOCITY_HORIZ
                | EstimatorStatusFlags::ESTIMATOR_VELOCITY_VERT
                | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_REL
                | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS
                | EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS
                | EstimatorStatusFlags::ESTIMATOR_POS_VERT_AGL
                | EstimatorStatusFlags::ESTIMATOR_PRED_POS_HORIZ_REL
                | EstimatorStatusFlags::ESTIMATOR_PRED_POS_HORIZ_ABS;
            MavMessage::ESTIMATOR_STATUS(ESTIMATOR_STATUS_DATA {
                time_usec,
                vel_ratio: 0.0,
                pos_horiz_ratio: 0.0,
                pos_vert_ratio: 0.0,
                mag_ratio: 0.0,
                hagl_ratio: 0.0,
                tas_ratio: 0.0,
                pos_horiz_accuracy: 0.8,
                pos_vert_accuracy: 1.2,
                flags,
            })
        }
        // No sensor noise is modelled: no vibration, no clipping.
        ids::VIBRATION => MavMessage::VIBRATION(VIBRATION_DATA {
            time_usec,
            vibration_x: 0.0,
            vibration_y: 0.0,
            vibration_z: 0.0,
            clipping_0: 0,
            clipping_1: 0,
            clipping_2: 0,
        }),
        _ => return None,
    })
}

/// PROTOCOL_VERSION as PX4 fills it: MAVLink 2 active (version 200), 1 to 2 supported.
/// PX4 leaves `spec_version_hash` zero and puts its C library's git hash in
/// `library_version_hash`; our MAVLink library carries no git hash, so both are zero.
#[allow(deprecated)] // deprecated upstream in 2025; PX4 v1.14/1.15 still answers it
pub fn protocol_version() -> MavMessage {
    MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        spec_version_hash: [0; 8],
        library_version_hash: [0; 8],
    })
}
