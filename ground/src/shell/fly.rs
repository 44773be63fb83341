//! `ground fly`: the thin async shell around the [`Mission`] executor. It starts (or attaches
//! to) the vehicles, talks to them over as few MAVLink links as it can (one socket for all
//! the vehicles it starts; one per listen address when attaching), routes their frames by
//! system id, turns telemetry into events and actions into MAVLink, records what the
//! vehicles report and what their links carry, and ends the processes it started, whatever
//! happens.

use super::progress::{Progress, VehicleProgress};
use super::vehicles::{
    SigningKeyFile, SpawnSettings, VehicleProcess, VehicleSource, ground_link_config, process_id, send_to,
    vehicle_name,
};
use crate::link::{self, VehicleMessage};
use crate::mission::clock_sync::{ClockSync, RoundTrip};
use crate::mission::flight::{
    Action, CMD_ARM_DISARM, Ending, Event, Hold, Mission, MissionConfig, Phase, RecoordinationRecord,
    recoordinate_team,
};
use crate::mission::flight_log::{FlightLog, LinkLog, ProcessCpu, TrackSample, VehicleOutcome};
use crate::mission::local_frames::LocalFrames;
use crate::mission::overload::{OnOverload, Overload, OverloadMonitor};
use crate::output::recording::{LiveViewer, Recorder};
use crate::output::report::{FlightReport, HoldSummary, LossSummary, OverloadSummary, PlanSummary};
use crate::output::run_file::{ApiLink, GcsLink, RUN_FILE_FORMAT, RunFile, RunVehicle, SigningState};
use crate::planning::limits::VehicleLimits;
use crate::planning::plan::PlanRequest;
use crate::planning::plan::Trajectory;
use crate::planning::progress::ProgressEstimate;
use crate::planning::team::{TeamPlan, plan_request, plan_team_with_limits};
use crate::scenario::Scenario;
use mavlink::Message as _;
use nalgebra::{UnitQuaternion, Vector3};
use rendezvous_common::frames::GeoOrigin;
use rendezvous_common::link::{LinkError, MavLink, Received, Receivers, udp_sockets_of_process};
use rendezvous_common::proto::encode::Outgoing;
use rendezvous_common::px4::GCS_TARGET_PORT;
use rendezvous_common::signing::SharedSigning;
use std::collections::VecDeque;
use std::future::Future;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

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
/// How often each CM's estimate is kept for the report and the recording (mission time). [s]
const PROGRESS_LOG_PERIOD_S: f64 = 0.2;
/// How often, in flight, the report is rewritten and the recording's held samples are sent
/// on (wall): a ground killed mid-flight loses about this much of either, plus the time a
/// write takes and the recording's batching (200 ms).
const SNAPSHOT_PERIOD: Duration = Duration::from_millis(500);
/// A report copy is computed off the event loop, from every sample so far: for a long
/// flight of a large team that takes a while (about 0.1 s for 250 vehicles after 46 s, in
/// a release build), so copies start at least this many times that apart, keeping them to
/// a fifth of a core.
const SNAPSHOT_COST_SPACING: u32 = 5;
/// How often the shell reads the kernel's drop count at its sockets while the team flies
/// (wall): a read of /proc/net/udp, about a millisecond for hundreds of sockets.
const DROPS_CHECK_PERIOD: Duration = Duration::from_secs(1);
/// Samples sent to the recording per executor tick, at most. The countdown's first tick
/// finds every sample since the vehicles connected: 41 000 for 200 vehicles, which took
/// 0.68 s in one go (release build, 16 µs a sample), the event loop standing still.
/// 1000 a tick took 23 to 32 ms, more than a setpoint period; 200 a tick is about 5 ms,
/// and ten times what 200 vehicles add at 50 Hz.
const MAX_RECORDED_PER_TICK: usize = 200;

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
    /// MAVLink 2 signing (docs/interop.md item 20): every link signs and refuses unsigned,
    /// wrongly signed and replayed frames; started vehicles get the same key file.
    pub signing: Option<SigningKeyFile>,
    /// What to do once the ground no longer keeps up with the flight.
    pub on_overload: OnOverload,
    /// The files kept up to date while the flight runs; `None` writes neither.
    pub files: Option<RunFiles>,
}

/// The files a flight keeps up to date while it runs, so that a ground killed mid-flight
/// leaves its vehicles findable and loses at most about a second of what it measured.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// The JSON report, rewritten every [`SNAPSHOT_PERIOD`] with `"ending": "in progress"`
    /// (the caller writes the final one).
    pub report: PathBuf,
    /// The [`RunFile`]: written before the first arm and whenever an address is learned.
    pub run: PathBuf,
    /// The scenario file flown, if one was named.
    pub scenario_file: Option<PathBuf>,
}

