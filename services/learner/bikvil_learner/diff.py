"""What changed between two task models: edges and constraints that appeared or vanished.

Keys: an edge is ``slave->master``; a constraint is ``slave->master:type#keypoint``. Grasp edges are edges too.
"""
from __future__ import annotations

from bikvil_proto.model import ModelDiff, TaskModel


def edge_keys(model: TaskModel | None) -> set[str]:
    """``slave->master`` of every edge of ``model`` (empty for None)."""
    return {f"{e.slave}->{e.master}" for e in model.edges} if model is not None else set()


def constraint_keys(model: TaskModel | None) -> set[str]:
    """``slave->master:type#keypoint`` of every constraint of ``model`` (empty for None)."""
    if model is None:
        return set()
    return {f"{e.slave}->{e.master}:{c.type}#{c.keypoint}" for e in model.edges for c in e.constraints}


def model_diff(old: TaskModel | None, new: TaskModel) -> ModelDiff:
    """The diff from ``old`` (None: no previous model, everything appeared) to ``new``; lists are sorted."""
    eo, en = edge_keys(old), edge_keys(new)
    co, cn = constraint_keys(old), constraint_keys(new)
    return ModelDiff(edges_appeared=sorted(en - eo), edges_vanished=sorted(eo - en),
                     constraints_appeared=sorted(cn - co), constraints_vanished=sorted(co - cn))


def is_empty(d: ModelDiff) -> bool:
    """True when nothing appeared or vanished."""
    return not (d.edges_appeared or d.edges_vanished or d.constraints_appeared or d.constraints_vanished)


def describe(d: ModelDiff) -> str:
    """One human line, e.g. ``+edge spoon->plate; -p2l spoon->plate#3`` (``no change`` when empty)."""
    parts = [f"+edge {k}" for k in d.edges_appeared] + [f"-edge {k}" for k in d.edges_vanished]
    parts += [f"+{k}" for k in d.constraints_appeared] + [f"-{k}" for k in d.constraints_vanished]
    return "; ".join(parts) if parts else "no change"
