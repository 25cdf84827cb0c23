// archipel view: draws a live run (pushed by server-sent events) or a replayed log (frames
// picked with the slider) from the JSON endpoints of `archipel view`. Plotly draws the
// trajectories; hypervolume.js and front.js draw the other charts on canvases.
"use strict";

const $ = (id) => document.getElementById(id);
const view = {
  state: null, // /api/state
  frame: null, // replay: the frame index shown
  points: [], // hypervolume points shown: {t, islands: {id: hv}, merged}
  frontKey: null, // the archive version whose front is drawn
  front: null,
  pf: null, // the front as front.js draws it (typed arrays)
  selected: 0,
  playing: null,
};
const FRONT_EVERY_MS = 10000;
const PLAY_FRONT_MS = 2000;
const ISLAND_COLUMNS = ["id", "state", "alive", "gen", "evals", "front", "feasible", "pc1", "pc2", "hv", "migration", "inout"];
const HV_MANY_EVERY_MS = 5000; // with more than HV_LINES islands: redraw it at most this often
view.frontAt = 0;
const token = new URLSearchParams(location.search).get("token") || "";

function fmt(v, digits) {
  if (v === null || v === undefined || v === "NaN") return "-";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (typeof v === "number" && digits !== undefined) return v.toFixed(digits);
  return String(v);
}

function banner(id, text) {
  const el = $(id);
  el.hidden = !text;
  el.textContent = text || "";
}

async function getJSON(url) {
  const r = await fetch(url, { cache: "no-store" });
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r.json();
}

// -- start -------------------------------------------------------------------------------
async function start() {
  let st;
  try {
    st = await getJSON("/api/state");
  } catch (e) {
    banner("message", `cannot reach archipel view: ${e.message}`);
    return;
  }
  view.state = st;
  $("run").textContent = `run ${st.run || "?"}`;
  $("source").textContent = `${st.mode}: ${st.source}`;
  $("control-bar").hidden = !st.control;
  if (st.mode === "replay") startReplay(st);
  else startLive(st);
}

function startLive(st) {
  view.points = st.points || [];
  applyUpdate(st);
  const es = new EventSource("/api/stream");
  es.addEventListener("update", (ev) => {
    const u = JSON.parse(ev.data);
    if (u.point && (!view.points.length || view.points[view.points.length - 1].t !== u.point.t)) {
      view.points.push(u.point);
    }
    // draw only the newest update, once the browser is free: a slow page never falls behind
    const due = view.pending === undefined;
    view.pending = u;
    if (due) {
      setTimeout(() => {
        const latest = view.pending;
        view.pending = undefined;
        applyUpdate(latest);
      }, 0);
    }
  });
}

function applyUpdate(u) {
  if (!view.scene && view.state.scene) initScene(view.state.scene);
  banner("message", u.error || (u.loading ? "connecting to the run..." : ""));
  banner("note", u.note);
  document.body.dataset.state = u.error ? "error" : u.status ? "ready" : "loading";
  if (!u.status) return;
  showStatus(u.status, u.events || []);
  if ((u.status.islands || []).length <= HV_LINES || Date.now() - (view.hvAt || 0) >= HV_MANY_EVERY_MS) {
    view.hvAt = Date.now();
    requestAnimationFrame(drawHypervolume); // a task of its own, after the table's
  }
  if (u.front_version !== null && u.front_version !== view.frontKey && Date.now() - view.frontAt >= FRONT_EVERY_MS) {
    view.frontAt = Date.now(); // a live front changes often: redraw it at most this often
    loadFront(u.front_version, "");
  } else if (u.front_version === null) {
    $("front-info").textContent = "(no merged front received yet: the coordinator publishes it when it changes)";
  }
}

async function refreshScene() {
  const st = await getJSON("/api/state");
  view.state.scene = st.scene;
  if (st.scene) initScene(st.scene);
}

