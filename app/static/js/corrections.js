// Track corrections in the viewer: drag a track's box or its corners, or redraw it (R), and it becomes
// a keyframe; K accepts the shown box as one, Shift+K deletes this frame's keyframe, E ends the track
// here (Shift+E: backward), S splits it here, G joins it with the next track picked, U undoes the
// track's latest correction. The server queues each and applies it in a `tracking.correct` job; the
// corrected box is shown at once and the lane and boxes are reloaded when the correction is done.
import { api } from "./api.js";
import { draggedBox } from "./boxes.js";
import { el, showStatus } from "./dom.js";

const MIN_SIDE = 3;
const PHYSICIAN = new Set(["drawn", "accepted"]);  // split and joined keyframes are the structure's
const ended = (c) => c.status === "done" || c.status === "failed";

export class Corrections {
  constructor(info, { tracks, boxes, svg, status, buttons, onSeek, onJob, promptFrame }) {
    Object.assign(this, { info, tracks, boxes, svg, status, onSeek, onJob, promptFrame });
    this.keyframes = new Map();  // track id -> its keyframes
    this.frame = 0;
    this.drag = null;
    this.redrawing = false;
    this.joinFrom = null;
    this.corrected = [];  // the tracks corrected on this page, latest last: what U undoes first
    if (!info.writable) return;
    svg.addEventListener("pointerdown", (e) => this._down(e));
    svg.addEventListener("pointermove", (e) => this._move(e));
    svg.addEventListener("pointerup", () => this._up());
    svg.addEventListener("pointercancel", () => { this.drag = null; this.tracks.setFrame(this.frame); });
    const on = (id, fn) => buttons[id]?.addEventListener("click", fn);
    on("accept", () => this.accept());
    on("redraw", () => this.startRedraw());
    on("deleteKeyframe", () => this.deleteKeyframe());
    on("end", () => this.end("forward"));
    on("split", () => this.split());
    on("join", () => this.startJoin());
    on("undo", () => this.undo());
  }

  say(text, kind = "") { showStatus(this.status, text, kind); }

  async load() {
    const lists = await Promise.all(this.tracks.tracks.map((t) => api(`/api/tracks/${t.id}/keyframes`)));
    this.keyframes = new Map(this.tracks.tracks.map((t, i) => [t.id, lists[i]]));
    this.tracks.renderLanes();
  }

  setFrame(videoFrame) { this.frame = videoFrame; }

  // The lane's marks: the physician's keyframes, and the prompt and structural keyframes apart.
  laneMarks(track) {
    const marks = (this.keyframes.get(track.id) || []).map((k) => [k.frame, PHYSICIAN.has(k.kind) ? "physician" : "structure",
      `keyframe (${k.kind}${k.pending ? ", being applied" : ""})`]);
    const prompt = this.promptFrame(track);
    if (prompt !== null && !marks.some(([f]) => f === prompt)) marks.push([prompt, "prompt", "prompt box"]);
    return marks.map(([frame, kind, what]) => el("button", { type: "button", class: `lane-key lane-key-${kind}`,
      style: `left:${this.tracks.xPct(frame)}%`, "data-frame": frame, title: `Track ${track.id}: ${what} at frame ${frame}`,
      "aria-label": `Track ${track.id}, ${what} at frame ${frame}`, onclick: () => this.onSeek(frame) }));
  }

  // The track to correct: the one picked (its box clicked, its lane selected) if it is on this frame,
  // else the only one here.
  target() {
    const here = this.boxes.trackBoxes.map((b) => b.id);
    if (here.includes(this.picked())) return this.picked();
    if (here.length === 1) return here[0];
    this.say(here.length ? "Several tracks here: click the box of the one to correct." : "No track on this frame.", "error");
    return null;
  }

  picked() { return this.boxes.selectedTrack ?? this.tracks.selected; }

  // The track whose box is corrected, or the second of a join (answers true then). Only the box's
  // selection: selecting the track in the list would reload its 3D panel at every drag.
  pick(id) {
    if (this.joinFrom !== null && id !== this.joinFrom) {
      const from = this.joinFrom;
      this.joinFrom = null;
      this.ask(from, "join", { track_id: id }, `Joining tracks ${from} and ${id}`);
      return true;
    }
    this.boxes.selectedTrack = id;
    this.boxes.render();
    return false;
  }

  onSelect(id) { this.pick(id); }

  _down(e) {
    if (e.button !== 0 || this.boxes.drawing) return;
    const t = e.target, start = this.boxes._point(e);
    let id = t.dataset.track !== undefined ? Number(t.dataset.track) : null;
    if (this.redrawing) {
      id = this.picked();
      this.drag = { kind: "draw", id, start, box: [...start, ...start] };
    } else if (id === null) {
      return;
    } else {
      if (this.pick(id)) return;
      const before = this.boxes.trackBoxes.find((b) => b.id === id).box;
      this.drag = { kind: t.dataset.corner !== undefined ? "resize" : "move", corner: Number(t.dataset.corner), id, start, before, box: before };
    }
    this.svg.setPointerCapture(e.pointerId);
    e.preventDefault();
  }

