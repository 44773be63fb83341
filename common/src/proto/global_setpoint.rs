//! SET_POSITION_TARGET_GLOBAL_INT (docs/interop.md item 27), validated as PX4 reads it
//! (`mavlink_receiver.cpp`, `handle_message_set_position_target_global_int`): the type mask
//! field by field as for SET_POSITION_TARGET_LOCAL_NED ([`classify_axes`]), except that the
//! position is used only on all three axes (PX4 projects a whole point); a position in one of the
//! frames GLOBAL_INT (altitude AMSL), GLOBAL_RELATIVE_ALT_INT (above home) or
//! GLOBAL_TERRAIN_ALT_INT (above the ground under the vehicle); velocity, acceleration and
//! yaw in local NED. The frame only matters when the position is used, as on PX4.
//! Converting latitude and longitude to the local frame is the vehicle's (it knows its
//! origin).

use mavlink::dialects::common::SET_POSITION_TARGET_GLOBAL_INT_DATA;
use thiserror::Error;

use super::mask::{MaskError, SetpointError, axes_used, classify_axes};

/// What a global setpoint's altitude is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AltitudeReference {
    /// `MAV_FRAME_GLOBAL_INT` (5): above mean sea level.
    Amsl,
    /// `MAV_FRAME_GLOBAL_RELATIVE_ALT_INT` (6): above home.
    Home,
    /// `MAV_FRAME_GLOBAL_TERRAIN_ALT_INT` (11): above the ground under the vehicle.
    Terrain,
}

impl AltitudeReference {
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
    pub const GLOBAL_TERRAIN_ALT_INT: u8 = 11;

    pub fn from_raw(frame: u8) -> Result<Self, GlobalSetpointError> {
        match frame {
            Self::GLOBAL_INT => Ok(AltitudeReference::Amsl),
            Self::GLOBAL_RELATIVE_ALT_INT => Ok(AltitudeReference::Home),
            Self::GLOBAL_TERRAIN_ALT_INT => Ok(AltitudeReference::Terrain),
            other => Err(GlobalSetpointError::Frame(other)),
        }
    }
}

/// A geodetic target point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalPosition {
    /// [deg] WGS-84, from `lat_int` · 1e−7.
    pub latitude_deg: f64,
    /// [deg] WGS-84, from `lon_int` · 1e−7.
    pub longitude_deg: f64,
    /// [m] Above [`GlobalPosition::reference`].
    pub altitude_m: f64,
    pub reference: AltitudeReference,
}

/// Why a SET_POSITION_TARGET_GLOBAL_INT is refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum GlobalSetpointError {
    #[error(transparent)]
    Setpoint(#[from] SetpointError),
    #[error(
        "coordinate frame {0} is not supported for a global position (GLOBAL_INT 5, GLOBAL_RELATIVE_ALT_INT 6 or GLOBAL_TERRAIN_ALT_INT 11)"
    )]
    Frame(u8),
    #[error("latitude {lat_int}e-7 or longitude {lon_int}e-7 is outside ±90° / ±180°")]
    Coordinates { lat_int: i32, lon_int: i32 },
}

/// A validated global setpoint: exactly the fields its mask uses, all finite; velocity and
/// acceleration NED [m/s], [m/s²] (an unused axis of a used group NaN), yaw NED [rad], [rad/s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalSetpoint {
    pub position: Option<GlobalPosition>,
    pub velocity_m_s: Option<[f32; 3]>,
    pub acceleration_m_s2: Option<[f32; 3]>,
    pub yaw_rad: Option<f32>,
    pub yaw_rate_rad_s: Option<f32>,
}

