//! Where a vehicle is along its plan, as its coordination manager (CM) sees it from
//! telemetry. Pure: samples and times in, estimates out.
//!
//! The *progress time* τ is the plan time whose point and velocity best match the vehicle's
//! state; the *lag* is mission time minus τ; the *ETA* is when the vehicle would reach its
//! target if it flew the rest of its plan at the plan's pace from where it is: the plan's
//! own arrival time (its end, where the coordination has it arrive) plus the lag.
//!
//! Each sample moves τ to the minimum of
//!
//! ```text
//! |p − P(τ)|² + (w_v · |v − V(τ)|)² + (σ_p · (τ − τ̂)/σ_τ)²
//! ```
//!
//! over a window after the last estimate, where τ̂ is the last estimate advanced at the
//! plan's pace. The last term is a weak prior: where the plan barely moves (at the start, at
//! the end, through a slow corner) position and velocity cannot tell plan times apart, and
//! the estimate then keeps the plan's pace instead of wandering. Wherever the plan moves,
//! a centimetre of position outweighs it. τ never goes back (a noisy sample cannot undo
//! progress), and it advances at most [`ProgressSettings::max_rate`] times the mission time
//! since the last sample, so a lost stretch of telemetry is caught up in one sample and a
//! noisy one cannot leap ahead.
//!
//! One sample's τ carries the telemetry's noise (a centimetre is 25 ms of plan time at
//! 0.4 m/s), so the lag is smoothed over [`ProgressSettings::smoothing_s`] before it is
//! reported: a coordination that acts on a spread of ETAs must not act on noise. The
//! reported progress is mission time minus that lag, kept monotone. Once the vehicle is
//! matched to the plan's end it is there: progress stays at the end, and the lag (and the
//! ETA) at what they were when it got there.
//!
//! A vehicle pushed by a steady wind flies its plan's pace but beside it: its tracking
//! offset (position minus plan point at its progress) stays. Arrival is entering a radius
//! around the target, and on the final approach the plan barely moves, so a centimetre of
//! offset along it is tens of milliseconds of arrival. The ETA therefore also carries the
//! *offset delay*: when the plan shifted by the (smoothed) offset enters the radius, less
//! when the plan itself does ([`FinalApproach`]). An offset that would keep the vehicle
//! outside the radius altogether is left out of the ETA (its delay is 0): the CM predicts a
//! miss there, which no timing can mend.

use crate::planning::plan::Trajectory;
use nalgebra::Vector3;

/// How the estimate weighs what it hears.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressSettings {
    /// w_v: a velocity error of 1 m/s weighs as a position error of this many metres. [s]
    pub velocity_weight_s: f64,
    /// σ_p / σ_τ: how many metres of position error a second of departure from the plan's
    /// pace weighs. [m/s]
    pub pace_prior_mps: f64,
    /// τ advances at most this many times the mission time between samples.
    pub max_rate: f64,
    /// The search grid's step; the minimum is then refined between grid points. [s]
    pub search_step_s: f64,
    /// Time constant of the lag's exponential smoothing (mission time). [s]
    pub smoothing_s: f64,
    /// Time constant of the tracking offset's exponential smoothing: long enough to average
    /// gusts out, short against a flight. [s]
    pub offset_smoothing_s: f64,
}

impl Default for ProgressSettings {
    fn default() -> Self {
        ProgressSettings {
            velocity_weight_s: 0.2,
            pace_prior_mps: 0.05,
            max_rate: 2.0,
            search_step_s: 0.005,
            smoothing_s: 0.25,
            offset_smoothing_s: 1.0,
        }
    }
}

/// One estimate, on the mission clock.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ProgressEstimate {
    /// The sample's mission time. [s]
    pub mission_time_s: f64,
    /// τ. [s]
    pub progress_s: f64,
    /// Mission time minus τ: how far behind its plan the vehicle is. [s]
    pub lag_s: f64,
    /// How much later than its plan the vehicle enters the arrival radius if it keeps its
    /// present tracking offset ([`FinalApproach::delay_s`]). [s]
    pub offset_delay_s: f64,
    /// The lag (when behind) plus the offset delay: how much later than its plan the vehicle
    /// enters the arrival radius. [s]
    pub lateness_s: f64,
    /// The plan's end plus the lateness. [s]
    pub eta_s: f64,
}

