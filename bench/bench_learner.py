"""Learner wall time: 6 demos × (2 objects × 300 points + 2 hands) × 30 steps, on one core (goal ≤ 1 s).

Run: .venv/bin/python bench/bench_learner.py [--demos 6] [--repeat 5] [--task place_spoon_1]
Demos come from the synthetic world (``bikvil_synth.world.generate`` + ``bikvil_synth.truth.to_demo``) when it is
installed, else from a scripted place task of the same size (tests/learner/h4_demos.py). The process is pinned to
one CPU and BLAS to one thread. Prints ``name: value unit`` lines: the median wall time, then where the time goes
(wall time per learner stage from its progress reports; cProfile own time per module — numpy's C calls show as
builtins — and the learner functions with the largest cumulative time).

One demo added to ``--demos`` (issue 16, goal ≤ 0.2 s for six; ``--scale-task`` demos): the revision after the
n-demo one with a warm per-demo cache (``bikvil_learner.LearnCache``, as the service keeps per task), median of
``--repeat``, beside the same n + 1 demos learned from scratch (the ratio printed, the two models compared).
With ``--baseline REV`` a child process does the same full re-learn on ``git archive REV`` (the learner before
the cache: every revision was a full re-learn) and the ratio is printed.

Scale case (issue 16, goal ≤ 5 s per revision and ≤ 500 MB): ``--scale-demos 50`` demos of ``--scale-task``
(place_spoon_banana: 4 objects × 300 points), one learn each in a fresh child process, which reports its wall time,
the traced peak of the learn (tracemalloc, numpy's buffers included, a second learn), the process's peak
resident set (``resource.getrusage``) and — with the cache — the 50th revision after 49 (warm cache) with the
cache's size. With ``--baseline REV`` (default 10f8b54, the learner before the per-demo cache) the same child runs
on ``git archive REV`` of proto/, shared/ and services/ in a temporary directory and the ratio is printed;
``--baseline ''`` skips it. ``--scale-demos 0`` skips the scale case.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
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


def scale_child(task: str, n: int) -> None:
    """Child process: one timed learn of n demos, then a traced one, then (with the cache) the n-th revision after
    n - 1 with a warm cache; prints one JSON line."""
    import resource
    import tracemalloc

    from bikvil_learner import learn

    _, ds = demos(task, n)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0, c0 = time.perf_counter(), time.process_time()
    model = learn(ds)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    tracemalloc.start()
    learn(ds)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out = {"wall_s": wall, "cpu_s": cpu, "traced_peak_mb": peak / 2 ** 20, "maxrss_mb": rss, "maxrss_before_mb": rss0}
    try:
        from bikvil_learner import LearnCache
    except ImportError:                    # a baseline tree from before the cache
        LearnCache = None
    if LearnCache is not None:
        cache = LearnCache()
        learn(ds[:-1], cache=cache)
        cache.sweep()
        t0, c0 = time.perf_counter(), time.process_time()
        learn(ds, cache=cache)
        out["warm_wall_s"], out["warm_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        cache.sweep()
        out["cache_mb"] = cache.nbytes() / 2 ** 20
    d0 = ds[0]
    out.update({"objects": len(d0.points), "points": [int(v.shape[1]) for v in d0.points.values()],
                "constraints": sum(len(e.constraints) for e in model.edges),
                "load": os.getloadavg()[0] if hasattr(os, "getloadavg") else -1.0})
    print(json.dumps(out))


def add_one_child(task: str, n: int, repeat: int) -> None:
    """Child process (any revision of the learner): the from-scratch learn of n + 1 demos, median of ``repeat``."""
    from bikvil_learner import learn

    _, ds = demos(task, n + 1)
    learn(ds)
    times, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        learn(ds)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    print(json.dumps({"wall_s": statistics.median(times), "cpu_s": statistics.median(cpu),
                      "load": os.getloadavg()[0] if hasattr(os, "getloadavg") else -1.0}))


def run_child(args: list[str], tree: Path | None) -> dict:
    """Run this script with ``args`` in a fresh process on this checkout (tree None) or on an extracted tree."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join(str(tree / p) for p in ("proto", "shared", "services/learner",
                                                                       "services/synth"))
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], env=env, cwd=tree or ROOT,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_scale(task: str, n: int, tree: Path | None) -> dict:
    """:func:`scale_child` in a fresh process on this checkout (tree None) or on an extracted older tree."""
    return run_child(["--scale-child", "--scale-task", task, "--scale-demos", str(n)], tree)


