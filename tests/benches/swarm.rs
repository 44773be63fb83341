//! Swarm benchmark: `ground fly` with N spawned `vehicle` processes at real time over
//! loopback UDP, for generated ring scenarios; then the paper's scenario at rising
//! `--speed`. Prints markdown tables.
//!
//! ```sh
//! cargo bench -p rendezvous-tests --bench swarm                 # N = 10, 50, 100 and speeds
//! cargo bench -p rendezvous-tests --bench swarm -- swarm 10 20   # only these swarm sizes
//! cargo bench -p rendezvous-tests --bench swarm -- speed 5 10    # only these speed factors
//! ```
//!
//! Columns of the swarm table, from `ground fly --report` (every measure defined there):
//! load is the 1-minute load average before the run; vehicle CPU is utime + stime of each
//! vehicle process from /proc over its life, per wall second (mean and worst); telemetry is
//! the delivered rate of every default stream of every vehicle against its configured rate
//! (the share within 10 % and the worst); ground socket drops are the datagrams the kernel
//! dropped at the ground's sockets for want of receive buffer (/proc/net/udp); setpoints are sent per second of flight (lowest
//! vehicle); latency is from sending a setpoint to receiving the first LOCAL_POSITION_NED
//! computed after it (mean over vehicles, worst p95); spread is the arrival spread (and the
//! plans' own); |Δ arrival| is the largest difference between a vehicle's arrival and its
//! plan's; RMS and final are the worst vehicle's.

use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use rendezvous_tests::process::{binary, private_copy, ring_scenario};
use rendezvous_tests::scratch::scratch_dir;
use rendezvous_vehicle::telemetry::DEFAULT_RATES_HZ;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

const SWARM_SIZES: [usize; 3] = [10, 50, 100];
const SPEED_FACTORS: [f64; 8] = [1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 50.0];
const RING_SEED: u64 = 1;
/// The paper's bounds (mission time): arrival spread, tracking RMS, final error. [s], [m], [m]
const MAX_SPREAD_S: f64 = 0.1;
const MAX_RMS_M: f64 = 0.02;
const MAX_FINAL_M: f64 = 0.05;

fn main() {
    // cargo passes `--bench`; anything else selects what to run.
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let (sizes, speeds): (Vec<usize>, Vec<f64>) = match args.first().map(String::as_str) {
        Some("swarm") => (args[1..].iter().map(|a| a.parse().expect("a swarm size")).collect(), Vec::new()),
        Some("speed") => (Vec::new(), args[1..].iter().map(|a| a.parse().expect("a speed factor")).collect()),
        Some(other) => panic!("unknown selection {other:?}: use `swarm N...` or `speed K...`"),
        None => (SWARM_SIZES.to_vec(), SPEED_FACTORS.to_vec()),
    };
    build_binaries();
    let dir = scratch_dir("swarm", "bench");
    let vehicle = private_copy("vehicle", &dir, "vehicle-under-bench");
    println!("machine: {} cores, {}", cores(), profile());
    if !sizes.is_empty() {
        swarm_table(&dir, &vehicle, &sizes);
    }
    if !speeds.is_empty() {
        speed_table(&dir, &vehicle, &speeds);
    }
}

/// The binaries of this profile, fresh: `cargo bench` builds only the bench itself.
fn build_binaries() {
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    build.args([
        "build",
        "-p",
        "rendezvous-ground",
        "-p",
        "rendezvous-vehicle",
        "--bin",
        "ground",
        "--bin",
        "vehicle",
    ]);
    if profile() == "release" {
        build.arg("--release");
    }
    assert!(build.status().expect("cargo runs").success(), "building ground and vehicle failed");
}

