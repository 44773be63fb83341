//! The vehicles a flight talks to: `vehicle` processes the ground starts (and ends,
//! whatever happens), or vehicles already running that it attaches to, on this host or on
//! others (`--vehicle-hosts`); and the ground's sockets for them.

use crate::link::{GROUND_COMPONENT_ID, GROUND_SYSTEM_ID};
use crate::mission::flight_log::ProcessCpu;
use crate::output::run_file::ProcessId;
use crate::scenario::VehicleSpec;
use rendezvous_common::frames::GeoOrigin;
use rendezvous_common::link::{LinkConfig, MavLink};
use rendezvous_common::proto::encode::Outgoing;
use rendezvous_common::signing::SigningKey;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::process::{Child, Command};
use tokio::time::Instant;

/// How long the vehicle processes get to end after SIGTERM, all together (wall).
const STOP_GRACE: Duration = Duration::from_secs(5);

/// [bytes] The receive buffer asked for each of the ground's sockets. A hundred vehicles
/// send several thousand datagrams a second to one socket, and the system default (about
/// 200 KiB on Linux, where a small datagram takes about a kilobyte of it) holds a few tens
/// of milliseconds of them: a ground task kept off the cores longer than that, on a machine
/// the vehicles share, would lose telemetry. 4 MiB holds about a second; Linux grants up to
/// `net.core.rmem_max`.
const GROUND_RECV_BUFFER_BYTES: usize = 4 << 20;

/// The settings of one of the ground's sockets to the vehicles.
pub fn ground_link_config(bind: SocketAddr) -> LinkConfig {
    LinkConfig::new(bind, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID).recv_buffer_bytes(GROUND_RECV_BUFFER_BYTES)
}

/// How messages name a vehicle: by its address once known, else by where the ground
/// listens for it.
pub fn vehicle_name(id: u8, address: Option<SocketAddr>, listening_on: SocketAddr) -> String {
    match address {
        Some(address) => format!("vehicle {id} at {address}"),
        None => format!("vehicle {id} (listening on {listening_on})"),
    }
}

/// Sends to vehicle `id` at its address, once known (before that it has not been heard and
/// nothing can reach it); a failed send is logged, as a datagram lost.
pub async fn send_to(link: &MavLink, id: u8, address: Option<SocketAddr>, message: &impl Outgoing) {
    let Some(address) = address else { return };
    if let Err(err) = link.send_to(address, message).await {
        tracing::warn!(vehicle = id, "send failed: {err}");
    }
}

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

/// A signing key and the file it was read from (passed on to the vehicles started).
#[derive(Debug, Clone)]
pub struct SigningKeyFile {
    pub path: PathBuf,
    pub key: SigningKey,
}

impl SigningKeyFile {
    pub fn read(path: &Path) -> Result<Self, rendezvous_common::signing::KeyFileError> {
        Ok(SigningKeyFile { path: path.to_owned(), key: SigningKey::read_file(path)? })
    }
}

/// How the started vehicles are set up, beyond what the scenario says of each.
#[derive(Debug, Clone, Copy)]
pub struct SpawnSettings<'a> {
    pub binary: &'a Path,
    /// Sim seconds per wall second.
    pub speed: f64,
    /// Where their API links push: the ground's socket.
    pub api_target: SocketAddr,
    pub free_ports: bool,
    pub gcs_target: Option<&'a str>,
    pub signing: Option<&'a SigningKeyFile>,
    /// Where a vehicle's scenario parameters are written for it to boot with
    /// (`<prefix>-vehicle-<id>.params.json`), beside the run's other files.
    pub params_prefix: &'a Path,
    /// The world origin the scenario names, passed on as `--origin`; without one the
    /// vehicles' default (PX4 SITL's home) is the world origin.
    pub origin: Option<GeoOrigin>,
}

