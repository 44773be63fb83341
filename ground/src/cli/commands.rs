//! Each command of `ground`, run: where files go by default, how long to wait for the
//! vehicles, and which exit status an ending gives.

use super::{
    AttachAddresses, Cli, Command, FlyArgs, GenerateKind, LandArgs, OnOverloadArg, RingArgs, StopArgs,
};
use anyhow::Context as _;
use rendezvous_common::px4::{API_BIND_BASE_PORT, API_TARGET_BASE_PORT, port_of};
use rendezvous_common::signing::SharedSigning;
use rendezvous_ground::mission::flight::{InFlightCoordination, MissionConfig, OnVehicleLoss};
use rendezvous_ground::mission::flight_log::FlightLog;
use rendezvous_ground::mission::landing::{Down, LandConfig};
use rendezvous_ground::mission::overload::OnOverload;
use rendezvous_ground::output::recording::{LiveViewer, ViewerSpawn};
use rendezvous_ground::output::report::PlanSummary;
use rendezvous_ground::output::run_file::RunFile;
use rendezvous_ground::planning::recoordination::RecoordinationPolicy;
use rendezvous_ground::planning::team::{coordination_function, plan_team};
use rendezvous_ground::scenario::generate::ring_json;
use rendezvous_ground::scenario::{Scenario, ScenarioError, VehicleLossPolicy};
use rendezvous_ground::shell::fly::{FlyOptions, RunFiles, flight_report, fly};
use rendezvous_ground::shell::land::{LandTarget, land_with_signing, run_file_targets};
use rendezvous_ground::shell::stop::{ProcessEnd, end_processes};
use rendezvous_ground::shell::vehicles::{SigningKeyFile, VehicleSource, process_running};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit status for input the user has to fix (a bad scenario, an infeasible plan, bad
/// generator settings), as for a bad command line.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit status of a flight that did not complete (a vehicle failed or missed its target,
/// Ctrl-C).
const EXIT_FLIGHT_FAILED: u8 = 1;

/// How long `ground fly` waits for every vehicle's HEARTBEAT and position, plus a little for
/// each vehicle (wall). [s]
const CONNECT_TIMEOUT_WALL_S: f64 = 15.0;
const CONNECT_TIMEOUT_PER_VEHICLE_WALL_S: f64 = 0.1;

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Plan { scenario, json, plots } => plan(scenario.as_deref(), json, plots.as_deref()),
        Command::Fly(args) => fly_command(args),
        Command::Land(args) => land_command(&args),
        Command::Stop(args) => stop_command(&args),
        Command::Generate { kind: GenerateKind::Ring(args) } => generate_ring(&args),
    }
}

