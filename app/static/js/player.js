// The exact decoded frame by registry index, with scrubbing, stepping and playback. Playback shows
// every registry frame in turn, at the video's rate or slower when the server cannot keep up (no frame
// is skipped, so nothing is missed in review); requests never queue: the next one starts once the
// previous frame has loaded, and the next few frames are prefetched. Scrubbing jumps straight to the
// latest position asked for.
const PREFETCH = 3;

export class Player {
  constructor(info, { img, scrub, label, gotoInput, playButton }) {
    Object.assign(this, { info, img, scrub, label, gotoInput, playButton });
    this.count = Math.max(1, Math.floor((info.frames - 1) / info.stride) + 1);
    this.index = 0;
    this.playing = false;
    this.listeners = [];
    this.fetchTimes = [];
    this.prefetched = new Set();
    scrub.max = String(this.count - 1);
    scrub.addEventListener("input", () => this.show(Number(scrub.value)));
    gotoInput.max = String(info.frames - 1);
    gotoInput.addEventListener("change", () => this.showVideoFrame(Number(gotoInput.value)));
    playButton.addEventListener("click", () => this.toggle());
    img.addEventListener("load", () => this._loaded());
    img.addEventListener("error", () => this._failed());
  }

  url(index) { return `/api/procedures/${this.info.id}/frames/${index}.jpg`; }
  get videoFrame() { return this.index * this.info.stride; }
  onChange(fn) { this.listeners.push(fn); }

  show(index) {
    index = Math.max(0, Math.min(this.count - 1, Math.round(index)));
    if (index === this.index && this.img.src) return;
    this.index = index;
    this.scrub.value = String(index);
    this.gotoInput.value = String(this.videoFrame);
    const t = this.videoFrame / (this.info.fps || 25);
    this.label.textContent = `video frame ${this.videoFrame} / ${this.info.frames - 1} · registry ${index} · ${fmtClock(t)}`;
    if (!this.loading) this._request();
    else this.pending = true;
    for (const fn of this.listeners) fn(this);
  }

  showVideoFrame(frame) { this.show(Math.round(frame / this.info.stride)); }
  step(delta) { this.pause(); this.show(this.index + delta); }

  _request() {
    this.loading = this.index;
    this.pending = false;
    this.started = performance.now();
    this.img.src = this.url(this.index);
    this.img.alt = `Video frame ${this.videoFrame}`;
  }

  _loaded() {
    this.fetchTimes.push(performance.now() - this.started);
    if (this.fetchTimes.length > 500) this.fetchTimes.shift();
    this.img.dataset.index = String(this.loading);
    this.loading = null;
    this.error = null;
    if (this.pending) { this._request(); return; }
    for (let k = 1; k <= PREFETCH; k++) this._prefetch(this.index + k);
    if (this.playing) this._scheduleNext();
  }

  _failed() {
    this.loading = null;
    this.error = `frame ${this.videoFrame} could not be loaded`;
    for (const fn of this.listeners) fn(this);
    this.pause();
  }

  _prefetch(index) {
    if (index >= this.count || this.prefetched.has(index)) return;
    this.prefetched.add(index);
    const im = new Image();
    im.src = this.url(index);
  }

  _scheduleNext() {
    const due = 1000 / ((this.info.fps || 25) / this.info.stride);
    const wait = Math.max(0, due - (performance.now() - this.started));
    clearTimeout(this.timer);
    this.timer = setTimeout(() => {
      if (!this.playing) return;
      if (this.index >= this.count - 1) { this.pause(); return; }
      this.show(this.index + 1);
    }, wait);
  }

  toggle() { this.playing ? this.pause() : this.play(); }

  play() {
    if (this.index >= this.count - 1) this.show(0);
    this.playing = true;
    this.playButton.textContent = "❚❚ Pause";
    this.playButton.setAttribute("aria-label", "Pause");
    if (this.loading === null || this.loading === undefined) this._scheduleNext();
  }

  pause() {
    this.playing = false;
    clearTimeout(this.timer);
    this.playButton.textContent = "▶ Play";
    this.playButton.setAttribute("aria-label", "Play");
  }
}

export function fmtClock(seconds) {
  const m = Math.floor(seconds / 60), s = seconds - 60 * m;
  return `${String(m).padStart(2, "0")}:${s.toFixed(2).padStart(5, "0")}`;
}
