// qjulia explore: the page. Holds the scene (Scene.to_dict form) and the orbit angles, sends
// them over the WebSocket on every change, shows the frames the server renders (coarse while
// moving, full when the view rests). No build step, no libraries.
"use strict";

const $ = (id) => document.getElementById(id);
const S = { scene: null, orbit: [0, 0], quality: null, initial: null, cam: null, cmap: null };
let ws = null, gen = 0, shownGen = -1, pendingMeta = null, lastFull = null, sendQueued = false;
let viewUrl = null;

function clamp(x, lo, hi) { return Math.min(hi, Math.max(lo, x)); }
function fmt(x, n = 3) { return Number(x).toFixed(n).replace(/\.?0+$/, "") || "0"; }
function deepCopy(x) { return JSON.parse(JSON.stringify(x)); }
function esc(text) {   // text as HTML, nothing interpreted
  const d = document.createElement("div"); d.textContent = String(text); return d.innerHTML;
}

// ---------------------------------------------------------------- the connection
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = "blob";
  ws.onopen = () => { $("conn").textContent = "connected"; requestView(); };
  ws.onclose = () => { $("conn").textContent = "disconnected (reload the page)"; };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const m = JSON.parse(ev.data);
      if (m.type === "frame") pendingMeta = m;
      else if (m.type === "error") { if (m.gen === gen || m.gen === null) $("error").textContent = m.message; }
      return;
    }
    const m = pendingMeta; pendingMeta = null;
    if (!m || m.gen < shownGen) return;   // older than what is shown: stale
    shownGen = m.gen;
    if (viewUrl) URL.revokeObjectURL(viewUrl);
    viewUrl = URL.createObjectURL(ev.data);
    const img = $("view");
    img.src = viewUrl;
    img.dataset.level = m.level; img.dataset.gen = m.gen;
    img.dataset.width = m.width; img.dataset.height = m.height;
    S.cam = m.camera;
    if (S.scene.camera.distance === "auto" && m.gen === gen) {   // the server framed it: keep that
      S.scene.camera.distance = m.camera.distance;
      S.scene.camera.position = m.camera.position;
    }
    if (m.level === "full") lastFull = ev.data;
    if (m.gen === gen) $("error").textContent = (m.warnings || []).join("; ");
    let q = m.quality ? `, quality: ssaa ${m.quality.ssaa}, ${m.quality.iterations} it` : "";
    $("frame-info").textContent = `${m.level} ${m.width}x${m.height} in ${Math.round(m.ms)} ms, ` +
      `${m.iterations} iterations, ${Math.round(100 * m.hit_fraction)}% on the set${q}`;
    document.body.dataset.frames = (Number(document.body.dataset.frames || 0) + 1).toString();
    document.body.dataset.lastLevel = m.level;
  };
}

function requestView() {   // at most one request per animation frame
  if (sendQueued) return;
  sendQueued = true;
  requestAnimationFrame(() => {
    sendQueued = false;
    if (!ws || ws.readyState !== WebSocket.OPEN) return;
    gen += 1;
    ws.send(JSON.stringify({ type: "view", gen, scene: S.scene, orbit: S.orbit, quality: S.quality }));
    showControls();
  });
}

