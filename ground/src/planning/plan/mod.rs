//! The trajectory planner (TP): minimum-snap piecewise polynomials through waypoints
//! (Mellinger & Kumar, 2011), for x, y, z (∫‖p⁽⁴⁾‖² dt) and yaw (∫ψ''² dt).
//!
//! - [`poly`]: Bernstein/monomial bases, derivative weights, cost Hessians on τ ∈ [0, 1].
//! - [`problem`]: [`PlanRequest`], [`EndState`], [`Corridor`], [`Limits`],
//!   [`PlannerSettings`], [`PlanError`], validation.
//! - `formulation`: the equality-constrained problem of a family of axes and its closed-form
//!   solve (a streaming banded LU of the KKT system, linear in the number of segments).
//! - [`fast`]: the same closed form in two passes (assemble, then factor), which also returns
//!   the multipliers the time-allocation gradient uses.
//! - [`qp`]: the Clarabel formulation with sampled inequalities and their refinement.
//! - [`time_alloc`]: segment times: uniform, trapezoidal, optimal split of a total time.
//! - [`trajectory`]: [`Trajectory`], [`Segment`], [`FlatState`], [`AxisCosts`], [`Peaks`].
//!
//! [`plan`] takes the fast path when no inequality is configured, Clarabel otherwise. Yaw
//! never has inequalities, so it always takes the closed form. [`plan_with_yaw_start`] plans
//! a rest that continues another plan in flight (its yaw starting at that plan's yaw rate and
//! acceleration); [`Trajectory::spliced`] joins the two.

mod band;
pub mod fast;
mod formulation;
pub mod poly;
pub mod problem;
pub mod qp;
pub mod time_alloc;
pub mod trajectory;

#[cfg(test)]
mod tests;

pub use problem::{
    Corridor, EndState, LimitNorm, Limits, MIN_SEGMENT_LENGTH_M, PlanError, PlanRequest, PlannerSettings,
    Solver, unwrap_yaw,
};
pub use time_alloc::{OptimalAllocation, OptimalSettings};
pub use trajectory::{AxisCosts, FlatState, Peaks, Segment, Trajectory};

use formulation::{EndFix, Family};
use problem::Validated;

/// Plans with the fast path when no inequality is configured, with Clarabel otherwise.
pub fn plan(request: &PlanRequest) -> Result<Trajectory, PlanError> {
    let solver = if request.has_inequalities() { Solver::Clarabel } else { Solver::FastPath };
    plan_with(request, solver)
}

/// Plans with the chosen solver. The fast path refuses inequalities.
pub fn plan_with(request: &PlanRequest, solver: Solver) -> Result<Trajectory, PlanError> {
    plan_yaw_from(request, solver, None)
}

/// The yaw's rate and acceleration at the start of a plan that continues another in flight.
/// Without them a fixed start velocity fixes the yaw rate to 0 and leaves the yaw
/// acceleration free, so the yaw would kink where the two plans meet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct YawStart {
    /// [rad/s]
    pub rate_radps: f64,
    /// [rad/s²]
    pub accel_radps2: f64,
}

/// [`plan_with`], with the yaw (when it is not constant) starting at `yaw_start`'s rate and
/// acceleration.
pub fn plan_with_yaw_start(
    request: &PlanRequest,
    solver: Solver,
    yaw_start: YawStart,
) -> Result<Trajectory, PlanError> {
    for (what, value) in
        [("yaw_start.rate_radps", yaw_start.rate_radps), ("yaw_start.accel_radps2", yaw_start.accel_radps2)]
    {
        if !value.is_finite() {
            return Err(PlanError::NonFinite { what: what.into(), value });
        }
    }
    plan_yaw_from(request, solver, Some(yaw_start))
}

fn plan_yaw_from(
    request: &PlanRequest,
    solver: Solver,
    yaw_start: Option<YawStart>,
) -> Result<Trajectory, PlanError> {
    let v = request.validate()?;
    let fam = position_family(request, &v);
    let x = match solver {
        Solver::FastPath => {
            if request.has_inequalities() {
                return Err(PlanError::InequalitiesNeedClarabel);
            }
            fam.solve_equalities()?.x
        }
        Solver::Clarabel => qp::solve(request, &v, &fam)?,
    };
    assemble(request, &v, &fam, &x, yaw_start)
}

fn fixes(end: &EndState) -> Vec<EndFix> {
    end.fixed().map(|(j, v)| (j, [v.x, v.y, v.z])).collect()
}

/// The x, y, z family of a validated request.
pub(crate) fn position_family(request: &PlanRequest, v: &Validated) -> Family {
    let knots = v.waypoints.iter().map(|w| [w.x, w.y, w.z]).collect();
    Family::new(
        "position",
        v.order,
        4,
        3,
        &v.times,
        knots,
        request.settings.continuity,
        &fixes(&request.start),
        &fixes(&request.end),
    )
}

/// The yaw family (`None` for constant yaw). Yaw rate is fixed to 0 at an end whose
/// velocity is fixed.
#[cfg(test)]
fn yaw_family(request: &PlanRequest, v: &Validated) -> Option<Family> {
    yaw_family_from(request, v, None)
}

/// The yaw family, its start fixed to `yaw_start` when given.
fn yaw_family_from(request: &PlanRequest, v: &Validated, yaw_start: Option<YawStart>) -> Option<Family> {
    let yaw = v.yaw.as_ref()?;
    let rest = |e: &EndState| -> Vec<EndFix> {
        if e.velocity_mps.is_some() { vec![(1, [0.0; 3])] } else { Vec::new() }
    };
    let start = match yaw_start {
        Some(YawStart { rate_radps, accel_radps2 }) => {
            vec![(1, [rate_radps, 0.0, 0.0]), (2, [accel_radps2, 0.0, 0.0])]
        }
        None => rest(&request.start),
    };
    Some(Family::new(
        "yaw",
        v.order,
        2,
        1,
        &v.times,
        yaw.iter().map(|&y| [y, 0.0, 0.0]).collect(),
        request.settings.yaw_continuity,
        &start,
        &rest(&request.end),
    ))
}

/// Builds the trajectory from the position unknowns, solving yaw alongside.
fn assemble(
    request: &PlanRequest,
    v: &Validated,
    fam: &Family,
    x: &[Vec<f64>],
    yaw_start: Option<YawStart>,
) -> Result<Trajectory, PlanError> {
    let n = v.order;
    let yaw = match yaw_family_from(request, v, yaw_start) {
        Some(yf) => Some((yf.solve_equalities()?.x.remove(0), yf)),
        None => None,
    };
    // Straight into the trajectory, a segment at a time, through one reused buffer.
    let change = poly::BasisChange::new(n);
    let mut builder = trajectory::TrajectoryBuilder::new(n, fam.segments());
    let mut buffer = vec![[0.0; poly::MAX_ORDER + 1]; 4];
    for s in 0..fam.segments() {
        for axis in 0..3 {
            fam.segment_coeffs_into(&x[axis], s, axis, &mut buffer[axis][..=n]);
        }
        match &yaw {
            Some((yx, yf)) => yf.segment_coeffs_into(yx, s, 0, &mut buffer[3][..=n]),
            None => buffer[3][..=n].fill(v.initial_yaw),
        }
        builder.push(&change, v.times[s], |axis| &buffer[axis][..=n]);
    }
    Ok(builder.finish(v.waypoints.clone()))
}
