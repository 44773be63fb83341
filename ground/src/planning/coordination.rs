//! Time coordination with coordination variables (McLain & Beard).
//!
//! Each vehicle's coordination manager (CM) reduces its plan to what the team needs to know:
//! its coordination variable θ_i (the mission time it would choose on its own), the set
//! Θ_i = [θ_min, θ_max] of mission times it can fly, and its cost as a function of θ. The
//! central coordination unit (CU) collects those reports and returns θ*, the one mission time
//! everybody flies; each vehicle's trajectory planner (TP) then replans to it.
//!
//! Everything here is pure: reports in, a decision out.

use crate::planning::plan::Trajectory;
use rendezvous_common::limits::LimitParam;
use rendezvous_common::model::GRAVITY_MPS2;

/// Θ_i: the mission times a vehicle can fly. [s]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeasibleSet {
    /// Shortest, set by speed, acceleration, thrust and tilt limits. [s]
    pub min_s: f64,
    /// Longest, set by endurance; infinite when unbounded. [s]
    pub max_s: f64,
}

impl FeasibleSet {
    pub const UNBOUNDED: FeasibleSet = FeasibleSet { min_s: 0.0, max_s: f64::INFINITY };

    pub fn contains(&self, theta_s: f64) -> bool {
        // A relative slack, so θ* computed from a bound is not refused by rounding.
        let slack = 1e-9 * theta_s.abs().max(1.0);
        theta_s >= self.min_s - slack && theta_s <= self.max_s + slack
    }

    fn shifted(&self, by_s: f64) -> FeasibleSet {
        FeasibleSet { min_s: self.min_s + by_s, max_s: self.max_s + by_s }
    }
}

/// What a vehicle can do, as far as its mission time is concerned. Absent limits do not bound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Capabilities {
    /// [m/s]
    pub max_speed_mps: Option<f64>,
    /// Norm of the acceleration. [m/s²]
    pub max_accel_mps2: Option<f64>,
    /// Collective thrust over mass, ‖a + g ẑ‖. [m/s²]
    pub max_specific_thrust_mps2: Option<f64>,
    /// Angle between the thrust axis and the vertical. [rad]
    pub max_tilt_rad: Option<f64>,
    /// Longest flight. [s]
    pub endurance_s: Option<f64>,
    /// Norm of the horizontal velocity. [m/s]
    pub max_speed_xy_mps: Option<f64>,
    /// Upward velocity. [m/s]
    pub max_climb_mps: Option<f64>,
    /// Downward velocity. [m/s]
    pub max_descent_mps: Option<f64>,
    /// Norm of the horizontal acceleration. [m/s²]
    pub max_accel_xy_mps2: Option<f64>,
    /// Upward acceleration, gravity excluded. [m/s²]
    pub max_accel_up_mps2: Option<f64>,
    /// Downward acceleration, gravity excluded. [m/s²]
    pub max_accel_down_mps2: Option<f64>,
}

/// The limit that sets θ_min: the one a time-scaled plan meets first as it speeds up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThetaMinBound {
    /// The scenario's `limits.max_speed_mps`.
    ScenarioSpeed,
    /// The scenario's `limits.max_accel_mps2`.
    ScenarioAccel,
    /// The collective thrust the position loop may command.
    Thrust,
    /// One of the vehicle's controller limits (`MPC_TILTMAX_AIR` for the tilt).
    Vehicle(LimitParam),
}

impl ThetaMinBound {
    /// For people: "climb rate", "thrust".
    pub fn label(self) -> &'static str {
        match self {
            ThetaMinBound::ScenarioSpeed => "speed (scenario limits)",
            ThetaMinBound::ScenarioAccel => "acceleration (scenario limits)",
            ThetaMinBound::Thrust => "thrust",
            ThetaMinBound::Vehicle(param) => param.what(),
        }
    }

    /// The PX4 parameter behind it, if it is one of the vehicle's limits.
    pub fn param(self) -> Option<LimitParam> {
        match self {
            ThetaMinBound::Vehicle(param) => Some(param),
            _ => None,
        }
    }
}

