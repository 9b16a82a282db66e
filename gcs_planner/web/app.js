// gcs-planner live page: the daemon's state on a canvas in ENU metres (no tiles, no libraries).
// Data: GET /live/scene once, then the server-sent events of GET /live/stream, both with the
// control API's bearer token. Actions use the control API itself (POST /nofly, DELETE /nofly/N,
// POST /hold, POST /resume, with {"sysid": N} for one vehicle), each followed at GET /events/ID,
// exactly as the CLI does.
"use strict";

const S = {
  token: null, scene: null, plan: null, zones: [], events: [], tracks: {}, replans: [],
  tick: null, selected: null, view: null, tool: null, draft: null, connected: false,
  bbox: [], colors: {}, frameMs: [], rafGapMs: [], firstPaintMs: null, ticks: 0, profileDirty: true,
};
window.__live = S; // for the tests and the benchmark

const $ = (id) => document.getElementById(id);
const PALETTE = ["#5aa9ff", "#ff7a59", "#4cc38a", "#c77dff", "#f0b429", "#2ec4c9", "#ff5c8a",
  "#9bd14b", "#ff9f1c", "#8ecae6"];
function color(sysid, i) {
  if (!(sysid in S.colors)) {
    const n = Object.keys(S.colors).length;
    S.colors[sysid] = n < PALETTE.length ? PALETTE[n] : `hsl(${(n * 137.5) % 360},70%,62%)`;
  }
  return S.colors[sysid];
}
const fmt = (x, nd = 1) => (x === null || x === undefined || Number.isNaN(x) ? "-" : Number(x).toFixed(nd));

// -- the token -------------------------------------------------------------------------------
function tokenFromFragment() {
  const m = /(?:^|[#&])token=([^&]+)/.exec(location.hash);
  if (!m) return null;
  history.replaceState(null, "", location.pathname); // out of the address bar and history
  return decodeURIComponent(m[1]);
}

async function api(method, path, body) {
  const opts = { method, headers: { Authorization: "Bearer " + S.token }, cache: "no-store" };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (r.status === 401) { showLogin("the daemon refused this token"); throw new Error("token refused"); }
  if (!r.ok) throw new Error((data && data.error) || `HTTP ${r.status}`);
  return data;
}

function showLogin(msg) {
  S.token = null;
  sessionStorage.removeItem("gcs-planner-token");
  $("login").classList.remove("hidden");
  $("login-error").textContent = msg || "";
  $("token").focus();
}

async function start(token) {
  S.token = token;
  let scene;
  try { scene = await api("GET", "/live/scene"); } catch (e) {
    if (S.token) showLogin(String(e.message || e));
    return;
  }
  sessionStorage.setItem("gcs-planner-token", token);
  $("login").classList.add("hidden");
  S.scene = scene; S.sceneMs = performance.now();
  onScene();
  S.gen = (S.gen || 0) + 1;
  stream(S.gen);
}

// -- the stream (server-sent events read through fetch, so the token goes in a header) ----------
async function stream(gen) {
  while (S.token && S.gen === gen) {
    try {
      const r = await fetch("/live/stream", { headers: { Authorization: "Bearer " + S.token }, cache: "no-store" });
      if (r.status === 401) { showLogin("the daemon refused this token"); return; }
      if (!r.ok || !r.body) throw new Error("HTTP " + r.status);
      setLink(true);
      const reader = r.body.getReader();
      const dec = new TextDecoder();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done || S.gen !== gen) { reader.cancel(); break; }
        buf += dec.decode(value, { stream: true });
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, i);
          buf = buf.slice(i + 2);
          let data = "";
          for (const line of block.split("\n")) if (line.startsWith("data: ")) data += line.slice(6);
          if (data) onMessage(JSON.parse(data));
        }
      }
    } catch (e) { /* reconnect below */ }
    setLink(false);
    if (S.scene && S.scene.mode === "report") return;
    await new Promise((res) => setTimeout(res, 1000));
  }
}

function setLink(up) {
  S.connected = up;
  const el = $("link");
  el.textContent = up ? (S.scene && S.scene.mode === "report" ? "report" : "live") : "reconnecting";
  el.className = "badge " + (up ? "ok" : "off");
}

function normZone(z) {
  // the API's zone vocabulary (the mission schema's): a circle is {circle: {center_m, radius_m}}
  if (z.circle) { z.center_m = z.circle.center_m; z.radius_m = z.circle.radius_m; }
  return z;
}

function onMessage(m) {
  switch (m.type) {
    case "snapshot":
      if (S.snapshotMs === undefined) S.snapshotMs = performance.now();
      S.plan = m.plan; S.zones = m.zones.zones.map(normZone); S.events = m.events; S.replans = m.replans;
      S.tracks = {};
      for (const [k, pts] of Object.entries(m.tracks)) S.tracks[k] = pts.map((p) => [p[1], p[2], p[3]]);
      onTick(m.tick); renderZones(); renderEvents(); S.profileDirty = true;
      break;
    case "tick": onTick(m); break;
    case "plan": S.plan = m; S.profileDirty = true; break;
    case "zones": S.zones = m.zones.map(normZone); renderZones(); break;
    case "replan": S.replans.push(m); break;
    case "event": S.events.push(m.event); renderEvents(); break;
  }
  S.dirty = true;
}

function onTick(t) {
  S.tick = t; S.ticks++;
  if (t.launched) {
    for (const v of t.vehicles) {
      if (!v.p) continue;
      const tr = S.tracks[v.sysid] || (S.tracks[v.sysid] = []);
      const last = tr[tr.length - 1];
      if (!last || Math.hypot(last[0] - v.p[0], last[1] - v.p[1], last[2] - v.p[2]) > 3.0) {
        tr.push(v.p);
        if (tr.length > 5000) tr.splice(0, tr.length - 5000);
      }
    }
  }
  $("clock").textContent = t.phase === "report" ? "-" : fmt(t.t_s, 1) + " s";
  $("arrival").textContent = fmt(t.arrival_s, 1) + " s";
  $("rev").textContent = S.plan ? S.plan.revision : "-";
  const ph = $("phase");
  ph.textContent = t.phase;
  ph.className = "badge " + ({ flying: "ok", done: "ok", report: "ok", starting: "warn", planning: "warn", connecting: "warn", uploading: "warn", launching: "warn" }[t.phase] || "");
  // the side panel is DOM: at most 4 redraws a second (the map keeps the full rate)
  const now = performance.now();
  if (!S.panelAt || now - S.panelAt > 250) { S.panelAt = now; renderVehicles(); }
  if (S.selected !== null) S.profileDirty = true;
}

