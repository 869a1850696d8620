import { api, el, isActive, jobBadge, showStatus } from "./api.js";
import { uploadFile } from "./upload.js";

const rows = document.getElementById("procedure-rows");

function size(bytes) {
  return bytes >= 1e9 ? `${(bytes / 1e9).toFixed(2)} GB` : bytes >= 1e6 ? `${(bytes / 1e6).toFixed(1)} MB` : `${Math.max(1, Math.round(bytes / 1e3))} kB`;
}

async function refresh() {
  let active = false;
  try {
    const list = await api("/api/procedures");
    const jobs = await Promise.all(list.data.map((p) => api(`/api/procedures/${p.id}/jobs`)));
    rows.replaceChildren(...list.data.map((p, i) => {
      const latest = new Map();
      for (const j of jobs[i].data) latest.set(j.stage, j);
      return el("tr", { "data-procedure": String(p.id) },
        el("td", {}, el("a", { href: `/procedures/${p.id}` }, p.name)),
        el("td", {}, p.frame_count), el("td", {}, p.fps.toFixed(2)), el("td", {}, size(p.size_bytes)),
        el("td", { class: p.status === "failed" ? "error" : p.status === "ready" ? "status-done" : "" }, p.status),
        el("td", {}, ...[...latest.values()].map((j) => jobBadge(j))));
    }));
    if (!list.data.length) rows.replaceChildren(el("tr", {}, el("td", { colspan: "6" }, "No procedures yet: upload a video.")));
    active = jobs.some((j) => j.data.some(isActive));
  } catch (err) {
    rows.replaceChildren(el("tr", {}, el("td", { colspan: "6", class: "error", role: "alert" }, `Could not load the procedures: ${err.message}`)));
  }
  setTimeout(refresh, active ? 1000 : 5000);
}

const form = document.getElementById("upload-form");
form?.addEventListener("submit", async (event) => {
  event.preventDefault();
  const file = document.getElementById("upload-file").files[0];
  const bar = document.getElementById("upload-progress");
  const status = document.getElementById("upload-status");
  const button = form.querySelector("button[type=submit]");
  if (!file) return;
  bar.hidden = false;
  bar.value = 0;
  button.disabled = true;
  showStatus(status, `uploading ${file.name}…`);
  try {
    await uploadFile(file, document.getElementById("upload-name").value, (f, msg) => { bar.value = f; showStatus(status, msg); });
    showStatus(status, "uploaded", "ok");
    form.reset();
    refresh();
  } catch (err) {
    showStatus(status, `Upload failed: ${err.message}`, "error");
  } finally {
    button.disabled = false;
  }
});

refresh();
