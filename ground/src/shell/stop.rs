//! `ground stop`: ends the vehicle processes a `ground fly` started, as its run file names
//! them (after they have been landed): SIGTERM to all, a grace period, then SIGKILL. A pid
//! now held by another process (one that started at another time) is left alone.

use super::vehicles::{process_running, signal};
use crate::output::run_file::RunFile;
use rustix::process::Signal;
use std::time::Duration;
use tokio::time::Instant;

/// How long the processes get to end after SIGTERM, all together, and after SIGKILL.
const TERM_GRACE: Duration = Duration::from_secs(5);
const KILL_GRACE: Duration = Duration::from_secs(2);
const POLL_PERIOD: Duration = Duration::from_millis(20);

/// What became of one vehicle's process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ProcessEnd {
    /// It ended after SIGTERM.
    Terminated { pid: u32 },
    /// It ignored SIGTERM and ended after SIGKILL.
    Killed { pid: u32 },
    /// It had ended already (or its pid is another process's now).
    AlreadyEnded { pid: u32 },
    /// It outlived SIGKILL too (or the signal was refused).
    StillRunning { pid: u32, why: String },
    /// The ground did not start it (attached): not ours to end.
    NotStarted,
}

impl std::fmt::Display for ProcessEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ProcessEnd::Terminated { pid } => write!(f, "ended process {pid} (SIGTERM)"),
            ProcessEnd::Killed { pid } => write!(f, "ended process {pid} (SIGKILL, after SIGTERM)"),
            ProcessEnd::AlreadyEnded { pid } => write!(f, "process {pid} had already ended"),
            ProcessEnd::StillRunning { pid, why } => write!(f, "process {pid} still runs: {why}"),
            ProcessEnd::NotStarted => write!(f, "not started by the ground: left running"),
        }
    }
}

/// Ends every process the run file's ground started; in the run file's vehicle order.
pub async fn end_processes(run: &RunFile) -> Vec<ProcessEnd> {
    let mut ends: Vec<ProcessEnd> = run
        .vehicles
        .iter()
        .map(|vehicle| match &vehicle.process {
            None => ProcessEnd::NotStarted,
            Some(process) if !process_running(process) => ProcessEnd::AlreadyEnded { pid: process.pid },
            Some(process) => match signal(process.pid, Some(Signal::TERM)) {
                Ok(()) => ProcessEnd::Terminated { pid: process.pid },
                Err(err) => {
                    ProcessEnd::StillRunning { pid: process.pid, why: format!("SIGTERM refused: {err}") }
                }
            },
        })
        .collect();
    let running = |ends: &[ProcessEnd]| -> Vec<usize> {
        (0..ends.len())
            .filter(|&i| {
                matches!(ends[i], ProcessEnd::Terminated { .. } | ProcessEnd::Killed { .. })
                    && run.vehicles[i].process.as_ref().is_some_and(process_running)
            })
            .collect()
    };
    wait_until_none(&running, &ends, TERM_GRACE).await;
    for index in running(&ends) {
        let pid = run.vehicles[index].process.as_ref().map_or(0, |p| p.pid);
        ends[index] = match signal(pid, Some(Signal::KILL)) {
            Ok(()) => ProcessEnd::Killed { pid },
            Err(err) => ProcessEnd::StillRunning { pid, why: format!("SIGKILL refused: {err}") },
        };
    }
    wait_until_none(&running, &ends, KILL_GRACE).await;
    for index in running(&ends) {
        let pid = run.vehicles[index].process.as_ref().map_or(0, |p| p.pid);
        ends[index] = ProcessEnd::StillRunning { pid, why: format!("alive {KILL_GRACE:?} after SIGKILL") };
    }
    ends
}

async fn wait_until_none(
    running: &impl Fn(&[ProcessEnd]) -> Vec<usize>,
    ends: &[ProcessEnd],
    grace: Duration,
) {
    let deadline = Instant::now() + grace;
    while !running(ends).is_empty() && Instant::now() < deadline {
        tokio::time::sleep(POLL_PERIOD).await;
    }
}
