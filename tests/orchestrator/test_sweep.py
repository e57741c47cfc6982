"""Sweeps: the grids of Sec. 4, sweep files and their errors, resume after a kill, failed trials."""
import os
import signal
import sqlite3
import subprocess
import time

import pytest

from orchestrator.results.store import config_hash, open_store, store_trial
from orchestrator.run.sweep import EXPERIMENTS, load_toml, named, resolve
from protocol.config import STRATEGIES, ConfigError, TrialConfig
from tests.helpers import GAZELAB, gazelab


def cells(configs, experiment=None):
    """(experiment, varied values, strategy) -> seeds."""
    out = {}
    for c in configs:
        if experiment is None or c.experiment == experiment:
            key = (c.experiment, c.threshold_cm, c.noise, c.fov, c.strategy)
            out.setdefault(key, []).append(c.seed)
    return out


@pytest.mark.parametrize("name, varied, values, fixed", [
    ("sensitivity", "threshold_cm", [0.5, 1.0, 1.5, 2.0, 2.5, 3.0], {"noise": 1.0, "fov": (60.0, 40.0)}),
    ("noise", "noise", [1.0, 1.5, 2.0, 2.5], {"threshold_cm": 1.0, "fov": (60.0, 40.0)}),
    ("fov", "fov", [(60.0, 40.0), (50.0, 35.0), (40.0, 30.0), (35.0, 25.0), (25.0, 20.0)],
     {"threshold_cm": 1.0, "noise": 1.0}),
])
def test_named_grids_follow_section_4(name, varied, values, fixed):
    sw = named(name)
    assert sw.trials == 15 and sw.duration_s == 300.0
    configs = sw.configs()
    assert len(configs) == len(values) * len(STRATEGIES) * 15
    assert sorted({getattr(c, varied) for c in configs}) == sorted(values)
    assert {c.strategy for c in configs} == set(STRATEGIES) and "oracle" in STRATEGIES
    for k, v in fixed.items():
        assert {getattr(c, k) for c in configs} == {v}
    assert {c.sweep for c in configs} == {name} and {c.experiment for c in configs} == {name}
    # a paired design: every strategy at every value has the same seeds 1..15
    assert set(map(tuple, cells(configs).values())) == {tuple(range(1, 16))}
    assert len({config_hash(c.to_dict()) for c in configs}) == len(configs)
    if name == "fov" and "visual_search" in TrialConfig.__dataclass_fields__:
        assert {c.visual_search for c in configs} == {"on"}


def test_paper_is_the_three_experiments_and_quick_is_small():
    paper = named("paper").configs()
    assert len(paper) == 1350                       # 15 values x 6 strategies x 15 trials
    assert {c.experiment for c in paper} == {"sensitivity", "noise", "fov"} and {c.sweep for c in paper} == {"paper"}
    quick = named("quick")
    qc = quick.configs()
    assert len(qc) == 3 * len(STRATEGIES)
    assert {(c.threshold_cm, c.noise, c.fov) for c in qc} == {(1.0, 1.0, (60.0, 40.0))}
    over = named("noise", trials=2, duration_s=30, seed_base=10).configs()
    assert len(over) == 4 * len(STRATEGIES) * 2 and {c.seed for c in over} == {10, 11}
    assert {c.duration_s for c in over} == {30.0}
    # trial index outermost: a sweep stopped part-way has every cell about equally far
    assert [c.seed for c in over[:4 * len(STRATEGIES)]] == [10] * (4 * len(STRATEGIES))
    with pytest.raises(ConfigError, match="unknown sweep"):
        named("fovv")
    with pytest.raises(ConfigError, match="--trials"):
        named("quick", trials=0)
    assert EXPERIMENTS["quick"].vary == {}


GOOD = """\
name = "fine"
strategies = ["rug", "random", "oracle"]
trials = 2
duration_s = 40

[vary]
threshold_cm = [0.75, 1.25]

[fixed]
noise = 1.5
fov = "50x35"
"""


