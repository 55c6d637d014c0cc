"""``bikvil control ...`` against a controller service over a real router."""
import json
import subprocess
import sys

import msgspec
import pytest
import typer
from typer.testing import CliRunner

import handmade as hm
from bikvil_controller.cli import register
from bikvil_shared import topics
from helpers import wait_queryable

ROBOT = "armar6c"


@pytest.fixture
def app():
    a = typer.Typer()
    register(a)

    @a.command("noop")
    def noop():
        pass
    return a


@pytest.fixture
def service(bus_env):
    # a lenient watchdog: this test is about the CLI (test_service checks the default 0.08 s watchdog)
    p = subprocess.Popen([sys.executable, "-m", "bikvil_controller", "--robot", ROBOT, "--heartbeat-timeout", "0.5"],
                         env=bus_env)
    yield p
    p.terminate()
    p.wait(10)


def test_control_commands(app, service, bus_env, make_bus, tmp_path):
    run = CliRunner()
    env = {k: bus_env[k] for k in ("BIKVIL_ZENOH_CONNECT", "BIKVIL_ZENOH_MODE")}
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    mfile, sfile = tmp_path / "model.json", tmp_path / "scene.json"
    mfile.write_bytes(msgspec.json.encode(model))
    sfile.write_bytes(msgspec.json.encode(hm.scene_of(world)))
    (tmp_path / "bad.json").write_text("{not json")

    def call(*args, operator="alice"):
        return run.invoke(app, ["control", "--operator", operator, *args, "--robot", ROBOT], env=env)

    # the service is up once its command queryable is known on the bus
    assert wait_queryable(make_bus("probe"), str(topics.CONTROLLER_CMD.key(robot=ROBOT, operator="alice")), 60)
    r = call("status")
    assert r.exit_code == 0 and json.loads(r.stdout)["state"] == "idle", r.output
    r = call("start")
    assert r.exit_code == 1 and "refused (no_model)" in r.output
    r = call("status", operator="no/slash")
    assert r.exit_code == 2 and "operator name" in r.output
    r = call("load", "--file", str(tmp_path / "bad.json"))
    assert r.exit_code != 0 and "bad.json" in r.output and "Traceback" not in r.output
    assert call("load", "--file", str(mfile)).exit_code == 0
    r = call("scene", "--file", str(sfile))
    assert r.exit_code == 0, (r.output, r.stderr, repr(r.exception))
    r = call("start", "--timeout", "60")
    assert r.exit_code == 0 and r.output.strip().splitlines()[-1].startswith("done:"), r.output
    assert json.loads(call("status").stdout)["state"] == "done"
    assert json.loads(call("status").stdout)["operator"] == "alice"   # from the key the CLI sent on
    r = call("estop", operator="bob")
    assert r.exit_code == 0 and "emergency stop by bob" in r.output
    r = call("scene", "--file", str(sfile))
    assert r.exit_code == 1 and "refused (estopped)" in r.output
    r = call("reset")
    assert r.exit_code == 0 and "reset by alice" in r.output


def test_object_specs():
    from bikvil_controller.cli import parse_object
    o = parse_object("cup:cup:0.1,0.2,0,90:3")
    assert o.instance_seed == 3 and o.pose[3] == pytest.approx(0.1) and o.pose[1] == pytest.approx(-1.0)
    with pytest.raises(typer.BadParameter, match="name:category"):
        parse_object("cup:0.1,0.2,0")
