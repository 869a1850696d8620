import { api } from "./api.js";
import { $, el, showStatus } from "./dom.js";
import { isActive, poll, stageBadges } from "./jobs.js";
import { fmtBytes, progressView } from "./progress.js";
import { UploadCancelled, uploadFile } from "./upload.js";

const rows = $("procedure-rows");

// The list with each procedure's latest jobs; true while any of them is queued or running.
async function load() {
  try {
    const list = await api("/api/procedures");
    const jobs = await Promise.all(list.data.map((p) => api(`/api/procedures/${p.id}/jobs`)));
    rows.replaceChildren(...list.data.map((p, i) => el("tr", { "data-procedure": String(p.id) },
      el("td", {}, el("a", { href: `/procedures/${p.id}` }, p.name)),
      el("td", {}, p.frame_count), el("td", {}, p.fps.toFixed(2)), el("td", {}, fmtBytes(p.size_bytes)),
      el("td", { class: p.status === "failed" ? "error" : p.status === "ready" ? "status-done" : "" }, p.status),
      el("td", {}, ...stageBadges(jobs[i].data)))));
    if (!list.data.length) rows.replaceChildren(el("tr", {}, el("td", { colspan: "6" }, "No procedures yet: upload a video.")));
    return jobs.some((j) => j.data.some(isActive));
  } catch (err) {
    rows.replaceChildren(el("tr", {}, el("td", { colspan: "6", class: "error", role: "alert" }, `Could not load the procedures: ${err.message}`)));
    return false;
  }
}

const poller = poll(load, { fast: 1000, slow: 5000 });

const form = $("upload-form");
// Shown while bytes are sent; gone once the server checks the video, which then becomes a procedure
// (deleted as one).
const cancel = $("upload-cancel");
let sending = null;  // the AbortController of the upload under way
cancel?.addEventListener("click", () => {
  cancel.disabled = true;
  showStatus($("upload-status"), "cancelling the upload…");
  sending?.abort();
});
form?.addEventListener("submit", async (event) => {
  event.preventDefault();
  const file = $("upload-file").files[0];
  const status = $("upload-status");
  const button = form.querySelector("button[type=submit]");
  if (!file) return;
  const view = progressView($("upload-progress"), `Upload of ${file.name}`);
  button.disabled = true;
  sending = new AbortController();
  cancel.disabled = false;
  cancel.hidden = false;
  showStatus(status, `uploading ${file.name} (${fmtBytes(file.size)})…`);
  try {
    await uploadFile(file, $("upload-name").value, view, {
      signal: sending.signal, onChecking: () => { cancel.hidden = true; }, patientKey: $("upload-patient-key").value,
    });
    view.hide();
    showStatus(status, "uploaded", "ok");
    form.reset();
    poller.refresh();
  } catch (err) {
    if (err instanceof UploadCancelled) {
      // Nothing to resume: the file stays chosen, and Upload starts it again from the first byte.
      view.hide();
      if (err.left) showStatus(status, `Upload of ${file.name} cancelled; ${err.left}.`, "error");
      else showStatus(status, `Upload of ${file.name} cancelled; the server kept nothing of it.`);
    } else {
      // The bar stays where it stopped: choosing the same file again goes on from there.
      showStatus(status, `Upload failed: ${err.message}`, "error");
    }
  } finally {
    sending = null;
    cancel.hidden = true;
    button.disabled = false;
  }
});
