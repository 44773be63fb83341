//! The AUTO.MISSION executor, as PX4's navigator runs a multicopter mission
//! (`mission.cpp`, `mission_block.cpp`): items in order, each navigation item flown as a
//! [`Leg`] from where the last one left the setpoint, reached within its acceptance radius
//! (param2, 0: NAV_ACC_RAD) and NAV_MC_ALT_RAD, held for its hold time, then the next.
//! DO_CHANGE_SPEED acts at once, DO_JUMP repeats (PX4's counting: repeat count N jumps N
//! times, then the mission goes on), NAV_RETURN_TO_LAUNCH hands over to AUTO.RTL. At the
//! end the vehicle holds at the last position (AUTO.LOITER), or stays down after a landing.
//! Pure: the time and the vehicle state come in as arguments.
//!
//! Positions are read into the world frame once, when the mission is set
//! ([`MissionPlan::from_items`]), relative altitudes against home at that time.

use mavlink::dialects::common::{
    MISSION_CURRENT_DATA, MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MavMessage, MissionState,
};
use nalgebra::Vector3;
use rendezvous_common::frames::yaw_ned_to_enu;
use rendezvous_common::time::{SimDuration, SimTime};

use super::navigator::{Leg, LegSpeeds, NavSettings, SpeedOverrides};
use super::{Autopilot, SpeedType};
use crate::control::Setpoint;
use crate::nav_commands::item_position_enu;
use crate::telemetry::GeoOrigin;
use rendezvous_common::proto::Px4Mode;

/// MAV_CMD numbers the executor knows.
mod mav_cmd {
    pub const NAV_WAYPOINT: u16 = 16;
    pub const NAV_LOITER_UNLIM: u16 = 17;
    pub const NAV_LOITER_TIME: u16 = 19;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const DO_JUMP: u16 = 177;
    pub const DO_CHANGE_SPEED: u16 = 178;
}

/// One mission item, read into the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// NAV_WAYPOINT: fly to `position_m` (`None`: an unset position, stay), hold `hold_s`.
    Waypoint {
        position_m: Option<Vector3<f64>>,
        hold_s: f64,
        acceptance_m: Option<f64>,
        yaw_rad: Option<f64>,
    },
    /// NAV_TAKEOFF: climb straight up to ENU z `altitude_z_m` (`None`: MIS_TAKEOFF_ALT).
    Takeoff { altitude_z_m: Option<f64> },
    /// NAV_LAND: fly to `xy_m` (`None`: here) at the current altitude, then land.
    Land { xy_m: Option<[f64; 2]> },
    /// NAV_LOITER_TIME: fly there, hold `time_s`.
    LoiterTime { position_m: Option<Vector3<f64>>, time_s: f64 },
    /// NAV_LOITER_UNLIM: fly there, hold until told otherwise.
    LoiterUnlimited { position_m: Option<Vector3<f64>> },
    /// NAV_RETURN_TO_LAUNCH: AUTO.RTL.
    ReturnToLaunch,
    /// DO_CHANGE_SPEED.
    ChangeSpeed { kind: SpeedType, speed_mps: f64 },
    /// DO_JUMP to item `target_seq`, `repeat` times.
    Jump { target_seq: u16, repeat: u16 },
    /// A command the executor does not run (PX4 would refuse it at upload): skipped.
    Unsupported(u16),
}

/// The items of a mission in the world frame, in sequence order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionPlan {
    pub steps: Vec<Step>,
}

impl MissionPlan {
    /// Reads uploaded items (their order is their sequence) against the world `origin` and
    /// home's ENU z `home_z_m` [m].
    pub fn from_items(items: &[MISSION_ITEM_INT_DATA], origin: &GeoOrigin, home_z_m: f64) -> Self {
        let steps = items.iter().map(|i| Self::step(i, origin, home_z_m)).collect();
        MissionPlan { steps }
    }

