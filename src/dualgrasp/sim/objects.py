"""Procedural part-labelled objects built from exact primitives.

:func:`build_object` makes one :class:`~dualgrasp.sim.parts.ObjectSpec` of a supported kind
(:data:`OBJECT_KINDS`) with realistic sizes (metres) and masses (kg) from their volume and a stated density (:data:`DENSITY`). With ``randomize=True``
every dimension is drawn uniformly around its nominal value (usually +-12 %, see
:func:`dimension_ranges`) and every part colour is jittered; with ``randomize=False`` the
nominal dimensions and default colours are used. Either way the result is a pure function
of the generator's state.

Object frame (as in :mod:`dualgrasp.sim.parts`): z up, the lowest point of the object at
z = 0 (it rests on the table), the origin at the centre of the xy bounding box of the whole
object (handles included), x along the object's main axis. Every builder makes its shapes in a
convenient local frame and :func:`_recentre` then shifts them into this frame.

Per kind (part names are the benchmark's ground truth; nominal sizes in metres):

- ``bottle``: ``body`` (cylinder r 0.0325, h 0.16), ``neck`` (r 0.015, h 0.04), ``cap``
  (neck radius + 0.002, h 0.02). Upright. The body radius only varies +-7.5 % so that its
  diameter stays under 0.07 m (the Panda opens 0.08 m).
- ``cup``: ``body`` (r 0.04, h 0.10) and ``handle``: a C of three 0.012 m square bars on +x
  (reach 0.035 from the body, 0.07 tall), its arms sunk 4 mm into the body.
- ``pot``: ``body`` (r 0.11, h 0.12), ``left_handle`` (+y) and ``right_handle`` (-y): bars
  0.07 out of the body x 0.025 wide (x) x 0.015 thick (z) at 0.75 of the body height.
- ``lid``: ``disc`` (r 0.11, h 0.01) and ``knob`` (r 0.015, h 0.025). Its frame origin is at
  the bottom of the disc, so it sits on a pot of height h at ``z = h`` (pass
  ``overrides={"disc_radius": pot.meta["body_radius"]}`` to match a pot).
- ``bowl``: ``base`` (r 0.06, h 0.01) and ``wall``: 16 flat panels 0.006 thick, tilted
  outward from the base edge to an inner rim radius of 0.08 at a height of 0.06. Empty inside.
- ``vegetable``: one part ``vegetable``, a sphere (r 0.0175) or a carrot-like box
  (0.06 x 0.02 x 0.02), chosen by the rng in both modes (``meta["shape"]``).
- ``fork``: lying flat along x: ``handle`` (a moulded grip, 0.12 x 0.02 x 0.018) and ``tines`` at +x (a root
  plate and four 4 mm tines, 0.06 x 0.025 x 0.004 overall).
- ``broom``: a hand brush lying on its bristles: ``brush`` (0.10 x 0.06 x 0.04) at +x and
  ``handle`` (0.15 x 0.025 x 0.022 out of the brush, sunk 0.02 into it) sticking out to -x,
  flush with the top of the brush, so it is about 0.018 above the table.
- ``drill``: standing on its battery: ``handle`` (grip 0.04 x 0.03 x 0.10), ``body``
  (0.16 x 0.05 x 0.06 along x on top of the grip), ``chuck`` (cylinder r 0.012, 0.04 long
  along +x at the front of the body), ``battery`` (0.08 x 0.06 x 0.03 under the grip).
- ``tray``: long axis along y (handles at the ends, ``left_handle`` on +y, ``right_handle`` on
  -y): ``platform`` (plate 0.28 x 0.40 x 0.015 with a 0.012 rim, on four 0.03 feet) and loop
  handles: a 0.02 square bar 0.12 long, 0.035 beyond the plate end, on two arms, at plate
  height (0.0275 clearance under the bar).
- ``stool``: ``seat`` (0.32 x 0.26 x 0.025, top at 0.22) and ``legs`` (four cylinders
  r 0.015), inset so the seat overhangs the legs by 0.045.

Kinds that no task names, made for clutter (distractors, :mod:`dualgrasp.sim.layout`):

- ``can``: a drinks can standing upright: ``body`` (cylinder r 0.033, h 0.11) and ``top``
  (a 0.008 high cylinder of r - 0.004 on it: the narrowed neck of a real can).
- ``box``: a small carton standing on end: ``body`` (0.10 x 0.06 x 0.14).
- ``sponge``: a kitchen sponge lying flat: ``foam`` (0.10 x 0.07 x 0.022) and ``scrub``
  (the same footprint, 0.008 thick, on top).

:func:`create_multibody` builds a spec as a pybullet multibody (one link per part) and
:func:`get_object_pose` reads its object frame back.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from dualgrasp.sim.parts import ObjectSpec, PartSpec, ShapeSpec

__all__ = [
    "OBJECT_KINDS",
    "build_object",
    "nominal_dimensions",
    "dimension_ranges",
    "shape_aabb",
    "object_aabb",
    "shape_volume",
    "DENSITY",
    "part_density",
    "part_inertia",
    "create_multibody",
    "get_object_pose",
]

logger = logging.getLogger(__name__)

#: The supported object kinds, in a fixed order.
OBJECT_KINDS: tuple[str, ...] = (
    "bottle", "cup", "pot", "lid", "bowl", "vegetable", "fork", "broom", "drill", "tray", "stool",
    "can", "box", "sponge",
)

#: Relative half-range of the uniform draw around a nominal dimension, unless stated.
_REL = 0.12
#: Half-range of the per-channel colour jitter.
_COLOR_JITTER = 0.06

# Per kind: dimension name -> (nominal, relative half-range). Drawn in this order.
_DIMS: dict[str, dict[str, tuple[float, float]]] = {
    "bottle": {
        "body_radius": (0.0325, 0.075),   # diameter <= 0.07: graspable by a Panda
        "body_height": (0.16, _REL),
        "neck_radius": (0.015, 0.10),
        "neck_height": (0.04, _REL),
        "cap_lip": (0.002, 0.15),         # cap radius = neck radius + lip
        "cap_height": (0.02, _REL),
    },
    "cup": {
        "body_radius": (0.04, _REL),
        "body_height": (0.10, _REL),
        "handle_bar": (0.012, 0.10),
        "handle_reach": (0.035, _REL),
        "handle_height": (0.07, _REL),
    },
    "pot": {
        "body_radius": (0.11, _REL),
        "body_height": (0.12, _REL),
        "handle_length": (0.07, _REL),
        "handle_width": (0.025, _REL),
        "handle_thickness": (0.015, _REL),
        "handle_height_ratio": (0.75, 0.08),
    },
    "lid": {
        "disc_radius": (0.11, _REL),
        "disc_thickness": (0.01, _REL),
        "knob_radius": (0.015, _REL),
        "knob_height": (0.025, _REL),
    },
    "bowl": {
        "base_radius": (0.06, _REL),
        "base_thickness": (0.01, _REL),
        "rim_radius": (0.08, _REL),
        "height": (0.06, _REL),
        "wall_thickness": (0.006, 0.10),
    },
    "vegetable": {
        "sphere_radius": (0.0175, 0.14),
        "carrot_length": (0.06, _REL),
        "carrot_width": (0.02, _REL),
    },
    "fork": {
        "handle_length": (0.12, _REL),
        # A kitchen fork with a moulded grip: a flat 6 mm handle would sink into the table
        # plane for any depth camera (and for the support-plane removal).
        "handle_width": (0.02, _REL),
        "handle_thickness": (0.018, 0.10),
        "tines_length": (0.06, _REL),
        "tines_width": (0.025, _REL),
        "tines_thickness": (0.004, 0.10),
    },
    "broom": {
        "handle_length": (0.15, _REL),
        "handle_width": (0.025, _REL),
        "handle_height": (0.022, _REL),
        "brush_length": (0.10, _REL),
        "brush_width": (0.06, _REL),
        "brush_height": (0.04, _REL),
    },
    "drill": {
        "grip_length": (0.04, _REL),
        "grip_width": (0.03, _REL),
        "grip_height": (0.10, _REL),
        "body_length": (0.16, _REL),
        "body_width": (0.05, _REL),
        "body_height": (0.06, _REL),
        "chuck_radius": (0.012, _REL),
        "chuck_length": (0.04, _REL),
        "battery_length": (0.08, _REL),
        "battery_width": (0.06, _REL),
        "battery_height": (0.03, _REL),
    },
    "tray": {
        "platform_width": (0.28, _REL),       # along x
        "platform_length": (0.40, _REL),      # along y, the long axis
        "platform_thickness": (0.015, _REL),
        "clearance": (0.03, _REL),            # foot height: plate bottom above the table
        "foot_size": (0.03, _REL),
        "rim_height": (0.012, _REL),
        "rim_thickness": (0.008, _REL),
        "handle_length": (0.12, _REL),
        "handle_bar": (0.02, _REL),
        "handle_gap": (0.035, _REL),
    },
    "stool": {
        "seat_length": (0.32, _REL),
        "seat_width": (0.26, _REL),
        "seat_thickness": (0.025, 0.10),      # <= 0.0275: the seat edge is graspable
        "seat_height": (0.22, _REL),
        "leg_radius": (0.015, _REL),
        "overhang": (0.045, _REL),            # seat edge beyond the legs, >= 0.0396
    },
    "can": {
        "body_radius": (0.033, 0.06),         # a 330 ml can: 66 mm across, graspable
        "body_height": (0.11, _REL),
        "top_height": (0.008, _REL),
    },
    "box": {
        "length": (0.10, _REL),
        "width": (0.06, _REL),                # <= 0.067: graspable across its narrow side
        "height": (0.14, _REL),
    },
    "sponge": {
        "length": (0.10, _REL),
        "width": (0.07, _REL),
        "foam_height": (0.022, _REL),
        "scrub_height": (0.008, _REL),
    },
}

# Per kind: part name -> default rgba, in part order (first = base link).
_PARTS: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "bottle": {"body": (0.25, 0.55, 0.85, 1.0), "neck": (0.30, 0.60, 0.88, 1.0),
               "cap": (0.90, 0.15, 0.15, 1.0)},
    "cup": {"body": (0.92, 0.90, 0.85, 1.0), "handle": (0.88, 0.86, 0.80, 1.0)},
    "pot": {"body": (0.65, 0.66, 0.70, 1.0), "left_handle": (0.12, 0.12, 0.12, 1.0),
            "right_handle": (0.12, 0.12, 0.12, 1.0)},
    "lid": {"disc": (0.70, 0.72, 0.75, 1.0), "knob": (0.12, 0.12, 0.12, 1.0)},
    "bowl": {"base": (0.95, 0.75, 0.30, 1.0), "wall": (0.95, 0.75, 0.30, 1.0)},
    "vegetable": {"vegetable": (0.85, 0.12, 0.08, 1.0)},
    "fork": {"handle": (0.80, 0.80, 0.82, 1.0), "tines": (0.80, 0.80, 0.82, 1.0)},
    "broom": {"handle": (0.20, 0.50, 0.20, 1.0), "brush": (0.55, 0.40, 0.25, 1.0)},
    "drill": {"handle": (0.15, 0.15, 0.15, 1.0), "body": (0.95, 0.60, 0.10, 1.0),
              "chuck": (0.30, 0.30, 0.30, 1.0), "battery": (0.15, 0.15, 0.15, 1.0)},
    "tray": {"platform": (0.60, 0.40, 0.25, 1.0), "left_handle": (0.55, 0.36, 0.22, 1.0),
             "right_handle": (0.55, 0.36, 0.22, 1.0)},
    "stool": {"seat": (0.85, 0.85, 0.80, 1.0), "legs": (0.30, 0.30, 0.35, 1.0)},
    "can": {"body": (0.80, 0.10, 0.15, 1.0), "top": (0.75, 0.75, 0.78, 1.0)},
    "box": {"body": (0.35, 0.45, 0.80, 1.0)},
    "sponge": {"foam": (0.95, 0.85, 0.25, 1.0), "scrub": (0.15, 0.55, 0.25, 1.0)},
}
# The carrot-shaped vegetable's colour (the sphere uses _PARTS["vegetable"]).
_CARROT = (0.95, 0.50, 0.10, 1.0)

_BOWL_PANELS = 16
_FORK_TINES = 4

# Rotation taking a shape's local z axis (a cylinder's axis) to the object's +x.
_R_Z_TO_X = Rotation.from_euler("y", 90.0, degrees=True).as_matrix()


def _check_kind(kind: str) -> None:
    if kind not in _DIMS:
        raise ValueError(f"unknown object kind {kind!r}; known kinds: {', '.join(OBJECT_KINDS)}")


#: Effective density (kg/m^3) of each kind's parts: a part's mass is this times the volume of its
#: primitives (overlaps counted twice). The primitives are solid where most real objects are hollow
#: or filled, so the density is the real object's mass over its solid envelope, from the material and
#: how much of the envelope it fills; the reasoning per kind is in docs/simulation.md ("Masses").
#: A kind maps to one density, or to one per part where the parts are of different materials.
DENSITY: dict[str, float | dict[str, float]] = {
    # a PET bottle of water, ~80 % full (water 1000, PET walls negligible); a hollow 2-3 g PP cap
    "bottle": {"body": 800.0, "neck": 800.0, "cap": 150.0},
    # a stoneware mug (2300) whose ~5 mm walls and base fill ~1/4 of its envelope; a solid handle
    "cup": {"body": 600.0, "handle": 2300.0},
    # a stainless pot (7900) with ~1 mm walls: ~4 % of its envelope; solid phenolic handles (1300)
    "pot": {"body": 300.0, "left_handle": 1300.0, "right_handle": 1300.0},
    # a glass lid (2500) about 4 mm thick, modelled as a 10 mm disc; a solid phenolic knob
    "lid": {"disc": 1000.0, "knob": 1300.0},
    "bowl": 1100.0,     # the modelled base and wall are a melamine/PP bowl's own thickness (0.9-1.5)
    "vegetable": 1000.0,  # a tomato or carrot: mostly water
    "fork": {"handle": 1000.0, "tines": 7900.0},  # a solid moulded grip (PP/ABS 0.9-1.05); steel tines
    # a hand brush: a wooden block (beech 700) with bristles; a hollow moulded PP handle (900) with
    # ~2 mm walls, a third of its section
    "broom": {"handle": 300.0, "brush": 600.0},
    # a cordless drill: motor, gears and battery, 1.2-2 kg in ~0.8 l; a keyless chuck (steel jaws in
    # a plastic sleeve, 0.1-0.15 kg)
    "drill": {"handle": 1600.0, "body": 1600.0, "chuck": 6000.0, "battery": 1600.0},
    "tray": 450.0,      # a wooden tray (600-700) whose plate is modelled 15 mm where real ones are ~10 mm
    "stool": 600.0,     # solid wood: pine 500, beech 700
    "can": 900.0,       # a full 330 ml drinks can: 0.35 kg in its ~0.39 l envelope
    "box": 300.0,       # a carton of dry goods (cereal, pasta): 0.2-0.4
    "sponge": 80.0,     # polyurethane foam (20-100) with a denser scrub pad
}


def part_density(kind: str, part: str) -> float:
    """The effective density (kg/m^3) :func:`build_object` gives ``kind``'s ``part``."""
    _check_kind(kind)
    d = DENSITY[kind]
    return float(d[part] if isinstance(d, dict) else d)



