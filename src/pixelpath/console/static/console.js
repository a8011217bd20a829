// pixelpath console: the camera image with overlays, waypoints clicked on it, robots commanded.
// Plain JS, no build step, no network but this console's own server (docs/console.md).
"use strict";

(function () {
  const PAD = 40; // image pixels of margin around the image on the canvas (clicks there: outside)
  const OFF = PAD + 0.5; // canvas coordinate of image coordinate 0 (pixel centres at integers)
  const TRAIL_S = 60, PLOT_S = 30, REFUSAL_MS = 5000, PANEL_MS = 200;
  const COLORS = ["#4fc3f7", "#ffb74d", "#ba68c8", "#81c784", "#f06292", "#fff176", "#a1887f"];

  const canvas = document.getElementById("image");
  const ctx = canvas.getContext("2d");
  const plot = document.getElementById("plot");
  const pctx = plot.getContext("2d");
  const $ = (id) => document.getElementById(id);

  const st = {
    scene: null, robots: {}, order: [], selected: null, paths: {}, image: null,
    estop: false, connected: false,
    // the draft of the selected robot: accepted waypoints, the candidate being checked, history
    draft: { robot: null, accepted: [], candidate: [], path: null, history: [] },
    dragging: -1, hover: -1, refusal: null, pending: 0, nextId: 1, pathTimer: 0, panelAt: -1e9,
  };
  // what tests and the benchmark read
  // stages: per frame drawn, the wall times [ms since the epoch] of its way: captured, taken by the
  // hub, encoded, handed to the socket (the server's, in the frame header), received, decoded,
  // drawn (the page's): the latency breakdown of docs/console.md
  const stats = (window.ppStats = {
    frames: 0, latencies: [], stages: [], drawn: [], errors: [], replies: [],
  });
  const wallNow = () => performance.timeOrigin + performance.now(); // Date.now(), to the µs
  window.addEventListener("error", (e) => stats.errors.push(String(e.message)));

  // ------------------------------------------------------------------ geometry
  function fit() {
    const view = $("view");
    if (!st.scene) return;
    const w = canvas.width, h = canvas.height;
    const s = Math.min(view.clientWidth / w, view.clientHeight / h);
    canvas.style.width = Math.floor(w * s) + "px";
    canvas.style.height = Math.floor(h * s) + "px";
    schedule();
  }
  // a mouse event -> image pixel coordinates (the canvas has no border; clientLeft/Top kept anyway)
  function toImage(ev) {
    const r = canvas.getBoundingClientRect();
    const sx = canvas.width / canvas.clientWidth, sy = canvas.height / canvas.clientHeight;
    const x = (ev.clientX - r.left - canvas.clientLeft) * sx;
    const y = (ev.clientY - r.top - canvas.clientTop) * sy;
    return [Math.round((x - OFF) * 100) / 100, Math.round((y - OFF) * 100) / 100];
  }
  // image pixel -> position relative to the canvas element [CSS px] (tests click there)
  window.ppImageToClient = function (u, v) {
    const sx = canvas.clientWidth / canvas.width, sy = canvas.clientHeight / canvas.height;
    return { x: canvas.clientLeft + (u + OFF) * sx, y: canvas.clientTop + (v + OFF) * sy };
  };
  const cx = (u) => u + OFF;
  const canvasPerCss = () => canvas.width / Math.max(1, canvas.clientWidth);

  // ------------------------------------------------------------------ connection
  let ws = null;
  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(proto + "//" + location.host + "/ws" + location.search);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => setConn(true);
    ws.onclose = () => { setConn(false); setTimeout(connect, 1000); };
    ws.onmessage = (ev) => {
      if (ev.data instanceof ArrayBuffer) onFrame(ev.data);
      else onMessage(JSON.parse(ev.data));
    };
  }
  function setConn(on) {
    st.connected = on;
    const el = $("conn");
    el.textContent = on ? "connected" : "disconnected";
    el.className = "conn " + (on ? "on" : "off");
  }
  function send(msg) {
    if (!ws || ws.readyState !== WebSocket.OPEN) return 0;
    msg.id = st.nextId++;
    ws.send(JSON.stringify(msg));
    return msg.id;
  }

  const HEADER = 48; // <4sIddddd: magic, frame id, loop time, captured, taken, encoded, sent
  let newestDrawn = -1;
  function onFrame(buf) {
    const received = wallNow();
    const dv = new DataView(buf);
    const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
    if (magic !== "PPF2") return;
    const id = dv.getUint32(4, true);
    const server = [8, 16, 24, 32, 40].map((k) => dv.getFloat64(k, true)); // t_s, 4 wall times
    const ack = () => ws.send(JSON.stringify({ type: "ack", frame_id: id }));
    // decoded off the main thread; two frames may be in flight, so an older one can finish last
    const blob = new Blob([new Uint8Array(buf, HEADER)], { type: "image/jpeg" });
    createImageBitmap(blob).then((bmp) => {
      const decoded = wallNow();
      if (id < newestDrawn && newestDrawn - id < 2 ** 31) { bmp.close(); ack(); return; }
      newestDrawn = id;
      if (st.image) st.image.close();
      st.image = bmp;
      draw();
      const drawn = wallNow();
      ack();
      stats.frames += 1;
      stats.frameT = server[0]; // the loop time of the step the drawn frame came with
      stats.latencies.push(drawn - server[1]);
      stats.stages.push([server[1], server[2], server[3], server[4], received, decoded, drawn]);
      if (stats.latencies.length > 2000) { stats.latencies.shift(); stats.stages.shift(); }
    }).catch(ack);
  }

  function onMessage(m) {
    switch (m.type) {
      case "hello": onHello(m); break;
      case "state": onState(m); break;
      case "paths":
        for (const r of m.robots) st.paths[r.id] = r;
        schedule();
        break;
      case "events": for (const e of m.events) onEvent(e); break;
      case "history": onHistory(m); break;
      case "preview": onPreview(m); break;
      case "ok":
        stats.replies.push(m);
        if (stats.replies.length > 200) stats.replies.shift();
        if (m.command === "set_path" && m.ref === st.draft.setRef) {
          st.draft = emptyDraft(st.draft.robot);
          schedule();
        }
        break;
      case "error": onError(m); break;
    }
  }

  function onHello(m) {
    st.scene = m;
    st.replay = !!m.replay;
    document.body.classList.toggle("replay", st.replay);
    $("replaybar").hidden = !st.replay;
    canvas.width = m.width_px + 2 * PAD;
    canvas.height = m.height_px + 2 * PAD;
    $("title").textContent = m.title;
    st.order = m.robots.map(String);
    const list = $("robots");
    list.textContent = "";
    m.robots.forEach((id, k) => {
      const key = String(id);
      if (!st.robots[key]) st.robots[key] = { id, trail: [], errors: [], last: null };
      st.robots[key].color = COLORS[k % COLORS.length];
      const li = document.createElement("li");
      li.id = "robot-" + key;
      li.innerHTML = '<span class="swatch"></span><span class="name"></span>' +
        '<span class="state">…</span><span class="err"></span>';
      li.querySelector(".swatch").style.background = st.robots[key].color;
      li.querySelector(".name").textContent = key;
      li.onclick = () => select(key);
      list.appendChild(li);
    });
    if (st.selected === null || !st.robots[st.selected]) select(st.order[0]);
    fit();
  }

  function onState(m) {
    for (const r of m.robots) {
      const key = String(r.id);
      const rob = st.robots[key];
      if (!rob) continue;
      rob.last = r;
      const prev = rob.trail.length ? rob.trail[rob.trail.length - 1] : null;
      if (r.position_px[0] !== null && !(prev && prev[0] === m.t_s)) {
        rob.trail.push([m.t_s, r.position_px[0], r.position_px[1]]);
        while (rob.trail.length && rob.trail[0][0] < m.t_s - TRAIL_S) rob.trail.shift();
      }
      const lastErr = rob.errors.length ? rob.errors[rob.errors.length - 1] : null;
      if (r.reference_px !== null && r.error_px !== null && !(lastErr && lastErr[0] === m.t_s)) {
        rob.errors.push([m.t_s, r.error_px]);
      }
      while (rob.errors.length && rob.errors[0][0] < m.t_s - PLOT_S) rob.errors.shift();
      const li = $("robot-" + key);
      if (li) {
        const s = li.querySelector(".state");
        s.textContent = r.halted ? r.state + " · halted" : r.state;
        s.className = "state " + (r.halted ? "halted" : r.state);
        li.querySelector(".err").textContent = r.error_px === null || r.reference_px === null
          ? "" : r.error_px.toFixed(1) + " px";
      }
    }
    st.t = m.t_s;
    if (m.playback) onPlayback(m.playback);
    // the side panel at a few Hz: the main thread's time goes to the frames (docs/console.md)
    const now = performance.now();
    if (now - st.panelAt > PANEL_MS) {
      st.panelAt = now;
      $("stats").textContent = statsText(m.t_s);
      drawPlot();
    }
    if (!st.image) schedule();
  }

  function statsText(t) {
    const l = stats.latencies.slice(-60).slice().sort((a, b) => a - b);
    const med = l.length ? l[Math.floor(l.length / 2)].toFixed(0) + " ms" : "–";
    return "t = " + t.toFixed(1) + " s · frames " + stats.frames + " · latency " + med;
  }

  // ------------------------------------------------------------------ a recording
  let seeking = false, seekTimer = 0, seekSent = 0;
  function onPlayback(p) {
    st.playback = p;
    const s = $("seek");
    s.min = p.t0_s; s.max = p.t1_s;
    if (!seeking) s.value = p.t_s;
    $("play").textContent = p.playing ? "Pause" : "Play";
    $("clock").textContent = p.t_s.toFixed(2) + " / " + p.t1_s.toFixed(2) + " s";
  }
  function onHistory(m) {
    // the state at a time jumped to: trails, errors and events up to it
    for (const r of m.robots) {
      const rob = st.robots[String(r.id)];
      if (!rob) continue;
      rob.trail = r.trail;
      rob.errors = r.errors;
    }
    st.estop = false;
    $("events").textContent = "";
    for (const e of m.events) onEvent(e);
    schedule();
  }
  function seekTo(t) {
    const now = performance.now();
    clearTimeout(seekTimer);
    if (now - seekSent > 40) { seekSent = now; send({ type: "seek", t_s: t }); }
    else seekTimer = setTimeout(() => { seekSent = performance.now(); send({ type: "seek", t_s: t }); }, 40);
  }
  $("seek").addEventListener("input", (ev) => { seeking = true; seekTo(Number(ev.target.value)); });
  $("seek").addEventListener("change", (ev) => {
    seeking = false;
    clearTimeout(seekTimer);
    send({ type: "seek", t_s: Number(ev.target.value) });
    canvas.focus();
  });
  function togglePlay() {
    send({ type: "play", playing: !(st.playback && st.playback.playing) });
  }
  $("play").onclick = togglePlay;
  window.ppSeek = (t) => send({ type: "seek", t_s: t });
  window.ppSend = (msg) => send(msg);

  function onEvent(e) {
    if (e.kind === "emergency_stop") st.estop = true;
    if (e.kind === "reset" && e.robot === null) st.estop = false;
    $("banner").hidden = !st.estop;
    const li = document.createElement("li");
    li.textContent = e.t_s.toFixed(2) + " s  " + (e.robot === null ? "all" : e.robot) + ": " +
      e.kind + (e.reason ? " — " + e.reason : "");
    const list = $("events");
    list.insertBefore(li, list.firstChild);
    while (list.children.length > 100) list.removeChild(list.lastChild);
  }

  // ------------------------------------------------------------------ the draft path
  function emptyDraft(robot) {
    return { robot, accepted: [], candidate: [], path: null, history: [], checking: 0, setRef: 0 };
  }
  function select(key) {
    if (st.selected === key) return;
    st.selected = key;
    st.draft = emptyDraft(key);
    for (const li of $("robots").children) li.classList.toggle("selected", li.id === "robot-" + key);
    schedule();
  }
  // propose a new waypoint list; `at` is where to show a refusal
  function propose(points, at) {
    const d = st.draft;
    d.candidate = points.map((p) => [p[0], p[1]]);
    d.at = at;
    if (!points.length) { d.accepted = []; d.path = null; schedule(); return; }
    d.checked = d.candidate.map((p) => p.slice());
    d.checking = send({ type: "preview", robot: robotId(d.robot), waypoints_px: d.checked });
    schedule();
  }
  function commit(points, at) {
    const d = st.draft;
    d.history.push(d.accepted.map((p) => p.slice()));
    if (d.history.length > 100) d.history.shift();
    propose(points, at);
  }
  function onPreview(m) {
    const d = st.draft;
    if (m.ref !== d.checking) return; // an older check: the newest decides
    d.accepted = d.checked;
    d.path = m.path_px;
    d.checking = 0;
    if (st.refusal && st.refusal.ref !== m.ref) hideRefusal();
    if (st.dragging >= 0 && !same(d.candidate, d.checked)) propose(d.candidate, d.at);
    schedule();
  }
  function same(a, b) {
    return a.length === b.length && a.every((p, i) => p[0] === b[i][0] && p[1] === b[i][1]);
  }
  function onError(m) {
    const d = st.draft;
    if (m.ref !== null && m.ref === d.checking) {
      d.checking = 0;
      if (st.dragging < 0) { // refused: back to the last accepted waypoints
        d.candidate = d.accepted.map((p) => p.slice());
        if (d.history.length) d.history.pop();
      } else if (!same(d.candidate, d.checked)) {
        propose(d.candidate, d.at);
      }
      showRefusal(m.message, d.at, m.ref);
    } else {
      showRefusal(m.message, null, m.ref);
    }
    schedule();
  }
  function showRefusal(text, at, ref) {
    st.refusal = { text, at, ref, until: performance.now() + REFUSAL_MS };
    const el = $("refusal");
    el.textContent = "Refused: " + text;
    el.hidden = false;
    clearTimeout(st.refusalTimer);
    st.refusalTimer = setTimeout(() => { hideRefusal(); schedule(); }, REFUSAL_MS);
  }
  function hideRefusal() { st.refusal = null; $("refusal").hidden = true; }
  function robotId(key) { const r = st.robots[key]; return r ? r.id : key; }

  // ------------------------------------------------------------------ mouse and keys
  function nearest(points, p, radiusCanvas) {
    let best = -1, bd = radiusCanvas;
    points.forEach((q, i) => {
      const d = Math.hypot(q[0] - p[0], q[1] - p[1]);
      if (d <= bd) { bd = d; best = i; }
    });
    return best;
  }
  canvas.addEventListener("mousedown", (ev) => {
    if (ev.button !== 0 || !st.scene || st.replay) return;
    canvas.focus();
    const p = toImage(ev);
    const d = st.draft;
    const grab = 10 * canvasPerCss();
    const k = nearest(d.candidate, p, grab);
    if (k >= 0) { st.dragging = k; d.dragStart = d.accepted.map((q) => q.slice()); return; }
    // a click on another robot selects it
    for (const key of st.order) {
      const r = st.robots[key].last;
      if (key !== st.selected && r && r.position_px[0] !== null &&
          Math.hypot(r.position_px[0] - p[0], r.position_px[1] - p[1]) < 18 * canvasPerCss()) {
        select(key);
        return;
      }
    }
    if (!d.robot) return;
    commit([...d.candidate, p], p);
  });
  canvas.addEventListener("mousemove", (ev) => {
    const p = toImage(ev);
    if (st.dragging >= 0) {
      const pts = st.draft.candidate.map((q) => q.slice());
      pts[st.dragging] = p;
      if (!st.draft.checking) propose(pts, p);
      else { st.draft.candidate = pts; st.draft.at = p; schedule(); }
      return;
    }
    const h = nearest(st.draft.candidate, p, 10 * canvasPerCss());
    if (h !== st.hover) { st.hover = h; schedule(); }
  });
  window.addEventListener("mouseup", (ev) => {
    if (st.dragging < 0) return;
    const d = st.draft;
    const k = st.dragging;
    st.dragging = -1;
    d.history.push(d.dragStart || d.accepted.map((q) => q.slice()));
    const pts = d.candidate.map((q) => q.slice());
    if (ev.target === canvas) pts[k] = toImage(ev);
    // the final position is checked; refused, it returns to where the drag began
    const before = d.dragStart || d.accepted;
    d.accepted = before.map((q) => q.slice());
    propose(pts, pts[k]);
  });
  canvas.addEventListener("contextmenu", (ev) => {
    ev.preventDefault();
    const k = nearest(st.draft.candidate, toImage(ev), 10 * canvasPerCss());
    if (k >= 0) removeWaypoint(k);
  });
  function removeWaypoint(k) {
    const pts = st.draft.candidate.filter((_, i) => i !== k);
    commit(pts, st.draft.candidate[k]);
    st.hover = -1;
  }
  function undo() {
    const d = st.draft;
    if (!d.history.length) return;
    const prev = d.history.pop();
    propose(prev, prev[prev.length - 1] || null);
  }
  window.addEventListener("keydown", (ev) => {
    if (ev.code === "Space") { ev.preventDefault(); if (st.replay) togglePlay(); else estop(); return; }
    if ((ev.key === "Delete" || ev.key === "Backspace") && st.hover >= 0) {
      ev.preventDefault(); removeWaypoint(st.hover); return;
    }
    if ((ev.ctrlKey || ev.metaKey) && ev.key.toLowerCase() === "z") { ev.preventDefault(); undo(); }
  });
  function estop() { send({ type: "emergency_stop" }); }
  $("stop").onclick = estop;
  $("go").onclick = () => {
    const d = st.draft;
    if (!d.robot) return;
    if (d.accepted.length && !d.checking) {
      d.setRef = send({ type: "set_path", robot: robotId(d.robot), waypoints_px: d.accepted, start: true });
    } else {
      send({ type: "go", robot: robotId(d.robot) });
    }
  };
  $("pause").onclick = () => send({ type: "pause", robot: null });
  $("reset").onclick = () => { send({ type: "pause", robot: null }); send({ type: "reset", robot: null }); };
  $("undo").onclick = undo;
  $("clear").onclick = () => commit([], null);
  window.addEventListener("resize", fit);
  // space must always mean Stop: no button keeps the focus (space would press it)
  for (const b of document.querySelectorAll("button")) {
    b.addEventListener("click", () => canvas.focus());
  }
  // for tests and the benchmark
  window.ppDraft = () => {
    const d = st.draft;
    return { robot: d.robot, accepted: d.accepted, candidate: d.candidate, path: d.path,
      checking: d.checking };
  };
  window.ppRobot = (key) => (st.robots[key] ? st.robots[key].last : null);
  window.ppTrail = (key) => (st.robots[key] ? st.robots[key].trail : null);
  window.ppClearDraft = () => { st.draft = emptyDraft(st.selected); hideRefusal(); schedule(); };

  // ------------------------------------------------------------------ drawing
  let scheduled = false;
  function schedule() {
    if (scheduled) return;
    scheduled = true;
    requestAnimationFrame(() => { scheduled = false; draw(); });
  }
  function poly(points, close) {
    ctx.beginPath();
    points.forEach((p, i) => (i ? ctx.lineTo(cx(p[0]), cx(p[1])) : ctx.moveTo(cx(p[0]), cx(p[1]))));
    if (close) ctx.closePath();
  }
  function label(text, x, y, color, bg) {
    ctx.font = "bold 15px system-ui, sans-serif";
    const w = ctx.measureText(text).width;
    ctx.fillStyle = bg || "rgba(0,0,0,0.65)";
    ctx.fillRect(x - 3, y - 14, w + 6, 19);
    ctx.fillStyle = color;
    ctx.fillText(text, x, y);
  }
  function draw() {
    const sc = st.scene;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#0d0e10";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!sc) return;
    if (st.image) ctx.drawImage(st.image, PAD, PAD, sc.width_px, sc.height_px);
    else { ctx.fillStyle = "#2a2d31"; ctx.fillRect(PAD, PAD, sc.width_px, sc.height_px); }
    ctx.strokeStyle = "#555"; ctx.lineWidth = 1;
    ctx.strokeRect(PAD - 0.5, PAD - 0.5, sc.width_px + 1, sc.height_px + 1);
    // obstacles and landmarks
    for (const o of sc.obstacles) {
      poly(o.polygon_px, true);
      ctx.fillStyle = "rgba(229,57,53,0.18)"; ctx.fill();
      ctx.strokeStyle = "#e53935"; ctx.lineWidth = 2; ctx.stroke();
      label(o.name, cx(o.polygon_px[0][0]) + 4, cx(o.polygon_px[0][1]) + 18, "#ffcdd2");
    }
    for (const l of sc.landmarks) {
      poly(l.corners_px, true);
      ctx.strokeStyle = "#26c6da"; ctx.lineWidth = 2; ctx.stroke();
    }
    // each robot's active path, trail, reference, body
    for (const key of st.order) {
      const rob = st.robots[key];
      const p = st.paths[rob.id] || st.paths[key];
      if (p && p.path_px) {
        poly(p.path_px, false);
        ctx.strokeStyle = rob.color; ctx.globalAlpha = 0.55; ctx.lineWidth = 3; ctx.stroke();
        ctx.globalAlpha = 1;
        for (const w of p.waypoints_px.slice(1)) dot(w, 4, rob.color);
      }
      if (rob.trail.length > 1) {
        ctx.beginPath();
        rob.trail.forEach((q, i) => (i ? ctx.lineTo(cx(q[1]), cx(q[2])) : ctx.moveTo(cx(q[1]), cx(q[2]))));
        ctx.strokeStyle = "#66ff99"; ctx.lineWidth = 2; ctx.stroke();
      }
    }
    drawDraft();
    for (const key of st.order) drawRobot(st.robots[key], key === st.selected);
    if (st.refusal && st.refusal.at) {
      const a = st.refusal.at;
      ctx.strokeStyle = "#ff5252"; ctx.lineWidth = 3;
      const x = cx(a[0]), y = cx(a[1]);
      ctx.beginPath(); ctx.moveTo(x - 8, y - 8); ctx.lineTo(x + 8, y + 8);
      ctx.moveTo(x - 8, y + 8); ctx.lineTo(x + 8, y - 8); ctx.stroke();
      let text = st.refusal.text;
      if (text.length > 90) text = text.slice(0, 88) + "…";
      ctx.font = "bold 15px system-ui, sans-serif";
      const w = ctx.measureText(text).width;
      const lx = Math.max(4, Math.min(x + 12, canvas.width - w - 10));
      const ly = Math.max(20, Math.min(y - 12, canvas.height - 8));
      label(text, lx, ly, "#fff", "rgba(198,40,40,0.9)");
    }
  }
  function dot(p, r, color) {
    ctx.beginPath(); ctx.arc(cx(p[0]), cx(p[1]), r, 0, 2 * Math.PI);
    ctx.fillStyle = color; ctx.fill();
  }
  function drawDraft() {
    const d = st.draft;
    if (!d.robot) return;
    const rob = st.robots[d.robot];
    if (d.path && d.path.length > 1) {
      poly(d.path, false);
      ctx.setLineDash([8, 6]);
      ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 2; ctx.stroke();
      ctx.setLineDash([]);
    }
    d.candidate.forEach((p, i) => {
      ctx.beginPath(); ctx.arc(cx(p[0]), cx(p[1]), i === st.hover ? 9 : 7, 0, 2 * Math.PI);
      ctx.fillStyle = "#ffffff"; ctx.fill();
      ctx.lineWidth = 3; ctx.strokeStyle = rob ? rob.color : "#fff"; ctx.stroke();
      label(String(i + 1), cx(p[0]) + 9, cx(p[1]) - 8, "#fff");
    });
  }
  function drawRobot(rob, selected) {
    const r = rob.last;
    if (!r || r.position_px[0] === null) return;
    const x = cx(r.position_px[0]), y = cx(r.position_px[1]);
    if (r.reference_px) {
      ctx.beginPath(); ctx.arc(cx(r.reference_px[0]), cx(r.reference_px[1]), 5, 0, 2 * Math.PI);
      ctx.fillStyle = "#ff40ff"; ctx.fill();
    }
    ctx.beginPath(); ctx.arc(x, y, 16, 0, 2 * Math.PI);
    ctx.lineWidth = selected ? 4 : 2;
    ctx.strokeStyle = r.halted ? "#ff1744" : rob.color; ctx.stroke();
    if (r.heading_rad !== null) {
      const hx = Math.cos(r.heading_rad), hy = Math.sin(r.heading_rad);
      ctx.beginPath(); ctx.moveTo(x + 16 * hx, y + 16 * hy); ctx.lineTo(x + 34 * hx, y + 34 * hy);
      ctx.lineWidth = 3; ctx.stroke();
    }
    let text = rob.id + " · " + r.state + (r.halted ? " · halted" : "");
    if (r.reference_px && r.error_px !== null) text += " · " + r.error_px.toFixed(1) + " px";
    label(text, x + 20, y - 18, r.halted ? "#ff8a80" : rob.color);
  }
  function drawPlot() {
    const w = plot.width, h = plot.height;
    pctx.fillStyle = "#111316"; pctx.fillRect(0, 0, w, h);
    let top = 5;
    for (const key of st.order) for (const e of st.robots[key].errors) top = Math.max(top, e[1]);
    top = Math.ceil(top);
    const t1 = st.t || 0, t0 = t1 - PLOT_S;
    for (const key of st.order) {
      const es = st.robots[key].errors;
      if (es.length < 2) continue;
      pctx.beginPath();
      es.forEach((e, i) => {
        const x = ((e[0] - t0) / PLOT_S) * w, y = h - 2 - (e[1] / top) * (h - 16);
        if (i) pctx.lineTo(x, y); else pctx.moveTo(x, y);
      });
      pctx.strokeStyle = st.robots[key].color; pctx.lineWidth = 1.5; pctx.stroke();
    }
    pctx.fillStyle = "#9aa3ad"; pctx.font = "11px system-ui, sans-serif";
    pctx.fillText(top + " px", 4, 12);
    pctx.fillText("-30 s", 4, h - 4); pctx.fillText("now", w - 26, h - 4);
  }

  connect();
})();
