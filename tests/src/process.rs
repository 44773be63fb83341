//! The project's binaries as child processes: found (or built) beside the test executable,
//! started on free loopback ports, and always ended, whatever the test does; private copies
//! to tell a test's processes apart, generated scenarios, ports free on several loopback
//! addresses at once.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// How long a vehicle may take to bind its links and say so.
const READY_TIMEOUT: Duration = Duration::from_secs(20);

/// The build's profile folder (`target/<profile>`), found from the test executable
/// (`target/<profile>/deps/<test>`).
pub fn profile_dir() -> PathBuf {
    let test_exe = std::env::current_exe().expect("the test knows its own path");
    test_exe.parent().and_then(|deps| deps.parent()).expect("a cargo target layout").to_owned()
}

/// The build's target folder, beside the profile folders.
pub fn target_dir() -> PathBuf {
    profile_dir().parent().expect("a cargo target layout").to_owned()
}

/// The path of one of the workspace's binaries, built first if this test run did not build
/// it (running one test crate alone builds no binaries of other packages).
pub fn binary(name: &str) -> PathBuf {
    let profile_dir = profile_dir();
    let path = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !path.exists() {
        let package = format!("rendezvous-{name}");
        let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        build.args(["build", "--package", &package, "--bin", name]);
        if profile_dir.file_name().is_some_and(|profile| profile == "release") {
            build.arg("--release");
        }
        let status = build.status().expect("cargo runs");
        assert!(status.success(), "cargo build --package {package} --bin {name} failed");
    }
    path
}

/// A running `vehicle` process, killed when dropped.
pub struct VehicleProcess {
    child: Child,
    pub system_id: u8,
    /// Where its GCS link listens.
    pub gcs: SocketAddr,
    /// Where its API link listens.
    pub api: SocketAddr,
}

/// Where [`VehicleProcess::spawn_in_a_row`] spawns instance `instance`: ENU metres in the
/// world about the vehicles' default origin.
pub fn row_spawn_m(instance: u8) -> [f64; 3] {
    [3.0 * f64::from(instance), 0.0, 0.0]
}

impl VehicleProcess {
    /// Vehicles of `instances`, spawned 3 m apart along x (instance i at x = 3i), at
    /// `speed`, every one pushing its `link` (`gcs` or `api`) to `target`: several vehicles
    /// on one tool's port, as PX4 SITL does it.
    pub fn spawn_in_a_row(instances: &[u8], speed: &str, link: &str, target: &str) -> Vec<VehicleProcess> {
        let target_flag = format!("--{link}-target");
        instances
            .iter()
            .map(|&i| {
                let instance = i.to_string();
                let [x, y, z] = row_spawn_m(i);
                let spawn = format!("{x},{y},{z}");
                VehicleProcess::spawn(&[
                    "--instance",
                    &instance,
                    "--spawn",
                    &spawn,
                    "--speed",
                    speed,
                    &target_flag,
                    target,
                ])
            })
            .collect()
    }

    /// Starts a vehicle on free loopback ports that pushes to nobody; `extra` adds flags or
    /// replaces those defaults.
    pub fn spawn(extra: &[&str]) -> VehicleProcess {
        let mut command = Command::new(binary("vehicle"));
        for (flag, value) in [
            ("--bind-ip", "127.0.0.1"),
            ("--gcs-port", "0"),
            ("--api-port", "0"),
            ("--gcs-target", "none"),
            ("--api-target", "none"),
        ] {
            if !extra.contains(&flag) {
                command.args([flag, value]);
            }
        }
        command.args(extra).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::inherit());
        let mut child = command.spawn().expect("the vehicle binary starts");
        let stdout = child.stdout.take().expect("stdout is piped");
        let ready = match read_ready_line(stdout) {
            Ok(ready) => ready,
            Err(why) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("vehicle did not become ready: {why}");
            }
        };
        let address = |link: &str| -> SocketAddr {
            ready["links"][link]
                .as_str()
                .and_then(|a| a.parse().ok())
                .unwrap_or_else(|| panic!("no {link} link in {ready}"))
        };
        VehicleProcess {
            system_id: ready["system_id"].as_u64().expect("a system id") as u8,
            gcs: address("gcs"),
            api: address("api"),
            child,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether the process has exited, and how.
    pub fn try_wait(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends SIGTERM and waits for the exit status.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while std::time::Instant::now() < deadline {
            if let Some(status) = self.try_wait() {
                return status;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("vehicle {} ignored SIGTERM for 10 s", self.child.id());
    }
}

impl Drop for VehicleProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The vehicle's first stdout line, `{"event": "ready", ...}`, within [`READY_TIMEOUT`].
fn read_ready_line(stdout: ChildStdout) -> Result<Value, String> {
    let (sender, receiver) = mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let first = lines.next();
        let _ = sender.send(first);
        // Keep draining so the vehicle never blocks on a full pipe.
        for _ in lines {}
    });
    match receiver.recv_timeout(READY_TIMEOUT) {
        Ok(Some(Ok(line))) => {
            let value: Value = serde_json::from_str(&line).map_err(|err| format!("{line:?}: {err}"))?;
            if value["event"] == "ready" { Ok(value) } else { Err(format!("unexpected first line {line:?}")) }
        }
        Ok(Some(Err(err))) => Err(format!("reading stdout: {err}")),
        Ok(None) | Err(mpsc::RecvTimeoutError::Disconnected) => Err("it exited before saying ready".into()),
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("nothing within {READY_TIMEOUT:?}")),
    }
}

