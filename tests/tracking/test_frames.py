"""Frames from the bus: decoding, assembling, and clear errors for bad frames."""
import cv2
import numpy as np
import pytest

from bikvil_proto.perception import CameraInfo
from bikvil_shared.frames import FrameAssembler
from bikvil_tracking.frames import FrameError, check_frames, decode_batch, demo_frames, encode_frames
from scene import two_box_demo


@pytest.fixture(scope="module")
def demo():
    return two_box_demo(T=5, W=64, H=48)[0]


def test_round_trip_in_any_batch_order(demo):
    b1, b2 = encode_frames(demo, 3, 2), encode_frames(demo, 0, 3)
    asm = FrameAssembler()
    assert not asm.add(b1).complete
    buf = asm.add(b2)
    assert buf.complete
    f = demo_frames(buf)
    np.testing.assert_array_equal(f.rgb, demo.rgb)
    np.testing.assert_allclose(f.depth, demo.depth, atol=0.0005)
    np.testing.assert_array_equal(f.masks, demo.masks)
    assert f.objects == demo.objects and f.categories == demo.categories


def test_wrong_image_size_is_named(demo):
    b = encode_frames(demo, 0, 2)
    small = cv2.imencode(".png", np.zeros((10, 12, 3), np.uint8))[1].tobytes()
    b.rgb[1] = small
    with pytest.raises(FrameError, match=r"demo t/d0 frame 1: rgb is 12x10 but the camera says 64x48"):
        decode_batch(b)


def test_depth_must_be_16_bit(demo):
    b = encode_frames(demo, 0, 1)
    b.depth[0] = cv2.imencode(".png", np.zeros((48, 64), np.uint8))[1].tobytes()
    with pytest.raises(FrameError, match="frame 0: depth must be a 16-bit"):
        decode_batch(b)


def test_undecodable_and_missing_images(demo):
    b = encode_frames(demo, 0, 2)
    b.rgb[0] = b"not a png"
    with pytest.raises(FrameError, match="frame 0: rgb is not a decodable"):
        decode_batch(b)
    b = encode_frames(demo, 0, 2)
    b.depth = b.depth[:1]
    with pytest.raises(FrameError, match="2 rgb images but 1 depth"):
        decode_batch(b)


def test_batch_outside_the_demo_and_disagreeing_batches(demo):
    b = encode_frames(demo, 3, 2)
    b.total = 4
    with pytest.raises(FrameError, match="outside 0..3"):
        decode_batch(b)
    asm = FrameAssembler()
    asm.add(encode_frames(demo, 0, 2))
    other = encode_frames(demo, 2, 3)
    other.camera = CameraInfo(width=64, height=48, fx=1, fy=1, cx=0, cy=0)
    buf = asm.add(other)                        # the demo was re-sent with another camera: it starts over
    assert not buf.complete and buf.restarts == 1 and sorted(buf.rgb) == [2, 3, 4]
    with pytest.raises(FrameError, match="more than the limit"):
        FrameAssembler(max_frames=3).add(encode_frames(demo, 0, 2))


def test_empty_depth_is_a_clear_error(demo):
    import dataclasses
    bad = dataclasses.replace(demo, depth=demo.depth.copy())
    bad.depth[2] = 0
    with pytest.raises(FrameError, match="demo t/d0 frame 2: depth is empty"):
        check_frames(bad)
    bad = dataclasses.replace(demo, masks=demo.masks * 0 + 3)
    with pytest.raises(FrameError, match="mask id 3 but only 2 objects"):
        check_frames(bad)
