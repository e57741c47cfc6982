"""Drivers that break their side of robots/interface.py, for tests/drivers/test_faulty_driver.py
(a helper module: registered under the `gazelab.drivers` entry points by that test, in this
process and in the workers it starts). Each is the kinematic driver with one fault."""
import time

from robots.kinematic.driver import KinematicDriver


class _Faulty:
    """The kinematic world, but finish_action goes wrong from its `after`-th call on."""

    def __init__(self, world, fault, after=3):
        self._world, self._fault, self._after, self._n = world, fault, after, 0

    def finish_action(self, arm):
        self._n += 1
        res = self._world.finish_action(arm)
        if self._n >= self._after:
            return self._fault(res)
        return res

    def __getattr__(self, name):
        return getattr(self._world, name)


def _ok(res):
    return {**res, "outcome": "ok"}          # not one of success, failure (issue 19, finding 9)


def _hang(res):
    time.sleep(3600)                          # a call that never returns
    return res


class BadResultDriver(KinematicDriver):
    """finish_action returns outcome "ok"."""

    def make_robot(self):
        return _Faulty(super().make_robot(), _ok)


class HangingDriver(KinematicDriver):
    """finish_action does not return."""

    def make_robot(self):
        return _Faulty(super().make_robot(), _hang)


class NoTruthDriver(KinematicDriver):
    """A driver with no ground truth, as a real robot's: its events never carry event.truth."""

    def truth(self) -> dict:
        return {}


DRIVERS = {"faulty-result": BadResultDriver, "faulty-hang": HangingDriver, "faulty-notruth": NoTruthDriver}
