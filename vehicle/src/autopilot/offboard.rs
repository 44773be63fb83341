//! The OFFBOARD setpoint stream (docs/interop.md items 14 to 16): SET_POSITION_TARGET_LOCAL_NED
//! converted to ENU once, on arrival, and extrapolated between arrivals.
//!
//! - Order: the sender's `time_boot_ms` decides; a setpoint no newer than the last applied
//!   one (a duplicate, or one overtaken on the way) is dropped, so the target never jumps
//!   back. Senders that leave the field 0 are taken in arrival order, and a jump back of
//!   more than [`SENDER_RESTART_MS`] is a restarted sender, not a late packet.
//! - Extrapolation: position + velocity·Δt + ½·acceleration·Δt², velocity + acceleration·Δt,
//!   yaw + yaw rate·Δt, with Δt the time since arrival (on our clock: the sender's clock has
//!   an unknown offset), capped at the loss timeout after which the stream is lost anyway.
//! - Liveness: entry into OFFBOARD needs two setpoints, at most 0.5 s apart, the last
//!   within 0.5 s (≥ 2 Hz in the last 0.5 s); loss is no setpoint for COM_OF_LOSS_T.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rendezvous_common::frames::{ned_to_enu, wrap_pi, yaw_ned_to_enu};
use rendezvous_common::proto::{LocalSetpoint, SetpointFrame};
use rendezvous_common::time::{SimDuration, SimTime};

use crate::control::Setpoint;

/// [ms] A `time_boot_ms` this much older than the last one means the sender restarted:
/// a packet overtaken on the way arrives a few milliseconds late, never a second.
pub const SENDER_RESTART_MS: u32 = 1_000;
/// The stream must have been at least this fast for OFFBOARD entry (docs/interop.md item 14).
pub const ENTRY_WINDOW: SimDuration = SimDuration::from_millis(500);

/// [m] Largest position accepted, per axis.
pub const MAX_POSITION_M: f64 = 1.0e6;
/// [m/s] Largest velocity accepted, per axis.
pub const MAX_VELOCITY_MPS: f64 = 100.0;
/// [m/s²] Largest acceleration accepted, per axis.
pub const MAX_ACCELERATION_MPS2: f64 = 100.0;
/// [rad] Largest |yaw| accepted (anything larger is a unit error, not a heading).
pub const MAX_YAW_RAD: f64 = 100.0;
/// [rad/s] Largest |yaw rate| accepted.
pub const MAX_YAW_RATE_RADPS: f64 = 20.0;

/// A setpoint in the world frame (ENU), each group present only if its mask uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnuSetpoint {
    /// [m]
    pub position_m: Option<Vector3<f64>>,
    /// [m/s]
    pub velocity_mps: Option<Vector3<f64>>,
    /// [m/s²]
    pub acceleration_mps2: Option<Vector3<f64>>,
    /// [rad] ENU heading.
    pub yaw_rad: Option<f64>,
    /// [rad/s] ENU heading rate (counter-clockwise positive).
    pub yaw_rate_radps: Option<f64>,
}

