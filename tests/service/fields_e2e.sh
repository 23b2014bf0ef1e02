#!/usr/bin/env bash
# A crack run through the service keeps its snapshot fields (issue 15): submits SPEC (default
# jobs/three_point_bending/coarse.json) to `ccmpd serve`, waits, reads the fields through the
# endpoints (the index, damage at the last step, decimated coordinates and damage that pair up,
# the binary form of rows*cols*8 bytes, the cells), then checks the stored file with h5py
# (format ccmpd-result/2, job_id and attempt attributes, /steps/*/damage) and that every HDF5
# reference of the XDMF sidecar in the data directory names the stored file and a dataset of the
# shape it declares. Prints the stored size (h5 + xdmf).
# Usage: fields_e2e.sh CCMPD_BINARY SOURCE_DIR [SPEC]
set -euo pipefail
ccmpd=$(realpath "$1")
src=$(realpath "$2")
spec=${3:-$src/jobs/three_point_bending/coarse.json}
py=/usr/bin/python3
"$py" -c 'import h5py' 2>/dev/null || { echo "SKIP: no h5py for $py"; exit 77; }
work=$(mktemp -d /tmp/ccmpd-fields-XXXXXX)
pid=""
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill "$pid"; wait "$pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; [ -f "$work/server.log" ] && tail -20 "$work/server.log" >&2; exit 1; }

"$ccmpd" serve --port 0 --port-file "$work/port" --data "$work/data" --workers 1 2>"$work/server.log" &
pid=$!
for _ in $(seq 100); do [ -s "$work/port" ] && break; sleep 0.1; done
[ -s "$work/port" ] || fail "the server did not start"
url="http://127.0.0.1:$(cat "$work/port")"

curl -sf -X POST -H 'Content-Type: application/json' --data-binary @"$spec" "$url/v1/jobs" >"$work/submitted.json" || fail "submit"
job=$("$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["id"])' "$work/submitted.json")
t0=$(date +%s)
while :; do
  curl -sf "$url/v1/jobs/$job" >"$work/job.json" || fail "GET job"
  status=$("$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["status"])' "$work/job.json")
  case "$status" in succeeded) break ;; failed|cancelled) fail "job $job $status: $(cat "$work/job.json")" ;; esac
  [ $(( $(date +%s) - t0 )) -lt 3000 ] || fail "job $job did not finish"
  sleep 1
done
echo "job $job succeeded in $(( $(date +%s) - t0 )) s"

# The endpoints.
curl -sf "$url/v1/jobs/$job/fields" >"$work/index.json" || fail "GET fields"
read -r step nodes <<<"$("$py" - "$work/index.json" <<'PY'
import json, sys
i = json.load(open(sys.argv[1]))
assert i["format"] == "ccmpd-result/2", i["format"]
assert i["dim"] == 2 and i["nodes"] > 0 and i["cells"] > 0, i
assert "coordinates" in i["node_fields"], i["node_fields"]
assert i["steps"], "no snapshot steps"
for s in i["steps"]:
    for f in ("displacement", "damage", "node_type", "D2"):
        assert f in s["fields"], (s["step"], s["fields"])
print(i["steps"][-1]["step"], i["nodes"])
PY
)" || fail "the field index"
echo "fields: $nodes nodes, last snapshot step $step"
curl -sf "$url/v1/jobs/$job/fields/damage?step=$step" >"$work/damage.json" || fail "GET damage"
curl -sf "$url/v1/jobs/$job/fields/coordinates?max_points=500" >"$work/xy.json" || fail "GET coordinates?max_points"
curl -sf "$url/v1/jobs/$job/fields/damage?step=$step&max_points=500" >"$work/damage500.json" || fail "GET damage?max_points"
curl -sf -D "$work/bin.headers" -o "$work/u.bin" "$url/v1/jobs/$job/fields/displacement?step=$step&format=binary" || fail "GET displacement binary"
curl -sf "$url/v1/jobs/$job/fields/cells" >"$work/cells.json" || fail "GET cells"
# A browser's Accept-Encoding: a large field comes back gzipped by the server (never the library's
# quality-11 brotli: seconds per MB), once, and decodes to the same JSON as the plain answer.
curl -sf "$url/v1/jobs/$job/fields/displacement?step=$step" >"$work/u.json" || fail "GET displacement"
curl -sf -H 'Accept-Encoding: gzip, deflate, br' -D "$work/gz.headers" -o "$work/u.json.gz" \
  "$url/v1/jobs/$job/fields/displacement?step=$step" || fail "GET displacement (gzip, deflate, br)"
