//! The progress line of `ground fly`: mission time against the plans' end, the tracking
//! error now and how far behind its plan each vehicle is (its CM's lag); a bar on a
//! terminal, a log line every half second elsewhere (logs, CI). Each vehicle's for a few
//! vehicles; the mean and the worst for a swarm.

use std::time::Duration;
use tokio::time::Instant;

/// Up to this many vehicles, the progress line names each one's error.
const PROGRESS_EACH_UP_TO: usize = 5;

/// One vehicle on the progress line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleProgress {
    pub id: u8,
    /// Distance from where its plan is now. [m]
    pub error_m: f64,
    /// Mission time minus its progress time, once estimated. [s]
    pub lag_s: Option<f64>,
}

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

    /// Mission time `t_s` of `end_s`, and each vehicle's error and lag now; `note` (an
    /// overload) after them.
    pub fn show(&self, t_s: f64, end_s: f64, vehicles: &[VehicleProgress], note: Option<&str>) {
        let mut errors = progress_errors(vehicles);
        if let Some(note) = note {
            errors.push_str(" | ");
            errors.push_str(note);
        }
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

/// The vehicles for the progress line: each one's error and lag for a few, else the mean
/// error, the worst with its vehicle, and the worst lag with its vehicle.
fn progress_errors(vehicles: &[VehicleProgress]) -> String {
    let lag =
        |lag_s: Option<f64>| lag_s.map_or(String::new(), |lag_s| format!(", lag {:4.0} ms", lag_s * 1000.0));
    if vehicles.len() <= PROGRESS_EACH_UP_TO {
        return vehicles
            .iter()
            .map(|v| format!("  vehicle {}: {:5.1} cm{}", v.id, v.error_m * 100.0, lag(v.lag_s)))
            .collect();
    }
    let mean_m = vehicles.iter().map(|v| v.error_m).sum::<f64>() / vehicles.len() as f64;
    let worst = vehicles
        .iter()
        .reduce(|a, b| if b.error_m > a.error_m { b } else { a })
        .expect("more than a few vehicles");
    let mut line = format!(
        "  {} vehicles: mean {:5.1} cm, worst {:5.1} cm (vehicle {})",
        vehicles.len(),
        mean_m * 100.0,
        worst.error_m * 100.0,
        worst.id
    );
    let lagging =
        vehicles.iter().filter_map(|v| Some((v.id, v.lag_s?))).reduce(|a, b| if b.1 > a.1 { b } else { a });
    if let Some((id, lag_s)) = lagging {
        line += &format!(", worst lag {:4.0} ms (vehicle {id})", lag_s * 1000.0);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_swarms_progress_shows_the_mean_and_the_worst() {
        let v = |id, error_m, lag_s| VehicleProgress { id, error_m, lag_s };
        let few = progress_errors(&[v(1, 0.01, Some(0.012)), v(2, 0.02, None)]);
        assert_eq!(few, "  vehicle 1:   1.0 cm, lag   12 ms  vehicle 2:   2.0 cm");
        let many: Vec<VehicleProgress> = (1..=10)
            .map(|id| v(id, if id == 7 { 0.05 } else { 0.01 }, Some(if id == 3 { 0.25 } else { 0.0 })))
            .collect();
        assert_eq!(
            progress_errors(&many),
            "  10 vehicles: mean   1.4 cm, worst   5.0 cm (vehicle 7), worst lag  250 ms (vehicle 3)"
        );
        let unestimated: Vec<VehicleProgress> = (1..=6).map(|id| v(id, 0.01, None)).collect();
        assert_eq!(progress_errors(&unestimated), "  6 vehicles: mean   1.0 cm, worst   1.0 cm (vehicle 1)");
    }
}