/// θ_min of a plan and the limit that sets it (none when nothing bounds it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThetaMin {
    /// [s]
    pub min_s: f64,
    pub set_by: Option<ThetaMinBound>,
}

/// What a vehicle's CM sends to the CU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoordinationReport {
    pub vehicle_id: u8,
    /// θ_i: the vehicle's own mission time. [s]
    pub theta_s: f64,
    /// Θ_i. [s]
    pub feasible: FeasibleSet,
    /// The vehicle arrives this long after θ*. [s]
    pub arrival_offset_s: f64,
    /// The snap cost of its plan at θ_i; at another mission time θ the cost of the
    /// time-scaled plan is this × (θ_i/θ)⁷ (exact without inequalities, an upper bound with
    /// them, since slowing down keeps a plan feasible). [m²/s⁷]
    pub snap_cost_at_theta: f64,
}

impl CoordinationReport {
    /// φ_i(θ): the vehicle's snap cost when the team's mission time is θ*. [m²/s⁷]
    pub fn cost_at(&self, theta_star_s: f64) -> f64 {
        self.snap_cost_at_theta * (self.theta_s / (theta_star_s + self.arrival_offset_s)).powi(7)
    }
}

/// A vehicle's coordination manager (CM).
#[derive(Debug, Clone, Copy)]
pub struct CoordinationManager {
    pub vehicle_id: u8,
    pub capabilities: Capabilities,
    /// [s]
    pub arrival_offset_s: f64,
}

impl CoordinationManager {
    /// The report for a vehicle whose own plan (at its initial time allocation) is `initial`.
    ///
    /// With a uniform allocation θ_i = L(w_i)/v_pre, the straight path length over the preset
    /// speed: the sum of the segment times.
    pub fn report(&self, initial: &Trajectory) -> CoordinationReport {
        self.report_and_theta_min(initial).0
    }

    /// [`Self::report`], and which limit set its θ_min.
    pub fn report_and_theta_min(&self, initial: &Trajectory) -> (CoordinationReport, ThetaMin) {
        let theta_s = initial.total_time_s();
        let theta_min = theta_min(initial, &self.capabilities);
        let report = CoordinationReport {
            vehicle_id: self.vehicle_id,
            theta_s,
            feasible: FeasibleSet {
                min_s: theta_min.min_s,
                max_s: self.capabilities.endurance_s.unwrap_or(f64::INFINITY),
            },
            arrival_offset_s: self.arrival_offset_s,
            snap_cost_at_theta: initial.snap_cost().total(),
        };
        (report, theta_min)
    }
}

/// Θ_i of a plan: time-scaling a plan by α divides its speeds by α and accelerations by α²,
/// so each limit gives a smallest α, found exactly for speed and acceleration, and for thrust
/// and tilt (which mix the scaled acceleration with gravity) at 4000 sample times, each
/// sample's largest acceleration scale in closed form ([`largest_feasible_scale`]).
pub fn feasible_set(plan: &Trajectory, capabilities: &Capabilities) -> FeasibleSet {
    FeasibleSet {
        min_s: theta_min(plan, capabilities).min_s,
        max_s: capabilities.endurance_s.unwrap_or(f64::INFINITY),
    }
}

