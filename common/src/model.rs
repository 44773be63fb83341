//! Vehicle models as data: JSON files with the unit in every field name.
//!
//! The built-in models live in `common/models/*.json` and are embedded in the binaries, so a
//! vehicle runs (and the ground plans for it) without any file next to it; any other model
//! is loaded from a path. Every model is validated once on load, so the physics, the
//! controller and the planner can trust it. [`ControlLimits`] are the position controller's
//! default limits, which bound what the ground may plan for a vehicle.
//!
//! Rotor layout (fixed, PX4's quad X numbering so that actuator outputs line up with PX4's):
//! index 0 front right, 1 rear left, 2 front left, 3 rear right. Rotors 0 and 1 spin
//! counter-clockwise seen from above (their drag torque yaws the body clockwise, −z in
//! FLU), rotors 2 and 3 clockwise.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// [m/s²] Standard gravity, the one value the vehicle and the ground use.
pub const GRAVITY_MPS2: f64 = 9.81;

/// Number of rotors: every model is a quad X.
pub const ROTOR_COUNT: usize = 4;

/// The built-in models: (name, embedded JSON).
const BUILTINS: [(&str, &str); 2] = [
    ("crazyflie", include_str!("../models/crazyflie.json")),
    ("quad500", include_str!("../models/quad500.json")),
];

/// The model used when none is named.
pub const DEFAULT_MODEL: &str = "crazyflie";

/// Speed, acceleration, tilt and thrust limits of the vehicle's position controller: the
/// defaults are PX4's (`MPC_XY_VEL_MAX`, `MPC_Z_VEL_MAX_UP`, `MPC_Z_VEL_MAX_DN`,
/// `MPC_ACC_HOR`, `MPC_ACC_UP_MAX`, `MPC_ACC_DOWN_MAX`, `MPC_TILTMAX_AIR`) where PX4 has the
/// parameter, and the ground plans within what a vehicle reports of them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlLimits {
    /// [m/s] Horizontal speed the law may demand.
    pub max_speed_xy_mps: f64,
    /// [m/s] Climb rate the law may demand.
    pub max_speed_up_mps: f64,
    /// [m/s] Descent rate the law may demand.
    pub max_speed_down_mps: f64,
    /// [m/s²] Norm of the horizontal acceleration the law may command (`MPC_ACC_HOR`).
    pub max_accel_xy_mps2: f64,
    /// [m/s²] Upward acceleration the law may command, gravity excluded (`MPC_ACC_UP_MAX`).
    pub max_accel_up_mps2: f64,
    /// [m/s²] Downward acceleration the law may command, gravity excluded
    /// (`MPC_ACC_DOWN_MAX`).
    pub max_accel_down_mps2: f64,
    /// [rad] Largest angle between body z and world z.
    pub max_tilt_rad: f64,
    /// [m/s²] Least collective thrust per unit mass: thrust is never negative, and a little
    /// keeps the attitude controllable.
    pub min_collective_accel_mps2: f64,
    /// Fraction of the model's full thrust the position loop may ask for, in (0, 1]; the
    /// rest is left to the mixer for attitude control.
    pub max_thrust_fraction: f64,
}

impl Default for ControlLimits {
    fn default() -> Self {
        ControlLimits {
            max_speed_xy_mps: 3.0,
            max_speed_up_mps: 2.0,
            max_speed_down_mps: 1.5,
            max_accel_xy_mps2: 3.0,
            max_accel_up_mps2: 4.0,
            max_accel_down_mps2: 3.0,
            max_tilt_rad: 40f64.to_radians(),
            min_collective_accel_mps2: 1.0,
            max_thrust_fraction: 0.9,
        }
    }
}

