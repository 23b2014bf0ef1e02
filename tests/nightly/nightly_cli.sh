#!/usr/bin/env bash
# `ccmpd nightly` / `ccmpd compare` / `ccmpd baseline` end to end (issue 8), embedded and against
# a server: --init names the first run as the baseline; an unchanged rerun passes (exit 0); a
# changed load scale moves sum_F but not e_r (e_r is scale-free), so the comparison flags exactly
# sum_F (exit 1); the HTML report is written; the HTTP endpoints give the same verdicts.
set -u
ccmpd="$(readlink -f "$1")"; root="$(readlink -f "$2")"
tmp="$(mktemp -d /tmp/ccmpd-nightly-XXXXXX)"
server_pid=""
cleanup() { [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null; rm -rf "$tmp"; }
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

mkdir -p "$tmp/suite/studies"
cp "$root/jobs/studies/table2.json" "$root/jobs/studies/table3.json" "$tmp/suite/studies/"
cp "$root/jobs/nightly_tolerances.json" "$tmp/suite/"
cat >"$tmp/suite/nightly.json" <<'J'
{"name": "mini", "studies": ["studies/table2.json", "studies/table3.json"], "tolerances": "nightly_tolerances.json"}
J

# 1. No baseline yet: refused without --init, created with it.
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --data "$tmp/d" -q --report-dir "$tmp/r" >/dev/null 2>"$tmp/err"
[ $? -eq 2 ] || fail "nightly without a baseline should exit 2"
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --data "$tmp/d" -q --init >"$tmp/init.json" || fail "--init"
"$ccmpd" baseline list --data "$tmp/d" | python3 -c '
import json, sys
b = json.load(sys.stdin)["baselines"]
assert [x["name"] for x in b] == ["main"], b
assert b[0]["points"] == 10, b[0]
assert len(b[0]["studies"]) == 2 and b[0]["code_versions"], b[0]
' || fail "baseline list"

# 2. An unchanged rerun passes.
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --data "$tmp/d" -q --report-dir "$tmp/r" >"$tmp/n1.json" || fail "unchanged rerun should pass"
python3 - "$tmp/n1.json" "$tmp/r/latest.json" <<'PY' || fail "pass report"
import json, sys
n = json.load(open(sys.argv[1])); c = json.load(open(sys.argv[2]))
assert n["verdict"] == "pass" and c["verdict"] == "pass"
assert c["counts"]["points"] == 10 and c["counts"]["metrics_checked"] == 20, c["counts"]
assert n["candidate"] != json.load(open(sys.argv[2]))["baseline"]["studies"]  # a fresh run, not the baseline's studies
PY
[ -s "$tmp/r/latest.html" ] || fail "no HTML report"
grep -q "<svg" "$tmp/r/latest.html" || fail "no plots in the HTML report"

# 2b. --promote after a pass moves the baseline to this run's studies.
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --data "$tmp/d" -q --report-dir "$tmp/r" --promote >"$tmp/np.json" || fail "--promote rerun should pass"
"$ccmpd" baseline list --data "$tmp/d" >"$tmp/bl.json" || fail "baseline list after --promote"
python3 - "$tmp/np.json" "$tmp/bl.json" <<'PY' || fail "--promote did not move the baseline"
import json, sys
n = json.load(open(sys.argv[1])); b = json.load(open(sys.argv[2]))["baselines"][0]
assert n["verdict"] == "pass", n
ids = sorted(str(s.get("id", s)) if isinstance(s, dict) else str(s) for s in b["studies"])
assert ids == sorted(str(c) for c in n["candidate"]), (ids, n["candidate"])
assert b["description"].startswith("nightly --promote"), b["description"]
PY
cp "$tmp/bl.json" "$tmp/bl_before.json"

# 3. Change the load scale a of table 2 by 1e-3: sum_F moves (linear in a), e_r does not.
python3 - "$tmp/suite/studies/table2.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); s["base"]["displacement"]["params"]["a"] *= 1.001
json.dump(s, open(sys.argv[1], "w"))
PY
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --data "$tmp/d" -q --report-dir "$tmp/r" --promote >"$tmp/n2.json"
[ $? -eq 1 ] || fail "an accuracy regression should exit 1"
# --promote leaves the baseline alone when the comparison fails.
"$ccmpd" baseline list --data "$tmp/d" >"$tmp/bl_after.json" || fail "baseline list after a failed --promote"
python3 -c 'import json,sys; a=json.load(open(sys.argv[1]))["baselines"][0]; b=json.load(open(sys.argv[2]))["baselines"][0]; assert a["studies"] == b["studies"] and a["description"] == b["description"], (a, b)' "$tmp/bl_before.json" "$tmp/bl_after.json" || fail "a failed --promote moved the baseline"
python3 - "$tmp/r/latest.json" <<'PY' || fail "regression report"
import json, sys
c = json.load(open(sys.argv[1]))
regs = c["accuracy_regressions"]
assert c["verdict"] == "accuracy_regression"
assert {r["metric"] for r in regs} == {"sum_F.0"}, regs
assert {r["study"] for r in regs} == {"table2"}, regs
for r in regs:
    assert abs(r["candidate"] / r["baseline"] - 1.001) < 1e-9, r
t3 = [s for s in c["studies"] if s["name"] == "table3"][0]
assert t3["verdict"] == "pass"
PY
cand="$(python3 -c 'import json,sys; print(",".join(json.load(open(sys.argv[1]))["candidate"]))' "$tmp/n2.json")"
"$ccmpd" compare main "$cand" --data "$tmp/d" --html "$tmp/c.html" --json "$tmp/c.json" -q
[ $? -eq 1 ] || fail "ccmpd compare should exit 1 on the regression"
grep -q "ACCURACY REGRESSION" "$tmp/c.html" || fail "compare HTML"
# Loose tolerances on sum_F: passes.
echo '{"metrics": {"sum_F": {"rtol": 0.01, "atol": 1e-12}}}' >"$tmp/loose.json"
"$ccmpd" compare main "$cand" --data "$tmp/d" --tolerances "$tmp/loose.json" -q >/dev/null || fail "loose tolerances should pass"

# 4. The same against a server.
"$ccmpd" serve --port 0 --port-file "$tmp/port" --data "$tmp/s" --workers 2 >"$tmp/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do [ -s "$tmp/port" ] && break; sleep 0.1; done
url="http://127.0.0.1:$(cat "$tmp/port")"
cp "$root/jobs/studies/table2.json" "$tmp/suite/studies/table2.json"
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --server "$url" -q --init >/dev/null || fail "server --init"
"$ccmpd" nightly --baseline main --suite "$tmp/suite/nightly.json" --server "$url" -q --report-dir "$tmp/r2" >"$tmp/n3.json" || fail "server rerun should pass"
curl -sf "$url/v1/baselines/main" | python3 -c 'import json,sys; b=json.load(sys.stdin); assert b["points"] == 10 and "snapshot" in b' || fail "GET baseline"
cand="$(python3 -c 'import json,sys; print(json.dumps(json.load(open(sys.argv[1]))["candidate"]))' "$tmp/n3.json")"
code="$(curl -s -o "$tmp/cmp.json" -w '%{http_code}' -X POST -H 'Content-Type: application/json' \
  --data "{\"baseline\": \"main\", \"candidate\": $cand, \"tolerances\": {\"default\": {\"rtol\": 0, \"atol\": 0}}}" "$url/v1/comparisons")"
[ "$code" = "201" ] || fail "POST /v1/comparisons: $code $(cat "$tmp/cmp.json")"
id="$(python3 -c 'import json,sys; c=json.load(open(sys.argv[1])); assert c["verdict"] == "pass", c["accuracy_regressions"]; print(c["id"])' "$tmp/cmp.json")" || fail "exact comparison of two runs of one build"
curl -sf "$url/v1/comparisons/$id?format=html" | grep -q "<svg" || fail "GET comparison HTML"
code="$(curl -s -o "$tmp/p.json" -w '%{http_code}' -X POST -H 'Content-Type: application/json' --data '{"baseline": "main", "candidate": "s1", "tolerances": {"metrics": {"e_r": {"rtol": -1}}}}' "$url/v1/comparisons")"
[ "$code" = "422" ] && grep -q '"/tolerances/metrics/e_r/rtol"' "$tmp/p.json" || fail "bad tolerances: $code $(cat "$tmp/p.json")"
code="$(curl -s -o "$tmp/p.json" -w '%{http_code}' -X POST -H 'Content-Type: application/json' --data '{"name": "main", "study": "s1"}' "$url/v1/baselines")"
[ "$code" = "409" ] || fail "duplicate baseline: $code"
echo "PASS: nightly/compare/baseline CLI and HTTP"
