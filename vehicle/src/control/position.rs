//! The position loop: the paper's tracking controller TT (eq. 9),
//! a_cmd = a_ff + k_p·(p_des − p) + k_d·(v_des − v), per axis.
//!
//! Written as a cascade that is identical to the PD law while no limit is active:
//! v_dem = v_des + (k_p/k_d)·(p_des − p), a_cmd = a_ff + k_d·(v_dem − v). The form exposes
//! the velocity the law is asking for, so a speed limit is a clamp on v_dem, which keeps a
//! large position step from turning into a dangerous speed. An optional integral term
//! (off by default, as in the paper) removes steady offsets such as those of a constant wind.
//! The commanded acceleration is then held to PX4's acceleration limits (horizontal norm
//! `MPC_ACC_HOR`, up `MPC_ACC_UP_MAX`, down `MPC_ACC_DOWN_MAX`, gravity excluded), and tilt
//! and thrust limits shape it last: the vertical part has priority, and the horizontal part
//! is cut to what the tilt limit and the remaining thrust allow.

use super::{AxisSetpoint, Setpoint};
use crate::dynamics::State;
use crate::model::{GRAVITY_MPS2, VehicleModel};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// Gains of the PD (+ optional I) law, horizontal (x, y) and vertical (z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionGains {
    /// [1/s²] k_p horizontal.
    pub kp_xy_per_s2: f64,
    /// [1/s] k_d horizontal.
    pub kd_xy_per_s: f64,
    /// [1/s²] k_p vertical.
    pub kp_z_per_s2: f64,
    /// [1/s] k_d vertical.
    pub kd_z_per_s: f64,
    /// [1/s³] Integral gain horizontal (0: the paper's law).
    pub ki_xy_per_s3: f64,
    /// [1/s³] Integral gain vertical.
    pub ki_z_per_s3: f64,
    /// [m/s²] Bound on each axis's integral contribution (anti-windup).
    pub integral_limit_mps2: f64,
}

impl Default for PositionGains {
    /// Horizontal ω_n = 5 rad/s, vertical 6 rad/s, both ζ = 1: no overshoot on steps, about
    /// a fifth of the attitude loop's bandwidth, and stiff enough that trajectory-tracking
    /// errors from motor and attitude lag stay at millimetres.
    fn default() -> Self {
        PositionGains {
            kp_xy_per_s2: 25.0,
            kd_xy_per_s: 10.0,
            kp_z_per_s2: 36.0,
            kd_z_per_s: 12.0,
            ki_xy_per_s3: 0.0,
            ki_z_per_s3: 0.0,
            integral_limit_mps2: 2.0,
        }
    }
}

/// Speed, tilt and thrust limits: [`rendezvous_common::model::ControlLimits`], which the
/// ground plans within too.
pub use rendezvous_common::model::ControlLimits as Limits;

/// The position loop of one vehicle.
#[derive(Debug, Clone)]
pub struct PositionController {
    gains: PositionGains,
    limits: Limits,
    /// [1/s] k_p/k_d per axis, computed once.
    kp_over_kd: Vector3<f64>,
    /// [1/s] k_d per axis.
    kd: Vector3<f64>,
    /// [1/s³] k_i per axis.
    ki: Vector3<f64>,
    /// [1/s] Body drag over mass, for the feedforward; zero when it is off.
    drag_per_kg: Vector3<f64>,
    /// The same drag about body x and y (every built-in model): the drag in the world frame
    /// is then d_xy·v + (d_z − d_xy)·(z_b·v)·z_b, which needs body z only.
    drag_axisymmetric: bool,
    /// [m/s²] The collective acceleration the limits allow.
    max_collective_accel_mps2: f64,
    /// tan of the tilt limit, computed once.
    tan_max_tilt: f64,
    /// [m/s²] Integral contribution per axis.
    integral_mps2: Vector3<f64>,
}

impl PositionController {
    /// With `drag_feedforward`, the drag the model predicts at the velocity setpoint is
    /// added to the acceleration, so the feedback does not have to find it as an error.
    pub fn new(model: &VehicleModel, gains: PositionGains, limits: Limits, drag_feedforward: bool) -> Self {
        let g = &gains;
        let kp = Vector3::new(g.kp_xy_per_s2, g.kp_xy_per_s2, g.kp_z_per_s2);
        let kd = Vector3::new(g.kd_xy_per_s, g.kd_xy_per_s, g.kd_z_per_s);
        PositionController {
            gains,
            limits,
            kp_over_kd: kp.component_div(&kd),
            kd,
            ki: Vector3::new(g.ki_xy_per_s3, g.ki_xy_per_s3, g.ki_z_per_s3),
            drag_per_kg: if drag_feedforward {
                Vector3::from(model.body_drag_coefficients_n_per_mps) / model.mass_kg
            } else {
                Vector3::zeros()
            },
            drag_axisymmetric: model.body_drag_coefficients_n_per_mps[0]
                == model.body_drag_coefficients_n_per_mps[1],
            max_collective_accel_mps2: limits.max_thrust_fraction * model.max_thrust_n() / model.mass_kg,
            tan_max_tilt: limits.max_tilt_rad.tan(),
            integral_mps2: Vector3::zeros(),
        }
    }

