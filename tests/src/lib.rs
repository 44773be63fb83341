//! Harness for the end-to-end tests (`tests/tests/e2e/`, one test binary).
//!
//! - [`attached`]: the paper's vehicles started by hand behind fault proxies, and the
//!   `ground ... --attach` commands that reach them through the proxies.
//! - [`flight`]: flies planned trajectories with the vehicle's controller and physics in one
//!   process, and measures tracking, and arrival with the ground's own measure.
//! - [`process`]: the project's binaries as child processes on free loopback ports, always
//!   ended; private copies to find a test's processes, generated ring scenarios, a port free
//!   on several loopback addresses at once.
//! - [`gcs`]: a minimal ground control station on our MAVLink link, for talking to them,
//!   speaking through the ground's sans-IO link.
//! - [`proxy`]: a seeded fault-injecting UDP proxy (loss, delay and jitter, duplicates,
//!   reordering, a blackhole per direction) between the ground and one vehicle, loopback only.
//! - [`python`]: a cached venv with pinned PyPI MAVLink tools (pymavlink, ...) and the
//!   interop scripts of `tests/interop/` run with it.
//! - [`rerun_cli`]: the Rerun CLI of the crate's version (from PyPI, cached), and what its
//!   `rrd print` says of a recording.
//! - [`scratch`]: a fresh directory per test, and the report `ground fly` writes there.
//! - [`versus_plan`]: a flown report against its plan: arrivals, spread, tracking.
//! - [`load`]: which tests run alone, the ones that measure rates and timing, and which
//!   run side by side.

pub mod attached;
pub mod flight;
pub mod gcs;
pub mod load;
pub mod process;
pub mod proxy;
pub mod python;
pub mod rerun_cli;
pub mod scratch;
pub mod versus_plan;
