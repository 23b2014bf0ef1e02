#!/usr/bin/env python3
"""Runs docs/nginx/ccmpd.conf in front of `ccmpd serve` and checks what it promises.

Usage: nginx_proxy.py CCMPD_BINARY SOURCE_DIR   (exit 77 when nginx or openssl is not installed)

The documented file is used as it is; only its listen ports, the upstream port and the certificate
paths are substituted, and each substitution must match exactly once, so the file and this test
cannot drift apart. Checked through the proxy (TLS, a self-signed certificate):
  - health, a job submitted with the bearer token and its result equal to the one the backend
    gives directly; the job's e_r equal to a direct `ccmpd run`;
  - plain HTTP answers 301 to https;
  - a body over client_max_body_size: 413 from nginx, the backend never sees it;
  - a header trickled one byte a second is cut off after client_header_timeout (10 s) in all: a
    whole-header deadline; 100 such connections at once, and /v1/health through the proxy answers
    within 2 s throughout (100 TLS handshakes
    land at once), and the backend (64 connection threads) is not touched by them;
  - a burst of 80 POSTs from one client: the rate limit answers 429 past the burst;
  - a path with invalid UTF-8 reaches ccmpd and gets its 400 problem+json, not a 5xx.
"""
import json
import os
import shutil
import socket
import ssl
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import http.client

if len(sys.argv) != 3:
    print(__doc__)
    sys.exit(2)
CCMPD = os.path.realpath(sys.argv[1])
SRC = os.path.realpath(sys.argv[2])
NGINX = shutil.which("nginx") or ("/usr/sbin/nginx" if os.path.exists("/usr/sbin/nginx") else None)
if NGINX is None or shutil.which("openssl") is None:
    print("SKIP: nginx or openssl not installed")
    sys.exit(77)

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        failures.append(what)


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def substitute(text, old, new):
    count = text.count(old)
    if count != 1:
        print("FAIL: docs/nginx/ccmpd.conf: expected %r once, found it %d times" % (old, count))
        sys.exit(1)
    return text.replace(old, new)


work = tempfile.mkdtemp(prefix="ccmpd-nginx-")
procs = []


def cleanup():
    for p in procs:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    shutil.rmtree(work, ignore_errors=True)


