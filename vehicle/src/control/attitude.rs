//! The attitude controller: a geometric controller on SO(3).
//!
//! Lee, Leok and McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)"
//! (CDC 2010): with R the attitude and R_d the desired one,
//! e_R = ½·vee(R_dᵀR − RᵀR_d), e_ω = ω − RᵀR_d·ω_d, and
//! τ = J·(−k_R·e_R − k_ω·e_ω) + ω × Jω − J·(ω̂·RᵀR_d·ω_d).
//! The gains multiply the inertia, so they are angular accelerations per unit error
//! ([1/s²], [1/s]) and carry over between vehicles of different size. Unlike Euler-angle
//! loops it has no singularity and takes the short way to any attitude.
//!
//! As in the position loop, the feedback is evaluated as a cascade that equals the law
//! while unlimited: ω_dem = ω_d − (k_R/k_ω)·e_R, clamped per axis to a maximum rate, then
//! τ = J·k_ω·(ω_dem − ω) + …. The clamp matters for yaw: its torque (rotor drag) is small,
//! and an unlimited PD on a large yaw error spins up faster than saturated torque can stop.

use crate::dynamics::State;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// What the attitude controller tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// Desired rotation body (FLU) → world (ENU).
    pub attitude: UnitQuaternion<f64>,
    /// [rad/s] Desired body rates (in the desired body frame), the feedforward ω_d.
    pub body_rates_radps: Vector3<f64>,
    /// [N] Collective thrust along body z.
    pub collective_thrust_n: f64,
}

/// Gains about body x, y, z (roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeGains {
    /// [1/s²] k_R: angular acceleration per unit attitude error.
    pub attitude_per_s2: Vector3<f64>,
    /// [1/s] k_ω: angular acceleration per unit rate error.
    pub rate_per_s: Vector3<f64>,
    /// [rad/s] Largest body rate the attitude error may ask for (feedforward included).
    pub max_rate_radps: Vector3<f64>,
}

impl Default for AttitudeGains {
    /// Roll and pitch ω_n = 30 rad/s, ζ = 1: well inside what 5 ms (Crazyflie) to 20 ms
    /// (0.5 kg class) motors follow. Yaw slower (ω_n ≈ 12 rad/s): its torque comes from rotor
    /// drag alone, so it saturates first. The rate limits (roll/pitch 460°/s, yaw 170°/s)
    /// keep large errors from building up more speed than the torque left can stop.
    fn default() -> Self {
        AttitudeGains {
            attitude_per_s2: Vector3::new(900.0, 900.0, 150.0),
            rate_per_s: Vector3::new(60.0, 60.0, 25.0),
            max_rate_radps: Vector3::new(8.0, 8.0, 3.0),
        }
    }
}

/// The SO(3) attitude error ½·vee(R_dᵀR − RᵀR_d); its norm is sin of the angle between.
pub fn attitude_error(r: &Matrix3<f64>, r_d: &Matrix3<f64>) -> Vector3<f64> {
    let m = r_d.transpose() * r - r.transpose() * r_d;
    0.5 * Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

/// The attitude controller for one vehicle.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    gains: AttitudeGains,
    /// [kg·m²] Principal moments.
    inertia_kg_m2: Vector3<f64>,
    /// [1/s] k_R/k_ω: rate demanded per unit attitude error.
    attitude_over_rate: Vector3<f64>,
}

impl AttitudeController {
    pub fn new(gains: AttitudeGains, inertia_diagonal_kg_m2: [f64; 3]) -> Self {
        AttitudeController {
            gains,
            inertia_kg_m2: Vector3::from(inertia_diagonal_kg_m2),
            attitude_over_rate: gains.attitude_per_s2.component_div(&gains.rate_per_s),
        }
    }

    pub fn gains(&self) -> &AttitudeGains {
        &self.gains
    }

