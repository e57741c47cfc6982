"""The arm controllers' science (Sec. 3.1, 3.3, 3.4.2): pure numpy, no I/O loop.

The tasks' own rules (states, actions, durations, transition semantics, as SMDPs) are the task
descriptions' (robots/tasks/smdp.py), read alike by this science and by the simulated worlds.
* `learning_env`: the fully observable per-arm task simulator used for learning.
* `qlearning`: SMDP Q-learning (Eq. 1), `QTable`, the shipped table (`default_qtable`).
* `exact_smdp`: the exact SMDP over the full hidden state, solved exactly; the reference the
  learnt table is tested against.
* `qmdp`: Q-MDP action selection from particle beliefs (Eq. 2), `success_probability`.
The Zenoh service around them is `service.py`.
"""
