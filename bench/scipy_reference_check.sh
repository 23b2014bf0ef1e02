#!/usr/bin/env bash
# ctest scipy_reference_plate2d: the scipy reference of the speed benchmark
# (bench/scipy_reference_plate2d.py) is the same operator as ccmpd's: its K u equals the reactions
# `ccmpd run --out` stores in result.h5, to 1e-12 of max |F|, on two small plate2d cases (m = 3 and
# m = 8). Skipped (77) where /usr/bin/python3 lacks numpy, scipy or h5py.
set -u
ccmpd="$1"; root="$2"
py=/usr/bin/python3
"$py" -c 'import numpy, scipy, h5py' 2>/dev/null || { echo "skipped: $py has no numpy/scipy/h5py"; exit 77; }
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
for spec in jobs/plate2d/case_II.json jobs/plate2d/case_II_m8_delta_0p75.json; do
  rm -rf "$tmp/out"
  if ! "$ccmpd" run -q "$root/$spec" --out "$tmp/out" >/dev/null; then echo "FAIL $spec: ccmpd run"; fail=1; continue; fi
  if ! "$py" "$root/bench/scipy_reference_plate2d.py" "$root/$spec" --check "$tmp/out/result.h5" --rtol 1e-12 >"$tmp/ref.json"; then
    echo "FAIL $spec: reference K u differs from result.h5"; cat "$tmp/ref.json"; fail=1; continue
  fi
  "$py" -c 'import json,sys; c=json.load(open(sys.argv[1]))["check"]; print(sys.argv[2], "relative difference", c["relative"])' "$tmp/ref.json" "$spec"
done
exit $fail
