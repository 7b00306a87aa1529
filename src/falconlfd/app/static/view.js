/* falconlfd app: the canvases (a small 3-D view and lane plots), plain JavaScript, no library.
 * Coordinates are the Falcon's (FALCON.md section 1): x right, y up, z towards the user, in mm. */
"use strict";

const COLORS = {
  robot: "#ff8c42", task: "#8ab4ff", desired: "#ffd23f", box: "#3a4452", grid: "#252c35",
  text: "#c2cad4", x: "#ff6b6b", y: "#3ddc84", z: "#5ab0ff", raw: "#9aa3ad", fit: "#ffd23f", speed: "#e0e0e0",
};
// the workspace box of falconlfd.kinematics.WORKSPACE_BOX, in mm
const BOX = [[-60, 60], [-65, 65], [55, 185]];

function fitCanvas(canvas) {
  /* the drawing buffer follows the size the style sheet gives the canvas */
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(200, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(120, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return dpr;
}

class CanvasView {
  /* what the 3-D view and the lane plots share: a canvas redrawn only when something changed */
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.dirty = true;
    window.addEventListener("resize", () => { this.dirty = true; });
  }
  begin() {
    /* a cleared canvas to draw on ({c, W, H, dpr}), or null when nothing changed */
    if (!this.dirty) return null;
    this.dirty = false;
    const dpr = fitCanvas(this.canvas);
    const c = this.ctx, W = this.canvas.width, H = this.canvas.height;
    c.clearRect(0, 0, W, H);
    return { c, W, H, dpr };
  }
}

class View3D extends CanvasView {
  constructor(canvas) {
    super(canvas);
    this.yaw = -0.65; this.pitch = 0.32;
    this.task = null;      // [[x, y, z], ...]
    this.robot = [];       // trace of the robot
    this.desired = [];     // the reference followed now
    this.point = null;
    this.maxPoints = 6000;
    this.center = [(BOX[0][0] + BOX[0][1]) / 2, (BOX[1][0] + BOX[1][1]) / 2, (BOX[2][0] + BOX[2][1]) / 2];
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.turn((e.clientX - drag[0]) * 0.01, (e.clientY - drag[1]) * 0.01);
      drag = [e.clientX, e.clientY];
    });
    canvas.addEventListener("pointerup", () => { drag = null; });
    canvas.addEventListener("keydown", (e) => {
      const d = { ArrowLeft: [-0.15, 0], ArrowRight: [0.15, 0], ArrowUp: [0, -0.15], ArrowDown: [0, 0.15] }[e.key];
      if (d) { this.turn(d[0], d[1]); e.preventDefault(); }
    });
  }
  turn(dy, dp) {
    this.yaw += dy;
    this.pitch = Math.max(-1.4, Math.min(1.4, this.pitch + dp));
    this.dirty = true;
  }
  clear() { this.robot = []; this.desired = []; this.point = null; this.dirty = true; }
  setTask(path) { this.task = path; this.dirty = true; }
  add(points, desired) {
    for (const p of points) this.robot.push(p);
    if (desired) for (const p of desired) this.desired.push(p);
    if (this.robot.length > this.maxPoints) this.robot.splice(0, this.robot.length - this.maxPoints);
    if (this.desired.length > this.maxPoints) this.desired.splice(0, this.desired.length - this.maxPoints);
    if (points.length) this.point = points[points.length - 1];
    this.dirty = true;
  }
  project(p, s, cx, cy) {
    const x = p[0] - this.center[0], y = p[1] - this.center[1], z = p[2] - this.center[2];
    const cy_ = Math.cos(this.yaw), sy = Math.sin(this.yaw), cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const x1 = x * cy_ + z * sy, z1 = -x * sy + z * cy_;
    const y2 = y * cp - z1 * sp;
    return [cx + s * x1, cy - s * y2];
  }
  line(pts, color, width, dash) {
    if (!pts || pts.length < 2) return;
    const c = this.ctx;
    c.strokeStyle = color; c.lineWidth = width; c.setLineDash(dash || []);
    c.beginPath();
    c.moveTo(pts[0][0], pts[0][1]);
    for (let i = 1; i < pts.length; i++) c.lineTo(pts[i][0], pts[i][1]);
    c.stroke(); c.setLineDash([]);
  }
  draw() {
    const frame = this.begin();
    if (!frame) return;
    const { c, W, H, dpr } = frame;
    const s = Math.min(W, H) / 230, cx = W / 2, cy = H / 2;
    const P = (p) => this.project(p, s, cx, cy);
    // the workspace box
    const corners = [];
    for (const i of [0, 1]) for (const j of [0, 1]) for (const k of [0, 1]) corners.push([BOX[0][i], BOX[1][j], BOX[2][k]]);
    c.strokeStyle = COLORS.box; c.lineWidth = 1.5 * dpr;
    for (let a = 0; a < 8; a++) for (let b = a + 1; b < 8; b++) {
      const d = [0, 1, 2].filter((q) => corners[a][q] !== corners[b][q]).length;
      if (d !== 1) continue;
      const pa = P(corners[a]), pb = P(corners[b]);
      c.beginPath(); c.moveTo(pa[0], pa[1]); c.lineTo(pb[0], pb[1]); c.stroke();
    }
    // axes from the box's corner
    const o = [BOX[0][0], BOX[1][0], BOX[2][0]];
    const axes = [["x", [o[0] + 30, o[1], o[2]], COLORS.x], ["y", [o[0], o[1] + 30, o[2]], COLORS.y],
                  ["z", [o[0], o[1], o[2] + 30], COLORS.z]];
    c.font = `${14 * dpr}px sans-serif`;
    for (const [name, q, col] of axes) {
      const a = P(o), b = P(q);
      c.strokeStyle = col; c.lineWidth = 3 * dpr;
      c.beginPath(); c.moveTo(a[0], a[1]); c.lineTo(b[0], b[1]); c.stroke();
      c.fillStyle = col; c.fillText(name, b[0] + 4 * dpr, b[1] - 4 * dpr);
    }
    if (this.task) this.line(this.task.map(P), COLORS.task, 3 * dpr, [8 * dpr, 6 * dpr]);
    if (this.desired.length) this.line(this.desired.map(P), COLORS.desired, 1.5 * dpr);
    this.line(this.robot.map(P), COLORS.robot, 3.5 * dpr);
    if (this.point) {
      const q = P(this.point);
      c.fillStyle = "rgba(255,140,66,0.25)";
      c.beginPath(); c.arc(q[0], q[1], 16 * dpr, 0, 2 * Math.PI); c.fill();
      c.fillStyle = COLORS.robot;
      c.beginPath(); c.arc(q[0], q[1], 7 * dpr, 0, 2 * Math.PI); c.fill();
    }
    if (this.task && this.task.length) {
      const a = P(this.task[0]), b = P(this.task[this.task.length - 1]);
      c.fillStyle = COLORS.text;
      c.fillText("start", a[0] + 8 * dpr, a[1] + 16 * dpr);
      c.fillText("end", b[0] + 8 * dpr, b[1] - 8 * dpr);
    }
  }
}

