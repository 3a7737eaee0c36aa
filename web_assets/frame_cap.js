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
//   `answerInputs`. Where the tab names the elements of the answer's details too (the metrics,
//   the pole chart: sent once the page has painted the answer), frames wait for those as well,
//   at most state.detailsWaitMs (150 ms) more. The server sends no poses meanwhile
//   (tab.SCENE_HOLD_S), so the frames held would have shown an unchanged scene. Together:
//   p95 128 -> 76 ms while the scene animates.
//
// Render on change (while the cap is on): viser's scheduler keeps rendering for 250 ms after each
// request, for the asynchronous tails of a scene change (a texture upload, a mesh loaded). A pose
// update has none: poses arriving at 14/s then cost 28 software renders a second, half of them of
// an unchanged scene, each holding the page's main thread 20-30 ms while the canvas is read back.
// Here three.js draws a frame only when something asked for one since the last drawn frame (a
// message batch of the scene, an asset loaded: viser's requestRender), the camera or the canvas
// size changed, the user is using the 3D view (pointer, wheel or keys on it, then for 500 ms), a
// batch brought anything but poses (the 250 ms tail as viser has it), or 1 s passed. An undrawn
// frame leaves the canvas showing the last drawn one. state.skipped counts the frames not drawn.
//
// Typing into a tuning field pauses the 3D view too (frames run, three.js draws none), for 1 s after
// each keystroke (state.typingPauseMs): the Enter then finds no software frame under way (a user
// typing is looking at the field).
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
  let detailMarks = new Set(); // elements the answer's details update, sent once it is painted (metrics, poles)
  let stage = 0; // what a hold waits for: 0 the answer, 1 its details
  state.detailsWaitMs = 150; // the longest a hold waits for the details, from the answer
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
  // A message that only moves a scene node: its frame has no asynchronous tail.
  const isPose = (msg) => msg.type === "SetOrientationMessage" || msg.type === "SetPositionMessage";
  let draining = false;
  const hook = () => {
    const m = window.__viserMutable;
    if (!m || !Array.isArray(m.messageQueue)) return;
    if (typeof m.drainMessageQueue === "function" && !m.drainMessageQueue.__eagle) {
      const drain = m.drainMessageQueue;
      const wrapped = () => {
        let answered = false;
        if (performance.now() < holdUntil) {
          const has = (marks) => m.messageQueue.some((msg) => msg.type === "GuiUpdateMessage" && marks.has(msg.uuid));
          if (stage === 0 && has(answerMarks)) {
            if (detailMarks.size > 0 && answerUuid !== null && has(new Set([answerUuid])) && !has(detailMarks)) {
              // A numbered answer alone (the Tune tab's design; the details follow it): frames keep
              // waiting for its details (the server sends them once this page has painted the
              // answer), which a 3D frame would otherwise delay.
              stage = 1;
              holdUntil = Math.max(holdUntil, performance.now() + state.detailsWaitMs);
            } else answered = true;
          } else if (stage === 1 && has(detailMarks)) answered = true;
        }
        if (paceUuid !== null) notePace(m.messageQueue);
        if (poseName !== null) notePoses(m.messageQueue);
        noteScene(m.messageQueue);
        if (answerUuid !== null) noteAnswer(m.messageQueue);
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
        renderAsked = true;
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
    hookRender(m);
  };

  // -- render on change -----------------------------------------------------------------------
  let renderAsked = true; // something asked for a frame since the last drawn one
  let tailUntil = 0; // performance.now() until which every frame is drawn (a change with a tail)
  let drawnAt = -Infinity;
  let drawnView = null; // the camera and canvas size of the last drawn frame
  state.onDemand = true;
  state.skipped = 0;
  state.drawn = 0;
  const noteScene = (queue) => {
    for (const msg of queue) {
      if (!isGuiUpdate(msg) && !isPose(msg)) { tailUntil = performance.now() + 250; return; }
    }
  };
  const viewOf = (camera, gl) => {
    const c = gl.domElement;
    return [c.width, c.height, ...camera.position.toArray(), ...camera.quaternion.toArray(), ...camera.projectionMatrix.elements];
  };
  const sameView = (a, b) => a !== null && a.length === b.length && a.every((v, i) => v === b[i]);
  // The three.js renderer, from react-three-fiber's store on viser's scene (viser 1.1's viewer state).
  const hookRender = (m) => {
    const root = m.scene && m.scene.__r3f && m.scene.__r3f.root;
    const gl = root && typeof root.getState === "function" ? root.getState().gl : null;
    if (!gl || typeof gl.render !== "function" || gl.render.__eagle) return;
    const render = gl.render.bind(gl);
    const wrapped = (scene, camera) => {
      const now = performance.now();
      const view = viewOf(camera, gl);
      // Off without the cap (viser as it is), and for viser's own captures (get_render).
      const draw = !state.onDemand || gapMs <= 0 || m.getRenderRequestState !== "ready" || renderAsked
        || now < tailUntil || now - drawnAt > 1000 || !sameView(drawnView, view);
      if (!draw) { state.skipped++; return; }
      if (gapMs > 0 && now < typingUntil && m.getRenderRequestState === "ready") { state.typingHeld++; return; }
      renderAsked = false;
      drawnAt = now;
      drawnView = view;
      state.drawn++;
      render(scene, camera);
    };
    wrapped.__eagle = true;
    gl.render = wrapped;
  };
  // The user using the 3D view (orbiting, dragging the gizmo, moving with the keys): every frame
  // is drawn meanwhile and for 500 ms after, whatever the controls ask for or not.
  const onView = (event) => {
    const m = window.__viserMutable;
    const canvas = m && m.canvas;
    if (!canvas) return;
    const inView = event.target === canvas || (event.target instanceof Node && canvas.parentElement && canvas.parentElement.contains(event.target));
    if (inView || (event.type.startsWith("key") && document.activeElement === document.body)) tailUntil = Math.max(tailUntil, performance.now() + 500);
  };
  for (const type of ["pointerdown", "pointermove", "pointerup", "wheel", "keydown", "keyup"]) {
    window.addEventListener(type, onView, { capture: true, passive: true });
  }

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

  // -- the answer's paint, acknowledged ---------------------------------------------------------
  // The server numbers each answer to an edit (a hidden control's value in the answer's batch);
  // once a browser frame has run after the batch was applied (it has painted it), the number goes
  // back as "painted:N", and the server sends that design's details then (app/tab.py) rather than
  // after a fixed delay: no sooner than the page can take them, no later than it is free.
  let answerUuid = null;
  let answerSeen = 0;
  let answerAcked = 0;
  let answerScheduled = false;
  const sendAnswer = () => {
    answerScheduled = false;
    const m = window.__viserMutable;
    if (answerSeen > answerAcked && m && typeof m.sendMessage === "function") {
      answerAcked = answerSeen;
      m.sendMessage({ type: "GuiUpdateMessage", uuid: answerUuid, updates: { value: `painted:${answerSeen}` } });
    }
  };
  const noteAnswer = (queue) => {
    for (const msg of queue) {
      if (msg.type === "GuiUpdateMessage" && msg.uuid === answerUuid && msg.updates && msg.updates.value !== undefined) {
        const n = parseInt(msg.updates.value, 10);
        if (n > answerSeen) answerSeen = n;
      }
    }
    if (answerSeen > answerAcked && !answerScheduled) {
      answerScheduled = true;
      raf(() => setTimeout(sendAnswer, 0));
    }
  };
  state.answerAck = (uuid) => { answerUuid = uuid; hook(); };
  state.answers = () => ({ seen: answerSeen, acked: answerAcked });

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
      stage = 0;
      typingUntil = 0; // the commit's hold decides from here
    }
  };
  // Typing into a tuning field (not an edit yet: the server hears of it on Enter, Tab or a click
  // away, app/typed.py) pauses the 3D drawing (hookRender) until state.typingPauseMs after the
  // last keystroke, or until the field loses focus or its value is committed:
  // a software frame that starts just before the Enter delays its answer by up to a frame's
  // cost, and the view is paused 0.3 s after the commit anyway (tab.SCENE_HOLD_S). typed_fields.js
  // keeps keystrokes (keydown, input) from the page; beforeinput reaches this listener.
  let typingUntil = 0;
  state.typingPauseMs = 1000;
  state.typingHeld = 0;
  window.addEventListener("beforeinput", (event) => {
    if (gapMs <= 0 || answerIds.size === 0 || !state.hooked) return;
    if (isAnswerInput(event.target)) typingUntil = performance.now() + state.typingPauseMs;
  }, true);
  window.addEventListener("focusout", () => { typingUntil = 0; }, true);
  for (const type of ["input", "keydown", "pointerdown", "pointermove"]) {
    document.addEventListener(type, onEdit, true);
  }
  state.answerInputs = (inputs, marks, details) => {
    answerIds = new Set(inputs);
    answerMarks = new Set(marks);
    detailMarks = new Set(details || []);
    state.answerIdCount = answerIds.size;
    hook();
  };
  state.answerIdCount = 0;
  state.holding = () => performance.now() < holdUntil;

  hook();
  state.set("auto");
  window.__eagleFrameCap = state;
})();
