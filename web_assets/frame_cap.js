// eagle_tuner's 3D frame scheduling: a frame cap, GUI updates first, frames held for an edit's
// answer (eagle_tuner/app/frame_cap.py sends this file to each page).
//
// Why: viser renders on demand, but every pose update keeps its canvas rendering continuously
// for 250 ms, so a scene animating at 30 Hz renders as fast as the browser can. With a GPU a
// frame costs ~1 ms and that is fine. Without one (a VM, a remote desktop, headless Chromium
// with SwiftShader) a frame costs 20-40 ms of CPU and continuous rendering starves everything
// else on the machine: the tuning panel then answers a slider in ~120 ms at the median, ~45 ms
// with the cap and the two rules below (benchmarks/bench_app.py). The cap spaces frames at
// least 1000/cap ms apart: requestAnimationFrame callbacks of a too-early frame are handed to
// the next one, nothing is dropped. "auto" acts only when the WebGL renderer is a software one:
// 30 fps, and half the pixels (viser's own "fixed DPR" dev setting, unless the user set one),
// which halves the cost of a software frame again.
//
// Two more rules put the tuning panel's answer before 3D frames (docs/app.md, "Performance"):
// - GUI first: viser applies a batch of GUI updates at once only when nothing is queued ahead
//   of it; behind a pose update it waits for the next frame, and its DOM update then comes
//   after that frame's render. Here a queue that holds GUI updates is applied at once, in
//   order (viser's own drain, as it does for a hidden tab); poses still render in a frame.
// - Answer before frames: while the cap is on, an edit of an input the server answers with a
//   new design holds frames until that answer (an update of one of the answer elements) has
//   been applied and painted, at most state.answerWaitMs (150 ms); the tab names both with
//   `answerInputs`. The server sends no poses meanwhile (tab.SCENE_HOLD_S), so the frames held
//   would have shown an unchanged scene. Together: p95 128 -> 76 ms while the scene animates.
(() => {
  if (window.__eagleFrameCap) return;
  const raf = window.requestAnimationFrame.bind(window);
  const caf = window.cancelAnimationFrame.bind(window);

  let renderer = "unknown";
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
    if (info) renderer = String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL));
    const lose = gl && gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
  } catch (e) { /* no WebGL: nothing to cap */ }
  const software = /swiftshader|llvmpipe|softpipe|software/i.test(renderer);

  const state = { mode: "auto", fps: 0, renderer, software, deferred: 0, dpr: null, held: 0, guiFirst: 0, hooked: false };
  let gapMs = 0;
  state.answerWaitMs = 150; // the longest a hold waits for its answer
  let answerIds = new Set(); // inputs whose edits are answered with a design
  let answerMarks = new Set(); // elements every such answer updates (K and L', the summary, the status)
  let holdUntil = 0; // performance.now() before which frames wait for an answer
  let answeredAt = 0; // when the answer was applied (0: not yet)
  let paintT = null; // the browser frame that paints it
  let frameT = -Infinity; // timestamp of the last browser frame whose callbacks ran
  let nextId = 1;
  const pending = new Map(); // our id -> the browser's current rAF id

  // viser's dev-settings store (also behind its ?fixedDpr= URL option) appears once the canvas
  // has mounted; only a DPR this script set is ever undone by it.
  const SOFTWARE_DPR = 0.5;
  let dprTimer = null;
  const applyDpr = (want) => {
    clearTimeout(dprTimer);
    const store = window.__viserTestpoints && window.__viserTestpoints.devSettings;
    if (!store || typeof store.get !== "function") {
      dprTimer = setTimeout(() => applyDpr(want), 500);
      return;
    }
    const current = store.get().fixedDpr;
    if (want && current === null) {
      store.set({ fixedDpr: SOFTWARE_DPR });
      state.dpr = SOFTWARE_DPR;
    } else if (!want && state.dpr !== null && current === state.dpr) {
      store.set({ fixedDpr: null });
      state.dpr = null;
    }
  };

  state.set = (mode) => {
    // mode: "auto", "off" or a number of frames per second.
    const fps = mode === "auto" ? (software ? 30 : 0) : mode === "off" ? 0 : Number(mode);
    if (!(fps >= 0) || !Number.isFinite(fps)) return false;
    state.mode = String(mode);
    state.fps = fps;
    gapMs = fps > 0 ? 1000 / fps : 0;
    applyDpr(mode === "auto" && software);
    return true;
  };

  window.requestAnimationFrame = (cb) => {
    const id = nextId++;
    const tick = (t) => {
      if (!pending.has(id)) return;
      // All callbacks of one browser frame share t: a frame that is allowed runs them all.
      if (t !== frameT && !document.hidden) {
        const early = gapMs > 0 && t - frameT < gapMs - 2;
        let held = performance.now() < holdUntil;
        if (held && answeredAt > 0 && t > answeredAt) {
          // The first browser frame after the answer paints it, with no 3D render ahead of it;
          // the 3D view goes on from the next one.
          if (paintT === null) paintT = t;
          else if (t !== paintT) { holdUntil = 0; answeredAt = 0; paintT = null; held = false; }
        }
        if (early || held) {
          if (held) state.held++; else state.deferred++;
          pending.set(id, raf(tick));
          return;
        }
      }
      hook();
      frameT = t;
      pending.delete(id);
      cb(t);
    };
    pending.set(id, raf(tick));
    return id;
  };
  window.cancelAnimationFrame = (id) => {
    const inner = pending.get(id);
    if (inner !== undefined) {
      caf(inner);
      pending.delete(id);
    }
  };

  // -- GUI first ------------------------------------------------------------------------------
  // viser's viewer state (exposed by viser for its own browser tests): its message queue, the
  // drain that applies it and the request for a frame. Both functions are looked up by name at
  // each use, so wrapping them is enough; they are re-wrapped if viser installs new ones.
  const isGuiUpdate = (msg) => msg.type === "GuiUpdateMessage" || msg.type.startsWith("Notification");
  let draining = false;
  const hook = () => {
    const m = window.__viserMutable;
    if (!m || !Array.isArray(m.messageQueue)) return;
    if (typeof m.drainMessageQueue === "function" && !m.drainMessageQueue.__eagle) {
      const drain = m.drainMessageQueue;
      const wrapped = () => {
        const answered = performance.now() < holdUntil && m.messageQueue.some((msg) => msg.type === "GuiUpdateMessage" && answerMarks.has(msg.uuid));
        drain();
        // The answer's React commit runs in this task's microtasks: frames may go on after it.
        if (answered) answeredAt = performance.now();
      };
      wrapped.__eagle = true;
      m.drainMessageQueue = wrapped;
    }
    state.hooked = typeof m.drainMessageQueue === "function" && m.drainMessageQueue.__eagle === true;
    if (typeof m.requestRender === "function" && !m.requestRender.__eagle) {
      const request = m.requestRender;
      const wrapped = () => {
        if (!draining && m.getRenderRequestState === "ready" && typeof m.drainMessageQueue === "function"
            && m.messageQueue.some(isGuiUpdate)) {
          draining = true;
          try { m.drainMessageQueue(); state.guiFirst++; } finally { draining = false; }
        }
        request();
      };
      wrapped.__eagle = true;
      m.requestRender = wrapped;
    }
  };

  // -- answer before frames -------------------------------------------------------------------
  // viser puts a control's id on its element (the slider's root for a slider, whose number box
  // is a sibling; a text field's label): look a few levels up from the event's target.
  const isAnswerInput = (el) => {
    for (let depth = 0; el && depth < 7; depth++, el = el.parentElement) {
      if (el.id && answerIds.has(el.id)) return true;
      for (const child of el.children) if (child.id && answerIds.has(child.id)) return true;
      // A text field has its id only on the label of its row: the first ancestor with a label.
      const label = el.querySelector && el.querySelector("label[for]");
      if (label) return answerIds.has(label.htmlFor);
    }
    return false;
  };
  const onEdit = (event) => {
    if (gapMs <= 0 || answerIds.size === 0) return;
    if (event.type === "pointermove" && !event.buttons) return;
    hook();
    if (!state.hooked) return; // without viser's drain hooked no answer could end a hold
    if (isAnswerInput(event.target)) {
      holdUntil = performance.now() + state.answerWaitMs;
      answeredAt = 0; // a newer edit waits for its own answer
      paintT = null;
    }
  };
  for (const type of ["input", "keydown", "pointerdown", "pointermove"]) {
    document.addEventListener(type, onEdit, true);
  }
  state.answerInputs = (inputs, marks) => {
    answerIds = new Set(inputs);
    answerMarks = new Set(marks);
    state.answerIdCount = answerIds.size;
    hook();
  };
  state.answerIdCount = 0;
  state.holding = () => performance.now() < holdUntil;

  hook();
  state.set("auto");
  window.__eagleFrameCap = state;
})();
