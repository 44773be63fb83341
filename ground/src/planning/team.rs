//! The whole team planned and coordinated, as the paper's Figure 3 lays it out.
//!
//! Each vehicle's trajectory planner (TP) plans its waypoints at its own time allocation;
//! its coordination manager (CM) reports θ_i and Θ_i to the coordination unit (CU); the CU
//! answers θ*; each TP replans to it. Then the team's plans are checked against the
//! vehicles' limits and against each other (closest approach).

use crate::planning::coordination::{
    Capabilities, CoordinationDecision, CoordinationError, CoordinationFunction, CoordinationManager,
    CoordinationReport, CoordinationUnit, ThetaMin,
};
use crate::planning::limits::{PLANNING_FRACTION, VehicleLimits};
use crate::planning::plan::{
    self, Corridor, EndState, LimitNorm, Limits, PlanError, PlanRequest, PlannerSettings, Solver, Trajectory,
    time_alloc,
};
use crate::scenario::{
    CoordinationConfig, EndStateSpec, LimitNormSpec, Scenario, SolverChoice, TimeAllocationConfig,
    VehicleSpec,
};
use nalgebra::Vector3;
use rendezvous_common::limits::LimitParam;
use rendezvous_common::model::{ControlLimits, ModelError, VehicleModel};

/// One vehicle's plans before and after coordination.
#[derive(Debug, Clone)]
pub struct VehiclePlan {
    pub vehicle_id: u8,
    /// L(w_i): the straight path through the waypoints. [m]
    pub path_length_m: f64,
    /// What its CM sent to the CU.
    pub report: CoordinationReport,
    /// The plan at its own time allocation (mission time θ_i).
    pub initial: Trajectory,
    /// The plan it flies (mission time θ* plus its arrival offset).
    pub coordinated: Trajectory,
    /// The controller limits it was planned within, and where each came from.
    pub limits: VehicleLimits,
    /// θ_min (Θ_i's lower bound) and the limit that set it.
    pub theta_min: ThetaMin,
}

/// The closest two vehicles' planned paths come to each other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestApproach {
    /// [m]
    pub distance_m: f64,
    /// Mission time at which it happens. [s]
    pub time_s: f64,
    pub pair: (u8, u8),
    /// Midpoint of the two vehicles then, ENU. [m]
    pub midpoint_m: Vector3<f64>,
}

#[derive(Debug, Clone)]
pub struct TeamPlan {
    /// θ*, absent when the scenario does not coordinate. [s]
    pub theta_star_s: Option<f64>,
    pub vehicles: Vec<VehiclePlan>,
    /// Absent with fewer than two vehicles.
    pub closest_approach: Option<ClosestApproach>,
}

#[derive(Debug, thiserror::Error)]
pub enum TeamPlanError {
    #[error("vehicles[{index}] (id {vehicle_id}): {source}")]
    Plan {
        index: usize,
        vehicle_id: u8,
        #[source]
        source: PlanError,
    },
    #[error("vehicles[{index}].model (id {vehicle_id}): {source}")]
    Model {
        index: usize,
        vehicle_id: u8,
        #[source]
        source: ModelError,
    },
    #[error("coordination: {0}")]
    Coordination(#[from] CoordinationError),
    #[error(
        "vehicles {} and {} come within {distance_m:.3} m of each other at t = {time_s:.2} s, closer than min_separation_m = {min_separation_m} m",
        .pair.0, .pair.1
    )]
    TooClose { pair: (u8, u8), distance_m: f64, time_s: f64, min_separation_m: f64 },
    #[error("vehicle {vehicle_id}: its coordinated plan exceeds {what}")]
    ExceedsLimit { vehicle_id: u8, what: String },
}

/// Plans, coordinates and checks a whole scenario, each vehicle within the limits its
/// scenario `params` give ([`VehicleLimits::from_scenario`]): planning without vehicles.
pub fn plan_team(scenario: &Scenario) -> Result<TeamPlan, TeamPlanError> {
    let limits: Vec<VehicleLimits> = scenario.vehicles.iter().map(VehicleLimits::from_scenario).collect();
    plan_team_with_limits(scenario, &limits)
}

