"""The simulated pool of one run without the network: membership, formation, messages in and out, error ROWs.

`SwarmSim` is what the hub steps and what `shoal replay verify` re-runs: one `Pool` (B = 1)
whose fish ids are its noise lanes. It takes the run's messages (actions, membership, a
formation) and gives the messages the hub publishes (observations, camera frames, swarm
states, start poses); `simhub.hub` only moves them over Zenoh.

Membership: a fish joins or leaves at a step boundary; the formation re-spaces for the new
count unless its slots fit. The first fish start where `Pool.reset` puts them; a fish joining
later starts at `simhub.core.join_pose` (keyed by the run's seed and its id). The task needs
two fish: with fewer, the fish present are parked and the pool waits.
"""

from __future__ import annotations

import logging
import time
from array import array
from dataclasses import dataclass, field

import numpy as np

from simhub.actions import STOP
from simhub.camera import CameraConfig, camera_frame
from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool, join_pose
from simhub.episode import EpisodeResult, evaluate_poses
from simhub.errors import ShoalError, require_positive
from simhub.formation import DEFAULT_RADIUS_CM, POOL_CENTRE_CM, Formation, fitted_formation, slot_list
from simhub.metrics import WINDOWS, error_row_of_step_sums, window_slice
from simhub.observation import OBS_LAYOUT_VERSION
from simhub.wire.messages import CameraFrame, FishObservation, FormationMessage, StartPoses, SwarmState

log = logging.getLogger("shoal.hub")


