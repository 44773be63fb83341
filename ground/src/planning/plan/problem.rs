//! What the trajectory planner (TP) is asked for, its settings, its errors, and validation.

use super::poly::{MAX_ORDER, MIN_ORDER};
use nalgebra::Vector3;
use std::f64::consts::PI;

/// Consecutive waypoints closer than this have no direction and no time allocation. [m]
pub const MIN_SEGMENT_LENGTH_M: f64 = 1e-6;

/// Fixed derivatives at one end of the trajectory (ENU world frame). `None` leaves a
/// derivative free: the optimiser chooses it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EndState {
    /// [m/s]
    pub velocity_mps: Option<Vector3<f64>>,
    /// [m/s²]
    pub acceleration_mps2: Option<Vector3<f64>>,
    /// [m/s³]
    pub jerk_mps3: Option<Vector3<f64>>,
}

impl EndState {
    /// At rest: velocity and acceleration zero, jerk free (Mellinger & Kumar's problem).
    pub fn rest() -> Self {
        Self {
            velocity_mps: Some(Vector3::zeros()),
            acceleration_mps2: Some(Vector3::zeros()),
            jerk_mps3: None,
        }
    }

    /// At rest with zero jerk too (rotorpy's `MinSnap`).
    pub fn rest_with_zero_jerk() -> Self {
        Self { jerk_mps3: Some(Vector3::zeros()), ..Self::rest() }
    }

    /// Everything free.
    pub fn free() -> Self {
        Self::default()
    }

    /// The fixed derivatives as (order j ∈ 1..=3, value [m/s^j]).
    pub(crate) fn fixed(&self) -> impl Iterator<Item = (usize, Vector3<f64>)> + '_ {
        [self.velocity_mps, self.acceleration_mps2, self.jerk_mps3]
            .into_iter()
            .enumerate()
            .filter_map(|(i, v)| v.map(|v| (i + 1, v)))
    }
}

/// A corridor around each straight segment: the planned path stays within `half_width_m` of
/// the line through the segment's two waypoints, measured along the two directions orthogonal
/// to the segment (a square cross-section, so the constraint stays linear).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corridor {
    /// [m]
    pub half_width_m: f64,
}

/// How speed and acceleration limits are measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LimitNorm {
    /// Each world axis separately (linear constraints).
    PerAxis,
    /// The Euclidean norm of the vector (second-order cones).
    #[default]
    Euclidean,
}

/// Kinematic limits, enforced on samples then checked densely.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limits {
    /// [m/s]
    pub max_speed_mps: Option<f64>,
    /// [m/s²]
    pub max_accel_mps2: Option<f64>,
    pub norm: LimitNorm,
}

impl Limits {
    /// No limits.
    pub fn none() -> Self {
        Self::default()
    }
}