// -- the map ---------------------------------------------------------------------------------
const map = $("map"), ctx = map.getContext("2d");
let cityLayer = null, cityKey = "";

function onScene() {
  const sc = S.scene;
  $("mission").textContent = sc.mission;
  document.title = sc.mission + " · gcs-planner live";
  if (sc.mode === "report") { $("actions").classList.add("hidden"); $("tools").classList.add("hidden"); }
  sc.vehicles.forEach((v, i) => color(v.sysid, i));
  sc.scheduled.forEach((e) => normZone(e.zone));
  S.hmax = Math.max(1, ...sc.buildings.map((b) => b.h));
  S.bbox = sc.buildings.map((b) => {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const [x, y] of b.f) { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); }
    return [x0, y0, x1, y1];
  });
  fit();
  legend();
}

function fit() {
  const sc = S.scene, r = map.getBoundingClientRect();
  const [x0, y0] = sc.bounds_min_m, [x1, y1] = sc.bounds_max_m;
  const scale = Math.min(r.width / (x1 - x0), r.height / (y1 - y0)) * 0.94;
  S.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale: scale > 0 ? scale : 1 };
  S.dirty = true;
}

function toScreen(e, n) { const v = S.view; return [(e - v.cx) * v.scale + map.width / dpr() / 2, map.height / dpr() / 2 - (n - v.cy) * v.scale]; }
function toWorld(x, y) { const v = S.view; return [(x - map.width / dpr() / 2) / v.scale + v.cx, (map.height / dpr() / 2 - y) / v.scale + v.cy]; }
const dpr = () => window.devicePixelRatio || 1;

function resize() {
  for (const c of [map, $("profile")]) {
    const r = c.getBoundingClientRect();
    c.width = Math.max(1, Math.round(r.width * dpr())); c.height = Math.max(1, Math.round(r.height * dpr()));
  }
  cityKey = ""; S.dirty = true; S.profileDirty = true;
}
window.addEventListener("resize", resize);

function roofColor(h) {
  const f = Math.min(1, h / S.hmax);
  const l = 20 + 42 * f; // taller is lighter
  return `hsl(215, ${12 + 10 * f}%, ${l}%)`;
}

function drawCity() {
  const key = [map.width, map.height, S.view.cx, S.view.cy, S.view.scale].join();
  if (key === cityKey && cityLayer) return;
  cityKey = key;
  cityLayer = cityLayer || document.createElement("canvas");
  cityLayer.width = map.width; cityLayer.height = map.height;
  const c = cityLayer.getContext("2d");
  c.setTransform(dpr(), 0, 0, dpr(), 0, 0);
  c.fillStyle = "#0d1116"; c.fillRect(0, 0, map.width, map.height);
  const sc = S.scene;
  // the mission's bounds and a 100 m grid
  const [bx0, by0] = toScreen(sc.bounds_min_m[0], sc.bounds_min_m[1]);
  const [bx1, by1] = toScreen(sc.bounds_max_m[0], sc.bounds_max_m[1]);
  c.fillStyle = "#141a21"; c.fillRect(bx0, by1, bx1 - bx0, by0 - by1);
  c.strokeStyle = "#1d252f"; c.lineWidth = 1;
  const step = S.view.scale > 2 ? 50 : 100;
  for (let e = Math.ceil(sc.bounds_min_m[0] / step) * step; e <= sc.bounds_max_m[0]; e += step) {
    const [x] = toScreen(e, 0); c.beginPath(); c.moveTo(x, by1); c.lineTo(x, by0); c.stroke();
  }
  for (let n = Math.ceil(sc.bounds_min_m[1] / step) * step; n <= sc.bounds_max_m[1]; n += step) {
    const [, y] = toScreen(0, n); c.beginPath(); c.moveTo(bx0, y); c.lineTo(bx1, y); c.stroke();
  }
  // buildings, shaded by height, with the height written on the big ones
  for (const b of sc.buildings) {
    c.beginPath();
    b.f.forEach(([e, n], i) => { const [x, y] = toScreen(e, n); i ? c.lineTo(x, y) : c.moveTo(x, y); });
    c.closePath();
    c.fillStyle = roofColor(b.h); c.fill();
    c.strokeStyle = "#0b0e12"; c.lineWidth = 1; c.stroke();
  }
  if (S.view.scale > 0.45) {
    c.fillStyle = "rgba(230,235,242,.55)"; c.font = "10px system-ui, sans-serif"; c.textAlign = "center"; c.textBaseline = "middle";
    sc.buildings.forEach((b, i) => {
      const bb = S.bbox[i];
      if ((bb[2] - bb[0]) * S.view.scale < 26) return;
      const [x, y] = toScreen((bb[0] + bb[2]) / 2, (bb[1] + bb[3]) / 2);
      c.fillText(Math.round(b.h) + "m", x, y);
    });
  }
  // scale bar
  c.fillStyle = "#8b96a5"; c.strokeStyle = "#8b96a5";
  const px = 100 * S.view.scale, h = map.height / dpr();
  c.beginPath(); c.moveTo(16, h - 70); c.lineTo(16 + px, h - 70); c.stroke();
  c.textAlign = "left"; c.fillText("100 m", 18, h - 78);
}

function pathOf(pts) {
  ctx.beginPath();
  pts.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
}

