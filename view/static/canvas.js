// archipel view: what the page's canvas plots share -- sizing a canvas to its element, the
// plot's layers, axis ticks, and the pointer's clicks and hover text over a plot.
"use strict";

const HIT_PX = 6; // a click or hover this close to a drawn item picks it
const FONT = "12px system-ui, sans-serif";

function canvas2d(c, w, h) {
  // a canvas sized to w x h CSS pixels at the screen's resolution, cleared
  const dpr = window.devicePixelRatio || 1;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr);
    c.height = Math.round(h * dpr);
  }
  const ctx = c.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  ctx.font = FONT;
  return ctx;
}

function layers(id) {
  // the plot's element, its size and its canvases: the drawing and (if any) the selection
  const el = $(id);
  const [base, over] = el.querySelectorAll("canvas");
  return { el, base, over, w: el.clientWidth, h: el.clientHeight };
}

function short(v) {
  return Number(v.toPrecision(4)).toString();
}

function ticks(lo, hi) {
  // about five round values spanning [lo, hi]
  const span = hi - lo || Math.abs(hi) || 1;
  const raw = span / 5, p = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((f) => f * p).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
  return out;
}

function onPlot(id, click, hover) {
  // click(x, y) on a click, hover(x, y) -> the text shown beside the pointer (null: none),
  // in CSS pixels of the plot's element
  const el = $(id), tip = $("tip");
  const at = (ev) => {
    const r = el.getBoundingClientRect();
    return [ev.clientX - r.left, ev.clientY - r.top];
  };
  el.addEventListener("click", (ev) => click(...at(ev)));
  el.addEventListener("mousemove", (ev) => {
    const text = hover(...at(ev));
    tip.hidden = text === null;
    if (text === null) return;
    tip.textContent = text;
    tip.style.left = `${ev.clientX + 12}px`;
    tip.style.top = `${ev.clientY + 12}px`;
  });
  el.addEventListener("mouseleave", () => (tip.hidden = true));
}
