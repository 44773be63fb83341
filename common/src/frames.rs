//! World and body frames, and the only place they are converted.
//!
//! The scenario files, the planner and the simulation use the paper's world frame: ENU
//! (x east, y north, z up), with an FLU body frame (x forward, y left, z up). MAVLink speaks
//! LOCAL_NED (x north, y east, z down) with an FRD body frame. Conversions happen at the
//! MAVLink boundary only, through the functions here.
//!
//! Both changes of frame are proper rotations by π (ENU→NED about (1, 1, 0)/√2, FLU→FRD
//! about x), so each is its own inverse.
//!
//! Geodetic points map to a local tangent plane about a [`GeoOrigin`] by PX4's projection.
//! Each vehicle reports in its own local frame, whose origin is its boot point (PX4's EKF
//! origin); a [`LocalFrame`] maps between the scenario's world frame and one vehicle's.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// [m] Earth radius of PX4's local projection (`CONSTANTS_RADIUS_OF_EARTH`).
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// A geodetic point, the origin of a local tangent plane: the world frame's, or a vehicle's
/// local (EKF) origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoOrigin {
    /// [deg] WGS-84.
    pub latitude_deg: f64,
    /// [deg] WGS-84.
    pub longitude_deg: f64,
    /// [m] AMSL.
    pub altitude_m: f64,
}

impl Default for GeoOrigin {
    /// PX4 SITL's default home (Zurich, 488 m AMSL).
    fn default() -> Self {
        GeoOrigin { latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_m: 488.0 }
    }
}

impl GeoOrigin {
    /// The point as GPS_GLOBAL_ORIGIN carries it: latitude and longitude [1e-7 deg],
    /// altitude [mm] AMSL.
    pub fn from_wire(latitude_e7: i32, longitude_e7: i32, altitude_mm: i32) -> Self {
        GeoOrigin {
            latitude_deg: f64::from(latitude_e7) * 1e-7,
            longitude_deg: f64::from(longitude_e7) * 1e-7,
            altitude_m: f64::from(altitude_mm) * 1e-3,
        }
    }

    /// (latitude [1e-7 deg], longitude [1e-7 deg], altitude [mm]), rounded and saturated.
    pub fn to_wire(&self) -> (i32, i32, i32) {
        let round = |v: f64| {
            if v.is_finite() { v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32 } else { 0 }
        };
        (round(self.latitude_deg * 1e7), round(self.longitude_deg * 1e7), round(self.altitude_m * 1e3))
    }

    /// Rounded to what GPS_GLOBAL_ORIGIN carries, so that a reader of the message recovers
    /// the point exactly.
    pub fn quantized(&self) -> Self {
        let (lat, lon, alt) = self.to_wire();
        GeoOrigin::from_wire(lat, lon, alt)
    }

    /// Whether PX4's EKF would take it as an origin: finite, on the globe, and between the
    /// Mariana Trench and the edge of space (−12 km to 100 km AMSL).
    pub fn is_plausible(&self) -> bool {
        self.latitude_deg.is_finite()
            && self.longitude_deg.is_finite()
            && self.altitude_m.is_finite()
            && self.latitude_deg.abs() <= 90.0
            && self.longitude_deg.abs() <= 180.0
            && self.altitude_m > -12_000.0
            && self.altitude_m < 100_000.0
    }

    /// (latitude [deg], longitude [deg], altitude [m] AMSL) of a point `enu_m` [m] from the
    /// origin: PX4's azimuthal equidistant projection (`MapProjection::reproject`).
    pub fn to_geodetic(&self, enu_m: &Vector3<f64>) -> (f64, f64, f64) {
        let ned = enu_to_ned(enu_m);
        let (lat0, lon0) = (self.latitude_deg.to_radians(), self.longitude_deg.to_radians());
        let x = ned.x / EARTH_RADIUS_M;
        let y = ned.y / EARTH_RADIUS_M;
        let c = (x * x + y * y).sqrt();
        let (lat, lon) = if c > 0.0 {
            let (sin_c, cos_c) = c.sin_cos();
            let lat = (cos_c * lat0.sin() + x * sin_c * lat0.cos() / c).asin();
            let lon = lon0 + (y * sin_c).atan2(c * lat0.cos() * cos_c - x * lat0.sin() * sin_c);
            (lat, lon)
        } else {
            (lat0, lon0)
        };
        (lat.to_degrees(), lon.to_degrees(), self.altitude_m + enu_m.z)
    }

