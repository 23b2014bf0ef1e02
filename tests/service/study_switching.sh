#!/usr/bin/env bash
# A tiny switching study through `ccmpd study` (tests/specs/three_point_bending_small.json: scheme 1
# and switching.scheme "e_r" at two targets): the report's after_cracking figures and its trade_off
# section agree with each point's own stored history and result (read back from the store with
# sqlite3, recomputed here), the scheme 2 reference comes from the scheme 1 run, the CSV has the
# columns, and a result stored without the summary block reports the same from its history.
# Usage: study_switching.sh CCMPD_BINARY SOURCE_DIR
set -euo pipefail
ccmpd=$(realpath "$1")
cd "$2"
command -v sqlite3 >/dev/null || { echo "sqlite3 not found: skipped"; exit 77; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 - "$work/study.json" <<'PY'
import json, sys
base = json.load(open("tests/specs/three_point_bending_small.json"))
study = {"name": "switching_small", "base": base, "mode": "zip",
         "sweep": {"/switching/scheme": ["scheme1", "e_r", "e_r"],
                   "/switching/e_r_target": [None, 1.5e-2, 1e-2],
                   "/switching/centres": [None, 8, 8]}}
json.dump(study, open(sys.argv[1], "w"))
PY
"$ccmpd" study "$work/study.json" --data "$work/data" --workers 2 > "$work/report.json" 2> "$work/stderr"
grep -q "ccmpd: trade-off reference scheme 2 (point 0)" "$work/stderr"

# Each point's history and result as the store holds them (the history table, the result document).
for job in $(python3 -c 'import json,sys; print(" ".join(p["job"][1:] for p in json.load(open(sys.argv[1]))["points"]))' "$work/report.json"); do
  sqlite3 "$work/data/ccmpd.sqlite" "SELECT record FROM history WHERE job_id = $job ORDER BY step" > "$work/history.$job"
  sqlite3 "$work/data/ccmpd.sqlite" "SELECT result FROM results WHERE job_id = $job" > "$work/result.$job"
  sqlite3 "$work/data/ccmpd.sqlite" "SELECT wall_s FROM results WHERE job_id = $job" > "$work/wall.$job"
done

check() {  # check REPORT EXPECTED_SOURCE
python3 - "$work" "$1" "$2" <<'PY'
import json, math, sys
work, rep_path, source = sys.argv[1], sys.argv[2], sys.argv[3]
rep = json.load(open(rep_path))
pts = rep["points"]
assert len(pts) == 3 and all(p["status"] == "succeeded" for p in pts), pts
close = lambda a, b: a is not None and b is not None and math.isclose(a, b, rel_tol=1e-12, abs_tol=0)

def own(point):
    job = point["job"][1:]
    hist = [json.loads(l) for l in open(f"{work}/history.{job}") if l.strip()]
    res = json.loads(open(f"{work}/result.{job}").read())
    wall = float(open(f"{work}/wall.{job}").read())
    return hist, res, wall

def after(hist, first, typing):
    v = [h["e_r"][typing] for h in hist if h["step"] >= first and isinstance(h["e_r"].get(typing), (int, float))]
    return sum(v) / len(v), max(v), len(v)

by_point = {}
for p in pts:
    hist, res, wall = own(p)
    scheme = p["values"]["/switching/scheme"]
    typing = {"scheme1": "scheme1", "e_r": "adaptive"}[scheme]
    # The first broken bond: the first record with broken bonds, and the engine's growth_start_step.
    first = next(h["step"] for h in hist if h["broken_bonds"] > 0)
    assert res["growth_start_step"] == first, (res["growth_start_step"], first)
    assert first < hist[-1]["step"], "the run has steps after cracking"
    mean, mx, n = after(hist, first, typing)
    a = p["after_cracking"]
    assert a["source"] == source, a
    assert a["scheme"] == scheme and a["typing"] == typing, a
    assert a["from_step"] == first and a["steps"] == n, (a, first, n)
    assert close(a["e_r_mean"], mean) and close(a["e_r_max"], mx), (a, mean, mx)
    assert a["pd_nodes"] == hist[-1]["pd_nodes"], (a, hist[-1])
    if scheme == "e_r":
        assert a["e_r_target"] == p["values"]["/switching/e_r_target"], a
        assert a["adaptive_solves"] == sum(h["adaptive_solves"] for h in hist), a
        seeded = [h for h in hist if h["step"] >= res["seed_step"]]
        assert a["coupled_steps"] == len(seeded), (a, len(seeded))
        assert a["target_met_steps"] == sum(1 for h in seeded if h["target_met"]), a
    by_point[p["point"]] = (p, hist, wall, mean, mx, first)

t = rep["trade_off"]
assert [q["point"] for q in t["points"]] == [0, 1, 2], t
for q in t["points"]:
    p, hist, wall, mean, mx, first = by_point[q["point"]]
    assert q["job"] == p["job"] and close(q["e_r_mean"], mean) and close(q["e_r_max"], mx), (q, mean, mx)
    assert q["pd_nodes"] == hist[-1]["pd_nodes"] and close(q["wall_s"], wall), (q, wall)
refs = {r["typing"]: r for r in t["references"]}
assert sorted(refs) == ["scheme1", "scheme2"], t["references"]
p0, hist0, wall0, mean0, mx0, first0 = by_point[0]
assert refs["scheme1"]["point"] == 0 and close(refs["scheme1"]["e_r_mean"], mean0), refs
s2_mean, s2_max, _ = after(hist0, first0, "scheme2")
assert refs["scheme2"]["job"] == p0["job"], refs
assert close(refs["scheme2"]["e_r_mean"], s2_mean) and close(refs["scheme2"]["e_r_max"], s2_max), (refs, s2_mean, s2_max)
assert refs["scheme2"]["pd_nodes"] == hist0[-1]["pd_nodes_scheme2"] and close(refs["scheme2"]["wall_s"], wall0), refs
# Scheme 2 (2 delta) holds more PD nodes than scheme 1 at the end; the "e_r" runs grow past scheme 1.
assert refs["scheme2"]["pd_nodes"] > refs["scheme1"]["pd_nodes"], refs
assert all(q["pd_nodes"] >= refs["scheme1"]["pd_nodes"] for q in t["points"][1:]), t["points"]
print("trade-off:", [(q["label"], q["e_r_mean"], q["e_r_max"], q["pd_nodes"], round(q["wall_s"], 2)) for q in t["points"]],
      [(r["label"], r["e_r_mean"], r["pd_nodes"]) for r in t["references"]])
PY
}
check "$work/report.json" summary

# Again as CSV: nothing rerun, the crack columns after the common ones, the reference lines.
"$ccmpd" study "$work/study.json" --data "$work/data" --format csv -q > "$work/report.csv"
head -1 "$work/report.csv" | grep -q '^point,job,status,/switching/centres,/switching/e_r_target,/switching/scheme,horizon,m,dx,nodes,e_r_x,e_r_y,.*,max_rss_kb,switching_scheme,e_r_target,d2_threshold,growth_start_step,steps_after_cracking,e_r_after_cracking_mean,e_r_after_cracking_max,pd_nodes_final,adaptive_solves,target_met_steps,coupled_steps,e_r_scheme2_mean,e_r_scheme2_max,pd_nodes_scheme2$'
[ "$(grep -c ',succeeded,' "$work/report.csv")" -eq 3 ]
grep -q '^# trade-off reference scheme 1: point 0 ' "$work/report.csv"
grep -q '^# trade-off reference scheme 2: point 0 ' "$work/report.csv"
python3 - "$work/report.csv" "$work/report.json" <<'PY'
import csv, json, math, sys
rows = [r for r in csv.DictReader(l for l in open(sys.argv[1]) if not l.startswith("#"))]
rep = json.load(open(sys.argv[2]))
for row, p in zip(rows, rep["points"]):
    a = p["after_cracking"]
    assert math.isclose(float(row["e_r_after_cracking_mean"]), a["e_r_mean"], rel_tol=1e-9), (row, a)
    assert int(row["pd_nodes_final"]) == a["pd_nodes"] and row["switching_scheme"] == a["scheme"], (row, a)
PY
runs=$(sqlite3 "$work/data/ccmpd.sqlite" "SELECT count(*) FROM attempts")
[ "$runs" -eq 3 ] || { echo "FAIL: $runs attempts, expected 3 (the second run must reuse the results)"; exit 1; }

# Results stored before the summary had e_r_after_cracking: the report computes the same from the history.
sqlite3 "$work/data/ccmpd.sqlite" "UPDATE results SET summary = json_remove(summary, '$.e_r_after_cracking')"
[ "$(sqlite3 "$work/data/ccmpd.sqlite" "SELECT count(*) FROM results WHERE json_extract(summary, '$.e_r_after_cracking') IS NOT NULL")" -eq 0 ]
"$ccmpd" study "$work/study.json" --data "$work/data" -q > "$work/report_old.json"
check "$work/report_old.json" history
echo "PASS"
