"""Object masks that survive the hands' contact: found once in frame 0, then moved by each object's rigid motion.

Re-clustering every frame loses an object as soon as a hand touches it (hand, arm and object become one depth
cluster, or the object breaks into pieces under the fingers). Instead:

1. Frame 0: table plane and 3-D clusters (:class:`.masks.DepthSegmenter`) with the hand pixels taken out first
   (:func:`.handmask.skin_mask`; when that leaves too few objects, a skin-coloured object went with them: again
   with the skin kept, the arms fall out as clusters touching the image border). Each object's masked depth becomes its model: points ``M`` (N, 3) in the camera
   frame of frame 0; its pose ``T_0 = I``.
2. Frame t: the object's frame motion ``ΔT`` from optical flow: pixels p of its mask at t-1 (not skin) go to
   ``q = p + F(p)`` (kept when the backward flow brings q back within ``prop_fb_px`` and q is not skin);
   ``X_{t-1}(p) → X_t(q)`` by the depth of both frames; robust rigid fit (RANSAC over point triples, Kabsch on
   the inliers, :func:`.lift.robust_rigid`). With fewer than ``prop_min_matches`` inliers (the hand hides the
   held object) the correspondences come from the skin pixels within ``prop_hand_ring_px`` of the object's last
   mask: a held object moves with the hand that holds it. Motions moving no model point by ``prop_still_m``
   are flow noise and dropped (a still object does not drift), motions faster than ``prop_max_speed_m_s``
   are impossible. ``T_t = ΔT · T_{t-1}``.
3. The mask at t: the model moved by ``T_t`` and projected (z-buffer, grown by ``prop_dilate_px``) predicts a
   silhouette and a depth ``ẑ``; a pixel belongs to the object where it is not skin and its depth ``z`` is
   within ``prop_depth_tol_m`` of ``ẑ`` (a finger lying on the object is nearer than that, the table behind a
   lifted object farther). Where two objects predict a pixel, the one whose ``ẑ`` is nearest to ``z`` takes it.
   With ``prop_refine_icp`` the pose is refined by trimmed ICP of that mask's depth onto the moved model
   (started at the flow's pose) and the mask made again.

Objects wholly hidden in a frame keep moving with the hand's pixels, or hold their pose. A lost object (its
best candidate fits fewer than ``prop_recapture_below`` of its predicted silhouette's pixels) gets one more
candidate: its points registered by trimmed ICP onto the depth nothing else explains within
``prop_recapture_radius_m`` of it (:meth:`MaskPropagator._recapture`), scored like the others.

With ``held_prior`` (:mod:`.held`) the motion of step 2 has a prior: an object held by a hand (its keypoints
touching the object, the hand hiding part of it) moves with the hand's palm from the frame it was last anchored,
an untouched one stays put; another candidate must beat the prior by ``held_prior_margin``. A held object's ICP
refinement needs ``held_icp_min_visible`` of it seen, an untouched one's must beat no refinement by the margin.
A candidate that moves a held object farther than ``held_max_slip_m`` from where its holder's palm puts it is
refused (a grip does not slip in one frame); no motion stays a candidate (the hand puts it down and lets go).
Neither held nor free (a hand near it hiding too little): no prior, but a motion or ICP step must fit
``prop_min_gain_px`` more pixels than staying put (:func:`.held.needed_gain`), the pixels the other objects explain
at t are no evidence, and where a flat one (a mat at table height) stayed put its pose rules the points.
An object just put down (:func:`.held.put_down`) keeps its pose, without ICP, until the hand that put it there
is beyond ``held_release_m``: the leaving hand's depth and skin would otherwise carry it off.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .flow import PairFlows, sample_bilinear
from .handmask import scaled_area_px, scaled_px, skin_mask
from .held import (IDENTITY, Contact, Pose, check_hands, compose, contact, cover_fraction, grip_bound, inverse,
                   joint_distance, needed_gain, object_tree, palm_motion, palm_speed, pick, put_down, slips)
from .lift import backproject, icp_step, masked_cloud, robust_rigid
from .masks import DepthSegmenter, MaskError, depth_points
from .morph import dilate_disc
from .settings import LiftSettings, MaskSettings
from .silhouette import assign_pixels, predicted_depth, refine_icp


class MaskPropagator:
    """Per object: model points, pose and mask, moved frame by frame (call :meth:`step` for t = 1, 2, ...)."""

    def __init__(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, objects: list[str], flows: PairFlows,
                 s: MaskSettings, lift: LiftSettings, fps: float = 15.0, hands: dict[str, np.ndarray] | None = None):
        self.rgb, self.depth, self.K, self.objects, self.flows, self.s, self.lift = rgb, depth, K, objects, flows, s, lift
        self.hands = check_hands(hands, depth.shape[0], "mask propagation")   # name → (T, 21, 3) camera frame, m
        self.holder: list[str | None] = [None] * len(objects)
        self.taken: list[np.ndarray | None] = [None] * len(objects)             # centroid when its hand took it
        self.put_by: list[str | None] = [None] * len(objects)                   # the hand that just put it down
        self.anchor: list[tuple[np.ndarray, Pose] | None] = [None] * len(objects)   # (joints, object pose) then
        self.anchor_hand: list[np.ndarray | None] = [None] * len(objects)    # the holder's skin surface then
        self.anchor_fit: list[Pose | None] = [None] * len(objects)           # last refined palm motion since
        self.contacts: list[list] = [[None] * len(objects)]                     # per frame: held.Contact
        self.decided: list[list[bool]] = [[True] * len(objects)]               # per frame: a prior ruled
        self.W, self.fps = depth.shape[2], fps
        self.rng = np.random.default_rng(0)
        self.skin = [skin_mask(rgb[0], s)]
        self.skin_core = [skin_mask(rgb[0], s, grow=False)]
        seg = DepthSegmenter(K, objects, s)
        try:
            ids0 = seg.segment(depth[0], self.skin[0])
        except MaskError:                    # a skin-coloured object (a salmon plate, a wooden spoon) was taken
            seg = DepthSegmenter(K, objects, s)      # out with the hands: the arms still touch the image border
            ids0 = seg.segment(depth[0], None)
        self.plane = seg.plane
        self.ids = [ids0]
        self.history: list[list[Pose]] = []
        self.models, self.poses, self.skin_like, self.last, self.flat = [], [], [], [], []
        for i in range(len(objects)):
            m = ids0 == i + 1
            cloud = masked_cloud(depth[0], m, K, lift, max_points=s.prop_max_model_points)
            if cloud is None:
                raise MaskError(f"frame 0: object {objects[i]} has too few depth pixels")
            self.models.append(cloud)
            self.poses.append((np.eye(3), np.zeros(3)))
            self.last.append(None)
            self.skin_like.append(bool(m.any() and self.skin[0][m].mean() >= s.skin_object_fraction))
            n, off = self.plane                      # a mat: most of it at table height, no depth evidence
            self.flat.append(bool(np.median(cloud @ n + off) <= s.min_height_m))
        self.history.append(list(self.poses))

    def X(self, t: int) -> np.ndarray:
        """(H, W, 3) camera-frame points of frame t."""
        return depth_points(self.depth[t], self.K)

    def _pixels(self, mask: np.ndarray, n: int) -> np.ndarray:
        """(≤ n, 2) float pixels (u, v) of ``mask``, evenly spread."""
        v, u = np.nonzero(mask)
        if len(v) > n:
            k = np.linspace(0, len(v) - 1, n).astype(int)
            v, u = v[k], u[k]
        return np.stack([u, v], 1).astype(np.float64)

    def _matches(self, t: int, p: np.ndarray, fwd: np.ndarray, bwd: np.ndarray, skin_t: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """3-D correspondences (X at t-1, Y at t) of pixels ``p`` of frame t-1 carried by the flow."""
        H, W = skin_t.shape
        q = p + sample_bilinear(fwd, p)
        back = q + sample_bilinear(bwd, q)
        qi = np.round(q).astype(np.int64)
        ok = (np.linalg.norm(back - p, axis=1) <= self.s.prop_fb_px) & (qi[:, 0] >= 0) & (qi[:, 0] < W) \
            & (qi[:, 1] >= 0) & (qi[:, 1] < H)
        pi = np.round(p).astype(np.int64)
        z0 = self.depth[t - 1][pi[:, 1], pi[:, 0]]
        qc = np.clip(qi, 0, [W - 1, H - 1])
        z1 = self.depth[t][qc[:, 1], qc[:, 0]]
        ok &= (z0 > self.lift.min_depth_m) & (z1 > self.lift.min_depth_m) & ~skin_t[qc[:, 1], qc[:, 0]]
        X = backproject(p[ok], z0[ok].astype(np.float64), self.K)
        Y = backproject(q[ok], z1[ok].astype(np.float64), self.K)
        return X, Y

    def _flow_motion(self, t: int, pixels: np.ndarray, fwd: np.ndarray, bwd: np.ndarray, skin_t: np.ndarray
                     ) -> Pose | None:
        """Robust rigid motion of ``pixels`` (H, W) bool of frame t-1 by the flow (None: too few inliers)."""
        n = self.s.prop_min_matches
        if pixels.sum() < n:
            return None
        X, Y = self._matches(t, self._pixels(pixels, self.s.prop_samples), fwd, bwd, skin_t)
        if len(X) < n:
            return None
        R, tr, inl = robust_rigid(X, Y, self.lift, self.rng)
        return (R, tr) if inl.sum() >= n else None

    def _hand_motion(self, t: int, touch: np.ndarray, guess: Pose | None = None) -> Pose | None:
        """Rigid motion from t-1 to t of the hand touching an object (``touch``: its skin pixels next to the
        object at t-1): trimmed ICP of the hand's depth near the object (within ``prop_hand_reach_px``) at t-1
        onto the skin's depth at t. Skin has little texture for optical flow, but its 3-D shape moves rigidly
        with a closed grip."""
        s = self.s
        if touch.sum() < s.prop_min_matches:
            return None
        n, lab = cv2.connectedComponents(self.skin[t - 1].astype(np.uint8), connectivity=8)
        hand = np.isin(lab, np.unique(lab[touch & (lab > 0)]))
        r = scaled_px(s.prop_hand_reach_px, self.W)
        near = dilate_disc(touch, r)
        a = masked_cloud(self.depth[t - 1], hand & near.astype(bool) & self.skin_core[t - 1], self.K, self.lift,
                         max_points=s.prop_hand_max_points)
        wide = dilate_disc(near, r).astype(bool)
        b = masked_cloud(self.depth[t], wide & self.skin_core[t], self.K, self.lift,
                         max_points=s.prop_hand_max_points)
        if a is None or b is None:
            return None
        lift = dataclasses.replace(self.lift, icp_iterations=s.prop_hand_icp_iterations)
        return icp_step(a, b, lift, [guess] if guess is not None else [])

    def _hypotheses(self, t: int, i: int, fwd: np.ndarray, bwd: np.ndarray, skin_t: np.ndarray
                    ) -> tuple[list[Pose], Pose | None, bool]:
        """Candidate frame motions ΔT of object i from t-1 to t: its own pixels' flow, the touching hand's flow
        (a held object moves with the hand), the last frame's motion, no motion; also the touching skin's motion
        alone (None when none) and whether skin touches the object at t-1."""
        s = self.s
        prev = self.ids[t - 1] == i + 1
        no_skin = np.zeros_like(skin_t)
        own = self._flow_motion(t, prev if self.skin_like[i] else prev & ~self.skin[t - 1], fwd, bwd,
                                no_skin if self.skin_like[i] else skin_t)
        r = scaled_px(s.prop_hand_ring_px, self.W)
        # around the object's last mask and where its model lies now (a hand may hide all of it)
        m, (R, tr) = self.models[i], self.poses[i]
        where = prev | np.isfinite(predicted_depth(m @ R.T + tr, self.K, prev.shape, 0))
        ring = dilate_disc(where, r)
        touch = ring.astype(bool) & self.skin[t - 1] & ~prev
        hand = self._hand_motion(t, touch, self.last[i])
        hyps = [h for h in (own, hand, self.last[i]) if h is not None]
        return hyps + [(np.eye(3), np.zeros(3))], hand, bool(touch.sum() >= s.prop_min_matches)

    def _contact(self, t: int, i: int, cur: np.ndarray, touching: bool):
        """Object i's :class:`.held.Contact` at frame t-1 (its points ``cur``), and its silhouette's size (px)."""
        zp = predicted_depth(cur[np.linspace(0, len(cur) - 1, min(len(cur), 3000)).astype(int)], self.K,
                             self.depth.shape[1:], 0)
        ids = self.ids[t - 1]
        cover = cover_fraction(self.depth[t - 1], zp, self.skin_core[t - 1], self.s.prop_depth_tol_m,
                               self.lift.min_depth_m, (ids > 0) & (ids != i + 1))
        speed = {h: palm_speed(J[t - 2], J[t - 1], self.fps) for h, J in self.hands.items()} if t >= 2 else {}
        c = contact(self.holder[i], cur, {h: J[t - 1] for h, J in self.hands.items()}, touching, cover, self.s,
                    speed)
        return c, int(np.isfinite(zp).sum())

    def _placing(self, t: int, i: int, c: Contact, cur: np.ndarray) -> Contact:
        """Object i's contact after the put-down rule (:func:`.held.put_down`): a hand that has carried it onto a
        support and rises lets it go; nothing takes it again before that hand has left (:meth:`_has_left`; not the
        other hand holding the plate under it, nor the skin of the leaving hand)."""
        if self.put_by[i] is not None and self._has_left(t, self.put_by[i], cur):
            self.put_by[i] = None
        if c.holder is not None and self.put_by[i] is not None:
            return Contact(None, c.distance, True, c.cover)  # just put down: nothing takes it while that hand is near
        J = self.hands.get(c.holder) if c.holder else None
        if J is None:
            if c.holder is None:
                self.taken[i] = None
            return c
        if self.taken[i] is None or c.holder != self.holder[i]:
            self.taken[i] = cur.mean(axis=0)
            return c
        supports = [self.models[j][::max(1, len(self.models[j]) // 2000)] @ p[0].T + p[1]
                    for j, p in enumerate(self.poses) if j != i]
        if put_down(cur, supports, self.plane, J[t - 1], J[t], self.fps,
                               float(np.linalg.norm(cur.mean(axis=0) - self.taken[i])), self.s):
            self.put_by[i], self.taken[i] = c.holder, None
            return Contact(None, c.distance, True, c.cover)
        return c

    def _has_left(self, t: int, hand: str, cur: np.ndarray) -> bool:
        """Whether the hand that put an object down has left it at frame t-1: its nearest joint seen farther than
        ``held_put_leave_m`` from the object's points ``cur`` (a hand not found has not left)."""
        J = self.hands.get(hand)
        if J is None:
            return True
        d = joint_distance(J[t - 1], object_tree(cur))
        return bool(np.isfinite(d) and d > self.s.held_put_leave_m)

    def _prior(self, t: int, i: int, c, pose: Pose, hand: Pose | None) -> Pose | None:
        """The prior motion of object i from t-1 to t: its holder's palm motion since the anchor (the skin's
        motion without keypoints) unless it is letting go — no joint within ``held_contact_m`` and less than
        ``held_cover_fraction`` of the object hidden —, no motion when untouched, None otherwise."""
        if c.holder is None:
            self.anchor[i] = None
            return IDENTITY if c.untouched else None
        J = self.hands.get(c.holder)
        if J is None:
            return hand
        s = self.s
        if s.held_letting_go_no_prior and c.distance > s.held_contact_m and c.cover < s.held_cover_fraction:
            self.anchor[i] = None                 # letting go: its palm moves without the object
            return None
        if self.anchor[i] is None or c.holder != self.holder[i]:
            self.anchor[i] = (J[t - 1], pose) if palm_motion(J[t - 1], J[t - 1]) is not None else None
            self._anchor_hand(i, t - 1, J[t - 1], c.holder)
        m = palm_motion(self.anchor[i][0], J[t]) if self.anchor[i] is not None else None
        if m is None:
            return hand
        m = self._refine_palm(t, i, m, c.holder)
        target = compose(m, self.anchor[i][1])
        return compose(target, inverse(pose))

    def _hand_surface(self, t: int, near: np.ndarray, holder: str) -> np.ndarray | None:
        """(≤ 1500, 3) skin points of frame t (the skin's own pixels, camera frame) within ``held_hand_reach_m``
        of ``near`` (N, 3) and nearer to it than to another hand's joints at t: the ``holder``'s surface, not the
        forearm beyond it, nor the other hand touching it (None: too few)."""
        near = near[np.isfinite(near).all(axis=1)]
        X = masked_cloud(self.depth[t], self.skin_core[t], self.K, self.lift, max_points=self.skin_core[t].size)
        if X is None or len(near) == 0:
            return None
        d = cKDTree(near).query(X, distance_upper_bound=self.s.held_hand_reach_m)[0]
        X, d = X[d <= self.s.held_hand_reach_m], d[d <= self.s.held_hand_reach_m]
        for h, J in self.hands.items():
            other = J[t][np.isfinite(J[t]).all(axis=1) & J[t].any(axis=1)]
            if h != holder and len(other) and len(X):
                keep = cKDTree(other).query(X)[0] > d
                X, d = X[keep], d[keep]
        if len(X) < self.lift.icp_min_points:
            return None
        return X[np.linspace(0, len(X) - 1, min(len(X), 1500)).astype(int)]

    def _anchor_hand(self, i: int, t: int, J: np.ndarray, holder: str) -> None:
        """Keep the ``holder``'s surface at the anchor frame t (its joints ``J``) for :meth:`_refine_palm`."""
        self.anchor_hand[i] = self._hand_surface(t, J, holder) if self.s.held_hand_icp else None
        self.anchor_fit[i] = None

    def _refine_palm(self, t: int, i: int, m: Pose, holder: str) -> Pose:
        """The palm motion ``m`` (anchor → t) refined by the hand's depth: trimmed ICP of the holder's skin surface
        at the anchor, moved by m, onto the skin near it at t (started at m and at the last refined motion; a grip
        is rigid, and the dense surface is sharper than the keypoints). Refused when it moves that surface more
        than ``held_max_slip_m`` (mean) away from m, or its residual over every pair (distances capped at a fifth
        of ``held_hand_reach_m``) is not ``held_hand_icp_gain`` below m's (a flat palm slides under trimmed ICP
        at little cost); m itself without a surface."""
        A = self.anchor_hand[i]
        if A is None:
            return m
        src = A @ m[0].T + m[1]
        view = self._hand_surface(t, src, holder)
        if view is None:
            return m
        guesses = [compose(self.anchor_fit[i], inverse(m))] if self.anchor_fit[i] is not None else []
        lift = dataclasses.replace(self.lift, icp_iterations=self.s.prop_icp_iterations)
        c = icp_step(src, view, lift, guesses)
        if float(np.linalg.norm(src @ c[0].T + c[1] - src, axis=1).mean()) > self.s.held_max_slip_m:
            return m
        tree, cap = cKDTree(src), self.s.held_hand_reach_m / 5    # every pair counts, capped (slides show)
        before = float(np.minimum(tree.query(view)[0], cap).mean())
        after = float(np.minimum(tree.query((view - c[1]) @ c[0])[0], cap).mean())
        if after > (1.0 - self.s.held_hand_icp_gain) * before:
            return m                                  # no clearly better fit: a flat palm slides under ICP
        self.anchor_fit[i] = compose(c, m)
        return self.anchor_fit[i]

    def _recapture(self, t: int, cur: np.ndarray, exclude: np.ndarray, guesses: list[Pose]) -> Pose | None:
        """The frame motion that registers a lost object's points ``cur`` (N, 3, at t-1) onto the depth of frame t
        that nothing else explains (not in ``exclude``: :meth:`_score`'s pixels that are no evidence, the table
        among them) within ``prop_recapture_radius_m`` of it: trimmed ICP (:func:`.lift.icp_step`) started from
        the other candidates ``guesses``. None when too few such points."""
        s = self.s
        P = self.X(t)[(self.depth[t] > self.lift.min_depth_m) & ~exclude]
        if len(P) < s.prop_min_matches:
            return None
        sub = cur[np.linspace(0, len(cur) - 1, min(len(cur), 2000)).astype(int)]
        P = P[np.isfinite(cKDTree(sub).query(P, distance_upper_bound=s.prop_recapture_radius_m)[0])]
        if len(P) < s.prop_min_matches:
            return None
        P = P[np.linspace(0, len(P) - 1, min(len(P), 1500)).astype(int)]
        return icp_step(sub, P, dataclasses.replace(self.lift, icp_iterations=s.prop_icp_iterations), guesses)

    def _score(self, t: int, points: np.ndarray, exclude: np.ndarray) -> int:
        """Depth agreement of an object's moved model ``points`` with frame t: pixels where the observed depth
        matches the predicted one (not in ``exclude``: the table, the other objects' last masks, a spoon put
        onto the plate fits the plate's depth, and the skin for an object not skin-coloured, a spoon moved into the fingers fits
        their depth), minus pixels where the observed surface lies behind it (the object cannot be there: we
        would see it). Nearer observations (an occluding hand) count for neither."""
        sub = points[np.linspace(0, len(points) - 1, min(len(points), 3000)).astype(int)]
        zp = predicted_depth(sub, self.K, self.depth.shape[1:], 0)
        hit = np.isfinite(zp)
        z = self.depth[t][hit]
        zp = zp[hit]
        tol = self.s.prop_depth_tol_m
        seen = z > self.lift.min_depth_m
        return int((seen & ~exclude[hit] & (np.abs(z - zp) <= tol)).sum() - (seen & (z > zp + tol)).sum())

    def _not_evidence(self, i: int, ids: np.ndarray, table: np.ndarray, skin: np.ndarray) -> np.ndarray:
        """(H, W) bool: pixels whose depth does not tell where object i is (:meth:`_score`'s ``exclude``): the
        other objects in ``ids``, the ``table`` (a spoon slid over it fits its depth) and, unless the object
        looks like skin, the ``skin`` (a spoon moved into the fingers fits their depth)."""
        out = (ids > 0) & (ids != i + 1) | table
        return out if self.skin_like[i] else out | skin

    def _others_now(self, t: int, i: int, chosen: list[Pose], explained: dict[tuple[int, bool], np.ndarray]
                    ) -> np.ndarray:
        """(H, W) bool: the pixels of frame t the other objects explain (observed depth within
        ``prop_depth_tol_m`` of theirs), moved by the pose already ``chosen`` at t (the objects before i), else by
        their last frame motion. Not evidence for i either: a mat moved with the hand lifting the tray above it
        would fit the pixels the tray has just moved into. ``explained``: this frame's per-object masks so far,
        keyed (object, chosen), each made once."""
        out = np.zeros(self.depth.shape[1:], bool)
        for j, m in enumerate(self.models):
            if j == i:
                continue
            key = (j, j < len(chosen))
            if key not in explained:
                R, tr = chosen[j] if key[1] else \
                    compose(self.last[j], self.poses[j]) if self.last[j] is not None else self.poses[j]
                zp = predicted_depth(m @ R.T + tr, self.K, out.shape, scaled_px(self.s.prop_dilate_px, self.W))
                explained[key] = np.abs(self.depth[t] - zp) <= self.s.prop_depth_tol_m   # inf outside: False
            out |= explained[key]
        return out

    def table_pixels(self, t: int) -> np.ndarray:
        """(H, W) bool: pixels of frame t on the table plane (not ``min_height_m`` above it)."""
        n, off = self.plane
        return self.X(t) @ n + off <= self.s.min_height_m

    def _mask(self, t: int, poses: list[Pose], skin_t: np.ndarray) -> np.ndarray:
        s = self.s
        grow = scaled_px(s.prop_dilate_px, self.W)
        d = self.depth[t]
        n, off = self.plane
        above = (d > self.lift.min_depth_m) & (self.X(t) @ n + off > s.min_height_m)
        zpred, cand = [], []
        for m, (R, tr) in zip(self.models, poses):
            cur = m @ R.T + tr
            zpred.append(predicted_depth(cur, self.K, skin_t.shape, grow))
            # the grown rim only above the table; the model's own pixels also at table height (a plate's floor)
            cand.append(above | np.isfinite(predicted_depth(cur, self.K, skin_t.shape, 0)))
        ids = assign_pixels(d, zpred, cand, s.prop_depth_tol_m)
        for i, like in enumerate(self.skin_like):          # skin off the objects that do not look like skin
            if not like:
                ids[(ids == i + 1) & skin_t] = 0
        return ids

    def step(self, t: int) -> np.ndarray:
        """(H, W) uint8 object ids at frame t (after frames 0..t-1)."""
        s = self.s
        fwd, bwd = self.flows(t)
        skin_t = skin_mask(self.rgb[t], s)
        self.skin.append(skin_t)
        self.skin_core.append(skin_mask(self.rgb[t], s, grow=False))
        table = self.table_pixels(t)
        poses, contacts, margins, priors, held_ats = [], [], [], [], []
        min_gain = scaled_area_px(s.prop_min_gain_px, self.W)
        explained: dict[tuple[int, bool], np.ndarray] = {}
        for i, (m, pose) in enumerate(zip(self.models, self.poses)):
            cur = m @ pose[0].T + pose[1]
            hyps, hand, touching = self._hypotheses(t, i, fwd, bwd, skin_t)
            c, npix = self._contact(t, i, cur, touching)
            c = self._placing(t, i, c, cur)
            if self.put_by[i] is not None:                    # just put down: it stays while its hand leaves
                self.anchor[i] = None
                poses.append(pose)
                self.holder[i] = None
                held_ats.append(None)
                contacts.append(c)
                margins.append(0.0)
                priors.append(True)
                continue
            prior = self._prior(t, i, c, pose, hand) if s.held_prior else None
            others = self._not_evidence(i, self.ids[t - 1], table, skin_t) | self._others_now(t, i, poses, explained)
            scored, k_prior = [], None
            held_at = grip_bound(cur, prior, c.holder, self.hands, s.prop_max_speed_m_s / self.fps)
            for k, d in enumerate(hyps + ([prior] if prior is not None else [])):
                if np.linalg.norm(cur @ d[0].T + d[1] - cur, axis=1).max() < s.prop_still_m:
                    d = IDENTITY
                moved = cur @ d[0].T + d[1]
                step = np.linalg.norm(moved - cur, axis=1).max()
                if step > s.prop_max_speed_m_s / self.fps:
                    continue                                  # faster than a hand moves an object
                if k < len(hyps) and d is not IDENTITY and slips(moved, held_at, s.held_max_slip_m):
                    continue                                  # the object would slip out of the holding hand
                if k == len(hyps) or (prior is IDENTITY and d is IDENTITY and k_prior is None):
                    k_prior = len(scored)
                scored.append((self._score(t, moved, others), d))
            d = self._recapture(t, cur, others, [d for _, d in scored]) \
                if scored and max(sc for sc, _ in scored) < s.prop_recapture_below * npix else None
            if d is not None and np.linalg.norm((moved := cur @ d[0].T + d[1]) - cur, axis=1).max() <= \
                    s.prop_max_speed_m_s / self.fps and not slips(moved, held_at, s.held_max_slip_m):
                scored.append((self._score(t, moved, others), d))    # a lost object found again
            margin = s.held_prior_margin * npix
            chosen = pick(scored, k_prior, margin, min_gain) if scored else None
            poses.append(compose(chosen, pose) if chosen is not None else pose)
            self.holder[i] = c.holder
            held_ats.append(held_at)
            contacts.append(c)
            margins.append(margin)
            priors.append(k_prior is not None and chosen is scored[k_prior][1])
        ids = self._mask(t, poses, skin_t)
        if s.prop_refine_icp:
            moved = False
            for i, m in enumerate(self.models):
                if self.put_by[i] is not None:
                    continue                                  # put down: it stays (no ICP onto the leaving hand)
                held = s.held_prior and contacts[i].holder is not None
                if held and (ids == i + 1).sum() < s.held_icp_min_visible * np.isfinite(predicted_depth(
                        m @ poses[i][0].T + poses[i][1], self.K, ids.shape, 0)).sum():
                    continue                                  # the hand hides most of it: its motion rules
                view = masked_cloud(self.depth[t], ids == i + 1, self.K, self.lift, max_points=1500)
                if view is None:
                    continue
                cur = m @ poses[i][0].T + poses[i][1]
                sub = cur[np.linspace(0, len(cur) - 1, min(len(cur), 4000)).astype(int)]
                c = refine_icp(sub, view, s.prop_icp_iterations, self.lift.icp_trim)
                moved_pts = cur @ c[0].T + c[1]
                if np.linalg.norm(moved_pts - cur, axis=1).max() < s.prop_still_m:
                    continue
                if slips(moved_pts, held_ats[i], s.held_max_slip_m):
                    continue                                  # would slip out of the holding hand
                excl = self._not_evidence(i, ids, table, skin_t)
                now = self._score(t, cur, excl)
                need = (margins[i] if s.held_prior and contacts[i].untouched else       # no hand holds it: evidence
                        needed_gain(now, margins[i], min_gain) if contacts[i].holder is None else 0.0)
                if self._score(t, moved_pts, excl) > now + need:                          # ICP must fit better
                    poses[i] = compose(c, poses[i])
                    priors[i] = False
                    moved = True
            if moved:
                ids = self._mask(t, poses, skin_t)
        for i, c in enumerate(contacts):               # the prior lost, or ICP moved it: anchor the hand anew
            J = self.hands.get(c.holder) if c.holder else None
            if J is not None and not priors[i] and palm_motion(J[t], J[t]) is not None:
                self.anchor[i] = (J[t], poses[i])
                self._anchor_hand(i, t, J[t], c.holder)
        self.contacts.append(contacts)
        still = [np.allclose(p[0], q[0]) and np.allclose(p[1], q[1]) for p, q in zip(poses, self.poses)]
        # the pose rules the points where a prior decided it, and where no hand holds a flat object that stayed
        # put (the flow of a mat's points follows the tray sliding over it)
        self.decided.append([s.held_prior and (c.untouched or c.holder in self.hands or (c.holder is None and st
                                                                                         and self.flat[i]))
                             for i, (c, st) in enumerate(zip(contacts, still))])
        self.last = [None if st else compose(p, inverse(q)) for p, q, st in zip(poses, self.poses, still)]
        self.poses = poses
        self.history.append(poses)
        self.ids.append(ids)
        return ids


