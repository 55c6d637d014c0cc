"""Self-supervised descriptor training per category (pixelwise contrastive loss, Florence et al. 2018).

For a pair of views (a, b) of the category — the same instance or two instances — matches (p_a, p_b) come from
the canonical maps; non-matches are object pixels of b far from p_a's canonical point, or background. Loss:

    L = mean ‖d_a(p_a) − d_b(p_b)‖²  +  Σ max(0, M − ‖d_a(p_a) − d_b(n)‖)² / (#non-matches with non-zero hinge)

With ``canon_weight`` > 0 the first three descriptor channels are also anchored to the pixel's canonical point
(scaled by the category's extent): ``+ w · mean ‖d_:3(p) − X_canon(p) / extent‖₁`` — the same correspondences,
used directly (on by default: it lowers the median error on the synthetic categories).

Inputs: each view is cut to its object's mask square and resized to ``crop_size`` (:mod:`.inputs`: RGB, depth
normals, mask), with a random scale/shift jitter while training; matches and non-matches are drawn in crop pixels.
One epoch = ``steps_per_epoch`` optimiser steps of ``pairs_per_step`` view pairs.

After training, each canonical candidate point gets the mean descriptor of its pixels over the training views.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch.nn import functional as F

from .inputs import CHANNELS, Crop, crop_input, depth_normals, mask_crop
from .model import DonModel
from .net import DescriptorNet, to_input
from .views import View, sample_matches, sample_non_matches, split_views


@dataclass
class TrainSettings:
    dim: int = 8                     #: descriptor dimension (3–16)
    width: int = 16                  #: channels of the first network stage
    epochs: int = 60                 #: training epochs
    steps_per_epoch: int = 20        #: optimiser steps per epoch
    pairs_per_step: int = 4          #: view pairs per optimiser step
    crop_size: int = 64              #: side of the object crop fed to the network, pixels (0 = whole RGB image)
    crop_margin: float = 1.15        #: crop square = mask bounding square × this
    crop_jitter: float = 0.1         #: training crops are scaled and shifted by up to ± this fraction
    color_jitter: float = 0.2        #: training RGB gets a random gain 1 ± this per channel and offset ± this
    matches_per_pair: int = 200      #: match samples per pair
    non_matches_per_match: int = 4   #: non-match samples per match
    margin: float = 0.5              #: non-match hinge margin M (descriptor units)
    match_radius_m: float = 0.004    #: canonical points closer than this are a match (m)
    non_match_radius_m: float = 0.02 #: canonical points farther than this are a non-match (m)
    cross_instance: float = 0.5      #: fraction of pairs taken from two different instances
    lr: float = 2e-3                 #: Adam learning rate
    held_out: float = 0.2            #: fraction of views per instance held out for evaluation
    accuracy_radius_m: float = 0.01  #: a match is correct when its canonical point is within this (m)
    canon_weight: float = 1.0        #: weight of the canonical-coordinate anchor on the first 3 channels (0: pure DON)
    seed: int = 0                    #: seed of the split, the pair sampling and the initial weights
    threads: int = 0                 #: torch CPU threads while training (0 = torch's default)


def _pairs(views: list[View], n: int, cross: float, rng: np.random.Generator) -> list[tuple[View, View]]:
    by_inst: dict[str, list[View]] = {}
    for v in views:
        by_inst.setdefault(v.instance, []).append(v)
    insts = sorted(by_inst)
    out = []
    for _ in range(n):
        a = views[rng.integers(len(views))]
        if len(insts) > 1 and rng.random() < cross:
            other = [i for i in insts if i != a.instance]
            pool = by_inst[other[rng.integers(len(other))]]
        else:
            pool = by_inst[a.instance]
        out.append((a, pool[rng.integers(len(pool))]))
    return out


def _gather(desc: torch.Tensor, pix: np.ndarray) -> torch.Tensor:
    """desc (D, H, W), pix (..., 2) (v, u) → (..., D)."""
    v = torch.from_numpy(pix[..., 0].reshape(-1))
    u = torch.from_numpy(pix[..., 1].reshape(-1))
    return desc[:, v, u].T.reshape(*pix.shape[:-1], desc.shape[0])


def pair_loss(da: torch.Tensor, db: torch.Tensor, a: View, b: View, s: TrainSettings,
              rng: np.random.Generator, extent: float = 1.0) -> torch.Tensor | None:
    pa, pb = sample_matches(a, b, s.matches_per_pair, s.match_radius_m, rng)
    if len(pa) == 0:
        return None
    fa, fb = _gather(da, pa), _gather(db, pb)
    match = ((fa - fb) ** 2).sum(-1).mean()
    neg, far = sample_non_matches(a.xyz[pa[:, 0], pa[:, 1]], b, s.non_matches_per_match, s.non_match_radius_m, rng)
    fn = _gather(db, neg)
    dist = torch.sqrt(((fa[:, None, :] - fn) ** 2).sum(-1) + 1e-12)
    hinge = F.relu(s.margin - dist) ** 2 * torch.from_numpy(far.astype(np.float32))
    hard = int((hinge > 0).sum())
    loss = match + hinge.sum() / max(hard, 1)
    if s.canon_weight > 0:
        ta = torch.from_numpy(a.xyz[pa[:, 0], pa[:, 1]] / extent)
        tb = torch.from_numpy(b.xyz[pb[:, 0], pb[:, 1]] / extent)
        anchor = (fa[:, :3] - ta).abs().sum(-1).mean() + (fb[:, :3] - tb).abs().sum(-1).mean()
        loss = loss + s.canon_weight * 0.5 * anchor
    return loss


def point_descriptors(model: DonModel, views: list[View]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Mean descriptor (P, D) and mean canonical position (P, 3) of each candidate point over ``views``."""
    with_pts = [v for v in views if v.points_px is not None]
    if not with_pts:
        return None, None
    P = len(with_pts[0].points_px)
    sd, sx, n = np.zeros((P, model.dim)), np.zeros((P, 3)), np.zeros(P)
    for v in with_pts:
        if len(v.points_px) != P:
            continue
        d = view_descriptors(model, v)
        ok = np.isfinite(v.points_px).all(axis=1)
        uv = np.round(v.points_px[ok]).astype(int)
        H, W = v.mask.shape
        inb = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        idx = np.flatnonzero(ok)[inb]
        uv = uv[inb]
        on = v.mask[uv[:, 1], uv[:, 0]]
        idx, uv = idx[on], uv[on]
        sd[idx] += d[uv[:, 1], uv[:, 0]]
        sx[idx] += v.xyz[uv[:, 1], uv[:, 0]]
        n[idx] += 1
    if not (n > 0).any():
        return None, None
    pd = np.where(n[:, None] > 0, sd / np.maximum(n, 1)[:, None], np.nan).astype(np.float32)
    can = np.where(n[:, None] > 0, sx / np.maximum(n, 1)[:, None], np.nan).astype(np.float32)
    return pd, can