/// Planner settings, with documented defaults ([`PlannerSettings::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSettings {
    /// Polynomial order (degree) n, in 5..=11. Default 7.
    pub order: usize,
    /// Derivatives 1..=r of x, y, z are continuous at interior waypoints; r in 1..=n−1.
    /// Default 4 (for order 7, any r in 3..=6 gives the same optimum).
    pub continuity: usize,
    /// Derivatives 1..=r of yaw are continuous at interior waypoints; in 1..=n−1. Default 2:
    /// the yaw cost is ∫ψ''², whose optimum is naturally C² (a cubic spline).
    pub yaw_continuity: usize,
    /// Initial sample points per segment for inequality constraints (≥ 1). Default 4: the
    /// refinement adds the rest where needed, and every sample costs Clarabel time.
    pub samples_per_segment: usize,
    /// Dense check points per segment (≥ 16); each local maximum is then refined by golden
    /// section. Default 200.
    pub check_points_per_segment: usize,
    /// Bounded number of re-solves adding samples where the dense check fails. Default 8.
    pub max_refinements: usize,
    /// Sampled constraints are tightened by this fraction of their bound so that the
    /// solution between samples converges from inside. Default 1e-3.
    pub constraint_margin_rel: f64,
    /// A constraint holds when its dense maximum is ≤ bound · (1 + this). Default 1e-6.
    pub constraint_tolerance_rel: f64,
    /// Clarabel's gap and feasibility tolerances without inequalities. Default 1e-12 (so it
    /// agrees with the closed form to ~1e-10 m).
    pub solver_tolerance: f64,
    /// Clarabel's gap and feasibility tolerances when inequalities are present. Default 1e-8,
    /// Clarabel's own (the dense check then decides, to `constraint_tolerance_rel`).
    pub constrained_solver_tolerance: f64,
    /// Clarabel's iteration limit. Default 200.
    pub solver_max_iterations: u32,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            order: 7,
            continuity: 4,
            yaw_continuity: 2,
            samples_per_segment: 4,
            check_points_per_segment: 200,
            max_refinements: 8,
            constraint_margin_rel: 1e-3,
            constraint_tolerance_rel: 1e-6,
            solver_tolerance: 1e-12,
            constrained_solver_tolerance: 1e-8,
            solver_max_iterations: 200,
        }
    }
}

/// One vehicle's planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    /// ENU world frame, at least 2. [m]
    pub waypoints_m: Vec<Vector3<f64>>,
    /// One yaw per waypoint (unwrapped so consecutive ones differ by ≤ π), or `None` for a
    /// constant yaw. [rad]
    pub yaw_rad: Option<Vec<f64>>,
    /// The constant yaw used when `yaw_rad` is `None`. [rad]
    pub initial_yaw_rad: f64,
    pub start: EndState,
    pub end: EndState,
    /// One per segment (waypoints − 1), all positive. [s]
    pub segment_times_s: Vec<f64>,
    pub settings: PlannerSettings,
    pub corridor: Option<Corridor>,
    pub limits: Limits,
}

impl PlanRequest {
    /// Rest-to-rest through `waypoints_m` with the given segment times, default settings, no
    /// yaw, corridor or limits.
    pub fn new(waypoints_m: Vec<Vector3<f64>>, segment_times_s: Vec<f64>) -> Self {
        Self {
            waypoints_m,
            yaw_rad: None,
            initial_yaw_rad: 0.0,
            start: EndState::rest(),
            end: EndState::rest(),
            segment_times_s,
            settings: PlannerSettings::default(),
            corridor: None,
            limits: Limits::none(),
        }
    }

    /// Whether any inequality (corridor or limit) is configured.
    pub fn has_inequalities(&self) -> bool {
        self.corridor.is_some() || self.limits.max_speed_mps.is_some() || self.limits.max_accel_mps2.is_some()
    }

    /// Number of segments (waypoints − 1, or 0).
    pub fn segment_count(&self) -> usize {
        self.waypoints_m.len().saturating_sub(1)
    }
}

/// Which solver [`super::plan_with`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// The closed-form KKT solve: equality constraints only.
    FastPath,
    /// The Clarabel QP/SOCP: any constraints.
    Clarabel,
}

