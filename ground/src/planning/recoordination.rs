//! Re-coordination in flight, pure: states and estimates in, a new θ* and new plans out.
//!
//! In flight each vehicle's CM estimates its ETA (its plan's end plus its lag and offset delay,
//! [`crate::planning::progress`]). Once the ETAs, less the arrival offsets, spread by more
//! than a threshold ([`should_recoordinate`]), the CU picks a new θ* from them by the
//! scenario's coordination function ([`recoordinate`]) and every TP replans the rest of its
//! path to arrive then ([`replan_rest`]): through its remaining waypoints, from its plan's
//! state (position to jerk, and yaw to its acceleration) at a switch time a little ahead of
//! the setpoint stream, so that no setpoint jumps. A vehicle far off its plan
//! ([`is_far_off_plan`]) replans from its measured state instead: the plan's state there is
//! not where it is.

use crate::planning::coordination::{
    CoordinationError, CoordinationFunction, CoordinationReport, CoordinationUnit, FeasibleSet,
};
use crate::planning::plan::{
    EndState, MIN_SEGMENT_LENGTH_M, PlanError, PlanRequest, Solver, Trajectory, YawStart, plan_with_yaw_start,
};
use nalgebra::Vector3;

/// A vehicle farther than this from its plan replans from its measured state: starting from
/// the plan's state would ask it to be somewhere it is not. [m]
pub const FAR_OFF_PLAN_M: f64 = 0.3;

/// The least mission time from now to the earliest ETA for a re-coordination: later, the
/// vehicles are on their final approach, where a new θ* can only make the arrival abrupt. [s]
pub const MIN_TIME_LEFT_S: f64 = 1.0;

/// The least time the rest of a plan may last, before and after replanning: shorter, the rest
/// is a final approach whose fixed start (position to jerk) and rest end leave nothing to
/// re-time. [s]
pub const MIN_REST_S: f64 = 0.25;

/// The shortest piece a switch may leave on either side of a waypoint, so that neither the
/// old plan's cut segment nor the rest's first segment is a sliver (whose derivatives, scaled
/// by its duration to the minus j, would be rounding noise, or would have to be huge). A
/// switch closer than this to the waypoint ahead moves onto it; one closer to the waypoint
/// behind moves this far past it. Always later: what comes before the switch may already
/// have been sent. [s]
pub const MIN_PIECE_S: f64 = 0.02;

/// Where a vehicle far off its plan is at the switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredStart {
    /// [m]
    pub position_m: Vector3<f64>,
    /// [m/s]
    pub velocity_mps: Vector3<f64>,
    /// How far along its plan it is (its CM's progress time, on the plan's clock): the
    /// waypoints the plan reaches after it are the ones still to pass. A vehicle behind its
    /// plan has not passed those the plan passed between its progress and the switch. [s]
    pub progress_s: f64,
}

/// A plan replanned in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Replanned {
    /// The whole plan on the mission clock: the old one up to `switch_s`, the new rest after.
    pub plan: Trajectory,
    /// Where the two meet: the switch asked for, or moved later by up to [`MIN_PIECE_S`]. [s]
    pub switch_s: f64,
    /// The rest's own problem (its time 0 is `switch_s`).
    pub rest_request: PlanRequest,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecoordinationError {
    #[error("{what} = {value} must be finite and not negative")]
    BadTime { what: &'static str, value: f64 },
    #[error(
        "the switch at {switch_s:.3} s leaves {left_s:.3} s of the plan: replanning needs at least {MIN_REST_S} s"
    )]
    TooLate { switch_s: f64, left_s: f64 },
    #[error(
        "the new arrival at {end_s:.3} s is {left_s:.3} s after the switch at {switch_s:.3} s: it must be at least {MIN_REST_S} s after"
    )]
    EndTooSoon { switch_s: f64, end_s: f64, left_s: f64 },
    #[error("measured progress_s = {progress_s} s must lie within the plan, before its end at {end_s} s")]
    BadProgress { progress_s: f64, end_s: f64 },
    #[error("replanning the rest: {0}")]
    Plan(#[from] PlanError),
}

/// Replans the rest of a vehicle's flight to arrive at `end_s` (T', mission time: the new θ*
/// plus the vehicle's arrival offset), switching from `current` (the plan it flies, on the
/// mission clock, perhaps already replanned) at `switch_s`.
///
/// `request` is the vehicle's problem as the team planned it: its yaw (constant or per
/// waypoint), settings, end state, corridor and limits carry over. The rest passes through the
/// waypoints `current` reaches after the switch (after `measured.progress_s` when starting from
/// a measured state), with `current`'s remaining segment times (the first cut at the switch)
/// retimed to fill T' − t_s (the first piece kept when the later segments can take the
/// change, see [`retimed`]), and starts from `current`'s velocity, acceleration and jerk at the
/// switch (the yaw from its yaw, yaw rate and yaw acceleration), so that the result is
/// continuous to the jerk there; from a measured state it starts at the measured position and
/// velocity with zero acceleration and free jerk, so the setpoints jump to where the vehicle
/// is. Without inequalities it is solved in closed form, with them by Clarabel.
pub fn replan_rest(
    request: &PlanRequest,
    current: &Trajectory,
    switch_s: f64,
    end_s: f64,
    measured: Option<&MeasuredStart>,
) -> Result<Replanned, RecoordinationError> {
    replan_rest_timed(request, current, switch_s, end_s, measured, RestTiming::Uniform)
}

/// How the rest's segment times fill T' − t_s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RestTiming {
    /// Every remaining segment scaled alike ([`replan_rest`]).
    #[default]
    Uniform,
    /// A later arrival is taken up by the segments before the last, which keeps its
    /// duration: the vehicle makes its final approach at the pace it was planned to, and
    /// enters the arrival radius as long before its arrival as it would have. For a delay of
    /// seconds (a hold of another vehicle), where stretching the approach too would move
    /// the radius entry by a large part of the delay. An earlier arrival, or only the last
    /// segment left, is scaled uniformly.
    KeepApproach,
}

