//! The async UDP endpoint every MAVLink link runs on (vehicle GCS and API links, ground).
//!
//! One socket, many peers: every address that sent a valid frame within the peer timeout,
//! plus configured push targets (PX4's "send to 14550"), all get `send_to_all`. The mavlink
//! crate's `udpin` answers only the last sender, so the crate is used here only for
//! framing; see [`crate::proto`].
//!
//! Each peer has its own outgoing sequence, so every receiver sees numbers increasing by
//! one (MAVLINK.md item 1) even when some frames go to one peer only (acks).
//! Input: MAVLink 1 and 2. Output: MAVLink 2. Hostile input is counted, never fatal.
//!
//! Signing (MAVLINK.md item 20, [`MavLink::with_signing`]): while a key is set every frame
//! sent is signed, and a received frame that is unsigned, wrongly signed or replayed is
//! dropped and counted in [`LinkStats::signing`]; a datagram left without frames does not
//! make its sender a peer, so it gets no telemetry.

use std::io;
use std::net::SocketAddr;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use thiserror::Error;
use tokio::net::UdpSocket;
use tokio::time::Instant;

use crate::proto::encode::{EncodeError, Encoder, Outgoing, Sequence};
use crate::proto::target::Address;
use crate::proto::wire::{DecodeStats, Frame, decode_datagram};
use crate::signing::{SharedSigning, SigningStats, system_timestamp_10us};

/// How long a peer that fell silent keeps receiving telemetry. Generous because scripted
/// clients (pymavlink) often send nothing after their first command.
pub const DEFAULT_PEER_TIMEOUT: Duration = Duration::from_secs(10);
/// Heard peers kept at once; beyond this the longest-silent one is dropped, so a flood of
/// spoofed source addresses cannot grow memory or multiply our sends without bound.
pub const DEFAULT_MAX_PEERS: usize = 64;
/// The largest UDP payload: a datagram is never cut short.
const MAX_DATAGRAM_LEN: usize = 65_535;

/// Settings of one link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkConfig {
    /// Port 0 picks a free port (tests).
    pub bind: SocketAddr,
    /// Who we are on this link: the sender of every frame.
    pub address: Address,
    /// Sent to always, heard from or not; not counted in `max_peers`, never expire.
    pub push_targets: Vec<SocketAddr>,
    pub peer_timeout: Duration,
    pub max_peers: usize,
}

impl LinkConfig {
    pub fn new(bind: SocketAddr, system_id: u8, component_id: u8) -> Self {
        LinkConfig {
            bind,
            address: Address::new(system_id, component_id),
            push_targets: Vec::new(),
            peer_timeout: DEFAULT_PEER_TIMEOUT,
            max_peers: DEFAULT_MAX_PEERS,
        }
    }

    pub fn push_target(mut self, addr: SocketAddr) -> Self {
        if !self.push_targets.contains(&addr) {
            self.push_targets.push(addr);
        }
        self
    }

    pub fn peer_timeout(mut self, timeout: Duration) -> Self {
        self.peer_timeout = timeout;
        self
    }

    pub fn max_peers(mut self, max: usize) -> Self {
        self.max_peers = max;
        self
    }
}

#[derive(Debug, Error)]
pub enum LinkError {
    #[error("cannot bind UDP {addr} (port {port}): {source}", port = addr.port())]
    Bind { addr: SocketAddr, source: io::Error },
    #[error("UDP send to {addr} failed: {source}")]
    Send { addr: SocketAddr, source: io::Error },
    #[error("UDP receive on {addr} failed: {source}")]
    Recv { addr: SocketAddr, source: io::Error },
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

#[derive(Debug, Clone)]
struct Peer {
    addr: SocketAddr,
    /// `None` for a push target never heard from.
    last_heard: Option<Instant>,
    push: bool,
    sequence: Sequence,
}

/// The addresses a link sends to; pure (time is an argument), so expiry and eviction are
/// tested without sockets or sleeping.
#[derive(Debug, Clone)]
pub struct PeerSet {
    /// Insertion order, which is also send order; linear scans are fine at this size.
    peers: Vec<Peer>,
    timeout: Duration,
    max_heard: usize,
}

impl PeerSet {
    pub fn new(push_targets: &[SocketAddr], timeout: Duration, max_heard: usize) -> Self {
        let mut set = PeerSet { peers: Vec::new(), timeout, max_heard };
        for &addr in push_targets {
            set.add_push_target(addr);
        }
        set
    }

