//! A ground station in a box for the sim's integration tests: frames built as a GCS sends
//! them (through the real encoder and decoder), ticks with optional setpoint streams, and a
//! log of everything the vehicle sent, stamped with sim time.

#![allow(dead_code)]

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame,
    MavMessage, MavMissionType, MavParamType, MavSeverity, PARAM_SET_DATA, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;
use rendezvous_common::proto::command::COMMAND_LONG_ID;
use rendezvous_common::proto::mask::masks;
use rendezvous_common::proto::{CommandAck, CommandLong, Encoder, Px4Mode, RawMessage, decode_datagram};
use rendezvous_common::time::SimTime;
use rendezvous_vehicle::sim::{FORCE_ARM_MAGIC, cmd};
use rendezvous_vehicle::{Destination, GeoOrigin, Incoming, OutMessage, Outbound, Sim, SimConfig};

pub type Peer = u32;
/// The peer handle of the test's ground station.
pub const GCS: Peer = 7;
pub const GCS_SYS: u8 = 255;
pub const GCS_COMP: u8 = 190;

pub fn msg(m: &MavMessage) -> Incoming<Peer> {
    Incoming::from_message(GCS, GCS_SYS, GCS_COMP, m).expect("frames")
}

pub fn msg_from(peer: Peer, sys: u8, comp: u8, m: &MavMessage) -> Incoming<Peer> {
    Incoming::from_message(peer, sys, comp, m).expect("frames")
}

/// PARAM_SET of `name` to `value` (bytewise for INT32, as the protocol has it) for system 1.
pub fn param_set(name: &str, value: f32, ty: MavParamType) -> Incoming<Peer> {
    msg(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: ty,
    }))
}

/// A frame with any message id and payload, as a GCS would send it.
pub fn raw(message_id: u32, payload: Vec<u8>) -> Incoming<Peer> {
    let bytes =
        Encoder::new(GCS_SYS, GCS_COMP).encode(0, &RawMessage { message_id, payload }).expect("encodes");
    let mut d = decode_datagram(&bytes);
    Incoming::new(GCS, d.frames.swap_remove(0))
}

/// COMMAND_LONG with any command number, target (1, 1).
pub fn command(command: u16, params: [f32; 7], confirmation: u8) -> Incoming<Peer> {
    command_to(1, 1, command, params, confirmation)
}

pub fn command_to(sys: u8, comp: u8, command: u16, params: [f32; 7], confirmation: u8) -> Incoming<Peer> {
    let c = CommandLong { target_system: sys, target_component: comp, command, confirmation, params };
    raw(COMMAND_LONG_ID, c.to_payload().to_vec())
}

pub fn arm_cmd() -> Incoming<Peer> {
    command(cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0)
}

pub fn disarm_cmd(force: bool) -> Incoming<Peer> {
    command(
        cmd::COMPONENT_ARM_DISARM,
        [0.0, if force { FORCE_ARM_MAGIC } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    )
}

pub fn mode_cmd(mode: Px4Mode) -> Incoming<Peer> {
    let p = [1.0, f32::from(mode.main_mode()), f32::from(mode.sub_mode()), 0.0, 0.0, 0.0, 0.0];
    command(cmd::DO_SET_MODE, p, 0)
}

pub fn takeoff_cmd() -> Incoming<Peer> {
    command(cmd::NAV_TAKEOFF, [f32::NAN, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN], 0)
}

pub fn land_cmd() -> Incoming<Peer> {
    command(cmd::NAV_LAND, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN], 0)
}

/// The crate's COMMAND_LONG for a known command (exercises the decoded path too).
pub fn crate_command(cmd: MavCmd, p1: f32, p2: f32) -> Incoming<Peer> {
    msg(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    }))
}