/// A copy of a workspace binary under a unique name in `dir`, so that a test can find
/// exactly the processes started from it ([`processes_of`]).
///
/// Returns once the copy can be executed. While it is written, a process another test
/// thread forks inherits the open file until it execs, and until then the kernel refuses to
/// run the copy ("Text file busy"); on a loaded machine that child may wait a while. A run
/// of `--version` that starts proves no such child is left, and none can come after.
pub fn private_copy(name: &str, dir: &Path, as_name: &str) -> PathBuf {
    let path = dir.join(as_name);
    std::fs::copy(binary(name), &path)
        .unwrap_or_else(|err| panic!("copying {name} to {}: {err}", path.display()));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        match Command::new(&path).arg("--version").stdout(Stdio::null()).stderr(Stdio::null()).status() {
            Ok(_) => return path,
            Err(err) if err.kind() == std::io::ErrorKind::ExecutableFileBusy => {
                assert!(std::time::Instant::now() < deadline, "{} stayed busy: {err}", path.display());
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(err) => panic!("running {} --version: {err}", path.display()),
        }
    }
}

/// PIDs of running processes whose command line starts with `binary` (Linux /proc).
pub fn processes_of(binary: &Path) -> Vec<u32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else { return pids };
    for entry in entries.flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else { continue };
        let first = cmdline.split(|b| *b == 0).next().unwrap_or_default();
        if first == binary.as_os_str().as_encoded_bytes() {
            pids.push(pid);
        }
    }
    pids
}

/// A free loopback UDP port: bound, read and released, for a process to bind next.
/// Waits for `child` to exit, polling every 50 ms; panics naming `what` if it has not within
/// `timeout`.
pub fn wait_within(
    child: &mut std::process::Child,
    timeout: std::time::Duration,
    what: &str,
) -> std::process::ExitStatus {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(std::time::Instant::now() < deadline, "{what} never finished within {timeout:?}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr()).expect("a free loopback port").port()
}

/// Runs a `ground fly` command with `--report` and `--rrd` in `dir`, checks that it exited
/// 0 (showing its output when not) and returns the report it wrote.
pub fn fly_and_report(mut ground: Command, dir: &Path) -> Value {
    let output = ground
        .arg("--report")
        .arg(dir.join("report.json"))
        .arg("--rrd")
        .arg(dir.join("flight.rrd"))
        .stdin(Stdio::null())
        .output()
        .expect("ground runs");
    assert!(
        output.status.success(),
        "{ground:?} failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    crate::scratch::read_report(dir)
}

/// Writes `ground generate ring --vehicles N --seed S` to `path`.
pub fn ring_scenario(vehicles: usize, seed: u64, path: &Path) {
    let output = Command::new(binary("ground"))
        .args(["generate", "ring", "--vehicles", &vehicles.to_string(), "--seed", &seed.to_string()])
        .arg("--output")
        .arg(path)
        .output()
        .expect("ground runs");
    assert!(
        output.status.success(),
        "ground generate ring --vehicles {vehicles} --seed {seed} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// A UDP port free on every one of `hosts` (loopback addresses) at once, so that vehicles on
/// different addresses can share it as they would share PX4's ports on different machines.
pub fn port_free_on_all(hosts: &[IpAddr]) -> u16 {
    for _ in 0..100 {
        let Some(first) = hosts.first() else { panic!("no hosts") };
        let port = UdpSocket::bind((*first, 0)).and_then(|s| s.local_addr()).expect("a free port").port();
        if hosts[1..].iter().all(|host| UdpSocket::bind((*host, port)).is_ok()) {
            return port;
        }
    }
    panic!("no UDP port free on all of {hosts:?} after 100 tries");
}
