//! Mission executors, pure (events and the clock in, actions out): [`flight`] from connection
//! to landing, [`landing`] for `ground land`, [`clock_sync`] and the [`flight_log`] they keep.

pub mod clock_sync;
pub mod flight;
pub mod flight_log;
pub mod landing;
