//! The async UDP endpoint every MAVLink link runs on (vehicle GCS and API links, ground).
//!
//! One socket, many peers: every address that sent a valid frame within the peer timeout,
//! plus configured push targets (PX4's "send to 14550"), all get `send_to_all`. The mavlink
//! crate's `udpin` answers only the last sender, so the crate is used here only for
//! framing; see [`crate::proto`].
//!
//! Each peer has its own outgoing sequence, so every receiver sees numbers increasing by
//! one (docs/interop.md item 1) even when some frames go to one peer only (acks).
//! Input: MAVLink 1 and 2. Output: MAVLink 2. Hostile input is counted, never fatal.
//! [`MavLink::send_batch`] packs what several messages say to one address into as few
//! datagrams as fit ([`DatagramPacker`]); a receive hands over every frame of a datagram.
//!
//! Signing (docs/interop.md item 20, [`MavLink::with_signing`]): while a key is set every frame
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
/// The most bytes [`MavLink::send_batch`] packs into one datagram: below the 1232-byte UDP
/// payload of the smallest IPv6 MTU (1280), so a batch is never fragmented on any path.
/// A MAVLink 2 frame is at most 280 bytes: four always fit.
pub const MAX_BATCH_DATAGRAM_LEN: usize = 1200;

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
    /// [bytes] Receive buffer to ask the kernel for (SO_RCVBUF; Linux caps it at
    /// `net.core.rmem_max`); `None` keeps the system default. A socket that many senders
    /// share needs room for the datagrams that arrive while its task waits for a core.
    pub recv_buffer_bytes: Option<usize>,
}

impl LinkConfig {
    pub fn new(bind: SocketAddr, system_id: u8, component_id: u8) -> Self {
        LinkConfig {
            bind,
            address: Address::new(system_id, component_id),
            push_targets: Vec::new(),
            peer_timeout: DEFAULT_PEER_TIMEOUT,
            max_peers: DEFAULT_MAX_PEERS,
            recv_buffer_bytes: None,
        }
    }

    pub fn recv_buffer_bytes(mut self, bytes: usize) -> Self {
        self.recv_buffer_bytes = Some(bytes);
        self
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
    /// Datagrams those frames left in ([`MavLink::send_batch`] packs several into one).
    pub datagrams_sent: u64,
    pub send_errors: u64,
    pub peers_expired: u64,
    pub peers_evicted: u64,
    /// Signature checks of received frames, while signing is on.
    pub signing: SigningStats,
    /// Datagrams whose every frame failed the signature checks (their sender does not
    /// become a peer).
    pub datagrams_refused_by_signing: u64,
}

/// Who a frame of a [`MavLink::send_batch`] goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recipient {
    /// Every peer and push target, as [`MavLink::send_to_all`].
    All,
    /// One address, peer or not, as [`MavLink::send_to`].
    One(SocketAddr),
}

/// Encoded frames packed into datagrams per address, each address's frames in the order
/// given; a datagram holds at most `limit` bytes (or one frame, if a frame is larger).
#[derive(Debug)]
pub struct DatagramPacker {
    limit: usize,
    /// The datagram being filled for each address, with its frame count.
    open: Vec<(SocketAddr, Vec<u8>, usize)>,
    full: Vec<(SocketAddr, Vec<u8>, usize)>,
}

impl DatagramPacker {
    pub fn new(limit: usize) -> Self {
        DatagramPacker { limit, open: Vec::new(), full: Vec::new() }
    }

    /// Appends `frame` to `addr`'s datagram, starting a new one if it would not fit.
    pub fn push(&mut self, addr: SocketAddr, frame: &[u8]) {
        let index = match self.open.iter().position(|(a, ..)| *a == addr) {
            Some(i) => i,
            None => {
                self.open.push((addr, Vec::with_capacity(self.limit), 0));
                self.open.len() - 1
            }
        };
        let (_, bytes, frames) = &mut self.open[index];
        if *frames > 0 && bytes.len() + frame.len() > self.limit {
            self.full.push((addr, std::mem::replace(bytes, Vec::with_capacity(self.limit)), *frames));
            *frames = 0;
        }
        bytes.extend_from_slice(frame);
        *frames += 1;
    }