/// A quadrotor's physical parameters. Construct through [`VehicleModel::builtin`],
/// [`VehicleModel::from_file`], [`VehicleModel::load`] or [`VehicleModel::from_json_str`],
/// which validate; the fields are public to read (and to tweak in tests: call
/// [`VehicleModel::validate`] after changing them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleModel {
    /// Short name (`crazyflie`).
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// Where the numbers come from.
    #[serde(default)]
    pub source: String,
    /// [kg]
    pub mass_kg: f64,
    /// [kg·m²] Principal moments of inertia about body x, y, z (FLU).
    pub inertia_diagonal_kg_m2: [f64; 3],
    /// [m] Centre of mass to each rotor axis.
    pub arm_length_m: f64,
    /// [N/(rad/s)²] Rotor thrust = k·ω².
    pub thrust_coefficient_n_per_radps2: f64,
    /// [N·m/(rad/s)²] Rotor drag (reaction) torque = k·ω².
    pub drag_torque_coefficient_nm_per_radps2: f64,
    /// [rad/s]
    pub rotor_speed_min_radps: f64,
    /// [rad/s]
    pub rotor_speed_max_radps: f64,
    /// [s] First-order lag from commanded to actual rotor speed.
    pub motor_time_constant_s: f64,
    /// [N/(m/s)] Linear drag of the airframe along body x, y, z, on airspeed.
    pub body_drag_coefficients_n_per_mps: [f64; 3],
    /// The flight battery.
    pub battery: BatteryModel,
}

/// A battery's parameters (part of a [`VehicleModel`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryModel {
    /// [mAh] Usable capacity.
    pub capacity_mah: f64,
    /// LiPo cells in series.
    pub cell_count: u32,
    /// [Ω] Pack internal resistance (voltage sag under load).
    pub internal_resistance_ohm: f64,
    /// Shaft power / electrical power of the propulsion (motors and ESCs), in (0, 1].
    pub propulsion_efficiency: f64,
    /// [W] Constant load of everything that is not a motor.
    pub avionics_power_w: f64,
}

/// One rotor's fixed geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// [m] Rotor hub in the body frame (FLU), in the rotor plane z = 0.
    pub position_m: Vector3<f64>,
    /// Sign of this rotor's drag torque about body z: −1 for a counter-clockwise rotor.
    pub yaw_torque_sign: f64,
}

/// Why a model could not be loaded.
#[derive(Debug, Error)]
pub enum ModelError {
    #[error("unknown vehicle model `{name}` (built-in models: {available}; or give a path to a JSON file)")]
    UnknownBuiltin { name: String, available: String },
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: at `{field}`: {message}")]
    Parse { file: String, field: String, message: String },
    #[error("{file}: `{field}` {reason}")]
    Invalid { file: String, field: &'static str, reason: String },
}

impl VehicleModel {
    /// Names of the built-in models.
    pub fn builtin_names() -> impl Iterator<Item = &'static str> {
        BUILTINS.iter().map(|(name, _)| *name)
    }

    /// A built-in model by name (`crazyflie`, `quad500`).
    pub fn builtin(name: &str) -> Result<Self, ModelError> {
        let (_, json) =
            BUILTINS.iter().find(|(n, _)| *n == name).ok_or_else(|| ModelError::UnknownBuiltin {
                name: name.to_owned(),
                available: Self::builtin_names().collect::<Vec<_>>().join(", "),
            })?;
        Self::from_json_str(json, &format!("built-in model {name}"))
    }

    /// The default model ([`DEFAULT_MODEL`]).
    pub fn default_model() -> Self {
        // The embedded files are checked by the tests, so this cannot fail in a build that
        // passed them; fall back to the literal numbers rather than panic regardless.
        Self::builtin(DEFAULT_MODEL).unwrap_or_else(|_| Self::crazyflie_literal())
    }