def nominal_dimensions(kind: str) -> dict[str, float]:
    """The nominal (mean) value of every randomised dimension of ``kind``, metres (or a ratio)."""
    _check_kind(kind)
    return {k: v for k, (v, _) in _DIMS[kind].items()}


def dimension_ranges(kind: str) -> dict[str, tuple[float, float]]:
    """The (low, high) range each dimension of ``kind`` is drawn from with ``randomize=True``."""
    _check_kind(kind)
    return {k: (v * (1 - r), v * (1 + r)) for k, (v, r) in _DIMS[kind].items()}


# ----------------------------------------------------------------------------------------------
# Shapes

def _pose(center, R: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = center
    return T


def _box(size, center, R=None) -> ShapeSpec:
    return ShapeSpec("box", tuple(float(s) for s in size), _pose(center, R))


def _cyl(radius, height, center, R=None) -> ShapeSpec:
    return ShapeSpec("cylinder", (float(radius), float(height)), _pose(center, R))


def _sphere(radius, center) -> ShapeSpec:
    return ShapeSpec("sphere", (float(radius),), _pose(center))


def shape_aabb(shape: ShapeSpec) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds (low (3,), high (3,)) of a shape in the object frame."""
    R, c = shape.T_object_shape[:3, :3], shape.T_object_shape[:3, 3]
    if shape.kind == "box":
        half = np.abs(R) @ (np.asarray(shape.size, dtype=float) / 2)
    elif shape.kind == "cylinder":
        r, h = shape.size
        a = R[:, 2]
        half = np.abs(a) * h / 2 + r * np.sqrt(np.clip(1.0 - a**2, 0.0, 1.0))
    elif shape.kind == "sphere":
        half = np.full(3, shape.size[0])
    else:
        raise ValueError(f"unknown shape kind {shape.kind!r}")
    return c - half, c + half


def object_aabb(spec: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds (low (3,), high (3,)) of the whole object in its frame."""
    boxes = [shape_aabb(s) for p in spec.parts for s in p.shapes]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def shape_volume(shape: ShapeSpec) -> float:
    """Volume of one shape, m^3."""
    if shape.kind == "box":
        return float(np.prod(shape.size))
    if shape.kind == "cylinder":
        return float(np.pi * shape.size[0] ** 2 * shape.size[1])
    if shape.kind == "sphere":
        return float(4.0 / 3.0 * np.pi * shape.size[0] ** 3)
    raise ValueError(f"unknown shape kind {shape.kind!r}")


def _local_inertia(shape: ShapeSpec, mass: float) -> np.ndarray:
    """(3, 3) inertia tensor of a solid shape about its centre, in its own axes."""
    if shape.kind == "box":
        a, b, c = shape.size
        return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    if shape.kind == "cylinder":
        r, h = shape.size
        t = mass * (3 * r * r + h * h) / 12.0
        return np.diag([t, t, mass * r * r / 2.0])
    if shape.kind == "sphere":
        return np.eye(3) * 0.4 * mass * shape.size[0] ** 2
    raise ValueError(f"unknown shape kind {shape.kind!r}")


def part_inertia(part: PartSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre of mass (3,), principal axes R (3, 3) (columns, det +1) and principal moments (3,)
    of a part, object frame, taking its mass spread uniformly over its shapes' volume
    (overlaps counted twice)."""
    vols = np.array([shape_volume(s) for s in part.shapes])
    masses = part.mass * vols / vols.sum()
    centres = np.array([s.T_object_shape[:3, 3] for s in part.shapes])
    com = masses @ centres / part.mass
    inertia = np.zeros((3, 3))
    for s, m, c in zip(part.shapes, masses, centres):
        R = s.T_object_shape[:3, :3]
        d = c - com
        inertia += R @ _local_inertia(s, m) @ R.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return com, axes, np.maximum(moments, 1e-12)


# ----------------------------------------------------------------------------------------------
# Builders: each takes the dimensions and returns ({part name: [ShapeSpec]}, extra meta),
# in any frame; _recentre puts the result in the object frame.

Parts = dict[str, list[ShapeSpec]]


def _bottle(d: dict) -> tuple[Parts, dict]:
    R, H = d["body_radius"], d["body_height"]
    rn, hn = d["neck_radius"], d["neck_height"]
    rc, hc = rn + d["cap_lip"], d["cap_height"]
    parts = {
        "body": [_cyl(R, H, (0, 0, H / 2))],
        "neck": [_cyl(rn, hn, (0, 0, H + hn / 2))],
        "cap": [_cyl(rc, hc, (0, 0, H + hn + hc / 2))],
    }
    return parts, {"cap_radius": rc, "total_height": H + hn + hc}


def _cup(d: dict) -> tuple[Parts, dict]:
    R, H = d["body_radius"], d["body_height"]
    bar, reach = d["handle_bar"], d["handle_reach"]
    hh = min(d["handle_height"], 0.85 * H)
    embed = 0.004  # the arms are sunk into the body
    zc = H / 2
    arm_len = reach + embed
    arm_x = R - embed + arm_len / 2
    handle = [
        _box((arm_len, bar, bar), (arm_x, 0, zc + hh / 2 - bar / 2)),
        _box((arm_len, bar, bar), (arm_x, 0, zc - hh / 2 + bar / 2)),
        _box((bar, bar, hh - 2 * bar), (R + reach - bar / 2, 0, zc)),
    ]
    return {"body": [_cyl(R, H, (0, 0, H / 2))], "handle": handle}, {"handle_height_used": hh}


def _pot(d: dict) -> tuple[Parts, dict]:
    R, H = d["body_radius"], d["body_height"]
    L, w, t = d["handle_length"], d["handle_width"], d["handle_thickness"]
    zc = d["handle_height_ratio"] * H
    embed = 0.006
    y = R - embed + (L + embed) / 2
    size = (w, L + embed, t)
    parts = {
        "body": [_cyl(R, H, (0, 0, H / 2))],
        "left_handle": [_box(size, (0, y, zc))],
        "right_handle": [_box(size, (0, -y, zc))],
    }
    return parts, {"handle_z": zc}


def _lid(d: dict) -> tuple[Parts, dict]:
    R, t = d["disc_radius"], d["disc_thickness"]
    rk, hk = d["knob_radius"], d["knob_height"]
    parts = {"disc": [_cyl(R, t, (0, 0, t / 2))], "knob": [_cyl(rk, hk, (0, 0, t + hk / 2))]}
    return parts, {"total_height": t + hk}


def _bowl(d: dict) -> tuple[Parts, dict]:
    """Flat panels tilted outward by ``a``; in the radial plane (u, z) each panel's outer bottom
    edge is on the table and its inner face runs from just inside the base's edge (apothem
    ``R_base - overlap``) up to the rim (inner apothem ``R_rim`` at z = ``height``)."""
    Rb, tb = d["base_radius"], d["base_thickness"]
    Rr, H, t = d["rim_radius"], d["height"], d["wall_thickness"]
    overlap = 0.003  # inner bottom edge inside the base, so the 16-gon closes over the base disc
    D = Rr - Rb + overlap
    a = np.arctan2(D, H)
    for _ in range(50):  # L sin a = D, L cos a + t sin a = H
        a = np.arctan2(D, H - t * np.sin(a))
    L = D / np.sin(a)
    u_ob = Rb - overlap + t * np.cos(a)  # outer bottom edge, z = 0
    d_dir = np.array([np.sin(a), np.cos(a)])      # along the panel, (u, z)
    n_in = np.array([-np.cos(a), np.sin(a)])      # inner face normal, (u, z)
    u_c, z_c = np.array([u_ob, 0.0]) + L / 2 * d_dir + t / 2 * n_in
    u_outer_top = u_ob + L * np.sin(a)
    width = 2 * u_outer_top * np.tan(np.pi / _BOWL_PANELS) * 1.02  # closes the ring everywhere
    R_tilt = Rotation.from_euler("y", a).as_matrix()
    wall = []
    for k in range(_BOWL_PANELS):
        phi = 2 * np.pi * k / _BOWL_PANELS
        Rz = Rotation.from_euler("z", phi).as_matrix()
        wall.append(_box((t, width, L), (u_c * np.cos(phi), u_c * np.sin(phi), z_c), Rz @ R_tilt))
    parts = {"base": [_cyl(Rb, tb, (0, 0, tb / 2))], "wall": wall}
    return parts, {"wall_tilt": float(a), "inner_radius_bottom": Rb - overlap, "outer_radius": u_outer_top}


def _vegetable(d: dict, shape: str) -> tuple[Parts, dict]:
    if shape == "sphere":
        r = d["sphere_radius"]
        return {"vegetable": [_sphere(r, (0, 0, r))]}, {"shape": "sphere", "sphere_radius": r}
    L, w = d["carrot_length"], d["carrot_width"]
    return ({"vegetable": [_box((L, w, w), (0, 0, w / 2))]},
            {"shape": "carrot", "carrot_length": L, "carrot_width": w})


def _fork(d: dict) -> tuple[Parts, dict]:
    Lh, wh, th = d["handle_length"], d["handle_width"], d["handle_thickness"]
    Lt, wt, tt = d["tines_length"], d["tines_width"], d["tines_thickness"]
    root = 0.25 * Lt
    n = _FORK_TINES
    tine_w = wt / (n + 0.75 * (n - 1))  # gaps of 0.75 tine width
    gap = 0.75 * tine_w
    tines = [_box((root, wt, tt), (Lh + root / 2, 0, tt / 2))]
    for k in range(n):
        y = -wt / 2 + tine_w / 2 + k * (tine_w + gap)
        tines.append(_box((Lt - root, tine_w, tt), (Lh + root + (Lt - root) / 2, y, tt / 2)))
    parts = {"handle": [_box((Lh, wh, th), (Lh / 2, 0, th / 2))], "tines": tines}
    return parts, {"tine_width": tine_w, "total_length": Lh + Lt}


def _broom(d: dict) -> tuple[Parts, dict]:
    Lh, wh, hh = d["handle_length"], d["handle_width"], d["handle_height"]
    Lb, wb, hb = d["brush_length"], d["brush_width"], d["brush_height"]
    zh = hb - hh / 2  # flush with the top of the brush: it is cantilevered above the table
    # The handle is sunk into the brush (as real ones are); with its light mass this keeps the
    # centre of mass over the brush, so the brush does not tip back onto the handle's end.
    sunk = 0.2 * Lb
    parts = {"handle": [_box((Lh + sunk, wh, hh), (-(Lh - sunk) / 2, 0, zh))],
             "brush": [_box((Lb, wb, hb), (Lb / 2, 0, hb / 2))]}
    return parts, {"handle_clearance": hb - hh, "total_length": Lh + Lb}


def _drill(d: dict) -> tuple[Parts, dict]:
    gl, gw, gh = d["grip_length"], d["grip_width"], d["grip_height"]
    bl, bw, bh = d["body_length"], d["body_width"], d["body_height"]
    rc, lc = d["chuck_radius"], d["chuck_length"]
    pl, pw, ph = d["battery_length"], d["battery_width"], d["battery_height"]
    x_battery = 0.125 * pl  # the battery reaches a little forward of the grip
    x_body = 0.1875 * bl    # the grip sits behind the middle of the body
    z_body = ph + gh + bh / 2
    parts = {
        "handle": [_box((gl, gw, gh), (0, 0, ph + gh / 2))],
        "body": [_box((bl, bw, bh), (x_body, 0, z_body))],
        "chuck": [_cyl(rc, lc, (x_body + bl / 2 + lc / 2, 0, z_body), _R_Z_TO_X)],
        "battery": [_box((pl, pw, ph), (x_battery, 0, ph / 2))],
    }
    return parts, {"grip_bottom": ph, "grip_top": ph + gh}


def _tray(d: dict) -> tuple[Parts, dict]:
    W, L, tp = d["platform_width"], d["platform_length"], d["platform_thickness"]
    c, f = d["clearance"], d["foot_size"]
    rh, rt = d["rim_height"], d["rim_thickness"]
    hl, hb, gap = d["handle_length"], d["handle_bar"], d["handle_gap"]
    zp = c + tp / 2
    inset = 0.01
    platform = [_box((W, L, tp), (0, 0, zp))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            platform.append(_box((f, f, c), (sx * (W / 2 - inset - f / 2), sy * (L / 2 - inset - f / 2), c / 2)))
    zr = c + tp + rh / 2
    for s in (-1, 1):
        platform.append(_box((W, rt, rh), (0, s * (L / 2 - rt / 2), zr)))
        platform.append(_box((rt, L - 2 * rt, rh), (s * (W / 2 - rt / 2), 0, zr)))
    aw = 0.75 * hb
    handles = {}
    for name, s in (("left_handle", 1), ("right_handle", -1)):
        shapes = [_box((hl, hb, hb), (0, s * (L / 2 + gap + hb / 2), zp))]
        for sx in (-1, 1):
            shapes.append(_box((aw, gap, aw), (sx * (hl / 2 - aw / 2), s * (L / 2 + gap / 2), zp)))
        handles[name] = shapes
    return {"platform": platform, **handles}, {"handle_z": zp, "handle_clearance": zp - hb / 2,
                                               "total_length": L + 2 * (gap + hb)}


def _stool(d: dict) -> tuple[Parts, dict]:
    Sx, Sy, ts, hs = d["seat_length"], d["seat_width"], d["seat_thickness"], d["seat_height"]
    r, ov = d["leg_radius"], d["overhang"]
    hl = hs - ts
    legs = [_cyl(r, hl, (sx * (Sx / 2 - ov - r), sy * (Sy / 2 - ov - r), hl / 2))
            for sx in (-1, 1) for sy in (-1, 1)]
    return {"seat": [_box((Sx, Sy, ts), (0, 0, hs - ts / 2))], "legs": legs}, {"leg_height": hl}


def _can(d: dict) -> tuple[Parts, dict]:
    R, H, ht = d["body_radius"], d["body_height"], d["top_height"]
    return ({"body": [_cyl(R, H, (0, 0, H / 2))], "top": [_cyl(R - 0.004, ht, (0, 0, H + ht / 2))]},
            {"total_height": H + ht})


def _carton(d: dict) -> tuple[Parts, dict]:
    L, W, H = d["length"], d["width"], d["height"]
    return {"body": [_box((L, W, H), (0, 0, H / 2))]}, {}


def _sponge(d: dict) -> tuple[Parts, dict]:
    L, W, hf, hs = d["length"], d["width"], d["foam_height"], d["scrub_height"]
    return ({"foam": [_box((L, W, hf), (0, 0, hf / 2))], "scrub": [_box((L, W, hs), (0, 0, hf + hs / 2))]},
            {"total_height": hf + hs})


_BUILDERS: dict[str, Callable[[dict], tuple[Parts, dict]]] = {
    "bottle": _bottle, "cup": _cup, "pot": _pot, "lid": _lid, "bowl": _bowl, "fork": _fork,
    "broom": _broom, "drill": _drill, "tray": _tray, "stool": _stool,
    "can": _can, "box": _carton, "sponge": _sponge,
}


def _recentre(parts: Parts) -> tuple[Parts, np.ndarray]:
    """Shift all shapes so the xy bounding-box centre is at the origin and the lowest point at z = 0."""
    boxes = [shape_aabb(s) for shapes in parts.values() for s in shapes]
    lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    out = {}
    for name, shapes in parts.items():
        moved = []
        for s in shapes:
            T = s.T_object_shape.copy()
            T[:3, 3] = T[:3, 3] + shift
            moved.append(ShapeSpec(s.kind, s.size, T))
        out[name] = moved
    return out, shift


def _geometry(kind: str, dims: dict, veg_shape: str | None) -> tuple[Parts, dict]:
    if kind == "vegetable":
        return _vegetable(dims, veg_shape)
    return _BUILDERS[kind](dims)


def build_object(kind: str, rng: np.random.Generator, *, randomize: bool = True,
                 overrides: Mapping[str, float] | None = None) -> ObjectSpec:
    """Build one part-labelled object of ``kind`` (one of :data:`OBJECT_KINDS`).

    Args:
        kind: Object kind.
        rng: Source of all randomness (dimensions, colour jitter, the vegetable's shape).
        randomize: Draw dimensions uniformly in :func:`dimension_ranges` and jitter colours; if
            False use :func:`nominal_dimensions` and the default colours (the vegetable's shape
            is still drawn from ``rng``).
        overrides: Dimensions to set exactly (names as in :func:`nominal_dimensions`), e.g. a
            lid's ``disc_radius`` matching a pot. The other draws are unchanged by them.

    Returns:
        The object in its frame (see the module docstring). A part's mass is its volume times
        its kind's effective density (:data:`DENSITY`); ``meta`` holds every dimension used, plus a few
        derived values.

    Raises:
        ValueError: unknown kind or override name.
    """
    _check_kind(kind)
    veg_shape = None
    if kind == "vegetable":
        veg_shape = "sphere" if rng.random() < 0.5 else "carrot"
    table = _DIMS[kind]
    nominal = {k: v for k, (v, _) in table.items()}
    if randomize:
        dims = {k: float(rng.uniform(v * (1 - r), v * (1 + r))) for k, (v, r) in table.items()}
    else:
        dims = dict(nominal)
    for k, v in (overrides or {}).items():
        if k not in table:
            raise ValueError(f"{kind} has no dimension {k!r} (dimensions: {', '.join(table)})")
        dims[k] = float(v)

    parts, extra = _geometry(kind, dims, veg_shape)
    parts, _ = _recentre(parts)

    specs = []
    for name, rgba in _PARTS[kind].items():
        if veg_shape == "carrot":
            rgba = _CARROT
        color = np.asarray(rgba, dtype=float)
        if randomize:
            color[:3] = np.clip(color[:3] + rng.uniform(-_COLOR_JITTER, _COLOR_JITTER, 3), 0.0, 1.0)
        volume = sum(shape_volume(s) for s in parts[name])
        specs.append(PartSpec(name=name, shapes=tuple(parts[name]),
                              rgba=tuple(float(c) for c in color), mass=part_density(kind, name) * volume))

    if kind == "vegetable":
        meta = dict(extra)
    else:
        meta = dict(dims)
        meta.update({k: (float(v) if not isinstance(v, str) else v) for k, v in extra.items()})
    lo, hi = object_aabb(ObjectSpec(kind, tuple(specs)))
    meta["extent"] = [float(x) for x in hi - lo]
    meta["randomized"] = bool(randomize)
    return ObjectSpec(kind=kind, parts=tuple(specs), meta=meta)


# ----------------------------------------------------------------------------------------------
# pybullet

def _pose_to_pybullet(T: np.ndarray) -> tuple[list[float], list[float]]:
    """Position and quat_xyzw of a (4, 4) transform."""
    quat_xyzw = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()
    return [float(x) for x in np.asarray(T)[:3, 3]], [float(q) for q in quat_xyzw]


#: Segments of the visual meshes of curved shapes: at 48, an 11 cm pot's facets are 0.24 mm
#: inside the exact cylinder (pybullet's own cylinder mesh was measured at up to 5 mm).
VISUAL_SEGMENTS = 48


def _shape_mesh(shape: ShapeSpec) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh (vertices (V, 3), triangles (T, 3)) of a shape, in the object frame."""
    n = VISUAL_SEGMENTS
    if shape.kind == "box":
        h = np.asarray(shape.size, dtype=float) / 2
        v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * h
        # Two triangles per face, counter-clockwise seen from outside.
        t = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    elif shape.kind == "cylinder":
        r, height = float(shape.size[0]), float(shape.size[1])
        a = 2 * np.pi * np.arange(n) / n
        ring = np.c_[r * np.cos(a), r * np.sin(a)]
        v = np.r_[np.c_[ring, np.full(n, -height / 2)], np.c_[ring, np.full(n, height / 2)],
                  [[0, 0, -height / 2], [0, 0, height / 2]]]
        k = np.arange(n)
        k1 = (k + 1) % n
        side = np.r_[np.c_[k, k1, n + k1], np.c_[k, n + k1, n + k]]
        caps = np.r_[np.c_[np.full(n, 2 * n), k1, k], np.c_[np.full(n, 2 * n + 1), n + k, n + k1]]
        t = np.r_[side, caps]
    elif shape.kind == "sphere":
        r = float(shape.size[0])
        m = n // 2
        th = np.pi * np.arange(1, m) / m
        ph = 2 * np.pi * np.arange(n) / n
        tt, pp = np.meshgrid(th, ph, indexing="ij")
        body = np.c_[(r * np.sin(tt) * np.cos(pp)).ravel(), (r * np.sin(tt) * np.sin(pp)).ravel(),
                     (r * np.cos(tt)).ravel()]
        v = np.r_[body, [[0, 0, r], [0, 0, -r]]]
        tris = []
        for i in range(m - 2):
            for j in range(n):
                a0, a1 = i * n + j, i * n + (j + 1) % n
                b0, b1 = (i + 1) * n + j, (i + 1) * n + (j + 1) % n
                tris += [[a0, b0, b1], [a0, b1, a1]]
        top, bottom = len(body), len(body) + 1
        last = (m - 2) * n
        for j in range(n):
            tris.append([top, j, (j + 1) % n])
            tris.append([bottom, last + (j + 1) % n, last + j])
        t = np.array(tris)
    else:
        raise ValueError(f"unknown shape kind {shape.kind!r}")
    T = shape.T_object_shape
    return v @ T[:3, :3].T + T[:3, 3], t


def _part_mesh(part: PartSpec) -> tuple[list[list[float]], list[int]]:
    """One triangle mesh of all of a part's shapes, for pybullet's ``createVisualShape``."""
    verts, tris, offset = [], [], 0
    for shape in part.shapes:
        v, t = _shape_mesh(shape)
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    v = np.concatenate(verts)
    return v.tolist(), np.concatenate(tris).astype(int).ravel().tolist()


def create_multibody(client: int, spec: ObjectSpec, T_base_object: np.ndarray) -> int:
    """Create ``spec`` in pybullet (physics client ``client``) at ``T_base_object``; return the body id.

    Part 0 is the base link and part i > 0 is link i - 1, attached by a fixed joint, so a
    segmentation mask taken with ``ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX`` reads
    ``body + ((link + 1) << 24)`` with ``link + 1`` the part index. Every link frame is the
    object frame (all joint offsets are identity); the shapes are the collision frames of
    their link at their poses in the object frame, and one tessellated mesh per part (48
    segments on curved shapes) is its visual; each link's inertial frame is its
    part's centre of mass and principal axes (:func:`part_inertia`), with the part's mass. So
    ``getBasePositionAndOrientation`` reports the base part's centre of mass; use
    :func:`get_object_pose` for the object frame. Links of one body do not collide with each
    other (pybullet's default for ``createMultiBody``), so parts may overlap.
    """
    import pybullet as p

    def shapes_of(part: PartSpec):
        types, radii, half, lengths, pos, quat_xyzw = [], [], [], [], [], []
        for s in part.shapes:
            position, q = _pose_to_pybullet(s.T_object_shape)
            pos.append(position)
            quat_xyzw.append(q)
            if s.kind == "box":
                types.append(p.GEOM_BOX)
                half.append([float(x) / 2 for x in s.size])
                radii.append(0.0)
                lengths.append(0.0)
            elif s.kind == "cylinder":
                types.append(p.GEOM_CYLINDER)
                radii.append(float(s.size[0]))
                lengths.append(float(s.size[1]))
                half.append([0.0, 0.0, 0.0])
            elif s.kind == "sphere":
                types.append(p.GEOM_SPHERE)
                radii.append(float(s.size[0]))
                lengths.append(0.0)
                half.append([0.0, 0.0, 0.0])
            else:
                raise ValueError(f"unknown shape kind {s.kind!r}")
        return dict(shapeTypes=types, radii=radii, halfExtents=half, lengths=lengths), pos, quat_xyzw

    cols, viss, masses, inertial_pos, inertial_quat_xyzw, moments = [], [], [], [], [], []
    for part in spec.parts:
        geom, pos, quat_xyzw = shapes_of(part)
        col = p.createCollisionShapeArray(**geom, collisionFramePositions=pos,
                                          collisionFrameOrientations=quat_xyzw, physicsClientId=client)
        # Visuals are finely tessellated meshes (pybullet's cylinders render as coarse prisms);
        # collisions stay exact primitives.
        vertices, indices = _part_mesh(part)
        vis = p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, meshScale=[1.0, 1.0, 1.0],
                                  physicsClientId=client)
        if col < 0 or vis < 0:
            raise RuntimeError(f"pybullet could not create the shapes of {spec.kind}.{part.name}")
        com, axes, principal = part_inertia(part)
        cols.append(col)
        viss.append(vis)
        masses.append(float(part.mass))
        inertial_pos.append([float(x) for x in com])
        inertial_quat_xyzw.append([float(q) for q in Rotation.from_matrix(axes).as_quat()])
        moments.append([float(m) for m in principal])

    base_pos, base_quat_xyzw = _pose_to_pybullet(T_base_object)
    n = len(spec.parts) - 1
    body = p.createMultiBody(
        baseMass=masses[0], baseCollisionShapeIndex=cols[0], baseVisualShapeIndex=viss[0],
        basePosition=base_pos, baseOrientation=base_quat_xyzw,
        baseInertialFramePosition=inertial_pos[0], baseInertialFrameOrientation=inertial_quat_xyzw[0],
        linkMasses=masses[1:], linkCollisionShapeIndices=cols[1:], linkVisualShapeIndices=viss[1:],
        linkPositions=[[0.0, 0.0, 0.0]] * n, linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
        linkInertialFramePositions=inertial_pos[1:], linkInertialFrameOrientations=inertial_quat_xyzw[1:],
        linkParentIndices=[0] * n, linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0.0, 0.0, 1.0]] * n,
        physicsClientId=client)
    if body < 0:
        raise RuntimeError(f"pybullet could not create the multibody of {spec.kind}")
    for i, part in enumerate(spec.parts):
        p.changeDynamics(body, i - 1, localInertiaDiagonal=moments[i], physicsClientId=client)
        p.changeVisualShape(body, i - 1, rgbaColor=list(part.rgba), physicsClientId=client)
    logger.debug("created %s as pybullet body %d with %d links", spec.kind, body, n)
    return body


def get_object_pose(client: int, body: int) -> np.ndarray:
    """The object frame ``T_base_object`` (4, 4) of a body made by :func:`create_multibody`."""
    import pybullet as p

    pos, quat_xyzw = p.getBasePositionAndOrientation(body, physicsClientId=client)
    info = p.getDynamicsInfo(body, -1, physicsClientId=client)
    local_pos, local_quat_xyzw = info[3], info[4]
    T_world_com = _pose(pos, Rotation.from_quat(quat_xyzw).as_matrix())
    T_link_com = _pose(local_pos, Rotation.from_quat(local_quat_xyzw).as_matrix())
    Ti = np.eye(4)
    Ti[:3, :3] = T_link_com[:3, :3].T
    Ti[:3, 3] = -T_link_com[:3, :3].T @ T_link_com[:3, 3]
    return T_world_com @ Ti
