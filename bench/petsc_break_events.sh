#!/usr/bin/env bash
# The paper-resolution Brokenshire model with solver.type "petsc" through its first break events
# (jobs/brokenshire/full_break_events.json: the paper's load increment, loaded to 2 mm, stopped by
# fracture.max_events), timed as a user runs it, with each scheme 1 solve's wall time and
# iterations from the result's solve_log: the cold solve, the PD seed and every break event with the
# reused preconditioner. Usage: bench/petsc_break_events.sh BUILD_DIR [RANKS] [EVENTS [scheme1]]
# EVENTS: stop after this many break events instead of the job's 8, loaded on at the same increment
# to 3 mm; "scheme1": without the scheme 2 post-processing (the re-solves alone).
set -euo pipefail
build="$1"; ranks="${2:-2}"; events="${3:-}"; only="${4:-}"
src="$(cd "$(dirname "$0")/.." && pwd)"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
spec="$src/jobs/brokenshire/full_break_events.json"
if [ -n "$events" ]; then
  python3 - "$spec" "$tmp/spec.json" "$events" "$only" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
d["fracture"]["max_events"] = int(sys.argv[3])
inc = d["loading"]["final_displacement"] / d["loading"]["steps"]  # the paper's 1/7000 mm
d["loading"]["final_displacement"] = 0.003
d["loading"]["steps"] = round(0.003 / inc)
if sys.argv[4] == "scheme1": d["fracture"]["scheme2"] = False
json.dump(d, open(sys.argv[2], "w"))
PY
  spec="$tmp/spec.json"
fi
if [ "$(id -u)" -eq 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_NUM_THREADS=1
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(free -g | awk '/Mem:/{print $2}') GB; load $(cut -d' ' -f1-3 /proc/loadavg); $(date -u '+%F %H:%M') UTC; $ranks ranks"
start=$(python3 -c "import time; print(time.time())")
mpirun --bind-to core -n "$ranks" "$build/cli/ccmpd" run -q "$spec" > "$tmp/r.json"
python3 - "$tmp/r.json" "$start" <<'PY'
import json, sys, time
wall = time.time() - float(sys.argv[2])
r = json.load(open(sys.argv[1]))
log = r["solve_log"]            # [step, break events so far, wall s, iterations, KSP s]
cold, rest = log[0], log[1:]
seed = [e for e in rest if e[1] == 0]
events = [e for e in rest if e[1] > 0]
print(f"whole run {wall:.0f} s wall, {r['break_events']} break events, {r['broken_bonds']} broken bonds, {r['pd_nodes']} PD nodes")
print(f"cold pure-FEM solve (step {cold[0]}): {cold[2]:.1f} s, {cold[3]} iterations")
for e in seed:
    pc = "a new preconditioner: the rows were re-split by weight" if r["numerics"].get("rank_splits", 0) else "reused preconditioner"
    print(f"PD seed (step {e[0]}): {e[2]:.1f} s, {e[3]} iterations ({pc})")
if events:
    t = [e[2] for e in events]
    print(f"break events: {len(events)} re-solves, {sum(t) / len(t):.1f} s each on average ({min(t):.1f}-{max(t):.1f} s), "
          f"{sum(e[3] for e in events) / len(events):.0f} iterations each; {100 * sum(t) / len(t) / cold[2]:.0f} % of the cold solve")
    if len(events[0]) > 4:
        k = [e[4] for e in events]
        print(f"  of which KSPSolve {sum(k) / len(k):.2f} s each, the rest (rows, matrix, gathers) {(sum(t) - sum(k)) / len(t):.2f} s; "
              f"cold solve: KSPSolve {cold[4]:.2f} s of {cold[2]:.2f} s")
n = r["numerics"]
s2 = n.get("scheme2") or {}
print(f"matrix: {n.get('updates_in_place', 0)} changes written into the kept matrix ({n.get('rows_updated_in_place', 0)} rows on rank 0), "
      f"the other {len(log) - n.get('updates_in_place', 0)} solves built it anew")
print(f"preconditioner: {n['pc_setups']} setups ({n['pc_setup_s']:.1f} s), {n['pc_rebuilds']} rebuilds; scheme 2: "
      f"{s2.get('pc_setups', '-')} setups, {s2.get('pc_rebuilds', '-')} rebuilds; worst residual {n['worst_residual']:.2g}")
if events:
    steps = sorted({e[0] for e in events})
    print(f"break events at steps {steps[0]}-{steps[-1]} (u_A {abs(steps[0] * r['history'][-1]['u_A'] / r['history'][-1]['step']) * 1e3:.3f}-"
          f"{abs(steps[-1] * r['history'][-1]['u_A'] / r['history'][-1]['step']) * 1e3:.3f} mm); per event: median {sorted(t)[len(t) // 2]:.1f} s, "
          f"iterations {min(e[3] for e in events)}-{max(e[3] for e in events)}")
print(f"ranks split by row weight: {n.get('rank_splits', 0)} times (scheme 2: {s2.get('rank_splits', 0)}); "
      f"largest rank's non-zeros over the mean at the last solve: {n.get('row_share', 1.0):.3f}")
print(f"timings: {json.dumps({k: round(v, 1) for k, v in r['timings'].items()})}")
PY
