"""A real stack for the console tests (router, ingest with the console, learner, controller as processes) and a
headless Chromium from Debian driven by Selenium (no browser is downloaded)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx
import pytest
from helpers import free_port, wait_for, wait_port

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "console-test-token-0123456789"
ROBOT = "armar6web"
#: screenshots and logs of the browser tests (printed by the tests)
ARTIFACTS = Path(os.environ.get("BIKVIL_TEST_ARTIFACTS", ROOT / "out" / "test-artifacts" / "console"))
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--window-size=1700,1300",
                  # WebGL for the three.js view on a machine without a GPU (software rendering)
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader")


class Stack:
    token, robot = TOKEN, ROBOT

    def __init__(self, env: dict, port: int):
        self.env, self.port = env, port
        self.url = f"http://127.0.0.1:{port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs = Path(env["BIKVIL_DATA_DIR"]) / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, *args: str) -> None:
        log = open(self.logs / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen([sys.executable, "-m", *args], env=self.env, stdout=log,
                                            stderr=subprocess.STDOUT)

    def http(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)

    def stop(self) -> None:
        for p in self.procs.values():
            p.terminate()
        for p in self.procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def tail(self) -> str:
        return "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-3000:]}"
                         for f in sorted(self.logs.glob("*.log")))


@pytest.fixture
def stack(bus_env):
    """Ingest (token required) + learner + controller (lenient 0.5 s watchdog for a loaded machine)."""
    port = free_port()
    env = dict(bus_env, BIKVIL_INGEST_PORT=str(port), BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_INGEST_TOKEN=TOKEN,
               BIKVIL_CONSOLE_ROBOT=ROBOT, BIKVIL_LOG_LEVEL="INFO")
    s = Stack(env, port)
    s.start("ingest", "bikvil_ingest")
    s.start("learner", "bikvil_learner")
    s.start("controller", "bikvil_controller", "--robot", ROBOT, "--heartbeat-timeout", "0.5")
    try:
        wait_port(port, 60)
        yield s
    finally:
        s.stop()


@pytest.fixture
def browser():
    """Headless Debian Chromium through Selenium with a fresh profile; skipped when it is not installed."""
    if not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)):
        pytest.skip("needs Debian's chromium and chromium-driver (deploy/apt-packages.txt)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="bikvil-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for f in CHROMIUM_FLAGS + (f"--user-data-dir={profile}",):
        opts.add_argument(f)
    os.environ.setdefault("SE_AVOID_STATS", "true")
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def shot():
    """``shot(driver, name)`` saves a screenshot under ARTIFACTS (kept after the test; the path is printed)."""
    def save(drv, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        p = ARTIFACTS / f"{name}.png"
        drv.save_screenshot(str(p))
        print(f"screenshot: {p}")
        return p
    return save
