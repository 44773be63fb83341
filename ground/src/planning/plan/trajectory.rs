//! The planned trajectory: piecewise polynomials in the flat outputs x, y, z, yaw.
//!
//! Each segment keeps its coefficients on normalised time τ = (t − t_start) / T ∈ [0, 1], in
//! both the Bernstein basis (exact costs, as the solvers saw them) and the monomial basis
//! (fast Horner evaluation). Uniform time scaling leaves them unchanged: only durations move.

use super::poly::{BasisChange, cost_hessian, monomial_derivatives, quad_form};
use nalgebra::Vector3;
use rendezvous_common::model::GRAVITY_MPS2;

/// Flat outputs and their derivatives at one instant (ENU world frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlatState {
    /// [m]
    pub position_m: Vector3<f64>,
    /// [m/s]
    pub velocity_mps: Vector3<f64>,
    /// [m/s²]
    pub acceleration_mps2: Vector3<f64>,
    /// [m/s³]
    pub jerk_mps3: Vector3<f64>,
    /// [m/s⁴]
    pub snap_mps4: Vector3<f64>,
    /// [rad]
    pub yaw_rad: f64,
    /// [rad/s]
    pub yaw_rate_radps: f64,
    /// [rad/s²]
    pub yaw_accel_radps2: f64,
}

/// Integral costs in physical time: `∫ (p⁽⁴⁾)² dt` per axis [m²/s⁷] and `∫ ψ''² dt`
/// [rad²/s³].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisCosts {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

impl AxisCosts {
    /// x + y + z: the minimum-snap objective. [m²/s⁷]
    pub fn total(&self) -> f64 {
        self.x + self.y + self.z
    }
}

/// Extremes over the whole trajectory (found densely, refined by golden section).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peaks {
    /// max ‖v‖ [m/s]
    pub max_speed_mps: f64,
    /// max ‖a‖ [m/s²]
    pub max_accel_mps2: f64,
    /// max |v_i| per axis [m/s]
    pub max_axis_speed_mps: Vector3<f64>,
    /// max |a_i| per axis [m/s²]
    pub max_axis_accel_mps2: Vector3<f64>,
    /// max specific thrust ‖a + g ẑ‖ [m/s²]
    pub max_thrust_mps2: f64,
    /// max angle between a + g ẑ and ẑ (the tilt a flat-output tracker needs) [rad]
    pub max_tilt_rad: f64,
    /// max ‖v_xy‖ [m/s]
    pub max_speed_xy_mps: f64,
    /// max v_z, 0 if it never climbs [m/s]
    pub max_climb_mps: f64,
    /// max −v_z, 0 if it never descends [m/s]
    pub max_descent_mps: f64,
    /// max ‖a_xy‖ [m/s²]
    pub max_accel_xy_mps2: f64,
    /// max a_z (gravity excluded), 0 if never upward [m/s²]
    pub max_accel_up_mps2: f64,
    /// max −a_z (gravity excluded), 0 if never downward [m/s²]
    pub max_accel_down_mps2: f64,
}

/// Room for the coefficients of the highest order the planner accepts.
const MAX_COEFFICIENTS: usize = super::poly::MAX_ORDER + 1;

/// One segment's coefficients of x, y, z, yaw, inline.
type Coefficients = [[f64; MAX_COEFFICIENTS]; 4];

/// A time this close to a segment boundary, relative to the boundary's time (and at least
/// this many seconds), is at the boundary: cutting there would leave a sliver of a segment
/// whose higher derivatives, scaled by its duration to the minus j, are rounding noise.
const BOUNDARY_TOLERANCE_REL: f64 = 1e-12;

fn at_or_before(a_s: f64, b_s: f64) -> bool {
    a_s <= b_s + BOUNDARY_TOLERANCE_REL * b_s.abs().max(1.0)
}

/// One polynomial piece. Its coefficients live inline (no allocation per segment: long
/// chains build and copy trajectories of many thousands of them).
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    duration_s: f64,
    start_s: f64,
    /// order + 1; the rest of each array is zero.
    coefficients: usize,
    bernstein: [[f64; MAX_COEFFICIENTS]; 4],
    monomial: [[f64; MAX_COEFFICIENTS]; 4],
}

