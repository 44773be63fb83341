//! The navigation commands at the MAVLink boundary: MAV_CMD_DO_REPOSITION (192) and
//! MAV_CMD_DO_CHANGE_SPEED (178), from COMMAND_LONG or COMMAND_INT, read into the
//! autopilot's world-frame requests ([`Reposition`], [`SpeedType`]). Geodetic positions go
//! to ENU here, through the world's [`GeoOrigin`], and nowhere else.

use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavFrame, MavResult};
use nalgebra::Vector3;
use rendezvous_common::frames::yaw_ned_to_enu;
use rendezvous_common::proto::Command;
use thiserror::Error;

use crate::autopilot::{Reposition, SpeedType};
use crate::telemetry::GeoOrigin;

/// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: the only flag PX4 knows, and one it requires.
pub const REPOSITION_FLAG_CHANGE_MODE: u32 = 1;
/// [m] A reposition target further than this above or below home is refused: no garbled
/// altitude (1e30 m) is flown toward.
pub const MAX_REPOSITION_HEIGHT_M: f64 = 10_000.0;
/// COMMAND_INT x / y meaning "no value" (MAVLink: INT32_MAX for an unset integer field).
const INT_UNSET: i32 = i32::MAX;

/// MAV_FRAME numbers a DO_REPOSITION by COMMAND_INT may use.
mod frame {
    pub const GLOBAL: u8 = 0;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
}

/// Why a navigation command is not carried out.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NavCommandError {
    #[error("Reposition unsupported: param2 {0} must be MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (1)")]
    RepositionFlags(f32),
    #[error("Reposition denied: frame {0} is not a global frame")]
    Frame(u8),
    #[error("Reposition denied: latitude {latitude_deg} / longitude {longitude_deg} out of range")]
    LatLon { latitude_deg: f64, longitude_deg: f64 },
    #[error(
        "Reposition denied: {height_m:.0} m from home's altitude is beyond {MAX_REPOSITION_HEIGHT_M:.0} m"
    )]
    Altitude { height_m: f64 },
    #[error("Change speed denied: speed type {0} unknown")]
    SpeedType(f32),
}

impl NavCommandError {
    /// The COMMAND_ACK result, as PX4 answers.
    pub fn result(&self) -> MavResult {
        match self {
            NavCommandError::RepositionFlags(_) => MavResult::MAV_RESULT_UNSUPPORTED,
            _ => MavResult::MAV_RESULT_DENIED,
        }
    }
}

/// A DO_REPOSITION read into the world frame. `home_z_m` [m] is home's ENU z, for the
/// relative-altitude frames. param1 ground speed [m/s] (−1: the cruise speed), param2 flags,
/// param4 yaw [deg, NED] (NaN: keep), then latitude, longitude [deg] (COMMAND_INT: 1e7 deg,
/// INT32_MAX unset) and altitude [m] (AMSL, or above home in the relative frames), each
/// NaN to keep the current value.
pub fn reposition(c: &Command, origin: &GeoOrigin, home_z_m: f64) -> Result<Reposition, NavCommandError> {
    let [p1, p2, _p3, p4] = c.params_1_to_4();
    let flags = if p2.is_finite() && p2 >= 0.0 && p2 <= u32::MAX as f32 { p2 as u32 } else { u32::MAX };
    if flags != REPOSITION_FLAG_CHANGE_MODE {
        return Err(NavCommandError::RepositionFlags(p2));
    }
    let (lat, lon, alt, relative) = match c {
        Command::Long(l) => (f64::from(l.params[4]), f64::from(l.params[5]), f64::from(l.params[6]), false),
        Command::Int(i) => {
            let relative = match i.frame {
                frame::GLOBAL | frame::GLOBAL_INT => false,
                frame::GLOBAL_RELATIVE_ALT | frame::GLOBAL_RELATIVE_ALT_INT => true,
                other => return Err(NavCommandError::Frame(other)),
            };
            let deg = |v: i32| if v == INT_UNSET { f64::NAN } else { f64::from(v) * 1e-7 };
            (deg(i.x), deg(i.y), f64::from(i.z), relative)
        }
    };
    // A position needs both coordinates, as PX4 takes it.
    let xy_m = if lat.is_finite() && lon.is_finite() {
        if lat.abs() > 90.0 || lon.abs() > 180.0 {
            return Err(NavCommandError::LatLon { latitude_deg: lat, longitude_deg: lon });
        }
        let p = origin.to_enu(lat, lon, origin.altitude_m);
        Some([p.x, p.y])
    } else {
        None
    };
    let z_m = if alt.is_finite() {
        let z = if relative { home_z_m + alt } else { alt - origin.altitude_m };
        if (z - home_z_m).abs() > MAX_REPOSITION_HEIGHT_M {
            return Err(NavCommandError::Altitude { height_m: z - home_z_m });
        }
        Some(z)
    } else {
        None
    };
    Ok(Reposition {
        xy_m,
        z_m,
        yaw_rad: p4.is_finite().then(|| yaw_ned_to_enu(f64::from(p4).to_radians())),
        ground_speed_mps: (p1.is_finite() && p1 > 0.0).then_some(f64::from(p1)),
    })
}

