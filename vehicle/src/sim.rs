//! The one deterministic step of a vehicle (docs/architecture.md): [`Sim::tick`] takes the
//! frames that arrived since the last tick, handles them (commands, parameters, missions,
//! setpoints), runs autopilot → tracking controller (TT) → physics for one fixed step, and
//! returns what to send, telemetry included, all in sim time.
//!
//! No sockets and no clocks: the shell owns both. It decodes datagrams with
//! `rendezvous_common::proto::decode_datagram`, wraps each frame in an [`Incoming`] with an
//! opaque peer handle `P` (a `SocketAddr`, or a link and an address), calls [`Sim::tick`]
//! at the physics rate (paced against the wall clock), and sends each [`Outbound`] to every
//! peer ([`Destination::All`]: STATUSTEXT, parameter changes), to every peer of one link
//! ([`Destination::Link`]: that link's telemetry streams) or to the one that asked
//! ([`Destination::Peer`]: COMMAND_ACK, parameter and mission replies, PING), framed with a
//! `proto::Encoder` for [`Sim::address`].
//!
//! ```
//! use rendezvous_common::proto::Encoder;
//! use rendezvous_vehicle::{Destination, Incoming, Sim, SimConfig};
//! use std::net::SocketAddr;
//!
//! let mut sim = Sim::new(SimConfig::new(1)).unwrap();
//! let encoder = Encoder::new(sim.address().system_id, sim.address().component_id);
//! // Per received datagram: `inbox.extend(Incoming::from_datagram(peer, &buf[..n]))`.
//! let inbox: Vec<Incoming<SocketAddr>> = Vec::new();
//! for out in sim.tick(&inbox) {
//!     let bytes = encoder.encode(0 /* the receiving peer's sequence */, &out.message).unwrap();
//!     match out.to {
//!         Destination::All => { /* every peer of every link */ }
//!         Destination::Link(_index) => { /* every peer of that link */ }
//!         Destination::Peer(_addr) => { /* only the one that asked */ }
//!     }
//!     assert_eq!(bytes[0], 0xFD);
//! }
//! assert_eq!(sim.now().as_nanos(), 1_000_000); // one 1 kHz step
//! ```

use std::collections::VecDeque;

use mavlink::dialects::common::{
    MESSAGE_INTERVAL_DATA, MISSION_ITEM_INT_DATA, MavMessage, MavMissionType, MavResult, MavSeverity,
    PARAM_VALUE_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader};
use nalgebra::{UnitQuaternion, Vector3};
use rendezvous_common::proto::build::statustext;
use rendezvous_common::proto::encode::EncodeError;
use rendezvous_common::proto::ftp;
use rendezvous_common::proto::{
    Address, AttitudeTargetSetpoint, Command, CommandAck, Frame, GlobalSetpoint, LocalSetpoint, Outgoing,
    Px4Mode, decode_datagram, decode_do_set_mode,
};
use rendezvous_common::px4::VEHICLE_SYSTEM_IDS;
use rendezvous_common::signing::SigningKey;
use rendezvous_common::time::{SimDuration, SimTime};
use thiserror::Error;

use crate::autopilot::{Autopilot, Demand, Home, LandedState, Notice, Observation, Refusal};
use crate::battery::Battery;
use crate::control::{ConfigError, Controller, ControllerConfig};
use crate::dynamics::{Quadrotor, State};
use crate::geofence::Geofence;
use crate::local_origin::{LocalOrigin, LocalOriginMode};
use crate::mission::{MissionOutput, MissionProtocol};
use crate::model::VehicleModel;
use crate::params::{Param, ParamFileError, ParamOverride, ParamTable, Settings};
use crate::setpoints::{self, AltitudeReferences};
use crate::streams::{LinkMode, PeerLink, StreamInputs};
use crate::telemetry::{self, GeoOrigin, IntervalError, Snapshot, Streams};
use crate::wind::{Wind, WindError, WindModel};
use crate::{set_mode, streams};

/// MAV_COMP_ID_AUTOPILOT1.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;
/// ARM_DISARM param2 that forces the transition (PX4, MAVLink).
pub const FORCE_ARM_MAGIC: f32 = 21196.0;
/// [Hz] The physics rates accepted.
pub const PHYSICS_RATE_RANGE_HZ: (f64, f64) = (50.0, 10_000.0);
/// SET_POSITION_TARGET_LOCAL_NED.
const SET_POSITION_TARGET_LOCAL_NED_ID: u32 = 84;
/// Idle rotor speed as a fraction of the hover speed (armed on the ground).
pub const IDLE_FRACTION_OF_HOVER: f64 = 0.3;
/// A resend (confirmation > 0) within this long of the original is answered, not redone.
pub const RESEND_WINDOW: SimDuration = SimDuration::from_millis(5_000);

/// Command numbers handled here (`MAV_CMD_*`).
pub mod cmd {
    pub const NAV_LOITER_UNLIM: u16 = 17;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const DO_SET_MODE: u16 = 176;
    pub const DO_CHANGE_SPEED: u16 = 178;
    pub const DO_SET_HOME: u16 = 179;
    pub const DO_REPOSITION: u16 = 192;
    pub const DO_SET_MISSION_CURRENT: u16 = 224;
    pub const COMPONENT_ARM_DISARM: u16 = 400;
    pub const GET_MESSAGE_INTERVAL: u16 = 510;
    pub const SET_MESSAGE_INTERVAL: u16 = 511;
    pub const REQUEST_MESSAGE: u16 = 512;
    pub const REQUEST_PROTOCOL_VERSION: u16 = 519;
    pub const REQUEST_AUTOPILOT_CAPABILITIES: u16 = 520;
}

/// How a vehicle is set up. [`SimConfig::new`] gives the defaults.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// MAVLink system id (instance i → i + 1), unless a MAV_SYS_ID override says otherwise.
    pub system_id: u8,
    /// MAVLink component id: 1, the autopilot.
    pub component_id: u8,
    pub model: VehicleModel,
    /// Attitude gains and the parts of the tracking law the parameters do not set.
    pub controller: ControllerConfig,
    /// [m] ENU from the world origin: home, and the ground height under the vehicle.
    pub spawn_position_m: Vector3<f64>,
    /// [rad] ENU heading at spawn.
    pub spawn_yaw_rad: f64,
    /// The geodetic point of the world origin, shared by every vehicle of a run.
    pub origin: GeoOrigin,
    /// Where the local frame of the vehicle's MAVLink positions starts (`--local-origin`).
    pub local_origin: LocalOriginMode,
    /// [Hz] Physics (and tick) rate.
    pub physics_rate_hz: f64,
    /// Parameter values applied at start, in order (see `params::read_overrides_file`).
    pub param_overrides: Vec<ParamOverride>,
    pub wind: WindModel,
    /// Seeds every random source (the wind gusts).
    pub seed: u64,
    /// Whether the links start with a signing key (`--signing-key`): then only a signed
    /// SETUP_SIGNING may change it.
    pub signing: bool,
    /// Each link's mode, in the shell's link order: its streams and their default rates.
    pub links: Vec<LinkMode>,
}

