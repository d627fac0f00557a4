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
    off = _proposals([Plane()] + objects, ProposalConfig(split="none"))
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


def test_default_is_regions_and_names_are_checked():
    from dualgrasp.cli import DEFAULT_SPLIT_NAME
    from dualgrasp.evaluation.bench import BenchConfig

    assert ProposalConfig().split == "regions"
    # The command line and the benchmark spell the default out; they must say the same.
    assert DEFAULT_SPLIT_NAME == BenchConfig().split == ProposalConfig().split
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


def _fold_view(slope: float, seed: int = 0):
    """A 320x240 view of two planes of one colour meeting at x = 0, 0.5 m away, each turned
    ``atan(slope)`` (slope > 0: a valley, concave, each side nearer the camera away from the
    fold; < 0: a ridge, convex), with 1 mm depth noise."""
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    u = (np.arange(320) - 160) / 300.0
    # Ray x = u z meets z = 0.5 - slope |x| at z = 0.5 / (1 + slope |u|).
    z = np.tile(0.5 / (1 + slope * np.abs(u)), (240, 1))
    z = z + np.random.default_rng(seed).normal(0, 0.001, z.shape)
    color = np.full((240, 320, 3), 150, np.uint8)
    return make_view("camera", color=color, depth=z.astype(np.float32), K=K, T_base_cam=np.eye(4))


@pytest.mark.parametrize("deg", [12.0, 18.0])
def test_shallow_concave_fold_is_cut(deg):
    # Two planes folding towards each other by ``deg`` in all (a book leaning on a wall): too
    # shallow for the per-pixel crease test (25 deg), found by fitting two planes to the region.
    view = _fold_view(np.tan(np.radians(deg / 2)))
    valid = view.depth > 0
    off = view_regions(view, view.depth, valid, SegmentationConfig(fold_angle_deg=0))
    assert len(np.unique(off[off >= 0])) == 1
    on = view_regions(view, view.depth, valid)
    ids = np.unique(on[on >= 0])
    assert len(ids) == 2
    # The cut is at the fold (u = 160), within a few pixels.
    left, right = np.bincount(on[:, :150][on[:, :150] >= 0]).argmax(), np.bincount(on[:, 170:][on[:, 170:] >= 0]).argmax()
    assert left != right


@pytest.mark.parametrize("slope", [-np.tan(np.radians(9.0)), 0.0])
def test_convex_ridge_and_flat_plane_stay_whole(slope):
    # The convex edges of one box, and a single plane, are not folds.
    view = _fold_view(slope)
    reg = view_regions(view, view.depth, view.depth > 0)
    assert len(np.unique(reg[reg >= 0])) == 1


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
    # Without the dataset's masks, which would make the proposals (ProposalConfig.masks).
    obs = place_observation(import_apc2016(src, frames=frames, masks=False).observation,
                            rng=np.random.default_rng(0)).observation
    seg = [cv2.imread(str(src / "segm" / f"frame-{f:06d}.segm.png"), cv2.IMREAD_UNCHANGED) for f in frames]
    out = {}
    for split in ("none", "regions"):
        out[split] = perceive(obs, PerceptionConfig(measure=False, proposals=ProposalConfig(split=split))).proposals
    return obs, seg, out


def perceive_apc(obs, segmentation):
    from dualgrasp.perception import PerceptionConfig, perceive

    config = ProposalConfig(split="regions", segmentation=segmentation)
    return perceive(obs, PerceptionConfig(measure=False, proposals=config)).proposals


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
    # Measured 0.90 and 0.68 (IoU on pixels with depth; 0.86 and 0.62 on the plane tilted through
    # the chenille stems, before the support plane's below_band rule).
    assert _iou(_best(props["regions"], vi, gt_book), gt_book) > 0.75
    assert _iou(_best(props["regions"], vi, gt_box), gt_box) > 0.6
    assert _iou(_best(props["none"], vi, gt_box), gt_box) < 0.3


def test_apc_book_cut_from_the_wall_it_leans_on(apc):
    # Frame 0: the bunny book leans on the bin wall at a 15-20 deg concave fold. The region
    # split by two planes cuts it off, and the wall does not rejoin it as "inside its footprint".
    obs, seg, props = apc
    vi = 0
    gt = (seg[vi] == 114) & (obs.views[vi].depth > 0)
    assert _iou(_best(props["regions"], vi, gt), gt) > 0.6  # measured 0.68 (0.49-0.51 before)
    off = perceive_apc(obs, SegmentationConfig(fold_angle_deg=0))
    assert _iou(_best(off, vi, gt), gt) < 0.6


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


