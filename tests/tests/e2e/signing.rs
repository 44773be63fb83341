//! MAVLink 2 signing end to end (docs/interop.md item 20): `vehicle --signing-key` attacked by
//! pymavlink (its signing is the second implementation: `tests/interop/signing_attacker.py`),
//! SETUP_SIGNING at run time, the vehicle's counters of refused frames, and the signed
//! ground flying the paper's scenario.

use mavlink::dialects::common::{MavCmd, MavResult};
use rendezvous_common::link::{LinkConfig, MavLink};
use rendezvous_common::proto::command::CommandAck;
use rendezvous_common::signing::{SharedSigning, SigningKey};
use rendezvous_ground::link::{self, GROUND_COMPONENT_ID, GROUND_SYSTEM_ID};
use rendezvous_tests::gcs::runtime;
use rendezvous_tests::load;
use rendezvous_tests::process::{binary, fly_and_report};
use rendezvous_tests::python;
use rendezvous_tests::scratch::scratch_dir;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

const SCRIPT_TIMEOUT: Duration = Duration::from_secs(120);
/// The attack group flies at twice real time; the script scales its waits.
const SPEED: &str = "2";

/// A fresh random key as a user would make one (`openssl rand -hex 32 > FILE`), in a file.
fn key_file(dir: &Path) -> (PathBuf, String) {
    let mut bytes = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes))
        .expect("random bytes");
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let path = dir.join("signing.key");
    // Whitespace is tolerated: two lines of 32 digits.
    std::fs::write(&path, format!("{}\n{}\n", &hex[..32], &hex[32..])).unwrap();
    (path, hex)
}

/// A vehicle whose whole stdout is kept: the ready line first, the stopped line at exit.
struct Vehicle {
    child: Child,
    lines: mpsc::Receiver<String>,
    gcs: SocketAddr,
    api: SocketAddr,
    system_id: u8,
}

impl Vehicle {
    fn spawn(extra: &[&str]) -> Vehicle {
        let mut child = Command::new(binary("vehicle"))
            .args(["--bind-ip", "127.0.0.1", "--gcs-port", "0", "--api-port", "0"])
            .args(["--gcs-target", "none", "--api-target", "none"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the vehicle starts");
        let stdout = child.stdout.take().unwrap();
        let (sender, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = sender.send(line);
            }
        });
        let ready: Value = match lines.recv_timeout(Duration::from_secs(20)) {
            Ok(line) => serde_json::from_str(&line).unwrap_or_else(|e| panic!("{line:?}: {e}")),
            Err(e) => {
                let _ = child.kill();
                panic!("the vehicle did not say ready: {e}");
            }
        };
        assert_eq!(ready["event"], "ready", "{ready}");
        Vehicle {
            gcs: ready["links"]["gcs"].as_str().unwrap().parse().unwrap(),
            api: ready["links"]["api"].as_str().unwrap().parse().unwrap(),
            system_id: ready["system_id"].as_u64().unwrap() as u8,
            child,
            lines,
        }
    }

    /// SIGTERM, then the `{"event":"stopped",...}` line it prints on the way out.
    fn stop(mut self) -> Value {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let status = self.child.wait().unwrap();
        assert!(status.success(), "the vehicle exits cleanly on SIGTERM: {status}");
        // Every line up to the end of its stdout (the reader thread ends there).
        let mut lines = Vec::new();
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(5)) {
            lines.push(line);
        }
        let stopped = lines.iter().rev().find_map(|l| serde_json::from_str::<Value>(l).ok());
        let stopped = stopped.unwrap_or_else(|| panic!("no stopped line in {lines:?}"));
        assert_eq!(stopped["event"], "stopped", "{stopped}");
        stopped
    }
}

