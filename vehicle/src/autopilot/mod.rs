//! The autopilot: PX4 flight modes, arming, takeoff, landing, the land detector and the
//! failsafes (offboard loss, low battery, geofence). Pure and synchronous: every call takes
//! the time and an [`Observation`] of the vehicle, and [`Autopilot::update`] turns the
//! state into a [`Demand`] for the tracking controller (TT).
//!
//! Modes (PX4 behaviour with the sticks centred, since no RC exists here):
//! - POSCTL (the boot mode) and AUTO.LOITER: hold the position and heading of entry.
//! - AUTO.TAKEOFF: climb at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above home, then AUTO.LOITER.
//! - AUTO.LAND: hold x/y, descend at MPC_LAND_SPEED, land, auto-disarm after COM_DISARM_LAND.
//! - OFFBOARD: follow the setpoint stream ([`offboard`]), entry only while it is alive.
//! - AUTO.RTL: climb, return home (or to the closest rally point), descend, land ([`rtl`]).
//! - AUTO.LOITER after a DO_REPOSITION: fly to the new hold point ([`navigator`]).
//! - AUTO.MISSION: run the mission set by [`Autopilot::set_mission`] ([`mission_exec`]);
//!   without one: DENIED.
//! - MANUAL, ALTCTL, STABILIZED, ACRO need manual control: TEMPORARILY_REJECTED.
//!   AUTO.READY: DENIED.
//!
//! On the ground and armed, hold modes spin the motors at idle (PX4 will not take off from
//! a centred stick); OFFBOARD and AUTO.TAKEOFF fly whatever their setpoint says.

pub mod mission_exec;
pub mod navigator;
pub mod offboard;
pub mod rtl;

use mavlink::dialects::common::{MavLandedState, MavResult, MavSeverity};
use nalgebra::Vector3;
use rendezvous_common::proto::{LocalSetpoint, Px4Mode};
use rendezvous_common::time::{SimDuration, SimTime};

use crate::control::Setpoint;
use crate::geofence::Geofence;
use crate::params::{FenceAction, OffboardLossAction, Settings};
use mission_exec::{MissionAction, MissionEvent, MissionPlan, MissionRun};
use navigator::{Leg, LegSpeeds, SpeedOverrides};
use offboard::{AttitudeSetpoint, EnuSetpoint, OffboardStream, SenderId};
use rtl::{Rtl, RtlPhase};

/// Continuous ground contact this long means landed (debounces touchdown).
pub const LAND_DETECT_TIME: SimDuration = SimDuration::from_millis(250);
/// [m] Closer to the ground than this and slower than [`LAND_DETECT_SPEED_MPS`] counts as
/// contact: a vehicle balancing its weight on the ground floats a hair above it.
pub const LAND_DETECT_HEIGHT_M: f64 = 0.05;
/// [m/s] Vertical speed below which a vehicle near the ground is landing, not leaving.
pub const LAND_DETECT_SPEED_MPS: f64 = 0.2;
/// [m] Takeoff is complete within this of the target altitude.
pub const TAKEOFF_ACCEPTANCE_M: f64 = 0.1;
/// [m] The highest takeoff altitude above home a command may ask for: MIS_TAKEOFF_ALT's
/// own upper bound. Higher ones (a garbled altitude, 1e30 m) are refused, not flown.
pub const MAX_TAKEOFF_ALTITUDE_M: f64 = 500.0;
/// [s] How far ahead a velocity-only setpoint is checked against the geofence.
pub const FENCE_LOOKAHEAD_S: f64 = 1.0;

/// What the autopilot needs to know about the vehicle, ENU, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub now: SimTime,
    /// [m]
    pub position_m: Vector3<f64>,
    /// [m/s]
    pub velocity_mps: Vector3<f64>,
    /// [rad] ENU heading.
    pub yaw_rad: f64,
    /// Touching the ground (the physics' contact flag).
    pub on_ground: bool,
    /// [m] Height above the ground under the vehicle.
    pub height_above_ground_m: f64,
    /// Every number of the physical state is finite.
    pub state_finite: bool,
    /// Battery charge in [0, 1].
    pub battery_soc: f64,
}

/// What the motors should do. Made and consumed once per step, so the large `Track` is
/// not worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Demand {
    /// Disarmed: stopped.
    Off,
    /// Armed on the ground: idle speed.
    Idle,
    /// Fly the tracking controller to this setpoint.
    Track(Setpoint),
    /// Fly the attitude controller to this attitude and thrust (OFFBOARD attitude targets).
    Attitude(AttitudeSetpoint),
}

/// A command the autopilot would not carry out, with the MAV_RESULT and the reason (which
/// also goes out as a STATUSTEXT).
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub result: MavResult,
    pub reason: String,
}

impl Refusal {
    fn new(result: MavResult, reason: impl Into<String>) -> Self {
        Refusal { result, reason: reason.into() }
    }
}

/// A DO_REPOSITION in the world frame (ENU, SI units); `None` keeps the current value, as a
/// NaN field does on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reposition {
    /// [m] ENU x, y.
    pub xy_m: Option<[f64; 2]>,
    /// [m] ENU z.
    pub z_m: Option<f64>,
    /// [rad] ENU heading.
    pub yaw_rad: Option<f64>,
    /// [m/s] Horizontal speed for this move (param1 > 0); `None`: the cruise speed.
    pub ground_speed_mps: Option<f64>,
}