/// [m] ENU of a mission or rally item's x, y (1e7 deg) and z (AMSL in the GLOBAL frames,
/// above home in the relative ones); `None` for other frames, an unset or out-of-range
/// position, or an altitude beyond [`MAX_REPOSITION_HEIGHT_M`] from home.
pub fn item_position_enu(
    item: &MISSION_ITEM_INT_DATA,
    origin: &GeoOrigin,
    home_z_m: f64,
) -> Option<Vector3<f64>> {
    // The _INT frames are superseded upstream, yet QGroundControl and MAVSDK still send them.
    #[allow(deprecated)]
    let relative = match item.frame {
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => false,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => true,
        _ => return None,
    };
    let (lat, lon, alt) = (f64::from(item.x) * 1e-7, f64::from(item.y) * 1e-7, f64::from(item.z));
    if item.x == INT_UNSET || item.y == INT_UNSET || lat.abs() > 90.0 || lon.abs() > 180.0 || !alt.is_finite()
    {
        return None;
    }
    let z = if relative { home_z_m + alt } else { alt - origin.altitude_m };
    if (z - home_z_m).abs() > MAX_REPOSITION_HEIGHT_M {
        return None;
    }
    let p = origin.to_enu(lat, lon, origin.altitude_m);
    Some(Vector3::new(p.x, p.y, z))
}

