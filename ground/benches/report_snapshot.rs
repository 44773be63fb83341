//! What a report copy written in flight costs (`ground fly` rewrites the report every 0.5 s):
//! the report computed from every sample so far and serialised, which its writer does off
//! the event loop, and, for comparison, a copy of the whole flight log, which the loop would
//! make if it did not lend the writer its samples (it converts only the new ones). Rings of
//! 10, 100 and 250 vehicles, each flown (synthetically: its coordinated plan with a 3 cm
//! offset) at 50 Hz to the end of its plan, the largest a copy gets.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use rendezvous_ground::mission::flight_log::{FlightLog, TrackSample, VehicleOutcome};
use rendezvous_ground::output::report::FlightReport;
use rendezvous_ground::planning::team::plan_team;
use rendezvous_ground::scenario::Scenario;
use rendezvous_ground::scenario::generate::{RingSettings, ring_json};
use std::hint::black_box;

const SAMPLE_RATE_HZ: f64 = 50.0;

/// A ring of `vehicles`, every plan sampled to its end, the flown position 3 cm off.
fn flown_ring(vehicles: usize) -> FlightLog {
    let ring = ring_json(&RingSettings::new(vehicles, 1)).expect("valid ring");
    let scenario = Scenario::from_json(&ring, "generated ring").expect("valid ring");
    let team = plan_team(&scenario).expect("the ring plans");
    let mut log = FlightLog::of_team(&scenario.name, &team);
    for vehicle in &mut log.vehicles {
        let n = (vehicle.plan.total_time_s() * SAMPLE_RATE_HZ) as usize;
        vehicle.samples = (0..=n)
            .map(|k| {
                let t = k as f64 / SAMPLE_RATE_HZ;
                let planned = vehicle.plan.eval(t);
                TrackSample {
                    mission_time_s: t,
                    position_m: planned.position_m + Vector3::new(0.03, 0.0, 0.0),
                    velocity_mps: planned.velocity_mps,
                    attitude: None,
                }
            })
            .collect();
        vehicle.outcome = VehicleOutcome::InProgress;
    }
    log
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("report_snapshot");
    group.sample_size(10);
    for vehicles in [10, 100, 250] {
        let log = flown_ring(vehicles);
        let samples: usize = log.vehicles.iter().map(|v| v.samples.len()).sum();
        eprintln!("ring of {vehicles}: {samples} samples");
        group.bench_with_input(BenchmarkId::new("whole_log_copy", vehicles), &log, |b, log| {
            b.iter(|| black_box(log).clone())
        });
        group.bench_with_input(BenchmarkId::new("report_and_json", vehicles), &log, |b, log| {
            b.iter(|| {
                let report = FlightReport::of(black_box(log), None, 0.05, 1.0, None, 1.0);
                serde_json::to_string_pretty(&report).expect("serialises").len()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
