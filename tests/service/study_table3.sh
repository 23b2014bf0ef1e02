#!/usr/bin/env bash
# The embedded study runner on the paper's table 3: every point succeeds, case (e) gives the table's
# e_r, the fitted order of sum_F in delta at m = 3 is 2, and a second run reuses the stored results.
# Usage: study_table3.sh CCMPD_BINARY SOURCE_DIR
set -euo pipefail
ccmpd=$(realpath "$1")
cd "$2"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$ccmpd" study jobs/studies/table3.json --data "$work/data" --workers 2 > "$work/report.json" 2> "$work/stderr"
python3 - "$work/report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
pts = r["points"]
assert len(pts) == 5 and all(p["status"] == "succeeded" for p in pts), pts
e = pts[0]
assert abs(e["e_r"][0] - 5.7837e-4) < 5e-8, e["e_r"]
assert [p["horizon"] for p in pts] == [3.0, 3.0, 3.0, 1.5, 0.5], [p["horizon"] for p in pts]
fit = r["convergence"]
assert len(fit) == 1 and fit[0]["points"] == [0, 3, 4], fit
assert abs(fit[0]["slope"] - 2.0) < 0.05 and fit[0]["theory"] == 2, fit
print("table 3: e_r =", [p["e_r"][0] for p in pts], "slope", fit[0]["slope"])
PY
grep -q "fitted order of sum_F in delta" "$work/stderr"
# Again, as CSV: the same jobs, nothing rerun.
"$ccmpd" study jobs/studies/table3.json --data "$work/data" --format csv -q > "$work/report.csv"
[ "$(grep -c ',succeeded,' "$work/report.csv")" -eq 5 ]
head -1 "$work/report.csv" | grep -q '^point,job,status,/grid/dx,/m,horizon,m,dx,nodes,e_r_x,sum_F_x,sum_abs_F_x,F_analytical_x,wall_s,cpu_s,max_rss_kb$'
grep -q '^# convergence at m=3' "$work/report.csv"
runs=$(sqlite3 "$work/data/ccmpd.sqlite" "SELECT count(*) FROM attempts")
[ "$runs" -eq 5 ] || { echo "FAIL: $runs attempts, expected 5 (the second run must reuse the results)"; exit 1; }
# An invalid study exits 2 and names the sweep pointer.
python3 -c 'import json; s = json.load(open("jobs/studies/table3.json")); s["sweep"]["/m"] = [3]; json.dump(s, open("'"$work"'/bad.json", "w"))'
set +e
"$ccmpd" study "$work/bad.json" --data "$work/data2" -q > /dev/null 2> "$work/bad.err"
rc=$?
set -e
[ "$rc" -eq 2 ] || { echo "FAIL: exit $rc for an invalid study"; exit 1; }
grep -q '/sweep/~1m' "$work/bad.err"
echo "PASS"
