/* falconlfd app: the page. Everything it does is a call of the documented HTTP API
 * (/docs) or a message on the WebSocket /api/live; the server owns every recording and
 * session, so this page can close or lose the network without losing anything. */
"use strict";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
if (params.get("token")) {
  sessionStorage.setItem("falconlfd-token", params.get("token"));
  history.replaceState(null, "", location.pathname);  // the cookie set by this visit carries it on
}
const TOKEN = sessionStorage.getItem("falconlfd-token") || "";
let CLIENT = sessionStorage.getItem("falconlfd-client");
if (!CLIENT) {
  CLIENT = "page-" + Math.random().toString(36).slice(2, 10);
  sessionStorage.setItem("falconlfd-client", CLIENT);
}

const S = {
  state: null, ws: null, wsOk: false, activityId: null, lastSeq: 0, frames: [], draftCheck: null,
  word: "smooth", trace: { t: [], x: [[], [], []], xd: [[], [], []], speed: [] }, play: null,
};
const view = new FalconViews.View3D($("view3d"));
const traces = new FalconViews.LanePlot($("traces"));
const fitplot = new FalconViews.LanePlot($("fitplot"));
const C = FalconViews.COLORS;

// ---------------------------------------------------------------------------- API
async function api(method, path, body) {
  const headers = { "X-Client": CLIENT };
  if (TOKEN) headers["Authorization"] = "token " + TOKEN;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body),
                                credentials: "same-origin" });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (!r.ok) {
    let msg = data && data.detail ? data.detail : `${r.status} ${r.statusText}`;
    if (Array.isArray(msg)) msg = msg.map((d) => `${(d.loc || []).slice(-1)[0]}: ${d.msg}`).join("; ");
    throw new Error(msg);
  }
  return data;
}
function toast(text, ms) {
  const t = $("toast"); t.textContent = text; t.hidden = false;
  clearTimeout(toast.timer); toast.timer = setTimeout(() => { t.hidden = true; }, ms || 4000);
}
function showError(e) { banner(e.message || String(e)); }
function banner(text) {
  const b = $("banner");
  if (!text) { b.hidden = true; return; }
  b.textContent = text; b.hidden = false;
  clearTimeout(banner.timer); banner.timer = setTimeout(() => { b.hidden = true; }, 10000);
}
async function act(fn) {
  try { banner(""); return await fn(); } catch (e) { showError(e); return null; }
}

// ---------------------------------------------------------------------------- stop
async function stopAll() {
  $("stop").classList.add("armed");
  setTimeout(() => $("stop").classList.remove("armed"), 600);
  if (S.ws && S.wsOk) { try { S.ws.send(JSON.stringify({ type: "stop" })); } catch (e) { /* the POST follows */ } }
  try { await api("POST", "/api/stop"); } catch (e) { showError(e); }
}
$("stop").addEventListener("click", stopAll);
document.addEventListener("keydown", (e) => {
  // Escape always stops; Space stops too, except where it has its own meaning (typing text,
  // ticking a box, opening a list): there Enter or Escape remain
  const tag = (e.target && e.target.tagName) || "";
  const own = tag === "INPUT" || tag === "TEXTAREA" || tag === "SELECT" || tag === "SUMMARY";
  if (e.key === "Escape" || (e.key === " " && !own)) {
    e.preventDefault();
    stopAll();
  }
});

