// Small live line plots on a canvas, one line per drone over a sliding time window.
"use strict";

class LivePlot {
  constructor(canvas, { window = 60, unit = "", scale = 1, minSpan = 0 } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.window = window; // s of station time shown
    this.unit = unit;
    this.scale = scale;
    this.minSpan = minSpan;
  }

  // series: [{colour, t: [...], v: [...]}]
  draw(series, now) {
    const c = this.ctx, W = this.canvas.width, H = this.canvas.height, L = 46, R = 8, T = 8, B = 22;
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
    for (let k = 0; k <= 4; k++) {
      const v = lo + (k / 4) * (hi - lo), y = Y(v);
      c.fillText(v.toFixed(Math.abs(hi - lo) < 2 ? 2 : 1), 2, y + 4);
      c.strokeStyle = "#eef"; c.beginPath(); c.moveTo(L, y); c.lineTo(W - R, y); c.stroke();
    }
    c.fillText(`t = ${now.toFixed(1)} s (last ${span.toFixed(0)} s) ${this.unit}`, L + 4, H - 6);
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
  }
}

window.LivePlot = LivePlot;