/// `ground plan`: the plan as a table or JSON, and the figures if asked.
fn plan(scenario: Option<&Path>, json: bool, plots: Option<&Path>) -> anyhow::Result<ExitCode> {
    let scenario = load(scenario)?;
    let team = plan_team(&scenario).with_context(|| format!("planning scenario {}", scenario.name))?;
    let summary = PlanSummary::of(&scenario.name, &team);
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.to_table());
    }
    if let Some(dir) = plots {
        write_figures(&FlightLog::of_team(&scenario.name, &team), dir)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn fly_command(args: FlyArgs) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let scenario = load(args.scenario.as_deref())?;
    let signing =
        args.signing_key.as_deref().map(SigningKeyFile::read).transpose().context("--signing-key")?;
    let source = if args.attach {
        let (listen, vehicles) = resolve(&args.addresses, scenario.vehicles.len(), false)?;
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
        arrival_radius_m: scenario.arrival_radius_m,
        hold_after_s: args.hold_s,
        land: !args.no_land,
        // Processes start and bind in wall time, so the wait for them is wall time too, a
        // little longer for each vehicle.
        connect_timeout_s: (CONNECT_TIMEOUT_WALL_S
            + CONNECT_TIMEOUT_PER_VEHICLE_WALL_S * scenario.vehicles.len() as f64)
            * args.speed,
        recoordination: scenario.recoordination.enabled.then(|| InFlightCoordination {
            function: coordination_function(&scenario.coordination),
            policy: RecoordinationPolicy {
                threshold_s: scenario.recoordination.threshold_s,
                min_interval_s: scenario.recoordination.min_interval_s,
            },
        }),
        on_vehicle_loss: match scenario.on_vehicle_loss {
            VehicleLossPolicy::Abort => OnVehicleLoss::Abort,
            VehicleLossPolicy::Continue => OnVehicleLoss::Continue,
        },
        ..MissionConfig::default()
    };
    let rrd = args.rrd.clone().unwrap_or_else(|| default_run_file(&scenario.name));
    let report_path = args.report.clone().unwrap_or_else(|| rrd.with_extension("json"));
    let run_path = RunFile::beside(&report_path);
    let viewer = match (&args.connect, args.spawn) {
        (Some(url), _) => Some(LiveViewer::Connect(url.clone())),
        (None, true) => Some(LiveViewer::Spawn(ViewerSpawn::from_env())),
        (None, false) => None,
    };
    let arrival_radius_m = scenario.arrival_radius_m;
    let scenario_name = scenario.name.clone();
    // The ground's own vehicles are its to keep safe; attached ones may be flown by others.
    let on_overload = match (args.on_overload, &source) {
        (Some(OnOverloadArg::Abort), _) => OnOverload::Abort,
        (Some(OnOverloadArg::Warn), _) => OnOverload::Warn,
        (None, VehicleSource::Spawn { .. }) => OnOverload::Abort,
        (None, VehicleSource::Attach { .. }) => OnOverload::Warn,
    };
    let options = FlyOptions {
        on_overload,
        scenario,
        source,
        speed: args.speed,
        mission,
        print_plan: true,
        rrd: rrd.clone(),
        viewer,
        signing,
        files: Some(RunFiles {
            report: report_path.clone(),
            run: run_path.clone(),
            scenario_file: args.scenario.clone(),
        }),
    };
    eprintln!(
        "run file: {} (`ground land --run` or `ground stop --run` find the vehicles by it)",
        run_path.display()
    );

    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let outcome = runtime.block_on(fly(options, rendezvous_common::process::interrupted()))?;

    let report = flight_report(
        &outcome,
        &scenario_name,
        arrival_radius_m,
        args.speed,
        started.elapsed().as_secs_f64(),
    );
    print!("{}", report.to_table());
    report.write(&report_path).with_context(|| format!("writing {}", report_path.display()))?;
    println!("report: {}", report_path.display());
    println!("recording: {}", rrd.display());
    if let Some(dir) = &args.plots {
        write_figures(&outcome.log, dir)?;
    }
    Ok(if report.succeeded() { ExitCode::SUCCESS } else { ExitCode::from(EXIT_FLIGHT_FAILED) })
}

/// `runs/<scenario>-<UTC stamp>.rrd`, the stamp one that sorts and is a valid file name
/// everywhere: 2026-12-13T06-28-00Z.
fn default_run_file(scenario: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string().replace(':', "-");
    Path::new("runs").join(format!("{scenario}-{stamp}.rrd"))
}

/// One listen address per vehicle (PX4's push ports by default) and each vehicle's own
/// address where given, or with `greet_px4_ports` and none given, PX4's API port on this
/// host (127.0.0.1:14580+i), where a vehicle that pushes elsewhere still hears a greeting.
fn resolve(
    addresses: &AttachAddresses,
    vehicles: usize,
    greet_px4_ports: bool,
) -> anyhow::Result<(Vec<SocketAddr>, Vec<Option<SocketAddr>>)> {
    let any_port = |port| SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), port);
    if let Some(hosts) = &addresses.vehicle_hosts {
        if hosts.hosts.len() != vehicles {
            anyhow::bail!(
                "--vehicle-hosts {} names {} hosts for {vehicles} vehicles",
                hosts.text,
                hosts.hosts.len()
            );
        }
        let listen =
            if addresses.listen.is_empty() { vec![any_port(0); vehicles] } else { addresses.listen.clone() };
        let vehicle = |host| Some(SocketAddr::new(IpAddr::V4(host), addresses.vehicle_port));
        return Ok((listen, hosts.hosts.iter().copied().map(vehicle).collect()));
    }
    let listen = if addresses.listen.is_empty() {
        (0..vehicles)
            .map(|i| port_of(API_TARGET_BASE_PORT, i).map(any_port))
            .collect::<Option<Vec<_>>>()
            .context("too many vehicles for PX4's port layout: pass --listen")?
    } else {
        addresses.listen.clone()
    };
    let mut vehicle_addrs: Vec<Option<SocketAddr>> =
        addresses.vehicle_addrs.iter().copied().map(Some).collect();
    if vehicle_addrs.is_empty() && greet_px4_ports {
        vehicle_addrs = (0..vehicles)
            .map(|i| port_of(API_BIND_BASE_PORT, i).map(|port| SocketAddr::from((Ipv4Addr::LOCALHOST, port))))
            .collect();
    }
    vehicle_addrs.resize(vehicles, None);
    Ok((listen, vehicle_addrs))
}

