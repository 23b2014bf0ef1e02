#!/usr/bin/env python3
"""Hostile-input test (issue 9): generated malformed specs through the CLI and the HTTP API.

    run.py CCMPD SOURCE_DIR [COUNT]

Generates COUNT (default 1000) malformed specs with generate.py into a temporary directory, runs
each through `ccmpd run SPEC --out DIR` and through `POST /v1/jobs` of one `ccmpd serve` on an
ephemeral 127.0.0.1 port, and requires, for every spec: CLI exit 2, nothing on stdout, no DIR,
and an error line on stderr naming the expected JSON Pointer (or a key below it); HTTP 400 or 422
with application/problem+json whose errors name that pointer. Counts crashes (signals), 5xx,
timeouts and wrong answers, prints a table per mutation, and exits 1 on any failure.
"""
import collections
import concurrent.futures
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
CLI_TIMEOUT_S = 30
HTTP_TIMEOUT_S = 30


def names(expected, pointers):
    """True when some reported pointer is the expected one or lies below it."""
    return any(p == expected or p.startswith(expected + "/") for p in pointers)


def stderr_pointers(text, path):
    """Pointers of the CLI's error lines "ccmpd: invalid spec PATH: POINTER: reason" ("(spec)" = "")."""
    out = []
    prefix = "ccmpd: invalid spec %s: " % path
    for line in text.splitlines():
        if line.startswith(prefix):
            ptr = line[len(prefix):].split(": ", 1)[0]
            out.append("" if ptr == "(spec)" else ptr)
    return out


def run_cli(ccmpd, path, expected, work):
    out_dir = os.path.join(work, "out-" + os.path.basename(path))
    try:
        p = subprocess.run([ccmpd, "run", path, "--out", out_dir], capture_output=True, timeout=CLI_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return "timeout", ""
    err = p.stderr.decode("utf-8", "replace")
    if p.returncode < 0 or p.returncode >= 128:
        return "crash", "signal/exit %d: %s" % (p.returncode, err[-300:])
    if p.returncode != 2:
        return "wrong_exit", "exit %d: %s" % (p.returncode, err[-300:])
    if p.stdout.strip():
        return "stdout", p.stdout[:200].decode("utf-8", "replace")
    if os.path.exists(out_dir):
        return "wrote_out", out_dir
    if not names(expected, stderr_pointers(err, path)):
        return "pointer", "expected %r in: %s" % (expected, err[:300])
    return "ok", ""


def post(port, body):
    req = urllib.request.Request("http://127.0.0.1:%d/v1/jobs" % port, data=body, method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=HTTP_TIMEOUT_S) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type", ""), e.read()


def run_http(port, path, expected):
    body = open(path, "rb").read()
    try:
        status, ctype, payload = post(port, body)
    except Exception as e:  # connection reset / timeout: the server died or hung
        return "crash", repr(e)
    if status >= 500:
        return "5xx", "%d %s" % (status, payload[:200])
    if status not in (400, 422):
        return "wrong_status", "%d %s" % (status, payload[:200])
    if not ctype.startswith("application/problem+json"):
        return "content_type", ctype
    try:
        doc = json.loads(payload)
    except ValueError:
        return "bad_body", payload[:200]
    pointers = [e.get("pointer", "") for e in doc.get("errors", [])] + [doc.get("pointer", None)]
    if not names(expected, [p for p in pointers if isinstance(p, str)]):
        return "pointer", "expected %r in %s" % (expected, json.dumps(doc)[:300])
    return "ok", ""


def start_server(ccmpd, work):
    port_file = os.path.join(work, "port")
    log = open(os.path.join(work, "server.log"), "wb")
    proc = subprocess.Popen([ccmpd, "serve", "--port", "0", "--bind", "127.0.0.1", "--port-file", port_file,
                             "--data", os.path.join(work, "data"), "--workers", "1"], stdout=log, stderr=log)
    for _ in range(300):
        if os.path.exists(port_file) and open(port_file).read().strip():
            return proc, int(open(port_file).read().strip())
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    sys.exit("the server did not start: " + open(os.path.join(work, "server.log"), "rb").read().decode("utf-8", "replace"))


def main():
    ccmpd, source = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    count = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="ccmpd-hostile-") as work:
        specs = os.path.join(work, "specs")
        subprocess.run([sys.executable, os.path.join(HERE, "generate.py"), source, specs, str(count)], check=True)
        cases = []
        for line in open(os.path.join(specs, "manifest.tsv"), encoding="utf-8"):
            name, ptr, what = line.rstrip("\n").split("\t")
            cases.append((os.path.join(specs, name), json.loads(ptr), what.split(" ")[0] if what.startswith("deep") else what))
        server, port = start_server(ccmpd, work)
        results = collections.defaultdict(collections.Counter)
        failures = []
        try:
            with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
                cli = {pool.submit(run_cli, ccmpd, path, ptr, work): (path, ptr, what) for path, ptr, what in cases}
                for path, ptr, what in cases:
                    outcome, why = run_http(port, path, ptr)
                    results[what]["http_" + outcome] += 1
                    if outcome != "ok":
                        failures.append(("http", os.path.basename(path), what, outcome, why))
                for fut in concurrent.futures.as_completed(cli):
                    path, ptr, what = cli[fut]
                    outcome, why = fut.result()
                    results[what]["cli_" + outcome] += 1
                    if outcome != "ok":
                        failures.append(("cli", os.path.basename(path), what, outcome, why))
            alive = server.poll() is None
        finally:
            server.terminate()
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()
        if not alive:
            failures.append(("http", "-", "-", "crash", "the server exited during the run"))
        print("%-20s %6s %6s %6s" % ("mutation", "specs", "cli ok", "http ok"))
        total = collections.Counter()
        for what in sorted(results):
            c = results[what]
            n = sum(v for k, v in c.items() if k.startswith("cli_"))
            print("%-20s %6d %6d %6d" % (what, n, c["cli_ok"], c["http_ok"]))
            total.update(c)
        crashes = sum(v for k, v in total.items() if k.endswith("_crash") or k.endswith("_5xx") or k.endswith("_timeout"))
        print("total: %d specs; cli ok %d, http ok %d; crashes/5xx/timeouts %d; other failures %d; %.1f s"
              % (len(cases), total["cli_ok"], total["http_ok"], crashes, len(failures) - crashes, time.time() - t0))
        for f in failures[:40]:
            print("FAIL", *f)
        return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
