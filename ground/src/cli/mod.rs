//! The `ground` binary's command line (not part of the library): flags, checked by their
//! value parsers, become ready objects; [`commands`] runs them.

pub mod commands;

use clap::{Parser, Subcommand};
use rendezvous_common::px4::API_BIND_BASE_PORT;
use rendezvous_ground::scenario::generate::RingSettings;
use rendezvous_ground::shell::vehicles::parse_vehicle_hosts;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "ground",
    version,
    about = "Plan and coordinate minimum-snap trajectories for a team of quadrotors, and fly them"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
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
    /// Land the vehicles of a run file, then end the vehicle processes its ground started.
    Stop(StopArgs),
    /// Write a generated scenario (seeded, deterministic).
    Generate {
        #[command(subcommand)]
        kind: GenerateKind,
    },
}

#[derive(Debug, Subcommand)]
pub enum GenerateKind {
    /// N vehicles on a ring on the ground converging onto distinct targets on a smaller ring
    /// at the flight altitude, arriving together, paths never crossing.
    Ring(RingArgs),
}

#[derive(Debug, clap::Args)]
pub struct RingArgs {
    /// How many vehicles (1..=250, their system ids 1..=N: PX4's MAV_SYS_ID range).
    #[arg(long)]
    pub vehicles: usize,
    /// Seeds the jitter of the starts and the choice of waypoints.
    #[arg(long)]
    pub seed: u64,
    /// Radius of the ring of starts (default: the smallest that keeps them apart). [m]
    #[arg(long)]
    pub radius_m: Option<f64>,
    /// Altitude of the targets. [m]
    #[arg(long, default_value_t = RingSettings::DEFAULT_ALTITUDE_M)]
    pub altitude_m: f64,
    /// Give each vehicle its own start radius and climb profile (by default all fly the same
    /// profile, rotated, so the plans enter the arrival radius together).
    #[arg(long)]
    pub varied_paths: bool,
    /// Write the scenario here instead of to stdout.
    #[arg(long)]
    pub output: Option<PathBuf>,
}

impl RingArgs {
    pub fn settings(&self) -> RingSettings {
        RingSettings {
            vehicles: self.vehicles,
            seed: self.seed,
            radius_m: self.radius_m,
            altitude_m: self.altitude_m,
            varied_paths: self.varied_paths,
        }
    }
}

/// Where running vehicles are, for `fly --attach` and `land --attach`.
#[derive(Debug, clap::Args)]
pub struct AttachAddresses {
    /// With --attach: where to listen for vehicle i's telemetry, once per vehicle in
    /// scenario order (default 0.0.0.0:14540+i, where PX4's API link pushes). `fly` also
    /// takes one address for all vehicles, told apart by system id.
    #[arg(long = "listen", requires = "attach")]
    pub listen: Vec<SocketAddr>,
    /// With --attach: vehicle i's own API address, once per vehicle, to greet it (for
    /// vehicles on other hosts that push elsewhere).
    #[arg(long = "vehicle-addr", requires = "attach", conflicts_with = "vehicle_hosts")]
    pub vehicle_addrs: Vec<SocketAddr>,
    /// With --attach: one host per vehicle in scenario order, each vehicle alone on its host
    /// with PX4's instance-0 ports: comma-separated IPv4 addresses and ranges
    /// (127.0.0.2-127.0.0.11, 10.0.0.5-9). Each is greeted at --vehicle-port; without
    /// --listen the ground listens on a free port per vehicle, where the greeting comes from.
    #[arg(long, requires = "attach", value_parser = hosts)]
    pub vehicle_hosts: Option<Hosts>,
    /// The API port of every --vehicle-hosts vehicle (PX4's instance 0).
    #[arg(long, default_value_t = API_BIND_BASE_PORT, requires = "vehicle_hosts")]
    pub vehicle_port: u16,
}

/// `--vehicle-hosts`, read: the text as given and the hosts it names.
#[derive(Debug, Clone)]
pub struct Hosts {
    pub text: String,
    pub hosts: Vec<Ipv4Addr>,
}

fn hosts(text: &str) -> Result<Hosts, String> {
    let hosts = parse_vehicle_hosts(text).map_err(|err| err.to_string())?;
    Ok(Hosts { text: text.to_owned(), hosts })
}

