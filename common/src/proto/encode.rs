//! Frames we send: always MAVLink 2 (docs/interop.md item 1), from one (system, component),
//! with a sequence the caller supplies, optionally signed.
//!
//! Framing is the mavlink crate's (`MAVLinkV2MessageRaw`), so signing (item 20) plugs in
//! where the crate expects it: the frame is serialised with the SIGNED flag and handed to a
//! [`FrameSigner`] before its bytes are taken.

use std::fmt;
use std::sync::Arc;

use mavlink::dialects::common::MavMessage;
use mavlink::error::{EncoderError, ParserError};
use mavlink::{Dialect, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningData};
use thiserror::Error;

use super::wire::is_known_message;

/// A MAVLink 8-bit sequence counter: one per (link, receiver), so that each receiver sees
/// consecutive numbers and can count its losses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sequence(u8);

impl Sequence {
    pub const fn starting_at(first: u8) -> Self {
        Sequence(first)
    }

    /// The number the next frame will carry, without using it up.
    pub const fn peek(self) -> u8 {
        self.0
    }

    /// The number to put in the next frame; wraps after 255.
    pub fn next_value(&mut self) -> u8 {
        let s = self.0;
        self.0 = self.0.wrapping_add(1);
        s
    }
}

/// A message given as id and payload bytes: for what the crate's enums cannot express
/// (e.g. a COMMAND_ACK echoing a command number unknown to `MavCmd`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    pub message_id: u32,
    /// Untrimmed payload; the encoder trims trailing zeros as MAVLink 2 senders do.
    pub payload: Vec<u8>,
}

/// Something the [`Encoder`] can frame.
pub trait Outgoing {
    fn message_id(&self) -> u32;
    /// Serialises into `raw` as MAVLink 2 with `header`; with `signed` the SIGNED incompat
    /// flag is set and room left for the signature.
    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError>;
}

impl Outgoing for MavMessage {
    fn message_id(&self) -> u32 {
        Message::message_id(self)
    }

    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError> {
        if signed {
            raw.serialize_message_for_signing(header, self);
        } else {
            raw.serialize_message(header, self);
        }
        Ok(())
    }
}

impl Outgoing for RawMessage {
    fn message_id(&self) -> u32 {
        self.message_id
    }

    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError> {
        if signed {
            raw.serialize_message_with_dialect_for_signing(header, &RawDialect, self)
        } else {
            raw.serialize_message_with_dialect(header, &RawDialect, self)
        }
        .map_err(|e| match e {
            EncoderError::UnknownMessage { id } => EncodeError::UnknownMessage(id),
            other => EncodeError::Crate(other.to_string()),
        })
    }
}

impl Outgoing for super::command::CommandAck {
    fn message_id(&self) -> u32 {
        super::command::COMMAND_ACK_ID
    }

    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError> {
        self.to_raw().serialize_v2(header, signed, raw)
    }
}

impl<T: Outgoing + ?Sized> Outgoing for &T {
    fn message_id(&self) -> u32 {
        (**self).message_id()
    }

    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError> {
        (**self).serialize_v2(header, signed, raw)
    }
}

/// Lets the crate frame a [`RawMessage`]: CRC_EXTRA from the common dialect, payload copied.
struct RawDialect;

impl Dialect for RawDialect {
    type Message = RawMessage;
    type EncodeError = EncoderError;

    fn message_id(&self, message: &RawMessage) -> u32 {
        message.message_id
    }

    fn extra_crc(&self, message_id: u32) -> Option<u8> {
        is_known_message(message_id).then(|| MavMessage::extra_crc(message_id))
    }

    fn decode(&self, _: MavlinkVersion, message_id: u32, _: &[u8]) -> Result<RawMessage, ParserError> {
        // Only used for encoding; decoding is `wire`'s.
        Err(ParserError::UnknownMessage { id: message_id })
    }

