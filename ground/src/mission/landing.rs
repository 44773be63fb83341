//! The lander of `ground land`, pure: it brings running vehicles down, for instance after
//! the ground that flew them died and they fell back to their offboard-loss action
//! (holding in the air). Events and the clock in, NAV_LAND commands out: every vehicle
//! heard armed is told to land (again each [`LandConfig::command_timeout_s`] until it
//! accepts), and counts as down once its HEARTBEAT shows it disarmed or its
//! EXTENDED_SYS_STATE shows it on the ground after accepting; past [`LandConfig::timeout_s`]
//! the vehicles still up are named with what they last did. The shell is
//! [`crate::shell::land`].

use mavlink::dialects::common::{MavCmd, MavResult};

/// NAV_LAND's number, the only command the lander sends.
pub const CMD_LAND: u16 = MavCmd::MAV_CMD_NAV_LAND as u16;
const ACCEPTED: u8 = MavResult::MAV_RESULT_ACCEPTED as u8;

/// Timings, in seconds of the ground's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandConfig {
    /// A NAV_LAND unanswered (or refused) this long is sent again. [s]
    pub command_timeout_s: f64,
    /// Every vehicle must be down by then. [s]
    pub timeout_s: f64,
}

impl Default for LandConfig {
    fn default() -> Self {
        LandConfig { command_timeout_s: 1.0, timeout_s: 60.0 }
    }
}

/// What a vehicle said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandEvent {
    Heartbeat { vehicle: usize, armed: bool },
    OnGround { vehicle: usize, on_ground: bool },
    Ack { vehicle: usize, command: u16, result: u8 },
}

/// What the shell must send: NAV_LAND, `confirmation` counting resends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LandCommand {
    pub vehicle: usize,
    pub confirmation: u8,
}

/// How a vehicle ended up down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Down {
    /// Disarmed when first heard: nothing to do.
    AlreadyDisarmed,
    /// Landed on command: disarmed, or on the ground.
    Landed,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("after {timeout_s:.0} s still not down: {}", .waiting.join("; "))]
pub struct LandTimeout {
    pub timeout_s: f64,
    /// "vehicle 1 at 127.0.0.1:14580: never heard", one per vehicle still up.
    pub waiting: Vec<String>,
}

#[derive(Debug, Clone)]
struct VehicleLanding {
    name: String,
    heard: bool,
    armed: bool,
    on_ground: bool,
    /// When the last NAV_LAND went out, and how many went out.
    last_sent_s: Option<f64>,
    sent: u32,
    accepted: bool,
    refusal: Option<u8>,
    down: Option<Down>,
}

impl VehicleLanding {
    /// What it is doing, for the timeout message.
    fn state(&self) -> String {
        match (self.heard, self.sent, self.accepted, self.refusal) {
            (false, _, _, _) => "never heard".into(),
            (true, _, true, _) => {
                format!("accepted NAV_LAND but still {}", if self.on_ground { "armed" } else { "in the air" })
            }
            (true, _, false, Some(result)) => format!("refused NAV_LAND (MAV_RESULT {result})"),
            (true, 0, _, _) => "heard, not yet commanded".into(),
            (true, sent, _, _) => format!("did not acknowledge NAV_LAND ({sent} sent)"),
        }
    }
}

/// Lands every vehicle; pure.
#[derive(Debug, Clone)]
pub struct Lander {
    config: LandConfig,
    vehicles: Vec<VehicleLanding>,
    started_s: f64,
}

impl Lander {
    /// `names` say which vehicle is which in messages.
    pub fn new(config: LandConfig, names: Vec<String>, now_s: f64) -> Lander {
        let vehicles = names
            .into_iter()
            .map(|name| VehicleLanding {
                name,
                heard: false,
                armed: false,
                on_ground: false,
                last_sent_s: None,
                sent: 0,
                accepted: false,
                refusal: None,
                down: None,
            })
            .collect();
        Lander { config, vehicles, started_s: now_s }
    }

    /// Feeds what the vehicles said and returns the commands to send now.
    pub fn update(&mut self, now_s: f64, events: &[LandEvent]) -> Vec<LandCommand> {
        for event in events {
            match *event {
                LandEvent::Heartbeat { vehicle, armed } => {
                    if let Some(v) = self.vehicles.get_mut(vehicle) {
                        if !v.heard && !armed {
                            v.down.get_or_insert(Down::AlreadyDisarmed);
                        }
                        v.heard = true;
                        v.armed = armed;
                        if !armed {
                            v.down.get_or_insert(Down::Landed);
                        }
                    }
                }
                LandEvent::OnGround { vehicle, on_ground } => {
                    if let Some(v) = self.vehicles.get_mut(vehicle) {
                        v.on_ground = on_ground;
                        if on_ground && v.accepted {
                            v.down.get_or_insert(Down::Landed);
                        }
                    }
                }
                LandEvent::Ack { vehicle, command, result } => {
                    if let Some(v) = self.vehicles.get_mut(vehicle).filter(|_| command == CMD_LAND) {
                        // Accepted while already on the ground: down once it disarms.
                        if result == ACCEPTED {
                            v.accepted = true;
                        } else {
                            v.refusal = Some(result);
                        }
                    }
                }
            }
        }
        let mut commands = Vec::new();
        for (vehicle, v) in self.vehicles.iter_mut().enumerate() {
            if v.down.is_some() || !v.heard || v.accepted {
                continue;
            }
            let due = v.last_sent_s.is_none_or(|sent_s| now_s - sent_s >= self.config.command_timeout_s);
            if due {
                commands.push(LandCommand { vehicle, confirmation: u8::try_from(v.sent).unwrap_or(u8::MAX) });
                v.sent += 1;
                v.last_sent_s = Some(now_s);
            }
        }
        commands
    }

