"""The one error a scenario can raise."""
from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the field and what is allowed."""