grep -qi '^content-encoding: gzip' "$work/gz.headers" || fail "a large field with Accept-Encoding gzip, br is not gzipped: $(cat "$work/gz.headers")"
/usr/bin/python3 -c '
import gzip, json, sys
plain = json.load(open(sys.argv[1]))
packed = json.loads(gzip.decompress(open(sys.argv[2], "rb").read()))
assert len(open(sys.argv[1], "rb").read()) >= 64 * 1024, "the field is too small to test compression"
assert packed == plain, "gzipped field differs"
' "$work/u.json" "$work/u.json.gz" || fail "gzipped field"
code=$(curl -s -o /dev/null -w '%{http_code}' "$url/v1/jobs/$job/fields/cells?max_points=10")
[ "$code" = 422 ] || fail "cells?max_points should be 422, got $code"
code=$(curl -s -o /dev/null -w '%{http_code}' "$url/v1/jobs/$job/fields/damage?step=999999")
[ "$code" = 404 ] || fail "an unknown step should be 404, got $code"
"$py" - "$work" "$nodes" <<'PY' || fail "the field answers"
import json, os, sys
w, n = sys.argv[1], int(sys.argv[2])
d = json.load(open(w + "/damage.json"))
assert d["shape"] == [n, 1] and len(d["data"]) == n and "nodes" not in d, d["shape"]
assert all(0.0 <= x <= 1.0 for x in d["data"]), "damage outside [0, 1]"
assert max(d["data"]) > 0.0, "no damage at the last snapshot of a crack run"
xy = json.load(open(w + "/xy.json"))
N = min(500, n)
assert xy["shape"] == [N, 2] and len(xy["data"]) == 2 * N, xy["shape"]
assert xy["nodes"] == [k * n // N for k in range(N)], "not the documented stride"
d5 = json.load(open(w + "/damage500.json"))
assert d5["nodes"] == xy["nodes"] and d5["data"] == [d["data"][i] for i in xy["nodes"]], "decimated damage does not pair with coordinates"
headers = {l.split(":", 1)[0].lower(): l.split(":", 1)[1].strip() for l in open(w + "/bin.headers") if ":" in l}
rows, cols = map(int, headers["x-field-shape"].split(","))
assert (rows, cols) == (n, 3), (rows, cols)
assert headers["content-type"] == "application/octet-stream", headers
assert os.path.getsize(w + "/u.bin") == rows * cols * 8, os.path.getsize(w + "/u.bin")
c = json.load(open(w + "/cells.json"))
assert c["shape"][1] == 4 and all(0 <= i < n for i in c["data"]), c["shape"]
PY

# The summary: the e_r of (89)/(91) per typing next to the old per-component e_r.
"$py" - "$work/job.json" <<'PY' || fail "the job summary"
import json, math, sys
j = json.load(open(sys.argv[1]))
s = j["summary"]
assert "e_r" in s, s.keys()
e = s["e_r_schemes"]
for typing in ("scheme1", "scheme2"):
    assert math.isfinite(e[typing]["last"]) and e[typing]["max"] >= e[typing]["last"], e
print("e_r_schemes:", json.dumps(e))
PY

# The stored file and its sidecar, read with h5py.
h5=$(ls "$work/data/results/"*.h5)
xdmf="${h5%.h5}.xdmf"
[ -f "$xdmf" ] || fail "no XDMF sidecar beside $h5"
"$py" - "$h5" "$xdmf" "$job" <<'PY' || fail "the stored file"
import h5py, os, sys, xml.etree.ElementTree as ET
h5, xdmf, job = sys.argv[1], sys.argv[2], sys.argv[3]
f = h5py.File(h5, "r")
fmt = f.attrs["format"]
fmt = fmt.decode() if isinstance(fmt, bytes) else str(fmt)
assert fmt == "ccmpd-result/2", fmt
assert int(f.attrs["job_id"]) == int(job.lstrip("j")), f.attrs["job_id"]
assert int(f.attrs["attempt"]) == 1
steps = list(f["steps"])
assert steps and all("damage" in f["steps"][s] for s in steps), steps
n = f["nodes/coordinates"].shape[0]
assert all(f["steps"][s]["damage"].shape == (n,) for s in steps)
refs = 0
for item in ET.parse(xdmf).iter("DataItem"):
    if item.get("Format") != "HDF":
        continue
    name, _, path = item.text.strip().partition(":")
    assert name == os.path.basename(h5), (name, h5)
    assert path in f, path
    dims = tuple(int(x) for x in item.get("Dimensions").split())
    assert f[path].shape == dims or (len(dims) == 1 and f[path].shape == (dims[0], 1)), (path, f[path].shape, dims)
    refs += 1
assert refs >= len(steps) * 4, refs
print("stored: %d snapshot steps, %d XDMF references; h5 %d bytes, xdmf %d bytes, total %d bytes" %
      (len(steps), refs, os.path.getsize(h5), os.path.getsize(xdmf), os.path.getsize(h5) + os.path.getsize(xdmf)))
PY
echo "PASS"
