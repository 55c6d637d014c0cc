"""A trained descriptor model: the network plus, when known, the category's canonical candidate points.

Checkpoint (torch.save of a dict): ``format`` = "bikvil-don-2", ``category``, ``dim``, ``width``,
``crop_size``, ``crop_margin`` (the object crop of :mod:`.inputs`; 0 = the whole RGB image, as in format
"bikvil-don-1", which still loads), ``state_dict``, optional ``point_descriptors`` (P, D) and ``canonical``
(P, 3) (the category's candidate points on its canonical instance and their mean descriptors over the training
views), ``metrics``. A user's checkpoint may also be a bare ``state_dict`` of :class:`DescriptorNet` (dim, width
and input channels are read from it; 7 input channels = a 64×64 object crop).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bikvil_shared.config import data_dir

from .inputs import CHANNELS, crop_input, depth_normals, mask_crop
from .net import DescriptorNet, to_input

FORMAT = "bikvil-don-2"
FORMATS = ("bikvil-don-1", FORMAT)


class DonModelError(ValueError):
    """A checkpoint that cannot be used, or a category without one; names the file."""


@dataclass
class DonModel:
    category: str
    net: DescriptorNet
    point_descriptors: np.ndarray | None = None   # (P, D)
    canonical: np.ndarray | None = None           # (P, 3)
    metrics: dict = field(default_factory=dict)
    crop_size: int = 0        # side of the object crop fed to the net (0 = whole RGB image)
    crop_margin: float = 1.15

    @property
    def dim(self) -> int:
        return self.net.dim

    def descriptors(self, rgb: np.ndarray, depth: np.ndarray | None = None, K: np.ndarray | None = None,
                    mask: np.ndarray | None = None) -> np.ndarray:
        """(H, W, D) float32 descriptor image of an RGB image (H, W, 3) uint8.

        A cropping model (``crop_size`` > 0) needs the object's ``mask`` (and uses ``depth`` (H, W) metres with
        intrinsics ``K`` for its normal channels); it describes the pixels of the mask's crop square, 0 elsewhere."""
        self.net.eval()
        if self.crop_size <= 0:
            with torch.no_grad():
                out = self.net(to_input(rgb))[0]
            return out.permute(1, 2, 0).numpy().astype(np.float32)
        if mask is None:
            raise ValueError(f"the DON model of {self.category!r} describes object crops: pass the object's mask")
        crop = mask_crop(mask, self.crop_size, self.crop_margin)
        normals = depth_normals(depth, K, mask) if depth is not None and K is not None else None
        x = crop_input(rgb, normals, mask, crop)
        with torch.no_grad():
            d = self.net(torch.from_numpy(x)[None])[0].permute(1, 2, 0).numpy().astype(np.float32)
        H, W = mask.shape
        v, u = np.mgrid[0:H, 0:W]
        i, j, ok = crop.from_crop_index(v, u)
        return np.where(ok[..., None], d[i, j], 0.0).astype(np.float32)

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save({"format": FORMAT, "category": self.category, "dim": self.net.dim, "width": self.net.width,
                    "crop_size": int(self.crop_size), "crop_margin": float(self.crop_margin),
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
        cin = int(sd["enc1.0.weight"].shape[1])
        dim = int(sd["head.weight"].shape[0])
    except (KeyError, AttributeError, IndexError):
        raise DonModelError(f"{path}: not a DescriptorNet state dict (no enc1.0.weight / head.weight)") from None
    if cin not in (3, CHANNELS):
        raise DonModelError(f"{path}: the network takes {cin} input channels; expected 3 (RGB) or {CHANNELS} "
                            "(object crop: RGB, depth normals, mask)")
    net = DescriptorNet(dim=dim, width=width, in_channels=cin)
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
    if ck.get("format") in FORMATS:
        net = _from_state(ck["state_dict"], path)
        crop = int(ck.get("crop_size") or 0)
        if (crop > 0) != (net.in_channels == CHANNELS):
            raise DonModelError(f"{path}: crop_size {crop} does not fit a network of {net.in_channels} input channels")
        pd, can = ck.get("point_descriptors"), ck.get("canonical")
        pd = None if pd is None else np.asarray(pd, dtype=np.float32)
        can = None if can is None else np.asarray(can, dtype=np.float32)
        if pd is not None and (pd.ndim != 2 or pd.shape[1] != net.dim or can is None or len(can) != len(pd)):
            raise DonModelError(f"{path}: point_descriptors {pd.shape} / canonical do not fit descriptor dim {net.dim}")
        return DonModel(category=str(ck.get("category") or category or path.stem), net=net, point_descriptors=pd,
                        canonical=can, metrics=dict(ck.get("metrics") or {}), crop_size=crop,
                        crop_margin=float(ck.get("crop_margin") or 1.15))
    if "format" in ck:
        raise DonModelError(f"{path}: unknown checkpoint format {ck['format']!r} "
                            f"(expected one of {', '.join(FORMATS)})")
    net = _from_state(ck, path)
    return DonModel(category=category or path.stem, net=net, crop_size=64 if net.in_channels == CHANNELS else 0)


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
