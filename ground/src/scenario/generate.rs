//! Seeded scenario generators, for teams larger than anyone writes by hand.
//!
//! [`ring_json`] (the text of a scenario file) and [`ring`] (the parsed scenario) place N
//! vehicles on the ground on a ring (radius R, seeded jitter in angle) and send each to its
//! own target on a smaller ring at the flight altitude, through one or two climbing
//! waypoints. By default every vehicle flies the same seeded climb profile, so the paths are
//! rotations of one another: their plans are equally long and enter any arrival radius at
//! the same moment, and what a flight's arrival spread shows is the system, not the
//! geometry. [`RingSettings::varied_paths`] also jitters each start's radius and draws each
//! vehicle's profile on its own (the plans then end together at θ* but come within a few
//! centimetres of their targets at different times). Every waypoint of vehicle i lies in the vertical half-plane
//! at its angle φ_i, and so does its whole minimum-snap path (the planner is linear in the
//! waypoints per axis, so x(t) = cos φ_i ρ(t) and y(t) = sin φ_i ρ(t)). Two points in
//! half-planes Δ apart, at radii ρ_a and ρ_b, are at least max(ρ_a, ρ_b) sin(min(Δ, π/2))
//! apart, so the inner ring is made large enough that neighbours never come closer than
//! [`RING_MIN_SEPARATION_M`], and the paths cannot cross.
//!
//! The generator is pure and deterministic: the same settings give the same scenario, byte
//! for byte ([`ring_json`]).

use crate::scenario::{Scenario, ScenarioError};
use rendezvous_common::px4::{MAX_VEHICLES, VEHICLE_SYSTEM_IDS};
use std::f64::consts::PI;

/// `min_separation_m` of generated ring scenarios. [m]
pub const RING_MIN_SEPARATION_M: f64 = 0.3;

/// Preset speed of the uniform time allocation. [m/s]
pub const RING_V_PRE_MPS: f64 = 0.5;

/// Distance between neighbouring targets at the smallest angular gap. [m]
const TARGET_SPACING_M: f64 = 0.6;
/// Distance between neighbouring starts at the smallest angular gap. [m]
const START_SPACING_M: f64 = 1.0;
/// Smallest inner (target) ring. [m]
const MIN_INNER_RADIUS_M: f64 = 1.0;
/// Shortest radial distance from a start to its target. [m]
const MIN_RADIAL_TRAVEL_M: f64 = 2.0;
/// Each vehicle's angle is moved by up to this fraction of the nominal angular gap 2π/N.
const ANGLE_JITTER_FRACTION: f64 = 0.15;
/// Each start's radius is moved by up to this much. [m]
const START_RADIUS_JITTER_M: f64 = 0.25;
/// Waypoints are rounded to 1/this of a metre (0.1 mm), so that files read well. [1/m]
const COORDINATE_STEPS_PER_M: f64 = 1e4;

/// What [`ring`] builds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingSettings {
    /// N, the number of vehicles.
    pub vehicles: usize,
    /// Seeds every random choice.
    pub seed: u64,
    /// Radius of the ring of starts; the smallest that keeps the starts apart when `None`. [m]
    pub radius_m: Option<f64>,
    /// Altitude of the targets, above the starts on the ground (z = 0). [m]
    pub altitude_m: f64,
    /// Each vehicle its own start radius and climb profile, instead of one for all.
    pub varied_paths: bool,
}

impl RingSettings {
    /// Default altitude of the targets. [m]
    pub const DEFAULT_ALTITUDE_M: f64 = 2.0;

    /// N vehicles at the default radius and altitude.
    pub fn new(vehicles: usize, seed: u64) -> RingSettings {
        RingSettings {
            vehicles,
            seed,
            radius_m: None,
            altitude_m: Self::DEFAULT_ALTITUDE_M,
            varied_paths: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("vehicles: {0} given, at least 1 is needed")]
    NoVehicles(usize),
    #[error(
        "vehicles: {given} given, a scenario holds at most {MAX_VEHICLES}: the vehicles take system ids {VEHICLE_SYSTEM_IDS:?} (PX4's MAV_SYS_ID range)"
    )]
    TooManyVehicles { given: usize },
    #[error("altitude_m: {0} must be a positive number of metres")]
    BadAltitude(f64),
    #[error(
        "radius_m: {given} m is too small for {vehicles} vehicles: starts at least {START_SPACING_M} m apart and {MIN_RADIAL_TRAVEL_M} m outside the {inner_m:.3} m ring of targets need at least {needed_m:.3} m"
    )]
    RadiusTooSmall { given: f64, vehicles: usize, inner_m: f64, needed_m: f64 },
    #[error("the generated scenario is invalid: {0}")]
    Invalid(#[from] ScenarioError),
}