fn profile() -> String {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).and_then(Path::file_name);
    dir.map_or("unknown".into(), |d| d.to_string_lossy().into_owned())
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|text| text.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Runs `ground fly` and returns its report and wall time; a flight that did not complete
/// still has a report.
fn fly(dir: &Path, vehicle: &Path, scenario: Option<&Path>, extra: &[&str]) -> (Value, f64) {
    let report = dir.join("report.json");
    let _ = std::fs::remove_file(&report);
    let mut command = Command::new(binary("ground"));
    command.arg("fly");
    if let Some(scenario) = scenario {
        command.arg(scenario);
    }
    command
        .args(["--free-ports", "--gcs-target", "none", "--hold-s", "1"])
        // Measured as flown, overloaded or not (the report's `overload` says when).
        .args(["--on-overload", "warn"])
        .arg("--vehicle-bin")
        .arg(vehicle)
        .arg("--report")
        .arg(&report)
        .arg("--rrd")
        .arg(dir.join("flight.rrd"))
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let started = Instant::now();
    let status = command.status().expect("ground runs");
    let wall_s = started.elapsed().as_secs_f64();
    let text = std::fs::read_to_string(&report)
        .unwrap_or_else(|err| panic!("ground fly ({status}) wrote no report {}: {err}", report.display()));
    (serde_json::from_str(&text).expect("the report is JSON"), wall_s)
}

fn number(value: &Value) -> Option<f64> {
    value.as_f64()
}

fn vehicles(report: &Value) -> &[Value] {
    report["vehicles"].as_array().map_or(&[], Vec::as_slice)
}

/// The worst over vehicles of `measure`, by `worse`.
fn worst(report: &Value, measure: impl Fn(&Value) -> Option<f64>, worse: fn(f64, f64) -> f64) -> Option<f64> {
    vehicles(report).iter().filter_map(measure).reduce(worse)
}