/// One vehicle's progress along one plan.
#[derive(Debug, Clone)]
pub struct ProgressEstimator {
    settings: ProgressSettings,
    /// The plan's last stretch, for the offset delay.
    approach: FinalApproach,
    /// The best match of the last sample, before smoothing. [s]
    matched_s: f64,
    /// The smoothed tracking offset: position minus the plan's point at the match. [m]
    offset_m: Vector3<f64>,
    last: Option<ProgressEstimate>,
}

impl ProgressEstimator {
    /// For a vehicle flying `plan`, arriving once within `arrival_radius_m` of its end.
    pub fn new(settings: ProgressSettings, plan: &Trajectory, arrival_radius_m: f64) -> Self {
        ProgressEstimator {
            settings,
            approach: FinalApproach::of(plan, arrival_radius_m),
            matched_s: 0.0,
            offset_m: Vector3::zeros(),
            last: None,
        }
    }

    /// The plan was replanned at `switch_s`: `plan` is the whole new one. Before the switch
    /// it is the old one, so the estimate carries on; a plan that restarts from the
    /// vehicle's own state at the switch (`restarted`) has it there at the switch, so its
    /// progress jumps to the switch, and its lag and offset start afresh.
    pub fn replanned(&mut self, plan: &Trajectory, switch_s: f64, restarted: bool) {
        self.approach = FinalApproach::of(plan, self.approach.radius_m);
        if restarted {
            self.matched_s = switch_s;
            self.offset_m = Vector3::zeros();
        }
        let offset_delay_s = self.approach.delay_s(&self.offset_m);
        self.last = self.last.map(|last| {
            let lag_s = if restarted { last.mission_time_s.max(0.0) - switch_s } else { last.lag_s };
            let lateness_s = lag_s.max(0.0) + offset_delay_s;
            ProgressEstimate {
                progress_s: if restarted { switch_s } else { last.progress_s },
                lag_s,
                offset_delay_s,
                lateness_s,
                eta_s: self.arrival_s(lateness_s),
                ..last
            }
        });
    }

    /// The ETA of a vehicle this late on the current plan. [s]
    fn arrival_s(&self, lateness_s: f64) -> f64 {
        self.approach.end_s + lateness_s
    }

    /// The latest estimate, if a sample has been taken.
    pub fn last(&self) -> Option<ProgressEstimate> {
        self.last
    }

    /// Takes one telemetry sample (mission time, ENU position and velocity) against `plan`.
    /// A sample older than the last one, or not finite, changes nothing.
    pub fn update(
        &mut self,
        plan: &Trajectory,
        mission_time_s: f64,
        position_m: &Vector3<f64>,
        velocity_mps: &Vector3<f64>,
    ) -> Option<ProgressEstimate> {
        let finite = mission_time_s.is_finite()
            && position_m.iter().all(|c| c.is_finite())
            && velocity_mps.iter().all(|c| c.is_finite());
        if !finite || self.last.is_some_and(|last| mission_time_s < last.mission_time_s) {
            return self.last;
        }
        let end_s = plan.total_time_s();
        let from_s = self.matched_s;
        let dt_s = match self.last {
            Some(last) => mission_time_s - last.mission_time_s,
            // Before the plan starts nothing has been done; the first sample may come late.
            None => mission_time_s.max(0.0),
        };
        let predicted_s = (from_s + dt_s).min(end_s);
        let to_s = (from_s + self.settings.max_rate * dt_s).min(end_s);
        let s = self.settings;
        // Matched with the world offset taken out, so that a steady offset shows as offset,
        // not as lag that comes and goes with the path's direction.
        let offset_m = self.offset_m;
        let cost = |tau: f64| {
            let planned = plan.eval(tau);
            let position_error_m = (position_m - offset_m - planned.position_m).norm_squared();
            let velocity_error_m =
                (s.velocity_weight_s * (velocity_mps - planned.velocity_mps).norm()).powi(2);
            let pace_m = (s.pace_prior_mps * (tau - predicted_s)).powi(2);
            position_error_m + velocity_error_m + pace_m
        };
        self.matched_s = if to_s <= from_s { from_s } else { minimise(cost, from_s, to_s, s.search_step_s) };
        let offset_m = position_m - plan.eval(self.matched_s).position_m;
        self.offset_m += (offset_m - self.offset_m) * (dt_s / (s.offset_smoothing_s + dt_s));
        let now_s = mission_time_s.max(0.0);
        if let Some(last) = self.last.filter(|last| last.progress_s >= end_s) {
            self.last = Some(ProgressEstimate { mission_time_s, ..last });
            return self.last;
        }
        let matched_lag_s = now_s - self.matched_s;
        let lag_s = match self.last {
            Some(last) => last.lag_s + dt_s / (s.smoothing_s + dt_s) * (matched_lag_s - last.lag_s),
            None => matched_lag_s,
        };
        let floor_s = self.last.map_or(0.0, |last| last.progress_s);
        // At the end once matched there (the smoothed lag may not have caught up yet).
        let progress_s =
            if self.matched_s >= end_s { end_s } else { (now_s - lag_s).clamp(floor_s, end_s.max(floor_s)) };
        let lag_s = if self.matched_s >= end_s { lag_s } else { now_s - progress_s };
        let offset_delay_s = self.approach.delay_s(&self.offset_m);
        let lateness_s = lag_s.max(0.0) + offset_delay_s;
        let estimate = ProgressEstimate {
            mission_time_s,
            progress_s,
            lag_s,
            offset_delay_s,
            lateness_s,
            eta_s: self.arrival_s(lateness_s),
        };
        self.last = Some(estimate);
        self.last
    }
}

