#!/usr/bin/env python3
"""Honest retries: kill -9 job children at random moments during a 100-point study, and fill the
disk under a study, then free it and rerun the failed points.

Usage: kill9_children.py CCMPD_BINARY [SEED]

Part 1 (always): `ccmpd serve --workers 2 --max-attempts 4` runs a 100-point bar1d study while
this script sends SIGKILL to running `ccmpd run` children at random moments (each job at most
twice, so that no job can run out of attempts). Checked: 100/100 points succeed; each job has
exactly one result and one succeeded attempt (none ran twice to the end); every killed attempt is
recorded as killed by signal 9 and was retried; each stored e_r, sum_F and sum_abs_F equals a
direct `ccmpd run` of the job's resolved spec to the last bit.

Part 2 (needs `mount -t tmpfs`, else skipped with a message): the data directory lies on a 24 MiB
tmpfs; a filler file leaves too little room for the results, a 12-point study is submitted, the
jobs fail with ENOSPC named in their reason after their attempts, `/v1/health` answers 503
degraded or stays 200 depending on whether SQLite can still write; the server is stopped, the
filler removed, and `ccmpd study STUDY --retry-failed` completes the study: 12/12, only the failed
points rerun.
"""
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
t_start = time.monotonic()
import urllib.request
import urllib.error

if len(sys.argv) not in (2, 3):
    print(__doc__)
    sys.exit(2)
CCMPD = os.path.realpath(sys.argv[1])
rng = random.Random(int(sys.argv[2]) if len(sys.argv) == 3 else 20261219)
failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        failures.append(what)


def get(url, timeout=10):
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def post(url, doc, timeout=30):
    req = urllib.request.Request(url, data=json.dumps(doc).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read() or b"null"), dict(r.getheaders())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null"), dict(e.headers)


def start_server(data, log, *extra):
    port_file = os.path.join(os.path.dirname(data), "port." + str(time.monotonic_ns()))
    p = subprocess.Popen([CCMPD, "serve", "--port", "0", "--port-file", port_file, "--data", data,
                          "--workers", "2", "--lease-seconds", "5", *extra],
                         stdout=log, stderr=subprocess.STDOUT)
    for _ in range(200):
        if os.path.exists(port_file) and open(port_file).read().strip():
            return p, "http://127.0.0.1:%s" % open(port_file).read().strip()
        if p.poll() is not None:
            break
        time.sleep(0.05)
    print("FAIL: the server did not start")
    sys.exit(1)


