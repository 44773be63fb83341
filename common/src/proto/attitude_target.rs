//! SET_ATTITUDE_TARGET (docs/interop.md item 27), validated as PX4 reads it
//! (`mavlink_receiver.cpp`, `handle_message_set_attitude_target`, multicopter):
//! - ATTITUDE_IGNORE clear: fly the quaternion (NED → FRD), with the body yaw rate as
//!   feedforward unless ignored; the roll and pitch rates are not used.
//! - ATTITUDE_IGNORE set, roll and pitch rates both used: fly body rates; an ignored yaw
//!   rate is 0.
//! - Neither: nothing to fly (PX4 drops it).
//!
//! Thrust is normalised, 0 to 1: `thrust`, or −`thrust_body[2]` (FRD z) with
//! THRUST_BODY_SET, or 0 with THROTTLE_IGNORE (PX4 leaves the setpoint's thrust at zero).

use mavlink::dialects::common::SET_ATTITUDE_TARGET_DATA;
use thiserror::Error;

/// Type mask bits (`ATTITUDE_TARGET_TYPEMASK_*`); set = ignore, except THRUST_BODY_SET.
pub mod bits {
    pub const BODY_ROLL_RATE_IGNORE: u8 = 1;
    pub const BODY_PITCH_RATE_IGNORE: u8 = 2;
    pub const BODY_YAW_RATE_IGNORE: u8 = 4;
    pub const THRUST_BODY_SET: u8 = 32;
    pub const THROTTLE_IGNORE: u8 = 64;
    pub const ATTITUDE_IGNORE: u8 = 128;
}

/// Masks senders use, by name.
pub mod masks {
    /// MAVSDK `set_attitude`: attitude and thrust, every body rate ignored.
    pub const ATTITUDE: u8 = super::bits::BODY_ROLL_RATE_IGNORE
        | super::bits::BODY_PITCH_RATE_IGNORE
        | super::bits::BODY_YAW_RATE_IGNORE;
    /// MAVSDK `set_attitude_rate`: body rates and thrust.
    pub const BODY_RATES: u8 = super::bits::ATTITUDE_IGNORE;
}

/// What an attitude target commands, in the message's frames (NED, FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AttitudeCommand {
    /// Rotation NED → FRD as (w, x, y, z), normalised; yaw rate feedforward [rad/s] FRD z.
    Attitude { q_ned_frd: [f64; 4], yaw_rate_rad_s: Option<f64> },
    /// [rad/s] Body rates FRD.
    BodyRates { roll_rad_s: f64, pitch_rad_s: f64, yaw_rad_s: f64 },
}

/// A validated SET_ATTITUDE_TARGET.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTargetSetpoint {
    pub command: AttitudeCommand,
    /// Collective thrust, normalised to [0, 1] (multicopters do not reverse).
    pub thrust: f64,
}

/// Why a SET_ATTITUDE_TARGET is refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum AttitudeTargetError {
    #[error("type mask 0x{0:02X} uses neither the attitude nor the roll and pitch rates")]
    NothingToFly(u8),
    #[error("attitude quaternion is not a rotation (not finite, or its norm is not near 1)")]
    Quaternion,
    #[error("attitude setpoint field {0} is not finite")]
    NonFinite(&'static str),
    #[error("thrust {0} is outside 0 to 1")]
    Thrust(f32),
}

/// [−] How far a quaternion's norm may be from 1 and still be read as a rotation (a sender's
/// float rounding is 1e-7; anything near 0.5 is not a rotation at all).
pub const QUATERNION_NORM_TOLERANCE: f64 = 0.1;

