// Resumable chunked upload: create, PUT chunks at the server's offset, complete. A dropped
// connection is retried from the offset the server reports, so multi-GB files survive it, and the
// upload's id is kept in localStorage under the file's name, size and date: choosing the same file
// again after a reload (or a closed tab) goes on from what the server already holds. Cancelling (an
// AbortSignal) stops the chunk being sent, deletes what the server holds and forgets the upload.
import { ApiError, api, csrf } from "./api.js";
import { fmtBytes } from "./progress.js";

const CHUNK = 8 * 1024 * 1024;
// A pause that a cancel ends at once.
const sleep = (ms, signal) => new Promise((resolve) => {
  const timer = setTimeout(done, ms);
  function done() { clearTimeout(timer); signal?.removeEventListener("abort", done); resolve(); }
  signal?.addEventListener("abort", done, { once: true });
});
const fileKey = (file) => `lesionmap.upload:${file.name}:${file.size}:${file.lastModified}`;

// localStorage may be refused (a private window, a full quota): then only this page resumes.
const remembered = {
  get(key) { try { return localStorage.getItem(key); } catch (_) { return null; } },
  set(key, value) { try { localStorage.setItem(key, value); } catch (_) { /* see above */ } },
  drop(key) { try { localStorage.removeItem(key); } catch (_) { /* see above */ } },
};

// What uploadFile throws once the person cancelled: the server's partial upload is deleted, unless
// `left` says what it still holds (it could not be reached; it expires there).
export class UploadCancelled extends Error {
  constructor(left = "") {
    super(left ? `upload cancelled; ${left}` : "upload cancelled");
    this.name = "UploadCancelled";
    this.left = left;
  }
}

// One chunk by XMLHttpRequest rather than fetch: fetch reports nothing while a body is sent, and an
// 8 MB chunk on a slow link is many seconds of a bar that does not move.
function putChunk(path, blob, range, onSent, signal) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    const abort = () => xhr.abort();
    signal?.addEventListener("abort", abort, { once: true });
    xhr.onloadend = () => signal?.removeEventListener("abort", abort);
    xhr.open("PUT", path);
    xhr.setRequestHeader("Content-Range", range);
    xhr.setRequestHeader("Content-Type", "application/octet-stream");
    xhr.setRequestHeader("X-CSRF-Token", csrf());
    xhr.responseType = "json";
    xhr.upload.onprogress = (e) => onSent(e.loaded);
    xhr.onload = () => {
      if (xhr.status === 401) window.location = `/login?next=${encodeURIComponent(location.pathname)}`;
      if (xhr.status >= 200 && xhr.status < 300) resolve(xhr.response);
      else reject(new ApiError(xhr.status, xhr.response?.detail ?? (xhr.statusText || "request failed")));
    };
    xhr.onerror = () => reject(new ApiError(0, "network error; is the server running?"));
    xhr.onabort = () => reject(new ApiError(0, "the chunk was aborted"));
    if (signal?.aborted) abort(); else xhr.send(blob);
  });
}

// A refusal that sending again cannot change (a bad range, a file too large, not allowed); a lost
// connection, a server error, a conflict over the offset (409) or a timeout are retried.
const final = (err) => err.status >= 400 && err.status < 500 && ![408, 409, 425, 429].includes(err.status);

async function startOrResume(file, name) {
  const saved = remembered.get(fileKey(file));
  if (saved) {
    try {
      const state = await api(`/api/uploads/${encodeURIComponent(saved)}`);
      if (state.size === file.size) return state;
    } catch (_) { /* expired or someone else's: start again */ }
  }
  const upload = await api("/api/uploads", { method: "POST", body: { filename: file.name, size: file.size, name } });
  remembered.set(fileKey(file), upload.id);
  return upload;
}

// Cancelled: forget the upload here and delete it on the server (the chunk that was being sent is
// aborted already; one still being written there finds no upload). 404: nothing is left there either.
async function discard(file, path) {
  remembered.drop(fileKey(file));
  try {
    await api(path, { method: "DELETE" });
  } catch (err) {
    if (err.status !== 404) {
      throw new UploadCancelled(`the server could not delete what it received (${err.message}); ` +
        "it deletes an upload itself after a day untouched");
    }
  }
  throw new UploadCancelled();
}

// `report` is a progress view (progress.js): show(sent, total, note), wait(note), interrupted().
// `signal` (an AbortController's) cancels; `onChecking()` is called when every byte is sent and the
// server checks the video, from when a cancel no longer applies (the procedure is being made).
// `patientKey` (optional) puts the new procedure under that patient; it goes in the completion's body,
// never in a URL.
export async function uploadFile(file, name, report, { signal, onChecking, patientKey } = {}) {
  const upload = await startOrResume(file, name);
  const path = `/api/uploads/${encodeURIComponent(upload.id)}`;
  const cancelled = () => signal?.aborted;
  if (cancelled()) return discard(file, path);
  let offset = upload.offset, failures = 0;
  const resumedAt = offset;
  const note = () => (resumedAt > 0 ? `resumed from an earlier upload at ${fmtBytes(resumedAt)}` : "");
  report.show(offset, file.size, note());
  try {
    while (offset < file.size && !cancelled()) {
      const end = Math.min(offset + CHUNK, file.size);
      try {
        const start = offset;
        const state = await putChunk(path, file.slice(start, end), `bytes ${start}-${end - 1}/${file.size}`,
          (sent) => report.show(start + sent, file.size, note()), signal);
        offset = state.offset; failures = 0;
        report.show(offset, file.size, note());
      } catch (err) {
        if (cancelled()) break;
        if (final(err)) throw err;
        if (++failures > 8) throw new Error(`upload stopped after repeated failures: ${err.message}`);
        report.interrupted();
        // 409: the server holds another offset (a chunk whose answer was lost arrived after all):
        // nothing to wait for, ask it where to go on.
        if (err.status !== 409) {
          const wait = Math.min(1000 * 2 ** failures, 15000);
          const why = err.status ? `the server answered ${err.status}` : "connection lost";
          report.show(offset, file.size, `${why}, trying again in ${Math.round(wait / 1000)} s (${failures} of 8)`);
          await sleep(wait, signal);
          if (cancelled()) break;
        }
        try { offset = (await api(path)).offset; } catch (_) { /* still away: the next chunk's answer says */ }
      }
    }
    if (cancelled()) return await discard(file, path);
    onChecking?.();
    report.wait("checking the video (checksum, frames)…");
    const key = patientKey?.trim();
    let result;
    try {
      result = await api(`${path}/complete`, { method: "POST", body: key ? { patient_key: key } : undefined });
    } catch (err) {
      // a refused key is answered before the video is checked: the server keeps every byte for the next try
      if (err.status === 422 && String(err.detail).startsWith("the patient key")) err.keepUpload = true;
      throw err;
    }
    remembered.drop(fileKey(file));
    return result;
  } catch (err) {
    // The upload itself refused (not a video, too large, expired): the next try starts a new one. A
    // lapsed login (401), a lost connection or a refused patient key keeps it, to resume after.
    if (err instanceof ApiError && !err.keepUpload && [400, 404, 410, 413, 415, 422].includes(err.status)) {
      remembered.drop(fileKey(file));
    }
    throw err;
  }
}
