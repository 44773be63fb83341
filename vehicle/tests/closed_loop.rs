//! The controller flying the physics: hover, steps, yaw, saturation, wind and trajectory
//! tracking. Expectations come from the physics and from the acceptance numbers (rotorpy's
//! Crazyflie SE(3) controller: 1.44 cm RMS, 2.9 cm max on the paper's trajectory).

use nalgebra::Vector3;
use rendezvous_common::frames::wrap_pi;
use rendezvous_vehicle::control::position::PositionGains;
use rendezvous_vehicle::{
    Controller, ControllerConfig, Quadrotor, Setpoint, State, VehicleModel, Wind, WindModel,
};
use std::f64::consts::FRAC_PI_2;

const DT_S: f64 = 1e-3;

fn model(name: &str) -> VehicleModel {
    VehicleModel::builtin(name).unwrap()
}

/// Flies for `duration_s` at 1 kHz, calling `check(t, quad)` after every step.
fn fly(
    quad: &mut Quadrotor,
    ctrl: &mut Controller,
    duration_s: f64,
    mut setpoint: impl FnMut(f64) -> Setpoint,
    mut wind: impl FnMut(f64) -> Vector3<f64>,
    mut check: impl FnMut(f64, &Quadrotor),
) {
    let steps = (duration_s / DT_S).round() as usize;
    for i in 0..steps {
        let t = i as f64 * DT_S;
        let cmd = ctrl.update(quad.state(), &setpoint(t), DT_S);
        quad.step(DT_S, cmd, wind(t));
        check(t + DT_S, quad);
    }
}

fn calm(_: f64) -> Vector3<f64> {
    Vector3::zeros()
}

#[test]
fn hover_holds_position_to_a_millimetre_for_ten_seconds() {
    for name in ["crazyflie", "quad500"] {
        let m = model(name);
        let home = Vector3::new(0.3, -0.2, 1.0);
        let mut quad = Quadrotor::hovering(m.clone(), home);
        let mut ctrl = Controller::new(&m);
        let mut worst: f64 = 0.0;
        fly(
            &mut quad,
            &mut ctrl,
            10.0,
            |_| Setpoint::hold(home, 0.0),
            calm,
            |_, q| {
                worst = worst.max((q.state().position_m - home).norm());
            },
        );
        assert!(worst < 1e-3, "{name}: drifted {worst} m");
        // The rotors settle at the hover speed m·g = 4·k·ω².
        let hover = m.hover_rotor_speed_radps();
        for w in quad.state().rotor_speeds_radps {
            assert!((w - hover).abs() / hover < 1e-3, "{name}: {w} vs {hover}");
        }
    }
}

#[test]
fn a_one_metre_step_settles_with_little_overshoot() {
    for name in ["crazyflie", "quad500"] {
        for dir in [Vector3::x(), Vector3::y(), Vector3::z(), -Vector3::z()] {
            let m = model(name);
            let start = Vector3::new(0.0, 0.0, 2.0);
            let goal = start + dir;
            let mut quad = Quadrotor::hovering(m.clone(), start);
            let mut ctrl = Controller::new(&m);
            let mut overshoot: f64 = 0.0;
            let mut off_axis: f64 = 0.0;
            fly(
                &mut quad,
                &mut ctrl,
                6.0,
                |_| Setpoint::hold(goal, 0.0),
                calm,
                |_, q| {
                    let p = q.state().position_m - start;
                    overshoot = overshoot.max(p.dot(&dir) - 1.0);
                    off_axis = off_axis.max((p - dir * p.dot(&dir)).norm());
                },
            );
            let error = (quad.state().position_m - goal).norm();
            println!("{name} 1 m step along {dir:?}: overshoot {:.1} mm", overshoot * 1e3);
            assert!(overshoot <= 0.10, "{name} {dir}: overshoot {overshoot} m");
            assert!(error < 0.01, "{name} {dir}: still {error} m off after 6 s");
            assert!(off_axis < 0.05, "{name} {dir}: strayed {off_axis} m sideways");
        }
    }
}

