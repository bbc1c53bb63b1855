// A temperature chart on a canvas: the last 30 minutes, hotend and bed, actual (solid) and
// target (dashed). Hand-written (about a hundred lines) instead of a chart library: the page
// stays small and works offline.
const WINDOW_S = 30 * 60;
const MAX_POINTS = 2000;

export class TempChart {
  constructor(canvas) {
    this.canvas = canvas;
    this.points = []; // {time, hotend, hotend_target, bed, bed_target}
    this.pending = false;
    new ResizeObserver(() => this.draw()).observe(canvas);
  }

  add(reading) {
    const last = this.points[this.points.length - 1];
    if (last && reading.time <= last.time) return;
    this.points.push(reading);
    const cutoff = reading.time - WINDOW_S;
    while (this.points.length && (this.points[0].time < cutoff || this.points.length > MAX_POINTS))
      this.points.shift();
    this.schedule();
  }

  replace(readings) {
    this.points = readings.slice(-MAX_POINTS);
    this.schedule();
  }

  schedule() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => { this.pending = false; this.draw(); });
  }

  draw() {
    const c = this.canvas, ratio = window.devicePixelRatio || 1;
    const w = c.clientWidth, h = c.clientHeight;
    if (!w || !h) return;
    if (c.width !== Math.round(w * ratio) || c.height !== Math.round(h * ratio)) {
      c.width = Math.round(w * ratio); c.height = Math.round(h * ratio);
    }
    const g = c.getContext("2d");
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    g.clearRect(0, 0, w, h);
    const style = getComputedStyle(document.documentElement);
    const muted = style.getPropertyValue("--muted").trim() || "#888";
    const line = style.getPropertyValue("--line").trim() || "#ddd";
    const hot = style.getPropertyValue("--hot").trim() || "#d9480f";
    const bed = style.getPropertyValue("--bed").trim() || "#1971c2";
    const now = Date.now() / 1000;
    const t0 = now - WINDOW_S;
    let top = 50;
    for (const p of this.points) {
      top = Math.max(top, p.hotend || 0, p.hotend_target || 0, p.bed || 0, p.bed_target || 0);
    }
    top = Math.ceil((top + 10) / 50) * 50;
    const left = 30, right = 4, above = 4, below = 14;
    const x = (t) => left + ((t - t0) / WINDOW_S) * (w - left - right);
    const y = (v) => above + (1 - v / top) * (h - above - below);
    g.font = "10px system-ui, sans-serif";
    g.fillStyle = muted; g.strokeStyle = line; g.lineWidth = 1;
    g.textAlign = "right"; g.textBaseline = "middle";
    const step = top > 200 ? 100 : 50;
    for (let v = 0; v <= top; v += step) {
      g.beginPath(); g.moveTo(left, y(v) + .5); g.lineTo(w - right, y(v) + .5); g.stroke();
      g.fillText(String(v), left - 4, y(v));
    }
    g.textAlign = "center"; g.textBaseline = "bottom";
    for (const ago of [30, 20, 10, 0]) {
      g.fillText(ago ? `-${ago} min` : "now", Math.min(x(now - ago * 60), w - 14), h);
    }
    const series = [["hotend", hot, []], ["hotend_target", hot, [4, 3]],
                    ["bed", bed, []], ["bed_target", bed, [4, 3]]];
    for (const [key, colour, dash] of series) {
      g.strokeStyle = colour; g.setLineDash(dash); g.lineWidth = dash.length ? 1 : 1.6;
      g.beginPath();
      let drawing = false;
      for (const p of this.points) {
        const v = p[key];
        if (v === null || v === undefined || p.time < t0) { drawing = false; continue; }
        if (drawing) g.lineTo(x(p.time), y(v)); else g.moveTo(x(p.time), y(v));
        drawing = true;
      }
      g.stroke();
    }
    g.setLineDash([]);
  }
}
