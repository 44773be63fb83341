//! Clock synchronisation with one vehicle, from TIMESYNC round trips (MAVLink message 111).
//! Pure: the shell feeds it times, it never reads a clock.
//!
//! A round trip leaves the ground at `t1` (ground clock), is stamped by the vehicle at `tv`
//! (its clock) and is back at `t2`. With an uplink delay `u` and a downlink delay `w`,
//! `t2 − t1 = u + w` and the vehicle stamped at ground time `t1 + u`, so the offset
//! (ground − vehicle) is `t1 + u − tv`. Delays are never negative, so every round trip
//! bounds it: `t1 − tv ≤ offset ≤ t2 − tv`, and so does every telemetry sample, from above
//! (`received − stamp`). The estimate is the middle of the intersection of all those
//! bounds, `offset − min u` to `offset + min w`: wrong by half the asymmetry of the minimum
//! delays, `(min w − min u)/2`. One round trip alone gives the symmetric-delay estimate
//! `(t1 + t2)/2 − tv`; the intersection is never wider than the fastest round trip's own
//! bounds, and narrows faster, since it takes the least uplink and the least downlink delay
//! from different round trips. Should the bounds ever contradict each other (a clock that
//! jumped), the fastest round trip's symmetric estimate stands in.
//!
//! The uplink delay, by which the ground leads its setpoints, is the median of the recent
//! round trips' one-way delays `tv + offset − t1`: unlike RTT/2 it leaves out what the
//! vehicle takes to send its answer, and it is wrong by exactly the offset's error.
//!
//! Until a round trip has been seen, telemetry is dated by the smallest
//! (received − vehicle time) seen: that offset still includes the least downlink delay.

use std::collections::VecDeque;

/// One TIMESYNC round trip, in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip {
    /// When the request left (its `ts1`), on the ground clock. [s]
    pub sent_s: f64,
    /// When the vehicle answered (the reply's `tc1`), on the vehicle's clock. [s]
    pub vehicle_s: f64,
    /// When the reply arrived, on the ground clock. [s]
    pub received_s: f64,
}

impl RoundTrip {
    /// [s]
    pub fn round_trip_s(&self) -> f64 {
        self.received_s - self.sent_s
    }

    /// Ground clock minus vehicle clock, assuming equal delays each way. [s]
    pub fn symmetric_offset_s(&self) -> f64 {
        0.5 * (self.sent_s + self.received_s) - self.vehicle_s
    }
}

