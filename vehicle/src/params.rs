//! The parameter table: PX4 names, MAVLink parameter-protocol semantics (docs/interop.md
//! item 17).
//!
//! Every parameter is data with its type, default, range, unit and description. Those in
//! [`SPECS`] (the [`Param`] enum) are read by the simulation (through [`Settings`] and
//! [`ParamTable::controller_config`], rebuilt whenever a value changes); those in
//! [`STORED_SPECS`] are the ones ground software reads or writes that the simulation has
//! nothing to act on: they are stored, validated and answered like PX4's, not acted on.
//! `param_index` runs through [`SPECS`] first, then [`STORED_SPECS`]. Types are
//! `MAV_PARAM_TYPE_INT32` or `MAV_PARAM_TYPE_REAL32`; on the wire INT32 values travel
//! bytewise (the int32 bits in the float field, `PARAM_ENCODE_BYTEWISE`), REAL32 as is.
//!
//! Where PX4 has a parameter for a behaviour we use its name and meaning; defaults are
//! PX4's except for the tracking-law gains and limits, which are the paper's controller
//! (see [`ControllerConfig::default`]): a test keeps the two in step.
//!
//! Overrides load from a JSON object (`{"MIS_TAKEOFF_ALT": 5.0}`) or from QGroundControl's
//! `.params` text (`sysid compid NAME value type`, tab or space separated, `#` comments);
//! errors name the file, the line and the parameter.

use std::fmt;
use std::path::Path;

use mavlink::dialects::common::MavParamType;
use rendezvous_common::px4::{MAX_VEHICLE_SYSTEM_ID, MIN_VEHICLE_SYSTEM_ID};
use thiserror::Error;

use crate::autopilot::navigator::NavSettings;
use crate::control::ControllerConfig;

/// The longest parameter name MAVLink carries (`param_id` is 16 bytes, NUL-padded).
pub const MAX_NAME_LEN: usize = 16;

/// How a parameter's value is typed on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ParamType {
    /// `MAV_PARAM_TYPE_INT32` (6), encoded bytewise.
    Int32,
    /// `MAV_PARAM_TYPE_REAL32` (9).
    Real32,
}

impl ParamType {
    pub const fn mav_type(self) -> MavParamType {
        match self {
            ParamType::Int32 => MavParamType::MAV_PARAM_TYPE_INT32,
            ParamType::Real32 => MavParamType::MAV_PARAM_TYPE_REAL32,
        }
    }

    /// The `MAV_PARAM_TYPE` number.
    pub const fn raw(self) -> u8 {
        match self {
            ParamType::Int32 => 6,
            ParamType::Real32 => 9,
        }
    }

    pub const fn from_raw(raw: u8) -> Option<Self> {
        match raw {
            6 => Some(ParamType::Int32),
            9 => Some(ParamType::Real32),
            _ => None,
        }
    }
}

/// A parameter value, typed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int32(i32),
    Real32(f32),
}

impl ParamValue {
    pub const fn param_type(self) -> ParamType {
        match self {
            ParamValue::Int32(_) => ParamType::Int32,
            ParamValue::Real32(_) => ParamType::Real32,
        }
    }

    pub fn as_f64(self) -> f64 {
        match self {
            ParamValue::Int32(i) => f64::from(i),
            ParamValue::Real32(f) => f64::from(f),
        }
    }

    /// The `param_value` field of PARAM_VALUE / PARAM_SET: REAL32 as is, INT32 bytewise
    /// (docs/interop.md item 17).
    pub fn to_wire(self) -> f32 {
        match self {
            ParamValue::Int32(i) => f32::from_bits(i as u32),
            ParamValue::Real32(f) => f,
        }
    }

    /// Reads a `param_value` field of type `ty`.
    pub fn from_wire(ty: ParamType, raw: f32) -> Self {
        match ty {
            ParamType::Int32 => ParamValue::Int32(raw.to_bits() as i32),
            ParamType::Real32 => ParamValue::Real32(raw),
        }
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Int32(i) => write!(f, "{i}"),
            ParamValue::Real32(x) => write!(f, "{x}"),
        }
    }
}

/// One parameter's definition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// PX4's name, at most [`MAX_NAME_LEN`] characters.
    pub name: &'static str,
    pub ty: ParamType,
    pub default: f64,
    /// Inclusive range.
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
    /// For enumerations: the only values accepted (empty: any value in range).
    pub allowed: &'static [i32],
    pub description: &'static str,
}

impl ParamSpec {
    /// Checks `value` against type, finiteness, range and the allowed set.
    pub fn validate(&self, value: ParamValue) -> Result<ParamValue, ParamError> {
        let name = self.name.to_owned();
        if value.param_type() != self.ty {
            return Err(ParamError::TypeMismatch { name, expected: self.ty, got: value.param_type() });
        }
        let v = value.as_f64();
        if !v.is_finite() {
            return Err(ParamError::NonFinite { name });
        }
        if v < self.min || v > self.max {
            return Err(ParamError::OutOfRange {
                name,
                value: v,
                min: self.min,
                max: self.max,
                unit: self.unit,
            });
        }
        if let ParamValue::Int32(i) = value
            && !self.allowed.is_empty()
            && !self.allowed.contains(&i)
        {
            return Err(ParamError::NotAllowed { name, value: i, allowed: self.allowed });
        }
        Ok(value)
    }

    /// A number from a file or a test as this parameter's type: integers must be whole.
    pub fn value_from_f64(&self, v: f64) -> Result<ParamValue, ParamError> {
        let value = match self.ty {
            ParamType::Real32 => {
                if !v.is_finite() {
                    return Err(ParamError::NonFinite { name: self.name.to_owned() });
                }
                ParamValue::Real32(v as f32)
            }
            ParamType::Int32 => {
                if !(v.is_finite()
                    && v.fract() == 0.0
                    && v >= f64::from(i32::MIN)
                    && v <= f64::from(i32::MAX))
                {
                    return Err(ParamError::NotInteger { name: self.name.to_owned(), value: v });
                }
                ParamValue::Int32(v as i32)
            }
        };
        self.validate(value)
    }

    pub fn default_value(&self) -> ParamValue {
        match self.ty {
            ParamType::Int32 => ParamValue::Int32(self.default as i32),
            ParamType::Real32 => ParamValue::Real32(self.default as f32),
        }
    }
}

/// Why a value was not accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    #[error("unknown parameter {0:?}")]
    Unknown(String),
    #[error("{name}: type {got:?} sent, the parameter is {expected:?}")]
    TypeMismatch { name: String, expected: ParamType, got: ParamType },
    #[error("{name}: value is not finite")]
    NonFinite { name: String },
    #[error("{name}: {value} is not a 32-bit integer")]
    NotInteger { name: String, value: f64 },
    #[error("{name}: {value} is outside [{min}, {max}] {unit}")]
    OutOfRange { name: String, value: f64, min: f64, max: f64, unit: &'static str },
    #[error("{name}: {value} is not one of {allowed:?}")]
    NotAllowed { name: String, value: i32, allowed: &'static [i32] },
}

/// Why a parameter file could not be applied.
#[derive(Debug, Error)]
pub enum ParamFileError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}: {message}")]
    Syntax { file: String, line: usize, message: String },
    #[error("{file}:{line}: parameter {name}: {source}")]
    Param {
        file: String,
        line: usize,
        name: String,
        #[source]
        source: ParamError,
    },
}

/// One value to apply at start-up, with where it came from (for error messages).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    pub name: String,
    pub value: f64,
    /// `file:line`, or whatever the caller wants errors to name.
    pub origin: String,
}

impl ParamOverride {
    pub fn new(name: &str, value: f64) -> Self {
        ParamOverride { name: name.to_owned(), value, origin: "override".to_owned() }
    }
}

macro_rules! param_table {
    ($( $id:ident: $name:literal, $ty:ident, $default:expr, [$min:expr, $max:expr], $unit:literal,
        [$($allowed:expr),*], $desc:literal; )*) => {
        /// Every parameter, by its PX4 name; the discriminant is its `param_index`.
        #[allow(non_camel_case_types)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Param { $($id),* }

        impl Param {
            /// In `param_index` order.
            pub const ALL: &'static [Param] = &[$(Param::$id),*];

            pub const fn spec(self) -> &'static ParamSpec {
                &SPECS[self as usize]
            }

            pub const fn index(self) -> usize {
                self as usize
            }
        }

        /// Definitions, in `param_index` order.
        pub const SPECS: &[ParamSpec] = &[$(ParamSpec {
            name: $name,
            ty: ParamType::$ty,
            default: $default,
            min: $min,
            max: $max,
            unit: $unit,
            allowed: &[$($allowed),*],
            description: $desc,
        }),*];
    };
}

