"""Benchmark: dualgrasp fusion + object proposals against the same steps in Open3D.

Input: the real two-camera ARC 2017 sample (``data/real/arc2017_tote_2cam``, two 640x480
RGB-D views, the tote box as workspace, empty-tote background depth).

Timed, image decoding excluded, no ICP refinement:

* dualgrasp: ``fuse(obs)`` then ``propose_objects(cloud, obs, rng=default_rng(0))``.
* Open3D: per view ``RGBDImage.create_from_color_and_depth`` + ``PointCloud.create_from_rgbd_image``,
  concatenate, crop to the workspace box, ``voxel_down_sample``, ``estimate_normals`` (KNN),
  ``orient_normals_towards_camera_location`` (once, after merging, towards camera 0),
  ``segment_plane``, drop its inliers, ``cluster_dbscan`` on the rest, and drop clusters smaller
  than dualgrasp's ``min_points``. The ``o3d.geometry.Image`` inputs, intrinsics and extrinsics
  are built before timing, just as dualgrasp's images are already decoded.

The two run alternately (A, B, A, B, ...) so machine noise hits both alike. Peak memory is the
peak RSS of a separate child process (``--child``) that only loads the scene and runs the
dualgrasp part. The script reports targets as PASS/FAIL and always exits 0.

Run from the repository root::

    .venv/bin/python benchmarks/fusion.py [--repeats 25] [--warmup 3] [--json out.json] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import json
import os
import pstats
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import scipy

import dualgrasp
from dualgrasp.geometry.fusion import FusionConfig, fuse
from dualgrasp.geometry.proposals import ProposalConfig, propose_objects
from dualgrasp.io.importers import import_arc2017
from dualgrasp.scene import Observation

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (REPO, fmt_ms, kb_to_mb, machine_info, measure_child, module_version,  # noqa: E402
                     parse_timing_args, print_child_memory, print_header, proc_status_kb, reproduce_command, start,
                     summarize_ms, timing_parser, write_json)

DEFAULT_DATA = REPO / "data" / "real" / "arc2017_tote_2cam"

#: Targets from the issue.
TARGET_SPEEDUP = 2.0  # Open3D median / dualgrasp median must be at least this
TARGET_MEDIAN_MS = 150.0  # dualgrasp median must be below this
TARGET_PEAK_MB = 500.0  # dualgrasp child peak RSS must be below this (MB = 10^6 bytes)

#: dualgrasp runs done by the memory child (the peak is per run; a few runs catch any growth).
CHILD_RUNS = 3

OPEN3D_MISSING_HINT = ("install it with `pip install -e '.[bench]'`; Open3D also needs the system library "
                       "libusb-1.0 to import (Debian/Ubuntu: `apt-get install libusb-1.0-0`)")


# --------------------------------------------------------------------------------------------
# Pipelines
# --------------------------------------------------------------------------------------------



#: Open3D estimates normals by k-NN PCA (its standard way); dualgrasp uses per-pixel normals
#: from the organised depth image, with a voxel-neighbourhood PCA only where those are missing.
OPEN3D_NORMAL_KNN = 16

def load_observation(data: Path) -> Observation:
    """Read and decode the sample (not timed)."""
    return import_arc2017(data).observation


def run_dualgrasp(obs: Observation) -> dict[str, Any]:
    """The timed dualgrasp work: fusion then proposals. Returns counts for the report."""
    cloud = fuse(obs)
    proposals = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    plane = proposals.plane
    return {
        "fused_points": len(cloud),
        "plane_inliers": None if plane is None else plane.num_inliers,
        "num_objects": len(proposals.objects),
        "object_sizes": [o.num_points for o in proposals.objects],
    }


@dataclass(frozen=True)
class Open3DInputs:
    """Everything Open3D needs, built outside the timed region."""

    o3d: Any
    views: tuple[tuple[Any, Any, Any, np.ndarray], ...]  # (color Image, depth Image, intrinsic, extrinsic)
    bbox: Any
    orient_towards: np.ndarray
    voxel_size: float
    knn: int
    depth_trunc: float
    plane_distance: float
    plane_iterations: int
    eps: float
    dbscan_min_points: int
    min_cluster_size: int


def import_open3d() -> tuple[Any | None, str | None]:
    """``(module, None)``, or ``(None, reason)`` when Open3D cannot be imported."""
    try:
        import open3d as o3d  # noqa: PLC0415 - optional, and kept out of the memory child
    except Exception as exc:  # ImportError, or OSError when libusb-1.0 is missing
        return None, f"{type(exc).__name__}: {exc}"
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d, None


def build_open3d_inputs(o3d: Any, obs: Observation, fusion: FusionConfig, proposals: ProposalConfig,
                        dbscan_min_points: int) -> Open3DInputs:
    """Wrap the decoded images as ``o3d.geometry.Image`` and the calibration as Open3D expects it."""
    views = []
    for v in obs.views:
        color = o3d.geometry.Image(np.ascontiguousarray(v.color, dtype=np.uint8))
        depth = o3d.geometry.Image(np.ascontiguousarray(v.depth, dtype=np.float32))  # metres
        cam = v.camera
        intrinsic = o3d.camera.PinholeCameraIntrinsic(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
        extrinsic = np.linalg.inv(v.T_base_cam)  # Open3D wants world-to-camera
        views.append((color, depth, intrinsic, extrinsic))
    ws = obs.workspace
    if ws is None:
        raise SystemExit("the benchmark scene has no workspace box")
    return Open3DInputs(
        o3d=o3d,
        views=tuple(views),
        bbox=o3d.geometry.AxisAlignedBoundingBox(ws.min.astype(np.float64), ws.max.astype(np.float64)),
        orient_towards=np.asarray(obs.views[0].camera_position, dtype=np.float64),
        voxel_size=fusion.voxel_size,
        knn=OPEN3D_NORMAL_KNN,
        depth_trunc=fusion.max_depth,
        plane_distance=proposals.plane_distance,
        plane_iterations=proposals.plane_iterations,
        eps=proposals.cluster_tolerance,
        dbscan_min_points=dbscan_min_points,
        min_cluster_size=proposals.min_points,
    )


def run_open3d(inp: Open3DInputs) -> dict[str, Any]:
    """The timed Open3D work, the same steps as :func:`run_dualgrasp`."""
    o3d = inp.o3d
    merged = o3d.geometry.PointCloud()
    for color, depth, intrinsic, extrinsic in inp.views:
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, depth, depth_scale=1.0, depth_trunc=inp.depth_trunc, convert_rgb_to_intensity=False)
        merged += o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic, extrinsic)
    cloud = merged.crop(inp.bbox).voxel_down_sample(inp.voxel_size)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(inp.knn))
    cloud.orient_normals_towards_camera_location(inp.orient_towards)
    _, inliers = cloud.segment_plane(distance_threshold=inp.plane_distance, ransac_n=3,
                                     num_iterations=inp.plane_iterations)
    rest = cloud.select_by_index(inliers, invert=True)
    labels = np.asarray(rest.cluster_dbscan(eps=inp.eps, min_points=inp.dbscan_min_points))
    # Same minimum object size as dualgrasp's ProposalConfig.min_points.
    sizes = np.bincount(labels[labels >= 0]) if np.any(labels >= 0) else np.zeros(0, dtype=np.int64)
    kept = np.sort(sizes[sizes >= inp.min_cluster_size])[::-1]
    return {
        "fused_points": len(cloud.points),
        "plane_inliers": len(inliers),
        "num_objects": int(len(kept)),
        "object_sizes": [int(s) for s in kept],
        "dbscan_clusters_before_size_filter": int(len(sizes)),
        "dbscan_noise_points": int(np.sum(labels < 0)),
    }


# --------------------------------------------------------------------------------------------
# Measurement
# --------------------------------------------------------------------------------------------


def timed(fn: Callable[[], dict[str, Any]]) -> tuple[float, dict[str, Any]]:
    """Run ``fn`` once; ``(milliseconds, its result)``. Garbage is collected before, untimed."""
    gc.collect()
    t0 = time.perf_counter()
    out = fn()
    return (time.perf_counter() - t0) * 1e3, out


def benchmark(obs: Observation, o3d_inputs: Open3DInputs | None, warmup: int,
              repeats: int) -> dict[str, dict[str, Any]]:
    """Alternate dualgrasp (A) and Open3D (B): A, B, A, B, ... The first ``warmup`` pairs are dropped."""
    impls: dict[str, Callable[[], dict[str, Any]]] = {"dualgrasp": lambda: run_dualgrasp(obs)}
    seed = None
    if o3d_inputs is not None:
        impls["open3d"] = lambda: run_open3d(o3d_inputs)
        seed = getattr(getattr(o3d_inputs.o3d.utility, "random", None), "seed", None)
    times: dict[str, list[float]] = {name: [] for name in impls}
    last: dict[str, dict[str, Any]] = {}
    for i in range(warmup + repeats):
        for name, fn in impls.items():
            if name == "open3d" and seed is not None:
                seed(0)  # deterministic RANSAC in segment_plane, set outside the timed call
            ms, last[name] = timed(fn)
            if i >= warmup:
                times[name].append(ms)
    return {name: {**summarize_ms(times[name]), "result": last[name]} for name in impls}


def child_main(data: Path) -> int:
    """``--child``: load the scene, run only the dualgrasp part, print memory facts as JSON.
    Returns the exit status, 0."""
    obs = load_observation(data)
    hwm_loaded = proc_status_kb("VmHWM")
    result = {}
    for _ in range(CHILD_RUNS):
        result = run_dualgrasp(obs)
    print(json.dumps({
        "vmhwm_after_load_kb": hwm_loaded,
        "vmhwm_kb": proc_status_kb("VmHWM"),
        "self_ru_maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        "runs": CHILD_RUNS,
        "fused_points": result.get("fused_points"),
    }))
    return 0


def measure_child_memory(data: Path) -> dict[str, Any]:
    """Peak RSS of a child process running only the dualgrasp part (see ``_common.measure_child``:
    call this before the parent grows; the child's own ``VmHWM`` is reported as a cross-check)."""
    out, child = measure_child(__file__, ["--child", "--data", str(data)], report_children_before=True)
    if child is not None:
        out.update({
            "child_vmhwm_mb": kb_to_mb(child["vmhwm_kb"]),
            "child_vmhwm_after_load_mb": kb_to_mb(child["vmhwm_after_load_kb"]),
            "child_runs": child["runs"],
        })
    return out


def profile_dualgrasp(obs: Observation, runs: int) -> dict[str, Any]:
    """cProfile ``runs`` dualgrasp runs; per-run cumulative ms of its main sub-steps."""
    run_dualgrasp(obs)  # warm
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(runs):
        run_dualgrasp(obs)
    prof.disable()
    stats = pstats.Stats(prof)
    # (function, file, nesting level in the call tree) in call order.
    wanted = [
        ("fuse", "fusion.py", 0),
        ("backproject_view", "fusion.py", 1),
        ("_valid_depth_mask", "fusion.py", 2), ("_pixel_normals", "fusion.py", 2), ("_background_mask", "fusion.py", 2),
        ("voxel_downsample", "pointcloud.py", 1), ("mean", "pointcloud.py", 1),
        ("grid_normals", "pointcloud.py", 1), ("orient_normals_towards", "pointcloud.py", 1),
        ("propose_objects", "proposals.py", 0),
        ("fit_support_plane", "proposals.py", 1), ("cluster_points", "proposals.py", 1),
        ("_view_masks", "proposals.py", 1), ("oriented_box", "proposals.py", 1),
    ]
    entries = stats.stats.items()  # type: ignore[attr-defined]  # {(file, line, func): (cc, nc, tt, ct, callers)}
    cumulative: dict[str, float] = {}
    for name, fname, level in wanted:
        ct = sum(v[3] for (path, _line, func), v in entries
                 if func == name and path.endswith(fname) and "dualgrasp" in path)
        if ct > 0:
            cumulative["  " * level + f"{fname[:-3]}.{name}"] = ct * 1e3 / runs
    total = cumulative.get("fusion.fuse", 0.0) + cumulative.get("proposals.propose_objects", 0.0)
    top = sorted(entries, key=lambda kv: -kv[1][2])[:12]
    return {
        "runs": runs,
        "total_ms_per_run": total,
        "cumulative_ms_per_run": cumulative,
        "top_self_time_ms_per_run": [(f"{Path(path).name}:{line}({func})", v[2] * 1e3 / runs)
                                     for (path, line, func), v in top],
    }


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def fusion_machine_info(o3d: Any | None) -> dict[str, Any]:
    import cv2  # noqa: PLC0415 - dualgrasp depends on it; imported only for its version here

    return machine_info({
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "opencv": cv2.__version__,
        "open3d": None if o3d is None else o3d.__version__,
        "dualgrasp": module_version(dualgrasp),
    })


def versions_line(m: dict[str, Any]) -> str:
    return (f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, opencv {m['opencv']}, "
            f"open3d {m['open3d'] or '-'}, dualgrasp {m['dualgrasp']}")


def check_targets(dg: dict[str, Any], peer: dict[str, Any] | None, mem: dict[str, Any]) -> list[dict[str, Any]]:
    targets = []
    if peer is None:
        targets.append({"target": f"speed-up (Open3D/dualgrasp) >= {TARGET_SPEEDUP:g}x", "value": None,
                        "status": "SKIP"})
    else:
        speedup = peer["median_ms"] / dg["median_ms"]
        targets.append({"target": f"speed-up (Open3D/dualgrasp) >= {TARGET_SPEEDUP:g}x", "value": speedup,
                        "status": "PASS" if speedup >= TARGET_SPEEDUP else "FAIL"})
    targets.append({"target": f"dualgrasp median < {TARGET_MEDIAN_MS:g} ms", "value": dg["median_ms"],
                    "status": "PASS" if dg["median_ms"] < TARGET_MEDIAN_MS else "FAIL"})
    peak = mem.get("peak_rss_mb")
    targets.append({"target": f"dualgrasp peak RSS < {TARGET_PEAK_MB:g} MB", "value": peak,
                    "status": "SKIP" if peak is None else ("PASS" if peak < TARGET_PEAK_MB else "FAIL")})
    return targets


def print_report(rep: dict[str, Any]) -> None:
    print_header(rep, "dualgrasp benchmark: fusion + object proposals vs Open3D", 72, versions_line(rep["machine"]))
    sc = rep["scene"]
    print(f"scene     : {sc['path']} ({sc['views']} views, {sc['size']}), workspace "
          f"{sc['workspace_min']} .. {sc['workspace_max']} m")
    print(f"protocol  : {rep['warmup']} warm-up + {rep['repeats']} timed runs each, alternating "
          f"dualgrasp/Open3D; image decoding excluded; no ICP refinement")
    print()
    dg = rep["dualgrasp"]
    print(f"dualgrasp : {fmt_ms(dg)}")
    peer = rep.get("open3d")
    if peer is not None:
        print(f"Open3D    : {fmt_ms(peer)}")
        print(f"speed-up  : Open3D / dualgrasp = {peer['median_ms'] / dg['median_ms']:.2f}x (ratio of medians)")
    else:
        print(f"Open3D    : peer comparison SKIPPED: {rep['open3d_skipped']}")
    print()
    r = dg["result"]
    print(f"{'':26}{'dualgrasp':>12}{'Open3D':>12}")
    rows = [("fused cloud points", "fused_points"), ("support-plane inliers", "plane_inliers"),
            ("proposals / clusters", "num_objects")]
    for label, key in rows:
        pv = "-" if peer is None else peer["result"][key]
        print(f"  {label:24}{r[key]!s:>12}{pv!s:>12}")
    print(f"  dualgrasp object sizes  : {r['object_sizes']}")
    if peer is not None:
        pr = peer["result"]
        print(f"  Open3D cluster sizes    : {pr['object_sizes']}")
        print(f"  (DBSCAN: {pr['dbscan_clusters_before_size_filter']} clusters before the size filter, "
              f"{pr['dbscan_noise_points']} noise points)")
    print()
    print_child_memory(rep["memory"], "dualgrasp child", "scene load + {child_runs} runs", "child_vmhwm_after_load_mb",
                       " (Linux counts the pre-exec image); trust VmHWM")
    print()
    print("notes:")
    for note in rep["notes"]:
        print(f"  - {note}")
    prof = rep.get("profile")
    if prof is not None:
        print()
        print(f"dualgrasp cProfile ({prof['runs']} runs, profiler overhead included; "
              f"{prof['total_ms_per_run']:.1f} ms per run):")
        for k, v in prof["cumulative_ms_per_run"].items():
            share = 100 * v / prof["total_ms_per_run"]
            print(f"  {k:36}{v:8.1f} ms  {share:5.1f}%  (cumulative)")
        print("  top self time:")
        for k, v in prof["top_self_time_ms_per_run"]:
            print(f"    {k:60}{v:8.1f} ms")
    print()
    print("targets:")
    for t in rep["targets"]:
        val = "-" if t["value"] is None else f"{t['value']:.2f}"
        print(f"  [{t['status']}] {t['target']:42} measured {val}")


def notes(dbscan_min_points: int, min_cluster: int, orient_cam: str, with_open3d: bool) -> list[str]:
    if not with_open3d:
        return ["Peak RSS counts the whole child process: interpreter, imports and the decoded scene included."]
    return [
        "Open3D's clustering is cluster_dbscan (density-based), used as Euclidean clustering: "
        f"eps = dualgrasp's cluster_tolerance, min_points={dbscan_min_points} (every point is a core point, so "
        f"DBSCAN reduces to single-linkage clustering at eps), then clusters under {min_cluster} points "
        "(dualgrasp's min_points) are dropped, inside the timed region.",
        f"Open3D normals are oriented once, after merging, towards {orient_cam}'s centre (the cheaper of the two "
        "options; surfaces that only the other camera sees may end up pointing away from it). dualgrasp orients "
        "each normal towards the camera that saw its voxel.",
        "dualgrasp does more work than the Open3D chain: it drops flying pixels on depth edges, labels "
        "static background from the empty-tote depth images, keeps only points above the plane, and computes "
        "oriented boxes and per-view 2-D masks of every proposal. The background step is why the counts differ: "
        "without ICP the two cameras' tote floors are ~9 cm apart, so Open3D removes one floor and clusters the "
        "other floor and the tote walls as 'objects'.",
        "Both use all cores: Open3D through OpenMP, dualgrasp through cKDTree(workers=-1) and BLAS.",
        "Speed-up = Open3D median / dualgrasp median; > 1 means dualgrasp is faster.",
        "Peak RSS counts the whole child process: interpreter, imports and the decoded scene included.",
    ]


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = timing_parser(__doc__, repeats=(25, "timed runs per implementation"),
                      warmup=(3, "untimed warm-up runs per implementation"))
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="ARC 2017 two-camera folder (default: the sample)")
    p.add_argument("--dbscan-min-points", type=int, default=1,
                   help="Open3D cluster_dbscan min_points (default 1: plain Euclidean clustering)")
    p.add_argument("--profile", action="store_true",
                   help="also cProfile the dualgrasp part (10 runs) and print where its time goes")
    p.add_argument("--skip-open3d", action="store_true", help="do not run the Open3D comparison")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # memory-measurement child
    return parse_timing_args(p, argv)


