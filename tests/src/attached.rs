//! The paper's two vehicles started by hand, each behind its own [`FaultProxy`], and the
//! `ground` commands that attach to them through the proxies (`fly --attach`,
//! `land --attach`), for fault tests across processes.

use crate::process::{VehicleProcess, binary};
use crate::proxy::{FaultModel, FaultProxy, ProxyConfig};
use rendezvous_ground::link::{self, VehicleMessage};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;
use std::process::Command;

/// The paper's vehicles: instance, system id, first waypoint (ENU, m).
pub const PAPER_VEHICLES: [(u16, u8, [f64; 3]); 2] = [(0, 1, [0.0, 1.0, 0.0]), (1, 2, [-1.0, 1.0, 0.0])];

/// One vehicle, its proxy and where the ground listens for it.
pub struct ProxiedVehicle {
    pub instance: u16,
    pub spawn_m: [f64; 3],
    /// Where the ground listens for this vehicle (`--listen`).
    pub ground_listen: SocketAddr,
    pub proxy: FaultProxy,
    pub process: Option<VehicleProcess>,
}

impl ProxiedVehicle {
    /// Starts (or restarts) the vehicle process, pushing to its proxy; `extra` adds flags.
    pub fn start_vehicle(&mut self, extra: &[&str]) {
        // End the old process first: the new one must not share the proxy with it.
        self.process = None;
        let [x, y, z] = self.spawn_m;
        let instance = self.instance.to_string();
        let spawn = format!("{x},{y},{z}");
        let target = self.proxy.vehicle_facing_addr().to_string();
        let mut args = vec!["--instance", &instance, "--spawn", &spawn, "--api-target", &target];
        args.extend_from_slice(extra);
        self.process = Some(VehicleProcess::spawn(&args));
    }

    pub fn process(&self) -> &VehicleProcess {
        self.process.as_ref().expect("the vehicle runs")
    }
}

/// The paper's team, every vehicle behind a proxy with the same faults both ways (seeded
/// per vehicle).
pub struct ProxiedTeam {
    pub vehicles: Vec<ProxiedVehicle>,
}

impl ProxiedTeam {
    pub fn paper(faults: FaultModel, seed: u64) -> ProxiedTeam {
        Self::paper_with(faults, seed, &[])
    }

    /// With `extra` flags for every vehicle (parameters, ...).
    pub fn paper_with(faults: FaultModel, seed: u64, extra: &[&str]) -> ProxiedTeam {
        let vehicles = PAPER_VEHICLES
            .iter()
            .map(|&(instance, _, spawn_m)| {
                let ground_listen = SocketAddr::from((Ipv4Addr::LOCALHOST, crate::process::free_udp_port()));
                let config = ProxyConfig::symmetric(ground_listen, faults, seed + u64::from(instance));
                let proxy = FaultProxy::start(config).expect("the proxy starts on loopback");
                let mut vehicle = ProxiedVehicle { instance, spawn_m, ground_listen, proxy, process: None };
                vehicle.start_vehicle(extra);
                vehicle
            })
            .collect();
        ProxiedTeam { vehicles }
    }

    /// `ground <subcommand> --attach` with every vehicle's `--listen` and `--vehicle-addr`.
    pub fn ground(&self, subcommand: &str) -> Command {
        let mut command = Command::new(binary("ground"));
        command.args([subcommand, "--attach"]);
        for vehicle in &self.vehicles {
            command.arg("--listen").arg(vehicle.ground_listen.to_string());
        }
        for vehicle in &self.vehicles {
            command.arg("--vehicle-addr").arg(vehicle.proxy.ground_facing_addr().to_string());
        }
        command.stdin(std::process::Stdio::null());
        command
    }

    /// `ground fly --attach` writing its report and recording into `dir`.
    pub fn ground_fly(&self, dir: &Path, extra: &[&str]) -> Command {
        let mut command = self.ground("fly");
        command.arg("--report").arg(dir.join("report.json")).arg("--rrd").arg(dir.join("flight.rrd"));
        command.args(extra);
        command
    }

    /// Both directions of every proxy, one line each.
    pub fn summary(&self) -> String {
        self.vehicles
            .iter()
            .map(|v| format!("vehicle instance {}: {}", v.instance, v.proxy.summary()))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// What a [`Watcher`] saw of one vehicle on its GCS link.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// (when, custom mode, armed), every HEARTBEAT.
    pub heartbeats: Vec<(std::time::Instant, u32, bool)>,
    /// (when, ENU position [m]), every LOCAL_POSITION_NED.
    pub positions_m: Vec<(std::time::Instant, [f64; 3])>,
    /// (when, text), every STATUSTEXT.
    pub texts: Vec<(std::time::Instant, String)>,
}

impl Seen {
    /// The last HEARTBEAT's (custom mode, armed).
    pub fn mode(&self) -> Option<(u32, bool)> {
        self.heartbeats.last().map(|&(_, mode, armed)| (mode, armed))
    }

    /// The last position, ENU. [m]
    pub fn position_m(&self) -> Option<[f64; 3]> {
        self.positions_m.last().map(|&(_, p)| p)
    }
}

/// A test GCS listening to vehicles' GCS links (outside any proxy), recording what each
/// says; it greets them every few seconds so that they keep it as a peer.
pub struct Watcher {
    gcs: crate::gcs::TestGcs,
    vehicles: Vec<SocketAddr>,
    pub seen: Vec<Seen>,
    last_hello: Option<std::time::Instant>,
}

impl Watcher {
    pub async fn new(vehicles: Vec<SocketAddr>) -> Watcher {
        let seen = vec![Seen::default(); vehicles.len()];
        Watcher { gcs: crate::gcs::TestGcs::bind().await, vehicles, seen, last_hello: None }
    }

    pub fn gcs(&self) -> &crate::gcs::TestGcs {
        &self.gcs
    }

    /// Records until `done` holds (checked at least every 50 ms) or `timeout` passes;
    /// whether `done` held. A zero timeout records what arrives within a millisecond.
    pub async fn until(
        &mut self,
        timeout: std::time::Duration,
        mut done: impl FnMut(&[Seen]) -> bool,
    ) -> bool {
        use mavlink::dialects::common::MavMessage;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if self.last_hello.is_none_or(|at| at.elapsed().as_secs_f64() > 2.0) {
                for &vehicle in &self.vehicles {
                    self.gcs.hello(vehicle).await;
                }
                self.last_hello = Some(std::time::Instant::now());
            }
            let (vehicles, seen) = (&self.vehicles, &mut self.seen);
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let wait = left.clamp(std::time::Duration::from_millis(1), std::time::Duration::from_millis(50));
            let _ = self
                .gcs
                .wait_for(wait, |from, frame| {
                    let index = vehicles.iter().position(|&v| v == from)?;
                    let now = std::time::Instant::now();
                    // Read as the ground reads it (positions in ENU); STATUSTEXT, which the
                    // ground does not read, by hand.
                    match link::read(frame) {
                        Some(VehicleMessage::Heartbeat { custom_mode, armed }) => {
                            seen[index].heartbeats.push((now, custom_mode, armed))
                        }
                        Some(VehicleMessage::Position { position_m, .. }) => {
                            seen[index].positions_m.push((now, position_m.into()))
                        }
                        _ => {
                            if let Some(MavMessage::STATUSTEXT(t)) = &frame.message {
                                seen[index].texts.push((now, t.text.to_str().unwrap_or("").to_owned()))
                            }
                        }
                    }
                    None::<()>
                })
                .await;
            if done(&self.seen) {
                return true;
            }
            if std::time::Instant::now() > deadline {
                return false;
            }
        }
    }
}
