"""The CLI edge (issue 9): every bad invocation exits 2 with one line on stderr, prints nothing on
stdout and writes nothing. The table holds the cases found failing (marked `found`) and the ones
that already passed. Run in-process: nothing here starts a trial."""
import signal
import sqlite3
import subprocess

import pytest

from orchestrator import cli
from orchestrator.results import store
from tests.helpers import GAZELAB, gazelab

FOUND = "found"       # a traceback, or accepted, when the issue was filed

# (arguments, a word the one line must hold, found?)  {db}: a fresh path; {dir}: a folder;
# {foreign}: an SQLite file without our schema; {text}: a text file; {locked}: a store being written
CASES = [
    # trial: strategy, task, transport, range mode
    ("trial --strategy best", "strategy", ""),
    ("trial --task juggling", "task", ""),
    ("trial --transport pigeon", "transport", ""),
    ("trial --range-mode sonar", "range-mode", ""),
    ("trial --unknown-flag 1", "unrecognized", ""),
    # seeds in [0, 2^63)
    ("trial --seed -1", "seed", FOUND),
    ("trial --seed 9223372036854775808", "seed", FOUND),
    ("trial --seed 18446744073709551616", "seed", FOUND),
    ("trial --seed 1000000000000000000000000000000", "seed", FOUND),
    ("trial --seed abc", "int", ""),
    ("trial --seed 1.5", "int", ""),
    # threshold, noise: finite, bounded
    ("trial --threshold 0", "threshold", ""),
    ("trial --threshold -1", "threshold", ""),
    ("trial --threshold abc", "float", ""),
    ("trial --threshold inf", "threshold", FOUND),
    ("trial --threshold 1e308", "threshold", FOUND),
    ("trial --threshold nan", "threshold", ""),
    ("trial --noise 0", "noise", ""),
    ("trial --noise -2", "noise", ""),
    ("trial --noise inf", "noise", FOUND),
    ("trial --noise 1e308", "noise", FOUND),
    ("trial --noise nan", "noise", ""),
    # field of view: within the camera's range (6x4 to 60x40)
    ("trial --fov 0x40", "fov", ""),
    ("trial --fov 60", "fov", ""),
    ("trial --fov axb", "fov", ""),
    ("trial --fov 60x200", "fov", ""),
    ("trial --fov 60x40x1", "fov", ""),
    ("trial --fov -60x40", "fov", ""),
    ("trial --fov 1e-300x40", "fov", FOUND),
    ("trial --fov 60x1e-300", "fov", FOUND),
    ("trial --fov 90x40", "fov", FOUND),
    ("trial --fov 5x3", "fov", FOUND),
    ("trial --fov nanx40", "fov", ""),
    # duration: what the spawner can serve
    ("trial --duration 0", "duration", ""),
    ("trial --duration -5", "duration", ""),
    ("trial --duration abc", "float", ""),
    ("trial --duration 1e-300", "duration", FOUND),
    ("trial --duration 1e9", "duration", FOUND),
    ("trial --duration 901", "duration", FOUND),
    ("trial --duration inf", "duration", ""),
    ("trial --duration nan", "duration", ""),
    # the store
    ("trial --db {dir}", "directory", ""),
    ("trial --db {dir}/no/such/r.db", "does not exist", ""),
    ("trial --db {foreign}", "gazelab schema", FOUND),
    ("trial --db {text}", "not an SQLite", ""),
    ("trial --db {locked}", "locked", FOUND),
    # sweep
    ("sweep slow", "unknown sweep", ""),
    ("sweep --trials 0", "trials", ""),
    ("sweep --trials abc", "int", ""),
    ("sweep --workers 0", "workers", ""),
    ("sweep --duration 0", "duration", ""),
    ("sweep --duration 1e9", "duration", FOUND),
    ("sweep --db {foreign}", "gazelab schema", FOUND),
    # serve, router
    ("serve juggler", "unknown role", ""),
    ("serve arm", "arm-left or arm-right", ""),
    ("serve", "ROLE", ""),
    ("serve sim --id a/b", "--id", FOUND),
    ("serve sim --id *", "--id", FOUND),
    ("serve sim --connect garbage", "endpoint", FOUND),
    ("serve sim --connect tcp/127.0.0.1:99999", "endpoint", FOUND),
    ("serve sim --lease-ms 0", "lease", FOUND),
    ("serve sim --lease-ms -5", "lease", FOUND),
    ("serve sim --lease-ms 499", "lease", FOUND),
    ("serve sim --lease-ms abc", "int", ""),
    ("serve sim --cpu 999", "cpu", ""),
    ("serve sim --secrets {dir}", "no credentials", ""),
    ("serve sim --secrets {dir}/none", "no credentials", ""),
    ("router --secrets {text}", "cannot make secrets", ""),
    ("router --listen garbage", "endpoint", FOUND),
    ("router --listen tcp/127.0.0.1", "endpoint", FOUND),
    ("router --cpu 999", "cpu", ""),
    # learn
    ("learn juggling", "what", ""),
    ("learn qtable --episodes 0", "episodes", ""),
    ("learn qtable --episodes 100000000", "episodes", ""),
    ("learn qtable --task juggling", "task", ""),
    ("learn qtable --task bogus", "choose one of: pickplace, johansson", ""),
    ("learn qtable --task johansson --rule uniform-start", "one learning-episode rule", ""),
    ("learn qtable --seed -1", "seed", FOUND),
    ("learn qtable --out {dir}/no/such/q.json", "does not exist", FOUND),
    ("learn om --out {dir}", "directory", FOUND),
    # results
    ("results fly", "action", ""),
    ("results list --db {db}", "does not exist", ""),
    ("results list --db {text}", "not an SQLite", FOUND),
    ("results show x --db {text}", "not an SQLite", FOUND),
    ("results list --db {foreign}", "gazelab schema", FOUND),
    ("results show --db {store}", "trial id", ""),
    ("results show nope --db {store}", "no trial", ""),
    ("results query --db {store}", "SQL", ""),
    ("results query SELEKT --db {store}", "SQL error", ""),
    # the verb itself
    ("fly", "invalid choice", ""),
    ("", "required", ""),
]


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("edge")
    foreign = tmp_path / "foreign.db"
    sqlite3.connect(foreign).executescript("CREATE TABLE accounts (id INTEGER, owner TEXT);")
    text = tmp_path / "notes.txt"
    text.write_text("not a database\n" * 10)
    st = tmp_path / "store.db"
    store.open_store(st).close()
    locked = tmp_path / "locked.db"
    store.open_store(locked).close()
    holder = sqlite3.connect(locked, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    yield {"foreign": foreign, "text": text, "store": st, "locked": locked}
    holder.close()


@pytest.fixture
def files(shared, tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    return {**shared, "db": tmp_path / "fresh.db", "dir": d}


@pytest.fixture
def handlers():
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.mark.parametrize("line, word, found", CASES, ids=[c[0] or "(none)" for c in CASES])
def test_a_bad_invocation_exits_2_with_one_line(line, word, found, files, handlers, capsys, monkeypatch):
    monkeypatch.setattr(store, "BUSY_TIMEOUT_S", 0.2)
    before = {k: (p.read_bytes() if p.is_file() else None) for k, p in files.items()}
    rc = cli.main([a.format(**files) for a in line.split()])
    out, err = capsys.readouterr()
    assert rc == 2, (out, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert word.lower() in err.lower(), err
    assert out == ""
    assert not files["db"].exists()                                   # nothing stored
    for k in ("foreign", "text", "store"):
        assert files[k].read_bytes() == before[k], k                  # nor changed
    assert list(files["dir"].iterdir()) == []


def test_the_table_holds_every_case_the_issue_names():
    assert sum(c[2] == FOUND for c in CASES) >= 27 and len(CASES) >= 67


def test_a_busy_endpoint_exits_2_with_one_line(tmp_path):
    import socket
    with socket.socket() as s:                       # a port already taken on loopback
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = gazelab("router", "--listen", f"tcp/127.0.0.1:{port}", "--secrets", tmp_path / "s", timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "Address already in use" in p.stderr


def test_output_into_a_closed_pipe_ends_quietly(tmp_path):
    # found: `gazelab results show ID | head` ended in a BrokenPipeError traceback
    db = tmp_path / "r.db"
    con = store.open_store(db)
    from protocol.config import TrialConfig
    cfg = TrialConfig()
    summary = {"trial_id": "tp", **cfg.summary_fields(), "status": "completed"}
    events = [{"seq": i, "t": float(i), "source": "gaze", "kind": "fixation", "data": {"i": i}} for i in range(50)]
    store.store_trial(con, cfg.to_dict(), summary, events, "local")
    con.close()
    for verb in (["show", "tp"], ["list"], ["query", "SELECT * FROM events"]):
        p = subprocess.Popen([*GAZELAB, "results", *verb, "--db", str(db)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        p.stdout.close()                              # the reader is gone before anything is written
        err = p.stderr.read().decode()
        assert p.wait(timeout=60) == 0 and err == "", err
