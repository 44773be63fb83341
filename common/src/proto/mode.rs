//! PX4 custom modes, as PX4 puts them in `HEARTBEAT.custom_mode` and reads them from
//! `MAV_CMD_DO_SET_MODE` (PX4 `src/modules/commander/px4_custom_mode.h`).
//!
//! `custom_mode` is a little-endian union `{ reserved: u16, main_mode: u8, sub_mode: u8 }`,
//! i.e. `main << 16 | sub << 24`. Every tool that knows PX4 (QGC, MAVSDK, pymavlink,
//! MAVProxy) names the vehicle's mode from these two bytes alone.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`: the custom-mode bytes are meaningful.
pub const MODE_FLAG_CUSTOM_MODE_ENABLED: u8 = 1;
/// `MAV_MODE_FLAG_SAFETY_ARMED`: reported in `HEARTBEAT.base_mode` while armed.
pub const MODE_FLAG_SAFETY_ARMED: u8 = 128;

/// PX4 main modes (`PX4_CUSTOM_MAIN_MODE_*`).
pub mod main_mode {
    pub const MANUAL: u8 = 1;
    pub const ALTCTL: u8 = 2;
    pub const POSCTL: u8 = 3;
    pub const AUTO: u8 = 4;
    pub const ACRO: u8 = 5;
    pub const OFFBOARD: u8 = 6;
    pub const STABILIZED: u8 = 7;
}

/// PX4 sub modes of [`main_mode::AUTO`] (`PX4_CUSTOM_SUB_MODE_AUTO_*`).
pub mod auto_sub_mode {
    pub const READY: u8 = 1;
    pub const TAKEOFF: u8 = 2;
    pub const LOITER: u8 = 3;
    pub const MISSION: u8 = 4;
    pub const RTL: u8 = 5;
    pub const LAND: u8 = 6;
}

/// The PX4 flight modes this project knows. Names follow PX4's own (`AUTO.LOITER`, ...),
/// which is also what pymavlink and MAVProxy print.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Px4Mode {
    Manual,
    Altctl,
    Posctl,
    AutoReady,
    AutoTakeoff,
    AutoLoiter,
    AutoMission,
    AutoRtl,
    AutoLand,
    Acro,
    Offboard,
    Stabilized,
}

/// Why a mode request or a `custom_mode` could not be turned into a [`Px4Mode`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModeError {
    #[error("unknown PX4 main mode {0}")]
    UnknownMainMode(u8),
    #[error("unknown PX4 sub mode {sub} of main mode {main}")]
    UnknownSubMode { main: u8, sub: u8 },
    #[error("DO_SET_MODE param1 (base mode {0}) lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED")]
    NotCustomMode(u8),
    #[error("DO_SET_MODE param{index} = {value} is not an integer in 0..=255")]
    BadParam { index: u8, value: f32 },
    #[error("unknown PX4 mode name {0:?}")]
    UnknownName(String),
}

impl Px4Mode {
    /// Every mode, in PX4's numbering order.
    pub const ALL: [Px4Mode; 12] = [
        Px4Mode::Manual,
        Px4Mode::Altctl,
        Px4Mode::Posctl,
        Px4Mode::AutoReady,
        Px4Mode::AutoTakeoff,
        Px4Mode::AutoLoiter,
        Px4Mode::AutoMission,
        Px4Mode::AutoRtl,
        Px4Mode::AutoLand,
        Px4Mode::Acro,
        Px4Mode::Offboard,
        Px4Mode::Stabilized,
    ];

    /// PX4 main mode byte.
    pub const fn main_mode(self) -> u8 {
        use Px4Mode::*;
        match self {
            Manual => main_mode::MANUAL,
            Altctl => main_mode::ALTCTL,
            Posctl => main_mode::POSCTL,
            AutoReady | AutoTakeoff | AutoLoiter | AutoMission | AutoRtl | AutoLand => main_mode::AUTO,
            Acro => main_mode::ACRO,
            Offboard => main_mode::OFFBOARD,
            Stabilized => main_mode::STABILIZED,
        }
    }

