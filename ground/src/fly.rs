//! `ground fly`: the thin async shell around the [`Mission`] executor. It starts (or attaches
//! to) the vehicles, talks to them over as few MAVLink links as it can (one socket for all
//! the vehicles it starts; one per listen address when attaching), routes their frames by
//! system id, turns telemetry into events and actions into MAVLink, records what the
//! vehicles report and what their links carry, and ends the processes it started, whatever
//! happens.

use crate::clock_sync::{ClockSync, RoundTrip};
use crate::flight_log::{FlightLog, LinkLog, ProcessCpu, TrackSample, VehicleLog, VehicleOutcome};
use crate::mission::{Action, Ending, Event, Mission, MissionConfig, Phase, SetpointEnu};
use crate::plan::Trajectory;
use crate::report::PlanSummary;
use crate::scenario::Scenario;
use crate::team::{TeamPlan, plan_team};
use crate::viz::{LiveViewer, Recorder};
use mavlink::Message as _;
use mavlink::dialects::common::{
    MavFrame, MavMessage, MavModeFlag, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
    TIMESYNC_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rendezvous_common::frames;
use rendezvous_common::link::{LinkConfig, LinkError, MavLink, Received, receive_into};
use rendezvous_common::proto::command::{CommandAck, CommandLong};
use rendezvous_common::proto::encode::RawMessage;
use rendezvous_common::signing::{SharedSigning, SigningKey};
use std::collections::VecDeque;
use std::future::Future;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::process::{Child, Command};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// The ground's MAVLink identity (QGroundControl's and MAVSDK's).
pub const GROUND_SYSTEM_ID: u8 = 255;
pub const GROUND_COMPONENT_ID: u8 = 190;
/// MAVSDK's base port: the API link of PX4 instance i pushes to 14540 + i.
pub const API_TARGET_BASE_PORT: u16 = 14540;
/// PX4's API link port of instance 0: where a vehicle alone on its host listens.
pub const API_BIND_BASE_PORT: u16 = 14580;
/// SET_POSITION_TARGET type mask: position, velocity, acceleration and yaw used; yaw rate
/// ignored (bit 11).
const MASK_POS_VEL_ACC_YAW: u16 = 0x0800;
/// How often the shell wakes to run the executor, at most (wall). [s]
const TICK_WALL_S: f64 = 0.002;
/// ... and at least: the timer's resolution (wall). [s]
const MIN_TICK_WALL_S: f64 = 0.001;
/// How often the shell checks that the vehicle processes it started are alive (wall).
const CHILD_CHECK_PERIOD: Duration = Duration::from_millis(50);
/// A GCS HEARTBEAT to every vehicle this often (wall), as QGroundControl and MAVSDK send
/// one: it keeps the ground among a vehicle's peers while it has nothing else to say.
const GCS_HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// A TIMESYNC request to every vehicle this often (wall): enough round trips to find the
/// least delay each way within seconds even through a lossy, jittered link, for a few
/// bytes a second.
const TIMESYNC_PERIOD: Duration = Duration::from_millis(200);
/// Datagrams received and not yet taken by the event loop; when full, the receivers wait
/// and the sockets' buffers take the rest.
const RECEIVE_QUEUE_DATAGRAMS: usize = 4096;
/// Setpoints kept waiting for the telemetry that shows them (a silent vehicle must not grow
/// the queue without bound).
const MAX_AWAITING_EFFECT: usize = 1024;
/// How long the vehicle processes get to end after SIGTERM, all together (wall).
const STOP_GRACE: Duration = Duration::from_secs(5);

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
    /// Vehicles already running: listen where they push their API telemetry (one address
    /// for all, or one per vehicle in scenario order), and greet each vehicle's own address
    /// where one is known.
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
    /// MAVLink 2 signing (MAVLINK.md item 20): every link signs and refuses unsigned,
    /// wrongly signed and replayed frames; started vehicles get the same key file.
    pub signing: Option<SigningKeyFile>,
}

