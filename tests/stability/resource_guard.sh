#!/usr/bin/env bash
# Resource guard (issue 9): for every scene, a spec whose grid would need more memory than this
# machine has is refused before anything is allocated: exit 3, the estimate on stderr naming
# /grid/dx, nothing on stdout, nothing written into --out. Runs under a 4 GB address-space limit,
# so a scene that allocated before the guard would fail here instead of meeting the OOM killer.
set -u
ccmpd="$1"; root="$2"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
ulimit -v 4000000
pass=0; fail=0
check() {  # name, base spec, dx
  local name="$1" base="$2" dx="$3"
  python3 - "$base" "$dx" "$tmp/$name.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
d["grid"]["dx"] = float(sys.argv[2])
d.pop("heavy", None)
json.dump(d, open(sys.argv[3], "w"))
PY
  timeout 60 "$ccmpd" run "$tmp/$name.json" --out "$tmp/out-$name" >"$tmp/stdout" 2>"$tmp/stderr"; rc=$?
  if [ "$rc" -ne 3 ]; then echo "FAIL $name: exit $rc, expected 3"; cat "$tmp/stderr" | tail -5; fail=$((fail+1)); return; fi
  if ! grep -q "/grid/dx: the run would need about" "$tmp/stderr"; then echo "FAIL $name: no estimate"; cat "$tmp/stderr"; fail=$((fail+1)); return; fi
  if [ -s "$tmp/stdout" ] || [ -e "$tmp/out-$name" ]; then echo "FAIL $name: wrote output"; fail=$((fail+1)); return; fi
  echo "ok $name: $(grep -o 'would need about [^:]*' "$tmp/stderr" | head -1)"
  pass=$((pass+1))
}
check bar1d "$root/jobs/stability/bar1d_delta_1e-4.json" 1e-12
check plate2d "$root/jobs/stability/plate2d_m1.json" 1e-6
check plate2d_state_based "$root/jobs/stability/plate2d_state_based_nu_0p4999.json" 1e-6
check three_point_bending "$root/jobs/stability/three_point_bending_pinned.json" 1e-6
if [ -f "$root/jobs/brokenshire/coarse.json" ] && "$ccmpd" validate "$root/jobs/brokenshire/coarse.json" >/dev/null 2>&1; then
  check brokenshire "$root/jobs/brokenshire/coarse.json" 1e-6
fi
echo "resource guard: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
