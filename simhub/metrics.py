"""The paper's formation metrics err_t and err_f, their RMS, and near-collisions, from true poses.

    err_t = 1/(N T)  sum_i sum_k (d_i0(k) - R_C)^2                      (cm^2)
    err_f = 1/(2N T) sum_i sum_k sum_{j in N_i} (d_ij(k) - d_hat_ij(k))^2   (cm^2)

The formulas give squared centimetres although the paper labels them cm; the *_rms values
are their square roots, in cm. A report row (`ROW`) is the shape every command uses.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from simhub.geometry import signed_distance_to_circle
from simhub.observation import nearest_neighbours, pairwise_distances

WINDOWS = ("full", "steady")
"""'full': every step of the episode; 'steady': its second half."""
LOST_CM2 = 25.0
"""A fish has left the circle (is lost) when its steady-window mean squared distance to it exceeds this (5 cm RMS).
The same threshold on an episode's err_t (the mean over its fish) is the issue's definition of a lost-fish episode;
per fish it is stricter (one fish 20 cm out among 30 barely moves the mean)."""


class StepErrors(NamedTuple):
    """Per-fish squared errors of one step, (B, N) each, and the pair distances (B, N, N)."""

    tracking_sq_cm2: np.ndarray
    formation_sq_cm2: np.ndarray
    distances_cm: np.ndarray


def step_errors(
    xy_cm: np.ndarray,
    centre_cm: np.ndarray,
    radius_cm: np.ndarray,
    expected_cm: np.ndarray,
    neighbours: np.ndarray | None = None,
) -> StepErrors:
    """Squared tracking and formation errors of each fish from true poses (B, N, 2).

    The neighbours N_i are the two nearest fish by true distance unless given (ring order).
    """
    tracking = signed_distance_to_circle(xy_cm, centre_cm[:, None, :], radius_cm[:, None]) ** 2
    distances = pairwise_distances(xy_cm)
    nb = nearest_neighbours(distances) if neighbours is None else neighbours
    gap = np.take_along_axis(distances, nb, axis=-1) - np.take_along_axis(expected_cm, nb, axis=-1)
    return StepErrors(tracking, (gap**2).sum(axis=-1), distances)


def near_pairs(distances_cm: np.ndarray, body_width_cm: float) -> np.ndarray:
    """(B, P) booleans: which unordered fish pairs are closer than a body width."""
    n = distances_cm.shape[-1]
    i, j = np.triu_indices(n, k=1)
    return distances_cm[..., i, j] < body_width_cm


def error_row(
    n_fish: int,
    window: str,
    tracking_sq_cm2: np.ndarray,
    formation_sq_cm2: np.ndarray,
    collisions: int,
) -> dict:
    """One ROW: {"fish", "window", "err_t", "err_f", "err_t_rms", "err_f_rms", "collisions"}.

    tracking_sq_cm2 and formation_sq_cm2 are (T, N) over the window's steps; collisions is
    the number of times a pair of fish came closer than a body width in the window.
    """
    return error_row_of_step_sums(
        n_fish, window, tracking_sq_cm2.sum(axis=-1), formation_sq_cm2.sum(axis=-1), collisions
    )


def error_row_of_step_sums(
    n_fish: int,
    window: str,
    tracking_step_sum_cm2: np.ndarray,
    formation_step_sum_cm2: np.ndarray,
    collisions: int,
) -> dict:
    """The ROW from each step's sums over the fish, (T,) each: what a long run keeps instead of its poses.

    Summed per step, then over the steps, so that a run reduced as it goes and one evaluated at the
    end give the same bits.
    """
    size = len(tracking_step_sum_cm2) * n_fish
    err_t = float(np.sum(tracking_step_sum_cm2) / size)
    err_f = float(np.sum(formation_step_sum_cm2) / (2.0 * size))
    return {
        "fish": int(n_fish),
        "window": window,
        "err_t": err_t,
        "err_f": err_f,
        "err_t_rms": float(np.sqrt(err_t)),
        "err_f_rms": float(np.sqrt(err_f)),
        "collisions": int(collisions),
    }


def window_slice(window: str, n_steps: int) -> slice:
    """The steps of a window in an episode of `n_steps` evaluated steps."""
    if window == "full":
        return slice(0, n_steps)
    if window == "steady":
        return slice(n_steps // 2, n_steps)
    raise ValueError(f"window must be one of {', '.join(WINDOWS)}, got {window!r}")


def format_rows(rows: list[dict], radius_cm: float) -> str:
    """A plain table of error ROWs on a circle of `radius_cm`."""
    lines = [
        f"R_C = {radius_cm:.2f} cm; err_t, err_f in cm^2 (the paper's formulas), *_rms in cm",
        f"{'fish':>4}  {'window':<7}{'err_t':>10}{'err_f':>10}{'err_t_rms':>11}{'err_f_rms':>11}{'collisions':>12}",
    ]
    for r in rows:
        lines.append(
            f"{r['fish']:>4}  {r['window']:<7}{r['err_t']:>10.3f}{r['err_f']:>10.3f}"
            f"{r['err_t_rms']:>11.3f}{r['err_f_rms']:>11.3f}{r['collisions']:>12d}"
        )
    return "\n".join(lines)