    /// PX4 sub mode byte: non-zero only for the AUTO modes.
    pub const fn sub_mode(self) -> u8 {
        use Px4Mode::*;
        match self {
            AutoReady => auto_sub_mode::READY,
            AutoTakeoff => auto_sub_mode::TAKEOFF,
            AutoLoiter => auto_sub_mode::LOITER,
            AutoMission => auto_sub_mode::MISSION,
            AutoRtl => auto_sub_mode::RTL,
            AutoLand => auto_sub_mode::LAND,
            Manual | Altctl | Posctl | Acro | Offboard | Stabilized => 0,
        }
    }

    /// `HEARTBEAT.custom_mode`: `main << 16 | sub << 24`.
    pub const fn custom_mode(self) -> u32 {
        (self.main_mode() as u32) << 16 | (self.sub_mode() as u32) << 24
    }

    /// The mode named by a main and sub mode, as PX4's commander reads DO_SET_MODE:
    /// the sub mode matters only for AUTO (PX4 ignores it elsewhere, e.g. POSCTL's
    /// ORBIT/SLOW variants fall back to POSCTL), and AUTO with sub mode 0 means MISSION.
    pub fn from_main_sub(main: u8, sub: u8) -> Result<Self, ModeError> {
        use Px4Mode::*;
        Ok(match main {
            main_mode::MANUAL => Manual,
            main_mode::ALTCTL => Altctl,
            main_mode::POSCTL => Posctl,
            main_mode::AUTO => match sub {
                0 | auto_sub_mode::MISSION => AutoMission,
                auto_sub_mode::READY => AutoReady,
                auto_sub_mode::TAKEOFF => AutoTakeoff,
                auto_sub_mode::LOITER => AutoLoiter,
                auto_sub_mode::RTL => AutoRtl,
                auto_sub_mode::LAND => AutoLand,
                _ => return Err(ModeError::UnknownSubMode { main, sub }),
            },
            main_mode::ACRO => Acro,
            main_mode::OFFBOARD => Offboard,
            main_mode::STABILIZED => Stabilized,
            _ => return Err(ModeError::UnknownMainMode(main)),
        })
    }

    /// Inverse of [`Px4Mode::custom_mode`]; the reserved low 16 bits are ignored, as PX4's
    /// union does.
    pub fn from_custom_mode(custom_mode: u32) -> Result<Self, ModeError> {
        let main = (custom_mode >> 16) as u8;
        let sub = (custom_mode >> 24) as u8;
        Self::from_main_sub(main, sub)
    }

    /// PX4's name for the mode, e.g. `AUTO.LOITER`.
    pub const fn name(self) -> &'static str {
        use Px4Mode::*;
        match self {
            Manual => "MANUAL",
            Altctl => "ALTCTL",
            Posctl => "POSCTL",
            AutoReady => "AUTO.READY",
            AutoTakeoff => "AUTO.TAKEOFF",
            AutoLoiter => "AUTO.LOITER",
            AutoMission => "AUTO.MISSION",
            AutoRtl => "AUTO.RTL",
            AutoLand => "AUTO.LAND",
            Acro => "ACRO",
            Offboard => "OFFBOARD",
            Stabilized => "STABILIZED",
        }
    }
}

impl fmt::Display for Px4Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Px4Mode {
    type Err = ModeError;

    /// Accepts PX4's names, case-insensitively (`offboard`, `AUTO.LAND`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Px4Mode::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| ModeError::UnknownName(s.to_owned()))
    }
}

/// A decoded `MAV_CMD_DO_SET_MODE` (176).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetModeRequest {
    /// param1 as sent: `MAV_MODE_FLAG`s. Only CUSTOM_MODE_ENABLED matters; the standard says
    /// SAFETY_ARMED is to be ignored here (arming is MAV_CMD_COMPONENT_ARM_DISARM).
    pub base_mode: u8,
    pub mode: Px4Mode,
}

/// Decodes DO_SET_MODE's params: p1 flags (must include CUSTOM_MODE_ENABLED), p2 main mode,
/// p3 sub mode. Params are floats on the wire; anything but an exact integer in 0..=255
/// (NaN included) is refused rather than truncated into some other mode.
pub fn decode_do_set_mode(param1: f32, param2: f32, param3: f32) -> Result<SetModeRequest, ModeError> {
    let base_mode = param_u8(1, param1)?;
    if base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED == 0 {
        return Err(ModeError::NotCustomMode(base_mode));
    }
    let main = param_u8(2, param2)?;
    let sub = param_u8(3, param3)?;
    Ok(SetModeRequest { base_mode, mode: Px4Mode::from_main_sub(main, sub)? })
}

