//! The thin async shell around [`Sim`]: UDP links, pacing against the wall clock, shutdown.
//!
//! Sim time advances in fixed steps; the shell runs as many steps as the wall clock times the
//! speed factor asks for, hands each step every frame received since the previous one, and
//! sends what the steps return, packed into as few datagrams per peer as fit. Everything
//! that decides anything lives in [`Sim`].
//!
//! Pacing: one receiver task per link keeps a receive pending; the loop wakes every
//! [`WAKEUP_PERIOD`] of wall time (not every 1 ms step) or when a datagram arrives, and runs
//! the steps due by then, so a received frame is applied at the step it arrived in.
//!
//! Signing (docs/interop.md item 20): every link shares one [`SharedSigning`], off unless a key
//! is set ([`BoundLinks::signing`], `--signing-key`) or a SETUP_SIGNING the sim accepted
//! sets one ([`SigningChange`]); [`Stopped`] carries each link's counters of refused frames,
//! and a STATUSTEXT tells every peer and push target (QGroundControl at 14550 among them)
//! when frames were refused, at most every [`REFUSAL_REPORT_PERIOD`], so that an operator
//! whose commands go unanswered learns why.

use crate::sim::{Destination, Incoming, Outbound, SigningChange, Sim};
use rendezvous_common::link::{LinkConfig, LinkError, LinkStats, MavLink, Receivers, Recipient};
use rendezvous_common::proto::build::statustext;
use rendezvous_common::signing::{SharedSigning, SigningStats};
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

/// One MAVLink link of the vehicle: PX4 SITL has a GCS link and an offboard API link.
#[derive(Debug, Clone)]
pub struct LinkSpec {
    /// For logs: `gcs`, `api`.
    pub name: &'static str,
    pub bind: SocketAddr,
    /// Where telemetry goes before anybody has spoken to the link.
    pub push_target: Option<SocketAddr>,
}

#[derive(Debug, Clone)]
pub struct ShellConfig {
    pub links: Vec<LinkSpec>,
    /// Sim seconds per wall second (PX4_SIM_SPEED_FACTOR).
    pub speed: f64,
}

/// How often the shell wakes, at most, to run the steps that fell due (wall time). Waking
/// for every 1 ms physics step costs more than the physics itself; telemetry leaves at most
/// this late (it carries its sim timestamp), and a frame received between wake-ups is still
/// applied at the step it arrived in, because a receive first runs the steps due by then.
pub const WAKEUP_PERIOD: Duration = Duration::from_millis(10);

/// The most steps run back to back before the shell lets its receivers run again; a vehicle
/// that fell behind (a stalled machine) catches up over several batches instead of going deaf.
const MAX_STEPS_PER_BATCH: u64 = 1000;

#[derive(Debug, thiserror::Error)]
pub enum ShellError {
    #[error("{name} link: {source}")]
    Link {
        name: &'static str,
        #[source]
        source: LinkError,
    },
    #[error("speed factor {0} must be a positive finite number")]
    Speed(f64),
}

/// Where a frame came from: which link, which address.
pub type Peer = (usize, SocketAddr);

/// The bound links, ready to run: binding first lets the caller report the addresses (the
/// ports may have been chosen by the system) before the vehicle starts.
pub struct BoundLinks {
    specs: Vec<LinkSpec>,
    links: Vec<MavLink>,
    signing: SharedSigning,
}

/// What a run leaves: the sim, and every link's counters (refused frames among them).
pub struct Stopped {
    pub sim: Sim,
    /// (link name, its counters), in link order.
    pub link_stats: Vec<(&'static str, LinkStats)>,
}

impl BoundLinks {
    /// Binds every link; the error names the link and the address it could not bind.
    pub async fn bind(specs: &[LinkSpec], sim: &Sim) -> Result<BoundLinks, ShellError> {
        let address = sim.address();
        let signing = SharedSigning::default();
        let mut links = Vec::with_capacity(specs.len());
        for (link_id, spec) in (0u8..).zip(specs) {
            let mut config = LinkConfig::new(spec.bind, address.system_id, address.component_id);
            if let Some(target) = spec.push_target {
                config = config.push_target(target);
            }
            let link =
                MavLink::bind(config).await.map_err(|source| ShellError::Link { name: spec.name, source })?;
            links.push(link.with_signing(signing.clone(), link_id));
        }
        Ok(BoundLinks { specs: specs.to_vec(), links, signing })
    }

    /// The signing every link shares, off at first: set a key on it before running.
    pub fn signing(&self) -> &SharedSigning {
        &self.signing
    }

    /// (link name, local address) of every link.
    pub fn local_addresses(&self) -> Vec<(&'static str, SocketAddr)> {
        self.specs.iter().zip(&self.links).map(|(spec, link)| (spec.name, link.local_addr())).collect()
    }