    pub fn gains(&self) -> &PositionGains {
        &self.gains
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Forgets the integral.
    pub fn reset(&mut self) {
        self.integral_mps2 = Vector3::zeros();
    }

    /// [m/s²] The integral contribution now, ENU.
    pub fn integral_mps2(&self) -> Vector3<f64> {
        self.integral_mps2
    }

    /// [m/s²] The commanded acceleration (ENU, gravity not included) for `setpoint`,
    /// after speed, tilt and thrust limits; `dt_s` [s] advances the integral.
    pub fn update(&mut self, state: &State, setpoint: &Setpoint, dt_s: f64) -> Vector3<f64> {
        let limit = self.gains.integral_limit_mps2;
        let dt_s = if dt_s.is_finite() && dt_s > 0.0 { dt_s } else { 0.0 };

        let mut v_dem = Vector3::zeros();
        let mut a_ff = Vector3::zeros();
        let mut v_ff = Vector3::zeros();
        // Velocity feedback only where a position or a velocity is asked for: an
        // acceleration-only axis gets exactly its acceleration, as PX4 applies it.
        let mut fed_back = [true; 3];
        for i in 0..3 {
            let axis: AxisSetpoint = setpoint.axis(i);
            v_ff[i] = axis.velocity_mps.unwrap_or(0.0);
            a_ff[i] = axis.acceleration_mps2.unwrap_or(0.0);
            v_dem[i] = v_ff[i];
            match axis.position_m {
                Some(p_des) => {
                    let e_p = p_des - state.position_m[i];
                    v_dem[i] += self.kp_over_kd[i] * e_p;
                    // Without an integral gain the integral stays at zero: skip its update.
                    if self.ki[i] != 0.0 {
                        self.integral_mps2[i] =
                            (self.integral_mps2[i] + self.ki[i] * e_p * dt_s).clamp(-limit, limit);
                    }
                }
                // No position for this axis: its integral means nothing any more.
                None => {
                    self.integral_mps2[i] = 0.0;
                    fed_back[i] = axis.velocity_mps.is_some();
                }
            }
        }

        // Speed limits on what the law demands.
        let l = &self.limits;
        // Compared squared: the square root is only needed when the limit bites.
        let speed_xy_sq = v_dem.x * v_dem.x + v_dem.y * v_dem.y;
        if speed_xy_sq > l.max_speed_xy_mps * l.max_speed_xy_mps {
            let s = scale_to_norm(speed_xy_sq, l.max_speed_xy_mps);
            v_dem.x *= s;
            v_dem.y *= s;
        }
        v_dem.z = clamp(v_dem.z, -l.max_speed_down_mps, l.max_speed_up_mps);

        let mut damping = self.kd.component_mul(&(v_dem - state.velocity_mps));
        for i in 0..3 {
            if !fed_back[i] {
                damping[i] = 0.0;
            }
        }
        let mut a_cmd = a_ff + damping + self.integral_mps2;
        if self.drag_per_kg != Vector3::zeros() && v_ff != Vector3::zeros() {
            a_cmd += self.drag_feedforward(&state.attitude, &v_ff);
        }
        self.limit(self.limit_acceleration(a_cmd))
    }

    /// The acceleration limits: the horizontal part shortened to its norm limit (keeping its
    /// direction), the vertical part clamped between the down and up limits.
    fn limit_acceleration(&self, mut a_cmd: Vector3<f64>) -> Vector3<f64> {
        let l = &self.limits;
        let n_sq = a_cmd.x * a_cmd.x + a_cmd.y * a_cmd.y;
        if n_sq > l.max_accel_xy_mps2 * l.max_accel_xy_mps2 {
            let s = scale_to_norm(n_sq, l.max_accel_xy_mps2);
            a_cmd.x *= s;
            a_cmd.y *= s;
        }
        a_cmd.z = clamp(a_cmd.z, -l.max_accel_down_mps2, l.max_accel_up_mps2);
        a_cmd
    }

    /// [m/s²] The drag acceleration the model predicts at `v_ff` [m/s] flying at `q`, ENU:
    /// R·diag(d)·Rᵀ·v over the mass.
    fn drag_feedforward(&self, q: &UnitQuaternion<f64>, v_ff: &Vector3<f64>) -> Vector3<f64> {
        let d = &self.drag_per_kg;
        if self.drag_axisymmetric {
            let z_b = super::body_z(q);
            v_ff * d.x + z_b * ((d.z - d.x) * z_b.dot(v_ff))
        } else {
            q.transform_vector(&d.component_mul(&q.inverse_transform_vector(v_ff)))
        }
    }

    /// Vertical first (collective between its bounds), then the horizontal part cut to the
    /// tilt limit and to the thrust left over.
    fn limit(&self, a_cmd: Vector3<f64>) -> Vector3<f64> {
        let l = &self.limits;
        let a_max = self.max_collective_accel_mps2;
        let a_up = clamp(a_cmd.z + GRAVITY_MPS2, l.min_collective_accel_mps2.min(a_max), a_max);
        let by_tilt = a_up * self.tan_max_tilt;
        let thrust_left_sq = (a_max * a_max - a_up * a_up).max(0.0);
        let mut h = Vector2::new(a_cmd.x, a_cmd.y);
        let n_sq = h.norm_squared();
        if !n_sq.is_finite() {
            h = Vector2::zeros();
        } else if n_sq > by_tilt * by_tilt || n_sq > thrust_left_sq {
            // Compared squared first: the square roots are only needed when a limit bites.
            h *= scale_to_norm(n_sq, by_tilt.min(thrust_left_sq.sqrt()));
        }
        Vector3::new(h.x, h.y, a_up - GRAVITY_MPS2)
    }
}

/// The factor max_norm/√norm_sq that shortens a vector of squared norm `norm_sq` to `max_norm`.
///
/// Out of line and cold: otherwise the compiler works the square root and the division out
/// on every update, limit or not, and the update waits for both.
#[cold]
#[inline(never)]
fn scale_to_norm(norm_sq: f64, max_norm: f64) -> f64 {
    max_norm / norm_sq.sqrt()
}

/// `x` limited to [lo, hi] (lo ≤ hi; NaN stays NaN), without [`f64::clamp`]'s check of the
/// bounds on every update: the configuration's validation orders them.
#[inline(always)]
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controller() -> PositionController {
        let m = VehicleModel::builtin("crazyflie").unwrap();
        PositionController::new(&m, PositionGains::default(), Limits::default(), false)
    }

