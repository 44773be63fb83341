//! Harness for the end-to-end tests.
//!
//! - [`flight`]: flies planned trajectories with the vehicle's controller and physics in one
//!   process, and measures tracking and arrival as the ground does.

pub mod flight;
