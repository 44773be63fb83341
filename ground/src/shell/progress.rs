//! The progress line of `ground fly`: mission time against the plans' end and the tracking
//! error now; a bar on a terminal, a log line every half second elsewhere (logs, CI). Each
//! vehicle's error for a few vehicles; the mean and the worst for a swarm.

use std::time::Duration;
use tokio::time::Instant;

/// Up to this many vehicles, the progress line names each one's error.
const PROGRESS_EACH_UP_TO: usize = 5;

pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    last_update: Instant,
}

impl Progress {
    pub fn on_stderr() -> Progress {
        let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
            let bar = indicatif::ProgressBar::hidden();
            bar.set_style(
                indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            bar
        });
        Progress { bar, last_update: Instant::now() }
    }

    /// Whether it is time to show the line again (10 times a second on a terminal, twice
    /// elsewhere); the caller then computes what [`Progress::show`] takes.
    pub fn due(&mut self) -> bool {
        let period = if self.bar.is_some() { Duration::from_millis(100) } else { Duration::from_millis(500) };
        if self.last_update.elapsed() < period {
            return false;
        }
        self.last_update = Instant::now();
        true
    }

    /// Mission time `t_s` of `end_s`, and each vehicle's tracking error now (system id,
    /// metres).
    pub fn show(&self, t_s: f64, end_s: f64, errors_m: &[(u8, f64)]) {
        let errors = progress_errors(errors_m);
        let clock = format!("t = {t_s:6.2} / {end_s:.2} s");
        match &self.bar {
            Some(bar) => {
                if bar.is_hidden() {
                    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                    bar.set_length((end_s * 1000.0) as u64);
                }
                bar.set_prefix(clock);
                bar.set_position((t_s.min(end_s) * 1000.0) as u64);
                bar.set_message(errors);
            }
            None => tracing::info!("{clock}{errors}"),
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The tracking errors for the progress line: each vehicle's for a few, else the mean and
/// the worst with its vehicle.
fn progress_errors(errors_m: &[(u8, f64)]) -> String {
    if errors_m.len() <= PROGRESS_EACH_UP_TO {
        return errors_m.iter().map(|(id, e)| format!("  vehicle {id}: {:5.1} cm", e * 100.0)).collect();
    }
    let mean_m = errors_m.iter().map(|(_, e)| e).sum::<f64>() / errors_m.len() as f64;
    let (worst_id, worst_m) =
        errors_m.iter().copied().fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    format!(
        "  {} vehicles: mean {:5.1} cm, worst {:5.1} cm (vehicle {worst_id})",
        errors_m.len(),
        mean_m * 100.0,
        worst_m * 100.0
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_swarms_progress_shows_the_mean_and_the_worst() {
        let few = progress_errors(&[(1, 0.01), (2, 0.02)]);
        assert_eq!(few, "  vehicle 1:   1.0 cm  vehicle 2:   2.0 cm");
        let many: Vec<(u8, f64)> = (1..=10).map(|id| (id, if id == 7 { 0.05 } else { 0.01 })).collect();
        assert_eq!(progress_errors(&many), "  10 vehicles: mean   1.4 cm, worst   5.0 cm (vehicle 7)");
    }
}
