"""Draw the HMSR graph the learner finds for every task style of the paper (synthetic ground-truth demos).

Run: .venv/bin/python docs/graphs/make.py [--demos 6] [--seed 0] [--out docs/graphs] [--png] [TASK ...]
Writes ``<task>.svg`` (and ``.png`` with --png) per task and ``index.md`` with one line per task (edges, grasps,
strategy); the learn time is printed only, so the files stay the same for the same learner. Needs bikvil_synth (the synthetic world) and bikvil_learner.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    from bikvil_learner import learn
    from bikvil_learner.render import constraint_label, draw_graph
    from bikvil_synth import truth, world

    ap = argparse.ArgumentParser()
    ap.add_argument("tasks", nargs="*", help=f"tasks (default: all of {', '.join(world.TASKS)})")
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--png", action="store_true", help="also write PNGs")
    a = ap.parse_args(argv)
    lines = ["# HMSR graphs of the paper's task styles", "",
             f"Learned by `bikvil_learner.learn` from {a.demos} synthetic ground-truth demos per task "
             f"(`bikvil_synth.world.generate(task, {a.demos}, {a.seed})`); redo with `.venv/bin/python "
             "docs/graphs/make.py`.", "",
             "| task | graph | edges (slave → master: constraints) | strategy |", "|---|---|---|---|"]
    failed = 0
    for task in a.tasks or world.TASKS:
        try:
            demos = [truth.to_demo(sd) for sd in world.generate(task, a.demos, a.seed)]
            t0 = time.perf_counter()
            model = learn(demos)
            dt = time.perf_counter() - t0
        except Exception as e:  # noqa: BLE001 - report and go on with the other tasks
            print(f"{task}: failed: {type(e).__name__}: {e}", file=sys.stderr)
            lines.append(f"| {task} | — | learning failed: {e} | |")
            failed += 1
            continue
        svg = draw_graph(model, a.out / f"{task}.svg")
        if a.png:
            draw_graph(model, a.out / f"{task}.png")
        edges = "; ".join(f"{e.slave} → {e.master}: "
                          f"{'grasp' if e.kind == 'grasp' else constraint_label([c.type for c in e.constraints])}"
                          for e in model.edges)
        c = model.coordination
        strat = c.strategy + (f" (dominant {c.dominant})" if c.dominant else "")
        lines.append(f"| {task} | [{svg.name}]({svg.name}) | {edges} | {strat} |")
        print(f"{task}: {len(model.edges)} edges, {strat}, {dt:.2f} s -> {svg}")
    (a.out / "index.md").write_text("\n".join(lines) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
