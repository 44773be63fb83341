//! A fault-injecting UDP proxy between the ground and one vehicle, for fault tests.
//!
//! The ground talks to the proxy's ground-facing address as if it were the vehicle; the
//! vehicle pushes its telemetry to the vehicle-facing address as if it were the ground. Each
//! direction has its own [`FaultModel`]: packets are dropped, delayed (mean ± uniform
//! jitter, which also reorders them), duplicated, or held back on purpose so that the next
//! one overtakes them; the queue is bounded in count and every delay in time.
//!
//! - [`FaultSchedule`]: the pure part. A packet offered at time t comes out at the times it
//!   decides, from a seeded ChaCha generator, with counters of everything it did. No
//!   sockets, no clock: tested alone.
//! - [`FaultProxy`]: the shell. Two loopback UDP sockets and a thread running the two
//!   schedules against the wall clock; a direction can be blackholed at runtime (to silence
//!   a vehicle's HEARTBEAT), and one message id can be cut out of every datagram going one
//!   way (a vehicle whose GPS_GLOBAL_ORIGIN never arrives). It binds and forwards on
//!   127.0.0.0/8 only.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The largest UDP payload: a datagram is never cut short.
const MAX_DATAGRAM_LEN: usize = 65_535;

#[derive(Debug, thiserror::Error)]
pub enum ProxyError {
    #[error("fault model ({direction}): {field} = {value} {why}")]
    Model { direction: &'static str, field: &'static str, value: f64, why: &'static str },
    #[error("fault proxy: {what} {addr} is outside 127.0.0.0/8 (the proxy stays on loopback)")]
    NotLoopback { what: &'static str, addr: SocketAddr },
    #[error("fault proxy: cannot bind {what} socket on {addr}: {source}")]
    Bind {
        what: &'static str,
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("fault proxy: starting its thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// What happens to the packets of one direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultModel {
    /// Chance that a packet is lost. [0..=1]
    pub drop_probability: f64,
    /// Mean one-way delay. [s]
    pub delay_mean_s: f64,
    /// Half-width of the uniform delay spread: delays lie in mean ± jitter. [s]
    pub delay_jitter_s: f64,
    /// Chance that a packet is delivered twice (the copy with its own delay). [0..=1]
    pub duplicate_probability: f64,
    /// Chance that a packet is held back [`FaultModel::reorder_hold_s`] longer, so that
    /// later ones overtake it. [0..=1]
    pub reorder_probability: f64,
    /// How long a reordered packet is held back beyond its delay. [s]
    pub reorder_hold_s: f64,
    /// Packets waiting at once; more are lost (counted as overflow).
    pub max_queued: usize,
    /// No delay, reorder hold included, exceeds this. [s]
    pub max_delay_s: f64,
}

impl FaultModel {
    /// Every packet through at once.
    pub const PERFECT: FaultModel = FaultModel {
        drop_probability: 0.0,
        delay_mean_s: 0.0,
        delay_jitter_s: 0.0,
        duplicate_probability: 0.0,
        reorder_probability: 0.0,
        reorder_hold_s: 0.0,
        max_queued: 4096,
        max_delay_s: 1.0,
    };

    /// Loss and a uniformly jittered delay, nothing else.
    pub fn lossy(drop_probability: f64, delay_mean_s: f64, delay_jitter_s: f64) -> FaultModel {
        FaultModel { drop_probability, delay_mean_s, delay_jitter_s, ..FaultModel::PERFECT }
    }

    /// Why these settings cannot be used, naming the field.
    pub fn check(&self, direction: &'static str) -> Result<(), ProxyError> {
        let bad = |field, value, why| Err(ProxyError::Model { direction, field, value, why });
        for (field, value) in [
            ("drop_probability", self.drop_probability),
            ("duplicate_probability", self.duplicate_probability),
            ("reorder_probability", self.reorder_probability),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return bad(field, value, "is not a probability in [0, 1]");
            }
        }
        for (field, value) in [
            ("delay_mean_s", self.delay_mean_s),
            ("delay_jitter_s", self.delay_jitter_s),
            ("reorder_hold_s", self.reorder_hold_s),
            ("max_delay_s", self.max_delay_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, value, "must be a finite number of seconds ≥ 0");
            }
        }
        if self.delay_jitter_s > self.delay_mean_s {
            return bad(
                "delay_jitter_s",
                self.delay_jitter_s,
                "exceeds delay_mean_s (delays would be negative)",
            );
        }
        if self.delay_mean_s + self.delay_jitter_s > self.max_delay_s {
            return bad("max_delay_s", self.max_delay_s, "is below delay_mean_s + delay_jitter_s");
        }
        if self.max_queued == 0 {
            return bad("max_queued", 0.0, "must be at least 1");
        }
        Ok(())
    }
}

/// What one direction did, packet by packet.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DirectionCounters {
    /// Packets offered.
    pub received: u64,
    /// Lost on purpose (the drop probability).
    pub dropped: u64,
    /// Lost because the direction was blackholed.
    pub blackholed: u64,
    /// Lost because the queue was full.
    pub overflowed: u64,
    /// Extra copies scheduled.
    pub duplicated: u64,
    /// Held back on purpose (the reorder probability).
    pub held_back: u64,
    /// Copies handed out for sending.
    pub delivered: u64,
    /// Delivered after a packet offered later than them had been delivered.
    pub delivered_out_of_order: u64,
    /// Sends the socket refused (shell only).
    pub send_failed: u64,
}

impl std::fmt::Display for DirectionCounters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} in, {} out ({} out of order), {} dropped, {} blackholed, {} overflowed, {} duplicated, {} held back, {} send errors",
            self.received,
            self.delivered,
            self.delivered_out_of_order,
            self.dropped,
            self.blackholed,
            self.overflowed,
            self.duplicated,
            self.held_back,
            self.send_failed
        )
    }
}

