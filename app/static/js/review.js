// Identity review: one pair at a time (the queue, most uncertain first; when it is empty, any scored
// pair), confirm / reject / skip / undo with keys C / R / S / U, the decision log and the counts.
import { api } from "./api.js";
import { $, el, fmtNum, procedureInfo, showStatus } from "./dom.js";
import { reviewKeys } from "./review_keys.js";

const info = procedureInfo();
const status = $("review-status");
const say = (t, k = "") => showStatus(status, t, k);
let items = [], at = 0, fromQueue = true, lastDecided = [];
// Pairs decided before a physician corrected one of their tracks: the decision stands; look again.
let changed = new Set();
const pairKey = (a, b) => `${Math.min(a, b)}:${Math.max(a, b)}`;
const CHANGED = "track changed since decided";

function count(label, value, hint) { return el("div", { class: "count", title: hint }, el("strong", {}, value ?? "–"), label); }

async function loadSummary() {
  const s = await api(`/api/procedures/${info.id}/identity`);
  const c = s.counts;
  $("counts").replaceChildren(count("pairs scored", c.pairs), count("auto-merged", c["auto-merge"], "score at or above the merge threshold"),
    count("queued for review", c.queued, "undecided pairs between the two thresholds"), count("auto-rejected", c.reject),
    count("decided by a physician", c.decided), count("lesions now", c.lesions));
  if (!s.scored) say("Identity has not been scored yet: track at least two boxes first.");
  return s;
}

async function loadItems() {
  const queue = await api(`/api/procedures/${info.id}/identity/queue`);
  fromQueue = queue.count > 0;
  changed = new Set((queue.changed || []).map((d) => pairKey(d.a, d.b)));
  items = fromQueue ? queue.data : await api(`/api/procedures/${info.id}/identity/pairs`);
  $("queue-note").textContent = fromQueue ? `${queue.count} pair(s) wait for a decision.`
    : items.length ? `The review queue is empty; you may review any of the ${items.length} scored pair(s) (auto-merged and auto-rejected ones included).`
      : "No pairs to review.";
  if (changed.size) {
    $("queue-note").append(` ${CHANGED[0].toUpperCase()}${CHANGED.slice(1)}: ${(queue.changed || []).map((d) => `#${d.a} · #${d.b} (${d.action})`).join(", ")}.`);
  }
  at = Math.min(at, Math.max(0, items.length - 1));
  render();
}

function view(side, ev) {
  if (!ev) return el("figure", {}, el("p", { class: "meta" }, `No view for track ${side}.`));
  return el("figure", {}, el("img", { src: ev.outline, alt: `Track ${ev.track} at frame ${ev.frame} with its mask outline`,
      onerror: (e) => e.target.replaceWith(el("p", { class: "error" }, `The view of track ${ev.track} at frame ${ev.frame} failed to load.`)) }),
    el("figcaption", {}, el("strong", {}, `Track #${ev.track}`), ` · frame ${ev.frame} · `,
      el("a", { href: `/procedures/${info.id}?frame=${ev.frame}` }, "open in viewer")));
}

function render() {
  const box = $("pair");
  const item = items[at];
  if (!item) { box.replaceChildren(el("p", { class: "meta" }, "Nothing to review.")); return; }
  const comp = item.components || {};
  const proposal = item.proposal ? el("span", { class: `badge ${item.proposal === "auto-merge" ? "ok" : item.proposal === "reject" ? "bad" : ""}` }, item.proposal) : null;
  box.replaceChildren(
    el("p", {}, `Pair ${at + 1} of ${items.length}: tracks `, el("strong", {}, `#${item.a} and #${item.b}`), " · score ",
      el("span", { class: "score", "data-score": item.score }, fmtNum(item.score, 3)), " ", proposal,
      changed.has(pairKey(item.a, item.b)) ? el("span", { class: "badge flag track-changed", title: "a track of this pair was corrected after the decision; it stays in force" }, CHANGED) : null),
    el("div", { class: "pair" }, view(item.a, item.evidence?.a), view(item.b, item.evidence?.b)),
    el("table", { class: "paper" }, el("thead", {}, el("tr", {}, el("th", {}, "Component"), el("th", {}, "Value"))),
      el("tbody", {}, Object.entries(comp).map(([k, v]) => el("tr", {}, el("td", {}, k), el("td", {}, v === null ? "– (not available)" : fmtNum(v, 3)))))),
    el("p", { class: "meta" }, item.reason || "", item.gap_frames !== undefined ? ` · gap ${item.gap_frames} frames${item.gap_seconds ? ` (${fmtNum(item.gap_seconds, 1)} s)` : ""}` : "",
      item.shared_nodes?.length ? ` · shared nodes ${item.shared_nodes.join(", ")}` : "",
      item.lesion_a !== undefined ? ` · now lesions ${item.lesion_a} / ${item.lesion_b}` : ""));
}

async function loadLog() {
  const log = await api(`/api/procedures/${info.id}/identity/decisions`);
  // A stale decision named tracks that were re-run since: it stays in the log and shapes nothing.
  $("decisions").replaceChildren(...(log.length ? log.slice().reverse().map((d) => el("tr", { "data-action": d.action, class: d.stale ? "stale" : "" },
    el("td", {}, new Date(d.at).toLocaleString()), el("td", {}, d.user || `user ${d.user_id}`),
    el("td", {}, d.stale ? `${d.action} (stale: tracks re-run)` : d.action, d.track_changed ? el("span", { class: "badge flag track-changed" }, CHANGED) : null),
    el("td", {}, `#${d.a} · #${d.b}`), el("td", {}, d.note))) : [el("tr", {}, el("td", { colspan: 5, class: "meta" }, "No decisions yet."))]));
}

async function decide(action, pair = items[at]) {
  if (!pair || !info.writable) return;
  try {
    const note = $("note")?.value || "";
    const r = await api(`/api/procedures/${info.id}/identity/decisions`, { method: "POST", body: { a: pair.a, b: pair.b, a_key: pair.a_key, b_key: pair.b_key, action, note } });
    if (action === "undo") lastDecided.pop(); else lastDecided.push(pair);
    $("undo").disabled = !lastDecided.length;
    if ($("note")) $("note").value = "";
    say(`${action === "undo" ? "Undone" : action === "confirm" ? "Confirmed" : "Rejected"}: tracks #${pair.a} and #${pair.b} (by ${r.decision.user}). ${r.counts.lesions} lesion(s) now.`, "ok");
    await Promise.all([loadSummary(), loadItems(), loadLog()]);
  } catch (err) {
    say(`Decision not saved: ${err.message}`, "error");
  }
}

$("confirm")?.addEventListener("click", () => decide("confirm"));
$("reject")?.addEventListener("click", () => decide("reject"));
$("skip")?.addEventListener("click", () => { at = (at + 1) % Math.max(1, items.length); render(); say("Skipped."); });
$("undo")?.addEventListener("click", () => lastDecided.length && decide("undo", lastDecided.at(-1)));
reviewKeys();

Promise.all([loadSummary(), loadItems(), loadLog()]).catch((err) => say(`Could not load the review: ${err.message}`, "error"));
