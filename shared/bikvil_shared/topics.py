"""Every Zenoh key expression of bikvil, in one place (README lists them too).

Placeholders: ``task`` and ``demo`` are names made of [A-Za-z0-9_.-]; ``robot`` likewise.
"""
from __future__ import annotations

import re

ROOT = "bikvil"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")


def check_name(kind: str, value: str) -> str:
    """A task, demo, robot or service name usable inside a key expression; ValueError otherwise."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(f"{kind} name {value!r} must be 1-128 characters of letters, digits, '_', '.', '-'")
    return value


# liveliness tokens: bikvil/alive/<service>/<instance>
def alive(service: str, instance: str) -> str:
    return f"{ROOT}/alive/{service}/{instance}"


ALIVE_ALL = f"{ROOT}/alive/**"

# ingest
INGEST_UPLOAD = f"{ROOT}/ingest/upload"                 # queryable: DemoUpload -> Ack / ErrorReply


def demo_status(task: str, demo: str) -> str:           # DemoStatus, on every stage change
    return f"{ROOT}/demo/{task}/{demo}/status"


def demo_frames(task: str, demo: str) -> str:           # perception.FrameBatch
    return f"{ROOT}/demo/{task}/{demo}/frames"


def demo_objects(task: str, demo: str) -> str:          # perception.ObjectTracks (from tracking)
    return f"{ROOT}/demo/{task}/{demo}/objects"


def demo_hands(task: str, demo: str) -> str:            # perception.HandTracks (from handpose)
    return f"{ROOT}/demo/{task}/{demo}/hands"


def demo_trajectory(task: str, demo: str) -> str:       # demo.DemoTrajectory (learner input)
    return f"{ROOT}/demo/{task}/{demo}/trajectory"


DEMO_TRAJECTORY_ALL = f"{ROOT}/demo/*/*/trajectory"


def task_model(task: str) -> str:                       # TaskModelUpdate; also a queryable with the latest
    return f"{ROOT}/task/{task}/model"


TASK_MODEL_ALL = f"{ROOT}/task/*/model"


def progress(service: str, job: str) -> str:            # common.Progress
    return f"{ROOT}/progress/{service}/{job}"


# controller
def controller_cmd(robot: str) -> str:                  # queryable: controller.Command -> Ack / ErrorReply
    return f"{ROOT}/controller/{robot}/cmd"


def controller_state(robot: str) -> str:                # controller.ControllerState at >= 50 Hz
    return f"{ROOT}/controller/{robot}/state"


def controller_heartbeat(robot: str) -> str:            # controller.Heartbeat from the operator
    return f"{ROOT}/controller/{robot}/heartbeat"


def robot_joint_targets(robot: str) -> str:             # controller.JointTargets to a real-robot bridge
    return f"{ROOT}/robot/{robot}/joint_targets"


def robot_joint_states(robot: str) -> str:              # controller.JointStates from a real-robot bridge
    return f"{ROOT}/robot/{robot}/joint_states"


EVERYTHING = f"{ROOT}/**"
