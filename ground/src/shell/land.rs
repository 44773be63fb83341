//! `ground land`, the async shell around the [`Lander`]: one MAVLink link per vehicle,
//! addressed as `ground fly --attach` addresses them.

use super::vehicles::process_running;
use super::vehicles::{send_to, vehicle_name};
use crate::link::{self, GROUND_COMPONENT_ID, GROUND_SYSTEM_ID, VehicleMessage};
use crate::mission::landing::{CMD_LAND, Down, LandConfig, LandEvent, LandTimeout, Lander};
use crate::output::run_file::RunFile;
use rendezvous_common::link::{LinkConfig, LinkError, MavLink, Received, Receivers};
use rendezvous_common::proto::encode::Outgoing;
use rendezvous_common::signing::SharedSigning;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

/// How often the shell wakes to run the lander. [s]
const TICK_S: f64 = 0.02;
/// How often the shell greets every vehicle with a GCS HEARTBEAT. [s]
const GREETING_PERIOD_S: f64 = 1.0;
/// Datagrams received and not yet taken by the loop; when full, the receivers wait and the
/// sockets' buffers take the rest.
const RECEIVE_QUEUE_DATAGRAMS: usize = 256;

/// One vehicle to land: its system id, where to listen for it, and its own address if known
/// or guessed (greeted, so that it answers us even if it pushes elsewhere; replaced by the
/// address it answers from).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LandTarget {
    pub system_id: u8,
    pub listen: SocketAddr,
    pub vehicle: Option<SocketAddr>,
}

#[derive(Debug, thiserror::Error)]
pub enum LandError {
    #[error("ground link for vehicle {id}: {source}")]
    Link {
        id: u8,
        #[source]
        source: LinkError,
    },
    #[error(transparent)]
    Timeout(#[from] LandTimeout),
}

/// The vehicles of a run file to land, and those not to land with why: a vehicle whose
/// process has ended is not in the air, and one its ground never heard was never armed.
pub fn run_file_targets(run: &RunFile) -> (Vec<LandTarget>, Vec<(u8, String)>) {
    let mut targets = Vec::new();
    let mut skipped = Vec::new();
    for vehicle in &run.vehicles {
        if let Some(process) = &vehicle.process
            && !process_running(process)
        {
            skipped.push((vehicle.system_id, format!("its process {} has ended", process.pid)));
            continue;
        }
        let Some(address) = vehicle.api_link.vehicle else {
            skipped.push((vehicle.system_id, "its ground never heard it, so never armed it".to_owned()));
            continue;
        };
        let any_port = |ip: IpAddr| SocketAddr::new(ip, 0);
        let listen = if address.ip().is_loopback() {
            any_port(IpAddr::V4(Ipv4Addr::LOCALHOST))
        } else {
            any_port(IpAddr::V4(Ipv4Addr::UNSPECIFIED))
        };
        targets.push(LandTarget { system_id: vehicle.system_id, listen, vehicle: Some(address) });
    }
    (targets, skipped)
}

struct Peer {
    id: u8,
    link: Arc<MavLink>,
    address: Option<SocketAddr>,
}

/// Lands every target; `Ok` with how each came down, in target order.
pub async fn land(targets: &[LandTarget], config: LandConfig) -> Result<Vec<Down>, LandError> {
    land_with_signing(targets, config, SharedSigning::default()).await
}

/// [`land`] with MAVLink 2 signing (docs/interop.md item 20): while `signing` holds a key
/// every frame sent is signed and unsigned or wrongly signed ones are refused.
pub async fn land_with_signing(
    targets: &[LandTarget],
    config: LandConfig,
    signing: SharedSigning,
) -> Result<Vec<Down>, LandError> {
    let mut peers = Vec::with_capacity(targets.len());
    for (link_id, target) in (0u8..).zip(targets) {
        let link = MavLink::bind(LinkConfig::new(target.listen, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID))
            .await
            .map_err(|source| LandError::Link { id: target.system_id, source })?
            .with_signing(signing.clone(), link_id);
        peers.push(Peer { id: target.system_id, link: Arc::new(link), address: target.vehicle });
    }
    let names = peers.iter().map(|p| vehicle_name(p.id, p.address, p.link.local_addr())).collect();
    let links: Vec<Arc<MavLink>> = peers.iter().map(|peer| peer.link.clone()).collect();
    let mut receivers = Receivers::start(&links, RECEIVE_QUEUE_DATAGRAMS);
    let start = Instant::now();
    let clock_s = || start.elapsed().as_secs_f64();
    let mut lander = Lander::new(config, names, 0.0);
    let mut events = Vec::new();
    let mut next_greeting_s = 0.0;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(TICK_S));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let outcome = loop {
        tokio::select! {
            Some((index, received)) = receivers.queue.recv() => {
                take_frames(&mut peers[index], index, &received, &mut events);
            }
            _ = ticker.tick() => {
                let now_s = clock_s();
                if now_s >= next_greeting_s {
                    next_greeting_s = now_s + GREETING_PERIOD_S;
                    for peer in &peers {
                        send(peer, &link::gcs_heartbeat()).await;
                    }
                }
                for command in lander.update(now_s, &std::mem::take(&mut events)) {
                    let peer = &peers[command.vehicle];
                    tracing::info!(vehicle = peer.id, "commanding NAV_LAND");
                    send(peer, &link::command(peer.id, CMD_LAND, command.confirmation, [f32::NAN; 7])).await;
                }
                if let Some(outcome) = lander.outcome(now_s) {
                    break outcome;
                }
            }
        }
    };
    drop(receivers);
    Ok(outcome?)
}

fn take_frames(peer: &mut Peer, index: usize, received: &Received, events: &mut Vec<LandEvent>) {
    for frame in received.frames.iter().filter(|frame| link::from_autopilot(frame, peer.id)) {
        // Where it answers from is where it is: a greeting may have gone to an address
        // that only guessed (PX4's default ports).
        peer.address = Some(received.from);
        match link::read(frame) {
            Some(VehicleMessage::Ack { command, result }) => {
                events.push(LandEvent::Ack { vehicle: index, command, result });
            }
            Some(VehicleMessage::Heartbeat { armed, .. }) => {
                events.push(LandEvent::Heartbeat { vehicle: index, armed });
            }
            Some(VehicleMessage::LandedState { on_ground }) => {
                events.push(LandEvent::OnGround { vehicle: index, on_ground });
            }
            _ => {}
        }
    }
}

async fn send(peer: &Peer, message: &impl Outgoing) {
    send_to(&peer.link, peer.id, peer.address, message).await;
}
