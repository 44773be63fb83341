//! A flown report compared with its plan: per vehicle the arrival `ground fly` measured
//! against the arrival its plan gives (the plan as last coordinated: re-coordinated in
//! flight, or moved by a hold, if it was), and the team's arrival spread against the spread
//! of those plans.
//!
//! The tolerances are what the end-to-end tests promise of a flight: arrival is measured by
//! interpolating between 50 Hz telemetry samples (20 ms apart), and at the last metres'
//! speed a centimetre of tracking error is several milliseconds of arrival.

use crate::scratch::number;
use serde_json::Value;
use std::fmt;

/// Flown arrival against the plan's, per vehicle. [s]
pub const ARRIVAL_TOLERANCE_S: f64 = 0.025;
/// Flown arrival spread against the plans' spread. [s]
pub const SPREAD_TOLERANCE_S: f64 = 0.030;
/// How far beyond the plans' spread the arrivals of a swarm (many processes at real time,
/// the ground sampling all of them) may spread. [s]
pub const SPREAD_AT_MOST_PLANNED_PLUS_S: f64 = 0.020;

/// One vehicle of a report, flown against planned.
#[derive(Debug, Clone)]
pub struct VehicleVersusPlan {
    pub id: u64,
    /// When it entered the arrival radius for good, measured. [s]
    pub arrival_s: f64,
    /// When its last plan enters the arrival radius for good. [s]
    pub planned_arrival_s: f64,
    /// It arrives this long after θ*, by design. [s]
    pub arrival_offset_s: f64,
    /// RMS distance from its plan while the plan ran. [m]
    pub tracking_rms_m: f64,
}

impl VehicleVersusPlan {
    /// Flown minus planned arrival: positive if it arrived late. [s]
    pub fn arrival_error_s(&self) -> f64 {
        self.arrival_s - self.planned_arrival_s
    }
}

/// A report's vehicles that were not lost, flown against planned.
#[derive(Debug, Clone)]
pub struct FlightVersusPlan {
    pub vehicles: Vec<VehicleVersusPlan>,
    /// The report's `arrival_spread_s`. [s]
    pub spread_s: f64,
    /// Latest minus earliest planned arrival of the last plans, offsets subtracted: the
    /// report's `planned_arrival_spread_s` when nothing re-planned in flight. [s]
    pub planned_spread_s: f64,
}

impl FlightVersusPlan {
    /// The comparison of a `ground fly --report` report; a panic naming what is missing if a
    /// vehicle that was not lost has no arrival.
    pub fn of(report: &Value) -> Self {
        let plan = report["plan"]["vehicles"].as_array().unwrap_or_else(|| panic!("no plan in {report}"));
        let offset_s = |id: &Value| {
            let vehicle =
                plan.iter().find(|v| &v["id"] == id).unwrap_or_else(|| panic!("vehicle {id} not planned"));
            number(&vehicle["arrival_offset_s"])
        };
        let vehicles: Vec<VehicleVersusPlan> = report["vehicles"]
            .as_array()
            .unwrap_or_else(|| panic!("no vehicles in {report}"))
            .iter()
            .filter(|v| v["status"] != "lost")
            .map(|v| VehicleVersusPlan {
                id: v["id"].as_u64().unwrap_or_else(|| panic!("no id in {v}")),
                arrival_s: v["arrival_time_s"].as_f64().unwrap_or_else(|| panic!("never arrived: {v}")),
                planned_arrival_s: number(&v["planned_arrival_time_s"]),
                arrival_offset_s: offset_s(&v["id"]),
                tracking_rms_m: number(&v["tracking_rms_m"]),
            })
            .collect();
        assert!(!vehicles.is_empty(), "no vehicle to compare in {report}");
        let planned: Vec<f64> = vehicles.iter().map(|v| v.planned_arrival_s - v.arrival_offset_s).collect();
        let planned_spread_s = planned.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - planned.iter().copied().fold(f64::INFINITY, f64::min);
        let nothing_replanned = report["recoordinations"].as_array().is_some_and(|r| r.is_empty())
            && report["holds"].as_array().is_some_and(|h| h.is_empty());
        if nothing_replanned {
            // Two measures of one thing: the ground's spread of its plans as coordinated
            // before the flight, and the spread of the planned arrivals it reports.
            let reported = number(&report["planned_arrival_spread_s"]);
            assert!(
                (reported - planned_spread_s).abs() <= 1e-9,
                "planned spread {reported} s reported, {planned_spread_s} s from the planned arrivals"
            );
        }
        FlightVersusPlan { vehicles, spread_s: number(&report["arrival_spread_s"]), planned_spread_s }
    }

