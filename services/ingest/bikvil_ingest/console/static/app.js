// bikvil console: uploads, demos and their stages, task models, the controller (docs/console.md).
// Every API call sends the token (Authorization: Bearer …); live events come as server-sent events read by fetch.
const $ = (id) => document.getElementById(id);
const state = { tasks: {}, task: null, robot: null, lastState: null, view: null };

const tokenInput = $("token");
tokenInput.value = localStorage.getItem("bikvil-token") || "";
tokenInput.addEventListener("change", () => { localStorage.setItem("bikvil-token", tokenInput.value); connect(); refresh(); initView(); });
const auth = () => (tokenInput.value ? { Authorization: "Bearer " + tokenInput.value } : {});

async function api(path, opts = {}) {
  const r = await fetch(path, { ...opts, headers: { ...auth(), ...(opts.headers || {}) } });
  const ct = r.headers.get("content-type") || "";
  const body = ct.includes("json") ? await r.json() : await r.text();
  if (!r.ok) throw new Error(body && body.message ? `${body.error}: ${body.message}` : `HTTP ${r.status}`);
  return body;
}
const el = (tag, attrs = {}, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) (k === "class" ? (e.className = v) : e.setAttribute(k, v));
  for (const k of kids) e.append(k);
  return e;
};

// ---- uploads ------------------------------------------------------------------------------------------
function upload(file) {
  const task = $("upload-task").value.trim();
  const li = el("li", {}, el("span", {}, file.name), el("progress", { max: 1, value: 0 }));
  $("uploads").prepend(li);
  if (!task) { li.append(el("span", { class: "err" }, "give the task name first")); return; }
  const fd = new FormData(); fd.append("task", task); fd.append("file", file);
  const xhr = new XMLHttpRequest();
  xhr.open("POST", "/v1/demos");
  for (const [k, v] of Object.entries(auth())) xhr.setRequestHeader(k, v);
  xhr.upload.onprogress = (e) => { if (e.lengthComputable) li.querySelector("progress").value = e.loaded / e.total; };
  xhr.onload = () => {
    let body = {}; try { body = JSON.parse(xhr.responseText); } catch (e) { /* not JSON */ }
    if (xhr.status === 200 || xhr.status === 201) {
      li.querySelector("progress").value = 1;
      li.dataset.demo = body.id;
      li.append(el("span", { class: "muted" }, `${body.id} ${body.duplicate ? "(already stored)" : "accepted"}`));
      refresh();
    } else li.append(el("span", { class: "err" }, `${body.error || xhr.status}: ${body.message || xhr.statusText}`));
  };
  xhr.onerror = () => li.append(el("span", { class: "err" }, "network error"));
  xhr.send(fd);
}
const drop = $("drop");
drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over"); [...e.dataTransfer.files].forEach(upload); });
$("file-input").addEventListener("change", (e) => { [...e.target.files].forEach(upload); e.target.value = ""; });

// ---- tasks and demos -------------------------------------------------------------------------------------
function renderTasks() {
  const box = $("tasks"); box.replaceChildren();
  const sel = $("ctl-task"); const keep = sel.value; sel.replaceChildren();
  for (const t of Object.values(state.tasks).sort((a, b) => a.task.localeCompare(b.task))) {
    const h = el("h4", { "data-task": t.task }, `${t.task} `, el("span", { class: "muted" },
      t.model_revision != null ? `model r${t.model_revision}` : "no model yet"));
    h.addEventListener("click", () => openTask(t.task));
    const div = el("div", { class: "task" }, h);
    for (const d of t.demos) {
      const busy = d.progress && d.stage !== "learned" && d.stage !== "failed";
      div.append(el("div", { class: "demo", "data-demo": d.id, title: d.message || "" },
        el("span", {}, `${d.filename || d.id} `, el("span", { class: "muted" }, d.id)),
        el("span", {}, el("span", { class: "muted" }, busy ? `${d.progress} ` : ""), el("span", { class: `stage ${d.stage}` }, d.stage))));
    }
    box.append(div);
    sel.append(el("option", { value: t.task }, t.task));
  }
  if (keep) sel.value = keep;
}
// the server's demo list; a reply older than an event seen meanwhile is not trusted over it: events mark what they
// changed (d.seen) and a refresh keeps those until a refresh started after them confirms
let refreshes = 0;
async function refresh() {
  const started = ++refreshes;
  try {
    const tasks = await api("/v1/tasks");
    if (started !== refreshes) return;              // a newer refresh is on its way
    const old = state.tasks;
    state.tasks = Object.fromEntries(tasks.map((t) => [t.task, t]));
    for (const t of Object.values(old)) for (const d of t.demos) {
      const n = state.tasks[t.task] && state.tasks[t.task].demos.find((x) => x.id === d.id);
      if (n && d.seen > started) { n.stage = d.stage; n.message = d.message; n.seen = d.seen; }
    }
    renderTasks();
  } catch (e) { $("tasks").textContent = String(e); }
}
setInterval(refresh, 10000);
function onDemo(ev) {
  const t = state.tasks[ev.task] || (state.tasks[ev.task] = { task: ev.task, model_revision: null, demos: [] });
  let d = t.demos.find((x) => x.id === ev.demo);
  if (!d) { d = { id: ev.demo, filename: "", kind: "" }; t.demos.push(d); }
  d.stage = ev.stage; d.message = ev.message; d.seen = refreshes + 1;
  renderTasks();
}