/// A signing key and the file it was read from (passed on to the vehicles started).
#[derive(Debug, Clone)]
pub struct SigningKeyFile {
    pub path: PathBuf,
    pub key: SigningKey,
}

impl SigningKeyFile {
    pub fn read(path: &std::path::Path) -> Result<Self, rendezvous_common::signing::KeyFileError> {
        Ok(SigningKeyFile { path: path.to_owned(), key: SigningKey::read_file(path)? })
    }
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
    /// What each vehicle's link carried, on the mission clock, in scenario order.
    pub links: Vec<LinkLog>,
    /// Mission time at which the vehicles were told to land (or the flight ended). [s]
    pub flying_until_s: f64,
    /// The ground process's own CPU time over the flight, where /proc can tell.
    pub ground_cpu: Option<ProcessCpu>,
    /// Datagrams the kernel dropped at the ground's sockets (full receive buffers), where
    /// the system tells.
    pub ground_socket_drops: Option<u64>,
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
    #[error("ground link for the vehicles: {0}")]
    SharedLink(#[source] LinkError),
    #[error(
        "--attach needs one listen address for all vehicles or one per vehicle: {given} given for {needed} vehicles"
    )]
    AttachAddresses { given: usize, needed: usize },
    #[error("Rerun recording: {0}")]
    Recording(#[from] crate::viz::VizError),
}

