#!/usr/bin/env bash
# Slurm integration test (issue 8): a one-node Slurm cluster on localhost (munged, slurmctld,
# slurmd; configuration and state in a temporary directory), `ccmpd serve --executor slurm`, a
# six-point study submitted over HTTP and run as one job array (%1: one task at a time), the last
# point's job cancelled over HTTP while its array task waits (the executor scancels it: Slurm drops
# it from the array and never runs it), and the five results compared with a local run of the same
# study: equal to the last digit, with their HDF5 files in DIR/results.
# Exit 0 passed, 1 failed, 77 skipped (only where Slurm cannot be installed or started at all).
set -u
ccmpd="$(readlink -f "$1")"; root="$(readlink -f "$2")"
here="$(cd "$(dirname "$0")" && pwd)"
# shellcheck source=cluster.sh
source "$here/cluster.sh"
tmp="$(mktemp -d /tmp/ccmpd-slurm-XXXXXX)"
server_pid=""
cleanup() {
  [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  [ -n "${SLURM_CONF:-}" ] && scancel --quiet --user="$(id -un)" 2>/dev/null
  slurm_cluster_stop "$tmp/cluster"
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; [ -f "$tmp/server.log" ] && tail -20 "$tmp/server.log" >&2; exit 1; }

slurm_cluster_install || exit 77
rc=0; slurm_cluster_start "$tmp/cluster" || rc=$?
if [ "$rc" -ne 0 ]; then echo "SKIP: Slurm cannot start on this machine (see above)" >&2; exit 77; fi

# Six points: table 2's field with six positions of the cubic (zip of X1 and X2).
python3 - "$root/jobs/studies/table2.json" "$tmp/study.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
s["name"] = "slurm6"
s["sweep"] = {"/displacement/params/X1": [0.5, 12, 23, 6, 17, 9], "/displacement/params/X2": [7, 18, 30, 13, 24, 15]}
json.dump(s, open(sys.argv[2], "w"), indent=1)
PY

# The local reference run.
timeout 300 "$ccmpd" study "$tmp/study.json" --data "$tmp/local" -q >"$tmp/local.json" || fail "local study run"

timeout 600 "$ccmpd" serve --port 0 --port-file "$tmp/port" --data "$tmp/data" --executor slurm \
  --slurm-poll 0.3 --slurm-parallel 1 --slurm-grace 5 --slurm-shared-dir "$tmp/shared" >"$tmp/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do [ -s "$tmp/port" ] && break; sleep 0.1; done
[ -s "$tmp/port" ] || fail "server did not start"
url="http://127.0.0.1:$(cat "$tmp/port")"

sid="$(curl -sf -X POST -H 'Content-Type: application/json' --data-binary @"$tmp/study.json" "$url/v1/studies" |
  python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')" || fail "submit study"
echo "slurm: submitted study $sid"
# The last point's job: wait until it is in the job array (status running, stage 'slurm ...'), then cancel it.
last_job="$(curl -sf "$url/v1/studies/$sid" | python3 -c 'import json,sys; print(json.load(sys.stdin)["points"][5]["job"])')"
stage=""
for _ in $(seq 1 100); do
  stage="$(curl -sf "$url/v1/jobs/$last_job" | python3 -c 'import json,sys; j=json.load(sys.stdin); print(j["status"], j.get("stage",""))')"
  case "$stage" in "running slurm "*) break ;; esac
  sleep 0.1
done
case "$stage" in "running slurm "*) ;; *) fail "job $last_job never reached the array (last: $stage)";; esac
array_task="$(echo "$stage" | awk '{print $3}')"
array_id="${array_task%_*}"
before="$(squeue -h -r -t all -j "$array_id" -o '%i %T' | awk -v t="$array_task" '$1 == t {print $2}')"
echo "slurm: job $last_job is array task $array_task (Slurm: ${before:-absent}); cancelling it"
[ "$before" = "PENDING" ] || fail "array task $array_task should be PENDING behind %1 before the cancel, is '$before'"
curl -sf -X POST "$url/v1/jobs/$last_job/cancel" >/dev/null || fail "cancel $last_job"
# The executor's next poll scancels the task: a pending array task then leaves the array at once.
after="PENDING"
for _ in $(seq 1 50); do
  after="$(squeue -h -r -t all -j "$array_id" -o '%i %T' | awk -v t="$array_task" '$1 == t {print $2}')"
  [ -z "$after" ] || [ "$after" = "CANCELLED" ] && break
  sleep 0.1
done
[ -z "$after" ] || [ "$after" = "CANCELLED" ] || fail "array task $array_task still '$after' after the cancel (no scancel?)"
echo "slurm: after the cancel, Slurm has array task $array_task ${after:-removed from the array}"

t0=$(date +%s)
done_json=""
for _ in $(seq 1 1200); do
  done_json="$(curl -sf "$url/v1/studies/$sid")"
  echo "$done_json" | python3 -c 'import json,sys; sys.exit(0 if json.load(sys.stdin)["done"] else 1)' && break
  sleep 0.2
