//! Trajectory planner (TP) benchmarks: the paper problem on both solvers, seeded random chains
//! of 10 to 10 000 segments, and the paper problem with a speed limit and a corridor active.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rendezvous_ground::planning::plan::{Corridor, PlanRequest, Solver, plan, plan_with, time_alloc};
use std::hint::black_box;

fn paper(uav: usize) -> PlanRequest {
    let w: Vec<Vector3<f64>> = if uav == 1 {
        [[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0], [0.5, 1.0, 3.0], [0.0, 2.0, 3.0]]
    } else {
        [[-1.0, 1.0, 0.0], [-1.0, 1.5, 1.0], [-0.5, 1.5, 2.0], [0.0, 1.5, 2.0], [0.0, 2.0, 3.0]]
    }
    .iter()
    .map(|p| Vector3::from(*p))
    .collect();
    let t = time_alloc::uniform(&w, 0.5).expect("valid paper waypoints");
    PlanRequest::new(w, t)
}

/// Seeded chain of `m` segments, steps of 0.5–2 m at 0.5–2 m/s.
fn random_chain(seed: u64, m: usize) -> PlanRequest {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = vec![Vector3::zeros()];
    let mut times = Vec::with_capacity(m);
    for _ in 0..m {
        let d = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0f64));
        let d = if d.norm() < 1e-3 { Vector3::x() } else { d.normalize() };
        let len = rng.gen_range(0.5..2.0);
        w.push(w[w.len() - 1] + d * len);
        times.push(len / rng.gen_range(0.5..2.0));
    }
    PlanRequest::new(w, times)
}

/// Max distance of the unconstrained plan from its segments' lines (dense samples). [m]
fn excursion(req: &PlanRequest) -> f64 {
    let traj = plan(req).expect("paper plans");
    let w = &req.waypoints_m;
    let mut best = 0.0f64;
    for (i, seg) in traj.segments().iter().enumerate() {
        let u = (w[i + 1] - w[i]).normalize();
        for k in 0..=400 {
            let d = seg.eval_tau(k as f64 / 400.0).position_m - w[i];
            best = best.max((d - u * u.dot(&d)).norm());
        }
    }
    best
}

fn bench(c: &mut Criterion) {
    let p1 = paper(1);
    c.bench_function("paper/fast_path", |b| b.iter(|| plan_with(black_box(&p1), Solver::FastPath).unwrap()));
    c.bench_function("paper/clarabel", |b| b.iter(|| plan_with(black_box(&p1), Solver::Clarabel).unwrap()));
    let mut constrained = paper(2);
    let free = plan(&constrained).unwrap().peaks();
    constrained.corridor = Some(Corridor { half_width_m: 0.5 * excursion(&constrained) });
    constrained.limits.max_speed_mps = Some(0.9 * free.max_speed_mps);
    c.bench_function("paper/speed_limit+corridor", |b| b.iter(|| plan(black_box(&constrained)).unwrap()));
    let mut group = c.benchmark_group("chain");
    group.sample_size(10);
    for m in [10, 100, 1000, 10_000] {
        let req = random_chain(42, m);
        group.bench_with_input(BenchmarkId::new("fast_path", m), &req, |b, r| {
            b.iter(|| plan_with(r, Solver::FastPath).unwrap())
        });
        if m <= 1000 {
            group.bench_with_input(BenchmarkId::new("clarabel", m), &req, |b, r| {
                b.iter(|| plan_with(r, Solver::Clarabel).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
