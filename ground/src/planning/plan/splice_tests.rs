//! Tests of cutting and splicing trajectories. Expected values come from closed forms (the
//! Bernstein coefficients of τ^k restricted to a sub-interval), from the unspliced plans
//! evaluated directly, and from numerical integrals.

use super::*;
use crate::planning::plan::poly::binomial;
use crate::planning::plan::{PlanError, PlanRequest, plan, time_alloc};

fn paper_vehicle_1() -> Trajectory {
    let waypoints = vec![
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(1.0, 1.0, 1.0),
        Vector3::new(0.5, 1.0, 2.0),
        Vector3::new(0.5, 1.0, 3.0),
        Vector3::new(0.0, 2.0, 3.0),
    ];
    let times = time_alloc::uniform(&waypoints, 0.5).unwrap();
    let mut request = PlanRequest::new(waypoints, times);
    request.yaw_rad = Some(vec![0.0, 0.8, -0.4, 1.9, 2.5]);
    plan(&request).unwrap()
}

/// A different plan to splice on: three segments from the paper's second vehicle.
fn other() -> Trajectory {
    let waypoints = vec![
        Vector3::new(-1.0, 1.5, 1.0),
        Vector3::new(-0.5, 1.5, 2.0),
        Vector3::new(0.0, 1.5, 2.0),
        Vector3::new(0.0, 2.0, 3.0),
    ];
    let mut request = PlanRequest::new(waypoints, vec![2.1, 1.3, 2.6]);
    request.yaw_rad = Some(vec![0.3, -0.2, 0.1, 0.0]);
    plan(&request).unwrap()
}

/// Every derivative of two states, each compared relative to its scale over the plan.
fn assert_states_close(a: &FlatState, b: &FlatState, scale: &[f64; 8], rel: f64, what: &str) {
    let gaps = [
        (a.position_m - b.position_m).norm(),
        (a.velocity_mps - b.velocity_mps).norm(),
        (a.acceleration_mps2 - b.acceleration_mps2).norm(),
        (a.jerk_mps3 - b.jerk_mps3).norm(),
        (a.snap_mps4 - b.snap_mps4).norm(),
        (a.yaw_rad - b.yaw_rad).abs(),
        (a.yaw_rate_radps - b.yaw_rate_radps).abs(),
        (a.yaw_accel_radps2 - b.yaw_accel_radps2).abs(),
    ];
    for (j, (gap, scale)) in gaps.iter().zip(scale).enumerate() {
        assert!(
            *gap <= rel * scale,
            "{what}: derivative {j} differs by {gap:e} (scale {scale:e})\n{a:?}\n{b:?}"
        );
    }
}

/// The largest magnitude of each quantity of [`assert_states_close`] over dense samples.
fn scales(traj: &Trajectory) -> [f64; 8] {
    let mut s = [0.0f64; 8];
    for (_, st) in traj.sample(traj.total_time_s() / 2000.0) {
        let q = [
            st.position_m.norm(),
            st.velocity_mps.norm(),
            st.acceleration_mps2.norm(),
            st.jerk_mps3.norm(),
            st.snap_mps4.norm(),
            st.yaw_rad.abs(),
            st.yaw_rate_radps.abs(),
            st.yaw_accel_radps2.abs(),
        ];
        for (s, q) in s.iter_mut().zip(q) {
            *s = s.max(q);
        }
    }
    s
}

fn dense_times(from_s: f64, to_s: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |k| from_s + (to_s - from_s) * k as f64 / n as f64)
}

#[test]
fn subdividing_tau_cubed_gives_the_scaled_closed_form() {
    // p(τ) = τ³ has Bernstein coefficients C(i,3)/C(n,3). On [0, c], p(c σ) = c³ σ³: the same
    // coefficients times c³. On [c, 1], for p(τ) = τ: p(c + (1 − c) σ) is linear, with
    // coefficients c + (1 − c) i/n.
    let n = 7;
    let cubic: Vec<f64> = (0..=n).map(|i| binomial(i, 3) / binomial(n, 3)).collect();
    let line: Vec<f64> = (0..=n).map(|i| i as f64 / n as f64).collect();
    let zero = vec![0.0; n + 1];
    let mut builder = TrajectoryBuilder::new(n, 1);
    let axes = [&cubic, &line, &zero, &cubic];
    builder.push(&BasisChange::new(n), 2.0, |axis| axes[axis]);
    let traj = builder.finish(vec![Vector3::zeros(), Vector3::new(1.0, 1.0, 0.0)]);
    let c = 0.37;
    let (left, right) = traj.segments()[0].subdivided(c);
    for i in 0..=n {
        assert!((left[0][i] - c.powi(3) * cubic[i]).abs() < 1e-15, "left {i}");
        assert!((left[1][i] - c * i as f64 / n as f64).abs() < 1e-15, "left line {i}");
        assert!((right[1][i] - (c + (1.0 - c) * i as f64 / n as f64)).abs() < 1e-15, "right {i}");
    }
}

