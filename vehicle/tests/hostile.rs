//! Hostile and absurd input at the sim level, no sockets: a bounded run of the fuzz harness
//! (`rendezvous_vehicle::fuzzing`, the same one `fuzz/` runs for hours) on random programs
//! and on valid frames mutated (bit flips, truncations, length fields that lie, the signed
//! flag, MAVLink 1 and 2), the inputs the fuzzer once crashed on, and well-formed messages
//! with absurd contents: each is refused or answered, and the vehicle stays safe.

mod harness;

use harness::*;
use mavlink::dialects::common::{
    MANUAL_CONTROL_DATA, MavMessage, MavParamType, PARAM_REQUEST_LIST_DATA, PARAM_SET_DATA,
    RC_CHANNELS_OVERRIDE_DATA,
};
use proptest::prelude::*;
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::mask::masks;
use rendezvous_vehicle::autopilot::MAX_TAKEOFF_ALTITUDE_M;
use rendezvous_vehicle::fuzzing::{self, MutationFlags, fresh_vehicle, loitering_vehicle, run_program};
use rendezvous_vehicle::params::Param;
use rendezvous_vehicle::sim::{PARAM_LIST_BURST, PARAM_LISTS_PER_S, cmd};
use rendezvous_vehicle::telemetry::ids;
use rendezvous_vehicle::{Incoming, Sim};
use std::sync::OnceLock;

fn loitering() -> Sim {
    static SIM: OnceLock<Sim> = OnceLock::new();
    SIM.get_or_init(loitering_vehicle).clone()
}

fn start(flying: bool) -> Sim {
    if flying { loitering() } else { fresh_vehicle() }
}

#[test]
fn the_loitering_start_is_what_it_says() {
    let sim = loitering();
    assert_eq!(sim.mode(), Px4Mode::AutoLoiter);
    assert!(sim.armed());
    let altitude = sim.params().f64(Param::MIS_TAKEOFF_ALT);
    assert!((sim.position_enu_m().z - altitude).abs() < 0.2, "at {:?}", sim.position_enu_m());
}

/// Inputs the fuzzer found (first byte: start state, then the program). Each crashed once.
#[test]
fn fuzzer_findings_stay_fixed() {
    // SET_MESSAGE_INTERVAL with a huge interval (1e29 µs) overflowed the stream schedule.
    let findings: [&[u8]; 2] =
        [&[250, 3, 94, 162, 232, 72, 232, 72, 125, 36, 72, 125], &[3, 162, 232, 72, 36, 72, 125, 72, 125]];
    for input in findings {
        let (selector, program) = input.split_first().expect("non-empty");
        let mut sim = start(selector & 1 == 1);
        run_program(&mut sim, program);
    }
}

