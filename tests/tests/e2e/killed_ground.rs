//! `ground fly` killed with SIGKILL before arming, in flight and while landing, at seeded
//! times: the vehicles fall back on their failsafes; the report rewritten in flight parses
//! and covers the flight to within a second of the kill; the recording keeps its plots to
//! within 1.5 s of it; `ground land --run` lands every vehicle still in the air and
//! `ground stop --run` ends every vehicle process, leaving no orphan.

use super::ground_fly::ground_fly;
use mavlink::dialects::common::MavMessage;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use rendezvous_common::proto::Px4Mode;
use rendezvous_tests::gcs::{TestGcs, runtime};
use rendezvous_tests::load;
use rendezvous_tests::process::{binary, processes_of, wait_within};
use rendezvous_tests::rerun_cli::{rerun_cli, run, scalar_rows, text};
use rendezvous_tests::scratch::{number, scratch_dir};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime};

/// The ground rewrites its report and sends the recording on every 0.5 s; a kill loses
/// that much at most plus a write's time and, for the recording, Rerun's 200 ms batching.
const REPORT_LOSS_BOUND_S: f64 = 1.0;
const RECORDING_LOSS_BOUND_S: f64 = 1.5;

/// A ground started on the paper's scenario, killed when dropped, and its vehicle
/// processes too (a failed test leaves no orphan behind).
struct Flight {
    dir: PathBuf,
    vehicle_binary: PathBuf,
    ground: Child,
}

