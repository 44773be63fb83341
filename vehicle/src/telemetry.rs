//! Telemetry: the stream schedule (docs/interop.md item 3) and the
//! builders of every message the vehicle sends on its own (items 2, 4, 5, 9).
//!
//! Every timestamp is sim time. Positions on the wire are NED in the vehicle's local frame
//! (LOCAL_POSITION_NED, HOME_POSITION's x, y, z) or geodetic about its origin
//! (GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION), all through [`Snapshot::origin`]
//! (`crate::local_origin`). The ENU→NED and FLU→FRD conversions go through `common::frames`.

use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, AUTOPILOT_VERSION_DATA, BATTERY_STATUS_DATA,
    EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, GpsFixType, HOME_POSITION_DATA,
    LOCAL_POSITION_NED_DATA, MavBatteryChargeState, MavBatteryFault, MavBatteryFunction, MavBatteryMode,
    MavBatteryType, MavMessage, MavProtocolCapability, MavSysStatusSensor, MavSysStatusSensorExtended,
    MavVtolState, SYS_STATUS_DATA, VFR_HUD_DATA,
};
use rendezvous_common::frames::{attitude_enu_flu_to_ned_frd, enu_to_ned, flu_to_frd, yaw_enu_to_ned};
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::build::vehicle_heartbeat;
use rendezvous_common::time::{SimDuration, SimTime};

use crate::autopilot::{BatteryLevel, Home, LandedState};
use crate::battery::Battery;
use crate::dynamics::State;
use crate::local_origin::LocalOrigin;

pub use rendezvous_common::frames::{EARTH_RADIUS_M, GeoOrigin};

/// Message ids the vehicle produces.
pub mod ids {
    pub const HEARTBEAT: u32 = 0;
    pub const SYS_STATUS: u32 = 1;
    pub const PING: u32 = 4;
    pub const GPS_RAW_INT: u32 = 24;
    pub const GPS_GLOBAL_ORIGIN: u32 = 49;
    pub const ATTITUDE: u32 = 30;
    pub const ATTITUDE_QUATERNION: u32 = 31;
    pub const LOCAL_POSITION_NED: u32 = 32;
    pub const GLOBAL_POSITION_INT: u32 = 33;
    pub const VFR_HUD: u32 = 74;
    pub const BATTERY_STATUS: u32 = 147;
    pub const AUTOPILOT_VERSION: u32 = 148;
    pub const MESSAGE_INTERVAL: u32 = 244;
    pub const HOME_POSITION: u32 = 242;
    pub const EXTENDED_SYS_STATE: u32 = 245;
}

/// The streams and their default rates [Hz] (docs/interop.md item 3; VFR_HUD as PX4 sends it).
pub const DEFAULT_RATES_HZ: [(u32, f64); 12] = [
    (ids::HEARTBEAT, 1.0),
    (ids::SYS_STATUS, 1.0),
    (ids::GPS_RAW_INT, 1.0),
    (ids::ATTITUDE, 50.0),
    (ids::ATTITUDE_QUATERNION, 50.0),
    (ids::LOCAL_POSITION_NED, 50.0),
    (ids::GLOBAL_POSITION_INT, 50.0),
    (ids::VFR_HUD, 4.0),
    (ids::BATTERY_STATUS, 1.0),
    (ids::HOME_POSITION, 1.0),
    (ids::EXTENDED_SYS_STATE, 5.0),
    // PX4's GCS-link rate; also sent at once whenever the origin changes.
    (ids::GPS_GLOBAL_ORIGIN, 0.1),
];

#[derive(Debug, Clone, Copy, PartialEq)]
struct Stream {
    id: u32,
    /// `None`: off unless asked for.
    default: Option<SimDuration>,
    /// `None`: disabled.
    interval: Option<SimDuration>,
    next_due: SimTime,
}

