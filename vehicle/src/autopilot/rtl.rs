//! AUTO.RTL as PX4 flies it for a multicopter (`navigator/rtl_direct.cpp`): climb to the
//! return altitude, fly to the destination (home, or the closest rally point), descend to
//! RTL_DESCEND_ALT, wait RTL_LAND_DELAY (−1: forever), land. The land detector and the
//! auto-disarm of the autopilot end it. Pure: time and position come in as arguments.
//!
//! Simplified against PX4: the return altitude is max(current, RTL_RETURN_ALT above the
//! destination) everywhere (PX4's RTL_MIN_DIST / RTL_CONE_ANG cone near home is not
//! modelled), and the heading is kept (PX4 turns toward the destination).

use nalgebra::Vector3;
use rendezvous_common::time::{SimDuration, SimTime};

use super::navigator::{Leg, LegSpeeds, NavSettings};
use crate::control::Setpoint;

/// Where AUTO.RTL is in its sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RtlPhase {
    /// Straight up to the return altitude.
    Climb,
    /// Level at the return altitude to above the destination.
    Return,
    /// Down to RTL_DESCEND_ALT above the destination.
    Descend,
    /// Holding above the destination until this time (`None`: forever, RTL_LAND_DELAY −1).
    Loiter { until: Option<SimTime> },
    /// Descending at MPC_LAND_SPEED to touchdown.
    Land,
}

/// One return, from its start to touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rtl {
    phase: RtlPhase,
    /// [m] ENU, the ground point to land on.
    destination_m: Vector3<f64>,
    /// [m] ENU z of the return leg.
    return_z_m: f64,
    /// [m] ENU z of the loiter before landing.
    descend_z_m: f64,
    leg: Leg,
}

impl Rtl {
    /// A return starting from the vehicle at `position_m` [m] moving at `velocity_mps`
    /// [m/s], heading `yaw_rad`, to `destination_m` [m] (ENU, on the ground there).
    pub fn start(
        position_m: Vector3<f64>,
        velocity_mps: Vector3<f64>,
        yaw_rad: f64,
        destination_m: Vector3<f64>,
        nav: &NavSettings,
    ) -> Self {
        let return_z_m = position_m.z.max(destination_m.z + nav.rtl_return_altitude_m);
        // Never climb to descend: a return below RTL_DESCEND_ALT loiters where it returned.
        let descend_z_m = (destination_m.z + nav.rtl_descend_altitude_m).min(return_z_m);
        let top = Vector3::new(position_m.x, position_m.y, return_z_m);
        Rtl {
            phase: RtlPhase::Climb,
            destination_m,
            return_z_m,
            descend_z_m,
            leg: Leg::redirect(position_m, velocity_mps, top, yaw_rad),
        }
    }

    pub fn phase(&self) -> RtlPhase {
        self.phase
    }

    /// [m] ENU.
    pub fn destination_m(&self) -> Vector3<f64> {
        self.destination_m
    }

    /// [m] ENU z flown back at.
    pub fn return_z_m(&self) -> f64 {
        self.return_z_m
    }

    /// [m] ENU z of the loiter before landing.
    pub fn descend_z_m(&self) -> f64 {
        self.descend_z_m
    }

