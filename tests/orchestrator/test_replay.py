"""`gazelab replay` (orchestrator/report/replay.py, scene.py) and the clouds stored for it
(orchestrator/results/snapshots.py): a stored trial renders as PNG, GIF and MP4; what a picture
draws (read back from its matplotlib artists) is what the event log and the stored clouds say at
that moment; the storage is bounded; bad input exits 2 with one line; the report shows a picture
per strategy."""
import json
import sqlite3

import numpy as np
import pytest

from orchestrator.report import replay
from orchestrator.report.selection import connect_ro
from orchestrator.results import snapshots as snap
from tests.helpers import gazelab


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """One 60 s RUG trial on the kinematic driver, stored: (db, trial id)."""
    db = tmp_path_factory.mktemp("replay") / "r.db"
    p = gazelab("trial", "--strategy", "rug", "--driver", "kinematic", "--seed", "3", "--duration", "60",
                "--db", db, "--json")
    assert p.returncode == 0, p.stderr
    return db, json.loads(p.stdout.strip().splitlines()[-1])["trial_id"]


def _trial(stored):
    con = connect_ro(str(stored[0]))
    try:
        return replay.load(con, stored[1])
    finally:
        con.close()


def _markers(ax, marker, ms=None):
    """(x, y) table coordinates of the picture's Line2D markers of a kind (the axes plot y, x)."""
    out = []
    for ln in ax.get_lines():
        if ln.get_marker() == marker and (ms is None or ln.get_markersize() == ms):
            ys, xs = ln.get_xdata(), ln.get_ydata()
            out += [(float(x), float(y)) for x, y in zip(xs, ys)]
    return out


def _close(a, b, tol=1e-9):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.allclose(a, b, rtol=0, atol=tol)


@pytest.mark.slow     # draws a GIF and an MP4 of several pictures: in `make test-slow`
def test_a_stored_trial_renders_as_png_gif_and_mp4(stored, tmp_path):
    db, tid = stored
    p = gazelab("replay", tid, "--db", db, "--out", tmp_path / "a.png", "--at", "20")
    assert p.returncode == 0, p.stderr
    from PIL import Image
    with Image.open(tmp_path / "a.png") as im:
        assert im.format == "PNG" and im.size[0] > 600
    p = gazelab("replay", tid, "--db", db, "--out", tmp_path / "a.gif", "--from", "10", "--to", "25")
    assert p.returncode == 0, p.stderr
    n = len(_trial(stored).timeline.frame_times(10, 25))
    with Image.open(tmp_path / "a.gif") as im:
        assert im.format == "GIF" and im.n_frames == n > 3          # one picture per fixation in the span
    p = gazelab("replay", tid, "--db", db, "--out", tmp_path / "a.mp4", "--from", "10", "--to", "25")
    assert p.returncode == 0, p.stderr
    import cv2
    cap = cv2.VideoCapture(str(tmp_path / "a.mp4"))
    ok, frame = cap.read()
    assert ok and frame.shape[1] > 600 and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n
    cap.release()