/// [µs] The longest stream interval accepted: the most MESSAGE_INTERVAL's `interval_us`
/// (an int32) can report back. Longer ones would also overflow the schedule's sim time.
pub const MAX_INTERVAL_US: f64 = i32::MAX as f64;

/// Why SET_MESSAGE_INTERVAL was not honoured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalError {
    /// Not a message this vehicle streams.
    UnknownMessage,
    /// Not −1, 0 or a positive number of microseconds up to [`MAX_INTERVAL_US`].
    BadInterval,
}

/// When each stream is due next, in sim time.
#[derive(Debug, Clone, PartialEq)]
pub struct Streams {
    streams: Vec<Stream>,
}

impl Default for Streams {
    fn default() -> Self {
        Self::new()
    }
}

impl Streams {
    /// Every stream at its default rate, all due at boot (so HEARTBEAT goes out at once).
    pub fn new() -> Self {
        let ids: Vec<u32> = DEFAULT_RATES_HZ.iter().map(|&(id, _)| id).collect();
        Self::with_rates(&ids, &DEFAULT_RATES_HZ)
    }

    /// Every id of `streamable`, at its rate [Hz] in `rates_hz` or off if it has none.
    pub fn with_rates(streamable: &[u32], rates_hz: &[(u32, f64)]) -> Self {
        Streams {
            streams: streamable
                .iter()
                .map(|&id| {
                    let default = rates_hz
                        .iter()
                        .find(|&&(rated, _)| rated == id)
                        .map(|&(_, hz)| SimDuration::from_secs_f64(1.0 / hz));
                    Stream { id, default, interval: default, next_due: SimTime::ZERO }
                })
                .collect(),
        }
    }

    pub fn is_stream(&self, id: u32) -> bool {
        self.streams.iter().any(|s| s.id == id)
    }

