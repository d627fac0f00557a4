"""Property-based fuzzing of every loader of user files (issue 8, item 1).

The scene loader (``scene.json`` and its PNG/NPY images), the importers (arc2017, apc2016,
tum), the graspnet ``.npy`` loader and the plan.json / truth.json readers get damaged and
mistyped inputs; each must load (valid input) or raise a ``DualgraspError`` whose message
names the file (and the field, for a ``scene.json`` error), never another exception. A CLI
sample checks exit code 2, one ``error:`` line and no partial output.

The cases are built by tests/fuzz_cases.py, which benchmarks/robustness.py also uses.
Each ``@example`` is a regression for a bug the fuzzing found (see docs/robustness.md).
"""

from __future__ import annotations

import itertools
import json
import pickle
from pathlib import Path

import fuzz_cases as fc
import numpy as np
import pytest
from cli_helpers import (  # noqa: F401
    _restore_root_logger,
    assert_input_error,
    assert_nothing_written,
    run,
)
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from dualgrasp.errors import DualgraspError, InputError, SceneError
from dualgrasp.evaluation.score import load_plan_document, score_plan
from dualgrasp.grasps.graspset import GraspSet, load_graspnet_npy
from dualgrasp.io.images import read_depth
from dualgrasp.io.scene_format import load_scene, save_scene
from dualgrasp.scene import DEPTH_MEDIAN_LIMITS_M as DEPTH_LIMITS
from dualgrasp.sim.truth import load_truth


def fuzz(n: int):
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return fc.write_scene(tmp_path_factory.mktemp("template") / "scene")


@pytest.fixture
def fresh(tmp_path, template):
    """``fresh()``: a new copy of the valid template scene for one example."""
    counter = itertools.count()

    def make(src: Path = template) -> Path:
        return fc.copy_tree(src, tmp_path / f"case{next(counter)}")

    return make


def check(fn, *, need_field: bool = True, error_type: type = DualgraspError) -> fc.Outcome:
    o = fc.outcome(fn, need_field=need_field)
    assert o.kind in ("ok", "error"), o.detail
    if o.kind == "error":
        assert isinstance(o.exc, error_type), o.detail
    return o


def check_scene(root: Path, field_prefix: str | None = None) -> fc.Outcome:
    o = check(lambda: load_scene(root), error_type=SceneError)
    if o.kind == "error" and field_prefix is not None and o.exc.path.name == "scene.json" and o.exc.field:
        assert o.exc.field.startswith(field_prefix), (field_prefix, o.detail)
    return o


# ----------------------------------------------------------------------------------------- scene images


def test_template_scene_is_valid(template):
    obs = load_scene(template)
    assert [v.name for v in obs.views] == ["cam0", "cam1"]
    assert obs.views[0].background_depth is not None and "box" in obs.views[0].masks


@fuzz(150)
@given(key=st.sampled_from(fc.IMAGE_FIELDS), cam=st.sampled_from([0, 1]),
       truncate=st.none() | st.integers(0, 4000),
       flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8))
@example(key="color", cam=0, truncate=33, flips=[])       # IHDR only
@example(key="depth", cam=0, truncate=8, flips=[])        # signature only
@example(key="depth", cam=0, truncate=None, flips=[(16, 255), (17, 255)])  # width 2**32-ish in IHDR
def test_damaged_images(fresh, key, cam, truncate, flips):
    assume(truncate is not None or flips)
    root = fresh()
    doc = fc.scene_doc(root)
    if key not in doc["cameras"][cam] and key != "masks.box" or (key == "masks.box" and cam == 1):
        cam = 0
    p = fc.image_path(root, doc, cam, key)
    p.write_bytes(fc.damage(p.read_bytes(), truncate_at=truncate, flips=flips))
    o = check_scene(root, "cameras")
    if o.kind == "error":
        assert o.exc.path == p, o.detail
        assert o.exc.field == f"cameras[{cam}].{key}", o.detail


#: (image field, PNG variant) pairs that are valid input; every other pair must be refused.
ACCEPTED = {("color", "rgb8"), ("color", "rgba8"), ("depth", "gray16"), ("background_depth", "gray16")} | {
    ("masks.box", v) for v in ("gray8", "gray16", "gray1", "gray2", "gray4", "palette8", "palette4")}


