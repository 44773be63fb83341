//! What a flight recorded: per vehicle, its plan and the states it flew, on the mission
//! clock. The report, the Rerun recording and the figures are all made from this. Beside it,
//! [`LinkLog`]: what each vehicle's link carried (telemetry per stream, setpoints and their
//! latency) and what its process cost, for the report's link measures.

use crate::planning::plan::{FlatState, Trajectory};
use crate::planning::progress::ProgressEstimate;
use crate::planning::team::{TeamPlan, VehiclePlan};
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

/// One flown state, from the vehicle's telemetry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    /// The vehicle's own timestamp minus its mission start. [s]
    pub mission_time_s: f64,
    /// ENU. [m]
    pub position_m: Vector3<f64>,
    /// ENU. [m/s]
    pub velocity_mps: Vector3<f64>,
    /// Body (FLU) to world (ENU), when the vehicle reported one near this sample.
    pub attitude: Option<UnitQuaternion<f64>>,
}

/// How a vehicle's part of the mission ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VehicleOutcome {
    /// Still flying (a log taken mid-flight).
    InProgress,
    /// Flew its plan to the end and arrived: within the arrival radius of its target for
    /// good before landing (and landed, unless the flight was told not to).
    Completed,
    /// Flew its plan to the end but never stayed within the arrival radius of its target.
    Missed { reason: String },
    /// Held and landed because the mission was aborted (another vehicle failed, Ctrl-C).
    Aborted { reason: String },
    /// This vehicle failed: refused a command, fell silent, died.
    Failed { reason: String },
    /// Fell silent or died in flight, and the others flew on without it.
    Lost { reason: String },
}

impl VehicleOutcome {
    /// The report's `status` word.
    pub fn label(&self) -> &'static str {
        match self {
            VehicleOutcome::InProgress => "in-progress",
            VehicleOutcome::Completed => "completed",
            VehicleOutcome::Missed { .. } => "missed",
            VehicleOutcome::Aborted { .. } => "aborted",
            VehicleOutcome::Failed { .. } => "failed",
            VehicleOutcome::Lost { .. } => "lost",
        }
    }
}

/// One vehicle's plan and flight.
#[derive(Debug, Clone)]
pub struct VehicleLog {
    pub vehicle_id: u8,
    /// θ_i: its own mission time before coordination. [s]
    pub theta_s: f64,
    /// It arrives this long after θ*. [s]
    pub arrival_offset_s: f64,
    /// ENU, as planned (the first one where the vehicle really was). [m]
    pub waypoints_m: Vec<Vector3<f64>>,
    /// The plan it flew, on the mission clock (t = 0 at mission start): the coordinated one,
    /// re-coordinated in flight if it was.
    pub plan: Trajectory,
    /// The plan as coordinated before the flight.
    pub coordinated_plan: Trajectory,
    /// In increasing mission time.
    pub samples: Vec<TrackSample>,
    /// Mission time at which the vehicles were told to land: later samples are kept (the
    /// descent) but arrival and final error are measured before it. [s]
    pub measured_until_s: f64,
    pub outcome: VehicleOutcome,
    /// Down at the end: the flight ended by landing and its latest HEARTBEAT said disarmed.
    pub landed: bool,
    /// What its CM estimated in flight (progress, lag, ETA), a few times a second.
    pub progress: Vec<ProgressEstimate>,
}

impl VehicleLog {
    /// A vehicle's coordinated plan with nothing flown yet (no samples, in progress).
    pub fn of_plan(plan: &VehiclePlan) -> VehicleLog {
        VehicleLog {
            vehicle_id: plan.vehicle_id,
            theta_s: plan.report.theta_s,
            arrival_offset_s: plan.report.arrival_offset_s,
            waypoints_m: plan.coordinated.waypoints_m().to_vec(),
            plan: plan.coordinated.clone(),
            coordinated_plan: plan.coordinated.clone(),
            samples: Vec::new(),
            measured_until_s: f64::INFINITY,
            outcome: VehicleOutcome::InProgress,
            landed: false,
            progress: Vec::new(),
        }
    }