    /// The ids due at `now`, in table order; each one's next time is advanced by its
    /// interval from when it was due (so rates do not drift with the step), or from now if
    /// it fell more than an interval behind.
    pub fn due(&mut self, now: SimTime) -> Vec<u32> {
        let mut out = Vec::new();
        for s in &mut self.streams {
            let Some(interval) = s.interval else { continue };
            if now >= s.next_due {
                out.push(s.id);
                s.next_due += interval;
                if s.next_due <= now {
                    s.next_due = now + interval;
                }
            }
        }
        out
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` −1 disables, 0 restores the default,
    /// > 0 is the interval [µs], at most [`MAX_INTERVAL_US`]. The new rate starts at `now`.
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now: SimTime) -> Result<(), IntervalError> {
        let s = self.streams.iter_mut().find(|s| s.id == id).ok_or(IntervalError::UnknownMessage)?;
        s.interval = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            s.default
        } else if interval_us.is_finite() && interval_us > 0.0 && f64::from(interval_us) <= MAX_INTERVAL_US {
            Some(SimDuration::from_nanos((f64::from(interval_us) * 1e3).round().max(1.0) as u64))
        } else {
            return Err(IntervalError::BadInterval);
        };
        s.next_due = now;
        Ok(())
    }

    /// MESSAGE_INTERVAL's `interval_us`: −1 disabled, else the interval [µs]; `None` for
    /// messages that are not streams.
    pub fn interval_us(&self, id: u32) -> Option<i32> {
        let s = self.streams.iter().find(|s| s.id == id)?;
        Some(match s.interval {
            None => -1,
            Some(d) => i32::try_from(d.as_nanos() / 1000).unwrap_or(i32::MAX),
        })
    }
}

/// Everything a telemetry message is built from, at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    pub now: SimTime,
    pub state: &'a State,
    pub mode: Px4Mode,
    pub armed: bool,
    pub landed_state: LandedState,
    pub home: &'a Home,
    /// The local frame: positions go out through it (`to_local_enu`, `to_geodetic`).
    pub origin: &'a LocalOrigin,
    pub battery: &'a Battery,
    pub battery_level: BatteryLevel,
    pub prearm_ok: bool,
    /// Collective thrust over the model's maximum, in [0, 1].
    pub throttle: f64,
}

fn clamp_i16(v: f64) -> i16 {
    if v.is_finite() { v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16 } else { 0 }
}

fn clamp_i32(v: f64) -> i32 {
    if v.is_finite() { v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32 } else { 0 }
}

fn clamp_u16(v: f64) -> u16 {
    if v.is_finite() { v.round().clamp(0.0, f64::from(u16::MAX)) as u16 } else { 0 }
}

/// [cdeg] NED heading in 0..36000 from an ENU yaw [rad].
fn heading_cdeg(yaw_enu_rad: f64) -> u16 {
    let deg = yaw_enu_to_ned(yaw_enu_rad).to_degrees().rem_euclid(360.0);
    (clamp_u16(deg * 100.0)) % 36000
}

/// [1e-7 deg]
fn e7(deg: f64) -> i32 {
    clamp_i32(deg * 1e7)
}

/// SYS_STATUS sensor bits present on this vehicle (docs/interop.md item 4).
pub fn sensors_present() -> MavSysStatusSensor {
    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
        | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK
}

/// The capabilities AUTOPILOT_VERSION reports (docs/interop.md items 9, 19 (no FTP) and 29).
#[allow(deprecated)] // PARAM_FLOAT: deprecated upstream, still set by PX4
pub fn capabilities() -> MavProtocolCapability {
    MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
}

/// PX4's `flight_sw_version` encoding: major<<24 | minor<<16 | patch<<8 | type
/// (255 = FIRMWARE_VERSION_TYPE_OFFICIAL). We present ourselves as PX4 1.15.0.
#[allow(clippy::identity_op)] // patch 0 spelled out, so the encoding reads as PX4's
pub const FLIGHT_SW_VERSION: u32 = 1 << 24 | 15 << 16 | 0 << 8 | 255;

/// AUTOPILOT_VERSION; `uid` differs per system id so tools tell vehicles apart.
pub fn autopilot_version(system_id: u8) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        uid: u64::from_be_bytes(*b"RNDZ\0\0\0\0") | u64::from(system_id),
        flight_sw_version: FLIGHT_SW_VERSION,
        middleware_sw_version: FLIGHT_SW_VERSION,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: *b"rndzvous",
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

/// The message `id` as of `snap`, if this vehicle produces it as telemetry.
pub fn build(id: u32, snap: &Snapshot<'_>) -> Option<MavMessage> {
    let s = snap.state;
    let time_boot_ms = snap.now.time_boot_ms();
    let ned = enu_to_ned(&snap.origin.to_local_enu(&s.position_m));
    let vel_ned = enu_to_ned(&s.velocity_mps);
    let q = attitude_enu_flu_to_ned_frd(&s.attitude);
    let rates_frd = flu_to_frd(&s.angular_velocity_radps);
    let yaw = s.yaw_rad();
    Some(match id {
        ids::HEARTBEAT => vehicle_heartbeat(snap.mode, snap.armed),
        ids::LOCAL_POSITION_NED => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms,
            x: ned.x as f32,
            y: ned.y as f32,
            z: ned.z as f32,
            vx: vel_ned.x as f32,
            vy: vel_ned.y as f32,
            vz: vel_ned.z as f32,
        }),
        ids::ATTITUDE => {
            let (roll, pitch, yaw_ned) = q.euler_angles();
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw_ned as f32,
                rollspeed: rates_frd.x as f32,
                pitchspeed: rates_frd.y as f32,
                yawspeed: rates_frd.z as f32,
            })
        }
        ids::ATTITUDE_QUATERNION => MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms,
            q1: q.w as f32,
            q2: q.i as f32,
            q3: q.j as f32,
            q4: q.k as f32,
            rollspeed: rates_frd.x as f32,
            pitchspeed: rates_frd.y as f32,
            yawspeed: rates_frd.z as f32,
            repr_offset_q: [0.0; 4],
        }),
        ids::GLOBAL_POSITION_INT => {
            let (lat, lon, alt) = snap.origin.to_geodetic(&s.position_m);
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat: e7(lat),
                lon: e7(lon),
                alt: clamp_i32(alt * 1e3),
                relative_alt: clamp_i32((s.position_m.z - snap.home.position_m.z) * 1e3),
                vx: clamp_i16(vel_ned.x * 100.0),
                vy: clamp_i16(vel_ned.y * 100.0),
                vz: clamp_i16(vel_ned.z * 100.0),
                hdg: heading_cdeg(yaw),
            })
        }
        ids::GPS_RAW_INT => {
            let (lat, lon, alt) = snap.origin.to_geodetic(&s.position_m);
            let ground_speed = s.velocity_mps.xy().norm();
            let cog_enu = s.velocity_mps.y.atan2(s.velocity_mps.x);
            MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: snap.now.time_usec(),
                lat: e7(lat),
                lon: e7(lon),
                alt: clamp_i32(alt * 1e3),
                eph: 80,
                epv: 120,
                vel: clamp_u16(ground_speed * 100.0),
                cog: if ground_speed > 0.1 { heading_cdeg(cog_enu) } else { u16::MAX },
                fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                satellites_visible: 16,
                alt_ellipsoid: clamp_i32(alt * 1e3),
                h_acc: 500,
                v_acc: 800,
                vel_acc: 200,
                hdg_acc: 0,
                yaw: 0,
            })
        }
        ids::VFR_HUD => {
            let ground_speed = s.velocity_mps.xy().norm() as f32;
            let (_, _, alt) = snap.origin.to_geodetic(&s.position_m);
            MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: ground_speed,
                groundspeed: ground_speed,
                alt: alt as f32,
                climb: s.velocity_mps.z as f32,
                heading: (heading_cdeg(yaw) / 100) as i16,
                throttle: clamp_u16(snap.throttle * 100.0),
            })
        }
        ids::EXTENDED_SYS_STATE => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: snap.landed_state.mav(),
        }),
        ids::SYS_STATUS => {
            let present = sensors_present();
            let mut health = present;
            if !snap.prearm_ok {
                health.remove(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK);
            }
            if snap.battery_level == BatteryLevel::Critical {
                health.remove(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY);
            }
            let b = snap.battery;
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: present,
                onboard_control_sensors_enabled: present,
                onboard_control_sensors_health: health,
                load: 0,
                voltage_battery: clamp_u16(b.voltage_v() * 1e3),
                current_battery: clamp_i16(b.current_a() * 100.0),
                drop_rate_comm: 0,
                errors_comm: 0,
                errors_count1: 0,
                errors_count2: 0,
                errors_count3: 0,
                errors_count4: 0,
                battery_remaining: b.remaining_percent().round().clamp(0.0, 100.0) as i8,
                onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
            })
        }
        ids::BATTERY_STATUS => {
            let b = snap.battery;
            let mut voltages = [u16::MAX; 10];
            // Cell voltages are not modelled one by one: the total goes in cell 0.
            voltages[0] = clamp_u16(b.voltage_v() * 1e3).min(u16::MAX - 1);
            MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                current_consumed: clamp_i32(b.consumed_mah()),
                energy_consumed: -1,
                temperature: i16::MAX,
                voltages,
                current_battery: clamp_i16(b.current_a() * 100.0),
                id: 0,
                battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                battery_remaining: b.remaining_percent().round().clamp(0.0, 100.0) as i8,
                time_remaining: 0,
                charge_state: match snap.battery_level {
                    BatteryLevel::Ok => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                    BatteryLevel::Low => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
                    BatteryLevel::Critical => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
                },
                voltages_ext: [0; 4],
                mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
                fault_bitmask: MavBatteryFault::empty(),
            })
        }
        ids::HOME_POSITION => {
            let h = snap.home.position_m;
            let (lat, lon, alt) = snap.origin.to_geodetic(&h);
            let hn = enu_to_ned(&snap.origin.to_local_enu(&h));
            MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: e7(lat),
                longitude: e7(lon),
                altitude: clamp_i32(alt * 1e3),
                x: hn.x as f32,
                y: hn.y as f32,
                z: hn.z as f32,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: snap.now.time_usec(),
            })
        }
        ids::GPS_GLOBAL_ORIGIN => snap.origin.message(snap.now),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_keep_their_rate_and_honour_changes() {
        let mut s = Streams::new();
        let step = SimDuration::from_millis(1);
        let mut now = SimTime::ZERO;
        let mut counts = std::collections::HashMap::new();
        for _ in 0..10_000 {
            now += step;
            for id in s.due(now) {
                *counts.entry(id).or_insert(0) += 1;
            }
        }
        // 10 s: due at 0 (first tick), then every interval: rate·10 (+1 from boot at most).
        for (id, hz) in DEFAULT_RATES_HZ {
            let n = counts[&id] as f64;
            assert!((n - hz * 10.0).abs() <= 1.0, "{id}: {n}");
        }
        s.set_interval(ids::LOCAL_POSITION_NED, 100_000.0, now).unwrap();
        assert_eq!(s.interval_us(ids::LOCAL_POSITION_NED), Some(100_000));
        s.set_interval(ids::ATTITUDE, -1.0, now).unwrap();
        assert_eq!(s.interval_us(ids::ATTITUDE), Some(-1));
        let mut n32 = 0;
        for _ in 0..1000 {
            now += step;
            let due = s.due(now);
            assert!(!due.contains(&ids::ATTITUDE));
            n32 += due.iter().filter(|&&i| i == ids::LOCAL_POSITION_NED).count();
        }
        // Due at once after the change, then every 100 ms: 1 + 10 in the next second.
        assert_eq!(n32, 11);
        s.set_interval(ids::ATTITUDE, 0.0, now).unwrap();
        assert_eq!(s.interval_us(ids::ATTITUDE), Some(20_000));
        assert_eq!(s.set_interval(9999, 0.0, now), Err(IntervalError::UnknownMessage));
        assert_eq!(s.set_interval(ids::ATTITUDE, -5.0, now), Err(IntervalError::BadInterval));
        assert_eq!(s.set_interval(ids::ATTITUDE, f32::NAN, now), Err(IntervalError::BadInterval));
        // Longer than MESSAGE_INTERVAL can report (and than sim time could schedule).
        for huge in [f32::MAX, f32::INFINITY, 1e10] {
            assert_eq!(s.set_interval(ids::ATTITUDE, huge, now), Err(IntervalError::BadInterval), "{huge}");
        }
        s.set_interval(ids::ATTITUDE, 2_000_000_000.0, now).unwrap();
        assert_eq!(s.interval_us(ids::ATTITUDE), Some(2_000_000_000));
        assert!(s.due(now).contains(&ids::ATTITUDE), "due at once");
        assert!(!s.due(now + SimDuration::from_millis(1_999_000)).contains(&ids::ATTITUDE));
        assert!(s.due(now + SimDuration::from_millis(2_000_000)).contains(&ids::ATTITUDE));
    }

    #[test]
    fn version_encoding() {
        assert_eq!(FLIGHT_SW_VERSION, 0x010F_00FF);
        let MavMessage::AUTOPILOT_VERSION(a) = autopilot_version(3) else { panic!() };
        let MavMessage::AUTOPILOT_VERSION(b) = autopilot_version(4) else { panic!() };
        assert_ne!(a.uid, b.uid);
        let caps = a.capabilities.bits();
        for bit in [8192u64, 4, 8, 16, 128] {
            assert_ne!(caps & bit, 0, "capability {bit}");
        }
        assert_eq!(caps & 32, 0, "no FTP");
        assert!(a.flight_sw_version >> 16 >= (1 << 8 | 15));
    }
}
