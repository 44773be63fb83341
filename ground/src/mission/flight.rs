//! The mission executor: what the ground says to every vehicle, and when, from connection
//! to landing. Pure: events and the mission clock in, actions out; the shell (`fly`) owns
//! the sockets, the processes and the clock.
//!
//! The team moves through the phases together: connect (a HEARTBEAT and a position from
//! every vehicle), learn each vehicle's limits ([`crate::mission::params`]), plan (the shell
//! plans from where the vehicles really are, within those limits), arm, stream a
//! hold setpoint at each start, switch to OFFBOARD, count down to a common start, fly the
//! plans on the mission clock, hold at the targets, land. A vehicle that refuses a command,
//! falls silent or dies fails the mission: the others hold where they are, then land. With
//! [`OnVehicleLoss::Continue`] a vehicle that falls silent or dies in flight is left behind
//! instead, and the others fly on (re-coordinated without it).
//!
//! A [`Hold`] stops one vehicle in flight where its plan has it, for a while: it is written
//! into the vehicle's plan ([`Trajectory::held`]), and with re-coordination on the team
//! re-coordinates at its start (the held vehicle's ETA is its hold's end plus the rest of
//! its plan, and it keeps its plan while held) and at its end (the held vehicle replans from
//! its measured state).

use crate::mission::params::{ParamExchange, ParamRequest, ParamStep, ParamTimings};
use crate::planning::coordination::{CoordinationFunction, CoordinationReport};
use crate::planning::plan::PlanRequest;
use crate::planning::plan::{FlatState, Trajectory};
use crate::planning::progress::{ProgressEstimate, ProgressEstimator, ProgressSettings};
use crate::planning::recoordination::{
    InFlightReport, MIN_PIECE_S, MIN_TIME_LEFT_S, MeasuredStart, RecoordinationPolicy, RestTiming,
    held_eta_floor_s, is_far_off_plan, recoordinate, replan_rest_timed, should_recoordinate,
};
use mavlink::dialects::common::{MavCmd, MavResult};
use nalgebra::Vector3;
use rendezvous_common::proto::Px4Mode;

/// PX4's custom mode for OFFBOARD.
pub const OFFBOARD_CUSTOM_MODE: u32 = Px4Mode::Offboard.custom_mode();
/// The MAV_CMD numbers the executor sends.
pub const CMD_ARM_DISARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
pub const CMD_SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
pub use crate::mission::landing::CMD_LAND;
const ACCEPTED: u8 = MavResult::MAV_RESULT_ACCEPTED as u8;
/// An unanswered request for a vehicle's GPS_GLOBAL_ORIGIN is sent again after this long. [s]
pub const ORIGIN_RESEND_S: f64 = 0.5;
/// A re-coordination's plans take over this long (mission time) after the decision, beyond
/// the setpoints' lead: time for the CU and the TPs to run off the event loop, so that no
/// setpoint already sent came from the plan being replaced. [s]
pub const RECOORDINATION_AHEAD_S: f64 = 0.1;

/// Timings of the executor, in mission-clock seconds (sim seconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionConfig {
    /// [Hz]
    pub setpoint_rate_hz: f64,
    /// Every vehicle must have sent a HEARTBEAT and a position by then. [s]
    pub connect_timeout_s: f64,
    /// A command unanswered this long is sent again. [s]
    pub command_timeout_s: f64,
    /// Sends of one command before the vehicle counts as failed; an ACK to any of them
    /// counts.
    pub command_attempts: u32,
    /// A vehicle that sent no frame at all for this long is lost. [s]
    pub silence_timeout_s: f64,
    /// The most the setpoints may lead the mission clock (see
    /// [`Mission::set_setpoint_lead_s`]). [s]
    pub max_setpoint_lead_s: f64,
    /// Hold setpoints streamed before asking for OFFBOARD (PX4 wants a stream first). [s]
    pub prestream_s: f64,
    /// From OFFBOARD everywhere to the common start. [s]
    pub start_lead_s: f64,
    /// Holding at the targets after the last plan ends. [s]
    pub hold_after_s: f64,
    /// After a failure, the others hold this long before landing. [s]
    pub abort_hold_s: f64,
    /// Land at the end (or only hold and stop).
    pub land: bool,
    /// Landing (to disarmed) may take this long. [s]
    pub land_timeout_s: f64,
    /// When and how to re-coordinate in flight; `None` never.
    pub recoordination: Option<InFlightCoordination>,
    /// A vehicle has arrived once within this distance of its target (the CMs' ETAs). [m]
    pub arrival_radius_m: f64,
    /// Reading each vehicle's limits (and setting parameters first) before planning.
    pub params: ParamTimings,
    /// What the others do when a vehicle is lost in flight.
    pub on_vehicle_loss: OnVehicleLoss,
}

/// What the others do when a vehicle is lost in flight: its process ended, or it sent
/// nothing for [`MissionConfig::silence_timeout_s`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnVehicleLoss {
    /// Hold where they are, then land: the mission fails.
    #[default]
    Abort,
    /// Fly on without it (left to its own failsafe, told to land if it is heard again);
    /// with re-coordination on, the CU sets θ* from the others and they replan to it.
    Continue,
}

/// A hold of one vehicle in flight: from mission time `at_s` the ground holds it where its
/// plan has it then, for `hold_s`, and then it goes on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// [s]
    pub at_s: f64,
    /// [s]
    pub hold_s: f64,
}

impl Hold {
    /// When the vehicle goes on. [s]
    pub fn end_s(&self) -> f64 {
        self.at_s + self.hold_s
    }
}

/// A hold as flown.
#[derive(Debug, Clone, PartialEq)]
pub struct HoldRecord {
    pub vehicle: usize,
    /// Mission time it started and ended. [s]
    pub at_s: f64,
    pub end_s: f64,
    /// Where the vehicle was held (its plan's point at `at_s`). [m]
    pub position_m: Vector3<f64>,
}

/// A vehicle lost in flight while the others flew on.
#[derive(Debug, Clone, PartialEq)]
pub struct LossRecord {
    pub vehicle: usize,
    /// Mission time it was found lost. [s]
    pub at_s: f64,
    pub reason: String,
}

/// Coordination kept closed in flight: the CU's function and when it acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InFlightCoordination {
    pub function: CoordinationFunction,
    pub policy: RecoordinationPolicy,
}

impl Default for MissionConfig {
    fn default() -> Self {
        MissionConfig {
            setpoint_rate_hz: 50.0,
            connect_timeout_s: 15.0,
            // MAVSDK's command timeout. Through 20 % loss each way a try fails 36 % of the
            // time; ten fail together 0.36¹⁰ ≈ 4e-5 of the time.
            command_timeout_s: 0.5,
            command_attempts: 10,
            silence_timeout_s: 3.0,
            max_setpoint_lead_s: 0.5,
            prestream_s: 0.6,
            start_lead_s: 1.0,
            hold_after_s: 2.0,
            abort_hold_s: 1.0,
            land: true,
            land_timeout_s: 30.0,
            recoordination: None,
            on_vehicle_loss: OnVehicleLoss::Abort,
            arrival_radius_m: 0.05,
            params: ParamTimings::default(),
        }
    }
}

/// What happened, as the shell saw it.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Heartbeat {
        vehicle: usize,
        custom_mode: u32,
        armed: bool,
    },
    Ack {
        vehicle: usize,
        command: u16,
        result: u8,
    },
    /// ENU. [m], [m/s]
    Position {
        vehicle: usize,
        position_m: Vector3<f64>,
        velocity_mps: Vector3<f64>,
        /// When the vehicle measured it, on the ground clock (its own stamp through the
        /// clock offset). [s]
        measured_at_s: f64,
    },
    /// A frame from the vehicle, of any kind: it is alive.
    Heard {
        vehicle: usize,
    },
    /// The vehicle's process ended.
    Exited {
        vehicle: usize,
        status: String,
    },
    /// The user asked to stop (Ctrl-C).
    Interrupt,
    /// The ground is overloaded ([`crate::mission::overload`]) and is not to fly on: `reason`
    /// names the measure.
    Overload {
        reason: String,
    },
    /// PARAM_VALUE: a parameter's value, decoded by its type (`integer`: INT32).
    Param {
        vehicle: usize,
        name: String,
        value: f64,
        integer: bool,
    },
    /// The vehicle's local frame is known (its GPS_GLOBAL_ORIGIN heard and placed in the
    /// world): from now on its positions arrive in the world frame.
    LocalFrameKnown {
        vehicle: usize,
    },
}

/// A setpoint to stream: position, velocity, acceleration and yaw in ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointEnu {
    /// [m]
    pub position_m: Vector3<f64>,
    /// [m/s]
    pub velocity_mps: Vector3<f64>,
    /// [m/s²]
    pub acceleration_mps2: Vector3<f64>,
    /// [rad]
    pub yaw_rad: f64,
}

impl SetpointEnu {
    pub fn hold(position_m: Vector3<f64>, yaw_rad: f64) -> Self {
        SetpointEnu {
            position_m,
            velocity_mps: Vector3::zeros(),
            acceleration_mps2: Vector3::zeros(),
            yaw_rad,
        }
    }

    fn from_plan(state: &FlatState) -> Self {
        SetpointEnu {
            position_m: state.position_m,
            velocity_mps: state.velocity_mps,
            acceleration_mps2: state.acceleration_mps2,
            yaw_rad: state.yaw_rad,
        }
    }
}

/// What the shell must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// `confirmation` counts resends (0 first), so the vehicle acts once.
    Command {
        vehicle: usize,
        command: u16,
        params: [f32; 7],
        confirmation: u8,
    },
    Setpoint {
        vehicle: usize,
        setpoint: SetpointEnu,
    },
    /// Every vehicle has a HEARTBEAT and a position: plan from these and call
    /// [`Mission::start`].
    PlanFrom {
        positions_m: Vec<Vector3<f64>>,
    },
    /// The CMs' ETAs spread: the CU and every TP should re-coordinate the team (off the
    /// event loop, [`crate::planning::recoordination`]) and hand the result to
    /// [`Mission::apply_recoordination`].
    Recoordinate(RecoordinationRequest),
    /// A line for the user.
    Say(String),
    /// PARAM_REQUEST_READ of one parameter by name.
    ParamRead {
        vehicle: usize,
        name: String,
    },
    /// PARAM_SET, as an INT32 (bytewise) or a REAL32.
    ParamSet {
        vehicle: usize,
        name: String,
        value: f64,
        integer: bool,
    },
    /// REQUEST_MESSAGE of GPS_GLOBAL_ORIGIN: where the vehicle's local frame starts.
    RequestOrigin {
        vehicle: usize,
    },
    /// SET_MESSAGE_INTERVAL −1 for the streams the ground never reads
    /// ([`crate::link::UNREAD_STREAMS`]), once per vehicle when first heard: rates are per
    /// link, so only the ground's own link goes quiet.
    QuietUnreadStreams {
        vehicle: usize,
    },
}

/// What the CU and the TPs need to re-coordinate in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoordinationRequest {
    /// Mission time the decision was taken at. [s]
    pub now_s: f64,
    /// Where the new plans take over from the old: ahead of every setpoint already sent. [s]
    pub switch_s: f64,
    /// θ* the plans fly to now. [s]
    pub theta_star_s: f64,
    /// The vehicles still flying, with what their CMs report now, in vehicle order.
    pub vehicles: Vec<RecoordinatingVehicle>,
    /// The spread of the ETAs. [s]
    pub spread_s: f64,
    /// Why: the spread, a hold, a vehicle lost.
    pub reason: String,
    /// How each replanned rest takes up the new arrival: a hold's delay of seconds keeps
    /// the final approaches as planned.
    pub timing: RestTiming,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RecoordinatingVehicle {
    pub vehicle: usize,
    pub report: InFlightReport,
    /// The plan it flies now, on the mission clock.
    pub plan: Trajectory,
    /// Where it will be at the switch, when it is too far off its plan to start from the
    /// plan's state there.
    pub measured: Option<MeasuredStart>,
    /// Held through the switch: its ETA bounds θ*, but its plan stays as it is.
    pub keep_plan: bool,
    /// How much later than its plan it enters the arrival radius (its CM's lag when behind,
    /// plus its offset delay). [s]
    pub lateness_s: f64,
}

