#!/usr/bin/env bash
# Runs the curl recipes of README.md's "Service" section (the block between the
# service-recipes markers) against a fresh server on an ephemeral 127.0.0.1 port, so they cannot rot.
# Usage: readme_recipes.sh CCMPD_BINARY SOURCE_DIR
set -euo pipefail
ccmpd=$(realpath "$1")
src=$2
work=$(mktemp -d)
pid=""
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill "$pid"; wait "$pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
sed -n '/<!-- service-recipes:begin -->/,/<!-- service-recipes:end -->/p' "$src/README.md" | sed '/^```/d; /^<!--/d' > "$work/recipes.sh"
[ "$(grep -c curl "$work/recipes.sh")" -ge 4 ] || { echo "FAIL: no recipes found in README.md"; exit 1; }
"$ccmpd" serve --port 0 --port-file "$work/port" --data "$work/data" --workers 2 2> "$work/server.log" &
pid=$!
for _ in $(seq 100); do [ -s "$work/port" ] && break; sleep 0.1; done
[ -s "$work/port" ] || { echo "server did not start"; cat "$work/server.log"; exit 1; }
cd "$src"
CCMPD_URL="http://127.0.0.1:$(cat "$work/port")" timeout 120 bash -euo pipefail "$work/recipes.sh" > "$work/out" 2>&1 || {
  echo "FAIL: the recipes failed"; cat "$work/out"; exit 1; }
cat "$work/out"
grep -q '"e_r"' "$work/out"
grep -q '0.00057836' "$work/out"
grep -q '^point,job,status,/grid/dx,/m,' "$work/out"
[ "$(grep -c ',succeeded,' "$work/out")" -eq 5 ]
grep -q '^# convergence at m=3' "$work/out"
echo "PASS"
