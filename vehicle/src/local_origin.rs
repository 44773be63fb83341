//! The vehicle's local (EKF) frame, as PX4 keeps it (docs/interop.md item 21): its origin is
//! the vehicle's boot point, so LOCAL_POSITION_NED reads about (0, 0, 0) at spawn;
//! GPS_GLOBAL_ORIGIN announces it and SET_GPS_GLOBAL_ORIGIN moves it. With
//! [`LocalOriginMode::World`] the local frame is the world frame every vehicle of a run shares.
//!
//! The simulation itself stays in the world frame (ENU about `--origin`); the local frame
//! exists only at the MAVLink boundary: positions going out pass [`LocalOrigin::to_local_enu`]
//! (and [`LocalOrigin::to_geodetic`]), local setpoints and geodetic points coming in pass
//! [`LocalOrigin::to_world_enu`] (and [`LocalOrigin::world_enu_of`]).

use mavlink::dialects::common::{GPS_GLOBAL_ORIGIN_DATA, MavMessage};
use nalgebra::Vector3;
use rendezvous_common::frames::{GeoOrigin, LocalFrame, enu_to_ned};
use rendezvous_common::proto::{LocalSetpoint, SetpointFrame};
use rendezvous_common::time::SimTime;
use thiserror::Error;

/// Where the local frame's origin is at boot (`--local-origin`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LocalOriginMode {
    /// PX4's: the vehicle's own boot point.
    #[default]
    Boot,
    /// The world origin every vehicle of a run shares.
    World,
}

/// A `--local-origin` value that is neither `boot` nor `world`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("local origin {0:?}: expected `boot` or `world`")]
pub struct LocalOriginModeError(pub String);

impl std::str::FromStr for LocalOriginMode {
    type Err = LocalOriginModeError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "boot" => Ok(LocalOriginMode::Boot),
            "world" => Ok(LocalOriginMode::World),
            other => Err(LocalOriginModeError(other.to_owned())),
        }
    }
}

/// Why SET_GPS_GLOBAL_ORIGIN was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum OriginError {
    /// Out of the globe or of PX4's altitude range (−12 km to 100 km AMSL).
    #[error(
        "GPS global origin refused: {latitude_deg}° {longitude_deg}° {altitude_m} m is not a place \
         (latitude within ±90°, longitude ±180°, altitude −12 to 100 km)"
    )]
    Implausible { latitude_deg: f64, longitude_deg: f64, altitude_m: f64 },
}

/// The local frame's origin: its geodetic point and where that lies in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalOrigin {
    /// The world frame's origin, which the simulation runs about.
    world: GeoOrigin,
    /// The local origin, as GPS_GLOBAL_ORIGIN carries it.
    geodetic: GeoOrigin,
    frame: LocalFrame,
}

impl LocalOrigin {
    /// The origin at boot for a vehicle spawned at `spawn_enu_m` [m] ENU in the world about
    /// `world`. A boot point is rounded to GPS_GLOBAL_ORIGIN's resolution (1e-7 deg, 1 mm), so
    /// a reader of the message maps the vehicle's positions into the world exactly.
    pub fn at_boot(mode: LocalOriginMode, world: &GeoOrigin, spawn_enu_m: &Vector3<f64>) -> Self {
        match mode {
            LocalOriginMode::World => {
                LocalOrigin { world: *world, geodetic: *world, frame: LocalFrame::WORLD }
            }
            LocalOriginMode::Boot => Self::about(world, world.offset_by(spawn_enu_m).quantized()),
        }
    }

    fn about(world: &GeoOrigin, geodetic: GeoOrigin) -> Self {
        LocalOrigin { world: *world, geodetic, frame: LocalFrame::between(world, &geodetic) }
    }