param_table! {
    BAT_CRIT_THR: "BAT_CRIT_THR", Real32, 0.07, [0.05, 0.25], "norm", [],
        "Critical battery level (fraction of charge): arming refused below it, COM_LOW_BAT_ACT applies";
    BAT_LOW_THR: "BAT_LOW_THR", Real32, 0.15, [0.12, 0.5], "norm", [],
        "Low battery level (fraction of charge): a warning below it";
    COM_DISARM_LAND: "COM_DISARM_LAND", Real32, 2.0, [-1.0, 20.0], "s", [],
        "Auto-disarm this long after landing (<= 0: never)";
    COM_DISARM_PRFLT: "COM_DISARM_PRFLT", Real32, 10.0, [-1.0, 20.0], "s", [],
        "Auto-disarm this long after arming when the vehicle has not taken off (<= 0: never)";
    COM_LOW_BAT_ACT: "COM_LOW_BAT_ACT", Int32, 0.0, [0.0, 3.0], "", [0, 2, 3],
        "Critical battery action: 0 warning only, 2 land, 3 return (AUTO.RTL)";
    COM_OBL_RC_ACT: "COM_OBL_RC_ACT", Int32, 0.0, [0.0, 7.0], "", [0, 3, 4, 5, 7],
        "Offboard loss action: 0 position hold, 3 return (AUTO.RTL), 4 land, 5 hold (AUTO.LOITER), 7 disarm if landed (else land)";
    COM_FAIL_ACT_T: "COM_FAIL_ACT_T", Real32, 0.0, [0.0, 25.0], "s", [],
        "A landing failsafe (offboard loss with COM_OBL_RC_ACT 4 or 7) holds this long first (PX4's default: 5)";
    COM_OF_LOSS_T: "COM_OF_LOSS_T", Real32, 1.0, [0.0, 60.0], "s", [],
        "Offboard setpoints missing this long in OFFBOARD trigger COM_OBL_RC_ACT";
    GF_ACTION: "GF_ACTION", Int32, 2.0, [0.0, 5.0], "", [0, 1, 2, 3, 5],
        "Geofence: 0 off, 1 warn and hold in OFFBOARD, 2 hold (AUTO.LOITER), 3 return (AUTO.RTL), 5 land";
    GF_MAX_HOR_DIST: "GF_MAX_HOR_DIST", Real32, 0.0, [0.0, 10000.0], "m", [],
        "Geofence radius around home (0: no limit)";
    GF_MAX_VER_DIST: "GF_MAX_VER_DIST", Real32, 0.0, [0.0, 10000.0], "m", [],
        "Geofence height above home (0: no limit)";
    MAV_SYS_ID: "MAV_SYS_ID", Int32, 1.0, [MIN_VEHICLE_SYSTEM_ID as f64, MAX_VEHICLE_SYSTEM_ID as f64], "", [],
        "MAVLink system id; a start-up override sets it, a change takes effect at the next start";
    MIS_TAKEOFF_ALT: "MIS_TAKEOFF_ALT", Real32, 2.5, [0.5, 500.0], "m", [],
        "Takeoff altitude above home (NAV_TAKEOFF, AUTO.TAKEOFF)";
    MPC_ACC_DOWN_MAX: "MPC_ACC_DOWN_MAX", Real32, 3.0, [2.0, 15.0], "m/s^2", [],
        "Downward acceleration (gravity excluded) the position controller may command";
    MPC_ACC_HOR: "MPC_ACC_HOR", Real32, 3.0, [2.0, 15.0], "m/s^2", [],
        "Horizontal acceleration the position controller may command";
    MPC_ACC_UP_MAX: "MPC_ACC_UP_MAX", Real32, 4.0, [2.0, 15.0], "m/s^2", [],
        "Upward acceleration (gravity excluded) the position controller may command";
    MPC_LAND_SPEED: "MPC_LAND_SPEED", Real32, 0.7, [0.1, 3.0], "m/s", [],
        "Descent speed in AUTO.LAND";
    MPC_THR_HOVER: "MPC_THR_HOVER", Real32, 0.5, [0.1, 0.8], "norm", [],
        "Normalised thrust that hovers: SET_ATTITUDE_TARGET thrust is this fraction of the weight per unit";
    MPC_TILTMAX_AIR: "MPC_TILTMAX_AIR", Real32, 40.0, [5.0, 89.0], "deg", [],
        "Largest tilt the position controller may command";
    MPC_TKO_SPEED: "MPC_TKO_SPEED", Real32, 1.5, [0.2, 5.0], "m/s", [],
        "Climb speed in AUTO.TAKEOFF";
    MPC_XY_P: "MPC_XY_P", Real32, 2.5, [0.0, 20.0], "1/s", [],
        "Horizontal position gain kp/kd of the tracking law (kp = MPC_XY_P * MPC_XY_VEL_P_ACC)";
    MPC_XY_VEL_MAX: "MPC_XY_VEL_MAX", Real32, 3.0, [0.1, 20.0], "m/s", [],
        "Horizontal speed the tracking law may demand";
    MPC_XY_VEL_P_ACC: "MPC_XY_VEL_P_ACC", Real32, 10.0, [0.1, 50.0], "1/s", [],
        "Horizontal velocity gain kd of the tracking law";
    MPC_Z_P: "MPC_Z_P", Real32, 3.0, [0.0, 20.0], "1/s", [],
        "Vertical position gain kp/kd of the tracking law (kp = MPC_Z_P * MPC_Z_VEL_P_ACC)";
    MPC_Z_VEL_MAX_DN: "MPC_Z_VEL_MAX_DN", Real32, 1.5, [0.1, 10.0], "m/s", [],
        "Descent speed the tracking law may demand";
    MPC_Z_VEL_MAX_UP: "MPC_Z_VEL_MAX_UP", Real32, 2.0, [0.1, 10.0], "m/s", [],
        "Climb speed the tracking law may demand";
    MPC_Z_VEL_P_ACC: "MPC_Z_VEL_P_ACC", Real32, 12.0, [0.1, 50.0], "1/s", [],
        "Vertical velocity gain kd of the tracking law";
    SYS_AUTOSTART: "SYS_AUTOSTART", Int32, 10015.0, [1.0, 9999999.0], "", [],
        "Airframe id (PX4's SITL quadrotor); non-zero tells QGroundControl the airframe is set up";
    MPC_XY_CRUISE: "MPC_XY_CRUISE", Real32, 5.0, [3.0, 20.0], "m/s", [],
        "Horizontal speed of the auto modes (RTL, reposition, mission), at most MPC_XY_VEL_MAX";
    MPC_Z_V_AUTO_UP: "MPC_Z_V_AUTO_UP", Real32, 3.0, [0.5, 8.0], "m/s", [],
        "Climb speed of the auto modes, at most MPC_Z_VEL_MAX_UP";
    MPC_Z_V_AUTO_DN: "MPC_Z_V_AUTO_DN", Real32, 1.5, [0.5, 4.0], "m/s", [],
        "Descent speed of the auto modes, at most MPC_Z_VEL_MAX_DN";
    NAV_ACC_RAD: "NAV_ACC_RAD", Real32, 10.0, [0.05, 200.0], "m", [],
        "Horizontal acceptance radius of a mission waypoint that sets none";
    NAV_MC_ALT_RAD: "NAV_MC_ALT_RAD", Real32, 0.8, [0.05, 200.0], "m", [],
        "Vertical acceptance radius of a mission waypoint";
    RTL_RETURN_ALT: "RTL_RETURN_ALT", Real32, 60.0, [0.0, 1000.0], "m", [],
        "AUTO.RTL climbs to at least this above the return destination before flying there";
    RTL_DESCEND_ALT: "RTL_DESCEND_ALT", Real32, 30.0, [2.0, 500.0], "m", [],
        "AUTO.RTL descends to this above the destination, waits RTL_LAND_DELAY, then lands";
    RTL_LAND_DELAY: "RTL_LAND_DELAY", Real32, 0.0, [-1.0, 300.0], "s", [],
        "AUTO.RTL waits this long at RTL_DESCEND_ALT before landing (-1: loiter there, no landing)";
}

