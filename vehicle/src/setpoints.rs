//! Offboard setpoints beyond SET_POSITION_TARGET_LOCAL_NED, brought into the world frame at
//! the MAVLink boundary (docs/interop.md item 27): SET_POSITION_TARGET_GLOBAL_INT through
//! the vehicle's geodetic origin, SET_ATTITUDE_TARGET from NED/FRD to ENU/FLU and its
//! normalised thrust to newtons.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rendezvous_common::frames::{attitude_ned_frd_to_enu_flu, frd_to_flu, ned_to_enu, yaw_ned_to_enu};
use rendezvous_common::proto::{AltitudeReference, AttitudeCommand, AttitudeTargetSetpoint, GlobalSetpoint};

use crate::autopilot::offboard::{AttitudeSetpoint, EnuSetpoint};
use crate::control::attitude::AttitudeTarget;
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

/// A validated SET_ATTITUDE_TARGET in the world frame: the NED → FRD attitude as body FLU →
/// ENU, FRD body rates as FLU (`common::frames`).
pub fn attitude_from_target(sp: &AttitudeTargetSetpoint) -> AttitudeSetpoint {
    match sp.command {
        AttitudeCommand::Attitude { q_ned_frd: [w, x, y, z], yaw_rate_rad_s } => {
            let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
            AttitudeSetpoint {
                attitude: Some(attitude_ned_frd_to_enu_flu(&q)),
                body_rates_radps: frd_to_flu(&Vector3::new(0.0, 0.0, yaw_rate_rad_s.unwrap_or(0.0))),
                thrust: sp.thrust,
            }
        }
        AttitudeCommand::BodyRates { roll_rad_s, pitch_rad_s, yaw_rad_s } => AttitudeSetpoint {
            attitude: None,
            body_rates_radps: frd_to_flu(&Vector3::new(roll_rad_s, pitch_rad_s, yaw_rad_s)),
            thrust: sp.thrust,
        },
    }
}

/// What the attitude controller flies for `sp` from `attitude` (the vehicle's, body FLU →
/// ENU). Thrust as PX4 reads it: normalised thrust `hover_thrust` (MPC_THR_HOVER) holds the
/// weight `weight_n` [N], and thrust scales linearly (PX4's hover-thrust model), up to
/// `max_thrust_n` [N]. Body rates alone keep the present attitude as the target, so only
/// the rate loop acts.
pub fn attitude_target(
    sp: &AttitudeSetpoint,
    attitude: &UnitQuaternion<f64>,
    hover_thrust: f64,
    weight_n: f64,
    max_thrust_n: f64,
) -> AttitudeTarget {
    let collective_thrust_n = (sp.thrust / hover_thrust * weight_n).clamp(0.0, max_thrust_n);
    AttitudeTarget {
        attitude: sp.attitude.unwrap_or(*attitude),
        body_rates_radps: sp.body_rates_radps,
        collective_thrust_n,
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

    #[test]
    fn an_attitude_target_turns_into_the_world_frame_and_thrust_into_newtons() {
        use rendezvous_common::proto::AttitudeTargetSetpoint;
        // NED → FRD: yaw 90° (facing east) is a rotation of π/2 about down: (cos π/4, 0, 0, sin π/4).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let sp = AttitudeTargetSetpoint {
            command: AttitudeCommand::Attitude { q_ned_frd: [h, 0.0, 0.0, h], yaw_rate_rad_s: Some(0.2) },
            thrust: 0.75,
        };
        let a = attitude_from_target(&sp);
        // Facing east in ENU is the identity rotation FLU → ENU.
        assert!(a.attitude.unwrap().angle() < 1e-12, "{:?}", a.attitude);
        // A clockwise (FRD z down) rate is counter-clockwise negative about FLU z.
        assert_eq!(a.body_rates_radps, Vector3::new(0.0, 0.0, -0.2));
        // 0.75 with a hover thrust of 0.5 is 1.5 weights, capped at the maximum.
        let t = attitude_target(&a, &UnitQuaternion::identity(), 0.5, 10.0, 40.0);
        assert!((t.collective_thrust_n - 15.0).abs() < 1e-12);
        assert_eq!(
            attitude_target(&a, &UnitQuaternion::identity(), 0.5, 10.0, 12.0).collective_thrust_n,
            12.0
        );
        // Rates alone keep the present attitude as the target.
        let rates = AttitudeTargetSetpoint {
            command: AttitudeCommand::BodyRates { roll_rad_s: 0.1, pitch_rad_s: 0.2, yaw_rad_s: 0.3 },
            thrust: 0.5,
        };
        let r = attitude_from_target(&rates);
        assert_eq!((r.attitude, r.body_rates_radps), (None, Vector3::new(0.1, -0.2, -0.3)));
        let now = UnitQuaternion::from_euler_angles(0.1, 0.0, 1.0);
        assert_eq!(attitude_target(&r, &now, 0.5, 10.0, 40.0).attitude, now);
    }
}