/// One direction's faults, as a pure schedule: packets offered at a time, handed back when
/// due. Time is seconds on any clock that does not go back.
#[derive(Debug, Clone)]
pub struct FaultSchedule<P> {
    model: FaultModel,
    rng: ChaCha8Rng,
    /// Keyed by (delivery time in ns, copy number): ties leave in the order they came.
    queue: BTreeMap<(u64, u64), (u64, P)>,
    /// Copies scheduled so far (the tie breaker).
    copies: u64,
    /// Packets offered so far (each copy remembers its packet's number).
    offered: u64,
    /// The highest packet number delivered yet.
    newest_delivered: Option<u64>,
    blackholed: bool,
    counters: DirectionCounters,
}

impl<P: Clone> FaultSchedule<P> {
    /// `direction` names it in errors ("to vehicle").
    pub fn new(model: FaultModel, seed: u64, direction: &'static str) -> Result<Self, ProxyError> {
        model.check(direction)?;
        Ok(FaultSchedule {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            queue: BTreeMap::new(),
            copies: 0,
            offered: 0,
            newest_delivered: None,
            blackholed: false,
            counters: DirectionCounters::default(),
        })
    }

    pub fn model(&self) -> &FaultModel {
        &self.model
    }

    pub fn counters(&self) -> DirectionCounters {
        self.counters
    }

    /// While on, every packet offered is lost (and counted as blackholed).
    pub fn set_blackhole(&mut self, on: bool) {
        self.blackholed = on;
    }

    pub fn is_blackholed(&self) -> bool {
        self.blackholed
    }

    /// Packets waiting.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// A packet arriving at `now_s` [s]: the delivery times it was given (none if lost).
    pub fn offer(&mut self, now_s: f64, packet: P) -> Vec<f64> {
        self.counters.received += 1;
        let number = self.offered;
        self.offered += 1;
        if self.blackholed {
            self.counters.blackholed += 1;
            return Vec::new();
        }
        // Every random draw happens for every packet, so a seed gives the same decisions
        // for the same packet count whatever the settings of other draws.
        let dropped = self.rng.gen_bool(self.model.drop_probability);
        let duplicated = self.rng.gen_bool(self.model.duplicate_probability);
        let held_back = self.rng.gen_bool(self.model.reorder_probability);
        let delays = [self.draw_delay_s(held_back), self.draw_delay_s(false)];
        if dropped {
            self.counters.dropped += 1;
            return Vec::new();
        }
        if held_back {
            self.counters.held_back += 1;
        }
        let copies = if duplicated { 2 } else { 1 };
        let mut times = Vec::with_capacity(copies);
        for delay_s in delays.into_iter().take(copies) {
            if self.queue.len() >= self.model.max_queued {
                self.counters.overflowed += 1;
                continue;
            }
            let due_s = now_s + delay_s;
            self.queue.insert((to_ns(due_s), self.copies), (number, packet.clone()));
            self.copies += 1;
            times.push(due_s);
        }
        if times.len() == 2 {
            self.counters.duplicated += 1;
        }
        times
    }

    /// When the next packet is due, if one waits. [s]
    pub fn next_due_s(&self) -> Option<f64> {
        self.queue.keys().next().map(|&(ns, _)| ns as f64 * 1e-9)
    }

