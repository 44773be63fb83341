//! The trajectory planner (TP) on the problems the rotorpy peer solves (`bench/problems.json`,
//! written by `bench/peer/make_problems.py`), with rotorpy's conventions: uniform time
//! allocation at `v_avg`, order 7, velocity, acceleration and jerk zero at both ends
//! ([`EndState::rest_with_zero_jerk`]), continuity through snap (4). Times the fast path and
//! Clarabel, and writes what both solved (segment times, snap costs, waypoint errors) to
//! `target/bench/ours.json` (or `$RENDEZVOUS_BENCH_OURS`) so that `bench/report.py` can check
//! that rotorpy and we solved the same problem before it compares times.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use rendezvous_ground::planning::plan::{EndState, PlanRequest, Solver, Trajectory, plan_with, time_alloc};
use serde::Deserialize;
use serde_json::{Value, json};
use std::hint::black_box;
use std::path::PathBuf;

#[derive(Deserialize)]
struct ProblemSet {
    problems: Vec<Problem>,
}

#[derive(Deserialize)]
struct Problem {
    name: String,
    /// [m]
    waypoints: Vec<[f64; 3]>,
    /// [m/s]
    v_avg: f64,
}

fn workspace_root() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    root.canonicalize().unwrap_or(root)
}

fn problems_path() -> PathBuf {
    std::env::var_os("RENDEZVOUS_BENCH_PROBLEMS")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("bench/problems.json"))
}

fn ours_path() -> PathBuf {
    std::env::var_os("RENDEZVOUS_BENCH_OURS")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target/bench/ours.json"))
}

fn load() -> Vec<Problem> {
    let path = problems_path();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let set: ProblemSet = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(!set.problems.is_empty(), "{}: no problems", path.display());
    set.problems
}

/// rotorpy's `MinSnap` problem: dt_i = length_i / v_avg, v = a = j = 0 at both ends.
fn request(p: &Problem) -> PlanRequest {
    let w: Vec<Vector3<f64>> = p.waypoints.iter().map(|q| Vector3::from(*q)).collect();
    let times = time_alloc::uniform(&w, p.v_avg).unwrap_or_else(|e| panic!("{}: {e}", p.name));
    let heading_count = w.len();
    let mut req = PlanRequest::new(w, times);
    // rotorpy plans yaw too (to zero headings when none are given): so do we.
    req.yaw_rad = Some(vec![0.0; heading_count]);
    req.start = EndState::rest_with_zero_jerk();
    req.end = EndState::rest_with_zero_jerk();
    req.settings.order = 7;
    req.settings.continuity = 4;
    req
}

/// Largest distance between the plan at a waypoint time and that waypoint. [m]
fn waypoint_max_error_m(traj: &Trajectory, req: &PlanRequest) -> f64 {
    traj.waypoint_times_s()
        .iter()
        .zip(&req.waypoints_m)
        .map(|(&t, w)| (traj.eval(t).position_m - w).norm())
        .fold(0.0, f64::max)
}

fn describe(traj: &Trajectory, req: &PlanRequest) -> Value {
    let c = traj.snap_cost();
    let end = traj.eval(traj.total_time_s());
    let start = traj.eval(0.0);
    let v = |x: Vector3<f64>| [x.x, x.y, x.z];
    json!({
        "snap_cost": c.total(),
        "snap_cost_per_axis": [c.x, c.y, c.z],
        "waypoint_max_error": waypoint_max_error_m(traj, req),
        "start": {"v": v(start.velocity_mps), "a": v(start.acceleration_mps2),
                  "j": v(start.jerk_mps3), "s": v(start.snap_mps4)},
        "end": {"v": v(end.velocity_mps), "a": v(end.acceleration_mps2),
                "j": v(end.jerk_mps3), "s": v(end.snap_mps4)},
    })
}

/// Plans every problem once with each solver and writes `ours.json`.
fn write_ours(problems: &[Problem], requests: &[PlanRequest]) {
    let mut out = Vec::new();
    for (p, req) in problems.iter().zip(requests) {
        let fast = plan_with(req, Solver::FastPath).unwrap_or_else(|e| panic!("{} fast path: {e}", p.name));
        let clarabel =
            plan_with(req, Solver::Clarabel).unwrap_or_else(|e| panic!("{} clarabel: {e}", p.name));
        let times = fast.segment_times_s();
        out.push(json!({
            "name": p.name,
            "n_segments": req.segment_count(),
            "v_avg": p.v_avg,
            "segment_times": times,
            "total_time": fast.total_time_s(),
            "fast_path": describe(&fast, req),
            "clarabel": describe(&clarabel, req),
        }));
    }
    let doc = json!({
        "planner": "rendezvous_ground::planning::plan::plan_with",
        "problems_file": problems_path().display().to_string(),
        "conventions": {
            "poly_degree": 7,
            "continuity": 4,
            "segment_time": "time_alloc::uniform: dt_i = |p_{i+1} - p_i| / v_avg",
            "end_conditions": "EndState::rest_with_zero_jerk() at both ends: v = a = j = 0; snap free",
            "yaw": "planned through zero headings, as rotorpy does",
        },
        "problems": out,
    });
    let path = ours_path();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    }
    let text = serde_json::to_string_pretty(&doc).expect("serialisable");
    std::fs::write(&path, text + "\n").unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    eprintln!("[peer_problems] wrote {}", path.display());
}

fn bench(c: &mut Criterion) {
    let problems = load();
    let requests: Vec<PlanRequest> = problems.iter().map(request).collect();
    write_ours(&problems, &requests);
    let mut group = c.benchmark_group("peer");
    for (p, req) in problems.iter().zip(&requests) {
        if req.segment_count() >= 100 {
            group.sample_size(20);
        } else {
            group.sample_size(100);
        }
        for (label, solver) in [("fast_path", Solver::FastPath), ("clarabel", Solver::Clarabel)] {
            group.bench_with_input(BenchmarkId::new(label, &p.name), req, |b, r| {
                b.iter(|| plan_with(black_box(r), solver).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
