//! SET_POSITION_TARGET_LOCAL_NED type masks and frames (docs/interop.md items 15 and 27).
//!
//! A type mask bit that is set means "ignore this field". The vehicle reads a mask as PX4's
//! receiver does (`handle_message_set_position_target_local_ned`), field by field
//! ([`classify_axes`]): an ignored field is "not set" (NaN), the rest is flown, whatever
//! the combination. Refused, whole, with the reason: a mask that uses no position, velocity
//! or acceleration axis, and FORCE_SET while an acceleration axis is used (force setpoints
//! are not flown); bits above YAW_RATE (PX4's legacy setpoint types) are ignored, as PX4
//! ignores them. In BODY_NED a group with any axis ignored is ignored whole, as PX4 rotates
//! only whole groups.
//!
//! [`classify_mask`] is the older whole-group reading (each group on all three axes or
//! none; 40 of the 4096 masks in `0..=0x0FFF`, every mask MAVSDK, MAVROS and the ground
//! send), kept for senders that name a mask by its groups.

use mavlink::dialects::common::SET_POSITION_TARGET_LOCAL_NED_DATA;
use thiserror::Error;

/// Type mask bits (`POSITION_TARGET_TYPEMASK_*`); set = ignore.
pub mod bits {
    pub const X_IGNORE: u16 = 1;
    pub const Y_IGNORE: u16 = 2;
    pub const Z_IGNORE: u16 = 4;
    pub const VX_IGNORE: u16 = 8;
    pub const VY_IGNORE: u16 = 16;
    pub const VZ_IGNORE: u16 = 32;
    pub const AX_IGNORE: u16 = 64;
    pub const AY_IGNORE: u16 = 128;
    pub const AZ_IGNORE: u16 = 256;
    pub const FORCE_SET: u16 = 512;
    pub const YAW_IGNORE: u16 = 1024;
    pub const YAW_RATE_IGNORE: u16 = 2048;

    pub const POSITION_IGNORE: u16 = X_IGNORE | Y_IGNORE | Z_IGNORE;
    pub const VELOCITY_IGNORE: u16 = VX_IGNORE | VY_IGNORE | VZ_IGNORE;
    pub const ACCELERATION_IGNORE: u16 = AX_IGNORE | AY_IGNORE | AZ_IGNORE;
    /// Every bit MAVLink defines; anything above is not a field of this message.
    pub const DEFINED: u16 = 0x0FFF;
}

/// Masks that senders commonly use, by name.
pub mod masks {
    /// Position, velocity, acceleration and yaw (MAVSDK's `set_position_velocity_acceleration_ned`,
    /// and what the ground streams).
    pub const POS_VEL_ACC_YAW: u16 = 0x0800;
    /// Position and yaw (MAVSDK `set_position_ned`).
    pub const POSITION_YAW: u16 = 0x09F8;
    /// Velocity and yaw (MAVSDK `set_velocity_ned`).
    pub const VELOCITY_YAW: u16 = 0x09C7;
    /// Position, velocity and yaw (MAVSDK `set_position_velocity_ned`).
    pub const POS_VEL_YAW: u16 = 0x09C0;
    /// Acceleration only (MAVSDK `set_acceleration_ned`).
    pub const ACCELERATION: u16 = 0x0C3F;
}

/// Which of a group's three axes a mask uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Axes {
    pub x: bool,
    pub y: bool,
    pub z: bool,
}

impl Axes {
    fn from_ignore_bits(mask: u16, shift: u32) -> Self {
        Axes { x: mask >> shift & 1 == 0, y: mask >> (shift + 1) & 1 == 0, z: mask >> (shift + 2) & 1 == 0 }
    }

    /// `Some(used)` when all three axes agree, `None` for a partial group.
    fn whole(self) -> Option<bool> {
        (self.x == self.y && self.y == self.z).then_some(self.x)
    }

    pub const NONE: Axes = Axes { x: false, y: false, z: false };
    pub const ALL: Axes = Axes { x: true, y: true, z: true };