    fn step(i: &MISSION_ITEM_INT_DATA, origin: &GeoOrigin, home_z_m: f64) -> Step {
        let finite = |v: f32| Some(f64::from(v)).filter(|v| v.is_finite());
        let position = item_position_enu(i, origin, home_z_m);
        let yaw = finite(i.param4).map(|deg| yaw_ned_to_enu(deg.to_radians()));
        let seconds = |v: f32| finite(v).unwrap_or(0.0).clamp(0.0, 1e6);
        match i.command as u16 {
            mav_cmd::NAV_WAYPOINT => Step::Waypoint {
                position_m: position,
                hold_s: seconds(i.param1),
                acceptance_m: finite(i.param2).filter(|r| *r > 0.0),
                yaw_rad: yaw,
            },
            mav_cmd::NAV_TAKEOFF => Step::Takeoff { altitude_z_m: position.map(|p| p.z) },
            mav_cmd::NAV_LAND => Step::Land { xy_m: position.map(|p| [p.x, p.y]) },
            mav_cmd::NAV_LOITER_TIME => Step::LoiterTime { position_m: position, time_s: seconds(i.param1) },
            mav_cmd::NAV_LOITER_UNLIM => Step::LoiterUnlimited { position_m: position },
            mav_cmd::NAV_RETURN_TO_LAUNCH => Step::ReturnToLaunch,
            mav_cmd::DO_CHANGE_SPEED => {
                let kind = match i.param1 {
                    2.0 => SpeedType::Climb,
                    3.0 => SpeedType::Descent,
                    _ => SpeedType::Horizontal,
                };
                Step::ChangeSpeed { kind, speed_mps: f64::from(i.param2) }
            }
            mav_cmd::DO_JUMP => {
                let whole =
                    |v: f32| if v.is_finite() && v >= 0.0 { v.min(f32::from(u16::MAX)) as u16 } else { 0 };
                Step::Jump { target_seq: whole(i.param1), repeat: whole(i.param2) }
            }
            other => Step::Unsupported(other),
        }
    }
}

/// What the executor reports, for MISSION_CURRENT and MISSION_ITEM_REACHED.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionEvent {
    /// Item `seq` is now the current one.
    Current(u16),
    /// Item `seq` is done.
    Reached(u16),
}

/// What the autopilot is to do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MissionAction {
    /// Track this setpoint.
    Fly(Setpoint),
    /// Land at `xy_m` [m], heading `yaw_rad` (descend at MPC_LAND_SPEED; idle once landed).
    Land { xy_m: [f64; 2], yaw_rad: f64 },
    /// Switch to AUTO.RTL.
    Return,
    /// The mission is over: hold here in AUTO.LOITER.
    Finished { hold_m: Vector3<f64>, yaw_rad: f64 },
}

/// The vehicle as the executor needs it, ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// [m]
    pub position_m: Vector3<f64>,
    /// [m/s]
    pub velocity_mps: Vector3<f64>,
    /// [rad]
    pub yaw_rad: f64,
    pub landed: bool,
    /// [m] ENU z of MIS_TAKEOFF_ALT above home.
    pub takeoff_z_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Progress {
    leg: Leg,
    /// When the vehicle came within the acceptance radius.
    arrived_at: Option<SimTime>,
    /// NAV_LAND: over the landing point, coming down.
    landing: bool,
}

/// A mission being run: the plan, the current item and the DO_JUMP counters.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionRun {
    plan: MissionPlan,
    current: usize,
    jumps_done: Vec<u16>,
    progress: Option<Progress>,
    /// The leg of the last navigation item, where the next one starts.
    last_leg: Option<Leg>,
    /// The last navigation item was a landing that touched down.
    landed_by_mission: bool,
    events: Vec<MissionEvent>,
}

impl MissionRun {
    pub fn new(plan: MissionPlan) -> Self {
        let n = plan.steps.len();
        MissionRun {
            plan,
            current: 0,
            jumps_done: vec![0; n],
            progress: None,
            last_leg: None,
            landed_by_mission: false,
            events: vec![MissionEvent::Current(0)],
        }
    }

    /// Number of items.
    pub fn count(&self) -> usize {
        self.plan.steps.len()
    }

    /// The current item's sequence number (the last item's once finished, as PX4 keeps it).
    pub fn current_seq(&self) -> u16 {
        self.current.min(self.count().saturating_sub(1)).min(usize::from(u16::MAX)) as u16
    }

    pub fn finished(&self) -> bool {
        self.current >= self.count()
    }

