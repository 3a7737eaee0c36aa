// eagle_tuner's typed fields: a text field sends what the user typed once, when it is committed
// (Enter, Tab, clicking away), never a keystroke at a time; Escape puts the shown value back.
// Also hides the number box viser puts beside a slider (app/panels/tuning.py says why).
//
// Why: viser's text input sends its value on every keystroke, so typing "1000" would redesign
// with 1, 10, 100 and 1000, and "1e2" would be refused at "1e". Its number inputs (Mantine) drop
// an "e" as it is typed ("1e2" becomes "12") and clamp to the slider's range when the field loses
// focus (typed 1000 became 6 = 1e6, issue 12); the physical parameters' number boxes sent every
// keystroke, so typing 3.4e-2 into tau applied 3.42 s. Here input and change events of the registered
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
  // Keep a chart in view while the fields under it scroll (the Tune tab's step preview while a
  // student edits the airframe or motor, issue 12 item 14): the chart's row (the ancestor of its
  // uPlot title that sits among the tab's controls) sticks to the top of the scrolling panel.
  // viser gives a chart no element id, so the row is found by the chart's title; React keeps
  // the row's element while the chart's data changes, and the check repeats for a rebuilt one.
  state.sticky = [];
  state.keepInView = (titlePrefix) => {
    state.sticky.push(titlePrefix);
    const apply = () => {
      for (const prefix of state.sticky) {
        const title = Array.from(document.querySelectorAll(".u-title")).find((t) => t.textContent.startsWith(prefix));
        let row = title;
        while (row && row.parentElement && row.parentElement.children.length < 4) row = row.parentElement;
        if (!row || row.parentElement === null || row.__eagleSticky) continue;
        // Sticky sticks within the nearest clipping ancestor: viser nests the tab's controls in
        // boxes that clip (overflow hidden) but do not scroll, inside the panel's scroller. Those
        // between the row and the scroller clip sideways only, so the row sticks to the scroller.
        const between = [];
        let n = row.parentElement;
        while (n && !(n.scrollHeight > n.clientHeight + 1 && /auto|scroll/.test(getComputedStyle(n).overflowY))) {
          between.push(n);
          n = n.parentElement;
        }
        if (!n) continue; // the panel does not scroll (yet): nothing to keep in view, try later
        for (const b of between) {
          const cs = getComputedStyle(b);
          // clip (not hidden) is no scroll container; min-width 0 keeps a flex item as narrow as
          // hidden did (a flex item that does not clip is at least as wide as its content).
          if (cs.overflowX !== "visible" || cs.overflowY !== "visible") Object.assign(b.style, { overflowX: "clip", overflowY: "visible", minWidth: "0" });
        }
        Object.assign(row.style, { position: "sticky", top: "0", zIndex: "20", background: "white",
          boxShadow: "0 2px 4px rgba(0, 0, 0, 0.08)" });
        row.__eagleSticky = true;
      }
    };
    apply();
    if (!state.stickyTimer) state.stickyTimer = setInterval(apply, 500);
  };
  window.__eagleTyped = state;
})();