    pub fn add_push_target(&mut self, addr: SocketAddr) {
        match self.peers.iter_mut().find(|p| p.addr == addr) {
            Some(p) => p.push = true,
            None => {
                self.peers.push(Peer { addr, last_heard: None, push: true, sequence: Sequence::default() })
            }
        }
    }

    /// `addr` sent a valid frame at `now`. Returns the peer evicted to make room, if any.
    pub fn heard(&mut self, addr: SocketAddr, now: Instant) -> Option<SocketAddr> {
        if let Some(p) = self.peers.iter_mut().find(|p| p.addr == addr) {
            p.last_heard = Some(now);
            return None;
        }
        self.expire(now);
        let mut evicted = None;
        if self.heard_count() >= self.max_heard {
            let oldest = self
                .peers
                .iter()
                .enumerate()
                .filter(|(_, p)| !p.push)
                .min_by_key(|(_, p)| p.last_heard)
                .map(|(i, _)| i);
            match oldest {
                Some(i) => evicted = Some(self.peers.remove(i).addr),
                None => return None, // max_heard == 0: only push targets
            }
        }
        self.peers.push(Peer { addr, last_heard: Some(now), push: false, sequence: Sequence::default() });
        evicted
    }

    /// Drops heard peers silent for longer than the timeout; returns how many.
    pub fn expire(&mut self, now: Instant) -> usize {
        let before = self.peers.len();
        let timeout = self.timeout;
        self.peers
            .retain(|p| p.push || p.last_heard.is_some_and(|t| now.saturating_duration_since(t) <= timeout));
        before - self.peers.len()
    }

    /// Everyone `send_to_all` reaches, push targets included.
    pub fn addresses(&self) -> Vec<SocketAddr> {
        self.peers.iter().map(|p| p.addr).collect()
    }

    pub fn contains(&self, addr: SocketAddr) -> bool {
        self.peers.iter().any(|p| p.addr == addr)
    }

    /// Peers that are in the set because they were heard (push targets excluded).
    pub fn heard_count(&self) -> usize {
        self.peers.iter().filter(|p| !p.push).count()
    }

    fn sequence_mut(&mut self, addr: SocketAddr) -> Option<&mut Sequence> {
        self.peers.iter_mut().find(|p| p.addr == addr).map(|p| &mut p.sequence)
    }
}

/// Counters for diagnostics; they only grow.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub datagrams_received: u64,
    /// Datagrams that held no valid frame (their sender does not become a peer).
    pub datagrams_without_frames: u64,
    pub decode: DecodeStats,
    /// Receive errors that were skipped (e.g. ICMP port-unreachable reported on Windows).
    pub recv_errors: u64,
    pub frames_sent: u64,
    pub send_errors: u64,
    pub peers_expired: u64,
    pub peers_evicted: u64,
    /// Signature checks of received frames, while signing is on.
    pub signing: SigningStats,
    /// Datagrams whose every frame failed the signature checks (their sender does not
    /// become a peer).
    pub datagrams_refused_by_signing: u64,
}

/// The valid frames of one datagram and who sent it.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    pub from: SocketAddr,
    /// Never empty.
    pub frames: Vec<Frame>,
}

#[derive(Debug)]
struct State {
    peers: PeerSet,
    /// For `send_to` addresses that are not peers.
    other_sequence: Sequence,
    stats: LinkStats,
}

/// A MAVLink endpoint on one UDP socket. Share it with `Arc`; every method takes `&self`.
#[derive(Debug)]
pub struct MavLink {
    socket: UdpSocket,
    local_addr: SocketAddr,
    encoder: Encoder,
    /// The system's signing and this link's id in it.
    signing: Option<(SharedSigning, u8)>,
    state: Mutex<State>,
    /// Where datagrams are received into; see [`MavLink::recv`].
    recv_buffer: Mutex<RecvBuffer>,
}

/// A datagram-sized buffer whose Debug shows its size, not 64 KiB of bytes.
struct RecvBuffer(Box<[u8]>);

impl std::fmt::Debug for RecvBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RecvBuffer({} bytes)", self.0.len())
    }
}

