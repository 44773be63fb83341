//! The X mixer: collective thrust and body torques → rotor speeds, with saturation.
//!
//! Unsaturated, the mix is the exact inverse of the physics' rotor geometry (the four rows
//! thrust, roll, pitch, yaw are orthogonal for an X, so the inverse is a sum of scaled
//! rows). When a rotor would leave its thrust range, priorities decide what gives: the
//! collective thrust is kept (clamped to what four rotors can make), then as much roll and
//! pitch torque as fits (scaled together, so the torque keeps its direction), and yaw gets
//! whatever is left. Yaw is the weakest and least urgent axis on a quadrotor.

use crate::model::{ROTOR_COUNT, VehicleModel};
use nalgebra::{Vector3, Vector4};

/// Rotor speeds and how much of the demand they deliver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixerOutput {
    /// [rad/s] Rotor speed commands, PX4 quad X order, within the model's range.
    pub rotor_speeds_radps: [f64; ROTOR_COUNT],
    /// [N] Collective thrust delivered.
    pub collective_thrust_n: f64,
    /// Fraction of the roll/pitch torque delivered, in [0, 1].
    pub roll_pitch_scale: f64,
    /// Fraction of the yaw torque delivered, in [0, 1].
    pub yaw_scale: f64,
}

impl MixerOutput {
    /// Some demand could not be met.
    pub fn saturated(&self) -> bool {
        self.roll_pitch_scale < 1.0 || self.yaw_scale < 1.0
    }
}

/// The mixer for one model.
#[derive(Debug, Clone)]
pub struct Mixer {
    /// [(rad/s)²/N] 1/k_thrust.
    k_thrust_inv: f64,
    /// [N] Per-rotor thrust range.
    rotor_thrust_min_n: f64,
    rotor_thrust_max_n: f64,
    rotor_speed_min_radps: f64,
    rotor_speed_max_radps: f64,
    /// [N/(N·m)] Per-rotor thrust per unit torque about body x, y, z.
    roll_row: Vector4<f64>,
    pitch_row: Vector4<f64>,
    yaw_row: Vector4<f64>,
}

impl Mixer {
    pub fn new(model: &VehicleModel) -> Self {
        let rotors = model.rotors();
        // Physics: τx = Σ y·f, τy = −Σ x·f, τz = (k_drag/k_thrust)·Σ s·f. Each row's
        // pseudo-inverse is row / |row|², since the rows are orthogonal.
        let tx = Vector4::from_fn(|i, _| rotors[i].position_m.y);
        let ty = Vector4::from_fn(|i, _| -rotors[i].position_m.x);
        let tz = Vector4::from_fn(|i, _| rotors[i].yaw_torque_sign * model.torque_to_thrust_m());
        Mixer {
            k_thrust_inv: 1.0 / model.thrust_coefficient_n_per_radps2,
            rotor_thrust_min_n: model.rotor_thrust_n(model.rotor_speed_min_radps),
            rotor_thrust_max_n: model.rotor_thrust_n(model.rotor_speed_max_radps),
            rotor_speed_min_radps: model.rotor_speed_min_radps,
            rotor_speed_max_radps: model.rotor_speed_max_radps,
            roll_row: tx / tx.norm_squared(),
            pitch_row: ty / ty.norm_squared(),
            yaw_row: tz / tz.norm_squared(),
        }
    }

    /// Rotor speeds for `collective_thrust_n` [N] and `torque_nm` [N·m] (body FLU).
    /// Non-finite demands count as zero.
    pub fn mix(&self, collective_thrust_n: f64, torque_nm: &Vector3<f64>) -> MixerOutput {
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (lo, hi) = (self.rotor_thrust_min_n, self.rotor_thrust_max_n);
        let n = ROTOR_COUNT as f64;
        let thrust_n = finite(collective_thrust_n).clamp(n * lo, n * hi);
        let base = Vector4::repeat(thrust_n / n);
        let roll_pitch = self.roll_row * finite(torque_nm.x) + self.pitch_row * finite(torque_nm.y);
        let yaw = self.yaw_row * finite(torque_nm.z);

        let with_roll_pitch = base + roll_pitch;
        let full = with_roll_pitch + yaw;
        // The common case, everything fits with and without yaw, is one pass of comparisons
        // without branches or divisions (the scaled sums below are these same sums then).
        let fits = |v: &Vector4<f64>| v.iter().fold(true, |ok, f| ok & (*f >= lo) & (*f <= hi));
        let (rotor_thrust, roll_pitch_scale, yaw_scale) = if fits(&with_roll_pitch) & fits(&full) {
            (full, 1.0, 1.0)
        } else {
            let roll_pitch_scale = max_scale(&base, &roll_pitch, lo, hi);
            let with_roll_pitch = base + roll_pitch * roll_pitch_scale;
            let yaw_scale = max_scale(&with_roll_pitch, &yaw, lo, hi);
            (with_roll_pitch + yaw * yaw_scale, roll_pitch_scale, yaw_scale)
        };

        let (speed_min, speed_max) = (self.rotor_speed_min_radps, self.rotor_speed_max_radps);
        let rotor_speeds_radps = rotor_thrust.map(|f| {
            // The model's validation ordered the bounds: no need for `f64::clamp`'s check.
            let speed = (f.max(0.0) * self.k_thrust_inv).sqrt();
            let speed = if speed < speed_min { speed_min } else { speed };
            if speed > speed_max { speed_max } else { speed }
        });
        MixerOutput {
            rotor_speeds_radps: rotor_speeds_radps.into(),
            collective_thrust_n: thrust_n,
            roll_pitch_scale,
            yaw_scale,
        }
    }