impl SpawnSettings<'_> {
    /// The file vehicle `id` reads its scenario parameters from.
    pub fn params_file(&self, id: u8) -> PathBuf {
        let mut name = self.params_prefix.file_name().unwrap_or_default().to_os_string();
        name.push(format!("-vehicle-{id}.params.json"));
        self.params_prefix.with_file_name(name)
    }

    /// The command line of PX4 instance `instance` flying scenario vehicle `vehicle`: at its
    /// first waypoint, with its model, its disturbances (wind, gusts seeded by its id) and,
    /// when it has any, its parameters from [`SpawnSettings::params_file`].
    pub fn args(&self, instance: usize, vehicle: &VehicleSpec) -> Vec<std::ffi::OsString> {
        let [x, y, z] = vehicle.waypoints_m[0];
        let mut args: Vec<std::ffi::OsString> = Vec::new();
        let mut push = |values: &[&str]| args.extend(values.iter().map(std::ffi::OsString::from));
        push(&["--instance", &instance.to_string(), "--sysid", &vehicle.id.to_string()]);
        push(&["--spawn", &format!("{x},{y},{z}"), "--model", &vehicle.model]);
        push(&["--speed", &self.speed.to_string()]);
        if let Some(o) = self.origin {
            push(&["--origin", &format!("{},{},{}", o.latitude_deg, o.longitude_deg, o.altitude_m)]);
        }
        push(&["--api-target", &self.api_target.to_string()]);
        if self.free_ports {
            push(&["--bind-ip", "127.0.0.1", "--gcs-port", "0", "--api-port", "0"]);
        }
        if let Some(target) = self.gcs_target {
            push(&["--gcs-target", target]);
        }
        if let Some([wx, wy, wz]) = vehicle.wind_mps {
            push(&["--wind", &format!("{wx},{wy},{wz}")]);
        }
        if vehicle.gust_std_mps > 0.0 {
            push(&["--gust-std", &vehicle.gust_std_mps.to_string(), "--seed", &vehicle.id.to_string()]);
        }
        if !vehicle.params.is_empty() {
            args.push("--params".into());
            args.push(self.params_file(vehicle.id).into());
        }
        if let Some(signing) = self.signing {
            args.push("--signing-key".into());
            args.push(signing.path.clone().into());
        }
        args
    }
}

/// A `vehicle` process the ground started.
#[derive(Debug)]
pub struct VehicleProcess {
    child: Child,
    /// Its PX4 instance (port offset).
    instance: usize,
    /// Its pid and start time, read once it started.
    id: Option<ProcessId>,
    /// [wall]
    started: Instant,
}

impl VehicleProcess {
    /// Starts PX4 instance `instance` as scenario vehicle `vehicle`, at its first waypoint,
    /// in its own process group: a Ctrl-C in the terminal reaches the ground alone, which
    /// then holds and lands the vehicles before ending them.
    /// Its scenario parameters are written first, where [`SpawnSettings::args`] points it.
    pub fn spawn(instance: usize, vehicle: &VehicleSpec, settings: &SpawnSettings) -> std::io::Result<Self> {
        if !vehicle.params.is_empty() {
            let path = settings.params_file(vehicle.id);
            if let Some(dir) = path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)?;
            }
            let text = serde_json::to_string_pretty(&vehicle.params).map_err(std::io::Error::other)?;
            std::fs::write(&path, text + "\n").map_err(|err| {
                std::io::Error::new(err.kind(), format!("writing {}: {err}", path.display()))
            })?;
        }
        let mut command = Command::new(settings.binary);
        command
            .args(settings.args(instance, vehicle))
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .kill_on_drop(true);
        #[cfg(unix)]
        command.process_group(0);
        let child = command.spawn()?;
        let id = child.id().map(process_id);
        Ok(VehicleProcess { child, instance, id, started: Instant::now() })
    }

    /// Its PX4 instance (port offset).
    pub fn instance(&self) -> usize {
        self.instance
    }

    /// Its pid and start time, for the run file.
    pub fn id(&self) -> Option<ProcessId> {
        self.id
    }

    /// How it ended, once it has.
    pub fn exit_status(&mut self) -> Option<String> {
        self.child.try_wait().ok().flatten().map(|status| status.to_string())
    }

    /// Its CPU time so far against its wall time, where /proc can tell.
    fn cpu(&self) -> Option<ProcessCpu> {
        let pid = self.child.id()?;
        process_cpu_s(&pid.to_string())
            .map(|cpu_s| ProcessCpu { cpu_s, wall_s: self.started.elapsed().as_secs_f64() })
    }
}

