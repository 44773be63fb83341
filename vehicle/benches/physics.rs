//! Physics and control cost: one 1 kHz step, and the real-time factor of a 10 s flight, for
//! one vehicle and for 100 flown together in one process; and the whole core (`Sim::tick`:
//! autopilot, physics and the telemetry it builds) for one sim second, with PX4 SITL's two
//! links and with the API link alone, whose ratio is what the GCS link's streams cost.
//!
//! The `hover_10s` and `track_10s` groups report throughput in "elements" that are simulated
//! seconds, so criterion's elem/s figure is the real-time factor (goal ≥ 5000×).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use rendezvous_vehicle::streams::LinkMode;
use rendezvous_vehicle::{Controller, Incoming, Quadrotor, Setpoint, Sim, SimConfig, VehicleModel};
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

/// The circle of `track_circle_10s` for vehicle `index` of a team, each on its own centre
/// and phase so that no two vehicles fly the same states.
fn team_circle(index: usize, t: f64) -> Setpoint {
    let w = 1.0;
    let phase = index as f64 * 0.1;
    let (s, c) = (w * t + phase).sin_cos();
    let centre = Vector3::new(2.0 * (index % 10) as f64, 2.0 * (index / 10) as f64, 1.0);
    Setpoint::trajectory(
        centre + Vector3::new(0.5 * c, 0.5 * s, 0.0),
        Vector3::new(-0.5 * w * s, 0.5 * w * c, 0.0),
        Vector3::new(-0.5 * w * w * c, -0.5 * w * w * s, 0.0),
        0.0,
    )
}

/// Vehicles flown together in one process by `real_time_factor_team`.
const TEAM_SIZE: usize = 100;

/// 100 vehicles stepped in lockstep in one process, 10 s at 1 kHz each: the team's real-time
/// factor (simulated seconds of the whole team per wall second).
fn real_time_factor_team(c: &mut Criterion) {
    let model = model();
    let mut group = c.benchmark_group("real_time_factor");
    group.throughput(Throughput::Elements(10));
    group.sample_size(10);
    group.bench_function("track_circle_10s_100_vehicles", |b| {
        b.iter(|| {
            let mut team: Vec<(Quadrotor, Controller)> = (0..TEAM_SIZE)
                .map(|index| {
                    let start = team_circle(index, 0.0).position_m.map(|p| p.unwrap_or(0.0));
                    (Quadrotor::hovering(model.clone(), Vector3::from(start)), Controller::new(&model))
                })
                .collect();
            for i in 0..10_000 {
                let t = i as f64 * DT_S;
                for (index, (quad, ctrl)) in team.iter_mut().enumerate() {
                    let cmd = ctrl.update(quad.state(), &team_circle(index, t), DT_S);
                    quad.step(DT_S, cmd, Vector3::zeros());
                }
            }
            team.iter().map(|(quad, _)| quad.state().position_m).sum::<Vector3<f64>>()
        })
    });
    group.finish();
}

/// One sim second of the whole core on the ground, disarmed (no peer speaks): what a vehicle
/// process computes between its sockets, per link configuration.
fn sim_second(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim_tick_1s");
    group.throughput(Throughput::Elements(1)); // simulated seconds per iteration
    group.sample_size(20);
    for (name, links) in
        [("gcs_and_api_links", LinkMode::PX4_SITL.to_vec()), ("api_link_only", vec![LinkMode::Onboard])]
    {
        let mut config = SimConfig::new(1);
        config.links = links;
        let mut sim = Sim::new(config).expect("the default configuration is valid");
        let steps = (1.0 / sim.step().as_secs_f64()).round() as usize;
        let inbox: Vec<Incoming<u32>> = Vec::new();
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut sent = 0;
                for _ in 0..steps {
                    sent += sim.tick(black_box(&inbox)).len();
                }
                sent
            })
        });
    }
    group.finish();
}

criterion_group!(benches, step, real_time_factor, real_time_factor_team, sim_second);
criterion_main!(benches);