@pytest.mark.parametrize("variant", sorted(fc.PNG_VARIANTS))
@pytest.mark.parametrize("key", fc.IMAGE_FIELDS)
def test_wrong_kinds_of_image(fresh, key, variant):
    root = fresh()
    p = fc.image_path(root, fc.scene_doc(root), 0, key)
    p.write_bytes(fc.PNG_VARIANTS[variant](fc.W, fc.H))
    o = check_scene(root, "cameras")
    assert o.kind == ("ok" if (key, variant) in ACCEPTED else "error"), (key, variant, o.detail)
    if o.kind == "error":
        assert o.exc.path == p and o.exc.field == f"cameras[0].{key}", o.detail


def test_npy_depth_with_a_damaged_header(fresh):
    """Regression: a header with its closing brace blanked made numpy raise tokenize.TokenError."""
    root = fresh()
    p = fc.image_path(root, fc.scene_doc(root), 1, "depth")
    data = p.read_bytes()
    p.write_bytes(fc.damage(data, flips=[(data.index(b"}"), 32)]))
    o = check_scene(root)
    assert o.kind == "error" and o.exc.path == p and o.exc.field == "cameras[1].depth", o.detail


@pytest.mark.parametrize("kind", [k for k in fc.DEPTH_KINDS if k != "values"])
@pytest.mark.parametrize("key", ["depth", "background_depth"])
def test_npy_depth_kinds(fresh, kind, key):
    """Every odd .npy as depth (camera 1 has .npy depth) or as background (written as .npy)."""
    root = fresh()
    doc = fc.scene_doc(root)
    cam = doc["cameras"][1]
    name = f"{key}.npy"
    (root / name).write_bytes(fc.depth_array(kind))
    cam[key] = name
    fc.write_doc(root, doc)
    o = check_scene(root, "cameras")
    valid = {"float16", "float64", "big_endian", "fortran"} | ({"all_zero", "all_nan"} if key == "background_depth"
                                                               else set())
    assert o.kind == ("ok" if kind in valid else "error"), (kind, o.detail)
    if o.kind == "error":
        assert o.exc.path == root / name and o.exc.field == f"cameras[1].{key}", o.detail


@fuzz(40)
@given(value=st.sampled_from(fc.DEPTH_VALUES) | st.floats(allow_nan=True, allow_infinity=True),
       fraction=st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.0]) | st.floats(0, 1))
@example(value=float("nan"), fraction=1.0)
@example(value=-1e-3, fraction=0.01)
@example(value=-3.4028235677973366e+38, fraction=0.1)  # float64 negative beyond float32: was silently "no depth"
def test_npy_depth_values(fresh, value, fraction):
    """NaN/inf are "no depth", negative is an error, all invalid is an error."""
    root = fresh()
    p = fc.image_path(root, fc.scene_doc(root), 1, "depth")
    data = fc.depth_array("values", value, fraction)
    p.write_bytes(data)
    d = np.load(p) * 1.0
    o = check_scene(root, "cameras")
    with np.errstate(over="ignore"):
        d32 = d.astype(np.float32)
    if np.any(d[np.isfinite(d)] < 0):
        assert o.kind == "error" and "negative" in o.detail, o.detail
    elif not np.any(np.isfinite(d32) & (d32 > 0)):
        assert o.kind == "error" and "no valid pixel" in o.detail, o.detail
    elif not DEPTH_LIMITS[0] <= np.median(d32[np.isfinite(d32) & (d32 > 0)].astype(np.float64)) <= DEPTH_LIMITS[1]:
        assert o.kind == "error" and "depth_scale" in o.detail and "median depth" in o.detail, o.detail
    else:
        assert o.kind == "ok", o.detail


# ----------------------------------------------------------------------------------------- Python entry points
# make_view and save_scene (issue 16, item 4): bad input raises only the project's exceptions.


_ARRAYS = st.sampled_from(["ok", "float", "int64", "bool", "2d", "4ch", "empty", "list", "none", "str", "1x1",
                           "nan", "object"])


