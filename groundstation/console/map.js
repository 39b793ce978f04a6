// Arena map on a canvas: obstacles, regions Z^1/Z^2, paths, coverage targets, events, drones.
// World frame: x right, y up, metres. Exposes window.ArenaMap.
"use strict";

const PALETTE = ["#1e88e5", "#e53935", "#43a047", "#fb8c00", "#8e24aa", "#00acc1", "#6d4c41", "#3949ab",
                 "#c0ca33", "#d81b60", "#00897b", "#5e35b1"];
const EVENT_COLOURS = { queued: "#9e9e9e", assigned: "#fb8c00", in_service: "#e53935", done: "#43a047", failed: "#000" };

function colourOf(index) { return PALETTE[((index % PALETTE.length) + PALETTE.length) % PALETTE.length]; }

function rleDecode(values, encoding, n) {
  if (!values || values.length === 0) return null;
  if (encoding !== "rle") return Int32Array.from(values);
  const out = new Int32Array(n);
  let j = 0;
  for (let i = 0; i < values.length; i += 2) {
    out.fill(values[i], j, j + values[i + 1]);
    j += values[i + 1];
  }
  return out;
}

function hexRgb(hex) {
  const v = parseInt(hex.slice(1), 16);
  return [(v >> 16) & 255, (v >> 8) & 255, v & 255];
}

