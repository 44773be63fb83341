//! What a flight recorded: per vehicle, its plan and the states it flew, on the mission
//! clock. The report, the Rerun recording and the figures are all made from this.

use crate::plan::{FlatState, Trajectory};
use nalgebra::{UnitQuaternion, Vector3};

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
    /// Flew its plan to the end (and landed, unless the flight was told not to).
    Completed,
    /// Held and landed because the mission was aborted (another vehicle failed, Ctrl-C).
    Aborted { reason: String },
    /// This vehicle failed: refused a command, fell silent, died.
    Failed { reason: String },
}

impl VehicleOutcome {
    /// The report's `status` word.
    pub fn label(&self) -> &'static str {
        match self {
            VehicleOutcome::InProgress => "in-progress",
            VehicleOutcome::Completed => "completed",
            VehicleOutcome::Aborted { .. } => "aborted",
            VehicleOutcome::Failed { .. } => "failed",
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
    /// The coordinated plan it flew, on the mission clock (t = 0 at mission start).
    pub plan: Trajectory,
    /// In increasing mission time.
    pub samples: Vec<TrackSample>,
    /// Mission time at which the vehicles were told to land: later samples are kept (the
    /// descent) but arrival and final error are measured before it. [s]
    pub measured_until_s: f64,
    pub outcome: VehicleOutcome,
}

impl VehicleLog {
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

    /// The first mission time within `radius_m` of the target after which every sample
    /// stays within it; `None` if the last sample is outside (or there is none). [s]
    pub fn arrival_time_s(&self, radius_m: f64) -> Option<f64> {
        let target = self.target_m();
        let measured = self.measured_samples();
        let inside = |s: &TrackSample| (s.position_m - target).norm() <= radius_m;
        if !measured.last().is_some_and(inside) {
            return None;
        }
        let first_of_last_run = measured.iter().rposition(|s| !inside(s)).map_or(0, |k| k + 1);
        Some(measured[first_of_last_run].mission_time_s)
    }

    /// When the plan itself enters the arrival radius for good, sampled every millisecond:
    /// what perfect tracking would measure. [s]
    pub fn planned_arrival_time_s(&self, radius_m: f64) -> f64 {
        const STEP_S: f64 = 1e-3;
        let target = self.target_m();
        let steps = (self.plan.total_time_s() / STEP_S).ceil() as usize;
        let outside = |k: usize| (self.plan.eval(k as f64 * STEP_S).position_m - target).norm() > radius_m;
        (0..=steps).rev().find(|&k| outside(k)).map_or(0.0, |k| (k + 1) as f64 * STEP_S)
    }

    /// Distance from the target at the last measured sample. [m]
    pub fn final_error_m(&self) -> Option<f64> {
        self.measured_samples().last().map(|s| (s.position_m - self.target_m()).norm())
    }

    /// The samples before landing.
    fn measured_samples(&self) -> &[TrackSample] {
        let end = self.samples.partition_point(|s| s.mission_time_s <= self.measured_until_s);
        &self.samples[..end]
    }
}

impl FlightLog {
    /// The spread the plans themselves give: latest minus earliest planned arrival, offsets
    /// subtracted. [s]
    pub fn planned_arrival_spread_s(&self, radius_m: f64) -> Option<f64> {
        let arrivals: Vec<f64> =
            self.vehicles.iter().map(|v| v.planned_arrival_time_s(radius_m) - v.arrival_offset_s).collect();
        let latest = arrivals.iter().copied().reduce(f64::max)?;
        let earliest = arrivals.iter().copied().reduce(f64::min)?;
        Some(latest - earliest)
    }

    /// Latest minus earliest arrival, each less its arrival offset; `None` unless every
    /// vehicle arrived. [s]
    pub fn arrival_spread_s(&self, radius_m: f64) -> Option<f64> {
        let arrivals: Option<Vec<f64>> = self
            .vehicles
            .iter()
            .map(|v| v.arrival_time_s(radius_m).map(|t| t - v.arrival_offset_s))
            .collect();
        let arrivals = arrivals?;
        if arrivals.is_empty() {
            return None;
        }
        let latest = arrivals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let earliest = arrivals.iter().copied().fold(f64::INFINITY, f64::min);
        Some(latest - earliest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{PlanRequest, plan};

    /// A 2 s rest-to-rest move along x from 0 to 1 m.
    fn log(samples: &[(f64, f64)]) -> VehicleLog {
        let request = PlanRequest::new(vec![Vector3::zeros(), Vector3::x()], vec![2.0]);
        VehicleLog {
            vehicle_id: 1,
            theta_s: 2.0,
            arrival_offset_s: 0.0,
            waypoints_m: vec![Vector3::zeros(), Vector3::x()],
            plan: plan(&request).unwrap(),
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
        }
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
        assert_eq!(flight.arrival_time_s(0.05), Some(1.8));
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
        assert!((flight.arrival_spread_s(0.05).unwrap() - 0.5).abs() < 1e-12);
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
