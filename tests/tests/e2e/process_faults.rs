//! Processes that die or restart: the ground killed mid-flight (the vehicles fall back to
//! their offboard-loss action, then `ground land --attach` brings them down), and a vehicle
//! restarted with the same instance (a clean vehicle the ground can fly again).

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavParamType, MavResult, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};
use rendezvous_common::proto::Px4Mode;
use rendezvous_tests::attached::{PAPER_VEHICLES, ProxiedTeam, Seen, Watcher};
use rendezvous_tests::gcs::runtime;
use rendezvous_tests::load;
use rendezvous_tests::proxy::FaultModel;
use rendezvous_tests::scratch::{read_report, scratch_dir};
use rendezvous_tests::versus_plan::assert_flown_as_planned;
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

/// PX4's custom modes these tests see (`custom_mode` of HEARTBEAT; the numbers themselves
/// are checked against PX4's in `rendezvous_common::proto::mode`'s tests).
const POSCTL: u32 = Px4Mode::Posctl.custom_mode();
const OFFBOARD: u32 = Px4Mode::Offboard.custom_mode();
const AUTO_LOITER: u32 = Px4Mode::AutoLoiter.custom_mode();
const AUTO_LAND: u32 = Px4Mode::AutoLand.custom_mode();

/// Geofence of every vehicle in these tests: 3 m around home, 4 m up (the paper's paths
/// stay within 1.2 m and 3 m).
const FENCE_RADIUS_M: f64 = 3.0;
const FENCE_HEIGHT_M: f64 = 4.0;
/// The vehicles' COM_OF_LOSS_T (their default). [s]
const OFFBOARD_LOSS_S: f64 = 1.0;

fn inside_fence(home_m: [f64; 3], p: [f64; 3]) -> bool {
    let (dx, dy) = (p[0] - home_m[0], p[1] - home_m[1]);
    (dx * dx + dy * dy).sqrt() <= FENCE_RADIUS_M && p[2] - home_m[2] <= FENCE_HEIGHT_M
}

/// Home in a vehicle's own local frame: its boot point, where it was spawned, is the origin.
const HOME_LOCAL_M: [f64; 3] = [0.0; 3];

/// Every position each vehicle reported (in its own local frame) was inside its fence.
fn assert_inside_their_fences(watcher: &Watcher) {
    for (index, seen) in watcher.seen.iter().enumerate() {
        let home = HOME_LOCAL_M;
        assert!(
            seen.positions_m.iter().all(|&(_, p)| inside_fence(home, p)),
            "vehicle {} left its fence",
            index + 1
        );
    }
}

/// Every vehicle disarmed and on the ground.
fn all_down(seen: &[Seen]) -> bool {
    seen.iter()
        .all(|s| s.mode().is_some_and(|(_, armed)| !armed) && s.position_m().is_some_and(|p| p[2] < 0.05))
}

/// The paper's two vehicles with the geofence and `extra_params` (JSON members) in their
/// parameter file, behind perfect proxies, and an attached ground flying them.
fn team_in_flight(dir: &Path, seed: u64, extra_params: &str) -> (ProxiedTeam, Child) {
    let params = dir.join("params.json");
    std::fs::write(
        &params,
        format!(
            r#"{{"GF_MAX_HOR_DIST": {FENCE_RADIUS_M}, "GF_MAX_VER_DIST": {FENCE_HEIGHT_M}{extra_params}}}"#
        ),
    )
    .unwrap();
    let team = ProxiedTeam::paper_with(FaultModel::PERFECT, seed, &["--params", params.to_str().unwrap()]);
    let ground = team.ground_fly(dir, &[]).stdout(std::process::Stdio::null()).spawn().unwrap();
    (team, ground)
}

