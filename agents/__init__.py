"""agents: what runs on a robot, with numpy alone — controllers, policy files, the per-fish controller process.

The classical reference (`classical`), the exploring controller (`explore`), network inputs
(`features`), the on-board filter (`obs_filter`), numpy policy files (`policy_file`) and
`load_policy` (`registry`), evaluation (`evaluate`), and the process (`controller`).
Everything torch — C2VDN, the baselines, training — is in `agents.learn`, which nothing here imports.
"""

import simhub.determinism  # noqa: F401 - first: numpy's AVX-512 kernels off before numpy is imported

# isort: split

from agents.classical import ClassicalController
from agents.policy_file import NumpyPolicy
from agents.registry import POLICY_NAMES, load_policy

__all__ = ["POLICY_NAMES", "ClassicalController", "NumpyPolicy", "load_policy"]