    pub const fn any(self) -> bool {
        self.x || self.y || self.z
    }

    pub const fn all(self) -> bool {
        self.x && self.y && self.z
    }

    /// `v` with the unused axes NaN ("not set", as PX4 writes them).
    pub fn mask(self, v: [f32; 3]) -> [f32; 3] {
        let pick = |used: bool, c: f32| if used { c } else { f32::NAN };
        [pick(self.x, v[0]), pick(self.y, v[1]), pick(self.z, v[2])]
    }
}

/// Which fields a mask uses, axis by axis ([`classify_axes`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AxisUse {
    pub position: Axes,
    pub velocity: Axes,
    pub acceleration: Axes,
    pub yaw: bool,
    pub yaw_rate: bool,
}

impl AxisUse {
    /// The groups used on all three axes, the others ignored whole (PX4's BODY_NED reading).
    pub fn whole_groups(self) -> AxisUse {
        let whole = |a: Axes| if a.all() { a } else { Axes::NONE };
        AxisUse {
            position: whole(self.position),
            velocity: whole(self.velocity),
            acceleration: whole(self.acceleration),
            ..self
        }
    }

    fn translation(self) -> bool {
        self.position.any() || self.velocity.any() || self.acceleration.any()
    }
}

/// Reads a mask as PX4 does: every field not ignored is used; refused only when no
/// position, velocity or acceleration axis is used, or FORCE_SET with an acceleration axis.
pub fn classify_axes(mask: u16) -> Result<AxisUse, MaskError> {
    let f = mask_fields(mask);
    let used = AxisUse {
        position: f.position,
        velocity: f.velocity,
        acceleration: f.acceleration,
        yaw: f.yaw,
        yaw_rate: f.yaw_rate,
    };
    if f.force && f.acceleration.any() {
        return Err(MaskError::Force { mask });
    }
    if !used.translation() {
        return Err(MaskError::NoTranslation { mask });
    }
    Ok(used)
}

/// A type mask read field by field, before any judgement on whether we support it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MaskFields {
    pub position: Axes,
    pub velocity: Axes,
    pub acceleration: Axes,
    /// FORCE_SET: the acceleration fields would be a force.
    pub force: bool,
    pub yaw: bool,
    pub yaw_rate: bool,
    /// Bits above [`bits::YAW_RATE_IGNORE`], as sent.
    pub undefined_bits: u16,
}

/// One of the translational groups of a setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    Position,
    Velocity,
    Acceleration,
}

/// Why a type mask is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum MaskError {
    #[error("type mask 0x{mask:04X}: bits above YAW_RATE_IGNORE are not supported")]
    UndefinedBits { mask: u16 },
    #[error("type mask 0x{mask:04X}: {group:?} must be used on all three axes or none")]
    PartialGroup { mask: u16, group: Group },
    #[error("type mask 0x{mask:04X}: force setpoints are not supported")]
    Force { mask: u16 },
    #[error("type mask 0x{mask:04X}: no position, velocity or acceleration is used")]
    NoTranslation { mask: u16 },
}

/// A supported type mask: which groups a setpoint commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SetpointUse {
    pub position: bool,
    pub velocity: bool,
    pub acceleration: bool,
    /// false: keep the current heading (PX4 holds yaw when neither is given).
    pub yaw: bool,
    pub yaw_rate: bool,
}

impl SetpointUse {
    /// The canonical mask for this use (FORCE bit clear).
    pub const fn type_mask(self) -> u16 {
        let mut m = 0;
        if !self.position {
            m |= bits::POSITION_IGNORE;
        }
        if !self.velocity {
            m |= bits::VELOCITY_IGNORE;
        }
        if !self.acceleration {
            m |= bits::ACCELERATION_IGNORE;
        }
        if !self.yaw {
            m |= bits::YAW_IGNORE;
        }
        if !self.yaw_rate {
            m |= bits::YAW_RATE_IGNORE;
        }
        m
    }
}

