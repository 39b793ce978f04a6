// Operator console: WebSocket client, fleet table, actions, map and plots.
// Every action is a request the server turns into the same bus command the CLI sends;
// the reply (ok or the error text) is shown in the banner and the log.
"use strict";

const HISTORY = 60; // s of plot history kept per drone
const st = { drones: {}, paths: {}, events: {}, coverage: null, selected: null, now: 0, names: [] };
let gains = [];
let ws = null, nextId = 1;
const pending = new Map();
let dirty = true;

function colourIndex(name) { const i = st.names.indexOf(name); return i < 0 ? 0 : i; }
const map = new ArenaMap(document.getElementById("map"), colourIndex);
const plotXte = new LivePlot(document.getElementById("plot-xte"), { window: HISTORY, unit: "cm", scale: 100, minSpan: 2, label: "cross-track error" });
const plotBat = new LivePlot(document.getElementById("plot-battery"), { window: HISTORY, unit: "V", minSpan: 0.2, label: "battery" });

// ---- connection ----------------------------------------------------------------------------
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${proto}//${location.host}/ws`);
  ws.onopen = () => setConn(true);
  ws.onclose = () => { setConn(false); for (const [, p] of pending) p.done({ ok: false, message: "connection to the console lost" }); pending.clear(); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const data = JSON.parse(ev.data);
    if (Array.isArray(data)) { for (const item of data) onBus(item.k, item.m); dirty = true; }
    else if (data.reply !== undefined) { const p = pending.get(data.reply); if (p) { pending.delete(data.reply); p.done(data); } }
  };
}

function setConn(up) {
  const el = document.getElementById("conn");
  el.textContent = up ? "connected" : "disconnected";
  el.className = "conn " + (up ? "up" : "down");
}

function send(payload, label) {
  return new Promise((resolve) => {
    if (!ws || ws.readyState !== WebSocket.OPEN) { const r = { ok: false, message: "not connected to the console" }; showReply(label, r); resolve(r); return; }
    const id = nextId++;
    pending.set(id, { done: (r) => { showReply(label, r); resolve(r); } });
    ws.send(JSON.stringify(Object.assign({ id }, payload)));
  });
}

function command(target, cmd, label) { return send({ op: "cmd", target, command: cmd }, label || `${target}: ${cmd.action}`); }

// ---- replies and alerts --------------------------------------------------------------------
function showReply(label, r) {
  const banner = document.getElementById("last-reply");
  banner.textContent = `${label} — ${r.ok ? "ok" : "refused"}: ${r.message}`;
  banner.className = "reply " + (r.ok ? "ok" : "err");
  logLine(`${label}: ${r.ok ? "ok" : "refused"}: ${r.message}`, r.ok ? "ok" : "err");
}

function logLine(text, cls) {
  const log = document.getElementById("log");
  const li = document.createElement("li");
  li.className = cls; li.textContent = text;
  log.insertBefore(li, log.firstChild);
  while (log.children.length > 200) log.removeChild(log.lastChild);
}

// ---- bus messages --------------------------------------------------------------------------
function drone(name) {
  if (!st.drones[name]) {
    st.drones[name] = { pose: null, state: null, hist: { t: [], xte: [], bat: [] } };
    st.names.push(name);
    st.names.sort();
    rebuildTable();
  }
  return st.drones[name];
}

function onBus(key, m) {
  switch (m.type) {
    case "gs.DronePose": drone(m.name).pose = m; break;
    case "gs.DroneState": {
      const d = drone(m.name); st.now = Math.max(st.now, m.t);
      if (!d.state || m.t >= d.state.t) d.state = m;
      const h = d.hist;
      let i = h.t.length; // history arrives first and in order; a late sample is put in its place
      while (i > 0 && h.t[i - 1] > m.t) i--;
      if (!(i > 0 && h.t[i - 1] === m.t)) { h.t.splice(i, 0, m.t); h.xte.splice(i, 0, m.cross_track_error); h.bat.splice(i, 0, m.battery_v); }
      while (h.t.length && h.t[0] < st.now - HISTORY) { h.t.shift(); h.xte.shift(); h.bat.shift(); }
      updateRow(m.name);
      break;
    }
    case "gs.Path": st.paths[m.name] = m; break;
    case "gs.EventStatus": st.events[m.id] = m; updateEvents(); break;
    case "gs.Coverage":
      st.coverage = m;
      document.getElementById("group-state").textContent = m.enabled ? "enabled" : "paused";
      break;
    case "gs.Regions": map.setRegions(m); break;
    case "gs.Arena": map.setArena(m); break;
    case "gs.Clock": st.now = Math.max(st.now, m.t); document.getElementById("clock").textContent = `t = ${m.t.toFixed(1)} s, tick p99 ${m.tick_p99_ms} ms`; break;
    case "gs.Alert":
      if (m.kind.startsWith("recording_")) setRecording(m);
      if (!key.endsWith("/alerts/recording")) logLine(`${m.severity} ${m.drone || "fleet"} ${m.kind}: ${m.text}`, `alert alert-${m.severity}`);
      break;
    default: break;
  }
}