def evaluate(model: DonModel, views: list[View], s: TrainSettings, seed: int = 1) -> dict:
    """Match accuracy on ``views``: each visible candidate point's descriptor (or, without candidate points, the
    descriptor of a random object pixel of another view) is matched to the nearest descriptor inside the mask; correct
    when the matched pixel's canonical point is within ``accuracy_radius_m`` of the true one."""
    rng = np.random.default_rng(seed)
    errs: list[float] = []
    for v in views:
        d = view_descriptors(model, v)
        pix = v.pixels
        if len(pix) == 0:
            continue
        cand = d[pix[:, 0], pix[:, 1]]
        if model.point_descriptors is not None and v.points_px is not None:
            ok = np.isfinite(v.points_px).all(axis=1) & np.isfinite(model.point_descriptors).all(axis=1)
            q, truth = model.point_descriptors[ok], model.canonical[ok]
        else:
            a = views[rng.integers(len(views))]
            pick = a.pixels[rng.integers(0, len(a.pixels), 100)]
            da = view_descriptors(model, a)
            q, truth = da[pick[:, 0], pick[:, 1]], a.xyz[pick[:, 0], pick[:, 1]]
        if len(q) == 0:
            continue
        best = np.argmin(((q[:, None, :] - cand[None, :, :]) ** 2).sum(-1), axis=1)
        got = v.xyz[pix[best, 0], pix[best, 1]]
        errs += list(np.linalg.norm(got - truth, axis=1))
    if not errs:
        return {"match_accuracy": float("nan"), "median_error_m": float("nan"), "n": 0}
    e = np.asarray(errs)
    return {"match_accuracy": float((e < s.accuracy_radius_m).mean()), "median_error_m": float(np.median(e)),
            "n": int(len(e))}


