// The frame player: scrubbing, stepping and playback, by registry index. It shows frames one of two ways.
//
// Video: the browser's own decoder plays and seeks the uploaded file (GET /api/procedures/{id}/video,
// HTTP range requests). requestVideoFrameCallback reports the media time of the frame actually put on
// screen; on a constant-rate video that is frame round((mediaTime - t0) * fps), t0 being frame 0's time,
// so the label, the boxes and the masks follow the frame shown, never merely the frame asked for.
// Paused, a jump also asks the server for the frame's JPEG and shows whichever comes first (both are
// exact); a step shows the server's JPEG and seeks the video once the steps pause. Once Layer 1 has
// written the frame pack (info.framesPacked), a jump does the same as a step: the server's JPEG is then
// one file read (~10 ms), where a seek decodes from the keyframe (40-150 ms at 1240x1080) on the cores
// the JPEG needs.
//
// JPEG: exact server-decoded frames (GET /api/procedures/{id}/frames/{i}.jpg). The page starts with it
// (the first frame appears without waiting for the video) and keeps it when the browser cannot play the
// file (the element's error event, a size other than the procedure's), when requestVideoFrameCallback is
// missing, or when a presented frame is off the constant-rate grid (variable frame rate: time no longer
// names a frame). Playback shows every registry frame in turn, at the video's rate or slower when the
// server cannot keep up; requests never queue, and the next few frames are prefetched.
const PREFETCH = 3;
const VIDEO_READY_MS = 20000;  // a video that has shown no frame by then is given up for JPEGs
const OFF_GRID = 0.3;          // |mediaTime * fps - nearest frame| beyond this: not a constant-rate video
const LOG_MAX = 3000;
const STEP_SEEK_DELAY_MS = 250;

export class Player {
  constructor(info, { img, video, wrap, scrub, label, gotoInput, playButton }) {
    Object.assign(this, { info, img, video, wrap, scrub, label, gotoInput, playButton });
    this.count = Math.max(1, Math.floor((info.frames - 1) / info.stride) + 1);
    this.fps = info.fps || 25;
    this.index = 0;
    this.frame = 0;          // the video frame asked for, or on screen while the video plays
    this.shownFrame = null;  // the video frame the <video> element has on screen
    this.imgFrame = null;    // in video mode, the frame of the server's JPEG shown over it (it came first)
    this.jpegFirst = 0;      // how often it did (for the browser tests' figures)
    this.mode = wrap.dataset.mode = "jpeg";
    this.playing = false;
    this.framesPacked = Boolean(info.framesPacked);
    this.listeners = [];
    this.waiters = [];
    this.fetchTimes = [];    // ms from asking for a frame to its being on screen
    this.playLog = [];       // [performance.now(), video frame] of each frame shown while playing
    this.prefetched = new Set();
    scrub.max = String(this.count - 1);
    scrub.addEventListener("input", () => this.show(Number(scrub.value)));
    gotoInput.max = String(info.frames - 1);
    gotoInput.addEventListener("change", () => this.showVideoFrame(Number(gotoInput.value)));
    playButton.addEventListener("click", () => this.toggle());
    img.addEventListener("load", () => this._loaded());
    img.addEventListener("error", () => this._failed());
    if (video && "requestVideoFrameCallback" in HTMLVideoElement.prototype) this._openVideo();
    else if (video) { video.hidden = true; this.videoProblem = "this browser has no requestVideoFrameCallback"; }
    if (!this.videoProblem && !video) wrap.dataset.video = "off";
  }

  url(index) { return `/api/procedures/${this.info.id}/frames/${index}.jpg`; }
  // The frame the overlays belong to: on screen in video mode, asked for (and loading) with JPEGs.
  get videoFrame() {
    if (this.mode !== "video") return this.frame;
    return this.imgFrame ?? this.shownFrame ?? this.frame;
  }
  onChange(fn) { this.listeners.push(fn); }
  _notify() { for (const fn of this.listeners) fn(this); }

