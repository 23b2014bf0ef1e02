#!/usr/bin/env python3
"""Hostile-input test (issue 9): generated malformed specs through the CLI and the HTTP API.

    run.py CCMPD SOURCE_DIR [COUNT]

Generates COUNT (default 1000) malformed specs with generate.py into a temporary directory, runs
each through `ccmpd run SPEC --out DIR` and through `POST /v1/jobs` of one `ccmpd serve` on an
ephemeral 127.0.0.1 port, and requires, for every spec: CLI exit 2, nothing on stdout, no DIR,
and an error line on stderr naming the expected JSON Pointer (or a key below it); HTTP 400 or 422
with application/problem+json whose errors name that pointer. Then sends raw requests whose path
or query is not valid UTF-8 (overlong, surrogate, truncated, stray bytes) or whose path holds
control bytes: each must be a 4xx problem document that is valid UTF-8 JSON, never a dropped
connection. Counts crashes (signals), 5xx, timeouts and wrong answers, prints a table per
mutation, and exits 1 on any failure.
"""
import collections
import concurrent.futures
import json
import os
import socket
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


# Fragments that are not valid UTF-8 once percent-decoded (or as raw bytes), and control bytes.
BAD_UTF8 = [b"%FF", b"%fe%ff", b"%c0%ae%c0%ae", b"%c1%bf", b"%e0%80%af", b"%ed%a0%80", b"%f4%90%80%80",
            b"%e2%82", b"%80", b"caf%e9", b"\xff", b"\xc0\xae", b"\xed\xbf\xbf", b"ok\xe2\x82"]
CONTROL = [b"%00", b"a%00b", b"%1b%5b2J", b"%7f", b"%0d%0aX-Injected:%201", b"%09", b"\x00", b"\x1b", b"\x7f"]
# (method, target template, whether control bytes are refused there: paths yes, query values no)
TEMPLATES = [(b"GET", b"/%s", True), (b"GET", b"/v1/jobs/%s", True), (b"GET", b"/v1/jobs/j1/%s", True),
             (b"GET", b"/v1/studies/%s/report", True), (b"POST", b"/v1/jobs/%s/cancel", True),
             (b"GET", b"/v1/jobs?status=%s", False), (b"GET", b"/v1/jobs?%s=1", False),
             (b"GET", b"/v1/studies/s1/report?format=%s", False), (b"POST", b"/v1/jobs?force=%s", False)]


def hostile_requests():
    """(method, target) of every raw request case."""
    out = []
    for method, template, in_path in TEMPLATES:
        for fragment in BAD_UTF8 + (CONTROL if in_path else []):
            out.append((method, template.replace(b"%s", fragment)))
    return out


def raw_request(port, method, target):
    """Status, Content-Type and body of one request sent byte for byte; None when no answer came."""
    body = b"{}" if method == b"POST" else b""
    head = method + b" " + target + b" HTTP/1.1\r\nHost: t\r\nConnection: close\r\n"
    if method == b"POST":
        head += b"Content-Type: application/json\r\nContent-Length: %d\r\n" % len(body)
    with socket.create_connection(("127.0.0.1", port), timeout=HTTP_TIMEOUT_S) as sock:
        sock.sendall(head + b"\r\n" + body)
        answer = b""
        # Read by Content-Length: a request whose line cannot be parsed does not close the connection.
        while True:
            head, sep, payload = answer.partition(b"\r\n\r\n")
            if sep:
                fields = {}
                for line in head.split(b"\r\n")[1:]:
                    name, _, value = line.partition(b":")
                    fields[name.strip().lower()] = value.strip().decode("latin-1")
                if len(payload) >= int(fields.get(b"content-length", "0")):
                    break
            chunk = sock.recv(65536)
            if not chunk:
                break
            answer += chunk
    if not answer.startswith(b"HTTP/1.1 ") or not sep:
        return None
    return int(answer[9:12]), fields.get(b"content-type", ""), payload


def run_raw(port, method, target):
    try:
        answer = raw_request(port, method, target)
    except Exception as e:  # connection reset / timeout
        return "crash", repr(e)
    if answer is None:
        return "crash", "no HTTP answer"
    status, ctype, payload = answer
    if status >= 500:
        return "5xx", "%d %s" % (status, payload[:200])
    if not 400 <= status < 500:
        return "wrong_status", "%d %s" % (status, payload[:200])
    if not ctype.startswith("application/problem+json"):
        return "content_type", ctype
    try:
        json.loads(payload.decode("utf-8"))  # strict: invalid UTF-8 raises
    except ValueError:
        return "bad_body", payload[:200]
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
                for method, target in hostile_requests():
                    outcome, why = run_raw(port, method, target)
                    results["http request"]["http_" + outcome] += 1
                    if outcome != "ok":
                        failures.append(("http", (method + b" " + target).decode("latin-1"), "http request", outcome, why))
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
            n = max(sum(v for k, v in c.items() if k.startswith(side)) for side in ("cli_", "http_"))
            print("%-20s %6d %6d %6d" % (what, n, c["cli_ok"], c["http_ok"]))
            total.update(c)
        crashes = sum(v for k, v in total.items() if k.endswith("_crash") or k.endswith("_5xx") or k.endswith("_timeout"))
        print("total: %d specs and %d raw requests; cli ok %d, http ok %d; crashes/5xx/timeouts %d; other failures %d; %.1f s"
              % (len(cases), len(hostile_requests()), total["cli_ok"], total["http_ok"], crashes, len(failures) - crashes,
                 time.time() - t0))
        for f in failures[:40]:
            print("FAIL", *f)
        return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
