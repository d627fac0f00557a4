"""From an observation to a fused cloud and object proposals, in one call.

This is the first stage of the planner and what ``dualgrasp fuse`` runs::

    obs = dualgrasp.load_scene("my_scene")          # or built from live images
    result = dualgrasp.perceive(obs, PerceptionConfig(refine=True))
    result.cloud.points, result.proposals.objects
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from dualgrasp.geometry.fusion import FusionConfig, SceneCloud, fuse
from dualgrasp.geometry.proposals import ProposalConfig, SceneProposals, propose_objects
from dualgrasp.geometry.registration import RegistrationConfig, ViewAlignment, align_views
from dualgrasp.scene import Observation

__all__ = ["PerceptionConfig", "Perception", "perceive"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PerceptionConfig:
    """Options of :func:`perceive`.

    Attributes:
        refine: Refine every non-reference camera's extrinsics by ICP before fusing.
        measure: Measure the cross-view disagreement, on the whole views here and on the
            objects' points for the plan's warnings (always done when refining). Costs a few
            hundred milliseconds on two 640x480 views.
        reference: Index or name of the camera whose calibration anchors the others.
        fusion: Fusion options.
        registration: Cross-view measurement and ICP options.
        proposals: Plane removal and clustering options.
    """

    refine: bool = False
    measure: bool = True
    reference: int | str = 0
    fusion: FusionConfig = field(default_factory=FusionConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    proposals: ProposalConfig = field(default_factory=ProposalConfig)


@dataclass(frozen=True)
class Perception:
    """Result of :func:`perceive`.

    Attributes:
        observation: The input, with refined ``T_base_cam`` when refinement ran.
        alignment: Per camera, the cross-view disagreement measured (and corrected).
        cloud: The fused scene cloud.
        proposals: Support plane and object proposals.
        timings_s: Seconds per stage.
    """

    observation: Observation
    alignment: tuple[ViewAlignment, ...]
    cloud: SceneCloud
    proposals: SceneProposals
    timings_s: dict[str, float]


def perceive(obs: Observation, config: PerceptionConfig = PerceptionConfig(), *,
             rng: np.random.Generator | None = None) -> Perception:
    """Measure (and optionally refine) calibration, fuse the views, propose objects.

    Args:
        obs: Calibrated views.
        config: Options.
        rng: Randomness for RANSAC; default ``numpy.random.default_rng(0)``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if len(obs.views) > 1 and (config.measure or config.refine):
        obs, alignment = align_views(obs, refine=config.refine, reference=config.reference,
                                     fusion=config.fusion, config=config.registration)
    else:
        alignment = [ViewAlignment(v.name, i == 0, 0, None, None, v.T_base_cam) for i, v in enumerate(obs.views)]
    timings["align"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cloud = fuse(obs, config.fusion)
    timings["fuse"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    proposals = propose_objects(cloud, obs, config.proposals, rng=rng)
    timings["proposals"] = time.perf_counter() - t0
    return Perception(observation=obs, alignment=tuple(alignment), cloud=cloud, proposals=proposals,
                      timings_s=timings)
