//! `ground`: plans, coordinates and (later) flies rendezvous scenarios.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use rendezvous_ground::fly::{
    API_BIND_BASE_PORT, API_TARGET_BASE_PORT, FlyOptions, SigningKeyFile, VehicleSource, fly,
    parse_vehicle_hosts,
};
use rendezvous_ground::mission::{Ending, MissionConfig};
use rendezvous_ground::plots::planned_log;
use rendezvous_ground::report::{FlightReport, PlanSummary};
use rendezvous_ground::scenario::{Scenario, ScenarioError};
use rendezvous_ground::team::{TeamPlanError, plan_team};
use rendezvous_ground::viz::{LiveViewer, ViewerSpawn};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "ground",
    version,
    about = "Plan and coordinate minimum-snap trajectories for a team of quadrotors"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan every vehicle, coordinate their arrival and print the plan.
    Plan {
        /// Scenario file (JSON); the paper's two-vehicle scenario when left out.
        scenario: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Write the planned paths, positions and velocities as PNG figures here.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// Fly a scenario: start the vehicles (or attach to running ones), plan, coordinate,
    /// stream the setpoints, land, and report.
    Fly(FlyArgs),
    /// Land vehicles that are already running (after a ground that flew them died): NAV_LAND
    /// to each until it accepts, then wait until each is disarmed or on the ground.
    Land(LandArgs),
    /// Write a generated scenario (seeded, deterministic).
    Generate {
        #[command(subcommand)]
        kind: GenerateKind,
    },
}

#[derive(Debug, Subcommand)]
enum GenerateKind {
    /// N vehicles on a ring on the ground converging onto distinct targets on a smaller ring
    /// at the flight altitude, arriving together, paths never crossing.
    Ring(RingArgs),
}

#[derive(Debug, clap::Args)]
struct RingArgs {
    /// How many vehicles (1..=254, their system ids 1..=N).
    #[arg(long)]
    vehicles: usize,
    /// Seeds the jitter of the starts and the choice of waypoints.
    #[arg(long)]
    seed: u64,
    /// Radius of the ring of starts (default: the smallest that keeps them apart). [m]
    #[arg(long)]
    radius_m: Option<f64>,
    /// Altitude of the targets. [m]
    #[arg(long, default_value_t = rendezvous_ground::generate::RingSettings::DEFAULT_ALTITUDE_M)]
    altitude_m: f64,
    /// Give each vehicle its own start radius and climb profile (by default all fly the same
    /// profile, rotated, so the plans enter the arrival radius together).
    #[arg(long)]
    varied_paths: bool,
    /// Write the scenario here instead of to stdout.
    #[arg(long)]
    output: Option<PathBuf>,
}

/// Where running vehicles are, for `fly --attach` and `land --attach`.
#[derive(Debug, clap::Args)]
struct AttachAddresses {
    /// With --attach: where to listen for vehicle i's telemetry, once per vehicle in
    /// scenario order (default 0.0.0.0:14540+i, where PX4's API link pushes). `fly` also
    /// takes one address for all vehicles, told apart by system id.
    #[arg(long = "listen", requires = "attach")]
    listen: Vec<SocketAddr>,
    /// With --attach: vehicle i's own API address, once per vehicle, to greet it (for
    /// vehicles on other hosts that push elsewhere).
    #[arg(long = "vehicle-addr", requires = "attach", conflicts_with = "vehicle_hosts")]
    vehicle_addrs: Vec<SocketAddr>,
    /// With --attach: one host per vehicle in scenario order, each vehicle alone on its host
    /// with PX4's instance-0 ports: comma-separated IPv4 addresses and ranges
    /// (127.0.0.2-127.0.0.11, 10.0.0.5-9). Each is greeted at --vehicle-port; without
    /// --listen the ground listens on a free port per vehicle, where the greeting comes from.
    #[arg(long, requires = "attach")]
    vehicle_hosts: Option<String>,
    /// The API port of every --vehicle-hosts vehicle (PX4's instance 0).
    #[arg(long, default_value_t = API_BIND_BASE_PORT, requires = "vehicle_hosts")]
    vehicle_port: u16,
}

