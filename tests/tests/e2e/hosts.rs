//! Vehicles as separate hosts: each `vehicle` bound to its own loopback address with the
//! same ports (as PX4 SITL instance 0 on separate machines), the ground attached to them by
//! address with `--vehicle-hosts`.

use rendezvous_tests::load;
use rendezvous_tests::process::{VehicleProcess, binary, fly_and_report, port_free_on_all, ring_scenario};
use rendezvous_tests::scratch::scratch_dir;
use rendezvous_tests::versus_plan::{ARRIVAL_TOLERANCE_S, FlightVersusPlan, SPREAD_AT_MOST_PLANNED_PLUS_S};
use serde_json::Value;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::process::Command;

#[test]
fn three_vehicles_on_their_own_addresses_with_the_same_ports_fly_together() {
    // Arrival times at real time, each within 25 ms of its plan: alone, as it used to run.
    let _heavy = load::heavy();
    let dir = scratch_dir("hosts", "three");
    let hosts: Vec<IpAddr> = (2..=4).map(|last| IpAddr::V4(Ipv4Addr::new(127, 0, 0, last))).collect();
    // The same two ports on every host, free on all three (PX4's 18570 and 14580 would be
    // the same, but a test takes free ports).
    let gcs_port = port_free_on_all(&hosts);
    let api_port = loop {
        let port = port_free_on_all(&hosts);
        if port != gcs_port {
            break port;
        }
    };
    let scenario_path = dir.join("ring-3.json");
    ring_scenario(3, 7, &scenario_path);
    let scenario: Value = serde_json::from_str(&std::fs::read_to_string(&scenario_path).unwrap()).unwrap();
    let mut vehicles = Vec::new();
    for (host, vehicle) in hosts.iter().zip(scenario["vehicles"].as_array().unwrap()) {
        let start = &vehicle["waypoints_m"][0];
        let spawn = format!("{},{},{}", start[0], start[1], start[2]);
        let started = VehicleProcess::spawn(&[
            "--bind-ip",
            &host.to_string(),
            "--gcs-port",
            &gcs_port.to_string(),
            "--api-port",
            &api_port.to_string(),
            "--sysid",
            &vehicle["id"].to_string(),
            "--spawn",
            &spawn,
        ]);
        assert_eq!(started.api, SocketAddr::new(*host, api_port));
        assert_eq!(started.gcs, SocketAddr::new(*host, gcs_port));
        vehicles.push(started);
    }
    // The vehicles push to nobody: the ground greets each at its host and listens where the
    // greeting came from.
    let mut ground = Command::new(binary("ground"));
    ground
        .arg("fly")
        .arg(&scenario_path)
        .args(["--attach", "--vehicle-hosts", "127.0.0.2-4", "--vehicle-port", &api_port.to_string()])
        .args(["--listen", "127.0.0.1:0", "--hold-s", "0.5"]);
    let report = fly_and_report(ground, &dir);
    assert_eq!(report["ending"], "completed");
    // The generated ring's paths are rotations of one another, so their plans enter the
    // arrival radius together (a few ms apart from the file's 0.1 mm rounding): the flown
    // spread is the system's own.
    let flown = FlightVersusPlan::of(&report);
    eprintln!("versus plan, hosts: {flown}");
    assert!(flown.planned_spread_s <= 0.005, "{flown}");
    flown.assert_spread_at_most_planned_plus(SPREAD_AT_MOST_PLANNED_PLUS_S);
    flown.assert_arrivals_within(ARRIVAL_TOLERANCE_S);
    // Worst RMS measured 0.07 and 0.25 cm; 3x.
    flown.assert_tracking_rms_at_most(0.0075);
    let flown: Vec<&Value> = report["vehicles"].as_array().unwrap().iter().collect();
    assert_eq!(flown.len(), 3);
    for v in flown {
        assert_eq!(v["status"], "completed", "{v}");
    }
    for vehicle in &mut vehicles {
        assert!(vehicle.try_wait().is_none(), "the ground does not end vehicles it did not start");
    }
}
