//! COMMAND_LONG, COMMAND_INT and COMMAND_ACK read and written as raw payloads.
//!
//! The mavlink crate refuses a whole message whose `command` is not in its `MavCmd` enum,
//! yet docs/interop.md item 8 wants every command acknowledged (unknown ones UNSUPPORTED) with
//! the command number echoed. So commands are parsed here from payload bytes with `command`
//! as a plain `u16`, and acks are built the same way. Field order on the wire is the XML
//! order sorted by type size (stable), extensions last in XML order; MAVLink 2 senders trim
//! trailing zero bytes, which readers restore.

use mavlink::dialects::common::MavResult;

use super::encode::RawMessage;
use super::wire::Frame;

pub const COMMAND_INT_ID: u32 = 75;
pub const COMMAND_LONG_ID: u32 = 76;
pub const COMMAND_ACK_ID: u32 = 77;

/// Copies `payload` into a zeroed buffer of the message's length: the MAVLink 2 rule for
/// trimmed payloads; bytes past the length (newer extensions) are ignored.
fn zero_extended<const N: usize>(payload: &[u8]) -> [u8; N] {
    let mut buf = [0u8; N];
    let n = payload.len().min(N);
    buf[..n].copy_from_slice(&payload[..n]);
    buf
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn i32_at(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// COMMAND_LONG (76). Wire: param1..7 f32 @0..28, command u16 @28, target_system @30,
/// target_component @31, confirmation @32.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLong {
    pub target_system: u8,
    pub target_component: u8,
    /// `MAV_CMD` number, known to the crate or not.
    pub command: u16,
    /// 0 on first transmission, incremented on each resend.
    pub confirmation: u8,
    /// param1..param7.
    pub params: [f32; 7],
}

impl CommandLong {
    pub const ENCODED_LEN: usize = 33;

    /// Never fails: a short payload is zero-extended, as MAVLink 2 prescribes.
    pub fn parse(payload: &[u8]) -> Self {
        let b: [u8; Self::ENCODED_LEN] = zero_extended(payload);
        CommandLong {
            params: std::array::from_fn(|i| f32_at(&b, 4 * i)),
            command: u16_at(&b, 28),
            target_system: b[30],
            target_component: b[31],
            confirmation: b[32],
        }
    }

    /// The untrimmed payload.
    pub fn to_payload(&self) -> [u8; Self::ENCODED_LEN] {
        let mut b = [0u8; Self::ENCODED_LEN];
        for (i, p) in self.params.iter().enumerate() {
            b[4 * i..4 * i + 4].copy_from_slice(&p.to_le_bytes());
        }
        b[28..30].copy_from_slice(&self.command.to_le_bytes());
        b[30] = self.target_system;
        b[31] = self.target_component;
        b[32] = self.confirmation;
        b
    }

    pub fn to_raw(&self) -> RawMessage {
        RawMessage { message_id: COMMAND_LONG_ID, payload: self.to_payload().to_vec() }
    }
}

/// COMMAND_INT (75). Wire: param1..4 f32 @0..16, x i32 @16, y i32 @20, z f32 @24,
/// command u16 @28, target_system @30, target_component @31, frame @32, current @33,
/// autocontinue @34.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandInt {
    pub target_system: u8,
    pub target_component: u8,
    /// `MAV_FRAME` of x, y, z, as a number.
    pub frame: u8,
    pub command: u16,
    pub current: u8,
    pub autocontinue: u8,
    /// param1..param4.
    pub params: [f32; 4],
    /// param5: latitude [1e-7 deg] in global frames, x [1e-4 m] in local ones.
    pub x: i32,
    /// param6: longitude [1e-7 deg] in global frames, y [1e-4 m] in local ones.
    pub y: i32,
    /// param7: altitude or z, in metres.
    pub z: f32,
}

impl CommandInt {
    pub const ENCODED_LEN: usize = 35;