    /// The plan at a mission time (held at its end after it finishes).
    pub fn planned(&self, mission_time_s: f64) -> FlatState {
        self.plan.eval(mission_time_s.max(0.0))
    }

    /// The final waypoint: where the vehicle is headed. [m]
    pub fn target_m(&self) -> Vector3<f64> {
        *self.waypoints_m.last().expect("a plan has at least two waypoints")
    }

    /// RMS and largest distance between flown and planned positions while the plan runs
    /// (mission time in [0, plan end]); `None` without samples there. [m]
    pub fn tracking_error_m(&self) -> Option<(f64, f64)> {
        let end_s = self.plan.total_time_s();
        let errors: Vec<f64> = self
            .samples
            .iter()
            .filter(|s| (0.0..=end_s).contains(&s.mission_time_s))
            .map(|s| (s.position_m - self.planned(s.mission_time_s).position_m).norm())
            .collect();
        if errors.is_empty() {
            return None;
        }
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        Some((rms, errors.iter().copied().fold(0.0, f64::max)))
    }

    /// When the vehicle entered `radius_m` of the target for good: the crossing between the
    /// last sample outside and the first of the samples that all stay inside, interpolated
    /// linearly in distance (so the telemetry's sampling phase does not date it; at 50 Hz a
    /// first-sample-inside rule would scatter arrivals by up to 20 ms). `None` if the last
    /// sample is outside (or there is none). [s]
    pub fn arrival_time_s(&self, radius_m: f64) -> Option<f64> {
        let target = self.target_m();
        let measured = self.measured_samples();
        let distance_m = |s: &TrackSample| (s.position_m - target).norm();
        if !measured.last().is_some_and(|s| distance_m(s) <= radius_m) {
            return None;
        }
        let Some(last_outside) = measured.iter().rposition(|s| distance_m(s) > radius_m) else {
            return Some(measured[0].mission_time_s);
        };
        let (outside, inside) = (&measured[last_outside], &measured[last_outside + 1]);
        let (d_out_m, d_in_m) = (distance_m(outside), distance_m(inside));
        // d_out > radius ≥ d_in, so the fraction lies in (0, 1].
        let fraction = (d_out_m - radius_m) / (d_out_m - d_in_m);
        Some(outside.mission_time_s + fraction * (inside.mission_time_s - outside.mission_time_s))
    }

    /// When the plan itself enters the arrival radius for good, sampled every millisecond:
    /// what perfect tracking would measure. [s]
    pub fn planned_arrival_time_s(&self, radius_m: f64) -> f64 {
        entry_time_s(&self.plan, &self.target_m(), radius_m)
    }

    /// [`VehicleLog::planned_arrival_time_s`] of the plan as coordinated before the flight. [s]
    pub fn coordinated_arrival_time_s(&self, radius_m: f64) -> f64 {
        entry_time_s(&self.coordinated_plan, &self.target_m(), radius_m)
    }

    /// Distance from the target at the last measured sample. [m]
    pub fn final_error_m(&self) -> Option<f64> {
        self.measured_samples().last().map(|s| (s.position_m - self.target_m()).norm())
    }

    /// How a vehicle that flew its whole plan ended: [`VehicleOutcome::Completed`] if it
    /// arrived, else [`VehicleOutcome::Missed`] with how far off it was.
    pub fn flown_to_the_end(&self, radius_m: f64) -> VehicleOutcome {
        if self.arrival_time_s(radius_m).is_some() {
            return VehicleOutcome::Completed;
        }
        let reason = match self.final_error_m() {
            Some(error_m) => format!(
                "never stayed within {:.1} cm of its target (last {:.1} cm away)",
                radius_m * 100.0,
                error_m * 100.0
            ),
            None => "no position was heard during the flight".to_owned(),
        };
        VehicleOutcome::Missed { reason }
    }