    /// The geodetic point `enu_m` [m] from the origin, as a [`GeoOrigin`].
    pub fn offset_by(&self, enu_m: &Vector3<f64>) -> GeoOrigin {
        let (latitude_deg, longitude_deg, altitude_m) = self.to_geodetic(enu_m);
        GeoOrigin { latitude_deg, longitude_deg, altitude_m }
    }

    /// Inverse of [`GeoOrigin::to_geodetic`] (`MapProjection::project`): [m] ENU.
    pub fn to_enu(&self, latitude_deg: f64, longitude_deg: f64, altitude_m: f64) -> Vector3<f64> {
        let (lat0, lon0) = (self.latitude_deg.to_radians(), self.longitude_deg.to_radians());
        let (lat, lon) = (latitude_deg.to_radians(), longitude_deg.to_radians());
        let cos_dlon = (lon - lon0).cos();
        let arg = (lat0.sin() * lat.sin() + lat0.cos() * lat.cos() * cos_dlon).clamp(-1.0, 1.0);
        let c = arg.acos();
        let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };
        let north = k * (lat0.cos() * lat.sin() - lat0.sin() * lat.cos() * cos_dlon) * EARTH_RADIUS_M;
        let east = k * lat.cos() * (lon - lon0).sin() * EARTH_RADIUS_M;
        Vector3::new(east, north, altitude_m - self.altitude_m)
    }
}

/// One vehicle's local frame within the world frame: both ENU with parallel axes (as PX4's
/// local frames are, each a tangent plane about its own origin), the local origin at
/// `offset_enu_m` in the world. Mapping by this translation rather than through latitude and
/// longitude keeps a vehicle's world position independent of the projection; the two differ
/// by the turn between the two tangent planes' north axes (the meridian convergence, see
/// `the_translation_differs_from_the_geodetic_round_trip_by_the_meridian_convergence`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// [m] ENU: the local origin in the world frame.
    pub offset_enu_m: Vector3<f64>,
}

impl LocalFrame {
    /// The world frame itself (a vehicle whose local origin is the world origin).
    pub const WORLD: LocalFrame = LocalFrame { offset_enu_m: Vector3::new(0.0, 0.0, 0.0) };

    /// The frame about `local` seen from the frame about `world`.
    pub fn between(world: &GeoOrigin, local: &GeoOrigin) -> Self {
        LocalFrame { offset_enu_m: world.to_enu(local.latitude_deg, local.longitude_deg, local.altitude_m) }
    }

    /// A world position [m] ENU in the local frame.
    pub fn to_local(&self, world_enu_m: &Vector3<f64>) -> Vector3<f64> {
        world_enu_m - self.offset_enu_m
    }

