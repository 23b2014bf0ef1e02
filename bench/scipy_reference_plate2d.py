#!/usr/bin/python3
"""The issue's reference for plate2d: a straightforward scipy.sparse assembly of the coupled
bond-based PD + FEM stiffness K of a plate2d spec (COO triplets -> CSR) and one product F = K u.

The same operator as solver/scenes/plate2d.cpp / solver/models/bond_based_2d.cpp (docs/plate2d.md):
  - nodes at (i dx, j dx), i < floor(L/dx + 1e-9) + 1; PD where inside pd_region (tol 1e-9 dx);
  - every grid cell a Q4 plane-stress element (2x2 Gauss, solver/laws/q4_element.hpp) scattered
    only into the rows of its FEM corners (the coupling rule, solver/laws/coupling.hpp);
  - PD rows: F_i = sum_j k_ij (u_i - u_j), k_ij = h dx^2 lambda(|xi|) A_j^(i) xi (x) xi with
    lambda = gamma c / |xi|^alpha, c = 3 (6 - alpha) E_pd / (pi delta^(6 - alpha)) (A.31), and
    A_j^(i) the exact area of (cell of j) cut by the disk of radius delta round i (family: every
    node whose cell meets the disk), family nodes outside the grid dropped;
  - gamma "auto": (B.39), taken from the table of docs/plate2d.md (it depends on m only).
Run with /usr/bin/python3 (numpy, scipy, h5py). Usage:
    /usr/bin/python3 bench/scipy_reference_plate2d.py SPEC.json [--check DIR/result.h5] [--rtol R]
Prints one JSON document (phase times in seconds, peak RSS); with --check compares F with the
reactions ccmpd stored in result.h5 (exit 1 when they differ by more than rtol * max |F|).
"""
import json
import math
import re
import resource
import sys
import time

import numpy as np
import scipy.sparse as sp

# docs/plate2d.md: gamma "auto" (B.39) for alpha = 3, by m.
GAMMA_AUTO = {3: 0.9784710341401354, 4: 0.9888959971980358, 5: 0.9931539173077247,
              6: 0.9953451239161490, 7: 0.9967032017357971, 8: 0.9974762599715047}


def disk_rect_area(R, x0, x1, y0, y1):
    """Area of the disk x^2 + y^2 <= R^2 cut by [x0, x1] x [y0, y1]: the chord integrated exactly,
    as solver/mesh/partial_area.cpp (break points where h(x) = sqrt(R^2 - x^2) meets |y0|, |y1|)."""
    a, b = max(x0, -R), min(x1, R)
    if not b > a or not y1 > y0 or y0 >= R or y1 <= -R:
        return 0.0

    def prim(x):  # integral of h
        t = min(max(x / R, -1.0), 1.0)
        return 0.5 * (x * R * math.sqrt(max(0.0, 1.0 - t * t)) + R * R * math.asin(t))

    cuts = [a, b]
    for y in (y0, y1):
        if abs(y) < R:
            xb = math.sqrt(R * R - y * y)
            cuts += [c for c in (-xb, xb) if a < c < b]
    cuts.sort()
    area = 0.0
    for lo, hi in zip(cuts, cuts[1:]):
        if not hi > lo:
            continue
        xm = 0.5 * (lo + hi)
        hm = math.sqrt(max(0.0, R * R - xm * xm))
        top_h = y1 >= R or hm < y1
        bot_h = y0 <= -R or -hm > y0
        top, bot = (hm if top_h else y1), (-hm if bot_h else y0)
        if top <= bot:
            continue
        H = prim(hi) - prim(lo)
        area += (H if top_h else y1 * (hi - lo)) - (-H if bot_h else y0 * (hi - lo))
    return area


def q4_stiffness(E, nu, h):
    """8 x 8 plane-stress Q4 stiffness of a square cell, dofs (u0, v0, ..., u3, v3)."""
    s, t = [-1, 1, 1, -1], [-1, -1, 1, 1]
    f = E / (1 - nu * nu)
    D = np.array([[f, f * nu, 0], [f * nu, f, 0], [0, 0, f * (1 - nu) / 2]])
    g = 1 / math.sqrt(3)
    K = np.zeros((8, 8))
    for xi in (-g, g):
        for eta in (-g, g):
            B = np.zeros((3, 8))
            for a in range(4):
                dNx = 0.25 * s[a] * (1 + eta * t[a])
                dNy = 0.25 * t[a] * (1 + xi * s[a])
                B[0, 2 * a] = dNx
                B[1, 2 * a + 1] = dNy
                B[2, 2 * a] = dNy
                B[2, 2 * a + 1] = dNx
            K += h * B.T @ D @ B
    return K