/// Θ_i's lower bound and the limit that sets it. Each speed limit v gives α ≥ peak/v, each
/// acceleration limit a gives α ≥ √(peak/a) (the per-axis ones on the horizontal norm and
/// on the up and down parts of the vertical component, gravity excluded), and thrust and
/// tilt the closed form of [`largest_feasible_scale`], each on its own so that the one that
/// binds can be named. The first largest wins a tie, in the order listed here.
pub fn theta_min(plan: &Trajectory, capabilities: &Capabilities) -> ThetaMin {
    let theta_s = plan.total_time_s();
    let peaks = plan.peaks();
    let c = capabilities;
    let speed = |peak: f64, max: Option<f64>| max.map(|max| peak / max);
    let accel = |peak: f64, max: Option<f64>| max.map(|max| (peak / max).sqrt());
    let mut bounds: Vec<(ThetaMinBound, Option<f64>)> = vec![
        (ThetaMinBound::ScenarioSpeed, speed(peaks.max_speed_mps, c.max_speed_mps)),
        (ThetaMinBound::ScenarioAccel, accel(peaks.max_accel_mps2, c.max_accel_mps2)),
        (ThetaMinBound::Vehicle(LimitParam::XyVelMax), speed(peaks.max_speed_xy_mps, c.max_speed_xy_mps)),
        (ThetaMinBound::Vehicle(LimitParam::ZVelMaxUp), speed(peaks.max_climb_mps, c.max_climb_mps)),
        (ThetaMinBound::Vehicle(LimitParam::ZVelMaxDn), speed(peaks.max_descent_mps, c.max_descent_mps)),
        (ThetaMinBound::Vehicle(LimitParam::AccHor), accel(peaks.max_accel_xy_mps2, c.max_accel_xy_mps2)),
        (ThetaMinBound::Vehicle(LimitParam::AccUpMax), accel(peaks.max_accel_up_mps2, c.max_accel_up_mps2)),
        (
            ThetaMinBound::Vehicle(LimitParam::AccDownMax),
            accel(peaks.max_accel_down_mps2, c.max_accel_down_mps2),
        ),
    ];
    if c.max_specific_thrust_mps2.is_some() || c.max_tilt_rad.is_some() {
        let accelerations = plan.sample_accelerations(theta_s / 4000.0);
        // The joint scale is the smaller of the two alone: each sample's feasible scales
        // are the intersection of its thrust and its tilt interval.
        let thrust = c
            .max_specific_thrust_mps2
            .map(|max| alpha_of_scale(largest_feasible_scale(&accelerations, Some(max), None)));
        let tilt =
            c.max_tilt_rad.map(|max| alpha_of_scale(largest_feasible_scale(&accelerations, None, Some(max))));
        bounds.push((ThetaMinBound::Thrust, thrust));
        bounds.push((ThetaMinBound::Vehicle(LimitParam::TiltMaxAir), tilt));
    }
    let mut best: Option<(ThetaMinBound, f64)> = None;
    for (bound, alpha) in bounds {
        // NaN (0/0: a zero peak against a zero limit) bounds nothing.
        if let Some(alpha) = alpha.filter(|a| !a.is_nan() && *a > 0.0)
            && best.is_none_or(|(_, b)| alpha > b)
        {
            best = Some((bound, alpha));
        }
    }
    match best {
        Some((bound, alpha)) => ThetaMin { min_s: theta_s * alpha, set_by: Some(bound) },
        None => ThetaMin { min_s: 0.0, set_by: None },
    }
}

/// Scales beyond this count as unbounded (a plan that hardly accelerates at all).
const UNBOUNDED_SCALE: f64 = 1e12;

/// α = 1/√s for the largest feasible acceleration scale s: 0 when unbounded, infinite when
/// even hovering does not fit.
fn alpha_of_scale(scale: f64) -> f64 {
    if scale > UNBOUNDED_SCALE {
        0.0
    } else if scale > 0.0 {
        1.0 / scale.sqrt()
    } else {
        f64::INFINITY
    }
}

/// The largest s ≥ 0 such that every s·a + g ẑ has a norm of at most `max_thrust` and a
/// tilt from ẑ of at most `max_tilt` (either bound absent: not checked); 0 when s = 0
/// already fails, infinite when nothing bounds it. Each sample's feasible scales form an
/// interval [0, s_k] (a convex quadratic in s for the thrust, a linear inequality for the
/// tilt), so the answer is the smallest s_k:
///
/// - thrust: ‖s a + g ẑ‖² ≤ T² ⇔ s²‖a‖² + 2 s g a_z + g² − T² ≤ 0, whose larger root is
///   s_k = (−g a_z + √(g² a_z² + ‖a‖² (T² − g²))) / ‖a‖²;
/// - tilt ψ ∈ [0, π]: the angle of (s a_z + g, s ‖a_xy‖) is at most ψ ⇔
///   s (‖a_xy‖ cos ψ − a_z sin ψ) ≤ g sin ψ, binding only when the bracket is positive.
pub(crate) fn largest_feasible_scale(
    accelerations_mps2: &[nalgebra::Vector3<f64>],
    max_thrust_mps2: Option<f64>,
    max_tilt_rad: Option<f64>,
) -> f64 {
    let g = GRAVITY_MPS2;
    if max_thrust_mps2.is_some_and(|max| max.is_nan() || max < g)
        || max_tilt_rad.is_some_and(|max| max.is_nan() || max < 0.0)
    {
        return 0.0;
    }
    let tilt = max_tilt_rad.filter(|&max| max < std::f64::consts::PI).map(f64::sin_cos);
    let mut scale = f64::INFINITY;
    for a in accelerations_mps2 {
        if let Some(max) = max_thrust_mps2 {
            let a_sq = a.norm_squared();
            if a_sq > 0.0 {
                let root = (g * g * a.z * a.z + a_sq * (max * max - g * g)).sqrt();
                scale = scale.min((root - g * a.z) / a_sq);
            }
        }
        if let Some((sin, cos)) = tilt {
            let bracket = a.xy().norm() * cos - a.z * sin;
            if bracket > 0.0 {
                scale = scale.min(g * sin / bracket);
            }
        }
    }
    scale
}