/// A plan's last stretch, sampled, for when a vehicle that keeps a tracking offset enters the
/// arrival radius: the plan's points within reach of the radius, from its end back.
#[derive(Debug, Clone)]
pub struct FinalApproach {
    /// [m]
    radius_m: f64,
    /// The plan's end. [s]
    end_s: f64,
    /// Plan point minus target, every [`FinalApproach::STEP_S`] back from the end (the end
    /// first), as far as the plan stays within the radius plus [`FinalApproach::REACH_M`].
    /// [m]
    from_target_m: Vec<Vector3<f64>>,
    /// When the plan itself enters the radius for good. [s]
    own_entry_s: f64,
}

impl FinalApproach {
    /// Sampling step of the stretch. [s]
    pub const STEP_S: f64 = 0.005;
    /// Offsets up to this long are accounted for; a vehicle farther off its plan replans
    /// from where it is. [m]
    pub const REACH_M: f64 = crate::planning::recoordination::FAR_OFF_PLAN_M;

    pub fn of(plan: &Trajectory, radius_m: f64) -> FinalApproach {
        let end_s = plan.total_time_s();
        let target_m = plan.eval(end_s).position_m;
        let mut from_target_m = Vec::new();
        let mut k = 0usize;
        loop {
            let t_s = end_s - k as f64 * Self::STEP_S;
            if t_s < 0.0 {
                break;
            }
            let d = plan.eval(t_s).position_m - target_m;
            from_target_m.push(d);
            if d.norm() > radius_m + Self::REACH_M {
                break;
            }
            k += 1;
        }
        let mut approach = FinalApproach { radius_m, end_s, from_target_m, own_entry_s: end_s };
        approach.own_entry_s = approach.entry_s(&Vector3::zeros()).unwrap_or(end_s);
        approach
    }

    /// When the plan shifted by `offset_m` enters the radius for good: between the last
    /// sample outside and the one after it, interpolated linearly in distance; the stretch's
    /// start if no sample is outside; `None` if its end is outside. [s]
    fn entry_s(&self, offset_m: &Vector3<f64>) -> Option<f64> {
        let r = self.radius_m;
        let distance = |k: usize| (self.from_target_m[k] + offset_m).norm();
        if self.from_target_m.is_empty() || distance(0).is_nan() || distance(0) > r {
            return None;
        }
        let at = |k: f64| self.end_s - k * Self::STEP_S;
        match (1..self.from_target_m.len()).find(|&k| distance(k) > r) {
            None => Some(at((self.from_target_m.len() - 1) as f64)),
            Some(k) => {
                let (d_out, d_in) = (distance(k), distance(k - 1));
                Some(at(k as f64 - (d_out - r) / (d_out - d_in)))
            }
        }
    }

    /// How much later than the plan itself a vehicle `offset_m` off it enters the radius
    /// (negative: earlier); 0 when the offset would keep it outside, or is beyond
    /// [`FinalApproach::REACH_M`]. [s]
    pub fn delay_s(&self, offset_m: &Vector3<f64>) -> f64 {
        if offset_m.norm().is_nan() || offset_m.norm() > Self::REACH_M {
            return 0.0;
        }
        self.entry_s(offset_m).map_or(0.0, |entry_s| entry_s - self.own_entry_s)
    }
}

