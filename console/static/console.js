// era-teleop console page script: the camera panes, the keyboard rules for sliders and the jog pad.
//
// Loaded once per tab by the bootstrap element of console/page.py, from this console's own
// origin (console/front_door.py serves /era/). It adds what viser's page cannot do:
//  * camera panes over the 3D view: their canvases are handed to a Worker (frames_worker.js)
//    that holds the /era/frames websocket (console/frame_channel.py), decodes and draws, so the
//    panes never wait for viser's message queue or for the 3D view's frames on the main thread;
//  * when the console goes away (its frame channel closes and its front door no longer answers), the
//    banner turns red, "console disconnected: reload when it is back", and a grey veil over the page
//    blocks the controls (the server is gone: only the page can say so); once the console answers
//    again the page reloads by itself, so that everything on it comes from the console now running;
//  * arrow, Home and End keys on a focused slider move the slider only: they do not reach
//    viser's camera controls, which listen on the document;
//  * the Tool tab's jog pad: its keys jog the ghost (a block at the end of this file).
// State for tests and benchmarks: window.eraConsole (stats as the worker last posted them; ask()).
(function () {
  "use strict";
  if (window.eraConsole) return;
  const stats = {};
  const api = { stats, config: null, connected: false, socketsOpened: 0, disconnected: false };
  window.eraConsole = api;

  // -- keyboard: a slider's keys are the slider's ----------------------------------------------
  const SLIDER_KEYS = new Set(["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "Home", "End", "PageUp", "PageDown"]);
  document.body.addEventListener("keydown", (event) => {
    const target = event.target;
    if (SLIDER_KEYS.has(event.key) && target instanceof Element && target.closest('[role="slider"]')) {
      event.stopPropagation(); // bubbling stops at <body>: the document's camera controls never see it
    }
  });

  // -- camera panes ----------------------------------------------------------------------------
  const style = document.createElement("style");
  style.textContent = `
    #era-cameras { position: fixed; left: 12px; bottom: 12px; z-index: 20; display: flex; gap: 8px;
      align-items: flex-end; font: 12px/1.35 ui-monospace, Menlo, Consolas, monospace; color: #e8e8e8; }
    #era-cameras .era-pane { background: rgba(20, 22, 26, 0.88); border: 2px solid #3a3f47; border-radius: 6px;
      padding: 4px; }
    #era-cameras .era-pane.era-stale { border-color: #b3261e; }
    #era-cameras .era-pane.era-off { border-style: dashed; border-color: #5a5f67; color: #a8adb5; }
    #era-cameras canvas { display: block; aspect-ratio: 4 / 3; background: #000; border-radius: 3px;
      width: min(calc((100vw - 480px) / var(--era-panes, 2) - 14px), 440px); }
    #era-cameras .era-pane.era-predicted { border-color: #b07cd8; }
    #era-cameras .era-pane.era-predicted .era-label b { color: #d7b3f5; }
    #era-cameras .era-label { padding: 2px 2px 4px; white-space: nowrap; overflow: hidden; text-overflow: ellipsis;
      max-width: min(calc((100vw - 480px) / var(--era-panes, 2) - 14px), 440px); }
    #era-cameras .era-label b { color: #f3c969; }
    #era-cameras .era-label span { display: block; overflow: hidden; text-overflow: ellipsis; }
    #era-cameras.era-hidden canvas { display: none; }
    #era-cameras button { background: #2b2f36; color: #e8e8e8; border: 1px solid #555; border-radius: 4px;
      font: inherit; padding: 0 5px; cursor: pointer; }
    #era-cameras > button { position: absolute; left: 0; top: -26px; padding: 2px 6px; }
    #era-cameras > button#era-stop { left: 110px; background: #c62828; border-color: #ff8a80; font-weight: 700; }
    #era-cameras > button#era-stop:disabled { background: #4a4d52; border-color: #6a6d72; color: #a0a0a0;
      cursor: not-allowed; }
    #era-cameras button.era-overlay[aria-pressed="true"] { background: #3c6fb0; border-color: #6fa0e0; }
    #era-disconnected { position: fixed; inset: 0; z-index: 10000; background: rgba(60, 60, 60, 0.55);
      cursor: not-allowed; display: flex; align-items: center; justify-content: center; }
    #era-disconnected div { background: #b3261e; color: white; font: 600 18px/1.4 system-ui, sans-serif;
      padding: 16px 24px; border-radius: 8px; max-width: 60vw; text-align: center; }
  `;
  document.head.appendChild(style);

  function buildPanes(cameras) {
    const root = document.createElement("div");
    root.id = "era-cameras";
    root.setAttribute("aria-label", "camera panes");
    root.style.setProperty("--era-panes", String(cameras.length));
    for (const cam of cameras) {
      const pane = document.createElement("div");
      pane.className = cam.predicted ? "era-pane era-predicted" : "era-pane era-stale";
      pane.dataset.camera = cam.name;
      const label = document.createElement("div");
      label.className = "era-label";
      label.innerHTML = `<button class="era-overlay" aria-pressed="true">overlay</button> <b></b> <span>waiting for frames</span>`;
      label.querySelector("b").textContent = cam.label;
      const overlayButton = label.querySelector("button");
      overlayButton.title = "draw the planned cut line, the blanket outline and the cuts so far over this camera's frames";
      overlayButton.addEventListener("click", () => {
        const on = overlayButton.getAttribute("aria-pressed") !== "true";
        overlayButton.setAttribute("aria-pressed", String(on));
        api.worker.postMessage({ type: "overlay-toggle", name: cam.name, on });
      });
      const canvas = document.createElement("canvas");
      canvas.id = `era-cam-${cam.name}`;
      canvas.width = 640;
      canvas.height = 480;
      pane.append(label, canvas);
      root.appendChild(pane);
      stats[cam.name] = {
        label: cam.label, predicted: Boolean(cam.predicted), pane, canvas, text: label.querySelector("span"), drawn: 0,
      };
    }
    // A Stop that stays on screen however the control panel is scrolled: it presses the panel's own
    // Stop button (the same server callback), or, with the panel folded away, the Esc hotkey.
    const stop = document.createElement("button");
    stop.id = "era-stop";
    stop.textContent = "STOP the arm";
    const TITLE = "hold the arm where it is and cancel any task (the control panel's Stop)";
    stop.title = TITLE;
    const panelStop = () => [...document.querySelectorAll("button")].find((b) => b.textContent.trim() === "Stop (Esc)");
    stop.addEventListener("click", () => {
      const own = panelStop();
      if (own) own.click();
      else document.documentElement.dispatchEvent(new KeyboardEvent("keydown", { key: "Escape", code: "Escape", bubbles: true }));
    });
    // Off exactly when the panel's Stop is (a replay: nothing to stop; the banner says why), so it never
    // looks like a Stop that works when it does not.
    setInterval(() => {
      const off = Boolean(panelStop()?.disabled);
      if (stop.disabled === off) return;
      stop.disabled = off;
      stop.title = off ? "the control panel's Stop is off: the banner says why" : TITLE;
    }, 250);
    root.appendChild(stop);
    const toggle = document.createElement("button");
    toggle.textContent = "hide cameras";
    toggle.title = "hide or show the camera panes over the 3D view";
    toggle.addEventListener("click", () => {
      root.classList.toggle("era-hidden");
      toggle.textContent = root.classList.contains("era-hidden") ? "show cameras" : "hide cameras";
    });
    root.appendChild(toggle);
    document.body.appendChild(root);
  }

  function label(name, f) {
    const s = stats[name];
    if (!s) return;
    if (s.note) { s.text.textContent = s.note; return; }
    if (f.sinceS === null) return;
    if (s.predicted) { // rendered on the ground when the ghost, the line or the cuts change: never stale
      const ms = f.renderS ? ` · rendered in ${(1000 * f.renderS).toFixed(0)} ms` : "";
      s.text.textContent = `PREDICTED at the ghost pose · ${f.width}×${f.height}${ms}`;
      return;
    }
    const stale = f.sinceS > 2.0;
    s.pane.classList.toggle("era-stale", stale);
    s.text.textContent = stale
      ? `no frames for ${f.sinceS.toFixed(1)} s`
      : `telemetry, age ${f.age.toFixed(2)} s · ${f.fps.toFixed(1)} fps · ${f.width}×${f.height} · frame ${f.seq}`;
  }

  // -- the console going away ------------------------------------------------------------------
  // The frame channel is the console's own (the same process and front door as viser's socket): when
  // it closes, ask the front door; no answer means the console is gone. Its return is the channel
  // reconnecting (the worker retries every second): then the page reloads, since viser's page, the
  // panes and this script's state would otherwise mix the old console's with the new one's.
  const DISCONNECTED = "console disconnected: reload when it is back";
  const PROBE_TIMEOUT_MS = 1500;

  function consoleAnswers() {
    const abort = new AbortController();
    const timer = setTimeout(() => abort.abort(), PROBE_TIMEOUT_MS);
    return fetch("/era/config.json", { cache: "no-store", signal: abort.signal })
      .then((response) => response.ok)
      .catch(() => false)
      .finally(() => clearTimeout(timer));
  }

  function showDisconnected() {
    if (api.disconnected) return;
    api.disconnected = true;
    api.disconnectedAt = Date.now();
    const banner = document.getElementById("era-banner");
    if (banner) {
      banner.dataset.state = "disconnected";
      banner.style.background = "#b3261e";
      banner.textContent = DISCONNECTED;
    }
    const veil = document.createElement("div");
    veil.id = "era-disconnected";
    veil.setAttribute("role", "alert");
    veil.innerHTML = "<div></div>";
    veil.firstChild.textContent = `${DISCONNECTED} (the page reloads by itself when the console answers again)`;
    for (const type of ["keydown", "keyup"]) { // no key reaches viser's hotkeys or camera either
      window.addEventListener(type, blockKeys, true);
    }
    document.body.appendChild(veil);
  }

  function blockKeys(event) {
    if (api.disconnected) { event.stopPropagation(); event.preventDefault(); }
  }

  function onLink(connected) {
    api.connected = connected;
    if (connected) {
      api.socketsOpened += 1;
      if (api.disconnected) location.reload(); // the console is back: start afresh from it
      return;
    }
    consoleAnswers().then((answers) => { if (!answers && !api.connected) showDisconnected(); });
  }

  // The worker owns the panes' canvases and the frame channel; it posts figures every 250 ms.
  let nextId = 0;
  const replies = new Map();
  api.ask = (type, args = {}) => new Promise((resolve) => { // "pixels", "sample", "take", "probe": frames_worker.js
    const id = nextId++;
    replies.set(id, resolve);
    api.worker.postMessage({ ...args, type, id });
  });

  function start(config) {
    buildPanes(config.cameras);
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const worker = new Worker("/era/frames_worker.js");
    api.worker = worker;
    worker.onmessage = (event) => {
      const m = event.data;
      if (m.type === "figures") {
        for (const [name, f] of Object.entries(m.figures)) {
          Object.assign(stats[name], f);
          label(name, f);
        }
      } else if (m.type === "notes") {
        for (const [name, text] of Object.entries(m.notes)) {
          if (!stats[name]) continue;
          const s = stats[name];
          const blank = (m.blank || []).includes(name);
          s.note = text;
          s.pane.classList.toggle("era-off", blank);
          if (blank) s.pane.classList.remove("era-stale"); // not a fault: the camera is not on the arm
          if (text) s.text.textContent = text;
          else if (s.blank) s.text.textContent = "waiting for frames"; // back on the arm: none drawn yet
          s.blank = blank;
        }
      } else if (m.type === "link") {
        onLink(m.connected);
      } else if (m.type === "reply") {
        replies.get(m.id)(m.value);
        replies.delete(m.id);
      }
    };
    const panes = config.cameras.map((cam) => ({ name: cam.name, canvas: stats[cam.name].canvas.transferControlToOffscreen() }));
    worker.postMessage(
      { type: "start", url: `${scheme}://${location.host}${config.frames}`, panes },
      panes.map((p) => p.canvas),
    );
  }

  fetch("/era/config.json", { cache: "no-store" })
    .then((response) => response.json())
    .then((config) => {
      api.config = config;
      start(config);
    })
    .catch((error) => console.error("era console: no config", error));
})();

// viser's "Software WebGL rendering detected" notice (its BrowserWarning; viser has no option for it)
// gets a "Don't show again": remembered in this browser's localStorage, it is closed at once on later
// loads. Self-contained (the plots helper's block, issue 21 item 9).
(() => {
  const KEY = "era.softwareWebglNotice";
  const TITLE = "Software WebGL rendering detected";
  const handle = (root) => {
    const title = root.querySelector(".mantine-Notification-title");
    if (!title || title.textContent.trim() !== TITLE || root.dataset.eraHandled) return;
    root.dataset.eraHandled = "1";
    const close = () => root.querySelector(".mantine-Notification-closeButton")?.click();
    if (localStorage.getItem(KEY) === "dismissed") {
      close();
      window.eraSoftwareWebglNoticeClosed = true; // for tests: it came and was closed
      return;
    }
    const button = document.createElement("button");
    button.id = "era-webgl-dismiss";
    button.textContent = "Don't show again";
    button.style.cssText = "margin-top:6px;font-size:12px;padding:2px 8px;cursor:pointer;border-radius:4px;" +
      "border:1px solid #888;background:transparent;color:inherit";
    button.onclick = () => { localStorage.setItem(KEY, "dismissed"); close(); };
    (root.querySelector(".mantine-Notification-description") || root).appendChild(button);
  };
  const scan = () => document.querySelectorAll(".mantine-Notification-root").forEach(handle);
  new MutationObserver(scan).observe(document.body, { childList: true, subtree: true });
  scan();
})();

// This tab's WebGL renderer, told to the console with the tab's viser client id (the hidden #era-tab
// element the console gives each tab: console/tab_cost.py), so that a tab rendering in software gets a
// cheaper 3D view and a tab with a GPU keeps the full one. Again after a reconnection (a new client id).
// `?full3d` in the page's URL keeps the full view. The answer is kept as `window.eraTabGl`.
(() => {
  const renderer = (() => {
    try {
      const gl = document.createElement("canvas").getContext("webgl2") ||
        document.createElement("canvas").getContext("webgl");
      if (!gl) return "no WebGL";
      const info = gl.getExtension("WEBGL_debug_renderer_info");
      const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
      gl.getExtension("WEBGL_lose_context")?.loseContext();
      return name;
    } catch (error) {
      return "unknown";
    }
  })();
  const full = new URLSearchParams(window.location.search).has("full3d") ? "&full3d=1" : "";
  let reported = null;
  const report = () => {
    const tab = document.getElementById("era-tab");
    if (!tab || tab.dataset.client === reported) return;
    reported = tab.dataset.client;
    const url = `/era/tab-gl?client=${encodeURIComponent(reported)}&renderer=${encodeURIComponent(renderer)}${full}`;
    fetch(url, { cache: "no-store" })
      .then((response) => response.json())
      .then((answer) => { window.eraTabGl = answer; })
      .catch((error) => console.error("era console: tab renderer not reported", error));
  };
  new MutationObserver(report).observe(document.body, { childList: true, subtree: true });
  report();
})();

// The Tool tab's jog pad (#era-jogpad, console/panels/tool.py): while it has focus, its keys jog the
// ghost and none reaches viser's camera controls (they listen on the document: the keys stop at
// <body>). Arrows and PageUp/PageDown move along x, y and z of the chosen jog frame, with Shift they
// turn about them; 1, 2 and 3 pick the step. Esc still stops the arm and Tab still moves the focus.
// Each key is one request to /era/jog with this tab's viser client id; the answer is window.eraJog.
(() => {
  const AXES = { ArrowLeft: ["-", "x"], ArrowRight: ["+", "x"], ArrowDown: ["-", "y"], ArrowUp: ["+", "y"],
    PageDown: ["-", "z"], PageUp: ["+", "z"] };
  const send = (query) => {
    const tab = document.getElementById("era-tab");
    if (!tab) return;
    fetch(`/era/jog?client=${encodeURIComponent(tab.dataset.client)}&${query}`, { cache: "no-store" })
      .then((response) => response.json())
      .then((answer) => { window.eraJog = answer; })
      .catch((error) => console.error("era console: jog not sent", error));
  };
  const onKey = (event) => {
    const target = event.target;
    if (!(target instanceof Element) || !target.closest("#era-jogpad")) return;
    if (event.key === "Escape" || event.key === "Tab") return;
    event.stopPropagation();
    if (event.type !== "keydown") return;
    const axis = AXES[event.key];
    if (axis) {
      event.preventDefault(); // no scrolling of the panel either
      send(`move=${encodeURIComponent(axis[0] + (event.shiftKey ? "r" : "") + axis[1])}`);
    } else if (["1", "2", "3"].includes(event.key)) {
      send(`step=${Number(event.key) - 1}`);
    }
  };
  document.body.addEventListener("keydown", onKey);
  document.body.addEventListener("keyup", onKey);
})();
