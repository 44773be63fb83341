//! `ground`: plans, coordinates and (later) flies rendezvous scenarios.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use rendezvous_ground::fly::{API_TARGET_BASE_PORT, FlyOptions, VehicleSource, fly};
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
    /// With --attach: where to listen for vehicle i's telemetry, once per vehicle in
    /// scenario order (default 0.0.0.0:14540+i, where PX4's API link pushes).
    #[arg(long = "listen", requires = "attach")]
    listen: Vec<SocketAddr>,
    /// With --attach: vehicle i's own API address, once per vehicle, to greet it (for
    /// vehicles on other hosts that push elsewhere).
    #[arg(long = "vehicle-addr", requires = "attach")]
    vehicle_addrs: Vec<SocketAddr>,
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
}

/// Exit status for input the user has to fix (a bad scenario, an infeasible plan), as for
/// a bad command line.
const EXIT_BAD_INPUT: u8 = 2;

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
    }
}

fn fly_command(args: FlyArgs) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let scenario = load(args.scenario.as_deref())?;
    if !(args.speed.is_finite() && args.speed > 0.0) {
        anyhow::bail!("--speed {} must be a positive number", args.speed);
    }
    let source = if args.attach {
        let listen = if args.listen.is_empty() {
            (0..scenario.vehicles.len())
                .map(|i| -> anyhow::Result<SocketAddr> {
                    let port = u16::try_from(usize::from(API_TARGET_BASE_PORT) + i)
                        .context("too many vehicles for PX4's port layout: pass --listen")?;
                    Ok(SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), port))
                })
                .collect::<anyhow::Result<Vec<_>>>()?
        } else {
            args.listen.clone()
        };
        let mut vehicles: Vec<Option<SocketAddr>> = args.vehicle_addrs.iter().copied().map(Some).collect();
        vehicles.resize(scenario.vehicles.len(), None);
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
    );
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