/// The smallest time-scaling factor α at which `fits(1/α²)` holds. `fits` must be monotone:
/// true at 0 (hovering in place always fits) and false beyond some scale, as the thrust and
/// tilt of a + g ẑ grow with the acceleration's scale. Infinite when even a crawl does not fit.
/// By bisection: the check of [`largest_feasible_scale`]'s closed form.
#[cfg(test)]
fn smallest_feasible_alpha(fits: impl Fn(f64) -> bool) -> f64 {
    if !fits(0.0) {
        return f64::INFINITY;
    }
    // Bracket the largest feasible acceleration scale s = 1/α².
    let (mut feasible, mut infeasible) = (0.0, 1.0);
    while fits(infeasible) {
        feasible = infeasible;
        infeasible *= 4.0;
        if infeasible > 1e12 {
            return 0.0;
        }
    }
    for _ in 0..60 {
        let middle = 0.5 * (feasible + infeasible);
        if fits(middle) {
            feasible = middle;
        } else {
            infeasible = middle;
        }
    }
    if feasible == 0.0 { f64::INFINITY } else { 1.0 / feasible.sqrt() }
}

/// The coordination function the CU applies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoordinationFunction {
    /// θ* = max θ_i (the paper's eq. 16).
    Max,
    /// θ* = argmin Σ φ_i(θ) + time_weight · θ over the intersection of the Θ_i (eq. 13).
    MinCost {
        /// [m²/s⁸]
        time_weight: f64,
    },
    /// Every vehicle keeps θ_i.
    None,
}

/// The CU's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinationDecision {
    /// θ*, absent without coordination. [s]
    pub theta_star_s: Option<f64>,
    /// The mission time each vehicle flies, in the order of the reports (θ* plus its arrival
    /// offset, or its own θ_i without coordination). [s]
    pub mission_times_s: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoordinationError {
    #[error("no vehicle to coordinate")]
    NoVehicles,
    #[error("no common arrival time: {}", describe_sets(.sets))]
    EmptyIntersection {
        /// Each vehicle's id and its Θ_i shifted by its arrival offset (the θ* it accepts).
        sets: Vec<(u8, FeasibleSet)>,
    },
    #[error(
        "vehicle {vehicle_id} cannot fly any mission time: its plan exceeds its limits however slowly it flies"
    )]
    Infeasible { vehicle_id: u8 },
    #[error(
        "min-cost coordination without a time weight needs every vehicle's endurance: the snap cost only falls as the mission gets longer"
    )]
    UnboundedMinCost,
}

fn describe_sets(sets: &[(u8, FeasibleSet)]) -> String {
    let parts: Vec<String> = sets
        .iter()
        .map(|(id, set)| format!("vehicle {id} accepts θ* in [{:.3}, {:.3}] s", set.min_s, set.max_s))
        .collect();
    parts.join("; ")
}

/// The central coordination unit (CU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoordinationUnit {
    pub function: CoordinationFunction,
}

