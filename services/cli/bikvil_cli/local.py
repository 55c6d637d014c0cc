"""``bikvil up`` (the embedded default: router + every installed service as local processes) and ``bikvil status``."""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import typer

from bikvil_shared.config import data_dir

#: service → module run with ``python -m``; handpose runs in its own environment
SERVICES = ["recorder", "ingest", "tracking", "handpose", "learner", "controller"]


def handpose_python() -> str | None:
    """The interpreter of the handpose environment (BIKVIL_HANDPOSE_PYTHON or .venv-handpose next to the repo)."""
    env = os.environ.get("BIKVIL_HANDPOSE_PYTHON")
    if env:
        return env
    for base in (Path.cwd(), Path(__file__).resolve().parents[3]):
        p = base / ".venv-handpose" / "bin" / "python"
        if p.exists():
            return str(p)
    return None


def service_command(name: str) -> list[str] | None:
    """The command that runs service ``name`` here, or None when it is not installed."""
    if name == "handpose":
        py = handpose_python()
        return [py, "-m", "bikvil_handpose"] if py else None
    if importlib.util.find_spec(f"bikvil_{name}") is None or \
            importlib.util.find_spec(f"bikvil_{name}.__main__") is None:
        return None
    return [sys.executable, "-m", f"bikvil_{name}"]


def wait_port(port: int, timeout: float, proc: subprocess.Popen | None = None) -> None:
    """Until something accepts TCP connections on 127.0.0.1:port (the router is up)."""
    import socket

    end = time.time() + timeout
    while time.time() < end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the router exited with code {proc.returncode} (port {port} taken?)")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"the router did not listen on port {port} within {timeout:.0f} s")