def test_the_picture_shows_what_the_log_says_at_that_time(stored):
    trial = _trial(stored)
    fixations = trial.timeline.fixations
    checked = 0
    for k in range(1, len(fixations) - 1, 3):
        f, nxt = fixations[k], fixations[k + 1]
        at = f["t"] + 1.0                       # a moment within the saccade to the next fixation
        scene = trial.timeline.at(at)
        fig, drawn = replay.draw(trial, scene)
        ax = fig.axes[0]
        # the last fixation (its target, and the field of view around it) and the one chosen (x)
        assert _close(_markers(ax, "o", 4), [f["data"]["target"][:2]])
        assert _close(_markers(ax, "x"), [nxt["data"]["target"][:2]])
        # the clouds are those stored for the look at f; the gaze aimed the next fixation at the mean
        # of the chosen landmark's cloud, so the drawn mean of it is the logged target (float32)
        assert scene.clouds_t == pytest.approx(f["t"])
        means = dict(zip([lm["id"] for lm in scene.clouds], _markers(ax, "+")))
        if nxt["data"]["landmark"] is not None:
            assert _close(means[nxt["data"]["landmark"]], nxt["data"]["target"][:2], 1e-5)
            checked += 1
        # each hand: where the log's actions put it (an action that ended: at its target)
        hands = _markers(ax, "o", 12)
        assert _close(hands, [drawn.hands[a] for a in scene.arms])
        for arm, s in scene.arms.items():
            acts = [e for e in trial.events if e["source"] == arm and e["kind"] == "action" and e["t"] <= at]
            last = acts[-1]["data"] if acts else None
            assert s.action == (last and last["action"])
            if last and last["action"] in ("moveToObject", "moveToContainer") and acts[-1]["t"] + last["duration"] <= at:
                assert _close(drawn.hands[arm], last["target"])
        # the bars: each arm's best candidate and score from the decision logged at that frame
        dec = [e["data"] for e in trial.events if e["kind"] == "decision" and f["seq"] < e["seq"] < nxt["seq"]]
        assert drawn.bars == {a: (c["landmark"], c["score"]) for a, c in dec[0]["arms"].items() if c is not None}
        heights = [r.get_height() for r in fig.axes[1].patches]
        assert heights == pytest.approx([v for _, v in drawn.bars.values()])
    assert checked >= 3


def test_the_stored_clouds_are_thinned_deterministic_and_bounded(stored):
    db, tid = stored
    con = sqlite3.connect(db)
    rows = con.execute("SELECT seq, t, data FROM snapshots WHERE trial_id=? ORDER BY seq", (tid,)).fetchall()
    fixations = con.execute("SELECT count(*) FROM events WHERE trial_id=? AND kind='fixation'", (tid,)).fetchone()[0]
    con.close()
    assert len(rows) == fixations                       # one snapshot per fixation (per frame event)
    assert sum(len(b) for _, _, b in rows) <= snap.MAX_BYTES
    for _, _, blob in rows:
        for lm in snap.decode(blob):
            assert lm["particles"].shape == (snap.THIN, 2) and lm["n"] == 300
    # the thinning draws nothing: the same beliefs give the same bytes, and the kept particles are
    # the cloud's at fixed indices (to 0.1 mm); mean and covariance are the whole cloud's
    rng = np.random.default_rng(0)
    cloud = rng.normal([0.4, 0.1], 0.01, (300, 2)).astype(np.float32)
    msg = {"seq": 5, "t": 2.0, "landmarks": [{"id": "obj-1", "kind": "object", "particles": cloud, "last_seen": 1.0}]}
    a, b = snap.encode(snap.from_beliefs(msg)), snap.encode(snap.from_beliefs(msg))
    assert a == b
    lm = snap.decode(a)[0]
    assert lm["particles"] == pytest.approx(cloud[snap.thin_indices(300)], abs=0.6e-4)
    assert lm["mean"] == pytest.approx(cloud.astype(float).mean(0))
    assert lm["cov"] == pytest.approx(np.cov(cloud.astype(float).T, bias=True))
    # the cap: past MAX_BYTES a trial's snapshots are not kept
    rec = snap.Recorder(max_bytes=3 * len(a))
    for s in range(10):
        rec.add({**msg, "seq": s})
    rec.add({**msg, "seq": 0})                          # a repeat: once
    assert len(rec.rows) == 3 and rec.dropped == 7 and rec.bytes <= 3 * len(a)