function onProgress(ev) {   // perception's progress on a demo (job = the demo id)
  const t = state.tasks[ev.task]; const d = t && t.demos.find((x) => x.id === ev.job);
  if (!d || !(ev.total > 0)) return;
  d.progress = `${ev.service} ${Math.round((100 * ev.done) / ev.total)} %`;
  renderTasks();
}

// ---- the model -------------------------------------------------------------------------------------------
async function openTask(task) {
  state.task = task; $("model-task").textContent = task; $("ctl-task").value = task;
  try {
    const up = await api(`/v1/tasks/${encodeURIComponent(task)}/model`);
    renderModel(up);
  } catch (e) { $("graph").textContent = String(e); return; }
  try {
    const r = await fetch(`/v1/console/tasks/${encodeURIComponent(task)}/graph.svg`, { headers: auth() });
    if (!r.ok) throw new Error((await r.json()).message);
    const img = el("img", { id: "graph-img", alt: `HMSR graph of ${task}` });
    img.src = URL.createObjectURL(await r.blob());    // an <img> never runs scripts in an SVG
    $("graph").replaceChildren(img);
  } catch (e) { $("graph").textContent = `graph: ${e.message}`; }
  renderRevisions(await api(`/v1/console/tasks/${encodeURIComponent(task)}/revisions`).catch(() => []));
}
const ctype = (c) => c.type || (c.geometry && c.geometry.type) || "?";
function renderModel(up) {
  const m = up.model; $("model-revision").textContent = `revision ${up.revision}, ${m.n_demos} demos`;
  const byMaster = {};
  for (const e of m.edges) for (const c of e.constraints || []) (byMaster[e.master] ||= []).push([e.slave, c]);
  const cbox = $("constraints"); cbox.replaceChildren();
  for (const [master, cs] of Object.entries(byMaster)) {
    const t = el("table", {}, el("tr", {}, el("th", {}, "slave"), el("th", {}, "type"), el("th", {}, "kp"), el("th", {}, "prio")));
    for (const [slave, c] of cs) t.append(el("tr", {}, el("td", {}, slave), el("td", {}, ctype(c)), el("td", {}, String(c.keypoint)), el("td", {}, String(c.priority))));
    cbox.append(el("div", { class: "master" }, el("b", {}, master), t));
  }
  const g = $("grasps"); g.replaceChildren();
  for (const e of m.edges.filter((x) => x.kind === "grasp"))
    g.append(el("div", {}, `${e.slave} → ${e.master}` + (e.grasp ? ` (firm ${Math.round(100 * e.grasp.fraction)} %` +
      (e.grasp.symmetric_with ? `, symmetric with ${e.grasp.symmetric_with}` : "") + ")" : "")));
  const c = m.coordination;
  $("coordination").textContent = c.strategy.replaceAll("_", " ") + (c.dominant ? ` — dominant ${c.dominant}` : "");
}
function renderRevisions(revs) {
  const ol = $("revisions"); ol.replaceChildren();
  for (const r of [...revs].reverse()) {
    const d = r.diff || {}; const li = el("li", { value: r.revision }, `r${r.revision}: ${r.n_demos} demos `);
    for (const x of [...(d.edges_appeared || []), ...(d.constraints_appeared || [])]) li.append(el("span", { class: "diff-add" }, ` +${x}`));
    for (const x of [...(d.edges_vanished || []), ...(d.constraints_vanished || [])]) li.append(el("span", { class: "diff-del" }, ` −${x}`));
    ol.append(li);
  }
}
function onModel(ev) {
  const t = state.tasks[ev.task] || (state.tasks[ev.task] = { task: ev.task, demos: [] });
  t.model_revision = ev.revision; renderTasks(); refresh();
  if (state.task === ev.task) openTask(ev.task);
}

