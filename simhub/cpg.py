"""The CPG oscillator of Eq. (1): desired amplitudes, offsets and frequency to three joint angles.

    dR_i/dt   = zeta_r (R^_i - R_i)
    dX_i/dt   = zeta_x (X^_i - X_i)
    d2Phi_i/dt2 = -zeta_phi^2 sum_{j != i} (Phi_i - Phi_j - varphi_ji) - 2 (n-1) zeta_phi (dPhi_i/dt - 2 pi f)
    theta_i   = X_i + R_i sin(Phi_i)

varphi_ji is the desired phase Phi_i - Phi_j, so the wave travels from head (joint 1) to tail.
Batched over any leading shape; R and X are integrated exactly, the phases with RK4 substeps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_JOINTS = 3
PHASE_BIAS_12_RAD = -0.698
"""varphi_12 = Phi_2 - Phi_1, fixed in the paper."""
PHASE_BIAS_13_RAD = -2.513
"""varphi_13 = Phi_3 - Phi_1, fixed in the paper."""
ZETA_R_PER_S = 11.68
"""zeta_r of the paper."""
ZETA_PHI_PER_S = 5.84
"""zeta_Phi of the paper."""
ZETA_X_PER_S = 11.68
"""zeta_x: not given in the paper; taken equal to zeta_r (docs/model.md)."""


def phase_bias_matrix(phi_12_rad: float = PHASE_BIAS_12_RAD, phi_13_rad: float = PHASE_BIAS_13_RAD) -> np.ndarray:
    """The (3, 3) matrix varphi[j, i] = desired Phi_i - Phi_j."""
    phase = np.array([0.0, phi_12_rad, phi_13_rad])
    return phase[None, :] - phase[:, None]


@dataclass
class CPGState:
    """Amplitudes R (..., 3) rad, offsets X (..., 3) rad, phases Phi (..., 3) rad and dPhi/dt rad/s."""

    amplitude_rad: np.ndarray
    offset_rad: np.ndarray
    phase_rad: np.ndarray
    phase_rate_rad_s: np.ndarray

    @classmethod
    def at_rest(cls, shape: tuple[int, ...] = ()) -> CPGState:
        """A CPG at rest: zero amplitude, offset, phase and phase rate."""
        z = np.zeros((*shape, N_JOINTS))
        return cls(z.copy(), z.copy(), z.copy(), z.copy())

    def joint_angles_rad(self) -> np.ndarray:
        """theta_i = X_i + R_i sin(Phi_i), the joint angles the firmware drives."""
        return self.offset_rad + self.amplitude_rad * np.sin(self.phase_rad)


class CPG:
    """Integrates Eq. (1) for a batch of robots."""

    def __init__(
        self,
        zeta_r_per_s: float = ZETA_R_PER_S,
        zeta_x_per_s: float = ZETA_X_PER_S,
        zeta_phi_per_s: float = ZETA_PHI_PER_S,
        phase_bias_rad: np.ndarray | None = None,
        substep_s: float = 0.002,
    ) -> None:
        self.zeta_r = zeta_r_per_s
        self.zeta_x = zeta_x_per_s
        self.zeta_phi = zeta_phi_per_s
        self.phase_bias = phase_bias_matrix() if phase_bias_rad is None else np.asarray(phase_bias_rad)
        self.substep_s = substep_s

    def _phase_acceleration(self, phase: np.ndarray, rate: np.ndarray, omega: np.ndarray) -> np.ndarray:
        # sum_{j != i} (Phi_i - Phi_j - varphi_ji); the j == i term is zero since varphi_ii = 0.
        diff = phase[..., :, None] - phase[..., None, :] - self.phase_bias.T
        coupling = diff.sum(axis=-1)
        return -(self.zeta_phi**2) * coupling - 2.0 * (N_JOINTS - 1) * self.zeta_phi * (rate - omega[..., None])

    def step(
        self,
        state: CPGState,
        amplitude_rad: np.ndarray,
        offset_rad: np.ndarray,
        frequency_hz: np.ndarray,
        dt_s: float,
    ) -> CPGState:
        """Advance `state` by `dt_s` seconds towards the desired R^, X^ and f; returns a new state."""
        decay_r = np.exp(-self.zeta_r * dt_s)
        decay_x = np.exp(-self.zeta_x * dt_s)
        amplitude = amplitude_rad + (state.amplitude_rad - amplitude_rad) * decay_r
        offset = offset_rad + (state.offset_rad - offset_rad) * decay_x
        omega = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
        phase, rate = state.phase_rad.copy(), state.phase_rate_rad_s.copy()
        n_sub = max(1, int(np.ceil(dt_s / self.substep_s - 1e-9)))
        h = dt_s / n_sub
        acc = self._phase_acceleration
        for _ in range(n_sub):
            k1p, k1v = rate, acc(phase, rate, omega)
            k2p, k2v = rate + 0.5 * h * k1v, acc(phase + 0.5 * h * k1p, rate + 0.5 * h * k1v, omega)
            k3p, k3v = rate + 0.5 * h * k2v, acc(phase + 0.5 * h * k2p, rate + 0.5 * h * k2v, omega)
            k4p, k4v = rate + h * k3v, acc(phase + h * k3p, rate + h * k3v, omega)
            phase = phase + h / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
            rate = rate + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return CPGState(amplitude, offset, phase, rate)
