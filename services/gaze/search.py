"""Visual search (Sec. 4.3, Eq. 9): a perceptual action that looks at a part of the table not
seen recently, to find objects that are not yet in visual memory.

Owns the search regions, the search model (the two probabilities of Eq. 9, learnt offline by
`learn_search.py` and shipped as data/search-v1.json), the gain of Eq. 9, and `VisualSearch`,
the wrapper that offers the search to any gaze strategy as one more perceptual action.

  gain_ms^vs = P(obj_new | vm_ms) P(obj_seeing | p_vs, obj_new) [max_a Q(s', a) - Q(s', a_s)]   (9)

s is the arm's state as the gaze models plan for it (its state at its next decision,
`models.arm_view`), s' the same with tableStatus = objectsOnTable, a_s = argmax_a Q(s, a) what
the arm does now. The paper writes the last term max_a Q(s, a); read literally with this
task's values it is never positive (docs/choices.md, "Visual search"), so the current value is
that of the arm's current action in the state the search would reveal.

Search regions: for each arm, REGION_GRID fixation points at the cell centres of its side of
the spawn region (robot description: objects.spawn_x, spawn_y), at object height. The wrapper
remembers, per region, the last fixation whose image contained the region's point (its own
commanded fixations projected with the trial's FoV, `robots.camera.project`); a search for an
arm fixates the region of its side seen least recently. Not in the paper: while memory lacks
an arm's container, the arm may also search for it where the robot description puts it, with
the same gain (P_new = P_see = 1, the new action moveToContainer; SEARCH_CONTAINERS).

How each strategy weighs the search (docs/choices.md): it is available for an arm only when
Eq. 9's gain is positive; RUG compares the gain with its own fixation gain (Eq. 7-8); RU the
value max_a Q(s, a) + gain with its M (Eq. 5-6); Unc the expected uncertainty reduction
P_new P_see [dist(uniform cloud) - dist(after one central observation)] with its Eq. (3);
Random and Round Robin take the search as one more entry of their list of landmarks.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from protocol.messages import ARMS
from robots.camera import look_at, project
from services.arm.qmdp import available_actions as qmdp_available, greedy
from services.gaze.models import arm_view
from services.gaze.strategies import Choice, GazeInput, Strategy, fixation_point
from services.memory import particle_filter as pf
from services.perception.observation_model import geometry
from services.gaze.search_model import (DATA_DIR, DEFAULT_PATH, FORMAT_VERSION, MAX_COUNT,  # noqa: F401  (re-exported)
                                        SearchModel, default_search_model)

PAPER_FOVS = ((60.0, 40.0), (50.0, 35.0), (40.0, 30.0), (35.0, 25.0), (25.0, 20.0))   # Sec. 4.3
REGION_GRID = (2, 1)        # search regions per side: x (near, far) x |y|; see docs/choices.md
SEARCH_CONTAINERS = True    # also search for an arm's container while memory lacks it (not in the paper)


# -- regions ---------------------------------------------------------------------------------

def search_regions(robot) -> dict[str, np.ndarray]:
    """Per arm, the search fixation points (K, 3): cell centres of its side of the spawn region."""
    o = robot.objects
    nx, ny = REGION_GRID
    xs = np.linspace(*o.spawn_x, 2 * nx + 1)[1::2]
    ys = np.linspace(*o.spawn_y, 2 * ny + 1)[1::2]
    z = robot.landmark_height("object")
    out = {}
    for side in ARMS:
        sgn = 1.0 if robot.arms[side].reach_y[1] > 0 else -1.0
        out[side] = np.array([[x, sgn * y, z] for x in xs for y in ys])
    return out


def in_view(robot, fov, fixation, points) -> np.ndarray:
    """Which points (N, 3) the camera sees when fixating `fixation` (3,) as the sim aims it."""
    head = np.asarray(robot.head.position, float)
    pan, tilt = look_at(head, np.asarray(fixation, float))
    pan = float(np.clip(pan, *robot.head.pan_limits))
    tilt = float(np.clip(tilt, *robot.head.tilt_limits))
    return project(head, pan, tilt, np.asarray(points, float), robot.camera.width, robot.camera.height,
                   tuple(fov))[1]


def least_recently_seen(last_seen: np.ndarray) -> int:
    """The region seen longest ago (never seen: -1, first); ties go to the first listed."""
    return int(np.argmin(last_seen))


# -- the model (Eq. 9's probabilities) --------------------------------------------------------

# -- Eq. (9) -----------------------------------------------------------------------------------

def current_action(q_s: np.ndarray, actions, available) -> int:
    """argmax over the available actions of Q(s, a), ties broken as Q-MDP's selection breaks them
    (`qmdp.greedy`): what the arm does now."""
    actions = list(actions)
    return actions.index(greedy({a: q_s[k] for k, a in enumerate(actions) if a in available},
                                [a for a in actions if a in available]))


def gain(p_new: float, p_see: float, q_s, q_s_new, actions, available_now, available_after) -> float:
    """Eq. (9): gain_ms^vs = P(obj_new | vm_ms) P(obj_seeing | p_vs, obj_new)
    [max_a Q(s', a) - Q(s', a_s)], a_s = argmax_a Q(s, a) over the actions available now, the
    max over those available once the new landmark is known.

    q_s: Q(s, .) of the arm's planned state; q_s_new: Q(s', .) (for a new object: tableStatus
    objectsOnTable). When the arm already knows an object, s' = s, nothing new becomes
    available, and the gain is 0."""
    q_s, q_s_new = np.asarray(q_s, float), np.asarray(q_s_new, float)
    a_s = current_action(q_s, actions, available_now)
    after = max(q_s_new[k] for k, a in enumerate(actions) if a in available_after)
    return float(p_new * p_see * max(0.0, after - q_s_new[a_s]))


def state_with_objects(state: tuple[str, str, str]) -> tuple[str, str, str]:
    """s' of Eq. (9): the state the search would reveal (an object on the arm's side)."""
    return (state[0], state[1], "objectsOnTable")


def available_actions(view) -> set[str]:
    """The actions Q-MDP can evaluate for an arm as the gaze plans for it (`qmdp.available_actions`)."""
    return qmdp_available(bool(view.objects), view.container is not None,
                          view.grasp_target is not None and view.hand_xy is not None)


@dataclass(frozen=True)
class Search:
    """One arm's visual-search perceptual action and what each strategy weighs it by."""
    arm: str
    looks_for: str                  # "object" (Eq. 9) or "container" (docs/choices.md)
    target: tuple[float, float, float]
    p_new: float
    p_see: float
    gain: float                     # Eq. (9)
    value: float                    # RU: Q(s, a_s) + gain
    reduction: float                # Unc: P_new P_see (dist(uniform) - dist(one observation))


