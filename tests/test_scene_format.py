"""The scene directory format: round trips, and every loader/make_view error path.

Every bad input must raise :class:`SceneError` (a :class:`DualgraspError`) whose message
names the offending file and the field inside it.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from dualgrasp.errors import DualgraspError, InputError, OutputError, SceneError
from dualgrasp.io.scene_format import SCHEMA, load_scene, save_scene
from dualgrasp.scene import Observation, Workspace, make_view

from conftest import TINY_HEIGHT, TINY_K, TINY_WIDTH, tiny_pose

H, W = TINY_HEIGHT, TINY_WIDTH


# --------------------------------------------------------------------------- helpers


def scene_json(scene: Path) -> Path:
    return scene / "scene.json"


def read_doc(scene: Path) -> dict:
    return json.loads(scene_json(scene).read_text())


def write_doc(scene: Path, doc: dict, **dump_kwargs) -> None:
    scene_json(scene).write_text(json.dumps(doc, **dump_kwargs))


def edit_doc(scene: Path, edit) -> dict:
    doc = read_doc(scene)
    edit(doc)
    write_doc(scene, doc)
    return doc


def camera_file(scene: Path, key: str, index: int = 0) -> Path:
    return scene / read_doc(scene)["cameras"][index][key]


def load_error(path: Path, *parts: str) -> SceneError:
    """Load ``path``, expect a SceneError whose message contains every one of ``parts``."""
    with pytest.raises(SceneError) as info:
        load_scene(path)
    exc = info.value
    assert isinstance(exc, DualgraspError)
    msg = str(exc)
    for part in parts:
        assert part in msg, f"{part!r} not in error message {msg!r}"
    return exc


def random_depth(seed: int = 1, lo: float = 0.3, hi: float = 2.5, holes: float = 0.1) -> np.ndarray:
    """Depth with non-trivial sub-millimetre values and some missing pixels."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(lo, hi, size=(H, W)).astype(np.float32)
    d[rng.random((H, W)) < holes] = 0.0
    return d


def png16(path: Path, arr: np.ndarray) -> None:
    Image.fromarray(np.asarray(arr, dtype=np.uint16)).save(path, format="PNG")


# --------------------------------------------------------------------------- round trips


def test_png_depth_round_trip_within_half_a_unit(tiny_scene):
    depth = random_depth()
    scene = tiny_scene(depth=depth, depth_format="png", depth_scale=1e-4)
    doc = read_doc(scene)
    assert doc["schema"] == SCHEMA
    assert doc["cameras"][0]["depth_scale"] == 1e-4
    assert doc["cameras"][0]["depth"].endswith(".png")
    with Image.open(scene / doc["cameras"][0]["depth"]) as img:
        assert img.mode.startswith("I;16")
    loaded = load_scene(scene).views[0]
    assert loaded.depth.dtype == np.float32
    np.testing.assert_array_equal(loaded.depth > 0, depth > 0)
    err = np.abs(loaded.depth.astype(np.float64) - depth.astype(np.float64))
    # Quantisation to 0.1 mm rounds by at most half a unit; float32 adds ~1e-7 m at 2.5 m.
    assert err.max() <= 0.5e-4 + 1e-6
    assert err.max() > 1e-6  # the random depth really was quantised (the test would catch a no-op)


def test_png_depth_round_trip_other_scale(tiny_scene):
    depth = random_depth(seed=2, hi=6.0)
    loaded = load_scene(tiny_scene(depth=depth, depth_scale=1e-3)).views[0]
    assert np.abs(loaded.depth - depth).max() <= 0.5e-3 + 1e-6


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.floats(min_value=0.0, max_value=6.5, allow_nan=False, width=32), min_size=1,
                       max_size=H * W // 2 - 1),
       scale=st.sampled_from([1e-4, 2e-4, 1e-3]))
def test_png_depth_quantisation_property(tmp_path_factory, tiny_observation, values, scale):
    """Any depth in 0..6.5 m comes back within half a depth unit; zeros stay zeros. (Most pixels
    are at 0.8 m: a median depth under 2 cm is refused as the wrong unit.)"""
    flat = np.full(H * W, 0.8, dtype=np.float32)
    flat[: len(values)] = values
    depth = flat.reshape(H, W)
    out = tmp_path_factory.mktemp("prop") / "s"
    save_scene(tiny_observation(depth=depth), out, depth_scale=scale)
    loaded = load_scene(out).views[0].depth
    assert np.abs(loaded.astype(np.float64) - depth).max() <= 0.5 * scale + 1e-6
    assert np.all(loaded[depth == 0] == 0)


