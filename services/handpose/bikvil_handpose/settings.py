"""Handpose settings: detector thresholds, tracking gate and depth lifting, each with its default."""
from __future__ import annotations

from dataclasses import dataclass

from bikvil_shared import settings

#: joints tried as the re-basing anchor, most trusted first: wrist, middle/index/ring/pinky MCP, thumb CMC,
#: then the remaining finger joints from the palm outwards (fingertips last: thin and most often occluded)
ANCHOR_PRIORITY = (0, 9, 5, 13, 17, 1, 10, 6, 14, 18, 2, 11, 7, 15, 19, 3, 12, 8, 16, 20, 4)


@dataclass
class HandposeSettings:
    """MediaPipe Hands plus depth lifting. Defaults: MediaPipe's own for the detector, 640×480 RGB-D for the rest."""

    max_num_hands: int = 2
    """Most hands detected per frame (bimanual demos: 2)."""
    model_complexity: int = 1
    """MediaPipe hand landmark model: 0 lite, 1 full."""
    min_detection_confidence: float = 0.5
    """MediaPipe palm-detection confidence to accept a new hand."""
    min_tracking_confidence: float = 0.5
    """MediaPipe landmark-tracking confidence below which it re-detects."""
    detect_max_side_px: int = 320
    """Frames whose longer side exceeds this are shrunk (area-averaged) to it before MediaPipe runs on them
    (0: never). MediaPipe's models take 192-256 px inputs anyway; area averaging removes the aliasing of
    sharp edges (renders, over-sharpened video) that else makes the landmark model lose held, partly hidden
    hands, and it is faster. Landmarks are mapped back to full-frame pixels."""
    roi_redetect: bool = True
    """Where a hand was seen in the last ``roi_max_gap_frames`` frames but not now, look again in an enlarged crop."""
    roi_max_gap_frames: int = 10
    """How long after its last sighting a hand is looked for again in a crop."""
    roi_margin: float = 4.0
    """Crop side as a multiple of the hand's last extent in pixels."""
    roi_min_side_px: int = 192
    """Crops are enlarged to at least this side (MediaPipe's palm detector input), at most 4×."""
    roi_flip: bool = True
    """When a crop shows no hand, look once more in its mirror image (the detector is not mirror-symmetric)."""
    skin_proposals: bool = True
    """When fewer than ``max_num_hands`` hands are found, look again in crops around skin-coloured blobs that no
    detection explains (small, side-on or grasping hands that the full-frame palm detector misses)."""
    skin_hue_max: int = 20
    """Skin: HSV hue at most this (OpenCV scale 0-180, i.e. ≤ 40°; reddish to yellowish tones)."""
    skin_saturation: tuple[int, int] = (40, 180)
    """Skin: HSV saturation within this range (0-255): excludes grey tables and saturated paint."""
    skin_min_value: int = 60
    """Skin: HSV value at least this (0-255): excludes shadows."""
    skin_min_area_px: int = 150
    """Skin blobs smaller than this many pixels are ignored."""
    mirrored_input: bool = False
    """True if frames are selfie-mirrored (MediaPipe's assumption); bikvil cameras are not, so labels are swapped."""
    side_prior: str = "egocentric"
    """Where each hand appears in the image: "egocentric" (camera behind/above the hands, as a head camera:
    the right hand on the image's right), "facing" (camera facing the person: right hand on the left) or "none"."""
    side_weight: float = 1.0
    """Weight of the side prior against MediaPipe's handedness score in a track's label vote."""
    duplicate_fraction: float = 0.3
    """Two detections in one frame whose landmarks lie closer than this fraction of the hand's size (mean
    distance over the 21 landmarks / bounding-box diagonal) are one hand found twice: the weaker is dropped."""
    min_track_frames: int = 2
    """Tracks seen in fewer frames are dropped as spurious detections."""
    track_gate: float = 0.25
    """Largest jump of a hand's centre between frames, as a fraction of the image diagonal, to keep its track."""
    track_label_penalty: float = 1.0
    """Extra cost, as a fraction of the gate, of continuing a track with a detection whose handedness evidence
    (label score + side prior, capped at 1) disagrees with the track's so far: a track that lost its hand does
    not take the other hand (1: never on clear evidence). 0: link by position only."""
    max_gap_frames: int = 15
    """Frames a track may miss detections and still be continued."""
    depth_window_px: int = 2
    """Half side of the window around a landmark whose median depth is taken ((2r+1)² pixels)."""
    hand_depth_band_m: float = 0.15
    """Depth readings farther than this from the palm's median depth belong to an occluder or the background."""
    chain_tolerance_m: float = 0.03
    """A reading may differ from its nearest visible ancestor joint's by the bone lengths between them plus
    this much; beyond, the joint is taken as occluded and placed relative to a visible joint instead."""
    fit_depth_sign: bool = False
    """Take MediaPipe's relative depth or its mirror image, whichever more depth readings agree with."""
    joint_depth_offset_m: float = 0.008
    """Depth from the visible skin surface to the joint centre (about half a finger's thickness)."""
    min_depth_m: float = 0.1
    """Depth readings nearer than this are treated as missing."""
    max_depth_m: float = 5.0
    """Depth readings farther than this are treated as missing."""
    fill_gap_frames: int = 3
    """Gaps of at most this many frames between two frames where a hand was found are filled by linear
    interpolation of its 3-D joints (score 0, no joint visible): a held hand moves smoothly, and a missed
    frame in a grasp would otherwise break the grasp the learner looks for. 0 turns filling off."""
    fill_still_gap_frames: int = 30
    """Longer gaps, up to this many frames, are filled too when the hand is nearly still across them (wrist moved
    at most ``fill_still_max_m``): a hand holding an object in place is often missed for a while. 0: off."""
    fill_still_max_m: float = 0.03
    """Wrist displacement across a gap (m) below which the hand counts as still for ``fill_still_gap_frames``."""
    flow_max_frames: int = 30
    """Frames a hand's keypoints are followed by optical flow (``flow.py``) from the nearest frame where it was
    found, forward and backward, through detector misses (0: off). Chosen by bench/bench_hands_detect.py
    (place_spoon_1 + pour_water, 320×240, no masks: visible hands found 85.7 % off, 94.6 % at 15, 96.9 % at 30,
    97.4 % at 60 frames; tracked rows' median 3-D error 24 / 22 / 22 mm). At 30 over place_spoon_1, pour_water,
    place_spoon_banana, place_serving_tray (seeds 0, 1; demos 0-3): 89.3 % → 96.7 % of visible hands, held
    87.7 % → 97.5 %; tracked rows' median error 22 / 11 / 67 mm per task (detected rows 9 / 23 / 12 mm)."""
    flow_window_px: int = 15
    """Lucas-Kanade window side (pixels, at the frame's resolution): about a finger's width at 320×240."""
    flow_levels: int = 2
    """Pyramid levels above the frame for the flow (a held hand moves a few pixels per frame)."""
    flow_fb_max_px: float = 1.0
    """Forward-backward check: a keypoint whose round trip of flow ends farther than this (pixels) from where
    it started is dropped; also the RANSAC inlier threshold of the similarity fit."""
    flow_min_points: int = 6
    """Fewest of the 21 keypoints passing the check (and RANSAC inliers) to continue a track."""
    flow_max_scale_step: float = 1.2
    """Largest change of the hand's image size between two frames (factor) before a track is given up."""
    flow_max_step_m: float = 0.05
    """Largest move of a tracked hand's palm centre (mean of the palm joints, metres) from the row before it
    along the track: a row beyond ends the track (the flow slid onto the table or the depth reads an occluder)."""
    flow_yields_to_other_hand: bool = False
    """Drop a flow-tracked row (and the rest of that track) where the other hand is detected on the same pixels
    (``assign.same_hand``): that hand is in front of this one and the flow follows it. Off by default: on
    bench_perception (4 tasks × 5 seeds, 320×240) it fixed place_spoon_1 s3 demo_004 (the spoon carried off by the
    right hand's keypoints lying on the left hand: 337 → 7 mm at the end) with every graph count unchanged and
    hands found 97.7 → 95.8 % on place_spoon_1, but the 640×480 main job (seed 0) then missed spoon→virtual_plate
    as well (2026-12-25)."""
    flow_score: float = 0.5
    """A tracked row's score is this times its source detection's (lower than a detection; see ``tracked``)."""
    min_visible_joints: int = 1
    """Fewest visible joints needed to lift a detection to 3-D (otherwise the frame's row is NaN)."""

    max_pending_demos: int = 8
    """Demos whose frames are still arriving kept at once; the oldest unfinished one is dropped beyond this."""

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> "HandposeSettings":
        """Override any setting by ``BIKVIL_HANDPOSE_<NAME>`` (e.g. BIKVIL_HANDPOSE_DEPTH_WINDOW_PX=3) or a settings
        file (``BIKVIL_HANDPOSE_SETTINGS``), read by :func:`bikvil_shared.settings.load`."""
        return settings.load(cls, "handpose", env)
