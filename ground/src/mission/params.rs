//! Before planning, each vehicle's CM learns its limits: the seven PX4 parameters of
//! [`LimitParam`], read by name (PARAM_REQUEST_READ, `param_index` −1) and re-asked while
//! unanswered, until every vehicle has answered all seven or the read timeout passes; what
//! is missing then is planned with the model's default, and said so. When the ground
//! attached to vehicles already running, the scenario's `params` for each are set first
//! (read for the parameter's type, PARAM_SET, read back): a vehicle that does not confirm a
//! value fails the mission before anybody arms. Pure: answers and the mission clock in,
//! requests out.

use rendezvous_common::limits::LimitParam;

/// Timings of the exchange, in mission-clock seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamTimings {
    /// An unanswered read or set is sent again after this long. [s]
    pub resend_s: f64,
    /// Reading the limits stops this long after the first request; the rest are defaults. [s]
    pub read_timeout_s: f64,
    /// Sends of one parameter's read (for its type) and then of its PARAM_SET before the
    /// vehicle counts as failed.
    pub set_attempts: u32,
}

impl Default for ParamTimings {
    fn default() -> Self {
        // Four tries within the second: through 20 % loss each way a try fails 36 % of the
        // time, so a limit is still missing after four 1.7 % of the time, and then planned
        // at the model's default (and said so), never waited for.
        ParamTimings { resend_s: 0.25, read_timeout_s: 1.0, set_attempts: 8 }
    }
}

/// What to send to a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamRequest {
    /// PARAM_REQUEST_READ by name.
    Read { vehicle: usize, name: String },
    /// PARAM_SET, as an INT32 (bytewise) or a REAL32.
    Set { vehicle: usize, name: String, value: f64, integer: bool },
}

/// Where the exchange is, after a step.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamStep {
    /// Still waiting; send these.
    Waiting(Vec<ParamRequest>),
    /// Every vehicle is done.
    Done,
    /// A vehicle did not confirm a value it was to be set to: (vehicle, why).
    Failed(usize, String),
}

#[derive(Debug, Clone, PartialEq)]
enum SetState {
    /// Reading it first, for its type.
    Reading,
    /// PARAM_SET sent, waiting for the value to read back.
    Setting {
        integer: bool,
    },
    Confirmed,
}

#[derive(Debug, Clone, PartialEq)]
struct ToSet {
    name: String,
    value: f64,
    state: SetState,
    sent_s: Option<f64>,
    attempts: u32,
    /// The value it last read back after a PARAM_SET, if any.
    read_back: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
struct VehicleParams {
    name: String,
    sets: Vec<ToSet>,
    /// `reported[i]` for `LimitParam::ALL[i]`, in PX4's units.
    reported: [Option<f64>; 7],
}

/// The team's parameter exchange.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamExchange {
    timings: ParamTimings,
    vehicles: Vec<VehicleParams>,
    /// When the limits were first asked for, and last asked for. [s]
    reading: Option<(f64, f64)>,
}

/// Whether a value read back is the one set: PARAM_VALUE carries a float32.
fn same_value(a: f64, b: f64) -> bool {
    (a as f32) == (b as f32)
}

impl ParamExchange {
    /// `names` say which vehicle is which in messages.
    pub fn new(timings: ParamTimings, names: Vec<String>) -> Self {
        let vehicles = names
            .into_iter()
            .map(|name| VehicleParams { name, sets: Vec::new(), reported: [None; 7] })
            .collect();
        ParamExchange { timings, vehicles, reading: None }
    }

    /// Parameters to set on `vehicle` before its limits are read (attached vehicles).
    pub fn set_first(&mut self, vehicle: usize, params: Vec<(String, f64)>) {
        if let Some(v) = self.vehicles.get_mut(vehicle) {
            v.sets = params
                .into_iter()
                .map(|(name, value)| ToSet {
                    name,
                    value,
                    state: SetState::Reading,
                    sent_s: None,
                    attempts: 0,
                    read_back: None,
                })
                .collect();
        }
    }

    /// Whether any vehicle has parameters to set.
    pub fn has_sets(&self) -> bool {
        self.vehicles.iter().any(|v| !v.sets.is_empty())
    }