def _array(kind: str, shape: tuple[int, ...], fill: float, dtype=np.float32):
    if kind == "ok":
        with np.errstate(over="ignore"):  # a fill beyond float32 is +-inf: a case make_view must handle
            return np.full(shape, fill, dtype=dtype)
    return {"float": np.full(shape, 0.5), "int64": np.full(shape, 3, dtype=np.int64),
            "bool": np.ones(shape, dtype=bool), "2d": np.zeros(shape[:2]), "4ch": np.zeros((*shape[:2], 4)),
            "empty": np.zeros((0, 0)), "list": np.full(shape, fill).tolist(), "none": None, "str": "depth.png",
            "1x1": np.zeros((1, 1, 3)), "nan": np.full(shape, np.nan), "object": np.full(shape, None, dtype=object),
            }[kind]


@fuzz(150)
@given(color=_ARRAYS, depth=_ARRAYS, depth_value=st.sampled_from([0.8, 0.0, -1.0, 1e-5, 0.05, 8.0, 800.0, 1e30,
                                                                  float("inf")]) | st.floats(allow_nan=True),
       K=st.sampled_from(["ok", "zeros", "nan", "2x2", "str", "huge"]), T=st.sampled_from(["ok", "scaled", "nan", "3x3"]),
       name=st.sampled_from(["cam", "", None, 3, "é x"]), scale=st.sampled_from([None, 1e-4, 0.0, -1.0]))
@example(color="ok", depth="ok", depth_value=800.0, K="ok", T="ok", name="cam", scale=None)  # millimetres as metres
@example(color="ok", depth="ok", depth_value=1e-5, K="ok", T="ok", name="cam", scale=1e-4)
def test_make_view_fuzz(color, depth, depth_value, K, T, name, scale):
    from dualgrasp.scene import make_view

    h, w = 24, 32
    Ks = {"ok": fc.K_DEFAULT if hasattr(fc, "K_DEFAULT") else np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]]),
          "zeros": np.zeros((3, 3)), "nan": np.full((3, 3), np.nan), "2x2": np.eye(2), "str": "K",
          "huge": np.array([[1e308, 0, 16], [0, 1e308, 12], [0, 0, 1]])}
    Ts = {"ok": np.eye(4), "scaled": np.diag([2.0, 2.0, 2.0, 1.0]), "nan": np.full((4, 4), np.nan), "3x3": np.eye(3)}
    args = dict(color=_array(color, (h, w, 3), 128, np.uint8), depth=_array(depth, (h, w), depth_value),
                K=Ks[K], T_base_cam=Ts[T], depth_scale=scale)
    o = fc.outcome(lambda: make_view(name, **args))
    assert o.kind != "crash", o.detail
    if o.kind == "ok":
        return
    with np.errstate(over="ignore"):
        metres = float(np.float32(depth_value)) * (1.0 if scale is None else scale)  # as make_view reads it
    if (color, depth, K, T, name) == ("ok", "ok", "ok", "ok", "cam") and (scale is None or scale > 0) \
            and np.isfinite(metres) and metres > 0 and not DEPTH_LIMITS[0] <= metres <= DEPTH_LIMITS[1]:
        assert "depth_scale" in o.detail and "median depth" in o.detail, o.detail


@fuzz(60)
@given(depth_value=st.sampled_from([0.8, 6.0, 6.6, 9.331, 70.0, 0.0]) | st.floats(0.0, 100.0),
       far=st.sampled_from([0.0, 6.6, 9.331, 70.0, 700.0, float("inf")]),
       scale=st.sampled_from([None, 1e-4, 2e-4, 1e-3, 0.0, -1.0, float("nan"), "x"]),
       fmt=st.sampled_from(["png", "npy", "PNG", "tiff", None]))
