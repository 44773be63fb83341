//! MAVLink 2 message signing (docs/interop.md item 20): the secret key, signing what we send
//! and checking what we receive.
//!
//! A signed frame carries link id, a 48-bit timestamp (10 µs units since 2015-01-01 00:00
//! UTC) and the first 6 bytes of SHA-256(key ‖ frame ‖ link id ‖ timestamp); the hash is the
//! mavlink crate's ([`MAVLinkV2MessageRaw::calculate_signature`]). The rules around it are
//! ours, pure, with time as an argument ([`SigningState`]):
//!
//! - sending: every timestamp is above the previous one, even for frames sent within the
//!   same 10 µs, and never below the wall clock or any timestamp accepted from others;
//! - receiving: an unsigned frame, a wrong signature, a timestamp not newer than the last
//!   one accepted on that (link id, system, component) stream, or a first timestamp of a new
//!   stream more than a minute behind our own, is refused and counted by reason.
//!
//! The key never leaves this module in readable form: its `Debug` says `<redacted>`, errors
//! name the key file and what is wrong with it, never the digits.
//!
//! The shells share one [`SharedSigning`] between all the links of a system (as PX4 and
//! ArduPilot share their signing streams across channels), so that a frame captured on one
//! link cannot be replayed on another, and read the wall clock with
//! [`system_timestamp_10us`].

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, SystemTime};

use mavlink::{MAVLinkV2MessageRaw, MavlinkVersion};
use serde::Serialize;
use thiserror::Error;

use crate::proto::wire::Frame;

/// Bytes in a signing key.
pub const KEY_LEN: usize = 32;
/// The signing epoch, 2015-01-01 00:00:00 UTC, in seconds since the Unix epoch.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// The largest 48-bit timestamp. [10 µs]
pub const MAX_TIMESTAMP_10US: u64 = (1 << 48) - 1;
/// A new stream's first timestamp may lag our own by this much (the MAVLink spec's one
/// minute). [10 µs]
pub const NEW_STREAM_MAX_LAG_10US: u64 = 60 * 100_000;
/// Streams remembered at once; beyond this the one heard least recently goes. Only validly
/// signed frames create streams, so only a key holder can fill the table.
pub const MAX_STREAMS: usize = 256;

/// A 32-byte MAVLink 2 signing key. `Debug` never shows it.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; KEY_LEN]);

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

/// Why text is not a key. Positions count the hex digits, so no key material is shown.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    #[error("expected 64 hex digits (32 bytes), found {digits}")]
    Length { digits: usize },
    #[error("character {position} (after skipping whitespace) is not a hex digit")]
    NotHex { position: usize },
    #[error("the key is all zeros, which means \"signing off\" in SETUP_SIGNING; make a random one")]
    AllZero,
}

/// A key file that cannot be used, naming the file.
#[derive(Debug, Error)]
pub enum KeyFileError {
    #[error("signing key file {}: cannot read it", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("signing key file {}", path.display())]
    Invalid { path: PathBuf, source: KeyError },
}

impl SigningKey {
    pub const fn from_bytes(bytes: [u8; KEY_LEN]) -> Self {
        SigningKey(bytes)
    }

    /// 64 hex digits, upper or lower case; whitespace anywhere (line breaks, spaces between
    /// groups) is skipped. All zeros is refused: SETUP_SIGNING uses it for "off".
    pub fn from_hex(text: &str) -> Result<Self, KeyError> {
        let digits: Vec<char> = text.chars().filter(|c| !c.is_whitespace()).collect();
        if let Some(position) = digits.iter().position(|c| !c.is_ascii_hexdigit()) {
            return Err(KeyError::NotHex { position: position + 1 });
        }
        if digits.len() != 2 * KEY_LEN {
            return Err(KeyError::Length { digits: digits.len() });
        }
        let mut bytes = [0u8; KEY_LEN];
        for (byte, pair) in bytes.iter_mut().zip(digits.chunks_exact(2)) {
            let nibble = |c: char| c.to_digit(16).unwrap_or(0) as u8; // checked above
            *byte = nibble(pair[0]) << 4 | nibble(pair[1]);
        }
        let key = SigningKey(bytes);
        if key.is_all_zero() { Err(KeyError::AllZero) } else { Ok(key) }
    }