    /// A PARAM_VALUE from `vehicle`: `value` decoded by its type (`integer`: INT32).
    pub fn on_param(&mut self, vehicle: usize, name: &str, value: f64, integer: bool) {
        let Some(v) = self.vehicles.get_mut(vehicle) else { return };
        if !value.is_finite() {
            return;
        }
        if let Some(param) = LimitParam::from_name(name) {
            v.reported[LimitParam::ALL.iter().position(|p| *p == param).unwrap_or(0)] = Some(value);
        }
        for set in v.sets.iter_mut().filter(|s| s.name == name) {
            match set.state {
                SetState::Reading => {
                    set.state = SetState::Setting { integer };
                    // Send the PARAM_SET at the next step, as a first attempt.
                    set.sent_s = None;
                    set.attempts = 0;
                }
                SetState::Setting { .. } => {
                    set.read_back = Some(value);
                    // A different value may be a late answer to the read: resent until the
                    // attempts run out.
                    if same_value(value, set.value) {
                        set.state = SetState::Confirmed;
                    }
                }
                SetState::Confirmed => {}
            }
        }
    }

    /// The parameter sets, at `now_s`: reads for the type, then PARAM_SET, each resent
    /// while unanswered.
    pub fn setting_step(&mut self, now_s: f64) -> ParamStep {
        let timings = self.timings;
        let mut requests = Vec::new();
        for (vehicle, v) in self.vehicles.iter_mut().enumerate() {
            for set in v.sets.iter_mut() {
                if set.state == SetState::Confirmed {
                    continue;
                }
                if set.sent_s.is_some_and(|sent_s| now_s - sent_s < timings.resend_s) {
                    continue;
                }
                if set.attempts >= timings.set_attempts {
                    let why = match (&set.state, set.read_back) {
                        (SetState::Reading, _) => format!(
                            "{} did not answer a read of {} ({} attempts): cannot set it to {}",
                            v.name, set.name, set.attempts, set.value
                        ),
                        (_, Some(back)) => format!(
                            "{} reads back {} = {back} after PARAM_SET to {} ({} attempts)",
                            v.name, set.name, set.value, set.attempts
                        ),
                        _ => format!(
                            "{} did not confirm PARAM_SET {} = {} ({} attempts)",
                            v.name, set.name, set.value, set.attempts
                        ),
                    };
                    return ParamStep::Failed(vehicle, why);
                }
                set.sent_s = Some(now_s);
                set.attempts += 1;
                requests.push(match set.state {
                    SetState::Setting { integer } => {
                        ParamRequest::Set { vehicle, name: set.name.clone(), value: set.value, integer }
                    }
                    _ => ParamRequest::Read { vehicle, name: set.name.clone() },
                });
            }
        }
        let done = self.vehicles.iter().all(|v| v.sets.iter().all(|s| s.state == SetState::Confirmed));
        if done { ParamStep::Done } else { ParamStep::Waiting(requests) }
    }

    /// Reading the limits, at `now_s`: every unanswered one asked for again each resend
    /// period, until all are in or the read timeout passes.
    pub fn reading_step(&mut self, now_s: f64) -> ParamStep {
        let (first_s, last_s) = *self.reading.get_or_insert((now_s, f64::NEG_INFINITY));
        let complete = self.vehicles.iter().all(|v| v.reported.iter().all(Option::is_some));
        if complete || now_s - first_s >= self.timings.read_timeout_s {
            return ParamStep::Done;
        }
        if now_s - last_s < self.timings.resend_s {
            return ParamStep::Waiting(Vec::new());
        }
        self.reading = Some((first_s, now_s));
        let mut requests = Vec::new();
        for (vehicle, v) in self.vehicles.iter().enumerate() {
            for (param, reported) in LimitParam::ALL.iter().zip(&v.reported) {
                if reported.is_none() {
                    requests.push(ParamRequest::Read { vehicle, name: param.name().to_owned() });
                }
            }
        }
        ParamStep::Waiting(requests)
    }

    /// What `vehicle` reported of the seven limits, in [`LimitParam::ALL`] order.
    pub fn reported(&self, vehicle: usize) -> [Option<f64>; 7] {
        self.vehicles.get(vehicle).map_or([None; 7], |v| v.reported)
    }