@example(depth_value=0.8, far=9.331, scale=1e-4, fmt="png")  # the TUM frame: was a bare ValueError
@example(depth_value=0.8, far=9.331, scale=None, fmt="png")
def test_save_scene_fuzz(tmp_path_factory, tiny_observation, depth_value, far, scale, fmt):
    depth = np.full((24, 32), depth_value, dtype=np.float32)
    depth[0, 0] = far
    built = fc.outcome(lambda: tiny_observation(depth=depth))
    assert built.kind != "crash", built.detail
    assume(built.kind == "ok")
    obs = tiny_observation(depth=depth)
    out = tmp_path_factory.mktemp("save") / "scene"
    o = fc.outcome(lambda: save_scene(obs, out, depth_format=fmt, depth_scale=scale))
    assert o.kind != "crash", o.detail
    if o.kind == "ok":
        back = load_scene(out).views[0].depth
        tol = 1e-6 if fmt == "npy" else 0.5 * (scale if isinstance(scale, float) else 1e-2) + 1e-6
        assert np.abs(back - obs.views[0].depth).max() <= tol
    else:
        assert not out.exists()
        if fmt == "png" and scale is None:
            assert "depth_format='npy'" in o.detail, o.detail  # only a depth beyond any 16-bit scale fails


# ----------------------------------------------------------------------------------------- scene.json


def _template_paths() -> list[tuple]:
    doc = {"schema": "dualgrasp.scene/1", "cameras": [
        {"name": "cam0", "width": 32, "height": 24, "K": fc.K, "T_base_cam": fc.pose(0).tolist(), "depth_scale": 1e-4,
         "color": "c", "depth": "d", "background_depth": "b", "masks": {"box": "m"}},
        {"name": "cam1", "width": 32, "height": 24, "K": fc.K, "T_base_cam": fc.pose(1).tolist(), "depth_scale": 1.0,
         "color": "c", "depth": "d"}],
        "workspace": {"min": [-1.0, -1.0, -0.5], "max": [1.0, 1.0, 1.0]}, "meta": {"by": "fuzz"}}
    return fc.paths_of(doc)


SCENE_PATHS = _template_paths()


@fuzz(300)
@given(path=st.sampled_from(SCENE_PATHS), op=st.sampled_from(fc.JSON_OPS), value=st.sampled_from(fc.JSON_VALUES))
@example(path=("cameras", 0, "color"), op="set", value="x" * 300)  # ENAMETOOLONG from Path.is_file
@example(path=(), op="extra", value="")  # unknown key "": the message named no field
def test_scene_json_mutations(fresh, path, op, value):
    root = fresh()
    doc = fc.scene_doc(root)
    try:
        new = fc.mutate(doc, path, op, value)
    except (KeyError, IndexError, TypeError):
        assume(False)
    fc.write_doc(root, new)
    top = str(path[0]) if path else ""
    o = check_scene(root, top or None)
    if o.kind == "error" and o.exc.path.name == "scene.json" and path and op != "extra":
        assert o.exc.field, o.detail


@pytest.mark.parametrize("text", fc.RAW_JSON, ids=[f"raw{i}" for i in range(len(fc.RAW_JSON))])
def test_scene_json_raw_text(fresh, text):
    """Regressions: an integer over 4300 digits (ValueError) and 100000 nested arrays (RecursionError)."""
    root = fresh()
    (root / "scene.json").write_text(text, encoding="utf-8", errors="surrogatepass")
    o = check_scene(root)
    assert o.kind == "error" and o.exc.path == root / "scene.json", o.detail


def test_scene_json_not_utf8_and_binary(fresh):
    for data in (b"\xff\xfe{}", bytes(range(256)), b"\x00" * 100):
        root = fresh()
        (root / "scene.json").write_bytes(data)
        o = check_scene(root)
        assert o.kind == "error" and o.exc.path == root / "scene.json", o.detail


@fuzz(60)
@given(fx=st.floats(-1e3, 1e6) | st.sampled_from([0.0, float("nan"), float("inf"), 1e308]),
       fy=st.floats(-1e3, 1e6), cx=st.floats(-100, 200), cy=st.floats(-100, 200),
       skew=st.sampled_from([0.0, 0.0, 1.0]),
       kind=st.sampled_from(fc.TRANSFORM_KINDS), a=st.floats(-4, 4), b=st.floats(-4, 4), c=st.floats(-4, 4))
