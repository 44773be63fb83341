//! Swarms of `vehicle` processes over real UDP: ten vehicles of a generated ring, flown by
//! `ground fly` at real time, arrive as planned with every telemetry stream at its rate.
//! (Larger swarms and their costs: `cargo bench -p rendezvous-tests --bench swarm`.)

use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use rendezvous_tests::load;
use rendezvous_tests::process::{binary, fly_and_report, private_copy, processes_of, ring_scenario};
use rendezvous_tests::scratch::{number, scratch_dir};
use rendezvous_tests::versus_plan::{ARRIVAL_TOLERANCE_S, FlightVersusPlan, SPREAD_AT_MOST_PLANNED_PLUS_S};
use rendezvous_vehicle::telemetry::DEFAULT_RATES_HZ;
use std::process::Command;

#[test]
fn ten_vehicles_at_real_time_arrive_as_planned_with_every_stream_at_its_rate() {
    const VEHICLES: usize = 10;
    // Rates, setpoint latency, socket drops and arrival times of ten processes: alone.
    let _heavy = load::heavy();
    let dir = scratch_dir("swarm", "ten");
    let scenario = dir.join("ring-10.json");
    ring_scenario(VEHICLES, 1, &scenario);
    let vehicle = private_copy("vehicle", &dir, "vehicle-under-test");
    let mut ground = Command::new(binary("ground"));
    ground
        .arg("fly")
        .arg(&scenario)
        .args(["--free-ports", "--gcs-target", "none", "--hold-s", "1"])
        .arg("--vehicle-bin")
        .arg(&vehicle);
    let report = fly_and_report(ground, &dir);
    assert_eq!(report["ending"], "completed");
    // Alone on the machine, ten vehicles are well within the ground's means.
    assert!(report["overload"].is_null(), "{}", report["overload"]);
    let vehicles = report["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), VEHICLES);
    // The generated ring's paths are rotations of one another, so their plans enter the
    // arrival radius together (a few ms apart from the file's 0.1 mm rounding): the flown
    // spread is the system's own.
    let flown = FlightVersusPlan::of(&report);
    eprintln!("versus plan, swarm of {VEHICLES}: {flown}");
    assert!(flown.planned_spread_s <= 0.005, "{flown}");
    flown.assert_spread_at_most_planned_plus(SPREAD_AT_MOST_PLANNED_PLUS_S);
    flown.assert_arrivals_within(ARRIVAL_TOLERANCE_S);
    // Worst RMS measured 0.27 and 0.31 cm; 3x.
    flown.assert_tracking_rms_at_most(0.0095);
    // The ground's socket had room for everything the vehicles sent.
    if cfg!(target_os = "linux") {
        assert_eq!(report["ground_socket_drops"], 0, "datagrams dropped at the ground's socket");
    }
    for v in vehicles {
        assert_eq!(v["status"], "completed", "{v}");
        assert!(number(&v["final_error_m"]) <= 0.05, "{v}");
        // Every stream the vehicle sends by default reaches the ground at its rate ±10 %.
        for (message_id, rate_hz) in DEFAULT_RATES_HZ {
            let name = MavMessage::default_message_from_id(message_id)
                .map(|m| m.message_name())
                .unwrap_or_else(|| panic!("message {message_id} is in the dialect"));
            let delivered = number(&v["telemetry_hz"][name]);
            assert!(
                (delivered - rate_hz).abs() <= 0.1 * rate_hz,
                "vehicle {}: {name} at {delivered} Hz, configured {rate_hz} Hz",
                v["id"]
            );
        }
        let setpoint_hz = number(&v["setpoint_hz"]);
        assert!((setpoint_hz - 50.0).abs() <= 5.0, "vehicle {}: setpoints at {setpoint_hz} Hz", v["id"]);
        // The next LOCAL_POSITION_NED (50 Hz) shows a setpoint: within a period or two.
        let p95_s = number(&v["setpoint_latency"]["p95_s"]);
        assert!(p95_s > 0.0 && p95_s <= 0.05, "vehicle {}: setpoint latency p95 {p95_s} s", v["id"]);
        assert!(number(&v["cpu"]["cpu_s"]) > 0.0, "{v}");
    }
    assert!(processes_of(&vehicle).is_empty(), "vehicles left running");
}