def propagate_demo(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, objects: list[str], s: MaskSettings,
                   lift: LiftSettings, flows: PairFlows, progress: Callable[[int, int], None] | None = None,
                   fps: float = 15.0, hands: dict[str, np.ndarray] | None = None,
                   decided: dict[str, list[bool]] | None = None,
                   on_frame0: Callable[[np.ndarray], None] | None = None
                   ) -> tuple[np.ndarray, dict[str, list[Pose]]]:
    """(T, H, W) uint8 object ids of a whole demo by rigid propagation from frame 0, and per object its poses
    (frame-0 camera coordinates → frame t). ``hands``: the handpose keypoints of the same frames (name → (T, 21,
    3) camera frame, m, NaN where not found), optional; ``decided``, when given, is filled per object with
    per frame whether a prior (held by a hand's keypoints, or free: still) ruled its pose; ``on_frame0``, when
    given, gets frame 0's ids (final: propagation never changes them) before the other frames are propagated.
    MaskError when frame 0 does not show the bundle's objects."""
    try:
        p = MaskPropagator(rgb, depth, K, objects, flows, s, lift, fps, hands)
    except MaskError as e:
        raise MaskError(f"{e} (frame 0)") from None
    out = np.zeros(depth.shape, np.uint8)
    out[0] = p.ids[0]
    if on_frame0 is not None:
        on_frame0(out[0].copy())
    for t in range(1, depth.shape[0]):
        out[t] = p.step(t)
        if progress:
            progress(t, depth.shape[0] - 1)
    if decided is not None:
        decided.update({o: [d[i] for d in p.decided] for i, o in enumerate(objects)})
    return out, {o: [h[i] for h in p.history] for i, o in enumerate(objects)}