impl SimConfig {
    /// The default model and controller, spawned at the origin facing east, 1 kHz, calm.
    pub fn new(system_id: u8) -> Self {
        SimConfig {
            system_id,
            component_id: AUTOPILOT_COMPONENT_ID,
            model: VehicleModel::default_model(),
            controller: ControllerConfig::default(),
            spawn_position_m: Vector3::zeros(),
            spawn_yaw_rad: 0.0,
            origin: GeoOrigin::default(),
            local_origin: LocalOriginMode::default(),
            physics_rate_hz: 1000.0,
            param_overrides: Vec::new(),
            wind: WindModel::calm(),
            seed: 0,
            signing: false,
            links: LinkMode::PX4_SITL.to_vec(),
        }
    }
}

/// Why a [`SimConfig`] cannot be run.
#[derive(Debug, Error)]
pub enum SimError {
    #[error("physics rate {0} Hz is outside 50..=10000 Hz")]
    PhysicsRate(f64),
    #[error("system id {0} is outside {VEHICLE_SYSTEM_IDS:?} (MAV_SYS_ID)")]
    SystemId(u8),
    #[error("spawn position and yaw must be finite")]
    Spawn,
    #[error(transparent)]
    Params(#[from] ParamFileError),
    #[error("controller: {0}")]
    Controller(#[from] ConfigError),
    #[error(transparent)]
    Wind(#[from] WindError),
}

/// A frame received from peer `from`.
#[derive(Debug, Clone, PartialEq)]
pub struct Incoming<P> {
    pub from: P,
    pub frame: Frame,
}

impl<P> Incoming<P> {
    pub fn new(from: P, frame: Frame) -> Self {
        Incoming { from, frame }
    }

    /// Every CRC-valid frame of a datagram from `from` (what the link does, minus signing).
    pub fn from_datagram(from: P, datagram: &[u8]) -> Vec<Self>
    where
        P: Clone,
    {
        decode_datagram(datagram)
            .frames
            .into_iter()
            .map(|frame| Incoming { from: from.clone(), frame })
            .collect()
    }

    /// `message` framed as MAVLink 2 from (`system_id`, `component_id`) and decoded again,
    /// exactly as the shell would receive it: for tests and tools.
    pub fn from_message(from: P, system_id: u8, component_id: u8, message: &MavMessage) -> Option<Self> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = MavHeader { system_id: u32::from(system_id), component_id, sequence: 0 };
        raw.serialize_message(header, message);
        let mut d = decode_datagram(raw.raw_bytes());
        (!d.frames.is_empty()).then(|| Incoming { from, frame: d.frames.swap_remove(0) })
    }
}

/// Where an [`Outbound`] goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Destination<P> {
    /// Every peer and push target of every link.
    All,
    /// Every peer and push target of one link (by index, in the shell's order): its streams.
    Link(usize),
    /// Only the peer a request came from.
    Peer(P),
}

/// A message to send: the crate's, or a COMMAND_ACK built raw (its command number may be
/// one the crate's enum lacks). Mostly telemetry, so mostly the large variant anyway.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum OutMessage {
    Mav(MavMessage),
    Ack(CommandAck),
}

impl OutMessage {
    pub fn message_id(&self) -> u32 {
        Outgoing::message_id(self)
    }
}

impl Outgoing for OutMessage {
    fn message_id(&self) -> u32 {
        match self {
            OutMessage::Mav(m) => Outgoing::message_id(m),
            OutMessage::Ack(a) => Outgoing::message_id(a),
        }
    }

    fn serialize_v2(
        &self,
        header: MavHeader,
        signed: bool,
        raw: &mut MAVLinkV2MessageRaw,
    ) -> Result<(), EncodeError> {
        match self {
            OutMessage::Mav(m) => m.serialize_v2(header, signed, raw),
            OutMessage::Ack(a) => a.serialize_v2(header, signed, raw),
        }
    }
}

/// One message for the shell to send.
#[derive(Debug, Clone, PartialEq)]
pub struct Outbound<P> {
    pub to: Destination<P>,
    pub message: OutMessage,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct RecentCommand {
    sender: (u8, u8),
    command: u16,
    params_bits: [u32; 7],
    result: MavResult,
    at: SimTime,
}

fn params_bits(c: &Command) -> [u32; 7] {
    match c {
        Command::Long(l) => l.params.map(f32::to_bits),
        Command::Int(i) => [
            i.params[0].to_bits(),
            i.params[1].to_bits(),
            i.params[2].to_bits(),
            i.params[3].to_bits(),
            i.x as u32,
            i.y as u32,
            i.z.to_bits(),
        ],
    }
}

/// Commands that only ask for data: a resend does them again (the reply may be what got
/// lost), where a resend of anything else is only acknowledged.
fn is_read_only(command: u16) -> bool {
    matches!(
        command,
        cmd::GET_MESSAGE_INTERVAL
            | cmd::REQUEST_MESSAGE
            | cmd::REQUEST_PROTOCOL_VERSION
            | cmd::REQUEST_AUTOPILOT_CAPABILITIES
    )
}

/// A whole, non-negative number from a float command parameter.
fn param_id(v: f32) -> Option<u32> {
    (v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f32).then_some(v as u32)
}

/// A new signing state for every link, from a SETUP_SIGNING the vehicle accepted; the shell
/// applies it before sending what the same tick returned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SigningChange {
    /// Sign and check with `key`; no timestamp sent will be below `initial_timestamp_10us`.
    Key { key: SigningKey, initial_timestamp_10us: u64 },
    /// An all-zero key: signing off, everything accepted again.
    Off,
}

/// One simulated vehicle.
#[derive(Debug, Clone)]
pub struct Sim {
    address: Address,
    origin: GeoOrigin,
    /// The local frame MAVLink positions are in.
    local: LocalOrigin,
    step: SimDuration,
    now: SimTime,
    quad: Quadrotor,
    base_controller: ControllerConfig,
    controller: Controller,
    wind: Wind,
    params: ParamTable,
    params_revision: u64,
    settings: Settings,
    autopilot: Autopilot,
    /// One schedule per link ([`SimConfig::links`]).
    streams: Vec<Streams>,
    /// The link of the frame being handled: commands that set rates act on it.
    current_link: usize,
    recent_commands: VecDeque<RecentCommand>,
    /// Mode and armed state of the last step, to reset the controller on a change.
    last_mode: (Px4Mode, bool),
    idle_radps: f64,
    /// STATUSTEXTs from outside the autopilot (parameters, decoding), sent with the next tick.
    extra_notices: Vec<Notice>,
    /// Whether the links sign and check (as far as the sim knows: from the start or from an
    /// accepted SETUP_SIGNING).
    signing: bool,
    signing_change: Option<SigningChange>,
    /// How many PARAM_REQUEST_LISTs may still be answered now.
    param_lists: RequestBudget,
    /// The mission protocol and the mission, fence and rally stores.
    missions: MissionProtocol,
    /// The store generations the autopilot's plans were last built from.
    applied_generations: PlanGenerations,
    /// When MISSION_CURRENT is next due, and the MISSION_ITEM_REACHED to send.
    mission_report: crate::autopilot::mission_exec::MissionReport,
}