    /// The largest |flown − planned arrival|. [s]
    pub fn worst_arrival_error_s(&self) -> f64 {
        self.vehicles.iter().map(|v| v.arrival_error_s().abs()).fold(0.0, f64::max)
    }

    /// Flown minus planned spread. [s]
    pub fn spread_error_s(&self) -> f64 {
        self.spread_s - self.planned_spread_s
    }

    /// The largest tracking RMS of the team. [m]
    pub fn worst_tracking_rms_m(&self) -> f64 {
        self.vehicles.iter().map(|v| v.tracking_rms_m).fold(0.0, f64::max)
    }

    /// Every vehicle arrived within `tolerance_s` of its plan.
    pub fn assert_arrivals_within(&self, tolerance_s: f64) {
        for v in &self.vehicles {
            assert!(
                v.arrival_error_s().abs() <= tolerance_s,
                "vehicle {} arrived {:+.1} ms off its plan (tolerance {:.0} ms): {self}",
                v.id,
                v.arrival_error_s() * 1e3,
                tolerance_s * 1e3
            );
        }
    }

    /// The arrivals spread within `tolerance_s` of the plans' spread, either way.
    pub fn assert_spread_within(&self, tolerance_s: f64) {
        assert!(
            self.spread_error_s().abs() <= tolerance_s,
            "arrival spread {:+.1} ms off the planned (tolerance {:.0} ms): {self}",
            self.spread_error_s() * 1e3,
            tolerance_s * 1e3
        );
    }

    /// The arrivals spread no more than `margin_s` beyond the plans' spread.
    pub fn assert_spread_at_most_planned_plus(&self, margin_s: f64) {
        assert!(
            self.spread_error_s() <= margin_s,
            "arrival spread {:+.1} ms beyond the planned (at most {:.0} ms): {self}",
            self.spread_error_s() * 1e3,
            margin_s * 1e3
        );
    }

    /// Every vehicle tracked its plan with an RMS of at most `max_rms_m`.
    pub fn assert_tracking_rms_at_most(&self, max_rms_m: f64) {
        for v in &self.vehicles {
            assert!(
                v.tracking_rms_m <= max_rms_m,
                "vehicle {} tracked with RMS {:.2} cm (at most {:.2} cm): {self}",
                v.id,
                v.tracking_rms_m * 100.0,
                max_rms_m * 100.0
            );
        }
    }
}

impl fmt::Display for FlightVersusPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "spread {:.1} ms (planned {:.1} ms, {:+.1} ms), worst arrival {:.1} ms off, worst RMS {:.2} cm;",
            self.spread_s * 1e3,
            self.planned_spread_s * 1e3,
            self.spread_error_s() * 1e3,
            self.worst_arrival_error_s() * 1e3,
            self.worst_tracking_rms_m() * 100.0
        )?;
        for v in &self.vehicles {
            write!(
                f,
                " vehicle {}: arrival {:.3} s ({:+.1} ms), RMS {:.2} cm;",
                v.id,
                v.arrival_s,
                v.arrival_error_s() * 1e3,
                v.tracking_rms_m * 100.0
            )?;
        }
        Ok(())
    }
}

