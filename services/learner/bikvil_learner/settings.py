"""Every threshold of the learner, one documented dataclass per step (defaults: the paper and the reference implementation's values; docs/learner.md lists them).

Units: metres, resampled steps (``Preprocess.steps`` per demo), radians. ``Settings()`` holds them all;
``Settings.flat()`` turns them into ``{"grasp.contact_distance": 0.1, ...}`` for the task model.

At run time: :meth:`Settings.load` reads a settings file (``--settings`` of ``bikvil learn``, or
``BIKVIL_LEARNER_SETTINGS``; TOML/JSON ``{"pce": {"p2p_spread": 0.12}}``) and the variables
``BIKVIL_LEARNER_<STEP>_<NAME>`` (e.g. ``BIKVIL_LEARNER_PCE_P2P_SPREAD=0.12``; ``BIKVIL_LEARNER_<NAME>`` when the
name is unique) through :func:`bikvil_shared.settings.load`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Literal, Mapping

from bikvil_shared import settings as _settings
from bikvil_shared.hand import MIDDLE_MCP

from .vmp import VMPSettings


class LearnerError(ValueError):
    """Input the learner cannot use; the message names the demo and the key (e.g. ``points/cup``)."""


@dataclass
class PreprocessSettings:
    steps: int = 30                   #: every demo's task segment is resampled to this many time steps
    min_demos: int = 1                #: fewer demos than this is an error
    hand_scale_factor: float = 3.0    #: a hand's spatial scale s = this × its diameter (reference: 3)
    max_hand_missing: float = 0.5     #: a hand missing (NaN) in more than this fraction of steps is an error
    smooth_window: int = 5            #: Savitzky–Golay window (steps) smoothing every resampled trajectory; 0 = off


@dataclass
class SaliencySettings:
    sg_window: int = 15               #: Savitzky–Golay window (steps), clamped to the trajectory length
    sg_order: int = 2                 #: Savitzky–Golay polynomial order
    velocity: float = 0.005           #: a step moves when the mean point speed exceeds this (m per step)
    displacement: float = 0.10        #: ... or the mean offset to the final position exceeds this × extent on an axis
    min_extent: float = 0.05          #: per-axis extent floor (m), so thin objects are not "moving" by noise
    fixed_fraction: float = 0.10      #: a demo is fixed for an object when fewer than this fraction of steps move
    static_fraction: float = 0.80     #: an object is static when at least this fraction of demos are fixed


@dataclass
class GraspSettings:
    contact_distance: float = 0.10    #: contact: min distance hand joints × object points below this (m)
    neighbours: int = 50              #: Q object points nearest to the hand reference point (paper 50, reference 30)
    reference_joint: int = MIDDLE_MCP  #: the hand's reference point (joint 9, the middle finger's MCP)
    change_rate: float = 0.005        #: firm grasp: weighted mean distance change below this (m per step)
    weight_offset: float = 0.01       #: weights of that mean: 1 / (distance + this), m (nearer points count more)
    fraction: float = 0.70            #: grasp when the median over demos of the grasp-step fraction exceeds this


@dataclass
class InvarianceSettings:
    orientation_weight: float = 1.0   #: weight of r^o (end-orientation spread / π) in the master score
    position_weight: float = 1.0      #: weight of r^p (end-position spread / object diameter)
    combine: Literal["min", "sum"] = "min"  #: "min": paper's argmin over {r^p, r^o}; "sum": both must be invariant


@dataclass
class FrameSettings:
    candidates: int = 48              #: candidate frame centres per master (farthest-point sampled)
    neighbours: int = 80              #: canonical neighbours aligned by Kabsch per frame
    origin_neighbours: int = 25       #: the frame origin is the median of this many nearest canonical points


@dataclass
class PCESettings:
    p2p_spread: float = 0.10          #: p2p when ‖σ‖ < this (σ_i = √λ_i / s_slave)
    line_major: float = 0.20          #: p2l when σ1 > this ...
    line_minor: float = 0.02          #: ... and σ2 < this
    plane_major: float = 0.20         #: p2P when σ1, σ2 > this ...
    plane_minor: float = 0.02         #: ... and σ3 < this ...
    plane_ratio: float = 0.30         #: ... and σ2/σ1 > this
    curvature_min: float = 0.3        #: p2c/p2S accepted when the PME curvature score lies in [min, max]
    curvature_max: float = 2.0
    manifold_residual: float = 0.02   #: p2S: RMS distance of the demos to the surface / s_slave below this
    curve_residual: float = 0.08      #: p2c: the same for the curve; below p2p_spread (a curve tolerates the scatter a point does)
    manifold_candidates: int = 2      #: PME fits tried per slave-point cluster (the flattest candidates)
    min_demos_p2p: int = 3            #: fewest demos to accept each constraint type (reference values; p2S ours)
    min_demos_p2l: int = 4
    min_demos_p2P: int = 5
    min_demos_p2c: int = 8
    min_demos_p2S: int = 10
    cluster_distance: float = 0.4     #: slave points are clustered (average linkage) at this × s_slave
    origin_weight: float = 0.5        #: score = spread/threshold + this × ‖keypoint − origin‖/s_master
    prune_redundant: bool = True      #: drop pairs a static real master makes redundant (truncation.prune_redundant)


@dataclass
class CoordinationSettings:
    symmetric_change_rate: float = 0.005  #: symmetric: hand distance changes below this (m per step) ...
    symmetric_window: float = 0.5     #: ... during at least this fraction of the moving steps (median over demos)


@dataclass
class ServiceSettings:
    """The learner service's own settings (not the model's)."""

    batch_wait: float = 0.3         #: seconds to wait after a demo for more of a burst before learning once
    progress_interval: float = 0.1  #: least seconds between two Progress messages of one task
    reconcile_interval_s: float = 30.0  #: seconds between two reconciliations with ingest's store (and at start)
    reconcile_timeout_s: float = 5.0    #: seconds ingest has to answer a reconciliation


@dataclass
class Settings:
    """All learner settings; ``vmp`` goes to the movement-primitive fitter."""

    preprocess: PreprocessSettings = field(default_factory=PreprocessSettings)
    saliency: SaliencySettings = field(default_factory=SaliencySettings)
    grasp: GraspSettings = field(default_factory=GraspSettings)
    invariance: InvarianceSettings = field(default_factory=InvarianceSettings)
    frames: FrameSettings = field(default_factory=FrameSettings)
    pce: PCESettings = field(default_factory=PCESettings)
    coordination: CoordinationSettings = field(default_factory=CoordinationSettings)
    vmp: VMPSettings = field(default_factory=VMPSettings)
    service: ServiceSettings = field(default_factory=ServiceSettings)   #: the service's, not the model's

    @classmethod
    def load(cls, env: Mapping[str, str] | None = None, file: str | Path | None = None, **override) -> "Settings":
        """Defaults < settings file < ``BIKVIL_LEARNER_*`` variables < ``override`` (``"pce.p2p_spread"``)."""
        return _settings.load(cls, "learner", env, file, **override)

    def flat(self) -> dict[str, float]:
        """``{"step.name": value}`` of every numeric setting (what the task model records)."""
        out: dict[str, float] = {}
        for f in fields(self):
            if f.name == "service":
                continue
            sub = getattr(self, f.name)
            if is_dataclass(sub):
                for g in fields(sub):
                    v = getattr(sub, g.name)
                    if isinstance(v, (int, float)) and not isinstance(v, bool):
                        out[f"{f.name}.{g.name}"] = float(v)
        return out

