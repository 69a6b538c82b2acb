"""The CPG parameters of an action as they travel on the wire, and the check that they match Table I's action."""

from __future__ import annotations

from typing import TYPE_CHECKING

from simhub.actions import CPG_AMPLITUDE_RAD, CPG_FREQUENCY_HZ, CPG_OFFSET_RAD, N_ACTIONS, STOP
from simhub.wire.schema import MessageError

if TYPE_CHECKING:
    from simhub.wire.messages import FishAction

SAFE_STOP = STOP
"""The safe action (-1): CPG amplitude 0 on every joint, i.e. stop swimming. Not one of the 15 actions."""


_AMPLITUDES, _OFFSETS, _FREQUENCIES = CPG_AMPLITUDE_RAD.tolist(), CPG_OFFSET_RAD.tolist(), CPG_FREQUENCY_HZ.tolist()
"""Table I's CPG columns as Python floats, once: an agent builds one action's parameters per observation."""


def cpg_parameters(action_index: int) -> dict:
    """The CPG parameters of an action index as sent on the wire (SAFE_STOP: amplitude, offset, f all 0)."""
    if action_index == SAFE_STOP:
        return {"amplitude_rad": [0.0, 0.0, 0.0], "offset_rad": [0.0, 0.0, 0.0], "frequency_hz": 0.0}
    return {
        "amplitude_rad": list(_AMPLITUDES[action_index]),
        "offset_rad": list(_OFFSETS[action_index]),
        "frequency_hz": _FREQUENCIES[action_index],
    }


CPG_OF_ACTION: dict[int, dict] = {a: cpg_parameters(a) for a in range(SAFE_STOP, N_ACTIONS)}
"""Each action index's CPG parameters as `cpg_parameters` gives them, built once and shared by every message
made from it (a fish process sends one per observation): read them, never change them."""


def check_action_cpg(message: FishAction) -> None:
    """MessageError('cpg') unless the CPG parameters are exactly those of the action index."""
    if message.cpg != CPG_OF_ACTION[message.action]:
        raise MessageError("cpg", f"CPG parameters do not match action {message.action} of Table I")