    /// Never fails: a short payload is zero-extended, as MAVLink 2 prescribes.
    pub fn parse(payload: &[u8]) -> Self {
        let b: [u8; Self::ENCODED_LEN] = zero_extended(payload);
        CommandInt {
            params: std::array::from_fn(|i| f32_at(&b, 4 * i)),
            x: i32_at(&b, 16),
            y: i32_at(&b, 20),
            z: f32_at(&b, 24),
            command: u16_at(&b, 28),
            target_system: b[30],
            target_component: b[31],
            frame: b[32],
            current: b[33],
            autocontinue: b[34],
        }
    }

    /// The untrimmed payload.
    pub fn to_payload(&self) -> [u8; Self::ENCODED_LEN] {
        let mut b = [0u8; Self::ENCODED_LEN];
        for (i, p) in self.params.iter().enumerate() {
            b[4 * i..4 * i + 4].copy_from_slice(&p.to_le_bytes());
        }
        b[16..20].copy_from_slice(&self.x.to_le_bytes());
        b[20..24].copy_from_slice(&self.y.to_le_bytes());
        b[24..28].copy_from_slice(&self.z.to_le_bytes());
        b[28..30].copy_from_slice(&self.command.to_le_bytes());
        b[30] = self.target_system;
        b[31] = self.target_component;
        b[32] = self.frame;
        b[33] = self.current;
        b[34] = self.autocontinue;
        b
    }
}

/// A command, however it was sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Long(CommandLong),
    Int(CommandInt),
}

impl Command {
    /// The command a frame carries, if it is a COMMAND_LONG or COMMAND_INT. Read every
    /// command this way, decoded by the crate or not, so known and unknown ones take one path.
    pub fn from_frame(frame: &Frame) -> Option<Command> {
        match frame.message_id {
            COMMAND_LONG_ID => Some(Command::Long(CommandLong::parse(&frame.payload))),
            COMMAND_INT_ID => Some(Command::Int(CommandInt::parse(&frame.payload))),
            _ => None,
        }
    }

    pub fn command(&self) -> u16 {
        match self {
            Command::Long(c) => c.command,
            Command::Int(c) => c.command,
        }
    }

    pub fn target_system(&self) -> u8 {
        match self {
            Command::Long(c) => c.target_system,
            Command::Int(c) => c.target_system,
        }
    }

    pub fn target_component(&self) -> u8 {
        match self {
            Command::Long(c) => c.target_component,
            Command::Int(c) => c.target_component,
        }
    }

    /// COMMAND_INT has no confirmation field: 0.
    pub fn confirmation(&self) -> u8 {
        match self {
            Command::Long(c) => c.confirmation,
            Command::Int(_) => 0,
        }
    }

    /// param1..param4, the part both forms share as floats; param5..7 differ in type and
    /// scaling (see [`CommandInt::x`]), so callers match on the variant for them.
    pub fn params_1_to_4(&self) -> [f32; 4] {
        match self {
            Command::Long(c) => [c.params[0], c.params[1], c.params[2], c.params[3]],
            Command::Int(c) => c.params,
        }
    }
}

/// COMMAND_ACK (77). Wire: command u16 @0, result u8 @2, then extensions progress u8 @3,
/// result_param2 i32 @4, target_system @8, target_component @9.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandAck {
    pub command: u16,
    /// `MAV_RESULT` as a number.
    pub result: u8,
    /// [%] while IN_PROGRESS; 0 otherwise.
    pub progress: u8,
    pub result_param2: i32,
    /// The system and component that sent the command.
    pub target_system: u8,
    pub target_component: u8,
}

impl CommandAck {
    pub const ENCODED_LEN: usize = 10;

    /// The ack for a command received in `frame`: echoes the command number and addresses
    /// the frame's sender (its header, not the command's target fields).
    pub fn reply(frame: &Frame, command: &Command, result: MavResult) -> Self {
        Self::to_sender(command.command(), result, frame.system_id, frame.component_id)
    }

    pub fn to_sender(command: u16, result: MavResult, sender_system: u8, sender_component: u8) -> Self {
        CommandAck {
            command,
            result: result as u8,
            progress: 0,
            result_param2: 0,
            target_system: sender_system,
            target_component: sender_component,
        }
    }