/// [`replan_rest`] with the rest's segment times filled as `timing` says.
pub fn replan_rest_timed(
    request: &PlanRequest,
    current: &Trajectory,
    switch_s: f64,
    end_s: f64,
    measured: Option<&MeasuredStart>,
    timing: RestTiming,
) -> Result<Replanned, RecoordinationError> {
    for (what, value) in [("switch_s", switch_s), ("end_s", end_s)] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(RecoordinationError::BadTime { what, value });
        }
    }
    let switch_s = moved_switch_s(current, switch_s);
    let left_s = current.total_time_s() - switch_s;
    if left_s < MIN_REST_S {
        return Err(RecoordinationError::TooLate { switch_s, left_s });
    }
    if end_s - switch_s < MIN_REST_S {
        return Err(RecoordinationError::EndTooSoon { switch_s, end_s, left_s: end_s - switch_s });
    }
    let rest_request = rest_request(request, current, switch_s, end_s, measured, timing)?;
    let solver = if rest_request.has_inequalities() { Solver::Clarabel } else { Solver::FastPath };
    let state = current.eval(switch_s);
    let yaw_start = YawStart { rate_radps: state.yaw_rate_radps, accel_radps2: state.yaw_accel_radps2 };
    let rest = plan_with_yaw_start(&rest_request, solver, yaw_start)?;
    let plan = current.spliced(switch_s, &rest)?;
    Ok(Replanned { plan, switch_s, rest_request })
}

/// The switch moved off any sliver next to a waypoint ([`MIN_PIECE_S`]), always later.
fn moved_switch_s(plan: &Trajectory, switch_s: f64) -> f64 {
    let times = plan.waypoint_times_s();
    let mut moved_s = switch_s;
    if let Some(&behind_s) = times.iter().rev().find(|&&t| t <= switch_s)
        && moved_s > behind_s
        && moved_s - behind_s < MIN_PIECE_S
    {
        moved_s = behind_s + MIN_PIECE_S;
    }
    if let Some(&ahead_s) = times.iter().find(|&&t| t >= moved_s)
        && ahead_s - moved_s < MIN_PIECE_S
    {
        moved_s = ahead_s;
    }
    moved_s
}

/// The problem of the rest of the flight from the switch (see [`replan_rest`]).
fn rest_request(
    request: &PlanRequest,
    current: &Trajectory,
    switch_s: f64,
    end_s: f64,
    measured: Option<&MeasuredStart>,
    timing: RestTiming,
) -> Result<PlanRequest, RecoordinationError> {
    let state = current.eval(switch_s);
    let (start_m, start) = match measured {
        None => (
            state.position_m,
            EndState {
                velocity_mps: Some(state.velocity_mps),
                acceleration_mps2: Some(state.acceleration_mps2),
                jerk_mps3: Some(state.jerk_mps3),
            },
        ),
        Some(measured) => (
            measured.position_m,
            EndState {
                velocity_mps: Some(measured.velocity_mps),
                acceleration_mps2: Some(Vector3::zeros()),
                jerk_mps3: None,
            },
        ),
    };
    let from_s = match measured {
        None => switch_s,
        Some(measured) => {
            let end_s = current.total_time_s();
            if !(measured.progress_s.is_finite() && (0.0..end_s).contains(&measured.progress_s)) {
                return Err(RecoordinationError::BadProgress { progress_s: measured.progress_s, end_s });
            }
            measured.progress_s
        }
    };
    let (waypoint_indices, times_s) = remaining(current, from_s, start_m, measured.is_some());
    let waypoint_times_s = current.waypoint_times_s();
    let segment_times_s = retimed(&times_s, end_s - switch_s, measured.is_none(), timing);
    Ok(PlanRequest {
        waypoints_m: std::iter::once(start_m)
            .chain(waypoint_indices.iter().map(|&i| current.waypoints_m()[i]))
            .collect(),
        yaw_rad: request.yaw_rad.as_ref().map(|_| {
            // The plan's yaw at its waypoints is theirs (and already unwrapped along it).
            std::iter::once(state.yaw_rad)
                .chain(waypoint_indices.iter().map(|&i| current.eval(waypoint_times_s[i]).yaw_rad))
                .collect()
        }),
        initial_yaw_rad: state.yaw_rad,
        start,
        end: request.end,
        segment_times_s,
        settings: request.settings,
        corridor: request.corridor,
        limits: request.limits,
    })
}

/// The rest's segment times, `times_s` (the old plan's, the first cut at the switch) made to
/// last `total_s`. Starting from the old plan's state (`from_plan`) a first piece shorter
/// than [`KEEP_FIRST_PIECE_BELOW_S`] keeps its time when later segments can take the whole
/// change: the start's velocity, acceleration and jerk are the old plan's, made for that
/// time, and a short first piece squeezed or stretched against them must bend hard to meet
/// them (by metres, just before a waypoint). With
/// [`RestTiming::KeepApproach`] a later arrival leaves the last segment its time too, when
/// some segment between takes the change. What is not kept scales alike; if nothing is left
/// to take the change (or it would be squeezed below [`MIN_LATER_SCALE`]), less is kept, down
/// to every time scaled alike.
fn retimed(times_s: &[f64], total_s: f64, from_plan: bool, timing: RestTiming) -> Vec<f64> {
    let n = times_s.len();
    let later = total_s > times_s.iter().sum::<f64>();
    let keep_first = from_plan && times_s[0] < KEEP_FIRST_PIECE_BELOW_S;
    let keep_last = timing == RestTiming::KeepApproach && later;
    let attempts = [(keep_first, keep_last), (keep_first, false), (false, false)];
    for (keep_first, keep_last) in attempts {
        let kept = |i: usize| (keep_first && i == 0) || (keep_last && i == n - 1);
        let kept_s: f64 = (0..n).filter(|&i| kept(i)).map(|i| times_s[i]).sum();
        let scaled_s: f64 = (0..n).filter(|&i| !kept(i)).map(|i| times_s[i]).sum();
        if scaled_s <= 0.0 {
            continue;
        }
        let alpha = (total_s - kept_s) / scaled_s;
        let needs_room = keep_first || keep_last;
        if needs_room && (alpha.is_nan() || alpha < MIN_LATER_SCALE) {
            continue;
        }
        return (0..n).map(|i| if kept(i) { times_s[i] } else { times_s[i] * alpha }).collect();
    }
    // A single piece of no time: nothing to scale.
    times_s.iter().map(|_| total_s / n as f64).collect()
}