// ---------------------------------------------------------------- the map of c
const cmapImg = new Image();
function cmapXY(re, im) {
  const c = $("cmap"), [r0, r1] = S.cmap.re, [i0, i1] = S.cmap.im;
  return [(re - r0) / (r1 - r0) * c.width, (i1 - im) / (i1 - i0) * c.height];
}
function cmapC(x, y) {
  const c = $("cmap"), [r0, r1] = S.cmap.re, [i0, i1] = S.cmap.im;
  return [r0 + x / c.width * (r1 - r0), Math.max(0, i1 - y / c.height * (i1 - i0))];
}
function drawMap() {
  const cv = $("cmap"), g = cv.getContext("2d");
  g.clearRect(0, 0, cv.width, cv.height);
  if (cmapImg.complete) g.drawImage(cmapImg, 0, 0, cv.width, cv.height);
  const c = S.scene.julia.c, im = Math.hypot(c[1], c[2], c[3]);
  const [x, y] = cmapXY(c[0], im);
  g.strokeStyle = "#e02030"; g.lineWidth = 2;
  g.beginPath(); g.arc(x, y, 5, 0, 2 * Math.PI); g.stroke();
}
let kindBusy = false, kindNext = null;
function askKind(re, im, setLabel) {   // connected or dust, from the server (one request at a time)
  if (kindBusy) { kindNext = [re, im, setLabel]; return; }
  kindBusy = true;
  fetch(`/api/kind?re=${re}&im=${im}`).then((r) => r.json()).then((k) => {
    const word = k.dust ? "dust" : "connected";
    $("hover").textContent = `c = (${fmt(re)}, ${fmt(im)}, 0, 0): ${word}, R(c) = ${fmt(k.escape_radius, 2)}`;
    if (setLabel) { $("kind").textContent = word; $("kind").className = "kind " + word; }
  }).finally(() => {
    kindBusy = false;
    if (kindNext) { const a = kindNext; kindNext = null; askKind(...a); }
  });
}
function escapeRadius(c) { return 0.5 + Math.sqrt(0.25 + Math.hypot(...c)); }
function setC(re, im) {
  const c = S.scene.julia.c, n = Math.hypot(c[1], c[2], c[3]);
  const dir = n > 1e-12 ? [c[1] / n, c[2] / n, c[3] / n] : [1, 0, 0];   // keep the turn of Im c
  const nc = [re, im * dir[0], im * dir[1], im * dir[2]].map((v) => Number(v.toFixed(6)));
  S.scene.julia.c = nc;
  const R = escapeRadius(nc);
  S.scene.julia.bailout = Math.max(S.scene.julia.bailout, R + 1e-9, 2);
  S.scene.julia.slice = clamp(S.scene.julia.slice, -0.95 * R, 0.95 * R);
  askKind(nc[0], Math.hypot(nc[1], nc[2], nc[3]), true);
  drawMap();
  requestView();
}
function mapEvents() {
  const cv = $("cmap");
  let down = false;
  const at = (ev) => { const r = cv.getBoundingClientRect();
    return cmapC((ev.clientX - r.left) * cv.width / r.width, (ev.clientY - r.top) * cv.height / r.height); };
  cv.addEventListener("pointerdown", (ev) => { down = true; cv.setPointerCapture(ev.pointerId); setC(...at(ev)); });
  cv.addEventListener("pointermove", (ev) => { const [re, im] = at(ev);
    if (down) setC(re, im); else askKind(re, im, false); });
  const up = () => { down = false; };
  cv.addEventListener("pointerup", up); cv.addEventListener("pointercancel", up);
}

// ---------------------------------------------------------------- the view: orbit, pan, zoom
function viewEvents() {
  const st = $("stage"), pts = new Map();
  let mode = null, last = null;
  const center = () => { const a = [...pts.values()];
    return [a.reduce((s, p) => s + p[0], 0) / a.length, a.reduce((s, p) => s + p[1], 0) / a.length]; };
  const spread = () => { const a = [...pts.values()]; return a.length < 2 ? 0 : Math.hypot(a[0][0] - a[1][0], a[0][1] - a[1][1]); };
  st.addEventListener("contextmenu", (ev) => ev.preventDefault());
  st.addEventListener("pointerdown", (ev) => {
    st.setPointerCapture(ev.pointerId);
    pts.set(ev.pointerId, [ev.clientX, ev.clientY]);
    mode = pts.size >= 2 ? "pinch" : (ev.button === 2 || ev.shiftKey ? "pan" : "orbit");
    last = { c: center(), d: spread() };
  });
  st.addEventListener("pointermove", (ev) => {
    if (!pts.has(ev.pointerId)) return;
    pts.set(ev.pointerId, [ev.clientX, ev.clientY]);
    const c = center(), dx = c[0] - last.c[0], dy = c[1] - last.c[1];
    if (mode === "orbit") {
      S.orbit = [S.orbit[0] - 0.4 * dx, clamp(S.orbit[1] + 0.4 * dy, -89.9, 89.9)];
    } else {
      pan(dx, dy);
      if (mode === "pinch") { const d = spread(); if (last.d > 0 && d > 0) zoom(last.d / d); last.d = d; }
    }
    last.c = c;
    requestView();
  });
  const up = (ev) => { pts.delete(ev.pointerId); if (pts.size === 0) mode = null;
    else { mode = pts.size >= 2 ? "pinch" : "orbit"; last = { c: center(), d: spread() }; } };
  st.addEventListener("pointerup", up); st.addEventListener("pointercancel", up);
  st.addEventListener("wheel", (ev) => { ev.preventDefault(); zoom(Math.exp(0.0015 * ev.deltaY)); requestView(); },
                      { passive: false });
}
function zoom(k) {
  const cam = S.scene.camera;
  if (cam.distance === "auto") return;   // until the server has framed it
  cam.distance = clamp(cam.distance * k, 1e-3, 1e5);
}
function pan(dx, dy) {   // move look_at in the view plane by the drag (CSS pixels)
  if (!S.cam || !S.cam.right) return;
  const cam = S.scene.camera, img = $("view");
  if (cam.distance === "auto") return;
  const h = img.getBoundingClientRect().height || 1;
  const upp = 2 * cam.distance * Math.tan(S.cam.view_fov * Math.PI / 360) / h;
  cam.look_at = cam.look_at.map((v, i) => v - dx * upp * S.cam.right[i] + dy * upp * S.cam.up_vector[i]);
}

