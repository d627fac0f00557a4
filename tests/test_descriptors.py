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


# ---- side handle -------------------------------------------------------------------------------

from dualgrasp.geometry.descriptors import HANDLE_GAP, side_handle  # noqa: E402


def _handle_share(points: np.ndarray) -> float:
    center, axes, _ = oriented_box(points, up=UP)
    return side_handle(points, center, axes, UP, 0.0)


def _bar(rng, a, b, half, n):
    """Points on the surface of a square bar (side 2 * half) from a to b (3,)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = rng.uniform(0, 1, n)
    d = (b - a) / np.linalg.norm(b - a)
    e1 = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    s = rng.uniform(-half, half, n)
    side = rng.integers(0, 4, n)
    off = np.where(side[:, None] < 2, np.where(side[:, None] == 0, 1, -1) * half * e1 + s[:, None] * e2,
                   np.where(side[:, None] == 2, 1, -1) * half * e2 + s[:, None] * e1)
    return a + t[:, None] * (b - a) + off


def test_side_handle_on_mugs_cans_and_shapes_that_are_not_round():
    """Proportions the simulator does not make: a 10 cm mug with a loop handle 2.5 cm off its body,
    seen all round and from one side only (the handle towards the camera); a soda can and a tall
    glass (no handle) seen from one side; a box and a lying brush-like bar are not round: no claim."""
    rng = np.random.default_rng(5)
    noise = lambda p: p + rng.normal(0, 0.0015, p.shape)  # noqa: E731 - the sensor's millimetres
    R, H = 0.05, 0.095
    body = np.r_[_wall(rng, R, 0.0, H, 3000), _disc(rng, R, H, 900)]
    # The loop: out from the body at two heights, a vertical bar 2.5 cm + its half-side out.
    x0, x1 = R - 0.003, R + 0.03
    loop = np.r_[_bar(rng, (x0, 0, 0.07), (x1, 0, 0.07), 0.005, 250), _bar(rng, (x0, 0, 0.025), (x1, 0, 0.025), 0.005, 250),
                 _bar(rng, (x1, 0, 0.025), (x1, 0, 0.07), 0.005, 300)]
    mug = np.r_[body, loop]
    front = np.r_[_wall(rng, R, 0.0, H, 1800, half=True), _disc(rng, R, H, 900), loop[loop[:, 1] > -0.002]]
    assert _handle_share(noise(mug)) > 0.05
    assert _handle_share(noise(front)) > 0.05
    can = np.r_[_wall(rng, 0.033, 0.0, 0.12, 2000, half=True), _disc(rng, 0.033, 0.12, 600)]
    glass = np.r_[_wall(rng, 0.04, 0.0, 0.15, 2500, half=True), _wall(rng, 0.036, 0.01, 0.15, 1200, half=True)]
    for plain in (can, glass):
        assert _handle_share(noise(plain)) < 0.01
    g = np.linspace(-1, 1, 40)
    box = np.r_[np.array([(0.12 * x, 0.08 * y, 0.10) for x in g for y in g]),
                np.array([(0.12 * x, -0.08, 0.10 * (y + 1) / 2) for x in g for y in g]),
                np.array([(0.12, 0.08 * x, 0.10 * (y + 1) / 2) for x in g for y in g])]
    brush = _bar(rng, (-0.12, 0, 0.02), (0.12, 0, 0.02), 0.02, 3000)
    wall = np.array([(0.12 * x, 0.0, 0.06 * (y + 1)) for x in g for y in g])  # one flat side
    for not_round in (box, brush, wall):
        assert np.isnan(_handle_share(noise(not_round)))
    assert np.isnan(side_handle(np.zeros((5, 3)), np.zeros(3), np.eye(3), UP, 0.0))
    assert HANDLE_GAP >= 0.01  # a finger's room, not the sensor's noise


# ---- grip waist --------------------------------------------------------------------------------

from dualgrasp.geometry.descriptors import grip_waist  # noqa: E402


def _waist(points: np.ndarray) -> float:
    center, axes, _ = oriented_box(points, up=UP)
    return grip_waist(points, center, axes, UP, 0.0)


def _block(rng, lo, hi, n, bottom=False):
    """Points on the faces of the axis-aligned box from ``lo`` to ``hi`` (3,), its bottom face only if
    ``bottom`` (standing on the table, the bottom is not seen), about evenly by area."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    faces = [(a, side) for a in range(3) for side in (0, 1) if bottom or not (a == 2 and side == 0)]
    area = np.array([np.prod(np.delete(size, a)) for a, _ in faces])
    pick = rng.choice(len(faces), size=n, p=area / area.sum())
    pts = lo + rng.uniform(0, 1, (n, 3)) * size
    for k, (a, side) in enumerate(faces):
        pts[pick == k, a] = hi[a] if side else lo[a]
    return pts


