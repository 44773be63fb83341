//! The rendezvous ground station.
//!
//! - [`scenario`]: scenario files, parsed strictly and validated with errors that name the
//!   file and the JSON path.
//! - [`plan`]: the trajectory planner (TP): piecewise polynomials, the minimum-snap QP, time
//!   allocation.
//! - [`coord`]: coordination variables and functions: each vehicle's coordination manager
//!   (CM) and the central coordination unit (CU).
//! - [`flight_log`]: what a flight recorded, and the measures taken from it (tracking
//!   error, arrival, spread).
//! - [`team`]: the whole scenario planned, coordinated and checked (limits, separation).
//! - [`fly`]: the flight's async shell: vehicle processes, one link per vehicle, telemetry
//!   recorded on the vehicles' clocks.
//! - [`mission`]: the mission executor: connect, arm, OFFBOARD, fly on the mission clock,
//!   hold, land; failures make the others hold and land.
//! - [`plots`]: the paper's Figures 4 to 6 as PNG: 3-D paths, position and velocity vs time.
//! - [`report`]: the plan as JSON and as a table.
//! - [`viz`]: the Rerun recording of a flight (3D scene and time series on `sim_time`).

pub mod coord;
pub mod flight_log;
pub mod fly;
pub mod mission;
pub mod plan;
pub mod plots;
pub mod report;
pub mod scenario;
pub mod team;
pub mod viz;
