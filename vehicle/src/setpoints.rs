//! Offboard setpoints beyond SET_POSITION_TARGET_LOCAL_NED, brought into the world frame at
//! the MAVLink boundary (docs/interop.md item 27): SET_POSITION_TARGET_GLOBAL_INT through
//! the vehicle's geodetic origin.

use nalgebra::Vector3;
use rendezvous_common::frames::{ned_to_enu, yaw_ned_to_enu};
use rendezvous_common::proto::{AltitudeReference, GlobalSetpoint};

use crate::autopilot::offboard::EnuSetpoint;
use crate::telemetry::GeoOrigin;

/// [m] AMSL heights a global altitude can be measured from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeReferences {
    /// [m] AMSL of home.
    pub home_amsl_m: f64,
    /// [m] AMSL of the ground under the vehicle.
    pub terrain_amsl_m: f64,
}

/// A validated global setpoint in the world frame (ENU from `origin`): the position
/// projected as PX4 projects it (`GeoOrigin::to_enu`), its altitude made AMSL first;
/// velocity, acceleration and yaw are NED, as on PX4.
pub fn enu_from_global(sp: &GlobalSetpoint, origin: &GeoOrigin, heights: &AltitudeReferences) -> EnuSetpoint {
    let v = |a: [f32; 3]| ned_to_enu(&Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2])));
    let position_m = sp.position.map(|p| {
        let amsl_m = p.altitude_m
            + match p.reference {
                AltitudeReference::Amsl => 0.0,
                AltitudeReference::Home => heights.home_amsl_m,
                AltitudeReference::Terrain => heights.terrain_amsl_m,
            };
        origin.to_enu(p.latitude_deg, p.longitude_deg, amsl_m)
    });
    EnuSetpoint {
        position_m,
        velocity_mps: sp.velocity_m_s.map(v),
        acceleration_mps2: sp.acceleration_m_s2.map(v),
        yaw_rad: sp.yaw_rad.map(|y| yaw_ned_to_enu(f64::from(y))),
        // A heading rate is the z part of an angular velocity: NED down is ENU −up.
        yaw_rate_radps: sp.yaw_rate_rad_s.map(|r| ned_to_enu(&Vector3::new(0.0, 0.0, f64::from(r))).z),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rendezvous_common::proto::GlobalPosition;

    fn at(
        latitude_deg: f64,
        longitude_deg: f64,
        altitude_m: f64,
        reference: AltitudeReference,
    ) -> GlobalSetpoint {
        GlobalSetpoint {
            position: Some(GlobalPosition { latitude_deg, longitude_deg, altitude_m, reference }),
            velocity_m_s: Some([1.0, 2.0, -3.0]),
            acceleration_m_s2: None,
            yaw_rad: Some(0.0),
            yaw_rate_rad_s: Some(0.5),
        }
    }

    #[test]
    fn a_point_north_east_and_up_lands_where_small_angles_put_it() {
        let origin = GeoOrigin::default();
        let heights = AltitudeReferences { home_amsl_m: 490.0, terrain_amsl_m: 485.0 };
        // 1e-4° of latitude is R·1e-4·π/180 ≈ 11.12 m north; of longitude, that times
        // cos(latitude) east (a second derivation of the projection, to first order).
        let r = 6_371_000.0_f64;
        let north_m = r * 1e-4_f64.to_radians();
        let east_m = north_m * origin.latitude_deg.to_radians().cos();
        let sp = at(origin.latitude_deg + 1e-4, origin.longitude_deg + 1e-4, 500.0, AltitudeReference::Amsl);
        let enu = enu_from_global(&sp, &origin, &heights);
        let p = enu.position_m.unwrap();
        assert!((p.x - east_m).abs() < 0.01 && (p.y - north_m).abs() < 0.01, "{p}");
        assert!((p.z - (500.0 - origin.altitude_m)).abs() < 1e-9);
        // Velocity NED (1, 2, −3) is ENU (2, 1, 3); yaw 0 (north) is ENU π/2; a clockwise
        // (NED) yaw rate is a negative ENU one.
        assert_eq!(enu.velocity_mps, Some(Vector3::new(2.0, 1.0, 3.0)));
        assert!((enu.yaw_rad.unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(enu.yaw_rate_radps, Some(-0.5));
        // Altitude above home and above terrain: the same point, up by the reference.
        let home = enu_from_global(
            &at(origin.latitude_deg, origin.longitude_deg, 10.0, AltitudeReference::Home),
            &origin,
            &heights,
        );
        assert!((home.position_m.unwrap().z - (490.0 + 10.0 - origin.altitude_m)).abs() < 1e-9);
        let terrain = enu_from_global(
            &at(origin.latitude_deg, origin.longitude_deg, 10.0, AltitudeReference::Terrain),
            &origin,
            &heights,
        );
        assert!((terrain.position_m.unwrap().z - (485.0 + 10.0 - origin.altitude_m)).abs() < 1e-9);
        assert!(terrain.position_m.unwrap().xy().norm() < 1e-9, "the origin itself");
    }
}