    fn encode(&self, _: MavlinkVersion, m: &RawMessage, payload: &mut [u8]) -> Result<usize, EncoderError> {
        let id = m.message_id;
        if !is_known_message(id) {
            return Err(EncoderError::UnknownMessage { id });
        }
        let Some(dst) = payload.get_mut(..m.payload.len()) else {
            return Err(EncoderError::InvalidPayloadSize {
                id,
                maximum: payload.len(),
                actual: m.payload.len(),
            });
        };
        dst.copy_from_slice(&m.payload);
        // MAVLink 2 trimming; the first byte always stays.
        Ok(mavlink::utils::remove_trailing_zeroes(&m.payload))
    }
}

/// Signs a frame serialised with the SIGNED flag: fills link id, timestamp and signature.
pub trait FrameSigner: Send + Sync {
    fn sign(&self, frame: &mut MAVLinkV2MessageRaw);
}

/// The crate's signer. Its timestamps come from the system clock, read inside the crate, and
/// it adds one after every frame, so they increase even within one 10 µs; the links sign
/// with [`crate::signing::SigningState`] instead, which takes the time as an argument and
/// can be switched at run time.
impl FrameSigner for SigningData {
    fn sign(&self, frame: &mut MAVLinkV2MessageRaw) {
        self.sign_message(frame);
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    #[error("message id {0} is not in the common dialect")]
    UnknownMessage(u32),
    #[error("mavlink encoder: {0}")]
    Crate(String),
}

/// Frames messages as MAVLink 2 from one (system, component).
#[derive(Clone)]
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    signer: Option<Arc<dyn FrameSigner>>,
}