/// Stored-only entries, written like [`param_table!`]'s; `$allowed` is a `&[i32]`.
macro_rules! stored_table {
    ($( $name:literal, $ty:ident, $default:expr, [$min:expr, $max:expr], $unit:literal,
        $allowed:expr, $desc:literal; )*) => {
        /// Stored-only parameters, in `param_index` order after [`SPECS`].
        pub const STORED_SPECS: &[ParamSpec] = &[$(ParamSpec {
            name: $name,
            ty: ParamType::$ty,
            default: $default,
            min: $min,
            max: $max,
            unit: $unit,
            allowed: $allowed,
            description: $desc,
        }),*];
    };
}

/// The whole INT32 range, for PX4 parameters without a `@min`/`@max`.
const I32_RANGE: (f64, f64) = (i32::MIN as f64, i32::MAX as f64);
/// The whole finite REAL32 range, for PX4 parameters without a `@min`/`@max`.
const F32_RANGE: (f64, f64) = (f32::MIN as f64, f32::MAX as f64);
/// An RC channel assignment: 0 unassigned, else channel 1..=18.
const RC_CHANNEL: (f64, f64) = (0.0, 18.0);
/// PX4's `COM_FLTMODE*` values: -1 unassigned, 0 manual, 1 altitude, 2 position, 3 mission,
/// 4 hold, 5 return, 6 acro, 7 offboard, 8 stabilized, 9 position slow, 10 takeoff, 11 land,
/// 12 follow me, 13 precision land.
const FLIGHT_MODES: &[i32] = &[-1, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13];
/// PX4's SITL accelerometer and gyroscope device id (a calibrated simulated sensor).
const SITL_IMU_DEVICE_ID: f64 = 1_310_988.0;
/// PX4's SITL magnetometer 0 device id.
const SITL_MAG_DEVICE_ID: f64 = 197_388.0;
/// PX4's SITL magnetometer 1 device id.
const SITL_MAG1_DEVICE_ID: f64 = 197_644.0;

// ---- Stored, not acted on ---------------------------------------------------------------
// Parameters QGroundControl's PX4 setup pages and ground software read or write, with
// PX4 v1.14/v1.15 names, types, defaults and ranges; where PX4's SITL start-up sets a
// value (sensor ids, cells, RC input mode, logging) the default is that value, as a PX4
// SITL vehicle reports. The vehicle keeps and answers them
// (PARAM_SET checked like any other), and nothing in the simulation reads them.
// `param_index` of the first is `SPECS.len()`.
stored_table! {
    // Airframe and system.
    "SYS_AUTOCONFIG", Int32, 0.0, [0.0, 1.0], "", &[0, 1],
        "Reset parameters to airframe defaults at the next start: 0 keep, 1 reset (a simulated vehicle starts from defaults anyway)";
    "SYS_HITL", Int32, 0.0, [-1.0, 2.0], "", &[-1, 0, 1, 2],
        "HITL/SIH at the next start: -1 external HITL, 0 off, 1 HITL, 2 SIH";
    // Sensors: a non-zero device id is what marks a sensor calibrated.
    "CAL_ACC0_ID", Int32, SITL_IMU_DEVICE_ID, [I32_RANGE.0, I32_RANGE.1], "", &[],
        "Accelerometer 0 calibration device id (PX4's SITL sensor; 0: uncalibrated)";
    "CAL_GYRO0_ID", Int32, SITL_IMU_DEVICE_ID, [I32_RANGE.0, I32_RANGE.1], "", &[],
        "Gyroscope 0 calibration device id (PX4's SITL sensor; 0: uncalibrated)";
    "CAL_MAG0_ID", Int32, SITL_MAG_DEVICE_ID, [I32_RANGE.0, I32_RANGE.1], "", &[],
        "Magnetometer 0 calibration device id (PX4's SITL sensor; 0: uncalibrated)";
    "CAL_MAG1_ID", Int32, SITL_MAG1_DEVICE_ID, [I32_RANGE.0, I32_RANGE.1], "", &[],
        "Magnetometer 1 calibration device id (PX4's SITL sensor; 0: none)";
    "CAL_MAG2_ID", Int32, 0.0, [I32_RANGE.0, I32_RANGE.1], "", &[],
        "Magnetometer 2 calibration device id (0: none, as in PX4's SITL)";
    "CAL_MAG0_ROT", Int32, -1.0, [-1.0, 40.0], "", &[],
        "Magnetometer 0 rotation relative to the airframe (-1: internal, follows SENS_BOARD_ROT)";
    "SYS_HAS_MAG", Int32, 1.0, [0.0, I32_RANGE.1], "", &[],
        "Magnetometers the preflight checks require (0: none, checks skipped)";
    "SENS_BOARD_ROT", Int32, 0.0, [-1.0, 40.0], "", &[],
        "Flight controller rotation relative to the airframe (0: none)";
    "SENS_DPRES_OFF", Real32, 0.001, [F32_RANGE.0, F32_RANGE.1], "Pa", &[],
        "Differential-pressure (airspeed) sensor offset (PX4's SITL value; a quadrotor has no such sensor)";
    // Power.
    "BAT1_N_CELLS", Int32, 4.0, [0.0, 16.0], "", &[],
        "Battery 1 cells in series (0: unknown; 4 as PX4's SITL sets; the simulated battery's come from the model)";
    "BAT1_V_CHARGED", Real32, 4.05, [F32_RANGE.0, F32_RANGE.1], "V", &[],
        "Battery 1 full cell voltage";
    "BAT1_V_EMPTY", Real32, 3.6, [F32_RANGE.0, F32_RANGE.1], "V", &[],
        "Battery 1 empty cell voltage (5C load)";
    "BAT1_R_INTERNAL", Real32, -1.0, [-1.0, 0.2], "Ohm", &[],
        "Battery 1 internal resistance per cell (-1: estimated)";
    "BAT1_CAPACITY", Real32, -1.0, [-1.0, 100_000.0], "mAh", &[],
        "Battery 1 capacity (-1: unknown)";
    "BAT1_SOURCE", Int32, 0.0, [-1.0, 2.0], "", &[-1, 0, 1, 2],
        "Battery 1 measurement source: -1 disabled, 0 power module, 1 external, 2 ESCs";
    "BAT_EMERGEN_THR", Real32, 0.05, [0.03, 0.5], "norm", &[],
        "Emergency battery level (fraction of charge)";
    // Failsafes. The vehicle has no RC input and no ground-station link-loss failsafe.
    "NAV_RCL_ACT", Int32, 2.0, [1.0, 6.0], "", &[1, 2, 3, 5, 6],
        "Manual control (RC) loss action: 1 hold, 2 return, 3 land, 5 terminate, 6 disarm";
    "COM_RC_LOSS_T", Real32, 0.5, [0.0, 35.0], "s", &[],
        "Manual control (RC) loss timeout";
    "COM_RCL_EXCEPT", Int32, 0.0, [0.0, 31.0], "", &[],
        "Modes in which manual control loss is ignored (bits: 0 mission, 1 auto modes, 2 offboard, 3 external, 4 altitude cruise)";
    "NAV_DLL_ACT", Int32, 0.0, [0.0, 6.0], "", &[0, 1, 2, 3, 5, 6],
        "Ground-station link loss action: 0 off, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm";
    "COM_DL_LOSS_T", Int32, 10.0, [5.0, 300.0], "s", &[],
        "Ground-station link loss timeout";
    "COM_RC_IN_MODE", Int32, 1.0, [0.0, 4.0], "", &[0, 1, 2, 3, 4],
        "Manual control source: 0 RC only, 1 joystick only (PX4's SITL value: no RC setup required), 2 both with fallback, 3 first found kept, 4 none";
    "CP_DIST", Real32, -1.0, [-1.0, 15.0], "m", &[],
        "Collision prevention: closest approach to an obstacle (< 0: off)";
    "COM_OBS_AVOID", Int32, 0.0, [0.0, 1.0], "", &[0, 1],
        "Obstacle avoidance by a companion computer (0: off)";
    "SDLOG_MODE", Int32, 1.0, [-1.0, 4.0], "", &[-1, 0, 1, 2, 3, 4],
        "On-board logging: -1 off, 0 armed to disarm, 1 boot to disarm (PX4's SITL value), 2 boot to shutdown, 3 by AUX1, 4 first arm to shutdown";
    // Flight-mode switch and radio mapping.
    "COM_FLTMODE1", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 1 of the mode switch (-1: unassigned)";
    "COM_FLTMODE2", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 2 of the mode switch (-1: unassigned)";
    "COM_FLTMODE3", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 3 of the mode switch (-1: unassigned)";
    "COM_FLTMODE4", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 4 of the mode switch (-1: unassigned)";
    "COM_FLTMODE5", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 5 of the mode switch (-1: unassigned)";
    "COM_FLTMODE6", Int32, -1.0, [-1.0, 13.0], "", FLIGHT_MODES,
        "Mode slot 6 of the mode switch (-1: unassigned)";
    "RC_MAP_FLTMODE", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Mode switch channel (0: unassigned)";
    "RC_MAP_KILL_SW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Kill switch channel (0: unassigned)";
    "RC_MAP_OFFB_SW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Offboard switch channel (0: unassigned)";
    "RC_MAP_RETURN_SW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Return switch channel (0: unassigned)";
    "RC_MAP_LOITER_SW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Loiter switch channel (0: unassigned)";
    "RC_MAP_ARM_SW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Arm switch channel (0: unassigned)";
    "RC_MAP_ROLL", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Roll channel (0: unassigned)";
    "RC_MAP_PITCH", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Pitch channel (0: unassigned)";
    "RC_MAP_YAW", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Yaw channel (0: unassigned)";
    "RC_MAP_THROTTLE", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "Throttle channel (0: unassigned)";
    "RC_CHAN_CNT", Int32, 0.0, [RC_CHANNEL.0, RC_CHANNEL.1], "", &[],
        "RC channels found at the last radio calibration";
    // Land detector.
    "LNDMC_Z_VEL_MAX", Real32, 0.25, [0.0, F32_RANGE.1], "m/s", &[],
        "Vertical speed below which the land detector may declare landed";
    "LNDMC_XY_VEL_MAX", Real32, 1.5, [F32_RANGE.0, F32_RANGE.1], "m/s", &[],
        "Horizontal speed below which the land detector may declare landed";
    "LNDMC_ROT_MAX", Real32, 20.0, [F32_RANGE.0, F32_RANGE.1], "deg/s", &[],
        "Rotation rate below which the land detector may declare landed";
    "LNDMC_ALT_MAX", Real32, -1.0, [-1.0, 10_000.0], "m", &[],
        "Altitude limit the land detector enforces (-1: none)";
    // Missions.
    "MIS_TKO_LAND_REQ", Int32, 0.0, [0.0, 5.0], "", &[0, 1, 2, 3, 4, 5],
        "Whether a mission must contain a takeoff and/or a landing (0: no requirement)";
    "MIS_DIST_1WP", Real32, 10_000.0, [-1.0, 100_000.0], "m", &[],
        "Warn when the first waypoint is farther than this from home (<= 0: never)";
}
// ---- End of stored, not acted on --------------------------------------------------------

