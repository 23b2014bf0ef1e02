#!/usr/bin/env python3
"""Hostile-request test: generated hostile HTTP requests against one `ccmpd serve`.

    requests.py CCMPD SOURCE_DIR [COUNT]

Starts one `ccmpd serve` (2 workers, --http-read-timeout 2, --keep-alive-timeout 2) on an ephemeral
127.0.0.1 port with a temporary data directory and sends at least COUNT (default 1000) hostile
requests, generated deterministically (seeded random), byte for byte over raw sockets:

  utf8-path, utf8-query, utf8-header   invalid / overlong UTF-8 (%C0%AE, %ED%A0%80, %FF, truncated
                                       sequences, raw 0x80-0xFF bytes) in paths, queries, headers
  control-path, control-query,         NUL and control bytes in paths, queries and headers
  control-header
  utf8-json-job, utf8-json-study       invalid UTF-8 (raw bytes, lone surrogate escapes) in the JSON
                                       strings of POST /v1/jobs (jobs/bar1d/case_e.json) and
                                       POST /v1/studies (name, description, sweep keys and values)
  deep-json                            arrays/objects nested 1,000 and 100,000 deep, a sweep value
                                       nested 100,000 deep, unbalanced deep documents
  amplify                              1 MiB / 5 MiB descriptions, sweeps of 10,001+ values, products
                                       past the point limit (must be 413/422, never 5xx)
  method                               wrong methods on every documented path (405 with Allow)
  unknown-path                         404 problems
  malformed                            malformed request lines and headers
  oversized                            oversized request lines and headers
  slowloris                            ~20 connections sending a partial request, never finishing:
                                       the server must close each within a bound
  idle-keepalive                       keep-alive connections left idle: closed within a bound
  control                              plain requests that must succeed (sanity)

Requirements (checked per request and counted per category): an answer within 5 s (a connection
closed by the server is the expected outcome for slow/idle clients, and is accepted for a few
malformed requests that carry no parsable request line), no 5xx (except a 503 from an unavailable
store), every 4xx body the server sends is application/problem+json and valid UTF-8 JSON, plus the
per-case expectations (405 + Allow, 404, 4xx for invalid text, 413/422 for amplifying studies).
Throughout, a separate thread probes GET /v1/health every 0.2 s: 200 (or 503 with a "degraded" body)
within 5 s each time. At the end the server must still be running (no signal), and its stderr must
not contain "AddressSanitizer", "LeakSanitizer" or "runtime error". Prints a table per category and
the health-probe statistics; exits 1 on any failure, 0 otherwise.

CCMPD_REQUESTS_VERBOSE=1 prints one line per request; CCMPD_REQUESTS_KNOWN_BUGS=1 adds the cases of
server bugs that are still open (they fail until fixed).
"""
import collections
import concurrent.futures
import json
import os
import random
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

SEED = 20261217
ANSWER_S = 5.0           # every request must be answered within this
READ_TIMEOUT_S = 2       # --http-read-timeout
KEEP_ALIVE_S = 2         # --keep-alive-timeout
CLOSE_BOUND_S = 10.0     # a slow-loris / idle connection must be closed by the server within this
HEALTH_EVERY_S = 0.2
SLOWLORIS_SOCKETS = 20
IDLE_SOCKETS = 8
CONCURRENCY = 4
SANITIZER_MARKS = (b"AddressSanitizer", b"LeakSanitizer", b"runtime error")

# ---------------------------------------------------------------------------------------------
# Raw HTTP


class Answer:
    def __init__(self, status, headers, body, elapsed):
        self.status, self.headers, self.body, self.elapsed = status, headers, body, elapsed


def read_answer(sock, deadline, head_only=False):
    """One HTTP answer read from sock by Content-Length; None when the server closed without one."""
    data = b""
    while True:
        head, sep, rest = data.partition(b"\r\n\r\n")
        if sep:
            lines = head.split(b"\r\n")
            headers = {}
            for line in lines[1:]:
                name, _, value = line.partition(b":")
                headers[name.strip().lower().decode("latin-1")] = value.strip().decode("latin-1")
            need = 0 if head_only else int(headers.get("content-length", "0") or "0")
            if len(rest) >= need:
                m = re.match(rb"HTTP/1\.[01] (\d{3})", lines[0])
                if not m:
                    raise ValueError("not an HTTP status line: %r" % lines[0][:80])
                return int(m.group(1)), headers, rest[:need]
        left = deadline - time.monotonic()
        if left <= 0:
            raise socket.timeout("no complete answer within %.1f s" % ANSWER_S)
        sock.settimeout(left)
        try:
            chunk = sock.recv(65536)
        except ConnectionResetError:
            chunk = b""
        if not chunk:
            if not data:
                return None
            raise ValueError("connection closed inside the answer after %d bytes: %r" % (len(data), data[:120]))
        data += chunk


def exchange(port, raw, head_only=False, early_answer=False):
    """Sends raw bytes and reads one answer. Returns Answer, or None when closed without an answer.

    early_answer: the server may answer (and close) before the whole request is sent (e.g. a 413 for
    a declared Content-Length): send in pieces and stop as soon as something can be read."""
    t0 = time.monotonic()
    deadline = t0 + ANSWER_S
    with socket.create_connection(("127.0.0.1", port), timeout=ANSWER_S) as sock:
        try:
            if early_answer:
                view = memoryview(raw)
                for i in range(0, len(raw), 65536):
                    r, _, _ = select.select([sock], [], [], 0)
                    if r:
                        break
                    sock.sendall(view[i:i + 65536])
            else:
                sock.sendall(raw)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered early and closed: read what it sent
        result = read_answer(sock, deadline, head_only)
    elapsed = time.monotonic() - t0
    if result is None:
        return None, elapsed
    return Answer(result[0], result[1], result[2], elapsed), elapsed


def request(method, target, headers=(), body=None, content_length=None):
    """Raw request bytes; headers is a list of (name, value) bytes pairs."""
    out = method + b" " + target + b" HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n"
    for name, value in headers:
        out += name + b": " + value + b"\r\n"
    if body is not None or content_length is not None:
        out += b"Content-Length: %d\r\n" % (len(body) if content_length is None else content_length)
    if body is not None and not any(n.lower() == b"content-type" for n, _ in headers):
        out += b"Content-Type: application/json\r\n"
    return out + b"\r\n" + (body or b"")