/// Waits until both vehicles are mid-flight (OFFBOARD, over a metre up), then SIGKILLs the
/// ground: the watcher of their GCS links, and when the ground died.
async fn kill_the_ground_mid_flight(team: &ProxiedTeam, mut ground: Child) -> (Watcher, Instant) {
    let mut watcher = Watcher::new(team.vehicles.iter().map(|v| v.process().gcs).collect()).await;
    let flying = |seen: &[Seen]| {
        seen.iter().all(|s| s.mode() == Some((OFFBOARD, true)) && s.position_m().is_some_and(|p| p[2] > 1.0))
    };
    assert!(watcher.until(Duration::from_secs(30), flying).await, "never mid-flight");
    ground.kill().unwrap();
    let killed = Instant::now();
    let _ = ground.wait();
    (watcher, killed)
}

#[test]
fn a_killed_ground_leaves_the_vehicles_holding_and_ground_land_brings_them_down() {
    // When the offboard loss comes after the last setpoint, to within 300 ms: alone.
    let _heavy = load::heavy();
    let dir = scratch_dir("process-faults", "killed-ground");
    let (team, ground) = team_in_flight(&dir, 1, "");
    runtime().block_on(async {
        let (mut watcher, killed) = kill_the_ground_mid_flight(&team, ground).await;
        let warned = |seen: &[Seen]| {
            seen.iter()
                .all(|s| s.texts.iter().any(|(at, text)| *at > killed && text.contains("Offboard lost")))
        };
        assert!(watcher.until(Duration::from_secs(5), warned).await, "no offboard-loss warning");
        for (index, seen) in watcher.seen.iter().enumerate() {
            let (at, text) =
                seen.texts.iter().find(|(at, t)| *at > killed && t.contains("Offboard lost")).unwrap();
            let last_setpoint = team.vehicles[index].proxy.last_setpoint_sent().expect("setpoints were sent");
            let after_s = at.duration_since(last_setpoint).as_secs_f64();
            println!(
                "vehicle {}: \"{text}\" {after_s:.3} s after the last setpoint, {:.3} s after the ground died",
                index + 1,
                at.duration_since(killed).as_secs_f64()
            );
            // The vehicle's COM_OF_LOSS_T runs from the last setpoint it received, which the
            // proxy sent just before: no earlier than 20 ms short of it (a physics clock 2 %
            // fast, the flood test's bound on its pace), no later than 300 ms past it (a tick,
            // then the STATUSTEXT's way to the watcher, on a machine that starves the
            // vehicle). Measured: 1.004 to 1.011 s in three runs beside other builds, 1.272 s
            // once at a load average of 8 on two cores.
            assert!(
                (OFFBOARD_LOSS_S - 0.02..=OFFBOARD_LOSS_S + 0.3).contains(&after_s),
                "offboard loss {after_s} s after the last setpoint, COM_OF_LOSS_T {OFFBOARD_LOSS_S} s"
            );
            assert!(text.contains("position hold"), "COM_OBL_RC_ACT 0 is position hold: {text}");
        }
        // Holding (POSCTL, armed) where the loss found them, inside the fence, for 5 s.
        let hold_from = watcher.seen.iter().map(|s| s.positions_m.len()).collect::<Vec<_>>();
        watcher.until(Duration::from_secs(5), |_| false).await;
        for (index, seen) in watcher.seen.iter().enumerate() {
            assert_eq!(seen.mode(), Some((POSCTL, true)), "vehicle {} holds", index + 1);
            let held: Vec<[f64; 3]> = seen.positions_m[hold_from[index]..].iter().map(|&(_, p)| p).collect();
            let first = held[0];
            let drift_m = held
                .iter()
                .map(|p| {
                    ((p[0] - first[0]).powi(2) + (p[1] - first[1]).powi(2) + (p[2] - first[2]).powi(2)).sqrt()
                })
                .fold(0.0, f64::max);
            // It was moving at up to ~0.5 m/s when the hold began: it stops within a few cm.
            assert!(
                drift_m < 0.15 && first[2] > 1.0,
                "vehicle {} drifted {drift_m} m from {first:?}",
                index + 1
            );
            let home = HOME_LOCAL_M;
            assert!(
                seen.positions_m.iter().all(|&(_, p)| inside_fence(home, p)),
                "vehicle {} left its fence",
                index + 1
            );
        }
        // `ground land` on the same addresses brings them down and exits 0.
        let landing = Instant::now();
        let output = team.ground("land").output().unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        println!("ground land: {} in {:.1} s: {stdout}", output.status, landing.elapsed().as_secs_f64());
        assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
        assert!(stdout.contains("vehicle 1: landed") && stdout.contains("vehicle 2: landed"), "{stdout}");
        assert!(watcher.until(Duration::from_secs(3), all_down).await, "not down after ground land");
        // Down where they held, still inside their fences.
        assert_inside_their_fences(&watcher);
    });
}