fn param_u8(index: u8, value: f32) -> Result<u8, ModeError> {
    if value.is_finite() && value.fract() == 0.0 && (0.0..=255.0).contains(&value) {
        Ok(value as u8)
    } else {
        Err(ModeError::BadParam { index, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_modes_match_px4_numbers() {
        // docs/interop.md item 11, computed by hand from main<<16 | sub<<24.
        assert_eq!(Px4Mode::Posctl.custom_mode(), 196_608);
        assert_eq!(Px4Mode::Offboard.custom_mode(), 393_216);
        assert_eq!(Px4Mode::AutoLoiter.custom_mode(), 50_593_792);
        assert_eq!(Px4Mode::AutoLand.custom_mode(), 100_925_440);
        assert_eq!(Px4Mode::AutoTakeoff.custom_mode(), 33_816_576);
        assert_eq!(Px4Mode::Manual.custom_mode(), 65_536);
        assert_eq!(Px4Mode::Stabilized.custom_mode(), 7 << 16);
        assert_eq!(Px4Mode::AutoRtl.custom_mode(), 4 << 16 | 5 << 24);
    }

    #[test]
    fn every_mode_round_trips() {
        for m in Px4Mode::ALL {
            assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), Ok(m));
            assert_eq!(Px4Mode::from_main_sub(m.main_mode(), m.sub_mode()), Ok(m));
            assert_eq!(m.name().parse::<Px4Mode>(), Ok(m));
            assert_eq!(m.name().to_lowercase().parse::<Px4Mode>(), Ok(m));
        }
    }

    #[test]
    fn decode_follows_px4_commander() {
        assert_eq!(Px4Mode::from_main_sub(4, 0), Ok(Px4Mode::AutoMission));
        assert_eq!(Px4Mode::from_main_sub(3, 2), Ok(Px4Mode::Posctl));
        assert_eq!(Px4Mode::from_main_sub(4, 9), Err(ModeError::UnknownSubMode { main: 4, sub: 9 }));
        assert_eq!(Px4Mode::from_main_sub(0, 0), Err(ModeError::UnknownMainMode(0)));
        assert_eq!(Px4Mode::from_main_sub(8, 0), Err(ModeError::UnknownMainMode(8)));
        // Reserved low bits are not part of the mode.
        assert_eq!(Px4Mode::from_custom_mode(393_216 | 0xABCD), Ok(Px4Mode::Offboard));
        assert!("AUTO.FOLLOW".parse::<Px4Mode>().is_err());
    }

    #[test]
    fn do_set_mode_params() {
        // MAVProxy's `long DO_SET_MODE 1 6 0` and QGC's armed variant (129).
        let r = decode_do_set_mode(1.0, 6.0, 0.0).unwrap();
        assert_eq!(r, SetModeRequest { base_mode: 1, mode: Px4Mode::Offboard });
        assert_eq!(decode_do_set_mode(129.0, 4.0, 3.0).unwrap().mode, Px4Mode::AutoLoiter);
        assert_eq!(decode_do_set_mode(1.0, 4.0, 6.0).unwrap().mode, Px4Mode::AutoLand);
        assert_eq!(decode_do_set_mode(0.0, 6.0, 0.0), Err(ModeError::NotCustomMode(0)));
        assert_eq!(decode_do_set_mode(128.0, 6.0, 0.0), Err(ModeError::NotCustomMode(128)));
        assert!(matches!(decode_do_set_mode(f32::NAN, 6.0, 0.0), Err(ModeError::BadParam { index: 1, .. })));
        assert!(matches!(decode_do_set_mode(1.0, 6.5, 0.0), Err(ModeError::BadParam { index: 2, .. })));
        assert!(matches!(decode_do_set_mode(1.0, 4.0, 256.0), Err(ModeError::BadParam { index: 3, .. })));
        assert!(matches!(decode_do_set_mode(1.0, -6.0, 0.0), Err(ModeError::BadParam { index: 2, .. })));
        assert_eq!(decode_do_set_mode(1.0, 9.0, 0.0), Err(ModeError::UnknownMainMode(9)));
    }
}
