//! Time allocation: how long each segment takes.
//!
//! - [`uniform`]: length / v_pre (the paper's initial allocation).
//! - [`trapezoidal`]: accelerate at a_max to v_max, cruise, decelerate to rest, per segment.
//! - [`optimal`]: for a fixed total time, the split that minimises the total snap cost
//!   (Mellinger & Kumar's problem; here with the exact gradient from the envelope theorem:
//!   `dJ*/dT_s = ∂L/∂T_s` at the optimum, read off the KKT multipliers, no finite
//!   differences) by a scaled projected gradient on the simplex with an Armijo line search.

use super::problem::{PlanError, PlanRequest, check_waypoints};
use super::{Limits, Trajectory, fast, plan, poly::quad_form, position_family};
use nalgebra::Vector3;

/// Segment lengths. [m]
pub fn segment_lengths_m(waypoints_m: &[Vector3<f64>]) -> Result<Vec<f64>, PlanError> {
    check_waypoints(waypoints_m)?;
    Ok(waypoints_m.windows(2).map(|w| (w[1] - w[0]).norm()).collect())
}

fn positive(what: &str, value: f64) -> Result<(), PlanError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlanError::NotPositive { what: what.into(), value })
    }
}

/// Uniform speed: `T_i = L_i / v_pre_mps`. [s]
pub fn uniform(waypoints_m: &[Vector3<f64>], v_pre_mps: f64) -> Result<Vec<f64>, PlanError> {
    positive("v_pre_mps", v_pre_mps)?;
    Ok(segment_lengths_m(waypoints_m)?.into_iter().map(|l| l / v_pre_mps).collect())
}

/// Rest-to-rest time over `length_m` [m] with speed ≤ `v` [m/s] and acceleration ≤ `a`
/// [m/s²]: `L/v + v/a` when v is reached (L ≥ v²/a), else the triangular `2√(L/a)`. [s]
pub fn trapezoidal_time_s(length_m: f64, v: f64, a: f64) -> f64 {
    if length_m >= v * v / a { length_m / v + v / a } else { 2.0 * (length_m / a).sqrt() }
}

/// Trapezoidal velocity profile per segment, at rest at every waypoint. [s]
pub fn trapezoidal(
    waypoints_m: &[Vector3<f64>],
    max_speed_mps: f64,
    max_accel_mps2: f64,
) -> Result<Vec<f64>, PlanError> {
    positive("max_speed_mps", max_speed_mps)?;
    positive("max_accel_mps2", max_accel_mps2)?;
    Ok(segment_lengths_m(waypoints_m)?
        .into_iter()
        .map(|l| trapezoidal_time_s(l, max_speed_mps, max_accel_mps2))
        .collect())
}

/// Settings of [`optimal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimalSettings {
    /// Gradient steps at most. Default 200.
    pub max_iterations: usize,
    /// Stop when every `|T_s (∂J/∂T_s − mean)| / J` is below this. Default 1e-7.
    pub tolerance_rel: f64,
    /// No segment gets less than this fraction of the total time. Default 1e-3.
    pub min_fraction: f64,
}

impl Default for OptimalSettings {
    fn default() -> Self {
        Self { max_iterations: 200, tolerance_rel: 1e-7, min_fraction: 1e-3 }
    }
}

/// Result of [`optimal`].
#[derive(Debug, Clone)]
pub struct OptimalAllocation {
    /// Sum to the requested total. [s]
    pub segment_times_s: Vec<f64>,
    /// Total snap cost x + y + z at the optimum. [m²/s⁷]
    pub cost: f64,
    /// The same at the initial split (request's times scaled to the total). [m²/s⁷]
    pub initial_cost: f64,
    pub iterations: usize,
    /// Whether the stationarity test passed (otherwise the iteration limit stopped it).
    pub converged: bool,
    /// Planned with the request's full settings (inequalities included) on these times.
    pub trajectory: Trajectory,
}