    /// SET_GPS_GLOBAL_ORIGIN, as PX4's EKF takes it (`Ekf::setEkfGlobalOrigin`): any plausible
    /// point, at any time. The vehicle does not move: its local position is then measured from
    /// the new origin.
    pub fn set(&mut self, geodetic: GeoOrigin) -> Result<(), OriginError> {
        if !geodetic.is_plausible() {
            return Err(OriginError::Implausible {
                latitude_deg: geodetic.latitude_deg,
                longitude_deg: geodetic.longitude_deg,
                altitude_m: geodetic.altitude_m,
            });
        }
        let moved = Self::about(&self.world, geodetic);
        // A frame whose offset is not finite (the projection degenerates toward the world
        // origin's antipode) could not place a setpoint.
        if !moved.frame.offset_enu_m.iter().all(|c| c.is_finite()) {
            return Err(OriginError::Implausible {
                latitude_deg: geodetic.latitude_deg,
                longitude_deg: geodetic.longitude_deg,
                altitude_m: geodetic.altitude_m,
            });
        }
        *self = moved;
        Ok(())
    }

    /// The local origin's geodetic point.
    pub fn geodetic(&self) -> &GeoOrigin {
        &self.geodetic
    }

    /// The local frame within the world frame.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// A world position [m] ENU as the vehicle reports it: ENU in its local frame (turn it
    /// to NED with `common::frames`). Every outgoing local position goes through here.
    pub fn to_local_enu(&self, world_enu_m: &Vector3<f64>) -> Vector3<f64> {
        self.frame.to_local(world_enu_m)
    }

    /// A local position [m] ENU (as a local setpoint names one) in the world.
    pub fn to_world_enu(&self, local_enu_m: &Vector3<f64>) -> Vector3<f64> {
        self.frame.to_world(local_enu_m)
    }

    /// (latitude [deg], longitude [deg], altitude [m] AMSL) of a world position: its local
    /// position projected about the local origin, so that GLOBAL_POSITION_INT and
    /// LOCAL_POSITION_NED agree through GPS_GLOBAL_ORIGIN.
    pub fn to_geodetic(&self, world_enu_m: &Vector3<f64>) -> (f64, f64, f64) {
        self.geodetic.to_geodetic(&self.to_local_enu(world_enu_m))
    }

    /// Inverse of [`LocalOrigin::to_geodetic`]: [m] ENU in the world.
    pub fn world_enu_of(&self, latitude_deg: f64, longitude_deg: f64, altitude_m: f64) -> Vector3<f64> {
        self.to_world_enu(&self.geodetic.to_enu(latitude_deg, longitude_deg, altitude_m))
    }

    /// A validated local setpoint with its LOCAL_NED position moved into the world frame.
    /// BODY_NED positions are offsets from the vehicle and velocities have no origin: they
    /// stay as they are.
    pub fn setpoint_to_world(&self, mut setpoint: LocalSetpoint) -> LocalSetpoint {
        if setpoint.frame == SetpointFrame::LocalNed
            && let Some(p) = &mut setpoint.position_m
        {
            let offset_ned = enu_to_ned(&self.frame.offset_enu_m);
            for (c, o) in p.iter_mut().zip(offset_ned.iter()) {
                *c = (f64::from(*c) + o) as f32;
            }
        }
        setpoint
    }

