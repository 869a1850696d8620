// Progress of long work a person waits for (an upload, an export): a <progress> bar with a text line
// of bytes, rate and time left, indeterminate (with elapsed time) while the size is not known, and
// the reader that counts a download's bytes as they arrive.
import { el } from "./dom.js";

export function fmtBytes(bytes) {
  if (bytes >= 1e9) return `${(bytes / 1e9).toFixed(2)} GB`;
  if (bytes >= 1e6) return `${(bytes / 1e6).toFixed(1)} MB`;
  return `${Math.max(bytes > 0 ? 1 : 0, Math.round(bytes / 1e3))} kB`;
}

export function fmtDuration(s) {
  if (!Number.isFinite(s)) return "–";
  if (s < 60) return `${Math.max(0, Math.round(s))} s`;
  const m = Math.floor(s / 60);
  return m < 60 ? `${m} min ${String(Math.round(s % 60)).padStart(2, "0")} s` : `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, "0")} min`;
}

// Bytes per second over the last `window` ms: a rate over the whole transfer would hide a connection
// that just slowed down, and one chunk's rate jumps about.
export class Rate {
  constructor(window = 5000) { this.window = window; this.samples = []; }
  add(bytes, at = performance.now()) {
    this.samples.push([at, bytes]);
    while (this.samples.length > 2 && at - this.samples[1][0] > this.window) this.samples.shift();
  }
  reset() { this.samples = []; }
  perSecond() {
    if (this.samples.length < 2) return null;
    const [t0, b0] = this.samples[0], [t1, b1] = this.samples[this.samples.length - 1];
    return t1 - t0 < 250 ? null : (b1 - b0) / ((t1 - t0) / 1000);
  }
}

// A bar and its text line in `node` (an element that holds both). `show(done, total, note)` with a
// known total fills the bar and writes "12.0 of 80.0 MB · 9.8 MB/s · about 7 s left"; `wait(note)` makes
// it indeterminate and counts the seconds; `hide()` removes it.
export function progressView(node, label) {
  const bar = el("progress", { max: "1", "aria-label": label });
  // Not a live region: it changes with every chunk. The bar carries the figures for assistive
  // technology (value, aria-valuetext); the page's status line announces the steps.
  const text = el("span", { class: "progress-text meta" });
  const rate = new Rate();
  let timer = null, since = 0, waiting = "";
  const tick = () => { text.textContent = `${waiting} ${fmtDuration((performance.now() - since) / 1000)}`; };
  node.replaceChildren(bar, text);
  node.hidden = false;
  const stopTimer = () => { clearInterval(timer); timer = null; };
  return {
    show(done, total, note = "") {
      stopTimer();
      rate.add(done);
      const f = total > 0 ? Math.min(1, done / total) : 0;
      const perS = rate.perSecond();
      const parts = [`${fmtBytes(done)} of ${fmtBytes(total)}`, `${Math.floor(100 * f)} %`];
      if (perS) parts.push(`${fmtBytes(perS)}/s`);
      if (perS && done < total) parts.push(`about ${fmtDuration((total - done) / perS)} left`);
      if (note) parts.push(note);
      bar.value = f;
      bar.setAttribute("aria-valuetext", parts.slice(0, 2).join(", "));
      text.textContent = parts.join(" · ");
    },
    // Waits in a row share one clock: the seconds count from the first.
    wait(note) {
      bar.removeAttribute("value");  // indeterminate: the browser animates it
      bar.setAttribute("aria-valuetext", note);
      waiting = note;
      if (!timer) {
        since = performance.now();
        timer = setInterval(tick, 1000);
      }
      tick();
    },
    // A dropped connection: the rate starts again once it is back.
    interrupted() { rate.reset(); },
    hide() { stopTimer(); node.hidden = true; node.replaceChildren(); },
  };
}

// The body of `response` as a Blob, calling onProgress(received, total) as chunks arrive; total is the
// Content-Length, or null when the server did not send one (or sent it for a compressed body).
export async function readWithProgress(response, onProgress) {
  const length = Number(response.headers.get("content-length"));
  const total = length > 0 && !response.headers.get("content-encoding") ? length : null;
  if (!response.body) {
    const blob = await response.blob();
    onProgress(blob.size, total);
    return blob;
  }
  const reader = response.body.getReader();
  const chunks = [];
  let received = 0;
  onProgress(0, total);
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    received += value.length;
    onProgress(received, total);
  }
  return new Blob(chunks, { type: response.headers.get("content-type") || "application/octet-stream" });
}