#[test]
fn yaw_steps_settle() {
    for name in ["crazyflie", "quad500"] {
        for target in [FRAC_PI_2, -FRAC_PI_2, 3.0] {
            let m = model(name);
            let home = Vector3::new(0.0, 0.0, 1.0);
            let mut quad = Quadrotor::hovering(m.clone(), home);
            let mut ctrl = Controller::new(&m);
            let mut overshoot: f64 = 0.0;
            let mut drift: f64 = 0.0;
            fly(
                &mut quad,
                &mut ctrl,
                4.0,
                |_| Setpoint::hold(home, target),
                calm,
                |_, q| {
                    let yaw = q.state().yaw_rad();
                    overshoot = overshoot.max(wrap_pi(yaw - target) * target.signum());
                    drift = drift.max((q.state().position_m - home).norm());
                },
            );
            let error = wrap_pi(quad.state().yaw_rad() - target).abs();
            println!("{name} yaw step to {target:.2} rad: overshoot {overshoot:.4} rad");
            assert!(error < 0.01, "{name} {target}: yaw error {error} rad");
            assert!(overshoot < 0.1 * target.abs(), "{name} {target}: overshoot {overshoot} rad");
            assert!(drift < 0.02, "{name} {target}: position drift {drift} m");
        }
    }
}

#[test]
fn a_huge_step_saturates_but_stays_stable_and_finite() {
    let m = model("crazyflie");
    let limits = ControllerConfig::default().limits;
    let start = Vector3::new(0.0, 0.0, 5.0);
    let goal = Vector3::new(100.0, -80.0, 60.0);
    let mut quad = Quadrotor::hovering(m.clone(), start);
    let mut ctrl = Controller::new(&m);
    let mut saturated = false;
    let mut worst_tilt: f64 = 0.0;
    fly(
        &mut quad,
        &mut ctrl,
        10.0,
        |_| Setpoint::hold(goal, 1.0),
        calm,
        |_, q| {
            let s = q.state();
            assert!(s.is_finite());
            worst_tilt = worst_tilt.max((s.attitude * Vector3::z()).z.acos());
            let xy = s.velocity_mps.xy().norm();
            assert!(xy < limits.max_speed_xy_mps + 0.5, "horizontal speed {xy}");
            assert!(s.velocity_mps.z < limits.max_speed_up_mps + 0.5, "climb {}", s.velocity_mps.z);
        },
    );
    // Demand beyond what the motors give, in every possible way at once.
    let mut absurd = Setpoint::hold(goal, -2.0);
    absurd.acceleration_mps2 = [Some(1e4), Some(-1e4), Some(1e4)];
    fly(
        &mut quad,
        &mut ctrl,
        1.0,
        |_| absurd,
        calm,
        |_, q| {
            assert!(q.state().is_finite());
            worst_tilt = worst_tilt.max((q.state().attitude * Vector3::z()).z.acos());
            saturated |= q.state().rotor_speeds_radps.iter().any(|w| *w > 0.99 * 2500.0);
        },
    );
    assert!(saturated);
    assert!(worst_tilt < limits.max_tilt_rad + 0.2, "tilted {worst_tilt} rad");
    // And it comes back to a sane hover once asked for one.
    let here = quad.state().position_m;
    fly(&mut quad, &mut ctrl, 10.0, |_| Setpoint::hold(here, 0.0), calm, |_, _| {});
    assert!((quad.state().position_m - here).norm() < 0.05);
    assert!(quad.state().velocity_mps.norm() < 0.01);
}