/// Every definition in `param_index` order: [`SPECS`], then [`STORED_SPECS`].
pub fn all_specs() -> impl Iterator<Item = &'static ParamSpec> {
    SPECS.iter().chain(STORED_SPECS)
}

/// The definition at `param_index` `index`.
pub fn spec_at(index: usize) -> Option<&'static ParamSpec> {
    match index.checked_sub(SPECS.len()) {
        None => SPECS.get(index),
        Some(i) => STORED_SPECS.get(i),
    }
}

/// The `param_index` of `name` (exact, case-sensitive as PX4).
pub fn index_of(name: &str) -> Option<usize> {
    all_specs().position(|s| s.name == name)
}

/// Offboard-loss action (`COM_OBL_RC_ACT`, docs/interop.md item 16).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffboardLossAction {
    /// 0: POSCTL, holding where the vehicle is.
    PositionHold,
    /// 4: AUTO.LAND.
    Land,
    /// 5: AUTO.LOITER where the vehicle is.
    Hold,
    /// 7: disarm if landed, land otherwise.
    DisarmWhenLanded,
    /// 3: AUTO.RTL.
    Return,
}

impl OffboardLossAction {
    pub fn from_param(v: i32) -> Self {
        match v {
            4 => OffboardLossAction::Land,
            5 => OffboardLossAction::Hold,
            7 => OffboardLossAction::DisarmWhenLanded,
            3 => OffboardLossAction::Return,
            _ => OffboardLossAction::PositionHold,
        }
    }
}

/// Geofence action (`GF_ACTION`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FenceAction {
    /// 0: no fence.
    Off,
    /// 1: refuse outside setpoints and hold in OFFBOARD; warn on a breach.
    Warn,
    /// 2: AUTO.LOITER.
    Hold,
    /// 5: AUTO.LAND.
    Land,
    /// 3: AUTO.RTL.
    Return,
}

impl FenceAction {
    pub fn from_param(v: i32) -> Self {
        match v {
            0 => FenceAction::Off,
            1 => FenceAction::Warn,
            5 => FenceAction::Land,
            3 => FenceAction::Return,
            _ => FenceAction::Hold,
        }
    }
}

/// The autopilot's view of the parameters, typed and in SI units, rebuilt on every change
/// so that the per-tick code never looks names up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// [m] above home.
    pub takeoff_altitude_m: f64,
    /// [m/s]
    pub takeoff_speed_mps: f64,
    /// [m/s]
    pub land_speed_mps: f64,
    /// [s]
    pub offboard_loss_timeout_s: f64,
    pub offboard_loss_action: OffboardLossAction,
    /// How long a landing failsafe holds before it lands. [s]
    pub failsafe_delay_s: f64,
    /// [s] `None`: never.
    pub disarm_after_landing_s: Option<f64>,
    /// [s] `None`: never.
    pub disarm_preflight_s: Option<f64>,
    /// [m] `None`: no limit.
    pub fence_radius_m: Option<f64>,
    /// [m] above home; `None`: no limit.
    pub fence_height_m: Option<f64>,
    pub fence_action: FenceAction,
    /// Fraction of charge.
    pub battery_low: f64,
    /// Fraction of charge.
    pub battery_critical: f64,
    /// COM_LOW_BAT_ACT = 2.
    pub land_on_critical_battery: bool,
    /// COM_LOW_BAT_ACT = 3.
    pub return_on_critical_battery: bool,
    /// The auto modes' speeds, acceptance radii and return settings.
    pub nav: NavSettings,
}

impl Default for Settings {
    fn default() -> Self {
        ParamTable::new().settings()
    }
}

/// The table of values, indexed like [`all_specs`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParamTable {
    values: Vec<ParamValue>,
    /// Counts changes, so readers can rebuild what depends on values only when needed.
    revision: u64,
}

impl Default for ParamTable {
    fn default() -> Self {
        Self::new()
    }
}

impl ParamTable {
    /// Every parameter at its default.
    pub fn new() -> Self {
        ParamTable { values: all_specs().map(ParamSpec::default_value).collect(), revision: 0 }
    }

    /// `param_count`.
    pub fn count(&self) -> usize {
        self.values.len()
    }

    /// Bumped by every accepted change.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The index of `name` (exact, case-sensitive as PX4).
    pub fn index_of(&self, name: &str) -> Option<usize> {
        index_of(name)
    }