    /// Every datagram with its address and frame count: an address's datagrams in the
    /// order of their frames.
    pub fn finish(mut self) -> Vec<(SocketAddr, Vec<u8>, usize)> {
        self.full.extend(self.open.into_iter().filter(|(_, _, frames)| *frames > 0));
        self.full
    }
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
        let socket = match config.recv_buffer_bytes {
            None => UdpSocket::bind(config.bind).await.map_err(bind_err)?,
            Some(bytes) => bind_with_recv_buffer(config.bind, bytes).map_err(bind_err)?,
        };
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

    /// Signs and checks with `signing` (docs/interop.md item 20) whenever it holds a key, as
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

    /// Datagrams the kernel dropped at this socket because its receive buffer was full,
    /// where the system tells (Linux: /proc/net/udp); `None` elsewhere.
    pub fn kernel_drops(&self) -> Option<u64> {
        let table = if self.local_addr.is_ipv4() { "/proc/net/udp" } else { "/proc/net/udp6" };
        socket_drops(&std::fs::read_to_string(table).ok()?, self.local_addr)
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
        let mut s = self.state();
        s.stats.frames_sent += sent as u64;
        s.stats.datagrams_sent += sent as u64;
        drop(s);
        Ok(sent)
    }

    /// Sends `messages` in order, each to its [`Recipient`], with the frames for one address
    /// packed into as few datagrams of at most [`MAX_BATCH_DATAGRAM_LEN`] bytes as they fit
    /// in: what a pacing loop produced in one wake-up goes out in one datagram per peer
    /// instead of one per message. Every address receives its frames in the order given,
    /// with its own sequence. A message that cannot be encoded is skipped (the first such
    /// error is returned once the rest are sent), and a failed send to one address does not
    /// stop the others. Returns how many frames were sent.
    pub async fn send_batch<'m, M: Outgoing + 'm>(
        &self,
        messages: impl IntoIterator<Item = (Recipient, &'m M)>,
    ) -> Result<usize, LinkError> {
        let mut first_error = None;
        let datagrams = {
            let mut s = self.state();
            s.expire(Instant::now());
            let mut packer = DatagramPacker::new(MAX_BATCH_DATAGRAM_LEN);
            let State { peers, other_sequence, .. } = &mut *s;
            for (recipient, message) in messages {
                let mut pack =
                    |addr: SocketAddr, sequence: &mut Sequence| match self.encode(sequence.peek(), message) {
                        Ok(bytes) => {
                            packer.push(addr, &bytes);
                            sequence.next_value();
                        }
                        Err(e) => {
                            first_error.get_or_insert(LinkError::Encode(e));
                        }
                    };
                match recipient {
                    Recipient::All => {
                        for p in &mut peers.peers {
                            pack(p.addr, &mut p.sequence);
                        }
                    }
                    Recipient::One(addr) => {
                        let sequence = peers.sequence_mut(addr).unwrap_or(&mut *other_sequence);
                        pack(addr, sequence);
                    }
                }
            }
            packer.finish()
        };
        let (mut frames_sent, mut datagrams_sent) = (0, 0);
        for (addr, bytes, frames) in &datagrams {
            match self.socket.send_to(bytes, addr).await {
                Ok(_) => {
                    frames_sent += frames;
                    datagrams_sent += 1;
                }
                Err(e) => {
                    self.state().stats.send_errors += 1;
                    tracing::debug!(%addr, error = %e, "UDP send failed");
                }
            }
        }
        let mut s = self.state();
        s.stats.frames_sent += frames_sent as u64;
        s.stats.datagrams_sent += datagrams_sent;
        drop(s);
        match first_error {
            Some(e) => Err(e),
            None => Ok(frames_sent),
        }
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
                let mut s = self.state();
                s.stats.frames_sent += 1;
                s.stats.datagrams_sent += 1;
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

/// The pause after a failed receive in [`receive_into`]: a socket that keeps failing must
/// not spin.
const RECEIVE_ERROR_BACKOFF: Duration = Duration::from_millis(10);

/// Receives on `link` until `to` closes, handing on every datagram with a valid frame
/// tagged with `tag` (which link it came in on); the task a shell runs per socket.
pub async fn receive_into<T: Copy>(
    link: std::sync::Arc<MavLink>,
    tag: T,
    to: tokio::sync::mpsc::Sender<(T, Received)>,
) {
    loop {
        match link.recv().await {
            Ok(received) => {
                if to.send((tag, received)).await.is_err() {
                    return;
                }
            }
            Err(err) => {
                tracing::warn!(link = %link.local_addr(), "receive failed: {err}");
                tokio::time::sleep(RECEIVE_ERROR_BACKOFF).await;
            }
        }
    }
}

/// Every datagram of every link in `links`, tagged with the link's index, through one queue
/// of `queue` datagrams (when it is full the receivers wait and the sockets' buffers take
/// the rest): one [`receive_into`] task per link, all ended when this is dropped.
pub struct Receivers {
    pub queue: tokio::sync::mpsc::Receiver<(usize, Received)>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Receivers {
    /// Starts receiving on every link.
    pub fn start(links: &[std::sync::Arc<MavLink>], queue: usize) -> Receivers {
        let (sender, receiver) = tokio::sync::mpsc::channel(queue);
        let tasks = links
            .iter()
            .enumerate()
            .map(|(index, link)| tokio::spawn(receive_into(link.clone(), index, sender.clone())))
            .collect();
        Receivers { queue: receiver, tasks }
    }
}

impl Drop for Receivers {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}

/// A non-blocking UDP socket bound to `addr` with a receive buffer of (up to) `bytes`: the
/// kernel grants at most its limit, and a smaller grant is logged, not an error.
fn bind_with_recv_buffer(addr: SocketAddr, bytes: usize) -> io::Result<UdpSocket> {
    let socket = socket2::Socket::new(socket2::Domain::for_address(addr), socket2::Type::DGRAM, None)?;
    socket.set_recv_buffer_size(bytes)?;
    // Linux reports twice what was granted (the bookkeeping overhead it adds).
    let granted = socket.recv_buffer_size()?;
    if granted < bytes {
        tracing::info!(
            requested = bytes,
            granted,
            "UDP receive buffer smaller than asked for (the system's limit: net.core.rmem_max on Linux)"
        );
    }
    socket.set_nonblocking(true)?;
    socket.bind(&addr.into())?;
    UdpSocket::from_std(socket.into())
}

/// The `drops` of the socket bound to `local` in a Linux /proc/net/udp (or udp6) table,
/// whose local addresses are the address's 32-bit words in hex, each as the machine reads
/// it, then the port in hex; a socket bound to the unspecified address matches too.
pub fn socket_drops(table: &str, local: SocketAddr) -> Option<u64> {
    let words = |octets: &[u8]| -> String {
        octets.chunks(4).map(|w| format!("{:08X}", u32::from_ne_bytes([w[0], w[1], w[2], w[3]]))).collect()
    };
    let (ours, any) = match local.ip() {
        std::net::IpAddr::V4(ip) => (words(&ip.octets()), words(&[0; 4])),
        std::net::IpAddr::V6(ip) => (words(&ip.octets()), words(&[0; 16])),
    };
    let port = format!("{:04X}", local.port());
    table.lines().skip(1).find_map(|line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (address, socket_port) = fields.get(1)?.split_once(':')?;
        let matches = socket_port.eq_ignore_ascii_case(&port)
            && (address.eq_ignore_ascii_case(&ours) || address.eq_ignore_ascii_case(&any));
        if matches { fields.last()?.parse().ok() } else { None }
    })
}

/// The local addresses of the UDP sockets process `pid` holds (Linux: the sockets among its
/// /proc file descriptors, looked up in /proc/net/udp and udp6); `None` where the system
/// cannot tell.
pub fn udp_sockets_of_process(pid: u32) -> Option<Vec<SocketAddr>> {
    let inodes: Vec<u64> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()?
        .filter_map(|entry| {
            let target = std::fs::read_link(entry.ok()?.path()).ok()?;
            target.to_str()?.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok()
        })
        .collect();
    let mut found = Vec::new();
    for table in ["/proc/net/udp", "/proc/net/udp6"] {
        let Ok(text) = std::fs::read_to_string(table) else { continue };
        let ours = udp_table_sockets(&text).into_iter().filter(|(_, inode)| inodes.contains(inode));
        found.extend(ours.map(|(address, _)| address));
    }
    Some(found)
}

/// Each socket of a /proc/net/udp table: its local address (hex words in the machine's
/// byte order, then the port) and its inode (field 10).
fn udp_table_sockets(table: &str) -> Vec<(SocketAddr, u64)> {
    table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let (address, port) = fields.get(1)?.split_once(':')?;
            let port = u16::from_str_radix(port, 16).ok()?;
            let words = (0..address.len() / 8)
                .map(|k| address.get(8 * k..8 * k + 8).and_then(|w| u32::from_str_radix(w, 16).ok()))
                .collect::<Option<Vec<u32>>>()?;
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_ne_bytes()).collect();
            let ip = match bytes.len() {
                4 => std::net::IpAddr::from(<[u8; 4]>::try_from(bytes).ok()?),
                16 => std::net::IpAddr::from(<[u8; 16]>::try_from(bytes).ok()?),
                _ => return None,
            };
            Some((SocketAddr::new(ip, port), fields.get(9)?.parse().ok()?))
        })
        .collect()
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
    use mavlink::{MavHeader, MavlinkVersion, MessageData};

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

