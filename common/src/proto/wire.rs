//! Datagram → frames: MAVLink 1 and 2 framing, checked by hand so that nothing the sender
//! puts in a datagram can panic us, and so that frames the mavlink crate cannot decode
//! (unknown enum values, docs/interop.md item 8) still reach us as raw payload bytes.
//!
//! MAVLink 2: `FD len incompat compat seq sys comp msgid[3] payload[len] crc[2] (sig[13])`.
//! MAVLink 1: `FE len seq sys comp msgid payload[len] crc[2]`.
//! The CRC (X.25) covers everything after the magic byte plus the message's CRC_EXTRA, so
//! only messages the dialect knows can be validated; anything else is skipped as garbage.

use std::ops::AddAssign;
use std::panic::{AssertUnwindSafe, catch_unwind};

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, calculate_crc};

/// MAVLink 1 magic byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 magic byte.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompat flag: the frame carries a 13-byte signature.
pub const IFLAG_SIGNED: u8 = 0x01;

/// Magic byte and header, in bytes.
const V1_HEADER_LEN: usize = 6;
const V2_HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;

/// The MAVLink 2 signature trailer, as received (checked with the key by
/// [`crate::signing::SigningState::verify`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signature {
    pub link_id: u8,
    /// 48-bit timestamp in units of 10 µs since 2015-01-01 00:00 UTC.
    pub timestamp_10us: u64,
    pub value: [u8; 6],
}

/// SETUP_SIGNING: its payload is a signing key, never shown.
pub const SETUP_SIGNING_ID: u32 = 256;

/// One CRC-valid frame from a datagram. `Debug` hides the payload of SETUP_SIGNING, which is
/// a key.
#[derive(Clone, PartialEq)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub sequence: u8,
    pub system_id: u8,
    pub component_id: u8,
    pub message_id: u32,
    /// Payload as sent: MAVLink 2 senders trim trailing zeros, so it may be shorter than
    /// the message; readers zero-extend.
    pub payload: Vec<u8>,
    pub signature: Option<Signature>,
    /// The crate's decoding, or `None` when it refuses the payload (unknown enum value).
    pub message: Option<MavMessage>,
    /// The whole frame as received, magic byte to signature: what signature checks hash.
    pub bytes: Vec<u8>,
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("Frame");
        d.field("version", &self.version)
            .field("sequence", &self.sequence)
            .field("system_id", &self.system_id)
            .field("component_id", &self.component_id)
            .field("message_id", &self.message_id)
            .field("signature", &self.signature);
        if self.message_id == SETUP_SIGNING_ID {
            d.field("payload", &"<redacted: a signing key>").finish_non_exhaustive()
        } else {
            d.field("payload", &self.payload)
                .field("message", &self.message)
                .field("bytes", &self.bytes)
                .finish()
        }
    }
}

impl Frame {
    pub fn is_signed(&self) -> bool {
        self.signature.is_some()
    }

    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        }
    }

    /// The frame in the crate's MAVLink 2 form, for `SigningData::verify_signature`.
    /// `None` for MAVLink 1 frames (they cannot be signed).
    pub fn to_v2_raw(&self) -> Option<MAVLinkV2MessageRaw> {
        if self.version != MavlinkVersion::V2 {
            return None;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        // A frame we accepted is at most 10 + 255 + 2 + 13 = 280 bytes, the buffer's size.
        raw.as_mut_slice().get_mut(..self.bytes.len())?.copy_from_slice(&self.bytes);
        Some(raw)
    }
}

/// What [`decode_datagram`] skipped, by reason. `garbage_bytes` counts every byte that is not
/// part of an accepted frame; the other counters count rejected frame candidates (a magic
/// byte that did not start a valid frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames: u64,
    pub garbage_bytes: u64,
    pub bad_crc: u64,
    /// Message id the dialect does not know: its CRC cannot be checked.
    pub unknown_message: u64,
    /// The frame would run past the end of the datagram.
    pub truncated: u64,
    /// MAVLink 2 incompat flags other than SIGNED (a receiver must drop those).
    pub unsupported_flags: u64,
    /// CRC-valid frames the crate could not decode; they are still returned, raw.
    pub undecoded: u64,
}

impl AddAssign for DecodeStats {
    fn add_assign(&mut self, o: Self) {
        self.frames += o.frames;
        self.garbage_bytes += o.garbage_bytes;
        self.bad_crc += o.bad_crc;
        self.unknown_message += o.unknown_message;
        self.truncated += o.truncated;
        self.unsupported_flags += o.unsupported_flags;
        self.undecoded += o.undecoded;
    }
}

