"""Every threshold of the tracking service, with its default and a one-line meaning.

Defaults follow the paper (and its reference implementation) where they give a value; the rest are tuned on the synthetic renders.
Override from the environment with ``BIKVIL_TRACKING_<FIELD>`` (e.g. ``BIKVIL_TRACKING_N_POINTS=200``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from bikvil_shared import settings


@dataclass
class MaskSettings:
    """Object masks from depth: table plane by RANSAC, 3-D clusters above it."""

    plane_iterations: int = 200          #: RANSAC hypotheses for the table plane
    plane_inlier_m: float = 0.003        #: a pixel is on the plane when closer than this (m)
    min_height_m: float = 0.004          #: object pixels lie at least this far above the plane (m)
    flat_height_m: float = 0.002         #: frame 0 with fewer clusters than objects: flat objects (a 3 mm table mat)
                                         #: rise this far above the plane (m; 0 = none; the scene's min_height_m)
    fill_holes: bool = True              #: fill what a cluster encloses in the image (a plate's flat middle)
    fill_max_behind_m: float = 0.05      #: ... but not a hole this far behind the object around it (m, median
                                         #: depths): the table seen through a kettle's handle lay 0.27 m behind
                                         #: it and became 15 of its 300 points (pour_water s0 demo_000, 320x240)
    skip_border_clusters: bool = True    #: clusters touching the image border are the demonstrator's arms, not objects
    max_depth_m: float = 3.0             #: ignore depth beyond this (m)
    stride: int = 0                      #: pixel stride for clustering (speed); 0 = image width // 320, at least 1
    cluster_eps_m: float = 0.015         #: DBSCAN neighbourhood radius (m)
    cluster_eps_spacing: float = 2.2     #: DBSCAN radius at least this many grid spacings (stride on the table)
    cluster_min_points: int = 4          #: DBSCAN core-point size (after striding)
    min_cluster_pixels: int = 60         #: smaller clusters are noise (full-resolution pixels)
    mask_source: str = "propagate"       #: "propagate" (default: frame-0 clusters, then each object's mask moved by
                                         #: its rigid motion, propagate.py), "cluster" (re-cluster every frame, the
                                         #: old path) or "bundle" (the bundle's masks when sent; for comparison only)
    skin_hue_min_deg: float = 12.0       #: skin: HSV hue from (deg); rendered skin 23.6°, human skin 0–35° (HSV
                                         #: skin-detection literature), narrowed to stay off wood and banana (≥ 33°)
    skin_hue_max_deg: float = 32.0       #: skin: HSV hue up to (deg)
    skin_sat_min: float = 0.22           #: skin: saturation from (rendered 0.38; white/grey objects < 0.2)
    skin_sat_max: float = 0.55           #: skin: saturation up to (brown tray 0.64, orange objects > 0.6)
    skin_val_min: float = 0.25           #: skin: value at least (darker pixels have no reliable hue)
    skin_dilate_px: int = 2              #: grow the skin mask by this (px at 320 px width, scaled with the image)
    skin_object_fraction: float = 0.3    #: an object whose frame-0 pixels are this much skin-coloured keeps them
                                         #: (a wooden spoon): for it only depth tells hand from object
    prop_depth_tol_m: float = 0.012      #: a pixel belongs to a propagated object when its depth is within this of
                                         #: the depth the moved object predicts there (m); a finger on it is nearer
    prop_dilate_px: int = 2              #: the moved object's silhouette is grown by this (px at 320 px width)
    prop_samples: int = 400              #: flow correspondences per object and frame for its rigid motion
    prop_min_matches: int = 12           #: a flow motion needs this many rigid inliers (and a hand this many pixels)
    prop_hand_ring_px: int = 6           #: a hand touches an object: its skin this close to the object's last mask
                                         #: (px at 320 width); the object may move with it
    prop_hand_reach_px: int = 30         #: ... and move like the hand's depth within this of the object (px at 320
                                         #: width; about a hand's length at 0.6 m): ICP of that skin's depth
    prop_hand_icp_iterations: int = 30   #: ... iterations of that ICP from each start; 10 is 20 % faster with
                                         #: the same bench_perception figures but loses an edge of the 640x480
                                         #: main job's graph (docs/performance.md)
    prop_hand_max_points: int = 1500     #: ... on at most this many skin points per frame (evenly subsampled
                                         #: beyond; the ICP's cost grows with them): 500 cut the masks stage by
                                         #: 30 % with the same bench_perception figures but the 640x480 job lost
                                         #: an edge (docs/performance.md)
    prop_fb_px: float = 1.5              #: a flow correspondence must come back within this (px, forward-backward)
    prop_max_speed_m_s: float = 1.5      #: no object point moves faster than this between frames (m/s; hands in
                                         #: tabletop demos stay below 1 m/s)
    prop_still_m: float = 0.0015         #: a frame motion moving no object point farther than this is flow noise (m)
    prop_min_gain_px: int = 12           #: without a prior (no hand holds it, none is clear of it) a motion, and an
                                         #: ICP step of an object no hand holds, must fit this many more pixels than
                                         #: staying put (px² at 320 px width, scaled by area). Measured: a flat mat
                                         #: under a lifted tray (its pixels are table, no evidence) gains 1-9 px from
                                         #: slides of 1.4-11.7 mm (place_serving_tray s0 demo_001/005, 320x240)
    prop_refine_icp: bool = True         #: refine each frame's pose by trimmed ICP of the mask's depth to the object
    prop_icp_iterations: int = 10        #: ... iterations
    prop_recapture_below: float = 0.15   #: an object whose best candidate fits fewer than this share of its
                                         #: predicted silhouette's pixels is lost: its model is registered (trimmed
                                         #: ICP) onto the unexplained depth around it as one more candidate (0 = off;
                                         #: place_spoon_1 s3 demo_002: a visible spoon carried 12 cm off while every
                                         #: candidate scored below 0.1, then left with the hand)
    prop_recapture_radius_m: float = 0.06  #: ... that depth: points within this of the object's last place (m)
    work_width: int = 320                #: propagate the masks at about this image width (an integer reduction of
                                         #: the frames, workres.py; the masks come back at full size; 0 = full
                                         #: resolution): its pixel settings are at 320 px width, where
                                         #: bench_perception measures them. 640x480 place_spoon_1 s0-s2: the same
                                         #: graph counts and lost ends as full resolution, upload -> model 117 s
                                         #: against 162-179 s (docs/performance.md)
    prop_max_model_points: int = 20000   #: object model points kept from frame 0 (subsampled beyond)
    held_prior: bool = True              #: motion priors (held.py): a held object moves with its hand, an untouched
                                         #: one stays put unless a motion beats that by held_prior_margin
    held_contact_m: float = 0.03         #: a hand takes an object when one of its keypoints is this close to the
                                         #: object's points (m; MediaPipe joints lie inside the finger, 1-3 cm
                                         #: from a thin spoon's surface in the held frames of place_spoon_1 s0)
    held_take_speed_m_s: float = 0.2     #: ... while its palm moves slower than this (m/s; a grip closes as the
                                         #: hand slows down, a hand sliding over the object has not grasped it)
    held_release_m: float = 0.05         #: ... and keeps it until all its keypoints are farther than this (m;
                                         #: 2 cm beyond the contact distance: fingers opening do not flicker it)
    held_letting_go_no_prior: bool = True  #: the holder's palm motion is no prior while the hand lets go: no joint
                                         #: within held_contact_m (but within held_release_m, still the holder)
                                         #: and less than held_cover_fraction of the object hidden (place_spoon_1
                                         #: s0 demo_001: the still plate, hidden 0.11, turned 7° with the leaving
                                         #: hand, the prior 12 % below staying put in the depth score, within the
                                         #: margin; a held spoon, 0.31-0.41 hidden, has joints 2.5-3.5 cm away)
    held_keep_lost: bool = True          #: a held object whose holder's keypoints are lost stays held by the skin
                                         #: next to it (its motion the skin's) while skin touches it, hidden or not
                                         #: (place_spoon_1 s1 demo_002: the left hand not found for 27 frames of the
                                         #: transport, the spoon under it left behind once it hid less than
                                         #: held_cover_fraction of its stale silhouette)
    held_cover_fraction: float = 0.3     #: ... and hides at least this share of its predicted silhouette (skin or a
                                         #: nearer surface: a grip covers part of what it holds). place_spoon_1 s0
                                         #: demo_000 (mask pixels while held / before): the held spoon 0.35-0.5
                                         #: hidden, the plate under the right hand 0.1-0.25, whose keypoints move
                                         #: 10 cm while the plate stays: 0.15 let it take the plate (8.9 mm)
    held_prior_margin: float = 0.1       #: another candidate motion must beat the prior's depth score by this share
                                         #: of the object's predicted silhouette pixels (not tuned: 10 % is about
                                         #: the rim a 1 cm slide of a spoon uncovers at 320x240; the one value
                                         #: measured, bench_perception place_spoon_1 s0)
    held_max_slip_m: float = 0.025       #: a held object moves with its hand: a candidate motion that puts it
                                         #: farther than this (mean over its points, m) from where the holder's
                                         #: palm motion puts it is refused (a grip does not slip 2.5 cm in one
                                         #: frame; detected keypoints jitter 0.5-1 cm; no motion stays allowed:
                                         #: the hand lets go). place_spoon_1 s0 demo_005:
                                         #: the spoon's own flow jumped 68 mm in one frame and won the depth score
    held_place_travel_m: float = 0.05    #: a held object is put down (free again, it stays) once it has travelled
                                         #: this far since it was taken (m; a pick-up rests on a support too) ...
    held_support_gap_m: float = 0.01     #: ... its lowest points rest within this of the table or another object
                                         #: (m) ...
    held_leave_speed_m_s: float = 0.05   #: ... and its hand's palm rises faster than this (m/s along the table
                                         #: normal); nothing takes it then (place_spoon_1 s0: the spoon was carried
                                         #: off the plate by the hand that let it go) ...
    held_put_leave_m: float = 0.10       #: ... and it keeps its pose until that hand is seen with all its joints
                                         #: farther than this (m; a hand not found has not left). At 5 cm (the
                                         #: release distance, before) place_spoon_1 s0 demo_002's spoon, let go on
                                         #: the plate, was turned 12° by the skin of the leaving hand 4.5-7 cm away
    held_hand_icp: bool = True           #: a held object's palm motion is refined by ICP of the holding hand's skin
                                         #: surface at the anchor frame onto the skin at t (keypoints drift by 2-3 cm
                                         #: in a transport; the dense hand depth does not)
    held_hand_reach_m: float = 0.05      #: ... the hand's surface: skin within this of its joints (m; not the arm)
    held_hand_icp_gain: float = 0.3      #: ... kept when it lowers the trimmed residual by this share (not tuned)
    held_icp_min_visible: float = 0.3    #: a held object's pose is refined by ICP only when this share of its
                                         #: predicted silhouette is seen in its mask (less: the hand's motion rules;
                                         #: not tuned, the held spoon shows 0.5-0.65 of itself, demo_000 s0)
    sam_checkpoint: str = ""             #: path of a Segment Anything checkpoint; empty = depth clustering
    sam_model_type: str = "vit_b"        #: SAM backbone of that checkpoint (vit_b, vit_l, vit_h)


@dataclass
class FlowSettings:
    """Dense optical flow tracking of candidate points in the image."""

    backend: str = "dis"                 #: "dis" (OpenCV DIS, medium preset) or "raft" (needs raft_weights)
    dis_finest_scale: int = -1           #: DIS finest pyramid level: -1 = auto (preset's 1 from 400 px width, else 0)
    raft_weights: str = ""               #: path of torchvision RAFT weights (.pth); empty = RAFT unavailable
    raft_small: bool = True              #: weights are for raft_small (else raft_large)
    fb_max_px: float = 1.5               #: forward-backward consistency: max round-trip error (px)
    mask_dilate_px: int = 2              #: a point stays valid while inside the object's mask grown by this (px)
    follow_when_lost: bool = True        #: a lost point moves with its object's 2-D motion (else it stays frozen)
    reacquire: bool = True               #: a lost point whose own flow passes the checks again becomes valid again
    reacquire_px: float = 1.5            #: ... when its own flow agrees with its object's motion within this (px)


@dataclass
class LiftSettings:
    """Pixels to 3-D, outlier removal, smoothing."""

    depth_window: int = 2                #: half-size of the depth window (median over (2k+1)² pixels)
    min_depth_m: float = 0.05            #: depth below this is missing
    lof_neighbors: int = 20              #: local outlier factor: neighbours
    lof_threshold: float = 2.0           #: a point is an outlier when its LOF score exceeds this
    savgol_window_s: float = 1.0         #: Savitzky–Golay window over time (s; the paper's 15 frames at 15 fps)
    savgol_order: int = 2                #: Savitzky–Golay polynomial order (paper: 2)
    min_valid_fraction: float = 0.2      #: need this fraction of valid points to estimate an object's rigid motion
    icp_iterations: int = 30             #: too few valid points: rigid motion by ICP of the points to the masked depth
    icp_trim: float = 0.7                #: ICP keeps this fraction of closest pairs (partial views, occluders)
    icp_min_points: int = 20             #: ICP needs this many masked depth pixels in the frame
    icp_min_seen: float = 0.2            #: ... and at least this fraction of the pixels seen in frame 0 (else: hold)
    icp_still_m: float = 0.002           #: an ICP motion moving no point farther than this is noise: hold (m)
    rigid_replace: bool = True           #: objects are rigid: every point follows the object's robust rigid motion
    rigid_inlier_m: float = 0.01         #: a point farther than this from the rigid motion is an outlier (m)
    fuse_margin: float = 0.1             #: the propagated mask's pose replaces the tracked points' motion in a frame
                                         #: when it fits the depth better by this fraction of the points
    fuse_prior: bool = True              #: where the mask propagation's prior ruled an object's pose (held by a
                                         #: hand's keypoints, or still: bikvil_tracking.held), the pose replaces the
                                         #: tracked points (place_spoon_1 s0 demo_000: held pose 0-6 mm, points
                                         #: up to 21 mm, bench_perception)
    rigid_ransac_trials: int = 64        #: RANSAC point triples per frame for the rigid motion (0 = plain Kabsch)


@dataclass
class DonSettings:
    """Dense Object Nets: descriptors and candidate points."""

    n_points: int = 300                  #: candidate points per object (paper: P = 300)
    seed: int = 0                        #: seed of candidate point sampling in the first demo
    checkpoint_dir: str = ""             #: where <category>.pt live; empty = BIKVIL_DATA_DIR/don
    min_mask_pixels: int = 30            #: an object mask smaller than this in frame 0 is an error
    max_match_distance: float = 1.0      #: a descriptor match farther than this (descriptor units) is invalid
    geometric_fallback: bool = True      #: no DON model: later demos find the first demo's points by ICP on depth
    fallback_max_m: float = 0.01         #: ... a point farther than this from the seen surface is not found (m)
    fallback_scale_range: float = 0.0    #: ... scaled to this demo's instance first (footprint widths, height;
                                         #: clipped to 1 ± this; 0 = rigid, the default): the synthetic plates of
                                         #: one seed differ by up to 31 % in size, rigidly moved points cover a
                                         #: larger one's core. 0.3 measured: bench_perception graph counts the same,
                                         #: the 640x480 main job lost spoon->plate as well (docs/tracking.md)
    fallback_scale_dead_band: float = 0.1  #: ... but not while the footprint ratio is within 1 ± this (partial
                                         #: views: a cup hiding part of a plate's rim changed it by 8.7 % in the
                                         #: two-box test of tests/tracking/test_pipeline.py)
    fallback_axis_ratio: float = 1.3     #: ... an object whose footprint's largest width is this many times its
                                         #: median width (a kettle's spout–handle line) is turned on the table to
                                         #: align that axis before ICP; 0 = never (see register.py)


@dataclass
class TrackingSettings:
    """All settings of the tracking service."""

    masks: MaskSettings = field(default_factory=MaskSettings)
    flow: FlowSettings = field(default_factory=FlowSettings)
    lift: LiftSettings = field(default_factory=LiftSettings)
    don: DonSettings = field(default_factory=DonSettings)
    share_by: str = "demo"               #: work sharing key among replicas: "demo" or "task"
    workers: int = 2                     #: demos tracked side by side in one replica (threads; a task's first
                                         #: demo alone, it fixes the canonical points). Two threads tracked two
                                         #: 320x240 demos 1.63x faster than one on 2 cores (measured)
    max_frames: int = 5000               #: refuse demos with more frames (memory)
    assembly_timeout_s: float = 900.0    #: drop a demo whose frames stop arriving for this long (s)
    progress_every: int = 10             #: publish flow progress every this many frames
    hands_wait_s: float = 120.0          #: a demo whose frames are complete waits this long for its hand keypoints
                                         #: (handpose's HandTracks, the held-object prior), then is tracked without
                                         #: them (s; 0 = never wait). Handpose starts on the same complete frames
                                         #: and runs MediaPipe per frame: a few frames/s on a loaded CPU, so a
                                         #: 300-frame demo needs 1-2 min; beyond that handpose is down or behind

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> "TrackingSettings":
        """Defaults overridden by ``BIKVIL_TRACKING_<FIELD>`` (a field of any group, upper case, when its name is
        unique; ``BIKVIL_TRACKING_<GROUP>_<FIELD>`` always) or a settings file (``BIKVIL_TRACKING_SETTINGS``)."""
        s = settings.load(cls, "tracking", env)
        if s.workers < 1:
            raise ValueError(f"BIKVIL_TRACKING_WORKERS must be at least 1, not {s.workers}")
        if s.share_by not in ("demo", "task"):
            raise ValueError(f"BIKVIL_TRACKING_SHARE_BY must be demo or task, not {s.share_by!r}")
        if s.masks.mask_source not in ("propagate", "cluster", "bundle"):
            raise ValueError(f"BIKVIL_TRACKING_MASK_SOURCE must be propagate, cluster or bundle, "
                             f"not {s.masks.mask_source!r}")
        if s.flow.backend not in ("dis", "raft"):
            raise ValueError(f"BIKVIL_TRACKING_BACKEND must be dis or raft, not {s.flow.backend!r}")
        m = s.masks
        for name, ok, rule in (("work_width", m.work_width >= 0, "at least 0 (0 = full resolution)"),
                               ("prop_icp_iterations", m.prop_icp_iterations >= 1, "at least 1"),
                               ("prop_hand_icp_iterations", m.prop_hand_icp_iterations >= 1, "at least 1"),
                               ("prop_hand_max_points", m.prop_hand_max_points >= 3, "at least 3"),
                               ("prop_recapture_below", 0.0 <= m.prop_recapture_below <= 1.0, "within 0..1"),
                               ("prop_recapture_radius_m", m.prop_recapture_radius_m > 0.0, "above 0")):
            if not ok:
                raise ValueError(f"BIKVIL_TRACKING_{name.upper()} must be {rule}, not {getattr(m, name)}")
        return s