/// Ends the processes: their CPU time read first, SIGTERM to all at once, a grace period
/// for all together, then SIGKILL for any left. Returns each one's CPU use, in order.
pub async fn stop_all(processes: Vec<Option<VehicleProcess>>) -> Vec<Option<ProcessCpu>> {
    let cpus: Vec<Option<ProcessCpu>> =
        processes.iter().map(|p| p.as_ref().and_then(VehicleProcess::cpu)).collect();
    let pids: Vec<String> =
        processes.iter().flatten().filter_map(|p| p.child.id()).map(|pid| pid.to_string()).collect();
    #[cfg(unix)]
    if !pids.is_empty() {
        let _ = std::process::Command::new("kill").arg("-TERM").args(&pids).status();
    }
    let deadline = Instant::now() + STOP_GRACE;
    for mut process in processes.into_iter().flatten() {
        if tokio::time::timeout_at(deadline, process.child.wait()).await.is_err() {
            let _ = process.child.kill().await;
        }
    }
    cpus
}

/// The ground process's own CPU time against `wall_s`, where /proc can tell.
pub fn own_cpu(wall_s: f64) -> Option<ProcessCpu> {
    process_cpu_s("self").map(|cpu_s| ProcessCpu { cpu_s, wall_s })
}

/// User plus system CPU time of a process (`self` or a pid) from /proc; `None` where there
/// is no /proc or the process is gone. [s]
fn process_cpu_s(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat_cpu_ticks(&stat).map(|ticks| ticks as f64 / CLOCK_TICKS_PER_S)
}

/// Process `pid` as it runs now, with its start time where /proc tells.
pub fn process_id(pid: u32) -> ProcessId {
    ProcessId { pid, start_ticks: read_stat(pid).and_then(|stat| parse_stat(&stat)).map(|s| s.start_ticks) }
}

/// Whether `process` still runs: its pid is in use by a process that started when it did
/// (not a later one reusing the pid) and has not ended (a zombie has).
pub fn process_running(process: &ProcessId) -> bool {
    match read_stat(process.pid).and_then(|stat| parse_stat(&stat)) {
        Some(stat) => stat.state != 'Z' && process.start_ticks.is_none_or(|ticks| ticks == stat.start_ticks),
        // Without /proc, ask the kernel whether the pid exists.
        None if !Path::new("/proc/self/stat").exists() => signal(process.pid, None).is_ok(),
        None => false,
    }
}

/// Sends `signal` to `pid` (`None`: only checks that it could be sent).
pub fn signal(pid: u32, signal: Option<rustix::process::Signal>) -> std::io::Result<()> {
    let pid = i32::try_from(pid)
        .ok()
        .and_then(rustix::process::Pid::from_raw)
        .ok_or_else(|| std::io::Error::other(format!("{pid} is not a process id")))?;
    match signal {
        Some(signal) => rustix::process::kill_process(pid, signal)?,
        None => rustix::process::test_kill_process(pid)?,
    }
    Ok(())
}

fn read_stat(pid: u32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()
}

/// What `ground stop` needs of a /proc/PID/stat line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stat {
    /// Field 3: `R`, `S`, `D`, `Z` (zombie), ...
    state: char,
    /// Field 22: start time in clock ticks after boot.
    start_ticks: u64,
}