/// Which speed a DO_CHANGE_SPEED sets (its param1, SPEED_TYPE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedType {
    /// 0 airspeed, 1 ground speed: the horizontal cruise speed of a multicopter.
    Horizontal,
    /// 2: climb speed.
    Climb,
    /// 3: descent speed.
    Descent,
}

/// A STATUSTEXT to send.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    pub severity: MavSeverity,
    pub text: String,
}

/// MAV_LANDED_STATE (EXTENDED_SYS_STATE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandedState {
    OnGround,
    Takeoff,
    InAir,
    Landing,
}

impl LandedState {
    pub fn mav(self) -> MavLandedState {
        match self {
            LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
        }
    }
}

/// Battery warning level, rising only (until the charge comes back above the low level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum BatteryLevel {
    Ok,
    Low,
    Critical,
}

/// The home position: HOME_POSITION, the geofence centre, the takeoff reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    /// [m] ENU.
    pub position_m: Vector3<f64>,
    /// [rad] ENU heading.
    pub yaw_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Hold {
    position_m: Vector3<f64>,
    yaw_rad: f64,
}

impl Hold {
    fn here(obs: &Observation) -> Self {
        Hold { position_m: obs.position_m, yaw_rad: obs.yaw_rad }
    }

    fn setpoint(&self) -> Setpoint {
        Setpoint::hold(self.position_m, self.yaw_rad)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct TakeoffPlan {
    /// [m] Where the climb starts.
    start_m: Vector3<f64>,
    yaw_rad: f64,
    /// [m] ENU z to reach.
    target_z_m: f64,
    started: SimTime,
    /// [m/s]
    speed_mps: f64,
}

impl TakeoffPlan {
    /// A ramp in z at the takeoff speed, velocity feedforward while it climbs.
    fn setpoint(&self, now: SimTime) -> (Setpoint, bool) {
        let dt = now.saturating_since(self.started).as_secs_f64();
        let climb = self.target_z_m - self.start_m.z;
        let (z, vz, done) = if climb <= 0.0 || self.speed_mps * dt >= climb {
            (self.target_z_m, 0.0, true)
        } else {
            (self.start_m.z + self.speed_mps * dt, self.speed_mps, false)
        };
        let sp = Setpoint {
            position_m: [Some(self.start_m.x), Some(self.start_m.y), Some(z)],
            velocity_mps: [Some(0.0), Some(0.0), Some(vz)],
            yaw_rad: Some(self.yaw_rad),
            ..Default::default()
        };
        (sp, done)
    }
}

/// The autopilot state machine. Construct with [`Autopilot::new`]; feed commands through
/// its methods and call [`Autopilot::update`] once per physics step.
#[derive(Debug, Clone)]
pub struct Autopilot {
    mode: Px4Mode,
    armed: bool,
    armed_at: SimTime,
    /// Left the ground since arming (selects COM_DISARM_LAND over COM_DISARM_PRFLT).
    flown_since_arming: bool,
    landed: bool,
    contact_since: Option<SimTime>,
    landed_at: SimTime,
    home: Home,
    /// POSCTL / AUTO.LOITER target; captured lazily when `None`.
    hold: Option<Hold>,
    takeoff: Option<TakeoffPlan>,
    /// [m] above home: the altitude a NAV_TAKEOFF asked for while disarmed, flown on arming.
    takeoff_altitude_m: Option<f64>,
    /// AUTO.RTL in progress; started lazily on its first step in the air.
    rtl: Option<Rtl>,
    /// [m] ENU rally points, where AUTO.RTL may land instead of home.
    rally_points_m: Vec<Vector3<f64>>,
    /// AUTO.LOITER flying to a DO_REPOSITION target, with that move's own speed [m/s].
    reposition: Option<(Leg, Option<f64>)>,
    /// DO_CHANGE_SPEED values, for every auto mode until reset.
    speed_overrides: SpeedOverrides,
    /// The mission AUTO.MISSION runs, with its progress.
    mission: Option<MissionRun>,
    /// AUTO.LAND x/y and heading.
    land: Option<Hold>,
    /// OFFBOARD holding here because setpoints were refused by the geofence.
    fence_hold: Option<Hold>,
    /// A landing failsafe holding in AUTO.LOITER until this time (COM_FAIL_ACT_T).
    failsafe_land_at: Option<SimTime>,
    fence_breached: bool,
    /// The regions of the uploaded FENCE items, on top of the parameter fence.
    geofence: Geofence,
    offboard: OffboardStream,
    battery: BatteryLevel,
    /// The last setpoint refusal announced, so a refused stream gives one STATUSTEXT.
    setpoint_refusal: Option<String>,
    notices: Vec<Notice>,
}

impl Autopilot {
    /// Disarmed in POSCTL; landed if `on_ground`.
    pub fn new(home: Home, on_ground: bool) -> Self {
        Autopilot {
            mode: Px4Mode::Posctl,
            armed: false,
            armed_at: SimTime::ZERO,
            flown_since_arming: false,
            landed: on_ground,
            contact_since: on_ground.then_some(SimTime::ZERO),
            landed_at: SimTime::ZERO,
            home,
            hold: None,
            takeoff: None,
            takeoff_altitude_m: None,
            rtl: None,
            rally_points_m: Vec::new(),
            reposition: None,
            speed_overrides: SpeedOverrides::default(),
            mission: None,
            land: None,
            fence_hold: None,
            failsafe_land_at: None,
            fence_breached: false,
            geofence: Geofence::default(),
            offboard: OffboardStream::new(),
            battery: BatteryLevel::Ok,
            setpoint_refusal: None,
            notices: Vec::new(),
        }
    }

    pub fn mode(&self) -> Px4Mode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The land detector's verdict.
    pub fn landed(&self) -> bool {
        self.landed
    }

    pub fn landed_state(&self) -> LandedState {
        if self.landed {
            LandedState::OnGround
        } else {
            match self.mode {
                Px4Mode::AutoTakeoff => LandedState::Takeoff,
                Px4Mode::AutoLand => LandedState::Landing,
                Px4Mode::AutoRtl if self.rtl_phase() == Some(RtlPhase::Land) => LandedState::Landing,
                Px4Mode::AutoMission if self.mission.as_ref().is_some_and(MissionRun::landing) => {
                    LandedState::Landing
                }
                _ => LandedState::InAir,
            }
        }
    }

    pub fn home(&self) -> &Home {
        &self.home
    }

    pub fn set_home(&mut self, home: Home) {
        self.home = home;
    }

    /// Where AUTO.RTL is, while it flies.
    pub fn rtl_phase(&self) -> Option<RtlPhase> {
        self.rtl.as_ref().filter(|_| self.mode == Px4Mode::AutoRtl).map(Rtl::phase)
    }

    /// The current DO_CHANGE_SPEED values (`None`: the parameter's).
    pub fn speed_overrides(&self) -> SpeedOverrides {
        self.speed_overrides
    }

    /// A mission for AUTO.MISSION (an empty plan clears it); it starts at its first item.
    pub fn set_mission(&mut self, plan: MissionPlan) {
        self.mission = (!plan.steps.is_empty()).then(|| MissionRun::new(plan));
    }

    /// The mission, if one is set: its current item and progress.
    pub fn mission(&self) -> Option<&MissionRun> {
        self.mission.as_ref()
    }

    /// MISSION_CURRENT and MISSION_ITEM_REACHED events since the last call.
    pub fn drain_mission_events(&mut self) -> Vec<MissionEvent> {
        self.mission.as_mut().map(MissionRun::drain_events).unwrap_or_default()
    }

    /// MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: item `seq` becomes the current one.
    pub fn set_mission_current(&mut self, seq: u16) -> Result<(), Refusal> {
        let refusal = match self.mission.as_mut() {
            None => Refusal::new(MavResult::MAV_RESULT_DENIED, "Mission current denied: no mission"),
            Some(m) => {
                if m.set_current(seq) {
                    return Ok(());
                }
                Refusal::new(
                    MavResult::MAV_RESULT_DENIED,
                    format!("Mission current denied: item {seq} of {} does not exist", m.count()),
                )
            }
        };
        Err(self.refuse(MavSeverity::MAV_SEVERITY_WARNING, refusal))
    }

    /// Rally points [m, ENU]: AUTO.RTL goes to the closest of them and home.
    pub fn set_rally_points_enu(&mut self, points_m: Vec<Vector3<f64>>) {
        self.rally_points_m = points_m;
    }

    pub fn battery_level(&self) -> BatteryLevel {
        self.battery
    }

    pub fn offboard(&self) -> &OffboardStream {
        &self.offboard
    }

    /// OFFBOARD is holding because the geofence refused setpoints.
    pub fn fence_holding(&self) -> bool {
        self.fence_hold.is_some()
    }

    /// STATUSTEXTs produced since the last call.
    pub fn drain_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    fn notify(&mut self, severity: MavSeverity, text: impl Into<String>) {
        self.notices.push(Notice { severity, text: text.into() });
    }

    fn refuse(&mut self, severity: MavSeverity, refusal: Refusal) -> Refusal {
        self.notify(severity, refusal.reason.clone());
        refusal
    }

    /// Why arming would be refused now (`None`: it would not). `force` (param2 = 21196)
    /// skips every check but a broken state.
    pub fn arming_refusal(&self, obs: &Observation, s: &Settings, force: bool) -> Option<Refusal> {
        use MavResult::*;
        if !obs.state_finite {
            return Some(Refusal::new(MAV_RESULT_DENIED, "Arming denied: vehicle state invalid"));
        }
        if force {
            return None;
        }
        if !self.landed && !self.armed {
            return Some(Refusal::new(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: vehicle not landed"));
        }
        if obs.battery_soc < s.battery_critical {
            return Some(Refusal::new(MAV_RESULT_DENIED, "Arming denied: battery critically low"));
        }
        if self.mode == Px4Mode::Offboard && !self.offboard.ready_for_entry(obs.now) {
            return Some(Refusal::new(
                MAV_RESULT_TEMPORARILY_REJECTED,
                "Arming denied: no offboard setpoints",
            ));
        }
        None
    }

    /// SYS_STATUS PREARM_CHECK health: arming would be accepted (docs/interop.md item 4).
    pub fn prearm_ok(&self, obs: &Observation, s: &Settings) -> bool {
        self.arming_refusal(obs, s, false).is_none()
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM with param1 = 1.
    pub fn arm(&mut self, obs: &Observation, s: &Settings, force: bool) -> Result<(), Refusal> {
        if self.armed {
            return Ok(());
        }
        if let Some(r) = self.arming_refusal(obs, s, force) {
            return Err(self.refuse(MavSeverity::MAV_SEVERITY_CRITICAL, r));
        }
        self.armed = true;
        self.armed_at = obs.now;
        self.landed_at = obs.now;
        self.flown_since_arming = !self.landed;
        self.hold = None;
        self.land = None;
        if self.mode == Px4Mode::AutoTakeoff {
            self.takeoff = Some(self.plan_takeoff(obs, s, self.takeoff_altitude_m));
        }
        self.notify(MavSeverity::MAV_SEVERITY_INFO, "Armed by external command");
        Ok(())
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM with param1 = 0. In the air only with `force`.
    pub fn disarm(&mut self, obs: &Observation, force: bool) -> Result<(), Refusal> {
        let _ = obs;
        if !self.armed {
            return Ok(());
        }
        if !self.landed && !force {
            return Err(self.refuse(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                Refusal::new(MavResult::MAV_RESULT_TEMPORARILY_REJECTED, "Disarming denied: not landed"),
            ));
        }
        self.disarm_now("Disarmed by external command");
        Ok(())
    }

    fn disarm_now(&mut self, why: &str) {
        self.armed = false;
        self.takeoff = None;
        self.rtl = None;
        self.reposition = None;
        self.speed_overrides = SpeedOverrides::default();
        self.notify(MavSeverity::MAV_SEVERITY_INFO, why);
    }

    /// MAV_CMD_DO_SET_MODE to `mode`.
    pub fn set_mode(&mut self, obs: &Observation, s: &Settings, mode: Px4Mode) -> Result<(), Refusal> {
        use MavResult::*;
        use Px4Mode::*;
        if mode == self.mode {
            return Ok(());
        }
        let refusal = match mode {
            Posctl | AutoLoiter | AutoLand | AutoTakeoff | AutoRtl => None,
            AutoMission if self.mission.is_some() => None,
            Offboard if self.offboard.ready_for_entry(obs.now) => None,
            Offboard => {
                Some(Refusal::new(MAV_RESULT_TEMPORARILY_REJECTED, "OFFBOARD denied: no setpoints at 2 Hz"))
            }
            Manual | Altctl | Stabilized | Acro => Some(Refusal::new(
                MAV_RESULT_TEMPORARILY_REJECTED,
                format!("{} denied: no manual control input", mode.name()),
            )),
            AutoMission => Some(Refusal::new(MAV_RESULT_DENIED, "AUTO.MISSION denied: no mission")),
            AutoReady => Some(Refusal::new(MAV_RESULT_DENIED, format!("{} not supported", mode.name()))),
        };
        if let Some(r) = refusal {
            return Err(self.refuse(MavSeverity::MAV_SEVERITY_WARNING, r));
        }
        // A finished mission selected again runs from its start.
        if let Some(m) = self.mission.as_mut().filter(|m| mode == AutoMission && m.finished()) {
            m.set_current(0);
        }
        self.enter(mode, obs, s);
        Ok(())
    }

    fn enter(&mut self, mode: Px4Mode, obs: &Observation, s: &Settings) {
        self.mode = mode;
        // Any mode change (a user's, or the failsafe's own) ends a delayed failsafe.
        self.failsafe_land_at = None;
        self.hold = None;
        self.land = None;
        self.fence_hold = None;
        self.takeoff = None;
        self.takeoff_altitude_m = None;
        self.rtl = None;
        self.reposition = None;
        // Leaving or entering AUTO.MISSION: the current item starts again on resumption.
        if let Some(m) = self.mission.as_mut() {
            m.pause();
        }
        if mode == Px4Mode::AutoTakeoff && self.armed {
            self.takeoff = Some(self.plan_takeoff(obs, s, None));
        }
    }

    fn plan_takeoff(&self, obs: &Observation, s: &Settings, altitude_m: Option<f64>) -> TakeoffPlan {
        let mut altitude = altitude_m.unwrap_or(s.takeoff_altitude_m).max(s.takeoff_altitude_m);
        if let Some(h) = s.fence_height_m {
            altitude = altitude.min(h);
        }
        TakeoffPlan {
            start_m: obs.position_m,
            yaw_rad: obs.yaw_rad,
            // Already higher (a takeoff command in flight): hold the altitude, as PX4 does.
            target_z_m: (self.home.position_m.z + altitude).max(obs.position_m.z),
            started: obs.now,
            speed_mps: s.takeoff_speed_mps,
        }
    }

    /// MAV_CMD_NAV_TAKEOFF: `altitude_m` [m] above home if the command gave one (PX4 never
    /// takes off lower than MIS_TAKEOFF_ALT), otherwise MIS_TAKEOFF_ALT. Disarmed on the
    /// ground it selects AUTO.TAKEOFF and keeps the altitude for the climb that arming starts,
    /// as PX4 does (QGroundControl's Takeoff sends the command first, then arms).
    pub fn takeoff(
        &mut self,
        obs: &Observation,
        s: &Settings,
        altitude_m: Option<f64>,
    ) -> Result<(), Refusal> {
        if !self.armed && !self.landed {
            return Err(self.refuse(
                MavSeverity::MAV_SEVERITY_WARNING,
                Refusal::new(
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    "Takeoff denied: disarmed and not landed",
                ),
            ));
        }
        if let Some(a) = altitude_m.filter(|a| !(a.is_finite() && *a <= MAX_TAKEOFF_ALTITUDE_M)) {
            return Err(self.refuse(
                MavSeverity::MAV_SEVERITY_WARNING,
                Refusal::new(
                    MavResult::MAV_RESULT_DENIED,
                    format!("Takeoff denied: {a:.0} m above home is beyond {MAX_TAKEOFF_ALTITUDE_M:.0} m"),
                ),
            ));
        }
        self.enter(Px4Mode::AutoTakeoff, obs, s);
        if self.armed {
            self.takeoff = Some(self.plan_takeoff(obs, s, altitude_m));
        } else {
            self.takeoff_altitude_m = altitude_m;
        }
        Ok(())
    }

    /// MAV_CMD_NAV_LAND: AUTO.LAND where the vehicle is.
    pub fn land(&mut self, obs: &Observation, s: &Settings) -> Result<(), Refusal> {
        if self.mode != Px4Mode::AutoLand {
            self.enter(Px4Mode::AutoLand, obs, s);
        }
        Ok(())
    }

    /// MAV_CMD_DO_REPOSITION (with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE): AUTO.LOITER at the
    /// new point, flown there along a [`Leg`]. A field left `None` keeps the current target's
    /// (the hold point, or where the vehicle is); all of them `None` is a pause: stop where
    /// braking at MPC_ACC_HOR ends. Refused on the ground: there is no flight to redirect.
    pub fn reposition(&mut self, obs: &Observation, s: &Settings, r: &Reposition) -> Result<(), Refusal> {
        if self.landed || !self.armed {
            return Err(self.refuse(
                MavSeverity::MAV_SEVERITY_WARNING,
                Refusal::new(MavResult::MAV_RESULT_TEMPORARILY_REJECTED, "Reposition denied: not flying"),
            ));
        }
        let pause = r.xy_m.is_none() && r.z_m.is_none() && r.yaw_rad.is_none();
        let (base, base_yaw) = match (self.mode, self.reposition, self.hold) {
            (Px4Mode::AutoLoiter, Some((leg, _)), _) => (leg.target_m(), leg.yaw_rad()),
            (Px4Mode::AutoLoiter | Px4Mode::Posctl, None, Some(h)) => (h.position_m, h.yaw_rad),
            _ => (obs.position_m, obs.yaw_rad),
        };
        let target = if pause {
            // Where a stop at MPC_ACC_HOR from the current velocity ends, at this altitude.
            let v = obs.velocity_mps.xy();
            let stop = obs.position_m.xy() + v * (v.norm() / (2.0 * s.nav.accel_xy_mps2));
            Vector3::new(stop.x, stop.y, obs.position_m.z)
        } else {
            let [x, y] = r.xy_m.unwrap_or([base.x, base.y]);
            Vector3::new(x, y, r.z_m.unwrap_or(base.z))
        };
        let yaw = if pause { obs.yaw_rad } else { r.yaw_rad.unwrap_or(base_yaw) };
        if !target.iter().all(|v| v.is_finite()) || !yaw.is_finite() {
            return Err(self.refuse(
                MavSeverity::MAV_SEVERITY_WARNING,
                Refusal::new(MavResult::MAV_RESULT_DENIED, "Reposition denied: position not finite"),
            ));
        }
        if self.mode != Px4Mode::AutoLoiter {
            self.enter(Px4Mode::AutoLoiter, obs, s);
        }
        let speed = r.ground_speed_mps.filter(|v| v.is_finite() && *v > 0.0);
        self.reposition = Some((Leg::redirect(obs.position_m, obs.velocity_mps, target, yaw), speed));
        Ok(())
    }

    /// MAV_CMD_DO_CHANGE_SPEED: `speed_mps` [m/s] for `kind`, a non-positive or non-finite
    /// one (−1) back to the parameter's, as PX4 does. Every auto mode flies it from the next
    /// step on, and it stays until changed again or the vehicle disarms.
    pub fn change_speed(&mut self, kind: SpeedType, speed_mps: f64) {
        let value = Some(speed_mps).filter(|v| v.is_finite() && *v > 0.0);
        match kind {
            SpeedType::Horizontal => self.speed_overrides.horizontal_mps = value,
            SpeedType::Climb => self.speed_overrides.climb_mps = value,
            SpeedType::Descent => self.speed_overrides.descent_mps = value,
        }
    }

    fn leg_speeds(&self, s: &Settings) -> LegSpeeds {
        self.speed_overrides.speeds(&s.nav)
    }

    /// Home or the closest rally point, horizontally, as PX4's RTL_TYPE 0 picks.
    fn return_destination(&self, obs: &Observation) -> Vector3<f64> {
        let d = |p: &Vector3<f64>| (p.xy() - obs.position_m.xy()).norm();
        self.rally_points_m
            .iter()
            .copied()
            .fold(self.home.position_m, |best, p| if d(&p) < d(&best) { p } else { best })
    }

    /// A valid SET_POSITION_TARGET_LOCAL_NED addressed to us. `Err` carries the refusal,
    /// already announced once.
    pub fn on_setpoint(
        &mut self,
        obs: &Observation,
        s: &Settings,
        sp: &LocalSetpoint,
        sender: SenderId,
        sender_time_ms: u32,
    ) -> Result<(), String> {
        let enu = EnuSetpoint::from_local(sp, &obs.position_m, obs.yaw_rad);
        self.on_enu_setpoint(obs, s, enu, sender, sender_time_ms)
    }

    /// A setpoint already in the world frame (from SET_POSITION_TARGET_LOCAL_NED or
    /// _GLOBAL_INT): checked, then offered to the OFFBOARD stream as one of it.
    pub fn on_enu_setpoint(
        &mut self,
        obs: &Observation,
        s: &Settings,
        enu: EnuSetpoint,
        sender: SenderId,
        sender_time_ms: u32,
    ) -> Result<(), String> {
        if let Some(e) = enu.range_error() {
            return Err(self.refuse_setpoint(format!("Setpoint refused: {e}")));
        }
        if s.fence_action != FenceAction::Off
            && let Some(p) = enu.predicted_position_m(&obs.position_m, FENCE_LOOKAHEAD_S)
            && self.outside_fence(&p, s)
        {
            self.offboard.heard(obs.now);
            if self.mode == Px4Mode::Offboard && self.fence_hold.is_none() {
                self.fence_hold = Some(Hold::here(obs));
            }
            return Err(self.refuse_setpoint("Geofence: setpoint outside, holding".to_owned()));
        }
        if self.offboard.offer(obs.now, enu, sender, sender_time_ms) == offboard::Arrival::Applied {
            self.fence_hold = None;
            self.setpoint_refusal = None;
        }
        Ok(())
    }

    /// A valid SET_ATTITUDE_TARGET addressed to us, in the world frame.
    pub fn on_attitude_setpoint(
        &mut self,
        obs: &Observation,
        attitude: AttitudeSetpoint,
        sender: SenderId,
        sender_time_ms: u32,
    ) {
        if self.offboard.offer_attitude(obs.now, attitude, sender, sender_time_ms)
            == offboard::Arrival::Applied
        {
            self.setpoint_refusal = None;
        }
    }

    /// Announces a setpoint refusal, once per distinct reason in a row; returns the reason.
    pub fn refuse_setpoint(&mut self, reason: String) -> String {
        if self.setpoint_refusal.as_deref() != Some(reason.as_str()) {
            self.notify(MavSeverity::MAV_SEVERITY_WARNING, reason.clone());
            self.setpoint_refusal = Some(reason.clone());
        }
        reason
    }

    /// Replaces the regions of the FENCE items (enforced with GF_ACTION like the rest).
    pub fn set_geofence(&mut self, geofence: Geofence) {
        self.geofence = geofence;
    }

    fn outside_fence(&self, p: &Vector3<f64>, s: &Settings) -> bool {
        let d = p - self.home.position_m;
        s.fence_radius_m.is_some_and(|r| d.xy().norm() > r)
            || s.fence_height_m.is_some_and(|h| d.z > h)
            || self.geofence.breached(p)
    }

    /// One step: land detector, auto-disarm, failsafes, takeoff progress; then the demand.
    pub fn update(&mut self, obs: &Observation, s: &Settings) -> Demand {
        let now = obs.now;
        self.detect_landing(obs);
        self.auto_disarm(now, s);
        self.check_offboard_loss(obs, s);
        self.check_failsafe_delay(obs, s);
        self.check_battery(obs, s);
        self.check_fence(obs, s);
        if !self.armed {
            return Demand::Off;
        }
        match self.mode {
            Px4Mode::Offboard => {
                if let Some(h) = self.fence_hold {
                    return Demand::Track(h.setpoint());
                }
                if let Some(attitude) = self.offboard.attitude() {
                    return Demand::Attitude(*attitude);
                }
                match self.offboard.setpoint_at(now, s.offboard_loss_timeout_s) {
                    Some(sp) => Demand::Track(sp),
                    None => Demand::Track(self.hold_here(obs).setpoint()),
                }
            }
            Px4Mode::AutoTakeoff => {
                let plan = *self.takeoff.get_or_insert_with(|| TakeoffPlan {
                    start_m: obs.position_m,
                    yaw_rad: obs.yaw_rad,
                    target_z_m: obs.position_m.z,
                    started: now,
                    speed_mps: s.takeoff_speed_mps,
                });
                let (sp, ramp_done) = plan.setpoint(now);
                if ramp_done && (obs.position_m.z - plan.target_z_m).abs() < TAKEOFF_ACCEPTANCE_M {
                    self.enter(Px4Mode::AutoLoiter, obs, s);
                    self.hold = Some(Hold {
                        position_m: Vector3::new(plan.start_m.x, plan.start_m.y, plan.target_z_m),
                        yaw_rad: plan.yaw_rad,
                    });
                }
                Demand::Track(sp)
            }
            Px4Mode::AutoRtl => {
                if self.landed {
                    return Demand::Idle;
                }
                let destination = self.return_destination(obs);
                let speeds = self.leg_speeds(s);
                let rtl = self.rtl.get_or_insert_with(|| {
                    Rtl::start(obs.position_m, obs.velocity_mps, obs.yaw_rad, destination, &s.nav)
                });
                Demand::Track(rtl.step(now, &obs.position_m, &speeds, &s.nav, s.land_speed_mps))
            }
            Px4Mode::AutoMission if self.mission.is_some() => self.fly_mission(obs, s),
            Px4Mode::AutoLoiter if self.reposition.is_some() && !self.landed => {
                let mut speeds = self.leg_speeds(s);
                let Some((leg, speed)) = self.reposition.as_mut() else { return Demand::Idle };
                if let Some(v) = speed {
                    speeds.horizontal_mps = v.min(s.nav.max_speed_xy_mps);
                }
                Demand::Track(leg.step(now, &speeds, &s.nav))
            }
            Px4Mode::AutoLand => {
                if self.landed {
                    return Demand::Idle;
                }
                let l = *self.land.get_or_insert_with(|| Hold::here(obs));
                Demand::Track(Setpoint {
                    position_m: [Some(l.position_m.x), Some(l.position_m.y), None],
                    velocity_mps: [Some(0.0), Some(0.0), Some(-s.land_speed_mps)],
                    yaw_rad: Some(l.yaw_rad),
                    ..Default::default()
                })
            }
            _ => {
                if self.landed {
                    return Demand::Idle;
                }
                Demand::Track(self.hold_here(obs).setpoint())
            }
        }
    }

    fn fly_mission(&mut self, obs: &Observation, s: &Settings) -> Demand {
        let vehicle = mission_exec::Vehicle {
            position_m: obs.position_m,
            velocity_mps: obs.velocity_mps,
            yaw_rad: obs.yaw_rad,
            landed: self.landed,
            takeoff_z_m: self.home.position_m.z + s.takeoff_altitude_m,
        };
        let mut speeds = self.speed_overrides;
        let Some(action) = self.mission.as_mut().map(|m| m.step(obs.now, &vehicle, &mut speeds, &s.nav))
        else {
            return Demand::Idle;
        };
        self.speed_overrides = speeds;
        match action {
            MissionAction::Fly(sp) => Demand::Track(sp),
            MissionAction::Land { .. } if self.landed => Demand::Idle,
            MissionAction::Land { xy_m: [x, y], yaw_rad } => Demand::Track(Setpoint {
                position_m: [Some(x), Some(y), None],
                velocity_mps: [Some(0.0), Some(0.0), Some(-s.land_speed_mps)],
                yaw_rad: Some(yaw_rad),
                ..Default::default()
            }),
            MissionAction::Return => {
                self.enter(Px4Mode::AutoRtl, obs, s);
                Demand::Track(self.hold_here(obs).setpoint())
            }
            MissionAction::Finished { hold_m, yaw_rad } => {
                self.notify(MavSeverity::MAV_SEVERITY_INFO, "Mission finished, loitering");
                self.enter(Px4Mode::AutoLoiter, obs, s);
                let hold = Hold { position_m: hold_m, yaw_rad };
                self.hold = Some(hold);
                Demand::Track(hold.setpoint())
            }
        }
    }

    fn hold_here(&mut self, obs: &Observation) -> Hold {
        *self.hold.get_or_insert_with(|| Hold::here(obs))
    }

    fn detect_landing(&mut self, obs: &Observation) {
        let near_ground = obs.on_ground
            || (obs.height_above_ground_m < LAND_DETECT_HEIGHT_M
                && obs.velocity_mps.z.abs() < LAND_DETECT_SPEED_MPS);
        if near_ground {
            self.contact_since.get_or_insert(obs.now);
        } else {
            self.contact_since = None;
        }
        if self.landed {
            if !near_ground {
                self.landed = false;
                if self.armed {
                    self.flown_since_arming = true;
                }
            }
        } else if self.contact_since.is_some_and(|t| obs.now.saturating_since(t) >= LAND_DETECT_TIME) {
            self.landed = true;
            self.landed_at = obs.now;
            // A landed vehicle holds nothing from the flight.
            self.hold = None;
            self.fence_hold = None;
            self.reposition = None;
        }
    }

    fn auto_disarm(&mut self, now: SimTime, s: &Settings) {
        if !(self.armed && self.landed) {
            return;
        }
        let (timeout, why) = if self.flown_since_arming {
            (s.disarm_after_landing_s, "Disarmed after landing")
        } else {
            (s.disarm_preflight_s, "Disarmed: no takeoff after arming")
        };
        // Takeoff modes are about to leave the ground: the preflight timeout still applies.
        let since = self.landed_at.max(self.armed_at);
        if timeout.is_some_and(|t| now.saturating_since(since).as_secs_f64() >= t) {
            self.disarm_now(why);
        }
    }

    fn check_offboard_loss(&mut self, obs: &Observation, s: &Settings) {
        if self.mode != Px4Mode::Offboard || !self.offboard.lost(obs.now, s.offboard_loss_timeout_s) {
            return;
        }
        let warn = MavSeverity::MAV_SEVERITY_WARNING;
        match s.offboard_loss_action {
            OffboardLossAction::PositionHold => {
                self.notify(warn, "Offboard lost: position hold (POSCTL)");
                self.enter(Px4Mode::Posctl, obs, s);
            }
            OffboardLossAction::Hold => {
                self.notify(warn, "Offboard lost: hold (AUTO.LOITER)");
                self.enter(Px4Mode::AutoLoiter, obs, s);
            }
            OffboardLossAction::Return => {
                self.notify(warn, "Offboard lost: return (AUTO.RTL)");
                self.enter(Px4Mode::AutoRtl, obs, s);
            }
            OffboardLossAction::Land => self.land_by_failsafe("Offboard lost", obs, s),
            OffboardLossAction::DisarmWhenLanded if self.landed => {
                self.notify(warn, "Offboard lost: disarming");
                if self.armed {
                    self.disarm_now("Disarmed by offboard loss");
                }
                self.enter(Px4Mode::Posctl, obs, s);
            }
            OffboardLossAction::DisarmWhenLanded => {
                self.land_by_failsafe("Offboard lost, disarm when landed", obs, s)
            }
        }
    }

    /// Lands now, or, with COM_FAIL_ACT_T, holds that long first, as PX4 does, so that an
    /// operator (or a restarted ground) can take over before the vehicle comes down.
    fn land_by_failsafe(&mut self, why: &str, obs: &Observation, s: &Settings) {
        let warn = MavSeverity::MAV_SEVERITY_WARNING;
        if s.failsafe_delay_s > 0.0 && !self.landed {
            self.notify(warn, format!("{why}: hold, landing in {:.1} s", s.failsafe_delay_s));
            self.enter(Px4Mode::AutoLoiter, obs, s);
            self.failsafe_land_at = Some(obs.now + SimDuration::from_secs_f64(s.failsafe_delay_s));
        } else {
            self.notify(warn, format!("{why}: landing"));
            self.enter(Px4Mode::AutoLand, obs, s);
        }
    }

    fn check_failsafe_delay(&mut self, obs: &Observation, s: &Settings) {
        let Some(land_at) = self.failsafe_land_at else { return };
        if !self.armed {
            self.failsafe_land_at = None;
        } else if obs.now >= land_at {
            self.notify(MavSeverity::MAV_SEVERITY_WARNING, "Failsafe: landing");
            self.enter(Px4Mode::AutoLand, obs, s);
        }
    }

    fn check_battery(&mut self, obs: &Observation, s: &Settings) {
        let soc = obs.battery_soc;
        let level = if soc < s.battery_critical {
            BatteryLevel::Critical
        } else if soc < s.battery_low {
            BatteryLevel::Low
        } else {
            BatteryLevel::Ok
        };
        if level <= self.battery {
            // Only a recharge (a test hook) lowers the level; no announcement then.
            if level < self.battery {
                self.battery = level;
            }
            return;
        }
        self.battery = level;
        match level {
            BatteryLevel::Low => self.notify(MavSeverity::MAV_SEVERITY_WARNING, "Low battery level"),
            BatteryLevel::Critical => {
                let flying = self.armed && !self.landed;
                if s.return_on_critical_battery && flying {
                    self.notify(MavSeverity::MAV_SEVERITY_CRITICAL, "Critical battery level: returning");
                    if !matches!(self.mode, Px4Mode::AutoRtl | Px4Mode::AutoLand) {
                        self.enter(Px4Mode::AutoRtl, obs, s);
                    }
                } else if s.land_on_critical_battery && flying {
                    self.notify(MavSeverity::MAV_SEVERITY_CRITICAL, "Critical battery level: landing");
                    if self.mode != Px4Mode::AutoLand {
                        self.enter(Px4Mode::AutoLand, obs, s);
                    }
                } else {
                    self.notify(MavSeverity::MAV_SEVERITY_CRITICAL, "Critical battery level");
                }
            }
            BatteryLevel::Ok => {}
        }
    }

    fn check_fence(&mut self, obs: &Observation, s: &Settings) {
        if s.fence_action == FenceAction::Off || !self.armed || self.landed {
            self.fence_breached = false;
            return;
        }
        let outside = self.outside_fence(&obs.position_m, s);
        if outside && !self.fence_breached {
            let warn = MavSeverity::MAV_SEVERITY_WARNING;
            match s.fence_action {
                FenceAction::Off => {}
                FenceAction::Warn => {
                    self.notify(warn, "Geofence breached");
                    if self.mode == Px4Mode::Offboard && self.fence_hold.is_none() {
                        self.fence_hold = Some(Hold::here(obs));
                    }
                }
                FenceAction::Hold => {
                    self.notify(warn, "Geofence breached: holding");
                    self.enter(Px4Mode::AutoLoiter, obs, s);
                }
                FenceAction::Land => {
                    self.notify(warn, "Geofence breached: landing");
                    self.enter(Px4Mode::AutoLand, obs, s);
                }
                FenceAction::Return => {
                    self.notify(warn, "Geofence breached: returning");
                    self.enter(Px4Mode::AutoRtl, obs, s);
                }
            }
        }
        self.fence_breached = outside;
    }
}

#[cfg(test)]
mod tests;
