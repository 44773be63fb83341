//! The Rerun recording of the paper's flight, read back by the Rerun CLI of the crate's version
//! (`rendezvous_tests::rerun_cli`). The flight is synthetic: the coordinated plans of
//! `Scenario::paper()` flown with a known offset, sampled at 50 Hz.

use nalgebra::{UnitQuaternion, Vector3};
use rendezvous_ground::mission::flight_log::{FlightLog, TrackSample, VehicleOutcome};
use rendezvous_ground::output::recording::{
    FLUSH_TIMEOUT, LiveViewer, Recorder, TRACK_PERIOD_S, entity_paths,
};
use rendezvous_ground::planning::plan::FlatState;
use rendezvous_ground::planning::team::{TeamPlan, plan_team};
use rendezvous_ground::scenario::Scenario;
use rendezvous_tests::rerun_cli::{chunks, rerun_cli, rows_with, run, scalar_rows, text};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The flown position is the plan's plus this. [m]
const OFFSET_M: [f64; 3] = [0.05, -0.02, 0.03];
const SAMPLE_RATE_HZ: f64 = 50.0;
/// Samples continue this long after the plan ends (hovering at the target). [s]
const HOVER_S: f64 = 1.0;

/// The paper's coordinated plans flown with `OFFSET_M`, 50 Hz, attitude on every other sample.
fn synthetic_flight(team: &TeamPlan) -> FlightLog {
    let offset = Vector3::from(OFFSET_M);
    let mut log = FlightLog::of_team("paper-two-uav", team);
    for (v, vehicle) in team.vehicles.iter().zip(&mut log.vehicles) {
        let plan = &v.coordinated;
        let n = ((plan.total_time_s() + HOVER_S) * SAMPLE_RATE_HZ).floor() as usize;
        let samples = (0..=n)
            .map(|k| {
                let t = k as f64 / SAMPLE_RATE_HZ;
                let planned = plan.eval(t);
                TrackSample {
                    mission_time_s: t,
                    position_m: planned.position_m + offset,
                    velocity_mps: planned.velocity_mps,
                    attitude: (k % 2 == 0)
                        .then(|| UnitQuaternion::from_euler_angles(0.0, 0.0, planned.yaw_rad)),
                }
            })
            .collect();
        vehicle.samples = samples;
        vehicle.outcome = VehicleOutcome::Completed;
    }
    log
}

/// `rerun rrd verify`, then the layout, the row counts and some values.
fn check(cli: &Path, rrd: &Path, expected: &[String], flight: &FlightLog) {
    let verified = run(Command::new(cli).args(["rrd", "verify"]).arg(rrd), "rerun rrd verify");
    assert!(
        verified.status.success(),
        "rerun rrd verify {} failed:\n{}{}",
        rrd.display(),
        text(&verified.stdout),
        text(&verified.stderr)
    );
    let chunks = chunks(cli, rrd);
    let found: BTreeSet<&str> = chunks.iter().map(|c| c.entity.as_str()).collect();
    let missing: Vec<&String> = expected.iter().filter(|p| !found.contains(p.as_str())).collect();
    assert!(missing.is_empty(), "{} lacks {missing:?}; it has {found:?}", rrd.display());
    let rd = rrd.display();
    assert_eq!(rows_with(&chunks, "world", "ViewCoordinates:xyz"), 1, "{rd}");
    assert_eq!(rows_with(&chunks, "world/target", "Points3D:positions"), 1, "{rd}");

    let offset = Vector3::from(OFFSET_M);
    for v in &flight.vehicles {
        let id = v.vehicle_id;
        let n = v.samples.len();
        for quantity in ["position", "velocity"] {
            for axis in ["x", "y", "z"] {
                for kind in ["planned", "flown"] {
                    let entity = format!("plots/{id}/{quantity}/{axis}/{kind}");
                    assert_eq!(rows_with(&chunks, &entity, "Scalars:scalars"), n, "{rd}: {entity}");
                    assert_eq!(rows_with(&chunks, &entity, "SeriesLines:names"), 1, "{rd}: {entity}");
                }
            }
        }
        assert_eq!(rows_with(&chunks, &format!("plots/{id}/tracking_error"), "Scalars:scalars"), n, "{rd}");
        // Every sample and the start pose at mission time 0.
        assert_eq!(
            rows_with(&chunks, &format!("world/vehicle/{id}"), "Transform3D:translation"),
            n + 1,
            "{rd}"
        );
        assert_eq!(rows_with(&chunks, &format!("world/vehicle/{id}"), "Boxes3D:half_sizes"), 1, "{rd}");
        assert_eq!(rows_with(&chunks, &format!("world/plan/{id}"), "LineStrips3D:strips"), 1, "{rd}");
        assert_eq!(rows_with(&chunks, &format!("world/waypoints/{id}"), "Points3D:positions"), 1, "{rd}");
        // The flown path every 0.5 s and at the last sample.
        let span_s = v.samples[n - 1].mission_time_s - v.samples[0].mission_time_s;
        let strips = rows_with(&chunks, &format!("world/track/{id}"), "LineStrips3D:strips");
        let periods = (span_s / TRACK_PERIOD_S + 1e-9).floor() as usize;
        assert!((periods + 1..=periods + 2).contains(&strips), "{rd}: {strips} strips over {span_s} s");

        let errors = scalar_rows(cli, rrd, &format!("plots/{id}/tracking_error"));
        assert_eq!(errors.len(), n, "{rd}");
        assert!(
            errors.iter().all(|(_, e)| e.len() == 1 && (e[0] - offset.norm()).abs() < 1e-9),
            "{rd}: {errors:?}"
        );
        assert!((errors[0].0 - v.samples[0].mission_time_s).abs() < 1e-9, "{rd}");
        assert!((errors[n - 1].0 - v.samples[n - 1].mission_time_s).abs() < 1e-9, "{rd}");
        let planned = scalar_rows(cli, rrd, &format!("plots/{id}/position/z/planned"));
        let flown = scalar_rows(cli, rrd, &format!("plots/{id}/position/z/flown"));
        for ((tp, p), (tf, f)) in planned.iter().zip(&flown) {
            assert!(tp == tf && (f[0] - p[0] - OFFSET_M[2]).abs() < 1e-9, "{rd}: z at {tp} s");
        }
    }
    let theta_i = scalar_rows(cli, rrd, "plots/coordination/theta_i");
    let thetas: Vec<f64> = flight.vehicles.iter().map(|v| v.theta_s).collect();
    assert_eq!(theta_i.len(), 2, "{rd}: {theta_i:?}");
    assert!(theta_i.iter().all(|(_, values)| values == &thetas), "{rd}: {theta_i:?} vs {thetas:?}");
    let theta_star = scalar_rows(cli, rrd, "plots/coordination/theta_star");
    let expected_star = flight.theta_star_s.unwrap();
    assert!(
        theta_star.len() == 2 && theta_star.iter().all(|(_, v)| v == &[expected_star]),
        "{rd}: {theta_star:?}"
    );
}