# ---------------------------------------------------------------------------------------------
# Cases: (category, description, raw bytes, expectation dict)
#   expect keys: status (set of allowed statuses) or "4xx" / "any" (any non-5xx), allow (405 Allow
#   header required), close_ok (closed without an answer is acceptable), head (HEAD: no body),
#   early (the server may answer before the request is fully sent)

BAD_UTF8_PCT = [b"%FF", b"%fe%ff", b"%C0%AE", b"%c0%ae%c0%ae", b"%c1%bf", b"%e0%80%af", b"%ED%A0%80", b"%ed%bf%bf",
                b"%ed%a0%80%ed%b0%80", b"%f4%90%80%80", b"%f5%80%80%80", b"%f8%88%80%80%80", b"%e2%82", b"%e2", b"%f0%9f%98",
                b"%80", b"%bf", b"caf%e9", b"%c3", b"%c3%28", b"%e2%28%a1", b"%f0%28%8c%bc", b"%fc%80%80%80%80%af"]
BAD_UTF8_RAW = [b"\xff", b"\xfe\xff", b"\xc0\xae", b"\xc1\xbf", b"\xe0\x80\xaf", b"\xed\xa0\x80", b"\xed\xbf\xbf",
                b"\xf4\x90\x80\x80", b"\xe2\x82", b"\x80", b"\xbf\xbf", b"caf\xe9", b"ok\xe2\x82", b"\xc3", b"\xf0\x9f\x98"]
CONTROL_PCT = [b"%00", b"a%00b", b"%01", b"%1b%5b2J", b"%7f", b"%0d%0aX-Injected:%201", b"%09", b"%0a", b"%08", b"%1f"]
CONTROL_RAW = [b"\x00", b"a\x00b", b"\x01", b"\x1b[2J", b"\x7f", b"\x08", b"\x1f", b"\x0b", b"\x0c"]

PATH_TEMPLATES = [(b"GET", b"/%s"), (b"GET", b"/v1/%s"), (b"GET", b"/v1/jobs/%s"), (b"GET", b"/v1/jobs/j1/%s"),
                  (b"GET", b"/v1/jobs/%s/history"), (b"GET", b"/v1/jobs/%s/result.h5"), (b"GET", b"/v1/jobs/%s/spec"),
                  (b"GET", b"/v1/jobs/%s/nodes"), (b"GET", b"/v1/studies/%s"), (b"GET", b"/v1/studies/%s/report"),
                  (b"GET", b"/v1/studies/%s/snapshot"), (b"GET", b"/v1/baselines/%s"), (b"GET", b"/v1/comparisons/%s"),
                  (b"POST", b"/v1/jobs/%s/cancel"), (b"POST", b"/v1/studies/%s/cancel"), (b"POST", b"/v1/studies/%s/retry"),
                  (b"GET", b"/v1/health%s"), (b"DELETE", b"/v1/baselines/%s")]
QUERY_TEMPLATES = [(b"GET", b"/v1/jobs?status=%s"), (b"GET", b"/v1/jobs?study=%s"), (b"GET", b"/v1/jobs?cursor=%s"),
                   (b"GET", b"/v1/jobs?limit=%s"), (b"GET", b"/v1/jobs?%s=1"), (b"GET", b"/v1/jobs?%s"),
                   (b"GET", b"/v1/studies/s1?offset=%s"), (b"GET", b"/v1/studies/s1?limit=%s"),
                   (b"GET", b"/v1/studies/s1/report?format=%s"), (b"GET", b"/v1/health?x=%s"),
                   (b"GET", b"/v1/studies?%s=%s"), (b"POST", b"/v1/jobs?force=%s"), (b"POST", b"/v1/studies?force=%s")]
HEADER_NAMES = [b"User-Agent", b"X-Anything", b"Accept", b"Accept-Language", b"Cookie", b"Referer", b"Authorization",
                b"If-None-Match", b"X-Forwarded-For", b"Origin"]
GET_TARGETS = [b"/v1/health", b"/v1/jobs", b"/v1/openapi.json", b"/v1/jobs/j1", b"/v1/studies", b"/v1/nothing", b"/"]


def rand_bad_utf8(rng, pct):
    """A random invalid UTF-8 fragment: a pool entry or a generated one, percent-encoded or raw."""
    if rng.random() < 0.5:
        return rng.choice(BAD_UTF8_PCT if pct else BAD_UTF8_RAW)
    kind = rng.randrange(6)
    if kind == 0:    # overlong 2-byte form of ASCII
        seq = bytes([0xC0 | rng.randrange(2), 0x80 | rng.randrange(64)])
    elif kind == 1:  # overlong 3-byte
        seq = bytes([0xE0, 0x80 | rng.randrange(32), 0x80 | rng.randrange(64)])
    elif kind == 2:  # UTF-16 surrogate
        seq = bytes([0xED, 0xA0 | rng.randrange(32), 0x80 | rng.randrange(64)])
    elif kind == 3:  # beyond U+10FFFF / invalid lead bytes
        seq = bytes([rng.choice([0xF4, 0xF5, 0xF7, 0xF8, 0xFC, 0xFE, 0xFF]), 0x90 | rng.randrange(16), 0x80, 0x80])
    elif kind == 4:  # truncated multi-byte sequence
        full = rng.choice(["é", "€", "😀", "中"]).encode("utf-8")
        seq = full[:rng.randrange(1, len(full))]
    else:            # stray continuation / random high bytes
        seq = bytes(rng.randrange(0x80, 0x100) for _ in range(rng.randrange(1, 4)))
    prefix = rng.choice([b"", b"a", b"j1", b"caf"])
    if pct:
        return prefix + b"".join(b"%%%02X" % c for c in seq)
    return prefix + seq


def fill(template, fragment):
    return template.replace(b"%s", fragment)