    #[test]
    fn unlimited_it_is_the_papers_pd_law() {
        let mut c = controller();
        let state = State {
            velocity_mps: Vector3::new(0.1, -0.2, 0.05),
            ..State::at_rest(Vector3::new(1.0, 2.0, 3.0))
        };
        let p_des = Vector3::new(1.05, 1.98, 3.01);
        let v_des = Vector3::new(0.2, -0.1, 0.0);
        let a_ff = Vector3::new(0.3, 0.1, -0.2);
        let sp = Setpoint::trajectory(p_des, v_des, a_ff, 0.0);
        let a = c.update(&state, &sp, 1e-3);
        let g = PositionGains::default();
        let kp = Vector3::new(g.kp_xy_per_s2, g.kp_xy_per_s2, g.kp_z_per_s2);
        let kd = Vector3::new(g.kd_xy_per_s, g.kd_xy_per_s, g.kd_z_per_s);
        let expected = a_ff
            + kp.component_mul(&(p_des - state.position_m))
            + kd.component_mul(&(v_des - state.velocity_mps));
        assert!((a - expected).norm() < 1e-12, "{a} vs {expected}");
    }

    #[test]
    fn limits_hold_for_any_demand() {
        let mut c = controller();
        let l = Limits::default();
        let state = State::at_rest(Vector3::zeros());
        for target in [
            Vector3::new(1e3, 0.0, 0.0),
            Vector3::new(-1e3, 1e3, 1e3),
            Vector3::new(0.0, 0.0, -1e3),
            Vector3::new(5.0, 5.0, -1e3),
        ] {
            let a = c.update(&state, &Setpoint::hold(target, 0.0), 1e-3);
            let up = a.z + GRAVITY_MPS2;
            assert!(up >= l.min_collective_accel_mps2 - 1e-12, "{a}");
            let tilt = a.xy().norm().atan2(up);
            assert!(tilt <= l.max_tilt_rad + 1e-12, "tilt {tilt} for {target}");
            assert!(a.norm() <= c.max_collective_accel_mps2 + 1e-9);
            assert!(a.xy().norm() <= l.max_accel_xy_mps2 + 1e-12, "{a}");
            assert!(a.z <= l.max_accel_up_mps2 + 1e-12 && a.z >= -l.max_accel_down_mps2 - 1e-12, "{a}");
        }
        // The speed limit: a far target asks for no more than the speed limit's worth.
        let a = c.update(&state, &Setpoint::hold(Vector3::new(0.0, 1e3, 0.0), 0.0), 1e-3);
        assert!(a.y <= PositionGains::default().kd_xy_per_s * l.max_speed_xy_mps + 1e-12);
    }

