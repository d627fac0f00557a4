"""Benchmark: batched Panda inverse kinematics (dualgrasp.robot.kinematics) against pybullet's IK.

Target sets, in the robot frame of the left arm (base at (0, 0.28, 0) of the base frame, as
``build_world`` loads it; pybullet's world frame is dualgrasp's base frame):

- ``fk``: ``--targets`` (200) TCP poses from forward kinematics of configurations drawn uniformly
  within Franka's joint limits (``default_rng(0)``): every one is reachable.
- ``table``: as many planner-like grasp poses: TCP positions uniform in the simulated workspace box
  (x 0.28..0.95, y -0.45..0.45, z 0..0.40 m, base frame), orientations uniform with the approach
  (hand z) turned downwards where it pointed up by more than 0.2. Some are out of reach; the
  reference is our IK with 30 restarts x 80 iterations (``exhaustive``), an upper bound of what
  the default settings can find.
- ``edge``: FK of configurations with each joint within 0.05 rad of one of its limits with
  probability 0.4 (``default_rng(2)``): all reachable, many only through a narrow window of the
  arm's self-motion.
- ``far``: the ``fk`` orientations at 1.2 m from the shoulder: none reachable.

Timed (``time.perf_counter``, GC before each run, untimed):

1. ``solve_ik(T, rng=default_rng(repeat))`` on the whole batch, defaults (tolerances 5 mm /
   0.05 rad, 8 restarts, 40 iterations; the closed form of He & Liu swept over joint 7 first, the
   numerical solver where it finds nothing): ``--warmup`` untimed, then the median of ``--repeats``;
   side by side, each timed run alternating with it, ``solve_ik(..., analytic=False)`` (the
   numerical solver alone, as before the closed form) on the same targets. Also the planner's
   pattern: the ``table`` set in 20 batches of 10 targets (total time per pass, median).
2. pybullet 3.2.7 ``calculateInverseKinematics`` on link 11 (``panda_grasptarget``, 1.6 mm beyond
   the TCP along the hand z: its target is shifted accordingly), one target after the other:
   (a) ``single``: one call (``maxNumIterations=200, residualThreshold=1e-5``) from the home pose;
   (b) ``execute.py``: the simulator's ``_ik`` (the same call 8 times, setting the joints in
   between), from the home pose. ``--pb-repeats`` timed runs each, median.

Success for both: pybullet's panda.urdf set to the returned joints (``resetJointState``) puts the
TCP (``panda_hand`` + 0.1034 m along z) within 5 mm and 0.05 rad of the target. pybullet's IK does
not know Franka's joint limits (it is called as execute.py calls it, without limits); solutions
outside them are counted separately. Targets: ``solve_ik`` of 200 poses under 0.3 s (median),
success above 98 % on ``fk``, no success on ``far``.

    .venv/bin/python benchmarks/kinematics.py [--targets 200] [--repeats 15] [--json PATH]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (
    add_json_option,
    dist_version,
    fmt_ms,
    git_state,
    machine_info,
    make_parser,
    print_header,
    reproduce_command,
    start,
    summarize_ms,
    write_json,
)

TARGET_S = 0.3
TARGET_SUCCESS = 0.98
TOL_POS, TOL_ROT = 0.005, 0.05
ARM_BASE = (0.0, 0.28, 0.0)
WORKSPACE = ((0.28, -0.45, 0.0), (0.95, 0.45, 0.40))
GRASP_LINK, GRASP_LINK_OFFSET = 11, 0.105 - 0.1034


def make_targets(n: int) -> dict[str, np.ndarray]:
    """The three target sets, (n, 4, 4) each, robot frame."""
    from scipy.spatial.transform import Rotation

    from dualgrasp.robot.kinematics import PANDA_ARM, base_transform, forward

    rng = np.random.default_rng(0)
    fk = forward(rng.uniform(PANDA_ARM.q_min, PANDA_ARM.q_max, size=(n, 7)))
    T_robot_base = np.linalg.inv(base_transform(ARM_BASE))
    table = np.tile(np.eye(4), (n, 1, 1))
    table[:, :3, 3] = rng.uniform(*WORKSPACE, size=(n, 3))
    R = Rotation.random(n, random_state=1).as_matrix()
    up = R[:, 2, 2] > 0.2
    R[up] = R[up] @ np.diag([1.0, -1.0, -1.0])  # half a turn about x: the approach turns down
    table[:, :3, :3] = R
    table = T_robot_base @ table
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    far = fk.copy()
    far[:, :3, 3] = [0.0, 0.0, PANDA_ARM.d[0]] + 1.2 * d
    rng2 = np.random.default_rng(2)
    q = rng2.uniform(PANDA_ARM.q_min, PANDA_ARM.q_max, size=(n, 7))
    at, low = rng2.random((n, 7)) < 0.4, rng2.random((n, 7)) < 0.5
    q = np.where(at & low, PANDA_ARM.q_min + rng2.uniform(0, 0.05, (n, 7)), q)
    q = np.where(at & ~low, PANDA_ARM.q_max - rng2.uniform(0, 0.05, (n, 7)), q)
    return {"fk": fk, "table": table, "edge": forward(q), "far": far}


class Sim:
    """One panda.urdf in a quiet DIRECT client, placed like ``build_world`` places the left arm."""

    def __init__(self, stack):
        from dualgrasp.robot.kinematics import base_transform
        from dualgrasp.robot.bullet import pybullet_client
        from dualgrasp.robot.kinematics import PANDA_ARM

        self.p, self.cid = stack.enter_context(pybullet_client())
        self.robot = self.p.loadURDF("franka_panda/panda.urdf", list(ARM_BASE), useFixedBase=True,
                                     physicsClientId=self.cid)
        self.home = tuple(PANDA_ARM.q_nominal)
        self.T_base_robot = base_transform(ARM_BASE)

    def set_q(self, q) -> None:
        for j in range(7):
            self.p.resetJointState(self.robot, j, float(q[j]), physicsClientId=self.cid)

    def tcp(self, q) -> np.ndarray:
        """TCP pose (4, 4), robot frame, of pybullet's arm at joints ``q``."""
        from dualgrasp.robot.kinematics import pose_matrices

        self.set_q(q)
        s = self.p.getLinkState(self.robot, 8, computeForwardKinematics=True, physicsClientId=self.cid)
        T = pose_matrices(s[4], s[5])[0]
        T[:3, 3] += 0.1034 * T[:3, 2]
        return np.linalg.inv(self.T_base_robot) @ T

    def ik(self, T_robot: np.ndarray, calls: int) -> np.ndarray:
        """(N, 7) pybullet IK for each target, from the home pose; ``calls`` > 1 iterates as execute.py does."""
        from scipy.spatial.transform import Rotation

        T = self.T_base_robot @ T_robot
        out = np.empty((len(T), 7))
        p, cid, robot = self.p, self.cid, self.robot
        for k in range(len(T)):
            pos = list(T[k, :3, 3] + GRASP_LINK_OFFSET * T[k, :3, 2])
            quat = list(Rotation.from_matrix(T[k, :3, :3]).as_quat())
            self.set_q(self.home)
            for _ in range(calls):
                q = p.calculateInverseKinematics(robot, GRASP_LINK, pos, quat, maxNumIterations=200,
                                                 residualThreshold=1e-5, physicsClientId=cid)
                if calls > 1:
                    self.set_q(q)
            out[k] = q[:7]
        return out

    def check(self, T_robot: np.ndarray, q: np.ndarray) -> dict[str, Any]:
        """Errors of joints ``q`` (N, 7) for the targets in pybullet, success counts, limit violations."""
        from scipy.spatial.transform import Rotation

        from dualgrasp.robot.kinematics import PANDA_ARM

        got = np.stack([self.tcp(x) for x in q])
        pos = np.linalg.norm(got[:, :3, 3] - T_robot[:, :3, 3], axis=1)
        rot = Rotation.from_matrix(got[:, :3, :3] @ np.swapaxes(T_robot[:, :3, :3], 1, 2)).magnitude()
        ok = (pos <= TOL_POS) & (rot <= TOL_ROT)
        inside = np.all((q >= PANDA_ARM.q_min - 1e-9) & (q <= PANDA_ARM.q_max + 1e-9), axis=1)
        return {"success": ok, "pos": pos, "rot": rot, "inside_limits": inside}


