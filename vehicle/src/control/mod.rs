//! Flight control: setpoint → rotor speeds, the paper's tracking controller TT.
//!
//! - [`position`]: the PD + feedforward law (paper eq. 9) with speed, tilt and thrust limits
//!   → commanded acceleration.
//! - [`flatness`]: acceleration and yaw → collective thrust and desired attitude
//!   (differential flatness; body rates from jerk as feedforward).
//! - [`attitude`]: geometric attitude control on SO(3) → body torques.
//! - [`mixer`]: thrust and torques → rotor speeds, saturating yaw first.
//!
//! [`Controller`] chains them; every stage is public for tests and for modes that enter the
//! chain part-way (attitude setpoints, for instance). As in PX4, the outer loop runs slower
//! than the inner one: position and flatness at [`ControllerConfig::position_period_s`]
//! (250 Hz by default), attitude and mixer on every update (the physics rate), with the
//! collective thrust re-projected on the present body z each time.

pub mod attitude;
pub mod flatness;
pub mod mixer;
pub mod position;

use crate::dynamics::State;
use crate::model::VehicleModel;
use attitude::{AttitudeController, AttitudeGains, AttitudeTarget};
use mixer::{Mixer, MixerOutput};
use nalgebra::{UnitQuaternion, Vector3};
use position::{Limits, PositionController, PositionGains};
use rendezvous_common::frames::wrap_pi;
use thiserror::Error;

/// Body z of `attitude` in the world frame (`attitude * Vector3::z()`, the third column of
/// its rotation matrix) without rotating a whole vector.
#[inline]
pub(crate) fn body_z(attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, x, y, z) = (attitude.w, attitude.i, attitude.j, attitude.k);
    Vector3::new(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
}

/// What the vehicle should do, ENU. Any part may be absent (`None`, or a non-finite number,
/// which PX4 uses for "not set"); the MAVLink layer maps type masks onto this:
/// - position absent on an axis: no position gain on it (velocity control);
/// - velocity absent: zero velocity feedforward, damping stays;
/// - acceleration absent: zero acceleration feedforward;
/// - yaw absent: hold the heading the vehicle had when yaw went missing, turned by the yaw
///   rate if one is given.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Setpoint {
    /// [m] ENU, per axis.
    pub position_m: [Option<f64>; 3],
    /// [m/s] ENU, per axis.
    pub velocity_mps: [Option<f64>; 3],
    /// [m/s²] ENU, per axis.
    pub acceleration_mps2: [Option<f64>; 3],
    /// [m/s³] ENU; only used as body-rate feedforward.
    pub jerk_mps3: Option<Vector3<f64>>,
    /// [rad] Heading, ENU (0 = east, counter-clockwise).
    pub yaw_rad: Option<f64>,
    /// [rad/s] Heading rate, ENU.
    pub yaw_rate_radps: Option<f64>,
}

/// One axis of a [`Setpoint`], with non-finite values already turned into `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSetpoint {
    pub position_m: Option<f64>,
    pub velocity_mps: Option<f64>,
    pub acceleration_mps2: Option<f64>,
}

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|v| v.is_finite())
}

impl Setpoint {
    /// Hold `position_m` [m] facing `yaw_rad` [rad].
    pub fn hold(position_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Setpoint { position_m: position_m.map(Some).into(), yaw_rad: Some(yaw_rad), ..Default::default() }
    }

    /// A trajectory sample: position [m], velocity [m/s], acceleration [m/s²], yaw [rad].
    pub fn trajectory(
        position_m: Vector3<f64>,
        velocity_mps: Vector3<f64>,
        acceleration_mps2: Vector3<f64>,
        yaw_rad: f64,
    ) -> Self {
        Setpoint {
            position_m: position_m.map(Some).into(),
            velocity_mps: velocity_mps.map(Some).into(),
            acceleration_mps2: acceleration_mps2.map(Some).into(),
            yaw_rad: Some(yaw_rad),
            ..Default::default()
        }
    }

