"""Procedural part-labelled objects: names, resting, connectivity, sizes, graspability, pybullet."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualgrasp.geometry.primitives import Box, Cylinder, sample_surface, scene_sdf
from dualgrasp.sim.objects import (
    OBJECT_KINDS,
    build_object,
    create_multibody,
    dimension_ranges,
    get_object_pose,
    nominal_dimensions,
    object_aabb,
    part_inertia,
    shape_aabb,
)

PART_NAMES = {
    "bottle": ("body", "neck", "cap"),
    "cup": ("body", "handle"),
    "pot": ("body", "left_handle", "right_handle"),
    "lid": ("disc", "knob"),
    "bowl": ("base", "wall"),
    "vegetable": ("vegetable",),
    "fork": ("handle", "tines"),
    "broom": ("handle", "brush"),
    "drill": ("handle", "body", "chuck", "battery"),
    "tray": ("platform", "left_handle", "right_handle"),
    "stool": ("seat", "legs"),
    "can": ("body", "top"),
    "box": ("body",),
    "sponge": ("foam", "scrub"),
}
# (randomize, seed) variants every geometric test runs on.
VARIANTS = [(False, 0), (True, 0), (True, 1), (True, 2), (True, 3)]
CASES = [(k, r, s) for k in OBJECT_KINDS for r, s in VARIANTS]
IDS = [f"{k}-{'rand' if r else 'nominal'}-{s}" for k, r, s in CASES]
# The Panda opens to 0.08 m; a graspable cross-section must stay well under it.
PANDA_FIT = 0.07


def _build(kind, randomize, seed):
    return build_object(kind, np.random.default_rng(seed), randomize=randomize)


def _centre(part):
    return np.mean([s.T_object_shape[:3, 3] for s in part.shapes], axis=0)


def _touches(a, b, spacing=0.003, tol=1e-3) -> bool:
    """Some surface sample of ``a`` lies within ``tol`` of ``b`` or inside it."""
    pts, _ = sample_surface(a, spacing)
    return bool((b.sdf(pts) <= tol).any())


def test_kinds_and_unknown_kind():
    assert OBJECT_KINDS == ("bottle", "cup", "pot", "lid", "bowl", "vegetable", "fork", "broom", "drill",
                            "tray", "stool", "can", "box", "sponge")
    with pytest.raises(ValueError, match="known kinds: bottle, cup"):
        build_object("teapot", np.random.default_rng(0))
    with pytest.raises(ValueError, match="stool"):
        nominal_dimensions("chair")


@pytest.mark.parametrize("kind,randomize,seed", CASES, ids=IDS)
def test_parts_rest_on_table_and_are_connected(kind, randomize, seed):
    spec = _build(kind, randomize, seed)
    assert spec.kind == kind
    assert tuple(p.name for p in spec.parts) == PART_NAMES[kind]
    for part in spec.parts:
        assert part.shapes
        assert 0.001 < part.mass < 3.0
        assert len(part.rgba) == 4 and all(0.0 <= c <= 1.0 for c in part.rgba)

    # Resting: nothing below the table, the lowest point exactly on it.
    lo, hi = object_aabb(spec)
    assert abs(lo[2]) <= 1e-9
    prims = spec.primitives(np.eye(4))
    for part in spec.parts:
        for s in part.shapes:
            assert shape_aabb(s)[0][2] >= -1e-9
    for shapes in prims.values():
        for shape in shapes:
            pts, _ = sample_surface(shape, 0.003)
            assert pts[:, 2].min() >= -1e-9
    # Origin at the centre of the footprint.
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)

    # Every part touches another part.
    if len(prims) > 1:
        for name, shapes in prims.items():
            others = [s for n, ss in prims.items() if n != name for s in ss]
            assert any(_touches(a, b) for a in shapes for b in others), f"{kind}.{name} floats"
    # Stronger: the graph of all shapes (touching within 1 mm) is connected.
    flat = [s for ss in prims.values() for s in ss]
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in range(len(flat)):
            if j not in seen and (_touches(flat[i], flat[j]) or _touches(flat[j], flat[i])):
                seen.add(j)
                todo.append(j)
    assert len(seen) == len(flat), f"{kind}: shapes {sorted(set(range(len(flat))) - seen)} disconnected"


@pytest.mark.parametrize("kind,randomize,seed", CASES, ids=IDS)
def test_dimensions_within_ranges(kind, randomize, seed):
    spec = _build(kind, randomize, seed)
    nominal = nominal_dimensions(kind)
    for name, (lo, hi) in dimension_ranges(kind).items():
        if name not in spec.meta:  # the vegetable records only its chosen shape's dimensions
            continue
        value = spec.meta[name]
        assert lo - 1e-12 <= value <= hi + 1e-12, (name, value)
        if not randomize:
            assert value == nominal[name]
        assert lo >= 0.85 * nominal[name] - 1e-12 and hi <= 1.15 * nominal[name] + 1e-12


# Absolute sanity ranges (from the object descriptions) for key dimensions, in the meta.
ABSOLUTE = {
    "bottle": {"body_radius": (0.03, 0.04), "body_height": (0.13, 0.19), "neck_radius": (0.012, 0.018),
               "cap_radius": (0.014, 0.02)},
    "cup": {"body_radius": (0.034, 0.046), "body_height": (0.085, 0.115)},
    "pot": {"body_radius": (0.095, 0.125), "body_height": (0.10, 0.14), "handle_length": (0.06, 0.08)},
    "lid": {"disc_radius": (0.095, 0.125), "knob_radius": (0.012, 0.018)},
    "bowl": {"base_radius": (0.05, 0.07), "rim_radius": (0.07, 0.09), "height": (0.05, 0.07)},
    "fork": {"total_length": (0.16, 0.21)},
    "broom": {"handle_length": (0.13, 0.17), "brush_length": (0.085, 0.115)},
    "drill": {"body_length": (0.14, 0.18), "grip_height": (0.085, 0.115)},
    "tray": {"platform_length": (0.35, 0.45), "platform_width": (0.24, 0.32)},
    "stool": {"seat_height": (0.19, 0.25), "leg_radius": (0.012, 0.018)},
}
# From volume x density (objects.DENSITY); the fork is heavier than a ~45 g dinner fork because its
# steel tines are modelled 4 mm thick (real: ~2 mm) and its grip solid.
TOTAL_MASS = {"bottle": (0.3, 0.7), "cup": (0.2, 0.45), "pot": (1.0, 2.1), "lid": (0.25, 0.55),
              "bowl": (0.25, 0.5), "vegetable": (0.01, 0.04), "fork": (0.05, 0.10), "broom": (0.1, 0.25),
              "drill": (0.9, 1.6), "tray": (0.7, 1.3), "stool": (1.1, 2.1),
              "can": (0.25, 0.45), "box": (0.15, 0.4), "sponge": (0.01, 0.03)}


@pytest.mark.parametrize("kind,randomize,seed", CASES, ids=IDS)
def test_realistic_sizes_and_masses(kind, randomize, seed):
    spec = _build(kind, randomize, seed)
    for name, (lo, hi) in ABSOLUTE.get(kind, {}).items():
        assert lo <= spec.meta[name] <= hi, (name, spec.meta[name])
    lo, hi = TOTAL_MASS[kind]
    assert lo <= sum(p.mass for p in spec.parts) <= hi
    if kind == "vegetable":
        if spec.meta["shape"] == "sphere":
            assert 0.015 <= spec.meta["sphere_radius"] <= 0.02
        else:
            assert spec.meta["shape"] == "carrot"
            assert 0.05 <= spec.meta["carrot_length"] <= 0.07


@pytest.mark.parametrize("kind", OBJECT_KINDS)
def test_deterministic_and_seed_dependent(kind):
    def flat(spec):
        return [(s.kind, s.size, s.T_object_shape.tobytes()) for p in spec.parts for s in p.shapes], \
            [(p.rgba, p.mass) for p in spec.parts], spec.meta

    a, b = _build(kind, True, 7), _build(kind, True, 7)
    assert flat(a) == flat(b)
    assert flat(_build(kind, False, 3)) == flat(_build(kind, False, 3))
    metas = [_build(kind, True, s).meta for s in range(6)]
    assert len({repr(sorted(m.items())) for m in metas}) == 6
    # Colours are jittered only when randomising.
    assert _build(kind, True, 1).parts[0].rgba != _build(kind, True, 2).parts[0].rgba
    if kind != "vegetable":
        assert _build(kind, False, 1).parts[0].rgba == _build(kind, False, 2).parts[0].rgba


def test_vegetable_takes_both_shapes():
    shapes = {_build("vegetable", r, s).meta["shape"] for r in (False, True) for s in range(12)}
    assert shapes == {"sphere", "carrot"}


def test_overrides():
    pot = _build("pot", True, 4)
    lid = build_object("lid", np.random.default_rng(4), overrides={"disc_radius": pot.meta["body_radius"]})
    assert lid.meta["disc_radius"] == pot.meta["body_radius"]
    assert lid.part("disc").shapes[0].size[0] == pot.meta["body_radius"]
    with pytest.raises(ValueError, match="no dimension"):
        build_object("lid", np.random.default_rng(0), overrides={"radius": 0.1})


@pytest.mark.parametrize("randomize,seed", VARIANTS)
def test_part_placement(randomize, seed):
    pot = _build("pot", randomize, seed)
    R = pot.meta["body_radius"]
    assert _centre(pot.part("left_handle"))[1] > R * 0.9
    assert _centre(pot.part("right_handle"))[1] < -R * 0.9
    for name in ("left_handle", "right_handle"):
        lo, hi = shape_aabb(pot.part(name).shapes[0])
        assert hi[1] - lo[1] > 0.06 and lo[2] > pot.meta["body_height"] * 0.5 and hi[2] <= pot.meta["body_height"]

    tray = _build("tray", randomize, seed)
    plate = tray.part("platform").shapes[0]
    plo, phi = shape_aabb(plate)
    assert phi[1] - plo[1] > phi[0] - plo[0]  # long axis along y
    for name, sign in (("left_handle", 1), ("right_handle", -1)):
        bar = tray.part(name).shapes[0]
        lo, hi = shape_aabb(bar)
        if sign > 0:
            assert lo[1] > phi[1] + 0.025  # room for a finger between plate and bar
        else:
            assert hi[1] < plo[1] - 0.025
        assert lo[2] >= 0.02  # room under the bar

    cup = _build("cup", randomize, seed)
    assert _centre(cup.part("handle"))[0] > _centre(cup.part("body"))[0] + cup.meta["body_radius"]
    assert min(shape_aabb(s)[0][2] for s in cup.part("handle").shapes) > 0.0

    fork = _build("fork", randomize, seed)
    assert _centre(fork.part("tines"))[0] > _centre(fork.part("handle"))[0]
    broom = _build("broom", randomize, seed)
    assert _centre(broom.part("brush"))[0] > _centre(broom.part("handle"))[0]
    assert shape_aabb(broom.part("handle").shapes[0])[0][2] > 0.01  # above the table

    drill = _build("drill", randomize, seed)
    grip = shape_aabb(drill.part("handle").shapes[0])
    battery = shape_aabb(drill.part("battery").shapes[0])
    body = shape_aabb(drill.part("body").shapes[0])
    chuck = shape_aabb(drill.part("chuck").shapes[0])
    assert battery[0][2] == pytest.approx(0.0, abs=1e-9)
    assert grip[0][2] == pytest.approx(battery[1][2]) and grip[1][2] == pytest.approx(body[0][2])
    assert chuck[0][0] == pytest.approx(body[1][0])
    assert grip[1][2] - grip[0][2] > 0.08  # a tall enough grip for a hand


@pytest.mark.parametrize("randomize,seed", VARIANTS)
def test_bowl_is_open_and_empty_inside(randomize, seed):
    bowl = _build("bowl", randomize, seed)
    m = bowl.meta
    shapes = [s for ss in bowl.primitives(np.eye(4)).values() for s in ss]
    rng = np.random.default_rng(0)
    n = 4000
    r = 0.9 * m["inner_radius_bottom"] * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(m["base_thickness"] + 1e-3, m["height"] + 0.02, n)
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    assert scene_sdf(shapes, pts).min() > 0.0
    # The wall: flat panels tilted outward by wall_tilt, inner face (apothem) at rim_radius at the top.
    z = m["height"] - 2 * m["wall_thickness"]
    r_in = m["rim_radius"] - (m["height"] - z) * np.tan(m["wall_tilt"])
    k = np.arange(16) * 2 * np.pi / 16  # the panels' middles
    ring = np.stack([np.cos(k), np.sin(k), np.zeros(16)], 1)
    inside = ring * (r_in - 1e-3) + [0, 0, z]
    in_wall = ring * (r_in + m["wall_thickness"] / (2 * np.cos(m["wall_tilt"]))) + [0, 0, z]
    assert scene_sdf(shapes, inside).min() > 0.0
    assert scene_sdf(shapes, in_wall).max() < 0.0


@pytest.mark.parametrize("kind", OBJECT_KINDS)
def test_centre_of_mass_over_support(kind):
    """Static stability without a simulator: the centre of mass is over the convex hull of the
    table contacts, at least 5 mm inside it (a sphere rests on one point and is skipped)."""
    from scipy.spatial import ConvexHull

    for seed in range(20):
        spec = _build(kind, seed > 0, seed)
        if spec.meta.get("shape") == "sphere":
            continue
        total = sum(p.mass for p in spec.parts)
        com = sum(p.mass * part_inertia(p)[0] for p in spec.parts) / total
        contacts = []
        for shapes in spec.primitives(np.eye(4)).values():
            for shape in shapes:
                pts, _ = sample_surface(shape, 0.002)
                contacts.append(pts[pts[:, 2] < 1e-9, :2])
        hull = ConvexHull(np.concatenate(contacts))
        margin = -np.max(hull.equations[:, :2] @ com[:2] + hull.equations[:, 2])
        assert margin > 0.005, (kind, seed, margin)


# (kind, part) that a Panda hand must be able to close on.
GRASPABLE = [("bottle", "body"), ("bottle", "neck"), ("bottle", "cap"), ("cup", "handle"),
             ("pot", "left_handle"), ("pot", "right_handle"), ("lid", "knob"), ("fork", "handle"),
             ("broom", "handle"), ("drill", "handle"), ("tray", "left_handle"), ("tray", "right_handle"),
             ("can", "body")]


@pytest.mark.parametrize("randomize,seed", VARIANTS)
@pytest.mark.parametrize("kind,part", GRASPABLE)
def test_graspable_parts_fit_a_panda(kind, part, randomize, seed):
    spec = _build(kind, randomize, seed)
    for s in spec.part(part).shapes:
        if s.kind == "cylinder":
            assert 2 * s.size[0] <= PANDA_FIT
        elif s.kind == "box":
            across = sorted(s.size)[:2]  # the cross-section of a bar
            assert max(across) <= PANDA_FIT
            if kind in ("pot", "tray", "cup", "fork", "broom"):
                assert max(across) <= 0.03
        else:
            assert 2 * s.size[0] <= PANDA_FIT


@pytest.mark.parametrize("randomize,seed", VARIANTS)
def test_stool_seat_edges_graspable(randomize, seed):
    stool = _build("stool", randomize, seed)
    slo, shi = shape_aabb(stool.part("seat").shapes[0])
    assert shi[2] - slo[2] <= 0.03
    legs = [shape_aabb(s) for s in stool.part("legs").shapes]
    assert shi[1] - max(h[1] for _, h in legs) >= 0.03
    assert min(lo[1] for lo, _ in legs) - slo[1] >= 0.03
    assert shi[0] - max(h[0] for _, h in legs) >= 0.03
    assert all(lo[2] == pytest.approx(0.0, abs=1e-9) for lo, _ in legs)


def test_part_inertia_of_a_box():
    spec = _build("stool", False, 0)
    com, axes, moments = part_inertia(spec.part("seat"))
    sx, sy, sz = spec.part("seat").shapes[0].size
    np.testing.assert_allclose(com, [0, 0, spec.meta["seat_height"] - sz / 2], atol=1e-12)
    m = spec.part("seat").mass
    expected = sorted(m / 12 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2]))
    np.testing.assert_allclose(moments, expected, rtol=1e-9)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    # Exact primitives agree with the ShapeSpec kinds.
    assert isinstance(spec.primitives(np.eye(4))["seat"][0], Box)
    assert isinstance(spec.primitives(np.eye(4))["legs"][0], Cylinder)


# ----------------------------------------------------------------------------------------------
# pybullet

@pytest.fixture
def pb():
    p = pytest.importorskip("pybullet")
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    p.createMultiBody(0, plane, physicsClientId=client)
    yield p, client
    p.disconnect(client)


def _placement(yaw=0.0, xy=(0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    T[:2, 3] = xy
    return T


@pytest.mark.parametrize("randomize,seed", [(False, 0), (True, 1), (True, 2)])
@pytest.mark.parametrize("kind", OBJECT_KINDS)
def test_pybullet_object_is_stable(pb, kind, randomize, seed):
    p, client = pb
    spec = _build(kind, randomize, seed)
    T = _placement(0.6, (0.2, -0.1))
    body = create_multibody(client, spec, T)
    assert p.getNumJoints(body, physicsClientId=client) == len(spec.parts) - 1
    np.testing.assert_allclose(get_object_pose(client, body), T, atol=1e-6)
    total = sum(p.getDynamicsInfo(body, i, physicsClientId=client)[0] for i in range(-1, len(spec.parts) - 1))
    assert total == pytest.approx(sum(q.mass for q in spec.parts))
    for _ in range(240):
        p.stepSimulation(physicsClientId=client)
    T1 = get_object_pose(client, body)
    assert np.linalg.norm(T1[:3, 3] - T[:3, 3]) < 0.02
    tilt = np.degrees(np.arccos(np.clip(T1[2, 2], -1.0, 1.0)))
    assert tilt < 10.0


@pytest.mark.parametrize("kind", OBJECT_KINDS)
def test_pybullet_links_match_parts(pb, kind):
    """Each link's collision bounds match its part's exact bounds (yaw 0, so bounds are comparable)."""
    p, client = pb
    spec = _build(kind, True, 5)
    T = _placement(0.0, (0.1, 0.3))
    body = create_multibody(client, spec, T)
    for i, part in enumerate(spec.parts):
        boxes = [shape_aabb(s) for s in part.shapes]
        lo = np.min([b[0] for b in boxes], axis=0) + T[:3, 3]
        hi = np.max([b[1] for b in boxes], axis=0) + T[:3, 3]
        plo, phi = (np.array(v) for v in p.getAABB(body, i - 1, physicsClientId=client))
        assert np.all(plo <= lo + 1e-4) and np.all(phi >= hi - 1e-4), (part.name, plo, lo, phi, hi)
        assert np.all(lo - plo < 0.01) and np.all(phi - hi < 0.01), (part.name, plo, lo, phi, hi)
        rgba = [v[7] for v in p.getVisualShapeData(body, physicsClientId=client) if v[1] == i - 1]
        assert len(rgba) == 1  # one tessellated visual mesh per part
        np.testing.assert_allclose(rgba, [part.rgba], atol=1e-6)


def test_pybullet_segmentation_gives_part_index(pb):
    p, client = pb
    spec = _build("pot", True, 0)
    body = create_multibody(client, spec, _placement())
    W = H = 96
    # Straight down, image up = +x, so image right = -y: the left handle (+y) is on the left.
    view = p.computeViewMatrix([0, 0, 1.2], [0, 0, 0], [1, 0, 0], physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(30, 1.0, 0.1, 2.0, physicsClientId=client)
    _, _, _, _, seg = p.getCameraImage(W, H, view, proj, renderer=p.ER_TINY_RENDERER,
                                       flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=client)
    seg = np.asarray(seg).reshape(H, W)
    mine = (seg >= 0) & ((seg & ((1 << 24) - 1)) == body)
    part_index = np.where(mine, seg >> 24, -1)  # (link + 1) = part index
    assert set(np.unique(part_index[mine])) == {0, 1, 2}
    cols = np.nonzero(part_index == 1)[1], np.nonzero(part_index == 2)[1]
    assert spec.parts[1].name == "left_handle" and cols[0].mean() < W / 2 < cols[1].mean()