  // Resolves once the frame of registry index `index` is on screen (for the browser tests).
  whenShown(index) {
    if (this.wrap.dataset.index === String(index)) return Promise.resolve();
    return new Promise((resolve) => this.waiters.push({ index, resolve }));
  }

  _shown(frame) {
    const index = Math.round(frame / this.info.stride);
    this.wrap.dataset.index = String(index);
    this.wrap.dataset.frame = String(frame);
    if (this.playing) {
      this.playLog.push([performance.now(), frame]);
      if (this.playLog.length > LOG_MAX) this.playLog.shift();
    }
    this.waiters = this.waiters.filter((w) => (w.index === index ? (w.resolve(), false) : true));
  }

  _label() {
    this.scrub.value = String(this.index);
    this.gotoInput.value = String(this.frame);
    this.label.textContent = `video frame ${this.frame} / ${this.info.frames - 1} · registry ${this.index} · ${fmtClock(this.frame / this.fps)}`;
  }

  show(index) {
    index = Math.max(0, Math.min(this.count - 1, Math.round(index)));
    const frame = index * this.info.stride;
    if (frame === this.frame && (this.mode === "video" || this.img.src)) return;
    this.forward = index === this.index + 1;
    const step = Math.abs(index - this.index) === 1;
    this.index = index;
    this.frame = frame;
    this._label();
    if (this.mode === "video") {  // listeners hear of it once it is on screen
      this._cancelDeferredSeek();
      if (this.playing) { this._seek(frame); return; }
      this._requestJpeg();
      // A step is the server's next frame (its decoder goes on by one), a browser seek would decode from
      // the keyframe again: the video follows once the steps pause. A jump races both decoders, unless
      // the frame pack makes every JPEG a read.
      if (step || this.framesPacked) this._deferSeek();
      else this._seek(frame);
      return;
    }
    if (this.loading === null || this.loading === undefined) this._request();
    else this.pending = true;
    this._notify();
  }

  showVideoFrame(frame) { this.show(Math.round(frame / this.info.stride)); }
  step(delta) { this.pause(); this.show(this.index + delta); }

  // --- JPEG frames
  // Paused in video mode, the server's JPEG of the frame asked for races the browser's seek, and
  // whichever is first is shown (both are the exact frame): a seek decodes from the keyframe, the server
  // may be nearer (the next frame of its decoder, its cache) or simply on another machine's cores.
  _requestJpeg() {
    if (this.loading === null || this.loading === undefined) this._request();
    else this.pending = true;
  }

  _request() {
    this.loading = this.index;
    this.pending = false;
    this.started = performance.now();
    this.img.src = this.url(this.index);
    this.img.alt = `Video frame ${this.frame}`;
  }

  _loaded() {
    if (this.loading === null || this.loading === undefined) return;
    this.fetchTimes.push(performance.now() - this.started);
    if (this.fetchTimes.length > 500) this.fetchTimes.shift();
    this.img.dataset.index = String(this.loading);
    if (this.mode === "video") { this._loadedOverVideo(); return; }
    this._shown(this.loading * this.info.stride);
    this.loading = null;
    this.error = null;
    if (this.pending) { this._request(); return; }
    // Prefetch only going forward frame by frame: after a jump, the server's decoder is better kept free
    // for the next jump than busy with frames ahead of this one.
    if (this.forward || this.playing) for (let k = 1; k <= PREFETCH; k++) this._prefetch(this.index + k);
    if (this.playing && this.mode === "jpeg") this._scheduleNext();
  }

  _loadedOverVideo() {
    const frame = this.loading * this.info.stride;
    this.loading = null;
    if (this.playing) return;
    // First: the video has not shown it yet, or a JPEG of another frame is up over the video (the
    // video's frame behind it may be this one, left from before: its seek then shows nothing new).
    if (frame === this.frame && (this.shownFrame !== frame || (this.imgFrame !== null && this.imgFrame !== frame))) {
      this.imgFrame = frame;
      this.jpegFirst += 1;
      this.img.hidden = false;
      this._shown(frame);
      this._notify();
    }
    if (this.pending && this.shownFrame !== this.frame && this.imgFrame !== this.frame) { this._request(); return; }
    this.pending = false;
    if (this.forward) for (let k = 1; k <= PREFETCH; k++) this._prefetch(this.index + k);
  }

