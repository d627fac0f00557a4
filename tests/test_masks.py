"""The segmenter hook: masks as <camera>.<object>.png files on import and plan, the APC 2016
importer's ground-truth masks and bin workspace, grounding by masks on a real capture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cli_helpers import _restore_root_logger, run  # noqa: F401 (fixture)
from dualgrasp.errors import InputError
from dualgrasp.io.importers import APC_BIN_BOX, import_apc2016
from dualgrasp.io.masks import read_mask_dir, with_masks

APC = Path(__file__).resolve().parents[1] / "data" / "real" / "apc2016_shelf_15view"


@pytest.fixture(scope="module")
def apc():
    return import_apc2016(APC, frames=[0, 7])


def test_apc_import_carries_the_ground_truth_masks_and_the_bin(apc):
    obs = apc.observation
    names = {"creativity_chenille_stems", "i_am_a_bunny_book", "kleenex_tissue_box", "laugh_out_loud_joke_book"}
    for v in obs.views:
        assert set(v.masks) == names
        gt = np.asarray(Image.open(APC / "segm" / f"{v.name}.segm.png"))
        np.testing.assert_array_equal(v.masks["kleenex_tissue_box"], gt == 132)
    # The workspace is the bin's inside: the bin's origin (front, floor, middle) is on its front face.
    ws = obs.workspace
    assert ws is not None
    bin_origin = np.array([1.47328990, -0.00644825452, 1.03730530])
    assert np.all(ws.min <= bin_origin + [0.001, 0, 0.011]) and np.all(bin_origin <= ws.max)
    assert ws.max[0] - ws.min[0] == pytest.approx(APC_BIN_BOX[1][0] - APC_BIN_BOX[0][0], abs=0.01)
    # Most of the objects' pixels land inside it.
    from dualgrasp.geometry.fusion import backproject_view

    v = obs.views[1]
    pts = backproject_view(v).points
    inside = ws.contains(pts)
    assert inside.mean() > 0.3
    no_masks = import_apc2016(APC, frames=[7], masks=False).observation
    assert no_masks.views[0].masks is None


def test_mask_directory_round_trip_and_errors(apc, tmp_path):
    d = tmp_path / "masks"
    d.mkdir()
    v = apc.observation.views[0]
    Image.fromarray(v.masks["kleenex_tissue_box"].astype(np.uint8) * 255).save(d / f"{v.name}.tissue box.png")
    got = read_mask_dir(d, [x.name for x in apc.observation.views])
    np.testing.assert_array_equal(got[v.name]["tissue box"], v.masks["kleenex_tissue_box"])
    obs = with_masks(apc.observation, got, source=d)
    assert "tissue box" in obs.views[0].masks and "tissue box" not in (obs.views[1].masks or {})
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(d / "frame-000007.tiny.png")
    with pytest.raises(InputError, match="4x4"):
        with_masks(apc.observation, read_mask_dir(d, [x.name for x in apc.observation.views]), source=d)
    (d / "frame-000007.tiny.png").unlink()
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(d / "kitchen.bowl.png")
    with pytest.raises(InputError, match="names no camera of the scene") as err:
        read_mask_dir(d, ["frame-000000", "frame-000007"])
    assert "kitchen.bowl.png" in str(err.value)
    with pytest.raises(InputError, match="not a directory"):
        read_mask_dir(tmp_path / "none", ["a"])


def test_cli_masks_on_import_and_plan(apc, tmp_path, capsys):
    """`import --masks` stores them; `plan --masks` grounds on them (the default grounding then)."""
    d = tmp_path / "masks"
    d.mkdir()
    for v in apc.observation.views:
        Image.fromarray(v.masks["kleenex_tissue_box"].astype(np.uint8) * 255).save(d / f"{v.name}.tissues.png")
    code, out, err = run(capsys, ["import", "apc2016", APC, tmp_path / "scene", "--frames", "0,7", "--masks", d])
    assert code == 0, err
    doc = json.loads((tmp_path / "scene" / "scene.json").read_text())
    assert "tissues" in doc["cameras"][0]["masks"] and "kleenex_tissue_box" in doc["cameras"][0]["masks"]
    # What is tested is the grounding: an empty set of given grasps spares the shelf's grasp search.
    no_grasps = tmp_path / "none.npy"
    np.save(no_grasps, np.zeros((0, 17)))
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the tissue box", "--out",
                                  tmp_path / "plan", "--grounding", "masks", "--grasps", no_grasps])
    assert code in (0, 3), err
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert [o["name"] for o in plan["objects"]] == ["tissue box"]  # kleenex_tissue_box holds its words
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the book", "--out",
                                  tmp_path / "plan2", "--grounding", "masks", "--grasps", no_grasps])
    plan = json.loads((tmp_path / "plan2" / "plan.json").read_text())
    assert code == 3 and any("ambiguous" in w and "i_am_a_bunny_book" in w for w in plan["warnings"]), plan
    bad = tmp_path / "bad"
    bad.mkdir()
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(bad / "nocam.x.png")
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the box", "--out",
                                  tmp_path / "plan3", "--masks", bad])
    assert code == 2 and "names no camera" in err and not (tmp_path / "plan3").exists()


def test_masks_make_their_own_proposals_out_of_touching_objects():
    """Two boxes standing side by side are one Euclidean cluster; their view masks (here the
    renderer's exact labels, as a segmenter would give them) make them two proposals."""
    from dataclasses import replace

    import synthetic
    from dualgrasp.geometry.fusion import fuse
    from dualgrasp.geometry.primitives import Box, Plane, raycast_depth
    from dualgrasp.geometry.proposals import ProposalConfig, propose_objects
    from dualgrasp.scene import Observation

    a = Box(synthetic.yaw(0.0, [0.50, 0.030, 0.05]), np.array([0.06, 0.06, 0.10]))
    b = Box(synthetic.yaw(0.0, [0.50, -0.031, 0.04]), np.array([0.06, 0.06, 0.08]))  # 1 mm gap
    shapes = [Plane(), a, b]
    obs = synthetic.render(shapes)
    cloud = fuse(obs)
    plain = propose_objects(cloud, obs, ProposalConfig(split="none"), rng=np.random.default_rng(0))
    assert len(plain.objects) == 1  # merged by the clustering: what the masks must undo
    views = []
    for v in obs.views:
        _, label = raycast_depth(shapes, synthetic.K, v.T_base_cam, synthetic.WIDTH, synthetic.HEIGHT)
        views.append(replace(v, masks={"tall box": label == 1, "short box": label == 2}))
    masked = Observation(tuple(views), obs.workspace)
    props = propose_objects(cloud, masked, rng=np.random.default_rng(0))
    assert len(props.objects) == 2
    heights = sorted(round(float(p.extent[2]), 2) for p in props.objects)
    assert heights == pytest.approx([0.08, 0.10], abs=0.012)
    for p, box in zip(sorted(props.objects, key=lambda p: p.extent[2]), (b, a)):
        assert np.all(np.abs(p.points[:, 1] - box.T_base_shape[1, 3]) < 0.03 + 0.004)
    # Off: the clustering alone.
    off = propose_objects(cloud, masked, ProposalConfig(masks=False, split="none"), rng=np.random.default_rng(0))
    assert len(off.objects) == 1


def test_apc_masks_cut_the_merged_shelf_blob_into_its_objects():
    """On the real APC frames the books and the tissue box merge with the bin walls into one
    cluster; with the dataset's own masks each becomes a proposal that matches its mask."""
    from dualgrasp.geometry.fusion import fuse
    from dualgrasp.geometry.proposals import ProposalConfig, propose_objects
    from dualgrasp.placement import place_observation

    # Frames 0, 7 and 14, as benchmarks/segmentation.py fuses them.
    obs = place_observation(import_apc2016(APC, frames=[0, 7, 14]).observation, rng=np.random.default_rng(0)).observation
    cloud = fuse(obs)
    plain = propose_objects(cloud, obs, ProposalConfig(masks=False, split="none"), rng=np.random.default_rng(0))
    props = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    assert len(props.objects) > len(plain.objects)

    def best_iou(proposals, name):
        best = 0.0
        for p in proposals.objects:
            for vi, v in enumerate(obs.views):
                vm = p.views[vi]
                if vm is not None:
                    m = v.masks[name] & (v.depth > 0)
                    best = max(best, (vm.mask & m).sum() / max((vm.mask | m).sum(), 1))
        return best

    # The chenille stems lie below the plane found (the shelf floor has little depth): left out.
    for name in ("i_am_a_bunny_book", "kleenex_tissue_box", "laugh_out_loud_joke_book"):
        assert best_iou(props, name) >= 0.5 > best_iou(plain, name) - 0.2, name
