"""Hand models: MANO joint order and proportions, postures, placement, the mesh, and MediaPipe detection."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bikvil_synth import hands as H

ROOT = Path(__file__).resolve().parents[2]
HANDPOSE_PY = ROOT / ".venv-handpose" / "bin" / "python"


def test_joint_order_and_adult_proportions():
    J = H.joints_local("right_hand", 0.0)
    assert J.shape == (21, 3) and np.all(J[0] == 0)
    fingers = [J[1:5], J[5:9], J[9:13], J[13:17], J[17:21]]
    lengths = [np.linalg.norm(np.diff(np.vstack([J[0], f]), axis=0), axis=1).sum() for f in fingers]
    assert 0.17 < lengths[2] < 0.2, "wrist to middle fingertip of an adult hand"
    assert lengths[2] > lengths[1] > lengths[4] and lengths[3] > lengths[4]
    # MCPs in a row across the palm from the index (thumb side, +y for the right hand) to the pinky
    assert J[5, 1] > J[9, 1] > J[13, 1] > J[17, 1]
    assert J[1, 1] > 0 and J[4, 1] > J[5, 1], "the right thumb is on +y"
    assert 0.08 < np.linalg.norm(J[9]) < 0.1, "keypoint 9 (middle MCP) about 9 cm from the wrist"


def test_left_hand_mirrors_the_right():
    R, L = H.joints_local("right_hand", 0.4), H.joints_local("left_hand", 0.4)
    np.testing.assert_allclose(L, R * [1, -1, 1])


def test_grasp_closes_the_fingers_towards_the_palm():
    o, g = H.joints_local("right_hand", 0.0), H.joints_local("right_hand", 1.0)
    for tip in (8, 12, 16, 20):
        assert np.linalg.norm(g[tip] - g[0]) < np.linalg.norm(o[tip] - o[0]) - 0.03
        assert g[tip, 2] < o[tip, 2], "fingers curl to the palm side (−z)"
    # the thumb tip comes near the fingers (opposition)
    assert np.linalg.norm(g[4] - g[8]) < np.linalg.norm(o[4] - o[8])


def test_placement_by_a_wrist_pose_and_grasp_point():
    R = H.hand_frame(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    W = H.wrist_for_grasp("left_hand", R, np.array([0.1, 0.2, 0.05]))
    np.testing.assert_allclose(W[:3, :3] @ H.grasp_point("left_hand") + W[:3, 3], [0.1, 0.2, 0.05])
    J = H.place("left_hand", W, 0.5)
    np.testing.assert_allclose(J[0], W[:3, 3])
    assert J[9, 1] > J[0, 1], "fingers point along +y"
    with pytest.raises(ValueError, match="unknown hand"):
        H.joints_local("third_hand", 0.5)


def test_hand_mesh_is_a_valid_skin_coloured_mesh():
    J = H.place("right_hand", np.eye(4), 0.3)
    V, F, C = H.hand_mesh(J)
    assert V.shape[1] == 3 and F.max() < len(V) and F.min() >= 0 and F.dtype == np.int32
    assert C.shape == V.shape and np.allclose(C, H.SKIN)
    # the mesh covers every joint (each joint lies inside or on the mesh's bounding box, padded)
    assert np.all(J >= V.min(0) - 1e-3) and np.all(J <= V.max(0) + 1e-3)
    V2, F2, _ = H.hand_mesh(np.full((21, 3), np.nan))
    assert len(V2) == 0 and len(F2) == 0
    with pytest.raises(ValueError, match=r"\(21, 3\)"):
        H.hand_mesh(np.zeros((20, 3)))


MP_SCRIPT = r"""
import json, sys, numpy as np, cv2
import mediapipe as mp
img = cv2.imread(sys.argv[1])[:, :, ::-1]
r = mp.solutions.hands.Hands(static_image_mode=True, max_num_hands=2, min_detection_confidence=0.3).process(
    np.ascontiguousarray(img))
h, w = img.shape[:2]
print(json.dumps([[[l.x * w, l.y * h] for l in lm.landmark] for lm in (r.multi_hand_landmarks or [])]))
"""


@pytest.mark.skipif(not HANDPOSE_PY.exists(), reason="needs the handpose environment (.venv-handpose, mediapipe)")
def test_mediapipe_detects_our_rendered_hands(tmp_path):
    """Render the first frames of a demo (hands open, reaching) and run MediaPipe Hands on them."""
    import bikvil_synth.render as render
    from PIL import Image

    from bikvil_synth import world
    from bikvil_synth.truth import to_camera

    sd = world.generate_one("place_spoon_1", 0, seed=0)
    frames = [0, 8]
    sd.poses = {k: v[frames] for k, v in sd.poses.items()}
    sd.hands = {k: v[frames] for k, v in sd.hands.items()}
    sd.segment = (0, len(frames))
    found = 0
    for k, fr in enumerate(render.render_demo(sd, 640, 480, with_flow=False)):
        path = tmp_path / f"f{k}.png"
        Image.fromarray(fr.rgb).save(path)
        out = subprocess.run([str(HANDPOSE_PY), "-c", MP_SCRIPT, str(path)], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        dets = [np.array(d) for d in json.loads(out.stdout.strip().splitlines()[-1])]
        for h, J in sd.hands.items():
            x = to_camera(sd, J[k]) @ sd.camera.K.T
            uv = x[:, :2] / x[:, 2:]
            if dets and min(np.linalg.norm(d - uv, axis=1).mean() for d in dets) < 20:
                found += 1
    assert found >= 3, f"MediaPipe found {found} of 4 hands within 20 px"
