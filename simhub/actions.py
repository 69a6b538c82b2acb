"""The 15 discrete actions of Table I: their CPG parameter sets and their per-step kinematics.

Action index = 5 * speed_level + turn, with speed levels (low, middle, high) and turns
(sharp left, gradual left, straight, gradual right, sharp right), in Table I's column order.
Kinematics are per step of 1/25 s: delta_p in cm, delta_alpha in rad *as printed in the
paper*, where left turns are negative. The CPG parameter sets are not printed in the paper;
the values here are this project's documented choice (docs/model.md) and are what a robot's
firmware is sent; the simulator's motion comes from the kinematics, or from a fitted F_s later.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simhub.errors import ShoalError

STEP_HZ = 25.0
"""Control steps per second (the paper: 1 s contains 25 time steps)."""

N_ACTIONS = 15
SPEED_LEVELS = ("low", "middle", "high")
TURNS = ("sharp_left", "gradual_left", "straight", "gradual_right", "sharp_right")

# Table I, rows = speed level, columns = turn, as printed: delta_p (cm) / delta_alpha (rad).
TABLE_I_DELTA_P_CM = np.array(
    [
        [0.383, 0.430, 0.423, 0.421, 0.382],
        [0.748, 0.851, 0.856, 0.817, 0.738],
        [1.230, 1.330, 1.670, 1.323, 1.194],
    ]
)
TABLE_I_DELTA_ALPHA_RAD = np.array(
    [
        [-0.0171, -0.0082, 0.0, 0.0110, 0.0181],
        [-0.0323, -0.0172, 0.0, 0.02105, 0.0295],
        [-0.0484, -0.0308, 0.0, 0.0336, 0.0480],
    ]
)

# CPG parameter sets (this project's choice; the paper fixes only phase biases and zetas).
CPG_FREQUENCY_HZ_BY_SPEED = np.array([0.8, 1.2, 1.6])
CPG_AMPLITUDE_RAD_BY_SPEED = np.array(
    [
        [0.15, 0.22, 0.30],
        [0.20, 0.30, 0.40],
        [0.25, 0.37, 0.50],
    ]
)
# Joint offsets X_1..3 in rad: positive bends the body to the robot's left (a left turn).
CPG_OFFSET_RAD_BY_TURN = np.array(
    [
        [0.35, 0.20, 0.10],
        [0.15, 0.09, 0.04],
        [0.00, 0.00, 0.00],
        [-0.15, -0.09, -0.04],
        [-0.35, -0.20, -0.10],
    ]
)

# Flattened per-action arrays, indexed by action index.
DELTA_P_CM = TABLE_I_DELTA_P_CM.reshape(-1).copy()
DELTA_ALPHA_TABLE_RAD = TABLE_I_DELTA_ALPHA_RAD.reshape(-1).copy()
CPG_AMPLITUDE_RAD = np.repeat(CPG_AMPLITUDE_RAD_BY_SPEED, len(TURNS), axis=0)
CPG_OFFSET_RAD = np.tile(CPG_OFFSET_RAD_BY_TURN, (len(SPEED_LEVELS), 1))
CPG_FREQUENCY_HZ = np.repeat(CPG_FREQUENCY_HZ_BY_SPEED, len(TURNS))
for _array in (DELTA_P_CM, DELTA_ALPHA_TABLE_RAD, CPG_AMPLITUDE_RAD, CPG_OFFSET_RAD, CPG_FREQUENCY_HZ):
    _array.setflags(write=False)


@dataclass(frozen=True)
class Action:
    """One of the 15 actions: its name, its CPG parameters and its Table-I kinematics."""

    index: int
    speed: str
    turn: str
    amplitude_rad: tuple[float, float, float]
    """R_1..3, the joints' desired swing amplitudes."""
    offset_rad: tuple[float, float, float]
    """X_1..3, the joints' desired offset angles; positive bends to the left."""
    frequency_hz: float
    """f, the desired swing frequency of every joint."""
    delta_p_cm: float
    """Position change in one step (1/25 s)."""
    delta_alpha_table_rad: float
    """Orientation change in one step as printed in Table I (left turns negative)."""

    @property
    def name(self) -> str:
        """A readable name, e.g. 'middle/gradual_left'."""
        return f"{self.speed}/{self.turn}"


