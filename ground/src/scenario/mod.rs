//! Scenario files: the types, parsing and validation here; [`generate`] writes seeded
//! scenarios, [`fuzzing`] is the file harness the fuzz target and the tests share.
//!
//! A scenario is JSON in the paper's world frame (ENU, metres, seconds, z up). Parsing is
//! strict: unknown fields, wrong types and out-of-range numbers are rejected, and every error
//! names the file, the JSON path of the offending value (`vehicles[1].waypoints_m[3]`) and,
//! where the JSON itself is at fault, the line and column.

pub mod fuzzing;
pub mod generate;

use crate::planning::plan::MIN_SEGMENT_LENGTH_M;
use rendezvous_common::px4::VEHICLE_SYSTEM_IDS;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// The paper's two-vehicle scenario, as shipped in `scenarios/paper-two-uav.json`.
pub const PAPER_SCENARIO_JSON: &str = include_str!("../../../scenarios/paper-two-uav.json");
/// The name under which the embedded paper scenario reports itself in errors.
pub const PAPER_SCENARIO_SOURCE: &str = "scenarios/paper-two-uav.json (embedded)";

/// A whole run: its vehicles and the settings they share.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub planner: PlannerConfig,
    pub time_allocation: TimeAllocationConfig,
    #[serde(default)]
    pub coordination: CoordinationConfig,
    /// Refuse to fly plans that bring two vehicles closer than this. [m]
    #[serde(default)]
    pub min_separation_m: Option<f64>,
    /// Rate at which the ground streams setpoints to each vehicle. [Hz]
    #[serde(default = "default_setpoint_rate_hz")]
    pub setpoint_rate_hz: f64,
    /// A vehicle has arrived once it stays within this distance of its final waypoint. [m]
    #[serde(default = "default_arrival_radius_m")]
    pub arrival_radius_m: f64,
    /// Coordination kept closed in flight: when the ETAs the CMs estimate spread, the CU
    /// sets a new θ* and every TP replans the rest of its path.
    #[serde(default)]
    pub recoordination: RecoordinationConfig,
    /// What the team does when a vehicle is lost in flight.
    #[serde(default)]
    pub on_vehicle_loss: VehicleLossPolicy,
    /// The geodetic point of the world frame's origin. Without it the world origin is PX4
    /// SITL's home, about which the vehicles boot by default.
    #[serde(default)]
    pub origin: Option<ScenarioOrigin>,
    pub vehicles: Vec<VehicleSpec>,
}

/// A geodetic point, as a scenario names one.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioOrigin {
    /// [deg] WGS-84, within ±90.
    pub latitude_deg: f64,
    /// [deg] WGS-84, within ±180.
    pub longitude_deg: f64,
    /// [m] AMSL, within PX4's range (−12 km to 100 km, exclusive).
    pub altitude_m: f64,
}

impl ScenarioOrigin {
    pub fn geodetic(&self) -> rendezvous_common::frames::GeoOrigin {
        rendezvous_common::frames::GeoOrigin {
            latitude_deg: self.latitude_deg,
            longitude_deg: self.longitude_deg,
            altitude_m: self.altitude_m,
        }
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let within = |field: &str, value: f64, low: f64, high: f64, unit: &str| {
            if value.is_finite() && value >= low && value <= high {
                Ok(())
            } else {
                Err((format!("origin.{field}"), format!("{value} {unit} is outside {low}..={high} {unit}")))
            }
        };
        within("latitude_deg", self.latitude_deg, -90.0, 90.0, "deg")?;
        within("longitude_deg", self.longitude_deg, -180.0, 180.0, "deg")?;
        if !self.geodetic().is_plausible() {
            return Err((
                "origin.altitude_m".into(),
                format!(
                    "{} m is outside PX4's origin altitudes (above −12000 m, below 100000 m)",
                    self.altitude_m
                ),
            ));
        }
        Ok(())
    }
}

/// A vehicle lost in flight (its process ended, or its link fell silent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleLossPolicy {
    /// The others hold where they are, then land: the mission is over.
    #[default]
    Abort,
    /// The lost vehicle is left to its own failsafe; the others fly on and arrive together.
    Continue,
}

/// Something done to one vehicle at a mission time.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleEvent {
    /// Mission time it starts at. [s]
    pub at_s: f64,
    /// The ground holds the vehicle where its plan has it at `at_s`, this long. [s]
    pub hold_s: f64,
}

/// When the team re-coordinates in flight.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecoordinationConfig {
    /// On unless turned off; the CMs estimate and report their vehicles' ETAs either way.
    #[serde(default = "default_recoordination_enabled")]
    pub enabled: bool,
    /// Re-coordinate once the ETAs (less their arrival offsets) spread by more than this. [s]
    #[serde(default = "default_recoordination_threshold_s")]
    pub threshold_s: f64,
    /// At most one re-coordination this often (mission time). [s]
    #[serde(default = "default_recoordination_min_interval_s")]
    pub min_interval_s: f64,
}

impl Default for RecoordinationConfig {
    fn default() -> Self {
        RecoordinationConfig {
            enabled: default_recoordination_enabled(),
            threshold_s: default_recoordination_threshold_s(),
            min_interval_s: default_recoordination_min_interval_s(),
        }
    }
}

fn default_recoordination_enabled() -> bool {
    true
}

fn default_recoordination_threshold_s() -> f64 {
    0.05
}

fn default_recoordination_min_interval_s() -> f64 {
    0.5
}

