// The fetch part: one wrapper for the JSON API that sends the CSRF token on state-changing calls,
// sends a 401 to the login page, and turns errors into readable text (ApiError). The answers' shapes
// are in /openapi.json (app/api/schemas.py). DOM helpers are in dom.js, job polling in jobs.js.
export const csrf = () => document.querySelector('meta[name="csrf-token"]')?.content || "";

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
    const { raw, ...init } = options;
    response = await fetch(path, { ...init, method, headers, body, credentials: "same-origin" });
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
  if (options.raw) return response;  // the caller reads the body (a download that shows its progress)
  const type = response.headers.get("content-type") || "";
  return type.includes("json") ? response.json() : response;
}