# -- the wrapper -------------------------------------------------------------------------------

class VisualSearch(Strategy):
    """A gaze strategy with the visual search of Sec. 4.3 as one more perceptual action."""
    reads_arms = True               # Eq. (9) needs each arm's state, whatever the strategy

    def __init__(self, inner: Strategy, robot, config, model: SearchModel | None = None, qtable=None):
        from services.models import load_qtable, load_search
        super().__init__(config.rng("gaze.search"))
        self.inner = inner
        self.name = inner.name
        self.robot = robot
        self.config = config
        self.fov = tuple(config.fov)
        self.model = model or load_search(config, robot)
        self.qtable = qtable or load_qtable(config, robot)
        self.regions = search_regions(robot)
        self.containers = {side: np.array([*getattr(robot.containers, side), robot.landmark_height("container")])
                           for side in ARMS}
        for side, pts in self.regions.items():
            if side not in self.model.regions or not np.allclose(self.model.regions[side], pts):
                raise ValueError(f"the search model's regions for the {side} arm are not this robot's; "
                                 "relearn it with `gazelab learn search`")
        self.last_seen = {side: np.full(len(pts), -1) for side, pts in self.regions.items()}
        self.fixations = 0
        self._searched = False          # Round Robin: the search entry was the last one taken
        self._spread_drop: float | None = None
        x, y = robot.head.home_fixation
        self.fixated((x, y, robot.landmark_height("object")))          # the sim's first fixation

    def fixated(self, target) -> None:
        """Note a fixation: every region whose point falls in its image was seen now."""
        for side, pts in self.regions.items():
            self.last_seen[side][in_view(self.robot, self.fov, target, pts)] = self.fixations
        self.fixations += 1

    def spread_drop(self) -> float:
        """dist(uniform cloud over the table) - E[dist after one observation at the centre of view],
        with the memory's own first look (`pf.first_look`, Sec. 3.4.1); computed once, with a fixed generator."""
        if self._spread_drop is None:
            from services.models import load_om
            om = load_om(self.config, self.robot)
            rng = np.random.default_rng(0)
            t, head = self.robot.table, np.asarray(self.robot.head.position, float)
            truth = np.array([np.mean(t.x), 0.0])
            g = np.array([*truth, self.robot.landmark_height("object")])
            b = om.bins(geometry(head, g, g))[None].repeat(32, 0)                        # (32,)
            cloud = np.stack([pf.uniform(rng, t.x, t.y, self.config.particles) for _ in range(32)])  # (32, J, 2)
            omega = om.sample(rng, np.broadcast_to(truth, (32, 2)), b, 1, self.config.noise)[:, 0]
            mu, cov = om.density(b, self.config.noise)
            post = pf.first_look(rng, omega - mu, cov, t.x, t.y, self.config.particles)    # memory's first look
            self._spread_drop = float(pf.spread(cloud).mean() - pf.spread(post).mean())
        return self._spread_drop

    def candidates(self, inp: GazeInput) -> list[Search]:
        """Each arm's searches whose gain (Eq. 9) is positive: for a new object, at the region of
        its side seen least recently; for its container while memory lacks it, where the robot
        description puts it (SEARCH_CONTAINERS)."""
        means = {i: pf.mean(p) for i, p in inp.landmarks.items()}
        acts = self.qtable.actions
        out = []
        for side in ARMS:
            v = arm_view(self.robot, side, inp.arms.get(side), means, inp.kinds)
            q_s = self.qtable.values(v.state)
            now = available_actions(v)
            value_now = float(q_s[current_action(q_s, acts, now)])
            region = least_recently_seen(self.last_seen[side])
            looks = [("object", self.model.prob_new(self.fov, len(v.objects)),
                      self.model.prob_see(self.fov, side, region), self.qtable.values(state_with_objects(v.state)),
                      now | {"moveToObject"}, self.regions[side][region])]
            if SEARCH_CONTAINERS and v.container is None:
                looks.append(("container", 1.0, 1.0, q_s, now | {"moveToContainer"}, self.containers[side]))
            for what, p_new, p_see, q_new, after, target in looks:
                g = gain(p_new, p_see, q_s, q_new, acts, now, after)
                if g > 0:
                    out.append(Search(side, what, tuple(float(c) for c in target), p_new, p_see, g, value_now + g,
                                      p_new * p_see * self.spread_drop() if self.name == "unc" else 0.0))
        return out

    def choose(self, inp):
        cands = self.candidates(inp)
        choice = self.pick(inp, cands) if cands else self.inner.choose(inp)
        self._searched = choice.search
        target = fixation_point(self.robot, choice, inp)
        self.fixated(target)
        return choice if choice.search else replace(choice, target=target)

    def pick(self, inp: GazeInput, cands: list[Search]) -> Choice:
        """The strategy's choice with the search among its perceptual actions."""
        ids = list(inp.landmarks)
        name = self.inner.name
        if name in ("random", "roundrobin"):
            best = max(cands, key=lambda c: c.gain)
            if name == "random":
                take = int(self.rng.integers(len(ids) + 1)) == len(ids)     # one more entry of the list
            else:                   # the search is the entry after the last landmark in memory
                last = getattr(self.inner, "last", None)
                take = not ids or (not self._searched and (last is None or last not in ids or last == ids[-1]))
            return self.search(best, best.gain) if take else self.inner.choose(inp)
        choice = self.inner.choose(inp)
        key = {"rug": lambda c: c.gain, "ru": lambda c: c.value, "unc": lambda c: c.reduction}[name]
        best = max(cands, key=key)
        if choice.score is None or key(best) > choice.score:
            return self.search(best, key(best), choice.candidates)
        return choice

    @staticmethod
    def search(c: Search, score: float, candidates=None) -> Choice:
        return Choice(None, c.arm, score, candidates, target=c.target, search=True)


def with_visual_search(strategy: Strategy, robot, config, **kw) -> Strategy:
    """The strategy itself, or with the visual search when the trial has it on (Sec. 4.3)."""
    if getattr(config, "visual_search", "off") != "on" or strategy.name == "oracle":
        return strategy         # the oracle's memory holds every object already: nothing to search for
    return VisualSearch(strategy, robot, config, **kw)
