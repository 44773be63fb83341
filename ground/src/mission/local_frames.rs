//! Each vehicle's local frame placed in the scenario's world frame. A PX4 vehicle reports
//! LOCAL_POSITION_NED from its own origin (its boot point, GPS_GLOBAL_ORIGIN says where);
//! the scenario, the planner and the separation checks work in one world frame. The ground
//! maps between them at its MAVLink boundary: positions in through
//! [`LocalFrames::frame`]`.to_world`, setpoints out through `.to_local`. Pure: origins in,
//! frames out.

use rendezvous_common::frames::{GeoOrigin, LocalFrame};

/// Every vehicle's frame in the world, as far as they are known.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFrames {
    /// The world frame's geodetic origin.
    world: GeoOrigin,
    /// Each vehicle's frame, from its last GPS_GLOBAL_ORIGIN.
    frames: Vec<Option<LocalFrame>>,
}

impl LocalFrames {
    pub fn new(world: GeoOrigin, vehicles: usize) -> Self {
        LocalFrames { world, frames: vec![None; vehicles] }
    }

    /// The world frame's geodetic origin.
    pub fn world(&self) -> &GeoOrigin {
        &self.world
    }

    /// `vehicle`'s local frame in the world, once known.
    pub fn frame(&self, vehicle: usize) -> Option<&LocalFrame> {
        self.frames.get(vehicle)?.as_ref()
    }

    /// A GPS_GLOBAL_ORIGIN from `vehicle` (a new one moves its frame: the vehicle's positions
    /// are measured from it from then on). True when it made the vehicle's frame known.
    /// An implausible origin, or one the projection cannot place (toward the world origin's
    /// antipode), is ignored.
    pub fn on_origin(&mut self, vehicle: usize, origin: GeoOrigin) -> bool {
        let Some(frame) = self.frames.get_mut(vehicle) else { return false };
        let placed = LocalFrame::between(&self.world, &origin);
        if !origin.is_plausible() || !placed.offset_enu_m.iter().all(|c| c.is_finite()) {
            return false;
        }
        let new = frame.is_none();
        *frame = Some(placed);
        new
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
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
    fn each_vehicle_is_placed_by_its_own_origin() {
        let world = GeoOrigin::default();
        let mut frames = LocalFrames::new(world, 2);
        assert!(frames.on_origin(1, beside(&world, 200.0, 0.0)));
        assert!(frames.frame(0).is_none());
        assert!(frames.on_origin(0, beside(&world, -100.0, 50.0)));
        // A vehicle reading zero locally stands on its origin in the world.
        let at = |frames: &LocalFrames, v: usize| frames.frame(v).unwrap().to_world(&Vector3::zeros());
        assert!((at(&frames, 1) - Vector3::new(200.0, 0.0, 0.0)).norm() < 0.01, "{}", at(&frames, 1));
        assert!((at(&frames, 0) - Vector3::new(-100.0, 50.0, 0.0)).norm() < 0.01, "{}", at(&frames, 0));
        // Heard again: nothing new; moved: its frame follows.
        assert!(!frames.on_origin(1, beside(&world, 200.0, 0.0)));
        frames.on_origin(1, beside(&world, 210.0, 0.0));
        assert!((at(&frames, 1) - Vector3::new(210.0, 0.0, 0.0)).norm() < 0.01);
        // Nonsense is ignored.
        assert!(!frames.on_origin(1, GeoOrigin { latitude_deg: f64::NAN, ..world }));
        assert!(!frames.on_origin(7, world));
        assert!((at(&frames, 1) - Vector3::new(210.0, 0.0, 0.0)).norm() < 0.01);
        assert_eq!(frames.world(), &world);
    }
}
