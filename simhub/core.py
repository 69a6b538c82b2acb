"""The simulated pool: B environments x N fish stepped together, with no Python loop over either.

Training uses large B; the hub uses B = 1. Both run this one copy of the physics:

    heading(k+1) = heading(k) + dpsi(a) + e_M,heading
    p(k+1)       = p(k) + delta_p(a) [cos, sin](heading(k) + dpsi(a) / 2) + e_M,position

with delta_p(a), dpsi(a) from `simhub.dynamics` (Table I, CPG lags, the reference robot or a
fitted F_s), then walls. Observations come from observed poses p~ = p + e_O through `simhub.observation`.
All noise is drawn from `simhub.noise`, keyed by (seed, episode, step, fish id, channel).

At B = 1 a numpy call costs far more than its arithmetic, so a step is written for few calls at any B:
poses are held as planes (x, y, heading: (3, B, N)) so that every operand is contiguous and of one shape,
and a small pool draws its step noise many steps at a time (`StepNoise`). Each value is the same
arithmetic on the same operands as one fish at a time: a batch equals its single pools bit for bit.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from simhub import noise
from simhub.actions import N_ACTIONS, SPEED_LEVELS, STOP, TURNS, validate_actions
from simhub.config import ModelConfig, TaskConfig
from simhub.dynamics import make_dynamics
from simhub.errors import ShoalError, require_finite
from simhub.formation import POOL_CENTRE_CM, Formation, preset_slots, validate_n_fish
from simhub.geometry import TWO_PI, wrap_angle
from simhub.metrics import StepErrors, step_errors
from simhub.observation import OBS_SIZE, FormationObserver, Observation, reward_of_planes

# Noise channels of a step key: observation error at step k (0, 1, 2), motion error of step k -> k+1 (3, 4, 5),
# drawn side by side in pairs: [..., c, 0] is channel c of the observation, [..., c, 1] channel c of the motion.
MIDDLE_SPEED = SPEED_LEVELS.index("middle")
"""The speed level the effort term (TaskConfig.effort_weight) does not charge."""
_STEP_CHANNELS = (0, 3, 1, 4, 2, 5)
_NOISE_DRAWS = 1024
"""Fish-steps of step noise drawn at a time: a small pool draws the noise of many steps in one go (at most
_NOISE_STEPS), a training batch one step's. The draws are pure functions of the step, so this changes no value."""
_NOISE_STEPS = 128
_RESET_CHANNELS = (6, 7, 8, 9)
"""Start of an episode: angular position, offset d_i, heading alpha_i, slot arc."""
_WIDE_CHANNELS = (10, 11, 12)
"""A wide start (training): whether, d_i, alpha_i; per fish."""
_ARC_CHANNELS = (13, 14, 15)
"""Equal arcs (training): whether, the arc a, which fish closes; on the first fish's lane, per environment."""
_BUNCH_CHANNELS = (16, 17, 18)
"""A bunched start (training): whether, the sector's width, where it starts; first fish's lane, per environment."""
_ORDER_CHANNELS = (19,)
"""An unordered start (training): whether; first fish's lane, per environment."""


def _slots_from_arcs(arcs: np.ndarray) -> np.ndarray:
    """Slot angles (B, N) rad from the arcs between consecutive slots (B, N): the first slot at 0."""
    return np.concatenate([np.zeros((len(arcs), 1)), np.cumsum(arcs[:, :-1], axis=-1)], axis=-1)


