"""The network input: a fixed, versioned transform of the 11-value observation (numpy; used by torch and numpy alike).

Training computes features with this function before any torch code sees them, and the
numpy policy calls it again on the robot: one implementation, so the two cannot drift.

    [alpha_i, beta_i, d_i / 10, (d_ij - d_hat_ij) / 10, (d_ik - d_hat_ik) / 10, alpha_ij, alpha_ik,
     cos phi_ij, sin phi_ij, cos phi_ik, sin phi_ik, d_hat_ij / 100, d_hat_ik / 100]

Distances are in cm (scaled to about unit range), angles in rad; bearings enter as cos/sin
so that a neighbour straight behind is not split across the -pi/pi seam. Clipped to +-10.
"""

from __future__ import annotations

import numpy as np

FEATURE_VERSION = 1
N_FEATURES = 13
_CLIP = 10.0


_LINEAR = np.array([0, 1, 2, 5, 6, 9, 10])
_LINEAR_DIVISOR = np.array([1.0, 1.0, 10.0, 1.0, 1.0, 100.0, 100.0])
_ORDER = np.array([0, 1, 2, 5, 6, 11, 12, 7, 8, 9, 10, 3, 4])  # where each assembled column goes


def features(obs: np.ndarray) -> np.ndarray:
    """(..., 11) observations to (..., 13) float32 network inputs."""
    obs = np.asarray(obs, dtype=np.float64)
    phi = obs[..., 7:9]
    assembled = np.concatenate(
        [
            obs[..., _LINEAR] / _LINEAR_DIVISOR,  # alpha_i, beta_i, d_i, alpha_ij, alpha_ik, d_hat_ij, d_hat_ik
            np.cos(phi[..., :1]),
            np.sin(phi[..., :1]),
            np.cos(phi[..., 1:]),
            np.sin(phi[..., 1:]),
            (obs[..., 3:5] - obs[..., 9:11]) / 10.0,
        ],
        axis=-1,
    )
    out = np.empty(obs.shape[:-1] + (N_FEATURES,), dtype=np.float32)
    out[..., _ORDER] = assembled
    np.clip(out, -_CLIP, _CLIP, out=out)
    return out
