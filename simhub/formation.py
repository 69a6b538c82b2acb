"""The formation in force: target centre, radius R_C, each fish's slot angle, and expected distances.

A formation is given as one slot angle per fish on the circle; the expected distance
d_hat_ij between fish i and j is the chord between their slots. Only differences of slot
angles matter, so a formation is a shape that may turn as a whole around the circle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simhub.errors import ShoalError, require_finite, require_positive
from simhub.geometry import TWO_PI, chord_length

POOL_CENTRE_CM = (150.0, 100.0)
"""Centre of the 300 x 200 cm pool in the pool frame (origin at a corner)."""
DEFAULT_RADIUS_CM = 80.0
"""R_C of the paper's evaluation (its scalability experiment), and the default of every command that runs a swarm."""

PRESETS = ("equal", "equilateral", "isosceles_right", "right_30_60")
"""Named slot patterns: equal spacing for any N, and the paper's three triangles for N = 3."""


def slots_from_arcs(arcs_rad: list[float] | np.ndarray) -> np.ndarray:
    """Slot angles from the arcs between consecutive slots; the arcs must sum to 2 pi."""
    arcs = require_finite("arcs_rad", np.asarray(arcs_rad, dtype=float))
    if arcs.ndim != 1 or len(arcs) < 2 or np.any(arcs <= 0):
        raise ShoalError(f"arcs_rad must be >= 2 positive angles, got {arcs.tolist()}")
    if abs(arcs.sum() - TWO_PI) > 1e-6:
        raise ShoalError(f"arcs_rad must sum to 2*pi ({TWO_PI:.6f}), got {arcs.sum():.6f}")
    return np.concatenate([[0.0], np.cumsum(arcs[:-1])])


def slots_from_triangle(interior_angles_rad: list[float] | np.ndarray) -> np.ndarray:
    """Slots of a triangle inscribed in the circle: each arc is twice the opposite interior angle."""
    angles = np.asarray(interior_angles_rad, dtype=float)
    if angles.shape != (3,) or abs(angles.sum() - np.pi) > 1e-6:
        raise ShoalError(f"a triangle needs 3 interior angles summing to pi, got {angles.tolist()}")
    return slots_from_arcs(2.0 * angles)


def preset_slots(name: str, n_fish: int) -> np.ndarray:
    """Slot angles (rad) of a named preset for `n_fish` fish."""
    if name == "equal":
        return TWO_PI * np.arange(n_fish) / n_fish
    triangles = {
        "equilateral": [np.pi / 3, np.pi / 3, np.pi / 3],
        "isosceles_right": [np.pi / 2, np.pi / 4, np.pi / 4],
        "right_30_60": [np.pi / 2, np.pi / 3, np.pi / 6],
    }
    if name not in triangles:
        raise ShoalError(f"formation preset must be one of {', '.join(PRESETS)}, got {name!r}")
    if n_fish != 3:
        raise ShoalError(f"formation preset {name!r} is a triangle and needs 3 fish, got {n_fish}")
    return slots_from_triangle(triangles[name])