function setRecording(m) {
  const el = document.getElementById("rec-state");
  const state = { recording_started: "on", recording_stopped: "off", recording_failed: "failed" }[m.kind] || "unknown";
  el.textContent = state === "on" ? "● on" : state === "failed" ? "FAILED" : state;
  el.className = `rec-state rec-${state}`;
  el.title = m.text;
}

// ---- fleet table ---------------------------------------------------------------------------
function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function rebuildTable() {
  const tbody = document.querySelector("#fleet tbody");
  tbody.textContent = "";
  for (const name of st.names) {
    const tr = el("tr", { "data-drone": name });
    const sw = el("span", { class: "swatch" }); sw.style.background = colourOf(colourIndex(name));
    const tdName = el("td", { class: "name" }); tdName.append(sw, name);
    tr.append(tdName);
    const ids = el("td", { class: "ids" }); ids.append(el("div", { class: "uri" }), el("div", { class: "body" }));
    tr.append(ids);
    for (const c of ["state", "battery", "link", "age", "task"]) tr.append(el("td", { class: c }));
    const act = el("td", { class: "actions" });
    const b = (label, action, cls) => { const x = el("button", { "data-action": action, class: cls || "" }, label); act.append(x); return x; };
    b("Take off", "takeoff").onclick = () => command(name, { action: "takeoff" });
    b("Land", "land").onclick = () => command(name, { action: "land" });
    b("E-stop", "estop", "estop").onclick = () => command(name, { action: "estop" });
    b("Gains", "gains-toggle").onclick = () => { const g = tbody.querySelector(`tr.gains[data-drone="${name}"]`); g.hidden = !g.hidden; };
    act.append(el("br"));
    const xs = ["x", "y", "z"].map((a) => { const i = el("input", { type: "number", step: "0.1", class: `goto-${a}`, placeholder: a, title: `${a} (m)` }); act.append(i); return i; });
    b("Go to", "goto").onclick = () => {
      const p = xs.map((i) => parseFloat(i.value));
      if (p.some((v) => !isFinite(v))) { showReply(`${name}: goto`, { ok: false, message: "enter x, y and z in metres" }); return; }
      command(name, { action: "goto", position: p });
    };
    tr.append(act);
    tr.querySelector("td.name").onclick = () => select(name);
    tbody.append(tr);
    const gtr = el("tr", { class: "gains", "data-drone": name }); gtr.hidden = true;
    const gtd = el("td", { colspan: "8" });
    for (const g of gains) {
      const lab = el("label", {}, g + " ");
      lab.append(el("input", { type: "number", step: "any", "data-gain": g }));
      gtd.append(lab);
    }
    const set = el("button", { "data-action": "gains" }, "Set gains");
    set.onclick = () => {
      const values = {};
      for (const i of gtd.querySelectorAll("input[data-gain]")) if (i.value !== "") values[i.dataset.gain] = parseFloat(i.value);
      if (!Object.keys(values).length) { showReply(`${name}: gains`, { ok: false, message: "enter at least one gain" }); return; }
      command(name, { action: "gains", gains: values });
    };
    gtd.append(set);
    gtr.append(gtd);
    tbody.append(gtr);
    updateRow(name);
  }
}

function select(name) {
  st.selected = name;
  document.querySelectorAll("#fleet tr[data-drone]").forEach((r) => r.classList.toggle("selected", r.dataset.drone === name && !r.classList.contains("gains")));
  document.getElementById("selected").textContent = name;
  dirty = true;
}

function updateRow(name) {
  const tr = document.querySelector(`#fleet tr[data-drone="${name}"]:not(.gains)`);
  const d = st.drones[name];
  if (!tr || !d || !d.state) return;
  const s = d.state;
  const set = (c, v) => { const td = tr.querySelector(`.${c}`); if (td.textContent !== v) td.textContent = v; };
  set("uri", s.uri); set("body", s.mocap_body); set("state", s.state); set("task", s.task || "");
  tr.querySelector("td.state").className = `state state-${s.state}`;
  set("battery", `${s.battery_v.toFixed(2)} V`);
  set("link", s.connected ? `${Math.round(s.link_quality <= 1 ? s.link_quality * 100 : s.link_quality)} %` : "no link");
  set("age", d.pose ? `${(d.pose.pose_age * 1000).toFixed(0)} ms` : "–");
}

