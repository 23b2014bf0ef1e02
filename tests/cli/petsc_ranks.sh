#!/usr/bin/env bash
# mpirun -n N ccmpd run with solver.type "petsc": N = 1, 2 and 4 ranks reproduce the direct solver's
# bond state at every step and its reactions to 1e-8 (2D coarse three-point bending, with GAMG and
# with MUMPS + Woodbury row updates; 3D Brokenshire tiny on 1 and 2 ranks); one result document on stdout and one set of files from rank 0; a bad
# PETSc option exits 2 naming /solver/petsc_options once; a non-PETSc spec on 2 ranks exits 2.
set -euo pipefail
ccmpd="$1"; src="$2"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
# OpenMPI refuses root unless told (tests and CI only); 4 ranks on 2 cores need --oversubscribe.
if [ "$(id -u)" -eq 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
mpi=(mpirun --oversubscribe --bind-to none)
export OMP_NUM_THREADS=1

with_solver() {  # spec, solver JSON, output
  python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); d["solver"]=json.loads(sys.argv[2]); json.dump(d,open(sys.argv[3],"w"))' "$1" "$2" "$3"
}
compare() {  # reference, candidate, reaction keys...
  python3 - "$@" <<'PY'
import json, sys
ref, cand, keys = json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), sys.argv[3:]
a, b = cand["history"], ref["history"]
assert len(a) == len(b), f"{len(a)} steps against {len(b)}"
worst = 0.0
for x, y in zip(a, b):
    for k in ("broken_bonds", "pd_nodes", "pd_nodes_scheme2"):
        assert x[k] == y[k], f"step {x['step']}: {k} {x[k]} against {y[k]}"
    for k in keys:
        if y[k] != 0:
            worst = max(worst, abs(x[k] - y[k]) / abs(y[k]))
assert worst <= 1e-8, f"reactions differ by {worst:.3g} (relative)"
print(f"  {sys.argv[2].split('/')[-1]}: {len(a)} steps, {a[-1]['broken_bonds']} broken bonds, same bond state; "
      f"reactions within {worst:.2g}; {cand['numerics']['ranks']} ranks, {cand['solver']['iterations']} iterations")
PY
}

with_solver "$src/jobs/three_point_bending/coarse.json" '{"type":"direct"}' "$tmp/tpb_direct.json"
with_solver "$src/jobs/three_point_bending/coarse.json" '{"type":"petsc"}' "$tmp/tpb_petsc.json"
"$ccmpd" run -q "$tmp/tpb_direct.json" > "$tmp/tpb_direct.out"
for n in 1 2 4; do
  "${mpi[@]}" -n "$n" "$ccmpd" run -q "$tmp/tpb_petsc.json" --out "$tmp/tpb_out$n" > "$tmp/tpb_petsc$n.out"
  compare "$tmp/tpb_direct.out" "$tmp/tpb_petsc$n.out" F_A F_B F_C F_C_scheme2
  [ -f "$tmp/tpb_out$n/result.json" ] || { echo "FAIL: $n ranks wrote no result.json"; exit 1; }
done
# The snapshots' D2 field (each rank computes the nodes it owns, the parts joined in rank order):
# on 2 and 4 ranks the one-rank field, node by node, to the solves' tolerance.
if command -v h5dump >/dev/null; then
  last=$(h5dump -n "$tmp/tpb_out1/result.h5" | awk '$1 == "dataset" && $2 ~ /^\/steps\/.*\/D2$/ {d = $2} END {print d}')
  for n in 1 2 4; do h5dump -m "%.17g" -d "$last" "$tmp/tpb_out$n/result.h5" > "$tmp/d2_$n.txt"; done
  python3 - "$tmp/d2_1.txt" "$tmp/d2_2.txt" "$tmp/d2_4.txt" "$last" <<'PY'
import re, sys
def values(f):
    body = open(f).read().split("DATA {", 1)[1]
    return [float(x) for x in re.findall(r"\(\d+\):\s*([^\n]+)", body) for x in x.replace(",", " ").split()]