fn default_setpoint_rate_hz() -> f64 {
    50.0
}

fn default_arrival_radius_m() -> f64 {
    0.05
}

/// Settings of the minimum-snap planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Polynomial order n of every segment (n + 1 coefficients).
    #[serde(default = "default_order")]
    pub order: usize,
    /// Derivatives 1..=continuity are continuous at interior waypoints.
    #[serde(default = "default_continuity")]
    pub continuity: usize,
    #[serde(default)]
    pub solver: SolverChoice,
}

fn default_order() -> usize {
    7
}

fn default_continuity() -> usize {
    4
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig { order: default_order(), continuity: default_continuity(), solver: SolverChoice::Auto }
    }
}

/// Which solver the planner uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverChoice {
    /// The closed-form equality-only path when no inequality is configured, else Clarabel.
    #[default]
    Auto,
    /// Always the interior-point QP solver, even without inequalities.
    Clarabel,
}

/// How each vehicle's initial segment times are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "method", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TimeAllocationConfig {
    /// Segment time = segment length / v_pre.
    Uniform {
        /// Preset speed. [m/s]
        v_pre_mps: f64,
    },
    /// Each segment from rest to rest: accelerate at a_max to v_max, cruise, decelerate.
    Trapezoidal {
        /// [m/s]
        v_max_mps: f64,
        /// [m/s²]
        a_max_mps2: f64,
    },
    /// The total time of the uniform allocation, split between segments so as to minimise
    /// the snap cost.
    Optimal {
        /// [m/s]
        v_pre_mps: f64,
    },
}

/// The coordination function the coordination unit applies to the vehicles' θ_i.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(tag = "function", rename_all = "kebab-case", deny_unknown_fields)]
pub enum CoordinationConfig {
    /// θ* = max θ_i: the slowest vehicle sets the pace and nobody has to hurry.
    #[default]
    Max,
    /// θ* minimises the team's snap cost (plus `time_weight` · θ) over the intersection of
    /// the vehicles' feasible sets.
    MinCost {
        /// Cost per second of mission time, in the snap cost's units per second. [m²/s⁸]
        #[serde(default)]
        time_weight: f64,
    },
    /// No coordination: every vehicle keeps its own θ_i (to show what coordination buys).
    None,
}

/// One vehicle's task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Unique; also the vehicle's MAVLink system id.
    pub id: u8,
    /// A built-in vehicle model name or a model file.
    #[serde(default = "default_model")]
    pub model: String,
    /// ENU, at least two, no two consecutive alike. [m]
    pub waypoints_m: Vec<[f64; 3]>,
    /// Heading at each waypoint, ENU (from east, counter-clockwise). [deg]
    #[serde(default)]
    pub yaw_deg: Option<Vec<f64>>,
    #[serde(default)]
    pub start: EndStateSpec,
    #[serde(default)]
    pub end: EndStateSpec,
    #[serde(default)]
    pub limits: Option<LimitsSpec>,
    #[serde(default)]
    pub corridor: Option<CorridorSpec>,
    /// Arrive this long after the common arrival time θ*, for sequential arrival. [s]
    #[serde(default)]
    pub arrival_offset_s: f64,
    /// Longest flight the vehicle can make; bounds its coordination variable from above. [s]
    #[serde(default)]
    pub endurance_s: Option<f64>,
    /// Constant wind on the vehicles the ground starts, ENU. [m/s]
    #[serde(default)]
    pub wind_mps: Option<[f64; 3]>,
    /// Standard deviation of the wind gusts along each axis (seeded by the vehicle's id). [m/s]
    #[serde(default)]
    pub gust_std_mps: f64,
    /// PX4 parameters the vehicles the ground starts boot with (`{"MPC_Z_VEL_MAX_UP": 0.25}`);
    /// the vehicle checks each name and value against its table.
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
    /// Holds in flight, in time order and apart: `{"at_s", "hold_s"}`.
    #[serde(default)]
    pub events: Vec<VehicleEvent>,
}

/// Longest PX4 parameter name: MAVLink's `param_id` holds 16 characters.
pub const MAX_PARAM_NAME_LEN: usize = 16;

fn default_model() -> String {
    "crazyflie".to_owned()
}

/// Derivatives fixed at one end of a path; those left out are free.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndStateSpec {
    /// [m/s]
    #[serde(default)]
    pub velocity_mps: Option<[f64; 3]>,
    /// [m/s²]
    #[serde(default)]
    pub acceleration_mps2: Option<[f64; 3]>,
    /// [m/s³]
    #[serde(default)]
    pub jerk_mps3: Option<[f64; 3]>,
}

/// Bounds on the planned motion, enforced as inequalities by the planner and used to bound
/// the vehicle's coordination variable from below.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// [m/s]
    #[serde(default)]
    pub max_speed_mps: Option<f64>,
    /// [m/s²]
    #[serde(default)]
    pub max_accel_mps2: Option<f64>,
    /// Whether the bounds hold per axis or on the Euclidean norm.
    #[serde(default)]
    pub norm: LimitNormSpec,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LimitNormSpec {
    PerAxis,
    #[default]
    Euclidean,
}

/// Keep within a distance of the straight segment between consecutive waypoints.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorridorSpec {
    /// [m]
    pub half_width_m: f64,
}

