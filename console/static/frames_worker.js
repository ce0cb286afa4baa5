// era-teleop camera panes, off the page's main thread (a dedicated Worker started by console.js).
//
// Software WebGL keeps the page's main thread busy for hundreds of milliseconds per 3D frame, and
// anything there (message handlers, image decodes, canvas draws) waits for it. So the panes live
// here: this worker holds the /era/frames websocket (console/frame_channel.py: one message per
// frame, acknowledged at once so the console never queues more than a few), decodes each JPEG with
// createImageBitmap and draws it into the pane's OffscreenCanvas, which the browser composites
// without the main thread. console.js gets the figures for the labels (posted every 250 ms) and
// can ask for a pixel check ("pixels") or a pixel-change record ("sample"/"take") for tests and
// benchmarks.
"use strict";

const panes = {}; // camera name -> state
let overlay = null; // what to draw over the frames (world frame, m): console/frame_channel.py set_overlay

function connect(url) {
  const ws = new WebSocket(url);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => postMessage({ type: "link", connected: true });
  ws.onmessage = (event) => {
    ws.send("ack");
    if (typeof event.data === "string") onText(JSON.parse(event.data));
    else onFrame(event.data);
  };
  ws.onclose = () => {
    postMessage({ type: "link", connected: false });
    setTimeout(() => connect(url), 1000);
  };
}

function onText(message) {
  if (message.type === "notes") {
    const blank = message.blank || [];
    for (const [name, p] of Object.entries(panes)) {
      const was = p.blank;
      p.blank = blank.includes(name);
      if (p.blank && !was) clear(p); // a tool's camera whose tool is not in hand: no old image, no figures
    }
    postMessage({ type: "notes", notes: message.notes, blank });
    return;
  }
  if (message.type !== "overlay") return;
  overlay = message;
  for (const p of Object.values(panes)) repaint(p);
}

function onFrame(data) {
  const length = new DataView(data).getUint32(0);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(data, 4, length)));
  const p = panes[header.camera];
  if (!p || p.blank) return;
  const now = performance.now();
  p.received += 1;
  if (header.unchanged) p.unchanged += 1;
  p.header = header;
  p.arrivalMs = now;
  p.arrivals.push(now);
  while (p.arrivals.length && now - p.arrivals[0] > 2000) p.arrivals.shift();
  const jpeg = new Uint8Array(data, 4 + length);
  if (jpeg.length === 0) return; // unchanged, and this page has the image: age and rate only
  header.pageArrival = performance.timeOrigin + now;
  decode(p, header, jpeg);
}

function clear(p) {
  if (p.bitmap) p.bitmap.close();
  p.bitmap = null;
  p.bitmapHeader = null;
  p.header = null;
  p.arrivalMs = null;
  p.arrivals = [];
  p.pending = null;
  p.context.clearRect(0, 0, p.canvas.width, p.canvas.height);
}

function decode(p, header, jpeg) {
  if (p.decoding) { p.pending = [header, jpeg]; return; } // only the newest waits behind the one in flight
  p.decoding = true;
  createImageBitmap(new Blob([jpeg], { type: "image/jpeg" }))
    .then((bitmap) => draw(p, bitmap, header))
    .catch(() => { p.failed += 1; })
    .finally(() => {
      p.decoding = false;
      if (p.pending) { const [h, j] = p.pending; p.pending = null; decode(p, h, j); }
    });
}

function draw(p, bitmap, header) {
  const seq = header.seq;
  if (p.blank) { bitmap.close(); return; } // blanked while it decoded
  if (p.drawnSeq === null || seq > p.drawnSeq || seq < p.drawnSeq - 1000) { // (a restarted sim counts from 0)
    if (p.canvas.width !== bitmap.width) p.canvas.width = bitmap.width;
    if (p.canvas.height !== bitmap.height) p.canvas.height = bitmap.height;
    if (p.bitmap) p.bitmap.close();
    p.bitmap = bitmap;
    p.bitmapHeader = header;
    repaint(p);
    p.drawnSeq = seq;
    p.drawn += 1;
    p.timing.push([header.received_s * 1000, header.pageArrival, performance.timeOrigin + performance.now()]);
    if (p.timing.length > 200) p.timing.shift();
  } else {
    bitmap.close();
  }
}

// -- overlay: the planned line, the blanket outline and the cuts, projected with the frame's own
// camera pose (attachment position, wxyz: MuJoCo's camera frame, looking along -z, y up; fovy_deg)
function project(h, point) {
  const [w, x, y, z] = h.wxyz;
  const d = [point[0] - h.position[0], point[1] - h.position[1], point[2] - h.position[2]];
  // camera-frame coordinates: R^T d, R the rotation of the unit quaternion (w, x, y, z)
  const r = [
    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ];
  const c = [0, 1, 2].map((i) => r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2]);
  if (c[2] > -1e-3) return null; // behind the camera
  const f = h.height / 2 / Math.tan((h.fovy_deg * Math.PI) / 360);
  return [h.width / 2 + (f * c[0]) / -c[2], h.height / 2 - (f * c[1]) / -c[2]];
}

