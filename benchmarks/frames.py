"""Image frames' cost (issue 11, item 5): render, encode, decode and detect per frame, and the
wall time of a short trial with image frames against detection frames.

Per frame, on scenes of tests/drivers/test_frames.py's kind (objects settled on the table, fixations on
each landmark, every FoV of Sec. 4.3): SAPIEN's picture (update + rasterise + read back), PNG
encoding, PNG decoding and detection (segmentation, centroids, perspective correction), and the
PNG's size. The renderer's first picture (Vulkan pipelines compiled by lavapipe) is printed
apart. Then local trials with each kind of frame, alternating (same config and seed).
Needs a Vulkan device (deploy/install-lavapipe.sh).
Run: .venv/bin/python benchmarks/frames.py [--scenes 4] [--duration 60] [--repeat 2]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from protocol.config import TrialConfig  # noqa: E402
from robots.camera import look_at  # noqa: E402
from robots.description import load_robot  # noqa: E402
from robots.sapien_sim.render import Renderer, vulkan_problem  # noqa: E402
from robots.sapien_sim.world import World  # noqa: E402
from services.perception import detect  # noqa: E402

FOVS = [(60.0, 40.0), (50.0, 35.0), (40.0, 30.0), (35.0, 25.0), (25.0, 20.0)]


def ms(xs) -> str:
    return f"median {1000 * statistics.median(xs):6.1f} ms  (min {1000 * min(xs):.1f}, max {1000 * max(xs):.1f})"


def per_frame(scenes: int) -> None:
    robot = load_robot()
    head = np.asarray(robot.head.position)
    t0 = time.perf_counter()
    renderer = Renderer(robot)
    world0 = World(robot, 0.01, np.random.default_rng(0))
    renderer.frame(world0, 0.0, -40.0, FOVS[0])
    print(f"renderer set-up and first picture: {time.perf_counter() - t0:.2f} s (once per process)")
    times = {"render": [], "encode": [], "decode": [], "detect": []}
    sizes = []
    for seed in range(1, scenes + 1):
        world = World(robot, 0.01, np.random.default_rng(seed))
        for _ in range(3 + seed % 5):
            world.spawn_object()
        world.advance(0.5)
        for fov in FOVS:
            for _, _, p in world.landmarks():
                pan, tilt = look_at(head, p)
                t0 = time.perf_counter()
                rgb, legend = renderer.frame(world, pan, tilt, fov)
                t1 = time.perf_counter()
                im = detect.encode(rgb)
                t2 = time.perf_counter()
                back = detect.decode(im)
                t3 = time.perf_counter()
                detect.detect(robot, back, legend, pan, tilt, fov)
                t4 = time.perf_counter()
                for k, a, b in (("render", t0, t1), ("encode", t1, t2), ("decode", t2, t3), ("detect", t3, t4)):
                    times[k].append(b - a)
                sizes.append(len(im["data"]))
    n = len(sizes)
    print(f"{n} frames, {robot.camera.width}x{robot.camera.height} RGB ({robot.camera.width * robot.camera.height * 3} bytes raw)")
    for k, xs in times.items():
        print(f"  {k:7s} {ms(xs)}")
    total = [sum(v[i] for v in times.values()) for i in range(n)]
    print(f"  total   {ms(total)}")
    print(f"  PNG     median {statistics.median(sizes) / 1024:.1f} KiB (max {max(sizes) / 1024:.1f} KiB)")


def trials(duration: float, repeat: int) -> None:
    from orchestrator.run.trial import run_local
    wall = {"detections": [], "images": []}
    fix = {}
    for _ in range(repeat):
        for frames in ("detections", "images"):
            t0 = time.perf_counter()
            res = run_local(TrialConfig(strategy="rug", seed=3, duration_s=duration, frames=frames))
            wall[frames].append(time.perf_counter() - t0)
            assert res.summary["status"] == "completed", res.summary
            fix[frames] = res.summary["fixations"]
    print(f"local trial, rug, {duration:g} s simulated (each in this process; the first image trial pays the "
          f"renderer's set-up, later ones reuse SAPIEN's device):")
    for frames, xs in wall.items():
        print(f"  {frames:10s} wall median {statistics.median(xs):6.2f} s  runs {', '.join(f'{x:.2f}' for x in xs)}"
              f"  ({fix[frames]} fixations)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=4, help="world states (seeds) to render")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds of each trial")
    ap.add_argument("--repeat", type=int, default=2, help="trials of each kind")
    args = ap.parse_args()
    if (problem := vulkan_problem()) is not None:
        print(f"frames.py: {problem}", file=sys.stderr)
        return 2
    per_frame(args.scenes)
    trials(args.duration, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
