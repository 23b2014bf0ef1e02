#!/usr/bin/env python3
"""Runs every spec of jobs/stability/ (and refused/) with `ccmpd run` and prints the table of
docs/stability.md: case | rcond | residual | refinements | e_r | e_r floor | outcome.

    scripts/stability_table.py CCMPD [ROOT]
"""
import glob
import json
import os
import subprocess
import sys


def fmt(v):
    if v is None:
        return "—"
    if isinstance(v, list):
        return ", ".join(fmt(x) for x in v)
    if isinstance(v, float):
        return "%.3g" % v
    return str(v)


def main():
    ccmpd = sys.argv[1]
    root = sys.argv[2] if len(sys.argv) > 2 else os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    files = sorted(glob.glob(os.path.join(root, "jobs/stability/*.json"))) + sorted(glob.glob(os.path.join(root, "jobs/stability/refused/*.json")))
    print("| case | rcond | residual | refinements | e_r | e_r floor | outcome |")
    print("|---|---|---|---|---|---|---|")
    for f in files:
        name = os.path.relpath(f, os.path.join(root, "jobs/stability"))[:-5]
        p = subprocess.run([ccmpd, "run", "-q", f], capture_output=True, text=True, timeout=600)
        if p.returncode != 0:
            msg = " ".join(l.split(": ", 2)[-1] if l.startswith("ccmpd:") else l for l in p.stderr.strip().splitlines()[-1:])
            ptr = ""
            for line in p.stderr.splitlines():
                parts = line.split(": ")
                if len(parts) >= 3 and (parts[2].startswith("/") or parts[2] == "(spec)"):
                    ptr = parts[2]
            print("| %s | — | — | — | — | — | exit %d `%s`: %s |" % (name, p.returncode, ptr, msg.split(": ", 1)[-1][:160]))
            continue
        r = json.loads(p.stdout)
        n = r.get("numerics", {})
        er = r["e_r"]
        if r["scene"] == "three_point_bending":
            er = [r["history"][-1]["e_r"]["scheme1"]]
        rcond = n.get("rcond") if n.get("solve") else "n/a (no solve)"
        residual = n.get("residual") if n.get("solve") else "n/a"
        floor = n.get("e_r_floor")
        if n.get("solve"):
            ok = n["residual"] <= n["residual_tol"] and n["rcond"] >= n["min_rcond_allowed"]
            outcome = "ok: residual <= %g, rcond >= %g" % (n["residual_tol"], n["min_rcond_allowed"]) if ok else "CHECK"
        else:
            parts = ["at the floor" if e <= fl else "resolved (%.1e x floor)" % (e / fl) for e, fl in zip(r["e_r"], floor)]
            outcome = "ok: e_r " + ", ".join(parts)
        if r.get("warnings"):
            outcome += "; warning: " + r["warnings"][0][:60] + "…"
        print("| %s | %s | %s | %s | %s | %s | %s |" % (name, fmt(rcond), fmt(residual), fmt(n.get("refinements")), fmt(er), fmt(floor), outcome))


if __name__ == "__main__":
    main()
