"""gazelab report and analyze end to end: a constructed store with known verdicts, a small real
sweep, and bad input (exit 2, one line)."""
import hashlib
import json
import re

import pytest

from orchestrator.cli import main
from orchestrator.results.store import open_store, store_trial
from protocol.config import TrialConfig
from tests.helpers import gazelab, verdicts
from tests.stores import OFFSETS, constructed_store, store_constructed

def _claims(md: str) -> dict:
    return verdicts(md, r"4\.\d\.1")


def test_report_of_a_constructed_store_gives_the_known_verdicts(tmp_path, capsys):
    db = tmp_path / "c.db"
    constructed_store(db)
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    assert main(["report", "--db", str(db), "--sweep", "paper", "--out", str(tmp_path / "rep")]) == 0
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before          # read-only
    md = (tmp_path / "rep" / "report.md").read_text()
    v = _claims(md)
    assert v["RUG outperforms all other schemes, except at 2.5 and 3.0 cm (i.e. at 0.5-2.0 cm)"] == "holds"
    assert v["At 2.5 and 3.0 cm the Unc strategy performs better than RUG"] == "holds"
    assert v["RU performs better than Unc at 0.5 and 1.0 cm"] == "does not hold"
    assert v["At 2.5 and 3.0 cm RUG differs significantly from RU (p < .002)"] == "not significant"
    assert v["RUG outperforms all other schemes (at every noise factor)"] == "no data"
    assert v["RUG outperforms all other strategies (at every FoV)"] == "no data"
    assert "## Failed trials (1)" in md and "no answer from gaze" in md
    assert md.index("Experiment sensitivity (sweep paper)") < md.index("Experiment noise (sweep paper)")   # Sec. 4 order
    assert "| strategy x value |" in md and "RUG vs Round Robin" in md
    assert "Oracle" in md and len(list((tmp_path / "rep").glob("*.png"))) == 2
    assert "2 experiment(s)" in capsys.readouterr().out


def _real_sweep(db):
    from orchestrator.run.trial import run_local

    con = open_store(db)
    for s in ("rug", "roundrobin"):
        for seed in (1, 2):
            cfg = TrialConfig(strategy=s, seed=seed, duration_s=60.0, sweep="mini")
            res = run_local(cfg)
            store_trial(con, cfg.to_dict(), res.summary, res.events, "local")
    con.close()


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_report_and_analyze_from_a_small_real_sweep(tmp_path):
    db = tmp_path / "r.db"
    _real_sweep(db)
    out = tmp_path / "out"
    p = gazelab("report", "--db", str(db), "--sweep", "mini", "--out", str(out))
    assert p.returncode == 0, p.stderr
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    srcs = re.findall(r"""src=['"]([^'"]*)""", html)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r"<link|<script|@import|url\(", html)
    for name in re.findall(r"\]\((fig-[^)]+\.png)\)", md):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "RUG vs Round Robin" in md and "reach decisions with a fresh look" in md

    p = gazelab("analyze", "--db", str(db), "--where", "strategy = 'rug'", "--json")
    assert p.returncode == 0, p.stderr
    j = json.loads(p.stdout)
    assert j["trials"] == 2 and list(j["strategies"]) == ["rug"]
    f = j["strategies"]["rug"]
    for k in ("reach_fresh", "reach_success", "arm_idle", "fix_container", "fix_repeat"):
        assert f[k] is None or 0.0 <= f[k] <= 1.0
    assert f["n"]["fixations"] > 10 and f["n"]["sim_s"] == pytest.approx(120.0)


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    db = tmp_path / "c.db"
    constructed_store(db)
    (tmp_path / "afile").write_text("x")
    cases = [("report", "--db", str(tmp_path / "missing.db"), "--out", str(tmp_path / "o")),
             ("report", "--db", str(db), "--sweep", "nope", "--out", str(tmp_path / "o")),
             ("report", "--db", str(db), "--out", str(tmp_path / "afile")),
             ("report", "--db", str(tmp_path / "afile"), "--out", str(tmp_path / "o")),
             ("report", "--db", str(db)),
             ("analyze", "--db", str(db), "--where", "no_such_column = 1"),
             ("analyze", "--db", str(db), "--where", "1; DROP TABLE trials"),
             ("analyze", "--db", str(db), "--where", "seed = 999"),
             ("analyze", "--db", str(db), "--sweep", "nope")]
    for args in cases:
        capsys.readouterr()
        assert main(list(args)) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, (args, err)
    p = gazelab(*cases[0])               # and as a process: one line, no traceback
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "does not exist" in p.stderr
    con = open_store(db)
    assert con.execute("SELECT count(*) FROM trials").fetchone()[0] > 0


@pytest.mark.parametrize("verb", ["report", "analyze"])
def test_report_and_analyze_have_help(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--help"])
    assert e.value.code == 0 and "--db" in capsys.readouterr().out


def test_the_ablation_table_stars_a_switch_whose_ci_leaves_the_defaults(tmp_path, capsys):
    """Rows: the defaults and each switch; a * where the alternative's CI misses the defaults'."""
    db = str(tmp_path / "abl.db")
    con = open_store(db)
    for seed, o in enumerate(OFFSETS, 1):
        for s in ("rug", "random"):
            store_constructed(con, TrialConfig(strategy=s, seed=seed, sweep="ablation"), 10 + o, "ablation-defaults")
            # the switch halves RUG's score, leaves Random's as it is
            store_constructed(con, TrialConfig(strategy=s, seed=seed, sweep="ablation", forgetting="once"),
                   (5 if s == "rug" else 10) + o, "ablation-forgetting=once")
    con.close()
    assert main(["report", "--db", db, "--sweep", "ablation", "--out", str(tmp_path / "r")]) == 0
    md = (tmp_path / "r" / "report.md").read_text()
    table = md.split("## Ablation")[1].split("\n## ")[0]
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]] for r in table.splitlines()
            if r.startswith("| ") and not r.startswith("| reading")}
    assert list(rows) == ["defaults", "forgetting=once"]
    rug, rnd = rows["forgetting=once"]
    assert rug.startswith("5.00") and rug.endswith("*") and rnd.startswith("10.00") and not rnd.endswith("*")
    assert not any(c.endswith("*") for c in rows["defaults"])


def test_an_interfered_trial_is_shown_by_the_report_and_results_list(tmp_path, capsys):
    """Issue 19, item 2: a trial messages were rejected in says so where its results are read."""
    import sqlite3

    db = tmp_path / "c.db"
    constructed_store(db)
    line = "3 messages rejected (sim 3); the first, by sim: arm_command names arm 'right'"
    with sqlite3.connect(db) as con:
        tid = con.execute("SELECT trial_id FROM trials WHERE experiment='noise' AND status='completed' "
                          "ORDER BY trial_id LIMIT 1").fetchone()[0]
        con.execute("UPDATE trials SET interference=? WHERE trial_id=?", (line, tid))
    assert main(["report", "--db", str(db), "--sweep", "paper", "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "1 trials were interfered with" in md and "## Interfered trials (1)" in md
    assert tid in md.split("## Interfered trials (1)")[1] and "names arm 'right'" in md
    capsys.readouterr()
    assert main(["results", "list", "--db", str(db)]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].endswith("interfered")
    assert [r for r in rows if "yes: 3 messages rejected" in r] == [r for r in rows if r.startswith(tid)]
    assert sum(r.endswith("  -") for r in rows) == len(rows) - 2          # the others: nothing rejected