#[test]
fn wind_pushes_downwind_and_the_controller_recovers() {
    let m = model("crazyflie");
    let home = Vector3::new(0.0, 0.0, 1.0);
    let mut quad = Quadrotor::hovering(m.clone(), home);
    let mut ctrl = Controller::new(&m);
    // A 2 s gust of 4 m/s toward north-east.
    let gust = Vector3::new(4.0, 4.0, 0.0) / 2f64.sqrt();
    let mut max_downwind: f64 = 0.0;
    let mut max_upwind: f64 = 0.0;
    fly(
        &mut quad,
        &mut ctrl,
        6.0,
        |_| Setpoint::hold(home, 0.0),
        |t| if (1.0..3.0).contains(&t) { gust } else { Vector3::zeros() },
        |_, q| {
            let along = (q.state().position_m - home).dot(&gust.normalize());
            max_downwind = max_downwind.max(along);
            max_upwind = max_upwind.max(-along);
        },
    );
    // Drag 0.005 N/(m/s) · 4 m/s on 0.03 kg is 0.67 m/s²: over k_p = 25/s² that is 2.7 cm.
    assert!(max_downwind > 0.01, "pushed only {max_downwind} m");
    assert!(max_downwind < 0.05, "pushed {max_downwind} m");
    assert!(max_upwind < 0.3 * max_downwind, "swung back {max_upwind} m");
    let error = (quad.state().position_m - home).norm();
    assert!(error < 1e-3, "{error} m off after the gust");
}

#[test]
fn steady_gusty_wind_with_the_integral_on_is_held() {
    let m = model("crazyflie");
    let home = Vector3::new(0.0, 0.0, 1.0);
    let config = ControllerConfig {
        position: PositionGains { ki_xy_per_s3: 20.0, ki_z_per_s3: 20.0, ..PositionGains::default() },
        ..ControllerConfig::default()
    };
    let mut quad = Quadrotor::hovering(m.clone(), home);
    let mut ctrl = Controller::with_config(&m, config).unwrap();
    let mut wind = Wind::new(
        WindModel { mean_mps: [2.0, -1.0, 0.0], gust_std_mps: [0.3, 0.3, 0.1], gust_time_constant_s: 2.0 },
        42,
    )
    .unwrap();
    let mut late_worst: f64 = 0.0;
    fly(
        &mut quad,
        &mut ctrl,
        15.0,
        |_| Setpoint::hold(home, 0.0),
        |_| wind.advance(DT_S),
        |t, q| {
            if t > 8.0 {
                late_worst = late_worst.max((q.state().position_m - home).norm());
            }
        },
    );
    assert!(late_worst < 0.01, "{late_worst} m off in steady wind");
}

/// A rest-to-rest 7th-order smoothstep through the paper's waypoints, each leg's duration
/// proportional to its length, 13 s in all: position, velocity, acceleration, jerk.
fn waypoint_smoothstep(t: f64) -> [Vector3<f64>; 4] {
    let waypoints = [
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(1.0, 1.0, 1.0),
        Vector3::new(0.5, 1.0, 2.0),
        Vector3::new(0.5, 1.0, 3.0),
        Vector3::new(0.0, 2.0, 3.0),
    ];
    let total_s = 13.0;
    let lengths: Vec<f64> = waypoints.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let total_m: f64 = lengths.iter().sum();
    let mut t0 = 0.0;
    for (i, len) in lengths.iter().enumerate() {
        let leg_s = total_s * len / total_m;
        if t < t0 + leg_s || i == lengths.len() - 1 {
            let u = ((t - t0) / leg_s).clamp(0.0, 1.0);
            // s(u) = 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷: zero velocity, acceleration and jerk at both ends.
            let s = u.powi(4) * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u.powi(3));
            let ds = u.powi(3) * (140.0 - 420.0 * u + 420.0 * u * u - 140.0 * u.powi(3));
            let dds = u * u * (420.0 - 1680.0 * u + 2100.0 * u * u - 840.0 * u.powi(3));
            let ddds = u * (840.0 - 5040.0 * u + 8400.0 * u * u - 4200.0 * u.powi(3));
            let d = waypoints[i + 1] - waypoints[i];
            return [
                waypoints[i] + d * s,
                d * (ds / leg_s),
                d * (dds / leg_s.powi(2)),
                d * (ddds / leg_s.powi(3)),
            ];
        }
        t0 += leg_s;
    }
    unreachable!("the last leg catches every t")
}