/// A DO_CHANGE_SPEED: param1 speed type (0 airspeed and 1 ground speed set a multicopter's
/// horizontal speed, 2 climb, 3 descent), param2 speed [m/s] (−1 or any value ≤ 0: back to
/// the default).
pub fn change_speed(c: &Command) -> Result<(SpeedType, f64), NavCommandError> {
    let [p1, p2, ..] = c.params_1_to_4();
    let kind = match p1 {
        0.0 | 1.0 => SpeedType::Horizontal,
        2.0 => SpeedType::Climb,
        3.0 => SpeedType::Descent,
        other => return Err(NavCommandError::SpeedType(other)),
    };
    Ok((kind, f64::from(p2)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rendezvous_common::proto::{CommandInt, CommandLong};
    use std::f64::consts::FRAC_PI_2;

    fn long(params: [f32; 7]) -> Command {
        Command::Long(CommandLong {
            target_system: 1,
            target_component: 1,
            command: 192,
            confirmation: 0,
            params,
        })
    }

    fn int(frame: u8, params: [f32; 4], x: i32, y: i32, z: f32) -> Command {
        Command::Int(CommandInt {
            target_system: 1,
            target_component: 1,
            frame,
            command: 192,
            current: 0,
            autocontinue: 0,
            params,
            x,
            y,
            z,
        })
    }

    const NAN: f32 = f32::NAN;

    #[test]
    fn reposition_by_command_long_is_amsl_and_nan_keeps() {
        let origin = GeoOrigin::default();
        // 0.0001° of latitude north of the origin: 11.1 m (the Earth's radius × 1e-4 rad/57.3).
        let lat = (origin.latitude_deg + 1e-4) as f32;
        let r =
            reposition(&long([-1.0, 1.0, 0.0, 90.0, lat, origin.longitude_deg as f32, 498.0]), &origin, 0.0)
                .unwrap();
        let [x, y] = r.xy_m.unwrap();
        let north_m = 1e-4_f64.to_radians() * 6_371_000.0;
        // f32 latitude carries about 0.4 m of rounding at 47°.
        assert!(x.abs() < 0.5 && (y - north_m).abs() < 0.5, "{x} {y} vs {north_m}");
        assert_eq!(r.z_m, Some(10.0), "498 m AMSL over a 488 m origin");
        // Yaw 90° NED (east) is 0 rad ENU.
        assert!(r.yaw_rad.unwrap().abs() < 1e-9);
        assert_eq!(r.ground_speed_mps, None, "-1: the cruise speed");
        // QGroundControl's pause: every field NaN.
        let pause = reposition(&long([-1.0, 1.0, 0.0, NAN, NAN, NAN, NAN]), &origin, 0.0).unwrap();
        assert_eq!(pause, Reposition::default());
        // Its change-altitude: only the altitude.
        let up = reposition(&long([-1.0, 1.0, 0.0, NAN, NAN, NAN, 500.0]), &origin, 0.0).unwrap();
        assert_eq!((up.xy_m, up.z_m, up.yaw_rad), (None, Some(12.0), None));
        // One coordinate alone is no position.
        let half = reposition(&long([2.0, 1.0, 0.0, 0.0, 47.0, NAN, NAN]), &origin, 0.0).unwrap();
        assert_eq!(half.xy_m, None);
        assert_eq!(half.ground_speed_mps, Some(2.0));
        assert!((half.yaw_rad.unwrap() - FRAC_PI_2).abs() < 1e-9, "0° NED (north) is π/2 ENU");
    }

    #[test]
    fn reposition_by_command_int_in_each_global_frame() {
        let origin = GeoOrigin::default();
        let x = (origin.latitude_deg * 1e7).round() as i32;
        let y = (origin.longitude_deg * 1e7).round() as i32;
        let home_z = 2.0;
        for (f, z, want) in [
            (frame::GLOBAL, 493.0, 5.0),
            (frame::GLOBAL_INT, 493.0, 5.0),
            (frame::GLOBAL_RELATIVE_ALT, 5.0, 7.0),
            (frame::GLOBAL_RELATIVE_ALT_INT, 5.0, 7.0),
        ] {
            let r = reposition(&int(f, [-1.0, 1.0, 0.0, NAN], x, y, z), &origin, home_z).unwrap();
            assert_eq!(r.z_m, Some(want), "frame {f}");
            let [ex, ey] = r.xy_m.unwrap();
            assert!(ex.abs() < 0.01 && ey.abs() < 0.01, "frame {f}: {ex} {ey}");
        }
        let unset =
            reposition(&int(6, [-1.0, 1.0, 0.0, NAN], i32::MAX, i32::MAX, NAN), &origin, 0.0).unwrap();
        assert_eq!(unset, Reposition::default());
        assert_eq!(
            reposition(&int(1, [-1.0, 1.0, 0.0, NAN], 0, 0, 0.0), &origin, 0.0),
            Err(NavCommandError::Frame(1))
        );
    }

    #[test]
    fn reposition_refusals_as_px4_answers_them() {
        let origin = GeoOrigin::default();
        for flags in [0.0, 2.0, 3.0, NAN, -1.0, 1e30] {
            let e = reposition(&long([-1.0, flags, 0.0, NAN, NAN, NAN, NAN]), &origin, 0.0).unwrap_err();
            assert_eq!(e.result(), MavResult::MAV_RESULT_UNSUPPORTED, "{flags}");
        }
        let e = reposition(&long([-1.0, 1.0, 0.0, NAN, 91.0, 8.0, NAN]), &origin, 0.0).unwrap_err();
        assert!(matches!(e, NavCommandError::LatLon { .. }) && e.result() == MavResult::MAV_RESULT_DENIED);
        let e = reposition(&long([-1.0, 1.0, 0.0, NAN, NAN, NAN, 1e30]), &origin, 0.0).unwrap_err();
        assert!(matches!(e, NavCommandError::Altitude { .. }), "{e}");
    }

    #[test]
    #[allow(deprecated)] // the _INT frames, as clients still send them
    fn item_positions_in_the_global_frames() {
        let origin = GeoOrigin::default();
        let east = Vector3::new(25.0, -10.0, 0.0);
        let (lat, lon, _) = origin.to_geodetic(&east);
        let item = |frame, z| MISSION_ITEM_INT_DATA {
            frame,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        // 1e-7° is 1.1 cm: the round trip is within 2 cm.
        let p =
            item_position_enu(&item(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3.0), &origin, 1.0).unwrap();
        assert!((p - Vector3::new(25.0, -10.0, 4.0)).norm() < 0.02, "{p:?}");
        let p = item_position_enu(&item(MavFrame::MAV_FRAME_GLOBAL, 490.0), &origin, 1.0).unwrap();
        assert!((p.z - 2.0).abs() < 1e-9);
        assert_eq!(item_position_enu(&item(MavFrame::MAV_FRAME_MISSION, 3.0), &origin, 0.0), None);
        assert_eq!(item_position_enu(&item(MavFrame::MAV_FRAME_GLOBAL, f32::NAN), &origin, 0.0), None);
    }

    #[test]
    fn change_speed_types() {
        let c = |p1: f32, p2: f32| long([p1, p2, -1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(change_speed(&c(1.0, 2.0)), Ok((SpeedType::Horizontal, 2.0)));
        assert_eq!(change_speed(&c(0.0, 4.0)), Ok((SpeedType::Horizontal, 4.0)));
        assert_eq!(change_speed(&c(2.0, 1.0)), Ok((SpeedType::Climb, 1.0)));
        assert_eq!(change_speed(&c(3.0, -1.0)), Ok((SpeedType::Descent, -1.0)));
        assert_eq!(change_speed(&c(4.0, 1.0)), Err(NavCommandError::SpeedType(4.0)));
        assert!(change_speed(&c(NAN, 1.0)).is_err());
    }
}
