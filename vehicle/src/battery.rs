//! The flight battery: charge drains with the electrical power drawn.
//!
//! Each rotor's shaft power is its drag torque times its speed, k_drag·ω³; the battery
//! supplies that over the propulsion efficiency plus a constant avionics load. The pack is
//! an open-circuit voltage (a LiPo discharge curve against state of charge) behind an
//! internal resistance, so the voltage sags under load. Feeds BATTERY_STATUS, SYS_STATUS
//! and the low-battery failsafe later.

use crate::model::{BatteryModel, VehicleModel};

/// A LiPo cell's open-circuit voltage [V] at state of charge 0 %, 5 %, …, 100 %, at rest,
/// 25 °C (typical published curves: steep below 10 %, flat around 3.8 V, rising to 4.2 V).
const CELL_OCV_V: [f64; 21] = [
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.78, 3.79, 3.80, 3.82, 3.84, 3.87, 3.89, 3.92, 3.95, 3.98,
    4.02, 4.06, 4.13, 4.20,
];

/// [V] One cell's open-circuit voltage at `state_of_charge` (clamped to [0, 1]), linear
/// between the table's points (evenly spaced, so the segment is found by index: this runs
/// every physics step).
pub fn cell_open_circuit_voltage_v(state_of_charge: f64) -> f64 {
    let soc = if state_of_charge.is_nan() { 0.0 } else { state_of_charge.clamp(0.0, 1.0) };
    let segments = (CELL_OCV_V.len() - 1) as f64;
    let x = soc * segments;
    // x ≥ 0, so truncation is the floor.
    let i = (x as usize).min(CELL_OCV_V.len() - 2);
    let frac = x - i as f64;
    CELL_OCV_V[i] + (CELL_OCV_V[i + 1] - CELL_OCV_V[i]) * frac
}

/// [W] Shaft power of the rotors at `rotor_speeds_radps`: Σ k_drag·|ω|³.
pub fn shaft_power_w(model: &VehicleModel, rotor_speeds_radps: &[f64; 4]) -> f64 {
    rotor_speeds_radps.iter().map(|w| model.drag_torque_coefficient_nm_per_radps2 * w.abs() * w * w).sum()
}

/// [W] What the battery supplies with the rotors at `rotor_speeds_radps`: shaft power over
/// the propulsion efficiency, plus avionics.
pub fn electrical_power_w(model: &VehicleModel, rotor_speeds_radps: &[f64; 4]) -> f64 {
    shaft_power_w(model, rotor_speeds_radps) / model.battery.propulsion_efficiency
        + model.battery.avionics_power_w
}

/// A battery's charge and its last electrical state.
#[derive(Debug, Clone, PartialEq)]
pub struct Battery {
    model: BatteryModel,
    /// [mAh] Drawn since full.
    consumed_mah: f64,
    /// [A] Current of the last step.
    current_a: f64,
    /// [V] Terminal voltage of the last step.
    voltage_v: f64,
}

impl Battery {
    /// A full battery, at rest.
    pub fn new(model: BatteryModel) -> Self {
        Self::with_state_of_charge(model, 1.0)
    }

    /// A battery at `state_of_charge` in [0, 1] (clamped), at rest.
    pub fn with_state_of_charge(model: BatteryModel, state_of_charge: f64) -> Self {
        let soc = if state_of_charge.is_nan() { 1.0 } else { state_of_charge.clamp(0.0, 1.0) };
        let mut battery =
            Battery { consumed_mah: (1.0 - soc) * model.capacity_mah, model, current_a: 0.0, voltage_v: 0.0 };
        battery.voltage_v = battery.open_circuit_voltage_v();
        battery
    }

    /// Draws `electrical_power_w` [W] for `dt_s` [s]. Non-finite or non-positive inputs
    /// draw nothing. An empty battery supplies no current.
    pub fn step(&mut self, dt_s: f64, electrical_power_w: f64) {
        let power_w = if electrical_power_w.is_finite() { electrical_power_w.max(0.0) } else { 0.0 };
        // This runs every physics step, and the charge drawn feeds the next step's voltage:
        // the divisions are by constants (reciprocals the processor works out ahead), so
        // none of them waits on the charge.
        let state_of_charge = 1.0 - self.consumed_mah * (1.0 / self.model.capacity_mah);
        let ocv_v = self.model.cell_count as f64 * cell_open_circuit_voltage_v(state_of_charge);
        let r_ohm = self.model.internal_resistance_ohm;
        // P = (V_oc − I·R)·I; take the smaller root. Beyond the pack's maximum power
        // (V_oc²/4R) it delivers what it can, at half its open-circuit voltage.
        let current_a = if self.is_depleted() {
            0.0
        } else if r_ohm <= 0.0 {
            power_w / ocv_v
        } else {
            let half_conductance = 0.5 / r_ohm;
            let discriminant = ocv_v * ocv_v - 4.0 * r_ohm * power_w;
            if discriminant > 0.0 {
                (ocv_v - discriminant.sqrt()) * half_conductance
            } else {
                ocv_v * half_conductance
            }
        };
        self.current_a = current_a;
        self.voltage_v = ocv_v - current_a * r_ohm;
        if dt_s.is_finite() && dt_s > 0.0 {
            // 1 A for 1 s is 1000/3600 mAh.
            self.consumed_mah = (self.consumed_mah + current_a * (dt_s / 3.6)).min(self.model.capacity_mah);
        }
    }