function zoneShape(z) {
  ctx.beginPath();
  if (z.center_m) {
    const [x, y] = toScreen(z.center_m[0], z.center_m[1]);
    ctx.arc(x, y, z.radius_m * S.view.scale, 0, 2 * Math.PI);
  } else {
    z.polygon_m.forEach(([e, n], i) => { const [x, y] = toScreen(e, n); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
    ctx.closePath();
  }
}
function zoneCenter(z) {
  if (z.center_m) return z.center_m;
  const p = z.polygon_m; return [p.reduce((a, q) => a + q[0], 0) / p.length, p.reduce((a, q) => a + q[1], 0) / p.length];
}
const limits = (z) => `${fmt(z.floor_m, 0)}–${z.ceiling_m === null || z.ceiling_m === undefined ? "∞" : fmt(z.ceiling_m, 0)} m`;

function label(text, x, y, col, bg) {
  ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "middle";
  const w = ctx.measureText(text).width + 8;
  ctx.fillStyle = bg || "rgba(13,17,22,.8)"; ctx.fillRect(x, y - 8, w, 16);
  ctx.fillStyle = col; ctx.fillText(text, x + 4, y);
}

function draw() {
  if (!S.scene || !S.view) return;
  const t0 = performance.now();
  drawCity();
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.drawImage(cityLayer, 0, 0);
  ctx.setTransform(dpr(), 0, 0, dpr(), 0, 0);
  const sc = S.scene, tick = S.tick;
  // wind zones
  for (const w of sc.wind_zones) {
    const [x, y] = toScreen(w.center_m[0], w.center_m[1]);
    ctx.beginPath(); ctx.arc(x, y, w.radius_m * S.view.scale, 0, 2 * Math.PI);
    ctx.fillStyle = "rgba(46,196,201,.16)"; ctx.fill();
    ctx.setLineDash([4, 4]); ctx.strokeStyle = "rgba(46,196,201,.9)"; ctx.lineWidth = 1.5; ctx.stroke(); ctx.setLineDash([]);
    ctx.beginPath(); ctx.arc(x, y, (w.radius_m + w.safety_m) * S.view.scale, 0, 2 * Math.PI);
    ctx.strokeStyle = "rgba(46,196,201,.35)"; ctx.stroke();
    label("wind " + w.name, x + w.radius_m * S.view.scale * 0.7, y - w.radius_m * S.view.scale * 0.7, "#9ee9ec");
  }
  // scheduled pop-ups not yet active: dashed orange with their time
  const active = new Set(S.zones.map((z) => z.name));
  for (const ev of sc.scheduled) {
    if (active.has(ev.zone.name)) continue;
    zoneShape(ev.zone);
    ctx.fillStyle = "rgba(255,159,28,.08)"; ctx.fill();
    ctx.setLineDash([7, 5]); ctx.strokeStyle = "#ff9f1c"; ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
    const [x, y] = toScreen(...zoneCenter(ev.zone));
    const left = tick && tick.launched ? ev.at_s - tick.t_s : null;
    const when = left !== null && left > 0 ? `in ${fmt(left, 0)} s` : `at T ${fmt(ev.at_s, 0)} s`;
    label(`${ev.zone.name} pops up ${when} · ${limits(ev.zone)}`, x - 60, y, "#ffc46b");
  }
  // active no-fly zones
  for (const z of S.zones) {
    zoneShape(z);
    ctx.fillStyle = "rgba(239,83,80,.28)"; ctx.fill();
    ctx.strokeStyle = "#ef5350"; ctx.lineWidth = 2; ctx.stroke();
    const [x, y] = toScreen(...zoneCenter(z));
    label(`no-fly ${z.name} · ${limits(z)}`, x - 50, y, "#ffd0d0", "rgba(90,20,20,.85)");
  }
  // the latest replan: the paths before it, dashed
  const last = S.shownReplan !== undefined && S.replans[S.shownReplan] ? S.replans[S.shownReplan] : S.replans[S.replans.length - 1];
  if (last) {
    ctx.setLineDash([5, 5]); ctx.lineWidth = 1.5;
    for (const [k, pts] of Object.entries(last.before)) {
      if (!last.after[k]) continue;
      ctx.strokeStyle = color(+k) + "88"; pathOf(pts); ctx.stroke();
    }
    ctx.setLineDash([]);
    if (last !== S.replans[S.replans.length - 1]) { // an earlier replan: its "after" too
      for (const [k, pts] of Object.entries(last.after)) { ctx.strokeStyle = color(+k) + "cc"; ctx.lineWidth = 1.5; pathOf(pts); ctx.stroke(); }
    }
  }
  // planned paths
  if (S.plan) {
    for (const v of S.plan.vehicles) {
      if (!v.waypoints_m.length) continue;
      const c = color(v.sysid);
      ctx.strokeStyle = c; ctx.lineWidth = S.selected === v.sysid ? 3 : 2; ctx.globalAlpha = 0.85;
      pathOf(v.waypoints_m); ctx.stroke(); ctx.globalAlpha = 1;
      ctx.fillStyle = c;
      for (const p of v.waypoints_m) { const [x, y] = toScreen(p[0], p[1]); ctx.fillRect(x - 2, y - 2, 4, 4); }
    }
  }
  // starts and goals
  for (const v of sc.vehicles) {
    const c = color(v.sysid);
    let [x, y] = toScreen(v.start_m[0], v.start_m[1]);
    ctx.strokeStyle = c; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.stroke();
    [x, y] = toScreen(v.goal_m[0], v.goal_m[1]);
    ctx.beginPath(); ctx.moveTo(x - 6, y - 6); ctx.lineTo(x + 6, y + 6); ctx.moveTo(x + 6, y - 6); ctx.lineTo(x - 6, y + 6); ctx.stroke();
  }
  // flown tracks
  for (const [k, tr] of Object.entries(S.tracks)) {
    if (tr.length < 2) continue;
    ctx.strokeStyle = "#ffffff"; ctx.globalAlpha = 0.7; ctx.lineWidth = 1.5;
    pathOf(tr); ctx.stroke(); ctx.globalAlpha = 1;
  }
  // where each vehicle was when the replan started
  if (last) {
    for (const p of Object.values(last.positions_m)) {
      const [x, y] = toScreen(p[0], p[1]);
      ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 1; ctx.beginPath(); ctx.arc(x, y, 4, 0, 2 * Math.PI); ctx.stroke();
    }
  }
  // the vehicles
  if (tick) {
    for (const v of tick.vehicles) {
      if (!v.p) continue;
      const [x, y] = toScreen(v.p[0], v.p[1]);
      const c = color(v.sysid);
      const hdg = ((v.hdg === null ? 0 : v.hdg) * Math.PI) / 180;
      ctx.save(); ctx.translate(x, y); ctx.rotate(hdg);
      ctx.beginPath(); ctx.moveTo(0, -11); ctx.lineTo(7, 8); ctx.lineTo(0, 4); ctx.lineTo(-7, 8); ctx.closePath();
      ctx.fillStyle = v.conn ? c : "#666"; ctx.fill();
      ctx.strokeStyle = S.selected === v.sysid ? "#fff" : "#0b0e12"; ctx.lineWidth = S.selected === v.sysid ? 2 : 1; ctx.stroke();
      ctx.restore();
      if (sc.vehicles.length <= 12 || S.selected === v.sysid) {
        label(`${v.name} ${fmt(v.p[2], 0)} m ${v.mode}${v.conn ? "" : " LOST"}`, x + 10, y - 12, v.conn ? c : "#ef5350");
      }
    }
  }
  // a zone being drawn
  if (S.draft) {
    ctx.strokeStyle = "#ffeb3b"; ctx.fillStyle = "rgba(255,235,59,.15)"; ctx.lineWidth = 2; ctx.setLineDash([4, 3]);
    if (S.draft.kind === "circle" && S.draft.c) {
      const [x, y] = toScreen(...S.draft.c);
      ctx.beginPath(); ctx.arc(x, y, (S.draft.r || 0) * S.view.scale, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
      label(`r ${fmt(S.draft.r || 0, 0)} m`, x + 6, y, "#ffeb3b");
    } else if (S.draft.kind === "poly" && S.draft.pts.length) {
      const pts = S.draft.hover ? [...S.draft.pts, S.draft.hover] : S.draft.pts;
      pathOf(pts); ctx.closePath(); ctx.fill(); ctx.stroke();
    }
    ctx.setLineDash([]);
  }
  const dt = performance.now() - t0;
  S.frameMs.push(dt); if (S.frameMs.length > 600) S.frameMs.shift();
  if (S.firstPaintMs === null && S.tick) S.firstPaintMs = performance.now();
}

function legend() {
  const sw = (c, b) => `<span class="sw" style="background:${c};${b || ""}"></span>`;
  $("legend").innerHTML =
    `${sw(roofColor(S.hmax * 0.2))}low ${sw(roofColor(S.hmax))}tall (≤${Math.round(S.hmax)} m)` +
    `${sw("rgba(239,83,80,.5)", "border:1px solid #ef5350")}no-fly ${sw("transparent", "border:1px dashed #ff9f1c")}scheduled` +
    `${sw("rgba(46,196,201,.3)", "border:1px dashed #2ec4c9")}wind ${sw("#fff", "height:2px")}flown ` +
    `${sw("transparent", "border-top:2px dashed #aaa;height:0")}before replan`;
}

// pan and zoom
let drag = null;
map.addEventListener("wheel", (e) => {
  e.preventDefault();
  const r = map.getBoundingClientRect();
  const before = toWorld(e.clientX - r.left, e.clientY - r.top);
  S.view.scale *= Math.exp(-e.deltaY * 0.0015);
  const after = toWorld(e.clientX - r.left, e.clientY - r.top);
  S.view.cx += before[0] - after[0]; S.view.cy += before[1] - after[1];
  S.dirty = true;
}, { passive: false });
map.addEventListener("mousedown", (e) => {
  const r = map.getBoundingClientRect(), sx = e.clientX - r.left, sy = e.clientY - r.top;
  if (S.tool === "circle") { S.draft = { kind: "circle", c: toWorld(sx, sy), r: 0 }; return; }
  if (S.tool === "poly") return;
  drag = { sx, sy, cx: S.view.cx, cy: S.view.cy, moved: false };
});
window.addEventListener("mousemove", (e) => {
  const r = map.getBoundingClientRect(), sx = e.clientX - r.left, sy = e.clientY - r.top;
  if (S.draft && S.draft.kind === "circle" && S.draft.c) {
    const w = toWorld(sx, sy); S.draft.r = Math.hypot(w[0] - S.draft.c[0], w[1] - S.draft.c[1]); S.dirty = true;
  } else if (S.draft && S.draft.kind === "poly") { S.draft.hover = toWorld(sx, sy); S.dirty = true; }
  if (!drag) return;
  const dx = sx - drag.sx, dy = sy - drag.sy;
  if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
  S.view.cx = drag.cx - dx / S.view.scale; S.view.cy = drag.cy + dy / S.view.scale; S.dirty = true;
});
window.addEventListener("mouseup", (e) => {
  if (S.draft && S.draft.kind === "circle" && S.draft.c) {
    const d = S.draft; S.draft = null;
    if (d.r * S.view.scale >= 4) submitZone({ circle: { center_m: d.c, radius_m: Math.round(d.r * 10) / 10 } });
    setTool(null);
    return;
  }
  if (drag && !drag.moved) pick(drag.sx, drag.sy);
  drag = null;
});
map.addEventListener("click", (e) => {
  if (S.tool !== "poly") return;
  const r = map.getBoundingClientRect();
  const w = toWorld(e.clientX - r.left, e.clientY - r.top);
  if (!S.draft) S.draft = { kind: "poly", pts: [] };
  const first = S.draft.pts[0];
  if (first && S.draft.pts.length >= 3 && Math.hypot(w[0] - first[0], w[1] - first[1]) * S.view.scale < 8) return finishPoly();
  S.draft.pts.push(w); S.dirty = true;
});
map.addEventListener("dblclick", (e) => { e.preventDefault(); if (S.tool === "poly") finishPoly(); else if (!S.tool) fit(); });
window.addEventListener("keydown", (e) => {
  if (e.key === "Escape") { S.draft = null; setTool(null); }
  if (e.key === "Enter" && S.tool === "poly") finishPoly();
});

function finishPoly() {
  const d = S.draft; S.draft = null; setTool(null);
  if (!d || d.pts.length < 3) { toast("a polygon needs at least 3 vertices"); return; }
  // a double click also adds its two clicks as vertices: drop repeats
  const pts = d.pts.filter((p, i) => i === 0 || Math.hypot(p[0] - d.pts[i - 1][0], p[1] - d.pts[i - 1][1]) > 0.5);
  submitZone({ polygon_m: pts.map((p) => [Math.round(p[0] * 10) / 10, Math.round(p[1] * 10) / 10]) });
}

function pick(sx, sy) {
  if (!S.tick) return;
  let best = null, bd = 14;
  for (const v of S.tick.vehicles) {
    if (!v.p) continue;
    const [x, y] = toScreen(v.p[0], v.p[1]);
    const d = Math.hypot(x - sx, y - sy);
    if (d < bd) { bd = d; best = v.sysid; }
  }
  if (best !== null) select(best);
}
function select(sysid) {
  S.selected = sysid; S.profileDirty = true; S.dirty = true; renderVehicles();
  const live = S.scene && S.scene.mode !== "report";
  $("vbtns").classList.toggle("hidden", !live);
  const name = vname(sysid);
  $("btn-vhold").textContent = "Hold " + name; $("btn-vresume").textContent = "Resume " + name;
}
$("btn-vhold").onclick = () => holdResume("/hold", "hold " + vname(S.selected), { sysid: S.selected });
$("btn-vresume").onclick = () => holdResume("/resume", "resume " + vname(S.selected), { sysid: S.selected });

function setTool(t) {
  S.tool = t;
  $("tool-poly").classList.toggle("active", t === "poly");
  $("tool-circle").classList.toggle("active", t === "circle");
  $("tool-hint").textContent = t === "poly" ? "click the vertices; double-click, Enter or the first vertex to finish; Esc cancels"
    : t === "circle" ? "press at the centre, drag out the radius, release" : "";
  map.style.cursor = t ? "crosshair" : "default";
  if (!t) S.draft = null;
  S.dirty = true;
}
$("tool-poly").onclick = () => setTool(S.tool === "poly" ? null : "poly");
$("tool-circle").onclick = () => setTool(S.tool === "circle" ? null : "circle");

async function submitZone(shape) {
  const floor = parseFloat($("z-floor").value);
  const ceilText = $("z-ceiling").value.trim();
  const body = { ...shape, floor_m: Number.isFinite(floor) ? floor : 0, ceiling_m: ceilText === "" ? null : parseFloat(ceilText) };
  const name = $("z-name").value.trim();
  if (name) body.name = name;
  toast("adding the zone; the daemon replans the vehicles it crosses …", true);
  try {
    const out = await api("POST", "/nofly", body); // 202: follow the event it queued
    $("z-name").value = "";
    const res = (await follow(out)) || {};
    const name = out.zone ? out.zone.name : body.name || "";
    toast(res.error ? `zone ${name}: ${res.error}` : `zone ${name} added` +
      (res.replan_latency_s !== undefined && res.replan_latency_s !== null ? `, replanned in ${fmt(res.replan_latency_s, 2)} s` : ""), !res.error);
  } catch (e) { toast("zone refused: " + e.message); }
}
async function follow(accepted) {
  // GET /events/{id} until the daemon has done the work (the API answers 202 at once)
  if (!accepted || !accepted.status_url) return accepted && accepted.result;
  for (let i = 0; i < 240; i++) {
    const ev = await api("GET", accepted.status_url);
    if (ev.state !== "queued" && ev.state !== "running") return ev.result || (ev.error ? { error: ev.error } : {});
    await new Promise((r) => setTimeout(r, 250));
  }
  return { error: "no answer from the daemon within 60 s (see the events)" };
}
async function removeZone(name) {
  try {
    const res = (await follow(await api("DELETE", "/nofly/" + encodeURIComponent(name)))) || {};
    toast(res.error ? `remove ${name}: ${res.error}` : `zone ${name} removed`, !res.error);
  } catch (e) { toast("remove failed: " + e.message); }
}
async function holdResume(path, what, body) {
  // 202 at once; the event's result says which vehicles confirmed (by their heartbeat)
  try {
    toast(`${what}: sent, waiting for the vehicles to confirm …`, true);
    const res = (await follow(await api("POST", path, body))) || {};
    const done = res.held || res.resumed || [];
    const later = Object.entries(res.deferred || {}).map(([s, why]) => `${vname(+s)} ${why}`);
    const failed = (res.failed || []).map((s) => `${vname(s)}: ${(res.reasons || {})[s] || "no confirmation"}`);
    if (res.error && !res.failed) failed.push(res.error);
    toast(`${what}: ${done.length ? done.map(vname).join(", ") + " confirmed" : "no vehicle confirmed"}` +
      (later.length ? `; ${later.join("; ")}` : "") + (failed.length ? `; FAILED ${failed.join("; ")}` : ""), !failed.length);
  } catch (e) { toast(what + " failed: " + e.message); }
}
$("btn-hold").onclick = () => holdResume("/hold", "hold");
$("btn-resume").onclick = () => holdResume("/resume", "resume");

let toastTimer = null;
function toast(msg, info) {
  const el = $("toast");
  el.textContent = msg; el.className = "toast" + (info ? " info" : "");
  clearTimeout(toastTimer); toastTimer = setTimeout(() => el.classList.add("hidden"), 6000);
}

// -- side panel ------------------------------------------------------------------------------
function esc(s) { return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c])); }