impl fmt::Debug for Encoder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Never print signing material.
        f.debug_struct("Encoder")
            .field("system_id", &self.system_id)
            .field("component_id", &self.component_id)
            .field("signed", &self.signer.is_some())
            .finish()
    }
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Encoder { system_id, component_id, signer: None }
    }

    /// Every frame from now on is signed by `signer`.
    pub fn with_signer(mut self, signer: Arc<dyn FrameSigner>) -> Self {
        self.signer = Some(signer);
        self
    }

    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    pub fn component_id(&self) -> u8 {
        self.component_id
    }

    pub fn is_signing(&self) -> bool {
        self.signer.is_some()
    }

    /// The frame's bytes, ready for a datagram; signed if a signer is set.
    pub fn encode(&self, sequence: u8, message: &impl Outgoing) -> Result<Vec<u8>, EncodeError> {
        match &self.signer {
            Some(signer) => self.encode_signed(sequence, message, |raw| signer.sign(raw)),
            None => self.frame(sequence, message, None::<fn(&mut MAVLinkV2MessageRaw)>),
        }
    }

    /// The frame's bytes with the SIGNED flag, `sign` filling link id, timestamp and
    /// signature (for signers that need more than `&self`, such as the time).
    pub fn encode_signed(
        &self,
        sequence: u8,
        message: &impl Outgoing,
        sign: impl FnOnce(&mut MAVLinkV2MessageRaw),
    ) -> Result<Vec<u8>, EncodeError> {
        self.frame(sequence, message, Some(sign))
    }

    fn frame(
        &self,
        sequence: u8,
        message: &impl Outgoing,
        sign: Option<impl FnOnce(&mut MAVLinkV2MessageRaw)>,
    ) -> Result<Vec<u8>, EncodeError> {
        let header =
            MavHeader { system_id: u32::from(self.system_id), component_id: self.component_id, sequence };
        let mut raw = MAVLinkV2MessageRaw::new();
        message.serialize_v2(header, sign.is_some(), &mut raw)?;
        if let Some(sign) = sign {
            sign(&mut raw);
        }
        Ok(raw.raw_bytes().to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::command::{COMMAND_ACK_ID, CommandAck};
    use crate::proto::wire::decode_datagram;
    use mavlink::dialects::common::{COMMAND_ACK_DATA, MavCmd, MavResult, SYSTEM_TIME_DATA};
    use mavlink::{SigningConfig, calculate_crc};

    fn system_time(seq: u32) -> MavMessage {
        MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 1_700_000_000_000_000, time_boot_ms: seq })
    }

    #[test]
    fn sequence_counts_up_and_wraps() {
        let mut s = Sequence::starting_at(254);
        assert_eq!([s.next_value(), s.next_value(), s.next_value()], [254, 255, 0]);
    }

    #[test]
    fn encodes_v2_from_our_ids() {
        let enc = Encoder::new(3, 1);
        let bytes = enc.encode(77, &system_time(5)).unwrap();
        assert_eq!(bytes[0], 0xFD);
        let d = decode_datagram(&bytes);
        let f = &d.frames[0];
        assert_eq!((f.sequence, f.system_id, f.component_id, f.message_id), (77, 3, 1, 2));
        assert_eq!(f.message, Some(system_time(5)));
        // Same bytes as the crate's own writer.
        let mut theirs = Vec::new();
        mavlink::write_v2_msg(
            &mut theirs,
            MavHeader { system_id: 3, component_id: 1, sequence: 77 },
            &system_time(5),
        )
        .unwrap();
        assert_eq!(bytes, theirs);
    }

    #[test]
    fn ack_for_an_unknown_command_is_framed_by_hand_rules() {
        let ack = CommandAck::to_sender(31_999, MavResult::MAV_RESULT_UNSUPPORTED, 255, 190);
        let bytes = Encoder::new(1, 1).encode(0, &ack).unwrap();
        // Independently: header, trimmed payload (nothing trims here: last byte 190), CRC 143.
        let mut want = vec![0xFD, 10, 0, 0, 0, 1, 1, 77, 0, 0, 0xFF, 0x7C, 3, 0, 0, 0, 0, 0, 255, 190];
        want.extend(calculate_crc(&want[1..], 143).to_le_bytes());
        assert_eq!(bytes, want);
        let d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1);
        assert!(d.frames[0].message.is_none(), "MavCmd has no 31999");
        assert_eq!(CommandAck::from_frame(&d.frames[0]), Some(ack));
    }

    #[test]
    fn ack_for_a_known_command_decodes_in_the_crate() {
        let ack = CommandAck::to_sender(400, MavResult::MAV_RESULT_ACCEPTED, 0, 0);
        let bytes = Encoder::new(1, 1).encode(0, &ack).unwrap();
        assert_eq!(bytes[1], 2, "payload trimmed to the command number");
        let d = decode_datagram(&bytes);
        let Some(MavMessage::COMMAND_ACK(a)) = &d.frames[0].message else { panic!() };
        assert_eq!(
            *a,
            COMMAND_ACK_DATA { command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ..COMMAND_ACK_DATA::DEFAULT }
        );
    }

    #[test]
    fn raw_unknown_id_is_an_error() {
        let m = RawMessage { message_id: 0xFFFF, payload: vec![1] };
        assert_eq!(Encoder::new(1, 1).encode(0, &m), Err(EncodeError::UnknownMessage(0xFFFF)));
        let too_long = RawMessage { message_id: COMMAND_ACK_ID, payload: vec![1; 300] };
        assert!(matches!(Encoder::new(1, 1).encode(0, &too_long), Err(EncodeError::Crate(_))));
    }

    #[test]
    fn signer_plugs_in() {
        let key = [42u8; 32];
        let signer = Arc::new(SigningData::from_config(SigningConfig::new(key, 2, true, false)));
        let enc = Encoder::new(1, 1).with_signer(signer);
        assert!(format!("{enc:?}").contains("signed: true"));
        let verifier = SigningData::from_config(SigningConfig::new(key, 0, false, false));
        for (i, bytes) in [
            enc.encode(0, &system_time(1)).unwrap(),
            enc.encode(1, &CommandAck::to_sender(400, MavResult::MAV_RESULT_ACCEPTED, 255, 190)).unwrap(),
        ]
        .iter()
        .enumerate()
        {
            assert_eq!(bytes[2] & 0x01, 0x01, "frame {i} has the SIGNED flag");
            let d = decode_datagram(bytes);
            let f = &d.frames[0];
            assert_eq!(f.signature.map(|s| s.link_id), Some(2));
            assert!(verifier.verify_signature(&f.to_v2_raw().unwrap()), "frame {i}");
        }
    }
}