  _move(e) {
    const d = this.drag;
    if (!d) return;
    const [x, y] = this.boxes._point(e);
    d.box = draggedBox(d, x, y, this.info.width, this.info.height);
    this.showBox(d.id, d.box);
  }

  showBox(id, box) {
    const others = this.boxes.trackBoxes.filter((b) => b.id !== id);
    this.boxes.setTrackBoxes([...others, { id, box }]);
  }

  async _up() {
    const d = this.drag;
    this.drag = null;
    if (!d) return;
    this.redrawing = false;
    this.svg.classList.remove("drawing");
    const box = d.box.map((v) => Math.round(v * 10) / 10);
    if (box[2] - box[0] < MIN_SIDE || box[3] - box[1] < MIN_SIDE) {
      this.say("Box too small: nothing saved.", "error");
      this.tracks.setFrame(this.frame);
      return;
    }
    if (d.before && box.every((v, i) => Math.abs(v - d.before[i]) <= 0.05)) return;  // a click, not a correction
    this.optimistic(d.id, this.frame, box);
    await this.ask(d.id, "keyframes", { frame: this.frame, box }, `Keyframe of track ${d.id} at frame ${this.frame}`);
  }

  // The corrected box and its mark at once; the job's result replaces both when it is done.
  optimistic(id, frame, box) {
    const f = this.tracks.frames.get(id), i = f?.index.get(frame);
    if (i !== undefined) { f.box[i] = box; f.outside[i] = false; }
    const list = (this.keyframes.get(id) || []).filter((k) => k.frame !== frame);
    this.keyframes.set(id, [...list, { frame, kind: "drawn", pending: true }]);
    this.tracks.renderLanes();
    this.tracks.setFrame(frame);
    if (i === undefined) this.showBox(id, box);
  }

  startRedraw() {
    const id = this.target() ?? this.picked();
    if (id === null || id === undefined) { this.say("Pick a track first (click its lane or its box).", "error"); return; }
    this.pick(id);
    this.redrawing = true;
    this.svg.classList.add("drawing");
    this.say(`Drag on the frame to redraw track ${id}'s box at frame ${this.frame} (Esc cancels).`);
  }

  cancel() {
    this.redrawing = false;
    this.joinFrom = null;
    this.drag = null;
    this.svg.classList.remove("drawing");
  }

  accept() {
    const id = this.target();
    if (id !== null) this.ask(id, "accept", { frame: this.frame }, `Box of track ${id} at frame ${this.frame} accepted as a keyframe`);
  }

  deleteKeyframe() {
    const id = this.target();
    if (id === null) return;
    this.ask(id, `keyframes/${this.frame}`, null, `Keyframe of track ${id} at frame ${this.frame} deleted`, "DELETE");
  }

  end(direction) {
    const id = this.target();
    if (id !== null) this.ask(id, "end", { frame: this.frame, direction }, `Track ${id} ends at frame ${this.frame} (${direction})`);
  }

  split() {
    const id = this.target();
    if (id !== null) this.ask(id, "split", { frame: this.frame }, `Track ${id} split at frame ${this.frame}`);
  }

  startJoin() {
    const id = this.picked() ?? this.target();
    if (id === null || id === undefined) return;
    this.joinFrom = id;
    this.say(`Join track ${id} with… click the other track's lane or box (Esc cancels).`);
  }

  undo() {
    const id = this.corrected.at(-1) ?? this.picked() ?? this.target();
    if (id === null || id === undefined) return;
    this.ask(id, "undo", {}, `Undoing the latest correction of track ${id}`).then((c) => {
      if (c && this.corrected.at(-1) === id) this.corrected.pop();
    });
  }

  async ask(id, path, body, what, method = "POST") {
    let c;
    try {
      c = await api(`/api/tracks/${id}/${path}`, { method, body: body ?? undefined });
    } catch (err) {
      this.say(`Not saved: ${err.message}`, "error");
      await this.reload();
      return null;
    }
    if (path !== "undo") this.corrected.push(id);
    this.say(`${what}: queued (correction ${c.id}), applying…`);
    if (c.job_id) this.onJob({ id: c.job_id, stage: "tracking.correct", status: "queued" });
    const done = await this.settled(c.id);
    await this.reload();
    this.say(done.status === "done" ? `${what}: done${done.message ? ` (${done.message})` : ""}.` : `${what}: failed: ${done.message}`,
      done.status === "done" ? "ok" : "error");
    return done;
  }

  // Polls the procedure's corrections (as the page polls its jobs) until this one is applied.
  async settled(correctionId) {
    for (;;) {
      const all = await api(`/api/procedures/${this.info.id}/corrections`).catch(() => []);
      const c = all.find((x) => x.id === correctionId);
      if (c && ended(c)) return c;
      await new Promise((r) => setTimeout(r, 500));
    }
  }

  async reload() {
    await Promise.all([this.tracks.load(), this.boxes.load()]);
    await this.load();
    this.tracks.setFrame(this.frame);
  }
}