impl CoordinationUnit {
    pub fn coordinate(
        &self,
        reports: &[CoordinationReport],
    ) -> Result<CoordinationDecision, CoordinationError> {
        if reports.is_empty() {
            return Err(CoordinationError::NoVehicles);
        }
        if let Some(report) = reports.iter().find(|report| !report.feasible.min_s.is_finite()) {
            return Err(CoordinationError::Infeasible { vehicle_id: report.vehicle_id });
        }
        if self.function == CoordinationFunction::None {
            return Ok(CoordinationDecision {
                theta_star_s: None,
                mission_times_s: reports.iter().map(|report| report.theta_s).collect(),
            });
        }
        // Vehicle i flies θ* + o_i, so it accepts θ* in Θ_i − o_i.
        let accepted: Vec<(u8, FeasibleSet)> = reports
            .iter()
            .map(|report| (report.vehicle_id, report.feasible.shifted(-report.arrival_offset_s)))
            .collect();
        let lower_s = accepted.iter().map(|(_, set)| set.min_s).fold(f64::NEG_INFINITY, f64::max);
        let upper_s = accepted.iter().map(|(_, set)| set.max_s).fold(f64::INFINITY, f64::min);
        if lower_s > upper_s {
            return Err(CoordinationError::EmptyIntersection { sets: accepted });
        }
        let theta_star_s = match self.function {
            CoordinationFunction::Max => {
                // Nobody hurries: the latest preferred arrival, raised into the common set.
                let latest = reports
                    .iter()
                    .map(|report| report.theta_s - report.arrival_offset_s)
                    .fold(f64::NEG_INFINITY, f64::max);
                latest.clamp(lower_s, upper_s)
            }
            CoordinationFunction::MinCost { time_weight } => {
                min_team_cost(reports, time_weight, lower_s.max(0.0), upper_s)?
            }
            CoordinationFunction::None => unreachable!("handled above"),
        };
        if let Some((vehicle_id, set)) = accepted.iter().find(|(_, set)| !set.contains(theta_star_s)) {
            // Only reachable through rounding at a bound; name the vehicle rather than fly it.
            return Err(CoordinationError::EmptyIntersection { sets: vec![(*vehicle_id, *set)] });
        }
        Ok(CoordinationDecision {
            theta_star_s: Some(theta_star_s),
            mission_times_s: reports.iter().map(|report| theta_star_s + report.arrival_offset_s).collect(),
        })
    }
}

