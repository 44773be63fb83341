//! The paper's flight through a faulty link: `ground fly --attach` with both vehicles behind
//! fault proxies (loss, delay with jitter, duplicates, reordering, a blackholed direction).

use rendezvous_common::proto::Px4Mode;
use rendezvous_tests::attached::ProxiedTeam;
use rendezvous_tests::gcs::runtime;
use rendezvous_tests::load;
use rendezvous_tests::process::wait_within;
use rendezvous_tests::proxy::{Direction, FaultModel};
use rendezvous_tests::scratch::{number, read_report, scratch_dir};
use rendezvous_tests::versus_plan::{FlightVersusPlan, SPREAD_TOLERANCE_S};
use serde_json::Value;
use std::process::Output;

fn describe(output: &Output) -> String {
    format!(
        "ground exited {}:\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// What one flight measured, printed for the record.
struct Measured {
    spread_s: f64,
    worst_rms_m: f64,
    worst_max_m: f64,
    first_setpoint_s: f64,
    /// LOCAL_POSITION_NED samples recorded per second of wall time, the fewer vehicle's. [Hz]
    telemetry_hz: f64,
}

fn measure(report: &Value) -> Measured {
    let vehicles = report["vehicles"].as_array().expect("vehicles");
    let wall_s = number(&report["wall_time_s"]);
    let per_vehicle = |key: &str| vehicles.iter().map(|v| number(&v[key])).fold(0.0, f64::max);
    Measured {
        spread_s: number(&report["arrival_spread_s"]),
        worst_rms_m: per_vehicle("tracking_rms_m"),
        worst_max_m: per_vehicle("tracking_max_m"),
        first_setpoint_s: number(&report["time_to_first_setpoint_s"]),
        telemetry_hz: vehicles.iter().map(|v| number(&v["samples"]) / wall_s).fold(f64::INFINITY, f64::min),
    }
}

/// Flies the paper's scenario with `faults` on every link both ways and checks that both
/// vehicles arrive within `arrival_tolerance_s` of their plans, spread as planned, and track
/// them with an RMS of at most `max_rms_m`.
fn fly_the_paper_through(
    name: &str,
    faults: FaultModel,
    seed: u64,
    arrival_tolerance_s: f64,
    max_rms_m: f64,
) {
    let dir = scratch_dir("faults", name);
    let team = ProxiedTeam::paper(faults, seed);
    let output = team.ground_fly(&dir, &["--hold-s", "1"]).output().expect("ground runs");
    let summary = team.summary();
    println!("{name}: {summary}");
    // What the ground learnt of each vehicle's clock and uplink delay.
    for line in String::from_utf8_lossy(&output.stderr).lines().filter(|line| line.contains("clock: ")) {
        println!("{name}: {line}");
    }
    assert!(output.status.success(), "{}\n{summary}", describe(&output));
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed", "{report}");
    for vehicle in report["vehicles"].as_array().unwrap() {
        assert_eq!(vehicle["status"], "completed", "{vehicle}");
        assert!(vehicle["arrival_time_s"].is_number(), "never arrived: {vehicle}");
    }
    let m = measure(&report);
    println!(
        "{name}: arrival spread {:.1} ms (planned {:.1} ms), worst RMS {:.2} cm, worst max {:.2} cm, \
         first setpoint after {:.3} s, telemetry {:.1} Hz per vehicle",
        m.spread_s * 1e3,
        number(&report["planned_arrival_spread_s"]) * 1e3,
        m.worst_rms_m * 100.0,
        m.worst_max_m * 100.0,
        m.first_setpoint_s,
        m.telemetry_hz
    );
    let flown = FlightVersusPlan::of(&report);
    eprintln!("versus plan, {name}: {flown}");
    flown.assert_arrivals_within(arrival_tolerance_s);
    flown.assert_spread_within(SPREAD_TOLERANCE_S);
    flown.assert_tracking_rms_at_most(max_rms_m);
    // The faults really happened, in the proportions asked for.
    for vehicle in &team.vehicles {
        for direction in [Direction::ToVehicle, Direction::ToGround] {
            let c = vehicle.proxy.counters(direction);
            let lost = c.dropped as f64 / c.received as f64;
            assert!(c.received > 500, "{direction:?}: {c}");
            assert!((lost - faults.drop_probability).abs() < 0.05, "{direction:?}: {c}");
        }
    }
}

#[test]
fn five_percent_loss_and_20_ms_delay() {
    let _light = load::light();
    // Worst arrival measured 8.2, 8.0, 4.0 ms off its plan (the calm flight's tolerance);
    // worst RMS 0.26, 0.36, 0.23 cm, 3x.
    let tolerance_s = rendezvous_tests::versus_plan::ARRIVAL_TOLERANCE_S;
    fly_the_paper_through("loss5", FaultModel::lossy(0.05, 0.020, 0.010), 5, tolerance_s, 0.011);
}

/// What makes this one pass: TIMESYNC round trips give each vehicle's clock offset (telemetry
/// dated without the downlink delay) and its uplink delay (setpoints sent that far ahead, so
/// they arrive when the plan is there); any frame, not only a HEARTBEAT, proves a vehicle
/// alive; and ten tries per command fail together about 4e-5 of the time.
#[test]
fn twenty_percent_loss_and_50_ms_delay() {
    let _light = load::light();
    // A fifth of the 50 Hz telemetry lost, the rest 30 to 70 ms late: arrival is dated from
    // sparser samples. Worst arrival measured 15.2, 11.9, 20.1 ms off its plan, 2x; worst
    // RMS 0.43, 0.49, 0.42 cm, 3x.
    fly_the_paper_through("loss20", FaultModel::lossy(0.20, 0.050, 0.020), 20, 0.040, 0.015);
}

#[test]
fn a_vehicle_whose_heartbeat_stops_is_lost_and_the_other_holds_and_lands() {
    use std::time::{Duration, Instant};
    let _light = load::light();
    let dir = scratch_dir("faults", "blackhole");
    let team = ProxiedTeam::paper(FaultModel::PERFECT, 1);
    let mut ground =
        team.ground_fly(&dir, &["--hold-s", "1"]).stdout(std::process::Stdio::null()).spawn().unwrap();
    // Mid-flight: 4 s of setpoints (pre-stream 0.6 s, countdown 1 s, then the plans).
    let deadline = Instant::now() + Duration::from_secs(30);
    while team.vehicles[0].proxy.counters(Direction::ToVehicle).received < 200 {
        assert!(Instant::now() < deadline, "the flight never started: {}", team.summary());
        std::thread::sleep(Duration::from_millis(20));
    }
    team.vehicles[0].proxy.blackhole(Direction::ToGround, true);
    let silenced = Instant::now();
    let status = wait_within(&mut ground, Duration::from_secs(40), "the ground");
    let finished_s = silenced.elapsed().as_secs_f64();
    println!("blackhole: ground exited {status} {finished_s:.1} s after the silence; {}", team.summary());
    assert_eq!(status.code(), Some(1));
    let report = read_report(&dir);
    assert_eq!(report["ending"], "aborted");
    let reason = report["reason"].as_str().unwrap();
    assert!(
        reason.contains("vehicle 1") && reason.contains("sent nothing for 3 s (no HEARTBEAT for "),
        "{reason}"
    );
    let vehicles = report["vehicles"].as_array().unwrap();
    assert_eq!(vehicles[0]["status"], "failed", "{}", vehicles[0]);
    assert_eq!(vehicles[1]["status"], "aborted", "{}", vehicles[1]);
    // The record up to the loss is kept: over 3 s at 50 Hz for vehicle 1 (its position
    // stream stopped with its HEARTBEAT), vehicle 2's through its landing.
    let samples = |v: &Value| v["samples"].as_u64().unwrap();
    assert!(samples(&vehicles[0]) > 150, "{}", vehicles[0]);
    assert!(samples(&vehicles[1]) > samples(&vehicles[0]) + 150, "{}", vehicles[1]);
    // The ground landed vehicle 2 (disarmed: the ground waits for that) and left vehicle 1,
    // cut off, to its own offboard-loss action.
    let counters = team.vehicles[0].proxy.counters(Direction::ToGround);
    assert!(counters.blackholed > 100, "{counters}");
    runtime().block_on(async {
        use rendezvous_tests::attached::Watcher;
        let mut watcher = Watcher::new(team.vehicles.iter().map(|v| v.process().gcs).collect()).await;
        let posctl = Px4Mode::Posctl.custom_mode();
        let settled = watcher
            .until(Duration::from_secs(5), |seen| {
                seen[0].mode() == Some((posctl, true)) && seen[1].mode().is_some_and(|(_, armed)| !armed)
            })
            .await;
        let p = watcher.seen[1].position_m();
        assert!(
            settled,
            "vehicle 1 {:?}, vehicle 2 {:?} at {p:?}",
            watcher.seen[0].mode(),
            watcher.seen[1].mode()
        );
        assert!(p.is_some_and(|p| p[2] < 0.05), "vehicle 2 is down: {p:?}");
        let hover = watcher.seen[0].position_m().unwrap();
        assert!(hover[2] > 0.5, "vehicle 1 holds in the air: {hover:?}");
    });
}

/// The vehicle follows only the newest setpoint: a GCS steps the target 2 m east while a
/// proxy duplicates half of the setpoints and holds back half of them by 0.4 s. If an old
/// (west) setpoint were applied after the step, the vehicle would turn back west.
#[test]
fn duplicated_and_reordered_setpoints_never_send_the_vehicle_back() {
    use mavlink::dialects::common::{MavCmd, MavResult};
    use nalgebra::Vector3;
    use rendezvous_ground::link;
    use rendezvous_ground::mission::flight::SetpointEnu;
    use rendezvous_tests::attached::Watcher;
    use rendezvous_tests::gcs::{TestGcs, set_mode_params};
    use rendezvous_tests::process::VehicleProcess;
    use rendezvous_tests::proxy::{FaultProxy, ProxyConfig};
    use std::time::{Duration, Instant};

    let _light = load::light();
    runtime().block_on(async {
        let gcs = TestGcs::bind().await;
        let shuffling = FaultModel {
            duplicate_probability: 0.5,
            reorder_probability: 0.5,
            reorder_hold_s: 0.4,
            ..FaultModel::lossy(0.0, 0.010, 0.005)
        };
        let mut config = ProxyConfig::symmetric(gcs.local_addr(), FaultModel::PERFECT, 3);
        config.to_vehicle = shuffling;
        let proxy = FaultProxy::start(config).unwrap();
        let vehicle = VehicleProcess::spawn(&["--api-target", &proxy.vehicle_facing_addr().to_string()]);
        let id = vehicle.system_id;
        let to = proxy.ground_facing_addr();
        let mut watcher = Watcher::new(vec![vehicle.gcs]).await;
        // A hold (no velocity, acceleration) `east_m` east at 1.5 m, facing north (NED yaw 0),
        // as the ground sends one.
        let setpoint = |time_boot_ms: u32, east_m: f64| {
            let hold = SetpointEnu::hold(Vector3::new(east_m, 0.0, 1.5), std::f64::consts::FRAC_PI_2);
            link::setpoint(id, time_boot_ms, &hold)
        };
        let accepted = |ack: Option<rendezvous_common::proto::CommandAck>| {
            ack.is_some_and(|a| a.result == MavResult::MAV_RESULT_ACCEPTED as u8)
        };
        let started = Instant::now();
        let clock_ms = || started.elapsed().as_millis() as u32 + 1;
        // 50 Hz at the west point; arm and switch to OFFBOARD through the proxy.
        let mut sent = 0u32;
        let mut next_ms = 0;
        let mut armed = false;
        let mut offboard = false;
        while started.elapsed() < Duration::from_secs(8) {
            if clock_ms() >= next_ms {
                gcs.send(to, &setpoint(clock_ms(), 0.0)).await;
                sent += 1;
                next_ms += 20;
            }
            if sent == 25 && !armed {
                let arm = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
                armed = accepted(gcs.command(to, id, arm, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await);
                assert!(armed, "arming through the proxy");
            }
            if sent == 50 && !offboard {
                let set_mode = MavCmd::MAV_CMD_DO_SET_MODE as u16;
                offboard = accepted(gcs.command(to, id, set_mode, set_mode_params(Px4Mode::Offboard)).await);
                assert!(offboard, "OFFBOARD through the proxy");
            }
            watcher.until(Duration::ZERO, |_| true).await;
        }
        let before = watcher.seen[0].position_m().unwrap();
        assert!(
            (before[2] - 1.5).abs() < 0.1 && before[0].abs() < 0.1,
            "hovering at the west point: {before:?}"
        );
        assert_eq!(watcher.seen[0].mode(), Some((Px4Mode::Offboard.custom_mode(), true)));
        // The step east, then only 5 Hz of fresh setpoints while the old ones trickle in.
        let step = Instant::now();
        let step_index = watcher.seen[0].positions_m.len();
        let mut next_ms = clock_ms();
        while step.elapsed() < Duration::from_secs(4) {
            if clock_ms() >= next_ms {
                gcs.send(to, &setpoint(clock_ms(), 2.0)).await;
                next_ms += 200;
            }
            watcher.until(Duration::ZERO, |_| true).await;
        }
        let counters = proxy.counters(Direction::ToVehicle);
        println!("reordering: {counters}");
        assert!(counters.delivered_out_of_order > 100 && counters.duplicated > 100, "{counters}");
        // East only, never back west: on the way (the old setpoints arrive in its first
        // 0.4 s, long before it nears the point) position east is non-decreasing up to 5 mm of
        // noise; then the vehicle settles at the new point.
        let track: Vec<f64> = watcher.seen[0].positions_m[step_index..].iter().map(|(_, p)| p[0]).collect();
        let on_the_way = track.iter().position(|&east| east > 1.8).expect("it goes east");
        assert!(on_the_way > 20, "at least 0.4 s on the way at 50 Hz: {on_the_way} samples");
        let mut furthest = f64::MIN;
        for (k, &east) in track[..on_the_way].iter().enumerate() {
            assert!(east > furthest - 0.005, "moved back west at sample {k}: {east} after {furthest}");
            furthest = furthest.max(east);
        }
        assert!((track.last().unwrap() - 2.0).abs() < 0.05, "reached the east point: {track:?}");
    });
}
