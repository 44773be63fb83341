//! Hostile-input harness: one function that feeds a byte "program" of datagrams and ticks
//! to a [`Sim`] and checks, after every tick, that the vehicle is still sane. The cargo-fuzz
//! target (`fuzz/fuzz_targets/vehicle_input.rs`) and the test suite (`tests/hostile.rs`)
//! both call [`run_program`], so a bounded run of the fuzzer's checks is part of
//! `cargo test`.
//!
//! A program is read byte by byte; each operation appends to the datagram being built, sends
//! it, or runs ticks. Templates are valid frames of the kinds a ground station sends (commands,
//! setpoints, parameters, missions), so mutations of them reach deep into the handlers where
//! random bytes would stop at the CRC:
//!
//! | op (`byte % 8`) | operands | effect |
//! | --- | --- | --- |
//! | 0 | `len`, `len` bytes | raw bytes appended to the datagram |
//! | 1 | `template`, `flags`, `n`, `n` × (`pos`, `xor`), [`len`], [`cut`] | a template frame, mutated (see [`MutationFlags`]) |
//! | 2 | `template`, `offset`, `n`, `n` bytes | payload bytes overwritten, CRC fixed: well-formed, absurd values |
//! | 3 | `n` | the datagram is delivered, then `n + 1` ticks run |
//! | 4 | `peer` | the datagram is delivered; later ones come from peer `peer % 4` |
//! | 5..=7 | | the datagram is delivered (several may arrive within one tick) |
//!
//! The checks ([`check_tick`]): position, velocity, attitude, body rates and rotor speeds
//! finite; rotor speeds within the model's range; the vehicle no faster, and no further from
//! where it started, than its speed limits allow ([`SpeedEnvelope`]); sim time advanced by exactly one step; at most one COMMAND_ACK per
//! command frame and a bounded number of messages per tick; every message sent encodes and
//! decodes back as one frame. A violation panics with what was wrong, which is what a fuzzer
//! reports as a crash.

use mavlink::dialects::common::{
    COMMAND_INT_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_REQUEST_LIST_DATA, MavCmd,
    MavFrame, MavMessage, MavMissionType, MavParamType, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA, PositionTargetTypemask, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MavHeader, Message, calculate_crc};
use rendezvous_common::proto::build::gcs_heartbeat;
use rendezvous_common::proto::command::{COMMAND_INT_ID, COMMAND_LONG_ID};
use rendezvous_common::proto::mask::masks;
use rendezvous_common::proto::wire::{IFLAG_SIGNED, STX_V1, STX_V2, is_known_message};
use rendezvous_common::proto::{CommandLong, Encoder, decode_datagram};

use crate::sim::{Incoming, OutMessage, Outbound, Sim, SimConfig, cmd};
use crate::telemetry::ids;

/// The system id of the vehicle under test; templates target it.
pub const VEHICLE_SYSTEM_ID: u8 = 1;
/// The templates' sender: a ground station's usual address.
pub const GCS_SYSTEM_ID: u8 = 255;
pub const GCS_COMPONENT_ID: u8 = 190;
/// Ticks one program may run at most (3 s of sim time at 1 kHz), so one input stays fast.
pub const MAX_TICKS_PER_PROGRAM: usize = 3_000;
/// Ticks run after the program, so the effects of its last frames are flown too.
pub const SETTLE_TICKS: usize = 200;
/// How far the vehicle's speed may pass the limit it flies to: the position controller
/// clamps its velocity demand to the limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, the
/// takeoff and landing speeds) and attitude targets are refused, so only the velocity loop's
/// overshoot is left. Measured under the hostile tests' programs: at most 0.99 of the climb
/// limit; 10 % on top.
pub const SPEED_OVERSHOOT: f64 = 1.1;
/// Messages one tick may send besides the replies to its frames (telemetry, STATUSTEXT).
pub const MAX_UNPROMPTED_PER_TICK: usize = 64;
/// The largest datagram a program builds, in bytes (a UDP payload is never larger here).
pub const MAX_DATAGRAM_LEN: usize = 4_096;

