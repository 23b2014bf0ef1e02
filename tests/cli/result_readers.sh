#!/usr/bin/env bash
# The result file as other tools read it (issue 15): `ccmpd run --out` on a 2D crack run (steps 2,
# 5, 8 kept), a 3D crack run and a plate2d case (no cells), then
#   - h5dump (hdf5-tools) reads every result.h5 whole, and
#   - meshio's XDMF reader (python3-meshio, /usr/bin/python3) opens every result.xdmf, reads each
#     time step it lists and finds the same damage / node type / displacement values h5py reads
#     from /steps/<step>/, and the node count and cell count of /nodes and /mesh/cells.
#   tests/cli/result_readers.sh CCMPD_BINARY SOURCE_DIR
# Exits 77 (skipped) when h5dump or meshio are missing (scripts/setup.sh installs both).
set -euo pipefail
bin="$(realpath "$1")"
src="$(realpath "$2")"
py=/usr/bin/python3
command -v h5dump >/dev/null || { echo "result_readers: h5dump not found: skipped (hdf5-tools)"; exit 77; }
"$py" -c 'import meshio, h5py' 2>/dev/null || { echo "result_readers: meshio/h5py not found: skipped (python3-meshio)"; exit 77; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

"$bin" run "$src/tests/web/specs/crack_small.json" --out "$tmp/tpb" >/dev/null
"$bin" run "$src/tests/specs/brokenshire_tiny.json" --out "$tmp/b3" >/dev/null
"$bin" run "$src/jobs/plate2d/case_I.json" --out "$tmp/plate" >/dev/null

for d in tpb b3 plate; do
  h5dump "$tmp/$d/result.h5" > "$tmp/$d.dump" || { echo "result_readers: h5dump cannot read $d/result.h5"; exit 1; }
  grep -q 'ATTRIBUTE "format"' "$tmp/$d.dump" || { echo "result_readers: h5dump shows no format attribute in $d"; exit 1; }
done
grep -q 'GROUP "000005"' "$tmp/tpb.dump" || { echo "result_readers: step 5 missing in h5dump of the 2D run"; exit 1; }

"$py" - "$tmp" <<'EOF'
import sys, h5py, meshio, numpy as np
tmp = sys.argv[1]

def check_series(d, want_steps, dim, per_cell):
    with h5py.File(f"{tmp}/{d}/result.h5", "r") as f:
        assert f.attrs["format"] == b"ccmpd-result/2" or f.attrs["format"] == "ccmpd-result/2", f.attrs["format"]
        steps = sorted(int(k) for k in f["steps"])
        assert want_steps is None or steps == want_steps, (d, steps)
        n = f["nodes/coordinates"].shape[0]
        cells = f["mesh/cells"][...]
        fields = {s: {k: f[f"steps/{s:06d}/{k}"][...] for k in f[f"steps/{s:06d}"]} for s in steps}
    r = meshio.xdmf.TimeSeriesReader(f"{tmp}/{d}/result.xdmf")
    points, cell_blocks = r.read_points_cells()
    assert points.shape[0] == n, (d, points.shape, n)
    assert len(cell_blocks) == 1 and cell_blocks[0].data.shape == (cells.shape[0], per_cell), (d, cell_blocks)
    assert np.array_equal(cell_blocks[0].data, cells), d
    assert r.num_steps == len(steps), (d, r.num_steps, steps)
    for k, s in enumerate(steps):
        t, point_data, _ = r.read_data(k)
        assert int(round(float(t))) == s, (d, t, s)
        for name in ("damage", "node_type", "D2"):
            assert np.array_equal(np.ravel(point_data[name]), fields[s][name]), (d, s, name)
        assert np.array_equal(point_data["displacement"], fields[s]["displacement"]), (d, s)
        if "node_type_scheme2" in fields[s]:
            assert np.array_equal(np.ravel(point_data["node_type_scheme2"]), fields[s]["node_type_scheme2"]), (d, s)
    print(f"result_readers: {d}: meshio read {len(steps)} steps of {n} nodes, {cells.shape[0]} cells; h5py agrees")
    return fields

tpb = check_series("tpb", [2, 5, 8], 2, 4)
assert "node_type_scheme2" in tpb[8], "the 2D run has scheme 2: its typing is stored"
assert max(float(tpb[8]["damage"].max()), 0.0) > 0.0, "bonds break in the last step of crack_small"
check_series("b3", None, 3, 8)

# plate2d: no cells, one point set with the node fields.
with h5py.File(f"{tmp}/plate/result.h5", "r") as f:
    n = f["nodes/coordinates"].shape[0]
    kind = f["nodes/kind"][...]
    reactions = f["nodes/reactions"][...]
m = meshio.read(f"{tmp}/plate/result.xdmf")
assert m.points.shape[0] == n, (m.points.shape, n)
assert np.array_equal(np.ravel(m.point_data["kind"]), kind)
assert np.array_equal(m.point_data["reactions"][:, :2], reactions)
print(f"result_readers: plate: meshio read {n} nodes, kind and reactions agree with h5py")
EOF
echo "result_readers: ok"
