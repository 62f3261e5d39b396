// probelight's page: the status as it changes, sessions, and relighting by dragging the light.
// Plain JavaScript, no libraries; everything it loads comes from the box.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { version: -1, mode: "", session: null, coverageCaptures: -1, lastSeen: -1, lastEvent: 0 };

// ---- tabs ----
for (const b of document.querySelectorAll("nav .tab")) {
  b.addEventListener("click", () => showTab(b.dataset.tab));
}
function showTab(name) {
  for (const b of document.querySelectorAll("nav .tab")) b.classList.toggle("on", b.dataset.tab === name);
  for (const p of document.querySelectorAll(".page")) p.classList.toggle("on", p.id === name);
  if (name === "sessions") loadSessions();
  if (name === "relight") loadRelightChoices();
}

// ---- status ----
// The box sends its status as server-sent events, one each time it changes; the browser
// reconnects by itself when the stream drops (the box restarting, the Wi-Fi gone a while).
function showStatus(s) {
  state.mode = s.mode;
  $("mode").textContent = s.mode === "view" ? "viewing " + (s.session || "") : "on the box";
  $("actions").hidden = !s.actions;
  if (s.mode === "serve" && s.version !== state.version) {
    state.version = s.version;
    $("state").textContent = s.state;
    $("count").textContent = s.taken;
    $("target").textContent = s.target;
    $("stored").textContent = s.stored;
    $("rejected").textContent = s.rejected;
    $("session").textContent = s.session;
    $("lit").textContent = Math.round(100 * s.lit_share) + " %";
    $("indicator").className = "dot " + s.indicator;
    $("indicator-text").textContent = s.indicator;
    if (s.stored !== state.lastSeen) {
      state.lastSeen = s.stored;
      $("coverage").src = "/api/coverage.png?v=" + s.version;
      if (s.stored > 0) $("last").src = "/api/last.jpg?v=" + s.version;
    }
    const list = $("events");
    for (const [n, line] of s.events) {
      if (n <= state.lastEvent) continue;
      state.lastEvent = n;
      const li = document.createElement("li");
      li.value = n;
      li.textContent = line;
      list.appendChild(li);
      list.scrollTop = list.scrollHeight;
    }
  }
}

function follow() {
  const events = new EventSource("/api/events");
  events.onmessage = (e) => showStatus(JSON.parse(e.data));
  events.onerror = () => {
    $("mode").textContent = "the box does not answer";
  };
}

async function act(path) {
  const r = await fetch(path, { method: "POST", headers: { "X-Token": $("token").value } });
  $("action-reply").textContent = r.status + " " + (await r.text());
}
$("start").addEventListener("click", () => act("/api/sweep/start"));
$("stop").addEventListener("click", () => act("/api/sweep/stop"));
$("train").addEventListener("click", () => act("/api/train"));
$("token").value = sessionStorage.getItem("token") || "";
$("token").addEventListener("change", () => sessionStorage.setItem("token", $("token").value));

// ---- sessions ----
async function loadSessions() {
  const list = await (await fetch("/api/sessions")).json();
  const box = $("session-list");
  box.textContent = "";
  for (const s of list) {
    const card = document.createElement("div");
    card.className = "card session" + (s.name === state.session ? " on" : "");
    const img = document.createElement("img");
    if (s.captures > 0) img.src = "/api/sessions/" + encodeURIComponent(s.name) + "/thumb.jpg";
    img.alt = s.name;
    const h = document.createElement("h2");
    h.textContent = s.name;
    const p = document.createElement("p");
    p.textContent = s.captures + " captures, " + s.width + "×" + s.height + ", " + (s.trained ? "trained, rank " + s.rank : "not trained");
    card.append(h, img, p);
    card.addEventListener("click", () => { pickSession(s.name); showDetail(s.name); });
    box.appendChild(card);
  }
  if (!state.session && list.length) pickSession(list.find((s) => s.trained)?.name || list[0].name);
}

async function showDetail(name) {
  const d = await (await fetch("/api/sessions/" + encodeURIComponent(name))).json();
  $("session-detail").hidden = false;
  $("detail-name").textContent = d.name;
  $("detail-ball").textContent = d.ball || "not calibrated yet (train it)";
  if (d.captures > 0) $("detail-thumb").src = "/api/sessions/" + encodeURIComponent(name) + "/thumb.jpg";
  drawLights(d.lights || []);
}

function drawLights(lights) {
  const c = $("lights"), g = c.getContext("2d"), r = c.width / 2 - 10;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#666";
  g.beginPath(); g.arc(c.width / 2, c.height / 2, r, 0, 2 * Math.PI); g.stroke();
  for (const l of lights) {
    const [x, y, z] = l.direction;
    const n = Math.hypot(x, y, z) || 1;
    g.fillStyle = z >= 0 ? "#f0b33c" : "#5a7dbb";
    g.beginPath();
    g.arc(c.width / 2 + r * x / n, c.height / 2 - r * y / n, 3, 0, 2 * Math.PI);
    g.fill();
  }
}

function pickSession(name) {
  state.session = name;
  for (const c of document.querySelectorAll(".session")) c.classList.toggle("on", c.querySelector("h2").textContent === name);
  const sel = $("relight-session");
  if (sel.value !== name) sel.value = name;
}

// ---- relight ----
const light = { u: -0.35, v: 0.45 };
let inFlight = false, pending = false, updates = 0, rateStart = 0;

async function loadRelightChoices() {
  const [sessions, maps] = await Promise.all([
    (await fetch("/api/sessions")).json(),
    (await fetch("/api/envmaps")).json(),
  ]);
  const sel = $("relight-session");
  sel.textContent = "";
  for (const s of sessions.filter((s) => s.trained)) sel.add(new Option(s.name, s.name));
  if (state.session && sessions.some((s) => s.name === state.session && s.trained)) sel.value = state.session;
  state.session = sel.value || null;
  const env = $("envmap");
  if (!env.options.length) for (const m of maps) env.add(new Option(m, m));
  drawSphere();
  requestRelight();
}

