"""The errors of the robot's descriptions (robots/description.py) and task descriptions
(robots/tasks/): one module below both, so neither imports the other for them."""
from __future__ import annotations

from protocol.errors import GazelabError


class DescriptionError(GazelabError, ValueError):
    """A robot description that cannot be used; the message says which field and why."""
    exit_code = 2


class ModelMismatch(DescriptionError):
    """A learnt model (observation model, Q-table, search model) made for another robot description."""