/// What a flight produced, whatever its ending.
pub struct FlyOutcome {
    pub log: FlightLog,
    /// `None` while the flight runs (a snapshot for the report).
    pub ending: Option<Ending>,
    /// The executor's phase when this was taken.
    pub phase: &'static str,
    /// Mission time when this was taken; `None` before the mission clock starts. [s]
    pub mission_time_s: Option<f64>,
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
    /// Every re-coordination in flight, in order.
    pub recoordinations: Vec<RecoordinationRecord>,
    /// Every hold in flight, in order.
    pub holds: Vec<HoldSummary>,
    /// The vehicles lost in flight while the others flew on.
    pub losses: Vec<LossSummary>,
    /// The first overload the ground found itself in while the team flew.
    pub overload: Option<OverloadSummary>,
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
    Recording(#[from] crate::output::recording::VizError),
}

/// One vehicle as the shell sees it.
struct Peer {
    id: u8,
    /// Which of the ground's links it talks on.
    link: usize,
    /// Learned from its first frame (or given, when attaching).
    address: Option<SocketAddr>,
    /// Its process, when the ground started it.
    process: Option<VehicleProcess>,
    /// Samples on the vehicle's clock.
    raw: Vec<RawSample>,
    attitude: Option<UnitQuaternion<f64>>,
    /// Its clock against the ground's (TIMESYNC, else telemetry), and its uplink delay.
    clock: ClockSync,
    /// Raw samples already sent to the recording.
    recorded: usize,
    /// What its link carried, on the ground clock until the flight log shifts it.
    link_log: LinkLog,
    /// What its CM estimated in flight, every [`PROGRESS_LOG_PERIOD_S`] of mission time.
    progress_log: Vec<ProgressEstimate>,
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

/// The team planned, with each vehicle's problem; or why not.
type Planned = Result<(TeamPlan, Vec<PlanRequest>), crate::planning::team::TeamPlanError>;
/// θ* and every vehicle's new plan after a re-coordination; or why not.
type Recoordinated = Result<(f64, Vec<(usize, Trajectory)>), String>;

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
    let mut receivers = Receivers::start(&links, RECEIVE_QUEUE_DATAGRAMS);
    let names = peers.iter().map(|p| vehicle_name(p.id, p.address, links[p.link].local_addr())).collect();
    let mut mission = Mission::new(options.mission, names, 0.0);
    let mut local_frames = LocalFrames::new(world_origin(&options), peers.len());
    // A running vehicle did not boot with the scenario's params: they are set, and read
    // back, before its limits are read.
    if let VehicleSource::Attach { .. } = options.source {
        for (index, vehicle) in scenario.vehicles.iter().enumerate() {
            if !vehicle.params.is_empty() {
                mission
                    .set_params_first(index, vehicle.params.iter().map(|(k, v)| (k.clone(), *v)).collect());
            }
        }
    }
    for (index, vehicle) in scenario.vehicles.iter().enumerate() {
        let holds = vehicle.events.iter().map(|event| Hold { at_s: event.at_s, hold_s: event.hold_s });
        mission.set_holds(index, holds.collect());
    }
    let mut team: Option<TeamPlan> = None;
    let mut planning: Option<tokio::task::JoinHandle<Planned>> = None;
    // Each vehicle's problem as the team planned it, for re-coordinating in flight.
    let mut plan_requests: Arc<Vec<PlanRequest>> = Arc::default();
    let mut recoordinating: Option<tokio::task::JoinHandle<Recoordinated>> = None;
    let mut first_setpoint: Option<f64> = None;
    let mut progress = Progress::on_stderr();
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
    let mut snapshot = every(SNAPSHOT_PERIOD);
    // The report copy being written off the event loop, which gives back the samples it
    // was lent and how long it took; a new one waits until it is done.
    let mut snapshot_writing: Option<tokio::task::JoinHandle<(SampleMirror, Duration)>> = None;
    let mut mirror = SampleMirror::default();
    let mut snapshot_due = false;
    let mut next_snapshot = Instant::now();
    // How many vehicle addresses the run file holds (`None`: not written yet).
    let mut run_file_addresses: Option<usize> = None;
    update_run_file(&options, &links, &peers, &mut run_file_addresses);
    let mut drops_check = every(DROPS_CHECK_PERIOD);
    let mut overload = OverloadMonitor::new(peers.len(), options.mission.setpoint_rate_hz);
    // Said on the progress line from the moment it is found.
    let mut overload_note: Option<String> = None;

    // What a report is made of, borrowed from the loop's state (for the copies in flight
    // and the outcome at the end).
    macro_rules! measured {
        () => {
            Measured {
                scenario,
                team: &team,
                peers: &peers,
                mission: &mission,
                links: &links,
                time_to_first_setpoint_s: first_setpoint,
                command_started,
                overload: &overload,
                on_overload: options.on_overload,
            }
        };
    }