/// The frames of one datagram and what was skipped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Datagram {
    pub frames: Vec<Frame>,
    pub stats: DecodeStats,
}

/// Does the common dialect define `message_id` (and so its CRC_EXTRA)?
pub fn is_known_message(message_id: u32) -> bool {
    // `extra_crc` answers 0 for unknown ids, but one real message (COMPONENT_INFORMATION)
    // also has 0, hence the second look-up for that case only.
    MavMessage::extra_crc(message_id) != 0 || MavMessage::default_message_from_id(message_id).is_some()
}

/// Why a magic byte did not start a valid frame.
enum Reject {
    Truncated,
    UnsupportedFlags,
    BadCrc,
    UnknownMessage,
}

impl Reject {
    fn count(self, s: &mut DecodeStats) {
        match self {
            Reject::Truncated => s.truncated += 1,
            Reject::UnsupportedFlags => s.unsupported_flags += 1,
            Reject::BadCrc => s.bad_crc += 1,
            Reject::UnknownMessage => s.unknown_message += 1,
        }
    }
}

/// Splits a datagram into CRC-valid frames, skipping garbage between and around them.
/// Total: any byte sequence gives a result, never a panic.
pub fn decode_datagram(buf: &[u8]) -> Datagram {
    let mut out = Datagram::default();
    let mut i = 0;
    while i < buf.len() {
        let candidate = match buf[i] {
            STX_V2 => parse_v2(&buf[i..]),
            STX_V1 => parse_v1(&buf[i..]),
            _ => {
                out.stats.garbage_bytes += 1;
                i += 1;
                continue;
            }
        };
        match candidate {
            Ok(frame) => {
                i += frame.bytes.len();
                out.stats.frames += 1;
                if frame.message.is_none() {
                    out.stats.undecoded += 1;
                }
                out.frames.push(frame);
            }
            Err(reject) => {
                // The magic byte may have been payload or noise: resynchronise one byte on.
                reject.count(&mut out.stats);
                out.stats.garbage_bytes += 1;
                i += 1;
            }
        }
    }
    out
}

fn parse_v1(b: &[u8]) -> Result<Frame, Reject> {
    if b.len() < V1_HEADER_LEN {
        return Err(Reject::Truncated);
    }
    let len = usize::from(b[1]);
    let total = V1_HEADER_LEN + len + CRC_LEN;
    if b.len() < total {
        return Err(Reject::Truncated);
    }
    let message_id = u32::from(b[5]);
    let Some(frame) = check_and_decode(&b[..total], MavlinkVersion::V1, message_id, V1_HEADER_LEN, len)
    else {
        return Err(reject_crc(message_id));
    };
    Ok(Frame { sequence: b[2], system_id: b[3], component_id: b[4], ..frame })
}

fn parse_v2(b: &[u8]) -> Result<Frame, Reject> {
    if b.len() < V2_HEADER_LEN {
        return Err(Reject::Truncated);
    }
    let len = usize::from(b[1]);
    let incompat = b[2];
    if incompat & !IFLAG_SIGNED != 0 {
        return Err(Reject::UnsupportedFlags);
    }
    let signed = incompat & IFLAG_SIGNED != 0;
    let crc_end = V2_HEADER_LEN + len + CRC_LEN;
    let total = crc_end + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Err(Reject::Truncated);
    }
    let message_id = u32::from_le_bytes([b[7], b[8], b[9], 0]);
    let Some(frame) = check_and_decode(&b[..total], MavlinkVersion::V2, message_id, V2_HEADER_LEN, len)
    else {
        return Err(reject_crc(message_id));
    };
    let signature = signed.then(|| {
        let s = &b[crc_end..total];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&s[1..7]);
        let mut value = [0u8; 6];
        value.copy_from_slice(&s[7..13]);
        Signature { link_id: s[0], timestamp_10us: u64::from_le_bytes(ts), value }
    });
    Ok(Frame { sequence: b[4], system_id: b[5], component_id: b[6], signature, ..frame })
}

fn reject_crc(message_id: u32) -> Reject {
    if is_known_message(message_id) { Reject::BadCrc } else { Reject::UnknownMessage }
}