  _failed() {
    if (this.mode === "video") { this.loading = null; this.pending = false; return; }  // the video will show it
    if (this.loading === null || this.loading === undefined) return;
    this.loading = null;
    this.error = `frame ${this.frame} could not be loaded`;
    this._notify();
    this.pause();
  }

  _prefetch(index) {
    if (index >= this.count || this.prefetched.has(index)) return;
    this.prefetched.add(index);
    const im = new Image();
    im.src = this.url(index);
  }

  _scheduleNext() {
    const due = 1000 / (this.fps / this.info.stride);
    const wait = Math.max(0, due - (performance.now() - this.started));
    clearTimeout(this.timer);
    this.timer = setTimeout(() => {
      if (!this.playing || this.mode !== "jpeg") return;
      if (this.index >= this.count - 1) { this.pause(); return; }
      this.show(this.index + 1);
    }, wait);
  }

  // --- the browser's decoder
  _openVideo() {
    const v = this.video;
    v.muted = true;
    v.preload = "auto";
    this.videoState = this.wrap.dataset.video = "opening";
    const giveUp = (why) => this._dropVideo(why);
    v.addEventListener("error", () => giveUp(`the browser cannot play this video (${v.error?.message || `media error ${v.error?.code}`})`));
    v.addEventListener("seeked", () => this._seeked());
    v.addEventListener("ended", () => { if (this.mode === "video") this.pause(); });
    v.addEventListener("loadeddata", () => {
      if (v.videoWidth !== this.info.width || v.videoHeight !== this.info.height) {
        giveUp(`the browser decodes ${v.videoWidth}×${v.videoHeight}, not ${this.info.width}×${this.info.height}`);
        return;
      }
      // Frame 0's media time anchors the time -> frame mapping (a stream may not start at 0).
      this._watchFrames();
      this.calibrating = true;
      v.currentTime = 0;
    }, { once: true });
    this.readyTimer = setTimeout(() => { if (this.mode !== "video") giveUp("the video showed no frame in time"); }, VIDEO_READY_MS);
    v.src = `/api/procedures/${this.info.id}/video`;
  }

  _dropVideo(why) {
    if (this.videoState === "dropped") return;
    const wasVideo = this.mode === "video";
    this.videoState = this.wrap.dataset.video = "dropped";
    this.videoProblem = why;
    clearTimeout(this.readyTimer);
    this._cancelDeferredSeek();
    this.video.pause();
    this.video.removeAttribute("src");
    this.video.load();
    this.video.hidden = true;
    this.mode = this.wrap.dataset.mode = "jpeg";
    this.img.hidden = false;
    if (wasVideo) {
      this.playing = false;
      this.playButton.textContent = "▶ Play";
      this._request();
    }
    this._notify();
  }

  _watchFrames() {
    this.video.requestVideoFrameCallback((now, meta) => {
      if (this.videoState === "dropped") return;
      this._presented(meta.mediaTime);
      this._watchFrames();
    });
  }

