#!/usr/bin/env bash
# Durability: start a 20-job study, kill -9 the server part-way, restart it on the same data
# directory, and check that all 20 jobs succeed with exactly 20 results (and 20 HDF5 files).
# Usage: kill9_recovery.sh CCMPD_BINARY
set -euo pipefail
ccmpd=$(realpath "$1")
work=$(mktemp -d)
pid=""
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill "$pid"; wait "$pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
data=$work/data

start_server() {
  rm -f "$work/port"
  "$ccmpd" serve --port 0 --port-file "$work/port" --data "$data" --workers 2 --lease-seconds 3 2>>"$work/server.log" &
  pid=$!
  for _ in $(seq 100); do [ -s "$work/port" ] && break; sleep 0.1; done
  [ -s "$work/port" ] || { echo "server did not start"; cat "$work/server.log"; exit 1; }
  url="http://127.0.0.1:$(cat "$work/port")"
}

counts() {  # prints "succeeded running queued failed"
  curl -sS --max-time 10 "$url/v1/studies/$study" | python3 -c '
import json, sys
c = json.load(sys.stdin)["counts"]
print(c["succeeded"], c["running"], c["queued"], c["failed"] + c["cancelled"])'
}

# 20 points of case (e) at fine resolutions (each solve takes a noticeable fraction of a second).
python3 - "$work/study.json" <<'PY'
import json, sys
base = {"scene": "bar1d", "grid": {"length": 30, "dx": 0.001}, "horizon": 3,
        "pd_region": {"min": [10], "max": [20]}, "material": {"E": 1},
        "pd_model": {"type": "bond_based", "alpha": 1},
        "displacement": {"u": ["x < X1 ? a*x : (x < X2 ? a/(3*X1^2)*x^3 + 2*a/3*X1 : a*(X2/X1)^2*(x-X2) + a/(3*X1^2)*(X2^3+2*X1^3))"],
                         "params": {"a": 0.0001, "X1": 17, "X2": 24}}}
dx = [round(0.001 + 0.00002 * i, 6) for i in range(20)]
json.dump({"name": "kill9", "base": base, "mode": "product", "sweep": {"/grid/dx": dx}}, open(sys.argv[1], "w"))
PY

start_server
location=$(curl -sS --max-time 10 -D - -o /dev/null -H 'Content-Type: application/json' \
             --data-binary @"$work/study.json" "$url/v1/studies" | tr -d '\r' | sed -n 's/^Location: //p')
study=${location##*/}
[ -n "$study" ] || { echo "no study created"; exit 1; }

# Wait until the study is part-way: some results stored, some jobs running.
for _ in $(seq 600); do
  read -r ok running queued bad < <(counts)
  if [ "$ok" -ge 3 ] && [ "$running" -ge 1 ]; then break; fi
  sleep 0.05
done
kill -9 "$pid"
wait "$pid" 2>/dev/null || true
pid=""
echo "killed the server with $ok succeeded, $running running, $queued queued"
if [ "$ok" -ge 20 ]; then echo "FAIL: the study finished before the kill; the test proves nothing"; exit 1; fi
if [ "$running" -lt 1 ]; then echo "FAIL: no job was running at the kill"; exit 1; fi

# The children die with the server (PR_SET_PDEATHSIG).
sleep 1
left=$(ps -eo args | grep -F -c "$data/work/" | tr -d ' ' || true)
left=$((left - 1))  # the grep itself
if [ "$left" -gt 0 ]; then echo "FAIL: $left child process(es) outlived the server"; exit 1; fi
before=$(sqlite3 "$data/ccmpd.sqlite" "SELECT count(*) FROM results")

start_server
for _ in $(seq 1200); do
  read -r ok running queued bad < <(counts)
  if [ $((running + queued)) -eq 0 ]; then break; fi
  sleep 0.1
done
echo "after restart: $ok succeeded, $bad failed or cancelled ($before results were stored before the kill)"
results=$(sqlite3 "$data/ccmpd.sqlite" "SELECT count(*) FROM results")
distinct=$(sqlite3 "$data/ccmpd.sqlite" "SELECT count(DISTINCT job_id) FROM results")
expired=$(sqlite3 "$data/ccmpd.sqlite" "SELECT count(*) FROM attempts WHERE outcome = 'lease_expired'")
files=$(find "$data/results" -name '*.h5' | wc -l | tr -d ' ')
tmp=$(find "$data/results" -name '*.tmp' | wc -l | tr -d ' ')
missing=0
while read -r path; do [ -f "$path" ] || missing=$((missing + 1)); done < <(sqlite3 "$data/ccmpd.sqlite" "SELECT h5_path FROM results")
echo "results=$results distinct_jobs=$distinct h5_files=$files requeued_attempts=$expired missing_files=$missing tmp_files=$tmp"
[ "$ok" -eq 20 ] || { echo "FAIL: $ok of 20 succeeded"; cat "$work/server.log"; exit 1; }
[ "$results" -eq 20 ] && [ "$distinct" -eq 20 ] || { echo "FAIL: expected 20 results"; exit 1; }
[ "$files" -eq 20 ] || { echo "FAIL: expected 20 HDF5 files"; exit 1; }
[ "$missing" -eq 0 ] && [ "$tmp" -eq 0 ] || { echo "FAIL: missing or temporary files"; exit 1; }
[ "$expired" -ge 1 ] || { echo "FAIL: no attempt was requeued"; exit 1; }
[ "$before" -lt 20 ] || { echo "FAIL: nothing was left to recover"; exit 1; }
echo "PASS: kill -9 lost nothing"
