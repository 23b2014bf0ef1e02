#!/usr/bin/python3
"""The crack surface of a 3D crack run at a few snapshot steps (the paper's figure 22 view) and its
e_r history of both schemes (figure 23), drawn from the result file `result.h5` of `ccmpd run --out DIR` (docs/result_file.md).

    /usr/bin/python3 scripts/crack_surface.py DIR/result.h5 docs/brokenshire_crack.png \
        [--er docs/brokenshire_e_r.png] [--threshold 0.3] [--steps 10 20 30]

Nodes whose damage (1 - alive bond volume / initial bond volume) exceeds the threshold are drawn,
coloured by damage, inside the outline of the prism; one panel per snapshot. Needs the Debian
packages python3-h5py and python3-matplotlib.
"""
import argparse
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def box_edges(lo, hi):
    """The 12 edges of the axis-aligned box [lo, hi]."""
    xs, ys, zs = zip(lo, hi)
    corners = [(x, y, z) for x in xs for y in ys for z in zs]
    edges = []
    for i, a in enumerate(corners):
        for b in corners[i + 1:]:
            if sum(1 for u, v in zip(a, b) if u != v) == 1:
                edges.append((a, b))
    return edges


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("result_h5")
    ap.add_argument("out_png")
    ap.add_argument("--er", help="also draw the e_r history of both schemes into this PNG")
    ap.add_argument("--threshold", type=float, default=0.3, help="damage above which a node is drawn (default 0.3)")
    ap.add_argument("--steps", type=int, nargs="*", help="snapshot steps to draw (default: up to 4, evenly chosen)")
    a = ap.parse_args()

    with h5py.File(a.result_h5, "r") as f:
        xyz = f["/nodes/coordinates"][()]
        if xyz.shape[1] != 3:
            sys.exit(f"{a.result_h5}: a {xyz.shape[1]}D run; this script draws 3D crack surfaces")
        names = sorted(f["/steps"].keys())
        snaps = {int(n): (f[f"/steps/{n}/damage"][()], float(f[f"/steps/{n}"].attrs["load"])) for n in names}
        hist = {k: f[f"/history/{k}"][()] for k in f["/history"].keys() if k != "json"}

    steps = a.steps or [sorted(snaps)[int(round(i))] for i in np.linspace(0, len(snaps) - 1, min(4, len(snaps)))]
    missing = [s for s in steps if s not in snaps]
    if missing:
        sys.exit(f"no snapshot at steps {missing}; the result file has {sorted(snaps)}")
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    fig = plt.figure(figsize=(4.2 * len(steps), 4.0))
    for i, s in enumerate(steps):
        damage, load = snaps[s]
        ax = fig.add_subplot(1, len(steps), i + 1, projection="3d")
        for p, q in box_edges(lo, hi):
            ax.plot(*zip(p, q), color="0.6", lw=0.6)
        on = damage > a.threshold
        sc = ax.scatter(xyz[on, 0], xyz[on, 1], xyz[on, 2], c=damage[on], cmap="jet", vmin=0, vmax=1, s=6, depthshade=False)
        ax.set_title(f"step {s}, u = {1e3 * load:.3g} mm\n{int(on.sum())} nodes with damage > {a.threshold:g}", fontsize=9)
        ax.set_box_aspect(hi - lo)
        ax.view_init(elev=25, azim=-60)
        ax.set_axis_off()
    fig.colorbar(sc, ax=fig.axes, shrink=0.6, label="damage")
    fig.savefig(a.out_png, dpi=110, bbox_inches="tight")
    print(f"{a.out_png}: steps {steps}")

    if a.er:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        step = hist["step"]
        for key, label in (("e_r.scheme1", "scheme 1"), ("e_r.scheme2", "scheme 2")):
            if key in hist:
                ax.semilogy(step, np.maximum(hist[key], 1e-16), label=label, lw=1)
        ax.set_xlabel("load step")
        ax.set_ylabel("e_r (91)")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.savefig(a.er, dpi=110, bbox_inches="tight")
        print(f"{a.er}: {len(step)} steps")


if __name__ == "__main__":
    main()
