"""RAFT optical flow (torchvision), only when a local weights file is configured.

No weights can be downloaded: the user supplies ``raft_weights`` (a torchvision ``raft_small`` or ``raft_large``
state dict). torchvision from PyPI does not import beside the local torch 2.13 build; RAFT needs
``torch==2.14.1 torchvision==0.29.1`` installed together.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

NEEDS = ("RAFT needs torchvision: install torch==2.14.1 torchvision==0.29.1 together "
         "(torchvision does not import beside torch 2.13)")


class RAFTUnavailable(RuntimeError):
    """RAFT cannot run here; the message says what is missing."""


class RAFTFlow:
    """Flow by torchvision RAFT on the CPU (≈2 s per 640×480 pair with raft_small)."""

    def __init__(self, weights: str, small: bool = True, iters: int = 12):
        if not weights:
            raise RAFTUnavailable("RAFT backend selected but no weights file configured (BIKVIL_TRACKING_RAFT_WEIGHTS)")
        path = Path(weights)
        if not path.is_file():
            raise RAFTUnavailable(f"RAFT weights file {path} does not exist")
        try:
            import torch
            from torchvision.models.optical_flow import raft_large, raft_small
        except Exception as e:  # ImportError, or torchvision's C extension failing to load
            raise RAFTUnavailable(f"{NEEDS} ({type(e).__name__}: {e})") from None
        net = raft_small(weights=None) if small else raft_large(weights=None)
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            net.load_state_dict(state)
        except Exception as e:
            raise RAFTUnavailable(f"RAFT weights {path} do not fit raft_{'small' if small else 'large'}: {e}") from None
        self._torch, self._net, self._iters = torch, net.eval(), iters

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        torch = self._torch
        H, W = a.shape[:2]
        ph, pw = (-H) % 8, (-W) % 8  # RAFT needs sizes divisible by 8

        def prep(x):
            t = torch.from_numpy(np.ascontiguousarray(x)).permute(2, 0, 1).float()[None] / 127.5 - 1.0
            return torch.nn.functional.pad(t, (0, pw, 0, ph), mode="replicate")

        with torch.no_grad():
            flows = self._net(prep(a), prep(b), num_flow_updates=self._iters)
        return flows[-1][0, :, :H, :W].permute(1, 2, 0).numpy().astype(np.float32)
