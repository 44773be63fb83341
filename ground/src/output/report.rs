//! What the ground reports: the plan as JSON and as a table.

use crate::mission::flight::RecoordinationRecord;
use crate::mission::flight_log::{LatencySummary, LinkLog, ProcessCpu, VehicleOutcome};
use crate::planning::limits::{LimitSource, PLANNING_FRACTION};
use crate::planning::plan::{AxisCosts, Trajectory};
use crate::planning::progress::ProgressEstimate;
use crate::planning::team::TeamPlan;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// `ground plan --json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanSummary {
    pub scenario: String,
    /// θ*, null without coordination. [s]
    pub theta_star_s: Option<f64>,
    pub vehicles: Vec<VehiclePlanSummary>,
    /// Null with fewer than two vehicles.
    pub min_separation: Option<SeparationSummary>,
}

#[derive(Debug, Clone, Serialize)]
pub struct VehiclePlanSummary {
    pub id: u8,
    /// [m]
    pub path_length_m: f64,
    /// θ_i. [s]
    pub theta_s: f64,
    /// Θ_i: [min, max]; max is null when unbounded. [s]
    pub feasible_theta_s: [Option<f64>; 2],
    /// [s]
    pub arrival_offset_s: f64,
    pub initial: TrajectorySummary,
    pub coordinated: TrajectorySummary,
    /// The vehicle's controller limits the plan keeps within (to the planning fraction of
    /// each speed and acceleration limit), in PX4's units, with where each came from.
    pub limits: Vec<LimitSummary>,
    /// The fraction of the vehicle's speed and acceleration limits planned to.
    pub planning_fraction: f64,
    /// What set θ_min ("climb rate", "thrust"); null when nothing bounds it.
    pub theta_min_set_by: Option<String>,
    /// The PX4 parameter that set θ_min, if one of the vehicle's limits did.
    pub theta_min_param: Option<&'static str>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LimitSummary {
    /// PX4's name (`MPC_Z_VEL_MAX_UP`).
    pub name: &'static str,
    /// In `unit`.
    pub value: f64,
    pub unit: &'static str,
    /// `vehicle`, `scenario_params` or `model_default`.
    pub source: LimitSource,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrajectorySummary {
    /// [s]
    pub segment_times_s: Vec<f64>,
    /// [s]
    pub total_time_s: f64,
    /// ∫(p⁽⁴⁾)² dt per axis in physical time. [m²/s⁷]
    pub snap_cost: SnapCostSummary,
    /// [m/s]
    pub max_speed_mps: f64,
    /// [m/s²]
    pub max_accel_mps2: f64,
    /// Largest ‖a + g ẑ‖. [m/s²]
    pub max_specific_thrust_mps2: f64,
    /// [deg]
    pub max_tilt_deg: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct SnapCostSummary {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub total: f64,
    /// ∫(ψ'')² dt. [rad²/s³]
    pub yaw: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct SeparationSummary {
    /// [m]
    pub distance_m: f64,
    /// [s]
    pub time_s: f64,
    pub pair: [u8; 2],
    /// Midpoint of the pair then, ENU. [m]
    pub midpoint_m: [f64; 3],
}

impl From<AxisCosts> for SnapCostSummary {
    fn from(costs: AxisCosts) -> Self {
        SnapCostSummary { x: costs.x, y: costs.y, z: costs.z, total: costs.total(), yaw: costs.yaw }
    }
}

impl TrajectorySummary {
    pub fn of(trajectory: &Trajectory) -> Self {
        let peaks = trajectory.peaks();
        TrajectorySummary {
            segment_times_s: trajectory.segment_times_s(),
            total_time_s: trajectory.total_time_s(),
            snap_cost: trajectory.snap_cost().into(),
            max_speed_mps: peaks.max_speed_mps,
            max_accel_mps2: peaks.max_accel_mps2,
            max_specific_thrust_mps2: peaks.max_thrust_mps2,
            max_tilt_deg: peaks.max_tilt_rad.to_degrees(),
        }
    }
}

impl PlanSummary {
    pub fn of(scenario_name: &str, team: &TeamPlan) -> Self {
        PlanSummary {
            scenario: scenario_name.to_owned(),
            theta_star_s: team.theta_star_s,
            vehicles: team
                .vehicles
                .iter()
                .map(|plan| VehiclePlanSummary {
                    id: plan.vehicle_id,
                    path_length_m: plan.path_length_m,
                    theta_s: plan.report.theta_s,
                    feasible_theta_s: [
                        Some(plan.report.feasible.min_s),
                        plan.report.feasible.max_s.is_finite().then_some(plan.report.feasible.max_s),
                    ],
                    arrival_offset_s: plan.report.arrival_offset_s,
                    initial: TrajectorySummary::of(&plan.initial),
                    coordinated: TrajectorySummary::of(&plan.coordinated),
                    limits: plan
                        .limits
                        .values()
                        .iter()
                        .map(|v| LimitSummary {
                            name: v.param.name(),
                            value: v.value,
                            unit: v.param.unit(),
                            source: v.source,
                        })
                        .collect(),
                    planning_fraction: PLANNING_FRACTION,
                    theta_min_set_by: plan.theta_min.set_by.map(|b| b.label().to_owned()),
                    theta_min_param: plan.theta_min.set_by.and_then(|b| b.param()).map(|p| p.name()),
                })
                .collect(),
            min_separation: team.closest_approach.map(|closest| SeparationSummary {
                distance_m: closest.distance_m,
                time_s: closest.time_s,
                pair: [closest.pair.0, closest.pair.1],
                midpoint_m: closest.midpoint_m.into(),
            }),
        }
    }

    /// A table for people.
    pub fn to_table(&self) -> String {
        let mut out = String::new();
        let times = |times: &[f64]| times.iter().map(|t| format!("{t:.3}")).collect::<Vec<_>>().join(" ");
        let _ = writeln!(out, "scenario {}", self.scenario);
        for vehicle in &self.vehicles {
            let _ = writeln!(out);
            let _ = writeln!(
                out,
                "vehicle {}: path length {:.3} m, θ_i {:.3} s, feasible θ in [{:.3}, {}] s{}",
                vehicle.id,
                vehicle.path_length_m,
                vehicle.theta_s,
                vehicle.feasible_theta_s[0].unwrap_or(0.0),
                vehicle.feasible_theta_s[1].map_or("∞".to_owned(), |max| format!("{max:.3}")),
                if vehicle.arrival_offset_s > 0.0 {
                    format!(", arrives {:.3} s after θ*", vehicle.arrival_offset_s)
                } else {
                    String::new()
                },
            );
            if let Some(by) = &vehicle.theta_min_set_by {
                let source = vehicle
                    .theta_min_param
                    .and_then(|name| vehicle.limits.iter().find(|l| l.name == name))
                    .map_or(String::new(), |l| {
                        format!(" ({} {} {}, from the {})", l.name, l.value, l.unit, source_label(l.source))
                    });
                let _ = writeln!(out, "  θ_min set by its {by}{source}");
            }
            let limits: Vec<String> = vehicle
                .limits
                .iter()
                .map(|l| format!("{} {} {} ({})", l.name, l.value, l.unit, source_label(l.source)))
                .collect();
            let _ = writeln!(
                out,
                "  limits, planned to {:.0} % of speeds and accelerations: {}",
                vehicle.planning_fraction * 100.0,
                limits.join(", ")
            );
            let _ = writeln!(
                out,
                "  {:<12} {:>9} {:>12} {:>12} {:>12} {:>12} {:>9} {:>10} {:>8}  segment times [s]",
                "", "T [s]", "J_x", "J_y", "J_z", "J [m²/s⁷]", "v [m/s]", "a [m/s²]", "tilt [°]"
            );
            for (label, plan) in [("initial", &vehicle.initial), ("coordinated", &vehicle.coordinated)] {
                let _ = writeln!(
                    out,
                    "  {:<12} {:>9.3} {:>12} {:>12} {:>12} {:>12} {:>9.3} {:>10.3} {:>8.2}  {}",
                    label,
                    plan.total_time_s,
                    significant(plan.snap_cost.x),
                    significant(plan.snap_cost.y),
                    significant(plan.snap_cost.z),
                    significant(plan.snap_cost.total),
                    plan.max_speed_mps,
                    plan.max_accel_mps2,
                    plan.max_tilt_deg,
                    times(&plan.segment_times_s),
                );
            }
        }
        let _ = writeln!(out);
        match self.theta_star_s {
            Some(theta) => {
                let _ = writeln!(out, "θ* = {theta:.3} s (coordinated arrival)");
            }
            None => {
                let _ = writeln!(out, "no coordination: each vehicle keeps its own θ_i");
            }
        }
        if let Some(closest) = &self.min_separation {
            let [x, y, z] = closest.midpoint_m;
            let _ = writeln!(
                out,
                "closest approach: vehicles {} and {}, {:.3} m apart at t = {:.3} s near ({x:.3}, {y:.3}, {z:.3})",
                closest.pair[0], closest.pair[1], closest.distance_m, closest.time_s
            );
        }
        out
    }
}

fn source_label(source: LimitSource) -> &'static str {
    source.label()
}

/// Five significant digits, in plain notation where that stays short.
fn significant(value: f64) -> String {
    let magnitude = value.abs();
    if magnitude == 0.0 {
        return "0".to_owned();
    }
    if (1e-3..1e6).contains(&magnitude) {
        let decimals = (4 - magnitude.log10().floor() as i32).clamp(0, 7) as usize;
        format!("{value:.decimals$}")
    } else {
        format!("{value:.4e}")
    }
}

#[cfg(test)]
mod tests {
    use super::{FlightReport, significant};
    use crate::mission::flight::Ending;
    use crate::mission::flight_log::{FlightLog, VehicleOutcome, straight_line_log};

    /// Two vehicles flown to the end of the mission; the second stops 34 cm short.
    fn one_missed() -> FlightLog {
        let mut arrived = straight_line_log(&[(1.0, 0.5), (2.0, 1.0)]);
        let mut short = straight_line_log(&[(1.0, 0.5), (2.0, 0.66)]);
        short.vehicle_id = 2;
        for vehicle in [&mut arrived, &mut short] {
            vehicle.outcome = vehicle.flown_to_the_end(0.05);
        }
        FlightLog { scenario: "t".into(), theta_star_s: Some(2.0), vehicles: vec![arrived, short] }
    }

    #[test]
    fn a_report_written_in_flight_is_in_progress_and_no_success() {
        let mut log = one_missed();
        for vehicle in &mut log.vehicles {
            vehicle.outcome = VehicleOutcome::InProgress;
        }
        let report = FlightReport::of(&log, None, 0.05, 1.0, None, 1.0).at("flying", Some(1.5));
        assert_eq!((report.ending.as_str(), report.phase.as_str()), (super::IN_PROGRESS, "flying"));
        assert!(!report.succeeded() && report.reason.is_none());
        assert_eq!(report.mission_time_s, Some(1.5));
        // Both logs' last samples are at 2 s.
        let last: Vec<Option<f64>> = report.vehicles.iter().map(|v| v.last_sample_s).collect();
        assert!(last.iter().all(|t| t.is_some_and(|t| (t - 2.0).abs() < 0.05)), "{last:?}");
        let ended = FlightReport::of(&one_missed(), Some(&Ending::Completed), 0.05, 1.0, None, 1.0);
        assert_eq!(ended.phase, "done");

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        report.write(&path).unwrap();
        ended.write(&path).unwrap();
        let read: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(read["ending"], "missed", "the last write replaces the copy whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
    }

    #[test]
    fn a_missed_target_is_no_success_and_leaves_no_spread() {
        let report = FlightReport::of(&one_missed(), Some(&Ending::Completed), 0.05, 1.0, None, 1.0);
        assert!(!report.succeeded());
        assert_eq!(report.ending, "missed");
        assert_eq!(
            report.reason.as_deref(),
            Some("vehicle 2 never stayed within 5.0 cm of its target (last 34.0 cm away)")
        );
        assert_eq!(report.arrival_spread_s, None);
        assert_eq!(report.arrival_spread_missing.as_deref(), Some("vehicle 2 never arrived"));
        let statuses: Vec<&str> = report.vehicles.iter().map(|v| v.status.as_str()).collect();
        assert_eq!(statuses, ["completed", "missed"]);
        let table = report.to_table();
        assert!(table.starts_with("scenario t: missed\n"), "{table}");
        assert!(table.contains("no arrival spread: vehicle 2 never arrived"), "{table}");

        let mut both = one_missed();
        both.vehicles.truncate(1);
        assert_eq!(both.vehicles[0].outcome, VehicleOutcome::Completed);
        let report = FlightReport::of(&both, Some(&Ending::Completed), 0.05, 1.0, None, 1.0);
        assert!(
            report.succeeded()
                && report.arrival_spread_s == Some(0.0)
                && report.arrival_spread_missing.is_none()
        );
    }

    #[test]
    fn a_team_that_falls_behind_and_never_arrives_is_no_success() {
        // A swarm too large for the ground: every vehicle tracks at first, then falls
        // further behind each sample and ends far from its target (1 m along x).
        let behind = |id: u8| {
            let mut log = straight_line_log(&[(0.5, 0.06), (1.0, 0.4), (1.5, 0.5), (2.0, 0.45), (2.5, 0.3)]);
            log.vehicle_id = id;
            log.outcome = log.flown_to_the_end(0.05);
            log
        };
        let log =
            FlightLog { scenario: "t".into(), theta_star_s: Some(2.0), vehicles: vec![behind(1), behind(2)] };
        let report = FlightReport::of(&log, Some(&Ending::Completed), 0.05, 1.0, None, 1.0);
        assert!(!report.succeeded());
        assert_eq!(report.ending, "missed");
        for vehicle in &report.vehicles {
            assert_eq!(vehicle.status, "missed");
            assert_eq!(vehicle.arrival_time_s, None);
            // 1 m − 0.3 m.
            assert!((vehicle.final_error_m.unwrap() - 0.7).abs() < 1e-12);
        }
        // A vehicle whose outcome was never decided is not completed either.
        let mut undecided = one_missed();
        undecided.vehicles.truncate(1);
        undecided.vehicles[0].outcome = VehicleOutcome::InProgress;
        let report = FlightReport::of(&undecided, Some(&Ending::Completed), 0.05, 1.0, None, 1.0);
        assert!(!report.succeeded());
        assert_eq!(report.reason.as_deref(), Some("vehicle 1 has no outcome"));
    }

    #[test]
    fn the_plan_names_each_limit_its_source_and_what_set_theta_min() {
        use super::PlanSummary;
        use crate::planning::limits::VehicleLimits;
        use crate::planning::team::plan_team_with_limits;
        let scenario = crate::scenario::Scenario::paper();
        // Vehicle 1 reported a slow climb (and nothing else); vehicle 2 nothing at all.
        let mut reported = [None; 7];
        reported[1] = Some(0.25);
        let limits = [VehicleLimits::from_reported(&reported), VehicleLimits::model_defaults()];
        let team = plan_team_with_limits(&scenario, &limits).unwrap();
        let summary = PlanSummary::of("t", &team);
        let table = summary.to_table();
        assert!(
            table.contains("θ_min set by its climb rate (MPC_Z_VEL_MAX_UP 0.25 m/s, from the vehicle)"),
            "{table}"
        );
        assert!(table.contains("MPC_ACC_HOR 3 m/s² (model default)"), "{table}");
        let json = serde_json::to_value(&summary).unwrap();
        let first = &json["vehicles"][0];
        assert_eq!(first["theta_min_param"], "MPC_Z_VEL_MAX_UP");
        assert_eq!(first["limits"][1]["source"], "vehicle");
        assert_eq!(first["limits"][0]["source"], "model_default");
        assert_eq!(first["planning_fraction"], 0.9);
        // θ* waits for the slow climber.
        assert_eq!(team.theta_star_s, Some(team.vehicles[0].theta_min.min_s));
    }

    #[test]
    fn costs_keep_five_significant_digits() {
        assert_eq!(significant(19.26912), "19.269");
        assert_eq!(significant(0.0123456), "0.012346");
        assert_eq!(significant(123456.7), "123457");
        assert_eq!(significant(2.5e-7), "2.5000e-7");
        assert_eq!(significant(0.0), "0");
    }
}

/// [`FlightReport::ending`] of the copies written while the flight runs.
pub const IN_PROGRESS: &str = "in progress";

/// `ground fly --report`: what the flight measured, on the vehicles' own timestamps.
#[derive(Debug, Clone, Serialize)]
pub struct FlightReport {
    pub scenario: String,
    /// `completed` (every vehicle arrived), `missed` (the mission ran to its end but some
    /// vehicle never arrived), `lost`, `aborted`; or `in progress` in the copies rewritten
    /// during the flight.
    pub ending: String,
    /// The executor's phase when this was written (`done` once the flight has ended).
    pub phase: String,
    /// Mission time when this was written; null before the mission clock starts. [s]
    pub mission_time_s: Option<f64>,
    /// Why the flight stopped early.
    pub reason: Option<String>,
    /// [s]
    pub theta_star_s: Option<f64>,
    /// Latest minus earliest arrival, arrival offsets subtracted; null unless all arrived. [s]
    pub arrival_spread_s: Option<f64>,
    /// Why `arrival_spread_s` is null: which vehicles did not arrive.
    pub arrival_spread_missing: Option<String>,
    /// The same for the plans themselves: what perfect tracking would show. [s]
    pub planned_arrival_spread_s: Option<f64>,
    /// [m]
    pub arrival_radius_m: f64,
    /// Sim seconds per wall second.
    pub speed: f64,
    /// From the command to the first mission setpoint, planning included (wall). [s]
    pub time_to_first_setpoint_s: Option<f64>,
    /// The whole `ground fly` (wall). [s]
    pub wall_time_s: f64,
    /// The ground process's CPU time over its run, where /proc can tell.
    pub ground_cpu: Option<ProcessCpu>,
    /// Datagrams the kernel dropped at the ground's sockets because their receive buffers
    /// were full (Linux /proc/net/udp); null where the system cannot tell.
    pub ground_socket_drops: Option<u64>,
    /// Every re-coordination in flight: when, why, θ* before and after, each vehicle's ETA.
    pub recoordinations: Vec<RecoordinationRecord>,
    /// Every hold in flight (scenario `events`): which vehicle, from when to when, where.
    pub holds: Vec<HoldSummary>,
    /// The vehicles lost in flight while the others flew on: which, when, why.
    pub lost: Vec<LossSummary>,
    /// The first overload the ground found itself in while the team flew (its setpoint
    /// rate, its event loop's lag, the kernel's drops at its sockets); null if none.
    pub overload: Option<OverloadSummary>,
    pub vehicles: Vec<VehicleFlightSummary>,
    /// The plan as made before the flight (`ground plan --json`'s): per vehicle the limits
    /// it was planned within, where each came from, and what set its θ_min. Null if the
    /// flight ended before planning.
    pub plan: Option<PlanSummary>,
}

/// One hold in flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoldSummary {
    pub vehicle_id: u8,
    /// Mission time it started and ended. [s]
    pub at_s: f64,
    pub end_s: f64,
    /// Where the vehicle was held. [m]
    pub position_m: [f64; 3],
}

/// An overload of the ground in flight (`ground::mission::overload`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OverloadSummary {
    /// `setpoint_rate`, `event_loop_lag` or `kernel_drops`.
    pub measure: &'static str,
    /// The measure when found, in `unit`.
    pub value: f64,
    /// The floor (setpoint rate) or ceiling (lag, drops) it passed, in `unit`.
    pub threshold: f64,
    /// `Hz`, `s` or `datagrams`.
    pub unit: &'static str,
    /// How long it had been past the threshold. [s]
    pub for_s: f64,
    /// Mission time it was found. [s]
    pub at_s: f64,
    /// The vehicle whose setpoints fell behind, for `setpoint_rate`.
    pub vehicle_id: Option<u8>,
    /// `abort` (held and landed everyone) or `warn` (flew on).
    pub action: &'static str,
    /// For people.
    pub description: String,
}

/// A vehicle lost in flight, the others flying on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LossSummary {
    pub vehicle_id: u8,
    /// Mission time it was found lost. [s]
    pub at_s: f64,
    pub reason: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct VehicleFlightSummary {
    pub id: u8,
    /// [s]
    pub theta_s: f64,
    /// Mission time of arrival; null if it never settled at its target. [s]
    pub arrival_time_s: Option<f64>,
    /// When its plan enters the arrival radius for good. [s]
    pub planned_arrival_time_s: f64,
    /// While the plan runs. [m]
    pub tracking_rms_m: Option<f64>,
    /// [m]
    pub tracking_max_m: Option<f64>,
    /// Distance from the target at the last sample. [m]
    pub final_error_m: Option<f64>,
    /// `completed`, `missed`, `aborted`, `failed`, `lost`.
    pub status: String,
    /// Mission time it was lost at, when the others flew on without it. [s]
    pub lost_at_s: Option<f64>,
    /// Down at the end: the flight ended by landing and its latest HEARTBEAT said disarmed.
    pub landed: bool,
    /// Why it did not complete.
    pub reason: Option<String>,
    /// Telemetry samples recorded.
    pub samples: usize,
    /// Mission time of the latest of them. [s]
    pub last_sample_s: Option<f64>,
    /// Delivered rate of every message kind the vehicle sent, by MAVLink name, between its
    /// first and latest arrival. [Hz of mission time]
    pub telemetry_hz: BTreeMap<&'static str, f64>,
    /// Setpoints sent per second while flying (mission start to landing). [Hz]
    pub setpoint_hz: Option<f64>,
    /// From sending a setpoint to receiving the first LOCAL_POSITION_NED computed after it. [s]
    pub setpoint_latency: Option<LatencySummary>,
    /// The vehicle process's CPU time, when the ground started it.
    pub cpu: Option<ProcessCpu>,
    /// The most its CM found it behind its plan while the plan ran. [s]
    pub max_lag_s: Option<f64>,
    /// What its CM estimated in flight, five times a second: mission time, progress time,
    /// lag and ETA. [s]
    pub progress: Vec<ProgressEstimate>,
}

impl FlightReport {
    pub fn of(
        log: &crate::mission::flight_log::FlightLog,
        ending: Option<&crate::mission::flight::Ending>,
        arrival_radius_m: f64,
        speed: f64,
        time_to_first_setpoint_s: Option<f64>,
        wall_time_s: f64,
    ) -> FlightReport {
        let missed: Vec<String> = log
            .vehicles
            .iter()
            .filter_map(|v| match &v.outcome {
                VehicleOutcome::Missed { reason } => Some(format!("vehicle {} {reason}", v.vehicle_id)),
                // Whatever did not decide its outcome, it did not complete.
                VehicleOutcome::InProgress => Some(format!("vehicle {} has no outcome", v.vehicle_id)),
                _ => None,
            })
            .collect();
        let lost: Vec<String> = log
            .vehicles
            .iter()
            .filter_map(|v| match &v.outcome {
                VehicleOutcome::Lost { reason } => Some(format!("vehicle {} lost: {reason}", v.vehicle_id)),
                _ => None,
            })
            .collect();
        use crate::mission::flight::Ending;
        let (ending_label, reason) = match ending {
            None => (IN_PROGRESS, None),
            Some(Ending::Completed) if missed.is_empty() && lost.is_empty() => ("completed", None),
            Some(Ending::Completed) if lost.is_empty() => ("missed", Some(missed.join("; "))),
            Some(Ending::Completed) => ("lost", Some([lost, missed].concat().join("; "))),
            Some(Ending::Aborted { reason, .. }) => ("aborted", Some(reason.clone())),
        };
        let arrival_spread_s = log.arrival_spread_s(arrival_radius_m);
        let not_arrived: Vec<String> = log
            .vehicles
            .iter()
            .filter(|v| !matches!(v.outcome, VehicleOutcome::Lost { .. }))
            .filter(|v| v.arrival_time_s(arrival_radius_m).is_none())
            .map(|v| v.vehicle_id.to_string())
            .collect();
        let arrival_spread_missing = (arrival_spread_s.is_none() && !not_arrived.is_empty()).then(|| {
            let plural = if not_arrived.len() == 1 { "" } else { "s" };
            format!("vehicle{plural} {} never arrived", not_arrived.join(", "))
        });
        FlightReport {
            scenario: log.scenario.clone(),
            ending: ending_label.to_owned(),
            phase: if ending.is_some() { "done" } else { "unknown" }.to_owned(),
            mission_time_s: None,
            reason,
            theta_star_s: log.theta_star_s,
            arrival_spread_s,
            arrival_spread_missing,
            planned_arrival_spread_s: log.planned_arrival_spread_s(arrival_radius_m),
            arrival_radius_m,
            speed,
            time_to_first_setpoint_s,
            wall_time_s,
            ground_cpu: None,
            ground_socket_drops: None,
            recoordinations: Vec::new(),
            holds: Vec::new(),
            lost: Vec::new(),
            overload: None,
            plan: None,
            vehicles: log
                .vehicles
                .iter()
                .map(|vehicle| {
                    let tracking = vehicle.tracking_error_m();
                    VehicleFlightSummary {
                        id: vehicle.vehicle_id,
                        theta_s: vehicle.theta_s,
                        arrival_time_s: vehicle.arrival_time_s(arrival_radius_m),
                        planned_arrival_time_s: vehicle.planned_arrival_time_s(arrival_radius_m),
                        tracking_rms_m: tracking.map(|(rms, _)| rms),
                        tracking_max_m: tracking.map(|(_, max)| max),
                        final_error_m: vehicle.final_error_m(),
                        status: vehicle.outcome.label().to_owned(),
                        lost_at_s: None,
                        landed: vehicle.landed,
                        reason: match &vehicle.outcome {
                            VehicleOutcome::Aborted { reason }
                            | VehicleOutcome::Failed { reason }
                            | VehicleOutcome::Missed { reason }
                            | VehicleOutcome::Lost { reason } => Some(reason.clone()),
                            VehicleOutcome::InProgress | VehicleOutcome::Completed => None,
                        },
                        samples: vehicle.samples.len(),
                        last_sample_s: vehicle.samples.last().map(|s| s.mission_time_s),
                        telemetry_hz: BTreeMap::new(),
                        setpoint_hz: None,
                        setpoint_latency: None,
                        cpu: None,
                        max_lag_s: vehicle
                            .progress
                            .iter()
                            .filter(|e| e.mission_time_s <= vehicle.plan.total_time_s())
                            .map(|e| e.lag_s)
                            .reduce(f64::max),
                        progress: vehicle.progress.clone(),
                    }
                })
                .collect(),
        }
    }