/// A lemniscate of Gerono, 2 m by 0.5 m at 1 m height, period 10 s (peak speed 0.7 m/s).
fn lemniscate(t: f64) -> [Vector3<f64>; 4] {
    let w = std::f64::consts::TAU / 10.0;
    let (s, c) = (w * t).sin_cos();
    let (s2, c2) = (2.0 * w * t).sin_cos();
    // x = sin(ωt), y = sin(ωt)·cos(ωt)/2 = sin(2ωt)/4.
    [
        Vector3::new(s, 0.25 * s2, 1.0),
        Vector3::new(w * c, 0.5 * w * c2, 0.0),
        Vector3::new(-w * w * s, -w * w * s2, 0.0),
        Vector3::new(-w.powi(3) * c, -2.0 * w.powi(3) * c2, 0.0),
    ]
}

/// RMS and max position error [m] flying `reference` for `duration_s`.
fn tracking_error(
    name: &str,
    config: ControllerConfig,
    reference: impl Fn(f64) -> [Vector3<f64>; 4],
    duration_s: f64,
    jerk: bool,
) -> (f64, f64) {
    let m = model(name);
    // Start on the reference: in place, at its speed (its acceleration is zero at t = 0).
    let [p0, v0, ..] = reference(0.0);
    let mut start = State::hovering(&m, p0);
    start.velocity_mps = v0;
    let mut quad = Quadrotor::with_state(m.clone(), start);
    let mut ctrl = Controller::with_config(&m, config).unwrap();
    let (mut sum_sq, mut max, mut n): (f64, f64, usize) = (0.0, 0.0, 0);
    fly(
        &mut quad,
        &mut ctrl,
        duration_s,
        |t| {
            let [p, v, a, j] = reference(t);
            let sp = Setpoint::trajectory(p, v, a, 0.0);
            if jerk { sp.with_jerk(j) } else { sp }
        },
        calm,
        |t, q| {
            let e = (q.state().position_m - reference(t)[0]).norm();
            sum_sq += e * e;
            max = max.max(e);
            n += 1;
        },
    );
    ((sum_sq / n as f64).sqrt(), max)
}

#[test]
fn tracks_a_smooth_trajectory_through_the_papers_waypoints() {
    // The paper's law as the ground will use it (pos + vel + acc, no jerk), with and
    // without the drag feedforward, and with jerk for body-rate feedforward.
    for (jerk, drag_feedforward) in [(false, false), (false, true), (true, true)] {
        let config = ControllerConfig { drag_feedforward, ..ControllerConfig::default() };
        let (rms, max) = tracking_error("crazyflie", config, waypoint_smoothstep, 13.0, jerk);
        println!(
            "waypoint smoothstep, jerk ff {jerk}, drag ff {drag_feedforward}: RMS {:.2} mm, max {:.2} mm",
            rms * 1e3,
            max * 1e3
        );
        assert!(rms <= 0.015 && max <= 0.03, "RMS {rms} m, max {max} m");
    }
}

#[test]
fn tracks_a_lemniscate() {
    for name in ["crazyflie", "quad500"] {
        let (rms, max) = tracking_error(name, ControllerConfig::default(), lemniscate, 20.0, true);
        println!("{name} lemniscate: RMS {:.2} mm, max {:.2} mm", rms * 1e3, max * 1e3);
        assert!(rms <= 0.015 && max <= 0.03, "{name}: RMS {rms} m, max {max} m");
    }
}

