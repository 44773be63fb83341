//! Acceleration and yaw → thrust and attitude, by differential flatness.
//!
//! A quadrotor can only push along its body z, so the force it needs, f = m·(a + g·ẑ),
//! fixes body z (z_b = f/|f|); the heading fixes the rest (x_b is perpendicular to z_b and
//! to the horizontal direction 90° left of the yaw). The collective thrust is f projected on the *present* body z
//! (as in Lee et al.), so a vehicle still turning toward its target does not push the wrong
//! way with full force. With jerk j known, ż_b = (ḟ − (ḟ·z_b)·z_b)/|f| with ḟ = m·j gives
//! the body rates that keep z_b turning with the trajectory (Mellinger and Kumar, 2011).

use super::attitude::AttitudeTarget;
use crate::model::GRAVITY_MPS2;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// The attitude target for commanded acceleration `acceleration_mps2` [m/s², ENU, without
/// gravity], heading `yaw_rad` [rad] turning at `yaw_rate_radps` [rad/s], with optional
/// `jerk_mps3` [m/s³] for rate feedforward, for a vehicle of `mass_kg` [kg] now at
/// `attitude`. The caller keeps the acceleration's vertical part above −g (the position
/// loop's limits do); if it is not, body z falls back to world z.
pub fn attitude_target(
    mass_kg: f64,
    acceleration_mps2: &Vector3<f64>,
    yaw_rad: f64,
    yaw_rate_radps: f64,
    jerk_mps3: Option<&Vector3<f64>>,
    attitude: &UnitQuaternion<f64>,
) -> AttitudeTarget {
    attitude_target_sin_cos(
        mass_kg,
        acceleration_mps2,
        yaw_rad.sin_cos(),
        yaw_rate_radps,
        jerk_mps3,
        attitude,
    )
}

/// [`attitude_target`] with the heading given as `(sin, cos)` of the yaw, for callers that
/// keep them from one update to the next (the heading rarely changes at the control rate).
pub(crate) fn attitude_target_sin_cos(
    mass_kg: f64,
    acceleration_mps2: &Vector3<f64>,
    (sin_yaw, cos_yaw): (f64, f64),
    yaw_rate_radps: f64,
    jerk_mps3: Option<&Vector3<f64>>,
    attitude: &UnitQuaternion<f64>,
) -> AttitudeTarget {
    let force_n = (acceleration_mps2 + Vector3::new(0.0, 0.0, GRAVITY_MPS2)) * mass_kg;
    let force_norm_n = force_n.norm();
    // One division where a vector divided by the norm would take three.
    let force_norm_inv = 1.0 / force_norm_n;
    let thrust_up = force_norm_n > 1e-9 && force_n.z > 0.0;
    let z_b = if thrust_up { force_n * force_norm_inv } else { Vector3::z() };
    // x_b ⟂ y_c makes x_b's horizontal projection point along the yaw exactly, so the
    // heading commanded is the heading flown (ZYX yaw, as State::yaw_rad and MAVLink read
    // it). z_b is within 90° of world z, so it is never parallel to the horizontal y_c.
    // y_c × z_b is normalised from y_c × f, which points the same way: the two square roots
    // and divisions then run side by side instead of one after the other.
    let y_c = Vector3::new(-sin_yaw, cos_yaw, 0.0);
    let x_b = y_c.cross(if thrust_up { &force_n } else { &z_b });
    let x_b = x_b * (1.0 / x_b.norm());
    let y_b = z_b.cross(&x_b);
    let r_d = Matrix3::from_columns(&[x_b, y_b, z_b]);

    let mut body_rates_radps = Vector3::new(0.0, 0.0, yaw_rate_radps * z_b.z);
    if let Some(jerk) = jerk_mps3
        && force_norm_n > 1e-9
    {
        let force_dot = jerk * mass_kg;
        let z_b_dot = (force_dot - z_b * force_dot.dot(&z_b)) * force_norm_inv;
        // ż_b = ω × z_b = ω_y·x_b − ω_x·y_b in the desired body frame.
        body_rates_radps.x = -z_b_dot.dot(&y_b);
        body_rates_radps.y = z_b_dot.dot(&x_b);
    }

    let z_now = super::body_z(attitude);
    AttitudeTarget {
        attitude: quaternion_from_rotation(&r_d),
        body_rates_radps,
        collective_thrust_n: force_n.dot(&z_now).max(0.0),
    }
}

/// [N] The collective thrust the attitude target of `acceleration_mps2` [m/s², ENU, without
/// gravity] asks of a vehicle of `mass_kg` [kg] now at `attitude`: the force projected on
/// its present body z, as [`attitude_target`] computes it.
pub fn collective_thrust_n(
    mass_kg: f64,
    acceleration_mps2: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
) -> f64 {
    let force_n = (acceleration_mps2 + Vector3::new(0.0, 0.0, GRAVITY_MPS2)) * mass_kg;
    force_n.dot(&super::body_z(attitude)).max(0.0)
}

