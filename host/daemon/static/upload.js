// New print: pick or drop a file, choose how an STL is sliced, see the estimate and the
// layer-thickness plot, then print. The file is uploaded once; estimates reuse it.
import { api } from "./api.js";
import { $, duration, el } from "./util.js";

export class Upload {
  constructor(app) {
    this.app = app;
    this.form = $("#slice-form");
    this.input = $("#upload-input");
    this.start = $("#upload-start");
    this.status = $("#upload-status");
    this.upload = null; // {upload, kind, size}
    this.options = null;
    this.estimateRun = 0;
    this.plotUrl = null;
    const drop = $("#drop");
    this.input.addEventListener("change", () => this.input.files[0] && this.choose(this.input.files[0]));
    drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
    drop.addEventListener("dragleave", () => drop.classList.remove("over"));
    drop.addEventListener("drop", (e) => {
      e.preventDefault(); drop.classList.remove("over");
      if (e.dataTransfer.files[0]) this.choose(e.dataTransfer.files[0]);
    });
    $("#estimate-button").addEventListener("click", () => this.estimate());
    $("#add-region").addEventListener("click", () => this.addRegion());
    this.form.addEventListener("submit", (e) => { e.preventDefault(); this.print(); });
    this.form.addEventListener("change", (e) => {
      if (e.target.name === "printer") this.presetFor(e.target.value);
      if (this.upload) this.say("choices changed: estimate again, or print with them");
    });
  }

  setOptions(options) {
    this.options = options;
    const f = this.form;
    f.printer.replaceChildren(...options.printers.map((p) =>
      el("option", { value: p.name }, `${p.name} (${p.profile_name})`)));
    f.preset.replaceChildren(...options.presets.map((p) => el("option", { value: p }, p)));
    f.strategy.replaceChildren(el("option", { value: "" }, "as the preset says"),
      ...options.strategies.map((s) => el("option", { value: s }, s === "uniform" ? "uniform" : `adaptive: ${s}`)));
    $("#support-field").hidden = !options.supports.length;
    f.support.replaceChildren(el("option", { value: "" }, "as the preset says"),
      ...options.supports.map((s) => el("option", { value: s }, s)));
    this.presetFor(f.printer.value);
  }

  presetFor(printer) {
    const p = this.options.printers.find((x) => x.name === printer);
    if (p) this.form.preset.value = p.preset;
  }

  addRegion(values = {}) {
    const row = el("div", { class: "row region" },
      el("label", {}, "Z from", el("input", { type: "number", step: "0.1", min: "0", name: "z_min", value: values.z_min ?? 0 })),
      el("label", {}, "to", el("input", { type: "number", step: "0.1", min: "0", name: "z_max", value: values.z_max ?? 5 })),
      el("label", {}, "max deviation", el("input", { type: "number", step: "0.005", min: "0.001", max: "1", name: "delta", value: values.delta ?? 0.02 })),
      el("button", { type: "button", onclick: () => row.remove() }, "Remove"));
    $("#region-rows").append(row);
  }

  choice() {
    const f = this.form;
    const overrides = [];
    if (f.strategy.value === "uniform") overrides.push("adaptive=false");
    else if (f.strategy.value) overrides.push("adaptive=true", `strategy="${f.strategy.value}"`);
    if (!$("#support-field").hidden && f.support.value) overrides.push(`support="${f.support.value}"`);
    const regions = [...document.querySelectorAll("#region-rows .region")].map((r) => {
      const v = (n) => Number(r.querySelector(`[name=${n}]`).value);
      return `{z_min = ${v("z_min")}, z_max = ${v("z_max")}, delta = ${v("delta")}}`;
    });
    if (regions.length) overrides.push(`regions=[${regions.join(", ")}]`);
    const stl = this.upload && this.upload.kind === "stl";
    return { printer: f.printer.value, preset: stl ? f.preset.value : null, overrides: stl ? overrides : [] };
  }

  say(text, error = false) {
    this.status.textContent = text;
    this.status.className = error ? "error" : "muted";
  }

  async choose(file) {
    this.upload = null;
    this.start.disabled = true;
    $("#estimate").hidden = true;
    this.form.hidden = false;
    const stl = /\.stl$/i.test(file.name);
    for (const n of this.form.querySelectorAll(".stl")) n.hidden = !stl;
    if (!this.options?.supports.length) $("#support-field").hidden = true;
    $("#drop-text").textContent = `${file.name} (${(file.size / 1024).toFixed(0)} kB)`;
    this.say(`uploading ${file.name}…`);
    try {
      this.upload = await api("/api/v1/ui/uploads", { method: "POST", body: file, query: { filename: file.name } });
    } catch (err) {
      this.say(err.message, true);
      return;
    }
    await this.estimate();
  }

  async estimate() {
    if (!this.upload) return;
    const run = ++this.estimateRun;
    $("#estimate-button").disabled = true;
    this.say(this.upload.kind === "stl" ? "slicing for the estimate…" : "reading the G-code…");
    try {
      const result = await api(`/api/v1/ui/uploads/${encodeURIComponent(this.upload.upload)}/estimate`,
                               { method: "POST", json: this.choice() });
      if (run !== this.estimateRun) return;
      this.showEstimate(result);
      this.say("ready to print");
    } catch (err) {
      if (run !== this.estimateRun) return;
      this.say(`no estimate: ${err.message}`, true);
    } finally {
      if (run === this.estimateRun) { this.start.disabled = false; $("#estimate-button").disabled = false; }
    }
  }

  async showEstimate(result) {
    const e = result.estimate;
    const rows = [["layers", e.layers], ["layer height", `${e.layer_height_mm} mm`],
      ["print time", duration(e.print_time_s)],
      ["filament", `${e.filament_m.toFixed(2)} m, ${e.filament_g.toFixed(1)} g`],
      ["cost (material + machine)", e.Cp.toFixed(2)], ["cost with labour", e.Ct.toFixed(2)]];
    $("#estimate-table").replaceChildren(...rows.map(([k, v]) => el("tr", {}, el("td", {}, k), el("td", {}, v))));
    $("#estimate").hidden = false;
    const img = $("#estimate-plot");
    img.hidden = !result.plot;
    if (!result.plot) return;
    try {
      const blob = await (await api(result.plot, { raw: true })).blob();
      if (this.plotUrl) URL.revokeObjectURL(this.plotUrl);
      this.plotUrl = URL.createObjectURL(blob);
      img.src = this.plotUrl;
    } catch (err) {
      img.hidden = true;
    }
  }

  async print() {
    if (!this.upload) return;
    this.start.disabled = true;
    try {
      const job = await api(`/api/v1/ui/uploads/${encodeURIComponent(this.upload.upload)}/print`,
                            { method: "POST", json: this.choice() });
      this.say(`queued as job #${job.id} on ${job.printer}`);
      this.app.refreshSoon();
    } catch (err) {
      this.say(err.message, true);
    } finally {
      this.start.disabled = false;
    }
  }
}