@example(fx=30.0, fy=30.0, cx=33.0, cy=12.0, skew=0.0, kind="rigid", a=0.0, b=0.0, c=0.0)    # cx outside
@example(fx=30.0, fy=30.0, cx=16.0, cy=12.0, skew=0.0, kind="singular", a=0.1, b=0.0, c=0.0)
@example(fx=30.0, fy=30.0, cx=16.0, cy=12.0, skew=0.0, kind="perturbed", a=3e-4, b=0.0, c=0.0)  # within tolerance
def test_calibrations(fresh, fx, fy, cx, cy, skew, kind, a, b, c):
    root = fresh()
    doc = fc.scene_doc(root)
    doc["cameras"][0]["K"] = [[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    doc["cameras"][0]["T_base_cam"] = fc.transform(kind, a, b, c)
    fc.write_doc(root, doc)
    o = check_scene(root, "cameras[0]")
    k_ok = np.isfinite(fx) and fx > 0 and fy > 0 and skew <= 1e-9 * fx and 0 <= cx <= fc.W and 0 <= cy <= fc.H
    t_ok = kind == "rigid" or (kind == "perturbed" and abs(a) <= 4e-4)  # |R^T R - I| ~ 2a
    t_bad = kind not in ("rigid", "perturbed") or abs(a) > 2e-3
    if k_ok and t_ok:
        assert o.kind == "ok", o.detail
    elif not k_ok:
        assert o.kind == "error" and o.exc.field.startswith("cameras[0].K"), o.detail
    elif t_bad:
        assert o.kind == "error" and o.exc.field.startswith("cameras[0].T_base_cam"), o.detail


FILE_CHARS = st.characters(blacklist_categories=("Cs",), blacklist_characters="/\x00\\")


@fuzz(40)
@given(names=st.lists(st.text(st.characters(blacklist_categories=("Cs",)), max_size=30), min_size=2, max_size=2),
       stems=st.lists(st.text(FILE_CHARS, min_size=1, max_size=30).filter(lambda s: s not in (".", "..")),
                      min_size=2, max_size=2, unique=True),
       dirname=st.text(FILE_CHARS, min_size=1, max_size=30).filter(lambda s: s not in (".", "..")))
@example(names=["front left", "右カメラ 💥"], stems=["a b", "ü x"], dirname="my scene é")
def test_unicode_and_spaces_in_names_and_paths(tmp_path, names, stems, dirname):
    root = tmp_path / "u" / dirname
    if root.exists():
        import shutil

        shutil.rmtree(root)
    fc.write_scene(root, names=tuple(names), stems=tuple(stems))
    o = check_scene(root, "cameras")
    if not all(names):
        assert o.kind == "error" and "name" in o.exc.field, o.detail
    elif names[0] == names[1]:
        assert o.kind == "error" and o.exc.field == "cameras", o.detail
    else:
        assert o.kind == "ok", o.detail
        obs = load_scene(root)
        again = load_scene(save_scene(obs, tmp_path / "u" / f"{dirname}.copy", force=True))
        assert [v.name for v in again.views] == names


# ----------------------------------------------------------------------------------------- importers


def importer_case(tmp: Path, fmt: str, op: str, index: int, arg: int, text: str, variant: str, distractor: str):
    root = fc.write_importer_source(fmt, tmp)
    files = sorted(p for p in root.iterdir() if p.is_file())
    target = files[index % len(files)]
    if op == "delete":
        target.unlink()
    elif op == "truncate":
        target.write_bytes(fc.damage(target.read_bytes(), truncate_at=arg))
    elif op == "flip":
        target.write_bytes(fc.damage(target.read_bytes(), flips=[(arg, arg * 7 + 1), (arg * 13, 0)]))
    elif op == "text":
        target.write_text(text, encoding="utf-8", errors="replace")
    elif op == "image":
        target.write_bytes(fc.PNG_VARIANTS[variant](fc.W, fc.H))
    elif op == "distractor":
        (root / distractor).write_bytes(fc.DISTRACTORS[distractor])
    return root


@fuzz(200)
@given(fmt=st.sampled_from(fc.IMPORTER_FORMATS),
       op=st.sampled_from(["delete", "truncate", "flip", "text", "image", "distractor"]),
       index=st.integers(0, 50), arg=st.integers(0, 5000), text=st.sampled_from(fc.TEXT_VARIANTS),
       variant=st.sampled_from(sorted(fc.PNG_VARIANTS)), distractor=st.sampled_from(sorted(fc.DISTRACTORS)))
@example(fmt="arc2017", op="distractor", index=0, arg=0, text="", variant="rgb8",
         distractor="camera-x.intrinsics.txt")  # IndexError sorting camera files by their number
@example(fmt="arc2017", op="text", index=1, arg=0, text="nan nan nan\nnan nan nan\nnan nan nan\n", variant="rgb8",
         distractor="README.txt")  # bin-position.txt of NaN: the workspace error named no file
def test_importers(tmp_path, fmt, op, index, arg, text, variant, distractor):
    tmp = tmp_path / f"{fmt}-{op}-{index}-{arg}-{abs(hash((text, variant, distractor))) % 10**8}"
    assume(not tmp.exists())
    root = importer_case(tmp, fmt, op, index, arg, text, variant, distractor)
    o = check(lambda: fc.run_importer(fmt, root), need_field=False, error_type=InputError)
    if o.kind == "error":
        assert o.exc.path == root or root in o.exc.path.parents, o.detail


def test_importer_error_names_the_intrinsics_file(tmp_path):
    """Regression: a bad K in camera-N.intrinsics.txt was reported against camera-N.pose.txt."""
    from dualgrasp.io.importers import import_arc2017

    root = fc.write_importer_source("arc2017", tmp_path / "arc")
    (root / "camera-1.intrinsics.txt").write_text("30 0 99\n0 30 12\n0 0 1\n")
    with pytest.raises(SceneError) as info:
        import_arc2017(root)
    assert info.value.path == root / "camera-1.intrinsics.txt" and info.value.field == "K"


def test_valid_importer_sources_import(tmp_path):
    for fmt in fc.IMPORTER_FORMATS:
        imported = fc.run_importer(fmt, fc.write_importer_source(fmt, tmp_path / fmt))
        assert len(imported.observation.views) >= 1


# ----------------------------------------------------------------------------------------- grasps


class _Evil:
    """Unpickling this creates a file: proof that a loader unpickled."""

    marker: Path | None = None

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_grasp_loader_never_unpickles(tmp_path):
    marker = tmp_path / "unpickled"
    _Evil.marker = marker
    for name, data in (("pickle.npy", pickle.dumps(_Evil())),
                       ("object.npy", fc.npy_bytes(np.array([_Evil()], dtype=object), allow_pickle=True))):
        p = tmp_path / name
        p.write_bytes(data)
        o = check(lambda: load_graspnet_npy(p), error_type=InputError)
        assert o.kind == "error" and o.exc.path == p and o.exc.field == "grasps", o.detail
        o = check(lambda: read_depth(p, 1.0), error_type=SceneError)  # a depth .npy is never unpickled either
        assert o.kind == "error" and o.exc.path == p, o.detail
    assert not marker.exists()


@fuzz(200)
@given(kind=st.sampled_from(fc.GRASP_KINDS), n=st.integers(0, 6), column=st.integers(0, 16),
       value=st.sampled_from([float("nan"), float("inf"), -1.0, 0.0, 1e200, 1e308, -1e-9, 0.5]) | st.floats(),
       cut=st.integers(0, 2000), flips=st.lists(st.tuples(st.integers(0, 5000), st.integers(0, 255)), max_size=6))
@example(kind="npz", n=3, column=0, value=0.0, cut=0, flips=[])             # np.load gave an NpzFile
@example(kind="value", n=1, column=4, value=1e200, cut=0, flips=[])         # overflow in the rotation check
@example(kind="huge_header", n=0, column=0, value=0.0, cut=0, flips=[])     # (10**9, 17) header: MemoryError
@example(kind="flipped", n=5, column=0, value=0.0, cut=0, flips=[(69, 32)])  # header "}" blanked: TokenError
def test_grasp_files(tmp_path, kind, n, column, value, cut, flips):
    p = tmp_path / "grasps.npy"
    p.write_bytes(fc.grasp_file(kind, n, column=column, value=value, cut=cut, flips=flips))
    result = []
    o = check(lambda: result.append(load_graspnet_npy(p)), error_type=InputError)
    if o.kind == "error":
        assert o.exc.path == p and o.exc.field == "grasps", o.detail
    else:
        g = result[0]
        assert isinstance(g, GraspSet)
        assert np.all(np.isfinite(g.to_array()))
        assert np.all(g.widths <= 0.08 + 1e-9) and np.all(g.widths >= 0)
        assert np.all(g.object_ids >= -1)
    if kind in ("object", "pickle", "npz", "structured", "complex", "wrong_columns", "3d", "scalar", "text",
                "huge_header", "not_rotation", "negative_width") and not (kind == "negative_width" and n == 0) \
            and not (kind == "not_rotation" and n == 0):
        assert o.kind == "error", (kind, o.detail)


def test_missing_and_unreachable_grasp_files(tmp_path):
    for p in (tmp_path / "nope.npy", tmp_path / ("x" * 300 + ".npy"), tmp_path):
        o = check(lambda: load_graspnet_npy(p), error_type=InputError)
        assert o.kind == "error", o.detail


# ----------------------------------------------------------------------------------------- plan.json / truth.json

PLAN_PATHS = fc.paths_of(fc.plan_doc())
TRUTH_PATHS = fc.paths_of(fc.truth_doc())


def test_valid_plan_and_truth_score(tmp_path):
    (tmp_path / "plan.json").write_text(json.dumps(fc.plan_doc()))
    (tmp_path / "truth.json").write_text(json.dumps(fc.truth_doc()))
    verdict = score_plan(load_truth(tmp_path), load_plan_document(tmp_path))
    assert verdict.success, verdict.reasons


def _load_and_score(d: Path):
    score_plan(load_truth(d), load_plan_document(d))


@fuzz(300)
@given(which=st.sampled_from(["plan", "truth"]), data=st.data(), op=st.sampled_from(fc.JSON_OPS),
       value=st.sampled_from(fc.JSON_VALUES))
@example(which="truth", data=None, op="set", value=[[1, 2], [3]])  # ragged T_base_object: numpy ValueError
@example(which="truth", data=None, op="set", value=[])             # no objects: part_at raised ValueError
@example(which="plan", data=None, op="set", value=1e308)           # object centre 1e308: infeasible cost matrix
def test_plan_and_truth_mutations(tmp_path, which, data, op, value):
    doc = fc.plan_doc() if which == "plan" else fc.truth_doc()
    paths = PLAN_PATHS if which == "plan" else TRUTH_PATHS
    if data is None:  # the explicit examples: truth objects / T_base_object
        path = (("objects", 0, "center", 0) if which == "plan" else
                ("objects",) if value == [] else ("objects", 0, "T_base_object"))
    else:
        path = data.draw(st.sampled_from(paths))
    try:
        new = fc.mutate(doc, path, op, value)
    except (KeyError, IndexError, TypeError):
        assume(False)
    d = tmp_path / f"{which}-{abs(hash((path, op, repr(value)))) % 10**9}"
    assume(not d.exists())
    d.mkdir()
    (d / "plan.json").write_text(json.dumps(new if which == "plan" else fc.plan_doc()))
    (d / "truth.json").write_text(json.dumps(new if which == "truth" else fc.truth_doc()))
    o = check(lambda: _load_and_score(d), need_field=False, error_type=InputError)
    if o.kind == "error":
        assert o.exc.path == d / f"{which}.json", o.detail


@pytest.mark.parametrize("text", fc.RAW_JSON, ids=[f"raw{i}" for i in range(len(fc.RAW_JSON))])
@pytest.mark.parametrize("which", ["plan", "truth"])
def test_plan_and_truth_raw_text(tmp_path, which, text):
    p = tmp_path / f"{which}.json"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    loader = load_plan_document if which == "plan" else load_truth
    o = check(lambda: loader(p), need_field=False, error_type=InputError)
    assert o.kind == "error" and o.exc.path == p, o.detail


# ----------------------------------------------------------------------------------------- CLI sample


def _damage_scene(root: Path, how: str) -> Path:
    doc = fc.scene_doc(root)
    if how == "truncated_png":
        p = fc.image_path(root, doc, 0, "color")
        p.write_bytes(p.read_bytes()[:60])
        return p
    if how == "rgb16_color":
        p = fc.image_path(root, doc, 0, "color")
        p.write_bytes(fc.PNG_VARIANTS["rgb16"](fc.W, fc.H))
        return p
    if how == "npz_depth":
        p = fc.image_path(root, doc, 1, "depth")
        p.write_bytes(fc.depth_array("npz"))
        return p
    if how == "huge_int":
        (root / "scene.json").write_text('{"schema": "dualgrasp.scene/1", "cameras": [{"width": ' + "9" * 5000 + "}]}")
        return root / "scene.json"
    if how == "deep":
        (root / "scene.json").write_text("[" * 100_000)
        return root / "scene.json"
    if how == "non_rigid":
        doc["cameras"][1]["T_base_cam"] = fc.transform("scaled", 0.1)
        fc.write_doc(root, doc)
        return root / "scene.json"
    raise ValueError(how)


@pytest.mark.parametrize("how", ["truncated_png", "rgb16_color", "npz_depth", "huge_int", "deep", "non_rigid"])
def test_cli_plan_on_a_bad_scene(fresh, tmp_path, capsys, how):
    root = fresh()
    named = _damage_scene(root, how)
    out = tmp_path / "plan out"
    code, stdout, err = run(capsys, ["plan", root, "--task", "Open the bottle", "--out", out])
    assert_input_error(code, stdout, err, named)
    assert_nothing_written(out)


def test_cli_import_and_grasps_and_score(tmp_path, capsys, template):
    src = fc.write_importer_source("arc2017", tmp_path / "arc src")
    (src / "camera-0.intrinsics.txt").write_text("nan 0 16\n0 30 12\n0 0 1\n")
    out = tmp_path / "imported"
    code, stdout, err = run(capsys, ["import", "arc2017", src, out])
    assert_input_error(code, stdout, err, src / "camera-0.intrinsics.txt", "K")
    assert_nothing_written(out)

    src = fc.write_importer_source("tum", tmp_path / "tum src")
    (src / "1305031102.color.png").write_bytes(fc.PNG_VARIANTS["empty_0x0"](0, 0))
    code, stdout, err = run(capsys, ["import", "tum", src, out, "--intrinsics", "30,30,16,12"])
    assert_input_error(code, stdout, err, src / "1305031102.color.png")
    assert_nothing_written(out)

    for name, data in (("g.npy", fc.grasp_file("npz")), ("p.npy", pickle.dumps([1, 2])),
                       ("t.npy", fc.grasp_file("truncated", cut=100))):
        bad = tmp_path / name
        bad.write_bytes(data)
        out = tmp_path / "grasps out"
        code, stdout, err = run(capsys, ["grasps", template, "--grasps", bad, "--out", out])
        assert_input_error(code, stdout, err, bad, "grasps")
        assert_nothing_written(out)
        code, stdout, err = run(capsys, ["plan", template, "--task", "Open the bottle", "--grasps", bad, "--out", out])
        assert_input_error(code, stdout, err, bad)
        assert_nothing_written(out)

    d = tmp_path / "docs"
    d.mkdir()
    (d / "truth.json").write_text(json.dumps(fc.truth_doc()))
    (d / "plan.json").write_text('{"schema": ' + "1" * 5000 + "}")
    code, stdout, err = run(capsys, ["score", d, d])
    assert_input_error(code, stdout, err, d / "plan.json")
    truth = fc.truth_doc()
    truth["objects"][0]["T_base_object"] = [[1, 2], [3]]
    (d / "truth.json").write_text(json.dumps(truth))
    (d / "plan.json").write_text(json.dumps(fc.plan_doc()))
    code, stdout, err = run(capsys, ["score", d, d])
    assert_input_error(code, stdout, err, d / "truth.json", "T_base_object")