impl MavLink {
    pub async fn bind(config: LinkConfig) -> Result<Self, LinkError> {
        let bind_err = |source| LinkError::Bind { addr: config.bind, source };
        let socket = UdpSocket::bind(config.bind).await.map_err(bind_err)?;
        let local_addr = socket.local_addr().map_err(bind_err)?;
        Ok(MavLink {
            socket,
            local_addr,
            encoder: Encoder::new(config.address.system_id, config.address.component_id),
            signing: None,
            recv_buffer: Mutex::new(RecvBuffer(vec![0u8; MAX_DATAGRAM_LEN].into_boxed_slice())),
            state: Mutex::new(State {
                peers: PeerSet::new(&config.push_targets, config.peer_timeout, config.max_peers),
                other_sequence: Sequence::default(),
                stats: LinkStats::default(),
            }),
        })
    }

    /// Signs and checks with `signing` (MAVLINK.md item 20) whenever it holds a key, as
    /// link `link_id` (the signature's link id: one per link of a system). The links of one
    /// system share one `SharedSigning`, so a frame accepted on one cannot be replayed on
    /// another.
    pub fn with_signing(mut self, signing: SharedSigning, link_id: u8) -> Self {
        self.signing = Some((signing, link_id));
        self
    }

    /// The bound address (the real port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    pub fn address(&self) -> Address {
        Address::new(self.encoder.system_id(), self.encoder.component_id())
    }

    pub fn add_push_target(&self, addr: SocketAddr) {
        self.state().peers.add_push_target(addr);
    }

    /// Current send set, after dropping expired peers.
    pub fn peers(&self) -> Vec<SocketAddr> {
        let mut s = self.state();
        s.expire(Instant::now());
        s.peers.addresses()
    }

    pub fn stats(&self) -> LinkStats {
        self.state().stats
    }

    /// The next datagram holding at least one valid frame; others are counted and skipped.
    /// Its sender becomes (or stays) a peer. Cancel-safe: nothing is lost if the future is
    /// dropped, since decoding happens after the only await.
    pub async fn recv(&self) -> Result<Received, LinkError> {
        let recv_err = |source| LinkError::Recv { addr: self.local_addr, source };
        loop {
            self.socket.readable().await.map_err(recv_err)?;
            // One buffer for the link, locked only between readiness and decoding (never
            // across an await): no 64 KiB allocation and zeroing per datagram under a flood.
            let received = {
                let mut buf = self.recv_buffer.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                match self.socket.try_recv_from(&mut buf.0) {
                    Ok((n, from)) => Some((decode_datagram(&buf.0[..n]), from)),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => None,
                    Err(e) if is_transient(&e) => {
                        self.state().stats.recv_errors += 1;
                        None
                    }
                    Err(source) => return Err(recv_err(source)),
                }
            };
            let Some((datagram, from)) = received else { continue };
            let had_frames = !datagram.frames.is_empty();
            let (frames, signing) = self.check_signatures(datagram.frames, from);
            let mut s = self.state();
            s.stats.datagrams_received += 1;
            s.stats.decode += datagram.stats;
            s.stats.signing += signing;
            if frames.is_empty() {
                if had_frames {
                    s.stats.datagrams_refused_by_signing += 1;
                } else {
                    s.stats.datagrams_without_frames += 1;
                }
                continue;
            }
            if let Some(evicted) = s.peers.heard(from, Instant::now()) {
                s.stats.peers_evicted += 1;
                tracing::debug!(%evicted, "peer set full: dropped the longest-silent peer");
            }
            return Ok(Received { from, frames });
        }
    }

    /// The frames that pass signing (all of them while it is off), and the checks' counts.
    fn check_signatures(&self, frames: Vec<Frame>, from: SocketAddr) -> (Vec<Frame>, SigningStats) {
        let mut stats = SigningStats::default();
        let Some((signing, _)) = &self.signing else { return (frames, stats) };
        let kept = signing.with_state(|state| {
            let Some(state) = state else { return frames };
            let now_10us = system_timestamp_10us();
            frames
                .into_iter()
                .filter(|frame| {
                    let outcome = state.verify(frame, now_10us);
                    stats.count(outcome);
                    if let Err(rejection) = outcome {
                        tracing::debug!(
                            %from,
                            system_id = frame.system_id,
                            component_id = frame.component_id,
                            message_id = frame.message_id,
                            "frame refused by signing: {}",
                            rejection.as_str()
                        );
                    }
                    outcome.is_ok()
                })
                .collect()
        });
        (kept, stats)
    }

    /// `message` framed for the next `sequence`, signed while signing is on.
    fn encode(&self, sequence: u8, message: &impl Outgoing) -> Result<Vec<u8>, EncodeError> {
        let Some((signing, link_id)) = &self.signing else { return self.encoder.encode(sequence, message) };
        signing.with_state(|state| match state {
            Some(state) => self.encoder.encode_signed(sequence, message, |raw| {
                state.sign(raw, *link_id, system_timestamp_10us());
            }),
            None => self.encoder.encode(sequence, message),
        })
    }

    /// Sends `message` to every peer and push target, each with its own sequence. A failed
    /// send to one does not stop the others; returns how many were sent.
    pub async fn send_to_all(&self, message: &impl Outgoing) -> Result<usize, LinkError> {
        let batch = {
            let mut s = self.state();
            s.expire(Instant::now());
            let mut batch = Vec::with_capacity(s.peers.peers.len());
            for p in &mut s.peers.peers {
                batch.push((p.addr, self.encode(p.sequence.peek(), message)?));
                p.sequence.next_value();
            }
            batch
        };
        let mut sent = 0;
        for (addr, bytes) in &batch {
            match self.socket.send_to(bytes, addr).await {
                Ok(_) => sent += 1,
                Err(e) => {
                    self.state().stats.send_errors += 1;
                    tracing::debug!(%addr, error = %e, "UDP send failed");
                }
            }
        }
        self.state().stats.frames_sent += sent as u64;
        Ok(sent)
    }

    /// Sends `message` to one address (a reply), peer or not.
    pub async fn send_to(&self, addr: SocketAddr, message: &impl Outgoing) -> Result<(), LinkError> {
        let bytes = {
            let mut s = self.state();
            let State { peers, other_sequence, .. } = &mut *s;
            let seq = peers.sequence_mut(addr).unwrap_or(other_sequence);
            let bytes = self.encode(seq.peek(), message)?;
            seq.next_value();
            bytes
        };
        match self.socket.send_to(&bytes, addr).await {
            Ok(_) => {
                self.state().stats.frames_sent += 1;
                Ok(())
            }
            Err(source) => {
                self.state().stats.send_errors += 1;
                Err(LinkError::Send { addr, source })
            }
        }
    }

    fn state(&self) -> MutexGuard<'_, State> {
        // The lock is never held across an await or a panic-prone call; a poisoned lock
        // still holds consistent counters, so keep going.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

