"""Policies by name or path: `load_policy` returns an object whose `act(obs)` maps (..., N, 11) to (..., N) actions.

Importing this module imports no torch: learned policies run from their exported numpy file.
"""

from __future__ import annotations

from pathlib import Path

from agents.classical import ClassicalController
from agents.explore import ExploringController
from agents.policy_file import NumpyPolicy, load_policy_file
from simhub.errors import ShoalError

POLICY_DIR = Path(__file__).parent / "policies"
DEFAULT_POLICY = POLICY_DIR / "default.npz"
"""The shipped C2VDN policy (how it was made: agents/policies/README.md)."""
MIXED_POLICY = POLICY_DIR / "mixed.npz"
"""The first C2VDN run on 3- and 5-fish rounds, its checkpoint chosen without near-collisions (policies/README.md)."""
SHIPPED_POLICY_FILES = {"default": DEFAULT_POLICY, "mixed": MIXED_POLICY}
"""The shipped policy files by name."""
POLICY_NAMES = ("classical", *SHIPPED_POLICY_FILES, "explore")
"""Names `load_policy` resolves; anything else is read as a path to a policy file."""


def load_policy(
    name_or_path: str | Path, perceptual_radius_cm: float = 40.0
) -> ClassicalController | ExploringController | NumpyPolicy:
    """'classical', 'default' (the shipped C2VDN policy), 'mixed' (the first run on 3- and 5-fish rounds), 'explore'
    (classical with held random actions, for recording motion data), or the path of a policy file (.npz)."""
    if name_or_path == "classical":
        return ClassicalController(perceptual_radius_cm=perceptual_radius_cm)
    if name_or_path == "explore":
        return ExploringController(classical=ClassicalController(perceptual_radius_cm=perceptual_radius_cm))
    if name_or_path in SHIPPED_POLICY_FILES:
        return load_policy_file(SHIPPED_POLICY_FILES[name_or_path])
    path = Path(name_or_path)
    if not path.exists():
        raise ShoalError(f"policy must be one of {', '.join(POLICY_NAMES)} or a policy file, got {str(name_or_path)!r}")
    return load_policy_file(path)