/// The geometry of a ring scenario, for any number of vehicles (also beyond what a scenario
/// file holds).
#[derive(Debug, Clone, PartialEq)]
pub struct RingGeometry {
    /// Radius of the ring of targets. [m]
    pub inner_radius_m: f64,
    /// Nominal radius of the ring of starts. [m]
    pub outer_radius_m: f64,
    /// Each vehicle's waypoints, ENU, start first. [m]
    pub waypoints_m: Vec<Vec<[f64; 3]>>,
}

/// Smallest angle between neighbours after jitter, as a fraction of 2π/N.
const MIN_GAP_FRACTION: f64 = 1.0 - 2.0 * ANGLE_JITTER_FRACTION;

/// Radius at which two points at the smallest angular gap are `spacing_m` apart. [m]
fn radius_for_spacing_m(vehicles: usize, spacing_m: f64) -> f64 {
    if vehicles < 2 {
        return 0.0;
    }
    let min_gap_rad = MIN_GAP_FRACTION * 2.0 * PI / vehicles as f64;
    spacing_m / (2.0 * (0.5 * min_gap_rad).sin())
}

/// The waypoints of N vehicles converging from a ring onto a smaller ring of targets.
pub fn ring_geometry(settings: &RingSettings) -> Result<RingGeometry, GenerateError> {
    let n = settings.vehicles;
    if n == 0 {
        return Err(GenerateError::NoVehicles(n));
    }
    let altitude_m = settings.altitude_m;
    if !(altitude_m.is_finite() && altitude_m > 0.0) {
        return Err(GenerateError::BadAltitude(altitude_m));
    }
    let inner_m = radius_for_spacing_m(n, TARGET_SPACING_M).max(MIN_INNER_RADIUS_M);
    // Starts jitter inwards by up to START_RADIUS_JITTER_M, so the spacing holds at R − jitter.
    let needed_m = (radius_for_spacing_m(n, START_SPACING_M) + START_RADIUS_JITTER_M)
        .max(inner_m + MIN_RADIAL_TRAVEL_M + START_RADIUS_JITTER_M);
    let outer_m = match settings.radius_m {
        None => needed_m,
        Some(given) if given.is_finite() && given >= needed_m => given,
        Some(given) => return Err(GenerateError::RadiusTooSmall { given, vehicles: n, inner_m, needed_m }),
    };
    let mut rng = SplitMix64::new(settings.seed);
    let gap_rad = 2.0 * PI / n as f64;
    // Adding 0 turns a rounded −0 into 0.
    let round = |v: f64| (v * COORDINATE_STEPS_PER_M).round() / COORDINATE_STEPS_PER_M + 0.0;
    // (radius, altitude) in a vehicle's half-plane, start to target.
    let climb_profile = |rng: &mut SplitMix64, start_m: f64| {
        let travel_m = start_m - inner_m;
        let mut profile = vec![(start_m, 0.0)];
        if rng.unit() < 0.5 {
            profile.push((start_m - 0.35 * travel_m, altitude_m * (0.6 + 0.3 * rng.unit())));
        } else {
            profile.push((start_m - 0.2 * travel_m, altitude_m * (0.4 + 0.3 * rng.unit())));
            profile.push((inner_m + 0.3 * travel_m, altitude_m));
        }
        profile.push((inner_m, altitude_m));
        profile
    };
    let shared_profile = (!settings.varied_paths).then(|| climb_profile(&mut rng, outer_m));
    let waypoints_m = (0..n)
        .map(|i| {
            let angle_rad = gap_rad * (i as f64 + ANGLE_JITTER_FRACTION * rng.symmetric());
            let profile = match &shared_profile {
                Some(profile) => profile.clone(),
                None => {
                    let start_m = outer_m + START_RADIUS_JITTER_M * rng.symmetric();
                    climb_profile(&mut rng, start_m)
                }
            };
            let (sin, cos) = angle_rad.sin_cos();
            profile.iter().map(|&(rho, z)| [round(rho * cos), round(rho * sin), round(z)]).collect()
        })
        .collect();
    Ok(RingGeometry { inner_radius_m: inner_m, outer_radius_m: outer_m, waypoints_m })
}

