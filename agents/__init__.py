"""agents: the controllers that map a fish's observation to a CPG action, and how to load them by name."""

from agents.classical import ClassicalController
from agents.policy_file import NumpyPolicy
from agents.registry import POLICY_NAMES, load_policy

__all__ = ["POLICY_NAMES", "ClassicalController", "NumpyPolicy", "load_policy"]