def main(argv: list[str] | None = None) -> int:
    argv, args = start(argv, parse_args)
    if args.child:
        return child_main(args.data)

    # First, while this process is still small (see measure_child_memory).
    memory = measure_child_memory(args.data)

    if args.skip_open3d:
        o3d, o3d_error = None, "--skip-open3d given"
    else:
        o3d, o3d_error = import_open3d()
        if o3d_error is not None:
            o3d_error = f"open3d could not be imported ({o3d_error}); {OPEN3D_MISSING_HINT}"
    machine = fusion_machine_info(o3d)

    obs = load_observation(args.data)
    fusion_cfg, proposal_cfg = FusionConfig(), ProposalConfig()
    o3d_inputs = None if o3d is None else build_open3d_inputs(o3d, obs, fusion_cfg, proposal_cfg,
                                                              args.dbscan_min_points)
    results = benchmark(obs, o3d_inputs, args.warmup, args.repeats)
    profile = profile_dualgrasp(obs, 10) if args.profile else None

    v0 = obs.views[0]
    report: dict[str, Any] = {
        "machine": machine,
        "command": reproduce_command(__file__, argv),
        "scene": {
            "path": os.path.relpath(args.data.resolve(), REPO),
            "views": len(obs.views),
            "size": f"{v0.width}x{v0.height}",
            "workspace_min": [round(float(x), 4) for x in obs.workspace.min],
            "workspace_max": [round(float(x), 4) for x in obs.workspace.max],
        },
        "warmup": args.warmup,
        "repeats": args.repeats,
        "parameters": {
            "voxel_size": fusion_cfg.voxel_size,
            "open3d_normal_knn": OPEN3D_NORMAL_KNN,
            "depth_trunc": fusion_cfg.max_depth,
            "plane_distance": proposal_cfg.plane_distance,
            "plane_iterations": proposal_cfg.plane_iterations,
            "cluster_eps": proposal_cfg.cluster_tolerance,
            "dbscan_min_points": args.dbscan_min_points,
            "min_cluster_size": proposal_cfg.min_points,
            "open3d_normal_orientation": f"after merging, towards {v0.name}",
        },
        "dualgrasp": results["dualgrasp"],
        "open3d": results.get("open3d"),
        "open3d_skipped": o3d_error,
        "memory": memory,
        "profile": profile,
        "notes": notes(args.dbscan_min_points, proposal_cfg.min_points, v0.name, o3d is not None),
        "load_average_at_end": list(os.getloadavg()),
    }
    report["speedup"] = (None if report["open3d"] is None
                         else report["open3d"]["median_ms"] / report["dualgrasp"]["median_ms"])
    report["targets"] = check_targets(report["dualgrasp"], report["open3d"], memory)
    print_report(report)
    write_json(args.json, report)
    return 0  # a benchmark reports; it does not fail CI


if __name__ == "__main__":
    sys.exit(main())