/// `ground generate ring`: the scenario on stdout or in `--output`; bad settings exit with 2.
fn generate_ring(args: &RingArgs) -> anyhow::Result<ExitCode> {
    let text = match ring_json(&args.settings()) {
        Ok(text) => text,
        Err(err) => {
            eprintln!("error: generate ring: {err}");
            return Ok(ExitCode::from(EXIT_BAD_INPUT));
        }
    };
    match &args.output {
        Some(path) => {
            create_parent(path)?;
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `ground land --attach` or `--run`: every vehicle down, or exit 1 naming those still up.
fn land_command(args: &LandArgs) -> anyhow::Result<ExitCode> {
    let (targets, signing_key) = match &args.run {
        Some(path) => {
            let run = RunFile::read(path)?;
            refuse_if_ground_runs(&run, path)?;
            let (targets, skipped) = run_file_targets(&run);
            for (id, why) in skipped {
                println!("vehicle {id}: not landed: {why}");
            }
            (targets, signing_key_file(args.signing_key.as_deref(), &run)?)
        }
        None => {
            let scenario = load(args.scenario.as_deref())?;
            let (listen, addresses) = resolve(&args.addresses, scenario.vehicles.len(), true)?;
            if listen.len() != scenario.vehicles.len() {
                anyhow::bail!(
                    "--attach needs one listen address per vehicle: {} given for {} vehicles",
                    listen.len(),
                    scenario.vehicles.len()
                );
            }
            let targets = scenario
                .vehicles
                .iter()
                .zip(listen.iter().zip(&addresses))
                .map(|(vehicle, (&listen, &address))| LandTarget {
                    system_id: vehicle.id,
                    listen,
                    vehicle: address,
                })
                .collect();
            let key =
                args.signing_key.as_deref().map(SigningKeyFile::read).transpose().context("--signing-key")?;
            (targets, key)
        }
    };
    land_targets(&targets, args.timeout_s, signing_key)?;
    Ok(ExitCode::SUCCESS)
}

/// `ground stop --run`: lands the run's vehicles, then ends the processes its ground
/// started, saying which; exit 1 if any vehicle was not brought down or a process survived.
fn stop_command(args: &StopArgs) -> anyhow::Result<ExitCode> {
    let run = RunFile::read(&args.run)?;
    refuse_if_ground_runs(&run, &args.run)?;
    let (targets, skipped) = run_file_targets(&run);
    for (id, why) in skipped {
        println!("vehicle {id}: not landed: {why}");
    }
    let signing_key = signing_key_file(args.signing_key.as_deref(), &run)?;
    // The processes are ended whether or not the landing worked: that is what was asked.
    let landed = land_targets(&targets, args.timeout_s, signing_key);
    if let Err(err) = &landed {
        eprintln!("error: {err:#}");
    }
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let ends = runtime.block_on(end_processes(&run));
    let mut survived = false;
    for (vehicle, end) in run.vehicles.iter().zip(&ends) {
        survived |= matches!(end, ProcessEnd::StillRunning { .. });
        println!("vehicle {}: {end}", vehicle.system_id);
    }
    Ok(if landed.is_ok() && !survived { ExitCode::SUCCESS } else { ExitCode::from(EXIT_FLIGHT_FAILED) })
}

/// A run file's ground that still runs flies its vehicles: it is the one to stop them.
fn refuse_if_ground_runs(run: &RunFile, path: &Path) -> anyhow::Result<()> {
    if process_running(&run.ground) {
        anyhow::bail!(
            "the ground that flew {} (pid {}) is still running: interrupt it (Ctrl-C, or `kill -INT {}`) \
             and it lands and ends its vehicles itself",
            path.display(),
            run.ground.pid,
            run.ground.pid
        );
    }
    Ok(())
}

/// `--signing-key` if given, else the key file a signed run names.
fn signing_key_file(given: Option<&Path>, run: &RunFile) -> anyhow::Result<Option<SigningKeyFile>> {
    if let Some(path) = given {
        return Ok(Some(SigningKeyFile::read(path).context("--signing-key")?));
    }
    match (&run.signing.key_file, run.signing.enabled) {
        (Some(path), true) => Ok(Some(
            SigningKeyFile::read(path)
                .with_context(|| format!("the signing key file the run file names, {}", path.display()))?,
        )),
        _ => Ok(None),
    }
}

/// Lands the targets and says how each came down.
fn land_targets(
    targets: &[LandTarget],
    timeout_s: f64,
    signing_key: Option<SigningKeyFile>,
) -> anyhow::Result<()> {
    if targets.is_empty() {
        return Ok(());
    }
    let signing = SharedSigning::new(signing_key.map(|file| file.key));
    let config = LandConfig { timeout_s, ..LandConfig::default() };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let down = runtime.block_on(land_with_signing(targets, config, signing))?;
    for (target, down) in targets.iter().zip(down) {
        let how = match down {
            Down::AlreadyDisarmed => "already disarmed",
            Down::Landed => "landed",
        };
        println!("vehicle {}: {how}", target.system_id);
    }
    Ok(())
}

/// Writes the figures and names them on stderr.
fn write_figures(log: &FlightLog, dir: &Path) -> anyhow::Result<()> {
    let written = rendezvous_ground::output::plots::write_figures(log, dir)?;
    eprintln!("figures: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}

fn create_parent(path: &Path) -> anyhow::Result<()> {
    match path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display())),
        None => Ok(()),
    }
}

/// The scenario file, or the paper's scenario when none is named.
fn load(path: Option<&Path>) -> Result<Scenario, ScenarioError> {
    match path {
        Some(path) => Scenario::from_file(path),
        None => Ok(Scenario::paper()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    fn addresses(args: &[&str]) -> AttachAddresses {
        let cli = Cli::try_parse_from([&["ground", "land", "--attach"], args].concat()).unwrap();
        match cli.command {
            Command::Land(land) => land.addresses,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn land_without_addresses_listens_and_greets_at_px4s_ports() {
        let (listen, greet) = resolve(&addresses(&[]), 2, true).unwrap();
        let at = |text: &str| text.parse::<SocketAddr>().unwrap();
        assert_eq!(listen, [at("0.0.0.0:14540"), at("0.0.0.0:14541")]);
        assert_eq!(greet, [Some(at("127.0.0.1:14580")), Some(at("127.0.0.1:14581"))]);
        // fly --attach greets nobody it was not told of; given addresses win.
        assert_eq!(resolve(&addresses(&[]), 2, false).unwrap().1, [None, None]);
        let given = addresses(&["--vehicle-addr", "10.0.0.5:14580"]);
        assert_eq!(resolve(&given, 2, true).unwrap().1, [Some(at("10.0.0.5:14580")), None]);
    }

    #[test]
    fn land_takes_a_run_file_or_attach_but_not_both() {
        assert!(Cli::try_parse_from(["ground", "land"]).is_err(), "neither");
        assert!(Cli::try_parse_from(["ground", "land", "--run", "r.run.json"]).is_ok());
        assert!(Cli::try_parse_from(["ground", "land", "--run", "r.run.json", "--attach"]).is_err());
        assert!(Cli::try_parse_from(["ground", "land", "s.json", "--run", "r.run.json"]).is_err());
        assert!(Cli::try_parse_from(["ground", "stop"]).is_err(), "stop needs its run file");
    }
}
