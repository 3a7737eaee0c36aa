// eagle_tuner's typed fields: a text field sends what the user typed once, when it is committed
// (Enter, Tab, clicking away), never a keystroke at a time; Escape puts the shown value back.
// Also hides the number box viser puts beside a slider (app/panels/tuning.py says why).
//
// Why: viser's text input sends its value on every keystroke, so typing "1000" would redesign
// with 1, 10, 100 and 1000, and "1e2" would be refused at "1e". Its number inputs (Mantine) drop
// an "e" as it is typed ("1e2" becomes "12") and clamp to the slider's range when the field loses
// focus (typed 1000 became 6 = 1e6, issue 12). Here input and change events of the registered
// text fields are stopped before React sees them; a commit dispatches one input event that React
// does see, so viser's own onChange sends the whole text and React's state agrees with the DOM.
// The server then applies the value exactly as typed or refuses it aloud and puts the last valid
// value back (app/tab.py).
(() => {
  if (window.__eagleTyped) return;
  const state = { ids: new Set(), sliders: new Set(), commits: 0, stopped: 0 };
  let committing = false;
  const dirty = new WeakSet();

  // viser puts a text field's id only on its label (label[for=id]) in the same row.
  const idOf = (el) => {
    if (!el || el.tagName !== "INPUT") return null;
    for (let n = el.parentElement, depth = 0; n && depth < 8; n = n.parentElement, depth++) {
      const label = n.querySelector && n.querySelector("label[for]");
      if (label) return state.ids.has(label.htmlFor) ? label.htmlFor : null;
    }
    return null;
  };

  const stop = (event) => {
    if (committing || !idOf(event.target)) return;
    event.stopImmediatePropagation();
    if (event.type === "input") { dirty.add(event.target); state.stopped++; }
  };
  const commit = (el) => {
    if (!dirty.has(el)) return;
    dirty.delete(el);
    committing = true;
    try {
      el.dispatchEvent(new Event("input", { bubbles: true }));
      state.commits++;
    } finally {
      committing = false;
    }
  };
  window.addEventListener("input", stop, true);
  window.addEventListener("change", stop, true);
  window.addEventListener("focusin", (event) => {
    if (idOf(event.target)) event.target.__eagleShown = event.target.value;
  }, true);
  window.addEventListener("keydown", (event) => {
    const el = event.target;
    if (!idOf(el)) return;
    if (event.key === "Enter") { commit(el); return; }
    if (event.key === "Escape" && el.__eagleShown !== undefined) {
      el.value = el.__eagleShown;
      dirty.delete(el);
    }
    // A keystroke is not an edit yet: frame_cap.js holds 3D frames only for the commit.
    event.stopImmediatePropagation();
  }, true);
  window.addEventListener("focusout", (event) => { if (idOf(event.target)) commit(event.target); }, true);

  const style = document.createElement("style");
  document.head.appendChild(style);
  state.register = (textIds, sliderIds) => {
    for (const id of textIds) state.ids.add(id);
    for (const id of sliderIds || []) state.sliders.add(id);
    // The slider's number box is the element after the slider's root (which carries the id).
    style.textContent = Array.from(state.sliders)
      .map((id) => `[id="${id}"] ~ * { display: none !important; }`).join("\n");
  };
  window.__eagleTyped = state;
})();
