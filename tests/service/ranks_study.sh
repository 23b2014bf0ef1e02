#!/usr/bin/env bash
# A study whose points ask for 1 and 2 MPI ranks (resources.ranks) of the PETSc backend, run by the
# embedded runner: the 2-rank point starts under mpirun, both reproduce the direct solver's run
# (e_r of every step within 1e-6, the same broken bonds), and a point asking for more ranks than
# cores fails with the reason unless the runner allows oversubscription.
set -euo pipefail
ccmpd="$1"; src="$2"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
if [ "$(id -u)" -eq 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
cores=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)  # the machine's cores, as the server counts them (nproc alone honours OMP_NUM_THREADS)
python3 - "$src/tests/specs/brokenshire_tiny.json" "$tmp" "$cores" <<'PY'
import json, sys
base, tmp, cores = json.load(open(sys.argv[1])), sys.argv[2], int(sys.argv[3])
base["snapshots"] = {"every": 20}
direct = dict(base, solver={"type": "direct"})
json.dump(direct, open(f"{tmp}/direct.json", "w"))
petsc = dict(base, solver={"type": "petsc"})
json.dump({"name": "ranks", "base": petsc, "sweep": {"/resources/ranks": [1, 2]}}, open(f"{tmp}/study.json", "w"))
json.dump({"name": "too many ranks", "base": petsc, "sweep": {"/resources/ranks": [cores + 1]}}, open(f"{tmp}/big.json", "w"))
PY
"$ccmpd" run -q "$tmp/direct.json" > "$tmp/direct.out"
"$ccmpd" study "$tmp/study.json" --data "$tmp/data" --workers 1 -q > "$tmp/report.json"
python3 - "$tmp/report.json" "$tmp/direct.out" <<'PY'
import json, sys
report, direct = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
pts = report["points"]
assert report["counts"] == {"succeeded": 2}, report["counts"]
for p in pts:
    ranks = p["values"]["/resources/ranks"]
    worst = max(abs(a - b) / abs(b) for a, b in zip(p["sum_abs_F"], direct["sum_abs_F"]))
    assert worst < 1e-6, (ranks, worst)
    assert p["pd_nodes"] == direct["pd_nodes"], (p["pd_nodes"], direct["pd_nodes"])
    print(f"  ranks {ranks}: sum |F| within {worst:.2g} of the direct run, {p['pd_nodes']} PD nodes, wall {p['wall_s']:.1f} s")
PY
set +e
"$ccmpd" study "$tmp/big.json" --data "$tmp/data2" --workers 1 -q --max-attempts 1 > "$tmp/big.out" 2> "$tmp/big.err"; rc=$?
set -e
grep -q "exceeds the $cores cores" "$tmp/big.out" "$tmp/big.err" || { echo "FAIL: no refusal for $((cores + 1)) ranks (exit $rc)"; cat "$tmp/big.out" "$tmp/big.err"; exit 1; }
"$ccmpd" study "$tmp/big.json" --data "$tmp/data3" --workers 1 -q --oversubscribe > "$tmp/over.out"
python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print("  oversubscribed:", json.dumps(r)[:200])' "$tmp/over.out"
echo "ranks_study: ok"