/// A first piece shorter than this keeps its time (see [`retimed`]); a longer one bends
/// little when retimed (measured on the paper's plans: a tenth of the deviation a piece of
/// 0.1 s gave). [s]
const KEEP_FIRST_PIECE_BELOW_S: f64 = 1.0;

/// The least factor the segments that are not kept may be scaled by: faster than this, the
/// change is shared by all. Three times the pace on what is left is already beyond what the
/// vehicles' limits leave room for.
const MIN_LATER_SCALE: f64 = 1.0 / 3.0;

/// The waypoints of `plan` still ahead at plan time `from_s` (their indices) and the plan's
/// times between them, the first from `from_s`. From a measured start, a first waypoint
/// where the vehicle already is counts as passed (unless it is the last), and the first time
/// is at least [`MIN_PIECE_S`] (a vehicle off its plan is not where the plan's time says).
fn remaining(
    plan: &Trajectory,
    from_s: f64,
    start_m: Vector3<f64>,
    measured: bool,
) -> (Vec<usize>, Vec<f64>) {
    let times = plan.waypoint_times_s();
    let last = times.len() - 1;
    let mut first = times.iter().position(|&t| t > from_s).unwrap_or(last);
    if measured && first < last && (plan.waypoints_m()[first] - start_m).norm() < MIN_SEGMENT_LENGTH_M {
        first += 1;
    }
    let mut times_s: Vec<f64> = std::iter::once(times[first] - from_s)
        .chain(times[first..].windows(2).map(|pair| pair[1] - pair[0]))
        .collect();
    if measured {
        times_s[0] = times_s[0].max(MIN_PIECE_S);
    }
    ((first..=last).collect(), times_s)
}

/// Whether a vehicle measured at `position_m` at mission time `time_s` [s] is so far from its
/// plan's point then ([`FAR_OFF_PLAN_M`]) that it should replan from its measured state.
pub fn is_far_off_plan(plan: &Trajectory, time_s: f64, position_m: &Vector3<f64>) -> bool {
    (plan.eval(time_s).position_m - position_m).norm() > FAR_OFF_PLAN_M
}

/// The earliest a held vehicle can arrive: at the hold's end (`hold_end_s`, mission time)
/// it goes on from the point its plan (ending at `plan_end_s`) had at `held_at_s`, and needs
/// the rest of that plan from there. Its CM reports this as its ETA while it is held: how it
/// tracks the standstill says nothing of when it arrives. [s]
pub fn held_eta_floor_s(hold_end_s: f64, plan_end_s: f64, held_at_s: f64) -> f64 {
    hold_end_s + (plan_end_s - held_at_s).max(0.0)
}

/// What the CU hears in flight from one vehicle still on its way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InFlightReport {
    pub vehicle_id: u8,
    /// Its CM's ETA at its target (mission time). [s]
    pub eta_s: f64,
    /// It arrives this long after θ*. [s]
    pub arrival_offset_s: f64,
    /// Θ_i, as its CM reported it before the flight (its own arrival's mission time). [s]
    pub feasible: FeasibleSet,
    /// The snap cost of the rest of its plan as it flies it: from its progress on, over
    /// `eta_s` − now. Only min-cost coordination uses it. [m²/s⁷]
    pub remaining_snap_cost: f64,
}

impl InFlightReport {
    /// From the vehicle's report before the flight, its ETA now and its remaining cost.
    pub fn new(report: &CoordinationReport, eta_s: f64, remaining_snap_cost: f64) -> InFlightReport {
        InFlightReport {
            vehicle_id: report.vehicle_id,
            eta_s,
            arrival_offset_s: report.arrival_offset_s,
            feasible: report.feasible,
            remaining_snap_cost,
        }
    }

    /// The θ* at which it would arrive as it flies: its ETA less its arrival offset. [s]
    pub fn theta_s(&self) -> f64 {
        self.eta_s - self.arrival_offset_s
    }
}

/// The CU's new decision in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Recoordination {
    /// θ*'. [s]
    pub theta_star_s: f64,
    /// θ*' − θ*. [s]
    pub shift_s: f64,
    /// Each vehicle's new arrival, θ*' plus its arrival offset (the T' of [`replan_rest`]),
    /// in the order of the reports. [s]
    pub arrivals_s: Vec<(u8, f64)>,
}