#[test]
fn a_huge_message_interval_is_denied_and_changes_nothing() {
    let mut h = Harness::default_vehicle();
    for interval_us in [f32::MAX, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 3e9, -2.0] {
        let ack = h.ack_of(command(
            cmd::SET_MESSAGE_INTERVAL,
            [ids::ATTITUDE as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
            0,
        ));
        assert_eq!(ack.result, result::DENIED, "{interval_us}");
    }
    assert_eq!(h.sim.link_streams(0).unwrap().interval_us(ids::ATTITUDE), Some(20_000), "still 50 Hz");
    // A tiny interval is honoured as "as fast as the physics": at most once per tick.
    assert_eq!(
        h.ack_of(command(
            cmd::SET_MESSAGE_INTERVAL,
            [ids::ATTITUDE as f32, 1e-30, 0.0, 0.0, 0.0, 0.0, 0.0],
            0
        ))
        .result,
        result::ACCEPTED
    );
    h.clear_log();
    h.run_for(1.0);
    assert_eq!(h.count(ids::ATTITUDE), 1000);
    assert!((45..=55).contains(&h.count(ids::LOCAL_POSITION_NED)), "the other streams keep their rate");
}

/// A program of operations, so proptest's shrinking works on structure, not bytes.
#[derive(Debug, Clone)]
enum Op {
    Raw(Vec<u8>),
    Template { template: u8, flags: u8, flips: Vec<(u8, u8)>, cut: u8, length: u8 },
    Overwrite { template: u8, offset: u8, bytes: Vec<u8> },
    Ticks(u8),
    Peer(u8),
    Deliver,
}

fn encode(ops: &[Op]) -> Vec<u8> {
    let mut p = Vec::new();
    for op in ops {
        match op {
            Op::Raw(bytes) => {
                p.extend([0, bytes.len() as u8]);
                p.extend(bytes);
            }
            Op::Template { template, flags, flips, cut, length } => {
                p.extend([1, *template, *flags, flips.len() as u8]);
                for (pos, xor) in flips {
                    p.extend([*pos, *xor]);
                }
                // The operands in the order the harness reads them.
                if flags & MutationFlags::LIE_LENGTH != 0 {
                    p.push(*length);
                }
                if flags & MutationFlags::TRUNCATE != 0 {
                    p.push(*cut);
                }
            }
            Op::Overwrite { template, offset, bytes } => {
                p.extend([2, *template, *offset, bytes.len() as u8]);
                p.extend(bytes);
            }
            Op::Ticks(n) => p.extend([3, *n]),
            Op::Peer(n) => p.extend([4, *n]),
            Op::Deliver => p.push(5),
        }
    }
    p
}

/// Bytes of floats that break naive code, and integers at their extremes.
fn absurd_bytes() -> impl Strategy<Value = Vec<u8>> {
    let special = prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(f32::MAX),
        Just(f32::MIN),
        Just(1e30f32),
        Just(-0.0f32),
        Just(f32::MIN_POSITIVE / 2.0),
        any::<f32>(),
    ];
    prop_oneof![
        special.prop_map(|f| f.to_le_bytes().to_vec()),
        Just(vec![0xFF; 4]),
        Just(vec![0x7F, 0xFF, 0xFF, 0xFF]),
        proptest::collection::vec(any::<u8>(), 1..8),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    let flips = proptest::collection::vec((any::<u8>(), 1u8..=255), 0..4);
    prop_oneof![
        1 => proptest::collection::vec(any::<u8>(), 0..64).prop_map(Op::Raw),
        6 => (any::<u8>(), any::<u8>(), flips, any::<u8>(), any::<u8>())
            .prop_map(|(template, flags, flips, cut, length)| Op::Template { template, flags, flips, cut, length }),
        3 => (any::<u8>(), any::<u8>(), absurd_bytes())
            .prop_map(|(template, offset, bytes)| Op::Overwrite { template, offset, bytes }),
        2 => (0u8..60).prop_map(Op::Ticks),
        1 => any::<u8>().prop_map(Op::Peer),
        1 => Just(Op::Deliver),
    ]
}

/// Templates unmutated except for one of the mutation kinds, so each kind is sure to be
/// exercised, not only reached by chance.
fn one_kind_of_mutation() -> impl Strategy<Value = Op> {
    let kind = prop_oneof![
        Just(MutationFlags::V1),
        Just(MutationFlags::SIGNED),
        Just(MutationFlags::TRUNCATE),
        Just(MutationFlags::LIE_LENGTH),
        Just(MutationFlags::LIE_LENGTH | MutationFlags::FIX_CRC),
        Just(MutationFlags::FIX_CRC),
        Just(MutationFlags::V1 | MutationFlags::FIX_CRC),
    ];
    (any::<u8>(), kind, proptest::collection::vec((any::<u8>(), 1u8..=255), 0..2), any::<u8>(), any::<u8>())
        .prop_map(|(template, flags, flips, cut, length)| Op::Template {
            template,
            flags,
            flips,
            cut,
            length,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, max_shrink_iters: 200, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_as_programs_keep_the_vehicle_sane(flying in any::<bool>(), program in proptest::collection::vec(any::<u8>(), 0..300)) {
        let mut sim = start(flying);
        run_program(&mut sim, &program);
    }

    #[test]
    fn mutated_valid_frames_keep_the_vehicle_sane(flying in any::<bool>(), ops in proptest::collection::vec(op(), 1..40)) {
        let mut sim = start(flying);
        let outcome = run_program(&mut sim, &encode(&ops));
        prop_assert!(outcome.ticks >= fuzzing::SETTLE_TICKS);
    }

    #[test]
    fn each_mutation_kind_is_survived(flying in any::<bool>(), ops in proptest::collection::vec(one_kind_of_mutation(), 1..12)) {
        let mut sim = start(flying);
        let mut program = encode(&ops);
        program.extend([3, 10]);
        run_program(&mut sim, &program);
    }
}

#[test]
fn the_templates_reach_the_handlers_intact() {
    // Unmutated, every template decodes as the message it is, in MAVLink 1 and 2 and signed.
    for (i, t) in fuzzing::templates().iter().enumerate() {
        for v1 in [false, true] {
            let bytes = fuzzing::frame_bytes(t, v1, 0);
            let d = rendezvous_common::proto::decode_datagram(&bytes);
            assert_eq!(d.frames.len(), 1, "template {i} v1={v1}");
            // Compared as bytes: NaN parameters are not equal to themselves.
            let back = d.frames[0].message.as_ref().map(|m| fuzzing::frame_bytes(m, v1, 0));
            assert_eq!(back, Some(bytes), "template {i} v1={v1}");
        }
        let mut signed = fuzzing::frame_bytes(t, false, 0);
        fuzzing::sign_unchecked(&mut signed);
        let d = rendezvous_common::proto::decode_datagram(&signed);
        assert!(d.frames.len() == 1 && d.frames[0].is_signed(), "template {i} signed");
    }
    // And a program of them does what they say: arm, take off, and climb.
    let arm = 1u8;
    let takeoff = 3u8;
    let mut sim = fresh_vehicle();
    let outcome = run_program(&mut sim, &[1, arm, 0, 0, 3, 0, 1, takeoff, 0, 0, 3, 255, 3, 255, 3, 255]);
    assert_eq!(outcome.acks, 2);
    assert!(sim.armed());
    assert!(sim.position_enu_m().z > 0.5, "climbing: {:?}", sim.position_enu_m());
}

/// A vehicle hovering in OFFBOARD at 2 m (built once), with its setpoint stream going on
/// (`streaming`) or stopped, so that only the test's own setpoints arrive.
fn hovering(streaming: bool) -> Harness {
    static SIM: OnceLock<Sim> = OnceLock::new();
    let sim = SIM.get_or_init(|| {
        let mut h = Harness::default_vehicle();
        h.hover_offboard(2.0);
        h.sim
    });
    let mut h = Harness::from_sim(sim.clone());
    if streaming {
        h.stream(50.0, |t| hold_ned(t.time_boot_ms(), [0.0, 0.0, -2.0]));
    }
    h
}

#[test]
fn non_finite_and_huge_setpoints_are_refused_and_the_vehicle_holds() {
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30, -1e30, f32::MAX];
    for mask in [
        masks::POS_VEL_ACC_YAW,
        masks::POSITION_YAW,
        masks::VELOCITY_YAW,
        masks::POS_VEL_YAW,
        masks::ACCELERATION,
    ] {
        for &v in &bad {
            let mut h = hovering(false);
            h.clear_log();
            let t0 = h.sim.now();
            let hover = h.sim.position_enu_m();
            // A stream of only absurd setpoints at 50 Hz, one field absurd, the rest sane.
            for field in 0..10 {
                let mut values = [0.0f32, 0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
                values[field] = v;
                let sp = setpoint(
                    h.sim.now().time_boot_ms(),
                    mask,
                    [values[0], values[1], values[2]],
                    [values[3], values[4], values[5]],
                    [values[6], values[7], values[8]],
                    values[9],
                    0.0,
                );
                h.send(msg(&sp));
                h.run_for(0.02);
            }
            h.run_for(1.0);
            let s = h.sim.state();
            assert!(s.is_finite(), "mask {mask:#06x} value {v}");
            assert!(
                (h.sim.position_enu_m() - hover).norm() < 0.5,
                "mask {mask:#06x} value {v}: moved to {:?}",
                h.sim.position_enu_m()
            );
            // The refusal is said once per reason, not once per frame.
            let texts = h.statustexts_since(t0);
            let refusals: Vec<_> =
                texts.iter().filter(|(_, t)| t.contains("refused")).map(|(_, t)| t).collect();
            let distinct: std::collections::HashSet<_> = refusals.iter().collect();
            assert!(!refusals.is_empty(), "mask {mask:#06x} value {v}: {texts:?}");
            assert_eq!(distinct.len(), refusals.len(), "mask {mask:#06x} value {v}: {texts:?}");
            // Only refused setpoints arrived: the stream counts as lost, and the failsafe
            // (COM_OBL_RC_ACT 0, position hold) holds where the vehicle is.
            assert!(h.sim.armed());
            assert!(matches!(h.sim.mode(), Px4Mode::Offboard | Px4Mode::Posctl), "{:?}", h.sim.mode());
        }
    }
}

#[test]
fn absurd_and_far_gps_global_origins_never_move_the_vehicle_nor_break_its_telemetry() {
    let zurich = (473_977_420, 85_455_940);
    for (latitude, longitude, altitude) in [
        (i32::MIN, i32::MIN, i32::MIN),
        (i32::MAX, i32::MAX, i32::MAX),
        (900_000_000, 1_800_000_000, 99_999_000),
        (-900_000_000, -1_800_000_000, -11_999_000),
        // The world origin's antipode, where the projection degenerates.
        (-zurich.0, zurich.1 - 1_800_000_000, 488_000),
    ] {
        let mut h = hovering(false);
        h.clear_log();
        let hover = h.sim.position_enu_m();
        #[allow(deprecated)]
        let set = MavMessage::SET_GPS_GLOBAL_ORIGIN(mavlink::dialects::common::SET_GPS_GLOBAL_ORIGIN_DATA {
            latitude,
            longitude,
            altitude,
            target_system: 1,
            time_usec: 0,
        });
        h.send(msg(&set));
        h.run_for(1.0);
        let case = format!("{latitude} {longitude} {altitude}");
        assert!(h.sim.state().is_finite(), "{case}");
        assert!((h.sim.position_enu_m() - hover).norm() < 0.5, "{case}: moved to {}", h.sim.position_enu_m());
        for (_, o) in &h.log {
            let rendezvous_vehicle::OutMessage::Mav(m) = &o.message else { continue };
            let finite = match m {
                MavMessage::LOCAL_POSITION_NED(l) => {
                    [l.x, l.y, l.z, l.vx, l.vy, l.vz].iter().all(|v| v.is_finite())
                }
                MavMessage::HOME_POSITION(p) => [p.x, p.y, p.z].iter().all(|v| v.is_finite()),
                _ => true,
            };
            assert!(finite, "{case}: {m:?}");
        }
    }
}

#[test]
fn setpoints_outside_the_geofence_keep_the_vehicle_inside() {
    let mut h = Harness::default_vehicle();
    for (name, value) in [("GF_MAX_HOR_DIST", 5.0f32), ("GF_MAX_VER_DIST", 4.0)] {
        h.send(param_set(name, value, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert_eq!(h.sim.params().get_by_name(name).map(|v| v.as_f64()), Some(f64::from(value)), "{name}");
    }
    h.hover_offboard(2.0);
    let mode = h.sim.mode();
    // Positions far outside, then velocities that would leave within a second.
    for target in [[100.0f32, 0.0, -2.0], [0.0, -1e6, -2.0], [0.0, 0.0, -50.0]] {
        h.stream(50.0, move |t| hold_ned(t.time_boot_ms(), target));
        let mut worst_horizontal = 0.0f64;
        let mut worst_height = 0.0f64;
        for _ in 0..3000 {
            h.tick(Vec::new());
            let p = h.sim.position_enu_m();
            worst_horizontal = worst_horizontal.max(p.xy().norm());
            worst_height = worst_height.max(p.z);
        }
        assert!(worst_horizontal <= 5.0, "target {target:?}: {worst_horizontal:.2} m from home");
        assert!(worst_height <= 4.0, "target {target:?}: {worst_height:.2} m high");
    }
    h.stream(50.0, |t| {
        setpoint(t.time_boot_ms(), masks::VELOCITY_YAW, [0.0; 3], [30.0, 0.0, 0.0], [0.0; 3], 0.0, 0.0)
    });
    h.run_for(3.0);
    assert!(h.sim.position_enu_m().xy().norm() <= 5.0, "velocity setpoint: {:?}", h.sim.position_enu_m());
    assert!(h.sim.state().is_finite() && h.sim.armed());
    assert_eq!(h.sim.mode(), mode, "no mode change for refused setpoints");
}

#[test]
fn commands_with_nan_or_absurd_params_get_one_ack_and_change_nothing() {
    let nan = [f32::NAN; 7];
    let inf = [f32::INFINITY; 7];
    let huge = [1e30f32; 7];
    // (command, params, expected result) on a disarmed vehicle on the ground.
    let cases: Vec<(u16, [f32; 7], u8)> = vec![
        (cmd::COMPONENT_ARM_DISARM, nan, result::DENIED),
        (cmd::COMPONENT_ARM_DISARM, inf, result::DENIED),
        (cmd::COMPONENT_ARM_DISARM, huge, result::DENIED),
        (cmd::DO_SET_MODE, nan, result::DENIED),
        (cmd::DO_SET_MODE, huge, result::DENIED),
        (cmd::DO_SET_MODE, [1.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], result::DENIED),
        (cmd::DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, f32::NAN, 8.5, 488.0], result::DENIED),
        (cmd::DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.0, f32::INFINITY, 488.0], result::DENIED),
        (cmd::SET_MESSAGE_INTERVAL, nan, result::DENIED),
        (cmd::SET_MESSAGE_INTERVAL, [f32::NAN, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0], result::DENIED),
        (cmd::SET_MESSAGE_INTERVAL, [1e30, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0], result::DENIED),
        (cmd::GET_MESSAGE_INTERVAL, nan, result::DENIED),
        (cmd::REQUEST_MESSAGE, nan, result::DENIED),
        (cmd::REQUEST_MESSAGE, [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], result::DENIED),
        (
            cmd::REQUEST_MESSAGE,
            [ids::AUTOPILOT_VERSION as f32 + 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            result::DENIED,
        ),
        (cmd::DO_REPOSITION, nan, result::UNSUPPORTED),
        (cmd::DO_REPOSITION, huge, result::UNSUPPORTED),
        (cmd::DO_CHANGE_SPEED, nan, result::DENIED),
        (cmd::DO_CHANGE_SPEED, inf, result::DENIED),
        (cmd::DO_SET_MISSION_CURRENT, nan, result::DENIED),
        (0, nan, result::UNSUPPORTED),
        (65_535, huge, result::UNSUPPORTED),
        (31_999, inf, result::UNSUPPORTED),
    ];
    for (c, params, expected) in cases {
        let mut h = Harness::default_vehicle();
        let home = *h.sim.autopilot().home();
        let ack = h.ack_of(command(c, params, 0));
        assert_eq!((ack.command, ack.result), (c, expected), "command {c} {params:?}");
        h.run_for(0.5);
        assert!(!h.sim.armed(), "command {c}");
        assert_eq!(h.sim.mode(), Px4Mode::Posctl, "command {c}");
        assert_eq!(*h.sim.autopilot().home(), home, "command {c}");
        assert!(h.sim.state().is_finite() && h.sim.position_enu_m().norm() < 1e-6, "command {c}");
    }
    // NAV_TAKEOFF with every parameter NaN on the ground, disarmed: MIS_TAKEOFF_ALT is the
    // altitude, AUTO.TAKEOFF the mode (docs/interop.md item 22), and nothing moves unarmed.
    let mut h = Harness::default_vehicle();
    assert_eq!(h.ack_of(command(cmd::NAV_TAKEOFF, nan, 0)).result, result::ACCEPTED);
    h.run_for(0.5);
    assert_eq!((h.sim.mode(), h.sim.armed()), (Px4Mode::AutoTakeoff, false));
    assert!(h.sim.state().is_finite() && h.sim.position_enu_m().norm() < 1e-6);
}

#[test]
fn an_absurd_takeoff_altitude_is_denied_in_flight_and_on_the_ground() {
    assert_eq!(MAX_TAKEOFF_ALTITUDE_M, Param::MIS_TAKEOFF_ALT.spec().max, "MIS_TAKEOFF_ALT's own bound");
    let mut h = Harness::default_vehicle();
    assert_eq!(h.ack_of(arm_cmd()).result, result::ACCEPTED);
    // param7 is AMSL: the origin is 488 m AMSL, so 1e30 is far beyond 500 m above home.
    for altitude in [1e30f32, 488.0 + 501.0] {
        let ack =
            h.ack_of(command(cmd::NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, altitude], 0));
        assert_eq!(ack.result, result::DENIED, "{altitude}");
        assert_eq!(h.sim.mode(), Px4Mode::Posctl, "{altitude}");
    }
    // A non-finite altitude is no altitude: MIS_TAKEOFF_ALT, as for NaN.
    let mut climb = Harness::from_sim(h.sim.clone());
    let ack = climb.ack_of(command(
        cmd::NAV_TAKEOFF,
        [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::INFINITY],
        0,
    ));
    assert_eq!(ack.result, result::ACCEPTED);
    climb.run_for(6.0);
    let altitude = climb.sim.params().f64(Param::MIS_TAKEOFF_ALT);
    assert!((climb.sim.position_enu_m().z - altitude).abs() < 0.2, "{:?}", climb.sim.position_enu_m());
    // 499 m above home is allowed.
    assert_eq!(
        h.ack_of(command(cmd::NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 488.0 + 499.0], 0))
            .result,
        result::ACCEPTED
    );
    assert_eq!(h.sim.mode(), Px4Mode::AutoTakeoff);
    h.run_for(2.0);
    assert!(h.sim.state().is_finite() && h.sim.position_enu_m().z > 1.0);
}

#[test]
fn messages_for_others_change_nothing() {
    let mut h = Harness::default_vehicle();
    let before = h.sim.params().get_by_name("MIS_TAKEOFF_ALT");
    for (sys, comp) in [(2u8, 1u8), (2, 0), (1, 2), (255, 255)] {
        assert!(
            acks(&h.send(command_to(
                sys,
                comp,
                cmd::COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                0
            )))
            .is_empty()
        );
        assert!(
            acks(&h.send(command_to(sys, comp, cmd::DO_SET_MODE, [1.0, 4.0, 2.0, 0.0, 0.0, 0.0, 0.0], 0)))
                .is_empty()
        );
        let out = h.send(msg(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 10.0,
            target_system: sys,
            target_component: comp,
            param_id: "MIS_TAKEOFF_ALT".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })));
        assert!(mav(&out).iter().all(|m| !matches!(m, MavMessage::PARAM_VALUE(_))), "({sys}, {comp})");
    }
    assert_eq!(h.sim.params().get_by_name("MIS_TAKEOFF_ALT"), before);
    assert!(!h.sim.armed());
    assert_eq!(h.sim.mode(), Px4Mode::Posctl);
}

