"""``bikvil upload`` and ``bikvil demo-status`` against a real ingest server."""
from __future__ import annotations

import typer
from typer.testing import CliRunner

from bikvil_ingest.cli import register


def _bikvil(*args):
    """Run the ingest commands as ``bikvil`` would (an app with this package's commands registered)."""
    app = typer.Typer()
    register(app)
    return CliRunner().invoke(app, list(args))


def test_upload_command(ingest_server, make_bundle, bundle_parts, tmp_path):
    srv = ingest_server(BIKVIL_INGEST_TOKEN="tok", BIKVIL_INGEST_REPUBLISH_ON_START="0")
    f = tmp_path / "demo.zip"
    f.write_bytes(make_bundle(seed=21))
    r = _bikvil("upload", str(f), "--task", "pour", "--url", srv.url, "--token", "tok")
    assert r.exit_code == 0, r.output
    assert "accepted: demo" in r.output
    demo = r.output.split("demo ")[1].split()[0]
    r = _bikvil("upload", str(f), "--task", "pour", "--url", srv.url, "--token", "tok")
    assert r.exit_code == 0 and f"already stored: demo {demo}" in r.output
    r = _bikvil("demo-status", demo, "--url", srv.url)
    assert r.exit_code == 1 and "401" in r.output       # reading needs the token too
    r = _bikvil("demo-status", demo, "--url", srv.url, "--token", "tok")
    assert r.exit_code == 0 and f"demo {demo} task pour" in r.output
    # a bundle directory is zipped on the fly, the same way each time
    folder = tmp_path / "bundle_dir"
    for name, data in bundle_parts(seed=22).items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    r1 = _bikvil("upload", str(folder), "--task", "pour", "--url", srv.url, "--token", "tok")
    r2 = _bikvil("upload", str(folder), "--task", "pour", "--url", srv.url, "--token", "tok")
    assert r1.exit_code == 0 and "accepted" in r1.output, r1.output
    assert r2.exit_code == 0 and "already stored" in r2.output
    # refusals are one clear line, never a traceback
    r = _bikvil("upload", str(f), "--task", "pour", "--url", srv.url, "--token", "wrong")
    assert r.exit_code == 1 and "401" in r.output and "token is wrong" in r.output and "Traceback" not in r.output
    r = _bikvil("upload", str(tmp_path / "missing.zip"), "--task", "pour", "--url", srv.url)
    assert r.exit_code == 1 and "no such file" in r.output
    r = _bikvil("upload", str(f), "--task", "pour", "--url", "http://127.0.0.1:9")
    assert r.exit_code == 1 and "cannot reach" in r.output