function pct(x) { return x === null || x === undefined ? "-" : `${Math.round(100 * x)}%`; }
function linkText(v) {
  // the daemon's link estimates: message rate, smoothed round trip, loss each way
  if (!v.conn) return `<b class="bad">LOST</b>`;
  const worst = Math.max(v.loss_dn || 0, v.loss_up || 0);
  const cls = v.hb_age_s > 2 || worst > 0.2 ? "bad" : worst > 0.05 || v.rtt_ms > 250 ? "meh" : "good";
  const rtt = v.rtt_ms === null || v.rtt_ms === undefined ? "rtt -" : `${fmt(v.rtt_ms, v.rtt_ms < 10 ? 1 : 0)} ms`;
  return `<b class="${cls}">${fmt(v.rx_hz, 0)}/s</b> · <b>${rtt}</b> · loss <b class="${cls}">${pct(v.loss_dn)}/${pct(v.loss_up)}</b>`;
}

function linkShort(v) { // a fleet row: the round trip, coloured by the worse loss
  if (!v.conn) return `<b class="bad">LOST</b>`;
  const worst = Math.max(v.loss_dn || 0, v.loss_up || 0);
  const cls = v.hb_age_s > 2 || worst > 0.2 ? "bad" : worst > 0.05 ? "meh" : "good";
  return `<b class="${cls}">${v.rtt_ms === null || v.rtt_ms === undefined ? "-" : fmt(v.rtt_ms, 0) + "ms"}</b>`;
}
function linkTitle(v) {
  return `${fmt(v.rx_hz, 0)} msg/s, round trip ${fmt(v.rtt_ms, 1)} ms, loss down ${pct(v.loss_dn)} up ${pct(v.loss_up)}`;
}

