"""Learner wall time: 6 demos × (2 objects × 300 points + 2 hands) × 30 steps, on one core (goal ≤ 1 s).

Run: .venv/bin/python bench/bench_learner.py [--demos 6] [--repeat 5] [--task place_spoon_1]
Demos come from the synthetic world (``bikvil_synth.world.generate`` + ``bikvil_synth.truth.to_demo``) when it is
installed, else from a scripted place task of the same size (tests/learner/h4_demos.py). The process is pinned to
one CPU and BLAS to one thread. Prints ``name: value unit`` lines: the median wall time, then where the time goes
(wall time per learner stage from its progress reports; cProfile own time per module — numpy's C calls show as
builtins — and the learner functions with the largest cumulative time).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def demos(task: str, n: int):
    """(source, demos): the synthetic world's ground truth if available, else the scripted place task."""
    try:
        from bikvil_synth import truth, world

        sds = world.generate(task, n, 0)
        return f"bikvil_synth.world {task}", [truth.to_demo(sd) for sd in sds]
    except (ImportError, AttributeError, KeyError, ValueError) as e:
        sys.path.insert(0, str(ROOT / "tests"))
        from learner.h4_demos import make_demos

        return f"scripted place task ({type(e).__name__}: synthetic world not usable)", make_demos(n)


def module_of(filename: str) -> str:
    f = filename.replace("\\", "/")
    if "bikvil_learner/" in f:
        return "bikvil_learner." + f.rsplit("bikvil_learner/", 1)[1].removesuffix(".py").replace("/", ".")
    for lib in ("numpy", "scipy", "sklearn", "msgspec"):
        if f"/{lib}/" in f:
            return lib
    if f.startswith("~") or f.startswith("<"):
        return "builtins (numpy C calls etc.)"
    return "other"


def micro(ds) -> None:
    """PME and VMP on the learner's sizes: one point per demo (8-20 points), 30-step keypoint trajectories."""
    import numpy as np

    from bikvil_learner import pme, vmp

    rng = np.random.default_rng(0)
    for n in (8, 20):
        th = np.sort(rng.uniform(0, np.pi, n))
        X = np.c_[0.1 * np.cos(th), 0.1 * np.sin(th), np.zeros(n)] + rng.normal(0, 0.002, (n, 3))
        uv = rng.uniform(-1, 1, (n, 2))
        S = np.c_[uv, 0.3 * (uv ** 2).sum(1)] * 0.1
        for name, fit, data in (("fit_curve", pme.fit_curve, X), ("fit_surface", pme.fit_surface, S)):
            fit(data)
            t0 = time.perf_counter()
            for _ in range(10):
                fit(data)
            print(f"pme_{name}_{n}pts: {(time.perf_counter() - t0) / 10 * 1000:.1f} ms")
    trajs = [rng.normal(0, 0.01, (30, 3)).cumsum(0) for _ in range(len(ds))]
    t0 = time.perf_counter()
    for _ in range(20):
        m = vmp.fit_vmp(trajs, [1.0] * len(trajs))
    print(f"vmp_fit_{len(trajs)}demos: {(time.perf_counter() - t0) / 20 * 1000:.2f} ms")
    t0 = time.perf_counter()
    for _ in range(20):
        vmp.rollout(vmp.adapt(m, goal=[0, 0, 0], via=[(0.5, [0.1, 0.1, 0.1])]), 100)
    print(f"vmp_adapt_rollout_100: {(time.perf_counter() - t0) / 20 * 1000:.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--task", default="place_spoon_1")
    a = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from bikvil_learner import learn

    source, ds = demos(a.task, a.demos)
    d0 = ds[0]
    print(f"demos: {len(ds)} count  # {source}")
    print(f"objects: {len(d0.points)} count  # points each: {', '.join(str(v.shape[1]) for v in d0.points.values())}")
    print(f"hands: {len(d0.hands)} count")
    print(f"steps: {d0.T} steps  # raw; the learner resamples every demo to 30")
    if hasattr(os, "getloadavg"):
        print(f"load_average_1min: {os.getloadavg()[0]:.1f} processes  # other work on this machine slows the figures")
    learn(ds)                                     # warm-up (imports, caches)
    times = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        model = learn(ds)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"learn_wall_median: {med:.3f} s")
    print(f"learn_wall_min: {min(times):.3f} s")
    print(f"learn_goal_met: {int(med <= 1.0)} bool  # goal <= 1 s on one core")
    print(f"model_edges: {len(model.edges)} count")
    print(f"model_constraints: {sum(len(e.constraints) for e in model.edges)} count")

    micro(ds)
    stages: dict[str, float] = defaultdict(float)
    mark = {"stage": None, "t": 0.0}

    def report(stage: str, done: float, total: float) -> None:
        now = time.perf_counter()
        if mark["stage"] is not None:
            stages[mark["stage"]] += now - mark["t"]
        mark.update(stage=stage, t=now)
    t0 = time.perf_counter()
    learn(ds, progress=report)
    end = time.perf_counter()
    stages[mark["stage"]] += end - mark["t"]
    for name, sec in stages.items():
        print(f"stage {name}: {sec * 1000:.1f} ms  # {100 * sec / (end - t0):.0f} % of one learn")

    prof = cProfile.Profile()
    prof.enable()
    learn(ds)
    prof.disable()
    st = pstats.Stats(prof)
    own: dict[str, float] = defaultdict(float)
    total = 0.0
    for (filename, _line, _name), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        own[module_of(filename)] += tt
        total += tt
    for mod, tt in sorted(own.items(), key=lambda kv: -kv[1])[:14]:
        print(f"time_in {mod}: {tt * 1000:.1f} ms  # {100 * tt / total:.0f} % of the profiled run")
    cum = {}
    for (filename, _line, name), (_cc, _nc, _tt, ct, _callers) in st.stats.items():
        if "bikvil_learner/" in filename and not name.startswith("<"):
            cum[f"{module_of(filename)}.{name}"] = max(cum.get(f"{module_of(filename)}.{name}", 0.0), ct)
    for fn, ct in sorted(cum.items(), key=lambda kv: -kv[1])[1:9]:
        print(f"cumulative {fn}: {ct * 1000:.1f} ms")


if __name__ == "__main__":
    main()
