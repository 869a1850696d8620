import { api, jobBadge } from "./api.js";

const box = document.getElementById("jobs");
async function refresh() {
  const jobs = await api(`/api/procedures/${box.dataset.procedure}/jobs`);
  box.replaceChildren(...jobs.data.map(jobBadge));
  const active = jobs.data.some((j) => j.status === "queued" || j.status === "running");
  setTimeout(refresh, active ? 1000 : 5000);
}
refresh();
