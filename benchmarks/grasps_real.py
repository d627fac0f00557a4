"""dualgrasp benchmark: built-in grasps on real depth (the captures in data/real), per proposal.

Each capture goes through perception as a user would run it (the two-camera ARC tote refined
with ICP onto camera-1; the one-camera captures and three APC frames levelled in front of the
robot by ``place_observation``), then ``generate_grasps`` runs with the default GraspConfig and
with the real-depth options off (``completion=False``, ``adapt_width=False``,
``collision_min_points=1``, no box-grasp lift); the table gives the grasps per proposal, a ``*`` marking the proposals a Panda hand can
hold (shorter horizontal side of the proposal's box <= 8 cm). Target: >= 20 grasps on every
holdable proposal.

    .venv/bin/python benchmarks/grasps_real.py                 # print the table
    .venv/bin/python benchmarks/grasps_real.py --json out.json # also write JSON
    .venv/bin/python benchmarks/grasps_real.py --write --before-json B.json --sim-before S0.json --sim-after S1.json
        # write benchmarks/results/grasps_real.md; B.json: this script's JSON from the code
        # before the change; S0/S1: benchmarks/grasps.py --json before/after

Proposals on real clutter can be merged objects; counts are per proposal, not per object.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common and segmentation

from _common import REPO, add_json_option, git_state, machine_info, make_parser, module_version, \
    reproduce_command, start, write_json  # noqa: E402

DATA = REPO / "data" / "real"
RESULTS = REPO / "benchmarks" / "results" / "grasps_real.md"
HOLDABLE = 0.08  # metres: the Panda's opening
TARGET = 20

#: Options off = the generator as it was before the real-depth work (where the fields exist).
OFF = {"completion": False, "adapt_width": False, "collision_min_points": 1, "stray_neighbours": 0,
       "veil_angle_deg": 0.0, "box_grasp_depth": 1e9, "densify_min_grasps": 0}


def captures():
    """``[(capture, setup, perception)]``."""
    import numpy as np

    import dualgrasp
    from dualgrasp.io.importers import import_apc2016, import_arc2017, import_tum
    from dualgrasp.placement import place_observation

    def placed(obs):
        return place_observation(obs, rng=np.random.default_rng(0)).observation

    out = []
    arc = import_arc2017(DATA / "arc2017_tote_2cam").observation
    out.append(("arc2017_tote_2cam", "2 cameras, --refine onto camera-1",
                dualgrasp.perceive(arc, dualgrasp.PerceptionConfig(refine=True, reference="camera-1"))))
    for name, setup, obs in (
            ("arc2017_tote_suction_1cam", "1 camera, placed",
             import_arc2017(DATA / "arc2017_tote_suction_1cam").observation),
            ("apc2016_shelf_15view", "frames 0, 7, 14, placed",
             import_apc2016(DATA / "apc2016_shelf_15view", frames=[0, 7, 14], masks=False).observation),
            ("tum_rgbd_desk_1cam", "1 camera, placed", import_tum(DATA / "tum_rgbd_desk_1cam").observation)):
        out.append((name, setup, dualgrasp.perceive(placed(obs))))
    return out


def config(options: dict[str, Any]):
    from dualgrasp.grasps.generator import GraspConfig

    known = {f.name for f in dataclasses.fields(GraspConfig)}
    return GraspConfig(**{k: v for k, v in options.items() if k in known})


def run(perception, cfg, seed: int) -> dict[str, Any]:
    import numpy as np

    from dualgrasp.grasps.generator import generate_grasps

    t = time.perf_counter()
    _, stats = generate_grasps(perception.cloud, perception.proposals, cfg, rng=np.random.default_rng(seed),
                               views=perception.observation)
    return {"seconds": time.perf_counter() - t, "per_object": {int(k): int(v) for k, v in stats.per_object.items()},
            "pairs": stats.pairs, "hypotheses": stats.hypotheses, "collision_free": stats.collision_free}


def measure(seeds: list[int]) -> dict[str, Any]:
    out = {}
    for name, setup, perception in captures():
        props = [{"id": p.id, "points": p.num_points, "extent_cm": [round(100 * float(e), 1) for e in p.extent],
                  "holdable": bool(p.extent[1] <= HOLDABLE)} for p in perception.proposals.objects]
        series = {}
        for label, options in (("default", {}), ("options_off", OFF)):
            runs = [run(perception, config(options), s) for s in seeds]
            series[label] = {
                "per_object_min": {p["id"]: min(r["per_object"].get(p["id"], 0) for r in runs) for p in props},
                "per_object_seed0": {p["id"]: runs[0]["per_object"].get(p["id"], 0) for p in props},
                "seconds": sorted(r["seconds"] for r in runs)[len(runs) // 2],
                "pairs_seed0": runs[0]["pairs"], "collision_free_seed0": runs[0]["collision_free"],
            }
        out[name] = {"setup": setup, "points": len(perception.cloud), "proposals": props, "series": series}
        print(f"  measured {name}", file=sys.stderr, flush=True)
    return out


def measure_masked(seeds: list[int]) -> dict[str, Any]:
    """Per ground-truth object of the masked captures (benchmarks/segmentation.py loads them),
    the masks given as a segmenter would give them: grasps whose contact centre projects into the
    object's mask (dilated by 3 px) in a view that has it, default and options off."""
    import cv2
    import numpy as np

    import dualgrasp
    from dualgrasp.geometry.transforms import apply, invert
    from dualgrasp.grasps.gripper import PANDA
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import _ground_by_masks
    from dualgrasp.scene import Observation
    from segmentation import captures as masked_captures

    out = {}
    kernel = np.ones((7, 7), np.uint8)
    for name, obs, gt, note in masked_captures():
        views = tuple(dataclasses.replace(v, masks={n: m for n, m in gt.get(i, [])} or None)
                      for i, v in enumerate(obs.views))
        obs = Observation(views, obs.workspace, obs.meta)
        perception = dualgrasp.perceive(obs, PerceptionConfig(measure=False))
        names = sorted({n for i in gt for n, _ in gt[i]})
        # The proposal each mask became, for its size: the one `--grounding masks` would take.
        grounded, _ = _ground_by_masks(names, perception)
        sizes = {n: [round(100 * float(e), 1) for e in grounded[n].extent] if n in grounded else None
                 for n in names}

        def on_object(grasps) -> dict[str, int]:
            counts = {n: 0 for n in names}
            if not len(grasps):
                return counts
            c = PANDA.contact_centers(grasps)
            hit = {n: np.zeros(len(c), dtype=bool) for n in names}
            for i, v in enumerate(obs.views):
                cam = apply(invert(v.T_base_cam), c)
                u, vv, inside = v.camera.project_to_pixels(cam)
                for n, m in gt.get(i, []):
                    grown = cv2.dilate(m.astype(np.uint8), kernel) > 0
                    hit[n] |= inside & grown[vv, u]
            return {n: int(h.sum()) for n, h in hit.items()}

        series = {}
        for label, options in (("default", {}), ("options_off", OFF)):
            runs = []
            for seed in seeds:
                from dualgrasp.grasps.generator import generate_grasps

                grasps, _ = generate_grasps(perception.cloud, perception.proposals, config(options),
                                            rng=np.random.default_rng(seed), views=perception.observation)
                runs.append(on_object(grasps))
            series[label] = {n: min(r[n] for r in runs) for n in names}
        # Why: the object's proposal alone (seed 0, default): pairs searched, hand poses, and the
        # poses each test of the hand search rejected (GenerationStats.rejected).
        from dualgrasp.grasps.generator import generate_grasps

        why = {}
        for n in names:
            if n in grounded:
                _, st = generate_grasps(perception.cloud, perception.proposals, config({}),
                                        rng=np.random.default_rng(seeds[0]), views=perception.observation,
                                        objects=[grounded[n].id])
                why[n] = {"pairs": st.pairs, "poses": st.collision_free + sum(st.rejected.values()),
                          "collision_free": st.collision_free, "rejected": st.rejected}
        out[name] = {"note": note, "objects": [
            {"name": n, "extent_cm": sizes[n],
             "holdable": sizes[n] is not None and sizes[n][1] <= 100 * HOLDABLE} for n in names], "series": series,
            "why": why}
        print(f"  measured {name} (masks given)", file=sys.stderr, flush=True)
    return out


