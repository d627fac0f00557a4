"""The ``dualgrasp`` command line: a thin shell over the Python API.

Every command maps to library calls documented in docs/; errors caused by input
are printed as one line and exit with code 2.
"""

from __future__ import annotations

import gc
import logging
import sys
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer
from rich.console import Console
from rich.markup import escape

from dualgrasp.errors import DualgraspError, InputError

if TYPE_CHECKING:
    import numpy as np

# Start-up matters (``dualgrasp --help`` in well under half a second): numpy, rich's logging and
# tables, and every library module are imported inside the commands that use them.

app = typer.Typer(
    name="dualgrasp",
    help="Task-aware bimanual grasp planning: which arm grasps which object, where, and how.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # Plain help text (click's): typer's rich help imports rich's markdown and panels, about 0.1 s
    # of each `--help` (0.53 -> 0.41 s for `plan --help` at load 1; the target is 0.5 s, issue 16).
    rich_markup_mode=None,
    # Click wraps at 80 columns at most: a wider terminal shows the commands' summaries whole.
    context_settings={"max_content_width": 120},
)
console = Console(stderr=False)
err_console = Console(stderr=True)


class ImportFormat(str, Enum):
    arc2017 = "arc2017"
    apc2016 = "apc2016"
    tum = "tum"
    rosbag = "rosbag"


class _PlainFormatter(logging.Formatter):
    """``warning: <message>``, one line (a message's own newlines aside)."""

    def format(self, record: logging.LogRecord) -> str:
        return f"{record.levelname.lower()}: {super().format(record)}"


def _setup_logging(verbose: int, quiet: bool) -> None:
    """Warnings (and the commands' summaries) by default; INFO with -v, DEBUG with -vv; only
    errors with --quiet. On a terminal rich renders the lines; elsewhere (a file, a pipe, a CI
    log) each is one plain line, never wrapped at 80 columns."""
    level = (logging.ERROR if quiet else logging.DEBUG if verbose >= 2 else
             logging.INFO if verbose == 1 else logging.WARNING)
    for c in (console, err_console):
        c.soft_wrap = not c.is_terminal
    if err_console.is_terminal:
        from rich.logging import RichHandler

        handler: logging.Handler = RichHandler(console=err_console, show_time=False, show_path=False, markup=False)
        handler.setFormatter(logging.Formatter("%(message)s"))
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_PlainFormatter("%(message)s"))
    # Our own messages at the chosen level; other libraries' (matplotlib's font cache...)
    # only when they warn, unless -vv.
    logging.basicConfig(level=logging.DEBUG if verbose >= 2 else logging.WARNING, handlers=[handler], force=True)
    logging.getLogger("dualgrasp").setLevel(level)


@app.callback()
def _main(
    verbose: Annotated[int, typer.Option("--verbose", "-v", count=True,
                                         help="Progress (INFO) logging; twice (-vv) for debug logging.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only errors (and the commands' results).")] = False,
) -> None:
    _setup_logging(verbose, quiet)


#: ``--robot FILE``, wherever the robot matters (simulate, plan, demo, bench, execute).
RobotOption = Annotated[Optional[Path], typer.Option(
    "--robot", help="robot.json: each arm's mount in the scene's base frame (default: the built-in rig; "
                    "docs/robot.md).")]

#: ``dualgrasp.sim.sensor.DEFAULT_SENSOR``, spelled out: importing the module (numpy) would slow every command.
DEFAULT_SENSOR_NAME = "kinect-v1"

#: ``dualgrasp.geometry.proposals.ProposalConfig().split``, spelled out for the same reason.
DEFAULT_SPLIT_NAME = "regions"

#: ``--split``: how touching objects are split into proposals (fuse, plan, bench).
SplitOption = Annotated[str, typer.Option(
    "--split", help="Split touching objects: regions (depth jumps, creases and colour edges; the default) "
                    "or none (docs/fusion.md).")]

#: ``--sensor NAME``: the depth sensor model of the simulated cameras (simulate, demo, bench).
SensorOption = Annotated[str, typer.Option(
    "--sensor", help="Depth sensor model of the simulated cameras: kinect-v1 (structured light, "
                     "docs/simulation.md) or exact (the renderer's depth).")]

#: ``dualgrasp plan`` exits with this when no arm gets a grasp (plan.json still written, outcome no_grasp).
EXIT_NO_GRASP = 3
#: Most distractors ``--clutter`` takes: about what the space the arms reach holds beside a task.
MAX_CLUTTER = 6


def _load_robot(path: Path | None):
    from dualgrasp.robot.description import DEFAULT_ROBOT, load_robot

    return DEFAULT_ROBOT if path is None else load_robot(path)


def _objects_option(text: str) -> tuple[list[str], dict[str, int]]:
    """``--objects "flashlight=3, cup"`` -> (["flashlight", "cup"], {"flashlight": 3}).

    Naming nothing (``""``, ``" , "``) or a name twice (``"cup, Cup"``: names are compared as the
    reasoner's answers are, without case and spacing) is an InputError.
    """
    from dualgrasp.reasoning.validate import same_name

    names: list[str] = []
    pins: dict[str, int] = {}
    for item in text.split(","):
        name, eq, mark = (x.strip() for x in item.partition("="))
        if not name:
            if item.strip() or eq:
                raise InputError(f"{item.strip()!r}: expected NAME or NAME=MARK", field="--objects")
            continue
        twin = next((n for n in names if same_name(n, name)), None)
        if twin is not None:
            raise InputError(f"{name!r} is listed twice" + ("" if twin == name else f" (as {twin!r})"),
                             field="--objects")
        if eq:
            if not mark.isdigit():
                raise InputError(f"{item.strip()!r}: the mark must be a proposal number (see the overview image "
                                 "or the report), e.g. flashlight=3", field="--objects")
            pins[name] = int(mark)
        names.append(name)
    if not names:
        raise InputError(f"names no object ({text!r}); give comma-separated names, or leave the option out",
                         field="--objects")
    return names, pins


def _proposal_config(split: str):
    from dualgrasp.geometry.proposals import SPLIT_METHODS, ProposalConfig

    if split not in SPLIT_METHODS:
        raise InputError(f"unknown split {split!r}; choose {' or '.join(SPLIT_METHODS)}", field="--split")
    return ProposalConfig(split=split)