impl AttachAddresses {
    /// One listen address per vehicle (PX4's push ports by default) and each vehicle's own
    /// address where given.
    fn resolve(&self, vehicles: usize) -> anyhow::Result<(Vec<SocketAddr>, Vec<Option<SocketAddr>>)> {
        if let Some(text) = &self.vehicle_hosts {
            let hosts = parse_vehicle_hosts(text).with_context(|| format!("--vehicle-hosts {text}"))?;
            if hosts.len() != vehicles {
                anyhow::bail!("--vehicle-hosts {text} names {} hosts for {vehicles} vehicles", hosts.len());
            }
            let listen = if self.listen.is_empty() {
                vec![SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), 0); vehicles]
            } else {
                self.listen.clone()
            };
            let addresses =
                hosts.into_iter().map(|host| Some(SocketAddr::new(IpAddr::V4(host), self.vehicle_port)));
            return Ok((listen, addresses.collect()));
        }
        let listen = if self.listen.is_empty() {
            (0..vehicles)
                .map(|i| -> anyhow::Result<SocketAddr> {
                    let port = u16::try_from(usize::from(API_TARGET_BASE_PORT) + i)
                        .context("too many vehicles for PX4's port layout: pass --listen")?;
                    Ok(SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), port))
                })
                .collect::<anyhow::Result<Vec<_>>>()?
        } else {
            self.listen.clone()
        };
        let mut addresses: Vec<Option<SocketAddr>> = self.vehicle_addrs.iter().copied().map(Some).collect();
        addresses.resize(vehicles, None);
        Ok((listen, addresses))
    }
}

#[derive(Debug, clap::Args)]
struct LandArgs {
    /// Scenario file (JSON) naming the vehicles (their order and system ids); the paper's
    /// two-vehicle scenario when left out.
    scenario: Option<PathBuf>,
    /// Land vehicles that are already running (required: `land` starts none).
    #[arg(long, required = true)]
    attach: bool,
    #[command(flatten)]
    addresses: AttachAddresses,
    /// Give up (exit 1, naming the vehicles still up) after this long. [s]
    #[arg(long, default_value_t = 60.0)]
    timeout_s: f64,
    /// MAVLink 2 signing key of the vehicles: a file holding 64 hex digits (32 bytes).
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct FlyArgs {
    /// Scenario file (JSON); the paper's two-vehicle scenario when left out.
    scenario: Option<PathBuf>,
    /// The vehicle binary (default: `vehicle` beside this executable).
    #[arg(long)]
    vehicle_bin: Option<PathBuf>,
    /// Fly vehicles that are already running instead of starting them.
    #[arg(long)]
    attach: bool,
    #[command(flatten)]
    addresses: AttachAddresses,
    /// Bind the started vehicles to free loopback ports instead of PX4's (parallel runs).
    #[arg(long)]
    free_ports: bool,
    /// Passed to the started vehicles: where their GCS link pushes (default
    /// 127.0.0.1:14550, QGroundControl's), or `none`.
    #[arg(long)]
    gcs_target: Option<String>,
    /// Sim seconds per wall second, for the vehicles and the mission clock.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Hold at the targets and stop, without landing.
    #[arg(long)]
    no_land: bool,
    /// How long to hold at the targets before landing. [s]
    #[arg(long, default_value_t = 2.0)]
    hold_s: f64,
    /// The JSON report (default: beside the recording, `.json`).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the paper's figures (paths, positions, velocities, planned against flown) as
    /// PNG files here.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// The Rerun recording (default: runs/<scenario>-<time>.rrd).
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Also start a Rerun viewer and stream to it (needs `rerun` on PATH and a display).
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Also stream to a running Rerun viewer at this URL (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long)]
    connect: Option<String>,
    /// MAVLink 2 signing key: a file holding 64 hex digits (32 bytes). Every frame is signed,
    /// unsigned or wrongly signed ones are refused; the vehicles started get the same file.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
}