/// Plans, coordinates and checks a whole scenario, vehicle i within `limits[i]` (the model's
/// defaults where absent) and within its scenario `limits`.
pub fn plan_team_with_limits(
    scenario: &Scenario,
    limits: &[VehicleLimits],
) -> Result<TeamPlan, TeamPlanError> {
    let mut theta_mins = Vec::with_capacity(scenario.vehicles.len());
    let mut requests = Vec::with_capacity(scenario.vehicles.len());
    let mut initials = Vec::with_capacity(scenario.vehicles.len());
    let mut reports = Vec::with_capacity(scenario.vehicles.len());
    let mut all_capabilities = Vec::with_capacity(scenario.vehicles.len());
    for (index, vehicle) in scenario.vehicles.iter().enumerate() {
        let at = |source| TeamPlanError::Plan { index, vehicle_id: vehicle.id, source };
        let model = VehicleModel::load(&vehicle.model).map_err(|source| TeamPlanError::Model {
            index,
            vehicle_id: vehicle.id,
            source,
        })?;
        let vehicle_limits = limits.get(index).cloned().unwrap_or_default();
        let capabilities = capabilities_within(vehicle, &model, &vehicle_limits);
        // TP: the vehicle's own plan.
        let request = plan_request(scenario, vehicle).map_err(at)?;
        let initial = solve(scenario, &request).map_err(at)?;
        // CM: θ_i and Θ_i to the CU.
        let manager = CoordinationManager {
            vehicle_id: vehicle.id,
            capabilities,
            arrival_offset_s: vehicle.arrival_offset_s,
        };
        let (report, theta_min) = manager.report_and_theta_min(&initial);
        reports.push(report);
        theta_mins.push(theta_min);
        all_capabilities.push(capabilities);
        requests.push(request);
        initials.push(initial);
    }
    // CU: θ*.
    let unit = CoordinationUnit { function: coordination_function(&scenario.coordination) };
    let CoordinationDecision { theta_star_s, mission_times_s } = unit.coordinate(&reports)?;

    let mut vehicles = Vec::with_capacity(scenario.vehicles.len());
    for (index, (((vehicle, request), initial), report)) in
        scenario.vehicles.iter().zip(&requests).zip(initials).zip(reports).enumerate()
    {
        // TP: replan to the mission time the CU gave.
        let coordinated = replan(scenario, request, &initial, mission_times_s[index])
            .map_err(|source| TeamPlanError::Plan { index, vehicle_id: vehicle.id, source })?;
        check_limits(vehicle.id, &coordinated, &all_capabilities[index])?;
        vehicles.push(VehiclePlan {
            vehicle_id: vehicle.id,
            path_length_m: vehicle.path_length_m(),
            report,
            initial,
            coordinated,
            limits: limits.get(index).cloned().unwrap_or_default(),
            theta_min: theta_mins[index],
        });
    }
    let trajectories: Vec<(u8, &Trajectory)> =
        vehicles.iter().map(|plan| (plan.vehicle_id, &plan.coordinated)).collect();
    let closest_approach = closest_approach(&trajectories);
    if let (Some(min_separation_m), Some(closest)) = (scenario.min_separation_m, closest_approach)
        && closest.distance_m < min_separation_m
    {
        return Err(TeamPlanError::TooClose {
            pair: closest.pair,
            distance_m: closest.distance_m,
            time_s: closest.time_s,
            min_separation_m,
        });
    }
    Ok(TeamPlan { theta_star_s, vehicles, closest_approach })
}