    while mission.phase() != &Phase::Done {
        tokio::select! {
            biased;
            () = &mut interrupt, if !interrupted => {
                interrupted = true;
                events.push(Event::Interrupt);
            }
            Some((link, received)) = receivers.queue.recv() => {
                let now_s = clock_s(Instant::now());
                take_frames(&mut peers, &by_system_id, &mut local_frames, link, received, now_s, &mut events);
            }
            planned = async { planning.as_mut().expect("polled only while planning").await }, if planning.is_some() => {
                planning = None;
                let now_s = clock_s(Instant::now());
                let result = match planned {
                    Ok(result) => result.map_err(|err| err.to_string()),
                    Err(err) => Err(format!("the planner stopped: {err}")),
                };
                match &result {
                    Ok((planned, requests)) => {
                        plan_requests = Arc::new(requests.clone());
                        if let Some(recorder) = recorder.as_mut()
                            && let Err(err) = recorder.log_scenario(planned)
                        {
                            tracing::warn!("Rerun recording: {err}");
                        }
                        if options.print_plan {
                            print!("{}", PlanSummary::of(&scenario.name, planned).to_table());
                        }
                        team = Some(planned.clone());
                    }
                    Err(err) => eprintln!("error: planning: {err}"),
                }
                if let Ok((TeamPlan { theta_star_s: Some(theta_star_s), vehicles, .. }, _)) = &result {
                    mission.set_coordination(*theta_star_s, vehicles.iter().map(|v| v.report).collect());
                }
                let flown =
                    result.map(|(planned, _)| planned.vehicles.into_iter().map(|v| v.coordinated).collect());
                actions.extend(mission.start(flown, now_s));
            }
            replanned = async { recoordinating.as_mut().expect("polled only while re-coordinating").await }, if recoordinating.is_some() => {
                recoordinating = None;
                let now_s = clock_s(Instant::now());
                let result = replanned.unwrap_or_else(|err| Err(format!("the re-coordination stopped: {err}")));
                actions.extend(mission.apply_recoordination(result, now_s));
                if let (Some(recorder), Some(record)) = (recorder.as_mut(), mission.recoordinations().last())
                    && let Err(err) = recorder.log_theta_star(record.switch_s, record.theta_star_after_s)
                {
                    tracing::warn!("Rerun recording: {err}");
                }
            }
            _ = child_check.tick() => {
                for (index, peer) in peers.iter_mut().enumerate() {
                    if let Some(status) = peer.process.as_mut().and_then(VehicleProcess::exit_status) {
                        peer.process = None;
                        events.push(Event::Exited { vehicle: index, status });
                    }
                }
            }
            _ = heartbeat.tick() => {
                let greeting = link::gcs_heartbeat();
                for peer in &peers {
                    send(&links, peer, &greeting).await;
                }
            }
            _ = timesync.tick() => {
                let sent_ns = (clock_s(Instant::now()) * 1e9) as i64;
                for peer in &peers {
                    send(&links, peer, &link::timesync_request(peer.id, sent_ns)).await;
                }
            }
            _ = snapshot.tick() => {
                if let Some(recorder) = recorder.as_mut()
                    && let Err(err) = recorder.send_held()
                {
                    tracing::warn!("Rerun recording: {err}");
                }
                snapshot_due = options.files.is_some();
            }
            _ = drops_check.tick(), if overload.is_watching() => {
                if let Some(total) = kernel_drops(&links) {
                    overload.kernel_drops(total, clock_s(Instant::now()));
                }
            }
            due = ticker.tick() => {
                let now_s = clock_s(Instant::now());
                overload.tick(clock_s(due), now_s);
                update_run_file(&options, &links, &peers, &mut run_file_addresses);
                for (index, peer) in peers.iter().enumerate() {
                    mission.set_setpoint_lead_s(index, peer.clock.uplink_delay_s().unwrap_or(0.0));
                }
                actions.extend(mission.update(now_s, &std::mem::take(&mut events)));
                // Watched while the team flies its plans: from the common start to the landing
                // (or an abort).
                if matches!(mission.phase(), Phase::Flying { .. }) {
                    if !overload.is_watching() {
                        overload.start(now_s);
                        if let Some(total) = kernel_drops(&links) {
                            overload.kernel_drops(total, now_s);
                        }
                    }
                } else if overload.is_watching() {
                    overload.stop();
                }
                if let Some(found) = overload.check(now_s, |vehicle| mission.failure(vehicle).is_none()) {
                    let text = describe_overload(&found, &peers, &mission, options.on_overload);
                    tracing::warn!("{text}");
                    overload_note = Some(text);
                    if options.on_overload == OnOverload::Abort {
                        events.push(Event::Overload { reason: found_reason(&found, &peers) });
                    }
                }
                log_progress(&mission, &mut peers, recorder.as_mut());
                if let (Some(recorder), Some(start_s)) = (recorder.as_mut(), mission.flight_start_s()) {
                    record_new_samples(recorder, &mut peers, &mission, start_s, MAX_RECORDED_PER_TICK);
                }
                if progress.due() {
                    show_progress(&progress, &mission, now_s, &peers, overload_note.as_deref());
                }
            }
        }
        // A copy of the report: once the one before it is written (if that was slow, this
        // one starts as soon as it is done rather than a period later), from the samples
        // that one gives back plus those heard since.
        if snapshot_writing.as_ref().is_some_and(tokio::task::JoinHandle::is_finished)
            && let Some(written) = snapshot_writing.take()
        {
            // Finished, so this does not wait; a writer that panicked gave nothing back.
            match written.await {
                Ok((back, took)) => {
                    mirror = back;
                    next_snapshot = Instant::now() + took * SNAPSHOT_COST_SPACING;
                }
                Err(err) => tracing::warn!("writing the report: {err}"),
            }
        }
        if snapshot_due
            && let Some(files) = &options.files
            && snapshot_writing.is_none()
            && Instant::now() >= next_snapshot
        {
            snapshot_due = false;
            mirror.catch_up(&peers, mission.flight_start_s());
            let measured = measured!();
            let mut outcome = measured.outcome_without_samples(clock_s(Instant::now()));
            let (path, name, speed) = (files.report.clone(), scenario.name.clone(), options.speed);
            let arrival_radius_m = scenario.arrival_radius_m;
            let wall_time_s = command_started.elapsed().as_secs_f64();
            let mut lent = std::mem::take(&mut mirror);
            snapshot_writing = Some(tokio::task::spawn_blocking(move || {
                let started = std::time::Instant::now();
                lent.lend_to(&mut outcome.log);
                let report = flight_report(&outcome, &name, arrival_radius_m, speed, wall_time_s);
                lent.take_back(&mut outcome.log);
                if let Err(err) = report.write(&path) {
                    tracing::warn!("writing the report {}: {err}", path.display());
                }
                (lent, started.elapsed())
            }));
        }
        // What the executor asked for, in its order.
        for action in std::mem::take(&mut actions) {
            match action {
                Action::PlanFrom { positions_m } => {
                    // Planning a large team takes seconds: off the event loop, which keeps
                    // hearing the vehicles meanwhile.
                    let scenario = scenario.clone();
                    let limits: Vec<VehicleLimits> = (0..peers.len())
                        .map(|i| VehicleLimits::from_reported(&mission.reported_limits(i)))
                        .collect();
                    planning = Some(tokio::task::spawn_blocking(move || {
                        plan_from(&scenario, &positions_m, &limits)
                    }));
                }
                Action::ParamRead { vehicle, name } => {
                    let peer = &peers[vehicle];
                    send(&links, peer, &link::param_request_read(peer.id, &name)).await;
                }
                Action::ParamSet { vehicle, name, value, integer } => {
                    let peer = &peers[vehicle];
                    send(&links, peer, &link::param_set(peer.id, &name, value, integer)).await;
                }
                Action::RequestOrigin { vehicle } => {
                    let peer = &peers[vehicle];
                    send(&links, peer, &link::request_origin(peer.id)).await;
                }
                Action::QuietUnreadStreams { vehicle } => {
                    let peer = &peers[vehicle];
                    for message_id in link::UNREAD_STREAMS {
                        send(&links, peer, &link::stop_stream(peer.id, message_id)).await;
                    }
                }
                Action::Command { vehicle, command, params, confirmation } => {
                    if command == CMD_ARM_DISARM {
                        update_run_file(&options, &links, &peers, &mut run_file_addresses);
                    }
                    let peer = &peers[vehicle];
                    send(&links, peer, &link::command(peer.id, command, confirmation, params)).await;
                }
                Action::Setpoint { vehicle, mut setpoint } => {
                    // Into the vehicle's own frame; the executor streams only to vehicles
                    // whose frames are known.
                    let Some(frame) = local_frames.frame(vehicle) else { continue };
                    setpoint.position_m = frame.to_local(&setpoint.position_m);
                    if first_setpoint.is_none() && matches!(mission.phase(), Phase::Flying { .. }) {
                        first_setpoint = Some(command_started.elapsed().as_secs_f64());
                        for peer in &peers {
                            tracing::info!(vehicle = peer.id, "clock: {}", peer.clock);
                        }
                    }
                    let now_s = clock_s(Instant::now());
                    let peer = &mut peers[vehicle];
                    let time_boot_ms = (now_s * 1000.0) as u32;
                    send(&links, peer, &link::setpoint(peer.id, time_boot_ms, &setpoint)).await;
                    peer.link_log.setpoints_sent_s.push(now_s);
                    overload.setpoint_sent(vehicle, now_s);
                    if peer.awaiting_effect.len() >= MAX_AWAITING_EFFECT {
                        peer.awaiting_effect.pop_front();
                    }
                    peer.awaiting_effect.push_back(now_s);
                }
                Action::Recoordinate(request) => {
                    // The CU and every TP: about a millisecond for two vehicles, tens for a
                    // hundred; off the event loop, which keeps streaming the old plans.
                    let function = options.mission.recoordination.map(|c| c.function);
                    let requests = plan_requests.clone();
                    recoordinating = Some(tokio::task::spawn_blocking(move || {
                        let function = function.ok_or("re-coordination is off")?;
                        recoordinate_team(function, &request, &requests)
                    }));
                }
                Action::Say(text) => {
                    tracing::info!("{text}");
                    let flying_s = mission.mission_time_s(clock_s(Instant::now())).filter(|t| *t >= 0.0);
                    if let (Some(recorder), Some(t_s)) = (recorder.as_mut(), flying_s)
                        && let Err(err) = recorder.log_event(t_s, &text)
                    {
                        tracing::warn!("Rerun recording: {err}");
                    }
                }
            }
        }
    }