    /// Runs `sim` until `shutdown` completes.
    pub async fn run(
        self,
        mut sim: Sim,
        speed: f64,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Stopped, ShellError> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(ShellError::Speed(speed));
        }
        let step_wall = Duration::from_secs_f64(sim.step().as_secs_f64() / speed);
        let BoundLinks { specs, links, signing } = self;
        let links: Vec<Arc<MavLink>> = links.into_iter().map(Arc::new).collect();
        // One receiver per link, each with its own pending receive: the pacing loop then
        // wakes for a datagram or a batch of steps, never to rebuild receive futures.
        let mut receivers = Receivers::start(&links, RECEIVE_QUEUE_DATAGRAMS);
        let shell = RunningLinks { links, signing, refusals: Default::default() };
        let mut pacer = Pacer::new(Instant::now(), step_wall);
        let mut inbox: Vec<Incoming<Peer>> = Vec::new();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                received = receivers.queue.recv() => {
                    let Some((link, received)) = received else { break };
                    // The steps before its arrival run without it.
                    shell.run_due(&mut sim, &mut pacer, &mut inbox, Instant::now()).await;
                    inbox.extend(received.frames.into_iter().map(|frame| Incoming::new((link, received.from), frame)));
                    // Whatever else is queued arrived by now too: taking it in the same wake-up
                    // keeps a flood from costing a timer and a select per datagram.
                    for _ in 0..RECEIVE_QUEUE_DATAGRAMS {
                        let Ok((link, received)) = receivers.queue.try_recv() else { break };
                        inbox.extend(received.frames.into_iter().map(|frame| Incoming::new((link, received.from), frame)));
                    }
                }
                () = tokio::time::sleep_until(pacer.next_wakeup()) => {
                    shell.run_due(&mut sim, &mut pacer, &mut inbox, Instant::now()).await;
                }
            }
        }
        drop(receivers);
        let link_stats =
            specs.iter().zip(&shell.links).map(|(spec, link)| (spec.name, link.stats())).collect();
        Ok(Stopped { sim, link_stats })
    }
}

/// The links while running, shared with their receivers.
struct RunningLinks {
    links: Vec<Arc<MavLink>>,
    signing: SharedSigning,
    refusals: std::sync::Mutex<RefusalReport>,
}

/// The shortest wall time between two STATUSTEXTs about refused frames.
pub const REFUSAL_REPORT_PERIOD: Duration = Duration::from_secs(5);

/// When to say that frames were refused by signing, and what; time is an argument.
#[derive(Debug, Clone, Default)]
struct RefusalReport {
    /// The counters at the last report.
    reported: SigningStats,
    last_report: Option<Instant>,
}

impl RefusalReport {
    /// Whether a report could be due at `now` (cheap: no counters needed).
    fn may_report(&self, now: Instant) -> bool {
        self.last_report.is_none_or(|at| now.saturating_duration_since(at) >= REFUSAL_REPORT_PERIOD)
    }

    /// The text to send at `now` for counters `total` (summed over the links), if any frame
    /// was refused since the last report and that was long enough ago.
    fn due(&mut self, now: Instant, total: SigningStats) -> Option<String> {
        if !self.may_report(now) || total.rejected() == self.reported.rejected() {
            return None;
        }
        let r = &self.reported;
        let text = format!(
            "Signing refused {} unsigned, {} bad, {} replayed",
            total.unsigned - r.unsigned,
            total.bad_signature - r.bad_signature,
            (total.replayed + total.stale_new_stream) - (r.replayed + r.stale_new_stream),
        );
        self.reported = total;
        self.last_report = Some(now);
        Some(text)
    }
}

/// Which steps are due: step k (from 0) is due once k + 1 steps of wall time have passed
/// since the start. Wake-ups come every `steps_per_wakeup` steps (one [`WAKEUP_PERIOD`]).
#[derive(Debug, Clone, Copy)]
struct Pacer {
    start: Instant,
    step_wall: Duration,
    steps_per_wakeup: u64,
    steps_done: u64,
}

impl Pacer {
    fn new(start: Instant, step_wall: Duration) -> Pacer {
        let steps_per_wakeup =
            (WAKEUP_PERIOD.as_secs_f64() / step_wall.as_secs_f64()).floor().max(1.0) as u64;
        Pacer { start, step_wall, steps_per_wakeup, steps_done: 0 }
    }

    /// Steps due by `now` and not run yet, at most a batch.
    fn due(&self, now: Instant) -> u64 {
        let due = (now.duration_since(self.start).as_secs_f64() / self.step_wall.as_secs_f64()) as u64;
        due.saturating_sub(self.steps_done).min(MAX_STEPS_PER_BATCH)
    }

