"""The learner: demos → task model (Bi-KVIL, paper §IV; docs/learner.md), a pure function of arrays.

Steps: preprocess → motion saliency and virtual objects → grasps → pose invariance (order of the moving
objects) → rough graph (every moving object under every static/virtual object and every moving object ranked
above it) → candidate frames and PCE per pair → truncation (empty pairs; pairs a static real master makes
redundant) and pose constraints for free moving masters → VMPs → grasp edges, levels, coordination →
:class:`bikvil_proto.model.TaskModel`. Every trajectory is lightly Savitzky–Golay smoothed after resampling.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.model import (Constraint, Coordination, Edge, GraspInfo, ObjectNode, PoseGeometry, TaskModel,
                                make_geometry)
from bikvil_shared.trajectory import Demo

from . import pme, vmp
from .coordination import coordinate, symmetric_fraction
from .frames import CandidateFrames, candidate_frames, frame_poses, to_local
from .grasp import Grasp, detect, travel_steps
from .invariance import angle, mean_rotation, object_poses, rank
from .model import FrameRegistry
from .pce import PRIORITY, Found, estimate
from .preprocess import Prepared, prepare
from .saliency import saliency, smooth, virtual_name, virtual_points
from .settings import LearnerError, SaliencySettings, Settings
from .truncation import levels, prune_redundant, truncate

Progress = Callable[[str, int, int], None]


class _Scene:
    """Points, canonical shapes and scales of every node (real and virtual objects), with cached frames."""

    def __init__(self, prep: Prepared, moving: list[str], st: Settings):
        self.prep, self.st = prep, st
        self.points = dict(prep.points)
        self.canonical = dict(prep.canonical)
        self.scale = dict(prep.scale)
        for m in moving:
            v = virtual_name(m)
            self.points[v] = virtual_points(prep.points[m])
            self.canonical[v] = prep.canonical[m]
            self.scale[v] = prep.scale[m]
        self._frames: dict[str, CandidateFrames] = {}

    def frames(self, name: str) -> CandidateFrames:
        if name not in self._frames:
            self._frames[name] = candidate_frames(name, self.canonical[name], self.st.frames)
        return self._frames[name]

    def frame_over_time(self, name: str, f: int) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (N, T, 3, 3) and origin (N, T, 3) of candidate frame f on node ``name``."""
        cf = self.frames(name)
        one = CandidateFrames(name, cf.centres[f:f + 1], cf.neighbours[f:f + 1], cf.local_coords[f:f + 1])
        R, o = frame_poses(one, self.points[name])
        return R[:, :, 0], o[:, :, 0]


def _vmp(trajs: list[np.ndarray], prep: Prepared, st: Settings):
    return vmp.fit_vmp(trajs, prep.durations, st.vmp)


def _constraint_vmp(scene: _Scene, master: str, slave: str, found: Found, st: Settings):
    R, o = scene.frame_over_time(master, found.frame)
    x = scene.points[slave][:, :, found.keypoint]                                   # (N, T, 3)
    local = np.einsum("ntji,ntj->nti", R, x - o)
    return _vmp(list(local), scene.prep, st)


def _pose_constraint(scene: _Scene, m: str, f: int, st: Settings) -> Constraint:
    """Pose of m's frame f relative to the same frame on its virtual object; 6-D VMP."""
    v = virtual_name(m)
    Rm, om = scene.frame_over_time(m, f)
    Rv, ov = scene.frame_over_time(v, f)
    R_rel = np.einsum("ntji,ntjk->ntik", Rv, Rm)
    p_rel = np.einsum("ntji,ntj->nti", Rv, om - ov)
    R_end = mean_rotation(R_rel[:, -1])
    p_end = p_rel[:, -1].mean(axis=0)
    sp = float(np.sqrt(((p_rel[:, -1] - p_end) ** 2).sum(axis=1).mean()) / scene.scale[m])
    so = float(np.sqrt((angle(np.einsum("ji,njk->nik", R_end, R_rel[:, -1])) ** 2).mean()) / np.pi)
    trajs = [vmp.poses_to_vectors(p_rel[n], R_rel[n], R_end) for n in range(p_rel.shape[0])]
    return Constraint(priority=PRIORITY["pose"], keypoint=int(scene.frames(m).centres[f]), frame=0,  # set by caller
                      geometry=PoseGeometry(position=p_end.tolist(), rotation=R_end.reshape(-1).tolist()),
                      spread=[sp, so], vmp=_vmp(trajs, scene.prep, st))