def _reference(obs, name: str | None) -> int | str:
    """``--reference``: a camera of the scene (default: the first)."""
    if name is not None and name not in [v.name for v in obs.views]:
        raise InputError(f"no camera named {name!r}; cameras: {[v.name for v in obs.views]}", field="--reference")
    return 0 if name is None else name


def _floats(text: str | None, n: int, option: str) -> np.ndarray | None:
    import numpy as np

    if text is None:
        return None
    try:
        vals = np.array([float(x) for x in text.replace(" ", "").split(",")])
    except ValueError as exc:
        raise InputError(f"expected {n} comma-separated numbers, got {text!r}", field=option) from exc
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise InputError(f"expected {n} comma-separated finite numbers, got {text!r}", field=option)
    return vals


def _ints(text: str, option: str) -> list[int]:
    try:
        return [int(x) for x in text.replace(" ", "").split(",")]
    except ValueError as exc:
        raise InputError(f"expected comma-separated integers, got {text!r}", field=option) from exc


@app.command("import")
def import_cmd(
    fmt: Annotated[ImportFormat, typer.Argument(metavar="FORMAT", help="Source layout: arc2017, apc2016, tum or rosbag.")],
    src: Annotated[Path, typer.Argument(help="Folder in that layout (rosbag: a ROS 1 .bag file or a ROS 2 bag directory).")],
    out: Annotated[Path, typer.Argument(help="Scene directory to write.")],
    frames: Annotated[Optional[str], typer.Option(help="apc2016: comma-separated frame numbers (default all).")] = None,
    intrinsics: Annotated[Optional[str], typer.Option(help="tum: fx,fy,cx,cy (default 525,525,319.5,239.5).")] = None,
    depth_scale: Annotated[Optional[float], typer.Option(help="tum: metres per depth unit (default 1/5000).")] = None,
    color_topic: Annotated[Optional[list[str]], typer.Option(help="rosbag: a camera's colour topic (repeat per camera).")] = None,
    depth_topic: Annotated[Optional[list[str]], typer.Option(help="rosbag: its registered depth topic (same order).")] = None,
    info_topic: Annotated[Optional[list[str]], typer.Option(help="rosbag: its CameraInfo topic (default: the colour topic's camera_info).")] = None,
    base_frame: Annotated[Optional[str], typer.Option(help="rosbag: TF frame that becomes the base frame (default: the TF tree's root).")] = None,
    at: Annotated[Optional[float], typer.Option(help="rosbag: seconds from the bag's start (default: the first synchronised frame).", min=0.0)] = None,
    sync_tolerance: Annotated[float, typer.Option(help="rosbag: largest colour/depth stamp difference, seconds.", min=0.0, max=1.0)] = 0.02,
    workspace: Annotated[Optional[str], typer.Option(help="Crop box xmin,ymin,zmin,xmax,ymax,zmax in metres.")] = None,
    place: Annotated[bool, typer.Option("--place", help="Level the table and put the objects in front of the robot (as `dualgrasp place`).")] = False,
    masks: Annotated[Optional[Path], typer.Option(help="Object masks from any segmenter: <camera>.<object>.png files (nonzero = the object), stored in the scene.")] = None,
    robot: RobotOption = None,
    force: Annotated[bool, typer.Option(help="Replace an existing scene at OUT.")] = False,
) -> None:
    """Convert a published RGB-D sample, or a ROS bag, into a dualgrasp scene directory.

    Example: dualgrasp import arc2017 data/real/arc2017_tote_2cam runs/arc_scene

    Example: dualgrasp import rosbag run.bag runs/scene --color-topic /cam/color/image_raw
    --depth-topic /cam/aligned_depth_to_color/image_raw --base-frame base_link
    """
    import numpy as np

    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.io.importers import import_apc2016, import_arc2017, import_tum
    from dualgrasp.io.scene_format import save_scene
    from dualgrasp.scene import Workspace

    check_output_dir(out, force=force)
    box = _floats(workspace, 6, "--workspace")
    ws = None if box is None else Workspace(box[:3], box[3:])
    rig = _load_robot(robot)
    if fmt is not ImportFormat.rosbag and (color_topic or depth_topic or info_topic or base_frame or at is not None):
        raise InputError("the topic, --base-frame and --at options are for rosbag imports", field="--color-topic")
    if fmt is ImportFormat.arc2017:
        imported = import_arc2017(src, workspace=ws)
    elif fmt is ImportFormat.apc2016:
        fr = None if frames is None else _ints(frames, "--frames")
        imported = import_apc2016(src, frames=fr, workspace=ws)
    elif fmt is ImportFormat.rosbag:
        imported = _import_rosbag(src, color_topic or [], depth_topic or [], info_topic or [], base_frame=base_frame,
                                  at=at, sync_tolerance=sync_tolerance, workspace=ws)
    else:
        K = None
        vals = _floats(intrinsics, 4, "--intrinsics")
        if vals is not None:
            K = np.array([[vals[0], 0, vals[2]], [0, vals[1], vals[3]], [0, 0, 1.0]])
        kwargs = {} if depth_scale is None else {"depth_scale": depth_scale}
        imported = import_tum(src, K=K, workspace=ws, **kwargs)
    obs = imported.observation
    if masks is not None:
        obs = _with_mask_dir(obs, masks)
    note = ""
    if place:
        placed = _place(obs, rig, None)
        obs, note = placed.observation, f"; {placed.summary}"
    save_scene(obs, out, depth_scale=imported.depth_scale, force=force, extra_files=imported.license_files)
    console.print(f"wrote scene [bold]{out}[/] ({len(obs.views)} cameras, importer {fmt.value}){escape(note)}")


def _import_rosbag(src: Path, colors: list[str], depths: list[str], infos: list[str], **kwargs):
    from dualgrasp.io.rosbag import CameraTopics, import_rosbag

    if not colors:
        raise InputError("a rosbag import needs --color-topic and --depth-topic (once per camera)",
                         field="--color-topic")
    if len(depths) != len(colors):
        raise InputError(f"{len(colors)} --color-topic but {len(depths)} --depth-topic: give one depth topic per "
                         "colour topic, in the same order", field="--depth-topic")
    if infos and len(infos) != len(colors):
        raise InputError(f"{len(colors)} --color-topic but {len(infos)} --info-topic: give none or one per camera",
                         field="--info-topic")
    cams = [CameraTopics(color=c, depth=d, info=infos[i] if infos else None)
            for i, (c, d) in enumerate(zip(colors, depths))]
    return import_rosbag(src, cams, **kwargs)


