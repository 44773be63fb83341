//! The thin async shell around [`Sim`]: UDP links, pacing against the wall clock, shutdown.
//!
//! Sim time advances in fixed steps; the shell runs as many steps as the wall clock times the
//! speed factor asks for, hands each step every frame received since the previous one, and
//! sends what the step returns. Everything that decides anything lives in [`Sim`].

use crate::sim::{Destination, Incoming, Outbound, Sim};
use rendezvous_common::link::{LinkConfig, LinkError, MavLink, Received};
use std::future::Future;
use std::net::SocketAddr;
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

/// The most steps run back to back before the shell reads its sockets again; a vehicle that
/// fell behind (a stalled machine) catches up over several wake-ups instead of going deaf.
const MAX_STEPS_PER_WAKEUP: u32 = 50;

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
}

impl BoundLinks {
    /// Binds every link; the error names the link and the address it could not bind.
    pub async fn bind(specs: &[LinkSpec], sim: &Sim) -> Result<BoundLinks, ShellError> {
        let address = sim.address();
        let mut links = Vec::with_capacity(specs.len());
        for spec in specs {
            let mut config = LinkConfig::new(spec.bind, address.system_id, address.component_id);
            if let Some(target) = spec.push_target {
                config = config.push_target(target);
            }
            let link =
                MavLink::bind(config).await.map_err(|source| ShellError::Link { name: spec.name, source })?;
            links.push(link);
        }
        Ok(BoundLinks { specs: specs.to_vec(), links })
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
    ) -> Result<Sim, ShellError> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(ShellError::Speed(speed));
        }
        let step_wall = Duration::from_secs_f64(sim.step().as_secs_f64() / speed);
        let start = Instant::now();
        let mut steps_done: u64 = 0;
        let mut inbox: Vec<Incoming<Peer>> = Vec::new();
        tokio::pin!(shutdown);
        loop {
            let next_step_at = start + step_wall.mul_f64(steps_done as f64 + 1.0);
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                received = recv_any(&self.links) => match received {
                    Ok((link, received)) => {
                        inbox.extend(received.frames.into_iter().map(|frame| Incoming::new((link, received.from), frame)));
                    }
                    Err((link, err)) => tracing::warn!(link = self.specs[link].name, "receive failed: {err}"),
                },
                () = tokio::time::sleep_until(next_step_at) => {
                    // Steps due by now, at most a bounded batch.
                    let due = (Instant::now().duration_since(start).as_secs_f64() / step_wall.as_secs_f64()) as u64;
                    let batch = due.saturating_sub(steps_done).clamp(1, u64::from(MAX_STEPS_PER_WAKEUP));
                    for _ in 0..batch {
                        let outbox = sim.tick(&inbox);
                        inbox.clear();
                        self.send(outbox).await;
                        steps_done += 1;
                    }
                }
            }
        }
        Ok(sim)
    }

    async fn send(&self, outbox: Vec<Outbound<Peer>>) {
        for outbound in outbox {
            let result = match &outbound.to {
                Destination::All => {
                    let mut last = Ok(());
                    for link in &self.links {
                        if let Err(err) = link.send_to_all(&outbound.message).await {
                            last = Err(err);
                        }
                    }
                    last
                }
                Destination::Peer((link, addr)) => match self.links.get(*link) {
                    Some(link) => link.send_to(*addr, &outbound.message).await,
                    None => Ok(()),
                },
            };
            if let Err(err) = result {
                tracing::debug!(message_id = outbound.message.message_id(), "send failed: {err}");
            }
        }
    }
}

/// The next datagram with a valid frame on any link, with the link's index. The other
/// receives are dropped, which `MavLink::recv` allows.
async fn recv_any(links: &[MavLink]) -> Result<(usize, Received), (usize, LinkError)> {
    let receives = links.iter().enumerate().map(|(index, link)| {
        Box::pin(async move { link.recv().await.map(|r| (index, r)).map_err(|e| (index, e)) })
    });
    futures::future::select_all(receives).await.0
}
