//! Rigid-body quadrotor physics: the plant the controller flies.
//!
//! World frame ENU, body frame FLU, z up, SI units. Four rotors in an X (see
//! [`crate::model`]) with first-order motor lag; thrust k_thrust·ω² along body z, drag
//! torque k_drag·ω² about it; linear airframe drag on airspeed (so wind enters here);
//! gravity [`GRAVITY_MPS2`]. Integrated with classic RK4 at a fixed step the caller chooses
//! (1 kHz by default upstream), the quaternion renormalised after every step.
//!
//! Ground contact is a plane at a configurable height: the vehicle never goes below it and
//! never bounces off it. Resting on it with less thrust than weight zeroes all motion and
//! levels the attitude (keeping the heading), which is what a landed vehicle does.

use crate::battery::{Battery, electrical_power_w};
use crate::model::{GRAVITY_MPS2, ROTOR_COUNT, VehicleModel};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};

/// The vehicle's kinematic state.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// [m] Centre of mass, ENU.
    pub position_m: Vector3<f64>,
    /// [m/s] ENU.
    pub velocity_mps: Vector3<f64>,
    /// Rotation body (FLU) → world (ENU).
    pub attitude: UnitQuaternion<f64>,
    /// [rad/s] Body rates, FLU.
    pub angular_velocity_radps: Vector3<f64>,
    /// [rad/s] Actual rotor speeds, PX4 quad X order.
    pub rotor_speeds_radps: [f64; ROTOR_COUNT],
}

impl State {
    /// Level, still, rotors stopped, at `position_m` [m] ENU.
    pub fn at_rest(position_m: Vector3<f64>) -> Self {
        State {
            position_m,
            velocity_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            angular_velocity_radps: Vector3::zeros(),
            rotor_speeds_radps: [0.0; ROTOR_COUNT],
        }
    }

    /// Level, still, every rotor at `model`'s hover speed, at `position_m` [m] ENU.
    pub fn hovering(model: &VehicleModel, position_m: Vector3<f64>) -> Self {
        State {
            rotor_speeds_radps: [model.hover_rotor_speed_radps(); ROTOR_COUNT],
            ..Self::at_rest(position_m)
        }
    }

    /// [rad] Heading, ENU (0 = facing east, counter-clockwise positive): the direction of
    /// body x projected on the horizontal plane.
    pub fn yaw_rad(&self) -> f64 {
        let x_body = self.attitude * Vector3::x();
        x_body.y.atan2(x_body.x)
    }

    /// Every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite())
            && self.velocity_mps.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
            && self.angular_velocity_radps.iter().all(|v| v.is_finite())
            && self.rotor_speeds_radps.iter().all(|v| v.is_finite())
    }
}

/// The model's numbers in the form the derivative needs, computed once.
#[derive(Debug, Clone)]
struct Plant {
    /// [1/kg]
    mass_inv: f64,
    /// [kg·m²]
    inertia: Vector3<f64>,
    /// [1/(kg·m²)]
    inertia_inv: Vector3<f64>,
    k_thrust: f64,
    k_drag: f64,
    /// [m] Rotor x and y in the body frame.
    rotor_x_m: Vector4<f64>,
    rotor_y_m: Vector4<f64>,
    rotor_yaw_sign: Vector4<f64>,
    /// [1/s]
    motor_rate: f64,
    rotor_min_radps: f64,
    rotor_max_radps: f64,
    /// [N/(m/s)] Body axes.
    drag: Vector3<f64>,
}

impl Plant {
    fn new(model: &VehicleModel) -> Self {
        let rotors = model.rotors();
        let inertia = Vector3::from(model.inertia_diagonal_kg_m2);
        Plant {
            mass_inv: 1.0 / model.mass_kg,
            inertia,
            inertia_inv: inertia.map(|i| 1.0 / i),
            k_thrust: model.thrust_coefficient_n_per_radps2,
            k_drag: model.drag_torque_coefficient_nm_per_radps2,
            rotor_x_m: Vector4::from_fn(|i, _| rotors[i].position_m.x),
            rotor_y_m: Vector4::from_fn(|i, _| rotors[i].position_m.y),
            rotor_yaw_sign: Vector4::from_fn(|i, _| rotors[i].yaw_torque_sign),
            motor_rate: 1.0 / model.motor_time_constant_s,
            rotor_min_radps: model.rotor_speed_min_radps,
            rotor_max_radps: model.rotor_speed_max_radps,
            drag: Vector3::from(model.body_drag_coefficients_n_per_mps),
        }
    }