impl Segment {
    /// [s]
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Start time within the trajectory. [s]
    pub fn start_s(&self) -> f64 {
        self.start_s
    }

    /// Bernstein coefficients on τ of axis 0..4 (x, y, z [m], yaw [rad]).
    pub fn bernstein(&self, axis: usize) -> &[f64] {
        &self.bernstein[axis][..self.coefficients]
    }

    /// Monomial coefficients on τ (`p(τ) = Σ a_k τ^k`) of axis 0..4.
    pub fn coeffs(&self, axis: usize) -> &[f64] {
        &self.monomial[axis][..self.coefficients]
    }

    /// State at normalised time τ (not clamped).
    pub fn eval_tau(&self, tau: f64) -> FlatState {
        let inv = 1.0 / self.duration_s;
        let mut d = [[0.0; 5]; 3];
        for (axis, da) in d.iter_mut().enumerate() {
            *da = monomial_derivatives::<5>(self.coeffs(axis), tau);
        }
        let yaw = monomial_derivatives::<3>(self.coeffs(3), tau);
        let col = |j: usize| Vector3::new(d[0][j], d[1][j], d[2][j]) * inv.powi(j as i32);
        FlatState {
            position_m: col(0),
            velocity_mps: col(1),
            acceleration_mps2: col(2),
            jerk_mps3: col(3),
            snap_mps4: col(4),
            yaw_rad: yaw[0],
            yaw_rate_radps: yaw[1] * inv,
            yaw_accel_radps2: yaw[2] * inv * inv,
        }
    }

    /// Velocity [m/s] and acceleration [m/s²] at τ (cheaper than [`Self::eval_tau`]).
    pub(crate) fn kinematics(&self, tau: f64) -> (Vector3<f64>, Vector3<f64>) {
        let inv = 1.0 / self.duration_s;
        let mut v = Vector3::zeros();
        let mut a = Vector3::zeros();
        for axis in 0..3 {
            let d = monomial_derivatives::<3>(self.coeffs(axis), tau);
            v[axis] = d[1] * inv;
            a[axis] = d[2] * inv * inv;
        }
        (v, a)
    }

    /// The Bernstein coefficients of the pieces on [0, τ_c] and [τ_c, 1], per axis, each on
    /// its own normalised time (de Casteljau's subdivision: the first and last points of its
    /// successive levels). Exact up to rounding for any τ_c, and stable for τ_c in [0, 1]
    /// since every level is a convex combination of the one before.
    fn subdivided(&self, tau_c: f64) -> (Coefficients, Coefficients) {
        let n = self.coefficients - 1;
        let (mut left, mut right) = ([[0.0; MAX_COEFFICIENTS]; 4], [[0.0; MAX_COEFFICIENTS]; 4]);
        for axis in 0..4 {
            let mut level = self.bernstein[axis];
            left[axis][0] = level[0];
            right[axis][n] = level[n];
            for r in 1..=n {
                for i in 0..=n - r {
                    level[i] = (1.0 - tau_c) * level[i] + tau_c * level[i + 1];
                }
                left[axis][r] = level[0];
                right[axis][n - r] = level[n - r];
            }
        }
        (left, right)
    }

    /// Its piece on [0, τ_c], lasting `duration_s` [s] (τ_c of it) from the same start.
    /// The monomial coefficients are this one's scaled, a_k τ_c^k (p(τ_c σ) term by term), so
    /// that the piece evaluates as this segment does to the last few bits; the Bernstein ones
    /// (for the costs) come from de Casteljau.
    fn left_piece(&self, tau_c: f64, duration_s: f64) -> Segment {
        let (bernstein, _) = self.subdivided(tau_c);
        let mut monomial = self.monomial;
        for axis in &mut monomial {
            let mut power = 1.0;
            for a in axis.iter_mut().take(self.coefficients) {
                *a *= power;
                power *= tau_c;
            }
        }
        Segment { duration_s, bernstein, monomial, ..self.clone() }
    }

