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


def features(obs: np.ndarray) -> np.ndarray:
    """(..., 11) observations to (..., 13) float32 network inputs."""
    obs = np.asarray(obs, dtype=np.float64)
    out = np.empty(obs.shape[:-1] + (N_FEATURES,), dtype=np.float32)
    out[..., 0] = obs[..., 0]
    out[..., 1] = obs[..., 1]
    out[..., 2] = obs[..., 2] / 10.0
    out[..., 3] = (obs[..., 3] - obs[..., 9]) / 10.0
    out[..., 4] = (obs[..., 4] - obs[..., 10]) / 10.0
    out[..., 5] = obs[..., 5]
    out[..., 6] = obs[..., 6]
    out[..., 7] = np.cos(obs[..., 7])
    out[..., 8] = np.sin(obs[..., 7])
    out[..., 9] = np.cos(obs[..., 8])
    out[..., 10] = np.sin(obs[..., 8])
    out[..., 11] = obs[..., 9] / 100.0
    out[..., 12] = obs[..., 10] / 100.0
    np.clip(out, -_CLIP, _CLIP, out=out)
    return out
