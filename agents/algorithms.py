"""The registry of learning algorithms (torch): name to class. Tests and `shoal train` read it."""

from __future__ import annotations

from agents.c2vdn import C2VDN
from agents.common import Algorithm
from agents.ddpg import DDPG
from agents.dqn import DQN
from agents.maddpg import MADDPG
from agents.vdn import VDN
from simhub.errors import ShoalError

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (C2VDN, VDN, DQN, DDPG, MADDPG)}
ALGORITHM_NAMES = tuple(ALGORITHMS)


def algorithm_class(name: str) -> type[Algorithm]:
    """The class of algorithm `name`."""
    if name not in ALGORITHMS:
        raise ShoalError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return ALGORITHMS[name]