/// Exit status for input the user has to fix (a bad scenario, an infeasible plan), as for
/// a bad command line.
const EXIT_BAD_INPUT: u8 = 2;

/// How long `ground fly` waits for every vehicle's HEARTBEAT and position, plus a little for
/// each vehicle (wall). [s]
const CONNECT_TIMEOUT_WALL_S: f64 = 15.0;
const CONNECT_TIMEOUT_PER_VEHICLE_WALL_S: f64 = 0.1;

/// Exit status of a flight that did not complete (a vehicle failed, Ctrl-C).
const EXIT_FLIGHT_FAILED: u8 = 1;

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            let bad_input =
                err.chain().any(|cause| cause.is::<ScenarioError>() || cause.is::<TeamPlanError>());
            ExitCode::from(if bad_input { EXIT_BAD_INPUT } else { 1 })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Plan { scenario, json, plots } => {
            let scenario = load(scenario.as_deref())?;
            let team =
                plan_team(&scenario).with_context(|| format!("planning scenario {}", scenario.name))?;
            let summary = PlanSummary::of(&scenario.name, &team);
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print!("{}", summary.to_table());
            }
            if let Some(dir) = &plots {
                write_figures(&planned_log(&team, &scenario), dir)?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Fly(args) => fly_command(args),
        Command::Land(args) => land_command(&args),
        Command::Generate { kind: GenerateKind::Ring(args) } => generate_ring(&args),
    }
}

fn fly_command(args: FlyArgs) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let scenario = load(args.scenario.as_deref())?;
    if !(args.speed.is_finite() && args.speed > 0.0) {
        anyhow::bail!("--speed {} must be a positive number", args.speed);
    }
    let signing =
        args.signing_key.as_deref().map(SigningKeyFile::read).transpose().context("--signing-key")?;
    let source = if args.attach {
        let (listen, vehicles) = args.addresses.resolve(scenario.vehicles.len())?;
        VehicleSource::Attach { listen, vehicles }
    } else {
        let binary = match &args.vehicle_bin {
            Some(path) => path.clone(),
            None => std::env::current_exe()
                .context("locating this executable")?
                .with_file_name(format!("vehicle{}", std::env::consts::EXE_SUFFIX)),
        };
        VehicleSource::Spawn { binary, free_ports: args.free_ports, gcs_target: args.gcs_target.clone() }
    };
    let mission = MissionConfig {
        setpoint_rate_hz: scenario.setpoint_rate_hz,
        hold_after_s: args.hold_s,
        land: !args.no_land,
        // Processes start and bind in wall time, so the wait for them is wall time too, a
        // little longer for each vehicle.
        connect_timeout_s: (CONNECT_TIMEOUT_WALL_S
            + CONNECT_TIMEOUT_PER_VEHICLE_WALL_S * scenario.vehicles.len() as f64)
            * args.speed,
        ..MissionConfig::default()
    };
    // A UTC stamp that sorts and is a valid file name everywhere: 2026-12-13T06-28-00Z.
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string().replace(':', "-");
    let rrd =
        args.rrd.clone().unwrap_or_else(|| Path::new("runs").join(format!("{}-{stamp}.rrd", scenario.name)));
    let report_path = args.report.clone().unwrap_or_else(|| rrd.with_extension("json"));
    let viewer = match (&args.connect, args.spawn) {
        (Some(url), _) => Some(LiveViewer::Connect(url.clone())),
        (None, true) => Some(LiveViewer::Spawn(ViewerSpawn::from_env())),
        (None, false) => None,
    };
    let arrival_radius_m = scenario.arrival_radius_m;
    let options = FlyOptions {
        scenario,
        source,
        speed: args.speed,
        mission,
        print_plan: true,
        rrd: rrd.clone(),
        viewer,
        signing,
    };

    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let outcome = runtime.block_on(fly(options, interrupt()))?;

    let report = FlightReport::of(
        &outcome.log,
        &outcome.ending,
        arrival_radius_m,
        args.speed,
        outcome.time_to_first_setpoint_s,
        started.elapsed().as_secs_f64(),
    )
    .with_links(&outcome.links, outcome.flying_until_s, outcome.ground_cpu, outcome.ground_socket_drops);
    print!("{}", report.to_table());
    write_json(&report_path, &report)?;
    println!("report: {}", report_path.display());
    println!("recording: {}", rrd.display());
    if let Some(dir) = &args.plots {
        write_figures(&outcome.log, dir)?;
    }
    Ok(match outcome.ending {
        Ending::Completed => ExitCode::SUCCESS,
        Ending::Aborted { .. } => ExitCode::from(EXIT_FLIGHT_FAILED),
    })
}