impl Drop for Vehicle {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs one group of the attacker script (with pymavlink's venv, or MAVProxy's for the
/// `mavproxy` group); returns its `sent` line after asserting every check passed.
fn run_attacker(vehicle: &Vehicle, key_hex: &str, group: &str, extra: &[&str]) -> Value {
    let env = if group == "mavproxy" { python::mavproxy() } else { python::pymavlink() };
    let args: Vec<String> = [
        "--gcs",
        &vehicle.gcs.to_string(),
        "--sysid",
        &vehicle.system_id.to_string(),
        "--key",
        key_hex,
        "--group",
        group,
        "--speed",
        SPEED,
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect();
    let run = env.run_script("signing_attacker.py", &args, SCRIPT_TIMEOUT);
    let lines = run.json_lines();
    let failed: Vec<&Value> = lines.iter().filter(|l| l.get("ok").is_some_and(|ok| ok != true)).collect();
    assert!(
        failed.is_empty() && lines.iter().any(|l| l.get("ok").is_some()),
        "group {group}: failed checks:\n{}\n--- stdout ---\n{}\n--- stderr ---\n{}",
        failed.iter().map(|l| l.to_string()).collect::<Vec<_>>().join("\n"),
        run.stdout,
        run.stderr
    );
    run.assert_success(&format!("signing_attacker.py --group {group}"));
    eprintln!(
        "signing group {group}: {} checks passed in {:.1} s",
        lines.len() - 1,
        run.elapsed.as_secs_f64()
    );
    lines.into_iter().find_map(|l| l.get("sent").cloned()).expect("a sent line")
}

/// A flying vehicle with a key: pymavlink with the key arms, takes off, holds in OFFBOARD and
/// sets a parameter; unsigned and wrongly signed ARM, DISARM, DO_SET_MODE, PARAM_SET and
/// setpoints, a replayed captured frame and a two-minute-old frame of a new stream change
/// nothing, their senders hear nothing, and every one is counted by its reason.
#[test]
fn a_signed_vehicle_obeys_only_its_key() {
    let _light = load::light();
    let dir = scratch_dir("signing", "attacks");
    let (key_path, key_hex) = key_file(&dir);
    let vehicle = Vehicle::spawn(&["--speed", SPEED, "--signing-key", key_path.to_str().unwrap()]);
    let sent = run_attacker(&vehicle, &key_hex, "attacks", &[]);
    let stopped = vehicle.stop();
    assert_eq!(stopped["signing"], true, "{stopped}");
    let refused = &stopped["links"]["gcs"]["refused"];
    for reason in ["unsigned", "bad_signature", "replayed", "stale_new_stream"] {
        assert!(sent[reason].as_u64().unwrap() > 0, "the script sent some {reason}: {sent}");
        assert_eq!(refused[reason], sent[reason], "{reason}: vehicle counted {stopped}, script sent {sent}");
    }
    assert!(stopped["links"]["gcs"]["accepted_signed"].as_u64().unwrap() > 20, "{stopped}");
    // Nothing reached the other link.
    assert_eq!(stopped["links"]["api"]["datagrams_received"], 0, "{stopped}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A vehicle without a key takes one from an unsigned SETUP_SIGNING, then refuses unsigned
/// frames (another SETUP_SIGNING among them), obeys the key, and a signed all-zero key turns
/// signing off again.
#[test]
fn setup_signing_sets_and_clears_the_key_at_run_time() {
    let _light = load::light();
    let dir = scratch_dir("signing", "setup");
    let (_, key_hex) = key_file(&dir);
    let vehicle = Vehicle::spawn(&["--speed", SPEED]);
    let sent = run_attacker(&vehicle, &key_hex, "setup_signing", &[]);
    let stopped = vehicle.stop();
    assert_eq!(stopped["signing"], false, "signing is off at the end: {stopped}");
    assert_eq!(stopped["links"]["gcs"]["refused"]["unsigned"], sent["unsigned"], "{stopped} {sent}");
    std::fs::remove_dir_all(&dir).ok();
}

/// MAVProxy connects to a signed vehicle as its signing module says: the key file holds the
/// SHA-256 of a passphrase (`printf %s PHRASE | sha256sum`), MAVProxy gets `signing key
/// PHRASE`; before that it hears nothing, after it arms and disarms the vehicle.
#[test]
fn mavproxy_flies_a_signed_vehicle_with_its_passphrase() {
    let _light = load::light();
    let dir = scratch_dir("signing", "mavproxy");
    let passphrase = format!("rendezvous-{}", std::process::id());
    // The key file as a user makes it (the script checks it against Python's hashlib).
    let mut sha256sum =
        Command::new("sha256sum").stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    std::io::Write::write_all(&mut sha256sum.stdin.take().unwrap(), passphrase.as_bytes()).unwrap();
    let digest = sha256sum.wait_with_output().unwrap();
    let key_hex = String::from_utf8(digest.stdout).unwrap()[..64].to_owned();
    let key_path = dir.join("passphrase.key");
    std::fs::write(&key_path, &key_hex).unwrap();
    let vehicle = Vehicle::spawn(&["--speed", SPEED, "--signing-key", key_path.to_str().unwrap()]);
    run_attacker(&vehicle, &key_hex, "mavproxy", &["--passphrase", &passphrase]);
    let stopped = vehicle.stop();
    assert!(stopped["links"]["gcs"]["refused"]["unsigned"].as_u64().unwrap() > 0, "{stopped}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_key_file_is_refused_by_name() {
    let _light = load::light();
    let dir = scratch_dir("signing", "bad-key");
    let path = dir.join("short.key");
    std::fs::write(&path, "00ff").unwrap();
    for (program, args) in
        [("vehicle", vec![]), ("ground", vec!["fly", "--free-ports"]), ("ground", vec!["land", "--attach"])]
    {
        let output = Command::new(binary(program))
            .args(&args)
            .arg("--signing-key")
            .arg(&path)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{program}: {stderr}");
        assert!(
            stderr.contains("short.key") && stderr.contains("64 hex digits") && !stderr.contains("00ff"),
            "{program}: {stderr}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `ground fly --signing-key` flies the paper's scenario as it does unsigned: the vehicles
/// it starts get the key, and since both sides refuse unsigned frames, a completed flight
/// means every frame both ways was signed with it.
#[test]
fn the_signed_ground_flies_the_papers_scenario() {
    let _light = load::light();
    let dir = scratch_dir("signing", "fly");
    let (key_path, _) = key_file(&dir);
    let mut ground = Command::new(binary("ground"));
    ground
        .args(["fly", "--free-ports", "--gcs-target", "none", "--speed", "2", "--hold-s", "1"])
        // Beside other tests: a starved ground only warns (see `ground_fly::ground_fly`).
        .args(["--on-overload", "warn"])
        .arg("--vehicle-bin")
        .arg(binary("vehicle"))
        .arg("--signing-key")
        .arg(&key_path);
    let report = fly_and_report(ground, &dir);
    assert_eq!(report["ending"], "completed", "{report}");
    // Worst RMS measured 0.30 and 0.21 cm; 3x.
    rendezvous_tests::versus_plan::assert_flown_as_planned("signed", &report)
        .assert_tracking_rms_at_most(0.009);
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed", "{vehicle}");
        assert!(vehicle["final_error_m"].as_f64().unwrap() <= 0.05, "{vehicle}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Arms `vehicle` and takes it off with signed commands from a link holding `key`.
async fn signed_takeoff(key: &SigningKey, vehicle: &Vehicle) {
    let bind: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let signed = MavLink::bind(LinkConfig::new(bind, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID))
        .await
        .unwrap()
        .with_signing(SharedSigning::new(Some(key.clone())), 5);
    let nan = f32::NAN;
    for (command, params) in [
        (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        (MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, nan, nan, nan, nan]),
    ] {
        let command = command as u16;
        signed.send_to(vehicle.gcs, &link::command(vehicle.system_id, command, 0, params)).await.unwrap();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
        let ack = loop {
            let received = tokio::time::timeout_at(deadline, signed.recv()).await.expect("an ACK").unwrap();
            if let Some(ack) = received
                .frames
                .iter()
                .find_map(|f| CommandAck::from_frame(f).filter(|a| a.command == command))
            {
                break ack;
            }
        };
        assert_eq!(
            ack.result,
            MavResult::MAV_RESULT_ACCEPTED as u8,
            "command {command} to vehicle {}",
            vehicle.system_id
        );
    }
}

/// `ground land --attach --signing-key` lands signed vehicles in the air; without the key its
/// NAV_LAND is refused and it gives up, naming them.
#[test]
fn ground_land_needs_the_key_of_signed_vehicles() {
    let _light = load::light();
    let dir = scratch_dir("signing", "land");
    let (key_path, key_hex) = key_file(&dir);
    let key = SigningKey::from_hex(&key_hex).unwrap();
    let key_arg = key_path.to_str().unwrap();
    let vehicles: Vec<Vehicle> = (1..=2)
        .map(|id| {
            let id = id.to_string();
            Vehicle::spawn(&[
                "--sysid",
                &id,
                "--spawn",
                &format!("{id},0,0"),
                "--speed",
                SPEED,
                "--signing-key",
                key_arg,
            ])
        })
        .collect();
    let runtime = runtime();
    for vehicle in &vehicles {
        runtime.block_on(signed_takeoff(&key, vehicle));
    }
    // Up at MIS_TAKEOFF_ALT (2.5 m) within 3 s of sim time.
    std::thread::sleep(Duration::from_secs(3));
    let land = |extra: &[&str], timeout_s: &str| {
        let mut command = Command::new(binary("ground"));
        command.args(["land", "--attach", "--timeout-s", timeout_s]);
        for vehicle in &vehicles {
            command.args(["--listen", "127.0.0.1:0", "--vehicle-addr", &vehicle.api.to_string()]);
        }
        command.args(extra).stdin(Stdio::null()).output().unwrap()
    };
    let unsigned = land(&[], "3");
    let stderr = String::from_utf8_lossy(&unsigned.stderr);
    assert!(!unsigned.status.success(), "landing without the key must fail: {stderr}");
    let signed = land(&["--signing-key", key_arg], "30");
    let stdout = String::from_utf8_lossy(&signed.stdout);
    assert!(signed.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&signed.stderr));
    assert!(stdout.contains("vehicle 1: landed") && stdout.contains("vehicle 2: landed"), "{stdout}");
    for vehicle in vehicles {
        let stopped = vehicle.stop();
        assert!(stopped["links"]["api"]["refused"]["unsigned"].as_u64().unwrap() > 0, "{stopped}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