def test_a_sweep_file_expands_to_its_grid(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(GOOD)
    sw = load_toml(f)
    cs = sw.configs()
    assert sw.name == "fine" and len(cs) == 2 * 3 * 2
    assert {c.threshold_cm for c in cs} == {0.75, 1.25} and {c.noise for c in cs} == {1.5}
    assert {c.fov for c in cs} == {(50.0, 35.0)} and {c.duration_s for c in cs} == {40.0}
    assert {c.strategy for c in cs} == {"rug", "random", "oracle"}
    assert resolve(str(f), trials=5, duration_s=10.0).configs()[0].duration_s == 10.0    # the CLI wins
    assert len(resolve(str(f), trials=5).configs()) == 5 * 3 * 2
    f2 = tmp_path / "two.toml"              # two settings varied: their product; default name = file stem
    f2.write_text('strategies = ["random"]\ntrials = 1\n[vary]\nnoise = [1, 2]\nfov = ["60x40", [40, 30]]\n')
    sw2 = load_toml(f2)
    assert sw2.name == "two" and {(c.noise, c.fov) for c in sw2.configs()} == {
        (1.0, (60.0, 40.0)), (1.0, (40.0, 30.0)), (2.0, (60.0, 40.0)), (2.0, (40.0, 30.0))}


@pytest.mark.parametrize("edit, line, why", [
    (lambda t: t.replace("trials = 2", "trials = = 2"), 3, "Invalid"),                 # TOML syntax: tomllib's line
    (lambda t: t.replace("trials = 2", "trails = 2"), 3, "unknown key 'trails'"),
    (lambda t: t.replace("noise = 1.5", "nosie = 1.5"), 10, "unknown setting 'nosie'"),
    (lambda t: t.replace("[0.75, 1.25]", "[0.75, 0]"), 7, "threshold"),
    (lambda t: t.replace("[0.75, 1.25]", "0.75"), 7, "non-empty list"),
    (lambda t: t.replace('"50x35"', '"50by35"'), 11, "fov"),
    (lambda t: t.replace('noise = 1.5', 'noise = "loud"'), 10, "noise must be a float"),
    (lambda t: t.replace('"random"', '"best"'), 2, "unknown strategy 'best'"),
    (lambda t: t.replace("noise = 1.5", "seed = 4"), 10, "set by the sweep itself"),
    (lambda t: t.replace("duration_s = 40", "duration_s = -1"), 4, "duration"),
    (lambda t: t.replace("trials = 2", "trials = 0"), 3, "trials must be >= 1"),
    (lambda t: t + "threshold_cm = 2.0\n", 12, "both varied and fixed"),
])
def test_sweep_file_errors_name_their_line(tmp_path, edit, line, why):
    f = tmp_path / "bad.toml"
    f.write_text(edit(GOOD))
    with pytest.raises(ConfigError) as e:
        load_toml(f)
    msg = str(e.value)
    assert why in msg, msg
    assert f"{f}:{line}:" in msg or f"line {line}," in msg, msg
    assert "\n" not in msg


def test_cli_sweep_file_error_exits_2_with_one_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(GOOD.replace("noise = 1.5", "nosie = 1.5"))
    p = gazelab("sweep", str(f), "--db", str(tmp_path / "r.db"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert f"{f}:10:" in p.stderr
    for args, why in ((["quick", "--workers", "0"], "--workers"), (["quick", "--trials", "0"], "--trials"),
                      (["nope"], "unknown sweep"), (["missing.toml"], "cannot read")):
        p = gazelab("sweep", *args, "--db", str(tmp_path / "r.db"))
        assert p.returncode == 2 and why in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def _fake_trial(con, cfg: TrialConfig, placed=1, status="completed"):
    from orchestrator.run.trial import new_trial_id
    s = {"trial_id": new_trial_id(), **cfg.summary_fields(), "objects_placed": placed, "fixations": 1,
         "sim_time_s": cfg.duration_s, "wall_s": 0.1, "status": status, "error": None}
    store_trial(con, cfg.to_dict(), s, [], "local")


def test_a_stored_sweep_is_refused_without_resume_and_a_foreign_grid_with_it(tmp_path):
    db = tmp_path / "r.db"
    con = open_store(db)
    _fake_trial(con, named("quick").configs()[0])
    con.close()
    p = gazelab("sweep", "quick", "--db", str(db))
    assert p.returncode == 2 and "--resume" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    p = gazelab("sweep", "quick", "--db", str(db), "--resume", "--duration", "60")
    assert p.returncode == 2 and "not in this grid" in p.stderr, p.stderr
    assert sqlite3.connect(db).execute("SELECT count(*) FROM trials").fetchone()[0] == 1


SMALL = """\
name = "small"
strategies = ["random", "roundrobin"]
trials = 8
duration_s = 15
"""


def _stored(db):
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT trial_id, config_hash, status FROM trials WHERE sweep='small'").fetchall()
    except sqlite3.OperationalError:          # not created yet
        return []
    finally:
        con.close()


def _start(f, db, *extra):
    return subprocess.Popen([*GAZELAB, "sweep", str(f), "--workers", "1",
                             "--db", str(db), "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for(db, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while len(_stored(db)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "sweep made no progress"
        time.sleep(0.05)


def _children(pid: int) -> list[int]:
    ps = subprocess.run(["ps", "-eo", "pid=,ppid="], capture_output=True, text=True).stdout.split()
    return [int(a) for a, b in zip(ps[::2], ps[1::2]) if int(b) == pid]


def _state(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_resume_after_ctrl_c_and_after_a_kill_loses_and_duplicates_no_trial(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    db = tmp_path / "r.db"
    total = 8 * 2
    # Ctrl-C: stops cleanly, says how to finish, keeps what is stored
    p = _start(f, db)
    _wait_for(db, 3, p)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "--resume" in err, err
    first = _stored(db)
    assert 3 <= len(first) < total
    # a kill (no clean-up at all), part-way through the resumed sweep
    p = _start(f, db, "--resume")
    _wait_for(db, len(first) + 2, p)
    workers = _children(p.pid)
    assert workers
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    second = _stored(db)
    assert len(first) < len(second) < total
    # the worker dies with its sweep (else it would go on alone, or wait forever)
    deadline = time.monotonic() + 10
    while any(os.path.exists(f"/proc/{w}") and _state(w) != "Z" for w in workers):
        assert time.monotonic() < deadline, f"worker(s) {workers} outlived the killed sweep"
        time.sleep(0.1)
    p = _start(f, db, "--resume")
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    final = _stored(db)
    assert len(final) == total and len({h for _, h, _ in final}) == total          # none lost, none twice
    assert {t for t, _, _ in second} <= {t for t, _, _ in final}                     # none rerun
    want = {config_hash(c.to_dict()) for c in load_toml(f).configs()}
    assert {h for _, h, _ in final} == want
    assert all(s == "completed" for _, _, s in final)
    assert f"ran {total - len(second)} now, {len(second)} stored before" in out


def test_a_failing_trial_is_stored_with_its_error_and_the_sweep_goes_on(tmp_path, monkeypatch):
    """A trial that raises inside its worker (injected: a sitecustomize in the workers' path makes
    seed 2 raise) is stored as failed with its error; the other trials run."""
    from orchestrator.run.runner import run_sweep
    (tmp_path / "sitecustomize.py").write_text(
        "import orchestrator.run.trial as t\n"
        "_run = t.run_local\n"
        "def run_local(config, *a, **kw):\n"
        "    if config.seed == 2:\n"
        "        raise RuntimeError('injected failure of seed 2')\n"
        "    return _run(config, *a, **kw)\n"
        "t.run_local = run_local\n")
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    f = tmp_path / "f.toml"
    f.write_text('name = "f"\nstrategies = ["random"]\ntrials = 2\nduration_s = 5\n')
    db = tmp_path / "r.db"
    out = run_sweep(load_toml(f), str(db), workers=1, progress=False)
    assert out.ran == 2 and out.failed == 1 and not out.interrupted
    rows = dict(sqlite3.connect(db).execute("SELECT status, error FROM trials").fetchall())
    assert set(rows) == {"completed", "failed"} and "injected failure of seed 2" in rows["failed"]


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_a_worker_that_dies_fails_its_trial_and_the_sweep_goes_on(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL.replace("trials = 8", "trials = 3").replace("duration_s = 15", "duration_s = 100"))
    db = tmp_path / "r.db"
    p = _start(f, db)
    _wait_for(db, 1, p)
    workers = [w for w in _children(p.pid) if "spawn_main" in open(f"/proc/{w}/cmdline").read()]
    assert len(workers) == 1
    os.kill(workers[0], signal.SIGKILL)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    rows = sqlite3.connect(db).execute("SELECT status, error FROM trials").fetchall()
    assert len(rows) == 6
    failed = [e for s, e in rows if s == "failed"]
    assert len(failed) == 1 and "worker process" in failed[0] and "died" in failed[0]
    assert "(1 failed" in out


@pytest.mark.slow
def test_a_zenoh_sweep_gives_the_trials_of_a_local_one(tmp_path):
    f = tmp_path / "z.toml"
    f.write_text('name = "z"\nstrategies = ["rug", "oracle"]\ntrials = 1\nduration_s = 60\n')
    got = {}
    for transport in ("local", "zenoh"):
        db = tmp_path / f"{transport}.db"
        p = gazelab("sweep", str(f), "--workers", "1", "--transport", transport, "--db", str(db), "--quiet")
        assert p.returncode == 0, p.stderr
        got[transport] = sqlite3.connect(db).execute(
            "SELECT strategy, status, objects_placed, fixations, transport FROM trials ORDER BY strategy").fetchall()
    assert [r[:4] for r in got["local"]] == [r[:4] for r in got["zenoh"]]
    assert {r[1] for r in got["zenoh"]} == {"completed"} and {r[4] for r in got["zenoh"]} == {"zenoh"}