def test_real130_hand_labels_split_the_source_mask():
    # Our per-cup labels (benchmarks/label_real130.py) only split ClearGrasp's semantic mask:
    # every labelled pixel is a mask pixel, and the mask's two large components are covered.
    src = REAL / "cleargrasp_real130"
    mask = cv2.imread(str(src / "000000130-mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    lab = cv2.imread(str(src / "000000130-instances.ours.png"), cv2.IMREAD_GRAYSCALE)
    assert set(np.unique(lab).tolist()) == {0, 1, 2, 3, 4}
    assert not np.any((lab > 0) & ~mask)
    num, comp, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    big = np.isin(comp, [i for i in range(1, num) if stats[i, cv2.CC_STAT_AREA] >= 500])
    np.testing.assert_array_equal(lab > 0, big)
    # Each cup is one piece, of a cup's size at this range (9-23 thousand pixels).
    for k in range(1, 5):
        n, _ = cv2.connectedComponents((lab == k).astype(np.uint8), connectivity=8)
        assert n == 2 and 5000 < (lab == k).sum() < 30000, k


def test_a_flat_object_no_region_holds_is_a_segment_of_its_own():
    """A fork lying against a bottle: the bottle's points are in a region, the fork's in none (too
    low for the region pass, mostly edge pixels). The fork becomes its own segment; the bottle's
    outline (edge points beside its region) and its neck (too small a region, but standing, not
    flat) join the bottle."""
    from dualgrasp.geometry.segmentation import _regionless

    rng = np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, 3000)
    z = rng.uniform(0.0, 0.18, 3000)
    body = np.c_[0.035 * np.cos(a), 0.035 * np.sin(a), z]
    outline = np.c_[0.036 * np.cos(a[:300]), 0.036 * np.sin(a[:300]), z[:300]]
    neck = np.c_[rng.uniform(-0.012, 0.012, (400, 2)), rng.uniform(0.20, 0.24, 400)]
    fork = np.c_[rng.uniform(0.036, 0.21, 400), rng.uniform(0.04, 0.06, 400), rng.uniform(0.0, 0.012, 400)]
    points = np.r_[body, outline, neck, fork]
    seg = np.r_[np.full(3000, 4), np.full(300 + 400 + 400, -1)]
    out, new = _regionless(points, seg, tol=0.01, min_points=50, heights=points[:, 2])
    assert len(new) == 1
    (fork_id,) = new
    assert np.all(out[:3700] == 4)  # the body, its outline and its neck: the bottle
    far_fork = fork[:, 0] > 0.06
    assert np.all(out[3700:][far_fork] == fork_id)
    # Without a plane nothing is known to lie flat: everything joins the region.
    out, new = _regionless(points, seg, tol=0.01, min_points=50, heights=None)
    assert not new and np.all(out == 4)


def test_unseparated_halves_join_unless_their_colours_differ():
    """Two touching segments, each seen by one camera only (no view tells them apart): the two
    halves of one object, joined; but a blue bottle against a black drill grip seen the same way
    are two objects, and their chroma says so (``SegmentationConfig.chroma_apart``)."""
    from dualgrasp.geometry.segmentation import _merge_unseparated

    rng = np.random.default_rng(0)
    left = np.c_[rng.uniform(-0.03, 0.0, (400, 1)), rng.uniform(-0.03, 0.03, (400, 2))]
    right = np.c_[rng.uniform(0.002, 0.03, (400, 1)), rng.uniform(-0.03, 0.03, (400, 2))]
    points = np.r_[left, right]
    seg = np.r_[np.full(400, 1), np.full(400, 2)]
    # View 0 sees only the first segment (region 0), view 1 only the second (region 0 there).
    seen = np.full((2, 800), -2)
    seen[0, :400] = 0
    seen[1, 400:] = 0
    blue, black, blue_shaded = [-6.0, -34.0], [-5.0, -3.0], [-4.0, -30.0]
    same = np.r_[np.tile(blue, (400, 1)), np.tile(blue_shaded, (400, 1))] + rng.normal(0, 2, (800, 2))
    differ = np.r_[np.tile(blue, (400, 1)), np.tile(black, (400, 1))] + rng.normal(0, 2, (800, 2))
    assert len(np.unique(_merge_unseparated(points, seg, seen, 0.01))) == 1  # no colour: joined
    assert len(np.unique(_merge_unseparated(points, seg, seen, 0.01, chroma=same, chroma_apart=15.0))) == 1
    out = _merge_unseparated(points, seg, seen, 0.01, chroma=differ, chroma_apart=15.0)
    assert np.array_equal(out, seg)
    assert SegmentationConfig().chroma_apart == 15.0


def test_a_handle_read_low_hangs_where_cameras_see_under_it_a_standing_box_does_not():
    """A platform standing on the table with a handle on its -y side (2.5 cm above the table) and
    a low box standing against its +y side. Flying pixels at the handle's lower edge put some of
    its points 1.1-1.6 cm above the table, so its lowest 2 % read like a foot; but the right
    camera sees the table under the handle, so it hangs and joins the platform. Nobody sees the
    table under the box: it stands, and stays apart."""
    from dualgrasp.geometry.segmentation import _filled_depth, _merge_held, _seen_free

    platform = Box(synthetic.yaw(0, [0.50, 0.0, 0.025]), np.array([0.14, 0.22, 0.05]))
    handle = Box(synthetic.yaw(0, [0.50, -0.12, 0.035]), np.array([0.10, 0.02, 0.02]))
    box = Box(synthetic.yaw(0, [0.50, 0.14, 0.02]), np.array([0.06, 0.06, 0.04]))
    shapes = [platform, handle, box]
    obs = synthetic.render([Plane()] + shapes)
    cloud = fuse(obs)
    p = cloud.points.astype(np.float64)
    p = p[p[:, 2] > 0.01]
    seg = np.argmin(np.stack([np.abs(s.sdf(p)) for s in shapes]), axis=0)
    rng = np.random.default_rng(0)
    n_fly = max(8, int(0.05 * (seg == 1).sum()))
    fly = np.c_[rng.uniform(0.46, 0.54, n_fly), rng.uniform(-0.131, -0.127, n_fly), rng.uniform(0.011, 0.016, n_fly)]
    p = np.r_[p, fly]
    seg = np.r_[seg, np.ones(n_fly, dtype=seg.dtype)]
    assert np.percentile(p[seg == 1, 2], 2) < 0.02  # read by its lowest points, the handle stands
    depths = [_filled_depth(v.depth) for v in obs.views]

    def free(q, margin):
        return _seen_free(q, obs.views, depths, 0.01 if margin is None else margin)

    plane = np.array([0.0, 0.0, 1.0])
    out = _merge_held(p, seg, plane, 0.0, cloud.voxel_size, 0.01, free=free)
    assert np.all(out[seg == 1] == out[seg == 0][0]), "the handle hangs on the platform"
    assert np.all(out[seg == 2] != out[seg == 0][0]), "the box stands beside it"
    # Without the views (no free-space evidence) the low handle counts as standing.
    out = _merge_held(p, seg, plane, 0.0, cloud.voxel_size, 0.01, free=None)
    assert np.all(out[seg == 1] != out[seg == 0][0])


def test_a_handle_touching_two_objects_hangs_on_the_one_of_its_colour():
    """A tray's handle (2.5 cm above the table, held by two short arms) with a blue box standing
    against its whole outer side: it touches the box more than its platform, but it is the
    platform's colour and hangs on that; without colours it would hang on the box."""
    from dualgrasp.geometry.segmentation import _merge_held

    rng = np.random.default_rng(0)

    def block(n, lo, hi):
        return rng.uniform(lo, hi, (n, 3))

    platform = block(4000, [-0.07, -0.11, 0.011], [0.07, 0.11, 0.05])
    bar = block(300, [-0.05, -0.14, 0.025], [0.05, -0.125, 0.045])
    arms = np.r_[block(40, [-0.05, -0.125, 0.03], [-0.04, -0.111, 0.04]),
                 block(40, [0.04, -0.125, 0.03], [0.05, -0.111, 0.04])]
    box = block(1500, [-0.06, -0.20, 0.011], [0.06, -0.143, 0.06])
    points = np.r_[platform, bar, arms, box]
    seg = np.r_[np.zeros(4000, int), np.ones(380, int), np.full(1500, 2)]
    brown, blue = [12.0, 25.0], [-6.0, -34.0]
    chroma = np.r_[np.tile(brown, (4380, 1)), np.tile(blue, (1500, 1))] + rng.normal(0, 2, (5880, 2))
    plane = np.array([0.0, 0.0, 1.0])
    out = _merge_held(points, seg, plane, 0.0, 0.005, 0.01)
    assert np.all(out[seg == 1] == out[seg == 2][0])  # no colour: the most touched, the box
    out = _merge_held(points, seg, plane, 0.0, 0.005, 0.01, chroma=chroma, chroma_apart=15.0)
    assert np.all(out[seg == 1] == out[seg == 0][0])
    assert np.all(out[seg == 2] != out[seg == 0][0])
