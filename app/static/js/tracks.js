// Lesion tracks: one lane per track on the timeline's time axis, the track table with first /
// representative / last thumbnails and quality badges, mask overlays on the frame, and the 3D panel.
import { api } from "./api.js";
import { el, fmtNum } from "./dom.js";
import { MARGIN } from "./timeline.js";

const FLAG_TEXT = {
  blur: "blurred frames", washing: "washing / specular", drift: "mask area jumps (possible drift)",
  local3d: "local 3D not feasible", representative: "no stable representative frame",
};

export function flagBadges(track) {
  const q = track.quality || {};
  return (q.flags || []).map((f) => el("span", { class: `badge flag flag-${f}`, title: JSON.stringify(q[f] ?? {}) },
    FLAG_TEXT[f] || f));
}

export function local3dText(facts) {
  if (!facts) return "no local 3D";
  return `3D: ${facts.point_count} points, relative scale, score ${fmtNum(facts.score, 2)}${facts.feasible ? "" : " (not feasible)"}`;
}

export function thumbnails(track) {
  const shots = [["first", track.first_frame], ["representative", track.representative_frame], ["last", track.last_frame]];
  return el("div", { class: "thumbs" }, shots.filter(([, f]) => f !== null).map(([name, f]) => el("figure", {},
    el("img", { src: `/api/tracks/${track.id}/outline/${f}.jpg`, alt: `Track ${track.id}, ${name} frame ${f}`, loading: "lazy",
      onerror: (e) => e.target.replaceWith(el("span", { class: "error" }, `${name} frame ${f} unavailable`)) }),
    el("figcaption", { class: "meta" }, `${name} · ${f}`))));
}

export function viewer3d(trackId) {
  const box = el("div", { class: "local3d" }, el("p", { class: "meta" }, "Loading the local 3D facts…"));
  api(`/api/tracks/${trackId}/local3d`).then((facts) => {
    box.replaceChildren(
      el("p", {}, el("strong", {}, "Local 3D, relative scale"), ` · ${facts.point_count} points · extent ${fmtNum(facts.extent, 2)} · score ${fmtNum(facts.score, 2)} · `,
        facts.feasible ? "feasible" : el("span", { class: "badge flag" }, "not feasible"), ` · ${facts.engine_name} ${facts.engine_version}`),
      el("iframe", { class: "viser", title: `3D point cloud of track ${trackId} (relative scale)`, loading: "lazy",
        src: `/viser-client/?playbackPath=/api/tracks/${trackId}/local3d/cloud.viser` }),
      el("p", { class: "meta" }, "Units are relative: the median lesion depth in the representative frame is 1.0. ",
        el("a", { href: `/api/tracks/${trackId}/local3d/cloud.ply`, download: `track_${trackId}.ply` }, "Download PLY")));
  }).catch((err) => box.replaceChildren(el("p", { class: err.status === 404 ? "meta" : "error" },
    err.status === 404 ? `Track ${trackId} has no local 3D yet.` : `3D facts failed: ${err.message}`)));
  return box;
}

// Runs [a, b] of a track's lost frames: not seen by the tracker, between its first and last tracked frames.
export function lostRuns(frames, first, last) {
  const runs = [];
  if (!frames) return runs;
  frames.frame.forEach((f, i) => {
    if (!frames.outside[i] || f <= first || f >= last) return;
    const run = runs[runs.length - 1];
    if (run && frames.frame[i - 1] === run[1] && frames.outside[i - 1]) run[1] = f; else runs.push([f, f]);
  });
  return runs;
}

export class Tracks {
  constructor(info, { lanes, list, detail, masks, onSeek, onBoxes, laneMarks = () => [], onSelect = () => {} }) {
    Object.assign(this, { info, lanes, list, detail, masks, onSeek, onBoxes, laneMarks, onSelect });
    this.tracks = [];
    this.frames = new Map();  // track id -> {index: Map(frame -> i), frames}
    this.selected = null;
    this.playhead = el("div", { class: "lane-playhead", "aria-hidden": "true" });
  }

  async load() {
    this.tracks = await api(`/api/procedures/${this.info.id}/tracks`);
    const details = await Promise.all(this.tracks.map((t) => api(`/api/tracks/${t.id}`)));
    this.frames = new Map(details.map((d) => [d.id, { ...d.frames, index: new Map(d.frames.frame.map((f, i) => [f, i])) }]));
    this.renderLanes();
    this.renderList();
    if (this.selected && !this.tracks.some((t) => t.id === this.selected)) this.selected = null;
    if (this.selected) this.showDetail(this.selected);
  }

  xPct(frame) { return (100 * frame) / Math.max(1, this.info.frames - 1); }

