//! Harness for the end-to-end tests.
//!
//! - [`flight`]: flies planned trajectories with the vehicle's controller and physics in one
//!   process, and measures tracking and arrival as the ground does.
//! - [`process`]: the project's binaries as child processes on free loopback ports, always
//!   ended.
//! - [`gcs`]: a minimal ground control station on our MAVLink link, for talking to them.
//! - [`python`]: a cached venv with pinned PyPI MAVLink tools (pymavlink, ...) and the
//!   interop scripts of `tests/interop/` run with it.

pub mod flight;
pub mod gcs;
pub mod process;
pub mod python;
