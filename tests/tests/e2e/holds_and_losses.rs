//! Disturbances the ground makes or meets in flight, flown by `ground fly` with the
//! vehicles it starts: a hold of one vehicle (`scenarios/paper-two-uav-pause.json`), with
//! re-coordination off and on, and a vehicle killed mid-flight with `on_vehicle_loss`
//! `continue` and `abort` (`scenarios/five-vehicles-one-lost.json`).

use rendezvous_tests::load;
use rendezvous_tests::process::{processes_of, wait_within};
use rendezvous_tests::scratch::{number, read_report, scratch_dir};
use rendezvous_tests::versus_plan::assert_flown_as_planned;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::Duration;

fn repo_file(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(relative)
}

/// A copy of a shipped scenario in `dir` with `edit` applied to its JSON.
fn edited_scenario(dir: &Path, shipped: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let text = std::fs::read_to_string(repo_file(shipped)).unwrap();
    let mut scenario: Value = serde_json::from_str(&text).unwrap();
    edit(&mut scenario);
    let path = dir.join("scenario.json");
    std::fs::write(&path, serde_json::to_string_pretty(&scenario).unwrap()).unwrap();
    path
}

/// `ground fly` at twice real time, holding 1 s at the targets; report and recording in `dir`.
fn ground_fly(dir: &Path, scenario: &Path) -> Command {
    crate::ground_fly::ground_fly(dir, Some(scenario), &["--speed", "2", "--hold-s", "1"])
}

fn fly(dir: &Path, scenario: &Path) -> Value {
    let output = ground_fly(dir, scenario).output().unwrap();
    crate::ground_fly::assert_ran(&output);
    assert!(processes_of(&dir.join("vehicle-under-test")).is_empty(), "vehicles left running");
    read_report(dir)
}

fn vehicle(report: &Value, id: u64) -> &Value {
    report["vehicles"].as_array().unwrap().iter().find(|v| v["id"] == id).unwrap()
}

/// The paper's θ* (docs/planning.md): what the plans end at before any hold. [s]
const PAPER_THETA_STAR_S: f64 = 9.301;
/// The hold of `paper-two-uav-pause.json`: vehicle 2, from 3 s, for 2 s.
const HOLD_AT_S: f64 = 3.0;
const HOLD_S: f64 = 2.0;

#[test]
fn a_held_vehicle_without_recoordination_arrives_its_hold_late() {
    let _light = load::light();
    let dir = scratch_dir("holds", "off");
    let scenario = edited_scenario(&dir, "scenarios/paper-two-uav-pause.json", |s| {
        s["recoordination"] = serde_json::json!({"enabled": false});
    });
    let report = fly(&dir, &scenario);
    assert_eq!(report["ending"], "completed");
    assert!(report["recoordinations"].as_array().unwrap().is_empty());
    // Vehicle 2's plan resumes the hold later: it arrives 2 s after vehicle 1, less the 68 ms
    // by which the paper's plans already enter the arrival radius apart (vehicle 2 later).
    // Measured: 1.935 s; ± 0.15 s for the stop and restart the controller flies.
    let spread_s = number(&report["arrival_spread_s"]);
    assert!((spread_s - (HOLD_S - 0.068)).abs() <= 0.15, "arrival spread {spread_s} s");
    assert!(spread_s > 0.5);
    let held = vehicle(&report, 2);
    assert!(number(&held["arrival_time_s"]) > PAPER_THETA_STAR_S + HOLD_S - 1.0, "{held}");
    let holds = report["holds"].as_array().unwrap();
    assert_eq!(holds.len(), 1);
    assert_eq!(holds[0]["vehicle_id"], 2);
    assert_eq!((number(&holds[0]["at_s"]), number(&holds[0]["end_s"])), (HOLD_AT_S, HOLD_AT_S + HOLD_S));
    // Its plan moved by the hold, vehicle 2 flies it as it does the calm one.
    assert_flown_as_planned("hold, re-coordination off", &report);
    eprintln!(
        "hold, re-coordination off: spread {spread_s:.4} s, RMS {:.4} / {:.4} m",
        number(&vehicle(&report, 1)["tracking_rms_m"]),
        number(&held["tracking_rms_m"])
    );
}