function polyline(ctx, h, points, closed) {
  ctx.beginPath();
  let pen = false;
  for (const point of closed ? [...points, points[0]] : points) {
    const xy = project(h, point);
    if (xy === null) { pen = false; continue; }
    if (pen) ctx.lineTo(xy[0], xy[1]); else ctx.moveTo(xy[0], xy[1]);
    pen = true;
  }
  ctx.stroke();
}

function repaint(p) {
  if (!p.bitmap) return;
  const ctx = p.context;
  ctx.drawImage(p.bitmap, 0, 0);
  const h = p.bitmapHeader;
  if (!p.overlayOn || !overlay || !h.position || !h.wxyz || !h.fovy_deg) return;
  ctx.lineWidth = 2;
  ctx.setLineDash([6, 4]);
  ctx.strokeStyle = "rgba(240, 240, 240, 0.8)";
  polyline(ctx, h, overlay.outline, true);
  ctx.setLineDash([]);
  ctx.strokeStyle = "rgba(60, 160, 255, 0.95)";
  for (const cut of overlay.cuts) polyline(ctx, h, cut, false);
  ctx.lineWidth = 3;
  ctx.strokeStyle = `rgb(${overlay.line_rgb.join(",")})`;
  polyline(ctx, h, overlay.line, false);
}

function figures() {
  const out = {};
  const now = performance.now();
  for (const [name, p] of Object.entries(panes)) {
    const n = p.arrivals.length;
    out[name] = {
      received: p.received, drawn: p.drawn, unchanged: p.unchanged, failed: p.failed, drawnSeq: p.drawnSeq,
      width: p.canvas.width, height: p.canvas.height,
      fps: n >= 2 ? (n - 1) / ((p.arrivals[n - 1] - p.arrivals[0]) / 1000) : 0,
      sinceS: p.arrivalMs === null ? null : (now - p.arrivalMs) / 1000,
      age: p.header ? p.header.age_s + (now - p.arrivalMs) / 1000 : null,
      seq: p.header ? p.header.seq : null,
      timing: p.timing.slice(-50),
      renderS: p.header ? p.header.render_s : null,
    };
  }
  return out;
}

// Pixel checks, for tests and benchmarks: what each pane's canvas holds.
const small = new OffscreenCanvas(16, 12);
const smallContext = small.getContext("2d", { willReadFrequently: true });
let sampler = null;
let samples = [];

function signature(p) {
  smallContext.drawImage(p.canvas, 0, 0, 16, 12);
  const px = smallContext.getImageData(0, 0, 16, 12).data;
  let hash = 2166136261;
  let light = 0;
  for (let i = 0; i < px.length; i++) {
    hash = Math.imul(hash ^ px[i], 16777619);
    if (i % 4 !== 3) light = Math.max(light, px[i]);
  }
  return [hash, light];
}

onmessage = (event) => {
  const m = event.data;
  if (m.type === "start") {
    for (const { name, canvas } of m.panes) {
      panes[name] = {
        canvas, context: canvas.getContext("2d", { willReadFrequently: true }),
        received: 0, drawn: 0, unchanged: 0, failed: 0, drawnSeq: null, header: null, arrivalMs: null,
        arrivals: [], timing: [], decoding: false, pending: null, bitmap: null, bitmapHeader: null, overlayOn: true,
        blank: false,
      };
    }
    connect(m.url);
    setInterval(() => postMessage({ type: "figures", figures: figures() }), 250);
  } else if (m.type === "overlay-toggle") {
    const p = panes[m.name];
    p.overlayOn = m.on;
    repaint(p);
  } else if (m.type === "probe") { // the RGBA of one pixel of a pane, and the projection of a point there
    const p = panes[m.name];
    const px = p.context.getImageData(m.x, m.y, 1, 1).data;
    const xy = m.point && p.bitmapHeader ? project(p.bitmapHeader, m.point) : null;
    postMessage({ type: "reply", id: m.id, value: { rgba: [...px], projected: xy } });
  } else if (m.type === "pixels") {
    const out = {};
    for (const [name, p] of Object.entries(panes)) {
      const [, light] = signature(p);
      out[name] = { seq: p.drawnSeq, width: p.canvas.width, height: p.canvas.height, light };
    }
    postMessage({ type: "reply", id: m.id, value: out });
  } else if (m.type === "sample") {
    // Every 4 ms: a pane whose pixels changed shows a new frame (page wall ms, its seq).
    const last = {};
    samples = [];
    clearInterval(sampler);
    sampler = setInterval(() => {
      for (const [name, p] of Object.entries(panes)) {
        const [hash] = signature(p);
        if (last[name] !== hash) {
          last[name] = hash;
          samples.push([name, p.drawnSeq, performance.timeOrigin + performance.now()]);
        }
      }
    }, 4);
    postMessage({ type: "reply", id: m.id, value: true });
  } else if (m.type === "take") {
    postMessage({ type: "reply", id: m.id, value: samples });
    samples = [];
  }
};
