"""Benchmark: the receipt path (bytes -> a validated message), old and new, on real messages.

The messages are taken from a short local trial (strategy rug, seed 1): a frame event with its
camera frame, the largest beliefs message (particle arrays, J x 2 float32 per landmark), an arm
command, and a full log batch (64 records). Each is decoded and validated many times by

* old: msgpack-python `unpackb` with the array extension hook, then the hand-written Python
  validator (benchmarks/legacy_decode.py, the code this repo had before the typed schemas);
* new: `protocol.codec.receive`, one typed msgspec decode that validates as it goes, then the
  plain dicts the services read (when the repo has it).

Printed: microseconds per message and messages per second for each, and new/old speed-up.
Short runs (the default) only show that it works; measure on an idle machine for figures.

    .venv/bin/python benchmarks/decode.py [--seconds 0.5] [--repeat 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def capture() -> dict[str, tuple[str, bytes]]:
    """One representative payload of each kind, as a trial publishes it: name -> (type, bytes)."""
    import msgpack

    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig
    from services.runtime import bus as busmod

    seen: dict[str, list[bytes]] = {"event": [], "beliefs": [], "arm_command": [], "log": []}
    original = busmod.LocalBus.publish

    def publish(self, key, payload):
        original(self, key, payload)
        m = msgpack.unpackb(payload, strict_map_key=False, ext_hook=lambda c, d: None)
        if m.get("type") in seen:
            seen[m["type"]].append(bytes(payload))

    busmod.LocalBus.publish = publish
    try:
        res = run_local(TrialConfig(strategy="rug", seed=1, duration_s=60))
    finally:
        busmod.LocalBus.publish = original
    assert res.summary["status"] == "completed", res.summary

    def head(p):
        return msgpack.unpackb(p, strict_map_key=False, ext_hook=lambda c, d: None)

    frames = [p for p in seen["event"] if head(p).get("camera") and head(p)["camera"]["detections"]]
    logs = [p for p in seen["log"] if len(head(p)["records"]) == 64]
    return {
        "event + camera frame": ("event", frames[len(frames) // 2]),
        "beliefs (particles)": ("beliefs", max(seen["beliefs"], key=len)),
        "arm_command": ("arm_command", seen["arm_command"][len(seen["arm_command"]) // 2]),
        "log batch (64)": ("log", logs[0] if logs else max(seen["log"], key=len)),
    }


def rate(fn, payload: bytes, typ: str, seconds: float, repeat: int) -> float:
    """Best of `repeat` runs of about `seconds` each: seconds per message."""
    fn(payload, typ)
    n = 1
    while True:                                   # calibrate a batch of about seconds / 10
        t0 = time.perf_counter()
        for _ in range(n):
            fn(payload, typ)
        dt = time.perf_counter() - t0
        if dt > seconds / 10:
            break
        n *= 2
    batches = max(1, round(seconds / dt))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(batches):
            for _ in range(n):
                fn(payload, typ)
        best = min(best, (time.perf_counter() - t0) / (batches * n))
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("--seconds", type=float, default=0.5, help="time per measurement (default 0.5)")
    ap.add_argument("--repeat", type=int, default=3, help="measurements per path, the best is kept (default 3)")
    args = ap.parse_args(argv)
    if args.seconds <= 0 or args.repeat < 1:
        ap.error("--seconds must be > 0 and --repeat >= 1")

    import legacy_decode

    from protocol import codec
    paths = {"old": legacy_decode.receive}
    if hasattr(codec, "receive"):
        paths["new"] = codec.receive
    msgs = capture()
    print(f"{'message':24} {'bytes':>7} " + " ".join(f"{p + ' us':>9} {p + ' msg/s':>11}" for p in paths)
          + ("   new/old" if "new" in paths else ""))
    for name, (typ, payload) in msgs.items():
        t = {p: rate(fn, payload, typ, args.seconds, args.repeat) for p, fn in paths.items()}
        cells = " ".join(f"{t[p] * 1e6:9.1f} {1 / t[p]:11.0f}" for p in paths)
        ratio = f"   {t['old'] / t['new']:6.2f}x" if "new" in t else ""
        print(f"{name:24} {len(payload):7d} {cells}{ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
