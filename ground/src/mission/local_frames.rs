//! Each vehicle's local frame placed in the scenario's world frame. A PX4 vehicle reports
//! LOCAL_POSITION_NED from its own origin (its boot point, GPS_GLOBAL_ORIGIN says where);
//! the scenario, the planner and the separation checks work in one world frame. The ground
//! maps between them at its MAVLink boundary: positions in through
//! [`LocalFrames::frame`]`.to_world`, setpoints out through `.to_local`. Pure: origins in,
//! frames out.

use nalgebra::Vector3;
use rendezvous_common::frames::{GeoOrigin, LocalFrame};

/// Where the world frame's origin comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WorldOrigin {
    /// Named by the scenario, or the one the ground starts its vehicles about.
    Known(GeoOrigin),
    /// Placed so that the first vehicle's local origin lies at its first waypoint
    /// `first_waypoint_enu_m` [m] (vehicles the ground attached to, no origin named).
    FromFirstVehicle { first_waypoint_enu_m: Vector3<f64> },
}

/// The world origin and every vehicle's frame in it, as far as they are known.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFrames {
    source: WorldOrigin,
    world: Option<GeoOrigin>,
    /// Each vehicle's last GPS_GLOBAL_ORIGIN.
    origins: Vec<Option<GeoOrigin>>,
    frames: Vec<Option<LocalFrame>>,
}

impl LocalFrames {
    pub fn new(source: WorldOrigin, vehicles: usize) -> Self {
        let world = match source {
            WorldOrigin::Known(origin) => Some(origin),
            WorldOrigin::FromFirstVehicle { .. } => None,
        };
        LocalFrames { source, world, origins: vec![None; vehicles], frames: vec![None; vehicles] }
    }

    /// The world frame's geodetic origin, once known.
    pub fn world(&self) -> Option<&GeoOrigin> {
        self.world.as_ref()
    }

    /// `vehicle`'s local frame in the world, once known.
    pub fn frame(&self, vehicle: usize) -> Option<&LocalFrame> {
        self.frames.get(vehicle)?.as_ref()
    }

    /// A GPS_GLOBAL_ORIGIN from `vehicle` (a new one moves its frame: the vehicle's positions
    /// are measured from it from then on). Returns the vehicles whose frames became known by
    /// it, in order: the first vehicle's origin can place the world and so everyone heard.
    pub fn on_origin(&mut self, vehicle: usize, origin: GeoOrigin) -> Vec<usize> {
        if vehicle >= self.origins.len() || !origin.is_plausible() {
            return Vec::new();
        }
        self.origins[vehicle] = Some(origin);
        if self.world.is_none()
            && vehicle == 0
            && let WorldOrigin::FromFirstVehicle { first_waypoint_enu_m } = self.source
        {
            self.world = Some(origin.offset_by(&-first_waypoint_enu_m));
        }
        let Some(world) = self.world else { return Vec::new() };
        let mut known = Vec::new();
        for (index, (origin, frame)) in self.origins.iter().zip(&mut self.frames).enumerate() {
            let Some(origin) = origin else { continue };
            if frame.is_none() {
                known.push(index);
            }
            if frame.is_none() || index == vehicle {
                *frame = Some(LocalFrame::between(&world, origin));
            }
        }
        known
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rendezvous_common::frames::EARTH_RADIUS_M;

    /// The point `east_m`, `north_m` [m] from `o` by the small-angle formulas (a second method
    /// beside the projection: within millimetres at these distances).
    fn beside(o: &GeoOrigin, east_m: f64, north_m: f64) -> GeoOrigin {
        let deg_per_m = (1.0 / EARTH_RADIUS_M).to_degrees();
        GeoOrigin {
            latitude_deg: o.latitude_deg + north_m * deg_per_m,
            longitude_deg: o.longitude_deg + east_m * deg_per_m / o.latitude_deg.to_radians().cos(),
            altitude_m: o.altitude_m,
        }
    }

    #[test]
    fn with_a_known_world_each_vehicle_is_placed_by_its_own_origin() {
        let world = GeoOrigin::default();
        let mut frames = LocalFrames::new(WorldOrigin::Known(world), 2);
        assert_eq!(frames.on_origin(1, beside(&world, 200.0, 0.0)), vec![1]);
        assert!(frames.frame(0).is_none());
        assert_eq!(frames.on_origin(0, beside(&world, -100.0, 50.0)), vec![0]);
        // A vehicle reading zero locally stands on its origin in the world.
        let at = |frames: &LocalFrames, v: usize| frames.frame(v).unwrap().to_world(&Vector3::zeros());
        assert!((at(&frames, 1) - Vector3::new(200.0, 0.0, 0.0)).norm() < 0.01, "{}", at(&frames, 1));
        assert!((at(&frames, 0) - Vector3::new(-100.0, 50.0, 0.0)).norm() < 0.01, "{}", at(&frames, 0));
        // Heard again: nothing new; moved: its frame follows.
        assert!(frames.on_origin(1, beside(&world, 200.0, 0.0)).is_empty());
        frames.on_origin(1, beside(&world, 210.0, 0.0));
        assert!((at(&frames, 1) - Vector3::new(210.0, 0.0, 0.0)).norm() < 0.01);
        // Nonsense is ignored.
        assert!(frames.on_origin(1, GeoOrigin { latitude_deg: f64::NAN, ..world }).is_empty());
        assert!(frames.on_origin(7, world).is_empty());
        assert!((at(&frames, 1) - Vector3::new(210.0, 0.0, 0.0)).norm() < 0.01);
    }

    #[test]
    fn attached_the_first_vehicle_places_the_world_at_its_first_waypoint() {
        let zurich = GeoOrigin::default();
        let mut frames = LocalFrames::new(
            WorldOrigin::FromFirstVehicle { first_waypoint_enu_m: Vector3::new(3.0, -4.0, 0.0) },
            2,
        );
        // The second heard first waits for the world.
        assert!(frames.on_origin(1, beside(&zurich, 50.0, 0.0)).is_empty());
        assert!(frames.world().is_none());
        assert_eq!(frames.on_origin(0, beside(&zurich, 3.0, -4.0)), vec![0, 1]);
        // Both booted about Zurich, at (3, −4) and (50, 0): the world is Zurich again.
        let world = frames.world().unwrap();
        assert!(zurich.to_enu(world.latitude_deg, world.longitude_deg, world.altitude_m).norm() < 0.01);
        let at = |v: usize| frames.frame(v).unwrap().to_world(&Vector3::zeros());
        // Where it was put, but for the projection's asymmetry between the two points (of
        // order |waypoint|²·tan φ / R, 4 µm here).
        assert!((at(0) - Vector3::new(3.0, -4.0, 0.0)).norm() < 1e-4, "{}", at(0));
        assert!((at(1) - Vector3::new(50.0, 0.0, 0.0)).norm() < 0.01, "{}", at(1));
    }
}
