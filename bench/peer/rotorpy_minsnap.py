#!/usr/bin/env python3
"""Benchmark peer: rotorpy's minimum-snap trajectory generator.

Reads a JSON problem set (stdin, or the file given as the first argument)::

    {"problems": [{"name": "paper",
                   "waypoints": [[0,1,0], [1,1,1], ...],
                   "v_avg": 0.5,
                   "repeats": 20,
                   "v_max": 3.0,          # optional, rotorpy default 3
                   "yaw_angles": [...]}]} # optional, rotorpy default: all 0

For every problem it builds ``rotorpy.trajectories.minsnap.MinSnap`` (rotorpy
3.0.0) ``repeats`` times, timing each construction with
``time.perf_counter``, and writes one JSON document to stdout with, per
problem: the segment times rotorpy allocated, the total duration, the snap
cost J = int_0^T |p''''(t)|^2 dt (total and per axis) integrated numerically
from the snap that ``MinSnap.update(t)['x_ddddot']`` returns (16 panels
per segment, 4-point Gauss-Legendre each: 64 samples per segment), the same
cost computed exactly from rotorpy's polynomial coefficients as a
cross-check, the cost of the exact optimum of the same equality-constrained
problem (rotorpy's own cost and constraint matrices, solved via KKT), the
positions at the waypoint times, the derivatives at both ends, and the
construction timings (min / median / mean, microseconds).

rotorpy's conventions (read from rotorpy/trajectories/minsnap.py):
  * piecewise polynomials of degree 7 (8 coefficients per segment per axis);
  * segment time  dt_i = |p_{i+1} - p_i| / v_avg  (distance / average speed);
  * start and end: velocity = v_start / v_end (default 0), acceleration = 0,
    jerk = 0; snap is free at the ends;
  * interior waypoints: position interpolated, continuity of velocity,
    acceleration, jerk and snap;
  * one inequality per segment and axis: v(dt/2) <= v_max (upper side only);
  * x, y, z and yaw are four independent dense QPs solved by cvxopt; yaw is
    solved even when no yaw_angles are given (then all zero).

Deterministic: no randomness is involved; the output only varies in timings.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from importlib.metadata import version

import numpy as np

from rotorpy.trajectories.minsnap import H_fun, MinSnap, get_1d_constraints

# rotorpy drops a waypoint closer than this to its predecessor (minsnap.py,
# ``seg_mask = ... seg_dist > 1e-1``) but still allocates times from the
# unmasked distances, so such input would be silently mis-timed. Refuse it.
ROTORPY_MIN_SEGMENT = 0.1
GAUSS_NODES = 4


def snap_cost_from_update(traj: MinSnap, panels: int) -> np.ndarray:
    """Per-axis int |snap|^2 dt from MinSnap.update(t)['x_ddddot'] samples.

    Each segment [t_i, t_i + dt_i] is split into ``panels`` equal panels and
    each panel is integrated with 4-point Gauss-Legendre (nodes strictly
    inside the panel, so update()'s segment lookup is never ambiguous at a
    knot). snap^2 is a degree-6 polynomial, which 4-point Gauss-Legendre
    integrates exactly, so this agrees with the coefficient formula to
    rounding error unless update() evaluates something else.
    """
    if panels < 1:
        raise ValueError("panels per segment must be >= 1")
    nodes, weights = np.polynomial.legendre.leggauss(GAUSS_NODES)
    # Panel-local abscissae in [0, 1] along the segment, and weights.
    edges = np.arange(panels)[:, None]
    frac = ((edges + 0.5 * (nodes[None, :] + 1.0)) / panels).ravel()
    wfrac = np.tile(0.5 * weights / panels, panels)
    per_axis = np.zeros(3)
    for t0, dt in zip(traj.t_keyframes[:-1], traj.delta_t):
        snap = np.array([traj.update(t0 + f * dt)["x_ddddot"] for f in frac])
        per_axis += dt * (wfrac @ snap**2)
    return per_axis


def snap_cost_exact(traj: MinSnap) -> np.ndarray:
    """Per-axis int |snap|^2 dt, exact, from rotorpy's polynomial coefficients.

    traj.x_poly[i, axis] holds the segment polynomial in numpy.polyval order
    (highest power first) in local time t in [0, dt_i].
    """
    per_axis = np.zeros(3)
    for i, dt in enumerate(traj.delta_t):
        for axis in range(3):
            s = np.polyder(traj.x_poly[i, axis], 4)
            per_axis[axis] += np.polyval(np.polyint(np.polymul(s, s)), dt)
    return per_axis


def snap_cost_equality_optimum(traj: MinSnap) -> np.ndarray:
    """Per-axis cost of the exact optimum of rotorpy's own QP minus the
    v_max inequality: the same H_fun cost matrices and get_1d_constraints
    equality rows, solved directly through the KKT system. Shows how far
    cvxopt's interior-point answer is from the true minimum (the v_max
    inequality is inactive for ordinary inputs).
    """
    m = len(traj.delta_t)
    P = np.zeros((8 * m, 8 * m))
    for i, dt in enumerate(traj.delta_t):
        P[8 * i:8 * i + 8, 8 * i:8 * i + 8] = H_fun(dt, k=7)
    per_axis = np.zeros(3)
    for axis in range(3):
        A, b, _, _ = get_1d_constraints(traj.points[:, axis], traj.delta_t, m,
                                        k=7, vstart=0.0, vend=0.0)
        n, r = P.shape[0], A.shape[0]
        kkt = np.block([[P, A.T], [A, np.zeros((r, r))]])
        c = np.linalg.solve(kkt, np.concatenate([np.zeros(n), b]))[:n]
        per_axis[axis] = c @ P @ c
    return per_axis


def end_derivatives(traj: MinSnap, t: float) -> dict:
    f = traj.update(t)
    return {"t": float(t), "x": f["x"].tolist(), "v": f["x_dot"].tolist(),
            "a": f["x_ddot"].tolist(), "j": f["x_dddot"].tolist(),
            "s": f["x_ddddot"].tolist()}


def build(problem: dict, points: np.ndarray) -> MinSnap:
    kwargs = {"v_avg": float(problem["v_avg"]), "verbose": False}
    if "v_max" in problem:
        kwargs["v_max"] = float(problem["v_max"])
    if problem.get("yaw_angles") is not None:
        kwargs["yaw_angles"] = np.asarray(problem["yaw_angles"], dtype=float)
    return MinSnap(points, **kwargs)


def run_problem(problem: dict, panels: int, kkt: bool) -> dict:
    name = problem.get("name", "unnamed")
    points = np.asarray(problem["waypoints"], dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
        raise ValueError(f"{name}: waypoints must be a list of >= 2 [x,y,z]")
    seg_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(seg_len <= ROTORPY_MIN_SEGMENT):
        raise ValueError(
            f"{name}: a segment is <= {ROTORPY_MIN_SEGMENT} m long; rotorpy "
            "would drop that waypoint but keep its time slot (mis-timed)")
    repeats = int(problem.get("repeats", 1))
    if repeats < 1:
        raise ValueError(f"{name}: repeats must be >= 1")

    times_us = []
    traj = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = build(problem, points)
        times_us.append((time.perf_counter() - t0) * 1e6)
    if not np.all(np.isfinite(traj.x_poly)):
        raise RuntimeError(f"{name}: rotorpy's QP did not return a solution")

    numeric = snap_cost_from_update(traj, panels)
    exact = snap_cost_exact(traj)
    optimum = snap_cost_equality_optimum(traj) if kkt else None
    wp_pos = np.array([traj.update(t)["x"] for t in traj.t_keyframes])
    return {
        "name": name,
        "n_waypoints": int(points.shape[0]),
        "n_segments": int(len(traj.delta_t)),
        "v_avg": float(problem["v_avg"]),
        "segment_times": traj.delta_t.tolist(),
        "waypoint_times": traj.t_keyframes.tolist(),
        "total_time": float(traj.t_keyframes[-1]),
        "snap_cost": float(numeric.sum()),
        "snap_cost_per_axis": numeric.tolist(),
        "snap_cost_method": (f"{panels} panels/segment x {GAUSS_NODES}-point "
                             "Gauss-Legendre of MinSnap.update(t)['x_ddddot']"),
        "snap_cost_exact": float(exact.sum()),
        "snap_cost_exact_per_axis": exact.tolist(),
        "snap_cost_rel_diff": float(abs(numeric.sum() - exact.sum())
                                    / max(exact.sum(), 1e-300)),
        "snap_cost_equality_optimum": (None if optimum is None
                                       else float(optimum.sum())),
        "snap_cost_equality_optimum_per_axis": (None if optimum is None
                                                else optimum.tolist()),
        "waypoint_positions": wp_pos.tolist(),
        "waypoint_max_error": float(np.max(np.linalg.norm(wp_pos - points,
                                                           axis=1))),
        "start": end_derivatives(traj, traj.t_keyframes[0]),
        "end": end_derivatives(traj, traj.t_keyframes[-1]),
        "timing_us": {
            "repeats": repeats,
            "min": min(times_us),
            "median": statistics.median(times_us),
            "mean": statistics.fmean(times_us),
            "first": times_us[0],
        },
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", nargs="?", help="problem JSON file (default: stdin)")
    ap.add_argument("--panels-per-segment", type=int, default=16,
                    help="Gauss-Legendre panels per segment (16, i.e. 64 "
                         "update(t) samples per segment)")
    ap.add_argument("--no-optimum", action="store_true",
                    help="skip the exact KKT re-solve of rotorpy's equality-"
                         "constrained QP (dense; slow for 1000 segments)")
    ap.add_argument("--indent", type=int, default=None,
                    help="pretty-print the JSON output with this indent")
    args = ap.parse_args(argv)
    if args.panels_per_segment < 1:
        ap.error("--panels-per-segment must be >= 1")

    if args.input and args.input != "-":
        with open(args.input) as fh:
            spec = json.load(fh)
    else:
        spec = json.load(sys.stdin)

    results = []
    for problem in spec["problems"]:
        print(f"[rotorpy_minsnap] {problem.get('name', 'unnamed')}: "
              f"{len(problem['waypoints']) - 1} segments x "
              f"{problem.get('repeats', 1)} repeats", file=sys.stderr, flush=True)
        results.append(run_problem(problem, args.panels_per_segment,
                                   not args.no_optimum))

    out = {
        "peer": "rotorpy",
        "rotorpy_version": version("rotorpy"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cvxopt": version("cvxopt"),
        "minsnap": "rotorpy.trajectories.minsnap.MinSnap",
        "conventions": {
            "poly_degree": 7,
            "segment_time": "dt_i = |p_{i+1} - p_i| / v_avg",
            "end_conditions": "v = v_start/v_end (0), a = 0, j = 0 at both "
                              "ends; snap free",
            "interior": "position fixed; v, a, j, snap continuous",
            "inequality": "v(dt_i/2) <= v_max per axis (upper side only)",
            "solver": "cvxopt.solvers.qp, dense, one QP per axis (x, y, z, "
                      "yaw)",
        },
        "problems": results,
    }
    json.dump(out, sys.stdout, indent=args.indent)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
