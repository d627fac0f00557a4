"""Part-labelled object descriptions, independent of the simulator.

An object is a set of named parts; each part is a union of primitive shapes. The
object frame has its origin on the support surface at the centre of the object's
footprint, z up, x along the object's main axis; placing an object means choosing
``T_base_object`` (a position on the table and a yaw).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dualgrasp.geometry.primitives import Box, Cylinder, Shape, Sphere

__all__ = ["ShapeSpec", "PartSpec", "ObjectSpec"]


@dataclass(frozen=True)
class ShapeSpec:
    """One primitive of a part.

    Attributes:
        kind: ``"box"`` (size = full x, y, z), ``"cylinder"`` (size = radius, height; axis
            along the shape's z) or ``"sphere"`` (size = radius,).
        size: Dimensions in metres, as above.
        T_object_shape: (4, 4) pose of the shape's centre in the object frame.
    """

    kind: str
    size: tuple[float, ...]
    T_object_shape: np.ndarray

    def to_primitive(self, T_base_object: np.ndarray) -> Shape:
        """The exact primitive in the base frame."""
        T = np.asarray(T_base_object) @ self.T_object_shape
        if self.kind == "box":
            return Box(T, np.asarray(self.size, dtype=float))
        if self.kind == "cylinder":
            return Cylinder(T, float(self.size[0]), float(self.size[1]))
        if self.kind == "sphere":
            return Sphere(T, float(self.size[0]))
        raise ValueError(f"unknown shape kind {self.kind!r}")

    def to_json(self, T_base_object: np.ndarray) -> dict:
        T = np.asarray(T_base_object) @ self.T_object_shape
        return {"primitive": self.kind, "size": [round(float(s), 6) for s in self.size],
                "T_base_shape": np.round(T, 6).tolist()}


@dataclass(frozen=True)
class PartSpec:
    """A named part: a union of shapes with one colour and a mass.

    Attributes:
        name: Part name (``"cap"``, ``"handle"``, ``"left_handle"``...).
        shapes: Its primitives.
        rgba: Colour, 0-1.
        mass: kg.
    """

    name: str
    shapes: tuple[ShapeSpec, ...]
    rgba: tuple[float, float, float, float]
    mass: float


@dataclass(frozen=True)
class ObjectSpec:
    """A part-labelled object.

    Attributes:
        kind: Object type (``"bottle"``); also the default name.
        parts: Its parts; the first is the base link in the simulator.
        meta: Dimensions chosen for this instance (for the truth file).
    """

    kind: str
    parts: tuple[PartSpec, ...]
    meta: dict = field(default_factory=dict)

    def part(self, name: str) -> PartSpec:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"{self.kind} has no part {name!r} (parts: {[p.name for p in self.parts]})")

    def primitives(self, T_base_object: np.ndarray) -> dict[str, list[Shape]]:
        """Exact shapes of every part in the base frame, ``{part name: [Shape]}``."""
        return {p.name: [s.to_primitive(T_base_object) for s in p.shapes] for p in self.parts}
