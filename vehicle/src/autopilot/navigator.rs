//! Guidance for the auto modes (PX4's navigator with its FlightTaskAuto, simplified): a
//! straight [`Leg`] from where the vehicle's setpoint is to a target, flown along the line
//! with a trapezoidal speed profile that the tracking controller (TT) follows as position,
//! velocity and acceleration feedforward. Pure: every step takes the time as an argument.
//!
//! The speed along the line is limited so that its horizontal part stays within the cruise
//! speed (MPC_XY_CRUISE, or a DO_CHANGE_SPEED) and its vertical part within the auto climb or
//! descent speed (MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN); the acceleration likewise by
//! MPC_ACC_HOR and MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX. PX4 also limits jerk (MPC_JERK_AUTO);
//! this profile does not.

use nalgebra::Vector3;
use rendezvous_common::time::SimTime;

use crate::control::Setpoint;

/// [m] Legs shorter than this are already flown.
const MIN_LEG_M: f64 = 1e-6;

/// The speeds, accelerations and acceptance radii of the auto modes, in SI units, from the
/// parameters (see `ParamTable::settings`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavSettings {
    /// [m/s] Horizontal cruise speed: MPC_XY_CRUISE, never above MPC_XY_VEL_MAX (PX4 clamps
    /// it so too).
    pub cruise_speed_mps: f64,
    /// [m/s] MPC_Z_V_AUTO_UP, never above MPC_Z_VEL_MAX_UP.
    pub climb_speed_mps: f64,
    /// [m/s] MPC_Z_V_AUTO_DN, never above MPC_Z_VEL_MAX_DN.
    pub descent_speed_mps: f64,
    /// [m/s] MPC_XY_VEL_MAX: no speed override goes above it.
    pub max_speed_xy_mps: f64,
    /// [m/s] MPC_Z_VEL_MAX_UP.
    pub max_climb_mps: f64,
    /// [m/s] MPC_Z_VEL_MAX_DN.
    pub max_descent_mps: f64,
    /// [m/s²] MPC_ACC_HOR.
    pub accel_xy_mps2: f64,
    /// [m/s²] MPC_ACC_UP_MAX.
    pub accel_up_mps2: f64,
    /// [m/s²] MPC_ACC_DOWN_MAX.
    pub accel_down_mps2: f64,
    /// [m] NAV_ACC_RAD: horizontal acceptance radius of a waypoint that gives none.
    pub acceptance_radius_m: f64,
    /// [m] NAV_MC_ALT_RAD: vertical acceptance of a waypoint.
    pub altitude_acceptance_m: f64,
    /// [m] RTL_RETURN_ALT above the return destination.
    pub rtl_return_altitude_m: f64,
    /// [m] RTL_DESCEND_ALT above the return destination.
    pub rtl_descend_altitude_m: f64,
    /// [s] RTL_LAND_DELAY; `None` (−1): loiter at RTL_DESCEND_ALT without landing.
    pub rtl_land_delay_s: Option<f64>,
}

/// Speed limits for one leg [m/s], after any DO_CHANGE_SPEED or DO_REPOSITION speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegSpeeds {
    /// [m/s]
    pub horizontal_mps: f64,
    /// [m/s]
    pub climb_mps: f64,
    /// [m/s]
    pub descent_mps: f64,
}

/// Speed overrides that persist across auto modes (DO_CHANGE_SPEED), `None`: the parameter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedOverrides {
    /// [m/s]
    pub horizontal_mps: Option<f64>,
    /// [m/s]
    pub climb_mps: Option<f64>,
    /// [m/s]
    pub descent_mps: Option<f64>,
}

impl SpeedOverrides {
    /// The speeds a leg flies with: an override capped by the tracking law's limits, else
    /// the parameter.
    pub fn speeds(&self, nav: &NavSettings) -> LegSpeeds {
        LegSpeeds {
            horizontal_mps: self.horizontal_mps.map_or(nav.cruise_speed_mps, |v| v.min(nav.max_speed_xy_mps)),
            climb_mps: self.climb_mps.map_or(nav.climb_speed_mps, |v| v.min(nav.max_climb_mps)),
            descent_mps: self.descent_mps.map_or(nav.descent_speed_mps, |v| v.min(nav.max_descent_mps)),
        }
    }
}