    /// Its piece on [τ_c, 1], lasting `duration_s` [s] and starting at `start_s` [s]. The
    /// monomial coefficients are the Taylor coefficients at τ_c, p⁽ʲ⁾(τ_c) (1 − τ_c)ʲ / j!
    /// (found as [`Self::eval_tau`] finds derivatives); the Bernstein ones come from de
    /// Casteljau.
    fn right_piece(&self, tau_c: f64, start_s: f64, duration_s: f64) -> Segment {
        let (_, bernstein) = self.subdivided(tau_c);
        let mut monomial = [[0.0; MAX_COEFFICIENTS]; 4];
        for (axis, out) in monomial.iter_mut().enumerate() {
            let derivatives = monomial_derivatives::<MAX_COEFFICIENTS>(self.coeffs(axis), tau_c);
            let (mut factorial, mut power) = (1.0, 1.0);
            for (j, o) in out.iter_mut().enumerate().take(self.coefficients) {
                if j > 0 {
                    factorial *= j as f64;
                    power *= 1.0 - tau_c;
                }
                *o = derivatives[j] * power / factorial;
            }
        }
        Segment { duration_s, start_s, bernstein, monomial, ..self.clone() }
    }

    /// The same segment starting at `start_s` [s].
    fn moved_to(&self, start_s: f64) -> Segment {
        Segment { start_s, ..self.clone() }
    }

    /// Position at τ. [m]
    pub(crate) fn position(&self, tau: f64) -> Vector3<f64> {
        let mut p = Vector3::zeros();
        for axis in 0..3 {
            p[axis] = monomial_derivatives::<1>(self.coeffs(axis), tau)[0];
        }
        p
    }
}

/// A planned trajectory through its waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    order: usize,
    segments: Vec<Segment>,
    waypoints: Vec<Vector3<f64>>,
    total_s: f64,
}

impl Trajectory {
    /// Builds from per-segment Bernstein coefficients `[x, y, z, yaw]` (each of length
    /// order + 1) and durations [s]. Inputs come from the solvers (already validated).
    pub(crate) fn from_bernstein(
        order: usize,
        durations_s: &[f64],
        coeffs: Vec<[Vec<f64>; 4]>,
        waypoints: Vec<Vector3<f64>>,
    ) -> Self {
        let change = BasisChange::new(order);
        let mut builder = TrajectoryBuilder::new(order, durations_s.len());
        for (&duration_s, bernstein) in durations_s.iter().zip(coeffs) {
            builder.push(&change, duration_s, |axis| &bernstein[axis]);
        }
        builder.finish(waypoints)
    }

    /// Polynomial order (degree).
    pub fn order(&self) -> usize {
        self.order
    }

    /// The pieces, in time order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The waypoints it passes through. [m]
    pub fn waypoints_m(&self) -> &[Vector3<f64>] {
        &self.waypoints
    }

    /// [s]
    pub fn total_time_s(&self) -> f64 {
        self.total_s
    }

    /// [s]
    pub fn segment_times_s(&self) -> Vec<f64> {
        self.segments.iter().map(|s| s.duration_s).collect()
    }

    /// Times at which the waypoints are reached (0 first, total last). [s]
    pub fn waypoint_times_s(&self) -> Vec<f64> {
        let mut t: Vec<f64> = self.segments.iter().map(|s| s.start_s).collect();
        t.push(self.total_s);
        t
    }

    /// State at `t_s` [s], clamped to [0, total]. A NaN time gives a NaN state.
    pub fn eval(&self, t_s: f64) -> FlatState {
        let t = t_s.clamp(0.0, self.total_s);
        let i =
            self.segments.partition_point(|s| s.start_s <= t).saturating_sub(1).min(self.segments.len() - 1);
        let seg = &self.segments[i];
        let tau = ((t - seg.start_s) / seg.duration_s).min(1.0);
        seg.eval_tau(if t.is_nan() { f64::NAN } else { tau.max(0.0) })
    }