    /// The time derivative of `x` with rotor commands `cmd` and wind `wind` (ENU).
    fn derivative(&self, x: &Rk, cmd: &Vector4<f64>, wind: &Vector3<f64>) -> Rk {
        let r = rotation_matrix(&x.q);
        let speed_sq = x.r.component_mul(&x.r);
        let rotor_thrust = speed_sq * self.k_thrust;
        let thrust_n = rotor_thrust.sum();
        let airspeed_body = r.tr_mul(&(x.v - wind));
        let force_body = Vector3::new(0.0, 0.0, thrust_n) - self.drag.component_mul(&airspeed_body);
        let accel = r * force_body * self.mass_inv - Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        // r × (0, 0, f) = (y·f, −x·f, 0) for a rotor at (x, y, 0).
        let torque = Vector3::new(
            self.rotor_y_m.dot(&rotor_thrust),
            -self.rotor_x_m.dot(&rotor_thrust),
            self.rotor_yaw_sign.dot(&speed_sq) * self.k_drag,
        );
        let jw = self.inertia.component_mul(&x.w);
        let w_dot = (torque - x.w.cross(&jw)).component_mul(&self.inertia_inv);
        let q_dot = x.q * Quaternion::from_parts(0.0, x.w) * 0.5;
        Rk { p: x.v, v: accel, q: q_dot, w: w_dot, r: (cmd - x.r) * self.motor_rate }
    }
}

/// The rotation matrix of `q` normalised. Mid-step quaternions drift off the unit sphere;
/// the rotation they stand for is that of the normalised one, and dividing by |q|² here is
/// cheaper than normalising first (this runs four times a step).
fn rotation_matrix(q: &Quaternion<f64>) -> Matrix3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let s = 2.0 / (w * w + x * x + y * y + z * z);
    let (xx, yy, zz) = (s * x * x, s * y * y, s * z * z);
    let (xy, xz, yz) = (s * x * y, s * x * z, s * y * z);
    let (wx, wy, wz) = (s * w * x, s * w * y, s * w * z);
    #[rustfmt::skip]
    let m = Matrix3::new(
        1.0 - yy - zz, xy - wz, xz + wy,
        xy + wz, 1.0 - xx - zz, yz - wx,
        xz - wy, yz + wx, 1.0 - xx - yy,
    );
    m
}

/// The integrated state as RK4 sees it: plain vectors that add and scale.
#[derive(Debug, Clone, Copy)]
struct Rk {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
    r: Vector4<f64>,
}

impl Rk {
    fn plus(&self, d: &Rk, h: f64) -> Rk {
        Rk {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
            r: self.r + d.r * h,
        }
    }
}

/// A simulated quadrotor: model, state, ground and battery.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    model: VehicleModel,
    plant: Plant,
    state: State,
    /// [m] ENU z of the ground plane.
    ground_height_m: f64,
    on_ground: bool,
    battery: Battery,
    /// [m/s²] Mean acceleration over the last step, ENU.
    acceleration_mps2: Vector3<f64>,
}

impl Quadrotor {
    /// At rest on the ground (z = 0) at the origin, rotors stopped, battery full.
    pub fn new(model: VehicleModel) -> Self {
        Self::with_state(model, State::at_rest(Vector3::zeros()))
    }

    /// In `state`, over ground at z = 0, battery full.
    pub fn with_state(model: VehicleModel, state: State) -> Self {
        let plant = Plant::new(&model);
        let battery = Battery::new(model.battery.clone());
        let mut quad = Quadrotor {
            model,
            plant,
            state: State::at_rest(Vector3::zeros()),
            ground_height_m: 0.0,
            on_ground: false,
            battery,
            acceleration_mps2: Vector3::zeros(),
        };
        quad.set_state(state);
        quad
    }