let vehKey = "";
function renderVehicles() {
  const t = S.tick; if (!t) return;
  const arrival = t.arrival_s;
  const html = t.vehicles.map((v) => {
    const c = color(v.sysid);
    const link = linkText(v);
    // the remaining charge where the autopilot reports it, else the voltage (both in the title)
    const batt = v.batt_pct === null || v.batt_pct === undefined ? (v.batt_v ? `<b>${fmt(v.batt_v, 1)} V</b>` : "-")
      : `<b class="${v.batt_pct < 25 ? "bad" : v.batt_pct < 50 ? "meh" : ""}">${v.batt_pct}%</b>`;
    const battTitle = `battery ${v.batt_pct === null || v.batt_pct === undefined ? "-" : v.batt_pct + "%"}${v.batt_v ? ", " + fmt(v.batt_v, 2) + " V" : ""}`;
    const d = v.eta_s !== null && arrival !== null ? v.eta_s - arrival : null;
    const eta = v.arrived ? `<b class="good">arrived ${fmt(v.eta_s, 1)}</b>` : v.eta_s === null ? "-" :
      `<b>${fmt(v.eta_s, 0)}</b> <span class="${d === null ? "" : Math.abs(d) > 5 ? "bad" : Math.abs(d) > 2 ? "meh" : "good"}">${d === null ? "" : (d >= 0 ? "+" : "") + fmt(d, 1)}</span>`;
    const mode = v.held || v.op_held ? "hold" : "";
    const fleet = t.vehicles.length > 8;
    // badges side by side: an operator's hold stays visible while the vehicle is in a zone
    const badges = [];
    if (v.in_zone) badges.push(`<span class="bad" title="inside a no-fly zone now">IN ZONE</span>`);
    else if (v.entered_zone) badges.push(`<span class="bad" title="entered a no-fly zone in this flight (the report says which)">WAS IN ZONE</span>`);
    if (v.op_held) badges.push(`<span class="meh" title="held by the operator: only Resume lets it go">${fleet ? "OP HOLD" : "OPERATOR HOLD"}</span>`);
    const state = badges.length ? badges.join(" ") : `<span>${esc(v.state)}</span>`;
    if (S.scene.mode === "report") {
      if (t.vehicles.length > 8) { // a fleet: one line each
      return `<div class="veh row${S.selected === v.sysid ? " sel" : ""}" style="--c:${c}" data-s="${v.sysid}">
      <span class="name" style="color:${c}">${esc(v.name)}</span><span class="mode ${mode}">${esc(v.mode)}</span>
      <span class="${v.armed ? "meh" : ""}">${v.armed ? "ARM" : "-"}</span><span>${v.p ? fmt(v.p[2], 0) : "-"} m</span>
      <span>${link}</span><span>${v.batt_pct === null ? "-" : `<b class="${v.batt_pct < 25 ? "bad" : v.batt_pct < 50 ? "meh" : ""}">${v.batt_pct}%</b>`}</span>
      <span>${v.seq < 0 ? "-" : v.seq}/${v.total || "-"}</span><span>${eta}</span>
      <span class="${v.in_zone ? "bad" : ""}">${v.in_zone ? "IN ZONE" : esc(v.state)}</span></div>`;
    }
    return `<div class="veh${S.selected === v.sysid ? " sel" : ""}" style="--c:${c}" data-s="${v.sysid}">
      <div class="top"><span class="name" style="color:${c}">${esc(v.name)}</span><span>${esc(v.state)}</span></div>
      <div class="grid"><span title="m/s">cruise <b>${fmt(v.cruise_mps, 2)}</b></span><span title="s">arrival <b>${fmt(v.eta_s, 1)}</b></span>
      <span title="least distance to a building, m">clear <b>${fmt(v.clearance_m, 1)}</b> m</span><span><b>${v.total}</b> waypoints</span></div></div>`;
    }
    if (t.vehicles.length > 8) { // a fleet: one line each
      return `<div class="veh row${S.selected === v.sysid ? " sel" : ""}" style="--c:${c}" data-s="${v.sysid}">
      <span class="name" style="color:${c}">${esc(v.name)}</span><span class="mode ${mode}">${esc(v.mode)}</span>
      <span class="${v.armed ? "meh" : ""}">${v.armed ? "ARM" : "-"}</span><span>${v.p ? fmt(v.p[2], 0) : "-"} m</span>
      <span title="${linkTitle(v)}">${linkShort(v)}</span><span>${v.batt_pct === null ? "-" : `<b class="${v.batt_pct < 25 ? "bad" : v.batt_pct < 50 ? "meh" : ""}">${v.batt_pct}%</b>`}</span>
      <span>${v.seq < 0 ? "-" : v.seq}/${v.total || "-"}</span><span>${eta}</span>
      ${state}</div>`;
    }
    return `<div class="veh${S.selected === v.sysid ? " sel" : ""}" style="--c:${c}" data-s="${v.sysid}">
      <div class="top"><span class="name" style="color:${c}">${esc(v.name)}</span>
      <span class="mode ${mode}">${esc(v.mode)}</span><span class="${v.armed ? "meh" : ""}">${v.armed ? "ARMED" : "disarmed"}</span>
      ${state}</div>
      <div class="grid">
        <span>alt <b>${v.p ? fmt(v.p[2], 1) : "-"}</b> m</span><span>hdg <b>${fmt(v.hdg, 0)}</b>°</span>
        <span>gs <b>${fmt(Math.hypot(v.vel[0], v.vel[1]), 1)}</b></span><span>cruise <b>${fmt(v.cruise_mps, 1)}</b></span>
        <span>item <b>${v.seq < 0 ? "-" : v.seq}/${v.total || "-"}</b></span><span title="${battTitle}">batt ${batt}</span>
        <span class="wide">ETA ${eta}</span>
        <span class="wide link" title="messages a second · round trip · loss down (vehicle to us) / up">link ${link}</span>
      </div></div>`;
  }).join("");
  const head = t.vehicles.length > 8 ? `<div class="veh row head"><span>name</span><span>mode</span><span>arm</span><span>alt</span><span>link</span><span>batt</span><span>item</span><span>ETA vs common</span><span>state</span></div>` : "";
  if (html !== vehKey) { $("vehicles").innerHTML = head + html; vehKey = html; }
}
$("vehicles").addEventListener("click", (e) => {
  const el = e.target.closest(".veh[data-s]"); if (el) select(+el.dataset.s); // not the header row
});