    /// States every `dt_s` [s] from 0, plus the final instant. A non-positive or non-finite
    /// `dt_s` gives just the two end states.
    pub fn sample(&self, dt_s: f64) -> Vec<(f64, FlatState)> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return vec![(0.0, self.eval(0.0)), (self.total_s, self.eval(self.total_s))];
        }
        let steps = (self.total_s / dt_s).floor() as usize;
        let mut out: Vec<(f64, FlatState)> = (0..=steps)
            .map(|k| k as f64 * dt_s)
            .filter(|&t| t < self.total_s - 1e-12 * self.total_s.max(1.0))
            .map(|t| (t, self.eval(t)))
            .collect();
        out.push((self.total_s, self.eval(self.total_s)));
        out
    }

    /// The accelerations of [`Self::sample`] at the same times, without the rest of each
    /// state. [m/s²]
    pub fn sample_accelerations(&self, dt_s: f64) -> Vec<Vector3<f64>> {
        let times: Vec<f64> = if dt_s.is_finite() && dt_s > 0.0 {
            let steps = (self.total_s / dt_s).floor() as usize;
            let end = self.total_s - 1e-12 * self.total_s.max(1.0);
            (0..=steps).map(|k| k as f64 * dt_s).filter(|&t| t < end).chain([self.total_s]).collect()
        } else {
            vec![0.0, self.total_s]
        };
        self.walk(&times, |seg, tau| seg.kinematics(tau).1)
    }

    /// Positions at ascending times [s], clamped as in [`Self::eval`]. [m]
    pub fn positions_at(&self, ascending_times_s: &[f64]) -> Vec<Vector3<f64>> {
        self.walk(ascending_times_s, Segment::position)
    }

    /// `at(segment, τ)` at each of ascending times, found as [`Self::eval`] finds them but
    /// walking the segments in order instead of searching for each time.
    fn walk<T>(&self, ascending_times_s: &[f64], at: impl Fn(&Segment, f64) -> T) -> Vec<T> {
        let mut index = 0;
        ascending_times_s
            .iter()
            .map(|&t_s| {
                let t = t_s.clamp(0.0, self.total_s);
                // The last segment starting at or before t.
                while index + 1 < self.segments.len() && self.segments[index + 1].start_s <= t {
                    index += 1;
                }
                let seg = &self.segments[index];
                at(seg, ((t - seg.start_s) / seg.duration_s).clamp(0.0, 1.0))
            })
            .collect()
    }

    /// Exact costs from the Bernstein Hessians, in physical time.
    pub fn snap_cost(&self) -> AxisCosts {
        let h4 = cost_hessian(self.order, 4);
        let h2 = cost_hessian(self.order, 2);
        let mut c = [0.0; 4];
        for seg in &self.segments {
            for (axis, ca) in c.iter_mut().enumerate().take(3) {
                *ca += quad_form(&h4, seg.bernstein(axis)) / seg.duration_s.powi(7);
            }
            c[3] += quad_form(&h2, seg.bernstein(3)) / seg.duration_s.powi(3);
        }
        AxisCosts { x: c[0], y: c[1], z: c[2], yaw: c[3] }
    }

    /// The same path flown α times slower (durations × α): snap cost × α⁻⁷, yaw cost × α⁻³.
    /// A non-positive or non-finite α returns the trajectory unchanged; use
    /// [`Self::try_time_scaled`] to get the error instead.
    pub fn time_scaled(&self, alpha: f64) -> Trajectory {
        self.try_time_scaled(alpha).unwrap_or_else(|_| self.clone())
    }

    /// [`Self::time_scaled`], refusing a non-positive or non-finite α.
    pub fn try_time_scaled(&self, alpha: f64) -> Result<Trajectory, super::PlanError> {
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(super::PlanError::NotPositive { what: "time scale alpha".into(), value: alpha });
        }
        let mut out = self.clone();
        let mut start = 0.0;
        for seg in &mut out.segments {
            seg.duration_s *= alpha;
            seg.start_s = start;
            start += seg.duration_s;
        }
        out.total_s = start;
        Ok(out)
    }

    /// This plan up to `switch_s` [s], then `rest` from its own time 0 on, shifted to start at
    /// `switch_s`: how a plan in flight changes without touching what has already been flown.
    ///
    /// The segment of `self` that contains `switch_s` is cut there: its piece before the cut
    /// is the same polynomial on every axis and yaw (Bernstein coefficients by de Casteljau's
    /// subdivision, monomial ones scaled, so it evaluates as the uncut segment does);
    /// a switch at a segment boundary cuts nothing, a switch at 0 gives `rest`, a switch at the
    /// end appends `rest`. Whether the two meet smoothly is up to `rest`: the result is
    /// continuous at `switch_s` exactly as far as `rest` starts from `self`'s state there.
    ///
    /// Waypoints: those of `self` reached before `switch_s`, then `rest`'s (its first, where
    /// the result is at `switch_s`, is the switch point), so that they stay one per segment
    /// boundary ([`Self::waypoint_times_s`]).
    pub fn spliced(&self, switch_s: f64, rest: &Trajectory) -> Result<Trajectory, super::PlanError> {
        if rest.order != self.order {
            return Err(super::PlanError::OrderMismatch { plan: self.order, rest: rest.order });
        }
        let (mut segments, mut waypoints) = self.before(switch_s)?;
        segments.extend(rest.segments.iter().map(|seg| seg.moved_to(switch_s + seg.start_s)));
        waypoints.extend_from_slice(&rest.waypoints);
        Ok(Trajectory { order: self.order, segments, waypoints, total_s: switch_s + rest.total_s })
    }

    /// The rest of this plan from `from_s` [s] on, on its own clock (`from_s` becomes 0): the
    /// segment containing `from_s` cut there as in [`Self::spliced`]. Waypoints: the point at
    /// `from_s`, then those reached after it. Nothing is left from the end on: an error.
    pub fn remainder(&self, from_s: f64) -> Result<Trajectory, super::PlanError> {
        self.check_inside("from_s", from_s)?;
        let times = self.waypoint_times_s();
        // The segment in which from_s lies, a boundary counting as the next segment's start.
        let Some(first) = (0..self.segments.len()).find(|&i| !at_or_before(times[i + 1], from_s)) else {
            return Err(super::PlanError::OutsidePlan {
                what: "from_s",
                time_s: from_s,
                total_s: self.total_s,
            });
        };
        let seg = &self.segments[first];
        let (head, point) = if at_or_before(from_s, times[first]) {
            (seg.moved_to(0.0), self.waypoints[first])
        } else {
            let tau_c = (from_s - seg.start_s) / seg.duration_s;
            let head = seg.right_piece(tau_c, 0.0, times[first + 1] - from_s);
            let point = head.position(0.0);
            (head, point)
        };
        let mut segments = Vec::with_capacity(self.segments.len() - first);
        segments.push(head);
        segments.extend(self.segments[first + 1..].iter().map(|seg| seg.moved_to(seg.start_s - from_s)));
        let mut waypoints = vec![point];
        waypoints.extend_from_slice(&self.waypoints[first + 1..]);
        Ok(Trajectory { order: self.order, segments, waypoints, total_s: self.total_s - from_s })
    }

    /// This plan with a standstill written into it: as planned up to `at_s` [s], then at
    /// rest at the plan's point and yaw there for `hold_s` [s], then the rest of the plan
    /// from `at_s` on, `hold_s` later. Position and yaw are continuous at both ends of the
    /// standstill; velocity and its derivatives drop to zero at its start and come back at
    /// its end (where the plan had them). Waypoints: those before `at_s`, the held point
    /// (where the standstill starts and where it ends), then the plan's after `at_s`.
    /// `at_s` must lie before the plan's end, `hold_s` be positive.
    pub fn held(&self, at_s: f64, hold_s: f64) -> Result<Trajectory, super::PlanError> {
        if !(hold_s.is_finite() && hold_s > 0.0) {
            return Err(super::PlanError::NotPositive { what: "hold_s".into(), value: hold_s });
        }
        let rest = self.remainder(at_s)?;
        let (mut segments, mut waypoints) = self.before(at_s)?;
        let state = self.eval(at_s);
        let value = |axis: usize| if axis < 3 { state.position_m[axis] } else { state.yaw_rad };
        let mut standstill = Segment {
            duration_s: hold_s,
            start_s: at_s,
            coefficients: self.order + 1,
            bernstein: [[0.0; MAX_COEFFICIENTS]; 4],
            monomial: [[0.0; MAX_COEFFICIENTS]; 4],
        };
        for axis in 0..4 {
            // A constant: every Bernstein coefficient the value, the monomial's constant term.
            standstill.bernstein[axis][..self.order + 1].fill(value(axis));
            standstill.monomial[axis][0] = value(axis);
        }
        segments.push(standstill);
        waypoints.push(state.position_m);
        segments.extend(rest.segments.iter().map(|seg| seg.moved_to(at_s + hold_s + seg.start_s)));
        waypoints.extend_from_slice(&rest.waypoints);
        Ok(Trajectory { order: self.order, segments, waypoints, total_s: self.total_s + hold_s })
    }

    /// The segments flown before `switch_s` [s] (the one containing it cut there) and the
    /// waypoints at their starts.
    fn before(&self, switch_s: f64) -> Result<(Vec<Segment>, Vec<Vector3<f64>>), super::PlanError> {
        self.check_inside("switch_s", switch_s)?;
        let times = self.waypoint_times_s();
        let mut segments = Vec::new();
        let mut waypoints = Vec::new();
        for (i, seg) in self.segments.iter().enumerate() {
            if at_or_before(switch_s, times[i]) {
                break;
            }
            waypoints.push(self.waypoints[i]);
            if at_or_before(times[i + 1], switch_s) {
                segments.push(seg.clone());
                continue;
            }
            let duration_s = switch_s - seg.start_s;
            segments.push(seg.left_piece(duration_s / seg.duration_s, duration_s));
            break;
        }
        Ok((segments, waypoints))
    }

    fn check_inside(&self, what: &'static str, time_s: f64) -> Result<(), super::PlanError> {
        if (0.0..=self.total_s).contains(&time_s) {
            Ok(())
        } else {
            Err(super::PlanError::OutsidePlan { what, time_s, total_s: self.total_s })
        }
    }

    /// Peaks over the whole trajectory, accurate to ~1e-9 relative (dense samples, then
    /// golden section around every near-maximal sample).
    pub fn peaks(&self) -> Peaks {
        self.peaks_with(200)
    }

    /// [`Self::peaks`] with `points` dense samples per segment (at least 16).
    pub fn peaks_with(&self, points: usize) -> Peaks {
        let points = points.max(16);
        let mut best = [0.0f64; PEAK_QUANTITIES];
        let mut values = vec![[0.0; PEAK_QUANTITIES]; points + 1];
        for seg in &self.segments {
            for (k, v) in values.iter_mut().enumerate() {
                let (vel, acc) = seg.kinematics(k as f64 / points as f64);
                *v = peak_quantities(vel, acc);
            }
            for (q, b) in best.iter_mut().enumerate() {
                let f = |tau: f64| {
                    let (vel, acc) = seg.kinematics(tau);
                    peak_quantity(q, vel, acc)
                };
                let seg_max = values.iter().map(|v| v[q]).fold(f64::MIN, f64::max);
                // Samples within 1% of the segment's best may hide the true maximum.
                let threshold = seg_max - 1e-2 * seg_max.abs();
                for (_, value) in refined_maxima(&f, points, |k| values[k][q], threshold) {
                    *b = b.max(value);
                }
            }
        }
        Peaks {
            max_speed_mps: best[0],
            max_accel_mps2: best[1],
            max_axis_speed_mps: Vector3::new(best[2], best[3], best[4]),
            max_axis_accel_mps2: Vector3::new(best[5], best[6], best[7]),
            max_thrust_mps2: best[8],
            max_tilt_rad: best[9],
            // Signed quantities start from 0 in `best`, so a plan that never climbs has 0.
            max_speed_xy_mps: best[10],
            max_climb_mps: best[11],
            max_descent_mps: best[12],
            max_accel_xy_mps2: best[13],
            max_accel_up_mps2: best[14],
            max_accel_down_mps2: best[15],
        }
    }
}

