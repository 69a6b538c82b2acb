"""Table I's 15 actions, their CPG parameter sets, and the CPG oscillator of Eq. (1)."""

import numpy as np
import pytest

from simhub import ACTIONS, ShoalError, action, action_index
from simhub.actions import DELTA_P_CM, heading_change_rad, validate_actions
from simhub.cpg import CPG, PHASE_BIAS_12_RAD, PHASE_BIAS_13_RAD, CPGState
from simhub.geometry import wrap_angle


def test_table_i_values_and_layout():
    assert len(ACTIONS) == 15
    assert action(action_index("middle", "gradual_right")).delta_alpha_table_rad == 0.02105
    assert action(action_index("high", "straight")).delta_p_cm == 1.670
    assert action(0).name == "low/sharp_left" and action(14).name == "high/sharp_right"
    # Table I: the fastest action swims 1.67 cm per 1/25 s = 41.75 cm/s, under the robot's 50 cm/s.
    assert DELTA_P_CM.max() * 25 < 50
    # Every action has its own CPG parameter set.
    params = {(a.amplitude_rad, a.offset_rad, a.frequency_hz) for a in ACTIONS}
    assert len(params) == 15


def test_left_turns_are_counter_clockwise_in_the_pool_frame_by_default():
    left = action(action_index("middle", "sharp_left"))
    assert left.delta_alpha_table_rad < 0
    assert heading_change_rad(left.delta_alpha_table_rad) > 0
    assert heading_change_rad(left.delta_alpha_table_rad, left_turn_negative=False) < 0
    assert all(a.offset_rad[0] > 0 for a in ACTIONS if a.turn.endswith("left"))


@pytest.mark.parametrize("bad", [-1, 15, 2.5, float("nan")])
def test_unknown_action_indices_are_refused_with_the_value(bad):
    with pytest.raises(ShoalError, match="action index must be an integer 0..14"):
        validate_actions(np.array([1, bad]))


def test_cpg_converges_to_its_set_amplitude_offset_frequency_and_phase_biases():
    a = action(action_index("high", "gradual_left"))
    cpg = CPG()
    state = CPGState.at_rest((2,))  # two robots at once, one of them with the straight action
    target_r = np.array([a.amplitude_rad, action(12).amplitude_rad])
    target_x = np.array([a.offset_rad, action(12).offset_rad])
    target_f = np.array([a.frequency_hz, action(12).frequency_hz])
    for _ in range(125):  # 5 s at 25 Hz
        state = cpg.step(state, target_r, target_x, target_f, 0.04)
    np.testing.assert_allclose(state.amplitude_rad, target_r, atol=1e-9)
    np.testing.assert_allclose(state.offset_rad, target_x, atol=1e-9)
    np.testing.assert_allclose(state.phase_rate_rad_s, np.repeat(2 * np.pi * target_f[:, None], 3, axis=1), rtol=1e-6)
    phase = state.phase_rad
    np.testing.assert_allclose(wrap_angle(phase[:, 1] - phase[:, 0] - PHASE_BIAS_12_RAD), 0.0, atol=1e-6)
    np.testing.assert_allclose(wrap_angle(phase[:, 2] - phase[:, 0] - PHASE_BIAS_13_RAD), 0.0, atol=1e-6)
    # The joint angles swing around the offset with the set amplitude.
    angles = []
    for _ in range(200):  # 0.8 s, more than one period at 1.6 Hz
        state = cpg.step(state, target_r, target_x, target_f, 0.004)
        angles.append(state.joint_angles_rad())
    angles = np.array(angles)
    np.testing.assert_allclose(angles.max(axis=0) - angles.min(axis=0), 2 * target_r, rtol=0.02)
    np.testing.assert_allclose((angles.max(axis=0) + angles.min(axis=0)) / 2, target_x, atol=0.01)


def test_cpg_amplitude_follows_a_first_order_lag_with_zeta_r():
    cpg = CPG()
    state = cpg.step(CPGState.at_rest(), np.ones(3), np.zeros(3), np.ones(()), 0.1)
    np.testing.assert_allclose(state.amplitude_rad, 1 - np.exp(-11.68 * 0.1))