impl Flight {
    fn start(name: &str) -> Flight {
        let dir = scratch_dir("killed-ground", name);
        let ground = ground_fly(&dir, None, &["--hold-s", "1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("ground starts");
        let vehicle_binary = dir.join("vehicle-under-test");
        Flight { dir, vehicle_binary, ground }
    }

    fn report_path(&self) -> PathBuf {
        self.dir.join("report.json")
    }

    fn run_file(&self) -> PathBuf {
        self.dir.join("report.run.json")
    }

    /// The report as it is now, if it is there (it is replaced whole, never half written).
    fn report(&self) -> Option<Value> {
        let text = std::fs::read_to_string(self.report_path()).ok()?;
        Some(
            serde_json::from_str(&text)
                .unwrap_or_else(|err| panic!("the report does not parse: {err}\n{text}")),
        )
    }

    /// Waits until the report says `done(report)`.
    fn wait_for_report(&self, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(report) = self.report().filter(|r| done(r)) {
                return report;
            }
            assert!(Instant::now() < deadline, "the report never showed {what}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGKILL; returns the wall time of the kill.
    fn kill_ground(&mut self) -> SystemTime {
        self.ground.kill().expect("SIGKILL the ground");
        let killed = SystemTime::now();
        wait_within(&mut self.ground, Duration::from_secs(5), "the killed ground");
        killed
    }

    /// `ground <command> --run FILE`, its output and how long it took.
    fn ground_with_run_file(&self, command: &str) -> (Output, Duration) {
        let started = Instant::now();
        let output = Command::new(binary("ground"))
            .args([command, "--run"])
            .arg(self.run_file())
            .args(["--timeout-s", "30"])
            .stdin(Stdio::null())
            .output()
            .expect("ground runs");
        (output, started.elapsed())
    }
}

impl Drop for Flight {
    fn drop(&mut self) {
        let _ = self.ground.kill();
        let _ = self.ground.wait();
        for pid in processes_of(&self.vehicle_binary) {
            let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
        }
    }
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn assert_succeeded(output: &Output, what: &str) {
    assert!(
        output.status.success(),
        "{what} failed ({}):\n{}\n{}",
        output.status,
        stdout(output),
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The wall time a file was last written.
fn modified(path: &Path) -> SystemTime {
    std::fs::metadata(path).and_then(|m| m.modified()).unwrap()
}

fn seconds_between(earlier: SystemTime, later: SystemTime) -> f64 {
    match later.duration_since(earlier) {
        Ok(d) => d.as_secs_f64(),
        Err(err) => -err.duration().as_secs_f64(),
    }
}

/// Each vehicle's GCS link address from the run file, by system id.
fn gcs_addresses(run: &Value) -> Vec<(u8, SocketAddr)> {
    run["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            let id = v["system_id"].as_u64().unwrap() as u8;
            let address = v["gcs_link"]["vehicle"].as_str().unwrap_or_else(|| panic!("no GCS address: {v}"));
            (id, address.parse().unwrap())
        })
        .collect()
}

/// What a vehicle says on its GCS link: its mode, whether it is armed, and its height. [m]
fn vehicle_state(
    runtime: &tokio::runtime::Runtime,
    gcs: &TestGcs,
    vehicle: SocketAddr,
) -> (Px4Mode, bool, f64) {
    runtime.block_on(async {
        gcs.hello(vehicle).await;
        // What it said before now is not its state now.
        gcs.collect(Duration::from_millis(100)).await;
        let wait = Duration::from_secs(3);
        let (mode, armed) = gcs
            .wait_message(vehicle, wait, |m| match m {
                MavMessage::HEARTBEAT(h) => Some((
                    Px4Mode::from_custom_mode(h.custom_mode).expect("a PX4 mode"),
                    h.base_mode.contains(mavlink::dialects::common::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                )),
                _ => None,
            })
            .await
            .expect("a HEARTBEAT on the GCS link");
        let height_m = gcs
            .wait_message(vehicle, wait, |m| match m {
                MavMessage::LOCAL_POSITION_NED(p) => Some(-f64::from(p.z)),
                _ => None,
            })
            .await
            .expect("a LOCAL_POSITION_NED on the GCS link");
        (mode, armed, height_m)
    })
}

/// Lines `vehicle N: ...` of a `ground land` or `ground stop`, one per vehicle.
fn vehicle_lines(output: &Output) -> Vec<String> {
    stdout(output).lines().filter(|l| l.starts_with("vehicle ")).map(str::to_owned).collect()
}

/// `ground stop --run` ends both processes and leaves none running.
fn stop_leaves_no_orphan(flight: &Flight) {
    let before = processes_of(&flight.vehicle_binary);
    assert_eq!(before.len(), 2, "both vehicles still run before the stop: {before:?}");
    let (stopped, took) = flight.ground_with_run_file("stop");
    assert_succeeded(&stopped, "ground stop --run");
    let text = stdout(&stopped);
    for pid in &before {
        assert!(text.contains(&format!("ended process {pid} (SIGTERM)")), "{text}");
    }
    let left = processes_of(&flight.vehicle_binary);
    assert!(left.is_empty(), "ground stop left {left:?} running:\n{text}");
    eprintln!("ground stop --run: {took:?}\n{text}");
}

#[test]
fn a_ground_killed_in_flight_loses_under_a_second_and_one_command_lands_its_vehicles() {
    let _light = load::light();
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    // Kill somewhere in the flight's first 8 s (θ* is 9.3 s), and not just after a report
    // was written: a second random delay after the report shows the mission time.
    let kill_after_s: f64 = rng.gen_range(2.0..7.0);
    let extra_delay_s: f64 = rng.gen_range(0.0..1.0);
    let mut flight = Flight::start("in-flight");
    flight.wait_for_report("the flight under way", |r| {
        r["phase"] == "flying" && r["mission_time_s"].as_f64().is_some_and(|t| t >= kill_after_s)
    });
    std::thread::sleep(Duration::from_secs_f64(extra_delay_s));
    let killed = flight.kill_ground();

    // The last report: in progress, its mission clock and samples up to near the kill.
    let report = flight.report().expect("a report written in flight");
    assert_eq!(report["ending"], "in progress", "{report}");
    assert_eq!(report["phase"], "flying");
    let written = modified(&flight.report_path());
    let report_loss_s = seconds_between(written, killed);
    // The mission time at the kill, by the wall clock: the report's mission time, plus
    // the time from its write to the kill (at --speed 1).
    let mission_at_kill_s = number(&report["mission_time_s"]) + report_loss_s;
    assert!(
        (0.0..=REPORT_LOSS_BOUND_S).contains(&report_loss_s),
        "report written {report_loss_s} s before the kill"
    );
    for vehicle in report["vehicles"].as_array().unwrap() {
        let last_s = number(&vehicle["last_sample_s"]);
        assert!(
            mission_at_kill_s - last_s <= REPORT_LOSS_BOUND_S,
            "vehicle {}: last sample at {last_s} s, killed at {mission_at_kill_s} s",
            vehicle["id"]
        );
        // Telemetry at 50 Hz: one sample every 20 ms, all kept.
        let samples = number(&vehicle["samples"]);
        assert!(samples >= 45.0 * last_s, "vehicle {}: {samples} samples by {last_s} s", vehicle["id"]);
        assert_eq!(vehicle["status"], "in-progress");
    }

    // The recording, read with the Rerun CLI although it has no footer.
    let cli = rerun_cli();
    let rrd = flight.dir.join("flight.rrd");
    let mut recording_loss_s: f64 = 0.0;
    for id in [1, 2] {
        let rows = scalar_rows(&cli, &rrd, &format!("plots/{id}/tracking_error"));
        let last_s = rows.last().map(|(t, _)| *t).unwrap_or_else(|| panic!("no plots/{id} rows"));
        recording_loss_s = recording_loss_s.max(mission_at_kill_s - last_s);
        assert!(rows.len() as f64 >= 45.0 * last_s, "vehicle {id}: {} rows by {last_s} s", rows.len());
    }
    assert!(
        recording_loss_s <= RECORDING_LOSS_BOUND_S,
        "the recording ends {recording_loss_s} s before the kill at {mission_at_kill_s} s"
    );
    // Without a footer it does not verify; `rerun rrd optimize` writes a copy that does,
    // with every row (docs/flying.md).
    let verify = |path: &Path| run(Command::new(&cli).args(["rrd", "verify"]).arg(path), "rerun rrd verify");
    assert!(!verify(&rrd).status.success(), "a killed ground's recording has no footer");
    let optimized = run(Command::new(&cli).args(["rrd", "optimize"]).arg(&rrd), "rerun rrd optimize");
    assert!(optimized.status.success(), "rerun rrd optimize: {}", text(&optimized.stderr));
    let fixed = flight.dir.join("fixed.rrd");
    std::fs::write(&fixed, &optimized.stdout).unwrap();
    let verified = verify(&fixed);
    assert!(verified.status.success(), "rerun rrd verify {}: {}", fixed.display(), text(&verified.stderr));
    let rows = |path: &Path| scalar_rows(&cli, path, "plots/1/tracking_error").len();
    assert_eq!(rows(&fixed), rows(&rrd));

    // The failsafe: out of OFFBOARD within COM_OF_LOSS_T (1 s), holding, armed, in the air.
    let run: Value = serde_json::from_str(&std::fs::read_to_string(flight.run_file()).unwrap()).unwrap();
    let runtime = runtime();
    let gcs = runtime.block_on(TestGcs::bind());
    std::thread::sleep(Duration::from_millis(1500));
    for (id, address) in gcs_addresses(&run) {
        let (mode, armed, height_m) = vehicle_state(&runtime, &gcs, address);
        assert!(
            armed && mode == Px4Mode::Posctl && height_m > 0.5,
            "vehicle {id}: {mode:?}, armed {armed}, {height_m} m"
        );
    }

    let (landed, land_took) = flight.ground_with_run_file("land");
    assert_succeeded(&landed, "ground land --run");
    assert_eq!(vehicle_lines(&landed), ["vehicle 1: landed", "vehicle 2: landed"], "{}", stdout(&landed));
    for (id, address) in gcs_addresses(&run) {
        // On the ground (it disarms COM_DISARM_LAND, 2 s, later).
        let (mode, _, height_m) = vehicle_state(&runtime, &gcs, address);
        assert!(height_m < 0.1, "vehicle {id}: {mode:?} at {height_m} m after the landing");
    }
    stop_leaves_no_orphan(&flight);
    eprintln!(
        "killed at mission time {mission_at_kill_s:.3} s: report written {report_loss_s:.3} s before, \
         recording {recording_loss_s:.3} s short; ground land --run took {land_took:?}"
    );
}

#[test]
fn a_ground_killed_before_arming_leaves_its_vehicles_on_the_ground_and_stop_ends_them() {
    let _light = load::light();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut flight = Flight::start("before-arming");
    // The run file and the first report are written as the vehicles start; arming comes
    // after they have booted, been heard, had their limits read and the team planned
    // (about 0.3 s later in a debug build): a kill within 10 ms of both files is before it.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(flight.run_file().exists() && flight.report_path().exists()) {
        assert!(Instant::now() < deadline, "no run file or report");
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_secs_f64(rng.gen_range(0.0..0.01)));
    flight.kill_ground();
    let report = flight.report().expect("a report written before arming");
    assert_eq!(report["ending"], "in progress");
    let phase = report["phase"].as_str().unwrap();
    assert_eq!(phase, "connecting");

    let (landed, _) = flight.ground_with_run_file("land");
    assert_succeeded(&landed, "ground land --run");
    // Never armed: either never heard by the ground, or heard and found disarmed.
    for line in vehicle_lines(&landed) {
        assert!(
            line.ends_with("already disarmed")
                || line.ends_with("its ground never heard it, so never armed it"),
            "{line}"
        );
    }
    assert_eq!(vehicle_lines(&landed).len(), 2, "{}", stdout(&landed));
    stop_leaves_no_orphan(&flight);
}

#[test]
fn a_ground_killed_while_landing_leaves_its_vehicles_landing_by_themselves() {
    let _light = load::light();
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let mut flight = Flight::start("while-landing");
    flight.wait_for_report("the landing", |r| r["phase"] == "landing");
    // While its ground runs, the run file's vehicles are that ground's to bring down.
    let (refused, _) = flight.ground_with_run_file("stop");
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && said.contains("is still running"), "{said}");
    assert_eq!(processes_of(&flight.vehicle_binary).len(), 2, "a refused stop ends nothing");
    std::thread::sleep(Duration::from_secs_f64(rng.gen_range(0.1..0.8)));
    flight.kill_ground();
    let report = flight.report().unwrap();
    assert_eq!(report["ending"], "in progress");
    assert_eq!(report["phase"], "landing");
    // Both arrived before the landing, and the report written in flight says when.
    for vehicle in report["vehicles"].as_array().unwrap() {
        let arrival_s = number(&vehicle["arrival_time_s"]);
        let planned_s = number(&vehicle["planned_arrival_time_s"]);
        assert!(
            (arrival_s - planned_s).abs() < 0.05,
            "vehicle {}: {arrival_s} vs {planned_s}",
            vehicle["id"]
        );
    }
    // AUTO.LAND goes on without the ground.
    let run: Value = serde_json::from_str(&std::fs::read_to_string(flight.run_file()).unwrap()).unwrap();
    let runtime = runtime();
    let gcs = runtime.block_on(TestGcs::bind());
    for (id, address) in gcs_addresses(&run) {
        let (mode, _, _) = vehicle_state(&runtime, &gcs, address);
        assert_eq!(mode, Px4Mode::AutoLand, "vehicle {id}");
    }
    let (landed, _) = flight.ground_with_run_file("land");
    assert_succeeded(&landed, "ground land --run");
    for line in vehicle_lines(&landed) {
        assert!(line.ends_with(": landed") || line.ends_with(": already disarmed"), "{line}");
    }
    stop_leaves_no_orphan(&flight);
}