/// The second operand of op 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MutationFlags(pub u8);

impl MutationFlags {
    /// MAVLink 1 framing instead of 2 (for messages with ids below 256).
    pub const V1: u8 = 0x01;
    /// The MAVLink 2 signed flag and a 13-byte signature of zeros (nobody checks it here).
    pub const SIGNED: u8 = 0x02;
    /// Recompute the CRC after the xor mutations, so they reach the payload decoders.
    pub const FIX_CRC: u8 = 0x04;
    /// Cut the frame after `cut % len` bytes (one more operand).
    pub const TRUNCATE: u8 = 0x08;
    /// Replace the length byte with the next operand (a length field that lies).
    pub const LIE_LENGTH: u8 = 0x10;

    fn has(self, flag: u8) -> bool {
        self.0 & flag != 0
    }
}

/// Valid messages of every kind a ground station sends a vehicle, addressed to it.
pub fn templates() -> Vec<MavMessage> {
    let command = |command: MavCmd, params: [f32; 7]| {
        MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command,
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            confirmation: 0,
        })
    };
    let nan = f32::NAN;
    let setpoint = |mask: u16, frame: MavFrame| {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 1_000,
            x: 1.0,
            y: -1.0,
            z: -2.0,
            vx: 0.5,
            vy: 0.0,
            vz: -0.1,
            afx: 0.0,
            afy: 0.1,
            afz: 0.0,
            yaw: 0.3,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_retain(mask),
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            coordinate_frame: frame,
        })
    };
    let param_set = |name: &str, value: f32, ty: MavParamType| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            param_id: name.into(),
            param_type: ty,
        })
    };
    vec![
        gcs_heartbeat(),
        command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        command(MavCmd::MAV_CMD_NAV_TAKEOFF, [nan, 0.0, 0.0, nan, nan, nan, nan]),
        command(MavCmd::MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, nan, nan, nan, nan]),
        command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]),
        command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [ids::LOCAL_POSITION_NED as f32, 1_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [ids::AUTOPILOT_VERSION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        command(MavCmd::MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.3978, 8.5456, 490.0]),
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: nan,
            x: 473_977_420,
            y: 85_455_940,
            z: 3.0,
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 0,
        }),
        setpoint(masks::POS_VEL_ACC_YAW, MavFrame::MAV_FRAME_LOCAL_NED),
        setpoint(masks::POSITION_YAW, MavFrame::MAV_FRAME_LOCAL_NED),
        // BODY_NED is deprecated upstream, yet MAVSDK and PX4 still use it (docs/interop.md
        // item 15).
        #[allow(deprecated)]
        setpoint(masks::VELOCITY_YAW, MavFrame::MAV_FRAME_BODY_NED),
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: 0.5,
            ..SET_ATTITUDE_TARGET_DATA::DEFAULT
        }),
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
        }),
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            param_id: "MIS_TAKEOFF_ALT".into(),
        }),
        param_set("MIS_TAKEOFF_ALT", 3.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        param_set("MPC_XY_VEL_MAX", 5.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        param_set("COM_OBL_RC_ACT", f32::from_bits(4), MavParamType::MAV_PARAM_TYPE_INT32),
        param_set("GF_MAX_HOR_DIST", 20.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 3,
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            opaque_id: 0,
        }),
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: VEHICLE_SYSTEM_ID,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
        }),
        #[allow(deprecated)]
        MavMessage::PING(mavlink::dialects::common::PING_DATA {
            time_usec: 123_456,
            seq: 9,
            target_system: 0,
            target_component: 0,
        }),
    ]
}

