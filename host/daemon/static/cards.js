// One card per printer: state, temperatures, chart, the job in progress and its buttons.
import { api } from "./api.js";
import { TempChart } from "./chart.js";
import { $, clock, duration, ON_PRINTER, PAUSED, RUNNING, temp } from "./util.js";

export class PrinterCard {
  constructor(name, app) {
    this.name = name;
    this.app = app;
    this.node = $("#card-template").content.firstElementChild.cloneNode(true);
    this.node.dataset.printer = name;
    $(".name", this.node).textContent = name;
    this.chart = new TempChart($("canvas", this.node));
    this.status = null;
    this.progress = null; // the latest progress event, fresher than the status's job
    const on = (sel, fn) => $(sel, this.node).addEventListener("click", fn);
    on(".pause", () => this.jobAction("pause"));
    on(".resume", () => this.jobAction("resume"));
    on(".cancel", () => this.cancel());
    on(".reconnect", () => this.act(() => api(`/api/v1/printers/${name}/reconnect`, { method: "POST" })));
    on("[data-testid=emergency-stop]", () => app.emergencyStop([name]));
    on(".select", () => app.select(name));
    on(".clear-bed", () => this.act(() => api(`/api/v1/printers/${name}/clear`, { method: "POST" })));
  }

  get job() { return this.status ? this.status.job : null; }

  async act(fn) {
    try { await fn(); } catch (err) { this.app.notify(err.message); }
    this.app.refreshSoon();
  }

  jobAction(action) {
    const job = this.job;
    if (job) this.act(() => api(`/api/v1/jobs/${job.id}/${action}`, { method: "POST" }));
  }

  cancel() {
    const job = this.job;
    if (!job) return;
    if (!window.confirm(`Cancel "${job.name}" on ${this.name}? The part cannot be resumed.`)) return;
    this.act(() => api(`/api/v1/jobs/${job.id}/cancel`, { method: "POST" }));
  }

  update(status) {
    const oldJob = this.job;
    this.status = status;
    if (!status.job || (oldJob && oldJob.id !== status.job.id)) this.progress = null;
    $(".profile", this.node).textContent = status.profile_name || status.profile;
    if (status.temperature) this.showTemperature(status.temperature);
    this.render();
  }

  showTemperature(t) {
    $("[data-testid=hotend-temp]", this.node).textContent = temp(t.hotend, t.hotend_target);
    $("[data-testid=bed-temp]", this.node).textContent = temp(t.bed, t.bed_target);
    if (this.status) this.status.temperature = t;
  }

  onProgress(event) {
    if (!this.job || this.job.id !== event.job) return;
    this.progress = event;
    this.render();
  }

  render() {
    const s = this.status;
    if (!s) return;
    const state = $("[data-testid=printer-state]", this.node);
    state.textContent = s.state;
    state.className = `state ${s.state}`;
    const reason = $(".reason", this.node);
    reason.textContent = s.error || "";
    reason.hidden = !s.error;
    const job = s.job;
    this.node.classList.toggle("no-job", !job);
    const p = this.progress || {};
    const lines = p.lines_confirmed ?? job?.lines_confirmed;
    const total = p.lines_total ?? job?.lines_total;
    const fraction = total ? Math.min(1, lines / total) : null;
    const layer = p.layer ?? job?.layer, layers = p.layer_count ?? job?.layer_count;
    const remaining = p.remaining_s ?? job?.remaining_s;
    const waiting = !job && s.bed_clear === false;
    $(".jobname", this.node).textContent = job ? `#${job.id} ${job.name}`
      : waiting ? `take the part off the bed${s.queued ? `: ${s.queued} queued` : ""}`
      : s.queued ? `${s.queued} queued` : "no job";
    $(".clear-bed", this.node).hidden = !waiting;
    $(".fill", this.node).style.width = fraction === null ? "0" : `${(fraction * 100).toFixed(1)}%`;
    $("[data-testid=job-progress]", this.node).textContent =
      job ? (fraction === null ? job.state : `${Math.floor(fraction * 100)} %`) : "–";
    $("[data-testid=job-layer]", this.node).textContent =
      job && layer !== null && layer !== undefined ? `layer ${layer + 1}${layers ? ` of ${layers}` : ""}` : "";
    const now = Date.now() / 1000;
    $(".elapsed", this.node).textContent = job?.started ? `elapsed ${duration(now - job.started)}` : "";
    const onPrinter = job && ON_PRINTER.has(job.state);
    $(".remaining", this.node).textContent = onPrinter && remaining != null ? `${duration(remaining)} left` : "";
    $(".finish", this.node).textContent = onPrinter && remaining != null ? `done at ${clock(now + remaining)}` : "";
    $(".pause", this.node).hidden = !(job && RUNNING.has(job.state));
    $(".resume", this.node).hidden = !(job && PAUSED.has(job.state));
    $("[data-testid=cancel-job]", this.node).hidden = !job || job.state === "cancelling";
    $(".reconnect", this.node).hidden = !["error", "offline", "closed"].includes(s.state);
  }
}