    /// Reads a key file (see [`SigningKey::from_hex`]); the error names the file.
    pub fn read_file(path: &Path) -> Result<Self, KeyFileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| KeyFileError::Read { path: path.into(), source })?;
        SigningKey::from_hex(&text).map_err(|source| KeyFileError::Invalid { path: path.into(), source })
    }

    pub fn as_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    pub fn is_all_zero(&self) -> bool {
        self.0.iter().all(|b| *b == 0)
    }
}

/// Signing timestamp for a time since the Unix epoch; 0 before 2015, saturating at 48 bits.
pub fn timestamp_10us_from_unix(since_unix_epoch: Duration) -> u64 {
    let since_2015_us =
        since_unix_epoch.as_micros().saturating_sub(u128::from(SIGNING_EPOCH_UNIX_S) * 1_000_000);
    u64::try_from(since_2015_us / 10).unwrap_or(u64::MAX).min(MAX_TIMESTAMP_10US)
}

/// The wall clock as a signing timestamp: the one clock read of this module, for the shells.
pub fn system_timestamp_10us() -> u64 {
    timestamp_10us_from_unix(SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).unwrap_or_default())
}

/// Why a received frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Not signed (MAVLink 1 frames never are).
    Unsigned,
    /// Signed, but not with our key (or altered on the way).
    BadSignature,
    /// Validly signed, but its timestamp is not newer than the last one accepted on its
    /// stream: a replay (or a duplicate).
    Replayed,
    /// Validly signed, first of its stream, but more than a minute older than our time.
    StaleNewStream,
}

impl Rejection {
    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::Unsigned => "unsigned",
            Rejection::BadSignature => "bad signature",
            Rejection::Replayed => "replayed",
            Rejection::StaleNewStream => "stale new stream",
        }
    }
}

/// What the signature checks did, by outcome; they only grow.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SigningStats {
    pub accepted: u64,
    pub unsigned: u64,
    pub bad_signature: u64,
    pub replayed: u64,
    pub stale_new_stream: u64,
}

impl SigningStats {
    pub fn count(&mut self, outcome: Result<(), Rejection>) {
        match outcome {
            Ok(()) => self.accepted += 1,
            Err(Rejection::Unsigned) => self.unsigned += 1,
            Err(Rejection::BadSignature) => self.bad_signature += 1,
            Err(Rejection::Replayed) => self.replayed += 1,
            Err(Rejection::StaleNewStream) => self.stale_new_stream += 1,
        }
    }

    /// Every refused frame, whatever the reason.
    pub fn rejected(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replayed + self.stale_new_stream
    }
}

impl std::ops::AddAssign for SigningStats {
    fn add_assign(&mut self, o: Self) {
        self.accepted += o.accepted;
        self.unsigned += o.unsigned;
        self.bad_signature += o.bad_signature;
        self.replayed += o.replayed;
        self.stale_new_stream += o.stale_new_stream;
    }
}

/// (link id, system id, component id): whose timestamps must grow.
type StreamKey = (u8, u8, u8);

/// The key, our timestamp and the streams heard: everything signing decides, without a clock.
#[derive(Clone)]
pub struct SigningState {
    key: SigningKey,
    /// The largest timestamp sent or accepted so far. [10 µs]
    timestamp_10us: u64,
    /// Last accepted timestamp per stream. [10 µs]
    streams: HashMap<StreamKey, u64>,
}

impl fmt::Debug for SigningState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SigningState")
            .field("key", &self.key)
            .field("timestamp_10us", &self.timestamp_10us)
            .field("streams", &self.streams.len())
            .finish()
    }
}

impl SigningState {
    /// `initial_timestamp_10us`: no frame sent will carry less (SETUP_SIGNING's
    /// `initial_timestamp`; 0 for "the clock decides").
    pub fn new(key: SigningKey, initial_timestamp_10us: u64) -> Self {
        SigningState {
            key,
            timestamp_10us: initial_timestamp_10us.min(MAX_TIMESTAMP_10US),
            streams: HashMap::new(),
        }
    }