impl EnuSetpoint {
    /// Converts a validated MAVLink setpoint. BODY_NED (PX4's reading): axes are NED turned
    /// by the vehicle's heading, and a position is an offset from the vehicle's position.
    /// The heading rotation happens in NED, the frame change in `common::frames`.
    pub fn from_local(
        sp: &LocalSetpoint,
        vehicle_position_enu_m: &Vector3<f64>,
        vehicle_yaw_enu_rad: f64,
    ) -> Self {
        let v = |a: [f32; 3]| Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
        let turn = match sp.frame {
            SetpointFrame::LocalNed => Rotation3::identity(),
            SetpointFrame::BodyNed => {
                let yaw_ned = rendezvous_common::frames::yaw_enu_to_ned(vehicle_yaw_enu_rad);
                Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_ned)
            }
        };
        // Component by component for LOCAL_NED: an unused axis is NaN, which a rotation
        // would spread to the others (BODY_NED groups are whole).
        let world = |a: [f32; 3]| match sp.frame {
            SetpointFrame::LocalNed => ned_to_enu(&v(a)),
            SetpointFrame::BodyNed => ned_to_enu(&(turn * v(a))),
        };
        let position_m = sp.position_m.map(|p| match sp.frame {
            SetpointFrame::LocalNed => world(p),
            SetpointFrame::BodyNed => vehicle_position_enu_m + world(p),
        });
        EnuSetpoint {
            position_m,
            velocity_mps: sp.velocity_m_s.map(world),
            acceleration_mps2: sp.acceleration_m_s2.map(world),
            yaw_rad: sp.yaw_rad.map(|y| yaw_ned_to_enu(f64::from(y))),
            // A heading rate is the z part of an angular velocity: NED down is ENU −up.
            yaw_rate_radps: sp.yaw_rate_rad_s.map(|r| ned_to_enu(&Vector3::new(0.0, 0.0, f64::from(r))).z),
        }
    }

    /// Why the values are unusable, if they are (all are finite already).
    pub fn range_error(&self) -> Option<String> {
        // Unused axes are NaN: only the used ones are checked.
        let over = |v: &Option<Vector3<f64>>, limit: f64| {
            v.is_some_and(|v| v.iter().any(|c| c.is_finite() && c.abs() > limit))
        };
        if over(&self.position_m, MAX_POSITION_M) {
            return Some(format!("position beyond {MAX_POSITION_M} m"));
        }
        if over(&self.velocity_mps, MAX_VELOCITY_MPS) {
            return Some(format!("velocity beyond {MAX_VELOCITY_MPS} m/s"));
        }
        if over(&self.acceleration_mps2, MAX_ACCELERATION_MPS2) {
            return Some(format!("acceleration beyond {MAX_ACCELERATION_MPS2} m/s2"));
        }
        if self.yaw_rad.is_some_and(|y| y.abs() > MAX_YAW_RAD) {
            return Some(format!("yaw beyond {MAX_YAW_RAD} rad"));
        }
        if self.yaw_rate_radps.is_some_and(|r| r.abs() > MAX_YAW_RATE_RADPS) {
            return Some(format!("yaw rate beyond {MAX_YAW_RATE_RADPS} rad/s"));
        }
        None
    }

    /// The setpoint `dt_s` [s] after it was given, extrapolated with its own derivatives.
    pub fn extrapolated(&self, dt_s: f64) -> Setpoint {
        let dt = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        // An unused axis (NaN) adds nothing to the extrapolation of another group's axis.
        let set_or_zero = |g: Option<Vector3<f64>>| g.map_or_else(Vector3::zeros, |g| g.map(finite_or_zero));
        let v = set_or_zero(self.velocity_mps);
        let a = set_or_zero(self.acceleration_mps2);
        let position = self.position_m.map(|p| p + v * dt + a * (0.5 * dt * dt));
        let velocity = self.velocity_mps.map(|v| v + a * dt);
        let opt = |x: Option<Vector3<f64>>| -> [Option<f64>; 3] {
            match x {
                Some(x) => [Some(x.x), Some(x.y), Some(x.z)],
                None => [None; 3],
            }
        };
        let yaw = self.yaw_rad.map(|y| wrap_pi(y + self.yaw_rate_radps.unwrap_or(0.0) * dt));
        Setpoint {
            position_m: opt(position),
            velocity_mps: opt(velocity),
            acceleration_mps2: opt(self.acceleration_mps2),
            jerk_mps3: None,
            yaw_rad: yaw,
            // With a yaw the rate is feedforward already folded in; without one the
            // controller turns its held heading by it.
            yaw_rate_radps: self.yaw_rate_radps,
        }
    }

    /// [m] Where this setpoint will take the vehicle, for the geofence: its position, or
    /// for velocity-only setpoints where that velocity leads within `lookahead_s` [s].
    /// An axis the setpoint does not set stays where the vehicle is.
    pub fn predicted_position_m(&self, from_m: &Vector3<f64>, lookahead_s: f64) -> Option<Vector3<f64>> {
        let v = self.velocity_mps.map(|v| v.map(finite_or_zero));
        match (self.position_m, v) {
            (Some(p), _) => Some(Vector3::from_fn(|i, _| if p[i].is_finite() { p[i] } else { from_m[i] })),
            (None, Some(v)) => Some(from_m + v * lookahead_s),
            (None, None) => None,
        }
    }
}