impl GlobalSetpoint {
    /// Validates a received setpoint whole; ignored fields may hold anything.
    pub fn from_message(m: &SET_POSITION_TARGET_GLOBAL_INT_DATA) -> Result<Self, GlobalSetpointError> {
        let mask = m.type_mask.bits();
        let used = classify_axes(mask).map_err(SetpointError::from)?;
        let position_used = used.position.all();
        if !(position_used || used.velocity.any() || used.acceleration.any()) {
            return Err(SetpointError::from(MaskError::NoTranslation { mask }).into());
        }
        let finite = |on: bool, v: f32, field| match on {
            false => Ok(None),
            true if v.is_finite() => Ok(Some(v)),
            true => Err(SetpointError::NonFinite { field }),
        };
        let position = if position_used {
            let reference = AltitudeReference::from_raw(m.coordinate_frame as u8)?;
            if !(m.lat_int.unsigned_abs() <= 900_000_000 && m.lon_int.unsigned_abs() <= 1_800_000_000) {
                return Err(GlobalSetpointError::Coordinates { lat_int: m.lat_int, lon_int: m.lon_int });
            }
            let altitude_m = finite(true, m.alt, "alt")?.map(f64::from).unwrap_or_default();
            Some(GlobalPosition {
                latitude_deg: f64::from(m.lat_int) * 1e-7,
                longitude_deg: f64::from(m.lon_int) * 1e-7,
                altitude_m,
                reference,
            })
        } else {
            None
        };
        Ok(GlobalSetpoint {
            position,
            velocity_m_s: axes_used(used.velocity, [m.vx, m.vy, m.vz], "velocity")?,
            acceleration_m_s2: axes_used(used.acceleration, [m.afx, m.afy, m.afz], "acceleration")?,
            yaw_rad: finite(used.yaw, m.yaw, "yaw")?,
            yaw_rate_rad_s: finite(used.yaw_rate, m.yaw_rate, "yaw_rate")?,
        })
    }
}

#[cfg(test)]
// The *_INT frames: superseded upstream since 2024, still what PX4 v1.14/1.15 reads.
#[allow(deprecated)]
mod tests {
    use super::*;
    use crate::proto::mask::{MaskError, masks};
    use mavlink::dialects::common::{MavFrame, PositionTargetTypemask};

    fn message(mask: u16, frame: MavFrame) -> SET_POSITION_TARGET_GLOBAL_INT_DATA {
        SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: 473_977_420,
            lon_int: 85_455_940,
            alt: 12.5,
            vx: f32::NAN,
            yaw: 0.25,
            type_mask: PositionTargetTypemask::from_bits_retain(mask),
            coordinate_frame: frame,
            ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
        }
    }

    #[test]
    fn each_global_frame_names_its_altitude_reference() {
        for (frame, reference) in [
            (MavFrame::MAV_FRAME_GLOBAL_INT, AltitudeReference::Amsl),
            (MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, AltitudeReference::Home),
            (MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, AltitudeReference::Terrain),
        ] {
            let sp = GlobalSetpoint::from_message(&message(masks::POSITION_YAW, frame)).unwrap();
            let p = sp.position.unwrap();
            // 1e-7 degrees per unit, exactly as sent.
            assert!((p.latitude_deg - 47.397742).abs() < 1e-9 && (p.longitude_deg - 8.545594).abs() < 1e-9);
            assert_eq!((p.altitude_m, p.reference), (12.5, reference));
            assert_eq!((sp.velocity_m_s, sp.yaw_rad), (None, Some(0.25)));
        }
    }

    #[test]
    fn refusals_say_why() {
        assert_eq!(
            GlobalSetpoint::from_message(&message(masks::POSITION_YAW, MavFrame::MAV_FRAME_GLOBAL)),
            Err(GlobalSetpointError::Frame(0))
        );
        // Without a position the frame does not matter (PX4 reads velocity as NED).
        let mut velocity_only = message(masks::VELOCITY_YAW, MavFrame::MAV_FRAME_LOCAL_NED);
        velocity_only.vx = 1.0;
        assert_eq!(GlobalSetpoint::from_message(&velocity_only).unwrap().velocity_m_s, Some([1.0, 0.0, 0.0]));
        let mut north_of_the_pole = message(masks::POSITION_YAW, MavFrame::MAV_FRAME_GLOBAL_INT);
        north_of_the_pole.lat_int = 900_000_001;
        assert!(matches!(
            GlobalSetpoint::from_message(&north_of_the_pole),
            Err(GlobalSetpointError::Coordinates { lat_int: 900_000_001, .. })
        ));
        let mut no_altitude = message(masks::POSITION_YAW, MavFrame::MAV_FRAME_GLOBAL_INT);
        no_altitude.alt = f32::NAN;
        assert_eq!(
            GlobalSetpoint::from_message(&no_altitude),
            Err(GlobalSetpointError::Setpoint(SetpointError::NonFinite { field: "alt" }))
        );
        assert_eq!(
            GlobalSetpoint::from_message(&message(masks::POS_VEL_YAW, MavFrame::MAV_FRAME_GLOBAL_INT)),
            Err(GlobalSetpointError::Setpoint(SetpointError::NonFinite { field: "velocity" }))
        );
        assert!(matches!(
            GlobalSetpoint::from_message(&message(0x0A00, MavFrame::MAV_FRAME_GLOBAL_INT)),
            Err(GlobalSetpointError::Setpoint(SetpointError::Mask(MaskError::Force { .. })))
        ));
    }
}
