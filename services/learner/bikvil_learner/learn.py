"""The learner: demos → task model (Bi-KVIL, paper §IV; docs/learner.md), a pure function of arrays.

Steps: preprocess → motion saliency and virtual objects → grasps → pose invariance (order of the moving
objects) → rough graph (every moving object under every static/virtual object and every moving object ranked
above it) → candidate frames and PCE per pair → truncation (empty pairs; pairs a static real master makes
redundant) and pose constraints for free moving masters → VMPs → grasp edges, levels, coordination →
:class:`bikvil_proto.model.TaskModel`. Every trajectory is lightly Savitzky–Golay smoothed after resampling.

What a step derives from one demo alone goes through a :class:`~bikvil_learner.cache.LearnCache` (``cache=``;
a throwaway one by default): a learner that keeps one per task re-computes only a new demo's part plus the
cross-demo steps, and the model is the same bit for bit.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.model import (Constraint, Coordination, Edge, GraspInfo, ObjectNode, PoseGeometry, TaskModel,
                                make_geometry)
from bikvil_shared.trajectory import Demo

from . import pme, vmp
from .cache import LearnCache, array_key, settings_key
from .coordination import coordinate, symmetric_fraction
from .frames import CandidateFrames, candidate_frames, frame_poses, to_local
from .grasp import Grasp, detect, grasp_steps, travel_steps
from .invariance import angle, end_poses, mean_rotation, rank
from .model import FrameRegistry
from .pce import PRIORITY, Found, clusters, estimate
from .preprocess import DemoPrep, Prepared, prepare, prepare_one
from .saliency import judge, moving_steps, smooth, virtual_name, virtual_points
from .settings import LearnerError, SaliencySettings, Settings
from .truncation import levels, prune_redundant, truncate

Progress = Callable[[str, int, int], None]


class _Scene:
    """Points, canonical shapes and scales of every node (real and virtual objects); demo-local results by cache."""

    def __init__(self, prep: Prepared, moving: list[str], st: Settings, cache: LearnCache, keys: list, sk: str):
        self.prep, self.st, self.cache, self.keys, self.sk = prep, st, cache, keys, sk
        self.points = dict(prep.points)
        self.canonical = dict(prep.canonical)
        self.scale = dict(prep.scale)
        for m in moving:
            v = virtual_name(m)
            self.points[v] = virtual_points(prep.points[m])
            self.canonical[v] = prep.canonical[m]
            self.scale[v] = prep.scale[m]
        self._fp = {n: array_key(c) for n, c in self.canonical.items()}

    def each(self, step: str, ctx: tuple, fn) -> list:
        """``fn(n)`` for every demo n, cached under (step, demo key, settings key, *ctx)."""
        return [self.cache.get((step, k, self.sk) + ctx, lambda n=n: fn(n)) for n, k in enumerate(self.keys)]

    def frames(self, name: str) -> CandidateFrames:
        return self.cache.get(("frames", name, self.sk, self._fp[name]),
                              lambda: candidate_frames(name, self.canonical[name], self.st.frames))

    def labels(self, name: str) -> np.ndarray:
        """Cluster labels of the node's canonical points (PCE)."""
        return self.cache.get(("clusters", self.sk, self._fp[name]), lambda: clusters(
            self.canonical[name], self.st.pce.cluster_distance * self.scale[name]))

    def end_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the node's canonical shape at the last step: R (N, 1, 3, 3), p (N, 1, 3)."""
        out = self.each("end_pose", (name, self._fp[name]),
                        lambda n: end_poses(self.points[name][n, -1:], self.canonical[name]))
        return np.stack([r for r, _ in out]), np.stack([p for _, p in out])

    def end_frames(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Candidate frames of the node at the last step: R (N, F, 3, 3), o (N, F, 3)."""
        cf = self.frames(name)
        out = self.each("end_frames", (name, self._fp[name]), lambda n: frame_poses(cf, self.points[name][n, -1]))
        return np.stack([r for r, _ in out]), np.stack([o for _, o in out])

    def frame_over_time(self, name: str, f: int) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (N, T, 3, 3) and origin (N, T, 3) of candidate frame f on node ``name``."""
        cf = self.frames(name)
        one = CandidateFrames(name, cf.centres[f:f + 1], cf.neighbours[f:f + 1], cf.local_coords[f:f + 1])
        out = self.each("frame_t", (name, f, self._fp[name]), lambda n: frame_poses(one, self.points[name][n]))
        return np.stack([r[:, 0] for r, _ in out]), np.stack([o[:, 0] for _, o in out])

    def frames_at(self, name: str, steps: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Candidate frames of the node at one step per demo: R (N, F, 3, 3), o (N, F, 3)."""
        cf = self.frames(name)
        out = [self.cache.get(("frames_at", k, self.sk, name, t, self._fp[name]),
                              lambda n=n, t=t: frame_poses(cf, self.points[name][n, t]))
               for n, (k, t) in enumerate(zip(self.keys, steps))]
        return np.stack([r for r, _ in out]), np.stack([o for _, o in out])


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
    R, o = scene.frames_at(g.obj, mids)                                            # (N, F, 3, 3), (N, F, 3)
    ref = hand[np.arange(N), mids, joint]                                            # (N, 3)
    f = int(np.argmin(np.median(np.linalg.norm(o - ref[:, None, :], axis=-1), axis=0)))
    local = np.einsum("nji,nqj->nqi", R[:, f], hand[np.arange(N), mids] - o[:, f][:, None, :])
    idx = reg.add(g.obj, cf.centres[f], cf.neighbours[f], cf.local_coords[f])
    return GraspInfo(frame=idx, hand_points=NDArray.from_numpy(np.median(local, axis=0)), fraction=g.fraction)


def _prepare(demos: list[Demo], st: Settings, cache: LearnCache, sk: str) -> tuple[Prepared, list]:
    """Preprocessing with each demo's resampling and light Savitzky–Golay smoothing against tracking noise (the
    perception pipeline's, paper §IV-A) cached; returns the prepared demos and their cache keys."""
    sm = SaliencySettings(sg_window=st.preprocess.smooth_window, sg_order=st.saliency.sg_order)
    keys: list = []

    def one(i: int, d: Demo, label: str) -> DemoPrep:
        keys.append(cache.demo_key(d, i))

        def compute() -> DemoPrep:
            p = prepare_one(d, label, st.preprocess)
            if st.preprocess.smooth_window > st.saliency.sg_order:
                p.points = {o: smooth(x[None], sm)[0][0] for o, x in p.points.items()}
                p.hands = {h: smooth(x[None], sm)[0][0] for h, x in p.hands.items()}
            return p
        return cache.get(("prep", keys[-1], sk), compute)
    return prepare(demos, st.preprocess, one), keys


def learn(demos: list[Demo], settings: Settings | None = None, progress: Progress | None = None,
          cache: LearnCache | None = None) -> TaskModel:
    """Learn the task model of one task from its demos; :class:`LearnerError` on unusable input.

    ``cache``: demo-local results kept from earlier learns of the same task (:mod:`bikvil_learner.cache`); the
    caller sweeps it after a successful learn. The model does not depend on it.
    """
    st = settings or Settings()
    cache = cache if cache is not None else LearnCache(persistent=False)
    sk = settings_key(st)
    report = progress or (lambda stage, done, total: None)
    report("preprocess", 0, 1)
    prep, keys = _prepare(demos, st, cache, sk)
    report("preprocess", 1, 1)

    report("saliency", 0, 1)
    motion = {}
    for o, p in prep.points.items():
        steps = [cache.get(("motion", k, sk, o), lambda n=n: moving_steps(p[n:n + 1], st.saliency))
                 for n, k in enumerate(keys)]
        motion[o] = judge(np.concatenate([m for m, _ in steps]), np.concatenate([v for _, v in steps]),
                          st.saliency)
    static = [o for o in prep.objects if motion[o].static]
    moving = [o for o in prep.objects if not motion[o].static]
    scene = _Scene(prep, moving, st, cache, keys, sk)
    statics = static + [virtual_name(m) for m in moving]
    report("saliency", 1, 1)

    report("grasp", 0, 1)
    grasps = detect(prep.hands, prep.points, motion, st.saliency.velocity, st.grasp,
                    steps=lambda h, o: np.concatenate(scene.each("grasp", (h, o), lambda n: grasp_steps(
                        prep.hands[h][n:n + 1], prep.points[o][n:n + 1], st.grasp))),
                    travel=lambda o: np.concatenate(scene.each("travel", (o,), lambda n: travel_steps(
                        prep.points[o][n:n + 1], st.saliency.velocity))))
    report("grasp", 1, 1)

    report("invariance", 0, 1)
    poses = {n: scene.end_pose(n) for n in statics + moving}
    inv = rank(poses, moving, statics, scene.scale, st.invariance)
    report("invariance", 1, 1)

    rough = [(s, m) for i, m in enumerate(inv.order) for s in statics + inv.order[:i]]
    found: dict[tuple[str, str], list[Found]] = {}
    end_frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, (M, S) in enumerate(rough):
        report("constraints", k, len(rough))
        if M not in end_frames:
            end_frames[M] = scene.end_frames(M)                                    # (N, F, 3, 3), (N, F, 3)
        R, o = end_frames[M]
        local = np.swapaxes(to_local(R, o, scene.points[S][:, -1]), 0, 1)         # (F, N, P, 3)
        found[(M, S)] = estimate(local, scene.canonical[S], scene.scale[S], scene.scale[M], st.pce,
                                 pme.fit_curve, pme.fit_surface, labels=scene.labels(S))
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