    /// A model from a JSON file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| ModelError::Io { file: file.clone(), source })?;
        Self::from_json_str(&text, &file)
    }

    /// A built-in model if `name_or_path` names one, otherwise a JSON file at that path.
    pub fn load(name_or_path: &str) -> Result<Self, ModelError> {
        if Self::builtin_names().any(|n| n == name_or_path) {
            Self::builtin(name_or_path)
        } else if Path::new(name_or_path).exists() || name_or_path.ends_with(".json") {
            Self::from_file(name_or_path)
        } else {
            Self::builtin(name_or_path)
        }
    }

    /// A model from JSON text; `file` names the source in errors.
    pub fn from_json_str(json: &str, file: &str) -> Result<Self, ModelError> {
        let de = &mut serde_json::Deserializer::from_str(json);
        let model: VehicleModel = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            ModelError::Parse { file: file.to_owned(), field, message: inner.to_string() }
        })?;
        model.validate(file)?;
        Ok(model)
    }

    /// Checks every number for physical sense; `file` names the source in errors.
    pub fn validate(&self, file: &str) -> Result<(), ModelError> {
        let invalid = |field: &'static str, reason: String| ModelError::Invalid {
            file: file.to_owned(),
            field,
            reason,
        };
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(invalid(field, format!("must be positive and finite, got {value}")))
            }
        };
        let non_negative = |field: &'static str, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(invalid(field, format!("must be non-negative and finite, got {value}")))
            }
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty".into()));
        }
        positive("mass_kg", self.mass_kg)?;
        for &i in &self.inertia_diagonal_kg_m2 {
            positive("inertia_diagonal_kg_m2", i)?;
        }
        // Principal moments of a real body obey the triangle inequality. Measured values
        // of flat vehicles sit on its edge (the published Crazyflie numbers miss it by 1 %:
        // 1.43 + 1.43 < 2.89), so only a clear violation is an error.
        let [ix, iy, iz] = self.inertia_diagonal_kg_m2;
        let slack = 1.05;
        if (ix + iy) * slack < iz || (iy + iz) * slack < ix || (iz + ix) * slack < iy {
            return Err(invalid(
                "inertia_diagonal_kg_m2",
                format!("violates the triangle inequality of a rigid body: {ix}, {iy}, {iz}"),
            ));
        }
        positive("arm_length_m", self.arm_length_m)?;
        positive("thrust_coefficient_n_per_radps2", self.thrust_coefficient_n_per_radps2)?;
        positive("drag_torque_coefficient_nm_per_radps2", self.drag_torque_coefficient_nm_per_radps2)?;
        non_negative("rotor_speed_min_radps", self.rotor_speed_min_radps)?;
        positive("rotor_speed_max_radps", self.rotor_speed_max_radps)?;
        if self.rotor_speed_max_radps <= self.rotor_speed_min_radps {
            return Err(invalid(
                "rotor_speed_max_radps",
                format!(
                    "must exceed rotor_speed_min_radps ({}), got {}",
                    self.rotor_speed_min_radps, self.rotor_speed_max_radps
                ),
            ));
        }
        positive("motor_time_constant_s", self.motor_time_constant_s)?;
        for &c in &self.body_drag_coefficients_n_per_mps {
            non_negative("body_drag_coefficients_n_per_mps", c)?;
        }
        if self.max_thrust_n() <= self.weight_n() {
            return Err(invalid(
                "rotor_speed_max_radps",
                format!(
                    "gives {:.4} N of thrust, not more than the weight {:.4} N: the vehicle cannot hover",
                    self.max_thrust_n(),
                    self.weight_n()
                ),
            ));
        }
        if self.rotor_thrust_n(self.rotor_speed_min_radps) * ROTOR_COUNT as f64 >= self.weight_n() {
            return Err(invalid(
                "rotor_speed_min_radps",
                "gives at least the weight in thrust: the vehicle could never descend".into(),
            ));
        }
        let b = &self.battery;
        positive("battery.capacity_mah", b.capacity_mah)?;
        if b.cell_count == 0 {
            return Err(invalid("battery.cell_count", "must be at least 1".into()));
        }
        non_negative("battery.internal_resistance_ohm", b.internal_resistance_ohm)?;
        if !(b.propulsion_efficiency > 0.0 && b.propulsion_efficiency <= 1.0) {
            return Err(invalid(
                "battery.propulsion_efficiency",
                format!("must be in (0, 1], got {}", b.propulsion_efficiency),
            ));
        }
        non_negative("battery.avionics_power_w", b.avionics_power_w)?;
        Ok(())
    }

    /// [N] m·g.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * GRAVITY_MPS2
    }

    /// [N] Thrust of one rotor at `speed_radps`.
    pub fn rotor_thrust_n(&self, speed_radps: f64) -> f64 {
        self.thrust_coefficient_n_per_radps2 * speed_radps * speed_radps
    }

    /// [N] All four rotors at full speed.
    pub fn max_thrust_n(&self) -> f64 {
        ROTOR_COUNT as f64 * self.rotor_thrust_n(self.rotor_speed_max_radps)
    }

    /// Max thrust over weight.
    pub fn thrust_to_weight(&self) -> f64 {
        self.max_thrust_n() / self.weight_n()
    }

    /// [rad/s] The rotor speed at which four rotors carry the weight: m·g = 4·k·ω².
    pub fn hover_rotor_speed_radps(&self) -> f64 {
        (self.weight_n() / (ROTOR_COUNT as f64 * self.thrust_coefficient_n_per_radps2)).sqrt()
    }

    /// [kg·m²] The inertia tensor (diagonal).
    pub fn inertia_kg_m2(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.inertia_diagonal_kg_m2))
    }

    /// [m] Drag torque per unit thrust of one rotor: k_drag / k_thrust.
    pub fn torque_to_thrust_m(&self) -> f64 {
        self.drag_torque_coefficient_nm_per_radps2 / self.thrust_coefficient_n_per_radps2
    }

    /// The four rotors in PX4 quad X order (see the module docs).
    pub fn rotors(&self) -> [Rotor; ROTOR_COUNT] {
        let d = self.arm_length_m * std::f64::consts::FRAC_1_SQRT_2;
        let rotor = |x: f64, y: f64, yaw_torque_sign: f64| Rotor {
            position_m: Vector3::new(x * d, y * d, 0.0),
            yaw_torque_sign,
        };
        [
            rotor(1.0, -1.0, -1.0), // front right, CCW
            rotor(-1.0, 1.0, -1.0), // rear left, CCW
            rotor(1.0, 1.0, 1.0),   // front left, CW
            rotor(-1.0, -1.0, 1.0), // rear right, CW
        ]
    }

    /// The Crazyflie's numbers as a literal, for [`VehicleModel::default_model`]'s fallback.
    fn crazyflie_literal() -> Self {
        VehicleModel {
            name: "crazyflie".into(),
            description: String::new(),
            source: String::new(),
            mass_kg: 0.030,
            inertia_diagonal_kg_m2: [1.43e-5, 1.43e-5, 2.89e-5],
            arm_length_m: 0.046,
            thrust_coefficient_n_per_radps2: 2.3e-8,
            drag_torque_coefficient_nm_per_radps2: 7.8e-11,
            rotor_speed_min_radps: 0.0,
            rotor_speed_max_radps: 2500.0,
            motor_time_constant_s: 0.005,
            body_drag_coefficients_n_per_mps: [0.005, 0.005, 0.01],
            battery: BatteryModel {
                capacity_mah: 250.0,
                cell_count: 1,
                internal_resistance_ohm: 0.1,
                propulsion_efficiency: 0.25,
                avionics_power_w: 0.3,
            },
        }
    }
}