    /// A landing item is coming down (EXTENDED_SYS_STATE shows LANDING).
    pub fn landing(&self) -> bool {
        self.progress.is_some_and(|p| p.landing)
    }

    /// Events since the last call.
    pub fn drain_events(&mut self) -> Vec<MissionEvent> {
        std::mem::take(&mut self.events)
    }

    /// MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: `seq` becomes current, flown from where
    /// the vehicle is; `false` (and nothing changed) if there is no such item.
    pub fn set_current(&mut self, seq: u16) -> bool {
        if usize::from(seq) >= self.count() {
            return false;
        }
        self.current = usize::from(seq);
        self.progress = None;
        self.last_leg = None;
        self.landed_by_mission = false;
        self.jumps_done.iter_mut().for_each(|j| *j = 0);
        self.events.push(MissionEvent::Current(seq));
        true
    }

    /// Leaving AUTO.MISSION (a pause): the current item starts afresh on resumption, from
    /// wherever the vehicle is then.
    pub fn pause(&mut self) {
        self.progress = None;
        self.last_leg = None;
    }

    fn advance(&mut self) {
        self.current += 1;
        self.progress = None;
        if self.current < self.count() {
            self.events.push(MissionEvent::Current(self.current_seq()));
        }
    }

    fn reached(&mut self) {
        self.events.push(MissionEvent::Reached(self.current_seq()));
    }

    /// One step: runs the DO items due, flies the current navigation item, and runs the DO
    /// items after it at once if it was done (so a DO item is never current for a step).
    pub fn step(
        &mut self,
        now: SimTime,
        v: &Vehicle,
        speeds: &mut SpeedOverrides,
        nav: &NavSettings,
    ) -> MissionAction {
        if let Some(a) = self.run_do_items(speeds) {
            return a;
        }
        let Some(step) = self.plan.steps.get(self.current).copied() else {
            return self.finished_action(v);
        };
        let action = self.fly(now, step, v, &speeds.speeds(nav), nav);
        self.run_do_items(speeds).unwrap_or(action)
    }

    /// The DO items from the current one on, up to the next navigation item; `Some` if one
    /// of them hands over to another mode.
    fn run_do_items(&mut self, speeds: &mut SpeedOverrides) -> Option<MissionAction> {
        // DO items take no time; bounded so that a DO_JUMP loop cannot spin within a step.
        for _ in 0..=self.count() {
            let Some(step) = self.plan.steps.get(self.current).copied() else { break };
            match step {
                Step::ChangeSpeed { kind, speed_mps } => {
                    let value = Some(speed_mps).filter(|s| s.is_finite() && *s > 0.0);
                    match kind {
                        SpeedType::Horizontal => speeds.horizontal_mps = value,
                        SpeedType::Climb => speeds.climb_mps = value,
                        SpeedType::Descent => speeds.descent_mps = value,
                    }
                    self.reached();
                    self.advance();
                }
                Step::Jump { target_seq, repeat } => {
                    let i = self.current;
                    if self.jumps_done[i] < repeat && usize::from(target_seq) < self.count() {
                        self.jumps_done[i] += 1;
                        self.current = usize::from(target_seq);
                        self.progress = None;
                        self.events.push(MissionEvent::Current(target_seq));
                    } else {
                        self.advance();
                    }
                }
                Step::Unsupported(_) => self.advance(),
                Step::ReturnToLaunch => {
                    self.reached();
                    self.advance();
                    return Some(MissionAction::Return);
                }
                _ => break,
            }
        }
        None
    }

    fn finished_action(&self, v: &Vehicle) -> MissionAction {
        match self.last_leg {
            Some(leg) if self.landed_by_mission => {
                MissionAction::Land { xy_m: [leg.target_m().x, leg.target_m().y], yaw_rad: leg.yaw_rad() }
            }
            Some(leg) => MissionAction::Finished { hold_m: leg.target_m(), yaw_rad: leg.yaw_rad() },
            None => MissionAction::Finished { hold_m: v.position_m, yaw_rad: v.yaw_rad },
        }
    }