    #[test]
    fn the_packer_keeps_each_addresss_order_and_its_datagrams_within_the_limit() {
        let (a, b) = (addr(1), addr(2));
        let mut packer = DatagramPacker::new(10);
        // Frames are single bytes naming their order: a gets 0..7, b gets 100..103, with
        // one frame longer than the limit.
        for i in 0..7u8 {
            packer.push(a, &[i; 3][..1 + usize::from(i % 3)]);
            if i < 3 {
                packer.push(b, &[100 + i]);
            }
        }
        packer.push(b, &[103; 12]);
        let datagrams = packer.finish();
        for (_, bytes, frames) in &datagrams {
            assert!(bytes.len() <= 10 || *frames == 1, "{bytes:?}");
        }
        let joined =
            |to| -> Vec<u8> { datagrams.iter().filter(|d| d.0 == to).flat_map(|d| d.1.clone()).collect() };
        assert_eq!(joined(a), [0, 1, 1, 2, 2, 2, 3, 4, 4, 5, 5, 5, 6]);
        assert_eq!(joined(b), [[100, 101, 102].as_slice(), &[103; 12]].concat());
        // 13 bytes to a fit in two datagrams of ≤ 10 (frames are not split); b needs two.
        let count = |to| datagrams.iter().filter(|d| d.0 == to).count();
        assert_eq!((count(a), count(b)), (2, 2));
        let frames: usize = datagrams.iter().map(|d| d.2).sum();
        assert_eq!(frames, 11);
    }