def timed(fn, repeats: int, warmup: int) -> tuple[list[float], Any]:
    out = None
    for _ in range(warmup):
        out = fn(-1)
    times = []
    for r in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        out = fn(r)
        times.append((time.perf_counter() - t0) * 1e3)
    return times, out


def timed_pair(fns, repeats: int, warmup: int) -> tuple[list[list[float]], list[Any]]:
    """Like :func:`timed` for several functions, their timed runs alternating (the same load for each)."""
    outs: list[Any] = [None] * len(fns)
    for _ in range(warmup):
        outs = [fn(-1) for fn in fns]
    times: list[list[float]] = [[] for _ in fns]
    for r in range(repeats):
        for k, fn in enumerate(fns):
            gc.collect()
            t0 = time.perf_counter()
            outs[k] = fn(r)
            times[k].append((time.perf_counter() - t0) * 1e3)
    return times, outs


def _solver_summary(ik, chk, times) -> dict[str, Any]:
    """One solver's row: its times, success (ours and pybullet's check of its joints) and errors."""
    s = ik.success
    return {"time": summarize_ms(times), "success": float(s.mean()),
            "success_in_pybullet": float(chk["success"].mean()),
            "agree_with_pybullet": bool(np.array_equal(s, chk["success"])),
            "inside_limits": float(chk["inside_limits"].mean()),
            "attempts_hist": np.bincount(ik.attempts, minlength=10).tolist(),
            "pos_err_mm_p50_p99_max": _pct(chk["pos"][s] * 1e3),
            "rot_err_mrad_p50_p99_max": _pct(chk["rot"][s] * 1e3)}


