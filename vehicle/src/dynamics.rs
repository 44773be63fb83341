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

use crate::battery::Battery;
use crate::model::{GRAVITY_MPS2, ROTOR_COUNT, VehicleModel};
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};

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

/// The model's numbers in the form the derivative needs, computed once: everything the
/// derivative multiplies by is folded into as few constants as possible (mass and inertia
/// inverses into the force and torque coefficients), since it runs four times a step.
#[derive(Debug, Clone)]
struct Plant {
    k_thrust: f64,
    /// [N/(rad/s)² / kg] k_thrust / m: acceleration along body z per unit ω².
    k_thrust_per_kg: f64,
    /// Angular acceleration about body x, y, z per unit ω² of a rotor [1/(rad/s)² · rad/s²]:
    /// |y|·k_thrust, |x|·k_thrust and k_drag over the principal moment. In the X every rotor
    /// has the same |x|, |y| and |k_drag| and only the signs differ (see [`VehicleModel::rotors`]),
    /// so each torque is one such factor times sums and differences of the squared speeds.
    roll_per_sq: f64,
    pitch_per_sq: f64,
    yaw_per_sq: f64,
    /// The gyroscopic term −J⁻¹·(ω × Jω) per axis is gyro·(ω_y·ω_z, ω_z·ω_x, ω_x·ω_y), with
    /// gyro = ((J_y − J_z)/J_x, (J_z − J_x)/J_y, (J_x − J_y)/J_z).
    gyro: Vector3<f64>,
    /// [1/s]
    motor_rate: f64,
    rotor_min_radps: f64,
    rotor_max_radps: f64,
    /// [1/s] Airframe drag over mass, body axes.
    drag_per_kg: Vector3<f64>,
    /// The same drag about x and y (every built-in model): the drag is then
    /// d_xy·v_air + (d_z − d_xy)·(z_b·v_air)·z_b in the world frame, which needs only body z.
    drag_axisymmetric: bool,
    /// [W/(rad/s)³] k_drag / propulsion efficiency: electrical power per unit |ω|³.
    electrical_per_cube: f64,
    /// [W] Avionics load.
    avionics_w: f64,
}

