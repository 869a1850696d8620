// The procedure's patient: give the pseudonymous key (sent in the body, never kept on the page), unlink,
// link each examination to the one before (a job, with its progress), the aligned node timelines, each
// lesion's history across examinations, and the review of cross-examination pairs with the procedure
// review's keys (C confirm, R reject, S skip, U or Ctrl+Z undo).
import { api } from "./api.js";
import { $, el, fmtNum, procedureInfo, showStatus } from "./dom.js";
import { isActive } from "./jobs.js";
import { reviewKeys } from "./review_keys.js";

const info = procedureInfo();
const say = (t, k = "") => showStatus($("patient-status"), t, k);
const sayReview = (t, k = "") => showStatus($("xreview-status"), t, k);
let patientId = null, items = [], at = 0, fromQueue = true, lastDecided = [], sightingOf = new Map();

function show(id, on) { $(id).hidden = !on; }

async function load() {
  patientId = (await api(`/api/procedures/${info.id}/patient`)).patient_id;
  $("patient-of").replaceChildren(patientId === null
    ? el("p", {}, "This procedure belongs to no patient yet.")
    : el("p", {}, "Patient ", el("strong", { "data-testid": "patient-id" }, `#${patientId}`)));
  if ($("unlink")) $("unlink").hidden = patientId === null;
  for (const id of ["exams-card", "align-card", "history-card", "xreview-card"]) show(id, patientId !== null);
  if (patientId === null) return;
  const [patient, record] = await Promise.all([api(`/api/patients/${patientId}`), api(`/api/patients/${patientId}/record`)]);
  renderExams(patient);
  renderHistories(record);
  const links = await Promise.all(patient.links.filter((l) => l.linked)
    .map((l) => api(`/api/patients/${patientId}/links/${l.earlier}/${l.later}`)));
  renderAlignments(links, patient);
  // the queue first; when it is empty, any scored pair may be reviewed (as on the procedure's review page)
  const queued = links.flatMap((l) => l.queue.map((p) => ({ ...p, earlier: l.earlier, later: l.later })));
  fromQueue = queued.length > 0;
  items = fromQueue ? queued : links.flatMap((l) => l.pairs.map((p) => ({ ...p, earlier: l.earlier, later: l.later })));
  at = Math.min(at, Math.max(0, items.length - 1));
  renderPair();
}

function renderExams(patient) {
  const byId = new Map(patient.procedures.map((p) => [p.id, p]));
  const linkOf = new Map(patient.links.map((l) => [l.later, l]));
  $("exams").replaceChildren(...patient.procedures.map((p, i) => {
    const link = linkOf.get(p.id);
    let cell = el("span", { class: "meta" }, "first examination");
    if (link) {
      const job = link.job;
      const state = link.linked ? `linked${link.queue ? ` · ${link.queue} pair(s) to review` : ""}`
        : job && isActive(job) ? `linking… ${Math.round(100 * job.progress)} % ${job.message || ""}`
          : job && job.status === "failed" ? `link failed: ${job.error || ""}` : "not linked";
      cell = el("span", { "data-testid": `link-${link.earlier}-${link.later}` }, state, " ",
        info.writable && !(job && isActive(job)) ? el("button", { type: "button", onclick: () => startLink(link) },
          link.linked ? "Link again" : `Link to #${link.earlier}`) : null);
    }
    return el("tr", {}, el("td", {}, i + 1), el("td", {}, el("a", { href: `/procedures/${p.id}` }, `#${p.id} ${byId.get(p.id).name}`)),
      el("td", {}, new Date(p.examined_at).toLocaleDateString()), el("td", {}, cell));
  }));
}