def test_npy_depth_round_trip_is_exact(tiny_scene):
    depth = random_depth(seed=3)
    scene = tiny_scene(depth=depth, depth_format="npy")
    doc = read_doc(scene)
    assert doc["cameras"][0]["depth"].endswith(".npy")
    assert doc["cameras"][0]["depth_scale"] == 1.0
    loaded = load_scene(scene).views[0]
    np.testing.assert_array_equal(loaded.depth, depth)


@pytest.mark.parametrize("depth_format", ["png", "npy"])
def test_background_depth_round_trip(tiny_scene, depth_format):
    bg = random_depth(seed=4, lo=0.9, hi=1.2, holes=0.05)
    scene = tiny_scene(background=bg, depth_format=depth_format)
    assert "background_depth" in read_doc(scene)["cameras"][0]
    loaded = load_scene(scene).views[0]
    assert loaded.background_depth is not None
    tol = 0.0 if depth_format == "npy" else 0.5e-4 + 1e-6
    assert np.abs(loaded.background_depth - bg).max() <= tol
    np.testing.assert_array_equal(loaded.background_depth > 0, bg > 0)


def test_no_background_stays_none(tiny_scene):
    scene = tiny_scene()
    assert "background_depth" not in read_doc(scene)["cameras"][0]
    assert load_scene(scene).views[0].background_depth is None


def test_workspace_round_trip(tiny_scene):
    lo, hi = [-0.25, -0.5, 0.125], [0.75, 0.5, 1.5]
    obs = load_scene(tiny_scene(workspace=(lo, hi)))
    assert obs.workspace is not None
    np.testing.assert_array_equal(obs.workspace.min, lo)
    np.testing.assert_array_equal(obs.workspace.max, hi)
    assert load_scene(tiny_scene("no_ws")).workspace is None


def test_meta_kept(tiny_scene):
    scene = tiny_scene(meta={"source": "unit test", "n": 3})
    assert load_scene(scene).meta == {"source": "unit test", "n": 3}


def test_observation_meta_merged_with_save_meta(tmp_path, tiny_observation):
    obs = tiny_observation(meta={"importer": "x", "keep": 1})
    save_scene(obs, tmp_path / "s", meta={"importer": "y", "extra": [1, 2]})
    assert load_scene(tmp_path / "s").meta == {"importer": "y", "keep": 1, "extra": [1, 2]}


def test_round_trip_keeps_cameras_colors_and_calibration(tmp_path, tiny_observation):
    obs = tiny_observation(cameras=("left cam", "left_cam", "right"))  # names that sanitise alike
    save_scene(obs, tmp_path / "s")
    loaded = load_scene(tmp_path / "s")
    assert [v.name for v in loaded.views] == ["left cam", "left_cam", "right"]
    for a, b in zip(obs.views, loaded.views):
        np.testing.assert_array_equal(a.color, b.color)
        np.testing.assert_allclose(b.camera.K, a.camera.K, rtol=0, atol=0)
        np.testing.assert_allclose(b.T_base_cam, a.T_base_cam, rtol=0, atol=1e-12)
        assert (b.width, b.height) == (W, H)


def test_load_accepts_the_scene_json_path_itself(tiny_scene):
    scene = tiny_scene()
    assert load_scene(scene_json(scene)).views[0].name == "cam0"


def test_save_refuses_to_overwrite_without_force(tmp_path, tiny_observation):
    obs = tiny_observation()
    save_scene(obs, tmp_path / "s")
    with pytest.raises(OutputError, match="--force"):
        save_scene(obs, tmp_path / "s")
    save_scene(tiny_observation(cameras=("other",)), tmp_path / "s", force=True)
    assert load_scene(tmp_path / "s").views[0].name == "other"
    assert not list(tmp_path.glob(".s.*"))


# --------------------------------------------------------------------------- loader error paths


def test_missing_scene_json(tmp_path):
    empty = tmp_path / "empty_scene"
    empty.mkdir()
    load_error(empty, str(empty / "scene.json"), "not found")


def test_nonexistent_scene_dir(tmp_path):
    load_error(tmp_path / "nope", str(tmp_path / "nope" / "scene.json"), "not found")


def test_invalid_json(tiny_scene):
    scene = tiny_scene()
    scene_json(scene).write_text('{"schema": "dualgrasp.scene/1",\n  "cameras": [,]}')
    load_error(scene, str(scene_json(scene)), "invalid JSON", "line 2")


