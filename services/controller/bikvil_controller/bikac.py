"""Bi-KAC: the bimanual keypoint-based admittance controller (paper §V), as a pure core.

Each cycle, for each hand holding an object, every constraint on a keypoint of that object is a
spring-damper: keypoint x (world, moving rigidly with the TCP) is pulled towards its VMP target in the
master's local frame, which is rebuilt from the master's *current* points — so a master moved by the other
hand drags the slave's targets along (coordination emerges from the HMSR). With admittance mass → 0 the
summed spring forces become a weighted least-squares differential IK (one task per constraint, weight by
priority) solved as a QP with joint position and velocity limits (:mod:`.qp`).

Per constraint, with s the transport phase (1 → 0), y(s) the VMP in the local frame (R, o):
    tracking  J_k v ≈ R ẏ ṡ − k_p (x − (R y(s) + o))           weight w_p · w_track
    manifold  J_k v ≈ −k_p R e(x̄)   (e the constraint residual)  weight w_p · w_manifold · (1 − s)²
with w_p = priority_decay^priority and J_k = J_v − [x − p_tcp]× J_ω. A pose constraint (free master)
drives the held object's frame along a task-space VMP (position) and a slerp (rotation) to its goal.
Phases per hand: approach → grasp → transport → release → retreat → done.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from bikvil_proto.model import TaskModel

from .constraints import frame_pose
from .qp import QPSettings, TaskStack, velocity_bounds
from .robot import SIDES, Robot
from .taskplan import HandPlan, KeypointTask, compile_plan
from .keypoints import KeypointBatch
from .vmp_table import FastVMP, ShapeTable
from .world import World, inverse

PHASES = ("approach", "grasp", "transport", "release", "retreat", "done")


@dataclass
class BiKACSettings:
    """Bi-KAC gains, weights, phase thresholds and timing."""

    #: spring stiffness over damping, 1/s (admittance limit: task velocity = k_p · error)
    k_p: float = 4.0
    #: weight ratio between consecutive priorities (priority 0 weight 1; small ≈ a strict hierarchy; 0.01 would
    #: leave a p2c (priority 2) at 1e-4, no stronger than the QP damping, and it could no longer turn the object)
    priority_decay: float = 0.1
    #: weight of following the VMP target (all directions)
    w_track: float = 1.0
    #: weight of the constraint residual, ramped in as (1 − s)² towards the end of transport
    w_manifold: float = 2.0
    #: weight of the TCP position task while approaching or retreating
    w_reach: float = 1.0
    #: weight that holds a TCP's pose when its hand has nothing to do
    w_hold: float = 0.5
    #: weight of the pull towards the home posture (null-space preference; scaled like w_keep_orientation)
    w_posture: float = 1e-3
    #: weight of the second hand of a symmetric grasp staying at its grasp on the object
    w_follow: float = 2.0
    #: weight of keeping the held object's grasp-time orientation where the constraints leave it free
    #: (× priority_decay^(p+1), p the hand's lowest priority: it stays below every keypoint task)
    w_keep_orientation: float = 0.02
    #: weight of a small angular-velocity penalty at the TCPs (keeps free rotations still; scaled likewise)
    w_spin: float = 1e-3
    #: maximum TCP speed commanded by reach tasks, m/s
    reach_speed: float = 0.25
    #: height above the grasp point where the approach ends before descending, m
    pregrasp_height: float = 0.08
    #: distance to the (pre)grasp point that counts as reached, m
    reach_tolerance: float = 0.01
    #: time for the hand to close or open, s
    hand_time: float = 0.3
    #: transport duration = time_scale × the longest VMP duration, but at least min_duration, s
    time_scale: float = 1.0
    min_duration: float = 3.0
    #: after s reaches 0: keep controlling until all errors are below settle_tolerance (m) or settle_time (s)
    settle_tolerance: float = 0.005
    settle_time: float = 2.0
    #: release the objects at the end (False: keep holding in every task)
    release: bool = True
    #: tasks whose objects stay in the hands at the end although ``release`` (pouring: the kettle is held over
    #: the cup); the release policy of a task is the controller's, not the operator's
    hold_tasks: tuple[str, ...] = ("pour_water",)
    #: take objects where the demonstrating hand held them (grasp edge), else at the scene's grasp point
    use_learned_grasp: bool = True
    #: hand joints (MANO order) whose mean in a learned grasp is the TCP's grasp point (9: middle MCP)
    grasp_keypoints: tuple[int, ...] = (9,)
    #: lift of the TCP after release, m
    retreat_height: float = 0.08
    #: give up a phase that takes longer than this, s
    phase_timeout: float = 15.0
    qp: QPSettings = field(default_factory=QPSettings)


@dataclass
class StepResult:
    """Output of one control cycle."""

    dq: np.ndarray
    hands_closed: dict[str, bool]
    phase: dict[str, str]
    errors: dict[str, float]
    progress: float
    done: bool
    failed: str = ""
    events: list[str] = field(default_factory=list)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _norm(v: np.ndarray) -> float:
    return math.sqrt(float(v @ v))


def _slerp(Ra: np.ndarray, Rb: np.ndarray, a: float) -> np.ndarray:
    return Ra @ pin.exp3(a * pin.log3(Ra.T @ Rb))


class BiKAC:
    """Bi-KAC for one task model in one scene. Call :meth:`step` every cycle with the measured joints."""

    def __init__(self, robot: Robot, model: TaskModel, world: World, settings: BiKACSettings | None = None):
        self.robot = robot
        self.model = model
        self.world = world
        self.s = settings or BiKACSettings()
        #: whether the hands open at the end of this task (BiKACSettings.release and hold_tasks)
        self.release = self.s.release and model.task not in self.s.hold_tasks
        objs = {n: len(o.points) for n, o in world.objects.items()}
        cats = {n: o.category for n, o in world.objects.items()}
        self.plans: dict[str, HandPlan] = compile_plan(model, objs, cats, self.s.grasp_keypoints)
        self.phase = {s: ("approach" if self.plans[s].obj else "done") for s in SIDES}
        self.phase_start = {s: 0.0 for s in SIDES}
        self.closed = {s: False for s in SIDES}
        self.hold_pose: dict[str, np.ndarray] = {}
        self.t = 0.0
        self.transport_t0: float | None = None
        durations = [t.msg.vmp.duration for p in self.plans.values() for t in p.tasks if t.msg.vmp is not None]
        self.duration = max(self.s.min_duration, self.s.time_scale * max(durations, default=0.0))
        self._vmps: dict[int, FastVMP] = {}
        self._batches: dict[tuple, KeypointBatch] = {}   # sides → their keypoint tasks as arrays (keypoints.py)
        self._static_frames: dict = {}       # virtual masters: (R, o) in the base frame, once
        self._object_frames: dict = {}       # (R, o) of a frame in its object's own frame, once (rigid objects)
        self._cycle_frames: dict = {}
        self._stack = TaskStack(robot.model.nv)
        #: the joint velocities commanded the cycle before (acceleration limits); the runner may overwrite it
        self.v_prev = np.zeros(robot.model.nv)
        # every VMP's shape term sampled once here, not in the control cycle (vmp_table)
        self._tables: dict[int, ShapeTable] = {}
        for p in self.plans.values():
            for t in p.tasks:
                vm = t.msg.vmp
                if t.constraint.type == "pose":
                    dim = len(vm.start) if vm is not None and len(vm.start) in (3, 6) else 3
                    ok = vm is not None and dim == len(vm.start)
                    self._tables[id(t)] = ShapeTable(vm if ok else None, dim)
                else:
                    self._tables[id(t)] = ShapeTable(vm, 3)
        self._pose_start: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.kp_tcp: dict[tuple[str, int], np.ndarray] = {}
        self.failed = ""
        self.final_errors: dict[str, float] = {}   # constraint errors at the end of transport
        if not any(p.obj for p in self.plans.values()):
            raise ValueError("the task model has no grasp edge: no hand has an object to move")

    # -- helpers ---------------------------------------------------------------------------------
    def transport_phase(self) -> float:
        """Canonical phase s ∈ [0, 1] of the transport (1 before it starts)."""
        if self.transport_t0 is None:
            return 1.0
        return min(1.0, max(0.0, 1.0 - (self.t - self.transport_t0) / self.duration))

    def _object_frame(self, frame, obj: str, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R, o) in the base frame of a local frame on the current points of ``obj``. The world's objects are
        rigid point sets (points = pose · object-frame points) and Kabsch commutes with a rigid motion, so the
        frame is fitted once in the object's own frame and then only moved with the object's pose."""
        key = (id(frame), obj)
        f = self._object_frames.get(key)
        if f is None:
            f = self._object_frames[key] = frame_pose(frame, self.world.objects[obj].points, coords)
        P = self.world.objects[obj].pose
        Rp = P[:3, :3]
        return Rp @ f[0], Rp @ f[1] + P[:3, 3]

    def _frame(self, task: KeypointTask) -> tuple[np.ndarray, np.ndarray]:
        """(R, o) of the task's master frame: virtual masters' frames once, the others once per cycle."""
        key = (id(task.frame), task.master, task.master_virtual)
        cache = self._static_frames if task.master_virtual else self._cycle_frames
        if key not in cache:
            if task.master_virtual:
                cache[key] = frame_pose(task.frame, self.world.initial[task.master], task.frame_coords)
            else:
                cache[key] = self._object_frame(task.frame, task.master, task.frame_coords)
        return cache[key]

    def _grasp_target(self, side: str) -> np.ndarray:
        plan = self.plans[side]
        o = self.world.objects[plan.obj]
        if plan.grasp_local is not None and self.s.use_learned_grasp:
            R, org = self._object_frame(plan.grasp_frame, plan.obj, plan.grasp_coords)
            return R @ plan.grasp_local + org
        return o.pose[:3, :3] @ o.grasp_point + o.pose[:3, 3]

    def _set_phase(self, side: str, phase: str, events: list[str]) -> None:
        self.phase[side] = phase
        self.phase_start[side] = self.t
        events.append(f"{side}:{phase}")

    def _reach(self, stack: TaskStack, side: str, target: np.ndarray, J: np.ndarray, T: np.ndarray) -> float:
        e = target - T[:3, 3]
        v = self.s.k_p * e
        n = _norm(v)
        if n > self.s.reach_speed:
            v *= self.s.reach_speed / n
        stack.add(J[:3], v, self.s.w_reach)
        return _norm(e)

    def _hold(self, stack: TaskStack, side: str, J: np.ndarray, T: np.ndarray) -> None:
        H = self.hold_pose.setdefault(side, T.copy())
        err = np.r_[H[:3, 3] - T[:3, 3], pin.log3(H[:3, :3] @ T[:3, :3].T)]
        stack.add(J, self.s.k_p * err, self.s.w_hold)

    def _free_weight(self, side: str) -> float:
        """Scale of the regularisers (spin, grasp-time orientation, posture) of a transporting hand: one priority
        level below its lowest-priority keypoint task, so a p2c/p2S on a second keypoint can still turn the held
        object (e.g. tilt the kettle) instead of being outweighed by the preference to keep its orientation."""
        if self.phase[side] != "transport" or not self.plans[side].tasks:
            return 1.0
        return self.s.priority_decay ** (1 + max(t.priority for t in self.plans[side].tasks))

    # -- keypoint tasks --------------------------------------------------------------------------
    def _keypoint_tasks(self, stack: TaskStack, side: str, J: np.ndarray, T: np.ndarray,
                        errors: dict[str, float], pending: list) -> None:
        """Pose tasks now; the hand's keypoint tasks go to ``pending`` (one batch for both hands)."""
        s = self.transport_phase()
        sdot = -1.0 / self.duration if 0.0 < s < 1.0 or (s == 1.0 and self.transport_t0 is not None) else 0.0
        obj = self.plans[side].obj
        frames = []
        for i, task in enumerate(self.plans[side].tasks):
            R, o = self._frame(task)
            if task.constraint.type == "pose":
                self._pose_task(stack, i, task, R, o, s, self.s.priority_decay ** task.priority, J, T, obj, errors)
                continue
            frames.append((R, o))
            key = (obj, task.keypoint)
            if key not in self.kp_tcp:
                p_obj = self.world.objects[obj].points[task.keypoint]
                self.kp_tcp[key] = self.world.objects[obj].tcp_to_object[:3, :3] @ p_obj \
                    + self.world.objects[obj].tcp_to_object[:3, 3]
            if id(task) not in self._vmps:   # start: the keypoint where transport begins; goal: on the manifold
                xl = R.T @ (T[:3, :3] @ self.kp_tcp[key] + T[:3, 3] - o)
                goal_hint = np.asarray(task.msg.vmp.goal, float) if task.msg.vmp is not None and \
                    len(task.msg.vmp.goal) == 3 else xl
                self._vmps[id(task)] = FastVMP(self._tables[id(task)], xl, task.constraint.closest(goal_hint))
        if frames:
            pending.append((side, frames, T, J))

    def _flush_keypoints(self, stack: TaskStack, pending: list, errors: dict[str, float]) -> None:
        """The keypoint tasks of every transporting hand in one :class:`KeypointBatch`."""
        if not pending:
            return
        key = tuple(p[0] for p in pending)
        batch = self._batches.get(key)
        if batch is None:
            tasks, kps, hands = [], [], []
            for h, (side, _, _, _) in enumerate(pending):
                obj = self.plans[side].obj
                for t in self.plans[side].tasks:
                    if t.constraint.type != "pose":
                        tasks.append(t)
                        kps.append(self.kp_tcp[(obj, t.keypoint)])
                        hands.append(h)
            batch = self._batches[key] = KeypointBatch(
                tasks, kps, [self._vmps[id(t)] for t in tasks], [self.s.priority_decay ** t.priority for t in tasks],
                hands)
        s = self.transport_phase()
        sdot = -1.0 / self.duration if 0.0 < s < 1.0 or (s == 1.0 and self.transport_t0 is not None) else 0.0
        frames = [f for p in pending for f in p[1]]
        A, b, w, err = batch.rows(frames, [p[2] for p in pending], [p[3] for p in pending], s, sdot, self.s.k_p,
                                  self.s.w_track, self.s.w_manifold)
        stack.add_rows(A, b, w)
        errors.update(zip(batch.names, err.tolist()))

    def _pose_task(self, stack: TaskStack, i: int, task: KeypointTask, R: np.ndarray, o: np.ndarray, s: float,
                   w_p: float, J: np.ndarray, T: np.ndarray, slave: str,
                   errors: dict[str, float]) -> None:
        Rs, os_ = self._object_frame(task.frame, slave, task.frame_coords)  # slave's frame now (world)
        rel_R, rel_p = R.T @ Rs, R.T @ (os_ - o)                            # ... in the master frame
        Rgoal = task.constraint.rotation
        if id(task) not in self._vmps:
            # 6-D VMP: [position, rotation vector of Rgoal⁻¹·R_rel]; a 3-D one: position, rotation by slerp
            vm = task.msg.vmp
            dim = len(vm.start) if vm is not None and len(vm.start) in (3, 6) else 3
            y0 = rel_p if dim == 3 else np.r_[rel_p, pin.log3(Rgoal.T @ rel_R)]
            g = task.constraint.anchor if dim == 3 else np.r_[task.constraint.anchor, np.zeros(3)]
            self._vmps[id(task)] = FastVMP(self._tables[id(task)], y0, g)
            self._pose_start[id(task)] = (rel_R, inverse(np.block([[Rs, os_[:, None]], [np.zeros((1, 3)), 1]])) @ T)
        vmp = self._vmps[id(task)]
        R0, frame_to_tcp = self._pose_start[id(task)]
        y, _ = vmp.eval(s)
        Rg = Rgoal @ pin.exp3(y[3:]) if len(y) == 6 else _slerp(R0, Rgoal, 1.0 - s)
        F_des = np.eye(4)
        F_des[:3, :3], F_des[:3, 3] = R @ Rg, R @ y[:3] + o
        T_des = F_des @ frame_to_tcp
        err = np.r_[T_des[:3, 3] - T[:3, 3], pin.log3(T_des[:3, :3] @ T[:3, :3].T)]
        stack.add(J, self.s.k_p * err, w_p * self.s.w_track)
        errors[task.name] = _norm(rel_p - task.constraint.anchor)
        errors[task.name + ":rot"] = _norm(pin.log3(rel_R.T @ task.constraint.rotation))

    # -- the cycle -------------------------------------------------------------------------------
    def step(self, q: np.ndarray, dt: float, v_prev: np.ndarray | None = None) -> StepResult:
        """One control cycle at joint positions ``q``: joint velocities for the next ``dt`` seconds, within the
        position, velocity and acceleration limits (``v_prev``: the velocities commanded the period before;
        default: this controller's last output)."""
        st = self.s
        rb = self.robot
        if v_prev is not None:
            self.v_prev = np.asarray(v_prev, dtype=float)
        rb.update(q)
        Ts = {sd: rb.tcp_pose(sd) for sd in SIDES}
        self.world.follow(Ts)
        self._cycle_frames = {}
        stack = self._stack
        stack.reset()
        w_free = min(self._free_weight(sd) for sd in SIDES)
        stack.add_diagonal(st.k_p * (rb.home - q), st.w_posture * w_free)
        errors: dict[str, float] = {}
        pending: list = []     # transporting hands' keypoint tasks, batched after the loop
        events: list[str] = []
        for side in SIDES:
            J = rb.tcp_jacobian(side)
            T = Ts[side]
            w_free = self._free_weight(side)
            w_keep, b_keep = 0.0, None    # the grasp-time orientation task, merged with the spin damping below
            ph, age = self.phase[side], self.t - self.phase_start[side]
            if ph in ("approach", "grasp", "retreat", "release") and age > st.phase_timeout and not self.failed:
                self.failed = f"{side} hand: phase {ph} did not finish within {st.phase_timeout} s"
            if ph == "approach":
                g = self._grasp_target(side)
                d = self._reach(stack, side, g + np.array([0, 0, st.pregrasp_height]), J, T)
                errors[f"{side}:reach"] = d
                if d < st.reach_tolerance:
                    self._set_phase(side, "grasp", events)
            elif ph == "grasp":
                d = self._reach(stack, side, self._grasp_target(side), J, T)
                errors[f"{side}:reach"] = d
                if d < st.reach_tolerance and not self.closed[side]:
                    self.closed[side] = True
                    self.world.grasp(self.plans[side].obj, side, T, self.plans[side].primary)
                    self.phase_start[side] = self.t
                    events.append(f"{side}:close")
                elif self.closed[side] and age >= st.hand_time:
                    self._set_phase(side, "transport", events)
                    self.hold_pose[side] = T.copy()
            elif ph == "transport":
                obj = self.world.objects[self.plans[side].obj]
                if self.transport_t0 is None:
                    self._hold(stack, side, J, T)  # wait for the other hand
                elif side in obj.followers:       # second hand of a symmetric grasp: stay on the object
                    T_des = obj.pose @ inverse(obj.followers[side])
                    err = np.r_[T_des[:3, 3] - T[:3, 3], pin.log3(T_des[:3, :3] @ T[:3, :3].T)]
                    stack.add(J, st.k_p * err, st.w_follow)
                    errors[f"{side}:follow"] = _norm(err[:3])
                else:
                    self._keypoint_tasks(stack, side, J, T, errors, pending)
                    if not self.plans[side].tasks:
                        self._hold(stack, side, J, T)
                    else:  # a weak preference for the grasp-time orientation where constraints leave it free
                        Rh = self.hold_pose[side][:3, :3]
                        w_keep, b_keep = st.w_keep_orientation * w_free, st.k_p * pin.log3(Rh @ T[:3, :3].T)
            elif ph == "release":
                self._hold(stack, side, J, T)
                if self.closed[side]:
                    self.closed[side] = False
                    if self.world.objects[self.plans[side].obj].held_by == side:
                        self.world.release(self.plans[side].obj)
                    else:
                        self.world.objects[self.plans[side].obj].followers.pop(side, None)
                    events.append(f"{side}:open")
                    self.phase_start[side] = self.t
                elif age >= st.hand_time:
                    self._set_phase(side, "retreat", events)
                    self.hold_pose[side] = T.copy()
            elif ph == "retreat":
                d = self._reach(stack, side, self.hold_pose[side][:3, 3] + [0, 0, st.retreat_height], J, T)
                if d < st.reach_tolerance:
                    self._set_phase(side, "done", events)
            else:  # done / idle
                self._hold(stack, side, J, T)
            # angular damping w_s‖J_ω v‖² and w_k‖J_ω v − b_k‖² share J_ω: (w_s + w_k)‖J_ω v − w_k b_k/(w_s + w_k)‖²
            w_spin = st.w_spin * w_free
            if w_keep > 0:
                stack.add(J[3:], b_keep * (w_keep / (w_spin + w_keep)), w_spin + w_keep)
            else:
                stack.add(J[3:], np.zeros(3), w_spin)
        self._flush_keypoints(stack, pending, errors)
        self._advance_transport(errors, events)
        lb, ub = velocity_bounds(q, self.v_prev, rb.lower, rb.upper, rb.vmax, rb.amax, dt)
        dq = stack.solve(lb, ub, st.qp)
        self.v_prev = dq
        self.t += dt
        done = all(p == "done" for p in self.phase.values())
        return StepResult(dq=dq, hands_closed=dict(self.closed), phase=dict(self.phase), errors=errors,
                          progress=self.progress(), done=done, failed=self.failed, events=events)

    def _advance_transport(self, errors: dict[str, float], events: list[str]) -> None:
        active = [sd for sd in SIDES if self.plans[sd].obj]
        if self.transport_t0 is None:
            if all(self.phase[sd] == "transport" for sd in active):
                self.transport_t0 = self.t
                events.append("transport:start")
            return
        if any(self.phase[sd] != "transport" for sd in active):
            return
        self.final_errors = dict(errors)
        if self.transport_phase() > 0.0:
            return
        settled = all(v < self.s.settle_tolerance for k, v in errors.items() if not k.endswith(":rot"))
        if settled or self.t - self.transport_t0 > self.duration + self.s.settle_time:
            for sd in active:
                self._set_phase(sd, "release" if self.release else "done", events)
                self.hold_pose[sd] = self.robot.tcp_pose(sd)

    def grasped(self) -> dict[str, str]:
        """side → object that hand holds now."""
        return {o.held_by: n for n, o in self.world.objects.items() if o.held_by is not None}

    def progress(self) -> float:
        """Task progress in [0, 1] (phase of the slowest hand; transport by its phase variable)."""
        vals = []
        for sd in SIDES:
            if not self.plans[sd].obj:
                continue
            k = PHASES.index(self.phase[sd])
            frac = (1.0 - self.transport_phase()) if self.phase[sd] == "transport" else 0.0
            vals.append((k + frac) / (len(PHASES) - 1))
        return float(min(vals)) if vals else 1.0
