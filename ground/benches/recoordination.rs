//! One re-coordination in flight as the mission executor runs it (`recoordinate_team`): the
//! CU's new θ* from every CM's ETA and every TP replanning the rest of its path to it and
//! splicing it on, at a
//! switch 3 s into the flight with one vehicle 0.3 s late, for the paper's two vehicles and a
//! generated ring of 100.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rendezvous_ground::mission::flight::{RecoordinatingVehicle, RecoordinationRequest, recoordinate_team};
use rendezvous_ground::planning::coordination::CoordinationFunction;
use rendezvous_ground::planning::plan::{PlanRequest, Trajectory};
use rendezvous_ground::planning::recoordination::{InFlightReport, RestTiming};
use rendezvous_ground::planning::team::{plan_request, plan_team};
use rendezvous_ground::scenario::Scenario;
use rendezvous_ground::scenario::generate::{RingSettings, ring_json};
use std::hint::black_box;

/// When the CU re-coordinates, and the TPs switch. [s]
const SWITCH_S: f64 = 3.0;
/// How late the first vehicle is. [s]
const LATE_S: f64 = 0.3;

/// A team in flight at the switch: its problems and what the executor asks of the CU and TPs.
struct Flight {
    requests: Vec<PlanRequest>,
    request: RecoordinationRequest,
}

fn flight(scenario: &Scenario) -> Flight {
    let team = plan_team(scenario).expect("the scenario plans");
    let requests =
        scenario.vehicles.iter().map(|vehicle| plan_request(scenario, vehicle).expect("it plans")).collect();
    let theta_star_s = team.theta_star_s.expect("the scenario coordinates");
    let vehicles = team
        .vehicles
        .iter()
        .enumerate()
        .map(|(index, vehicle)| {
            let lag_s = if index == 0 { LATE_S } else { 0.0 };
            let eta_s = theta_star_s + vehicle.report.arrival_offset_s + lag_s;
            let plan: Trajectory = vehicle.coordinated.clone();
            let remaining = plan.remainder(SWITCH_S - lag_s).expect("in flight");
            RecoordinatingVehicle {
                vehicle: index,
                report: InFlightReport::new(&vehicle.report, eta_s, remaining.snap_cost().total()),
                plan,
                measured: None,
                keep_plan: false,
                lateness_s: lag_s,
            }
        })
        .collect();
    let request = RecoordinationRequest {
        now_s: SWITCH_S - 0.12,
        switch_s: SWITCH_S,
        theta_star_s,
        vehicles,
        spread_s: LATE_S,
        reason: "the ETAs spread".to_owned(),
        timing: RestTiming::Uniform,
    };
    Flight { requests, request }
}

/// The CU's new θ*, then every TP's new plan.
fn recoordinate_once(flight: &Flight) -> (f64, Vec<(usize, Trajectory)>) {
    recoordinate_team(CoordinationFunction::Max, &flight.request, &flight.requests).expect("the team replans")
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("recoordination");
    group.sample_size(10);
    let ring =
        ring_json(&RingSettings { vehicles: 100, seed: 1, ..RingSettings::new(100, 1) }).expect("valid ring");
    let scenarios = [
        ("paper", Scenario::paper()),
        ("ring-100", Scenario::from_json(&ring, "generated ring of 100").expect("valid ring")),
    ];
    for (name, scenario) in scenarios {
        let flight = flight(&scenario);
        group.bench_with_input(BenchmarkId::new("recoordinate_and_replan", name), &flight, |b, flight| {
            b.iter(|| recoordinate_once(black_box(flight)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