/// An attitude setpoint (SET_ATTITUDE_TARGET) in the world frame: what the attitude
/// controller flies directly, with a normalised collective thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    /// Desired rotation body (FLU) → world (ENU); `None`: body rates only.
    pub attitude: Option<UnitQuaternion<f64>>,
    /// [rad/s] Body rates FLU: the rates to fly, or the feedforward with an attitude.
    pub body_rates_radps: Vector3<f64>,
    /// Collective thrust normalised to [0, 1]; MPC_THR_HOVER hovers.
    pub thrust: f64,
}

fn finite_or_zero(c: f64) -> f64 {
    if c.is_finite() { c } else { 0.0 }
}

/// Who sent a setpoint: `time_boot_ms` orders setpoints of one sender only.
pub type SenderId = (u8, u8);

#[derive(Debug, Clone, Copy, PartialEq)]
struct Applied {
    setpoint: EnuSetpoint,
    arrived: SimTime,
    sender: SenderId,
    sender_time_ms: u32,
}

/// What happened to an arriving setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    Applied,
    /// Not newer than the last applied one.
    Stale,
}

/// The stream of offboard setpoints.
#[derive(Debug, Clone, Default)]
pub struct OffboardStream {
    last: Option<Applied>,
    /// Arrival of the applied setpoint before the last one.
    previous_arrival: Option<SimTime>,
    /// Last time any setpoint addressed to us arrived, applied or refused by the geofence:
    /// a sender whose setpoints are refused is still there.
    last_heard: Option<SimTime>,
    /// The attitude setpoint, while the last one applied is one.
    attitude: Option<AttitudeSetpoint>,
}

impl OffboardStream {
    pub fn new() -> Self {
        Self::default()
    }

    /// Offers a converted, validated setpoint that arrived at `now`.
    pub fn offer(
        &mut self,
        now: SimTime,
        setpoint: EnuSetpoint,
        sender: SenderId,
        sender_time_ms: u32,
    ) -> Arrival {
        self.last_heard = Some(now);
        if let Some(last) = &self.last
            && last.sender == sender
            && sender_time_ms != 0
            && last.sender_time_ms != 0
            && sender_time_ms <= last.sender_time_ms
            && last.sender_time_ms - sender_time_ms <= SENDER_RESTART_MS
        {
            return Arrival::Stale;
        }
        self.previous_arrival = self.last.map(|l| l.arrived);
        self.last = Some(Applied { setpoint, arrived: now, sender, sender_time_ms });
        self.attitude = None;
        Arrival::Applied
    }

    /// Offers an attitude setpoint that arrived at `now`: ordered, and counted for entry
    /// and loss, exactly as a trajectory setpoint (PX4 counts every offboard kind alike).
    /// While it is the last one applied, [`OffboardStream::attitude`] is what to fly and
    /// [`OffboardStream::last_setpoint`] has no position, velocity nor acceleration.
    pub fn offer_attitude(
        &mut self,
        now: SimTime,
        attitude: AttitudeSetpoint,
        sender: SenderId,
        sender_time_ms: u32,
    ) -> Arrival {
        let nothing = EnuSetpoint {
            position_m: None,
            velocity_mps: None,
            acceleration_mps2: None,
            yaw_rad: None,
            yaw_rate_radps: None,
        };
        let arrival = self.offer(now, nothing, sender, sender_time_ms);
        if arrival == Arrival::Applied {
            self.attitude = Some(attitude);
        }
        arrival
    }