    /// Every packet due by `now_s` [s], in delivery order.
    pub fn take_due(&mut self, now_s: f64) -> Vec<P> {
        let now_ns = to_ns(now_s);
        let mut due = Vec::new();
        while let Some(entry) = self.queue.first_entry() {
            if entry.key().0 > now_ns {
                break;
            }
            let (number, packet) = entry.remove();
            self.counters.delivered += 1;
            match self.newest_delivered {
                Some(newest) if number < newest => self.counters.delivered_out_of_order += 1,
                _ => self.newest_delivered = Some(number),
            }
            due.push(packet);
        }
        due
    }

    /// The shell could not send a delivered packet.
    pub fn note_send_failure(&mut self) {
        self.counters.send_failed += 1;
    }

    /// Mean ± jitter, plus the reorder hold when held back, never beyond the maximum. [s]
    fn draw_delay_s(&mut self, held_back: bool) -> f64 {
        let spread = self.rng.gen_range(-1.0..=1.0) * self.model.delay_jitter_s;
        let hold = if held_back { self.model.reorder_hold_s } else { 0.0 };
        (self.model.delay_mean_s + spread + hold).clamp(0.0, self.model.max_delay_s)
    }
}

/// Seconds to whole nanoseconds, for exact ordering keys; negative times count as 0.
fn to_ns(time_s: f64) -> u64 {
    (time_s.max(0.0) * 1e9).round() as u64
}

/// Which way a packet goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Ground → vehicle: commands and setpoints.
    ToVehicle,
    /// Vehicle → ground: HEARTBEAT, telemetry, acknowledgements.
    ToGround,
}

impl Direction {
    fn index(self) -> usize {
        match self {
            Direction::ToVehicle => 0,
            Direction::ToGround => 1,
        }
    }
}

/// Where a proxy sits and what it does to each direction.
#[derive(Debug, Clone)]
pub struct ProxyConfig {
    /// Where the ground listens for this vehicle: telemetry is forwarded there.
    pub ground: SocketAddr,
    /// The vehicle's own address; `None` follows the sender of the latest datagram on the
    /// vehicle-facing socket, so a restarted vehicle on a new port is found again (ground
    /// packets before the vehicle's first one are lost).
    pub vehicle: Option<SocketAddr>,
    pub to_vehicle: FaultModel,
    pub to_ground: FaultModel,
    /// Seeds both directions (each its own stream).
    pub seed: u64,
    /// Both sockets bind here (port 0: free ports).
    pub bind: SocketAddr,
}

impl ProxyConfig {
    /// The same faults both ways, free loopback ports, the vehicle address learned.
    pub fn symmetric(ground: SocketAddr, faults: FaultModel, seed: u64) -> ProxyConfig {
        ProxyConfig {
            ground,
            vehicle: None,
            to_vehicle: faults,
            to_ground: faults,
            seed,
            bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0),
        }
    }
}

/// Whether a datagram holds a SET_POSITION_TARGET_LOCAL_NED frame (CRC checked).
fn holds_a_setpoint(datagram: &[u8]) -> bool {
    use mavlink::MessageData as _;
    let setpoint = mavlink::dialects::common::SET_POSITION_TARGET_LOCAL_NED_DATA::ID;
    rendezvous_common::proto::decode_datagram(datagram).frames.iter().any(|f| f.message_id == setpoint)
}

/// `datagram` without its MAVLink frames of message `message_id` (v1 and v2, signed or not;
/// bytes that are no frame are kept as they are); `None` when nothing is left.
fn without_message(datagram: &[u8], message_id: u32) -> Option<Vec<u8>> {
    let mut kept = Vec::with_capacity(datagram.len());
    let mut at = 0;
    while at < datagram.len() {
        let rest = &datagram[at..];
        let frame = match rest {
            [0xFD, len, incompat, _, _, _, _, a, b, c, ..] => {
                let signature = if incompat & 0x01 != 0 { 13 } else { 0 };
                Some((12 + usize::from(*len) + signature, u32::from_le_bytes([*a, *b, *c, 0])))
            }
            [0xFE, len, _, _, _, id, ..] => Some((8 + usize::from(*len), u32::from(*id))),
            _ => None,
        };
        match frame {
            Some((frame_len, id)) if frame_len <= rest.len() => {
                if id != message_id {
                    kept.extend_from_slice(&rest[..frame_len]);
                }
                at += frame_len;
            }
            _ => {
                kept.push(rest[0]);
                at += 1;
            }
        }
    }
    (!kept.is_empty()).then_some(kept)
}

fn is_loopback(addr: &SocketAddr) -> bool {
    match addr.ip() {
        IpAddr::V4(ip) => ip.is_loopback(),
        IpAddr::V6(ip) => ip.to_ipv4_mapped().is_some_and(|ip| ip.is_loopback()),
    }
}

