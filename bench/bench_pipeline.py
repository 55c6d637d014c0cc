"""Upload to trajectories (and to the task model) for a 6-demo task, through the real services on loopback.

Run: .venv/bin/python bench/bench_pipeline.py [--task place_spoon_1] [--demos 6] [--width 640 --height 480]

Renders the demos (``bikvil synth``), starts the embedded default (`bikvil up` processes), uploads the bundles
over HTTP and times: upload of the first bundle → the last demo's trajectories on the bus (tracking + handpose +
assembly), and → the task model learned from all of them, and the per-stage breakdown the services report in
their status on the bus, as ingest's /metrics shows it (decode, masks, points, flow, track, lift of tracking; decode, detect, lift, hand_flow of
handpose; ingest's frames / perception / learner_handover; the learner's learn). It is `bikvil main-job` without the video; the
HMSR graph's check against ground truth is printed too. Prints ``name: value unit`` lines.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="place_spoon_1")
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from bikvil_cli.mainjob import run_job
    from bikvil_cli.truthcheck import describe

    with tempfile.TemporaryDirectory() as tmp:
        res = run_job(a.task, a.demos, a.seed, Path(tmp) / "job", a.width, a.height, video=False, timeout=1800)
    t = res.timings
    print(f"demos: {a.demos} × {a.task} at {a.width}x{a.height}")
    print(f"render: {t.get('render_s', float('nan')):.1f} s")
    print(f"upload_to_trajectories: {t.get('upload_to_trajectories_s', float('nan')):.1f} s")
    print(f"upload_to_model: {t.get('upload_to_model_s', float('nan')):.1f} s")
    # per-stage breakdown: seconds summed over the six demos (each service's own clock; stages of different
    # services overlap in time, so these add up to more than the wall clock on 2 cores)
    for k, v in sorted(res.stages.items()):
        print(f"stage_{k.removesuffix('_s')}: {v:.1f} s")
    busy = sum(v for k, v in res.stages.items() if k.split("_")[0] in ("tracking", "handpose", "learner"))
    up = t.get("upload_to_model_s", float("nan"))
    print(f"stage_sum_tracking_handpose_learner: {busy:.1f} s (of {2 * up:.1f} core-seconds in upload_to_model)")
    if res.graph_check is not None:
        print(f"demos_learned: {len(res.graph_check['demos_learned'])} of {a.demos}")
        print(f"graph: {describe(res.graph_check)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
