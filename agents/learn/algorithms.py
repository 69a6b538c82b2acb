"""The registry of learning algorithms (torch): name to class. Tests and `shoal train` read it."""

from __future__ import annotations

from agents.learn import ALGORITHM_NAMES
from agents.learn.c2vdn import C2VDN
from agents.learn.common import Algorithm
from agents.learn.ddpg import DDPG
from agents.learn.dqn import DQN
from agents.learn.maddpg import MADDPG
from agents.learn.vdn import VDN
from simhub.errors import ShoalError

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (C2VDN, VDN, DQN, DDPG, MADDPG)}
if tuple(ALGORITHMS) != ALGORITHM_NAMES:  # the torch-free list the CLI reads must name exactly these
    raise ImportError(f"agents.learn.ALGORITHM_NAMES {ALGORITHM_NAMES} does not match the classes {tuple(ALGORITHMS)}")


def algorithm_class(name: str) -> type[Algorithm]:
    """The class of algorithm `name`."""
    if name not in ALGORITHMS:
        raise ShoalError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return ALGORITHMS[name]
