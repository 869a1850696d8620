// Lesion prompt boxes on the frame, in SOURCE pixels (the SVG's viewBox is the video's size, so the
// displayed frame may be scaled freely). Draw (N, then drag), move, resize by the corners, delete;
// every edit is one undo step (Ctrl+Z), undone through the same API calls.
import { api } from "./api.js";

const NS = "http://www.w3.org/2000/svg";
const MIN_SIDE = 3;

function svgEl(tag, attrs) {
  const node = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  return node;
}

const boxOf = (p) => [p.x0, p.y0, p.x1, p.y1];

/** The box a drag gives at source point (x, y): `d.kind` is draw (from `d.start`), move (`d.before`
 * shifted, kept inside the frame) or a corner resize of `d.before` (corners 0 top-left, 1 top-right,
 * 2 bottom-right, 3 bottom-left). Shared by the prompt editor and the track corrections. */
export function draggedBox(d, x, y, width, height) {
  if (d.kind === "draw") {
    return [Math.min(d.start[0], x), Math.min(d.start[1], y), Math.max(d.start[0], x), Math.max(d.start[1], y)];
  }
  if (d.kind === "move") {
    const [x0, y0, x1, y1] = d.before;
    const dx = Math.max(-x0, Math.min(width - x1, x - d.start[0]));
    const dy = Math.max(-y0, Math.min(height - y1, y - d.start[1]));
    return [x0 + dx, y0 + dy, x1 + dx, y1 + dy];
  }
  const b = [...d.before];
  if (d.corner === 0 || d.corner === 3) b[0] = x; else b[2] = x;
  if (d.corner === 0 || d.corner === 1) b[1] = y; else b[3] = y;
  return [Math.min(b[0], b[2]), Math.min(b[1], b[3]), Math.max(b[0], b[2]), Math.max(b[1], b[3])];
}

export class BoxEditor {
  constructor(info, svg, { onStatus, onChange }) {
    Object.assign(this, { info, svg, onStatus, onChange });
    this.prompts = [];
    this.trackBoxes = [];
    this.frame = 0;
    this.selected = null;
    this.selectedTrack = null;  // the track whose box corrections.js lets the physician drag
    this.drawing = false;
    this.undoStack = [];
    this.renamed = new Map();  // prompt ids re-created by an undo: old id -> new id
    new ResizeObserver(() => this.render()).observe(svg);
    if (info.writable) {
      svg.addEventListener("pointerdown", (e) => this._down(e));
      svg.addEventListener("pointermove", (e) => this._move(e));
      svg.addEventListener("pointerup", (e) => this._up(e));
      svg.addEventListener("pointercancel", () => { this.drag = null; this.render(); });
    }
  }

  async load() {
    this.prompts = await api(`/api/procedures/${this.info.id}/prompts`);
    this.render();
    this.onChange(this);
  }

  setFrame(videoFrame) { this.frame = videoFrame; this.render(); }
  setTrackBoxes(boxes) { this.trackBoxes = boxes; this.render(); }
  here() { return this.prompts.filter((p) => p.frame === this.frame); }

  startDrawing() {
    if (!this.info.writable) return;
    this.drawing = true;
    this.svg.classList.add("drawing");
    this.onStatus("Drag on the frame to draw the lesion box (Esc cancels).");
  }

  cancel() {
    this.drawing = false;
    this.drag = null;
    this.svg.classList.remove("drawing");
    this.select(null);
  }

  select(id) { this.selected = id; this.render(); this.onChange(this); }

  _point(e) {
    const pt = this.svg.createSVGPoint();
    pt.x = e.clientX; pt.y = e.clientY;
    const p = pt.matrixTransform(this.svg.getScreenCTM().inverse());
    return [Math.max(0, Math.min(this.info.width, p.x)), Math.max(0, Math.min(this.info.height, p.y))];
  }

  _down(e) {
    if (e.button !== 0) return;
    const [x, y] = this._point(e);
    const target = e.target;
    if (this.drawing) {
      this.drag = { kind: "draw", start: [x, y], box: [x, y, x, y] };
    } else if (target.dataset.handle !== undefined) {
      const p = this.prompts.find((q) => q.id === Number(target.dataset.prompt));
      this.drag = { kind: "resize", prompt: p, corner: Number(target.dataset.handle), before: boxOf(p), box: boxOf(p) };
    } else if (target.dataset.prompt) {
      const p = this.prompts.find((q) => q.id === Number(target.dataset.prompt));
      this.selected = p.id;
      this.drag = { kind: "move", prompt: p, start: [x, y], before: boxOf(p), box: boxOf(p) };
      this.onChange(this);
    } else {
      this.select(null);
      return;
    }
    this.svg.setPointerCapture(e.pointerId);
    e.preventDefault();
  }

  _move(e) {
    const d = this.drag;
    if (!d) return;
    const [x, y] = this._point(e);
    d.box = draggedBox(d, x, y, this.info.width, this.info.height);
    this.render();
  }