@dataclass(frozen=True)
class Formation:
    """A target circle and a slot angle per fish (rad, counter-clockwise from +x)."""

    radius_cm: float
    slot_angles_rad: tuple[float, ...]
    centre_cm: tuple[float, float] = POOL_CENTRE_CM
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        require_positive("radius_cm", self.radius_cm)
        centre = require_finite("centre_cm", np.asarray(self.centre_cm, dtype=float))
        if centre.shape != (2,):
            raise ShoalError(f"centre_cm must be (x, y), got {list(self.centre_cm)!r}")
        slots = require_finite("slot_angles_rad", np.asarray(self.slot_angles_rad, dtype=float))
        if slots.ndim != 1 or len(slots) < 2:
            raise ShoalError(f"a formation needs a slot angle for each of >= 2 fish, got {list(slots)}")
        wrapped = np.sort(np.mod(slots, TWO_PI))
        gaps = np.diff(np.concatenate([wrapped, [wrapped[0] + TWO_PI]]))
        if np.any(gaps < 1e-9):
            raise ShoalError(f"slot angles must be distinct on the circle, got {slots.tolist()}")
        object.__setattr__(self, "centre_cm", (float(centre[0]), float(centre[1])))
        object.__setattr__(self, "slot_angles_rad", tuple(float(s) for s in slots))

    @classmethod
    def make(
        cls,
        n_fish: int,
        radius_cm: float,
        slots: str | list[float] | np.ndarray = "equal",
        centre_cm: tuple[float, float] = POOL_CENTRE_CM,
    ) -> Formation:
        """A formation for `n_fish` from a preset name or an explicit list of slot angles (rad)."""
        n_fish = validate_n_fish(n_fish)
        if isinstance(slots, str):
            angles, name = preset_slots(slots, n_fish), slots
        else:
            angles, name = np.asarray(slots, dtype=float), "custom"
            if angles.shape != (n_fish,):
                raise ShoalError(f"slot list must have one angle per fish ({n_fish}), got {len(angles.reshape(-1))}")
        return cls(radius_cm=radius_cm, slot_angles_rad=tuple(angles), centre_cm=centre_cm, name=name)

    @property
    def n_fish(self) -> int:
        """Number of slots, i.e. of fish."""
        return len(self.slot_angles_rad)

    def expected_distances_cm(self) -> np.ndarray:
        """The (N, N) matrix d_hat_ij of chords between slots."""
        slots = np.asarray(self.slot_angles_rad)
        return chord_length(self.radius_cm, slots[:, None] - slots[None, :])

    def slot_positions_cm(self, rotation_rad: float = 0.0) -> np.ndarray:
        """The (N, 2) slot points on the circle, the whole pattern turned by `rotation_rad`."""
        a = np.asarray(self.slot_angles_rad) + rotation_rad
        return np.asarray(self.centre_cm) + self.radius_cm * np.stack([np.cos(a), np.sin(a)], axis=-1)


def validate_n_fish(n_fish: int) -> int:
    """Return `n_fish` if it is an integer >= 2 (the task needs N >= 2)."""
    if isinstance(n_fish, bool) or int(n_fish) != n_fish or n_fish < 2:
        raise ShoalError(f"number of fish must be an integer >= 2, got {n_fish!r}")
    return int(n_fish)


def ring_neighbours(slot_angles_rad: np.ndarray, direction: int) -> np.ndarray:
    """(..., N, 2) indices of each fish's slot neighbour ahead and behind in the travel direction."""
    slots = np.mod(np.asarray(slot_angles_rad) * direction, TWO_PI)
    order = np.argsort(slots, axis=-1, kind="stable")
    rank = np.argsort(order, axis=-1, kind="stable")
    n = slots.shape[-1]
    ahead = np.take_along_axis(order, (rank + 1) % n, axis=-1)
    behind = np.take_along_axis(order, (rank - 1) % n, axis=-1)
    return np.stack([ahead, behind], axis=-1)


def fitted_formation(
    n_fish: int,
    radius_cm: float,
    slots_rad: list[float] | tuple[float, ...] | None,
    centre_cm: tuple[float, float] = POOL_CENTRE_CM,
    name: str = "custom",
) -> Formation:
    """The formation in force for `n_fish` fish: the given slots if there is one per fish, else equal spacing.

    A swarm changes size while it runs; slots made for another count cannot be kept, so the
    shape falls back to equal spacing on the same circle (the hub logs when it does).
    """
    n = max(int(n_fish), 2)
    if slots_rad is None or len(slots_rad) != n:
        return Formation(radius_cm, tuple(preset_slots("equal", n)), tuple(centre_cm), "equal")
    return Formation(radius_cm, tuple(slots_rad), tuple(centre_cm), name)


def slot_list(slots: str | list[float]) -> list[float] | None:
    """A formation's slots as a formation message carries them: None for equal spacing (any fish count),
    a triangle preset's three slot angles, or the given angles (rad)."""
    if isinstance(slots, str):
        return None if slots == "equal" else preset_slots(slots, 3).tolist()
    return [float(s) for s in slots]
