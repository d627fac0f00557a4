"""The Franka Panda hand: geometry for collision checks, and grasp <-> TCP conversion.

Dimensions are read off pybullet_data's ``franka_panda/panda.urdf`` and its meshes
(franka_description has the same hand):

- the fingers are mounted 0.0584 m from the flange along the hand z axis and slide
  0-0.04 m each along +-y (0.08 m maximum opening);
- a finger is 0.0538 m long: a proximal block (first 0.02 m: 0.021 m wide in x,
  y from 0.0025 to 0.0264 m outwards of its inner face) and a distal part (0.018 m
  wide, 0.0144 m thick), so the fingertips are 0.1122 m from the flange;
- the hand body spans x +-0.0316, y +-0.104, z -0.026..0.066 m, narrowing to x +-0.02
  from z = 0.03 m up to the finger mounts;
- the TCP (Franka's "centre between the fingertips") is 0.1034 m from the flange.

Hand frame (``panda_hand``): z out of the flange (the approach), y the closing axis,
x = y cross z. A graspnet grasp with rotation columns (approach, closing, height)
maps to the hand frame with z = approach, y = closing, x = -height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dualgrasp.grasps.graspset import GraspSet

__all__ = ["PandaHand", "PANDA", "HandBox"]


@dataclass(frozen=True)
class HandBox:
    """An axis-aligned box in the hand frame: ``lo``/``hi`` corners (3,), metres."""

    name: str
    lo: np.ndarray
    hi: np.ndarray


@dataclass(frozen=True)
class PandaHand:
    """Geometry of the Panda hand (defaults from panda.urdf). All lengths in metres.

    Attributes:
        max_width: Largest opening between the fingers.
        finger_mount: Finger origin from the flange along z.
        finger_length: Finger length along z.
        tcp_offset: TCP from the flange along z.
        pad_length: Length of the fingertip pads (the contact region) along z.
        finger_width: Distal finger extent along x.
        finger_thickness: Distal finger extent along y.
        proximal_length: Length of the wider proximal finger block.
        proximal_width, proximal_y: Its x extent and y range (from the inner face).
        palm_half: Hand body half extents (x, y) and its z range ``palm_z``.
        palm_top_half_x, palm_top_z: The narrower top of the hand body (next to the
            fingers): its x half extent and z range.
        corridor_half: Half extents (x, y) of the approach corridor behind the hand
            (the wrist and forearm), which reaches ``corridor_length`` back from the flange.
        finger_height: Extent of the finger along x, written as graspnet's ``height``.
    """

    max_width: float = 0.08
    finger_mount: float = 0.0584
    finger_length: float = 0.0538
    tcp_offset: float = 0.1034
    pad_length: float = 0.018
    finger_width: float = 0.018
    finger_thickness: float = 0.0144
    proximal_length: float = 0.02
    proximal_width: float = 0.021
    proximal_y: tuple[float, float] = (0.0025, 0.0264)
    palm_half: tuple[float, float] = (0.0316, 0.104)
    palm_z: tuple[float, float] = (-0.026, 0.03)
    palm_top_half_x: float = 0.02
    palm_top_z: tuple[float, float] = (0.03, 0.066)
    corridor_half: tuple[float, float] = (0.045, 0.045)
    corridor_length: float = 0.12

    @property
    def fingertip_offset(self) -> float:
        """Fingertips from the flange along z (0.1122 m)."""
        return self.finger_mount + self.finger_length

    @property
    def finger_height(self) -> float:
        return self.finger_width

    def boxes(self, width: float) -> list[HandBox]:
        """Collision boxes in the hand frame with the fingers open at ``width``."""
        h = width / 2
        fw, ft = self.finger_width / 2, self.finger_thickness
        z0 = self.finger_mount
        zp = z0 + self.proximal_length
        zt = self.fingertip_offset
        pw = self.proximal_width / 2
        py0, py1 = self.proximal_y
        px, pyh = self.palm_half
        cx, cy = self.corridor_half
        return [
            HandBox("finger_left", np.array([-fw, h, zp]), np.array([fw, h + ft, zt])),
            HandBox("finger_right", np.array([-fw, -h - ft, zp]), np.array([fw, -h, zt])),
            HandBox("proximal_left", np.array([-pw, h + py0, z0]), np.array([pw, h + py1, zp])),
            HandBox("proximal_right", np.array([-pw, -h - py1, z0]), np.array([pw, -h - py0, zp])),
            HandBox("palm", np.array([-px, -pyh, self.palm_z[0]]), np.array([px, pyh, self.palm_z[1]])),
            HandBox("palm_top", np.array([-self.palm_top_half_x, -pyh, self.palm_top_z[0]]),
                    np.array([self.palm_top_half_x, pyh, self.palm_top_z[1]])),
            HandBox("corridor", np.array([-cx, -cy, -self.corridor_length]), np.array([cx, cy, self.palm_z[0]])),
        ]

    # -- conversions ----------------------------------------------------------------------

    @staticmethod
    def hand_rotations(grasps: GraspSet) -> np.ndarray:
        """(N, 3, 3) hand-frame rotations: columns (x, y, z) = (-height, closing, approach)."""
        R = grasps.rotations
        return np.stack([-R[:, :, 2], R[:, :, 1], R[:, :, 0]], axis=-1)

    def flange_positions(self, grasps: GraspSet) -> np.ndarray:
        """(N, 3) flange (panda_hand origin) positions: fingertips minus 0.1122 m along the approach."""
        return grasps.fingertip_centers - self.fingertip_offset * grasps.approaches

    def tcp_poses(self, grasps: GraspSet) -> tuple[np.ndarray, np.ndarray]:
        """Panda TCP poses: positions (N, 3) and ``quat_xyzw`` (N, 4), base frame.

        The TCP sits ``fingertip_offset - tcp_offset`` (8.8 mm) short of the fingertips.
        """
        pos = grasps.fingertip_centers - (self.fingertip_offset - self.tcp_offset) * grasps.approaches
        quat_xyzw = Rotation.from_matrix(self.hand_rotations(grasps)).as_quat()
        return pos, quat_xyzw

    def contact_centers(self, grasps: GraspSet) -> np.ndarray:
        """(N, 3) the point midway between the two finger pads (half a pad short of the tips)."""
        return grasps.fingertip_centers - (self.pad_length / 2) * grasps.approaches

    def grasps_from_tcp(self, positions: np.ndarray, quat_xyzw: np.ndarray, widths: np.ndarray, *,
                        depth: float = 0.02, scores: np.ndarray | None = None,
                        object_ids: np.ndarray | None = None) -> GraspSet:
        """Inverse of :meth:`tcp_poses`: Panda TCP poses -> graspnet grasps with the given ``depth``."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        n = len(positions)
        hand = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float).reshape(-1, 4)).as_matrix()
        R = np.stack([hand[:, :, 2], hand[:, :, 1], -hand[:, :, 0]], axis=-1)
        approach = R[:, :, 0]
        tips = positions + (self.fingertip_offset - self.tcp_offset) * approach
        t = tips - depth * approach
        return GraspSet(
            scores=np.ones(n) if scores is None else np.asarray(scores, dtype=float),
            widths=np.broadcast_to(np.asarray(widths, dtype=float), (n,)).copy(),
            heights=np.full(n, self.finger_height),
            depths=np.full(n, depth),
            rotations=R,
            translations=t,
            object_ids=np.full(n, -1) if object_ids is None else np.asarray(object_ids),
        )


#: The default hand.
PANDA = PandaHand()
