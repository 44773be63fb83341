//! Wind: a constant mean plus seeded gusts.
//!
//! Each gust component is a first-order Gauss–Markov process (an Ornstein–Uhlenbeck process
//! sampled exactly): g ← φ·g + σ·√(1 − φ²)·n with φ = exp(−dt/τ) and n standard normal, so
//! its standard deviation is σ and its correlation time τ at any step size. The random
//! source is a ChaCha8 generator from a seed: the same seed gives the same gusts. Wind
//! reaches the vehicle through the body drag, which acts on airspeed.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The wind's parameters, ENU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindModel {
    /// [m/s] Mean wind velocity (the direction the air moves), ENU.
    pub mean_mps: [f64; 3],
    /// [m/s] Standard deviation of the gusts along ENU x, y, z.
    pub gust_std_mps: [f64; 3],
    /// [s] Correlation time of the gusts.
    pub gust_time_constant_s: f64,
}

/// A wind model that makes no sense.
#[derive(Debug, Error, PartialEq)]
pub enum WindError {
    #[error("wind `{field}` {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl WindModel {
    /// No wind at all.
    pub fn calm() -> Self {
        Self::constant(Vector3::zeros())
    }

    /// A steady wind [m/s], ENU.
    pub fn constant(mean_mps: Vector3<f64>) -> Self {
        WindModel { mean_mps: mean_mps.into(), gust_std_mps: [0.0; 3], gust_time_constant_s: 1.0 }
    }

    fn validate(&self) -> Result<(), WindError> {
        if self.mean_mps.iter().any(|v| !v.is_finite()) {
            return Err(WindError::Invalid { field: "mean_mps", reason: "must be finite".into() });
        }
        if self.gust_std_mps.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(WindError::Invalid {
                field: "gust_std_mps",
                reason: "must be non-negative and finite".into(),
            });
        }
        if !(self.gust_time_constant_s.is_finite() && self.gust_time_constant_s > 0.0) {
            return Err(WindError::Invalid {
                field: "gust_time_constant_s",
                reason: format!("must be positive and finite, got {}", self.gust_time_constant_s),
            });
        }
        Ok(())
    }
}

/// A wind process: call [`Wind::advance`] once per physics step.
#[derive(Debug, Clone)]
pub struct Wind {
    model: WindModel,
    /// [m/s] The present gust, ENU.
    gust_mps: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl Wind {
    /// A wind process from `model`, its gusts seeded by `seed`. The first gust is drawn from
    /// the stationary distribution, so statistics do not depend on when one looks.
    pub fn new(model: WindModel, seed: u64) -> Result<Self, WindError> {
        model.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let std = Vector3::from(model.gust_std_mps);
        let gust_mps = normal3(&mut rng).component_mul(&std);
        Ok(Wind { model, gust_mps, rng })
    }

    /// No wind.
    pub fn calm() -> Self {
        Wind { model: WindModel::calm(), gust_mps: Vector3::zeros(), rng: ChaCha8Rng::seed_from_u64(0) }
    }

    /// [m/s] The wind now, ENU.
    pub fn velocity_mps(&self) -> Vector3<f64> {
        Vector3::from(self.model.mean_mps) + self.gust_mps
    }

    /// Moves the gusts on by `dt_s` [s] (nothing for a non-positive or non-finite step) and
    /// returns the wind [m/s], ENU.
    pub fn advance(&mut self, dt_s: f64) -> Vector3<f64> {
        let std = Vector3::from(self.model.gust_std_mps);
        if dt_s.is_finite() && dt_s > 0.0 && std != Vector3::zeros() {
            let phi = (-dt_s / self.model.gust_time_constant_s).exp();
            let noise = normal3(&mut self.rng);
            let kick = (1.0 - phi * phi).sqrt();
            self.gust_mps = self.gust_mps * phi + noise.component_mul(&std) * kick;
        }
        self.velocity_mps()
    }

    /// The parameters.
    pub fn model(&self) -> &WindModel {
        &self.model
    }
}

/// Three independent standard normal samples (Box–Muller; rand 0.8 has no normal
/// distribution without rand_distr).
fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let mut pair = || {
        // 1 − U is in (0, 1], so the logarithm is finite.
        let u1: f64 = 1.0 - rng.r#gen::<f64>();
        let u2: f64 = rng.r#gen::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let theta = std::f64::consts::TAU * u2;
        (r * theta.cos(), r * theta.sin())
    };
    let (a, b) = pair();
    let (c, _) = pair();
    Vector3::new(a, b, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gusty() -> WindModel {
        WindModel { mean_mps: [1.0, 0.0, 0.0], gust_std_mps: [0.5, 0.5, 0.2], gust_time_constant_s: 2.0 }
    }

    #[test]
    fn the_same_seed_gives_the_same_gusts() {
        let mut a = Wind::new(gusty(), 7).unwrap();
        let mut b = Wind::new(gusty(), 7).unwrap();
        let mut c = Wind::new(gusty(), 8).unwrap();
        let mut differs = false;
        for _ in 0..1000 {
            let (wa, wb, wc) = (a.advance(1e-3), b.advance(1e-3), c.advance(1e-3));
            assert_eq!(wa, wb);
            differs |= wa != wc;
        }
        assert!(differs);
    }

    #[test]
    fn gusts_have_the_requested_mean_and_spread() {
        let mut w = Wind::new(gusty(), 1).unwrap();
        // 2000 s at 10 ms is 1000 correlation times: enough for about 5 % on the std.
        let n = 200_000;
        let (mut sum, mut sum_sq) = (Vector3::zeros(), Vector3::zeros());
        for _ in 0..n {
            let v = w.advance(0.01);
            sum += v;
            sum_sq += v.component_mul(&v);
        }
        let mean = sum / n as f64;
        let var = sum_sq / n as f64 - mean.component_mul(&mean);
        assert!((mean.x - 1.0).abs() < 0.1 && mean.y.abs() < 0.1, "mean {mean}");
        assert!((var.x.sqrt() - 0.5).abs() < 0.05, "std {}", var.x.sqrt());
        assert!((var.z.sqrt() - 0.2).abs() < 0.02, "std {}", var.z.sqrt());
    }

    #[test]
    fn calm_and_constant_wind_do_not_move() {
        let mut w = Wind::new(WindModel::constant(Vector3::new(0.0, 2.0, 0.0)), 3).unwrap();
        for _ in 0..10 {
            assert_eq!(w.advance(0.1), Vector3::new(0.0, 2.0, 0.0));
        }
        assert_eq!(Wind::calm().advance(1.0), Vector3::zeros());
    }

    #[test]
    fn bad_models_are_refused() {
        let mut m = gusty();
        m.gust_time_constant_s = 0.0;
        assert!(Wind::new(m, 0).is_err());
        let mut m = gusty();
        m.gust_std_mps[1] = -1.0;
        assert!(Wind::new(m, 0).is_err());
    }
}
