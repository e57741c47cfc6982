"""Gaze control (Sec. 3.5, 4): the strategies that choose where to look next, and their service."""
