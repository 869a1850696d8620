// The review keys, the same on the procedure review and the patient page's review across examinations:
// C confirm, R reject, S skip, U or Ctrl+Z undo, each pressing its enabled button; never while typing.
import { $ } from "./dom.js";

export function reviewKeys(open = () => true) {
  document.addEventListener("keydown", (e) => {
    if (e.target.closest?.("input, textarea, select") || e.altKey || e.metaKey) return;
    const k = e.key.toLowerCase();
    if (e.ctrlKey && k === "z") { e.preventDefault(); $("undo")?.click(); return; }
    if (e.ctrlKey) return;
    const button = { c: "confirm", r: "reject", s: "skip", u: "undo" }[k];
    if (button && $(button) && !$(button).disabled && open()) { e.preventDefault(); $(button).click(); }
  });
}