def test_scene_json_not_utf8(tiny_scene):
    scene = tiny_scene()
    scene_json(scene).write_bytes(b'{"schema": "\xff\xfe"}')
    load_error(scene, str(scene_json(scene)), "cannot read")


def test_top_level_not_an_object(tiny_scene):
    scene = tiny_scene()
    scene_json(scene).write_text("[1, 2]")
    load_error(scene, str(scene_json(scene)), "JSON object")


@pytest.mark.parametrize("schema", ["dualgrasp.scene/2", None, 1])
def test_wrong_schema_version(tiny_scene, schema):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.__setitem__("schema", schema))
    load_error(scene, str(scene_json(scene)), "schema", "dualgrasp.scene/1")


@pytest.mark.parametrize("key", ["K", "T_base_cam", "width", "depth_scale", "color", "depth", "name"])
def test_missing_camera_field(tiny_scene, key):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0].pop(key))
    load_error(scene, str(scene_json(scene)), f"cameras[0].{key}", "required")


def test_missing_cameras(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.pop("cameras"))
    load_error(scene, str(scene_json(scene)), "cameras", "required")


def test_no_cameras(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.__setitem__("cameras", []))
    load_error(scene, str(scene_json(scene)), "cameras")


def test_unknown_camera_field(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("depth_scael", 0.001))
    load_error(scene, str(scene_json(scene)), "cameras[0].depth_scael", "unknown field")


def test_unknown_top_level_field(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.__setitem__("worksapce", {"min": [0, 0, 0], "max": [1, 1, 1]}))
    load_error(scene, str(scene_json(scene)), "worksapce", "unknown field")


@pytest.mark.parametrize("K", [
    [[30, 0, 16], [0, 30, 12]],
    [[30, 0, 16, 0], [0, 30, 12, 0], [0, 0, 1, 0]],
    [[30, 0], [0, 30], [0, 0]],
])
def test_K_not_3x3(tiny_scene, K):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("K", K))
    load_error(scene, str(scene_json(scene)), "cameras[0].K", "3x3")


@pytest.mark.parametrize("fx, fy", [(0.0, 30.0), (-30.0, 30.0), (30.0, 0.0), (30.0, -1.0)])
def test_K_nonpositive_focal_length(tiny_scene, fx, fy):
    scene = tiny_scene()

    def edit(d):
        d["cameras"][0]["K"][0][0] = fx
        d["cameras"][0]["K"][1][1] = fy

    edit_doc(scene, edit)
    load_error(scene, str(scene_json(scene)), "cameras[0].K", "focal")


@pytest.mark.parametrize("cx, cy", [(-1.0, 12.0), (40.0, 12.0), (16.0, -0.5), (16.0, 30.0)])
def test_principal_point_outside_image(tiny_scene, cx, cy):
    scene = tiny_scene()

    def edit(d):
        d["cameras"][0]["K"][0][2] = cx
        d["cameras"][0]["K"][1][2] = cy

    edit_doc(scene, edit)
    load_error(scene, str(scene_json(scene)), "cameras[0].K", "principal point", "32x24")


def test_K_with_skew_or_bad_last_row(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0]["K"].__setitem__(2, [0, 0, 2]))
    load_error(scene, str(scene_json(scene)), "cameras[0].K")


def _scaled(T):
    T = np.array(T)
    T[:3, :3] *= 1.1
    return T


def _reflected(T):
    T = np.array(T)
    T[:3, 0] *= -1.0  # det -1, still orthonormal
    return T


def _bad_last_row(T):
    T = np.array(T)
    T[3] = [0.0, 0.0, 0.1, 1.0]
    return T


@pytest.mark.parametrize("spoil", [_scaled, _reflected, _bad_last_row], ids=["scaled", "reflection", "last-row"])
def test_T_base_cam_not_rigid(tiny_scene, spoil):
    scene = tiny_scene()
    T = spoil(read_doc(scene)["cameras"][0]["T_base_cam"])
    if spoil is _reflected:
        assert np.linalg.det(T[:3, :3]) == pytest.approx(-1.0)
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("T_base_cam", T.tolist()))
    load_error(scene, str(scene_json(scene)), "cameras[0].T_base_cam", "rigid")


def test_T_base_cam_not_4x4(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("T_base_cam", d["cameras"][0]["T_base_cam"][:3]))
    load_error(scene, str(scene_json(scene)), "cameras[0].T_base_cam", "4x4")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("key, index", [("K", (0, 2)), ("T_base_cam", (1, 3))])