@dataclass(frozen=True)
class SwarmSettings:
    """The simulated pool of one run: seed, starting formation, fish model, task and camera."""

    seed: int = 0
    """Seed of the start poses and of all noise."""
    radius_cm: float = DEFAULT_RADIUS_CM
    """Target radius R_C of the starting formation."""
    slots: str | list[float] = "equal"
    """Starting slots: a preset name or one angle per fish (rad)."""
    centre_cm: tuple[float, float] = POOL_CENTRE_CM
    """Target circle centre of the starting formation."""
    model: ModelConfig = field(default_factory=ModelConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    """What the simulated camera gets wrong (hub --output detections)."""
    keep_poses: bool = True
    """Keep every pose of the segment (for `segment()`, a plot); False keeps only what its ROWs need,
    so a run of hours holds its memory (the hub without --plot)."""

    def __post_init__(self) -> None:
        require_positive("radius_cm", self.radius_cm)
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ShoalError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass
class _Parked:
    """A fish kept while fewer than two are live (the pool cannot step one fish)."""

    xy_cm: np.ndarray
    heading_rad: float
    motion_state: np.ndarray


class SwarmSim:
    """The run's pool and bookkeeping, without the network: messages in, messages out."""

    def __init__(self, settings: SwarmSettings | None = None, mode: str = "lockstep") -> None:
        self.settings = settings or SwarmSettings()
        self.mode = mode
        """Recorded in every swarm state ('lockstep' or 'realtime')."""
        self.members: list[int] = []
        self.pool: Pool | None = None
        self.step = 0
        s = self.settings
        self.formation_spec = FormationMessage(
            stamp=time.time(),
            centre_cm=list(s.centre_cm),
            radius_cm=float(s.radius_cm),
            slots_rad=slot_list(s.slots),
            name=s.slots if isinstance(s.slots, str) else "custom",
        )
        self._segment: SegmentErrors | None = None
        """The states since the last membership or formation change, reduced to what their ROWs need."""
        self._parked: dict[int, _Parked] = {}

    # --- membership and formation ---------------------------------------------------------
    def set_members(self, fish: list[int]) -> bool:
        """Put a new membership in force at this step boundary; True if it changed."""
        fish = sorted(set(fish))
        if fish == self.members:
            return False
        old = self._current_fish()
        self.members = fish
        self._segment = None
        if len(fish) < 2:
            self._parked.update({f: old[f] for f in fish if f in old})
            self.pool = None
            return True
        formation = self.resolved_formation()
        s = self.settings
        pool = Pool(len(fish), 1, s.seed, s.model, s.task, formation, fish_ids=fish)
        if self.step == 0:  # nothing has moved yet: every fish starts where reset puts it
            pool.reset()
        else:
            xy = np.zeros((1, len(fish), 2))
            heading = np.zeros((1, len(fish)))
            for i, f in enumerate(fish):
                known = old.get(f) or self._parked.get(f)
                if known is not None:
                    xy[0, i], heading[0, i], pool.motion_state[0, i] = (
                        known.xy_cm,
                        known.heading_rad,
                        known.motion_state,
                    )
                else:
                    xy[0, i], heading[0, i] = join_pose(s.seed, f, formation.centre_cm, formation.radius_cm, s.task)
            pool.step_count[:] = self.step
            pool.set_poses(xy, heading)
        self._parked = {}
        self.pool = pool
        self._new_segment()
        return True

    def _current_fish(self) -> dict[int, _Parked]:
        """Every live fish's pose and motion state, by id."""
        if self.pool is None:
            return {}
        p = self.pool
        return {
            f: _Parked(p.xy_cm[0, i].copy(), float(p.heading_rad[0, i]), p.motion_state[0, i].copy())
            for i, f in enumerate(self.members)
        }

    def set_formation(self, spec: FormationMessage) -> bool:
        """Put a new formation in force from this step on; True if it changed what the fish see."""
        now = self.formation_spec
        if (spec.centre_cm, spec.radius_cm, spec.slots_rad) == (now.centre_cm, now.radius_cm, now.slots_rad):
            return False
        self.formation_spec = spec
        if self.pool is not None:
            self.pool.set_formation(self.resolved_formation())
            self._new_segment()
        return True

    def resolved_formation(self) -> Formation:
        """The formation in force for the live fish: the spec's slots if they fit, else equal spacing."""
        spec, n = self.formation_spec, max(len(self.members), 2)
        if spec.slots_rad is not None and len(spec.slots_rad) != n:
            log.warning(
                "formation %r has %d slots for %d fish: equal spacing instead", spec.name, len(spec.slots_rad), n
            )
        return fitted_formation(n, spec.radius_cm, spec.slots_rad, tuple(spec.centre_cm), spec.name)

    def seek(self, step: int, members: list[int], formation: FormationMessage) -> None:
        """Put the simulator at `step` with `members` and `formation` in force, as a recording says the hub was.

        A membership change resolves the formation for the new members (as the hub does);
        otherwise the formation is changed in place.
        """
        self.step = int(step)
        if sorted(members) != self.members:
            self.formation_spec = formation
            self.set_members(members)
        else:
            self.set_formation(formation)

    # --- one step -------------------------------------------------------------------------
    def _live_pool(self) -> Pool:
        if self.pool is None:
            raise ShoalError(f"the pool has {len(self.members)} fish: it needs two to step or observe")
        return self.pool

    def observations(self, stamp: float) -> list[FishObservation]:
        """Every live fish's observation of the current step."""
        pool = self._live_pool()
        values = pool.obs[0].tolist()
        neighbours = pool.neighbours[0].tolist()
        ids = self.members
        return [
            FishObservation(f, self.step, stamp, OBS_LAYOUT_VERSION, values[i], [ids[j] for j in neighbours[i]])
            for i, f in enumerate(ids)
        ]

    def camera(self, stamp: float) -> tuple[CameraFrame, list[int | None]]:
        """The simulated camera's frame of the current step, and which fish each detection shows."""
        pool, s = self._live_pool(), self.settings
        detections, truth = camera_frame(
            s.seed, 0, self.step, np.asarray(self.members), pool.xy_cm[0], pool.heading_rad[0], s.camera, s.model
        )
        return CameraFrame(self.step, stamp, detections), truth

    def true_poses(self) -> dict[int, tuple[np.ndarray, float]]:
        """Every live fish's true pose of the current step: id -> ((2,) xy cm, heading rad)."""
        pool = self._live_pool()
        return {f: (pool.xy_cm[0, i].copy(), float(pool.heading_rad[0, i])) for i, f in enumerate(self.members)}

    def start_poses(self, stamp: float, fish: list[int] | None = None) -> StartPoses:
        """The current true poses of `fish` (default: all), as known start poses for a tracker."""
        pool = self._live_pool()
        index = [self.members.index(f) for f in (fish if fish is not None else self.members)]
        return StartPoses(
            self.step, stamp, [self.members[i] for i in index], pool.xy_cm[0, index].tolist(),
            pool.heading_rad[0, index].tolist(),
        )  # fmt: skip

    def state(self, stamp: float, actions: list[int] | None, late: list[int]) -> SwarmState:
        """The swarm state of the current step with the actions applied at it (None after the last step)."""
        pool = self._live_pool()
        f = pool.formation(0)
        return SwarmState(
            step=self.step,
            stamp=stamp,
            seed=self.settings.seed,
            mode=self.mode,
            fish=list(self.members),
            xy_cm=pool.xy_cm[0].tolist(),
            heading_rad=pool.heading_rad[0].tolist(),
            action=actions,
            late=late,
            formation={
                "centre_cm": list(f.centre_cm),
                "radius_cm": f.radius_cm,
                "slots_rad": list(f.slot_angles_rad),
                "name": f.name,
            },
        )

    def advance(self, actions: dict[int, int]) -> tuple[list[int], list[int]]:
        """Step the pool with each member's action (missing ones get the safe stop); returns (applied, late)."""
        pool = self._live_pool()
        applied = [actions.get(f, STOP) for f in self.members]
        late = [f for f in self.members if f not in actions]
        pool.step(np.asarray([applied], dtype=np.int64))
        self.step += 1
        self._record(applied)
        return applied, late

    def _record(self, action: list[int] | None) -> None:
        """Add the current true pose to the segment (the first state of a segment has no action)."""
        pool = self._live_pool()
        self._segment.add(pool.xy_cm[0].copy(), pool.heading_rad[0].copy(), action)

    def _new_segment(self) -> None:
        self._segment = None
        if self.pool is not None:
            s = self.settings
            self._segment = SegmentErrors(self.pool.formation(0), s.task, s.seed, s.keep_poses)
            self._record(None)

    def segment(self) -> EpisodeResult | None:
        """The run since the last membership or formation change as an evaluated episode (None without keep_poses)."""
        return None if self._segment is None or self.pool is None else self._segment.episode()

    def rows(self) -> list[dict]:
        """The formation's error ROWs over the steps since the last membership or formation change."""
        return [] if self._segment is None else self._segment.rows()


class SegmentErrors:
    """A segment's states reduced as they come: each step's error sums over the fish and its near-collision
    onsets (24 bytes a step), from poses evaluated a block at a time; every pose too if asked."""

    BLOCK_STEPS = 250
    """At most this many states a block (a numpy call's overhead is most of a small block's cost)..."""
    BLOCK_PAIRS = 25_000
    """...and at most about this many fish pairs (steps x N^2) a block: a block is evaluated inside a step, and
    250 steps of 100 fish took 180-300 ms, late for 7 realtime ticks; 2 steps of 100 take about 3 ms."""

    def __init__(self, formation: Formation, task: TaskConfig, seed: int, keep_poses: bool) -> None:
        self.formation, self.task, self.seed = formation, task, seed
        self._block: list[tuple[np.ndarray, np.ndarray]] = []
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        """The last pose already reduced: the next block's near-collision onsets start from it."""
        self.tracking_step_sum = array("d")
        self.formation_step_sum = array("d")
        self.onsets = array("q")
        self.actions = array("q")
        self.n_fish = len(formation.slot_angles_rad)
        self.block_steps = max(1, min(self.BLOCK_STEPS, self.BLOCK_PAIRS // self.n_fish**2))
        self._poses: list[tuple[np.ndarray, np.ndarray]] | None = [] if keep_poses else None

    def add(self, xy_cm: np.ndarray, heading_rad: np.ndarray, action: list[int] | None) -> None:
        """One state: its true poses (N, 2) cm and (N,) rad, and the actions that led to it (None for the first)."""
        self._block.append((xy_cm, heading_rad))
        if self._poses is not None:  # only a segment that keeps its poses keeps its actions (8 bytes a fish a step)
            self._poses.append((xy_cm, heading_rad))
            if action is not None:
                self.actions.extend(action)
        if len(self._block) >= self.block_steps:
            self._reduce()

    def _reduce(self) -> None:
        if not self._block:
            return
        states = ([self._last] if self._last is not None else []) + self._block
        done = evaluate_poses(self.formation, np.stack([s[0] for s in states]), np.stack([s[1] for s in states]),
                              np.zeros((len(states) - 1, self.n_fish), np.int64), self.seed, self.task)  # fmt: skip
        skip = 1 if self._last is not None else 0
        self.tracking_step_sum.extend(done.tracking_sq_cm2[skip:].sum(axis=-1))
        self.formation_step_sum.extend(done.formation_sq_cm2[skip:].sum(axis=-1))
        self.onsets.extend(done.collision_onsets[skip:])
        self._last = self._block[-1]
        self._block = []

    def rows(self) -> list[dict]:
        """One error ROW per window over states 1..T (those the actions led to); [] before the first step."""
        self._reduce()
        n_steps = len(self.tracking_step_sum) - 1
        if n_steps < 1:
            return []
        tracking = np.frombuffer(self.tracking_step_sum, dtype=np.float64)[1:]
        formation = np.frombuffer(self.formation_step_sum, dtype=np.float64)[1:]
        onsets = np.frombuffer(self.onsets, dtype=np.int64)[1:]
        rows = []
        for window in WINDOWS:
            w = window_slice(window, n_steps)
            rows.append(error_row_of_step_sums(self.n_fish, window, tracking[w], formation[w], int(onsets[w].sum())))
        return rows

    def episode(self) -> EpisodeResult | None:
        """Every kept pose as an evaluated episode; None if poses are not kept or there is no step yet."""
        if self._poses is None or len(self._poses) < 2:
            return None
        actions = np.frombuffer(self.actions, dtype=np.int64).reshape(len(self._poses) - 1, self.n_fish)
        return evaluate_poses(self.formation, np.stack([p[0] for p in self._poses]),
                              np.stack([p[1] for p in self._poses]), actions, self.seed, self.task)  # fmt: skip