/// Why a round trip was not used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RoundTripError {
    #[error("a time is not finite")]
    NotFinite,
    #[error("the reply arrived {0} s before its request left")]
    Backwards(f64),
    #[error("a round trip of {round_trip_s} s is over the {max_s} s accepted")]
    TooSlow { round_trip_s: f64, max_s: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockSyncConfig {
    /// Round trips slower than this are ignored: a reply to a request long gone, or a
    /// vehicle that stalled (its clock behind its schedule) says little about the offset. [s]
    pub max_round_trip_s: f64,
    /// The uplink delay is the median over this many most recent round trips.
    pub delay_window: usize,
}

impl Default for ClockSyncConfig {
    fn default() -> Self {
        ClockSyncConfig { max_round_trip_s: 1.0, delay_window: 16 }
    }
}

/// The estimator for one vehicle.
#[derive(Debug, Clone)]
pub struct ClockSync {
    config: ClockSyncConfig,
    /// The round trip with the smallest RTT so far.
    fastest: Option<RoundTrip>,
    /// The greatest `t1 − tv` of the round trips: the offset is at least this. [s]
    lower_bound_s: Option<f64>,
    /// The least `t2 − tv` of the round trips and `received − stamp` of telemetry: the
    /// offset is at most this. Alone, it dates telemetry as the ground did before TIMESYNC. [s]
    upper_bound_s: Option<f64>,
    /// `tv − t1` of the latest round trips, oldest first, at most `delay_window`. [s]
    recent_stamp_after_send_s: VecDeque<f64>,
    /// Their median, kept current: the uplink delay is this plus the offset. [s]
    median_stamp_after_send_s: Option<f64>,
    round_trips: usize,
}

impl Default for ClockSync {
    fn default() -> Self {
        ClockSync::new(ClockSyncConfig::default())
    }
}

impl ClockSync {
    pub fn new(config: ClockSyncConfig) -> ClockSync {
        ClockSync {
            config,
            fastest: None,
            lower_bound_s: None,
            upper_bound_s: None,
            recent_stamp_after_send_s: VecDeque::with_capacity(config.delay_window),
            median_stamp_after_send_s: None,
            round_trips: 0,
        }
    }

    /// Takes a round trip (times of any origin: it checks them).
    pub fn add_round_trip(&mut self, trip: RoundTrip) -> Result<(), RoundTripError> {
        if ![trip.sent_s, trip.vehicle_s, trip.received_s].iter().all(|t| t.is_finite()) {
            return Err(RoundTripError::NotFinite);
        }
        let round_trip_s = trip.round_trip_s();
        if round_trip_s < 0.0 {
            return Err(RoundTripError::Backwards(-round_trip_s));
        }
        if round_trip_s > self.config.max_round_trip_s {
            return Err(RoundTripError::TooSlow { round_trip_s, max_s: self.config.max_round_trip_s });
        }
        if self.fastest.is_none_or(|fastest| round_trip_s < fastest.round_trip_s()) {
            self.fastest = Some(trip);
        }
        let lower_s = trip.sent_s - trip.vehicle_s;
        self.lower_bound_s = Some(self.lower_bound_s.map_or(lower_s, |bound| bound.max(lower_s)));
        self.tighten_upper_bound(trip.received_s - trip.vehicle_s);
        if self.recent_stamp_after_send_s.len() >= self.config.delay_window.max(1) {
            self.recent_stamp_after_send_s.pop_front();
        }
        self.recent_stamp_after_send_s.push_back(trip.vehicle_s - trip.sent_s);
        let mut sorted: Vec<f64> = self.recent_stamp_after_send_s.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        self.median_stamp_after_send_s = Some(median_of_sorted(&sorted));
        self.round_trips += 1;
        Ok(())
    }

    /// A telemetry sample stamped `vehicle_s` by the vehicle, received at `received_s`: an
    /// upper bound on the offset, and the offset itself until a round trip is seen.
    /// Non-finite times are ignored.
    pub fn observe_telemetry(&mut self, vehicle_s: f64, received_s: f64) {
        self.tighten_upper_bound(received_s - vehicle_s);
    }

    fn tighten_upper_bound(&mut self, upper_s: f64) {
        if upper_s.is_finite() {
            self.upper_bound_s = Some(self.upper_bound_s.map_or(upper_s, |bound| bound.min(upper_s)));
        }
    }

    /// Ground clock minus vehicle clock: vehicle time t is ground time t + offset. From the
    /// round trips (and telemetry), else from telemetry alone; `None` before either. [s]
    pub fn offset_s(&self) -> Option<f64> {
        match (self.lower_bound_s, self.upper_bound_s, self.fastest) {
            (Some(lower_s), Some(upper_s), _) if lower_s <= upper_s => Some(0.5 * (lower_s + upper_s)),
            (_, _, Some(fastest)) => Some(fastest.symmetric_offset_s()),
            (_, upper_s, None) => upper_s,
        }
    }

    /// How far the offset can be from the truth, given only that delays are never negative:
    /// half the width of the bounds, once a round trip was seen. [s]
    pub fn offset_uncertainty_s(&self) -> Option<f64> {
        match (self.lower_bound_s, self.upper_bound_s) {
            (Some(lower_s), Some(upper_s)) if lower_s <= upper_s => Some(0.5 * (upper_s - lower_s)),
            _ => self.fastest.map(|fastest| 0.5 * fastest.round_trip_s()),
        }
    }

    /// The one-way delay from ground to vehicle, once a round trip was seen. [s]
    pub fn uplink_delay_s(&self) -> Option<f64> {
        Some(self.median_stamp_after_send_s? + self.offset_s()?)
    }

    /// The smallest RTT seen. [s]
    pub fn fastest_round_trip_s(&self) -> Option<f64> {
        self.fastest.map(|trip| trip.round_trip_s())
    }

    /// Round trips taken so far.
    pub fn round_trips(&self) -> usize {
        self.round_trips
    }
}

/// One line for logs: what the offset rests on, and the uplink delay.
impl std::fmt::Display for ClockSync {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.fastest_round_trip_s(), self.offset_uncertainty_s(), self.uplink_delay_s()) {
            (Some(fastest_s), Some(uncertainty_s), Some(uplink_s)) => write!(
                f,
                "{} round trips (fastest {:.1} ms), offset ± {:.1} ms, uplink delay {:.1} ms",
                self.round_trips,
                fastest_s * 1e3,
                uncertainty_s * 1e3,
                uplink_s * 1e3
            ),
            _ if self.upper_bound_s.is_some() => {
                f.write_str("no round trip yet: dated by the least delayed telemetry")
            }
            _ => f.write_str("nothing heard yet"),
        }
    }
}