class LanePlot extends CanvasView {
  /* lanes: [{label, unit, series: [{t: [], y: [], color, width, dash}]}]; window: seconds shown (null: all) */
  constructor(canvas) {
    super(canvas);
    this.lanes = []; this.window = null;
  }
  set(lanes, windowS) { this.lanes = lanes; this.window = windowS === undefined ? null : windowS; this.dirty = true; }
  draw() {
    const frame = this.begin();
    if (!frame) return;
    const { c, W, H, dpr } = frame;
    const n = this.lanes.length;
    if (!n) return;
    let t0 = Infinity, t1 = -Infinity;
    for (const lane of this.lanes) for (const s of lane.series) if (s.t.length) {
      t0 = Math.min(t0, s.t[0]); t1 = Math.max(t1, s.t[s.t.length - 1]);
    }
    if (!isFinite(t0)) { t0 = 0; t1 = 1; }
    if (this.window) t0 = Math.max(t0, t1 - this.window);
    if (t1 - t0 < 1e-3) t1 = t0 + 1;
    const left = 70 * dpr, right = 10 * dpr, top = 6 * dpr, gap = 8 * dpr, bottom = 22 * dpr;
    const lh = (H - top - bottom - gap * (n - 1)) / n;
    c.font = `${13 * dpr}px sans-serif`;
    this.lanes.forEach((lane, li) => {
      const y0 = top + li * (lh + gap);
      let lo = Infinity, hi = -Infinity;
      for (const s of lane.series) for (let i = 0; i < s.t.length; i++) {
        if (s.t[i] < t0) continue;
        const v = s.y[i]; if (v < lo) lo = v; if (v > hi) hi = v;
      }
      if (!isFinite(lo)) { lo = 0; hi = 1; }
      const minSpan = lane.minSpan || 10;
      if (hi - lo < minSpan) { const m = (hi + lo) / 2; lo = m - minSpan / 2; hi = m + minSpan / 2; }
      const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
      if (lane.floor !== undefined && lo < lane.floor) lo = lane.floor;
      c.strokeStyle = COLORS.grid; c.lineWidth = 1;
      c.strokeRect(left, y0, W - left - right, lh);
      c.fillStyle = COLORS.text;
      c.font = `bold ${13 * dpr}px sans-serif`;
      c.fillText(lane.label + (lane.unit ? ` ${lane.unit}` : ""), 6 * dpr, y0 + 14 * dpr);
      c.font = `${12 * dpr}px sans-serif`;
      if (lh > 44 * dpr) {
        const right_ = (txt, y) => c.fillText(txt, left - 6 * dpr - c.measureText(txt).width, y);
        right_(hi.toFixed(0), y0 + 28 * dpr);
        right_(lo.toFixed(0), y0 + lh - 4 * dpr);
      }
      const X = (t) => left + (t - t0) / (t1 - t0) * (W - left - right);
      const Y = (v) => y0 + lh - (v - lo) / (hi - lo) * lh;
      for (const s of lane.series) {
        if (s.t.length < 2) continue;
        c.strokeStyle = s.color; c.lineWidth = (s.width || 2) * dpr; c.setLineDash(s.dash || []);
        c.beginPath();
        let started = false;
        for (let i = 0; i < s.t.length; i++) {
          if (s.t[i] < t0) continue;
          const px = X(s.t[i]), py = Y(s.y[i]);
          if (!started) { c.moveTo(px, py); started = true; } else c.lineTo(px, py);
        }
        c.stroke(); c.setLineDash([]);
      }
    });
    c.fillStyle = COLORS.text;
    c.fillText(`${t0.toFixed(1)} s`, left, H - 5 * dpr);
    const lab = `${t1.toFixed(1)} s`;
    c.fillText(lab, W - right - c.measureText(lab).width, H - 5 * dpr);
  }
}

window.FalconViews = { View3D, LanePlot, COLORS };
