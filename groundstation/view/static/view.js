// Tailbot live view: plain JS + SVG, no build step. Arena units are metres; the SVG's world group
// flips y so that every transform below is in the arena's own frame (x right, y up, θ counter-clockwise).
"use strict";
const NS = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token") || "";
const COLOURS = ["#1e5ac8", "#dc8c1e", "#3caa3c", "#b43ca0"];
const TRAIL = 400;                       // points kept per trail
const view = { scene: null, mode: "live", control: false, ws: null, trails: {}, plan: null, k: -1,
               carIndex: {}, events: [], replay: null, playing: false, lastState: null };

function el(tag, attrs, parent) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
const f4 = (v) => Number(v).toFixed(4);
const deg = (th) => (th * 180 / Math.PI).toFixed(2);

// ------------------------------------------------------------------------------------------ scene
function drawScene(sc) {
  const svg = $("arena");
  const [w, h] = sc.arena.size, m = 0.15;
  svg.setAttribute("viewBox", `${-w / 2 - m} ${-h / 2 - m} ${w + 2 * m} ${h + 2 * m}`);
  svg.innerHTML = "";
  const world = el("g", { id: "world", transform: "scale(1,-1)" }, svg);
  const stat = el("g", { id: "static" }, world);
  el("rect", { x: -w / 2, y: -h / 2, width: w, height: h, fill: "#fafafa", stroke: "#333", "stroke-width": 0.02 }, stat);
  for (let x = Math.ceil(-w / 2); x <= w / 2; x++)
    el("line", { x1: x, y1: -h / 2, x2: x, y2: h / 2, stroke: "#e4e4e4", "stroke-width": 0.005 }, stat);
  for (let y = Math.ceil(-h / 2); y <= h / 2; y++)
    el("line", { x1: -w / 2, y1: y, x2: w / 2, y2: y, stroke: "#e4e4e4", "stroke-width": 0.005 }, stat);
  for (const poly of sc.arena.obstacles)
    el("polygon", { class: "obstacle", points: poly.map((p) => p.join(",")).join(" "), fill: "#777" }, stat);
  for (const g of sc.goals) {
    el("circle", { class: "goal", "data-id": g.id, cx: g.position[0], cy: g.position[1], r: g.radius,
                   fill: "rgba(60,170,60,0.12)", stroke: "#3a3", "stroke-width": 0.01 }, stat);
  }
  for (const mk of sc.markers)
    el("rect", { class: "marker", x: mk.position[0] - mk.size / 2, y: mk.position[1] - mk.size / 2,
                 width: mk.size, height: mk.size, fill: "none", stroke: "#555", "stroke-width": 0.006 }, stat);
  el("g", { id: "plan-layer" }, world);
  el("g", { id: "trails" }, world);
  el("g", { id: "chains" }, world);
  el("g", { id: "truth" }, world);
  el("g", { id: "entities" }, world);
  const labels = el("g", { id: "labels", "font-size": 0.07, "font-family": "sans-serif" }, svg);
  for (const g of sc.goals) label(labels, g.id, g.position[0] + 0.05, g.position[1] + 0.05, "#2a2");
  for (const mk of sc.markers) label(labels, "m" + mk.id, mk.position[0] + 0.06, mk.position[1] - 0.06, "#777");
  sc.cars.forEach((c, i) => { view.carIndex[c.id] = i; });
  $("scene-name").textContent = sc.name;
}
function label(parent, text, x, y, fill) {
  const t = el("text", { x: x, y: -y, fill: fill || "#222" }, parent);
  t.textContent = text;
  return t;
}