#[test]
fn the_team_recoordinates_around_a_hold_and_arrives_together() {
    let _light = load::light();
    let dir = scratch_dir("holds", "on");
    let report = fly(&dir, &repo_file("scenarios/paper-two-uav-pause.json"));
    assert_eq!(report["ending"], "completed");
    let spread_s = number(&report["arrival_spread_s"]);
    // Against the plans as last re-coordinated, at the hold's end (measured: spread 28.2 and
    // 37.0 ms, the plans' 28 and 30 ms; arrivals at most 2.1 and 7.2 ms off).
    assert_flown_as_planned("hold, re-coordination on", &report);
    let recoordinations = report["recoordinations"].as_array().unwrap();
    // At the hold's start θ* moves by the hold: vehicle 2 goes on at 5 s and needs the 6.3 s
    // its plan had left from 3 s. Measured: 9.301 → 11.301 s.
    let start = &recoordinations[0];
    assert!(start["reason"].as_str().unwrap().contains("hold of vehicle 2"), "{start}");
    assert!((number(&start["at_s"]) - HOLD_AT_S).abs() <= 0.05, "{start}");
    let moved_s = number(&start["theta_star_after_s"]) - number(&start["theta_star_before_s"]);
    assert!((moved_s - HOLD_S).abs() <= 0.05, "{start}");
    // At its end vehicle 2 replans from where it is held.
    let end = recoordinations
        .iter()
        .find(|r| r["reason"].as_str().unwrap().contains("end of the hold of vehicle 2"))
        .expect("a re-coordination at the hold's end");
    let restarted = end["vehicles"].as_array().unwrap().iter().find(|v| v["vehicle_id"] == 2).unwrap();
    assert_eq!(restarted["from_measured_state"], true, "{end}");
    // θ* at the end, measured 11.360 s: the hold and the ETAs' few tens of ms.
    let theta_star_s = number(&report["theta_star_s"]);
    assert!((theta_star_s - (PAPER_THETA_STAR_S + HOLD_S)).abs() <= 0.15, "θ* {theta_star_s}");
    for v in report["vehicles"].as_array().unwrap() {
        assert_eq!(v["status"], "completed", "{v}");
        // Measured 0.18 and 2.03 cm: vehicle 2 stops from 0.5 m/s at once, its braking held
        // to MPC_ACC_HOR (3 m/s²), so it overshoots the held point; 3 cm, half again.
        assert!(number(&v["tracking_rms_m"]) <= 0.03, "{v}");
        assert!(number(&v["final_error_m"]) <= 0.05, "{v}");
    }
    // Where vehicle 2 goes on, its setpoint moves from the held point to where it is, after
    // 2 s of standstill: measured under 0.1 mm; 1 cm, a fifth of the arrival radius.
    let step_m = number(&restarted["setpoint_step_m"]);
    assert!(step_m <= 0.01, "{end}");
    let largest_step_m = recoordinations
        .iter()
        .flat_map(|r| r["vehicles"].as_array().unwrap().iter().map(|v| number(&v["setpoint_step_m"])))
        .fold(0.0, f64::max);
    eprintln!(
        "hold, re-coordination on: setpoint step at the hold's end {step_m:.4} m, largest {largest_step_m:.4} m"
    );
    eprintln!(
        "hold, re-coordination on: spread {spread_s:.4} s, θ* {theta_star_s:.3} s, {} re-coordinations, RMS {:.4} / {:.4} m",
        recoordinations.len(),
        number(&vehicle(&report, 1)["tracking_rms_m"]),
        number(&vehicle(&report, 2)["tracking_rms_m"])
    );
}

/// The vehicle the tests kill: not the first one started, whose loss the paper test covers.
const VICTIM_ID: u64 = 3;
/// Mission time at which it is killed: well before the five plans end (about 7 s). [s]
const KILL_AT_S: f64 = 3.0;

