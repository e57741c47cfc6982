"""Benchmark: the cost of one Zenoh hop between worker processes, and of the work a hop carries.

A ring of N processes, set up as the trial's workers are (peers joined through a router,
`zenoh_config`, `bus.WORKER_RUNTIME`, the direct `ZenohBus`, all on one CPU as SCHED_BATCH),
passes one message round and round. Printed: microseconds per hop, for each message size, with
Zenoh's shared-memory transport off (as the workers run) and on, and with the services' own
per-message work (decode + encode of a float32 array message) done at each hop. The same work
in one process is printed for comparison: the difference between the two is what running it in
a process of its own costs.

    .venv/bin/python benchmarks/hop.py [--processes 2 6] [--sizes 100 4000 17000] [--rounds 300]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _payload(size: int, work: bool) -> bytes:
    import numpy as np

    from protocol.codec import encode
    return encode({"v": 2, "x": np.zeros(max(1, size // 4), dtype=np.float32)}) if work else b"x" * size


def node(index: int, n: int, rounds: int, size: int, work: bool, shm: bool, endpoint: str, cpu: int) -> None:
    """One process of the ring: forward what arrives on ring/<index> to ring/<index + 1>, set up
    as `gazelab serve --cpu` sets up a worker (its pinning, runtimes and direct bus)."""
    from orchestrator.cli.serve import pin_cpu
    from orchestrator.run.worker import runtime_default
    pin_cpu(cpu)
    runtime_default()
    import zenoh

    from protocol.codec import decode, encode
    from services.runtime.bus import ZenohBus, zenoh_config

    conf = zenoh_config(connect=endpoint)
    if shm:
        conf.insert_json5("transport/shared_memory/enabled", "true")
    session = zenoh.open(conf)
    bus = ZenohBus(session, direct=True)
    out, done, count = f"ring/{(index + 1) % n}", threading.Event(), [0]

    def on_message(_key, data):
        if work:
            data = encode(decode(data))
        count[0] += 1
        if index == 0 and count[0] > rounds:
            done.set()
            return
        bus.publish(out, data)

    sub = bus.subscribe(f"ring/{index}", on_message)
    if index == 0:
        time.sleep(1.5)                  # every peer has declared its subscriber and linked up
        t0 = time.perf_counter()
        bus.publish(out, _payload(size, work))
        done.wait()
        print(json.dumps({"us_per_hop": (time.perf_counter() - t0) / (rounds * n) * 1e6}), flush=True)
    else:
        sys.stdin.read()                 # until the driver closes our stdin
    bus.unsubscribe(sub)
    session.close()


def ring(n: int, rounds: int, size: int, work: bool, shm: bool, cpu: int) -> float:
    from orchestrator.run.cluster import free_port
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "router", "--listen", endpoint,
                               "--cpu", str(cpu), "--insecure"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    args = [str(rounds), str(size), str(int(work)), str(int(shm)), endpoint, str(cpu), str(n)]
    others = [subprocess.Popen([sys.executable, __file__, "--node", str(i), *args], stdin=subprocess.PIPE)
              for i in range(1, n)]
    try:
        out = subprocess.run([sys.executable, __file__, "--node", "0", *args], capture_output=True,
                             text=True, timeout=120, check=True).stdout
        return json.loads(out.strip().splitlines()[-1])["us_per_hop"]
    finally:
        for p in others:
            p.stdin.close()
            p.wait(timeout=10)
        router.terminate()
        router.wait(timeout=10)


def in_process(size: int, repeat: int = 3000) -> float:
    from protocol.codec import decode, encode
    data = _payload(size, True)
    t0 = time.perf_counter()
    for _ in range(repeat):
        data = encode(decode(data))
    return (time.perf_counter() - t0) / repeat * 1e6


def main():
    if sys.argv[1:2] == ["--node"]:
        i, rounds, size, work, shm, endpoint, cpu, n = sys.argv[2:10]
        node(int(i), int(n), int(rounds), int(size), work == "1", shm == "1", endpoint, int(cpu))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", type=int, nargs="+", default=[2, 6], help="ring sizes (default: 2 6)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 4000, 17000], help="message bytes")
    ap.add_argument("--rounds", type=int, default=300, help="times round the ring")
    a = ap.parse_args()
    if any(n < 2 for n in a.processes) or any(s <= 0 for s in a.sizes) or a.rounds <= 0:
        ap.error("rings need 2 or more processes, sizes and rounds must be > 0")
    cpu = max(os.sched_getaffinity(0))
    print(f"one Zenoh hop, us (ring on CPU {cpu}; {a.rounds} rounds)")
    print(f"{'processes':>9} {'bytes':>6} {'shm off':>8} {'shm on':>7} {'+work':>7} {'work alone':>11}")
    for n in a.processes:
        for size in a.sizes:
            off = ring(n, a.rounds, size, False, False, cpu)
            on = ring(n, a.rounds, size, False, True, cpu)
            work = ring(n, a.rounds, size, True, False, cpu)
            print(f"{n:>9} {size:>6} {off:>8.0f} {on:>7.0f} {work:>7.0f} {in_process(size):>11.0f}", flush=True)


if __name__ == "__main__":
    main()
