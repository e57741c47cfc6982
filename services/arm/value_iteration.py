"""Value iteration on the pick & place SMDP, the cross-check of Q-learning (Sec. 3.3).

Owns `SMDPModel` (P(s'|s,a), E[r|s,a], E[gamma^k|s,a,s'] and the visit counts it was
estimated from), `estimate_model` and `value_iteration`.

tableStatus aliases the number of objects still to handle, so P(s'|s,a) of the 16 named
states depends on how often each hidden count is met, i.e. on the behaviour. The model is
therefore estimated by sampling the same learning simulator Q-learning used
(`learning_env`), with the same epsilon-greedy behaviour around a given Q (the learnt one):
Q-learning's fixed point is the Bellman fixed point of the model its own behaviour
induces. Value iteration then solves
    Q(s,a) = E[r|s,a] + sum_s' P(s'|s,a) E[gamma^k|s,a,s'] max_a' Q(s',a')
with a terminal s' worth 0. Pairs never sampled have Q = nan.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.description import Robot

from .learning_env import PickPlaceLearningEnv
from .qlearning import EPSILON, GAMMA, MAX_STEPS, RULE


@dataclass(frozen=True)
class SMDPModel:
    """A sampled SMDP model; the last s' index (n_states) is the terminal state."""

    counts: np.ndarray     # (S, A, S+1) transitions seen
    reward: np.ndarray     # (S, A) E[r | s, a]
    reward_sd: np.ndarray  # (S, A) sd of r | s, a
    discount: np.ndarray   # (S, A, S+1) E[gamma^k | s, a, s']
    discount_sq: np.ndarray  # (S, A, S+1) E[gamma^{2k} | s, a, s'] (for target variances)
    gamma: float

    @property
    def visits(self) -> np.ndarray:
        return self.counts.sum(axis=2)

    @property
    def P(self) -> np.ndarray:
        n = self.visits[..., None]
        return np.divide(self.counts, n, out=np.zeros_like(self.counts, dtype=float), where=n > 0)


def estimate_model(robot: Robot, q: np.ndarray, episodes: int = 5000, seed: int = 1, *, rule: str = RULE,
                   epsilon: float = EPSILON, gamma: float = GAMMA, max_steps: int = MAX_STEPS) -> SMDPModel:
    """Sample the learning simulator with epsilon-greedy behaviour around q; count the model."""
    env = PickPlaceLearningEnv(robot, rule)
    n_s, n_a = env.task.n_states, env.task.n_actions
    rng = np.random.default_rng(seed)
    counts = np.zeros((n_s, n_a, n_s + 1))
    r_sum, r_sq = np.zeros((n_s, n_a)), np.zeros((n_s, n_a))
    d_sum, d_sq = np.zeros((n_s, n_a, n_s + 1)), np.zeros((n_s, n_a, n_s + 1))
    greedy = np.argmax(q, axis=1)
    for _ in range(episodes):
        s = env.reset(rng)
        for _ in range(max_steps):
            a = int(rng.integers(n_a)) if rng.random() < epsilon else int(greedy[s])
            s2, r, k, done, _ = env.fast_step(a, float(rng.standard_normal()))
            j = n_s if done else s2
            g = gamma ** k
            counts[s, a, j] += 1
            r_sum[s, a] += r
            r_sq[s, a] += r * r
            d_sum[s, a, j] += g
            d_sq[s, a, j] += g * g
            if done:
                break
            s = s2
    n = counts.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        reward = np.where(n > 0, r_sum / n, np.nan)
        reward_sd = np.sqrt(np.maximum(np.where(n > 0, r_sq / n, np.nan) - reward ** 2, 0.0))
        discount = np.where(counts > 0, d_sum / counts, 0.0)
        discount_sq = np.where(counts > 0, d_sq / counts, 0.0)
    return SMDPModel(counts, reward, reward_sd, discount, discount_sq, gamma)


def value_iteration(model: SMDPModel, tol: float = 1e-10, max_iter: int = 200_000) -> np.ndarray:
    """Q (S, A) solving the sampled SMDP's Bellman equation; nan for unsampled pairs."""
    seen = model.visits > 0
    P, D = model.P, model.discount
    PD = P * D                                              # (S, A, S+1)
    R = np.where(seen, model.reward, 0.0)
    q = np.zeros(seen.shape)
    for _ in range(max_iter):
        v = np.append(np.where(seen.any(axis=1), np.where(seen, q, -np.inf).max(axis=1), 0.0), 0.0)  # V(terminal)=0
        q_new = R + PD @ v
        if np.max(np.abs(q_new - q)) < tol:
            q = q_new
            break
        q = q_new
    return np.where(seen, q, np.nan)


def target_sd(model: SMDPModel, q_vi: np.ndarray) -> np.ndarray:
    """sd of the one-step Q-learning target r + gamma^k V(s') under the model (S, A).

    A constant step alpha leaves Q(s,a) fluctuating around its fixed point with variance
    about alpha / (2 - alpha) times this squared (an exponential moving average of
    independent targets); tests use it to set their tolerance.
    """
    seen = model.visits > 0
    v = np.append(np.where(seen.any(axis=1), np.nanmax(np.where(seen, q_vi, -np.inf), axis=1), 0.0), 0.0)
    P = model.P
    # E[(r + g v)^2] with r at its (s, a) mean (r is fixed given s, s' here), plus r's own variance
    r = np.where(seen, model.reward, 0.0)[..., None]
    m1 = (P * (r + model.discount * v)).sum(axis=2)
    m2 = (P * (r ** 2 + 2 * r * model.discount * v + model.discount_sq * v ** 2)).sum(axis=2)
    var = np.maximum(m2 - m1 ** 2, 0.0) + np.where(seen, model.reward_sd, 0.0) ** 2
    return np.sqrt(var)
