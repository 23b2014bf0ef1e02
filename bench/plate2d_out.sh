#!/usr/bin/env bash
# Benchmark (not a test) of issue 15's speed target: the WHOLE user command
#   ccmpd run SPEC --out DIR        (result.json, spec.resolved.json, result.h5, result.xdmf)
# on table 9's largest case, against the scipy reference (bench/scipy_reference_plate2d.py: COO ->
# CSR assembly of the same K and one K u), in one invocation, with the machine's load noted.
# Usage: bench/plate2d_out.sh [CCMPD] [SPEC] [REPEAT]   (defaults: build/cli/ccmpd, the m = 8,
# delta = 0.1875 case, 5). Prints a JSON document; docs/benchmarks.md records the figures.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
ccmpd=${1:-$root/build/cli/ccmpd}
spec=${2:-$root/jobs/plate2d/case_II_m8_delta_0p1875.json}
repeat=${3:-5}
py=/usr/bin/python3
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

# "Elapsed (wall clock) time (h:mm:ss or m:ss): 0:00.61" -> seconds; max RSS in kB.
wall_of() { sed -n 's/.*Elapsed (wall clock) time.*: //p' "$1" | awk -F: '{s=0; for (i=1;i<=NF;i++) s=s*60+$i; print s}'; }
rss_of() { sed -n 's/.*Maximum resident set size (kbytes): //p' "$1"; }

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
walls=(); rss=()
for ((k = 0; k < repeat; k++)); do
  rm -rf "$tmp/out"
  /usr/bin/time -v "$ccmpd" run -q "$spec" --out "$tmp/out" >"$tmp/stdout" 2>"$tmp/time.$k"
  walls+=("$(wall_of "$tmp/time.$k")"); rss+=("$(rss_of "$tmp/time.$k")")
done
h5_bytes=$(stat -c %s "$tmp/out/result.h5")
dir_bytes=$(du -sb "$tmp/out" | cut -f1)
# The same command without --out, for the cost of the files.
/usr/bin/time -v "$ccmpd" run -q "$spec" >/dev/null 2>"$tmp/time.noout"
# With --csv too (the old default's reactions.csv / out_of_balance.csv, now to_chars).
rm -rf "$tmp/csv"
/usr/bin/time -v "$ccmpd" run -q "$spec" --out "$tmp/csv" --csv >/dev/null 2>"$tmp/time.csv"
csv_bytes=$(stat -c %s "$tmp/csv/reactions.csv")

ref_json=null; ref_wall=null; ref_rss=null
if "$py" -c 'import numpy, scipy, h5py' 2>/dev/null; then
  /usr/bin/time -v "$py" "$root/bench/scipy_reference_plate2d.py" "$spec" --check "$tmp/out/result.h5" >"$tmp/ref.json" 2>"$tmp/time.ref" || true
  ref_json=$(cat "$tmp/ref.json"); ref_wall=$(wall_of "$tmp/time.ref"); ref_rss=$(rss_of "$tmp/time.ref")
fi
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

"$py" - "$ref_json" "$ref_wall" "$ref_rss" "$h5_bytes" "$dir_bytes" "$csv_bytes" "$(wall_of "$tmp/time.noout")" \
  "$(rss_of "$tmp/time.noout")" "$(wall_of "$tmp/time.csv")" "$load_before" "$load_after" "$spec" "${walls[*]}" "${rss[*]}" "$(cat "$tmp/stdout")" <<'PY'
import json, statistics, sys, platform, datetime
(ref, ref_wall, ref_rss, h5, dirb, csvb, noout, noout_rss, csv_wall, lb, la, spec, walls, rss, result) = sys.argv[1:16]
walls = [float(w) for w in walls.split()]
rss = [int(r) for r in rss.split()]
ref = json.loads(ref) if ref != "null" else None
res = json.loads(result)
out = {
    "spec": spec, "date_utc": datetime.datetime.utcnow().isoformat(timespec="seconds"), "host": platform.node(),
    "load_before": lb, "load_after": la, "nodes": res["nodes"],
    "ccmpd_run_out": {"wall_s": walls, "best_s": min(walls), "median_s": statistics.median(walls),
                      "peak_rss_mb": max(rss) / 1024.0, "timings": res["timings"]},
    "ccmpd_run_no_out_wall_s": float(noout), "ccmpd_run_no_out_peak_rss_mb": int(noout_rss) / 1024.0,
    "ccmpd_run_out_csv_wall_s": float(csv_wall), "reactions_csv_bytes": int(csvb),
    "result_h5_bytes": int(h5), "out_dir_bytes": int(dirb),
}
if ref:
    t = ref["times"]["total_s"]
    out["scipy_reference"] = {"assembly_plus_Ku_s": t, "process_wall_s": float(ref_wall), "peak_rss_mb": int(ref_rss) / 1024.0,
                              "times": ref["times"], "nnz": ref["nnz"], "check": ref.get("check")}
    out["ratio_reference_over_ccmpd_median"] = t / statistics.median(walls)
    out["ratio_reference_over_ccmpd_best"] = t / min(walls)
print(json.dumps(out, indent=2))
PY
