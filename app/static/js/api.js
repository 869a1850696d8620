// Fetch wrapper: sends the CSRF token on state-changing calls and turns errors into readable text.
const csrf = () => document.querySelector('meta[name="csrf-token"]')?.content || "";

export async function api(path, options = {}) {
  const method = (options.method || "GET").toUpperCase();
  const headers = new Headers(options.headers || {});
  if (method !== "GET" && method !== "HEAD") headers.set("X-CSRF-Token", csrf());
  let body = options.body;
  if (body && !(body instanceof Blob) && !(body instanceof ArrayBuffer) && typeof body === "object") {
    headers.set("Content-Type", "application/json");
    body = JSON.stringify(body);
  }
  const response = await fetch(path, { ...options, method, headers, body, credentials: "same-origin" });
  if (response.status === 401) { window.location = `/login?next=${encodeURIComponent(location.pathname)}`; }
  if (!response.ok) {
    let detail = response.statusText;
    try { const data = await response.json(); detail = typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail); } catch (_) {}
    throw new Error(`${response.status}: ${detail}`);
  }
  if (response.status === 204) return null;
  const type = response.headers.get("content-type") || "";
  return type.includes("json") ? response.json() : response;
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v); else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

export function jobBadge(job) {
  const bar = el("progress", { max: "1", value: String(job.progress) });
  const label = el("span", { class: `status-${job.status}` }, `${job.stage}: ${job.status}`);
  const msg = el("span", { class: "meta" }, job.error ? job.error.split("\n")[0] : job.message || "");
  return el("div", { class: "job", "data-job": String(job.id), "data-status": job.status }, label, bar, msg);
}