function renderZones() {
  const el = $("zones");
  const report = S.scene && S.scene.mode === "report";
  const rows = S.zones.map((z) => `<div class="zone"><span class="zn">${esc(z.name)}</span>
    <span class="zd">${z.center_m ? "circle r " + fmt(z.radius_m, 0) + " m" : "polygon " + z.polygon_m.length + " vertices"} · ${limits(z)}${z.since_s >= 0 ? " · since T " + fmt(z.since_s, 0) : ""}</span>
    ${report ? "" : `<button class="small" data-z="${esc(z.name)}">remove</button>`}</div>`);
  const sched = (S.scene ? S.scene.scheduled : []).filter((e) => !S.zones.some((z) => z.name === e.zone.name))
    .map((e) => `<div class="zone"><span class="zn" style="color:#ffc46b">${esc(e.zone.name)}</span><span class="zd">scheduled at T ${fmt(e.at_s, 0)} s · ${limits(e.zone)}</span></div>`);
  el.innerHTML = rows.concat(sched).join("") || `<div class="zone"><span class="zd">none</span></div>`;
}
$("zones").addEventListener("click", (e) => { const b = e.target.closest("button[data-z]"); if (b) removeZone(b.dataset.z); });

const vname = (s) => { const v = S.scene && S.scene.vehicles.find((x) => x.sysid === s); return v ? v.name : String(s); };
function describe(ev) {
  const who = (ev.affected || []).map(vname).join(", ");
  switch (ev.kind) {
    case "launch": return ["launch", "good", `${(ev.affected || []).length} vehicles`];
    case "add_no_fly_zone": case "replan": case "fence_breach": case "rejoin": {
      const what = ev.kind === "add_no_fly_zone" ? `zone ${ev.zone} (${ev.source})` : ev.kind === "replan" ? "replan" : ev.kind === "rejoin" ? "from where it holds" : `fence breach ${who}`;
      if (ev.error) return ["replan", "bad", `${what}: ${ev.error}`];
      if (ev.replan_latency_s === null || ev.replan_latency_s === undefined) return ["zone", "warn", `${what}: crosses no remaining path, fence updated`];
      return ["replan", "replan", `${what}: replanned ${who} in ${fmt(ev.replan_latency_s, 2)} s (planning ${fmt(ev.planning_s, 2)} s), arrival ${fmt(ev.arrival_time_s, 1)} s`];
    }
    case "upload_verified": return ["upload ok", "good", `mission verified on ${ev.vehicle}`];
    case "fence_verified": return ["fence ok", "good", `fence verified on ${ev.vehicle}`];
    case "upload_failed": case "fence_upload_failed": return [ev.kind.replace(/_/g, " "), "bad", who + (ev.error ? ": " + ev.error : "")];
    case "breach": return ["BREACH", "bad", `${ev.vehicle} entered a no-fly zone`];
    case "link_lost": return ["link lost", "bad", ev.vehicle];
    case "link_back": return ["link back", "good", ev.vehicle];
    case "connected": return ["connected", "good", ev.vehicle];
    case "arrival": return ["arrival", "good", who];
    case "replan_refused": return ["way back refused", "bad", `${who}: ${ev.reason || ""}; it holds`];
    case "resume_deferred": return ["resume deferred", "warn", `${who}: ${ev.reason || ""}`];
    case "yield": return ["yields", "warn", `${who} holds: ${vname(ev.to)} holds in the air ${fmt(ev.distance_m, 1)} m from its path ahead`];
    case "yield_end": return ev.resumed ? ["goes on", "good", `${who}: the way is clear`] : ["still holding", "bad", `${who}: ${ev.reason || ""}`];
    case "stranded": return ["STRANDED", "bad", `${who} holds for an operator after ${ev.rejoins} replans from where it holds: ${ev.reason || ""}`];
    case "hold": case "resume": return [ev.kind, (ev.failed || []).length ? "bad" : "warn", (ev.scope === "team" ? "team: " : "") + (who || "no vehicle") +
      ((ev.failed || []).length ? ` (FAILED ${ev.failed.map((s) => vname(s) + ((ev.reasons || {})[s] ? ": " + ev.reasons[s] : "")).join(", ")})` : "")];
    default: return [ev.kind, "", who];
  }
}
const GROUPED = new Set(["upload_verified", "fence_verified", "connected", "link_back"]);
function grouped(list) {
  // one line for a kind that every vehicle reports at about the same time ("fence ok uav1, uav2")
  const out = [];
  for (const ev of list) {
    const prev = GROUPED.has(ev.kind) ? out.slice(-6).find((p) => p.kind === ev.kind && Math.abs((p.at_s ?? -1) - (ev.at_s ?? -1)) < 2) : null;
    if (prev) {
      prev.vehicle = ev.vehicle + ", " + prev.vehicle;
    } else out.push({ ...ev });
  }
  return out;
}
function renderEvents() {
  const sorted = S.events.slice(-300).map((ev, i) => [ev, i]).sort((a, b) => (b[0].at_s ?? -1) - (a[0].at_s ?? -1) || b[1] - a[1]).map(([ev]) => ev);
  const items = grouped(sorted).map((ev) => {
    const [k, cls, text] = describe(ev);
    const r = cls === "replan" ? S.replans.findIndex((x) => x.zone === ev.zone && Math.abs((x.at_s || 0) - ev.at_s) < 0.05) : -1;
    return `<li class="${cls}${r >= 0 ? " pick" : ""}"${r >= 0 ? ` data-r="${r}" title="show this replan's paths before (dashed) and after"` : ""}><span class="t" title="mission time, s">${ev.at_s === null ? "pre" : fmt(ev.at_s, 1)}</span><span class="k">${esc(k)}</span><span>${esc(text)}</span></li>`;
  });
  $("events").innerHTML = items.join("") || `<li><span class="t"></span><span>nothing yet</span></li>`;
}