    /// For the receiving side (the ground): acks of commands the crate does not know.
    pub fn parse(payload: &[u8]) -> Self {
        let b: [u8; Self::ENCODED_LEN] = zero_extended(payload);
        CommandAck {
            command: u16_at(&b, 0),
            result: b[2],
            progress: b[3],
            result_param2: i32_at(&b, 4),
            target_system: b[8],
            target_component: b[9],
        }
    }

    pub fn from_frame(frame: &Frame) -> Option<Self> {
        (frame.message_id == COMMAND_ACK_ID).then(|| Self::parse(&frame.payload))
    }

    /// The untrimmed payload (the encoder trims it).
    pub fn to_payload(&self) -> [u8; Self::ENCODED_LEN] {
        let mut b = [0u8; Self::ENCODED_LEN];
        b[0..2].copy_from_slice(&self.command.to_le_bytes());
        b[2] = self.result;
        b[3] = self.progress;
        b[4..8].copy_from_slice(&self.result_param2.to_le_bytes());
        b[8] = self.target_system;
        b[9] = self.target_component;
        b
    }

    pub fn to_raw(&self) -> RawMessage {
        RawMessage { message_id: COMMAND_ACK_ID, payload: self.to_payload().to_vec() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::wire::decode_datagram;
    use mavlink::dialects::common::{
        COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage,
    };
    use mavlink::{MavHeader, MavlinkVersion, Message, calculate_crc};

    fn frame_of(msg: &MavMessage) -> Frame {
        let mut bytes = Vec::new();
        mavlink::write_v2_msg(&mut bytes, MavHeader { system_id: 255, component_id: 190, sequence: 0 }, msg)
            .unwrap();
        let mut d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1);
        d.frames.remove(0)
    }

    #[test]
    fn command_long_matches_the_crate_encoder() {
        let cases = [
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0),
            (MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2),
            (MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 2.5], 0),
            (MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1),
            (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, -1.5], 0),
        ];
        for (cmd, p, confirmation) in cases {
            let data = COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command: cmd,
                target_system: 3,
                target_component: 1,
                confirmation,
            };
            let frame = frame_of(&MavMessage::COMMAND_LONG(data.clone()));
            let Some(Command::Long(c)) = Command::from_frame(&frame) else { panic!("not a command") };
            assert_eq!(c.command, cmd as u16);
            assert_eq!((c.target_system, c.target_component, c.confirmation), (3, 1, confirmation));
            for (got, want) in c.params.iter().zip(p) {
                assert_eq!(got.to_bits(), want.to_bits());
            }
            // And back: our bytes are the crate's bytes.
            let mut crate_bytes = [0u8; 255];
            let n = MavMessage::COMMAND_LONG(data).ser(MavlinkVersion::V1, &mut crate_bytes);
            assert_eq!(&c.to_payload()[..], &crate_bytes[..n]);
        }
    }

    #[test]
    fn command_int_matches_the_crate_encoder() {
        let data = COMMAND_INT_DATA {
            param1: 1.5,
            param2: -2.0,
            param3: 3.0,
            param4: f32::NAN,
            x: 473_977_420,
            y: -85_455_940,
            z: 488.5,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 2,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 1,
        };
        let frame = frame_of(&MavMessage::COMMAND_INT(data.clone()));
        let Some(Command::Int(c)) = Command::from_frame(&frame) else { panic!("not a command") };
        assert_eq!(c.command, 192);
        assert_eq!((c.x, c.y, c.z), (473_977_420, -85_455_940, 488.5));
        assert_eq!(
            (c.target_system, c.target_component, c.frame, c.current, c.autocontinue),
            (2, 1, 3, 0, 1)
        );
        assert_eq!(&c.params[..3], &[1.5, -2.0, 3.0]);
        assert!(c.params[3].is_nan());
        let mut crate_bytes = [0u8; 255];
        let n = MavMessage::COMMAND_INT(data).ser(MavlinkVersion::V1, &mut crate_bytes);
        assert_eq!(&c.to_payload()[..], &crate_bytes[..n]);
        let cmd = Command::Int(c);
        assert_eq!(
            (cmd.command(), cmd.target_system(), cmd.target_component(), cmd.confirmation()),
            (192, 2, 1, 0)
        );
    }

    /// A COMMAND_LONG framed by hand (no crate encoder), with a command the crate's enum
    /// lacks: the crate refuses to decode it, we still read it.
    #[test]
    fn unknown_command_from_a_hand_built_frame() {
        let mut payload = Vec::new();
        for p in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0] {
            payload.extend(p.to_le_bytes());
        }
        payload.extend(31_999u16.to_le_bytes());
        payload.extend([1, 1, 4]); // target system, component, confirmation
        let mut bytes = vec![0xFD, payload.len() as u8, 0, 0, 17, 255, 190, 76, 0, 0];
        bytes.extend(&payload);
        bytes.extend(calculate_crc(&bytes[1..], 152).to_le_bytes());

        let d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1);
        let f = &d.frames[0];
        assert!(f.message.is_none(), "the crate cannot decode MAV_CMD 31999");
        assert_eq!(d.stats.undecoded, 1);
        let Some(Command::Long(c)) = Command::from_frame(f) else { panic!() };
        assert_eq!(c.command, 31_999);
        assert_eq!(c.params, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert_eq!((c.target_system, c.target_component, c.confirmation), (1, 1, 4));
        assert_eq!((f.sequence, f.system_id, f.component_id), (17, 255, 190));

        let ack = CommandAck::reply(f, &Command::Long(c), MavResult::MAV_RESULT_UNSUPPORTED);
        assert_eq!(ack.to_payload(), [0xFF, 0x7C, 3, 0, 0, 0, 0, 0, 255, 190]);
    }

    #[test]
    fn trimmed_payloads_are_zero_extended() {
        // ARM with every trailing field zero: MAVLink 2 trims it to param1 alone.
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            ..COMMAND_LONG_DATA::DEFAULT
        });
        let frame = frame_of(&msg);
        assert!(frame.payload.len() < CommandLong::ENCODED_LEN);
        let c = CommandLong::parse(&frame.payload);
        assert_eq!((c.command, c.target_system, c.target_component, c.confirmation), (400, 0, 0, 0));
        assert_eq!(c.params, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // Every prefix of a full payload reads as the payload with its tail zeroed.
        let full = CommandLong {
            target_system: 9,
            target_component: 8,
            command: 0xBEEF,
            confirmation: 7,
            params: [1.0; 7],
        }
        .to_payload();
        for n in 0..=full.len() {
            let mut want = [0u8; CommandLong::ENCODED_LEN];
            want[..n].copy_from_slice(&full[..n]);
            assert_eq!(CommandLong::parse(&full[..n]).to_payload(), want);
        }
        assert_eq!(CommandInt::parse(&[]).command, 0);
        assert_eq!(CommandAck::parse(&[0x90, 0x01]).command, 400);
        // Longer payloads (future extensions) are read up to our length.
        let mut long = full.to_vec();
        long.extend([1, 2, 3]);
        assert_eq!(CommandLong::parse(&long).to_payload(), full);
    }

    #[test]
    fn ack_layout_matches_the_crate() {
        let ack = CommandAck {
            command: 400,
            result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED as u8,
            progress: 50,
            result_param2: -7,
            target_system: 255,
            target_component: 190,
        };
        let data = COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            progress: 50,
            result_param2: -7,
            target_system: 255,
            target_component: 190,
        };
        let mut crate_bytes = [0u8; 255];
        let n = MavMessage::COMMAND_ACK(data.clone()).ser(MavlinkVersion::V2, &mut crate_bytes);
        assert_eq!(&ack.to_payload()[..n], &crate_bytes[..n]);
        let frame = frame_of(&MavMessage::COMMAND_ACK(data));
        assert_eq!(CommandAck::from_frame(&frame), Some(ack));
    }
}