/// `message` framed as MAVLink 2 (or 1) from the ground station, with sequence `sequence`.
pub fn frame_bytes(message: &MavMessage, v1: bool, sequence: u8) -> Vec<u8> {
    let header = MavHeader { system_id: u32::from(GCS_SYSTEM_ID), component_id: GCS_COMPONENT_ID, sequence };
    let mut out = Vec::new();
    let written = if v1 && message.message_id() < 256 {
        mavlink::write_v1_msg(&mut out, header, message)
    } else {
        mavlink::write_v2_msg(&mut out, header, message)
    };
    // Writing into a Vec cannot fail; an empty frame would only make the input weaker.
    if written.is_err() {
        out.clear();
    }
    out
}

/// A COMMAND_LONG for any command number, built raw (the crate's enum lacks many).
pub fn command_bytes(command: u16, params: [f32; 7], target_system: u8) -> Vec<u8> {
    let c = CommandLong { target_system, target_component: 1, command, confirmation: 0, params };
    let raw = c.to_raw();
    Encoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID).encode(0, &raw).unwrap_or_default()
}

/// Rewrites the CRC of the frame at the start of `bytes` as its header says it is laid out,
/// if the frame fits and the dialect knows its id. Returns whether it did.
pub fn fix_crc(bytes: &mut [u8]) -> bool {
    let (header_len, message_id) = match bytes.first() {
        Some(&STX_V2) if bytes.len() >= 10 => (10, u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0])),
        Some(&STX_V1) if bytes.len() >= 6 => (6, u32::from(bytes[5])),
        _ => return false,
    };
    let payload_end = header_len + usize::from(bytes[1]);
    if bytes.len() < payload_end + 2 || !is_known_message(message_id) {
        return false;
    }
    let crc = calculate_crc(&bytes[1..payload_end], MavMessage::extra_crc(message_id));
    bytes[payload_end..payload_end + 2].copy_from_slice(&crc.to_le_bytes());
    true
}

/// Sets the MAVLink 2 signed flag and appends a signature (link 0, zero timestamp and
/// value). The CRC covers the flags byte, so it is recomputed.
pub fn sign_unchecked(frame: &mut Vec<u8>) {
    if frame.first() == Some(&STX_V2) && frame.len() > 2 {
        frame[2] |= IFLAG_SIGNED;
        fix_crc(frame);
        frame.extend([0u8; 13]);
    }
}

/// A vehicle hovering in AUTO.LOITER at MIS_TAKEOFF_ALT, got there through MAVLink (arm,
/// NAV_TAKEOFF): the richer starting state for hostile input.
pub fn loitering_vehicle() -> Sim {
    let mut sim = fresh_vehicle();
    let command = |c: u16, p: [f32; 7]| {
        decode_datagram(&command_bytes(c, p, VEHICLE_SYSTEM_ID))
            .frames
            .into_iter()
            .map(|f| Incoming::new(0u8, f))
            .collect::<Vec<_>>()
    };
    let nan = f32::NAN;
    sim.tick(&command(cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    sim.tick(&command(cmd::NAV_TAKEOFF, [nan, 0.0, 0.0, nan, nan, nan, nan]));
    for _ in 0..10_000 {
        sim.tick::<u8>(&[]);
        if sim.mode() == rendezvous_common::proto::Px4Mode::AutoLoiter {
            break;
        }
    }
    sim
}

/// The default vehicle on the ground, disarmed, system id [`VEHICLE_SYSTEM_ID`].
pub fn fresh_vehicle() -> Sim {
    match Sim::new(SimConfig::new(VEHICLE_SYSTEM_ID)) {
        Ok(sim) => sim,
        Err(e) => panic!("the default vehicle configuration is valid: {e}"),
    }
}

/// What one program did, for tests that want more than "no panic".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Outcome {
    pub datagrams: usize,
    pub frames: usize,
    pub ticks: usize,
    pub messages_sent: usize,
    pub acks: usize,
}

/// Reads bytes of a program; past the end every read is 0, so any prefix is a program.
struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn byte(&mut self) -> u8 {
        let b = self.data.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        b
    }

    fn bytes(&mut self, n: usize) -> &[u8] {
        let start = self.at.min(self.data.len());
        let end = (self.at + n).min(self.data.len());
        self.at += n;
        &self.data[start..end]
    }

    fn done(&self) -> bool {
        self.at >= self.data.len()
    }
}