    #[tokio::test]
    async fn a_batch_packs_frames_per_peer_in_order_with_each_peers_sequence() {
        let link = link(|c| c).await;
        let (a, b) = (client().await, client().await);
        for peer in [&a, &b] {
            peer.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
            recv_within(&link).await;
        }
        let a_addr = a.local_addr().unwrap();
        let ack = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        // Ten to all, a reply to `a` in the middle, and one to an address that is no peer.
        let stranger = client().await;
        let messages: Vec<(Recipient, MavMessage)> = (0..10)
            .map(|i| (Recipient::All, system_time(i)))
            .chain([(Recipient::One(a_addr), ack.clone())])
            .chain((10..12).map(|i| (Recipient::All, system_time(i))))
            .chain([(Recipient::One(stranger.local_addr().unwrap()), system_time(99))])
            .collect();
        let sent = link.send_batch(messages.iter().map(|(to, m)| (*to, m))).await.unwrap();
        assert_eq!(sent, 12 + 1 + 12 + 1);
        let mut a_frames = Vec::new();
        let mut a_datagrams = 0;
        while a_frames.len() < 13 {
            let d = recv_datagram(&a).await;
            a_datagrams += 1;
            a_frames.extend(d.frames);
        }
        let mut b_frames = Vec::new();
        while b_frames.len() < 12 {
            b_frames.extend(recv_datagram(&b).await.frames);
        }
        let a_messages: Vec<_> = a_frames.iter().map(|f| f.message.clone().unwrap()).collect();
        let expected: Vec<MavMessage> = messages.iter().take(13).map(|(_, m)| m.clone()).collect();
        assert_eq!(a_messages, expected, "a's frames in the order given, its reply included");
        let b_messages: Vec<_> = b_frames.iter().map(|f| f.message.clone().unwrap()).collect();
        assert_eq!(b_messages, (0..12).map(system_time).collect::<Vec<_>>());
        // Each peer's own sequence, with no gap in b's for a's reply.
        assert!(a_frames.iter().map(|f| f.sequence).eq(0..13));
        assert!(b_frames.iter().map(|f| f.sequence).eq(0..12));
        // SYSTEM_TIME is 23 bytes framed, so 13 frames fit in one datagram of 1200.
        assert_eq!(a_datagrams, 1);
        assert_eq!(recv_datagram(&stranger).await.frames[0].message, Some(system_time(99)));
        let stats = link.stats();
        assert_eq!((stats.frames_sent, stats.datagrams_sent), (26, 3));
    }