def test_non_finite_calibration(tiny_scene, key, index, value):
    scene = tiny_scene()
    doc = read_doc(scene)
    doc["cameras"][0][key][index[0]][index[1]] = value
    write_doc(scene, doc, allow_nan=True)
    assert "NaN" in scene_json(scene).read_text() or "Infinity" in scene_json(scene).read_text()
    load_error(scene, str(scene_json(scene)), f"cameras[0].{key}", "finite")


def test_non_finite_depth_scale(tiny_scene):
    scene = tiny_scene()
    doc = read_doc(scene)
    doc["cameras"][0]["depth_scale"] = math.nan
    write_doc(scene, doc, allow_nan=True)
    load_error(scene, str(scene_json(scene)), "cameras[0].depth_scale")


@pytest.mark.parametrize("scale", [0, -1e-4])
def test_nonpositive_depth_scale(tiny_scene, scale):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("depth_scale", scale))
    load_error(scene, str(scene_json(scene)), "cameras[0].depth_scale")


@pytest.mark.parametrize("key", ["color", "depth"])
def test_missing_image_file(tiny_scene, key):
    scene = tiny_scene()
    path = camera_file(scene, key)
    path.unlink()
    load_error(scene, str(path), f"cameras[0].{key}", "not found")


def test_missing_background_file(tiny_scene):
    scene = tiny_scene(background=True)
    path = camera_file(scene, "background_depth")
    path.unlink()
    load_error(scene, str(path), "cameras[0].background_depth", "not found")