/// Where in the input an error lies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file (or a description of an embedded source).
    pub source: String,
    /// JSON path such as `vehicles[1].waypoints_m[3]`; empty for the whole document.
    pub json_path: String,
    /// 1-based line and column, where the JSON parser knows them.
    pub line_column: Option<(usize, usize)>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.source)?;
        if let Some((line, column)) = self.line_column {
            write!(f, ":{line}:{column}")?;
        }
        if !self.json_path.is_empty() && self.json_path != "." {
            write!(f, ": {}", self.json_path)?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{}: cannot read the scenario: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{location}: {message}")]
    Json { location: Location, message: String },
    #[error("{location}: {message}")]
    Invalid { location: Location, message: String },
}

impl ScenarioError {
    /// Where the error lies, when it lies inside the document.
    pub fn location(&self) -> Option<&Location> {
        match self {
            ScenarioError::Read { .. } => None,
            ScenarioError::Json { location, .. } | ScenarioError::Invalid { location, .. } => Some(location),
        }
    }
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Read { path: path.to_owned(), source })?;
        Scenario::from_json(&text, &path.display().to_string())
    }

    /// The paper's scenario, embedded in the binary.
    pub fn paper() -> Scenario {
        Scenario::from_json(PAPER_SCENARIO_JSON, PAPER_SCENARIO_SOURCE)
            .expect("the embedded paper scenario is valid (checked by a unit test)")
    }

    /// Parses and validates scenario JSON; `source` names it in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Scenario, ScenarioError> {
        let deserializer = &mut serde_json::Deserializer::from_str(text);
        let scenario: Scenario = serde_path_to_error::deserialize(deserializer).map_err(|err| {
            let json_path = err.path().to_string();
            let inner = err.inner();
            let line_column = (inner.line() > 0).then(|| (inner.line(), inner.column()));
            // serde_json appends " at line L column C" to its message; the location says it.
            let message = inner.to_string();
            let suffix = format!(" at line {} column {}", inner.line(), inner.column());
            let message = message.strip_suffix(&suffix).unwrap_or(&message).to_owned();
            let message = if inner.is_syntax() || inner.is_eof() {
                format!("invalid JSON: {message}")
            } else {
                message
            };
            ScenarioError::Json {
                location: Location { source: source.to_owned(), json_path, line_column },
                message,
            }
        })?;
        scenario.validate().map_err(|(json_path, message)| ScenarioError::Invalid {
            location: Location { source: source.to_owned(), json_path, line_column: None },
            message,
        })?;
        Ok(scenario)
    }

    /// Checks what the types alone cannot; the error is (JSON path, message).
    fn validate(&self) -> Result<(), (String, String)> {
        let fail = |path: String, message: String| Err((path, message));
        if self.name.trim().is_empty() {
            return fail("name".into(), "must not be empty".into());
        }
        self.planner.validate()?;
        self.time_allocation.validate()?;
        require_positive("recoordination.threshold_s", self.recoordination.threshold_s)?;
        require_within("recoordination.threshold_s", self.recoordination.threshold_s, MAX_DURATION_S, "s")?;
        require_non_negative("recoordination.min_interval_s", self.recoordination.min_interval_s)?;
        require_within(
            "recoordination.min_interval_s",
            self.recoordination.min_interval_s,
            MAX_DURATION_S,
            "s",
        )?;
        if let CoordinationConfig::MinCost { time_weight } = self.coordination {
            require_non_negative("coordination.time_weight", time_weight)?;
        }
        if let Some(separation) = self.min_separation_m {
            require_positive("min_separation_m", separation)?;
        }
        require_positive("setpoint_rate_hz", self.setpoint_rate_hz)?;
        if self.setpoint_rate_hz > 1000.0 {
            return fail(
                "setpoint_rate_hz".into(),
                format!("{} Hz is faster than the vehicles' 1 kHz physics", self.setpoint_rate_hz),
            );
        }
        require_positive("arrival_radius_m", self.arrival_radius_m)?;
        if let Some(origin) = &self.origin {
            origin.validate()?;
        }
        if self.vehicles.is_empty() {
            return fail("vehicles".into(), "at least one vehicle is needed".into());
        }
        for (index, vehicle) in self.vehicles.iter().enumerate() {
            vehicle.validate(&format!("vehicles[{index}]"))?;
            if let Some(first) = self.vehicles[..index].iter().position(|other| other.id == vehicle.id) {
                return fail(
                    format!("vehicles[{index}].id"),
                    format!("id {} is already used by vehicles[{first}]", vehicle.id),
                );
            }
        }
        Ok(())
    }

    /// The vehicle with this id.
    pub fn vehicle(&self, id: u8) -> Option<&VehicleSpec> {
        self.vehicles.iter().find(|vehicle| vehicle.id == id)
    }
}

impl PlannerConfig {
    /// Orders the planner supports.
    pub const ORDERS: std::ops::RangeInclusive<usize> = 5..=11;

    fn validate(&self) -> Result<(), (String, String)> {
        if !Self::ORDERS.contains(&self.order) {
            return Err((
                "planner.order".into(),
                format!("{} is outside the supported orders 5..=11", self.order),
            ));
        }
        // Continuity of derivative k needs k < n; snap (4) must exist for the cost.
        if self.continuity == 0 || self.continuity >= self.order {
            return Err((
                "planner.continuity".into(),
                format!("{} must lie in 1..={} for order {}", self.continuity, self.order - 1, self.order),
            ));
        }
        Ok(())
    }
}