function entity(id, isCar) {
  let g = document.querySelector(`#entities [data-id="${id}"]`);
  if (g) return g;
  const layer = $("entities");
  g = el("g", { class: isCar ? "car" : "object", "data-id": id }, layer);
  if (isCar) {
    const col = COLOURS[(view.carIndex[id] ?? 0) % COLOURS.length];
    el("rect", { x: -0.15, y: -0.1, width: 0.3, height: 0.2, rx: 0.03, fill: col, stroke: "#111", "stroke-width": 0.008 }, g);
    el("line", { x1: 0, y1: 0, x2: 0.15, y2: 0, stroke: "#fff", "stroke-width": 0.02 }, g);
  } else {
    const o = (view.scene.objects.find((x) => x.id === id)) || { size: 0.075 };
    el("circle", { r: o.size, fill: "#d33", stroke: "#611", "stroke-width": 0.008 }, g);
    el("line", { x1: 0, y1: 0, x2: o.size, y2: 0, stroke: "#fff", "stroke-width": 0.01 }, g);
  }
  const o = view.scene.objects.find((x) => x.id === id);
  const text = id + (o && o.labels && o.labels.length ? ` [${o.labels.join(",")}]` : "");
  const lab = label($("labels"), text, 0, 0, isCar ? "#123" : "#611");
  lab.setAttribute("data-for", id);
  return g;
}
function isCar(id) { return id in view.carIndex; }

function placeEntity(id, p, captured) {
  const g = entity(id, isCar(id));
  g.setAttribute("transform", `translate(${f4(p[0])} ${f4(p[1])}) rotate(${deg(p[2])})`);
  g.setAttribute("data-captured", captured == null ? "" : captured);
  const lab = document.querySelector(`#labels [data-for="${id}"]`);
  if (lab) { lab.setAttribute("x", p[0] + 0.12); lab.setAttribute("y", -p[1] - 0.12); }
}

function setTrails(trails) {
  const layer = $("trails");
  for (const [id, pts] of Object.entries(trails)) {
    let pl = layer.querySelector(`[data-id="${id}"]`);
    if (!pl) pl = el("polyline", { "data-id": id, fill: "none", "stroke-width": 0.01,
      stroke: isCar(id) ? COLOURS[(view.carIndex[id] ?? 0) % COLOURS.length] : "#b478dc", opacity: 0.6 }, layer);
    pl.setAttribute("points", pts.map((p) => `${f4(p[0])},${f4(p[1])}`).join(" "));
  }
}
function pushTrail(id, p) {
  const tr = view.trails[id] || (view.trails[id] = []);
  const last = tr[tr.length - 1];
  if (!last || Math.hypot(last[0] - p[0], last[1] - p[1]) > 0.005) tr.push([p[0], p[1]]);
  if (tr.length > TRAIL) tr.shift();
}

function drawTruth(truth) {
  const chains = $("chains"), tl = $("truth");
  if (!truth) { chains.innerHTML = ""; tl.innerHTML = ""; return; }
  for (const [rid, pts] of Object.entries(truth.chains || {})) {
    let pl = chains.querySelector(`[data-id="${rid}"]`);
    if (!pl) pl = el("polyline", { class: "chain", "data-id": rid, fill: "none", stroke: "#222", "stroke-width": 0.012 }, chains);
    pl.setAttribute("points", pts.map((p) => `${f4(p[0])},${f4(p[1])}`).join(" "));
  }
  for (const [id, p] of Object.entries(truth.poses || {})) {
    let g = tl.querySelector(`[data-id="${id}"]`);
    if (!g) {
      g = el("g", { class: "true-pose", "data-id": id }, tl);
      if (isCar(id)) el("rect", { x: -0.15, y: -0.1, width: 0.3, height: 0.2, fill: "none", stroke: "#090", "stroke-dasharray": "0.02 0.015", "stroke-width": 0.008 }, g);
      else el("circle", { r: 0.08, fill: "none", stroke: "#090", "stroke-dasharray": "0.02 0.015", "stroke-width": 0.008 }, g);
    }
    g.setAttribute("transform", `translate(${f4(p[0])} ${f4(p[1])}) rotate(${deg(p[2])})`);
  }
}