/// Generations of the MISSION, FENCE and RALLY stores (each rises on every change).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct PlanGenerations {
    mission: u64,
    fence: u64,
    rally: u64,
}

/// Full parameter lists answered per second of sim time, in all, and how many may come at
/// once. Each answer is every parameter (one PARAM_VALUE, 37 bytes unsigned, per entry of the
/// table, [`ParamTable::count`]) for a 14-byte request, sent to whatever address the request
/// came from: unbounded, a flood of requests with a forged source would make the vehicle an
/// amplifier of some hundredfold toward that address. Ten a second is far beyond what tools
/// connecting at once ask for (one list each, a retry after seconds); signing closes the door
/// altogether.
pub const PARAM_LISTS_PER_S: f64 = 10.0;
pub const PARAM_LIST_BURST: u32 = 10;

/// A token bucket on the sim clock: `capacity` requests at once, refilled at `per_s`.
#[derive(Debug, Clone)]
struct RequestBudget {
    /// Requests that may be answered now (fractional while refilling).
    tokens: f64,
    capacity: f64,
    /// [1/s]
    per_s: f64,
    refilled_at: SimTime,
    refused: u64,
}

impl RequestBudget {
    fn new(capacity: u32, per_s: f64) -> Self {
        let capacity = f64::from(capacity);
        RequestBudget { tokens: capacity, capacity, per_s, refilled_at: SimTime::ZERO, refused: 0 }
    }

    /// Takes one request's worth at `now` if there is one; counts a refusal otherwise.
    fn take(&mut self, now: SimTime) -> bool {
        let elapsed_s = now.saturating_since(self.refilled_at).as_secs_f64();
        self.tokens = (self.tokens + elapsed_s * self.per_s).min(self.capacity);
        self.refilled_at = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            self.refused += 1;
            false
        }
    }
}

