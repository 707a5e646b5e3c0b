// The sortfirst viewer page: it shows the frames the server renders and turns mouse input into
// cameras (VTK's conventions: orbit is azimuth about the view up and elevation about the right
// axis, through the focal point; the wheel dollies; pan moves position and focal point along
// the image plane). While input goes on it asks for interactive frames; 150 ms after input
// stops it asks for the full-size still.
"use strict";
(() => {
  const token = new URLSearchParams(location.search).get("token") || "";
  const view = document.getElementById("view");
  const overlay = document.getElementById("overlay");
  const ctx = view.getContext("2d");
  const octx = overlay.getContext("2d");
  const $ = (id) => document.getElementById(id);
  const state = {
    camera: null, defaultCamera: null, presets: [], tf: { preset: "grey-ramp" }, presetObject: null,
    shade: false, shadows: false, balance: "", partition: false, seq: 0, interacting: false, stillTimer: 0, inFlight: false,
    queued: false, crop: [[0, 0, 0], [1, 1, 1]], clip: null, lastStill: null, lastUnits: [], lastSize: [1, 1], histogram: null, window: null,
  };
  // The page's state for tests: frames drawn, the last one, the camera, and whether the view
  // has settled (the still of the newest request drawn, nothing pending).
  const viewer = {
    frames: 0, last: null, camera: null, stills: 0, errors: [], latencies: [], sentAt: {}, seq: 0,
    settled: () => !state.inFlight && !state.queued && !!viewer.last && viewer.last.quality === "still" && viewer.last.seq === state.seq,
  };
  window.sortfirstViewer = viewer;

  // ---- vectors
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => mul(a, 1 / Math.hypot(a[0], a[1], a[2]));
  // Rodrigues: v rotated by deg about unit axis k.
  const rotate = (v, k, deg) => {
    const t = (deg * Math.PI) / 180, c = Math.cos(t), s = Math.sin(t);
    return add(add(mul(v, c), mul(cross(k, v), s)), mul(k, dot(k, v) * (1 - c)));
  };
  const basis = (cam) => {
    const f = norm(sub(cam.focal_point, cam.position));
    const r = norm(cross(f, cam.view_up));
    return { f, r, u: cross(r, f), d: Math.hypot(...sub(cam.focal_point, cam.position)) };
  };
  const azimuth = (cam, deg) => {
    const k = norm(cam.view_up);
    cam.position = add(cam.focal_point, rotate(sub(cam.position, cam.focal_point), k, deg));
  };
  const elevation = (cam, deg) => {
    const b = basis(cam);
    const k = mul(b.r, -1);
    cam.view_up = rotate(b.u, k, deg);
    cam.position = add(cam.focal_point, rotate(sub(cam.position, cam.focal_point), k, deg));
  };
  const dolly = (cam, factor) => {
    const b = basis(cam);
    cam.position = sub(cam.focal_point, mul(b.f, b.d / factor));
  };
  const pan = (cam, dx, dy) => {
    const b = basis(cam);
    const delta = add(mul(b.r, dx), mul(b.u, dy));
    cam.position = add(cam.position, delta);
    cam.focal_point = add(cam.focal_point, delta);
  };

  // ---- connection
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws?token=${encodeURIComponent(token)}`);
  ws.binaryType = "arraybuffer";
  ws.onclose = () => { $("status").textContent = "disconnected from the server"; };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") return onText(JSON.parse(ev.data));
    const bytes = new Uint8Array(ev.data);
    const len = new DataView(ev.data).getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(bytes.subarray(4, 4 + len)));
    onFrame(header, bytes.subarray(4 + len));
  };

  function onText(msg) {
    if (msg.type === "error") {
      viewer.errors.push(msg.message);
      $("status").textContent = "error: " + msg.message;
      state.inFlight = false;
      return;
    }
    if (msg.type !== "hello") return;
    state.defaultCamera = msg.default_camera;
    state.presets = msg.presets;
    state.histogram = msg.histogram;
    $("volume").textContent = `${msg.volume} (${msg.dims.join("×")})`;
    state.balance = msg.balance ? `, ${msg.balance} balance` : "";
    $("status").textContent = `${msg.units} unit(s), ${msg.distribution}${state.balance} on ${msg.cluster}`;
    const sel = $("preset");
    for (const p of msg.presets) sel.add(new Option(p.Name, p.Name));
    sel.add(new Option("(loaded file)", "__file"));
    const fromUrl = readHash();
    state.camera = fromUrl.camera || structuredClone(msg.default_camera);
    state.tf = fromUrl.preset ? { preset: fromUrl.preset } : msg.tf;
    sel.value = state.tf.paraview ? "__file" : state.tf.preset;
    if (fromUrl.window) state.window = fromUrl.window;
    state.shade = !!fromUrl.shade;
    $("shade").checked = state.shade;
    state.shadows = fromUrl.shadows !== undefined ? !!fromUrl.shadows : msg.distribution === "shadows";
    $("shadows").checked = state.shadows;
    $("shade").disabled = state.shadows;
    drawHistogram();
    request(false);
  }

  function onFrame(header, image) {
    const blob = new Blob([image], { type: header.format === "png" ? "image/png" : "image/jpeg" });
    createImageBitmap(blob).then((bmp) => {
      ctx.imageSmoothingEnabled = true;
      ctx.drawImage(bmp, 0, 0, view.width, view.height);
      viewer.frames += 1;
      viewer.last = { width: header.width, height: header.height, quality: header.quality, seq: header.seq, render_ms: header.render_ms, encode_ms: header.encode_ms };
      const sent = viewer.sentAt[header.seq];
      if (sent !== undefined) viewer.latencies.push({ quality: header.quality, ms: performance.now() - sent, at: performance.now() });
      if (header.quality === "still") { state.lastStill = blob; viewer.stills += 1; }
      state.lastUnits = header.units;
      state.lastSize = [header.width, header.height];
      drawOverlay();
      drawUnits();
      state.inFlight = false;
      if (state.queued) { state.queued = false; request(state.interacting); }
    });
  }

  // ---- requests: at most one in flight; the newest input is sent when the last frame lands
  function tfRequest() {
    const tf = state.tf.paraview ? { paraview: state.tf.paraview } : { preset: state.tf.preset };
    if (state.window) tf.window = state.window;
    return tf;
  }
  function request(interacting) {
    if (!state.camera || ws.readyState !== 1) return;
    state.interacting = interacting;
    if (state.inFlight) { state.queued = true; return; }
    state.inFlight = true;
    state.seq += 1;
    viewer.camera = structuredClone(state.camera);
    viewer.sentAt[state.seq] = performance.now();
    $("camera").value = JSON.stringify(state.camera, null, 1);
    writeHash();
    ws.send(JSON.stringify({
      type: "render", seq: state.seq, camera: state.camera, width: view.width, height: view.height,
      interacting, tf: tfRequest(), shade: state.shade, shadows: state.shadows,
      crop: cropRequest(), clip_plane: state.clip ? clipPlane() : null,
    }));
  }
  function input() {
    request(true);
    clearTimeout(state.stillTimer);
    state.stillTimer = setTimeout(() => request(false), 150);
  }

  // ---- canvas size follows the window
  function resize() {
    const r = view.getBoundingClientRect();
    const w = Math.max(1, Math.round(r.width)), h = Math.max(1, Math.round(r.height));
    if (view.width !== w || view.height !== h) {
      view.width = overlay.width = w;
      view.height = overlay.height = h;
      request(false);
    }
  }
  new ResizeObserver(resize).observe(view);
  resize();

  // ---- mouse
  let drag = null;
  view.addEventListener("contextmenu", (e) => e.preventDefault());
  view.addEventListener("pointerdown", (e) => {
    view.setPointerCapture(e.pointerId);
    drag = { x: e.clientX, y: e.clientY, mode: e.ctrlKey ? "level" : e.shiftKey || e.button === 2 ? "pan" : "orbit" };
  });
  view.addEventListener("pointermove", (e) => {
    if (!drag || !state.camera) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    const cam = state.camera;
    if (drag.mode === "orbit") {
      azimuth(cam, (-dx * 180) / view.height);
      elevation(cam, (dy * 180) / view.height);
    } else if (drag.mode === "pan") {
      const b = basis(cam);
      const worldPerPixel = (2 * b.d * Math.tan(((cam.view_angle || 30) * Math.PI) / 360)) / view.height;
      pan(cam, -dx * worldPerPixel, dy * worldPerPixel);
    } else {
      const [lo, hi] = state.window || presetRange();
      const span = hi - lo, centre = (lo + hi) / 2 + (dy * span) / view.height;
      const width = Math.max(span * (1 + dx / view.width), 1e-6);
      state.window = [centre - width / 2, centre + width / 2];
      drawHistogram();
    }
    input();
  });
  view.addEventListener("pointerup", () => { drag = null; clearTimeout(state.stillTimer); request(false); });
  view.addEventListener("wheel", (e) => {
    e.preventDefault();
    if (!state.camera) return;
    dolly(state.camera, Math.pow(1.1, -e.deltaY / 100));
    input();
  }, { passive: false });

  // ---- crop box (fractions of the index extent, per axis) and a clip plane through the focal
  // point (moved by `depth` along the view direction), facing away from the camera
  const cropDiv = $("crop");
  ["x", "y", "z"].forEach((axis, a) => {
    const row = document.createElement("label");
    row.textContent = axis;
    for (const end of [0, 1]) {
      const r = document.createElement("input");
      Object.assign(r, { type: "range", min: 0, max: 1, step: 0.01, value: end, id: `crop${axis}${end}` });
      r.oninput = () => {
        const v = parseFloat(r.value);
        state.crop[end][a] = end === 0 ? Math.min(v, state.crop[1][a] - 0.01) : Math.max(v, state.crop[0][a] + 0.01);
        input();
      };
      row.appendChild(r);
    }
    cropDiv.appendChild(row);
  });
  function cropRequest() {
    const [lo, hi] = state.crop;
    return lo.every((v) => v <= 0) && hi.every((v) => v >= 1) ? null : state.crop;
  }
  function clipPlane() {
    const b = basis(state.camera);
    const depth = parseFloat($("clipDepth").value) * b.d * 0.5;
    return [add(state.camera.focal_point, mul(b.f, depth)), b.f];
  }
  $("clip").onchange = (e) => { state.clip = e.target.checked; request(false); };
  $("clipDepth").oninput = () => { if (state.clip) input(); };

  // ---- controls
  $("reset").onclick = () => { state.camera = structuredClone(state.defaultCamera); state.window = null; drawHistogram(); request(false); };
  $("shade").onchange = (e) => { state.shade = e.target.checked; request(false); };
  // Shadowed frames are lit by their light, not by the headlight.
  $("shadows").onchange = (e) => { state.shadows = e.target.checked; $("shade").disabled = state.shadows; request(false); };
  $("partition").onchange = (e) => { state.partition = e.target.checked; drawOverlay(); };
  $("preset").onchange = (e) => {
    if (e.target.value === "__file") return;
    state.tf = { preset: e.target.value };
    state.window = null;
    drawHistogram();
    request(false);
  };
  $("apply").onclick = () => {
    try { state.camera = JSON.parse($("camera").value); request(false); }
    catch (err) { $("status").textContent = "camera: " + err.message; }
  };
  $("load").onclick = () => $("file").click();
  $("file").onchange = async (e) => {
    const f = e.target.files[0];
    if (!f) return;
    try {
      const json = JSON.parse(await f.text());
      const preset = Array.isArray(json) ? json[0] : json;
      state.tf = { paraview: preset };
      state.window = null;
      $("preset").value = "__file";
      drawHistogram();
      request(false);
    } catch (err) { $("status").textContent = "preset: " + err.message; }
  };
  $("save").onclick = () => download(new Blob([JSON.stringify([currentPreset()], null, 1)], { type: "application/json" }), "preset.json");
  $("screenshot").onclick = () => { if (state.lastStill) download(state.lastStill, "sortfirst.png"); };
  function download(blob, name) {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
  }

  // ---- transfer function and histogram
  function currentPreset() {
    let p = state.tf.paraview || state.presets.find((q) => q.Name === state.tf.preset) || state.presets[0];
    if (!state.window) return p;
    const [a, b] = presetRange(p), [lo, hi] = state.window;
    const map = (x) => lo + ((x - a) / (b - a || 1)) * (hi - lo);
    p = structuredClone(p);
    p.RGBPoints = p.RGBPoints.map((v, i) => (i % 4 === 0 ? map(v) : v));
    p.Points = p.Points.map((v, i) => (i % 4 === 0 ? map(v) : v));
    return p;
  }
  function presetRange(p) {
    p = p || state.tf.paraview || state.presets.find((q) => q.Name === state.tf.preset) || state.presets[0];
    const xs = p.RGBPoints.filter((_, i) => i % 4 === 0).concat(p.Points.filter((_, i) => i % 4 === 0));
    return [Math.min(...xs), Math.max(...xs)];
  }
  function drawHistogram() {
    const c = $("hist"), g = c.getContext("2d"), h = state.histogram;
    g.clearRect(0, 0, c.width, c.height);
    if (!h || !h.bins.length) return;
    const max = Math.log1p(Math.max(...h.bins));
    const [lo, hi] = h.range;
    g.fillStyle = "#556";
    h.bins.forEach((n, i) => {
      const y = (Math.log1p(n) / max) * c.height;
      g.fillRect((i / h.bins.length) * c.width, c.height - y, c.width / h.bins.length + 0.5, y);
    });
    const p = currentPreset();
    const px = (x) => ((x - lo) / (hi - lo || 1)) * c.width;
    const top = c.height - STRIP;
    g.strokeStyle = "#fc6";
    g.beginPath();
    for (let i = 0; i < p.Points.length; i += 4) {
      const x = px(p.Points[i]), y = top - p.Points[i + 1] * top;
      i === 0 ? g.moveTo(x, y) : g.lineTo(x, y);
    }
    g.stroke();
    g.fillStyle = "#fc6";
    for (let i = 0; i < p.Points.length; i += 4) {
      g.beginPath();
      g.arc(px(p.Points[i]), top - p.Points[i + 1] * top, 3.5, 0, 2 * Math.PI);
      g.fill();
    }
    // The colour nodes as a strip along the bottom, each node a square to click.
    const grad = g.createLinearGradient(0, 0, c.width, 0);
    for (let i = 0; i < p.RGBPoints.length; i += 4) {
      const f = Math.min(1, Math.max(0, px(p.RGBPoints[i]) / c.width));
      grad.addColorStop(f, rgbCss(p.RGBPoints.slice(i + 1, i + 4)));
    }
    g.fillStyle = grad;
    g.fillRect(0, top, c.width, STRIP);
    g.strokeStyle = "#fff";
    for (let i = 0; i < p.RGBPoints.length; i += 4) g.strokeRect(px(p.RGBPoints[i]) - 4, top + 1, 8, STRIP - 2);
  }
  const STRIP = 12;
  const rgbCss = (c) => `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`;
  const hex = (c) => "#" + c.map((v) => Math.round(v * 255).toString(16).padStart(2, "0")).join("");

  // ---- the transfer-function editor on the histogram: drag an opacity node (x and opacity),
  // double-click to add one, right-click a node to remove it, click a colour square to set
  // its colour. The edited preset is sent as ParaView JSON.
  function editable() {
    const p = structuredClone(currentPreset());
    p.Name = (p.Name || "preset") + (p.Name && p.Name.endsWith(" (edited)") ? "" : " (edited)");
    state.tf = { paraview: p };
    state.window = null;
    $("preset").value = "__file";
    return p;
  }
  function histToData(e) {
    const c = $("hist"), r = c.getBoundingClientRect(), [lo, hi] = state.histogram.range;
    const fx = (e.clientX - r.left) / r.width, fy = (e.clientY - r.top) / r.height;
    const top = (c.height - STRIP) / c.height;
    return { x: lo + fx * (hi - lo), opacity: Math.min(1, Math.max(0, 1 - fy / top)), strip: fy > top, fx };
  }
  function nearest(list, e, withY) {
    const c = $("hist"), r = c.getBoundingClientRect(), [lo, hi] = state.histogram.range;
    const top = c.height - STRIP;
    let best = -1, bestD = 8;
    for (let i = 0; i < list.length; i += 4) {
      const x = r.left + ((list[i] - lo) / (hi - lo || 1)) * r.width;
      const y = withY ? r.top + ((top - list[i + 1] * top) / c.height) * r.height : e.clientY;
      const d = Math.hypot(e.clientX - x, e.clientY - y);
      if (d < bestD) { bestD = d; best = i; }
    }
    return best;
  }
  let nodeDrag = -1;
  const hist = $("hist");
  hist.addEventListener("contextmenu", (e) => {
    e.preventDefault();
    const i = nearest(currentPreset().Points, e, true);
    if (i < 0 || currentPreset().Points.length <= 8) return;
    const p = editable();
    p.Points.splice(i, 4);
    drawHistogram();
    request(false);
  });
  hist.addEventListener("dblclick", (e) => {
    const at = histToData(e);
    if (at.strip) return;
    const p = editable();
    let i = 0;
    while (i < p.Points.length && p.Points[i] < at.x) i += 4;
    p.Points.splice(i, 0, at.x, at.opacity, 0.5, 0);
    drawHistogram();
    request(false);
  });
  hist.addEventListener("pointerdown", (e) => {
    if (e.button !== 0 || !state.histogram) return;
    const at = histToData(e);
    if (at.strip) {
      const i = nearest(currentPreset().RGBPoints, e, false);
      if (i < 0) return;
      const picker = document.createElement("input");
      picker.type = "color";
      picker.value = hex(currentPreset().RGBPoints.slice(i + 1, i + 4));
      picker.oninput = () => {
        const p = editable();
        const v = picker.value;
        [1, 2, 3].forEach((k) => { p.RGBPoints[i + k] = parseInt(v.slice(2 * k - 1, 2 * k + 1), 16) / 255; });
        drawHistogram();
        request(false);
      };
      picker.click();
      return;
    }
    nodeDrag = nearest(currentPreset().Points, e, true);
    if (nodeDrag >= 0) { editable(); hist.setPointerCapture(e.pointerId); }
  });
  hist.addEventListener("pointermove", (e) => {
    if (nodeDrag < 0) return;
    const at = histToData(e), p = state.tf.paraview, i = nodeDrag;
    const left = i > 0 ? p.Points[i - 4] : -Infinity, right = i + 4 < p.Points.length ? p.Points[i + 4] : Infinity;
    p.Points[i] = Math.min(right, Math.max(left, at.x));
    p.Points[i + 1] = at.opacity;
    drawHistogram();
    input();
  });
  hist.addEventListener("pointerup", () => { if (nodeDrag >= 0) { nodeDrag = -1; clearTimeout(state.stillTimer); request(false); } });

  // ---- the units: partition over the image, per-unit bars
  function drawOverlay() {
    octx.clearRect(0, 0, overlay.width, overlay.height);
    if (!state.partition) return;
    const [w, h] = state.lastSize, sx = overlay.width / w, sy = overlay.height / h;
    octx.strokeStyle = "rgba(255,220,90,0.9)";
    octx.font = "12px system-ui";
    octx.fillStyle = "rgba(255,220,90,0.9)";
    for (const u of state.lastUnits) {
      const [x, y, rw, rh] = u.region;
      octx.strokeRect(x * sx + 0.5, y * sy + 0.5, rw * sx - 1, rh * sy - 1);
      octx.fillText(String(u.rank), x * sx + 4, y * sy + 14);
    }
  }
  function drawUnits() {
    const c = $("units"), g = c.getContext("2d"), us = state.lastUnits;
    g.clearRect(0, 0, c.width, c.height);
    const last = viewer.last;
    if (!us.length) {
      $("status").textContent = `${last.quality} ${last.width}×${last.height} · ${last.render_ms.toFixed(1)} ms`;
      return;
    }
    const max = Math.max(...us.map((u) => u.render_ms + u.load_ms), 1e-3);
    const bw = c.width / us.length;
    us.forEach((u, i) => {
      const hr = (u.render_ms / max) * (c.height - 16), hl = (u.load_ms / max) * (c.height - 16);
      g.fillStyle = "#6ad";
      g.fillRect(i * bw + 2, c.height - 14 - hr, bw - 4, hr);
      g.fillStyle = "#d86";
      g.fillRect(i * bw + 2, c.height - 14 - hr - hl, bw - 4, hl);
      g.fillStyle = "#99a";
      g.font = "10px system-ui";
      g.fillText(`${u.rank}`, i * bw + 3, c.height - 3);
    });
    $("status").textContent = `${us.length} unit(s)${state.balance} · ${last.quality} ${last.width}×${last.height} · ${last.render_ms.toFixed(1)} ms · slowest unit ${max.toFixed(1)} ms` +
      `\nbricks ${us.reduce((a, u) => a + u.bricks, 0)}, loaded ${us.reduce((a, u) => a + u.loaded, 0)}, cache hits ${us.reduce((a, u) => a + u.cache_hits, 0)}, misses ${us.reduce((a, u) => a + u.cache_misses, 0)}`;
  }

  // ---- the view's state in the URL (after the token), so a link reproduces it
  function writeHash() {
    const s = { camera: state.camera, preset: state.tf.preset, window: state.window, shade: state.shade, shadows: state.shadows };
    history.replaceState(null, "", `${location.pathname}${location.search}#${encodeURIComponent(JSON.stringify(s))}`);
  }
  function readHash() {
    try { return location.hash.length > 1 ? JSON.parse(decodeURIComponent(location.hash.slice(1))) : {}; }
    catch { return {}; }
  }
})();