    progress.finish();
    if let (Some(recorder), Some(start_s)) = (recorder.as_mut(), mission.flight_start_s()) {
        record_new_samples(recorder, &mut peers, &mission, start_s, usize::MAX);
    }
    warn_of_refused_frames(&links, &peers);
    drop(receivers);
    // A late copy must not replace the final report, which the caller writes.
    if let Some(writing) = snapshot_writing.take() {
        let _ = writing.await;
    }
    let ending = mission.ending().unwrap_or(Ending::Aborted { reason: "unknown".into(), failed: Vec::new() });
    let cpus = super::vehicles::stop_all(peers.iter_mut().map(|peer| peer.process.take()).collect()).await;
    for (peer, cpu) in peers.iter_mut().zip(cpus) {
        if cpu.is_some() {
            peer.link_log.process_cpu = cpu;
        }
    }
    if let Some(recorder) = recorder.take() {
        // Flushing blocks (file footer, then any viewer): off the async threads.
        match tokio::task::spawn_blocking(move || recorder.finish()).await {
            Ok(Ok(())) => {}
            Ok(Err(err)) => tracing::warn!("Rerun recording: {err}"),
            Err(err) => tracing::warn!("Rerun recording: {err}"),
        }
    }
    let measured = measured!();
    Ok(measured.outcome(Some(ending), clock_s(Instant::now())))
}

/// The report of a flight (or of the flight so far, for a snapshot).
pub fn flight_report(
    outcome: &FlyOutcome,
    scenario_name: &str,
    arrival_radius_m: f64,
    speed: f64,
    wall_time_s: f64,
) -> FlightReport {
    FlightReport::of(
        &outcome.log,
        outcome.ending.as_ref(),
        arrival_radius_m,
        speed,
        outcome.time_to_first_setpoint_s,
        wall_time_s,
    )
    .at(outcome.phase, outcome.mission_time_s)
    .with_links(&outcome.links, outcome.flying_until_s, outcome.ground_cpu, outcome.ground_socket_drops)
    .with_recoordinations(outcome.recoordinations.clone())
    .with_holds_and_losses(outcome.holds.clone(), outcome.losses.clone())
    .with_overload(outcome.overload.clone())
    .with_plan(outcome.team.as_ref().map(|team| PlanSummary::of(scenario_name, team)))
}

/// What the flight loop holds that a [`FlyOutcome`] is made of.
struct Measured<'a> {
    scenario: &'a Scenario,
    team: &'a Option<TeamPlan>,
    peers: &'a [Peer],
    mission: &'a Mission,
    links: &'a [Arc<MavLink>],
    time_to_first_setpoint_s: Option<f64>,
    command_started: Instant,
    overload: &'a OverloadMonitor,
    on_overload: OnOverload,
}

