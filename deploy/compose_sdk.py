"""Bring docker-compose.yml up and down through the Docker SDK for Python (no compose v2 needed).

    python deploy/compose_sdk.py up [SERVICE...]    build the images, start the stack, wait until healthy
    python deploy/compose_sdk.py down               remove containers, network (and volumes with --volumes)

Understands the subset of the compose file bikvil uses: image, build (context, dockerfile, target, args),
command, environment (map), ports ("[IP:]HOST:CONTAINER"), named volumes ("NAME:/path"), healthcheck (test,
interval, timeout, retries, start_period), restart, depends_on (start order), and the hardening keys
read_only, tmpfs ("/path[:options]"), cap_drop, security_opt, mem_limit; ``${VAR:-default}`` interpolation
from an environment mapping; YAML merge keys (``<<: *anchor``). Containers join one network with the service
name as alias, so ``tcp/router:7447`` resolves as under compose.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import yaml

ROOT = Path(__file__).resolve().parents[1]
_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")
_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}


#: the service keys this runner understands (anything else is refused, naming the service and key)
SUPPORTED = ("image", "build", "command", "environment", "ports", "volumes", "healthcheck", "restart", "depends_on",
             "read_only", "tmpfs", "cap_drop", "security_opt", "mem_limit")


class ComposeError(ValueError):
    """The compose file uses something this runner does not understand (names the service and key)."""


def interpolate(value, env: Mapping[str, str]):
    """``${VAR}`` / ``${VAR:-default}`` in every string of a parsed compose document."""
    if isinstance(value, str):
        return _VAR.sub(lambda m: env.get(m.group(1)) or (m.group(2) or ""), value)
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    return value


def duration_s(text: str | int | float) -> float:
    """A compose duration ("1m30s", "10s", "500ms") in seconds."""
    if isinstance(text, (int, float)):
        return float(text)
    parts = re.findall(r"(\d+(?:\.\d+)?)(us|ms|s|m|h)", text)
    if not parts or "".join(a + b for a, b in parts) != text.replace(" ", ""):
        raise ComposeError(f"bad duration {text!r}")
    return sum(float(a) * _UNITS[b] for a, b in parts)


def port_binding(text: str) -> tuple[str, object]:
    """A compose port "[IP:]HOST:CONTAINER" → (container port, host binding for the SDK: port or (IP, port))."""
    parts = str(text).split(":")
    if len(parts) not in (2, 3) or not all(x.isdigit() for x in parts[-2:]):
        raise ComposeError(f"port {text!r}: expected [IP:]HOST:CONTAINER")
    host = int(parts[-2])
    return parts[-1], ((parts[0], host) if len(parts) == 3 else host)


def hardening(spec: dict) -> dict:
    """The Docker SDK keyword arguments of a service's read_only, tmpfs, cap_drop, security_opt and mem_limit."""
    out: dict = {}
    if spec.get("read_only"):
        out["read_only"] = True
    if spec.get("tmpfs"):
        tmpfs = spec["tmpfs"] if isinstance(spec["tmpfs"], list) else [spec["tmpfs"]]
        out["tmpfs"] = {t.split(":", 1)[0]: (t.split(":", 1)[1] if ":" in t else "") for t in tmpfs}
    for key in ("cap_drop", "security_opt"):
        if spec.get(key):
            out[key] = list(spec[key])
    if spec.get("mem_limit"):
        out["mem_limit"] = str(spec["mem_limit"])
    return out


@dataclass
class Service:
    name: str
    spec: dict

    @property
    def image(self) -> str:
        return self.spec["image"]

    def depends_on(self) -> list[str]:
        d = self.spec.get("depends_on", [])
        return list(d) if isinstance(d, (list, dict)) else []


