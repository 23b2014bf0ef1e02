#!/usr/bin/env bash
# A PETSc factorization (MUMPS, -ksp_type preonly -pc_type lu) that keeps its factors across break
# events and solves each changed K by the Woodbury row update (fracture.update "woodbury", the
# default for such options), against the same factorization rebuilt at every change
# ("refactorize") and the direct backend (UMFPACK + Woodbury). The scene: the full three-point
# bending model (jobs/three_point_bending/full.json, 64,561 nodes) for its first EVENTS break events,
# the whole `ccmpd run` command timed, with each scheme 1 solve's wall time from the solve_log.
# Usage: bench/petsc_woodbury.sh BUILD_DIR [RANKS] [EVENTS]
set -euo pipefail
build="$1"; ranks="${2:-1}"; events="${3:-40}"
src="$(cd "$(dirname "$0")/.." && pwd)"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
if [ "$(id -u)" -eq 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_NUM_THREADS=1
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(free -g | awk '/Mem:/{print $2}') GB; load $(cut -d' ' -f1-3 /proc/loadavg); $(date -u '+%F %H:%M') UTC; $ranks rank(s), $events events"
python3 - "$src/jobs/three_point_bending/full.json" "$tmp" "$events" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); d["fracture"]["max_events"] = int(sys.argv[3]); d.pop("snapshots", None)
lu = "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps"
for name, solver, update in [("mumps_woodbury", {"type": "petsc", "petsc_options": lu}, None),
                             ("mumps_refactorize", {"type": "petsc", "petsc_options": lu}, "refactorize"),
                             ("direct", {"type": "direct"}, None)]:
    e = json.loads(json.dumps(d)); e["solver"] = solver
    if update: e["fracture"]["update"] = update
    json.dump(e, open(f"{sys.argv[2]}/{name}.json", "w"))
PY
for name in mumps_woodbury mumps_refactorize direct; do
  launch=(); if [ "$name" != direct ] && [ "$ranks" -gt 1 ]; then launch=(mpirun --bind-to core -n "$ranks"); fi
  [ "$name" = direct ] && [ "$ranks" -gt 1 ] && continue
  /usr/bin/time -f "%e %M" -o "$tmp/$name.time" "${launch[@]}" "$build/cli/ccmpd" run -q "$tmp/$name.json" > "$tmp/$name.out" 2>"$tmp/$name.err"
  python3 - "$tmp/$name.out" "$tmp/$name.time" "$name" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); wall, kb = open(sys.argv[2]).read().split()[-2:]
log = r["solve_log"]; cold = log[0][2]; ev = [e[2] for e in log if e[1] > 0]
later = ev[1:] if len(ev) > 1 else ev
n = r.get("numerics") or {}
print(f"{sys.argv[3]:18s} whole {float(wall):6.1f} s, peak {int(kb) / 1e6:.2f} GB (one rank); cold solve {cold:.2f} s; "
      f"first event {ev[0]:.2f} s, later events {sum(later) / len(later):.3f} s mean = {100 * sum(later) / len(later) / cold:.0f} % of cold; "
      f"{r['break_events']} events, {r['broken_bonds']} bonds; factorizations {r['solver']['factorizations']}, "
      f"woodbury solves {r['solver']['woodbury_solves']} (rank <= {r['solver']['woodbury_max_rank']}); "
      f"e_r scheme1 {r['history'][-1]['e_r']['scheme1']:.15g}")
PY
done
