"""Input checks of the controller's messages where they enter (``load``, ``set_scene``) and of every cycle.

:func:`first_nonfinite` walks a message (Structs, lists, dicts, :class:`NDArray`) and names the first number
that is NaN or infinite, so a refusal can say exactly which field is bad (``model.edges[2].constraints[0]
.vmp.weights[3, 1] is nan``); a NaN VMP weight or constraint point would otherwise only show up as NaN joint
velocities once the arms move.
"""
from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np

from bikvil_proto import NDArray

#: fields that never reach the arms (stamps, sequence numbers)
_SKIP = frozenset({"header"})


def first_nonfinite(obj: Any, where: str) -> str | None:
    """``"<path> is <value>"`` for the first non-finite number in ``obj``, or None when every number is finite."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else f"{where} is {obj}"
    if isinstance(obj, (str, bytes, bool, int)) or obj is None:
        return None
    if isinstance(obj, NDArray):
        try:
            a = obj.to_numpy()
        except ValueError as e:
            return f"{where}: {e}"
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            return f"{where}[{', '.join(map(str, idx))}] is {a[idx]}"
        return None
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f" and not np.isfinite(obj).all():
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(obj))[0])
            return f"{where}[{', '.join(map(str, idx))}] is {obj[idx]}"
        return None
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            if name not in _SKIP:
                r = first_nonfinite(getattr(obj, name), f"{where}.{name}")
                if r:
                    return r
        return None
    if isinstance(obj, dict):
        for k, v in obj.items():
            r = first_nonfinite(v, f"{where}.{k}")
            if r:
                return r
        return None
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            r = first_nonfinite(v, f"{where}[{i}]")
            if r:
                return r
        return None
    return None


def _bad(a: np.ndarray, names: tuple[str, ...]) -> str:
    i = int(np.flatnonzero(~np.isfinite(a))[0])
    return f"{names[i] if i < len(names) else i} = {a[i]}"


def check_cycle(q: np.ndarray, dq: np.ndarray, names: tuple[str, ...]) -> str:
    """'' when the measured joints are finite, else the reason (first bad joint)."""
    if not np.isfinite(q).all():
        return f"measured joint position not finite ({_bad(q, names)})"
    if not np.isfinite(dq).all():
        return f"measured joint velocity not finite ({_bad(dq, names)})"
    return ""


def check_command(q: np.ndarray, v: np.ndarray, v_prev: np.ndarray, dt: float, lower: np.ndarray,
                  upper: np.ndarray, vmax: np.ndarray, amax: np.ndarray, names: tuple[str, ...],
                  tol: float = 1e-6) -> str:
    """'' when the command ``v`` (joint velocities for ``dt``) is finite and inside the position, velocity and
    acceleration limits (relative tolerance ``tol``), else the reason. A last line of defence: the QP's bounds
    already keep every command inside."""
    target = q + v * dt
    # the common case in a few array operations; the reason only when something is wrong (NaN fails every test)
    if (np.abs(v) <= vmax * (1.0 + tol)).all() and (np.abs(v - v_prev) <= amax * dt * (1.0 + tol) + 1e-12).all() \
            and (target >= lower - 1e-9).all() and (target <= upper + 1e-9).all():
        return ""
    if not np.isfinite(v).all():
        return f"commanded joint velocity not finite ({_bad(v, names)})"
    if not np.isfinite(target).all():
        return f"joint target not finite ({_bad(target, names)})"
    slack = tol * (1.0 + np.abs(vmax))
    over = np.abs(v) > vmax + slack
    if over.any():
        i = int(np.flatnonzero(over)[0])
        return f"commanded velocity of {names[i]} {v[i]:.4g} beyond its limit {vmax[i]:.4g}"
    acc = np.abs(v - v_prev) > amax * dt * (1.0 + tol) + 1e-12
    if acc.any():
        i = int(np.flatnonzero(acc)[0])
        return (f"commanded acceleration of {names[i]} {(v[i] - v_prev[i]) / dt:.4g} beyond its limit "
                f"{amax[i]:.4g}")
    out = (target < lower - 1e-9) & (v < 0) | (target > upper + 1e-9) & (v > 0)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        return f"joint target of {names[i]} {target[i]:.4g} outside [{lower[i]:.4g}, {upper[i]:.4g}]"
    return ""
