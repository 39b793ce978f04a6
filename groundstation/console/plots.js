// Small live line plots on a canvas, one line per drone over a sliding time window, with a time
// axis (station time, s) and a value axis (the unit in its label).
"use strict";

const TIME_STEPS = [1, 2, 5, 10, 15, 20, 30, 60, 120, 300];

class LivePlot {
  constructor(canvas, { window = 60, unit = "", scale = 1, minSpan = 0, label = "" } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.window = window; // s of station time shown
    this.unit = unit;
    this.label = label;
    this.scale = scale;
    this.minSpan = minSpan;
  }

  // series: [{colour, t: [...], v: [...]}]
  draw(series, now) {
    const c = this.ctx, W = this.canvas.width, H = this.canvas.height, L = 56, R = 10, T = 10, B = 36;
    c.clearRect(0, 0, W, H);
    let first = now;
    for (const s of series) if (s.t.length && s.t[0] < first) first = s.t[0];
    const span = Math.max(10, Math.min(this.window, now - first)); // grow up to the window as data accumulates
    const t0 = now - span;
    let lo = Infinity, hi = -Infinity;
    for (const s of series) for (let i = 0; i < s.t.length; i++) if (s.t[i] >= t0) {
      const v = s.v[i] * this.scale; if (v < lo) lo = v; if (v > hi) hi = v;
    }
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < this.minSpan) { const m = (hi + lo) / 2; lo = m - this.minSpan / 2; hi = m + this.minSpan / 2; }
    const pad = (hi - lo) * 0.08 || 0.5; lo -= pad; hi += pad;
    const X = (t) => L + ((t - t0) / span) * (W - L - R);
    const Y = (v) => T + (1 - (v - lo) / (hi - lo)) * (H - T - B);
    c.strokeStyle = "#ccd"; c.lineWidth = 1; c.strokeRect(L, T, W - L - R, H - T - B);
    c.fillStyle = "#555"; c.font = "11px sans-serif";
    // value axis
    c.textAlign = "right";
    for (let k = 0; k <= 4; k++) {
      const v = lo + (k / 4) * (hi - lo), y = Y(v);
      c.fillText(v.toFixed(Math.abs(hi - lo) < 2 ? 2 : 1), L - 4, y + 4);
      c.strokeStyle = "#eef"; c.beginPath(); c.moveTo(L, y); c.lineTo(W - R, y); c.stroke();
    }
    c.save(); c.translate(12, T + (H - T - B) / 2); c.rotate(-Math.PI / 2); c.textAlign = "center";
    c.fillText(`${this.label} (${this.unit})`, 0, 0); c.restore();
    // time axis: ticks at round station times
    const step = TIME_STEPS.find((s) => span / s <= 8) || 600;
    c.textAlign = "center";
    for (let t = Math.ceil(t0 / step) * step; t <= now + 1e-9; t += step) {
      const x = X(t);
      c.strokeStyle = "#eef"; c.beginPath(); c.moveTo(x, T); c.lineTo(x, H - B); c.stroke();
      c.strokeStyle = "#889"; c.beginPath(); c.moveTo(x, H - B); c.lineTo(x, H - B + 4); c.stroke();
      c.fillText(`${t.toFixed(0)}`, x, H - B + 15);
    }
    c.fillText(`station time t (s); the last ${span.toFixed(0)} s`, L + (W - L - R) / 2, H - 4);
    c.textAlign = "left";
    for (const s of series) {
      c.strokeStyle = s.colour; c.lineWidth = 1.5; c.beginPath();
      let started = false;
      for (let i = 0; i < s.t.length; i++) {
        if (s.t[i] < t0) continue;
        const x = X(s.t[i]), y = Y(s.v[i] * this.scale);
        started ? c.lineTo(x, y) : c.moveTo(x, y); started = true;
      }
      c.stroke();
    }
    this.lastAxis = { t0, t1: now, step, span }; // for tests: what the time axis shows
  }
}

window.LivePlot = LivePlot;
