"""Benchmark: object proposals against ground-truth masks on real captures, split off vs on.

``ProposalConfig(split="none")`` (Euclidean clusters, the default) against
``ProposalConfig(split="regions")`` (clusters split along per-view regions, see
dualgrasp.geometry.segmentation) on the masked real captures:

- ``apc2016_shelf_15view`` frames 0, 7, 14 fused (camera poses from cam.info.txt, levelled
  with ``place``), scored on each frame's ``segm/`` labels (4 objects: chenille stems, bunny
  book, Kleenex box, joke book; the books lean on the bin walls, the stems touch the joke book);
- ``cleargrasp_real080``, ``cleargrasp_real130``: one D435 frame each, the *opaque* capture
  (the same scene with the transparent objects replaced by painted copies, so their depth
  is measured; rgb .jpg + depth .exr), scored on the transparent-object mask split into its
  connected components (the mask is semantic, not per instance; opaque objects are not
  labelled). In real130 one component is three touching cups: there the benchmark scores
  our own per-cup labels, ``000000130-instances.ours.png`` (the source mask split by hand
  along three straight lines, ``benchmarks/label_real130.py``; see that folder's PROVENANCE.md);
- ``sarnet_mug``: one D435 frame, one mug mask.

Single-view captures have no extrinsics: ``place`` levels the table (as ``dualgrasp place``).

Metrics per capture (over every GT object in every scored view): recall = share of GT
objects with a proposal whose mask in that view (``ObjectProposal.views[i].mask``) has IoU >=
0.5 with it; over-segmentation = GT objects covered >= 20 % each by more than one proposal;
under-segmentation = proposals covering >= 20 % of each of more than one GT object.
Timing: extra time of ``propose_objects`` with the split on two 640x480 APC views.

    .venv/bin/python benchmarks/segmentation.py [--write] [--json PATH]

The EXR reader below handles the ClearGrasp files only (ZIP-compressed, HALF channels,
scanline): OpenCV's wheel is built without OpenEXR here, and no new dependency is added.
"""

from __future__ import annotations

import struct
import sys
import time
import zlib
from pathlib import Path

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, git_state, machine_info, make_parser, reproduce_command, start, write_json  # noqa: E402

DATA = REPO / "data" / "real"
RESULTS = REPO / "benchmarks" / "results" / "segmentation.md"
IOU = 0.5
COVER = 0.2
#: GT objects with fewer pixels with measured depth in a view are not scored there.
MIN_GT_PIXELS = 500
TARGET_RECALL = 0.8
APC_FRAMES = [0, 7, 14]
APC_NAMES = {48: "chenille stems", 114: "bunny book", 132: "kleenex box", 144: "joke book"}
#: Labels of data/real/cleargrasp_real130/000000130-instances.ours.png (ours, see benchmarks/label_real130.py).
REAL130_NAMES = {1: "upright cup", 2: "middle lying cup", 3: "front lying cup", 4: "lying cup apart"}


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def read_exr_zip_half(path: Path):
    """First channel of a scanline OpenEXR file with ZIP/ZIPS compression and HALF channels -> float32."""
    import numpy as np

    data = path.read_bytes()
    if data[:4] != b"\x76\x2f\x31\x01":
        raise ValueError(f"{path}: not an OpenEXR file")
    pos, attrs = 8, {}
    while data[pos] != 0:
        end = data.index(b"\0", pos)
        name = data[pos:end].decode()
        tend = data.index(b"\0", end + 1)
        size = struct.unpack_from("<i", data, tend + 1)[0]
        attrs[name] = data[tend + 5:tend + 5 + size]
        pos = tend + 5 + size
    pos += 1
    chans, cp = [], 0
    cl = attrs["channels"]
    while cl[cp] != 0:
        end = cl.index(b"\0", cp)
        ptype = struct.unpack_from("<i", cl, end + 1)[0]
        chans.append((cl[cp:end].decode(), ptype))
        cp = end + 17
    comp = attrs["compression"][0]
    x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"])
    w, h = x1 - x0 + 1, y1 - y0 + 1
    if comp not in (2, 3) or any(t != 1 for _, t in chans):
        raise ValueError(f"{path}: only ZIP/ZIPS compression with HALF channels is supported")
    lines = 16 if comp == 3 else 1
    nblocks = (h + lines - 1) // lines
    offsets = struct.unpack_from(f"<{nblocks}Q", data, pos)
    out = np.zeros((len(chans), h, w), dtype=np.float16)
    for off in offsets:
        y, size = struct.unpack_from("<ii", data, off)
        raw = np.frombuffer(zlib.decompress(data[off + 8:off + 8 + size]), dtype=np.uint8)
        # Undo the predictor (t[i] = t[i-1] + raw[i] - 128), then the byte interleave.
        t = ((np.cumsum(np.concatenate([[raw[0]], raw[1:].astype(np.int64) - 128]))) % 256).astype(np.uint8)
        half = (len(t) + 1) // 2
        inter = np.empty_like(t)
        inter[0::2] = t[:half]
        inter[1::2] = t[half:]
        n = min(lines, h - (y - y0))
        block = inter.view(np.float16).reshape(n, len(chans), w)
        out[:, y - y0:y - y0 + n] = block.transpose(1, 0, 2)
    return out[0].astype(np.float32)