/// A straight flight from `start_m` to `target_m` [m, ENU] at heading `yaw_rad`, stepped in
/// time: `s_m` along the line at `speed_mps`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    start_m: Vector3<f64>,
    target_m: Vector3<f64>,
    yaw_rad: f64,
    /// [m] Distance flown along the line.
    s_m: f64,
    /// [m/s] Speed along the line.
    speed_mps: f64,
    /// [m/s²] Last step's acceleration along the line.
    accel_mps2: f64,
    last: Option<SimTime>,
}

impl Leg {
    /// From `start_m`, at rest.
    pub fn new(start_m: Vector3<f64>, target_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Leg { start_m, target_m, yaw_rad, s_m: 0.0, speed_mps: 0.0, accel_mps2: 0.0, last: None }
    }

    /// From a setpoint being flown (position `from_m`, velocity `velocity_mps`): the part of
    /// the velocity along the new line carries over, so a new target never jerks the vehicle
    /// to a stop first.
    pub fn redirect(
        from_m: Vector3<f64>,
        velocity_mps: Vector3<f64>,
        target_m: Vector3<f64>,
        yaw_rad: f64,
    ) -> Self {
        let mut leg = Leg::new(from_m, target_m, yaw_rad);
        if let Some(u) = leg.direction() {
            leg.speed_mps = velocity_mps.dot(&u).max(0.0);
        }
        leg
    }

    pub fn target_m(&self) -> Vector3<f64> {
        self.target_m
    }

    pub fn yaw_rad(&self) -> f64 {
        self.yaw_rad
    }

    /// [m]
    pub fn length_m(&self) -> f64 {
        (self.target_m - self.start_m).norm()
    }

    fn direction(&self) -> Option<Vector3<f64>> {
        let d = self.target_m - self.start_m;
        let n = d.norm();
        (n > MIN_LEG_M).then(|| d / n)
    }

    /// The setpoint has reached the target.
    pub fn done(&self) -> bool {
        self.s_m >= self.length_m() - MIN_LEG_M
    }

    /// [m] Where the setpoint is now.
    pub fn position_m(&self) -> Vector3<f64> {
        match self.direction() {
            Some(u) => self.start_m + u * self.s_m,
            None => self.target_m,
        }
    }

    /// [m/s] The setpoint's velocity now.
    pub fn velocity_mps(&self) -> Vector3<f64> {
        self.direction().map_or_else(Vector3::zeros, |u| u * self.speed_mps)
    }

    /// (speed [m/s], acceleration [m/s²]) limits along the line for direction `u`: the
    /// largest ones whose horizontal and vertical parts stay within their own limits.
    fn line_limits(u: &Vector3<f64>, speeds: &LegSpeeds, nav: &NavSettings) -> (f64, f64) {
        let xy = u.xy().norm();
        let z = u.z.abs();
        let (vz, az) = if u.z >= 0.0 {
            (speeds.climb_mps, nav.accel_up_mps2)
        } else {
            (speeds.descent_mps, nav.accel_down_mps2)
        };
        let cap = |limit: f64, part: f64| if part > 1e-9 { limit / part } else { f64::INFINITY };
        let v = cap(speeds.horizontal_mps, xy).min(cap(vz, z));
        let a = cap(nav.accel_xy_mps2, xy).min(cap(az, z));
        (v.max(0.0), a.max(1e-3))
    }