impl Sim {
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        let (lo, hi) = PHYSICS_RATE_RANGE_HZ;
        if !(config.physics_rate_hz.is_finite() && (lo..=hi).contains(&config.physics_rate_hz)) {
            return Err(SimError::PhysicsRate(config.physics_rate_hz));
        }
        if !(config.spawn_position_m.iter().all(|v| v.is_finite()) && config.spawn_yaw_rad.is_finite()) {
            return Err(SimError::Spawn);
        }
        let mut params = ParamTable::new();
        if params.set_f64("MAV_SYS_ID", f64::from(config.system_id)).is_err() {
            return Err(SimError::SystemId(config.system_id));
        }
        params.apply_overrides(&config.param_overrides)?;
        let system_id = params.i32(Param::MAV_SYS_ID) as u8;
        let controller_config = params.controller_config(&config.controller);
        let controller = Controller::with_config(&config.model, controller_config)?;
        let wind = Wind::new(config.wind.clone(), config.seed)?;
        let attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), config.spawn_yaw_rad);
        let state = State { attitude, ..State::at_rest(config.spawn_position_m) };
        let idle_radps = IDLE_FRACTION_OF_HOVER * config.model.hover_rotor_speed_radps();
        let mut quad = Quadrotor::with_state(config.model, state);
        quad.set_ground_height_m(config.spawn_position_m.z);
        let home = Home { position_m: config.spawn_position_m, yaw_rad: config.spawn_yaw_rad };
        let step = SimDuration::from_secs_f64(1.0 / config.physics_rate_hz);
        Ok(Sim {
            address: Address::new(system_id, config.component_id),
            origin: config.origin,
            local: LocalOrigin::at_boot(config.local_origin, &config.origin, &config.spawn_position_m),
            step,
            now: SimTime::ZERO,
            autopilot: Autopilot::new(home, true),
            quad,
            base_controller: config.controller,
            controller,
            wind,
            params_revision: params.revision(),
            settings: params.settings(),
            params,
            streams: config.links.iter().map(|mode| mode.schedule()).collect(),
            current_link: 0,
            recent_commands: VecDeque::new(),
            last_mode: (Px4Mode::Posctl, false),
            idle_radps,
            extra_notices: Vec::new(),
            signing: config.signing,
            signing_change: None,
            param_lists: RequestBudget::new(PARAM_LIST_BURST, PARAM_LISTS_PER_S),
            missions: MissionProtocol::new(),
            applied_generations: PlanGenerations::default(),
            mission_report: Default::default(),
        })
    }

    /// Our MAVLink address (system id from MAV_SYS_ID at start).
    pub fn address(&self) -> Address {
        self.address
    }

    /// PARAM_REQUEST_LISTs left unanswered for want of budget ([`PARAM_LISTS_PER_S`]).
    pub fn param_lists_refused(&self) -> u64 {
        self.param_lists.refused
    }

    /// Sim time now: the start of the next tick.
    pub fn now(&self) -> SimTime {
        self.now
    }

    /// The fixed physics step.
    pub fn step(&self) -> SimDuration {
        self.step
    }

    pub fn state(&self) -> &State {
        self.quad.state()
    }

    /// [m] ENU from the world origin.
    pub fn position_enu_m(&self) -> Vector3<f64> {
        self.quad.state().position_m
    }

    pub fn mode(&self) -> Px4Mode {
        self.autopilot.mode()
    }

    pub fn armed(&self) -> bool {
        self.autopilot.armed()
    }

    pub fn landed_state(&self) -> LandedState {
        self.autopilot.landed_state()
    }

    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    pub fn params(&self) -> &ParamTable {
        &self.params
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The stream schedule of link `link` (index in [`SimConfig::links`]).
    pub fn link_streams(&self, link: usize) -> Option<&Streams> {
        self.streams.get(link)
    }

    pub fn origin(&self) -> &GeoOrigin {
        &self.origin
    }

    /// The local (EKF) frame MAVLink positions are in (docs/interop.md item 21).
    pub fn local_origin(&self) -> &LocalOrigin {
        &self.local
    }

    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quad
    }

    pub fn battery(&self) -> &Battery {
        self.quad.battery()
    }

    /// The stored items of `mission_type` (none for MAV_MISSION_TYPE_ALL).
    pub fn mission_items(&self, mission_type: MavMissionType) -> &[MISSION_ITEM_INT_DATA] {
        self.missions.items(mission_type)
    }

    /// Rises by one on every accepted change of the items of `mission_type`.
    pub fn mission_generation(&self, mission_type: MavMissionType) -> u64 {
        self.missions.generation(mission_type)
    }

    /// A signing change accepted since the last call (SETUP_SIGNING), for the shell to apply.
    pub fn take_signing_change(&mut self) -> Option<SigningChange> {
        self.signing_change.take()
    }

    /// Whether the vehicle's links sign and check, as far as the sim knows.
    pub fn signing(&self) -> bool {
        self.signing
    }

    /// Rally points as uploaded (mission type RALLY): AUTO.RTL lands at the closest of them
    /// and home. Items in frames other than the global ones are left out.
    pub fn set_rally_points(&mut self, items: Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>) {
        let home_z_m = self.autopilot.home().position_m.z;
        let points = items
            .iter()
            .filter_map(|i| crate::nav_commands::item_position_enu(i, &self.origin, home_z_m))
            .collect();
        self.autopilot.set_rally_points_enu(points);
    }

    /// A mission as uploaded (mission type MISSION), for AUTO.MISSION; its order is its
    /// sequence. Positions are read against home as it is now.
    pub fn set_mission(&mut self, items: Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>) {
        let home_z_m = self.autopilot.home().position_m.z;
        let plan = crate::autopilot::mission_exec::MissionPlan::from_items(&items, &self.origin, home_z_m);
        self.autopilot.set_mission(plan);
    }

    /// Sets a parameter as a PARAM_SET would (for the shell's command line and for tests).
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), crate::params::ParamError> {
        self.params.set_f64(name, value)?;
        self.refresh_params();
        Ok(())
    }

    /// Replaces the battery charge, in [0, 1] (tests, and scenario setups that start low).
    pub fn set_state_of_charge(&mut self, state_of_charge: f64) {
        let model = self.quad.battery().model().clone();
        *self.quad.battery_mut() = Battery::with_state_of_charge(model, state_of_charge);
    }

    fn observation(&self) -> Observation {
        let s = self.quad.state();
        Observation {
            now: self.now,
            position_m: s.position_m,
            velocity_mps: s.velocity_mps,
            yaw_rad: s.yaw_rad(),
            on_ground: self.quad.on_ground(),
            height_above_ground_m: s.position_m.z - self.quad.ground_height_m(),
            state_finite: s.is_finite(),
            battery_soc: self.quad.battery().state_of_charge(),
        }
    }

    fn refresh_params(&mut self) {
        if self.params.revision() == self.params_revision {
            return;
        }
        self.params_revision = self.params.revision();
        self.settings = self.params.settings();
        let config = self.params.controller_config(&self.base_controller);
        // Every accepted value maps to a valid configuration (a params test checks the
        // extremes); should one not, the old controller keeps flying.
        if let Ok(c) = Controller::with_config(self.quad.model(), config) {
            self.controller = c;
        }
    }

    /// One physics step: handle `inbox`, fly, and return what to send.
    pub fn tick<P: Clone + PeerLink>(&mut self, inbox: &[Incoming<P>]) -> Vec<Outbound<P>> {
        let mut out = Vec::new();
        for incoming in inbox {
            self.handle(incoming, &mut out);
        }
        let polled = self.missions.poll(self.now);
        self.mission_output(polled, Destination::All, &mut out);
        self.apply_new_plans();
        self.refresh_params();

        let obs = self.observation();
        let demand = self.autopilot.update(&obs, &self.settings);
        if (self.autopilot.mode(), self.autopilot.armed()) != self.last_mode {
            // A new mode, or a new flight, starts from the vehicle's own heading.
            self.controller.reset();
            self.last_mode = (self.autopilot.mode(), self.autopilot.armed());
        }
        let dt_s = self.step.as_secs_f64();
        let rotors = match demand {
            Demand::Off => {
                self.controller.pause();
                [0.0; 4]
            }
            Demand::Idle => {
                self.controller.pause();
                [self.idle_radps; 4]
            }
            Demand::Track(sp) => self.controller.update(self.quad.state(), &sp, dt_s),
            Demand::Attitude(sp) => {
                let model = self.quad.model();
                let target = setpoints::attitude_target(
                    &sp,
                    &self.quad.state().attitude,
                    self.params.f64(Param::MPC_THR_HOVER),
                    model.weight_n(),
                    model.max_thrust_n(),
                );
                self.controller.update_attitude(self.quad.state(), &target)
            }
        };
        let wind = self.wind.advance(dt_s);
        let before = self.quad.state().clone();
        self.quad.step(dt_s, rotors, wind);
        if !self.quad.state().is_finite() {
            self.recover(before);
        }
        self.now += self.step;

        let mut notices = std::mem::take(&mut self.extra_notices);
        notices.extend(self.autopilot.drain_notices());
        for Notice { severity, text } in notices {
            out.push(Outbound {
                to: Destination::All,
                message: OutMessage::Mav(statustext(severity, &text)),
            });
        }
        // Mission events (an item reached, the current item changed) go out at once on every
        // link; MISSION_CURRENT's periodic repeats are a stream of each link's own.
        for m in self.mission_report.events(&mut self.autopilot) {
            out.push(Outbound { to: Destination::All, message: OutMessage::Mav(m) });
        }
        let now = self.now;
        let due: Vec<Vec<u32>> = self.streams.iter_mut().map(|link| link.due(now)).collect();
        if due.iter().any(|ids| !ids.is_empty()) {
            let obs = self.observation();
            for (link, ids) in due.into_iter().enumerate() {
                for id in ids {
                    if let Some(m) = self.telemetry_message(id, &obs) {
                        out.push(Outbound { to: Destination::Link(link), message: OutMessage::Mav(m) });
                    }
                }
            }
        }
        out
    }

    /// Replies of the mission protocol to `to`; its notices with the tick's STATUSTEXTs.
    fn mission_output<P: Clone>(
        &mut self,
        output: MissionOutput,
        to: Destination<P>,
        out: &mut Vec<Outbound<P>>,
    ) {
        for m in output.replies {
            out.push(Outbound { to: to.clone(), message: OutMessage::Mav(m) });
        }
        for n in output.notices {
            self.pending_notice(n.severity, &n.text);
        }
    }

    /// A store whose contents changed (an upload or a clear) becomes what the autopilot
    /// flies: MISSION the executor's plan, FENCE the geofence, RALLY AUTO.RTL's points. The
    /// one place where the mission protocol reaches the autopilot, after its poll.
    fn apply_new_plans(&mut self) {
        use MavMissionType::{MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY};
        let now = PlanGenerations {
            mission: self.missions.generation(MAV_MISSION_TYPE_MISSION),
            fence: self.missions.generation(MAV_MISSION_TYPE_FENCE),
            rally: self.missions.generation(MAV_MISSION_TYPE_RALLY),
        };
        let applied = std::mem::replace(&mut self.applied_generations, now);
        if now.fence != applied.fence {
            let items = self.missions.items(MAV_MISSION_TYPE_FENCE);
            self.autopilot.set_geofence(Geofence::from_items(items, &self.origin));
        }
        if now.rally != applied.rally {
            self.set_rally_points(self.missions.items(MAV_MISSION_TYPE_RALLY).to_vec());
        }
        if now.mission != applied.mission {
            // As PX4 on a new plan: a mission running in AUTO.MISSION goes on with the new
            // items from the first one, flown from where the vehicle is.
            self.set_mission(self.missions.items(MAV_MISSION_TYPE_MISSION).to_vec());
        }
    }

    /// The physics produced a non-finite state (it should not): put the vehicle back where
    /// it was, at rest, disarmed, and say so.
    fn recover(&mut self, before: State) {
        let mut s =
            if before.is_finite() { before } else { State::at_rest(self.autopilot.home().position_m) };
        s.velocity_mps = Vector3::zeros();
        s.angular_velocity_radps = Vector3::zeros();
        s.rotor_speeds_radps = [0.0; 4];
        self.quad.set_state(s);
        let obs = self.observation();
        let _ = self.autopilot.disarm(&obs, true);
        self.autopilot.drain_notices();
        self.controller.reset();
        self.pending_notice(MavSeverity::MAV_SEVERITY_EMERGENCY, "Physics diverged: vehicle reset");
    }

    fn pending_notice(&mut self, severity: MavSeverity, text: &str) {
        self.extra_notices.push(Notice { severity, text: text.to_owned() });
    }

    fn snapshot<'a>(&'a self, obs: &Observation) -> Snapshot<'a> {
        let max_thrust = self.quad.model().max_thrust_n();
        Snapshot {
            now: self.now,
            state: self.quad.state(),
            mode: self.autopilot.mode(),
            armed: self.autopilot.armed(),
            landed_state: self.autopilot.landed_state(),
            home: self.autopilot.home(),
            origin: &self.local,
            battery: self.quad.battery(),
            battery_level: self.autopilot.battery_level(),
            prearm_ok: self.autopilot.prearm_ok(obs, &self.settings),
            throttle: if max_thrust > 0.0 {
                (self.quad.thrust_n() / max_thrust).clamp(0.0, 1.0)
            } else {
                0.0
            },
        }
    }

    /// Any message the vehicle sends on its own (a stream, or one asked for by REQUEST_MESSAGE).
    fn telemetry_message(&self, id: u32, obs: &Observation) -> Option<MavMessage> {
        let snap = self.snapshot(obs);
        telemetry::build(id, &snap)
            .or_else(|| {
                let inputs = StreamInputs {
                    system_id: self.address.system_id,
                    acceleration_enu_mps2: self.quad.acceleration_mps2(),
                    ground_height_m: self.quad.ground_height_m(),
                };
                streams::build(id, &snap, &inputs)
            })
            .or_else(|| {
                (id == streams::ids::MISSION_CURRENT)
                    .then(|| crate::autopilot::mission_exec::mission_current(&self.autopilot))
                    .flatten()
            })
    }

    fn handle<P: Clone + PeerLink>(&mut self, incoming: &Incoming<P>, out: &mut Vec<Outbound<P>>) {
        let f = &incoming.frame;
        self.current_link = incoming.from.link_index();
        // Our own frames looped back (or another vehicle misconfigured with our address).
        if f.system_id == self.address.system_id && f.component_id == self.address.component_id {
            return;
        }
        let to_sender = || Destination::Peer(incoming.from.clone());
        if let Some(command) = Command::from_frame(f) {
            if !self.address.accepts_command(&command) {
                return;
            }
            let mut replies = Vec::new();
            let result = self.command(f, &command, &mut replies);
            out.push(Outbound {
                to: to_sender(),
                message: OutMessage::Ack(CommandAck::reply(f, &command, result)),
            });
            out.extend(
                replies.into_iter().map(|m| Outbound { to: to_sender(), message: OutMessage::Mav(m) }),
            );
            return;
        }
        let Some(message) = &f.message else {
            // A setpoint in a frame the crate's enum lacks: say why it is ignored
            // (docs/interop.md item 15). Layout: target_system @50, target_component @51, frame @52.
            if f.message_id == SET_POSITION_TARGET_LOCAL_NED_ID {
                let byte = |i: usize| f.payload.get(i).copied().unwrap_or(0);
                if self.address.accepts(byte(50), byte(51)) {
                    self.autopilot
                        .refuse_setpoint(format!("Setpoint refused: frame {} unsupported", byte(52)));
                }
            }
            // A mission item with a command or frame the dialect lacks still gets its answer.
            if let Some(u) = crate::mission::raw::undecodable_item(f.message_id, &f.payload)
                && self.address.accepts(u.target_system, u.target_component)
            {
                let sender = (f.system_id, f.component_id);
                let output = self.missions.handle_undecodable_item(sender, u.seq, u.result, &u.reason);
                self.mission_output(output, to_sender(), out);
            }
            return;
        };
        if !self.address.accepts_message(message) {
            return;
        }
        let reply = |m: MavMessage| Outbound { to: to_sender(), message: OutMessage::Mav(m) };
        match message {
            // Beyond the budget a request goes unanswered (to the last arm); the requester
            // retries, as it does for a lost one.
            MavMessage::PARAM_REQUEST_LIST(_) if self.param_lists.take(self.now) => {
                out.extend((0..self.params.count()).filter_map(|i| self.param_value(i)).map(reply));
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.params.count())
                } else {
                    r.param_id.to_str().ok().and_then(|n| self.params.index_of(n))
                };
                // Unknown names get no answer, as PX4 does: the requester times out.
                if let Some(m) = index.and_then(|i| self.param_value(i)) {
                    out.push(reply(m));
                }
            }
            MavMessage::PARAM_SET(p) => {
                let name = p.param_id.to_str().unwrap_or("").to_owned();
                match self.params.set_from_wire(&name, p.param_value, p.param_type as u8) {
                    Ok(index) => {
                        self.refresh_params();
                        if index == Param::MAV_SYS_ID.index() {
                            self.pending_notice(
                                MavSeverity::MAV_SEVERITY_INFO,
                                "MAV_SYS_ID applies at the next start",
                            );
                        }
                        if let Some(m) = self.param_value(index) {
                            out.push(Outbound { to: Destination::All, message: OutMessage::Mav(m) });
                        }
                    }
                    Err(e) => {
                        self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
                        // The unchanged value tells the sender the set did not take.
                        if let Some(m) = self.params.index_of(&name).and_then(|i| self.param_value(i)) {
                            out.push(reply(m));
                        }
                    }
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
                let obs = self.observation();
                match LocalSetpoint::from_message(sp).map(|local| self.local.setpoint_to_world(local)) {
                    Ok(local) => {
                        let sender = (f.system_id, f.component_id);
                        let _ =
                            self.autopilot.on_setpoint(&obs, &self.settings, &local, sender, sp.time_boot_ms);
                    }
                    Err(e) => {
                        self.autopilot.refuse_setpoint(format!("Setpoint refused: {e}"));
                    }
                }
            }
            MavMessage::SETUP_SIGNING(setup) => self.setup_signing(f, setup),
            #[allow(deprecated)]
            MavMessage::SET_MODE(m) => {
                // As PX4: a DO_SET_MODE from the message's fields, acknowledged as one.
                let (p1, p2, p3) = set_mode::as_do_set_mode(m);
                let command = Command::Long(rendezvous_common::proto::CommandLong {
                    target_system: m.target_system,
                    target_component: 0,
                    command: cmd::DO_SET_MODE,
                    confirmation: 0,
                    params: [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
                });
                let result = self.execute(&command, &mut Vec::new());
                out.push(Outbound {
                    to: to_sender(),
                    message: OutMessage::Ack(CommandAck::reply(f, &command, result)),
                });
            }
            // Answered by the MISSION_CURRENT the change sends; a refusal by STATUSTEXT.
            // Superseded upstream by DO_SET_MISSION_CURRENT, still what QGroundControl sends.
            #[allow(deprecated)]
            MavMessage::MISSION_SET_CURRENT(m) => {
                let _ = self.autopilot.set_mission_current(m.seq);
            }
            // As PX4: addressed by system id only, no COMMAND_ACK; the new origin is announced.
            // (Deprecated upstream for MAV_CMD_DO_SET_GLOBAL_ORIGIN, which PX4 1.15 lacks.)
            #[allow(deprecated)]
            MavMessage::SET_GPS_GLOBAL_ORIGIN(set) if set.target_system == self.address.system_id => {
                let geodetic = GeoOrigin::from_wire(set.latitude, set.longitude, set.altitude);
                match self.local.set(geodetic) {
                    Ok(()) => out.push(Outbound {
                        to: Destination::All,
                        message: OutMessage::Mav(self.local.message(self.now)),
                    }),
                    Err(e) => self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string()),
                }
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(sp) => {
                let obs = self.observation();
                match GlobalSetpoint::from_message(sp) {
                    Ok(global) => {
                        let heights = AltitudeReferences {
                            home_amsl_m: self.origin.altitude_m + self.autopilot.home().position_m.z,
                            terrain_amsl_m: self.origin.altitude_m + self.quad.ground_height_m(),
                        };
                        let enu = setpoints::enu_from_global(&global, &self.origin, &heights);
                        let sender = (f.system_id, f.component_id);
                        let _ = self.autopilot.on_enu_setpoint(
                            &obs,
                            &self.settings,
                            enu,
                            sender,
                            sp.time_boot_ms,
                        );
                    }
                    Err(e) => {
                        self.autopilot.refuse_setpoint(format!("Setpoint refused: {e}"));
                    }
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(sp) => match AttitudeTargetSetpoint::from_message(sp) {
                Ok(target) => {
                    let obs = self.observation();
                    let attitude = setpoints::attitude_from_target(&target);
                    self.autopilot.on_attitude_setpoint(
                        &obs,
                        attitude,
                        (f.system_id, f.component_id),
                        sp.time_boot_ms,
                    );
                }
                Err(e) => {
                    self.autopilot.refuse_setpoint(format!("Setpoint refused: {e}"));
                }
            },
            // TIMESYNC, as PX4 answers it: a request (tc1 = 0) gets our clock [ns] in tc1 and
            // its ts1 back, addressed to the sender. A reply (tc1 ≠ 0) is never answered: two
            // stations answering each other's replies would echo forever.
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                // tc1 = 0 would read as a request: the step at time 0 answers 1 ns instead.
                let now_ns = i64::try_from(self.now.as_nanos()).unwrap_or(i64::MAX).max(1);
                out.push(reply(MavMessage::TIMESYNC(mavlink::dialects::common::TIMESYNC_DATA {
                    tc1: now_ns,
                    ts1: t.ts1,
                    target_system: f.system_id,
                    target_component: f.component_id,
                })));
            }
            // PING is deprecated upstream in favour of TIMESYNC, yet tools still send it.
            #[allow(deprecated)]
            MavMessage::PING(p) if p.target_system == 0 && p.target_component == 0 => {
                out.push(reply(MavMessage::PING(mavlink::dialects::common::PING_DATA {
                    time_usec: p.time_usec,
                    seq: p.seq,
                    target_system: f.system_id,
                    target_component: f.component_id,
                })));
            }
            // The mission protocol (docs/interop.md items 18 and 23).
            #[allow(deprecated)]
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_ACK(_) => {
                let output = self.missions.handle(self.now, (f.system_id, f.component_id), message);
                self.mission_output(output, to_sender(), out);
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(request) => {
                // No files (docs/interop.md item 19): a NAK at once, so MAVFTP clients fall back
                // to the parameter protocol instead of timing out.
                let nak = ftp::answer_without_files(&ftp::FtpPacket::parse(&request.payload));
                out.extend(nak.map(|nak| {
                    reply(MavMessage::FILE_TRANSFER_PROTOCOL(
                        mavlink::dialects::common::FILE_TRANSFER_PROTOCOL_DATA {
                            target_network: 0,
                            target_system: f.system_id,
                            target_component: f.component_id,
                            payload: nak.to_payload(),
                        },
                    ))
                }));
            }
            // HEARTBEAT and the rest: nothing to do.
            _ => {}
        }
    }

    /// SETUP_SIGNING (docs/interop.md item 20), addressed to this system by id (a broadcast
    /// could re-key every vehicle at once). While signing is on only a signed one counts: the
    /// link has already refused unsigned and wrongly signed frames, this is the second line.
    /// With signing off anyone may set a key, as PX4 and ArduPilot allow on their secure (USB)
    /// link; a simulated vehicle has only network links. An all-zero key turns signing off
    /// (PX4 and ArduPilot also ask for a zero initial_timestamp; we do not, since an all-zero
    /// key is no secret).
    fn setup_signing(&mut self, f: &Frame, setup: &mavlink::dialects::common::SETUP_SIGNING_DATA) {
        if setup.target_system != self.address.system_id {
            return;
        }
        if self.signing && !f.is_signed() {
            self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: not signed");
            return;
        }
        let key = SigningKey::from_bytes(setup.secret_key);
        let (change, text) = if key.is_all_zero() {
            (SigningChange::Off, "Signing off")
        } else {
            (SigningChange::Key { key, initial_timestamp_10us: setup.initial_timestamp }, "Signing key set")
        };
        self.signing = matches!(change, SigningChange::Key { .. });
        self.signing_change = Some(change);
        self.pending_notice(MavSeverity::MAV_SEVERITY_NOTICE, text);
    }

    /// PARAM_VALUE for parameter `index`.
    pub fn param_value(&self, index: usize) -> Option<MavMessage> {
        let spec = self.params.spec(index)?;
        let value = self.params.get(index)?;
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value.to_wire(),
            param_count: self.params.count() as u16,
            param_index: index as u16,
            param_id: spec.name.into(),
            param_type: spec.ty.mav_type(),
        }))
    }

    /// Runs a command once, or answers a resend of one already run (docs/interop.md item 8).
    fn command(&mut self, f: &Frame, c: &Command, replies: &mut Vec<MavMessage>) -> MavResult {
        let sender = (f.system_id, f.component_id);
        let bits = params_bits(c);
        let now = self.now;
        self.recent_commands.retain(|r| now.saturating_since(r.at) <= RESEND_WINDOW);
        if c.confirmation() > 0
            && !is_read_only(c.command())
            && let Some(r) = self
                .recent_commands
                .iter()
                .rev()
                .find(|r| r.sender == sender && r.command == c.command() && r.params_bits == bits)
        {
            return r.result;
        }
        let result = self.execute(c, replies);
        if self.recent_commands.len() >= 16 {
            self.recent_commands.pop_front();
        }
        self.recent_commands.push_back(RecentCommand {
            sender,
            command: c.command(),
            params_bits: bits,
            result,
            at: now,
        });
        result
    }

    fn execute(&mut self, c: &Command, replies: &mut Vec<MavMessage>) -> MavResult {
        use MavResult::*;
        let [p1, p2, p3, _p4] = c.params_1_to_4();
        let obs = self.observation();
        let s = self.settings;
        let done = |r: Result<(), Refusal>| match r {
            Ok(()) => MAV_RESULT_ACCEPTED,
            Err(refusal) => refusal.result,
        };
        match c.command() {
            cmd::COMPONENT_ARM_DISARM => {
                let force = p2 == FORCE_ARM_MAGIC;
                if p1 == 1.0 {
                    done(self.autopilot.arm(&obs, &s, force))
                } else if p1 == 0.0 {
                    done(self.autopilot.disarm(&obs, force))
                } else {
                    MAV_RESULT_DENIED
                }
            }
            cmd::DO_SET_MODE => match decode_do_set_mode(p1, p2, p3) {
                Ok(req) => done(self.autopilot.set_mode(&obs, &s, req.mode)),
                Err(e) => {
                    self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
                    MAV_RESULT_DENIED
                }
            },
            cmd::NAV_TAKEOFF => {
                let home_amsl_m = self.origin.altitude_m + self.autopilot.home().position_m.z;
                // param7 / z: AMSL, except in the relative-altitude frames of COMMAND_INT.
                let altitude_m = match c {
                    Command::Long(l) => {
                        Some(l.params[6]).filter(|v| v.is_finite()).map(|a| f64::from(a) - home_amsl_m)
                    }
                    Command::Int(i) => Some(i.z).filter(|v| v.is_finite()).map(|z| match i.frame {
                        3 | 6 => f64::from(z),
                        _ => f64::from(z) - home_amsl_m,
                    }),
                };
                done(self.autopilot.takeoff(&obs, &s, altitude_m))
            }
            cmd::NAV_LAND => done(self.autopilot.land(&obs, &s)),
            cmd::NAV_LOITER_UNLIM => done(self.autopilot.set_mode(&obs, &s, Px4Mode::AutoLoiter)),
            cmd::NAV_RETURN_TO_LAUNCH => done(self.autopilot.set_mode(&obs, &s, Px4Mode::AutoRtl)),
            cmd::DO_REPOSITION => {
                let home_z_m = self.autopilot.home().position_m.z;
                match crate::nav_commands::reposition(c, &self.origin, home_z_m) {
                    Ok(r) => done(self.autopilot.reposition(&obs, &s, &r)),
                    Err(e) => {
                        self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
                        e.result()
                    }
                }
            }
            cmd::DO_SET_MISSION_CURRENT => match param_id(p1).and_then(|seq| u16::try_from(seq).ok()) {
                Some(seq) => done(self.autopilot.set_mission_current(seq)),
                None => MAV_RESULT_DENIED,
            },
            cmd::DO_CHANGE_SPEED => match crate::nav_commands::change_speed(c) {
                Ok((kind, speed_mps)) => {
                    self.autopilot.change_speed(kind, speed_mps);
                    MAV_RESULT_ACCEPTED
                }
                Err(e) => {
                    self.pending_notice(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
                    e.result()
                }
            },
            cmd::DO_SET_HOME => self.set_home(c, &obs),
            cmd::SET_MESSAGE_INTERVAL => {
                let Some(id) = param_id(p1) else { return MAV_RESULT_DENIED };
                let Some(link) = self.streams.get_mut(self.current_link) else { return MAV_RESULT_DENIED };
                match link.set_interval(id, p2, self.now) {
                    Ok(()) => MAV_RESULT_ACCEPTED,
                    Err(IntervalError::UnknownMessage) => MAV_RESULT_UNSUPPORTED,
                    Err(IntervalError::BadInterval) => MAV_RESULT_DENIED,
                }
            }
            cmd::GET_MESSAGE_INTERVAL => {
                let Some(id) = param_id(p1).filter(|&id| id <= u32::from(u16::MAX)) else {
                    return MAV_RESULT_DENIED;
                };
                replies.push(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us: self
                        .streams
                        .get(self.current_link)
                        .and_then(|link| link.interval_us(id))
                        .unwrap_or(0),
                    message_id: id as u16,
                }));
                MAV_RESULT_ACCEPTED
            }
            cmd::REQUEST_MESSAGE => {
                let Some(id) = param_id(p1) else { return MAV_RESULT_DENIED };
                match self.telemetry_message(id, &obs) {
                    Some(m) => {
                        replies.push(m);
                        MAV_RESULT_ACCEPTED
                    }
                    // ACCEPTED without the message would stall QGC (docs/interop.md item 9).
                    None => MAV_RESULT_UNSUPPORTED,
                }
            }
            cmd::REQUEST_AUTOPILOT_CAPABILITIES => {
                replies.push(telemetry::autopilot_version(self.address.system_id));
                MAV_RESULT_ACCEPTED
            }
            cmd::REQUEST_PROTOCOL_VERSION => {
                replies.push(streams::protocol_version());
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// MAV_CMD_DO_SET_HOME: param1 = 1 uses the current position, otherwise latitude,
    /// longitude [deg] and altitude [m AMSL] in params 5 to 7.
    fn set_home(&mut self, c: &Command, obs: &Observation) -> MavResult {
        let [p1, ..] = c.params_1_to_4();
        let home = if p1 == 1.0 {
            Home { position_m: obs.position_m, yaw_rad: obs.yaw_rad }
        } else {
            let (lat, lon, alt) = match c {
                Command::Long(l) => (f64::from(l.params[4]), f64::from(l.params[5]), f64::from(l.params[6])),
                Command::Int(i) => (f64::from(i.x) * 1e-7, f64::from(i.y) * 1e-7, f64::from(i.z)),
            };
            if !(lat.is_finite()
                && lon.is_finite()
                && alt.is_finite()
                && lat.abs() <= 90.0
                && lon.abs() <= 180.0)
            {
                return MavResult::MAV_RESULT_DENIED;
            }
            Home {
                position_m: self.local.world_enu_of(lat, lon, alt),
                yaw_rad: self.autopilot.home().yaw_rad,
            }
        };
        self.autopilot.set_home(home);
        MavResult::MAV_RESULT_ACCEPTED
    }
}

#[cfg(test)]
mod request_budget_tests {
    use super::*;

    #[test]
    fn a_burst_then_the_rate_and_never_more_than_the_burst_saved_up() {
        let at = |ms: u64| SimTime::ZERO + SimDuration::from_millis(ms);
        let mut budget = RequestBudget::new(3, 10.0);
        let granted = |budget: &mut RequestBudget, now, n| (0..n).filter(|_| budget.take(now)).count();
        assert_eq!(granted(&mut budget, at(0), 5), 3, "the burst");
        assert_eq!(budget.refused, 2);
        // 10 a second: one every 100 ms.
        assert_eq!(granted(&mut budget, at(99), 1), 0);
        assert_eq!(granted(&mut budget, at(100), 2), 1);
        assert_eq!(granted(&mut budget, at(350), 5), 2, "two and a half earned, two whole");
        assert_eq!(granted(&mut budget, at(400), 1), 1, "the half kept, another half earned");
        // A long silence saves up the burst, no more.
        assert_eq!(granted(&mut budget, at(60_000), 10), 3);
        assert_eq!(budget.refused, 2 + 1 + 1 + 3 + 7);
    }
}

#[cfg(test)]
mod setup_signing_tests {
    use super::*;
    use mavlink::dialects::common::SETUP_SIGNING_DATA;
    use rendezvous_common::signing::SigningState;

    fn setup(target_system: u8, key: [u8; 32]) -> MavMessage {
        MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            initial_timestamp: 77,
            target_system,
            target_component: 1,
            secret_key: key,
        })
    }

    fn unsigned(message: &MavMessage) -> Incoming<u8> {
        Incoming::from_message(0, 255, 190, message).unwrap()
    }

    fn signed(message: &MavMessage, key: [u8; 32]) -> Incoming<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(
            MavHeader { system_id: 255, component_id: 190, sequence: 0 },
            message,
        );
        SigningState::new(SigningKey::from_bytes(key), 0).sign(&mut raw, 0, 1);
        Incoming::new(0, decode_datagram(raw.raw_bytes()).frames.remove(0))
    }

    fn texts(out: &[Outbound<u8>]) -> Vec<String> {
        out.iter()
            .filter_map(|o| match &o.message {
                OutMessage::Mav(MavMessage::STATUSTEXT(t)) => Some(t.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn without_signing_setup_signing_sets_a_key_addressed_to_us_only() {
        let mut sim = Sim::new(SimConfig::new(1)).unwrap();
        sim.tick(&[unsigned(&setup(0, [5; 32])), unsigned(&setup(2, [5; 32]))]);
        assert_eq!(sim.take_signing_change(), None, "broadcast and other systems' are ignored");
        let out = sim.tick(&[unsigned(&setup(1, [5; 32]))]);
        let want = SigningChange::Key { key: SigningKey::from_bytes([5; 32]), initial_timestamp_10us: 77 };
        assert_eq!(sim.take_signing_change(), Some(want));
        assert_eq!(sim.take_signing_change(), None, "taken once");
        assert!(sim.signing());
        assert_eq!(texts(&out), ["Signing key set"]);
    }

    #[test]
    fn with_signing_only_a_signed_one_counts_and_zeros_turn_it_off() {
        let mut config = SimConfig::new(1);
        config.signing = true;
        let mut sim = Sim::new(config).unwrap();
        let out = sim.tick(&[unsigned(&setup(1, [6; 32]))]);
        assert_eq!(sim.take_signing_change(), None);
        assert_eq!(texts(&out), ["SETUP_SIGNING refused: not signed"]);
        let out = sim.tick(&[signed(&setup(1, [0; 32]), [9; 32])]);
        assert_eq!(sim.take_signing_change(), Some(SigningChange::Off));
        assert!(!sim.signing());
        assert_eq!(texts(&out), ["Signing off"]);
        assert!(!format!("{sim:?}").contains("[6, 6"), "no key in Debug");
    }
}

#[cfg(test)]
mod timesync_tests {
    use super::*;
    use mavlink::dialects::common::TIMESYNC_DATA;

    fn timesync(tc1: i64, ts1: i64, target_system: u8) -> Incoming<u8> {
        let message = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1, target_system, target_component: 0 });
        Incoming::from_message(7, 255, 190, &message).unwrap()
    }

    fn timesyncs(out: &[Outbound<u8>]) -> Vec<(Destination<u8>, TIMESYNC_DATA)> {
        out.iter()
            .filter_map(|o| match &o.message {
                OutMessage::Mav(MavMessage::TIMESYNC(t)) => Some((o.to.clone(), t.clone())),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_request_is_answered_with_the_vehicle_clock_to_its_sender() {
        let mut sim = Sim::new(SimConfig::new(1)).unwrap();
        for _ in 0..5 {
            sim.tick::<u8>(&[]);
        }
        // Handled at the start of the step: stamped with the time before it.
        let answered_at_ns = sim.now().as_nanos() as i64;
        assert!(answered_at_ns > 0);
        let ts1 = 1_234_567_890_123;
        let replies = timesyncs(&sim.tick(&[timesync(0, ts1, 0)]));
        let want = TIMESYNC_DATA { tc1: answered_at_ns, ts1, target_system: 255, target_component: 190 };
        assert_eq!(replies, [(Destination::Peer(7), want)]);
        // Addressed to this system by id: answered too.
        assert_eq!(timesyncs(&sim.tick(&[timesync(0, ts1, 1)])).len(), 1);
    }

    #[test]
    fn at_time_zero_the_answer_is_not_a_request() {
        let mut sim = Sim::new(SimConfig::new(1)).unwrap();
        let replies = timesyncs(&sim.tick(&[timesync(0, 42, 0)]));
        assert_eq!(replies.len(), 1);
        assert_eq!((replies[0].1.tc1, replies[0].1.ts1), (1, 42));
    }

    #[test]
    fn replies_and_other_systems_requests_are_not_answered() {
        let mut sim = Sim::new(SimConfig::new(1)).unwrap();
        sim.tick::<u8>(&[]);
        let out = sim.tick(&[timesync(5_000_000, 42, 0), timesync(-1, 42, 0), timesync(0, 42, 2)]);
        assert!(timesyncs(&out).is_empty(), "{out:?}");
    }
}