$("events").addEventListener("click", (e) => {
  const li = e.target.closest("li[data-r]");
  if (li) { S.shownReplan = +li.dataset.r; S.dirty = true; toast(`showing the replan around ${S.replans[S.shownReplan].zone}: before dashed, after solid`, true); }
});

// -- the altitude profile of the selected vehicle over the roofs ------------------------------
function roofAt(e, n) {
  let h = 0;
  const bs = S.scene.buildings;
  for (let i = 0; i < bs.length; i++) {
    const bb = S.bbox[i];
    if (e < bb[0] || e > bb[2] || n < bb[1] || n > bb[3] || bs[i].h <= h) continue;
    const f = bs[i].f; let inside = false;
    for (let a = 0, b = f.length - 1; a < f.length; b = a++) {
      if ((f[a][1] > n) !== (f[b][1] > n) && e < ((f[b][0] - f[a][0]) * (n - f[a][1])) / (f[b][1] - f[a][1]) + f[a][0]) inside = !inside;
    }
    if (inside) h = bs[i].h;
  }
  return h;
}

function insideZone(z, e, n) {
  if (z.center_m) return Math.hypot(e - z.center_m[0], n - z.center_m[1]) <= z.radius_m;
  const f = z.polygon_m; let inside = false;
  for (let a = 0, b = f.length - 1; a < f.length; b = a++) {
    if ((f[a][1] > n) !== (f[b][1] > n) && e < ((f[b][0] - f[a][0]) * (n - f[a][1])) / (f[b][1] - f[a][1]) + f[a][0]) inside = !inside;
  }
  return inside;
}

function sampleLine(pts, stepM) {
  const out = []; let d0 = 0;
  for (let i = 1; i < pts.length; i++) {
    const a = pts[i - 1], b = pts[i];
    const L = Math.hypot(b[0] - a[0], b[1] - a[1]);
    const n = Math.max(1, Math.ceil(L / stepM));
    for (let k = i === 1 ? 0 : 1; k <= n; k++) {
      const f = k / n;
      out.push([d0 + f * L, a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]);
    }
    d0 += L;
  }
  return out;
}