    /// The samples before landing.
    fn measured_samples(&self) -> &[TrackSample] {
        let end = self.samples.partition_point(|s| s.mission_time_s <= self.measured_until_s);
        &self.samples[..end]
    }
}

/// When `plan` enters `radius_m` of `target_m` for good, sampled every millisecond. [s]
fn entry_time_s(plan: &Trajectory, target_m: &Vector3<f64>, radius_m: f64) -> f64 {
    const STEP_S: f64 = 1e-3;
    let steps = (plan.total_time_s() / STEP_S).ceil() as usize;
    let outside = |k: usize| (plan.eval(k as f64 * STEP_S).position_m - target_m).norm() > radius_m;
    (0..=steps).rev().find(|&k| outside(k)).map_or(0.0, |k| (k + 1) as f64 * STEP_S)
}

impl FlightLog {
    /// The vehicles that were not lost in flight: those whose arrivals the spread compares.
    fn not_lost(&self) -> impl Iterator<Item = &VehicleLog> {
        self.vehicles.iter().filter(|v| !matches!(v.outcome, VehicleOutcome::Lost { .. }))
    }

    /// The spread the plans themselves give, as coordinated before the flight: latest minus
    /// earliest arrival of perfect tracking, offsets subtracted, of the vehicles not lost.
    /// (Plans re-coordinated in flight end earlier or later by their vehicles' lateness, on
    /// purpose: their own spread is not the coordination's.) [s]
    pub fn planned_arrival_spread_s(&self, radius_m: f64) -> Option<f64> {
        let arrivals: Vec<f64> =
            self.not_lost().map(|v| v.coordinated_arrival_time_s(radius_m) - v.arrival_offset_s).collect();
        let latest = arrivals.iter().copied().reduce(f64::max)?;
        let earliest = arrivals.iter().copied().reduce(f64::min)?;
        Some(latest - earliest)
    }

    /// Latest minus earliest arrival, each less its arrival offset; `None` unless every
    /// vehicle arrived (a vehicle lost in flight, the others flying on, is left out). [s]
    pub fn arrival_spread_s(&self, radius_m: f64) -> Option<f64> {
        let arrivals: Option<Vec<f64>> =
            self.not_lost().map(|v| v.arrival_time_s(radius_m).map(|t| t - v.arrival_offset_s)).collect();
        let arrivals = arrivals?;
        if arrivals.is_empty() {
            return None;
        }
        let latest = arrivals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let earliest = arrivals.iter().copied().fold(f64::INFINITY, f64::min);
        Some(latest - earliest)
    }
}