def test_the_snapshots_covariance_is_np_cov_to_the_bit():
    """snapshots._cov takes np.cov's own steps without its argument handling (issue 21): the same
    bits for clouds of every size, tight and wide, float32 particles and float64."""
    rng = np.random.default_rng(1)
    for k in range(400):
        j = int(rng.integers(2, 700))
        p = rng.normal(rng.normal(0, 0.3, 2), rng.uniform(1e-4, 0.05), (j, 2))
        if k % 2:
            p = p.astype(np.float32).astype(float)
        assert snap._cov(p).tobytes() == np.cov(p.T, bias=True).tobytes()
    assert not snap.thin_indices(300).flags.writeable        # cached, shared: nobody may change it


@pytest.mark.parametrize("args, says", [
    (["tnosuchtrial", "--out", "x.png"], "no trial 'tnosuchtrial'"),
    (["TID", "--out", "x.png", "--at", "999"], "--at 999 is outside"),
    (["TID", "--out", "x.png", "--at", "-1"], "--at -1 is outside"),
    (["TID", "--out", "x.gif", "--from", "30", "--to", "10"], "--from 30 is after --to 10"),
    (["TID", "--out", "x.jpg"], "unknown extension '.jpg'"),
    (["TID", "--out", "x.gif", "--at", "3"], "--at draws one moment"),
    (["TID", "--out", "x.png", "--from", "3"], "--from/--to draw a span"),
])
def test_bad_input_exits_2_with_one_line(stored, tmp_path, args, says):
    db, tid = stored
    args = [a.replace("TID", tid) if a == "TID" else (str(tmp_path / a) if a.startswith("x.") else a) for a in args]
    p = gazelab("replay", *args, "--db", db)
    assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not list(tmp_path.glob("x.*"))


def test_the_report_shows_a_picture_per_strategy(stored, tmp_path):
    db, tid = stored
    p = gazelab("report", "--db", db, "--out", tmp_path / "rep")
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Pictures of a trial (Fig. 1c-f)" in md and "(replay-rug.png)" in md and tid in md
    assert (tmp_path / "rep" / "replay-rug.png").stat().st_size > 10_000
    html = (tmp_path / "rep" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == md.count("![")       # every figure inline, the picture too


@pytest.mark.slow
def test_the_clouds_reach_the_orchestrator_over_zenoh_as_locally(tmp_path):
    """Over Zenoh the orchestrator reads the frame beliefs too (its login may: protocol/graph.py), and
    the snapshots stored are byte for byte those of the same trial run in one process."""
    db = tmp_path / "z.db"
    ids = {}
    for transport in ("local", "zenoh"):
        p = gazelab("trial", "--strategy", "ru", "--driver", "kinematic", "--seed", "4", "--duration", "30",
                    "--transport", transport, "--db", db, "--json")
        assert p.returncode == 0, p.stderr
        ids[transport] = json.loads(p.stdout.strip().splitlines()[-1])["trial_id"]
    con = sqlite3.connect(db)
    got = {t: con.execute("SELECT seq, t, data FROM snapshots WHERE trial_id=? ORDER BY seq", (i,)).fetchall()
           for t, i in ids.items()}
    con.close()
    assert len(got["zenoh"]) > 5 and got["zenoh"] == got["local"]


def test_a_store_from_before_schema_5_gains_the_table_and_its_trials_draw_without_clouds(stored, tmp_path):
    import shutil

    from orchestrator.results.store import SCHEMA_VERSION, open_store
    db = tmp_path / "old.db"
    shutil.copy(stored[0], db)
    con = sqlite3.connect(db)
    con.execute("DROP TABLE snapshots")                 # as a store of schema 4 was
    con.execute("PRAGMA user_version=4")
    con.commit()
    con.close()
    p = gazelab("replay", stored[1], "--db", db, "--out", tmp_path / "old.png")
    assert p.returncode == 0 and "no clouds stored for this trial" in p.stdout, p.stderr
    assert (tmp_path / "old.png").stat().st_size > 10_000
    open_store(db).close()                              # opened for writing: migrated
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 5
    assert con.execute("SELECT count(*) FROM snapshots").fetchone()[0] == 0
    con.close()
