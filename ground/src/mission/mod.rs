//! Mission executors, pure (events and the clock in, actions out): [`flight`] from connection
//! to landing, [`landing`] for `ground land`, [`clock_sync`] and the [`flight_log`] they keep;
//! [`params`] is how the flight learns (and, attached, sets) each vehicle's limits first.

pub mod clock_sync;
pub mod flight;
pub mod flight_log;
pub mod landing;
pub mod params;