class Baseline:
    """``git archive REV`` of proto/, shared/ and services/ extracted into a temporary directory."""

    def __init__(self, rev: str):
        self.rev = rev
        self._tmp = tempfile.TemporaryDirectory(prefix="bikvil-base-")
        arch = subprocess.run(["git", "archive", rev, "proto", "shared", "services/learner", "services/synth"],
                              cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", self._tmp.name], input=arch, check=True)
        self.tree = Path(self._tmp.name)

    def close(self) -> None:
        self._tmp.cleanup()


def scale(task: str, n: int, base: Baseline | None) -> None:
    """The scale case of issue 16, with the baseline revision measured in the same run when given."""
    new = run_scale(task, n, None)
    print(f"scale_demos: {n} count  # {task}: {new['objects']} objects, points {new['points']}")
    print(f"scale_learn_wall: {new['wall_s']:.3f} s  # from scratch, load {new['load']:.1f}; goal <= 5 s")
    print(f"scale_learn_cpu: {new['cpu_s']:.3f} s  # its CPU time (what an idle core would take, about)")
    print(f"scale_revision_warm_wall: {new['warm_wall_s']:.3f} s  # revision {n} after {n - 1} with the per-demo "
          f"cache (the service's case); goal <= 5 s")
    print(f"scale_revision_warm_cpu: {new['warm_cpu_s']:.3f} s  # its CPU time")
    print(f"scale_learn_traced_peak: {new['traced_peak_mb']:.1f} MB  # tracemalloc peak of one learn; goal <= 500 MB")
    print(f"scale_cache_size: {new['cache_mb']:.1f} MB  # arrays the task's cache keeps between revisions")
    print(f"scale_process_maxrss: {new['maxrss_mb']:.1f} MB  # whole process (demos and imports included); "
          f"{new['maxrss_before_mb']:.1f} MB before the learn")
    print(f"scale_goal_met: {int(new['wall_s'] <= 5.0 and new['traced_peak_mb'] <= 500)} bool  # wall from scratch")
    print(f"scale_goal_met_cpu: {int(max(new['cpu_s'], new['warm_cpu_s']) <= 5.0 and new['traced_peak_mb'] <= 500)} "
          "bool  # CPU time, from scratch and warm")
    if base is None:
        return
    old = run_scale(task, n, base.tree)
    print(f"scale_baseline_wall: {old['wall_s']:.3f} s  # {base.rev}, load {old['load']:.1f}")
    print(f"scale_baseline_cpu: {old['cpu_s']:.3f} s  # {base.rev}")
    print(f"scale_baseline_traced_peak: {old['traced_peak_mb']:.1f} MB  # {base.rev}")
    print(f"scale_speedup: {old['wall_s'] / new['wall_s']:.2f} ratio  # baseline / new wall time (from scratch)")
    print(f"scale_speedup_cpu: {old['cpu_s'] / new['cpu_s']:.2f} ratio  # the same in CPU time")
    print(f"scale_revision_speedup: {old['wall_s'] / new['warm_wall_s']:.2f} ratio  # baseline (every revision a "
          "full re-learn) / new warm revision")
    print(f"scale_revision_speedup_cpu: {old['cpu_s'] / new['warm_cpu_s']:.2f} ratio  # the same in CPU time")
    print(f"scale_memory_ratio: {old['traced_peak_mb'] / new['traced_peak_mb']:.2f} ratio  # baseline / new peak")
    print(f"scale_same_constraints: {int(old['constraints'] == new['constraints'])} bool  "
          f"# {new['constraints']} constraints")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--task", default="place_spoon_1")
    ap.add_argument("--scale-demos", type=int, default=50)
    ap.add_argument("--scale-task", default="place_spoon_banana")
    ap.add_argument("--baseline", default="10f8b54", help="git revision measured beside (empty: none)")
    ap.add_argument("--only", choices=("all", "add-one", "scale"), default="all",
                    help="add-one: only the one-new-demo case; scale: only the scale case")
    ap.add_argument("--scale-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--add-one-child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    if a.scale_child:
        scale_child(a.scale_task, a.scale_demos)
        return
    if a.add_one_child:
        add_one_child(a.scale_task, a.demos, a.repeat)
        return
    base = Baseline(a.baseline) if a.baseline else None
    try:
        if a.only == "all":
            overview(a)
        if a.only in ("all", "add-one"):
            add_one(a.scale_task, a.demos, a.repeat, base)
        if a.only in ("all", "scale") and a.scale_demos > 0:
            scale(a.scale_task, a.scale_demos, base)
    finally:
        if base is not None:
            base.close()


def overview(a) -> None:
    """The learner on ``--demos`` of ``--task``: median wall time, stages and profile."""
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


def add_one(task: str, n: int, repeat: int, base: Baseline | None) -> None:
    """One new demo added to n (issue 16: ≤ 0.2 s for six): the revision after the n-demo one with a warm cache,
    median of ``repeat``; the same n + 1 demos from scratch beside it (and on the baseline revision)."""
    from bikvil_learner import LearnCache, learn
    from bikvil_learner.service import same_model

    _, ds = demos(task, n + 1)
    learn(ds)                                     # warm-up (imports, caches)
    warm, cold, warm_cpu, cold_cpu = [], [], [], []
    for _ in range(repeat):
        cache = LearnCache()
        learn(ds[:n], cache=cache)
        cache.sweep()
        t0, c0 = time.perf_counter(), time.process_time()
        inc = learn(ds, cache=cache)
        warm.append(time.perf_counter() - t0)
        warm_cpu.append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        full = learn(ds)
        cold.append(time.perf_counter() - t0)
        cold_cpu.append(time.process_time() - c0)
    w, c = statistics.median(warm), statistics.median(cold)
    wc, cc = statistics.median(warm_cpu), statistics.median(cold_cpu)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else -1.0
    print(f"add_one_demo_to_{n}: {w:.3f} s  # {task}, revision {n + 1} with the per-demo cache warm from {n} "
          f"(median of {repeat}, min {min(warm):.3f}), load {load:.1f}; goal <= 0.2 s")
    print(f"add_one_demo_to_{n}_cpu: {wc:.3f} s  # its CPU time (what an idle core would take, about)")
    print(f"add_one_from_scratch_{n + 1}: {c:.3f} s  # the same {n + 1} demos without cache (median of {repeat})")
    print(f"add_one_from_scratch_{n + 1}_cpu: {cc:.3f} s  # its CPU time")
    print(f"add_one_speedup: {c / w:.2f} ratio  # from scratch / with the cache (wall; CPU {cc / wc:.2f})")
    print(f"add_one_same_model: {int(same_model(inc, full))} bool  # incremental == from scratch, bit for bit")
    print(f"add_one_goal_met: {int(w <= 0.2)} bool  # wall")
    print(f"add_one_goal_met_cpu: {int(wc <= 0.2)} bool  # CPU time")
    if base is not None:
        old = run_child(["--add-one-child", "--scale-task", task, "--demos", str(n), "--repeat", str(repeat)],
                        base.tree)
        print(f"add_one_baseline: {old['wall_s']:.3f} s  # {base.rev}: a full re-learn of {n + 1} (no cache), "
              f"load {old['load']:.1f}")
        print(f"add_one_baseline_cpu: {old['cpu_s']:.3f} s  # {base.rev}")
        print(f"add_one_baseline_speedup: {old['wall_s'] / w:.2f} ratio  # baseline / with the cache (wall; CPU "
              f"{old['cpu_s'] / wc:.2f})")


if __name__ == "__main__":
    main()