#[test]
fn a_250_hz_position_loop_tracks_as_well_as_one_at_the_physics_rate() {
    // The position loop at 250 Hz (the default) against the same loop on every 1 kHz step:
    // the outer loop's bandwidth is a few rad/s, so a 4 ms hold of its output must not
    // change the tracking by more than a small fraction of the error itself.
    for name in ["crazyflie", "quad500"] {
        for (label, reference, duration_s) in [
            ("smoothstep", waypoint_smoothstep as fn(f64) -> [Vector3<f64>; 4], 13.0),
            ("lemniscate", lemniscate, 20.0),
        ] {
            let every_step = ControllerConfig { position_period_s: 0.0, ..ControllerConfig::default() };
            let (rms_1khz, max_1khz) = tracking_error(name, every_step, reference, duration_s, true);
            let (rms_250hz, max_250hz) =
                tracking_error(name, ControllerConfig::default(), reference, duration_s, true);
            println!(
                "{name} {label}: RMS {:.3} mm at 1 kHz, {:.3} mm at 250 Hz; max {:.3} / {:.3} mm",
                rms_1khz * 1e3,
                rms_250hz * 1e3,
                max_1khz * 1e3,
                max_250hz * 1e3
            );
            assert!(rms_250hz <= rms_1khz * 1.1 + 2e-4, "{name} {label}: RMS {rms_250hz} vs {rms_1khz} m");
            assert!(max_250hz <= max_1khz * 1.1 + 5e-4, "{name} {label}: max {max_250hz} vs {max_1khz} m");
        }
    }
}

#[test]
fn takes_off_from_the_ground_and_lands_back() {
    let m = model("crazyflie");
    let mut quad = Quadrotor::new(m.clone());
    let mut ctrl = Controller::new(&m);
    let up = Vector3::new(0.0, 0.0, 1.0);
    fly(&mut quad, &mut ctrl, 4.0, |_| Setpoint::hold(up, 0.0), calm, |_, _| {});
    assert!((quad.state().position_m - up).norm() < 0.01);
    assert!(!quad.on_ground());
    // Descend at 0.5 m/s until the ground stops it.
    let mut touched_at = None;
    fly(
        &mut quad,
        &mut ctrl,
        4.0,
        |_| Setpoint::velocity(Vector3::new(0.0, 0.0, -0.5)),
        calm,
        |t, q| {
            assert!(q.state().position_m.z >= 0.0);
            if q.on_ground() && touched_at.is_none() {
                touched_at = Some(t);
            }
        },
    );
    assert!(touched_at.is_some_and(|t| t < 3.0), "touched at {touched_at:?}");
    assert!(quad.on_ground());
    assert!(quad.state().velocity_mps.norm() < 1e-9);
}

#[test]
fn a_long_hover_never_decays_into_subnormal_numbers() {
    // Errors that decay exponentially toward zero pass through subnormal numbers, which are
    // physically meaningless and make arithmetic many times slower; the state must skip them.
    let m = model("crazyflie");
    let start = State {
        position_m: Vector3::new(0.1, -0.1, 1.0),
        velocity_mps: Vector3::new(0.2, 0.1, 0.0),
        angular_velocity_radps: Vector3::new(0.5, -0.5, 0.3),
        ..State::hovering(&m, Vector3::zeros())
    };
    let mut quad = Quadrotor::with_state(m.clone(), start);
    let mut ctrl = Controller::new(&m);
    let target = Vector3::new(0.0, 0.0, 1.0);
    let subnormal = |v: f64| v != 0.0 && v.abs() < f64::MIN_POSITIVE;
    let mut found = 0;
    fly(
        &mut quad,
        &mut ctrl,
        300.0,
        |_| Setpoint::hold(target, 0.0),
        calm,
        |_, q| {
            let s = q.state();
            found += s
                .position_m
                .iter()
                .chain(s.velocity_mps.iter())
                .chain(s.attitude.coords.iter())
                .chain(s.angular_velocity_radps.iter())
                .chain(s.rotor_speeds_radps.iter())
                .filter(|v| subnormal(**v))
                .count();
        },
    );
    assert_eq!(found, 0, "subnormal state components over the flight");
}
