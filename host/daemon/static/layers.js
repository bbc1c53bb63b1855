// The layer view: one layer's toolpaths of the selected printer's job on a 2D canvas, with a
// slider over the layers that follows the print until the user moves it.
import { api } from "./api.js";
import { $, ON_PRINTER } from "./util.js";

const COLOURS = [null, "#d9480f", "#f59f00", "#2f9e44", "#1971c2", "#868e96"];

export class LayerView {
  constructor(app) {
    this.app = app;
    this.canvas = $("#layer-canvas");
    this.slider = $("#layer-slider");
    this.label = $("#layer-label");
    this.follow = $("#layer-follow");
    this.jobId = null;
    this.summary = null;
    this.layer = null; // the drawn layer's JSON
    this.loading = null;
    this.slider.addEventListener("input", () => { this.follow.checked = false; this.show(+this.slider.value); });
    this.follow.addEventListener("change", () => this.followJob(this.app.selectedJob()));
    new ResizeObserver(() => this.draw()).observe(this.canvas);
  }

  // called whenever the selected printer's job or its progress changes
  async followJob(job) {
    const ready = job && ON_PRINTER.has(job.state);
    if (!ready) {
      if (!job || job.id !== this.jobId) this.clear(job ? `job ${job.state}` : "no job running");
      return;
    }
    if (job.id !== this.jobId) {
      this.jobId = job.id;
      this.summary = null; this.loading = null;
      $("#layer-job").textContent = `#${job.id} ${job.name}`;
      try {
        this.summary = await api(`/api/v1/jobs/${job.id}/layers`);
      } catch (err) {
        this.clear(err.message);
        return;
      }
      this.slider.max = Math.max(0, this.summary.count - 1);
      this.slider.disabled = this.summary.count === 0;
    }
    if (!this.summary || !this.follow.checked) return;
    if (!this.summary.count) { this.label.textContent = "the job's G-code has no layers"; return; }
    const number = this.app.liveLayer(job);
    let index = number == null ? 0 : this.summary.layers.indexOf(number);
    if (index < 0) index = 0;
    // each layer is asked for once as the print reaches it (progress comes 4 times a second)
    if (this.loading !== index) this.show(index);
  }

  clear(text) {
    this.jobId = null; this.summary = null; this.layer = null; this.loading = null;
    this.slider.disabled = true; this.slider.value = 0;
    this.label.textContent = text;
    $("#layer-job").textContent = "";
    this.draw();
  }

  async show(index) {
    if (!this.summary || this.jobId === null) return;
    this.slider.value = index;
    const job = this.jobId;
    this.loading = index;
    try {
      const layer = await api(`/api/v1/jobs/${job}/layers/${index}`);
      if (this.jobId !== job || this.loading !== index) return; // a newer request won
      this.layer = layer;
      this.label.textContent = `layer ${index + 1} of ${this.summary.count}, z ${layer.z} mm`;
      this.draw();
    } catch (err) {
      this.label.textContent = err.message;
    }
  }

  draw() {
    const c = this.canvas, ratio = window.devicePixelRatio || 1;
    const w = c.clientWidth, h = c.clientHeight;
    if (!w || !h) return;
    c.width = Math.round(w * ratio); c.height = Math.round(h * ratio);
    const g = c.getContext("2d");
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    g.clearRect(0, 0, w, h);
    if (!this.layer || !this.summary) return;
    const [x0, y0, x1, y1] = this.summary.bounds;
    const pad = 10;
    const scale = Math.min((w - 2 * pad) / Math.max(x1 - x0, 1), (h - 2 * pad) / Math.max(y1 - y0, 1));
    const ox = (w - (x1 - x0) * scale) / 2, oy = (h - (y1 - y0) * scale) / 2;
    g.lineWidth = Math.max(0.6, Math.min(2.5, 0.4 * scale));
    g.lineJoin = "round"; g.lineCap = "round";
    for (const [kind, flat] of this.layer.paths) {
      g.strokeStyle = COLOURS[kind] || "#888";
      g.beginPath();
      for (let i = 0; i < flat.length; i += 2) {
        const px = ox + (flat[i] - x0) * scale, py = h - (oy + (flat[i + 1] - y0) * scale);
        if (i === 0) g.moveTo(px, py); else g.lineTo(px, py);
      }
      g.stroke();
    }
  }
}