function startReplay(st) {
  if (st.loading) {
    banner("message", "reading the log...");
    const es = new EventSource("/api/stream");
    es.addEventListener("loaded", () => {
      es.close();
      getJSON("/api/state").then((s) => {
        view.state = { ...s, control: view.state.control };
        startReplay(view.state);
      });
    });
    return;
  }
  banner("message", st.error);
  banner("note", st.note);
  if (st.error) {
    document.body.dataset.state = "error";
    return;
  }
  if (st.scene) initScene(st.scene);
  const bar = $("replay-bar");
  bar.hidden = false;
  const slider = $("slider");
  slider.max = String(st.frames.length - 1);
  slider.value = slider.max;
  slider.addEventListener("input", () => showFrame(Number(slider.value)));
  $("play").addEventListener("click", togglePlay);
  showFrame(st.frames.length - 1);
  document.body.dataset.state = "ready";
}

function togglePlay() {
  const slider = $("slider");
  if (view.playing) {
    clearInterval(view.playing);
    view.playing = null;
    $("play").textContent = "play";
    showFrameFront();
    return;
  }
  const frames = view.state.frames;
  if (Number(slider.value) >= frames.length - 1) showFrame(0);
  let t = frames[view.frame].t;
  const tick = 100; // ms
  $("play").textContent = "pause";
  view.playing = setInterval(() => {
    t += (Number($("speed").value) * tick) / 1000;
    let i = view.frame;
    while (i < frames.length - 1 && frames[i + 1].t <= t) i += 1;
    if (i !== view.frame) showFrame(i);
    if (i >= frames.length - 1) togglePlay();
  }, tick);
}

function showFrame(i) {
  const st = view.state;
  const f = st.frames[i];
  view.frame = i;
  $("slider").value = String(i);
  $("replay-time").textContent = `${f.t.toFixed(1)} s of ${st.duration.toFixed(1)} s`;
  view.points = st.frames.slice(0, i + 1).map((s) => ({
    t: s.t,
    islands: Object.fromEntries(s.islands.map((r) => [r.id, r.hv])),
    merged: s.archive ? s.archive.hv : null,
  }));
  showStatus(f, st.events.filter((e) => e.time_s <= f.t));
  drawHypervolume();
  showFrameFront();
}

function showFrameFront() {
  // while playing, the front (the page's heaviest drawing) follows at most every PLAY_FRONT_MS
  const f = view.state.frames[view.frame];
  const version = f.archive ? f.archive.version : null;
  if (version === view.frontKey || (view.playing && Date.now() - view.frontAt < PLAY_FRONT_MS)) return;
  view.frontAt = Date.now();
  loadFront(version, `?frame=${view.frame}`);
}

// -- status, graph, events -----------------------------------------------------------------
function showStatus(st, events) {
  $("run-state").textContent = `${st.state}, ${fmt(st.elapsed_s, 1)} s, ${st.algorithm} on ${st.problem}`;
  // the table's rows and cells are kept and only changed text is set: rebuilding 64 rows a
  // second made the page lay itself out anew every time
  const body = $("islands").tBodies[0];
  const old = new Map([...body.rows].map((tr) => [tr.dataset.island, tr]));
  let maxGen = null;
  st.islands.forEach((r, at) => {
    let tr = old.get(r.id);
    old.delete(r.id);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.island = r.id;
      for (const name of ISLAND_COLUMNS) tr.insertCell().dataset.col = name;
    }
    if (body.rows[at] !== tr) body.insertBefore(tr, body.rows[at] || null);
    const lm = r.last_migration;
    const cells = [
      r.id,
      r.state + (r.paused && r.alive ? " (paused)" : ""),
      fmt(r.alive),
      fmt(r.gen),
      fmt(r.evals_per_s, 0),
      fmt(r.front_size),
      r.feasible_share === null || r.feasible_share === undefined ? "-" : `${(100 * r.feasible_share).toFixed(0)}%`,
      fmt(r.pc1, 3),
      fmt(r.pc2, 3),
      fmt(r.hv, 4),
      lm ? `gen ${lm.gen} <- ${lm.src}#${lm.batch}` : "-",
      `${r.batches_in}/${r.batches_out}`,
    ];
    cells.forEach((c, k) => {
      if (tr.cells[k].textContent !== c) tr.cells[k].textContent = c;
    });
    if (r.gen !== null && (maxGen === null || r.gen > maxGen)) maxGen = r.gen;
  });
  for (const tr of old.values()) tr.remove();
  $("shown-gen").textContent = maxGen === null ? "" : `(generation ${maxGen})`;
  $("shown-gen").dataset.gen = maxGen === null ? "" : String(maxGen);
  const a = st.archive || {};
  const contrib = Object.entries(a.contributors || {}).map(([k, v]) => `${k}:${v}`).join(" ");
  $("archive").textContent =
    `merged archive: ${fmt(a.size)} solutions (version ${fmt(a.version)}), hv ${fmt(a.hv, 6)}, from ${contrib || "-"}` +
    ((st.termination || {}).reason ? `; termination: ${st.termination.reason}` : "");
  drawGraph(st);
  const last = events.length ? JSON.stringify(events[events.length - 1]) + events.length : "";
  if (last === view.eventsKey) return; // the same events as drawn
  view.eventsKey = last;
  const ol = $("events");
  ol.replaceChildren();
  for (const e of events.slice(-200).reverse()) {
    const li = document.createElement("li");
    li.textContent = `${fmt(e.time_s, 1)} s  ${e.event}${e.island !== null && e.island !== undefined ? " " + e.island : ""}: ${e.reason}`;
    ol.appendChild(li);
  }
}