/// `ground generate ring`: the scenario on stdout or in `--output`; bad settings exit with 2.
fn generate_ring(args: &RingArgs) -> anyhow::Result<ExitCode> {
    use rendezvous_ground::generate::{RingSettings, ring_json};
    let settings = RingSettings {
        vehicles: args.vehicles,
        seed: args.seed,
        radius_m: args.radius_m,
        altitude_m: args.altitude_m,
        varied_paths: args.varied_paths,
    };
    let text = match ring_json(&settings) {
        Ok(text) => text,
        Err(err) => {
            eprintln!("error: generate ring: {err}");
            return Ok(ExitCode::from(EXIT_BAD_INPUT));
        }
    };
    match &args.output {
        Some(path) => {
            if let Some(dir) = path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `ground land --attach`: every vehicle down, or exit 1 naming those still up.
fn land_command(args: &LandArgs) -> anyhow::Result<ExitCode> {
    use rendezvous_ground::land::{Down, LandConfig, LandTarget, land_with_signing};
    let scenario = load(args.scenario.as_deref())?;
    let signing_key =
        args.signing_key.as_deref().map(SigningKeyFile::read).transpose().context("--signing-key")?;
    let signing = rendezvous_common::signing::SharedSigning::new(signing_key.map(|file| file.key));
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        anyhow::bail!("--timeout-s {} must be a positive number of seconds", args.timeout_s);
    }
    let (listen, addresses) = args.addresses.resolve(scenario.vehicles.len())?;
    if listen.len() != scenario.vehicles.len() {
        anyhow::bail!(
            "--attach needs one listen address per vehicle: {} given for {} vehicles",
            listen.len(),
            scenario.vehicles.len()
        );
    }
    let targets: Vec<LandTarget> = scenario
        .vehicles
        .iter()
        .zip(listen.iter().zip(&addresses))
        .map(|(vehicle, (&listen, &address))| LandTarget { system_id: vehicle.id, listen, vehicle: address })
        .collect();
    let config = LandConfig { timeout_s: args.timeout_s, ..LandConfig::default() };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let down = runtime.block_on(land_with_signing(&targets, config, signing))?;
    for (target, down) in targets.iter().zip(down) {
        let how = match down {
            Down::AlreadyDisarmed => "already disarmed",
            Down::Landed => "landed",
        };
        println!("vehicle {}: {how}", target.system_id);
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the figures and names them on stdout.
fn write_figures(log: &rendezvous_ground::flight_log::FlightLog, dir: &Path) -> anyhow::Result<()> {
    let written = rendezvous_ground::plots::write_figures(log, dir)?;
    eprintln!("figures: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Ctrl-C (SIGINT) or SIGTERM: the flight holds and lands before the ground exits.
async fn interrupt() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut terminate) => {
                tokio::select! {
                    _ = ctrl_c => {}
                    _ = terminate.recv() => {}
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

fn load(path: Option<&std::path::Path>) -> Result<Scenario, ScenarioError> {
    match path {
        Some(path) => Scenario::from_file(path),
        None => Ok(Scenario::paper()),
    }
}
