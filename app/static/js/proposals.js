// Sighting proposals: where else the system found a tracked lesion, grouped by track, each thumbnail
// beside the track's representative view. A accepts the selected proposal (a new box, tracked at
// once), X dismisses it (never proposed again), J jumps to its frame, [ and ] select the previous and
// next. Nothing becomes a track without the physician's key or click.
import { api } from "./api.js";
import { el, fmtNum, showStatus } from "./dom.js";

const TERMS = ["appearance", "place", "size"];

export class Proposals {
  constructor(info, { list, status, searchButton, onSeek, onAccepted, onJob, trackOf }) {
    Object.assign(this, { info, list, status, onSeek, onAccepted, onJob, trackOf });
    this.items = [];
    this.selected = null;
    searchButton?.addEventListener("click", () => this.search());
    this.searchButton = searchButton;
  }

  say(text, kind = "") { showStatus(this.status, text, kind); }

  async load() {
    this.items = await api(`/api/procedures/${this.info.id}/proposals?status=pending`);
    if (!this.items.some((p) => p.id === this.selected)) this.selected = this.items[0]?.id ?? null;
    this.render();
  }

  current() { return this.items.find((p) => p.id === this.selected) || null; }

  step(delta) {
    if (!this.items.length) return;
    const at = Math.max(0, this.items.findIndex((p) => p.id === this.selected));
    this.selected = this.items[(at + delta + this.items.length) % this.items.length].id;
    this.render();
  }

  select(id) { this.selected = id; this.render(); }

  jump() {
    const p = this.current();
    if (p) this.onSeek(p.frame);
  }

  async accept(id = this.selected) {
    if (!this.info.writable || id === null) return;
    try {
      const done = await api(`/api/proposals/${id}/accept`, { method: "POST" });
      this.say(`Accepted proposal ${id}: box ${done.prompt_id} at frame ${done.proposal.frame}` +
        (done.job_id ? `, tracking it (job ${done.job_id}).` : " (accepted before)."), "ok");
      await this.load();
      this.onAccepted(done);
    } catch (err) {
      this.say(`Not accepted: ${err.message}`, "error");
    }
  }

  async dismiss(id = this.selected) {
    if (!this.info.writable || id === null) return;
    try {
      await api(`/api/proposals/${id}/dismiss`, { method: "POST" });
      this.say(`Dismissed proposal ${id}: that place is not proposed again.`, "ok");
      await this.load();
    } catch (err) {
      this.say(`Not dismissed: ${err.message}`, "error");
    }
  }

  async search() {
    try {
      const job = await api(`/api/procedures/${this.info.id}/proposals/search`, { method: "POST", body: {} });
      this.say(`Searching every track's lesion again (job ${job.id}); progress is shown above.`);
      this.onJob(job);
      return job;
    } catch (err) {
      this.say(`Search not started: ${err.message}`, "error");
      return null;
    }
  }

  render() {
    if (!this.items.length) {
      this.list.replaceChildren(el("p", { class: "meta" }, "No proposals waiting. After a box is tracked, the system searches the procedure for the same lesion."));
      return;
    }
    const groups = new Map();
    for (const p of this.items) {
      const key = p.track_id ?? `prompt ${p.source_prompt_id}`;
      if (!groups.has(key)) groups.set(key, []);
      groups.get(key).push(p);
    }
    this.list.replaceChildren(...[...groups.entries()].map(([key, items]) => this.group(key, items)));
  }

  group(key, items) {
    const track = typeof key === "number" ? this.trackOf(key) : null;
    const rep = track && track.representative_frame !== null ? el("figure", { class: "proposal-track" },
      el("img", { src: `/api/tracks/${track.id}/outline/${track.representative_frame}.jpg`, loading: "lazy",
        alt: `Track ${track.id}, representative frame ${track.representative_frame}` }),
      el("figcaption", { class: "meta" }, `track #${track.id} · representative · ${track.representative_frame}`)) : null;
    return el("div", { class: "proposal-group", "data-track": key },
      el("h3", {}, typeof key === "number" ? `Track #${key}: seen elsewhere?` : `${key}: seen elsewhere?`),
      el("div", { class: "proposal-row" }, rep, items.map((p) => this.card(p))));
  }

  card(p) {
    const terms = TERMS.map((t) => `${t} ${fmtNum(p.components[t], 2)}`).join(" · ");
    const buttons = this.info.writable ? [
      el("button", { type: "button", class: "primary", "data-action": "accept", onclick: () => this.accept(p.id) }, "Accept (A)"),
      el("button", { type: "button", "data-action": "dismiss", onclick: () => this.dismiss(p.id) }, "Dismiss (X)")] : [];
    return el("figure", { class: `proposal${p.id === this.selected ? " selected" : ""}`, "data-proposal": p.id,
      onclick: (e) => { if (!e.target.closest("button")) this.select(p.id); } },
      el("img", { src: `/api/proposals/${p.id}/thumbnail.jpg`, loading: "lazy", alt: `Proposal ${p.id} at frame ${p.frame}`,
        onerror: (e) => e.target.replaceWith(el("span", { class: "error" }, `frame ${p.frame} unavailable`)) }),
      el("figcaption", {},
        el("button", { type: "button", class: "link", onclick: () => { this.select(p.id); this.onSeek(p.frame); } }, `#${p.rank} · frame ${p.frame} (J)`),
        el("div", { class: "meta" }, `score ${fmtNum(p.score, 2)} · ${terms}`),
        ...buttons));
  }
}