impl Measured<'_> {
    /// Everything measured up to ground time `now_s`: at the end with the ending, during
    /// the flight (`ending` `None`) for the report's snapshots.
    fn outcome(&self, ending: Option<Ending>, now_s: f64) -> FlyOutcome {
        self.outcome_of(ending, now_s, true)
    }

    /// The flight so far with every vehicle's samples left out: a [`SampleMirror`] holds
    /// them for the report's copies.
    fn outcome_without_samples(&self, now_s: f64) -> FlyOutcome {
        self.outcome_of(None, now_s, false)
    }

    fn outcome_of(&self, ending: Option<Ending>, now_s: f64, with_samples: bool) -> FlyOutcome {
        let (mission, peers) = (self.mission, self.peers);
        // Without a start there is no mission time: no samples are kept.
        let start_s = mission.flight_start_s().unwrap_or(f64::NAN);
        let ground_socket_drops = kernel_drops(self.links);
        let ground_cpu = super::vehicles::own_cpu(self.command_started.elapsed().as_secs_f64());
        let log =
            flight_log(self.scenario, self.team, peers, mission, ending.as_ref(), start_s, with_samples);
        let shift_s = if start_s.is_finite() { start_s } else { 0.0 };
        let links = peers.iter().map(|peer| link_log_on_mission_clock(&peer.link_log, shift_s)).collect();
        let flying_until_s = mission.landing_start_s().map_or(f64::INFINITY, |landing_s| landing_s - start_s);
        let overload = self.overload.overload().map(|found| OverloadSummary {
            measure: found.measure.label(),
            value: found.value,
            threshold: found.threshold,
            unit: found.measure.unit(),
            for_s: found.for_s,
            at_s: found.at_s - shift_s,
            vehicle_id: found.vehicle.map(|vehicle| peers[vehicle].id),
            action: self.on_overload.label(),
            description: found_reason(found, peers),
        });
        FlyOutcome {
            overload,
            log,
            ending,
            phase: mission.phase().label(),
            mission_time_s: mission.mission_time_s(now_s),
            team: self.team.clone(),
            time_to_first_setpoint_s: self.time_to_first_setpoint_s,
            links,
            flying_until_s,
            ground_cpu,
            ground_socket_drops,
            recoordinations: mission.recoordinations().to_vec(),
            holds: mission
                .holds()
                .iter()
                .map(|hold| HoldSummary {
                    vehicle_id: peers[hold.vehicle].id,
                    at_s: hold.at_s,
                    end_s: hold.end_s,
                    position_m: hold.position_m.into(),
                })
                .collect(),
            losses: mission
                .losses()
                .iter()
                .map(|loss| LossSummary {
                    vehicle_id: peers[loss.vehicle].id,
                    at_s: loss.at_s,
                    reason: loss.reason.clone(),
                })
                .collect(),
        }
    }
}

/// Every vehicle's samples on the mission clock, as far as the report's copies have taken
/// them: each copy converts only the samples new since the last, lends them all to its
/// writer (off the event loop) and gets them back, so the loop never copies a whole
/// flight. A sample keeps the clock offset known when it was taken in; the final report
/// maps every sample with the last one.
#[derive(Debug, Default)]
struct SampleMirror {
    samples: Vec<Vec<TrackSample>>,
    /// How many of each peer's raw samples are in.
    taken: Vec<usize>,
}

