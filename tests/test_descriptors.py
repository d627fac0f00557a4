"""The rim rise of a proposal (dualgrasp.geometry.descriptors) on sampled surfaces of known shapes."""

import numpy as np

from dualgrasp.geometry.descriptors import rim_rise
from dualgrasp.geometry.proposals import oriented_box

UP = np.array([0.0, 0.0, 1.0])


def _rise(points: np.ndarray) -> float:
    center, axes, extent = oriented_box(points, up=UP)
    return rim_rise(points, center, axes, extent, UP, 0.0)


def _disc(rng, radius, z, n):
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.c_[r * np.cos(a), r * np.sin(a), np.full(n, z)]


def _wall(rng, radius, z0, z1, n, half=False):
    a = rng.uniform(0, np.pi if half else 2 * np.pi, n)
    return np.c_[radius * np.cos(a), radius * np.sin(a), rng.uniform(z0, z1, n)]


def test_open_flat_and_domed_tops():
    rng = np.random.default_rng(3)
    noise = lambda p: p + rng.normal(0, 0.001, p.shape)  # noqa: E731 - a millimetre of sensor noise
    # A bowl 18 cm across and 6 cm deep: rim, inner wall, bottom.
    bowl = np.r_[_wall(rng, 0.09, 0.0, 0.06, 3000), _disc(rng, 0.05, 0.005, 1500)]
    # A pot lid: a 20 cm disc 1 cm thick with a 3 cm knob; a closed can; a box with a flat top.
    lid = np.r_[_disc(rng, 0.10, 0.01, 3000), _wall(rng, 0.10, 0.0, 0.01, 500), _disc(rng, 0.015, 0.04, 300),
                _wall(rng, 0.015, 0.01, 0.04, 300)]
    can = np.r_[_disc(rng, 0.033, 0.12, 800), _wall(rng, 0.033, 0.0, 0.12, 2000, half=True)]
    g = np.linspace(-1, 1, 40)
    top = np.array([(0.12 * x, 0.08 * y, 0.10) for x in g for y in g])
    side = np.array([(0.12 * x, -0.08, 0.10 * (y + 1) / 2) for x in g for y in g])
    box = np.r_[top, side]
    # A bottle: a 7 cm body, 20 cm tall, and its neck and cap up to 26 cm.
    bottle = np.r_[_disc(rng, 0.035, 0.20, 800), _wall(rng, 0.035, 0.0, 0.20, 2000, half=True),
                   _wall(rng, 0.013, 0.20, 0.26, 600), _disc(rng, 0.013, 0.26, 200)]
    assert _rise(noise(bowl)) > 0.5
    for flat in (lid, can, box):
        assert abs(_rise(noise(flat))) < 0.1
    assert _rise(noise(bottle)) < -0.1


def test_unseen_inside_says_nothing():
    """Only the outer wall of a cylinder seen from the side (no top, no inside): no claim."""
    rng = np.random.default_rng(0)
    front = _wall(rng, 0.05, 0.0, 0.1, 2000, half=True)
    assert np.isnan(_rise(front))
    assert np.isnan(rim_rise(np.zeros((3, 3)), np.zeros(3), np.eye(3), np.ones(3), UP, 0.0))
