// Lesion record page: lesions (as they stand after the decisions) with their tracks, intervals, nodes,
// thumbnails, 3D view and decisions; "Export JSON" downloads GET /api/procedures/{id}/record.
import { api } from "./api.js";
import { $, el, fmtNum, procedureInfo, showStatus } from "./dom.js";
import { fmtBytes, progressView, readWithProgress } from "./progress.js";
import { flagBadges, local3dText, thumbnails, viewer3d } from "./tracks.js";

const info = procedureInfo();

function trackRow(t) {
  const nodes = t.nodes?.localized_nodes?.length ? t.nodes.localized_nodes.join(", ") : "–";
  const holder = el("div", {});
  return el("div", { class: "track-detail", "data-track": t.id },
    el("h3", {}, `Track #${t.id} · frames ${t.first_frame}–${t.last_frame}`, " ", flagBadges(t)),
    el("p", { class: "meta" }, `${t.tracked_frames} tracked frames · nodes ${nodes}${t.nodes?.dominant_node !== null && t.nodes?.dominant_node !== undefined ? ` (mostly ${t.nodes.dominant_node})` : ""} · ${local3dText(t.quality?.local3d)} · `,
      el("a", { href: `/procedures/${info.id}?frame=${t.representative_frame ?? t.first_frame}` }, "open in viewer")),
    el("div", { class: "detail-grid" }, thumbnails(t), holder),
    el("button", { type: "button", onclick: (e) => { e.target.remove(); holder.replaceChildren(viewer3d(t.id)); } }, `Show 3D of track #${t.id}`));
}

async function load() {
  const [lesions, tracks, decisions] = await Promise.all([api(`/api/procedures/${info.id}/lesions`),
    api(`/api/procedures/${info.id}/tracks`), api(`/api/procedures/${info.id}/identity/decisions`)]);
  const byId = new Map(tracks.map((t) => [t.id, t]));
  if (!lesions.length) {
    showStatus($("lesions-status"), tracks.length ? "Identity has not grouped the tracks yet." : "No lesions yet: draw boxes in the viewer and track them.");
  }
  $("lesions").replaceChildren(...lesions.map((les) => {
    const members = new Set(les.tracks);
    // Stale decisions named tracks that were re-run since; they stay in the review log only.
    const own = decisions.filter((d) => !d.stale && (members.has(d.a) || members.has(d.b)));
    const ts = les.tracks.map((id) => byId.get(id)).filter(Boolean);
    const intervals = ts.map((t) => `${t.first_frame}–${t.last_frame}`).join(", ");
    return el("section", { class: "card lesion", "data-lesion": les.lesion_id, "aria-label": `Lesion ${les.lesion_id}` },
      el("h2", {}, `Lesion ${les.lesion_id}`, " ", el("span", { class: "meta" }, `${les.n_tracks} track(s) · seen in frames ${intervals}`)),
      el("p", {}, "Links: ", les.edges.length ? les.edges.map((e) => el("span", { class: `badge ${e.source === "physician" ? "ok" : ""}` },
        `#${e.a}–#${e.b} ${e.source}${e.score !== undefined ? ` (${fmtNum(e.score, 2)})` : ""}`)) : el("span", { class: "meta" }, "single track")),
      ts.map(trackRow),
      el("h3", {}, "Decisions"),
      own.length ? el("ul", {}, own.map((d) => el("li", {}, `${new Date(d.at).toLocaleString()} · ${d.user} · ${d.action} #${d.a}–#${d.b}${d.note ? ` · “${d.note}”` : ""}`)))
        : el("p", { class: "meta" }, "No physician decisions on this lesion."));
  }));
}

// The record is built on the server before its first byte comes (seconds on a long procedure), then
// read with a progress bar: the wait is shown as elapsed time, the transfer as bytes of Content-Length.
$("export").addEventListener("click", async (event) => {
  const out = $("export-status");
  const view = progressView($("export-progress"), "Export of the lesion record");
  event.target.disabled = true;
  showStatus(out, "Building the record…");
  view.wait("building the record on the server…");
  try {
    const response = await api(`/api/procedures/${info.id}/record`, { raw: true });
    showStatus(out, "Downloading the record…");
    const blob = await readWithProgress(response, (got, total) => (total ? view.show(got, total) : view.wait(`${fmtBytes(got)} received`)));
    const record = JSON.parse(await blob.text());
    const a = el("a", { href: URL.createObjectURL(blob), download: `lesion-record-${info.id}.json` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    view.hide();
    showStatus(out, `Downloaded lesion-record-${info.id}.json (${record.lesions?.length ?? "?"} lesion(s), ${fmtBytes(blob.size)}).`, "ok");
  } catch (err) {
    view.hide();
    showStatus(out, `Export failed: ${err.message}`, "error");
  } finally {
    event.target.disabled = false;
  }
});

load().catch((err) => showStatus($("lesions-status"), `Could not load the lesions: ${err.message}`, "error"));
