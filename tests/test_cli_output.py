"""A quiet CLI (issue 16, item 7): warnings and the summary by default, INFO with -v, DEBUG with
-vv; nothing wrapped at 80 columns when the output is not a terminal; ``--no-report``; a lazy
``import dualgrasp``. Timings are not tested here: benchmarks/cli_speed.py measures them.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cli_helpers import _restore_root_logger, run  # noqa: F401

pytest.importorskip("pybullet")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from dualgrasp.sim.world import save_simulated, simulate

    return save_simulated(simulate("pour", 0), tmp_path_factory.mktemp("quiet") / "scene")


def plan(capsys, scene, out, *extra, flags=()):
    return run(capsys, [*flags, "plan", scene, "--task", "Pour from the bottle into the kettle", "--objects",
                        "bottle,cup,kettle", "--out", out, *extra])


def test_plan_is_quiet_by_default(scene, tmp_path, capsys):
    code, out, err = plan(capsys, scene, tmp_path / "p")
    assert code == 0, out + err
    assert "fused" not in err and "info:" not in err  # no progress logging by default
    assert "task: 'Pour from the bottle into the kettle'" in out and "plan -> " in out
    # Each warning of the summary is one line, however long (not a terminal: no wrapping).
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert doc["warnings"]
    lines = out.splitlines()
    for w in doc["warnings"]:
        assert f"  warning: {w}" in lines, (w, out)
    assert any(len(line) > 100 for line in lines)


@pytest.mark.parametrize("flags, info, debug", [(("-v",), True, False), (("-vv",), True, True),
                                                 (("--verbose", "--verbose"), True, True), (("-q",), False, False)])
def test_verbosity(scene, tmp_path, capsys, flags, info, debug):
    code, out, err = plan(capsys, scene, tmp_path / "p", flags=flags)
    assert code == 0, out + err
    assert ("info: fused 2 views" in err) == info, err
    assert ("debug:" in err) == debug
    for line in err.splitlines():  # one plain line per record
        assert line.split(":", 1)[0] in ("info", "debug", "warning", "error"), line
    if "-q" in flags:
        assert "warning:" not in err


def test_no_report(scene, tmp_path, capsys):
    code, out, err = plan(capsys, scene, tmp_path / "p", "--no-report")
    assert code == 0, out + err
    assert not (tmp_path / "p" / "report.html").exists() and (tmp_path / "p" / "scene3d.npz").is_file()
    assert "no report: `dualgrasp report" in out
    code, out, err = run(capsys, ["report", tmp_path / "p"])  # made later from what was written
    assert code == 0 and (tmp_path / "p" / "report.html").is_file(), out + err


def test_import_dualgrasp_and_the_cli_are_lazy():
    """``import dualgrasp`` and the command line's module load no scipy, OpenCV, pydantic or numpy
    (``dualgrasp --help`` pays for none of them); the API is still there on first use."""
    code = ("import sys, dualgrasp, dualgrasp.cli; heavy = [m for m in ('scipy', 'cv2', 'pydantic', 'numpy', "
            "'plotly', 'openai', 'pybullet') if m in sys.modules]; print(heavy); "
            "print(dualgrasp.make_view.__module__, dualgrasp.load_scene.__module__)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    heavy, modules = proc.stdout.splitlines()
    assert heavy == "[]", heavy
    assert modules == "dualgrasp.scene dualgrasp.io.scene_format"
    import dualgrasp

    assert set(dualgrasp.__all__) <= set(dir(dualgrasp))
    with pytest.raises(AttributeError):
        dualgrasp.no_such_thing  # noqa: B018


def test_the_plan_pipeline_loads_no_scipy_optimize_or_ndimage():
    """What ``dualgrasp plan`` imports to plan with the rules reasoner and write the plan leaves
    out scipy.optimize and scipy.ndimage (a tenth of a second of every command, issue 16): the
    grounding's matching and the grid clustering use scipy.sparse, which the k-d trees load anyway."""
    code = ("import sys; import dualgrasp.planning.plan, dualgrasp.plan_directory, dualgrasp.reasoning.rules, "
            "dualgrasp.perception; print([m for m in ('scipy.optimize', 'scipy.ndimage') if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]", proc.stdout
