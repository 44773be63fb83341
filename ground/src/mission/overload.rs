//! Whether the ground keeps up with its own flight. Pure: the shell feeds it the setpoints it
//! sent, when its event loop woke against when it was due, and the kernel's count of
//! datagrams dropped at its sockets, all on the ground clock; it says when one of them
//! shows the ground overloaded, once, with the measure, its value and the threshold.
//!
//! An overloaded ground streams setpoints late and slowly and reads telemetry late: the
//! vehicles fall behind their plans while the team still seems to fly. The thresholds:
//!
//! - setpoint rate: any flying vehicle's setpoints over the last [`RATE_WINDOW_S`] below
//!   [`MIN_SETPOINT_RATE_FRACTION`] of the scenario's rate for more than [`SUSTAINED_S`];
//! - event-loop lag: the executor's tick late by more than [`MAX_LAG_PERIODS`] setpoint
//!   periods for more than [`SUSTAINED_S`] (one stall that long, or one late tick after
//!   another);
//! - kernel drops: any datagram dropped at the ground's sockets while the team flies (their
//!   4 MiB buffers drop none in a healthy flight of up to 200 vehicles).

use std::collections::VecDeque;

/// Setpoint rate below this fraction of the scenario's is an overload, once sustained.
pub const MIN_SETPOINT_RATE_FRACTION: f64 = 0.9;
/// The rate is counted over this trailing window. [s]
pub const RATE_WINDOW_S: f64 = 1.0;
/// A low rate or a lagging loop is an overload once it lasts longer than this. [s]
pub const SUSTAINED_S: f64 = 1.0;
/// The event loop lags once its tick is later than this many setpoint periods.
pub const MAX_LAG_PERIODS: f64 = 2.0;
/// Datagrams the kernel may drop at the ground's sockets while the team flies.
pub const MAX_NEW_KERNEL_DROPS: u64 = 0;

/// What the ground does once overloaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnOverload {
    /// Hold everyone, then land: the mission fails with the measure as its reason.
    #[default]
    Abort,
    /// Say so on the progress line and in the report, and fly on.
    Warn,
}

impl OnOverload {
    pub fn label(self) -> &'static str {
        match self {
            OnOverload::Abort => "abort",
            OnOverload::Warn => "warn",
        }
    }
}

/// Which measure showed the overload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverloadMeasure {
    /// One vehicle's setpoints per second. [Hz]
    SetpointRate,
    /// How late the executor's tick ran. [s]
    EventLoopLag,
    /// Datagrams the kernel dropped at the ground's sockets since the team took off.
    KernelDrops,
}

impl OverloadMeasure {
    /// As the report names it.
    pub fn label(self) -> &'static str {
        match self {
            OverloadMeasure::SetpointRate => "setpoint_rate",
            OverloadMeasure::EventLoopLag => "event_loop_lag",
            OverloadMeasure::KernelDrops => "kernel_drops",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            OverloadMeasure::SetpointRate => "Hz",
            OverloadMeasure::EventLoopLag => "s",
            OverloadMeasure::KernelDrops => "datagrams",
        }
    }
}

/// An overload as detected.
#[derive(Debug, Clone, PartialEq)]
pub struct Overload {
    pub measure: OverloadMeasure,
    /// The vehicle whose setpoint rate fell, for [`OverloadMeasure::SetpointRate`].
    pub vehicle: Option<usize>,
    /// The measure then, in its unit.
    pub value: f64,
    /// What it may not pass (a floor for the rate, a ceiling for the others).
    pub threshold: f64,
    /// How long it had been past the threshold. [s]
    pub for_s: f64,
    /// Ground clock. [s]
    pub at_s: f64,
}

impl Overload {
    /// For people: "setpoint rate 17.7 Hz below 45.0 Hz for 1.02 s".
    pub fn describe(&self) -> String {
        let held = if self.for_s > 0.0 { format!(" for {:.2} s", self.for_s) } else { String::new() };
        match self.measure {
            OverloadMeasure::SetpointRate => {
                format!("setpoint rate {:.1} Hz below {:.1} Hz{held}", self.value, self.threshold)
            }
            OverloadMeasure::EventLoopLag => format!(
                "event loop {:.0} ms late, more than {:.0} ms{held}",
                self.value * 1000.0,
                self.threshold * 1000.0
            ),
            OverloadMeasure::KernelDrops => format!(
                "the kernel dropped {} datagrams at the ground's sockets (at most {} allowed)",
                self.value, self.threshold
            ),
        }
    }
}