// ---------------------------------------------------------------- the controls
function basisAngle(b) {   // the turn of x towards k of a basis [[cos,0,0,sin],[0,1,0,0],[0,0,1,0]], else null
  if (!b) return 0;
  const ok = Math.abs(b[0][1]) + Math.abs(b[0][2]) < 1e-9 && Math.abs(b[1][1] - 1) < 1e-9 && Math.abs(b[2][2] - 1) < 1e-9;
  return ok ? Math.atan2(b[0][3], b[0][0]) * 180 / Math.PI : null;
}
function lightAngles(d) {
  const n = Math.hypot(...d);
  return [Math.atan2(d[0], -d[1]) * 180 / Math.PI, Math.asin(d[2] / n) * 180 / Math.PI];
}
function showControls() {
  const j = S.scene.julia, r = S.scene.render;
  if (document.activeElement !== $("c")) $("c").value = j.c.map((v) => fmt(v, 6)).join(", ");
  const R = escapeRadius(j.c);
  $("slice").min = -0.95 * R; $("slice").max = 0.95 * R; $("slice").value = j.slice; $("slice-v").value = fmt(j.slice);
  const a = basisAngle(j.basis);
  $("rot").value = a === null ? 0 : a; $("rot-v").value = a === null ? "custom" : fmt(a, 1) + "°";
  $("orbit-v").value = `${fmt(S.orbit[0], 0)}°, ${fmt(S.orbit[1], 0)}°`;
  $("material").value = r.material; $("shadows").value = r.shadows; $("ao").value = r.ao;
  $("fog").value = r.fog; $("fog-v").value = fmt(r.fog, 2); $("glow").value = r.glow; $("glow-v").value = fmt(r.glow, 2);
  const la = lightAngles(S.scene.light[0].direction);
  $("light-az").value = la[0]; $("light-el").value = la[1];
  $("iters-auto").checked = j.iterations === "auto";
  $("iters").disabled = j.iterations === "auto";
  if (j.iterations !== "auto") $("iters").value = j.iterations;
  $("size").value = String(r.width);
  drawMap();
}
function controls() {
  const on = (id, ev, fn) => $(id).addEventListener(ev, (e) => { fn(e.target); requestView(); });
  for (const m of S.materials) $("material").add(new Option(m, m));
  for (const q of S.qualities) $("quality").add(new Option(q, q));
  on("c", "change", (el) => {
    const v = el.value.split(/[ ,;]+/).filter((s) => s.length).map(Number);
    if (v.length === 4 && v.every(Number.isFinite)) { S.scene.julia.c = v;
      S.scene.julia.bailout = Math.max(S.scene.julia.bailout, escapeRadius(v) + 1e-9, 2);
      askKind(v[0], Math.hypot(v[1], v[2], v[3]), true); }
    else $("error").textContent = "c: expected four numbers";
  });
  on("slice", "input", (el) => { S.scene.julia.slice = Number(el.value); });
  on("rot", "input", (el) => { const t = Number(el.value) * Math.PI / 180;
    S.scene.julia.basis = [[Math.cos(t), 0, 0, Math.sin(t)], [0, 1, 0, 0], [0, 0, 1, 0]]; });
  on("material", "change", (el) => { S.scene.render.material = el.value;
    for (const k of ["base_color", "background", "background_top", "ambient", "diffuse", "specular", "shininess"]) delete S.scene.render[k]; });
  on("shadows", "change", (el) => { S.scene.render.shadows = el.value; });
  on("ao", "change", (el) => { S.scene.render.ao = el.value; });
  on("fog", "input", (el) => { S.scene.render.fog = Number(el.value); });
  on("glow", "input", (el) => { S.scene.render.glow = Number(el.value); });
  const light = () => { const az = Number($("light-az").value) * Math.PI / 180, el = Number($("light-el").value) * Math.PI / 180;
    S.scene.light[0].direction = [Math.sin(az) * Math.cos(el), -Math.cos(az) * Math.cos(el), Math.sin(el)].map((v) => Number(v.toFixed(6))); };
  on("light-az", "input", light); on("light-el", "input", light);
  on("iters-auto", "change", (el) => { S.scene.julia.iterations = el.checked ? "auto" : Number($("iters").value) || 12; });
  on("iters", "change", (el) => { S.scene.julia.iterations = clamp(Math.round(Number(el.value)) || 12, 1, 1000); });
  on("quality", "change", (el) => { S.quality = el.value || null; });
  on("size", "change", (el) => { S.scene.render.width = S.scene.render.height = Number(el.value); });
  on("fit", "click", () => { S.scene.camera.distance = "auto"; });
  on("reset", "click", () => { const i = deepCopy(S.initial); S.scene.camera = i.scene.camera; S.orbit = i.orbit; });
  $("save-toml").addEventListener("click", saveToml);
  $("save-png").addEventListener("click", savePng);
  $("export").addEventListener("click", exportPrint);
}