def stop_server(p):
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(30)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def children(data):
    """(pid, job id, attempt) of the `ccmpd run` children working under data/work."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            args = open("/proc/%s/cmdline" % pid, "rb").read().split(b"\0")
        except OSError:
            continue
        if len(args) > 2 and args[1] == b"run" and args[2].startswith(os.path.join(data, "work").encode()):
            m = re.search(rb"/j(\d+)\.a(\d+)/", args[2])
            if m:
                found.append((int(pid), int(m.group(1)), int(m.group(2))))
    return found


def sqlite(db, query):
    out = subprocess.run(["sqlite3", db, query], check=True, capture_output=True, text=True).stdout
    return [line.split("|") for line in out.strip().splitlines()]


def base_spec(dx):
    return {"scene": "bar1d", "grid": {"length": 30, "dx": dx}, "horizon": 3,
            "pd_region": {"min": [10], "max": [20]}, "material": {"E": 1},
            "pd_model": {"type": "bond_based", "alpha": 1},
            "displacement": {"u": ["x < X1 ? a*x : (x < X2 ? a/(3*X1^2)*x^3 + 2*a/3*X1 : a*(X2/X1)^2*(x-X2) + a/(3*X1^2)*(X2^3+2*X1^3))"],
                             "params": {"a": 0.0001, "X1": 17, "X2": 24}}}


work = tempfile.mkdtemp(prefix="ccmpd-kill9c-")
try:
    # --- part 1: random kill -9 of children
    data = os.path.join(work, "data")
    log = open(os.path.join(work, "server.log"), "w")
    server, url = start_server(data, log, "--max-attempts", "4", "--retry-backoff", "0.05")
    # 100 points at fine resolutions: each child runs a few tenths of a second.
    dxs = [round(0.003 + 0.00001 * i, 6) for i in range(100)]
    status, doc, headers = post(url + "/v1/studies", {"name": "kill9-children", "base": base_spec(0.003),
                                                     "mode": "product", "sweep": {"/grid/dx": dxs}})
    check(status == 202 and doc.get("points") == 100, "100-point study submitted (%d)" % status)
    study_ref = doc["id"]  # "s<n>"
    study = int(study_ref.lstrip("s"))
    # The victims, drawn beforehand: 40 of the 100 points are killed once, 10 of those twice, each
    # kill at a random moment after its child is seen (the child lives a few tenths of a second).
    victims = {}
    for k, i in enumerate(rng.sample(range(100), 40)):
        victims[i] = 2 if k < 10 else 1
    point_job = {}
    kills = {}  # job id -> kills sent
    t_end = time.monotonic() + 600
    while time.monotonic() < t_end:
        st, d = get("%s/v1/studies/%s?limit=100" % (url, study_ref))
        if st == 200 and d.get("done"):
            break
        for p in d.get("points", []):
            point_job[int(p["job"].lstrip("j"))] = p["point"]
        for pid, job, attempt in children(data):
            point = point_job.get(job)
            if point is None or kills.get(job, 0) >= victims.get(point, 0):
                continue
            time.sleep(rng.uniform(0, 0.1))
            try:
                os.kill(pid, signal.SIGKILL)
                kills[job] = kills.get(job, 0) + 1
            except ProcessLookupError:
                pass
        time.sleep(0.01)
    st, d = get("%s/v1/studies/%s?limit=1" % (url, study_ref))
    sent = sum(kills.values())
    check(d.get("counts", {}).get("succeeded") == 100,
          "100/100 points succeeded after %d kills sent to %d jobs (counts %s)" % (sent, len(kills), d.get("counts")))
    stop_server(server)
    db = os.path.join(data, "ccmpd.sqlite")
    jobs = [int(r[0]) for r in sqlite(db, "SELECT job_id FROM study_points WHERE study_id = %d" % study)]
    results = sqlite(db, "SELECT job_id, count(*) FROM results GROUP BY job_id")
    check(len(jobs) == 100 and len(results) == 100 and all(r[1] == "1" for r in results),
          "one result per job (%d jobs, %d with results)" % (len(jobs), len(results)))
    succeeded = sqlite(db, "SELECT job_id, count(*) FROM attempts WHERE outcome = 'succeeded' GROUP BY job_id")
    check(len(succeeded) == 100 and all(r[1] == "1" for r in succeeded), "one succeeded attempt per job")
    killed = sqlite(db, "SELECT job_id, detail FROM attempts WHERE outcome != 'succeeded'")
    by_signal = [k for k in killed if "signal 9" in k[1]]
    check(len(killed) >= 20 and len(by_signal) == len(killed),
          "%d killed attempts, %d recorded as killed by signal 9" % (len(killed), len(by_signal)))
    check(len(killed) <= sent, "no attempt failed without a kill (%d failed, %d kills sent)" % (len(killed), sent))
    retried = {int(k[0]) for k in killed}
    check(retried <= set(jobs), "every killed job belongs to the study and was run again")
    # Equal to direct runs: the stored result against `ccmpd run` of the job's resolved spec.
    same = 0
    # The jobs' resolved specs and stored results, from a server restarted on the data directory.
    mismatches = []
    spec_dir = os.path.join(work, "specs")
    os.makedirs(spec_dir)
    rows = {}
    server, url = start_server(data, log)
    for job in jobs:
        st, j = get("%s/v1/jobs/j%d" % (url, job))
        rows[job] = j
    stop_server(server)
    for job in jobs:
        j = rows[job]
        path = os.path.join(spec_dir, "%d.json" % job)
        with open(path, "w") as f:
            json.dump(j["result"]["spec"], f)
        direct = json.loads(subprocess.run([CCMPD, "run", path, "-q"], check=True, capture_output=True).stdout)
        stored = j.get("result", {})
        if stored.get("spec_sha256") == j.get("spec_sha256") and all(stored.get(k) == direct.get(k) for k in ("e_r", "sum_F", "sum_abs_F")):
            same += 1
        else:
            mismatches.append(job)
    check(same == 100, "stored e_r, sum_F, sum_abs_F equal a direct ccmpd run bit for bit: %d/100 %s"
          % (same, mismatches[:5]))

    print("     part 1: %.0f s" % (time.monotonic() - t_start))
    # --- part 2: a full disk, freed, then --retry-failed
    mnt = os.path.join(work, "disk")
    os.makedirs(mnt)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", mnt], capture_output=True).returncode == 0
    if not mounted:
        print("skip part 2: cannot mount a tmpfs here (not root, or no CAP_SYS_ADMIN)")
    else:
        try:
            data2 = os.path.join(mnt, "data")
            study_doc = {"name": "full-disk", "base": base_spec(0.001), "mode": "product",
                         "sweep": {"/grid/dx": [round(0.001 + 0.00002 * i, 6) for i in range(12)]}}
            study_file = os.path.join(work, "full_disk_study.json")
            with open(study_file, "w") as f:
                json.dump(study_doc, f)
            server, url = start_server(data2, log, "--max-attempts", "2", "--retry-backoff", "0.05")
            # Leave ~1.5 MiB: room for SQLite's small writes, not for the jobs' files.
            free = shutil.disk_usage(mnt).free
            with open(os.path.join(mnt, "filler"), "wb") as f:
                f.truncate(0)
                f.write(b"\0" * max(0, free - (3 << 19)))
            status, doc, _ = post(url + "/v1/studies", study_doc)
            check(status == 202, "study submitted on the nearly full disk (%d)" % status)
            study2_ref = doc.get("id", "s0")
            study2 = int(study2_ref.lstrip("s"))
            # Until the study is done or nothing has changed for 20 s (the store itself may be
            # unable to commit a claim on the full disk, leaving points queued).
            last, since, d = None, time.monotonic(), {}
            while time.monotonic() - since < 20:
                st, d = get("%s/v1/studies/%s" % (url, study2_ref))
                if st == 200 and d.get("done"):
                    break
                if st == 200 and d.get("counts") != last:
                    last, since = d.get("counts"), time.monotonic()
                time.sleep(0.2)
            health, _ = get(url + "/v1/health")
            print("     /v1/health on the full disk: %d" % health)
            counts = d.get("counts", {})
            check(counts.get("failed", 0) >= 1, "points failed on the full disk: counts %s" % counts)
            stop_server(server)
            db2 = os.path.join(data2, "ccmpd.sqlite")
            errors = sqlite(db2, "SELECT error FROM jobs WHERE status = 'failed'")
            named = [e for e in errors if "No space left on device" in e[0]]
            check(errors and len(named) == len(errors),
                  "every failed job names ENOSPC: %d of %d (%s)" % (len(named), len(errors), errors[0][0][:120] if errors else ""))
            attempts = sqlite(db2, "SELECT j.id, max(a.attempt) FROM jobs j JOIN attempts a ON a.job_id = j.id "
                                   "WHERE j.status = 'failed' GROUP BY j.id")
            # Each failed job used at most its 2 attempts, and the ENOSPC retry happened: (a job the
            # server was stopping when the disk was full may end with fewer attempts recorded).
            check(attempts and all(a[1] in ("1", "2") for a in attempts) and any(a[1] == "2" for a in attempts),
                  "failed jobs used at most 2 attempts, and at least one was retried: %s" % attempts)
            ok_before = counts.get("succeeded", 0)
            kept = sqlite(db2, "SELECT p.point, p.job_id FROM study_points p JOIN jobs j ON j.id = p.job_id "
                               "WHERE p.study_id = %d AND j.status = 'succeeded'" % study2)
            jobs_before = int(sqlite(db2, "SELECT count(*) FROM jobs")[0][0])
            os.remove(os.path.join(mnt, "filler"))
            r = subprocess.run([CCMPD, "study", study_file, "--data", data2, "--retry-failed", "--workers", "2", "-q"],
                               capture_output=True, text=True, timeout=300)
            check(r.returncode == 0, "ccmpd study --retry-failed after freeing the disk: rc %d %s" % (r.returncode, r.stderr[-300:]))
            total = sqlite(db2, "SELECT count(*) FROM study_points WHERE study_id = %d" % study2)[0][0]
            done = sqlite(db2, "SELECT count(*) FROM study_points p JOIN jobs j ON j.id = p.job_id "
                               "WHERE p.study_id = %d AND j.status = 'succeeded'" % study2)[0][0]
            reran = sqlite(db2, "SELECT count(*) FROM jobs")[0][0]
            check(total == "12" and done == "12",
                  "the study completed: %s/%s points succeeded (%d before, %s jobs in all: only the failed ones rerun)"
                  % (done, total, ok_before, reran))
            after = dict(sqlite(db2, "SELECT point, job_id FROM study_points WHERE study_id = %d" % study2))
            check(all(after.get(point) == job for point, job in kept),
                  "the %d points that had succeeded keep their jobs" % len(kept))
            check(int(reran) - jobs_before <= 12 - len(kept),
                  "new jobs only for the points that had not succeeded: %d new for %d points" % (int(reran) - jobs_before, 12 - len(kept)))
        finally:
            subprocess.run(["umount", "-l", mnt])
finally:
    shutil.rmtree(work, ignore_errors=True)

if failures:
    print("FAIL: %d check(s)" % len(failures))
    sys.exit(1)
print("PASS: random kill -9 of children and a full disk lose nothing and rerun only what failed")