/// Runs `program` against `sim` (see the module docs), then [`SETTLE_TICKS`] more ticks,
/// checking every tick. Panics on the first violation.
pub fn run_program(sim: &mut Sim, program: &[u8]) -> Outcome {
    let templates = templates();
    let mut envelope = SpeedEnvelope::starting(sim);
    let mut outcome = Outcome::default();
    let mut reader = Reader { data: program, at: 0 };
    let mut datagram: Vec<u8> = Vec::new();
    let mut inbox: Vec<Incoming<u8>> = Vec::new();
    let mut peer = 0u8;
    let mut sequence = 0u8;
    let deliver = |datagram: &mut Vec<u8>, inbox: &mut Vec<Incoming<u8>>, peer: u8, outcome: &mut Outcome| {
        if datagram.is_empty() {
            return;
        }
        outcome.datagrams += 1;
        inbox.extend(Incoming::from_datagram(peer, datagram));
        datagram.clear();
    };
    while !reader.done() && outcome.ticks < MAX_TICKS_PER_PROGRAM {
        match reader.byte() % 8 {
            0 => {
                let n = usize::from(reader.byte());
                datagram.extend_from_slice(reader.bytes(n));
            }
            1 => {
                let template = &templates[usize::from(reader.byte()) % templates.len()];
                let flags = MutationFlags(reader.byte());
                sequence = sequence.wrapping_add(1);
                let mut frame = frame_bytes(template, flags.has(MutationFlags::V1), sequence);
                if flags.has(MutationFlags::SIGNED) {
                    sign_unchecked(&mut frame);
                }
                for _ in 0..reader.byte() % 8 {
                    let (pos, xor) = (usize::from(reader.byte()), reader.byte());
                    if !frame.is_empty() {
                        let at = pos % frame.len();
                        frame[at] ^= xor;
                    }
                }
                if flags.has(MutationFlags::LIE_LENGTH) && frame.len() > 1 {
                    frame[1] = reader.byte();
                }
                if flags.has(MutationFlags::FIX_CRC) {
                    fix_crc(&mut frame);
                }
                if flags.has(MutationFlags::TRUNCATE) && !frame.is_empty() {
                    let keep = usize::from(reader.byte()) % frame.len();
                    frame.truncate(keep);
                }
                datagram.extend(frame);
            }
            2 => {
                let template = &templates[usize::from(reader.byte()) % templates.len()];
                sequence = sequence.wrapping_add(1);
                let mut frame = frame_bytes(template, false, sequence);
                let offset = usize::from(reader.byte());
                let n = usize::from(reader.byte() % 16);
                let values = reader.bytes(n).to_vec();
                // MAVLink 2 payloads are trimmed of trailing zeros: widen to the full length
                // first, so any field can be overwritten.
                widen_v2_payload(&mut frame, base_payload_len(template));
                let payload_len = usize::from(frame.get(1).copied().unwrap_or(0));
                for (i, v) in values.into_iter().enumerate() {
                    if payload_len > 0 {
                        frame[10 + (offset + i) % payload_len] = v;
                    }
                }
                fix_crc(&mut frame);
                datagram.extend(frame);
            }
            3 => {
                deliver(&mut datagram, &mut inbox, peer, &mut outcome);
                let n = usize::from(reader.byte()) + 1;
                for _ in 0..n {
                    if outcome.ticks >= MAX_TICKS_PER_PROGRAM {
                        break;
                    }
                    checked_tick(sim, &mut inbox, &mut envelope, &mut outcome);
                }
            }
            4 => {
                deliver(&mut datagram, &mut inbox, peer, &mut outcome);
                peer = reader.byte() % 4;
            }
            _ => deliver(&mut datagram, &mut inbox, peer, &mut outcome),
        }
        if datagram.len() > MAX_DATAGRAM_LEN {
            datagram.truncate(MAX_DATAGRAM_LEN);
            deliver(&mut datagram, &mut inbox, peer, &mut outcome);
        }
    }
    deliver(&mut datagram, &mut inbox, peer, &mut outcome);
    for _ in 0..SETTLE_TICKS {
        checked_tick(sim, &mut inbox, &mut envelope, &mut outcome);
    }
    outcome
}