/// The TP's problem for one vehicle at its own time allocation.
pub fn plan_request(scenario: &Scenario, vehicle: &VehicleSpec) -> Result<PlanRequest, PlanError> {
    let waypoints_m: Vec<Vector3<f64>> = vehicle.waypoints_m.iter().map(|w| Vector3::from(*w)).collect();
    let segment_times_s = match scenario.time_allocation {
        TimeAllocationConfig::Uniform { v_pre_mps } | TimeAllocationConfig::Optimal { v_pre_mps } => {
            time_alloc::uniform(&waypoints_m, v_pre_mps)?
        }
        TimeAllocationConfig::Trapezoidal { v_max_mps, a_max_mps2 } => {
            time_alloc::trapezoidal(&waypoints_m, v_max_mps, a_max_mps2)?
        }
    };
    let limits = vehicle.limits.map_or(Limits::default(), |limits| Limits {
        max_speed_mps: limits.max_speed_mps,
        max_accel_mps2: limits.max_accel_mps2,
        norm: match limits.norm {
            LimitNormSpec::PerAxis => LimitNorm::PerAxis,
            LimitNormSpec::Euclidean => LimitNorm::Euclidean,
        },
    });
    let mut request = PlanRequest {
        yaw_rad: vehicle.yaw_deg.as_ref().map(|yaw| yaw.iter().map(|deg| deg.to_radians()).collect()),
        initial_yaw_rad: 0.0,
        start: end_state(&vehicle.start),
        end: end_state(&vehicle.end),
        segment_times_s,
        settings: PlannerSettings {
            order: scenario.planner.order,
            continuity: scenario.planner.continuity,
            ..PlannerSettings::default()
        },
        corridor: vehicle.corridor.map(|corridor| Corridor { half_width_m: corridor.half_width_m }),
        limits,
        waypoints_m,
    };
    if let TimeAllocationConfig::Optimal { .. } = scenario.time_allocation {
        let total_s: f64 = request.segment_times_s.iter().sum();
        request.segment_times_s =
            time_alloc::optimal(&request, total_s, &time_alloc::OptimalSettings::default())?.segment_times_s;
    }
    Ok(request)
}

fn end_state(spec: &EndStateSpec) -> EndState {
    EndState {
        velocity_mps: spec.velocity_mps.map(Vector3::from),
        acceleration_mps2: spec.acceleration_mps2.map(Vector3::from),
        jerk_mps3: spec.jerk_mps3.map(Vector3::from),
    }
}

fn solve(scenario: &Scenario, request: &PlanRequest) -> Result<Trajectory, PlanError> {
    match scenario.planner.solver {
        SolverChoice::Auto => plan::plan(request),
        SolverChoice::Clarabel => plan::plan_with(request, Solver::Clarabel),
    }
}

/// Without inequalities, stretching every segment by α = θ/θ_i is exactly the optimum at the
/// new time (the cost is homogeneous in time), so no solve is needed; with inequalities the
/// active set may change, so the TP solves again.
fn replan(
    scenario: &Scenario,
    request: &PlanRequest,
    initial: &Trajectory,
    mission_time_s: f64,
) -> Result<Trajectory, PlanError> {
    let alpha = mission_time_s / initial.total_time_s();
    if !request.has_inequalities() {
        return Ok(initial.time_scaled(alpha));
    }
    let mut scaled = request.clone();
    scaled.segment_times_s.iter_mut().for_each(|time_s| *time_s *= alpha);
    solve(scenario, &scaled)
}

/// [`capabilities_within`] the limits the vehicle's scenario `params` give.
pub fn capabilities(vehicle: &VehicleSpec, model: &VehicleModel) -> Capabilities {
    capabilities_within(vehicle, model, &VehicleLimits::from_scenario(vehicle))
}

/// The scenario's limits (norms), and what the vehicle's model and controller limits allow:
/// the thrust the position loop may command, the tilt limit, and [`PLANNING_FRACTION`] of
/// each speed and acceleration limit. A plan within all of them is within both the
/// scenario's and the vehicle's.
pub fn capabilities_within(
    vehicle: &VehicleSpec,
    model: &VehicleModel,
    limits: &VehicleLimits,
) -> Capabilities {
    let control = ControlLimits::default();
    Capabilities {
        max_speed_mps: vehicle.limits.and_then(|limits| limits.max_speed_mps),
        max_accel_mps2: vehicle.limits.and_then(|limits| limits.max_accel_mps2),
        max_specific_thrust_mps2: Some(model.max_thrust_n() * control.max_thrust_fraction / model.mass_kg),
        max_tilt_rad: Some(limits.planned(LimitParam::TiltMaxAir)),
        endurance_s: vehicle.endurance_s,
        max_speed_xy_mps: Some(limits.planned(LimitParam::XyVelMax)),
        max_climb_mps: Some(limits.planned(LimitParam::ZVelMaxUp)),
        max_descent_mps: Some(limits.planned(LimitParam::ZVelMaxDn)),
        max_accel_xy_mps2: Some(limits.planned(LimitParam::AccHor)),
        max_accel_up_mps2: Some(limits.planned(LimitParam::AccUpMax)),
        max_accel_down_mps2: Some(limits.planned(LimitParam::AccDownMax)),
    }
}