/// Minimises Σ J_i (θ_i / (θ + o_i))⁷ + w θ over [lower, upper]. The objective is convex and
/// its derivative increasing, so the minimiser is the derivative's root, clamped to the set.
fn min_team_cost(
    reports: &[CoordinationReport],
    time_weight: f64,
    lower_s: f64,
    upper_s: f64,
) -> Result<f64, CoordinationError> {
    let slope = |theta_s: f64| {
        time_weight
            - reports
                .iter()
                .map(|r| {
                    7.0 * r.snap_cost_at_theta * r.theta_s.powi(7) / (theta_s + r.arrival_offset_s).powi(8)
                })
                .sum::<f64>()
    };
    // The smallest θ* at which every vehicle has positive time to fly.
    let positive_s = reports.iter().map(|r| -r.arrival_offset_s).fold(lower_s, f64::max);
    let floor_s = if positive_s > 0.0 { positive_s } else { f64::MIN_POSITIVE };
    if slope(floor_s.max(lower_s)) >= 0.0 {
        return Ok(lower_s.max(floor_s));
    }
    let mut high_s = if upper_s.is_finite() {
        if slope(upper_s) <= 0.0 {
            return Ok(upper_s);
        }
        upper_s
    } else {
        if time_weight <= 0.0 {
            return Err(CoordinationError::UnboundedMinCost);
        }
        let mut high_s = floor_s.max(1.0);
        while slope(high_s) < 0.0 {
            high_s *= 2.0;
        }
        high_s
    };
    let mut low_s = floor_s.max(lower_s);
    for _ in 0..200 {
        let middle_s = 0.5 * (low_s + high_s);
        if slope(middle_s) < 0.0 {
            low_s = middle_s;
        } else {
            high_s = middle_s;
        }
        if high_s - low_s <= 1e-12 * high_s {
            break;
        }
    }
    Ok(0.5 * (low_s + high_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(vehicle_id: u8, theta_s: f64, feasible: FeasibleSet, cost: f64) -> CoordinationReport {
        CoordinationReport { vehicle_id, theta_s, feasible, arrival_offset_s: 0.0, snap_cost_at_theta: cost }
    }

    #[test]
    fn max_picks_the_slowest_vehicle() {
        let unit = CoordinationUnit { function: CoordinationFunction::Max };
        let reports =
            [report(1, 8.0, FeasibleSet::UNBOUNDED, 1.0), report(2, 9.5, FeasibleSet::UNBOUNDED, 1.0)];
        let decision = unit.coordinate(&reports).unwrap();
        assert_eq!(decision.theta_star_s, Some(9.5));
        assert_eq!(decision.mission_times_s, vec![9.5, 9.5]);
    }

    #[test]
    fn max_is_raised_to_the_slowest_feasible_time() {
        let unit = CoordinationUnit { function: CoordinationFunction::Max };
        let tight = FeasibleSet { min_s: 12.0, max_s: 20.0 };
        let reports = [report(1, 8.0, tight, 1.0), report(2, 9.5, FeasibleSet::UNBOUNDED, 1.0)];
        assert_eq!(unit.coordinate(&reports).unwrap().theta_star_s, Some(12.0));
    }

    #[test]
    fn offsets_make_arrivals_sequential() {
        let unit = CoordinationUnit { function: CoordinationFunction::Max };
        let mut second = report(2, 9.0, FeasibleSet::UNBOUNDED, 1.0);
        second.arrival_offset_s = 3.0;
        let reports = [report(1, 8.0, FeasibleSet::UNBOUNDED, 1.0), second];
        let decision = unit.coordinate(&reports).unwrap();
        // Vehicle 2 needs 9 s and arrives 3 s after θ*: θ* = 8 lets vehicle 1 keep its pace.
        assert_eq!(decision.theta_star_s, Some(8.0));
        assert_eq!(decision.mission_times_s, vec![8.0, 11.0]);
    }

    #[test]
    fn disjoint_sets_are_an_error_naming_every_vehicle() {
        let unit = CoordinationUnit { function: CoordinationFunction::Max };
        let reports = [
            report(1, 5.0, FeasibleSet { min_s: 4.0, max_s: 6.0 }, 1.0),
            report(2, 9.0, FeasibleSet { min_s: 8.0, max_s: 10.0 }, 1.0),
        ];
        let err = unit.coordinate(&reports).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("vehicle 1 accepts θ* in [4.000, 6.000] s"), "{text}");
        assert!(text.contains("vehicle 2 accepts θ* in [8.000, 10.000] s"), "{text}");
    }

    #[test]
    fn without_coordination_everyone_keeps_their_own_time() {
        let unit = CoordinationUnit { function: CoordinationFunction::None };
        let reports =
            [report(1, 8.0, FeasibleSet::UNBOUNDED, 1.0), report(2, 9.5, FeasibleSet::UNBOUNDED, 1.0)];
        let decision = unit.coordinate(&reports).unwrap();
        assert_eq!(decision.theta_star_s, None);
        assert_eq!(decision.mission_times_s, vec![8.0, 9.5]);
    }

    #[test]
    fn min_cost_balances_snap_against_time_at_the_closed_form_optimum() {
        // d/dθ [Σ c_i θ_i⁷ θ⁻⁷ + wθ] = 0  ⇒  θ = (7 Σ c_i θ_i⁷ / w)^(1/8).
        let reports =
            [report(1, 8.0, FeasibleSet::UNBOUNDED, 0.3), report(2, 9.0, FeasibleSet::UNBOUNDED, 0.2)];
        let time_weight = 1e-3;
        let numerator = 7.0 * (0.3 * 8.0f64.powi(7) + 0.2 * 9.0f64.powi(7));
        let expected = (numerator / time_weight).powf(1.0 / 8.0);
        let unit = CoordinationUnit { function: CoordinationFunction::MinCost { time_weight } };
        let theta = unit.coordinate(&reports).unwrap().theta_star_s.unwrap();
        assert!((theta - expected).abs() < 1e-9 * expected, "{theta} vs {expected}");
        // And it is a minimum: the team cost is higher on either side.
        let team_cost = |t: f64| reports.iter().map(|r| r.cost_at(t)).sum::<f64>() + time_weight * t;
        assert!(team_cost(theta) < team_cost(theta * 0.99) && team_cost(theta) < team_cost(theta * 1.01));
    }

    #[test]
    fn min_cost_without_a_time_weight_takes_the_longest_common_time() {
        let reports = [
            report(1, 8.0, FeasibleSet { min_s: 5.0, max_s: 30.0 }, 0.3),
            report(2, 9.0, FeasibleSet { min_s: 6.0, max_s: 25.0 }, 0.2),
        ];
        let unit = CoordinationUnit { function: CoordinationFunction::MinCost { time_weight: 0.0 } };
        assert_eq!(unit.coordinate(&reports).unwrap().theta_star_s, Some(25.0));
        let unbounded = [report(1, 8.0, FeasibleSet::UNBOUNDED, 0.3)];
        assert_eq!(unit.coordinate(&unbounded), Err(CoordinationError::UnboundedMinCost));
    }

    #[test]
    fn min_cost_respects_the_lower_bound() {
        // A heavy time weight wants θ* tiny; the feasible sets forbid it.
        let reports = [report(1, 8.0, FeasibleSet { min_s: 7.0, max_s: f64::INFINITY }, 0.3)];
        let unit = CoordinationUnit { function: CoordinationFunction::MinCost { time_weight: 1e6 } };
        assert_eq!(unit.coordinate(&reports).unwrap().theta_star_s, Some(7.0));
    }

    #[test]
    fn a_vehicle_that_can_never_fit_is_named() {
        let unit = CoordinationUnit { function: CoordinationFunction::Max };
        let reports = [report(4, 8.0, FeasibleSet { min_s: f64::INFINITY, max_s: f64::INFINITY }, 1.0)];
        assert_eq!(unit.coordinate(&reports), Err(CoordinationError::Infeasible { vehicle_id: 4 }));
    }

    #[test]
    fn the_closed_form_scale_agrees_with_bisection_on_the_definition() {
        use nalgebra::Vector3;
        // Accelerations in every direction and size, and bounds from tight to loose.
        let accelerations: Vec<Vector3<f64>> = (0..200)
            .map(|k| {
                let (u, v) = (k as f64 * 0.731, k as f64 * 1.379);
                Vector3::new(u.cos() * v.sin(), u.sin() * v.sin(), v.cos()) * (0.2 + (k % 17) as f64)
            })
            .collect();
        for (thrust, tilt) in [
            (Some(12.0), Some(40f64.to_radians())),
            (Some(30.0), None),
            (None, Some(10f64.to_radians())),
            (None, Some(120f64.to_radians())),
            (Some(9.0), None),
        ] {
            let fits = |scale: f64| {
                accelerations.iter().all(|a| {
                    let f = a * scale + Vector3::z() * GRAVITY_MPS2;
                    thrust.is_none_or(|max| f.norm() <= max)
                        && tilt.is_none_or(|max| f.xy().norm().atan2(f.z) <= max)
                })
            };
            let by_bisection = smallest_feasible_alpha(fits);
            let closed_form = alpha_of_scale(largest_feasible_scale(&accelerations, thrust, tilt));
            if by_bisection.is_finite() {
                assert!((closed_form - by_bisection).abs() < 1e-9 * by_bisection, "{thrust:?} {tilt:?}");
            } else {
                assert_eq!(closed_form, f64::INFINITY, "{thrust:?} {tilt:?}");
            }
        }
    }

    #[test]
    fn the_smallest_feasible_alpha_inverts_a_known_bound() {
        // fits(s) ⇔ s·a ≤ a_max with a = 8, a_max = 2: s ≤ 1/4, α = 2.
        let alpha = smallest_feasible_alpha(|s| s * 8.0 <= 2.0);
        assert!((alpha - 2.0).abs() < 1e-9, "{alpha}");
        assert_eq!(smallest_feasible_alpha(|_| false), f64::INFINITY);
    }
}