#[test]
fn param_set_with_nan_or_out_of_range_is_refused_with_the_old_value() {
    let mut h = Harness::default_vehicle();
    let before: Vec<_> = (0..h.sim.params().count()).map(|i| h.sim.params().get(i)).collect();
    // Every parameter, the acted-on ones and the stored-only ones alike.
    let names: Vec<&str> = rendezvous_vehicle::params::all_specs().map(|s| s.name).collect();
    assert_eq!(names.len(), h.sim.params().count());
    assert!(Param::ALL.iter().all(|p| names.contains(&p.spec().name)));
    for name in &names {
        let ty = h.sim.params().spec(h.sim.params().index_of(name).unwrap()).unwrap().ty.mav_type();
        for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -f32::MAX] {
            let out = h.send(param_set(name, value, ty));
            let values: Vec<_> = mav(&out)
                .into_iter()
                .filter_map(|m| match m {
                    MavMessage::PARAM_VALUE(p) => Some(p.clone()),
                    _ => None,
                })
                .collect();
            // Integers go bytewise: NaN's bits may be a valid integer; then it is set, else refused.
            let index = h.sim.params().index_of(name).unwrap();
            if h.sim.params().get(index) == before[index] {
                assert_eq!(values.len(), 1, "{name} = {value}: the unchanged value is echoed");
                assert_eq!(
                    values[0].param_value.to_bits(),
                    before[index].unwrap().to_wire().to_bits(),
                    "{name}"
                );
            } else {
                let v = h.sim.params().get(index).unwrap().as_f64();
                let spec = h.sim.params().spec(index).unwrap();
                assert!(v.is_finite() && (spec.min..=spec.max).contains(&v), "{name} = {v}");
            }
        }
    }
    h.run_for(0.5);
    assert!(h.sim.state().is_finite());
    let settings = h.sim.settings();
    assert!(settings.takeoff_altitude_m.is_finite() && settings.offboard_loss_timeout_s.is_finite());
}

