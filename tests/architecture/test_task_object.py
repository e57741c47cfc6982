"""The task is an object, not a string (issue 18, item 3): pick & place and Johansson's task are each
one `robots.tasks.registry.Task`, found by name, and every floor's per-task part is in a table keyed
by that name. No code outside a task's own modules compares a task's name: a comparison that
creeps back fails `test_no_task_name_is_compared_outside_the_tasks_modules`."""
import ast
from pathlib import Path

import pytest

from orchestrator import tasks as orchestrator_tasks
from orchestrator.run.services import ROLES, roles
from protocol import config as protocol_config
from robots.tasks import registry

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("protocol", "robots", "services", "orchestrator")
NAMES = set(registry.TASKS)


def _own(path: Path) -> bool:
    """A task's own module: the task descriptions, the orchestrator's task table, Johansson's modules."""
    rel = path.relative_to(REPO).as_posix()
    return rel.startswith("robots/tasks/") or rel == "orchestrator/tasks.py" or path.name.startswith("johansson")


def _names_a_task(node) -> bool:
    """A string constant that is a task's name, or a literal tuple/list/set holding one."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and node.value in NAMES
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return any(_names_a_task(e) for e in node.elts)
    return False


def _is_task(node) -> bool:
    """An expression that is a task's name: x.task, task, TASK, cfg.get("task"), s["task"]."""
    if isinstance(node, ast.Name):
        return "task" in node.id.lower()
    if isinstance(node, ast.Attribute):
        return node.attr.lower() == "task"
    if isinstance(node, ast.Call):
        return any(isinstance(a, ast.Constant) and a.value == "task" for a in node.args)
    if isinstance(node, ast.Subscript):
        return isinstance(node.slice, ast.Constant) and node.slice.value == "task"
    return False


def comparisons(source: str) -> list[int]:
    """The lines of `source` that compare a task's name (==, !=, is, or `in` a literal of names)."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Compare):
            continue
        operands = [node.left, *node.comparators]
        if any(_names_a_task(o) for o in operands):
            lines.append(node.lineno)
        elif any(isinstance(op, (ast.Eq, ast.NotEq, ast.Is, ast.IsNot)) for op in node.ops) and \
                any(_is_task(o) for o in operands):
            lines.append(node.lineno)
    return lines


@pytest.mark.parametrize("code", [
    'if config.task == "johansson": pass',
    'x = cfg.get("task", "pickplace") != "pickplace"',
    'ok = task in ("", "pickplace", None)',
    'j = trials.task == TASK',
    'if s["task"] == other: pass',
])
def test_the_check_sees_a_name_comparison(code):
    assert comparisons(code) == [1]


@pytest.mark.parametrize("code", [
    'world = WORLDS[config.task](config, robot)',
    'if config.task not in WORLDS: pass',
    'ok = task_named(task).one_arm',
])
def test_the_check_lets_a_lookup_by_name_pass(code):
    assert comparisons(code) == []


def test_no_task_name_is_compared_outside_the_tasks_modules():
    found = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            if _own(path):
                continue
            found += [f"{path.relative_to(REPO)}:{n}" for n in comparisons(path.read_text())]
    assert found == [], "compare the task object's facts (robots/tasks/registry.py, orchestrator/tasks.py), " \
                        "not the task's name: " + ", ".join(found)


def test_every_floor_knows_the_same_tasks():
    """The wire contract's list, the task objects and each floor's table by task name agree."""
    from robots.sapien_sim.driver import WORLDS
    from services.arm.learning_env import LEARNING_ENVS
    from services.gaze.models import TASK_VIEWS

    assert tuple(registry.TASKS) == protocol_config.TASKS
    assert registry.DEFAULT.name == protocol_config.DEFAULT_TASK == protocol_config.TrialConfig().task
    for table in (protocol_config.TASK_FIELDS, orchestrator_tasks.HOOKS, TASK_VIEWS, LEARNING_ENVS, WORLDS):
        assert set(table) == NAMES
    for name, task in registry.TASKS.items():
        assert task.name == task.smdp.name == name
        assert orchestrator_tasks.task_hooks(name).task is task


def test_the_task_object_says_which_arms_act():
    assert registry.task_named("pickplace").arms == ("left", "right")
    assert registry.task_named("johansson").arms == ("right",)          # robots/tasks/johansson.toml
    assert roles("pickplace") == ROLES
    assert roles("johansson") == ("sim", "perception", "memory", "arm-right", "gaze")
    assert registry.task_named("") is registry.task_named(None) is registry.DEFAULT
    with pytest.raises(ValueError, match="unknown task 'chess'; choose one of: pickplace, johansson"):
        registry.task_named("chess")