// ---------------------------------------------------------------------------- live
function wsUrl() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}/api/live` + (TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : "");
}
function connect() {
  const ws = new WebSocket(wsUrl());
  S.ws = ws;
  ws.onopen = () => { S.wsOk = true; setConn(true); };
  ws.onclose = () => {
    S.wsOk = false; setConn(false);
    setTimeout(connect, connect.delay = Math.min((connect.delay || 250) * 2, 2000));
  };
  ws.onerror = () => { /* onclose follows */ };
  ws.onmessage = (m) => {
    let msg; try { msg = JSON.parse(m.data); } catch (e) { return; }
    if (msg.type === "hello") {
      connect.delay = 250;
      applyState(msg.state);
      resetTrace();
      S.activityId = msg.activity;  // frames of this activity continue the history
      if (msg.history) addPoints(msg.history, true);
    } else if (msg.type === "state") applyState(msg.state);
    else if (msg.type === "frame") onFrame(msg);
    else if (msg.type === "events") onEvents(msg.events);
  };
}
function setConn(ok) {
  const c = $("conn");
  c.textContent = ok ? "live" : "reconnecting…";
  c.className = "badge " + (ok ? "conn-ok" : "conn-bad");
  document.body.dataset.live = ok ? "1" : "0";
}
function resetTrace() {
  S.trace = { t: [], x: [[], [], []], xd: [[], [], []], speed: [] };
  view.clear();
}
function addPoints(f, history) {
  const n = f.t.length;
  const pts = [], des = [];
  for (let i = 0; i < n; i++) {
    S.trace.t.push(f.t[i]);
    for (let j = 0; j < 3; j++) S.trace.x[j].push(f.x[i][j]);
    pts.push(f.x[i]);
    if (f.x_d) { for (let j = 0; j < 3; j++) S.trace.xd[j].push(f.x_d[i][j]); des.push(f.x_d[i]); }
    if (f.speed) S.trace.speed.push(f.speed[i]);
  }
  const cap = 4000;
  if (S.trace.t.length > cap) {
    const k = S.trace.t.length - cap;
    S.trace.t.splice(0, k);
    for (let j = 0; j < 3; j++) { S.trace.x[j].splice(0, k); if (S.trace.xd[j].length > cap) S.trace.xd[j].splice(0, S.trace.xd[j].length - cap); }
    if (S.trace.speed.length > cap) S.trace.speed.splice(0, S.trace.speed.length - cap);
  }
  view.add(pts, des.length ? des : null);
  updateTraces();
}
function updateTraces() {
  const tr = S.trace, t = tr.t;
  const lanes = ["x", "y", "z"].map((name, j) => {
    const series = [{ t, y: tr.x[j], color: C[name], width: 2.5 }];
    if (tr.xd[j].length === t.length && t.length) series.unshift({ t, y: tr.xd[j], color: C.task, width: 1.5, dash: [6, 4] });
    return { label: name, unit: "mm", series };
  });
  if (tr.speed.length === t.length && t.length) lanes.push({ label: "speed", unit: "mm/s", floor: 0, series: [{ t, y: tr.speed, color: C.speed }] });
  traces.set(lanes, 12);
}
function onFrame(f) {
  if (f.activity !== S.activityId) { S.activityId = f.activity; resetTrace(); }
  S.frames.push(performance.now());
  addPoints(f, false);
  const now = f.now || {};
  if (f.point) { view.point = f.point; view.dirty = true; }
  const last = f.x.length ? f.x[f.x.length - 1] : f.point || null;
  if (last) $("pos").textContent = `${last[0].toFixed(1)}, ${last[1].toFixed(1)}, ${last[2].toFixed(1)} mm`;
  $("grams").textContent = now.grams == null ? "–" : `${Math.round(now.grams)} ± ${Math.round(now.grams_sd)} g`;
  if (S.state && S.state.mode === "play") $("play-grams").textContent = now.grams == null ? "–" : `${Math.round(now.grams)} ± ${Math.round(now.grams_sd)} g`;
  const L = f.loop || {};
  if (L.rate_hz != null) {
    $("loop").textContent = `${L.rate_hz.toFixed(0)} Hz` +
      (L.period_ms_max == null ? "" : ` · max ${L.period_ms_max.toFixed(2)} ms`) + ` · overruns ${L.overruns}`;
  }
  if (f.play) onPlayFrame(f.play);
}
function fpsTick() {
  const now = performance.now();
  S.frames = S.frames.filter((t) => now - t < 1000);
  const a = S.state && S.state.activity;
  const live = a && ["starting", "waiting", "running", "stopping"].includes(a.status);
  $("fps").textContent = live || S.frames.length ? `${S.frames.length} fps` : "– fps";
  document.body.dataset.fps = String(S.frames.length);
}
setInterval(fpsTick, 500);
function render() { view.draw(); traces.draw(); fitplot.draw(); requestAnimationFrame(render); }
requestAnimationFrame(render);

// ---------------------------------------------------------------------------- state
function applyState(st) {
  const prev = S.state;
  S.state = st;
  $("device").textContent = `device: ${st.device.kind}`;
  const mine = st.controller === null || st.controller === CLIENT;
  $("take-control").hidden = mine;
  $("watching").hidden = mine;
  document.body.dataset.control = mine ? "1" : "0";
  const play = st.mode === "play";
  $("tab-teach").setAttribute("aria-pressed", String(!play));
  $("tab-play").setAttribute("aria-pressed", String(play));
  $("teach").hidden = play; $("play").hidden = !play;
  $("live-title").textContent = play ? "Robot and task" : "Live view";
  const a = st.activity;
  const running = a && ["starting", "waiting", "running", "stopping"].includes(a.status);
  const label = a ? `${a.kind}: ${a.status}` : "idle";
  const el = $("activity");
  el.textContent = label;
  el.className = "state state-" + (a ? (a.kind === "record" && a.status === "running" ? "recording" : a.status) : "idle");
  document.body.dataset.activity = a ? `${a.kind}:${a.status}` : "idle";
  const recording = a && a.kind === "record" && running;
  $("record").hidden = !!recording; $("record-stop").hidden = !recording;
  $("record-now").hidden = !(recording && a.status === "waiting");
  for (const id of ["record", "check", "preview", "save", "discard", "retarget", "play-start"]) $(id).disabled = !!running || !mine;
  if (a && a.status === "failed" && (!prev || !prev.activity || prev.activity.status !== "failed")) banner(a.message);
  if (a && a.kind === "record" && ["done", "stopped", "failed"].includes(a.status)) {
    $("record-info").textContent = a.status === "failed" ? a.message : "Recorded. Check it below.";
  } else if (recording) {
    $("record-info").textContent = a.status === "waiting" ? "Waiting for the grip button…"
      : a.status === "starting" ? "Starting the robot…" : "Recording…";
  }
  fillDrafts(st, a);
  $("retarget-box").hidden = !st.retarget;
  if (st.device.simulated) $("record-help").textContent =
    "Simulated device: press Record and a scripted hand shows the movement; press Stop recording when it rests.";
  if (play) refreshPlay(st);
}
function fillDrafts(st, a) {
  const sel = $("draft"), keep = sel.value;
  const ids = st.drafts.map((d) => d.id);
  const key = JSON.stringify(st.drafts.map((d) => [d.id, d.duration_s, d.saved_as])) + (a ? a.status : "");
  const same = fillDrafts.key === key;
  fillDrafts.key = key;
  if (!same) {
    sel.innerHTML = "";
    for (const d of st.drafts.slice().reverse()) {
      const o = document.createElement("option");
      o.value = d.id;
      const rec = a && a.kind === "record" && a.draft === d.id && !["done", "stopped", "failed"].includes(a.status);
      o.textContent = `${d.id} · ` + (rec ? "recording…" : `${d.duration_s.toFixed(1)} s`) +
        (d.saved_as ? ` · saved as “${d.saved_as}”` : "");
      sel.appendChild(o);
    }
    if (a && a.kind === "record") sel.value = a.draft;
    else if (ids.includes(keep)) sel.value = keep;
  }
}
$("take-control").addEventListener("click", () => act(() => api("POST", "/api/control", { client: CLIENT })));
$("tab-teach").addEventListener("click", () => {
  if (S.state && S.state.mode === "play") unlock();
});
$("tab-play").addEventListener("click", () => act(async () => { await api("POST", "/api/mode", { mode: "play" }); await loadTasks(); }));
function unlock() {
  if (!confirm("Leave play mode and go back to teaching?")) return;
  act(() => api("POST", "/api/mode", { mode: "teach" }));
}
$("unlock").addEventListener("click", unlock);

// ---------------------------------------------------------------------------- teach
$("record").addEventListener("click", () => act(async () => {
  resetTrace();
  $("check-out").hidden = true;
  await api("POST", "/api/teach/record", { trigger: $("grip-start").checked ? "grip" : "now", gravity: $("gravity").checked });
}));
$("record-stop").addEventListener("click", stopAll);
$("record-now").addEventListener("click", () => act(() => api("POST", "/api/teach/record/start")));
$("draft").addEventListener("change", () => { $("check-out").hidden = true; });
$("check").addEventListener("click", () => act(async () => {
  const id = $("draft").value;
  if (!id) throw new Error("record a demonstration first");
  $("check").textContent = "Checking…";
  try {
    S.draftCheck = await api("POST", `/api/drafts/${encodeURIComponent(id)}/check`);
  } finally { $("check").textContent = "Check"; }
  S.word = S.draftCheck.draft.word;
  showCheck();
}));
function fmt(v, d) { return v == null ? "–" : Number(v).toFixed(d); }
function showCheck() {
  const c = S.draftCheck;
  $("check-out").hidden = false;
  const words = $("words");
  words.innerHTML = "";
  words.setAttribute("role", "radiogroup");
  for (const w of ["faithful", "smooth", "very smooth"]) {
    const f = c.fits[w], n = f.numbers;
    const b = document.createElement("button");
    b.className = "card"; b.setAttribute("role", "radio"); b.setAttribute("aria-checked", String(w === S.word));
    b.dataset.word = w;
    b.innerHTML = `<strong>${w}</strong><small>cut-off ${fmt(Math.min(...n.cutoff_hz), 1)} Hz</small>` +
      `<small>off by ${fmt(n.rms_deviation_mm, 2)} mm rms</small><small>peak ${fmt(n.peak_speed_mm_s, 0)} mm/s</small>` +
      `<small>SPARC ${fmt(n.sparc, 2)}</small>`;
    b.addEventListener("click", () => act(async () => {
      await api("POST", `/api/drafts/${encodeURIComponent(c.draft.id)}/choose`, { word: w });
      S.word = w; showCheck();
    }));
    words.appendChild(b);
  }
  const f = c.fits[S.word], n = f.numbers;
  const raw = c.plot.raw, fit = c.plot[S.word];
  const col = (arr, j) => arr.map((p) => p[j]);
  const lanes = ["x", "y", "z"].map((name, j) => ({ label: name, unit: "mm", series: [
    { t: raw.t, y: col(raw.x, j), color: C.raw, width: 1.5 }, { t: fit.t, y: col(fit.x, j), color: C.fit, width: 2.5 }] }));
  lanes.push({ label: "speed", unit: "mm/s", floor: 0, series: [{ t: raw.t, y: raw.speed, color: C.raw, width: 1.5 },
                                                       { t: fit.t, y: fit.speed, color: C.fit, width: 2.5 }] });
  fitplot.set(lanes, null);
  const rows = [["Duration", `${fmt(n.duration_s, 2)} s (moving ${fmt(n.movement_s, 2)} s)`],
    ["Peak speed", `${fmt(n.peak_speed_mm_s, 0)} mm/s (child limit ${fmt(c.demonstration.child_speed_limit_mm_s, 0)})`],
    ["Smoothness (SPARC)", `${fmt(n.sparc, 2)} (closer to 0 is smoother)`], ["Log dimensionless jerk", fmt(n.ldlj, 1)],
    ["Follows the recording", `${fmt(n.rms_deviation_mm, 2)} mm rms, ${fmt(n.max_deviation_mm, 2)} mm max`],
    ["Smoothing", `${f.smoothing}; cut-off ${n.cutoff_hz.map((v) => v.toFixed(1)).join(" / ")} Hz`],
    ["Clearance to the walls", `${fmt(n.wall_clearance_mm, 1)} mm`], ["Samples", `${c.demonstration.samples}`]];
  $("numbers").innerHTML = rows.map(([k, v]) => `<div><dt>${k}</dt><dd>${v}</dd></div>`).join("");
  const ul = $("warnings");
  ul.innerHTML = "";
  if (!f.warnings.length) { const li = document.createElement("li"); li.className = "ok"; li.textContent = "No warnings."; ul.appendChild(li); }
  for (const w of f.warnings) { const li = document.createElement("li"); li.textContent = w.text; li.dataset.code = w.code; ul.appendChild(li); }
  const st = c.draft.edits && c.draft.edits.start_mm ? c.draft.edits.start_mm : n.start_mm;
  const en = c.draft.edits && c.draft.edits.end_mm ? c.draft.edits.end_mm : n.end_mm;
  ["sx", "sy", "sz"].forEach((id, j) => { $(id).value = st[j].toFixed(0); });
  ["ex", "ey", "ez"].forEach((id, j) => { $(id).value = en[j].toFixed(0); });
  view.setTask(fit.x);
}
$("preview").addEventListener("click", () => act(async () => {
  const id = $("draft").value;
  if (!id) throw new Error("record and check a demonstration first");
  resetTrace();
  await api("POST", `/api/drafts/${encodeURIComponent(id)}/preview`, { rate: Number($("rate").value) });
}));
$("retarget").addEventListener("click", () => act(async () => {
  const id = $("draft").value;
  const v = (ids) => ids.map((k) => Number($(k).value));
  const r = await api("POST", `/api/drafts/${encodeURIComponent(id)}/retarget`, { start_mm: v(["sx", "sy", "sz"]), end_mm: v(["ex", "ey", "ez"]) });
  view.setTask(r.path.x);
  toast("Start and end moved. Preview it before saving.");
}));
$("save").addEventListener("click", () => act(async () => {
  const id = $("draft").value;
  const name = $("name").value.trim();
  if (!name) throw new Error("give the task a name");
  const grams = $("grams-in").value === "" ? null : Number($("grams-in").value);
  const t = await api("POST", `/api/drafts/${encodeURIComponent(id)}/save`, { name, toy_name: $("toy").value.trim() || null,
                                                                           toy_grams: grams, notes: $("notes").value });
  $("save-info").textContent = `Saved “${t.name}” to the library.`;
  toast(`Saved “${t.name}”.`);
}));
$("discard").addEventListener("click", () => act(async () => {
  const id = $("draft").value;
  if (!id || !confirm(`Discard the recording ${id}?`)) return;
  await api("DELETE", `/api/drafts/${encodeURIComponent(id)}`);
  $("check-out").hidden = true;
}));

// ---------------------------------------------------------------------------- play
async function loadTasks() {
  const [tasks, opts] = await Promise.all([api("GET", "/api/tasks"), api("GET", "/api/play/options").catch(() => null)]);
  const box = $("tasks");
  const checked = new Set([...box.querySelectorAll("input:checked")].map((i) => i.value));
  box.innerHTML = "";
  if (!tasks.length) box.textContent = "The library has no tasks yet: teach one first.";
  for (const t of tasks) {
    const l = document.createElement("label");
    const toy = t.toy_name ? ` · ${t.toy_name}${t.toy_grams != null ? ` (${t.toy_grams} g)` : ""}` : "";
    l.innerHTML = `<input type="checkbox" value="${t.name.replace(/"/g, "&quot;")}"><span>${escapeHtml(t.name)}<small>${t.duration.toFixed(1)} s${escapeHtml(toy)}</small></span>`;
    if (checked.has(t.name) || (!checked.size && tasks.length === 1)) l.querySelector("input").checked = true;
    box.appendChild(l);
  }
  if (opts) {
    S.playOptions = opts;
    fillSelect($("input"), opts.inputs, S.playInput || opts.inputs[0].value);
    fillSelect($("mode"), opts.modes, S.playMode || opts.modes[0].value);
    updateInputArg();
  }
}
function escapeHtml(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }
function fillSelect(sel, items, value) {
  sel.innerHTML = "";
  for (const it of items) { const o = document.createElement("option"); o.value = it.value; o.textContent = it.label; sel.appendChild(o); }
  sel.value = value;
}
function updateInputArg() {
  const opts = S.playOptions; if (!opts) return;
  const it = opts.inputs.find((i) => i.value === $("input").value);
  $("input-arg").hidden = !(it && it.argument);
  if (it && it.argument) $("input-arg").placeholder = it.argument;
}
$("input").addEventListener("change", () => { S.playInput = $("input").value; updateInputArg(); });
$("mode").addEventListener("change", () => { S.playMode = $("mode").value; });
$("play-start").addEventListener("click", () => act(async () => {
  const tasks = [...$("tasks").querySelectorAll("input:checked")].map((i) => i.value);
  if (!tasks.length) throw new Error("choose at least one task");
  resetTrace();
  $("events").innerHTML = "";
  const num = (id) => Number($(id).value);
  await api("POST", "/api/play/start", { tasks, input: $("input").value, input_arg: $("input-arg").value || null,
    mode: $("mode").value, filters: { acceptance: num("f-accept"), release: num("f-release"), debounce: num("f-debounce"),
                                      refractory: num("f-refractory") } });
}));
$("play-end").addEventListener("click", () => act(() => api("POST", "/api/play/end")));
$("switch").addEventListener("pointerdown", (e) => { e.preventDefault(); api("POST", "/api/play/switch", { switch: 1, event: "press" }).catch(showError); });
$("switch").addEventListener("pointerup", () => { api("POST", "/api/play/switch", { switch: 1, event: "release" }).catch(showError); });
$("switch").addEventListener("keydown", (e) => {
  if (e.key === "Enter" && !e.repeat) api("POST", "/api/play/switch", { switch: 1, event: "press" }).catch(showError);
});
$("switch").addEventListener("keyup", (e) => {
  if (e.key === "Enter") api("POST", "/api/play/switch", { switch: 1, event: "release" }).catch(showError);
});
function refreshPlay(st) {
  const a = st.activity;
  const p = a && a.kind === "play" ? a.play : null;
  const live = a && a.kind === "play" && ["starting", "running", "stopping"].includes(a.status);
  $("play-setup").hidden = !!live;
  $("play-live").hidden = !live;
  $("switch").hidden = !(live && p && p.input === "page");
  if (p && p.state) setPlayState(p.state);
  if (p && p.task_path) view.setTask(p.task_path.x);
  if (a && a.kind === "play" && !live && p && p.summary) showSummary(p);
  else if (live) $("play-summary").hidden = true;
  if (!$("tasks").children.length) loadTasks().catch(showError);
}
function setPlayState(state) {
  const el = $("play-state");
  el.textContent = state;
  el.className = "state state-" + state;
}
function onPlayFrame(p) {
  if (p.state) setPlayState(p.state);
  if (p.task_path) view.setTask(p.task_path.x);
}
function onEvents(events) {
  const ol = $("events");
  for (const ev of events) {
    const li = document.createElement("li");
    li.className = ev.kind === "input" ? (ev.accepted ? "accepted" : "filtered") : "task";
    li.textContent = ev.text;
    ol.insertBefore(li, ol.firstChild);
    if (ev.state) setPlayState(ev.state);
    if (ev.task_path) view.setTask(ev.task_path.x);
  }
  while (ol.children.length > 200) ol.removeChild(ol.lastChild);
}
function showSummary(p) {
  $("play-summary").hidden = false;
  const tb = $("summary").querySelector("tbody");
  tb.innerHTML = "";
  for (const r of p.summary.tasks) {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${escapeHtml(r.name)}</td><td>${r.triggered}</td><td>${r.completed}</td><td>${r.stopped}</td>` +
      `<td>${r.tracking_error_mm == null ? "–" : r.tracking_error_mm.toFixed(2) + " mm"}</td>` +
      `<td>${r.toy_grams == null ? "–" : Math.round(r.toy_grams) + " g"}</td>`;
    tb.appendChild(tr);
  }
  $("log-link").href = "/api/play/log";
  $("log-link").hidden = !p.log;
}

connect();
