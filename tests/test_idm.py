import numpy as np
import pytest

from jaxlc.sim.idm import NO_LEADER_GAP, IDMParams, idm_acceleration

P = IDMParams.default(max_accel=1.5, comfort_decel=2.0, time_headway=1.5, min_gap=2.0, delta=4.0, max_decel=8.0)


def test_against_hand_computation():
    # v = 10, v0 = 15, gap 20 m, closing at 2 m/s:
    # s* = 2 + 10 * 1.5 + 10 * 2 / (2 sqrt(1.5 * 2)) = 17 + 5.773503 = 22.773503
    # a  = 1.5 * (1 - (10/15)^4 - (22.773503 / 20)^2) = 1.5 * (0.802469 - 1.296581) = -0.741168
    a = idm_acceleration(np.float32(10.0), np.float32(15.0), np.float32(20.0), np.float32(2.0), P)
    np.testing.assert_allclose(float(a), -0.741168, rtol=1e-5)


def test_receding_leader_shrinks_the_desired_gap_down_to_s0():
    # Leader pulling away at 3 m/s: s* = 2 + 8 * 1.5 - 8 * 3 / (2 sqrt 3) = 7.071797
    # a = 1.5 * (1 - 0.8^4 - (7.071797 / 28)^2) = 0.789917
    a = idm_acceleration(np.float32(8.0), np.float32(10.0), np.float32(28.0), np.float32(-3.0), P)
    np.testing.assert_allclose(float(a), 0.789917, rtol=1e-5)
    # Pulling away at 10 m/s the dynamic term is negative and clipped: s* = s0 = 2.
    a = idm_acceleration(np.float32(8.0), np.float32(10.0), np.float32(28.0), np.float32(-10.0), P)
    np.testing.assert_allclose(float(a), 1.5 * (1 - 0.8**4 - (2 / 28) ** 2), rtol=1e-5)


def test_free_road_and_standstill():
    free = idm_acceleration(np.float32(0.0), np.float32(10.0), np.float32(NO_LEADER_GAP), np.float32(0.0), P)
    np.testing.assert_allclose(float(free), 1.5, rtol=1e-4)
    at_v0 = idm_acceleration(np.float32(10.0), np.float32(10.0), np.float32(NO_LEADER_GAP), np.float32(0.0), P)
    assert abs(float(at_v0)) < 1e-3


@pytest.mark.parametrize("gap", [0.5, 0.0, -1.0])
def test_braking_is_capped_at_max_decel(gap):
    a = idm_acceleration(np.float32(12.0), np.float32(14.0), np.float32(gap), np.float32(5.0), P)
    assert float(a) == pytest.approx(-8.0)


def test_acceleration_never_exceeds_max_accel():
    v = np.linspace(0.0, 20.0, 41, dtype=np.float32)
    gaps = np.float32(NO_LEADER_GAP) * np.ones_like(v)
    a = np.asarray(idm_acceleration(v, np.float32(14.0), gaps, np.zeros_like(v), P))
    assert np.all(a <= 1.5 + 1e-6) and np.all(np.diff(a) <= 1e-6)  # monotone in speed