def _with_mask_dir(obs, directory: Path):
    from dualgrasp.io.masks import read_mask_dir, with_masks

    return with_masks(obs, read_mask_dir(directory, [v.name for v in obs.views]), source=directory)


def _place(obs, rig, spot):
    import numpy as np

    from dualgrasp.placement import place_observation

    with err_console.status("placing the scene in front of the robot"):
        return place_observation(obs, robot=rig, spot=spot, rng=np.random.default_rng(0))


@app.command()
def place(
    scene: Annotated[Path, typer.Argument(help="Scene directory (with scene.json).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The placed scene directory to write.")],
    robot: RobotOption = None,
    spot: Annotated[Optional[str], typer.Option(help="x,y in the base frame where the objects should land "
                                                     "(default: 0.55 m in front of the midpoint between the arms, "
                                                     "nearer when the objects spread so deep that their far side "
                                                     "would be out of reach).")] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing scene at OUT.")] = False,
) -> None:
    """Put a capture with no robot calibration in front of the robot.

    Finds the table, rewrites every camera's T_base_cam so that the table is z = 0 with z up,
    x points from the robot (the cameras' side) towards the objects, and the objects sit at
    the robot's work spot, inside both arms' reach; sets a workspace box around them
    (docs/robot.md). The images are copied unchanged.

    Example: dualgrasp place runs/tum_scene --out runs/tum_placed
    """
    import numpy as np

    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.io.importers import licence_files
    from dualgrasp.io.scene_format import load_scene, save_scene

    check_output_dir(out, force=force)
    rig = _load_robot(robot)
    xy = _floats(spot, 2, "--spot")
    with err_console.status("loading scene"):
        obs = load_scene(scene)
    placed = _place(obs, rig, None if xy is None else np.array([xy[0], xy[1], 0.0]))
    # depth_scale left out: the finest that fits every depth.
    save_scene(placed.observation, out, force=force, extra_files=licence_files(scene))
    console.print(f"wrote {out}: {escape(placed.summary)}", soft_wrap=True)


