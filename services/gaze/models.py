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
value(·) is Q-MDP's (Eq. 2): Q(s, a) on success, Q(s, a2) - 1 on failure (Sec. 3.4.2), computed by
`services.arm.qmdp.action_values`, the arm controller's own function (one Eq. 2, no copy here).

Readings kept as switches (TrialConfig, docs/choices.md):
* current_value: Eq. (7)'s max_a V_ms^a is "calculated during the manipulation action selection
  using Equation (2). Thus, this value can be cached": "cached" takes the max of the values the arm
  sent with its last selection; "recomputed" evaluates it from the clouds at gaze time.
* lookahead_forgetting: the imagined fixation ends `robot.fixation_cost` seconds later; by then
  memory will have applied its forgetting (Sec. 3.4.1: N(0, 1 cm) per 1.5 s unseen) to every
  landmark, before the fixated one is updated. "on" applies that forgetting to the clouds the
  look-ahead starts from (the prior of each imagined update, and the recomputed current value); the
  imagined observations are drawn about the clouds as they are either way, since forgetting is
  memory's decline and not the landmark's motion (`LookAhead.imagine`); "off" starts from the
  clouds as they are.
* plan_state: "next_decision" plans for each arm in the state its running action leads to (the
  decision the fixation will inform); "last_selection" in the state of its last selection, the
  state its cached value (Eq. 7) belongs to.
* container_reach: how far from a container's believed centre a moveToContainer succeeds
  (`Robot.reach_radius`).
