//! The position controller's limits as PX4 parameters: the seven a vehicle's coordination
//! manager reads from its vehicle before planning (PARAM_REQUEST_READ by name), with their
//! PX4 names, units on the wire and defaults. The defaults are
//! [`ControlLimits::default`]'s, so a vehicle that sets none of them and a ground that
//! hears none of them plan and fly the same limits.

use crate::model::ControlLimits;

/// One of the seven limits, by its PX4 parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum LimitParam {
    /// `MPC_XY_VEL_MAX` [m/s]
    XyVelMax,
    /// `MPC_Z_VEL_MAX_UP` [m/s]
    ZVelMaxUp,
    /// `MPC_Z_VEL_MAX_DN` [m/s]
    ZVelMaxDn,
    /// `MPC_ACC_HOR` [m/s²]
    AccHor,
    /// `MPC_ACC_UP_MAX` [m/s²]
    AccUpMax,
    /// `MPC_ACC_DOWN_MAX` [m/s²]
    AccDownMax,
    /// `MPC_TILTMAX_AIR` [deg]
    TiltMaxAir,
}

impl LimitParam {
    /// Every limit, in the order the ground asks for them.
    pub const ALL: [LimitParam; 7] = [
        LimitParam::XyVelMax,
        LimitParam::ZVelMaxUp,
        LimitParam::ZVelMaxDn,
        LimitParam::AccHor,
        LimitParam::AccUpMax,
        LimitParam::AccDownMax,
        LimitParam::TiltMaxAir,
    ];

    /// Its PX4 name.
    pub const fn name(self) -> &'static str {
        match self {
            LimitParam::XyVelMax => "MPC_XY_VEL_MAX",
            LimitParam::ZVelMaxUp => "MPC_Z_VEL_MAX_UP",
            LimitParam::ZVelMaxDn => "MPC_Z_VEL_MAX_DN",
            LimitParam::AccHor => "MPC_ACC_HOR",
            LimitParam::AccUpMax => "MPC_ACC_UP_MAX",
            LimitParam::AccDownMax => "MPC_ACC_DOWN_MAX",
            LimitParam::TiltMaxAir => "MPC_TILTMAX_AIR",
        }
    }

    /// The unit of its value on the wire (and in scenario `params`).
    pub const fn unit(self) -> &'static str {
        match self {
            LimitParam::XyVelMax | LimitParam::ZVelMaxUp | LimitParam::ZVelMaxDn => "m/s",
            LimitParam::AccHor | LimitParam::AccUpMax | LimitParam::AccDownMax => "m/s²",
            LimitParam::TiltMaxAir => "deg",
        }
    }

    /// What it limits, for people ("climb rate").
    pub const fn what(self) -> &'static str {
        match self {
            LimitParam::XyVelMax => "horizontal speed",
            LimitParam::ZVelMaxUp => "climb rate",
            LimitParam::ZVelMaxDn => "descent rate",
            LimitParam::AccHor => "horizontal acceleration",
            LimitParam::AccUpMax => "upward acceleration",
            LimitParam::AccDownMax => "downward acceleration",
            LimitParam::TiltMaxAir => "tilt",
        }
    }

    /// The limit a PX4 name stands for, exactly as PX4 spells it.
    pub fn from_name(name: &str) -> Option<LimitParam> {
        LimitParam::ALL.into_iter().find(|p| p.name() == name)
    }

    /// PX4's accepted range (inclusive), in wire units: a value outside it is not one a
    /// vehicle would report.
    pub const fn range(self) -> (f64, f64) {
        match self {
            LimitParam::XyVelMax => (0.1, 20.0),
            LimitParam::ZVelMaxUp | LimitParam::ZVelMaxDn => (0.1, 10.0),
            LimitParam::AccHor | LimitParam::AccUpMax | LimitParam::AccDownMax => (2.0, 15.0),
            LimitParam::TiltMaxAir => (5.0, 89.0),
        }
    }

    /// Whether `value` (wire units) is finite and within [`Self::range`].
    pub fn accepts(self, value: f64) -> bool {
        let (min, max) = self.range();
        value.is_finite() && value >= min && value <= max
    }

    /// Its value in `limits`, in wire units (degrees for the tilt).
    pub fn value_in(self, limits: &ControlLimits) -> f64 {
        match self {
            LimitParam::XyVelMax => limits.max_speed_xy_mps,
            LimitParam::ZVelMaxUp => limits.max_speed_up_mps,
            LimitParam::ZVelMaxDn => limits.max_speed_down_mps,
            LimitParam::AccHor => limits.max_accel_xy_mps2,
            LimitParam::AccUpMax => limits.max_accel_up_mps2,
            LimitParam::AccDownMax => limits.max_accel_down_mps2,
            LimitParam::TiltMaxAir => limits.max_tilt_rad.to_degrees(),
        }
    }

    /// `limits` with this limit set to `value` (wire units).
    pub fn set_in(self, limits: &mut ControlLimits, value: f64) {
        match self {
            LimitParam::XyVelMax => limits.max_speed_xy_mps = value,
            LimitParam::ZVelMaxUp => limits.max_speed_up_mps = value,
            LimitParam::ZVelMaxDn => limits.max_speed_down_mps = value,
            LimitParam::AccHor => limits.max_accel_xy_mps2 = value,
            LimitParam::AccUpMax => limits.max_accel_up_mps2 = value,
            LimitParam::AccDownMax => limits.max_accel_down_mps2 = value,
            LimitParam::TiltMaxAir => limits.max_tilt_rad = value.to_radians(),
        }
    }

    /// The default, in wire units: [`ControlLimits::default`]'s value.
    pub fn default_value(self) -> f64 {
        self.value_in(&ControlLimits::default())
    }
}

impl std::fmt::Display for LimitParam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_fit_mavlink() {
        for p in LimitParam::ALL {
            assert_eq!(LimitParam::from_name(p.name()), Some(p));
            assert!(p.name().len() <= 16, "{p}");
            assert!(p.accepts(p.default_value()), "{p} default in range");
        }
        assert_eq!(LimitParam::from_name("mpc_acc_hor"), None, "PX4 names are case-sensitive");
        assert!(!LimitParam::AccHor.accepts(f64::NAN) && !LimitParam::AccHor.accepts(1.0));
    }

    #[test]
    fn defaults_are_the_models() {
        // PX4's defaults for the acceleration limits; the speed and tilt limits are the
        // paper controller's (docs/vehicle.md).
        assert_eq!(LimitParam::AccHor.default_value(), 3.0);
        assert_eq!(LimitParam::AccUpMax.default_value(), 4.0);
        assert_eq!(LimitParam::AccDownMax.default_value(), 3.0);
        assert!((LimitParam::TiltMaxAir.default_value() - 40.0).abs() < 1e-12);
        let mut limits = ControlLimits::default();
        for p in LimitParam::ALL {
            p.set_in(&mut limits, p.default_value());
        }
        for p in LimitParam::ALL {
            assert!((p.value_in(&limits) - p.default_value()).abs() < 1e-12, "{p}");
        }
    }
}