def run(args: argparse.Namespace) -> dict[str, Any]:
    from contextlib import ExitStack

    from dualgrasp.robot.kinematics import solve_ik

    targets = make_targets(args.targets)
    res: dict[str, Any] = {}
    with ExitStack() as stack:
        sim = Sim(stack)
        for name, T in targets.items():
            row: dict[str, Any] = {}
            (t_new, t_old), (ik, ik_old) = timed_pair(
                [lambda r, T=T: solve_ik(T, rng=np.random.default_rng(r + 1)),
                 lambda r, T=T: solve_ik(T, rng=np.random.default_rng(r + 1), analytic=False)],
                args.repeats, args.warmup)
            chk = sim.check(T, ik.q)
            s = ik.success
            row["ours"] = _solver_summary(ik, chk, t_new)
            row["numerical"] = _solver_summary(ik_old, sim.check(T, ik_old.q), t_old)
            if name != "far":
                # The reference: the numerical solver with many restarts, and the closed form with a
                # fine sweep (512 joint 7 samples) and the same restarts, either solving.
                ex = solve_ik(T, rng=np.random.default_rng(99), restarts=30, iterations=80, analytic=False).success
                ex |= solve_ik(T, rng=np.random.default_rng(99), restarts=30, iterations=80, q7_samples=512,
                               fallback_restarts=30).success
                row["exhaustive_success"] = float(ex.mean())
                for key, solved in (("ours", ik.success), ("numerical", ik_old.success)):
                    row[key]["found_of_exhaustive"] = float((solved & ex).sum() / max(ex.sum(), 1))
            if name == "table":  # the planner's pattern: many small batches
                chunks = [T[i:i + 10] for i in range(0, min(len(T), 200), 10)]
                (b_new, b_old), _ = timed_pair(
                    [lambda r: [solve_ik(c, rng=np.random.default_rng(r + 1)) for c in chunks],
                     lambda r: [solve_ik(c, rng=np.random.default_rng(r + 1), analytic=False) for c in chunks]],
                    args.repeats, args.warmup)
                row["batches_of_10"] = {"batches": len(chunks), "ours": summarize_ms(b_new),
                                        "numerical": summarize_ms(b_old)}
            for label, calls in (("pybullet_single", 1), ("pybullet_execute", 8)):
                times, q = timed(lambda r, T=T, calls=calls: sim.ik(T, calls), args.pb_repeats, 0)
                chk = sim.check(T, q)
                ok = chk["success"]
                row[label] = {"time": summarize_ms(times), "success": float(ok.mean()),
                              "success_inside_limits": float((ok & chk["inside_limits"]).mean()),
                              "solved_outside_limits": int((ok & ~chk["inside_limits"]).sum()),
                              "pos_err_mm_p50_p99_max": _pct(chk["pos"][ok] * 1e3),
                              "rot_err_mrad_p50_p99_max": _pct(chk["rot"][ok] * 1e3),
                              "pos_err_mm_failures_p50": float(np.median(chk["pos"][~ok] * 1e3)) if (~ok).any()
                              else None}
                if name == "table":
                    row[label]["ours_solved_pybullet_failed"] = int((s & ~ok).sum())
                    row[label]["pybullet_solved_ours_failed"] = int((~s & ok).sum())
            res[name] = row
    return res