/// A LOCAL_NED setpoint with `mask`.
pub fn setpoint(
    time_boot_ms: u32,
    mask: u16,
    pos_ned: [f32; 3],
    vel_ned: [f32; 3],
    acc_ned: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: pos_ned[0],
        y: pos_ned[1],
        z: pos_ned[2],
        vx: vel_ned[0],
        vy: vel_ned[1],
        vz: vel_ned[2],
        afx: acc_ned[0],
        afy: acc_ned[1],
        afz: acc_ned[2],
        yaw,
        yaw_rate,
        type_mask: PositionTargetTypemask::from_bits_retain(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// Hold a NED position, position + yaw mask (MAVSDK's `set_position_ned`).
pub fn hold_ned(time_boot_ms: u32, pos_ned: [f32; 3]) -> MavMessage {
    setpoint(time_boot_ms, masks::POSITION_YAW, pos_ned, [0.0; 3], [0.0; 3], 0.0, 0.0)
}

pub type Stream = Box<dyn FnMut(SimTime) -> MavMessage>;

/// A sim, a setpoint stream and the log of what it sent.
pub struct Harness {
    pub sim: Sim,
    pub log: Vec<(SimTime, Outbound<Peer>)>,
    stream: Option<(u64, Stream)>,
}

impl Harness {
    pub fn new(config: SimConfig) -> Self {
        Harness { sim: Sim::new(config).expect("valid config"), log: Vec::new(), stream: None }
    }

    /// A harness around a copy of an existing sim (e.g. one already flying).
    pub fn from_sim(sim: Sim) -> Self {
        Harness { sim, log: Vec::new(), stream: None }
    }

    pub fn default_vehicle() -> Self {
        Self::new(SimConfig::new(1))
    }

    /// Streams `f(now)` every `1/rate_hz` of sim time, from the next tick on.
    pub fn stream(&mut self, rate_hz: f64, f: impl FnMut(SimTime) -> MavMessage + 'static) {
        let period_ns = (1e9 / rate_hz).round() as u64;
        self.stream = Some((period_ns, Box::new(f)));
    }

    pub fn stop_stream(&mut self) {
        self.stream = None;
    }

    /// One tick with `inbox` (plus the stream's setpoint if one is due); returns this
    /// tick's output, also appended to the log.
    pub fn tick(&mut self, mut inbox: Vec<Incoming<Peer>>) -> Vec<Outbound<Peer>> {
        let now = self.sim.now();
        if let Some((period, f)) = &mut self.stream
            && now.as_nanos().is_multiple_of(*period)
        {
            inbox.push(msg(&f(now)));
        }
        let out = self.sim.tick(&inbox);
        let t = self.sim.now();
        self.log.extend(out.iter().cloned().map(|o| (t, o)));
        out
    }

    /// Sends `inbox` in one tick and returns the output of that tick.
    pub fn send(&mut self, inbox: Incoming<Peer>) -> Vec<Outbound<Peer>> {
        self.tick(vec![inbox])
    }

    pub fn run_for(&mut self, secs: f64) {
        let ticks = (secs / self.sim.step().as_secs_f64()).round() as u64;
        for _ in 0..ticks {
            self.tick(Vec::new());
        }
    }

    /// Runs until `done` holds or `max_secs` pass; true if it held.
    pub fn run_until(&mut self, max_secs: f64, mut done: impl FnMut(&Sim) -> bool) -> bool {
        let end = self.sim.now().as_secs_f64() + max_secs;
        while self.sim.now().as_secs_f64() < end {
            if done(&self.sim) {
                return true;
            }
            self.tick(Vec::new());
        }
        done(&self.sim)
    }

    /// The COMMAND_ACK sent in reply to `inbox`, sent alone in one tick. Panics unless
    /// there is exactly one.
    pub fn ack_of(&mut self, inbox: Incoming<Peer>) -> CommandAck {
        let out = self.send(inbox);
        let acks = acks(&out);
        assert_eq!(acks.len(), 1, "exactly one COMMAND_ACK: {out:?}");
        acks[0]
    }

    /// Takes off through the stream and OFFBOARD to hover at `height_m` [m] above the spawn
    /// (ENU z), spawn at the origin.
    pub fn hover_offboard(&mut self, height_m: f32) {
        self.hover_offboard_facing(height_m, 0.0);
    }

    /// The same, facing `yaw_ned_rad` (0: north).
    pub fn hover_offboard_facing(&mut self, height_m: f32, yaw_ned_rad: f32) {
        self.stream(50.0, move |t| {
            setpoint(
                t.time_boot_ms(),
                masks::POSITION_YAW,
                [0.0, 0.0, -height_m],
                [0.0; 3],
                [0.0; 3],
                yaw_ned_rad,
                0.0,
            )
        });
        self.run_for(0.1);
        assert_eq!(self.ack_of(arm_cmd()).result, result::ACCEPTED, "arm");
        assert_eq!(self.ack_of(mode_cmd(Px4Mode::Offboard)).result, result::ACCEPTED, "offboard");
        let h = f64::from(height_m);
        assert!(self.run_until(10.0, |s| (s.position_enu_m().z - h).abs() < 0.02
            && s.state().velocity_mps.norm() < 0.05));
    }

    /// [s] Sim time of the last setpoint the stream (period `period_s`) sent before now.
    pub fn last_stream_time_s(&self, period_s: f64) -> f64 {
        let period = (period_s * 1e9).round() as u64;
        ((self.sim.now().as_nanos() - 1) / period * period) as f64 * 1e-9
    }

    /// STATUSTEXTs sent since `since` (sim time), with severities.
    pub fn statustexts_since(&self, since: SimTime) -> Vec<(MavSeverity, String)> {
        self.log.iter().filter(|(t, _)| *t > since).filter_map(|(_, o)| statustext(o)).collect()
    }

    pub fn clear_log(&mut self) {
        self.log.clear();
    }

    /// Messages with `id` in the log that the test's ground station receives: its peer
    /// handle is on the first (GCS) link, so not the other links' streams.
    pub fn count(&self, id: u32) -> usize {
        self.log.iter().filter(|(_, o)| o.message.message_id() == id && reaches_gcs(&o.to)).count()
    }
}

/// Whether a message sent to `to` reaches the test's ground station ([`GCS`], on link 0).
pub fn reaches_gcs(to: &Destination<Peer>) -> bool {
    matches!(to, Destination::All | Destination::Link(0) | Destination::Peer(GCS))
}

pub fn acks(out: &[Outbound<Peer>]) -> Vec<CommandAck> {
    out.iter()
        .filter_map(|o| match &o.message {
            OutMessage::Ack(a) => {
                assert_eq!(o.to, Destination::Peer(GCS), "acks go to the sender");
                Some(*a)
            }
            _ => None,
        })
        .collect()
}

pub fn statustext(o: &Outbound<Peer>) -> Option<(MavSeverity, String)> {
    match &o.message {
        OutMessage::Mav(MavMessage::STATUSTEXT(s)) => {
            Some((s.severity, s.text.to_str().unwrap_or("").to_owned()))
        }
        _ => None,
    }
}

pub fn statustexts(out: &[Outbound<Peer>]) -> Vec<String> {
    out.iter().filter_map(statustext).map(|(_, t)| t).collect()
}

pub fn mav(out: &[Outbound<Peer>]) -> Vec<&MavMessage> {
    out.iter()
        .filter_map(|o| match &o.message {
            OutMessage::Mav(m) => Some(m),
            _ => None,
        })
        .collect()
}

/// MAV_RESULT numbers, as [`CommandAck::result`] carries them.
pub mod result {
    use mavlink::dialects::common::MavResult;

    pub const ACCEPTED: u8 = MavResult::MAV_RESULT_ACCEPTED as u8;
    pub const TEMPORARILY_REJECTED: u8 = MavResult::MAV_RESULT_TEMPORARILY_REJECTED as u8;
    pub const DENIED: u8 = MavResult::MAV_RESULT_DENIED as u8;
    pub const UNSUPPORTED: u8 = MavResult::MAV_RESULT_UNSUPPORTED as u8;
}

/// An item in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT at `enu_m` (world ENU [m], placed through
/// the default geodetic origin's inverse projection), `param1` as given.
#[allow(deprecated)] // the _INT frames: what PX4 and QGroundControl still send
pub fn global_item(
    seq: u16,
    command: MavCmd,
    mission_type: MavMissionType,
    param1: f32,
    enu_m: [f64; 3],
) -> MISSION_ITEM_INT_DATA {
    let origin = GeoOrigin::default();
    let (lat, lon, _) = origin.to_geodetic(&Vector3::new(enu_m[0], enu_m[1], 0.0));
    MISSION_ITEM_INT_DATA {
        param1,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: enu_m[2] as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: 0,
        autocontinue: 1,
        mission_type,
    }
}

/// Uploads `items` as a GCS does (MISSION_COUNT, then each item the vehicle requests) and
/// returns the vehicle's final MISSION_ACK.
pub fn upload_items(
    h: &mut Harness,
    mission_type: MavMissionType,
    items: &[MISSION_ITEM_INT_DATA],
) -> MISSION_ACK_DATA {
    let mut out = h.send(msg(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type,
        opaque_id: 0,
    })));
    for _ in 0..=items.len() {
        let mut next = None;
        for m in mav(&out) {
            match m {
                MavMessage::MISSION_ACK(a) => return a.clone(),
                MavMessage::MISSION_REQUEST_INT(r) => next = Some(usize::from(r.seq)),
                _ => {}
            }
        }
        let seq = next.expect("a MISSION_REQUEST_INT or a MISSION_ACK");
        out = h.send(msg(&MavMessage::MISSION_ITEM_INT(items[seq].clone())));
    }
    panic!("no MISSION_ACK after {} items", items.len());
}