function drawGraph(st) {
  const svg = $("graph");
  const ns = "http://www.w3.org/2000/svg";
  svg.replaceChildren();
  const defs = document.createElementNS(ns, "defs");
  defs.innerHTML =
    '<marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto"><path d="M0,0 L10,5 L0,10 z" fill="#666"/></marker>';
  svg.appendChild(defs);
  const topo = st.topology || {};
  const ids = st.islands.map((r) => r.id);
  for (const m of topo.members || []) if (!ids.includes(m)) ids.push(m);
  const pos = {};
  ids.forEach((id, k) => {
    const a = (2 * Math.PI * k) / Math.max(1, ids.length) - Math.PI / 2;
    pos[id] = ids.length === 1 ? [0, 0] : [95 * Math.cos(a), 95 * Math.sin(a)];
  });
  const recent = new Set(st.islands.filter((r) => r.last_migration).map((r) => `${r.last_migration.src}->${r.id}`));
  for (const [s, d] of topo.edges || []) {
    if (!pos[s] || !pos[d]) continue;
    const [x1, y1] = pos[s];
    const [x2, y2] = pos[d];
    const len = Math.hypot(x2 - x1, y2 - y1) || 1;
    const [ux, uy] = [(x2 - x1) / len, (y2 - y1) / len];
    const bend = 12; // two directions of one pair stay apart
    const [mx, my] = [(x1 + x2) / 2 - uy * bend, (y1 + y2) / 2 + ux * bend];
    const p = document.createElementNS(ns, "path");
    p.setAttribute("d", `M${x1 + ux * 18},${y1 + uy * 18} Q${mx},${my} ${x2 - ux * 18},${y2 - uy * 18}`);
    p.setAttribute("class", recent.has(`${s}->${d}`) ? "edge recent" : "edge");
    svg.appendChild(p);
  }
  const alive = Object.fromEntries(st.islands.map((r) => [r.id, r.alive]));
  for (const id of ids) {
    const c = document.createElementNS(ns, "circle");
    c.setAttribute("cx", pos[id][0]);
    c.setAttribute("cy", pos[id][1]);
    c.setAttribute("r", 16);
    c.setAttribute("class", alive[id] ? "node" : "node dead");
    svg.appendChild(c);
    const t = document.createElementNS(ns, "text");
    t.setAttribute("x", pos[id][0]);
    t.setAttribute("y", pos[id][1]);
    t.textContent = id;
    svg.appendChild(t);
  }
  const m = st.migration || {};
  const edges = (topo.edges || []).map(([s, d]) => `${s}->${d}`).join(" ") || "none";
  $("topology").textContent = `${topo.kind || "?"} v${fmt(topo.version)}: ${edges}; every ${fmt(m.interval)} generations, ${fmt(m.size)} per batch (red: the last batch each island took)`;
}