    /// One line for each limit a vehicle did not report (or reported out of PX4's range),
    /// naming the default planned with instead.
    pub fn fallbacks(&self) -> Vec<String> {
        let timeout_s = self.timings.read_timeout_s;
        let mut lines = Vec::new();
        for v in &self.vehicles {
            for (param, reported) in LimitParam::ALL.iter().zip(&v.reported) {
                let default = format!("the model's {:.1} {}", param.default_value(), param.unit());
                match reported {
                    None => lines.push(format!(
                        "{} did not report {param} within {timeout_s} s: planning with {default}",
                        v.name
                    )),
                    Some(value) if !param.accepts(*value) => lines.push(format!(
                        "{} reported {param} = {value}, outside PX4's range: planning with {default}",
                        v.name
                    )),
                    Some(_) => {}
                }
            }
        }
        lines
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::flight::{Action, Ending, Event, Mission, MissionConfig, Phase};
    use nalgebra::Vector3;

    /// A HEARTBEAT, a known local frame and a position from each of `n` vehicles.
    fn connected(n: usize) -> Vec<Event> {
        (0..n)
            .flat_map(|vehicle| {
                [
                    Event::Heartbeat { vehicle, custom_mode: 0, armed: false },
                    Event::LocalFrameKnown { vehicle },
                    Event::Position {
                        vehicle,
                        position_m: Vector3::new(vehicle as f64, 0.0, 0.0),
                        velocity_mps: Vector3::zeros(),
                        measured_at_s: 0.0,
                    },
                ]
            })
            .collect()
    }

    fn mission(n: usize) -> Mission {
        Mission::new(MissionConfig::default(), names(n), 0.0)
    }

    #[test]
    fn the_mission_reads_every_vehicles_limits_before_it_plans() {
        let mut m = mission(2);
        let actions = m.update(0.1, &connected(2));
        let asked: Vec<(usize, &str)> = actions
            .iter()
            .filter_map(|a| match a {
                Action::ParamRead { vehicle, name } => Some((*vehicle, name.as_str())),
                _ => None,
            })
            .collect();
        assert_eq!(asked.len(), 14, "{actions:?}");
        assert!(asked.contains(&(1, "MPC_TILTMAX_AIR")));
        assert!(!actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })));
        assert_eq!(m.phase(), &Phase::ReadingLimits);
        let mut answers = Vec::new();
        for vehicle in 0..2 {
            for p in LimitParam::ALL {
                let value = if vehicle == 0 && p == LimitParam::ZVelMaxUp { 0.25 } else { p.default_value() };
                answers.push(Event::Param { vehicle, name: p.name().into(), value, integer: false });
            }
        }
        let actions = m.update(0.15, &answers);
        assert!(actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })), "{actions:?}");
        assert!(!actions.iter().any(|a| matches!(a, Action::Say(_))), "no fallback to tell: {actions:?}");
        assert_eq!(m.reported_limits(0)[1], Some(0.25));
        assert_eq!(m.reported_limits(1)[1], Some(2.0));
    }

    #[test]
    fn a_limit_not_reported_within_a_second_is_planned_at_the_models_default_and_said() {
        let mut m = mission(2);
        m.update(0.1, &connected(2));
        let answers: Vec<Event> = (0..2)
            .flat_map(|vehicle| {
                LimitParam::ALL.into_iter().filter(move |p| vehicle == 0 || *p != LimitParam::AccHor).map(
                    move |p| Event::Param {
                        vehicle,
                        name: p.name().into(),
                        value: p.default_value(),
                        integer: false,
                    },
                )
            })
            .collect();
        let actions = m.update(0.2, &answers);
        assert!(!actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })));
        let actions = m.update(1.05, &[]);
        assert!(!actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })), "before the second is up");
        let actions = m.update(1.1, &[]);
        let said: Vec<&str> = actions
            .iter()
            .filter_map(|a| if let Action::Say(t) = a { Some(t.as_str()) } else { None })
            .collect();
        assert_eq!(
            said,
            ["vehicle 2 did not report MPC_ACC_HOR within 1 s: planning with the model's 3.0 m/s²"]
        );
        assert!(actions.iter().any(|a| matches!(a, Action::PlanFrom { .. })));
    }

    #[test]
    fn a_param_an_attached_vehicle_does_not_take_fails_the_mission_before_arming() {
        let mut m = mission(2);
        m.set_params_first(0, vec![("MPC_Z_VEL_MAX_UP".into(), 0.25)]);
        let mut now_s = 0.1;
        let mut events = connected(2);
        let mut sets = 0;
        while m.phase() != &Phase::Done {
            let actions = m.update(now_s, &events);
            events = connected(2);
            for action in actions {
                match action {
                    Action::Command { .. } => panic!("nothing is commanded before the params are set"),
                    // The vehicle keeps its old value, as PX4 does for a value it refuses.
                    Action::ParamRead { vehicle, name } | Action::ParamSet { vehicle, name, .. } => {
                        sets += 1;
                        events.push(Event::Param { vehicle, name, value: 2.0, integer: false });
                    }
                    _ => {}
                }
            }
            now_s += 0.05;
            assert!(now_s < 10.0, "never ended");
        }
        assert!(sets >= 9, "a read and eight sets: {sets}");
        match m.ending() {
            Some(Ending::Aborted { reason, failed }) => {
                assert_eq!(failed, vec![0]);
                assert!(
                    reason.starts_with("vehicle 1 reads back MPC_Z_VEL_MAX_UP = 2 after PARAM_SET to 0.25"),
                    "{reason}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    fn names(n: usize) -> Vec<String> {
        (1..=n).map(|i| format!("vehicle {i}")).collect()
    }

    fn reads(step: &ParamStep) -> Vec<(usize, String)> {
        match step {
            ParamStep::Waiting(requests) => requests
                .iter()
                .filter_map(|r| match r {
                    ParamRequest::Read { vehicle, name } => Some((*vehicle, name.clone())),
                    ParamRequest::Set { .. } => None,
                })
                .collect(),
            _ => Vec::new(),
        }
    }

    #[test]
    fn every_limit_is_asked_for_and_the_answers_kept() {
        let mut exchange = ParamExchange::new(ParamTimings::default(), names(2));
        let first = exchange.reading_step(0.0);
        assert_eq!(reads(&first).len(), 14, "{first:?}");
        for vehicle in 0..2 {
            for p in LimitParam::ALL {
                let value = if p == LimitParam::ZVelMaxUp && vehicle == 0 { 0.25 } else { p.default_value() };
                exchange.on_param(vehicle, p.name(), value, false);
            }
        }
        assert_eq!(exchange.reading_step(0.05), ParamStep::Done);
        assert_eq!(exchange.reported(0)[1], Some(0.25));
        assert!(exchange.fallbacks().is_empty());
    }

    #[test]
    fn unanswered_limits_are_asked_again_then_fall_back_to_the_models_and_are_named() {
        let mut exchange = ParamExchange::new(ParamTimings::default(), names(2));
        exchange.reading_step(0.0);
        for vehicle in 0..2 {
            for p in LimitParam::ALL.into_iter().filter(|p| vehicle == 0 || *p != LimitParam::AccHor) {
                exchange.on_param(vehicle, p.name(), p.default_value(), false);
            }
        }
        // Only what is missing is asked again, once per resend period.
        assert_eq!(reads(&exchange.reading_step(0.1)), vec![]);
        assert_eq!(reads(&exchange.reading_step(0.25)), vec![(1, "MPC_ACC_HOR".to_owned())]);
        assert_eq!(reads(&exchange.reading_step(0.3)), vec![]);
        assert_eq!(reads(&exchange.reading_step(0.5)), vec![(1, "MPC_ACC_HOR".to_owned())]);
        assert_eq!(exchange.reading_step(1.0), ParamStep::Done, "1 s after asking");
        assert_eq!(exchange.reported(1)[3], None);
        assert_eq!(
            exchange.fallbacks(),
            vec!["vehicle 2 did not report MPC_ACC_HOR within 1 s: planning with the model's 3.0 m/s²"]
        );
    }

    #[test]
    fn a_value_outside_pxs_range_is_not_planned_with() {
        let mut exchange = ParamExchange::new(ParamTimings::default(), names(1));
        exchange.reading_step(0.0);
        for p in LimitParam::ALL {
            exchange.on_param(
                0,
                p.name(),
                if p == LimitParam::AccUpMax { 1e9 } else { p.default_value() },
                false,
            );
        }
        exchange.on_param(0, "MPC_ACC_HOR", f64::NAN, false);
        assert_eq!(exchange.reading_step(0.1), ParamStep::Done);
        assert_eq!(exchange.reported(0)[3], Some(3.0), "a NaN changes nothing");
        let lines = exchange.fallbacks();
        assert_eq!(lines.len(), 1);
        assert!(lines[0].starts_with("vehicle 1 reported MPC_ACC_UP_MAX = 1000000000, outside"), "{lines:?}");
    }

    #[test]
    fn a_set_reads_the_type_sets_and_confirms_the_value_read_back() {
        let mut exchange = ParamExchange::new(ParamTimings::default(), names(2));
        exchange.set_first(0, vec![("MPC_Z_VEL_MAX_UP".into(), 0.25), ("COM_OBL_RC_ACT".into(), 4.0)]);
        assert!(exchange.has_sets());
        let step = exchange.setting_step(0.0);
        assert_eq!(reads(&step), vec![(0, "MPC_Z_VEL_MAX_UP".into()), (0, "COM_OBL_RC_ACT".into())]);
        exchange.on_param(0, "MPC_Z_VEL_MAX_UP", 2.0, false);
        exchange.on_param(0, "COM_OBL_RC_ACT", 0.0, true);
        let ParamStep::Waiting(requests) = exchange.setting_step(0.01) else { panic!() };
        assert_eq!(
            requests,
            vec![
                ParamRequest::Set {
                    vehicle: 0,
                    name: "MPC_Z_VEL_MAX_UP".into(),
                    value: 0.25,
                    integer: false
                },
                ParamRequest::Set { vehicle: 0, name: "COM_OBL_RC_ACT".into(), value: 4.0, integer: true },
            ]
        );
        // A late answer to the read (the old value) is no confirmation, nor a failure.
        exchange.on_param(0, "MPC_Z_VEL_MAX_UP", 2.0, false);
        exchange.on_param(0, "COM_OBL_RC_ACT", 4.0, true);
        assert!(matches!(exchange.setting_step(0.1), ParamStep::Waiting(r) if r.is_empty()));
        let ParamStep::Waiting(again) = exchange.setting_step(0.3) else { panic!() };
        assert_eq!(again.len(), 1, "only the unconfirmed one is sent again");
        exchange.on_param(0, "MPC_Z_VEL_MAX_UP", f64::from(0.25f32), false);
        assert_eq!(exchange.setting_step(0.35), ParamStep::Done);
        // The echo of the set counts as the vehicle's report of that limit.
        assert_eq!(exchange.reported(0)[1], Some(0.25));
    }

    #[test]
    fn a_set_the_vehicle_refuses_or_never_answers_fails_naming_vehicle_and_parameter() {
        let timings = ParamTimings::default();
        // Refused: the vehicle echoes its old value every time.
        let mut exchange = ParamExchange::new(timings, names(2));
        exchange.set_first(1, vec![("MPC_Z_VEL_MAX_UP".into(), 0.25)]);
        let mut now_s = 0.0;
        let failure = loop {
            match exchange.setting_step(now_s) {
                ParamStep::Failed(vehicle, why) => break (vehicle, why),
                ParamStep::Done => panic!("a refused set is not done"),
                ParamStep::Waiting(_) => exchange.on_param(1, "MPC_Z_VEL_MAX_UP", 2.0, false),
            }
            now_s += 0.05;
            assert!(now_s < 10.0);
        };
        assert_eq!(failure.0, 1);
        assert_eq!(
            failure.1,
            "vehicle 2 reads back MPC_Z_VEL_MAX_UP = 2 after PARAM_SET to 0.25 (8 attempts)"
        );
        // Silent: no answer to the reads.
        let mut exchange = ParamExchange::new(timings, names(1));
        exchange.set_first(0, vec![("MPC_Z_VEL_MAX_UP".into(), 0.25)]);
        // Steps of 1/8 s, exact in binary, so the resend times are too.
        let mut now_s = 0.0;
        let why = loop {
            if let ParamStep::Failed(_, why) = exchange.setting_step(now_s) {
                break why;
            }
            now_s += 0.125;
            assert!(now_s < 10.0);
        };
        assert!(why.starts_with("vehicle 1 did not answer a read of MPC_Z_VEL_MAX_UP"), "{why}");
        // Eight tries a quarter second apart: the failure comes 2 s after the first.
        assert_eq!(now_s, 2.0);
    }
}
