"""Benchmark: time of `dualgrasp simulate` (build, settle, render two 640x480 views, write).

Target (issue: simulated world): under 5 s per scene on this machine.

    .venv/bin/python benchmarks/simulate.py [--seeds 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_model  # noqa: E402

TARGET_S = 5.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per task (0..N-1)")
    ap.add_argument("--json", type=Path, help="also write the results as JSON")
    args = ap.parse_args(argv)

    from dualgrasp.sim.tasks import task_ids
    from dualgrasp.sim.world import save_simulated, simulate

    print("dualgrasp benchmark: simulate (pybullet DIRECT, tiny renderer, two 640x480 RGB-D views)")
    print(f"machine   : {cpu_model(unknown='unknown')}, {os.cpu_count()} logical cores; "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    print(f"reproduce : .venv/bin/python benchmarks/simulate.py --seeds {args.seeds}")
    simulate("stir", 0)  # warm-up: imports, pybullet data paths
    rows = {}
    tmp = Path(tempfile.mkdtemp(prefix="dg-sim-bench-"))
    try:
        for task in task_ids():
            times = []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                save_simulated(simulate(task, seed), tmp / f"{task}_{seed}")
                times.append(time.perf_counter() - t0)
            rows[task] = times
            print(f"  {task:12s} median {np.median(times):6.2f} s   max {max(times):6.2f} s   (n={len(times)})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    all_times = [t for ts in rows.values() for t in ts]
    med, worst = float(np.median(all_times)), float(max(all_times))
    print(f"all       : median {med:.2f} s, max {worst:.2f} s over {len(all_times)} scenes")
    print(f"target    : [{'PASS' if worst < TARGET_S else 'FAIL'}] every scene under {TARGET_S:.0f} s "
          f"(slowest {worst:.2f} s)")
    if args.json:
        args.json.write_text(json.dumps({"per_task_s": rows, "median_s": med, "max_s": worst}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
