//! The paper's experiment in one process: the ground's minimum-snap plans, coordinated to θ*,
//! flown by the vehicle's PD + feedforward controller on the Crazyflie model at 1 kHz.

use nalgebra::Vector3;
use rendezvous_ground::planning::plan::Trajectory;
use rendezvous_ground::planning::team::plan_team;
use rendezvous_ground::scenario::{CoordinationConfig, Scenario};
use rendezvous_tests::flight::fly_plan;
use rendezvous_tests::load;
use rendezvous_vehicle::VehicleModel;

const DT_S: f64 = 1e-3;

#[test]
fn the_papers_uav_1_is_tracked_within_a_few_millimetres() {
    let _light = load::light();
    let team = plan_team(&Scenario::paper()).unwrap();
    let plan = &team.vehicles[0].coordinated;
    let model = VehicleModel::builtin("crazyflie").unwrap();
    let record = fly_plan(&model, plan, DT_S, 0.0);
    let (rms_m, max_m) = record.tracking_error_m(plan.total_time_s());
    eprintln!("UAV 1 tracking: RMS {:.2} mm, max {:.2} mm", rms_m * 1e3, max_m * 1e3);
    // rotorpy's Crazyflie with its SE(3) controller: 1.44 cm RMS, 2.9 cm max on this path.
    // Ours, measured: 1.87 mm RMS, 3.32 mm max, the same every run (one process, no clock);
    // a third more allowed, so a retuned controller that tracks worse fails here.
    assert!(rms_m <= 0.0025, "RMS tracking error {rms_m} m");
    assert!(max_m <= 0.0045, "max tracking error {max_m} m");
}

#[test]
fn coordinated_vehicles_arrive_together_and_uncoordinated_ones_do_not() {
    let _light = load::light();
    let model = VehicleModel::builtin("crazyflie").unwrap();
    let target = Vector3::new(0.0, 2.0, 3.0);
    // (flown, planned) arrival of each vehicle: the first moment within the arrival radius of
    // the target after which it stays there; flown as the ground measures it (between two
    // steps), planned by dense sampling.
    let arrivals = |scenario: &Scenario| -> Vec<(f64, f64)> {
        let team = plan_team(scenario).unwrap();
        team.vehicles
            .iter()
            .map(|vehicle| {
                let record = fly_plan(&model, &vehicle.coordinated, DT_S, 2.0);
                let log = record.vehicle_log(vehicle);
                assert_eq!(log.target_m(), target, "vehicle {} ends at the target", vehicle.vehicle_id);
                let flown = log.arrival_time_s(scenario.arrival_radius_m);
                let planned = planned_arrival_s(&vehicle.coordinated, &target, scenario.arrival_radius_m);
                (flown.expect("the vehicle settles at the target"), planned)
            })
            .collect()
    };
    let spread = |times: &[(f64, f64)]| {
        let flown = times.iter().map(|(flown, _)| *flown);
        flown.clone().fold(f64::MIN, f64::max) - flown.fold(f64::MAX, f64::min)
    };

    let coordinated = Scenario::paper();
    let together = arrivals(&coordinated);
    eprintln!("coordinated arrivals (flown, planned) [s]: {together:?}");
    // Measured 5.0 and 1.5 ms early, every run: 10 ms allowed.
    for (flown, planned) in &together {
        assert!((flown - planned).abs() <= 0.01, "flown {flown} s, planned {planned} s");
    }
    // Both plans end at θ*, but they enter the arrival radius at their own speeds (68 ms
    // apart): the flown spread is theirs, to 10 ms (measured 64.0 ms).
    let planned_spread = (together[0].1 - together[1].1).abs();
    assert!((spread(&together) - planned_spread).abs() <= 0.01, "arrivals {together:?}");

    let mut uncoordinated = coordinated.clone();
    uncoordinated.coordination = CoordinationConfig::None;
    let apart = arrivals(&uncoordinated);
    // Each keeps its own θ_i = L_i / v_pre: they finish (L₁ − L₂)/v_pre = 1.59 s apart.
    assert!(spread(&apart) > 1.0, "arrivals {apart:?}");
}

/// When the plan itself enters the ball around the target for good, by dense sampling. [s]
fn planned_arrival_s(plan: &Trajectory, target: &Vector3<f64>, radius_m: f64) -> f64 {
    let steps = 100_000;
    let time = |k: usize| plan.total_time_s() * k as f64 / steps as f64;
    let last_outside =
        (0..=steps).rev().find(|&k| (plan.eval(time(k)).position_m - target).norm() > radius_m);
    last_outside.map_or(0.0, |k| time(k + 1))
}
