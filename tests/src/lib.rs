//! Harness for the end-to-end tests.
//!
//! - [`attached`]: the paper's vehicles started by hand behind fault proxies, and the
//!   `ground ... --attach` commands that reach them through the proxies.
//! - [`flight`]: flies planned trajectories with the vehicle's controller and physics in one
//!   process, and measures tracking and arrival as the ground does.
//! - [`process`]: the project's binaries as child processes on free loopback ports, always
//!   ended; private copies to find a test's processes, generated ring scenarios, a port free
//!   on several loopback addresses at once.
//! - [`gcs`]: a minimal ground control station on our MAVLink link, for talking to them.
//! - [`proxy`]: a seeded fault-injecting UDP proxy (loss, delay and jitter, duplicates,
//!   reordering, a blackhole per direction) between the ground and one vehicle, loopback only.
//! - [`python`]: a cached venv with pinned PyPI MAVLink tools (pymavlink, ...) and the
//!   interop scripts of `tests/interop/` run with it.

pub mod attached;
pub mod flight;
pub mod gcs;
pub mod process;
pub mod proxy;
pub mod python;