async function startLink(link) {
  try {
    let job = await api(`/api/patients/${patientId}/links`, { method: "POST", body: { earlier_id: link.earlier, later_id: link.later } });
    while (isActive(job)) {
      say(`Linking #${link.later} to #${link.earlier}: ${Math.round(100 * job.progress)} % ${job.message || ""}`);
      await new Promise((r) => setTimeout(r, 800));
      job = await api(`/api/jobs/${job.id}`);
    }
    say(job.status === "done" ? `Linked #${link.later} to #${link.earlier}: ${job.message}` : `The link failed: ${job.error}`,
      job.status === "done" ? "ok" : "error");
    await load();
  } catch (err) { say(`Could not link: ${err.message}`, "error"); }
}

function renderAlignments(links, patient) {
  const name = new Map(patient.procedures.map((p) => [p.id, `#${p.id} ${p.name}`]));
  $("alignments").replaceChildren(...(links.length ? links.map((l) => {
    const cols = l.map_nodes.length;
    const col = new Map(l.map_nodes.map((n, i) => [n, i]));
    const top = el("div", { class: "align-row", "data-testid": `earlier-${l.earlier}`, style: `grid-template-columns:repeat(${cols}, 1fr)` },
      l.map_nodes.map((n) => el("span", { class: "align-node", title: `node ${n} of ${name.get(l.earlier)}` }, n)));
    const placed = l.matches.filter((m) => m.a_node !== null && col.has(m.a_node));
    const stacks = new Map();
    for (const m of placed) stacks.set(m.a_node, [...(stacks.get(m.a_node) || []), m]);
    const bottom = el("div", { class: "align-row", "data-testid": `later-${l.later}`, style: `grid-template-columns:repeat(${cols}, 1fr)` },
      l.map_nodes.map((n) => el("span", { class: "align-stack" }, (stacks.get(n) || []).map((m) =>
        el("span", { class: "align-node later", "data-b": m.b_node, "data-a": m.a_node, style: `opacity:${0.35 + 0.65 * m.confidence}`,
          title: `node ${m.b_node} of ${name.get(l.later)} at earlier node ${m.a_node} (confidence ${fmtNum(m.confidence, 2)})` }, m.b_node)))));
    const unplaced = l.matches.length - placed.length;
    return el("figure", { class: "alignment" }, el("figcaption", {}, `${name.get(l.later)} on ${name.get(l.earlier)}: `,
      `${placed.length} of ${l.matches.length} nodes placed, ${fmtNum(100 * (l.localized_fraction || 0), 0)} % of frames`,
      unplaced ? ` · ${unplaced} node(s) not placed` : ""), top, bottom);
  }) : [el("p", { class: "meta" }, "No examination is linked to the one before yet.")]));
}

function renderHistories(record) {
  sightingOf = new Map();
  $("histories").replaceChildren(...(record.lesions.length ? record.lesions.map((les) => {
    for (const s of les.sightings) sightingOf.set(`${s.procedure_id}:${s.lesion_id}`, s);
    return el("div", { class: "history", "data-testid": `patient-lesion-${les.patient_lesion}` },
      el("h3", {}, `Lesion ${les.patient_lesion}`, el("span", { class: "meta" }, ` · first seen #${les.first_seen}, last seen #${les.last_seen}`)),
      el("div", { class: "pair" }, les.sightings.map((s) => el("figure", {},
        s.representative ? el("img", { src: s.representative.image, alt: `Lesion ${s.lesion_id} of procedure ${s.procedure_id}, frame ${s.representative.frame}` })
          : el("p", { class: "meta" }, "no view"),
        el("figcaption", {}, el("strong", {}, `#${s.procedure_id}`), ` · ${new Date(s.examined_at).toLocaleDateString()} · lesion ${s.lesion_id}`,
          ` · largest box ${fmtNum(s.largest_box_side_px, 0)} px`, s.joined_by ? ` · joined by ${s.joined_by.by}` : "")))));
  }) : [el("p", { class: "meta" }, "No lesions tracked in these examinations yet.")]));
}