// ------------------------------------------------------------------------------------------ plan
// a step whose predicted collision probability is at least this is drawn red (a 1-in-20 chance is what
// Figure 3.15's Path-1 takes several times over; Path-2's steps stay below it)
const RISKY = 0.05;
function riskText(r) { return r < 0.005 ? "&lt;1 %" : `${(100 * r).toFixed(0)} %`; }
function setPlan(plan) { view.plan = plan; view.k = -1; drawPlan(); }
function drawPlan() {
  const layer = $("plan-layer");
  layer.innerHTML = "";
  const box = $("plan");
  const plan = view.plan;
  if (!plan) { box.innerHTML = "<h2>Plan</h2><i>no plan yet</i>"; return; }
  const prims = plan.primitives || [];
  let html = "<h2>Plan</h2>";
  const costs = plan.costs || {};
  if (prims.length && typeof costs.safety === "number") {
    // J3 (issue 29): the summed predicted collision probability of the object's, car's and tail's paths
    html += `<p class="plan-costs">${costs.time.toFixed(0)} s predicted · collision risk ${riskText(costs.safety)}</p>`;
  }
  if (prims.length) {
    const pts = [prims[0].object_before].concat(prims.map((p) => p.object_after)).filter(Boolean);
    el("polyline", { class: "plan-path", fill: "none", stroke: "#7b1fa2", "stroke-width": 0.012, "stroke-dasharray": "0.04 0.02",
                     points: pts.map((p) => `${f4(p[0])},${f4(p[1])}`).join(" ") }, layer);
    prims.forEach((p, i) => {
      const s = p.spread || [0, 0];
      const risky = (p.risk || 0) >= RISKY;
      if (p.object_after) el("ellipse", { class: risky ? "spread risky" : "spread", cx: p.object_after[0],
        cy: p.object_after[1], rx: Math.max(0.01, s[0]), ry: Math.max(0.01, s[1]),
        fill: risky ? "rgba(211,47,47,0.10)" : "rgba(123,31,162,0.08)", stroke: risky ? "#d32f2f" : "#7b1fa2",
        "stroke-width": 0.005, opacity: i < view.k ? 0.3 : 1 }, layer);
    });
    html += "<ol>" + prims.map((p, i) => `<li class="${i === view.k ? "bad" : ""}">${p.name}` +
      (p.rotation ? ` ${p.rotation}` : "") + (p.duration ? ` · ${p.duration.toFixed(1)} s` : "") +
      (typeof p.risk === "number" ? ` · <span class="risk${p.risk >= RISKY ? " risky" : ""}">risk ${riskText(p.risk)}</span>` : "") +
      (i === view.k ? ` <b>running</b> <span id="prim-progress"></span>` : i < view.k ? " ✓" : "") + "</li>").join("") + "</ol>";
  } else if (plan.steps) {
    html += "<ol>" + plan.steps.map((s, i) => `<li class="${i === view.k ? "bad" : ""}">${s.op || "step"} ` +
      `${(s.robots || []).join("+")} ${(s.objects || []).join(",")}</li>`).join("") + "</ol>";
  }
  box.innerHTML = html;
}

// ------------------------------------------------------------------------------------------ events
function eventText(e) {
  const skip = new Set(["t", "kind", "plan"]);
  const parts = Object.entries(e).filter(([k]) => !skip.has(k)).map(([k, v]) =>
    `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`);
  return `${Number(e.t).toFixed(2)} ${e.kind} ${parts.join(" ")}`.slice(0, 300);
}
function addEvents(evs) {
  const ol = $("events");
  for (const e of evs) {
    view.events.push(e);
    if (e.kind === "plan" && e.plan) setPlan(e.plan);
    if (e.kind === "dispatch") { view.k = e.k != null ? e.k - 1 : (e.step != null ? e.step : view.k); drawPlan(); }
    if (e.kind === "stop_acknowledged") showAck(e);
    const li = document.createElement("li");
    li.textContent = eventText(e);
    li.className = /fault|fail|lost|stop|interrupt|emergency/.test(e.kind) ? "stop" : "";
    li.dataset.kind = e.kind;
    ol.appendChild(li);
  }
  ol.scrollTop = ol.scrollHeight;
}
function showAck(e) {
  const s = $("status");
  const cars = e.cars || {};
  const txt = Object.entries(cars).map(([c, ok]) => `${c}: ${ok ? "ACK" : "no answer"}`).join(", ");
  let p = $("ack");
  if (!p) { p = document.createElement("p"); p.id = "ack"; s.appendChild(p); }
  p.className = Object.values(cars).every(Boolean) ? "ok" : "bad";
  p.textContent = `stop acknowledged — ${txt || e.acked}`;
}