def test_grip_waist_on_drills_and_prisms():
    """Proportions the simulator does not make: a corded drill (a 26 cm body over a 5 cm grip that
    stands on the table, no battery), a compact drill (a 13 cm body, a 5.5 cm grip, a battery base
    wider than the grip) and one with a small vegetable-sized lump merged at its foot read a waist
    well under half; a box, a can, a mug with its loop handle and a bottle read about 1 (their
    profile is about as long at every level); too few points say nothing."""
    rng = np.random.default_rng(11)
    noise = lambda p: p + rng.normal(0, 0.0015, p.shape)  # noqa: E731 - the sensor's millimetres
    corded = np.r_[_block(rng, (-0.13, -0.035, 0.15), (0.13, 0.035, 0.23), 4000),
                   _block(rng, (-0.11, -0.02, 0.0), (-0.06, 0.02, 0.15), 2000)]
    compact = np.r_[_block(rng, (-0.05, -0.025, 0.13), (0.08, 0.025, 0.19), 2500),
                    _block(rng, (-0.05, -0.015, 0.035), (0.005, 0.015, 0.13), 1500),
                    _block(rng, (-0.06, -0.03, 0.0), (0.03, 0.03, 0.035), 1000)]
    lump = np.r_[compact, _block(rng, (0.02, 0.03, 0.0), (0.08, 0.05, 0.025), 300)]
    for drill in (corded, compact, lump):
        assert _waist(noise(drill)) < 0.5
    box = _block(rng, (-0.06, -0.045, 0.0), (0.06, 0.045, 0.14), 4000)
    can = np.r_[_wall(rng, 0.033, 0.0, 0.12, 2000, half=True), _disc(rng, 0.033, 0.12, 600)]
    R, H = 0.05, 0.095
    loop = np.r_[_bar(rng, (R - 0.003, 0, 0.07), (R + 0.03, 0, 0.07), 0.005, 250),
                 _bar(rng, (R - 0.003, 0, 0.025), (R + 0.03, 0, 0.025), 0.005, 250),
                 _bar(rng, (R + 0.03, 0, 0.025), (R + 0.03, 0, 0.07), 0.005, 300)]
    mug = np.r_[_wall(rng, R, 0.0, H, 3000), _disc(rng, R, H, 900), loop]
    bottle = np.r_[_disc(rng, 0.035, 0.20, 800), _wall(rng, 0.035, 0.0, 0.20, 2000, half=True),
                   _wall(rng, 0.013, 0.20, 0.26, 600), _disc(rng, 0.013, 0.26, 200)]
    for prism in (box, can, mug, bottle):
        assert _waist(noise(prism)) > 0.8
    assert np.isnan(grip_waist(np.zeros((5, 3)), np.zeros(3), np.eye(3), UP, 0.0))


# ---- size box ----------------------------------------------------------------------------------

from dualgrasp.geometry.descriptors import SIZE_TRIM, size_extent  # noqa: E402


def test_size_box_leaves_out_a_neighbours_stray_points_and_keeps_handles():
    """A 9 cm jar, 18 cm tall (proportions the simulator does not make), with 1 % of its points a
    neighbour's edge band reaching 8 cm out: the full box is 17 cm long, the size box the jar's
    9 cm. A roasting pan 30 x 20 cm with two 4 cm handles at its ends (each 4 % of its points)
    loses a quarter of each handle (1 % of its points of 4 %), 2 cm of its 38 cm, not the handles;
    the height is never trimmed."""
    rng = np.random.default_rng(5)
    jar = np.r_[_wall(rng, 0.045, 0.0, 0.18, 3000), _disc(rng, 0.045, 0.18, 1000)]
    stray = np.c_[rng.uniform(0.045, 0.125, 40), rng.normal(0, 0.004, 40), rng.uniform(0.0, 0.02, 40)]
    pts = np.r_[jar, stray]
    assert len(stray) / len(pts) < SIZE_TRIM
    center, axes, extent = oriented_box(pts, up=UP)
    assert extent[0] > 0.16
    sized = size_extent(pts, center, axes, extent)
    assert abs(sized[0] - 0.09) < 0.005 and abs(sized[1] - 0.09) < 0.005
    assert sized[2] == extent[2]
    body = np.c_[rng.uniform(-0.15, 0.15, 6000), rng.uniform(-0.10, 0.10, 6000), rng.uniform(0.0, 0.07, 6000)]
    handle = lambda sign: np.c_[sign * rng.uniform(0.15, 0.19, 260), rng.uniform(-0.03, 0.03, 260),  # noqa: E731
                                rng.uniform(0.05, 0.07, 260)]
    pan = np.r_[body, handle(1.0), handle(-1.0)]
    center, axes, extent = oriented_box(pan, up=UP)
    sized = size_extent(pan, center, axes, extent)
    assert abs(extent[0] - 0.38) < 0.005
    share = 260 / len(pan)
    assert extent[0] - sized[0] < 2 * 0.04 * SIZE_TRIM / share + 0.005
    assert sized[0] > 0.30 + 0.04  # the handles still count
    assert np.all(sized <= extent + 1e-12) and sized[2] == extent[2]