@pytest.mark.parametrize("key", ["color", "depth"])
def test_truncated_png(tiny_scene, key):
    scene = tiny_scene(depth=random_depth(seed=5))
    path = camera_file(scene, key)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000
    path.write_bytes(data[: len(data) // 2])
    load_error(scene, str(path), f"cameras[0].{key}")


@pytest.mark.parametrize("key", ["color", "depth"])
def test_not_a_png(tiny_scene, key):
    scene = tiny_scene()
    path = camera_file(scene, key)
    path.write_bytes(b"this is not an image at all\n")
    load_error(scene, str(path), f"cameras[0].{key}")


def test_color_is_16bit_grayscale(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "color")
    png16(path, np.full((H, W), 1000))
    load_error(scene, str(path), "cameras[0].color", "8-bit RGB")


def test_color_is_8bit_grayscale(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "color")
    Image.fromarray(np.full((H, W), 100, dtype=np.uint8)).save(path)
    load_error(scene, str(path), "cameras[0].color", "8-bit RGB")


def test_color_is_16bit_rgb(tiny_scene):
    cv2 = pytest.importorskip("cv2")
    scene = tiny_scene()
    path = camera_file(scene, "color")
    rgb16 = np.random.default_rng(0).integers(0, 65536, size=(H, W, 3), dtype=np.uint16)
    assert cv2.imwrite(str(path), rgb16)
    assert path.read_bytes()[24] == 16  # IHDR bit depth: really a 16-bit PNG
    load_error(scene, str(path), "cameras[0].color", "8-bit")


def test_depth_is_8bit_rgb(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "depth")
    Image.fromarray(np.full((H, W, 3), 80, dtype=np.uint8), mode="RGB").save(path)
    load_error(scene, str(path), "cameras[0].depth", "16-bit")


def test_depth_is_8bit_gray(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "depth")
    Image.fromarray(np.full((H, W), 80, dtype=np.uint8)).save(path)
    load_error(scene, str(path), "cameras[0].depth", "16-bit")


def test_depth_with_unknown_suffix(tiny_scene):
    scene = tiny_scene()
    src = camera_file(scene, "depth")
    dst = src.with_suffix(".tiff")
    src.rename(dst)
    edit_doc(scene, lambda d: d["cameras"][0].__setitem__("depth", dst.name))
    load_error(scene, str(dst), "cameras[0].depth", ".tiff")


def test_color_depth_size_mismatch(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "depth")
    png16(path, np.full((H // 2, W // 2), 8000))
    load_error(scene, str(path), "cameras[0].depth", f"{W // 2}x{H // 2}", f"{W}x{H}")


def test_background_size_mismatch(tiny_scene):
    scene = tiny_scene(background=True)
    path = camera_file(scene, "background_depth")
    png16(path, np.full((H, W + 2), 9000))
    load_error(scene, str(path), "cameras[0].background_depth", f"{W + 2}x{H}")


@pytest.mark.parametrize("width, height", [(40, 24), (32, 20)])
def test_declared_size_differs_from_images(tiny_scene, width, height):
    scene = tiny_scene()

    def edit(d):
        d["cameras"][0]["width"] = width
        d["cameras"][0]["height"] = height

    edit_doc(scene, edit)
    exc = load_error(scene, "cameras[0].", f"{W}x{H}", f"{width}x{height}")
    assert exc.path is not None and exc.path.parent == scene and exc.path.name.endswith(".png")
    assert str(exc.path) in str(exc)


def test_depth_all_zero(tiny_scene):
    scene = tiny_scene()
    path = camera_file(scene, "depth")
    png16(path, np.zeros((H, W)))
    load_error(scene, str(path), "cameras[0].depth", "no valid pixel")


def test_npy_depth_all_nan(tiny_scene):
    scene = tiny_scene(depth_format="npy")
    path = camera_file(scene, "depth")
    assert path.suffix == ".npy"
    np.save(path, np.full((H, W), np.nan, dtype=np.float32))
    load_error(scene, str(path), "cameras[0].depth", "no valid pixel")


def test_npy_depth_negative(tiny_scene):
    scene = tiny_scene(depth_format="npy")
    path = camera_file(scene, "depth")
    d = np.full((H, W), 0.8, dtype=np.float32)
    d[3, 4] = -0.25
    np.save(path, d)
    load_error(scene, str(path), "cameras[0].depth", "negative", "-0.25")


def test_npy_depth_wrong_dtype_or_shape(tiny_scene):
    scene = tiny_scene(depth_format="npy")
    path = camera_file(scene, "depth")
    np.save(path, np.full((H, W), 8, dtype=np.int32))
    load_error(scene, str(path), "cameras[0].depth", "float")
    np.save(path, np.full((H, W, 1), 0.8, dtype=np.float32))
    load_error(scene, str(path), "cameras[0].depth")


def test_npy_depth_corrupt(tiny_scene):
    scene = tiny_scene(depth_format="npy")
    path = camera_file(scene, "depth")
    path.write_bytes(path.read_bytes()[:100])
    load_error(scene, str(path), "cameras[0].depth")


def test_npy_non_finite_values_become_zero(tiny_scene):
    scene = tiny_scene(depth_format="npy")
    path = camera_file(scene, "depth")
    d = np.full((H, W), 0.8, dtype=np.float32)
    d[0, 0], d[1, 1], d[2, 2] = np.nan, np.inf, -np.inf
    np.save(path, d)
    depth = load_scene(scene).views[0].depth
    assert np.all(np.isfinite(depth))
    assert depth[0, 0] == depth[1, 1] == depth[2, 2] == 0.0
    assert (depth > 0).sum() == H * W - 3


@pytest.mark.parametrize("lo, hi", [([0, 0, 0], [1, 1, 0]), ([0, 0, 0], [1, -1, 1]), ([1, 1, 1], [1, 1, 1])])
def test_empty_workspace(tiny_scene, lo, hi):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.__setitem__("workspace", {"min": lo, "max": hi}))
    load_error(scene, str(scene_json(scene)), "workspace", "empty")


def test_workspace_wrong_length(tiny_scene):
    scene = tiny_scene()
    edit_doc(scene, lambda d: d.__setitem__("workspace", {"min": [0, 0], "max": [1, 1, 1]}))
    load_error(scene, str(scene_json(scene)), "workspace.min")


def test_duplicate_camera_names(tiny_scene):
    scene = tiny_scene(cameras=("left", "right"))
    edit_doc(scene, lambda d: d["cameras"][1].__setitem__("name", "left"))
    load_error(scene, str(scene_json(scene)), "cameras", "unique", "left")


def test_error_names_the_right_camera_index(tiny_scene):
    scene = tiny_scene(cameras=("a", "b", "c"))
    edit_doc(scene, lambda d: d["cameras"][2]["K"][0].__setitem__(0, -5))
    exc = load_error(scene, str(scene_json(scene)), "cameras[2].K")
    assert exc.field == "cameras[2].K"
    assert "cameras[0]" not in str(exc) and "cameras[1]" not in str(exc)


# --------------------------------------------------------------------------- make_view (in-memory API)


def good_inputs(**overrides) -> dict:
    rng = np.random.default_rng(0)
    kw = dict(color=rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8),
              depth=np.full((H, W), 0.8, dtype=np.float32), K=TINY_K.copy(), T_base_cam=tiny_pose(0))
    kw.update(overrides)
    return kw


def view_error(*parts: str, name: str = "cam", **overrides) -> SceneError:
    with pytest.raises(SceneError) as info:
        make_view(name, **good_inputs(**overrides))
    msg = str(info.value)
    for part in parts:
        assert part in msg, f"{part!r} not in error message {msg!r}"
    return info.value


def test_make_view_accepts_good_input():
    v = make_view("cam", **good_inputs())
    assert (v.width, v.height) == (W, H)
    assert v.depth.dtype == np.float32 and v.color.dtype == np.uint8
    np.testing.assert_array_equal(v.camera_position, tiny_pose(0)[:3, 3])
    for arr in (v.color, v.depth, v.camera.K, v.T_base_cam):
        assert not arr.flags.writeable


@pytest.mark.parametrize("color", [
    np.zeros((H, W, 3), dtype=np.float32),
    np.zeros((H, W, 3), dtype=np.uint16),
    np.zeros((H, W), dtype=np.uint8),
    np.zeros((H, W, 4), dtype=np.uint8),
], ids=["float", "uint16", "gray", "rgba"])
def test_make_view_bad_color(color):
    view_error("camera 'cam'.color", "8-bit RGB", color=color)


def test_make_view_bad_depth_shape():
    view_error("camera 'cam'.depth", "single-channel", depth=np.full((H, W, 1), 0.8))
    view_error("camera 'cam'.depth", "registered", depth=np.full((H + 1, W), 0.8))


def test_make_view_depth_not_numeric():
    view_error("camera 'cam'.depth", "numeric", depth=np.full((H, W), "x"))


@pytest.mark.parametrize("K, words", [
    (np.eye(4), "3x3"),
    (np.array([[0.0, 0, 16], [0, 30, 12], [0, 0, 1]]), "focal"),
    (np.array([[30.0, 0, 16], [0, -30, 12], [0, 0, 1]]), "focal"),
    (np.array([[30.0, 0, np.nan], [0, 30, 12], [0, 0, 1]]), "NaN"),
    (np.array([[30.0, 0, 16], [0, 30, np.inf], [0, 0, 1]]), "NaN"),
    (np.array([[30.0, 0, 33], [0, 30, 12], [0, 0, 1]]), "principal point"),
    (np.array([[30.0, 0, 16], [0, 30, -2], [0, 0, 1]]), "principal point"),
    (np.array([[30.0, 2, 16], [0, 30, 12], [0, 0, 1]]), "skew"),
], ids=["4x4", "fx0", "fy<0", "nan", "inf", "cx", "cy", "skew"])
def test_make_view_bad_K(K, words):
    view_error("camera 'cam'.K", words, K=K)


@pytest.mark.parametrize("spoil, words", [
    (_scaled, "rigid"), (_reflected, "rigid"), (_bad_last_row, "rigid"),
    (lambda T: np.array(T)[:3], "4x4"),
    (lambda T: np.where(np.eye(4, dtype=bool), np.nan, T), "NaN"),
], ids=["scaled", "reflection", "last-row", "3x4", "nan"])
def test_make_view_bad_T(spoil, words):
    view_error("camera 'cam'.T_base_cam", words, T_base_cam=spoil(tiny_pose(0)))


def test_make_view_field_prefix_and_paths_in_message(tmp_path):
    exc = view_error(str(tmp_path / "rig.json"), "cameras[3].K", K=np.eye(2), field_prefix="cameras[3]",
                     scene_path=tmp_path / "rig.json")
    assert exc.field == "cameras[3].K" and exc.path == tmp_path / "rig.json"
    exc = view_error(str(tmp_path / "d.png"), "cameras[3].depth", depth=np.zeros((H, W)), field_prefix="cameras[3]",
                     depth_path=tmp_path / "d.png", scene_path=tmp_path / "rig.json")
    assert exc.path == tmp_path / "d.png"


def test_make_view_nearly_rigid_T_is_orthonormalised():
    T = tiny_pose(0)
    T[:3, :3] += 2e-4 * np.random.default_rng(1).standard_normal((3, 3))
    v = make_view("cam", **good_inputs(T_base_cam=T))
    R = v.T_base_cam[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R, tiny_pose(0)[:3, :3], atol=2e-3)


@pytest.mark.parametrize("fill", [0.0, np.nan, np.inf])
def test_make_view_no_valid_depth(fill):
    view_error("camera 'cam'.depth", "no valid pixel", depth=np.full((H, W), fill, dtype=np.float32))


def test_make_view_negative_depth():
    d = np.full((H, W), 0.8)
    d[5, 5] = -0.01
    view_error("camera 'cam'.depth", "negative", depth=d)


def test_make_view_non_finite_depth_becomes_zero():
    d = np.full((H, W), 0.8, dtype=np.float64)
    d[0, :4] = [np.nan, np.inf, -np.inf, 0.0]
    before = d.copy()
    v = make_view("cam", **good_inputs(depth=d))
    assert v.depth.dtype == np.float32
    assert np.all(np.isfinite(v.depth))
    np.testing.assert_array_equal(v.depth[0, :4], 0.0)
    assert (v.depth > 0).sum() == H * W - 4
    np.testing.assert_allclose(v.depth[v.depth > 0], 0.8, rtol=1e-7)
    np.testing.assert_array_equal(np.isnan(d), np.isnan(before))  # the caller's array is not modified


def test_make_view_background_depth():
    bg = np.full((H, W), 0.9, dtype=np.float32)
    bg[2, 3] = np.nan
    v = make_view("cam", **good_inputs(background_depth=bg))
    assert v.background_depth[2, 3] == 0.0 and v.background_depth[0, 0] == pytest.approx(0.9)
    view_error("camera 'cam'.background_depth", "shape", background_depth=np.full((H, W + 1), 0.9))
    neg = np.full((H, W), 0.9)
    neg[0, 0] = -1
    view_error("camera 'cam'.background_depth", "negative", background_depth=neg)


def test_make_view_tiny_image():
    view_error("camera 'cam'.color", "too small", color=np.zeros((1, W, 3), np.uint8), depth=np.ones((1, W)))


def test_make_view_empty_name():
    view_error(".name", name="")


def test_observation_rejects_duplicates_and_empty():
    v1 = make_view("a", **good_inputs())
    v2 = make_view("a", **good_inputs())
    with pytest.raises(SceneError, match=r"cameras.*unique.*'a'"):
        Observation((v1, v2))
    with pytest.raises(SceneError, match="cameras"):
        Observation(())
    assert len(Observation([v1]).views) == 1


@pytest.mark.parametrize("lo, hi", [([0, 0, 0], [0, 1, 1]), ([0, 0], [1, 1]), ([0, 0, np.nan], [1, 1, 1])])
def test_workspace_validation(lo, hi):
    with pytest.raises(SceneError, match="workspace"):
        Workspace(np.array(lo, float), np.array(hi, float))


def test_workspace_contains():
    ws = Workspace(np.zeros(3), np.ones(3))
    pts = np.array([[0.5, 0.5, 0.5], [1.0, 1.0, 1.0], [1.01, 0.5, 0.5], [-0.1, 0.5, 0.5]])
    np.testing.assert_array_equal(ws.contains(pts), [True, True, False, False])


# ----------------------------------------------------------------------------- depth units (issue 16, item 4)


def _rescale(scene: Path, factor: float) -> None:
    doc = read_doc(scene)
    for cam in doc["cameras"]:
        cam["depth_scale"] *= factor
    (scene / "scene.json").write_text(json.dumps(doc))


@pytest.mark.parametrize("factor, likely", [(1e4, 1e-4), (1e-3, 1e-4)])
def test_depth_in_the_wrong_unit_is_an_error_naming_depth_scale(tiny_scene, factor, likely):
    scene = tiny_scene()  # a plane at 0.8 m, 1e-4 m per unit
    _rescale(scene, factor)
    with pytest.raises(SceneError) as err:
        load_scene(scene)
    e = err.value
    assert e.field == "cameras[0].depth_scale" and e.path.name == "scene.json"
    msg = str(e)
    assert f"with depth_scale {1e-4 * factor:g}" in msg and f"the likely depth_scale is {likely:g}" in msg
    assert f"{0.8 * factor:.3g} m" in msg and "0.80 m" in msg


@pytest.mark.parametrize("factor", [10.0, 0.1])
def test_depth_ten_times_off_is_a_warning_naming_depth_scale(tiny_scene, caplog, factor):
    scene = tiny_scene()
    _rescale(scene, factor)
    with caplog.at_level(logging.WARNING, logger="dualgrasp"):
        obs = load_scene(scene)
    assert obs.views[0].depth.max() == pytest.approx(0.8 * factor, rel=1e-3)
    [rec] = [r for r in caplog.records if "depth_scale" in r.getMessage()]
    msg = rec.getMessage()
    assert "cameras[0].depth_scale" in msg and "the likely depth_scale is 0.0001" in msg


def test_make_view_checks_the_depth_unit(tiny_observation, caplog):

    color = np.zeros((24, 32, 3), np.uint8)
    K = np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]])
    with pytest.raises(SceneError) as err:  # millimetres given as metres
        make_view("cam", color=color, depth=np.full((24, 32), 800.0), K=K, T_base_cam=np.eye(4))
    assert err.value.field == "camera 'cam'.depth"
    assert "depth_scale" in str(err.value) and "800 m" in str(err.value) and "0.001 times" in str(err.value)
    with caplog.at_level(logging.WARNING, logger="dualgrasp"):
        make_view("cam", color=color, depth=np.full((24, 32), 0.08), K=K, T_base_cam=np.eye(4), depth_scale=1e-5)
    assert any("the likely depth_scale is 0.0001" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="dualgrasp"):
        make_view("cam", color=color, depth=np.full((24, 32), 0.8), K=K, T_base_cam=np.eye(4))
    assert not caplog.records