/// Everything that can go wrong in the planner, naming what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("need at least 2 waypoints, got {0}")]
    TooFewWaypoints(usize),
    #[error("waypoints_m[{index}] is not finite: {value:?}")]
    NonFiniteWaypoint { index: usize, value: [f64; 3] },
    #[error("segment {0} has zero length (waypoints {0} and {next} coincide)", next = .0 + 1)]
    ZeroLengthSegment(usize),
    #[error("segment_times_s has {got} entries, expected {expected} (one per segment)")]
    SegmentTimesLength { got: usize, expected: usize },
    #[error("segment_times_s[{index}] = {value} must be positive and finite")]
    BadSegmentTime { index: usize, value: f64 },
    #[error("yaw_rad has {got} entries, expected {expected} (one per waypoint)")]
    YawLength { got: usize, expected: usize },
    #[error("{what} = {value} must be finite")]
    NonFinite { what: String, value: f64 },
    #[error("{what} = {value} must be positive and finite")]
    NotPositive { what: String, value: f64 },
    #[error("{what} = {value} must be {expected}")]
    BadSetting { what: String, value: f64, expected: &'static str },
    #[error("order = {0} is out of range {MIN_ORDER}..={MAX_ORDER}")]
    BadOrder(usize),
    #[error("{what} = {value} is out of range {min}..={max}")]
    OutOfRange { what: String, value: usize, min: usize, max: usize },
    #[error(
        "over-constrained: {rows} equality constraints per axis for {unknowns} free coefficients \
         (raise the order or fix fewer end derivatives)"
    )]
    OverConstrained { rows: usize, unknowns: usize },
    #[error(
        "the {family} problem has no unique solution (singular KKT system at row {row}): fix more \
         end derivatives, raise continuity, or add waypoints"
    )]
    Singular { family: &'static str, row: usize },
    #[error("the fast path cannot enforce corridor or limits: use the Clarabel solver")]
    InequalitiesNeedClarabel,
    #[error("cannot splice a plan of order {plan} with a rest of order {rest}: the orders must match")]
    OrderMismatch { plan: usize, rest: usize },
    #[error("{what} = {time_s} s is outside the plan, which lasts from 0 to {total_s} s")]
    OutsidePlan { what: &'static str, time_s: f64, total_s: f64 },
    #[error("clarabel: {0}")]
    Solver(String),
    #[error(
        "{what} infeasible after {refinements} refinements: max {value:.6} {unit} > {bound:.6} \
         {unit} on segment {segment}"
    )]
    NotConverged {
        what: &'static str,
        unit: &'static str,
        refinements: usize,
        value: f64,
        bound: f64,
        segment: usize,
    },
}

/// A request checked and normalised: what the solvers consume.
#[derive(Debug, Clone)]
pub(crate) struct Validated {
    pub order: usize,
    pub times: Vec<f64>,
    pub waypoints: Vec<Vector3<f64>>,
    /// Unwrapped, one per waypoint, or `None` for constant yaw.
    pub yaw: Option<Vec<f64>>,
    pub initial_yaw: f64,
}

fn finite(what: impl Into<String>, value: f64) -> Result<(), PlanError> {
    if value.is_finite() { Ok(()) } else { Err(PlanError::NonFinite { what: what.into(), value }) }
}

fn positive(what: impl Into<String>, value: f64) -> Result<(), PlanError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlanError::NotPositive { what: what.into(), value })
    }
}

fn in_range(what: &str, value: usize, min: usize, max: usize) -> Result<(), PlanError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(PlanError::OutOfRange { what: what.into(), value, min, max })
    }
}

/// Checks waypoints: at least 2, finite, no zero-length segment.
pub(crate) fn check_waypoints(waypoints: &[Vector3<f64>]) -> Result<(), PlanError> {
    if waypoints.len() < 2 {
        return Err(PlanError::TooFewWaypoints(waypoints.len()));
    }
    for (index, w) in waypoints.iter().enumerate() {
        if !w.iter().all(|v| v.is_finite()) {
            return Err(PlanError::NonFiniteWaypoint { index, value: [w.x, w.y, w.z] });
        }
    }
    for (i, pair) in waypoints.windows(2).enumerate() {
        if (pair[1] - pair[0]).norm() < MIN_SEGMENT_LENGTH_M {
            return Err(PlanError::ZeroLengthSegment(i));
        }
    }
    Ok(())
}

/// Unwraps angles so that consecutive ones differ by at most π. [rad]
pub fn unwrap_yaw(yaw_rad: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(yaw_rad.len());
    for (i, &y) in yaw_rad.iter().enumerate() {
        if i == 0 {
            out.push(y);
            continue;
        }
        let prev: f64 = out[i - 1];
        // Shortest signed difference in (−π, π].
        let mut d = (y - prev).rem_euclid(2.0 * PI);
        if d > PI {
            d -= 2.0 * PI;
        }
        out.push(prev + d);
    }
    out
}