/// One vehicle as the shell sees it.
struct Peer {
    id: u8,
    /// Which of the ground's links it talks on.
    link: usize,
    /// Learned from its first frame (or given, when attaching).
    address: Option<SocketAddr>,
    child: Option<Child>,
    /// When its process was started. [wall]
    started: Instant,
    /// Samples on the vehicle's clock.
    raw: Vec<RawSample>,
    attitude: Option<UnitQuaternion<f64>>,
    /// Its clock against the ground's (TIMESYNC, else telemetry), and its uplink delay.
    clock: ClockSync,
    /// Raw samples already sent to the recording.
    recorded: usize,
    /// What its link carried, on the ground clock until the flight log shifts it.
    link_log: LinkLog,
    /// Ground-clock send times of the setpoints whose effect has not been seen yet. [s]
    awaiting_effect: VecDeque<f64>,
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

/// The links and the vehicles on them.
struct Connected {
    links: Vec<Arc<MavLink>>,
    peers: Vec<Peer>,
}

/// [bytes] The receive buffer asked for each of the ground's sockets. A hundred vehicles
/// send several thousand datagrams a second to one socket, and the system default (about
/// 200 KiB on Linux, where a small datagram takes about a kilobyte of it) holds a few tens
/// of milliseconds of them: a ground task kept off the cores longer than that, on a machine
/// the vehicles share, would lose telemetry. 4 MiB holds about a second; Linux grants up to
/// `net.core.rmem_max`.
const GROUND_RECV_BUFFER_BYTES: usize = 4 << 20;

fn ground_link_config(bind: SocketAddr) -> LinkConfig {
    LinkConfig::new(bind, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID).recv_buffer_bytes(GROUND_RECV_BUFFER_BYTES)
}

/// How often the executor runs: twice per setpoint period in wall time, so that no
/// setpoint slips a whole period, within the timer's reach. [s of wall time]
pub fn tick_wall_s(setpoint_rate_hz: f64, speed: f64) -> f64 {
    (0.5 / (setpoint_rate_hz * speed)).clamp(MIN_TICK_WALL_S, TICK_WALL_S)
}

/// Flies a scenario. Returns once every vehicle has landed (or the mission was abandoned)
/// and every process it started has ended.
pub async fn fly(options: FlyOptions, interrupt: impl Future<Output = ()>) -> Result<FlyOutcome, FlyError> {
    let command_started = Instant::now();
    let scenario = &options.scenario;
    let mut recorder = Some(Recorder::open(Some(&options.rrd), options.viewer.as_ref())?);
    let Connected { links, mut peers } = connect(&options).await?;
    let start = Instant::now();
    let clock_s = |at: Instant| at.duration_since(start).as_secs_f64() * options.speed;
    let mut by_system_id = [None; 256];
    for (index, peer) in peers.iter().enumerate() {
        by_system_id[usize::from(peer.id)] = Some(index);
    }
    let (received_tx, mut received_rx) = mpsc::channel(RECEIVE_QUEUE_DATAGRAMS);
    let receivers: Vec<_> = links
        .iter()
        .enumerate()
        .map(|(index, link)| tokio::spawn(receive_into(link.clone(), index, received_tx.clone())))
        .collect();
    drop(received_tx);
    let names = peers
        .iter()
        .map(|p| match p.address {
            Some(addr) => format!("vehicle {} at {addr}", p.id),
            None => format!("vehicle {} (listening on {})", p.id, links[p.link].local_addr()),
        })
        .collect();
    let mut mission = Mission::new(options.mission, names, 0.0);
    let mut team: Option<TeamPlan> = None;
    let mut plans: Vec<Option<Trajectory>> = vec![None; peers.len()];
    let mut planning: Option<tokio::task::JoinHandle<Result<TeamPlan, crate::team::TeamPlanError>>> = None;
    let mut first_setpoint: Option<f64> = None;
    let mut progress = Progress::new();
    let mut events = Vec::new();
    let mut actions: Vec<Action> = Vec::new();
    let mut interrupted = false;
    tokio::pin!(interrupt);
    let every = |period: Duration| {
        let mut interval = tokio::time::interval(period);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        interval
    };
    let mut ticker =
        every(Duration::from_secs_f64(tick_wall_s(options.mission.setpoint_rate_hz, options.speed)));
    let mut child_check = every(CHILD_CHECK_PERIOD);
    let mut heartbeat = every(GCS_HEARTBEAT_PERIOD);
    let mut timesync = every(TIMESYNC_PERIOD);

    while mission.phase() != &Phase::Done {
        tokio::select! {
            biased;
            () = &mut interrupt, if !interrupted => {
                interrupted = true;
                events.push(Event::Interrupt);
            }
            Some((link, received)) = received_rx.recv() => {
                let now_s = clock_s(Instant::now());
                take_frames(&mut peers, &by_system_id, link, received, now_s, &mut events);
            }
            planned = async { planning.as_mut().expect("polled only while planning").await }, if planning.is_some() => {
                planning = None;
                let now_s = clock_s(Instant::now());
                let result = match planned {
                    Ok(result) => result.map_err(|err| err.to_string()),
                    Err(err) => Err(format!("the planner stopped: {err}")),
                };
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
                let flown = result.map(|planned| planned.vehicles.into_iter().map(|v| v.coordinated).collect());
                actions.extend(mission.start(flown, now_s));
            }
            _ = child_check.tick() => {
                for (index, peer) in peers.iter_mut().enumerate() {
                    if let Some(child) = peer.child.as_mut()
                        && let Ok(Some(status)) = child.try_wait()
                    {
                        peer.child = None;
                        events.push(Event::Exited { vehicle: index, status: status.to_string() });
                    }
                }
            }
            _ = heartbeat.tick() => {
                let greeting = rendezvous_common::proto::build::gcs_heartbeat();
                for peer in &peers {
                    send(&links, peer, &greeting).await;
                }
            }
            _ = timesync.tick() => {
                let sent_ns = (clock_s(Instant::now()) * 1e9) as i64;
                for peer in &peers {
                    send(&links, peer, &timesync_request(peer.id, sent_ns)).await;
                }
            }
            _ = ticker.tick() => {
                let now_s = clock_s(Instant::now());
                for (index, peer) in peers.iter().enumerate() {
                    mission.set_setpoint_lead_s(index, peer.clock.uplink_delay_s().unwrap_or(0.0));
                }
                actions.extend(mission.update(now_s, &std::mem::take(&mut events)));
                if let (Some(recorder), Some(start_s)) = (recorder.as_mut(), mission.flight_start_s()) {
                    record_new_samples(recorder, &mut peers, &plans, start_s);
                }
                progress.update(&mission, now_s, &peers, &plans);
            }
        }
        // What the executor asked for, in its order.
        for action in std::mem::take(&mut actions) {
            match action {
                Action::PlanFrom { positions_m } => {
                    // Planning a large team takes seconds: off the event loop, which keeps
                    // hearing the vehicles meanwhile.
                    let scenario = scenario.clone();
                    planning = Some(tokio::task::spawn_blocking(move || plan_from(&scenario, &positions_m)));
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
                    send(
                        &links,
                        peer,
                        &RawMessage { message_id: 76, payload: message.to_payload().to_vec() },
                    )
                    .await;
                }
                Action::Setpoint { vehicle, setpoint } => {
                    if first_setpoint.is_none() && matches!(mission.phase(), Phase::Flying { .. }) {
                        first_setpoint = Some(command_started.elapsed().as_secs_f64());
                        for peer in &peers {
                            tracing::info!(vehicle = peer.id, "clock: {}", peer.clock);
                        }
                    }
                    let now_s = clock_s(Instant::now());
                    let peer = &mut peers[vehicle];
                    let time_boot_ms = (now_s * 1000.0) as u32;
                    send(&links, peer, &setpoint_message(peer.id, time_boot_ms, &setpoint)).await;
                    peer.link_log.setpoints_sent_s.push(now_s);
                    if peer.awaiting_effect.len() >= MAX_AWAITING_EFFECT {
                        peer.awaiting_effect.pop_front();
                    }
                    peer.awaiting_effect.push_back(now_s);
                }
                Action::Say(text) => tracing::info!("{text}"),
            }
        }
    }

    progress.finish();
    warn_of_refused_frames(&links, &peers);
    for receiver in receivers {
        receiver.abort();
    }
    let ending = mission.ending().unwrap_or(Ending::Aborted { reason: "unknown".into(), failed: Vec::new() });
    // Without a start there is no mission time: no samples are kept.
    let start_s = mission.flight_start_s().unwrap_or(f64::NAN);
    stop_children(&mut peers).await;
    if let Some(recorder) = recorder.take() {
        // Flushing blocks (file footer, then any viewer): off the async threads.
        match tokio::task::spawn_blocking(move || recorder.finish()).await {
            Ok(Ok(())) => {}
            Ok(Err(err)) => tracing::warn!("Rerun recording: {err}"),
            Err(err) => tracing::warn!("Rerun recording: {err}"),
        }
    }
    let ground_socket_drops = links.iter().map(|link| link.kernel_drops()).sum();
    let ground_cpu = process_cpu_s("self")
        .map(|cpu_s| ProcessCpu { cpu_s, wall_s: command_started.elapsed().as_secs_f64() });
    let log = flight_log(scenario, &team, &peers, &mission, &ending, start_s, &plans);
    let shift_s = if start_s.is_finite() { start_s } else { 0.0 };
    let links = peers.iter().map(|peer| link_log_on_mission_clock(&peer.link_log, shift_s)).collect();
    let flying_until_s = mission.landing_start_s().map_or(f64::INFINITY, |landing_s| landing_s - start_s);
    Ok(FlyOutcome {
        log,
        ending,
        team,
        time_to_first_setpoint_s: first_setpoint,
        links,
        flying_until_s,
        ground_cpu,
        ground_socket_drops,
    })
}

/// A link log with its times moved from the ground clock to the mission clock.
fn link_log_on_mission_clock(log: &LinkLog, start_s: f64) -> LinkLog {
    let mut log = log.clone();
    for stream in &mut log.streams {
        stream.first_s -= start_s;
        stream.last_s -= start_s;
    }
    for sent_s in &mut log.setpoints_sent_s {
        *sent_s -= start_s;
    }
    log
}

/// Says which links refused frames by signing: a vehicle never heard because its key
/// differs would otherwise be only a missing HEARTBEAT.
fn warn_of_refused_frames(links: &[Arc<MavLink>], peers: &[Peer]) {
    for (index, link) in links.iter().enumerate() {
        let s = link.stats().signing;
        if s.rejected() == 0 {
            continue;
        }
        let ids: Vec<String> = peers.iter().filter(|p| p.link == index).map(|p| p.id.to_string()).collect();
        eprintln!(
            "warning: the link on {} (vehicles {}) refused {} frames by signing ({} unsigned, {} wrongly \
             signed, {} replayed): do the vehicles use the same --signing-key?",
            link.local_addr(),
            ids.join(", "),
            s.rejected(),
            s.unsigned,
            s.bad_signature,
            s.replayed + s.stale_new_stream
        );
    }
}

/// Binds the ground's links and starts the vehicle processes.
async fn connect(options: &FlyOptions) -> Result<Connected, FlyError> {
    let vehicles = &options.scenario.vehicles;
    let mut peers = Vec::with_capacity(vehicles.len());
    let mut links: Vec<Arc<MavLink>> = Vec::new();
    // One signing state for all of the ground's links, each link its own link id.
    let signing = SharedSigning::new(options.signing.as_ref().map(|s| s.key.clone()));
    let sign = |link: MavLink, index: usize| link.with_signing(signing.clone(), index as u8);
    match &options.source {
        VehicleSource::Spawn { binary, free_ports, gcs_target } => {
            if !binary.exists() {
                return Err(FlyError::VehicleBinaryMissing(binary.clone()));
            }
            // One socket for every vehicle: their API links all push here, and frames are
            // told apart by system id.
            let bind = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
            let link = MavLink::bind(ground_link_config(bind)).await.map_err(FlyError::SharedLink)?;
            let link = Arc::new(sign(link, 0));
            let api_target = link.local_addr().to_string();
            links.push(link);
            for (instance, vehicle) in vehicles.iter().enumerate() {
                let [x, y, z] = vehicle.waypoints_m[0];
                let mut command = Command::new(binary);
                command
                    .args(["--instance", &instance.to_string(), "--sysid", &vehicle.id.to_string()])
                    .args(["--spawn", &format!("{x},{y},{z}"), "--model", &vehicle.model])
                    .args(["--speed", &options.speed.to_string()])
                    .args(["--api-target", &api_target])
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
                if let Some(signing) = &options.signing {
                    command.arg("--signing-key").arg(&signing.path);
                }
                let child = command.spawn().map_err(|source| FlyError::Spawn {
                    id: vehicle.id,
                    binary: binary.clone(),
                    source,
                })?;
                peers.push(peer(vehicle.id, 0, None, Some(child)));
            }
        }
        VehicleSource::Attach { listen, vehicles: addresses } => {
            if listen.len() != 1 && listen.len() != vehicles.len() {
                return Err(FlyError::AttachAddresses { given: listen.len(), needed: vehicles.len() });
            }
            // One listen address is one socket for all; of one per vehicle, equal ones share
            // a socket (but port 0 is a new socket each time).
            let shared = listen.len() == 1;
            let mut bound: Vec<SocketAddr> = Vec::new();
            for (index, vehicle) in vehicles.iter().enumerate() {
                let at = listen[if shared { 0 } else { index }];
                let existing = if shared && index > 0 {
                    Some(0)
                } else {
                    bound.iter().position(|b| *b == at && at.port() != 0)
                };
                let link_index = match existing {
                    Some(existing) => existing,
                    None => {
                        let link = MavLink::bind(ground_link_config(at))
                            .await
                            .map_err(|source| FlyError::Link { id: vehicle.id, source })?;
                        links.push(Arc::new(sign(link, links.len())));
                        bound.push(at);
                        links.len() - 1
                    }
                };
                let address = addresses.get(index).copied().flatten();
                let peer = peer(vehicle.id, link_index, address, None);
                // Greet it at once, so that it adds us to its peers even if it pushes elsewhere.
                send(&links, &peer, &rendezvous_common::proto::build::gcs_heartbeat()).await;
                peers.push(peer);
            }
        }
    }
    Ok(Connected { links, peers })
}

fn peer(id: u8, link: usize, address: Option<SocketAddr>, child: Option<Child>) -> Peer {
    Peer {
        id,
        link,
        address,
        child,
        started: Instant::now(),
        raw: Vec::new(),
        attitude: None,
        clock: ClockSync::default(),
        recorded: 0,
        link_log: LinkLog { vehicle_id: id, ..LinkLog::default() },
        awaiting_effect: VecDeque::new(),
    }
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

/// Turns a datagram heard on link `link` into events and recorded samples, each frame for
/// the vehicle whose system id it carries, if that vehicle talks on this link.
fn take_frames(
    peers: &mut [Peer],
    by_system_id: &[Option<usize>; 256],
    link: usize,
    received: Received,
    now_s: f64,
    events: &mut Vec<Event>,
) {
    let mut heard = None;
    for frame in &received.frames {
        // Only a vehicle's autopilot, on its own link: a link may also hear other systems
        // (PX4's instance 10 pushes its API link to 14550, where every GCS link pushes).
        let Some(index) = by_system_id[usize::from(frame.system_id)] else { continue };
        let peer = &mut peers[index];
        if frame.component_id != 1 || peer.link != link {
            continue;
        }
        peer.address.get_or_insert(received.from);
        // Any frame proves it alive; one event per datagram is enough.
        if heard != Some(index) {
            events.push(Event::Heard { vehicle: index });
            heard = Some(index);
        }
        if let Some(message) = &frame.message {
            peer.link_log.count_message(frame.message_id, message.message_name(), now_s);
        }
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
                peer.clock.observe_telemetry(vehicle_time_s, now_s);
                let Some(offset_s) = peer.clock.offset_s() else { continue };
                // The setpoints sent before the vehicle computed this one: it is the first
                // telemetry that can show them.
                let computed_at_s = vehicle_time_s + offset_s;
                while let Some(&sent_s) = peer.awaiting_effect.front()
                    && sent_s <= computed_at_s
                {
                    peer.awaiting_effect.pop_front();
                    peer.link_log.setpoint_latencies_s.push(now_s - sent_s);
                }
                // A duplicate or a late datagram adds no sample: samples stay in time order.
                if peer.raw.last().is_some_and(|last| last.vehicle_time_s >= vehicle_time_s) {
                    continue;
                }
                peer.raw.push(RawSample {
                    vehicle_time_s,
                    position_m,
                    velocity_mps,
                    attitude: peer.attitude,
                });
                events.push(Event::Position { vehicle: index, position_m, velocity_mps });
            }
            // A reply to our request (tc1 ≠ 0), addressed to us or, from older PX4, to all.
            Some(MavMessage::TIMESYNC(t))
                if t.tc1 != 0
                    && matches!(
                        (t.target_system, t.target_component),
                        (0, 0) | (GROUND_SYSTEM_ID, GROUND_COMPONENT_ID)
                    ) =>
            {
                let trip = RoundTrip {
                    sent_s: t.ts1 as f64 * 1e-9,
                    vehicle_s: t.tc1 as f64 * 1e-9,
                    received_s: now_s,
                };
                if let Err(err) = peer.clock.add_round_trip(trip) {
                    tracing::debug!(vehicle = peer.id, "TIMESYNC reply ignored: {err}");
                }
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

/// A TIMESYNC request (tc1 = 0) stamped with the ground clock, as MAVSDK sends one, but
/// addressed to one vehicle. [ns]
fn timesync_request(target: u8, sent_ns: i64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: sent_ns, target_system: target, target_component: 1 })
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

async fn send(
    links: &[Arc<MavLink>],
    peer: &Peer,
    message: &impl rendezvous_common::proto::encode::Outgoing,
) {
    let Some(address) = peer.address else { return };
    if let Err(err) = links[peer.link].send_to(address, message).await {
        tracing::warn!(vehicle = peer.id, "send failed: {err}");
    }
}

/// Mission time against the plans' end and the tracking error now: a bar on a terminal, a
/// log line every half second elsewhere (logs, CI). Each vehicle's error for a few
/// vehicles; the mean and the worst for a swarm.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    last_update: Instant,
}

/// Up to this many vehicles, the progress line names each one's error.
const PROGRESS_EACH_UP_TO: usize = 5;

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
        let mut errors_m = Vec::with_capacity(peers.len());
        for (peer, plan) in peers.iter().zip(plans) {
            if let (Some(plan), Some(raw), Some(offset_s)) = (plan, peer.raw.last(), peer.clock.offset_s()) {
                let sample = raw.on_mission_clock(offset_s, now_s - t);
                let error_m =
                    (sample.position_m - plan.eval(sample.mission_time_s.max(0.0)).position_m).norm();
                errors_m.push((peer.id, error_m));
            }
        }
        let errors = progress_errors(&errors_m);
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

/// The tracking errors for the progress line: each vehicle's for a few, else the mean and
/// the worst with its vehicle.
fn progress_errors(errors_m: &[(u8, f64)]) -> String {
    if errors_m.len() <= PROGRESS_EACH_UP_TO {
        return errors_m.iter().map(|(id, e)| format!("  vehicle {id}: {:5.1} cm", e * 100.0)).collect();
    }
    let mean_m = errors_m.iter().map(|(_, e)| e).sum::<f64>() / errors_m.len() as f64;
    let (worst_id, worst_m) =
        errors_m.iter().copied().fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    format!(
        "  {} vehicles: mean {:5.1} cm, worst {:5.1} cm (vehicle {worst_id})",
        errors_m.len(),
        mean_m * 100.0,
        worst_m * 100.0
    )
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
        let (Some(plan), Some(offset_s)) = (plan, peer.clock.offset_s()) else { continue };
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

/// Ends the vehicle processes: their CPU time read first, SIGTERM to all at once, a grace
/// period for all together, then SIGKILL for any left.
async fn stop_children(peers: &mut [Peer]) {
    let mut pids = Vec::new();
    for peer in peers.iter_mut() {
        let Some(pid) = peer.child.as_ref().and_then(Child::id) else { continue };
        peer.link_log.process_cpu = process_cpu_s(&pid.to_string())
            .map(|cpu_s| ProcessCpu { cpu_s, wall_s: peer.started.elapsed().as_secs_f64() });
        pids.push(pid.to_string());
    }
    #[cfg(unix)]
    if !pids.is_empty() {
        let _ = std::process::Command::new("kill").arg("-TERM").args(&pids).status();
    }
    let deadline = Instant::now() + STOP_GRACE;
    for peer in peers.iter_mut() {
        let Some(mut child) = peer.child.take() else { continue };
        if tokio::time::timeout_at(deadline, child.wait()).await.is_err() {
            let _ = child.kill().await;
        }
    }
}

/// User plus system CPU time of a process (`self` or a pid) from /proc; `None` where there
/// is no /proc or the process is gone. [s]
fn process_cpu_s(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat_cpu_ticks(&stat).map(|ticks| ticks as f64 / CLOCK_TICKS_PER_S)
}

/// /proc reports CPU times in USER_HZ ticks, 100 per second on every Linux.
const CLOCK_TICKS_PER_S: f64 = 100.0;

/// utime + stime (fields 14 and 15) of a /proc/PID/stat line. The command name (field 2)
/// may hold spaces and parentheses, so fields are counted after its last `)`.
fn parse_stat_cpu_ticks(stat: &str) -> Option<u64> {
    let after_name = &stat[stat.rfind(')')? + 1..];
    let mut fields = after_name.split_whitespace().skip(11); // fields 3..=13
    let utime: u64 = fields.next()?.parse().ok()?;
    let stime: u64 = fields.next()?.parse().ok()?;
    Some(utime + stime)
}

/// Why `--vehicle-hosts` could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HostsError {
    #[error("{0:?} is not an IPv4 address")]
    Address(String),
    #[error("range {0:?} runs backwards")]
    Backwards(String),
    #[error("no hosts given")]
    Empty,
}

/// The hosts of `--vehicle-hosts`: comma-separated IPv4 addresses and ranges, a range being
/// `FIRST-LAST` with LAST a whole address or only its last number (`127.0.0.2-127.0.0.11`,
/// `10.0.0.5-9`, `10.0.0.5,10.0.1.7-8`).
pub fn parse_vehicle_hosts(text: &str) -> Result<Vec<Ipv4Addr>, HostsError> {
    let address =
        |part: &str| part.trim().parse::<Ipv4Addr>().map_err(|_| HostsError::Address(part.trim().to_owned()));
    let mut hosts = Vec::new();
    for item in text.split(',').filter(|item| !item.trim().is_empty()) {
        let Some((first, last)) = item.split_once('-') else {
            hosts.push(address(item)?);
            continue;
        };
        let first = address(first)?;
        let last = match last.trim().parse::<u8>() {
            Ok(octet) => {
                let [a, b, c, _] = first.octets();
                Ipv4Addr::new(a, b, c, octet)
            }
            Err(_) => address(last)?,
        };
        let (from, to) = (u32::from(first), u32::from(last));
        if to < from {
            return Err(HostsError::Backwards(item.trim().to_owned()));
        }
        hosts.extend((from..=to).map(Ipv4Addr::from));
    }
    if hosts.is_empty() {
        return Err(HostsError::Empty);
    }
    Ok(hosts)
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
            let offset_s = peer.clock.offset_s().unwrap_or(0.0);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_executor_ticks_twice_per_setpoint_within_the_timers_reach() {
        assert_eq!(tick_wall_s(50.0, 1.0), TICK_WALL_S);
        assert!((tick_wall_s(50.0, 8.0) - 0.00125).abs() < 1e-12);
        assert_eq!(tick_wall_s(50.0, 100.0), MIN_TICK_WALL_S);
    }

    #[test]
    fn cpu_ticks_are_read_after_the_command_name() {
        let stat = "4242 (vehicle (x) 2) S 1 4242 4242 0 -1 4194304 500 0 0 0 123 45 0 0 20 0 3 0 100 0 0";
        assert_eq!(parse_stat_cpu_ticks(stat), Some(168));
        assert_eq!(parse_stat_cpu_ticks("4242 (vehicle) S 1"), None);
        assert_eq!(parse_stat_cpu_ticks("no name"), None);
        // This process has a /proc entry on Linux, and it has used some CPU by now.
        if cfg!(target_os = "linux") {
            assert!(process_cpu_s("self").is_some());
        }
    }

    #[test]
    fn vehicle_hosts_are_lists_and_ranges() {
        let ip = |text: &str| text.parse::<Ipv4Addr>().unwrap();
        assert_eq!(
            parse_vehicle_hosts("127.0.0.2-127.0.0.4").unwrap(),
            [ip("127.0.0.2"), ip("127.0.0.3"), ip("127.0.0.4")]
        );
        assert_eq!(
            parse_vehicle_hosts("10.0.0.5, 10.0.1.254-10.0.2.0,10.0.3.7-8").unwrap(),
            [
                ip("10.0.0.5"),
                ip("10.0.1.254"),
                ip("10.0.1.255"),
                ip("10.0.2.0"),
                ip("10.0.3.7"),
                ip("10.0.3.8")
            ]
        );
        assert_eq!(parse_vehicle_hosts("127.0.0.4-2"), Err(HostsError::Backwards("127.0.0.4-2".into())));
        assert_eq!(parse_vehicle_hosts("127.0.0.x"), Err(HostsError::Address("127.0.0.x".into())));
        assert_eq!(parse_vehicle_hosts("127.0.0.2-300"), Err(HostsError::Address("300".into())));
        assert_eq!(parse_vehicle_hosts(" , "), Err(HostsError::Empty));
    }

    #[test]
    fn a_swarms_progress_shows_the_mean_and_the_worst() {
        let few = progress_errors(&[(1, 0.01), (2, 0.02)]);
        assert_eq!(few, "  vehicle 1:   1.0 cm  vehicle 2:   2.0 cm");
        let many: Vec<(u8, f64)> = (1..=10).map(|id| (id, if id == 7 { 0.05 } else { 0.01 })).collect();
        assert_eq!(progress_errors(&many), "  10 vehicles: mean   1.4 cm, worst   5.0 cm (vehicle 7)");
    }
}
