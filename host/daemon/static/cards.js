// One card per printer: state, temperatures, chart, the job in progress and its buttons.
import { api } from "./api.js";
import { TempChart } from "./chart.js";
import { $, clock, duration, ON_PRINTER, PAUSED, RUNNING, setHidden, setText, temp } from "./util.js";

export class PrinterCard {
  constructor(name, app) {
    this.name = name;
    this.app = app;
    this.node = $("#card-template").content.firstElementChild.cloneNode(true);
    this.node.dataset.printer = name;
    setText($(".name", this.node), name);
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
    setText($(".profile", this.node), status.profile_name || status.profile);
    if (status.temperature) this.showTemperature(status.temperature);
    this.render();
  }

  showTemperature(t) {
    setText($("[data-testid=hotend-temp]", this.node), temp(t.hotend, t.hotend_target));
    setText($("[data-testid=bed-temp]", this.node), temp(t.bed, t.bed_target));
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
    setText(state, s.state);
    if (state.className !== `state ${s.state}`) state.className = `state ${s.state}`;
    const reason = $(".reason", this.node);
    setText(reason, s.error || "");
    setHidden(reason, !s.error);
    const job = s.job;
    this.node.classList.toggle("no-job", !job);
    const p = this.progress || {};
    const lines = p.lines_confirmed ?? job?.lines_confirmed;
    const total = p.lines_total ?? job?.lines_total;
    const fraction = total ? Math.min(1, lines / total) : null;
    const layer = p.layer ?? job?.layer, layers = p.layer_count ?? job?.layer_count;
    const remaining = p.remaining_s ?? job?.remaining_s;
    const waiting = !job && s.bed_clear === false;
    setText($(".jobname", this.node), job ? `#${job.id} ${job.name}`
      : waiting ? `take the part off the bed${s.queued ? `: ${s.queued} queued` : ""}`
      : s.queued ? `${s.queued} queued` : "no job");
    setHidden($(".clear-bed", this.node), !waiting);
    const width = fraction === null ? "0px" : `${(fraction * 100).toFixed(1)}%`;
    const fill = $(".fill", this.node);
    if (fill.style.width !== width) fill.style.width = width;
    setText($("[data-testid=job-progress]", this.node),
            !job ? "–" : fraction === null ? job.state : `${Math.floor(fraction * 100)} %`);
    setText($("[data-testid=job-layer]", this.node), job && layer !== null && layer !== undefined
      ? `layer ${layer + 1}${layers ? ` of ${layers}` : ""}` : "");
    const now = Date.now() / 1000;
    setText($(".elapsed", this.node), job?.started ? `elapsed ${duration(now - job.started)}` : "");
    const onPrinter = job && ON_PRINTER.has(job.state);
    setText($(".remaining", this.node), onPrinter && remaining != null ? `${duration(remaining)} left` : "");
    setText($(".finish", this.node), onPrinter && remaining != null ? `done at ${clock(now + remaining)}` : "");
    setHidden($(".pause", this.node), !(job && RUNNING.has(job.state)));
    setHidden($(".resume", this.node), !(job && PAUSED.has(job.state)));
    setHidden($("[data-testid=cancel-job]", this.node), !job || job.state === "cancelling");
    setHidden($(".reconnect", this.node), !["error", "offline", "closed"].includes(s.state));
  }
}