/// The minimum of `f` over [a, b]: the best point of a grid of at most `step` spacing, then
/// golden-section search between its neighbours.
fn minimise(f: impl Fn(f64) -> f64, a: f64, b: f64, step: f64) -> f64 {
    let n = ((b - a) / step).ceil().max(1.0) as usize;
    let at = |k: usize| a + (b - a) * k as f64 / n as f64;
    let best =
        (0..=n).map(|k| (k, f(at(k)))).fold((0, f64::INFINITY), |acc, x| if x.1 < acc.1 { x } else { acc }).0;
    let (mut lo, mut hi) = (at(best.saturating_sub(1)), at((best + 1).min(n)));
    const INV_PHI: f64 = 0.618_033_988_749_895;
    let (mut x1, mut x2) = (hi - INV_PHI * (hi - lo), lo + INV_PHI * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..24 {
        if f1 <= f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - INV_PHI * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + INV_PHI * (hi - lo);
            f2 = f(x2);
        }
    }
    let grid_best = at(best);
    let refined = 0.5 * (lo + hi);
    if f(refined) <= f(grid_best) { refined } else { grid_best }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::plan::{PlanRequest, plan};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The paper's first vehicle's path shape: 10 s through three waypoints, rest to rest.
    fn plan_10s() -> Trajectory {
        let waypoints =
            vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(2.0, 1.0, 2.0), Vector3::new(0.0, 2.0, 3.0)];
        plan(&PlanRequest::new(waypoints, vec![5.0, 5.0])).unwrap()
    }

    /// The scenarios' default arrival radius. [m]
    const RADIUS_M: f64 = 0.05;

    /// Normal noise with standard deviation `sigma` per axis (Box–Muller).
    fn noise(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| {
            let (u1, u2): (f64, f64) = (rng.r#gen::<f64>().max(1e-12), rng.r#gen());
            sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        })
    }

    /// Runs the estimator over a track `state(t)` sampled at 50 Hz for 12 s, keeping the
    /// samples `keep(k)` says to; returns every estimate.
    fn run(
        plan: &Trajectory,
        state: impl Fn(f64) -> (Vector3<f64>, Vector3<f64>),
        mut keep: impl FnMut(usize) -> bool,
    ) -> Vec<ProgressEstimate> {
        let mut estimator = ProgressEstimator::new(ProgressSettings::default(), plan, RADIUS_M);
        let mut estimates = Vec::new();
        for k in 0..=600 {
            let t = k as f64 * 0.02;
            if !keep(k) {
                continue;
            }
            let (p, v) = state(t);
            estimates.extend(estimator.update(plan, t, &p, &v));
        }
        estimates
    }

    fn assert_monotone(estimates: &[ProgressEstimate]) {
        for pair in estimates.windows(2) {
            assert!(pair[1].progress_s >= pair[0].progress_s, "{pair:?}");
        }
    }

    #[test]
    fn perfect_tracking_has_no_lag() {
        let plan = plan_10s();
        let estimates = run(&plan, |t| (plan.eval(t).position_m, plan.eval(t).velocity_mps), |_| true);
        assert_monotone(&estimates);
        // The exact state is matched at its own time (within the golden-section tolerance);
        // after the plan ends the vehicle is there, on time, and stays so.
        let worst_lag_s = estimates.iter().map(|e| e.lag_s.abs()).fold(0.0, f64::max);
        assert!(worst_lag_s < 1e-3, "{worst_lag_s}");
        let last = estimates.last().unwrap();
        assert!(last.mission_time_s == 12.0 && last.progress_s == 10.0, "{last:?}");
        assert!(
            estimates.iter().all(|e| (e.eta_s - 10.0 - e.lag_s.max(0.0) - e.offset_delay_s).abs() < 1e-12)
        );
        // Within the golden section's tolerance of the plan there is no offset to speak of.
        let worst_delay_s = estimates.iter().map(|e| e.offset_delay_s.abs()).fold(0.0, f64::max);
        assert!(worst_delay_s < 1e-3, "{worst_delay_s}");
    }

    #[test]
    fn a_track_that_lags_by_a_constant_time_is_measured() {
        let plan = plan_10s();
        let lag_s = 0.3;
        let state = |t: f64| {
            let s = plan.eval((t - lag_s).max(0.0));
            (s.position_m, s.velocity_mps)
        };
        let estimates = run(&plan, state, |_| true);
        assert_monotone(&estimates);
        // Once moving and smoothed (t from 2 s to the plan's end) the measured lag is the
        // lag, within 10 ms.
        for e in estimates.iter().filter(|e| (2.0..=10.0).contains(&e.mission_time_s)) {
            assert!((e.lag_s - lag_s).abs() < 0.01, "{e:?}");
            assert!((e.eta_s - (10.0 + lag_s)).abs() < 0.01, "{e:?}");
        }
    }

    #[test]
    fn noise_and_loss_neither_stop_nor_push_the_estimate() {
        let plan = plan_10s();
        for seed in 0..5 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut drop = ChaCha8Rng::seed_from_u64(100 + seed);
            // 1 cm of position and 2 cm/s of velocity noise on every axis; 30 % of the samples
            // lost at random, and every sample from 4 s to 4.6 s.
            let track: Vec<(Vector3<f64>, Vector3<f64>)> = (0..=600)
                .map(|k| {
                    let s = plan.eval(k as f64 * 0.02);
                    (s.position_m + noise(&mut rng, 0.01), s.velocity_mps + noise(&mut rng, 0.02))
                })
                .collect();
            let estimates = run(
                &plan,
                |t| track[(t / 0.02).round() as usize],
                |k| !(200..230).contains(&k) && drop.r#gen::<f64>() >= 0.3,
            );
            assert_monotone(&estimates);
            let moving: Vec<&ProgressEstimate> =
                estimates.iter().filter(|e| (1.0..=9.0).contains(&e.mission_time_s)).collect();
            let worst_s = moving.iter().map(|e| e.lag_s.abs()).fold(0.0, f64::max);
            let mean_s = moving.iter().map(|e| e.lag_s).sum::<f64>() / moving.len() as f64;
            let worst_delay_s = moving.iter().map(|e| e.offset_delay_s.abs()).fold(0.0, f64::max);
            // The plan moves at 0.2 to 0.6 m/s here, so 1 cm is 15 to 50 ms of plan time;
            // the smoothed lag measured 17 to 33 ms at worst over these five seeds, its mean
            // 0 to 4.4 ms, 2.5 to 22 ms just after the gap: bounds about 25 % above. The
            // smoothed offset keeps a millimetre or two of the noise, which on the slow final
            // approach is up to 27 ms of offset delay: bound 30 % above.
            assert!(worst_s < 0.04, "seed {seed}: worst lag {worst_s}");
            assert!(mean_s.abs() < 0.0055, "seed {seed}: mean lag {mean_s}");
            assert!(worst_delay_s < 0.035, "seed {seed}: worst offset delay {worst_delay_s}");
            // The first sample after the 0.6 s gap is back on the plan.
            let after_gap = estimates.iter().find(|e| e.mission_time_s >= 4.6).unwrap();
            assert!(after_gap.lag_s.abs() < 0.025, "seed {seed}: {after_gap:?}");
        }
    }

    #[test]
    fn a_paused_vehicle_falls_behind_by_its_pause() {
        let plan = plan_10s();
        // Held still for 2 s at the plan's point at 3 s, then the rest of the plan 2 s late.
        let state = |t: f64| {
            let plan_t = if t < 3.0 {
                t
            } else if t < 5.0 {
                3.0
            } else {
                t - 2.0
            };
            let s = plan.eval(plan_t);
            let v = if (3.0..5.0).contains(&t) { Vector3::zeros() } else { s.velocity_mps };
            (s.position_m, v)
        };
        let estimates = run(&plan, state, |_| true);
        assert_monotone(&estimates);
        let at = |t: f64| estimates.iter().find(|e| e.mission_time_s >= t - 1e-9).unwrap();
        assert!(at(2.9).lag_s.abs() < 0.01, "{:?}", at(2.9));
        // During the pause the lag grows with it, later by the smoothing's time constant (an
        // exponential filter follows a ramp one time constant behind).
        let smoothing_s = ProgressSettings::default().smoothing_s;
        assert!((at(4.9).lag_s - (1.9 - smoothing_s)).abs() < 0.05, "{:?}", at(4.9));
        // Once going again, the whole pause is lag, and the ETA moved by it.
        for t in [6.0, 8.0, 11.0] {
            assert!((at(t).lag_s - 2.0).abs() < 0.02, "{:?}", at(t));
            assert!((at(t).eta_s - 12.0).abs() < 0.02, "{:?}", at(t));
        }
    }

    #[test]
    fn old_or_broken_samples_change_nothing() {
        let plan = plan_10s();
        let mut estimator = ProgressEstimator::new(ProgressSettings::default(), &plan, RADIUS_M);
        let s = plan.eval(2.0);
        let first = estimator.update(&plan, 2.0, &s.position_m, &s.velocity_mps).unwrap();
        let z = Vector3::zeros();
        assert_eq!(estimator.update(&plan, 1.0, &z, &z), Some(first));
        assert_eq!(estimator.update(&plan, f64::NAN, &z, &z), Some(first));
        assert_eq!(estimator.update(&plan, 3.0, &Vector3::repeat(f64::INFINITY), &z), Some(first));
        assert!((first.progress_s - 2.0).abs() < 1e-3, "{first:?}");
    }

    /// When `plan` shifted by `offset_m` enters `radius_m` of its end for good, sampled
    /// every 0.1 ms: the definition, by brute force. [s]
    fn dense_entry_s(plan: &Trajectory, offset_m: &Vector3<f64>, radius_m: f64) -> f64 {
        let end_s = plan.total_time_s();
        let target = plan.eval(end_s).position_m;
        let steps = (end_s / 1e-4).round() as usize;
        let outside =
            |k: usize| (plan.eval(k as f64 * 1e-4).position_m + offset_m - target).norm() > radius_m;
        (0..=steps).rev().find(|&k| outside(k)).map_or(0.0, |k| (k + 1) as f64 * 1e-4)
    }

    #[test]
    fn the_offset_delay_is_when_the_shifted_plan_enters_the_radius() {
        let plan = plan_10s();
        let approach = FinalApproach::of(&plan, RADIUS_M);
        let own_s = dense_entry_s(&plan, &Vector3::zeros(), RADIUS_M);
        // Along the final approach (behind, then ahead), across it, and too far to arrive.
        let end = plan.eval(10.0);
        let along = (plan.eval(9.0).position_m - end.position_m).normalize();
        let across = along.cross(&Vector3::z()).normalize();
        for offset_m in [along * 0.02, -along * 0.02, across * 0.03, along * 0.01 + across * 0.02] {
            let expected_s = dense_entry_s(&plan, &offset_m, RADIUS_M) - own_s;
            let delay_s = approach.delay_s(&offset_m);
            // Both sample the same crossing, 5 ms against 0.1 ms apart; the 5 ms samples are
            // interpolated linearly in distance, which the slow final approach makes close to
            // exact: within 0.5 ms (measured: under 0.1 ms).
            assert!((delay_s - expected_s).abs() < 5e-4, "{offset_m:?}: {delay_s} against {expected_s}");
        }
        // Behind along the approach is later, ahead earlier.
        assert!(approach.delay_s(&(along * 0.02)) > 0.05);
        assert!(approach.delay_s(&(-along * 0.02)) < -0.05);
        // Outside the radius for good: no timing helps, so no delay is counted.
        assert_eq!(approach.delay_s(&(across * 0.06)), 0.0);
        assert_eq!(approach.delay_s(&Vector3::repeat(f64::NAN)), 0.0);
    }

    #[test]
    fn a_track_beside_its_plan_arrives_late_by_the_offset_delay() {
        let plan = plan_10s();
        let end = plan.eval(10.0);
        let along = (plan.eval(9.0).position_m - end.position_m).normalize();
        // A steady wind's offset: 2 cm behind along the final approach and 2 cm across it,
        // on the plan's pace.
        let offset_m = along * 0.02 + along.cross(&Vector3::z()).normalize() * 0.02;
        let state = |t: f64| {
            let s = plan.eval(t.min(10.0));
            (s.position_m + offset_m, s.velocity_mps)
        };
        let estimates = run(&plan, state, |_| true);
        assert_monotone(&estimates);
        // The track's own arrival, by the definition.
        let arrival_s = dense_entry_s(&plan, &offset_m, RADIUS_M);
        let own_s = dense_entry_s(&plan, &Vector3::zeros(), RADIUS_M);
        assert!(arrival_s - own_s > 0.1, "{arrival_s} {own_s}");
        // The offset is learnt where it lies across the path (along it, it cannot be told
        // from lag), so it is learnt as the path turns: from 5 s on the ETA is the plan's end
        // plus that lateness, within 12 ms (measured: 10 ms at worst, at 7 s), and it stays
        // there once the track is at its end.
        let expected_s = 10.0 + (arrival_s - own_s);
        for e in estimates.iter().filter(|e| e.mission_time_s >= 5.0) {
            assert!((e.eta_s - expected_s).abs() < 0.012, "{e:?}: expected {expected_s}");
        }
        let last = estimates.last().unwrap();
        assert!(last.progress_s == 10.0 && last.lag_s.abs() < 0.015, "{last:?}");
    }
}
