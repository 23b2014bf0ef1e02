#!/usr/bin/env python3
"""Server CPU and wall time per request, one sequential keep-alive client (http.client, which like
curl and browsers does not set TCP_NODELAY), on a finished N-point study of case (e).

Usage: service_request_cost.py CCMPD_BINARY [N=200]   (docs/benchmarks.md, service under load)
Runs `ccmpd serve` in a temporary directory; the server's CPU time is read from /proc.
"""
import http.client
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ccmpd = os.path.realpath(sys.argv[1])
n = int(sys.argv[2]) if len(sys.argv) > 2 else 200
src = os.path.join(os.path.dirname(os.path.realpath(__file__)), "..")
work = tempfile.mkdtemp(prefix="ccmpd-cost-")
port_file = os.path.join(work, "port")
p = subprocess.Popen([ccmpd, "serve", "--port", "0", "--port-file", port_file, "--data", os.path.join(work, "data"),
                      "--workers", "2"], stderr=open(os.path.join(work, "log"), "w"))
try:
    while not (os.path.exists(port_file) and open(port_file).read().strip()):
        time.sleep(0.05)
    port = int(open(port_file).read())
    study = json.load(open(os.path.join(src, "jobs", "studies", "table3.json")))
    study["sweep"] = {"/grid/dx": [(1 + i / 1000.0) / 20 for i in range(n)], "/m": [3] * n}
    c = http.client.HTTPConnection("127.0.0.1", port)
    c.request("POST", "/v1/studies", json.dumps(study), {"Content-Type": "application/json"})
    r = c.getresponse()
    loc = r.getheader("Location")
    r.read()
    while True:
        c.request("GET", loc)
        if json.loads(c.getresponse().read())["done"]:
            break
        time.sleep(0.2)

    def cpu():
        f = open("/proc/%d/stat" % p.pid).read().split(")")[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")

    for path in [loc + "?limit=20", loc, loc + "/report", "/v1/health"]:
        t0, w0 = cpu(), time.monotonic()
        for _ in range(500):
            c.request("GET", path)
            c.getresponse().read()
        print("%-30s cpu %.3f ms/request, wall %.3f ms/request" % (path, (cpu() - t0) / 500 * 1000, (time.monotonic() - w0) / 500 * 1000))
finally:
    p.terminate()
    p.wait()
    shutil.rmtree(work, ignore_errors=True)
