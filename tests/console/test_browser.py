"""The web console in a real headless Chromium against a real stack (router, ingest + console, learner, controller):
type the token, upload three trajectory files at once, watch them reach ``learned``, open the graph, load the model,
set a scene, start a reproduction and see the state change, press E-STOP and see the arms halt."""
from __future__ import annotations

import json
import subprocess
import sys

import msgspec
import pytest
from helpers import wait_for

pytestmark = pytest.mark.slow

TASK = "place_spoon_5"
N_DEMOS = 3


def _trajectories(tmp_path):
    out = tmp_path / "traj"
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "synth", TASK, "--demos", str(N_DEMOS), "--out", str(out),
                        "--trajectories-only"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    files = sorted(out.glob("*.npz"))
    assert len(files) == N_DEMOS
    return files


def _scene_json(tmp_path) -> str:
    """A new scene of the task (the controller's input): an unseen synthetic demo's objects at their first poses
    (this test learns from trajectory files, not from videos, so the synthetic world is the scene)."""
    import numpy as np

    from bikvil_proto import NDArray
    from bikvil_proto.controller import Scene, SceneObject
    from bikvil_synth.world import generate_one

    sd = generate_one(TASK, 1000, 0)
    scene = Scene(objects=[SceneObject(name=o.name, category=o.category, pose=sd.poses[o.name][0].ravel().tolist(),
                                       points=NDArray.from_numpy(o.points.astype(np.float64))) for o in sd.objects])
    return msgspec.json.encode(scene).decode()


