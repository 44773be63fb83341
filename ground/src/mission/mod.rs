//! Mission executors, pure (events and the clock in, actions out): [`flight`] from connection
//! to landing, [`landing`] for `ground land`, [`clock_sync`] and the [`flight_log`] they keep;
//! [`params`] is how the flight learns (and, attached, sets) each vehicle's limits first;
//! [`overload`] says when the ground no longer keeps up with its flight; [`local_frames`]
//! places each vehicle's local frame in the scenario's world frame.

pub mod clock_sync;
pub mod flight;
pub mod flight_log;
pub mod landing;
pub mod local_frames;
pub mod overload;
pub mod params;