#[test]
fn a_killed_ground_with_a_landing_failsafe_holds_then_lands_by_itself() {
    // COM_OBL_RC_ACT 4 (land) with COM_FAIL_ACT_T: hold that long, then land, as PX4 does.
    const FAILSAFE_DELAY_S: f64 = 2.0;
    // When the hold and the landing come after the kill, to within 100 ms: alone.
    let _heavy = load::heavy();
    let dir = scratch_dir("process-faults", "killed-ground-failsafe");
    let failsafe = format!(r#", "COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": {FAILSAFE_DELAY_S}"#);
    let (team, ground) = team_in_flight(&dir, 2, &failsafe);
    runtime().block_on(async {
        let (mut watcher, killed) = kill_the_ground_mid_flight(&team, ground).await;
        let holding = |seen: &[Seen]| seen.iter().all(|s| s.mode() == Some((AUTO_LOITER, true)));
        assert!(watcher.until(Duration::from_secs(3), holding).await, "no failsafe hold");
        let held_s = killed.elapsed().as_secs_f64();
        // Landing begins COM_FAIL_ACT_T after the loss, itself COM_OF_LOSS_T after the kill.
        let landing = |seen: &[Seen]| seen.iter().all(|s| s.mode().is_some_and(|(m, _)| m == AUTO_LAND));
        assert!(watcher.until(Duration::from_secs(5), landing).await, "no failsafe landing");
        let landing_s = killed.elapsed().as_secs_f64();
        println!("holding {held_s:.2} s after the kill, landing {landing_s:.2} s after it");
        assert!(held_s <= OFFBOARD_LOSS_S + 0.5, "hold after {held_s} s");
        let due_s = OFFBOARD_LOSS_S + FAILSAFE_DELAY_S;
        assert!(
            (due_s - 0.1..=due_s + 0.5).contains(&landing_s),
            "landing after {landing_s} s, due {due_s} s"
        );
        for seen in &watcher.seen {
            let texts: Vec<&str> =
                seen.texts.iter().filter(|(at, _)| *at > killed).map(|(_, t)| t.as_str()).collect();
            assert!(texts.iter().any(|t| t.contains("landing in 2.0 s")), "{texts:?}");
        }
        // Down and disarmed by itself (COM_DISARM_LAND), inside the fence throughout.
        assert!(watcher.until(Duration::from_secs(15), all_down).await, "not down by itself");
        assert_inside_their_fences(&watcher);
    });
}

#[test]
fn ground_land_names_a_vehicle_that_does_not_answer() {
    let _light = load::light();
    let team = ProxiedTeam::paper(FaultModel::PERFECT, 2);
    // Vehicle 1 is disarmed on its pad: nothing to do. Vehicle 2 is armed, so it must be
    // landed, but every command to it vanishes: it is heard and never acknowledges.
    team.vehicles[1].proxy.blackhole(rendezvous_tests::proxy::Direction::ToVehicle, true);
    runtime().block_on(async {
        let watcher = Watcher::new(vec![team.vehicles[1].process().gcs]).await;
        let arm = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
        let ack = watcher
            .gcs()
            .command(team.vehicles[1].process().gcs, 2, arm, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .await;
        assert_eq!(ack.map(|a| a.result), Some(MavResult::MAV_RESULT_ACCEPTED as u8), "armed on the pad");
    });
    let started = Instant::now();
    let output = team.ground("land").args(["--timeout-s", "3"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("after 3 s still not down: vehicle 2 at")
            && stderr.contains("did not acknowledge NAV_LAND")
            && !stderr.contains("vehicle 1 at"),
        "{stderr}"
    );
    assert!(started.elapsed() < Duration::from_secs(8), "gave up in time");
}

/// PARAM_REQUEST_READ of one parameter on a vehicle's GCS link; its value.
async fn read_param(watcher: &Watcher, to: std::net::SocketAddr, id: u8, name: &str) -> Option<f32> {
    let gcs = watcher.gcs();
    let request = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: id,
        target_component: 1,
        param_id: name.into(),
    });
    gcs.send(to, &request).await;
    gcs.wait_message(to, Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().unwrap_or("") == name => Some(p.param_value),
        _ => None,
    })
    .await
}