/// The payload length of `message`'s base fields, untrimmed (MAVLink 1 never trims).
fn base_payload_len(message: &MavMessage) -> usize {
    let mut buf = [0u8; 255];
    message.ser(mavlink::MavlinkVersion::V1, &mut buf)
}

/// Pads a MAVLink 2 frame's payload with zeros up to `len` bytes (what the sender trimmed).
fn widen_v2_payload(frame: &mut Vec<u8>, len: usize) {
    if frame.first() != Some(&STX_V2) || frame.len() < 12 {
        return;
    }
    let have = usize::from(frame[1]);
    let len = len.min(255);
    if len <= have {
        return;
    }
    let payload_end = 10 + have;
    frame.splice(payload_end..payload_end, std::iter::repeat_n(0u8, len - have));
    frame[1] = len as u8;
}

/// Where the vehicle may be, and how fast, after a program's ticks: never faster than the
/// highest speed limits it has had so far (times [`SPEED_OVERSHOOT`]), except downward,
/// where it may also fall (unpowered, from the highest point it reached: drag only slows
/// it), and never further from its start than those speeds times the time elapsed.
#[derive(Debug, Clone)]
pub struct SpeedEnvelope {
    start_m: nalgebra::Vector3<f64>,
    started: rendezvous_common::time::SimTime,
    /// The highest limits so far. [m/s]
    horizontal_mps: f64,
    up_mps: f64,
    down_mps: f64,
    /// The highest altitude so far, ENU up. [m]
    highest_m: f64,
}

impl SpeedEnvelope {
    /// The envelope of a program starting now, from where `sim` is.
    pub fn starting(sim: &Sim) -> SpeedEnvelope {
        let mut envelope = SpeedEnvelope {
            start_m: sim.position_enu_m(),
            started: sim.now(),
            horizontal_mps: 0.0,
            up_mps: 0.0,
            down_mps: 0.0,
            highest_m: sim.position_enu_m().z,
        };
        envelope.widen(sim);
        envelope
    }

    /// Takes in the vehicle's current limits and altitude.
    fn widen(&mut self, sim: &Sim) {
        use crate::params::Param;
        let p = sim.params();
        self.horizontal_mps = self.horizontal_mps.max(p.f64(Param::MPC_XY_VEL_MAX));
        self.up_mps = self.up_mps.max(p.f64(Param::MPC_Z_VEL_MAX_UP)).max(p.f64(Param::MPC_TKO_SPEED));
        self.down_mps = self.down_mps.max(p.f64(Param::MPC_Z_VEL_MAX_DN)).max(p.f64(Param::MPC_LAND_SPEED));
        self.highest_m = self.highest_m.max(sim.position_enu_m().z);
    }