    /// Charge left, in [0, 1].
    pub fn state_of_charge(&self) -> f64 {
        (1.0 - self.consumed_mah / self.model.capacity_mah).clamp(0.0, 1.0)
    }

    /// [%] Charge left, 0 to 100 (BATTERY_STATUS.battery_remaining).
    pub fn remaining_percent(&self) -> f64 {
        100.0 * self.state_of_charge()
    }

    /// No charge left.
    pub fn is_depleted(&self) -> bool {
        self.consumed_mah >= self.model.capacity_mah
    }

    /// [mAh] Drawn since full (BATTERY_STATUS.current_consumed).
    pub fn consumed_mah(&self) -> f64 {
        self.consumed_mah
    }

    /// [A] Current in the last step.
    pub fn current_a(&self) -> f64 {
        self.current_a
    }

    /// [V] Terminal voltage in the last step (under load).
    pub fn voltage_v(&self) -> f64 {
        self.voltage_v
    }

    /// [V] Pack voltage with no load at the present charge.
    pub fn open_circuit_voltage_v(&self) -> f64 {
        self.model.cell_count as f64 * cell_open_circuit_voltage_v(self.state_of_charge())
    }

    /// The parameters.
    pub fn model(&self) -> &BatteryModel {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crazyflie() -> VehicleModel {
        VehicleModel::builtin("crazyflie").unwrap()
    }

    #[test]
    fn the_voltage_curve_rises_with_charge() {
        let mut last = 0.0;
        for i in 0..=100 {
            let v = cell_open_circuit_voltage_v(i as f64 / 100.0);
            assert!(v > last, "at {i} %: {v} after {last}");
            last = v;
        }
        assert_eq!(cell_open_circuit_voltage_v(1.0), 4.2);
        assert_eq!(cell_open_circuit_voltage_v(2.0), 4.2);
        assert_eq!(cell_open_circuit_voltage_v(-1.0), 3.27);
    }

    #[test]
    fn drains_monotonically_and_faster_at_higher_power() {
        let m = crazyflie();
        let mut low = Battery::new(m.battery.clone());
        let mut high = Battery::new(m.battery.clone());
        let (mut last_low, mut last_high) = (low.state_of_charge(), high.state_of_charge());
        for _ in 0..10_000 {
            low.step(0.01, 3.0);
            high.step(0.01, 9.0);
            assert!(low.state_of_charge() < last_low);
            assert!(high.state_of_charge() < last_high);
            assert!(high.voltage_v() < low.voltage_v());
            (last_low, last_high) = (low.state_of_charge(), high.state_of_charge());
        }
        assert!(high.consumed_mah() > 2.5 * low.consumed_mah());
    }

    #[test]
    fn the_charge_drawn_is_the_energy_over_the_voltage() {
        // 3.7 W from an ideal 1S pack (no resistance) near 4.2 V for 1 s: I = P/V.
        let mut model = crazyflie().battery;
        model.internal_resistance_ohm = 0.0;
        let mut b = Battery::new(model);
        b.step(1.0, 4.2);
        assert!((b.current_a() - 1.0).abs() < 1e-12);
        assert!((b.consumed_mah() - 1.0 / 3.6).abs() < 1e-12);
    }

    #[test]
    fn crazyflie_hovers_for_about_seven_minutes() {
        let m = crazyflie();
        let hover = [m.hover_rotor_speed_radps(); 4];
        let p = electrical_power_w(&m, &hover);
        assert!((6.0..9.0).contains(&p), "hover power {p} W");
        let mut b = Battery::new(m.battery.clone());
        let mut t_s = 0.0;
        while !b.is_depleted() && t_s < 3600.0 {
            b.step(0.1, p);
            t_s += 0.1;
        }
        assert!((5.0 * 60.0..9.0 * 60.0).contains(&t_s), "flight time {t_s} s");
        // Empty supplies nothing and stays at zero.
        b.step(1.0, p);
        assert_eq!((b.current_a(), b.remaining_percent()), (0.0, 0.0));
    }

    #[test]
    fn bad_inputs_draw_nothing() {
        let mut b = Battery::new(crazyflie().battery);
        b.step(f64::NAN, 5.0);
        b.step(1.0, f64::NAN);
        b.step(-1.0, 5.0);
        b.step(1.0, -5.0);
        assert_eq!(b.consumed_mah(), 0.0);
    }

    #[test]
    fn power_grows_with_the_cube_of_rotor_speed() {
        let m = crazyflie();
        let p1 = shaft_power_w(&m, &[1000.0; 4]);
        let p2 = shaft_power_w(&m, &[2000.0; 4]);
        assert!((p2 / p1 - 8.0).abs() < 1e-12);
    }
}
