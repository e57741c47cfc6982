"""Random and Round Robin over the landmarks in visual memory (Sec. 4)."""
import numpy as np

from services.gaze.registry import make_strategy
from services.gaze.strategies import GazeInput, RandomGaze, RoundRobinGaze


def inp(ids):
    return GazeInput({i: np.zeros((3, 2)) for i in ids}, {i: "object" for i in ids}, {})


def test_round_robin_loops_through_memory_in_order():
    rr = RoundRobinGaze(np.random.default_rng(0))
    seq = [rr.choose(inp(["a", "b", "c"])).landmark for _ in range(7)]
    assert seq == ["a", "b", "c", "a", "b", "c", "a"]


def test_round_robin_goes_on_when_landmarks_come_and_go():
    rr = RoundRobinGaze(np.random.default_rng(0))
    assert rr.choose(inp(["a", "b"])).landmark == "a"
    assert rr.choose(inp(["a", "b", "c"])).landmark == "b"
    assert rr.choose(inp(["a", "c"])).landmark == "a"          # b left memory: start over
    assert rr.choose(inp(["a", "c"])).landmark == "c"


def test_random_covers_memory_uniformly_and_is_seeded():
    ids = ["a", "b", "c", "d"]
    picks = [RandomGaze(np.random.default_rng(1)).choose(inp(ids)).landmark for _ in range(1)]
    r = RandomGaze(np.random.default_rng(1))
    many = [r.choose(inp(ids)).landmark for _ in range(4000)]
    counts = np.array([many.count(i) for i in ids])
    assert np.all(np.abs(counts / 4000 - 0.25) < 0.03)
    assert picks[0] == many[0]


def test_empty_memory_means_no_landmark():
    for name in ("random", "roundrobin"):
        assert make_strategy(name, np.random.default_rng(0)).choose(inp([])).landmark is None