#[test]
fn a_vehicle_restarted_with_the_same_instance_is_clean_and_flies_again() {
    let _light = load::light();
    let dir = scratch_dir("process-faults", "restart");
    let mut team = ProxiedTeam::paper(FaultModel::PERFECT, 3);
    let output = team.ground_fly(&dir, &["--hold-s", "0.5"]).output().unwrap();
    assert!(output.status.success(), "first flight: {}", String::from_utf8_lossy(&output.stderr));
    let report = read_report(&dir);
    assert_eq!(report["ending"], "completed");
    // Both flights: worst RMS measured 0.21 to 0.34 cm in four flights; 3x.
    assert_flown_as_planned("before the restart", &report).assert_tracking_rms_at_most(0.010);
    let rt = runtime();
    // A changed parameter on the old process; then both restarted with their instances.
    let default_alt = rt.block_on(async {
        let v = &team.vehicles[0];
        let watcher = Watcher::new(vec![v.process().gcs]).await;
        let default_alt =
            read_param(&watcher, v.process().gcs, 1, "MIS_TAKEOFF_ALT").await.expect("readable");
        watcher
            .gcs()
            .send(
                v.process().gcs,
                &MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: default_alt + 1.25,
                    target_system: 1,
                    target_component: 1,
                    param_id: "MIS_TAKEOFF_ALT".into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }),
            )
            .await;
        let changed = read_param(&watcher, v.process().gcs, 1, "MIS_TAKEOFF_ALT").await;
        assert_eq!(changed, Some(default_alt + 1.25));
        default_alt
    });
    for vehicle in &mut team.vehicles {
        vehicle.start_vehicle(&[]);
    }
    rt.block_on(async {
        let addrs: Vec<_> = team.vehicles.iter().map(|v| v.process().gcs).collect();
        let mut watcher = Watcher::new(addrs.clone()).await;
        let heard = |seen: &[Seen]| seen.iter().all(|s| s.mode().is_some() && s.position_m().is_some());
        assert!(watcher.until(Duration::from_secs(5), heard).await, "restarted vehicles heard");
        for (index, seen) in watcher.seen.iter().enumerate() {
            let (_, armed) = seen.mode().unwrap();
            assert!(!armed, "restarted disarmed");
            // Back at its boot point, its spawn: the origin of its own local frame (PX4's).
            let p = seen.position_m().unwrap();
            let off_m = (p[0].powi(2) + p[1].powi(2) + p[2].powi(2)).sqrt();
            assert!(
                off_m < 0.02,
                "vehicle {} at {p:?} locally, spawned at {:?}",
                index + 1,
                PAPER_VEHICLES[index].2
            );
        }
        let alt = read_param(&watcher, addrs[0], 1, "MIS_TAKEOFF_ALT").await;
        assert_eq!(alt, Some(default_alt), "parameters back to their defaults");
    });
    let again = dir.join("again");
    std::fs::create_dir_all(&again).unwrap();
    let output = team.ground_fly(&again, &["--hold-s", "0.5"]).output().unwrap();
    assert!(output.status.success(), "second flight: {}", String::from_utf8_lossy(&output.stderr));
    let report = read_report(&again);
    assert_eq!(report["ending"], "completed");
    assert_flown_as_planned("after the restart", &report).assert_tracking_rms_at_most(0.010);
}