// ------------------------------------------------------------------------------------------ state
function render(st) {
  view.lastState = st;
  $("clock").textContent = `t = ${Number(st.t).toFixed(2)} s`;
  $("clock").dataset.t = st.t;
  for (const [id, p] of Object.entries(st.poses || {})) { placeEntity(id, p, (st.captured || {})[id]); pushTrail(id, p); }
  setTrails(view.trails);
  drawTruth(st.truth);
  if (st.cars) drawCars(st.cars);
  const s = $("status");
  let line = $("exec-line");
  if (!line) { line = document.createElement("div"); line.id = "exec-line"; s.prepend(line); }
  line.textContent = st.executive || "";
  if (st.ended) {
    let p = $("ended");
    if (!p) { p = document.createElement("p"); p.id = "ended"; s.appendChild(p); }
    p.className = st.ended.kind === "done" ? "ok" : "bad";
    p.textContent = `run ended (${st.ended.kind}): ${st.ended.reason}`;
  }
}
function drawCars(cars) {
  // rows are built once per car and only their cells updated, so a stop button is never replaced
  // under the operator's pointer by the next snapshot
  let table = $("cars-table");
  if (!table) {
    $("cars").innerHTML = "<h2>Cars</h2><table id=\"cars-table\"><tr><th>car</th><th>armed</th><th>mode</th>" +
      "<th>script</th><th>link</th><th>signing</th><th>failsafe</th><th></th></tr></table>";
    table = $("cars-table");
  }
  for (const [c, s] of Object.entries(cars)) {
    let tr = table.querySelector(`tr[data-car="${c}"]`);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.car = c;
      tr.innerHTML = `<td><b>${c}</b></td><td class="armed"></td><td class="mode"></td><td class="script"></td>` +
        `<td class="link"></td><td class="signing"></td><td class="failsafe"></td>` +
        `<td><button class="stop car-stop" data-car="${c}">stop ${c}</button></td>`;
      table.appendChild(tr);
    }
    const cell = (k) => tr.querySelector("td." + k);
    cell("armed").textContent = s.armed ? "armed" : "disarmed";
    cell("armed").className = "armed" + (s.armed ? " ok" : "");
    cell("mode").textContent = `${s.mode}/${s.status}`;
    cell("script").textContent = s.script ? `${s.script.id} ${s.script.state} ${s.script.segment}/${s.script.segments}` +
      ` ${(100 * s.script.progress).toFixed(0)}%` : "-";
    const l = s.link;
    cell("link").textContent = `${l.pps} pkt/s, loss ${(100 * l.loss).toFixed(1)}%, ` +
      `hb ${l.heartbeat_age == null ? "-" : l.heartbeat_age.toFixed(1) + " s"}`;
    cell("signing").textContent = s.signed ? "signed" : "unsigned";
    cell("failsafe").textContent = s.failsafe;
    cell("failsafe").className = "failsafe " + (s.failsafe === "ok" ? "ok" : "bad");
    tr.querySelector("button.car-stop").disabled = !(view.control && view.mode === "live");
  }
  const pp = $("prim-progress");
  const first = Object.values(cars)[0];
  if (pp && first && first.script) pp.textContent = `${(100 * first.script.progress).toFixed(0)}%`;
}

