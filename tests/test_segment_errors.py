"""The hub's running errors: evaluated in blocks small enough for a realtime step, the same ROWs whatever the block."""

import numpy as np

from simhub.config import TaskConfig
from simhub.formation import Formation
from simhub.swarm import SegmentErrors


def _rows(n_fish: int, block_steps: int | None, steps: int = 40) -> list[dict]:
    rng = np.random.default_rng(3)
    segment = SegmentErrors(Formation.make(n_fish, 80.0, "equal"), TaskConfig(), 0, keep_poses=False)
    if block_steps is not None:
        segment.block_steps = block_steps
    for k in range(steps + 1):
        segment.add(rng.uniform(60, 140, (n_fish, 2)), rng.uniform(-3, 3, n_fish), None if k == 0 else [0] * n_fish)
    return segment.rows()


def test_a_block_holds_fewer_states_the_more_fish_so_no_step_carries_a_long_evaluation():
    blocks = {n: SegmentErrors(Formation.make(n, 90.0, "equal"), TaskConfig(), 0, False).block_steps
              for n in (3, 10, 30, 100)}  # fmt: skip
    assert blocks == {3: 250, 10: 250, 30: 27, 100: 2}


def test_the_rows_do_not_depend_on_the_block_size():
    whole = _rows(12, 250)
    assert whole and _rows(12, 1) == whole and _rows(12, 7) == whole
