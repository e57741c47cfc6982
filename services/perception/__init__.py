"""Perception (Sec. 3.4.1): detections -> noisy triangulated observations, and the OM.

Its place among the services: docs/architecture.md, 'Processes'.

`triangulation.perceive` turns one camera frame's detections into observations omega;
`observation_model` holds the learnt OM p(omega | g) used by the visual memory and the gaze
strategies (`default_model()` is the shipped data/om-v1.npz); `learn.learn_om` makes it.
The Zenoh service (`service.py`) is a thin loop around these functions.
"""