/// A 2 s rest-to-rest move along x from 0 to 1 m, flown as `samples` of (mission time,
/// x), for the tests of the measures here and of the report.
#[cfg(test)]
pub(crate) fn straight_line_log(samples: &[(f64, f64)]) -> VehicleLog {
    use crate::planning::plan::{PlanRequest, plan};
    let request = PlanRequest::new(vec![Vector3::zeros(), Vector3::x()], vec![2.0]);
    VehicleLog {
        vehicle_id: 1,
        theta_s: 2.0,
        arrival_offset_s: 0.0,
        waypoints_m: vec![Vector3::zeros(), Vector3::x()],
        plan: plan(&request).unwrap(),
        coordinated_plan: plan(&request).unwrap(),
        samples: samples
            .iter()
            .map(|&(t, x)| TrackSample {
                mission_time_s: t,
                position_m: Vector3::new(x, 0.0, 0.0),
                velocity_mps: Vector3::zeros(),
                attitude: None,
            })
            .collect(),
        measured_until_s: f64::INFINITY,
        outcome: VehicleOutcome::InProgress,
        landed: false,
        progress: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(samples: &[(f64, f64)]) -> VehicleLog {
        straight_line_log(samples)
    }

    #[test]
    fn a_vehicle_that_never_stays_at_its_target_missed_it() {
        assert_eq!(log(&[(1.0, 0.5), (2.0, 0.97)]).flown_to_the_end(0.05), VehicleOutcome::Completed);
        // Its last sample 34 cm short of x = 1 m.
        let VehicleOutcome::Missed { reason } = log(&[(1.0, 0.5), (2.0, 0.66)]).flown_to_the_end(0.05) else {
            panic!("arrived")
        };
        assert_eq!(reason, "never stayed within 5.0 cm of its target (last 34.0 cm away)");
        let VehicleOutcome::Missed { reason } = log(&[]).flown_to_the_end(0.05) else { panic!("arrived") };
        assert_eq!(reason, "no position was heard during the flight");
    }

    #[test]
    fn tracking_error_compares_with_the_plan_at_the_same_time() {
        // At the start and the end the plan is at 0 and 1 m exactly (rest to rest).
        let (rms, max) = log(&[(0.0, 0.03), (2.0, 1.0), (3.0, 5.0)]).tracking_error_m().unwrap();
        // (0.03² + 0²)/2 under the root; the sample after the plan ends is not counted.
        assert!((rms - (0.03f64.powi(2) / 2.0).sqrt()).abs() < 1e-12 && (max - 0.03).abs() < 1e-12);
        assert!(log(&[]).tracking_error_m().is_none());
    }

    #[test]
    fn arrival_is_the_start_of_the_last_stay_inside_the_radius() {
        let flight = log(&[(1.0, 0.9), (1.5, 0.97), (1.6, 0.9), (1.8, 0.96), (2.0, 1.0), (2.5, 1.01)]);
        // The straight line from x = 0.90 m at 1.6 s to 0.96 m at 1.8 s reaches 0.95 m at
        // 1.6 s + (0.05 / 0.06) · 0.2 s.
        let crossing_s = 1.6 + (0.95 - 0.90) / (0.96 - 0.90) * 0.2;
        assert!((flight.arrival_time_s(0.05).unwrap() - crossing_s).abs() < 1e-12);
        assert!((flight.final_error_m().unwrap() - 0.01).abs() < 1e-12);
        // Ending outside the radius is no arrival.
        assert_eq!(log(&[(1.0, 1.0), (2.0, 0.5)]).arrival_time_s(0.05), None);
        // ... unless that was after the landing began.
        let mut landed = log(&[(1.0, 1.0), (2.0, 1.0), (3.0, 0.5)]);
        landed.measured_until_s = 2.5;
        assert_eq!(landed.arrival_time_s(0.05), Some(1.0));
        assert!(landed.final_error_m().unwrap() < 1e-12);
    }

    #[test]
    fn the_planned_arrival_is_where_the_plan_enters_the_radius() {
        // The 2 s rest-to-rest move is symmetric about t = 1 s, so it is within 5 cm of its
        // end exactly as long after 1 s as it is within 5 cm of its start before 1 s.
        let flight = log(&[]);
        let planned = flight.planned_arrival_time_s(0.05);
        let leaves_start =
            (0..=2000).map(|k| k as f64 * 1e-3).find(|&t| flight.plan.eval(t).position_m.x > 0.05).unwrap();
        assert!((planned - (2.0 - leaves_start)).abs() <= 2e-3, "{planned} vs {leaves_start}");
    }

    #[test]
    fn spread_subtracts_arrival_offsets() {
        let first = log(&[(1.0, 0.5), (2.0, 1.0)]);
        let mut second = log(&[(1.0, 0.5), (4.5, 1.0)]);
        second.arrival_offset_s = 2.0;
        let flight =
            FlightLog { scenario: "t".into(), theta_star_s: Some(2.0), vehicles: vec![first, second] };
        // Each crosses x = 0.95 m nine tenths of the way from its 0.5 m sample to its 1 m one.
        let (first_s, second_s) = (1.0 + 0.9 * 1.0, 1.0 + 0.9 * 3.5 - 2.0);
        assert!((flight.arrival_spread_s(0.05).unwrap() - (second_s - first_s)).abs() < 1e-12);
    }
}

/// A whole flight.
#[derive(Debug, Clone)]
pub struct FlightLog {
    pub scenario: String,
    /// θ*, absent without coordination. [s]
    pub theta_star_s: Option<f64>,
    pub vehicles: Vec<VehicleLog>,
}

impl FlightLog {
    /// A planned team with nothing flown yet: what `ground plan --plots` draws, and what a
    /// flight fills in.
    pub fn of_team(scenario: &str, team: &TeamPlan) -> FlightLog {
        FlightLog {
            scenario: scenario.to_owned(),
            theta_star_s: team.theta_star_s,
            vehicles: team.vehicles.iter().map(VehicleLog::of_plan).collect(),
        }
    }
}

/// How one telemetry stream of one vehicle reached the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamTally {
    pub message_id: u32,
    /// The MAVLink message name, e.g. `LOCAL_POSITION_NED`.
    pub name: &'static str,
    pub count: u64,
    /// When the first and the latest arrived, on the ground's mission clock. [s]
    pub first_s: f64,
    pub last_s: f64,
}