/// The new θ* from the vehicles still flying (a vehicle that left the team is not among
/// `vehicles`, and no longer bounds θ*), by the scenario's coordination function; `None` for
/// [`CoordinationFunction::None`], which never coordinates.
///
/// It is the CU's own decision ([`CoordinationUnit::coordinate`]) with times measured from
/// `now_s`: each vehicle reports as its θ_i the time it has left at its pace (ETA − now), as
/// its cost the snap cost of that rest, and its Θ_i and offset moved by −now. So for `max`,
/// θ*' = max over vehicles of max(ETA_i − o_i, min Θ_i − o_i), limited to the intersection of
/// the Θ_i − o_i; for `min-cost`, θ*' minimises Σ J_i (R_i / (θ + o_i − now))⁷ + w θ over it,
/// J_i the remaining cost and R_i = ETA_i − now the remaining time: the cost coordination.rs
/// minimises, of the rest of each flight, time-scaled. An empty intersection is an error
/// naming every vehicle's set.
pub fn recoordinate(
    function: CoordinationFunction,
    vehicles: &[InFlightReport],
    theta_star_s: f64,
    now_s: f64,
) -> Result<Option<Recoordination>, CoordinationError> {
    if function == CoordinationFunction::None {
        return Ok(None);
    }
    let reports: Vec<CoordinationReport> = vehicles
        .iter()
        .map(|vehicle| CoordinationReport {
            vehicle_id: vehicle.vehicle_id,
            theta_s: vehicle.eta_s - now_s,
            feasible: FeasibleSet {
                min_s: vehicle.feasible.min_s - now_s,
                max_s: vehicle.feasible.max_s - now_s,
            },
            arrival_offset_s: vehicle.arrival_offset_s - now_s,
            snap_cost_at_theta: vehicle.remaining_snap_cost,
        })
        .collect();
    let decision = CoordinationUnit { function }.coordinate(&reports)?;
    let new_s = decision.theta_star_s.expect("a coordinating function decides θ*");
    Ok(Some(Recoordination {
        theta_star_s: new_s,
        shift_s: new_s - theta_star_s,
        arrivals_s: vehicles
            .iter()
            .map(|vehicle| (vehicle.vehicle_id, new_s + vehicle.arrival_offset_s))
            .collect(),
    }))
}

/// When the CU re-coordinates in flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecoordinationPolicy {
    /// Once the ETAs less their arrival offsets spread by more than this. [s]
    pub threshold_s: f64,
    /// And at least this long after the last re-coordination, so that the vehicles settle on
    /// their new plans (and their CMs' estimates on them) before the next. [s]
    pub min_interval_s: f64,
}