impl SampleMirror {
    /// Takes in the samples heard since the last call (none before the mission clock
    /// starts, or before a vehicle's clock offset is known).
    fn catch_up(&mut self, peers: &[Peer], start_s: Option<f64>) {
        self.samples.resize_with(peers.len(), Vec::new);
        self.taken.resize(peers.len(), 0);
        let Some(start_s) = start_s else { return };
        for (index, peer) in peers.iter().enumerate() {
            let Some(offset_s) = peer.clock.offset_s() else { continue };
            let new = peer.raw[self.taken[index]..].iter().map(|raw| raw.on_mission_clock(offset_s, start_s));
            self.samples[index].extend(new.filter(|s| s.mission_time_s.is_finite()));
            self.taken[index] = peer.raw.len();
        }
    }

    /// Moves the samples into the log's vehicles (in peer order), for
    /// [`SampleMirror::take_back`].
    fn lend_to(&mut self, log: &mut FlightLog) {
        for (vehicle, samples) in log.vehicles.iter_mut().zip(&mut self.samples) {
            vehicle.samples = std::mem::take(samples);
        }
    }

    fn take_back(&mut self, log: &mut FlightLog) {
        for (vehicle, samples) in log.vehicles.iter_mut().zip(&mut self.samples) {
            *samples = std::mem::take(&mut vehicle.samples);
        }
    }
}

/// Writes the run file if it is missing or the ground has learned an address since.
/// Failing to write it is said, not fatal: the flight itself does not need it.
fn update_run_file(
    options: &FlyOptions,
    links: &[Arc<MavLink>],
    peers: &[Peer],
    written: &mut Option<usize>,
) {
    let Some(files) = &options.files else { return };
    let known = peers.iter().filter(|peer| peer.address.is_some()).count();
    if *written == Some(known) {
        return;
    }
    *written = Some(known);
    if let Err(err) = run_file(options, files, links, peers).write(&files.run) {
        tracing::warn!("{err}");
    }
}

/// What the run file says now.
fn run_file(options: &FlyOptions, files: &RunFiles, links: &[Arc<MavLink>], peers: &[Peer]) -> RunFile {
    let pushes_to = match &options.source {
        VehicleSource::Spawn { gcs_target, .. } => {
            Some(gcs_target.clone().unwrap_or_else(|| format!("{}:{GCS_TARGET_PORT}", Ipv4Addr::LOCALHOST)))
        }
        VehicleSource::Attach { .. } => None,
    };
    let vehicles = peers
        .iter()
        .map(|peer| {
            let process = peer.process.as_ref().and_then(VehicleProcess::id);
            // Its GCS socket is the one of its process's that is not its API link.
            let gcs = match (process, peer.address) {
                (Some(process), Some(api)) => udp_sockets_of_process(process.pid)
                    .and_then(|sockets| sockets.into_iter().find(|s| s.port() != api.port())),
                _ => None,
            };
            RunVehicle {
                system_id: peer.id,
                instance: peer.process.as_ref().map(VehicleProcess::instance),
                process,
                api_link: ApiLink { vehicle: peer.address, ground: links[peer.link].local_addr() },
                gcs_link: GcsLink { vehicle: gcs, pushes_to: pushes_to.clone() },
            }
        })
        .collect();
    RunFile {
        format: RUN_FILE_FORMAT,
        scenario: options.scenario.name.clone(),
        scenario_file: files.scenario_file.clone(),
        ground: process_id(std::process::id()),
        report: files.report.clone(),
        recording: options.rrd.clone(),
        signing: SigningState {
            enabled: options.signing.is_some(),
            key_file: options.signing.as_ref().map(|signing| signing.path.clone()),
        },
        vehicles,
    }
}

/// Datagrams the kernel dropped at the ground's sockets so far, where the system tells.
fn kernel_drops(links: &[Arc<MavLink>]) -> Option<u64> {
    links.iter().map(|link| link.kernel_drops()).sum()
}

/// The overload as the mission's reason names it: the measure, with the vehicle whose
/// setpoints fell behind.
fn found_reason(found: &Overload, peers: &[Peer]) -> String {
    match found.vehicle.and_then(|vehicle| peers.get(vehicle)) {
        Some(peer) => format!("{} (vehicle {})", found.describe(), peer.id),
        None => found.describe(),
    }
}

/// The overload for people, with the mission time and what the ground does about it.
fn describe_overload(found: &Overload, peers: &[Peer], mission: &Mission, on_overload: OnOverload) -> String {
    let at = mission.mission_time_s(found.at_s).map_or(String::new(), |t_s| format!(" at t = {t_s:.2} s"));
    let doing = match on_overload {
        OnOverload::Abort => "holding and landing everyone (--on-overload abort)",
        OnOverload::Warn => "flying on (--on-overload warn)",
    };
    format!("OVERLOAD{at}: {}: {doing}", found_reason(found, peers))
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
            let settings = SpawnSettings {
                binary,
                speed: options.speed,
                api_target: link.local_addr(),
                free_ports: *free_ports,
                gcs_target: gcs_target.as_deref(),
                signing: options.signing.as_ref(),
                params_prefix: &options.rrd.with_extension(""),
                origin: options.scenario.origin.map(|o| o.geodetic()),
            };
            links.push(link);
            for (instance, vehicle) in vehicles.iter().enumerate() {
                let process = VehicleProcess::spawn(instance, vehicle, &settings)
                    .map_err(|source| FlyError::Spawn { id: vehicle.id, binary: binary.clone(), source })?;
                peers.push(peer(vehicle.id, 0, None, Some(process)));
            }
        }
        VehicleSource::Attach { listen, vehicles: addresses } => {
            if listen.len() != 1 && listen.len() != vehicles.len() {
                return Err(FlyError::AttachAddresses { given: listen.len(), needed: vehicles.len() });
            }
            for vehicle in vehicles {
                let disturbed = vehicle.wind_mps.is_some() || vehicle.gust_std_mps > 0.0;
                if disturbed {
                    tracing::warn!(
                        vehicle = vehicle.id,
                        "wind_mps and gust_std_mps are given to the vehicles the ground starts; \
                         this one runs already, as it was started (its params are set by PARAM_SET)"
                    );
                }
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
                send(&links, &peer, &link::gcs_heartbeat()).await;
                peers.push(peer);
            }
        }
    }
    Ok(Connected { links, peers })
}

