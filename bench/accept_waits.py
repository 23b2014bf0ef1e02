#!/usr/bin/env python3
"""How long the server's accepting threads were switched out while handing a connection to the pool.

Reads `perf script` output of a sched:sched_switch recording with call chains, e.g. during the
new-connection phase of bench/bench_service_load.cpp:

    perf record -e sched:sched_switch --call-graph dwarf,16384 -p "$(pgrep -f 'ccmpd serve')" -o sw.data -- sleep 4
    perf script -i sw.data > sw.txt
    python3 bench/accept_waits.py sw.txt

A switch-out whose user stack holds both httplib's listen_internal and an `enqueue` is timed until
the same thread is switched in again; the state says whether it slept (S: waiting on a lock or a
condition variable) or was preempted (R: waiting for a CPU).
"""
import re
import sys

SWITCH = re.compile(r"\s(\d+\.\d+): sched:sched_switch: prev_comm=\S+ prev_pid=(\d+) prev_prio=\d+ prev_state=(\S+) "
                    r"==> next_comm=\S+ next_pid=(\d+)")


def main(path):
    out, waits = {}, []
    for block in open(path).read().split("\n\n"):
        lines = block.strip().split("\n")
        m = SWITCH.search(lines[0]) if lines else None
        if not m:
            continue
        t, prev, state, nxt = float(m.group(1)), m.group(2), m.group(3), m.group(4)
        if nxt in out:
            t0, s0, where = out.pop(nxt)
            waits.append(((t - t0) * 1e3, s0, where))
        frames = lines[1:]
        if any("enqueue" in f for f in frames) and any("listen_internal" in f for f in frames):
            where = "in pthread_cond_signal" if any("cond_signal" in f for f in frames) else "elsewhere in enqueue"
            out[prev] = (t, state, where)
    groups = {}
    for ms, state, where in waits:
        groups.setdefault((state, where), []).append(ms)
    print(f"{len(waits)} switches of an accepting thread inside enqueue, {sum(w for w, _, _ in waits):.0f} ms in all")
    for (state, where), ms in sorted(groups.items()):
        what = "slept" if state.startswith(("S", "D")) else "preempted"
        print(f"  {what} ({state}) {where}: {len(ms)} times, {sum(ms):.0f} ms, longest {max(ms):.1f} ms")


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if len(sys.argv) == 2 else 2)
    main(sys.argv[1])