function drawProfile() {
  const cv = $("profile"), c = cv.getContext("2d");
  c.setTransform(1, 0, 0, 1, 0, 0); c.clearRect(0, 0, cv.width, cv.height);
  c.setTransform(dpr(), 0, 0, dpr(), 0, 0);
  const W = cv.width / dpr(), H = cv.height / dpr();
  const s = S.selected;
  if (s === null || !S.tick || !S.scene) return;
  const v = S.tick.vehicles.find((x) => x.sysid === s);
  const pv = S.plan && S.plan.vehicles.find((x) => x.sysid === s);
  if (!v || !pv) return;
  // behind the vehicle: its flown track; ahead: what is left of its planned path
  const flown = (S.tracks[s] || []).slice();
  let ahead = pv.waypoints_m;
  if (v.p && S.tick.launched && !v.arrived) ahead = [v.p, ...pv.waypoints_m.slice(Math.max(0, v.next_wp === null ? 0 : v.next_wp))];
  const fl = flown.length >= 2 ? sampleLine(flown, 4) : [];
  const dNow = fl.length ? fl[fl.length - 1][0] : 0;
  const ah = ahead.length >= 2 ? sampleLine(ahead, 4).map((p) => [p[0] + dNow, p[1], p[2], p[3]]) : [];
  const all = fl.concat(ah);
  if (!all.length) return;
  const roofs = all.map((p) => roofAt(p[1], p[2]));
  const dMax = Math.max(1, all[all.length - 1][0]);
  const zMax = Math.max(20, ...all.map((p) => p[3]), ...roofs) * 1.15;
  const L = 44, R = 12, T = 22, B = 20;
  const X = (d) => L + (d / dMax) * (W - L - R), Y = (z) => H - B - (z / zMax) * (H - T - B);
  c.strokeStyle = "#2a3340"; c.fillStyle = "#8b96a5"; c.font = "10px system-ui, sans-serif"; c.lineWidth = 1;
  const zs = zMax > 150 ? 50 : 20;
  for (let z = 0; z <= zMax; z += zs) { c.beginPath(); c.moveTo(L, Y(z)); c.lineTo(W - R, Y(z)); c.stroke(); c.textAlign = "right"; c.fillText(z + " m", L - 4, Y(z) + 3); }
  c.textAlign = "center";
  const ds = dMax > 1500 ? 500 : dMax > 600 ? 200 : 100;
  for (let d = 0; d <= dMax; d += ds) c.fillText(d + " m", X(d), H - 6);
  // roofs beneath
  c.beginPath(); c.moveTo(X(all[0][0]), Y(0));
  all.forEach((p, i) => { c.lineTo(X(p[0]), Y(roofs[i])); });
  c.lineTo(X(all[all.length - 1][0]), Y(0)); c.closePath();
  c.fillStyle = "#3a4656"; c.fill();
  // no-fly zones (red) and scheduled pop-ups (orange) where the line crosses them, floor to ceiling
  const active = new Set(S.zones.map((z) => z.name));
  const bands = S.zones.map((z) => [z, "rgba(239,83,80,.35)"]).concat(
    S.scene.scheduled.filter((e) => !active.has(e.zone.name)).map((e) => [e.zone, "rgba(255,159,28,.25)"]));
  for (const [z, fill] of bands) {
    const top = Y(Math.min(z.ceiling_m === null || z.ceiling_m === undefined ? zMax : z.ceiling_m, zMax)), bot = Y(Math.max(0, z.floor_m || 0));
    c.fillStyle = fill;
    let from = null; // one rectangle per run of samples inside the zone
    for (let i = 0; i <= all.length; i++) {
      const inside = i < all.length && insideZone(z, all[i][1], all[i][2]);
      if (inside && from === null) from = all[Math.max(0, i - 1)][0];
      if (!inside && from !== null) { c.fillRect(X(from), top, Math.max(1, X(all[i - 1][0]) - X(from)), bot - top); from = null; }
    }
  }
  const col = color(s);
  if (fl.length) { c.strokeStyle = "#ffffff"; c.lineWidth = 1.5; c.beginPath(); fl.forEach((p, i) => (i ? c.lineTo(X(p[0]), Y(p[3])) : c.moveTo(X(p[0]), Y(p[3])))); c.stroke(); }
  if (ah.length) { c.strokeStyle = col; c.lineWidth = 2; c.beginPath(); ah.forEach((p, i) => (i ? c.lineTo(X(p[0]), Y(p[3])) : c.moveTo(X(p[0]), Y(p[3])))); c.stroke(); }
  if (v.p && S.tick.launched) {
    c.fillStyle = col; c.beginPath(); c.arc(X(dNow), Y(v.p[2]), 5, 0, 2 * Math.PI); c.fill();
    c.strokeStyle = "#fff"; c.stroke();
  }
  let minClr = Infinity;
  ah.forEach((p, i) => { const r = roofs[fl.length + i]; if (r > 0) minClr = Math.min(minClr, p[3] - r); });
  $("ptitle").innerHTML = `altitude profile: <b style="color:${col}">${esc(v.name)}</b> · ` +
    (v.p ? `flown (white) / planned ahead (colour) over the roofs · now ${fmt(v.p[2], 1)} m, roof below ${fmt(roofAt(v.p[0], v.p[1]), 0)} m`
      : "planned path over the roofs, no-fly zones red, scheduled ones orange") +
    (Number.isFinite(minClr) ? ` · least clearance above a roof ahead <b class="${minClr < 8 ? "bad" : ""}">${fmt(minClr, 1)} m</b>` : "");
}

// -- the frame loop --------------------------------------------------------------------------
let lastProfile = 0;
function frame(now) {
  if (S.lastRaf !== undefined) { S.rafGapMs.push(now - S.lastRaf); if (S.rafGapMs.length > 600) S.rafGapMs.shift(); }
  S.lastRaf = now;
  if (S.dirty) { S.dirty = false; draw(); }
  if (S.profileDirty && now - lastProfile > 250) { S.profileDirty = false; lastProfile = now; drawProfile(); }
  requestAnimationFrame(frame);
}

$("login-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const t = $("token").value.trim();
  if (t) start(t);
});
resize();
requestAnimationFrame(frame);
const initial = tokenFromFragment() || sessionStorage.getItem("gcs-planner-token");
if (initial) start(initial); else showLogin("");
window.addEventListener("hashchange", () => { const t = tokenFromFragment(); if (t) start(t); });
