"""Controller figures: Bi-KAC cycle time (two arms, all constraints, QP) and success rate over new scenes.

Run: .venv/bin/python bench/bench_controller.py [--scenes 50] [--tasks place_spoon_5,...] [--solvers daqp]
        [--baseline DIR]
Cycle time: median / p95 / p99 of one ``BiKAC.step`` (frames, VMPs, every keypoint task, QP solve) while
both hands transport, per QP solver, on the learned place_spoon_banana (two hands, all its constraints): wall
time, and the thread's CPU time (``time.thread_time``: what the cycle costs, without the time other processes of
a shared machine take the core away). ``--baseline DIR``: the same cycle figures of the controller package in
DIR (a git worktree of an older commit, e.g. ``git worktree add /tmp/ctrl-base ff7dc1c``), measured in this run
by a subprocess with that package first on PYTHONPATH, and the ratios baseline / now.
Success: each task learned once from 6 synthetic demos (pour_water from 10: its p2c needs ≥ 8), then reproduced on N unseen scenes (other object
instances and poses) in the kinematic plant, judged by tests/controller/reproduce.Judge.
``--video out.mp4`` also renders one MuJoCo reproduction of ``--video-task`` (needs MUJOCO_GL=egl or osmesa).
Real time (``--realtime 60``): the controller's run-state machine (:class:`Runner`) ticked at ``--rate`` Hz
(1 kHz) for that many seconds on the wall clock by a fixed-rate loop, reproducing place_spoon_banana on one new
scene after another (a command thread sets the next scene and starts when a run ends, as the service would), with
the kinematic plant and with the MuJoCo plant stepping beside it (1 ms physics steps): cycles, missed
deadlines (a cycle finishing after its period ended), missed while driving the arms (running or braking), and the
cycle's median / p99 / max. ``--rt-priority N`` runs the loop under SCHED_FIFO priority N (root).
Safety (``--safety-runs 1000``): the randomised runs of tests/controller/safety.py and their counts.
Service (``--service-seconds 5``, ``--watchdog-runs 5``): the controller service as a process on a router (what
tests/controller/test_service.py drives): its state rate (Hz) over that many seconds, and how long after the last
heartbeat it heard the watchdog (default 0.08 s timeout) halted a run (service clock; ≈ timeout + one period).
Prints ``name: value unit`` lines.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.environ.get("BIKVIL_BENCH_TESTS", str(Path(__file__).resolve().parents[1] / "tests" / "controller")))

import reproduce as rp  # noqa: E402
from bikvil_controller.bikac import BiKAC, BiKACSettings  # noqa: E402
from bikvil_controller.plants import KinematicPlant  # noqa: E402
from bikvil_controller.qp import QPSettings  # noqa: E402
from bikvil_controller.robot import Robot  # noqa: E402


def cycle_times(robot: Robot, solver: str, task: str = "place_spoon_banana") -> tuple[list[float], list[float]]:
    """(wall, CPU) seconds of each ``BiKAC.step`` while both hands transport."""
    model = rp.learned_model(task)
    scene, insts, _ = rp.new_scene(task, 0)
    world = rp.make_world(scene, insts)
    c = BiKAC(robot, model, world, BiKACSettings(qp=QPSettings(solver=solver)))
    plant = KinematicPlant(robot.lower, robot.upper, robot.home)
    wall, cpu = [], []
    while c.t < 40 and not all(p == "done" for p in c.phase.values()):
        q, _ = plant.read()
        transporting = c.transport_t0 is not None and all(c.phase[s] == "transport" for s in ("left", "right"))
        t0, c0 = time.perf_counter(), time.thread_time()
        res = c.step(q, 0.01)
        c1, t1 = time.thread_time(), time.perf_counter()
        if transporting:
            wall.append(t1 - t0)
            cpu.append(c1 - c0)
        plant.command(res.dq, 0.01, res.hands_closed)
    return wall, cpu


def cycle_figures(robot: Robot, solvers: list[str]) -> dict[str, float]:
    """ms figures per solver: cycle_{median,p95,p99}_{solver} (wall) and cycle_cpu_{median,p99}_{solver}."""
    out = {}
    for solver in solvers:
        wall, cpu = cycle_times(robot, solver)
        for name, ts in (("cycle", wall), ("cycle_cpu", cpu)):
            out[f"{name}_median_{solver}"] = 1e3 * statistics.median(ts)
            out[f"{name}_p95_{solver}"] = 1e3 * float(np.percentile(ts, 95))
            out[f"{name}_p99_{solver}"] = 1e3 * float(np.percentile(ts, 99))
        out[f"cycle_samples_{solver}"] = len(wall)
    return out


def baseline_figures(base: str, solvers: list[str]) -> dict[str, float]:
    """The cycle figures of the controller package of the worktree ``base`` (same bench code, subprocess)."""
    b = Path(base)   # the whole older stack: controller, its proto and shared, and the learner and synth it learns with
    path = [b / "services" / "controller", b / "proto", b / "shared", b / "services" / "learner", b / "services" / "synth"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, path)), BIKVIL_BENCH_TESTS=str(b / "tests" / "controller"))
    r = subprocess.run([sys.executable, __file__, "--cycles-json", "--solvers", ",".join(solvers)], env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def realtime(robot: Robot, plant_kind: str, seconds: float, rate: float, rt_priority: int = 0,
             spin: float | None = None) -> dict:
    """Tick a Runner at ``rate`` Hz for ``seconds``; reproductions of place_spoon_banana back to back."""
    import gc
    import threading

    from bikvil_proto import Ack
    from bikvil_proto.controller import Command
    from bikvil_controller.runner import Runner, RunnerSettings
    from bikvil_controller.service import ServiceSettings, sleep_until

    task, dt = "place_spoon_banana", 1.0 / rate
    spin = ServiceSettings().spin_before_deadline if spin is None else spin
    model = rp.learned_model(task)
    if plant_kind == "mujoco":
        from bikvil_controller.mujoco_plant import MujocoPlant, MujocoSettings
        plant = MujocoPlant(robot, MujocoSettings(timestep=dt))
    else:
        plant = KinematicPlant(robot.lower, robot.upper, robot.home)
    run = Runner("bench", robot, plant, RunnerSettings(dt=dt))
    assert isinstance(run.handle(Command(op="load", model=model), "bench"), Ack)
    scenes = [rp.new_scene(task, k)[0] for k in range(max(2, int(seconds / 8) + 2))]   # ≈ 8 s per reproduction
    stop = threading.Event()
    runs = {"started": 0, "done": 0, "failed": 0}

    def operate():   # the command side, in its own thread like the service's queryable
        if rt_priority > 1:   # below the loop, above everything else: it never holds the GIL while preempted
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority - 1))
        k = 0
        while not stop.is_set():
            if run.state in ("loaded", "done", "failed", "stopped") and not run.braking:
                runs[run.state] = runs.get(run.state, 0) + (run.state in ("done", "failed"))
                scene = scenes[k % len(scenes)]
                k += 1
                run.handle(Command(op="set_scene", scene=scene), "bench")
                run.heartbeat("bench")
                if isinstance(run.handle(Command(op="start"), "bench"), Ack):
                    runs["started"] += 1
            stop.wait(0.01)

    th = threading.Thread(target=operate, daemon=True)
    th.start()
    if rt_priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)   # the command thread (scene checks) hands the GIL back within 0.1 ms, not 5
    gc.collect()
    gc.freeze()      # nothing the loop allocates lives long: keep the collector from walking old objects
    times, drive_times, missed, missed_driving, cycles = [], [], 0, 0, 0
    t_end = time.perf_counter() + seconds
    nxt = time.perf_counter()
    while nxt < t_end:
        deadline = nxt + dt
        driving = run.state == "running" or run.braking
        run.heartbeat("bench")
        run.tick()
        end = time.perf_counter()
        cycles += 1
        times.append(end - nxt)
        if driving:
            drive_times.append(end - nxt)
        if end > deadline:
            missed += 1
            missed_driving += driving
        nxt = sleep_until(deadline, spin)   # the service's loop timing (behind: the schedule restarts from now)
    if rt_priority:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    stop.set()
    th.join(2)
    gc.unfreeze()
    sys.setswitchinterval(switch)
    ts, td = np.asarray(times), np.asarray(drive_times if drive_times else [np.nan])
    return {"cycles": cycles, "missed": missed, "missed_driving": missed_driving,
            "cycle_median_ms": 1e3 * float(np.median(ts)), "cycle_p99_ms": 1e3 * float(np.percentile(ts, 99)),
            "cycle_max_ms": 1e3 * float(ts.max()), "driving_cycles": len(drive_times),
            "driving_cycle_median_ms": 1e3 * float(np.median(td)),
            "driving_cycle_p99_ms": 1e3 * float(np.percentile(td, 99)), "reproductions_started": runs["started"],
            "reproductions_done": runs.get("done", 0), "reproductions_failed": runs.get("failed", 0)}


def service_figures(seconds: float, runs: int) -> dict[str, float]:
    """State rate of the controller service and its watchdog's halt after the last heartbeat (see module doc)."""
    import socket

    import handmade as hm
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig
    from bikvil_shared.controller_client import ControllerClient

    from waiting import wait_for as until

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, BIKVIL_ZENOH_CONNECT=ep, BIKVIL_ZENOH_MODE="peer", BIKVIL_LOG_LEVEL="WARNING")
    procs = [subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", ep], env=env)]
    bus = None
    try:
        def listening() -> bool:
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0
        until(listening, 30, "the router")
        procs.append(subprocess.Popen([sys.executable, "-m", "bikvil_controller", "--robot", "armar6bench"], env=env))
        bus = Bus("bench-operator", BusConfig(mode="peer", connect=[ep]), announce=False)
        c = ControllerClient(bus, "armar6bench", "bench")
        until(lambda: c.states, 60, "the controller's state stream")
        n0, t0 = len(c.states), time.monotonic()
        time.sleep(seconds)   # the measurement window
        out = {"service_state_rate": (len(c.states) - n0) / (time.monotonic() - t0)}
        model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
        c.load(model=model)
        halts = []
        for _ in range(runs):
            c.set_scene(hm.scene_of(world))
            with c.heartbeat():
                n = len(c.states)
                c._command_beating("start")
                until(lambda: any(st.state == "running" for st in c.states[n:]), 30, "the run")
            until(lambda: c.last.halted_at > 0, 10, "the watchdog")
            halts.append(1e3 * (c.last.halted_at - c.last.last_heartbeat))
            c.stop()
            until(lambda: c.last.state == "stopped", 10, "stopped")
        out["service_watchdog_halt_median_ms"] = statistics.median(halts)
        out["service_watchdog_halt_max_ms"] = max(halts)
        return out
    finally:
        if bus is not None:
            bus.close()
        for p in reversed(procs):
            p.terminate()
            p.wait(10)


def video(robot: Robot, task: str, path: str) -> None:
    from bikvil_controller.mujoco_plant import MujocoPlant
    from bikvil_controller.render import RenderUnavailable, VideoRecorder

    plant = MujocoPlant(robot)
    scene, insts, _ = rp.new_scene(task, 0)
    plant.set_world(rp.make_world(scene, insts))
    try:
        rec = VideoRecorder(plant, path)
    except RenderUnavailable as e:
        print(f"video: unavailable ({e})")
        return
    t0 = time.perf_counter()
    ok, d, c = rp.reproduce(task, 0, robot, plant=plant, on_step=lambda c, r, p: rec.capture())
    rec.close()
    print(f"video_frames_{task}: {rec.frames} frames")
    print(f"video_wall_{task}: {time.perf_counter() - t0:.1f} s")
    print(f"video_success_{task}: {int(ok)}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=50, help="new scenes per task")
    ap.add_argument("--tasks", default=",".join(rp.TASKS))
    ap.add_argument("--solvers", default="daqp,proxqp,osqp")
    ap.add_argument("--video", default="", help="render one MuJoCo reproduction to this mp4")
    ap.add_argument("--video-task", default="place_spoon_banana")
    ap.add_argument("--baseline", default="", help="a worktree of an older commit: its cycle figures and ratios")
    ap.add_argument("--cycles-json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--realtime", type=float, default=60.0, help="seconds of the real-time run per plant (0: none)")
    ap.add_argument("--rate", type=float, default=1000.0, help="real-time control rate, Hz")
    ap.add_argument("--plants", default="kinematic,mujoco", help="plants of the real-time run")
    ap.add_argument("--spin", type=float, default=None,
                    help="s of busy-waiting before each deadline (default: the service's spin_before_deadline)")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the real-time loop (0: off)")
    ap.add_argument("--safety-runs", type=int, default=1000, help="randomised safety runs (0: none)")
    ap.add_argument("--service-seconds", type=float, default=5.0, help="state-rate window of the service (0: none)")
    ap.add_argument("--watchdog-runs", type=int, default=5, help="watchdog halts measured on the service")
    a = ap.parse_args()
    solvers = [x for x in a.solvers.split(",") if x]
    if a.video:
        os.environ.setdefault("MUJOCO_GL", "egl")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    robot = Robot()
    if a.cycles_json:
        print(json.dumps(cycle_figures(robot, solvers)))
        return 0
    if a.video:
        video(robot, a.video_task, a.video)
    base = baseline_figures(a.baseline, solvers) if a.baseline and solvers else {}
    now = cycle_figures(robot, solvers)
    for k, v in now.items():
        unit = "cycles" if k.startswith("cycle_samples") else "ms"
        print(f"{k}: {v:.3f} {unit}" if unit == "ms" else f"{k}: {v} {unit}")
        if k in base and unit == "ms":
            print(f"{k}_baseline: {base[k]:.3f} ms")
            print(f"{k}_ratio: {base[k] / v:.2f} x")
    if a.safety_runs > 0:
        import safety
        t0 = time.perf_counter()
        counts = safety.fuzz(a.safety_runs, robot)
        for k in sorted(counts):
            print(f"safety_{k}: {counts[k]}")
        print(f"safety_wall: {time.perf_counter() - t0:.1f} s")
    if a.service_seconds > 0:
        for k, v in service_figures(a.service_seconds, a.watchdog_runs).items():
            print(f"{k}: {v:.1f} Hz" if k.endswith("rate") else f"{k}: {v:.1f} ms")
    for kind in [p for p in a.plants.split(",") if p] if a.realtime > 0 else []:
        print(f"realtime_load_{kind}: {os.getloadavg()[0]:.2f} (1-min load average, {os.cpu_count()} cores)")
        print(f"realtime_spin_{kind}: {a.spin if a.spin is not None else 'default'} (s busy-waiting before each deadline)")
        r = realtime(robot, kind, a.realtime, a.rate, a.rt_priority, a.spin)
        for k, v in r.items():
            print(f"realtime_{kind}_{k}: {v:.3f} ms" if k.endswith("_ms") else f"realtime_{kind}_{k}: {v}")
    for task in a.tasks.split(",") if a.scenes > 0 else []:
        t0 = time.perf_counter()
        wins, details = 0, []
        for k in range(a.scenes):
            ok, d, _ = rp.reproduce(task, k, robot)
            wins += ok
            details.append(d)
        print(f"success_{task}: {wins}/{a.scenes} = {100.0 * wins / a.scenes:.0f} %")
        print(f"wall_per_scene_{task}: {(time.perf_counter() - t0) / a.scenes:.2f} s")
        if task == "pour_water":
            over = sum(d.get("spout_over_cup", False) for d in details)
            print(f"spout_over_cup_{task}: {over}/{a.scenes}")
            tilts = [d.get("max_tilt_over_cup_deg", 0.0) for d in details]
            print(f"tilt_over_cup_min_{task}: {min(tilts):.1f} deg")
            print(f"tilt_over_cup_median_{task}: {statistics.median(tilts):.1f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