#[test]
fn paper_flight_recording_verifies_with_the_rerun_cli_and_has_every_entity() {
    let cli = rerun_cli();
    let started = Instant::now();

    let team = plan_team(&Scenario::paper()).unwrap();
    let flight = synthetic_flight(&team);
    let ids: Vec<u8> = flight.vehicles.iter().map(|v| v.vehicle_id).collect();
    assert_eq!(ids, [1, 2]);
    let expected = entity_paths(&ids, true);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("rerun_recording");
    let _ = std::fs::remove_dir_all(&dir);

    // After the fact: the whole log at once (a folder that does not exist yet).
    let batch = dir.join("batch").join("paper.rrd");
    let t = Instant::now();
    let mut recorder = Recorder::to_file(&batch).unwrap();
    recorder.log_flight(&flight).unwrap();
    let batch_log_time = t.elapsed();
    recorder.finish().unwrap();
    let batch_time = t.elapsed();

    // Live: the plan first, then the samples as they would come, interleaved by time.
    let live = dir.join("live.rrd");
    let mut recorder = Recorder::to_file(&live).unwrap();
    recorder.log_scenario(&team).unwrap();
    let mut samples: Vec<(u8, &TrackSample, FlatState)> = flight
        .vehicles
        .iter()
        .flat_map(|v| v.samples.iter().map(move |s| (v.vehicle_id, s, v.planned(s.mission_time_s))))
        .collect();
    samples.sort_by(|a, b| a.1.mission_time_s.total_cmp(&b.1.mission_time_s));
    let t = Instant::now();
    for (vehicle_id, sample, planned) in &samples {
        recorder.log_sample(*vehicle_id, sample, planned).unwrap();
    }
    let per_sample = t.elapsed() / samples.len() as u32;
    let t = Instant::now();
    recorder.finish().unwrap();
    let live_finish = t.elapsed();

    // Dropped without finish (an early return, a panic unwinding): still a complete file.
    let dropped = dir.join("dropped.rrd");
    {
        let mut recorder = Recorder::to_file(&dropped).unwrap();
        recorder.log_flight(&flight).unwrap();
    }

    let write_time = started.elapsed();
    for rrd in [&batch, &live, &dropped] {
        check(&cli, rrd, &expected, &flight);
    }
    // The same data both ways; live has more, smaller chunks.
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    let (batch_size, live_size) = (size(&batch), size(&live));
    assert!(batch_size < 1_000_000 && live_size < 2 * batch_size, "batch {batch_size} B, live {live_size} B");
    eprintln!(
        "paper recording: {} samples, batch {batch_size} B written in {batch_time:?} ({batch_log_time:?} logging), live {live_size} \
         B at {per_sample:?} per sample + {live_finish:?} finish; writing {write_time:?}, with verification {:?}",
        samples.len(),
        started.elapsed()
    );
}

#[test]
fn a_viewer_that_is_not_there_does_not_spoil_the_file() {
    let cli = rerun_cli();
    let team = plan_team(&Scenario::paper()).unwrap();
    let flight = synthetic_flight(&team);
    let ids: Vec<u8> = flight.vehicles.iter().map(|v| v.vehicle_id).collect();
    let rrd = Path::new(env!("CARGO_TARGET_TMPDIR")).join("rerun_recording_no_viewer").join("paper.rrd");
    // A port nothing listens on.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let mut recorder = Recorder::open(Some(&rrd), Some(&LiveViewer::Connect(url.clone()))).unwrap();
    recorder.log_flight(&flight).unwrap();
    let start = Instant::now();
    let err = recorder.finish().unwrap_err().to_string();
    let waited = start.elapsed();
    assert!(err.contains(&url) && err.contains(&*rrd.to_string_lossy()), "{err}");
    assert!(waited < FLUSH_TIMEOUT + Duration::from_secs(3), "finish took {waited:?}");
    check(&cli, &rrd, &entity_paths(&ids, true), &flight);
    eprintln!("no viewer: {err} (after {waited:?})");
}
