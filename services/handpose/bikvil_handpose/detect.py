"""MediaPipe Hands on RGB frames: 2-D landmarks, relative 3-D (world) landmarks, handedness.

MediaPipe labels handedness as if the image were a mirrored selfie; for a camera that looks at the person
(not mirrored) its "Left" is the person's right hand, so labels are swapped unless ``mirrored_input``.
One :class:`HandDetector` per video: in video mode (``static_image_mode=False``) MediaPipe tracks landmarks
from frame to frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .settings import HandposeSettings


class HandposeError(ValueError):
    """A frame or demo handpose cannot work on; the message names the demo, frame and problem."""


@dataclass
class Detection:
    """One hand in one frame.

    ``uv`` (21, 2) pixel coordinates (column, row; origin at the top-left pixel centre);
    ``world`` (21, 3) metres, hand-centred, camera-aligned axes (MediaPipe world landmarks);
    ``label`` ``left_hand``/``right_hand`` after the mirror correction; ``score`` its confidence.
    """

    uv: np.ndarray
    world: np.ndarray
    label: str
    score: float

    @property
    def centre(self) -> np.ndarray:
        return self.uv.mean(axis=0)


def corrected_label(mediapipe_label: str, mirrored_input: bool) -> str:
    """bikvil hand name for MediaPipe's label ("Left"/"Right", which assumes a mirrored image)."""
    left = mediapipe_label.lower().startswith("l")
    if not mirrored_input:
        left = not left
    return "left_hand" if left else "right_hand"


def skin_blobs(rgb: np.ndarray, s: HandposeSettings) -> list[tuple[tuple[int, int, int, int], list]]:
    """Skin-coloured connected regions, largest first: ((x, y, w, h) bounding box, [(centre (2,), side px)]
    crops to try: the whole blob, then both ends of its principal axis)."""
    import cv2

    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    lo, hi = s.skin_saturation
    m = ((hsv[..., 0] <= s.skin_hue_max) & (hsv[..., 1] >= lo) & (hsv[..., 1] <= hi)
         & (hsv[..., 2] >= s.skin_min_value)).astype(np.uint8)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m)
    out = []
    for i in sorted(range(1, n), key=lambda i: -stats[i][4]):
        x, y, w, h, area = (int(v) for v in stats[i])
        if area < s.skin_min_area_px:
            continue
        ys, xs = np.nonzero(lab[y:y + h, x:x + w] == i)
        P = np.c_[xs + x, ys + y].astype(np.float64)
        c = P.mean(axis=0)
        axis = np.linalg.svd(P - c, full_matrices=False)[2][0]
        pr = (P - c) @ axis
        length = float(pr.max() - pr.min())
        side = max(0.6 * length, 2.0 * area / max(length, 1.0))
        crops = [(np.array([x + w / 2, y + h / 2]), 1.3 * max(w, h))]
        crops += [(c + axis * e, side) for e in (pr.max() - side / 3, pr.min() + side / 3)]
        out.append(((x, y, w, h), crops))
    return out


