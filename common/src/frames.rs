//! World and body frames, and the only place they are converted.
//!
//! The scenario files, the planner and the simulation use the paper's world frame: ENU
//! (x east, y north, z up), with an FLU body frame (x forward, y left, z up). MAVLink speaks
//! LOCAL_NED (x north, y east, z down) with an FRD body frame. Conversions happen at the
//! MAVLink boundary only, through the functions here.
//!
//! Both changes of frame are proper rotations by π (ENU→NED about (1, 1, 0)/√2, FLU→FRD
//! about x), so each is its own inverse.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// The rotation that takes ENU coordinates to NED coordinates (and back: it is an involution).
fn enu_ned_rotation() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// The rotation that takes FLU body coordinates to FRD (and back).
fn flu_frd_rotation() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// A world vector (position, velocity, acceleration) from ENU to NED.
pub fn enu_to_ned(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A world vector from NED to ENU.
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A body vector (angular rate, force) from FLU to FRD.
pub fn flu_to_frd(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A body vector from FRD to FLU.
pub fn frd_to_flu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// Wraps an angle [rad] into (−π, π].
pub fn wrap_pi(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + PI).rem_euclid(2.0 * PI) - PI;
    if wrapped <= -PI { wrapped + 2.0 * PI } else { wrapped }
}

/// Heading [rad]: ENU yaw (from east, counter-clockwise) to NED yaw (from north, clockwise).
pub fn yaw_enu_to_ned(yaw_enu_rad: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_enu_rad)
}

/// Heading [rad]: NED yaw to ENU yaw.
pub fn yaw_ned_to_enu(yaw_ned_rad: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_ned_rad)
}

/// Attitude: the rotation body(FLU)→world(ENU) to the rotation body(FRD)→world(NED).
pub fn attitude_enu_flu_to_ned_frd(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let r = enu_ned_rotation() * q_enu_flu.to_rotation_matrix() * flu_frd_rotation();
    UnitQuaternion::from_rotation_matrix(&r)
}

/// Attitude: body(FRD)→world(NED) to body(FLU)→world(ENU).
pub fn attitude_ned_frd_to_enu_flu(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let r = enu_ned_rotation() * q_ned_frd.to_rotation_matrix() * flu_frd_rotation();
    UnitQuaternion::from_rotation_matrix(&r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn north_east_up_map_as_the_definitions_say() {
        // 1 m east, 2 m north, 3 m up is 2 m north, 1 m east, 3 m down... negated: z = -3.
        let ned = enu_to_ned(&Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(ned, Vector3::new(2.0, 1.0, -3.0));
    }

    #[test]
    fn headings_map_as_a_compass_does() {
        // Facing east: ENU yaw 0, NED yaw +90°. Facing north: ENU +90°, NED 0.
        assert!(close(yaw_enu_to_ned(0.0), FRAC_PI_2));
        assert!(close(yaw_enu_to_ned(FRAC_PI_2), 0.0));
        // Facing west: ENU 180°, NED −90°.
        assert!(close(yaw_enu_to_ned(PI), -FRAC_PI_2));
    }

    #[test]
    fn a_level_vehicle_facing_east_has_ned_yaw_of_ninety_degrees() {
        let q = attitude_enu_flu_to_ned_frd(&UnitQuaternion::identity());
        let (roll, pitch, yaw) = q.euler_angles();
        assert!(close(roll, 0.0) && close(pitch, 0.0), "roll {roll} pitch {pitch}");
        assert!(close(yaw, FRAC_PI_2), "yaw {yaw}");
    }

    proptest! {
        #[test]
        fn world_conversions_round_trip(x in -1e3..1e3f64, y in -1e3..1e3f64, z in -1e3..1e3f64) {
            let v = Vector3::new(x, y, z);
            prop_assert_eq!(ned_to_enu(&enu_to_ned(&v)), v);
            prop_assert_eq!(frd_to_flu(&flu_to_frd(&v)), v);
        }

        #[test]
        fn attitude_conversion_agrees_with_vector_conversion(
            roll in -3.0..3.0f64, pitch in -1.5..1.5f64, yaw in -3.0..3.0f64,
            bx in -1.0..1.0f64, by in -1.0..1.0f64, bz in -1.0..1.0f64,
        ) {
            // A body vector rotated to the world must give the same world vector whichever
            // pair of frames it travels through.
            let q_enu_flu = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let body_flu = Vector3::new(bx, by, bz);
            let world_enu = q_enu_flu * body_flu;
            let q_ned_frd = attitude_enu_flu_to_ned_frd(&q_enu_flu);
            let world_ned = q_ned_frd * flu_to_frd(&body_flu);
            prop_assert!((enu_to_ned(&world_enu) - world_ned).norm() < 1e-12);
            let back = attitude_ned_frd_to_enu_flu(&q_ned_frd);
            prop_assert!(back.angle_to(&q_enu_flu) < 1e-9);
        }

        #[test]
        fn yaw_conversion_round_trips(yaw in -10.0..10.0f64) {
            let back = yaw_ned_to_enu(yaw_enu_to_ned(yaw));
            prop_assert!(wrap_pi(back - yaw).abs() < 1e-12);
        }
    }
}
