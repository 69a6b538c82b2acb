"""The network input: a fixed, versioned transform of the 11-value observation (numpy; used by torch and numpy alike).

Training computes features with this function before any torch code sees them, and the
numpy policy calls it again on the robot: one implementation, so the two cannot drift.

    [alpha_i, beta_i, d_i / 10, (d_ij - d_hat_ij) / 10, (d_ik - d_hat_ik) / 10, alpha_ij, alpha_ik,
     cos phi_ij, sin phi_ij, cos phi_ik, sin phi_ik, d_hat_ij / 100, d_hat_ik / 100]

Distances are in cm (scaled to about unit range), angles in rad; bearings enter as cos/sin
so that a neighbour straight behind is not split across the -pi/pi seam. Clipped to +-10.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

FEATURE_VERSION = 1
N_FEATURES = 13
_CLIP = 10.0


_MADE_OF = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 7, 8, 9, 10])
"""The observation value each working column is made of: the features' order, but cos phi_ij, cos phi_ik, then
sin phi_ij, sin phi_ik (columns 7-10), so that each function runs on contiguous columns."""
_DIVISOR = np.array([[1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 100.0, 100.0]])
_FEATURE_OF_COLUMN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 8, 10, 11, 12])


def features(obs: np.ndarray) -> np.ndarray:
    """(..., 11) observations to (..., 13) float32 network inputs."""
    # A few numpy calls whatever the batch (a fish's own observation is a batch of one), each on contiguous
    # columns of one shape where it can: the same operations per value as ever, in float64, rounded once.
    x = np.asarray(obs, dtype=np.float64).take(_MADE_OF, axis=-1)
    x[..., 3:5] -= x[..., 11:13]  # d_ij - d_hat_ij, d_ik - d_hat_ik
    x /= _DIVISOR if x.ndim == 2 else _DIVISOR[0]
    np.cos(x[..., 7:9], out=x[..., 7:9])
    np.sin(x[..., 9:11], out=x[..., 9:11])
    # Clipping to +-10 before rounding to float32 gives the same bits as after: rounding is monotonic and
    # +-10 are float32 numbers; with bounds that are neither 0 nor NaN, maximum and minimum are np.clip.
    np.maximum(x, -_CLIP, out=x)
    np.minimum(x, _CLIP, out=x)
    out = np.empty(x.shape, dtype=np.float32)
    out[..., _FEATURE_OF_COLUMN] = x
    return out


def features_one(values: Sequence[float]) -> np.ndarray:
    """One fish's 11 observation values (a list, as decoded off the wire) to its (1, 13) float32 network input: the
    same bits as `features`, in plain Python floats and one numpy call.

    A fish process computes one observation at a time, and among 100 such processes on two cores each call runs
    with cold caches, where every numpy call costs about 10 us: `features` took 110 us there, this about 38.
    The arithmetic is the same IEEE double arithmetic; math.cos and math.sin are the C library's, which numpy's
    float64 cos and sin use where they have no SIMD loop of their own (tests compare the two on random inputs).
    """
    v = values
    lo, hi = -_CLIP, _CLIP
    raw = (v[0], v[1], v[2] / 10.0, (v[3] - v[9]) / 10.0, (v[4] - v[10]) / 10.0, v[5], v[6],
           math.cos(v[7]), math.sin(v[7]), math.cos(v[8]), math.sin(v[8]), v[9] / 100.0, v[10] / 100.0)  # fmt: skip
    return np.array([[hi if a > hi else lo if a < lo else a for a in raw]], dtype=np.float32)


def observation_of(feats: np.ndarray) -> np.ndarray:
    """(..., 13) features back to (..., 11) observations: exact but for float32 rounding and the +-10 clip (a
    distance error beyond 100 cm, d_i beyond 100 cm). What a teacher acting on observations needs of a replay batch."""
    f = np.asarray(feats, dtype=np.float64)
    d_hat = f[..., 11:13] * 100.0
    return np.concatenate(
        [
            f[..., 0:2],
            f[..., 2:3] * 10.0,
            f[..., 3:5] * 10.0 + d_hat,
            f[..., 5:7],
            np.arctan2(f[..., [8, 10]], f[..., [7, 9]]),
            d_hat,
        ],
        axis=-1,
    )
