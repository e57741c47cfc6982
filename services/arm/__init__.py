"""The arm controllers' science (Sec. 3.1, 3.3, 3.4.2): pure numpy, no I/O loop.

* `smdp`: tasks as SMDPs (pick & place, Johansson's task), durations, transition semantics.
* `learning_env`: the fully observable per-arm task simulator used for learning.
* `qlearning`: SMDP Q-learning (Eq. 1), `QTable`, the shipped table (`default_qtable`).
* `exact_smdp`: the exact SMDP over the full hidden state, solved exactly; the reference the
  learnt table is tested against.
* `qmdp`: Q-MDP action selection from particle beliefs (Eq. 2), `success_probability`.
The Zenoh service around them is `service.py`.
"""