fn peer(id: u8, link: usize, address: Option<SocketAddr>, process: Option<VehicleProcess>) -> Peer {
    Peer {
        id,
        link,
        address,
        process,
        raw: Vec::new(),
        attitude: None,
        clock: ClockSync::default(),
        recorded: 0,
        link_log: LinkLog { vehicle_id: id, ..LinkLog::default() },
        awaiting_effect: VecDeque::new(),
        progress_log: Vec::new(),
    }
}

/// The scenario planned from where the vehicles really are (each first waypoint replaced
/// by the vehicle's position) within the limits they reported, and each vehicle's problem
/// as planned (what it replans from in flight).
fn plan_from(scenario: &Scenario, positions_m: &[Vector3<f64>], limits: &[VehicleLimits]) -> Planned {
    let mut actual = scenario.clone();
    for (vehicle, position) in actual.vehicles.iter_mut().zip(positions_m) {
        vehicle.waypoints_m[0] = [position.x, position.y, position.z];
    }
    let team = plan_team_with_limits(&actual, limits)?;
    let requests = actual
        .vehicles
        .iter()
        .enumerate()
        .map(|(index, vehicle)| {
            plan_request(&actual, vehicle).map_err(|source| crate::planning::team::TeamPlanError::Plan {
                index,
                vehicle_id: vehicle.id,
                source,
            })
        })
        .collect::<Result<_, _>>()?;
    Ok((team, requests))
}

/// The world frame's origin: the scenario's, else PX4 SITL's home, about which the vehicles
/// boot by default (those the ground starts, and PX4 SITL instances, which share one home and
/// differ by their spawn poses).
fn world_origin(options: &FlyOptions) -> GeoOrigin {
    options.scenario.origin.map(|o| o.geodetic()).unwrap_or_default()
}

/// Turns a datagram heard on link `link` into events and recorded samples, each frame for
/// the vehicle whose system id it carries, if that vehicle talks on this link. Positions are
/// mapped from the vehicle's local frame into the world; none is used before its frame is
/// known.
fn take_frames(
    peers: &mut [Peer],
    by_system_id: &[Option<usize>; 256],
    local_frames: &mut LocalFrames,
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
        if !link::from_autopilot(frame, peer.id) || peer.link != link {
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
        match link::read(frame) {
            Some(VehicleMessage::Ack { command, result }) => {
                events.push(Event::Ack { vehicle: index, command, result });
            }
            Some(VehicleMessage::Heartbeat { custom_mode, armed }) => {
                events.push(Event::Heartbeat { vehicle: index, custom_mode, armed });
            }
            Some(VehicleMessage::Position { vehicle_time_s, position_m, velocity_mps }) => {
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
                let Some(frame) = local_frames.frame(index) else { continue };
                let position_m = frame.to_world(&position_m);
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
                events.push(Event::Position {
                    vehicle: index,
                    position_m,
                    velocity_mps,
                    measured_at_s: computed_at_s,
                });
            }
            Some(VehicleMessage::TimesyncReply { sent_s, vehicle_s }) => {
                let trip = RoundTrip { sent_s, vehicle_s, received_s: now_s };
                if let Err(err) = peer.clock.add_round_trip(trip) {
                    tracing::debug!(vehicle = peer.id, "TIMESYNC reply ignored: {err}");
                }
            }
            Some(VehicleMessage::Attitude(attitude)) => peer.attitude = Some(attitude),
            Some(VehicleMessage::ParamValue { name, value, integer }) => {
                if let Some(name) = VehicleMessage::param_name(&name) {
                    events.push(Event::Param { vehicle: index, name: name.to_owned(), value, integer });
                }
            }
            Some(VehicleMessage::Origin(origin)) => {
                if local_frames.on_origin(index, origin) {
                    let offset_m = local_frames.frame(index).map(|f| f.offset_enu_m).unwrap_or_default();
                    tracing::info!(
                        vehicle = peer.id,
                        "local frame at ({:.3}, {:.3}, {:.3}) m ENU in the world",
                        offset_m.x,
                        offset_m.y,
                        offset_m.z
                    );
                    events.push(Event::LocalFrameKnown { vehicle: index });
                }
            }
            Some(VehicleMessage::LandedState { .. }) | None => {}
        }
    }
}