/// A ring scenario as the text of a scenario file: N vehicles (ids 1..=N, crazyflies) from
/// rest on the ground to rest at their targets, uniform allocation at [`RING_V_PRE_MPS`],
/// coordination by the maximum, `min_separation_m` = [`RING_MIN_SEPARATION_M`]. Written
/// by hand rather than through a JSON value so that the fields keep a reader's order and each
/// waypoint stays on one line.
pub fn ring_json(settings: &RingSettings) -> Result<String, GenerateError> {
    if settings.vehicles > MAX_VEHICLES {
        return Err(GenerateError::TooManyVehicles { given: settings.vehicles });
    }
    let geometry = ring_geometry(settings)?;
    let n = settings.vehicles;
    let name = format!("ring-{n}-seed-{}", settings.seed);
    let description = format!(
        "{n} vehicles converge from a {:.2} m ring on the ground onto distinct targets on a {:.2} m ring at {} m, arriving together and never closer than {RING_MIN_SEPARATION_M} m (ground generate ring --vehicles {n} --seed {}{}).",
        geometry.outer_radius_m,
        geometry.inner_radius_m,
        settings.altitude_m,
        settings.seed,
        if settings.varied_paths { " --varied-paths" } else { "" }
    );
    let quoted = |text: &str| serde_json::to_string(text).expect("a string always serialises");
    let mut text = String::new();
    text += "{\n";
    text += &format!("  \"name\": {},\n", quoted(&name));
    text += &format!("  \"description\": {},\n", quoted(&description));
    text += "  \"planner\": {\"order\": 7, \"continuity\": 4},\n";
    text +=
        &format!("  \"time_allocation\": {{\"method\": \"uniform\", \"v_pre_mps\": {RING_V_PRE_MPS}}},\n");
    text += "  \"coordination\": {\"function\": \"max\"},\n";
    text += &format!("  \"min_separation_m\": {RING_MIN_SEPARATION_M},\n");
    text += "  \"vehicles\": [\n";
    let rest = "{\"velocity_mps\": [0, 0, 0], \"acceleration_mps2\": [0, 0, 0]}";
    for (index, waypoints) in geometry.waypoints_m.iter().enumerate() {
        let points: Vec<String> =
            waypoints.iter().map(|[x, y, z]| format!("        [{x}, {y}, {z}]")).collect();
        text += &format!(
            "    {{\n      \"id\": {},\n      \"waypoints_m\": [\n{}\n      ],\n      \"start\": {rest},\n      \"end\": {rest}\n    }}{}\n",
            index + 1,
            points.join(",\n"),
            if index + 1 < n { "," } else { "" }
        );
    }
    text += "  ]\n}\n";
    Ok(text)
}

/// [`ring_json`], parsed and validated as a scenario.
pub fn ring(settings: &RingSettings) -> Result<Scenario, GenerateError> {
    let text = ring_json(settings)?;
    Ok(Scenario::from_json(&text, &format!("generated ring of {} vehicles", settings.vehicles))?)
}

/// SplitMix64 (Steele, Lea & Flood): small, fast and fully determined by its seed, so that a
/// scenario depends on nothing but its settings.
struct SplitMix64(u64);

impl SplitMix64 {
    fn new(seed: u64) -> SplitMix64 {
        SplitMix64(seed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−1, 1).
    fn symmetric(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_its_reference_sequence() {
        // First outputs for seed 1234567 from the reference C implementation (splitmix64.c).
        let mut rng = SplitMix64::new(1234567);
        assert_eq!(rng.next_u64(), 6457827717110365317);
        assert_eq!(rng.next_u64(), 3203168211198807973);
    }

    #[test]
    fn bad_settings_are_named() {
        let err = ring(&RingSettings::new(0, 1)).unwrap_err();
        assert!(err.to_string().starts_with("vehicles:"), "{err}");
        // PX4 takes MAV_SYS_ID 1..=250: 250 vehicles fit, 251 do not.
        assert_eq!(ring(&RingSettings::new(250, 1)).unwrap().vehicles.last().unwrap().id, 250);
        let err = ring(&RingSettings::new(251, 1)).unwrap_err();
        assert!(err.to_string().contains("vehicles: 251 given, a scenario holds at most 250"), "{err}");
        assert!(err.to_string().contains("1..=250 (PX4's MAV_SYS_ID range)"), "{err}");
        let err = ring(&RingSettings { altitude_m: -1.0, ..RingSettings::new(3, 1) }).unwrap_err();
        assert!(err.to_string().starts_with("altitude_m:"), "{err}");
        let err = ring(&RingSettings { radius_m: Some(1.0), ..RingSettings::new(100, 1) }).unwrap_err();
        assert!(err.to_string().starts_with("radius_m: 1 m is too small for 100 vehicles"), "{err}");
        // The geometry alone has no id limit.
        assert_eq!(ring_geometry(&RingSettings::new(1000, 1)).unwrap().waypoints_m.len(), 1000);
    }
}