    /// When the next wake-up's steps are all due; in the past (at once) while behind.
    fn next_wakeup(&self) -> Instant {
        self.start + self.step_wall.mul_f64((self.steps_done + self.steps_per_wakeup) as f64)
    }
}

impl RunningLinks {
    /// Runs the steps due by `now`, the first with the frames received since the last step.
    /// What the steps return is sent together once they have run (they take microseconds),
    /// packed into as few datagrams per peer as fit.
    async fn run_due(&self, sim: &mut Sim, pacer: &mut Pacer, inbox: &mut Vec<Incoming<Peer>>, now: Instant) {
        let mut outbox = Vec::new();
        for _ in 0..pacer.due(now) {
            let step_outbox = sim.tick(inbox);
            inbox.clear();
            if let Some(change) = sim.take_signing_change() {
                // What earlier steps said goes out under the old key, this step's under the new.
                self.send(std::mem::take(&mut outbox)).await;
                self.apply_signing(change);
            }
            outbox.extend(step_outbox);
            pacer.steps_done += 1;
        }
        self.send(outbox).await;
        self.report_refusals(now).await;
    }

    /// A STATUSTEXT to everyone if frames were refused since the last one (rate-limited).
    async fn report_refusals(&self, now: Instant) {
        let lock = || self.refusals.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if !lock().may_report(now) {
            return;
        }
        let mut total = SigningStats::default();
        for link in &self.links {
            total += link.stats().signing;
        }
        let Some(text) = lock().due(now, total) else { return };
        tracing::warn!("{text}");
        let message = statustext(mavlink::dialects::common::MavSeverity::MAV_SEVERITY_WARNING, &text);
        for link in &self.links {
            if let Err(err) = link.send_to_all(&message).await {
                tracing::debug!("send failed: {err}");
            }
        }
    }

    fn apply_signing(&self, change: SigningChange) {
        match change {
            SigningChange::Key { key, initial_timestamp_10us } => {
                self.signing.set_key(Some(key), initial_timestamp_10us);
                tracing::info!("signing key set by SETUP_SIGNING");
            }
            SigningChange::Off => {
                self.signing.set_key(None, 0);
                tracing::info!("signing turned off by SETUP_SIGNING");
            }
        }
    }

    /// Sends `outbox` in order: on every link what goes to all, on its own link a reply.
    async fn send(&self, outbox: Vec<Outbound<Peer>>) {
        if outbox.is_empty() {
            return;
        }
        for (index, link) in self.links.iter().enumerate() {
            let on_this_link = outbox.iter().filter_map(|outbound| match outbound.to {
                Destination::All => Some((Recipient::All, &outbound.message)),
                Destination::Link(link) if link == index => Some((Recipient::All, &outbound.message)),
                Destination::Link(_) => None,
                Destination::Peer((link, addr)) if link == index => {
                    Some((Recipient::One(addr), &outbound.message))
                }
                Destination::Peer(_) => None,
            });
            if let Err(err) = link.send_batch(on_this_link).await {
                tracing::debug!(link = index, "send failed: {err}");
            }
        }
    }
}

/// Datagrams received but not yet taken by the pacing loop; when full, the receivers wait
/// and the sockets' own buffers take (and under a flood, drop) the rest.
const RECEIVE_QUEUE_DATAGRAMS: usize = 256;

#[cfg(test)]
mod refusal_report_tests {
    use super::*;

    #[test]
    fn reports_new_refusals_at_once_then_at_most_every_period() {
        let t0 = Instant::now();
        let mut report = RefusalReport::default();
        let stats = |unsigned, bad_signature, replayed, stale_new_stream| SigningStats {
            accepted: 100,
            unsigned,
            bad_signature,
            replayed,
            stale_new_stream,
        };
        assert_eq!(report.due(t0, stats(0, 0, 0, 0)), None, "nothing refused, nothing said");
        assert_eq!(
            report.due(t0, stats(3, 1, 0, 0)).as_deref(),
            Some("Signing refused 3 unsigned, 1 bad, 0 replayed")
        );
        let soon = t0 + REFUSAL_REPORT_PERIOD / 2;
        assert!(!report.may_report(soon));
        assert_eq!(report.due(soon, stats(5, 1, 0, 0)), None, "rate-limited");
        let later = t0 + REFUSAL_REPORT_PERIOD;
        // Counts since the last report; stale new streams are replays too.
        assert_eq!(
            report.due(later, stats(5, 1, 2, 1)).as_deref(),
            Some("Signing refused 2 unsigned, 0 bad, 3 replayed")
        );
        assert_eq!(report.due(later + REFUSAL_REPORT_PERIOD, stats(5, 1, 2, 1)), None, "no news");
    }
}
