"""The command line: --help on every verb, the results store verbs, the learning verbs."""
import json

import pytest
from tests.helpers import gazelab


@pytest.mark.parametrize("verb", ["", "trial", "sweep", "serve", "router", "learn", "results"])
def test_every_verb_has_help(verb):
    p = gazelab(*([verb] if verb else []), "--help")
    assert p.returncode == 0 and "usage" in p.stdout.lower()
    assert len(p.stdout.splitlines()) > 3


def test_unknown_verb_exits_2_with_one_line():
    p = gazelab("fly")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_results_list_show_query(tmp_path):
    db = str(tmp_path / "r.db")
    p = gazelab("trial", "--duration", "30", "--seed", "2", "--db", db, "--json")
    tid = json.loads(p.stdout)["trial_id"]
    p = gazelab("results", "list", "--db", db)
    assert p.returncode == 0 and tid in p.stdout
    p = gazelab("results", "show", tid, "--db", db)
    assert p.returncode == 0 and json.loads(p.stdout.split("\nevents:")[0])["trial_id"] == tid
    assert "fixation" in p.stdout
    p = gazelab("results", "query", "SELECT strategy, count(*) FROM trials GROUP BY strategy", "--db", db)
    assert p.returncode == 0 and p.stdout.splitlines()[1] == "roundrobin\t1"
    p = gazelab("results", "query", "SELEKT", "--db", db)
    assert p.returncode == 2 and "SQL error" in p.stderr
    p = gazelab("results", "show", "nope", "--db", db)
    assert p.returncode == 2
    p = gazelab("results", "list", "--db", str(tmp_path / "missing.db"))
    assert p.returncode == 2 and "does not exist" in p.stderr


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_learn_qtable_and_om_write_versioned_files(tmp_path):
    q = tmp_path / "q.json"
    p = gazelab("learn", "qtable", "--episodes", "300", "--out", str(q))
    assert p.returncode == 0, p.stderr
    d = json.loads(q.read_text())
    assert d["format"] == "gazelab-qtable" and d["version"] == 1 and d["meta"]["episodes"] == 300
    om = tmp_path / "om.npz"
    p = gazelab("learn", "om", "--out", str(om))
    assert p.returncode == 0, p.stderr
    from services.perception.observation_model import ObservationModel
    m = ObservationModel.load(om)
    assert m.n_bins == 405 and m.meta["range_mode"] == "support_plane"
    # both record the robot description they were learnt for (docs/architecture.md, 'The robot description')
    from robots.description import robot_named
    assert d["meta"]["robot_sha256"] == m.meta["robot_sha256"] == robot_named().sha256
    p = gazelab("learn", "qtable", "--episodes", "0")
    assert p.returncode == 2
    p = gazelab("learn", "qtable", "--robot", "nobot")
    assert p.returncode == 2 and "unknown robot 'nobot'" in p.stderr


@pytest.mark.parametrize("args", [["serve", "sim", "--cpu", "999"], ["router", "--cpu", "999"],
                                  ["serve", "juggler"]])
def test_bad_worker_arguments_exit_2_with_one_line(args):
    p = gazelab(*args)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
