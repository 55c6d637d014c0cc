"""Via-point movement primitives (VMP, after Zhou et al. 2019): fitting from demos, and orientation as vectors.

The formula, evaluation, adaptation and roll-out live in :mod:`bikvil_shared.vmp` (the controller uses the same
evaluator); they are re-exported here. A VMP over the canonical phase s (1 at the start → 0 at the end) is

    y(s) = h(s) + f(s),     f(s) = Σ_k ψ_k(s) w_k / Σ_k ψ_k(s),     ψ_k(s) = exp(−(s − c_k)² / (2 width²))

with K Gaussian kernels (default 20, width 0.1, centres evenly from 1.2 to −0.2). The *shape* f is learned here:
each demo i gives the residual r_i(s) = y_i(s) − h_i(s) to its own straight line h_i(s) = g_i + (y0_i − g_i)s; the
weights solve least squares Φ w = mean_i r_i (a tiny ridge keeps it well posed). Because h is linear in (y0, g),
the VMP with the mean start and goal reproduces the mean demo.

The *elementary trajectory* h makes the VMP pass exactly through its start (s = 1), its goal (s = 0) and every via
point (s*, y*): h is the piecewise-linear interpolation of the anchor points (s_j, y_j − f(s_j)). ``adapt``
changes anchors, never the learned shape.

Orientation (pose constraints): use D = 6 vectors [position (3), rotation vector (3)] where the rotation vector is
the axis-angle of R_ref⁻¹·R(t) relative to a reference rotation R_ref (the mean goal rotation), see
:func:`poses_to_vectors` / :func:`vectors_to_poses`. Near the goal the rotation vectors are small, so linear
blending in the VMP is well behaved.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from bikvil_proto import NDArray
from bikvil_proto.model import VMP
from bikvil_shared.vmp import adapt, evaluate, phi, rollout, shape  # noqa: F401 - the one evaluator, re-exported


@dataclass
class VMPSettings:
    """Settings of VMP learning (defaults: the reference implementation's)."""

    n_kernels: int = 20        #: K, number of Gaussian kernels
    width: float = 0.1         #: kernel width (standard deviation in phase units)
    centre_first: float = 1.2  #: centre of the first kernel (phase)
    centre_last: float = -0.2  #: centre of the last kernel (phase)
    n_phase: int = 100         #: phase samples each demo is resampled to for the fit
    ridge: float = 1e-6        #: Tikhonov weight of the least-squares fit of the kernel weights


def _resample(y: np.ndarray, n: int) -> np.ndarray:
    """Resample a (T, D) trajectory to n samples uniform in phase s = 1 → 0 (time normalised)."""
    T = y.shape[0]
    src = np.linspace(0.0, 1.0, T)
    dst = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(dst, src, y[:, k]) for k in range(y.shape[1])], axis=1)


def fit_vmp(trajectories, durations=None, settings: VMPSettings | None = None) -> VMP:
    """Learn a VMP from demos: ``trajectories`` list of (T_i, D) arrays (T_i >= 2, same D), ``durations`` seconds.

    Raises ValueError naming the demo index when shapes differ or values are not finite.
    """
    st = settings or VMPSettings()
    if len(trajectories) == 0:
        raise ValueError("fit_vmp needs at least one trajectory")
    ys = [np.asarray(y, dtype=float) for y in trajectories]
    D = ys[0].shape[1] if ys[0].ndim == 2 else -1
    for i, y in enumerate(ys):
        if y.ndim != 2 or y.shape[0] < 2 or y.shape[1] != D:
            raise ValueError(f"trajectory {i}: expected shape (T >= 2, D={D}), got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"trajectory {i}: contains NaN or infinite values")
    durations = list(durations) if durations is not None else [1.0] * len(ys)
    if len(durations) != len(ys):
        raise ValueError(f"{len(durations)} durations for {len(ys)} trajectories")
    centres = np.linspace(st.centre_first, st.centre_last, st.n_kernels)
    s = np.linspace(1.0, 0.0, st.n_phase)
    res = np.zeros((st.n_phase, D))
    for y in ys:
        yr = _resample(y, st.n_phase)
        h = yr[-1] + (yr[0] - yr[-1]) * s[:, None]
        res += yr - h
    res /= len(ys)
    P = phi(s, centres, st.width)
    A = P.T @ P + st.ridge * np.eye(st.n_kernels)
    w = np.linalg.solve(A, P.T @ res)
    start = np.mean([y[0] for y in ys], axis=0)
    goal = np.mean([y[-1] for y in ys], axis=0)
    return VMP(centres=[float(c) for c in centres], width=float(st.width), weights=NDArray.from_numpy(w),
               start=[float(v) for v in start], goal=[float(v) for v in goal],
               duration=float(np.mean(durations)), via_points=[])


# -- orientation --------------------------------------------------------------------------------------------------

def poses_to_vectors(positions, rotations, reference) -> np.ndarray:
    """(T, 6) [position, rotation vector of reference⁻¹·R(t)] from positions (T, 3) and rotations (T, 3, 3)."""
    p = np.asarray(positions, float)
    R = np.asarray(rotations, float)
    rel = Rotation.from_matrix(np.asarray(reference, float)).inv() * Rotation.from_matrix(R)
    return np.hstack([p, rel.as_rotvec()])


def vectors_to_poses(Y, reference) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`poses_to_vectors`: (positions (T, 3), rotations (T, 3, 3))."""
    Y = np.atleast_2d(np.asarray(Y, float))
    R = Rotation.from_matrix(np.asarray(reference, float)) * Rotation.from_rotvec(Y[:, 3:6])
    return Y[:, :3].copy(), R.as_matrix()