fn median_of_sorted(values: &[f64]) -> f64 {
    let n = values.len();
    if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The vehicle's clock runs `OFFSET_S` behind the ground's.
    const OFFSET_S: f64 = 1234.5678;

    /// Delays drawn for one round trip. [s]
    struct Drawn {
        trip: RoundTrip,
        up_s: f64,
        down_s: f64,
    }

    /// Round trips every 0.25 s with uplink delays uniform in `up` and downlink delays
    /// uniform in `down`.
    fn round_trips(seed: u64, n: usize, up: (f64, f64), down: (f64, f64)) -> Vec<Drawn> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let sent_s = 0.25 * k as f64;
                let up_s = rng.gen_range(up.0..=up.1);
                let down_s = rng.gen_range(down.0..=down.1);
                let vehicle_s = sent_s + up_s - OFFSET_S;
                Drawn {
                    trip: RoundTrip { sent_s, vehicle_s, received_s: sent_s + up_s + down_s },
                    up_s,
                    down_s,
                }
            })
            .collect()
    }

    /// Feeds 40 round trips and checks the offset and the uplink delay against the geometry;
    /// returns the offset's error. [s]
    fn check(seed: u64, up: (f64, f64), down: (f64, f64)) -> f64 {
        let drawn = round_trips(seed, 40, up, down);
        let mut sync = ClockSync::default();
        for d in &drawn {
            sync.add_round_trip(d.trip).unwrap();
        }
        let error_s = sync.offset_s().unwrap() - OFFSET_S;
        // Half the asymmetry of the least delays drawn each way.
        let least = |delay: fn(&Drawn) -> f64| drawn.iter().map(delay).fold(f64::INFINITY, f64::min);
        let want_s = 0.5 * (least(|d| d.down_s) - least(|d| d.up_s));
        assert!((error_s - want_s).abs() < 1e-9, "seed {seed}: offset off by {error_s} s, want {want_s} s");
        assert!(error_s.abs() <= sync.offset_uncertainty_s().unwrap() + 1e-9, "seed {seed}");
        // Never worse than the fastest round trip's own bounds, for the model's least delays.
        let fastest_s = drawn.iter().map(|d| d.trip.round_trip_s()).fold(f64::INFINITY, f64::min);
        assert!((down.0 - fastest_s / 2.0 - 1e-9..=fastest_s / 2.0 - up.0 + 1e-9).contains(&error_s));
        // The uplink delay: the true median of the last 16, off by the offset's error.
        let mut window: Vec<f64> = drawn[drawn.len() - 16..].iter().map(|d| d.up_s).collect();
        window.sort_by(f64::total_cmp);
        let true_median_s = 0.5 * (window[7] + window[8]);
        let delay_error_s = sync.uplink_delay_s().unwrap() - true_median_s;
        assert!((delay_error_s - error_s).abs() < 1e-9, "seed {seed}: {delay_error_s} vs {error_s}");
        error_s
    }

    #[test]
    fn symmetric_delays_give_the_offset_to_a_few_milliseconds() {
        // 50 ± 20 ms each way: the least of 40 delays each way is within a few ms of 30 ms.
        for seed in 0..20 {
            let error_s = check(seed, (0.030, 0.070), (0.030, 0.070));
            assert!(error_s.abs() < 0.005, "seed {seed}: {error_s} s");
        }
    }

    #[test]
    fn asymmetric_delays_bias_the_offset_by_half_the_asymmetry_of_the_minimum_delays() {
        // 10–30 ms up, 50–90 ms down: the error nears (50 − 10)/2 = 20 ms.
        for seed in 0..20 {
            let error_s = check(seed, (0.010, 0.030), (0.050, 0.090));
            assert!((error_s - 0.020).abs() < 0.005, "seed {seed}: {error_s} s");
        }
    }

    #[test]
    fn fixed_delays_give_the_exact_offset_and_uplink_delay() {
        let mut sync = ClockSync::default();
        for k in 0..5 {
            let sent_s = f64::from(k);
            let trip = RoundTrip { sent_s, vehicle_s: sent_s + 0.04 - OFFSET_S, received_s: sent_s + 0.08 };
            sync.add_round_trip(trip).unwrap();
        }
        assert!((sync.offset_s().unwrap() - OFFSET_S).abs() < 1e-9);
        assert!((sync.uplink_delay_s().unwrap() - 0.04).abs() < 1e-9);
        assert!((sync.fastest_round_trip_s().unwrap() - 0.08).abs() < 1e-9);
        assert_eq!(sync.round_trips(), 5);
        assert_eq!(
            sync.to_string(),
            "5 round trips (fastest 80.0 ms), offset ± 40.0 ms, uplink delay 40.0 ms"
        );
    }

    #[test]
    fn before_any_round_trip_telemetry_gives_the_least_delayed_offset_then_tightens_it() {
        let mut sync = ClockSync::default();
        assert_eq!((sync.offset_s(), sync.uplink_delay_s()), (None, None));
        assert_eq!(sync.to_string(), "nothing heard yet");
        // Received 5.05, 5.03 and 5.08 s after the vehicle's stamps: 5.03 is the least delayed.
        sync.observe_telemetry(10.0, 15.05);
        sync.observe_telemetry(11.0, 16.03);
        sync.observe_telemetry(12.0, 17.08);
        sync.observe_telemetry(f64::NAN, 1.0);
        assert!((sync.offset_s().unwrap() - 5.03).abs() < 1e-9);
        assert_eq!(sync.uplink_delay_s(), None);
        // A round trip bounds it to [20 − 15.01, 20.02 − 15.01] = [4.99, 5.01].
        sync.add_round_trip(RoundTrip { sent_s: 20.0, vehicle_s: 15.01, received_s: 20.02 }).unwrap();
        assert!((sync.offset_s().unwrap() - 5.0).abs() < 1e-9);
        assert!((sync.offset_uncertainty_s().unwrap() - 0.01).abs() < 1e-9);
        // Telemetry received 5.0 s after its stamp lowers the upper bound to 5.0.
        sync.observe_telemetry(16.0, 21.0);
        assert!((sync.offset_s().unwrap() - 4.995).abs() < 1e-9);
        assert!((sync.uplink_delay_s().unwrap() - (15.01 + 4.995 - 20.0)).abs() < 1e-9);
    }

    #[test]
    fn contradicting_bounds_fall_back_to_the_fastest_round_trip() {
        let mut sync = ClockSync::default();
        // Offset 5 s, 30 ms each way; then the vehicle's clock jumps back a second.
        sync.add_round_trip(RoundTrip { sent_s: 0.0, vehicle_s: -4.97, received_s: 0.06 }).unwrap();
        sync.add_round_trip(RoundTrip { sent_s: 1.0, vehicle_s: -4.98, received_s: 1.07 }).unwrap();
        assert!((sync.offset_s().unwrap() - 5.0).abs() < 1e-9);
        assert!((sync.offset_uncertainty_s().unwrap() - 0.03).abs() < 1e-9);
    }

    #[test]
    fn bad_round_trips_are_refused_and_change_nothing() {
        let mut sync = ClockSync::default();
        let trip = |sent_s, vehicle_s, received_s| RoundTrip { sent_s, vehicle_s, received_s };
        assert_eq!(sync.add_round_trip(trip(f64::NAN, 1.0, 2.0)), Err(RoundTripError::NotFinite));
        assert_eq!(sync.add_round_trip(trip(2.0, 1.0, f64::INFINITY)), Err(RoundTripError::NotFinite));
        assert_eq!(sync.add_round_trip(trip(2.0, 1.0, 1.5)), Err(RoundTripError::Backwards(0.5)));
        assert!(matches!(sync.add_round_trip(trip(0.0, 1.0, 3.0)), Err(RoundTripError::TooSlow { .. })));
        assert_eq!((sync.offset_s(), sync.round_trips()), (None, 0));
    }
}
