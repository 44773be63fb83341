//! Which tests may run beside which, now that every end-to-end test shares one process.
//!
//! libtest runs the tests of a binary on as many threads as there are cores, so the tests of
//! all areas run two at a time, side by side, on a two-core machine. Some tests measure
//! what a busy machine changes: telemetry rates, frames per datagram, CPU, kernel drops at a
//! socket, command latency, arrival times at real time, the timing of failsafes, a setpoint
//! stream typed into a Python tool. In a test binary per area they ran alone or beside a
//! test of their own area; now the neighbour could be a flight of five vehicles or a
//! Python tool, and they would measure it. Such a test takes [`heavy`] first and so runs
//! alone (`grep -rn 'load::heavy' tests/tests` lists them); every other test takes
//! [`light`], which only waits while a heavy one runs.

use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

/// Light tests hold it shared, heavy ones exclusively. A test that panics while holding it
/// poisons it; the next one takes it all the same, since it guards no data, only the
/// machine's time.
static HEAVY: RwLock<()> = RwLock::new(());

/// Held for the whole of a heavy test: nothing else runs meanwhile.
///
/// A guard of our own rather than the lock's: the async tests hold it across their
/// `.await`s on purpose (no task of theirs ever takes it), which clippy's
/// `await_holding_lock` would flag on a bare lock guard.
#[must_use = "the test runs alone only while this is held"]
pub struct Heavy {
    _guard: RwLockWriteGuard<'static, ()>,
}

/// Held for the whole of a light test: it runs beside other light tests, never beside a
/// heavy one.
#[must_use = "the test keeps heavy tests out only while this is held"]
pub struct Light {
    _guard: RwLockReadGuard<'static, ()>,
}

/// Waits until no other test runs, then keeps them all out until dropped.
pub fn heavy() -> Heavy {
    Heavy { _guard: HEAVY.write().unwrap_or_else(|poisoned| poisoned.into_inner()) }
}

/// Waits while a heavy test runs, then keeps heavy tests out until dropped.
pub fn light() -> Light {
    Light { _guard: HEAVY.read().unwrap_or_else(|poisoned| poisoned.into_inner()) }
}