  _presented(mediaTime) {
    if (this.calibrating) {
      this.calibrating = false;
      this.t0 = mediaTime;
      const expected = this.info.frames / this.fps, duration = this.video.duration - this.t0;
      if (Number.isFinite(duration) && Math.abs(duration - expected) > 2 / this.fps + 0.05) {
        this._dropVideo(`the video lasts ${duration.toFixed(2)} s, not ${expected.toFixed(2)} s at ${this.fps} fps`);
        return;
      }
      this._seek(this.frame);
      return;
    }
    const exact = (mediaTime - this.t0) * this.fps, frame = Math.round(exact);
    if (Math.abs(exact - frame) > OFF_GRID) { this._dropVideo(`frame times are not on a ${this.fps} fps grid`); return; }
    if (this.mode !== "video") {
      if (frame !== this.frame) { this._seek(this.frame); return; }  // asked for another one meanwhile
      clearTimeout(this.readyTimer);
      this.mode = this.wrap.dataset.mode = "video";
      this.videoState = this.wrap.dataset.video = "shown";
      this.img.hidden = true;
      this.loading = null;
      this.pending = false;
      if (this.playing) this.video.play().catch((err) => this._dropVideo(`playback failed: ${err.message}`));
    }
    if (frame === this.seekTarget && this.seekStarted !== null) {
      this.fetchTimes.push(performance.now() - this.seekStarted);
      if (this.fetchTimes.length > 500) this.fetchTimes.shift();
      this.seekStarted = null;
    }
    if (this.imgFrame !== null) {
      // The JPEG of the frame asked for stays up until the video shows that frame too.
      if (!this.playing && this.imgFrame === this.frame && frame !== this.frame) { this.shownFrame = frame; return; }
      this.img.hidden = true;
      this.imgFrame = null;
    }
    // While playing, or once no seek is in flight or put off, the frame on screen is where the player is:
    // a late frame of the video must not take a paused player back from a jump it was just asked for.
    if ((this.playing || (!this.seeking && !this.seekDeferred)) && frame !== this.frame) {
      this.frame = frame;
      this.index = Math.round(frame / this.info.stride);
      this._label();
    }
    this.shownFrame = frame;
    this._shown(frame);
    this._notify();
  }

  // A seek put off until the steps pause. Until it starts, a frame the video presents is one it was
  // already showing (the frame before the jump), never where the player is.
  _deferSeek() {
    clearTimeout(this.seekTimer);
    this.seekDeferred = true;
    this.seekTimer = setTimeout(() => { this.seekDeferred = false; this._seek(this.frame); }, STEP_SEEK_DELAY_MS);
  }

  _cancelDeferredSeek() {
    clearTimeout(this.seekTimer);
    this.seekDeferred = false;
  }

  // One seek at a time: a newer request waits for the current seek and then jumps straight there.
  _seek(frame) {
    this.seekTarget = frame;
    if (this.seeking) return;
    this.seeking = true;
    this.seekingTo = frame;
    this.seekStarted = performance.now();
    this.video.currentTime = this.t0 + (frame + 0.5) / this.fps;
  }

  _seeked() {
    if (this.calibrating) return;
    this.seeking = false;
    if (this.seekTarget !== this.seekingTo) this._seek(this.seekTarget);
  }

  toggle() { this.playing ? this.pause() : this.play(); }

  play() {
    if (this.index >= this.count - 1) this.show(0);
    this._cancelDeferredSeek();  // a step's deferred seek would jump back once playing
    if (this.mode === "video" && this.shownFrame !== this.frame) this._seek(this.frame);
    this.playing = true;
    this.pending = false;
    this.playLog = [];
    this.playButton.textContent = "❚❚ Pause";
    this.playButton.setAttribute("aria-label", "Pause");
    if (this.mode === "video") {
      this.video.play().catch((err) => { if (this.playing) this._dropVideo(`playback failed: ${err.message}`); });
    } else if (this.loading === null || this.loading === undefined) this._scheduleNext();
  }

  pause() {
    const wasPlaying = this.playing;
    this.playing = false;
    clearTimeout(this.timer);
    if (this.mode === "video") {
      this.video.pause();
      // Stay on the frame on screen: the element's clock may be part-way into the next one.
      if (wasPlaying && this.shownFrame !== null && !this.seeking) {
        this.frame = this.shownFrame;
        this.index = Math.round(this.frame / this.info.stride);
        this._label();
      }
    }
    this.playButton.textContent = "▶ Play";
    this.playButton.setAttribute("aria-label", "Play");
  }
}

export function fmtClock(seconds) {
  const m = Math.floor(seconds / 60), s = seconds - 60 * m;
  return `${String(m).padStart(2, "0")}:${s.toFixed(2).padStart(5, "0")}`;
}
