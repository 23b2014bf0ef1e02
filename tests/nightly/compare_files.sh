#!/usr/bin/env bash
# `ccmpd compare A.json B.json` with two snapshot files and no data directory (issue 15, item 6):
# an equal pair passes (exit 0, nothing written into the working directory), a pair whose sum_F
# differs by 1e-3 (relative) is an accuracy regression naming exactly that point and metric
# (exit 1), --html writes the report.
# Usage: compare_files.sh CCMPD_BINARY
set -u
ccmpd="$(readlink -f "$1")"
tmp="$(mktemp -d /tmp/ccmpd-compare-files-XXXXXX)"
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

python3 - "$tmp" <<'PY'
import json, sys
d = sys.argv[1]
def snapshot(scale):
    pts = []
    for k, dx in enumerate([1.0, 0.5]):
        pts.append({"point": k, "values": {"/grid/dx": dx}, "job": "j%d" % (k + 1), "status": "succeeded",
                    "scene": "bar1d", "spec_sha256": "h%d" % k, "e_r": [5.78e-4 / (k + 1)],
                    "sum_F": [-2.3e-7 * (k + 1) * (scale if k == 1 else 1.0)], "sum_abs_F": [4e-4],
                    "nodes": 31 * (k + 1), "pd_nodes": 7, "code_version": "test", "wall_s": 0.2, "cpu_s": 0.2, "max_rss_kb": 1000})
    return {"format": "ccmpd-snapshot/1", "code_versions": ["test"],
            "studies": [{"study": "s1", "name": "table2", "mode": "product", "hash": "x", "code_versions": ["test"], "points": pts}]}
json.dump(snapshot(1.0), open(d + "/a.json", "w"))
json.dump(snapshot(1.0), open(d + "/b.json", "w"))
json.dump(snapshot(1.001), open(d + "/c.json", "w"))
PY

mkdir "$tmp/cwd"
cd "$tmp/cwd" || fail "cd"
"$ccmpd" compare ../a.json ../b.json -q >"$tmp/ab.json" 2>"$tmp/ab.err"
rc=$?
[ $rc -eq 0 ] || fail "equal snapshot files should pass without a data directory (exit $rc): $(cat "$tmp/ab.err")"
[ -z "$(ls -A "$tmp/cwd")" ] || fail "compare of two files wrote into the working directory: $(ls -A "$tmp/cwd")"
python3 -c '
import json, sys
c = json.load(open(sys.argv[1]))
assert c["verdict"] == "pass", c["verdict"]
assert c["counts"]["points"] == 2, c["counts"]
assert c["counts"]["metrics_checked"] == 4, c["counts"]
' "$tmp/ab.json" || fail "the passing comparison"

"$ccmpd" compare ../a.json ../c.json -q --html "$tmp/ac.html" --json "$tmp/ac.json" 2>"$tmp/ac.err"
rc=$?
[ $rc -eq 1 ] || fail "a sum_F change of 1e-3 should exit 1 (exit $rc): $(cat "$tmp/ac.err")"
python3 -c '
import json, sys
c = json.load(open(sys.argv[1]))
assert c["verdict"] == "accuracy_regression", c["verdict"]
regs = c["accuracy_regressions"]
assert [(r["metric"], r["point"]) for r in regs] == [("sum_F.0", 1)], regs
assert abs(regs[0]["candidate"] / regs[0]["baseline"] - 1.001) < 1e-12, regs[0]
' "$tmp/ac.json" || fail "the regression report"
grep -q "ACCURACY REGRESSION" "$tmp/ac.html" || fail "no HTML report"

# A name that is no file still needs a data directory, and says so.
"$ccmpd" compare main ../a.json -q >/dev/null 2>"$tmp/nd.err"
[ $? -eq 2 ] && grep -q "no data directory" "$tmp/nd.err" || fail "a baseline name without a data directory: $(cat "$tmp/nd.err")"
echo "PASS: compare of two snapshot files without a data directory"