    /// Advances the profile to `now` and returns the setpoint for the controller: speed up at
    /// the acceleration limit to the speed limit, and down again to stop at the target (a
    /// speed above the limit, after a speed change, comes down at the acceleration limit).
    pub fn step(&mut self, now: SimTime, speeds: &LegSpeeds, nav: &NavSettings) -> Setpoint {
        let dt_s = self.last.map_or(0.0, |t| now.saturating_since(t).as_secs_f64());
        self.last = Some(now);
        let Some(u) = self.direction() else {
            self.speed_mps = 0.0;
            return Setpoint::hold(self.target_m, self.yaw_rad);
        };
        let length = self.length_m();
        if dt_s > 0.0 && !self.done() {
            let (v_max, a_max) = Self::line_limits(&u, speeds, nav);
            let remaining = (length - self.s_m).max(0.0);
            // The speed that, flown for this step, still stops at the target decelerating at
            // a_max: v = sqrt(2·a·(remaining − v·dt)), solved for v.
            let a_dt = a_max * dt_s;
            let v_brake = (a_dt * a_dt + 2.0 * a_max * remaining).sqrt() - a_dt;
            let v_before = self.speed_mps;
            let v = if v_before > v_brake {
                // On the braking curve (or past it, after a redirect): follow it down.
                v_brake
            } else if v_before > v_max {
                (v_before - a_max * dt_s).max(v_max)
            } else {
                (v_before + a_max * dt_s).min(v_max).min(v_brake)
            };
            self.s_m = (self.s_m + v * dt_s).min(length);
            self.speed_mps = if self.done() { 0.0 } else { v };
            self.accel_mps2 = (self.speed_mps - v_before) / dt_s;
        }
        if self.done() {
            self.s_m = length;
            self.speed_mps = 0.0;
            self.accel_mps2 = 0.0;
        }
        Setpoint::trajectory(self.position_m(), u * self.speed_mps, u * self.accel_mps2, self.yaw_rad)
    }

    /// Whether `position_m` [m] is within `radius_m` horizontally and `altitude_m`
    /// vertically of the target.
    pub fn within(&self, position_m: &Vector3<f64>, radius_m: f64, altitude_m: f64) -> bool {
        let d = position_m - self.target_m;
        d.xy().norm() <= radius_m && d.z.abs() <= altitude_m
    }
}

