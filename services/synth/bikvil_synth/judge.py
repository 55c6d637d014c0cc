"""Success of a reproduction, judged with the synthetic world's ground truth (never fed to a working path).

The controller works in the frame of the perceived scene: it reports each object's pose in the frame of the
perceived object. The object's true motion is that pose times the inverse of its perceived initial pose,
Δ = T_final T_init⁻¹ (robot base frame, independent of how the object frame was chosen), and its true pose is
Δ · (base_from_world · T_true) with T_true the synthetic world's initial pose (world frame).

Per-task criteria (all distances horizontal, in metres, in the base frame; thresholds in :class:`JudgeSettings`,
environment ``BIKVIL_JUDGE_<FIELD>``):

- ``place_spoon*``: the spoon's head centre within ``spoon_to_plate_m`` of the plate's centre;
  ``place_spoon_banana`` also the banana within ``banana_to_mat_m`` of the mat's centre;
- ``place_serving_tray``: the tray's centre within ``tray_to_mat_m`` of the mat's centre;
- ``pour_water``: at some state of the run the kettle's spout tip lies above the cup's rim, within the rim's
  radius, with the kettle tilted more than ``pour_tilt_deg`` (as the controller tests judge it).

A task without a criterion is judged None.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .snapshot import base_from_world


@dataclass
class JudgeSettings:
    """Success thresholds of the synthetic tasks (chosen from the objects' sizes: a spoon head ≈ 4 cm wide
    rests on a plate's flat centre, a tray ≈ 30 cm on a mat ≈ 40 cm, a banana anywhere on the mat)."""

    spoon_to_plate_m: float = 0.02
    banana_to_mat_m: float = 0.05
    tray_to_mat_m: float = 0.03
    pour_tilt_deg: float = 30.0


def settings(env=None) -> JudgeSettings:
    """The thresholds from the environment (``BIKVIL_JUDGE_<FIELD>``, or a file in ``BIKVIL_JUDGE_SETTINGS``)."""
    from bikvil_shared.settings import load

    return load(JudgeSettings, "judge", env=env)


def true_poses(scene, reported: dict[str, list[float]], sd) -> dict[str, np.ndarray]:
    """Each object's true pose (4×4, base frame) from the controller's poses of the perceived objects."""
    Bw = base_from_world()
    init = {o.name: np.asarray(o.pose, float).reshape(4, 4) for o in scene.objects}
    out = {}
    for o in sd.objects:
        if o.name in init and o.name in reported:
            delta = np.asarray(reported[o.name], float).reshape(4, 4) @ np.linalg.inv(init[o.name])
            out[o.name] = delta @ Bw @ np.asarray(sd.poses[o.name][0], float)
    return out


def judge_placement(task: str, poses: dict[str, np.ndarray], insts: dict,
                    s: JudgeSettings | None = None) -> tuple[bool | None, dict]:
    """A placing task's success from the final true poses (4×4, one frame for all); None: no criterion."""
    s = s or JudgeSettings()

    def gap(a: str, anchor_a: str, b: str, anchor_b: str) -> float:
        pa = poses[a][:3, :3] @ np.asarray(insts[a].anchors[anchor_a]) + poses[a][:3, 3]
        pb = poses[b][:3, :3] @ np.asarray(insts[b].anchors[anchor_b]) + poses[b][:3, 3]
        return float(np.linalg.norm((pa - pb)[:2]))

    d: dict = {}
    try:
        if task.startswith("place_spoon"):
            d["spoon_head_to_plate_centre_m"] = gap("spoon", "head_centre", "plate", "centre")
            ok = d["spoon_head_to_plate_centre_m"] < s.spoon_to_plate_m
            if task == "place_spoon_banana":
                d["banana_to_mat_centre_m"] = gap("banana", "centre", "tablemat", "centre")
                ok = ok and d["banana_to_mat_centre_m"] < s.banana_to_mat_m
            return ok, d
        if task == "place_serving_tray":
            d["tray_to_mat_centre_m"] = gap("serving_tray", "centre", "tablemat", "centre")
            return d["tray_to_mat_centre_m"] < s.tray_to_mat_m, d
    except KeyError as e:
        return False, {"error": f"cannot judge: no {e} in the scene"}
    return None, d


def judge_pour(scene, states: list, sd, s: JudgeSettings | None = None) -> tuple[bool, dict]:
    """pour_water's success over the controller's state stream (see the module docstring)."""
    s = s or JudgeSettings()
    insts = {o.name: o for o in sd.objects}
    if not {"kettle", "cup"} <= set(insts):
        return False, {"error": "cannot judge: no kettle or cup in the scene"}
    r = float(np.linalg.norm(insts["cup"].anchors["rim_radius"]))
    best_tilt, over_any = 0.0, False
    for st in states:
        P = true_poses(scene, st.objects, sd)
        if not {"kettle", "cup"} <= set(P):
            continue
        tip = P["kettle"][:3, :3] @ insts["kettle"].anchors["spout_tip"] + P["kettle"][:3, 3]
        rim = P["cup"][:3, :3] @ insts["cup"].anchors["rim_centre"] + P["cup"][:3, 3]
        over = bool(np.linalg.norm((tip - rim)[:2]) < r and tip[2] > rim[2])
        over_any |= over
        if over:
            best_tilt = max(best_tilt, float(np.degrees(np.arccos(np.clip(P["kettle"][2, 2], -1, 1)))))
    return best_tilt > s.pour_tilt_deg, {"spout_over_cup": over_any, "max_tilt_over_cup_deg": round(best_tilt, 1)}


def judge_run(task: str, scene, states: list, sd, s: JudgeSettings | None = None) -> tuple[bool | None, dict]:
    """A reproduction's success: ``scene`` the perceived Scene the controller got, ``states`` its state stream
    (ControllerState, last one final), ``sd`` the synthetic demo the scene was rendered from. A run that did not
    end ``done`` is unsuccessful whatever the poses say."""
    if not states:
        return False, {"error": "cannot judge: no controller state received"}
    final = states[-1]
    if task == "pour_water":
        ok, d = judge_pour(scene, states, sd, s)
    else:
        ok, d = judge_placement(task, true_poses(scene, final.objects, sd), {o.name: o for o in sd.objects}, s)
    d["controller_state"] = final.state
    if final.state != "done":
        ok = False
    return ok, d
