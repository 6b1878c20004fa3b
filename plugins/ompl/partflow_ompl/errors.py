"""The named outcomes of a joint-space transit (planning outcomes: the closed loop records them and may replan)."""

from __future__ import annotations

from typing import Literal

from partflow.errors import PlanningError

Endpoint = Literal["start", "goal"]


class TransitError(PlanningError):
    """No collision-free joint-space path was found within the planner's time limit."""


class InvalidEndpointError(TransitError):
    """The start or the goal of a transit is outside the joint limits or collides; :attr:`which` says which."""

    def __init__(self, which: Endpoint, message: str) -> None:
        super().__init__(f"the {which} {message}")
        self.which: Endpoint = which
