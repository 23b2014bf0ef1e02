#!/usr/bin/env python3
"""Checks that every file under solver/ and server/ includes only headers of its own layer or of
the layers below it (the same direction the CMake link dependencies allow). Exit 1 naming each
violation."""
import os
import re
import sys

TOP = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
ENGINE = {"core", "mesh", "laws", "linalg", "models", "spec", "io", "fracture", "scenes"}
# layer -> the layers it may include (besides itself), mirroring solver/ and server/CMakeLists.txt;
# every server layer may use the whole engine.
BELOW = {
    "core": set(),
    "mesh": {"core"},
    "laws": {"mesh", "core"},
    "linalg": {"mesh", "core"},
    "models": {"laws", "linalg", "mesh", "core"},
    "spec": {"core"},
    "io": {"spec", "core"},
    "fracture": {"models", "laws", "linalg", "mesh", "spec", "core"},
    "scenes": {"fracture", "models", "laws", "linalg", "mesh", "spec", "io", "core"},
    "store": ENGINE,
    "studies": ENGINE | {"store"},
    "jobs": ENGINE | {"store", "studies"},
    "reports": ENGINE | {"store", "studies"},
    "http": ENGINE | {"store", "studies", "jobs", "reports"},
    "commands": ENGINE | {"store", "studies", "jobs", "reports", "http"},
}
FOLDER = {layer: ("solver" if layer in ENGINE else "server") for layer in BELOW}
bad = []
for layer in BELOW:
    for dirpath, _, files in os.walk(os.path.join(TOP, FOLDER[layer], layer)):
        for f in files:
            text = open(os.path.join(dirpath, f), encoding="utf-8").read()
            for inc in re.findall(r'#include "([^"]+)"', text):
                target = inc.split("/")[0] if "/" in inc else None
                if target is None or target not in BELOW:
                    continue  # a generated header or a system-style one
                if target != layer and target not in BELOW[layer]:
                    bad.append(f"{FOLDER[layer]}/{layer}/{f} includes {inc}: {layer} may not reach {target}")
for b in bad:
    print(b)
print(f"layers: {len(bad)} violations")
sys.exit(1 if bad else 0)