    pub fn spec(&self, index: usize) -> Option<&'static ParamSpec> {
        spec_at(index)
    }

    pub fn get(&self, index: usize) -> Option<ParamValue> {
        self.values.get(index).copied()
    }

    pub fn get_by_name(&self, name: &str) -> Option<ParamValue> {
        self.index_of(name).and_then(|i| self.get(i))
    }

    pub fn value(&self, p: Param) -> ParamValue {
        self.values[p.index()]
    }

    /// A REAL32 (or INT32) parameter as f64.
    pub fn f64(&self, p: Param) -> f64 {
        self.value(p).as_f64()
    }

    /// An INT32 parameter (a REAL32 one is truncated).
    pub fn i32(&self, p: Param) -> i32 {
        match self.value(p) {
            ParamValue::Int32(i) => i,
            ParamValue::Real32(f) => f as i32,
        }
    }

    /// Sets parameter `index` after validation; returns the value now held.
    pub fn set(&mut self, index: usize, value: ParamValue) -> Result<ParamValue, ParamError> {
        let spec = self.spec(index).ok_or_else(|| ParamError::Unknown(format!("#{index}")))?;
        let value = spec.validate(value)?;
        if self.values[index] != value {
            self.values[index] = value;
            self.revision += 1;
        }
        Ok(value)
    }

    /// Sets by name from a plain number (files, tests, command lines).
    pub fn set_f64(&mut self, name: &str, value: f64) -> Result<ParamValue, ParamError> {
        let index = self.index_of(name).ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let spec = spec_at(index).ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let value = spec.value_from_f64(value)?;
        self.set(index, value)
    }

    /// A PARAM_SET as received: `raw_type` is the sender's `MAV_PARAM_TYPE`, `raw_value` the
    /// float field (bytewise for INT32). Returns the index set.
    pub fn set_from_wire(&mut self, name: &str, raw_value: f32, raw_type: u8) -> Result<usize, ParamError> {
        let index = self.index_of(name).ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let spec = spec_at(index).ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let Some(ty) = ParamType::from_raw(raw_type) else {
            // Some senders put 0 here; PX4 takes the parameter's own type then.
            if raw_type == 0 {
                self.set(index, ParamValue::from_wire(spec.ty, raw_value))?;
                return Ok(index);
            }
            return Err(ParamError::TypeMismatch {
                name: name.to_owned(),
                expected: spec.ty,
                got: if raw_type == 10 { ParamType::Real32 } else { ParamType::Int32 },
            });
        };
        self.set(index, ParamValue::from_wire(ty, raw_value))?;
        Ok(index)
    }

    /// Applies start-up overrides in order; the first bad one is the error.
    pub fn apply_overrides(&mut self, overrides: &[ParamOverride]) -> Result<(), ParamFileError> {
        for o in overrides {
            self.set_f64(&o.name, o.value).map_err(|source| {
                let (file, line) = split_origin(&o.origin);
                ParamFileError::Param { file, line, name: o.name.clone(), source }
            })?;
        }
        Ok(())
    }

    /// The typed view the autopilot reads.
    pub fn settings(&self) -> Settings {
        let positive = |p: Param| Some(self.f64(p)).filter(|v| *v > 0.0);
        Settings {
            takeoff_altitude_m: self.f64(Param::MIS_TAKEOFF_ALT),
            takeoff_speed_mps: self.f64(Param::MPC_TKO_SPEED),
            land_speed_mps: self.f64(Param::MPC_LAND_SPEED),
            offboard_loss_timeout_s: self.f64(Param::COM_OF_LOSS_T),
            offboard_loss_action: OffboardLossAction::from_param(self.i32(Param::COM_OBL_RC_ACT)),
            failsafe_delay_s: self.f64(Param::COM_FAIL_ACT_T),
            disarm_after_landing_s: positive(Param::COM_DISARM_LAND),
            disarm_preflight_s: positive(Param::COM_DISARM_PRFLT),
            fence_radius_m: positive(Param::GF_MAX_HOR_DIST),
            fence_height_m: positive(Param::GF_MAX_VER_DIST),
            fence_action: FenceAction::from_param(self.i32(Param::GF_ACTION)),
            battery_low: self.f64(Param::BAT_LOW_THR),
            battery_critical: self.f64(Param::BAT_CRIT_THR),
            land_on_critical_battery: self.i32(Param::COM_LOW_BAT_ACT) == 2,
            return_on_critical_battery: self.i32(Param::COM_LOW_BAT_ACT) == 3,
            nav: NavSettings {
                cruise_speed_mps: self.f64(Param::MPC_XY_CRUISE).min(self.f64(Param::MPC_XY_VEL_MAX)),
                climb_speed_mps: self.f64(Param::MPC_Z_V_AUTO_UP).min(self.f64(Param::MPC_Z_VEL_MAX_UP)),
                descent_speed_mps: self.f64(Param::MPC_Z_V_AUTO_DN).min(self.f64(Param::MPC_Z_VEL_MAX_DN)),
                max_speed_xy_mps: self.f64(Param::MPC_XY_VEL_MAX),
                max_climb_mps: self.f64(Param::MPC_Z_VEL_MAX_UP),
                max_descent_mps: self.f64(Param::MPC_Z_VEL_MAX_DN),
                accel_xy_mps2: self.f64(Param::MPC_ACC_HOR),
                accel_up_mps2: self.f64(Param::MPC_ACC_UP_MAX),
                accel_down_mps2: self.f64(Param::MPC_ACC_DOWN_MAX),
                acceptance_radius_m: self.f64(Param::NAV_ACC_RAD),
                altitude_acceptance_m: self.f64(Param::NAV_MC_ALT_RAD),
                rtl_return_altitude_m: self.f64(Param::RTL_RETURN_ALT),
                rtl_descend_altitude_m: self.f64(Param::RTL_DESCEND_ALT),
                rtl_land_delay_s: Some(self.f64(Param::RTL_LAND_DELAY)).filter(|d| *d >= 0.0),
            },
        }
    }

    /// `base` with the tracking-law gains and limits the parameters set:
    /// kd = MPC_*_VEL_P_ACC, kp = MPC_*_P · kd (the PD law written as PX4's P → velocity,
    /// velocity → acceleration cascade), speed, acceleration and tilt limits.
    pub fn controller_config(&self, base: &ControllerConfig) -> ControllerConfig {
        let mut c = *base;
        let kd_xy = self.f64(Param::MPC_XY_VEL_P_ACC);
        let kd_z = self.f64(Param::MPC_Z_VEL_P_ACC);
        c.position.kd_xy_per_s = kd_xy;
        c.position.kp_xy_per_s2 = self.f64(Param::MPC_XY_P) * kd_xy;
        c.position.kd_z_per_s = kd_z;
        c.position.kp_z_per_s2 = self.f64(Param::MPC_Z_P) * kd_z;
        c.limits.max_speed_xy_mps = self.f64(Param::MPC_XY_VEL_MAX);
        c.limits.max_speed_up_mps = self.f64(Param::MPC_Z_VEL_MAX_UP);
        c.limits.max_speed_down_mps = self.f64(Param::MPC_Z_VEL_MAX_DN);
        c.limits.max_accel_xy_mps2 = self.f64(Param::MPC_ACC_HOR);
        c.limits.max_accel_up_mps2 = self.f64(Param::MPC_ACC_UP_MAX);
        c.limits.max_accel_down_mps2 = self.f64(Param::MPC_ACC_DOWN_MAX);
        c.limits.max_tilt_rad = self.f64(Param::MPC_TILTMAX_AIR).to_radians();
        c
    }
}

fn split_origin(origin: &str) -> (String, usize) {
    match origin.rsplit_once(':') {
        Some((file, line)) if line.parse::<usize>().is_ok() => (file.to_owned(), line.parse().unwrap_or(0)),
        _ => (origin.to_owned(), 0),
    }
}

/// Reads overrides from a file: JSON when the text starts with `{`, QGC `.params` otherwise.
pub fn read_overrides_file(path: impl AsRef<Path>) -> Result<Vec<ParamOverride>, ParamFileError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|source| ParamFileError::Io { file: file.clone(), source })?;
    parse_overrides(&text, &file)
}

/// Parses override text; `file` names it in errors. Every name and value is checked
/// against the table, so an error names the exact line.
pub fn parse_overrides(text: &str, file: &str) -> Result<Vec<ParamOverride>, ParamFileError> {
    let overrides =
        if text.trim_start().starts_with('{') { parse_json(text, file)? } else { parse_qgc(text, file)? };
    // Validate each against a scratch table now, so the error carries the line.
    ParamTable::new().apply_overrides(&overrides)?;
    Ok(overrides)
}

fn line_of_key(text: &str, key: &str) -> usize {
    let quoted = format!("\"{key}\"");
    text.lines().position(|l| l.contains(&quoted)).map_or(0, |i| i + 1)
}

