"""``bikvil control [--operator NAME] load|scene|start|pause|resume|stop|estop|reset|status`` — remote operation
of the controller.

Commands go to ``bikvil/controller/<robot>/cmd/<operator>`` and heartbeats to ``…/heartbeat/<operator>``: the
operator name is part of the key, and on a secured bus the router lets a certificate use only its own common
name there. ``start`` and ``resume`` keep a heartbeat going while they watch the state stream (the controller
halts the arms when it stops); Ctrl-C pauses the controller. ``reset`` releases a latched emergency stop. All
of it through :class:`bikvil_shared.controller_client.ControllerClient`, which the main job uses too.
"""
from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any, Optional

import msgspec
import numpy as np
import typer

from bikvil_proto import Ack, ErrorReply, NDArray
from bikvil_proto.controller import ControllerState, Scene, SceneObject
from bikvil_proto.model import TaskModel

#: JSON fields of a task model holding arrays (nested lists in the learner's JSON form)
_ARRAYS = ("local_coords", "weights", "hand_points")


def _arrays(x: Any, key: str = "") -> Any:
    if isinstance(x, dict):
        if x.get("type") == "ndarray.v1":
            return x
        if key == "canonical":
            return {k: _arrays(v, "local_coords") for k, v in x.items()}
        return {k: _arrays(v, k) for k, v in x.items()}
    if key in _ARRAYS and isinstance(x, list):
        a = np.asarray(x, dtype=np.float64)
        return msgspec.to_builtins(NDArray.from_numpy(a))
    if isinstance(x, list):
        return [_arrays(v) for v in x]
    return x