/// Watches the three measures while the team flies ([`OverloadMonitor::start`] to
/// [`OverloadMonitor::stop`]) and keeps the first overload.
#[derive(Debug, Clone)]
pub struct OverloadMonitor {
    setpoint_rate_hz: f64,
    /// When watching began, while watching. [s]
    watching_since_s: Option<f64>,
    /// Each vehicle's setpoint send times within the window. [s]
    sent_s: Vec<VecDeque<f64>>,
    /// Since when each vehicle's rate has been low. [s]
    rate_low_since_s: Vec<Option<f64>>,
    /// Since when the loop has been late. [s]
    late_since_s: Option<f64>,
    /// The kernel's drop count when watching began.
    drops_at_start: Option<u64>,
    first: Option<Overload>,
    /// Whether [`OverloadMonitor::check`] has returned the first overload.
    reported: bool,
}

impl OverloadMonitor {
    /// For `vehicles` vehicles streamed at `setpoint_rate_hz`.
    pub fn new(vehicles: usize, setpoint_rate_hz: f64) -> OverloadMonitor {
        OverloadMonitor {
            setpoint_rate_hz,
            watching_since_s: None,
            sent_s: vec![VecDeque::new(); vehicles],
            rate_low_since_s: vec![None; vehicles],
            late_since_s: None,
            drops_at_start: None,
            first: None,
            reported: false,
        }
    }

    /// The lowest setpoint rate that is no overload. [Hz]
    pub fn min_setpoint_rate_hz(&self) -> f64 {
        MIN_SETPOINT_RATE_FRACTION * self.setpoint_rate_hz
    }

    /// The most the event loop may lag. [s]
    pub fn max_lag_s(&self) -> f64 {
        MAX_LAG_PERIODS / self.setpoint_rate_hz
    }

    /// Starts watching (the team took off); nothing before counts.
    pub fn start(&mut self, now_s: f64) {
        if self.watching_since_s.is_none() {
            self.watching_since_s = Some(now_s);
        }
    }

    /// Stops watching (the team lands); the first overload is kept.
    pub fn stop(&mut self) {
        self.watching_since_s = None;
        self.late_since_s = None;
        self.rate_low_since_s.iter_mut().for_each(|low| *low = None);
    }

    pub fn is_watching(&self) -> bool {
        self.watching_since_s.is_some()
    }

    /// The first overload, once detected.
    pub fn overload(&self) -> Option<&Overload> {
        self.first.as_ref()
    }

    /// A setpoint was sent to `vehicle` at `at_s`.
    pub fn setpoint_sent(&mut self, vehicle: usize, at_s: f64) {
        if self.is_watching()
            && let Some(sent) = self.sent_s.get_mut(vehicle)
        {
            sent.push_back(at_s);
        }
    }

    /// The event loop's tick, due at `due_s`, ran at `now_s`.
    pub fn tick(&mut self, due_s: f64, now_s: f64) {
        if !self.is_watching() || self.first.is_some() {
            return;
        }
        let lag_s = now_s - due_s;
        let max_lag_s = self.max_lag_s();
        if lag_s <= max_lag_s {
            self.late_since_s = None;
            return;
        }
        // Late from the moment the tick was due plus the lag allowed, or from the start of
        // the watch: what happened before it does not count.
        let watching_since_s = self.watching_since_s.unwrap_or(now_s);
        let late_since_s = *self.late_since_s.get_or_insert((due_s + max_lag_s).max(watching_since_s));
        if now_s - late_since_s > SUSTAINED_S {
            self.first = Some(Overload {
                measure: OverloadMeasure::EventLoopLag,
                vehicle: None,
                value: lag_s,
                threshold: max_lag_s,
                for_s: now_s - late_since_s,
                at_s: now_s,
            });
        }
    }

    /// The kernel's count of datagrams dropped at the ground's sockets, read at `now_s`.
    pub fn kernel_drops(&mut self, total: u64, now_s: f64) {
        if !self.is_watching() || self.first.is_some() {
            return;
        }
        let at_start = *self.drops_at_start.get_or_insert(total);
        let new = total.saturating_sub(at_start);
        if new > MAX_NEW_KERNEL_DROPS {
            self.first = Some(Overload {
                measure: OverloadMeasure::KernelDrops,
                vehicle: None,
                value: new as f64,
                threshold: MAX_NEW_KERNEL_DROPS as f64,
                for_s: 0.0,
                at_s: now_s,
            });
        }
    }

