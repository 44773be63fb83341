//! Planner tests. Expected values are derived independently (closed forms solved here,
//! numerical integrals, hand-computed times), never pasted from the code under test.

use super::time_alloc::{self, snap_cost_and_gradient};
use super::*;
use nalgebra::{DMatrix, DVector, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rendezvous_common::model::GRAVITY_MPS2;

fn v3(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

fn paper_waypoints(uav: usize) -> Vec<Vector3<f64>> {
    if uav == 1 {
        vec![v3(0.0, 1.0, 0.0), v3(1.0, 1.0, 1.0), v3(0.5, 1.0, 2.0), v3(0.5, 1.0, 3.0), v3(0.0, 2.0, 3.0)]
    } else {
        vec![v3(-1.0, 1.0, 0.0), v3(-1.0, 1.5, 1.0), v3(-0.5, 1.5, 2.0), v3(0.0, 1.5, 2.0), v3(0.0, 2.0, 3.0)]
    }
}

/// The paper problem: order 7, v = a = 0 at both ends, uniform allocation at 0.5 m/s.
fn paper(uav: usize) -> PlanRequest {
    let w = paper_waypoints(uav);
    let times = time_alloc::uniform(&w, 0.5).unwrap();
    PlanRequest::new(w, times)
}

/// A seeded random chain of `m` segments with steps of 0.5–2 m and speeds of 0.5–2 m/s.
fn random_chain(seed: u64, m: usize) -> PlanRequest {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = vec![v3(0.0, 0.0, 0.0)];
    let mut times = Vec::new();
    for _ in 0..m {
        let dir = v3(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
        let dir = if dir.norm() < 1e-3 { v3(1.0, 0.0, 0.0) } else { dir.normalize() };
        let len = rng.gen_range(0.5..2.0);
        w.push(w.last().unwrap() + dir * len);
        times.push(len / rng.gen_range(0.5..2.0));
    }
    PlanRequest::new(w, times)
}

/// The j-th physical derivative of `axis` on a segment at τ, from its monomial coefficients.
fn deriv(seg: &Segment, axis: usize, tau: f64, j: usize) -> f64 {
    let a = seg.coeffs(axis);
    let mut s = 0.0;
    for (k, ak) in a.iter().enumerate().skip(j) {
        let f: f64 = (0..j).map(|i| (k - i) as f64).product();
        s += f * ak * tau.powi((k - j) as i32);
    }
    s / seg.duration_s().powi(j as i32)
}

fn assert_waypoints_hit(traj: &Trajectory, w: &[Vector3<f64>]) {
    let times = traj.waypoint_times_s();
    for (i, wi) in w.iter().enumerate() {
        let p = traj.eval(times[i]).position_m;
        assert!((p - wi).norm() < 1e-9, "waypoint {i}: {p:?} vs {wi:?}");
    }
    // Both sides of every interior waypoint.
    for (i, seg) in traj.segments().iter().enumerate() {
        assert!((seg.eval_tau(0.0).position_m - w[i]).norm() < 1e-9);
        assert!((seg.eval_tau(1.0).position_m - w[i + 1]).norm() < 1e-9);
    }
}

fn assert_continuity(traj: &Trajectory, r: usize) {
    assert_continuity_to(traj, r, 1e-7);
}

fn assert_continuity_to(traj: &Trajectory, r: usize, tol: f64) {
    for (i, pair) in traj.segments().windows(2).enumerate() {
        for axis in 0..3 {
            for j in 1..=r {
                let left = deriv(&pair[0], axis, 1.0, j);
                let right = deriv(&pair[1], axis, 0.0, j);
                let scale = 1.0 + left.abs().max(right.abs());
                assert!(
                    (left - right).abs() < tol * scale,
                    "junction {i} axis {axis} derivative {j}: {left} vs {right}"
                );
            }
        }
    }
}

fn assert_rest_ends(traj: &Trajectory) {
    for t in [0.0, traj.total_time_s()] {
        let s = traj.eval(t);
        assert!(s.velocity_mps.norm() < 1e-9 && s.acceleration_mps2.norm() < 1e-9, "{s:?}");
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

/// Composite Simpson of ∫ snap_axis² dt over the trajectory.
fn simpson_snap_cost(traj: &Trajectory, axis: usize, per_segment: usize) -> f64 {
    let mut total = 0.0;
    for seg in traj.segments() {
        let h = 1.0 / per_segment as f64;
        let f = |tau: f64| deriv(seg, axis, tau, 4).powi(2);
        let mut s = f(0.0) + f(1.0);
        for k in 1..per_segment {
            s += f(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        total += s * h / 3.0 * seg.duration_s();
    }
    total
}

#[test]
fn paper_problem_hits_waypoints_with_continuity_and_rest_ends() {
    for uav in [1, 2] {
        let req = paper(uav);
        let traj = plan(&req).unwrap();
        assert_waypoints_hit(&traj, &req.waypoints_m);
        assert_continuity(&traj, 4);
        assert_rest_ends(&traj);
        // Degree-7 min snap is naturally C⁶ at interior waypoints.
        assert_continuity(&traj, 6);
        let expected: f64 = req.segment_times_s.iter().sum();
        assert!((traj.total_time_s() - expected).abs() < 1e-12);
    }
}

#[test]
fn one_segment_natural_boundary_conditions() {
    // 0 → 1 over T with v = a = 0 at both ends, jerk free: the Euler–Lagrange solution has
    // p⁽⁴⁾ = 0 at both ends. Solve that 8×8 system on monomials in physical time.
    let t_end = 1.5;
    let mut a = DMatrix::<f64>::zeros(8, 8);
    let mut rhs = DVector::<f64>::zeros(8);
    let row = |t: f64, j: usize| -> Vec<f64> {
        (0..8)
            .map(|k| {
                if k < j {
                    0.0
                } else {
                    let f: f64 = (0..j).map(|i| (k - i) as f64).product();
                    f * t.powi((k - j) as i32)
                }
            })
            .collect()
    };
    let conditions = [(0.0, 0, 0.0), (t_end, 0, 1.0), (0.0, 1, 0.0), (t_end, 1, 0.0)];
    let more = [(0.0, 2, 0.0), (t_end, 2, 0.0), (0.0, 4, 0.0), (t_end, 4, 0.0)];
    for (i, &(t, j, v)) in conditions.iter().chain(&more).enumerate() {
        for (k, x) in row(t, j).into_iter().enumerate() {
            a[(i, k)] = x;
        }
        rhs[i] = v;
    }
    let c = a.lu().solve(&rhs).unwrap();
    // Exact cost of the monomial solution: Σ (j)₄ (k)₄ c_j c_k T^(j+k−7) / (j+k−7).
    let mut cost = 0.0;
    for j in 4..8 {
        for k in 4..8 {
            let fj: f64 = (0..4).map(|i| (j - i) as f64).product();
            let fk: f64 = (0..4).map(|i| (k - i) as f64).product();
            let e = (j + k - 7) as i32;
            cost += fj * fk * c[j] * c[k] * t_end.powi(e) / e as f64;
        }
    }
    let mut req = PlanRequest::new(vec![v3(0.0, 0.0, 0.0), v3(1.0, 0.0, 0.0)], vec![t_end]);
    req.start = EndState::rest();
    req.end = EndState::rest();
    let traj = plan(&req).unwrap();
    for k in 0..=20 {
        let t = t_end * k as f64 / 20.0;
        let expected: f64 = (0..8).map(|i| c[i] * t.powi(i as i32)).sum();
        assert!((traj.eval(t).position_m.x - expected).abs() < 1e-10, "t = {t}");
    }
    // Coefficients: τ-monomials are c_k T^k.
    let seg = &traj.segments()[0];
    for k in 0..8 {
        assert!((seg.coeffs(0)[k] - c[k] * t_end.powi(k as i32)).abs() < 1e-8);
    }
    assert!(rel(traj.snap_cost().x, cost) < 1e-10);
    assert!(traj.snap_cost().y.abs() < 1e-20 && traj.snap_cost().z.abs() < 1e-20);
}

#[test]
fn rest_with_zero_jerk_is_the_classic_septic() {
    let mut req = PlanRequest::new(vec![v3(0.0, 0.0, 0.0), v3(1.0, 0.0, 0.0)], vec![2.0]);
    req.start = EndState::rest_with_zero_jerk();
    req.end = EndState::rest_with_zero_jerk();
    let traj = plan(&req).unwrap();
    let expected = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
    for (a, e) in traj.segments()[0].coeffs(0).iter().zip(expected) {
        assert!((a - e).abs() < 1e-9, "{a} vs {e}");
    }
}

#[test]
fn cost_matches_simpson_integral() {
    for uav in [1, 2] {
        let traj = plan(&paper(uav)).unwrap();
        let c = traj.snap_cost();
        for (axis, exact) in [c.x, c.y, c.z].into_iter().enumerate() {
            let numeric = simpson_snap_cost(&traj, axis, 2000);
            assert!(rel(exact, numeric) < 1e-9 || (exact - numeric).abs() < 1e-12);
        }
        assert!(rel(c.total(), c.x + c.y + c.z) < 1e-15);
    }
}

#[test]
fn cost_is_invariant_over_continuity_3_to_6_for_order_7() {
    let mut problems = vec![paper(1), paper(2)];
    problems.extend((0..3).map(|s| random_chain(s, 6)));
    for base in problems {
        let costs: Vec<f64> = (3..=6)
            .map(|r| {
                let mut req = base.clone();
                req.settings.continuity = r;
                plan(&req).unwrap().snap_cost().total()
            })
            .collect();
        for c in &costs {
            assert!(rel(*c, costs[0]) < 1e-8, "{costs:?}");
        }
    }
}

fn assert_agree(req: &PlanRequest) {
    let fast = plan_with(req, Solver::FastPath).unwrap();
    let qp = plan_with(req, Solver::Clarabel).unwrap();
    let (cf, cq) = (fast.snap_cost().total(), qp.snap_cost().total());
    assert!(rel(cf, cq) < 1e-8, "cost {cf} vs {cq}");
    for k in 0..=400 {
        let t = fast.total_time_s() * k as f64 / 400.0;
        let d = (fast.eval(t).position_m - qp.eval(t).position_m).norm();
        assert!(d < 1e-9, "t = {t}: {d}");
    }
}

#[test]
fn clarabel_agrees_with_fast_path() {
    assert_agree(&paper(1));
    assert_agree(&paper(2));
    for seed in 0..3 {
        assert_agree(&random_chain(100 + seed, 8));
    }
    let mut free = random_chain(7, 5);
    free.end = EndState::free();
    assert_agree(&free);
    // Once found by the property test below (Clarabel needed tighter refinement, then
    // column scaling, to stay within 1e-9 m).
    for (seed, m) in [(3149, 3), (1833, 6)] {
        let mut pinned = random_chain(seed, m);
        pinned.settings.continuity = 3;
        assert_agree(&pinned);
    }
}

#[test]
fn time_scaling_is_exact() {
    let req = paper(1);
    let traj = plan(&req).unwrap();
    for alpha in [0.5, 1.7] {
        let scaled = traj.time_scaled(alpha);
        let mut slow = req.clone();
        slow.segment_times_s = req.segment_times_s.iter().map(|t| t * alpha).collect();
        let resolved = plan(&slow).unwrap();
        assert!(rel(scaled.total_time_s(), resolved.total_time_s()) < 1e-14);
        for k in 0..=100 {
            let t = resolved.total_time_s() * k as f64 / 100.0;
            let (a, b) = (scaled.eval(t), resolved.eval(t));
            assert!((a.position_m - b.position_m).norm() < 1e-9);
            assert!((a.velocity_mps - b.velocity_mps).norm() < 1e-8);
            assert!((traj.eval(t / alpha).velocity_mps / alpha - a.velocity_mps).norm() < 1e-9);
        }
        let ratio = scaled.snap_cost().total() / traj.snap_cost().total();
        assert!(rel(ratio, alpha.powi(-7)) < 1e-12);
        assert!(rel(scaled.snap_cost().total(), resolved.snap_cost().total()) < 1e-9);
    }
    assert!(traj.try_time_scaled(0.0).is_err());
    assert_eq!(traj.time_scaled(f64::NAN), traj);
}

/// Brute-force maxima (dense samples, no refinement) of a per-segment quantity.
fn brute_max(traj: &Trajectory, f: impl Fn(&Segment, f64) -> f64) -> f64 {
    let mut best = f64::MIN;
    for seg in traj.segments() {
        for k in 0..=4000 {
            best = best.max(f(seg, k as f64 / 4000.0));
        }
    }
    best
}

type SegFn = fn(&Segment, f64) -> f64;

fn speed(seg: &Segment, t: f64) -> f64 {
    seg.eval_tau(t).velocity_mps.norm()
}
fn accel(seg: &Segment, t: f64) -> f64 {
    seg.eval_tau(t).acceleration_mps2.norm()
}
fn axis_speed(seg: &Segment, t: f64) -> f64 {
    seg.eval_tau(t).velocity_mps.amax()
}
fn axis_accel(seg: &Segment, t: f64) -> f64 {
    seg.eval_tau(t).acceleration_mps2.amax()
}

#[test]
fn peaks_match_brute_force() {
    let traj = plan(&paper(2)).unwrap();
    let p = traj.peaks();
    let tol = 1e-6;
    assert!(rel(p.max_speed_mps, brute_max(&traj, speed)) < tol);
    assert!(p.max_speed_mps >= brute_max(&traj, speed) * (1.0 - 1e-12));
    assert!(rel(p.max_accel_mps2, brute_max(&traj, accel)) < tol);
    for axis in 0..3 {
        let b = brute_max(&traj, |s, t| s.eval_tau(t).velocity_mps[axis].abs());
        assert!(rel(p.max_axis_speed_mps[axis], b) < tol);
        let b = brute_max(&traj, |s, t| s.eval_tau(t).acceleration_mps2[axis].abs());
        assert!(rel(p.max_axis_accel_mps2[axis], b) < tol);
    }
    let thrust = |s: &Segment, t: f64| s.eval_tau(t).acceleration_mps2 + v3(0.0, 0.0, GRAVITY_MPS2);
    assert!(rel(p.max_thrust_mps2, brute_max(&traj, |s, t| thrust(s, t).norm())) < tol);
    let tilt = brute_max(&traj, |s, t| thrust(s, t).angle(&Vector3::z()));
    assert!(rel(p.max_tilt_rad, tilt) < tol);
}

#[test]
fn speed_and_accel_limits_hold_after_refinement() {
    let base = paper(1);
    let free = plan(&base).unwrap().peaks();
    for norm in [LimitNorm::Euclidean, LimitNorm::PerAxis] {
        let mut req = base.clone();
        let (v_free, a_free) = match norm {
            LimitNorm::Euclidean => (free.max_speed_mps, free.max_accel_mps2),
            LimitNorm::PerAxis => (free.max_axis_speed_mps.max(), free.max_axis_accel_mps2.max()),
        };
        // Active: 90 % of the unconstrained peaks (80 % of both is infeasible in this time).
        req.limits = Limits { max_speed_mps: Some(0.9 * v_free), max_accel_mps2: Some(0.9 * a_free), norm };
        let traj = plan(&req).unwrap();
        assert_waypoints_hit(&traj, &req.waypoints_m);
        assert_rest_ends(&traj);
        assert_continuity(&traj, 4);
        let (fs, fa): (SegFn, SegFn) = match norm {
            LimitNorm::Euclidean => (speed, accel),
            LimitNorm::PerAxis => (axis_speed, axis_accel),
        };
        let vmax = brute_max(&traj, fs);
        let amax = brute_max(&traj, fa);
        assert!(vmax <= 0.9 * v_free * (1.0 + 1e-6), "{norm:?} speed {vmax}");
        assert!(amax <= 0.9 * a_free * (1.0 + 1e-6), "{norm:?} accel {amax}");
        // Active: it had to give up cost.
        assert!(traj.snap_cost().total() > plan(&base).unwrap().snap_cost().total());
    }
}

/// Max excursion |e_j·(p − w_i)| from each segment's line, densely.
fn max_excursion(traj: &Trajectory, w: &[Vector3<f64>]) -> f64 {
    let mut best = 0.0f64;
    for (i, seg) in traj.segments().iter().enumerate() {
        let u = (w[i + 1] - w[i]).normalize();
        for k in 0..=4000 {
            let d = seg.eval_tau(k as f64 / 4000.0).position_m - w[i];
            // Distance to the line bounds both projections; check the box directly too.
            let perp = d - u * u.dot(&d);
            let (e1, e2) = qp::orthonormal_pair(u);
            best = best.max(e1.dot(&perp).abs().max(e2.dot(&perp).abs()));
        }
    }
    best
}

#[test]
fn corridor_holds_after_refinement() {
    let base = paper(2);
    let free = plan(&base).unwrap();
    let excursion = max_excursion(&free, &base.waypoints_m);
    assert!(excursion > 0.05, "the test needs an active corridor: {excursion}");
    let mut req = base.clone();
    req.corridor = Some(Corridor { half_width_m: 0.5 * excursion });
    req.limits.max_speed_mps = Some(0.9 * free.peaks().max_speed_mps);
    let traj = plan(&req).unwrap();
    assert_waypoints_hit(&traj, &req.waypoints_m);
    assert_continuity(&traj, 4);
    let got = max_excursion(&traj, &req.waypoints_m);
    assert!(got <= 0.5 * excursion * (1.0 + 1e-6), "{got} > {}", 0.5 * excursion);
    assert!(brute_max(&traj, speed) <= 0.9 * free.peaks().max_speed_mps * (1.0 + 1e-6));
}

#[test]
fn infeasible_limits_are_typed_errors() {
    let mut req = paper(1);
    // 1 mm/s cannot cover the path in the allotted time.
    req.limits.max_speed_mps = Some(1e-3);
    let err = plan(&req).unwrap_err();
    assert!(matches!(err, PlanError::Solver(_) | PlanError::NotConverged { .. }), "{err}");
    // One sample per segment and no refinement allowed: the dense check must fail, typed.
    let mut req = paper(2);
    let excursion = max_excursion(&plan(&req).unwrap(), &req.waypoints_m);
    req.corridor = Some(Corridor { half_width_m: 0.3 * excursion });
    req.settings.samples_per_segment = 1;
    req.settings.max_refinements = 0;
    let err = plan(&req).unwrap_err();
    assert!(matches!(err, PlanError::NotConverged { what: "corridor", refinements: 0, .. }), "{err}");
    assert!(err.to_string().starts_with("corridor infeasible after 0 refinements: max "));
    let mut req = paper(1);
    req.limits.max_speed_mps = Some(0.3);
    assert_eq!(plan_with(&req, Solver::FastPath).unwrap_err(), PlanError::InequalitiesNeedClarabel);
}

#[test]
fn yaw_follows_unwrapped_waypoints_and_rests() {
    let mut req = paper(1);
    req.yaw_rad = Some(vec![3.0, -3.0, 0.0, 1.0, 2.0]);
    let traj = plan(&req).unwrap();
    let expected = unwrap_yaw(&[3.0, -3.0, 0.0, 1.0, 2.0]);
    assert!((expected[1] - (2.0 * std::f64::consts::PI - 3.0)).abs() < 1e-12);
    for (t, y) in traj.waypoint_times_s().iter().zip(&expected) {
        assert!((traj.eval(*t).yaw_rad - y).abs() < 1e-9);
    }
    assert!(traj.eval(0.0).yaw_rate_radps.abs() < 1e-9);
    assert!(traj.eval(traj.total_time_s()).yaw_rate_radps.abs() < 1e-9);
    for pair in traj.segments().windows(2) {
        for j in 1..=2 {
            assert!((deriv(&pair[0], 3, 1.0, j) - deriv(&pair[1], 3, 0.0, j)).abs() < 1e-8);
        }
    }
    assert!(traj.snap_cost().yaw > 0.0);
    let flat = plan(&paper(1)).unwrap();
    let mut constant = paper(1);
    constant.initial_yaw_rad = 0.7;
    let c = plan(&constant).unwrap();
    for t in [0.0, 1.0, 5.0] {
        assert_eq!(flat.eval(t).yaw_rad, 0.0);
        assert!((c.eval(t).yaw_rad - 0.7).abs() < 1e-12 && c.eval(t).yaw_rate_radps.abs() < 1e-12);
    }
}

#[test]
fn eval_clamps_and_samples() {
    let traj = plan(&paper(1)).unwrap();
    let total = traj.total_time_s();
    assert_eq!(traj.eval(-5.0), traj.eval(0.0));
    assert_eq!(traj.eval(total + 5.0), traj.eval(total));
    let samples = traj.sample(0.1);
    assert_eq!(samples[0].0, 0.0);
    assert!((samples.last().unwrap().0 - total).abs() < 1e-12);
    assert!(samples.windows(2).all(|w| w[1].0 > w[0].0 && w[1].0 - w[0].0 <= 0.1 + 1e-12));
    assert_eq!(traj.sample(0.0).len(), 2);
    assert!(traj.eval(f64::NAN).position_m.x.is_nan());
}

#[test]
fn sampled_accelerations_are_those_of_the_sampled_states() {
    let traj = plan(&paper(2)).unwrap();
    for dt in [0.0, 0.01, 0.1, traj.total_time_s() / 4000.0, 0.5] {
        let states = traj.sample(dt);
        let accelerations = traj.sample_accelerations(dt);
        assert_eq!(states.len(), accelerations.len(), "dt = {dt}");
        for ((t, state), a) in states.iter().zip(&accelerations) {
            assert!((state.acceleration_mps2 - a).norm() < 1e-12, "dt = {dt}, t = {t}");
        }
    }
}

#[test]
fn time_allocation_by_hand() {
    let w = paper_waypoints(1);
    let t = time_alloc::uniform(&w, 0.5).unwrap();
    let lengths = [2f64.sqrt(), 1.25f64.sqrt(), 1.0, 1.25f64.sqrt()];
    for (a, l) in t.iter().zip(lengths) {
        assert!((a - l / 0.5).abs() < 1e-12);
    }
    // L = 1 m, v = 1 m/s, a = 2 m/s²: v²/a = 0.5 ≤ 1, T = 1 + 0.5 = 1.5 s.
    assert!((time_alloc::trapezoidal_time_s(1.0, 1.0, 2.0) - 1.5).abs() < 1e-15);
    // L = 0.2 m: triangular, T = 2√(0.2 / 2) = 0.632455532… s.
    assert!((time_alloc::trapezoidal_time_s(0.2, 1.0, 2.0) - 0.632_455_532_033_675_9).abs() < 1e-12);
    let tw = time_alloc::trapezoidal(&[v3(0.0, 0.0, 0.0), v3(0.0, 0.0, 1.0), v3(0.0, 0.2, 1.0)], 1.0, 2.0)
        .unwrap();
    assert!((tw[0] - 1.5).abs() < 1e-12 && (tw[1] - 0.632_455_532_033_675_9).abs() < 1e-12);
    assert!(matches!(time_alloc::uniform(&w, 0.0), Err(PlanError::NotPositive { .. })));
    assert!(matches!(time_alloc::trapezoidal(&w, 1.0, -1.0), Err(PlanError::NotPositive { .. })));
    assert_eq!(time_alloc::uniform(&[w[0], w[0]], 1.0).unwrap_err(), PlanError::ZeroLengthSegment(0));
}

#[test]
fn envelope_gradient_matches_finite_differences() {
    let mut req = random_chain(3, 4);
    req.start.velocity_mps = Some(v3(0.3, -0.2, 0.1)); // non-zero ends exercise every term
    req.end = EndState::free();
    req.settings.continuity = 3;
    let (_, g) = snap_cost_and_gradient(&req).unwrap();
    for (s, gs) in g.iter().enumerate() {
        let h = 1e-6 * req.segment_times_s[s];
        let mut plus = req.clone();
        plus.segment_times_s[s] += h;
        let mut minus = req.clone();
        minus.segment_times_s[s] -= h;
        let fd = (snap_cost_and_gradient(&plus).unwrap().0 - snap_cost_and_gradient(&minus).unwrap().0)
            / (2.0 * h);
        assert!(rel(*gs, fd) < 1e-5, "segment {s}: {gs} vs {fd}");
    }
}

#[test]
fn optimal_allocation_beats_uniform() {
    for req in [paper(1), paper(2), random_chain(11, 5)] {
        let total: f64 = req.segment_times_s.iter().sum();
        let uniform_cost = plan(&req).unwrap().snap_cost().total();
        let opt = time_alloc::optimal(&req, total, &OptimalSettings::default()).unwrap();
        let sum: f64 = opt.segment_times_s.iter().sum();
        assert!((sum - total).abs() < 1e-9 * total);
        assert!(opt.cost <= uniform_cost * (1.0 + 1e-12), "{} > {uniform_cost}", opt.cost);
        assert!(rel(opt.trajectory.snap_cost().total(), opt.cost) < 1e-9);
        assert!(opt.segment_times_s.iter().all(|&t| t > 0.0));
        assert_eq!(opt.trajectory.segment_times_s(), opt.segment_times_s);
    }
    let req = paper(1);
    assert!(time_alloc::optimal(&req, -1.0, &OptimalSettings::default()).is_err());
}

#[test]
fn bad_inputs_are_typed_errors() {
    let good = paper(1);
    let check = |f: &dyn Fn(&mut PlanRequest), want: &dyn Fn(&PlanError) -> bool| {
        let mut r = good.clone();
        f(&mut r);
        let e = plan(&r).unwrap_err();
        assert!(want(&e), "unexpected {e:?}");
        assert!(!e.to_string().is_empty());
    };
    check(
        &|r| {
            r.waypoints_m.truncate(1);
            r.segment_times_s.clear();
        },
        &|e| matches!(e, PlanError::TooFewWaypoints(1)),
    );
    check(&|r| r.segment_times_s.pop().map(drop).unwrap_or(()), &|e| {
        matches!(e, PlanError::SegmentTimesLength { got: 3, expected: 4 })
    });
    check(&|r| r.segment_times_s[1] = -1.0, &|e| matches!(e, PlanError::BadSegmentTime { index: 1, .. }));
    check(&|r| r.segment_times_s[0] = f64::NAN, &|e| matches!(e, PlanError::BadSegmentTime { index: 0, .. }));
    check(&|r| r.waypoints_m[2].y = f64::NAN, &|e| {
        matches!(e, PlanError::NonFiniteWaypoint { index: 2, .. })
    });
    check(&|r| r.waypoints_m[3] = r.waypoints_m[2], &|e| matches!(e, PlanError::ZeroLengthSegment(2)));
    check(&|r| r.settings.order = 4, &|e| matches!(e, PlanError::BadOrder(4)));
    check(&|r| r.settings.order = 12, &|e| matches!(e, PlanError::BadOrder(12)));
    check(&|r| r.settings.continuity = 0, &|e| matches!(e, PlanError::OutOfRange { .. }));
    check(&|r| r.settings.continuity = 7, &|e| matches!(e, PlanError::OutOfRange { .. }));
    check(&|r| r.yaw_rad = Some(vec![0.0; 3]), &|e| {
        matches!(e, PlanError::YawLength { got: 3, expected: 5 })
    });
    check(&|r| r.start.velocity_mps = Some(v3(f64::INFINITY, 0.0, 0.0)), &|e| {
        matches!(e, PlanError::NonFinite { .. })
    });
    check(&|r| r.corridor = Some(Corridor { half_width_m: 0.0 }), &|e| {
        matches!(e, PlanError::NotPositive { .. })
    });
    check(&|r| r.limits.max_accel_mps2 = Some(f64::NAN), &|e| matches!(e, PlanError::NotPositive { .. }));
    // Order 5 with C⁴ and jerk fixed at both ends: more rows than coefficients.
    check(
        &|r| {
            r.settings.order = 5;
            r.start = EndState::rest_with_zero_jerk();
            r.end = EndState::rest_with_zero_jerk();
        },
        &|e| matches!(e, PlanError::OverConstrained { .. }),
    );
    // Free ends on one segment leave the cubic part undetermined.
    let mut r = PlanRequest::new(vec![v3(0.0, 0.0, 0.0), v3(1.0, 0.0, 0.0)], vec![1.0]);
    r.start = EndState::free();
    r.end = EndState::free();
    assert!(matches!(plan(&r).unwrap_err(), PlanError::Singular { .. }));
    let msg = PlanError::ZeroLengthSegment(2).to_string();
    assert!(msg.contains("segment 2 has zero length"), "{msg}");
    let msg = PlanError::BadSegmentTime { index: 1, value: -1.0 }.to_string();
    assert!(msg.contains("segment_times_s[1] = -1 must be positive"), "{msg}");
}

#[test]
fn every_order_and_continuity_solves() {
    let base = random_chain(21, 4);
    for order in 5..=11 {
        for r in 1..order {
            let mut req = base.clone();
            req.settings.order = order;
            req.settings.continuity = r;
            match plan(&req) {
                Ok(traj) => {
                    assert_waypoints_hit(&traj, &req.waypoints_m);
                    // C^(n−1) links degree-n pieces almost rigidly: the KKT is ill-conditioned
                    // and the top derivatives match to ~3e-7 relative only.
                    let tol = if r + 1 == order { 1e-6 } else { 1e-7 };
                    assert_continuity_to(&traj, r, tol);
                    assert_rest_ends(&traj);
                }
                // Acceptable refusals: too many rows for too few coefficients, or C¹ only,
                // which leaves piecewise cubics (no snap) undetermined.
                Err(e) => assert!(
                    matches!(e, PlanError::OverConstrained { .. })
                        || (r == 1 && matches!(e, PlanError::Singular { .. })),
                    "{order} {r}: {e}"
                ),
            }
        }
    }
}

/// The streaming solve against the two-pass banded LU ([`fast::solve_family`], a separate
/// assembly and factorisation): unknowns and multipliers, every order, several continuities,
/// end conditions and lengths (one segment, a few, and enough to cycle the window many times).
#[test]
fn streaming_solve_matches_two_pass_banded_lu() {
    let close = |a: &[Vec<f64>], b: &[Vec<f64>], tol: f64, what: &str| {
        assert_eq!(a.len(), b.len());
        for (a, b) in a.iter().zip(b) {
            let scale = 1.0 + b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() <= tol * scale, "{what}[{i}]: {x} vs {y}");
            }
        }
    };
    for (m, seed) in [(1, 3), (3, 4), (40, 5)] {
        for order in 5..=11 {
            // Up to C⁶: beyond, the system is ill-conditioned enough that the two assemblies'
            // rounding differences exceed 1e-9.
            for r in [3, 4, 6.min(order - 2)] {
                for (start, end) in [
                    (EndState::rest(), EndState::rest()),
                    (EndState::rest_with_zero_jerk(), EndState::rest()),
                    (EndState::rest(), EndState::rest_with_zero_jerk()),
                ] {
                    let mut req = random_chain(seed, m);
                    req.settings.order = order;
                    req.settings.continuity = r;
                    req.start = start;
                    req.end = end;
                    req.yaw_rad = Some((0..=m).map(|i| (i as f64 * 0.7).sin()).collect());
                    let Ok(v) = req.validate() else { continue };
                    let families = [Some(position_family(&req, &v)), yaw_family(&req, &v)];
                    for fam in families.iter().flatten() {
                        match (fam.solve_equalities(), fast::solve_family(fam)) {
                            (Ok(a), Ok(b)) => {
                                let what = format!(
                                    "{m} segments, order {order}, C{r}, {start:?}/{end:?}, {}",
                                    fam.name
                                );
                                close(&a.x, &b.x, 1e-9, &format!("{what}: x"));
                                close(&a.mu, &b.mu, 1e-9, &format!("{what}: mu"));
                            }
                            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
                            (a, b) => {
                                panic!("{m} segments, order {order}, C{r}: {:?} vs {:?}", a.err(), b.err())
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn long_chain_fast_path_is_accurate() {
    let req = random_chain(5, 300);
    let traj = plan(&req).unwrap();
    assert_waypoints_hit(&traj, &req.waypoints_m);
    assert_continuity(&traj, 4);
    assert_rest_ends(&traj);
    assert!(traj.snap_cost().total().is_finite());
}

proptest! {
    // Deterministic, and no regression files outside src/plan: seeds that once failed are
    // pinned in `clarabel_agrees_with_fast_path`.
    #![proptest_config(ProptestConfig {
        cases: 12,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed),
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_chains_hit_waypoints_and_agree(seed in 0u64..10_000, m in 1usize..7, r in 3usize..=6) {
        let mut req = random_chain(seed, m);
        req.settings.continuity = r;
        let traj = plan(&req).unwrap();
        assert_waypoints_hit(&traj, &req.waypoints_m);
        assert_continuity(&traj, r);
        assert_rest_ends(&traj);
        let c = traj.snap_cost();
        prop_assert!(c.x.is_finite() && c.y.is_finite() && c.z.is_finite() && c.total() > 0.0);
        assert_agree(&req);
    }
}
/// A deterministic sweep wider than the property test: uneven segment times (ratios up to
/// ~16) make the KKT condition number reach 1e8, where Clarabel's accuracy is tested hardest.
#[test]
fn clarabel_agrees_on_a_sweep_of_chains() {
    for seed in 0..100u64 {
        let mut req = random_chain(seed * 7919, 1 + (seed as usize % 8));
        req.settings.continuity = 3 + (seed as usize % 4);
        assert_agree(&req);
    }
}
