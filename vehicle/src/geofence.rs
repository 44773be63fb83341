//! The geofence drawn by FENCE items (docs/interop.md item 30): polygons
//! (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION, param1 = vertex count,
//! consecutive items form one polygon) and circles (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION /
//! _EXCLUSION, param1 = radius [m]), in the sim's world ENU frame. Horizontal only, as
//! PX4's: heights are the parameter fence's (GF_MAX_VER_DIST).
//!
//! PX4's rule (navigator `geofence.cpp`): a position breaches when there are inclusion
//! regions and it is inside none of them, or when it is inside any exclusion region.

use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavCmd};
use nalgebra::{Vector2, Vector3};

use crate::telemetry::GeoOrigin;

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    /// [m] ENU x/y of the vertices, in order.
    Polygon(Vec<Vector2<f64>>),
    Circle {
        /// [m] ENU x/y.
        centre_m: Vector2<f64>,
        /// [m]
        radius_m: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Region {
    inclusion: bool,
    shape: Shape,
}

impl Region {
    fn contains(&self, p: &Vector2<f64>) -> bool {
        match &self.shape {
            Shape::Circle { centre_m, radius_m } => (p - centre_m).norm() < *radius_m,
            Shape::Polygon(vertices) => inside_polygon(vertices, p),
        }
    }
}

/// Crossing-number test: a ray from `p` toward +x crosses the boundary an odd number of
/// times when `p` is inside (convex or not).
fn inside_polygon(vertices: &[Vector2<f64>], p: &Vector2<f64>) -> bool {
    let mut inside = false;
    let mut j = vertices.len().wrapping_sub(1);
    for (i, a) in vertices.iter().enumerate() {
        let b = &vertices[j];
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// The regions of a fence plan; empty (never breached) by default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Geofence {
    regions: Vec<Region>,
}

impl Geofence {
    /// The regions of the FENCE store's items, with global coordinates placed in the world
    /// ENU frame through `origin`. Items the upload checks would refuse (a polygon whose
    /// vertices do not add up, a radius that is not positive) draw nothing.
    pub fn from_items(items: &[MISSION_ITEM_INT_DATA], origin: &GeoOrigin) -> Self {
        let xy = |item: &MISSION_ITEM_INT_DATA| {
            let enu = origin.to_enu(f64::from(item.x) * 1e-7, f64::from(item.y) * 1e-7, origin.altitude_m);
            Vector2::new(enu.x, enu.y)
        };
        let mut regions = Vec::new();
        let mut i = 0;
        while i < items.len() {
            let item = &items[i];
            let inclusion = matches!(
                item.command,
                MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                    | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            );
            match item.command {
                MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let n =
                        if item.param1.is_finite() && item.param1 >= 3.0 { item.param1 as usize } else { 0 };
                    let vertices = items.get(i..i.saturating_add(n)).unwrap_or(&[]);
                    if n > 0 && vertices.len() == n && vertices.iter().all(|v| v.command == item.command) {
                        regions.push(Region {
                            inclusion,
                            shape: Shape::Polygon(vertices.iter().map(xy).collect()),
                        });
                        i += n;
                        continue;
                    }
                }
                MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
                    if item.param1.is_finite() && item.param1 > 0.0 =>
                {
                    regions.push(Region {
                        inclusion,
                        shape: Shape::Circle { centre_m: xy(item), radius_m: f64::from(item.param1) },
                    });
                }
                _ => {}
            }
            i += 1;
        }
        Geofence { regions }
    }

    /// No regions: nothing to breach.
    pub fn is_empty(&self) -> bool {
        self.regions.is_empty()
    }

    /// Whether `position_m` (world ENU [m]) is outside every inclusion region (when there is
    /// one) or inside an exclusion region.
    pub fn breached(&self, position_m: &Vector3<f64>) -> bool {
        let p = position_m.xy();
        let mut any_inclusion = false;
        let mut in_inclusion = false;
        for r in &self.regions {
            let inside = r.contains(&p);
            if r.inclusion {
                any_inclusion = true;
                in_inclusion |= inside;
            } else if inside {
                return true;
            }
        }
        any_inclusion && !in_inclusion
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavFrame, MavMissionType};

    /// Points are placed by the inverse projection (to_geodetic), so the test's geometry is
    /// in metres; the fence maps them back with to_enu (a second method).
    fn vertex(
        origin: &GeoOrigin,
        command: MavCmd,
        param1: f32,
        east_m: f64,
        north_m: f64,
    ) -> MISSION_ITEM_INT_DATA {
        let (lat, lon, _) = origin.to_geodetic(&Vector3::new(east_m, north_m, 0.0));
        MISSION_ITEM_INT_DATA {
            param1,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z: 0.0,
            seq: 0,
            command,
            target_system: 0,
            target_component: 0,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        }
    }

    fn polygon(origin: &GeoOrigin, command: MavCmd, corners_m: &[(f64, f64)]) -> Vec<MISSION_ITEM_INT_DATA> {
        corners_m.iter().map(|&(e, n)| vertex(origin, command, corners_m.len() as f32, e, n)).collect()
    }

    fn at(e: f64, n: f64) -> Vector3<f64> {
        Vector3::new(e, n, 5.0)
    }

    const INCLUSION: MavCmd = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    const EXCLUSION: MavCmd = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;

    #[test]
    fn an_empty_fence_is_never_breached() {
        let fence = Geofence::from_items(&[], &GeoOrigin::default());
        assert!(fence.is_empty());
        assert!(!fence.breached(&at(1e6, -1e6)));
    }

    #[test]
    fn a_convex_inclusion_square_breaches_outside_only() {
        let o = GeoOrigin::default();
        // A 40 m square centred on the origin; vertex rounding (1e-7°) is about 1 cm.
        let fence = Geofence::from_items(
            &polygon(&o, INCLUSION, &[(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)]),
            &o,
        );
        for (e, n) in [(0.0, 0.0), (19.9, 19.9), (-19.9, 0.0), (0.0, -19.9)] {
            assert!(!fence.breached(&at(e, n)), "({e}, {n}) is inside");
        }
        for (e, n) in [(20.1, 0.0), (0.0, -20.1), (25.0, 25.0), (-100.0, 3.0)] {
            assert!(fence.breached(&at(e, n)), "({e}, {n}) is outside");
        }
    }

    #[test]
    fn a_concave_inclusion_breaches_in_its_notch() {
        let o = GeoOrigin::default();
        // An L: the 20 m square [0, 20]² without its upper-right quarter [10, 20]².
        let l = [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (10.0, 10.0), (10.0, 20.0), (0.0, 20.0)];
        let fence = Geofence::from_items(&polygon(&o, INCLUSION, &l), &o);
        assert!(!fence.breached(&at(5.0, 5.0)));
        assert!(!fence.breached(&at(15.0, 5.0)), "the lower arm");
        assert!(!fence.breached(&at(5.0, 15.0)), "the upper arm");
        assert!(fence.breached(&at(15.0, 15.0)), "the notch is outside");
        assert!(fence.breached(&at(-1.0, 5.0)));
    }

    #[test]
    fn circles_by_their_radius() {
        let o = GeoOrigin::default();
        let inclusion = vertex(&o, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 10.0, 0.0);
        let fence = Geofence::from_items(&[inclusion], &o);
        assert!(!fence.breached(&at(10.0, 29.9)));
        assert!(!fence.breached(&at(-19.9, 0.0)));
        assert!(fence.breached(&at(10.0, 30.1)));
        assert!(fence.breached(&at(10.0 + 21.3, 21.3)), "√2·21.3 ≈ 30.1 m off the centre");
        let exclusion = vertex(&o, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, 0.0, 0.0);
        let fence = Geofence::from_items(&[exclusion], &o);
        assert!(fence.breached(&at(3.0, 3.0)), "√18 ≈ 4.24 m from the centre");
        assert!(!fence.breached(&at(4.0, 4.0)), "√32 ≈ 5.66 m");
    }

    #[test]
    fn an_exclusion_inside_an_inclusion_and_two_inclusions() {
        let o = GeoOrigin::default();
        let mut items = polygon(&o, INCLUSION, &[(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)]);
        items.extend(polygon(&o, EXCLUSION, &[(10.0, -5.0), (20.0, -5.0), (20.0, 5.0), (10.0, 5.0)]));
        // A second inclusion far east: inside either one is allowed.
        items.push(vertex(&o, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 10.0, 200.0, 0.0));
        let fence = Geofence::from_items(&items, &o);
        assert!(!fence.breached(&at(0.0, 0.0)));
        assert!(fence.breached(&at(15.0, 0.0)), "inside the exclusion");
        assert!(!fence.breached(&at(25.0, 0.0)));
        assert!(fence.breached(&at(100.0, 0.0)), "between the inclusions");
        assert!(!fence.breached(&at(205.0, 0.0)), "inside the second inclusion");
    }

    #[test]
    fn a_polygon_whose_vertices_do_not_add_up_draws_nothing() {
        let o = GeoOrigin::default();
        let mut items = polygon(&o, EXCLUSION, &[(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]);
        items.truncate(3);
        assert!(Geofence::from_items(&items, &o).is_empty());
    }
}