// ------------------------------------------------------------------------------------------ control
function sendStop(car) {
  if (!view.ws || view.ws.readyState !== 1) return;
  view.ws.send(JSON.stringify({ type: "stop", car: car || null }));
}
document.addEventListener("click", (ev) => {
  const b = ev.target.closest("button.car-stop");
  if (b && !b.disabled) sendStop(b.dataset.car);
});
$("stop-all").addEventListener("click", () => sendStop(null));
function setControl(on) {
  view.control = on;
  $("stop-all").disabled = !on || view.mode !== "live";
  $("access").textContent = view.mode !== "live" ? "replay" : on ? "control" : "read-only";
  $("access").className = "badge" + (on && view.mode === "live" ? " control" : "");
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws?token=${encodeURIComponent(token)}`);
  view.ws = ws;
  ws.onmessage = (m) => {
    const msg = JSON.parse(m.data);
    if (msg.type === "hello") setControl(msg.control);
    else if (msg.type === "state") render(msg.state);
    else if (msg.type === "events") addEvents(msg.events);
    else if (msg.type === "refused") addEvents([{ t: view.lastState ? view.lastState.t : 0, kind: "refused", reason: msg.reason }]);
    else if (msg.type === "stop_requested") $("stop-all").textContent = msg.car ? "STOP ALL" : "STOPPING…";
  };
  ws.onclose = () => {
    $("access").textContent = "disconnected";
    $("access").className = "badge";
    $("stop-all").disabled = true;
    for (const b of document.querySelectorAll("button.car-stop")) b.disabled = true;
  };
}

// ------------------------------------------------------------------------------------------ replay
function replayAt(i) {
  const r = view.replay;
  i = Math.max(0, Math.min(r.frames.length - 1, i));
  $("slider").value = i;
  const fr = r.frames[i];
  view.trails = {};
  const from = Math.max(0, i - TRAIL);
  for (let j = from; j <= i; j++) for (const [id, p] of Object.entries(r.frames[j].poses)) pushTrail(id, p);
  render({ t: fr.t, poses: fr.poses, captured: fr.captured, cars: null, executive: "", ended: i === r.frames.length - 1 ? r.ended : null });
  $("replay-t").textContent = `${fr.t.toFixed(2)} / ${r.frames[r.frames.length - 1].t.toFixed(2)} s`;
  const upto = r.events.filter((e) => e.t <= fr.t);
  $("events").innerHTML = ""; view.events = []; view.plan = null;
  addEvents(upto);
  if (!view.plan) drawPlan();
}
function startReplay(doc) {
  view.replay = doc;
  $("replay").hidden = false;
  $("slider").max = Math.max(0, doc.frames.length - 1);
  $("slider").addEventListener("input", () => replayAt(Number($("slider").value)));
  $("play").addEventListener("click", () => { view.playing = !view.playing; $("play").textContent = view.playing ? "❚❚" : "▶"; });
  let wall = performance.now();
  setInterval(() => {
    const now = performance.now(), dt = (now - wall) / 1000;
    wall = now;
    if (!view.playing || !doc.frames.length) return;
    const i = Number($("slider").value);
    const target = doc.frames[i].t + dt * Number($("speed").value);
    let j = i;
    while (j + 1 < doc.frames.length && doc.frames[j + 1].t <= target) j++;
    if (j === doc.frames.length - 1) { view.playing = false; $("play").textContent = "▶"; }
    if (j !== i) replayAt(j);
  }, 100);
  if (doc.frames.length) replayAt(0);
  if (!doc.frames.length) addEvents(doc.events);
}

// ------------------------------------------------------------------------------------------ camera
$("frame-btn").addEventListener("click", async () => {
  const img = $("frame");
  const r = await fetch(`/api/frame.jpg?token=${encodeURIComponent(token)}&n=${Date.now()}`);
  if (!r.ok) { $("frame-btn").textContent = `camera frame: ${await r.text()}`; return; }
  img.src = URL.createObjectURL(await r.blob());
  img.hidden = false;
});

// ------------------------------------------------------------------------------------------ start
(async function main() {
  const info = await (await fetch(`/api/scene?token=${encodeURIComponent(token)}`)).json();
  view.scene = info.scene;
  view.mode = info.mode;
  $("mode").textContent = info.mode === "replay" ? "replay" : "live";
  drawScene(info.scene);
  for (const o of info.scene.objects) placeEntity(o.id, o.pose, null);
  for (const c of info.scene.cars) placeEntity(c.id, c.pose, null);
  setControl(info.control);
  drawPlan();
  if (info.mode === "replay") startReplay(await (await fetch("/api/replay")).json());
  else connect();
  document.body.dataset.ready = "1";
})();