impl Plant {
    fn new(model: &VehicleModel) -> Self {
        let rotors = model.rotors();
        let [jx, jy, jz] = model.inertia_diagonal_kg_m2;
        let mass_inv = 1.0 / model.mass_kg;
        let k_thrust = model.thrust_coefficient_n_per_radps2;
        let k_drag = model.drag_torque_coefficient_nm_per_radps2;
        Plant {
            k_thrust,
            k_thrust_per_kg: k_thrust * mass_inv,
            // The magnitudes from rotor 2 (front left, clockwise): its x, y and spin are positive.
            roll_per_sq: rotors[2].position_m.y * k_thrust / jx,
            pitch_per_sq: rotors[2].position_m.x * k_thrust / jy,
            yaw_per_sq: rotors[2].yaw_torque_sign * k_drag / jz,
            gyro: Vector3::new((jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz),
            motor_rate: 1.0 / model.motor_time_constant_s,
            rotor_min_radps: model.rotor_speed_min_radps,
            rotor_max_radps: model.rotor_speed_max_radps,
            drag_per_kg: Vector3::from(model.body_drag_coefficients_n_per_mps) * mass_inv,
            drag_axisymmetric: model.body_drag_coefficients_n_per_mps[0]
                == model.body_drag_coefficients_n_per_mps[1],
            electrical_per_cube: k_drag / model.battery.propulsion_efficiency,
            avionics_w: model.battery.avionics_power_w,
        }
    }

    /// The time derivative of `x` with the rotors at `rotor_speeds` and wind `wind` (ENU).
    ///
    /// Written out in scalars: the rotation matrix of `x.q` normalised (mid-step
    /// quaternions drift off the unit sphere; the rotation they stand for is that of the
    /// normalised one, and dividing by |q|² is cheaper than normalising first), of which
    /// an axisymmetric airframe needs body z only; drag and thrust per unit mass; and the
    /// rotor torques as fixed linear combinations of the squared rotor speeds.
    #[inline(always)]
    fn derivative(&self, x: &Rk, rotor_speeds: &Vector4<f64>, wind: &Vector3<f64>) -> Rk {
        let (w, i, j, k) = (x.q.w, x.q.i, x.q.j, x.q.k);
        let s = 2.0 / (w * w + i * i + j * j + k * k);
        let (ii, jj, ik, jk, wi, wj) = (s * i * i, s * j * j, s * i * k, s * j * k, s * w * i, s * w * j);
        // Body z in the world frame: the third column of the rotation matrix.
        let (r02, r12, r22) = (ik + wj, jk - wi, 1.0 - ii - jj);

        let sq = rotor_speeds.component_mul(rotor_speeds);
        // Rotors 0 front right, 1 rear left, 2 front left, 3 rear right: the left pair (1, 2)
        // rolls +x, the rear pair (1, 3) pitches +y, the clockwise pair (2, 3) yaws +z.
        let (front_right_rear_left, front_left_rear_right) = (sq.x + sq.y, sq.z + sq.w);
        let sq_sum = front_right_rear_left + front_left_rear_right;
        let thrust_per_kg = self.k_thrust_per_kg * sq_sum;
        let roll_sq = (sq.y + sq.z) - (sq.x + sq.w);
        let pitch_sq = (sq.y + sq.w) - (sq.x + sq.z);
        let yaw_sq = front_left_rear_right - front_right_rear_left;

        let (ax, ay, az) = (x.v.x - wind.x, x.v.y - wind.y, x.v.z - wind.z);
        let d = &self.drag_per_kg;
        let accel = if self.drag_axisymmetric {
            // R·diag(d)·Rᵀ = d_xy·I + (d_z − d_xy)·z_b·z_bᵀ for a rotation R.
            let along_z = r02 * ax + r12 * ay + r22 * az;
            let f = thrust_per_kg - (d.z - d.x) * along_z;
            Vector3::new(r02 * f - d.x * ax, r12 * f - d.x * ay, r22 * f - d.x * az - GRAVITY_MPS2)
        } else {
            let kk = s * k * k;
            let (ij, wk) = (s * i * j, s * w * k);
            let (r00, r01) = (1.0 - jj - kk, ij - wk);
            let (r10, r11) = (ij + wk, 1.0 - ii - kk);
            let (r20, r21) = (ik - wj, jk + wi);
            // Airspeed in the body frame, Rᵀ·(v − wind).
            let bx = r00 * ax + r10 * ay + r20 * az;
            let by = r01 * ax + r11 * ay + r21 * az;
            let bz = r02 * ax + r12 * ay + r22 * az;
            // Force per unit mass in the body frame: thrust along z, drag against the airspeed.
            let (fx, fy, fz) = (-d.x * bx, -d.y * by, thrust_per_kg - d.z * bz);
            Vector3::new(
                r00 * fx + r01 * fy + r02 * fz,
                r10 * fx + r11 * fy + r12 * fz,
                r20 * fx + r21 * fy + r22 * fz - GRAVITY_MPS2,
            )
        };

        let (ox, oy, oz) = (x.w.x, x.w.y, x.w.z);
        let g = &self.gyro;
        let w_dot = Vector3::new(
            self.roll_per_sq * roll_sq + g.x * oy * oz,
            self.pitch_per_sq * pitch_sq + g.y * oz * ox,
            self.yaw_per_sq * yaw_sq + g.z * ox * oy,
        );

        // q̇ = ½·q ⊗ (0, ω).
        let (hx, hy, hz) = (0.5 * ox, 0.5 * oy, 0.5 * oz);
        let q_dot = Quaternion::new(
            -(i * hx + j * hy + k * hz),
            w * hx + j * hz - k * hy,
            w * hy + k * hx - i * hz,
            w * hz + i * hy - j * hx,
        );
        Rk { v: accel, q: q_dot, w: w_dot }
    }

    /// [W] What the battery supplies with the rotors at `speeds`, as
    /// [`crate::battery::electrical_power_w`] computes it (the constants folded).
    fn electrical_power_w(&self, speeds: &[f64; ROTOR_COUNT]) -> f64 {
        let cubes: f64 = speeds.iter().map(|w| w.abs() * w * w).sum();
        self.electrical_per_cube * cubes + self.avionics_w
    }
}

/// `x` limited to [lo, hi] as [`f64::clamp`] does (NaN stays NaN), without its check that
/// lo ≤ hi, which the model's validation already made: this runs in every step.
#[inline(always)]
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
}

/// 1/√x, for the renormalisation of a quaternion RK4 kept within rounding of unit length.
///
/// RK4 on q̇ = ½·q ⊗ (0, ω) moves |q|² off 1 by about (h·|ω|)⁶ a step, far below 1e-9, where
/// 1 − ε/2 is 1/√(1 + ε) to within ⅜ε² < 4e-19 (below the rounding of the result). It takes a
/// multiplication where the square root and division take the longest latencies of the step.
/// Anything farther off gets the exact form.
#[inline(always)]
fn inverse_sqrt_near_one(x: f64) -> f64 {
    let excess = x - 1.0;
    if excess.abs() < 1e-9 { 1.0 - 0.5 * excess } else { 1.0 / x.sqrt() }
}

/// The part of the state RK4 evaluates the derivative on, as plain vectors that add and
/// scale. Position and rotor speeds are integrated by the same RK4 in closed form (see
/// [`Quadrotor::step`]): nothing depends on position, and the motor lag is linear.
#[derive(Debug, Clone, Copy)]
struct Rk {
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
}