    /// Fly at `velocity_mps` [m/s], heading held.
    pub fn velocity(velocity_mps: Vector3<f64>) -> Self {
        Setpoint { velocity_mps: velocity_mps.map(Some).into(), ..Default::default() }
    }

    /// The same with jerk [m/s³] for body-rate feedforward.
    pub fn with_jerk(mut self, jerk_mps3: Vector3<f64>) -> Self {
        self.jerk_mps3 = Some(jerk_mps3);
        self
    }

    /// The same with a yaw rate [rad/s].
    pub fn with_yaw_rate(mut self, yaw_rate_radps: f64) -> Self {
        self.yaw_rate_radps = Some(yaw_rate_radps);
        self
    }

    /// Axis `i` (0 = x east, 1 = y north, 2 = z up).
    pub fn axis(&self, i: usize) -> AxisSetpoint {
        AxisSetpoint {
            position_m: finite(self.position_m[i]),
            velocity_mps: finite(self.velocity_mps[i]),
            acceleration_mps2: finite(self.acceleration_mps2[i]),
        }
    }

    /// [rad] Yaw, if given and finite.
    pub fn yaw(&self) -> Option<f64> {
        finite(self.yaw_rad)
    }

    /// [rad/s] Yaw rate, if given and finite.
    pub fn yaw_rate(&self) -> Option<f64> {
        finite(self.yaw_rate_radps)
    }

    /// [m/s³] Jerk, if given and finite.
    pub fn jerk(&self) -> Option<Vector3<f64>> {
        self.jerk_mps3.filter(|j| j.iter().all(|v| v.is_finite()))
    }
}

/// Everything the controller is tuned by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    pub position: PositionGains,
    pub attitude: AttitudeGains,
    pub limits: Limits,
    /// Add the model's airframe drag at the velocity setpoint as feedforward.
    pub drag_feedforward: bool,
    /// [s] Period of the position loop (position → acceleration → attitude target); the
    /// attitude loop runs on every update. 0 runs both on every update.
    pub position_period_s: f64,
}

/// [s] The default position loop period: 250 Hz, a quarter of the 1 kHz physics (PX4 too
/// runs its position controller slower than its attitude and rate loops). Holding the
/// output for 4 ms delays it by 2 ms on average, under a degree of phase at the position
/// loop's 5–6 rad/s, so tracking loses nothing measurable (see the closed-loop tests).
pub const DEFAULT_POSITION_PERIOD_S: f64 = 0.004;

/// [s] The longest position loop period accepted.
pub const MAX_POSITION_PERIOD_S: f64 = 0.05;

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            position: PositionGains::default(),
            attitude: AttitudeGains::default(),
            limits: Limits::default(),
            drag_feedforward: true,
            position_period_s: DEFAULT_POSITION_PERIOD_S,
        }
    }
}

