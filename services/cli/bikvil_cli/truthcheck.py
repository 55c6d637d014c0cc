"""Does perception change what the learner finds? The HMSR graph learned from perceived trajectories against
the one learned from the synthetic world's ground truth of the same demos.

The graph is the set of edges ``slave->master`` (constraint and grasp edges, :func:`bikvil_learner.diff.edge_keys`)
plus the coordination strategy and the dominant hand. Constraint types per edge are compared too but only
reported: noise moves a constraint between neighbouring types (p2p/p2l) long before it changes the graph.
"""
from __future__ import annotations

from bikvil_proto.model import TaskModel


def truth_model(task: str, seed: int, n_demos: int, keep: list[str] | None = None) -> TaskModel:
    """The model learned from ground truth of the synthetic demos ``world.generate(task, n_demos, seed)``;
    ``keep``: only these demo names (e.g. the ones perception delivered), in their order."""
    from bikvil_learner.learn import learn
    from bikvil_synth import truth, world

    demos = [sd for sd in world.generate(task, n_demos, seed) if keep is None or sd.demo in keep]
    if not demos:
        raise ValueError(f"no demos of {task} left to learn from (kept {keep})")
    return learn([truth.to_demo(sd) for sd in demos])


def _types(model: TaskModel) -> dict[str, list[str]]:
    return {f"{e.slave}->{e.master}": sorted({c.type for c in e.constraints}) for e in model.edges}


def compare(perceived: TaskModel, truth: TaskModel) -> dict:
    """JSON-ready comparison; ``equal`` when edges, strategy and dominant hand agree, with the parts on their own:
    ``object_edges_equal`` (constraint edges between objects), ``grasps_equal``, ``coordination_equal``."""
    from bikvil_learner.diff import edge_keys

    ep, et = edge_keys(perceived), edge_keys(truth)
    cp, ct = perceived.coordination, truth.coordination
    tp, tt = _types(perceived), _types(truth)
    same_types = {k: tp[k] == tt[k] for k in sorted(ep & et)}
    grasp = {f"{e.slave}->{e.master}" for m in (perceived, truth) for e in m.edges if e.kind == "grasp"}
    return {
        "equal": ep == et and cp.strategy == ct.strategy and cp.dominant == ct.dominant,
        "object_edges_equal": (ep - grasp) == (et - grasp),
        "grasps_equal": (ep & grasp) == (et & grasp),
        "coordination_equal": cp.strategy == ct.strategy and cp.dominant == ct.dominant,
        "missing_edges": sorted(et - ep), "extra_edges": sorted(ep - et),
        "strategy": {"perceived": cp.strategy, "truth": ct.strategy},
        "dominant": {"perceived": cp.dominant, "truth": ct.dominant},
        "constraint_types": {k: {"perceived": tp[k], "truth": tt[k]} for k in same_types if not same_types[k]},
        "n_demos": {"perceived": perceived.n_demos, "truth": truth.n_demos},
    }


def describe(c: dict) -> str:
    """One line: ``equal`` or what differs (edges, coordination), and the edges whose constraint types differ."""
    types = "; ".join(f"{k} {', '.join(v['perceived']) or 'none'} against {', '.join(v['truth']) or 'none'}"
                      for k, v in c.get("constraint_types", {}).items())
    if c["equal"]:
        return "equal to the ground-truth graph" + (f" (constraint types differ: {types})" if types else "")
    parts = [f"missing {', '.join(c['missing_edges'])}"] if c["missing_edges"] else []
    parts += [f"extra {', '.join(c['extra_edges'])}"] if c["extra_edges"] else []
    for k in ("strategy", "dominant"):
        if c[k]["perceived"] != c[k]["truth"]:
            parts.append(f"{k} {c[k]['perceived']} (truth {c[k]['truth']})")
    if types:
        parts.append(f"constraint types differ: {types}")
    return "differs from the ground-truth graph: " + "; ".join(parts)