impl StreamTally {
    /// The first message of a stream, arrived at `at_s`.
    pub fn first(message_id: u32, name: &'static str, at_s: f64) -> Self {
        StreamTally { message_id, name, count: 1, first_s: at_s, last_s: at_s }
    }

    /// Another message, arrived at `at_s`.
    pub fn count_at(&mut self, at_s: f64) {
        self.count += 1;
        self.last_s = self.last_s.max(at_s);
    }

    /// Messages per second of mission time between the first and the latest (losses in
    /// between lower it); `None` before two arrived a moment apart. [Hz]
    pub fn rate_hz(&self) -> Option<f64> {
        let span_s = self.last_s - self.first_s;
        (self.count >= 2 && span_s > 0.0).then(|| (self.count - 1) as f64 / span_s)
    }
}

/// CPU time a process used (user + system) over the time it ran.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProcessCpu {
    /// [s]
    pub cpu_s: f64,
    /// Wall time it was measured over. [s]
    pub wall_s: f64,
}

impl ProcessCpu {
    /// CPU time per wall time: 1 is one core busy.
    pub fn load(&self) -> Option<f64> {
        (self.wall_s > 0.0).then(|| self.cpu_s / self.wall_s)
    }
}

/// Latencies summarised. [s]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencySummary {
    pub count: usize,
    pub mean_s: f64,
    pub p50_s: f64,
    pub p95_s: f64,
    pub max_s: f64,
}

impl LatencySummary {
    /// `None` without latencies; NaNs are left out.
    pub fn of(latencies_s: &[f64]) -> Option<LatencySummary> {
        let mut sorted: Vec<f64> = latencies_s.iter().copied().filter(|l| !l.is_nan()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        // Nearest rank: the smallest value with at least q of them at or below it.
        let quantile =
            |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1];
        Some(LatencySummary {
            count: sorted.len(),
            mean_s: sorted.iter().sum::<f64>() / sorted.len() as f64,
            p50_s: quantile(0.5),
            p95_s: quantile(0.95),
            max_s: sorted[sorted.len() - 1],
        })
    }
}