    /// [N·m] Body torque (FLU) that steers `state` toward `target`.
    pub fn torque_nm(&self, state: &State, target: &AttitudeTarget) -> Vector3<f64> {
        // The present attitude relative to the desired one, q_e = q_d⁻¹·q (R_dᵀR as a
        // quaternion): for a unit quaternion (w, v), ½·vee(M − Mᵀ) of its matrix is 2·w·v,
        // which is e_R without forming any matrix.
        let q_e = target.attitude.inverse() * state.attitude;
        let e_r = q_e.imag() * (2.0 * q_e.w);
        let w = state.angular_velocity_radps;
        let g = &self.gains;
        let j = &self.inertia_kg_m2;
        let gyroscopic = w.cross(&j.component_mul(&w));
        // Without rate feedforward (no jerk, no yaw rate: most setpoints) every term in ω_d
        // is zero; skipping them gives the same numbers.
        let has_feedforward = target.body_rates_radps != Vector3::zeros();
        // The desired rates in the present body frame: RᵀR_d·ω_d.
        let w_d = if has_feedforward {
            q_e.inverse_transform_vector(&target.body_rates_radps)
        } else {
            Vector3::zeros()
        };
        // Validated gains are positive, so the bounds are ordered: no need for `f64::clamp`'s
        // check of them on every update.
        let rate_demand =
            (w_d - self.attitude_over_rate.component_mul(&e_r)).zip_map(&g.max_rate_radps, |r, max| {
                let r = if r < -max { -max } else { r };
                if r > max { max } else { r }
            });
        let feedback = g.rate_per_s.component_mul(&(rate_demand - w));
        let torque = j.component_mul(&feedback) + gyroscopic;
        if has_feedforward { torque - j.component_mul(&w.cross(&w_d)) } else { torque }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn the_error_is_zero_at_the_target_and_sin_of_the_angle_elsewhere() {
        let r_d = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3).to_rotation_matrix().into_inner();
        assert!(attitude_error(&r_d, &r_d).norm() < 1e-15);
        for angle in [0.1, 0.5, 1.0, FRAC_PI_2] {
            let axis = Vector3::new(1.0, 2.0, -0.5).normalize();
            let offset = UnitQuaternion::from_scaled_axis(axis * angle);
            let r = r_d * offset.to_rotation_matrix().into_inner();
            let e = attitude_error(&r, &r_d);
            assert!((e.norm() - angle.sin()).abs() < 1e-12);
            // It points along the offset axis (in the body frame), so feedback turns back.
            assert!((e.normalize() - axis).norm() < 1e-12);
        }
    }

    #[test]
    fn the_torque_is_lees_law_while_no_rate_limit_is_hit() {
        let j = [1.0e-3, 1.2e-3, 2.0e-3];
        let gains = AttitudeGains { max_rate_radps: Vector3::repeat(1e9), ..AttitudeGains::default() };
        let c = AttitudeController::new(gains, j);
        let state = State {
            attitude: UnitQuaternion::from_euler_angles(0.3, -0.4, 2.0),
            angular_velocity_radps: Vector3::new(0.5, -1.0, 0.7),
            ..State::at_rest(Vector3::zeros())
        };
        let target = AttitudeTarget {
            attitude: UnitQuaternion::from_euler_angles(-0.1, 0.2, 1.5),
            body_rates_radps: Vector3::new(0.2, 0.1, -0.3),
            collective_thrust_n: 1.0,
        };
        // Lee, Leok, McClamroch eq. (16) with matrices, gains scaled by J.
        let r = state.attitude.to_rotation_matrix().into_inner();
        let r_d = target.attitude.to_rotation_matrix().into_inner();
        let jm = Matrix3::from_diagonal(&Vector3::from(j));
        let w = state.angular_velocity_radps;
        let w_d = r.transpose() * r_d * target.body_rates_radps;
        let e_r = attitude_error(&r, &r_d);
        let e_w = w - w_d;
        let expected = jm
            * (-gains.attitude_per_s2.component_mul(&e_r) - gains.rate_per_s.component_mul(&e_w))
            + w.cross(&(jm * w))
            - jm * w.cross(&w_d);
        let torque = c.torque_nm(&state, &target);
        assert!((torque - expected).norm() < 1e-12 * expected.norm(), "{torque} vs {expected}");
    }

    #[test]
    fn torque_opposes_the_error() {
        let c = AttitudeController::new(AttitudeGains::default(), [1.43e-5, 1.43e-5, 2.89e-5]);
        let state = State {
            attitude: UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0),
            ..State::at_rest(Vector3::zeros())
        };
        let target = AttitudeTarget {
            attitude: UnitQuaternion::identity(),
            body_rates_radps: Vector3::zeros(),
            collective_thrust_n: 0.3,
        };
        let t = c.torque_nm(&state, &target);
        assert!(t.x < 0.0 && t.y.abs() < 1e-15 && t.z.abs() < 1e-15, "{t}");
    }
}