def numpy_expression(expr, params):
    """A muparser expression of the project's specs as numpy: '^' -> '**', 'c ? a : b' -> where."""
    e = expr.replace("^", "**")
    depth, q = 0, -1
    for k, ch in enumerate(e):
        depth += ch == "("
        depth -= ch == ")"
        if ch == "?" and depth == 0:
            q = k
            break
    names = {"np": np, **{k: float(v) for k, v in params.items()}}
    if q < 0:
        code = compile(e.strip(), "<u>", "eval")
        return lambda x, y: np.broadcast_to(eval(code, names, {"x": x, "y": y}), x.shape).astype(float)
    colon = e.index(":", q)
    cond, yes, no = (compile(p.strip(), "<u>", "eval") for p in (e[:q], e[q + 1:colon], e[colon + 1:]))

    def f(x, y):
        env = {"x": x, "y": y}
        return np.where(eval(cond, names, env), eval(yes, names, env), eval(no, names, env)).astype(float)
    return f


def main(argv):
    spec_path, check, rtol = None, None, 1e-12
    k = 1
    while k < len(argv):
        if argv[k] == "--check":
            check, k = argv[k + 1], k + 2
        elif argv[k] == "--rtol":
            rtol, k = float(argv[k + 1]), k + 2
        else:
            spec_path, k = argv[k], k + 1
    spec = json.load(open(spec_path))
    assert spec["scene"] == "plate2d" and spec.get("pd_model", {}).get("type", "bond_based") == "bond_based"
    times = {}
    t_all = time.perf_counter()

    # Grid, node kinds, displacement.
    t = time.perf_counter()
    dx = float(spec["grid"]["dx"])
    Lx, Ly = (float(v) for v in spec["grid"]["size"])
    nx, ny = int(math.floor(Lx / dx + 1e-9)) + 1, int(math.floor(Ly / dx + 1e-9)) + 1
    n = nx * ny
    delta = float(spec["horizon"]) if "horizon" in spec else float(spec["m"]) * dx
    m = delta / dx
    mat = spec["material"]
    E, nu, h = float(mat["E"]), float(mat["nu"]), float(mat.get("thickness", 1.0))
    E_pd = float(mat.get("E_pd", E))
    alpha = float(spec["pd_model"].get("alpha", 3))
    gamma = spec["pd_model"].get("gamma", "auto")
    gamma = GAMMA_AUTO[round(m)] if gamma == "auto" else float(gamma)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny))  # node p = j nx + i
    ii, jj = ii.ravel(), jj.ravel()
    x, y = ii * dx, jj * dx
    tol = 1e-9 * dx
    lo, hi = spec["pd_region"]["min"], spec["pd_region"]["max"]
    pd = (x >= lo[0] - tol) & (x <= hi[0] + tol) & (y >= lo[1] - tol) & (y <= hi[1] + tol)
    du = spec["displacement"]
    params = du.get("params", {})
    u = np.empty(2 * n)
    u[0::2] = numpy_expression(du["u"][0], params)(x, y)
    u[1::2] = numpy_expression(du["u"][1], params)(x, y)
    times["grid_and_field_s"] = time.perf_counter() - t

    # Family stencil: every offset whose cell meets the disk, with its exact partial area.
    t = time.perf_counter()
    reach = int(math.ceil(delta / dx + 0.5)) + 1
    c = 3 * (6 - alpha) * E_pd / (math.pi * delta ** (6 - alpha)) * gamma
    bonds = []
    for dj in range(-reach, reach + 1):
        for di in range(-reach, reach + 1):
            if di == 0 and dj == 0:
                continue
            ox, oy = di * dx, dj * dx
            A = disk_rect_area(delta, ox - dx / 2, ox + dx / 2, oy - dx / 2, oy + dx / 2)
            if A > 0:
                w = h * dx * dx * c / math.hypot(ox, oy) ** alpha * A
                bonds.append((di, dj, w * ox * ox, w * ox * oy, w * oy * oy))
    Ke = q4_stiffness(E, nu, h)
    times["stencil_s"] = time.perf_counter() - t

    # COO triplets, filled in place (one preallocated array each; rows and columns int32).
    t = time.perf_counter()
    pd_nodes = np.flatnonzero(pd)
    pi, pj = ii[pd_nodes], jj[pd_nodes]
    cell_i, cell_j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
    cell_i, cell_j = cell_i.ravel(), cell_j.ravel()
    corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
    corner_node = [(cell_j + cj) * nx + cell_i + ci for ci, cj in corners]
    fem_corner = [~pd[p] for p in corner_node]
    nnz = sum(int(f.sum()) for f in fem_corner) * 16 + len(pd_nodes) * 4 * (len(bonds) + 1)
    rows = np.empty(nnz, dtype=np.int32)
    cols = np.empty(nnz, dtype=np.int32)
    vals = np.empty(nnz)
    at = 0

    def put(r, cc, v):
        nonlocal at
        k = len(r)
        rows[at:at + k], cols[at:at + k], vals[at:at + k] = r, cc, v
        at += k

    for a in range(4):  # element terms enter only the rows of their FEM corners
        pa = corner_node[a][fem_corner[a]]
        for b in range(4):
            pb = corner_node[b][fem_corner[a]]
            for r in range(2):
                for s in range(2):
                    put(2 * pa + r, 2 * pb + s, Ke[2 * a + r, 2 * b + s])
    diag = np.zeros((len(pd_nodes), 4))
    for di, dj, kxx, kxy, kyy in bonds:  # bond terms enter only the rows of PD nodes
        qi, qj = pi + di, pj + dj
        ok = (qi >= 0) & (qj >= 0) & (qi < nx) & (qj < ny)
        p, q = pd_nodes[ok], qj[ok] * nx + qi[ok]
        for r, s, kv in ((0, 0, kxx), (0, 1, kxy), (1, 0, kxy), (1, 1, kyy)):
            put(2 * p + r, 2 * q + s, -kv)
        diag[ok] += (kxx, kxy, kxy, kyy)
    for col, (r, s) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        put(2 * pd_nodes + r, 2 * pd_nodes + s, diag[:, col])
    times["coo_s"] = time.perf_counter() - t
    t = time.perf_counter()
    K = sp.coo_matrix((vals[:at], (rows[:at], cols[:at])), shape=(2 * n, 2 * n)).tocsr()
    del rows, cols, vals
    times["tocsr_s"] = time.perf_counter() - t
    t = time.perf_counter()
    F = K @ u
    times["spmv_s"] = time.perf_counter() - t
    times["total_s"] = time.perf_counter() - t_all
    out = {"spec": spec_path, "nodes": n, "pd_nodes": int(pd.sum()), "family": len(bonds), "nnz": int(K.nnz),
           "gamma": gamma, "sum_F": [float(F[0::2].sum()), float(F[1::2].sum())],
           "e_r": [float(abs(F[k::2].sum()) / np.abs(F[k::2]).sum()) for k in range(2)],
           "times": times, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    status = 0
    if check:
        import h5py
        with h5py.File(check, "r") as f:
            Fc = np.asarray(f["nodes/reactions"]).ravel()
            kind = np.asarray(f["nodes/kind"])
            xy = np.asarray(f["nodes/coordinates"])
        scale = float(np.abs(F).max())
        diff = float(np.abs(F - Fc).max()) if Fc.shape == F.shape else float("inf")
        out["check"] = {"file": check, "max_abs_diff": diff, "max_abs_F": scale, "relative": diff / scale,
                        "rtol": rtol, "kind_equal": bool(np.array_equal(kind, pd.astype(kind.dtype))),
                        "coordinates_equal": bool(np.array_equal(xy[:, 0], x) and np.array_equal(xy[:, 1], y))}
        ok = diff <= rtol * scale and out["check"]["kind_equal"] and out["check"]["coordinates_equal"]
        out["check"]["ok"] = bool(ok)
        status = 0 if ok else 1
    print(json.dumps(out, indent=2))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv))