    /// The largest timestamp sent or accepted so far. [10 µs]
    pub fn timestamp_10us(&self) -> u64 {
        self.timestamp_10us
    }

    /// Checks a received frame at wall time `now_10us`; an accepted frame advances its
    /// stream, a refused one changes nothing.
    pub fn verify(&mut self, frame: &Frame, now_10us: u64) -> Result<(), Rejection> {
        let Some(signature) = frame.signature.filter(|_| frame.version == MavlinkVersion::V2) else {
            return Err(Rejection::Unsigned);
        };
        let raw = frame.to_v2_raw().ok_or(Rejection::Unsigned)?;
        let mut expected = [0u8; 6];
        raw.calculate_signature(self.key.as_bytes(), &mut expected);
        if expected != signature.value {
            return Err(Rejection::BadSignature);
        }
        self.timestamp_10us = self.timestamp_10us.max(now_10us.min(MAX_TIMESTAMP_10US));
        let stream = (signature.link_id, frame.system_id, frame.component_id);
        let timestamp = signature.timestamp_10us;
        match self.streams.get(&stream) {
            Some(&last) if timestamp <= last => return Err(Rejection::Replayed),
            Some(_) => {}
            None if timestamp.saturating_add(NEW_STREAM_MAX_LAG_10US) < self.timestamp_10us => {
                return Err(Rejection::StaleNewStream);
            }
            None => {
                if self.streams.len() >= MAX_STREAMS
                    && let Some(oldest) = self.streams.iter().min_by_key(|(_, t)| **t).map(|(k, _)| *k)
                {
                    self.streams.remove(&oldest);
                }
            }
        }
        self.streams.insert(stream, timestamp);
        self.timestamp_10us = self.timestamp_10us.max(timestamp);
        Ok(())
    }

    /// Signs a frame serialised with the SIGNED flag (`serialize_message_for_signing`) at
    /// wall time `now_10us`: link id, a timestamp above every earlier one, signature.
    pub fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw, link_id: u8, now_10us: u64) {
        let timestamp = self.timestamp_10us.saturating_add(1).max(now_10us).min(MAX_TIMESTAMP_10US);
        self.timestamp_10us = timestamp;
        *raw.signature_link_id_mut() = link_id;
        raw.signature_timestamp_bytes_mut().copy_from_slice(&timestamp.to_le_bytes()[..6]);
        let mut value = [0u8; 6];
        raw.calculate_signature(self.key.as_bytes(), &mut value);
        raw.signature_value_mut().copy_from_slice(&value);
    }
}

/// Signing shared by every link of one system, switchable at run time (SETUP_SIGNING):
/// `None` inside means signing is off. Clones share the state.
#[derive(Clone, Default)]
pub struct SharedSigning(Arc<Mutex<Option<SigningState>>>);

impl fmt::Debug for SharedSigning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SharedSigning").field("on", &self.is_on()).finish()
    }
}

impl SharedSigning {
    /// Signing on with `key` (timestamps from the clock), or off.
    pub fn new(key: Option<SigningKey>) -> Self {
        SharedSigning(Arc::new(Mutex::new(key.map(|k| SigningState::new(k, 0)))))
    }

    /// A new key, or off with `None`. Timestamps never go back, and the streams heard are
    /// kept from one key to the next (a frame captured before a re-keying with the same key
    /// stays a replay).
    pub fn set_key(&self, key: Option<SigningKey>, initial_timestamp_10us: u64) {
        let mut state = self.lock();
        let floor = state.as_ref().map_or(0, SigningState::timestamp_10us).max(initial_timestamp_10us);
        let streams = state.take().map(|old| old.streams).unwrap_or_default();
        *state = key.map(|k| SigningState { streams, ..SigningState::new(k, floor) });
    }

    pub fn is_on(&self) -> bool {
        self.lock().is_some()
    }

    /// The state under the lock, `None` when signing is off. Keep `f` short and clock-free.
    pub fn with_state<R>(&self, f: impl FnOnce(Option<&mut SigningState>) -> R) -> R {
        f(self.lock().as_mut())
    }