def test_fusion_names_depth_scale_when_no_point_is_in_the_workspace(tiny_observation):
    from dualgrasp.geometry.fusion import fuse

    # The plane at 0.8 m under a camera at z = 1 m lies at z = 0.2 m; the box holds it.
    box = ((-1.0, -1.0, 0.1), (1.0, 1.0, 0.3))
    assert len(fuse(tiny_observation(workspace=box)).points)
    depth = np.full((24, 32), 0.08, dtype=np.float32)  # ten times too shallow: z = 0.92 m
    with pytest.raises(SceneError) as err:
        fuse(tiny_observation(depth=depth, workspace=box))
    msg = str(err.value)
    assert "no point of any camera lies inside the workspace" in msg and "depth_scale" in msg
    assert "10 times as deep" in msg and "median depth 0.08 m" in msg


def test_save_scene_picks_a_depth_scale_that_fits(tiny_observation, tmp_path):
    depth = np.full((24, 32), 0.8, dtype=np.float32)
    depth[0, :4] = 9.331  # as the TUM frame's far wall
    obs = tiny_observation(depth=depth)
    out = save_scene(obs, tmp_path / "auto")
    assert read_doc(out)["cameras"][0]["depth_scale"] == 2e-4
    assert load_scene(out).views[0].depth.max() == pytest.approx(9.331, abs=1e-4)
    with pytest.raises(InputError) as err:
        save_scene(obs, tmp_path / "fixed", depth_scale=1e-4)
    msg = str(err.value)
    assert err.value.field == "depth_scale" and "9.331 m" in msg and "depth_scale=0.0002 fits" in msg
    assert "cam0" in msg and not (tmp_path / "fixed").exists()
    for bad in (0.0, -1e-4, float("nan")):
        with pytest.raises(InputError, match="depth_scale"):
            save_scene(obs, tmp_path / "bad", depth_scale=bad)
    with pytest.raises(InputError, match="depth_format"):
        save_scene(obs, tmp_path / "bad", depth_format="tiff")
    deep = np.full((24, 32), 0.8, dtype=np.float32)
    deep[0, 0] = 900.0
    with pytest.raises(InputError, match="depth_format='npy'"):
        save_scene(tiny_observation(depth=deep), tmp_path / "deep")
    assert load_scene(save_scene(tiny_observation(depth=deep), tmp_path / "npy", depth_format="npy")).views[0].depth[0, 0] == 900.0