/// The unit quaternion of the rotation matrix `m`: nalgebra's
/// `UnitQuaternion::from_rotation_matrix` (the same branches on the trace and diagonal), with
/// one division where it takes three.
fn quaternion_from_rotation(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let q = if tr > 0.0 {
        let denom = (tr + 1.0).sqrt() * 2.0;
        let inv = 1.0 / denom;
        Quaternion::new(
            0.25 * denom,
            (m[(2, 1)] - m[(1, 2)]) * inv,
            (m[(0, 2)] - m[(2, 0)]) * inv,
            (m[(1, 0)] - m[(0, 1)]) * inv,
        )
    } else if m[(0, 0)] > m[(1, 1)] && m[(0, 0)] > m[(2, 2)] {
        let denom = (1.0 + m[(0, 0)] - m[(1, 1)] - m[(2, 2)]).sqrt() * 2.0;
        let inv = 1.0 / denom;
        Quaternion::new(
            (m[(2, 1)] - m[(1, 2)]) * inv,
            0.25 * denom,
            (m[(0, 1)] + m[(1, 0)]) * inv,
            (m[(0, 2)] + m[(2, 0)]) * inv,
        )
    } else if m[(1, 1)] > m[(2, 2)] {
        let denom = (1.0 + m[(1, 1)] - m[(0, 0)] - m[(2, 2)]).sqrt() * 2.0;
        let inv = 1.0 / denom;
        Quaternion::new(
            (m[(0, 2)] - m[(2, 0)]) * inv,
            (m[(0, 1)] + m[(1, 0)]) * inv,
            0.25 * denom,
            (m[(1, 2)] + m[(2, 1)]) * inv,
        )
    } else {
        let denom = (1.0 + m[(2, 2)] - m[(0, 0)] - m[(1, 1)]).sqrt() * 2.0;
        let inv = 1.0 / denom;
        Quaternion::new(
            (m[(1, 0)] - m[(0, 1)]) * inv,
            (m[(0, 2)] + m[(2, 0)]) * inv,
            (m[(1, 2)] + m[(2, 1)]) * inv,
            0.25 * denom,
        )
    };
    UnitQuaternion::new_unchecked(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn the_quaternion_of_a_matrix_is_nalgebras_in_every_branch() {
        // Rotations by π about x, y and z reach the three branches with a non-positive trace.
        for (roll, pitch, yaw) in [(0.1, -0.2, 0.3), (3.1, 0.1, 0.2), (0.1, 3.1, -0.2), (0.2, -0.1, 3.1)] {
            let r = nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw);
            let ours = quaternion_from_rotation(r.matrix());
            let theirs = UnitQuaternion::from_rotation_matrix(&r);
            assert!((ours.coords - theirs.coords).norm() < 1e-15, "{ours} vs {theirs}");
        }
    }

    #[test]
    fn hovering_is_level_with_the_weight_as_thrust() {
        let t = attitude_target(0.03, &Vector3::zeros(), 0.0, 0.0, None, &UnitQuaternion::identity());
        assert!(t.attitude.angle() < 1e-15);
        assert!((t.collective_thrust_n - 0.03 * GRAVITY_MPS2).abs() < 1e-15);
    }

    #[test]
    fn accelerating_east_tilts_east_facing_north() {
        // a = g east: 45° tilt, body z toward east and up; yaw 90° puts body x north.
        let a = Vector3::new(GRAVITY_MPS2, 0.0, 0.0);
        let t = attitude_target(1.0, &a, FRAC_PI_2, 0.0, None, &UnitQuaternion::identity());
        let z_b = t.attitude * Vector3::z();
        let x_b = t.attitude * Vector3::x();
        assert!((z_b - Vector3::new(1.0, 0.0, 1.0).normalize()).norm() < 1e-12, "{z_b}");
        assert!((x_b - Vector3::y()).norm() < 1e-12, "{x_b}");
        // Thrust from a level vehicle: the projection of √2·g on its z.
        assert!((t.collective_thrust_n - GRAVITY_MPS2).abs() < 1e-12);
    }

    #[test]
    fn the_heading_flown_is_the_yaw_commanded_even_when_tilted() {
        for (a, yaw) in [
            (Vector3::new(3.0, -2.0, 1.0), 0.7),
            (Vector3::new(-5.0, 4.0, -2.0), -2.5),
            (Vector3::new(0.0, 6.0, 0.0), 3.0),
        ] {
            let t = attitude_target(0.5, &a, yaw, 0.0, None, &UnitQuaternion::identity());
            let x_b = t.attitude * Vector3::x();
            let heading = x_b.y.atan2(x_b.x);
            assert!((heading - yaw).abs() < 1e-12, "{heading} vs {yaw}");
            let z_b = t.attitude * Vector3::z();
            assert!((z_b - (a + Vector3::z() * GRAVITY_MPS2).normalize()).norm() < 1e-12);
        }
    }

    #[test]
    fn jerk_feedforward_matches_the_numerical_derivative_of_body_z() {
        let (m, yaw) = (0.03, 0.4);
        let a = |t: f64| Vector3::new(2.0 * t, -1.0 + t * t, 0.5 * t);
        let jerk = Vector3::new(2.0, 2.0 * 0.3, 0.5); // da/dt at t = 0.3
        let q = UnitQuaternion::identity();
        let t0 = attitude_target(m, &a(0.3), yaw, 0.0, Some(&jerk), &q);
        let h = 1e-6;
        let z_plus = attitude_target(m, &a(0.3 + h), yaw, 0.0, None, &q).attitude * Vector3::z();
        let z_minus = attitude_target(m, &a(0.3 - h), yaw, 0.0, None, &q).attitude * Vector3::z();
        let z_dot_numeric = (z_plus - z_minus) / (2.0 * h);
        let z_dot_ff = t0.attitude * t0.body_rates_radps.cross(&Vector3::z());
        assert!((z_dot_ff - z_dot_numeric).norm() < 1e-6, "{z_dot_ff} vs {z_dot_numeric}");
    }
}
