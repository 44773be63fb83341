//! Shared by the rendezvous vehicle and ground.
//!
//! - [`time`]: simulation time as integer nanoseconds, the one clock every message carries.
//! - [`frames`]: ENU/NED world frames and FLU/FRD body frames; the only place conversions
//!   between them happen.

pub mod frames;
pub mod time;
