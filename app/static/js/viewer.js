// The procedure viewer: frame player, prompt boxes, node timeline, track lanes, 3D panel, live jobs.
import { api } from "./api.js";
import { $, el, fmtPct, problemList, procedureInfo, showStatus } from "./dom.js";
import { watchJobs } from "./jobs.js";
import { BoxEditor } from "./boxes.js";
import { Corrections } from "./corrections.js";
import { Player } from "./player.js";
import { Proposals } from "./proposals.js";
import { drawGrowth, Timeline } from "./timeline.js";
import { Tracks } from "./tracks.js";

const info = procedureInfo();
const status = $("viewer-status");
const timelineStatus = $("timeline-status");
const say = (text, kind = "") => showStatus(status, text, kind);

// ?decoder=server keeps the server-decoded frames (a browser whose decoder misbehaves; speed comparisons).
const useVideo = new URLSearchParams(location.search).get("decoder") !== "server";
$("video").hidden = !useVideo;
const player = new Player(info, { img: $("frame"), video: useVideo ? $("video") : null, wrap: $("frame-wrap"), scrub: $("scrub"), label: $("frame-label"), gotoInput: $("goto"), playButton: $("play") });
const boxes = new BoxEditor(info, $("boxes"), { onStatus: say, onChange: renderPrompts });
const tracks = new Tracks(info, { lanes: $("lanes"), list: $("track-list"), detail: $("track-detail"), masks: $("masks"),
  onSeek: (frame) => player.showVideoFrame(frame), onBoxes: (b) => boxes.setTrackBoxes(b),
  laneMarks: (t) => corrections.laneMarks(t), onSelect: (id) => corrections.onSelect(id) });
const corrections = new Corrections(info, { tracks, boxes, svg: $("boxes"), status,
  buttons: { accept: $("kf-accept"), redraw: $("kf-redraw"), deleteKeyframe: $("kf-delete"), end: $("kf-end"),
    split: $("kf-split"), join: $("kf-join"), undo: $("kf-undo") },
  onSeek: (frame) => { player.pause(); player.showVideoFrame(frame); }, onJob: (job) => jobs.track(job),
  promptFrame: (t) => boxes.prompts.find((p) => p.id === t.prompt_id)?.frame ?? null });
const timeline = new Timeline(info, $("timeline"), $("timeline-overlay"), { writable: info.writable,
  onPick: (frame, a) => { player.pause(); player.showVideoFrame(a ? a.video_frame : frame); showNode(a); },
  onCutDrag: (frame) => setCut(frame) });
const proposals = new Proposals(info, { list: $("proposal-list"), status: $("proposals-status"), searchButton: $("propose-search"),
  onSeek: (frame) => { player.pause(); player.showVideoFrame(frame); },
  onAccepted: (done) => { if (done.job_id) jobs.track({ id: done.job_id, stage: "tracking", status: "queued" }); boxes.load().catch(() => {}); },
  onJob: (job) => jobs.track(job),
  trackOf: (id) => tracks.tracks.find((t) => t.id === id) || null });
window.lesionmapViewer = { player, boxes, tracks, timeline, proposals, corrections };  // for the browser tests' measurements

let toldVideoProblem = false;
player.onChange((p) => {
  boxes.setFrame(p.videoFrame);
  corrections.setFrame(p.videoFrame);
  tracks.setFrame(p.videoFrame);
  timeline.setPlayhead(p.videoFrame);
  if (timeline.data) showNode(timeline.assignmentAt(p.videoFrame));  // the matched node follows the playhead
  if (p.error) say(p.error, "error");
  if (p.videoProblem && !toldVideoProblem) { toldVideoProblem = true; say(`Frames are decoded by the server: ${p.videoProblem}.`); }
});

// --- matched node beside the frame
let nodes = new Map();
function showNode(a) {
  const img = $("node-frame"), cap = $("node-caption");
  if (!a) { img.hidden = true; cap.textContent = "No Layer 1 assignment here."; return; }
  if (a.node === null) { img.hidden = true; cap.textContent = `Frame ${a.video_frame}: not localized (mass ${a.mass}).`; return; }
  const node = nodes.get(a.node);
  if (!node) { img.hidden = true; cap.textContent = `Frame ${a.video_frame}: node ${a.node} (not in the node list).`; return; }
  img.hidden = false;
  const src = `/api/procedures/${info.id}/frames/${Math.round(node.key_frame / info.stride)}.jpg`;
  if (img.getAttribute("src") !== src) img.src = src;
  img.alt = `Key frame ${node.key_frame} of node ${a.node}`;
  img.onclick = () => player.showVideoFrame(node.key_frame);
  cap.textContent = `Frame ${a.video_frame} → node ${a.node} (mass ${a.mass}); key frame ${node.key_frame}, node spans ${node.first_frame}–${node.last_frame}. Click the image to go there.`;
}

