"""The fish's motion of one step from its action: Table I, CPG transients, the reference robot, or a fitted F_s.

Every mode returns the commanded motion (delta_p cm along the course, dpsi rad CCW) of one
step for a (B, N) array of action indices; `simhub.core.Pool` turns it into poses with its one
kinematic update, its noise and its walls. So a fitted F_s (Eq. (2) of the paper) plugs into
the same batched core as Table I: there is no second physics.

    table        Table I's motion applies at once (the paper's simulator).
    cpg          speed and turn rate follow Table I through first-order CPG lags (zeta_r, zeta_x).
    reference    a stand-in for a real robot the simulator does not know (`ReferenceRobot`).
    learned:PATH F_s fitted from recordings (`shoal dynamics fit`), run with numpy alone.

Each mode keeps a per-fish state (B, N, S) in `Pool.motion_state`; S is `state_size`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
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
    STOP,
    TURNS,
    heading_change_rad,
)
from simhub.cpg import ZETA_R_PER_S, ZETA_X_PER_S
from simhub.errors import ShoalError, require_positive

DYNAMICS_KINDS = ("table", "cpg", "reference", "learned")
LEARNED_PREFIX = "learned:"
FS_FORMAT = "shoal-fs"
FS_FORMAT_VERSION = 1
FS_INPUTS = ("cpg-state", "command")
"""F_s's input: the CPG's amplitudes and offsets reached in the step (Eq. (1)'s lags), or the commanded ones."""
CPG_INPUT_NAMES = ("R_1", "R_2", "R_3", "X_1", "X_2", "X_3", "f")


def parse_dynamics(value: str) -> tuple[str, Path | None]:
    """('table'|'cpg'|'reference', None) or ('learned', model path) from a --dynamics value."""
    if not isinstance(value, str):
        raise ShoalError(f"dynamics must be table, cpg, reference or learned:MODEL, got {value!r}")
    if value.startswith(LEARNED_PREFIX):
        path = Path(value[len(LEARNED_PREFIX) :])
        if not path.is_file():
            raise ShoalError(
                f"dynamics {value!r}: no F_s model file at {str(path)!r} (make one with `shoal dynamics fit`)"
            )
        return "learned", path
    if value not in DYNAMICS_KINDS[:3]:
        raise ShoalError(f"dynamics must be table, cpg, reference or learned:MODEL, got {value!r}")
    return value, None


def cpg_command(actions: np.ndarray, cpg_table: np.ndarray | None = None) -> np.ndarray:
    """The commanded CPG parameters [R_1..3, X_1..3, f] (..., 7) of action indices; STOP is all zeros."""
    table = action_cpg_table() if cpg_table is None else cpg_table
    a = np.asarray(actions)
    out = table[np.where(a == STOP, 0, a)]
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
    """A robot the simulator does not know: other speeds, lopsided turns, drift, slower transients.

    Its steady motion for action a at speed level s is
        delta_p = speed_gain[s] * Table-I delta_p(a)
        dpsi    = turn_gain(left/right) * Table-I dpsi(a) + drift_rad_per_cm * delta_p
    and the speed and the turn part follow a new action through first-order lags (rates below),
    the drift acting on the speed reached: a fish that is still accelerating drifts less.
    """

    speed_gain: tuple[float, float, float] = (1.15, 1.0, 0.8)
    """Multiplies Table I's delta_p at the low, middle and high speed level."""
    left_turn_gain: float = 0.7
    """Multiplies Table I's heading change of left (CCW) turns."""
    right_turn_gain: float = 1.3
    """Multiplies Table I's heading change of right (CW) turns."""
    drift_rad_per_cm: float = -0.004
    """Heading change per cm swum, on every action: a bent fin curves a 'straight' fish (negative = clockwise)."""
    speed_rate_per_s: float = 5.0
    """Rate at which speed follows a new action (the body's inertia on top of the CPG's zeta_r)."""
    turn_rate_per_s: float = 8.0
    """Rate at which the turn part follows a new action."""

    def __post_init__(self) -> None:
        if len(self.speed_gain) != 3:
            raise ShoalError(f"speed_gain must be three numbers (low, middle, high), got {self.speed_gain!r}")
        for i, g in enumerate(self.speed_gain):
            require_positive(f"speed_gain[{i}]", g)
        for name in ("left_turn_gain", "right_turn_gain", "speed_rate_per_s", "turn_rate_per_s"):
            require_positive(name, getattr(self, name))
        if not np.isfinite(self.drift_rad_per_cm) or abs(self.drift_rad_per_cm) > 0.1:
            raise ShoalError(f"drift_rad_per_cm must be finite and within +-0.1, got {self.drift_rad_per_cm!r}")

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


class TableDynamics(Dynamics):
    """Table I's motion at once."""

    def __init__(self, left_turn_negative: bool = True) -> None:
        self.delta_p = DELTA_P_CM
        self.dpsi = heading_change_rad(DELTA_ALPHA_TABLE_RAD, left_turn_negative)

    def motion(self, actions, state):
        stopped = actions == STOP
        return (np.where(stopped, 0.0, self.delta_p[actions]), np.where(stopped, 0.0, self.dpsi[actions]), state)


class LagDynamics(Dynamics):
    """Speed and turn part follow per-action targets through first-order lags; state = (speed, turn) reached."""

    def __init__(self, delta_p, turn, speed_rate_per_s, turn_rate_per_s, dt_s, drift_rad_per_cm=0.0) -> None:
        self.delta_p, self.turn = np.asarray(delta_p), np.asarray(turn)
        self.decay, self.mean_weight = lag_weights(np.array([speed_rate_per_s, turn_rate_per_s]), dt_s)
        self.drift_rad_per_cm = drift_rad_per_cm

    def motion(self, actions, state):
        stopped = actions == STOP
        target = np.stack(
            [np.where(stopped, 0.0, self.delta_p[actions]), np.where(stopped, 0.0, self.turn[actions])], axis=-1
        )
        mean = target + (state - target) * self.mean_weight
        delta_p = mean[..., 0]
        return delta_p, mean[..., 1] + self.drift_rad_per_cm * delta_p, target + (state - target) * self.decay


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


def fs_inputs(commands: np.ndarray, state: np.ndarray, inputs: str, zeta_per_s, dt_s: float):
    """F_s's inputs (..., 7) for commanded CPG parameters (..., 7), and the CPG state (R, X) at the step's end.

    'cpg-state': the amplitudes and offsets are the exact means over the step of Eq. (1)'s
    first-order lags from `state` (..., 6) towards the command; f is the commanded frequency.
    'command': the commanded parameters themselves (the state still follows the lags).
    """
    rates = np.repeat(np.asarray(zeta_per_s, dtype=float), 3)
    decay, mean_weight = lag_weights(rates, dt_s)
    target = commands[..., :6]
    end = target + (state - target) * decay
    if inputs == "command":
        return commands, end
    mean = target + (state - target) * mean_weight
    return np.concatenate([mean, commands[..., 6:]], axis=-1), end


class LearnedDynamics(Dynamics):
    """F_s as the simulator: the CPG state (R_1..3, X_1..3) reached per fish is its state."""

    state_size = 6

    def __init__(self, model: FsModel, dt_s: float) -> None:
        self.model = model
        self.dt_s = dt_s

    def motion(self, actions, state):
        commands = cpg_command(actions, self.model.action_cpg)
        x, end = fs_inputs(commands, state, self.model.inputs, self.model.zeta_per_s, self.dt_s)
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
        robot = m.reference
        delta_p, dpsi = robot.steady_motion(m.left_turn_negative)
        turn = dpsi - robot.drift_rad_per_cm * delta_p  # the lagged part; drift is added on the speed reached
        return LagDynamics(delta_p, turn, robot.speed_rate_per_s, robot.turn_rate_per_s, m.dt_s, robot.drift_rad_per_cm)
    return LearnedDynamics(fs_model(path), m.dt_s)


def describe_reference(robot: ReferenceRobot | None = None) -> dict:
    """The reference robot's parameters as a plain dict (for summaries and docs)."""
    return asdict(robot or ReferenceRobot())


DEFAULT_ZETA_PER_S = (ZETA_R_PER_S, ZETA_X_PER_S)