/// The checks of a flight nothing perturbed on purpose (or one re-coordinated after a
/// perturbation, against its last plans): every vehicle within [`ARRIVAL_TOLERANCE_S`] of
/// its plan, the spread within [`SPREAD_TOLERANCE_S`] of the plans'. Prints the comparison,
/// labelled `name`, for the record of measured values, and returns it.
pub fn assert_flown_as_planned(name: &str, report: &Value) -> FlightVersusPlan {
    let comparison = FlightVersusPlan::of(report);
    eprintln!("versus plan, {name}: {comparison}");
    comparison.assert_arrivals_within(ARRIVAL_TOLERANCE_S);
    comparison.assert_spread_within(SPREAD_TOLERANCE_S);
    comparison
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A report of two vehicles, as `ground fly` writes it, with only the fields compared.
    fn report(arrivals_s: [f64; 2], planned_s: [f64; 2], offsets_s: [f64; 2]) -> Value {
        let spread = |t: [f64; 2]| ((t[0] - offsets_s[0]) - (t[1] - offsets_s[1])).abs();
        json!({
            "arrival_spread_s": spread(arrivals_s),
            "planned_arrival_spread_s": spread(planned_s),
            "recoordinations": [],
            "holds": [],
            "plan": {"vehicles": [
                {"id": 1, "arrival_offset_s": offsets_s[0]},
                {"id": 2, "arrival_offset_s": offsets_s[1]},
            ]},
            "vehicles": [
                {"id": 1, "status": "completed", "arrival_time_s": arrivals_s[0],
                 "planned_arrival_time_s": planned_s[0], "tracking_rms_m": 0.004},
                {"id": 2, "status": "completed", "arrival_time_s": arrivals_s[1],
                 "planned_arrival_time_s": planned_s[1], "tracking_rms_m": 0.006},
            ],
        })
    }

    #[test]
    fn errors_are_flown_minus_planned_with_offsets_taken_out_of_the_spread() {
        // Vehicle 2 is planned 0.5 s after θ*; flown 10 ms early and 20 ms late.
        let c = FlightVersusPlan::of(&report([9.29, 9.82], [9.3, 9.8], [0.0, 0.5]));
        assert!((c.vehicles[0].arrival_error_s() + 0.010).abs() < 1e-12);
        assert!((c.vehicles[1].arrival_error_s() - 0.020).abs() < 1e-12);
        assert!((c.worst_arrival_error_s() - 0.020).abs() < 1e-12);
        // Planned 0 apart (offsets out), flown 30 ms apart.
        assert!(c.planned_spread_s.abs() < 1e-12);
        assert!((c.spread_error_s() - 0.030).abs() < 1e-12);
        assert!((c.worst_tracking_rms_m() - 0.006).abs() < 1e-12);
        c.assert_arrivals_within(0.020);
        c.assert_spread_within(0.031);
    }

    #[test]
    #[should_panic(expected = "vehicle 2 arrived +26.0 ms off its plan")]
    fn a_vehicle_26_ms_late_fails() {
        assert_flown_as_planned("late", &report([9.3, 9.326], [9.3, 9.3], [0.0, 0.0]));
    }

    #[test]
    #[should_panic(expected = "never arrived")]
    fn a_vehicle_that_never_arrived_fails() {
        let mut r = report([9.3, 9.3], [9.3, 9.3], [0.0, 0.0]);
        r["vehicles"][1]["arrival_time_s"] = Value::Null;
        FlightVersusPlan::of(&r);
    }

    #[test]
    fn a_lost_vehicle_is_left_out() {
        let mut r = report([9.3, 9.3], [9.3, 9.3], [0.0, 0.0]);
        r["vehicles"][1]["status"] = json!("lost");
        r["vehicles"][1]["arrival_time_s"] = Value::Null;
        assert_eq!(FlightVersusPlan::of(&r).vehicles.len(), 1);
    }
}