fn parse_json(text: &str, file: &str) -> Result<Vec<ParamOverride>, ParamFileError> {
    let map: serde_json::Map<String, serde_json::Value> = serde_json::from_str(text).map_err(|e| {
        ParamFileError::Syntax { file: file.to_owned(), line: e.line(), message: e.to_string() }
    })?;
    let mut out = Vec::with_capacity(map.len());
    for (name, value) in &map {
        let line = line_of_key(text, name);
        let Some(v) = value.as_f64() else {
            return Err(ParamFileError::Syntax {
                file: file.to_owned(),
                line,
                message: format!("parameter {name}: value must be a number, got {value}"),
            });
        };
        out.push(ParamOverride { name: name.clone(), value: v, origin: format!("{file}:{line}") });
    }
    // serde_json's map is sorted by name; apply in file order so later lines win.
    out.sort_by_key(|o| split_origin(&o.origin).1);
    Ok(out)
}

fn parse_qgc(text: &str, file: &str) -> Result<Vec<ParamOverride>, ParamFileError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let syntax = |message: String| ParamFileError::Syntax { file: file.to_owned(), line, message };
        let fields: Vec<&str> = l.split_whitespace().collect();
        let [sys, comp, name, value, ty] = fields[..] else {
            return Err(syntax(format!(
                "expected `sysid compid NAME value type`, got {} fields",
                fields.len()
            )));
        };
        sys.parse::<u8>().map_err(|_| syntax(format!("system id {sys:?} is not a number in 0..=255")))?;
        let comp: u8 =
            comp.parse().map_err(|_| syntax(format!("component id {comp:?} is not a number in 0..=255")))?;
        // A file saved from a whole system lists other components' parameters too.
        if comp != 1 {
            continue;
        }
        let v: f64 = value
            .parse()
            .map_err(|_| syntax(format!("parameter {name}: value {value:?} is not a number")))?;
        let ty: u8 =
            ty.parse().map_err(|_| syntax(format!("parameter {name}: type {ty:?} is not a number")))?;
        let param_err =
            |source| ParamFileError::Param { file: file.to_owned(), line, name: name.to_owned(), source };
        let Some(spec) = index_of(name).and_then(spec_at) else {
            return Err(param_err(ParamError::Unknown(name.to_owned())));
        };
        let file_ty = ParamType::from_raw(ty);
        if file_ty != Some(spec.ty) {
            return Err(param_err(ParamError::TypeMismatch {
                name: name.to_owned(),
                expected: spec.ty,
                got: file_ty.unwrap_or(if ty == 10 { ParamType::Real32 } else { ParamType::Int32 }),
            }));
        }
        out.push(ParamOverride { name: name.to_owned(), value: v, origin: format!("{file}:{line}") });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_well_formed() {
        assert_eq!(SPECS.len(), Param::ALL.len());
        for (i, (spec, p)) in SPECS.iter().zip(Param::ALL).enumerate() {
            assert_eq!(p.index(), i);
            assert_eq!(format!("{p:?}"), spec.name, "enum and name agree");
            assert!(!spec.name.is_empty() && spec.name.len() <= MAX_NAME_LEN, "{}", spec.name);
            assert!(spec.name.bytes().all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_'));
            assert!(spec.min <= spec.default && spec.default <= spec.max, "{} default in range", spec.name);
            assert!(spec.validate(spec.default_value()).is_ok(), "{} default valid", spec.name);
            assert!(!spec.description.is_empty());
            if spec.ty == ParamType::Int32 {
                assert_eq!(spec.default.fract(), 0.0);
            } else {
                assert!(spec.allowed.is_empty());
            }
        }
        let mut names: Vec<_> = all_specs().map(|s| s.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), SPECS.len() + STORED_SPECS.len(), "names are unique");
        assert_eq!(ParamTable::new().count(), SPECS.len() + STORED_SPECS.len());
        // docs/interop.md item 17 names these.
        for required in ["MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "SYS_AUTOSTART"]
        {
            assert!(ParamTable::new().index_of(required).is_some(), "{required}");
        }
        assert_ne!(ParamTable::new().i32(Param::SYS_AUTOSTART), 0);
        assert_eq!(ParamTable::new().f64(Param::MIS_TAKEOFF_ALT), 2.5);
        assert_eq!(ParamTable::new().f64(Param::COM_OF_LOSS_T), 1.0);
    }

    #[test]
    fn stored_parameters_are_well_formed_and_follow_the_acted_on_ones() {
        for (i, spec) in STORED_SPECS.iter().enumerate() {
            let index = SPECS.len() + i;
            assert_eq!(spec_at(index), Some(spec), "{}", spec.name);
            assert_eq!(index_of(spec.name), Some(index), "{}", spec.name);
            assert!(!spec.name.is_empty() && spec.name.len() <= MAX_NAME_LEN, "{}", spec.name);
            assert!(spec.name.bytes().all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_'));
            assert!(spec.min <= spec.default && spec.default <= spec.max, "{} default in range", spec.name);
            assert!(spec.validate(spec.default_value()).is_ok(), "{} default valid", spec.name);
            assert!(!spec.description.is_empty(), "{}", spec.name);
            match spec.ty {
                ParamType::Int32 => {
                    assert_eq!(spec.default.fract(), 0.0, "{}", spec.name);
                    assert!(spec.min >= f64::from(i32::MIN) && spec.max <= f64::from(i32::MAX));
                    for &a in spec.allowed {
                        assert!(
                            f64::from(a) >= spec.min && f64::from(a) <= spec.max,
                            "{} allows {a}",
                            spec.name
                        );
                    }
                }
                ParamType::Real32 => assert!(spec.allowed.is_empty(), "{}", spec.name),
            }
            // The default goes out and comes back through the wire encoding unchanged.
            let mut t = ParamTable::new();
            let wire = spec.default_value().to_wire();
            assert_eq!(t.set_from_wire(spec.name, wire, spec.ty.raw()), Ok(index), "{}", spec.name);
            assert_eq!(t.get(index), Some(spec.default_value()), "{}", spec.name);
        }
        assert_eq!(spec_at(SPECS.len() + STORED_SPECS.len()), None);
    }

    #[test]
    fn the_values_px4_documents_are_the_stored_defaults() {
        // PX4 v1.14/v1.15 parameter metadata (commander, navigator, battery, land detector,
        // rc, sensors), written out here by hand.
        let t = ParamTable::new();
        let int = |name: &str| match t.get_by_name(name) {
            Some(ParamValue::Int32(i)) => i,
            other => panic!("{name}: {other:?}"),
        };
        let float = |name: &str| match t.get_by_name(name) {
            Some(ParamValue::Real32(f)) => f,
            other => panic!("{name}: {other:?}"),
        };
        assert_eq!(int("NAV_RCL_ACT"), 2, "return");
        assert_eq!(int("NAV_DLL_ACT"), 0, "disabled");
        assert_eq!(int("COM_DL_LOSS_T"), 10);
        assert_eq!(float("COM_RC_LOSS_T"), 0.5);
        // PX4's SITL start-up values rather than the metadata defaults (3, 0, 0).
        assert_eq!(int("COM_RC_IN_MODE"), 1, "joystick only: QGC needs no radio setup");
        assert_eq!(int("BAT1_N_CELLS"), 4);
        assert_eq!(int("SDLOG_MODE"), 1);
        assert_eq!(float("CP_DIST"), -1.0, "collision prevention off");
        assert_eq!(float("BAT_EMERGEN_THR"), 0.05);
        assert_eq!(float("BAT1_V_CHARGED"), 4.05);
        assert_eq!(float("BAT1_V_EMPTY"), 3.6);
        assert_eq!(float("LNDMC_Z_VEL_MAX"), 0.25);
        assert_eq!(float("MIS_DIST_1WP"), 10_000.0);
        for slot in 1..=6 {
            assert_eq!(int(&format!("COM_FLTMODE{slot}")), -1, "slot {slot} unassigned");
        }
        // Sensors start calibrated, as in PX4's SITL.
        for id in ["CAL_ACC0_ID", "CAL_GYRO0_ID", "CAL_MAG0_ID", "CAL_MAG1_ID"] {
            assert_ne!(int(id), 0, "{id}");
        }
        assert_eq!(int("CAL_MAG2_ID"), 0, "no third magnetometer");
        // PARAM_SET outside the documented values is refused like any other.
        let mut t = ParamTable::new();
        assert!(matches!(t.set_f64("NAV_RCL_ACT", 0.0), Err(ParamError::OutOfRange { .. })));
        assert!(matches!(t.set_f64("NAV_RCL_ACT", 4.0), Err(ParamError::NotAllowed { .. })));
        assert!(matches!(t.set_f64("COM_DL_LOSS_T", 4.0), Err(ParamError::OutOfRange { .. })));
        assert!(matches!(t.set_f64("COM_FLTMODE1", 14.0), Err(ParamError::OutOfRange { .. })));
        assert!(matches!(t.set_f64("RC_MAP_ROLL", 19.0), Err(ParamError::OutOfRange { .. })));
        assert!(matches!(t.set_from_wire("COM_RC_LOSS_T", 1.0, 6), Err(ParamError::TypeMismatch { .. })));
        assert_eq!(t.set_f64("COM_FLTMODE1", 7.0), Ok(ParamValue::Int32(7)));
        assert_eq!(t.set_f64("BAT1_CAPACITY", 5000.0), Ok(ParamValue::Real32(5000.0)));
        // Stored values change nothing the autopilot reads.
        assert_eq!(t.settings(), ParamTable::new().settings());
    }

    /// What QGroundControl's PX4 plugin reads, by where it reads it, with the type PX4 gives
    /// (true: INT32). A name here that the table lacks would leave a setup page without its
    /// fact.
    const QGC_PX4_REQUIRED: &[(&str, &[(&str, bool)])] = &[
        // AutoPilotPlugins/PX4/AirframeComponent*: the airframe, and the reset request.
        ("AirframeComponent", &[("SYS_AUTOSTART", true), ("SYS_AUTOCONFIG", true)]),
        // AutoPilotPlugins/PX4/SensorsComponent* and SensorsSetup.qml: calibration ids
        // (non-zero: calibrated), magnetometer presence, rotations, airspeed offset.
        (
            "SensorsComponent",
            &[
                ("CAL_ACC0_ID", true),
                ("CAL_GYRO0_ID", true),
                ("CAL_MAG0_ID", true),
                ("CAL_MAG1_ID", true),
                ("CAL_MAG2_ID", true),
                ("CAL_MAG0_ROT", true),
                ("SYS_HAS_MAG", true),
                ("SENS_BOARD_ROT", true),
                ("SENS_DPRES_OFF", false),
            ],
        ),
        // AutoPilotPlugins/PX4/PowerComponent* (setup complete: BAT1_SOURCE -1, or
        // BAT1_V_CHARGED, BAT1_V_EMPTY and BAT1_N_CELLS non-zero) and BatteryParams.qml.
        (
            "PowerComponent",
            &[
                ("BAT1_N_CELLS", true),
                ("BAT1_V_CHARGED", false),
                ("BAT1_V_EMPTY", false),
                ("BAT1_R_INTERNAL", false),
                ("BAT1_CAPACITY", false),
                ("BAT1_SOURCE", true),
            ],
        ),
        // AutoPilotPlugins/PX4/SafetyComponent*: battery, object detection, RC loss, data-link
        // loss, geofence, land mode, logging, HITL.
        (
            "SafetyComponent",
            &[
                ("BAT_LOW_THR", false),
                ("BAT_CRIT_THR", false),
                ("BAT_EMERGEN_THR", false),
                ("COM_LOW_BAT_ACT", true),
                ("NAV_RCL_ACT", true),
                ("COM_RC_LOSS_T", false),
                ("COM_RCL_EXCEPT", true),
                ("NAV_DLL_ACT", true),
                ("COM_DL_LOSS_T", true),
                ("GF_ACTION", true),
                ("GF_MAX_HOR_DIST", false),
                ("GF_MAX_VER_DIST", false),
                ("RTL_RETURN_ALT", false),
                ("RTL_DESCEND_ALT", false),
                ("RTL_LAND_DELAY", false),
                ("COM_DISARM_LAND", false),
                ("MPC_LAND_SPEED", false),
                ("CP_DIST", false),
                ("COM_OBS_AVOID", true),
                ("SDLOG_MODE", true),
                ("SYS_HITL", true),
            ],
        ),
        // AutoPilotPlugins/PX4/FlightModesComponent* (setup complete: COM_RC_IN_MODE 1 or
        // RC_MAP_FLTMODE set) and the simple flight-mode page.
        (
            "FlightModesComponent",
            &[
                ("RC_MAP_FLTMODE", true),
                ("COM_FLTMODE1", true),
                ("COM_FLTMODE2", true),
                ("COM_FLTMODE3", true),
                ("COM_FLTMODE4", true),
                ("COM_FLTMODE5", true),
                ("COM_FLTMODE6", true),
                ("RC_MAP_KILL_SW", true),
                ("RC_MAP_OFFB_SW", true),
                ("RC_MAP_RETURN_SW", true),
                ("RC_MAP_LOITER_SW", true),
                ("RC_MAP_ARM_SW", true),
            ],
        ),
        // AutoPilotPlugins/PX4 radio setup (setup complete: the four stick channels mapped,
        // unless COM_RC_IN_MODE is 1) and the channel count.
        (
            "RadioComponent",
            &[
                ("RC_MAP_ROLL", true),
                ("RC_MAP_PITCH", true),
                ("RC_MAP_YAW", true),
                ("RC_MAP_THROTTLE", true),
                ("RC_CHAN_CNT", true),
                ("COM_RC_IN_MODE", true),
            ],
        ),
        // FirmwarePlugin/PX4/PX4FirmwarePlugin.cc: takeoff altitude and the multicopter speed
        // limit of guided actions.
        ("PX4FirmwarePlugin", &[("MIS_TAKEOFF_ALT", false), ("MPC_XY_VEL_MAX", false)]),
    ];

    #[test]
    fn everything_qgroundcontrols_px4_plugin_reads_is_there_with_px4s_type() {
        let t = ParamTable::new();
        let mut checked = 0;
        for (page, names) in QGC_PX4_REQUIRED {
            for &(name, int32) in *names {
                let index = t.index_of(name).unwrap_or_else(|| panic!("{page}: {name} missing"));
                let want = if int32 { ParamType::Int32 } else { ParamType::Real32 };
                assert_eq!(t.spec(index).unwrap().ty, want, "{page}: {name}");
                assert_eq!(t.get(index).map(ParamValue::param_type), Some(want), "{page}: {name}");
                checked += 1;
            }
        }
        assert!(checked >= 50, "{checked}");
    }

    #[test]
    fn defaults_are_the_controllers_own() {
        // The parameters must not change the flight of a vehicle that sets none of them.
        let base = ControllerConfig::default();
        let mapped = ParamTable::new().controller_config(&base);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
        let (p, q) = (&mapped.position, &base.position);
        assert!(close(p.kp_xy_per_s2, q.kp_xy_per_s2) && close(p.kd_xy_per_s, q.kd_xy_per_s));
        assert!(close(p.kp_z_per_s2, q.kp_z_per_s2) && close(p.kd_z_per_s, q.kd_z_per_s));
        let (l, m) = (&mapped.limits, &base.limits);
        assert!(close(l.max_speed_xy_mps, m.max_speed_xy_mps));
        assert!(close(l.max_speed_up_mps, m.max_speed_up_mps));
        assert!(close(l.max_speed_down_mps, m.max_speed_down_mps));
        assert!(close(l.max_accel_xy_mps2, m.max_accel_xy_mps2));
        assert!(close(l.max_accel_up_mps2, m.max_accel_up_mps2));
        assert!(close(l.max_accel_down_mps2, m.max_accel_down_mps2));
        assert!(close(l.max_tilt_rad, m.max_tilt_rad));
        assert!(mapped.validate().is_ok());
    }

    #[test]
    fn the_limits_the_ground_reads_are_in_the_table_with_the_same_defaults_and_ranges() {
        use rendezvous_common::limits::LimitParam;
        let table = ParamTable::new();
        let config = table.controller_config(&ControllerConfig::default());
        for p in LimitParam::ALL {
            let index = table.index_of(p.name()).unwrap_or_else(|| panic!("{p} missing"));
            let spec = table.spec(index).unwrap();
            assert_eq!((spec.min, spec.max), p.range(), "{p}");
            assert!((spec.default - p.default_value()).abs() < 1e-9, "{p}");
            // And the controller applies what the table holds.
            assert!((p.value_in(&config.limits) - p.default_value()).abs() < 1e-6, "{p}");
        }
    }

    #[test]
    fn any_accepted_value_gives_a_valid_controller() {
        let mut t = ParamTable::new();
        for p in [
            Param::MPC_XY_P,
            Param::MPC_Z_P,
            Param::MPC_XY_VEL_P_ACC,
            Param::MPC_Z_VEL_P_ACC,
            Param::MPC_XY_VEL_MAX,
            Param::MPC_Z_VEL_MAX_UP,
            Param::MPC_Z_VEL_MAX_DN,
            Param::MPC_ACC_HOR,
            Param::MPC_ACC_UP_MAX,
            Param::MPC_ACC_DOWN_MAX,
            Param::MPC_TILTMAX_AIR,
        ] {
            for v in [p.spec().min, p.spec().max] {
                t.set_f64(p.spec().name, v).unwrap();
                let c = t.controller_config(&ControllerConfig::default());
                assert!(c.validate().is_ok(), "{} = {v}", p.spec().name);
            }
        }
    }

    #[test]
    fn int32_travels_bytewise() {
        // docs/interop.md item 17: int32 bits in the float field. 10015 = 0x271F.
        let wire = ParamValue::Int32(10015).to_wire();
        assert_eq!(wire.to_bits(), 0x0000_271F);
        assert_eq!(ParamValue::from_wire(ParamType::Int32, wire), ParamValue::Int32(10015));
        let neg = ParamValue::Int32(-1).to_wire();
        assert_eq!(neg.to_bits(), 0xFFFF_FFFF);
        assert_eq!(ParamValue::from_wire(ParamType::Int32, neg), ParamValue::Int32(-1));
        assert_eq!(ParamValue::Real32(2.5).to_wire(), 2.5);
        let mut t = ParamTable::new();
        let i = t.set_from_wire("COM_OBL_RC_ACT", f32::from_bits(4), 6).unwrap();
        assert_eq!(t.get(i), Some(ParamValue::Int32(4)));
        // The same number sent as a C cast (4.0) is a different bit pattern: 0x40800000.
        assert!(t.set_from_wire("COM_OBL_RC_ACT", 4.0, 6).is_err());
    }

    #[test]
    fn sets_are_validated() {
        let mut t = ParamTable::new();
        let r0 = t.revision();
        assert_eq!(t.set_f64("MIS_TAKEOFF_ALT", 5.0), Ok(ParamValue::Real32(5.0)));
        assert_eq!(t.revision(), r0 + 1);
        assert!(matches!(t.set_f64("MIS_TAKEOFF_ALT", 1e6), Err(ParamError::OutOfRange { .. })));
        assert!(matches!(t.set_f64("MIS_TAKEOFF_ALT", f64::NAN), Err(ParamError::NonFinite { .. })));
        assert!(matches!(t.set_f64("COM_OBL_RC_ACT", 2.0), Err(ParamError::NotAllowed { .. })));
        assert!(matches!(t.set_f64("COM_OBL_RC_ACT", 4.5), Err(ParamError::NotInteger { .. })));
        assert!(matches!(t.set_f64("NOPE", 1.0), Err(ParamError::Unknown(_))));
        assert!(matches!(
            t.set_from_wire("MIS_TAKEOFF_ALT", 3.0, 6),
            Err(ParamError::TypeMismatch { expected: ParamType::Real32, got: ParamType::Int32, .. })
        ));
        assert!(t.set_from_wire("MIS_TAKEOFF_ALT", f32::INFINITY, 9).is_err());
        assert_eq!(t.f64(Param::MIS_TAKEOFF_ALT), 5.0, "failed sets change nothing");
        assert_eq!(t.revision(), r0 + 1);
        // Setting the same value again is not a change.
        t.set_f64("MIS_TAKEOFF_ALT", 5.0).unwrap();
        assert_eq!(t.revision(), r0 + 1);
    }

    #[test]
    fn settings_follow_values() {
        let mut t = ParamTable::new();
        let s = t.settings();
        assert_eq!(s.offboard_loss_action, OffboardLossAction::PositionHold);
        assert_eq!((s.fence_radius_m, s.fence_height_m), (None, None));
        assert_eq!(s.disarm_after_landing_s, Some(2.0));
        t.set_f64("COM_OBL_RC_ACT", 7.0).unwrap();
        t.set_f64("GF_MAX_HOR_DIST", 30.0).unwrap();
        t.set_f64("COM_DISARM_LAND", -1.0).unwrap();
        t.set_f64("COM_LOW_BAT_ACT", 2.0).unwrap();
        let s = t.settings();
        assert_eq!(s.offboard_loss_action, OffboardLossAction::DisarmWhenLanded);
        assert_eq!(s.fence_radius_m, Some(30.0));
        assert_eq!(s.disarm_after_landing_s, None);
        assert!(s.land_on_critical_battery);
    }

    #[test]
    fn json_overrides() {
        let text = "{\n  \"MIS_TAKEOFF_ALT\": 4.0,\n  \"COM_OBL_RC_ACT\": 4\n}\n";
        let o = parse_overrides(text, "p.json").unwrap();
        assert_eq!(o.len(), 2);
        let mut t = ParamTable::new();
        t.apply_overrides(&o).unwrap();
        assert_eq!(t.f64(Param::MIS_TAKEOFF_ALT), 4.0);
        assert_eq!(t.i32(Param::COM_OBL_RC_ACT), 4);

        let bad = "{\n  \"MIS_TAKEOFF_ALT\": 4.0,\n  \"COM_OBL_RC_ACT\": 2\n}\n";
        let e = parse_overrides(bad, "p.json").unwrap_err().to_string();
        assert!(e.starts_with("p.json:3: parameter COM_OBL_RC_ACT:"), "{e}");
        let unknown = "{\"MIS_TAKEOF_ALT\": 4.0}";
        let e = parse_overrides(unknown, "p.json").unwrap_err().to_string();
        assert!(e.contains("p.json:1") && e.contains("MIS_TAKEOF_ALT"), "{e}");
        let e = parse_overrides("{\"MIS_TAKEOFF_ALT\": \"high\"}", "p.json").unwrap_err().to_string();
        assert!(e.contains("must be a number"), "{e}");
        let e = parse_overrides("{\n\"MIS_TAKEOFF_ALT\": ,}", "p.json").unwrap_err().to_string();
        assert!(e.starts_with("p.json:2:"), "{e}");
    }

    #[test]
    fn qgc_overrides() {
        let text = "# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n\
                    1\t1\tMIS_TAKEOFF_ALT\t6.000000000000000000\t9\n\
                    1\t1\tCOM_OBL_RC_ACT\t5\t6\n\
                    1\t100\tCAM_SOMETHING\t1\t6\n";
        let o = parse_overrides(text, "v.params").unwrap();
        assert_eq!(o.len(), 2);
        let mut t = ParamTable::new();
        t.apply_overrides(&o).unwrap();
        assert_eq!(t.f64(Param::MIS_TAKEOFF_ALT), 6.0);
        assert_eq!(t.i32(Param::COM_OBL_RC_ACT), 5);

        let cases = [
            ("1\t1\tMIS_TAKEOFF_ALT\t6\n", "v.params:1: expected"),
            ("\n1 1 MIS_TAKEOFF_ALT 6 6\n", "v.params:2: parameter MIS_TAKEOFF_ALT:"),
            ("1 1 BOGUS 6 9\n", "v.params:1: parameter BOGUS: unknown"),
            ("1 1 MIS_TAKEOFF_ALT x 9\n", "v.params:1: parameter MIS_TAKEOFF_ALT: value"),
            ("1 1 MIS_TAKEOFF_ALT 9000 9\n", "v.params:1: parameter MIS_TAKEOFF_ALT:"),
            ("1 1 COM_OBL_RC_ACT 1.5 6\n", "v.params:1: parameter COM_OBL_RC_ACT:"),
        ];
        for (text, want) in cases {
            let e = parse_overrides(text, "v.params").unwrap_err().to_string();
            assert!(e.starts_with(want), "{text:?}: {e}");
        }
    }

    #[test]
    fn files_are_read_from_disk() {
        let dir = std::env::temp_dir().join(format!("rendezvous-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.json");
        std::fs::write(&path, "{\"MPC_LAND_SPEED\": 0.5}").unwrap();
        let o = read_overrides_file(&path).unwrap();
        assert_eq!(o[0].name, "MPC_LAND_SPEED");
        let e = read_overrides_file(dir.join("missing.json")).unwrap_err().to_string();
        assert!(e.contains("missing.json: cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
