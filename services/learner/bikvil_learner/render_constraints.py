"""3-D picture of the constraints a master imposes on its slaves, drawn in the master's object frame.

Every constraint is stored in a local frame on the master (``TaskModel.frames``); the frame's neighbour points
and their canonical positions place it on the master's canonical shape (Kabsch), so all constraints of one master
are drawn in one coordinate system, over the master's canonical point cloud (grey):

- p2p: the target point (star); p2l: a segment along the line; p2P: a square patch of the plane and its normal;
- p2c: the curve; p2S: the surface's wireframe; pose: the end pose's axes (x red, y green, z blue);
- each constraint's VMP rollout (dashed, from a dot at the start), and the hands holding the master (grasps).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import msgspec  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from bikvil_proto.model import TaskModel  # noqa: E402
from bikvil_shared.geometry import kabsch  # noqa: E402
from bikvil_shared.hand import CHAINS  # noqa: E402

from . import vmp as V  # noqa: E402
from .render import _save  # noqa: E402

SLAVE_COLOURS = ["#2b55c7", "#d1495b", "#2e933c", "#8e3bb5", "#f08a00", "#00798c", "#6b4226"]


def _canonical(model: TaskModel, name: str) -> np.ndarray | None:
    """The canonical points of ``name`` (a virtual object uses its source object's)."""
    src = next((o.source or o.name for o in model.objects if o.name == name), name)
    for key in (name, src, name.removeprefix("virtual_")):
        if key in model.canonical:
            return model.canonical[key].to_numpy().astype(float)
    return None


def _frame_pose(model: TaskModel, frame: int, canon: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) mapping local coordinates of ``frame`` into the master's canonical frame (identity if unknown)."""
    if canon is None or not 0 <= frame < len(model.frames):
        return np.eye(3), np.zeros(3)
    f = model.frames[frame]
    local = f.local_coords.to_numpy().astype(float)
    nb = np.asarray(f.neighbours, int)
    if local.shape[0] != nb.shape[0] or nb.size < 3 or nb.max() >= canon.shape[0]:
        return np.eye(3), np.zeros(3)
    return kabsch(local, canon[nb])


def masters(model: TaskModel) -> list[str]:
    """Names of the nodes that are the master of at least one constraint edge."""
    return sorted({e.master for e in model.edges if e.kind == "constraint" and e.constraints})


def draw_constraints(model: TaskModel, master: str, out: str | Path, rollout_steps: int = 40) -> Path:
    """Draw every constraint (and VMP rollout) with master ``master`` into ``out`` (.png, .svg, .pdf).

    ValueError naming the masters there are when ``master`` is not one.
    """
    edges = [e for e in model.edges if e.master == master]
    if not any(e.constraints for e in edges) and not any(e.grasp for e in edges):
        raise ValueError(f"{master!r} is the master of no constraint in task {model.task!r}; "
                         f"masters: {', '.join(masters(model)) or 'none'}")
    canon = _canonical(model, master)
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    pts = [np.zeros((1, 3))]
    if canon is not None:
        ax.scatter(*canon.T, s=2, c="#9a9a9a", alpha=0.35, depthshade=False, label=f"{master} (canonical)")
        pts.append(canon)
    size = float(np.ptp(canon, axis=0).max()) if canon is not None and len(canon) > 1 else 0.1
    size = max(size, 0.05)
    for i, e in enumerate(e for e in edges if e.kind == "constraint"):
        col = SLAVE_COLOURS[i % len(SLAVE_COLOURS)]
        first = True
        for c in e.constraints:
            R, t = _frame_pose(model, c.frame, canon)
            tf = lambda x: np.atleast_2d(np.asarray(x, float)) @ R.T + t  # noqa: E731
            g = msgspec.structs.asdict(c.geometry)
            lab = f"{e.slave}: {c.type} #{c.keypoint}"
            drawn = _draw_one(ax, c.type, g, tf, R, col, lab, size)
            pts.extend(drawn)
            if c.vmp is not None and len(c.vmp.goal) >= 3:
                Y = tf(V.rollout(c.vmp, rollout_steps)[:, :3])   # pose VMPs: position part
                ax.plot(*Y.T, ls="--", lw=1.2, color=col, alpha=0.8, label=f"{e.slave}: VMP" if first else None)
                ax.scatter(*Y[0], s=18, color=col, alpha=0.8)
                pts.append(Y)
                first = False
    for e in edges:
        if e.kind == "grasp" and e.grasp is not None:
            R, t = _frame_pose(model, e.grasp.frame, canon)
            H = e.grasp.hand_points.to_numpy().astype(float) @ R.T + t
            if H.shape == (21, 3):
                for chain in map(list, CHAINS):
                    ax.plot(*H[chain].T, color="#f08a00", lw=1.5)
                ax.scatter(*H.T, s=6, color="#f08a00", label=f"{e.slave} (grasp)")
                pts.append(H)
    P = np.concatenate(pts)
    centre, half = (P.max(0) + P.min(0)) / 2, max(float(np.ptp(P, axis=0).max()) / 2, 0.02)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{model.task}: constraints in the frame of {master}", fontsize=10)
    ax.legend(loc="upper left", fontsize=7, frameon=False)
    return _save(fig, out)


def _draw_one(ax, kind: str, g: dict, tf, R: np.ndarray, col: str, lab: str, size: float) -> list[np.ndarray]:
    """Draw one constraint's geometry; returns the points drawn (for the axis limits)."""
    try:
        if kind == "p2p":
            p = tf(g["target"])
            ax.scatter(*p.T, marker="*", s=160, color=col, edgecolor="k", linewidth=0.5, label=lab)
            return [p]
        if kind == "p2l":
            p, d = tf(g["point"])[0], R @ np.asarray(g["direction"], float)
            seg = np.stack([p - 0.5 * size * d, p + 0.5 * size * d])
            ax.plot(*seg.T, color=col, lw=2.5, label=lab)
            ax.scatter(*p, s=20, color=col)
            return [seg]
        if kind == "p2P":
            p, n = tf(g["point"])[0], R @ np.asarray(g["normal"], float)
            n = n / (np.linalg.norm(n) or 1.0)
            u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            v = np.cross(n, u)
            h = 0.35 * size
            quad = np.stack([p + h * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
            ax.add_collection3d(Poly3DCollection([quad], facecolor=col, alpha=0.18, edgecolor=col))
            arrow = np.stack([p, p + 0.3 * size * n])
            ax.plot(*arrow.T, color=col, lw=1.5, label=lab)
            return [quad, arrow]
        if kind == "p2c":
            c = tf(g["curve"])
            ax.plot(*c.T, color=col, lw=2.5, label=lab)
            return [c]
        if kind == "p2S":
            nu, nv = (int(x) for x in g["grid"])
            S = tf(g["surface"]).reshape(nu, nv, 3)
            ax.plot_wireframe(S[..., 0], S[..., 1], S[..., 2], color=col, lw=0.6, alpha=0.7, label=lab)
            return [S.reshape(-1, 3)]
        if kind == "pose":
            p = tf(g["position"])[0]
            Rg = R @ np.asarray(g["rotation"], float).reshape(3, 3)
            out = []
            for k, axcol in enumerate(("#d62728", "#2ca02c", "#1f77b4")):
                seg = np.stack([p, p + 0.3 * size * Rg[:, k]])
                ax.plot(*seg.T, color=axcol, lw=2.0, label=lab if k == 0 else None)
                out.append(seg)
            return out
    except (KeyError, ValueError, TypeError):
        pass   # incomplete geometry: nothing to draw for this constraint
    return []