def start_offsets(u_offset: np.ndarray, u_heading: np.ndarray, task: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """The paper's start offsets from uniforms: d_i (cm) and alpha_i (rad) drawn from the task's ranges."""
    lo, hi = task.start_offset_range_cm
    d_i = lo + (hi - lo) * u_offset
    lo, hi = task.start_heading_range_rad
    return d_i, lo + (hi - lo) * u_heading


def start_pose(
    theta_rad: np.ndarray,
    d_i: np.ndarray,
    alpha_i: np.ndarray,
    centre_cm: np.ndarray,
    radius_cm: np.ndarray,
    task: TaskConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The pose at angular position theta, d_i inside the circle, alpha_i off its tangent in the travel direction.

    theta, d_i, alpha_i (..., N); centre (..., 2) and radius (...) broadcast against them.
    Returns xy (..., N, 2) cm and heading (..., N) rad.
    """
    rho = np.asarray(radius_cm)[..., None] - d_i
    xy = np.asarray(centre_cm)[..., None, :] + rho[..., None] * np.stack(
        [np.cos(theta_rad), np.sin(theta_rad)], axis=-1
    )
    heading = wrap_angle(theta_rad + task.direction_sign * 0.5 * np.pi + alpha_i)
    return xy, heading


def join_pose(
    seed: int, fish_id: int, centre_cm: np.ndarray, radius_cm: float, task: TaskConfig
) -> tuple[np.ndarray, float]:
    """Where a fish joining a running pool starts: ((2,) xy cm, heading rad), a pure function of seed and id.

    It is the pose an unordered reset (`start_order="random"`) of episode 0 would give fish `fish_id`.
    """
    key = noise.step_keys(np.array([seed]), np.array([0]), np.array([noise.RESET_STEP], dtype=np.uint64))
    u = noise.uniforms(key, noise.lane_keys(np.array([fish_id]), _RESET_CHANNELS))[0, 0]
    d_i, alpha_i = start_offsets(u[None, 1], u[None, 2], task)
    xy, heading = start_pose(TWO_PI * u[None, 0], d_i, alpha_i, np.asarray(centre_cm), radius_cm, task)
    return xy[0], float(heading[0])


class StepNoise(NamedTuple):
    """The noise of K consecutive steps of every environment, drawn in one go; row r is step `step_count + r`.

    Positions are planes, x then y: (K, 2, B, N).
    """

    rows: dict[bytes, int]
    """The row of each step, by the bytes of the (B,) step counters."""
    drawn_for: tuple
    """(seeds bytes, episode bytes, model): what the draws depend on besides the step."""
    obs_error: np.ndarray
    """(K, 3, B, N) e_O: the observed pose's error, x cm, y cm, heading rad."""
    motion_cm: np.ndarray | None
    """(K, 2, B, N) e_M's position part, in a uniform direction; None when it lies along the course."""
    motion_magnitude_cm: np.ndarray | None
    """(K, B, N) e_M's magnitude when it lies along the course."""
    motion_turn_rad: np.ndarray | None
    """(K, B, N) 0 (forward) or pi (back): e_M's direction relative to the course when it lies along it."""
    motion_heading_rad: np.ndarray
    """(K, B, N) e_M's heading part."""


class StepResult(NamedTuple):
    """What one step returns: observations (B, N, 11), rewards (B, N), truncation flags (B,)."""

    obs: np.ndarray
    reward: np.ndarray
    truncated: np.ndarray


class Pool:
    """B simulated pools of N fish each, sharing one formation shape and one model."""

    def __init__(
        self,
        n_fish: int,
        n_envs: int = 1,
        seed: int = 0,
        model: ModelConfig | None = None,
        task: TaskConfig | None = None,
        formation: Formation | None = None,
        slots: str | list[float] = "equal",
        fish_ids: list[int] | np.ndarray | None = None,
    ) -> None:
        """`formation` fixes the circle; without it each episode draws R_C ~ U(60, 90) and uses `slots`."""
        self.n_fish = validate_n_fish(n_fish)
        if isinstance(n_envs, bool) or int(n_envs) != n_envs or n_envs < 1:
            raise ShoalError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        self.n_envs = int(n_envs)
        self.model = model or ModelConfig()
        self.task = task or TaskConfig()
        self.fish_ids = np.arange(self.n_fish) if fish_ids is None else np.asarray(fish_ids, dtype=np.int64)
        if self.fish_ids.shape != (self.n_fish,) or len(set(self.fish_ids.tolist())) != self.n_fish:
            raise ShoalError(f"fish_ids must be {self.n_fish} distinct integers, got {list(self.fish_ids)!r}")
        self._step_lanes = noise.lane_keys(self.fish_ids, _STEP_CHANNELS)
        self._noise_steps = max(1, min(_NOISE_STEPS, _NOISE_DRAWS // (self.n_envs * self.n_fish)))
        self._step_noise: StepNoise | None = None
        """The step noise drawn last (`_noise_now`)."""
        self._formations: dict[int, tuple[tuple, Formation]] = {}
        """The last `formation(env)` of each environment, with what it was made of."""
        self._reset_lanes = noise.lane_keys(self.fish_ids, _RESET_CHANNELS)
        self._wide_lanes = noise.lane_keys(self.fish_ids, _WIDE_CHANNELS)
        self._arc_lanes = noise.lane_keys(self.fish_ids[:1], _ARC_CHANNELS)
        self._bunch_lanes = noise.lane_keys(self.fish_ids[:1], _BUNCH_CHANNELS)
        self._order_lanes = noise.lane_keys(self.fish_ids[:1], _ORDER_CHANNELS)
        self._radius_lane = noise.lane_keys(np.array([noise.EPISODE_LANE]), (0,))
        self.dynamics = make_dynamics(self.model)
        self._fixed_formation = formation
        if formation is not None:
            self._check_formation(formation)
            slot_angles = np.asarray(formation.slot_angles_rad)
        else:
            slot_angles = preset_slots(slots, self.n_fish) if isinstance(slots, str) else np.asarray(slots, dtype=float)
            Formation.make(self.n_fish, 1.0, slot_angles)  # validates the slot list
        self.slot_angles_rad = np.broadcast_to(slot_angles, (self.n_envs, self.n_fish)).copy()
        self.centre_cm = np.broadcast_to(
            np.asarray(formation.centre_cm if formation else POOL_CENTRE_CM), (self.n_envs, 2)
        ).copy()
        self.radius_cm = np.full(self.n_envs, formation.radius_cm if formation else np.nan)
        self.observer = FormationObserver.of(self.centre_cm, self.radius_cm, self.slot_angles_rad, self.task)
        """The formation's observation inputs (d_hat_ij, ring order): known before the first reset if it is fixed."""
        self.reward_observer = self._reward_observer()
        """The observer whose values the reward is computed from (true poses), if its neighbours are not the
        observation's (TaskConfig.reward_neighbours); else None."""
        self.seeds = np.asarray(seed, dtype=np.uint64) + np.arange(self.n_envs, dtype=np.uint64)
        self.episode = np.zeros(self.n_envs, dtype=np.uint64)
        self.step_count = np.zeros(self.n_envs, dtype=np.int64)
        self.xy_cm = np.zeros((self.n_envs, self.n_fish, 2))
        self.heading_rad = np.zeros((self.n_envs, self.n_fish))
        self.motion_state = self.dynamics.initial_state((self.n_envs, self.n_fish))
        """Per-fish state of the dynamics (simhub.dynamics): transient speed and turn, or the CPG's R and X."""
        self.observed_xy_cm = np.zeros_like(self.xy_cm)
        self.observed_heading_rad = np.zeros_like(self.heading_rad)
        self.obs = np.zeros((self.n_envs, self.n_fish, OBS_SIZE))
        self.neighbours = np.zeros((self.n_envs, self.n_fish, 2), dtype=np.int64)
        self._episodes_started = False

    # --- formation -------------------------------------------------------------------------
    def _check_formation(self, formation: Formation) -> None:
        if formation.n_fish != self.n_fish:
            raise ShoalError(f"formation has {formation.n_fish} slots but the pool has {self.n_fish} fish")

    def set_formation(self, formation: Formation) -> None:
        """Put a new formation in force in every environment, from the next observation on."""
        self._check_formation(formation)
        self._fixed_formation = formation
        self.slot_angles_rad[:] = formation.slot_angles_rad
        self.centre_cm[:] = formation.centre_cm
        self.radius_cm[:] = formation.radius_cm
        self._refresh_formation()
        self._observe()

    def formation(self, env: int = 0) -> Formation:
        """The formation in force in environment `env` (made and checked once while it stays in force)."""
        name = self._fixed_formation.name if self._fixed_formation else "custom"
        key = (self.radius_cm[env].tobytes(), self.slot_angles_rad[env].tobytes(), self.centre_cm[env].tobytes(), name)
        made = self._formations.get(env)
        if made is None or made[0] != key:
            formation = Formation(
                float(self.radius_cm[env]), tuple(self.slot_angles_rad[env]), tuple(self.centre_cm[env]), name
            )
            self._formations[env] = made = (key, formation)
        return made[1]

    def _refresh_formation(self) -> None:
        self.observer = FormationObserver.of(self.centre_cm, self.radius_cm, self.slot_angles_rad, self.task)
        self.reward_observer = self._reward_observer()

    def _reward_observer(self) -> FormationObserver | None:
        rule = self.task.reward_neighbours
        if rule in ("same", self.task.neighbours):
            return None
        task = replace(self.task, neighbours=rule)
        return FormationObserver.of(self.centre_cm, self.radius_cm, self.slot_angles_rad, task)

    @property
    def expected_cm(self) -> np.ndarray:
        """(B, N, N) expected distances d_hat_ij of the formation in force."""
        return self.observer.expected_cm

    # --- episode start ---------------------------------------------------------------------
    def reset(self, seed: int | None = None, episode: int | None = None) -> np.ndarray:
        """Start a new episode in every environment as the paper does; returns observations (B, N, 11).

        With `seed`, environment b is reseeded to seed + b and its episode counter restarts;
        `episode` sets the counter (resuming a training run draws the episodes it would have).
        """
        if seed is not None:
            self.seeds = np.asarray(seed, dtype=np.uint64) + np.arange(self.n_envs, dtype=np.uint64)
            self.episode[:] = 0
        elif self._episodes_started:
            self.episode += np.uint64(1)
        if episode is not None:
            self.episode[:] = episode
        self._episodes_started = True
        self.step_count[:] = 0
        key = noise.step_keys(self.seeds, self.episode, np.full(self.n_envs, noise.RESET_STEP, dtype=np.uint64))
        task = self.task
        if self._fixed_formation is None:
            low, high = task.radius_range_cm
            self.radius_cm = low + (high - low) * noise.uniforms(key, self._radius_lane)[:, 0, 0]
        u = noise.uniforms(key, self._reset_lanes)
        if task.slot_sampling == "random_arcs":
            self.slot_angles_rad = self._random_slots(u[..., 3])
            if task.pair_arcs_fraction > 0:
                self._pair_arcs(noise.uniforms(key, self._arc_lanes)[:, 0, :])
        self._refresh_formation()
        s = task.direction_sign
        angles = TWO_PI * u[..., 0]
        if task.bunched_start_fraction > 0:
            angles = self._bunched(angles, noise.uniforms(key, self._bunch_lanes)[:, 0, :])
        if task.start_order == "slot":
            # Random angular positions, given to the fish in the cyclic order of their slots.
            rank = np.argsort(np.argsort(np.mod(self.slot_angles_rad * s, TWO_PI), axis=-1), axis=-1)
            theta = s * np.take_along_axis(np.sort(angles, axis=-1), rank, axis=-1)
            if task.unordered_start_fraction > 0:
                unordered = noise.uniforms(key, self._order_lanes)[:, 0, 0] < task.unordered_start_fraction
                theta = np.where(unordered[:, None], angles, theta)
        else:
            theta = angles
        d_i, alpha_i = start_offsets(u[..., 1], u[..., 2], task)
        if task.wide_start_fraction > 0:  # some fish far off the circle, any heading: out of reach, at the walls
            w = noise.uniforms(key, self._wide_lanes)
            wide = w[..., 0] < task.wide_start_fraction
            lo, hi = task.wide_offset_range_cm
            d_i = np.where(wide, lo + (hi - lo) * w[..., 1], d_i)
            alpha_i = np.where(wide, np.pi * (2.0 * w[..., 2] - 1.0), alpha_i)
        self.xy_cm, self.heading_rad = start_pose(theta, d_i, alpha_i, self.centre_cm, self.radius_cm, task)
        self.motion_state = self.dynamics.initial_state((self.n_envs, self.n_fish))
        self._apply_walls()
        self._observe()
        return self.obs

    def _random_slots(self, u: np.ndarray) -> np.ndarray:
        """Slots with Dirichlet(1) arcs above the minimum arc, from one uniform per fish (B, N)."""
        spare = TWO_PI - self.n_fish * self.task.min_arc_rad
        if spare <= 0:
            raise ShoalError(
                f"min_arc_rad {self.task.min_arc_rad:.3f} leaves no room for {self.n_fish} fish on the circle"
            )
        exponential = -np.log1p(-u)
        arcs = self.task.min_arc_rad + spare * exponential / exponential.sum(axis=-1, keepdims=True)
        return _slots_from_arcs(arcs)

    def _pair_arcs(self, u: np.ndarray) -> None:
        """In a fraction of environments: N - 1 equal arcs a and one closing arc (a fish with two close
        neighbours, as in a crowded ring), from three uniforms per environment (B, 3)."""
        n = self.n_fish
        lo, hi = self.task.pair_arc_range_rad
        a = np.minimum(lo + (hi - lo) * u[:, 1], 0.95 * TWO_PI / n)
        arcs = np.repeat(a[:, None], n, axis=1)
        arcs[:, -1] = TWO_PI - (n - 1) * a
        arcs = np.take_along_axis(arcs, (np.arange(n)[None, :] + (u[:, 2:3] * n).astype(int)) % n, axis=1)
        slots = _slots_from_arcs(arcs)
        chosen = u[:, 0] < self.task.pair_arcs_fraction
        self.slot_angles_rad = np.where(chosen[:, None], slots, self.slot_angles_rad)

    def _bunched(self, angles: np.ndarray, u: np.ndarray) -> np.ndarray:
        """In a fraction of environments every fish starts inside one sector of the circle (a crowded start),
        from three uniforms per environment (B, 3): whether, the sector's width, where it starts."""
        lo, hi = self.task.bunched_arc_range_rad
        sector = angles / TWO_PI * (lo + (hi - lo) * u[:, 1:2]) + TWO_PI * u[:, 2:3]
        return np.where((u[:, 0] < self.task.bunched_start_fraction)[:, None], np.mod(sector, TWO_PI), angles)

    def set_poses(self, xy_cm: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
        """Place the fish at given true poses, (B, N, 2) cm and (B, N) rad; returns observations."""
        xy = require_finite("xy_cm", np.asarray(xy_cm, dtype=float))
        heading = require_finite("heading_rad", np.asarray(heading_rad, dtype=float))
        if xy.shape != self.xy_cm.shape or heading.shape != self.heading_rad.shape:
            raise ShoalError(
                f"poses must be xy {self.xy_cm.shape} and heading {self.heading_rad.shape}, "
                f"got {xy.shape} and {heading.shape}"
            )
        if np.isnan(self.radius_cm).any():
            raise ShoalError("set_poses needs a formation: pass formation= to Pool or call reset() first")
        self._episodes_started = True
        self.xy_cm, self.heading_rad = xy.copy(), wrap_angle(heading)
        self._refresh_formation()
        self._observe()
        return self.obs

    # --- one step --------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> StepResult:
        """Apply one action index per fish, (B, N), advance 1/25 s, and observe.

        STOP (-1) is the safe action: the fish's commanded motion is zero and, not swimming, it
        gets no motion error; with transient dynamics it glides to rest through the lag.
        """
        if not self._episodes_started:
            raise ShoalError("step() before reset(): call reset() or set_poses() first")
        a, any_stopped = self._checked_actions(actions)
        drawn, row = self._noise_now()  # step k's key: the observation of step k drew on it too
        delta_p, dpsi, self.motion_state = self.dynamics.motion(a, self.motion_state)
        # Poses as planes (3, B, N), x, y, heading: every operand below is contiguous (see observe_planes).
        xy = np.ascontiguousarray(self.xy_cm.transpose(2, 0, 1))
        course = self.heading_rad + 0.5 * dpsi
        move = np.empty_like(xy)
        np.cos(course, out=move[0])
        np.sin(course, out=move[1])
        move *= delta_p
        poses = np.empty((3, self.n_envs, self.n_fish))
        xy = np.add(xy, move, out=poses[:2])
        if drawn.motion_cm is not None:
            disturbance_cm = drawn.motion_cm[row]
        else:
            direction = course + drawn.motion_turn_rad[row]
            disturbance_cm = np.empty_like(move)
            np.cos(direction, out=disturbance_cm[0])
            np.sin(direction, out=disturbance_cm[1])
            disturbance_cm *= drawn.motion_magnitude_cm[row]
        heading_noise = drawn.motion_heading_rad[row]
        if any_stopped:
            stopped = a == STOP
            disturbance_cm = np.where(stopped, 0.0, disturbance_cm)
            heading_noise = np.where(stopped, 0.0, heading_noise)
        xy += disturbance_cm
        if self.model.walls == "clamp":
            xy[0].clip(0.0, self.model.pool_width_cm, out=xy[0])
            xy[1].clip(0.0, self.model.pool_height_cm, out=xy[1])
        wrap_angle(self.heading_rad + dpsi + heading_noise, out=poses[2])
        self.xy_cm, self.heading_rad = xy.transpose(1, 2, 0), poses[2]
        self.step_count += 1
        planes = self._observe(poses, (drawn, row + 1) if row + 1 < len(drawn.rows) else None)
        if self.task.reward_from == "true":
            planes = (self.reward_observer or self.observer).observe_planes(poses)[0]
        task = self.task
        r = reward_of_planes(planes, task.tracking_weight, task.proximity_weight, task.proximity_cm, task.gap_huber_cm,
                             task.gap_dead_band_cm)  # fmt: skip
        if task.effort_weight:  # the low and high speed levels cost k, the middle one and STOP nothing
            r -= task.effort_weight * np.where(a == STOP, 0, np.abs(a // len(TURNS) - MIDDLE_SPEED))
        return StepResult(self.obs, r, self.step_count >= task.episode_steps)

    def _checked_actions(self, actions) -> tuple[np.ndarray, bool]:
        """(B, N) int64 action indices, and whether any is STOP; ShoalError on anything else."""
        if type(actions) is np.ndarray and actions.dtype == np.int64 and actions.shape == self.heading_rad.shape:
            if actions.size <= 64:  # a small pool: Python's min and max cost less than two numpy reductions
                flat = actions.ravel().tolist()
                lowest, highest = min(flat), max(flat)
            else:
                lowest, highest = actions.min(), actions.max()
            if lowest >= STOP and highest < N_ACTIONS:
                return actions, bool(lowest == STOP)
        a = validate_actions(actions, allow_stop=True)
        if a.shape != (self.n_envs, self.n_fish):
            raise ShoalError(f"actions must have shape {(self.n_envs, self.n_fish)}, got {a.shape}")
        return a, bool((a == STOP).any())

    def _noise_now(self) -> tuple[StepNoise, int]:
        """The step noise of the current step: (the draws holding it, its row), drawing the next steps if needed."""
        drawn_for = (self.seeds.tobytes(), self.episode.tobytes(), self.model)
        drawn = self._step_noise
        if drawn is not None and drawn.drawn_for[:2] == drawn_for[:2] and drawn.drawn_for[2] is self.model:
            row = drawn.rows.get(self.step_count.tobytes())
            if row is not None:
                return drawn, row
        self._step_noise = drawn = self._draw_step_noise(drawn_for)
        return drawn, 0

    def _draw_step_noise(self, drawn_for: tuple) -> StepNoise:
        """Draw the observation and motion noise of the next K steps of every environment.

        Each fish's draw on a channel: a magnitude N(mean, std) cm in a uniform direction (or
        forward or back along the course, for e_M 'along_heading'), and a standard normal for the heading.
        """
        m = self.model
        steps = self.step_count[None, :] + np.arange(self._noise_steps)[:, None]  # (K, B)
        keys = noise.step_keys(self.seeds, self.episode, steps)
        u = noise.uniforms(keys.reshape(-1), self._step_lanes).reshape(*steps.shape, self.n_fish, 3, 2)
        u = np.ascontiguousarray(np.moveaxis(u, (3, 4), (0, 1)))  # (3 channels, observation | motion, K, B, N)
        n_magnitude, n_heading = noise.box_muller(u[0], u[1])
        mean_cm = np.array([m.obs_noise_mean_cm, m.motion_noise_mean_cm])[:, None, None, None]
        std_cm = np.array([m.obs_noise_std_cm, m.motion_noise_std_cm])[:, None, None, None]
        magnitude = mean_cm + std_cm * n_magnitude
        along = m.motion_noise_direction == "along_heading"
        direction = TWO_PI * (u[2, :1] if along else u[2])  # e_M along the course has its own, made in step()
        swum = magnitude[: len(direction)]
        offsets = np.stack([swum * np.cos(direction), swum * np.sin(direction)], axis=2)  # (1 or 2, K, 2, B, N)
        obs_error = np.concatenate([offsets[0], m.obs_heading_noise_std_rad * n_heading[0][:, None]], axis=1)
        return StepNoise(
            rows={steps[r].tobytes(): r for r in range(len(steps))},
            drawn_for=drawn_for,
            obs_error=obs_error,
            motion_cm=None if along else offsets[1],
            motion_magnitude_cm=magnitude[1].copy() if along else None,
            motion_turn_rad=np.where(u[2, 1] < 0.5, 0.0, np.pi) if along else None,
            motion_heading_rad=m.motion_heading_noise_std_rad * n_heading[1],
        )

    def _apply_walls(self) -> None:
        if self.model.walls == "clamp":
            x, y = self.xy_cm[..., 0], self.xy_cm[..., 1]
            x.clip(0.0, self.model.pool_width_cm, out=x)
            y.clip(0.0, self.model.pool_height_cm, out=y)

    # --- observation -----------------------------------------------------------------------
    def _observe(self, poses: np.ndarray | None = None, noise_now: tuple[StepNoise, int] | None = None) -> np.ndarray:
        """Observe the current poses through this step's observation noise; returns the values as planes.

        `poses` are the current poses as planes (3, B, N) and `noise_now` what `_noise_now` returns, when the
        caller has them.
        """
        if poses is None:
            poses = self._pose_planes()
        drawn, row = noise_now or self._noise_now()
        seen = poses + drawn.obs_error[row]
        wrap_angle(seen[2], out=seen[2])
        self.observed_xy_cm, self.observed_heading_rad = seen[:2].transpose(1, 2, 0), seen[2]
        planes, pairs = self.observer.observe_planes(seen)
        self.obs, self.neighbours = planes.transpose(1, 2, 0).copy(), pairs.transpose(1, 2, 0).copy()
        return planes

    def _pose_planes(self) -> np.ndarray:
        """The true poses as planes (3, B, N): x cm, y cm, heading rad."""
        return np.concatenate([self.xy_cm.transpose(2, 0, 1), self.heading_rad[None]])

    def observe_poses(self, xy_cm: np.ndarray, heading_rad: np.ndarray) -> Observation:
        """The observation (values, neighbours) of the formation in force from given poses (B, N, 2), (B, N)."""
        return self.observer.observe(xy_cm, heading_rad)

    def true_observation(self) -> np.ndarray:
        """The observation the fish would have from their true poses, (B, N, 11)."""
        return self.observer.observe(self.xy_cm, self.heading_rad).values

    def errors(self) -> StepErrors:
        """Squared tracking and formation errors of the current true poses (metrics, not reward)."""
        o = self.observer
        return step_errors(self.xy_cm, o.centre_cm, o.radius_cm, o.expected_cm, o.ring)