    /// The attitude setpoint to fly, if the last applied setpoint is one.
    pub fn attitude(&self) -> Option<&AttitudeSetpoint> {
        self.attitude.as_ref()
    }

    /// A setpoint that was valid but refused (geofence): the sender is alive.
    pub fn heard(&mut self, now: SimTime) {
        self.last_heard = Some(now);
    }

    /// The last applied setpoint, extrapolated to `now`, the extrapolation capped at
    /// `cap_s` [s].
    pub fn setpoint_at(&self, now: SimTime, cap_s: f64) -> Option<Setpoint> {
        let last = self.last.as_ref()?;
        let dt = now.saturating_since(last.arrived).as_secs_f64().min(cap_s.max(0.0));
        Some(last.setpoint.extrapolated(dt))
    }

    /// The last applied setpoint as received (converted to ENU).
    pub fn last_setpoint(&self) -> Option<&EnuSetpoint> {
        self.last.as_ref().map(|l| &l.setpoint)
    }

    /// ≥ 2 Hz over the last 0.5 s: the latest applied setpoint at most 0.5 s old, and the one
    /// before it (if any) at most 0.5 s before that. A first setpoint just sent counts, as on
    /// PX4: MAVSDK sets one and starts offboard at once, streaming from then on.
    pub fn ready_for_entry(&self, now: SimTime) -> bool {
        match (self.last, self.previous_arrival) {
            (Some(last), previous) => {
                now.saturating_since(last.arrived) <= ENTRY_WINDOW
                    && previous.is_none_or(|prev| last.arrived.saturating_since(prev) <= ENTRY_WINDOW)
            }
            (None, _) => false,
        }
    }

