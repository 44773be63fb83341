#!/usr/bin/env python3
"""Write BENCHMARKS.md from one bench/run.sh run.

Reads criterion's ``<criterion>/**/new/{benchmark,estimates}.json`` (median and mean point
estimates with their 95 % confidence intervals, in ns), ``ours.json`` (what
``ground/benches/peer_problems.rs`` solved), the rotorpy peer's JSON
(``bench/peer/rotorpy_minsnap.py``) and, optionally, ``rotorpy_simulate.py``'s JSON and the
vehicle physics bench and the coordination bench. Every criterion result used must be newer than ``--since`` (the start
of the run), so no number comes from an earlier run.

Exit status: 0 when the report is written and consistent; 1 (after writing the report, with
FAIL in it) when rotorpy and we did not solve the same problem (snap costs differ by more than
``COST_RTOL`` relative, or segment times differ); 2 on missing or stale inputs (no report).
Goals that are not met are reported, not failed: benchmarks report numbers, tests assert
correctness.

Uses only the standard library (run with the venv's python, as bench/run.sh does).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import subprocess
import sys
from pathlib import Path

COST_RTOL = 1e-6
SEGMENT_TIME_RTOL = 1e-12
PLANNER_CHAINS_FAST = [10, 100, 1000, 10000]
PLANNER_CHAINS_CLARABEL = [10, 100, 1000]
COORDINATION_TEAMS = [2, 10, 100, 1000]
COORDINATION_PHASES = ["plan_all", "coordinate", "replan", "pipeline"]
COORDINATION_FULL_MAX = 254  # plan_team runs on scenarios, which hold up to 254 vehicles
TEAM_PHYSICS = 100  # vehicles in real_time_factor/track_circle_10s_100_vehicles
PAPER_PROBLEM = "paper_uav1"
ROTORPY_PAPER_COST = 37.120083  # bench/peer/README.md, 8 significant digits


class Stale(Exception):
    pass


# --------------------------------------------------------------------------- inputs


def load_criterion(root: Path, since: float) -> dict:
    """full_id -> {"median", "median_lo", "median_hi", "mean", "mean_lo", "mean_hi",
    "throughput", "fresh"} in ns."""
    out = {}
    for bj in root.glob("**/new/benchmark.json"):
        est = bj.parent / "estimates.json"
        if not est.exists():
            continue
        meta = json.loads(bj.read_text())
        e = json.loads(est.read_text())
        out[meta["full_id"]] = {
            "median": e["median"]["point_estimate"],
            "median_lo": e["median"]["confidence_interval"]["lower_bound"],
            "median_hi": e["median"]["confidence_interval"]["upper_bound"],
            "mean": e["mean"]["point_estimate"],
            "mean_lo": e["mean"]["confidence_interval"]["lower_bound"],
            "mean_hi": e["mean"]["confidence_interval"]["upper_bound"],
            "throughput": meta.get("throughput"),
            "fresh": est.stat().st_mtime >= since,
            "path": str(est),
        }
    return out


def need(crit: dict, full_id: str) -> dict:
    r = crit.get(full_id)
    if r is None:
        raise Stale(f"criterion result '{full_id}' not found")
    if not r["fresh"]:
        raise Stale(f"criterion result '{full_id}' is older than this run ({r['path']})")
    return r


def machine(load: list[str] | None) -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass

    def run(*cmd: str) -> str:
        try:
            return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"

    commit = run("git", "rev-parse", "--short=12", "HEAD")
    dirty = run("git", "status", "--porcelain", "--untracked-files=no")
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "rustc": run("rustc", "-V"),
        "python": platform.python_version(),
        "kernel": platform.release(),
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit + (" (work tree has uncommitted changes)" if dirty not in ("", "unknown") else ""),
        "load": load,
    }


# --------------------------------------------------------------------------- formatting


def fmt_time(ns: float) -> str:
    if ns < 1e3:
        return f"{ns:.1f} ns"
    if ns < 1e6:
        return f"{ns / 1e3:.2f} µs"
    if ns < 1e9:
        return f"{ns / 1e6:.2f} ms"
    return f"{ns / 1e9:.3f} s"


def fmt_ci(r: dict, key: str = "median") -> str:
    return f"{fmt_time(r[key])} [{fmt_time(r[key + '_lo'])}, {fmt_time(r[key + '_hi'])}]"


def fmt_ratio(x: float) -> str:
    if x >= 100:
        return f"{x:,.0f}×"
    if x >= 10:
        return f"{x:.1f}×"
    return f"{x:.2f}×"


def loglog_slope(ms: list[int], ts: list[float]) -> float:
    xs = [math.log(m) for m in ms]
    ys = [math.log(t) for t in ts]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def met(ok: bool) -> str:
    return "**met**" if ok else "**NOT MET**"


# --------------------------------------------------------------------------- report


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def build(args) -> tuple[list[str], list[str]]:
    """Returns (markdown lines, failures)."""
    crit = load_criterion(Path(args.criterion), args.since)
    ours = json.loads(Path(args.ours).read_text())
    peer = json.loads(Path(args.peer).read_text())
    sim = json.loads(Path(args.simulate).read_text()) if args.simulate else None
    if Path(args.ours).stat().st_mtime < args.since:
        raise Stale(f"{args.ours} is older than this run")
    if Path(args.peer).stat().st_mtime < args.since:
        raise Stale(f"{args.peer} is older than this run")
    m = machine(args.load)
    failures: list[str] = []
    goals: list[list[str]] = []
    L: list[str] = []

    L += [
        "# Benchmarks",
        "",
        "Generated by `bench/run.sh` from numbers measured in one run; do not edit by hand.",
        "Absolute times drift on shared machines: compare the **ratios** (rotorpy / ours, both",
        "measured in the same run), and rerun before quoting an absolute number.",
        "",
        "## Machine and command",
        "",
        f"- command: `{args.command}` (criterion `{args.criterion_args}`)",
        f"- date: {m['date']}; commit {m['commit']}",
        f"- CPU: {m['cpu']}, nproc = {m['nproc']}; kernel {m['kernel']}",
        f"- {m['rustc']}; bench profile (release, debuginfo line tables)",
        f"- peer: rotorpy {peer['rotorpy_version']} (Python {peer['python']}, numpy {peer['numpy']},"
        f" cvxopt {peer['cvxopt']})",
    ]
    if m["load"]:
        L.append(f"- load average (1, 5, 15 min) at start: {m['load'][0]}; at end: {m['load'][1]}")
    L += [
        "",
        "Times are criterion's median with its 95 % confidence interval, in brackets; rotorpy's",
        "are the median (and min) of `repeats` wall-clock constructions of `MinSnap` (perf_counter).",
        "",
    ]

    # ------------------------------------------------------------------ planner cases
    L += ["## Planner (`ground/benches/planner.rs`)", ""]
    L += [
        "The paper's UAV 1 problem (rest to rest, jerk free at the ends, uniform 0.5 m/s) on both",
        "solvers; UAV 2 with a speed limit (0.9 × its free peak) and a corridor (half its free",
        "excursion) active; seeded random chains (steps 0.5–2 m at 0.5–2 m/s).",
        "",
    ]
    rows = []
    cases = [("paper/fast_path", 4), ("paper/clarabel", 4), ("paper/speed_limit+corridor", 4)]
    cases += [(f"chain/fast_path/{n}", n) for n in PLANNER_CHAINS_FAST]
    cases += [(f"chain/clarabel/{n}", n) for n in PLANNER_CHAINS_CLARABEL]
    planner = {}
    for cid, segs in cases:
        r = need(crit, cid)
        planner[cid] = r
        rows.append([f"`{cid}`", str(segs), fmt_ci(r), fmt_time(r["mean"]), fmt_time(r["median"] / segs)])
    L += table(["case", "segments", "median [95 % CI]", "mean", "per segment"], rows)
    fast_exp = loglog_slope(PLANNER_CHAINS_FAST, [planner[f"chain/fast_path/{n}"]["median"]
                                                  for n in PLANNER_CHAINS_FAST])
    clar_exp = loglog_slope(PLANNER_CHAINS_CLARABEL, [planner[f"chain/clarabel/{n}"]["median"]
                                                      for n in PLANNER_CHAINS_CLARABEL])
    def local(ns: list[int], kind: str) -> str:
        t = [planner[f"chain/{kind}/{n}"]["median"] for n in ns]
        return ", ".join(f"{a}→{b}: {math.log(t[i + 1] / t[i]) / math.log(b / a):.2f}"
                         for i, (a, b) in enumerate(zip(ns, ns[1:])))

    L += [
        "",
        "Growth exponent k in time ∝ segmentsᵏ (least squares on log median time vs log segments;",
        "between consecutive sizes in parentheses):",
        "",
        f"- fast path, 10 to 10 000 segments: **k = {fast_exp:.2f}** ({local(PLANNER_CHAINS_FAST, 'fast_path')})",
        f"- Clarabel, 10 to 1000 segments: **k = {clar_exp:.2f}** "
        f"({local(PLANNER_CHAINS_CLARABEL, 'clarabel')})",
        "",
    ]

    # ------------------------------------------------------------------ coordination
    coordination = None
    if args.coordination:
        coordination = {}
        L += ["## Coordination at scale (`ground/benches/coordination.rs`)", ""]
        L += [
            "Generated rings (`ground generate ring`, seed 1) of N vehicles, rest to rest at",
            "0.5 m/s, crazyflie limits. `plan_all`: every TP plans and every CM reports θ_i and Θ_i",
            "(speed, acceleration, thrust and tilt bounds); `coordinate`: the CU's θ* = max;",
            "`replan`: every TP rescales to θ*; `pipeline`: the three in a row. `plan_team` is",
            "`ground plan` without I/O (adds model loading, limit checks and the closest approach",
            "of every pair), for the scenarios a file can hold (N ≤ 254).",
            "",
        ]
        rows = []
        for n in COORDINATION_TEAMS:
            cells = [str(n)]
            for phase in COORDINATION_PHASES + ["plan_team"]:
                if phase == "plan_team" and n > COORDINATION_FULL_MAX:
                    cells.append("–")
                    continue
                r = need(crit, f"coordination/{phase}/{n}")
                coordination[(phase, n)] = r
                cells.append(fmt_ci(r))
            cells.append(fmt_time(coordination[("pipeline", n)]["median"] / n))
            rows.append(cells)
        L += table(["vehicles"] + [f"`{p}`" for p in COORDINATION_PHASES] + ["`plan_team`",
                                                                               "pipeline per vehicle"], rows)
        pipe_exp = loglog_slope(COORDINATION_TEAMS, [coordination[("pipeline", n)]["median"]
                                                     for n in COORDINATION_TEAMS])
        L += ["", f"Growth exponent of `pipeline` in N, 2 to 1000 vehicles: **k = {pipe_exp:.2f}**.", ""]

    # ------------------------------------------------------------------ side by side
    L += [
        "## Side by side with rotorpy (`bench/problems.json`)",
        "",
        "Same problems, same conventions (rotorpy's `MinSnap`): degree 7, dtᵢ = lengthᵢ / v_avg,",
        "v = a = j = 0 at both ends, snap free, continuity through snap at interior waypoints.",
        "Ours: `ground/benches/peer_problems.rs` (`EndState::rest_with_zero_jerk()`, continuity 4;",
        "the optimum is C⁶ anyway). The problem file is written by",
        "`.venv/bin/python bench/peer/make_problems.py --segments 10 100 --indent 1 > bench/problems.json`",
        "(seed 0).",
        "",
        "Both solve x, y, z and a yaw problem (through zero headings) and include building the",
        "problem from waypoints. rotorpy also poses a per-axis `v(dtᵢ/2) ≤ v_max` inequality",
        "(inactive here) and solves each axis with cvxopt on dense matrices.",
        "",
    ]
    peer_by_name = {p["name"]: p for p in peer["problems"]}
    rows, cost_rows = [], []
    ratios = {}
    for o in ours["problems"]:
        name = o["name"]
        p = peer_by_name.get(name)
        if p is None:
            raise Stale(f"rotorpy has no result for problem '{name}'")
        fast = need(crit, f"peer/fast_path/{name}")
        clar = need(crit, f"peer/clarabel/{name}")
        theirs_ns = p["timing_us"]["median"] * 1e3
        theirs_min_ns = p["timing_us"]["min"] * 1e3
        r_fast = theirs_ns / fast["median"]
        r_clar = theirs_ns / clar["median"]
        ratios[name] = (r_fast, r_clar)
        rows.append([
            f"`{name}`", str(o["n_segments"]), fmt_ci(fast), fmt_ci(clar),
            f"{fmt_time(theirs_ns)} (min {fmt_time(theirs_min_ns)}, n = {p['timing_us']['repeats']})",
            f"**{fmt_ratio(r_fast)}**", f"**{fmt_ratio(r_clar)}**",
        ])

        # Same problem? Segment counts, segment times, costs.
        if o["n_segments"] != p["n_segments"]:
            failures.append(f"{name}: {o['n_segments']} segments here, {p['n_segments']} in rotorpy")
            continue
        dt_err = max(rel(a, b) for a, b in zip(o["segment_times"], p["segment_times"]))
        if dt_err > SEGMENT_TIME_RTOL:
            failures.append(f"{name}: segment times differ (max relative difference {dt_err:.1e})")
        theirs_cost = p["snap_cost_exact"]
        checks = []
        for label in ("fast_path", "clarabel"):
            c = o[label]["snap_cost"]
            d = rel(c, theirs_cost)
            axis_d = max(rel(a, b) for a, b in zip(o[label]["snap_cost_per_axis"],
                                                      p["snap_cost_exact_per_axis"]))
            ok = d <= COST_RTOL and axis_d <= COST_RTOL
            checks.append((label, c, d, axis_d, ok))
            if not ok:
                failures.append(f"{name} ({label}): snap cost {c:.9g} vs rotorpy {theirs_cost:.9g}: "
                                f"relative difference {d:.2e} total, {axis_d:.2e} worst axis "
                                f"(> {COST_RTOL:g})")
        opt = p.get("snap_cost_equality_optimum")
        cost_rows.append([
            f"`{name}`",
            f"{theirs_cost:.9g}",
            f"{opt:.9g}" if opt is not None else "–",
            f"{checks[0][1]:.9g}",
            f"{checks[0][2]:.1e} ({checks[0][3]:.1e})",
            f"{checks[1][1]:.9g}",
            f"{checks[1][2]:.1e} ({checks[1][3]:.1e})",
            f"{max(o['fast_path']['waypoint_max_error'], o['clarabel']['waypoint_max_error']):.1e}"
            f" / {p['waypoint_max_error']:.1e}",
            "ok" if all(c[4] for c in checks) and dt_err <= SEGMENT_TIME_RTOL else "**FAIL**",
        ])
    L += ["### Time", ""]
    L += table(["problem", "segments", "ours: fast path", "ours: Clarabel", "rotorpy (median)",
                "rotorpy / fast path", "rotorpy / Clarabel"], rows)
    L += [
        "",
        "### Same problem? (J = ∫‖snap‖² dt, m²/s⁷)",
        "",
        f"Relative difference |J_ours − J_rotorpy| / J_rotorpy of the total (worst axis in",
        f"parentheses); must be ≤ {COST_RTOL:g}, and segment times must agree to "
        f"{SEGMENT_TIME_RTOL:g}. rotorpy's J is the",
        "closed form from its coefficients; \"KKT optimum\" is the exact minimiser of rotorpy's own",
        "equality-constrained QP (a check that cvxopt converged).",
        "",
    ]
    L += table(["problem", "rotorpy J", "rotorpy KKT optimum", "ours J (fast path)", "rel. diff",
                "ours J (Clarabel)", "rel. diff", "max waypoint error ours / rotorpy (m)", "check"],
               cost_rows)
    L.append("")
    if PAPER_PROBLEM in peer_by_name:
        c = peer_by_name[PAPER_PROBLEM]["snap_cost_exact"]
        if abs(c - ROTORPY_PAPER_COST) > 5e-7:
            failures.append(f"rotorpy's {PAPER_PROBLEM} cost {c:.9g} is not the known {ROTORPY_PAPER_COST}")
    if failures:
        L += ["**FAIL: rotorpy and we did not solve the same problem:**", ""]
        L += [f"- {f}" for f in failures]
        L.append("")

    # ------------------------------------------------------------------ vehicle
    veh = None
    if args.vehicle:
        step = need(crit, "physics_and_control_step_1khz")
        phys = need(crit, "physics_step_1khz")
        ctrl = need(crit, "control_update")
        hover = need(crit, "real_time_factor/hover_10s")
        track = need(crit, "real_time_factor/track_circle_10s")
        team = need(crit, f"real_time_factor/track_circle_10s_{TEAM_PHYSICS}_vehicles")
        veh = {"step": step, "hover": hover, "track": track, "team": team}
        L += ["## Vehicle physics and control (`vehicle/benches/physics.rs`)", ""]
        L += table(["case", "median [95 % CI]", "mean"], [
            [f"`{k}`", fmt_ci(r), fmt_time(r["mean"])]
            for k, r in [("physics_step_1khz", phys), ("control_update", ctrl),
                         ("physics_and_control_step_1khz", step),
                         ("real_time_factor/hover_10s", hover),
                         ("real_time_factor/track_circle_10s", track),
                         (f"real_time_factor/track_circle_10s_{TEAM_PHYSICS}_vehicles", team)]
        ])
        L.append("")
        rt_rows = []
        for k, r in [("hover_10s", hover), ("track_circle_10s", track)]:
            rtf = 10e9 / r["median"]
            rt_rows.append([f"`{k}`", f"{rtf:,.0f}×", f"[{10e9 / r['median_hi']:,.0f}×, "
                                                       f"{10e9 / r['median_lo']:,.0f}×]"])
        # The team's factor counts the team's simulated seconds: N vehicles × 10 s each.
        rtf = TEAM_PHYSICS * 10e9 / team["median"]
        rt_rows.append([f"`track_circle_10s_{TEAM_PHYSICS}_vehicles` (per vehicle × {TEAM_PHYSICS})",
                        f"{rtf:,.0f}×", f"[{TEAM_PHYSICS * 10e9 / team['median_hi']:,.0f}×, "
                                        f"{TEAM_PHYSICS * 10e9 / team['median_lo']:,.0f}×]"])
        team_rtf = 10e9 / team["median"]
        L += ["Real-time factor = 10 s simulated at 1 kHz / median wall time; for the team of",
              f"{TEAM_PHYSICS} vehicles stepped together in one process, the vehicle-seconds simulated",
              f"per wall second (the team as a whole runs {team_rtf:,.0f}× real time):", ""]
        L += table(["flight", "real-time factor", "95 % CI"], rt_rows)
        L.append("")

    if sim is not None:
        L += ["## rotorpy simulate (`bench/peer/rotorpy_simulate.py`)", ""]
        te = sim["tracking_error_m"]
        rows = [
            ["setup", f"{sim['setup']['vehicle']}; {sim['setup']['controller']}; paper path at "
                      f"{sim['setup']['v_avg']} m/s"],
            ["step", f"{sim['step_s'] * 1e3:g} ms ({sim['sim_rate_hz']:g} Hz), {sim['steps']} steps, "
                     f"{sim['sim_time_s']:.2f} s simulated"],
            ["wall time", f"{sim['wall_time_s']['median']:.3f} s median, {sim['wall_time_s']['min']:.3f} s"
                          f" min (n = {sim['wall_time_s']['repeats']})"],
            ["real-time factor", f"{sim['real_time_factor']['median']:.2f}× median, "
                                 f"{sim['real_time_factor']['best']:.2f}× best"],
            ["time per step", f"{sim['step_us']['median']:.0f} µs median"],
            ["tracking error", f"{te['rms'] * 100:.3f} cm RMS, {te['max'] * 100:.3f} cm max"],
        ]
        L += table(["", "rotorpy"], rows)
        L.append("")
        if veh is not None:
            ours_rtf = 10e9 / veh["track"]["median"]
            theirs_rtf = sim["real_time_factor"]["median"]
            L += [
                "Side by side: ours is the `track_circle_10s` flight (physics and attitude loop",
                "at 1 kHz, position loop at 250 Hz, as the vehicle flies); rotorpy flies its",
                "paper path at its default 100 Hz (physics and its SE(3) controller). The ratio",
                "of real-time factors compares simulated seconds per wall second, even though",
                "ours takes ten times as many physics steps per simulated second.",
                "",
            ]
            L += table(["", "ours", "rotorpy", "ratio"], [
                ["real-time factor", f"{ours_rtf:,.0f}×", f"{theirs_rtf:.2f}×",
                 f"**{fmt_ratio(ours_rtf / theirs_rtf)}**"],
                ["time per step", fmt_time(veh["step"]["median"]) + " (1 ms step)",
                 f"{sim['step_us']['median']:.0f} µs (10 ms step)",
                 fmt_ratio(sim["step_us"]["median"] * 1e3 / veh["step"]["median"])],
            ])
            L.append("")

    # ------------------------------------------------------------------ goals
    def goal(text: str, value: str, ok: bool):
        goals.append([text, value, met(ok)])

    r = planner["paper/fast_path"]["median"]
    goal("paper problem, fast path ≤ 20 µs", fmt_time(r), r <= 20e3)
    r = planner["paper/clarabel"]["median"]
    goal("paper problem, Clarabel ≤ 0.25 ms", fmt_time(r), r <= 0.25e6)
    r = planner["paper/speed_limit+corridor"]["median"]
    goal("paper problem with speed limit and corridor ≤ 2 ms", fmt_time(r), r <= 2e6)
    r = planner["chain/fast_path/1000"]["median"]
    goal("fast path at 1000 segments ≤ 5 ms", fmt_time(r), r <= 5e6)
    r = planner["chain/fast_path/10000"]["median"] / 10000
    goal("fast path at 10 000 segments ≈ 1 µs per segment (≤ 1.5 µs)", fmt_time(r), r <= 1.5e3)
    if coordination is not None:
        r = coordination[("pipeline", 100)]["median"]
        goal("100 vehicles planned, coordinated and replanned ≤ 50 ms", fmt_time(r), r <= 50e6)
    if PAPER_PROBLEM in ratios:
        rf = ratios[PAPER_PROBLEM][0]
        goal(f"≥ 100× faster than rotorpy on the paper problem ({PAPER_PROBLEM}, fast path)",
             fmt_ratio(rf), rf >= 100)
    if veh is not None:
        ours_rtf = 10e9 / veh["track"]["median"]
        goal("vehicle real-time factor ≥ 5000× (track_circle_10s)", f"{ours_rtf:,.0f}×", ours_rtf >= 5000)
        if sim is not None:
            rr = ours_rtf / sim["real_time_factor"]["median"]
            goal("vehicle real-time factor ≥ 1000× rotorpy's", fmt_ratio(rr), rr >= 1000)
    else:
        goals.append(["vehicle goals (≥ 5000× real time, ≥ 1000× rotorpy)", "not measured", "–"])
    L += ["## Goals", ""]
    L += table(["goal", "measured (median)", "status"], goals)
    L.append("")
    if failures:
        L += ["**FAIL**: see \"Same problem?\" above.", ""]
    return L, failures


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--since", type=float, required=True,
                    help="Unix time the run started; older results are refused")
    ap.add_argument("--command", default="bench/run.sh")
    ap.add_argument("--criterion-args", default="")
    ap.add_argument("--load", nargs=2, default=None, metavar=("START", "END"))
    ap.add_argument("--criterion", required=True, help="criterion's output directory")
    ap.add_argument("--ours", required=True)
    ap.add_argument("--peer", required=True)
    ap.add_argument("--simulate", default=None)
    ap.add_argument("--vehicle", action="store_true",
                    help="include vehicle/benches/physics.rs results")
    ap.add_argument("--coordination", action="store_true",
                    help="include ground/benches/coordination.rs results")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    try:
        lines, failures = build(args)
    except (Stale, OSError, KeyError, ValueError) as e:
        print(f"[bench/report] ERROR: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    Path(args.out).write_text("\n".join(lines).rstrip() + "\n")
    print(f"[bench/report] wrote {args.out}", file=sys.stderr)
    if failures:
        for f in failures:
            print(f"[bench/report] FAIL: {f}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