def action_index(speed: str, turn: str) -> int:
    """The action index of a (speed level, turn) pair."""
    if speed not in SPEED_LEVELS:
        raise ShoalError(f"speed must be one of {', '.join(SPEED_LEVELS)}, got {speed!r}")
    if turn not in TURNS:
        raise ShoalError(f"turn must be one of {', '.join(TURNS)}, got {turn!r}")
    return SPEED_LEVELS.index(speed) * len(TURNS) + TURNS.index(turn)


def action(index: int) -> Action:
    """The Action with this index (0..14)."""
    i = int(validate_actions(np.asarray(index)).item())
    return Action(
        index=i,
        speed=SPEED_LEVELS[i // len(TURNS)],
        turn=TURNS[i % len(TURNS)],
        amplitude_rad=tuple(float(v) for v in CPG_AMPLITUDE_RAD[i]),
        offset_rad=tuple(float(v) for v in CPG_OFFSET_RAD[i]),
        frequency_hz=float(CPG_FREQUENCY_HZ[i]),
        delta_p_cm=float(DELTA_P_CM[i]),
        delta_alpha_table_rad=float(DELTA_ALPHA_TABLE_RAD[i]),
    )


STOP = -1
"""The safe action: CPG amplitude 0 on every joint, so the fish stops swimming (not one of Table I's 15)."""
STOP_NAME = "safe_stop"
"""The name of STOP wherever actions are named (replay show, the Foxglove scene, the live view)."""


_ACTION_NAMES: dict[int, str] = {}
"""action_name's table, filled at its first call (the recorder names every fish's action of every state)."""


def action_name(index: int) -> str:
    """'high/sharp_left' for an action index 0..14, STOP_NAME for STOP; anything else is refused."""
    if not _ACTION_NAMES:
        _ACTION_NAMES.update({STOP: STOP_NAME, **{i: action(i).name for i in range(N_ACTIONS)}})
    name = _ACTION_NAMES.get(index)
    return name if name is not None else action(index).name  # action() says why the index is refused


def validate_actions(actions: np.ndarray, allow_stop: bool = False) -> np.ndarray:
    """Return `actions` as an int64 array if every entry is an action index 0..14 (or STOP if allowed)."""
    a = np.asarray(actions)
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            bad = a[~np.isfinite(a) | (a != np.round(a))].reshape(-1)[0]
            raise ShoalError(f"action index must be an integer 0..{N_ACTIONS - 1}, got {bad!r}")
    elif a.dtype.kind not in "iu":
        raise ShoalError(f"action index must be an integer 0..{N_ACTIONS - 1}, got dtype {a.dtype}")
    a = a.astype(np.int64)
    out_of_range = ((a < 0) & ~((a == STOP) & allow_stop)) | (a >= N_ACTIONS)
    if out_of_range.any():
        bad = int(a[out_of_range].reshape(-1)[0])
        raise ShoalError(f"action index must be an integer 0..{N_ACTIONS - 1}, got {bad}")
    return a


def heading_change_rad(delta_alpha_table_rad: np.ndarray, left_turn_negative: bool = True) -> np.ndarray:
    """Table-I delta_alpha as a counter-clockwise heading change in the pool frame.

    The paper prints left turns with negative delta_alpha; in the right-handed pool frame a
    left turn is counter-clockwise (positive), so by default the sign is flipped.
    """
    sign = -1.0 if left_turn_negative else 1.0
    return sign * np.asarray(delta_alpha_table_rad)


ACTIONS: tuple[Action, ...] = tuple(action(i) for i in range(N_ACTIONS))
