// archipel view: the merged front on 2-D canvases, parallel coordinates and a scatter matrix.
// A canvas draws thousands of members in milliseconds where SVG lines or software WebGL took
// a second; the selected member is drawn alone on a second canvas above the first.
"use strict";

const LINE = ["rgba(150,150,150,0.35)", "rgba(70,110,180,0.35)"]; // infeasible, feasible
const DOT = [0xffbbbbbb, 0xff886644]; // #bbb, #468 as RGBA bytes read little-endian
const SELECTED = "#d40";
const PC_CHUNK = 200; // members drawn a task: a large front is drawn over a few frames

function frontArrays(front) {
  // the front as flat typed arrays (row-major n x m) with each objective's range
  const n = front.F.length, m = front.objectives.length;
  const F = new Float64Array(n * m);
  const lo = new Float64Array(m).fill(Infinity), hi = new Float64Array(m).fill(-Infinity);
  front.F.forEach((row, i) => row.forEach((v, k) => {
    F[i * m + k] = v;
    if (v < lo[k]) lo[k] = v;
    if (v > hi[k]) hi[k] = v;
  }));
  const feasible = Uint8Array.from(front.feasible, (ok) => (ok ? 1 : 0));
  const order = Int32Array.from({ length: n }, (_, i) => i).sort((a, b) => feasible[a] - feasible[b]);
  return { n, m, F, lo, hi, feasible, order, names: front.objectives, version: front.version };
}

function scaled(pf, i, k) {
  // member i's objective k in the front's range: 0 the lowest seen, 1 the highest
  const span = pf.hi[k] - pf.lo[k];
  return span > 0 ? (pf.F[i * pf.m + k] - pf.lo[k]) / span : 0.5;
}

// -- parallel coordinates ----------------------------------------------------------------------
function pcGeometry(pf, w, h) {
  const l = 60, r = 40, t = 10, b = 44;
  return {
    x: (k) => l + (pf.m > 1 ? (k * (w - l - r)) / (pf.m - 1) : (w - l - r) / 2),
    y: (v) => t + ((1.05 - v) / 1.1) * (h - t - b), // 0 (the lowest seen) at the bottom
    l, b, h,
  };
}

function drawParcoords(pf) {
  const L = layers("parcoords");
  const ctx = canvas2d(L.base, L.w, L.h);
  const g = pcGeometry(pf, L.w, L.h);
  view.pcGeometry = g;
  ctx.strokeStyle = "#999";
  ctx.fillStyle = "#222";
  ctx.textAlign = "center";
  for (let k = 0; k < pf.m; k++) {
    ctx.beginPath();
    ctx.moveTo(g.x(k), g.y(1.05));
    ctx.lineTo(g.x(k), g.y(-0.05));
    ctx.stroke();
    ctx.fillText(pf.names[k], g.x(k), L.h - g.b + 18);
    ctx.fillText(pf.n ? `${short(pf.lo[k])}..${short(pf.hi[k])}` : "", g.x(k), L.h - g.b + 34);
  }
  ctx.textAlign = "right";
  for (const v of [0, 0.5, 1]) ctx.fillText(String(v), g.l - 8, g.y(v) + 4);
  ctx.save();
  ctx.translate(16, g.y(0.5));
  ctx.rotate(-Math.PI / 2);
  ctx.textAlign = "center";
  ctx.fillText("normalised (0 best seen)", 0, 0);
  ctx.restore();
  // one stroke a member, so lines that gather darken as they would on paper; infeasible
  // members first (under the others), PC_CHUNK members an animation frame
  const order = pf.order;
  const run = (view.pcRun = (view.pcRun || 0) + 1);
  delete L.el.dataset.members;
  let next = 0;
  const chunk = () => {
    if (run !== view.pcRun) return; // a newer front or size took over
    ctx.lineWidth = 1;
    for (const end = Math.min(pf.n, next + PC_CHUNK); next < end; next++) {
      const i = order[next];
      ctx.strokeStyle = LINE[pf.feasible[i]];
      ctx.beginPath();
      for (let k = 0; k < pf.m; k++) ctx[k ? "lineTo" : "moveTo"](g.x(k), g.y(scaled(pf, i, k)));
      ctx.stroke();
    }
    if (next < pf.n) requestAnimationFrame(chunk);
    else drawnAll(L.el, pf);
  };
  requestAnimationFrame(chunk); // the members in tasks of their own, after the axes
}