one = values(sys.argv[1])
scale = max(abs(v) for v in one)
assert len(one) > 1000 and scale > 0, (len(one), scale)
for f in sys.argv[2:4]:
    other = values(f)
    assert len(other) == len(one), (len(other), len(one))
    worst = max(abs(a - b) for a, b in zip(one, other)) / scale
    assert worst <= 1e-6, f"{f}: D2 differs from one rank's by {worst:.3g} of its largest value"
    print(f"  {sys.argv[4]} on {f.split('_')[-1][:-4]} ranks: {len(other)} nodes, within {worst:.2g} of one rank's (largest {scale:.3g})")
PY
fi

# MUMPS keeps its factors across break events and takes the driver's Woodbury row updates, the
# update replicated on every rank: on 1, 2 and 4 ranks the same bond state as the direct run, the
# factors kept through every event (set up once, and once more after a re-split of the rows), and
# on one rank the same W columns and largest rank as the direct driver's updates of its UMFPACK LU.
with_solver "$src/jobs/three_point_bending/coarse.json" \
  '{"type":"petsc","petsc_options":"-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps"}' "$tmp/tpb_mumps.json"
for n in 1 2 4; do
  "${mpi[@]}" -n "$n" "$ccmpd" run -q "$tmp/tpb_mumps.json" > "$tmp/tpb_mumps$n.out"
  compare "$tmp/tpb_direct.out" "$tmp/tpb_mumps$n.out" F_A F_B F_C F_C_scheme2
  python3 - "$tmp/tpb_direct.out" "$tmp/tpb_mumps$n.out" <<'PY'
import json, sys
d, m = (json.load(open(f)) for f in sys.argv[1:])
num, sd, sm = m["numerics"], d["solver"], m["solver"]
assert num["update"] == "woodbury" and num["woodbury_solves"] > 0 and num["woodbury_refused"] == 0, num
# A re-split of the rows by weight (at the PD seed, on more than one rank) sets the factors up anew.
assert num["pc_setups"] == 1 + num["rank_splits"] and num["pc_rebuilds"] == 0, num
if num["rank_splits"] == 0:
    assert sm["woodbury_columns"] == sd["woodbury_columns"] > 0, (sm["woodbury_columns"], sd["woodbury_columns"])
    assert sm["woodbury_max_rank"] == sd["woodbury_max_rank"], (sm["woodbury_max_rank"], sd["woodbury_max_rank"])
else:  # the re-split's new base: rows that the base already had become new columns again
    assert sm["woodbury_columns"] > 0, sm
assert num["worst_residual"] <= 1e-10, num
print(f"  MUMPS + Woodbury on {num['ranks']} rank(s): {num['woodbury_solves']} updates, {num['pc_setups']} factorization(s), "
      f"{sm['woodbury_columns']} W columns (direct: {sd['woodbury_columns']}), rank <= {sm['woodbury_max_rank']}")
PY
done

with_solver "$src/tests/specs/brokenshire_tiny.json" '{"type":"direct"}' "$tmp/bt_direct.json"
with_solver "$src/tests/specs/brokenshire_tiny.json" '{"type":"petsc"}' "$tmp/bt_petsc.json"
"$ccmpd" run -q "$tmp/bt_direct.json" > "$tmp/bt_direct.out"
for n in 1 2; do
  "${mpi[@]}" -n "$n" "$ccmpd" run -q "$tmp/bt_petsc.json" > "$tmp/bt_petsc$n.out"
  compare "$tmp/bt_direct.out" "$tmp/bt_petsc$n.out" F_A F_B F_C F_D
done

# Rows balanced by weight: the PD rows (many times a FEM row's non-zeros, numbered together) made
# an equal count of nodes per rank uneven; on 2 ranks the nodes are split again by non-zeros once
# the PD zone appears, and the largest rank ends within 1.2 of the mean (one rank: no split).
# The weights are the entries the products read: K's rows with the BAIJ copy
# (split_dilatation false), L + H + G's with the split rows, where a PD row weighs about a third
# as much (the default run above: within 1.2 as well, split or not).
with_solver "$src/tests/specs/brokenshire_tiny.json" '{"type":"petsc","split_dilatation":false}' "$tmp/bt_baij.json"
for n in 1 2; do
  "${mpi[@]}" -n "$n" "$ccmpd" run -q "$tmp/bt_baij.json" > "$tmp/bt_baij$n.out"
  compare "$tmp/bt_direct.out" "$tmp/bt_baij$n.out" F_A F_B F_C F_D