#[test]
fn unknown_and_unhandled_messages_are_ignored() {
    let mut h = hovering(true);
    let before = h.sim.position_enu_m();
    let mode = h.sim.mode();
    let rc = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        target_system: 1,
        target_component: 1,
        chan1_raw: 2000,
        chan3_raw: 2000,
        ..RC_CHANNELS_OVERRIDE_DATA::DEFAULT
    });
    let manual = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        target: 1,
        x: i16::MAX,
        y: i16::MIN,
        z: 1000,
        r: i16::MAX,
        ..MANUAL_CONTROL_DATA::DEFAULT
    });
    for _ in 0..100 {
        for m in [&rc, &manual] {
            let out = h.send(msg(m));
            assert!(acks(&out).is_empty());
        }
        // An id the dialect does not know: the decoder drops it, nothing arrives.
        assert!(
            rendezvous_common::proto::decode_datagram(&[
                0xFD, 1, 0, 0, 0, 255, 190, 0xCD, 0xAB, 0x0E, 7, 0, 0
            ])
            .frames
            .is_empty()
        );
    }
    h.run_for(0.5);
    assert!((h.sim.position_enu_m() - before).norm() < 0.05, "the hover holds");
    assert_eq!(h.sim.mode(), mode);
}

#[test]
fn a_flood_of_param_request_lists_is_answered_within_its_budget() {
    let mut h = hovering(true);
    let n = h.sim.params().count();
    let list = msg(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let before = h.sim.position_enu_m();
    let mut inbox: Vec<Incoming<Peer>> = Vec::new();
    for _ in 0..50 {
        inbox.push(list.clone());
    }
    // 50 requests in every tick for a second: 50 000 of them, what a flood delivers. Full
    // lists are answered within the budget only: the burst, then the rate.
    let mut lists_answered = 0;
    for _ in 0..1000 {
        let out = h.tick(inbox.clone());
        let values = mav(&out).into_iter().filter(|m| matches!(m, MavMessage::PARAM_VALUE(_))).count();
        assert_eq!(values % n, 0, "whole lists only");
        lists_answered += values / n;
        assert!(out.len() <= values + fuzzing::MAX_UNPROMPTED_PER_TICK);
    }
    let budget = PARAM_LIST_BURST as usize + PARAM_LISTS_PER_S as usize;
    assert!((budget - 1..=budget).contains(&lists_answered), "{lists_answered} lists in 1 s");
    assert_eq!(h.sim.param_lists_refused(), 50_000 - lists_answered as u64);
    assert!((h.sim.position_enu_m() - before).norm() < 0.05, "the hover holds through it");
    assert_eq!(h.sim.mode(), Px4Mode::Offboard, "the setpoint stream got through the flood");
    assert!(h.sim.state().is_finite());
}

/// One mission message with hostile fields: any count and seq, any type, coordinates and
/// parameters that may be NaN, infinite or far out of range, from one of two clients.
#[allow(deprecated)] // MISSION_ITEM: the float form old clients still send
fn mission_message() -> impl Strategy<Value = (bool, MavMessage)> {
    use mavlink::dialects::common::{
        MISSION_COUNT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA, MavCmd,
        MavFrame, MavMissionType,
    };
    let mission_type = prop_oneof![
        Just(MavMissionType::MAV_MISSION_TYPE_MISSION),
        Just(MavMissionType::MAV_MISSION_TYPE_FENCE),
        Just(MavMissionType::MAV_MISSION_TYPE_RALLY),
        Just(MavMissionType::MAV_MISSION_TYPE_ALL),
    ];
    let float =
        prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(-1e30f32), -200.0f32..200.0, 0.0f32..10.0];
    let command = prop_oneof![
        Just(MavCmd::MAV_CMD_NAV_WAYPOINT),
        Just(MavCmd::MAV_CMD_DO_JUMP),
        Just(MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION),
        Just(MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION),
        Just(MavCmd::MAV_CMD_NAV_RALLY_POINT),
    ];
    #[allow(deprecated)]
    let frame = prop_oneof![
        Just(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
        Just(MavFrame::MAV_FRAME_GLOBAL),
        Just(MavFrame::MAV_FRAME_MISSION),
        Just(MavFrame::MAV_FRAME_LOCAL_NED),
    ];
    let seq = prop_oneof![0u16..4, Just(u16::MAX)];
    let item = (
        seq.clone(),
        command,
        frame,
        mission_type.clone(),
        float.clone(),
        float.clone(),
        any::<i32>(),
        any::<i32>(),
    );
    prop_oneof![
        (mission_type.clone(), prop_oneof![0u16..5, Just(65), Just(501), Just(u16::MAX)]).prop_map(
            |(t, count)| {
                MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count,
                    target_system: 1,
                    target_component: 1,
                    mission_type: t,
                    opaque_id: 0,
                })
            }
        ),
        item.clone().prop_map(|(seq, command, frame, t, p1, z, x, y)| {
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                param1: p1,
                z,
                x,
                y,
                seq,
                command,
                frame,
                target_system: 1,
                target_component: 1,
                mission_type: t,
                ..MISSION_ITEM_INT_DATA::DEFAULT
            })
        }),
        item.prop_map(|(seq, command, frame, t, p1, z, x, y)| {
            #[allow(deprecated)]
            MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
                param1: p1,
                z,
                x: x as f32 * 1e-7,
                y: y as f32 * 1e-7,
                seq,
                command,
                frame,
                target_system: 1,
                target_component: 1,
                mission_type: t,
                ..MISSION_ITEM_DATA::DEFAULT
            })
        }),
        (mission_type.clone(), seq).prop_map(|(t, seq)| {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: t,
            })
        }),
        mission_type.prop_map(|t| {
            MavMessage::MISSION_REQUEST_LIST(mavlink::dialects::common::MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: t,
            })
        }),
    ]
    .prop_flat_map(|m| (any::<bool>(), Just(m)))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    #[test]
    fn hostile_mission_traffic_never_panics_and_stores_only_checked_items(
        messages in proptest::collection::vec(mission_message(), 1..40)
    ) {
        use mavlink::dialects::common::MavMissionType;
        let mut h = Harness::default_vehicle();
        for (second_client, m) in &messages {
            let incoming = if *second_client { msg_from(9, 254, 1, m) } else { msg(m) };
            h.send(incoming);
        }
        h.run_for(6.0);
        for (t, capacity) in [
            (MavMissionType::MAV_MISSION_TYPE_MISSION, 500),
            (MavMissionType::MAV_MISSION_TYPE_FENCE, 64),
            (MavMissionType::MAV_MISSION_TYPE_RALLY, 32),
        ] {
            let items = h.sim.mission_items(t);
            prop_assert!(items.len() <= capacity);
            for i in items {
                prop_assert!(i.mission_type == t);
                prop_assert!(i.z.is_finite());
                prop_assert!((f64::from(i.x) * 1e-7).abs() <= 90.0 || i.frame == mavlink::dialects::common::MavFrame::MAV_FRAME_MISSION);
            }
        }
        // Whatever came before, the protocol is free again after its 5 s timeout.
        let t = MavMissionType::MAV_MISSION_TYPE_RALLY;
        let rally = global_item(0, mavlink::dialects::common::MavCmd::MAV_CMD_NAV_RALLY_POINT, t, 0.0, [1.0, 2.0, 3.0]);
        let ack = upload_items(&mut h, t, &[rally]);
        prop_assert_eq!(ack.mavtype, mavlink::dialects::common::MavMissionResult::MAV_MISSION_ACCEPTED);
    }
}