    /// Hovering at `position_m` [m] ENU: level, still, rotors at hover speed.
    pub fn hovering(model: VehicleModel, position_m: Vector3<f64>) -> Self {
        let state = State::hovering(&model, position_m);
        Self::with_state(model, state)
    }

    pub fn model(&self) -> &VehicleModel {
        &self.model
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    /// Replaces the state (rotor speeds clamped to the model's range, position lifted to
    /// the ground if below it).
    pub fn set_state(&mut self, mut state: State) {
        for r in &mut state.rotor_speeds_radps {
            *r = r.clamp(self.plant.rotor_min_radps, self.plant.rotor_max_radps);
        }
        self.state = state;
        self.on_ground = self.state.position_m.z <= self.ground_height_m;
        self.state.position_m.z = self.state.position_m.z.max(self.ground_height_m);
    }

    /// [m] ENU z of the ground plane.
    pub fn ground_height_m(&self) -> f64 {
        self.ground_height_m
    }

    /// Moves the ground plane to z = `height_m` [m] (ENU); a non-finite height is ignored.
    pub fn set_ground_height_m(&mut self, height_m: f64) {
        if height_m.is_finite() {
            self.ground_height_m = height_m;
            let state = self.state.clone();
            self.set_state(state);
        }
    }

    /// Touching the ground after the last step.
    pub fn on_ground(&self) -> bool {
        self.on_ground
    }

    pub fn battery(&self) -> &Battery {
        &self.battery
    }

    pub fn battery_mut(&mut self) -> &mut Battery {
        &mut self.battery
    }

    /// [m/s²] Mean acceleration over the last step, ENU (zero before the first).
    pub fn acceleration_mps2(&self) -> Vector3<f64> {
        self.acceleration_mps2
    }

    /// [N] Total rotor thrust now, along body z.
    pub fn thrust_n(&self) -> f64 {
        self.state.rotor_speeds_radps.iter().map(|w| self.plant.k_thrust * w * w).sum()
    }

    /// Advances the physics by `dt_s` [s] with rotor speed commands [rad/s] (clamped to the
    /// model's range; a non-finite command stops that motor) in wind `wind_mps` [m/s] ENU
    /// (a non-finite wind counts as calm). A non-positive or non-finite step does nothing.
    /// An empty battery stops every motor. RK4 stays accurate for steps well below the motor
    /// time constant; 1 ms is the reference.
    pub fn step(
        &mut self,
        dt_s: f64,
        rotor_speed_commands_radps: [f64; ROTOR_COUNT],
        wind_mps: Vector3<f64>,
    ) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let p = &self.plant;
        let depleted = self.battery.is_depleted();
        let cmd = Vector4::from_fn(|i, _| {
            let c = rotor_speed_commands_radps[i];
            if c.is_finite() && !depleted {
                c.clamp(p.rotor_min_radps, p.rotor_max_radps)
            } else {
                p.rotor_min_radps
            }
        });
        let wind = if wind_mps.iter().all(|w| w.is_finite()) { wind_mps } else { Vector3::zeros() };

        let s = &self.state;
        let x0 = Rk {
            p: s.position_m,
            v: s.velocity_mps,
            q: *s.attitude.quaternion(),
            w: s.angular_velocity_radps,
            r: Vector4::from(s.rotor_speeds_radps),
        };
        let k1 = p.derivative(&x0, &cmd, &wind);
        let k2 = p.derivative(&x0.plus(&k1, 0.5 * dt_s), &cmd, &wind);
        let k3 = p.derivative(&x0.plus(&k2, 0.5 * dt_s), &cmd, &wind);
        let k4 = p.derivative(&x0.plus(&k3, dt_s), &cmd, &wind);
        let h6 = dt_s / 6.0;
        let x1 = Rk {
            p: x0.p + (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * h6,
            v: x0.v + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * h6,
            q: x0.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * h6,
            w: x0.w + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * h6,
            r: x0.r + (k1.r + (k2.r + k3.r) * 2.0 + k4.r) * h6,
        };

        let velocity_before = s.velocity_mps;
        let mut next = State {
            position_m: x1.p,
            velocity_mps: x1.v,
            attitude: UnitQuaternion::new_normalize(x1.q),
            angular_velocity_radps: x1.w,
            // A rotor within a nano-radian per second of its command is at it: the lag's
            // exponential tail otherwise ends in subnormal numbers (a stopped motor settles on
            // 1e-323 rad/s), which are exact nonsense and make every later step 5× slower.
            rotor_speeds_radps: std::array::from_fn(|i| {
                let r = x1.r[i].clamp(p.rotor_min_radps, p.rotor_max_radps);
                if (r - cmd[i]).abs() < 1e-9 { cmd[i] } else { r }
            }),
        };
        self.on_ground = false;
        if next.position_m.z <= self.ground_height_m {
            // The ground stops downward motion dead (no bounce) and holds the vehicle on it.
            self.on_ground = true;
            next.position_m.z = self.ground_height_m;
            next.velocity_mps.z = next.velocity_mps.z.max(0.0);
            let thrust_n: f64 = next.rotor_speeds_radps.iter().map(|w| p.k_thrust * w * w).sum();
            let lift_n = thrust_n * (next.attitude * Vector3::z()).z;
            if lift_n < self.model.weight_n() {
                // Resting: friction holds it where and how it was, the legs level it.
                next.position_m.x = s.position_m.x;
                next.position_m.y = s.position_m.y;
                next.velocity_mps = Vector3::zeros();
                next.angular_velocity_radps = Vector3::zeros();
                next.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), s.yaw_rad());
            }
        }
        self.acceleration_mps2 = (next.velocity_mps - velocity_before) / dt_s;
        self.battery.step(dt_s, electrical_power_w(&self.model, &next.rotor_speeds_radps));
        self.state = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crazyflie() -> VehicleModel {
        VehicleModel::builtin("crazyflie").unwrap()
    }

