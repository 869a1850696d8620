// Fetch wrapper: sends the CSRF token on state-changing calls and turns errors into readable text.
const csrf = () => document.querySelector('meta[name="csrf-token"]')?.content || "";

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${typeof detail === "string" ? detail : detail?.message || JSON.stringify(detail)}`);
    this.status = status;
    this.detail = detail;
  }
}

export async function api(path, options = {}) {
  const method = (options.method || "GET").toUpperCase();
  const headers = new Headers(options.headers || {});
  if (method !== "GET" && method !== "HEAD") headers.set("X-CSRF-Token", csrf());
  let body = options.body;
  if (body && !(body instanceof Blob) && !(body instanceof ArrayBuffer) && !(body instanceof FormData) && typeof body === "object") {
    headers.set("Content-Type", "application/json");
    body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, { ...options, method, headers, body, credentials: "same-origin" });
  } catch (err) {
    throw new ApiError(0, `network error (${err.message}); is the server running?`);
  }
  if (response.status === 401) { window.location = `/login?next=${encodeURIComponent(location.pathname)}`; }
  if (!response.ok) {
    let detail = response.statusText || "request failed";
    try { detail = (await response.json()).detail ?? detail; } catch (_) {}
    throw new ApiError(response.status, detail);
  }
  if (response.status === 204) return null;
  const type = response.headers.get("content-type") || "";
  return type.includes("json") ? response.json() : response;
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v); else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export function jobBadge(job, onAction = null) {
  const bar = el("progress", { max: "1", value: String(job.progress), "aria-label": `${job.stage} progress` });
  const label = el("span", { class: `status-${job.status}` }, `${job.stage}: ${job.status}`);
  const msg = el("span", { class: job.error ? "error" : "meta" }, job.error ? job.error.split("\n")[0] : job.message || "");
  const action = !onAction ? null
    : isActive(job) && !job.cancel_requested ? ["cancel", "Cancel"] : job.status === "failed" || job.status === "cancelled" ? ["retry", "Retry"] : null;
  const button = action && el("button", { type: "button", class: "small", title: `${action[1]} the ${job.stage} job`,
    onclick: async (e) => {
      e.target.disabled = true;
      try { await api(`/api/jobs/${job.id}/${action[0]}`, { method: "POST" }); } catch (err) { msg.textContent = `${action[1]} failed: ${err.message}`; msg.className = "error"; }
      onAction();
    } }, action[1]);
  return el("div", { class: "job", "data-job": String(job.id), "data-stage": job.stage, "data-status": job.status }, label, bar, msg, button);
}

export const isActive = (job) => job.status === "queued" || job.status === "running";

// Polls a procedure's jobs: the latest job of each stage is shown; `onFinished(job)` fires when a job
// that was queued or running is seen done (so panels reload what it produced).
export function watchJobs(procedureId, container, onFinished = () => {}, writable = false) {
  const seen = new Map();
  let timer = null, baseline = null;
  async function refresh() {
    clearTimeout(timer);
    let active = false;
    try {
      const jobs = (await api(`/api/procedures/${procedureId}/jobs`)).data;
      const latest = new Map();
      for (const j of jobs) latest.set(j.stage, j);
      container.replaceChildren(...[...latest.values()].map((j) => jobBadge(j, writable ? refresh : null)));
      for (const j of jobs) {
        const before = seen.get(j.id);
        // A job that started and ended between two polls was never seen running: it is new if it
        // came after the first poll.
        const fresh = !before && baseline !== null && j.id > baseline;
        if ((before && isActive(before) || fresh) && !isActive(j)) onFinished(j);
        seen.set(j.id, j);
      }
      if (baseline === null) baseline = jobs.reduce((m, j) => Math.max(m, j.id), 0);
      active = jobs.some(isActive);
    } catch (err) {
      container.replaceChildren(el("p", { class: "error", role: "alert" }, `Could not read jobs: ${err.message}`));
    }
    timer = setTimeout(refresh, active ? 700 : 4000);
  }
  refresh();
  return { refresh, track(job) { seen.set(job.id, job); refresh(); } };
}

export function showStatus(node, text, kind = "") {
  node.textContent = text;
  node.className = `status ${kind}`;
  if (kind === "error") node.setAttribute("role", "alert"); else node.setAttribute("role", "status");
}

// Problems of a 422 import as a list (file, message); other errors as one line.
export function problemList(err) {
  const problems = err?.detail?.problems;
  if (!problems) return el("p", { class: "error", role: "alert" }, err.message);
  return el("div", { class: "error", role: "alert" }, el("p", {}, `Nothing imported: ${problems.length} problem(s)`),
    el("ul", {}, problems.map(([where, what]) => el("li", {}, el("code", {}, where), ` ${what}`))));
}

export function fmtPct(x) { return x === null || x === undefined ? "–" : `${(100 * x).toFixed(1)} %`; }
export function fmtNum(x, d = 3) { return x === null || x === undefined ? "–" : Number(x).toFixed(d); }

export function procedureInfo() {
  const d = document.getElementById("procedure").dataset;
  return { id: Number(d.id), frames: Number(d.frames), stride: Number(d.stride), width: Number(d.width),
           height: Number(d.height), fps: Number(d.fps), writable: d.writable === "true" };
}
