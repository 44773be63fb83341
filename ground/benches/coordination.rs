//! The team pipeline of the paper's Figure 3 at scale: generated rings of 2 to 1 000 vehicles
//! (`generate::ring_geometry`), each TP planning its vehicle and its CM reporting θ_i and Θ_i
//! (`plan_all`), the CU choosing θ* by the maximum (`coordinate`), every TP replanning to θ*
//! (`replan`), and the three together (`pipeline`). `plan_team` adds what `ground plan` does
//! besides (loading the model, checking limits and the closest approach of every pair) for
//! the scenarios a file can hold (up to 250 vehicles, PX4's MAV_SYS_ID range).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use rendezvous_common::model::VehicleModel;
use rendezvous_common::px4::MAX_VEHICLES;
use rendezvous_ground::planning::coordination::{
    Capabilities, CoordinationFunction, CoordinationManager, CoordinationReport, CoordinationUnit,
};
use rendezvous_ground::planning::plan::{EndState, PlanRequest, Trajectory, plan, time_alloc};
use rendezvous_ground::planning::team::{capabilities, plan_team};
use rendezvous_ground::scenario::generate::{RING_V_PRE_MPS, RingSettings, ring, ring_geometry};
use std::hint::black_box;

/// Team sizes benchmarked.
const TEAM_SIZES: [usize; 4] = [2, 10, 100, 1000];
const SEED: u64 = 1;

struct Team {
    managers: Vec<CoordinationManager>,
    requests: Vec<PlanRequest>,
}

/// The ring of `n` vehicles as the TPs and CMs see it (rest to rest, uniform allocation,
/// crazyflie limits); ids wrap beyond 250, which only labels the reports.
fn team(n: usize) -> Team {
    let geometry = ring_geometry(&RingSettings::new(n, SEED)).expect("valid ring settings");
    let scenario = ring(&RingSettings::new(2, SEED)).expect("valid ring");
    let model = VehicleModel::builtin("crazyflie").expect("built-in model");
    let limits: Capabilities = capabilities(&scenario.vehicles[0], &model);
    let mut managers = Vec::with_capacity(n);
    let mut requests = Vec::with_capacity(n);
    for (index, waypoints) in geometry.waypoints_m.iter().enumerate() {
        let waypoints: Vec<Vector3<f64>> = waypoints.iter().map(|w| Vector3::from(*w)).collect();
        let times = time_alloc::uniform(&waypoints, RING_V_PRE_MPS).expect("valid waypoints");
        let mut request = PlanRequest::new(waypoints, times);
        request.start = EndState::rest();
        request.end = EndState::rest();
        requests.push(request);
        let vehicle_id = (index % MAX_VEHICLES + 1) as u8;
        managers.push(CoordinationManager { vehicle_id, capabilities: limits, arrival_offset_s: 0.0 });
    }
    Team { managers, requests }
}

/// TP and CM of every vehicle: its own plan and its report.
fn plan_all(team: &Team) -> (Vec<Trajectory>, Vec<CoordinationReport>) {
    let plans: Vec<Trajectory> = team.requests.iter().map(|r| plan(r).expect("ring plans")).collect();
    let reports = team.managers.iter().zip(&plans).map(|(manager, plan)| manager.report(plan)).collect();
    (plans, reports)
}

fn coordinate(reports: &[CoordinationReport]) -> Vec<f64> {
    let unit = CoordinationUnit { function: CoordinationFunction::Max };
    unit.coordinate(reports).expect("a common mission time").mission_times_s
}

/// Every TP replans to its mission time (exact time scaling: no inequalities here).
fn replan(plans: &[Trajectory], mission_times_s: &[f64]) -> Vec<Trajectory> {
    plans
        .iter()
        .zip(mission_times_s)
        .map(|(plan, &time_s)| plan.time_scaled(time_s / plan.total_time_s()))
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("coordination");
    group.sample_size(10);
    for n in TEAM_SIZES {
        let team = team(n);
        let (plans, reports) = plan_all(&team);
        let mission_times_s = coordinate(&reports);
        group.bench_with_input(BenchmarkId::new("plan_all", n), &team, |b, team| b.iter(|| plan_all(team)));
        group.bench_with_input(BenchmarkId::new("coordinate", n), &reports, |b, reports| {
            b.iter(|| coordinate(black_box(reports)))
        });
        group.bench_with_input(BenchmarkId::new("replan", n), &plans, |b, plans| {
            b.iter(|| replan(black_box(plans), &mission_times_s))
        });
        group.bench_with_input(BenchmarkId::new("pipeline", n), &team, |b, team| {
            b.iter(|| {
                let (plans, reports) = plan_all(team);
                replan(&plans, &coordinate(&reports))
            })
        });
        if n <= MAX_VEHICLES {
            let scenario = ring(&RingSettings::new(n, SEED)).expect("valid ring");
            group.bench_with_input(BenchmarkId::new("plan_team", n), &scenario, |b, scenario| {
                b.iter(|| plan_team(black_box(scenario)).expect("ring plans"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