class HandDetector:
    """MediaPipe Hands in video mode; call :meth:`detect` on consecutive RGB frames of one demo."""

    def __init__(self, settings: HandposeSettings | None = None):
        import mediapipe as mp

        self.settings = s = settings or HandposeSettings()
        self._hands = mp.solutions.hands.Hands(static_image_mode=False, max_num_hands=s.max_num_hands,
                                               model_complexity=s.model_complexity,
                                               min_detection_confidence=s.min_detection_confidence,
                                               min_tracking_confidence=s.min_tracking_confidence)

        self._roi = None
        self._recent: list[tuple[int, np.ndarray, float]] = []  # (frame, centre, size) of recent detections
        self._frame = 0

    def detect(self, rgb: np.ndarray, where: str = "frame") -> list[Detection]:
        """Hands in one RGB image (H, W, 3) uint8 (the next frame of the video)."""
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandposeError(f"{where}: expected an RGB image (H, W, 3) uint8, got "
                                f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
        out = self._detect_full(rgb)
        if self.settings.roi_redetect and len(out) < self.settings.max_num_hands:
            out += self._redetect(rgb, out)
        if self.settings.skin_proposals and len(out) < self.settings.max_num_hands:
            out += self._skin_redetect(rgb, out)
        self._recent = [r for r in self._recent if self._frame - r[0] < self.settings.roi_max_gap_frames]
        for d in out:
            self._recent.append((self._frame, d.centre, float(np.ptp(d.uv, axis=0).max())))
        self._frame += 1
        return out

    def _detect_full(self, rgb: np.ndarray) -> list[Detection]:
        """MediaPipe on the whole frame, shrunk by area averaging to ``detect_max_side_px`` if larger."""
        h, w = rgb.shape[:2]
        m = self.settings.detect_max_side_px
        f = m / max(h, w) if m and max(h, w) > m else 1.0
        if f < 1.0:
            import cv2

            small = cv2.resize(rgb, (max(int(round(w * f)), 1), max(int(round(h * f)), 1)),
                               interpolation=cv2.INTER_AREA)
            fx = small.shape[1] / w   # the exact scale of the resized image
            return self._parse(self._hands.process(small), small.shape[1], small.shape[0], 0.0, 0.0, fx)
        return self._parse(self._hands.process(np.ascontiguousarray(rgb)), w, h, 0.0, 0.0, 1.0)

    def _redetect(self, rgb: np.ndarray, found: list[Detection]) -> list[Detection]:
        """Look again, enlarged, where a hand was seen lately but not in this frame (small hands are missed by
        the full-image palm detector)."""
        s = self.settings
        extra: list[Detection] = []
        latest: dict[int, tuple[np.ndarray, float]] = {}
        for _f, c, size in sorted(self._recent, key=lambda r: r[0]):  # one box per place, the latest
            k = next((i for i, (c2, _s) in latest.items() if np.linalg.norm(c - c2) < size), len(latest))
            latest[k] = (c, size)
        for c, size in latest.values():
            if any(np.linalg.norm(d.centre - c) < size for d in found + extra):
                continue
            extra += self._crop_detect(rgb, c, size * s.roi_margin)
        return extra

    def _crop_detect(self, rgb: np.ndarray, c: np.ndarray, side: float) -> list[Detection]:
        """MediaPipe (static mode, one hand) on the square crop of ``side`` px centred at ``c``, enlarged to
        ``roi_min_side_px`` (at most 4×); the mirrored crop too when nothing is found and ``roi_flip``."""
        import cv2
        import mediapipe as mp

        s, (h, w) = self.settings, rgb.shape[:2]
        half = max(side / 2, 24.0)
        x0, y0 = int(max(c[0] - half, 0)), int(max(c[1] - half, 0))
        x1, y1 = int(min(c[0] + half, w)), int(min(c[1] + half, h))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return []
        f = float(np.clip(s.roi_min_side_px / max(x1 - x0, y1 - y0), 1.0, 4.0))
        crop = cv2.resize(np.ascontiguousarray(rgb[y0:y1, x0:x1]), None, fx=f, fy=f, interpolation=cv2.INTER_LINEAR)
        if self._roi is None:
            self._roi = mp.solutions.hands.Hands(static_image_mode=True, max_num_hands=1,
                                                 model_complexity=s.model_complexity,
                                                 min_detection_confidence=s.min_detection_confidence)
        got = self._parse(self._roi.process(crop), crop.shape[1], crop.shape[0], x0, y0, f)
        if not got and s.roi_flip:
            got = self._parse(self._roi.process(np.ascontiguousarray(crop[:, ::-1])), crop.shape[1],
                              crop.shape[0], x0, y0, f, flipped=True)
        return got

    def _skin_redetect(self, rgb: np.ndarray, found: list[Detection]) -> list[Detection]:
        """Look again around skin-coloured blobs (HSV thresholds in the settings) that hold no detection: a
        square crop 1.3× the blob's bounding box, then one at each end of the blob's long axis (hand or
        forearm end) of side 0.6× its length, until a hand is found."""
        extra: list[Detection] = []
        for box, crops in skin_blobs(rgb, self.settings):
            if len(found) + len(extra) >= self.settings.max_num_hands:
                break
            x, y, bw, bh = box
            if any(x <= d.centre[0] <= x + bw and y <= d.centre[1] <= y + bh for d in found + extra):
                continue
            for c, side in crops:
                got = self._crop_detect(rgb, c, side)
                if got:
                    extra += got
                    break
        return extra

    def _parse(self, res, w: int, h: int, x0: float, y0: float, f: float, flipped: bool = False
               ) -> list[Detection]:
        """Detections of a MediaPipe result on an image of w×h that is the full frame's region from (x0, y0)
        scaled by f: u_full = x0 + (u + ½) / f − ½. ``flipped``: the image was mirrored left-right, so
        u = w − u', world x = −x' and the handedness label is the other hand's."""
        out: list[Detection] = []
        if not res.multi_hand_landmarks:
            return out
        worlds = res.multi_hand_world_landmarks or [None] * len(res.multi_hand_landmarks)
        for lm, wl, hd in zip(res.multi_hand_landmarks, worlds, res.multi_handedness):
            xs = [1.0 - p.x if flipped else p.x for p in lm.landmark]
            uv = np.array([[x0 + x * w / f - 0.5, y0 + p.y * h / f - 0.5] for x, p in zip(xs, lm.landmark)],
                          dtype=np.float64)
            if wl is not None:
                world = np.array([[p.x, p.y, p.z] for p in wl.landmark], dtype=np.float64)
            else:  # no world landmarks: relative z only (in units of image width)
                world = np.array([[0.0, 0.0, p.z] for p in lm.landmark], dtype=np.float64)
            if flipped:
                world[:, 0] *= -1
            c = hd.classification[0]
            mirrored = self.settings.mirrored_input != flipped
            out.append(Detection(uv=uv, world=world, label=corrected_label(c.label, mirrored),
                                 score=float(c.score)))
        return out

    def close(self) -> None:
        self._hands.close()
        if self._roi is not None:
            self._roi.close()

    def __enter__(self) -> "HandDetector":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