    /// Checks each vehicle's setpoint rate at `now_s` (`flying(vehicle)`: still streamed
    /// to, neither failed nor lost). Returns the overload the first time one is found, by
    /// any measure.
    pub fn check(&mut self, now_s: f64, flying: impl Fn(usize) -> bool) -> Option<Overload> {
        if let Some(since_s) = self.watching_since_s
            && self.first.is_none()
            && now_s - since_s >= RATE_WINDOW_S
        {
            self.check_rates(now_s, flying);
        }
        if self.reported {
            return None;
        }
        self.reported = self.first.is_some();
        self.first.clone()
    }

    fn check_rates(&mut self, now_s: f64, flying: impl Fn(usize) -> bool) {
        let min_rate_hz = self.min_setpoint_rate_hz();
        for vehicle in 0..self.sent_s.len() {
            let sent = &mut self.sent_s[vehicle];
            while sent.front().is_some_and(|&t| t <= now_s - RATE_WINDOW_S) {
                sent.pop_front();
            }
            if !flying(vehicle) {
                self.rate_low_since_s[vehicle] = None;
                continue;
            }
            let rate_hz = sent.len() as f64 / RATE_WINDOW_S;
            if rate_hz >= min_rate_hz {
                self.rate_low_since_s[vehicle] = None;
                continue;
            }
            let low_since_s = *self.rate_low_since_s[vehicle].get_or_insert(now_s);
            if now_s - low_since_s > SUSTAINED_S {
                self.first = Some(Overload {
                    measure: OverloadMeasure::SetpointRate,
                    vehicle: Some(vehicle),
                    value: rate_hz,
                    threshold: min_rate_hz,
                    for_s: now_s - low_since_s,
                    at_s: now_s,
                });
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE_HZ: f64 = 50.0;
    /// The shell checks on every tick: every 10 ms here.
    const CHECK_S: f64 = 0.01;

    /// Streams two vehicles at `rate_hz(t)` (vehicle 1 always at 50 Hz) from t = 0 to
    /// `until_s`, checking every 10 ms with the loop on time; returns the first overload.
    fn stream(
        rate_hz: impl Fn(f64) -> f64,
        until_s: f64,
        flying: impl Fn(usize) -> bool + Copy,
    ) -> Option<Overload> {
        let mut monitor = OverloadMonitor::new(2, RATE_HZ);
        monitor.start(0.0);
        let (mut next_s, mut next_steady_s) = (0.0, 0.0);
        let steps = (until_s / CHECK_S).round() as usize;
        let mut found = None;
        for step in 0..=steps {
            let now_s = step as f64 * CHECK_S;
            while next_s <= now_s + 1e-9 {
                monitor.setpoint_sent(0, next_s);
                next_s += 1.0 / rate_hz(next_s);
            }
            while next_steady_s <= now_s + 1e-9 {
                monitor.setpoint_sent(1, next_steady_s);
                next_steady_s += 1.0 / RATE_HZ;
            }
            monitor.tick(now_s - 0.005, now_s);
            monitor.kernel_drops(7, now_s);
            if let Some(overload) = monitor.check(now_s, flying) {
                assert!(found.is_none(), "reported twice");
                found = Some(overload);
            }
        }
        found
    }

    #[test]
    fn a_steady_stream_on_time_is_no_overload() {
        assert_eq!(stream(|_| RATE_HZ, 10.0, |_| true), None);
        // 46 Hz is 92 % of 50: above the floor.
        assert_eq!(stream(|_| 46.0, 10.0, |_| true), None);
    }

    #[test]
    fn a_rate_below_90_percent_for_over_a_second_is_an_overload() {
        // 50 Hz, then 20 Hz from t = 5 s. The window's count 50 (1 − x) + 20 x falls below
        // 45 (90 % of 50) at x = 1/6 s, up to one 20 Hz period (50 ms) later in whole
        // setpoints; over a second later it is an overload.
        let overload = stream(|t| if t < 5.0 { RATE_HZ } else { 20.0 }, 10.0, |_| true).unwrap();
        assert_eq!(overload.measure, OverloadMeasure::SetpointRate);
        assert_eq!(overload.vehicle, Some(0));
        let onset_s = 5.0 + 1.0 / 6.0;
        assert!(
            overload.at_s > onset_s + SUSTAINED_S && overload.at_s <= onset_s + SUSTAINED_S + 0.05 + CHECK_S,
            "{overload:?}"
        );
        // By then the whole window is at 20 Hz (one setpoint either way at its edges).
        assert!((overload.value - 20.0).abs() <= 1.0, "{overload:?}");
        assert_eq!(overload.threshold, 45.0);
        assert!(overload.describe().starts_with("setpoint rate 2"), "{}", overload.describe());
        // A dip of d seconds keeps the window's rate low for about d + 1 − 2/6 s (from 1/6 s
        // in until 1/6 s of it is left in the window): 0.87 s for d = 0.2 s, no overload;
        // 1.13 s for d = 0.46 s, an overload.
        let dip = |d: f64| {
            stream(move |t| if (5.0..5.0 + d).contains(&t) { 20.0 } else { RATE_HZ }, 10.0, |_| true)
        };
        assert_eq!(dip(0.2), None);
        assert!(dip(0.46).is_some());
        // Nor is a vehicle no longer streamed to (failed or lost).
        assert_eq!(stream(|t| if t < 5.0 { RATE_HZ } else { 1.0 }, 10.0, |vehicle| vehicle != 0), None);
    }

    #[test]
    fn a_stall_or_a_loop_late_for_over_a_second_is_an_overload() {
        let mut monitor = OverloadMonitor::new(1, RATE_HZ);
        // Before take-off nothing counts.
        monitor.tick(0.0, 5.0);
        monitor.start(10.0);
        // 0.5 s stall: late, but not for a second.
        monitor.tick(11.0, 11.5);
        monitor.tick(11.502, 11.503);
        assert_eq!(monitor.check(11.503, |_| true), None);
        // A 1.5 s stall: late from 12.0 + 40 ms (two 20 ms periods) until 13.5.
        monitor.tick(12.0, 13.5);
        let overload = monitor.check(13.5, |_| true).unwrap();
        assert_eq!(overload.measure, OverloadMeasure::EventLoopLag);
        assert!((overload.value - 1.5).abs() < 1e-12 && (overload.threshold - 0.04).abs() < 1e-12);
        assert!((overload.for_s - 1.46).abs() < 1e-9, "{overload:?}");
        assert_eq!(monitor.check(13.6, |_| true), None, "reported once");

        // A stall that began before take-off counts from take-off: 0.5 s of it, none.
        let mut monitor = OverloadMonitor::new(1, RATE_HZ);
        monitor.start(10.0);
        monitor.tick(9.0, 10.5);
        assert_eq!(monitor.check(10.5, |_| true), None);
        // Still late 1.2 s after take-off: an overload, late for 1.2 s.
        monitor.tick(10.502, 11.2);
        let overload = monitor.check(11.2, |_| true).unwrap();
        assert!((overload.for_s - 1.2).abs() < 1e-9, "{overload:?}");

        // Every tick 60 ms late, every 10 ms: late since the first tick's due time + 40 ms.
        let mut monitor = OverloadMonitor::new(1, RATE_HZ);
        monitor.start(0.0);
        let mut found = None;
        for step in 0..300 {
            let now_s = 1.0 + step as f64 * 0.01;
            monitor.tick(now_s - 0.06, now_s);
            found = found
                .or(monitor.check(now_s, |_| true).filter(|o| o.measure == OverloadMeasure::EventLoopLag));
        }
        // Late since 1.0 − 0.06 + 0.04 = 0.98: an overload at the first tick after 1.98 s.
        let overload = found.unwrap();
        assert!((overload.at_s - 1.99).abs() < 1e-9, "{overload:?}");
    }

    #[test]
    fn any_datagram_dropped_after_take_off_is_an_overload() {
        let mut monitor = OverloadMonitor::new(1, RATE_HZ);
        monitor.kernel_drops(100, 0.0);
        monitor.start(1.0);
        // Drops before take-off (while the vehicles started) are the baseline.
        monitor.kernel_drops(120, 1.0);
        monitor.kernel_drops(120, 2.0);
        assert_eq!(monitor.check(2.0, |_| true), None);
        monitor.kernel_drops(121, 3.0);
        let overload = monitor.check(3.0, |_| true).unwrap();
        assert_eq!(
            (overload.measure, overload.value, overload.threshold),
            (OverloadMeasure::KernelDrops, 1.0, 0.0)
        );
        assert_eq!(overload.at_s, 3.0);
        // After landing began nothing more is watched; the first overload is kept.
        monitor.stop();
        monitor.kernel_drops(500, 4.0);
        assert_eq!(monitor.overload().unwrap().value, 1.0);
    }
}
