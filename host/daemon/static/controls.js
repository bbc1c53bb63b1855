// Manual controls and the terminal of the selected printer. Controls that would spoil a
// running job (home, jog, extrude, motors off) are disabled while one is on the printer;
// the station refuses them too.
import { api } from "./api.js";
import { $, $$, el } from "./util.js";

const KEEP_LINES = 300;

export class Controls {
  constructor(app) {
    this.app = app;
    this.log = $("#terminal-log");
    this.lines = {}; // printer -> [{seq, direction, text}]
    this.seen = {}; // printer -> last seq shown
    for (const form of $$("#controls form[data-heater]")) {
      const heater = form.dataset.heater;
      form.addEventListener("submit", (e) => {
        e.preventDefault();
        this.send({ action: "temperature", heater, target: +form.target.value });
      });
      $("[data-off]", form).addEventListener("click", () => this.send({ action: "temperature", heater, target: 0 }));
    }
    $("#fan-set").addEventListener("click", () => this.send({ action: "fan", speed: +$("#fan-speed").value }));
    for (const b of $$("[data-home]")) b.addEventListener("click", () => this.send({ action: "home", axes: b.dataset.home }));
    for (const b of $$("[data-jog]")) b.addEventListener("click", () => {
      const axis = b.dataset.jog[0], sign = b.dataset.jog[1] === "+" ? 1 : -1;
      this.send({ action: "jog", [axis]: sign * +$("#jog-step").value });
    });
    $("#extrude").addEventListener("click", () => this.send({ action: "extrude", amount: +$("#extrude-mm").value }));
    $("#retract").addEventListener("click", () => this.send({ action: "extrude", amount: -$("#extrude-mm").value }));
    $("#motors-off").addEventListener("click", () => this.send({ action: "motors_off" }));
    $("#detail-estop").addEventListener("click", () => this.app.emergencyStop([this.app.selected]));
    $("#terminal-form").addEventListener("submit", (e) => { e.preventDefault(); this.terminal(); });
  }

  async send(body) {
    try {
      await api(`/api/v1/printers/${this.app.selected}/control`, { method: "POST", json: body });
    } catch (err) { this.app.notify(err.message); }
  }

  async terminal() {
    const input = $("#terminal-input");
    const command = input.value.trim();
    if (!command) return;
    const printer = this.app.selected;
    try {
      const entry = await api(`/api/v1/printers/${printer}/terminal`, { method: "POST", json: { command } });
      input.value = "";
      this.add(printer, entry);
    } catch (err) {
      this.add(printer, { seq: 0, direction: "error", text: err.message });
    }
  }

  // a terminal line from the event stream, the poll, or our own POST (each shown once)
  add(printer, entry) {
    if (entry.seq && entry.seq <= (this.seen[printer] || 0)) return;
    if (entry.seq) this.seen[printer] = entry.seq;
    const lines = (this.lines[printer] ||= []);
    const last = lines[lines.length - 1];
    if (last && last.direction === entry.direction && last.text === entry.text) {
      // a firmware that repeats itself takes one line: the station counts the repeats
      // (an entry comes again with a higher count); lines of its own are counted here
      last.repeat = entry.repeat > 1 ? entry.repeat : (last.repeat || 1) + 1;
      if (printer === this.app.selected && this.log.lastElementChild)
        this.log.lastElementChild.textContent = this.lineText(last);
      return;
    }
    lines.push({ ...entry });
    if (lines.length > KEEP_LINES) lines.shift();
    if (printer === this.app.selected) this.appendLine(lines[lines.length - 1]);
  }

  lineText(entry) {
    const prefix = entry.direction === "sent" ? "> " : entry.direction === "error" ? "! " : "";
    return prefix + entry.text + (entry.repeat > 1 ? `  (×${entry.repeat})` : "");
  }

  appendLine(entry) {
    const atBottom = this.log.scrollTop + this.log.clientHeight >= this.log.scrollHeight - 4;
    this.log.append(el("div", { class: entry.direction }, this.lineText(entry)));
    while (this.log.childElementCount > KEEP_LINES) this.log.firstElementChild.remove();
    if (atBottom) this.log.scrollTop = this.log.scrollHeight;
  }

  async poll(printer) {
    const lines = await api(`/api/v1/printers/${printer}/terminal`, { query: { after: this.seen[printer] || 0 } });
    for (const entry of lines) this.add(printer, entry);
  }

  showPrinter(printer) {
    this.log.replaceChildren();
    for (const entry of this.lines[printer] || []) this.appendLine(entry);
  }

  // enable what the selected printer allows now
  setState(status) {
    const key = `${this.app.selected} ${status?.state} ${!!status?.job}`;
    if (key === this.stateKey) return; // called on every progress event: only act on change
    this.stateKey = key;
    const connected = status && !["offline", "connecting", "error", "closed"].includes(status.state);
    const busy = !!(status && status.job);
    for (const b of $$("#controls button, #controls input, #controls select, #terminal button, #terminal input")) {
      if (b.id === "detail-estop") { b.disabled = !status || status.state === "offline"; continue; }
      b.disabled = !connected || (busy && b.classList.contains("disturb"));
    }
    $("#controls-note").textContent = !connected ? `(${status ? status.state : "no printer"})`
      : busy ? "(moves are off while a job runs)" : "";
  }
}
