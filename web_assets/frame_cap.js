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
//
// And one for a page that cannot keep up (eagle_tuner/app/pacing.py): the server sends its
// streamed updates (poses, live charts) with a token behind them, the value of a hidden control;
// when viser applies a queue holding a token, the next browser frame acknowledges it (the token
// sent back to that control as "ack:N"). The server sends no more while two tokens are unacknowledged, so
// a busy page gets fewer updates instead of a backlog that every click would wait behind.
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
        if (paceUuid !== null) notePace(m.messageQueue);
        if (poseName !== null) notePoses(m.messageQueue);
        drain();
        // The answer's React commit runs in this task's microtasks: frames may go on after it.
        if (answered) answeredAt = performance.now();
        if (paceSeen > paceAcked && !paceScheduled) {
          // Acknowledged from the next browser frame on: the update has then been painted, and a
          // page whose main thread is busy acknowledges late, which is what paces the server.
          paceScheduled = true;
          raf(() => setTimeout(sendPace, 0));
        }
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

  // -- pacing (app/pacing.py) -------------------------------------------------------------------
  let paceUuid = null; // the hidden control that carries the server's tokens
  let paceSeen = 0; // the newest token applied
  let paceAcked = 0; // the newest token acknowledged
  let paceScheduled = false;
  let paceBacklog = 0; // the most tokens one drain applied: the paced batches the page had waiting
  const notePace = (queue) => {
    let tokens = 0;
    for (const msg of queue) {
      if (msg.type === "GuiUpdateMessage" && msg.uuid === paceUuid && msg.updates) {
        const n = parseInt(msg.updates.value, 10);
        if (n > paceSeen) paceSeen = n;
        if (n > 0) tokens++;
      }
    }
    if (tokens > paceBacklog) paceBacklog = tokens;
  };
  // For the tests: the most orientations of one scene node a drain applied (poses the page had
  // waiting), counted with or without pacing.
  let poseName = null;
  let poseBacklog = 0;
  const notePoses = (queue) => {
    let n = 0;
    for (const msg of queue) if (msg.name === poseName && msg.type === "SetOrientationMessage") n++;
    if (n > poseBacklog) poseBacklog = n;
  };
  state.watchPoses = (name) => { poseName = name; poseBacklog = 0; hook(); };
  state.poseBacklog = () => poseBacklog;
  const sendValue = (value, tries) => {
    const m = window.__viserMutable;
    if (m && typeof m.sendMessage === "function") {
      // "ack:N", not "N": viser runs no callback for a value equal to the control's current one,
      // which the server's own token N is.
      m.sendMessage({ type: "GuiUpdateMessage", uuid: paceUuid, updates: { value: `ack:${value}` } });
      return true;
    }
    if (tries > 0) setTimeout(() => sendValue(value, tries - 1), 100);
    return false;
  };
  const sendPace = () => {
    paceScheduled = false;
    if (paceSeen > paceAcked && sendValue(paceSeen, 0)) paceAcked = paceSeen;
  };
  state.pace = (uuid) => {
    paceUuid = uuid;
    hook();
    sendValue(0, 100); // hello: this page acknowledges from now on
  };
  state.paced = () => ({ seen: paceSeen, acked: paceAcked, backlog: paceBacklog });
  state.resetBacklog = () => { paceBacklog = 0; };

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
