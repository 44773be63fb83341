//! A vehicle's controller limits as the planner uses them: the seven PX4 parameters of
//! [`LimitParam`], each with where its value came from (the vehicle itself, the scenario's
//! `params`, or the model's default).
//!
//! The planner plans to [`PLANNING_FRACTION`] of the vehicle's speed and acceleration
//! limits, not to the limits themselves: the vehicle's tracking law adds feedback to the
//! plan's feedforward (a_cmd = a_ff + k_p·e_p + k_d·e_v, and v_dem = v_ff + (k_p/k_d)·e_p),
//! so a plan at the limit leaves the feedback nothing, and every small tracking error would
//! be clipped instead of corrected. The tilt limit is planned in full, as before: the
//! thrust limit already keeps a margin for attitude control.

use crate::scenario::VehicleSpec;
use rendezvous_common::limits::LimitParam;
use rendezvous_common::model::ControlLimits;
use serde::Serialize;

/// The fraction of a vehicle's speed and acceleration limits the planner may use; the rest
/// is left to the tracking law's feedback.
pub const PLANNING_FRACTION: f64 = 0.9;

/// Where a limit's value came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitSource {
    /// The vehicle answered PARAM_REQUEST_READ with it.
    Vehicle,
    /// The scenario's `params` for the vehicle (planning offline).
    ScenarioParams,
    /// [`ControlLimits::default`]: nothing else said otherwise.
    ModelDefault,
}

impl LimitSource {
    pub fn label(self) -> &'static str {
        match self {
            LimitSource::Vehicle => "vehicle",
            LimitSource::ScenarioParams => "scenario params",
            LimitSource::ModelDefault => "model default",
        }
    }
}

/// One limit's value (in PX4's unit: m/s, m/s², deg) and its source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitValue {
    pub param: LimitParam,
    pub value: f64,
    pub source: LimitSource,
}

/// The seven limits of one vehicle, in [`LimitParam::ALL`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleLimits {
    values: [LimitValue; 7],
}

impl Default for VehicleLimits {
    fn default() -> Self {
        Self::model_defaults()
    }
}

impl VehicleLimits {
    /// Every limit at the model's default.
    pub fn model_defaults() -> Self {
        VehicleLimits {
            values: LimitParam::ALL.map(|param| LimitValue {
                param,
                value: param.default_value(),
                source: LimitSource::ModelDefault,
            }),
        }
    }

    /// What planning offline assumes: the scenario's `params` for the vehicle where they
    /// name a limit with a value PX4 accepts, the model's defaults for the rest.
    pub fn from_scenario(vehicle: &VehicleSpec) -> Self {
        let mut limits = Self::model_defaults();
        for (name, value) in &vehicle.params {
            if let Some(param) = LimitParam::from_name(name)
                && param.accepts(*value)
            {
                limits.set(param, *value, LimitSource::ScenarioParams);
            }
        }
        limits
    }

    /// What a vehicle reported (`reported[i]` for `LimitParam::ALL[i]`), the model's
    /// defaults for what it did not (or for values PX4 would not accept).
    pub fn from_reported(reported: &[Option<f64>; 7]) -> Self {
        let mut limits = Self::model_defaults();
        for (param, value) in LimitParam::ALL.into_iter().zip(reported) {
            if let Some(value) = value.filter(|v| param.accepts(*v)) {
                limits.set(param, value, LimitSource::Vehicle);
            }
        }
        limits
    }

    pub fn set(&mut self, param: LimitParam, value: f64, source: LimitSource) {
        self.values[index(param)] = LimitValue { param, value, source };
    }

    pub fn get(&self, param: LimitParam) -> LimitValue {
        self.values[index(param)]
    }

    /// All seven, in [`LimitParam::ALL`] order.
    pub fn values(&self) -> &[LimitValue; 7] {
        &self.values
    }

    /// The controller limits these stand for: the model's defaults with the seven set.
    pub fn control_limits(&self) -> ControlLimits {
        let mut limits = ControlLimits::default();
        // The defaults as they are: a degree converted back and forth may differ in the last bit.
        for v in self.values.iter().filter(|v| v.source != LimitSource::ModelDefault) {
            v.param.set_in(&mut limits, v.value);
        }
        limits
    }

    /// [m/s], [m/s²] or [rad]: the value the planner plans to, [`PLANNING_FRACTION`] of the
    /// limit for the speeds and accelerations, the whole tilt limit.
    pub fn planned(&self, param: LimitParam) -> f64 {
        let value = self.get(param).value;
        match param {
            LimitParam::TiltMaxAir => value.to_radians(),
            _ => PLANNING_FRACTION * value,
        }
    }
}

fn index(param: LimitParam) -> usize {
    LimitParam::ALL.iter().position(|p| *p == param).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn scenario_params_override_the_defaults_and_vehicle_reports_override_both() {
        let mut scenario = Scenario::paper();
        let vehicle = &mut scenario.vehicles[0];
        vehicle.params.insert("MPC_Z_VEL_MAX_UP".into(), 0.25);
        // Not a limit, and a limit out of PX4's range: neither changes the limits.
        vehicle.params.insert("MIS_TAKEOFF_ALT".into(), 4.0);
        vehicle.params.insert("MPC_ACC_HOR".into(), 100.0);
        let offline = VehicleLimits::from_scenario(vehicle);
        let climb = offline.get(LimitParam::ZVelMaxUp);
        assert_eq!((climb.value, climb.source), (0.25, LimitSource::ScenarioParams));
        let acc = offline.get(LimitParam::AccHor);
        assert_eq!((acc.value, acc.source), (3.0, LimitSource::ModelDefault));
        assert!((offline.planned(LimitParam::ZVelMaxUp) - 0.9 * 0.25).abs() < 1e-15);
        assert!((offline.planned(LimitParam::TiltMaxAir) - 40f64.to_radians()).abs() < 1e-12);

        let mut reported = [None; 7];
        reported[1] = Some(0.5);
        reported[3] = Some(f64::NAN);
        let learned = VehicleLimits::from_reported(&reported);
        assert_eq!(learned.get(LimitParam::ZVelMaxUp).source, LimitSource::Vehicle);
        assert_eq!(learned.get(LimitParam::ZVelMaxUp).value, 0.5);
        assert_eq!(learned.get(LimitParam::AccHor).source, LimitSource::ModelDefault);
        assert_eq!(learned.control_limits().max_speed_up_mps, 0.5);
        assert_eq!(VehicleLimits::model_defaults().control_limits(), ControlLimits::default());
    }
}