  async _up() {
    const d = this.drag;
    this.drag = null;
    if (!d) return;
    const box = d.box.map((v) => Math.round(v * 10) / 10);
    if (d.kind === "draw") {
      this.drawing = false;
      this.svg.classList.remove("drawing");
      if (box[2] - box[0] < MIN_SIDE || box[3] - box[1] < MIN_SIDE) {
        this.onStatus("Box too small: drag further (press N to try again).", "error");
        this.render();
        return;
      }
      await this._do(async () => {
        const p = await api(`/api/procedures/${this.info.id}/prompts`, { method: "POST", body: { frame: this.frame, box } });
        this.prompts.push(p);
        this.selected = p.id;
        this.undoStack.push({ kind: "create", id: p.id });
        return `Box ${p.id} saved at frame ${p.frame}.`;
      });
    } else if (box.some((v, i) => Math.abs(v - d.before[i]) > 0.05)) {
      await this._do(async () => {
        await this._patch(d.prompt.id, box);
        this.undoStack.push({ kind: "update", id: d.prompt.id, box: d.before });
        return `Box ${d.prompt.id} ${d.kind === "move" ? "moved" : "resized"}.`;
      });
    }
    this.render();
  }

  async _patch(id, box) {
    const p = await api(`/api/prompts/${id}`, { method: "PATCH", body: { box } });
    this.prompts = this.prompts.map((q) => (q.id === id ? p : q));
    return p;
  }

  async deleteSelected() {
    const p = this.prompts.find((q) => q.id === this.selected);
    if (!p || !this.info.writable) return;
    // The API deletes the box's track with it: never let that happen silently.
    if (p.track_id && !window.confirm(`Box ${p.id} has track ${p.track_id}. Deleting the box deletes the track too. Delete both?`)) return;
    await this._do(async () => {
      await api(`/api/prompts/${p.id}`, { method: "DELETE" });
      this.prompts = this.prompts.filter((q) => q.id !== p.id);
      this.selected = null;
      this.undoStack.push({ kind: "delete", prompt: p });
      return `Box ${p.id} deleted${p.track_id ? ` with its track ${p.track_id}` : ""}.`;
    });
  }

  async undo() {
    const step = this.undoStack.pop();
    if (!step) { this.onStatus("Nothing to undo."); return; }
    const id = (x) => this.renamed.get(x) ?? x;
    const ok = await this._do(async () => {
      if (step.kind === "create") {
        await api(`/api/prompts/${id(step.id)}`, { method: "DELETE" });
        this.prompts = this.prompts.filter((q) => q.id !== id(step.id));
        return `Undone: box ${id(step.id)} removed.`;
      }
      if (step.kind === "update") {
        await this._patch(id(step.id), step.box);
        return `Undone: box ${id(step.id)} is back where it was.`;
      }
      const old = step.prompt;
      const p = await api(`/api/procedures/${this.info.id}/prompts`, { method: "POST",
        body: { frame: old.frame, box: boxOf(old), label: old.label } });
      this.renamed.set(old.id, p.id);
      this.prompts.push(p);
      return `Undone: box restored as ${p.id}${old.track_id ? " (track it again to restore its track)" : ""}.`;
    });
    if (!ok) this.undoStack.push(step);
  }

  async _do(fn) {
    try {
      this.onStatus(await fn(), "ok");
      return true;
    } catch (err) {
      this.onStatus(`Not saved: ${err.message}`, "error");
      return false;
    } finally {
      this.render();
      this.onChange(this);
    }
  }

  render() {
    const nodes = [];
    // Line widths and labels in screen pixels, whatever the frame's display scale.
    const stroke = this.info.width / Math.max(1, this.svg.clientWidth || this.info.width);
    for (const t of this.trackBoxes) {
      const [x0, y0, x1, y1] = t.box;
      // A physician corrects a track by dragging its box or its corners (corrections.js).
      const sel = this.info.writable && t.id === this.selectedTrack;
      nodes.push(svgEl("rect", { x: x0, y: y0, width: x1 - x0, height: y1 - y0, "stroke-width": (sel ? 3 : 2) * stroke,
        class: `track-box${this.info.writable ? " correctable" : ""}${sel ? " selected" : ""}`, "data-track": t.id }));
      if (sel) {
        const h = 5 * stroke;
        [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].forEach(([cx, cy], i) => nodes.push(svgEl("rect", {
          x: cx - h, y: cy - h, width: 2 * h, height: 2 * h, class: `handle h${i}`, "data-track": t.id, "data-corner": i })));
      }
      nodes.push(svgEl("text", { x: x0, y: Math.max(y0 - 3 * stroke, 12 * stroke), class: "box-label", "font-size": 12 * stroke }));
      nodes.at(-1).textContent = `track ${t.id}`;
    }
    for (const p of this.here()) {
      const dragged = this.drag && this.drag.prompt?.id === p.id;
      const [x0, y0, x1, y1] = dragged ? this.drag.box : boxOf(p);
      const sel = p.id === this.selected;
      nodes.push(svgEl("rect", { x: x0, y: y0, width: x1 - x0, height: y1 - y0, "stroke-width": stroke * (sel ? 3 : 2),
        class: `prompt-box${sel ? " selected" : ""}`, "data-prompt": p.id, tabindex: "-1" }));
      if (sel && this.info.writable) {
        const h = 5 * stroke;
        [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].forEach(([cx, cy], i) => nodes.push(svgEl("rect", {
          x: cx - h, y: cy - h, width: 2 * h, height: 2 * h, class: `handle h${i}`, "data-prompt": p.id, "data-handle": i })));
      }
    }
    if (this.drag?.kind === "draw") {
      const [x0, y0, x1, y1] = this.drag.box;
      nodes.push(svgEl("rect", { x: x0, y: y0, width: x1 - x0, height: y1 - y0, class: "prompt-box drawing-box", "stroke-width": stroke * 2 }));
    }
    this.svg.replaceChildren(...nodes);
  }
}
