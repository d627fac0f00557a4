"""dualgrasp: task-aware bimanual grasp planning for a dual-arm robot.

The Python API mirrors the CLI; every command is a thin shell over these calls::

    import dualgrasp as dg

    obs = dg.load_scene("runs/arc2017_scene")       # or dg.Observation((dg.make_view(...), ...))
    result = dg.perceive(obs, dg.PerceptionConfig(refine=True))
    for p in result.proposals.objects:
        print(p.id, p.center, p.extent)

Conventions (units, frames, grasp frame) are in docs/conventions.md.
"""

from dualgrasp.errors import DualgraspError, InputError, OutputError, SceneError
from dualgrasp.geometry.fusion import FusionConfig, SceneCloud, fuse
from dualgrasp.geometry.proposals import ObjectProposal, ProposalConfig, SceneProposals, propose_objects
from dualgrasp.geometry.registration import RegistrationConfig, ViewAlignment, align_views
from dualgrasp.io.scene_format import load_scene, save_scene
from dualgrasp.perception import Perception, PerceptionConfig, perceive
from dualgrasp.scene import CameraView, Observation, Workspace, make_view

__version__ = "0.1.0"

__all__ = [
    "CameraView",
    "DualgraspError",
    "FusionConfig",
    "InputError",
    "ObjectProposal",
    "Observation",
    "OutputError",
    "Perception",
    "PerceptionConfig",
    "ProposalConfig",
    "RegistrationConfig",
    "SceneCloud",
    "SceneError",
    "SceneProposals",
    "ViewAlignment",
    "Workspace",
    "align_views",
    "fuse",
    "load_scene",
    "make_view",
    "perceive",
    "propose_objects",
    "save_scene",
]