def problem_json_ok(ans):
    """None when a 4xx answer is an application/problem+json document that is valid UTF-8 JSON."""
    ctype = ans.headers.get("content-type", "")
    if not ctype.startswith("application/problem+json"):
        return "content-type %r" % ctype
    try:
        doc = json.loads(ans.body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        return "body not valid UTF-8 JSON (%s): %r" % (type(e).__name__, ans.body[:200])
    if not isinstance(doc, dict) or doc.get("status") != ans.status:
        return "problem document without the status %d: %r" % (ans.status, ans.body[:200])
    return None


def json_text(value):
    """JSON text of value as bytes (ASCII escapes for non-ASCII)."""
    return json.dumps(value, separators=(",", ":")).encode("ascii")


def with_raw_string(doc, path, raw):
    """JSON bytes of doc whose string at path (list of keys) is replaced by raw bytes (inside quotes)."""
    marker = "@@RAW@@"
    d = json.loads(json.dumps(doc))
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = marker
    return json_text(d).replace(b'"' + marker.encode() + b'"', b'"' + raw + b'"')


def nested(depth, leaf=b"1", kind="array"):
    if kind == "array":
        return b"[" * depth + leaf + b"]" * depth
    return b'{"a":' * depth + leaf + b"}" * depth


def build_cases(spec, openapi, count, rng):
    cases = []

    def add(cat, what, raw, **expect):
        cases.append((cat, what, raw, expect))

    # --- control: plain requests that must succeed
    for target in (b"/v1/health", b"/v1/jobs", b"/v1/studies", b"/v1/openapi.json", b"/v1/schemas/spec", b"/v1/jobs?limit=500"):
        add("control", "GET " + target.decode(), request(b"GET", target), status={200})
    add("control", "POST /v1/jobs case_e", request(b"POST", b"/v1/jobs", body=json_text(spec)), status={202})
    study = {"name": "hostile", "description": "small", "base": spec, "sweep": {"/grid/dx": [1.0]}}
    add("control", "POST /v1/studies 1 point", request(b"POST", b"/v1/studies", body=json_text(study)), status={202})

    # --- wrong methods on every documented path (405 + Allow), HEAD answered without a 5xx
    ids = {"{id}": "j1", "{name}": "b1"}
    for path, ops in openapi["paths"].items():
        concrete = path
        for k, v in ids.items():
            concrete = concrete.replace(k, ("s1" if "/studies/" in path else "c1" if "/comparisons/" in path else v))
        have = {m.upper() for m in ops if m in ("get", "post", "put", "delete", "patch", "head")}
        for method in ("GET", "POST", "PUT", "DELETE", "PATCH"):
            if method in have:
                continue
            body = b"{}" if method != "GET" else None
            add("method", "%s %s" % (method, concrete),
                request(method.encode(), concrete.encode(), body=body), status={405}, allow=True)
    for method in (b"PUT", b"DELETE", b"PATCH"):
        add("method", method.decode() + " /v1/health (no body)", request(method, b"/v1/health", content_length=0), status={405}, allow=True)

    # --- unknown paths
    for target in (b"/v1/nothing", b"/v1/jobs/j1/nothing", b"/v1/jobs/j999999999", b"/v1/studies/s999999999",
                   b"/v1/studies/s1/nothing", b"/v2/health", b"/v1", b"/v1/", b"/v1//jobs", b"/v1/jobs/",
                   b"/v1/jobs/j1/history/x", b"/v1/comparisons/x/y", b"/v1/baselines/a/b", b"/v1/" + b"x" * 2000,
                   b"/v1/jobs/" + b"9" * 40, b"/v1/jobs/j-1", b"/v1/studies/s%2F1", b"/v1/jobs/%2e%2e/%2e%2e/etc/passwd",
                   b"/v1/../../etc/passwd"):
        add("unknown-path", "GET " + target.decode("latin-1")[:60], request(b"GET", target), status={400, 404})
    # an encoded slash is decoded before routing: /v1/jobs/j1/cancel, which has POST only
    add("unknown-path", "GET /v1/jobs/j1%2Fcancel", request(b"GET", b"/v1/jobs/j1%2Fcancel"), status={404, 405})
    for i in range(20):
        seg = "".join(rng.choice("abcdefghijklmnopqrstuvwxyz0123456789-_.~") for _ in range(rng.randrange(1, 30)))
        add("unknown-path", "GET /v1/" + seg, request(b"GET", b"/v1/" + seg.encode() + b"/zz"), status={404})

    # --- malformed request lines and headers (a 4xx problem, or a close where no request line exists)
    malformed = [
        (b"\r\n\r\n", True), (b"\r\n", True), (b"GET\r\n\r\n", True), (b"GET /v1/health\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1 extra\r\nHost: x\r\n\r\n", True), (b"GET  /v1/health  HTTP/1.1\r\nHost: x\r\n\r\n", True),
        (b"GET /v1/health HTTP/9.9\r\nHost: x\r\n\r\n", True), (b"GET /v1/health HTTP/1\r\nHost: x\r\n\r\n", True),
        (b"get /v1/health HTTP/1.1\r\nHost: x\r\n\r\n", True), (b"FOO /v1/health HTTP/1.1\r\nHost: x\r\n\r\n", True),
        (b"G\x00T /v1/health HTTP/1.1\r\nHost: x\r\n\r\n", True), (b"\xff\xfe\xfd\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\nHost: x\n\n", True), (b"GET /v1/health HTTP/1.1\rHost: x\r\r", True),
        (b"GET v1/health HTTP/1.1\r\nHost: x\r\n\r\n", True), (b"GET * HTTP/1.1\r\nHost: x\r\n\r\n", True),
        (b"GET http://127.0.0.1/v1/health HTTP/1.1\r\nHost: x\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nHost x\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\n: empty-name\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nHost: x\r\n folded continuation\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nX\x00Y: 1\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nX-\xff\xfe: 1\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nContent-Length: -1\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health HTTP/1.1\r\nContent-Length: abc\r\nConnection: close\r\n\r\n", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Length: 2\r\nContent-Length: 9999999999\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Length: 99999999999999999999999\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Length: 0x10\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Length: 2 \r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n2\r\n{}\r\n0\r\n\r\n", True),
        (b"POST /v1/jobs HTTP/1.1\r\nTransfer-Encoding: chunked\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Encoding: gzip\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Type: text/plain\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 0\r\nConnection: close\r\n\r\n", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 5\r\nConnection: close\r\n\r\n\xff\xfe\x00\x01\x02", True),
        (b"POST /v1/studies HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 4\r\nConnection: close\r\n\r\nnull", True),
        (b"POST /v1/studies HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 2\r\nConnection: close\r\n\r\n[]", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 3\r\nConnection: close\r\n\r\n\"x\"", True),
        (b"POST /v1/jobs HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 7\r\nConnection: close\r\n\r\n{\"a\":1", True),
        (b"GET /v1/health HTTP/1.0\r\n\r\n", True), (b"GET /v1/health HTTP/1.1\r\n\r\n", True),
        (b"GET /v1/health?%%%%=%%% HTTP/1.1\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health?a=1&&&=&=b&a HTTP/1.1\r\nConnection: close\r\n\r\n", True),
        (b"GET /%zz%4 HTTP/1.1\r\nConnection: close\r\n\r\n", True),
        (b"GET /v1/health#frag HTTP/1.1\r\nConnection: close\r\n\r\n", True),
    ]
    for raw, close_ok in malformed:
        add("malformed", raw[:60].decode("latin-1"), raw, any=True, close_ok=close_ok)
    for i in range(10):  # random binary garbage
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))) + b"\r\n\r\n"
        add("malformed", "random garbage %d" % i, junk, any=True, close_ok=True)
    # a request whose declared body never fully comes: a slow client, closed after the read time-out
    add("malformed", "POST with a short body", b"POST /v1/jobs HTTP/1.1\r\nContent-Type: application/json\r\n"
        b"Content-Length: 100\r\nConnection: close\r\n\r\n{}", any=True, close_ok=True)

    # --- oversized request lines and headers
    for n in (8192, 9000, 20000, 100000, 1 << 20):
        add("oversized", "URI of %d bytes" % n, request(b"GET", b"/v1/jobs?x=" + b"a" * n), any=True, close_ok=True, early=True)
    for n in (8192, 20000, 100000, 1 << 20):
        add("oversized", "header value of %d bytes" % n, request(b"GET", b"/v1/health", [(b"X-Big", b"b" * n)]),
            any=True, close_ok=True, early=True)
    add("oversized", "header name of 100000 bytes", request(b"GET", b"/v1/health", [(b"X" * 100000, b"1")]),
        any=True, close_ok=True, early=True)
    for n in (100, 1000, 10000):
        hs = [(b"X-H%d" % i, b"v") for i in range(n)]
        add("oversized", "%d headers" % n, request(b"GET", b"/v1/health", hs), any=True, close_ok=True, early=True)
    add("oversized", "10000 Cookie headers", request(b"GET", b"/v1/health", [(b"Cookie", b"a=b")] * 10000),
        any=True, close_ok=True, early=True)
    add("oversized", "Content-Length 5 MiB, body not sent",
        request(b"POST", b"/v1/jobs", [(b"Content-Type", b"application/json")], content_length=5 << 20),
        status={413}, early=True)
    add("oversized", "Content-Length 2^63", request(b"POST", b"/v1/jobs", [(b"Content-Type", b"application/json")],
                                                    content_length=1 << 63), status={413}, early=True)

    # --- deep JSON
    for depth in (1000, 100000):
        for kind in ("array", "object"):
            add("deep-json", "POST /v1/jobs %s %d deep" % (kind, depth), request(b"POST", b"/v1/jobs", body=nested(depth, kind=kind)),
                status={400, 422})
            add("deep-json", "POST /v1/studies %s %d deep" % (kind, depth),
                request(b"POST", b"/v1/studies", body=nested(depth, kind=kind)), status={400, 422})
        add("deep-json", "POST /v1/jobs unbalanced %d deep" % depth, request(b"POST", b"/v1/jobs", body=b"[" * depth),
            status={400, 422})
        add("deep-json", "POST /v1/studies unbalanced %d deep" % depth, request(b"POST", b"/v1/studies", body=b"{\"a\":" * depth),
            status={400, 422})
        base = json_text({"name": "deep", "base": spec, "sweep": {"/grid/dx": "@@"}})
        add("deep-json", "study sweep value nested %d deep" % depth,
            request(b"POST", b"/v1/studies", body=base.replace(b'"@@"', b"[" + nested(depth) + b"]")), status={400, 422})
        add("deep-json", "study base nested %d deep" % depth,
            request(b"POST", b"/v1/studies", body=json_text({"base": "@@", "sweep": {}}).replace(b'"@@"', nested(depth, kind="object"))),
            status={400, 422})
        add("deep-json", "spec key nested %d deep" % depth,
            request(b"POST", b"/v1/jobs", body=json_text(dict(spec, grid="@@")).replace(b'"@@"', nested(depth, kind="object"))),
            status={400, 422})
    for depth in (63, 64, 65, 66):  # around the documented limit
        add("deep-json", "POST /v1/jobs array %d deep" % depth, request(b"POST", b"/v1/jobs", body=nested(depth)), status={400, 422})

    # --- amplifying studies
    def study_with(**kw):
        s = {"name": "amplify", "base": spec, "sweep": {"/grid/dx": [1.0]}}
        s.update(kw)
        return s
    add("amplify", "description of 1 MiB", request(b"POST", b"/v1/studies", body=json_text(study_with(description="d" * (1 << 20)))),
        status={413, 422})
    add("amplify", "description of 3.9 MiB", request(b"POST", b"/v1/studies", body=json_text(study_with(description="d" * (3900 << 10)))),
        status={413, 422})
    add("amplify", "description of 4097 bytes", request(b"POST", b"/v1/studies", body=json_text(study_with(description="d" * 4097))),
        status={422})
    add("amplify", "name of 257 bytes", request(b"POST", b"/v1/studies", body=json_text(study_with(name="n" * 257))), status={422})
    add("amplify", "description of 4096 bytes (within the limit)",
        request(b"POST", b"/v1/studies", body=json_text(study_with(description="d" * 4096))), status={202})
    add("amplify", "description of 5 MiB (sent)", request(b"POST", b"/v1/studies", body=json_text(study_with(description="d" * (5 << 20)))),
        status={413}, early=True)
    add("amplify", "spec description of 1 MiB", request(b"POST", b"/v1/jobs", body=json_text(dict(spec, description="d" * (1 << 20)))),
        any=True)
    add("amplify", "sweep of 10001 values", request(b"POST", b"/v1/studies",
                                                   body=json_text(study_with(sweep={"/grid/dx": [1.0] * 10001}))), status={413, 422})
    add("amplify", "sweep of 100000 values", request(b"POST", b"/v1/studies",
                                                    body=json_text(study_with(sweep={"/grid/dx": [1.0] * 100000}))), status={413, 422})
    add("amplify", "sweep of 1,000,000 values (3 MB)", request(b"POST", b"/v1/studies",
                                                              body=json_text(study_with(sweep={"/grid/dx": [1] * 1000000}))),
        status={413, 422})
    add("amplify", "product 200 x 200", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/grid/dx": [1.0] * 200, "/material/E": [1] * 200}))), status={413, 422})
    add("amplify", "product 101 x 100", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/grid/dx": [1.0] * 101, "/material/E": [1] * 100}))), status={413, 422})
    add("amplify", "product of 40 keys x 10 values (10^40)", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/displacement/params/p%d" % i: list(range(10)) for i in range(40)}))), status={413, 422})
    add("amplify", "product of 64 keys x 2^20 values overflow", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/displacement/params/p%d" % i: [0, 1, 2, 3] for i in range(64)}))), status={413, 422})
    add("amplify", "zip of 20000 and 19999 values", request(b"POST", b"/v1/studies", body=json_text(study_with(
        mode="zip", sweep={"/grid/dx": [1.0] * 20000, "/material/E": [1] * 19999}))), status={413, 422})
    add("amplify", "zip of 2 x 10001 values", request(b"POST", b"/v1/studies", body=json_text(study_with(
        mode="zip", sweep={"/grid/dx": [1.0] * 10001, "/material/E": [1] * 10001}))), status={413, 422})
    add("amplify", "5000 sweep keys", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/displacement/params/k%d" % i: [1] for i in range(5000)}))), any=True)
    add("amplify", "sweep value of 1 MiB string", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/name": ["x" * (1 << 20)]}))), any=True)
    add("amplify", "sweep of 2000 invalid values", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/grid/dx": [-1.0 - i for i in range(2000)]}))), status={422})
    add("amplify", "sweep key pointer 100000 tokens", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/a" * 100000: [1]}))), status={400, 422})
    add("amplify", "sweep key /pd_region/min/-", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/pd_region/min/-": [1]}))), status={400, 422})
    add("amplify", "sweep key /pd_region/min/01", request(b"POST", b"/v1/studies", body=json_text(study_with(
        sweep={"/pd_region/min/01": [1], "/pd_region/max/1": [30]}))), any=True)
    # A sweep key with a large array index grew the array to that size in every point (1e6: ~700 MB
    # and minutes of CPU, no answer; 99999999999: allocation-size-too-big under ASan): now refused.
    for index in (1000000, 99999999999):
        add("amplify", "sweep key /pd_region/min/%d" % index, request(b"POST", b"/v1/studies", body=json_text(study_with(
            sweep={"/pd_region/min/%d" % index: [1]}))), status={400, 422})
    # A 10,000-point study (the documented limit, a 200 KB body) is answered within ANSWER_S.
    add("amplify", "zip of 10000 equal values (the limit)", request(b"POST", b"/v1/studies", body=json_text(study_with(
        name="limit", mode="zip", sweep={"/grid/dx": [1.0] * 10000}))), status={202})
    add("amplify", "1 MiB array of numbers as a spec", request(b"POST", b"/v1/jobs", body=json_text([0] * 500000)), status={400, 422})
    add("amplify", "spec with 100000 keys", request(b"POST", b"/v1/jobs", body=json_text(dict(spec, **{"k%d" % i: i for i in range(100000)}))),
        status={400, 422})
    add("amplify", "number with 1 MB of digits", request(b"POST", b"/v1/jobs",
                                                        body=json_text(dict(spec, horizon="@@")).replace(b'"@@"', b"1" * (1 << 20))),
        status={400, 422})
    add("amplify", "exponent 1e999999", request(b"POST", b"/v1/jobs", body=json_text(dict(spec, horizon="@@")).replace(b'"@@"', b"1e999999")),
        status={400, 422})

    # --- generated cases, up to count
    def gen_utf8_path():
        method, template = rng.choice(PATH_TEMPLATES)
        frag = rand_bad_utf8(rng, rng.random() < 0.6)
        body = b"{}" if method == b"POST" and rng.random() < 0.5 else None
        return ("utf8-path", (method + b" " + fill(template, frag)).decode("latin-1"),
                request(method, fill(template, frag), body=body), {"4xx": True})

    def gen_utf8_query():
        method, template = rng.choice(QUERY_TEMPLATES)
        frag = rand_bad_utf8(rng, rng.random() < 0.6)
        body = b"{}" if method == b"POST" else None
        return ("utf8-query", (method + b" " + fill(template, frag)).decode("latin-1"),
                request(method, fill(template, frag), body=body), {"4xx": True})

    def gen_control_path():
        method, template = rng.choice(PATH_TEMPLATES)
        frag = rng.choice(CONTROL_PCT + CONTROL_RAW) + rng.choice([b"", b"x", b"j1"])
        return ("control-path", (method + b" " + fill(template, frag)).decode("latin-1"),
                request(method, fill(template, frag)), {"4xx": True})

    def gen_control_query():
        method, template = rng.choice(QUERY_TEMPLATES)
        frag = rng.choice(CONTROL_PCT + CONTROL_RAW)
        body = b"{}" if method == b"POST" else None
        # control bytes in query values are allowed text: any non-5xx answer
        return ("control-query", (method + b" " + fill(template, frag)).decode("latin-1"),
                request(method, fill(template, frag), body=body), {"any": True})

    def gen_header(cat):
        target = rng.choice(GET_TARGETS)
        if cat == "utf8-header":
            value = b"x" + rand_bad_utf8(rng, False) + rng.choice([b"", b"y", b"\xff"])
        else:
            value = b"a" + rng.choice(CONTROL_RAW + [b"\x00\x00", b"\x1b]0;title\x07", b"\x7f\x7f"]) + b"b"
        hs = [(rng.choice(HEADER_NAMES), value)]
        if rng.random() < 0.3:
            hs.append((b"Content-Type", b"application/json" + value))
        method, body = b"GET", None
        if rng.random() < 0.3:
            method, target, body = b"POST", rng.choice([b"/v1/jobs", b"/v1/studies"]), b"{}"
        return (cat, "%s %s %r" % (method.decode(), target.decode(), hs[0]), request(method, target, hs, body=body), {"any": True})

    string_paths = [["name"], ["description"], ["scene"], ["pd_model", "type"], ["displacement", "u", 0]]

    def bad_json_string():
        """Raw invalid UTF-8 bytes or JSON escapes of lone surrogates."""
        if rng.random() < 0.7:
            return rand_bad_utf8(rng, False), True
        return rng.choice([b"\\ud800", b"\\udfff", b"x\\ud800y", b"\\ud800\\u0041", b"\\udc00\\ud800", b"\\ud83d",
                           b"\\uDBFF\\uDBFF"]), True

    def gen_json_job():
        raw, _ = bad_json_string()
        if rng.random() < 0.2:  # in a key name
            body = json_text(dict(spec, **{"@@K@@": 1})).replace(b'"@@K@@"', b'"k' + raw + b'"')
        else:
            body = with_raw_string(spec, rng.choice(string_paths), raw)
        return ("utf8-json-job", "POST /v1/jobs with %r" % raw, request(b"POST", b"/v1/jobs", body=body), {"status": {400, 422}})

    def gen_json_study():
        raw, _ = bad_json_string()
        s = {"name": "n", "description": "d", "base": spec, "sweep": {"/grid/dx": [1.0]}}
        where = rng.randrange(5)
        if where == 0:
            body = with_raw_string(s, ["name"], raw)
        elif where == 1:
            body = with_raw_string(s, ["description"], raw)
        elif where == 2:
            body = json_text(dict(s, sweep={"@@K@@": [1.0]})).replace(b'"@@K@@"', b'"/grid/dx' + raw + b'"')
        elif where == 3:
            body = json_text(dict(s, sweep={"/name": ["@@V@@"]})).replace(b'"@@V@@"', b'"' + raw + b'"')
        else:
            body = with_raw_string(s, ["base", "description"], raw)
        return ("utf8-json-study", "POST /v1/studies with %r at %d" % (raw, where), request(b"POST", b"/v1/studies", body=body),
                {"status": {400, 422}})

    generators = [(gen_utf8_path, 3), (gen_utf8_query, 3), (gen_control_path, 2), (gen_control_query, 1),
                  (lambda: gen_header("utf8-header"), 2), (lambda: gen_header("control-header"), 2),
                  (gen_json_job, 2), (gen_json_study, 2)]
    weighted = [g for g, w in generators for _ in range(w)]
    fixed = len(cases)
    target_generated = max(len(generators) * 10, count - fixed - SLOWLORIS_SOCKETS - IDLE_SOCKETS)
    for _ in range(target_generated):
        cases.append(rng.choice(weighted)())
    return cases


# ---------------------------------------------------------------------------------------------
# Checking one case


def check(case, port):
    cat, what, raw, expect = case
    head_only = raw.startswith(b"HEAD ")
    try:
        ans, elapsed = exchange(port, raw, head_only=head_only, early_answer=expect.get("early", False))
    except socket.timeout as e:
        return "timeout", str(e), None
    except (OSError, ValueError) as e:
        return "no_answer", repr(e), None
    if ans is None:
        if expect.get("close_ok"):
            return "ok", "closed", None
        return "closed", "the server closed the connection without an answer", None
    if elapsed > ANSWER_S:
        return "slow", "answered after %.2f s" % elapsed, ans
    if ans.status >= 500 and not (ans.status == 503 and b"Store" in ans.body):
        return "5xx", "%d %r" % (ans.status, ans.body[:300]), ans
    if ans.status == 503:
        return "ok", "503 store unavailable", ans
    if 400 <= ans.status < 500 and not head_only:
        why = problem_json_ok(ans)
        if why:
            return "not_problem", "%d: %s" % (ans.status, why), ans
    if "status" in expect and ans.status not in expect["status"]:
        return "wrong_status", "%d (expected %s): %r" % (ans.status, sorted(expect["status"]), ans.body[:200]), ans
    if expect.get("4xx") and not 400 <= ans.status < 500:
        return "wrong_status", "%d (expected a 4xx): %r" % (ans.status, ans.body[:200]), ans
    if expect.get("allow") and not ans.headers.get("allow"):
        return "no_allow", "405 without an Allow header", ans
    return "ok", "", ans


def within_limits(port, spec):
    """A 1,000-point study (within the documented limits: accepted), its points, report and cancel."""
    out = []
    body = json_text({"name": "within limits", "base": spec, "mode": "zip", "sweep": {"/grid/dx": [1.0] * 1000}})
    outcome, why, ans = check(("amplify", "", request(b"POST", b"/v1/studies", body=body), {"status": {202}}), port)
    out.append((outcome, "POST /v1/studies of 1000 points", why))
    if VERBOSE:
        print("%-8s amplify         %-5s %6.3fs POST /v1/studies of 1000 points" % (outcome, ans.status if ans else "-",
                                                                               ans.elapsed if ans else -1))
    if outcome != "ok":
        return out
    sid = json.loads(ans.body.decode("utf-8"))["id"].encode("ascii")
    for method, target, ok in ((b"GET", b"/v1/studies/" + sid, {200}), (b"GET", b"/v1/studies/" + sid + b"?limit=10000", {200}),
                               (b"GET", b"/v1/studies/" + sid + b"?offset=999999999999999999999", {400}),
                               (b"GET", b"/v1/studies/" + sid + b"?limit=10001", {400}),
                               (b"GET", b"/v1/studies/" + sid + b"?offset=-1", {400}),
                               (b"GET", b"/v1/studies/" + sid + b"/report", {200}),
                               (b"GET", b"/v1/studies/" + sid + b"/report?format=csv", {200}),
                               (b"GET", b"/v1/studies/" + sid + b"/snapshot", {200, 404}),
                               (b"POST", b"/v1/studies/" + sid + b"/cancel", {200}),
                               (b"POST", b"/v1/studies/" + sid + b"/retry", {200, 409})):
        outcome, why, ans = check(("amplify", "", request(method, target), {"status": ok}), port)
        out.append((outcome, (method + b" " + target).decode(), why))
        if VERBOSE:
            print("%-8s amplify         %-5s %6.3fs %s" % (outcome, ans.status if ans else "-", ans.elapsed if ans else -1,
                                                         (method + b" " + target).decode()))
    return out


# ---------------------------------------------------------------------------------------------
# Background load: health probe, slow-loris, idle keep-alive


class HealthProbe(threading.Thread):
    def __init__(self, port):
        super().__init__(daemon=True)
        self.port, self.stop_event = port, threading.Event()
        self.count, self.max_s, self.total_s, self.failures = 0, 0.0, 0.0, []
        self.statuses = collections.Counter()

    def run(self):
        raw = request(b"GET", b"/v1/health")
        while not self.stop_event.is_set():
            t0 = time.monotonic()
            try:
                ans, elapsed = exchange(self.port, raw)
                why = None
                if ans is None:
                    why = "closed without an answer"
                elif ans.status == 200:
                    try:
                        if json.loads(ans.body.decode("utf-8")).get("status") != "ok":
                            why = "200 without status ok: %r" % ans.body[:200]
                    except ValueError:
                        why = "200 with a body that is not JSON: %r" % ans.body[:200]
                elif ans.status == 503:
                    if b"degraded" not in ans.body:
                        why = "503 without a degraded body: %r" % ans.body[:200]
                else:
                    why = "status %d: %r" % (ans.status, ans.body[:200])
                if ans is not None:
                    self.statuses[ans.status] += 1
            except (OSError, ValueError) as e:
                elapsed, why = time.monotonic() - t0, "no answer: %r" % e
            self.count += 1
            self.max_s = max(self.max_s, elapsed)
            self.total_s += elapsed
            if elapsed > ANSWER_S and why is None:
                why = "answered after %.2f s" % elapsed
            if why:
                self.failures.append("probe %d at +%.1f s: %s" % (self.count, time.monotonic() - START, why))
            self.stop_event.wait(max(0.0, HEALTH_EVERY_S - (time.monotonic() - t0)))


def hold_until_closed(socks, bound_s, trickle=None):
    """Waits until the server closes every socket (recv gives EOF/reset, possibly after an answer).
    trickle: {sock: [bytes, ...]} sent one piece per second while the socket stays open.
    Returns {sock: seconds until closed, or None if still open after bound_s}."""
    t0 = time.monotonic()
    closed, last_send = {}, t0
    open_socks = list(socks)
    while open_socks and time.monotonic() - t0 < bound_s:
        if trickle and time.monotonic() - last_send >= 1.0:
            last_send = time.monotonic()
            for s in open_socks:
                pieces = trickle.get(s)
                if pieces:
                    try:
                        s.send(pieces.pop(0))
                    except OSError:
                        pass
        r, _, _ = select.select(open_socks, [], [], 0.1)
        for s in r:
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            if not data:
                closed[s] = time.monotonic() - t0
                open_socks.remove(s)
    for s in open_socks:
        closed[s] = None
    return closed


PARTIAL = [b"GET /v1/hea", b"GET /v1/health HTTP/1.1\r\nHost: x\r\n", b"POST /v1/jobs HTTP/1.1\r\nContent-Length: 10",
           b"G", b"GET /v1/health HTTP/1.1\r\nX-Slow: aaaa", b"POST /v1/studies HTTP/1.1\r\nContent-Length: 100\r\n\r\n{\"a\":"]


class SlowClients(threading.Thread):
    """Waves of slow-loris and idle keep-alive connections, held while the other requests run."""

    def __init__(self, port, rng, min_waves):
        super().__init__(daemon=True)
        self.port, self.rng, self.min_waves = port, rng, min_waves
        self.stop_event = threading.Event()  # set when the other requests are done
        self.results = collections.defaultdict(collections.Counter)
        self.failures, self.max_close = [], collections.defaultdict(float)

    def run(self):
        wave = 0
        while wave < self.min_waves or not self.stop_event.is_set():
            wave += 1
            try:
                self.one_wave(wave)
            except OSError as e:
                self.results["slowloris"]["error"] += 1
                self.failures.append(("slowloris", "wave %d" % wave, "error", repr(e)))

    def one_wave(self, wave):
        slow, trickle, kinds = [], {}, {}
        for i in range(SLOWLORIS_SOCKETS):
            s = socket.create_connection(("127.0.0.1", self.port), timeout=ANSWER_S)
            partial = self.rng.choice(PARTIAL)
            s.sendall(partial)
            if i % 5 == 0:  # trickles two more bytes, a second apart, then stops
                trickle[s] = [b"a", b"b"]
            kinds[s] = partial
            slow.append(s)
        idle = []
        for i in range(IDLE_SOCKETS):
            s = socket.create_connection(("127.0.0.1", self.port), timeout=ANSWER_S)
            s.sendall(b"GET /v1/health HTTP/1.1\r\nHost: x\r\nConnection: keep-alive\r\n\r\n")
            ans = read_answer(s, time.monotonic() + ANSWER_S)
            if ans is None or ans[0] != 200:
                self.results["idle-keepalive"]["no_answer"] += 1
                self.failures.append(("idle-keepalive", "wave %d socket %d" % (wave, i), "no_answer", repr(ans)[:200]))
                s.close()
                continue
            idle.append(s)
        # read time-out 2 s per read (a trickled byte restarts it): closed after at most ~2 + 2 + 2 s
        closed = hold_until_closed(slow + idle, CLOSE_BOUND_S, trickle)
        for s, t in closed.items():
            cat = "slowloris" if s in kinds else "idle-keepalive"
            if t is None:
                self.results[cat]["not_closed"] += 1
                self.failures.append((cat, "wave %d %r" % (wave, kinds.get(s, b"keep-alive")), "not_closed",
                                      "still open after %.0f s" % CLOSE_BOUND_S))
            else:
                self.results[cat]["ok"] += 1
                self.max_close[cat] = max(self.max_close[cat], t)
            s.close()


# ---------------------------------------------------------------------------------------------


def start_server(ccmpd, work):
    port_file = os.path.join(work, "port")
    log_path = os.path.join(work, "server.log")
    log = open(log_path, "wb")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([ccmpd, "serve", "--port", "0", "--bind", "127.0.0.1", "--port-file", port_file,
                             "--data", os.path.join(work, "data"), "--workers", "2",
                             "--http-read-timeout", str(READ_TIMEOUT_S), "--keep-alive-timeout", str(KEEP_ALIVE_S)],
                            stdout=log, stderr=log, env=env)
    for _ in range(600):
        if os.path.exists(port_file) and open(port_file).read().strip():
            return proc, int(open(port_file).read().strip()), log_path
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    sys.exit("the server did not start: " + open(log_path, "rb").read().decode("utf-8", "replace"))


def show(text):
    """Printable ASCII of a text that may hold control bytes (\r, \n, \x00, ...)."""
    return ascii(text)[1:-1]


START = time.monotonic()
VERBOSE = os.environ.get("CCMPD_REQUESTS_VERBOSE") == "1"       # one line per request
KNOWN_BUGS = os.environ.get("CCMPD_REQUESTS_KNOWN_BUGS") == "1"  # also the cases of open server bugs


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    ccmpd, source = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    count = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    rng = random.Random(SEED)
    spec = json.load(open(os.path.join(source, "jobs", "bar1d", "case_e.json"), encoding="utf-8"))
    openapi = json.load(open(os.path.join(source, "schemas", "openapi.json"), encoding="utf-8"))
    cases = build_cases(spec, openapi, count, rng)
    order = list(range(len(cases)))
    random.Random(SEED + 1).shuffle(order)

    results = collections.defaultdict(collections.Counter)
    failures = []
    with tempfile.TemporaryDirectory(prefix="ccmpd-requests-") as work:
        server, port, log_path = start_server(ccmpd, work)
        health = HealthProbe(port)
        slow = SlowClients(port, random.Random(SEED + 2), min_waves=2)
        try:
            health.start()
            slow.start()
            with concurrent.futures.ThreadPoolExecutor(max_workers=CONCURRENCY) as pool:
                futures = {pool.submit(check, cases[i], port): cases[i] for i in order}
                for fut in concurrent.futures.as_completed(futures):
                    cat, what, raw, expect = futures[fut]
                    outcome, why, ans = fut.result()
                    if VERBOSE:
                        print("%-8s %-15s %-5s %6.3fs %s | %s" % (outcome, cat, ans.status if ans else "-", ans.elapsed if ans else -1,
                                                                  show(what[:100]), show(why[:100])))
                    results[cat][outcome] += 1
                    if outcome != "ok":
                        failures.append((cat, what, outcome, why))
            slow.stop_event.set()
            slow.join(timeout=120)
            if slow.is_alive():
                failures.append(("slowloris", "-", "hang", "the slow-client waves did not finish"))
            # a study within the point limit (1,000 points, all one spec: one job), read back and cancelled
            for outcome, what, why in within_limits(port, spec):
                results["amplify"][outcome] += 1
                if outcome != "ok":
                    failures.append(("amplify", what, outcome, why))
            # the stored listings must still be valid UTF-8 JSON
            for target in (b"/v1/jobs?limit=500", b"/v1/studies"):
                outcome, why, ans = check(("listing", target.decode(), request(b"GET", target), {"status": {200}}), port)
                if outcome == "ok":
                    try:
                        json.loads(ans.body.decode("utf-8"))
                    except ValueError as e:
                        outcome, why = "bad_body", repr(e)
                results["listing"][outcome] += 1
                if outcome != "ok":
                    failures.append(("listing", target.decode(), outcome, why))
            time.sleep(0.5)
            health.stop_event.set()
            health.join(timeout=10)
            alive = server.poll() is None
            exit_code = server.returncode
        finally:
            health.stop_event.set()
            if server.poll() is None:
                server.send_signal(signal.SIGTERM)
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
                failures.append(("server", "-", "hang", "did not stop within 30 s of SIGTERM"))
        if not alive:
            failures.append(("server", "-", "crash", "the server exited during the run (exit %s)" % exit_code))
        elif server.returncode not in (0, -signal.SIGTERM, -signal.SIGKILL):  # SIGKILL: the hang above
            failures.append(("server", "-", "exit", "exit %d after SIGTERM" % server.returncode))
        log = open(log_path, "rb").read()
        for mark in SANITIZER_MARKS:
            if mark in log:
                at = log.index(mark)
                failures.append(("server", "-", "sanitizer", log[max(0, at - 200):at + 1500].decode("utf-8", "replace")))
        for line in log.decode("utf-8", "replace").splitlines():
            if line.startswith("ccmpd: serve: 5"):
                failures.append(("server", "-", "stderr_5xx", line[:300]))

    for cat, c in slow.results.items():
        results[cat].update(c)
    failures += slow.failures
    for f in health.failures:
        failures.append(("health", "-", "probe", f))

    print("%-16s %6s %6s %8s  %s" % ("category", "sent", "ok", "failures", "outcomes"))
    total = collections.Counter()
    for cat in sorted(results):
        c = results[cat]
        sent = sum(c.values())
        bad = sent - c["ok"]
        total["sent"] += sent
        total["ok"] += c["ok"]
        extra = " ".join("%s=%d" % kv for kv in sorted(c.items()) if kv[0] != "ok")
        print("%-16s %6d %6d %8d  %s" % (cat, sent, c["ok"], bad, extra))
    print("%-16s %6d %6d %8d" % ("total", total["sent"], total["ok"], total["sent"] - total["ok"]))
    for cat, t in sorted(slow.max_close.items()):
        print("%s: longest time until the server closed a connection %.2f s (bound %.0f s)" % (cat, t, CLOSE_BOUND_S))
    print("health: %d probes, max latency %.3f s, mean %.3f s, statuses %s, failures %d"
          % (health.count, health.max_s, health.total_s / max(1, health.count), dict(health.statuses), len(health.failures)))
    print("server: %s; run time %.1f s" % ("alive until stopped" if alive else "DIED", time.monotonic() - START))
    failures.sort(key=lambda f: f[0] not in ("server", "health"))  # crashes and health first
    for f in failures[:60]:
        print("FAIL", " | ".join(show(str(x)) for x in f))
    if len(failures) > 60:
        print("... and %d more failures" % (len(failures) - 60))
    if total["sent"] < count:
        print("FAIL only %d requests sent, fewer than %d" % (total["sent"], count))
        return 1
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
