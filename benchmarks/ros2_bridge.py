"""Benchmark: what the ROS 2 bridge spends per message (bridges/ros2/, docs/ros2.md), in one process:
mapping a gazelab message to its ROS 2 message and serialising it as CDR (rosbags), for a beliefs
message of L landmarks x J particles (the MarkerArray of particle clouds, the largest), and for a
gaze command (a PointStamped). Printed: milliseconds per message and the CDR size.

    .venv/bin/python benchmarks/ros2_bridge.py [--landmarks 4 12] [--particles 300 1000] [--repeat 50]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bridges.ros2 import messages as rm


def per_message(fn, repeat: int) -> float:
    fn()                                   # the first call loads rosbags' generated serialisers
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--landmarks", type=int, nargs="+", default=[4, 12])
    ap.add_argument("--particles", type=int, nargs="+", default=[300, 1000])
    ap.add_argument("--repeat", type=int, default=50)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print("message                      ms/message   CDR bytes")
    for n_lm in a.landmarks:
        for j in a.particles:
            b = {"t": 12.5, "landmarks": [{"id": f"obj-{i}", "kind": "object", "last_seen": 1.0,
                                           "particles": rng.uniform(-0.5, 0.5, (j, 2)).astype(np.float32)}
                                          for i in range(n_lm)]}

            def beliefs():
                [out] = rm.from_beliefs(b)
                return rm.serialize(out.msg, out.ros_type)
            print(f"beliefs {n_lm:2d} x {j:5d} particles   {per_message(beliefs, a.repeat):9.2f}   {len(beliefs()):9d}")
    g = {"target": [0.4, 0.1, 0.02]}

    def gaze():
        [out] = rm.from_gaze_command(g, 1.0)
        return rm.serialize(out.msg, out.ros_type)
    print(f"gaze command (PointStamped)    {per_message(gaze, a.repeat * 20):9.3f}   {len(gaze()):9d}")


if __name__ == "__main__":
    main()