@dataclass
class Project:
    """A parsed compose file, with the names of what it creates (prefixed by ``name``)."""

    name: str
    services: dict[str, Service]
    volumes: list[str]
    file: Path = ROOT / "docker-compose.yml"
    created: list = field(default_factory=list)

    @classmethod
    def load(cls, file: Path | str = ROOT / "docker-compose.yml", name: str = "bikvil",
             env: Mapping[str, str] | None = None) -> "Project":
        file = Path(file)
        doc = interpolate(yaml.safe_load(file.read_text()), dict(os.environ if env is None else env))
        services = {n: Service(n, s) for n, s in doc.get("services", {}).items()}
        for s in services.values():
            for key in s.spec:
                if key not in SUPPORTED:
                    raise ComposeError(f"service {s.name}: key {key!r} is not supported by compose_sdk")
        return cls(name, services, list((doc.get("volumes") or {}).keys()), file)

    def order(self, only: list[str] | None = None) -> list[str]:
        """Services in dependency order (dependencies first), limited to ``only`` (+ their dependencies)."""
        out: list[str] = []

        def visit(n: str, path: tuple = ()) -> None:
            if n in path:
                raise ComposeError(f"depends_on cycle: {' -> '.join(path + (n,))}")
            if n in out:
                return
            if n not in self.services:
                raise ComposeError(f"unknown service {n!r}")
            for d in self.services[n].depends_on():
                visit(d, path + (n,))
            out.append(n)

        for n in only or list(self.services):
            visit(n)
        return out

    # -- docker objects ---------------------------------------------------------------------------------
    @property
    def network(self) -> str:
        return f"{self.name}_default"

    def volume(self, v: str) -> str:
        return f"{self.name}_{v}"

    def container(self, service: str) -> str:
        return f"{self.name}_{service}_1"

    def build(self, client, service: str, log: Callable[[str], None] = print, cache_tag: str = "") -> float:
        """Build one service's image (if it has ``build``); seconds taken. ``cache_tag``: also tag the Dockerfile's
        ``deps`` stage as ``<cache_tag>:<service>`` (kept, so a code change rebuilds only the code layer)."""
        spec = self.services[service].spec
        b = spec.get("build")
        if not b:
            return 0.0
        t0 = time.monotonic()
        ctx = (self.file.parent / b.get("context", ".")).resolve()
        kw = dict(path=str(ctx), dockerfile=b.get("dockerfile", "Dockerfile"), rm=True, forcerm=True,
                  buildargs={k: str(v) for k, v in (b.get("args") or {}).items()})
        try:
            if cache_tag:
                client.images.build(target="deps", tag=f"{cache_tag}:{service}", **kw)
            client.images.build(target=b.get("target"), tag=spec["image"], **kw)
        except Exception as e:  # docker.errors.BuildError: the failing step's output is in its build log
            lines = [c.get("stream", "") or c.get("error", "") for c in getattr(e, "build_log", [])]
            raise ComposeError(f"service {service}: build failed: {e}\n" + "".join(lines)[-3000:]) from None
        took = time.monotonic() - t0
        log(f"built {spec['image']} in {took:.1f} s")
        return took

    def _healthcheck(self, hc: dict | None) -> dict | None:
        if not hc:
            return None
        if hc.get("disable"):
            return {"test": ["NONE"]}
        return {"test": hc["test"], "interval": int(duration_s(hc.get("interval", "30s")) * 1e9),
                "timeout": int(duration_s(hc.get("timeout", "30s")) * 1e9), "retries": int(hc.get("retries", 3)),
                "start_period": int(duration_s(hc.get("start_period", "0s")) * 1e9)}

    def up(self, client, services: list[str] | None = None, build: bool = True,
           log: Callable[[str], None] = print, deps: bool = True) -> dict[str, float]:
        """Create network, volumes and containers (dependency order; ``deps=False``: only ``services``, e.g. to
        recreate one with other settings); returns build seconds per image."""
        names = self.order(services) if deps or not services else list(services)
        times = {n: self.build(client, n, log) for n in names} if build else {}
        nets = client.networks.list(names=[self.network])
        net = nets[0] if nets else client.networks.create(self.network, driver="bridge",
                                                          labels={"com.docker.compose.project": self.name})
        for v in self.volumes:
            try:
                client.volumes.get(self.volume(v))
            except Exception:
                client.volumes.create(self.volume(v), labels={"com.docker.compose.project": self.name})
        for n in names:
            spec = self.services[n].spec
            ports = {f"{cont}/tcp": host for cont, host in map(port_binding, spec.get("ports", []))}
            mounts = {}
            for v in spec.get("volumes", []):
                src, dst = v.split(":")[:2]
                if src not in self.volumes:
                    raise ComposeError(f"service {n}: volume {src!r} is not declared under volumes:")
                mounts[self.volume(src)] = {"bind": dst, "mode": "rw"}
            restart = spec.get("restart", "no")
            self._remove(client, self.container(n))
            c = client.containers.create(
                spec["image"], command=spec.get("command"), name=self.container(n), hostname=n,
                environment={k: "" if v is None else str(v) for k, v in (spec.get("environment") or {}).items()},
                ports=ports, volumes=mounts, healthcheck=self._healthcheck(spec.get("healthcheck")),
                restart_policy={"Name": restart} if restart != "no" else None,
                labels={"com.docker.compose.project": self.name, "com.docker.compose.service": n},
                **hardening(spec))
            net.connect(c, aliases=[n])
            c.start()
            self.created.append(c.name)
            log(f"started {c.name}")
            if restart == "no" and any(n in self.services[d].depends_on() for d in names):
                self._wait_done(c, n)       # a one-shot job others depend on (cert-init): wait until it is done
        return times

    @staticmethod
    def _wait_done(c, name: str, timeout: float = 300.0) -> None:
        """Wait for a one-shot container to exit; ComposeError with its log when it fails."""
        r = c.wait(timeout=timeout)
        if r.get("StatusCode") != 0:
            raise ComposeError(f"service {name} exited with {r.get('StatusCode')}:\n"
                               + c.logs(tail=20).decode(errors="replace"))

    def wait_healthy(self, client, services: list[str], timeout: float = 180.0) -> dict[str, float]:
        """Seconds until each container reports healthy; TimeoutError naming the laggards (with their logs)."""
        t0 = time.monotonic()
        done: dict[str, float] = {}
        while time.monotonic() - t0 < timeout:
            for n in services:
                if n in done:
                    continue
                c = client.containers.get(self.container(n))
                state = c.attrs["State"]
                if state.get("Health", {}).get("Status") == "healthy":
                    done[n] = time.monotonic() - t0
            if len(done) == len(services):
                return done
            time.sleep(1.0)
        bad = [n for n in services if n not in done]
        tails = []
        for n in bad:
            c = client.containers.get(self.container(n))
            h = c.attrs["State"].get("Health", {})
            last = (h.get("Log") or [{}])[-1].get("Output", "").strip()
            tails.append(f"--- {n} ({c.status}, health {h.get('Status')}: {last})\n"
                         + c.logs(tail=15).decode(errors="replace"))
        raise TimeoutError(f"not healthy after {timeout:.0f} s: {bad}\n" + "\n".join(tails))

    @staticmethod
    def _remove(client, name: str) -> None:
        try:
            client.containers.get(name).remove(force=True)
        except Exception:
            pass

    def down(self, client, volumes: bool = False) -> None:
        for n in reversed(self.order()):
            self._remove(client, self.container(n))
        for net in client.networks.list(names=[self.network]):
            net.remove()
        if volumes:
            for v in self.volumes:
                try:
                    client.volumes.get(self.volume(v)).remove(force=True)
                except Exception:
                    pass