/// Total equality-only snap cost [m²/s⁷] of a request and its gradient with respect to the
/// segment times [m²/s⁸], from the KKT multipliers (envelope theorem).
pub fn snap_cost_and_gradient(request: &PlanRequest) -> Result<(f64, Vec<f64>), PlanError> {
    let v = request.validate()?;
    let fam = position_family(request, &v);
    let sol = fast::solve_family(&fam)?;
    let k = fam.cost_factor();
    let p = (2 * fam.d - 1) as f64;
    let m = fam.segments();
    let mut cost = 0.0;
    let mut grad = vec![0.0; m];
    for axis in 0..fam.axes {
        let x = &sol.x[axis];
        for (s, g) in grad.iter_mut().enumerate() {
            let b = fam.segment_coeffs(x, s, axis);
            let fs = fam.weights[s] * quad_form(&fam.hess, &b);
            cost += k * fs;
            *g -= k * p / fam.times[s] * fs;
        }
        for (r, row) in fam.rows.iter().enumerate() {
            let lambda = 2.0 * sol.mu[axis][r];
            for e in row.entries.iter().filter(|e| e.texp != 0) {
                let b = if fam.is_end(e.k) { fam.known(e.seg, e.k, axis) } else { x[fam.var(e.seg, e.k)] };
                grad[e.seg] -= k * lambda * e.texp as f64 / fam.times[e.seg] * e.coef * b;
            }
            if row.given_texp != 0 {
                let s = row.given_seg;
                grad[s] -= k * lambda * row.given_texp as f64 / fam.times[s] * row.given[axis];
            }
        }
    }
    Ok((cost, grad))
}

/// The split of `total_time_s` [s] between segments that minimises the total snap cost,
/// starting from the request's times scaled to the total. Corridor and limits are not part of
/// the search (they are applied to the final plan).
pub fn optimal(
    request: &PlanRequest,
    total_time_s: f64,
    settings: &OptimalSettings,
) -> Result<OptimalAllocation, PlanError> {
    positive("total_time_s", total_time_s)?;
    positive("min_fraction", settings.min_fraction)?;
    positive("tolerance_rel", settings.tolerance_rel)?;
    request.validate()?;
    let m = request.segment_count();
    if settings.min_fraction * m as f64 >= 1.0 {
        return Err(PlanError::BadSetting {
            what: "min_fraction".into(),
            value: settings.min_fraction,
            expected: "below 1 / segments",
        });
    }
    let mut eq = request.clone();
    eq.corridor = None;
    eq.limits = Limits::none();
    let sum: f64 = request.segment_times_s.iter().sum();
    eq.segment_times_s = request.segment_times_s.iter().map(|t| t * total_time_s / sum).collect();
    let t_min = settings.min_fraction * total_time_s;
    let (mut cost, mut grad) = snap_cost_and_gradient(&eq)?;
    let initial_cost = cost;
    let mut step = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < settings.max_iterations {
        let t = &eq.segment_times_s;
        // Direction d_s = −T_s (g_s − ḡ) with ḡ the T-weighted mean: Σ d = 0 keeps the total,
        // and the T_s scaling makes steps relative (segment times span orders of magnitude).
        let gbar = t.iter().zip(&grad).map(|(t, g)| t * g).sum::<f64>() / total_time_s;
        let dir: Vec<f64> = t.iter().zip(&grad).map(|(t, g)| -t * (g - gbar)).collect();
        let stationarity = dir.iter().fold(0.0f64, |a, d| a.max(d.abs())) / cost.max(1e-300);
        if stationarity < settings.tolerance_rel {
            converged = true;
            break;
        }
        iterations += 1;
        let slope: f64 = dir.iter().zip(&grad).map(|(d, g)| d * g).sum();
        // First try: at most half of any segment's time, and at most twice the last step.
        let max_rel = t.iter().zip(&dir).fold(0.0f64, |a, (t, d)| a.max(d.abs() / t));
        let mut s = (0.5 / max_rel).min(2.0 * step);
        let mut accepted = false;
        for _ in 0..50 {
            let trial: Vec<f64> = t.iter().zip(&dir).map(|(t, d)| t + s * d).collect();
            if trial.iter().all(|&x| x >= t_min) {
                let mut req = eq.clone();
                req.segment_times_s = trial;
                if let Ok((c, g)) = snap_cost_and_gradient(&req)
                    && c <= cost + 1e-4 * s * slope
                {
                    let improvement = (cost - c) / cost;
                    eq = req;
                    cost = c;
                    grad = g;
                    step = s;
                    accepted = true;
                    if improvement < 1e-15 {
                        converged = true;
                    }
                    break;
                }
            }
            s *= 0.5;
        }
        if !accepted || converged {
            // No descent left at machine precision: as stationary as this arithmetic gets.
            converged = true;
            break;
        }
    }
    // Restore the exact total (rounding of the updates).
    let sum: f64 = eq.segment_times_s.iter().sum();
    let times: Vec<f64> = eq.segment_times_s.iter().map(|t| t * total_time_s / sum).collect();
    let mut full = request.clone();
    full.segment_times_s = times.clone();
    let trajectory = plan(&full)?;
    Ok(OptimalAllocation { segment_times_s: times, cost, initial_cost, iterations, converged, trajectory })
}