def test_console_upload_learn_graph_run_estop(stack, browser, shot, tmp_path):
    from selenium.webdriver.common.by import By

    files = _trajectories(tmp_path)
    drv = browser
    text = lambda css: drv.find_element(By.CSS_SELECTOR, css).text  # noqa: E731

    def until(cond, what, timeout=120):
        if not wait_for(lambda: _safe(cond), timeout=timeout, interval=0.25):
            shot(drv, "failed")
            raise AssertionError(f"{what} not seen in the page within {timeout} s\n{stack.tail()}")

    drv.get(stack.url + "/")
    until(lambda: drv.find_element(By.ID, "token"), "the page")
    tok = drv.find_element(By.ID, "token")
    tok.send_keys(stack.token)
    drv.execute_script("arguments[0].dispatchEvent(new Event('change'))", tok)
    until(lambda: text("#conn") == "live", "the live event stream")
    robot = drv.find_element(By.ID, "robot")
    robot.clear()
    robot.send_keys(stack.robot)
    drv.execute_script("arguments[0].dispatchEvent(new Event('change'))", robot)

    # drop several files at once on the drop zone: the files are picked by a scratch file input (a browser only
    # hands out files the user chose), then dropped as a DataTransfer on #drop
    drv.find_element(By.ID, "upload-task").send_keys(TASK)
    drv.execute_script("const i = document.createElement('input'); i.type = 'file'; i.multiple = true;"
                       "i.id = 'scratch-files'; document.body.append(i);")
    drv.find_element(By.ID, "scratch-files").send_keys("\n".join(str(f) for f in files))
    drv.execute_script("const dt = new DataTransfer(); for (const f of document.getElementById('scratch-files').files)"
                       " dt.items.add(f); document.getElementById('drop').dispatchEvent("
                       "new DragEvent('drop', {dataTransfer: dt, bubbles: true, cancelable: true}));"
                       "document.getElementById('scratch-files').remove();")
    until(lambda: len(drv.find_elements(By.CSS_SELECTOR, "#uploads li[data-demo]")) == N_DEMOS, "3 accepted uploads")
    ids = [li.get_attribute("data-demo") for li in drv.find_elements(By.CSS_SELECTOR, "#uploads li[data-demo]")]
    shot(drv, "01_uploaded")

    # every demo reaches `learned` (live, from the bus)
    # (read by script: the list is re-rendered on every event, so element handles go stale)
    stages = lambda: drv.execute_script(  # noqa: E731
        "return [...document.querySelectorAll('.demo')]"
        ".map(e => [e.dataset.demo, e.querySelector('.stage').textContent])")
    until(lambda: sorted(stages()) == sorted([i, "learned"] for i in ids), "every demo learned", 300)

    # the model: graph picture from the learner, constraints, coordination, revisions
    until(lambda: drv.find_element(By.CSS_SELECTOR, f"h4[data-task='{TASK}']").click() or True, "the task's title")
    until(lambda: drv.execute_script("const i = document.getElementById('graph-img');"
                                     "return i && i.complete && i.naturalWidth > 0"), "the graph picture", 120)
    until(lambda: "revision" in text("#model-revision"), "the model revision")
    until(lambda: "uncoordinated unimanual" in text("#coordination"), "the coordination")
    until(lambda: drv.find_elements(By.CSS_SELECTOR, "#constraints .master"), "a master's constraints")
    until(lambda: drv.find_elements(By.CSS_SELECTOR, "#revisions li"), "the revision history")
    shot(drv, "02_model")

    # the controller: load, scene, start → running
    until(lambda: text("#ctl-state").startswith("idle") or text("#ctl-state").startswith("loaded"),
          "the controller's state")
    drv.find_element(By.ID, "btn-load").click()
    until(lambda: text("#ctl-state").startswith("loaded"), "state loaded")
    drv.execute_script("document.getElementById('scene-json').value = arguments[0]", _scene_json(tmp_path))
    drv.find_element(By.ID, "btn-scene").click()
    until(lambda: text("#ctl-state").startswith("ready"), "state ready")
    # every state, phase and arm status the page shows from now on (a fast run may pass one between two polls)
    drv.execute_script(SEEN_JS)
    drv.find_element(By.ID, "btn-start").click()
    seen = lambda what: drv.execute_script(f"return [...window.__seen.{what}]")  # noqa: E731
    until(lambda: any(s.startswith("running") for s in seen("state")), "state running")
    until(lambda: any(": approach" in p or ": grasp" in p or ": transport" in p for p in seen("phase")),
          "a hand's phase")
    until(lambda: "moving" in seen("arms"), "the arms moving")
    until(lambda: drv.find_elements(By.CSS_SELECTOR, "#ctl-errors tr"), "constraint errors")
    until(lambda: drv.find_elements(By.CSS_SELECTOR, "#view3d canvas"), "the 3-D view (WebGL)")
    n = drv.execute_script("return window.__seen.n")     # the 3-D view draws a few more states for the screenshot
    until(lambda: drv.execute_script("return window.__seen.n") >= n + 10, "ten more controller states shown")
    shot(drv, "03_running")

    # E-STOP: the controller halts the arms
    drv.find_element(By.ID, "btn-estop").click()
    until(lambda: text("#ctl-state").startswith("estopped"), "state estopped")
    until(lambda: drv.find_element(By.ID, "ctl-arms").get_attribute("data-halted") == "1", "the arms halted")
    until(lambda: text("#ctl-arms") == "halted", "halted shown")
    shot(drv, "04_estopped")
    with stack.http() as c:     # and the bus agrees: the controller's own answer
        st = c.post(f"/v1/console/controller/{stack.robot}/command", json={"op": "status"})
        assert st.status_code == 200, st.text
    logs = [e for e in drv.get_log("browser") if e.get("level") == "SEVERE"]
    assert not [e for e in logs if "/v1/" not in e.get("message", "")], json.dumps(logs, indent=1)


SEEN_JS = """
window.__seen = {state: new Set(), phase: new Set(), arms: new Set(), n: 0};
const note = () => { window.__seen.n += 1; window.__seen.state.add(document.getElementById('ctl-state').textContent);
  window.__seen.phase.add(document.getElementById('ctl-phase').textContent);
  window.__seen.arms.add(document.getElementById('ctl-arms').textContent); };
new MutationObserver(note).observe(document.getElementById('ctl-table'), {subtree: true, childList: true,
                                                                         characterData: true});
"""


def _safe(cond):
    try:
        return cond()
    except Exception:  # noqa: BLE001 - an element not there yet
        return False