fn mean(report: &Value, measure: impl Fn(&Value) -> Option<f64>) -> Option<f64> {
    let values: Vec<f64> = vehicles(report).iter().filter_map(measure).collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

fn show(value: Option<f64>, scale: f64, decimals: usize) -> String {
    value.map_or("-".into(), |v| format!("{:.decimals$}", v * scale))
}

/// Every default stream of every vehicle, delivered against configured: the share within
/// 10 % and the worst ratio with its stream's name.
fn telemetry(report: &Value) -> (f64, f64, String) {
    let (mut within, mut total) = (0usize, 0usize);
    let (mut worst_ratio, mut worst_name) = (f64::INFINITY, String::from("-"));
    for v in vehicles(report) {
        for (message_id, rate_hz) in DEFAULT_RATES_HZ {
            let name = MavMessage::default_message_from_id(message_id).map_or("?", |m| m.message_name());
            let delivered = v["telemetry_hz"][name].as_f64().unwrap_or(0.0);
            let ratio = delivered / rate_hz;
            total += 1;
            if (ratio - 1.0).abs() <= 0.1 {
                within += 1;
            }
            if (ratio - 1.0).abs() > (worst_ratio - 1.0).abs() || worst_ratio.is_infinite() {
                (worst_ratio, worst_name) = (ratio, name.to_owned());
            }
        }
    }
    (within as f64 / total.max(1) as f64, worst_ratio, worst_name)
}

fn arrival_error_s(report: &Value) -> Option<f64> {
    worst(
        report,
        |v| Some((number(&v["arrival_time_s"])? - number(&v["planned_arrival_time_s"])?).abs()),
        f64::max,
    )
}

fn swarm_table(dir: &Path, vehicle: &Path, sizes: &[usize]) {
    println!();
    println!("### `ground fly` with N vehicle processes at real time (ring scenarios, seed {RING_SEED})");
    println!();
    println!(
        "| N | load | ending | vehicle CPU % mean / max | ground CPU % | ground socket drops | telemetry within 10 % | worst stream | setpoints Hz (lowest) | latency ms mean / p95 | spread ms (planned) | max \\|Δ arrival\\| ms | RMS cm (max) | final cm (max) | first setpoint s | wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &n in sizes {
        let scenario: PathBuf = dir.join(format!("ring-{n}.json"));
        ring_scenario(n, RING_SEED, &scenario);
        let load = load_average();
        let (report, wall_s) = fly(dir, vehicle, Some(&scenario), &[]);
        let cpu = |v: &Value| Some(number(&v["cpu"]["cpu_s"])? / number(&v["cpu"]["wall_s"])?);
        let ground_cpu = number(&report["ground_cpu"]["cpu_s"])
            .zip(number(&report["ground_cpu"]["wall_s"]))
            .map(|(cpu, wall)| cpu / wall);
        let (within, worst_ratio, worst_name) = telemetry(&report);
        println!(
            "| {n} | {load:.2} | {} | {} / {} | {} | {} | {:.1} % | {worst_name} at {:.0} % | {} | {} / {} | {} ({}) | {} | {} | {} | {} | {wall_s:.1} |",
            report["ending"].as_str().unwrap_or("?"),
            show(mean(&report, cpu), 100.0, 2),
            show(worst(&report, cpu, f64::max), 100.0, 2),
            show(ground_cpu, 100.0, 1),
            show(number(&report["ground_socket_drops"]), 1.0, 0),
            within * 100.0,
            worst_ratio * 100.0,
            show(worst(&report, |v| number(&v["setpoint_hz"]), f64::min), 1.0, 1),
            show(mean(&report, |v| number(&v["setpoint_latency"]["mean_s"])), 1000.0, 1),
            show(worst(&report, |v| number(&v["setpoint_latency"]["p95_s"]), f64::max), 1000.0, 1),
            show(number(&report["arrival_spread_s"]), 1000.0, 1),
            show(number(&report["planned_arrival_spread_s"]), 1000.0, 1),
            show(arrival_error_s(&report), 1000.0, 1),
            show(worst(&report, |v| number(&v["tracking_rms_m"]), f64::max), 100.0, 2),
            show(worst(&report, |v| number(&v["final_error_m"]), f64::max), 100.0, 2),
            show(number(&report["time_to_first_setpoint_s"]), 1.0, 2),
        );
    }
}

fn speed_table(dir: &Path, vehicle: &Path, speeds: &[f64]) {
    println!();
    println!(
        "### The paper's scenario at `--speed K` (bounds in mission time: spread ≤ 100 ms, RMS ≤ 2 cm, final ≤ 5 cm)"
    );
    println!();
    println!(
        "| K | load | ending | spread ms | RMS cm (max) | final cm (max) | setpoints Hz (lowest) | LOCAL_POSITION_NED Hz (lowest) | within bounds | wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut fastest: Option<(f64, f64)> = None;
    for &speed in speeds {
        let load = load_average();
        let (report, wall_s) = fly(dir, vehicle, None, &["--speed", &speed.to_string()]);
        let spread = number(&report["arrival_spread_s"]);
        let rms = worst(&report, |v| number(&v["tracking_rms_m"]), f64::max);
        let last = worst(&report, |v| number(&v["final_error_m"]), f64::max);
        let ok = report["ending"] == "completed"
            && spread.is_some_and(|s| s <= MAX_SPREAD_S)
            && rms.is_some_and(|r| r <= MAX_RMS_M)
            && last.is_some_and(|f| f <= MAX_FINAL_M);
        if ok && fastest.is_none_or(|(k, _)| speed > k) {
            fastest = Some((speed, wall_s));
        }
        println!(
            "| {speed} | {load:.2} | {} | {} | {} | {} | {} | {} | {} | {wall_s:.1} |",
            report["ending"].as_str().unwrap_or("?"),
            show(spread, 1000.0, 1),
            show(rms, 100.0, 2),
            show(last, 100.0, 2),
            show(worst(&report, |v| number(&v["setpoint_hz"]), f64::min), 1.0, 1),
            show(worst(&report, |v| number(&v["telemetry_hz"]["LOCAL_POSITION_NED"]), f64::min), 1.0, 1),
            if ok { "yes" } else { "no" },
        );
    }
    if let Some((speed, wall_s)) = fastest {
        println!();
        println!("fastest within bounds: --speed {speed}, the paper's flight in {wall_s:.1} s of wall time");
    }
}
