"""Every parameter of the fish model and of the formation task, with its reading of the paper.

Defaults are the paper's where it gives a value and this project's documented choice where
it does not (docs/model.md says why for each). Both dataclasses validate themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simhub.actions import STEP_HZ
from simhub.cpg import ZETA_R_PER_S, ZETA_X_PER_S
from simhub.dynamics import ReferenceRobot, parse_dynamics
from simhub.errors import ShoalError, require_choice, require_non_negative, require_positive

BODY_LENGTH_CM = 44.3
"""The robot's length nose to tail (docs/model.md): what the Foxglove scene and the plots draw."""
MOTION_NOISE_DIRECTIONS = ("uniform", "along_heading")
WALLS = ("clamp", "none")
NEIGHBOURS = ("nearest", "ring")
DIRECTIONS = ("ccw", "cw")
START_ORDERS = ("slot", "random")
SLOT_SAMPLING = ("fixed", "random_arcs")
REWARD_SOURCES = ("observed", "true")
REWARD_NEIGHBOURS = ("same", "nearest", "ring")


@dataclass(frozen=True)
class ModelConfig:
    """The simulated fish and pool: kinematics, CPG transients, noise, walls."""

    dynamics: str = "table"
    """'table': Table I at once; 'cpg': via first-order CPG transients; 'reference', 'reference-b': the two
    reference robots; 'learned:PATH': a fitted F_s (simhub.dynamics)."""
    step_hz: float = STEP_HZ
    """Control steps per second."""
    left_turn_negative: bool = True
    """Table I prints left turns with negative delta_alpha; True flips them to CCW-positive."""
    zeta_r_per_s: float = ZETA_R_PER_S
    """Rate at which amplitude, and with it speed, follows a new action ('cpg' dynamics)."""
    zeta_x_per_s: float = ZETA_X_PER_S
    """Rate at which offset, and with it turn rate, follows a new action ('cpg' dynamics)."""
    obs_noise_mean_cm: float = 4.0
    """e_O: mean magnitude of the position error of an observed pose, in a uniform direction."""
    obs_noise_std_cm: float = 0.5
    """e_O: standard deviation of that magnitude."""
    obs_heading_noise_std_rad: float = 0.0
    """Zero-mean Gaussian error on an observed heading (the paper names none)."""
    motion_noise_mean_cm: float = 0.5
    """e_M: mean magnitude of the per-step position disturbance, in a uniform direction."""
    motion_noise_std_cm: float = 0.1
    """e_M: standard deviation of that magnitude."""
    motion_noise_direction: str = "uniform"
    """e_M's direction: 'uniform' in the plane, or 'along_heading' (forward or back, a speed error)."""
    motion_heading_noise_std_rad: float = 0.005
    """e_M's heading part: zero-mean Gaussian per-step heading disturbance."""
    pool_width_cm: float = 300.0
    """Pool extent along x."""
    pool_height_cm: float = 200.0
    """Pool extent along y."""
    walls: str = "clamp"
    """'clamp': a fish's position is held inside the pool (it slides along a wall); 'none': open water."""
    reference: ReferenceRobot = field(default_factory=ReferenceRobot)
    """The reference robot's parameters ('reference' dynamics)."""

    def __post_init__(self) -> None:
        parse_dynamics(self.dynamics)
        require_choice("walls", self.walls, WALLS)
        require_choice("motion_noise_direction", self.motion_noise_direction, MOTION_NOISE_DIRECTIONS)
        for name in ("step_hz", "zeta_r_per_s", "zeta_x_per_s", "pool_width_cm", "pool_height_cm"):
            require_positive(name, getattr(self, name))
        for name in (
            "obs_noise_mean_cm",
            "obs_noise_std_cm",
            "obs_heading_noise_std_rad",
            "motion_noise_mean_cm",
            "motion_noise_std_cm",
            "motion_heading_noise_std_rad",
        ):
            require_non_negative(name, getattr(self, name))

    @property
    def dt_s(self) -> float:
        """Duration of one step in seconds."""
        return 1.0 / self.step_hz

    def noiseless(self) -> ModelConfig:
        """The same model with every noise term set to zero."""
        from dataclasses import replace

        return replace(
            self,
            obs_noise_mean_cm=0.0,
            obs_noise_std_cm=0.0,
            obs_heading_noise_std_rad=0.0,
            motion_noise_mean_cm=0.0,
            motion_noise_std_cm=0.0,
            motion_heading_noise_std_rad=0.0,
        )


