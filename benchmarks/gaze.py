"""Benchmark: milliseconds of one gaze-model decision (both arms, every candidate landmark).

One decision imagines O observations of each of L landmarks (J particles each), updates a copy
of each cloud per observation (Sec. 3.5.1), and evaluates Eq. (4)-(8) for both arms. The beliefs
are constructed: L - 2 objects spread over both arms' sides with clouds of 0.3-2 cm, and the two
containers; the left arm is over an object (a grasp candidate), the right arm on the table.
Prints the median and 95th percentile of wall time per strategy and size, and the median CPU time
(steadier on a shared host), for each look-ahead kernel (TrialConfig.lookahead_kernel: numpy's,
the default, and the fused one, services/gaze/fused.py) side by side: the two are timed in turn,
a block of decisions each, so that the host's drift weighs on both alike, and the ratio of their
medians is printed with the share of decisions in which both chose the same landmark and arm (the
same seed: the same random numbers, other floating-point bits). First, what a process pays to
import and compile the fused kernels, with numba's cache cold and warm. Single-threaded BLAS is
not needed: nothing here calls BLAS.

    .venv/bin/python benchmarks/gaze.py [--repeats 200] [--strategy rug] [--kernels numpy,fused]
    .venv/bin/python benchmarks/gaze.py --against ../other-checkout [--rounds 3]

--against loads a second checkout's gaze code into the same process beside this one's and times
the two in turn, round after round, on the same beliefs and seeds: it prints, per size, whether
every decision was the same (landmark, arm, score and every candidate, to the bit) and the median
ratio of this checkout's time to the other's (a before/after that the host's drift weighs on alike).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from protocol.config import TrialConfig
from robots.description import load_robot
from services.gaze.registry import make_strategy
from services.gaze.strategies import GazeInput

# (landmarks, particles, imagined observations, imagined update): the size, the defaults,
# and the size with the imagined posteriors kept weighted instead of resampled
SIZES = ((8, 500, 20, "resampled"), (8, 300, 10, "resampled"), (8, 500, 20, "weighted"))


def beliefs(L: int, J: int, rng) -> GazeInput:
    lms, kinds, seen = {}, {}, {}
    for k in range(L - 2):
        side = 1 if k % 2 == 0 else -1
        xy = (rng.uniform(0.35, 0.6), side * rng.uniform(0.06, 0.3))
        lms[f"obj-{k}"] = np.asarray(xy) + rng.normal(0, rng.uniform(0.003, 0.02), (J, 2))
        kinds[f"obj-{k}"] = "object"
        seen[f"obj-{k}"] = float(rng.uniform(0, 9))
    for cid, xy in (("container-left", (0.24, 0.33)), ("container-right", (0.24, -0.33))):
        lms[cid] = np.asarray(xy) + rng.normal(0, 0.01, (J, 2))
        kinds[cid] = "container"
        seen[cid] = 2.0
    hand = lms["obj-0"].mean(axis=0).tolist()
    arms = {"left": {"arm": "left", "action": "moveToObject", "landmark": "obj-0", "target": hand,
                     "state": {"armPosition": "onTable", "handStatus": "empty", "tableStatus": "objectsOnTable"},
                     "values": {"moveToObject": -3.3, "noAction": -3.4}, "hand_target": hand,
                     "at_object": "obj-0", "held": None},
            "right": {"arm": "right", "action": "noAction", "landmark": None, "target": None,
                      "state": {"armPosition": "onTable", "handStatus": "empty", "tableStatus": "objectsOnTable"},
                      "values": {"moveToObject": -3.5, "noAction": -3.4}, "hand_target": None,
                      "at_object": None, "held": None}}
    return GazeInput(lms, kinds, arms, 10.0, seen)


OURS = ("protocol", "robots", "services", "orchestrator")


def checkout_strategy(root: str | None):
    """make_strategy, TrialConfig and load_robot of the checkout at root (None: this one), each
    from its own fresh import of our packages (the modules of the other are put aside, not mixed)."""
    for m in [m for m in sys.modules if m.split(".")[0] in OURS]:
        del sys.modules[m]
    if root:
        sys.path.insert(0, root)
    try:
        from protocol.config import TrialConfig as Config
        from robots.description import load_robot as load
        from services.gaze.registry import make_strategy as make
        make("rug", np.random.default_rng(0), robot=load(), config=Config(strategy="rug"))   # its lazy imports
    finally:
        if root:
            sys.path.remove(root)
    return make, Config, load


def against(other: str, strategy: str, repeats: int, rounds: int) -> None:
    sides = {"other": checkout_strategy(str(Path(other).resolve())), "this": checkout_strategy(None)}
    print(f"this checkout against {other}: {strategy}, {repeats} decisions a side a round, {rounds} rounds")
    for L, J, O, update in SIZES:
        ratios, t_side = [], {"this": [], "other": []}
        for _ in range(rounds):
            out = {}
            for name, (make, Config, load) in sides.items():
                cfg = Config(strategy=strategy, particles=J, imagined_observations=O, imagined_update=update)
                strat = make(strategy, cfg.rng("gaze"), robot=load(), config=cfg)
                inp = beliefs(L, J, np.random.default_rng(2))
                decisions, times = [], []
                for k in range(repeats + 10):
                    t0 = time.perf_counter()
                    c = strat.choose(inp)
                    if k >= 10:
                        times.append(time.perf_counter() - t0)
                    decisions.append(repr((c.landmark, c.arm, c.score, c.candidates)))
                out[name] = decisions
                t_side[name].append(float(np.median(times)))
            if out["this"] != out["other"]:
                raise SystemExit(f"{L} x {J} x {O} {update}: the decisions differ")
            ratios.append(t_side["this"][-1] / t_side["other"][-1])
        print(f"{L} x {J} x {O} {update:>9}: decisions identical; this {1e3 * np.median(t_side['this']):.2f} ms, "
              f"other {1e3 * np.median(t_side['other']):.2f} ms; this/other {np.median(ratios):.3f} "
              f"(rounds {', '.join(f'{r:.2f}' for r in ratios)})")


IMPORT = ("import time; t = time.perf_counter(); import services.gaze.fused; "
          "print(time.perf_counter() - t)")


def import_cost() -> None:
    """Seconds a fresh process spends importing numba and compiling (cold) or loading (warm) the kernels."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        root = str(Path(__file__).resolve().parents[1])
        cold, warm = (float(subprocess.run([sys.executable, "-c", IMPORT], env=env, cwd=root, check=True,
                                           capture_output=True, text=True).stdout) for _ in range(2))
    numba_only = float(subprocess.run([sys.executable, "-c", IMPORT.replace("services.gaze.fused", "numba")],
                                      check=True, capture_output=True, text=True).stdout)
    print(f"fused kernels: import numba {numba_only:.2f} s; import + compile {cold:.2f} s (cache cold), "
          f"{warm:.2f} s (cache warm)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=None,
                    help="decisions timed per size and kernel (default 200; --against: 60 a side a round)")
    ap.add_argument("--strategy", default="rug", help="unc, ru or rug")
    ap.add_argument("--kernels", default="numpy,fused", help="look-ahead kernels to time side by side (numpy, fused)")
    ap.add_argument("--against", metavar="CHECKOUT", help="another checkout of gazelab to time this one against")
    ap.add_argument("--rounds", type=int, default=3, help="--against: rounds of both sides in turn")
    args = ap.parse_args()
    if args.against:
        against(args.against, args.strategy, args.repeats or 60, args.rounds)
        return
    kernels = args.kernels.split(",")
    repeats = args.repeats or 200
    if "fused" in kernels:
        import_cost()
    robot = load_robot()
    print(f"{'strategy':<9}{'landmarks':>10}{'particles':>10}{'obs':>5}{'update':>11}{'kernel':>8}"
          f"{'median ms':>11}{'p95 ms':>9}{'CPU ms':>9}")
    block = 20
    for L, J, O, update in SIZES:
        strats, times, cpu, choices = {}, {}, {}, {}
        for k in kernels:
            cfg = TrialConfig(strategy=args.strategy, particles=J, imagined_observations=O, imagined_update=update,
                              lookahead_kernel=k)
            strats[k] = make_strategy(args.strategy, cfg.rng("gaze"), robot=robot, config=cfg)   # the service's own generator
            times[k], cpu[k], choices[k] = [], [], []
        inp = beliefs(L, J, np.random.default_rng(2))
        for k in kernels:
            for _ in range(10):                   # warm-up: imports, caches
                choices[k].append(strats[k].choose(inp))
        for start in range(0, repeats, block):    # in turn, a block each
            for k in kernels:
                for _ in range(min(block, repeats - start)):
                    t0, c0 = time.perf_counter(), time.process_time()
                    c = strats[k].choose(inp)
                    times[k].append((time.perf_counter() - t0) * 1e3)
                    cpu[k].append((time.process_time() - c0) * 1e3)
                    choices[k].append(c)
        for k in kernels:
            print(f"{args.strategy:<9}{L:>10}{J:>10}{O:>5}{update:>11}{k:>8}{np.median(times[k]):>11.2f}"
                  f"{np.percentile(times[k], 95):>9.2f}{np.median(cpu[k]):>9.2f}")
        if len(kernels) == 2:
            a, b = kernels
            same = np.mean([(x.landmark, x.arm) == (y.landmark, y.arm) for x, y in zip(choices[a], choices[b])])
            print(f"{'':<45}{b}/{a}: wall {np.median(times[b]) / np.median(times[a]):.2f}, "
                  f"CPU {np.median(cpu[b]) / np.median(cpu[a]):.2f}; same choice {100 * same:.0f}% of "
                  f"{len(choices[a])} decisions")


if __name__ == "__main__":
    main()