class ArenaMap {
  constructor(canvas, colourIndex) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.colourIndex = colourIndex; // name -> palette index
    this.arena = null;
    this.regionLayers = { z1: null, z2: null };
    this.showZ1 = true;
    this.showZ2 = false;
    this.margin = 24;
  }

  setArena(a) { this.arena = a; }

  setRegions(r) {
    const nx = r.shape[0], ny = r.shape[1], n = nx * ny;
    const idx = r.uavs.map((u) => this.colourIndex(u));
    for (const which of ["z1", "z2"]) {
      const owners = rleDecode(r[which], r.encoding, n);
      if (!owners) { this.regionLayers[which] = null; continue; }
      const off = document.createElement("canvas");
      off.width = nx; off.height = ny;
      const g = off.getContext("2d");
      const img = g.createImageData(nx, ny);
      for (let i = 0; i < nx; i++) {
        for (let j = 0; j < ny; j++) {
          const o = owners[i * ny + j];
          if (o < 0) continue;
          if (which === "z2" && (i + j) % 2) continue; // Z^2 drawn as a checkerboard over Z^1
          const [cr, cg, cb] = hexRgb(colourOf(idx[o]));
          const p = 4 * ((ny - 1 - j) * nx + i); // image row 0 is the top (largest y)
          img.data[p] = cr; img.data[p + 1] = cg; img.data[p + 2] = cb;
          img.data[p + 3] = which === "z1" ? 60 : 110;
        }
      }
      g.putImageData(img, 0, 0);
      this.regionLayers[which] = { canvas: off, resolution: r.resolution, nx, ny };
    }
  }

  size() { return this.arena ? [this.arena.size[0], this.arena.size[1]] : [4, 4]; }

  scale() {
    const [w, h] = this.size();
    const m = this.margin;
    return Math.min((this.canvas.width - 2 * m) / w, (this.canvas.height - 2 * m) / h);
  }

  toPx(x, y) {
    const s = this.scale(), [, h] = this.size();
    return [this.margin + x * s, this.margin + (h - y) * s];
  }

  toWorld(px, py) {
    const s = this.scale(), [, h] = this.size();
    return [(px - this.margin) / s, h - (py - this.margin) / s];
  }

  inside(x, y) { const [w, h] = this.size(); return x >= 0 && y >= 0 && x <= w && y <= h; }

  draw(st) {
    const c = this.ctx, s = this.scale(), [w, h] = this.size();
    c.clearRect(0, 0, this.canvas.width, this.canvas.height);
    const [x0, y0] = this.toPx(0, h);
    c.fillStyle = "#fcfcfd"; c.fillRect(x0, y0, w * s, h * s);
    // regions
    c.imageSmoothingEnabled = false;
    for (const which of ["z1", "z2"]) {
      const L = this.regionLayers[which];
      if (!L || (which === "z1" && !this.showZ1) || (which === "z2" && !this.showZ2)) continue;
      c.drawImage(L.canvas, x0, y0, L.nx * L.resolution * s, L.ny * L.resolution * s);
    }
    // grid every metre
    c.strokeStyle = "#e0e3ea"; c.lineWidth = 1; c.beginPath();
    for (let x = 0; x <= w + 1e-9; x += 1) { const [px] = this.toPx(x, 0); c.moveTo(px, y0); c.lineTo(px, y0 + h * s); }
    for (let y = 0; y <= h + 1e-9; y += 1) { const [, py] = this.toPx(0, y); c.moveTo(x0, py); c.lineTo(x0 + w * s, py); }
    c.stroke();
    c.strokeStyle = "#1d2430"; c.lineWidth = 2; c.strokeRect(x0, y0, w * s, h * s);
    c.fillStyle = "#555"; c.font = "11px sans-serif";
    c.fillText("0", x0 - 10, y0 + h * s + 12); c.fillText(`${w} m`, x0 + w * s - 20, y0 + h * s + 14);
    c.fillText(`${h} m`, x0 - 22, y0 + 8);
    // obstacles
    if (this.arena) {
      c.fillStyle = "#4a505c";
      for (const [lo, hi] of this.arena.obstacles) {
        const [px, py] = this.toPx(lo[0], hi[1]);
        c.fillRect(px, py, (hi[0] - lo[0]) * s, (hi[1] - lo[1]) * s);
      }
    }
    // paths
    c.setLineDash([6, 4]); c.lineWidth = 1.5;
    for (const [name, p] of Object.entries(st.paths)) {
      if (!p.waypoints || p.waypoints.length < 2) continue;
      c.strokeStyle = colourOf(this.colourIndex(name));
      c.beginPath();
      p.waypoints.forEach((q, i) => { const [px, py] = this.toPx(q[0], q[1]); i ? c.lineTo(px, py) : c.moveTo(px, py); });
      c.stroke();
    }
    c.setLineDash([]);
    // coverage targets
    if (st.coverage) {
      st.coverage.positions.forEach((q, i) => {
        const [px, py] = this.toPx(q[0], q[1]);
        c.strokeStyle = colourOf(this.colourIndex(st.coverage.uavs[i])); c.lineWidth = 2;
        c.beginPath(); c.moveTo(px - 5, py - 5); c.lineTo(px + 5, py + 5); c.moveTo(px + 5, py - 5); c.lineTo(px - 5, py + 5); c.stroke();
      });
    }
    // events
    for (const e of Object.values(st.events)) {
      const [px, py] = this.toPx(e.position[0], e.position[1]);
      c.fillStyle = EVENT_COLOURS[e.status] || "#9e9e9e";
      c.beginPath(); c.moveTo(px, py - 8); c.lineTo(px + 8, py); c.lineTo(px, py + 8); c.lineTo(px - 8, py); c.closePath(); c.fill();
      c.fillStyle = "#1d2430"; c.font = "11px sans-serif";
      c.fillText(`${e.id} m=${e.m} ${e.status}`, px + 10, py + 4);
    }
    // drones
    for (const [name, d] of Object.entries(st.drones)) {
      if (!d.pose) continue;
      const p = d.pose.position, [px, py] = this.toPx(p[0], p[1]);
      const col = colourOf(this.colourIndex(name));
      const airborne = d.state && ["taking_off", "hovering", "flying", "landing"].includes(d.state.state);
      c.fillStyle = airborne ? col : "#fff"; c.strokeStyle = col; c.lineWidth = 2;
      c.beginPath(); c.arc(px, py, 8, 0, 2 * Math.PI); c.fill(); c.stroke();
      const yaw = d.pose.yaw;
      c.beginPath(); c.moveTo(px, py); c.lineTo(px + 16 * Math.cos(yaw), py - 16 * Math.sin(yaw)); c.stroke();
      if (st.selected === name) { c.strokeStyle = "#000"; c.lineWidth = 1; c.beginPath(); c.arc(px, py, 12, 0, 2 * Math.PI); c.stroke(); }
      c.fillStyle = "#1d2430"; c.font = "bold 11px sans-serif";
      c.fillText(`${name} ${p[2].toFixed(2)} m`, px + 10, py - 8);
    }
  }
}

window.ArenaMap = ArenaMap;
window.colourOf = colourOf;
