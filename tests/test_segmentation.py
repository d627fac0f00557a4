"""Splitting touching objects: ProposalConfig(split="regions") (dualgrasp.geometry.segmentation)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from dualgrasp.geometry.fusion import fuse
from dualgrasp.geometry.primitives import Box, Cylinder, Plane
from dualgrasp.geometry.proposals import ProposalConfig, propose_objects
from dualgrasp.geometry.segmentation import SegmentationConfig, view_regions
from dualgrasp.io.images import read_color, read_depth
from dualgrasp.scene import Observation, make_view

import synthetic

REAL = Path(__file__).resolve().parent.parent / "data" / "real"
SPLIT = ProposalConfig(split="regions")


def _proposals(shapes, config):
    obs = synthetic.render(shapes)
    cloud = fuse(obs)
    return propose_objects(cloud, obs, config, rng=np.random.default_rng(0))


def _owner(props, shapes):
    """Per proposal: index of the shape most of its points lie on, and that share."""
    out = []
    for o in props.objects:
        dist = np.stack([np.abs(s.sdf(o.points.astype(np.float64))) for s in shapes])
        near = np.argmin(dist, axis=0)
        counts = np.bincount(near, minlength=len(shapes))
        out.append((int(counts.argmax()), counts.max() / len(near)))
    return out


TOUCHING = {
    # Two boxes of different colours and heights side by side: depth jump on top, colour in front.
    "boxes, different heights": [Box(synthetic.yaw(0, [0.45, 0.0, 0.03]), np.array([0.08, 0.06, 0.06])),
                                 Box(synthetic.yaw(0, [0.45, 0.07, 0.04]), np.array([0.08, 0.08, 0.08]))],
    # Same height, faces flush: only the colour separates them.
    "boxes, flush": [Box(synthetic.yaw(0, [0.45, 0.0, 0.03]), np.array([0.08, 0.06, 0.06])),
                     Box(synthetic.yaw(0, [0.45, 0.06, 0.03]), np.array([0.08, 0.06, 0.06]))],
    "box and can": [Box(synthetic.yaw(0.3, [0.45, -0.02, 0.04]), np.array([0.08, 0.06, 0.08])),
                    Cylinder(synthetic.yaw(0, [0.45, 0.045, 0.05]), 0.03, 0.10)],
}


@pytest.mark.parametrize("name", sorted(TOUCHING))
def test_touching_objects_split(name):
    objects = TOUCHING[name]
    off = _proposals([Plane()] + objects, ProposalConfig())
    assert len(off.objects) == 1, "touching objects are one Euclidean cluster"
    on = _proposals([Plane()] + objects, SPLIT)
    assert len(on.objects) == 2
    owners = _owner(on, objects)
    assert {k for k, _ in owners} == {0, 1}, name
    assert min(share for _, share in owners) > 0.9, owners
    # Every point stays in a proposal: the split only relabels.
    assert (on.labels >= 0).sum() == (off.labels >= 0).sum()


@pytest.mark.parametrize("shapes", [synthetic.mug(0.5, 0.0),
                                    [Box(synthetic.yaw(0.3, [0.45, 0.0, 0.04]), np.array([0.10, 0.06, 0.08]))]],
                         ids=["mug", "box"])
def test_single_objects_stay_whole(shapes):
    # The faces of one box meet at convex edges; a mug's handle and body are one colour.
    on = _proposals([Plane()] + shapes, SPLIT)
    assert len(on.objects) == 1


def test_default_is_off_and_names_are_checked():
    assert ProposalConfig().split == "none"
    with pytest.raises(ValueError, match="split"):
        ProposalConfig(split="watershed")


def test_view_regions_cut_at_depth_and_colour():
    obs = synthetic.render([Plane()] + TOUCHING["boxes, flush"])
    view = obs.views[0]
    valid = view.depth > 0
    reg = view_regions(view, view.depth, valid, SegmentationConfig(min_region=0.0005))  # small boxes at 320x240
    # The table is one region, each box (colour 1 and 2 of the palette) is another.
    table = reg[view.height - 5, view.width // 2]
    assert table >= 0
    red = np.all(view.color == [220, 40, 40], axis=2)
    green = np.all(view.color == [40, 180, 60], axis=2)
    r_red = np.bincount(reg[red & (reg >= 0)]).argmax()
    r_green = np.bincount(reg[green & (reg >= 0)]).argmax()
    assert len({int(table), int(r_red), int(r_green)}) == 3


# ------------------------------------------------------------------------------------------
# Real captures
# ------------------------------------------------------------------------------------------


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def apc():
    from dualgrasp.io.importers import import_apc2016
    from dualgrasp.perception import PerceptionConfig, perceive
    from dualgrasp.placement import place_observation

    src = REAL / "apc2016_shelf_15view"
    frames = [0, 7, 14]
    obs = place_observation(import_apc2016(src, frames=frames).observation, rng=np.random.default_rng(0)).observation
    seg = [cv2.imread(str(src / "segm" / f"frame-{f:06d}.segm.png"), cv2.IMREAD_UNCHANGED) for f in frames]
    out = {}
    for split in ("none", "regions"):
        out[split] = perceive(obs, PerceptionConfig(measure=False, proposals=ProposalConfig(split=split))).proposals
    return obs, seg, out


def _best(props, vi, gt):
    masks = [o.views[vi].mask for o in props.objects if o.views[vi] is not None]
    return max(masks, key=lambda m: _iou(m, gt))


def test_apc_book_and_tissue_box_split(apc):
    obs, seg, props = apc
    book, box = 114, 132  # bunny book, Kleenex box (pixel value of segm/)
    vi = 1  # frame 7, the middle view
    has_depth = obs.views[vi].depth > 0
    gt_book, gt_box = (seg[vi] == book) & has_depth, (seg[vi] == box) & has_depth

    def covers_both(p):
        return [o.id for o in p.objects if o.views[vi] is not None
                and (o.views[vi].mask & gt_book).sum() >= 0.2 * gt_book.sum()
                and (o.views[vi].mask & gt_box).sum() >= 0.2 * gt_box.sum()]

    assert covers_both(props["none"]), "without the split the shelf is one blob"
    assert not covers_both(props["regions"])
    # Measured 0.85 and 0.67 (IoU on pixels with depth; the box's lower third is cut with the plane).
    assert _iou(_best(props["regions"], vi, gt_book), gt_book) > 0.7
    assert _iou(_best(props["regions"], vi, gt_box), gt_box) > 0.55
    assert _iou(_best(props["none"], vi, gt_box), gt_box) < 0.3


def test_sarnet_mug_stays_whole():
    from dualgrasp.perception import PerceptionConfig, perceive
    from dualgrasp.placement import place_observation

    src = REAL / "sarnet_mug"
    K = np.array([[606.9066, 0, 319.9248], [0, 606.2557, 240.7983], [0, 0, 1]])
    view = make_view("camera", color=read_color(src / "0000_image.png"),
                     depth=read_depth(src / "0000_depth.png", 1e-3), K=K, T_base_cam=np.eye(4))
    obs = place_observation(Observation((view,)), rng=np.random.default_rng(0)).observation
    gt = (cv2.imread(str(src / "0000_mask.png"), cv2.IMREAD_GRAYSCALE) > 127) & (view.depth > 0)
    props = perceive(obs, PerceptionConfig(measure=False, proposals=SPLIT)).proposals
    # Measured 0.76, as without the split: the mug's inside is not cut from its outside.
    assert _iou(_best(props, 0, gt), gt) > 0.65