    /// `Some` once every vehicle is down (how, per vehicle) or the time is up.
    pub fn outcome(&self, now_s: f64) -> Option<Result<Vec<Down>, LandTimeout>> {
        if let Some(down) = self.vehicles.iter().map(|v| v.down).collect::<Option<Vec<_>>>() {
            return Some(Ok(down));
        }
        if now_s - self.started_s <= self.config.timeout_s {
            return None;
        }
        let waiting = self
            .vehicles
            .iter()
            .filter(|v| v.down.is_none())
            .map(|v| format!("{}: {}", v.name, v.state()))
            .collect();
        Some(Err(LandTimeout { timeout_s: self.config.timeout_s, waiting }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lander(n: usize) -> Lander {
        Lander::new(LandConfig::default(), (1..=n).map(|i| format!("vehicle {i}")).collect(), 0.0)
    }

    fn heartbeat(vehicle: usize, armed: bool) -> LandEvent {
        LandEvent::Heartbeat { vehicle, armed }
    }

    #[test]
    fn a_flying_vehicle_is_told_to_land_until_it_accepts_then_waited_for() {
        let mut l = lander(1);
        assert_eq!(l.update(0.0, &[]), vec![], "nothing before it is heard");
        assert_eq!(l.update(0.1, &[heartbeat(0, true)]), vec![LandCommand { vehicle: 0, confirmation: 0 }]);
        assert_eq!(l.update(0.5, &[]), vec![], "not resent before the command timeout");
        assert_eq!(l.update(1.1, &[]), vec![LandCommand { vehicle: 0, confirmation: 1 }]);
        let accepted = LandEvent::Ack { vehicle: 0, command: CMD_LAND, result: ACCEPTED };
        assert_eq!(l.update(1.2, &[accepted]), vec![]);
        assert_eq!(l.update(5.0, &[heartbeat(0, true)]), vec![], "accepted: no more commands");
        assert_eq!(l.outcome(5.0), None, "still descending");
        l.update(9.0, &[heartbeat(0, false)]);
        assert_eq!(l.outcome(9.0), Some(Ok(vec![Down::Landed])));
    }

    #[test]
    fn a_disarmed_vehicle_needs_nothing_and_on_the_ground_counts_once_accepted() {
        let mut l = lander(2);
        assert_eq!(l.update(0.1, &[heartbeat(0, false), heartbeat(1, true)]).len(), 1);
        // On the ground before accepting (armed on the pad): still commanded.
        l.update(0.2, &[LandEvent::OnGround { vehicle: 1, on_ground: true }]);
        assert_eq!(l.outcome(0.2), None);
        l.update(0.3, &[LandEvent::Ack { vehicle: 1, command: CMD_LAND, result: ACCEPTED }]);
        l.update(0.4, &[LandEvent::OnGround { vehicle: 1, on_ground: true }]);
        assert_eq!(l.outcome(0.4), Some(Ok(vec![Down::AlreadyDisarmed, Down::Landed])));
    }

    #[test]
    fn a_refusal_is_retried_and_the_timeout_names_who_is_still_up() {
        let mut l = lander(3);
        l.update(0.1, &[heartbeat(0, true), heartbeat(1, true)]);
        l.update(0.2, &[LandEvent::Ack { vehicle: 0, command: CMD_LAND, result: 4 }]);
        // Acks of other commands are not NAV_LAND's.
        l.update(0.3, &[LandEvent::Ack { vehicle: 1, command: 400, result: ACCEPTED }]);
        let resent = l.update(1.2, &[]);
        assert_eq!(resent.iter().map(|c| c.vehicle).collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(l.outcome(60.0), None);
        let Some(Err(timeout)) = l.outcome(60.1) else { panic!("{:?}", l.outcome(60.1)) };
        assert_eq!(
            timeout.waiting,
            vec![
                "vehicle 1: refused NAV_LAND (MAV_RESULT 4)".to_owned(),
                "vehicle 2: did not acknowledge NAV_LAND (2 sent)".to_owned(),
                "vehicle 3: never heard".to_owned(),
            ]
        );
        assert!(timeout.to_string().starts_with("after 60 s still not down: vehicle 1"), "{timeout}");
    }
}