// ---- the controller --------------------------------------------------------------------------------------
const robot = () => $("robot").value.trim();
async function command(op, extra = {}) {
  $("ctl-reply").textContent = `${op} …`;
  try {
    const r = await api(`/v1/console/controller/${encodeURIComponent(robot())}/command`, {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ op, ...extra }) });
    $("ctl-reply").textContent = `${op}: ${r.message}`;
  } catch (e) { $("ctl-reply").textContent = `${op} refused — ${e.message}`; }
}
$("btn-load").onclick = () => command("load", { task: $("ctl-task").value });
for (const op of ["start", "pause", "resume", "stop", "reset"]) $(`btn-${op}`).onclick = () => command(op);
$("btn-estop").onclick = () => command("estop");
$("btn-scene").onclick = () => {
  let scene; try { scene = JSON.parse($("scene-json").value); } catch (e) { $("ctl-reply").textContent = `scene: not JSON (${e.message})`; return; }
  command("set_scene", { scene });
};
$("scene-file").addEventListener("change", async (e) => { if (e.target.files[0]) $("scene-json").value = await e.target.files[0].text(); });
$("btn-scene-snapshot").onclick = async () => {
  // a one-frame snapshot bundle (docs/bundle.md; camera.json with base_from_camera) → scene perception → set_scene
  const f = el("input", { type: "file", accept: ".zip" });
  f.onchange = async () => {
    const fd = new FormData(); fd.append("task", $("ctl-task").value); fd.append("file", f.files[0]);
    $("ctl-reply").textContent = "perceiving the scene …";
    try {
      const scene = await api("/v1/scenes", { method: "POST", body: fd });
      $("scene-json").value = JSON.stringify(scene);
      command("set_scene", { scene });
    } catch (e) { $("ctl-reply").textContent = `scene from snapshot: ${e.message}`; }
  };
  f.click();
};
// heartbeat: renew the server's lease 4× per second while this page is open (the server sends 50 Hz)
setInterval(() => {
  if (!robot()) return;
  api(`/v1/console/controller/${encodeURIComponent(robot())}/heartbeat`, { method: "POST" })
    .then(() => { $("ctl-heartbeat").textContent = "sending"; }).catch((e) => { $("ctl-heartbeat").textContent = `not sent: ${e.message}`; });
}, 250);

function fmt(x, unit = "") { return x == null ? "—" : (Math.abs(x) < 0.1 && unit === "m" ? `${(x * 1000).toFixed(1)} mm` : `${x.toFixed(3)}${unit && " " + unit}`); }
function onState(ev) {
  if (ev.robot !== robot()) return;
  state.lastState = ev;
  $("ctl-state").textContent = ev.state + (ev.task ? ` (${ev.task})` : "");
  $("ctl-state").dataset.state = ev.state;
  $("ctl-phase").textContent = Object.entries(ev.phase).map(([s, p]) => `${s}: ${p}`).join(", ") || "—";
  $("ctl-progress").value = ev.progress || 0;
  $("ctl-message").textContent = ev.message || "—";
  const halted = ev.halted_at > 0;
  $("ctl-arms").textContent = halted ? "halted" : ev.dq_max > 1e-4 ? "moving" : "still";
  $("ctl-arms").dataset.halted = halted ? "1" : "0";
  $("ctl-operator").textContent = ev.operator || "—";
  const t = $("ctl-errors"); t.replaceChildren();
  for (const [k, v] of Object.entries(ev.errors)) t.append(el("tr", {}, el("th", {}, k), el("td", {}, fmt(v, k.endsWith(":rot") ? "rad" : "m"))));
  if (state.view) state.view.update(ev);
}

// ---- live events (server-sent events over fetch, so the token travels in a header) -------------------------
let controllerAbort = null;
async function connect() {
  if (controllerAbort) controllerAbort.abort();
  const ctrl = new AbortController(); controllerAbort = ctrl;
  const conn = $("conn");
  while (!ctrl.signal.aborted) {
    try {
      const r = await fetch("/v1/console/events", { headers: auth(), signal: ctrl.signal });
      if (!r.ok) throw new Error((await r.json()).message);
      conn.textContent = "live"; conn.className = "pill on";
      const reader = r.body.getReader(); const dec = new TextDecoder(); let buf = "";
      for (;;) {
        const { value, done } = await reader.read(); if (done) break;
        buf += dec.decode(value, { stream: true });
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const chunk = buf.slice(0, i); buf = buf.slice(i + 2);
          const data = chunk.split("\n").filter((l) => l.startsWith("data: ")).map((l) => l.slice(6)).join("\n");
          if (data) dispatch(JSON.parse(data));
        }
      }
    } catch (e) { if (ctrl.signal.aborted) return; conn.textContent = `offline: ${e.message}`; }
    conn.className = "pill off";
    await new Promise((res) => setTimeout(res, 1000));
  }
}
function dispatch(ev) {
  if (ev.kind === "hello") { for (const s of Object.values(ev.states || {})) onState(s); refresh(); }
  else if (ev.kind === "demo") onDemo(ev);
  else if (ev.kind === "model") onModel(ev);
  else if (ev.kind === "state") onState(ev);
  else if (ev.kind === "progress") onProgress(ev);
  else if (ev.kind === "resync") refresh();
}

function initView() {   // again after a token change, when it failed for want of one
  if (state.view || state.viewLoading) return;
  state.viewLoading = true;
  import("./view3d.js").then((m) => m.createView($("view3d"), auth)).then((v) => { state.view = v; if (state.lastState) v.update(state.lastState); })
    .catch((e) => { $("view3d").textContent = `3-D view unavailable: ${e.message}`; }).finally(() => { state.viewLoading = false; });
}
initView();
api("/v1/console/config").then((c) => { if (!localStorage.getItem("bikvil-robot")) $("robot").value = c.robot; }).catch(() => {});
$("robot").addEventListener("change", () => localStorage.setItem("bikvil-robot", robot()));
if (localStorage.getItem("bikvil-robot")) $("robot").value = localStorage.getItem("bikvil-robot");
refresh(); connect();
