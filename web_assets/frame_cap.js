// eagle_tuner's 3D frame cap (eagle_tuner/app/frame_cap.py sends this file to each page).
//
// Why: viser renders on demand, but every pose update keeps its canvas rendering continuously
// for 250 ms, so a scene animating at 30 Hz renders as fast as the browser can. With a GPU a
// frame costs ~1 ms and that is fine. Without one (a VM, a remote desktop, headless Chromium
// with SwiftShader) a frame costs 20-40 ms of CPU and continuous rendering starves everything
// else on the machine: the tuning panel then answers a slider in ~150 ms instead of ~60 ms
// (benchmarks/bench_app.py). The cap spaces animation frames at least 1000/cap ms apart:
// requestAnimationFrame callbacks of a too-early frame are handed to the next one, nothing is
// dropped. "auto" acts only when the WebGL renderer is a software one: 30 fps, and half the
// pixels (viser's own "fixed DPR" dev setting, unless the user set one), which halves the
// cost of a software frame again.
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

  const state = { mode: "auto", fps: 0, renderer, software, deferred: 0, dpr: null };
  let gapMs = 0;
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
      if (gapMs > 0 && t !== frameT && t - frameT < gapMs - 2 && !document.hidden) {
        state.deferred++;
        pending.set(id, raf(tick));
        return;
      }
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
  state.set("auto");
  window.__eagleFrameCap = state;
})();