done
echo "$done_json" | python3 -c 'import json,sys; sys.exit(0 if json.load(sys.stdin)["done"] else 1)' || fail "study not done in time"
echo "slurm: study done $(( $(date +%s) - t0 )) s after the cancel"
# Slurm ran exactly the five other tasks (MinJobAge keeps finished ones listed), never the cancelled one.
squeue -h -r -t all -j "$array_id" -o '%i %T' | sort >"$tmp/squeue.txt"
cat "$tmp/squeue.txt"
python3 - "$tmp/squeue.txt" "$array_id" <<'PY' || fail "Slurm's record of the array"
import sys
rows = dict(l.split() for l in open(sys.argv[1]) if l.strip())
aid = sys.argv[2]
assert rows == {f"{aid}_{i}": "COMPLETED" for i in range(5)}, rows
PY

curl -sf "$url/v1/studies/$sid/report" >"$tmp/slurm.json" || fail "report"
ls "$tmp/data/results" >"$tmp/h5.txt"
python3 - "$tmp/local.json" "$tmp/slurm.json" "$tmp/h5.txt" <<'PY' || fail "results differ"
import json, sys
local = json.load(open(sys.argv[1]))["points"]
slurm = json.load(open(sys.argv[2]))["points"]
h5 = [l.strip() for l in open(sys.argv[3]) if l.strip().endswith(".h5")]
assert len(local) == len(slurm) == 6, (len(local), len(slurm))
status = [p["status"] for p in slurm]
assert status == ["succeeded"] * 5 + ["cancelled"], status
for a, b in zip(local[:5], slurm[:5]):
    assert a["values"] == b["values"], (a["values"], b["values"])
    for key in ("e_r", "sum_F", "sum_abs_F", "F_analytical", "nodes", "pd_nodes"):
        assert a[key] == b[key], (b["point"], key, a[key], b[key])
assert len(h5) == 5, h5
print("slurm: 5 results equal the local run's (e_r, sum_F, sum_abs_F, F_analytical, nodes), 5 HDF5 files, 1 cancelled")
PY
grep -q "as array" "$tmp/server.log" || fail "no job array in the server log"
grep "slurm: chunk" "$tmp/server.log"
# Nothing of the server's chunk directories is left once every task ended.
[ -z "$(ls -A "$tmp/shared/chunks" 2>/dev/null)" ] || fail "chunk directories left: $(ls "$tmp/shared/chunks")"

# A job that asks for 2 MPI ranks (resources.ranks, solver.type petsc): its array task gets
# --ntasks=2 and starts the engine with srun; the result equals a local direct run's.
python3 - "$root/tests/specs/brokenshire_tiny.json" "$tmp" <<'PY'
import json, sys
base, tmp = json.load(open(sys.argv[1])), sys.argv[2]
json.dump(dict(base, solver={"type": "direct"}), open(f"{tmp}/tiny_direct.json", "w"))
petsc = dict(base, solver={"type": "petsc"}, resources={"ranks": 2})
json.dump({"name": "slurm ranks", "base": petsc, "sweep": {"/loading/steps": [20]}}, open(f"{tmp}/ranks.json", "w"))
PY
timeout 300 "$ccmpd" run -q "$tmp/tiny_direct.json" >"$tmp/tiny_direct.out" 2>/dev/null || fail "local direct run of the tiny spec"
rid="$(curl -sf -X POST -H 'Content-Type: application/json' --data-binary @"$tmp/ranks.json" "$url/v1/studies" |
  python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')" || fail "submit the 2-rank study"
for _ in $(seq 1 1500); do
  curl -sf "$url/v1/studies/$rid" | python3 -c 'import json,sys; sys.exit(0 if json.load(sys.stdin)["done"] else 1)' && break
  sleep 0.2
done
curl -sf "$url/v1/studies/$rid/report" >"$tmp/ranks_report.json" || fail "2-rank report"
python3 - "$tmp/ranks_report.json" "$tmp/tiny_direct.out" <<'PY' || fail "the 2-rank job"
import json, sys
p = json.load(open(sys.argv[1]))["points"][0]
d = json.load(open(sys.argv[2]))
assert p["status"] == "succeeded", p
worst = max(abs(a - b) / abs(b) for a, b in zip(p["sum_abs_F"], d["sum_abs_F"]))
assert worst < 1e-6 and p["pd_nodes"] == d["pd_nodes"], (worst, p["pd_nodes"], d["pd_nodes"])
print(f"slurm: the 2-rank PETSc job (srun --ntasks=2) succeeded, sum |F| within {worst:.2g} of the direct run")
PY
# The ranks joined one MPI world of 2 (not two singletons): the stored result says so.
h5="$(ls -t "$tmp/data/results/"*.h5 | head -1)"
/usr/bin/python3 - "$h5" <<'PY' || fail "the 2-rank job's result file"
import h5py, json, sys
r = json.loads(h5py.File(sys.argv[1], "r")["result"][()])
assert r["numerics"]["ranks"] == 2, r["numerics"]
print(f"slurm: {sys.argv[1].split('/')[-1]}: numerics.ranks = {r['numerics']['ranks']}, {r['solver']['name'][:60]}...")
PY
kill "$server_pid"; wait "$server_pid" 2>/dev/null; server_pid=""
echo "PASS: slurm executor integration"