/// Reads a mask field by field.
pub fn mask_fields(mask: u16) -> MaskFields {
    MaskFields {
        position: Axes::from_ignore_bits(mask, 0),
        velocity: Axes::from_ignore_bits(mask, 3),
        acceleration: Axes::from_ignore_bits(mask, 6),
        force: mask & bits::FORCE_SET != 0,
        yaw: mask & bits::YAW_IGNORE == 0,
        yaw_rate: mask & bits::YAW_RATE_IGNORE == 0,
        undefined_bits: mask & !bits::DEFINED,
    }
}

/// Classifies a mask into a supported [`SetpointUse`], or refuses it (see the module docs
/// for exactly which masks are supported).
pub fn classify_mask(mask: u16) -> Result<SetpointUse, MaskError> {
    let f = mask_fields(mask);
    if f.undefined_bits != 0 {
        return Err(MaskError::UndefinedBits { mask });
    }
    let whole = |axes: Axes, group| axes.whole().ok_or(MaskError::PartialGroup { mask, group });
    let position = whole(f.position, Group::Position)?;
    let velocity = whole(f.velocity, Group::Velocity)?;
    let acceleration = whole(f.acceleration, Group::Acceleration)?;
    if acceleration && f.force {
        return Err(MaskError::Force { mask });
    }
    if !(position || velocity || acceleration) {
        return Err(MaskError::NoTranslation { mask });
    }
    Ok(SetpointUse { position, velocity, acceleration, yaw: f.yaw, yaw_rate: f.yaw_rate })
}

/// Setpoint frames we accept (`MAV_FRAME_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SetpointFrame {
    /// `MAV_FRAME_LOCAL_NED` (1): the shared world origin, north-east-down.
    LocalNed,
    /// `MAV_FRAME_BODY_NED` (8): PX4 reads it as NED axes rotated by the vehicle's yaw
    /// (forward-right-down, levelled), positions relative to the vehicle.
    BodyNed,
}

impl SetpointFrame {
    pub const LOCAL_NED: u8 = 1;
    pub const BODY_NED: u8 = 8;

    pub fn from_raw(frame: u8) -> Result<Self, SetpointError> {
        match frame {
            Self::LOCAL_NED => Ok(SetpointFrame::LocalNed),
            Self::BODY_NED => Ok(SetpointFrame::BodyNed),
            other => Err(SetpointError::Frame(other)),
        }
    }

    pub const fn raw(self) -> u8 {
        match self {
            SetpointFrame::LocalNed => Self::LOCAL_NED,
            SetpointFrame::BodyNed => Self::BODY_NED,
        }
    }
}

/// The used axes of `v`, all finite, the others NaN; `None` if no axis is used.
pub fn axes_used(axes: Axes, v: [f32; 3], field: &'static str) -> Result<Option<[f32; 3]>, SetpointError> {
    if !axes.any() {
        return Ok(None);
    }
    let masked = axes.mask(v);
    let finite = masked.iter().zip([axes.x, axes.y, axes.z]).all(|(c, used)| !used || c.is_finite());
    if finite { Ok(Some(masked)) } else { Err(SetpointError::NonFinite { field }) }
}

/// Why a SET_POSITION_TARGET_LOCAL_NED is refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum SetpointError {
    #[error(transparent)]
    Mask(#[from] MaskError),
    #[error("coordinate frame {0} is not supported (LOCAL_NED 1 or BODY_NED 8)")]
    Frame(u8),
    #[error("setpoint field {field} is not finite")]
    NonFinite { field: &'static str },
}

/// A validated setpoint: exactly the fields its mask uses, all finite. Values are in the
/// message's frame and units; range checks are the vehicle's (they depend on its limits).
/// A group is `None` when no axis of it is used; an unused axis of a used group is NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalSetpoint {
    pub frame: SetpointFrame,
    pub position_m: Option<[f32; 3]>,
    pub velocity_m_s: Option<[f32; 3]>,
    pub acceleration_m_s2: Option<[f32; 3]>,
    pub yaw_rad: Option<f32>,
    pub yaw_rate_rad_s: Option<f32>,
}