def read_model(path: Path) -> TaskModel:
    """A TaskModel from a JSON file (msgspec JSON or the learner's JSON with nested-list arrays)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise typer.BadParameter(f"{path}: {e}") from None
    if isinstance(data, dict) and "model" in data and "revision" in data:
        data = data["model"]
    if isinstance(data, dict):
        data.setdefault("type", TaskModel.__struct_config__.tag)
    try:
        return msgspec.json.decode(json.dumps(_arrays(data)).encode(), type=TaskModel)
    except (msgspec.ValidationError, msgspec.DecodeError, ValueError, TypeError) as e:
        raise typer.BadParameter(f"{path}: not a task model: {e}") from None


def parse_object(spec: str) -> SceneObject:
    """``name:category:x,y,z[,yaw_deg]:seed`` → a synthetic scene object (world frame, table top z = 0)."""
    parts = spec.split(":")
    if len(parts) != 4:
        raise typer.BadParameter(f"object {spec!r}: expected name:category:x,y,z[,yaw_deg]:seed")
    name, cat, xyz, seed = parts
    try:
        v = [float(t) for t in xyz.split(",")]
        seed_i = int(seed)
    except ValueError:
        raise typer.BadParameter(f"object {spec!r}: position and seed must be numbers") from None
    if len(v) not in (3, 4):
        raise typer.BadParameter(f"object {spec!r}: position needs x,y,z or x,y,z,yaw_deg")
    yaw = np.radians(v[3]) if len(v) == 4 else 0.0
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = v[:3]
    return SceneObject(name=name, category=cat, pose=T.ravel().tolist(), instance_seed=seed_i)


def register(app: typer.Typer) -> None:
    ctl = typer.Typer(help="Remote-operate the Bi-KAC controller (bikvil/controller/<robot>/...).",
                      no_args_is_help=True)
    app.add_typer(ctl, name="control")
    who = {"operator": "operator"}

    @ctl.callback()
    def options(operator: str = typer.Option(
            "operator", envvar="BIKVIL_OPERATOR",
            help="your operator name: the common name of your certificate (the router refuses another)")):
        """Remote-operate the Bi-KAC controller."""
        from bikvil_shared import topics
        try:
            who["operator"] = topics.check_name("operator", operator)
        except ValueError as e:
            raise typer.BadParameter(str(e)) from None

    def bus():
        from bikvil_shared.bus import Bus
        return Bus("operator", announce=False)

    @contextlib.contextmanager
    def client(robot: str):
        """A ControllerClient as this operator; a refusal or no answer ends the command with its reason."""
        from bikvil_shared import topics
        from bikvil_shared.controller_client import ControllerClient, ControllerRefused
        try:
            topics.check_name("robot", robot)
        except ValueError as e:
            raise typer.BadParameter(str(e)) from None
        with bus() as b:
            try:
                yield ControllerClient(b, robot, who["operator"])
            except ControllerRefused as e:
                typer.echo(f"refused ({e.code}): {e.message}", err=True)
                raise typer.Exit(1) from None
            except TimeoutError as e:
                typer.echo(f"error: {e}", err=True)
                raise typer.Exit(2) from None

    def send(op: str, robot: str, **kw) -> Ack:
        with client(robot) as c:
            return c.command(op, timeout=30.0 if op in ("load", "set_scene") else 10.0, **kw)

    @ctl.command("load")
    def load(task: Optional[str] = typer.Option(None, help="fetch this task's model from the bus"),
             file: Optional[Path] = typer.Option(None, help="a task model JSON file"),
             robot: str = typer.Option("armar6")):
        """Load a task model (by task name from the learner, or from a file)."""
        if (task is None) == (file is None):
            raise typer.BadParameter("give exactly one of --task or --file")
        r = send("load", robot, task=task or "", model=read_model(file) if file else None)
        typer.echo(r.message)

    @ctl.command("scene")
    def scene(file: Optional[Path] = typer.Option(None, help="a Scene JSON file (controller.scene.v1)"),
              obj: list[str] = typer.Option([], "--object", help="name:category:x,y,z[,yaw_deg]:seed (repeat)"),
              snapshot: Optional[Path] = typer.Option(None, help="a one-frame RGB-D bundle of the new scene (its "
                                                      "camera.json with base_from_camera): perceived on the bus"),
              task: Optional[str] = typer.Option(None, help="with --snapshot: the task whose objects to find"),
              robot: str = typer.Option("armar6")):
        """Set the scene to reproduce the task in (from a file, objects, or a perceived snapshot)."""
        if snapshot is not None:
            from bikvil_shared import topics
            from bikvil_shared.snapshot import SnapshotError, from_bundle
            if not task:
                raise typer.BadParameter("--snapshot needs --task (whose objects to find)")
            try:
                req = from_bundle(task, str(snapshot))
            except SnapshotError as e:
                raise typer.BadParameter(f"{snapshot}: {e}") from None
            with bus() as b:
                try:
                    sc = b.request(topics.SCENE_PERCEIVE.key(task=task), req, timeout=120)
                except TimeoutError as e:
                    typer.echo(f"scene perception did not answer: {e}", err=True)
                    raise typer.Exit(1)
            if isinstance(sc, ErrorReply):
                typer.echo(f"scene perception refused ({sc.code}): {sc.message}", err=True)
                raise typer.Exit(1)
            typer.echo("perceived: " + ", ".join(o.name for o in sc.objects))
        elif file is not None:
            try:
                sc = msgspec.json.decode(file.read_bytes(), type=Scene)
            except (OSError, msgspec.DecodeError, msgspec.ValidationError) as e:
                raise typer.BadParameter(f"{file}: not a scene: {e}") from None
        elif obj:
            sc = Scene(objects=[parse_object(o) for o in obj])
        else:
            raise typer.BadParameter("give --file, --snapshot or at least one --object")
        typer.echo(send("set_scene", robot, scene=sc).message)

    def watch(op: str, robot: str, timeout: float) -> None:
        from rich.progress import Progress

        with client(robot) as c:
            try:
                with Progress() as bar:
                    job = bar.add_task("reproduction", total=1.0)

                    def show(st: ControllerState) -> None:
                        bar.update(job, completed=st.progress,
                                   description=f"{st.state} {' '.join(f'{k}:{v}' for k, v in st.phase.items())}")
                    try:
                        c.run(op, timeout, on_ack=lambda r: typer.echo(r.message), on_state=show)
                    except TimeoutError:
                        pass            # watched long enough: the run goes on with the controller's watchdog
                if c.last is not None:
                    typer.echo(f"{c.last.state}: {c.last.message}")
            except KeyboardInterrupt:
                c.pause()
                typer.echo("paused")

    @ctl.command("start")
    def start(robot: str = typer.Option("armar6"), timeout: float = typer.Option(120.0, help="watch at most (s)")):
        """Start the reproduction and watch it (keeps the operator heartbeat)."""
        watch("start", robot, timeout)

    @ctl.command("resume")
    def resume(robot: str = typer.Option("armar6"), timeout: float = typer.Option(120.0)):
        """Resume a paused reproduction and watch it."""
        watch("resume", robot, timeout)

    for name, doc in (("pause", "Pause (arms hold)."), ("stop", "Stop the reproduction."),
                      ("estop", "Emergency stop: brake the arms now; latched until reset."),
                      ("reset", "Release a latched emergency stop (then set the scene again).")):
        def cmd(robot: str = typer.Option("armar6"), _op: str = typer.Option(name, hidden=True)):
            typer.echo(send(_op, robot).message)
        cmd.__doc__ = doc
        ctl.command(name)(cmd)

    @ctl.command("status")
    def status(robot: str = typer.Option("armar6")):
        """Print the controller's state."""
        r = send("status", robot)
        typer.echo(json.dumps(r.detail, indent=2))