/// Fields are counted after the command name's last `)`, which may hold spaces.
fn parse_stat(stat: &str) -> Option<Stat> {
    let mut fields = stat[stat.rfind(')')? + 1..].split_whitespace();
    let state = fields.next()?.chars().next()?;
    let start_ticks = fields.nth(18)?.parse().ok()?; // fields 4..=21 skipped
    Some(Stat { state, start_ticks })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vehicle_is_started_with_its_scenario_disturbances() {
        let scenario = crate::scenario::Scenario::from_json(
            r#"{"name": "t", "time_allocation": {"method": "uniform", "v_pre_mps": 1}, "vehicles": [
                {"id": 1, "waypoints_m": [[0,1,0],[1,1,1]]},
                {"id": 7, "model": "quad500", "waypoints_m": [[-1,2,0],[1,1,1]], "wind_mps": [4, 0, -0.5],
                 "gust_std_mps": 1.5, "params": {"MPC_Z_VEL_MAX_UP": 0.25}}]}"#,
            "t.json",
        )
        .unwrap();
        let settings = SpawnSettings {
            binary: Path::new("vehicle"),
            speed: 2.0,
            api_target: "127.0.0.1:5000".parse().unwrap(),
            free_ports: true,
            gcs_target: Some("none"),
            signing: None,
            params_prefix: Path::new("runs/t-stamp"),
            origin: None,
        };
        let text = |args: Vec<std::ffi::OsString>| {
            args.iter().map(|a| a.to_string_lossy().into_owned()).collect::<Vec<_>>().join(" ")
        };
        assert_eq!(
            text(settings.args(0, &scenario.vehicles[0])),
            "--instance 0 --sysid 1 --spawn 0,1,0 --model crazyflie --speed 2 --api-target 127.0.0.1:5000 \
             --bind-ip 127.0.0.1 --gcs-port 0 --api-port 0 --gcs-target none"
        );
        assert_eq!(
            text(settings.args(1, &scenario.vehicles[1])),
            "--instance 1 --sysid 7 --spawn -1,2,0 --model quad500 --speed 2 --api-target 127.0.0.1:5000 \
             --bind-ip 127.0.0.1 --gcs-port 0 --api-port 0 --gcs-target none --wind 4,0,-0.5 \
             --gust-std 1.5 --seed 7 --params runs/t-stamp-vehicle-7.params.json"
        );
        // A scenario's world origin goes to every vehicle as its --origin.
        let origin = GeoOrigin { latitude_deg: 46.5, longitude_deg: -7.25, altitude_m: 1200.0 };
        let with_origin = SpawnSettings { origin: Some(origin), ..settings };
        assert!(
            text(with_origin.args(0, &scenario.vehicles[0]))
                .contains("--speed 2 --origin 46.5,-7.25,1200 --api-target"),
            "{}",
            text(with_origin.args(0, &scenario.vehicles[0]))
        );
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
    fn a_process_is_known_by_its_pid_and_start_time() {
        let stat = "4242 (vehicle (x) 2) Z 1 4242 4242 0 -1 4194304 500 0 0 0 123 45 0 0 20 0 3 0 98765 0 0";
        assert_eq!(parse_stat(stat), Some(Stat { state: 'Z', start_ticks: 98765 }));
        assert_eq!(parse_stat("4242 (vehicle) S 1 2"), None);
        if cfg!(target_os = "linux") {
            let me = process_id(std::process::id());
            assert!(me.start_ticks.is_some());
            assert!(process_running(&me));
            let later = ProcessId { start_ticks: me.start_ticks.map(|t| t + 1), ..me };
            assert!(!process_running(&later), "a pid reused by a later process is not ours");
        }
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let id = process_id(child.id());
        child.wait().unwrap();
        assert!(!process_running(&id), "an ended (and reaped) process is not running");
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
}