    fn no_drag(mut m: VehicleModel) -> VehicleModel {
        m.body_drag_coefficients_n_per_mps = [0.0; 3];
        m
    }

    #[test]
    fn the_exact_hover_speed_holds_position_open_loop() {
        let m = crazyflie();
        let hover = m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::hovering(m, Vector3::new(0.0, 0.0, 1.0));
        for _ in 0..10_000 {
            quad.step(1e-3, [hover; 4], Vector3::zeros());
        }
        let s = quad.state();
        assert!((s.position_m - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-9, "{}", s.position_m);
        assert!(s.angular_velocity_radps.norm() < 1e-12);
        assert!(s.attitude.angle() < 1e-12);
    }

    #[test]
    fn free_fall_follows_half_g_t_squared_then_rests_on_the_ground() {
        let h0 = 10.0;
        let mut quad = Quadrotor::with_state(no_drag(crazyflie()), State::at_rest(Vector3::z() * h0));
        let dt = 1e-3;
        let t_impact = (2.0 * h0 / GRAVITY_MPS2).sqrt();
        let mut t = 0.0;
        for i in 1..=3000 {
            quad.step(dt, [0.0; 4], Vector3::zeros());
            t = i as f64 * dt;
            let z = quad.state().position_m.z;
            assert!(z >= 0.0, "sank to {z} at {t} s");
            if t < t_impact - dt {
                let expected = h0 - 0.5 * GRAVITY_MPS2 * t * t;
                assert!((z - expected).abs() < 1e-9, "z {z} vs {expected} at {t} s");
                assert!(!quad.on_ground());
            } else if t > t_impact + dt {
                assert_eq!(z, 0.0);
                assert_eq!(quad.state().velocity_mps, Vector3::zeros());
                assert!(quad.on_ground());
            }
        }
        assert!(t > t_impact + 1.0);
    }

    #[test]
    fn idle_rotors_on_the_ground_neither_sink_nor_bounce() {
        let m = crazyflie();
        let idle = 0.5 * m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::new(m);
        quad.set_ground_height_m(2.5);
        assert_eq!(quad.state().position_m.z, 2.5);
        for _ in 0..5000 {
            // Uneven idle: torques that would tip a flying vehicle.
            quad.step(1e-3, [idle, idle * 1.1, idle * 0.9, idle], Vector3::new(3.0, 0.0, 0.0));
            let s = quad.state();
            assert_eq!(s.position_m, Vector3::new(0.0, 0.0, 2.5));
            assert_eq!(s.velocity_mps, Vector3::zeros());
            assert!(s.attitude.angle() < 1e-12);
            assert!(quad.on_ground());
        }
    }

    #[test]
    fn a_drop_onto_the_ground_does_not_bounce() {
        let mut quad = Quadrotor::with_state(crazyflie(), State::at_rest(Vector3::z() * 0.5));
        let mut left_ground = false;
        let mut touched = false;
        for _ in 0..2000 {
            quad.step(1e-3, [0.0; 4], Vector3::zeros());
            touched |= quad.on_ground();
            left_ground |= touched && !quad.on_ground();
            assert!(quad.state().velocity_mps.z <= 0.0);
        }
        assert!(touched && !left_ground);
    }

    #[test]
    fn more_thrust_than_weight_lifts_off_the_ground() {
        let m = crazyflie();
        let up = 1.1 * m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::hovering(m, Vector3::zeros());
        for _ in 0..500 {
            quad.step(1e-3, [up; 4], Vector3::zeros());
        }
        assert!(!quad.on_ground());
        assert!(quad.state().position_m.z > 0.01);
    }

    #[test]
    fn motors_lag_their_commands_with_the_model_time_constant() {
        let m = crazyflie();
        let tau = m.motor_time_constant_s;
        let mut quad = Quadrotor::hovering(m.clone(), Vector3::z() * 100.0);
        let w0 = m.hover_rotor_speed_radps();
        let w1 = 2400.0;
        let steps = (tau / 1e-4).round() as usize;
        for _ in 0..steps {
            quad.step(1e-4, [w1; 4], Vector3::zeros());
        }
        // After one time constant: 1 − 1/e of the way.
        let expected = w1 + (w0 - w1) * (-1.0f64).exp();
        let actual = quad.state().rotor_speeds_radps[0];
        assert!((actual - expected).abs() < 1e-6, "{actual} vs {expected}");
    }

    #[test]
    fn differential_thrust_rolls_pitches_and_yaws_the_right_way() {
        let m = crazyflie();
        let h = m.hover_rotor_speed_radps();
        let (hi, lo) = (h * 1.05, h * 0.95);
        // Order: front right, rear left, front left, rear right.
        let cases = [
            // Left rotors faster: +x torque in FLU, which lifts the left side.
            ([lo, hi, hi, lo], Vector3::x()),
            // Rear rotors faster: pitch nose down, which is +y in FLU.
            ([lo, hi, lo, hi], Vector3::y()),
            // Clockwise rotors (2, 3) faster: the body yaws counter-clockwise, +z.
            ([lo, lo, hi, hi], Vector3::z()),
        ];
        for (cmd, axis) in cases {
            let mut quad = Quadrotor::with_state(
                m.clone(),
                State { rotor_speeds_radps: cmd, ..State::at_rest(Vector3::z() * 100.0) },
            );
            quad.step(1e-3, cmd, Vector3::zeros());
            let w = quad.state().angular_velocity_radps;
            assert!(w.dot(&axis) > 0.0, "{cmd:?}: {w}");
            assert!((w - axis * w.dot(&axis)).norm() < 1e-9 * w.norm().max(1.0), "{cmd:?}: {w}");
        }
    }

    #[test]
    fn torque_free_spin_conserves_angular_momentum_and_energy() {
        let mut m = no_drag(crazyflie());
        // Three distinct moments make the motion non-trivial (and the middle axis unstable).
        m.inertia_diagonal_kg_m2 = [1.0e-5, 1.6e-5, 2.2e-5];
        let j = m.inertia_kg_m2();
        let state = State {
            angular_velocity_radps: Vector3::new(3.0, 0.2, 1.5),
            ..State::at_rest(Vector3::z() * 1000.0)
        };
        let mut quad = Quadrotor::with_state(m, state);
        let momentum = |s: &State| s.attitude * (j * s.angular_velocity_radps);
        let energy = |s: &State| 0.5 * s.angular_velocity_radps.dot(&(j * s.angular_velocity_radps));
        let (l0, e0) = (momentum(quad.state()), energy(quad.state()));
        for _ in 0..5000 {
            quad.step(1e-3, [0.0; 4], Vector3::zeros());
        }
        let (l1, e1) = (momentum(quad.state()), energy(quad.state()));
        assert!((l1 - l0).norm() / l0.norm() < 1e-8, "L {l0} → {l1}");
        assert!((e1 - e0).abs() / e0 < 1e-8, "E {e0} → {e1}");
        assert!((quad.state().attitude.quaternion().norm() - 1.0).abs() < 1e-12);
    }

    /// Final position after 0.4 s of an open-loop manoeuvre (lag, drag, rotation, wind).
    fn manoeuvre(dt_s: f64) -> Vector3<f64> {
        let m = crazyflie();
        let h = m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::with_state(
            m,
            State {
                velocity_mps: Vector3::new(1.0, -0.5, 0.3),
                angular_velocity_radps: Vector3::new(0.5, -1.0, 2.0),
                ..State::hovering(&crazyflie(), Vector3::z() * 10.0)
            },
        );
        let cmd = [h * 1.02, h * 0.97, h * 1.01, h * 0.99];
        let steps = (0.4 / dt_s).round() as usize;
        for _ in 0..steps {
            quad.step(dt_s, cmd, Vector3::new(2.0, 1.0, 0.0));
        }
        quad.state().position_m
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        let reference = manoeuvre(1.0 / 16_000.0);
        // Steps well below the 5 ms motor time constant, where the error is asymptotic.
        let e_coarse = (manoeuvre(2e-3) - reference).norm();
        let e_fine = (manoeuvre(1e-3) - reference).norm();
        let ratio = e_coarse / e_fine;
        println!("RK4: error {e_coarse:.3e} m at 2 ms, {e_fine:.3e} m at 1 ms, ratio {ratio:.2}");
        assert!((12.0..20.0).contains(&ratio), "error ratio {ratio} ({e_coarse} / {e_fine})");
    }

    #[test]
    fn bad_inputs_do_no_harm() {
        let m = crazyflie();
        let h = m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::hovering(m, Vector3::z());
        let before = quad.state().clone();
        quad.step(f64::NAN, [h; 4], Vector3::zeros());
        quad.step(-1e-3, [h; 4], Vector3::zeros());
        assert_eq!(quad.state(), &before);
        quad.step(1e-3, [f64::NAN, f64::INFINITY, -5.0, 1e9], Vector3::new(f64::NAN, 0.0, 0.0));
        assert!(quad.state().is_finite());
        assert!(quad.state().rotor_speeds_radps.iter().all(|w| (0.0..=2500.0).contains(w)));
    }

    #[test]
    fn an_empty_battery_stops_the_motors() {
        let m = crazyflie();
        let h = m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::hovering(m, Vector3::z() * 5.0);
        let capacity = quad.battery().model().capacity_mah;
        let mut full = quad.battery().clone();
        full.step(3600.0 * capacity, 1e6); // drain it completely
        *quad.battery_mut() = full;
        for _ in 0..100 {
            quad.step(1e-3, [h; 4], Vector3::zeros());
        }
        assert!(quad.state().rotor_speeds_radps[0] < 0.5 * h);
        assert!(quad.state().velocity_mps.z < 0.0);
    }

    #[test]
    fn stopped_motors_stop_exactly() {
        // The lag's tail must end at the command, not in subnormal numbers.
        let m = crazyflie();
        let mut quad = Quadrotor::hovering(m, Vector3::z() * 1000.0);
        for _ in 0..2000 {
            quad.step(1e-3, [0.0; 4], Vector3::zeros());
        }
        assert_eq!(quad.state().rotor_speeds_radps, [0.0; 4]);
    }

    #[test]
    fn hover_drains_the_battery() {
        let m = crazyflie();
        let h = m.hover_rotor_speed_radps();
        let mut quad = Quadrotor::hovering(m, Vector3::z());
        let mut last = quad.battery().state_of_charge();
        for _ in 0..1000 {
            quad.step(1e-3, [h; 4], Vector3::zeros());
            let soc = quad.battery().state_of_charge();
            assert!(soc < last);
            last = soc;
        }
    }
}
