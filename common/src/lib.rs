//! Shared by the rendezvous vehicle and ground.
//!
//! - [`time`]: simulation time as integer nanoseconds, the one clock every message carries.
//! - [`frames`]: ENU/NED world frames and FLU/FRD body frames, the geodetic origin and its
//!   projection, and a vehicle's local frame in the world ([`frames::LocalFrame`]); the only
//!   place conversions between them happen.
//! - [`model`]: vehicle models as validated JSON data (`crazyflie`, `quad500` built in),
//!   standard gravity, and the position controller's default limits.
//! - [`limits`]: the seven position-controller limits a vehicle reports to the ground, as
//!   PX4 parameters (names, units, defaults equal to the model's).
//! - [`proto`]: sans-IO MAVLink helpers: PX4 custom modes, setpoint type masks, datagram
//!   decoding (MAVLink 1 and 2, raw COMMAND_LONG/INT), MAVLink 2 encoding, target filtering.
//! - [`link`]: the async UDP endpoint: a bounded set of peers, each with its own sequence,
//!   MAVLink 1 and 2 in, MAVLink 2 out, optionally signed and checked with [`signing`].
//! - [`px4`]: PX4 SITL's port layout (instance i binds 18570 + i and 14580 + i).
//! - [`process`]: logging and SIGINT/SIGTERM handling, the same in both binaries.
//! - [`signing`]: MAVLink 2 signing: the key (from a hex file), signing sent frames with
//!   strictly increasing timestamps, and refusing unsigned, wrongly signed and replayed
//!   frames, all with time as an argument.

pub mod frames;
pub mod limits;
pub mod link;
pub mod model;
pub mod process;
pub mod proto;
pub mod px4;
pub mod signing;
pub mod time;
