"""The one-step look-ahead gaze models of Sec. 3.5: Unc (Eq. 3), RU (Eq. 4-6), RUG (Eq. 7-8).

Each imagines fixating every landmark e_i in visual memory at mean(G_i), samples O imaginary
observations ω_o from the OM (a hypothetical true position drawn from G_i plus the OM's noise
for a landmark at the centre of view), and updates a copy of G_i with each, exactly as the
visual memory would (`particle_filter.update`). All landmarks and observations are imagined in
one batch: particles (landmarks, O, J, 2).

The motor systems are the two arms. What the gaze knows of an arm is its last arm_command:
its SMDP state and the action under way; the models plan for the arm's next decision, i.e.
the state that action leads to (`smdp.pickplace_effect`), with the landmarks that arm can use
(its reachable objects, not the held one, and its container).

  Unc  p_ms = argmax_i dist(G_i) - (1/O) Σ_o dist(G_i^{ω_o})                    (3)
       gaze to the arm whose landmark's uncertainty falls most.
  RU   V_ms^{p_i} = (1/O) Σ_o max_a (1/J) Σ_j value(g^{j,ω_o}, a)                (4)
       M_ms = max_i V_ms^{p_i} (5); gaze to the arm with the highest M_ms (6).
  RUG  gain_ms^{p_i} = M_ms^{p_i} - max_a V_ms^a (7); gaze to the highest gain (8).
value(·) is Q-MDP's (Eq. 2): Q(s, a) on success, Q(s, a2) - 1 on failure (Sec. 3.4.2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.arm.qmdp import ALWAYS_SUCCEED, expected_value, success_probability
from services.arm.smdp import PickPlaceWorld, pickplace_effect
from services.gaze.strategies import Choice, GazeInput, Strategy
from services.memory import particle_filter as pf
from services.perception.observation_model import geometry

IMAGINED_OBSERVATIONS = 10      # O, the imaginary observations per perceptual action


@dataclass(frozen=True)
class ArmView:
    """One motor system as the gaze plans for it: its state at its next decision."""
    arm: str
    state: tuple[str, str, str]
    objects: tuple[str, ...]          # objects it may reach for (in reach, not held)
    container: str | None             # its container, if in memory
    hand_xy: np.ndarray | None        # where its hand is (was sent)
    grasp_target: str | None          # the object under its hand


def arm_view(robot, side: str, cmd: dict | None, means: dict[str, np.ndarray], kinds: dict[str, str]) -> ArmView:
    arm = robot.arms[side]
    if cmd is None:
        pos, hand, held, at, hxy, action = "outsideTable", "empty", None, None, None, "noAction"
    else:
        pos, hand = cmd["state"]["armPosition"], cmd["state"]["handStatus"]
        held, at, action = cmd.get("held"), cmd.get("at_object"), cmd["action"]
        hxy = None if cmd.get("hand_target") is None else np.asarray(cmd["hand_target"], dtype=float)
    objects = tuple(i for i, k in kinds.items()
                    if k == "object" and i != held and arm.reaches(means[i]))
    world, event = pickplace_effect(PickPlaceWorld(pos, hand, len(objects)), action)
    if event == "grasped":                  # planning for after the grasp: the object is in the hand
        objects = tuple(i for i in objects if i != at)
    state = (world.armPosition, world.handStatus, "objectsOnTable" if objects else "empty")
    grasp = at if (world.armPosition == "onObject" and at in objects) else None
    return ArmView(side, state, objects, arm.container if arm.container in kinds else None, hxy, grasp)


class ArmValue:
    """Q-MDP's best value for one arm (Eq. 2 maximised over actions), vectorised so that the
    success probability of one landmark can be replaced by imagined ones."""

    def __init__(self, qtable, view: ArmView, threshold: float, clouds: dict[str, np.ndarray]):
        self.view = view
        q = dict(zip(qtable.actions, qtable.values(view.state).tolist()))
        self.q = q
        avail = [a for a in ALWAYS_SUCCEED if a in q]
        if view.objects:
            avail.append("moveToObject")
        if view.container is not None:
            avail.append("moveToContainer")
        if view.grasp_target is not None and view.hand_xy is not None:
            avail.append("graspObject")
        ranked = sorted((q[a] for a in avail), reverse=True)
        self.q2 = ranked[1] if len(ranked) > 1 else ranked[0]
        self.always = max(q[a] for a in ALWAYS_SUCCEED if a in q)
        self.threshold = threshold
        self.p_obj = {i: float(success_probability(clouds[i], pf.mean(clouds[i]), threshold)) for i in view.objects}
        self.p_cont = (None if view.container is None else
                       float(success_probability(clouds[view.container], pf.mean(clouds[view.container]), threshold)))
        self.p_grasp = (None if "graspObject" not in avail else
                        float(success_probability(clouds[view.grasp_target], view.hand_xy, threshold)))

    def relevant(self, landmark: str) -> bool:
        return landmark in self.p_obj or landmark == self.view.container

    def value(self, landmark: str | None = None, posterior: np.ndarray | None = None,
              p_new: np.ndarray | None = None) -> np.ndarray:
        """max_a (1/J) Σ_j value(g^j, a); with `posterior` (O, J, 2) standing in for the landmark's
        cloud and `p_new` (O,) its success probability at its own mean, one value per imagined
        observation (O,) — the inner part of Eq. (4)."""
        shape = () if posterior is None else posterior.shape[:1]
        p_obj = {i: np.full(shape, p) for i, p in self.p_obj.items()}
        p_cont = None if self.p_cont is None else np.full(shape, self.p_cont)
        p_grasp = None if self.p_grasp is None else np.full(shape, self.p_grasp)
        if posterior is not None:
            if landmark in p_obj:
                p_obj[landmark] = p_new
                if landmark == self.view.grasp_target and p_grasp is not None:
                    p_grasp = success_probability(posterior, self.view.hand_xy, self.threshold)
            elif landmark == self.view.container:
                p_cont = p_new
        best = np.full(shape, self.always)
        for p in p_obj.values():
            best = np.maximum(best, expected_value(p, self.q["moveToObject"], self.q2))
        if p_cont is not None:
            best = np.maximum(best, expected_value(p_cont, self.q["moveToContainer"], self.q2))
        if p_grasp is not None:
            best = np.maximum(best, expected_value(p_grasp, self.q["graspObject"], self.q2))
        return best


class LookAhead(Strategy):
    """Shared machinery: imagine fixating every landmark, O observations each (Sec. 3.5.1)."""
    reads_arms = True

    def __init__(self, rng, robot=None, config=None, om=None, qtable=None, **kw):
        super().__init__(rng, **kw)
        from services.arm.qlearning import default_qtable
        from services.perception.observation_model import default_model
        self.robot = robot
        self.threshold = config.threshold_m
        self.noise = config.noise
        self.om = om or default_model(config.range_mode)
        self.qtable = qtable or default_qtable("pickplace")
        self.jitter_scale = pf.kernel_scale(config.particles)
        self.n_obs = IMAGINED_OBSERVATIONS

    def imagine(self, inp: GazeInput) -> tuple[list[str], np.ndarray]:
        """Posterior clouds after each imagined observation: ids, (L, O, J, 2)."""
        ids = list(inp.landmarks)
        clouds = np.stack([inp.landmarks[i] for i in ids])                           # (L, J, 2)
        L, J = clouds.shape[:2]
        O = self.n_obs
        head = np.asarray(self.robot.head.position)
        centre = np.column_stack([pf.mean(clouds), [self.robot.landmark_height(inp.kinds[i]) for i in ids]])
        bins = self.om.bins(geometry(head, centre, centre))                          # (L,) looking at it
        truth = clouds[np.arange(L)[:, None], self.rng.integers(J, size=(L, O))]     # (L, O, 2)
        omega = self.om.sample(self.rng, truth, np.repeat(bins[:, None], O, 1), 1, self.noise)[..., 0, :]
        prior = clouds[:, None]                                                      # (L, 1, J, 2): one per landmark
        ob_bins = np.repeat(bins[:, None], O, 1)                                     # (L, O)
        loglik = self.om.log_likelihood(omega, prior, ob_bins, self.noise)            # (L, O, J)
        _, cov = self.om.density(ob_bins, self.noise)                                 # (L, O, 2, 2)
        return ids, pf.update(self.rng, prior, loglik, cov * self.jitter_scale)

    def views(self, inp: GazeInput) -> list[ArmView]:
        means = {i: pf.mean(p) for i, p in inp.landmarks.items()}
        return [arm_view(self.robot, side, inp.arms.get(side), means, inp.kinds) for side in ("left", "right")]


class Unc(LookAhead):
    """Sec. 3.5.1, Eq. (3): the fixation that most reduces positional uncertainty."""
    name = "unc"

    def choose(self, inp):
        if not inp.landmarks:
            return Choice(None)
        ids, post = self.imagine(inp)
        clouds = np.stack([inp.landmarks[i] for i in ids])
        reduction = pf.spread(clouds) - pf.spread(post).mean(axis=1)                 # (L,)  Eq. (3)
        best = (None, None, -np.inf)
        for v in self.views(inp):
            mine = [k for k, i in enumerate(ids) if i in v.objects or i == v.container]
            if mine:
                k = max(mine, key=lambda k: reduction[k])
                if reduction[k] > best[2]:
                    best = (v.arm, ids[k], float(reduction[k]))
        if best[1] is None:                         # no arm can use any landmark: most uncertain overall
            k = int(np.argmax(reduction))
            return Choice(ids[k], None, float(reduction[k]))
        return Choice(best[1], best[0], best[2])


class RU(LookAhead):
    """Sec. 3.5.2, Eq. (4)-(6): the fixation that maximises the predicted value."""
    name = "ru"
    use_gain = False

    def choose(self, inp):
        if not inp.landmarks:
            return Choice(None)
        ids, post = self.imagine(inp)
        clouds = {i: inp.landmarks[i] for i in ids}
        p_new = success_probability(post, pf.mean(post), self.threshold)              # (L, O), both arms'
        best = (None, None, -np.inf)
        for v in self.views(inp):
            av = ArmValue(self.qtable, v, self.threshold, clouds)
            now = float(av.value())                                                 # max_a V_ms^a
            for k, i in enumerate(ids):
                if not av.relevant(i):
                    continue
                predicted = float(av.value(i, post[k], p_new[k]).mean())             # V_ms^{p_i}, Eq. (4)
                score = predicted - now if self.use_gain else predicted              # Eq. (7) or (5)
                if score > best[2]:
                    best = (v.arm, i, score)
        if best[1] is None:
            return Choice(ids[int(self.rng.integers(len(ids)))])
        return Choice(best[1], best[0], best[2])


class RUG(RU):
    """Sec. 3.5.3, Eq. (7)-(8): the fixation with the largest expected gain in value."""
    name = "rug"
    use_gain = True