// -- the merged front --------------------------------------------------------------------------
async function loadFront(version, query) {
  view.frontKey = version;
  let front;
  try {
    front = await getJSON(`/api/front${query}`);
  } catch (e) {
    $("front-info").textContent = `(cannot load the front: ${e.message})`;
    return;
  }
  if (!front || view.frontKey !== version) return;
  view.front = front;
  view.frontQuery = query;
  if (front.uav && !view.scene) await refreshScene(); // the run's problem was not known at start
  const n = front.F.length;
  $("front-info").textContent = n
    ? `(version ${front.version}, ${n} members, ${front.feasible.filter((f) => f).length} feasible; click a member to select it)`
    : "(empty)";
  document.body.dataset.frontVersion = String(front.version);
  if (view.selected >= n) view.selected = 0;
  drawFront();
  if (n) selectMember(view.selected, false);
}

function memberText(i) {
  const f = view.front;
  return f.objectives.map((name, k) => `${name} ${f.F[i][k].toPrecision(6)}`).join("<br>") + `<br>cv ${f.CV[i]}`;
}

function drawFront() {
  // the front's canvases (front.js) from typed arrays of it, the selection on top
  view.pf = frontArrays(view.front);
  paintFront(view.pf);
}

async function selectMember(i, redraw) {
  // the mark on the front at once; the member's text and plan once the server sends them
  view.selected = i;
  const sel = $("member");
  sel.dataset.selected = String(i);
  if (redraw) markSelected();
  const m = await getJSON(`/api/member?i=${i}${view.frontQuery ? "&" + view.frontQuery.slice(1) : ""}`);
  if (!m || view.selected !== i) return;
  sel.innerHTML = `selected member ${i}: ${memberText(i).replaceAll("<br>", ", ")}`;
  if (m.trajectories && view.scene) await drawTrajectories(m);
}

function samePlan(m) {
  // whether member m's trajectories are the ones drawn: a new archive version often keeps
  // the selected member's plan, and the scene (software WebGL: seconds) need not be redrawn
  const plan = JSON.stringify(m.trajectories);
  const same = plan === view.plan;
  view.plan = plan;
  return same;
}

// -- the UAV scene -----------------------------------------------------------------------------
function sphere(c, r) {
  const xs = [], ys = [], zs = [];
  const n = 16;
  for (let i = 0; i <= n / 2; i++) {
    const v = (Math.PI * i) / (n / 2);
    const rx = [], ry = [], rz = [];
    for (let j = 0; j <= n; j++) {
      const u = (2 * Math.PI * j) / n;
      rx.push(c[0] + r[0] * Math.cos(u) * Math.sin(v));
      ry.push(c[1] + r[1] * Math.sin(u) * Math.sin(v));
      rz.push(c[2] + r[2] * Math.cos(v));
    }
    xs.push(rx); ys.push(ry); zs.push(rz);
  }
  return { xs, ys, zs };
}

function initScene(scene) {
  view.scene = scene;
  $("uav").hidden = false;
}

const UAV_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"];

function sceneBase() {
  const sc = view.scene;
  const t = sc.terrain;
  const traces3d = [{ type: "surface", x: t.x, y: t.y, z: t.z, colorscale: "Earth", opacity: 0.85, showscale: false, name: "terrain", hoverinfo: "skip" }];
  for (const r of sc.radars) {
    const s = sphere(r.centre, r.radius);
    traces3d.push({ type: "surface", x: s.xs, y: s.ys, z: s.zs, opacity: 0.25, showscale: false,
      colorscale: [[0, "#f00"], [1, "#f00"]], name: "radar", hoverinfo: "skip" });
  }
  const traces2d = [{ type: "contour", x: t.x, y: t.y, z: t.z, colorscale: "Earth", showscale: false, hoverinfo: "skip", contours: { coloring: "heatmap" } }];
  const shapes = sc.radars.map((r) => ({ type: "circle", xref: "x", yref: "y",
    x0: r.centre[0] - r.radius[0], x1: r.centre[0] + r.radius[0], y0: r.centre[1] - r.radius[1], y1: r.centre[1] + r.radius[1], line: { color: "red", width: 2 } }));
  if (sc.weather) {
    shapes.push({ type: "rect", xref: "x", yref: "y", x0: sc.weather.min[0], x1: sc.weather.max[0], y0: sc.weather.min[1], y1: sc.weather.max[1], line: { color: "steelblue", dash: "dot", width: 2 } });
  }
  return { traces3d, traces2d, shapes };
}