def test_concurrent_writes_run_on_threads_finish_all_and_raise_the_first_failure(tmp_path):
    import threading

    from dualgrasp.io.atomic import concurrent_writes
    from dualgrasp.io.images import read_color, write_color_png

    threads = []

    def write(path, rgb):
        threads.append(threading.current_thread().name)
        write_color_png(path, rgb)

    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    with pytest.raises(TypeError):
        with concurrent_writes(workers=2) as submit:
            for i in range(5):
                submit(write, tmp_path / f"{i}.png", rgb)
            submit(write, tmp_path / "bad.png", rgb.astype(np.complex64))  # Pillow cannot encode it
    assert all(name.startswith("dualgrasp-write") for name in threads) and len(threads) == 6
    for i in range(5):  # every other write finished, whole
        assert np.array_equal(read_color(tmp_path / f"{i}.png"), rgb)
    assert not (tmp_path / "bad.png").exists()


def test_concurrent_writes_wait_for_their_writes_when_the_body_fails(tmp_path):
    from dualgrasp.io.atomic import concurrent_writes
    from dualgrasp.io.images import write_color_png

    rgb = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(KeyError):
        with concurrent_writes() as submit:
            for i in range(4):
                submit(write_color_png, tmp_path / f"{i}.png", rgb)
            raise KeyError("the body's own error wins")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0.png", "1.png", "2.png", "3.png"]