/// A configuration that makes no sense.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    #[error("controller `{field}` {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl ControllerConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn check(field: &'static str, value: f64, ok: bool, what: &str) -> Result<(), ConfigError> {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(ConfigError::Invalid { field, reason: format!("must be {what}, got {value}") })
            }
        }
        let p = &self.position;
        check("position.kp_xy_per_s2", p.kp_xy_per_s2, p.kp_xy_per_s2 >= 0.0, "non-negative")?;
        check("position.kd_xy_per_s", p.kd_xy_per_s, p.kd_xy_per_s > 0.0, "positive")?;
        check("position.kp_z_per_s2", p.kp_z_per_s2, p.kp_z_per_s2 >= 0.0, "non-negative")?;
        check("position.kd_z_per_s", p.kd_z_per_s, p.kd_z_per_s > 0.0, "positive")?;
        check("position.ki_xy_per_s3", p.ki_xy_per_s3, p.ki_xy_per_s3 >= 0.0, "non-negative")?;
        check("position.ki_z_per_s3", p.ki_z_per_s3, p.ki_z_per_s3 >= 0.0, "non-negative")?;
        check(
            "position.integral_limit_mps2",
            p.integral_limit_mps2,
            p.integral_limit_mps2 >= 0.0,
            "non-negative",
        )?;
        let a = &self.attitude;
        for (field, v) in [
            ("attitude.attitude_per_s2", &a.attitude_per_s2),
            ("attitude.rate_per_s", &a.rate_per_s),
            ("attitude.max_rate_radps", &a.max_rate_radps),
        ] {
            for &x in v.iter() {
                check(field, x, x > 0.0, "positive")?;
            }
        }
        let l = &self.limits;
        check("limits.max_speed_xy_mps", l.max_speed_xy_mps, l.max_speed_xy_mps > 0.0, "positive")?;
        check("limits.max_speed_up_mps", l.max_speed_up_mps, l.max_speed_up_mps > 0.0, "positive")?;
        check("limits.max_speed_down_mps", l.max_speed_down_mps, l.max_speed_down_mps > 0.0, "positive")?;
        check("limits.max_accel_xy_mps2", l.max_accel_xy_mps2, l.max_accel_xy_mps2 > 0.0, "positive")?;
        check("limits.max_accel_up_mps2", l.max_accel_up_mps2, l.max_accel_up_mps2 > 0.0, "positive")?;
        check("limits.max_accel_down_mps2", l.max_accel_down_mps2, l.max_accel_down_mps2 > 0.0, "positive")?;
        check(
            "limits.max_tilt_rad",
            l.max_tilt_rad,
            l.max_tilt_rad > 0.0 && l.max_tilt_rad < std::f64::consts::FRAC_PI_2,
            "in (0, π/2)",
        )?;
        check(
            "limits.min_collective_accel_mps2",
            l.min_collective_accel_mps2,
            l.min_collective_accel_mps2 >= 0.0,
            "non-negative",
        )?;
        check(
            "limits.max_thrust_fraction",
            l.max_thrust_fraction,
            l.max_thrust_fraction > 0.0 && l.max_thrust_fraction <= 1.0,
            "in (0, 1]",
        )?;
        check(
            "position_period_s",
            self.position_period_s,
            (0.0..=MAX_POSITION_PERIOD_S).contains(&self.position_period_s),
            &format!("in [0, {MAX_POSITION_PERIOD_S}]"),
        )?;
        Ok(())
    }
}

/// The intermediate results of the last [`Controller::update`], for telemetry and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// [m/s²] Commanded acceleration, ENU, gravity not included (zero after
    /// [`Controller::update_attitude`], which has none).
    pub acceleration_mps2: Vector3<f64>,
    pub attitude_target: AttitudeTarget,
    /// [N·m] Body torque demand, FLU.
    pub torque_nm: Vector3<f64>,
    pub mixer: MixerOutput,
}

/// The whole chain for one vehicle: setpoint → rotor speed commands.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    mass_kg: f64,
    position: PositionController,
    attitude: AttitudeController,
    mixer: Mixer,
    /// [rad] The heading held while the setpoint has none.
    held_yaw_rad: Option<f64>,
    /// The last heading flown and its (sin, cos): the heading seldom changes between
    /// updates, and the sine and cosine are the dearest part of an update otherwise.
    yaw_sin_cos: (f64, (f64, f64)),
    /// The last update's results, meaningful once `has_last` is set: kept in place rather
    /// than as an `Option`, whose reassignment copies the whole output through memory on
    /// every update.
    last: ControlOutput,
    has_last: bool,
    /// [s] Time since the position loop last ran.
    since_position_s: f64,
    /// The next update runs the position loop whatever the time (after a reset, an
    /// attitude-only update or a pause).
    position_due: bool,
}

impl Controller {
    /// With the default configuration.
    pub fn new(model: &VehicleModel) -> Self {
        Self::build(model, ControllerConfig::default())
    }