try:
    # --- the backend
    token = "t0ken-for-the-proxy-test"
    with open(os.path.join(work, "token"), "w") as f:
        f.write(token + "\n")
    port_file = os.path.join(work, "port")
    backend_log = open(os.path.join(work, "backend.log"), "w")
    procs.append(subprocess.Popen([CCMPD, "serve", "--port", "0", "--port-file", port_file,
                                   "--data", os.path.join(work, "data"), "--workers", "1",
                                   "--token-file", os.path.join(work, "token")],
                                  stdout=backend_log, stderr=subprocess.STDOUT))
    for _ in range(200):
        if os.path.exists(port_file) and open(port_file).read().strip():
            break
        time.sleep(0.05)
    backend_port = int(open(port_file).read())

    # --- nginx with the documented site file
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=localhost", "-keyout", os.path.join(work, "key.pem"),
                    "-out", os.path.join(work, "cert.pem")], check=True, capture_output=True)
    https_port, http_port = free_port(), free_port()
    site = open(os.path.join(SRC, "docs", "nginx", "ccmpd.conf")).read()
    site = substitute(site, "listen 80;", "listen 127.0.0.1:%d;" % http_port)
    site = substitute(site, "listen 443 ssl;", "listen 127.0.0.1:%d ssl;" % https_port)
    site = substitute(site, "server 127.0.0.1:8080;", "server 127.0.0.1:%d;" % backend_port)
    site = substitute(site, "/etc/ssl/ccmpd/fullchain.pem", os.path.join(work, "cert.pem"))
    site = substitute(site, "/etc/ssl/ccmpd/privkey.pem", os.path.join(work, "key.pem"))
    with open(os.path.join(work, "ccmpd.conf"), "w") as f:
        f.write(site)
    for d in ("body", "proxy", "fastcgi", "uwsgi", "scgi"):
        os.makedirs(os.path.join(work, "tmp", d))
    user = "user root;\n" if os.geteuid() == 0 else ""  # workers must reach the temp dirs of this test
    with open(os.path.join(work, "nginx.conf"), "w") as f:
        f.write("""%sdaemon off;
worker_processes 1;
pid %s/nginx.pid;
error_log %s/error.log info;
events { worker_connections 1024; }
http {
    access_log %s/access.log;
    client_body_temp_path %s/tmp/body;
    proxy_temp_path %s/tmp/proxy;
    fastcgi_temp_path %s/tmp/fastcgi;
    uwsgi_temp_path %s/tmp/uwsgi;
    scgi_temp_path %s/tmp/scgi;
    include %s/ccmpd.conf;
}
""" % ((user,) + (work,) * 9))
    conf = os.path.join(work, "nginx.conf")
    t = subprocess.run([NGINX, "-t", "-p", work, "-c", conf], capture_output=True, text=True)
    check(t.returncode == 0, "nginx -t accepts the documented configuration")
    if t.returncode != 0:
        print(t.stderr)
        sys.exit(1)
    procs.append(subprocess.Popen([NGINX, "-p", work, "-c", conf], stderr=subprocess.STDOUT,
                                  stdout=open(os.path.join(work, "nginx.out"), "w")))
    tls = ssl.create_default_context()
    tls.check_hostname = False
    tls.verify_mode = ssl.CERT_NONE

    def proxy(method, path, body=None, headers=None, timeout=10):
        c = http.client.HTTPSConnection("127.0.0.1", https_port, context=tls, timeout=timeout)
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, dict(r.getheaders()), data

    def backend(method, path, body=None, headers=None):
        c = http.client.HTTPConnection("127.0.0.1", backend_port, timeout=10)
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, dict(r.getheaders()), data

    for _ in range(100):
        try:
            if proxy("GET", "/v1/health")[0] == 200:
                break
        except OSError:
            pass
        time.sleep(0.1)
    status, _, body = proxy("GET", "/v1/health")
    check(status == 200 and json.loads(body).get("status") == "ok", "GET /v1/health through TLS: 200 ok")

    c = http.client.HTTPConnection("127.0.0.1", http_port, timeout=10)
    c.request("GET", "/v1/health")
    r = c.getresponse()
    r.read()
    check(r.status == 301 and r.getheader("Location", "").startswith("https://"), "plain HTTP: 301 to https")

    # A job through the proxy, with the token; its result equals the backend's and a direct run.
    spec = open(os.path.join(SRC, "jobs", "bar1d", "case_e.json"), "rb").read()
    status, _, _ = proxy("POST", "/v1/jobs", spec, {"Content-Type": "application/json"})
    check(status == 401, "POST without the token through the proxy: 401 (%d)" % status)
    status, headers, _ = proxy("POST", "/v1/jobs", spec, {"Content-Type": "application/json",
                                                          "Authorization": "Bearer " + token})
    location = headers.get("Location", "")
    check(status == 202 and location.startswith("/v1/jobs/"), "POST /v1/jobs with the token: 202 (%d)" % status)
    job = {}
    for _ in range(600):
        job = json.loads(proxy("GET", location)[2])
        if job.get("status") in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.1)
    check(job.get("status") == "succeeded", "the job succeeded (%s)" % job.get("status"))
    direct = json.loads(backend("GET", location)[2])
    check(direct.get("summary") == job.get("summary"), "the proxy's answer equals the backend's")
    run = json.loads(subprocess.run([CCMPD, "run", os.path.join(SRC, "jobs", "bar1d", "case_e.json"), "-q"],
                                    check=True, capture_output=True).stdout)
    check(job.get("summary", {}).get("e_r") == run.get("e_r"),
          "e_r through the proxy %r equals a direct ccmpd run's %r" % (job.get("summary", {}).get("e_r"), run.get("e_r")))

    # A body over client_max_body_size (4 MiB): 413 from nginx.
    status, _, _ = proxy("POST", "/v1/jobs", b"{" + b" " * (5 << 20) + b"}",
                         {"Content-Type": "application/json", "Authorization": "Bearer " + token}, timeout=30)
    check(status == 413, "a 5 MiB body: 413 (%d)" % status)

    # Invalid UTF-8 in the path passes to ccmpd, which answers 400 problem+json.
    status, headers, body = proxy("GET", "/v1/jobs/%FF")
    check(status == 400 and headers.get("Content-Type", "").startswith("application/problem+json"),
          "GET /v1/jobs/%%FF through the proxy: 400 problem+json (%d)" % status)

    # Trickling clients: 100 connections each send a header one byte per second, never ending it.
    closed_after = []
    lock = threading.Lock()

    def trickle():
        start = time.monotonic()
        try:
            raw = socket.create_connection(("127.0.0.1", https_port), timeout=30)
            s = tls.wrap_socket(raw)
            s.settimeout(30)
            s.sendall(b"GET /v1/health HTTP/1.1\r\nHost: x\r\n")
            for ch in b"X-Slow: " + b"a" * 60:
                s.sendall(bytes([ch]))
                time.sleep(1.0)
            end = None  # never cut off
        except OSError:
            end = time.monotonic() - start
        with lock:
            closed_after.append(end)

    threads = [threading.Thread(target=trickle, daemon=True) for _ in range(100)]
    for th in threads:
        th.start()
    worst_proxy = worst_backend = 0.0
    probes = 0
    deadline = time.monotonic() + 14
    while time.monotonic() < deadline:
        t0 = time.monotonic()
        ok = proxy("GET", "/v1/health", timeout=5)[0] == 200
        worst_proxy = max(worst_proxy, time.monotonic() - t0) if ok else 99
        t0 = time.monotonic()
        ok = backend("GET", "/v1/health")[0] == 200
        worst_backend = max(worst_backend, time.monotonic() - t0) if ok else 99
        probes += 1
        time.sleep(0.25)
    for th in threads:
        th.join(40)
    cut = [x for x in closed_after if x is not None]
    check(probes >= 20 and worst_proxy < 2.0,
          "health through the proxy during 100 trickling clients: %d probes, worst %.3f s" % (probes, worst_proxy))
    check(worst_backend < 1.0, "health at the backend meanwhile: worst %.3f s" % worst_backend)
    check(len(cut) == 100 and max(cut) < 14,
          "every trickling header cut off by the whole-header deadline: %d of 100, after %.1f-%.1f s"
          % (len(cut), min(cut) if cut else 0, max(cut) if cut else 0))

    # A burst of POSTs from one client (4 connections at once): 429 past the burst (40) and the
    # rate (20/s); GETs are not limited.
    codes = []

    def poster():
        c = http.client.HTTPSConnection("127.0.0.1", https_port, context=tls, timeout=10)
        for _ in range(50):
            c.request("POST", "/v1/jobs", body=b"{", headers={"Content-Type": "application/json",
                                                               "Authorization": "Bearer " + token})
            r = c.getresponse()
            r.read()
            with lock:
                codes.append(r.status)
            if r.getheader("Connection", "").lower() == "close":
                c.close()
                c = http.client.HTTPSConnection("127.0.0.1", https_port, context=tls, timeout=10)
        c.close()

    t0 = time.monotonic()
    posters = [threading.Thread(target=poster) for _ in range(4)]
    for th in posters:
        th.start()
    for th in posters:
        th.join(60)
    elapsed = time.monotonic() - t0
    allowed = 40 + 20 * elapsed  # what the leaky bucket lets through at most (+1 for rounding)
    check(codes.count(429) >= max(1, len(codes) - allowed - 1) and set(codes) <= {400, 429},
          "200 POSTs in %.2f s: %d answered 400 by ccmpd (at most %.0f allowed), %d limited with 429"
          % (elapsed, codes.count(400), allowed, codes.count(429)))
    gets = [proxy("GET", "/v1/health")[0] for _ in range(50)]
    check(gets.count(200) == 50, "50 GETs right after: %d x 200" % gets.count(200))
finally:
    cleanup()

if failures:
    print("FAIL: %d check(s)" % len(failures))
    sys.exit(1)
print("PASS: nginx in front of ccmpd")