/// CRC check and crate decode of one candidate; header fields other than the id are
/// filled in by the caller. `None`: unknown message or bad CRC.
fn check_and_decode(
    frame: &[u8],
    version: MavlinkVersion,
    message_id: u32,
    header_len: usize,
    len: usize,
) -> Option<Frame> {
    if !is_known_message(message_id) {
        return None;
    }
    let payload_end = header_len + len;
    let crc = u16::from_le_bytes([frame[payload_end], frame[payload_end + 1]]);
    if crc != calculate_crc(&frame[1..payload_end], MavMessage::extra_crc(message_id)) {
        return None;
    }
    let payload = &frame[header_len..payload_end];
    // The crate's decoders zero-extend short payloads and ignore long ones; a panic in
    // them on hostile input must not take the vehicle down, so it becomes "undecoded".
    let message = catch_unwind(AssertUnwindSafe(|| MavMessage::parse(version, message_id, payload)))
        .ok()
        .and_then(Result::ok);
    Some(Frame {
        version,
        sequence: 0,
        system_id: 0,
        component_id: 0,
        message_id,
        payload: payload.to_vec(),
        signature: None,
        message,
        bytes: frame.to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Px4Mode;
    use mavlink::dialects::common::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavModeFlag, MavState, MavType,
    };
    use proptest::prelude::*;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: Px4Mode::Offboard.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader { system_id: 7, component_id: 190, sequence: seq }
    }

    fn v2(seq: u8, msg: &MavMessage) -> Vec<u8> {
        let mut out = Vec::new();
        mavlink::write_v2_msg(&mut out, header(seq), msg).unwrap();
        out
    }

    fn v1(seq: u8, msg: &MavMessage) -> Vec<u8> {
        let mut out = Vec::new();
        mavlink::write_v1_msg(&mut out, header(seq), msg).unwrap();
        out
    }

    #[test]
    fn one_v2_frame() {
        let bytes = v2(42, &heartbeat());
        let d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1);
        let f = &d.frames[0];
        assert_eq!(
            (f.version, f.sequence, f.system_id, f.component_id, f.message_id),
            (MavlinkVersion::V2, 42, 7, 190, 0)
        );
        assert_eq!(f.message, Some(heartbeat()));
        assert!(!f.is_signed());
        assert_eq!(f.bytes, bytes);
        assert_eq!(d.stats, DecodeStats { frames: 1, ..Default::default() });
    }

    #[test]
    fn one_v1_frame() {
        let bytes = v1(3, &heartbeat());
        assert_eq!(bytes[0], STX_V1);
        let d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1);
        let f = &d.frames[0];
        assert_eq!((f.version, f.sequence, f.system_id, f.component_id), (MavlinkVersion::V1, 3, 7, 190));
        assert_eq!(f.payload.len(), 9, "MAVLink 1 payloads are never trimmed");
        assert_eq!(f.message, Some(heartbeat()));
        assert!(f.to_v2_raw().is_none());
    }

    #[test]
    fn several_frames_with_garbage_between() {
        let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::DEFAULT
        });
        let mut dgram = vec![0x00, 0xFD, 0x01]; // noise, including a lone magic byte
        dgram.extend(v2(1, &heartbeat()));
        dgram.extend([0xFE, 0xFE, 0x55]);
        dgram.extend(v1(2, &cmd));
        dgram.extend(v2(3, &cmd));
        let mut corrupt = v2(4, &heartbeat());
        corrupt[12] ^= 0xFF; // payload byte: CRC no longer matches
        let corrupt_len = corrupt.len() as u64;
        dgram.extend(corrupt);
        dgram.extend(v2(5, &heartbeat()));
        dgram.extend([0xFD, 0x09]); // a header cut off by the end of the datagram
        let d = decode_datagram(&dgram);
        let seqs: Vec<u8> = d.frames.iter().map(|f| f.sequence).collect();
        assert_eq!(seqs, [1, 2, 3, 5]);
        assert_eq!(d.frames[1].message, Some(cmd.clone()));
        assert_eq!(d.frames[2].message, Some(cmd));
        assert_eq!(d.stats.frames, 4);
        // The corrupted frame, plus whatever the noise's magic bytes looked like.
        assert!(d.stats.bad_crc >= 1);
        assert!(d.stats.truncated >= 1);
        let accepted: u64 = d.frames.iter().map(|f| f.bytes.len() as u64).sum();
        assert_eq!(d.stats.garbage_bytes + accepted, dgram.len() as u64);
        assert!(d.stats.garbage_bytes >= 3 + 3 + corrupt_len + 2);
    }

    #[test]
    fn unsupported_incompat_flags_are_dropped() {
        let mut bytes = v2(1, &heartbeat());
        bytes[2] = 0x02; // the crate's 32-bit system id extension; not standard MAVLink
        let d = decode_datagram(&bytes);
        assert!(d.frames.is_empty());
        assert_eq!(d.stats.unsupported_flags, 1);
    }

    #[test]
    fn unknown_message_id_is_skipped() {
        // A well-formed frame with an id the dialect lacks: indistinguishable from noise.
        let mut bytes = vec![0xFD, 1, 0, 0, 0, 1, 1, 0xFF, 0xFF, 0x00, 0x00];
        let crc = calculate_crc(&bytes[1..], 0);
        bytes.extend(crc.to_le_bytes());
        let d = decode_datagram(&bytes);
        assert!(d.frames.is_empty());
        assert_eq!(d.stats.unknown_message, 1);
        assert_eq!(d.stats.garbage_bytes, bytes.len() as u64);
    }

    #[test]
    fn a_setup_signing_frame_never_shows_its_key() {
        use mavlink::dialects::common::SETUP_SIGNING_DATA;
        let key = [0xAB; 32];
        let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            initial_timestamp: 1,
            target_system: 1,
            target_component: 1,
            secret_key: key,
        });
        let d = decode_datagram(&v2(1, &setup));
        assert_eq!(d.frames[0].message, Some(setup));
        let shown = format!("{:?}", d.frames[0]);
        assert!(!shown.contains("171") && !shown.contains("AB") && shown.contains("redacted"), "{shown}");
        assert!(format!("{:?}", decode_datagram(&v2(1, &heartbeat())).frames[0]).contains("HEARTBEAT"));
    }

    #[test]
    fn signed_frame_exposes_its_signature() {
        let key = [7u8; 32];
        let signing = mavlink::SigningData::from_config(mavlink::SigningConfig::new(key, 3, true, false));
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(header(9), &heartbeat());
        signing.sign_message(&mut raw);
        let d = decode_datagram(raw.raw_bytes());
        assert_eq!(d.frames.len(), 1);
        let f = &d.frames[0];
        let sig = f.signature.expect("signed");
        assert_eq!(sig.link_id, 3);
        assert_eq!(sig.value, raw.signature_value());
        assert_eq!(sig.timestamp_10us, raw.signature_timestamp());
        let back = f.to_v2_raw().unwrap();
        let verifier = mavlink::SigningData::from_config(mavlink::SigningConfig::new(key, 0, false, false));
        assert!(verifier.verify_signature(&back));
    }

    /// Every message id the dialect knows.
    fn known_ids() -> &'static [u32] {
        static IDS: std::sync::OnceLock<Vec<u32>> = std::sync::OnceLock::new();
        IDS.get_or_init(|| (0..=u16::MAX as u32).filter(|&id| is_known_message(id)).collect())
    }

    #[test]
    fn known_ids_include_the_ones_we_use() {
        let ids = known_ids();
        for id in [0, 1, 11, 30, 31, 32, 33, 75, 76, 77, 84, 148, 242, 253, 395] {
            assert!(ids.contains(&id), "{id}");
        }
        assert!(!is_known_message(0xFFFF));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let d = decode_datagram(&bytes);
            let accepted: usize = d.frames.iter().map(|f| f.bytes.len()).sum();
            prop_assert_eq!(d.stats.garbage_bytes as usize + accepted, bytes.len());
        }

        /// Magic bytes are rare in random input; bias towards them so headers get parsed.
        #[test]
        fn magic_rich_bytes_never_panic(
            bytes in proptest::collection::vec(prop_oneof![Just(0xFDu8), Just(0xFEu8), any::<u8>()], 0..600)
        ) {
            let _ = decode_datagram(&bytes);
        }

        /// CRC-valid frames with random payloads for every known id exercise the crate's
        /// decoders, which random bytes alone never reach.
        #[test]
        fn valid_crc_random_payload_never_panics(
            index in any::<prop::sample::Index>(),
            payload in proptest::collection::vec(any::<u8>(), 0..=255),
            v1 in any::<bool>(),
        ) {
            let ids = known_ids();
            let id = ids[index.index(ids.len())];
            let mut bytes = if v1 && id < 256 {
                vec![0xFE, payload.len() as u8, 0, 1, 1, id as u8]
            } else {
                let idb = id.to_le_bytes();
                vec![0xFD, payload.len() as u8, 0, 0, 0, 1, 1, idb[0], idb[1], idb[2]]
            };
            bytes.extend(&payload);
            let crc = calculate_crc(&bytes[1..], MavMessage::extra_crc(id));
            bytes.extend(crc.to_le_bytes());
            let d = decode_datagram(&bytes);
            prop_assert_eq!(d.frames.len(), 1);
            prop_assert_eq!(&d.frames[0].payload, &payload);
        }
    }
}