/// The settings the guidance tests fly with: a crazyflie-like vehicle's limits, PX4's RTL
/// altitudes.
#[cfg(test)]
pub(crate) fn test_settings() -> NavSettings {
    NavSettings {
        cruise_speed_mps: 3.0,
        climb_speed_mps: 2.0,
        descent_speed_mps: 1.5,
        max_speed_xy_mps: 3.0,
        max_climb_mps: 2.0,
        max_descent_mps: 1.5,
        accel_xy_mps2: 3.0,
        accel_up_mps2: 4.0,
        accel_down_mps2: 3.0,
        acceptance_radius_m: 10.0,
        altitude_acceptance_m: 0.8,
        rtl_return_altitude_m: 60.0,
        rtl_descend_altitude_m: 30.0,
        rtl_land_delay_s: Some(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rendezvous_common::time::SimDuration;

    fn nav() -> NavSettings {
        test_settings()
    }

    fn speeds(n: &NavSettings) -> LegSpeeds {
        SpeedOverrides::default().speeds(n)
    }

    /// Steps a leg at 1 kHz until done; returns (time [s], largest speed [m/s], largest
    /// |acceleration| [m/s²]).
    fn fly(leg: &mut Leg, sp: &LegSpeeds, n: &NavSettings) -> (f64, f64, f64) {
        let mut now = SimTime::ZERO;
        let (mut v_max, mut a_max) = (0.0f64, 0.0f64);
        leg.step(now, sp, n);
        while !leg.done() {
            now += SimDuration::from_millis(1);
            let s = leg.step(now, sp, n);
            let v = Vector3::from(s.velocity_mps.map(|v| v.unwrap()));
            let a = Vector3::from(s.acceleration_mps2.map(|a| a.unwrap()));
            v_max = v_max.max(v.norm());
            a_max = a_max.max(a.norm());
            assert!(now.as_secs_f64() < 100.0, "never arrives");
        }
        (now.as_secs_f64(), v_max, a_max)
    }

    #[test]
    fn a_horizontal_leg_is_a_trapezoid_at_cruise_speed_and_mpc_acc_hor() {
        let n = nav();
        let mut leg = Leg::new(Vector3::zeros(), Vector3::new(30.0, 0.0, 0.0), 0.0);
        let (t, v, a) = fly(&mut leg, &speeds(&n), &n);
        // 1 s up to 3 m/s over 1.5 m, 1 s down over 1.5 m, 27 m at 3 m/s: 9 s + 2 s = 11 s.
        assert!((t - 11.0).abs() < 0.02, "{t}");
        assert!((v - 3.0).abs() < 1e-9, "{v}");
        assert!(a <= 3.0 + 1e-6, "{a}");
        assert_eq!(leg.position_m(), Vector3::new(30.0, 0.0, 0.0));
    }

    #[test]
    fn a_diagonal_leg_keeps_each_part_within_its_own_limit() {
        let n = nav();
        // 8 m east and 6 m down: along the line 0.8 horizontal, 0.6 vertical. Descent 1.5 m/s
        // caps the line speed at 2.5 m/s (2 m/s horizontal), below the 3 m/s cruise.
        let mut leg = Leg::new(Vector3::new(0.0, 0.0, 10.0), Vector3::new(8.0, 0.0, 4.0), 0.0);
        let (_, v, a) = fly(&mut leg, &speeds(&n), &n);
        assert!((v - 2.5).abs() < 1e-9, "{v}");
        // MPC_ACC_HOR 3 / 0.8 = 3.75; MPC_ACC_DOWN_MAX 3 / 0.6 = 5: 3.75 along the line.
        assert!(a <= 3.75 + 1e-6, "{a}");
    }

    #[test]
    fn a_speed_change_mid_leg_is_reached_at_the_acceleration_limit() {
        let n = nav();
        let mut leg = Leg::new(Vector3::zeros(), Vector3::new(100.0, 0.0, 0.0), 0.0);
        let fast = speeds(&n);
        let slow = LegSpeeds { horizontal_mps: 1.0, ..fast };
        let mut now = SimTime::ZERO;
        for _ in 0..5000 {
            leg.step(now, &fast, &n);
            now += SimDuration::from_millis(1);
        }
        assert!((leg.velocity_mps().x - 3.0).abs() < 1e-9);
        // 3 → 1 m/s at 3 m/s²: 0.667 s.
        for _ in 0..600 {
            leg.step(now, &slow, &n);
            now += SimDuration::from_millis(1);
        }
        assert!(leg.velocity_mps().x > 1.0);
        for _ in 0..100 {
            leg.step(now, &slow, &n);
            now += SimDuration::from_millis(1);
        }
        assert!((leg.velocity_mps().x - 1.0).abs() < 1e-9, "{}", leg.velocity_mps().x);
    }

    #[test]
    fn a_redirect_keeps_the_velocity_along_the_new_line_only() {
        let l =
            Leg::redirect(Vector3::zeros(), Vector3::new(2.0, 2.0, 0.0), Vector3::new(10.0, 0.0, 0.0), 1.0);
        assert_eq!(l.velocity_mps(), Vector3::new(2.0, 0.0, 0.0));
        let back =
            Leg::redirect(Vector3::zeros(), Vector3::new(2.0, 0.0, 0.0), Vector3::new(-10.0, 0.0, 0.0), 1.0);
        assert_eq!(back.velocity_mps(), Vector3::zeros(), "no speed carried backwards");
        // A redirect too fast to stop in time still ends exactly at the target.
        let n = nav();
        let mut short =
            Leg::redirect(Vector3::zeros(), Vector3::new(3.0, 0.0, 0.0), Vector3::new(0.5, 0.0, 0.0), 0.0);
        fly(&mut short, &speeds(&n), &n);
        assert_eq!(short.position_m(), Vector3::new(0.5, 0.0, 0.0));
        // A zero-length leg is flown at once and holds its target.
        let mut none = Leg::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(1.0, 2.0, 3.0), 0.5);
        assert!(none.done());
        let sp = none.step(SimTime::ZERO, &speeds(&n), &n);
        assert_eq!(sp, Setpoint::hold(Vector3::new(1.0, 2.0, 3.0), 0.5));
    }

    #[test]
    fn overrides_are_capped_by_the_tracking_limits() {
        let n = nav();
        let o = SpeedOverrides { horizontal_mps: Some(12.0), climb_mps: Some(0.5), descent_mps: None };
        let s = o.speeds(&n);
        assert_eq!((s.horizontal_mps, s.climb_mps, s.descent_mps), (3.0, 0.5, 1.5));
    }
}
