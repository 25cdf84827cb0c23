// archipel view: the hypervolume over time on a canvas, each island's line and the merged
// archive's. Many islands are thin lines of one colour without a legend; a long history is
// drawn at a bounded number of points, and the chart says how many it draws.
"use strict";

const HV_LINES = 16; // more islands than this: one colour, no legend
const HV_POINTS = 300; // at most this many time points drawn per line
const HV_MANY_POINTS = 4800; // with more than HV_LINES islands: at most this many in all
const HV_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
  "#bcbd22", "#17becf"];

function hvSample(all) {
  // every k-th point and the last, k so that at most HV_POINTS (or, with many islands, their
  // share of HV_MANY_POINTS) are drawn a line: a redraw costs the same after hours
  const sample = (most) => {
    const step = Math.ceil(all.length / most);
    return [step, step > 1 ? all.filter((_, i) => i % step === 0 || i === all.length - 1) : all];
  };
  let [step, pts] = sample(HV_POINTS);
  const seen = new Set();
  for (const p of pts) for (const id of Object.keys(p.islands)) seen.add(id);
  const ids = [...seen];
  if (ids.length > HV_LINES) [step, pts] = sample(Math.max(30, Math.floor(HV_MANY_POINTS / ids.length)));
  const num = (v) => (typeof v === "number" && Number.isFinite(v) ? v : null);
  const lines = ids.map((id, k) => ({
    name: `island ${id}`,
    y: pts.map((p) => num(p.islands[id])),
    colour: ids.length > HV_LINES ? "rgba(70,110,180,0.5)" : HV_COLOURS[k % HV_COLOURS.length],
    width: 1.5,
  }));
  lines.push({ name: "merged archive", y: pts.map((p) => num(p.merged)), colour: "#000", width: 3 });
  return { step, t: pts.map((p) => p.t), lines, legend: ids.length <= HV_LINES, total: all.length };
}

function hvGeometry(c, w, h) {
  const l = 64, r = c.legend ? 130 : 12, t = 10, b = 40;
  let lo = Infinity, hi = -Infinity;
  for (const line of c.lines) for (const v of line.y) if (v !== null) [lo, hi] = [Math.min(lo, v), Math.max(hi, v)];
  if (lo > hi) [lo, hi] = [0, 1];
  const pad = (hi - lo) * 0.05 || 0.05 * (Math.abs(hi) || 1);
  [lo, hi] = [lo - pad, hi + pad];
  const t0 = c.t.length ? c.t[0] : 0, t1 = c.t.length ? c.t[c.t.length - 1] : 1;
  const span = t1 > t0 ? t1 - t0 : 1;
  return {
    x: (s) => l + ((s - t0) / span) * (w - l - r),
    y: (v) => t + ((hi - v) / (hi - lo)) * (h - t - b),
    t0, t1: t0 + span, lo, hi, l, r, t, b,
  };
}

function drawHypervolume() {
  const c = hvSample(view.points);
  view.hv = c;
  paintHypervolume(c);
  $("hv").dataset.points = String(c.total);
  $("hv-info").textContent = c.step > 1 ? `(1 status in ${c.step} drawn: ${c.t.length} of ${c.total})` : "";
}

function paintHypervolume(c) {
  const L = layers("hv");
  const ctx = canvas2d(L.base, L.w, L.h);
  const g = hvGeometry(c, L.w, L.h);
  view.hvGeometry = g;
  ctx.strokeStyle = "#eee";
  ctx.fillStyle = "#222";
  ctx.textAlign = "right";
  for (const v of ticks(g.lo, g.hi)) {
    ctx.beginPath();
    ctx.moveTo(g.l, g.y(v));
    ctx.lineTo(L.w - g.r, g.y(v));
    ctx.stroke();
    ctx.fillText(short(v), g.l - 6, g.y(v) + 4);
  }
  ctx.textAlign = "center";
  for (const s of ticks(g.t0, g.t1)) ctx.fillText(short(s), g.x(s), L.h - g.b + 16);
  ctx.fillText("seconds", (g.l + L.w - g.r) / 2, L.h - 6);
  ctx.save();
  ctx.translate(14, (g.t + L.h - g.b) / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.fillText("hypervolume", 0, 0);
  ctx.restore();
  for (const line of c.lines) {
    ctx.strokeStyle = line.colour;
    ctx.lineWidth = line.width;
    ctx.beginPath();
    let up = false; // a missing value (null) breaks the line
    line.y.forEach((v, k) => {
      if (v === null) return void (up = false);
      ctx[up ? "lineTo" : "moveTo"](g.x(c.t[k]), g.y(v));
      up = true;
    });
    ctx.stroke();
  }
  if (c.legend) {
    ctx.textAlign = "left";
    c.lines.forEach((line, k) => {
      const y = g.t + 8 + 16 * k;
      ctx.fillStyle = line.colour;
      ctx.fillRect(L.w - g.r + 10, y - 5, 14, 3);
      ctx.fillStyle = "#222";
      ctx.fillText(line.name, L.w - g.r + 30, y);
    });
  }
  $("hv").dataset.lines = String(c.lines.length);
}

function hvNear(x, y) {
  // the line nearest to (x, y) at the time point nearest to x: its name, time and value
  const c = view.hv, g = view.hvGeometry;
  if (!c || !c.t.length) return null;
  let k = 0;
  c.t.forEach((s, j) => { if (Math.abs(g.x(s) - x) < Math.abs(g.x(c.t[k]) - x)) k = j; });
  let best = null, bd = HIT_PX * 2;
  for (const line of c.lines) {
    const v = line.y[k];
    if (v !== null && Math.abs(g.y(v) - y) < bd) [best, bd] = [line, Math.abs(g.y(v) - y)];
  }
  return best && `${best.name}\n${c.t[k].toFixed(1)} s: ${best.y[k].toPrecision(6)}`;
}

function bindHypervolume() {
  onPlot("hv", () => {}, hvNear);
  let sized = "";
  new ResizeObserver(() => {
    const now = `${$("hv").clientWidth}x${$("hv").clientHeight}`;
    if (now !== sized && view.hv) paintHypervolume(view.hv);
    sized = now;
  }).observe($("hv"));
}