    #[tokio::test]
    async fn a_message_that_cannot_be_encoded_is_skipped_and_the_rest_still_sent() {
        use crate::proto::encode::RawMessage;
        let link = link(|c| c).await;
        let a = client().await;
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        recv_within(&link).await;
        let heartbeat = RawMessage { message_id: HEARTBEAT_DATA::ID, payload: vec![0; 9] };
        let unknown = RawMessage { message_id: 60_000, payload: vec![1; 4] };
        let messages = [&heartbeat, &unknown, &heartbeat];
        let result = link.send_batch(messages.into_iter().map(|m| (Recipient::All, m))).await;
        assert!(matches!(result, Err(LinkError::Encode(EncodeError::UnknownMessage(60_000)))), "{result:?}");
        let frames = recv_datagram(&a).await.frames;
        // Both heartbeats, with no sequence number spent on the one that was skipped.
        assert_eq!(
            frames.iter().map(|f| (f.message_id, f.sequence)).collect::<Vec<_>>(),
            [(HEARTBEAT_DATA::ID, 0), (HEARTBEAT_DATA::ID, 1)]
        );
        assert_eq!(link.stats().frames_sent, 2);
    }

    #[tokio::test]
    async fn a_large_batch_is_split_into_datagrams_no_longer_than_the_limit() {
        let link = link(|c| c).await;
        let a = client().await;
        a.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
        recv_within(&link).await;
        let text = crate::proto::build::statustext(
            mavlink::dialects::common::MavSeverity::MAV_SEVERITY_INFO,
            &"x".repeat(50),
        );
        let messages = vec![text; 40];
        link.send_batch(messages.iter().map(|m| (Recipient::All, m))).await.unwrap();
        let (mut frames, mut datagrams) = (0, 0);
        let mut buf = vec![0u8; MAX_DATAGRAM_LEN];
        while frames < 40 {
            let (n, _) =
                tokio::time::timeout(Duration::from_secs(2), a.recv_from(&mut buf)).await.unwrap().unwrap();
            assert!(n <= MAX_BATCH_DATAGRAM_LEN, "{n} bytes");
            frames += decode_datagram(&buf[..n]).frames.len();
            datagrams += 1;
        }
        // Each frame is 63 bytes (12 of framing, a 51-byte payload once the zero extension
        // fields are cut): 19 fit in 1200 bytes, so 40 take three datagrams.
        assert_eq!(frames, 40);
        assert_eq!(datagrams, 3);
    }