/// The CU's function for a scenario's `coordination`.
pub fn coordination_function(config: &CoordinationConfig) -> CoordinationFunction {
    match *config {
        CoordinationConfig::Max => CoordinationFunction::Max,
        CoordinationConfig::MinCost { time_weight } => CoordinationFunction::MinCost { time_weight },
        CoordinationConfig::None => CoordinationFunction::None,
    }
}

/// Relative slack on limits, for peaks found numerically at a bound.
const LIMIT_SLACK: f64 = 1e-6;

fn check_limits(vehicle_id: u8, plan: &Trajectory, capabilities: &Capabilities) -> Result<(), TeamPlanError> {
    let peaks = plan.peaks();
    let exceeds = |what: String| Err(TeamPlanError::ExceedsLimit { vehicle_id, what });
    if let Some(max) = capabilities.max_speed_mps
        && peaks.max_speed_mps > max * (1.0 + LIMIT_SLACK)
    {
        return exceeds(format!("its speed limit: {:.3} m/s > {max} m/s", peaks.max_speed_mps));
    }
    if let Some(max) = capabilities.max_accel_mps2
        && peaks.max_accel_mps2 > max * (1.0 + LIMIT_SLACK)
    {
        return exceeds(format!("its acceleration limit: {:.3} m/s² > {max} m/s²", peaks.max_accel_mps2));
    }
    if let Some(max) = capabilities.max_specific_thrust_mps2
        && peaks.max_thrust_mps2 > max * (1.0 + LIMIT_SLACK)
    {
        return exceeds(format!(
            "its thrust: {:.3} m/s² of specific thrust > {max:.3} m/s²",
            peaks.max_thrust_mps2
        ));
    }
    if let Some(max) = capabilities.max_tilt_rad
        && peaks.max_tilt_rad > max * (1.0 + LIMIT_SLACK)
    {
        return exceeds(format!(
            "its tilt limit: {:.1}° > {:.1}°",
            peaks.max_tilt_rad.to_degrees(),
            max.to_degrees()
        ));
    }
    let c = capabilities;
    for (param, peak, max) in [
        (LimitParam::XyVelMax, peaks.max_speed_xy_mps, c.max_speed_xy_mps),
        (LimitParam::ZVelMaxUp, peaks.max_climb_mps, c.max_climb_mps),
        (LimitParam::ZVelMaxDn, peaks.max_descent_mps, c.max_descent_mps),
        (LimitParam::AccHor, peaks.max_accel_xy_mps2, c.max_accel_xy_mps2),
        (LimitParam::AccUpMax, peaks.max_accel_up_mps2, c.max_accel_up_mps2),
        (LimitParam::AccDownMax, peaks.max_accel_down_mps2, c.max_accel_down_mps2),
    ] {
        if let Some(max) = max
            && peak > max * (1.0 + LIMIT_SLACK)
        {
            let unit = param.unit();
            return exceeds(format!(
                "its {} limit: {peak:.3} {unit} > {max:.3} {unit} ({PLANNING_FRACTION} × {param} {:.3} {unit})",
                param.what(),
                max / PLANNING_FRACTION,
            ));
        }
    }
    Ok(())
}

/// Sampling step of the closest-approach search; the minimum is then refined. [s]
const SEPARATION_SAMPLE_S: f64 = 0.01;

/// The most samples of the closest-approach search (10⁴ s at the sampling step).
const MAX_SEPARATION_SAMPLES: f64 = 1e6;

/// Samples per bounding box in the closest-approach search.
const SEPARATION_CHUNK: usize = 32;

