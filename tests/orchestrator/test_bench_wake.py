"""benchmarks/wake.py's replay of scheduler events: idle time, and idle time with a thread
queued on another CPU (the measure behind docs/results.md's account of two trials at once)."""
import importlib.util
import sys
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("wake", Path(__file__).resolve().parents[2] / "benchmarks" / "wake.py")
wake = importlib.util.module_from_spec(spec)
sys.modules.setdefault("wake", wake)       # dataclasses look their module up
spec.loader.exec_module(wake)


def sw(cpu, t, prev, prev_pid, state, nxt, next_pid):
    return (f"[{cpu:03d}] {t:.6f}: sched:sched_switch: prev_comm={prev} prev_pid={prev_pid} prev_prio=120 "
            f"prev_state={state} ==> next_comm={nxt} next_pid={next_pid} next_prio=120")


TRACE = [
    sw(0, 1.000000, "swapper/0", 0, "R", "a", 10),               # a runs on CPU 0
    sw(1, 1.000000, "b", 11, "S", "swapper/1", 0),               # CPU 1 goes idle
    "[000] 1.001000: sched:sched_waking: comm=c pid=12 prio=120 target_cpu=000",   # c queued behind a
    "[001] 1.003000: sched:sched_migrate_task: comm=c pid=12 prio=120 orig_cpu=0 dest_cpu=1",
    sw(1, 1.003010, "swapper/1", 0, "R", "c", 12),               # CPU 1 finally runs c
    sw(0, 1.004000, "a", 10, "R", "d", 13),                      # a preempted by d: a waits, no CPU idle
    sw(1, 1.005000, "c", 12, "S", "swapper/1", 0),               # CPU 1 idle while a waits on CPU 0
    sw(0, 1.006000, "d", 13, "S", "a", 10),
    sw(0, 1.007000, "a", 10, "S", "swapper/0", 0),               # both idle
    "[001] 1.008000: sched:sched_waking: comm=b pid=11 prio=120 target_cpu=001",
]


def test_idle_time_and_waiters_are_replayed():
    s = wake.idle_with_waiters(TRACE, cpus=2)
    assert s.cpus == 2 and s.seconds == pytest.approx(0.008)
    # CPU 1 idle 1.000-1.00301 and 1.005-1.008, CPU 0 idle 1.007-1.008
    assert s.idle_s == pytest.approx(0.00301 + 0.003 + 0.001)
    # c waited on CPU 0 from 1.001 to its migration at 1.003; a waited on CPU 0 from 1.005 to 1.006
    assert s.idle_with_waiter_s == pytest.approx(0.002 + 0.001)
    assert s.all_idle_s == pytest.approx(0.001)
    assert sorted(s.episodes_us) == pytest.approx([1000.0, 2000.0])
    assert s.pairs[("c", "a")] == pytest.approx(0.002)
    assert s.pairs[("a", "d")] == pytest.approx(0.001)


def test_a_wakeup_on_an_idle_cpu_is_no_waiter():
    trace = [sw(0, 2.0, "swapper/0", 0, "R", "a", 10), sw(1, 2.0, "b", 11, "S", "swapper/1", 0),
             "[001] 2.001000: sched:sched_waking: comm=c pid=12 prio=120 target_cpu=001",
             sw(1, 2.001005, "swapper/1", 0, "R", "c", 12), sw(1, 2.002, "c", 12, "S", "swapper/1", 0),
             sw(0, 2.003, "a", 10, "S", "swapper/0", 0)]
    s = wake.idle_with_waiters(trace, cpus=2)
    assert s.idle_with_waiter_s == 0 and s.episodes_us == []
    assert s.idle_s == pytest.approx(0.001005 + 0.001)
    assert "queued on another CPU 0.00 CPU-s" in wake.report(s)