/// Flies `scenario` and kills vehicle [`VICTIM_ID`] [`KILL_AT_S`] into the mission (the
/// ground says when the mission started); the ground's exit status.
fn fly_and_kill(dir: &Path, scenario: &Path) -> ExitStatus {
    let vehicle_binary = dir.join("vehicle-under-test");
    let mut ground = ground_fly(dir, scenario).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let (started, said) = mpsc::channel();
    let stderr = ground.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains("mission started") {
                let _ = started.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    said.recv_timeout(Duration::from_secs(60)).expect("the mission never started");
    // Twice real time: mission seconds are half a wall second.
    std::thread::sleep(Duration::from_secs_f64(KILL_AT_S / 2.0));
    let victim = processes_of(&vehicle_binary)
        .into_iter()
        .find(|pid| {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
            args.windows(2).any(|pair| pair[0] == b"--sysid" && pair[1] == VICTIM_ID.to_string().as_bytes())
        })
        .expect("the victim runs");
    Command::new("kill").args(["-KILL", &victim.to_string()]).status().unwrap();
    let status = wait_within(&mut ground, Duration::from_secs(60), "the ground");
    let stderr = reader.join().unwrap();
    assert!(processes_of(&vehicle_binary).is_empty(), "vehicles left running\n{stderr}");
    status
}

#[test]
fn with_continue_the_others_fly_on_without_a_killed_vehicle_and_arrive_together() {
    let _light = load::light();
    let dir = scratch_dir("losses", "continue");
    let status = fly_and_kill(&dir, &repo_file("scenarios/five-vehicles-one-lost.json"));
    // The flight did not do all it set out to: exit 1.
    assert_eq!(status.code(), Some(1), "{status}");
    let report = read_report(&dir);
    assert_eq!(report["ending"], "lost");
    assert!(report["reason"].as_str().unwrap().contains("vehicle 3 lost"), "{}", report["reason"]);
    let lost = report["lost"].as_array().unwrap();
    assert_eq!(lost.len(), 1);
    assert_eq!(lost[0]["vehicle_id"], VICTIM_ID);
    let victim = vehicle(&report, VICTIM_ID);
    assert_eq!(victim["status"], "lost", "{victim}");
    // Found lost within the 50 ms the ground checks its processes, after the kill: the
    // sleep's wall-clock slack allows 0.5 s more.
    let lost_at_s = number(&victim["lost_at_s"]);
    assert!((KILL_AT_S - 0.1..KILL_AT_S + 0.6).contains(&lost_at_s), "lost at {lost_at_s} s");
    for v in report["vehicles"].as_array().unwrap().iter().filter(|v| v["id"] != VICTIM_ID) {
        assert_eq!(v["status"], "completed", "{v}");
    }
    // The four arrive as last re-coordinated, without vehicle 3.
    let spread_s = number(&report["arrival_spread_s"]);
    // Worst RMS measured 0.29 and 0.41 cm; 3x.
    assert_flown_as_planned("loss, continue", &report).assert_tracking_rms_at_most(0.012);
    // θ* from the four: the CU re-coordinated without vehicle 3.
    let recoordination = report["recoordinations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["reason"].as_str().unwrap().contains("vehicle 3 (listening"))
        .expect("a re-coordination without the lost vehicle");
    let ids: Vec<u64> = recoordination["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["vehicle_id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, vec![1, 2, 4, 5], "{recoordination}");
    let largest_step_m = recoordination["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| number(&v["setpoint_step_m"]))
        .fold(0.0, f64::max);
    eprintln!("loss, continue: largest setpoint step {largest_step_m:.4} m");
    eprintln!(
        "loss, continue: lost at {lost_at_s:.3} s, spread {spread_s:.4} s, θ* {:.3} → {:.3} s",
        number(&recoordination["theta_star_before_s"]),
        number(&recoordination["theta_star_after_s"])
    );
}

#[test]
fn with_abort_a_killed_vehicle_ends_the_mission() {
    let _light = load::light();
    let dir = scratch_dir("losses", "abort");
    let scenario = edited_scenario(&dir, "scenarios/five-vehicles-one-lost.json", |s| {
        s["on_vehicle_loss"] = "abort".into();
    });
    let status = fly_and_kill(&dir, &scenario);
    assert!(!status.success(), "{status}");
    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted");
    assert!(report["lost"].as_array().unwrap().is_empty());
    assert_eq!(vehicle(&report, VICTIM_ID)["status"], "failed");
    for v in report["vehicles"].as_array().unwrap().iter().filter(|v| v["id"] != VICTIM_ID) {
        assert_eq!(v["status"], "aborted", "{v}");
    }
}