impl LocalSetpoint {
    /// Validates a received setpoint whole. Ignored fields may hold anything (senders put 0
    /// or NaN there).
    pub fn from_message(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Result<Self, SetpointError> {
        let frame = SetpointFrame::from_raw(m.coordinate_frame as u8)?;
        let mask = m.type_mask.bits();
        let used = match frame {
            SetpointFrame::LocalNed => classify_axes(mask)?,
            SetpointFrame::BodyNed => {
                let whole = classify_axes(mask)?.whole_groups();
                if !whole.translation() {
                    return Err(MaskError::NoTranslation { mask }.into());
                }
                whole
            }
        };
        let vec3 = |axes: Axes, v: [f32; 3], field| axes_used(axes, v, field);
        let scalar = |on: bool, v: f32, field| -> Result<Option<f32>, SetpointError> {
            match on {
                false => Ok(None),
                true if v.is_finite() => Ok(Some(v)),
                true => Err(SetpointError::NonFinite { field }),
            }
        };
        Ok(LocalSetpoint {
            frame,
            position_m: vec3(used.position, [m.x, m.y, m.z], "position")?,
            velocity_m_s: vec3(used.velocity, [m.vx, m.vy, m.vz], "velocity")?,
            acceleration_m_s2: vec3(used.acceleration, [m.afx, m.afy, m.afz], "acceleration")?,
            yaw_rad: scalar(used.yaw, m.yaw, "yaw")?,
            yaw_rate_rad_s: scalar(used.yaw_rate, m.yaw_rate, "yaw_rate")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavFrame, PositionTargetTypemask};

    /// Expected classification, derived independently of `classify_mask`: enumerate the
    /// supported families and build their masks from the bit table.
    fn supported_table() -> Vec<(u16, SetpointUse)> {
        let mut out = Vec::new();
        for p in [false, true] {
            for v in [false, true] {
                for a in [false, true] {
                    if !(p || v || a) {
                        continue;
                    }
                    for yaw in [false, true] {
                        for yaw_rate in [false, true] {
                            let mut m = 0u16;
                            if !p {
                                m |= 0x007;
                            }
                            if !v {
                                m |= 0x038;
                            }
                            if !a {
                                m |= 0x1C0;
                            }
                            if !yaw {
                                m |= 0x400;
                            }
                            if !yaw_rate {
                                m |= 0x800;
                            }
                            let u = SetpointUse { position: p, velocity: v, acceleration: a, yaw, yaw_rate };
                            out.push((m, u));
                            if !a {
                                out.push((m | 0x200, u));
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn every_mask_is_classified() {
        let table = supported_table();
        assert_eq!(table.len(), 40);
        let mut accepted = 0;
        for mask in 0..=0x0FFFu16 {
            let expected = table.iter().find(|(m, _)| *m == mask).map(|(_, u)| *u);
            match (classify_mask(mask), expected) {
                (Ok(got), Some(want)) => {
                    assert_eq!(got, want, "mask 0x{mask:04X}");
                    accepted += 1;
                }
                (Err(_), None) => {}
                (got, want) => panic!("mask 0x{mask:04X}: got {got:?}, want {want:?}"),
            }
        }
        assert_eq!(accepted, 40);
        for mask in [0x1000u16, 0x2800, 0x3800, 0xF800, 0xFFFF] {
            assert_eq!(classify_mask(mask), Err(MaskError::UndefinedBits { mask }));
        }
    }

    /// Every one of the 65536 masks as PX4's receiver reads it, bit by bit from MAVLink's
    /// table: field i of x, y, z, vx, vy, vz, ax, ay, az is used iff bit i is clear; refused
    /// iff none of those nine is used, or FORCE_SET (bit 9) with any of ax, ay, az used.
    #[test]
    fn every_mask_is_read_axis_by_axis_as_px4_reads_it() {
        let mut flown = 0u32;
        for mask in 0..=u16::MAX {
            let field = |i: u32| mask >> i & 1 == 0;
            let translation = (0..9).any(field);
            let force_with_acceleration = mask & 0x200 != 0 && (6..9).any(field);
            match classify_axes(mask) {
                Ok(used) => {
                    assert!(translation && !force_with_acceleration, "0x{mask:04X}");
                    let axes = [used.position, used.velocity, used.acceleration];
                    for (g, a) in axes.iter().enumerate() {
                        let i = 3 * g as u32;
                        assert_eq!((a.x, a.y, a.z), (field(i), field(i + 1), field(i + 2)), "0x{mask:04X}");
                    }
                    assert_eq!((used.yaw, used.yaw_rate), (field(10), field(11)), "0x{mask:04X}");
                    flown += 1;
                }
                Err(MaskError::Force { .. }) => assert!(force_with_acceleration, "0x{mask:04X}"),
                Err(MaskError::NoTranslation { .. }) => assert!(!translation, "0x{mask:04X}"),
                Err(e) => panic!("0x{mask:04X}: {e}"),
            }
        }
        // Of the 512 translation patterns, 511 use something; of those, the 64 · 7 that use
        // an acceleration axis are refused with FORCE_SET: (511 · 2 − 448) · 4 yaw/yaw-rate
        // combinations · 16 for the upper bits.
        assert_eq!(flown, (511 * 2 - 448) * 4 * 16);
    }

    #[test]
    fn a_partial_mask_carries_nan_in_what_it_does_not_set() {
        // x and y position, z velocity, yaw: legal MAVLink, flown as PX4 flies it.
        let mask = bits::Z_IGNORE
            | bits::VX_IGNORE
            | bits::VY_IGNORE
            | bits::ACCELERATION_IGNORE
            | bits::YAW_RATE_IGNORE;
        let mut m = message(mask, MavFrame::MAV_FRAME_LOCAL_NED);
        m.vz = -0.5;
        let sp = LocalSetpoint::from_message(&m).unwrap();
        let p = sp.position_m.unwrap();
        assert_eq!((p[0], p[1]), (1.0, 2.0));
        assert!(p[2].is_nan());
        let v = sp.velocity_m_s.unwrap();
        assert!(v[0].is_nan() && v[1].is_nan() && v[2] == -0.5);
        assert_eq!(sp.acceleration_m_s2, None);
        // Ignored fields may hold NaN; a used one may not.
        m.z = f32::NAN;
        assert!(LocalSetpoint::from_message(&m).is_ok());
        m.vz = f32::NAN;
        assert_eq!(LocalSetpoint::from_message(&m), Err(SetpointError::NonFinite { field: "velocity" }));
    }

    #[test]
    #[allow(deprecated)] // MAV_FRAME_BODY_NED: superseded upstream, still what PX4 accepts.
    fn in_body_ned_a_partial_group_is_ignored_whole() {
        // x, y velocity only: PX4 rotates whole groups, so nothing is left to fly.
        let mask = masks::VELOCITY_YAW | bits::VZ_IGNORE;
        let mut m = message(mask, MavFrame::MAV_FRAME_BODY_NED);
        m.vx = 1.0;
        m.vy = 0.0;
        assert!(matches!(
            LocalSetpoint::from_message(&m),
            Err(SetpointError::Mask(MaskError::NoTranslation { .. }))
        ));
        // Whole velocity with a partial position: the velocity is flown, the position not.
        let mask = bits::Z_IGNORE | bits::ACCELERATION_IGNORE | bits::YAW_RATE_IGNORE;
        let mut m = message(mask, MavFrame::MAV_FRAME_BODY_NED);
        (m.vx, m.vy, m.vz) = (1.0, 0.0, 0.0);
        let sp = LocalSetpoint::from_message(&m).unwrap();
        assert_eq!((sp.position_m, sp.velocity_m_s), (None, Some([1.0, 0.0, 0.0])));
    }

    #[test]
    fn named_masks_mean_what_the_spec_says() {
        let u = |position, velocity, acceleration, yaw| SetpointUse {
            position,
            velocity,
            acceleration,
            yaw,
            yaw_rate: false,
        };
        assert_eq!(classify_mask(masks::POS_VEL_ACC_YAW), Ok(u(true, true, true, true)));
        assert_eq!(classify_mask(masks::POSITION_YAW), Ok(u(true, false, false, true)));
        assert_eq!(classify_mask(masks::VELOCITY_YAW), Ok(u(false, true, false, true)));
        assert_eq!(classify_mask(masks::POS_VEL_YAW), Ok(u(true, true, false, true)));
        assert_eq!(classify_mask(masks::ACCELERATION), Ok(u(false, false, true, false)));
        for (mask, used) in supported_table() {
            if mask & bits::FORCE_SET == 0 {
                assert_eq!(used.type_mask(), mask);
            }
        }
    }

    #[test]
    fn refusals_say_why() {
        // x/y position with z velocity: legal MAVLink, not a whole group.
        let mask = masks::POS_VEL_ACC_YAW
            | bits::Z_IGNORE
            | bits::VX_IGNORE
            | bits::VY_IGNORE
            | bits::ACCELERATION_IGNORE;
        assert_eq!(classify_mask(mask), Err(MaskError::PartialGroup { mask, group: Group::Position }));
        assert_eq!(classify_mask(0x0A00), Err(MaskError::Force { mask: 0x0A00 }));
        assert_eq!(classify_mask(0x01FF), Err(MaskError::NoTranslation { mask: 0x01FF }));
        let f = mask_fields(0x0A05);
        assert_eq!(f.position, Axes { x: false, y: true, z: false });
        assert!(f.force && f.yaw && !f.yaw_rate);
    }

    fn message(mask: u16, frame: MavFrame) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 1.0,
            y: 2.0,
            z: -3.0,
            vx: f32::NAN,
            vy: f32::NAN,
            vz: f32::NAN,
            yaw: 0.5,
            type_mask: PositionTargetTypemask::from_bits_retain(mask),
            coordinate_frame: frame,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        }
    }

    #[test]
    #[allow(deprecated)] // MAV_FRAME_BODY_NED: superseded upstream, still what PX4 accepts.
    fn setpoint_is_validated_whole() {
        let sp = LocalSetpoint::from_message(&message(masks::POSITION_YAW, MavFrame::MAV_FRAME_LOCAL_NED))
            .unwrap();
        assert_eq!(sp.frame, SetpointFrame::LocalNed);
        assert_eq!(sp.position_m, Some([1.0, 2.0, -3.0]));
        assert_eq!(
            (sp.velocity_m_s, sp.acceleration_m_s2, sp.yaw_rad, sp.yaw_rate_rad_s),
            (None, None, Some(0.5), None)
        );
        let body =
            LocalSetpoint::from_message(&message(masks::POSITION_YAW, MavFrame::MAV_FRAME_BODY_NED)).unwrap();
        assert_eq!(body.frame, SetpointFrame::BodyNed);
        // NaN in a used field refuses the whole setpoint.
        assert_eq!(
            LocalSetpoint::from_message(&message(masks::POS_VEL_YAW, MavFrame::MAV_FRAME_LOCAL_NED)),
            Err(SetpointError::NonFinite { field: "velocity" })
        );
        assert_eq!(
            LocalSetpoint::from_message(&message(masks::POSITION_YAW, MavFrame::MAV_FRAME_LOCAL_ENU)),
            Err(SetpointError::Frame(4))
        );
        assert!(matches!(
            LocalSetpoint::from_message(&message(0x0A00, MavFrame::MAV_FRAME_LOCAL_NED)),
            Err(SetpointError::Mask(MaskError::Force { .. }))
        ));
    }
}
