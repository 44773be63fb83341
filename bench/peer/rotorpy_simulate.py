#!/usr/bin/env python3
"""Benchmark peer: rotorpy closed-loop simulation of the paper trajectory.

Flies rotorpy's Crazyflie model (``rotorpy.vehicles.crazyflie_params.
quad_params``, ``rotorpy.vehicles.multirotor.Multirotor``, default
'cmd_motor_speeds' abstraction, aero=True, RK45 per step) with its geometric
controller (``rotorpy.controllers.quadrotor_control.SE3Control``) along its
``MinSnap`` trajectory through the paper waypoints

    (0,1,0) (1,1,1) (0.5,1,2) (0.5,1,3) (0,2,3), v_avg = 0.5 m/s

inside ``rotorpy.environments.Environment`` (default world, no wind, default
IMU / mocap / null estimator, ``sim_rate`` Hz fixed step) and prints JSON:
wall time, simulated time, real-time factor, the step, and the position
tracking error |x(t) - x_des(t)| (RMS and max) against the trajectory's flat
output over the trajectory's duration.

Headless: matplotlib is forced to the Agg backend, and Environment.run is
called with plot / animation / verbose off and no file name, so nothing is
drawn or written. The vehicle starts hovering at the first waypoint.
numpy's global RNG (used only by the sensor models, which do not feed the
controller here) is seeded, so the run is deterministic apart from wall
times.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from importlib.metadata import version

os.environ.setdefault("MPLBACKEND", "Agg")
import matplotlib  # noqa: E402

matplotlib.use("Agg", force=True)

import numpy as np  # noqa: E402

from rotorpy.controllers.quadrotor_control import SE3Control  # noqa: E402
from rotorpy.environments import Environment  # noqa: E402
from rotorpy.trajectories.minsnap import MinSnap  # noqa: E402
from rotorpy.vehicles.crazyflie_params import quad_params  # noqa: E402
from rotorpy.vehicles.multirotor import Multirotor  # noqa: E402

PAPER_WAYPOINTS = [[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0],
                   [0.5, 1.0, 3.0], [0.0, 2.0, 3.0]]


def hover_state(x0: np.ndarray) -> dict:
    """Multirotor's default initial state (level, at rest, rotors at hover
    speed sqrt(m g / (4 k_eta))) moved to x0."""
    w_hover = np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
    return {"x": np.array(x0, dtype=float), "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
            "wind": np.zeros(3), "rotor_speeds": np.full(4, w_hover)}


def run_once(traj: MinSnap, sim_rate: float, t_final: float, seed: int,
             count_rhs: bool = False):
    """One full Environment.run; returns (result, wall seconds, RHS calls).

    With count_rhs the vehicle's ODE right-hand side is wrapped to count its
    evaluations (RK45 is adaptive inside each fixed step); that run is not
    used for timing.
    """
    np.random.seed(seed)
    vehicle = Multirotor(quad_params,
                         initial_state=hover_state(traj.update(0.0)["x"]))
    calls = [0]
    if count_rhs:
        rhs = vehicle._s_dot_fn

        def counted(*a, **k):
            calls[0] += 1
            return rhs(*a, **k)
        vehicle._s_dot_fn = counted
    env = Environment(vehicle=vehicle, controller=SE3Control(quad_params),
                      trajectory=traj, sim_rate=sim_rate)
    t0 = time.perf_counter()
    result = env.run(t_final=t_final, terminate=False, plot=False,
                     animate_bool=False, verbose=False, fname=None)
    wall = time.perf_counter() - t0
    return result, wall, calls[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-rate", type=float, default=100.0,
                    help="simulation / control rate, Hz (100)")
    ap.add_argument("--v-avg", type=float, default=0.5,
                    help="MinSnap average speed, m/s (0.5)")
    ap.add_argument("--t-final", type=float, default=None,
                    help="simulated time, s (default: trajectory duration)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="full simulations to time; min/median reported (3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--indent", type=int, default=None)
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.sim_rate <= 0:
        ap.error("need --repeats >= 1 and --sim-rate > 0")

    points = np.array(PAPER_WAYPOINTS)
    traj = MinSnap(points, v_avg=args.v_avg, verbose=False)
    t_traj = float(traj.t_keyframes[-1])
    t_final = t_traj if args.t_final is None else args.t_final

    walls = []
    for _ in range(args.repeats):
        result, wall, _ = run_once(traj, args.sim_rate, t_final, args.seed)
        walls.append(wall)
    counted, _, rhs_calls = run_once(traj, args.sim_rate, t_final, args.seed,
                                     count_rhs=True)
    deterministic = bool(np.array_equal(counted["state"]["x"],
                                        result["state"]["x"]))

    t = result["time"]
    err = np.linalg.norm(result["state"]["x"] - result["flat"]["x"], axis=1)
    on_path = t <= t_traj + 1e-9
    e = err[on_path]
    sim_time = float(t[-1])
    wall_min, wall_med = min(walls), statistics.median(walls)
    steps = int(len(t) - 1)

    out = {
        "peer": "rotorpy",
        "rotorpy_version": version("rotorpy"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": version("scipy"),
        "setup": {
            "waypoints": PAPER_WAYPOINTS,
            "v_avg": args.v_avg,
            "vehicle": "Multirotor(crazyflie_params.quad_params), "
                       "cmd_motor_speeds, aero=True, RK45 (solve_ivp) per step",
            "controller": "SE3Control(quad_params)",
            "trajectory": "MinSnap(points, v_avg)",
            "environment": "Environment(sim_rate), default world/IMU/mocap, "
                           "no wind, NullEstimator, use_mocap=False",
            "initial_state": "hover at first waypoint",
            "seed": args.seed,
        },
        "sim_rate_hz": args.sim_rate,
        "step_s": 1.0 / args.sim_rate,
        "steps": steps,
        "trajectory_time_s": t_traj,
        "sim_time_s": sim_time,
        "exit": result["exit"].value,
        "rhs_evaluations": rhs_calls,  # RK45 stages + 1/step for the IMU
        "rhs_evaluations_per_step": rhs_calls / steps,
        "deterministic": deterministic,
        "wall_time_s": {"repeats": args.repeats, "min": wall_min,
                        "median": wall_med, "all": walls},
        "real_time_factor": {"best": sim_time / wall_min,
                             "median": sim_time / wall_med},
        "step_us": {"best": wall_min / steps * 1e6,
                    "median": wall_med / steps * 1e6},
        "tracking_error_m": {
            "samples": int(e.size),
            "window_s": [0.0, min(t_traj, sim_time)],
            "rms": float(np.sqrt(np.mean(e**2))),
            "max": float(e.max()),
            "t_at_max": float(t[on_path][np.argmax(e)]),
            "final": float(err[-1]),
        },
    }
    json.dump(out, sys.stdout, indent=args.indent)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