Not a reading but an implementation setting (protocol/config.py IMPLEMENTATION): lookahead_kernel
"fused" computes the imagined update and what the models read of it (`Imagined.mean`,
`within_mean`, `spread`) in compiled kernels (services/gaze/fused.py, `FusedImagined`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.arm import rewards_qmdp
from services.arm.qmdp import action_values, best_value, success_probability
from robots.tasks.registry import task_named
from robots.tasks.smdp import PickPlaceWorld, pickplace_effect
from services.gaze.strategies import Choice, GazeInput, Strategy
from services.memory import particle_filter as pf
from services.memory.visual_memory import forgetting_steps
from services.perception.observation_model import geometry



@dataclass(frozen=True)
class ArmView:
    """One motor system as the gaze plans for it: its state at its next decision."""
    arm: str
    state: tuple[str, str, str]
    objects: tuple[str, ...]          # objects it may reach for (in reach, not held)
    container: str | None             # its container, if in memory
    hand_xy: np.ndarray | None        # where its hand is (was sent)
    grasp_target: str | None          # the object under its hand

    def uses(self, landmark: str) -> bool:
        """Whether the arm can use the landmark: one of its objects, or its container."""
        return landmark in self.objects or landmark == self.container


def arm_view(robot, side: str, cmd: dict | None, means: dict[str, np.ndarray], kinds: dict[str, str],
             project: bool = True) -> ArmView:
    """The arm as the gaze plans for it: with `project`, in the state its running action leads to
    (its next decision); without, in the state of its last selection."""
    arm = robot.arms[side]
    if cmd is None:
        pos, hand, held, at, hxy, action = "outsideTable", "empty", None, None, None, "noAction"
    else:
        pos, hand = cmd["state"]["armPosition"], cmd["state"]["handStatus"]
        held, at, action = cmd.get("held"), cmd.get("at_object"), cmd["action"]
        hxy = None if cmd.get("hand_target") is None else np.asarray(cmd["hand_target"], dtype=float)
    objects = tuple(i for i, k in kinds.items()
                    if k == "object" and i != held and arm.reaches(means[i]))
    world, event = pickplace_effect(PickPlaceWorld(pos, hand, len(objects)), action if project else "noAction")
    if event == "grasped":                  # planning for after the grasp: the object is in the hand
        objects = tuple(i for i in objects if i != at)
    state = (world.armPosition, world.handStatus, "objectsOnTable" if objects else "empty")
    grasp = at if (world.armPosition == "onObject" and at in objects) else None
    return ArmView(side, state, objects, arm.container if arm.container in kinds else None, hxy, grasp)


class ArmValue:
    """Q-MDP's best value for one arm (Eq. 2 maximised over actions), vectorised so that the
    success probability of each candidate landmark can be replaced by imagined ones (Eq. 4)."""

    def __init__(self, qtable, view: ArmView, threshold: float, container_radius: float,
                 clouds: dict[str, np.ndarray], p_now: dict[str, float] | None = None):
        """p_now: each landmark's success probability at its own mean (objects: the threshold,
        containers: container_radius), if the caller has it for all landmarks at once."""
        self.q = dict(zip(qtable.actions, qtable.values(view.state).tolist()))
        self._probabilities(view, threshold, container_radius, clouds, p_now)

    def _probabilities(self, view: ArmView, threshold: float, container_radius: float,
                       clouds: dict[str, np.ndarray], p_now: dict[str, float] | None):
        self.view = view
        self.threshold = threshold
        self.objects = list(view.objects)
        if p_now is None:
            ids = [*self.objects, *([view.container] if view.container else [])]
            p_now = success_now(ids, np.stack([clouds[i] for i in ids]) if ids else np.zeros((0, 1, 2)),
                                np.array([container_radius if i == view.container else threshold for i in ids]))
        self.p_obj = np.array([p_now[i] for i in self.objects])                              # (n,)
        self.p_cont = None if view.container is None else p_now[view.container]
        self.grasps = view.grasp_target is not None and view.hand_xy is not None
        self.p_grasp = (float(success_probability(clouds[view.grasp_target], view.hand_xy, threshold))
                        if self.grasps else None)

    def _values(self, p_obj, p_cont, p_grasp) -> dict[str, np.ndarray]:
        """Eq. (2)'s value of each action at these success probabilities (any leading shape)."""
        values, _ = action_values(self.q, p_obj if self.objects else None, p_cont, p_grasp)
        return values

    def relevant(self, landmark: str) -> bool:
        return landmark in self.objects or landmark == self.view.container

    def value(self) -> float:
        """max_a (1/J) Σ_j value(g^j, a) with the clouds as they are: Eq. (2)'s best value."""
        return float(best_value(self._values(self.p_obj, self.p_cont, self.p_grasp)))

    def predicted(self, landmarks: list[str], p_new: np.ndarray, p_grasp_new: np.ndarray | None) -> np.ndarray:
        """V_ms^{p_i} of Eq. (4) for each candidate landmark i (C,): the inner max_a of Eq. (2) with
        landmark i's imagined posterior in place of its cloud, averaged over the O observations.

        p_new (C, O): each candidate's success probability at its own imagined posterior mean;
        p_grasp_new (O,): the grasp target's imagined success at the hand, if it is a candidate."""
        C, O = p_new.shape
        p_obj = np.broadcast_to(self.p_obj, (C, O, len(self.objects))).copy()               # (C, O, n)
        p_cont = None if self.p_cont is None else np.full((C, O), self.p_cont)
        p_grasp = None if self.p_grasp is None else np.full((C, O), self.p_grasp)
        for c, i in enumerate(landmarks):
            if i in self.objects:
                p_obj[c, :, self.objects.index(i)] = p_new[c]
                if i == self.view.grasp_target and p_grasp is not None and p_grasp_new is not None:
                    p_grasp[c] = p_grasp_new
            elif i == self.view.container:
                p_cont[c] = p_new[c]
        return best_value(self._values(p_obj, p_cont, p_grasp)).mean(axis=1)


# -- the rewards task (the paper's Sec. 6): pick & place's view with the held object, and Eq. (2)
# with each object in the state of its kind (services.arm.rewards_qmdp, the arm's own function), so
# that Eq. (4)'s predicted value, Eq. (5)'s best of it (RU) and Eq. (7)'s gain (RUG) carry each
# object's reward

@dataclass(frozen=True)
class RewardsArmView(ArmView):
    held: str | None = None           # the object in its hand at its next decision


def rewards_view(robot, side: str, cmd: dict | None, means, kinds, project: bool = True) -> RewardsArmView:
    """`arm_view`, and the object the arm holds when it next decides: the one it holds, or the one
    the grasp under way takes (planning past a grasp)."""
    v = arm_view(robot, side, cmd, means, kinds, project)
    held = None
    if v.state[1] == "grasping" and cmd is not None:
        held = cmd.get("held") or cmd.get("at_object")
    return RewardsArmView(**vars(v), held=held)


class RewardsArmValue(ArmValue):
    """`ArmValue` for the rewards task: Q-MDP's best value for one arm (Eq. 2 maximised over
    actions and objects, each object in the state of its kind), with each candidate's success
    probability replaceable by imagined ones (Eq. 4): the same but for `_values`."""

    def __init__(self, qtable, view: RewardsArmView, threshold: float, container_radius: float,
                 clouds: dict[str, np.ndarray], p_now: dict[str, float] | None = None):
        self.rows = rewards_qmdp.q_rows(qtable, view.state)
        self._probabilities(view, threshold, container_radius, clouds, p_now)
        self.kinds = [rewards_qmdp.kind_of(i) for i in self.objects]
        self.held_kind = None if view.held is None else rewards_qmdp.kind_of(view.held)
        self.grasp_index = self.objects.index(view.grasp_target) if self.grasps else None

    def _values(self, p_obj, p_cont, p_grasp):
        values, _ = rewards_qmdp.rewards_action_values(self.rows, self.kinds, self.held_kind,
                                                       p_obj if self.objects else None, p_cont, p_grasp,
                                                       self.grasp_index)
        return values


class Imagined:
    """The imagined posteriors of every landmark after each imagined observation (Sec. 3.5.1).

    "resampled": the memory's own update (`particle_filter.update_xy`: weight, resample, regularise) on
    a copy of each cloud, coordinates x, y (L, O, J). "weighted": the same Bayes posterior kept as
    the prior's particles x, y (L, 1, J) with their normalised weights (L, O, J), before
    resampling: what the resampled cloud estimates, without resampling's Monte-Carlo noise or the
    jitter. Coordinates are held apart so that every step runs over contiguous memory.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None):
        self.x, self.y, self.weights = x, y, weights

    def _avg(self, v: np.ndarray) -> np.ndarray:          # v (L, O, J) -> (L, O)
        if self.weights is None:
            return v.mean(axis=-1)
        return np.einsum("loj,loj->lo", self.weights, v)

    def mean(self) -> np.ndarray:                          # (L, O, 2)
        if self.weights is None:
            return np.stack([self.x.mean(axis=-1), self.y.mean(axis=-1)], axis=-1)
        return np.stack([np.einsum("loj,lj->lo", self.weights, self.x[:, 0]),
                         np.einsum("loj,lj->lo", self.weights, self.y[:, 0])], axis=-1)

    def _d2(self, target: np.ndarray) -> np.ndarray:       # target (L, O, 2) -> (L, O, J)
        dx = self.x - target[..., 0, None]                   # dx dx + dy dy, in place: the same bits
        dy = self.y - target[..., 1, None]
        dx *= dx
        dy *= dy
        dx += dy
        return dx

    def within_mean(self, radius) -> np.ndarray:
        """`within` the posterior's own mean (L, O): Eq. (2)'s success probability after the fixation."""
        return self.within(self.mean(), radius)

    def within(self, target: np.ndarray, radius) -> np.ndarray:
        """Posterior probability that the landmark is within radius (m, scalar or (L, 1)) of target
        (L, O, 2): Eq. (2)'s success probability, per landmark and observation (L, O)."""
        r = np.asarray(radius, dtype=float)
        r2 = ((r * r)[..., None] if r.ndim else r * r).astype(self.x.dtype)
        inside = self._d2(target) <= r2
        if self.weights is None:            # the share of particles inside: a count, exact in any order
            return inside.mean(axis=-1, dtype=self.x.dtype)
        return self._avg(inside.astype(self.x.dtype))

    def spread(self) -> np.ndarray:
        """dist(G_i^{ω_o}) of Eq. (3): mean distance of the posterior to its mean (L, O)."""
        return self._avg(np.sqrt(self._d2(self.mean())))

    def landmark(self, k: int) -> "Imagined":
        """One landmark's posteriors (1, O)."""
        return Imagined(self.x[k:k + 1], self.y[k:k + 1], None if self.weights is None else self.weights[k:k + 1])


class FusedImagined(Imagined):
    """`Imagined` with the mean, spread and within-mean that the fused kernels computed in the same
    pass as the posterior (services/gaze/fused.py); anything else is computed as `Imagined` does."""

    def __init__(self, x, y, weights, mean, within, spread, radius):
        super().__init__(x, y, weights)
        self._mean, self._within, self._spread, self._radius = mean, within, spread, radius

    def mean(self) -> np.ndarray:
        return self._mean

    def spread(self) -> np.ndarray:
        return self._spread

    def within_mean(self, radius) -> np.ndarray:
        r = np.broadcast_to(np.asarray(radius, dtype=float), self._within.shape)
        if np.array_equal(r, np.broadcast_to(self._radius[:, None], self._within.shape)):
            return self._within
        return super().within_mean(radius)


def success_now(ids: list[str], clouds: np.ndarray, radius: np.ndarray) -> dict[str, float]:
    """Each landmark's Eq. (2) success probability at its own cloud's mean, all at once:
    ids (L,), clouds (L, J, 2), radius (L,) in metres (the threshold, or a container's)."""
    if not ids:
        return {}
    return dict(zip(ids, success_probability(clouds, pf.mean(clouds), radius[:, None]).tolist()))


def cached_value(cmd: dict | None) -> float | None:
    """Eq. (7)'s max_a V_ms^a as the arm computed it at its last selection (Eq. 2), if it sent one."""
    if not cmd or not cmd.get("values"):
        return None
    vals = [v for v in cmd["values"].values() if v is not None]
    return max(vals) if vals else None


# the gaze's part of each task (robots/tasks/registry.py), by the task's name: the LookAhead
# methods that give the views of its arms and Eq. (2)'s value of one
TASK_VIEWS = {"pickplace": ("_tabletop_views", "_tabletop_value"),
              "johansson": ("_johansson_views", "_johansson_value"),
              "rewards": ("_rewards_views", "_rewards_value")}


class LookAhead(Strategy):
    """Shared machinery: imagine fixating every landmark, O observations each (Sec. 3.5.1)."""
    reads_arms = True

    def __init__(self, rng, robot=None, config=None, om=None, qtable=None, **kw):
        super().__init__(rng, **kw)
        from services.models import load_om, load_qtable
        self.robot = robot
        self.threshold = config.threshold_m
        self.container_radius = robot.reach_radius("container", config.threshold_m, config.container_reach)
        self.noise = config.noise
        self.om = om or load_om(config, robot)
        self.task = config.task
        self.qtable = qtable or load_qtable(config, robot)
        self.kernel = config.jitter                                                    # memory's own (pf.KERNELS)
        self.n_obs = config.imagined_observations
        self.cached = config.current_value == "cached"
        # the frames clock: the frame that ends the imagined fixation holds the fixated landmark, so
        # memory does not forget it by then (the clocks of landmarks absent from frames are not
        # modelled, as the timer's updates of the other landmarks in view are not)
        self.forgetting = config.lookahead_forgetting == "on" and config.forgetting_clock == "timer"
        self.forget_after, self.forget_sd, self.forget_rule = config.forget_after_s, config.forget_sd_m, config.forgetting
        self.horizon = robot.fixation_cost
        self.project = config.plan_state == "next_decision"
        self.weighted = config.imagined_update == "weighted"
        # lookahead_kernel (protocol/config.py IMPLEMENTATION): the fused kernels are compiled (or
        # loaded from numba's cache) here, when the service starts, not at its first decision
        self.fused = None
        if config.lookahead_kernel == "fused":
            from services.gaze import fused
            self.fused = fused

    def radius(self, inp: GazeInput, ids: list[str]) -> np.ndarray:
        """Each landmark's success radius (L,) m: a container's reach, else the grasp threshold (Eq. 2)."""
        return np.array([self.container_radius if inp.kinds[i] == "container" else self.threshold for i in ids])

    def clouds_then(self, inp: GazeInput) -> dict[str, np.ndarray]:
        """The clouds as memory will hold them when the imagined fixation ends, before its update:
        each full 1.5 s unseen crossed between now and then adds N(0, 1 cm) (Sec. 3.4.1), exactly
        as `VisualMemory.advance` will. Without lookahead_forgetting, the clouds as they are."""
        if not self.forgetting:
            return dict(inp.landmarks)
        out = {}
        t_then = inp.t + self.horizon
        for i, cloud in inp.landmarks.items():
            seen = inp.last_seen.get(i, inp.t)
            extra = (forgetting_steps(t_then - seen, self.forget_after, self.forget_rule)
                     - forgetting_steps(inp.t - seen, self.forget_after, self.forget_rule))
            out[i] = pf.diffuse(self.rng, cloud, self.forget_sd * np.sqrt(extra)) if extra > 0 else cloud
        return out

    def imagine(self, inp: GazeInput, ids: list[str], clouds: np.ndarray) -> Imagined:
        """Each landmark's posterior after each of O imagined observations, from the clouds
        (L, J, 2) of landmarks `ids` (the prior of the update: `clouds_then`): Imagined (L, O).

        The hypothetical true position of each observation is drawn from the landmark's cloud as
        memory holds it now (`inp.landmarks`), not from the forgotten prior: forgetting (Sec.
        3.4.1) is memory's decline, the landmark does not move, so the observation perception
        will make is the OM's noise about where the landmark is believed to be now. Without
        lookahead_forgetting the two clouds are the same."""
        # float32, as the particles travel: the batch (L, O, J, 2) is the gaze's hot path
        prior = clouds.astype(np.float32)                                                 # (L, J, 2)
        now = np.stack([np.asarray(inp.landmarks[i], dtype=np.float32) for i in ids])     # (L, J, 2)
        L, J = prior.shape[:2]
        O = self.n_obs
        head = np.asarray(self.robot.head.position)
        centre = np.column_stack([pf.mean(prior), [self.robot.landmark_height(inp.kinds[i]) for i in ids]])
        bins = self.om.bins(geometry(head, centre, centre))                               # (L,) looking at it
        truth = now[np.arange(L)[:, None], self.rng.integers(J, size=(L, O))]            # (L, O, 2)
        ob_bins = np.repeat(bins[:, None], O, 1)                                          # (L, O)
        omega = self.om.sample(self.rng, truth, ob_bins, 1, self.noise)[..., 0, :]       # (L, O, 2)
        if self.fused is not None:
            return self._imagine_fused(inp, ids, prior, bins, omega)
        loglik = self.om.log_likelihood(omega, prior[:, None], ob_bins, self.noise)       # (L, O, J)
        x, y = np.ascontiguousarray(prior[:, None, :, 0]), np.ascontiguousarray(prior[:, None, :, 1])  # (L, 1, J)
        if self.weighted:
            return Imagined(x, y, pf.normalised_weights(loglik))
        _, cov = self.om.density(bins[:, None], self.noise)                                # (L, 1, 2, 2)
        return Imagined(*pf.update_xy(self.rng, x, y, loglik, self.kernel, cov))

    def _imagine_fused(self, inp: GazeInput, ids: list[str], prior: np.ndarray, bins: np.ndarray,
                       omega: np.ndarray) -> FusedImagined:
        """The rest of `imagine` by the fused kernels (lookahead_kernel fused): the same model, the
        same random numbers drawn in the same order, other floating-point bits."""
        offset, _ = self.om.density(bins, self.noise)                                       # (L, 2)
        centre = omega - offset[:, None]                                                   # ω - μ_b (L, O, 2)
        inv = self.om.precision(bins, self.noise)                                          # (L, 2, 2)
        radius = self.radius(inp, ids)
        x, y = prior[..., 0], prior[..., 1]
        if self.weighted:
            w, mean, within, spread = self.fused.weighted(x, y, centre, inv, radius)
            return FusedImagined(np.ascontiguousarray(x)[:, None], np.ascontiguousarray(y)[:, None], w,
                                 mean, within, spread, radius)
        px, py, mean, within, spread = self.fused.resampled(self.rng, x, y, centre, inv, radius,
                                                            pf.kernel_scale(prior.shape[1]))
        return FusedImagined(px, py, None, mean, within, spread, radius)

    def clouds_stacked(self, inp: GazeInput) -> tuple[list[str], dict[str, np.ndarray], np.ndarray]:
        """`clouds_then` by id and stacked (L, J, 2), in memory order."""
        clouds = self.clouds_then(inp)
        ids = list(clouds)
        return ids, clouds, np.stack([clouds[i] for i in ids])

    def views(self, inp: GazeInput) -> list:
        """The views of the task's arms (`TASK_VIEWS`)."""
        return getattr(self, TASK_VIEWS[self.task][0])(inp)

    def arm_value(self, view, clouds: dict[str, np.ndarray], p_now: dict[str, float]):
        """Eq. (2)'s value of the arm in `view` (`ArmValue`; Johansson's task: `JohanssonArmValue`)."""
        return getattr(self, TASK_VIEWS[self.task][1])(view, clouds, p_now)

    def _tabletop_views(self, inp: GazeInput) -> list:
        means = {i: pf.mean(p) for i, p in inp.landmarks.items()}
        return [arm_view(self.robot, side, inp.arms.get(side), means, inp.kinds, self.project)
                for side in task_named(self.task).arms]

    def _tabletop_value(self, view, clouds: dict[str, np.ndarray], p_now: dict[str, float]):
        return ArmValue(self.qtable, view, self.threshold, self.container_radius, clouds, p_now)

    def _rewards_views(self, inp: GazeInput) -> list:
        """Pick & place's views with the held object (the rewards task, Sec. 6): `rewards_view`, `RewardsArmValue`."""
        means = {i: pf.mean(p) for i, p in inp.landmarks.items()}
        return [rewards_view(self.robot, side, inp.arms.get(side), means, inp.kinds, self.project)
                for side in task_named(self.task).arms]

    def _rewards_value(self, view, clouds: dict[str, np.ndarray], p_now: dict[str, float]):
        return RewardsArmValue(self.qtable, view, self.threshold, self.container_radius, clouds, p_now)

    def _johansson_views(self, inp: GazeInput) -> list:
        """One arm (Sec. 5.1): services/gaze/johansson_view.py."""
        from services.gaze.johansson_view import johansson_view
        (side,) = task_named(self.task).arms
        return [johansson_view(side, inp.arms.get(side), self.project)]

    def _johansson_value(self, view, clouds: dict[str, np.ndarray], p_now: dict[str, float]):
        from services.gaze.johansson_view import JohanssonArmValue
        return JohanssonArmValue(self.qtable, view, self.threshold, clouds, p_now)

    @staticmethod
    def allocate(candidates: dict[str, tuple[str, float] | None]) -> Choice:
        """Gaze goes to the motor system with the highest score (Eq. 3, 6, 8); ties to the left arm."""
        best = None
        for arm, c in candidates.items():
            if c is not None and (best is None or c[1] > candidates[best][1]):
                best = arm
        if best is None:
            return Choice(None, None, None, candidates)
        return Choice(candidates[best][0], best, float(candidates[best][1]), candidates)


class Unc(LookAhead):
    """Sec. 3.5.1, Eq. (3): the fixation that most reduces positional uncertainty."""
    name = "unc"

    def choose(self, inp):
        if not inp.landmarks:
            return Choice(None)
        ids, _, prior = self.clouds_stacked(inp)
        post = self.imagine(inp, ids, prior)
        reduction = pf.spread(prior) - post.spread().mean(axis=1)                         # (L,)  Eq. (3)
        candidates = {}
        for v in self.views(inp):
            mine = [k for k, i in enumerate(ids) if v.uses(i)]
            k = max(mine, key=lambda k: reduction[k]) if mine else None
            candidates[v.arm] = None if k is None else (ids[k], float(reduction[k]))
        choice = self.allocate(candidates)
        if choice.landmark is None:             # no arm can use any landmark: most uncertain overall
            k = int(np.argmax(reduction))
            return Choice(ids[k], None, float(reduction[k]), candidates)
        return choice


class RU(LookAhead):
    """Sec. 3.5.2, Eq. (4)-(6): the fixation that maximises the predicted value."""
    name = "ru"
    use_gain = False

    def choose(self, inp):
        if not inp.landmarks:
            return Choice(None)
        ids, clouds, stacked = self.clouds_stacked(inp)
        post = self.imagine(inp, ids, stacked)
        radius = self.radius(inp, ids)
        p_new = post.within_mean(radius[:, None])                                         # (L, O), both arms'
        p_now = success_now(ids, stacked, radius)
        candidates = {}
        for v in self.views(inp):
            av = self.arm_value(v, clouds, p_now)
            ks = [k for k, i in enumerate(ids) if av.relevant(i)]
            if not ks:
                candidates[v.arm] = None
                continue
            p_grasp_new = None
            if av.grasps and v.grasp_target in ids:
                hand = np.broadcast_to(v.hand_xy, (1, self.n_obs, 2))
                p_grasp_new = post.landmark(ids.index(v.grasp_target)).within(hand, self.threshold)[0]   # (O,)
            predicted = av.predicted([ids[k] for k in ks], p_new[ks], p_grasp_new)           # V_ms^{p_i}, Eq. (4)
            if self.use_gain:                                                                # Eq. (7)
                now = cached_value(inp.arms.get(v.arm)) if self.cached else None
                score = predicted - (av.value() if now is None else now)
            else:
                score = predicted                                                            # Eq. (5)
            b = int(np.argmax(score))                                                        # ties: first in memory
            candidates[v.arm] = (ids[ks[b]], float(score[b]))
        choice = self.allocate(candidates)
        if choice.landmark is None:
            return Choice(ids[int(self.rng.integers(len(ids)))], None, None, candidates)
        return choice


class RUG(RU):
    """Sec. 3.5.3, Eq. (7)-(8): the fixation with the largest expected gain in value."""
    name = "rug"
    use_gain = True
