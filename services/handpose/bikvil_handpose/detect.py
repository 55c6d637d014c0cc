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


class HandDetector:
    """MediaPipe Hands in video mode; call :meth:`detect` on consecutive RGB frames of one demo."""

    def __init__(self, settings: HandposeSettings | None = None):
        import mediapipe as mp

        self.settings = s = settings or HandposeSettings()
        self._hands = mp.solutions.hands.Hands(static_image_mode=False, max_num_hands=s.max_num_hands,
                                               model_complexity=s.model_complexity,
                                               min_detection_confidence=s.min_detection_confidence,
                                               min_tracking_confidence=s.min_tracking_confidence)

    def detect(self, rgb: np.ndarray, where: str = "frame") -> list[Detection]:
        """Hands in one RGB image (H, W, 3) uint8."""
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise HandposeError(f"{where}: expected an RGB image (H, W, 3) uint8, got "
                                f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
        h, w = rgb.shape[:2]
        res = self._hands.process(np.ascontiguousarray(rgb))
        out: list[Detection] = []
        if not res.multi_hand_landmarks:
            return out
        worlds = res.multi_hand_world_landmarks or [None] * len(res.multi_hand_landmarks)
        for lm, wl, hd in zip(res.multi_hand_landmarks, worlds, res.multi_handedness):
            uv = np.array([[p.x * w - 0.5, p.y * h - 0.5] for p in lm.landmark], dtype=np.float64)
            if wl is not None:
                world = np.array([[p.x, p.y, p.z] for p in wl.landmark], dtype=np.float64)
            else:  # no world landmarks: relative z only (in units of image width)
                world = np.array([[0.0, 0.0, p.z] for p in lm.landmark], dtype=np.float64)
            c = hd.classification[0]
            out.append(Detection(uv=uv, world=world, label=corrected_label(c.label, self.settings.mirrored_input),
                                 score=float(c.score)))
        return out

    def close(self) -> None:
        self._hands.close()

    def __enter__(self) -> "HandDetector":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