impl TimeAllocationConfig {
    fn validate(&self) -> Result<(), (String, String)> {
        match *self {
            TimeAllocationConfig::Uniform { v_pre_mps } | TimeAllocationConfig::Optimal { v_pre_mps } => {
                require_positive("time_allocation.v_pre_mps", v_pre_mps)?;
                require_within("time_allocation.v_pre_mps", v_pre_mps, MAX_SPEED_MPS, "m/s")
            }
            TimeAllocationConfig::Trapezoidal { v_max_mps, a_max_mps2 } => {
                require_positive("time_allocation.v_max_mps", v_max_mps)?;
                require_within("time_allocation.v_max_mps", v_max_mps, MAX_SPEED_MPS, "m/s")?;
                require_positive("time_allocation.a_max_mps2", a_max_mps2)?;
                require_within("time_allocation.a_max_mps2", a_max_mps2, MAX_ACCELERATION_MPS2, "m/s²")
            }
        }
    }
}

impl VehicleSpec {
    fn validate(&self, path: &str) -> Result<(), (String, String)> {
        if !VEHICLE_SYSTEM_IDS.contains(&self.id) {
            return Err((
                format!("{path}.id"),
                format!(
                    "{} is outside the vehicles' system ids {VEHICLE_SYSTEM_IDS:?} (PX4's MAV_SYS_ID range)",
                    self.id
                ),
            ));
        }
        if self.model.trim().is_empty() {
            return Err((format!("{path}.model"), "must name a model or a model file".into()));
        }
        if self.waypoints_m.len() < 2 {
            return Err((
                format!("{path}.waypoints_m"),
                format!("{} waypoint(s) given, at least 2 are needed", self.waypoints_m.len()),
            ));
        }
        for (index, waypoint) in self.waypoints_m.iter().enumerate() {
            require_within_vector(&format!("{path}.waypoints_m[{index}]"), waypoint, MAX_COORDINATE_M, "m")?;
            if index > 0 {
                let previous = self.waypoints_m[index - 1];
                let length_m = distance_m(&previous, waypoint);
                if length_m < MIN_SEGMENT_LENGTH_M {
                    return Err((
                        format!("{path}.waypoints_m[{index}]"),
                        format!("repeats waypoints_m[{}] ({length_m:.2e} m apart)", index - 1),
                    ));
                }
            }
        }
        if let Some(yaw_deg) = &self.yaw_deg {
            if yaw_deg.len() != self.waypoints_m.len() {
                return Err((
                    format!("{path}.yaw_deg"),
                    format!("{} yaw angle(s) for {} waypoints", yaw_deg.len(), self.waypoints_m.len()),
                ));
            }
            for (index, yaw) in yaw_deg.iter().enumerate() {
                require_within(&format!("{path}.yaw_deg[{index}]"), *yaw, MAX_YAW_DEG, "deg")?;
            }
        }
        self.start.validate(&format!("{path}.start"))?;
        self.end.validate(&format!("{path}.end"))?;
        if let Some(limits) = &self.limits {
            if let Some(speed) = limits.max_speed_mps {
                require_positive(&format!("{path}.limits.max_speed_mps"), speed)?;
            }
            if let Some(accel) = limits.max_accel_mps2 {
                require_positive(&format!("{path}.limits.max_accel_mps2"), accel)?;
            }
        }
        if let Some(corridor) = &self.corridor {
            require_positive(&format!("{path}.corridor.half_width_m"), corridor.half_width_m)?;
        }
        require_non_negative(&format!("{path}.arrival_offset_s"), self.arrival_offset_s)?;
        require_within(&format!("{path}.arrival_offset_s"), self.arrival_offset_s, MAX_DURATION_S, "s")?;
        if let Some(endurance) = self.endurance_s {
            require_positive(&format!("{path}.endurance_s"), endurance)?;
        }
        if let Some(wind) = &self.wind_mps {
            require_within_vector(&format!("{path}.wind_mps"), wind, MAX_WIND_MPS, "m/s")?;
        }
        require_non_negative(&format!("{path}.gust_std_mps"), self.gust_std_mps)?;
        require_within(&format!("{path}.gust_std_mps"), self.gust_std_mps, MAX_WIND_MPS, "m/s")?;
        for (name, value) in &self.params {
            let at = format!("{path}.params.{name}");
            let well_formed = !name.is_empty()
                && name.len() <= MAX_PARAM_NAME_LEN
                && name.bytes().all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_');
            if !well_formed {
                return Err((
                    at,
                    format!(
                        "is not a PX4 parameter name (A-Z, 0-9, _; 1 to {MAX_PARAM_NAME_LEN} characters)"
                    ),
                ));
            }
            require_finite(&at, *value)?;
        }
        for (index, event) in self.events.iter().enumerate() {
            let at = format!("{path}.events[{index}]");
            require_non_negative(&format!("{at}.at_s"), event.at_s)?;
            require_within(&format!("{at}.at_s"), event.at_s, MAX_DURATION_S, "s")?;
            require_positive(&format!("{at}.hold_s"), event.hold_s)?;
            require_within(&format!("{at}.hold_s"), event.hold_s, MAX_DURATION_S, "s")?;
            if let Some(previous) = index.checked_sub(1).map(|i| self.events[i]) {
                let previous_end_s = previous.at_s + previous.hold_s;
                if event.at_s < previous_end_s {
                    return Err((
                        format!("{at}.at_s"),
                        format!(
                            "{} s is before events[{}] ends at {previous_end_s} s: events must be in time order and not overlap",
                            event.at_s,
                            index - 1
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Length of the polyline through the waypoints, L(w). [m]
    pub fn path_length_m(&self) -> f64 {
        self.waypoints_m.windows(2).map(|pair| distance_m(&pair[0], &pair[1])).sum()
    }
}

impl EndStateSpec {
    fn validate(&self, path: &str) -> Result<(), (String, String)> {
        let fields = [
            ("velocity_mps", self.velocity_mps, MAX_SPEED_MPS, "m/s"),
            ("acceleration_mps2", self.acceleration_mps2, MAX_ACCELERATION_MPS2, "m/s²"),
            ("jerk_mps3", self.jerk_mps3, MAX_JERK_MPS3, "m/s³"),
        ];
        for (name, value, limit, unit) in fields {
            if let Some(vector) = value {
                require_within_vector(&format!("{path}.{name}"), &vector, limit, unit)?;
            }
        }
        Ok(())
    }
}

fn distance_m(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt()
}

fn require_finite(path: &str, value: f64) -> Result<(), (String, String)> {
    if value.is_finite() { Ok(()) } else { Err((path.to_owned(), format!("{value} is not a finite number"))) }
}

/// Largest magnitudes accepted, far beyond any flight and far below where the planner's
/// polynomial coefficients (sums of products of these and binomials) could overflow. [m],
/// [m/s], [m/s²], [m/s³], [deg], [s]
const MAX_COORDINATE_M: f64 = 1e6;
const MAX_SPEED_MPS: f64 = 1e3;
/// Stronger than any wind a quadrotor flies in. [m/s]
const MAX_WIND_MPS: f64 = 50.0;
const MAX_ACCELERATION_MPS2: f64 = 1e4;
const MAX_JERK_MPS3: f64 = 1e5;
const MAX_YAW_DEG: f64 = 1e6;
const MAX_DURATION_S: f64 = 1e6;

/// Finite and within ±`limit` (in `unit`).
fn require_within(path: &str, value: f64, limit: f64, unit: &str) -> Result<(), (String, String)> {
    require_finite(path, value)?;
    if value.abs() <= limit {
        Ok(())
    } else {
        Err((path.to_owned(), format!("{value} {unit} is beyond the ±{limit:e} {unit} a scenario may use")))
    }
}

fn require_within_vector(
    path: &str,
    vector: &[f64; 3],
    limit: f64,
    unit: &str,
) -> Result<(), (String, String)> {
    for (axis, value) in vector.iter().enumerate() {
        require_within(&format!("{path}[{axis}]"), *value, limit, unit)?;
    }
    Ok(())
}

fn require_positive(path: &str, value: f64) -> Result<(), (String, String)> {
    require_finite(path, value)?;
    if value > 0.0 { Ok(()) } else { Err((path.to_owned(), format!("{value} must be positive"))) }
}

fn require_non_negative(path: &str, value: f64) -> Result<(), (String, String)> {
    require_finite(path, value)?;
    if value >= 0.0 { Ok(()) } else { Err((path.to_owned(), format!("{value} must not be negative"))) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_json(text, "test.json")
    }

    /// A minimal valid scenario with one field replaced by `patch` (a JSON fragment).
    fn with_vehicle(vehicle: &str) -> String {
        format!(
            r#"{{"name": "t", "time_allocation": {{"method": "uniform", "v_pre_mps": 1}},
                "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}, {vehicle}]}}"#
        )
    }

    fn invalid_at(text: &str) -> (String, String) {
        match parse(text) {
            Err(err @ (ScenarioError::Invalid { .. } | ScenarioError::Json { .. })) => {
                let location = err.location().unwrap().clone();
                (location.json_path, err.to_string())
            }
            other => panic!("expected an invalid scenario, got {other:?}"),
        }
    }

    #[test]
    fn recoordination_is_on_by_default_and_checked() {
        let scenario = parse(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]]}"#)).unwrap();
        assert_eq!(
            scenario.recoordination,
            RecoordinationConfig { enabled: true, threshold_s: 0.05, min_interval_s: 0.5 }
        );
        let text = |recoordination: &str| {
            format!(
                r#"{{"name": "t", "time_allocation": {{"method": "uniform", "v_pre_mps": 1}}, "recoordination": {recoordination},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            )
        };
        let off = parse(&text(r#"{"enabled": false}"#)).unwrap();
        assert!(!off.recoordination.enabled && off.recoordination.threshold_s == 0.05);
        let (at, message) = invalid_at(&text(r#"{"threshold_s": 0}"#));
        assert_eq!(at, "recoordination.threshold_s");
        assert!(message.contains("must be positive"), "{message}");
        let (at, _) = invalid_at(&text(r#"{"min_interval_s": -1}"#));
        assert_eq!(at, "recoordination.min_interval_s");
        let (at, _) = invalid_at(&text(r#"{"every_s": 1}"#));
        assert_eq!(at, "recoordination.every_s");
    }

    #[test]
    fn disturbances_are_read_and_checked() {
        let scenario = parse(&with_vehicle(
            r#"{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]], "wind_mps": [4, 0, 0], "gust_std_mps": 1.5,
                "params": {"MPC_Z_VEL_MAX_UP": 0.25}}"#,
        ))
        .unwrap();
        let vehicle = scenario.vehicle(2).unwrap();
        assert_eq!(vehicle.wind_mps, Some([4.0, 0.0, 0.0]));
        assert_eq!(vehicle.gust_std_mps, 1.5);
        assert_eq!(vehicle.params.get("MPC_Z_VEL_MAX_UP"), Some(&0.25));
        let calm = scenario.vehicle(1).unwrap();
        assert!(calm.wind_mps.is_none() && calm.gust_std_mps == 0.0 && calm.params.is_empty());

        let bad = |field: &str| {
            invalid_at(&with_vehicle(&format!(r#"{{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]], {field}}}"#)))
        };
        let (at, message) = bad(r#""wind_mps": [60, 0, 0]"#);
        assert_eq!(at, "vehicles[1].wind_mps[0]");
        assert!(message.contains("60 m/s is beyond"), "{message}");
        let (at, message) = bad(r#""gust_std_mps": -1"#);
        assert_eq!(at, "vehicles[1].gust_std_mps");
        assert!(message.contains("must not be negative"), "{message}");
        let (at, message) = bad(r#""params": {"mpc_z_vel_max_up": 1}"#);
        assert_eq!(at, "vehicles[1].params.mpc_z_vel_max_up");
        assert!(message.contains("is not a PX4 parameter name"), "{message}");
        let (at, _) = bad(r#""params": {"A_NAME_LONGER_THAN_16": 1}"#);
        assert_eq!(at, "vehicles[1].params.A_NAME_LONGER_THAN_16");
        let (at, _) = bad(r#""params": {"MPC_XY_VEL_MAX": "fast"}"#);
        assert_eq!(at, "vehicles[1].params.MPC_XY_VEL_MAX");
    }

    #[test]
    fn holds_are_read_and_checked() {
        let scenario = parse(&with_vehicle(
            r#"{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]], "events": [{"at_s": 3, "hold_s": 2}, {"at_s": 5, "hold_s": 0.5}]}"#,
        ))
        .unwrap();
        assert_eq!(
            scenario.vehicle(2).unwrap().events,
            vec![VehicleEvent { at_s: 3.0, hold_s: 2.0 }, VehicleEvent { at_s: 5.0, hold_s: 0.5 }]
        );
        assert!(scenario.vehicle(1).unwrap().events.is_empty());
        assert_eq!(scenario.on_vehicle_loss, VehicleLossPolicy::Abort);

        let bad = |events: &str| {
            invalid_at(&with_vehicle(&format!(
                r#"{{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]], "events": {events}}}"#
            )))
        };
        let (at, message) = bad(r#"[{"at_s": -1, "hold_s": 2}]"#);
        assert_eq!(at, "vehicles[1].events[0].at_s");
        assert!(message.starts_with("test.json") && message.contains("must not be negative"), "{message}");
        let (at, message) = bad(r#"[{"at_s": 1, "hold_s": 0}]"#);
        assert_eq!(at, "vehicles[1].events[0].hold_s");
        assert!(message.contains("must be positive"), "{message}");
        let (at, message) = bad(r#"[{"at_s": 3, "hold_s": 2}, {"at_s": 4, "hold_s": 1}]"#);
        assert_eq!(at, "vehicles[1].events[1].at_s");
        assert!(message.contains("before events[0] ends at 5 s"), "{message}");
        let (at, _) = bad(r#"[{"at_s": 5, "hold_s": 1}, {"at_s": 1, "hold_s": 1}]"#);
        assert_eq!(at, "vehicles[1].events[1].at_s");
        let (at, _) = bad(r#"[{"at_s": 1, "hold_s": 1e9}]"#);
        assert_eq!(at, "vehicles[1].events[0].hold_s");
        let (at, _) = bad(r#"[{"at_s": 1, "hold_s": 1, "land": true}]"#);
        assert_eq!(at, "vehicles[1].events[0].land");

        let policy = |value: &str| {
            parse(&format!(
                r#"{{"name": "t", "time_allocation": {{"method": "uniform", "v_pre_mps": 1}}, "on_vehicle_loss": {value},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            ))
        };
        assert_eq!(policy(r#""continue""#).unwrap().on_vehicle_loss, VehicleLossPolicy::Continue);
        assert_eq!(policy(r#""abort""#).unwrap().on_vehicle_loss, VehicleLossPolicy::Abort);
        let err = policy(r#""land""#).unwrap_err();
        assert_eq!(err.location().unwrap().json_path, "on_vehicle_loss");
    }

    #[test]
    fn the_paper_scenario_is_table_one() {
        let scenario = Scenario::paper();
        assert_eq!(scenario.planner.order, 7);
        assert_eq!(scenario.time_allocation, TimeAllocationConfig::Uniform { v_pre_mps: 0.5 });
        assert_eq!(scenario.coordination, CoordinationConfig::Max);
        let uav1 = scenario.vehicle(1).unwrap();
        assert_eq!(
            uav1.waypoints_m,
            vec![[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0], [0.5, 1.0, 3.0], [0.0, 2.0, 3.0]]
        );
        let uav2 = scenario.vehicle(2).unwrap();
        assert_eq!(
            uav2.waypoints_m,
            vec![[-1.0, 1.0, 0.0], [-1.0, 1.5, 1.0], [-0.5, 1.5, 2.0], [0.0, 1.5, 2.0], [0.0, 2.0, 3.0]]
        );
        for vehicle in &scenario.vehicles {
            for end in [vehicle.start, vehicle.end] {
                assert_eq!(end.velocity_mps, Some([0.0; 3]));
                assert_eq!(end.acceleration_mps2, Some([0.0; 3]));
                assert_eq!(end.jerk_mps3, None, "higher derivatives are free");
            }
        }
    }

    #[test]
    fn the_shipped_file_and_the_embedded_copy_agree() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-two-uav.json");
        assert_eq!(Scenario::from_file(&path).unwrap(), Scenario::paper());
    }

    #[test]
    fn path_length_is_the_sum_of_segment_lengths() {
        let uav1 = Scenario::paper().vehicle(1).unwrap().clone();
        // √2 + √1.25 + 1 + √1.25, by hand.
        let expected = 2.0f64.sqrt() + 2.0 * 1.25f64.sqrt() + 1.0;
        assert!((uav1.path_length_m() - expected).abs() < 1e-12);
    }

    #[test]
    fn syntax_errors_give_line_and_column() {
        let err = parse("{\n  \"name\": \"t\",\n  oops\n}").unwrap_err();
        let location = err.location().unwrap();
        assert_eq!(location.line_column, Some((3, 3)));
        let text = err.to_string();
        assert!(text.starts_with("test.json:3:3"), "{text}");
        assert!(text.contains("invalid JSON"), "{text}");
    }

    #[test]
    fn not_a_number_is_rejected_by_the_parser() {
        let (path, text) = invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[NaN,0,0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m[1][0]");
        assert!(text.contains("invalid JSON"), "{text}");
    }

    #[test]
    fn numbers_too_large_for_a_double_are_rejected() {
        let (path, text) = invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1e999,0,0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m[1][0]");
        assert!(text.contains("out of range"), "{text}");
    }

    #[test]
    fn unknown_fields_are_named_with_their_path() {
        let (path, text) =
            invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0,0]], "speed": 3}"#));
        assert_eq!(path, "vehicles[1].speed");
        assert!(text.contains("unknown field `speed`"), "{text}");
        assert!(text.contains("test.json:"), "{text}");
    }

    #[test]
    fn wrong_types_are_named_with_their_path() {
        let (path, text) = invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,"a",0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m[1][1]");
        assert!(text.contains("invalid type"), "{text}");
        let (path, _) = invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m[1]");
    }

    #[test]
    fn too_few_waypoints_are_rejected() {
        let (path, text) = invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m");
        assert!(text.contains("at least 2"), "{text}");
    }

    #[test]
    fn consecutive_duplicate_waypoints_are_rejected() {
        let (path, text) =
            invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0,0],[1,0,0],[2,0,0]]}"#));
        assert_eq!(path, "vehicles[1].waypoints_m[2]");
        assert!(text.contains("repeats waypoints_m[1]"), "{text}");
        // A return to an earlier, non-consecutive waypoint is a fine path.
        parse(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0,0],[0,0,0]]}"#)).unwrap();
    }

    #[test]
    fn non_positive_speeds_are_rejected() {
        for (allocation, field) in [
            (r#"{"method": "uniform", "v_pre_mps": 0}"#, "time_allocation.v_pre_mps"),
            (r#"{"method": "optimal", "v_pre_mps": -1}"#, "time_allocation.v_pre_mps"),
            (r#"{"method": "trapezoidal", "v_max_mps": 1, "a_max_mps2": 0}"#, "time_allocation.a_max_mps2"),
        ] {
            let text = format!(
                r#"{{"name": "t", "time_allocation": {allocation},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            );
            let (path, message) = invalid_at(&text);
            assert_eq!(path, field);
            assert!(message.contains("must be positive"), "{message}");
        }
    }

    #[test]
    fn an_unknown_time_allocation_method_is_named() {
        let text = r#"{"name": "t", "time_allocation": {"method": "fastest"},
                       "vehicles": [{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}]}"#;
        let (path, message) = invalid_at(text);
        assert_eq!(path, "time_allocation.method");
        assert!(message.contains("unknown variant `fastest`"), "{message}");
    }

    #[test]
    fn a_world_origin_is_read_and_checked_naming_file_and_field() {
        let text = |origin: &str| {
            format!(
                r#"{{"name": "t", "time_allocation": {{"method": "uniform", "v_pre_mps": 1}}, "origin": {origin},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            )
        };
        let ok =
            parse(&text(r#"{"latitude_deg": 46.5, "longitude_deg": -7.25, "altitude_m": 1200}"#)).unwrap();
        assert_eq!(
            ok.origin.map(|o| o.geodetic()),
            Some(rendezvous_common::frames::GeoOrigin {
                latitude_deg: 46.5,
                longitude_deg: -7.25,
                altitude_m: 1200.0
            })
        );
        assert_eq!(
            parse(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[0,1,0]]}"#)).unwrap().origin,
            None
        );
        let (at, message) = invalid_at(&text(r#"{"latitude_deg": 91, "longitude_deg": 0, "altitude_m": 0}"#));
        assert_eq!(at, "origin.latitude_deg");
        assert!(message.starts_with("test.json") && message.contains("outside -90..=90 deg"), "{message}");
        let (at, _) = invalid_at(&text(r#"{"latitude_deg": 0, "longitude_deg": 180.5, "altitude_m": 0}"#));
        assert_eq!(at, "origin.longitude_deg");
        let (at, message) =
            invalid_at(&text(r#"{"latitude_deg": 0, "longitude_deg": 0, "altitude_m": 1e6}"#));
        assert_eq!(at, "origin.altitude_m");
        assert!(message.contains("PX4's origin altitudes"), "{message}");
        let (at, _) = invalid_at(&text(r#"{"latitude_deg": 0, "longitude_deg": 0}"#));
        assert_eq!(at, "origin");
        let (at, _) =
            invalid_at(&text(r#"{"lat": 0, "latitude_deg": 0, "longitude_deg": 0, "altitude_m": 0}"#));
        assert_eq!(at, "origin.lat");
    }

    #[test]
    fn duplicate_ids_are_rejected() {
        let (path, text) = invalid_at(&with_vehicle(r#"{"id": 1, "waypoints_m": [[5,0,0],[6,0,0]]}"#));
        assert_eq!(path, "vehicles[1].id");
        assert!(text.contains("already used by vehicles[0]"), "{text}");
    }

    #[test]
    fn system_ids_outside_px4s_mav_sys_id_range_are_rejected() {
        let (path, _) = invalid_at(&with_vehicle(r#"{"id": 0, "waypoints_m": [[5,0,0],[6,0,0]]}"#));
        assert_eq!(path, "vehicles[1].id");
        // PX4 refuses MAV_SYS_ID above 250, so the vehicles would: the file says it first.
        let vehicle = |id: u32| format!(r#"{{"id": {id}, "waypoints_m": [[5,0,0],[6,0,0]]}}"#);
        assert_eq!(parse(&with_vehicle(&vehicle(250))).unwrap().vehicles[1].id, 250);
        for id in [251, 254, 255] {
            let (path, message) = invalid_at(&with_vehicle(&vehicle(id)));
            assert_eq!(path, "vehicles[1].id");
            assert_eq!(
                message,
                format!(
                    "test.json: vehicles[1].id: {id} is outside the vehicles' system ids 1..=250 (PX4's MAV_SYS_ID range)"
                )
            );
        }
        let (path, _) = invalid_at(&with_vehicle(r#"{"id": 256, "waypoints_m": [[5,0,0],[6,0,0]]}"#));
        assert_eq!(path, "vehicles[1].id");
    }

    #[test]
    fn yaw_needs_one_angle_per_waypoint() {
        let (path, text) =
            invalid_at(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0,0]], "yaw_deg": [0]}"#));
        assert_eq!(path, "vehicles[1].yaw_deg");
        assert!(text.contains("1 yaw angle(s) for 2 waypoints"), "{text}");
    }

    #[test]
    fn limits_corridor_offsets_and_endurance_are_checked() {
        let cases = [
            (r#""limits": {"max_speed_mps": -2}"#, "vehicles[1].limits.max_speed_mps"),
            (r#""limits": {"max_accel_mps2": 0}"#, "vehicles[1].limits.max_accel_mps2"),
            (r#""corridor": {"half_width_m": 0}"#, "vehicles[1].corridor.half_width_m"),
            (r#""arrival_offset_s": -1"#, "vehicles[1].arrival_offset_s"),
            (r#""endurance_s": 0"#, "vehicles[1].endurance_s"),
        ];
        for (field, expected_path) in cases {
            let vehicle = format!(r#"{{"id": 2, "waypoints_m": [[0,0,0],[1,0,0]], {field}}}"#);
            let (path, _) = invalid_at(&with_vehicle(&vehicle));
            assert_eq!(path, expected_path, "for {field}");
        }
    }

    #[test]
    fn planner_settings_are_checked() {
        for (planner, field) in [
            (r#"{"order": 4}"#, "planner.order"),
            (r#"{"order": 12}"#, "planner.order"),
            (r#"{"order": 7, "continuity": 7}"#, "planner.continuity"),
            (r#"{"order": 7, "continuity": 0}"#, "planner.continuity"),
        ] {
            let text = format!(
                r#"{{"name": "t", "planner": {planner}, "time_allocation": {{"method": "uniform", "v_pre_mps": 1}},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            );
            assert_eq!(invalid_at(&text).0, field);
        }
    }

    #[test]
    fn run_settings_are_checked() {
        for (setting, field) in [
            (r#""min_separation_m": 0"#, "min_separation_m"),
            (r#""setpoint_rate_hz": 0"#, "setpoint_rate_hz"),
            (r#""setpoint_rate_hz": 5000"#, "setpoint_rate_hz"),
            (r#""arrival_radius_m": -0.1"#, "arrival_radius_m"),
            (r#""coordination": {"function": "min-cost", "time_weight": -1}"#, "coordination.time_weight"),
        ] {
            let text = format!(
                r#"{{"name": "t", {setting}, "time_allocation": {{"method": "uniform", "v_pre_mps": 1}},
                    "vehicles": [{{"id": 1, "waypoints_m": [[0,0,0],[1,0,0]]}}]}}"#
            );
            assert_eq!(invalid_at(&text).0, field, "for {setting}");
        }
    }

    #[test]
    fn no_vehicles_is_an_error() {
        let text =
            r#"{"name": "t", "time_allocation": {"method": "uniform", "v_pre_mps": 1}, "vehicles": []}"#;
        assert_eq!(invalid_at(text).0, "vehicles");
    }

    #[test]
    fn a_missing_file_names_the_path() {
        let err = Scenario::from_file(Path::new("/nonexistent/scenario.json")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/scenario.json"), "{err}");
    }

    #[test]
    fn defaults_apply_when_fields_are_left_out() {
        let scenario = parse(&with_vehicle(r#"{"id": 2, "waypoints_m": [[0,0,0],[1,0,0]]}"#)).unwrap();
        assert_eq!(scenario.planner, PlannerConfig { order: 7, continuity: 4, solver: SolverChoice::Auto });
        assert_eq!(scenario.coordination, CoordinationConfig::Max);
        assert_eq!(scenario.setpoint_rate_hz, 50.0);
        assert_eq!(scenario.arrival_radius_m, 0.05);
        assert_eq!(scenario.vehicles[1].model, "crazyflie");
        assert_eq!(scenario.vehicles[1].start, EndStateSpec::default());
    }
}
