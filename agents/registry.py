"""Policies by name: `load_policy(name)` returns an object whose `act(obs)` maps (N, 11) to N actions."""

from __future__ import annotations

from agents.classical import ClassicalController
from simhub.errors import ShoalError

POLICY_NAMES = ("classical",)
"""Names `load_policy` resolves; learned policies and policy files come with the learning issue."""


def load_policy(name: str, perceptual_radius_cm: float = 40.0) -> ClassicalController:
    """The policy called `name`; the classical controller is told the R_E its observations use."""
    if name == "classical":
        return ClassicalController(perceptual_radius_cm=perceptual_radius_cm)
    raise ShoalError(f"policy must be one of {', '.join(POLICY_NAMES)}, got {name!r}")
