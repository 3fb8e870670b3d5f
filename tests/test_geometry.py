import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.sim.geometry import boxes_overlap, heading_direction, interval_coverage, periodic_coverage

CAR = jnp.array([2.25, 0.9])  # half length, half width
TRUCK = jnp.array([6.0, 1.25])


def direction(angle):
    return jnp.array([np.cos(angle), np.sin(angle)], jnp.float32)


@pytest.mark.parametrize(
    "dx, dy, angle_b, expected",
    [
        (4.4, 0.0, 0.0, True),  # nose to tail, 0.1 m overlap
        (4.6, 0.0, 0.0, False),  # 0.1 m apart
        (0.0, 1.7, 0.0, True),  # side by side, overlapping
        (0.0, 1.9, 0.0, False),
        (3.0, 2.0, 0.5, True),  # b rotated: its corner reaches into a
        (3.0, 2.6, 0.0, False),
        (3.0, 0.0, np.pi / 2, True),  # b crosswise in front: its back at 2.1 < a's front 2.25
        (3.2, 0.0, np.pi / 2, False),
    ],
)
def test_boxes_overlap(dx, dy, angle_b, expected):
    got = boxes_overlap(jnp.zeros(2), direction(0.0), CAR, jnp.array([dx, dy]), direction(angle_b), CAR)
    assert bool(got) is expected
    # symmetric in its arguments
    back = boxes_overlap(jnp.array([dx, dy]), direction(angle_b), CAR, jnp.zeros(2), direction(0.0), CAR)
    assert bool(back) is expected


@pytest.mark.parametrize(
    "dx, dy, angle_b, expected",
    [
        (8.2, 0.0, 0.0, True),  # a car 0.05 m into a truck's back (6 + 2.25 = 8.25)
        (8.3, 0.0, 0.0, False),
        (0.0, 2.1, 0.0, True),  # alongside: 1.25 + 0.9 = 2.15
        (0.0, 2.2, 0.0, False),
        (6.8, 0.0, np.pi / 2, True),  # a car crosswise in front of the truck: 6 + 0.9 = 6.9
        (7.0, 0.0, np.pi / 2, False),
        (-3.0, 2.1, 0.0, True),  # alongside its rear half
    ],
)
def test_boxes_of_different_sizes(dx, dy, angle_b, expected):
    got = boxes_overlap(jnp.zeros(2), direction(0.0), TRUCK, jnp.array([dx, dy]), direction(angle_b), CAR)
    back = boxes_overlap(jnp.array([dx, dy]), direction(angle_b), CAR, jnp.zeros(2), direction(0.0), TRUCK)
    assert bool(got) is expected and bool(back) is expected


def test_rotation_matters_where_axis_aligned_would_not():
    # Diagonal offset that an axis-aligned test would call an overlap, but the rotated
    # box's corner misses: the separating axis is one of b's normals.
    centre_b = jnp.array([3.6, 1.6])
    aligned = boxes_overlap(jnp.zeros(2), direction(0.0), CAR, centre_b, direction(0.0), CAR)
    rotated = boxes_overlap(jnp.zeros(2), direction(0.0), CAR, centre_b, direction(-0.6), CAR)
    assert bool(aligned) and not bool(rotated)


def test_heading_direction_is_unit_and_matches_angle():
    d = heading_direction(jnp.float32(10.0), jnp.float32(1.0))
    np.testing.assert_allclose(float(jnp.linalg.norm(d)), 1.0, rtol=1e-6)
    np.testing.assert_allclose(float(jnp.arctan2(d[1], d[0])), np.arctan2(1.0, 10.0), rtol=1e-5)


def test_interval_coverage_is_exact_area():
    cov = np.asarray(interval_coverage(jnp.float32(1.25), jnp.float32(3.5), jnp.float32(0.0), 1.0, 6))
    np.testing.assert_allclose(cov, [0, 0.75, 1, 0.5, 0, 0], atol=1e-6)
    # Total coverage times pixel size is the interval length, wherever it sits.
    for lo in np.linspace(0.0, 2.7, 13):
        c = interval_coverage(jnp.float32(lo), jnp.float32(lo + 1.8), jnp.float32(0.0), 0.62, 10)
        np.testing.assert_allclose(float(jnp.sum(c)) * 0.62, 1.8, rtol=1e-5)


def test_periodic_coverage_average_is_duty_cycle():
    cov = np.asarray(periodic_coverage(jnp.float32(0.3), 1.0, 90, 9.0, 3.0))
    np.testing.assert_allclose(cov.mean(), 3.0 / 9.0, atol=1e-5)
    assert cov.min() >= -1e-5 and cov.max() <= 1 + 1e-5
    np.testing.assert_allclose(cov[:3], [1, 1, 0.7], atol=1e-5)  # dash 0..3 m; pixel [2.3, 3.3]