impl State {
    fn expire(&mut self, now: Instant) {
        let n = self.peers.expire(now);
        self.stats.peers_expired += n as u64;
    }
}

/// Errors a UDP receive can report for an earlier send (ICMP unreachable), not for the
/// socket itself.
fn is_transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused | io::ErrorKind::ConnectionReset | io::ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::command::CommandAck;
    use crate::proto::wire::Datagram;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage, MavResult, SYSTEM_TIME_DATA};
    use mavlink::{MavHeader, MavlinkVersion};

    const LOOPBACK: &str = "127.0.0.1:0";

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    fn heartbeat_bytes(v1: bool) -> Vec<u8> {
        let mut out = Vec::new();
        let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        if v1 {
            mavlink::write_v1_msg(&mut out, h, &msg).unwrap();
        } else {
            mavlink::write_v2_msg(&mut out, h, &msg).unwrap();
        }
        out
    }

    fn system_time(seq: u32) -> MavMessage {
        MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 1_700_000_000_000_000, time_boot_ms: seq })
    }

    async fn link(config: impl FnOnce(LinkConfig) -> LinkConfig) -> MavLink {
        MavLink::bind(config(LinkConfig::new(LOOPBACK.parse().unwrap(), 1, 1))).await.unwrap()
    }

    async fn client() -> UdpSocket {
        UdpSocket::bind(LOOPBACK).await.unwrap()
    }

    async fn recv_datagram(sock: &UdpSocket) -> Datagram {
        let mut buf = vec![0u8; MAX_DATAGRAM_LEN];
        let (n, _) = tokio::time::timeout(Duration::from_secs(2), sock.recv_from(&mut buf))
            .await
            .expect("datagram within 2 s")
            .unwrap();
        decode_datagram(&buf[..n])
    }

    async fn recv_within(link: &MavLink) -> Received {
        tokio::time::timeout(Duration::from_secs(2), link.recv()).await.expect("frame within 2 s").unwrap()
    }

    #[tokio::test]
    async fn two_peers_both_receive_send_to_all() {
        let link = link(|c| c).await;
        let (a, b) = (client().await, client().await);
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        let got = recv_within(&link).await;
        assert_eq!(got.from, a.local_addr().unwrap());
        assert_eq!(got.frames[0].version, MavlinkVersion::V2);
        b.send_to(&heartbeat_bytes(true), link.local_addr()).await.unwrap(); // MAVLink 1 peer
        let got = recv_within(&link).await;
        assert_eq!(got.frames[0].version, MavlinkVersion::V1);
        assert_eq!(link.peers().len(), 2);

        // A reply to `a` alone must not leave a gap in `b`'s sequence.
        let ack = CommandAck::to_sender(400, MavResult::MAV_RESULT_ACCEPTED, 255, 190);
        link.send_to(a.local_addr().unwrap(), &ack).await.unwrap();
        for i in 0..3 {
            assert_eq!(link.send_to_all(&system_time(i)).await.unwrap(), 2);
        }
        let mut a_seqs = Vec::new();
        for _ in 0..4 {
            let d = recv_datagram(&a).await;
            let f = &d.frames[0];
            assert_eq!((f.version, f.system_id, f.component_id), (MavlinkVersion::V2, 1, 1));
            a_seqs.push(f.sequence);
        }
        assert_eq!(a_seqs, [0, 1, 2, 3]);
        let mut b_seqs = Vec::new();
        for i in 0..3 {
            let d = recv_datagram(&b).await;
            assert_eq!(d.frames[0].message, Some(system_time(i)));
            b_seqs.push(d.frames[0].sequence);
        }
        assert_eq!(b_seqs, [0, 1, 2]);
        assert_eq!(link.stats().frames_sent, 7);
    }

    #[tokio::test]
    async fn push_targets_get_everything_unasked() {
        let gcs = client().await;
        let link = link(|c| c.push_target(gcs.local_addr().unwrap())).await;
        assert_eq!(link.send_to_all(&system_time(9)).await.unwrap(), 1);
        assert_eq!(recv_datagram(&gcs).await.frames[0].message, Some(system_time(9)));
        // Hearing from a push target does not duplicate it.
        gcs.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        recv_within(&link).await;
        assert_eq!(link.peers(), vec![gcs.local_addr().unwrap()]);
    }

    #[tokio::test]
    async fn peers_expire() {
        let link = link(|c| c.peer_timeout(Duration::from_millis(50))).await;
        let a = client().await;
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        recv_within(&link).await;
        assert_eq!(link.peers().len(), 1);
        tokio::time::sleep(Duration::from_millis(120)).await;
        assert!(link.peers().is_empty());
        assert_eq!(link.send_to_all(&system_time(0)).await.unwrap(), 0);
        assert_eq!(link.stats().peers_expired, 1);
    }

    #[tokio::test]
    async fn peer_set_stays_bounded_under_many_senders() {
        let link = link(|c| c.max_peers(8)).await;
        let mut senders = Vec::new();
        for _ in 0..20 {
            let s = client().await;
            s.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
            recv_within(&link).await;
            senders.push(s.local_addr().unwrap());
        }
        let peers = link.peers();
        assert_eq!(peers.len(), 8);
        // The most recently heard survive.
        for a in &senders[12..] {
            assert!(peers.contains(a), "{a} kept");
        }
        assert_eq!(link.stats().peers_evicted, 12);
    }

    #[tokio::test]
    async fn hostile_datagrams_are_counted_and_skipped() {
        let link = link(|c| c).await;
        let (evil, good) = (client().await, client().await);
        evil.send_to(&[0xFD; 40], link.local_addr()).await.unwrap();
        evil.send_to(&[], link.local_addr()).await.unwrap();
        let mut corrupt = heartbeat_bytes(false);
        corrupt[11] ^= 1;
        evil.send_to(&corrupt, link.local_addr()).await.unwrap();
        good.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        let got = recv_within(&link).await;
        assert_eq!(got.from, good.local_addr().unwrap());
        let s = link.stats();
        assert_eq!((s.datagrams_received, s.datagrams_without_frames), (4, 3));
        assert_eq!(s.decode.bad_crc, 1);
        assert_eq!(link.peers(), vec![good.local_addr().unwrap()], "a garbage sender is no peer");
    }

    #[tokio::test]
    async fn bind_failure_names_the_port() {
        let taken = std::net::UdpSocket::bind(LOOPBACK).unwrap();
        let at = taken.local_addr().unwrap();
        let err = MavLink::bind(LinkConfig::new(at, 1, 1)).await.unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, LinkError::Bind { .. }));
        assert!(msg.contains(&at.port().to_string()) && msg.contains("127.0.0.1"), "{msg}");
    }

    #[tokio::test]
    async fn with_a_key_only_validly_signed_fresh_frames_get_through() {
        use crate::signing::{SigningKey, SigningState};
        let key = SigningKey::from_bytes([0x5A; 32]);
        let link = link(|c| c).await.with_signing(SharedSigning::new(Some(key.clone())), 0);
        let (unsigned, wrong, good) = (client().await, client().await, client().await);
        unsigned.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        unsigned.send_to(&heartbeat_bytes(true), link.local_addr()).await.unwrap();
        let sign_with = |key: SigningKey| {
            let mut raw = mavlink::MAVLinkV2MessageRaw::new();
            let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
            raw.serialize_message_for_signing(h, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
            SigningState::new(key, 0).sign(&mut raw, 3, system_timestamp_10us());
            raw.raw_bytes().to_vec()
        };
        wrong.send_to(&sign_with(SigningKey::from_bytes([0x5B; 32])), link.local_addr()).await.unwrap();
        let signed = sign_with(key.clone());
        good.send_to(&signed, link.local_addr()).await.unwrap();
        let got = recv_within(&link).await;
        assert_eq!(got.from, good.local_addr().unwrap(), "the first three datagrams were dropped");
        assert!(got.frames[0].is_signed());
        // The same bytes again, from anybody: a replay.
        wrong.send_to(&signed, link.local_addr()).await.unwrap();
        good.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        assert!(tokio::time::timeout(Duration::from_millis(300), link.recv()).await.is_err());
        let s = link.stats();
        assert_eq!(s.datagrams_received, 6);
        assert_eq!(s.datagrams_refused_by_signing, 5);
        assert_eq!(
            (s.signing.accepted, s.signing.unsigned, s.signing.bad_signature, s.signing.replayed),
            (1, 3, 1, 1)
        );
        assert_eq!(link.peers(), vec![good.local_addr().unwrap()], "refused senders are no peers");

        // What the link sends is signed with the key, with its link id.
        assert_eq!(link.send_to_all(&system_time(1)).await.unwrap(), 1);
        let d = recv_datagram(&good).await;
        let f = &d.frames[0];
        assert_eq!(f.signature.map(|s| s.link_id), Some(0));
        let verifier =
            mavlink::SigningData::from_config(mavlink::SigningConfig::new(*key.as_bytes(), 0, false, false));
        assert!(verifier.verify_signature(&f.to_v2_raw().unwrap()));
    }

    #[tokio::test]
    async fn signing_switched_off_at_run_time_lets_everyone_in_again() {
        let signing = SharedSigning::new(Some(crate::signing::SigningKey::from_bytes([1; 32])));
        let link = link(|c| c).await.with_signing(signing.clone(), 1);
        let a = client().await;
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        assert!(tokio::time::timeout(Duration::from_millis(300), link.recv()).await.is_err());
        signing.set_key(None, 0);
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        assert_eq!(recv_within(&link).await.from, a.local_addr().unwrap());
        link.send_to(a.local_addr().unwrap(), &system_time(2)).await.unwrap();
        assert!(!recv_datagram(&a).await.frames[0].is_signed());
    }

    #[test]
    fn peer_set_expiry_and_eviction_without_sockets() {
        let t0 = Instant::now();
        let s = |ms| t0 + Duration::from_millis(ms);
        let mut set = PeerSet::new(&[addr(14550)], Duration::from_secs(1), 2);
        assert_eq!(set.heard(addr(1), s(0)), None);
        assert_eq!(set.heard(addr(2), s(100)), None);
        assert_eq!(set.heard(addr(1), s(200)), None); // refresh
        assert_eq!(set.heard(addr(3), s(300)), Some(addr(2)), "longest silent goes");
        assert_eq!(set.addresses(), [addr(14550), addr(1), addr(3)]);
        assert_eq!(set.expire(s(1250)), 1); // addr(1) last heard at 200 ms
        assert_eq!(set.addresses(), [addr(14550), addr(3)]);
        assert_eq!(set.expire(s(10_000)), 1);
        assert_eq!(set.addresses(), [addr(14550)], "push targets never expire");
        assert_eq!(set.heard_count(), 0);
        let mut none = PeerSet::new(&[], Duration::from_secs(1), 0);
        assert_eq!(none.heard(addr(1), s(0)), None);
        assert!(!none.contains(addr(1)));
    }
}
