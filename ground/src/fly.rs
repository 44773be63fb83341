//! `ground fly`: the thin async shell around the [`Mission`] executor. It starts (or attaches
//! to) the vehicles, owns one MAVLink link per vehicle, turns telemetry into events and
//! actions into MAVLink, records what the vehicles report, and ends the processes it
//! started, whatever happens.

use crate::flight_log::{FlightLog, TrackSample, VehicleLog, VehicleOutcome};
use crate::mission::{Action, Ending, Event, Mission, MissionConfig, Phase, SetpointEnu};
use crate::plan::Trajectory;
use crate::report::PlanSummary;
use crate::scenario::Scenario;
use crate::team::{TeamPlan, plan_team};
use crate::viz::{LiveViewer, Recorder};
use mavlink::dialects::common::{
    MavFrame, MavMessage, MavModeFlag, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rendezvous_common::frames;
use rendezvous_common::link::{LinkConfig, LinkError, MavLink, Received};
use rendezvous_common::proto::command::{CommandAck, CommandLong};
use rendezvous_common::proto::encode::RawMessage;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tokio::process::{Child, Command};
use tokio::time::Instant;

/// The ground's MAVLink identity (QGroundControl's and MAVSDK's).
pub const GROUND_SYSTEM_ID: u8 = 255;
pub const GROUND_COMPONENT_ID: u8 = 190;
/// MAVSDK's base port: the API link of PX4 instance i pushes to 14540 + i.
pub const API_TARGET_BASE_PORT: u16 = 14540;
/// SET_POSITION_TARGET type mask: position, velocity, acceleration and yaw used; yaw rate
/// ignored (bit 11).
const MASK_POS_VEL_ACC_YAW: u16 = 0x0800;
/// How often the shell wakes to run the executor. [s of wall time]
const TICK_WALL_S: f64 = 0.002;

/// Where the vehicles come from.
#[derive(Debug, Clone)]
pub enum VehicleSource {
    /// Start one `vehicle` process per scenario vehicle.
    Spawn {
        binary: PathBuf,
        /// Bind the vehicles' links to free loopback ports instead of PX4's (parallel runs).
        free_ports: bool,
        /// Passed on as the vehicles' `--gcs-target` (QGroundControl's port by default).
        gcs_target: Option<String>,
    },
    /// Vehicles already running: listen where each pushes its API telemetry, and greet
    /// the vehicle's own address where one is known.
    Attach { listen: Vec<SocketAddr>, vehicles: Vec<Option<SocketAddr>> },
}

#[derive(Debug, Clone)]
pub struct FlyOptions {
    pub scenario: Scenario,
    pub source: VehicleSource,
    /// Sim seconds per wall second, for the vehicles and the mission clock.
    pub speed: f64,
    pub mission: MissionConfig,
    /// Print the plan table once planned.
    pub print_plan: bool,
    /// The Rerun recording: always a file, and a viewer to stream to if asked.
    pub rrd: PathBuf,
    pub viewer: Option<LiveViewer>,
}

/// What a flight produced, whatever its ending.
pub struct FlyOutcome {
    pub log: FlightLog,
    pub ending: Ending,
    /// Absent if the flight ended before planning.
    pub team: Option<TeamPlan>,
    /// From the command to the first mission setpoint (planning and coordination included),
    /// in wall time. [s]
    pub time_to_first_setpoint_s: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum FlyError {
    #[error("vehicle binary {} not found: build it with `cargo build -p rendezvous-vehicle --bin vehicle` (or pass --vehicle-bin)", .0.display())]
    VehicleBinaryMissing(PathBuf),
    #[error("starting vehicle {id} ({}): {source}", binary.display())]
    Spawn {
        id: u8,
        binary: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("ground link for vehicle {id}: {source}")]
    Link {
        id: u8,
        #[source]
        source: LinkError,
    },
    #[error("--attach needs one listen address per vehicle: {given} given for {needed} vehicles")]
    AttachAddresses { given: usize, needed: usize },
    #[error("Rerun recording: {0}")]
    Recording(#[from] crate::viz::VizError),
}

/// One vehicle as the shell sees it.
struct Peer {
    id: u8,
    link: MavLink,
    /// Learned from its first frame (or given, when attaching).
    address: Option<SocketAddr>,
    child: Option<Child>,
    /// Samples on the vehicle's clock.
    raw: Vec<RawSample>,
    attitude: Option<UnitQuaternion<f64>>,
    /// Smallest (ground clock − vehicle clock) seen: the offset with the least delay. [s]
    clock_offset_s: Option<f64>,
    /// Raw samples already sent to the recording.
    recorded: usize,
}

/// A flown state as received, stamped by the vehicle.
#[derive(Debug, Clone, Copy)]
struct RawSample {
    /// The vehicle's `time_boot_ms`. [s]
    vehicle_time_s: f64,
    /// ENU. [m]
    position_m: Vector3<f64>,
    /// ENU. [m/s]
    velocity_mps: Vector3<f64>,
    attitude: Option<UnitQuaternion<f64>>,
}

impl RawSample {
    /// On the mission clock, given the vehicle's clock offset and the mission start on the
    /// ground clock: vehicle time t is ground time t + offset.
    fn on_mission_clock(&self, offset_s: f64, start_s: f64) -> TrackSample {
        TrackSample {
            mission_time_s: self.vehicle_time_s + offset_s - start_s,
            position_m: self.position_m,
            velocity_mps: self.velocity_mps,
            attitude: self.attitude,
        }
    }
}

/// Flies a scenario. Returns once every vehicle has landed (or the mission was abandoned)
/// and every process it started has ended.
pub async fn fly(options: FlyOptions, interrupt: impl Future<Output = ()>) -> Result<FlyOutcome, FlyError> {
    let command_started = Instant::now();
    let scenario = &options.scenario;
    let mut recorder = Some(Recorder::open(Some(&options.rrd), options.viewer.as_ref())?);
    let mut peers = connect(&options).await?;
    let start = Instant::now();
    let clock_s = |at: Instant| at.duration_since(start).as_secs_f64() * options.speed;
    let names = peers
        .iter()
        .map(|p| match p.address {
            Some(addr) => format!("vehicle {} at {addr}", p.id),
            None => format!("vehicle {} (listening on {})", p.id, p.link.local_addr()),
        })
        .collect();
    let mut mission = Mission::new(options.mission, names, 0.0);
    let mut team: Option<TeamPlan> = None;
    let mut plans: Vec<Option<Trajectory>> = vec![None; peers.len()];
    let mut first_setpoint: Option<f64> = None;
    let mut progress = Progress::new();
    let mut events = Vec::new();
    let mut interrupted = false;
    tokio::pin!(interrupt);
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(TICK_WALL_S));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);

    while mission.phase() != &Phase::Done {
        tokio::select! {
            biased;
            () = &mut interrupt, if !interrupted => {
                interrupted = true;
                events.push(Event::Interrupt);
            }
            received = recv_any(&peers) => {
                if let Ok((index, received)) = received {
                    let now_s = clock_s(Instant::now());
                    take_frames(&mut peers[index], index, received, now_s, &mut events);
                }
            }
            _ = ticker.tick() => {
                for (index, peer) in peers.iter_mut().enumerate() {
                    if let Some(child) = peer.child.as_mut()
                        && let Ok(Some(status)) = child.try_wait()
                    {
                        peer.child = None;
                        events.push(Event::Exited { vehicle: index, status: status.to_string() });
                    }
                }
                let now_s = clock_s(Instant::now());
                let actions = mission.update(now_s, &std::mem::take(&mut events));
                let mut pending = actions;
                while !pending.is_empty() {
                    let mut next = Vec::new();
                    for action in pending {
                        match action {
                            Action::PlanFrom { positions_m } => {
                                let result = plan_from(scenario, &positions_m);
                                match &result {
                                    Ok(planned) => {
                                        if let Some(recorder) = recorder.as_mut()
                                            && let Err(err) = recorder.log_scenario(planned)
                                        {
                                            tracing::warn!("Rerun recording: {err}");
                                        }
                                        if options.print_plan {
                                            print!("{}", PlanSummary::of(&scenario.name, planned).to_table());
                                        }
                                        plans = planned.vehicles.iter().map(|v| Some(v.coordinated.clone())).collect();
                                        team = Some(planned.clone());
                                    }
                                    Err(err) => eprintln!("error: planning: {err}"),
                                }
                                let flown = result
                                    .map(|planned| planned.vehicles.into_iter().map(|v| v.coordinated).collect())
                                    .map_err(|err| err.to_string());
                                next.extend(mission.start(flown, now_s));
                            }
                            Action::Command { vehicle, command, params, confirmation } => {
                                let peer = &peers[vehicle];
                                let message = CommandLong {
                                    target_system: peer.id,
                                    target_component: 1,
                                    command,
                                    confirmation,
                                    params,
                                };
                                send(peer, &RawMessage { message_id: 76, payload: message.to_payload().to_vec() }).await;
                            }
                            Action::Setpoint { vehicle, setpoint } => {
                                if first_setpoint.is_none() && matches!(mission.phase(), Phase::Flying { .. }) {
                                    first_setpoint = Some(command_started.elapsed().as_secs_f64());
                                }
                                let time_boot_ms = (now_s * 1000.0) as u32;
                                send(&peers[vehicle], &setpoint_message(peers[vehicle].id, time_boot_ms, &setpoint)).await;
                            }
                            Action::Say(text) => tracing::info!("{text}"),
                        }
                    }
                    pending = next;
                }
                if let (Some(recorder), Some(start_s)) = (recorder.as_mut(), mission.flight_start_s()) {
                    record_new_samples(recorder, &mut peers, &plans, start_s);
                }
                progress.update(&mission, now_s, &peers, &plans);
            }
        }
    }

    progress.finish();
    let ending = mission.ending().unwrap_or(Ending::Aborted { reason: "unknown".into(), failed: Vec::new() });
    // Without a start there is no mission time: no samples are kept.
    let start_s = mission.flight_start_s().unwrap_or(f64::NAN);
    for peer in peers.iter_mut() {
        stop_child(peer).await;
    }
    if let Some(recorder) = recorder.take() {
        // Flushing blocks (file footer, then any viewer): off the async threads.
        match tokio::task::spawn_blocking(move || recorder.finish()).await {
            Ok(Ok(())) => {}
            Ok(Err(err)) => tracing::warn!("Rerun recording: {err}"),
            Err(err) => tracing::warn!("Rerun recording: {err}"),
        }
    }
    let log = flight_log(scenario, &team, &peers, &mission, &ending, start_s, &plans);
    Ok(FlyOutcome { log, ending, team, time_to_first_setpoint_s: first_setpoint })
}

/// Binds one link per vehicle and starts the vehicle processes.
async fn connect(options: &FlyOptions) -> Result<Vec<Peer>, FlyError> {
    let vehicles = &options.scenario.vehicles;
    let mut peers = Vec::with_capacity(vehicles.len());
    match &options.source {
        VehicleSource::Spawn { binary, free_ports, gcs_target } => {
            if !binary.exists() {
                return Err(FlyError::VehicleBinaryMissing(binary.clone()));
            }
            for (instance, vehicle) in vehicles.iter().enumerate() {
                let bind: SocketAddr = "127.0.0.1:0".parse().expect("a literal address");
                let link = MavLink::bind(LinkConfig::new(bind, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID))
                    .await
                    .map_err(|source| FlyError::Link { id: vehicle.id, source })?;
                let [x, y, z] = vehicle.waypoints_m[0];
                let mut command = Command::new(binary);
                command
                    .args(["--instance", &instance.to_string(), "--sysid", &vehicle.id.to_string()])
                    .args(["--spawn", &format!("{x},{y},{z}"), "--model", &vehicle.model])
                    .args(["--speed", &options.speed.to_string()])
                    .args(["--api-target", &link.local_addr().to_string()])
                    .stdin(std::process::Stdio::null())
                    .stdout(std::process::Stdio::null())
                    .kill_on_drop(true);
                // Their own process group: a Ctrl-C in the terminal reaches the ground alone,
                // which then holds and lands them before ending them.
                #[cfg(unix)]
                command.process_group(0);
                if *free_ports {
                    command.args(["--bind-ip", "127.0.0.1", "--gcs-port", "0", "--api-port", "0"]);
                }
                if let Some(target) = gcs_target {
                    command.args(["--gcs-target", target]);
                }
                let child = command.spawn().map_err(|source| FlyError::Spawn {
                    id: vehicle.id,
                    binary: binary.clone(),
                    source,
                })?;
                peers.push(peer(vehicle.id, link, None, Some(child)));
            }
        }
        VehicleSource::Attach { listen, vehicles: addresses } => {
            if listen.len() != vehicles.len() {
                return Err(FlyError::AttachAddresses { given: listen.len(), needed: vehicles.len() });
            }
            for (index, vehicle) in vehicles.iter().enumerate() {
                let link =
                    MavLink::bind(LinkConfig::new(listen[index], GROUND_SYSTEM_ID, GROUND_COMPONENT_ID))
                        .await
                        .map_err(|source| FlyError::Link { id: vehicle.id, source })?;
                let address = addresses.get(index).copied().flatten();
                let peer = peer(vehicle.id, link, address, None);
                if let Some(address) = address {
                    // Greet it, so that it adds us to its peers even if it pushes elsewhere.
                    let _ =
                        peer.link.send_to(address, &rendezvous_common::proto::build::gcs_heartbeat()).await;
                }
                peers.push(peer);
            }
        }
    }
    Ok(peers)
}

fn peer(id: u8, link: MavLink, address: Option<SocketAddr>, child: Option<Child>) -> Peer {
    Peer { id, link, address, child, raw: Vec::new(), attitude: None, clock_offset_s: None, recorded: 0 }
}

/// The scenario planned from where the vehicles really are: each first waypoint replaced
/// by the vehicle's position.
fn plan_from(
    scenario: &Scenario,
    positions_m: &[Vector3<f64>],
) -> Result<TeamPlan, crate::team::TeamPlanError> {
    let mut actual = scenario.clone();
    for (vehicle, position) in actual.vehicles.iter_mut().zip(positions_m) {
        vehicle.waypoints_m[0] = [position.x, position.y, position.z];
    }
    plan_team(&actual)
}

/// Turns a datagram from vehicle `index` into events and recorded samples.
fn take_frames(peer: &mut Peer, index: usize, received: Received, now_s: f64, events: &mut Vec<Event>) {
    for frame in &received.frames {
        // Only the vehicle's autopilot: a link may also hear other systems.
        if frame.system_id != peer.id || frame.component_id != 1 {
            continue;
        }
        peer.address.get_or_insert(received.from);
        if let Some(ack) = CommandAck::from_frame(frame) {
            events.push(Event::Ack { vehicle: index, command: ack.command, result: ack.result });
            continue;
        }
        match &frame.message {
            Some(MavMessage::HEARTBEAT(h)) => events.push(Event::Heartbeat {
                vehicle: index,
                custom_mode: h.custom_mode,
                armed: h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            }),
            Some(MavMessage::LOCAL_POSITION_NED(p)) => {
                let position_m = frames::ned_to_enu(&Vector3::new(p.x, p.y, p.z).cast::<f64>());
                let velocity_mps = frames::ned_to_enu(&Vector3::new(p.vx, p.vy, p.vz).cast::<f64>());
                let vehicle_time_s = f64::from(p.time_boot_ms) / 1000.0;
                let offset_s = now_s - vehicle_time_s;
                peer.clock_offset_s = Some(peer.clock_offset_s.map_or(offset_s, |o: f64| o.min(offset_s)));
                peer.raw.push(RawSample {
                    vehicle_time_s,
                    position_m,
                    velocity_mps,
                    attitude: peer.attitude,
                });
                events.push(Event::Position { vehicle: index, position_m, velocity_mps });
            }
            Some(MavMessage::ATTITUDE_QUATERNION(q)) => {
                let q_ned_frd =
                    UnitQuaternion::from_quaternion(Quaternion::new(q.q1, q.q2, q.q3, q.q4).cast::<f64>());
                if q_ned_frd.coords.iter().all(|c| c.is_finite()) {
                    peer.attitude = Some(frames::attitude_ned_frd_to_enu_flu(&q_ned_frd));
                }
            }
            _ => {}
        }
    }
}

fn setpoint_message(target: u8, time_boot_ms: u32, setpoint: &SetpointEnu) -> MavMessage {
    let p = frames::enu_to_ned(&setpoint.position_m).cast::<f32>();
    let v = frames::enu_to_ned(&setpoint.velocity_mps).cast::<f32>();
    let a = frames::enu_to_ned(&setpoint.acceleration_mps2).cast::<f32>();
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: p.x,
        y: p.y,
        z: p.z,
        vx: v.x,
        vy: v.y,
        vz: v.z,
        afx: a.x,
        afy: a.y,
        afz: a.z,
        yaw: frames::yaw_enu_to_ned(setpoint.yaw_rad) as f32,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(MASK_POS_VEL_ACC_YAW),
        target_system: target,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

async fn send(peer: &Peer, message: &impl rendezvous_common::proto::encode::Outgoing) {
    let Some(address) = peer.address else { return };
    if let Err(err) = peer.link.send_to(address, message).await {
        tracing::warn!(vehicle = peer.id, "send failed: {err}");
    }
}

/// The next datagram on any vehicle's link.
async fn recv_any(peers: &[Peer]) -> Result<(usize, Received), LinkError> {
    let receives = peers
        .iter()
        .enumerate()
        .map(|(index, peer)| Box::pin(async move { peer.link.recv().await.map(|r| (index, r)) }));
    futures::future::select_all(receives).await.0
}

/// Mission time against the plans' end and each vehicle's tracking error now: a bar on a
/// terminal, a log line every half second elsewhere (logs, CI).
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    last_update: Instant,
}

impl Progress {
    fn new() -> Progress {
        let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
            let bar = indicatif::ProgressBar::hidden();
            bar.set_style(
                indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            bar
        });
        Progress { bar, last_update: Instant::now() }
    }

    fn update(&mut self, mission: &Mission, now_s: f64, peers: &[Peer], plans: &[Option<Trajectory>]) {
        let period = if self.bar.is_some() { Duration::from_millis(100) } else { Duration::from_millis(500) };
        if self.last_update.elapsed() < period {
            return;
        }
        self.last_update = Instant::now();
        let Some(t) = mission.mission_time_s(now_s).filter(|t| *t >= 0.0) else { return };
        let end_s = plans.iter().flatten().map(Trajectory::total_time_s).fold(0.0, f64::max);
        let mut errors = String::new();
        for (peer, plan) in peers.iter().zip(plans) {
            if let (Some(plan), Some(raw), Some(offset_s)) = (plan, peer.raw.last(), peer.clock_offset_s) {
                let sample = raw.on_mission_clock(offset_s, now_s - t);
                let error_m =
                    (sample.position_m - plan.eval(sample.mission_time_s.max(0.0)).position_m).norm();
                errors.push_str(&format!("  vehicle {}: {:5.1} cm", peer.id, error_m * 100.0));
            }
        }
        let clock = format!("t = {t:6.2} / {end_s:.2} s");
        match &self.bar {
            Some(bar) => {
                if bar.is_hidden() {
                    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                    bar.set_length((end_s * 1000.0) as u64);
                }
                bar.set_prefix(clock);
                bar.set_position((t.min(end_s) * 1000.0) as u64);
                bar.set_message(errors);
            }
            None => tracing::info!("{clock}{errors}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Sends every sample recorded since the last call to the Rerun recording, on the mission
/// clock as the vehicles' clock offsets are known now.
fn record_new_samples(
    recorder: &mut Recorder,
    peers: &mut [Peer],
    plans: &[Option<Trajectory>],
    start_s: f64,
) {
    for (peer, plan) in peers.iter_mut().zip(plans) {
        let (Some(plan), Some(offset_s)) = (plan, peer.clock_offset_s) else { continue };
        for raw in &peer.raw[peer.recorded..] {
            let sample = raw.on_mission_clock(offset_s, start_s);
            if let Err(err) =
                recorder.log_sample(peer.id, &sample, &plan.eval(sample.mission_time_s.max(0.0)))
            {
                tracing::warn!("Rerun recording: {err}");
                break;
            }
        }
        peer.recorded = peer.raw.len();
    }
}

/// Ends a vehicle process: SIGTERM, a grace period, then SIGKILL.
async fn stop_child(peer: &mut Peer) {
    let Some(mut child) = peer.child.take() else { return };
    #[cfg(unix)]
    if let Some(pid) = child.id() {
        let _ = std::process::Command::new("kill").args(["-TERM", &pid.to_string()]).status();
    }
    if tokio::time::timeout(Duration::from_secs(5), child.wait()).await.is_err() {
        let _ = child.kill().await;
    }
}

fn flight_log(
    scenario: &Scenario,
    team: &Option<TeamPlan>,
    peers: &[Peer],
    mission: &Mission,
    ending: &Ending,
    start_s: f64,
    plans: &[Option<Trajectory>],
) -> FlightLog {
    let vehicles = peers
        .iter()
        .enumerate()
        .filter_map(|(index, peer)| {
            let plan = plans.get(index)?.clone()?;
            let planned = team.as_ref()?.vehicles.get(index)?;
            let offset_s = peer.clock_offset_s.unwrap_or(0.0);
            let samples = peer
                .raw
                .iter()
                .map(|raw| raw.on_mission_clock(offset_s, start_s))
                .filter(|s| s.mission_time_s.is_finite())
                .collect();
            let outcome = match (mission.failure(index), ending) {
                (Some(reason), _) => VehicleOutcome::Failed { reason: reason.to_owned() },
                (None, Ending::Completed) => VehicleOutcome::Completed,
                (None, Ending::Aborted { reason, .. }) => VehicleOutcome::Aborted { reason: reason.clone() },
            };
            Some(VehicleLog {
                measured_until_s: mission
                    .landing_start_s()
                    .map_or(f64::INFINITY, |landing_s| landing_s - start_s),
                vehicle_id: peer.id,
                theta_s: planned.report.theta_s,
                arrival_offset_s: scenario.vehicles[index].arrival_offset_s,
                waypoints_m: plan.waypoints_m().to_vec(),
                plan,
                samples,
                outcome,
            })
        })
        .collect();
    FlightLog {
        scenario: scenario.name.clone(),
        theta_star_s: team.as_ref().and_then(|t| t.theta_star_s),
        vehicles,
    }
}
