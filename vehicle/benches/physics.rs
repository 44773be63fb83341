//! Physics and control cost: one 1 kHz step, and the real-time factor of a 10 s flight.
//!
//! The `hover_10s` and `track_10s` groups report throughput in "elements" that are simulated
//! seconds, so criterion's elem/s figure is the real-time factor (goal ≥ 5000×).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use rendezvous_vehicle::{Controller, Quadrotor, Setpoint, VehicleModel};
use std::hint::black_box;

const DT_S: f64 = 1e-3;

/// The Crazyflie with a battery that outlasts any benchmark: millions of steps are hours of
/// sim time, and a flat battery would stop the motors and time a vehicle lying on the ground.
fn model() -> VehicleModel {
    let mut model = VehicleModel::builtin("crazyflie").unwrap();
    model.battery.capacity_mah = 1e12;
    model
}

fn step(c: &mut Criterion) {
    let model = model();
    let mut quad = Quadrotor::hovering(model.clone(), Vector3::new(0.0, 0.0, 1.0));
    let mut ctrl = Controller::new(&model);
    let setpoint = Setpoint::hold(Vector3::new(0.0, 0.0, 1.0), 0.0);
    let hover = [model.hover_rotor_speed_radps(); 4];
    c.bench_function("physics_step_1khz", |b| {
        b.iter(|| quad.step(black_box(DT_S), black_box(hover), Vector3::zeros()))
    });
    c.bench_function("control_update", |b| {
        b.iter(|| ctrl.update(black_box(quad.state()), black_box(&setpoint), DT_S))
    });
    c.bench_function("physics_and_control_step_1khz", |b| {
        b.iter(|| {
            let cmd = ctrl.update(quad.state(), black_box(&setpoint), DT_S);
            quad.step(DT_S, cmd, Vector3::zeros());
        })
    });
}

/// 10 s at 1 kHz following `setpoint(t)`.
fn fly(model: &VehicleModel, setpoint: impl Fn(f64) -> Setpoint) -> Vector3<f64> {
    let mut quad = Quadrotor::hovering(model.clone(), Vector3::new(0.0, 0.0, 1.0));
    let mut ctrl = Controller::new(model);
    for i in 0..10_000 {
        let sp = setpoint(i as f64 * DT_S);
        let cmd = ctrl.update(quad.state(), &sp, DT_S);
        quad.step(DT_S, cmd, Vector3::zeros());
    }
    quad.state().position_m
}

fn real_time_factor(c: &mut Criterion) {
    let model = model();
    let mut group = c.benchmark_group("real_time_factor");
    group.throughput(Throughput::Elements(10)); // simulated seconds per iteration
    group.sample_size(20);
    group.bench_function("hover_10s", |b| {
        b.iter(|| fly(&model, |_| Setpoint::hold(Vector3::new(0.0, 0.0, 1.0), 0.0)))
    });
    group.bench_function("track_circle_10s", |b| {
        // A 0.5 m/s circle of radius 0.5 m with full feedforward.
        b.iter(|| {
            fly(&model, |t| {
                let w = 1.0;
                let (s, c) = (w * t).sin_cos();
                Setpoint::trajectory(
                    Vector3::new(0.5 * c - 0.5, 0.5 * s, 1.0),
                    Vector3::new(-0.5 * w * s, 0.5 * w * c, 0.0),
                    Vector3::new(-0.5 * w * w * c, -0.5 * w * w * s, 0.0),
                    0.0,
                )
            })
        })
    });
    group.finish();
}

criterion_group!(benches, step, real_time_factor);
criterion_main!(benches);