    /// GPS_GLOBAL_ORIGIN.
    pub fn message(&self, now: SimTime) -> MavMessage {
        let (latitude, longitude, altitude) = self.geodetic.to_wire();
        MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude,
            longitude,
            altitude,
            time_usec: now.time_usec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rendezvous_common::frames::EARTH_RADIUS_M;

    #[test]
    fn at_boot_the_vehicle_reads_zero_and_its_origin_is_its_spawn_point() {
        let world = GeoOrigin::default();
        let spawn = Vector3::new(200.0, -100.0, 2.0);
        let local = LocalOrigin::at_boot(LocalOriginMode::Boot, &world, &spawn);
        // Rounded to 1e-7 deg: within 1.2 cm of the spawn point.
        assert!(local.to_local_enu(&spawn).norm() < 0.012, "{}", local.to_local_enu(&spawn));
        // The origin by the small-angle formulas (1 m north is 1/R rad, east over cos φ).
        let deg_per_m = (1.0 / EARTH_RADIUS_M).to_degrees();
        let g = local.geodetic();
        assert!((g.latitude_deg - (world.latitude_deg - 100.0 * deg_per_m)).abs() < 2e-7);
        let east_deg = 200.0 * deg_per_m / world.latitude_deg.to_radians().cos();
        assert!((g.longitude_deg - (world.longitude_deg + east_deg)).abs() < 2e-7);
        assert!((g.altitude_m - 490.0).abs() < 1e-9);
        // Geodetic out and in agree.
        let p = Vector3::new(150.0, -80.0, 12.0);
        let (lat, lon, alt) = local.to_geodetic(&p);
        assert!((local.world_enu_of(lat, lon, alt) - p).norm() < 1e-6);
    }

    #[test]
    fn the_world_mode_is_the_shared_frame_unchanged() {
        let world = GeoOrigin::default();
        let local = LocalOrigin::at_boot(LocalOriginMode::World, &world, &Vector3::new(30.0, 40.0, 0.0));
        let p = Vector3::new(30.0, 40.0, 5.0);
        assert_eq!(local.to_local_enu(&p), p);
        assert_eq!(local.to_geodetic(&p), world.to_geodetic(&p));
        assert_eq!(local.geodetic(), &world);
    }

    #[test]
    fn a_new_origin_moves_local_positions_and_a_bad_one_is_refused() {
        let world = GeoOrigin::default();
        let mut local = LocalOrigin::at_boot(LocalOriginMode::Boot, &world, &Vector3::zeros());
        let p = Vector3::new(10.0, 0.0, 0.0);
        let before = local.to_local_enu(&p);
        // 0.0001° of latitude north and 5 m up: the vehicle now sits that far south and below.
        let new = GeoOrigin {
            latitude_deg: world.latitude_deg + 1e-4,
            altitude_m: world.altitude_m + 5.0,
            ..world
        };
        local.set(new).unwrap();
        let north_m = 1e-4_f64.to_radians() * EARTH_RADIUS_M;
        let moved = local.to_local_enu(&p) - before;
        assert!((moved - Vector3::new(0.0, -north_m, -5.0)).norm() < 1e-3, "{moved}");
        for bad in [f64::NAN, 91.0] {
            let refused = local.set(GeoOrigin { latitude_deg: bad, ..world });
            assert!(matches!(refused, Err(OriginError::Implausible { .. })));
        }
        assert_eq!(local.geodetic(), &new, "a refused origin changes nothing");
        assert!("Boot".parse::<LocalOriginMode>().is_err());
        assert_eq!("world".parse(), Ok(LocalOriginMode::World));
    }

    #[test]
    fn only_local_ned_positions_move_into_the_world() {
        let world = GeoOrigin::default();
        let local = LocalOrigin::at_boot(LocalOriginMode::Boot, &world, &Vector3::new(100.0, 50.0, 0.0));
        let sp = |frame| LocalSetpoint {
            frame,
            position_m: Some([1.0, 2.0, -3.0]),
            velocity_m_s: Some([1.0, 0.0, 0.0]),
            acceleration_m_s2: None,
            yaw_rad: None,
            yaw_rate_rad_s: None,
        };
        let moved = local.setpoint_to_world(sp(SetpointFrame::LocalNed));
        // NED (1, 2, −3) from an origin 50 m north and 100 m east of the world's.
        let [n, e, d] = moved.position_m.unwrap();
        let o = local.frame().offset_enu_m;
        assert!((f64::from(n) - (1.0 + o.y)).abs() < 1e-4 && (f64::from(e) - (2.0 + o.x)).abs() < 1e-4);
        assert!((f64::from(d) - (-3.0 - o.z)).abs() < 1e-4);
        assert_eq!(moved.velocity_m_s, Some([1.0, 0.0, 0.0]));
        let body = sp(SetpointFrame::BodyNed);
        assert_eq!(local.setpoint_to_world(body), body);
    }
}