def _pct(a: np.ndarray) -> list[float] | None:
    if len(a) == 0:
        return None
    return [float(x) for x in np.percentile(a, [50, 99, 100])]


def check_targets(rep: dict[str, Any]) -> list[dict[str, Any]]:
    r = rep["results"]
    t = r["fk"]["ours"]["time"]["median_ms"] / 1e3
    out = [{"target": f"solve_ik, {rep['n_targets']} FK targets: median < {TARGET_S:g} s", "value": t, "unit": "s",
            "status": "PASS" if t < TARGET_S else "FAIL"}]
    s = r["fk"]["ours"]["success_in_pybullet"]
    out.append({"target": f"solve_ik success on FK targets (checked in pybullet) > {TARGET_SUCCESS:.0%}",
                "value": s * 100, "unit": "%", "status": "PASS" if s > TARGET_SUCCESS else "FAIL"})
    s = r["far"]["ours"]["success"]
    out.append({"target": "solve_ik success on targets 1.2 m away = 0", "value": s * 100, "unit": "%",
                "status": "PASS" if s == 0 else "FAIL"})
    return out


def print_report(rep: dict[str, Any]) -> None:
    m = rep["machine"]
    print_header(rep, "dualgrasp benchmark: batched Panda IK (closed form + numpy LM) vs pybullet "
                 "calculateInverseKinematics", 96,
                 f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, pybullet {m['pybullet']}, "
                 f"dualgrasp {m['dualgrasp']} (git {m['git'] or '-'})")
    print(f"protocol  : {rep['n_targets']} targets per set; solve_ik: {rep['warmup']} warm-up + {rep['repeats']} timed "
          f"runs (rng = default_rng(run + 1)); pybullet: {rep['pb_repeats']} timed loops; success = within "
          f"{TOL_POS * 1e3:g} mm / {TOL_ROT:g} rad in pybullet at the returned joints")
    for name, row in rep["results"].items():
        print()
        o = row["ours"]
        head = {"fk": "FK-generated (all reachable)", "table": "planner-like grasps on the table",
                "edge": "FK-generated near the joint limits (all reachable)",
                "far": "1.2 m from the shoulder (none reachable)"}[name]
        print(f"{name}: {head}" + (f"; exhaustive IK (30 restarts x 80 its, numerical or closed form with 512 "
                                   f"joint 7 samples) solves {row['exhaustive_success']:.1%}"
                                   if "exhaustive_success" in row else ""))
        for key, label in (("ours", "solve_ik"), ("numerical", "  numerical only")):
            o = row[key]
            ratio = o["time"]["median_ms"] / row["ours"]["time"]["median_ms"]
            tail = f"   ({ratio:.1f}x solve_ik's median)" if key != "ours" else ""
            print(f"  {label:17} {fmt_ms(o['time'])}{tail}")
            print(f"                    success {o['success']:.1%} (in pybullet {o['success_in_pybullet']:.1%}, same "
                  f"targets: {o['agree_with_pybullet']}); inside Franka's limits {o['inside_limits']:.0%}; attempts "
                  f"histogram {o['attempts_hist']}"
                  + (f"; found {o['found_of_exhaustive']:.1%} of the exhaustive solutions" if "found_of_exhaustive" in o
                     else ""))
            if o["pos_err_mm_p50_p99_max"]:
                print(f"                    solved: position error p50/p99/max "
                      f"{_fmt3(o['pos_err_mm_p50_p99_max'])} mm, rotation {_fmt3(o['rot_err_mrad_p50_p99_max'])} mrad")
        o = row["ours"]
        if "batches_of_10" in row:
            b = row["batches_of_10"]
            print(f"  {b['batches']} batches of 10: solve_ik {fmt_ms(b['ours'])}; "
                  f"numerical only {fmt_ms(b['numerical'])}")
        for label in ("pybullet_single", "pybullet_execute"):
            b = row[label]
            ratio = b["time"]["median_ms"] / o["time"]["median_ms"]
            print(f"  {label:17} {fmt_ms(b['time'])}   ({ratio:.1f}x solve_ik's median)")
            extra = ""
            if "ours_solved_pybullet_failed" in b:
                extra = (f"; solve_ik solved / pybullet failed {b['ours_solved_pybullet_failed']}, the reverse "
                         f"{b['pybullet_solved_ours_failed']}")
            print(f"                    success {b['success']:.1%} ({b['success_inside_limits']:.1%} inside Franka's "
                  f"limits; {b['solved_outside_limits']} solved outside them){extra}")
            if b["pos_err_mm_p50_p99_max"]:
                print(f"                    solved: position error p50/p99/max {_fmt3(b['pos_err_mm_p50_p99_max'])} mm,"
                      f" rotation {_fmt3(b['rot_err_mrad_p50_p99_max'])} mrad"
                      + (f"; failures: median position error {b['pos_err_mm_failures_p50']:.1f} mm"
                         if b["pos_err_mm_failures_p50"] is not None else ""))
    print()
    print("notes:")
    for note in rep["notes"]:
        print(f"  - {note}")
    print()
    print("targets:")
    for t in rep["targets"]:
        val = f"{t['value']:.3f} s" if t["unit"] == "s" else f"{t['value']:.1f} %"
        print(f"  [{t['status']}] {t['target']:66} measured {val}")