/// What one vehicle's link carried during a flight, and what its process cost; times on
/// the mission clock (0 at the common start; the ground's clock, not the vehicle's).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkLog {
    pub vehicle_id: u8,
    /// Every message kind the vehicle sent us, in the order first heard.
    pub streams: Vec<StreamTally>,
    /// When each setpoint was sent, in increasing order. [s]
    pub setpoints_sent_s: Vec<f64>,
    /// Setpoint-to-telemetry latency, one per setpoint answered: from sending the setpoint
    /// to receiving the first LOCAL_POSITION_NED the vehicle computed after it was sent
    /// (vehicle timestamps mapped to the ground clock by the least ground-minus-vehicle
    /// offset seen, so within about 1 ms, the timestamps' resolution). [s]
    pub setpoint_latencies_s: Vec<f64>,
    /// The vehicle process, when the ground started it (and can read /proc).
    pub process_cpu: Option<ProcessCpu>,
}

impl LinkLog {
    /// Counts one message of `message_id` arrived at `at_s`.
    pub fn count_message(&mut self, message_id: u32, name: &'static str, at_s: f64) {
        match self.streams.iter_mut().find(|s| s.message_id == message_id) {
            Some(tally) => tally.count_at(at_s),
            None => self.streams.push(StreamTally::first(message_id, name, at_s)),
        }
    }

    /// Setpoints sent per second of mission time in [from_s, until_s); `None` for an empty
    /// window. [Hz]
    pub fn setpoint_rate_hz(&self, from_s: f64, until_s: f64) -> Option<f64> {
        // NaN bounds make no window either.
        if until_s.partial_cmp(&from_s) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let begin = self.setpoints_sent_s.partition_point(|t| *t < from_s);
        let end = self.setpoints_sent_s.partition_point(|t| *t < until_s);
        Some((end - begin) as f64 / (until_s - from_s))
    }

    pub fn latency(&self) -> Option<LatencySummary> {
        LatencySummary::of(&self.setpoint_latencies_s)
    }
}

#[cfg(test)]
mod link_tests {
    use super::*;

    #[test]
    fn stream_rates_count_the_intervals_between_the_first_and_the_latest() {
        let mut log = LinkLog::default();
        for k in 0..=50 {
            log.count_message(32, "LOCAL_POSITION_NED", 1.0 + k as f64 * 0.02);
        }
        log.count_message(0, "HEARTBEAT", 1.0);
        assert_eq!(log.streams.len(), 2);
        assert!((log.streams[0].rate_hz().unwrap() - 50.0).abs() < 1e-9);
        assert_eq!(log.streams[1].rate_hz(), None, "one message is no rate");
        // A lost message in the middle shows as a lower rate.
        let mut lossy = StreamTally::first(32, "LOCAL_POSITION_NED", 0.0);
        for k in (1..=10).filter(|k| *k != 5) {
            lossy.count_at(k as f64 * 0.1);
        }
        assert!((lossy.rate_hz().unwrap() - 9.0).abs() < 1e-9);
    }

    #[test]
    fn setpoint_rate_counts_the_window_only() {
        let log = LinkLog {
            setpoints_sent_s: (0..100).map(|k| -1.0 + k as f64 * 0.02).collect(),
            ..LinkLog::default()
        };
        // 50 of them in [0, 1): k = 50..100.
        assert!((log.setpoint_rate_hz(0.0, 1.0).unwrap() - 50.0).abs() < 1e-9);
        assert_eq!(log.setpoint_rate_hz(1.0, 1.0), None);
    }

    #[test]
    fn latency_summary_takes_nearest_rank_quantiles() {
        let latencies: Vec<f64> = (1..=100).map(|k| k as f64 * 1e-3).collect();
        let summary = LatencySummary::of(&latencies).unwrap();
        assert_eq!(summary.count, 100);
        assert!((summary.mean_s - 0.0505).abs() < 1e-12);
        assert_eq!((summary.p50_s, summary.p95_s, summary.max_s), (0.05, 0.095, 0.1));
        assert_eq!(LatencySummary::of(&[]), None);
        assert_eq!(LatencySummary::of(&[f64::NAN]), None);
        assert_eq!(ProcessCpu { cpu_s: 0.5, wall_s: 2.0 }.load(), Some(0.25));
    }
}
