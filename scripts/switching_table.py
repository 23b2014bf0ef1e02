#!/usr/bin/env python3
"""Markdown table comparing switching schemes from `ccmpd run` result documents.

Usage: switching_table.py LABEL=RESULT.json[:TIME.txt] ...

RESULT.json is what `ccmpd run SPEC --out DIR -q` printed; TIME.txt (optional) the stderr of
`/usr/bin/time -v` around it (wall clock, user CPU and peak memory are taken from it, else from the
result's timings). For the first scheme-1 run a "scheme 2" row is added from its post-processing
typing. "After cracking" means from growth_start_step (the first broken bond) to the end, as in
server/studies/crack_figures.cpp and docs/adaptive_switching.md.
"""
import json
import math
import re
import sys


def after_cracking(result, typing):
    start = result.get("growth_start_step")
    vals = []
    for h in result.get("history", []):
        if start is None or h.get("step", 0) < start:
            continue
        e = h.get("e_r")
        v = e.get(typing) if isinstance(e, dict) else None
        if isinstance(v, (int, float)) and math.isfinite(v):
            vals.append(v)
    return (sum(vals) / len(vals), max(vals)) if vals else (float("nan"), float("nan"))


def time_figures(path, result):
    wall = cpu = rss = None
    if path:
        text = open(path).read()
        m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", text)
        if m:
            parts = [float(x) for x in m.group(1).split(":")]
            wall = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
        m = re.search(r"User time \(seconds\): (\S+)", text)
        cpu = float(m.group(1)) if m else None
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
        rss = int(m.group(1)) / 1024 / 1024 if m else None
    if wall is None:
        wall = result.get("timings", {}).get("total_s")
    return wall, cpu, rss


def fmt(v, spec):
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main(args):
    if not args or any("=" not in a for a in args):
        print(__doc__)
        return 2
    print("| typing | mean e_r after cracking | max e_r after cracking | final PD nodes | adaptive re-solves "
          "| target met (coupled steps) | broken bonds | final crack tip (x, y) | peak load [kN] | wall [s] | user CPU [s] "
          "| peak memory [GB] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    scheme2_done = False
    for a in args:
        label, paths = a.split("=", 1)
        rpath, _, tpath = paths.partition(":")
        r = json.load(open(rpath))
        sw = r.get("switching", {})
        scheme = sw.get("scheme", "scheme1")
        run_typing = {"scheme1": "scheme1", "e_r": "adaptive", "d2": "d2"}.get(scheme, scheme)
        mean, mx = after_cracking(r, run_typing)
        last = r["history"][-1] if r.get("history") else {}
        wall, cpu, rss = time_figures(tpath, r)
        met = "%s / %s" % (sw["target_met_steps"], sw["coupled_steps"]) if "target_met_steps" in sw else "—"
        tip = r.get("crack_tip") or last.get("crack_tip")
        tip_text = ", ".join("%.2f" % x for x in tip) if isinstance(tip, list) else "—"
        # The load: -F_C at the loading point (three-point bending), F_A at the loaded corner (Brokenshire).
        key, sign = ("F_C", -1.0) if "F_C" in last else ("F_A", 1.0)
        loads = [sign * h[key] for h in r.get("history", []) if isinstance(h.get(key), (int, float))]
        peak = max(loads) / 1000.0 if loads else None
        print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            label, fmt(mean, ".3g"), fmt(mx, ".3g"), last.get("pd_nodes", "—"), sw.get("adaptive_solves", "—"), met,
            last.get("broken_bonds", "—"), tip_text, fmt(peak, ".1f"), fmt(wall, ".0f"), fmt(cpu, ".0f"), fmt(rss, ".2f")))
        if scheme == "scheme1" and not scheme2_done:
            scheme2_done = True
            m2, x2 = after_cracking(r, "scheme2")
            print("| scheme 2 (post-processing of that run) | %s | %s | %s | — | — | — | — | — | — | — | — |" % (
                fmt(m2, ".3g"), fmt(x2, ".3g"), last.get("pd_nodes_scheme2", "—")))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