def _instances(mask, min_px: int) -> list:
    """Connected components (8-connected) of a semantic mask with at least ``min_px`` pixels."""
    import cv2
    import numpy as np

    num, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return [lab == i for i in range(1, num) if stats[i, cv2.CC_STAT_AREA] >= min_px]


def captures():
    """``[(name, observation, {view index: [(object name, (H, W) bool GT mask)]}, note)]``."""
    import cv2
    import numpy as np

    from dualgrasp.io.images import read_color, read_depth
    from dualgrasp.io.importers import import_apc2016
    from dualgrasp.placement import place_observation
    from dualgrasp.scene import Observation, make_view

    def placed(obs):
        return place_observation(obs, rng=np.random.default_rng(0)).observation

    out = []
    apc = DATA / "apc2016_shelf_15view"
    # Without the dataset's masks: they would make the proposals (ProposalConfig.masks), and the
    # proposals are what is measured against them.
    obs = placed(import_apc2016(apc, frames=APC_FRAMES, masks=False).observation)
    gt = {}
    for i, f in enumerate(APC_FRAMES):
        seg = cv2.imread(str(apc / "segm" / f"frame-{f:06d}.segm.png"), cv2.IMREAD_UNCHANGED)
        gt[i] = [(APC_NAMES[int(v)], seg == v) for v in sorted(APC_NAMES) if np.any(seg == v)]
    out.append(("apc2016_shelf_15view", obs, gt, f"frames {APC_FRAMES} fused, scored in each"))

    for name in ("cleargrasp_real080", "cleargrasp_real130"):
        d = DATA / name
        stem = name[-3:].rjust(9, "0")
        color = cv2.cvtColor(cv2.imread(str(d / f"{stem}-opaque-rgb-img.jpg")), cv2.COLOR_BGR2RGB)
        depth = read_exr_zip_half(d / f"{stem}-opaque-depth-img.exr")
        depth = np.where(np.isfinite(depth), depth, 0).astype(np.float32)
        K = np.array([[921.0, 0, 642.0], [0, 921.0, 359.0], [0, 0, 1]])
        view = make_view("camera", color=color, depth=depth, K=K, T_base_cam=np.eye(4))
        ours = d / f"{stem}-instances.ours.png"
        if ours.is_file():  # our hand split of the semantic mask (benchmarks/label_real130.py)
            lab = cv2.imread(str(ours), cv2.IMREAD_GRAYSCALE)
            objects = [(REAL130_NAMES.get(int(k), f"cup {int(k)}"), lab == k) for k in np.unique(lab[lab > 0])]
            note = "opaque capture, our hand-labelled cup instances"
        else:
            mask = cv2.imread(str(d / f"{stem}-mask.png"), cv2.IMREAD_GRAYSCALE) > 127
            objects = [(f"transparent #{k}", m) for k, m in enumerate(_instances(mask, 500))]
            note = "opaque capture, mask components as instances"
        out.append((name, placed(Observation((view,))), {0: objects}, note))

    d = DATA / "sarnet_mug"
    K = np.array([[606.9066, 0, 319.9248], [0, 606.2557, 240.7983], [0, 0, 1]])
    view = make_view("camera", color=read_color(d / "0000_image.png"), depth=read_depth(d / "0000_depth.png", 1e-3),
                     K=K, T_base_cam=np.eye(4))
    mask = cv2.imread(str(d / "0000_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    out.append(("sarnet_mug", placed(Observation((view,))), {0: [("mug", mask)]}, "one mug"))
    return out


# --------------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------------


def score(proposals, gt: dict, obs) -> dict:
    """Recall at IoU >= 0.5, over- and under-segmentation counts, per-object best IoU.

    Only pixels with measured depth count (proposal masks never hold others): the APC 2016
    frames' registered depth has a grid of holes over about half of every object. Objects with
    fewer than ``MIN_GT_PIXELS`` such pixels in a view are not scored there (``skipped``)."""
    import numpy as np

    found, total, over, under, reachable = 0, 0, 0, 0, 0
    best, skipped = [], []
    for vi, objects in gt.items():
        masks = [o.views[vi].mask for o in proposals.objects if o.views[vi] is not None]
        has_depth = obs.views[vi].depth > 0
        union = np.zeros_like(has_depth)
        for m in masks:
            union |= m
        objects = [(name, g & has_depth) for name, g in objects]
        skipped += [(vi, name) for name, g in objects if g.sum() < MIN_GT_PIXELS]
        objects = [(name, g) for name, g in objects if g.sum() >= MIN_GT_PIXELS]
        cover = np.zeros((len(objects), len(masks)))  # share of GT object j inside proposal k
        for j, (name, g) in enumerate(objects):
            gs = int(g.sum())
            ious = []
            for k, m in enumerate(masks):
                inter = np.logical_and(g, m).sum()
                cover[j, k] = inter / gs
                ious.append(inter / (gs + m.sum() - inter))
            b = max(ious, default=0.0)
            best.append((vi, name, round(float(b), 2)))
            total += 1
            found += b >= IOU
            reachable += (g & union).sum() >= IOU * gs  # IoU >= 0.5 needs half the object in some proposal
            over += int((cover[j] >= COVER).sum() > 1)
        under += int(((cover >= COVER).sum(axis=0) > 1).sum())
    return {"recall": found / max(total, 1), "found": int(found), "objects": total, "over": over, "under": under,
            "reachable": int(reachable), "best_iou": best,
            "skipped": skipped}


def timing(repeats: int = 15) -> dict:
    """Median ``propose_objects`` time on two 640x480 APC views (frames 0 and 14), split off and on."""
    import numpy as np

    from dualgrasp.geometry.fusion import fuse
    from dualgrasp.geometry.proposals import ProposalConfig, propose_objects
    from dualgrasp.io.importers import import_apc2016
    from dualgrasp.placement import place_observation

    obs = place_observation(import_apc2016(DATA / "apc2016_shelf_15view", frames=[0, 14], masks=False).observation,
                            rng=np.random.default_rng(0)).observation
    cloud = fuse(obs)
    res = {}
    for split in ("none", "regions"):
        cfg = ProposalConfig(split=split)
        propose_objects(cloud, obs, cfg)
        ts, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            propose_objects(cloud, obs, cfg)
            ts.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        res[split] = float(np.median(ts)) * 1e3
        res[f"{split}_cpu"] = float(np.median(cpu)) * 1e3
        res[f"{split}_min"] = float(np.min(ts)) * 1e3
    res["added_ms"] = res["regions"] - res["none"]
    res["added_min_ms"] = res["regions_min"] - res["none_min"]
    res["added_cpu_ms"] = res["regions_cpu"] - res["none_cpu"]
    return res


def run() -> dict:
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.perception import PerceptionConfig, perceive

    rows = []
    for name, obs, gt, note in captures():
        row = {"capture": name, "note": note, "views": len(obs.views)}
        for split in ("none", "regions"):
            r = perceive(obs, PerceptionConfig(measure=False, proposals=ProposalConfig(split=split)))
            s = score(r.proposals, gt, obs)
            s["proposals"] = len(r.proposals.objects)
            row[split] = s
        rows.append(row)
    return {"rows": rows, "timing_ms": timing()}


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _cell(s: dict) -> str:
    return (f"{100 * s['recall']:.0f} % ({s['found']}/{s['objects']}) | {s['over']} | {s['under']} | "
            f"{s['proposals']} | {s['reachable']}/{s['objects']}")


def report_lines(rep: dict) -> list[str]:
    m = rep["machine"]
    rows = rep["rows"]
    lines = ["# Object proposals vs ground-truth masks: split off vs on", "",
             f"- machine: {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), "
             f"{m['platform']}, Python {m['python']}, numpy {m['numpy']}, OpenCV {m['opencv']}, git {m['git']}",
             f"- load average at start: {', '.join(f'{x:.2f}' for x in m['load_average_at_start'])} "
             "(the machine is shared: timings vary with it)",
             f"- command: `{rep['command']}`", "",
             f"Recall: GT objects (per scored view) with a proposal mask of IoU >= {IOU}. Over: GT objects covered "
             f">= {COVER:.0%} each by more than one proposal. Under: proposals covering >= {COVER:.0%} of each of "
             "more than one GT object. Props: number of proposals (every object on the table counts, "
             "also the unlabelled ones and the APC bin walls). Reachable: GT objects of which at least half "
             "lies in some proposal (no split can give IoU >= 0.5 on the others: their points were removed with "
             "the support plane or cropped). IoU counts only pixels with measured depth (proposal masks hold "
             "no others; the APC frames' registered depth has a grid of holes).", "",
             "| capture | views | split | recall | over | under | props | reachable |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for split in ("none", "regions"):
            lines.append(f"| {r['capture']} ({r['note']}) | {r['views']} | `{split}` | {_cell(r[split])} |")
    lines += ["", "Best IoU per GT object (view, object, split none -> regions):", ""]
    for r in rows:
        pairs = [f"{n} (v{v}) {a} -> {b}" for (v, n, a), (_, _, b) in zip(r["none"]["best_iou"],
                                                                            r["regions"]["best_iou"])]
        lines.append(f"- {r['capture']}: " + "; ".join(pairs)
                     + "".join(f"; {n} (v{v}) not scored (fewer than {MIN_GT_PIXELS} pixels with depth)"
                               for v, n in r["none"]["skipped"]))
    tot = {s: (sum(r[s]["found"] for r in rows), sum(r[s]["objects"] for r in rows)) for s in ("none", "regions")}
    apc = next(r for r in rows if r["capture"].startswith("apc"))
    t = rep["timing_ms"]
    met_all = tot["regions"][0] / tot["regions"][1] >= TARGET_RECALL
    met_apc = apc["regions"]["recall"] >= TARGET_RECALL
    lines += ["", "## Target", "",
              f"Target: recall >= {TARGET_RECALL:.0%} at IoU {IOU} on the masked real captures with the touching "
              "pairs split.", "",
              f"- all captures: `none` {tot['none'][0]}/{tot['none'][1]}, `regions` {tot['regions'][0]}/"
              f"{tot['regions'][1]} ({100 * tot['regions'][0] / tot['regions'][1]:.0f} %): "
              f"{'met' if met_all else 'NOT met'}",
              f"- APC (the capture with touching pairs): `regions` {100 * apc['regions']['recall']:.0f} %, "
              f"under-segmentation {apc['none']['under']} -> {apc['regions']['under']}: "
              f"{'met' if met_apc else 'NOT met'}", "",
              "## Timing", "",
              f"`propose_objects` on two 640x480 APC views (frames 0, 14), median of 15: split `none` "
              f"{t['none']:.0f} ms, `regions` {t['regions']:.0f} ms (+{t['added_ms']:.0f} ms); fastest run "
              f"+{t['added_min_ms']:.0f} ms; process CPU time +{t['added_cpu_ms']:.0f} ms (all threads; wall time "
              "grows with the load of the shared machine).", "",
              "## What limits the numbers", "",
              "- APC 2016: the bin floor is shiny steel with little depth. The support plane used to be tilted "
              "4.7 deg through the top of the chenille stems lying on it (cutting up to 3 cm off the bottom of "
              "the Kleenex box at the back); a plane hypothesis now loses the points just beneath it "
              "(`ProposalConfig.below_band`) and the floor wins, 0.6 deg from level (0.5-0.7 deg over rng seeds "
              "0-29 since RANSAC draws to the standard bound and re-fits robustly, docs/fusion.md; 0.6-19 deg "
              "before). The stems stay lost in both "
              "modes (see `reachable`): they are a flat bundle about 1 cm thick, at the floor's height within "
              "the depth noise, and `min_height` (1 cm) removes them with the plane; no split brings them back. "
              "The joke book in frame 0 is seen edge-on near the image border: less than half of it lies in "
              "a proposal (IoU 0.45). It used to be joined to the part of the stems that rises above the lower "
              "plane (one under-segmented proposal); since the fifth session the stems, flat and in no view's "
              "region, are a segment of their own (docs/fusion.md, step 4) and nothing is under-segmented. "
              "The bunny book in frame 14 is at the image border "
              "with almost no depth (not scored). The split separates the books, the box and the bin walls "
              "that were one blob; the bunny book in frame 0, which leans on the bin wall at a 15-20 deg fold "
              "(below the 25 deg per-pixel crease), is now cut from the wall by the two-plane fold test "
              "(0.49-0.51 before, right at the threshold).",
              "- ClearGrasp real130: the source mask is semantic, and its largest connected component is three "
              "touching cups. The benchmark scores our own per-cup labels there "
              "(`data/real/cleargrasp_real130/000000130-instances.ours.png`, the source mask split by hand along "
              "three straight lines, see its PROVENANCE.md): 4 cups instead of 2 components. The cups that touch "
              "in the image are apart in 3-D (Euclidean clusters already separate them); without the split the "
              "upright cup's proposal also holds unlabelled objects next to it (IoU 0.29), with it all four "
              "are found. real080's four bottles stand apart: Euclidean clusters already get them.",
              "- SAR-Net mug: one object; the split must not cut the mug's inside from its outside at the rim "
              "(the footprint rule of step 4 keeps it whole).", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    p = make_parser(__doc__)
    p.add_argument("--write", action="store_true", help=f"write {RESULTS.relative_to(REPO)}")
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    argv, args = start(argv, p.parse_args)
    import cv2
    import numpy as np

    rep = {"machine": machine_info({"numpy": np.__version__, "opencv": cv2.__version__, "git": git_state()}),
           "command": reproduce_command(__file__, argv)}
    rep.update(run())
    lines = report_lines(rep)
    print("\n".join(lines))
    write_json(args.json, rep)
    if args.write:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text("\n".join(lines) + "\n")
        print(f"\nwrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