@dataclass(frozen=True)
class TaskConfig:
    """The circle-formation task: observation, neighbours, reward, episode start, metrics."""

    perceptual_radius_cm: float = 40.0
    """R_E: radius of the perceptual circle on which the traction point q_i lies."""
    direction: str = "ccw"
    """Travel direction around the circle: 'ccw' or 'cw' in the pool frame."""
    neighbours: str = "nearest"
    """'nearest': the two closest fish, as in the paper; 'ring': the slot neighbours ahead and behind."""
    reward_from: str = "observed"
    """Reward computed from the observation ('observed', as the paper) or from true poses."""
    reward_neighbours: str = "same"
    """With reward_from 'true': whose gaps the reward counts, 'same' as the observation's neighbours (the paper),
    or 'nearest' or 'ring' (the slot neighbours: a swapped pair costs reward though the fish do not see it)."""
    tracking_weight: float = 1.0
    """w in r_i = -w |d_i| - sum_j |d_ij - d_hat_ij| (the paper: 1; simhub.observation.reward says why to raise it)."""
    proximity_weight: float = 0.0
    """c of the crowding term r_i -= c sum_j max(0, min(proximity_cm, d_hat_ij) - d_ij) (0: the paper's reward)."""
    proximity_cm: float = 14.0
    """Neighbours closer than this (and than their target distance d_hat_ij) cost the crowding term, cm."""
    gap_huber_cm: float = 0.0
    """delta of a Huber gap term (0: the paper's |d_ij - d_hat_ij|): a gap error g costs g^2 / (2 delta) within delta
    and |g| - delta / 2 beyond, so an error inside the noise costs next to nothing and the reward stops paying to
    chase it, while a large one costs what it always did (err_f, the metric, is a squared error)."""
    gap_dead_band_cm: float = 0.0
    """b of a dead band in the gap term (0: none): a gap error g costs max(0, |g| - b), applied before the
    Huber term, so an error no larger than the band pays nothing to chase, as the classical controller's dead band
    lets it be; with an effort term the middle speed is then the only best action inside the band."""
    effort_weight: float = 0.0
    """k of the effort term r_i -= k |speed level - middle| per step, cm (0: the paper's reward): the low and the
    high speed cost k each, so the middle speed is kept unless leaving it buys more than k of the other terms."""
    episode_steps: int = 300
    """Steps per training episode."""
    radius_range_cm: tuple[float, float] = (60.0, 90.0)
    """R_C ~ U(low, high) at episode start when no radius is fixed."""
    start_offset_range_cm: tuple[float, float] = (-20.0, 20.0)
    """d_i ~ U(low, high) at episode start."""
    start_heading_range_rad: tuple[float, float] = (-0.2 * np.pi, 0.2 * np.pi)
    """alpha_i ~ U(low, high) at episode start, relative to the tangent in the travel direction."""
    start_order: str = "slot"
    """'slot': random angular positions placed around the circle in slot order; 'random': any order."""
    body_width_cm: float = 10.0
    """Two fish whose centres are closer than this count as a near-collision."""
    slot_sampling: str = "fixed"
    """'fixed': the pool's slots every episode; 'random_arcs': each episode draws random arcs between slots."""
    min_arc_rad: float = np.pi / 6
    """Smallest arc between neighbouring slots under 'random_arcs' (30 deg: a decagon's 36 deg is inside)."""
    pair_arcs_fraction: float = 0.0
    """Under 'random_arcs': the fraction of episodes whose arcs are N - 1 equal arcs a ~ U(pair_arc_range_rad)
    and one closing arc (a fish with two close neighbours, as in a crowded ring)."""
    pair_arc_range_rad: tuple[float, float] = (np.pi / 18, np.pi / 3)
    """Range of a in those episodes (10..60 deg: 30 fish on R_C = 90 are 12 deg apart, 10 fish 36 deg)."""
    wide_start_fraction: float = 0.0
    """Fraction of fish (per fish and episode) that start far off the circle with any heading:
    d_i ~ U(wide_offset_range_cm), alpha_i ~ U(-pi, pi), so that training sees fish out of reach and at the walls."""
    wide_offset_range_cm: tuple[float, float] = (-60.0, 60.0)
    """d_i ~ U(low, high) for a fish with a wide start."""
    bunched_start_fraction: float = 0.0
    """Fraction of episodes whose fish all start inside one sector of width ~ U(bunched_arc_range_rad)."""
    bunched_arc_range_rad: tuple[float, float] = (np.pi / 36, np.pi / 3)
    """Width of that sector (5..60 deg)."""
    unordered_start_fraction: float = 0.0
    """Under start_order 'slot': the fraction of episodes whose fish start in any cyclic order instead, so that
    training sees fish that must pass a neighbour to reach their slots."""

    def __post_init__(self) -> None:
        require_positive("perceptual_radius_cm", self.perceptual_radius_cm)
        require_positive("body_width_cm", self.body_width_cm)
        require_choice("direction", self.direction, DIRECTIONS)
        require_choice("neighbours", self.neighbours, NEIGHBOURS)
        require_choice("reward_from", self.reward_from, REWARD_SOURCES)
        require_choice("reward_neighbours", self.reward_neighbours, REWARD_NEIGHBOURS)
        if self.reward_neighbours not in ("same", self.neighbours) and self.reward_from != "true":
            raise ShoalError(
                f"reward_neighbours {self.reward_neighbours!r} needs reward_from 'true' (an observation names only "
                f"its own neighbours), got reward_from {self.reward_from!r}"
            )
        require_choice("start_order", self.start_order, START_ORDERS)
        require_choice("slot_sampling", self.slot_sampling, SLOT_SAMPLING)
        require_positive("min_arc_rad", self.min_arc_rad)
        require_positive("tracking_weight", self.tracking_weight)
        require_non_negative("proximity_weight", self.proximity_weight)
        require_positive("proximity_cm", self.proximity_cm)
        require_non_negative("effort_weight", self.effort_weight)
        require_non_negative("gap_huber_cm", self.gap_huber_cm)
        require_non_negative("gap_dead_band_cm", self.gap_dead_band_cm)
        for name in ("pair_arcs_fraction", "wide_start_fraction", "bunched_start_fraction", "unordered_start_fraction"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ShoalError(f"{name} must be a fraction in [0, 1], got {value!r}")
        if int(self.episode_steps) != self.episode_steps or self.episode_steps < 1:
            raise ShoalError(f"episode_steps must be an integer >= 1, got {self.episode_steps!r}")
        ranges = ("start_offset_range_cm", "start_heading_range_rad", "wide_offset_range_cm", "bunched_arc_range_rad")
        for name in ("radius_range_cm", "pair_arc_range_rad", *ranges):
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high) and low <= high):
                raise ShoalError(f"{name} must be (low, high) with low <= high, got {(low, high)!r}")
        for name in ("radius_range_cm", "pair_arc_range_rad"):
            if getattr(self, name)[0] <= 0:
                raise ShoalError(f"{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def direction_sign(self) -> int:
        """+1 for counter-clockwise travel, -1 for clockwise."""
        return 1 if self.direction == "ccw" else -1
