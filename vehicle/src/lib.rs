//! The simulated vehicle: a PX4-like quadrotor in one process.
//!
//! The pure, synchronous core (no sockets, no clocks; time is an argument, every random
//! source seeded), ENU world / FLU body, SI units:
//! - [`model`]: vehicle models as validated JSON data, re-exported from
//!   [`rendezvous_common::model`], where the ground reads them too.
//! - [`dynamics`]: rigid-body physics with motor lag, drag and ground contact, RK4.
//! - [`wind`]: constant wind plus seeded Gauss–Markov gusts.
//! - [`battery`]: charge, voltage and current from the power the rotors draw.
//! - [`control`]: the paper's tracking controller TT (PD + feedforward), differential
//!   flatness, geometric attitude control on SO(3) and the X mixer.
//! - [`nav_commands`]: DO_REPOSITION and DO_CHANGE_SPEED read into the world frame.
//! - [`params`]: the parameter table (PX4 names, PARAM_* semantics, file overrides).
//! - [`autopilot`]: PX4 modes, arming, takeoff/land, land detector, failsafes, the
//!   OFFBOARD setpoint stream.
//! - [`mission`]: the mission protocol and the mission, fence and rally stores.
//! - [`geofence`]: the polygons and circles of the fence items.
//! - [`local_origin`]: the local (EKF) frame of its MAVLink positions, from its boot point:
//!   GPS_GLOBAL_ORIGIN and SET_GPS_GLOBAL_ORIGIN.
//! - [`telemetry`]: stream rates, the messages the vehicle sends.
//! - [`streams`]: the further PX4 streams and PROTOCOL_VERSION; [`set_mode`]: SET_MODE;
//!   [`setpoints`]: global offboard setpoints into the world frame.
//! - [`sim`]: [`Sim`], the one deterministic step `tick(inbox) -> outbox` the shell runs.
//! - [`fuzzing`]: the hostile-input harness the fuzz targets and the tests share.
//!
//! Around it, the thin async shell:
//! - [`shell`]: the UDP links, pacing sim time against the wall clock, shutdown.

pub mod autopilot;
pub mod battery;
pub mod control;
pub mod dynamics;
pub mod fuzzing;
pub mod geofence;
pub mod local_origin;
pub mod mission;
pub mod nav_commands;
pub mod params;
pub mod set_mode;
pub mod setpoints;
pub mod shell;
pub mod sim;
pub mod streams;
pub mod telemetry;
pub mod wind;

/// Vehicle models live in common, where the ground reads them too.
pub use rendezvous_common::model;

pub use battery::Battery;
pub use control::{Controller, ControllerConfig, Setpoint};
pub use dynamics::{Quadrotor, State};
pub use model::{ModelError, VehicleModel};
pub use params::{ParamTable, Settings};
pub use sim::{Destination, Incoming, OutMessage, Outbound, Sim, SimConfig, SimError};
pub use telemetry::GeoOrigin;
pub use wind::{Wind, WindModel};