// ---------------------------------------------------------------- save and export
function download(url, name) {
  const a = document.createElement("a");
  a.href = url; a.download = name || ""; document.body.appendChild(a); a.click(); a.remove();
}
async function postJSON(url, body) {
  const r = await fetch(url, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || r.statusText);
  return j;
}
async function saveToml() {
  try {
    const j = await postJSON("/api/save", { name: $("name").value, scene: S.scene, orbit: S.orbit });
    $("saved").textContent = `saved ${j.file} in the output folder`;
    download(j.url, j.file);
  } catch (e) { $("saved").textContent = "save: " + e.message; }
}
function savePng() {
  const blob = lastFull;
  if (!blob) { $("saved").textContent = "no full frame yet: let the view rest"; return; }
  const url = URL.createObjectURL(blob);
  download(url, ($("name").value || "scene").replace(/\.png$/i, "") + ".png");
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  $("saved").textContent = "saved the view as PNG";
}
let job = null;
async function exportPrint() {
  const num = (id) => Number($(id).value);
  const body = { name: ($("name").value || "print").replace(/\.toml$/i, ""), scene: S.scene, orbit: S.orbit,
    resolution: Math.round(num("res")),
    print: { size_mm: num("size-mm"), tolerance_mm: num("tol"), min_thickness_mm: num("thick"),
             hollow_mm: num("hollow"), flat_base: $("flat").checked } };
  $("report").innerHTML = ""; $("phase").textContent = "starting"; $("progress").value = 0;
  try {
    job = (await postJSON("/api/export", body)).id;
  } catch (e) { $("phase").textContent = "export: " + e.message; return; }
  $("export").disabled = true; $("cancel").disabled = false;
  poll(job);
}
$("cancel").addEventListener("click", () => { if (job) fetch(`/api/jobs/${job}/cancel`, { method: "POST" }); });
async function poll(id) {
  let st;
  try { st = await (await fetch(`/api/jobs/${id}`)).json(); }
  catch (e) { setTimeout(() => poll(id), 1000); return; }
  const p = $("progress");
  if (st.total) { p.max = st.total; p.value = st.done; } else { p.removeAttribute("value"); }
  $("phase").textContent = `${st.state}: ${st.phase}` + (st.total ? ` ${st.done}/${st.total}` : "") + ` (${fmt(st.elapsed_s, 1)} s)`;
  if (st.state === "running") { setTimeout(() => poll(id), 250); return; }
  $("export").disabled = false; $("cancel").disabled = true;
  p.max = 1; p.value = st.state === "done" ? 1 : 0;
  if (st.state !== "done") { $("phase").textContent = `${st.state}: ${st.error}`; return; }
  $("phase").textContent = `done in ${fmt(st.elapsed_s, 1)} s: files in the output folder, exports/${id}/`;
  showReport(st.result);
}
function showReport(r) {
  const t = r.report, th = t.thickness, v = r.validation;
  const rows = [
    ["mesh", `${t.faces} faces, ${t.bodies} bod${t.bodies === 1 ? "y" : "ies"}, genus ${t.genus}`],
    ["size", t.size_xyz_mm.map((x) => fmt(x, 1)).join(" × ") + " mm, volume " + fmt(t.volume, 0) + " mm³"],
    ["walls", `1% thinner than ${fmt(th.p1_mm, 2)} mm, 5% than ${fmt(th.p5_mm, 2)} mm, thinnest ${fmt(th.min_mm, 2)} mm`],
    ["bed", `${fmt(t.bed_contact.area_mm2, 1)} mm² in ${t.bed_contact.islands} island(s)` + (t.flat_base ? " (flat base)" : "")],
  ];
  if (v && v.error) rows.push(["check", esc(v.error)]);
  else if (v) rows.push(["check", `<span class="${v.passed ? "pass" : "fail"}">${v.passed ? "PASS" : "FAIL"}</span> ` +
    `min IoU ${fmt(v.min_iou, 4)}, depth p95 ${fmt(v.max_depth_p95, 2)} vox (${v.views} views)`]);
  for (const w of t.warnings) rows.push(["note", esc(w)]);
  let html = '<button id="report-close" title="close">×</button><table>' + rows.map(([k, x]) => `<tr><td>${k}</td><td>${x}</td></tr>`).join("") + "</table>";
  if (r.preview_url) html += `<img id="preview" src="${r.preview_url}" title="the mesh, coloured by wall thickness (red: under ${r.preview_wall_mm} mm)">`;
  if (r.overlay_url) html += `<img id="overlay" src="${r.overlay_url}" title="mesh vs march: red march only, blue mesh only">`;
  html += "<div>" + Object.entries(r.urls).map(([k, u]) => `<a class="dl" id="dl-${k}" href="${u}" download>${k.toUpperCase()}</a>`).join("") + "</div>";
  $("report").innerHTML = html;
  $("report-close").addEventListener("click", () => { $("report").innerHTML = ""; });
  document.body.dataset.exported = "1";
}