/// A positive, finite number (a speed factor, a duration).
fn positive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(value) if value.is_finite() && value > 0.0 => Ok(value),
        Ok(value) => Err(format!("{value} must be a positive number")),
        Err(err) => Err(format!("{text:?}: {err}")),
    }
}

#[derive(Debug, clap::Args)]
pub struct LandArgs {
    /// Scenario file (JSON) naming the vehicles (their order and system ids); the paper's
    /// two-vehicle scenario when left out.
    #[arg(conflicts_with = "run")]
    pub scenario: Option<PathBuf>,
    /// Land vehicles that are already running, found by their addresses (without any: each
    /// is listened for at 14540+i and greeted at 127.0.0.1:14580+i, PX4's ports).
    #[arg(long, required_unless_present = "run")]
    pub attach: bool,
    /// Land the vehicles a `ground fly` flew, found by its run file (`<report>.run.json`).
    #[arg(long, value_name = "FILE", conflicts_with = "attach")]
    pub run: Option<PathBuf>,
    #[command(flatten)]
    pub addresses: AttachAddresses,
    /// Give up (exit 1, naming the vehicles still up) after this long. [s]
    #[arg(long, default_value_t = 60.0, value_parser = positive)]
    pub timeout_s: f64,
    /// MAVLink 2 signing key of the vehicles: a file holding 64 hex digits (32 bytes).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct StopArgs {
    /// The run file of the flight (`<report>.run.json`, printed by `ground fly`).
    #[arg(long, value_name = "FILE")]
    pub run: PathBuf,
    /// Give up landing after this long (the processes are ended all the same). [s]
    #[arg(long, default_value_t = 60.0, value_parser = positive)]
    pub timeout_s: f64,
    /// MAVLink 2 signing key file (default: the one the run file names, if it signed).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct FlyArgs {
    /// Scenario file (JSON); the paper's two-vehicle scenario when left out.
    pub scenario: Option<PathBuf>,
    /// The vehicle binary (default: `vehicle` beside this executable).
    #[arg(long)]
    pub vehicle_bin: Option<PathBuf>,
    /// Fly vehicles that are already running instead of starting them.
    #[arg(long)]
    pub attach: bool,
    #[command(flatten)]
    pub addresses: AttachAddresses,
    /// Bind the started vehicles to free loopback ports instead of PX4's (parallel runs).
    #[arg(long)]
    pub free_ports: bool,
    /// Passed to the started vehicles: where their GCS link pushes (default
    /// 127.0.0.1:14550, QGroundControl's), or `none`.
    #[arg(long)]
    pub gcs_target: Option<String>,
    /// Sim seconds per wall second, for the vehicles and the mission clock.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    pub speed: f64,
    /// Hold at the targets and stop, without landing.
    #[arg(long)]
    pub no_land: bool,
    /// How long to hold at the targets before landing. [s]
    #[arg(long, default_value_t = 2.0)]
    pub hold_s: f64,
    /// The JSON report (default: beside the recording, `.json`).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the paper's figures (paths, positions, velocities, planned against flown) as
    /// PNG files here.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// The Rerun recording (default: runs/<scenario>-<time>.rrd).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Also start a Rerun viewer and stream to it (needs `rerun` on PATH and a display).
    #[arg(long, conflicts_with = "connect")]
    pub spawn: bool,
    /// Also stream to a running Rerun viewer at this URL (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long)]
    pub connect: Option<String>,
    /// MAVLink 2 signing key: a file holding 64 hex digits (32 bytes). Every frame is signed,
    /// unsigned or wrongly signed ones are refused; the vehicles started get the same file.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// What to do when the ground cannot keep up (setpoint rate below 90 % for over 1 s,
    /// event loop late, datagrams dropped at its socket): `abort` holds and lands everyone
    /// and exits 1, `warn` says so and flies on. Default: abort for the vehicles it starts,
    /// warn with --attach.
    #[arg(long, value_enum)]
    pub on_overload: Option<OnOverloadArg>,
}

/// `--on-overload`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOverloadArg {
    Abort,
    Warn,
}