impl Default for VehicleModel {
    fn default() -> Self {
        Self::default_model()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_loads_and_can_hover() {
        for name in VehicleModel::builtin_names() {
            let m = VehicleModel::builtin(name).unwrap();
            assert_eq!(m.name, name);
            assert!(m.thrust_to_weight() > 1.5, "{name}: T/W {}", m.thrust_to_weight());
            assert!(m.hover_rotor_speed_radps() < m.rotor_speed_max_radps);
        }
    }

    #[test]
    fn the_default_is_the_crazyflie_and_matches_its_literal() {
        let m = VehicleModel::default();
        assert_eq!(m.name, "crazyflie");
        let mut literal = VehicleModel::crazyflie_literal();
        literal.description = m.description.clone();
        literal.source = m.source.clone();
        assert_eq!(m, literal);
    }

    #[test]
    fn crazyflie_derived_values_follow_from_first_principles() {
        let m = VehicleModel::builtin("crazyflie").unwrap();
        // 0.030 kg · g = 0.2943 N over 4 rotors of 2.3e-8 N/(rad/s)²: ω² = 3.199e6.
        let hover = m.hover_rotor_speed_radps();
        assert!((hover - 1788.5).abs() < 0.5, "hover {hover}");
        assert!((4.0 * 2.3e-8 * hover * hover - 0.2943).abs() < 1e-9);
        // 4 · 2.3e-8 · 2500² = 0.575 N, T/W = 1.954.
        assert!((m.max_thrust_n() - 0.575).abs() < 1e-12);
        assert!((m.thrust_to_weight() - 0.575 / 0.2943).abs() < 1e-12);
    }

    #[test]
    fn rotors_form_an_x_with_balanced_spin() {
        let m = VehicleModel::builtin("quad500").unwrap();
        let rotors = m.rotors();
        let mut sum_pos = Vector3::zeros();
        let mut sum_sign = 0.0;
        for r in &rotors {
            assert!((r.position_m.norm() - m.arm_length_m).abs() < 1e-12);
            sum_pos += r.position_m;
            sum_sign += r.yaw_torque_sign;
        }
        assert!(sum_pos.norm() < 1e-12);
        assert_eq!(sum_sign, 0.0);
        // Diagonally opposite rotors spin the same way (0 with 1, 2 with 3).
        assert_eq!(rotors[0].yaw_torque_sign, rotors[1].yaw_torque_sign);
        assert!((rotors[0].position_m + rotors[1].position_m).norm() < 1e-12);
        // Front right is forward (+x) and right (−y in FLU).
        assert!(rotors[0].position_m.x > 0.0 && rotors[0].position_m.y < 0.0);
    }

    fn crazyflie_json() -> serde_json::Value {
        serde_json::from_str(include_str!("../models/crazyflie.json")).unwrap()
    }

    fn error_of(value: &serde_json::Value) -> String {
        VehicleModel::from_json_str(&value.to_string(), "test.json").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let mut v = crazyflie_json();
        v["mass_kg"] = (-1.0).into();
        let e = error_of(&v);
        assert!(e.contains("test.json") && e.contains("mass_kg"), "{e}");

        let mut v = crazyflie_json();
        v["battery"]["propulsion_efficiency"] = 1.5.into();
        let e = error_of(&v);
        assert!(e.contains("battery.propulsion_efficiency"), "{e}");

        let mut v = crazyflie_json();
        v["inertia_diagonal_kg_m2"] = serde_json::json!([1.0e-5, 1.0e-5, 5.0e-5]);
        let e = error_of(&v);
        assert!(e.contains("inertia_diagonal_kg_m2") && e.contains("triangle"), "{e}");

        let mut v = crazyflie_json();
        v["rotor_speed_max_radps"] = 1000.0.into();
        let e = error_of(&v);
        assert!(e.contains("rotor_speed_max_radps") && e.contains("hover"), "{e}");
    }

    #[test]
    fn parse_errors_name_the_field() {
        let mut v = crazyflie_json();
        v["mass_g"] = 30.0.into();
        let e = error_of(&v);
        assert!(e.contains("mass_g") && e.contains("test.json"), "{e}");

        let mut v = crazyflie_json();
        v["battery"]["capacity_mah"] = "lots".into();
        let e = error_of(&v);
        assert!(e.contains("battery.capacity_mah"), "{e}");

        let mut v = crazyflie_json();
        v.as_object_mut().unwrap().remove("arm_length_m");
        let e = error_of(&v);
        assert!(e.contains("arm_length_m"), "{e}");
    }

    #[test]
    fn load_takes_names_and_paths() {
        assert_eq!(VehicleModel::load("quad500").unwrap().name, "quad500");
        let e = VehicleModel::load("hexacopter").unwrap_err().to_string();
        assert!(e.contains("hexacopter") && e.contains("crazyflie"), "{e}");
        let e = VehicleModel::load("/nonexistent/dir/model.json").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/dir/model.json"), "{e}");

        let dir = std::env::temp_dir().join(format!("rendezvous-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("heavy.json");
        let mut v = crazyflie_json();
        v["name"] = "heavy".into();
        v["mass_kg"] = 0.04.into();
        std::fs::write(&path, v.to_string()).unwrap();
        let m = VehicleModel::load(path.to_str().unwrap()).unwrap();
        assert_eq!((m.name.as_str(), m.mass_kg), ("heavy", 0.04));
        std::fs::remove_dir_all(&dir).ok();
    }
}
