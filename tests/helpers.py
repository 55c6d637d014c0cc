"""Small helpers for tests (importable as ``helpers`` from any test module)."""
import os
import socket
import subprocess
import sys
import time


def wait_for(cond, timeout=5.0, interval=0.02):
    """Poll ``cond()`` until it is truthy; return whether it became so within ``timeout`` seconds (monotonic).
    The one poll loop of the tests: every wait on a condition goes through it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(interval)   # the poll interval (the condition is what is waited for)
    return bool(cond())


def _wait_matching(bus, key: str, matching: bool, timeout: float) -> bool:
    pub = bus.session.declare_publisher(key)
    try:
        return wait_for(lambda: pub.matching_status.matching == matching, timeout)
    finally:
        pub.undeclare()


def wait_subscribed(bus, key: str, timeout: float = 10.0) -> bool:
    """Wait until a subscriber matching ``key`` is known to ``bus``'s session (Zenoh matching status): a message
    put after this is delivered. Replaces a fixed sleep after declaring a subscriber elsewhere."""
    return _wait_matching(bus, key, True, timeout)


def wait_unsubscribed(bus, key: str, timeout: float = 10.0) -> bool:
    """Wait until no subscriber matching ``key`` is known to ``bus``'s session any more (after one was undeclared)."""
    return _wait_matching(bus, key, False, timeout)


def wait_queryable(bus, key: str, timeout: float = 10.0) -> bool:
    """Wait until a queryable answering ``key`` is known to ``bus``'s session (a querier's matching status)."""
    q = bus.session.declare_querier(key)
    try:
        return wait_for(lambda: q.matching_status.matching, timeout)
    finally:
        q.undeclare()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 10.0) -> None:
    """Until something accepts connections on 127.0.0.1:``port``; TimeoutError after ``timeout`` s."""
    def listening() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0
    if not wait_for(listening, timeout, interval=0.05):
        raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def wait_http(url: str, proc: subprocess.Popen | None = None, timeout: float = 60.0, log=lambda: "") -> None:
    """Until ``GET <url>/healthz`` answers 200. RuntimeError as soon as ``proc`` (the server's process) exited,
    TimeoutError after ``timeout`` s; ``log()`` (e.g. the process's log tail) is added to either message."""
    import httpx

    def up() -> bool:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{url}: the process exited ({proc.returncode})\n{log()}")
        try:
            return httpx.get(f"{url}/healthz", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False
    if not wait_for(up, timeout, interval=0.1):
        raise TimeoutError(f"{url} did not come up within {timeout} s\n{log()}")


def start_router(port: int, peers: str = "") -> subprocess.Popen:
    env = dict(os.environ, BIKVIL_LOG_LEVEL="WARNING", BIKVIL_INSTANCE=f"router-{port}")
    p = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", f"tcp/127.0.0.1:{port}",
                          "--connect", peers], env=env)
    wait_port(port)
    return p