def main(argv: list[str] | None = None) -> int:
    import docker

    ap = argparse.ArgumentParser(prog="compose_sdk", description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=["up", "down", "build"])
    ap.add_argument("services", nargs="*")
    ap.add_argument("-f", "--file", default=str(ROOT / "docker-compose.yml"))
    ap.add_argument("-p", "--project", default="bikvil")
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--volumes", action="store_true", help="down: remove the named volumes too")
    ap.add_argument("--cache-tag", default="", help="build: keep each deps stage tagged <CACHE_TAG>:<service>")
    a = ap.parse_args(argv)
    client = docker.from_env(timeout=3600)
    try:
        proj = Project.load(a.file, a.project)
        if a.action == "build":
            for n in a.services or [n for n in proj.order() if proj.services[n].spec.get("build")]:
                took = proj.build(client, n, log=lambda m: None, cache_tag=a.cache_tag)
                size = client.images.get(proj.services[n].image).attrs["Size"]
                print(f"image {proj.services[n].image}: {took:.0f} s, {size / 1e6:.0f} MB", flush=True)
        elif a.action == "up":
            proj.up(client, a.services or None, build=not a.no_build)
            for n, s in proj.wait_healthy(client, proj.order(a.services or None)).items():
                print(f"{n} healthy after {s:.1f} s")
        else:
            proj.down(client, volumes=a.volumes)
    except (ComposeError, TimeoutError) as e:
        print(f"compose_sdk: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