impl AttitudeTargetSetpoint {
    pub fn from_message(m: &SET_ATTITUDE_TARGET_DATA) -> Result<Self, AttitudeTargetError> {
        let mask = m.type_mask.bits();
        let used = |bit: u8| mask & bit == 0;
        let finite = |v: f32, field| {
            if v.is_finite() { Ok(f64::from(v)) } else { Err(AttitudeTargetError::NonFinite(field)) }
        };
        let command = if used(bits::ATTITUDE_IGNORE) {
            let q = m.q.map(f64::from);
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(norm.is_finite() && (norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE) {
                return Err(AttitudeTargetError::Quaternion);
            }
            let yaw_rate_rad_s = match used(bits::BODY_YAW_RATE_IGNORE) {
                true => Some(finite(m.body_yaw_rate, "body_yaw_rate")?),
                false => None,
            };
            AttitudeCommand::Attitude { q_ned_frd: q.map(|c| c / norm), yaw_rate_rad_s }
        } else if used(bits::BODY_ROLL_RATE_IGNORE) && used(bits::BODY_PITCH_RATE_IGNORE) {
            AttitudeCommand::BodyRates {
                roll_rad_s: finite(m.body_roll_rate, "body_roll_rate")?,
                pitch_rad_s: finite(m.body_pitch_rate, "body_pitch_rate")?,
                yaw_rad_s: match used(bits::BODY_YAW_RATE_IGNORE) {
                    true => finite(m.body_yaw_rate, "body_yaw_rate")?,
                    false => 0.0,
                },
            }
        } else {
            return Err(AttitudeTargetError::NothingToFly(mask));
        };
        let thrust = if mask & bits::THRUST_BODY_SET != 0 {
            -m.thrust_body[2]
        } else if used(bits::THROTTLE_IGNORE) {
            m.thrust
        } else {
            0.0
        };
        if !(thrust.is_finite() && (0.0..=1.0).contains(&thrust)) {
            return Err(AttitudeTargetError::Thrust(thrust));
        }
        Ok(AttitudeTargetSetpoint { command, thrust: f64::from(thrust) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::AttitudeTargetTypemask;

    fn message(mask: u8, q: [f32; 4], rates: [f32; 3], thrust: f32) -> SET_ATTITUDE_TARGET_DATA {
        SET_ATTITUDE_TARGET_DATA {
            q,
            body_roll_rate: rates[0],
            body_pitch_rate: rates[1],
            body_yaw_rate: rates[2],
            thrust,
            type_mask: AttitudeTargetTypemask::from_bits_retain(mask),
            thrust_body: [0.0, 0.0, -0.25],
            ..SET_ATTITUDE_TARGET_DATA::DEFAULT
        }
    }

    /// Every mask: what PX4's receiver does with it, from the bit table (module docs).
    #[test]
    fn every_mask_is_read_as_px4_reads_it() {
        let q = [0.5f32, 0.5, 0.5, 0.5];
        for mask in 0..=u8::MAX {
            let got = AttitudeTargetSetpoint::from_message(&message(mask, q, [0.1, 0.2, 0.3], 0.6));
            let attitude = mask & 128 == 0;
            let roll_and_pitch = mask & 3 == 0;
            let yaw_rate = mask & 4 == 0;
            let want_thrust = if mask & 32 != 0 {
                0.25
            } else if mask & 64 == 0 {
                0.6
            } else {
                0.0
            };
            match got {
                Ok(sp) => {
                    assert!(attitude || roll_and_pitch, "0x{mask:02X} flown");
                    assert!((sp.thrust - want_thrust).abs() < 1e-6, "0x{mask:02X} thrust {}", sp.thrust);
                    match sp.command {
                        AttitudeCommand::Attitude { q_ned_frd, yaw_rate_rad_s } => {
                            assert!(attitude);
                            assert_eq!(q_ned_frd, [0.5; 4]);
                            assert_eq!(yaw_rate_rad_s.is_some(), yaw_rate, "0x{mask:02X}");
                        }
                        AttitudeCommand::BodyRates { roll_rad_s, pitch_rad_s, yaw_rad_s } => {
                            assert!(!attitude && roll_and_pitch);
                            assert!((roll_rad_s - 0.1).abs() < 1e-7 && (pitch_rad_s - 0.2).abs() < 1e-7);
                            assert_eq!(yaw_rad_s == 0.0, !yaw_rate, "0x{mask:02X}");
                        }
                    }
                }
                Err(e) => {
                    assert!(!(attitude || roll_and_pitch), "0x{mask:02X}: {e}");
                    assert_eq!(e, AttitudeTargetError::NothingToFly(mask));
                }
            }
        }
    }

    #[test]
    fn what_cannot_be_flown_is_refused_by_name() {
        let level = [1.0f32, 0.0, 0.0, 0.0];
        let read = |m| AttitudeTargetSetpoint::from_message(&m);
        assert_eq!(
            read(message(masks::ATTITUDE, [0.0; 4], [0.0; 3], 0.5)),
            Err(AttitudeTargetError::Quaternion)
        );
        assert_eq!(
            read(message(masks::ATTITUDE, [f32::NAN; 4], [0.0; 3], 0.5)),
            Err(AttitudeTargetError::Quaternion)
        );
        assert_eq!(
            read(message(masks::ATTITUDE, level, [0.0; 3], 1.5)),
            Err(AttitudeTargetError::Thrust(1.5))
        );
        assert_eq!(
            read(message(masks::ATTITUDE, level, [0.0; 3], -0.1)),
            Err(AttitudeTargetError::Thrust(-0.1))
        );
        assert!(matches!(
            read(message(masks::ATTITUDE, level, [0.0; 3], f32::NAN)),
            Err(AttitudeTargetError::Thrust(_))
        ));
        assert_eq!(
            read(message(masks::BODY_RATES, level, [f32::INFINITY, 0.0, 0.0], 0.5)),
            Err(AttitudeTargetError::NonFinite("body_roll_rate"))
        );
        // A slightly unnormalised quaternion is normalised, as a float sender's rounding needs.
        let sp = read(message(masks::ATTITUDE, [1.05, 0.0, 0.0, 0.0], [0.0; 3], 0.5)).unwrap();
        assert_eq!(
            sp.command,
            AttitudeCommand::Attitude { q_ned_frd: [1.0, 0.0, 0.0, 0.0], yaw_rate_rad_s: None }
        );
    }
}