/// Builds a [`Trajectory`] one segment at a time from Bernstein coefficients.
pub(crate) struct TrajectoryBuilder {
    order: usize,
    segments: Vec<Segment>,
    start_s: f64,
}

impl TrajectoryBuilder {
    pub(crate) fn new(order: usize, capacity: usize) -> Self {
        Self { order, segments: Vec::with_capacity(capacity), start_s: 0.0 }
    }

    /// Appends a segment of `duration_s` [s] whose Bernstein coefficients on axis 0..4 are
    /// `bernstein(axis)` (order + 1 of them).
    pub(crate) fn push<'a>(
        &mut self,
        change: &BasisChange,
        duration_s: f64,
        bernstein: impl Fn(usize) -> &'a [f64],
    ) {
        let coefficients = self.order + 1;
        let mut seg = Segment {
            duration_s,
            start_s: self.start_s,
            coefficients,
            bernstein: [[0.0; MAX_COEFFICIENTS]; 4],
            monomial: [[0.0; MAX_COEFFICIENTS]; 4],
        };
        for axis in 0..4 {
            seg.bernstein[axis][..coefficients].copy_from_slice(bernstein(axis));
            change.apply_into(&seg.bernstein[axis][..coefficients], &mut seg.monomial[axis][..coefficients]);
        }
        self.start_s += duration_s;
        self.segments.push(seg);
    }

    pub(crate) fn finish(self, waypoints: Vec<Vector3<f64>>) -> Trajectory {
        Trajectory { order: self.order, segments: self.segments, waypoints, total_s: self.start_s }
    }
}

