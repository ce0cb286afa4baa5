// era-teleop console page script: the camera panes and the keyboard rule for sliders.
//
// Loaded once per tab by the bootstrap element of console/page.py, from this console's own
// origin (console/front_door.py serves /era/). It adds what viser's page cannot do:
//  * camera panes over the 3D view, fed by the /era/frames websocket (console/frame_channel.py),
//    decoded off the main thread (createImageBitmap) and drawn into canvases, so they never wait
//    for viser's message queue or the 3D view's frames;
//  * arrow, Home and End keys on a focused slider move the slider only: they do not reach
//    viser's camera controls, which listen on the document.
// State for tests and benchmarks: window.eraConsole.
(function () {
  "use strict";
  if (window.eraConsole) return;
  const stats = {};
  const api = { stats, config: null, connected: false, socketsOpened: 0 };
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
    #era-cameras canvas { display: block; width: min(31vw, 440px); aspect-ratio: 4 / 3; background: #000;
      border-radius: 3px; }
    #era-cameras .era-label { padding: 2px 2px 4px; white-space: nowrap; overflow: hidden; text-overflow: ellipsis;
      max-width: min(31vw, 440px); }
    #era-cameras .era-label b { color: #f3c969; }
    #era-cameras.era-hidden canvas { display: none; }
    #era-cameras button { background: #2b2f36; color: #e8e8e8; border: 1px solid #555; border-radius: 4px;
      font: inherit; padding: 2px 6px; cursor: pointer; align-self: flex-start; }
  `;
  document.head.appendChild(style);

  function buildPanes(cameras) {
    const root = document.createElement("div");
    root.id = "era-cameras";
    root.setAttribute("aria-label", "camera panes");
    for (const cam of cameras) {
      const pane = document.createElement("div");
      pane.className = "era-pane era-stale";
      pane.dataset.camera = cam.name;
      const label = document.createElement("div");
      label.className = "era-label";
      label.innerHTML = `<b></b> <span>waiting for frames</span>`;
      label.querySelector("b").textContent = cam.label;
      const canvas = document.createElement("canvas");
      canvas.id = `era-cam-${cam.name}`;
      canvas.width = 640;
      canvas.height = 480;
      canvas.dataset.seq = "";
      pane.append(label, canvas);
      root.appendChild(pane);
      stats[cam.name] = {
        label: cam.label, received: 0, drawn: 0, unchanged: 0, seq: null, drawnSeq: null,
        arrivals: [], lastArrival: null, ageAtArrival: null, decoding: false, pending: null,
        pane, canvas, text: label.querySelector("span"),
      };
    }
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

  function draw(s, bitmap, header) {
    const seq = header.seq;
    if (s.drawnSeq === null || seq > s.drawnSeq || seq < s.drawnSeq - 1000) {
      if (s.canvas.width !== bitmap.width) s.canvas.width = bitmap.width;
      if (s.canvas.height !== bitmap.height) s.canvas.height = bitmap.height;
      s.canvas.getContext("2d").drawImage(bitmap, 0, 0);
      s.drawnSeq = seq;
      s.drawn += 1;
      s.canvas.dataset.seq = String(seq);
    }
    bitmap.close();
  }

  function decode(s, header, jpeg) {
    if (s.decoding) { s.pending = [header, jpeg]; return; } // keep only the newest behind the one in flight
    s.decoding = true;
    createImageBitmap(new Blob([jpeg], { type: "image/jpeg" }))
      .then((bitmap) => draw(s, bitmap, header))
      .catch(() => {})
      .finally(() => {
        s.decoding = false;
        if (s.pending) { const [h, j] = s.pending; s.pending = null; decode(s, h, j); }
      });
  }

  function onMessage(data) {
    const view = new DataView(data);
    const length = view.getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(data, 4, length)));
    const s = stats[header.camera];
    if (!s) return;
    const now = performance.now();
    s.received += 1;
    s.seq = header.seq;
    s.lastArrival = now;
    s.ageAtArrival = header.age_s;
    s.header = header;
    s.arrivals.push(now);
    while (s.arrivals.length && now - s.arrivals[0] > 2000) s.arrivals.shift();
    const jpeg = new Uint8Array(data, 4 + length);
    if (header.unchanged || jpeg.length === 0) { s.unchanged += 1; return; }
    decode(s, header, jpeg);
  }

  function label(s) {
    if (s.lastArrival === null) return;
    const now = performance.now();
    const since = (now - s.lastArrival) / 1000;
    const age = s.ageAtArrival + since;
    const n = s.arrivals.length;
    const fps = n >= 2 ? (n - 1) / ((s.arrivals[n - 1] - s.arrivals[0]) / 1000) : 0;
    const stale = since > 2.0;
    s.pane.classList.toggle("era-stale", stale);
    const h = s.header;
    s.text.textContent = stale
      ? `no frames for ${since.toFixed(1)} s`
      : `age ${age.toFixed(2)} s · ${fps.toFixed(1)} fps · ${h.width}×${h.height} · frame ${h.seq}`;
  }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${scheme}://${location.host}/era/frames`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { api.connected = true; api.socketsOpened += 1; };
    ws.onmessage = (event) => onMessage(event.data);
    ws.onclose = () => { api.connected = false; setTimeout(connect, 1000); };
  }

  fetch("/era/config.json", { cache: "no-store" })
    .then((response) => response.json())
    .then((config) => {
      api.config = config;
      buildPanes(config.cameras);
      connect();
      setInterval(() => Object.values(stats).forEach(label), 250);
    })
    .catch((error) => console.error("era console: no config", error));
})();