impl Rk {
    #[inline(always)]
    fn plus(&self, d: &Rk, h: f64) -> Rk {
        Rk { v: self.v + d.v * h, q: self.q + d.q * h, w: self.w + d.w * h }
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
                clamp(c, p.rotor_min_radps, p.rotor_max_radps)
            } else {
                p.rotor_min_radps
            }
        });
        let wind = if wind_mps.iter().all(|w| w.is_finite()) { wind_mps } else { Vector3::zeros() };

        let s = &self.state;
        let x0 = Rk { v: s.velocity_mps, q: *s.attitude.quaternion(), w: s.angular_velocity_radps };
        let r0 = Vector4::from(s.rotor_speeds_radps);
        let h = dt_s;
        // Classic RK4 on ṙ = (cmd − r)/τ gives every stage's rotor speeds as r0 + c·(cmd − r0)
        // with c a polynomial in h/τ (the stages of RK4 on a linear equation): c₂ = h/2τ,
        // c₃ = c₂·(1 − c₂), c₄ = 2c₂·(1 − c₃), and the step's own (c₂/3)·(6 − 2c₂ − 2c₃ − c₄).
        let lag = cmd - r0;
        let c2 = 0.5 * h * p.motor_rate;
        let c3 = c2 * (1.0 - c2);
        let c4 = 2.0 * c2 * (1.0 - c3);
        let c_step = c2 * (1.0 / 3.0) * (6.0 - 2.0 * c2 - 2.0 * c3 - c4);

        let k1 = p.derivative(&x0, &r0, &wind);
        let k2 = p.derivative(&x0.plus(&k1, 0.5 * h), &(r0 + lag * c2), &wind);
        let k3 = p.derivative(&x0.plus(&k2, 0.5 * h), &(r0 + lag * c3), &wind);
        let k4 = p.derivative(&x0.plus(&k3, h), &(r0 + lag * c4), &wind);
        let h6 = h / 6.0;
        // ṗ = v: the stages' velocities are v0 + (h/2)·k1, v0 + (h/2)·k2, v0 + h·k3, so
        // RK4's weighted sum of them is 6·v0 + h·(k1 + k2 + k3) in v.
        let p1 = s.position_m + (x0.v + (k1.v + k2.v + k3.v) * h6) * h;
        let x1 = Rk {
            v: x0.v + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * h6,
            q: x0.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * h6,
            w: x0.w + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * h6,
        };
        let r1 = r0 + lag * c_step;

        let velocity_before = s.velocity_mps;
        let mut next = State {
            position_m: p1,
            velocity_mps: x1.v,
            attitude: UnitQuaternion::new_unchecked(x1.q * inverse_sqrt_near_one(x1.q.norm_squared())),
            angular_velocity_radps: x1.w,
            // A rotor within a nano-radian per second of its command is at it: the lag's
            // exponential tail otherwise ends in subnormal numbers (a stopped motor settles on
            // 1e-323 rad/s), which are exact nonsense and make every later step 5× slower.
            rotor_speeds_radps: std::array::from_fn(|i| {
                let r = clamp(r1[i], p.rotor_min_radps, p.rotor_max_radps);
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
        self.acceleration_mps2 = (next.velocity_mps - velocity_before) * (1.0 / dt_s);
        self.battery.step(dt_s, p.electrical_power_w(&next.rotor_speeds_radps));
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
    fn the_axisymmetric_drag_shortcut_is_the_full_rotation() {
        let fast = Plant::new(&crazyflie());
        assert!(fast.drag_axisymmetric);
        let full = Plant { drag_axisymmetric: false, ..fast.clone() };
        // Off the unit sphere, as mid-step quaternions are.
        let x = Rk {
            v: Vector3::new(1.0, -2.0, 0.5),
            q: Quaternion::new(0.9, 0.1, -0.3, 0.2),
            w: Vector3::new(0.3, -0.2, 1.0),
        };
        let rotors = Vector4::new(1700.0, 1800.0, 1750.0, 1900.0);
        let wind = Vector3::new(2.0, 1.0, -0.5);
        let (a, b) = (fast.derivative(&x, &rotors, &wind), full.derivative(&x, &rotors, &wind));
        assert!((a.v - b.v).norm() < 1e-14 * b.v.norm(), "{} vs {}", a.v, b.v);
        assert_eq!((a.q, a.w), (b.q, b.w));
    }

    #[test]
    fn the_torques_are_the_sums_over_every_rotor_of_its_lever_and_spin() {
        // Independently of the sign pattern the derivative folds: τ = Σ r_i × f_i + drag.
        let m = crazyflie();
        let plant = Plant::new(&m);
        let rotors = Vector4::new(1700.0, 1800.0, 1750.0, 1900.0);
        let x = Rk { v: Vector3::zeros(), q: Quaternion::identity(), w: Vector3::zeros() };
        let w_dot = plant.derivative(&x, &rotors, &Vector3::zeros()).w;
        let mut torque = Vector3::zeros();
        for (rotor, &speed) in m.rotors().iter().zip(rotors.iter()) {
            let thrust = Vector3::z() * m.rotor_thrust_n(speed);
            let drag_torque = rotor.yaw_torque_sign * m.drag_torque_coefficient_nm_per_radps2 * speed * speed;
            torque += rotor.position_m.cross(&thrust) + Vector3::z() * drag_torque;
        }
        let expected = m.inertia_kg_m2().try_inverse().unwrap() * torque;
        assert!((w_dot - expected).norm() < 1e-12 * expected.norm(), "{w_dot} vs {expected}");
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