    /// Adds the link measures: each vehicle's delivered telemetry rates, setpoint rate and
    /// latency over the flight (mission time 0 until `flying_until_s`), its process CPU, and
    /// the ground's.
    pub fn with_links(
        mut self,
        links: &[LinkLog],
        flying_until_s: f64,
        ground_cpu: Option<ProcessCpu>,
        ground_socket_drops: Option<u64>,
    ) -> Self {
        self.ground_cpu = ground_cpu;
        self.ground_socket_drops = ground_socket_drops;
        for vehicle in &mut self.vehicles {
            let Some(link) = links.iter().find(|l| l.vehicle_id == vehicle.id) else { continue };
            vehicle.telemetry_hz =
                link.streams.iter().filter_map(|s| s.rate_hz().map(|rate| (s.name, rate))).collect();
            vehicle.setpoint_hz = link.setpoint_rate_hz(0.0, flying_until_s);
            vehicle.setpoint_latency = link.latency();
            vehicle.cpu = link.process_cpu;
        }
        self
    }

    /// When it was written: the executor's phase and the mission time then.
    pub fn at(mut self, phase: &str, mission_time_s: Option<f64>) -> Self {
        self.phase = phase.to_owned();
        self.mission_time_s = mission_time_s;
        self
    }

    /// Writes it as JSON, atomically (a reader, or a ground killed meanwhile, finds the
    /// previous copy or this one whole).
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)? + "\n";
        super::write_atomically(path, text.as_bytes())
    }

    /// Adds the plan made before the flight.
    pub fn with_plan(mut self, plan: Option<PlanSummary>) -> Self {
        self.plan = plan;
        self
    }

    /// Adds the re-coordinations made in flight.
    pub fn with_recoordinations(mut self, recoordinations: Vec<RecoordinationRecord>) -> Self {
        self.recoordinations = recoordinations;
        self
    }

    /// Adds the holds made in flight and the vehicles lost (each lost vehicle's `lost_at_s`).
    pub fn with_holds_and_losses(mut self, holds: Vec<HoldSummary>, lost: Vec<LossSummary>) -> Self {
        for vehicle in &mut self.vehicles {
            vehicle.lost_at_s = lost.iter().find(|loss| loss.vehicle_id == vehicle.id).map(|loss| loss.at_s);
        }
        self.holds = holds;
        self.lost = lost;
        self
    }

    /// Adds the overload found in flight.
    pub fn with_overload(mut self, overload: Option<OverloadSummary>) -> Self {
        self.overload = overload;
        self
    }

    /// Whether the flight did all it set out to: the mission ran to its end and every
    /// vehicle arrived.
    pub fn succeeded(&self) -> bool {
        self.ending == "completed"
    }

    /// A table for people.
    pub fn to_table(&self) -> String {
        let mut out = String::new();
        let opt = |v: Option<f64>, scale: f64, decimals: usize| {
            v.map_or("-".to_owned(), |v| format!("{:.decimals$}", v * scale))
        };
        let _ = writeln!(out, "scenario {}: {}", self.scenario, self.ending);
        if let Some(reason) = &self.reason {
            let _ = writeln!(out, "  reason: {reason}");
        }
        let _ = writeln!(
            out,
            "  {:>7} {:>9} {:>11} {:>10} {:>10} {:>11}  status",
            "vehicle", "θ_i [s]", "arrival [s]", "RMS [cm]", "max [cm]", "final [cm]"
        );
        for v in &self.vehicles {
            let _ = writeln!(
                out,
                "  {:>7} {:>9.3} {:>11} {:>10} {:>10} {:>11}  {}",
                v.id,
                v.theta_s,
                opt(v.arrival_time_s, 1.0, 3),
                opt(v.tracking_rms_m, 100.0, 2),
                opt(v.tracking_max_m, 100.0, 2),
                opt(v.final_error_m, 100.0, 2),
                v.status
            );
        }
        let _ = writeln!(
            out,
            "  θ* {} s, arrival spread {} ms (planned {} ms), first setpoint after {} s, wall time {:.1} s",
            opt(self.theta_star_s, 1.0, 3),
            opt(self.arrival_spread_s, 1000.0, 1),
            opt(self.planned_arrival_spread_s, 1000.0, 1),
            opt(self.time_to_first_setpoint_s, 1.0, 3),
            self.wall_time_s
        );
        for r in &self.recoordinations {
            let _ = writeln!(
                out,
                "  re-coordinated at t = {:.2} s ({}): θ* {:.3} → {:.3} s",
                r.at_s, r.reason, r.theta_star_before_s, r.theta_star_after_s
            );
        }
        for h in &self.holds {
            let _ = writeln!(
                out,
                "  vehicle {} held at ({:.2}, {:.2}, {:.2}) from t = {:.2} s to {:.2} s",
                h.vehicle_id, h.position_m[0], h.position_m[1], h.position_m[2], h.at_s, h.end_s
            );
        }
        for l in &self.lost {
            let _ = writeln!(out, "  vehicle {} lost at t = {:.2} s: {}", l.vehicle_id, l.at_s, l.reason);
        }
        if let Some(missing) = &self.arrival_spread_missing {
            let _ = writeln!(out, "  no arrival spread: {missing}");
        }
        if let Some(o) = &self.overload {
            let _ = writeln!(out, "  overload at t = {:.2} s: {} ({})", o.at_s, o.description, o.action);
        }
        if let Some(line) = self.link_line() {
            let _ = writeln!(out, "  {line}");
        }
        out
    }

    /// Worst and mean of the link measures over the vehicles, in one line; `None` without any.
    fn link_line(&self) -> Option<String> {
        let lowest = |values: Vec<f64>| values.into_iter().reduce(f64::min);
        let mean =
            |values: &[f64]| (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64);
        let position_hz: Vec<f64> =
            self.vehicles.iter().filter_map(|v| v.telemetry_hz.get("LOCAL_POSITION_NED").copied()).collect();
        let setpoint_hz: Vec<f64> = self.vehicles.iter().filter_map(|v| v.setpoint_hz).collect();
        let latency_mean: Vec<f64> =
            self.vehicles.iter().filter_map(|v| v.setpoint_latency.map(|l| l.mean_s)).collect();
        let latency_p95 =
            self.vehicles.iter().filter_map(|v| v.setpoint_latency.map(|l| l.p95_s)).reduce(f64::max);
        let cpu: Vec<f64> = self.vehicles.iter().filter_map(|v| v.cpu.and_then(|c| c.load())).collect();
        if position_hz.is_empty() && setpoint_hz.is_empty() {
            return None;
        }
        let hz = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{:.1}", v * 1000.0));
        let mut line = format!(
            "LOCAL_POSITION_NED {} Hz (lowest {}), setpoints {} Hz (lowest {}), setpoint to telemetry {} ms (worst p95 {})",
            hz(mean(&position_hz)),
            hz(lowest(position_hz.clone())),
            hz(mean(&setpoint_hz)),
            hz(lowest(setpoint_hz.clone())),
            ms(mean(&latency_mean)),
            ms(latency_p95),
        );
        if let Some(cpu) = mean(&cpu) {
            let _ = write!(line, ", vehicle CPU {:.1} % each", cpu * 100.0);
        }
        if let Some(load) = self.ground_cpu.and_then(|c| c.load()) {
            let _ = write!(line, ", ground CPU {:.1} %", load * 100.0);
        }
        if let Some(dropped) = self.ground_socket_drops.filter(|&d| d > 0) {
            let _ = write!(line, ", {dropped} datagrams dropped by the kernel (receive buffer full)");
        }
        Some(line)
    }
}