    /// Two sockets of /proc/net/udp as this machine prints them: 127.0.0.1:12345 (inode 4242,
    /// 17 drops) and 0.0.0.0:12346 (inode 4243, 5 drops).
    fn udp_table() -> String {
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
            \x20 101: 0100007F:3039 00000000:0000 07 00000000:00000000 00:00000000 00000000  1000        0 4242 2 0000000000000000 17\n\
            \x20 102: 00000000:303A 00000000:0000 07 00000000:00000000 00:00000000 00000000  1000        0 4243 2 0000000000000000 5\n";
        // The sample is written as a little-endian machine prints it.
        table.replace("0100007F", &format!("{:08X}", u32::from_ne_bytes([127, 0, 0, 1])))
    }

    #[test]
    fn socket_drops_are_read_from_the_kernels_table_by_address_and_port() {
        let table = udp_table();
        assert_eq!(socket_drops(&table, "127.0.0.1:12345".parse().unwrap()), Some(17));
        assert_eq!(socket_drops(&table, "127.0.0.1:12346".parse().unwrap()), Some(5), "bound to 0.0.0.0");
        assert_eq!(socket_drops(&table, "127.0.0.2:12345".parse().unwrap()), None);
        assert_eq!(socket_drops(&table, "127.0.0.1:1".parse().unwrap()), None);
    }

    #[test]
    fn a_processs_udp_sockets_are_found_by_inode() {
        let table = udp_table();
        assert_eq!(
            udp_table_sockets(&table),
            [("127.0.0.1:12345".parse().unwrap(), 4242), ("0.0.0.0:12346".parse().unwrap(), 4243)]
        );
        if cfg!(target_os = "linux") {
            let socket = std::net::UdpSocket::bind(LOOPBACK).unwrap();
            let ours = udp_sockets_of_process(std::process::id()).unwrap();
            assert!(ours.contains(&socket.local_addr().unwrap()), "{ours:?}");
        }
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn the_kernel_counts_exactly_the_datagrams_a_full_buffer_dropped() {
        // A socket with the smallest receive buffer, not read while 500 datagrams arrive:
        // what it then holds plus what the kernel says it dropped is all that was sent.
        let link = MavLink::bind(LinkConfig::new(LOOPBACK.parse().unwrap(), 1, 1).recv_buffer_bytes(1))
            .await
            .unwrap();
        assert_eq!(link.kernel_drops(), Some(0));
        let sender = std::net::UdpSocket::bind(LOOPBACK).unwrap();
        let frame = heartbeat_bytes(false);
        for _ in 0..500 {
            sender.send_to(&frame, link.local_addr()).unwrap();
        }
        let mut held = 0;
        while tokio::time::timeout(Duration::from_millis(100), link.recv()).await.is_ok() {
            held += 1;
        }
        let dropped = link.kernel_drops().unwrap();
        assert!(dropped > 0, "a 1-byte buffer (the kernel's minimum) holds fewer than 500");
        assert_eq!(held + dropped, 500);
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
        // Every client kept open: a dropped one frees its port for the next, which would
        // then be the same peer again.
        let mut clients = Vec::new();
        for _ in 0..20 {
            let s = client().await;
            s.send_to(&heartbeat_bytes(false), link.local_addr()).await.unwrap();
            recv_within(&link).await;
            senders.push(s.local_addr().unwrap());
            clients.push(s);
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