async fn send(links: &[Arc<MavLink>], peer: &Peer, message: &impl Outgoing) {
    send_to(&links[peer.link], peer.id, peer.address, message).await;
}

/// Keeps each CM's latest estimate, a few times a second, and records its ETA.
fn log_progress(mission: &Mission, peers: &mut [Peer], mut recorder: Option<&mut Recorder>) {
    for (index, peer) in peers.iter_mut().enumerate() {
        let Some(estimate) = mission.progress(index) else { continue };
        let due = peer
            .progress_log
            .last()
            .is_none_or(|last| estimate.mission_time_s >= last.mission_time_s + PROGRESS_LOG_PERIOD_S);
        if !due {
            continue;
        }
        peer.progress_log.push(estimate);
        if let Some(recorder) = recorder.as_deref_mut()
            && let Err(err) = recorder.log_progress(peer.id, &estimate)
        {
            tracing::warn!("Rerun recording: {err}");
        }
    }
}

/// Shows the mission time and each vehicle's tracking error now on the progress line.
fn show_progress(progress: &Progress, mission: &Mission, now_s: f64, peers: &[Peer], note: Option<&str>) {
    let Some(t) = mission.mission_time_s(now_s).filter(|t| *t >= 0.0) else { return };
    let end_s = (0..peers.len())
        .filter_map(|index| mission.plan(index))
        .map(Trajectory::total_time_s)
        .fold(0.0, f64::max);
    let mut vehicles = Vec::with_capacity(peers.len());
    for (index, peer) in peers.iter().enumerate() {
        if let (Some(plan), Some(raw), Some(offset_s)) =
            (mission.plan(index), peer.raw.last(), peer.clock.offset_s())
        {
            let sample = raw.on_mission_clock(offset_s, now_s - t);
            let error_m = (sample.position_m - plan.eval(sample.mission_time_s.max(0.0)).position_m).norm();
            let lag_s = peer.progress_log.last().map(|estimate| estimate.lag_s);
            vehicles.push(VehicleProgress { id: peer.id, error_m, lag_s });
        }
    }
    progress.show(t, end_s, &vehicles, note);
}

/// Sends up to `budget` of the samples recorded since the last call to the Rerun
/// recording, on the mission clock as the vehicles' clock offsets are known now; the rest
/// on later calls.
fn record_new_samples(
    recorder: &mut Recorder,
    peers: &mut [Peer],
    mission: &Mission,
    start_s: f64,
    mut budget: usize,
) {
    for (index, peer) in peers.iter_mut().enumerate() {
        if budget == 0 {
            break;
        }
        let (Some(plan), Some(offset_s)) = (mission.plan(index), peer.clock.offset_s()) else { continue };
        let end = peer.raw.len().min(peer.recorded.saturating_add(budget));
        for raw in &peer.raw[peer.recorded..end] {
            let sample = raw.on_mission_clock(offset_s, start_s);
            if let Err(err) =
                recorder.log_sample(peer.id, &sample, &plan.eval(sample.mission_time_s.max(0.0)))
            {
                tracing::warn!("Rerun recording: {err}");
                break;
            }
        }
        budget -= end - peer.recorded;
        peer.recorded = end;
    }
}

/// What the flight recorded: each planned vehicle's log with its samples on the mission
/// clock and its outcome.
fn flight_log(
    scenario: &Scenario,
    team: &Option<TeamPlan>,
    peers: &[Peer],
    mission: &Mission,
    ending: Option<&Ending>,
    start_s: f64,
    with_samples: bool,
) -> FlightLog {
    let Some(team) = team else {
        return FlightLog { scenario: scenario.name.clone(), theta_star_s: None, vehicles: Vec::new() };
    };
    let mut log = FlightLog::of_team(&scenario.name, team);
    // The plans as flown, re-coordinated or not, and the θ* they ended at.
    log.theta_star_s = mission.theta_star_s().or(log.theta_star_s);
    let measured_until_s = mission.landing_start_s().map_or(f64::INFINITY, |landing_s| landing_s - start_s);
    for ((index, vehicle), peer) in log.vehicles.iter_mut().enumerate().zip(peers) {
        let offset_s = peer.clock.offset_s().unwrap_or(0.0);
        if with_samples {
            vehicle.samples = peer
                .raw
                .iter()
                .map(|raw| raw.on_mission_clock(offset_s, start_s))
                .filter(|s| s.mission_time_s.is_finite())
                .collect();
        }
        vehicle.measured_until_s = measured_until_s;
        if let Some(plan) = mission.plan(index) {
            vehicle.plan = plan.clone();
        }
        vehicle.outcome = match (mission.failure(index), ending) {
            (Some(reason), _) if mission.lost_at_s(index).is_some() => {
                VehicleOutcome::Lost { reason: reason.to_owned() }
            }
            (Some(reason), _) => VehicleOutcome::Failed { reason: reason.to_owned() },
            (None, None) => VehicleOutcome::InProgress,
            (None, Some(Ending::Completed)) => vehicle.flown_to_the_end(scenario.arrival_radius_m),
            (None, Some(Ending::Aborted { reason, .. })) => {
                VehicleOutcome::Aborted { reason: reason.clone() }
            }
        };
        vehicle.landed = mission.landed(index);
        vehicle.progress = peer.progress_log.clone();
    }
    log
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
}