/// The closest any two vehicles come, over the mission. A vehicle that has finished stays at
/// its last waypoint.
pub fn closest_approach(trajectories: &[(u8, &Trajectory)]) -> Option<ClosestApproach> {
    if trajectories.len() < 2 {
        return None;
    }
    let end_s = trajectories.iter().map(|(_, t)| t.total_time_s()).fold(0.0, f64::max);
    // Capped, so an absurd mission time (a waypoint 1e19 m away) cannot ask for more
    // samples than memory holds; past 10⁴ s the samples thin out, the refinement remains.
    let steps = (end_s / SEPARATION_SAMPLE_S).ceil().clamp(1.0, MAX_SEPARATION_SAMPLES) as usize;
    let times: Vec<f64> = (0..=steps).map(|k| end_s * k as f64 / steps as f64).collect();
    let positions: Vec<Vec<Vector3<f64>>> =
        trajectories.iter().map(|(_, trajectory)| trajectory.positions_at(&times)).collect();
    // Bounding boxes of every vehicle's samples, a chunk of them at a time: a pair's chunk
    // whose boxes are farther apart than the best distance so far cannot hold a closer sample.
    let boxes: Vec<Vec<(Vector3<f64>, Vector3<f64>)>> = positions
        .iter()
        .map(|samples| {
            samples
                .chunks(SEPARATION_CHUNK)
                .map(|chunk| chunk.iter().fold((chunk[0], chunk[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p))))
                .collect()
        })
        .collect();
    let box_gap_squared = |(lo_a, hi_a): &(Vector3<f64>, Vector3<f64>),
                           (lo_b, hi_b): &(Vector3<f64>, Vector3<f64>)| {
        (0..3).map(|i| (lo_b[i] - hi_a[i]).max(lo_a[i] - hi_b[i]).max(0.0).powi(2)).sum::<f64>()
    };
    // (squared distance, a, b, sample); the first smallest in (a, b, sample) order.
    let mut best: Option<(f64, usize, usize, usize)> = None;
    for a in 0..trajectories.len() {
        for b in a + 1..trajectories.len() {
            for (chunk, (box_a, box_b)) in boxes[a].iter().zip(&boxes[b]).enumerate() {
                if best.is_some_and(|(d, ..)| box_gap_squared(box_a, box_b) >= d) {
                    continue;
                }
                let first = chunk * SEPARATION_CHUNK;
                let last = (first + SEPARATION_CHUNK).min(times.len());
                let pairs = positions[a][first..last].iter().zip(&positions[b][first..last]);
                for (k, (pa, pb)) in (first..).zip(pairs) {
                    let distance_squared = (pa - pb).norm_squared();
                    if best.is_none_or(|(d, ..)| distance_squared < d) {
                        best = Some((distance_squared, a, b, k));
                    }
                }
            }
        }
    }
    let (_, a, b, k) = best?;
    let (ta, tb) = (trajectories[a].1, trajectories[b].1);
    let distance_at = |t: f64| (ta.eval(t).position_m - tb.eval(t).position_m).norm();
    // Golden-section search within the neighbouring samples.
    let (mut low, mut high) = (times[k.saturating_sub(1)], times[(k + 1).min(steps)]);
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let left = high - ratio * (high - low);
        let right = low + ratio * (high - low);
        if distance_at(left) <= distance_at(right) {
            high = right;
        } else {
            low = left;
        }
    }
    let refined_s = 0.5 * (low + high);
    let time_s = if distance_at(refined_s) <= distance_at(times[k]) { refined_s } else { times[k] };
    let (pa, pb) = (ta.eval(time_s).position_m, tb.eval(time_s).position_m);
    Some(ClosestApproach {
        distance_m: (pa - pb).norm(),
        time_s,
        pair: (trajectories[a].0, trajectories[b].0),
        midpoint_m: 0.5 * (pa + pb),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::coordination::ThetaMinBound;
    use rendezvous_common::model::GRAVITY_MPS2;

    #[test]
    fn the_paper_vehicles_are_coordinated_by_the_slower_one() {
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).unwrap();
        // θ_i = L(w_i)/v_pre, with L from the waypoints by hand.
        let l1 = 2f64.sqrt() + 2.0 * 1.25f64.sqrt() + 1.0;
        let l2 = 3.0 * 1.25f64.sqrt() + 0.5;
        let (theta1, theta2) = (l1 / 0.5, l2 / 0.5);
        assert!((team.vehicles[0].report.theta_s - theta1).abs() < 1e-12);
        assert!((team.vehicles[1].report.theta_s - theta2).abs() < 1e-12);
        let theta_star = team.theta_star_s.unwrap();
        assert!((theta_star - theta1.max(theta2)).abs() < 1e-12);
        for vehicle in &team.vehicles {
            assert!((vehicle.coordinated.total_time_s() - theta_star).abs() < 1e-9);
            let end = vehicle.coordinated.eval(theta_star).position_m;
            assert!((end - Vector3::new(0.0, 2.0, 3.0)).norm() < 1e-9, "ends at {end}");
        }
    }

    #[test]
    fn the_paper_vehicles_meet_at_their_common_target_at_theta_star() {
        let team = plan_team(&Scenario::paper()).unwrap();
        let closest = team.closest_approach.unwrap();
        assert!(closest.distance_m < 1e-6, "{closest:?}");
        assert!((closest.midpoint_m - Vector3::new(0.0, 2.0, 3.0)).norm() < 1e-3, "{closest:?}");
        // They can only meet at the target, which both reach at θ*.
        let theta_star = team.theta_star_s.unwrap();
        assert!((closest.time_s - theta_star).abs() < 0.05, "{closest:?} θ* = {theta_star}");
    }

    #[test]
    fn replanning_by_time_scaling_equals_a_full_re_solve() {
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).unwrap();
        for (vehicle, plan) in scenario.vehicles.iter().zip(&team.vehicles) {
            let mut request = plan_request(&scenario, vehicle).unwrap();
            let alpha = plan.coordinated.total_time_s() / plan.initial.total_time_s();
            request.segment_times_s.iter_mut().for_each(|t| *t *= alpha);
            let solved = plan::plan(&request).unwrap();
            let (scaled_cost, solved_cost) =
                (plan.coordinated.snap_cost().total(), solved.snap_cost().total());
            assert!(
                (scaled_cost - solved_cost).abs() <= 1e-8 * solved_cost,
                "{scaled_cost} vs {solved_cost}"
            );
            for k in 0..=200 {
                let t = solved.total_time_s() * k as f64 / 200.0;
                let gap = (plan.coordinated.eval(t).position_m - solved.eval(t).position_m).norm();
                assert!(gap < 1e-9, "{gap} m apart at t = {t}");
            }
        }
    }

    /// Each limit's ratio (peak over limit) of `plan`, sampled densely: an independent
    /// check of the peaks and of θ_min's closed forms.
    fn sampled_ratios(plan: &Trajectory, c: &Capabilities) -> Vec<(ThetaMinBound, f64)> {
        let mut peak = [0.0f64; 8];
        for (_, state) in plan.sample(plan.total_time_s() / 20_000.0) {
            let (v, a) = (state.velocity_mps, state.acceleration_mps2);
            let f = a + Vector3::z() * GRAVITY_MPS2;
            let values =
                [f.norm(), f.xy().norm().atan2(f.z), v.xy().norm(), v.z, -v.z, a.xy().norm(), a.z, -a.z];
            for (p, value) in peak.iter_mut().zip(values) {
                *p = p.max(value);
            }
        }
        let limit = |m: Option<f64>| m.unwrap_or(f64::INFINITY);
        vec![
            (ThetaMinBound::Thrust, peak[0] / limit(c.max_specific_thrust_mps2)),
            (ThetaMinBound::Vehicle(LimitParam::TiltMaxAir), peak[1] / limit(c.max_tilt_rad)),
            (ThetaMinBound::Vehicle(LimitParam::XyVelMax), peak[2] / limit(c.max_speed_xy_mps)),
            (ThetaMinBound::Vehicle(LimitParam::ZVelMaxUp), peak[3] / limit(c.max_climb_mps)),
            (ThetaMinBound::Vehicle(LimitParam::ZVelMaxDn), peak[4] / limit(c.max_descent_mps)),
            (ThetaMinBound::Vehicle(LimitParam::AccHor), peak[5] / limit(c.max_accel_xy_mps2)),
            (ThetaMinBound::Vehicle(LimitParam::AccUpMax), peak[6] / limit(c.max_accel_up_mps2)),
            (ThetaMinBound::Vehicle(LimitParam::AccDownMax), peak[7] / limit(c.max_accel_down_mps2)),
        ]
    }

    #[test]
    fn the_crazyflies_thrust_and_tilt_bound_how_fast_it_may_fly() {
        // Thrust and tilt alone (the controller's other limits left out): at θ_min the plan's
        // peak thrust or tilt sits at its limit.
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).unwrap();
        let model = VehicleModel::builtin("crazyflie").unwrap();
        let all = capabilities(&scenario.vehicles[0], &model);
        let thrust_and_tilt = Capabilities {
            max_specific_thrust_mps2: all.max_specific_thrust_mps2,
            max_tilt_rad: all.max_tilt_rad,
            ..Capabilities::default()
        };
        for plan in &team.vehicles {
            let min_s = crate::planning::coordination::feasible_set(&plan.initial, &thrust_and_tilt).min_s;
            let fastest = plan.initial.time_scaled(min_s / plan.report.theta_s);
            let at_limit =
                sampled_ratios(&fastest, &thrust_and_tilt).into_iter().map(|(_, r)| r).fold(0.0, f64::max);
            assert!((at_limit - 1.0).abs() < 1e-3, "vehicle {}: {at_limit}", plan.vehicle_id);
            assert!(min_s < plan.report.theta_s);
        }
    }

    #[test]
    fn at_theta_min_the_limit_named_sits_at_its_limit_and_no_other_is_exceeded() {
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).unwrap();
        let model = VehicleModel::builtin("crazyflie").unwrap();
        for (vehicle, plan) in scenario.vehicles.iter().zip(&team.vehicles) {
            let c = capabilities(vehicle, &model);
            let fastest = plan.initial.time_scaled(plan.theta_min.min_s / plan.report.theta_s);
            let ratios = sampled_ratios(&fastest, &c);
            let (binding, ratio) = ratios
                .iter()
                .copied()
                .fold((ThetaMinBound::Thrust, 0.0), |best, r| if r.1 > best.1 { r } else { best });
            // Dense sampling finds the peaks to within 1e-3 of the refined ones.
            assert!((ratio - 1.0).abs() < 1e-3, "vehicle {}: {ratios:?}", plan.vehicle_id);
            assert_eq!(plan.theta_min.set_by, Some(binding), "vehicle {}: {ratios:?}", plan.vehicle_id);
            assert_eq!(plan.theta_min.min_s, plan.report.feasible.min_s);
        }
    }

    #[test]
    fn a_slow_climb_limit_sets_theta_min_as_the_closed_form_says() {
        // One straight 2 m climb in T = 4 s, at rest (velocity, acceleration and jerk zero) at
        // both ends: the septic smoothstep z(τ) = h(35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷), whose climb
        // rate h/T · 140 τ³(1 − τ)³ peaks at τ = ½ at 2.1875 h/T. With MPC_Z_VEL_MAX_UP
        // 0.25 m/s, θ_min = T · peak / (0.9 · 0.25).
        let (h_m, t_s, v_up_mps) = (2.0, 4.0, 0.25);
        let mut request =
            PlanRequest::new(vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 1.0 + h_m)], vec![t_s]);
        request.start = EndState::rest_with_zero_jerk();
        request.end = EndState::rest_with_zero_jerk();
        let climb = plan::plan(&request).unwrap();
        let peak_mps = 2.1875 * h_m / t_s;
        let mut vehicle = Scenario::paper().vehicles[0].clone();
        vehicle.params.insert("MPC_Z_VEL_MAX_UP".into(), v_up_mps);
        let model = VehicleModel::builtin("crazyflie").unwrap();
        let c = capabilities(&vehicle, &model);
        let manager = CoordinationManager { vehicle_id: 1, capabilities: c, arrival_offset_s: 0.0 };
        let (report, theta_min) = manager.report_and_theta_min(&climb);
        let expected_s = t_s * peak_mps / (PLANNING_FRACTION * v_up_mps);
        assert!(
            (theta_min.min_s - expected_s).abs() <= 1e-9 * expected_s,
            "{} vs {expected_s}",
            theta_min.min_s
        );
        assert_eq!(report.feasible.min_s, theta_min.min_s);
        assert_eq!(theta_min.set_by, Some(ThetaMinBound::Vehicle(LimitParam::ZVelMaxUp)));
        assert_eq!(theta_min.set_by.unwrap().label(), "climb rate");
        // Dense sampling of the polynomial agrees with the closed form peak.
        let sampled = climb.sample(t_s / 100_000.0).iter().map(|(_, s)| s.velocity_mps.z).fold(0.0, f64::max);
        assert!((sampled - peak_mps).abs() < 1e-6, "{sampled} vs {peak_mps}");
    }

    #[test]
    fn a_plan_beyond_the_vehicles_limits_is_refused_before_flying() {
        // Without coordination θ_i is flown as planned: the slow climber's own plan climbs
        // faster than its MPC_Z_VEL_MAX_UP allows, and the team plan says so.
        let text = include_str!("../../../scenarios/paper-two-uav-slow-climber.json");
        let mut scenario = Scenario::from_json(text, "paper-two-uav-slow-climber.json").unwrap();
        scenario.coordination = CoordinationConfig::None;
        let err = plan_team(&scenario).unwrap_err().to_string();
        assert!(err.starts_with("vehicle 1: its coordinated plan exceeds its climb rate limit"), "{err}");
        assert!(err.contains("MPC_Z_VEL_MAX_UP 0.250 m/s"), "{err}");
        // Coordinated, θ* rises to vehicle 1's θ_min, set by its climb rate: a plan it can fly.
        scenario.coordination = CoordinationConfig::Max;
        let team = plan_team(&scenario).unwrap();
        let slow = &team.vehicles[0];
        assert_eq!(slow.theta_min.set_by, Some(ThetaMinBound::Vehicle(LimitParam::ZVelMaxUp)));
        assert!((team.theta_star_s.unwrap() - slow.theta_min.min_s).abs() < 1e-9);
        assert!(slow.coordinated.peaks().max_climb_mps <= PLANNING_FRACTION * 0.25 * (1.0 + 1e-6));
    }

    #[test]
    fn an_unknown_model_is_named_with_its_vehicle() {
        let mut scenario = Scenario::paper();
        scenario.vehicles[1].model = "no-such-model".into();
        let err = plan_team(&scenario).unwrap_err();
        assert!(err.to_string().starts_with("vehicles[1].model (id 2)"), "{err}");
    }

    #[test]
    fn too_close_plans_are_refused() {
        let mut scenario = Scenario::paper();
        scenario.min_separation_m = Some(0.3);
        match plan_team(&scenario) {
            Err(TeamPlanError::TooClose { pair: (1, 2), distance_m, .. }) => assert!(distance_m < 0.3),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn without_coordination_each_vehicle_keeps_its_own_time() {
        let mut scenario = Scenario::paper();
        scenario.coordination = CoordinationConfig::None;
        let team = plan_team(&scenario).unwrap();
        assert_eq!(team.theta_star_s, None);
        for plan in &team.vehicles {
            assert!((plan.coordinated.total_time_s() - plan.report.theta_s).abs() < 1e-12);
        }
    }

    #[test]
    fn the_pruned_closest_approach_search_finds_the_brute_force_minimum() {
        let settings = crate::scenario::generate::RingSettings::new(12, 3);
        let team = plan_team(&crate::scenario::generate::ring(&settings).unwrap()).unwrap();
        let plans: Vec<(u8, &Trajectory)> =
            team.vehicles.iter().map(|v| (v.vehicle_id, &v.coordinated)).collect();
        let closest = closest_approach(&plans).unwrap();
        // Every pair at every 10 ms sample, evaluated one state at a time.
        let end_s = plans.iter().map(|(_, t)| t.total_time_s()).fold(0.0, f64::max);
        let steps = (end_s / SEPARATION_SAMPLE_S).ceil() as usize;
        let mut brute = (f64::INFINITY, (0, 0));
        for k in 0..=steps {
            let t = end_s * k as f64 / steps as f64;
            for (i, (id_a, a)) in plans.iter().enumerate() {
                for (id_b, b) in &plans[i + 1..] {
                    let d = (a.eval(t).position_m - b.eval(t).position_m).norm();
                    if d < brute.0 {
                        brute = (d, (*id_a, *id_b));
                    }
                }
            }
        }
        assert_eq!(closest.pair, brute.1);
        assert!(closest.distance_m <= brute.0 + 1e-12, "{closest:?} vs {brute:?}");
        assert!(closest.distance_m >= brute.0 - 1e-3, "{closest:?} vs {brute:?}");
    }

    #[test]
    fn closest_approach_of_two_crossing_lines_is_found_between_samples() {
        // Two straight rest-to-rest moves that cross at (0.5, 0.5, 1) at mid-time, one of them
        // lifted by 0.2 m: the closest approach is 0.2 m at t = T/2, by symmetry.
        let make = |from: [f64; 3], to: [f64; 3]| {
            let mut request = PlanRequest::new(vec![Vector3::from(from), Vector3::from(to)], vec![3.3]);
            request.start = EndState::rest();
            request.end = EndState::rest();
            plan::plan(&request).unwrap()
        };
        let a = make([0.0, 0.0, 1.0], [1.0, 1.0, 1.0]);
        let b = make([1.0, 0.0, 1.2], [0.0, 1.0, 1.2]);
        let closest = closest_approach(&[(1, &a), (2, &b)]).unwrap();
        assert!((closest.distance_m - 0.2).abs() < 1e-9, "{closest:?}");
        assert!((closest.time_s - 1.65).abs() < 1e-4, "{closest:?}");
    }
}