    /// Advances the phases for the vehicle at `position_m` [m] and returns the setpoint;
    /// `speeds` is read every step, so a DO_CHANGE_SPEED acts at once.
    pub fn step(
        &mut self,
        now: SimTime,
        position_m: &Vector3<f64>,
        speeds: &LegSpeeds,
        nav: &NavSettings,
        land_speed_mps: f64,
    ) -> Setpoint {
        let arrived = |leg: &Leg| {
            leg.done() && leg.within(position_m, nav.acceptance_radius_m, nav.altitude_acceptance_m)
        };
        let yaw = self.leg.yaw_rad();
        let above = |z: f64| Vector3::new(self.destination_m.x, self.destination_m.y, z);
        match self.phase {
            RtlPhase::Climb if arrived(&self.leg) => {
                self.phase = RtlPhase::Return;
                self.leg = Leg::new(self.leg.target_m(), above(self.return_z_m), yaw);
            }
            RtlPhase::Return if arrived(&self.leg) => {
                self.phase = RtlPhase::Descend;
                self.leg = Leg::new(self.leg.target_m(), above(self.descend_z_m), yaw);
            }
            RtlPhase::Descend if arrived(&self.leg) => {
                let until = nav.rtl_land_delay_s.map(|d| now + SimDuration::from_secs_f64(d));
                self.phase = RtlPhase::Loiter { until };
            }
            RtlPhase::Loiter { until: Some(t) } if now >= t => self.phase = RtlPhase::Land,
            _ => {}
        }
        match self.phase {
            RtlPhase::Land => Setpoint {
                position_m: [Some(self.destination_m.x), Some(self.destination_m.y), None],
                velocity_mps: [Some(0.0), Some(0.0), Some(-land_speed_mps)],
                yaw_rad: Some(yaw),
                ..Default::default()
            },
            _ => self.leg.step(now, speeds, nav),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nav(return_alt: f64, descend_alt: f64, delay: Option<f64>) -> NavSettings {
        NavSettings {
            rtl_return_altitude_m: return_alt,
            rtl_descend_altitude_m: descend_alt,
            rtl_land_delay_s: delay,
            ..super::super::navigator::test_settings()
        }
    }

    const SPEEDS: LegSpeeds = LegSpeeds { horizontal_mps: 3.0, climb_mps: 2.0, descent_mps: 1.5 };

    #[test]
    fn climb_return_descend_wait_land_in_order_at_the_parameter_altitudes() {
        // From 5 m up, 40 m east and 30 m north of home at 0: return at RTL_RETURN_ALT 12 m,
        // loiter at RTL_DESCEND_ALT 6 m for RTL_LAND_DELAY 2 s, then land.
        let n = nav(12.0, 6.0, Some(2.0));
        let start = Vector3::new(40.0, 30.0, 5.0);
        let mut rtl = Rtl::start(start, Vector3::zeros(), 0.3, Vector3::zeros(), &n);
        assert_eq!((rtl.return_z_m(), rtl.descend_z_m()), (12.0, 6.0));
        let seen = phases_from(&mut rtl, &n, start, 60.0);
        let names: Vec<_> = seen.iter().map(|(p, ..)| std::mem::discriminant(p)).collect();
        let want = [
            RtlPhase::Climb,
            RtlPhase::Return,
            RtlPhase::Descend,
            RtlPhase::Loiter { until: None },
            RtlPhase::Land,
        ]
        .map(|p| std::mem::discriminant(&p));
        assert_eq!(names[..], want[..], "{seen:?}");
        let at = |i: usize| seen[i].2;
        // The return starts at the top of a vertical climb over the start point.
        assert!((at(1) - Vector3::new(40.0, 30.0, 12.0)).norm() < 1e-9, "{:?}", at(1));
        // The descent starts above home at the return altitude, the loiter at 6 m above it.
        assert!((at(2) - Vector3::new(0.0, 0.0, 12.0)).norm() < 1e-9, "{:?}", at(2));
        assert!((at(3) - Vector3::new(0.0, 0.0, 6.0)).norm() < 1e-9, "{:?}", at(3));
        // The landing begins RTL_LAND_DELAY after the loiter did.
        assert!((seen[4].1 - seen[3].1 - 2.0).abs() < 0.002, "{seen:?}");
        // Climb 7 m at 2 m/s (plus the acceleration ramps) takes about 3.5 s; the return
        // leg 50 m at 3 m/s, about 17.7 s: the return altitude is reached in between.
        let climb_s = seen[1].1 - seen[0].1;
        assert!((3.5..4.5).contains(&climb_s), "{climb_s}");
        let return_s = seen[2].1 - seen[1].1;
        assert!((50.0 / 3.0..50.0 / 3.0 + 1.5).contains(&return_s), "{return_s}");
    }

    /// Flies the return with a vehicle at `p0` that then sits exactly on its setpoint (a
    /// perfect tracker) and lands at the commanded speed, 1 ms steps; returns the phases in
    /// order with the time [s] and vehicle position [m] at which each began.
    fn phases_from(
        rtl: &mut Rtl,
        n: &NavSettings,
        p0: Vector3<f64>,
        secs: f64,
    ) -> Vec<(RtlPhase, f64, Vector3<f64>)> {
        let mut now = SimTime::ZERO;
        let mut p = p0;
        let mut seen: Vec<(RtlPhase, f64, Vector3<f64>)> = Vec::new();
        let end = SimTime::ZERO + SimDuration::from_secs_f64(secs);
        while now < end {
            let before = rtl.phase();
            let sp = rtl.step(now, &p, &SPEEDS, n, 0.7);
            if std::mem::discriminant(&before) != std::mem::discriminant(&rtl.phase()) || seen.is_empty() {
                seen.push((rtl.phase(), now.as_secs_f64(), p));
            }
            p = match sp.position_m {
                [Some(x), Some(y), Some(z)] => Vector3::new(x, y, z),
                [Some(x), Some(y), None] => Vector3::new(x, y, (p.z - 0.7e-3).max(0.0)),
                other => panic!("{other:?}"),
            };
            now += SimDuration::from_millis(1);
        }
        seen
    }

    #[test]
    fn higher_than_the_return_altitude_returns_level_and_a_negative_delay_never_lands() {
        let n = nav(10.0, 4.0, None);
        let start = Vector3::new(20.0, 0.0, 15.0);
        let mut rtl = Rtl::start(start, Vector3::zeros(), 0.0, Vector3::new(0.0, 0.0, 0.0), &n);
        assert_eq!(rtl.return_z_m(), 15.0, "never lower than the vehicle is");
        let seen = phases_from(&mut rtl, &n, start, 120.0);
        assert!(matches!(rtl.phase(), RtlPhase::Loiter { until: None }), "{seen:?}");
        assert!(!seen.iter().any(|(p, ..)| *p == RtlPhase::Land));
        // Below RTL_DESCEND_ALT: no climb to it, a loiter at the return altitude.
        let low = nav(0.0, 6.0, Some(0.0));
        let rtl = Rtl::start(Vector3::new(5.0, 0.0, 3.0), Vector3::zeros(), 0.0, Vector3::zeros(), &low);
        assert_eq!((rtl.return_z_m(), rtl.descend_z_m()), (3.0, 3.0));
        // A rally point up a hill: the altitudes are above it.
        let hill = Vector3::new(100.0, 0.0, 20.0);
        let rtl =
            Rtl::start(Vector3::new(0.0, 0.0, 5.0), Vector3::zeros(), 0.0, hill, &nav(12.0, 6.0, Some(0.0)));
        assert_eq!((rtl.return_z_m(), rtl.descend_z_m()), (32.0, 26.0));
    }

    #[test]
    fn no_delay_lands_at_once_and_the_landing_is_over_the_destination() {
        let n = nav(8.0, 4.0, Some(0.0));
        let start = Vector3::new(0.0, 12.0, 8.0);
        let dest = Vector3::new(2.0, -3.0, 0.0);
        let mut rtl = Rtl::start(start, Vector3::zeros(), 0.0, dest, &n);
        let seen = phases_from(&mut rtl, &n, start, 40.0);
        let loiter = seen.iter().position(|(p, ..)| matches!(p, RtlPhase::Loiter { .. })).unwrap();
        assert_eq!(seen[loiter + 1].0, RtlPhase::Land);
        assert!((seen[loiter + 1].1 - seen[loiter].1).abs() < 0.002);
        let sp = rtl.step(SimTime::from_nanos(41_000_000_000), &dest, &SPEEDS, &n, 0.7);
        assert_eq!(sp.position_m, [Some(2.0), Some(-3.0), None]);
        assert_eq!(sp.velocity_mps[2], Some(-0.7));
    }
}
