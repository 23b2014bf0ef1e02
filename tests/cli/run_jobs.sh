#!/usr/bin/env bash
# Every spec under jobs/ (files with a top-level "scene") validates and runs: exit 0, one JSON
# document on stdout with the contract's keys, finite e_r.
set -u
ccmpd="$1"; root="$2"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
pass=0; fail=0
while IFS= read -r spec; do
  case "$spec" in */jobs/stability/refused/*) continue ;; esac  # must fail: tests/stability/ checks them
  python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); sys.exit(0 if isinstance(d,dict) and "scene" in d and not d.get("heavy") else 1)' "$spec" || continue
  if ! timeout 300 "$ccmpd" run -q "$spec" --out "$tmp/out" >"$tmp/result.json" 2>"$tmp/stderr"; then
    echo "FAIL $spec"; cat "$tmp/stderr"; fail=$((fail+1)); continue
  fi
  if ! python3 - "$tmp/result.json" "$tmp/out" <<'PY'
import json, math, os, sys
r = json.load(open(sys.argv[1]))
for k in ("nodes", "pd_nodes", "sum_F", "sum_abs_F", "e_r", "interfaces", "timings", "spec", "spec_sha256", "code_version"):
    assert k in r, k
assert "assemble_s" in r["timings"] and "total_s" in r["timings"]
assert all(math.isfinite(e) for e in r["e_r"])
assert json.load(open(os.path.join(sys.argv[2], "result.json")))["spec_sha256"] == r["spec_sha256"]
PY
  then echo "FAIL $spec: result keys"; fail=$((fail+1)); continue; fi
  # The result file of every scene (docs/result_file.md), read with h5py where /usr/bin/python3 has it.
  if [ ! -s "$tmp/out/result.h5" ] || [ ! -s "$tmp/out/result.xdmf" ] || [ -e "$tmp/out/reactions.csv" ]; then
    echo "FAIL $spec: --out must write result.h5 and result.xdmf (and no CSV without --csv)"; fail=$((fail+1)); continue
  fi
  if /usr/bin/python3 -c 'import h5py' 2>/dev/null && ! /usr/bin/python3 - "$tmp/result.json" "$tmp/out/result.h5" <<'PY'
import json, sys, h5py
r = json.load(open(sys.argv[1]))
with h5py.File(sys.argv[2], "r") as f:
    assert f.attrs["format"].decode() == "ccmpd-result/2", f.attrs["format"]
    assert f.attrs["spec_sha256"].decode() == r["spec_sha256"]
    assert f["nodes/kind"].shape == (r["nodes"],), (f["nodes/kind"].shape, r["nodes"])
    assert int(f["nodes/kind"][()].sum()) == r["pd_nodes"] or "steps" in f  # crack runs: PD nodes at the last step
    assert json.loads(f["result"][()].decode().rstrip("\0"))["spec_sha256"] == r["spec_sha256"]
    for name, g in f.get("steps", {}).items():
        assert {"displacement", "damage", "node_type", "D2"} <= set(g.keys()), (name, list(g.keys()))
PY
  then echo "FAIL $spec: result.h5 contents"; fail=$((fail+1)); continue; fi
  pass=$((pass+1))
done < <(find "$root/jobs" -name '*.json' | sort)
echo "jobs: $pass passed, $fail failed"
[ "$fail" -eq 0 ] && [ "$pass" -gt 0 ]