    /// [N] The collective thrust range four rotors can make.
    pub fn collective_thrust_range_n(&self) -> (f64, f64) {
        let n = ROTOR_COUNT as f64;
        (n * self.rotor_thrust_min_n, n * self.rotor_thrust_max_n)
    }
}

/// The largest s in [0, 1] with lo ≤ base + s·delta ≤ hi for every rotor (base is inside).
fn max_scale(base: &Vector4<f64>, delta: &Vector4<f64>, lo: f64, hi: f64) -> f64 {
    // The common case, everything fits, needs no division.
    if base.iter().zip(delta.iter()).all(|(b, d)| (lo..=hi).contains(&(b + d))) {
        return 1.0;
    }
    let mut s: f64 = 1.0;
    for (b, d) in base.iter().zip(delta.iter()) {
        if *d > 0.0 {
            s = s.min((hi - b) / d);
        } else if *d < 0.0 {
            s = s.min((lo - b) / d);
        }
    }
    s.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Quadrotor, State};

    fn crazyflie() -> VehicleModel {
        VehicleModel::builtin("crazyflie").unwrap()
    }

    /// Thrust and torque the physics makes from rotor speeds, by the physics' own formulas:
    /// one step of 1 ns with rotors already at speed reads them back through the response.
    fn thrust_and_torque(model: &VehicleModel, speeds: [f64; 4]) -> (f64, Vector3<f64>) {
        let thrust: f64 = speeds.iter().map(|w| model.rotor_thrust_n(*w)).sum();
        let dt = 1e-9;
        let mut quad = Quadrotor::with_state(
            model.clone(),
            State { rotor_speeds_radps: speeds, ..State::at_rest(Vector3::z() * 10.0) },
        );
        quad.step(dt, speeds, Vector3::zeros());
        let torque = model.inertia_kg_m2() * quad.state().angular_velocity_radps / dt;
        (thrust, torque)
    }

    #[test]
    fn unsaturated_mixing_inverts_the_physics() {
        let m = crazyflie();
        let mixer = Mixer::new(&m);
        let demand_torque = Vector3::new(2e-4, -1.5e-4, 3e-5);
        let out = mixer.mix(0.3, &demand_torque);
        assert!(!out.saturated(), "{out:?}");
        let (thrust, torque) = thrust_and_torque(&m, out.rotor_speeds_radps);
        assert!((thrust - 0.3).abs() < 1e-12);
        assert!((torque - demand_torque).norm() < 1e-9, "{torque} vs {demand_torque}");
    }

    #[test]
    fn yaw_gives_way_before_roll_and_pitch_and_thrust_is_kept() {
        let m = crazyflie();
        let mixer = Mixer::new(&m);
        let hover_n = m.weight_n();
        // A modest roll with an impossible yaw: roll kept in full, yaw cut.
        let out = mixer.mix(hover_n, &Vector3::new(5e-4, 0.0, 1.0));
        assert_eq!(out.roll_pitch_scale, 1.0);
        assert!(out.yaw_scale < 0.01);
        let (thrust, torque) = thrust_and_torque(&m, out.rotor_speeds_radps);
        assert!((thrust - hover_n).abs() < 1e-12);
        assert!((torque.x - 5e-4).abs() < 1e-9 && torque.z > 0.0, "{torque}");

        // An impossible roll/pitch: scaled together, direction kept, no yaw left.
        let demand = Vector3::new(0.3, -0.4, 1e-5);
        let out = mixer.mix(hover_n, &demand);
        assert!(out.roll_pitch_scale > 0.0 && out.roll_pitch_scale < 1.0);
        let (thrust, torque) = thrust_and_torque(&m, out.rotor_speeds_radps);
        assert!((thrust - hover_n).abs() < 1e-12);
        let xy = torque.xy();
        assert!((xy.normalize() - demand.xy().normalize()).norm() < 1e-9, "{torque}");
    }

    #[test]
    fn speeds_stay_in_range_whatever_is_asked() {
        let m = crazyflie();
        let mixer = Mixer::new(&m);
        for thrust in [-1.0, 0.0, 0.1, 0.3, 0.6, 10.0, f64::NAN] {
            for torque in [
                Vector3::new(1.0, 1.0, 1.0),
                Vector3::new(-1.0, 0.5, -1.0),
                Vector3::new(f64::NAN, 0.0, f64::INFINITY),
                Vector3::zeros(),
            ] {
                let out = mixer.mix(thrust, &torque);
                for w in out.rotor_speeds_radps {
                    assert!((0.0..=2500.0).contains(&w), "{thrust} {torque}: {w}");
                }
            }
        }
    }
}
