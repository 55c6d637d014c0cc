"""The live Foxglove bridge over a real router and a real controller, seen by a WebSocket client speaking
``foxglove.websocket.v1`` (offered under both its names, ``foxglove.sdk.v1`` and ``foxglove.websocket.v1``):
channels advertised with the export's schemas, a subscription receives a scene update with the scene's objects and
keypoints, the robot description and its transforms, camera frames; meshes are served as assets; a recording of
the same bus exported by `bikvil export-foxglove` has the same channels and schemas."""
from __future__ import annotations

import asyncio
import importlib.util
import json
import struct
import subprocess
import threading
import sys
from pathlib import Path

import pytest
from helpers import free_port, wait_for, wait_port, wait_queryable, wait_subscribed

from bikvil_proto import Ack
from bikvil_proto.controller import Command, ControllerState
from bikvil_proto.model import TaskModelUpdate
from bikvil_ingest.console.hub import controller_key
from bikvil_shared import topics

ROBOT = "armar6fox"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
HERE = Path(__file__).resolve().parent


def _handmade():
    spec = importlib.util.spec_from_file_location("handmade_fox", HERE.parent / "controller" / "handmade.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def live(bus_env, tmp_path):
    port = free_port()
    env = dict(bus_env, BIKVIL_CONSOLE_FOXGLOVE_PORT=str(port), BIKVIL_CONSOLE_FOXGLOVE_HOST="127.0.0.1")
    logs = [open(tmp_path / n, "wb") for n in ("bridge.log", "controller.log", "recorder.log")]
    procs = [subprocess.Popen([sys.executable, "-m", "bikvil_ingest.console.foxglove_live"], env=env,
                              stdout=logs[0], stderr=subprocess.STDOUT),
             subprocess.Popen([sys.executable, "-m", "bikvil_controller", "--robot", ROBOT,
                               "--heartbeat-timeout", "0.5"], env=env, stdout=logs[1], stderr=subprocess.STDOUT),
             subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", str(tmp_path / "rec")], env=env,
                              stdout=logs[2], stderr=subprocess.STDOUT)]

    def stop_recorder():
        procs[2].terminate()
        procs[2].wait(30)
        return tmp_path / "rec"

    try:
        wait_port(port, 60)
        yield port, stop_recorder
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(15)


async def _session(port: int, bus, model, scene):
    import websockets

    state_key = str(topics.CONTROLLER_STATE.key(robot=ROBOT))
    frames_key = str(topics.DEMO_FRAMES.key(task=model.task, demo="d1"))
    want = {f"{state_key}/entities", f"{state_key}/robot_description", f"{state_key}/tf", state_key,
            f"{topics.TASK_MODEL.key(task=model.task)}/graph", f"{frames_key}/rgb"}
    # the foxglove.websocket.v1 protocol; foxglove-sdk ≥ 0.2x names it "foxglove.sdk.v1" (the same messages)
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo" and "assets" in info.get("capabilities", []), info
        # the bus side: a model published, loaded, a scene set → the controller publishes the scene and its states
        bus.put(topics.TASK_MODEL.key(task=model.task), TaskModelUpdate(model=model, revision=1))
        op = lambda **kw: bus.request(controller_key(topics.CONTROLLER_CMD, ROBOT, "t"), Command(**kw),  # noqa
                                      timeout=10)
        assert isinstance(op(op="load", model=model), Ack)
        assert isinstance(op(op="set_scene", scene=scene), Ack)
        stop = threading.Event()
        frames_pub = asyncio.get_running_loop().run_in_executor(None, _frames, bus, frames_key, stop)

        channels: dict[str, dict] = {}
        got: dict[str, dict] = {}
        subscribed: dict[int, str] = {}
        statuses: list[str] = []        # the server's status messages (a refused subscription is one)
        entities = None
        asset = None
        await ws.send(json.dumps({"op": "fetchAsset", "requestId": 7,
                                  "uri": "package://armar/description/meshes/armar6/collision/torso.stl"}))
        try:
            loop = asyncio.get_running_loop()
            end = loop.time() + 120
            while entities is None or asset is None or not want <= set(got):
                assert loop.time() < end, (f"after 120 s: entities {entities is not None}, asset {asset is not None}, "
                                           f"missing {want - set(got)}, advertised {sorted(channels)}, "
                                           f"statuses {statuses}")
                raw = await asyncio.wait_for(ws.recv(), timeout=60)
                if isinstance(raw, str):
                    m = json.loads(raw)
                    if m["op"] == "advertise":
                        for c in m["channels"]:
                            channels[c["topic"]] = c
                            if c["topic"] in want and c["id"] not in subscribed:
                                subscribed[c["id"]] = c["topic"]
                                await ws.send(json.dumps({"op": "subscribe",
                                                          "subscriptions": [{"id": c["id"], "channelId": c["id"]}]}))
                    elif m["op"] == "status":
                        statuses.append(m["message"])
                    continue
                if raw[0] == 0x01:      # messageData: subscription id u32, log time u64, payload
                    sub, = struct.unpack_from("<I", raw, 1)
                    topic = subscribed[sub]
                    got[topic] = json.loads(raw[13:])
                    if topic.endswith("/entities") and \
                            any(e["id"].startswith("object/") for e in got[topic]["entities"]):
                        entities = got[topic]
                elif raw[0] == 0x04:    # fetchAsset response: request id u32, status u8, error length u32, error, data
                    req, status, elen = struct.unpack_from("<IBI", raw, 1)
                    asset = (req, status, raw[10 + elen:])
        finally:
            stop.set()
            await frames_pub
        return channels, got, entities, asset


