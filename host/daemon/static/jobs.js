// The queue of each printer (reorder, move, cancel) and the history (print again).
import { api } from "./api.js";
import { $, clock, duration, el } from "./util.js";

export class JobLists {
  constructor(app) {
    this.app = app;
    this.queueNode = $("#queue-list");
    this.historyNode = $("#history-list");
    this.queues = {};
  }

  async refresh() {
    const names = this.app.printerNames();
    const [queues, history] = await Promise.all([
      Promise.all(names.map((n) => api(`/api/v1/printers/${n}/queue`))),
      api("/api/v1/ui/history", { query: { limit: 30 } }),
    ]);
    this.queues = Object.fromEntries(names.map((n, i) => [n, queues[i]]));
    this.renderQueue(names);
    this.renderHistory(history);
  }

  async act(fn) {
    try { await fn(); } catch (err) { this.app.notify(err.message); }
    this.app.refreshSoon();
  }

  renderQueue(names) {
    const items = [];
    for (const name of names) {
      const queue = this.queues[name] || [];
      if (!queue.length) continue;
      items.push(el("li", { class: "group" }, `${name}: ${queue.length} waiting`));
      queue.forEach((job, i) => items.push(this.queueItem(name, queue, job, i)));
    }
    if (!items.length) items.push(el("li", { class: "muted" }, "Nothing is waiting."));
    this.queueNode.replaceChildren(...items);
  }

  queueItem(name, queue, job, i) {
    const order = queue.map((j) => j.id);
    const swap = (a, b) => {
      [order[a], order[b]] = [order[b], order[a]];
      this.act(() => api(`/api/v1/printers/${name}/queue`, { method: "PUT", json: { jobs: order } }));
    };
    const others = this.app.printerNames().filter((n) => n !== name);
    const move = el("select", { "aria-label": "move to printer", onchange: (e) => {
      const printer = e.target.value;
      if (printer) this.act(() => api(`/api/v1/jobs/${job.id}/move`, { method: "POST", json: { printer } }));
    } }, el("option", { value: "" }, "move to…"), others.map((n) => el("option", { value: n }, n)));
    return el("li", { "data-job": job.id, "data-printer": name },
      el("span", { class: "name", title: job.name }, `#${job.id} ${job.name}`),
      el("span", { class: "muted" }, job.kind.toUpperCase()),
      el("button", { title: "earlier", disabled: i === 0, onclick: () => swap(i, i - 1) }, "↑"),
      el("button", { title: "later", disabled: i === queue.length - 1, onclick: () => swap(i, i + 1) }, "↓"),
      others.length ? move : null,
      el("button", { class: "danger", "data-action": "cancel", onclick: () => this.act(
        () => api(`/api/v1/jobs/${job.id}/cancel`, { method: "POST" })) }, "Cancel"));
  }

  renderHistory(jobs) {
    const items = jobs.map((job) => el("li", { "data-job": job.id, "data-state": job.state },
      el("span", { class: "name", title: job.name }, `#${job.id} ${job.name}`),
      el("span", { class: `result ${job.state}`, title: job.reason || "" }, job.state),
      el("span", { class: "muted" }, job.printer),
      el("span", {}, job.duration_s != null ? duration(job.duration_s) : "–"),
      el("span", {}, job.filament_m != null ? `${job.filament_m.toFixed(2)} m` : ""),
      el("span", { class: "muted" }, job.finished ? clock(job.finished) : ""),
      el("button", { "data-action": "again", onclick: () => this.act(
        () => api(`/api/v1/jobs/${job.id}/again`, { method: "POST" })) }, "Print again")));
    if (!items.length) items.push(el("li", { class: "muted" }, "No finished jobs yet."));
    this.historyNode.replaceChildren(...items);
  }
}
