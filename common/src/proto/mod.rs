//! Sans-IO MAVLink helpers: pure functions on bytes and numbers, no sockets, no clocks.
//!
//! - [`mode`]: PX4 custom modes (`custom_mode = main << 16 | sub << 24`) and DO_SET_MODE.
//! - [`mask`]: SET_POSITION_TARGET_LOCAL_NED type masks, read field by field as PX4 reads
//!   them (and the older whole-group reading), and frames LOCAL_NED / BODY_NED.
//! - [`attitude_target`]: SET_ATTITUDE_TARGET, validated (attitude or body rates, thrust).
//! - [`global_setpoint`]: SET_POSITION_TARGET_GLOBAL_INT, validated, altitude references.
//! - [`wire`]: a UDP datagram → CRC-checked MAVLink 1/2 frames, total on any input.
//! - [`command`]: COMMAND_LONG / COMMAND_INT / COMMAND_ACK as raw payloads, for command
//!   numbers the mavlink crate's enum lacks.
//! - [`encode`]: MAVLink 2 framing with sequence counters and a signing hook.
//! - [`build`]: HEARTBEAT (vehicle, GCS) and STATUSTEXT builders.
//! - [`ftp`]: MAVFTP headers in FILE_TRANSFER_PROTOCOL, and the NAK a vehicle without
//!   files answers every request with.
//! - [`target`]: whether a message's target system/component means us.

pub mod attitude_target;
pub mod build;
pub mod command;
pub mod encode;
pub mod ftp;
pub mod global_setpoint;
pub mod mask;
pub mod mode;
pub mod target;
pub mod wire;

pub use attitude_target::{AttitudeCommand, AttitudeTargetError, AttitudeTargetSetpoint};
pub use command::{Command, CommandAck, CommandInt, CommandLong};
pub use encode::{EncodeError, Encoder, FrameSigner, Outgoing, RawMessage, Sequence};
pub use global_setpoint::{AltitudeReference, GlobalPosition, GlobalSetpoint, GlobalSetpointError};
pub use mask::{AxisUse, LocalSetpoint, SetpointFrame, SetpointUse, classify_axes, classify_mask};
pub use mode::{Px4Mode, SetModeRequest, decode_do_set_mode};
pub use target::Address;
pub use wire::{Datagram, DecodeStats, Frame, decode_datagram};
