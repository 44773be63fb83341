//! Hostile-input harness for scenario files, shared by the cargo-fuzz target
//! (`fuzz/fuzz_targets/scenario_file.rs`) and the test suite (`tests/scenario_fuzz.rs`).
//!
//! [`scenario_bytes`] takes any bytes as the text of a scenario file: it must be refused with
//! an error that names the file, or parsed into a scenario that satisfies what validation
//! promises; a small enough valid scenario is then planned, and a plan that comes back must
//! be finite everywhere. Any violation panics, which is what a fuzzer reports as a crash.

use crate::planning::team::plan_team;
use crate::scenario::{Scenario, ScenarioError};
use rendezvous_common::model::VehicleModel;

/// The source name errors must carry.
pub const SOURCE: &str = "fuzz.json";
/// Planning is tried only up to this many waypoints over all vehicles, so one input stays
/// fast (planning cost grows with segments, and more with inequality constraints).
pub const MAX_PLANNED_WAYPOINTS: usize = 16;
/// Planned trajectories are checked at this many instants each.
pub const PLAN_SAMPLES: usize = 50;

/// What one input did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Not UTF-8: a file the ground would refuse when reading it.
    NotText,
    /// Refused by the parser or validation, with this message.
    Refused(String),
    /// Valid, but too large (or naming a model file) to plan within one input.
    ValidNotPlanned,
    /// Valid and planned.
    Planned,
    /// Valid, and planning refused it with this message (infeasible limits, separation, ...).
    PlanRefused(String),
}

/// Runs one input through parsing, validation and (when small) planning; panics on a
/// violation of the module's promises.
pub fn scenario_bytes(data: &[u8]) -> Verdict {
    let Ok(text) = std::str::from_utf8(data) else { return Verdict::NotText };
    let scenario = match Scenario::from_json(text, SOURCE) {
        Ok(s) => s,
        Err(e) => return Verdict::Refused(check_refusal(&e)),
    };
    check_valid(&scenario);
    let waypoints: usize = scenario.vehicles.iter().map(|v| v.waypoints_m.len()).sum();
    // A model may name a file; reading arbitrary paths is not this harness's business.
    let builtin_models =
        scenario.vehicles.iter().all(|v| VehicleModel::builtin_names().any(|n| n == v.model));
    if waypoints > MAX_PLANNED_WAYPOINTS || !builtin_models {
        return Verdict::ValidNotPlanned;
    }
    match plan_team(&scenario) {
        Ok(team) => {
            if let Some(theta) = team.theta_star_s {
                assert!(theta.is_finite() && theta > 0.0, "θ* = {theta}");
            }
            for plan in &team.vehicles {
                for trajectory in [&plan.initial, &plan.coordinated] {
                    let total = trajectory.total_time_s();
                    assert!(
                        total.is_finite() && total > 0.0,
                        "vehicle {}: total time {total}",
                        plan.vehicle_id
                    );
                    for i in 0..=PLAN_SAMPLES {
                        let t = total * i as f64 / PLAN_SAMPLES as f64;
                        let s = trajectory.eval(t);
                        let numbers = s
                            .position_m
                            .iter()
                            .chain(s.velocity_mps.iter())
                            .chain(s.acceleration_mps2.iter())
                            .chain(std::iter::once(&s.yaw_rad));
                        for v in numbers {
                            assert!(
                                v.is_finite(),
                                "vehicle {}: plan not finite at t = {t} s",
                                plan.vehicle_id
                            );
                        }
                    }
                }
            }
            Verdict::Planned
        }
        Err(e) => {
            let message = e.to_string();
            assert!(!message.trim().is_empty(), "a planning error without a message: {e:?}");
            Verdict::PlanRefused(message)
        }
    }
}

/// A refusal names the file and says something.
fn check_refusal(e: &ScenarioError) -> String {
    let message = e.to_string();
    assert!(message.starts_with(SOURCE), "error does not name the file: {message}");
    assert!(message.len() > SOURCE.len() + 2, "error says nothing: {message}");
    message
}

/// What validation promises of a scenario it let through.
fn check_valid(s: &Scenario) {
    assert!(!s.vehicles.is_empty(), "a valid scenario has vehicles");
    assert!(
        s.setpoint_rate_hz.is_finite() && s.setpoint_rate_hz > 0.0,
        "setpoint rate {}",
        s.setpoint_rate_hz
    );
    assert!(
        s.arrival_radius_m.is_finite() && s.arrival_radius_m > 0.0,
        "arrival radius {}",
        s.arrival_radius_m
    );
    for (i, v) in s.vehicles.iter().enumerate() {
        assert!(v.waypoints_m.len() >= 2, "vehicles[{i}]: {} waypoints", v.waypoints_m.len());
        for w in &v.waypoints_m {
            assert!(w.iter().all(|x| x.is_finite()), "vehicles[{i}]: waypoint {w:?}");
        }
        for pair in v.waypoints_m.windows(2) {
            assert_ne!(pair[0], pair[1], "vehicles[{i}]: repeated waypoint");
        }
        assert!(v.arrival_offset_s.is_finite(), "vehicles[{i}]: arrival offset {}", v.arrival_offset_s);
    }
}
