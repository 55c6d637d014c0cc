"""The task model's JSON form and small helpers for assembling a :class:`bikvil_proto.model.TaskModel`.

``model_to_json(model)`` gives plain JSON data (arrays as nested lists):

    {"type": "task.model.v2", "task", "n_demos", "demos",
     "objects": [{"name", "kind": object|virtual|hand, "category", "static", "level", "source"}],
     "edges": [{"master", "slave", "kind": constraint|grasp,
                "constraints": [{"priority", "keypoint", "frame", "geometry": {"type": p2p|p2l|p2P|p2c|p2S|pose, ...},
                                 "spread", "vmp"}],
                "grasp": {"frame", "hand_points", "fraction", "symmetric_with"} | null}],
     "coordination": {"strategy", "dominant", "non_dominant", "symmetric_pairs"},
     "frames": [{"master", "index", "neighbours", "local_coords"}], "canonical": {object: [[x, y, z]...]},
     "scales", "settings", "header"}

``model_from_json`` reverses it (raises ValueError naming the field on bad data).
"""
from __future__ import annotations

import base64
from typing import Any

import msgspec
import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.model import LocalFrame, TaskModel

#: JSON fields holding arrays (nested lists in JSON, NDArray in the model)
ARRAY_FIELDS = ("local_coords", "weights", "hand_points")


def _arrays_to_lists(x: Any) -> Any:
    if isinstance(x, dict):
        if x.get("type") == "ndarray.v1" and set(x) >= {"dtype", "shape", "data"}:
            raw = x["data"] if isinstance(x["data"], bytes) else base64.b64decode(x["data"])
            return NDArray(dtype=x["dtype"], shape=list(x["shape"]), data=raw).to_numpy().tolist()
        return {k: _arrays_to_lists(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_arrays_to_lists(v) for v in x]
    return x


def model_to_json(model: TaskModel) -> dict:
    """The task model as JSON-ready data (see the module docstring)."""
    return _arrays_to_lists(msgspec.to_builtins(model))


def _lists_to_arrays(x: Any, key: str = "") -> Any:
    if key in ARRAY_FIELDS and isinstance(x, list):
        return NDArray.from_numpy(np.asarray(x, dtype=np.float64))
    if isinstance(x, dict):
        if key == "canonical":
            return {k: NDArray.from_numpy(np.asarray(v, dtype=np.float64)) for k, v in x.items()}
        return {k: _lists_to_arrays(v, k) for k, v in x.items()}
    if isinstance(x, list):
        return [_lists_to_arrays(v) for v in x]
    return x


def model_from_json(data: dict) -> TaskModel:
    """A TaskModel from :func:`model_to_json` data; ValueError naming the bad field."""
    if not isinstance(data, dict):
        raise ValueError(f"task model JSON must be an object, got {type(data).__name__}")
    d = dict(data)
    d.setdefault("type", TaskModel.__struct_config__.tag)
    try:
        return msgspec.convert(_lists_to_arrays(d), TaskModel)
    except (msgspec.ValidationError, ValueError, TypeError) as e:
        raise ValueError(f"task model JSON: {e}") from None


class FrameRegistry:
    """Collects the local frames the model's constraints and grasps refer to, deduplicated."""

    def __init__(self) -> None:
        self.frames: list[LocalFrame] = []
        self._index: dict[tuple[str, int], int] = {}

    def add(self, master: str, centre: int, neighbours: np.ndarray, local_coords: np.ndarray) -> int:
        key = (master, int(centre))
        if key not in self._index:
            self._index[key] = len(self.frames)
            self.frames.append(LocalFrame(master=master, index=int(centre),
                                          neighbours=[int(i) for i in neighbours],
                                          local_coords=NDArray.from_numpy(np.asarray(local_coords, np.float64))))
        return self._index[key]