// --- prompts list
function renderPrompts() {
  const list = $("prompt-list");
  const items = boxes.prompts.map((p) => el("li", { class: p.id === boxes.selected ? "selected" : "", "data-prompt": p.id },
    el("button", { type: "button", class: "link", onclick: () => { player.showVideoFrame(p.frame); boxes.select(p.id); } },
      `#${p.id} · frame ${p.frame}`),
    ` [${[p.x0, p.y0, p.x1, p.y1].map((v) => Math.round(v)).join(", ")}] · ${p.source}${p.unique_id ? ` (${p.unique_id})` : ""} · `,
    p.track_id ? el("span", { class: "status-done" }, `track ${p.track_id}`) : el("span", { class: "meta" }, "not tracked")));
  list.replaceChildren(...(items.length ? items : [el("li", { class: "meta" }, "No boxes yet: press N and drag on the frame.")]));
  const del = $("delete-box"), undo = $("undo");
  if (del) del.disabled = !boxes.selected;
  if (undo) undo.disabled = !boxes.undoStack.length;
}

// --- Layer 1
let variant = null;
async function loadTopology() {
  let topo;
  try {
    topo = await api(`/api/procedures/${info.id}/topology`);
  } catch (err) {
    showStatus(timelineStatus, err.status === 404 ? "Layer 1 (topology) has not finished yet; the timeline appears when it has." : `Topology failed to load: ${err.message}`, err.status === 404 ? "" : "error");
    return;
  }
  variant = variant || topo.adopted_variant;
  const select = $("variant");
  select.replaceChildren(...topo.variant_table.map((v) => el("option", { value: v.variant, selected: v.variant === variant }, v.variant + (v.variant === topo.adopted_variant ? " (adopted)" : ""))));
  $("variant-rows").replaceChildren(...topo.variant_table.map((v) => el("tr", { class: v.variant === variant ? "selected" : "" },
    el("td", {}, v.variant), el("td", {}, fmtPct(v.localized_fraction)), el("td", {}, v.events),
    el("td", {}, v.distinct_revisit_nodes), el("td", {}, v.max_gap), el("td", {}, v.queries))));
  const [assign, revisits, growth, nodeList] = await Promise.all([
    api(`/api/procedures/${info.id}/topology/assignments?variant=${encodeURIComponent(variant)}`),
    api(`/api/procedures/${info.id}/topology/revisits?variant=${encodeURIComponent(variant)}&limit=5000`),
    api(`/api/procedures/${info.id}/topology/growth`),
    api(`/api/procedures/${info.id}/topology/nodes`)]);
  nodes = new Map(nodeList.map((n) => [n.node_id, n]));
  timeline.set(assign, revisits.data);
  showNode(timeline.assignmentAt(player.videoFrame));
  drawGrowth($("growth"), growth, info.frames);
  const cutInput = $("cut-frame");
  if (cutInput) cutInput.value = String(assign.entry_cut.video_frame);
  $("timeline-info").textContent = `${topo.node_count} nodes · ${assign.video_frame.length} frames plotted · ${revisits.count} revisit events · cut at frame ${assign.entry_cut.video_frame} (${assign.entry_cut.source}) · drawn in ${timeline.lastDrawMs.toFixed(1)} ms`;
  showStatus(timelineStatus, "");
}
$("variant").addEventListener("change", (e) => { variant = e.target.value; loadTopology().catch((err) => showStatus(timelineStatus, err.message, "error")); });

async function setCut(frame) {
  if (!window.confirm(`Set the end of insertion to video frame ${frame}? Localization runs again.`)) { timeline.drawOverlay(); return; }
  try {
    const job = await api(`/api/procedures/${info.id}/topology/cut`, { method: "POST", body: { video_frame: frame } });
    timeline.cut = frame;
    timeline.drawOverlay();
    showStatus(timelineStatus, `Re-localizing with the cut at frame ${frame} (job ${job.id})…`);
    jobs.track(job);
  } catch (err) {
    showStatus(timelineStatus, `Cut not set: ${err.message}`, "error");
    timeline.drawOverlay();
  }
}
$("cut-form")?.addEventListener("submit", (e) => { e.preventDefault(); setCut(Number($("cut-frame").value)); });

// --- tracking, VOC import
$("track")?.addEventListener("click", async () => {
  const untracked = boxes.prompts.filter((p) => !p.track_id).length;
  if (!untracked && !boxes.prompts.length) { say("Draw a box first (N), then press Track.", "error"); return; }
  try {
    const job = await api(`/api/procedures/${info.id}/tracking`, { method: "POST", body: {} });
    say(`Tracking ${untracked} box(es): job ${job.id} ${job.status}; progress is shown above.`);
    jobs.track(job);
  } catch (err) {
    say(`Tracking not started: ${err.message}`, "error");
  }
});