done
python3 - "$tmp/bt_baij1.out" "$tmp/bt_baij2.out" "$tmp/bt_petsc2.out" <<'PY'
import json, sys
one, two, split = (json.load(open(f))["numerics"] for f in sys.argv[1:])
assert one["rank_splits"] == 0 and one["row_share"] == 1.0, one
assert two["rank_splits"] >= 1, two
assert 1.0 <= two["row_share"] <= 1.2, two
assert split["operator"] == "split" and 1.0 <= split["row_share"] <= 1.2, split
# ... and its products took H's ghost dilatations through split_mult's own scatter (the run above
# matched the direct one with them).
assert split["split_theta_ghosts"] > 0, split
print(f"  rows by weight on 2 ranks: {two['rank_splits']} split(s), largest rank's non-zeros {two['row_share']:.3f} x the mean; "
      f"split rows: {split['rank_splits']} split(s), {split['row_share']:.3f}")
PY

# The e_r-controlled switching (its column sums are added over the ranks) on 2 ranks: the same
# bond states, typings and target_met at every step as the direct run.
python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); d["switching"]={"scheme":"e_r","e_r_target":5e-3}; json.dump(d,open(sys.argv[2],"w"))' \
  "$src/jobs/three_point_bending/coarse.json" "$tmp/er_base.json"
with_solver "$tmp/er_base.json" '{"type":"direct"}' "$tmp/er_direct.json"
with_solver "$tmp/er_base.json" '{"type":"petsc"}' "$tmp/er_petsc.json"
"$ccmpd" run -q "$tmp/er_direct.json" > "$tmp/er_direct.out"
"${mpi[@]}" -n 2 "$ccmpd" run -q "$tmp/er_petsc.json" > "$tmp/er_petsc2.out"
compare "$tmp/er_direct.out" "$tmp/er_petsc2.out" F_A F_B F_C
python3 - "$tmp/er_direct.out" "$tmp/er_petsc2.out" <<'PY'
import json, sys
d, p = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert [h.get("target_met") for h in p["history"]] == [h.get("target_met") for h in d["history"]]
assert p["switching"]["adaptive_solves"] == d["switching"]["adaptive_solves"] > 0, (p["switching"], d["switching"])
print(f"  e_r switching on 2 ranks: {p['switching']['target_met_steps']} of {p['switching']['coupled_steps']} coupled steps met, "
      f"{p['switching']['adaptive_solves']} adaptive solves, as the direct run")
PY

# A bad option: exit 2, the pointer named once (rank 0 speaks), nothing on stdout.
with_solver "$src/tests/specs/brokenshire_tiny.json" '{"type":"petsc","petsc_options":"-ksp_typo 3"}' "$tmp/bad.json"
set +e
"${mpi[@]}" -n 2 "$ccmpd" run -q "$tmp/bad.json" > "$tmp/bad.out" 2> "$tmp/bad.err"; rc=$?
set -e
[ "$rc" -eq 2 ] || { echo "FAIL: bad PETSc option exited $rc, expected 2"; cat "$tmp/bad.err"; exit 1; }
[ "$(grep -c '/solver/petsc_options:' "$tmp/bad.err")" -eq 1 ] || { echo "FAIL: /solver/petsc_options not named once"; cat "$tmp/bad.err"; exit 1; }
[ ! -s "$tmp/bad.out" ] || { echo "FAIL: a refused run printed a result"; exit 1; }
echo "  bad option on 2 ranks: exit 2, $(grep '/solver/petsc_options:' "$tmp/bad.err" | cut -c1-120)"

# A serial backend on 2 ranks would run twice: refused.
set +e
"${mpi[@]}" -n 2 "$ccmpd" run -q "$tmp/bt_direct.json" > "$tmp/serial.out" 2> "$tmp/serial.err"; rc=$?
set -e
[ "$rc" -eq 2 ] && grep -q '/solver/type:' "$tmp/serial.err" || { echo "FAIL: direct solver on 2 ranks: exit $rc"; cat "$tmp/serial.err"; exit 1; }
echo "petsc_ranks: ok"