    /// Panics, saying what and by how much, if `sim`'s state lies outside the envelope.
    pub fn check(&mut self, sim: &Sim) {
        let s = sim.state();
        let v = s.velocity_mps;
        let horizontal_mps = SPEED_OVERSHOOT * self.horizontal_mps;
        let up_mps = SPEED_OVERSHOOT * self.up_mps;
        // A fall from the highest point reached, starting at the descent limit.
        let fallen_m = (self.highest_m - s.position_m.z).max(0.0);
        let down_mps =
            ((SPEED_OVERSHOOT * self.down_mps).powi(2) + 2.0 * crate::model::GRAVITY_MPS2 * fallen_m).sqrt();
        let speed_xy = v.xy().norm();
        assert!(
            speed_xy <= horizontal_mps,
            "horizontal speed {speed_xy:.3} m/s, limits allow {horizontal_mps:.3}"
        );
        assert!(v.z <= up_mps, "climbing at {:.3} m/s, limits allow {up_mps:.3}", v.z);
        assert!(-v.z <= down_mps, "descending at {:.3} m/s, limits and a fall allow {down_mps:.3}", -v.z);
        // A millimetre for the step the position is integrated in.
        let elapsed_s = sim.now().saturating_since(self.started).as_secs_f64();
        let moved = s.position_m - self.start_m;
        let reach_m = horizontal_mps * elapsed_s + 1e-3;
        assert!(
            moved.xy().norm() <= reach_m,
            "{:.3} m from its start in {elapsed_s:.3} s, limits allow {reach_m:.3}",
            moved.xy().norm()
        );
        let rise_m = up_mps * elapsed_s + 1e-3;
        assert!(
            moved.z <= rise_m,
            "{:.3} m above its start in {elapsed_s:.3} s, limits allow {rise_m:.3}",
            moved.z
        );
        self.widen(sim);
    }
}

/// One tick on `inbox` (emptied), then every check of the module docs.
fn checked_tick(
    sim: &mut Sim,
    inbox: &mut Vec<Incoming<u8>>,
    envelope: &mut SpeedEnvelope,
    outcome: &mut Outcome,
) {
    let before = sim.now();
    let frames = std::mem::take(inbox);
    let out = sim.tick(&frames);
    outcome.ticks += 1;
    outcome.frames += frames.len();
    outcome.messages_sent += out.len();
    check_tick(sim, before, &frames, &out, envelope);
    outcome.acks += out.iter().filter(|o| matches!(o.message, OutMessage::Ack(_))).count();
}

/// The checks after one tick that handled `frames` and returned `out` (module docs).
pub fn check_tick<P>(
    sim: &Sim,
    before: rendezvous_common::time::SimTime,
    frames: &[Incoming<P>],
    out: &[Outbound<P>],
    envelope: &mut SpeedEnvelope,
) {
    let s = sim.state();
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    assert!(finite(s.position_m.as_slice()), "position not finite: {:?}", s.position_m);
    assert!(finite(s.velocity_mps.as_slice()), "velocity not finite: {:?}", s.velocity_mps);
    assert!(finite(s.attitude.coords.as_slice()), "attitude not finite: {:?}", s.attitude);
    assert!(
        finite(s.angular_velocity_radps.as_slice()),
        "body rates not finite: {:?}",
        s.angular_velocity_radps
    );
    assert!(finite(&s.rotor_speeds_radps), "rotor speeds not finite: {:?}", s.rotor_speeds_radps);
    let max_rotor = sim.quadrotor().model().rotor_speed_max_radps;
    assert!(
        s.rotor_speeds_radps.iter().all(|&w| (0.0..=max_rotor * 1.000_001).contains(&w)),
        "rotor speeds {:?} outside 0..={max_rotor} rad/s",
        s.rotor_speeds_radps
    );
    envelope.check(sim);
    assert_eq!(sim.now(), before + sim.step(), "sim time advances one step per tick");
    let commands =
        frames.iter().filter(|f| matches!(f.frame.message_id, COMMAND_INT_ID | COMMAND_LONG_ID)).count();
    let acks = out.iter().filter(|o| matches!(o.message, OutMessage::Ack(_))).count();
    assert!(acks <= commands, "{acks} COMMAND_ACKs for {commands} commands");
    let bound = MAX_UNPROMPTED_PER_TICK + frames.len() * (sim.params().count() + 2);
    assert!(out.len() <= bound, "{} messages in one tick for {} frames", out.len(), frames.len());
    let encoder = Encoder::new(sim.address().system_id, sim.address().component_id);
    for o in out {
        let bytes = match encoder.encode(0, &o.message) {
            Ok(bytes) => bytes,
            Err(e) => panic!("message {} does not encode: {e}", o.message.message_id()),
        };
        let d = decode_datagram(&bytes);
        assert_eq!(d.frames.len(), 1, "message {} does not decode back", o.message.message_id());
    }
}