$("voc-form")?.addEventListener("submit", async (e) => {
  e.preventDefault();
  const files = $("voc-files").files, out = $("voc-status");
  if (!files.length) return;
  const form = new FormData();
  for (const f of files) form.append("files", f, f.name);
  out.replaceChildren(el("p", { class: "meta" }, `Importing ${files.length} file(s)…`));
  try {
    const result = await api(`/api/procedures/${info.id}/prompts/voc`, { method: "POST", body: form });
    out.replaceChildren(el("p", { class: "status-done" }, `${result.boxes_read} box(es) read, ${result.prompts_created} prompt(s) created.`));
    await boxes.load();
    if (result.prompts[0]) player.showVideoFrame(result.prompts[0].frame);
  } catch (err) {
    out.replaceChildren(problemList(err));
  }
});

// --- keyboard (CVAT-like)
const help = $("help-overlay");
const toggleHelp = (show = help.hidden) => { help.hidden = !show; if (show) $("help-close").focus(); };
$("help").addEventListener("click", () => toggleHelp(true));
$("help-close").addEventListener("click", () => toggleHelp(false));
$("prev").addEventListener("click", () => player.step(-1));
$("next").addEventListener("click", () => player.step(1));
$("new-box")?.addEventListener("click", () => boxes.startDrawing());
$("delete-box")?.addEventListener("click", () => boxes.deleteSelected());
$("undo")?.addEventListener("click", () => boxes.undo());

// Track corrections: K / Shift+K accept / delete a keyframe, R redraw, E / Shift+E end here forward /
// backward, S split, G join, U undo (C/R/S/U as on the review page, where they do not clash here).
const CORRECTION_KEYS = { k: (shift) => (shift ? corrections.deleteKeyframe() : corrections.accept()), r: () => corrections.startRedraw(),
  e: (shift) => corrections.end(shift ? "backward" : "forward"), s: () => corrections.split(), g: () => corrections.startJoin(),
  u: () => corrections.undo() };

document.addEventListener("keydown", (e) => {
  const typing = e.target.closest?.("input:not([type=range]), select, textarea");
  if (e.key === "Escape") { toggleHelp(false); boxes.cancel(); corrections.cancel(); say(""); return; }
  if (typing) return;
  const key = e.key.toLowerCase();
  if ((e.ctrlKey || e.metaKey) && key === "z") { e.preventDefault(); boxes.undo(); return; }
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  const step = e.shiftKey ? 10 : 1;
  if (key === "d" || e.key === "ArrowLeft") { e.preventDefault(); player.step(-step); }
  else if (key === "f" || e.key === "ArrowRight") { e.preventDefault(); player.step(step); }
  else if (e.key === " ") { e.preventDefault(); player.toggle(); }
  else if (key === "n") { e.preventDefault(); boxes.startDrawing(); }
  else if (e.key === "Delete" || e.key === "Backspace") { e.preventDefault(); boxes.deleteSelected(); }
  else if (key === "a") { e.preventDefault(); proposals.accept(); }
  else if (key === "x") { e.preventDefault(); proposals.dismiss(); }
  else if (key === "j") { e.preventDefault(); proposals.jump(); }
  else if (info.writable && key in CORRECTION_KEYS) { e.preventDefault(); CORRECTION_KEYS[key](e.shiftKey); }
  else if (e.key === "[" || e.key === "]") { e.preventDefault(); proposals.step(e.key === "]" ? 1 : -1); }
  else if (e.key === "?" || e.key === "F1") { e.preventDefault(); toggleHelp(); }
});

// --- jobs: reload what a finished job produced
const jobs = watchJobs(info.id, $("jobs"), (job) => {
  if (job.status === "failed") say(`${job.stage} failed: ${(job.error || "").split("\n")[0]}`, "error");
  if (job.stage === "topology" && job.status === "done") player.framesPacked = true;  // its decode wrote the pack
  if (["topology", "localize"].includes(job.stage)) loadTopology().catch((err) => showStatus(timelineStatus, err.message, "error"));
  if (["tracking", "local3d", "identity", "localize"].includes(job.stage)) {
    Promise.all([tracks.load(), boxes.load()]).then(() => corrections.load()).then(() => tracks.setFrame(player.videoFrame))
      .catch((err) => say(`Tracks failed to load: ${err.message}`, "error"));
  }
  if (job.stage === "tracking" && job.status === "done") say(`Tracking done: ${job.message}.`, "ok");
  if (["proposals", "tracking"].includes(job.stage) && job.status === "done") proposals.load().catch((err) => say(`Proposals failed to load: ${err.message}`, "error"));
}, info.writable);

const start = Number(new URLSearchParams(location.search).get("frame") || 0);
player.show(Math.round(start / info.stride));
Promise.all([boxes.load(), tracks.load()]).then(() => { tracks.setFrame(player.videoFrame); return Promise.all([corrections.load(), proposals.load()]); })
  .catch((err) => say(`Could not load boxes, tracks or proposals: ${err.message}`, "error"));
loadTopology().catch((err) => showStatus(timelineStatus, `Timeline failed: ${err.message}`, "error"));
