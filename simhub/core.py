"""The simulated pool: B environments x N fish stepped together, with no Python loop over either.

Training uses large B; the hub uses B = 1. Both run this one copy of the physics:

    heading(k+1) = heading(k) + dpsi(a) + e_M,heading
    p(k+1)       = p(k) + delta_p(a) [cos, sin](heading(k) + dpsi(a) / 2) + e_M,position

with delta_p(a), dpsi(a) from `simhub.dynamics` (Table I, CPG lags, the reference robot or a
fitted F_s), then walls. Observations come from observed poses p~ = p + e_O through `simhub.observation`.
All noise is drawn from `simhub.noise`, keyed by (seed, episode, step, fish id, channel).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from simhub import noise
from simhub.actions import STOP, validate_actions
from simhub.config import ModelConfig, TaskConfig
from simhub.dynamics import make_dynamics
from simhub.errors import ShoalError, require_finite
from simhub.formation import POOL_CENTRE_CM, Formation, preset_slots, validate_n_fish
from simhub.geometry import TWO_PI, wrap_angle
from simhub.metrics import StepErrors, step_errors
from simhub.observation import OBS_SIZE, FormationObserver, Observation, reward

# Noise channels of a step key: observation error at step k, motion error of step k -> k+1.
_OBS_CHANNELS = (0, 1, 2)
_MOTION_CHANNELS = (3, 4, 5)
_RESET_CHANNELS = (6, 7, 8, 9)
"""Start of an episode: angular position, offset d_i, heading alpha_i, slot arc."""
_WIDE_CHANNELS = (10, 11, 12)
"""A wide start (training): whether, d_i, alpha_i; per fish."""
_ARC_CHANNELS = (13, 14, 15)
"""Equal arcs (training): whether, the arc a, which fish closes; on the first fish's lane, per environment."""
_BUNCH_CHANNELS = (16, 17, 18)
"""A bunched start (training): whether, the sector's width, where it starts; first fish's lane, per environment."""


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
        self._obs_lanes = noise.lane_keys(self.fish_ids, _OBS_CHANNELS)
        self._motion_lanes = noise.lane_keys(self.fish_ids, _MOTION_CHANNELS)
        self._reset_lanes = noise.lane_keys(self.fish_ids, _RESET_CHANNELS)
        self._wide_lanes = noise.lane_keys(self.fish_ids, _WIDE_CHANNELS)
        self._arc_lanes = noise.lane_keys(self.fish_ids[:1], _ARC_CHANNELS)
        self._bunch_lanes = noise.lane_keys(self.fish_ids[:1], _BUNCH_CHANNELS)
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
        """The formation in force in environment `env`."""
        return Formation(
            float(self.radius_cm[env]),
            tuple(self.slot_angles_rad[env]),
            tuple(self.centre_cm[env]),
            self._fixed_formation.name if self._fixed_formation else "custom",
        )

    def _refresh_formation(self) -> None:
        self.observer = FormationObserver.of(self.centre_cm, self.radius_cm, self.slot_angles_rad, self.task)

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
        a = validate_actions(actions, allow_stop=True)
        if a.shape != (self.n_envs, self.n_fish):
            raise ShoalError(f"actions must have shape {(self.n_envs, self.n_fish)}, got {a.shape}")
        stopped = a == STOP
        delta_p, dpsi, self.motion_state = self.dynamics.motion(a, self.motion_state)
        m = self.model
        course = self.heading_rad + 0.5 * dpsi
        along = course if m.motion_noise_direction == "along_heading" else None
        disturbance_cm, n_heading = self._noise(
            self._motion_lanes, m.motion_noise_mean_cm, m.motion_noise_std_cm, along
        )
        self.xy_cm = self.xy_cm + delta_p[..., None] * np.stack([np.cos(course), np.sin(course)], axis=-1)
        if stopped.any():
            disturbance_cm[stopped] = 0.0
            n_heading[stopped] = 0.0
        self.xy_cm += disturbance_cm
        self.heading_rad = wrap_angle(self.heading_rad + dpsi + m.motion_heading_noise_std_rad * n_heading)
        self._apply_walls()
        self.step_count += 1
        self._observe()
        seen = self.obs if self.task.reward_from == "observed" else self.true_observation()
        r = reward(seen, self.task.tracking_weight)
        return StepResult(self.obs, r, self.step_count >= self.task.episode_steps)

    def _noise(
        self, lanes: np.ndarray, mean_cm: float, std_cm: float, along_rad: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """This step's draw on `lanes`: a (B, N, 2) offset of magnitude N(mean, std) cm in a uniform
        direction (or forward or back along `along_rad`), and a (B, N) standard normal for the heading."""
        u = noise.uniforms(noise.step_keys(self.seeds, self.episode, self.step_count), lanes)
        n_magnitude, n_heading = noise.box_muller(u[..., 0], u[..., 1])
        magnitude = mean_cm + std_cm * n_magnitude
        if along_rad is None:
            direction = TWO_PI * u[..., 2]
        else:
            direction = along_rad + np.where(u[..., 2] < 0.5, 0.0, np.pi)
        return np.stack([magnitude * np.cos(direction), magnitude * np.sin(direction)], axis=-1), n_heading

    def _apply_walls(self) -> None:
        if self.model.walls == "clamp":
            np.clip(self.xy_cm[..., 0], 0.0, self.model.pool_width_cm, out=self.xy_cm[..., 0])
            np.clip(self.xy_cm[..., 1], 0.0, self.model.pool_height_cm, out=self.xy_cm[..., 1])

    # --- observation -----------------------------------------------------------------------
    def _observe(self) -> None:
        m = self.model
        error_cm, n_heading = self._noise(self._obs_lanes, m.obs_noise_mean_cm, m.obs_noise_std_cm)
        self.observed_xy_cm = self.xy_cm + error_cm
        self.observed_heading_rad = wrap_angle(self.heading_rad + m.obs_heading_noise_std_rad * n_heading)
        self.obs, self.neighbours = self.observer.observe(self.observed_xy_cm, self.observed_heading_rad)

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