/// Whether to re-coordinate now (`now_s`, mission time): the function coordinates, every ETA
/// is known, they spread by more than the threshold, the last re-coordination
/// (`last_recoordination_s`, if any) is at least the minimum interval ago, and the earliest
/// ETA is at least [`MIN_TIME_LEFT_S`] away.
pub fn should_recoordinate(
    policy: &RecoordinationPolicy,
    function: CoordinationFunction,
    vehicles: &[InFlightReport],
    last_recoordination_s: Option<f64>,
    now_s: f64,
) -> bool {
    if function == CoordinationFunction::None || vehicles.iter().any(|vehicle| !vehicle.theta_s().is_finite())
    {
        return false;
    }
    let thetas = vehicles.iter().map(InFlightReport::theta_s);
    let spread_s = thetas.clone().fold(f64::NEG_INFINITY, f64::max) - thetas.fold(f64::INFINITY, f64::min);
    let earliest_s = vehicles.iter().map(|vehicle| vehicle.eta_s).fold(f64::INFINITY, f64::min);
    spread_s > policy.threshold_s
        && last_recoordination_s.is_none_or(|last_s| now_s - last_s >= policy.min_interval_s)
        && earliest_s - now_s >= MIN_TIME_LEFT_S
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::plan::{FlatState, Limits, plan, plan_with};
    use crate::planning::team::{TeamPlan, plan_request, plan_team};
    use crate::scenario::Scenario;

    struct Paper {
        scenario: Scenario,
        team: TeamPlan,
    }

    fn paper() -> Paper {
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).unwrap();
        Paper { scenario, team }
    }

    impl Paper {
        fn request(&self, index: usize) -> PlanRequest {
            plan_request(&self.scenario, &self.scenario.vehicles[index]).unwrap()
        }

        fn current(&self, index: usize) -> &Trajectory {
            &self.team.vehicles[index].coordinated
        }

        fn theta_star_s(&self) -> f64 {
            self.team.theta_star_s.unwrap()
        }
    }

    /// Largest relative gap of position, velocity, acceleration and jerk between two states,
    /// each relative to the larger of the two magnitudes (at least 1).
    fn continuity_gaps(a: &FlatState, b: &FlatState) -> [f64; 4] {
        let rel = |x: Vector3<f64>, y: Vector3<f64>| (x - y).norm() / x.norm().max(y.norm()).max(1.0);
        [
            rel(a.position_m, b.position_m),
            rel(a.velocity_mps, b.velocity_mps),
            rel(a.acceleration_mps2, b.acceleration_mps2),
            rel(a.jerk_mps3, b.jerk_mps3),
        ]
    }

    /// The states at the end of the segment before the switch and at the start of the one after.
    fn around_switch(plan: &Trajectory, switch_s: f64) -> (FlatState, FlatState) {
        let after = plan
            .segments()
            .iter()
            .position(|seg| seg.start_s() == switch_s)
            .expect("a segment starts at the switch");
        assert!(after > 0, "the switch is not at the start");
        (plan.segments()[after - 1].eval_tau(1.0), plan.segments()[after].eval_tau(0.0))
    }

    #[test]
    fn the_replanned_rest_continues_the_plan_to_the_jerk() {
        let paper = paper();
        let switch_s = 3.0;
        for index in 0..2 {
            let current = paper.current(index);
            let end_s = paper.theta_star_s() + 0.3;
            let replanned = replan_rest(&paper.request(index), current, switch_s, end_s, None).unwrap();
            assert_eq!(replanned.switch_s, switch_s);
            let (before, after) = around_switch(&replanned.plan, switch_s);
            let old = current.eval(switch_s);
            // Measured: at most 1e-16 in position, 6e-16 in velocity, 2e-15 in acceleration
            // and 1.1e-14 in jerk, relative.
            let gaps = [
                continuity_gaps(&before, &after),
                continuity_gaps(&before, &old),
                continuity_gaps(&after, &old),
            ];
            for gap in gaps.iter().flatten() {
                assert!(*gap < 1e-9, "vehicle {index}: {gaps:?}");
            }
        }
    }

    #[test]
    fn the_rest_passes_every_remaining_waypoint_on_a_stretched_clock_and_ends_at_rest() {
        let paper = paper();
        let switch_s = 3.0;
        for index in 0..2 {
            let current = paper.current(index);
            let old_end_s = current.total_time_s();
            let end_s = old_end_s + 0.7;
            let replanned = replan_rest(&paper.request(index), current, switch_s, end_s, None).unwrap();
            let plan = &replanned.plan;
            assert!((plan.total_time_s() - end_s).abs() < 1e-9);
            let end = plan.eval(end_s);
            assert!(end.velocity_mps.norm() < 1e-9 && end.acceleration_mps2.norm() < 1e-9, "{end:?}");
            let target = Vector3::new(0.0, 2.0, 3.0);
            assert!((end.position_m - target).norm() < 1e-9);
            // Every waypoint the old plan reaches after the switch, on the old clock stretched
            // by (T' − t_k)/(T − t_k) about t_k: the first waypoint ahead if the piece up to it
            // is short (it keeps its time: the start's velocity to jerk are made for it), else
            // the switch.
            let old_times = current.waypoint_times_s();
            let first_s = *old_times.iter().find(|&&t| t > switch_s).unwrap();
            let about_s = if first_s - switch_s < KEEP_FIRST_PIECE_BELOW_S { first_s } else { switch_s };
            let alpha = (end_s - about_s) / (old_end_s - about_s);
            let mut checked = 0;
            for (waypoint, &old_s) in
                current.waypoints_m().iter().zip(&old_times).filter(|(_, t)| **t > switch_s)
            {
                let new_s = about_s + alpha * (old_s - about_s);
                let at = plan.eval(new_s).position_m;
                assert!((at - waypoint).norm() < 1e-9, "vehicle {index}: {at} at {new_s} s, not {waypoint}");
                assert!(plan.waypoint_times_s().iter().any(|&t| (t - new_s).abs() < 1e-9));
                checked += 1;
            }
            assert!(checked >= 2, "vehicle {index}: {checked} waypoints after 3 s");
        }
    }

    #[test]
    fn keeping_the_approach_takes_a_delay_up_before_the_last_segment() {
        let paper = paper();
        let switch_s = 3.0;
        for index in 0..2 {
            let current = paper.current(index);
            let old_end_s = current.total_time_s();
            let last_s = *current.segment_times_s().last().unwrap();
            let end_s = old_end_s + 2.0;
            let timed = |end_s: f64, timing: RestTiming| {
                replan_rest_timed(&paper.request(index), current, switch_s, end_s, None, timing).unwrap().plan
            };
            let plan = timed(end_s, RestTiming::KeepApproach);
            assert!((plan.total_time_s() - end_s).abs() < 1e-9);
            // The final approach keeps its duration; the segments before it, from the switch
            // on, fill the rest: (old last waypoint time − t_s) + 2 s.
            assert!((plan.segment_times_s().last().unwrap() - last_s).abs() < 1e-9, "vehicle {index}");
            let old_times = current.waypoint_times_s();
            let new_times = plan.waypoint_times_s();
            let before_last = |times: &[f64]| times[times.len() - 2];
            assert!((before_last(&new_times) - (before_last(&old_times) + 2.0)).abs() < 1e-9);
            let end = plan.eval(end_s);
            assert!(
                end.velocity_mps.norm() < 1e-9
                    && (end.position_m - Vector3::new(0.0, 2.0, 3.0)).norm() < 1e-9
            );
            // An earlier arrival is scaled uniformly, as replan_rest does.
            assert_eq!(
                timed(old_end_s - 0.3, RestTiming::KeepApproach),
                timed(old_end_s - 0.3, RestTiming::Uniform)
            );
        }
    }

    #[test]
    fn a_rest_retimed_from_just_before_a_waypoint_stays_near_the_old_path() {
        // Each switch from 4 s to 8 s, every 50 ms (so some fall just before a waypoint), each
        // arrival moved from 0.2 s earlier to 0.7 s later: the rest stays within 0.25 m of the
        // old rest run on a clock stretched to the new end (measured: 0.20 m at worst, with
        // the 0.7 s stretch; squeezing or stretching the first piece against the start's
        // velocity gave 5.5 m just before a waypoint).
        let paper = paper();
        for index in 0..2 {
            let current = paper.current(index);
            let old_end_s = current.total_time_s();
            let mut worst_m: f64 = 0.0;
            for k in 0..=80 {
                let switch_s = 4.0 + 0.05 * k as f64;
                for shift_s in [-0.2, 0.0, 0.3, 0.7] {
                    let end_s = old_end_s + shift_s;
                    let Ok(replanned) = replan_rest(&paper.request(index), current, switch_s, end_s, None)
                    else {
                        continue;
                    };
                    let switch_s = replanned.switch_s;
                    for j in 0..=200 {
                        let fraction = j as f64 / 200.0;
                        let new = replanned.plan.eval(switch_s + fraction * (end_s - switch_s));
                        let old = current.eval(switch_s + fraction * (old_end_s - switch_s));
                        worst_m = worst_m.max((new.position_m - old.position_m).norm());
                    }
                }
            }
            assert!(worst_m < 0.25, "vehicle {index}: {worst_m} m from the old path");
        }
    }

    #[test]
    fn replanning_to_the_old_arrival_reproduces_the_old_rest() {
        // The old plan's rest satisfies the new problem's constraints (it starts from its own
        // position to jerk at t_s, through the same waypoints at the same times) and its
        // optimality conditions (degree 7, C⁶ at the waypoints, zero snap at the end), so it is
        // the new problem's unique minimiser: the two differ only by the rounding of two KKT
        // solves. Measured: under 3e-13 m here; the bound leaves a factor of about 30.
        let paper = paper();
        for index in 0..2 {
            let current = paper.current(index);
            for switch_s in [1.3, 3.0, 5.5] {
                let end_s = current.total_time_s();
                let replanned = replan_rest(&paper.request(index), current, switch_s, end_s, None).unwrap();
                let worst_m = (0..=2000)
                    .map(|k| end_s * k as f64 / 2000.0)
                    .map(|t| (replanned.plan.eval(t).position_m - current.eval(t).position_m).norm())
                    .fold(0.0, f64::max);
                assert!(worst_m < 1e-11, "vehicle {index}, switch {switch_s}: {worst_m} m");
            }
        }
    }

    #[test]
    fn a_measured_start_is_honoured_and_the_waypoints_it_has_not_passed_stay() {
        let paper = paper();
        let current = paper.current(0);
        // Vehicle 1 passes its first waypoint at √2 / 0.5 ≈ 2.83 s; measured at 3 s still before
        // it, 1.5 s behind and 0.4 m off.
        let first_waypoint_s = current.waypoint_times_s()[1];
        assert!((first_waypoint_s - 2f64.sqrt() / 0.5).abs() < 1e-9);
        let behind = current.eval(1.5);
        let measured = MeasuredStart {
            position_m: behind.position_m + Vector3::new(0.4, 0.0, 0.0),
            velocity_mps: behind.velocity_mps * 0.8,
            progress_s: 1.5,
        };
        assert!(is_far_off_plan(current, 3.0, &measured.position_m));
        let end_s = paper.theta_star_s() + 1.5;
        let replanned = replan_rest(&paper.request(0), current, 3.0, end_s, Some(&measured)).unwrap();
        let start = replanned.plan.eval(3.0);
        assert!((start.position_m - measured.position_m).norm() < 1e-12);
        assert!((start.velocity_mps - measured.velocity_mps).norm() < 1e-9);
        assert!(start.acceleration_mps2.norm() < 1e-9);
        // Before the switch, the old plan.
        for t in [0.5, 2.0, 2.999] {
            assert!((replanned.plan.eval(t).position_m - current.eval(t).position_m).norm() < 1e-12);
        }
        // All four waypoints after the measured progress, the first one included.
        assert_eq!(replanned.rest_request.waypoints_m[1..], current.waypoints_m()[1..]);
        for waypoint in &current.waypoints_m()[1..] {
            let reached = replanned
                .plan
                .waypoint_times_s()
                .iter()
                .any(|&t| (replanned.plan.eval(t).position_m - waypoint).norm() < 1e-9);
            assert!(reached, "{waypoint}");
        }
        assert!((replanned.plan.total_time_s() - end_s).abs() < 1e-9);
    }

    #[test]
    fn only_the_last_segment_left_is_replanned_too() {
        let paper = paper();
        let current = paper.current(0);
        let times = current.waypoint_times_s();
        let last_interior_s = times[times.len() - 2];
        let switch_s = last_interior_s + 0.5;
        let end_s = current.total_time_s() + 0.4;
        let replanned = replan_rest(&paper.request(0), current, switch_s, end_s, None).unwrap();
        assert_eq!(replanned.rest_request.waypoints_m.len(), 2);
        let (before, after) = around_switch(&replanned.plan, switch_s);
        for gap in continuity_gaps(&before, &after) {
            assert!(gap < 1e-9);
        }
        let end = replanned.plan.eval(end_s);
        assert!((end.position_m - Vector3::new(0.0, 2.0, 3.0)).norm() < 1e-9);
        assert!(end.velocity_mps.norm() < 1e-9 && end.acceleration_mps2.norm() < 1e-9);
    }

    #[test]
    fn a_switch_next_to_a_waypoint_moves_later_off_the_sliver() {
        let paper = paper();
        let current = paper.current(0);
        let waypoint_s = current.waypoint_times_s()[2];
        let end_s = current.total_time_s();
        let just_before = replan_rest(&paper.request(0), current, waypoint_s - 1e-6, end_s, None).unwrap();
        assert_eq!(just_before.switch_s, waypoint_s);
        assert_eq!(just_before.rest_request.waypoints_m[0], current.waypoints_m()[2]);
        let just_after = replan_rest(&paper.request(0), current, waypoint_s + 1e-6, end_s, None).unwrap();
        assert!((just_after.switch_s - (waypoint_s + MIN_PIECE_S)).abs() < 1e-12);
        for replanned in [just_before, just_after] {
            let (before, after) = around_switch(&replanned.plan, replanned.switch_s);
            for gap in continuity_gaps(&before, &after) {
                assert!(gap < 1e-9, "{}", replanned.switch_s);
            }
        }
    }

    #[test]
    fn too_late_a_switch_or_too_early_an_arrival_is_refused() {
        let paper = paper();
        let (request, current) = (paper.request(0), paper.current(0));
        let end_s = current.total_time_s();
        assert!(matches!(
            replan_rest(&request, current, end_s - 0.1, end_s + 1.0, None),
            Err(RecoordinationError::TooLate { .. })
        ));
        assert!(matches!(
            replan_rest(&request, current, end_s + 1.0, end_s + 3.0, None),
            Err(RecoordinationError::TooLate { .. })
        ));
        for new_end_s in [2.9, 3.0, 3.1] {
            let err = replan_rest(&request, current, 3.0, new_end_s, None).unwrap_err();
            assert!(matches!(err, RecoordinationError::EndTooSoon { .. }), "{err}");
        }
        for bad in [f64::NAN, -1.0] {
            assert!(matches!(
                replan_rest(&request, current, bad, end_s, None),
                Err(RecoordinationError::BadTime { what: "switch_s", .. })
            ));
        }
        let measured =
            MeasuredStart { position_m: Vector3::zeros(), velocity_mps: Vector3::zeros(), progress_s: end_s };
        assert!(matches!(
            replan_rest(&request, current, 3.0, end_s, Some(&measured)),
            Err(RecoordinationError::BadProgress { .. })
        ));
    }

    /// A plan with per-waypoint yaw, for the yaw's continuity.
    fn yawing() -> (PlanRequest, Trajectory) {
        let waypoints = vec![
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.5, 1.5),
            Vector3::new(2.0, 0.0, 2.0),
            Vector3::new(2.5, 1.0, 2.0),
        ];
        let mut request = PlanRequest::new(waypoints, vec![2.5, 2.0, 3.0]);
        request.yaw_rad = Some(vec![0.0, 1.0, -0.5, 3.0]);
        let current = plan(&request).unwrap();
        (request, current)
    }

    #[test]
    fn the_yaw_continues_to_its_acceleration_and_passes_the_waypoint_yaws() {
        let (request, current) = yawing();
        let switch_s = 3.1;
        let end_s = current.total_time_s() + 1.2;
        let replanned = replan_rest(&request, &current, switch_s, end_s, None).unwrap();
        let (before, after) = around_switch(&replanned.plan, switch_s);
        let old = current.eval(switch_s);
        for (a, b) in [(before, after), (before, old)] {
            assert!((a.yaw_rad - b.yaw_rad).abs() < 1e-9);
            assert!((a.yaw_rate_radps - b.yaw_rate_radps).abs() < 1e-9);
            assert!((a.yaw_accel_radps2 - b.yaw_accel_radps2).abs() < 1e-9);
        }
        // The remaining waypoints' yaws at their new times: −0.5 rad, then 3 rad the short way
        // round from it (3.5 rad apart is 2π − 3.5 the other way), 3 − 2π.
        let times = replanned.plan.waypoint_times_s();
        let n = times.len();
        assert!((replanned.plan.eval(times[n - 2]).yaw_rad - -0.5).abs() < 1e-9);
        let last_rad = 3.0 - std::f64::consts::TAU;
        assert!((replanned.plan.eval(times[n - 1]).yaw_rad - last_rad).abs() < 1e-9);
        // And the old arrival gives the old yaw back (the argument of the position's test, for
        // ∫ψ''² with yaw rate and acceleration fixed at the switch).
        let same = replan_rest(&request, &current, switch_s, current.total_time_s(), None).unwrap();
        let worst_rad = (0..=1000)
            .map(|k| current.total_time_s() * k as f64 / 1000.0)
            .map(|t| (same.plan.eval(t).yaw_rad - current.eval(t).yaw_rad).abs())
            .fold(0.0, f64::max);
        // Measured: 5e-14 rad.
        assert!(worst_rad < 1e-10, "{worst_rad}");
    }

    #[test]
    fn with_limits_clarabel_replans_within_them() {
        let (mut request, _) = yawing();
        request.limits = Limits { max_speed_mps: Some(0.9), max_accel_mps2: Some(1.0), ..Limits::default() };
        let current = plan(&request).unwrap();
        let switch_s = 3.1;
        let end_s = current.total_time_s() + 0.5;
        let replanned = replan_rest(&request, &current, switch_s, end_s, None).unwrap();
        // The fast path cannot have solved it.
        assert_eq!(
            plan_with(&replanned.rest_request, Solver::FastPath),
            Err(PlanError::InequalitiesNeedClarabel)
        );
        let peaks = replanned.plan.peaks();
        assert!(peaks.max_speed_mps <= 0.9 * (1.0 + 1e-6), "{peaks:?}");
        assert!(peaks.max_accel_mps2 <= 1.0 * (1.0 + 1e-6), "{peaks:?}");
        // Clarabel meets the fixed start to its own tolerance (1e-8), not to the closed form's
        // (measured: 2e-12 relative in jerk).
        let (before, after) = around_switch(&replanned.plan, switch_s);
        let gaps = continuity_gaps(&before, &after);
        for gap in gaps {
            assert!(gap < 1e-6, "{gaps:?}");
        }
    }

    fn in_flight(vehicle_id: u8, eta_s: f64, arrival_offset_s: f64, feasible: FeasibleSet) -> InFlightReport {
        InFlightReport { vehicle_id, eta_s, arrival_offset_s, feasible, remaining_snap_cost: 1.0 }
    }

    const MAX: CoordinationFunction = CoordinationFunction::Max;

    #[test]
    fn max_waits_for_the_latest_vehicle() {
        let vehicles = [
            in_flight(1, 10.0, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(2, 10.4, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(3, 12.1, 2.0, FeasibleSet::UNBOUNDED),
        ];
        let decision = recoordinate(MAX, &vehicles, 10.0, 4.0).unwrap().unwrap();
        // Vehicle 3 arrives 2 s after θ*: its ETA says θ* = 10.1; vehicle 2's says 10.4.
        assert!((decision.theta_star_s - 10.4).abs() < 1e-12);
        assert!((decision.shift_s - 0.4).abs() < 1e-12);
        let arrivals: Vec<(u8, f64)> =
            decision.arrivals_s.iter().map(|&(id, t)| (id, (t * 1e9).round() / 1e9)).collect();
        assert_eq!(arrivals, vec![(1, 10.4), (2, 10.4), (3, 12.4)]);
    }

    #[test]
    fn max_respects_every_feasible_set() {
        // Vehicle 1 cannot arrive before 11 s: θ* = 11 although every ETA is earlier.
        let slow = FeasibleSet { min_s: 11.0, max_s: 30.0 };
        let vehicles = [in_flight(1, 10.0, 0.0, slow), in_flight(2, 10.4, 0.0, FeasibleSet::UNBOUNDED)];
        let decision = recoordinate(MAX, &vehicles, 10.0, 4.0).unwrap().unwrap();
        assert!((decision.theta_star_s - 11.0).abs() < 1e-12);
        // Vehicle 2's endurance ends at 10.2 s: the latest ETA is cut to it.
        let short = FeasibleSet { min_s: 0.0, max_s: 10.2 };
        let vehicles = [in_flight(1, 10.6, 0.0, FeasibleSet::UNBOUNDED), in_flight(2, 10.0, 0.0, short)];
        let decision = recoordinate(MAX, &vehicles, 10.0, 4.0).unwrap().unwrap();
        assert!((decision.theta_star_s - 10.2).abs() < 1e-12);
        // Offsets move the sets: vehicle 2 arriving 1 s after θ* accepts θ* up to 9.2 s only,
        // vehicle 1 needs 9.5 s at least.
        let vehicles = [
            in_flight(1, 10.0, 0.0, FeasibleSet { min_s: 9.5, max_s: 40.0 }),
            in_flight(2, 11.0, 1.0, short),
        ];
        let err = recoordinate(MAX, &vehicles, 10.0, 4.0).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("vehicle 1 accepts θ* in [9.500, 40.000] s"), "{text}");
        assert!(text.contains("vehicle 2 accepts θ* in [-1.000, 9.200] s"), "{text}");
    }

    #[test]
    fn a_vehicle_that_left_no_longer_holds_the_team_back() {
        let vehicles = [
            in_flight(1, 10.1, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(2, 13.0, 0.0, FeasibleSet { min_s: 12.0, max_s: f64::INFINITY }),
            in_flight(3, 10.2, 0.0, FeasibleSet::UNBOUNDED),
        ];
        let all = recoordinate(MAX, &vehicles, 10.0, 4.0).unwrap().unwrap();
        assert!((all.theta_star_s - 13.0).abs() < 1e-12);
        let without_2 = [vehicles[0], vehicles[2]];
        let rest = recoordinate(MAX, &without_2, 10.0, 4.0).unwrap().unwrap();
        assert!((rest.theta_star_s - 10.2).abs() < 1e-12);
        assert_eq!(rest.arrivals_s.iter().map(|(id, _)| *id).collect::<Vec<_>>(), vec![1, 3]);
    }

    #[test]
    fn without_coordination_nothing_is_recoordinated() {
        let vehicles = [
            in_flight(1, 10.0, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(2, 12.0, 0.0, FeasibleSet::UNBOUNDED),
        ];
        assert_eq!(recoordinate(CoordinationFunction::None, &vehicles, 10.0, 4.0), Ok(None));
    }

    #[test]
    fn min_cost_balances_the_remaining_snap_against_time_from_now() {
        // d/dθ [Σ J_i (R_i / (θ − now))⁷ + w θ] = 0  ⇒  θ − now = (7 Σ J_i R_i⁷ / w)^(1/8).
        let now_s = 4.0;
        let mut vehicles = [
            in_flight(1, 10.0, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(2, 10.6, 0.0, FeasibleSet::UNBOUNDED),
        ];
        vehicles[0].remaining_snap_cost = 0.3;
        vehicles[1].remaining_snap_cost = 0.2;
        let time_weight = 1e-4;
        let sum = 0.3 * 6.0f64.powi(7) + 0.2 * 6.6f64.powi(7);
        let expected_s = now_s + (7.0 * sum / time_weight).powf(1.0 / 8.0);
        let function = CoordinationFunction::MinCost { time_weight };
        let decision = recoordinate(function, &vehicles, 10.0, now_s).unwrap().unwrap();
        assert!(
            (decision.theta_star_s - expected_s).abs() < 1e-9 * expected_s,
            "{} vs {expected_s}",
            decision.theta_star_s
        );
        // Without a time weight the longest common time: the shortest endurance.
        vehicles[0].feasible = FeasibleSet { min_s: 0.0, max_s: 14.0 };
        vehicles[1].feasible = FeasibleSet { min_s: 0.0, max_s: 15.0 };
        let unweighted = CoordinationFunction::MinCost { time_weight: 0.0 };
        let decision = recoordinate(unweighted, &vehicles, 10.0, now_s).unwrap().unwrap();
        assert!((decision.theta_star_s - 14.0).abs() < 1e-9);
    }

    const POLICY: RecoordinationPolicy = RecoordinationPolicy { threshold_s: 0.2, min_interval_s: 2.0 };

    #[test]
    fn a_spread_beyond_the_threshold_recoordinates() {
        let on_time = in_flight(1, 10.0, 0.0, FeasibleSet::UNBOUNDED);
        let late = in_flight(2, 10.3, 0.0, FeasibleSet::UNBOUNDED);
        let slightly = in_flight(2, 10.15, 0.0, FeasibleSet::UNBOUNDED);
        assert!(should_recoordinate(&POLICY, MAX, &[on_time, late], None, 4.0));
        assert!(!should_recoordinate(&POLICY, MAX, &[on_time, slightly], None, 4.0));
        // Offsets are taken off: 12.3 s for a vehicle 2 s after θ* is 0.3 s early, not late.
        let offset = in_flight(3, 12.1, 2.0, FeasibleSet::UNBOUNDED);
        assert!(!should_recoordinate(&POLICY, MAX, &[on_time, offset], None, 4.0));
        // The late vehicle leaves: nothing left to wait for.
        assert!(!should_recoordinate(&POLICY, MAX, &[on_time], None, 4.0));
        assert!(!should_recoordinate(&POLICY, MAX, &[], None, 4.0));
    }

    #[test]
    fn not_too_soon_after_the_last_nor_too_close_to_the_arrival_nor_without_coordination() {
        let vehicles = [
            in_flight(1, 10.0, 0.0, FeasibleSet::UNBOUNDED),
            in_flight(2, 10.5, 0.0, FeasibleSet::UNBOUNDED),
        ];
        assert!(!should_recoordinate(&POLICY, MAX, &vehicles, Some(3.0), 4.0));
        assert!(should_recoordinate(&POLICY, MAX, &vehicles, Some(2.0), 4.0));
        // The earliest ETA 1 s away at the latest.
        assert!(should_recoordinate(&POLICY, MAX, &vehicles, None, 10.0 - MIN_TIME_LEFT_S));
        assert!(!should_recoordinate(&POLICY, MAX, &vehicles, None, 9.5));
        assert!(!should_recoordinate(&POLICY, CoordinationFunction::None, &vehicles, None, 4.0));
        let unknown = [vehicles[0], in_flight(2, f64::NAN, 0.0, FeasibleSet::UNBOUNDED)];
        assert!(!should_recoordinate(&POLICY, MAX, &unknown, None, 4.0));
    }
}