/// The CU and every TP on a [`RecoordinationRequest`]: the new θ* from the ETAs, then each
/// vehicle's rest replanned so that the vehicle arrives then (`plan_requests[vehicle]`, its
/// problem as the team planned it). Pure; what [`Mission::apply_recoordination`] takes.
///
/// A vehicle's ETA is its plan's end plus its lateness (its lag when behind, and its offset
/// delay: how much later a vehicle pushed off its plan enters the arrival radius), so its plan
/// must end its lateness before θ* (plus its arrival offset) for the vehicle to arrive at θ*: a
/// vehicle that keeps a steady lateness (slowed or pushed by wind, a slow controller) then
/// keeps its plan, and the others wait for it, once. Planning every plan to end at θ* would
/// give the late one its lateness again, and the next re-coordination would add it once
/// more, and so on. A vehicle replanned from its measured state has no lateness on its new
/// plan.
pub fn recoordinate_team(
    function: CoordinationFunction,
    request: &RecoordinationRequest,
    plan_requests: &[PlanRequest],
) -> Result<(f64, Vec<(usize, Trajectory)>), String> {
    let reports: Vec<InFlightReport> = request.vehicles.iter().map(|v| v.report).collect();
    let decision = recoordinate(function, &reports, request.theta_star_s, request.now_s)
        .map_err(|err| err.to_string())?
        .ok_or("the coordination function does not coordinate")?;
    let mut plans = Vec::with_capacity(request.vehicles.len());
    for (v, (_, arrival_s)) in request.vehicles.iter().zip(&decision.arrivals_s) {
        if v.keep_plan {
            continue;
        }
        let plan_request = plan_requests.get(v.vehicle).ok_or("no plan request for a vehicle")?;
        let lateness_s = if v.measured.is_some() { 0.0 } else { v.lateness_s };
        let end_s = arrival_s - lateness_s;
        let replanned = replan_rest_timed(
            plan_request,
            &v.plan,
            request.switch_s,
            end_s,
            v.measured.as_ref(),
            request.timing,
        )
        .map_err(|err| format!("vehicle {}: {err}", v.report.vehicle_id))?;
        plans.push((v.vehicle, replanned.plan));
    }
    Ok((decision.theta_star_s, plans))
}

/// One re-coordination, as it was applied.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecoordinationRecord {
    /// Mission time of the decision and of the switch to the new plans. [s]
    pub at_s: f64,
    pub switch_s: f64,
    pub reason: String,
    pub theta_star_before_s: f64,
    pub theta_star_after_s: f64,
    /// Per vehicle: its ETA then, and whether it replanned from its measured state.
    pub vehicles: Vec<RecoordinatedVehicle>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecoordinatedVehicle {
    pub vehicle_id: u8,
    /// [s]
    pub eta_s: f64,
    pub from_measured_state: bool,
    /// Whether it got a new plan (a held vehicle keeps its own).
    pub replanned: bool,
    /// How far its setpoint position jumps where the new plan takes over: nothing for a
    /// rest continuous with the plan, the distance to where the vehicle is for one from its
    /// measured state. [m]
    pub setpoint_step_m: f64,
}

/// Where the team is.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    Connecting,
    /// Setting the scenario's parameters on attached vehicles, each read back.
    SettingParams,
    /// Reading every vehicle's limits.
    ReadingLimits,
    AwaitingPlan,
    Arming,
    Prestreaming {
        until_s: f64,
    },
    EnteringOffboard,
    Countdown {
        start_s: f64,
    },
    Flying {
        start_s: f64,
    },
    Landing {
        since_s: f64,
    },
    /// Holding after a failure or an interrupt, then landing.
    Aborting {
        since_s: f64,
    },
    Done,
}

impl Phase {
    /// Its name in the report: `connecting`, ..., `flying`, `landing`, `aborting`, `done`.
    pub fn label(&self) -> &'static str {
        match self {
            Phase::Connecting => "connecting",
            Phase::SettingParams => "setting params",
            Phase::ReadingLimits => "reading limits",
            Phase::AwaitingPlan => "planning",
            Phase::Arming => "arming",
            Phase::Prestreaming { .. } => "prestreaming",
            Phase::EnteringOffboard => "entering offboard",
            Phase::Countdown { .. } => "countdown",
            Phase::Flying { .. } => "flying",
            Phase::Landing { .. } => "landing",
            Phase::Aborting { .. } => "aborting",
            Phase::Done => "done",
        }
    }
}

/// How the mission ended, once [`Phase::Done`].
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// Everyone flew the plan (and landed if asked).
    Completed,
    /// The mission stopped early; `failed` names the vehicles at fault (none for Ctrl-C).
    Aborted { reason: String, failed: Vec<usize> },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingCommand {
    command: u16,
    params: [f32; 7],
    sent_s: f64,
    attempts: u32,
}

#[derive(Debug, Clone)]
struct VehicleState {
    name: String,
    last_heartbeat_s: Option<f64>,
    /// When any frame of it was last heard. [s]
    last_heard_s: Option<f64>,
    /// How far ahead of the mission clock its setpoints are taken from the plan. [s]
    setpoint_lead_s: f64,
    custom_mode: u32,
    armed: bool,
    position_m: Option<Vector3<f64>>,
    /// With the last position. [m/s]
    velocity_mps: Vector3<f64>,
    pending: Option<PendingCommand>,
    /// The command the current phase needs from this vehicle has been accepted.
    done: bool,
    failure: Option<String>,
    plan: Option<Trajectory>,
    /// Its CM's view of where it is along its plan, while flying.
    progress: Option<ProgressEstimator>,
    /// Where it holds before the start and after an abort.
    hold_m: Vector3<f64>,
    hold_yaw_rad: f64,
    exited: bool,
    /// Holds still to come, in time order.
    holds: Vec<Hold>,
    /// The hold it is in, once written into its plan, until it goes on.
    held: Option<ActiveHold>,
    /// Mission time it was lost at, when the others flew on without it. [s]
    lost_at_s: Option<f64>,
    /// Told to land after it was lost (it was heard again).
    landing_after_loss: bool,
    /// Its local frame is placed in the world ([`Event::LocalFrameKnown`]).
    frame_known: bool,
    /// When its GPS_GLOBAL_ORIGIN was last asked for. [s]
    origin_requested_s: Option<f64>,
    /// Asked to stop the streams the ground does not read.
    unread_streams_quieted: bool,
}