function plotly() {
  // plotly.js (bundled with the plotly package, served by archipel view), loaded when a
  // scene is first drawn: a page without one never parses its 4.8 MB
  view.plotly = view.plotly || new Promise((resolve, reject) => {
    const s = document.createElement("script");
    s.src = "/static/plotly.min.js";
    s.onload = resolve;
    s.onerror = () => reject(new Error("cannot load plotly.js"));
    document.head.appendChild(s);
  });
  return view.plotly;
}

async function drawTrajectories(m) {
  if (!samePlan(m)) await drawScene(m);
  $("scene3d").dataset.member = String(m.index);
  $("scene3d").dataset.version = String(m.version);
}

async function drawScene(m) {
  await plotly();
  const sc = view.scene;
  view.base = view.base || sceneBase();
  const traces3d = [...view.base.traces3d];
  const traces2d = [...view.base.traces2d];
  const shapes = view.base.shapes;
  m.trajectories.forEach((pts, u) => {
    const colour = UAV_COLOURS[u % UAV_COLOURS.length];
    traces3d.push({ type: "scatter3d", mode: "lines", x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), z: pts.map((p) => p[2]), line: { width: 6, color: colour }, name: `UAV ${u + 1}` });
    traces2d.push({ type: "scatter", mode: "lines+markers", x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), line: { width: 2, color: colour }, marker: { size: 3 }, name: `UAV ${u + 1}` });
  });
  traces3d.push({ type: "scatter3d", mode: "markers", x: [sc.target[0]], y: [sc.target[1]], z: [sc.target[2]], marker: { size: 6, color: "#000", symbol: "diamond" }, name: "target" });
  traces2d.push({ type: "scatter", mode: "markers", x: [sc.target[0]], y: [sc.target[1]], marker: { size: 14, color: "#000", symbol: "star" }, name: "target" });
  const sp = sc.space;
  await Plotly.react("scene3d", traces3d, {
    margin: { t: 10, r: 0, b: 0, l: 0 },
    uirevision: "scene",
    scene: { xaxis: { range: sp.x, title: { text: "x (grid)" } }, yaxis: { range: sp.y, title: { text: "y (grid)" } },
      zaxis: { range: sp.z, title: { text: "z (m)" } }, aspectmode: "manual", aspectratio: { x: 1, y: 1, z: 0.5 } },
    legend: { x: 0, y: 1 },
  }, { displaylogo: false, responsive: true });
  await Plotly.react("top", traces2d, {
    margin: { t: 10, r: 10, b: 40, l: 50 },
    uirevision: "top",
    xaxis: { range: sp.x, title: { text: "x (grid)" } },
    yaxis: { range: sp.y, title: { text: "y (grid)" }, scaleanchor: "x" },
    shapes,
    showlegend: false,
  }, { displaylogo: false, responsive: true });
}

// -- control -----------------------------------------------------------------------------------
async function control(command) {
  const r = await fetch("/api/control", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ command, token }),
  });
  const reply = await r.json();
  $("control-reply").textContent = reply.message || (reply.ok ? "ok" : "refused");
  $("control-reply").dataset.ok = String(Boolean(reply.ok));
}

bindHypervolume();
bindFront();
for (const b of document.querySelectorAll("button.ctl")) {
  b.addEventListener("click", () => control(b.dataset.command));
}
start();