    /// A local position [m] ENU in the world frame.
    pub fn to_world(&self, local_enu_m: &Vector3<f64>) -> Vector3<f64> {
        local_enu_m + self.offset_enu_m
    }
}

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

    /// Zurich, and a point 200 m east, 150 m south and 3 m up from it by the small-angle
    /// formulas (1 m north is 1/R rad of latitude, 1 m east that over cos(latitude)).
    fn zurich_and_a_neighbour() -> (GeoOrigin, GeoOrigin) {
        let world = GeoOrigin::default();
        let rad_per_m = (1.0 / EARTH_RADIUS_M).to_degrees();
        let neighbour = GeoOrigin {
            latitude_deg: world.latitude_deg - 150.0 * rad_per_m,
            longitude_deg: world.longitude_deg + 200.0 * rad_per_m / world.latitude_deg.to_radians().cos(),
            altitude_m: world.altitude_m + 3.0,
        };
        (world, neighbour)
    }

    #[test]
    fn a_local_frame_sits_where_its_origin_is() {
        let (world, neighbour) = zurich_and_a_neighbour();
        let frame = LocalFrame::between(&world, &neighbour);
        // The small-angle point is within a centimetre of (200, −150, 3) at this distance.
        assert!(
            (frame.offset_enu_m - Vector3::new(200.0, -150.0, 3.0)).norm() < 0.01,
            "{}",
            frame.offset_enu_m
        );
        // Its own origin reads zero locally; the world origin reads minus the offset.
        assert!(frame.to_local(&frame.offset_enu_m).norm() < 1e-12);
        assert_eq!(frame.to_local(&Vector3::zeros()), -frame.offset_enu_m);
        assert_eq!(LocalFrame::between(&world, &world), LocalFrame::WORLD);
    }

    #[test]
    fn the_translation_differs_from_the_geodetic_round_trip_by_the_meridian_convergence() {
        // Second method: a local point to latitude and longitude about the vehicle's origin,
        // and back into the world about the world's. The two tangent planes' north axes differ
        // by the meridian convergence γ = Δλ·sin φ, so the translation is off by about γ·d for
        // a point d from the local origin (plus terms of order d²/R).
        let (world, neighbour) = zurich_and_a_neighbour();
        let frame = LocalFrame::between(&world, &neighbour);
        let convergence_rad = (neighbour.longitude_deg - world.longitude_deg).to_radians()
            * world.latitude_deg.to_radians().sin();
        for local in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(-200.0, 150.0, 10.0),
            Vector3::new(100.0, 100.0, 20.0),
            Vector3::new(-300.0, 300.0, 5.0),
        ] {
            let (lat, lon, alt) = neighbour.to_geodetic(&local);
            let geodetic = world.to_enu(lat, lon, alt);
            let error_m = (frame.to_world(&local) - geodetic).norm();
            let d_m = local.xy().norm();
            println!("{d_m:.0} m from a local origin 250 m away: {error_m:.4} m");
            // 10 % and 1 mm over the first-order estimate for the higher-order terms.
            assert!(error_m <= 1.1 * convergence_rad * d_m + 1e-3, "{local}: {error_m}");
            assert!((frame.to_local(&frame.to_world(&local)) - local).norm() < 1e-9);
        }
    }

    #[test]
    fn gps_global_origin_resolution_round_trips_exactly() {
        let (_, neighbour) = zurich_and_a_neighbour();
        let q = neighbour.quantized();
        let (lat, lon, alt) = q.to_wire();
        assert_eq!(GeoOrigin::from_wire(lat, lon, alt), q);
        assert_eq!(q.quantized(), q);
        // Rounding moves it less than half a unit of 1e-7 deg (1.1 cm of latitude) and 1 mm.
        assert!((q.latitude_deg - neighbour.latitude_deg).abs() <= 0.5e-7 + 1e-15);
        assert!((q.altitude_m - neighbour.altitude_m).abs() <= 0.5e-3 + 1e-12);
        assert_eq!(GeoOrigin::from_wire(473_977_420, 85_455_940, 488_000), GeoOrigin::default().quantized());
    }

    #[test]
    fn implausible_origins_are_told_apart() {
        let ok = GeoOrigin::default();
        assert!(ok.is_plausible());
        for bad in [
            GeoOrigin { latitude_deg: 90.5, ..ok },
            GeoOrigin { longitude_deg: -181.0, ..ok },
            GeoOrigin { altitude_m: f64::NAN, ..ok },
            GeoOrigin { altitude_m: 100_000.0, ..ok },
            GeoOrigin { altitude_m: -12_000.0, ..ok },
        ] {
            assert!(!bad.is_plausible(), "{bad:?}");
        }
    }

    #[test]
    fn projection_round_trips_and_matches_a_small_angle_check() {
        let o = GeoOrigin::default();
        for p in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(100.0, 0.0, 5.0),
            Vector3::new(-250.0, 400.0, -3.0),
            Vector3::new(3000.0, -2000.0, 100.0),
        ] {
            let (lat, lon, alt) = o.to_geodetic(&p);
            let back = o.to_enu(lat, lon, alt);
            assert!((back - p).norm() < 1e-6, "{p} → {back}");
        }
        // 1000 m north is 1000/R rad of latitude; 1000 m east is that over cos(lat).
        let (lat, lon, _) = o.to_geodetic(&Vector3::new(0.0, 1000.0, 0.0));
        assert!((lat - o.latitude_deg - (1000.0 / EARTH_RADIUS_M).to_degrees()).abs() < 1e-9);
        assert!((lon - o.longitude_deg).abs() < 1e-12);
        let (lat, lon, _) = o.to_geodetic(&Vector3::new(1000.0, 0.0, 0.0));
        let expected = (1000.0 / EARTH_RADIUS_M).to_degrees() / o.latitude_deg.to_radians().cos();
        assert!((lon - o.longitude_deg - expected).abs() < 1e-7, "{}", lon - o.longitude_deg);
        assert!((lat - o.latitude_deg).abs() < 1e-6);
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
