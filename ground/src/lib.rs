//! The rendezvous ground station, in layers: each folder depends only on those above it.
//!
//! - [`scenario`]: scenario files, parsed strictly and validated with errors that name the
//!   file and the JSON path; seeded generators; the fuzz harness.
//! - [`planning`], pure: the paper's pipeline. The trajectory planner (TP, [`planning::plan`]),
//!   coordination managers and the coordination unit (CM, CU, [`planning::coordination`]),
//!   and the team of Figure 3 ([`planning::team`]).
//! - [`mission`], pure: executors with time in and actions out: the flight from connection
//!   to landing, the lander, clock sync from TIMESYNC, and the flight log with its measures.
//! - [`link`], sans-IO: MAVLink frames from the vehicles turned into events, and the frames
//!   the ground sends (setpoints, commands, TIMESYNC, heartbeats).
//! - [`shell`]: the async code: `ground fly` and `ground land` around the executors,
//!   vehicle processes (started or attached), the progress line.
//! - [`output`]: the report, the paper's figures as PNG, the Rerun recording.

pub mod link;
pub mod mission;
pub mod output;
pub mod planning;
pub mod scenario;
pub mod shell;
