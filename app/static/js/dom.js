// DOM helpers shared by every page: element lookup and creation, status lines, formatting, and the
// procedure facts a procedure page carries (#procedure, from templates/procedure_base.html).

export const $ = (id) => document.getElementById(id);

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
  const d = $("procedure").dataset;
  return { id: Number(d.id), frames: Number(d.frames), stride: Number(d.stride), width: Number(d.width),
           height: Number(d.height), fps: Number(d.fps), writable: d.writable === "true",
           framesPacked: d.framesPacked === "true" };
}