#[test]
fn a_cut_pieces_two_bases_agree() {
    // The piece's monomial coefficients are the uncut ones scaled; converting its Bernstein
    // coefficients (de Casteljau's) gives them too.
    let first = paper_vehicle_1();
    let seg = &first.segments()[1];
    let piece = seg.left_piece(0.3, 0.3 * seg.duration_s());
    let change = BasisChange::new(7);
    for axis in 0..4 {
        let converted = change.apply(piece.bernstein(axis));
        let scale = seg.bernstein(axis).iter().fold(1.0f64, |m, b| m.max(b.abs()));
        for (a, b) in converted.iter().zip(piece.coeffs(axis)) {
            assert!((a - b).abs() < 1e-12 * scale, "axis {axis}: {a} vs {b}");
        }
    }
}

#[test]
fn a_splice_is_the_plan_before_and_the_rest_after() {
    let (first, rest) = (paper_vehicle_1(), other());
    let scale = scales(&first);
    let rest_scale = scales(&rest);
    // Inside the second segment (the first ends at √2/0.5 ≈ 2.83 s).
    let switch_s = 3.3;
    let spliced = first.spliced(switch_s, &rest).unwrap();
    assert!((spliced.total_time_s() - (switch_s + rest.total_time_s())).abs() < 1e-12);
    for t in dense_times(0.0, switch_s, 3000) {
        assert_states_close(&spliced.eval(t), &first.eval(t), &scale, 1e-12, &format!("before, t = {t}"));
    }
    for t in dense_times(switch_s, spliced.total_time_s(), 3000).chain([spliced.total_time_s()]) {
        let expected = rest.eval(t - switch_s);
        assert_states_close(&spliced.eval(t), &expected, &rest_scale, 1e-12, &format!("after, t = {t}"));
    }
    // One whole segment of the first plan, one cut, then the rest's three.
    assert_eq!(spliced.segments().len(), 2 + 3);
    let cut = &spliced.segments()[1];
    assert!((cut.start_s() + cut.duration_s() - switch_s).abs() < 1e-15);
    // The cut piece, at its very end, is the first plan at the switch.
    assert_states_close(&cut.eval_tau(1.0), &first.eval(switch_s), &scale, 1e-12, "cut end");
    // Waypoints: the first plan's two reached before 3.3 s, then the rest's, one per boundary.
    let mut expected = first.waypoints_m()[..2].to_vec();
    expected.extend_from_slice(rest.waypoints_m());
    assert_eq!(spliced.waypoints_m(), &expected[..]);
    assert_eq!(spliced.waypoint_times_s().len(), spliced.waypoints_m().len());
    assert_eq!(spliced.waypoint_times_s()[2], switch_s);
}

#[test]
fn a_switch_at_a_boundary_cuts_nothing() {
    let (first, rest) = (paper_vehicle_1(), other());
    let boundary_s = first.waypoint_times_s()[2];
    let spliced = first.spliced(boundary_s, &rest).unwrap();
    assert_eq!(spliced.segments().len(), 2 + 3);
    assert_eq!(&spliced.segments()[..2], &first.segments()[..2]);
    assert_eq!(spliced.waypoints_m()[..2], first.waypoints_m()[..2]);
    assert!((spliced.total_time_s() - (boundary_s + rest.total_time_s())).abs() < 1e-12);
    // At the end it appends.
    let appended = first.spliced(first.total_time_s(), &rest).unwrap();
    assert_eq!(&appended.segments()[..4], first.segments());
    assert_eq!(appended.segments().len(), 4 + 3);
}

#[test]
fn a_switch_at_zero_is_the_rest_and_past_the_end_is_refused() {
    let (first, rest) = (paper_vehicle_1(), other());
    assert_eq!(first.spliced(0.0, &rest).unwrap(), rest);
    let end_s = first.total_time_s();
    for bad in [end_s + 1e-9, -1e-9, f64::NAN] {
        assert!(
            matches!(first.spliced(bad, &rest), Err(PlanError::OutsidePlan { what: "switch_s", .. })),
            "{bad}"
        );
    }
    let mut request = PlanRequest::new(vec![Vector3::zeros(), Vector3::x()], vec![1.0]);
    request.settings.order = 9;
    let ninth = plan(&request).unwrap();
    assert_eq!(first.spliced(1.0, &ninth), Err(PlanError::OrderMismatch { plan: 7, rest: 9 }));
}