  renderLanes() {
    this.lanes.style.setProperty("--left", `${MARGIN.left}px`);
    this.lanes.style.setProperty("--right", `${MARGIN.right}px`);
    const rows = this.tracks.map((t) => {
      const first = t.first_frame ?? 0, last = t.last_frame ?? first;
      const bar = el("button", { class: `lane-bar${t.id === this.selected ? " selected" : ""}`, type: "button",
        style: `left:${this.xPct(first)}%;width:max(3px,${this.xPct(last) - this.xPct(first)}%)`,
        title: `Track ${t.id}: frames ${first}–${last}`, "aria-label": `Track ${t.id}, frames ${first} to ${last}`,
        onclick: () => { this.select(t.id); this.onSeek(t.representative_frame ?? first); } });
      const rep = t.representative_frame === null ? null : el("span", { class: "lane-rep", style: `left:${this.xPct(t.representative_frame)}%` });
      const lost = lostRuns(this.frames.get(t.id), first, last).map(([a, b]) => el("span", { class: "lane-lost",
        style: `left:${this.xPct(a)}%;width:max(2px,${this.xPct(b) - this.xPct(a)}%)`,
        title: `Track ${t.id}: lesion lost, frames ${a}–${b} (no box claimed)` }));
      return el("div", { class: "lane", "data-track": t.id }, el("span", { class: "lane-label" }, `#${t.id}`), bar, ...lost, rep,
        ...this.laneMarks(t));
    });
    this.lanes.replaceChildren(...rows, this.playhead);
    this.lanes.hidden = !rows.length;
  }

  renderList() {
    if (!this.tracks.length) {
      this.list.replaceChildren(el("p", { class: "meta" }, "No tracks yet: draw a box and press Track."));
      return;
    }
    const head = el("tr", {}, ["Track", "Frames", "Nodes", "Quality", "Thumbnails (first · representative · last)", ""].map((h) => el("th", {}, h)));
    const rows = this.tracks.map((t) => el("tr", { "data-track": t.id, class: t.id === this.selected ? "selected" : "" },
      el("td", {}, `#${t.id}`),
      el("td", {}, `${t.first_frame}–${t.last_frame}`, el("br"), el("span", { class: "meta" }, `${t.tracked_frames} tracked`,
        lostRuns(this.frames.get(t.id), t.first_frame, t.last_frame).length ? ", some lost" : "")),
      el("td", {}, t.nodes?.dominant_node ?? "–", el("br"), el("span", { class: "meta" }, `${fmtNum(100 * (t.nodes?.localized_fraction ?? 0), 0)} % localized`)),
      el("td", {}, flagBadges(t), el("div", { class: "meta" }, t.quality?.local3d ? local3dText(t.quality.local3d) : "")),
      el("td", {}, thumbnails(t)),
      el("td", {}, el("button", { type: "button", onclick: () => { this.select(t.id); this.onSeek(t.representative_frame ?? t.first_frame); } }, "Show 3D & details"))));
    this.list.replaceChildren(el("table", { class: "tracks" }, el("thead", {}, head), el("tbody", {}, rows)));
  }

  select(id) {
    this.selected = id;
    this.renderLanes();
    this.renderList();
    this.showDetail(id);
    this.onSelect(id);
  }

  showDetail(id) {
    const t = this.tracks.find((x) => x.id === id);
    if (!t) { this.detail.hidden = true; return; }
    this.detail.hidden = false;
    this.detail.replaceChildren(el("h3", {}, `Track #${t.id} · frames ${t.first_frame}–${t.last_frame}`, " ", flagBadges(t)),
      el("p", { class: "meta" }, `ended: forward ${t.ended?.forward ?? "?"}, backward ${t.ended?.backward ?? "?"} · engine ${t.engine_name} ${t.engine_version}`),
      el("div", { class: "detail-grid" }, thumbnails(t), viewer3d(t.id)));
  }

  // Boxes and mask overlays of every track visible at this video frame.
  setFrame(videoFrame) {
    if (this.lanes.hidden === false) this.playhead.style.left = `calc(var(--left) + (100% - var(--left) - var(--right)) * ${videoFrame / Math.max(1, this.info.frames - 1)})`;
    const boxes = [], masks = [];
    for (const t of this.tracks) {
      const f = this.frames.get(t.id);
      const i = f?.index.get(videoFrame);
      if (i === undefined || f.outside[i]) continue;
      boxes.push({ id: t.id, box: f.box[i] });
      if (f.has_mask[i]) masks.push(el("img", { src: `/api/tracks/${t.id}/masks/${videoFrame}.png`, alt: "", "data-track": t.id, class: "mask" }));
    }
    this.masks.replaceChildren(...masks);
    this.onBoxes(boxes);
  }
}