    #[test]
    fn the_acceleration_limits_bound_the_command_and_keep_its_direction() {
        let limits = Limits {
            max_accel_xy_mps2: 2.5,
            max_accel_up_mps2: 3.5,
            max_accel_down_mps2: 2.0,
            // Loose, so that only the acceleration limits act.
            max_speed_xy_mps: 100.0,
            max_speed_up_mps: 100.0,
            max_speed_down_mps: 100.0,
            ..Limits::default()
        };
        let m = VehicleModel::builtin("crazyflie").unwrap();
        let mut c = PositionController::new(&m, PositionGains::default(), limits, false);
        let state = State::at_rest(Vector3::zeros());
        // Feedforward only, at the target with no velocity error: the command is a_ff itself.
        let demand = |a_ff: Vector3<f64>| Setpoint::trajectory(Vector3::zeros(), Vector3::zeros(), a_ff, 0.0);
        // Horizontal 3-4-5 triangle of norm 10, upward 8: cut to 2.5 along (0.6, 0.8), up 3.5.
        let a = c.update(&state, &demand(Vector3::new(6.0, 8.0, 8.0)), 1e-3);
        assert!((a.x - 1.5).abs() < 1e-12 && (a.y - 2.0).abs() < 1e-12, "{a}");
        assert!((a.z - 3.5).abs() < 1e-12, "{a}");
        // Downward beyond the limit: −2.0.
        let a = c.update(&state, &demand(Vector3::new(0.0, 0.0, -7.0)), 1e-3);
        assert!((a.z + 2.0).abs() < 1e-12, "{a}");
        // Within every limit: untouched.
        let inside = Vector3::new(1.0, -1.2, -1.9);
        let a = c.update(&state, &demand(inside), 1e-3);
        assert!((a - inside).norm() < 1e-12, "{a}");
        // Feedback counts too: a far position target asks for no more than the limits.
        let a = c.update(&state, &Setpoint::hold(Vector3::new(1e3, -1e3, 1e3), 0.0), 1e-3);
        assert!(a.xy().norm() <= 2.5 + 1e-12 && a.z <= 3.5 + 1e-12, "{a}");
    }

    #[test]
    fn a_velocity_only_axis_has_no_position_gain() {
        let mut c = controller();
        let state = State::at_rest(Vector3::new(10.0, -4.0, 2.0));
        let sp = Setpoint {
            // Small enough that k_d·v stays within the acceleration limit.
            velocity_mps: [Some(0.2), None, None],
            position_m: [None, None, Some(2.0)],
            ..Default::default()
        };
        let a = c.update(&state, &sp, 1e-3);
        let g = PositionGains::default();
        assert!((a.x - g.kd_xy_per_s * 0.2).abs() < 1e-12);
        assert_eq!(a.y, 0.0);
        assert!(a.z.abs() < 1e-12);
    }

    #[test]
    fn the_axisymmetric_drag_shortcut_is_the_full_rotation() {
        let m = VehicleModel::builtin("quad500").unwrap();
        let fast = PositionController::new(&m, PositionGains::default(), Limits::default(), true);
        assert!(fast.drag_axisymmetric);
        let full = PositionController { drag_axisymmetric: false, ..fast.clone() };
        let q = UnitQuaternion::from_euler_angles(0.3, -0.5, 2.0);
        let v = Vector3::new(1.5, -0.7, 0.4);
        let (a, b) = (fast.drag_feedforward(&q, &v), full.drag_feedforward(&q, &v));
        assert!((a - b).norm() < 1e-14 * b.norm(), "{a} vs {b}");
    }

    #[test]
    fn the_integral_is_bounded() {
        let m = VehicleModel::builtin("crazyflie").unwrap();
        let gains = PositionGains { ki_xy_per_s3: 5.0, ..PositionGains::default() };
        let mut c = PositionController::new(&m, gains, Limits::default(), false);
        let state = State::at_rest(Vector3::zeros());
        for _ in 0..10_000 {
            c.update(&state, &Setpoint::hold(Vector3::new(1.0, 0.0, 0.0), 0.0), 1e-3);
        }
        assert_eq!(c.integral_mps2().x, gains.integral_limit_mps2);
        c.reset();
        assert_eq!(c.integral_mps2(), Vector3::zeros());
    }
}
