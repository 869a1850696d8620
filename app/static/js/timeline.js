// Frame-to-node assignment plot on <canvas>. Points are written straight into an ImageData buffer (one
// pass over the parallel arrays), so 45,000 frames draw in a few milliseconds; the playhead and the
// entry cut live on an overlay canvas so scrubbing never redraws the points.
export const MARGIN = { left: 44, right: 12, top: 8, bottom: 20 };
const NULL_BAND = 16;

function fit(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const w = Math.max(200, Math.round(canvas.clientWidth * ratio));
  const h = Math.round(Number(canvas.getAttribute("height")) * ratio);
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  canvas.style.height = `${canvas.getAttribute("height")}px`;
  return ratio;
}

function lowerBound(arr, x) {
  let lo = 0, hi = arr.length;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (arr[mid] < x) lo = mid + 1; else hi = mid; }
  return lo;
}

export class Timeline {
  constructor(info, canvas, overlay, { onPick, onCutDrag, writable }) {
    Object.assign(this, { info, canvas, overlay, onPick, onCutDrag, writable });
    this.data = null;
    this.revisits = [];
    this.playhead = 0;
    this.cut = null;
    this.dragCut = null;
    this.lastDrawMs = null;
    overlay.addEventListener("pointerdown", (e) => this._down(e));
    overlay.addEventListener("pointermove", (e) => this._move(e));
    overlay.addEventListener("pointerup", (e) => this._up(e));
    overlay.addEventListener("pointerleave", () => { this.hover = null; this.drawOverlay(); });
    new ResizeObserver(() => this.draw()).observe(canvas);
  }

  set(data, revisits) {
    this.data = data;
    this.frames = Int32Array.from(data.video_frame);
    this.revisits = revisits;
    this.cut = data.entry_cut?.video_frame ?? null;
    this.maxNode = data.node.reduce((m, n) => (n !== null && n > m ? n : m), 0);
    this.draw();
  }

  get plotW() { return this.canvas.width - (MARGIN.left + MARGIN.right) * this.ratio; }
  get plotH() { return this.canvas.height - (MARGIN.top + MARGIN.bottom + NULL_BAND) * this.ratio; }
  xOf(frame) { return (MARGIN.left * this.ratio) + (frame / Math.max(1, this.info.frames - 1)) * this.plotW; }
  frameAt(clientX) {
    const r = this.overlay.getBoundingClientRect();
    const x = (clientX - r.left) * this.ratio;
    const f = ((x - MARGIN.left * this.ratio) / this.plotW) * (this.info.frames - 1);
    return Math.max(0, Math.min(this.info.frames - 1, Math.round(f)));
  }

  draw() {
    this.ratio = fit(this.canvas);
    fit(this.overlay);
    const t0 = performance.now();
    const ctx = this.canvas.getContext("2d");
    const { width: W, height: H } = this.canvas;
    ctx.clearRect(0, 0, W, H);
    if (!this.data) { this.drawOverlay(); return; }
    const r = this.ratio, left = MARGIN.left * r, top = MARGIN.top * r, pw = this.plotW, ph = this.plotH;
    const nullY = top + ph + (NULL_BAND / 2) * r;
    const img = ctx.createImageData(W, H);
    const px = img.data;
    // Dots grow on short procedures (one per frame fills the width), never above 6 CSS pixels.
    const size = Math.max(2, Math.min(Math.round(6 * r), Math.round(pw / Math.max(1, this.data.node.length))));
    const { node, mass } = this.data;
    const frames = this.frames, span = Math.max(1, this.info.frames - 1), maxNode = Math.max(1, this.maxNode);
    for (let i = 0; i < frames.length; i++) {
      const x = Math.round(left + (frames[i] / span) * pw);
      const n = node[i];
      const y = n === null ? Math.round(nullY) : Math.round(top + ph - (n / maxNode) * ph);
      // Darker = more posterior mass; unlocalized frames in light grey.
      const shade = n === null ? 150 : Math.round(150 - 130 * Math.min(1, mass[i]));
      const [cr, cg, cb] = n === null ? [shade, shade, shade] : [20, Math.round(shade * 0.6), shade + 60];
      for (let dy = 0; dy < size; dy++) {
        const yy = y + dy - (size >> 1);
        if (yy < 0 || yy >= H) continue;
        let o = (yy * W + x - (size >> 1)) * 4;
        for (let dx = 0; dx < size; dx++, o += 4) { px[o] = cr; px[o + 1] = cg; px[o + 2] = cb; px[o + 3] = 255; }
      }
    }
    ctx.putImageData(img, 0, 0);
    ctx.fillStyle = "#e8710a";
    for (const ev of this.revisits) {
      const x = left + (ev.video_frame / span) * pw, y = top + ph - (ev.node / maxNode) * ph;
      ctx.beginPath(); ctx.arc(x, y, 3 * r, 0, 2 * Math.PI); ctx.fill();
    }
    this._axes(ctx, left, top, pw, ph, maxNode);
    this.lastDrawMs = performance.now() - t0;
    this.canvas.dataset.drawMs = this.lastDrawMs.toFixed(2);
    this.canvas.dataset.points = String(frames.length);
    this.drawOverlay();
  }

