// Jobs in the browser: the badge of a job, and the one poller every page that waits on jobs uses.
import { api } from "./api.js";
import { el } from "./dom.js";

// A waiting job (a stage whose part jobs, one per track, are running) is still under way.
export const isActive = (job) => job.status === "queued" || job.status === "running" || job.status === "waiting";

// A fanned-out stage (tracking, local3d) runs one part job per track; a part names its stage's job
// in parent_id and is shown inside that job's badge, not as a stage of its own.
const isPart = (job) => job.parent_id !== null && job.parent_id !== undefined;

// The latest job of each stage (jobs come oldest first), parts left out.
export function latestByStage(jobs) {
  const latest = new Map();
  for (const j of jobs) if (!isPart(j)) latest.set(j.stage, j);
  return [...latest.values()];
}

// The badges of a procedure's jobs: the latest job of each stage, each with its part jobs.
export function stageBadges(jobs, onAction = null) {
  const parts = new Map();
  for (const j of jobs) if (isPart(j)) parts.set(j.parent_id, [...(parts.get(j.parent_id) || []), j]);
  return latestByStage(jobs).map((j) => jobBadge(j, onAction, parts.get(j.id) || []));
}

const pct = (f) => `${Math.floor(100 * Math.min(1, Math.max(0, f)))} %`;

function partName(part) {
  const p = part.params || {};
  return p.track_id !== undefined ? `track #${p.track_id}` : p.prompt_id !== undefined ? `box #${p.prompt_id}` : `part ${part.id}`;
}

// "3 of 7 tracks done, 2 running, 1 failed"
export function partsSummary(parts) {
  const count = (s) => parts.filter((p) => p.status === s).length;
  const done = count("done"), running = count("running"), failed = count("failed"), cancelled = count("cancelled");
  return [`${done} of ${parts.length} track${parts.length === 1 ? "" : "s"} done`,
    running && `${running} running`, failed && `${failed} failed`, cancelled && `${cancelled} cancelled`].filter(Boolean).join(", ");
}

// One segment per part: its status as colour, its progress as fill, its name and state as text.
function partsBar(job, parts) {
  const summary = partsSummary(parts);
  return el("div", { class: "parts-row" },
    el("span", { class: "parts-summary", "data-parts-done": String(parts.filter((p) => p.status === "done").length),
      "data-parts": String(parts.length) }, `${job.stage} ${summary}`),
    el("div", { class: "parts", role: "group", "aria-label": `${job.stage}: ${summary}` }, parts.map((p) => {
      const value = p.status === "done" ? 1 : p.progress;
      const text = `${partName(p)}: ${p.status}${p.status === "running" ? ` ${pct(value)}` : ""}` +
        `${p.error ? ` · ${p.error.split("\n")[0]}` : p.message ? ` · ${p.message}` : ""}`;
      const fill = el("span", { class: "part-fill" });
      fill.style.width = `${Math.round(100 * Math.min(1, value))}%`;
      return el("span", { class: `part part-${p.status}`, role: "progressbar", "aria-valuemin": "0", "aria-valuemax": "100",
        "aria-valuenow": String(Math.floor(100 * Math.min(1, value))), "aria-valuetext": text, "aria-label": `${job.stage} ${partName(p)}`,
        title: text, "data-part": String(p.id), "data-status": p.status }, fill);
    })));
}

export function jobBadge(job, onAction = null, parts = []) {
  const bar = el("progress", { max: "1", value: String(job.progress), "aria-label": `${job.stage} progress`,
    "aria-valuetext": `${pct(job.progress)}${parts.length ? `, ${partsSummary(parts)}` : ""}` });
  const label = el("span", { class: `status-${job.status}` }, `${job.stage}: ${job.status}`);
  const percent = isActive(job) ? el("span", { class: "pct meta" }, pct(job.progress)) : null;
  // A waiting job's message counts its parts, which the parts row says in full.
  const text = job.error ? job.error.split("\n")[0] : parts.length && job.status === "waiting" ? "" : job.message || "";
  const msg = el("span", { class: job.error ? "error" : "meta" }, text);
  const action = !onAction ? null
    : isActive(job) && !job.cancel_requested ? ["cancel", "Cancel"] : job.status === "failed" || job.status === "cancelled" ? ["retry", "Retry"] : null;
  const button = action && el("button", { type: "button", class: "small", title: `${action[1]} the ${job.stage} job${parts.length ? " and its part jobs" : ""}`,
    onclick: async (e) => {
      e.target.disabled = true;
      try { await api(`/api/jobs/${job.id}/${action[0]}`, { method: "POST" }); } catch (err) { msg.textContent = `${action[1]} failed: ${err.message}`; msg.className = "error"; }
      onAction();
    } }, action[1]);
  return el("div", { class: "job", "data-job": String(job.id), "data-stage": job.stage, "data-status": job.status },
    label, bar, percent, msg, button, parts.length ? partsBar(job, parts) : null);
}

// Calls `tick()` now and again after each call: `fast` ms later while it answers true (jobs are
// running), `slow` ms otherwise. `refresh()` polls at once (after an action), cancelling the wait.
export function poll(tick, { fast, slow }) {
  let timer = null;
  async function refresh() {
    clearTimeout(timer);
    const active = await tick();
    timer = setTimeout(refresh, active ? fast : slow);
  }
  refresh();
  return { refresh };
}

// Polls a procedure's jobs: the latest job of each stage is shown, with its part jobs; `onFinished(job)`
// fires when a stage's job that was under way is seen ended (so panels reload what it produced).
export function watchJobs(procedureId, container, onFinished = () => {}, writable = false) {
  const seen = new Map();
  let baseline = null;
  // The badges are redrawn at every poll, so they are no live region; a screen reader hears a
  // stage's change of state from this line instead ("tracking: waiting", "tracking: done").
  const announcer = el("p", { class: "sr-only", role: "status" });
  container.after(announcer);
  const poller = poll(async () => {
    try {
      const jobs = (await api(`/api/procedures/${procedureId}/jobs`)).data;
      container.replaceChildren(...stageBadges(jobs, writable ? poller.refresh : null));
      for (const j of jobs) {
        const before = seen.get(j.id);
        // A job that started and ended between two polls was never seen running: it is new if it
        // came after the first poll.
        const fresh = !before && baseline !== null && j.id > baseline;
        // A part's end is shown in its stage's badge; what it produced is in place when the stage ends.
        if ((before && isActive(before) || fresh) && !isActive(j) && !isPart(j)) onFinished(j);
        if ((before ? before.status !== j.status : fresh) && !isPart(j)) {
          announcer.textContent = `${j.stage}: ${j.status}${j.error ? `, ${j.error.split("\n")[0]}` : ""}`;
        }
        seen.set(j.id, j);
      }
      if (baseline === null) baseline = jobs.reduce((m, j) => Math.max(m, j.id), 0);
      return jobs.some(isActive);
    } catch (err) {
      container.replaceChildren(el("p", { class: "error", role: "alert" }, `Could not read jobs: ${err.message}`));
      return false;
    }
  }, { fast: 700, slow: 4000 });
  return { refresh: poller.refresh, track(job) { seen.set(job.id, job); poller.refresh(); } };
}