const PEAK_QUANTITIES: usize = 16;

/// Entry `q` of [`peak_quantities`] alone (the refinement needs one at a time, and the tilt's
/// arctangent dominates the cost of all of them).
fn peak_quantity(q: usize, v: Vector3<f64>, a: Vector3<f64>) -> f64 {
    match q {
        0 => v.norm(),
        1 => a.norm(),
        2..=4 => v[q - 2].abs(),
        5..=7 => a[q - 5].abs(),
        8 => (a + Vector3::new(0.0, 0.0, GRAVITY_MPS2)).norm(),
        10 => v.xy().norm(),
        11 => v.z,
        12 => -v.z,
        13 => a.xy().norm(),
        14 => a.z,
        15 => -a.z,
        _ => peak_quantities(v, a)[q],
    }
}

fn peak_quantities(v: Vector3<f64>, a: Vector3<f64>) -> [f64; PEAK_QUANTITIES] {
    let thrust = a + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
    let tilt = thrust.xy().norm().atan2(thrust.z);
    [
        v.norm(),
        a.norm(),
        v.x.abs(),
        v.y.abs(),
        v.z.abs(),
        a.x.abs(),
        a.y.abs(),
        a.z.abs(),
        thrust.norm(),
        tilt,
        v.xy().norm(),
        v.z,
        -v.z,
        a.xy().norm(),
        a.z,
        -a.z,
    ]
}