function updateEvents() {
  const tbody = document.querySelector("#events tbody");
  tbody.textContent = "";
  const evs = Object.values(st.events).sort((a, b) => b.arrival - a.arrival).slice(0, 30);
  for (const e of evs) {
    const tr = el("tr", { "data-event": e.id });
    const cells = [e.id, e.position.map((v) => v.toFixed(2)).join(", "), e.m, `${e.service} s`, e.status,
                   e.uavs.join(", "), e.waiting_time >= 0 ? `${e.waiting_time.toFixed(1)} s` : "–"];
    for (const c of cells) tr.append(el("td", {}, String(c)));
    tbody.append(tr);
  }
}

// ---- map interaction -----------------------------------------------------------------------
document.getElementById("map").addEventListener("click", (ev) => {
  const r = ev.target.getBoundingClientRect();
  const px = (ev.clientX - r.left) * (ev.target.width / r.width), py = (ev.clientY - r.top) * (ev.target.height / r.height);
  const [x, y] = map.toWorld(px, py);
  if (!map.inside(x, y)) return;
  const mode = document.querySelector('input[name="clickmode"]:checked').value;
  const pos = [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
  if (mode === "goto") {
    if (!st.selected) { showReply("go to", { ok: false, message: "select a drone first (click its name in the table)" }); return; }
    const d = st.drones[st.selected];
    const z = d && d.state && d.state.target ? d.state.target[2] : 0.5;
    command(st.selected, { action: "goto", position: [pos[0], pos[1], Math.max(z, 0.3)] });
    return;
  }
  const m = parseInt(document.getElementById("event-m").value, 10);
  const service = parseFloat(document.getElementById("event-service").value);
  const dim = map.arena ? map.arena.size.length : 2;
  const position = dim === 3 ? [pos[0], pos[1], 0.0] : pos;
  send({ op: "event", request: { position, m, service } }, `event at (${pos[0]}, ${pos[1]}) m=${m}`);
});
document.getElementById("show-z1").onchange = (e) => { map.showZ1 = e.target.checked; dirty = true; };
document.getElementById("show-z2").onchange = (e) => { map.showZ2 = e.target.checked; dirty = true; };

// ---- header buttons ------------------------------------------------------------------------
document.getElementById("estop-all").onclick = () => command("fleet", { action: "estop" }, "EMERGENCY STOP ALL");
document.getElementById("group-enable").onclick = () => command("fleet", { action: "group", args: { enabled: true } }, "group system: enable");
document.getElementById("group-pause").onclick = () => command("fleet", { action: "group", args: { enabled: false } }, "group system: pause");
document.getElementById("rec-start").onclick = () => command("fleet", { action: "recording", args: { on: true } }, "recording: start");
document.getElementById("rec-stop").onclick = () => command("fleet", { action: "recording", args: { on: false } }, "recording: stop");
document.querySelectorAll("nav .tab").forEach((t) => t.onclick = () => {
  document.querySelectorAll("nav .tab").forEach((x) => x.classList.toggle("active", x === t));
  document.querySelectorAll(".view").forEach((v) => v.classList.toggle("active", v.id === `view-${t.dataset.view}`));
  dirty = true;
});

// ---- rendering -----------------------------------------------------------------------------
function render() {
  if (dirty) {
    dirty = false;
    map.draw(st);
    for (const id of ["map-legend", "plot-legend"]) {
      const box = document.getElementById(id);
      if (box.childElementCount !== st.names.length) {
        box.textContent = "";
        for (const n of st.names) {
          const sw = el("span", { class: "swatch" }); sw.style.background = colourOf(colourIndex(n));
          const item = el("span"); item.append(sw, n); box.append(item);
        }
      }
    }
    if (document.getElementById("view-plots").classList.contains("active")) {
      const series = (f) => st.names.map((n) => ({ colour: colourOf(colourIndex(n)), t: st.drones[n].hist.t, v: st.drones[n].hist[f] }));
      plotXte.draw(series("xte"), st.now);
      plotBat.draw(series("bat"), st.now);
    }
  }
  requestAnimationFrame(render);
}

fetch("api/info").then((r) => r.json()).then((info) => { gains = info.gains || []; rebuildTable(); }).catch(() => {});
connect();
requestAnimationFrame(render);
window.consoleState = st;
window.consolePlots = { xte: plotXte, battery: plotBat };
window.consoleMap = map;