def train(views: list[View], category: str, s: TrainSettings | None = None,
          progress: Callable[[int, int, float], None] | None = None) -> DonModel:
    """Train a descriptor model on the views of one category; ``progress(epoch, epochs, loss)`` after each epoch.
    The model's ``metrics`` hold the held-out match accuracy and the training time."""
    s = s or TrainSettings()
    if not 3 <= s.dim <= 16:
        raise ValueError(f"descriptor dim must be 3..16, not {s.dim}")
    if len(views) < 2:
        raise ValueError(f"need at least 2 views of {category} to train, found {len(views)}")
    rng = np.random.default_rng(s.seed)
    torch.manual_seed(s.seed)
    threads_before = torch.get_num_threads()
    if s.threads > 0:
        torch.set_num_threads(s.threads)
    try:
        return _train(views, category, s, rng, progress)
    finally:
        torch.set_num_threads(threads_before)


def view_descriptors(model: DonModel, v: View) -> np.ndarray:
    """(H, W, D) descriptors of a whole view, as the tracking pipeline computes them."""
    return model.descriptors(v.rgb, v.depth, v.K, v.mask)


def _cropped(v: View, normals: np.ndarray | None, s: TrainSettings, rng: np.random.Generator | None,
             jitter: float) -> tuple[np.ndarray, View]:
    """The network input (C, S, S) of view ``v`` cut to its (jittered) mask square, and the crop as a View."""
    crop: Crop = mask_crop(v.mask, s.crop_size, s.crop_margin, jitter, rng)
    H, W = v.mask.shape
    vi, ui, ok = crop.index(H, W)
    x = crop_input(v.rgb, normals, v.mask, crop)
    mask = v.mask[vi, ui] & ok
    if rng is not None and s.color_jitter > 0:
        c = s.color_jitter
        gain = rng.uniform(1 - c, 1 + c, 3).astype(np.float32)[:, None, None]
        x[:3] = np.where(mask, x[:3] * gain + np.float32(rng.uniform(-c, c)) / 0.25, 0.0)
    xyz = np.where(mask[..., None], v.xyz[vi, ui], np.nan).astype(np.float32)
    return x, View(name=v.name, instance=v.instance, rgb=v.rgb[vi, ui], mask=mask, xyz=xyz, points_px=None)


def _train(views: list[View], category: str, s: TrainSettings, rng: np.random.Generator,
           progress: Callable[[int, int, float], None] | None) -> DonModel:
    train_v, test_v = split_views(views, s.held_out, s.seed)
    crop = s.crop_size > 0
    net = DescriptorNet(dim=s.dim, width=s.width, in_channels=CHANNELS if crop else 3)
    opt = torch.optim.Adam(net.parameters(), lr=s.lr)
    total = s.epochs * s.steps_per_epoch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=s.lr, total_steps=max(total, 1), pct_start=0.15)
    normals = {id(v): (depth_normals(v.depth, v.K, v.mask) if v.depth is not None else None) for v in train_v}
    allx = np.concatenate([v.xyz[v.mask] for v in train_v])
    extent = float(np.max(np.ptp(allx, axis=0))) if len(allx) else 1.0
    t0 = time.time()
    loss_v = float("nan")
    history = []
    for ep in range(s.epochs):
        net.train()
        tot, cnt = 0.0, 0
        for _ in range(s.steps_per_epoch):
            pairs = _pairs(train_v, s.pairs_per_step, s.cross_instance, rng)
            if crop:
                cut = [_cropped(x, normals[id(x)], s, rng, s.crop_jitter) for p in pairs for x in p]
                out = net(torch.from_numpy(np.stack([c[0] for c in cut])))
                pv = [(cut[2 * i][1], cut[2 * i + 1][1]) for i in range(len(pairs))]
            else:
                out = net(to_input(np.stack([x.rgb for p in pairs for x in p])))
                pv = pairs
            losses = [pair_loss(out[2 * i], out[2 * i + 1], a, b, s, rng, extent) for i, (a, b) in enumerate(pv)]
            losses = [x for x in losses if x is not None]
            if losses:
                loss = torch.stack(losses).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot, cnt = tot + loss.item(), cnt + 1
            sched.step()
        loss_v = tot / max(cnt, 1)
        history.append(loss_v)
        if progress:
            progress(ep + 1, s.epochs, loss_v)
    model = DonModel(category=category, net=net.eval(), crop_size=s.crop_size, crop_margin=s.crop_margin)
    model.point_descriptors, model.canonical = point_descriptors(model, train_v)
    metrics = {"train_seconds": time.time() - t0, "final_loss": loss_v, "loss_history": history,
               "train_views": len(train_v), "test_views": len(test_v), "dim": s.dim}
    if test_v:
        metrics.update({f"test_{k}": v for k, v in evaluate(model, test_v, s).items()})
    model.metrics = metrics
    return model