/// Local maxima of `f` on [0, 1] among `points + 1` samples (`sampled(k)` = f(k/points)) whose
/// sampled value is ≥ `threshold`, each refined by golden section on its two neighbouring
/// intervals: (τ, value).
pub(crate) fn refined_maxima(
    f: &dyn Fn(f64) -> f64,
    points: usize,
    sampled: impl Fn(usize) -> f64,
    threshold: f64,
) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for k in 0..=points {
        let v = sampled(k);
        let left_ok = k == 0 || v >= sampled(k - 1);
        let right_ok = k == points || v > sampled(k + 1);
        if v >= threshold && left_ok && right_ok {
            let lo = k.saturating_sub(1) as f64 / points as f64;
            let hi = (k + 1).min(points) as f64 / points as f64;
            let (tau, value) = golden_max(f, lo, hi);
            out.push(if value >= v { (tau, value) } else { (k as f64 / points as f64, v) });
        }
    }
    out
}

/// Golden-section search for the maximum of a unimodal `f` on [lo, hi], ends included.
pub(crate) fn golden_max(f: &dyn Fn(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    const INV_PHI: f64 = 0.618_033_988_749_894_8;
    let (mut a, mut b) = (lo, hi);
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    // 40 steps shrink an interval of 1e-2 to ~4e-11.
    for _ in 0..40 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = f(d);
        }
    }
    let mut best = if fc > fd { (c, fc) } else { (d, fd) };
    for t in [lo, hi] {
        let v = f(t);
        if v > best.1 {
            best = (t, v);
        }
    }
    best
}

#[cfg(test)]
#[path = "splice_tests.rs"]
mod splice_tests;
