#!/usr/bin/env bash
# Regenerate BENCHMARKS.md from numbers measured in this run, side by side with rotorpy.
#
#   bench/run.sh
#
# 1. bench/peer/setup.sh: the rotorpy venv (${RENDEZVOUS_VENV:-<repo>/.venv}).
# 2. Checks that bench/problems.json is what bench/peer/make_problems.py writes.
# 3. Builds, then runs, the criterion benches: ground `planner`, `peer_problems` (which also
#    writes target/bench/ours.json) and `coordination`, and vehicle `physics`.
# 4. Runs the rotorpy peer on the same problem file (rotorpy_minsnap.py) and its closed-loop
#    simulation (rotorpy_simulate.py).
# 5. bench/report.py (in the venv) reads criterion's estimates, ours.json and the peer's JSON
#    and writes BENCHMARKS.md. It exits non-zero (after writing) when rotorpy and we did not
#    solve the same problem (snap costs differ by > 1e-6 relative), or when a result is
#    missing or older than this run.
#
# Everything intermediate goes to target/bench/ (logs, JSON). About 5 minutes on 2 cores
# once the bench profile is built. Environment overrides: BENCH_WARM_UP_S (2),
# BENCH_MEASUREMENT_S (5), RENDEZVOUS_VENV.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
cd "$repo"
venv="${RENDEZVOUS_VENV:-$repo/.venv}"
py="$venv/bin/python"
out="$repo/target/bench"
warm="${BENCH_WARM_UP_S:-2}"
meas="${BENCH_MEASUREMENT_S:-5}"
criterion_args=(--warm-up-time "$warm" --measurement-time "$meas")
vehicle_flag=()

log() { echo "[bench/run] $(date +%H:%M:%S) $*" >&2; }

mkdir -p "$out"
# Results older than this are stale: report.py refuses them.
started="$(date +%s)"
load_start="$(cut -d' ' -f1-3 /proc/loadavg)"

log "rotorpy venv"
bench/peer/setup.sh

log "checking bench/problems.json against make_problems.py"
"$py" bench/peer/make_problems.py --segments 10 100 --indent 1 > "$out/problems.regenerated.json"
if ! cmp -s "$out/problems.regenerated.json" bench/problems.json; then
    echo "[bench/run] ERROR: bench/problems.json differs from" \
        "'bench/peer/make_problems.py --segments 10 100 --indent 1' (see $out/problems.regenerated.json)" >&2
    exit 1
fi

log "building benches"
cargo bench -p rendezvous-ground --bench planner --bench peer_problems --bench coordination --no-run
# --- vehicle physics bench (vehicle/benches/physics.rs) -------------------------------------
cargo bench -p rendezvous-vehicle --bench physics --no-run
# --------------------------------------------------------------------------------------------

log "ground benches: planner, peer_problems, coordination (criterion ${criterion_args[*]})"
cargo bench -p rendezvous-ground --bench planner --bench peer_problems --bench coordination \
    -- "${criterion_args[@]}" 2>&1 | tee "$out/ground.log"

log "rotorpy MinSnap on bench/problems.json"
"$py" bench/peer/rotorpy_minsnap.py bench/problems.json --indent 1 > "$out/rotorpy_minsnap.json"

# --- vehicle physics bench (vehicle/benches/physics.rs) -------------------------------------
log "vehicle bench: physics (criterion ${criterion_args[*]})"
cargo bench -p rendezvous-vehicle --bench physics -- "${criterion_args[@]}" 2>&1 | tee "$out/vehicle.log"
vehicle_flag=(--vehicle)
# --------------------------------------------------------------------------------------------

log "rotorpy simulate (paper path, 100 Hz)"
"$py" bench/peer/rotorpy_simulate.py --indent 1 > "$out/rotorpy_simulate.json"

load_end="$(cut -d' ' -f1-3 /proc/loadavg)"
log "writing BENCHMARKS.md"
"$py" bench/report.py \
    --since "$started" \
    --command "bench/run.sh" \
    --criterion-args "${criterion_args[*]}" \
    --load "$load_start" "$load_end" \
    --criterion "$repo/target/criterion" \
    --ours "$out/ours.json" \
    --peer "$out/rotorpy_minsnap.json" \
    --simulate "$out/rotorpy_simulate.json" \
    "${vehicle_flag[@]}" \
    --coordination \
    --out "$repo/BENCHMARKS.md"
log "done: BENCHMARKS.md ($(( $(date +%s) - started )) s)"