    fn lock(&self) -> MutexGuard<'_, Option<SigningState>> {
        // Nothing panics under this lock; a poisoned one still holds a consistent state.
        self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::wire::decode_datagram;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};
    use mavlink::{MavHeader, Message, SigningConfig, SigningData};

    const KEY_HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";
    /// 2026-01-01 00:00 UTC as a signing timestamp: 11 years (with 3 leap days) after 2015.
    const NOW: u64 = (11 * 365 + 3) * 86_400 * 100_000;

    fn key() -> SigningKey {
        SigningKey::from_hex(KEY_HEX).unwrap()
    }

    fn header(system_id: u8, sequence: u8) -> MavHeader {
        MavHeader { system_id: u32::from(system_id), component_id: 190, sequence }
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    /// A heartbeat from `system_id` signed by `state` at `now`.
    fn signed_by(state: &mut SigningState, system_id: u8, link_id: u8, now: u64) -> Frame {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(header(system_id, 0), &heartbeat());
        state.sign(&mut raw, link_id, now);
        decode_datagram(raw.raw_bytes()).frames.remove(0)
    }

    /// A heartbeat signed by the mavlink crate's own signer (timestamps from its clock).
    fn signed_by_crate(key: [u8; 32], link_id: u8) -> Frame {
        let signer = SigningData::from_config(SigningConfig::new(key, link_id, true, false));
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(header(9, 0), &heartbeat());
        signer.sign_message(&mut raw);
        decode_datagram(raw.raw_bytes()).frames.remove(0)
    }

    #[test]
    fn key_from_hex_tolerates_whitespace_and_case() {
        let spaced = "00010203 04050607 08090A0B 0C0D0E0F\n10111213 14151617 18191a1b 1c1d1e1f\n";
        assert_eq!(SigningKey::from_hex(spaced).unwrap(), key());
        assert_eq!(key().as_bytes()[31], 0x1f);
        assert_eq!(SigningKey::from_hex(&KEY_HEX[..62]), Err(KeyError::Length { digits: 62 }));
        assert_eq!(SigningKey::from_hex(&format!("{KEY_HEX}00")), Err(KeyError::Length { digits: 66 }));
        assert_eq!(SigningKey::from_hex(&KEY_HEX.replace('a', "g")), Err(KeyError::NotHex { position: 22 }));
        assert_eq!(SigningKey::from_hex(&"0".repeat(64)), Err(KeyError::AllZero));
    }

    #[test]
    fn the_key_is_never_printed() {
        let k = key();
        let shown =
            format!("{k:?} {:?} {:?}", SigningState::new(k.clone(), 0), SharedSigning::new(Some(k.clone())));
        assert!(!shown.contains("0102") && !shown.contains("[0, 1"), "{shown}");
        assert!(shown.contains("<redacted>") && shown.contains("on: true"), "{shown}");
    }

    #[test]
    fn key_file_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("rendezvous-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.key");
        std::fs::write(&good, format!("{KEY_HEX}\n")).unwrap();
        assert_eq!(SigningKey::read_file(&good).unwrap(), key());
        let short = dir.join("short.key");
        std::fs::write(&short, "abcd").unwrap();
        // The file in the error, what is wrong in its source (anyhow's `{:#}` shows both).
        let chain = |e: KeyFileError| format!("{e}: {}", std::error::Error::source(&e).unwrap());
        let err = chain(SigningKey::read_file(&short).unwrap_err());
        assert!(err.contains("short.key") && err.contains("found 4"), "{err}");
        let missing = dir.join("missing.key");
        let err = chain(SigningKey::read_file(&missing).unwrap_err());
        assert!(err.contains("missing.key: cannot read it: No such file"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn timestamps_count_10us_from_2015() {
        assert_eq!(timestamp_10us_from_unix(Duration::from_secs(SIGNING_EPOCH_UNIX_S)), 0);
        assert_eq!(
            timestamp_10us_from_unix(Duration::from_secs(SIGNING_EPOCH_UNIX_S) + Duration::from_micros(25)),
            2
        );
        assert_eq!(timestamp_10us_from_unix(Duration::from_secs(1)), 0, "before 2015");
        // 2026-01-01 00:00:00 UTC is Unix time 1 767 225 600.
        assert_eq!(timestamp_10us_from_unix(Duration::from_secs(1_767_225_600)), NOW);
        assert!(system_timestamp_10us() > NOW);
    }

    #[test]
    fn a_frame_signed_by_the_crate_verifies_and_ours_verify_in_the_crate() {
        let mut ours = SigningState::new(key(), 0);
        // The crate's signer uses the wall clock: verify at the wall clock too.
        let theirs = signed_by_crate(*key().as_bytes(), 4);
        assert_eq!(ours.verify(&theirs, system_timestamp_10us()), Ok(()));
        let mine = signed_by(&mut SigningState::new(key(), 0), 1, 2, system_timestamp_10us());
        let crate_verifier = SigningData::from_config(SigningConfig::new(*key().as_bytes(), 0, false, false));
        assert!(crate_verifier.verify_signature(&mine.to_v2_raw().unwrap()));
        assert_eq!(mine.signature.map(|s| s.link_id), Some(2));
    }

    #[test]
    fn unsigned_and_wrongly_signed_frames_are_refused() {
        let mut state = SigningState::new(key(), 0);
        let mut unsigned = Vec::new();
        mavlink::write_v2_msg(&mut unsigned, header(9, 0), &heartbeat()).unwrap();
        let unsigned = decode_datagram(&unsigned).frames.remove(0);
        assert_eq!(state.verify(&unsigned, NOW), Err(Rejection::Unsigned));
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(&mut v1, header(9, 0), &heartbeat()).unwrap();
        assert_eq!(state.verify(&decode_datagram(&v1).frames[0], NOW), Err(Rejection::Unsigned));

        let mut other = SigningState::new(SigningKey::from_bytes([7; 32]), 0);
        let wrong_key = signed_by(&mut other, 9, 0, NOW);
        assert_eq!(state.verify(&wrong_key, NOW), Err(Rejection::BadSignature));
        // A good frame with one payload bit flipped and its CRC fixed: the signature breaks.
        let good = signed_by(&mut SigningState::new(key(), 0), 9, 0, NOW);
        let mut bytes = good.bytes.clone();
        bytes[10] ^= 1;
        let crc_at = 10 + usize::from(bytes[1]);
        let crc = mavlink::calculate_crc(&bytes[1..crc_at], MavMessage::extra_crc(0));
        bytes[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        let altered = decode_datagram(&bytes).frames.remove(0);
        assert_eq!(state.verify(&altered, NOW), Err(Rejection::BadSignature));
        assert_eq!(state.verify(&good, NOW), Ok(()), "refusals left the stream untouched");
    }

    #[test]
    fn replays_and_old_timestamps_are_refused_per_stream() {
        let mut sender = SigningState::new(key(), 0);
        let mut receiver = SigningState::new(key(), 0);
        let first = signed_by(&mut sender, 9, 0, NOW);
        let second = signed_by(&mut sender, 9, 0, NOW);
        assert_eq!(receiver.verify(&second, NOW), Ok(()));
        assert_eq!(receiver.verify(&second, NOW), Err(Rejection::Replayed), "the same frame again");
        assert_eq!(receiver.verify(&first, NOW), Err(Rejection::Replayed), "an older one of the stream");
        // Another stream (link id 1) of the same sender has its own timestamps.
        let other_link = signed_by(&mut SigningState::new(key(), 0), 9, 1, NOW - 1000);
        assert_eq!(receiver.verify(&other_link, NOW), Ok(()));
        // A new stream up to a minute behind our time (the newest timestamp accepted, here
        // `second`'s) is fine, more is not.
        let ours = receiver.timestamp_10us();
        assert_eq!(ours, NOW + 1);
        let late = signed_by(&mut SigningState::new(key(), 0), 10, 0, ours - NEW_STREAM_MAX_LAG_10US);
        assert_eq!(receiver.verify(&late, NOW), Ok(()));
        let stale = signed_by(&mut SigningState::new(key(), 0), 11, 0, ours - NEW_STREAM_MAX_LAG_10US - 1);
        assert_eq!(receiver.verify(&stale, NOW), Err(Rejection::StaleNewStream));
        // "Behind" means behind our own time, which is the clock or any accepted timestamp.
        let ahead = signed_by(&mut SigningState::new(key(), 0), 12, 0, NOW + 2 * NEW_STREAM_MAX_LAG_10US);
        assert_eq!(receiver.verify(&ahead, NOW), Ok(()));
        assert_eq!(receiver.timestamp_10us(), NOW + 2 * NEW_STREAM_MAX_LAG_10US);
        let now_stale = signed_by(&mut SigningState::new(key(), 0), 13, 0, NOW);
        assert_eq!(receiver.verify(&now_stale, NOW), Err(Rejection::StaleNewStream));
    }

    #[test]
    fn sent_timestamps_strictly_increase_within_one_tick_and_after_accepting() {
        let mut state = SigningState::new(key(), 0);
        let stamps: Vec<u64> =
            (0..5).map(|_| signed_by(&mut state, 1, 0, NOW).signature.unwrap().timestamp_10us).collect();
        assert_eq!(stamps, [NOW, NOW + 1, NOW + 2, NOW + 3, NOW + 4]);
        // The clock going back does not take the timestamps with it.
        assert_eq!(signed_by(&mut state, 1, 0, NOW - 500).signature.unwrap().timestamp_10us, NOW + 5);
        // A SETUP_SIGNING initial timestamp is a floor.
        let mut floored = SigningState::new(key(), NOW + 1000);
        assert_eq!(signed_by(&mut floored, 1, 0, NOW).signature.unwrap().timestamp_10us, NOW + 1001);
        // 48 bits at most.
        let mut end = SigningState::new(key(), MAX_TIMESTAMP_10US);
        assert_eq!(signed_by(&mut end, 1, 0, NOW).signature.unwrap().timestamp_10us, MAX_TIMESTAMP_10US);
    }

    #[test]
    fn the_stream_table_stays_bounded() {
        let mut receiver = SigningState::new(key(), 0);
        for i in 0..(MAX_STREAMS + 10) {
            let frame = signed_by(
                &mut SigningState::new(key(), 0),
                (i % 250) as u8 + 1,
                (i / 250) as u8,
                NOW + i as u64,
            );
            assert_eq!(receiver.verify(&frame, NOW), Ok(()));
        }
        assert_eq!(receiver.streams.len(), MAX_STREAMS);
    }

    #[test]
    fn shared_signing_switches_and_keeps_time() {
        let shared = SharedSigning::new(None);
        assert!(!shared.is_on());
        shared.set_key(Some(key()), NOW);
        assert!(shared.clone().is_on(), "clones share the state");
        shared.with_state(|s| assert_eq!(s.map(|s| s.timestamp_10us()), Some(NOW)));
        // A frame accepted, then the same key set again: the frame stays a replay.
        let frame = signed_by(&mut SigningState::new(key(), 0), 9, 0, NOW + 5);
        assert_eq!(shared.with_state(|s| s.unwrap().verify(&frame, NOW)), Ok(()));
        shared.set_key(Some(key()), 0);
        assert_eq!(shared.with_state(|s| s.unwrap().verify(&frame, NOW)), Err(Rejection::Replayed));
        shared.set_key(Some(SigningKey::from_bytes([3; 32])), 0);
        shared.with_state(|s| assert_eq!(s.map(|s| s.timestamp_10us()), Some(NOW + 5)));
        shared.set_key(None, 0);
        assert!(!shared.is_on());
    }

    #[test]
    fn stats_count_by_reason() {
        let mut stats = SigningStats::default();
        for outcome in [Ok(()), Err(Rejection::Unsigned), Err(Rejection::Unsigned), Err(Rejection::Replayed)]
        {
            stats.count(outcome);
        }
        assert_eq!((stats.accepted, stats.unsigned, stats.replayed, stats.rejected()), (1, 2, 1, 3));
    }
}