function side(pid, lesion) {
  const s = sightingOf.get(`${pid}:${lesion}`);
  return el("figure", {}, s?.representative ? el("img", { src: s.representative.image, alt: `Lesion ${lesion} of procedure ${pid}` })
    : el("p", { class: "meta" }, "no view"), el("figcaption", {}, el("strong", {}, `#${pid}`), ` lesion ${lesion}`,
    s ? ` · largest box ${fmtNum(s.largest_box_side_px, 0)} px` : ""));
}

function renderPair() {
  const item = items[at];
  $("xqueue-note").textContent = fromQueue ? `${items.length} pair(s) across examinations wait for a decision.`
    : items.length ? `No pair waits for a decision; you may review any of the ${items.length} scored pair(s).` : "No pairs to review.";
  if (!item) { $("xpair").replaceChildren(el("p", { class: "meta" }, "Nothing to review.")); return; }
  const comp = item.components || {};
  $("xpair").replaceChildren(
    el("p", { "data-testid": "xpair" }, `Pair ${at + 1} of ${items.length}: lesion `, el("strong", {}, `${item.a} of #${item.earlier}`),
      " and ", el("strong", {}, `${item.b} of #${item.later}`), " · score ", el("span", { class: "score" }, fmtNum(item.score, 3)),
      " ", el("span", { class: `badge ${item.proposal === "auto-merge" ? "ok" : item.proposal === "reject" ? "bad" : ""}` }, item.proposal)),
    el("div", { class: "pair" }, side(item.earlier, item.a), side(item.later, item.b)),
    el("p", { class: "meta" }, ["appearance", "node", "growth"].map((k) => `${k} ${fmtNum(comp[k], 3)}`).join(" · "), " · ", item.reason));
}

async function decide(action, pair = items[at]) {
  if (!pair || !info.writable) return;
  try {
    const note = $("note")?.value || "";
    await api(`/api/patients/${patientId}/decisions`, { method: "POST",
      body: { earlier_id: pair.earlier, later_id: pair.later, a: pair.a, b: pair.b, action, note } });
    if (action === "undo") lastDecided.pop(); else lastDecided.push(pair);
    $("undo").disabled = !lastDecided.length;
    if ($("note")) $("note").value = "";
    sayReview(`${action === "undo" ? "Undone" : action === "confirm" ? "Confirmed" : "Rejected"}: lesion ${pair.a} of #${pair.earlier} and ${pair.b} of #${pair.later}.`, "ok");
    await load();
  } catch (err) { sayReview(`Decision not saved: ${err.message}`, "error"); }
}

$("link-form")?.addEventListener("submit", async (e) => {
  e.preventDefault();
  const input = $("patient-key");
  const key = input.value;
  input.value = "";                       // the key does not stay on the page
  try {
    const r = await api(`/api/procedures/${info.id}/patient`, { method: "POST", body: { patient_key: key } });
    say(`${r.new_patient ? "A new patient" : "Patient"} #${r.patient_id}: ${r.procedures.length} examination(s).`, "ok");
    await load();
  } catch (err) { say(`Not linked: ${err.message}`, "error"); }
});
$("unlink")?.addEventListener("click", async () => {
  try {
    const r = await api(`/api/procedures/${info.id}/patient`, { method: "DELETE" });
    say(`Unlinked from patient #${r.patient_id}.`, "ok");
    await load();
  } catch (err) { say(`Not unlinked: ${err.message}`, "error"); }
});
$("confirm")?.addEventListener("click", () => decide("confirm"));
$("reject")?.addEventListener("click", () => decide("reject"));
$("skip")?.addEventListener("click", () => { at = (at + 1) % Math.max(1, items.length); renderPair(); sayReview("Skipped."); });
$("undo")?.addEventListener("click", () => lastDecided.length && decide("undo", lastDecided.at(-1)));
reviewKeys(() => !$("xreview-card").hidden);

load().catch((err) => say(`Could not load the patient: ${err.message}`, "error"));