def _frames(bus, key: str, stop) -> None:
    """Camera frames on the bus (a stream, 10 per s) until ``stop`` is set."""
    import cv2
    import numpy as np
    from bikvil_proto.perception import CameraInfo, FrameBatch
    img = cv2.imencode(".png", np.full((8, 8, 3), 200, np.uint8))[1].tobytes()
    fb = FrameBatch(task=topics.DEMO_FRAMES.parse(key)["task"], demo="d1", first=0, total=1, fps=30, objects=["cup"],
                    camera=CameraInfo(width=8, height=8, fx=1, fy=1, cx=4, cy=4), rgb=[img], depth=[img])
    while not stop.wait(0.1):
        bus.put(key, fb)


def test_bridge_publishes_scene_entities_transforms_and_description(live, make_bus):
    port, stop_recorder = live
    hm = _handmade()
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    scene = hm.scene_of(world)
    bus = make_bus("foxtest")
    assert wait_for(lambda: bus.alive("recorder", timeout=0.5), timeout=60), "no recorder"
    assert wait_queryable(bus, str(controller_key(topics.CONTROLLER_CMD, ROBOT, "t")), 60), "no controller"
    assert wait_subscribed(bus, str(topics.TASK_MODEL.key(task=model.task)), 60), "the bridge does not listen"
    channels, got, entities, asset = asyncio.run(_session(port, bus, model, scene))

    state_key = str(topics.CONTROLLER_STATE.key(robot=ROBOT))
    # the same schemas as `bikvil export-foxglove`; the raw state as JSON
    assert channels[state_key]["schemaName"] == ControllerState.__struct_config__.tag
    assert got[state_key]["robot"] == ROBOT
    assert channels[state_key]["encoding"] == "json" and channels[state_key]["schemaEncoding"] == "jsonschema"
    assert channels[f"{state_key}/entities"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels[f"{state_key}/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert channels[f"{state_key}/robot_description"]["schemaName"] == "std_msgs/String"
    # the scene's objects with all their keypoints, and the TCPs
    by_id = {e["id"]: e for e in entities["entities"]}
    for o in scene.objects:
        assert len(by_id[f"object/{o.name}"]["spheres"]) == o.points.to_numpy().shape[0]
    assert len(by_id["tcp"]["spheres"]) == 2
    assert by_id["constraints"]["lines"], "the p2p constraint is not drawn"
    # transforms of every URDF joint and the objects; the description is the URDF
    tf = {t["child_frame_id"]: t for t in got[f"{state_key}/tf"]["transforms"]}
    assert {"arm_t8_r0", "arm_t8_r1", "torso", "object/cube", "object/plate"} <= set(tf)
    assert got[f"{state_key}/robot_description"]["data"].lstrip().startswith(("<?xml", "<robot"))
    graph = got[f"{topics.TASK_MODEL.key(task=model.task)}/graph"]
    assert {n["name"] for n in graph["nodes"]} == {"plate", "cube", "left_hand"}
    # camera frames as compressed images
    image = got[f"{topics.DEMO_FRAMES.key(task=model.task, demo='d1')}/rgb"]
    assert image["format"] == "png" and image["frame_id"] == "d1/camera" and image["data"]
    assert channels[f"{topics.DEMO_FRAMES.key(task=model.task, demo='d1')}/rgb"]["schemaName"] == \
        "foxglove.CompressedImage"
    # meshes reach the client as assets
    req, status, data = asset
    assert (req, status) == (7, 0) and len(data) > 1000

    # a recording of the same bus exported for Foxglove has the same channels with the same schemas
    from mcap.reader import make_reader
    from bikvil_recorder.foxglove import export
    rec = stop_recorder()
    out = rec.parent / "fox.mcap"
    assert export(rec, out) > 0
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    exported = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic in got:
        live_ch = channels[topic]
        assert topic in exported, f"{topic} is live but not in the export"
        assert exported[topic].name == live_ch["schemaName"]
        assert json.loads(exported[topic].data) == json.loads(live_ch["schema"])


def test_a_client_subscribing_on_advertise_gets_every_channel():
    """foxglove-sdk refuses a subscription that reaches it right after a channel's advertise (the race described in
    bikvil_ingest.console.foxglove_live); the bridge advertises such a channel again, so a client that subscribes to
    every channel the moment it is advertised receives messages on all of them. 100 channels opened one after
    another while the client is connected, then logged every 0.1 s."""
    import time
    import foxglove
    from bikvil_ingest.console.foxglove_live import Bridge, serve
    from bikvil_ingest.console.settings import ConsoleSettings
    from bikvil_shared.foxglove import Out

    s = ConsoleSettings(foxglove_host="127.0.0.1", foxglove_port=free_port())
    bridge = Bridge(None, s, foxglove.Context())
    stop_server = serve(bridge, s)
    names = [f"bikvil/test/race/{i}" for i in range(100)]
    go, stop = threading.Event(), threading.Event()

    def publish() -> None:
        go.wait(30)
        for n in names:
            bridge.log(Out(n, "bikvil.Test", {"type": "object"}, b"{}", time.time_ns()))
            time.sleep(0.002)
        while not stop.wait(0.1):
            for n in names:
                bridge.log(Out(n, "bikvil.Test", {"type": "object"}, b"{}", time.time_ns()))

    async def client() -> tuple[set[str], list[str]]:
        import websockets
        async with websockets.connect(f"ws://127.0.0.1:{s.foxglove_port}", subprotocols=SUBPROTOCOLS) as ws:
            assert json.loads(await ws.recv())["op"] == "serverInfo"
            go.set()
            subscribed: dict[int, str] = {}
            got: set[str] = set()
            statuses: list[str] = []
            loop = asyncio.get_running_loop()
            end = loop.time() + 120
            while got != set(names) and loop.time() < end:
                raw = await asyncio.wait_for(ws.recv(), timeout=60)
                if isinstance(raw, str):
                    m = json.loads(raw)
                    if m["op"] == "advertise":
                        for c in m["channels"]:
                            subscribed[c["id"]] = c["topic"]
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": c["id"], "channelId": c["id"]}]}))
                    elif m["op"] == "status":
                        statuses.append(m["message"])
                elif raw[0] == 0x01:
                    got.add(subscribed[struct.unpack_from("<I", raw, 1)[0]])
            return got, statuses

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    try:
        got, statuses = asyncio.run(client())
    finally:
        stop.set()
        t.join(30)
        stop_server()
    refused = [m for m in statuses if "Unknown channel" in m]
    assert got == set(names), (f"{len(set(names) - got)} channels never received; {len(refused)} subscriptions "
                               f"refused, {bridge.readvertised} channels advertised again")
    # every refused subscription was answered by advertising its channel again
    assert bridge.readvertised >= len(refused)
