// The dashboard: sign-in, then printers live from the event stream (or polled when the
// stream is unavailable), with the detail, upload and job views.
import { api, auth, eventsUrl } from "./api.js";
import { PrinterCard } from "./cards.js";
import { Controls } from "./controls.js";
import { JobLists } from "./jobs.js";
import { LayerView } from "./layers.js";
import { Upload } from "./upload.js";
import { $, debounce, el } from "./util.js";

const POLL_MS = 2000;
const STREAM_RETRY_MS = 10000;

class App {
  constructor() {
    this.cards = new Map();
    this.selected = null;
    this.source = null;
    this.pollTimer = null;
    this.refreshSoon = debounce(() => this.refresh(), 150);
    this.refreshJobs = debounce(() => this.jobs.refresh().catch((e) => this.notify(e.message)), 200);
    $("#signin-form").addEventListener("submit", (e) => { e.preventDefault(); this.signIn($("#api-key").value.trim()); });
    $("#sign-out").addEventListener("click", () => { auth.forget(); location.reload(); });
    $("#stop-all").addEventListener("click", () => this.emergencyStop(this.printerNames()));
  }

  printerNames() { return [...this.cards.keys()]; }
  selectedJob() { return this.cards.get(this.selected)?.job || null; }
  liveLayer(job) {
    const card = this.cards.get(job.printer);
    return card?.progress?.job === job.id ? card.progress.layer : job.layer;
  }

  async boot() {
    const session = await this.checkKey();
    if (session && session.signed_in) return this.start(await api("/api/v1/printers"));
    this.showSignIn(session && auth.key ? "The saved API key is no longer valid; paste the current one." : "");
  }

  // never a failed request (a console error) for a wrong key: the station says yes or no
  async checkKey() {
    try { return await api("/ui-session"); } catch (err) { this.showSignIn(err.message); return null; }
  }

  showSignIn(message) {
    $("#app").hidden = true;
    $("#signin").hidden = false;
    $("#signin-error").textContent = message;
    $("#api-key").focus();
  }

  async signIn(key) {
    if (!key) return;
    const previous = auth.key;
    auth.save(key);
    const session = await this.checkKey();
    if (!session) return auth.save(previous);
    if (!session.signed_in) {
      auth.forget();
      return this.showSignIn("That API key is not valid for this station. Check it and try again.");
    }
    $("#signin").hidden = true;
    this.start(await api("/api/v1/printers"));
  }

  async start(printers) {
    $("#signin").hidden = true;
    $("#app").hidden = false;
    $("#stop-all").hidden = false;
    $("#sign-out").hidden = !auth.key;
    this.controls = new Controls(this);
    this.jobs = new JobLists(this);
    this.layers = new LayerView(this);
    this.upload = new Upload(this);
    const box = $("#printers");
    for (const status of printers) {
      const card = new PrinterCard(status.name, this);
      this.cards.set(status.name, card);
      box.append(card.node);
      $("#printer-tabs").append(el("button", { role: "tab", "data-printer": status.name,
        onclick: () => this.select(status.name) }, status.name));
    }
    this.applyStatus(printers);
    this.select(printers[0]?.name);
    setInterval(() => this.tick(), 1000);
    this.openStream();
    await Promise.all([
      api("/api/v1/ui/options").then((o) => this.upload.setOptions(o)),
      ...printers.map((p) => api(`/api/v1/printers/${p.name}/temperatures`).then((r) => this.cards.get(p.name).chart.replace(r))),
      ...printers.map((p) => this.controls.poll(p.name)),
      this.jobs.refresh(),
    ]).catch((err) => this.notify(err.message));
  }

  select(name) {
    if (!name) return;
    this.selected = name;
    for (const [n, card] of this.cards) card.node.classList.toggle("selected", n === name);
    for (const tab of document.querySelectorAll("#printer-tabs button"))
      tab.setAttribute("aria-selected", tab.dataset.printer === name);
    this.controls.showPrinter(name);
    this.detailChanged();
  }

  detailChanged() {
    const card = this.cards.get(this.selected);
    this.controls.setState(card?.status);
    this.layers.followJob(card?.job || null);
  }

  applyStatus(printers) {
    for (const status of printers) this.cards.get(status.name)?.update(status);
    this.detailChanged();
  }

  async refresh() {
    try {
      this.applyStatus(await api("/api/v1/printers"));
      this.refreshJobs();
    } catch (err) {
      if (err.status === 401 || err.status === 403) return this.showSignIn("The API key stopped working; sign in again.");
      this.notify(err.message);
    }
  }

  tick() { for (const card of this.cards.values()) card.render(); }

  notify(message) {
    const banner = $("#banner");
    banner.textContent = message;
    banner.hidden = !message;
    clearTimeout(this.notifyTimer);
    if (message) this.notifyTimer = setTimeout(() => { banner.hidden = true; }, 8000);
  }

  async emergencyStop(names) {
    const results = await Promise.allSettled(names.map((n) =>
      api(`/api/v1/printers/${n}/emergency-stop`, { method: "POST" })));
    const failed = results.map((r, i) => r.status === "rejected" ? `${names[i]}: ${r.reason.message}` : null).filter(Boolean);
    this.notify(failed.length ? `Emergency stop: ${failed.join("; ")}` : `M112 sent to ${names.join(", ")}`);
    this.refreshSoon();
  }

  // ---- live updates -----------------------------------------------------------------

  setLink(mode) {
    const pill = $("#link-state");
    pill.textContent = mode === "live" ? "live" : "polling";
    pill.className = `pill ${mode}`;
  }

  openStream() {
    if (!window.EventSource) return this.startPolling();
    const source = this.source = new EventSource(eventsUrl());
    source.onopen = () => { this.stopPolling(); this.setLink("live"); this.refreshSoon(); };
    source.onerror = () => {
      this.startPolling();
      if (source.readyState === EventSource.CLOSED) { // refused (503, 403): try again later
        setTimeout(() => { if (this.source === source) this.openStream(); }, STREAM_RETRY_MS);
      }
    };
    const on = (type, fn) => source.addEventListener(type, (e) => fn(JSON.parse(e.data)));
    on("hello", (e) => this.applyStatus(e.printers));
    on("temperature", (e) => {
      const card = this.cards.get(e.printer);
      if (!card) return;
      card.chart.add(e);
      card.showTemperature(e);
    });
    on("progress", (e) => {
      this.cards.get(e.printer)?.onProgress(e);
      if (e.printer === this.selected) this.detailChanged();
    });
    on("job", () => this.refreshSoon());
    on("printer", () => this.refreshSoon());
    on("bed", () => this.refreshSoon());
    on("terminal", (e) => { for (const line of e.lines) this.controls.add(e.printer, line); });
  }

  startPolling() {
    this.setLink("polling");
    if (this.pollTimer) return;
    this.pollTimer = setInterval(async () => {
      await this.refresh();
      for (const name of this.printerNames()) {
        const card = this.cards.get(name);
        const t = card.status?.temperature;
        if (t) card.chart.add(t);
      }
      if (this.selected) this.controls.poll(this.selected).catch(() => {});
    }, POLL_MS);
  }

  stopPolling() {
    clearInterval(this.pollTimer);
    this.pollTimer = null;
  }
}

new App().boot();