    fn target(step: &Step, v: &Vehicle, from_m: &Vector3<f64>) -> (Vector3<f64>, Option<f64>) {
        let or_here = |p: Option<Vector3<f64>>| p.unwrap_or(*from_m);
        match *step {
            Step::Waypoint { position_m, yaw_rad, .. } => (or_here(position_m), yaw_rad),
            Step::Takeoff { altitude_z_m } => {
                (Vector3::new(from_m.x, from_m.y, altitude_z_m.unwrap_or(v.takeoff_z_m)), None)
            }
            Step::Land { xy_m } => {
                let [x, y] = xy_m.unwrap_or([from_m.x, from_m.y]);
                (Vector3::new(x, y, from_m.z), None)
            }
            Step::LoiterTime { position_m, .. } | Step::LoiterUnlimited { position_m } => {
                (or_here(position_m), None)
            }
            _ => (*from_m, None),
        }
    }

    fn fly(
        &mut self,
        now: SimTime,
        step: Step,
        v: &Vehicle,
        speeds: &LegSpeeds,
        nav: &NavSettings,
    ) -> MissionAction {
        let last_leg = self.last_leg;
        let progress = self.progress.get_or_insert_with(|| {
            let (from, velocity, yaw) = match last_leg {
                Some(l) => (l.position_m(), l.velocity_mps(), l.yaw_rad()),
                None => (v.position_m, v.velocity_mps, v.yaw_rad),
            };
            let (target, item_yaw) = Self::target(&step, v, &from);
            Progress {
                leg: Leg::redirect(from, velocity, target, item_yaw.unwrap_or(yaw)),
                arrived_at: None,
                landing: false,
            }
        });
        let sp = progress.leg.step(now, speeds, nav);
        let leg = progress.leg;
        if let Step::Land { .. } = step {
            if !progress.landing && leg.done() {
                progress.landing = true;
            }
            if !progress.landing {
                return MissionAction::Fly(sp);
            }
            if v.landed {
                self.last_leg = Some(leg);
                self.landed_by_mission = true;
                self.reached();
                self.advance();
            }
            let t = leg.target_m();
            return MissionAction::Land { xy_m: [t.x, t.y], yaw_rad: leg.yaw_rad() };
        }
        let (radius, hold_s) = match step {
            Step::Waypoint { acceptance_m, hold_s, .. } => {
                (acceptance_m.unwrap_or(nav.acceptance_radius_m), Some(hold_s))
            }
            // A takeoff is reached by its altitude alone.
            Step::Takeoff { .. } => (f64::INFINITY, Some(0.0)),
            Step::LoiterTime { time_s, .. } => (nav.acceptance_radius_m, Some(time_s)),
            _ => (nav.acceptance_radius_m, None),
        };
        if progress.arrived_at.is_none() && leg.within(&v.position_m, radius, nav.altitude_acceptance_m) {
            progress.arrived_at = Some(now);
        }
        let done = match (progress.arrived_at, hold_s) {
            (Some(t), Some(hold)) => now.saturating_since(t) >= SimDuration::from_secs_f64(hold),
            _ => false,
        };
        if done {
            self.last_leg = Some(leg);
            self.landed_by_mission = false;
            self.reached();
            self.advance();
        }
        MissionAction::Fly(sp)
    }
}

/// MISSION_CURRENT's default stream rate [Hz] on every link, as PX4 sends it; it is also
/// sent at once on a change.
pub const MISSION_CURRENT_RATE_HZ: f64 = 1.0;

/// Turns the executor's progress into MISSION_ITEM_REACHED and, on a change of the current
/// item, MISSION_CURRENT.
#[derive(Debug, Clone, Default)]
pub struct MissionReport;

impl MissionReport {
    /// What to send now: MISSION_ITEM_REACHED for each item done, MISSION_CURRENT if the
    /// current item changed.
    pub fn events(&mut self, ap: &mut Autopilot) -> Vec<MavMessage> {
        let mut out = Vec::new();
        let mut changed = false;
        for e in ap.drain_mission_events() {
            match e {
                MissionEvent::Reached(seq) => {
                    out.push(MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }))
                }
                MissionEvent::Current(_) => changed = true,
            }
        }
        if changed {
            out.extend(mission_current(ap));
        }
        out
    }
}

