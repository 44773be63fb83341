//! Simulation time.
//!
//! Sim time is an integer count of nanoseconds since the vehicle booted, so that a 1 kHz
//! physics step adds exactly 1 000 000 every tick and never accumulates rounding error.
//! Every timestamp on the wire (`time_boot_ms`, `time_usec`) is derived from it.

use std::fmt;
use std::ops::{Add, AddAssign, Sub};

/// A point on the simulation clock, in nanoseconds since boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SimTime {
    nanos: u64,
}

/// A span of simulation time, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SimDuration {
    nanos: u64,
}

impl SimTime {
    /// Boot.
    pub const ZERO: SimTime = SimTime { nanos: 0 };

    pub const fn from_nanos(nanos: u64) -> Self {
        SimTime { nanos }
    }

    pub const fn as_nanos(self) -> u64 {
        self.nanos
    }

    /// [s] since boot.
    pub fn as_secs_f64(self) -> f64 {
        self.nanos as f64 * 1e-9
    }

    /// MAVLink `time_boot_ms`: milliseconds since boot, wrapping as the field does.
    pub fn time_boot_ms(self) -> u32 {
        (self.nanos / 1_000_000) as u32
    }

    /// MAVLink `time_usec` (since boot): microseconds.
    pub fn time_usec(self) -> u64 {
        self.nanos / 1_000
    }

    /// The span from `earlier` to `self`, or zero if `earlier` is later.
    pub fn saturating_since(self, earlier: SimTime) -> SimDuration {
        SimDuration { nanos: self.nanos.saturating_sub(earlier.nanos) }
    }
}

impl SimDuration {
    pub const ZERO: SimDuration = SimDuration { nanos: 0 };

    pub const fn from_nanos(nanos: u64) -> Self {
        SimDuration { nanos }
    }

    pub const fn from_millis(millis: u64) -> Self {
        SimDuration { nanos: millis * 1_000_000 }
    }

    /// The nearest whole number of nanoseconds to `secs`; negative and non-finite spans
    /// become zero, since sim time never runs backwards.
    pub fn from_secs_f64(secs: f64) -> Self {
        if secs.is_finite() && secs > 0.0 {
            SimDuration { nanos: (secs * 1e9).round() as u64 }
        } else {
            SimDuration::ZERO
        }
    }

    pub const fn as_nanos(self) -> u64 {
        self.nanos
    }

    /// [s]
    pub fn as_secs_f64(self) -> f64 {
        self.nanos as f64 * 1e-9
    }
}

impl Add<SimDuration> for SimTime {
    type Output = SimTime;
    fn add(self, rhs: SimDuration) -> SimTime {
        SimTime { nanos: self.nanos + rhs.nanos }
    }
}

impl AddAssign<SimDuration> for SimTime {
    fn add_assign(&mut self, rhs: SimDuration) {
        self.nanos += rhs.nanos;
    }
}

impl Sub for SimTime {
    type Output = SimDuration;
    /// Saturates at zero: see [`SimTime::saturating_since`].
    fn sub(self, rhs: SimTime) -> SimDuration {
        self.saturating_since(rhs)
    }
}

impl Add for SimDuration {
    type Output = SimDuration;
    fn add(self, rhs: SimDuration) -> SimDuration {
        SimDuration { nanos: self.nanos + rhs.nanos }
    }
}

impl fmt::Display for SimTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} s", self.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thousand_one_millisecond_steps_make_exactly_one_second() {
        let mut t = SimTime::ZERO;
        let step = SimDuration::from_secs_f64(1e-3);
        for _ in 0..1000 {
            t += step;
        }
        assert_eq!(t.as_nanos(), 1_000_000_000);
        assert_eq!(t.time_boot_ms(), 1000);
        assert_eq!(t.time_usec(), 1_000_000);
    }

    #[test]
    fn negative_and_non_finite_spans_are_zero() {
        assert_eq!(SimDuration::from_secs_f64(-1.0), SimDuration::ZERO);
        assert_eq!(SimDuration::from_secs_f64(f64::NAN), SimDuration::ZERO);
        assert_eq!(SimDuration::from_secs_f64(f64::INFINITY), SimDuration::ZERO);
    }

    #[test]
    fn time_never_runs_backwards() {
        let a = SimTime::from_nanos(5);
        let b = SimTime::from_nanos(9);
        assert_eq!(b - a, SimDuration::from_nanos(4));
        assert_eq!(a - b, SimDuration::ZERO);
    }
}
