"""The fish's motion of one step from its action: Table I, CPG transients, the reference robot, or a fitted F_s.

Every mode returns the commanded motion (delta_p cm along the course, dpsi rad CCW) of one
step for a (B, N) array of action indices; `simhub.core.Pool` turns it into poses with its one
kinematic update, its noise and its walls. So a fitted F_s (Eq. (2) of the paper) plugs into
the same batched core as Table I: there is no second physics.

    table        Table I's motion applies at once (the paper's simulator).
    cpg          speed and turn rate follow Table I through first-order CPG lags (zeta_r, zeta_x).
    reference    a stand-in for a real robot the simulator does not know (`ReferenceRobot`): weak left turns.
    reference-b  a second one, as far from Table I, whose strong side is the left: it swims every circle of the task.
    learned:PATH F_s fitted from recordings (`shoal dynamics fit`), run with numpy alone.

Each mode keeps a per-fish state (B, N, S) in `Pool.motion_state`; S is `state_size`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from simhub.actions import (
    CPG_AMPLITUDE_RAD,
    CPG_FREQUENCY_HZ,
    CPG_OFFSET_RAD,
    DELTA_ALPHA_TABLE_RAD,
    DELTA_P_CM,
    N_ACTIONS,
    SPEED_LEVELS,
    STOP,
    TURNS,
    heading_change_rad,
)
from simhub.cpg import ZETA_R_PER_S, ZETA_X_PER_S
from simhub.errors import ShoalError, require_positive

DYNAMICS_KINDS = ("table", "cpg", "reference", "reference-b", "learned")
DYNAMICS_HELP = "table, cpg, reference, reference-b or learned:MODEL"
LEARNED_PREFIX = "learned:"
FS_FORMAT = "shoal-fs"
FS_FORMAT_VERSION = 1
FS_INPUTS = ("cpg-state", "command")
"""F_s's input: the CPG's amplitudes and offsets reached in the step (Eq. (1)'s lags), or the commanded ones."""
CPG_INPUT_NAMES = ("R_1", "R_2", "R_3", "X_1", "X_2", "X_3", "f")


def parse_dynamics(value: str) -> tuple[str, Path | None]:
    """(kind, None) or ('learned', model path) from a --dynamics value."""
    if not isinstance(value, str):
        raise ShoalError(f"dynamics must be {DYNAMICS_HELP}, got {value!r}")
    if value.startswith(LEARNED_PREFIX):
        path = Path(value[len(LEARNED_PREFIX) :])
        if not path.is_file():
            raise ShoalError(
                f"dynamics {value!r}: no F_s model file at {str(path)!r} (make one with `shoal dynamics fit`)"
            )
        return "learned", path
    if value not in DYNAMICS_KINDS[:-1]:
        raise ShoalError(f"dynamics must be {DYNAMICS_HELP}, got {value!r}")
    return value, None


def cpg_command(actions: np.ndarray, cpg_table: np.ndarray) -> np.ndarray:
    """The commanded CPG parameters [R_1..3, X_1..3, f] (..., 7) of action indices (STOP: all zeros)."""
    a = np.asarray(actions)
    out = cpg_table[np.where(a == STOP, 0, a)]
    return np.where((a == STOP)[..., None], 0.0, out)


def action_cpg_table() -> np.ndarray:
    """(15, 7): each action's CPG parameters [R_1..3, X_1..3, f] as sent to the firmware."""
    return np.concatenate([CPG_AMPLITUDE_RAD, CPG_OFFSET_RAD, CPG_FREQUENCY_HZ[:, None]], axis=1)


def lag_weights(rates_per_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order lag over one step: (decay to the end of the step, weight of the old value in the step's mean)."""
    rates = np.asarray(rates_per_s, dtype=float)
    decay = np.exp(-rates * dt_s)
    return decay, (1.0 - decay) / (rates * dt_s)


@dataclass(frozen=True)
class ReferenceRobot:
    """A robot the simulator does not know: other speeds, lopsided turns and a drift, behind its CPG's transients.

    Its CPG follows each command through Eq. (1)'s first-order lags (rates zeta_r, zeta_x), and
    its motion in a step is a function of the CPG state reached (the means over the step of
    R_3, the tail's amplitude, and X_1, the head's offset): the speed level and the turn are
    read off where R_3 and X_1 lie between the actions' values, and the motion is the bilinear
    interpolation of its steady table there (scaled down to zero below the low speed's
    amplitude). The steady table for action a at speed level s:
        delta_p = speed_gain[s] * Table-I delta_p(a)
        dpsi    = turn_gain(left/right) * Table-I dpsi(a) + drift_rad_per_cm * delta_p
    """

    speed_gain: tuple[float, float, float] = (1.3, 1.0, 0.75)
    """Multiplies Table I's delta_p at the low, middle and high speed level."""
    left_turn_gain: float = 0.6
    """Multiplies Table I's heading change of left (CCW) turns."""
    right_turn_gain: float = 1.4
    """Multiplies Table I's heading change of right (CW) turns."""
    drift_rad_per_cm: float = -0.008
    """Heading change per cm swum, on every action: a bent fin curves a 'straight' fish (negative = clockwise)."""
    zeta_r_per_s: float = ZETA_R_PER_S
    """Rate at which the robot's CPG amplitudes follow a command (the paper's zeta_r: its firmware)."""
    zeta_x_per_s: float = ZETA_X_PER_S
    """Rate at which the robot's CPG offsets follow a command."""

    def __post_init__(self) -> None:
        if len(self.speed_gain) != 3:
            raise ShoalError(f"speed_gain must be three numbers (low, middle, high), got {self.speed_gain!r}")
        for i, g in enumerate(self.speed_gain):
            require_positive(f"speed_gain[{i}]", g)
        for name in ("left_turn_gain", "right_turn_gain", "zeta_r_per_s", "zeta_x_per_s"):
            require_positive(name, getattr(self, name))
        if not np.isfinite(self.drift_rad_per_cm) or abs(self.drift_rad_per_cm) > 0.1:
            raise ShoalError(f"drift_rad_per_cm must be finite and within +-0.1, got {self.drift_rad_per_cm!r}")

    @classmethod
    def b(cls) -> ReferenceRobot:
        """The second reference robot: the same speed gains and drift, the turn gains mirrored (strong left)."""
        return cls(left_turn_gain=1.4, right_turn_gain=0.6)

    def tightest_circles_cm(self, left_turn_negative: bool = True) -> dict[str, list[float]]:
        """Radius of the tightest steady circle at each speed level (low, middle, high), counter-clockwise and
        clockwise: delta_p / |dpsi| of its sharpest turn that way (inf where no action turns that way)."""
        delta_p, dpsi = self.steady_motion(left_turn_negative)
        out: dict[str, list[float]] = {"ccw": [], "cw": []}
        for s in range(len(SPEED_LEVELS)):
            level = slice(s * len(TURNS), (s + 1) * len(TURNS))
            for way, sign in (("ccw", 1.0), ("cw", -1.0)):
                turning = sign * dpsi[level] > 0
                radii = delta_p[level][turning] / (sign * dpsi[level][turning])
                out[way].append(float(radii.min()) if len(radii) else float("inf"))
        return out

    def steady_motion(self, left_turn_negative: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(delta_p cm, dpsi rad CCW) of each of the 15 actions once its transient has died out."""
        level = np.arange(N_ACTIONS) // len(TURNS)
        delta_p = np.asarray(self.speed_gain)[level] * DELTA_P_CM
        turn = heading_change_rad(DELTA_ALPHA_TABLE_RAD, left_turn_negative)
        turn = turn * np.where(turn > 0, self.left_turn_gain, self.right_turn_gain)
        return delta_p, turn + self.drift_rad_per_cm * delta_p


class Dynamics:
    """One step's commanded motion for (B, N) actions; subclasses keep their state in `Pool.motion_state`."""

    state_size = 2

    def initial_state(self, shape: tuple[int, int]) -> np.ndarray:
        """The state of a fish at rest, (B, N, S)."""
        return np.zeros((*shape, self.state_size))

    def motion(self, actions: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(delta_p cm, dpsi rad, next state) for action indices (B, N) (STOP allowed)."""
        raise NotImplementedError


def motion_table(delta_p: np.ndarray, dpsi: np.ndarray) -> np.ndarray:
    """(2, 16): each action's delta_p cm (row 0) and dpsi rad (row 1), then a column of zeros, which STOP (-1) indexes.

    Rows, not columns: one lookup `table.take(actions, axis=1)` gives two contiguous (B, N) planes.
    """
    table = np.zeros((2, N_ACTIONS + 1))
    table[0, :N_ACTIONS], table[1, :N_ACTIONS] = delta_p, dpsi
    table.setflags(write=False)
    return table


class TableDynamics(Dynamics):
    """Table I's motion at once."""

    def __init__(self, left_turn_negative: bool = True) -> None:
        self.delta_p = DELTA_P_CM
        self.dpsi = heading_change_rad(DELTA_ALPHA_TABLE_RAD, left_turn_negative)
        self.table = motion_table(self.delta_p, self.dpsi)

    def motion(self, actions, state):
        move = self.table.take(actions, axis=1)  # one lookup for both; STOP reads the zeros
        return move[0], move[1], state


class LagDynamics(Dynamics):
    """Speed and turn part follow per-action targets through first-order lags; state = (speed, turn) reached."""

    def __init__(self, delta_p, turn, speed_rate_per_s, turn_rate_per_s, dt_s) -> None:
        self.delta_p, self.turn = np.asarray(delta_p), np.asarray(turn)
        self.table = motion_table(self.delta_p, self.turn)
        self.decay, self.mean_weight = lag_weights(np.array([speed_rate_per_s, turn_rate_per_s]), dt_s)
        self._decay, self._mean_weight = self.decay[:, None, None], self.mean_weight[:, None, None]

    def motion(self, actions, state):
        # As planes (2, B, N), speed then turn; the state stays (B, N, 2), a view of the end planes.
        target = self.table.take(actions, axis=1)
        gap = state.transpose(2, 0, 1) - target
        mean = target + gap * self._mean_weight
        return mean[0], mean[1], (target + gap * self._decay).transpose(1, 2, 0)


class ReferenceDynamics(Dynamics):
    """The reference robot (`ReferenceRobot`); its state is its CPG's R_1..3, X_1..3 at the end of the step."""

    state_size = 6

    def __init__(self, robot: ReferenceRobot, left_turn_negative: bool, dt_s: float) -> None:
        delta_p, dpsi = robot.steady_motion(left_turn_negative)
        self.drift_rad_per_cm = robot.drift_rad_per_cm
        self.speed_grid = delta_p.reshape(len(SPEED_LEVELS), len(TURNS))
        self.turn_grid = (dpsi - robot.drift_rad_per_cm * delta_p).reshape(len(SPEED_LEVELS), len(TURNS))
        self.lag = CPGLag((robot.zeta_r_per_s, robot.zeta_x_per_s), dt_s)
        self.cpg_table = action_cpg_table()
        self.level_amplitude = CPG_AMPLITUDE_RAD[:: len(TURNS), 2]
        """R_3 of the low, middle and high speed level (increasing)."""
        self.turn_offset = -CPG_OFFSET_RAD[: len(TURNS), 0]
        """-X_1 of the five turns, sharp left to sharp right (increasing)."""

    def motion(self, actions, state):
        x, end = self.lag.step(cpg_command(actions, self.cpg_table), state)
        amplitude, offset = x[..., 2], x[..., 3]
        level = np.interp(amplitude, self.level_amplitude, np.arange(len(self.level_amplitude), dtype=float))
        turn = np.interp(-offset, self.turn_offset, np.arange(len(self.turn_offset), dtype=float))
        scale = np.clip(amplitude / self.level_amplitude[0], 0.0, 1.0)  # below the low speed's amplitude: slower
        delta_p = scale * _bilinear(self.speed_grid, level, turn)
        dpsi = scale * _bilinear(self.turn_grid, level, turn) + self.drift_rad_per_cm * delta_p
        return delta_p, dpsi, end


def _bilinear(grid: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """grid (I, J) interpolated at fractional indices i, j (clamped to the grid)."""
    i0 = np.clip(np.floor(i), 0, grid.shape[0] - 2).astype(np.int64)
    j0 = np.clip(np.floor(j), 0, grid.shape[1] - 2).astype(np.int64)
    fi, fj = np.clip(i - i0, 0.0, 1.0), np.clip(j - j0, 0.0, 1.0)
    return (
        (1 - fi) * (1 - fj) * grid[i0, j0]
        + fi * (1 - fj) * grid[i0 + 1, j0]
        + (1 - fi) * fj * grid[i0, j0 + 1]
        + fi * fj * grid[i0 + 1, j0 + 1]
    )


# --- F_s: the fitted model ------------------------------------------------------------------
@dataclass
class FsModel:
    """F_s of Eq. (2): a dense 7-128-128-2 tanh network from CPG parameters to [delta_p cm, dpsi rad].

    Inputs are normalised by (x - input_mean) / input_scale and clipped to the range seen in
    fitting (F_s never extrapolates); outputs are y * output_scale + output_mean.
    """

    weights: list[tuple[np.ndarray, np.ndarray]]
    input_mean: np.ndarray
    input_scale: np.ndarray
    input_low: np.ndarray
    input_high: np.ndarray
    output_mean: np.ndarray
    output_scale: np.ndarray
    action_cpg: np.ndarray
    """(15, 7): the CPG parameters each action index sends, as seen in the recordings."""
    meta: dict

    @property
    def inputs(self) -> str:
        """'cpg-state' or 'command' (FS_INPUTS)."""
        return self.meta["inputs"]

    @property
    def zeta_per_s(self) -> tuple[float, float]:
        """(zeta_r, zeta_x) of the CPG lags that turn commands into F_s's 'cpg-state' inputs."""
        return tuple(self.meta["zeta_per_s"])

    def predict(self, cpg: np.ndarray) -> np.ndarray:
        """[delta_p cm, dpsi rad] (..., 2) for CPG parameters (..., 7)."""
        x = np.clip(np.asarray(cpg, dtype=float), self.input_low, self.input_high)
        x = (x - self.input_mean) / self.input_scale
        for k, (w, b) in enumerate(self.weights):
            x = x @ w + b
            if k < len(self.weights) - 1:
                x = np.tanh(x)
        return x * self.output_scale + self.output_mean

    def save(self, path: str | Path) -> Path:
        """Write the model as a .npz of plain arrays plus JSON metadata (numpy reads it, no pickle)."""
        path = Path(path)
        arrays = {f"w{k}": w for k, (w, _) in enumerate(self.weights)}
        arrays.update({f"b{k}": b for k, (_, b) in enumerate(self.weights)})
        for name in ("input_mean", "input_scale", "input_low", "input_high", "output_mean", "output_scale",
                     "action_cpg"):  # fmt: skip
            arrays[name] = getattr(self, name)
        meta = {"format": FS_FORMAT, "format_version": FS_FORMAT_VERSION, "layers": len(self.weights), **self.meta}
        with open(path, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        return path


def load_fs_model(path: str | Path) -> FsModel:
    """Read an F_s model file; ShoalError if it is not one this shoal can run."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FS_FORMAT:
                raise ShoalError(
                    f"{path} is not an F_s model file (format {meta.get('format')!r}, expected {FS_FORMAT!r})"
                )
            if meta.get("format_version") != FS_FORMAT_VERSION:
                raise ShoalError(
                    f"{path} has F_s format version {meta.get('format_version')!r}, "
                    f"this shoal reads {FS_FORMAT_VERSION}"
                )
            weights = [(z[f"w{k}"], z[f"b{k}"]) for k in range(int(meta["layers"]))]
            arrays = {n: z[n] for n in ("input_mean", "input_scale", "input_low", "input_high", "output_mean",
                                        "output_scale", "action_cpg")}  # fmt: skip
    except (OSError, ValueError, KeyError) as e:
        if isinstance(e, ShoalError):
            raise
        raise ShoalError(f"{path} is not a readable F_s model file ({type(e).__name__}: {str(e)[:80]})") from None
    if meta.get("inputs") not in FS_INPUTS:
        raise ShoalError(f"{path}: F_s inputs must be one of {', '.join(FS_INPUTS)}, got {meta.get('inputs')!r}")
    if arrays["action_cpg"].shape != (N_ACTIONS, len(CPG_INPUT_NAMES)):
        raise ShoalError(f"{path}: action_cpg must be ({N_ACTIONS}, 7), got {arrays['action_cpg'].shape}")
    return FsModel(weights=weights, meta=meta, **arrays)


@lru_cache(maxsize=8)
def _cached_model(path: str, mtime_ns: int) -> FsModel:
    return load_fs_model(path)


def fs_model(path: str | Path) -> FsModel:
    """The F_s model at `path`, read once per file version."""
    p = Path(path).resolve()
    return _cached_model(str(p), p.stat().st_mtime_ns)


class CPGLag:
    """Eq. (1)'s first-order lags of R_1..3 and X_1..3 over one step, at rates (zeta_r, zeta_x)."""

    def __init__(self, zeta_per_s, dt_s: float) -> None:
        self.decay, self.mean_weight = lag_weights(np.repeat(np.asarray(zeta_per_s, dtype=float), 3), dt_s)

    def step(self, commands: np.ndarray, state: np.ndarray, inputs: str = "cpg-state"):
        """F_s's inputs (..., 7) for commanded CPG parameters (..., 7), and the CPG state (R, X) at the step's end.

        'cpg-state': the amplitudes and offsets are the exact means over the step of the lags
        from `state` (..., 6) towards the command; f is the commanded frequency.
        'command': the commanded parameters themselves (the state still follows the lags).
        """
        target = commands[..., :6]
        end = target + (state - target) * self.decay
        if inputs == "command":
            return commands, end
        mean = target + (state - target) * self.mean_weight
        return np.concatenate([mean, commands[..., 6:]], axis=-1), end


class LearnedDynamics(Dynamics):
    """F_s as the simulator: the CPG state (R_1..3, X_1..3) reached per fish is its state."""

    state_size = 6

    def __init__(self, model: FsModel, dt_s: float) -> None:
        self.model = model
        self.lag = CPGLag(model.zeta_per_s, dt_s)

    def motion(self, actions, state):
        commands = cpg_command(actions, self.model.action_cpg)
        x, end = self.lag.step(commands, state, self.model.inputs)
        y = self.model.predict(x)
        stopped = actions == STOP
        # A stopped fish does not swim (as in every mode); its CPG state still winds down.
        return np.where(stopped, 0.0, y[..., 0]), np.where(stopped, 0.0, y[..., 1]), end


def make_dynamics(model_config) -> Dynamics:
    """The dynamics a simhub.ModelConfig names."""
    kind, path = parse_dynamics(model_config.dynamics)
    m = model_config
    if kind == "table":
        return TableDynamics(m.left_turn_negative)
    if kind == "cpg":
        table = heading_change_rad(DELTA_ALPHA_TABLE_RAD, m.left_turn_negative)
        return LagDynamics(DELTA_P_CM, table, m.zeta_r_per_s, m.zeta_x_per_s, m.dt_s)
    if kind == "reference":
        return ReferenceDynamics(m.reference, m.left_turn_negative, m.dt_s)
    if kind == "reference-b":
        return ReferenceDynamics(ReferenceRobot.b(), m.left_turn_negative, m.dt_s)
    return LearnedDynamics(fs_model(path), m.dt_s)