impl PlanRequest {
    pub(crate) fn validate(&self) -> Result<Validated, PlanError> {
        check_waypoints(&self.waypoints_m)?;
        let m = self.segment_count();
        let s = &self.settings;
        if !(MIN_ORDER..=MAX_ORDER).contains(&s.order) {
            return Err(PlanError::BadOrder(s.order));
        }
        in_range("settings.continuity", s.continuity, 1, s.order - 1)?;
        in_range("settings.yaw_continuity", s.yaw_continuity, 1, s.order - 1)?;
        in_range("settings.samples_per_segment", s.samples_per_segment, 1, 10_000)?;
        in_range("settings.check_points_per_segment", s.check_points_per_segment, 16, 100_000)?;
        in_range("settings.max_refinements", s.max_refinements, 0, 1000)?;
        positive("settings.constraint_margin_rel", s.constraint_margin_rel)?;
        positive("settings.constraint_tolerance_rel", s.constraint_tolerance_rel)?;
        positive("settings.solver_tolerance", s.solver_tolerance)?;
        positive("settings.constrained_solver_tolerance", s.constrained_solver_tolerance)?;
        if s.constraint_margin_rel >= 0.5 {
            return Err(PlanError::BadSetting {
                what: "settings.constraint_margin_rel".into(),
                value: s.constraint_margin_rel,
                expected: "in (0, 0.5)",
            });
        }
        if self.segment_times_s.len() != m {
            return Err(PlanError::SegmentTimesLength { got: self.segment_times_s.len(), expected: m });
        }
        for (index, &value) in self.segment_times_s.iter().enumerate() {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlanError::BadSegmentTime { index, value });
            }
        }
        for (name, end) in [("start", &self.start), ("end", &self.end)] {
            for (j, v) in end.fixed() {
                let field = ["velocity_mps", "acceleration_mps2", "jerk_mps3"][j - 1];
                for (axis, value) in v.iter().enumerate() {
                    finite(format!("{name}.{field}[{axis}]"), *value)?;
                }
            }
        }
        finite("initial_yaw_rad", self.initial_yaw_rad)?;
        let yaw = match &self.yaw_rad {
            None => None,
            Some(y) => {
                if y.len() != self.waypoints_m.len() {
                    return Err(PlanError::YawLength { got: y.len(), expected: self.waypoints_m.len() });
                }
                for (i, v) in y.iter().enumerate() {
                    finite(format!("yaw_rad[{i}]"), *v)?;
                }
                Some(unwrap_yaw(y))
            }
        };
        if let Some(c) = self.corridor {
            positive("corridor.half_width_m", c.half_width_m)?;
        }
        if let Some(v) = self.limits.max_speed_mps {
            positive("limits.max_speed_mps", v)?;
        }
        if let Some(a) = self.limits.max_accel_mps2 {
            positive("limits.max_accel_mps2", a)?;
        }
        // Interior Bernstein coefficients per axis vs equality rows (waypoints are not rows).
        let unknowns = m * (s.order - 1);
        let rows = (m - 1) * s.continuity + self.start.fixed().count() + self.end.fixed().count();
        if rows > unknowns {
            return Err(PlanError::OverConstrained { rows, unknowns });
        }
        Ok(Validated {
            order: s.order,
            times: self.segment_times_s.clone(),
            waypoints: self.waypoints_m.clone(),
            yaw,
            initial_yaw: self.initial_yaw_rad,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwraps_to_within_pi() {
        let u = unwrap_yaw(&[3.0, -3.0, 3.0, 0.5]);
        assert!((u[1] - (2.0 * PI - 3.0)).abs() < 1e-12);
        for w in u.windows(2) {
            assert!((w[1] - w[0]).abs() <= PI + 1e-12);
        }
    }
}