// ---------------------------------------------------------------- start
async function start() {
  const st = await (await fetch("/api/state")).json();
  Object.assign(S, { scene: st.scene, orbit: st.orbit, cmap: st.cmap, materials: st.materials, qualities: st.qualities });
  if (!S.scene.camera.distance) S.scene.camera.distance = "auto";
  S.initial = deepCopy({ scene: st.scene, orbit: st.orbit });
  $("source").textContent = st.source || "";
  $("res").max = st.limits.max_resolution;
  $("size-mm").value = S.scene.print.size_mm; $("tol").value = S.scene.print.tolerance_mm;
  $("thick").value = S.scene.print.min_thickness_mm; $("hollow").value = S.scene.print.hollow_mm;
  $("flat").checked = S.scene.print.flat_base;
  $("res").value = Math.min(S.scene.mesh.resolution, st.limits.max_resolution);
  if (![256, 384, 512, 768, 1024].includes(S.scene.render.width)) $("size").add(new Option(S.scene.render.width));
  controls(); mapEvents(); viewEvents();
  const cv = $("cmap");
  cmapImg.onload = drawMap;
  cmapImg.src = `/api/cmap.png?w=${cv.width}&h=${cv.height}`;
  const c = S.scene.julia.c;
  askKind(c[0], Math.hypot(c[1], c[2], c[3]), true);
  showControls();
  connect();
}
start();