  _axes(ctx, left, top, pw, ph, maxNode) {
    const r = this.ratio;
    ctx.strokeStyle = "#9aa1ad"; ctx.lineWidth = r; ctx.fillStyle = "#5b6474";
    ctx.font = `${11 * r}px system-ui, sans-serif`;
    ctx.beginPath(); ctx.moveTo(left, top); ctx.lineTo(left, top + ph + NULL_BAND * r); ctx.lineTo(left + pw, top + ph + NULL_BAND * r); ctx.stroke();
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (const n of [0, Math.round(maxNode / 2), maxNode]) ctx.fillText(String(n), left - 4 * r, top + ph - (n / maxNode) * ph);
    ctx.fillText("–", left - 4 * r, top + ph + (NULL_BAND / 2) * r);
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    const span = this.info.frames - 1;
    for (let k = 0; k <= 5; k++) {
      const f = Math.round((k / 5) * span);
      ctx.textAlign = k === 0 ? "left" : k === 5 ? "right" : "center";
      ctx.fillText(String(f), left + (f / Math.max(1, span)) * pw, top + ph + (NULL_BAND + 3) * r);
    }
    ctx.save(); ctx.translate(10 * r, top + ph / 2); ctx.rotate(-Math.PI / 2); ctx.textAlign = "center"; ctx.fillText("node", 0, 0); ctx.restore();
  }

  setPlayhead(videoFrame) { this.playhead = videoFrame; this.drawOverlay(); }

  drawOverlay() {
    const ctx = this.overlay.getContext("2d");
    const { width: W, height: H } = this.overlay;
    ctx.clearRect(0, 0, W, H);
    if (!this.ratio) return;
    const r = this.ratio;
    const line = (frame, color, width) => {
      const x = this.xOf(frame);
      ctx.strokeStyle = color; ctx.lineWidth = width * r;
      ctx.beginPath(); ctx.moveTo(x, MARGIN.top * r); ctx.lineTo(x, H - MARGIN.bottom * r); ctx.stroke();
      return x;
    };
    const cut = this.dragCut ?? this.cut;
    if (cut !== null) {
      const x = line(cut, "#b3261e", 2);
      ctx.fillStyle = "#b3261e";
      ctx.fillRect(x - 5 * r, MARGIN.top * r, 10 * r, 10 * r);
      ctx.font = `${11 * r}px system-ui, sans-serif`; ctx.textAlign = "left"; ctx.textBaseline = "top";
      ctx.fillText(`end of insertion ${cut}`, x + 7 * r, MARGIN.top * r);
    }
    line(this.playhead, "#1d2330", 1);
    if (this.hover !== null && this.hover !== undefined) line(this.hover, "rgba(29,35,48,.35)", 1);
  }

  assignmentAt(videoFrame) {
    if (!this.data || !this.frames.length) return null;
    let i = lowerBound(this.frames, videoFrame);
    if (i >= this.frames.length || (i > 0 && videoFrame - this.frames[i - 1] < this.frames[i] - videoFrame)) i -= 1;
    return { video_frame: this.frames[i], node: this.data.node[i], mass: this.data.mass[i] };
  }

  _nearCut(e) {
    if (this.cut === null || !this.writable) return false;
    const rect = this.overlay.getBoundingClientRect();
    return Math.abs((e.clientX - rect.left) * this.ratio - this.xOf(this.cut)) < 7 * this.ratio;
  }

  _down(e) {
    if (!this.data) return;
    if (this._nearCut(e)) {
      this.dragCut = this.cut;
      this.overlay.setPointerCapture(e.pointerId);
    } else {
      const a = this.assignmentAt(this.frameAt(e.clientX));
      this.onPick(this.frameAt(e.clientX), a);
    }
  }

  _move(e) {
    if (!this.data) return;
    if (this.dragCut !== null) this.dragCut = this.frameAt(e.clientX);
    this.hover = this.frameAt(e.clientX);
    this.overlay.style.cursor = this.dragCut !== null || this._nearCut(e) ? "ew-resize" : "crosshair";
    const a = this.assignmentAt(this.hover);
    this.overlay.title = a ? `frame ${a.video_frame}: ${a.node === null ? "not localized" : `node ${a.node}`} (mass ${a.mass})` : "";
    this.drawOverlay();
  }

  _up() {
    if (this.dragCut === null) return;
    const frame = this.dragCut;
    this.dragCut = null;
    if (frame !== this.cut) this.onCutDrag(frame);
    this.drawOverlay();
  }
}

export function drawGrowth(canvas, growth, frames) {
  const r = fit(canvas);
  const ctx = canvas.getContext("2d");
  const { width: W, height: H } = canvas;
  ctx.clearRect(0, 0, W, H);
  const left = MARGIN.left * r, top = MARGIN.top * r, pw = W - (MARGIN.left + MARGIN.right) * r, ph = H - (MARGIN.top + MARGIN.bottom) * r;
  const xs = growth.video_frame, ys = growth.nodes, maxY = ys.reduce((m, y) => Math.max(m, y), 1), span = Math.max(1, frames - 1);
  ctx.strokeStyle = "#9aa1ad"; ctx.lineWidth = r;
  ctx.beginPath(); ctx.moveTo(left, top); ctx.lineTo(left, top + ph); ctx.lineTo(left + pw, top + ph); ctx.stroke();
  ctx.strokeStyle = "#2456a6"; ctx.lineWidth = 2 * r;
  ctx.beginPath();
  xs.forEach((f, i) => { const x = left + (f / span) * pw, y = top + ph - (ys[i] / maxY) * ph; i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
  ctx.stroke();
  ctx.fillStyle = "#5b6474"; ctx.font = `${11 * r}px system-ui, sans-serif`;
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  ctx.fillText(String(maxY), left - 4 * r, top); ctx.fillText("0", left - 4 * r, top + ph);
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  ctx.fillText("video frame", left + pw / 2, top + ph + 4 * r);
  ctx.fillText(String(frames - 1), left + pw - 10 * r, top + ph + 4 * r);
}
