"""``bikvil upload FILE --task T`` (HTTP, with a progress bar) and ``bikvil demo ID`` (its status)."""
from __future__ import annotations

import os
import shutil
import tempfile
import time
import zipfile
from pathlib import Path

import typer

DEFAULT_URL = "http://127.0.0.1:8080"


class _ProgressReader:
    """A file object that advances a progress bar as httpx reads it."""

    def __init__(self, f, progress, task_id):
        self.f, self.progress, self.task_id = f, progress, task_id

    def read(self, n: int = -1) -> bytes:
        b = self.f.read(n)
        self.progress.update(self.task_id, advance=len(b))
        return b

    def __getattr__(self, name):
        return getattr(self.f, name)


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg="red", err=True)
    raise typer.Exit(1)


def _message(r) -> str:
    try:
        j = r.json()
        return f"{r.status_code} {j.get('error', '')}: {j.get('message', j)}"
    except ValueError:
        return f"{r.status_code}: {r.text[:300]}"


def _headers(token: str) -> dict:
    """The Authorization header: ``--token``, else BIKVIL_INGEST_TOKEN, else the token a local ingest generated
    in ``$BIKVIL_DATA_DIR/ingest/token`` (when readable)."""
    from .auth import local_token
    token = token or local_token()
    return {"Authorization": f"Bearer {token}"} if token else {}


TOKEN_HELP = "bearer token (default: BIKVIL_INGEST_TOKEN, else $BIKVIL_DATA_DIR/ingest/token)"


def register(app: typer.Typer) -> None:
    @app.command("upload")
    def upload(file: Path = typer.Argument(..., help="a demo bundle (.zip or its directory) or a trajectory .npz"),
               task: str = typer.Option(..., "--task", "-t", help="the task this demo shows"),
               url: str = typer.Option(os.environ.get("BIKVIL_INGEST_URL", DEFAULT_URL), help="ingest server"),
               token: str = typer.Option(os.environ.get("BIKVIL_INGEST_TOKEN", ""), help=TOKEN_HELP),
               wait: bool = typer.Option(False, help="follow the demo's status until learned or failed"),
               timeout: float = typer.Option(600.0, help="seconds to wait with --wait")) -> None:
        """Upload a demo to the ingest service over HTTP."""
        import httpx
        from rich.progress import BarColumn, DownloadColumn, Progress, TransferSpeedColumn

        if not file.exists():
            _fail(f"{file}: no such file")
        headers = _headers(token)
        with tempfile.TemporaryDirectory() as tmp:
            path = _zip_dir(file, Path(tmp)) if file.is_dir() else file
            size = path.stat().st_size
            try:
                with Progress("[progress.description]{task.description}", BarColumn(), DownloadColumn(),
                              TransferSpeedColumn(), transient=True) as prog, path.open("rb") as f:
                    tid = prog.add_task(f"uploading {path.name}", total=size)
                    r = httpx.post(f"{url.rstrip('/')}/v1/demos", data={"task": task},
                                   files={"file": (path.name, _ProgressReader(f, prog, tid))}, headers=headers,
                                   timeout=httpx.Timeout(30.0, read=600.0, write=600.0))
            except httpx.HTTPError as e:
                _fail(f"cannot reach {url}: {e}")
        if r.status_code >= 400:
            _fail(_message(r))
        j = r.json()
        typer.echo(f"{'already stored' if j['duplicate'] else 'accepted'}: demo {j['id']} "
                   f"(task {j['task']}, {j['kind']}, sha256 {j['sha256'][:16]}…), stage {j['stage']}")
        if wait:
            _follow(url, j["id"], timeout, headers)

    @app.command("demo-status")
    def demo(demo_id: str = typer.Argument(..., help="demo id as printed by upload"),
             url: str = typer.Option(os.environ.get("BIKVIL_INGEST_URL", DEFAULT_URL), help="ingest server"),
             token: str = typer.Option(os.environ.get("BIKVIL_INGEST_TOKEN", ""), help=TOKEN_HELP),
             follow: bool = typer.Option(False, help="keep following until learned or failed")) -> None:
        """Show a demo's stage in the pipeline."""
        if follow:
            _follow(url, demo_id, 600.0, _headers(token))
            return
        import httpx
        try:
            r = httpx.get(f"{url.rstrip('/')}/v1/demos/{demo_id}", timeout=10, headers=_headers(token))
        except httpx.HTTPError as e:
            _fail(f"cannot reach {url}: {e}")
        if r.status_code >= 400:
            _fail(_message(r))
        j = r.json()
        typer.echo(f"demo {j['id']} task {j['task']}: {j['stage']} (done: {', '.join(j['stages_done']) or '-'})")
        for m in j["messages"][-5:]:
            typer.echo(f"  {m}")


def _zip_dir(folder: Path, tmp: Path) -> Path:
    """A bundle directory as a zip (members in name order, fixed time stamps: the same folder gives the same
    bytes, so uploading it twice is recognised as a duplicate)."""
    out = tmp / f"{folder.resolve().name}.zip"
    files = sorted(p for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for p in files:
            info = zipfile.ZipInfo(p.relative_to(folder).as_posix(), date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with p.open("rb") as src, z.open(info, "w") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
    return out


def _follow(url: str, demo_id: str, timeout: float, headers: dict) -> None:
    import httpx
    end, last = time.time() + timeout, None
    while time.time() < end:
        try:
            j = httpx.get(f"{url.rstrip('/')}/v1/demos/{demo_id}", timeout=10, headers=headers).json()
        except (httpx.HTTPError, ValueError) as e:
            _fail(f"cannot follow demo {demo_id}: {e}")
        if j.get("stage") != last:
            last = j.get("stage")
            typer.echo(f"  {last}: {(j.get('messages') or [''])[-1]}")
        if last in ("learned", "failed"):
            if last == "failed":
                raise typer.Exit(1)
            return
        time.sleep(1.0)
    _fail(f"demo {demo_id} still at {last} after {timeout:.0f} s")