    /// With `config`, validated.
    pub fn with_config(model: &VehicleModel, config: ControllerConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self::build(model, config))
    }

    fn build(model: &VehicleModel, config: ControllerConfig) -> Self {
        Controller {
            config,
            mass_kg: model.mass_kg,
            position: PositionController::new(model, config.position, config.limits, config.drag_feedforward),
            attitude: AttitudeController::new(config.attitude, model.inertia_diagonal_kg_m2),
            mixer: Mixer::new(model),
            held_yaw_rad: None,
            yaw_sin_cos: (0.0, (0.0, 1.0)),
            last: ControlOutput {
                acceleration_mps2: Vector3::zeros(),
                attitude_target: AttitudeTarget {
                    attitude: UnitQuaternion::identity(),
                    body_rates_radps: Vector3::zeros(),
                    collective_thrust_n: 0.0,
                },
                torque_nm: Vector3::zeros(),
                mixer: MixerOutput {
                    rotor_speeds_radps: [0.0; 4],
                    collective_thrust_n: 0.0,
                    roll_pitch_scale: 1.0,
                    yaw_scale: 1.0,
                },
            },
            has_last: false,
            since_position_s: 0.0,
            position_due: true,
        }
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Forgets integral and held heading (on arming, mode changes).
    pub fn reset(&mut self) {
        self.position.reset();
        self.held_yaw_rad = None;
        self.has_last = false;
        self.position_due = true;
    }

    /// The vehicle is not being flown by this controller for now (motors off or idling):
    /// the next update starts with a fresh position loop run instead of an old target.
    pub fn pause(&mut self) {
        self.position_due = true;
    }

    /// The intermediate results of the last update.
    pub fn last_output(&self) -> Option<&ControlOutput> {
        self.has_last.then_some(&self.last)
    }

    /// Rotor speed commands [rad/s] that fly `state` toward `setpoint`; `dt_s` [s] is the
    /// time since the last update (for the integral and for yaw-rate setpoints). The
    /// position loop reads `setpoint` only when it runs (every
    /// [`ControllerConfig::position_period_s`]); between runs the attitude loop tracks its
    /// last attitude target.
    pub fn update(&mut self, state: &State, setpoint: &Setpoint, dt_s: f64) -> [f64; 4] {
        let dt_s = if dt_s.is_finite() && dt_s > 0.0 { dt_s } else { 0.0 };
        let yaw_rate_radps = setpoint.yaw_rate().unwrap_or(0.0);
        let yaw_rad = match setpoint.yaw() {
            Some(yaw) => {
                self.held_yaw_rad = None;
                yaw
            }
            None => {
                let held = self.held_yaw_rad.get_or_insert_with(|| state.yaw_rad());
                *held = wrap_pi(*held + yaw_rate_radps * dt_s);
                *held
            }
        };
        self.since_position_s += dt_s;
        // Run when the next update would be later past the period than this one is short of it.
        let position_runs =
            self.position_due || self.since_position_s + 0.5 * dt_s >= self.config.position_period_s;
        if !position_runs {
            // Between position loop runs: the last attitude target, with its force projected
            // on the body z of now.
            let mut attitude_target = self.last.attitude_target;
            attitude_target.collective_thrust_n =
                flatness::collective_thrust_n(self.mass_kg, &self.last.acceleration_mps2, &state.attitude);
            return self.track_attitude(state, self.last.acceleration_mps2, attitude_target);
        }
        let acceleration_mps2 = self.position.update(state, setpoint, self.since_position_s);
        self.since_position_s = 0.0;
        self.position_due = false;
        if yaw_rad.to_bits() != self.yaw_sin_cos.0.to_bits() {
            self.yaw_sin_cos = (yaw_rad, yaw_rad.sin_cos());
        }
        let attitude_target = flatness::attitude_target_sin_cos(
            self.mass_kg,
            &acceleration_mps2,
            self.yaw_sin_cos.1,
            yaw_rate_radps,
            setpoint.jerk().as_ref(),
            &state.attitude,
        );
        self.track_attitude(state, acceleration_mps2, attitude_target)
    }

    /// Rotor speed commands [rad/s] for an attitude target directly (attitude modes).
    pub fn update_attitude(&mut self, state: &State, target: &AttitudeTarget) -> [f64; 4] {
        self.position_due = true;
        self.track_attitude(state, Vector3::zeros(), *target)
    }

    fn track_attitude(
        &mut self,
        state: &State,
        acceleration_mps2: Vector3<f64>,
        attitude_target: AttitudeTarget,
    ) -> [f64; 4] {
        let torque_nm = self.attitude.torque_nm(state, &attitude_target);
        let mixer = self.mixer.mix(attitude_target.collective_thrust_n, &torque_nm);
        self.last.acceleration_mps2 = acceleration_mps2;
        self.last.attitude_target = attitude_target;
        self.last.torque_nm = torque_nm;
        self.last.mixer = mixer;
        self.has_last = true;
        mixer.rotor_speeds_radps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn crazyflie() -> VehicleModel {
        VehicleModel::builtin("crazyflie").unwrap()
    }

    fn flying_state() -> State {
        State {
            velocity_mps: Vector3::new(0.2, -0.1, 0.05),
            attitude: UnitQuaternion::from_euler_angles(0.05, -0.03, 0.7),
            angular_velocity_radps: Vector3::new(0.1, 0.2, -0.1),
            ..State::hovering(&crazyflie(), Vector3::new(1.0, 2.0, 3.0))
        }
    }

    fn commanded_yaw(ctrl: &Controller) -> f64 {
        let q = ctrl.last_output().unwrap().attitude_target.attitude;
        let x = q * Vector3::x();
        x.y.atan2(x.x)
    }

    #[test]
    fn without_yaw_the_heading_is_held_and_turned_by_the_yaw_rate() {
        let m = crazyflie();
        // The position loop on every update, so that every update shows its heading.
        let every_update = ControllerConfig { position_period_s: 0.0, ..Default::default() };
        let mut ctrl = Controller::with_config(&m, every_update).unwrap();
        let mut state = flying_state();
        let yaw0 = state.yaw_rad();
        ctrl.update(&state, &Setpoint::velocity(Vector3::zeros()), 1e-3);
        assert!((commanded_yaw(&ctrl) - yaw0).abs() < 1e-9);
        // The vehicle turns (a disturbance): the held heading does not follow it.
        state.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw0 + 0.3);
        ctrl.update(&state, &Setpoint::velocity(Vector3::zeros()), 1e-3);
        assert!((commanded_yaw(&ctrl) - yaw0).abs() < 1e-9);
        // A yaw rate turns the held heading.
        let turning = Setpoint::velocity(Vector3::zeros()).with_yaw_rate(0.5);
        for _ in 0..100 {
            ctrl.update(&state, &turning, 1e-3);
        }
        assert!((commanded_yaw(&ctrl) - (yaw0 + 0.05)).abs() < 1e-9);
        // An explicit yaw wins; dropping it again holds the vehicle's heading of that moment.
        ctrl.update(&state, &Setpoint::hold(state.position_m, -1.0), 1e-3);
        assert!((commanded_yaw(&ctrl) + 1.0).abs() < 1e-9);
        ctrl.update(&state, &Setpoint::velocity(Vector3::zeros()), 1e-3);
        assert!((commanded_yaw(&ctrl) - (yaw0 + 0.3)).abs() < 1e-9);
    }

    #[test]
    fn the_position_loop_runs_every_period_and_the_attitude_loop_every_update() {
        let m = crazyflie();
        let mut ctrl = Controller::new(&m);
        assert_eq!(ctrl.config().position_period_s, DEFAULT_POSITION_PERIOD_S);
        let sp = Setpoint::hold(Vector3::new(1.2, 2.1, 3.1), 0.3);
        let mut state = flying_state();
        let mut ran = Vec::new();
        let mut torques = Vec::new();
        let mut last_acceleration = None;
        for i in 0..12 {
            // A vehicle that moves and turns on every update.
            state.position_m.x += 0.001;
            state.attitude = UnitQuaternion::from_euler_angles(0.05 + 0.001 * i as f64, -0.03, 0.7);
            ctrl.update(&state, &sp, 1e-3);
            let out = *ctrl.last_output().unwrap();
            if last_acceleration != Some(out.acceleration_mps2) {
                ran.push(i);
            }
            last_acceleration = Some(out.acceleration_mps2);
            torques.push(out.torque_nm);
            // Between runs the thrust is the held force on the body z of now: the whole
            // flatness map at the held acceleration and the present attitude.
            let expected =
                flatness::attitude_target(m.mass_kg, &out.acceleration_mps2, 0.3, 0.0, None, &state.attitude);
            assert!((out.attitude_target.collective_thrust_n - expected.collective_thrust_n).abs() < 1e-15);
            assert!(out.attitude_target.attitude.angle_to(&expected.attitude) < 1e-12);
        }
        // 1 kHz updates, 250 Hz position loop: the first update, then every fourth.
        assert_eq!(ran, [0, 4, 8]);
        assert!(torques.windows(2).all(|w| w[0] != w[1]), "the attitude loop runs on every update");

        // A reset, an attitude-only update and a pause each make the next update a run.
        for interrupt in 0..3 {
            ctrl.update(&state, &sp, 1e-3);
            match interrupt {
                0 => ctrl.reset(),
                1 => {
                    let target = ctrl.last_output().unwrap().attitude_target;
                    ctrl.update_attitude(&state, &target);
                }
                _ => ctrl.pause(),
            }
            state.position_m.x += 0.01;
            let before = ctrl.last_output().map(|o| o.acceleration_mps2);
            ctrl.update(&state, &sp, 1e-3);
            assert_ne!(before, Some(ctrl.last_output().unwrap().acceleration_mps2), "interrupt {interrupt}");
        }
    }

    #[test]
    fn the_integral_advances_by_the_time_between_position_loop_runs() {
        // The same error held for 40 ms gives the same integral whether the position loop
        // ran every millisecond or every fourth.
        let m = crazyflie();
        let mut config = ControllerConfig::default();
        config.position.ki_xy_per_s3 = 2.0;
        let state = flying_state();
        let sp = Setpoint::hold(Vector3::new(1.5, 2.0, 3.0), 0.7);
        let acceleration_after = |config: ControllerConfig, period_s: f64| {
            let mut ctrl =
                Controller::with_config(&m, ControllerConfig { position_period_s: period_s, ..config })
                    .unwrap();
            for _ in 0..41 {
                ctrl.update(&state, &sp, 1e-3);
            }
            ctrl.last_output().unwrap().acceleration_mps2
        };
        let (every, split) =
            (acceleration_after(config, 0.0), acceleration_after(config, DEFAULT_POSITION_PERIOD_S));
        assert!((every - split).norm() < 1e-12, "{every} vs {split}");
        config.position.ki_xy_per_s3 = 0.0;
        assert!((acceleration_after(config, 0.0) - every).norm() > 1e-3, "the integral matters here");
    }

    #[test]
    fn non_finite_fields_are_absent_fields() {
        let m = crazyflie();
        let state = flying_state();
        let mut with_nan = Setpoint::trajectory(
            Vector3::new(1.5, f64::NAN, 3.2),
            Vector3::new(f64::INFINITY, 0.1, 0.0),
            Vector3::new(0.0, 0.0, f64::NAN),
            f64::NAN,
        );
        with_nan.jerk_mps3 = Some(Vector3::new(f64::NAN, 0.0, 0.0));
        let without = Setpoint {
            position_m: [Some(1.5), None, Some(3.2)],
            velocity_mps: [None, Some(0.1), Some(0.0)],
            acceleration_mps2: [Some(0.0), Some(0.0), None],
            ..Default::default()
        };
        let a = Controller::new(&m).update(&state, &with_nan, 1e-3);
        let b = Controller::new(&m).update(&state, &without, 1e-3);
        assert_eq!(a, b);
    }

    #[test]
    fn bad_configurations_are_refused_by_name() {
        let m = crazyflie();
        let mut config = ControllerConfig::default();
        config.position.kd_z_per_s = 0.0;
        let e = Controller::with_config(&m, config).unwrap_err().to_string();
        assert!(e.contains("position.kd_z_per_s"), "{e}");
        let mut config = ControllerConfig::default();
        config.limits.max_tilt_rad = 2.0;
        let e = Controller::with_config(&m, config).unwrap_err().to_string();
        assert!(e.contains("limits.max_tilt_rad"), "{e}");
        let mut config = ControllerConfig::default();
        config.attitude.rate_per_s.y = f64::NAN;
        let e = Controller::with_config(&m, config).unwrap_err().to_string();
        assert!(e.contains("attitude.rate_per_s"), "{e}");
        assert!(Controller::with_config(&m, ControllerConfig::default()).is_ok());
    }

    /// The setpoint with the parts `mask` selects: bits 0–2 position x, y, z, bits 3–5
    /// velocity, bits 6–8 acceleration, bit 9 yaw.
    fn masked(mask: u32) -> Setpoint {
        // Small errors from flying_state(), so that no limit couples the axes.
        let p = [1.1, 2.1, 3.05];
        let v = [0.1, -0.1, 0.05];
        let a = [0.2, 0.1, -0.1];
        let bit = |b: u32| mask & (1 << b) != 0;
        Setpoint {
            position_m: std::array::from_fn(|i| bit(i as u32).then_some(p[i])),
            velocity_mps: std::array::from_fn(|i| bit(3 + i as u32).then_some(v[i])),
            acceleration_mps2: std::array::from_fn(|i| bit(6 + i as u32).then_some(a[i])),
            yaw_rad: bit(9).then_some(0.4),
            ..Default::default()
        }
    }

    #[test]
    fn every_combination_of_setpoint_parts_is_flown_sanely() {
        let m = crazyflie();
        let state = flying_state();
        for mask in 0..1024 {
            let sp = masked(mask);
            let mut ctrl = Controller::new(&m);
            let rotors = ctrl.update(&state, &sp, 1e-3);
            for w in rotors {
                assert!(w.is_finite() && (0.0..=m.rotor_speed_max_radps).contains(&w), "mask {mask:#05x}");
            }
            let a = ctrl.last_output().unwrap().acceleration_mps2;
            // Only axes with a position setpoint react to position.
            for i in 0..3 {
                let mut moved = state.clone();
                moved.position_m[i] += 0.05;
                let mut ctrl = Controller::new(&m);
                ctrl.update(&moved, &sp, 1e-3);
                let a_moved = ctrl.last_output().unwrap().acceleration_mps2;
                let has_position = sp.position_m[i].is_some();
                assert_eq!(a_moved != a, has_position, "mask {mask:#05x} axis {i}: {a} vs {a_moved}");
            }
        }
    }

    proptest! {
        #[test]
        fn any_state_and_setpoint_give_rotor_speeds_in_range(
            roll in -3.1..3.1f64, pitch in -1.5..1.5f64, yaw in -3.1..3.1f64,
            wx in -20.0..20.0f64, wy in -20.0..20.0f64, wz in -20.0..20.0f64,
            vx in -10.0..10.0f64, vz in -10.0..10.0f64,
            px in -100.0..100.0f64, pz in -100.0..100.0f64,
            ax in -50.0..50.0f64, az in -50.0..50.0f64,
            sp_yaw in -10.0..10.0f64,
        ) {
            let m = crazyflie();
            let state = State {
                position_m: Vector3::new(0.0, 0.0, 1.0),
                velocity_mps: Vector3::new(vx, 0.0, vz),
                attitude: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                angular_velocity_radps: Vector3::new(wx, wy, wz),
                rotor_speeds_radps: [1000.0; 4],
            };
            let sp = Setpoint::trajectory(
                Vector3::new(px, 0.0, pz),
                Vector3::zeros(),
                Vector3::new(ax, 0.0, az),
                sp_yaw,
            );
            let rotors = Controller::new(&m).update(&state, &sp, 1e-3);
            for w in rotors {
                prop_assert!(w.is_finite() && (0.0..=m.rotor_speed_max_radps).contains(&w));
            }
        }
    }
}