    /// Nothing heard for longer than `timeout_s` [s] (or ever).
    pub fn lost(&self, now: SimTime, timeout_s: f64) -> bool {
        match self.last_heard {
            Some(t) => now.saturating_since(t).as_secs_f64() > timeout_s,
            None => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn t(ms: u64) -> SimTime {
        SimTime::from_nanos(ms * 1_000_000)
    }

    fn local(frame: SetpointFrame) -> LocalSetpoint {
        LocalSetpoint {
            frame,
            position_m: Some([1.0, 2.0, -3.0]),
            velocity_m_s: Some([0.5, 0.0, -0.25]),
            acceleration_m_s2: Some([0.0, 0.2, 0.0]),
            yaw_rad: Some(0.0),
            yaw_rate_rad_s: Some(0.1),
        }
    }

    #[test]
    fn local_ned_maps_to_enu_by_the_definitions() {
        let sp = EnuSetpoint::from_local(&local(SetpointFrame::LocalNed), &Vector3::zeros(), 0.0);
        // 1 m north, 2 m east, 3 m up → ENU (2, 1, 3).
        assert_eq!(sp.position_m, Some(Vector3::new(2.0, 1.0, 3.0)));
        assert_eq!(sp.velocity_mps, Some(Vector3::new(0.0, 0.5, 0.25)));
        let a = sp.acceleration_mps2.unwrap();
        assert!((a - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-7, "{a}");
        // Facing north is ENU yaw +90°; a clockwise (NED) rate is negative in ENU.
        assert!((sp.yaw_rad.unwrap() - FRAC_PI_2).abs() < 1e-12);
        assert!((sp.yaw_rate_radps.unwrap() + 0.1).abs() < 1e-7);
    }

    #[test]
    fn body_ned_turns_with_the_heading_and_offsets_from_the_vehicle() {
        // Vehicle facing east (ENU yaw 0): body forward is east.
        let here = Vector3::new(10.0, 20.0, 5.0);
        let sp = EnuSetpoint::from_local(
            &LocalSetpoint {
                position_m: Some([1.0, 0.0, 0.0]),
                velocity_m_s: Some([2.0, 1.0, 0.0]),
                ..local(SetpointFrame::BodyNed)
            },
            &here,
            0.0,
        );
        let p = sp.position_m.unwrap();
        assert!((p - Vector3::new(11.0, 20.0, 5.0)).norm() < 1e-12, "{p}");
        // Forward 2 (east), right 1 (south).
        let v = sp.velocity_mps.unwrap();
        assert!((v - Vector3::new(2.0, -1.0, 0.0)).norm() < 1e-12, "{v}");
    }

    #[test]
    fn extrapolation_uses_the_setpoints_derivatives() {
        let sp = EnuSetpoint {
            position_m: Some(Vector3::new(1.0, 0.0, 2.0)),
            velocity_mps: Some(Vector3::new(1.0, 0.0, 0.0)),
            acceleration_mps2: Some(Vector3::new(0.0, 2.0, 0.0)),
            yaw_rad: Some(0.0),
            yaw_rate_radps: Some(0.5),
        };
        let e = sp.extrapolated(0.5);
        assert_eq!(e.position_m, [Some(1.5), Some(0.25), Some(2.0)]);
        assert_eq!(e.velocity_mps, [Some(1.0), Some(1.0), Some(0.0)]);
        assert_eq!(e.yaw_rad, Some(0.25));
        // Velocity only: no position appears.
        let v = EnuSetpoint { position_m: None, acceleration_mps2: None, ..sp }.extrapolated(2.0);
        assert_eq!(v.position_m, [None; 3]);
        assert_eq!(v.velocity_mps, [Some(1.0), Some(0.0), Some(0.0)]);
    }

    fn hold(x: f64) -> EnuSetpoint {
        EnuSetpoint {
            position_m: Some(Vector3::new(x, 0.0, 1.0)),
            velocity_mps: None,
            acceleration_mps2: None,
            yaw_rad: None,
            yaw_rate_radps: None,
        }
    }

    fn x_at(s: &OffboardStream, now: SimTime) -> f64 {
        s.setpoint_at(now, 1.0).unwrap().position_m[0].unwrap()
    }

    #[test]
    fn duplicates_and_late_setpoints_never_move_the_target_back() {
        let mut s = OffboardStream::new();
        let me = (255, 190);
        assert_eq!(s.offer(t(0), hold(1.0), me, 1000), Arrival::Applied);
        assert_eq!(s.offer(t(20), hold(2.0), me, 1020), Arrival::Applied);
        assert_eq!(s.offer(t(25), hold(1.0), me, 1000), Arrival::Stale, "overtaken");
        assert_eq!(s.offer(t(30), hold(9.0), me, 1020), Arrival::Stale, "duplicate");
        assert_eq!(x_at(&s, t(30)), 2.0);
        // Another sender has its own clock.
        assert_eq!(s.offer(t(40), hold(3.0), (1, 1), 5), Arrival::Applied);
        // Zero means "no clock": arrival order.
        assert_eq!(s.offer(t(50), hold(4.0), (1, 1), 0), Arrival::Applied);
        assert_eq!(s.offer(t(60), hold(5.0), (1, 1), 0), Arrival::Applied);
        // A restarted sender (clock far back) is followed.
        assert_eq!(s.offer(t(70), hold(6.0), me, 900_000), Arrival::Applied);
        assert_eq!(s.offer(t(80), hold(7.0), me, 100), Arrival::Applied);
        assert_eq!(x_at(&s, t(80)), 7.0);
    }

    /// A 50 Hz stream along x (x = sender time in s) through a link that duplicates half
    /// the setpoints and delays each copy uniformly by up to `max_delay_ms`, so reordering
    /// them: the target only moves forward, and each setpoint is applied at most once.
    fn shuffled_stream_only_moves_forward(seed: u64, max_delay_ms: u64) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let me = (255, 190);
        // (arrival on our clock in ms, sender time in ms), duplicates with their own delay.
        let mut arrivals = Vec::new();
        for k in 0..2000u64 {
            let sent_ms = 10_000 + 20 * k;
            let copies = if rng.gen_bool(0.5) { 2 } else { 1 };
            for _ in 0..copies {
                arrivals.push((sent_ms + rng.gen_range(0..=max_delay_ms), sent_ms));
            }
        }
        arrivals.sort();
        let mut s = OffboardStream::new();
        let mut applied = Vec::new();
        let mut target_x = f64::MIN;
        for &(at_ms, sent_ms) in &arrivals {
            let x = sent_ms as f64 / 1000.0;
            if s.offer(t(at_ms), hold(x), me, sent_ms as u32) == Arrival::Applied {
                applied.push(sent_ms);
            }
            let now_x = x_at(&s, t(at_ms));
            assert!(now_x >= target_x, "target moved back from {target_x} to {now_x} at {at_ms} ms");
            target_x = now_x;
        }
        // Exactly the setpoints newer than everything that arrived before them were applied:
        // nothing fresh was lost, and the newest one is the last word.
        let mut newest = 0;
        let mut fresh = Vec::new();
        for &(_, sent_ms) in &arrivals {
            if sent_ms > newest {
                newest = sent_ms;
                fresh.push(sent_ms);
            }
        }
        assert_eq!(applied, fresh);
        assert_eq!(applied.last(), Some(&(10_000 + 20 * 1999)));
    }

    #[test]
    fn duplicated_and_reordered_streams_only_move_forward() {
        // Delays up to 3 periods, and up to just under the restart threshold.
        for seed in 0..20 {
            shuffled_stream_only_moves_forward(seed, 60);
            shuffled_stream_only_moves_forward(seed, u64::from(SENDER_RESTART_MS) - 1);
        }
    }

    #[test]
    fn a_sender_restarted_seconds_later_is_followed() {
        let mut s = OffboardStream::new();
        let me = (255, 190);
        assert_eq!(s.offer(t(0), hold(1.0), me, 8000), Arrival::Applied);
        // A new script, same ids, its clock from its own start: 6.4 s behind, 2 s later.
        assert_eq!(s.offer(t(2000), hold(2.0), me, 1640), Arrival::Applied);
        assert_eq!(s.offer(t(2020), hold(3.0), me, 1660), Arrival::Applied);
        assert_eq!(x_at(&s, t(2020)), 3.0);
    }

    #[test]
    fn entry_needs_two_hertz_over_half_a_second() {
        let me = (255, 190);
        let mut s = OffboardStream::new();
        assert!(!s.ready_for_entry(t(0)));
        s.offer(t(0), hold(0.0), me, 0);
        assert!(s.ready_for_entry(t(0)), "a fresh first setpoint starts a stream");
        assert!(!s.ready_for_entry(t(501)), "one old setpoint is no stream");
        s.offer(t(500), hold(0.0), me, 0);
        assert!(s.ready_for_entry(t(500)), "exactly 2 Hz");
        assert!(s.ready_for_entry(t(1000)));
        assert!(!s.ready_for_entry(t(1001)), "last one too old");
        let mut slow = OffboardStream::new();
        slow.offer(t(0), hold(0.0), me, 0);
        slow.offer(t(501), hold(0.0), me, 0);
        assert!(!slow.ready_for_entry(t(501)), "just under 2 Hz");
    }

    #[test]
    fn loss_counts_refused_but_heard_setpoints() {
        let mut s = OffboardStream::new();
        assert!(s.lost(t(0), 1.0));
        s.offer(t(0), hold(0.0), (1, 1), 0);
        assert!(!s.lost(t(1000), 1.0));
        assert!(s.lost(t(1001), 1.0));
        s.heard(t(1500));
        assert!(!s.lost(t(2400), 1.0));
        // Extrapolation stops at the cap.
        let moving = EnuSetpoint { velocity_mps: Some(Vector3::new(1.0, 0.0, 0.0)), ..hold(0.0) };
        let mut m = OffboardStream::new();
        m.offer(t(0), moving, (1, 1), 0);
        assert_eq!(m.setpoint_at(t(5000), 1.0).unwrap().position_m[0], Some(1.0));
    }
}