impl VehicleState {
    /// Neither failed, lost nor ended.
    fn is_flying(&self) -> bool {
        self.failure.is_none() && !self.exited
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct ActiveHold {
    hold: Hold,
    /// Its plan's end before the hold was written into it. [s]
    plan_end_s: f64,
}

/// A re-coordination the team owes, whatever the spread of the ETAs: around a hold, at its
/// end, without a lost vehicle.
#[derive(Debug, Clone, PartialEq)]
struct ForcedRecoordination {
    /// Due once the switch would be at or after this mission time. [s]
    switch_from_s: f64,
    reason: String,
    /// The vehicle to replan from its measured state, from this plan time on (a held
    /// vehicle at the end of its hold). [s]
    restart: Option<(usize, f64)>,
}

/// The executor.
#[derive(Debug, Clone)]
pub struct Mission {
    config: MissionConfig,
    vehicles: Vec<VehicleState>,
    phase: Phase,
    started_s: f64,
    next_setpoint_s: f64,
    abort_reason: Option<String>,
    /// When the plans end, on the mission clock (the longest plan). [s]
    plans_end_s: f64,
    /// The common start, on the ground clock, once counted down to. [s]
    flight_start_s: Option<f64>,
    /// When the landing (or the end without landing) began, on the ground clock. [s]
    landing_start_s: Option<f64>,
    /// The CU's decision the plans fly to and each vehicle's report before the flight; set
    /// by [`Mission::set_coordination`], needed to re-coordinate.
    coordination: Option<(f64, Vec<CoordinationReport>)>,
    /// A re-coordination asked for and not yet applied.
    recoordinating: Option<RecoordinationRequest>,
    recoordinations: Vec<RecoordinationRecord>,
    forced: Vec<ForcedRecoordination>,
    hold_records: Vec<HoldRecord>,
    losses: Vec<LossRecord>,
    /// Each vehicle's limits as learned before planning.
    params: ParamExchange,
}

impl Mission {
    /// `names` say which vehicle is which in messages ("vehicle 1 at 127.0.0.1:14541").
    pub fn new(config: MissionConfig, names: Vec<String>, now_s: f64) -> Mission {
        let params = ParamExchange::new(config.params, names.clone());
        let vehicles = names
            .into_iter()
            .map(|name| VehicleState {
                name,
                last_heartbeat_s: None,
                last_heard_s: None,
                setpoint_lead_s: 0.0,
                custom_mode: 0,
                armed: false,
                position_m: None,
                velocity_mps: Vector3::zeros(),
                pending: None,
                done: false,
                failure: None,
                plan: None,
                progress: None,
                hold_m: Vector3::zeros(),
                hold_yaw_rad: 0.0,
                exited: false,
                holds: Vec::new(),
                held: None,
                lost_at_s: None,
                landing_after_loss: false,
                frame_known: false,
                origin_requested_s: None,
                unread_streams_quieted: false,
            })
            .collect();
        Mission {
            config,
            vehicles,
            phase: Phase::Connecting,
            started_s: now_s,
            next_setpoint_s: now_s,
            abort_reason: None,
            plans_end_s: 0.0,
            flight_start_s: None,
            landing_start_s: None,
            coordination: None,
            recoordinating: None,
            recoordinations: Vec::new(),
            forced: Vec::new(),
            hold_records: Vec::new(),
            losses: Vec::new(),
            params,
        }
    }

    /// Parameters to set on `vehicle` (and read back) before its limits are read: for
    /// vehicles the ground attached to, which did not boot with the scenario's `params`.
    pub fn set_params_first(&mut self, vehicle: usize, params: Vec<(String, f64)>) {
        self.params.set_first(vehicle, params);
    }

    /// What `vehicle` reported of its limits ([`rendezvous_common::limits::LimitParam::ALL`]
    /// order), once [`Action::PlanFrom`] is out.
    pub fn reported_limits(&self, vehicle: usize) -> [Option<f64>; 7] {
        self.params.reported(vehicle)
    }

    /// The holds a vehicle is to make in flight (the scenario's `events`), in time order.
    pub fn set_holds(&mut self, vehicle: usize, mut holds: Vec<Hold>) {
        holds.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        if let Some(v) = self.vehicles.get_mut(vehicle) {
            v.holds = holds;
        }
    }

    /// Every hold begun so far.
    pub fn holds(&self) -> &[HoldRecord] {
        &self.hold_records
    }

    /// The vehicles lost in flight while the others flew on.
    pub fn losses(&self) -> &[LossRecord] {
        &self.losses
    }

    /// When a vehicle was lost while the others flew on (mission time). [s]
    pub fn lost_at_s(&self, vehicle: usize) -> Option<f64> {
        self.vehicles.get(vehicle)?.lost_at_s
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// Mission time (since the common start), once flying. [s]
    pub fn mission_time_s(&self, now_s: f64) -> Option<f64> {
        match self.phase {
            Phase::Flying { start_s } | Phase::Countdown { start_s } => Some(now_s - start_s),
            _ => None,
        }
    }

    /// The common start on the ground clock, once the countdown to it began: mission time
    /// is ground time minus this. [s]
    pub fn flight_start_s(&self) -> Option<f64> {
        self.flight_start_s
    }

    /// When the vehicles were told to land (or the flight ended without landing), on the
    /// ground clock. [s]
    pub fn landing_start_s(&self) -> Option<f64> {
        self.landing_start_s
    }

    /// Takes each flown setpoint `lead_s` ahead of the mission clock, so that it arrives
    /// when the plan is there: the shell's estimate of the vehicle's uplink delay. Bounded
    /// by [`MissionConfig::max_setpoint_lead_s`]; not a finite number of seconds ≥ 0 means
    /// no lead.
    pub fn set_setpoint_lead_s(&mut self, vehicle: usize, lead_s: f64) {
        let lead_s =
            if lead_s.is_finite() { lead_s.clamp(0.0, self.config.max_setpoint_lead_s) } else { 0.0 };
        if let Some(v) = self.vehicles.get_mut(vehicle) {
            v.setpoint_lead_s = lead_s;
        }
    }

    /// Where the vehicle's CM last found it along its plan (from the latest position while
    /// flying).
    pub fn progress(&self, vehicle: usize) -> Option<ProgressEstimate> {
        self.vehicles.get(vehicle)?.progress.as_ref()?.last()
    }

    /// θ* and what each vehicle's CM reported before the flight (in vehicle order): what
    /// re-coordinating in flight starts from.
    pub fn set_coordination(&mut self, theta_star_s: f64, reports: Vec<CoordinationReport>) {
        self.coordination = Some((theta_star_s, reports));
    }

    /// θ* the plans fly to now, once coordinated.
    pub fn theta_star_s(&self) -> Option<f64> {
        self.coordination.as_ref().map(|(theta_star_s, _)| *theta_star_s)
    }

    /// The plan a vehicle flies now (after any re-coordination), on the mission clock.
    pub fn plan(&self, vehicle: usize) -> Option<&Trajectory> {
        self.vehicles.get(vehicle)?.plan.as_ref()
    }

    /// Every re-coordination applied so far.
    pub fn recoordinations(&self) -> &[RecoordinationRecord] {
        &self.recoordinations
    }

    /// The new plans of a re-coordination asked for by [`Action::Recoordinate`] (vehicle,
    /// its whole new plan), and the new θ*; an `Err` (the CU or a TP could not) keeps the
    /// plans as they are and says why. Applied only while still flying.
    pub fn apply_recoordination(
        &mut self,
        result: Result<(f64, Vec<(usize, Trajectory)>), String>,
        now_s: f64,
    ) -> Vec<Action> {
        let Some(request) = self.recoordinating.take() else { return Vec::new() };
        let mut actions = Vec::new();
        let (theta_star_s, plans) = match result {
            Ok(result) => result,
            Err(reason) => {
                actions.push(Action::Say(format!("re-coordination failed, the plans stay: {reason}")));
                return actions;
            }
        };
        if !matches!(self.phase, Phase::Flying { .. }) {
            return actions;
        }
        let mut vehicles = Vec::new();
        for (vehicle, plan) in plans {
            let Some(entry) = request.vehicles.iter().find(|v| v.vehicle == vehicle) else { continue };
            let Some(v) = self.vehicles.get_mut(vehicle) else { continue };
            // A plan replaced meanwhile (a hold written into it) is not overwritten.
            if v.plan.as_ref() != Some(&entry.plan) {
                continue;
            }
            if let Some(progress) = v.progress.as_mut() {
                progress.replanned(&plan, request.switch_s, entry.measured.is_some());
            }
            // Where the rest begins: the switch, or a little after it (off a sliver).
            let splice_s = plan
                .waypoint_times_s()
                .into_iter()
                .find(|&t| t >= request.switch_s - 1e-9)
                .unwrap_or(request.switch_s);
            let setpoint_step_m =
                (plan.eval(splice_s).position_m - entry.plan.eval(splice_s).position_m).norm();
            v.plan = Some(plan);
            vehicles.push(RecoordinatedVehicle {
                vehicle_id: entry.report.vehicle_id,
                eta_s: entry.report.eta_s,
                from_measured_state: entry.measured.is_some(),
                replanned: true,
                setpoint_step_m,
            });
        }
        for entry in request.vehicles.iter().filter(|v| v.keep_plan) {
            vehicles.push(RecoordinatedVehicle {
                vehicle_id: entry.report.vehicle_id,
                eta_s: entry.report.eta_s,
                from_measured_state: false,
                replanned: false,
                setpoint_step_m: 0.0,
            });
        }
        self.plans_end_s = self
            .vehicles
            .iter()
            .filter_map(|v| v.plan.as_ref())
            .map(Trajectory::total_time_s)
            .fold(0.0, f64::max);
        let before_s = request.theta_star_s;
        if let Some((theta, _)) = self.coordination.as_mut() {
            *theta = theta_star_s;
        }
        let record = RecoordinationRecord {
            at_s: request.now_s,
            switch_s: request.switch_s,
            reason: request.reason.clone(),
            theta_star_before_s: before_s,
            theta_star_after_s: theta_star_s,
            vehicles,
        };
        let late_s = self.mission_time_s(now_s).map_or(0.0, |t| t - request.switch_s);
        actions.push(Action::Say(format!(
            "re-coordinated at t = {:.2} s ({}): θ* {:.3} → {:.3} s, from t = {:.2} s{}",
            record.at_s,
            record.reason,
            before_s,
            theta_star_s,
            record.switch_s,
            if late_s > 0.0 {
                format!(" ({:.0} ms after the switch)", late_s * 1000.0)
            } else {
                String::new()
            }
        )));
        self.recoordinations.push(record);
        actions
    }

    /// While flying: whether the CMs' ETAs ask for a re-coordination now, and if so the
    /// request for it.
    fn recoordination_due(&self, now_s: f64) -> Option<RecoordinationRequest> {
        let InFlightCoordination { function, policy } = self.config.recoordination?;
        let Phase::Flying { start_s } = self.phase else { return None };
        let (_, reports) = self.coordination.as_ref()?;
        if self.recoordinating.is_some() {
            return None;
        }
        let t_s = now_s - start_s;
        let mut in_flight = Vec::new();
        for ((vehicle, _), report) in self.indexed().zip(reports).filter(|((_, v), _)| v.is_flying()) {
            in_flight.push(InFlightReport::new(report, self.eta_s(vehicle)?, 0.0));
        }
        let last_s = self.recoordinations.last().map(|r| r.at_s);
        if !should_recoordinate(&policy, function, &in_flight, last_s, t_s) {
            return None;
        }
        let request = self.recoordination_request(t_s, None, RestTiming::Uniform, |spread_s| {
            format!("the ETAs spread by {:.0} ms", spread_s * 1000.0)
        })?;
        // Held vehicles keep their plans: nothing to do if only they are off.
        request.vehicles.iter().any(|v| !v.keep_plan).then_some(request)
    }

    /// A re-coordination the team owes (around a hold, at its end, without a lost vehicle),
    /// once it is due and no other is under way: its request, taken off the list. One too
    /// close to the arrival is dropped, and said so.
    fn forced_recoordination_due(
        &mut self,
        now_s: f64,
        actions: &mut Vec<Action>,
    ) -> Option<RecoordinationRequest> {
        self.config.recoordination?;
        let Phase::Flying { start_s } = self.phase else { return None };
        if self.recoordinating.is_some() || self.coordination.is_none() {
            return None;
        }
        let t_s = now_s - start_s;
        let switch_s = self.switch_s(t_s);
        let index = self.forced.iter().position(|f| f.switch_from_s <= switch_s)?;
        let forced = self.forced.remove(index);
        let reason = forced.reason.clone();
        let request =
            self.recoordination_request(t_s, forced.restart, RestTiming::KeepApproach, |_| reason.clone())?;
        let earliest_s = request.vehicles.iter().map(|v| v.report.eta_s).fold(f64::INFINITY, f64::min);
        if earliest_s - t_s < MIN_TIME_LEFT_S {
            actions.push(Action::Say(format!(
                "no re-coordination ({}): the earliest arrival is {:.2} s away",
                forced.reason,
                earliest_s - t_s
            )));
            return None;
        }
        request.vehicles.iter().any(|v| !v.keep_plan).then_some(request)
    }

    /// Where a re-coordination decided at mission time `t_s` switches to the new plans:
    /// ahead of every setpoint already sent, and of the time the TPs take. [s]
    fn switch_s(&self, t_s: f64) -> f64 {
        let lead_s = self.vehicles.iter().map(|v| v.setpoint_lead_s).fold(0.0, f64::max);
        t_s + lead_s + RECOORDINATION_AHEAD_S
    }

    /// Every vehicle, with its index.
    fn indexed(&self) -> impl Iterator<Item = (usize, &VehicleState)> + Clone {
        self.vehicles.iter().enumerate()
    }

    /// Its CM's ETA now: the estimate; for a held vehicle the hold's end plus what its plan
    /// needs from the held point on. How it tracks the standstill (the overshoot of a
    /// sudden stop) says nothing of its arrival: it goes on from where it is held, and with
    /// re-coordination on replans from there at the hold's end.
    fn eta_s(&self, vehicle: usize) -> Option<f64> {
        let v = self.vehicles.get(vehicle)?;
        let eta_s = v.progress.as_ref()?.last()?.eta_s;
        Some(match v.held {
            Some(held) => held_eta_floor_s(held.hold.end_s(), held.plan_end_s, held.hold.at_s),
            None => eta_s,
        })
    }

    /// What the CU and the TPs need to re-coordinate now (`t_s`, mission time): every
    /// vehicle still flying with its report, its plan and, if it is far off its plan (or is
    /// `restart`, from that plan time on), its measured state. `reason` is given the spread.
    fn recoordination_request(
        &self,
        t_s: f64,
        restart: Option<(usize, f64)>,
        timing: RestTiming,
        reason: impl FnOnce(f64) -> String,
    ) -> Option<RecoordinationRequest> {
        let (theta_star_s, reports) = self.coordination.as_ref()?;
        let switch_s = self.switch_s(t_s);
        let mut vehicles = Vec::new();
        for ((vehicle, v), report) in self.indexed().zip(reports).filter(|((_, v), _)| v.is_flying()) {
            let plan = v.plan.clone()?;
            let estimate = v.progress.as_ref()?.last()?;
            let eta_s = self.eta_s(vehicle)?;
            let remaining =
                plan.remainder(estimate.progress_s.min(plan.total_time_s())).map(|r| r.snap_cost().total());
            let position_m = v.position_m.unwrap_or_default();
            let velocity_mps = v.velocity_mps;
            let ahead_m = position_m + velocity_mps * (switch_s - t_s);
            let restarting = restart.is_some_and(|(restarted, _)| restarted == vehicle);
            let keep_plan = !restarting && v.held.is_some_and(|held| held.hold.end_s() > switch_s);
            let measured = match restart {
                Some((restarted, from_s)) if restarted == vehicle => Some(MeasuredStart {
                    position_m: ahead_m,
                    velocity_mps,
                    progress_s: estimate.progress_s.max(from_s),
                }),
                _ if keep_plan => None,
                _ => is_far_off_plan(&plan, t_s, &position_m).then_some(MeasuredStart {
                    position_m: ahead_m,
                    velocity_mps,
                    progress_s: estimate.progress_s,
                }),
            };
            vehicles.push(RecoordinatingVehicle {
                vehicle,
                report: InFlightReport::new(report, eta_s, remaining.unwrap_or(0.0)),
                plan,
                measured,
                keep_plan,
                lateness_s: estimate.lateness_s,
            });
        }
        let thetas = vehicles.iter().map(|v| v.report.theta_s());
        let spread_s =
            thetas.clone().fold(f64::NEG_INFINITY, f64::max) - thetas.fold(f64::INFINITY, f64::min);
        Some(RecoordinationRequest {
            now_s: t_s,
            switch_s,
            theta_star_s: *theta_star_s,
            vehicles,
            spread_s,
            reason: reason(spread_s),
            timing,
        })
    }

    /// While flying: writes each hold into its vehicle's plan before the first setpoint it
    /// changes is sent, says when it starts and ends, and owes the team a re-coordination
    /// at both (with re-coordination on).
    fn run_holds(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        let Phase::Flying { start_s } = self.phase else { return };
        let t_s = now_s - start_s;
        let period_s = 1.0 / self.config.setpoint_rate_hz;
        let recoordinating = self.config.recoordination.is_some() && self.coordination.is_some();
        for vehicle in 0..self.vehicles.len() {
            let v = &mut self.vehicles[vehicle];
            if !v.is_flying() {
                continue;
            }
            if let Some(held) = v.held
                && t_s >= held.hold.end_s()
            {
                v.held = None;
                actions.push(Action::Say(format!(
                    "{} goes on after its hold (t = {:.2} s)",
                    v.name,
                    held.hold.end_s()
                )));
            }
            let Some(&hold) = v.holds.first() else { continue };
            if v.held.is_some() || t_s + v.setpoint_lead_s + period_s < hold.at_s {
                continue;
            }
            v.holds.remove(0);
            let Some(plan) = v.plan.as_ref() else { continue };
            let plan_end_s = plan.total_time_s();
            let held = match plan.held(hold.at_s, hold.hold_s) {
                Ok(held) => held,
                Err(err) => {
                    actions.push(Action::Say(format!(
                        "{} not held at t = {:.2} s (its plan ends at {plan_end_s:.2} s): {err}",
                        v.name, hold.at_s
                    )));
                    continue;
                }
            };
            let position_m = held.eval(hold.at_s).position_m;
            if let Some(progress) = v.progress.as_mut() {
                progress.replanned(&held, hold.at_s, false);
            }
            v.plan = Some(held);
            v.held = Some(ActiveHold { hold, plan_end_s });
            let name = v.name.clone();
            actions.push(Action::Say(format!(
                "{name} held at ({:.2}, {:.2}, {:.2}) from t = {:.2} s to {:.2} s",
                position_m.x,
                position_m.y,
                position_m.z,
                hold.at_s,
                hold.end_s()
            )));
            self.hold_records.push(HoldRecord { vehicle, at_s: hold.at_s, end_s: hold.end_s(), position_m });
            if recoordinating {
                self.forced.push(ForcedRecoordination {
                    switch_from_s: f64::NEG_INFINITY,
                    reason: format!("hold of {name} from t = {:.2} s to {:.2} s", hold.at_s, hold.end_s()),
                    restart: None,
                });
                // Asked for a little before the hold's end, the switch moves onto it (off
                // the sliver before it): the rest starts where the standstill ends.
                self.forced.push(ForcedRecoordination {
                    switch_from_s: hold.end_s() - MIN_PIECE_S / 2.0,
                    reason: format!("end of the hold of {name} at t = {:.2} s", hold.end_s()),
                    restart: Some((vehicle, hold.end_s())),
                });
            }
        }
        self.plans_end_s = self
            .vehicles
            .iter()
            .filter_map(|v| v.plan.as_ref())
            .map(Trajectory::total_time_s)
            .fold(0.0, f64::max);
    }

    /// Whether `vehicle` is down: the flight ended by landing and its latest HEARTBEAT says
    /// disarmed (told to land, or down already when the landing began, by its own failsafe).
    pub fn landed(&self, vehicle: usize) -> bool {
        let Some(v) = self.vehicles.get(vehicle) else { return false };
        self.config.land && self.landing_start_s.is_some() && v.last_heartbeat_s.is_some() && !v.armed
    }

    /// Why each vehicle failed, if it did.
    pub fn failure(&self, vehicle: usize) -> Option<&str> {
        self.vehicles.get(vehicle).and_then(|v| v.failure.as_deref())
    }

    /// The mission's end, once done.
    pub fn ending(&self) -> Option<Ending> {
        if self.phase != Phase::Done {
            return None;
        }
        Some(match &self.abort_reason {
            None => Ending::Completed,
            Some(reason) => Ending::Aborted {
                reason: reason.clone(),
                failed: (0..self.vehicles.len()).filter(|&i| self.vehicles[i].failure.is_some()).collect(),
            },
        })
    }

    /// The plans to fly, one per vehicle, on the mission clock. Called once, after
    /// [`Action::PlanFrom`]; with `Err` the mission ends without arming anybody.
    pub fn start(&mut self, plans: Result<Vec<Trajectory>, String>, now_s: f64) -> Vec<Action> {
        if self.phase != Phase::AwaitingPlan {
            return Vec::new();
        }
        match plans {
            Ok(plans) => {
                self.plans_end_s = plans.iter().map(Trajectory::total_time_s).fold(0.0, f64::max);
                for (vehicle, plan) in self.vehicles.iter_mut().zip(plans) {
                    let start = plan.eval(0.0);
                    vehicle.hold_m = start.position_m;
                    vehicle.hold_yaw_rad = start.yaw_rad;
                    vehicle.progress = Some(ProgressEstimator::new(
                        ProgressSettings::default(),
                        &plan,
                        self.config.arrival_radius_m,
                    ));
                    vehicle.plan = Some(plan);
                }
                self.enter(Phase::Arming);
                let mut actions = vec![Action::Say("arming".into())];
                self.issue_to_all(CMD_ARM_DISARM, arm_params(true), now_s, &mut actions);
                actions
            }
            Err(reason) => {
                self.abort_reason = Some(format!("planning failed: {reason}"));
                self.phase = Phase::Done;
                Vec::new()
            }
        }
    }

    /// Feeds what happened since the last call and advances to `now_s`.
    pub fn update(&mut self, now_s: f64, events: &[Event]) -> Vec<Action> {
        let mut actions = Vec::new();
        for event in events {
            self.handle(event, now_s, &mut actions);
        }
        self.check_health(now_s, &mut actions);
        self.resend_pending(now_s, &mut actions);
        self.advance(now_s, &mut actions);
        self.run_holds(now_s, &mut actions);
        let request = match self.forced_recoordination_due(now_s, &mut actions) {
            Some(request) => Some(request),
            None => self.recoordination_due(now_s),
        };
        if let Some(request) = request {
            self.recoordinating = Some(request.clone());
            actions.push(Action::Recoordinate(request));
        }
        self.stream(now_s, &mut actions);
        actions
    }

    fn handle(&mut self, event: &Event, now_s: f64, actions: &mut Vec<Action>) {
        // Whatever a vehicle sends proves it alive.
        if let Event::Heartbeat { vehicle, .. }
        | Event::Position { vehicle, .. }
        | Event::Ack { vehicle, .. }
        | Event::Heard { vehicle } = *event
            && let Some(v) = self.vehicles.get_mut(vehicle)
        {
            v.last_heard_s = Some(now_s);
            let heard_again = v.lost_at_s.is_some() && !v.exited && !v.landing_after_loss;
            if heard_again {
                // Lost and heard again: it is told to land, whatever its failsafe did.
                v.landing_after_loss = true;
                actions.push(Action::Say(format!("{} is heard again after its loss: landing it", v.name)));
                self.issue(vehicle, CMD_LAND, [f32::NAN; 7], now_s, actions);
            }
        }
        match *event {
            Event::Heard { .. } => {}
            Event::Heartbeat { vehicle, custom_mode, armed } => {
                if let Some(v) = self.vehicles.get_mut(vehicle) {
                    v.last_heartbeat_s = Some(now_s);
                    v.custom_mode = custom_mode;
                    v.armed = armed;
                }
            }
            Event::Position { vehicle, position_m, velocity_mps, measured_at_s } => {
                // Before its frame is known a position could not be placed in the world.
                if let Some(v) = self.vehicles.get_mut(vehicle)
                    && v.frame_known
                    && position_m.iter().all(|c| c.is_finite())
                {
                    v.position_m = Some(position_m);
                    v.velocity_mps = velocity_mps;
                    if let (Phase::Flying { start_s }, Some(plan), Some(progress)) =
                        (&self.phase, &v.plan, &mut v.progress)
                    {
                        progress.update(plan, measured_at_s - start_s, &position_m, &velocity_mps);
                    }
                }
            }
            Event::Ack { vehicle, command, result } => {
                let Some(v) = self.vehicles.get_mut(vehicle) else { return };
                let Some(pending) = v.pending.filter(|p| p.command == command) else { return };
                v.pending = None;
                if result == ACCEPTED {
                    v.done = true;
                } else {
                    let why =
                        format!("{} refused {} (MAV_RESULT {result})", v.name, command_name(pending.command));
                    self.fail(vehicle, why, now_s, actions);
                }
            }
            Event::Exited { vehicle, ref status } => {
                if let Some(v) = self.vehicles.get_mut(vehicle) {
                    v.exited = true;
                    let why = format!("{} exited ({status})", v.name);
                    self.lose(vehicle, why, now_s, actions);
                }
            }
            Event::Interrupt => self.abort("interrupted".into(), now_s, actions),
            Event::Overload { ref reason } => self.abort(format!("overload: {reason}"), now_s, actions),
            Event::Param { vehicle, ref name, value, integer } => {
                self.params.on_param(vehicle, name, value, integer);
            }
            Event::LocalFrameKnown { vehicle } => {
                if let Some(v) = self.vehicles.get_mut(vehicle) {
                    v.frame_known = true;
                }
            }
        }
    }

    fn check_health(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        if matches!(self.phase, Phase::Done) {
            return;
        }
        if self.phase == Phase::Connecting {
            if now_s - self.started_s > self.config.connect_timeout_s {
                let missing: Vec<String> = self
                    .vehicles
                    .iter()
                    .filter(|v| v.last_heartbeat_s.is_none() || !v.frame_known || v.position_m.is_none())
                    .map(|v| {
                        let what = if v.last_heartbeat_s.is_none() {
                            "no HEARTBEAT"
                        } else if !v.frame_known {
                            "no GPS_GLOBAL_ORIGIN: its local frame is unknown"
                        } else {
                            "no position"
                        };
                        format!("{} ({what})", v.name)
                    })
                    .collect();
                let reason = format!(
                    "after {:.0} s still waiting for {}",
                    self.config.connect_timeout_s,
                    missing.join(", ")
                );
                self.abort_reason = Some(reason);
                self.phase = Phase::Done;
            }
            return;
        }
        let timeout = self.config.silence_timeout_s;
        let silent: Vec<usize> = (0..self.vehicles.len())
            .filter(|&i| {
                let v = &self.vehicles[i];
                v.failure.is_none() && v.last_heard_s.is_some_and(|last| now_s - last > timeout)
            })
            .collect();
        for vehicle in silent {
            let v = &self.vehicles[vehicle];
            let heartbeat = match v.last_heartbeat_s {
                Some(last_s) => format!("no HEARTBEAT for {:.1} s", now_s - last_s),
                None => "never a HEARTBEAT".to_owned(),
            };
            let why = format!("{} sent nothing for {timeout:.0} s ({heartbeat})", v.name);
            self.lose(vehicle, why, now_s, actions);
        }
    }

    fn resend_pending(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        for vehicle in 0..self.vehicles.len() {
            let Some(pending) = self.vehicles[vehicle].pending else { continue };
            if now_s - pending.sent_s < self.config.command_timeout_s {
                continue;
            }
            if pending.attempts >= self.config.command_attempts {
                self.vehicles[vehicle].pending = None;
                let why = format!(
                    "{} did not acknowledge {} ({} attempts)",
                    self.vehicles[vehicle].name,
                    command_name(pending.command),
                    pending.attempts
                );
                self.fail(vehicle, why, now_s, actions);
            } else {
                self.vehicles[vehicle].pending =
                    Some(PendingCommand { sent_s: now_s, attempts: pending.attempts + 1, ..pending });
                actions.push(Action::Command {
                    vehicle,
                    command: pending.command,
                    params: pending.params,
                    confirmation: u8::try_from(pending.attempts).unwrap_or(u8::MAX),
                });
            }
        }
    }

    fn advance(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        match self.phase.clone() {
            Phase::Connecting => {
                // Asked of every vehicle heard, until its frame is known: PX4 streams the
                // origin only every 10 s.
                for (vehicle, v) in self.vehicles.iter_mut().enumerate() {
                    if v.last_heartbeat_s.is_some() && !v.unread_streams_quieted {
                        v.unread_streams_quieted = true;
                        actions.push(Action::QuietUnreadStreams { vehicle });
                    }
                    if v.last_heartbeat_s.is_some()
                        && !v.frame_known
                        && v.origin_requested_s.is_none_or(|at_s| now_s - at_s >= ORIGIN_RESEND_S)
                    {
                        v.origin_requested_s = Some(now_s);
                        actions.push(Action::RequestOrigin { vehicle });
                    }
                }
                if self
                    .vehicles
                    .iter()
                    .all(|v| v.last_heartbeat_s.is_some() && v.frame_known && v.position_m.is_some())
                {
                    if self.params.has_sets() {
                        self.enter(Phase::SettingParams);
                        actions.push(Action::Say("setting the scenario's params".into()));
                    } else {
                        self.enter(Phase::ReadingLimits);
                    }
                    self.advance(now_s, actions);
                }
            }
            Phase::SettingParams => match self.params.setting_step(now_s) {
                ParamStep::Waiting(requests) => actions.extend(requests.into_iter().map(param_action)),
                ParamStep::Failed(vehicle, why) => self.fail(vehicle, why, now_s, actions),
                ParamStep::Done => {
                    self.enter(Phase::ReadingLimits);
                    self.advance(now_s, actions);
                }
            },
            Phase::ReadingLimits => match self.params.reading_step(now_s) {
                ParamStep::Waiting(requests) => actions.extend(requests.into_iter().map(param_action)),
                ParamStep::Failed(vehicle, why) => self.fail(vehicle, why, now_s, actions),
                ParamStep::Done => {
                    actions.extend(self.params.fallbacks().into_iter().map(Action::Say));
                    // Planned from where they are now, after the exchange.
                    let positions_m =
                        self.vehicles.iter().map(|v| v.position_m.unwrap_or_default()).collect();
                    self.enter(Phase::AwaitingPlan);
                    actions.push(Action::PlanFrom { positions_m });
                }
            },
            Phase::AwaitingPlan | Phase::Done => {}
            Phase::Arming => {
                if self.all_done_and_confirmed(|v| v.armed) {
                    self.enter(Phase::Prestreaming { until_s: now_s + self.config.prestream_s });
                    self.next_setpoint_s = now_s;
                }
            }
            Phase::Prestreaming { until_s } => {
                if now_s >= until_s {
                    self.enter(Phase::EnteringOffboard);
                    actions.push(Action::Say("switching to OFFBOARD".into()));
                    self.issue_to_all(CMD_SET_MODE, offboard_params(), now_s, actions);
                }
            }
            Phase::EnteringOffboard => {
                if self.all_done_and_confirmed(|v| v.custom_mode == OFFBOARD_CUSTOM_MODE) {
                    let start_s = now_s + self.config.start_lead_s;
                    self.flight_start_s = Some(start_s);
                    self.enter(Phase::Countdown { start_s });
                }
            }
            Phase::Countdown { start_s } => {
                if now_s >= start_s {
                    self.enter(Phase::Flying { start_s });
                    actions.push(Action::Say("mission started".into()));
                }
            }
            Phase::Flying { start_s } => {
                if now_s - start_s >= self.plans_end_s + self.config.hold_after_s {
                    for v in self.vehicles.iter_mut() {
                        if let Some(plan) = &v.plan {
                            let end = plan.eval(plan.total_time_s());
                            (v.hold_m, v.hold_yaw_rad) = (end.position_m, end.yaw_rad);
                        }
                    }
                    self.land_or_finish(now_s, actions);
                }
            }
            Phase::Aborting { since_s } => {
                if now_s - since_s >= self.config.abort_hold_s {
                    self.land_or_finish(now_s, actions);
                }
            }
            Phase::Landing { since_s } => {
                let landed = self
                    .vehicles
                    .iter()
                    .all(|v| v.failure.is_some() || v.exited || (v.done && !v.armed && v.pending.is_none()));
                if landed {
                    self.phase = Phase::Done;
                } else if now_s - since_s > self.config.land_timeout_s {
                    let still: Vec<&str> = self
                        .vehicles
                        .iter()
                        .filter(|v| v.armed && v.failure.is_none())
                        .map(|v| v.name.as_str())
                        .collect();
                    let still_armed = format!(
                        "{} still armed {:.0} s after LAND",
                        still.join(", "),
                        self.config.land_timeout_s
                    );
                    // After an abort too: the reason must not read as if all had landed.
                    let reason = match self.abort_reason.take() {
                        Some(first) => format!("{first}; {still_armed}"),
                        None => still_armed,
                    };
                    self.abort_reason = Some(reason);
                    self.phase = Phase::Done;
                }
            }
        }
    }

    fn land_or_finish(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        self.landing_start_s = Some(now_s);
        if !self.config.land {
            self.phase = Phase::Done;
            return;
        }
        self.enter(Phase::Landing { since_s: now_s });
        actions.push(Action::Say("landing".into()));
        for vehicle in 0..self.vehicles.len() {
            let v = &self.vehicles[vehicle];
            if v.failure.is_some() || v.exited || !v.armed {
                self.vehicles[vehicle].done = true;
                continue;
            }
            self.issue(vehicle, CMD_LAND, [f32::NAN; 7], now_s, actions);
        }
    }

    /// Setpoints at the configured rate while the vehicles are (or are about to be) in
    /// OFFBOARD.
    fn stream(&mut self, now_s: f64, actions: &mut Vec<Action>) {
        let streaming = matches!(
            self.phase,
            Phase::Prestreaming { .. }
                | Phase::EnteringOffboard
                | Phase::Countdown { .. }
                | Phase::Flying { .. }
                | Phase::Aborting { .. }
        );
        if !streaming || now_s < self.next_setpoint_s {
            return;
        }
        let period_s = 1.0 / self.config.setpoint_rate_hz;
        // Stay on the grid, but never send a burst to catch up after a stall.
        self.next_setpoint_s = (self.next_setpoint_s + period_s).max(now_s);
        for (vehicle, v) in self.vehicles.iter().enumerate() {
            if v.failure.is_some() || v.exited {
                continue;
            }
            let setpoint = match (&self.phase, &v.plan) {
                (Phase::Flying { start_s }, Some(plan)) => {
                    let t_s = now_s - start_s + v.setpoint_lead_s;
                    SetpointEnu::from_plan(&plan.eval(t_s.clamp(0.0, plan.total_time_s())))
                }
                _ => SetpointEnu::hold(v.hold_m, v.hold_yaw_rad),
            };
            actions.push(Action::Setpoint { vehicle, setpoint });
        }
    }

    /// A vehicle lost (ended, or silent): with [`OnVehicleLoss::Continue`] in flight the
    /// others fly on without it (and re-coordinate without it, if re-coordination is on),
    /// as long as one is left; otherwise it fails the mission.
    fn lose(&mut self, vehicle: usize, why: String, now_s: f64, actions: &mut Vec<Action>) {
        let others =
            (0..self.vehicles.len()).filter(|&i| i != vehicle && self.vehicles[i].is_flying()).count();
        let Phase::Flying { start_s } = self.phase else { return self.fail(vehicle, why, now_s, actions) };
        if self.config.on_vehicle_loss != OnVehicleLoss::Continue
            || others == 0
            || self.vehicles[vehicle].failure.is_some()
        {
            return self.fail(vehicle, why, now_s, actions);
        }
        let t_s = now_s - start_s;
        let v = &mut self.vehicles[vehicle];
        v.failure = Some(why.clone());
        v.lost_at_s = Some(t_s);
        v.pending = None;
        v.held = None;
        let name = v.name.clone();
        actions.push(Action::Say(format!("{name} lost at t = {t_s:.2} s ({why}): the others fly on")));
        self.losses.push(LossRecord { vehicle, at_s: t_s, reason: why });
        if self.config.recoordination.is_some() && self.coordination.is_some() {
            // Its own re-coordinations (at the end of its hold) are void.
            self.forced.retain(|f| f.restart.is_none_or(|(restarted, _)| restarted != vehicle));
            self.forced.push(ForcedRecoordination {
                switch_from_s: f64::NEG_INFINITY,
                reason: format!("{name} lost at t = {t_s:.2} s"),
                restart: None,
            });
        }
    }

    fn fail(&mut self, vehicle: usize, why: String, now_s: f64, actions: &mut Vec<Action>) {
        if self.vehicles[vehicle].failure.is_some() || self.phase == Phase::Done {
            return;
        }
        self.vehicles[vehicle].failure = Some(why.clone());
        self.vehicles[vehicle].pending = None;
        self.abort(why, now_s, actions);
    }

    /// Everybody still flying holds where it is now, then lands.
    fn abort(&mut self, reason: String, now_s: f64, actions: &mut Vec<Action>) {
        if matches!(self.phase, Phase::Aborting { .. } | Phase::Done) {
            return;
        }
        actions.push(Action::Say(format!("aborting: {reason}")));
        self.abort_reason.get_or_insert(reason);
        match self.phase {
            Phase::Connecting | Phase::SettingParams | Phase::ReadingLimits | Phase::AwaitingPlan => {
                self.phase = Phase::Done
            }
            Phase::Landing { .. } => {}
            _ => {
                for v in self.vehicles.iter_mut() {
                    v.pending = None;
                    if let Some(position) = v.position_m {
                        v.hold_m = position;
                    }
                }
                self.enter(Phase::Aborting { since_s: now_s });
            }
        }
    }

    fn enter(&mut self, phase: Phase) {
        for v in self.vehicles.iter_mut() {
            v.done = false;
        }
        self.phase = phase;
    }

    fn issue_to_all(&mut self, command: u16, params: [f32; 7], now_s: f64, actions: &mut Vec<Action>) {
        for vehicle in 0..self.vehicles.len() {
            self.issue(vehicle, command, params, now_s, actions);
        }
    }

    fn issue(
        &mut self,
        vehicle: usize,
        command: u16,
        params: [f32; 7],
        now_s: f64,
        actions: &mut Vec<Action>,
    ) {
        self.vehicles[vehicle].pending = Some(PendingCommand { command, params, sent_s: now_s, attempts: 1 });
        actions.push(Action::Command { vehicle, command, params, confirmation: 0 });
    }

    /// Every vehicle acknowledged the phase's command and its HEARTBEAT shows the effect.
    fn all_done_and_confirmed(&self, shows: impl Fn(&VehicleState) -> bool) -> bool {
        self.vehicles.iter().all(|v| v.done && shows(v))
    }
}

fn param_action(request: ParamRequest) -> Action {
    match request {
        ParamRequest::Read { vehicle, name } => Action::ParamRead { vehicle, name },
        ParamRequest::Set { vehicle, name, value, integer } => {
            Action::ParamSet { vehicle, name, value, integer }
        }
    }
}

fn arm_params(arm: bool) -> [f32; 7] {
    [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// DO_SET_MODE: custom mode enabled, main mode OFFBOARD.
fn offboard_params() -> [f32; 7] {
    let mode = Px4Mode::Offboard;
    [
        f32::from(rendezvous_common::proto::mode::MODE_FLAG_CUSTOM_MODE_ENABLED),
        f32::from(mode.main_mode()),
        f32::from(mode.sub_mode()),
        0.0,
        0.0,
        0.0,
        0.0,
    ]
}

fn command_name(command: u16) -> String {
    match command {
        CMD_ARM_DISARM => "ARM".into(),
        CMD_SET_MODE => "DO_SET_MODE OFFBOARD".into(),
        CMD_LAND => "NAV_LAND".into(),
        other => format!("command {other}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::plan::{PlanRequest, plan};

    const DT: f64 = 0.01;

    /// A fake team of vehicles that obey: the tests drive the mission through them.
    struct Team {
        mission: Mission,
        now_s: f64,
        armed: Vec<bool>,
        mode: Vec<u32>,
        /// Refuse this command with this result.
        refuse: Option<(usize, u16, u8)>,
        /// Silent vehicles send nothing.
        silent: Vec<bool>,
        /// Deaf vehicles send telemetry but answer no command.
        deaf: Vec<bool>,
        /// Vehicles whose GPS_GLOBAL_ORIGIN is never heard.
        no_origin: Vec<bool>,
        /// Which vehicles were asked for their origin, and when.
        origin_requests: Vec<(f64, usize)>,
        /// Which vehicles were asked to stop their unread streams, in order.
        quieted: Vec<usize>,
        setpoints: Vec<Vec<(f64, SetpointEnu)>>,
        /// A following vehicle reports the setpoint it was sent this long ago as its state
        /// (an ideal tracker behind by that much); the others report a fixed position.
        follow_s: Vec<Option<f64>>,
        /// How long each vehicle's plan (a 1 m climb) lasts. [s]
        plan_s: f64,
        /// Each vehicle's problem, for re-coordinating.
        plan_requests: Vec<PlanRequest>,
        commands: Vec<(f64, usize, u16)>,
        said: Vec<String>,
    }

    fn line(from: [f64; 3], to: [f64; 3], time_s: f64) -> Trajectory {
        plan(&PlanRequest::new(vec![Vector3::from(from), Vector3::from(to)], vec![time_s])).unwrap()
    }

    impl Team {
        fn new(n: usize) -> Team {
            let names = (0..n).map(|i| format!("vehicle {}", i + 1)).collect();
            Team {
                mission: Mission::new(MissionConfig::default(), names, 0.0),
                now_s: 0.0,
                armed: vec![false; n],
                mode: vec![196_608; n],
                refuse: None,
                silent: vec![false; n],
                deaf: vec![false; n],
                no_origin: vec![false; n],
                origin_requests: Vec::new(),
                quieted: Vec::new(),
                setpoints: vec![Vec::new(); n],
                follow_s: vec![None; n],
                plan_s: 2.0,
                plan_requests: Vec::new(),
                commands: Vec::new(),
                said: Vec::new(),
            }
        }

        /// Steps the clock by DT, delivering telemetry and the vehicles' reactions.
        fn step(&mut self, mut extra: Vec<Event>) {
            self.now_s += DT;
            let n = self.armed.len();
            let mut events = Vec::new();
            for vehicle in 0..n {
                if self.silent[vehicle] {
                    continue;
                }
                events.push(Event::Heartbeat {
                    vehicle,
                    custom_mode: self.mode[vehicle],
                    armed: self.armed[vehicle],
                });
                if !self.no_origin[vehicle] {
                    events.push(Event::LocalFrameKnown { vehicle });
                }
                let followed = self.follow_s[vehicle].and_then(|behind_s| {
                    let sent = &self.setpoints[vehicle];
                    sent.iter().rev().find(|(t, _)| *t <= self.now_s - behind_s + 1e-9)
                });
                let (position_m, velocity_mps) = match followed {
                    Some((_, setpoint)) => (setpoint.position_m, setpoint.velocity_mps),
                    None => (Vector3::new(vehicle as f64, 0.0, 0.0), Vector3::zeros()),
                };
                events.push(Event::Position { vehicle, position_m, velocity_mps, measured_at_s: self.now_s });
            }
            events.append(&mut extra);
            let actions = self.mission.update(self.now_s, &events);
            self.react(actions);
        }

        fn react(&mut self, actions: Vec<Action>) {
            let mut replies = Vec::new();
            for action in actions {
                match action {
                    Action::Command { vehicle, command, params, .. } => {
                        self.commands.push((self.now_s, vehicle, command));
                        if self.silent[vehicle] || self.deaf[vehicle] {
                            continue;
                        }
                        let result = match self.refuse {
                            Some((v, c, result)) if v == vehicle && c == command => result,
                            _ => 0,
                        };
                        if result == 0 {
                            match command {
                                CMD_ARM_DISARM => self.armed[vehicle] = params[0] == 1.0,
                                CMD_SET_MODE => self.mode[vehicle] = OFFBOARD_CUSTOM_MODE,
                                CMD_LAND => self.armed[vehicle] = false,
                                _ => {}
                            }
                        }
                        replies.push(Event::Ack { vehicle, command, result });
                    }
                    Action::Setpoint { vehicle, setpoint } => {
                        self.setpoints[vehicle].push((self.now_s, setpoint))
                    }
                    Action::PlanFrom { positions_m } => {
                        self.plan_requests = positions_m
                            .iter()
                            .map(|p| PlanRequest::new(vec![*p, p + Vector3::z()], vec![self.plan_s]))
                            .collect();
                        let plans = self.plan_requests.iter().map(|r| plan(r).unwrap()).collect();
                        let actions = self.mission.start(Ok(plans), self.now_s);
                        self.react(actions);
                    }
                    Action::Recoordinate(request) => {
                        let result =
                            recoordinate_team(CoordinationFunction::Max, &request, &self.plan_requests);
                        let actions = self.mission.apply_recoordination(result, self.now_s);
                        self.react(actions);
                    }
                    Action::Say(text) => self.said.push(text),
                    // The fake vehicles report the model's limits and take every set.
                    Action::ParamRead { vehicle, name } => {
                        if let Some(param) = rendezvous_common::limits::LimitParam::from_name(&name)
                            && !self.silent[vehicle]
                        {
                            let value = param.default_value();
                            replies.push(Event::Param { vehicle, name, value, integer: false });
                        }
                    }
                    Action::ParamSet { vehicle, name, value, integer } => {
                        replies.push(Event::Param { vehicle, name, value, integer });
                    }
                    Action::RequestOrigin { vehicle } => self.origin_requests.push((self.now_s, vehicle)),
                    Action::QuietUnreadStreams { vehicle } => self.quieted.push(vehicle),
                }
            }
            if !replies.is_empty() {
                let actions = self.mission.update(self.now_s, &replies);
                self.react(actions);
            }
        }

        fn run_until_done(&mut self, limit_s: f64) {
            while self.mission.phase() != &Phase::Done && self.now_s < limit_s {
                self.step(Vec::new());
            }
        }
    }

    #[test]
    fn a_mission_arms_streams_flies_holds_and_lands() {
        let mut team = Team::new(2);
        team.run_until_done(60.0);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        let order: Vec<u16> = team.commands.iter().filter(|c| c.1 == 0).map(|c| c.2).collect();
        assert_eq!(order, vec![CMD_ARM_DISARM, CMD_SET_MODE, CMD_LAND]);
        // OFFBOARD was requested only after setpoints had streamed for the pre-stream time.
        let offboard_at = team.commands.iter().find(|c| c.2 == CMD_SET_MODE).unwrap().0;
        let first_setpoint = team.setpoints[0][0].0;
        assert!(offboard_at - first_setpoint >= 0.6 - 1e-9, "{first_setpoint} → {offboard_at}");
        // The setpoints follow the 2 s plan from z = 0 to z = 1, at 50 Hz.
        let flown: Vec<_> = team.setpoints[0].iter().filter(|(_, s)| s.velocity_mps.norm() > 1e-6).collect();
        let span_s = flown.last().unwrap().0 - flown[0].0;
        assert!((span_s - 2.0).abs() < 0.05, "moving setpoints for {span_s} s");
        let rate_hz = flown.len() as f64 / span_s;
        assert!((rate_hz - 50.0).abs() < 2.0, "{rate_hz} Hz");
        let last = team.setpoints[0].last().unwrap().1;
        assert!((last.position_m - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-9, "holds at the target");
        // Both vehicles start together: their first moving setpoints share one instant.
        let first_moving =
            |v: usize| team.setpoints[v].iter().find(|(_, s)| s.velocity_mps.norm() > 0.0).unwrap().0;
        assert_eq!(first_moving(0), first_moving(1));
    }

    #[test]
    fn a_refused_command_makes_the_others_hold_and_land() {
        let mut team = Team::new(2);
        team.refuse = Some((1, CMD_SET_MODE, 1));
        team.run_until_done(60.0);
        match team.mission.ending() {
            Some(Ending::Aborted { reason, failed }) => {
                assert_eq!(failed, vec![1]);
                assert!(reason.contains("vehicle 2 refused DO_SET_MODE OFFBOARD (MAV_RESULT 1)"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        // Vehicle 1 landed; vehicle 2, the failed one, is left alone.
        assert!(team.commands.iter().any(|c| c.1 == 0 && c.2 == CMD_LAND));
        assert!(!team.commands.iter().any(|c| c.1 == 1 && c.2 == CMD_LAND));
    }

    #[test]
    fn a_silent_vehicle_is_lost_after_the_silence_timeout() {
        let mut team = Team::new(2);
        // Fly until the mission has started, then silence vehicle 2.
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        team.silent[1] = true;
        let silenced_s = team.now_s;
        while team.mission.failure(1).is_none() {
            team.step(Vec::new());
            assert!(team.now_s < silenced_s + 10.0);
        }
        let detected_after = team.now_s - silenced_s;
        assert!((3.0..3.1).contains(&detected_after), "lost after {detected_after} s");
        team.run_until_done(120.0);
        assert!(matches!(team.mission.ending(), Some(Ending::Aborted { failed, .. }) if failed == vec![1]));
    }

    #[test]
    fn unanswered_commands_are_resent_then_fail() {
        let mut team = Team::new(1);
        team.deaf[0] = true;
        team.run_until_done(60.0);
        let arms: Vec<f64> = team.commands.iter().filter(|c| c.2 == CMD_ARM_DISARM).map(|c| c.0).collect();
        assert_eq!(arms.len(), 10, "the first ARM and nine resends");
        assert!(arms.windows(2).all(|w| (w[1] - w[0] - 0.5).abs() < 0.02), "0.5 s apart: {arms:?}");
        assert!(team.mission.failure(0).unwrap().contains("did not acknowledge ARM (10 attempts)"));
        // Nobody armed: nothing to land.
        assert!(!team.commands.iter().any(|c| c.2 == CMD_LAND));
    }

    #[test]
    fn an_ack_to_an_earlier_attempt_counts() {
        let mut team = Team::new(1);
        team.deaf[0] = true;
        while team.commands.iter().filter(|c| c.2 == CMD_ARM_DISARM).count() < 3 {
            team.step(Vec::new());
        }
        // The first ARM's answer, late: it arms, and nothing more is resent.
        team.armed[0] = true;
        team.step(vec![Event::Ack { vehicle: 0, command: CMD_ARM_DISARM, result: 0 }]);
        for _ in 0..100 {
            team.step(Vec::new());
        }
        assert_eq!(team.commands.iter().filter(|c| c.2 == CMD_ARM_DISARM).count(), 3);
        assert!(team.mission.failure(0).is_none());
        assert!(!matches!(team.mission.phase(), Phase::Arming), "{:?}", team.mission.phase());
    }

    #[test]
    fn any_frame_keeps_a_vehicle_alive_and_silence_names_its_last_heartbeat() {
        let mut team = Team::new(2);
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        // Vehicle 2's HEARTBEATs and positions stop, its other frames do not: for 5 s.
        team.silent[1] = true;
        let silenced_s = team.now_s;
        while team.now_s < silenced_s + 5.0 {
            team.step(vec![Event::Heard { vehicle: 1 }]);
        }
        assert_eq!(team.mission.failure(1), None);
        // Then nothing at all: lost 3 s later, 8 s after its last HEARTBEAT.
        let quiet_s = team.now_s;
        while team.mission.failure(1).is_none() {
            team.step(Vec::new());
            assert!(team.now_s < quiet_s + 10.0);
        }
        assert!((3.0..3.1).contains(&(team.now_s - quiet_s)), "lost after {} s", team.now_s - quiet_s);
        let why = team.mission.failure(1).unwrap();
        assert!(why.starts_with("vehicle 2 sent nothing for 3 s (no HEARTBEAT for 8."), "{why}");
    }

    #[test]
    fn flown_setpoints_lead_the_mission_clock_by_the_uplink_delay() {
        let mut team = Team::new(1);
        team.mission.set_setpoint_lead_s(0, 0.08);
        team.run_until_done(60.0);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        let start_s = team.mission.flight_start_s().unwrap();
        // The fake team's plan for vehicle 1: z from 0 to 1 m in 2 s, from (0, 0, 0).
        let plan = line([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 2.0);
        let flown: Vec<_> =
            team.setpoints[0].iter().filter(|(t, _)| *t >= start_s && *t < start_s + 1.9).collect();
        assert!(flown.len() > 90, "{} setpoints", flown.len());
        for (t, setpoint) in flown {
            let want = plan.eval(t - start_s + 0.08).position_m;
            assert!((setpoint.position_m - want).norm() < 1e-12, "at {t}: {setpoint:?}, want {want}");
        }
        // Bounded, and nonsense means none.
        team.mission.set_setpoint_lead_s(0, 5.0);
        assert_eq!(team.mission.vehicles[0].setpoint_lead_s, 0.5);
        team.mission.set_setpoint_lead_s(0, f64::NAN);
        assert_eq!(team.mission.vehicles[0].setpoint_lead_s, 0.0);
        team.mission.set_setpoint_lead_s(0, -1.0);
        assert_eq!(team.mission.vehicles[0].setpoint_lead_s, 0.0);
    }

    #[test]
    fn a_vehicle_that_never_connects_is_named() {
        let mut mission =
            Mission::new(MissionConfig::default(), vec!["vehicle 1".into(), "vehicle 2".into()], 0.0);
        let mut now = 0.0;
        while mission.phase() != &Phase::Done {
            now += 0.1;
            let heard = [
                Event::Heartbeat { vehicle: 0, custom_mode: 0, armed: false },
                Event::LocalFrameKnown { vehicle: 0 },
            ];
            mission.update(now, &heard);
        }
        let Some(Ending::Aborted { reason, .. }) = mission.ending() else { panic!() };
        assert!(
            reason.contains("vehicle 1 (no position)") && reason.contains("vehicle 2 (no HEARTBEAT)"),
            "{reason}"
        );
    }

    #[test]
    fn a_vehicle_whose_origin_is_never_heard_fails_the_mission_before_arming_and_is_named() {
        let mut team = Team::new(2);
        team.no_origin[1] = true;
        team.run_until_done(60.0);
        let Some(Ending::Aborted { reason, .. }) = team.mission.ending() else { panic!() };
        assert!(reason.contains("vehicle 2 (no GPS_GLOBAL_ORIGIN: its local frame is unknown)"), "{reason}");
        assert!(!reason.contains("vehicle 1"), "{reason}");
        assert!(team.commands.is_empty(), "nothing commanded, nobody armed");
        // Vehicle 1's origin came with its first HEARTBEAT, it was never asked; vehicle 2 was
        // asked every ORIGIN_RESEND_S until the connect timeout.
        let asked = |v: usize| team.origin_requests.iter().filter(|(_, r)| *r == v).count();
        assert_eq!(asked(0), 0);
        let timeout_s = MissionConfig::default().connect_timeout_s;
        let expected = (timeout_s / ORIGIN_RESEND_S) as usize;
        // The request ticks fall on DT steps: one either way.
        assert!(asked(1).abs_diff(expected) <= 1, "{} vs {expected}", asked(1));
    }

    #[test]
    fn each_vehicle_is_asked_once_to_stop_its_unread_streams_when_first_heard() {
        let mut team = Team::new(3);
        team.run_until_done(120.0);
        assert!(matches!(team.mission.ending(), Some(Ending::Completed)), "{:?}", team.mission.ending());
        let mut quieted = team.quieted.clone();
        quieted.sort_unstable();
        assert_eq!(quieted, [0, 1, 2]);
    }

    #[test]
    fn positions_before_the_local_frame_is_known_are_not_used() {
        let mut mission = Mission::new(MissionConfig::default(), vec!["vehicle 1".into()], 0.0);
        let position = Event::Position {
            vehicle: 0,
            position_m: Vector3::new(5.0, 0.0, 0.0),
            velocity_mps: Vector3::zeros(),
            measured_at_s: 0.0,
        };
        let heartbeat = Event::Heartbeat { vehicle: 0, custom_mode: 0, armed: false };
        let actions = mission.update(0.1, &[heartbeat.clone(), position.clone()]);
        assert!(actions.contains(&Action::RequestOrigin { vehicle: 0 }), "{actions:?}");
        assert_eq!(mission.phase(), &Phase::Connecting);
        mission.update(0.2, &[Event::LocalFrameKnown { vehicle: 0 }]);
        assert_eq!(mission.phase(), &Phase::Connecting, "still no position in the world");
        mission.update(0.3, &[position]);
        assert_eq!(mission.phase(), &Phase::ReadingLimits);
    }

    #[test]
    fn an_interrupt_in_flight_holds_then_lands_everyone() {
        let mut team = Team::new(2);
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        team.step(vec![Event::Interrupt]);
        let interrupted_s = team.now_s;
        assert!(matches!(team.mission.phase(), Phase::Aborting { .. }));
        team.run_until_done(60.0);
        let lands: Vec<_> = team.commands.iter().filter(|c| c.2 == CMD_LAND).collect();
        assert_eq!(lands.len(), 2);
        assert!(lands[0].0 - interrupted_s >= 1.0 - 1e-9, "held for the abort hold first");
        // While holding, the setpoints stay at the positions the vehicles had.
        let held = team.setpoints[1].iter().rev().find(|(t, _)| *t < lands[0].0).unwrap().1;
        assert_eq!(held.position_m, Vector3::new(1.0, 0.0, 0.0));
        assert_eq!(
            team.mission.ending(),
            Some(Ending::Aborted { reason: "interrupted".into(), failed: vec![] })
        );
    }

    #[test]
    fn an_overload_in_flight_holds_then_lands_everyone_naming_the_measure() {
        let mut team = Team::new(2);
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        assert!(!team.mission.landed(0), "armed and flying");
        let reason = "setpoint rate 17.7 Hz below 45.0 Hz for 1.01 s".to_owned();
        team.step(vec![Event::Overload { reason: reason.clone() }]);
        let overloaded_s = team.now_s;
        assert!(matches!(team.mission.phase(), Phase::Aborting { .. }));
        team.run_until_done(60.0);
        let lands: Vec<_> = team.commands.iter().filter(|c| c.2 == CMD_LAND).collect();
        assert_eq!(lands.len(), 2, "both are told to land");
        assert!(lands[0].0 - overloaded_s >= 1.0 - 1e-9, "held for the abort hold first");
        assert_eq!(
            team.mission.ending(),
            Some(Ending::Aborted { reason: format!("overload: {reason}"), failed: vec![] })
        );
        assert!(team.mission.landed(0) && team.mission.landed(1), "both disarmed after LAND");
    }

    #[test]
    fn each_cm_follows_its_vehicle_along_its_plan() {
        let mut team = Team::new(2);
        // Vehicle 1 tracks its setpoints exactly; vehicle 2 is 0.25 s behind them.
        team.follow_s = vec![Some(0.0), Some(0.25)];
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
            assert_eq!(team.mission.progress(0), None, "nothing is estimated before the flight");
        }
        let start_s = team.mission.flight_start_s().unwrap();
        // The plans are 2 s climbs of 1 m (see `Team::react`); look at mid-flight.
        while team.now_s - start_s < 1.5 {
            team.step(Vec::new());
        }
        let (on_plan, behind) = (team.mission.progress(0).unwrap(), team.mission.progress(1).unwrap());
        let t = team.now_s - start_s;
        assert!((on_plan.mission_time_s - t).abs() < 1e-9);
        // The setpoints lead nothing here (no uplink delay), and arrive every 20 ms: the
        // exact follower is within one setpoint period of its plan, the other 0.25 s more.
        assert!(on_plan.lag_s.abs() <= 0.02 + 1e-3, "{on_plan:?}");
        assert!((behind.lag_s - 0.25).abs() <= 0.02 + 1e-3, "{behind:?}");
        assert!((behind.eta_s - on_plan.eta_s - 0.25).abs() <= 0.02 + 1e-3, "{behind:?} {on_plan:?}");
    }

    #[test]
    fn a_lagging_vehicle_makes_the_team_recoordinate_without_a_setpoint_jump() {
        let mut team = Team::new(2);
        let policy = RecoordinationPolicy { threshold_s: 0.05, min_interval_s: 0.5 };
        team.mission.config.recoordination =
            Some(InFlightCoordination { function: CoordinationFunction::Max, policy });
        team.plan_s = 6.0;
        // Vehicle 2 tracks its setpoints 0.25 s late.
        team.follow_s = vec![Some(0.0), Some(0.25)];
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        let reports = (1..=2)
            .map(|id| CoordinationReport {
                vehicle_id: id,
                theta_s: 6.0,
                feasible: crate::planning::coordination::FeasibleSet { min_s: 1.0, max_s: f64::INFINITY },
                arrival_offset_s: 0.0,
                snap_cost_at_theta: 1.0,
            })
            .collect();
        team.mission.set_coordination(6.0, reports);
        team.run_until_done(60.0);
        let records = team.mission.recoordinations();
        // The lag is found as it builds up (the estimate is smoothed over 0.25 s), so θ*
        // moves in a step or two, and then the ETAs agree: no further re-coordination.
        assert!((1..=3).contains(&records.len()), "{records:?}");
        assert!(records.iter().all(|r| r.vehicles.iter().all(|v| !v.from_measured_state)), "{records:?}");
        // Each plan now ends its vehicle's delay before θ*: vehicle 2's plan 0.25 s before
        // vehicle 1's, so both arrive together (within what is left after the last
        // re-coordination, the threshold, and a setpoint period: the setpoint a vehicle
        // follows is up to one period older than its delay).
        let period_s = 1.0 / MissionConfig::default().setpoint_rate_hz;
        let end_s = |vehicle: usize| team.mission.plan(vehicle).unwrap().total_time_s();
        let arrivals_apart_s = (end_s(1) + 0.25) - end_s(0);
        assert!(arrivals_apart_s.abs() <= policy.threshold_s + period_s, "{arrivals_apart_s}");
        let theta_star_s = records.last().unwrap().theta_star_after_s;
        assert!((end_s(0) - theta_star_s).abs() <= period_s, "{} {theta_star_s}", end_s(0));
        // No setpoint jumps: consecutive setpoints differ by no more than the plans' own
        // motion in one period, their peak speed times 20 ms, plus 1 µm.
        for (vehicle, setpoints) in team.setpoints.iter().enumerate() {
            let period_s = 1.0 / MissionConfig::default().setpoint_rate_hz;
            let motion_m = team.mission.plan(vehicle).unwrap().peaks().max_speed_mps * period_s;
            let largest_m = setpoints
                .windows(2)
                .filter(|pair| pair[1].0 - pair[0].0 < period_s + 1e-3)
                .map(|pair| (pair[1].1.position_m - pair[0].1.position_m).norm())
                .fold(0.0, f64::max);
            assert!(largest_m <= motion_m + 1e-6, "{largest_m} > {motion_m}");
        }
    }

    /// Each vehicle's report before the flight, every θ_i at `theta_s`, for re-coordinating.
    fn reports(n: u8, theta_s: f64) -> Vec<CoordinationReport> {
        (1..=n)
            .map(|id| CoordinationReport {
                vehicle_id: id,
                theta_s,
                feasible: crate::planning::coordination::FeasibleSet { min_s: 1.0, max_s: f64::INFINITY },
                arrival_offset_s: 0.0,
                snap_cost_at_theta: 1.0,
            })
            .collect()
    }

    /// A team of `n` exact followers on `plan_s` climbs, flying, re-coordination on with
    /// `threshold_s`, or off.
    fn flying_team(n: usize, plan_s: f64, recoordination: Option<f64>) -> Team {
        let mut team = Team::new(n);
        team.plan_s = plan_s;
        team.follow_s = vec![Some(0.0); n];
        team.mission.config.recoordination = recoordination.map(|threshold_s| InFlightCoordination {
            function: CoordinationFunction::Max,
            policy: RecoordinationPolicy { threshold_s, min_interval_s: 0.5 },
        });
        team
    }

    fn until_flying(team: &mut Team, theta_s: f64) {
        while !matches!(team.mission.phase(), Phase::Flying { .. }) {
            team.step(Vec::new());
        }
        team.mission.set_coordination(theta_s, reports(team.armed.len() as u8, theta_s));
    }

    /// Setpoints of a vehicle with their mission time.
    fn flown(team: &Team, vehicle: usize) -> Vec<(f64, SetpointEnu)> {
        let start_s = team.mission.flight_start_s().unwrap();
        team.setpoints[vehicle]
            .iter()
            .filter(|(t, _)| *t >= start_s)
            .map(|(t, s)| (t - start_s, *s))
            .collect()
    }

    #[test]
    fn a_held_vehicle_stands_at_its_plan_point_then_flies_the_rest_later() {
        let mut team = flying_team(2, 6.0, None);
        team.mission.set_holds(1, vec![Hold { at_s: 2.0, hold_s: 1.5 }]);
        until_flying(&mut team, 6.0);
        team.run_until_done(60.0);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        // The fake team's plan for vehicle 2: z from 0 to 1 m in 6 s, from (1, 0, 0).
        let plan = line([1.0, 0.0, 0.0], [1.0, 0.0, 1.0], 6.0);
        let held_m = plan.eval(2.0).position_m;
        let mut during = 0;
        for (t, setpoint) in flown(&team, 1) {
            let want = if t < 2.0 {
                plan.eval(t)
            } else if t < 3.5 {
                during += 1;
                assert_eq!(setpoint.velocity_mps, Vector3::zeros(), "at {t}");
                assert_eq!(setpoint.acceleration_mps2, Vector3::zeros(), "at {t}");
                FlatState { position_m: held_m, ..plan.eval(2.0) }
            } else {
                plan.eval(t - 1.5)
            };
            assert!((setpoint.position_m - want.position_m).norm() < 1e-9, "at {t}: {setpoint:?}");
            assert_eq!(setpoint.yaw_rad, want.yaw_rad);
        }
        // 1.5 s of 50 Hz setpoints, give or take one at each end.
        assert!((74..=76).contains(&during), "{during} held setpoints");
        // Vehicle 1 flew its plan as planned; vehicle 2's ends 1.5 s later.
        let other = line([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 6.0);
        for (t, setpoint) in flown(&team, 0) {
            assert!((setpoint.position_m - other.eval(t).position_m).norm() < 1e-9, "at {t}");
        }
        assert!((team.mission.plan(1).unwrap().total_time_s() - 7.5).abs() < 1e-12);
        assert_eq!(team.mission.holds().len(), 1);
        let record = &team.mission.holds()[0];
        assert_eq!((record.vehicle, record.at_s, record.end_s), (1, 2.0, 3.5));
        let said = format!("vehicle 2 held at (1.00, 0.00, {:.2}) from t = 2.00 s to 3.50 s", held_m.z);
        assert!(team.said.contains(&said), "{:?}", team.said);
        assert!(
            team.said.iter().any(|s| s == "vehicle 2 goes on after its hold (t = 3.50 s)"),
            "{:?}",
            team.said
        );
        // Re-coordination off: nobody else waits.
        assert!(team.mission.recoordinations().is_empty());
    }

    #[test]
    fn the_eta_floor_of_a_held_vehicle_is_its_hold_end_plus_the_rest_of_its_plan() {
        use crate::planning::recoordination::held_eta_floor_s;
        assert_eq!(held_eta_floor_s(5.0, 9.3, 3.0), 11.3);
        // Held at (or past) its plan's end, it needs nothing more.
        assert_eq!(held_eta_floor_s(5.0, 3.0, 3.0), 5.0);
        assert_eq!(held_eta_floor_s(5.0, 2.0, 3.0), 5.0);
    }

    #[test]
    fn a_hold_makes_the_team_recoordinate_at_its_start_and_its_end() {
        let mut team = flying_team(2, 8.0, Some(0.05));
        team.mission.set_holds(1, vec![Hold { at_s: 2.0, hold_s: 2.0 }]);
        until_flying(&mut team, 8.0);
        let start_s = team.mission.flight_start_s().unwrap();
        let mut floor_seen = false;
        while team.mission.phase() != &Phase::Done && team.now_s < 60.0 {
            team.step(Vec::new());
            let t = team.now_s - start_s;
            if (2.2..3.9).contains(&t) {
                // Held: its CM's ETA is the hold's end plus the 6 s its plan needs from the
                // held point on.
                let eta_s = team.mission.eta_s(1).unwrap();
                assert!((eta_s - (4.0 + 6.0)).abs() < 1e-9, "at {t}: ETA {eta_s}");
                floor_seen = true;
            }
        }
        assert!(floor_seen);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        let records = team.mission.recoordinations();
        assert_eq!(records.len(), 2, "{records:?}");
        // At the hold's start: θ* moves by the hold, the held vehicle keeps its plan, the
        // other is replanned to arrive 2 s later.
        let start = &records[0];
        assert!(start.reason.contains("hold of vehicle 2"), "{start:?}");
        assert!((start.at_s - 2.0).abs() <= 0.03, "{start:?}");
        assert_eq!(start.theta_star_before_s, 8.0);
        assert!((start.theta_star_after_s - 10.0).abs() <= 0.03, "{start:?}");
        let entry = |record: &RecoordinationRecord, id: u8| {
            record.vehicles.iter().find(|v| v.vehicle_id == id).unwrap().clone()
        };
        assert!(entry(start, 1).replanned && !entry(start, 2).replanned, "{start:?}");
        // At its end: the held vehicle replans from its measured state, to the same θ*.
        let end = &records[1];
        assert!(end.reason.contains("end of the hold of vehicle 2"), "{end:?}");
        assert!((end.switch_s - 4.0).abs() <= 0.03, "{end:?}");
        assert!(end.switch_s < 4.0, "asked for before the hold's end, so that the rest starts there");
        let held = entry(end, 2);
        assert!(held.replanned && held.from_measured_state, "{end:?}");
        // The exact followers are where their plans are: no setpoint jumps at either switch.
        assert!(entry(start, 1).setpoint_step_m < 1e-9 && held.setpoint_step_m < 1e-9, "{records:?}");
        assert!((end.theta_star_after_s - start.theta_star_after_s).abs() <= 0.03, "{end:?}");
        // Both plans end at θ* (the exact followers have no lag), within a setpoint period.
        let theta_star_s = team.mission.theta_star_s().unwrap();
        for vehicle in 0..2 {
            let end_s = team.mission.plan(vehicle).unwrap().total_time_s();
            assert!(
                (end_s - theta_star_s).abs() <= 0.02 + 1e-9,
                "vehicle {vehicle}: {end_s} vs {theta_star_s}"
            );
        }
        // Held at the plan point through the hold, and no setpoint jump at either end: no
        // step larger than the plans' peak speed times a period, plus 1 µm.
        let plan = line([1.0, 0.0, 0.0], [1.0, 0.0, 1.0], 8.0);
        let setpoints = flown(&team, 1);
        for (t, setpoint) in setpoints.iter().filter(|(t, _)| (2.0..4.0).contains(t)) {
            assert!((setpoint.position_m - plan.eval(2.0).position_m).norm() < 1e-9, "at {t}");
            assert_eq!(setpoint.velocity_mps, Vector3::zeros());
        }
        for (vehicle, setpoints) in [(0, flown(&team, 0)), (1, setpoints)] {
            let period_s = 1.0 / MissionConfig::default().setpoint_rate_hz;
            let motion_m = team.mission.plan(vehicle).unwrap().peaks().max_speed_mps * period_s;
            let largest_m = setpoints
                .windows(2)
                .filter(|pair| pair[1].0 - pair[0].0 < period_s + 1e-3)
                .map(|pair| (pair[1].1.position_m - pair[0].1.position_m).norm())
                .fold(0.0, f64::max);
            assert!(largest_m <= motion_m + 1e-6, "vehicle {vehicle}: {largest_m} > {motion_m}");
        }
        assert!(team.said.iter().any(|s| s.contains("re-coordinated") && s.contains("hold of vehicle 2")));
    }

    #[test]
    fn a_lost_vehicle_with_continue_is_left_out_and_the_others_fly_on() {
        // No spread re-coordination (threshold 1 s): vehicle 3, 0.5 s behind, does not
        // raise θ* in flight, but would bound it.
        let mut team = flying_team(3, 6.0, Some(1.0));
        team.follow_s[2] = Some(0.5);
        team.mission.config.on_vehicle_loss = OnVehicleLoss::Continue;
        until_flying(&mut team, 6.0);
        let start_s = team.mission.flight_start_s().unwrap();
        while team.now_s - start_s < 2.0 {
            team.step(Vec::new());
        }
        let eta_3 = team.mission.eta_s(2).unwrap();
        assert!((eta_3 - 6.5).abs() < 0.05, "{eta_3}");
        team.silent[2] = true;
        team.step(vec![Event::Exited { vehicle: 2, status: "signal 9".into() }]);
        let lost_s = team.now_s - start_s;
        assert!(matches!(team.mission.phase(), Phase::Flying { .. }), "{:?}", team.mission.phase());
        team.run_until_done(60.0);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        assert_eq!(team.mission.lost_at_s(2), Some(lost_s));
        assert_eq!(team.mission.losses().len(), 1);
        assert!(team.mission.failure(2).unwrap().contains("vehicle 3 exited (signal 9)"));
        // θ* from the other two only: their ETAs, 6 s, not vehicle 3's 6.5 s.
        let records = team.mission.recoordinations();
        assert_eq!(records.len(), 1, "{records:?}");
        assert!(records[0].reason.contains("vehicle 3 lost"), "{:?}", records[0]);
        let ids: Vec<u8> = records[0].vehicles.iter().map(|v| v.vehicle_id).collect();
        assert_eq!(ids, vec![1, 2]);
        assert!((records[0].theta_star_after_s - 6.0).abs() <= 0.03, "{:?}", records[0]);
        // The others streamed to the end and landed; the lost one got nothing after its loss.
        for vehicle in 0..2 {
            let last = flown(&team, vehicle).last().unwrap().1;
            assert!((last.position_m - Vector3::new(vehicle as f64, 0.0, 1.0)).norm() < 1e-9);
            assert!(team.commands.iter().any(|c| c.1 == vehicle && c.2 == CMD_LAND));
        }
        assert!(flown(&team, 2).iter().all(|(t, _)| *t <= lost_s + 1e-9));
        assert!(!team.commands.iter().any(|c| c.1 == 2 && c.2 == CMD_LAND));
    }

    #[test]
    fn a_silent_vehicle_with_continue_is_lost_and_landed_if_heard_again() {
        let mut team = flying_team(2, 8.0, None);
        team.mission.config.on_vehicle_loss = OnVehicleLoss::Continue;
        until_flying(&mut team, 8.0);
        team.silent[1] = true;
        while team.mission.lost_at_s(1).is_none() {
            team.step(Vec::new());
            assert!(team.now_s < 30.0);
        }
        assert!(
            team.said.iter().any(|s| s.contains("vehicle 2 lost at t = ") && s.contains("the others fly on"))
        );
        // Its link comes back: it is told to land.
        team.silent[1] = false;
        team.step(Vec::new());
        assert!(team.commands.iter().any(|c| c.1 == 1 && c.2 == CMD_LAND));
        team.run_until_done(60.0);
        assert_eq!(team.mission.ending(), Some(Ending::Completed));
        // Re-coordination off: no re-coordination, vehicle 1 flew its plan to the end.
        assert!(team.mission.recoordinations().is_empty());
        assert!((flown(&team, 0).last().unwrap().1.position_m - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-9);
    }

    #[test]
    fn a_vehicle_that_exits_in_flight_aborts_the_mission_by_default() {
        let mut team = flying_team(2, 6.0, Some(0.05));
        until_flying(&mut team, 6.0);
        team.silent[1] = true;
        team.step(vec![Event::Exited { vehicle: 1, status: "signal 9".into() }]);
        assert!(matches!(team.mission.phase(), Phase::Aborting { .. }));
        team.run_until_done(60.0);
        assert!(matches!(team.mission.ending(), Some(Ending::Aborted { failed, .. }) if failed == vec![1]));
        assert_eq!(team.mission.lost_at_s(1), None);
        assert!(team.mission.recoordinations().is_empty());
        assert!(team.commands.iter().any(|c| c.1 == 0 && c.2 == CMD_LAND));
    }

    #[test]
    fn a_failed_plan_ends_the_mission_before_arming() {
        let mut mission = Mission::new(MissionConfig::default(), vec!["vehicle 1".into()], 0.0);
        let events = [
            Event::Heartbeat { vehicle: 0, custom_mode: 0, armed: false },
            Event::LocalFrameKnown { vehicle: 0 },
            Event::Position {
                vehicle: 0,
                position_m: Vector3::zeros(),
                velocity_mps: Vector3::zeros(),
                measured_at_s: 0.0,
            },
        ];
        mission.update(0.1, &events);
        // Unanswered, the limits' read ends after its timeout.
        let actions = mission.update(1.1, &[]);
        assert!(actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })), "{actions:?}");
        assert!(mission.start(Err("too close".into()), 1.1).is_empty());
        assert_eq!(
            mission.ending(),
            Some(Ending::Aborted { reason: "planning failed: too close".into(), failed: vec![] })
        );
    }
}