function direction() {
  const d2 = light.u * light.u + light.v * light.v;
  const z = Math.sqrt(Math.max(0, 1 - d2));
  return [light.u, light.v, $("behind").checked ? -z : z];
}

function colour() {
  const hex = $("colour").value;
  return [1, 3, 5].map((i) => (parseInt(hex.substr(i, 2), 16) / 255).toFixed(3));
}

function query(size, format) {
  const p = new URLSearchParams();
  if (document.querySelector("input[name=source]:checked").value === "envmap") {
    p.set("envmap", $("envmap").value);
    p.set("yaw", $("yaw").value);
    p.set("power", $("power").value);
  } else {
    p.set("light", direction().map((x) => x.toFixed(4)).join(","));
    p.set("spread", $("spread").value);
    p.set("colour", colour().join(","));
    p.set("power", $("power").value);
  }
  p.set("size", size);
  p.set("format", format);
  return p;
}

function relightUrl(size, format) {
  return "/api/sessions/" + encodeURIComponent(state.session) + "/relight?" + query(size, format);
}

// One request at a time; moves made meanwhile collapse into the next one.
function requestRelight() {
  if (!state.session) return;
  if (inFlight) { pending = true; return; }
  inFlight = true;
  send(fetch(relightUrl("preview", "jpg")));
  for (const f of ["png", "exr", "jpg"]) $("save-" + f).href = relightUrl("full", f);
  const q = query("preview", "jpg"); q.set("what", "probe");
  $("probe").src = "/api/sessions/" + encodeURIComponent(state.session) + "/relight?" + q;
}

async function send(request) {
  try {
    const r = await request;
    if (!r.ok) {
      $("warning").textContent = r.status + " " + (await r.text());
    } else {
      const blob = await r.blob();
      const old = $("relit").src;
      $("relit").src = URL.createObjectURL(blob);
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
      $("eta").textContent = r.headers.get("X-Eta");
      // Header values arrive percent-encoded (UTF-8 does not survive as header bytes).
      const text = (name) => decodeURIComponent(r.headers.get(name) || "");
      $("eta-by").textContent = "(" + text("X-Eta-By") + "; " + text("X-Sum-By") + ")";
      $("warning").textContent = text("X-Warning");
      $("ms").textContent = r.headers.get("X-Relight-Ms");
      updates += 1;
      $("updates").textContent = updates;
      const now = performance.now();
      if (updates === 1) rateStart = now;
      else $("rate").textContent = ((updates - 1) / ((now - rateStart) / 1000)).toFixed(1);
    }
  } catch (e) {
    $("warning").textContent = "the box does not answer";
  }
  inFlight = false;
  if (pending) { pending = false; requestRelight(); }
}

function drawSphere() {
  const c = $("sphere"), g = c.getContext("2d"), r = c.width / 2 - 6, cx = c.width / 2, cy = c.height / 2;
  g.clearRect(0, 0, c.width, c.height);
  const [x, y] = direction();
  const grad = g.createRadialGradient(cx + r * x, cy - r * y, 2, cx, cy, r * 1.6);
  grad.addColorStop(0, $("colour").value);
  grad.addColorStop(1, "#111");
  g.fillStyle = grad;
  g.beginPath(); g.arc(cx, cy, r, 0, 2 * Math.PI); g.fill();
  g.strokeStyle = "#888"; g.stroke();
  g.fillStyle = "#fff";
  g.beginPath(); g.arc(cx + r * x, cy - r * y, 5, 0, 2 * Math.PI); g.fill();
}

function dragTo(ev) {
  const c = $("sphere"), rect = c.getBoundingClientRect(), r = (c.width / 2 - 6) * rect.width / c.width;
  let u = (ev.clientX - rect.left - rect.width / 2) / r, v = -(ev.clientY - rect.top - rect.height / 2) / r;
  const n = Math.hypot(u, v);
  if (n > 0.999) { u /= n / 0.999; v /= n / 0.999; }
  light.u = u; light.v = v;
  document.querySelector("input[name=source][value=light]").checked = true;
  drawSphere();
  requestRelight();
}
let dragging = false;
$("sphere").addEventListener("pointerdown", (e) => { dragging = true; $("sphere").setPointerCapture(e.pointerId); dragTo(e); });
$("sphere").addEventListener("pointermove", (e) => { if (dragging) dragTo(e); });
$("sphere").addEventListener("pointerup", () => { dragging = false; });

for (const id of ["spread", "power", "yaw"]) {
  $(id).addEventListener("input", () => {
    $(id + "-v").textContent = id === "power" ? Number($(id).value).toFixed(2) : $(id).value + "°";
    requestRelight();
  });
}
for (const id of ["colour", "behind", "envmap", "relight-session"]) {
  $(id).addEventListener("input", () => {
    if (id === "relight-session") state.session = $(id).value;
    drawSphere();
    requestRelight();
  });
}
for (const r of document.querySelectorAll("input[name=source]")) r.addEventListener("change", requestRelight);

$("upload").addEventListener("change", () => {
  const file = $("upload").files[0];
  if (!file || !state.session) return;
  const kind = $("upload-ball").checked ? "ball" : "photo";
  inFlight = true;
  send(fetch("/api/sessions/" + encodeURIComponent(state.session) + "/relight?size=preview&format=jpg&kind=" + kind,
    { method: "POST", body: file }));
});

const start = new URLSearchParams(location.search).get("tab");
if (start) showTab(start);
follow();