/// MISSION_CURRENT for the mission set, if any (the stream's and REQUEST_MESSAGE's message).
pub fn mission_current(ap: &Autopilot) -> Option<MavMessage> {
    let m = ap.mission()?;
    let in_mission = ap.mode() == Px4Mode::AutoMission;
    let state = if m.finished() {
        MissionState::MISSION_STATE_COMPLETE
    } else if in_mission {
        MissionState::MISSION_STATE_ACTIVE
    } else if m.current_seq() == 0 {
        MissionState::MISSION_STATE_NOT_STARTED
    } else {
        MissionState::MISSION_STATE_PAUSED
    };
    Some(MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq: m.current_seq(),
        total: m.count().min(usize::from(u16::MAX)) as u16,
        mission_state: state,
        // 1: in mission mode, 2: suspended.
        mission_mode: if in_mission { 1 } else { 2 },
        ..MISSION_CURRENT_DATA::DEFAULT
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nav() -> NavSettings {
        super::super::navigator::test_settings()
    }

    fn wp(x: f64, y: f64, z: f64, hold_s: f64) -> Step {
        Step::Waypoint {
            position_m: Some(Vector3::new(x, y, z)),
            hold_s,
            acceptance_m: Some(0.5),
            yaw_rad: None,
        }
    }

    /// Runs the mission with a vehicle that sits on its setpoint (a perfect tracker) and
    /// lands at once, 1 ms steps, for `secs`; returns the events with their times [s].
    fn run(
        m: &mut MissionRun,
        secs: f64,
        speeds: &mut SpeedOverrides,
    ) -> (Vec<(f64, MissionEvent)>, MissionAction) {
        let n = nav();
        let mut v = Vehicle {
            position_m: Vector3::new(0.0, 0.0, 5.0),
            velocity_mps: Vector3::zeros(),
            yaw_rad: 0.0,
            landed: false,
            takeoff_z_m: 2.5,
        };
        let mut now = SimTime::ZERO;
        let mut events = Vec::new();
        let mut last = MissionAction::Return;
        while now.as_secs_f64() < secs {
            last = m.step(now, &v, speeds, &n);
            events.extend(m.drain_events().into_iter().map(|e| (now.as_secs_f64(), e)));
            match last {
                MissionAction::Fly(sp) => {
                    v.position_m = Vector3::from(sp.position_m.map(Option::unwrap));
                    v.velocity_mps = Vector3::from(sp.velocity_mps.map(Option::unwrap));
                }
                MissionAction::Land { xy_m, .. } => {
                    v.position_m = Vector3::new(xy_m[0], xy_m[1], 0.0);
                    v.landed = true;
                }
                _ => {}
            }
            now += SimDuration::from_millis(1);
        }
        (events, last)
    }

    fn reached(events: &[(f64, MissionEvent)]) -> Vec<u16> {
        events
            .iter()
            .filter_map(|(_, e)| match e {
                MissionEvent::Reached(s) => Some(*s),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn waypoints_in_order_with_their_hold_times_then_a_hold_at_the_last() {
        // 0 → (12, 0, 5), hold 2 s → (12, 9, 5) → end.
        let mut m =
            MissionRun::new(MissionPlan { steps: vec![wp(12.0, 0.0, 5.0, 2.0), wp(12.0, 9.0, 5.0, 0.0)] });
        let (events, last) = run(&mut m, 30.0, &mut SpeedOverrides::default());
        assert_eq!(reached(&events), [0, 1]);
        let at = |e: MissionEvent| events.iter().find(|(_, x)| *x == e).unwrap().0;
        // 12 m at 3 m/s with 1 s ramps each end: 5 s; within 0.5 m from 4.42 s (the braking
        // curve's last half metre takes sqrt(2·0.5/3) = 0.577 s), then 2 s of hold.
        let first = at(MissionEvent::Reached(0));
        assert!((first - (5.0 - (1.0f64 / 3.0).sqrt() + 2.0)).abs() < 0.01, "{first}");
        assert_eq!(events[0].1, MissionEvent::Current(0));
        assert!(events.iter().any(|(_, e)| *e == MissionEvent::Current(1)));
        assert!(m.finished());
        match last {
            MissionAction::Finished { hold_m, .. } => assert_eq!(hold_m, Vector3::new(12.0, 9.0, 5.0)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn do_jump_repeats_as_px4_counts_and_speed_changes_apply() {
        // 0: wp A, 1: wp B, 2: jump to 0 twice, 3: speed 1.5, 4: wp C.
        let steps = vec![
            wp(3.0, 0.0, 5.0, 0.0),
            wp(0.0, 0.0, 5.0, 0.0),
            Step::Jump { target_seq: 0, repeat: 2 },
            Step::ChangeSpeed { kind: SpeedType::Horizontal, speed_mps: 1.5 },
            wp(0.0, 10.0, 5.0, 0.0),
        ];
        let mut m = MissionRun::new(MissionPlan { steps });
        let mut speeds = SpeedOverrides::default();
        let (events, _) = run(&mut m, 60.0, &mut speeds);
        // A, B three times (the first pass and two jumps), the speed change, C.
        assert_eq!(reached(&events), [0, 1, 0, 1, 0, 1, 3, 4]);
        assert_eq!(speeds.horizontal_mps, Some(1.5));
        assert!(m.finished());
    }

    #[test]
    fn set_current_pause_resume_and_the_closing_landing() {
        let steps = vec![
            Step::Takeoff { altitude_z_m: Some(6.0) },
            wp(20.0, 0.0, 6.0, 0.0),
            Step::LoiterTime { position_m: Some(Vector3::new(20.0, 5.0, 6.0)), time_s: 1.0 },
            Step::Land { xy_m: Some([20.0, 5.0]) },
        ];
        let mut m = MissionRun::new(MissionPlan { steps });
        assert!(!m.set_current(4), "no item 4");
        assert!(m.set_current(1));
        let (events, _) = run(&mut m, 2.0, &mut SpeedOverrides::default());
        assert_eq!(events[1].1, MissionEvent::Current(1), "{events:?}");
        assert!(reached(&events).is_empty(), "the takeoff was skipped, the waypoint not yet reached");
        // A pause and a resume start the current item again, from where the vehicle is.
        m.pause();
        let (events, last) = run(&mut m, 40.0, &mut SpeedOverrides::default());
        assert_eq!(reached(&events), [1, 2, 3]);
        match last {
            MissionAction::Land { xy_m, .. } => {
                assert_eq!(xy_m, [20.0, 5.0], "landed at the land item's point")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    #[allow(deprecated)] // MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, as clients still send it
    fn items_are_read_as_px4_reads_them() {
        let origin = GeoOrigin::default();
        let (lat, lon, _) = origin.to_geodetic(&Vector3::new(10.0, 20.0, 0.0));
        use mavlink::dialects::common::MavCmd;
        let item = |command: MavCmd, p: [f32; 4], z: f32| MISSION_ITEM_INT_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z,
            command,
            frame: mavlink::dialects::common::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let plan = MissionPlan::from_items(
            &[
                item(MavCmd::MAV_CMD_NAV_WAYPOINT, [3.0, 0.0, 0.0, 90.0], 7.0),
                item(MavCmd::MAV_CMD_NAV_WAYPOINT, [f32::NAN, 2.0, 0.0, f32::NAN], 7.0),
                item(MavCmd::MAV_CMD_DO_JUMP, [0.0, 3.0, 0.0, 0.0], 0.0),
                item(MavCmd::MAV_CMD_DO_CHANGE_SPEED, [1.0, 4.0, -1.0, 0.0], 0.0),
            ],
            &origin,
            1.0,
        );
        let Step::Waypoint { position_m: Some(p), hold_s, acceptance_m, yaw_rad } = plan.steps[0] else {
            panic!()
        };
        assert!((p - Vector3::new(10.0, 20.0, 8.0)).norm() < 0.02, "{p:?}");
        assert_eq!((hold_s, acceptance_m), (3.0, None), "param2 0: NAV_ACC_RAD");
        assert!(yaw_rad.unwrap().abs() < 1e-9, "90° NED is east, 0 ENU");
        let Step::Waypoint { hold_s, acceptance_m, yaw_rad, .. } = plan.steps[1] else { panic!() };
        assert_eq!((hold_s, acceptance_m, yaw_rad), (0.0, Some(2.0), None));
        assert_eq!(plan.steps[2], Step::Jump { target_seq: 0, repeat: 3 });
        assert_eq!(plan.steps[3], Step::ChangeSpeed { kind: SpeedType::Horizontal, speed_mps: 4.0 });
    }
}
