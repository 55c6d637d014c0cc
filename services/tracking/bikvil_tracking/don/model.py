"""A trained descriptor model: the network plus, when known, the category's canonical candidate points.

Checkpoint (torch.save of a dict): ``format`` = "bikvil-don-1", ``category``, ``dim``, ``width``,
``state_dict``, optional ``point_descriptors`` (P, D) and ``canonical`` (P, 3) (the category's candidate points on
its canonical instance and their mean descriptors over the training views), ``metrics``.
A user's checkpoint may also be a bare ``state_dict`` of :class:`DescriptorNet` (dim and width are read from it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bikvil_shared.config import data_dir

from .net import DescriptorNet, to_input

FORMAT = "bikvil-don-1"


class DonModelError(ValueError):
    """A checkpoint that cannot be used, or a category without one; names the file."""


@dataclass
class DonModel:
    category: str
    net: DescriptorNet
    point_descriptors: np.ndarray | None = None   # (P, D)
    canonical: np.ndarray | None = None           # (P, 3)
    metrics: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return self.net.dim

    def descriptors(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, D) float32 descriptor image of an RGB image (H, W, 3) uint8."""
        self.net.eval()
        with torch.no_grad():
            out = self.net(to_input(rgb))[0]
        return out.permute(1, 2, 0).numpy().astype(np.float32)

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save({"format": FORMAT, "category": self.category, "dim": self.net.dim, "width": self.net.width,
                    "state_dict": self.net.state_dict(),
                    "point_descriptors": (None if self.point_descriptors is None
                                          else torch.from_numpy(self.point_descriptors)),
                    "canonical": None if self.canonical is None else torch.from_numpy(self.canonical),
                    "metrics": dict(self.metrics)}, tmp)
        tmp.replace(path)
        return path


def model_path(category: str, directory: str | Path | None = None) -> Path:
    """Where the cached weights of ``category`` live: ``<directory or BIKVIL_DATA_DIR/don>/<category>.pt``."""
    return Path(directory) / f"{category}.pt" if directory else data_dir() / "don" / f"{category}.pt"


def _from_state(sd: dict, path: Path) -> DescriptorNet:
    try:
        width = int(sd["enc1.0.weight"].shape[0])
        dim = int(sd["head.weight"].shape[0])
    except (KeyError, AttributeError, IndexError):
        raise DonModelError(f"{path}: not a DescriptorNet state dict (no enc1.0.weight / head.weight)") from None
    net = DescriptorNet(dim=dim, width=width)
    try:
        net.load_state_dict(sd)
    except RuntimeError as e:
        raise DonModelError(f"{path}: weights do not fit DescriptorNet(dim={dim}, width={width}): {e}") from None
    return net.eval()


def load_model(path: str | Path, category: str | None = None) -> DonModel:
    """Load a bikvil checkpoint or a user's bare state dict; DonModelError says what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise DonModelError(f"DON checkpoint {path} does not exist"
                            + (f" (train it: bikvil don train {category} --data DIR)" if category else ""))
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise DonModelError(f"{path}: not a readable torch checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict):
        raise DonModelError(f"{path}: expected a dict, got {type(ck).__name__}")
    if ck.get("format") == FORMAT:
        net = _from_state(ck["state_dict"], path)
        pd, can = ck.get("point_descriptors"), ck.get("canonical")
        pd = None if pd is None else np.asarray(pd, dtype=np.float32)
        can = None if can is None else np.asarray(can, dtype=np.float32)
        if pd is not None and (pd.ndim != 2 or pd.shape[1] != net.dim or can is None or len(can) != len(pd)):
            raise DonModelError(f"{path}: point_descriptors {pd.shape} / canonical do not fit descriptor dim {net.dim}")
        return DonModel(category=str(ck.get("category") or category or path.stem), net=net, point_descriptors=pd,
                        canonical=can, metrics=dict(ck.get("metrics") or {}))
    if "format" in ck:
        raise DonModelError(f"{path}: unknown checkpoint format {ck['format']!r} (expected {FORMAT})")
    return DonModel(category=category or path.stem, net=_from_state(ck, path))


class ModelCache:
    """Loads each category's model once, from ``directory`` (or BIKVIL_DATA_DIR/don); reloads when the file changes."""

    def __init__(self, directory: str | Path | None = None):
        self.directory = directory
        self._cache: dict[str, tuple[float, DonModel]] = {}

    def get(self, category: str) -> DonModel | None:
        p = model_path(category, self.directory)
        if not p.is_file():
            return None
        mt = p.stat().st_mtime
        hit = self._cache.get(category)
        if hit is None or hit[0] != mt:
            hit = (mt, load_model(p, category))
            self._cache[category] = hit
        return hit[1]