fn require_loopback(what: &'static str, addr: SocketAddr) -> Result<(), ProxyError> {
    if is_loopback(&addr) { Ok(()) } else { Err(ProxyError::NotLoopback { what, addr }) }
}

/// What the shell and the handle share.
struct Shared {
    /// Indexed by [`Direction::index`].
    schedules: [FaultSchedule<Vec<u8>>; 2],
    /// Given, or the latest sender on the vehicle-facing socket.
    vehicle: Option<SocketAddr>,
    vehicle_given: bool,
    /// Datagrams from a source outside 127.0.0.0/8, ignored.
    foreign: u64,
    /// When a datagram holding a SET_POSITION_TARGET_LOCAL_NED was last sent to the vehicle.
    last_setpoint_sent: Option<Instant>,
    /// The message id cut out of each direction's datagrams, by [`Direction::index`].
    stripped: [Option<u32>; 2],
}

/// A running proxy; stops when dropped.
pub struct FaultProxy {
    ground_facing: SocketAddr,
    vehicle_facing: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FaultProxy {
    /// Binds both sockets and starts forwarding.
    pub fn start(config: ProxyConfig) -> Result<FaultProxy, ProxyError> {
        require_loopback("bind address", config.bind)?;
        require_loopback("ground address", config.ground)?;
        if let Some(vehicle) = config.vehicle {
            require_loopback("vehicle address", vehicle)?;
        }
        let schedules = [
            FaultSchedule::new(config.to_vehicle, config.seed, "to vehicle")?,
            FaultSchedule::new(config.to_ground, config.seed ^ 0x9e37_79b9_7f4a_7c15, "to ground")?,
        ];
        let bind = |what| {
            let socket = std::net::UdpSocket::bind(config.bind).map_err(|source| ProxyError::Bind {
                what,
                addr: config.bind,
                source,
            })?;
            socket.set_nonblocking(true).map_err(|source| ProxyError::Bind {
                what,
                addr: config.bind,
                source,
            })?;
            Ok::<_, ProxyError>(socket)
        };
        let ground_socket = bind("ground-facing")?;
        let vehicle_socket = bind("vehicle-facing")?;
        let local = |socket: &std::net::UdpSocket, what| {
            socket.local_addr().map_err(|source| ProxyError::Bind { what, addr: config.bind, source })
        };
        let ground_facing = local(&ground_socket, "ground-facing")?;
        let vehicle_facing = local(&vehicle_socket, "vehicle-facing")?;
        let shared = Arc::new(Mutex::new(Shared {
            schedules,
            vehicle: config.vehicle,
            vehicle_given: config.vehicle.is_some(),
            foreign: 0,
            last_setpoint_sent: None,
            stripped: [None; 2],
        }));
        let (stop, stopped) = tokio::sync::oneshot::channel();
        let runtime =
            tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(ProxyError::Thread)?;
        let thread_shared = Arc::clone(&shared);
        let ground = config.ground;
        let thread = std::thread::Builder::new()
            .name(format!("fault-proxy-{}", ground_facing.port()))
            .spawn(move || {
                runtime.block_on(async move {
                    // Sockets made non-blocking above; tokio only needs them registered.
                    let (Ok(ground_socket), Ok(vehicle_socket)) = (
                        tokio::net::UdpSocket::from_std(ground_socket),
                        tokio::net::UdpSocket::from_std(vehicle_socket),
                    ) else {
                        return;
                    };
                    forward(ground_socket, vehicle_socket, ground, thread_shared, stopped).await;
                });
            })
            .map_err(ProxyError::Thread)?;
        Ok(FaultProxy { ground_facing, vehicle_facing, shared, stop: Some(stop), thread: Some(thread) })
    }

    /// Give this to the ground as the vehicle's address (`--vehicle-addr`).
    pub fn ground_facing_addr(&self) -> SocketAddr {
        self.ground_facing
    }

    /// Give this to the vehicle as where the ground is (`--api-target`).
    pub fn vehicle_facing_addr(&self) -> SocketAddr {
        self.vehicle_facing
    }

    /// Loses everything going `direction` from now on (or, with `false`, no longer).
    pub fn blackhole(&self, direction: Direction, on: bool) {
        self.lock().schedules[direction.index()].set_blackhole(on);
    }

    /// Cuts every frame of message `message_id` out of what goes `direction` from now on
    /// (`None`: none).
    pub fn strip_message(&self, direction: Direction, message_id: Option<u32>) {
        self.lock().stripped[direction.index()] = message_id;
    }

    pub fn counters(&self, direction: Direction) -> DirectionCounters {
        self.lock().schedules[direction.index()].counters()
    }

    /// Datagrams from outside 127.0.0.0/8 that were ignored.
    pub fn foreign_datagrams(&self) -> u64 {
        self.lock().foreign
    }

    /// When the proxy last sent the vehicle a setpoint (SET_POSITION_TARGET_LOCAL_NED):
    /// what starts a vehicle's offboard-loss timeout (COM_OF_LOSS_T) once the ground stops.
    pub fn last_setpoint_sent(&self) -> Option<Instant> {
        self.lock().last_setpoint_sent
    }

    /// One line per direction, for test output.
    pub fn summary(&self) -> String {
        let shared = self.lock();
        format!(
            "to vehicle: {}; to ground: {}",
            shared.schedules[Direction::ToVehicle.index()].counters(),
            shared.schedules[Direction::ToGround.index()].counters()
        )
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic while holding the lock leaves plain counters behind: still readable.
        self.shared.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The shell's loop: receive on either socket into its schedule, send what is due.
async fn forward(
    ground_socket: tokio::net::UdpSocket,
    vehicle_socket: tokio::net::UdpSocket,
    ground: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    mut stopped: tokio::sync::oneshot::Receiver<()>,
) {
    let lock = || shared.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let epoch = Instant::now();
    let now_s = move || epoch.elapsed().as_secs_f64();
    let mut from_ground = vec![0u8; MAX_DATAGRAM_LEN];
    let mut from_vehicle = vec![0u8; MAX_DATAGRAM_LEN];
    loop {
        let next_due_s = {
            let shared = lock();
            shared.schedules.iter().filter_map(FaultSchedule::next_due_s).reduce(f64::min)
        };
        let wake = match next_due_s {
            Some(due_s) => epoch + Duration::from_secs_f64(due_s),
            // Nothing waits: sleep until a datagram comes.
            None => Instant::now() + Duration::from_secs(3600),
        };
        tokio::select! {
            _ = &mut stopped => return,
            received = ground_socket.recv_from(&mut from_ground) => {
                if let Ok((len, from)) = received {
                    let mut shared = lock();
                    if is_loopback(&from) {
                        let packet = match shared.stripped[Direction::ToVehicle.index()] {
                            Some(id) => without_message(&from_ground[..len], id),
                            None => Some(from_ground[..len].to_vec()),
                        };
                        if let Some(packet) = packet {
                            shared.schedules[Direction::ToVehicle.index()].offer(now_s(), packet);
                        }
                    } else {
                        shared.foreign += 1;
                    }
                }
            }
            received = vehicle_socket.recv_from(&mut from_vehicle) => {
                if let Ok((len, from)) = received {
                    let mut shared = lock();
                    if is_loopback(&from) {
                        if !shared.vehicle_given {
                            shared.vehicle = Some(from);
                        }
                        let packet = match shared.stripped[Direction::ToGround.index()] {
                            Some(id) => without_message(&from_vehicle[..len], id),
                            None => Some(from_vehicle[..len].to_vec()),
                        };
                        if let Some(packet) = packet {
                            shared.schedules[Direction::ToGround.index()].offer(now_s(), packet);
                        }
                    } else {
                        shared.foreign += 1;
                    }
                }
            }
            () = tokio::time::sleep_until(wake.into()) => {}
        }
        let (to_vehicle, to_ground, vehicle) = {
            let mut shared = lock();
            let now = now_s();
            let to_vehicle = shared.schedules[Direction::ToVehicle.index()].take_due(now);
            let to_ground = shared.schedules[Direction::ToGround.index()].take_due(now);
            (to_vehicle, to_ground, shared.vehicle)
        };
        let mut failures = [0u64; 2];
        let mut setpoint_sent = None;
        for packet in &to_vehicle {
            // Not yet heard from the vehicle: nowhere to send (counted as a send failure).
            let sent = match vehicle {
                Some(vehicle) => vehicle_socket.send_to(packet, vehicle).await.is_ok(),
                None => false,
            };
            failures[Direction::ToVehicle.index()] += u64::from(!sent);
            if sent && holds_a_setpoint(packet) {
                setpoint_sent = Some(Instant::now());
            }
        }
        if setpoint_sent.is_some() {
            lock().last_setpoint_sent = setpoint_sent;
        }
        for packet in &to_ground {
            let sent = ground_socket.send_to(packet, ground).await.is_ok();
            failures[Direction::ToGround.index()] += u64::from(!sent);
        }
        if failures != [0, 0] {
            let mut shared = lock();
            for (schedule, count) in shared.schedules.iter_mut().zip(failures) {
                for _ in 0..count {
                    schedule.note_send_failure();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stripped_message_leaves_the_other_frames_of_a_datagram_intact() {
        use mavlink::dialects::common::{GPS_GLOBAL_ORIGIN_DATA, HEARTBEAT_DATA, MavMessage};
        use rendezvous_common::proto::{Encoder, decode_datagram};
        let encoder = Encoder::new(1, 1);
        let heartbeat = encoder.encode(0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())).unwrap();
        let origin = MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA::default());
        let origin = encoder.encode(1, &origin).unwrap();
        // Heartbeat, origin, a stray byte, heartbeat: the origin goes, the rest stays in order.
        let datagram = [heartbeat.clone(), origin.clone(), vec![0x55], heartbeat.clone()].concat();
        let kept = without_message(&datagram, 49).unwrap();
        assert_eq!(kept, [heartbeat.clone(), vec![0x55], heartbeat.clone()].concat());
        let ids: Vec<u32> = decode_datagram(&kept).frames.iter().map(|f| f.message_id).collect();
        assert_eq!(ids, [0, 0]);
        assert_eq!(without_message(&origin, 49), None, "nothing left, nothing sent");
        assert_eq!(without_message(&datagram, 33).as_deref(), Some(&datagram[..]), "another id: untouched");
        // A frame cut short is no frame: kept byte for byte.
        assert_eq!(
            without_message(&origin[..origin.len() - 3], 49).as_deref(),
            Some(&origin[..origin.len() - 3])
        );
    }

    fn schedule(model: FaultModel, seed: u64) -> FaultSchedule<u32> {
        FaultSchedule::new(model, seed, "test").unwrap()
    }

    /// Offers packets 0..n every `period_s`, taking what is due as time passes in 1 ms
    /// steps; returns (delivery time, packet) for every copy delivered.
    fn run(s: &mut FaultSchedule<u32>, n: u32, period_s: f64) -> Vec<(f64, u32)> {
        let mut out = Vec::new();
        let end_s = f64::from(n) * period_s + s.model().max_delay_s + 0.01;
        let mut next = 0;
        let mut k = 0u32;
        loop {
            let now_s = f64::from(k) * 1e-3;
            while next < n && f64::from(next) * period_s <= now_s + 1e-12 {
                s.offer(f64::from(next) * period_s, next);
                next += 1;
            }
            out.extend(s.take_due(now_s).into_iter().map(|p| (now_s, p)));
            if now_s > end_s {
                return out;
            }
            k += 1;
        }
    }

    #[test]
    fn a_perfect_link_delivers_everything_at_once_in_order() {
        let mut s = schedule(FaultModel::PERFECT, 1);
        for k in 0..10 {
            assert_eq!(s.offer(f64::from(k), k), vec![f64::from(k)]);
        }
        assert_eq!(s.take_due(100.0), (0..10).collect::<Vec<_>>());
        let c = s.counters();
        assert_eq!((c.received, c.delivered, c.dropped, c.delivered_out_of_order), (10, 10, 0, 0));
    }

    #[test]
    fn delays_stay_within_mean_plus_minus_jitter_and_average_the_mean() {
        let mut s = schedule(FaultModel::lossy(0.0, 0.050, 0.020), 7);
        let mut delays = Vec::new();
        for k in 0..10_000 {
            let at = f64::from(k) * 0.02;
            let times = s.offer(at, k);
            assert_eq!(times.len(), 1);
            delays.push(times[0] - at);
            s.take_due(at);
        }
        let (lo, hi) = delays.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &d| (lo.min(d), hi.max(d)));
        assert!(lo >= 0.030 - 1e-9 && hi <= 0.070 + 1e-9, "{lo}..{hi}");
        // Uniform on [30, 70] ms: spans nearly all of it, mean 50 ms (σ of the mean ≈ 0.12 ms).
        assert!(lo < 0.031 && hi > 0.069, "{lo}..{hi}");
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((mean - 0.050).abs() < 0.0006, "mean {mean}");
    }

    #[test]
    fn the_drop_rate_matches_the_probability() {
        let mut s = schedule(FaultModel::lossy(0.2, 0.0, 0.0), 3);
        let delivered = run(&mut s, 20_000, 0.001).len();
        // Binomial(20000, 0.8): σ ≈ 57 packets.
        assert!((delivered as f64 - 16_000.0).abs() < 300.0, "{delivered}");
        let c = s.counters();
        assert_eq!(c.dropped + c.delivered, 20_000);
        assert_eq!(c.received, 20_000);
    }

    #[test]
    fn the_same_seed_makes_the_same_decisions() {
        let model = FaultModel {
            duplicate_probability: 0.1,
            reorder_probability: 0.1,
            reorder_hold_s: 0.03,
            ..FaultModel::lossy(0.1, 0.02, 0.01)
        };
        let a = run(&mut schedule(model, 42), 2000, 0.005);
        let b = run(&mut schedule(model, 42), 2000, 0.005);
        let c = run(&mut schedule(model, 43), 2000, 0.005);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn jitter_larger_than_the_period_reorders() {
        // 20 ms between packets, delays spread over 40 ms: neighbours often swap.
        let mut s = schedule(FaultModel::lossy(0.0, 0.050, 0.020), 5);
        let out = run(&mut s, 1000, 0.020);
        assert_eq!(out.len(), 1000);
        let swaps = out.windows(2).filter(|w| w[1].1 < w[0].1).count();
        assert!(swaps > 50, "{swaps} swaps");
        assert_eq!(s.counters().delivered_out_of_order as usize, {
            // Independently: a packet is late when a higher number left before it.
            let mut newest = None;
            out.iter()
                .filter(|(_, p)| {
                    let late = newest.is_some_and(|n| *p < n);
                    newest = newest.max(Some(*p));
                    late
                })
                .count()
        });
        // Without jitter the same delay keeps the order.
        let mut steady = schedule(FaultModel::lossy(0.0, 0.050, 0.0), 5);
        let out = run(&mut steady, 1000, 0.020);
        assert!(out.windows(2).all(|w| w[1].1 > w[0].1));
    }

    #[test]
    fn held_back_packets_are_overtaken() {
        let model = FaultModel {
            reorder_probability: 0.25,
            reorder_hold_s: 0.045,
            ..FaultModel::lossy(0.0, 0.01, 0.0)
        };
        let mut s = schedule(model, 9);
        let out = run(&mut s, 4000, 0.020);
        let held = s.counters().held_back;
        assert!((held as f64 - 1000.0).abs() < 100.0, "{held}");
        // Which were held, from their delays (10 ms, or 55 ms when held).
        let mut was_held = vec![false; 4000];
        for (at, p) in &out {
            was_held[*p as usize] = at - f64::from(*p) * 0.020 > 0.030;
        }
        assert_eq!(was_held.iter().filter(|&&h| h).count() as u64, held);
        // Held 45 ms on a 20 ms stream: overtaken unless the next two were held too.
        let overtaken = (0..3998).filter(|&k| was_held[k] && !(was_held[k + 1] && was_held[k + 2])).count();
        let at_the_end = (3998..4000).filter(|&k| was_held[k] && !was_held[3999]).count();
        assert_eq!(s.counters().delivered_out_of_order as usize, overtaken + at_the_end);
    }

    #[test]
    fn duplicates_come_out_twice_and_are_counted() {
        let model = FaultModel { duplicate_probability: 0.3, ..FaultModel::lossy(0.0, 0.02, 0.01) };
        let mut s = schedule(model, 11);
        let out = run(&mut s, 5000, 0.010);
        let c = s.counters();
        assert_eq!(out.len() as u64, 5000 + c.duplicated);
        assert!((c.duplicated as f64 - 1500.0).abs() < 150.0, "{}", c.duplicated);
        let mut seen = vec![0; 5000];
        for (_, p) in &out {
            seen[*p as usize] += 1;
        }
        assert_eq!(seen.iter().filter(|&&n| n == 2).count() as u64, c.duplicated);
        assert!(seen.iter().all(|&n| n == 1 || n == 2));
    }

    #[test]
    fn no_delay_exceeds_the_maximum_and_the_queue_is_bounded() {
        let model = FaultModel {
            reorder_probability: 1.0,
            reorder_hold_s: 10.0,
            max_queued: 5,
            max_delay_s: 0.1,
            ..FaultModel::lossy(0.0, 0.05, 0.02)
        };
        let mut s = schedule(model, 13);
        for k in 0..10 {
            let times = s.offer(0.0, k);
            assert!(times.iter().all(|&t| t <= 0.1 + 1e-12), "{times:?}");
        }
        assert_eq!(s.queued(), 5);
        assert_eq!(s.counters().overflowed, 5);
        assert_eq!(s.take_due(0.1), vec![0, 1, 2, 3, 4]);
        assert_eq!(s.next_due_s(), None);
    }

    #[test]
    fn a_blackhole_loses_everything_until_lifted() {
        let mut s = schedule(FaultModel::PERFECT, 1);
        s.offer(0.0, 1);
        s.set_blackhole(true);
        assert!(s.offer(0.1, 2).is_empty());
        s.set_blackhole(false);
        s.offer(0.2, 3);
        assert_eq!(s.take_due(1.0), vec![1, 3]);
        assert_eq!(s.counters().blackholed, 1);
    }

    #[test]
    fn bad_models_are_refused_naming_the_field() {
        let cases = [
            (FaultModel { drop_probability: 1.5, ..FaultModel::PERFECT }, "drop_probability"),
            (FaultModel { duplicate_probability: -0.1, ..FaultModel::PERFECT }, "duplicate_probability"),
            (FaultModel { reorder_probability: f64::NAN, ..FaultModel::PERFECT }, "reorder_probability"),
            (FaultModel::lossy(0.0, -0.01, 0.0), "delay_mean_s"),
            (FaultModel::lossy(0.0, 0.01, 0.02), "delay_jitter_s"),
            (FaultModel::lossy(0.0, 0.9, 0.2), "max_delay_s"),
            (FaultModel { max_queued: 0, ..FaultModel::PERFECT }, "max_queued"),
        ];
        for (model, field) in cases {
            let err = FaultSchedule::<u32>::new(model, 0, "to vehicle").unwrap_err().to_string();
            assert!(err.contains(field) && err.contains("to vehicle"), "{err}");
        }
    }

    #[test]
    fn the_proxy_refuses_anything_off_loopback() {
        let ground: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let outside: SocketAddr = "192.0.2.1:14540".parse().unwrap();
        let wildcard: SocketAddr = "0.0.0.0:0".parse().unwrap();
        let mut config = ProxyConfig::symmetric(outside, FaultModel::PERFECT, 0);
        let err = FaultProxy::start(config.clone()).err().expect("refused").to_string();
        assert!(err.contains("ground address 192.0.2.1:14540") && err.contains("127.0.0.0/8"), "{err}");
        config.ground = ground;
        config.vehicle = Some(outside);
        let err = FaultProxy::start(config.clone()).err().expect("refused").to_string();
        assert!(err.contains("vehicle address"), "{err}");
        config.vehicle = None;
        config.bind = wildcard;
        let err = FaultProxy::start(config).err().expect("refused").to_string();
        assert!(err.contains("bind address 0.0.0.0:0"), "{err}");
    }

    #[test]
    fn the_proxy_forwards_both_ways_and_blackholes_one() {
        use std::net::UdpSocket;
        let timeout = Some(Duration::from_secs(2));
        let ground = UdpSocket::bind("127.0.0.1:0").unwrap();
        let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
        ground.set_read_timeout(timeout).unwrap();
        vehicle.set_read_timeout(timeout).unwrap();
        let proxy = FaultProxy::start(ProxyConfig::symmetric(
            ground.local_addr().unwrap(),
            FaultModel::lossy(0.0, 0.01, 0.005),
            1,
        ))
        .unwrap();
        let mut buf = [0u8; 64];
        // The vehicle speaks first (its push), so the proxy learns where it is.
        vehicle.send_to(b"heartbeat", proxy.vehicle_facing_addr()).unwrap();
        let (n, from) = ground.recv_from(&mut buf).unwrap();
        assert_eq!((&buf[..n], from), (&b"heartbeat"[..], proxy.ground_facing_addr()));
        ground.send_to(b"setpoint", proxy.ground_facing_addr()).unwrap();
        let (n, from) = vehicle.recv_from(&mut buf).unwrap();
        assert_eq!((&buf[..n], from), (&b"setpoint"[..], proxy.vehicle_facing_addr()));
        proxy.blackhole(Direction::ToGround, true);
        vehicle.send_to(b"lost", proxy.vehicle_facing_addr()).unwrap();
        ground.send_to(b"still through", proxy.ground_facing_addr()).unwrap();
        let (n, _) = vehicle.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"still through");
        ground.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        assert!(ground.recv_from(&mut buf).is_err(), "the blackholed direction stays silent");
        let up = proxy.counters(Direction::ToGround);
        assert_eq!((up.received, up.delivered, up.blackholed), (2, 1, 1));
        let down = proxy.counters(Direction::ToVehicle);
        assert_eq!((down.received, down.delivered), (2, 2));
        assert!(proxy.summary().contains("1 blackholed"), "{}", proxy.summary());
        // A vehicle restarted on another port is followed once it speaks.
        proxy.blackhole(Direction::ToGround, false);
        let restarted = UdpSocket::bind("127.0.0.1:0").unwrap();
        restarted.set_read_timeout(timeout).unwrap();
        restarted.send_to(b"heartbeat", proxy.vehicle_facing_addr()).unwrap();
        ground.set_read_timeout(timeout).unwrap();
        let (n, _) = ground.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"heartbeat");
        ground.send_to(b"arm", proxy.ground_facing_addr()).unwrap();
        let (n, _) = restarted.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"arm");
    }
}
