#!/usr/bin/env bash
# Dashboard test in a real headless browser (issue 6): Debian's chromium driven by playwright-core.
#   tests/web/run.sh CCMPD_BINARY SOURCE_DIR [SCREENSHOT_DIR]
# Starts `ccmpd serve` on 127.0.0.1 with an ephemeral port and a temporary data dir, runs the
# table 3 study (1D, fast), a plate2d job, a small crack run and a small switching study (the
# trade-off view) to completion through the API, then drives the dashboard
# (tests/web/dashboard.test.mjs). Screenshots go to SCREENSHOT_DIR
# (default: a temporary dir); CCMPD_UPDATE_SCREENSHOT=1 also copies the study view to
# docs/dashboard.png. Exits 77 (skipped) when node, npm or chromium are missing.
set -euo pipefail
bin="$(realpath "$1")"
src="$(realpath "$2")"
here="$src/tests/web"
chromium_bin="${CHROMIUM:-/usr/bin/chromium}"
for tool in node npm curl; do
  command -v "$tool" >/dev/null || { echo "web: $tool not found: skipped (scripts/setup.sh installs it)"; exit 77; }
done
[ -x "$chromium_bin" ] || { echo "web: $chromium_bin not found: skipped (scripts/setup.sh installs chromium)"; exit 77; }

# playwright-core only (no browser download), pinned by package-lock.json.
export PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1
if [ ! -d "$here/node_modules/playwright-core" ] || [ "$here/package-lock.json" -nt "$here/node_modules/.package-lock.json" ]; then
  (cd "$here" && npm ci --no-audit --no-fund --loglevel=error)
fi

tmp="$(mktemp -d)"
shots="${3:-$tmp/screenshots}"
mkdir -p "$shots"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

"$bin" serve --port 0 --port-file "$tmp/port" --data "$tmp/data" --workers 2 --bind 127.0.0.1 >"$tmp/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do [ -s "$tmp/port" ] && break; sleep 0.1; done
[ -s "$tmp/port" ] || { echo "web: the server did not start"; cat "$tmp/server.log"; exit 1; }
base="http://127.0.0.1:$(cat "$tmp/port")"
echo "web: server at $base (data $tmp/data)"

post() {  # post URL FILE -> prints the new id
  curl -sS --fail-with-body -X POST -H 'Content-Type: application/json' --data-binary "@$2" "$base$1" |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'
}
study=$(post /v1/studies "$src/jobs/studies/table3.json")
plate=$(post /v1/jobs "$src/jobs/plate2d/case_I.json")
crack=$(post /v1/jobs "$here/specs/crack_small.json")
broken=$(post /v1/jobs "$src/tests/specs/brokenshire_tiny.json")
# A small switching study (scheme 1 and "e_r" at two targets) for the trade-off view.
python3 - "$src/tests/specs/three_point_bending_small.json" "$tmp/switching.json" <<'PY'
import json, sys
base = json.load(open(sys.argv[1]))
json.dump({"name": "switching_small", "base": base, "mode": "zip",
           "sweep": {"/switching/scheme": ["scheme1", "e_r", "e_r"], "/switching/e_r_target": [None, 1.5e-2, 1e-2],
                     "/switching/centres": [None, 8, 8]}}, open(sys.argv[2], "w"))
PY
switching=$(post /v1/studies "$tmp/switching.json")
echo "web: study $study, plate2d job $plate, crack job $crack, brokenshire job $broken, switching study $switching"
wait_final() {  # wait_final PATH KEY: until the document's status is final or done is true
  for _ in $(seq 1 600); do
    if curl -sS "$base$1" | python3 -c '
import json, sys
d = json.load(sys.stdin)
sys.exit(0 if d.get("done") is True or d.get("status") in ("succeeded", "failed", "cancelled") else 1)'; then return 0; fi
    sleep 0.5
  done
  echo "web: $1 did not finish"; return 1
}
wait_final "/v1/studies/$study"
wait_final "/v1/jobs/$plate"
wait_final "/v1/jobs/$crack"
wait_final "/v1/jobs/$broken"
wait_final "/v1/studies/$switching"

# The same crack run straight from the engine (ccmpd run): its per-step history feeds the history-plot
# check while the service cannot run three_point_bending specs (see docs/dashboard.md).
"$bin" run "$here/specs/crack_small.json" >"$tmp/crack_result.json" 2>"$tmp/crack_run.log" || { cat "$tmp/crack_run.log"; exit 1; }

status=0
CRACK_RESULT="$tmp/crack_result.json" BASE_URL="$base" SOURCE_DIR="$src" STUDY="$study" PLATE_JOB="$plate" CRACK_JOB="$crack" BROKEN_JOB="$broken" SWITCHING_STUDY="$switching" SCREENSHOTS="$shots" \
  CHROMIUM="$chromium_bin" node "$here/dashboard.test.mjs" || status=$?
if [ "$status" -eq 0 ] && [ "${CCMPD_UPDATE_SCREENSHOT:-0}" = "1" ]; then
  cp "$shots/study.png" "$src/docs/dashboard.png"
  echo "web: wrote $src/docs/dashboard.png"
  # The field views (issue 15), where this build has plotly.js.
  for f in field-damage field-node-type field-D2 field-3d fields-2d fields-3d fields-nolib tradeoff; do
    if [ -f "$shots/$f.png" ]; then cp "$shots/$f.png" "$src/docs/dashboard-$f.png"; echo "web: wrote $src/docs/dashboard-$f.png"; fi
  done
fi
[ "$status" -eq 0 ] || { echo "--- server log"; tail -n 40 "$tmp/server.log"; }
exit "$status"