def masked_table(masked: dict[str, Any], before: dict[str, Any] | None = None) -> list[str]:
    """Markdown rows per ground-truth object; ``before``: the same from the code before the change."""
    lines = ["| capture | object | its proposal's box (cm) | holdable | before (old code) | options off | default "
             "| seed 0: pairs, hand poses, free; rejected by plane / fingers / body / shadow |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in masked.items():
        old = ((before or {}).get(name) or {}).get("series", {}).get("default", {})
        for o in r["objects"]:
            box = "no proposal" if o["extent_cm"] is None else " x ".join(f"{e:g}" for e in o["extent_cm"])
            w = r.get("why", {}).get(o["name"])
            why = "-" if w is None else (f"{w['pairs']}, {w['poses']}, {w['collision_free']}; " + " / ".join(
                str(w["rejected"].get(k, 0)) for k in ("plane", "fingers", "body", "shadow")))
            lines.append(f"| {name} | {o['name']} | {box} | {'yes' if o['holdable'] else 'no'} | "
                         f"{old.get(o['name'], '-')} | {r['series']['options_off'][o['name']]} | "
                         f"{r['series']['default'][o['name']]} | {why} |")
    return lines


def _cell(counts: dict, pid) -> int:
    return int(counts.get(pid, counts.get(str(pid), 0)))


def table(results: dict[str, Any], before: dict[str, Any] | None) -> list[str]:
    """Markdown rows: capture, proposal, size, before (original code), options off, default."""
    lines = ["| capture | proposal | points | box (cm) | holdable | before (old code) | options off | default |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        old_capture = None if before is None else before.get("captures", {}).get(name)
        old = None if old_capture is None else old_capture["series"]["default"]
        old_points = {} if old_capture is None else {q["id"]: q["points"] for q in old_capture["proposals"]}
        for p in r["proposals"]:
            pid = p["id"]
            if old is None:
                b = "-"
            elif old_points.get(pid) != p["points"]:
                b = "(other proposals)"  # perception changed between the runs: not comparable
            else:
                b = str(_cell(old["per_object_min"], pid))
            lines.append(f"| {name} | #{pid} | {p['points']} | {' x '.join(f'{e:g}' for e in p['extent_cm'])} | "
                         f"{'yes' if p['holdable'] else 'no'} | {b} | "
                         f"{_cell(r['series']['options_off']['per_object_min'], pid)} | "
                         f"{_cell(r['series']['default']['per_object_min'], pid)} |")
    return lines


def summary(results: dict[str, Any], key: str = "default") -> tuple[int, int, int]:
    """(holdable proposals, of them with >= TARGET grasps, of them with >= 1)."""
    n = met = some = 0
    for r in results.values():
        for p in r["proposals"]:
            if p["holdable"]:
                c = _cell(r["series"][key]["per_object_min"], p["id"])
                n += 1
                met += c >= TARGET
                some += c >= 1
    return n, met, some


def main(argv: list[str] | None = None) -> int:
    p = make_parser(__doc__)
    p.add_argument("--seeds", type=int, default=3, help="seeds per series; counts are the minimum (default 3)")
    p.add_argument("--write", action="store_true", help=f"write {RESULTS.relative_to(REPO)}")
    p.add_argument("--before-json", type=Path, help="this script's --json output from the code before the change")
    p.add_argument("--sim-before", type=Path, help="benchmarks/grasps.py --json output before the change")
    p.add_argument("--sim-after", type=Path, help="benchmarks/grasps.py --json output after the change")
    p.add_argument("--no-masked", dest="masked", action="store_false",
                   help="skip the per-object counts on the masked captures")
    p.add_argument("--results-json", type=Path, help="report this script's earlier --json output instead of measuring")
    add_json_option(p)
    argv, args = start(argv, p.parse_args)
    import dualgrasp

    if args.results_json:
        report = json.loads(args.results_json.read_text())
        results = report["captures"]
    else:
        seeds = list(range(args.seeds))
        t0 = time.perf_counter()
        results = measure(seeds)
        masked = measure_masked(seeds) if args.masked else None
        report = {"machine": machine_info({"dualgrasp": module_version(dualgrasp), "git": git_state()}),
                  "command": reproduce_command(__file__, argv), "seeds": seeds,
                  "grasp_config": dataclasses.asdict(config({})), "options_off": OFF, "captures": results,
                  "masked": masked,
                  "wall_seconds": time.perf_counter() - t0,
                  "load_average_at_end": list(os.getloadavg())}
    before = json.loads(args.before_json.read_text()) if args.before_json else None
    lines = table(results, before)
    print("\n".join(lines))
    if report.get("masked"):
        print("\n".join(masked_table(report["masked"])))
    for key in ("options_off", "default"):
        n, met, some = summary(results, key)
        print(f"{key:12s}: holdable proposals {n}; with >= {TARGET} grasps: {met}; with >= 1: {some}")
    print("time per capture (median s, default / options off): " + ", ".join(
        f"{k} {v['series']['default']['seconds']:.2f} / {v['series']['options_off']['seconds']:.2f}"
        for k, v in results.items()))
    write_json(args.json, report)
    if args.write:
        report["written_by"] = reproduce_command(__file__, argv)
        write_markdown(report, lines, before, args.sim_before, args.sim_after)
    return 0


def _sim(path: Path | None) -> dict[str, Any] | None:
    if path is None or not path.exists():
        return None
    return json.loads(path.read_text())


def write_markdown(report, lines, before, sim_before: Path | None, sim_after: Path | None) -> None:
    m = report["machine"]
    out = ["# Grasps on real depth (benchmarks/grasps_real.py)", "",
           f"- machine: {m.get('cpu')}, {m.get('logical_cores')} logical cores (shared with other jobs; "
           f"1-min load average {_load(m.get('load_average_at_start'))} at start, "
           f"{_load(report.get('load_average_at_end'))} at end)",
           f"- versions: dualgrasp {m.get('dualgrasp')} (git {m.get('git')})",
           f"- measured by: `{report['command']}`",
           f"- this file written by: `{report.get('written_by', '?')}`",
           f"- seeds {report['seeds']}: each count is the minimum over the seeds",
           ("- *before (old code)*: the same script run with the package of the commit before this change "
            "put first on PYTHONPATH (`--before-json`; rows whose proposal changed are not compared)"
            if before is not None else "- *before (old code)*: not measured in this run (no `--before-json`)")
           + "; *options off*: today's code with " + ", ".join(f"`{k}={v}`" for k, v in
                                                                           report["options_off"].items()
                                                                           if k != "box_grasp_depth")
           + " and no box-grasp lift; *default*: `GraspConfig()`.",
           "- holdable: the proposal box's shorter horizontal side <= 8 cm (the Panda's opening). "
           "Proposals on real clutter may be merged objects.", "", "## Grasps per proposal", ""]
    out += lines
    out.append("")
    for key, label in (("options_off", "options off"), ("default", "default")):
        n, met, some = summary(report["captures"], key)
        out.append(f"- {label}: {met} of {n} holdable proposals reach >= {TARGET} grasps; {some} of {n} get any.")
    if before is not None:
        n, met, some = summary(before["captures"], "default")
        out.append(f"- before (old code): {met} of {n} holdable proposals reach >= {TARGET} grasps; "
                   f"{some} of {n} get any.")
    if report.get("masked"):
        out += ["", "## Grasps per ground-truth object, masks given", "",
                "The masked captures as benchmarks/segmentation.py loads them, each ground-truth mask given "
                "as a segmenter's would be (`--masks`; each mask becomes its own proposal): grasps whose contact "
                "centre projects into the object's mask (dilated by 3 px). Holdable: the shorter horizontal "
                "side of the proposal the mask became <= 8 cm. The last column runs the generator on that "
                "proposal alone (default config, seed 0): contact pairs searched, hand poses (pair x "
                "approach), the collision-free ones, and the rest by the test that rejected them "
                "(`GenerationStats.rejected`, the support plane counted first; docs/grasps.md says what each "
                "test is and why the short "
                "objects fail).", ""]
        out += masked_table(report["masked"], (before or {}).get("masked"))
    out += ["", "Median generate_grasps time per capture (s): " + ", ".join(
        f"{k} {v['series']['default']['seconds']:.2f} (options off {v['series']['options_off']['seconds']:.2f}"
        + (f", old code {before['captures'][k]['series']['default']['seconds']:.2f}" if before else "") + ")"
        for k, v in report["captures"].items()), ""]
    out += ["## Simulated four-object scene (benchmarks/grasps.py, 640x480, seed 0)", ""]
    out += ["| code | median time (ms) | load avg (1 min, start -> end) | returned | collision-free force closure "
            "(exact) | targets |", "|---|---|---|---|---|---|"]
    for label, path in (("before", sim_before), ("after", sim_after)):
        rep = _sim(path)
        if rep is None:
            out.append(f"| {label} | not given | | | | |")
            continue
        main_scene = rep["scenes"][rep["main_scene"]]
        out.append(f"| {label} | {_sim_time(main_scene)} | {_sim_load(rep)} | {_sim_get(main_scene, 'returned')} | "
                   f"{_sim_get(main_scene, 'valid')} | {_sim_targets(rep)} |")
    out += ["", "## Target", "",
            f"Every holdable proposal >= {TARGET} collision-free grasps: "
            + ("met" if summary(report["captures"])[1] == summary(report["captures"])[0] else
               "NOT met. Short of it: " + ", ".join(
                   f"{name} #{p['id']} ({_cell(r['series']['default']['per_object_min'], p['id'])})"
                   for name, r in report["captures"].items() for p in r["proposals"]
                   if p["holdable"] and _cell(r["series"]["default"]["per_object_min"], p["id"]) < TARGET)
               + ". Why, per proposal, in docs/grasps.md (Grasps on noisy real depth, limits)."), ""]
    if report.get("masked"):
        objs = [(name, o["name"], r["series"]["default"][o["name"]]) for name, r in report["masked"].items()
                for o in r["objects"] if o["holdable"]]
        short = [f"{c} {n} ({k})" for c, n, k in objs if k < TARGET]
        out += [f"Every holdable ground-truth object (masks given) >= {TARGET} collision-free grasps: "
                + ("met." if not short else f"NOT met: {len(objs) - len(short)} of {len(objs)}. Short of it: "
                   + ", ".join(short) + "."), ""]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(out) + "\n")
    print(f"wrote {RESULTS}")


def _load(values) -> str:
    return f"{values[0]:.1f}" if values else "?"


def _sim_time(scene: dict) -> str:
    f = scene.get("fixed_seed", {})
    return f"{f['median_ms']:.0f} (IQR {f['iqr_ms']:.0f})" if "median_ms" in f else "?"


def _sim_get(scene: dict, key: str) -> str:
    return str(scene.get("fixed_seed", {}).get("exact", {}).get(key, "?"))


def _sim_targets(rep: dict) -> str:
    return "; ".join(f"{t['status']} {t['target']}" for t in rep.get("targets", []) if "status" in t)


def _sim_load(rep: dict) -> str:
    start = rep.get("machine", {}).get("load_average_at_start")
    end = rep.get("load_average_at_end")
    return f"{start[0]:.1f} -> {end[0]:.1f}" if start and end else "?"


if __name__ == "__main__":
    sys.exit(main())