class LocalStack:
    """Router and services as child processes; ``stop()`` ends them all (SIGTERM, then SIGKILL)."""

    def __init__(self, port: int = 7447, services: list[str] | None = None, router: bool = True,
                 log_dir: Path | None = None, env: dict[str, str] | None = None, certs: Path | None = None):
        self.port = port
        self.certs = certs   # secure: TLS with mTLS as each service's role, the access rules on the router
        self.endpoint = f"{'tls' if certs else 'tcp'}/127.0.0.1:{port}"
        self.names = services if services is not None else SERVICES
        self.router = router
        self.log_dir = log_dir or data_dir(env) / "logs"   # the data dir of the env it is given
        self.env = dict(env or os.environ, BIKVIL_ZENOH_CONNECT=self.endpoint,
                        BIKVIL_ZENOH_MODE="client" if certs else "peer")
        if certs:   # the same as compose: certificates, clients of the router, a token on ingest
            self.env.update(BIKVIL_TLS_DIR=str(Path(certs).resolve()), BIKVIL_INGEST_AUTH="token")
        self.procs: dict[str, subprocess.Popen] = {}
        self.skipped: list[str] = []

    def _spawn(self, name: str, cmd: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / f"{name}.log", "ab")
        env = dict(self.env, BIKVIL_INSTANCE=f"{name}-local")
        if self.certs:
            env["BIKVIL_TLS_ROLE"] = name
        self.procs[name] = subprocess.Popen(cmd, env=env,
                                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def start(self) -> "LocalStack":
        if self.router:
            self._spawn("router", [sys.executable, "-m", "bikvil_router", "--listen", self.endpoint])
            wait_port(self.port, 60, self.procs["router"])
        for n in self.names:
            cmd = service_command(n)
            if cmd is None:
                self.skipped.append(n)
                continue
            self._spawn(n, cmd)
        return self

    def exited(self) -> dict[str, int]:
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def restart_dead(self, now: float, backoff: "Backoff") -> list[str]:
        """Start again every service (or the router) that exited, once its backoff has passed; one line per
        event (what died, when it is restarted) for ``bikvil up`` to print."""
        said = []
        for n, rc in self.exited().items():
            wait = backoff.died(n, now)
            if wait is not None:
                said.append(f"{n} exited with code {rc} (see {self.log_dir / (n + '.log')}); restarting it in "
                            f"{wait:.1f} s")
            if backoff.ready(n, now):
                cmd = ([sys.executable, "-m", "bikvil_router", "--listen", self.endpoint] if n == "router"
                       else service_command(n))
                if cmd is None:
                    continue
                self._spawn(n, cmd)
                said.append(f"{n} restarted (restart {backoff.count[n]})")
        return said

    def stop(self, timeout: float = 10.0) -> None:
        for n, p in reversed(list(self.procs.items())):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        end = time.time() + timeout
        for p in self.procs.values():
            try:
                p.wait(max(0.1, end - time.time()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


class Backoff:
    """Restart backoff per process: the ``k``-th restart in a row waits min(cap_s, base_s · 2^(k-1)) seconds;
    a process that then stays up ``reset_s`` seconds starts again at ``base_s``."""

    def __init__(self, base_s: float = 1.0, cap_s: float = 30.0, reset_s: float = 60.0):
        self.base_s, self.cap_s, self.reset_s = base_s, cap_s, reset_s
        self.count: dict[str, int] = {}
        self._due: dict[str, float] = {}
        self._started: dict[str, float] = {}

    def died(self, name: str, now: float) -> float | None:
        """Record a death (once per death); the seconds until the restart, None when already recorded."""
        if name in self._due:
            return None
        if now - self._started.get(name, -1e18) >= self.reset_s:
            self.count[name] = 0
        k = self.count.get(name, 0) + 1
        wait = min(self.cap_s, self.base_s * 2 ** (k - 1))
        self._due[name] = now + wait
        return wait

    def ready(self, name: str, now: float) -> bool:
        """True (and the restart counted) once the backoff of a dead process has passed."""
        if name not in self._due or now < self._due[name]:
            return False
        del self._due[name]
        self.count[name] = self.count.get(name, 0) + 1
        self._started[name] = now
        return True


def topics_status():
    from bikvil_shared import topics
    return topics.SERVICE_STATUS.all()


def status_line(st) -> str:
    """One service's counters and mean stage latencies: ``rejected 0 retries 2 failures 0 | learn 1.20 s (3)``."""
    c = st.counts
    head = " ".join(f"{k} {c.get(k, 0)}" for k in ("rejected", "retries", "failures"))
    lat = ", ".join(f"{k} {v['sum'] / v['count']:.2f} s ({int(v['count'])})"
                    for k, v in sorted(st.latency_s.items()) if v.get("count"))
    return head + (f" | {lat}" if lat else "")


def register(app: typer.Typer) -> None:
    @app.command()
    def up(port: int = typer.Option(7447, help="router port on loopback"),
           only: str = typer.Option("", help="comma-separated services to start (default: all installed)"),
           no_router: bool = typer.Option(False, help="join an existing router instead of starting one"),
           secure: bool = typer.Option(False, help="TLS with mutual authentication and the access rules, as "
                                       "in compose (router on tls/127.0.0.1:PORT, ingest needs its token)"),
           certs: Path = typer.Option(None, help="with --secure: the certificates (default "
                                      "$BIKVIL_DATA_DIR/certs, written by bikvil certs when missing)")):
        """Start the router and every installed service as local processes (Ctrl-C stops them all)."""
        if secure:
            from bikvil_shared import pki
            certs = certs or data_dir() / "certs"
            written = pki.write(certs)
            if written:
                typer.echo(f"bikvil up: wrote certificates to {certs} ({len(written)} files)")
        elif certs is not None:
            typer.echo("error: --certs needs --secure", err=True)
            raise typer.Exit(2)
        names = [s for s in only.split(",") if s] or None
        unknown = [s for s in names or [] if s not in SERVICES]
        if unknown:
            typer.echo(f"error: unknown service(s) {', '.join(unknown)}; choose from {', '.join(SERVICES)}", err=True)
            raise typer.Exit(2)
        stopping = {"flag": False}

        def on_signal(signum, frame):   # Ctrl-C and SIGTERM alike; no KeyboardInterrupt racing the loop
            stopping["flag"] = True

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        try:
            stack = LocalStack(port, names, router=not no_router, certs=certs if secure else None).start()
        except (RuntimeError, TimeoutError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(1)
        typer.echo(f"bikvil up: router {stack.endpoint}; started {', '.join(stack.procs)}; logs in {stack.log_dir}")
        if stack.skipped:
            typer.echo(f"not installed here: {', '.join(stack.skipped)}")
        if secure:
            typer.echo(f"secure: clients join with `bikvil --certs {certs} --role operator ...`; the ingest token "
                       f"is in {data_dir() / 'ingest' / 'token'} (printed once in ingest.log)")
        backoff = Backoff()   # a service (or the router) that dies is started again, with backoff
        while not stopping["flag"]:
            time.sleep(0.5)
            for line in stack.restart_dead(time.monotonic(), backoff):
                typer.echo(f"bikvil up: {line}", err=True)
        typer.echo("stopping ...")
        stack.stop()
        typer.echo("all stopped")

    @app.command()
    def status(connect: str = typer.Option("tcp/127.0.0.1:7447", help="router endpoint"),
               timeout: float = typer.Option(2.0, help="seconds to wait for liveliness replies")):
        """List the live services (from their liveliness tokens)."""
        from bikvil_shared.bus import Bus
        from bikvil_shared.config import BusConfig

        try:
            bus = Bus("cli", BusConfig(mode="client", connect=[connect]), announce=False)
        except Exception as e:
            typer.echo(f"error: cannot reach a router at {connect}: {e}", err=True)
            raise typer.Exit(1)
        try:
            live = bus.alive(timeout=timeout)
            statuses = {(s.service, s.instance): s for s in bus.request_all(topics_status(), timeout=timeout)
                        if type(s).__name__ == "ServiceStatus"}
        finally:
            bus.close()
        if not live:
            typer.echo("no live services")
            raise typer.Exit(1)
        for svc, inst in live:
            typer.echo(f"{svc:12s} {inst}" + (f"  {status_line(statuses[(svc, inst)])}" if (svc, inst) in statuses
                                               else ""))
