"""``bikvil certs --out DIR`` (the bus's CA and role certificates) and the global ``--certs DIR --role ROLE``
with which every client command (status, control, record, ...) joins a TLS bus as that role."""
from __future__ import annotations

import os
from pathlib import Path

import typer


def use_certs(certs: Path | None, role: str) -> None:
    """Make every bus this process opens a TLS client as ``role`` (BIKVIL_TLS_DIR / BIKVIL_TLS_ROLE)."""
    if certs is None:
        return
    from bikvil_shared.tls import TlsError, TlsSettings
    try:
        TlsSettings(certs, role).files()
    except TlsError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2)
    os.environ["BIKVIL_TLS_DIR"] = str(certs.resolve())
    os.environ["BIKVIL_TLS_ROLE"] = role


def register(app: typer.Typer) -> None:
    @app.callback()
    def _global(certs: Path = typer.Option(None, "--certs", envvar="BIKVIL_TLS_DIR", help="join a TLS bus with "
                                           "the certificates of this folder (bikvil certs)"),
                role: str = typer.Option("operator", "--role", envvar="BIKVIL_TLS_ROLE",
                                         help="which certificate of --certs to use (operator, viewer, ...)")):
        """bikvil: learn bimanual skills from human demonstration videos and reproduce them on ARMAR-6."""
        use_certs(certs, role)

    @app.command("certs")
    def certs(out: Path = typer.Option(..., "--out", help="folder for ca.crt, ca.key and <role>.crt/.key"),
              role: list[str] = typer.Option([], "--role", help="more roles, e.g. operator-alice (repeatable)"),
              host: list[str] = typer.Option([], "--host", help="more DNS names or IPs in every certificate"),
              days: int = typer.Option(825, help="validity of the role certificates (days)"),
              renew: bool = typer.Option(False, help="re-issue every role certificate with the existing CA")):
        """Write the bus's CA and a certificate + key per role (operator, viewer, router and one per service).

        Existing files are kept (run it again to add roles); ``--renew`` rotates the role certificates without a
        new CA. Keys are written 0600 and never leave this folder: keep ca.key offline after issuing.
        """
        from bikvil_shared import pki
        try:
            done = pki.write(out, tuple(dict.fromkeys(pki.ROLES + tuple(role))), tuple(host), days, renew)
        except (OSError, ValueError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(1)
        typer.echo(f"{out}: " + (f"wrote {', '.join(done)}" if done else "every certificate is there already"))
        if "ca.key" in done:
            typer.echo("ca.key signs new certificates: keep it offline; services need ca.crt and their own pair")
        extra = [r for r in role if r.startswith("operator-")]
        if extra:
            typer.echo("new operators need rules: python -m bikvil_shared.access --operator operator "
                       + " ".join(f"--operator {r}" for r in extra) + " > access.json5 (BIKVIL_TLS_ACCESS)")