@app.command()
def fuse(
    scene: Annotated[Path, typer.Argument(help="Scene directory (with scene.json).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")],
    refine: Annotated[bool, typer.Option(help="Refine extrinsics by ICP against the reference camera.")] = False,
    reference: Annotated[Optional[str], typer.Option(help="Reference camera name (default: the first).")] = None,
    voxel: Annotated[float, typer.Option(help="Voxel size in metres.", min=0.0005, max=0.1)] = 0.005,
    split: SplitOption = DEFAULT_SPLIT_NAME,
    seed: Annotated[int, typer.Option(help="Seed of the RANSAC plane fit.")] = 0,
    force: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Fuse the views into one cloud in the base frame and propose objects.

    Writes cloud.ply, proposals.json, fusion.json and overview/<camera>.png.

    Example: dualgrasp fuse runs/arc_scene --out runs/arc_fused --refine
    """
    import numpy as np

    from dualgrasp.geometry.fusion import FusionConfig
    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.io.fusion_output import write_fusion
    from dualgrasp.io.scene_format import load_scene
    from dualgrasp.perception import PerceptionConfig, perceive

    check_output_dir(out, force=force)
    with err_console.status("loading scene"):
        obs = load_scene(scene)
    config = PerceptionConfig(refine=refine, reference=_reference(obs, reference),
                              fusion=FusionConfig(voxel_size=voxel), proposals=_proposal_config(split))
    with err_console.status(f"fusing {len(obs.views)} views"):
        result = perceive(obs, config, rng=np.random.default_rng(seed))
        write_fusion(result, out, refine=refine, force=force)
    _print_fusion_summary(result, out)


@app.command()
def grasps(
    scene: Annotated[Path, typer.Argument(help="Scene directory (with scene.json).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")],
    max_grasps: Annotated[Optional[int], typer.Option("--max", help="Keep at most N grasps (best first).", min=1)] = None,
    seed: Annotated[int, typer.Option(help="Seed of the contact sampling and the plane fit.")] = 0,
    friction: Annotated[float, typer.Option(help="Friction coefficient of the antipodal test.", min=0.05, max=2.0)] = 0.5,
    external: Annotated[Optional[Path], typer.Option("--grasps", help="Use grasps from this graspnet .npy instead of the built-in generator.")] = None,
    grasps_frame: Annotated[str, typer.Option(help="Frame of --grasps: 'base', or a camera name for camera-frame output (AnyGrasp, Contact-GraspNet).")] = "base",
    refine: Annotated[bool, typer.Option(help="Refine extrinsics by ICP before fusing.")] = False,
    reference: Annotated[Optional[str], typer.Option(help="Reference camera for --refine.")] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Generate 6-DoF grasp candidates for the Panda hand on every object of a scene.

    Writes grasps.npy (graspnet format, base frame), grasps.json (summary and the best
    grasps as Panda TCP poses) and overview/<camera>.png with the best grasps drawn.

    Example: dualgrasp grasps runs/scene --out runs/grasps --max 500 --seed 1
    """
    import numpy as np

    from dataclasses import asdict

    from dualgrasp.grasps.generator import GraspConfig, generate_grasps
    from dualgrasp.grasps.graspset import load_graspnet_npy
    from dualgrasp.grasps.objects import assign_objects
    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.io.grasp_output import write_grasps
    from dualgrasp.io.scene_format import load_scene
    from dualgrasp.perception import PerceptionConfig, perceive

    check_output_dir(out, force=force)
    with err_console.status("loading scene"):
        obs = load_scene(scene)
    names = [v.name for v in obs.views]
    for option, value in (("--reference", reference), ("--grasps-frame", None if grasps_frame == "base" else grasps_frame)):
        if value is not None and value not in names:
            raise InputError(f"no camera named {value!r}; cameras: {names}", field=option)
    # Read the external file before the expensive work, so a bad file fails at once.
    loaded = None if external is None else load_graspnet_npy(external)
    rng = np.random.default_rng(seed)
    with err_console.status(f"fusing {len(obs.views)} views"):
        result = perceive(obs, PerceptionConfig(refine=refine, reference=0 if reference is None else reference),
                          rng=rng)
    stats = None
    config = None
    if loaded is not None:
        if grasps_frame != "base":
            # The refined calibration, if --refine ran: grasps follow the camera they came from.
            loaded = loaded.transformed(result.observation.view(grasps_frame).T_base_cam)
        candidates = assign_objects(loaded, result.cloud, result.proposals).sorted()
        if max_grasps is not None:
            candidates = candidates[:max_grasps]
        source = str(external)
    else:
        cfg = GraspConfig(friction=friction, max_grasps=max_grasps)
        with err_console.status(f"generating grasps on {len(result.proposals.objects)} objects"):
            candidates, stats = generate_grasps(result.cloud, result.proposals, cfg, rng=rng,
                                                views=result.observation)
        config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
        source = "builtin"
    write_grasps(result, candidates, out, source=source, stats=stats, config=config, force=force)
    _print_grasp_summary(result, candidates, out, stats)


@app.command()
def simulate(
    task: Annotated[str, typer.Argument(help="Task id: stir, pick_pot, open_pot, open_bottle, pour, sweep, drill, tray, stool.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Scene directory to write.")],
    seed: Annotated[int, typer.Option(help="Placement and dimension seed (the reported benchmark uses 100-109; develop on others).")] = 0,
    sensor: SensorOption = DEFAULT_SENSOR_NAME,
    clutter: Annotated[int, typer.Option(help="Distractors: objects the task does not name, placed among its "
                                              "objects (truth.json lists them; the scene does not).",
                                         min=0, max=MAX_CLUTTER)] = 0,
    depth_noise: Annotated[float, typer.Option(help="Extra relative Gaussian depth noise, on top of --sensor (0: none).", min=0.0, max=0.2)] = 0.0,
    dropout: Annotated[float, typer.Option(help="Extra fraction of pixels without depth, at random, on top of --sensor.", min=0.0, max=0.95)] = 0.0,
    robot: RobotOption = None,
    force: Annotated[bool, typer.Option(help="Replace an existing scene at OUT.")] = False,
) -> None:
    """Simulate one of the nine tasks in the dual-arm world and write it as a scene.

    Writes the scene (scene.json and images: what the planner reads), truth.json (objects,
    parts as primitives in the base frame, the ground-truth strategy) and labels/ (part
    label images).

    Example: dualgrasp simulate open_bottle --seed 3 --out runs/open_bottle_3
    """
    from dataclasses import replace

    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.sim.sensor import sensor_model
    from dualgrasp.sim.tasks import load_task
    from dualgrasp.sim.world import WorldConfig, save_simulated
    from dualgrasp.sim.world import simulate as run_simulation

    spec = load_task(task)
    model = sensor_model(sensor).with_extras(relative_noise=depth_noise, dropout=dropout)
    check_output_dir(out, force=force)
    config = WorldConfig(robot=_load_robot(robot), clutter=clutter)
    config = replace(config, rig=replace(config.rig, sensor=model))
    with err_console.status(f"simulating {task} (seed {seed})"):
        scene = run_simulation(spec, seed, config)
        save_simulated(scene, out, force=force)
    names = ", ".join(f"{o['name']}" for o in scene.truth["objects"] if o["target"])
    extra = [o["name"] for o in scene.truth["objects"] if o.get("distractor")]
    console.print(f"wrote {out}: task {task!r} ({spec.sentence!r}), seed {seed}, objects: {names}"
                  + (f"; distractors: {', '.join(extra)}" if extra else "") + f", sensor: {model.name}")


@app.command()
def plan(
    scene: Annotated[Path, typer.Argument(help="Scene directory (with scene.json).")],
    task: Annotated[str, typer.Option("--task", "-t", help="The task sentence, e.g. 'Open the bottle'.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")],
    objects: Annotated[Optional[str], typer.Option(help="Comma-separated target objects (default: from the task); "
                                                        "NAME=MARK pins a name to a proposal mark of the overview "
                                                        "image, e.g. 'flashlight=3,cup'.")] = None,
    reasoner: Annotated[str, typer.Option(help="rules (offline), openai (any OpenAI-compatible endpoint) or replay.")] = "rules",
    model: Annotated[Optional[str], typer.Option(help="openai: the model name.")] = None,
    base_url: Annotated[Optional[str], typer.Option(help="openai: endpoint, e.g. http://localhost:8000/v1 for vLLM.")] = None,
    api_key_env: Annotated[Optional[str], typer.Option(help="openai: environment variable holding the API key; it must be set (default: OPENAI_API_KEY, which a local server with --base-url may do without).")] = None,
    transcript: Annotated[Optional[Path], typer.Option(help="replay: the transcript.jsonl to answer from.")] = None,
    fallback: Annotated[str, typer.Option(help="none, or rules: when the reasoner fails a step after its retries, the offline rules reasoner answers that step (said in the warnings, the transcript and the summary).")] = "none",
    method: Annotated[str, typer.Option(help="ours, geometry-only, arm-only, region-only or part-seg.")] = "ours",
    prompt_variant: Annotated[str, typer.Option(help="Step-2 prompt: roles (ours) or paper.")] = "roles",
    grounding: Annotated[Optional[str], typer.Option(help="geometric, vlm, or masks (the scene's per-camera object masks, or --masks); default: masks with --masks, else geometric.")] = None,
    masks: Annotated[Optional[Path], typer.Option(help="Object masks from any segmenter for this plan: <camera>.<object>.png files (nonzero = the object).")] = None,
    cell_size: Annotated[float, typer.Option(help="Grid cell on the object, metres (default: the Panda's opening).", min=0.01, max=0.5)] = 0.08,
    pregrasp: Annotated[float, typer.Option(help="Desired pre-grasp distance back along the approach, metres (shorter, down to 5 cm, where the approach line is blocked).", min=0.0, max=0.5)] = 0.10,
    external: Annotated[Optional[Path], typer.Option("--grasps", help="Candidate grasps (graspnet .npy, base frame).")] = None,
    robot: RobotOption = None,
    refine: Annotated[bool, typer.Option(help="Refine the cameras' extrinsics by ICP before fusing.")] = False,
    reference: Annotated[Optional[str], typer.Option(help="Reference camera for --refine (default: the first).")] = None,
    split: SplitOption = DEFAULT_SPLIT_NAME,
    seed: Annotated[int, typer.Option(help="Seed of the plane fit and the grasp sampling.")] = 0,
    no_report: Annotated[bool, typer.Option("--no-report", help="Do not write report.html (its data is written: `dualgrasp report` makes it later).")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Plan which arm grasps which object, where and how, for a task.

    Writes plan.json (allocation, mode, per arm the Panda TCP grasp and pre-grasp, the
    outcome, the robot), crops/ (the grids the reasoner saw, chosen cells marked),
    transcript.jsonl, candidates.npy and report.html. Exits 0 when at least one arm has a
    grasp, 3 when none does (plan.json is still written, outcome "no_grasp"), 2 on bad input.

    Example: dualgrasp plan runs/scene --task "Open the bottle" --out runs/plan --robot robot.json
    """
    import numpy as np

    from dualgrasp.io.atomic import check_output_dir
    from dualgrasp.io.scene_format import load_scene

    check_output_dir(out, force=force)
    if not task.strip():
        raise InputError("the task sentence is empty", field="--task")
    names, pins = (None, {}) if objects is None else _objects_option(objects)
    # The scene's images decode on a thread (PNG decoding releases the GIL) while the planner's
    # modules import here: about 0.1 s of the command's start-up (issue 16).
    loading = _Background(load_scene, scene)

    from dualgrasp.grasps.graspset import load_graspnet_npy
    from dualgrasp.plan_directory import write_plan
    from dualgrasp.planning.plan import PlanConfig, plan_task
    from dualgrasp.reasoning.factory import make_reasoner

    rsn = make_reasoner(reasoner, model=model, base_url=base_url, api_key_env=api_key_env, transcript=transcript,
                        fallback=fallback)
    loaded = None if external is None else load_graspnet_npy(external)
    rig = _load_robot(robot)
    with err_console.status("loading scene"):
        obs = loading.result()
    if masks is not None:
        obs = _with_mask_dir(obs, masks)
    if grounding is None:
        grounding = "masks" if masks is not None else "geometric"
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.grasps.approach import ApproachConfig
    from dualgrasp.planning.choose import ChoiceConfig

    config = PlanConfig(method=method, variant=prompt_variant, grounding=grounding, cell_size=cell_size,
                        choice=ChoiceConfig(pregrasp_distance=pregrasp), approach=ApproachConfig(distance=pregrasp),
                        perception=PerceptionConfig(refine=refine, reference=_reference(obs, reference),
                                                    proposals=_proposal_config(split)))
    with err_console.status("planning"):
        result = _run_reasoner(lambda: plan_task(obs, task, reasoner=rsn, objects=names, pins=pins, robot=rig,
                                                 config=config, rng=np.random.default_rng(seed), grasps=loaded))
        write_plan(result, out, transcript=rsn.transcript.entries, force=force, report=False)
    _print_plan_summary(result, out, report=not no_report)
    if not no_report:
        # After the summary, which does not wait for the page (its data is in the plan directory
        # already; the page is written atomically, as `dualgrasp report` writes it).
        from dualgrasp.report.plan_report import write_plan_report

        with err_console.status("writing report.html"):
            write_plan_report(out)
    for fb in getattr(rsn, "fallbacks", []):
        what = fb["step"] + (f" for {fb['object']!r}" if fb["object"] else "")
        console.print(f"[bold red]FALLBACK:[/] the rules reasoner answered {escape(what)}: the {reasoner} reasoner "
                      f"failed ({escape(fb['reason'])})", soft_wrap=True)
    if reasoner == "rules":
        from dualgrasp.reasoning.rules import unknown_words

        words = unknown_words(task)
        if words:
            console.print(f"  words of the task the rules reasoner does not know: {escape(', '.join(words))} "
                          "(its vocabulary: docs/planning.md)", soft_wrap=True)
    if result.outcome == "no_grasp":
        raise typer.Exit(EXIT_NO_GRASP)


@app.command()
def demo(
    task: Annotated[str, typer.Option(help="One of the nine tasks.")] = "open_bottle",
    seed: Annotated[int, typer.Option(help="Placement seed.")] = 0,
    sensor: SensorOption = DEFAULT_SENSOR_NAME,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory (scene/ and plan/ inside).")] = Path("runs/demo"),
    robot: RobotOption = None,
    force: Annotated[bool, typer.Option(help="Replace an existing demo directory.")] = True,
) -> None:
    """Simulate one of the nine tasks and plan it with the offline rules reasoner.

    Example: dualgrasp demo --task pour --seed 3 --robot my_rig.json
    """
    import numpy as np

    from dualgrasp.plan_directory import write_plan
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.factory import make_reasoner
    from dualgrasp.sim.tasks import load_task
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import PlanConfig
    from dualgrasp.sim.sensor import sensor_model
    from dualgrasp.sim.world import CameraRig, WorldConfig, save_simulated, simulate as run_simulation

    spec = load_task(task)
    cameras = CameraRig(sensor=sensor_model(sensor))
    rig = _load_robot(robot)
    with err_console.status(f"simulating {task} (seed {seed})"):
        scene = run_simulation(spec, seed, WorldConfig(robot=rig, rig=cameras))
        save_simulated(scene, out / "scene", force=force)
    rsn = make_reasoner("rules")
    # The simulated calibration is exact: no cross-view measure.
    config = PlanConfig(perception=PerceptionConfig(measure=False))
    with err_console.status("planning"):
        result = _run_reasoner(lambda: plan_task(scene.observation, spec.sentence, reasoner=rsn, robot=rig,
                                                 config=config, rng=np.random.default_rng(seed)))
        write_plan(result, out / "plan", transcript=rsn.transcript.entries, force=force)
    _print_plan_summary(result, out / "plan")


@app.command()
def execute(
    scene: Annotated[Path, typer.Argument(help="A simulated scene directory (with truth.json).")],
    plan_dir: Annotated[Path, typer.Argument(metavar="PLAN", help="A plan directory (with plan.json), or the file.")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Also write the outcome as JSON here.")] = None,
    robot: RobotOption = None,
    friction_scale: Annotated[float, typer.Option(help="Scale every object's friction (1: as documented in "
                                                       "docs/simulation.md; bench --execute runs 0.7, 1 and 1.3).")
                              ] = 1.0,
) -> None:
    """Run a plan in the simulated world: reach, approach, close, lift 10 cm, hold 2 s; report per arm.

    The world is rebuilt from the scene's task, seed and clutter, with the robot it was simulated with
    (truth.json records it), or --robot.

    Example: dualgrasp execute runs/demo/scene runs/demo/plan
    """
    from dataclasses import asdict

    from dualgrasp.io.atomic import write_json
    from dualgrasp.io.jsonfile import read_json
    from dualgrasp.sim.execute import execute_plan

    missing = "execute needs a simulated scene's truth.json and a plan.json"
    truth, truth_path = read_json(scene, default_name="truth.json", missing=missing)
    plan_doc, plan_path = read_json(plan_dir, default_name="plan.json", missing=missing)
    if not isinstance(truth, dict) or "task" not in truth or "seed" not in truth:
        raise InputError("expected a dualgrasp.truth/1 document with task and seed", path=truth_path, field="task")
    if not isinstance(plan_doc, dict) or plan_doc.get("schema") != "dualgrasp.plan/1":
        raise InputError("expected a dualgrasp.plan/1 document", path=plan_path, field="schema")
    if not 0 < friction_scale <= 10:
        raise InputError(f"expected a friction scale in (0, 10], got {friction_scale}", field="--friction-scale")
    from dualgrasp.robot.description import robot_document, robot_from_dict
    from dualgrasp.sim.world import WorldConfig

    if robot is not None:
        rig = _load_robot(robot)
    else:
        rig = _load_robot(None) if truth.get("robot") is None else robot_from_dict(truth["robot"], path=truth_path)
    if plan_doc.get("robot") is not None and plan_doc["robot"]["arms"] != robot_document(rig)["arms"]:
        logging.getLogger("dualgrasp").warning("the plan was made for another robot than the world's (%s): "
                                               "its joints may not reach", rig.name)
    with err_console.status("executing in the simulator"):
        outcome = execute_plan(truth["task"], int(truth["seed"]), plan_doc,
                               config=WorldConfig(robot=rig, clutter=int(truth.get("clutter", 0))),
                               friction_scale=friction_scale)
    for hand, o in outcome.items():
        console.print(f"  {hand} arm ({o.object}): {'reached' if o.reached else 'did not reach'} "
                      f"(IK error {1000 * o.ik_error_m:.1f} mm), approach {1000 * o.approach_error_m:.1f} mm short, "
                      f"{'LIFTED' if o.lifted else 'not lifted: ' + str(o.cause)} "
                      f"({100 * o.lift_m:.1f} cm up, {100 * o.held_m:.1f} cm after the hold, tilt {o.tilt_deg:.0f} deg), "
                      f"fingers on: {', '.join(o.touched_parts) or 'nothing'}")
    if outcome and all(o.coordinated for o in outcome.values()):
        o = next(iter(outcome.values()))
        console.print(f"  coordinated lift (both hands on {o.sim_object}): largest tilt {o.max_tilt_deg:.1f} deg, "
                      f"hands' rises {1000 * o.rise_gap_m:.1f} mm apart at most, both hands kept contact: "
                      f"{'yes' if all(x.contact_kept for x in outcome.values()) else 'no'}")
    if not outcome:
        console.print("the plan uses no arm")
    if out is not None:
        write_json(out, {h: asdict(o) for h, o in outcome.items()})


def _names(text: str, option: str) -> tuple[str, ...]:
    """``all`` -> () (every one), else the comma-separated names."""
    if text.strip() == "all":
        return ()
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise InputError(f"expected 'all' or comma-separated names, got {text!r}", field=option)
    return names


def _seeds(text: str | None) -> tuple[int, ...]:
    """``--seeds``: ``100-109``, ``3,5,8`` or both mixed; () when not given."""
    if text is None:
        return ()
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise InputError(f"expected seeds like 100-109 or 3,5,8, got {text!r}", field="--seeds") from None
        if last < first:
            raise InputError(f"seed range {part!r} runs backwards", field="--seeds")
        out.extend(range(first, last + 1))
    return tuple(out)


@app.command()
def bench(
    out: Annotated[Path, typer.Option("--out", "-o", help="Benchmark directory (resumed if it holds this run).")],
    tasks: Annotated[str, typer.Option(help="'all' or comma-separated task ids.")] = "all",
    trials: Annotated[int, typer.Option(help="Seeds per task (0 .. TRIALS-1).")] = 10,
    seeds: Annotated[Optional[str], typer.Option(help="Seeds to run instead of 0 .. TRIALS-1: a range and/or a "
                                                      "list, e.g. 100-109 or 3,5,20-24.")] = None,
    methods: Annotated[str, typer.Option(help="'all' or comma-separated: ours, geometry-only, arm-only, "
                                                "region-only, part-seg.")] = "all",
    reasoner: Annotated[str, typer.Option(help="rules (offline), openai or replay.")] = "rules",
    model: Annotated[Optional[str], typer.Option(help="openai: the model name.")] = None,
    base_url: Annotated[Optional[str], typer.Option(help="openai: endpoint, e.g. http://localhost:8000/v1.")] = None,
    api_key_env: Annotated[Optional[str], typer.Option(help="openai: environment variable holding the API key; it must be set (default: OPENAI_API_KEY, which a local server with --base-url may do without).")] = None,
    transcripts: Annotated[Optional[Path], typer.Option(help="replay: a previous benchmark directory.")] = None,
    prompt_variant: Annotated[str, typer.Option(help="Step-2 prompt: roles (ours) or paper.")] = "roles",
    grounding: Annotated[str, typer.Option(help="geometric or vlm.")] = "geometric",
    clutter: Annotated[int, typer.Option(help="Distractors per scene: objects the task does not name, some "
                                              "touching its objects; a plan or grasp on one fails the trial.",
                                         min=0, max=MAX_CLUTTER)] = 2,
    split: SplitOption = DEFAULT_SPLIT_NAME,
    execute: Annotated[bool, typer.Option("--execute", help="Also run every plan in physics: grasp success.")] = False,
    workers: Annotated[int, typer.Option(help="Scenes at a time: worker processes, or Ray tasks with --backend "
                                              "ray (at most 64 processes, 1024 Ray tasks).", min=1, max=1024)] = 2,
    backend: Annotated[str, typer.Option(help="process (worker processes here) or ray (Ray tasks: pip install "
                                              "'dualgrasp[ray]'). Same results; either resumes the other's run.")
                       ] = "process",
    address: Annotated[Optional[str], typer.Option(help="ray: the cluster, auto or HOST:PORT (default: a local "
                                                        "Ray instance for this run).")] = None,
    robot: RobotOption = None,
    sensor: SensorOption = DEFAULT_SENSOR_NAME,
    force: Annotated[bool, typer.Option(help="Start again in an OUT that holds another run.")] = False,
) -> None:
    """Strategy alignment of the methods on the nine simulated tasks (the seed's Table I).

    Writes results.jsonl (a line per trial), table.md, table.png and trials/ (plans, and
    scenes of failed trials). Rerunning with the same --out skips finished trials.

    Example: dualgrasp bench --trials 10 --workers 2 --out runs/bench
    (on a Ray cluster: dualgrasp bench --backend ray --address auto --workers 32 --out runs/bench)
    """
    from rich.table import Table

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    from dualgrasp.evaluation.bench import BenchConfig, check_backend, check_bench_dir, run_bench
    from dualgrasp.robot.description import robot_document

    check_backend(backend, workers=workers, address=address)

    config = BenchConfig(tasks=_names(tasks, "--tasks"), trials=trials, seeds=_seeds(seeds), methods=_names(methods, "--methods"),
                         reasoner=reasoner, model=model, base_url=base_url, api_key_env=api_key_env,
                         replay_from=None if transcripts is None else str(transcripts), variant=prompt_variant,
                         grounding=grounding, execute=execute, sensor=sensor, clutter=clutter, split=split,
                         robot=None if robot is None else robot_document(_load_robot(robot))).resolved()
    check_bench_dir(out, config, force=force)  # before the progress bar: a refusal is one line
    successes = 0
    with Progress(TextColumn("[bold]bench"), BarColumn(), MofNCompleteColumn(), TextColumn("trials"),
                  TextColumn("{task.fields[ok]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                  console=err_console, transient=False,
                  disable=logging.getLogger("dualgrasp").getEffectiveLevel() > logging.INFO) as bar:  # --quiet
        task_id = bar.add_task("bench", total=None, ok="")

        def progress(record: dict, done: int, total: int) -> None:
            nonlocal successes
            successes += bool(record["success"])
            bar.update(task_id, completed=done, total=total, ok=f"{successes} aligned")

        run = run_bench(config, out, workers=workers, backend=backend, address=address, force=force,
                        progress=progress)
    from dualgrasp.evaluation.table import rates

    r = rates(run.records, run.config.methods, run.config.tasks)
    table = Table(title=f"strategy alignment (%) -> {out / 'table.md'}", show_edge=False)
    table.add_column("method")
    for col in ("mean", "lowest task"):
        table.add_column(col, justify="right")
    for m in run.config.methods:
        low = min(run.config.tasks, key=lambda t: r[m][t])
        table.add_row(m, f"{r[m]['mean']:.1f}", f"{low} {r[m][low]:.0f}")
    console.print(table)
    console.print(f"{len(run.records)} trials ({run.resumed} resumed) in {run.seconds:.0f} s -> {out} "
                  f"(report: {out / 'report.html'})")


@app.command()
def score(
    scene: Annotated[Path, typer.Argument(help="A simulated scene directory (with truth.json), or the file.")],
    plan_dir: Annotated[Path, typer.Argument(metavar="PLAN", help="A plan directory (with plan.json), or the file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the verdict as JSON.")] = False,
) -> None:
    """Score one plan against the scene's ground truth: arms, hands, regions.

    Exits 0 whether or not the plan is aligned (2 on unreadable input).

    Example: dualgrasp score runs/demo/scene runs/demo/plan --json
    """
    import json

    from dualgrasp.evaluation.score import load_plan_document, score_plan
    from dualgrasp.sim.truth import load_truth

    truth = load_truth(scene)
    verdict = score_plan(truth, load_plan_document(plan_dir))
    if as_json:
        doc = verdict.to_json()
        console.print_json(json.dumps({k: doc[k] for k in ("success", "criteria", "reasons")} |
                                      {"cause": verdict.cause, "matches": doc["matches"], "grasps": doc["grasps"]}))
        return
    console.print(f"task {truth.task!r} seed {truth.seed}: {'ALIGNED' if verdict.success else 'NOT ALIGNED'}")
    for crit, ok in verdict.criteria.items():
        console.print(f"  {crit}: {'ok' if ok else 'FAIL'}")
    for hand, g in verdict.grasps.items():
        console.print(f"  {hand} grasp: {g.object or 'no object'} {g.part if g.object else ''} "
                      f"({100 * g.distance_m:+.1f} cm from its surface, {g.side} side)")
    for reason in verdict.reasons:
        console.print(f"  - {escape(reason)}")


@app.command()
def report(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="A plan directory (plan.json) or a bench directory.")],
) -> None:
    """Write RUN_DIR/report.html: one self-contained page that opens offline.

    A plan's report shows the task, the allocation, the camera views with the proposals,
    each grid crop as sent with the chosen cells and the raw answer, a 3-D view (cloud,
    regions, candidates, final grasps and pre-grasps) and the transcript. A bench's report
    shows the table, the chart and a link to the report of every failed trial. `plan`,
    `demo` and `bench` write it themselves.

    Example: dualgrasp report runs/demo/plan
    """
    from dualgrasp.report.bench_report import write_bench_report
    from dualgrasp.report.plan_report import write_plan_report

    if not run_dir.is_dir():
        raise InputError("not a directory (expected a plan or bench output directory)", path=run_dir)
    with err_console.status("writing the report"):
        page = write_bench_report(run_dir) if (run_dir / "bench.json").is_file() else write_plan_report(run_dir)
    console.print(f"report -> {page} ({page.stat().st_size / 1e6:.1f} MB)")


class _Background:
    """``fn(*args)`` on a daemon thread (a command that fails before it needs the value exits
    without waiting); ``result()`` waits and returns its value or raises its exception."""

    def __init__(self, fn, *args) -> None:
        import threading

        self._value = self._error = None
        self._thread = threading.Thread(target=self._run, args=(fn, *args), daemon=True)
        self._thread.start()

    def _run(self, fn, *args) -> None:
        try:
            self._value = fn(*args)
        except BaseException as exc:  # re-raised in the caller's thread by result()
            self._error = exc

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value


def _run_reasoner(fn):
    from dualgrasp.reasoning.base import ReasonerError

    try:
        return fn()
    except ReasonerError as exc:
        raise InputError(str(exc), field="reasoner") from exc


def _print_plan_summary(result, out: Path, *, report: bool = True) -> None:
    console.print(f"task: {result.task!r}  method: {result.method}  reasoner: {result.reasoner}  mode: {result.mode}")
    for name, arm in result.allocation.items():
        console.print(f"  {name}: {arm}")
    for hand in ("left", "right"):
        a = result.arms[hand]
        if a is None:
            console.print(f"  {hand} arm: idle")
        else:
            p = a.position
            console.print(f"  {hand} arm: grasps the {a.object} in cell(s) {', '.join(a.cells) or '-'} at "
                          f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, opening {100 * a.width:.1f} cm, "
                          f"score {a.score:.2f}")
    for w in result.warnings:
        console.print(f"  [yellow]warning:[/] {escape(w)}")
    if result.outcome == "no_grasp":
        console.print(f"[bold red]no plan:[/] no arm has a grasp (outcome no_grasp, exit {EXIT_NO_GRASP}); "
                      "the warnings above say why")
    if report:
        console.print(f"plan -> {out}  (open {out / 'report.html'} to see what the reasoner saw and chose)")
    else:
        console.print(f"plan -> {out}  (no report: `dualgrasp report {out}` writes it)")


def _print_grasp_summary(result, candidates, out: Path, stats) -> None:
    import numpy as np

    ids, counts = np.unique(candidates.object_ids, return_counts=True)
    per = dict(zip(ids.tolist(), counts.tolist()))
    console.print(f"{len(candidates)} grasps -> {out}" + ("" if stats is None else
                  f" ({stats.hypotheses} hand poses evaluated in {stats.seconds:.2f} s)"))
    for p in result.proposals.objects:
        e = p.extent * 100
        console.print(f"  object #{p.id} ({e[0]:.0f} x {e[1]:.0f} x {e[2]:.0f} cm): {per.get(p.id, 0)} grasps")
    if per.get(-1):
        console.print(f"  on no object: {per[-1]}")


def _print_fusion_summary(result, out: Path) -> None:
    import numpy as np
    from rich.table import Table

    table = Table(title=f"fusion -> {out}", show_edge=False)
    for col in ("camera", "points kept", "disagreement before", "after"):
        table.add_column(col, justify="right" if col != "camera" else "left")
    kept = np.bincount(result.cloud.view_ids.astype(np.int64), minlength=len(result.alignment))

    def mm(x):
        return "-" if x is None else f"{1e3 * x:.1f} mm"

    for a, n in zip(result.alignment, kept):
        table.add_row(a.name + (" (reference)" if a.reference else ""), str(int(n)), mm(a.disagreement_before_m),
                      mm(a.disagreement_after_m))
    console.print(table)
    plane = result.proposals.plane
    console.print(f"{len(result.cloud)} points; support plane: "
                  f"{'none' if plane is None else f'tilt {plane.tilt_deg:.1f} deg'}; "
                  f"{len(result.proposals.objects)} object proposals")
    for p in result.proposals.objects:
        e = p.extent * 100
        console.print(f"  #{p.id}: {p.num_points} points, {e[0]:.1f} x {e[1]:.1f} x {e[2]:.1f} cm at "
                      f"({p.center[0]:.3f}, {p.center[1]:.3f}, {p.center[2]:.3f}) m")


def _click_exceptions() -> tuple[type, ...]:
    """ClickException classes: click's, and the copy that recent typer releases vendor."""
    types: list[type] = []
    try:
        import click

        types.append(click.ClickException)
    except ImportError:  # pragma: no cover - typer without click
        pass
    try:
        from typer._click.exceptions import ClickException as VendoredClickException

        types.append(VendoredClickException)
    except ImportError:
        pass
    return tuple(types)


def _error_line(prefix: str, exc: BaseException) -> None:
    # One line whatever the terminal width, and file names are not rich markup.
    err_console.print(f"[bold red]{prefix}:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)


def main(argv: list[str] | None = None) -> None:
    """Console entry point: input errors exit 2 with one line, never a traceback."""
    try:
        # Not standalone, click returns a command's typer.Exit code instead of exiting.
        code = app(args=argv, standalone_mode=False)
        if isinstance(code, int) and code:
            sys.exit(code)
    except DualgraspError as exc:
        _error_line("error", exc)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted")
        sys.exit(130)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001 - the one place a bug becomes a message
        if isinstance(exc, _click_exceptions()):
            exc.show()
            sys.exit(exc.exit_code)
        logging.getLogger("dualgrasp").debug("internal error", exc_info=True)
        _error_line("internal error", RuntimeError(f"{type(exc).__name__}: {exc} (a bug: please report it with "
                                                   "the output of --verbose)"))
        sys.exit(1)


def console_main() -> None:
    """The ``dualgrasp`` console script: :func:`main`, then the process ends.

    Before it ends, the objects alive are moved out of the garbage collector's reach
    (:func:`gc.freeze`): the interpreter's shutdown otherwise walks every object of numpy's and
    scipy's modules in its last collections, about 0.2 s of each command's wall time on an idle
    2-core machine (issue 16). Nothing is lost: the command's files are written and closed, and
    atexit handlers (logging's flush) still run. Not done in :func:`main`, which tests and a
    user's own code call in a process that goes on.
    """
    try:
        main()
    finally:
        gc.freeze()


if __name__ == "__main__":
    console_main()
