import { api, el, jobBadge } from "./api.js";
import { uploadFile } from "./upload.js";

const rows = document.getElementById("procedure-rows");

async function refresh() {
  const list = await api("/api/procedures");
  const jobs = await Promise.all(list.data.map((p) => api(`/api/procedures/${p.id}/jobs`)));
  rows.replaceChildren(...list.data.map((p, i) => el("tr", { "data-procedure": String(p.id) },
    el("td", {}, el("a", { href: `/procedures/${p.id}` }, p.name)),
    el("td", {}, p.frame_count), el("td", {}, p.fps.toFixed(2)),
    el("td", {}, `${(p.size_bytes / 1e6).toFixed(1)} MB`), el("td", {}, p.status),
    el("td", {}, ...jobs[i].data.slice(-3).map(jobBadge)))));
  if (!list.data.length) rows.replaceChildren(el("tr", {}, el("td", { colspan: "6" }, "No procedures yet: upload a video.")));
  const active = jobs.some((j) => j.data.some((job) => job.status === "queued" || job.status === "running"));
  setTimeout(refresh, active ? 1000 : 5000);
}

const form = document.getElementById("upload-form");
form?.addEventListener("submit", async (event) => {
  event.preventDefault();
  const file = document.getElementById("upload-file").files[0];
  const bar = document.getElementById("upload-progress");
  const status = document.getElementById("upload-status");
  if (!file) return;
  bar.hidden = false;
  try {
    await uploadFile(file, document.getElementById("upload-name").value, (f, msg) => { bar.value = f; status.textContent = msg; });
    status.textContent = "uploaded";
    form.reset();
  } catch (err) {
    status.textContent = `Upload failed: ${err.message}`;
    status.classList.add("error");
  }
});

refresh().catch((err) => rows.replaceChildren(el("tr", {}, el("td", { colspan: "6", class: "error" }, err.message))));