def _fmt3(v: list[float]) -> str:
    return " / ".join(f"{x:.3g}" for x in v)


NOTES = [
    ("solve_ik iterates all targets of the batch together (numpy, no loop over targets); pybullet's IK is one "
     "C call per target (its damped least squares on the URDF) plus the Python loop around it, which is "
     "how execute.py uses it."),
    ("pybullet's IK is called without joint limits, as execute.py calls it: it may return joints outside "
     "Franka's limits (its URDF's own limits are slightly wider), counted above as 'solved outside'."),
    "'table' has no ground truth: 'exhaustive' is an estimate of how many are reachable at all.",
    ("'numerical only' is solve_ik(..., analytic=False): Levenberg-Marquardt from the nominal pose and 8 random "
     "restarts, the solver before the closed form; its timed runs alternate with solve_ik's."),
    ("'far': solve_ik rejects these without iterating (attempts 0: in_workspace, a sound bound on the distance "
     "from the shoulder to the flange axis), hence the ratio; out-of-reach targets that pass that bound cost the "
     "closed form's sweep, and the numerical solver's attempts only where the sweep came near a solution "
     "(just outside the limits or the elbow's reach); the numerical solver alone spends all its restarts on them."),
]


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = make_parser(__doc__)
    p.add_argument("--targets", type=int, default=200, help="targets per set (default 200)")
    p.add_argument("--repeats", type=int, default=15, help="timed solve_ik runs per set (default 15)")
    p.add_argument("--warmup", type=int, default=2, help="untimed solve_ik runs per set (default 2)")
    p.add_argument("--pb-repeats", type=int, default=3, help="timed pybullet loops per set and variant (default 3)")
    add_json_option(p)
    args = p.parse_args(argv)
    if args.targets < 1 or args.repeats < 1 or args.pb_repeats < 1 or args.warmup < 0:
        p.error("--targets, --repeats and --pb-repeats must be >= 1, --warmup >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    argv, args = start(argv, parse_args)
    import scipy

    machine = machine_info({"numpy": np.__version__, "scipy": scipy.__version__,
                            "pybullet": dist_version("pybullet"), "dualgrasp": dist_version("dualgrasp"),
                            "git": git_state(untracked=True)})
    report: dict[str, Any] = {"machine": machine, "command": reproduce_command(__file__, argv),
                              "n_targets": args.targets, "repeats": args.repeats, "warmup": args.warmup,
                              "pb_repeats": args.pb_repeats, "results": run(args),
                              "load_average_at_end": list(os.getloadavg()), "notes": NOTES}
    report["targets"] = check_targets(report)
    print_report(report)
    write_json(args.json, report, default=str)
    return 0  # a benchmark reports; it does not fail CI


if __name__ == "__main__":
    sys.exit(main())
