"""agents.learn: everything torch — C2VDN and the baselines, the training loop, the Table II analogue.

The names below import no torch, so the command line can list and check them without it;
`agents.learn.algorithms` holds the classes (and checks it has exactly these names).
"""

ALGORITHM_NAMES = ("c2vdn", "vdn", "dqn", "ddpg", "maddpg")
"""The learning algorithms, by the name `shoal train --algo` takes."""