def _default_frame(scene: _Scene, name: str) -> int:
    """The candidate frame of ``name`` whose centre is nearest the object's centroid."""
    cf = scene.frames(name)
    c = scene.canonical[name]
    return int(np.argmin(np.linalg.norm(c[cf.centres] - c.mean(axis=0), axis=1)))


def _grasp_info(scene: _Scene, g: Grasp, reg: FrameRegistry, joint: int) -> GraspInfo:
    """The hand's joints in the object frame nearest the hand, at the middle of the grasp (median over demos)."""
    hand = scene.prep.hands[g.hand]
    N, T = g.steps.shape
    mids = [int(np.median(np.flatnonzero(g.steps[n]))) if g.steps[n].any() else T // 2 for n in range(N)]
    cf = scene.frames(g.obj)
    pts = scene.points[g.obj]
    R, o = frame_poses(cf, pts[np.arange(N), mids])                                # (N, F, 3, 3), (N, F, 3)
    ref = hand[np.arange(N), mids, joint]                                            # (N, 3)
    f = int(np.argmin(np.median(np.linalg.norm(o - ref[:, None, :], axis=-1), axis=0)))
    local = np.einsum("nji,nqj->nqi", R[:, f], hand[np.arange(N), mids] - o[:, f][:, None, :])
    idx = reg.add(g.obj, cf.centres[f], cf.neighbours[f], cf.local_coords[f])
    return GraspInfo(frame=idx, hand_points=NDArray.from_numpy(np.median(local, axis=0)), fraction=g.fraction)


def learn(demos: list[Demo], settings: Settings | None = None, progress: Progress | None = None) -> TaskModel:
    """Learn the task model of one task from its demos; :class:`LearnerError` on unusable input."""
    st = settings or Settings()
    report = progress or (lambda stage, done, total: None)
    report("preprocess", 0, 1)
    prep = prepare(demos, st.preprocess)
    # light Savitzky–Golay smoothing against tracking noise (the perception pipeline's, paper §IV-A)
    sm = SaliencySettings(sg_window=st.preprocess.smooth_window, sg_order=st.saliency.sg_order)
    if st.preprocess.smooth_window > st.saliency.sg_order:
        prep.points = {o: smooth(p, sm)[0] for o, p in prep.points.items()}
        prep.hands = {h: smooth(p, sm)[0] for h, p in prep.hands.items()}
    report("preprocess", 1, 1)

    report("saliency", 0, 1)
    motion = saliency(prep.points, st.saliency)
    static = [o for o in prep.objects if motion[o].static]
    moving = [o for o in prep.objects if not motion[o].static]
    scene = _Scene(prep, moving, st)
    statics = static + [virtual_name(m) for m in moving]
    report("saliency", 1, 1)

    report("grasp", 0, 1)
    grasps = detect(prep.hands, prep.points, motion, st.saliency.velocity, st.grasp)
    report("grasp", 1, 1)

    report("invariance", 0, 1)
    poses = {n: object_poses(scene.points[n], scene.canonical[n]) for n in statics + moving}
    inv = rank(poses, moving, statics, scene.scale, st.invariance)
    report("invariance", 1, 1)

    rough = [(s, m) for i, m in enumerate(inv.order) for s in statics + inv.order[:i]]
    found: dict[tuple[str, str], list[Found]] = {}
    end_frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, (M, S) in enumerate(rough):
        report("constraints", k, len(rough))
        if M not in end_frames:
            end_frames[M] = frame_poses(scene.frames(M), scene.points[M][:, -1])   # (N, F, 3, 3), (N, F, 3)
        R, o = end_frames[M]
        local = np.swapaxes(to_local(R, o, scene.points[S][:, -1]), 0, 1)         # (F, N, P, 3)
        found[(M, S)] = estimate(local, scene.canonical[S], scene.scale[S], scene.scale[M], st.pce,
                                 pme.fit_curve, pme.fit_surface)
    report("constraints", len(rough), len(rough))

    kept, _ = truncate(found, moving)
    if st.pce.prune_redundant:
        kept = prune_redundant(kept, set(static), {virtual_name(m) for m in moving}, lambda f: f.priority)
    kept, free = truncate(kept, moving)
    reg = FrameRegistry()
    edges: list[Edge] = []
    n_vmp = sum(len(v) for v in kept.values()) + len(free)
    done = 0
    for (M, S), fs in sorted(kept.items(), key=lambda kv: (inv.order.index(kv[0][1]), kv[0][0])):
        cons = []
        for fd in sorted(fs, key=lambda x: (x.priority, x.score)):
            report("vmp", done, n_vmp)
            done += 1
            cf = scene.frames(M)
            idx = reg.add(M, cf.centres[fd.frame], cf.neighbours[fd.frame], cf.local_coords[fd.frame])
            cons.append(Constraint(priority=fd.priority, keypoint=fd.keypoint, frame=idx,
                                   geometry=make_geometry(fd.type, fd.geometry), spread=[float(x) for x in fd.spread],
                                   vmp=_constraint_vmp(scene, M, S, fd, st)))
        edges.append(Edge(master=M, slave=S, kind="constraint", constraints=cons))
    for m in free:
        report("vmp", done, n_vmp)
        done += 1
        as_master = [fd for (M, _), fs in kept.items() if M == m for fd in fs]
        f = min(as_master, key=lambda x: (x.priority, x.score)).frame if as_master else _default_frame(scene, m)
        c = _pose_constraint(scene, m, f, st)
        cf = scene.frames(m)
        c.frame = reg.add(virtual_name(m), cf.centres[f], cf.neighbours[f], cf.local_coords[f])
        edges.append(Edge(master=virtual_name(m), slave=m, kind="constraint", constraints=[c]))
    report("vmp", n_vmp, n_vmp)

    report("coordination", 0, 1)
    grasped = {g.hand: g.obj for g in grasps}
    for g in grasps:
        edges.append(Edge(master=g.obj, slave=g.hand, kind="grasp",
                          grasp=_grasp_info(scene, g, reg, st.grasp.reference_joint)))
    pairs = [(e.master, e.slave) for e in edges]
    nodes = sorted({n for p in pairs for n in p} | set(moving))
    level = levels(pairs, nodes)
    sym = None
    if len(grasped) == 2 and len(set(grasped.values())) == 1:
        obj = next(iter(grasped.values()))
        sym = symmetric_fraction(prep.hands["left_hand"], prep.hands["right_hand"],
                                 travel_steps(prep.points[obj], st.saliency.velocity), st.grasp.reference_joint,
                                 st.coordination)
    constraint_pairs = [(e.master, e.slave) for e in edges if e.kind == "constraint"]
    strat = coordinate(grasped, constraint_pairs, level, sym, st.coordination)
    if strat.strategy == "tightly_coupled_symmetric":
        for e in edges:
            if e.kind == "grasp" and e.grasp is not None:
                e.grasp.symmetric_with = next(h for h in grasped if h != e.slave)
    report("coordination", 1, 1)

    objects = []
    for n in nodes:
        if n in prep.hands:
            objects.append(ObjectNode(name=n, kind="hand", category="hand", static=False, level=level[n]))
        elif n in prep.points:
            objects.append(ObjectNode(name=n, kind="object", category=prep.categories.get(n, n),
                                      static=n in static, level=level[n]))
        else:
            src = n[len("virtual_"):]
            objects.append(ObjectNode(name=n, kind="virtual", category=prep.categories.get(src, src),
                                      static=True, level=level[n], source=src))
    real = sorted({n for n in nodes if n in prep.points} | {o.source for o in objects if o.source})
    return TaskModel(task=prep.task, n_demos=prep.n_demos, objects=objects, edges=edges,
                     coordination=Coordination(strategy=strat.strategy, dominant=strat.dominant,
                                               non_dominant=strat.non_dominant,
                                               symmetric_pairs=strat.symmetric_pairs),
                     frames=reg.frames, demos=list(prep.demos), settings=st.flat(),
                     canonical={o: NDArray.from_numpy(prep.canonical[o].astype(np.float32)) for o in real},
                     scales={n: float(scene.scale[n]) for n in nodes if n in scene.scale})


__all__ = ["learn", "LearnerError", "Settings"]