function drawnAll(el, pf) {
  // a plot that holds every member of the front says so (tests and the benchmark wait on it)
  el.dataset.members = String(pf.n);
  el.dataset.version = String(pf.version);
}

function pcNear(pf, x, y) {
  // the member whose line passes nearest to (x, y), if within HIT_PX
  const g = view.pcGeometry;
  let best = null, bd = HIT_PX * HIT_PX;
  for (let i = 0; i < pf.n; i++) {
    for (let k = 0; k + 1 < pf.m; k++) {
      const x0 = g.x(k), x1 = g.x(k + 1);
      if (x < x0 - HIT_PX || x > x1 + HIT_PX) continue;
      const y0 = g.y(scaled(pf, i, k)), y1 = g.y(scaled(pf, i, k + 1));
      const dx = x1 - x0, dy = y1 - y0;
      const s = Math.max(0, Math.min(1, ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)));
      const d = (x0 + s * dx - x) ** 2 + (y0 + s * dy - y) ** 2;
      if (d < bd) [best, bd] = [i, d];
    }
  }
  return best;
}

// -- scatter matrix ----------------------------------------------------------------------------
function smGeometry(pf, w, h) {
  const l = 60, r = 10, t = 10, b = 30, pad = 6;
  const cw = (w - l - r) / pf.m, ch = (h - t - b) / pf.m;
  return {
    x: (j, v) => l + j * cw + pad + v * (cw - 2 * pad), // column j: objective j across
    y: (i, v) => t + i * ch + pad + (1 - v) * (ch - 2 * pad), // row i: objective i up
    cell: (x, y) => [Math.floor((y - t) / ch), Math.floor((x - l) / cw)],
    l, t, cw, ch,
  };
}

function drawSplom(pf) {
  const L = layers("splom");
  const ctx = canvas2d(L.base, L.w, L.h);
  const g = smGeometry(pf, L.w, L.h);
  view.smGeometry = g;
  ctx.textAlign = "center";
  for (let i = 0; i < pf.m; i++) {
    for (let j = 0; j < pf.m; j++) {
      const x0 = g.l + j * g.cw, y0 = g.t + i * g.ch;
      ctx.strokeStyle = "#ddd";
      ctx.strokeRect(x0 + 1, y0 + 1, g.cw - 2, g.ch - 2);
      ctx.fillStyle = "#222";
      if (i === j) {
        ctx.fillText(pf.names[i], x0 + g.cw / 2, y0 + g.ch / 2 - 4);
        if (pf.n) ctx.fillText(`${short(pf.lo[i])}..${short(pf.hi[i])}`, x0 + g.cw / 2, y0 + g.ch / 2 + 14);
      }
    }
  }
  ctx.fillStyle = "#222";
  for (let k = 0; k < pf.m; k++) {
    ctx.fillText(pf.names[k], g.l + (k + 0.5) * g.cw, L.h - 10);
    ctx.save();
    ctx.translate(g.l - 12, g.t + (k + 0.5) * g.ch);
    ctx.rotate(-Math.PI / 2);
    ctx.fillText(pf.names[k], 0, 0);
    ctx.restore();
  }
  // the dots written as pixels (3 x 3 CSS pixels each), infeasible members under the others,
  // one row of panels an animation frame
  const img = ctx.getImageData(0, 0, L.base.width, L.base.height);
  const px = new Uint32Array(img.data.buffer), W = img.width, H = img.height;
  const dpr = L.base.width / L.w, half = Math.max(1, Math.round(1.5 * dpr) - 1);
  const run = (view.smRun = (view.smRun || 0) + 1);
  delete L.el.dataset.members;
  let i = 0;
  const row = () => {
    if (run !== view.smRun) return; // a newer front or size took over
    for (let j = 0; j < pf.m; j++) {
      if (i === j) continue;
      for (const n of pf.order) {
        const cx = Math.round(g.x(j, scaled(pf, n, j)) * dpr), cy = Math.round(g.y(i, scaled(pf, n, i)) * dpr);
        const colour = DOT[pf.feasible[n]];
        for (let y = Math.max(0, cy - half); y <= Math.min(H - 1, cy + half); y++) {
          px.fill(colour, y * W + Math.max(0, cx - half), y * W + Math.min(W - 1, cx + half) + 1);
        }
      }
    }
    ctx.putImageData(img, 0, 0, 0, Math.floor((g.t + i * g.ch) * dpr), W, Math.ceil(g.ch * dpr) + 1);
    if (++i < pf.m) requestAnimationFrame(row);
    else drawnAll(L.el, pf);
  };
  requestAnimationFrame(row);
}