#[test]
fn the_remainder_is_the_plan_from_its_start_on_and_splices_back() {
    let first = paper_vehicle_1();
    let scale = scales(&first);
    for from_s in [0.0, 1.7, first.waypoint_times_s()[1], 6.25, first.total_time_s() - 0.5] {
        let rest = first.remainder(from_s).unwrap();
        assert!((rest.total_time_s() - (first.total_time_s() - from_s)).abs() < 1e-12);
        for t in dense_times(0.0, rest.total_time_s(), 2000) {
            let what = format!("from {from_s}, t = {t}");
            assert_states_close(&rest.eval(t), &first.eval(from_s + t), &scale, 1e-12, &what);
        }
        let back = first.spliced(from_s, &rest).unwrap();
        // The first plan's waypoints, with the cut point between them unless it is one.
        let times = first.waypoint_times_s();
        let mut expected: Vec<Vector3<f64>> =
            first.waypoints_m().iter().zip(&times).filter(|(_, t)| **t < from_s).map(|(w, _)| *w).collect();
        if !times.contains(&from_s) {
            expected.push(first.eval(from_s).position_m);
        }
        expected
            .extend(first.waypoints_m().iter().zip(&times).filter(|(_, t)| **t >= from_s).map(|(w, _)| *w));
        assert_eq!(back.waypoints_m().len(), expected.len(), "from {from_s}");
        for (got, expected) in back.waypoints_m().iter().zip(&expected) {
            assert!((got - expected).norm() < 1e-12, "from {from_s}: {got} vs {expected}");
        }
        for t in dense_times(0.0, first.total_time_s(), 2000) {
            let what = format!("spliced back at {from_s}, t = {t}");
            assert_states_close(&back.eval(t), &first.eval(t), &scale, 1e-12, &what);
        }
    }
    assert!(first.remainder(first.total_time_s()).is_err());
}

#[test]
fn the_remainders_snap_cost_is_the_integral_over_the_rest() {
    let first = paper_vehicle_1();
    let from_s = 4.1;
    let rest = first.remainder(from_s).unwrap();
    // Simpson's rule on ‖p⁽⁴⁾‖² over [from, end], piece by piece between waypoints.
    let mut boundaries: Vec<f64> = first.waypoint_times_s().into_iter().filter(|&t| t > from_s).collect();
    boundaries.insert(0, from_s);
    let mut integral = 0.0;
    for pair in boundaries.windows(2) {
        let n = 2000;
        let h = (pair[1] - pair[0]) / n as f64;
        // Evaluated inside each piece, never across a boundary.
        let f = |k: usize| {
            let t = (pair[0] + k as f64 * h).clamp(pair[0] + 1e-12, pair[1] - 1e-12);
            first.eval(t).snap_mps4.norm_squared()
        };
        let odd: f64 = (1..n).step_by(2).map(f).sum();
        let even: f64 = (2..n).step_by(2).map(f).sum();
        integral += h / 3.0 * (f(0) + 4.0 * odd + 2.0 * even + f(n));
    }
    let cost = rest.snap_cost().total();
    assert!((cost - integral).abs() < 1e-9 * integral, "{cost} vs {integral}");
}

#[test]
fn a_held_plan_stands_still_then_flies_the_rest_later() {
    let plan = paper_vehicle_1();
    let scale = scales(&plan);
    // Inside the second segment, and exactly on the third waypoint.
    for at_s in [3.1, plan.waypoint_times_s()[2]] {
        let hold_s = 2.0;
        let held = plan.held(at_s, hold_s).unwrap();
        assert!((held.total_time_s() - (plan.total_time_s() + hold_s)).abs() < 1e-12);
        assert_eq!(held.segments().len() + 1, held.waypoints_m().len());
        let point = plan.eval(at_s);
        for k in 0..=100 {
            // At at_s itself the standstill has begun.
            let t = at_s * k.min(99) as f64 / 100.0;
            assert_states_close(&held.eval(t), &plan.eval(t), &scale, 1e-9, "before the hold");
            let during = held.eval(at_s + hold_s * k as f64 / 100.0);
            assert!((during.position_m - point.position_m).norm() < 1e-12, "{during:?}");
            assert!((during.yaw_rad - point.yaw_rad).abs() < 1e-12);
            if k > 0 && k < 100 {
                assert_eq!(during.velocity_mps, Vector3::zeros());
                assert_eq!(during.acceleration_mps2, Vector3::zeros());
            }
            let after = at_s + (plan.total_time_s() - at_s) * k as f64 / 100.0;
            assert_states_close(
                &held.eval(after + hold_s + 1e-9),
                &plan.eval(after + 1e-9),
                &scale,
                1e-7,
                "after",
            );
        }
    }
    assert!(matches!(plan.held(plan.total_time_s(), 1.0), Err(PlanError::OutsidePlan { .. })));
    assert!(matches!(plan.held(1.0, 0.0), Err(PlanError::NotPositive { .. })));
}
