//! Planned trajectories flown by the simulated vehicle, without sockets: the ground's plan
//! sampled every physics step as the setpoint of the vehicle's tracking controller (TT).

use nalgebra::Vector3;
use rendezvous_ground::mission::flight_log::{TrackSample, VehicleLog};
use rendezvous_ground::planning::plan::Trajectory;
use rendezvous_ground::planning::team::VehiclePlan;
use rendezvous_vehicle::{Controller, Quadrotor, Setpoint, VehicleModel};

/// What one flight measured.
#[derive(Debug, Clone)]
pub struct FlightRecord {
    /// Physics step. [s]
    pub dt_s: f64,
    /// Position after every step, ENU. [m]
    pub positions_m: Vec<Vector3<f64>>,
    /// Velocity after every step, ENU. [m/s]
    pub velocities_mps: Vec<Vector3<f64>>,
    /// The plan's position at the same instants. [m]
    pub planned_m: Vec<Vector3<f64>>,
}

impl FlightRecord {
    /// Time of sample `k`. [s]
    pub fn time_s(&self, k: usize) -> f64 {
        (k + 1) as f64 * self.dt_s
    }

    /// RMS and maximum distance from the plan over the first `until_s` seconds. [m]
    pub fn tracking_error_m(&self, until_s: f64) -> (f64, f64) {
        let errors: Vec<f64> = (0..self.positions_m.len())
            .take_while(|&k| self.time_s(k) <= until_s + 1e-9)
            .map(|k| (self.positions_m[k] - self.planned_m[k]).norm())
            .collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        (rms, errors.iter().copied().fold(0.0, f64::max))
    }

    /// This flight as the ground logs one, for `plan` (the vehicle's plan this record flew):
    /// every step a [`TrackSample`] at its mission time (the plan starts at 0, as on the
    /// ground). The log's measures are then the ground's own. Arrival,
    /// [`VehicleLog::arrival_time_s`], is when the vehicle crossed into the arrival radius of
    /// the plan's last waypoint for good, interpolated in distance between the last step
    /// outside and the first step of the final stay inside; the time of that first step
    /// would be later by less than one step (`dt_s`). The ground interpolates because its
    /// samples are telemetry, 20 ms apart at 50 Hz.
    pub fn vehicle_log(&self, plan: &VehiclePlan) -> VehicleLog {
        let mut log = VehicleLog::of_plan(plan);
        log.samples = (0..self.positions_m.len())
            .map(|k| TrackSample {
                mission_time_s: self.time_s(k),
                position_m: self.positions_m[k],
                velocity_mps: self.velocities_mps[k],
                attitude: None,
            })
            .collect();
        log
    }
}

/// Flies `plan` from a hover at its start for its duration plus `hold_s`, the setpoint being
/// the plan's position, velocity, acceleration and yaw at every step (held at the end).
pub fn fly_plan(model: &VehicleModel, plan: &Trajectory, dt_s: f64, hold_s: f64) -> FlightRecord {
    let start = plan.eval(0.0);
    let mut quad = Quadrotor::hovering(model.clone(), start.position_m);
    let mut controller = Controller::new(model);
    let steps = ((plan.total_time_s() + hold_s) / dt_s).round() as usize;
    let mut record = FlightRecord {
        dt_s,
        positions_m: Vec::with_capacity(steps),
        velocities_mps: Vec::with_capacity(steps),
        planned_m: Vec::with_capacity(steps),
    };
    for k in 0..steps {
        let desired = plan.eval(k as f64 * dt_s);
        let setpoint = Setpoint::trajectory(
            desired.position_m,
            desired.velocity_mps,
            desired.acceleration_mps2,
            desired.yaw_rad,
        );
        let command = controller.update(quad.state(), &setpoint, dt_s);
        quad.step(dt_s, command, Vector3::zeros());
        record.positions_m.push(quad.state().position_m);
        record.velocities_mps.push(quad.state().velocity_mps);
        record.planned_m.push(plan.eval((k + 1) as f64 * dt_s).position_m);
    }
    record
}
