//! The rendezvous ground station.
//!
//! - [`scenario`]: scenario files, parsed strictly and validated with errors that name the
//!   file and the JSON path.
//! - [`plan`]: the trajectory planner (TP): piecewise polynomials, the minimum-snap QP, time
//!   allocation.
//! - [`coord`]: coordination variables and functions: each vehicle's coordination manager
//!   (CM) and the central coordination unit (CU).
//! - [`generate`]: seeded scenario generators (a ring of N vehicles converging on distinct
//!   targets without crossing paths).
//! - [`flight_log`]: what a flight recorded, and the measures taken from it (tracking
//!   error, arrival, spread; telemetry rates and setpoint latency per link).
//! - [`team`]: the whole scenario planned, coordinated and checked (limits, separation).
//! - [`clock_sync`]: each vehicle's clock offset and uplink delay from TIMESYNC round
//!   trips (the fastest one dates telemetry; the median one-way delay leads setpoints).
//! - [`fly`]: the flight's async shell: vehicle processes, one socket for all the vehicles it
//!   starts (frames routed by system id), telemetry recorded on the vehicles' clocks, link
//!   measures (rates, setpoint latency, process CPU).
//! - [`land`]: `ground land`: NAV_LAND to every running vehicle until each is down, with
//!   a timeout that names the vehicles still up.
//! - [`mission`]: the mission executor: connect, arm, OFFBOARD, fly on the mission clock,
//!   hold, land; failures make the others hold and land.
//! - [`plots`]: the paper's Figures 4 to 6 as PNG: 3-D paths, position and velocity vs time.
//! - [`report`]: the plan as JSON and as a table.
//! - [`fuzzing`]: the scenario-file harness the fuzz target and the tests share.
//! - [`viz`]: the Rerun recording of a flight (3D scene and time series on `sim_time`).

pub mod clock_sync;
pub mod coord;
pub mod flight_log;
pub mod fly;
pub mod fuzzing;
pub mod generate;
pub mod land;
pub mod mission;
pub mod plan;
pub mod plots;
pub mod report;
pub mod scenario;
pub mod team;
pub mod viz;
