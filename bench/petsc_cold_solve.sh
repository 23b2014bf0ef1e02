#!/usr/bin/env bash
# The paper-resolution Brokenshire model's first, cold, pure-FEM solve with solver.type "petsc"
# (549,687 dofs), timed as a user runs it: the whole `mpirun -n N ccmpd run SPEC --out DIR`,
# with the peak memory summed over the ranks (sampled from /proc every 0.2 s).
# Usage: bench/petsc_cold_solve.sh BUILD_DIR [RANKS...] [-- extra solver JSON]
#   bench/petsc_cold_solve.sh build 1 2
#   PETSC_SOLVER='{"type":"petsc","dirichlet_scale":"one"}' bench/petsc_cold_solve.sh build 1
set -euo pipefail
build="$1"; shift
ranks=("${@:-1 2}")
src="$(cd "$(dirname "$0")/.." && pwd)"
ccmpd="$build/cli/ccmpd"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
if [ "$(id -u)" -eq 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_NUM_THREADS=1
default_solver='{"type":"petsc","tolerance":1e-10,"max_iterations":2000}'
solver="${PETSC_SOLVER:-$default_solver}"
python3 - "$src/jobs/brokenshire/full_cold_solve.json" "$tmp/cold.json" "$solver" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))   # one step too small to seed: the pure-FEM solve alone
d["solver"] = json.loads(sys.argv[3])
json.dump(d, open(sys.argv[2], "w"))
PY
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(free -g | awk '/Mem:/{print $2}') GB; load $(cut -d' ' -f1-3 /proc/loadavg); $(date -u +%F)"
for n in ${ranks[*]}; do
  start=$(python3 -c "import time; print(time.time())")
  mpirun --bind-to core -n "$n" "$ccmpd" run -q "$tmp/cold.json" --out "$tmp/out$n" > "$tmp/r$n.json" &
  pid=$!
  peak=0
  while kill -0 "$pid" 2>/dev/null; do
    kb=$(ps -C ccmpd -o rss= | awk '{s+=$1} END {print s+0}' || true)  # ps fails while no rank runs yet
    [ "$kb" -gt "$peak" ] && peak=$kb
    sleep 0.2
  done
  wait "$pid"
  wall=$(python3 -c "import time; print(time.time() - $start)")
  python3 - "$tmp/r$n.json" "$n" "$wall" "$peak" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); n = r["numerics"]
print(f"ranks {sys.argv[2]}: wall {float(sys.argv[3]):.1f} s, peak {int(sys.argv[4])/1048576:.2f} GB (all ranks), "
      f"{r['solver']['dofs']} dofs, nnz {r['solver']['nnz_last']}, {n['ksp']} + {n['pc']}: PC setup {n['pc_setup_s']:.1f} s, "
      f"{n['cold_iterations']} iterations {n['ksp_solve_s']:.1f} s, true residual {n['worst_residual']:.2g}, "
      f"assembly {r['timings']['assemble_s']:.1f} s, e_r (91) {r['history'][0]['e_r']['scheme1']:.2g}")
PY
done