function smNear(pf, x, y) {
  // the member nearest to (x, y) in the panel under it, if within HIT_PX
  const g = view.smGeometry;
  const [i, j] = g.cell(x, y);
  if (i < 0 || j < 0 || i >= pf.m || j >= pf.m || i === j) return null;
  let best = null, bd = HIT_PX * HIT_PX;
  for (let n = 0; n < pf.n; n++) {
    const d = (g.x(j, scaled(pf, n, j)) - x) ** 2 + (g.y(i, scaled(pf, n, i)) - y) ** 2;
    if (d < bd) [best, bd] = [n, d];
  }
  return best;
}

// -- the selection, hover and clicks -----------------------------------------------------------
function markSelected() {
  // the selected member alone, on the canvases above the front: its line, a dot a panel
  const pf = view.pf, i = view.selected;
  const P = layers("parcoords"), S = layers("splom");
  const pc = canvas2d(P.over, P.w, P.h), sm = canvas2d(S.over, S.w, S.h);
  if (!pf || i >= pf.n) return;
  const g = view.pcGeometry;
  pc.strokeStyle = SELECTED;
  pc.lineWidth = 4;
  pc.beginPath();
  for (let k = 0; k < pf.m; k++) pc[k ? "lineTo" : "moveTo"](g.x(k), g.y(scaled(pf, i, k)));
  pc.stroke();
  const s = view.smGeometry;
  sm.fillStyle = SELECTED;
  sm.strokeStyle = "#fff";
  for (let r = 0; r < pf.m; r++) {
    for (let c = 0; c < pf.m; c++) {
      if (r === c) continue;
      sm.beginPath();
      sm.arc(s.x(c, scaled(pf, i, c)), s.y(r, scaled(pf, i, r)), 6, 0, 2 * Math.PI);
      sm.fill();
      sm.stroke();
    }
  }
  P.over.dataset.selected = S.over.dataset.selected = String(i);
}

function bindFront() {
  // a click selects the member under the pointer, hovering shows its values; a resized plot
  // is drawn again at its new size
  for (const [id, near] of [["parcoords", pcNear], ["splom", smNear]]) {
    const at = (x, y) => (view.pf ? near(view.pf, x, y) : null);
    onPlot(id, (x, y) => {
      const i = at(x, y);
      if (i !== null) selectMember(i, true);
    }, (x, y) => {
      const i = at(x, y);
      return i === null ? null : `member ${i}\n${memberText(i).replaceAll("<br>", "\n")}`;
    });
  }
  let sized = "";
  new ResizeObserver(() => {
    const now = ["parcoords", "splom"].map((id) => `${$(id).clientWidth}x${$(id).clientHeight}`).join();
    if (now !== sized && view.pf) paintFront(view.pf);
    sized = now;
  }).observe($("splom"));
}

function paintFront(pf) {
  drawParcoords(pf);
  drawSplom(pf);
  markSelected();
}
