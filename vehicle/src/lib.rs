//! The simulated vehicle: a PX4-like quadrotor in one process.
//!
//! The pure, synchronous core (no sockets, no clocks; time is an argument, every random
//! source seeded), ENU world / FLU body, SI units:
//! - [`model`]: vehicle models as validated JSON data (`crazyflie`, `quad500` built in).
//! - [`dynamics`]: rigid-body physics with motor lag, drag and ground contact, RK4.
//! - [`wind`]: constant wind plus seeded Gauss–Markov gusts.
//! - [`battery`]: charge, voltage and current from the power the rotors draw.
//! - [`control`]: the paper's tracking controller TT (PD + feedforward), differential
//!   flatness, geometric attitude control on SO(3) and the X mixer.

pub mod battery;
pub mod control;
pub mod dynamics;
pub mod model;
pub mod wind;

pub use battery::Battery;
pub use control::{Controller, ControllerConfig, Setpoint};
pub use dynamics::{Quadrotor, State};
pub use model::{ModelError, VehicleModel};
pub use wind::{Wind, WindModel};
