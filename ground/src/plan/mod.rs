//! The trajectory planner (TP): minimum-snap piecewise polynomials through waypoints
//! (Mellinger & Kumar, 2011), for x, y, z (∫‖p⁽⁴⁾‖² dt) and yaw (∫ψ''² dt).
//!
//! - [`poly`]: Bernstein/monomial bases, derivative weights, cost Hessians on τ ∈ [0, 1].
//! - [`problem`]: [`PlanRequest`], [`EndState`], [`Corridor`], [`Limits`],
//!   [`PlannerSettings`], [`PlanError`], validation.
//! - [`fast`]: the equality-only closed form (banded KKT, linear in the number of segments).
//! - [`qp`]: the Clarabel formulation with sampled inequalities and their refinement.
//! - [`time_alloc`]: segment times: uniform, trapezoidal, optimal split of a total time.
//! - [`trajectory`]: [`Trajectory`], [`Segment`], [`FlatState`], [`AxisCosts`], [`Peaks`].
//!
//! [`plan`] takes the fast path when no inequality is configured, Clarabel otherwise. Yaw
//! never has inequalities, so it always takes the closed form.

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
pub use trajectory::{AxisCosts, FlatState, GRAVITY_MPS2, Peaks, Segment, Trajectory};

use formulation::{EndFix, Family};
use problem::Validated;

/// Plans with the fast path when no inequality is configured, with Clarabel otherwise.
pub fn plan(request: &PlanRequest) -> Result<Trajectory, PlanError> {
    let solver = if request.has_inequalities() { Solver::Clarabel } else { Solver::FastPath };
    plan_with(request, solver)
}

/// Plans with the chosen solver. The fast path refuses inequalities.
pub fn plan_with(request: &PlanRequest, solver: Solver) -> Result<Trajectory, PlanError> {
    let v = request.validate()?;
    let fam = position_family(request, &v);
    let x = match solver {
        Solver::FastPath => {
            if request.has_inequalities() {
                return Err(PlanError::InequalitiesNeedClarabel);
            }
            fast::solve_family(&fam)?.x
        }
        Solver::Clarabel => qp::solve(request, &v, &fam)?,
    };
    assemble(request, &v, &fam, &x)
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
fn yaw_family(request: &PlanRequest, v: &Validated) -> Option<Family> {
    let yaw = v.yaw.as_ref()?;
    let rest = |e: &EndState| -> Vec<EndFix> {
        if e.velocity_mps.is_some() { vec![(1, [0.0; 3])] } else { Vec::new() }
    };
    Some(Family::new(
        "yaw",
        v.order,
        2,
        1,
        &v.times,
        yaw.iter().map(|&y| [y, 0.0, 0.0]).collect(),
        request.settings.yaw_continuity,
        &rest(&request.start),
        &rest(&request.end),
    ))
}

/// Builds the trajectory from the position unknowns, solving yaw alongside.
pub(crate) fn assemble(
    request: &PlanRequest,
    v: &Validated,
    fam: &Family,
    x: &[Vec<f64>],
) -> Result<Trajectory, PlanError> {
    let n = v.order;
    let yaw = match yaw_family(request, v) {
        Some(yf) => Some((fast::solve_family(&yf)?.x.remove(0), yf)),
        None => None,
    };
    let coeffs = (0..fam.segments())
        .map(|s| {
            let yaw_b = match &yaw {
                Some((yx, yf)) => yf.segment_coeffs(yx, s, 0),
                None => vec![v.initial_yaw; n + 1],
            };
            [
                fam.segment_coeffs(&x[0], s, 0),
                fam.segment_coeffs(&x[1], s, 1),
                fam.segment_coeffs(&x[2], s, 2),
                yaw_b,
            ]
        })
        .collect();
    Ok(Trajectory::from_bernstein(n, &v.times, coeffs, v.waypoints.clone()))
}
