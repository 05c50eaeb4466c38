// DART teleop operator console: shows what the console node sends, sends what the operator does.
// Keys are sent as they are held (KeyboardEvent.key by physical key, so Shift released before
// the letter never leaves a key stuck); the node maps them with dart_teleop.keymap. Blur, a
// hidden tab or a closed page release everything. Protocol: see dart_teleop/console/web.py.
"use strict";

const $ = (id) => document.getElementById(id);
const HEARTBEAT_MS = 100;
const stats = { frames: 0, decoded: 0, lastSeq: 0, shown: [], states: 0, errors: [], connected: false, sent: 0 };
window.consoleStats = stats; // read by the tests and the benchmark

let ws = null;
let bound = new Set(); // keys the node's table binds (from hello)
let limits = [0.2, 0.2, 0.2];
const held = new Map(); // KeyboardEvent.code -> KeyboardEvent.key, in press order
let pad = { axes: [], buttons: [] };
let padSent = "";

// --- connection ------------------------------------------------------------------------------
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws${location.search}`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { stats.connected = true; badge("link", "connected", "good"); sendKeys(); };
  ws.onclose = () => {
    stats.connected = false;
    badge("link", "disconnected: robot stopped", "bad");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    if (typeof event.data === "string") onText(JSON.parse(event.data));
    else onFrame(event.data);
  };
}

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(msg)); stats.sent += 1; }
}

function sendKeys() { send({ type: "keys", held: [...held.values()] }); }

// --- keyboard --------------------------------------------------------------------------------
function keyName(event) {
  // Ctrl+letter as the terminal types it (Ctrl-C is "\x03"), so the one table applies.
  if (event.ctrlKey && event.key.length === 1) {
    const c = event.key.toLowerCase().charCodeAt(0);
    if (c >= 97 && c <= 122) return String.fromCharCode(c - 96);
  }
  return event.key;
}

document.addEventListener("keydown", (event) => {
  const key = keyName(event);
  if (!bound.has(key) || event.altKey || event.metaKey) return;
  event.preventDefault();
  if (held.get(event.code) === key) return; // auto-repeat
  held.delete(event.code);
  held.set(event.code, key);
  sendKeys();
});

document.addEventListener("keyup", (event) => {
  if (held.delete(event.code)) sendKeys();
});

function releaseAll(why) {
  held.clear();
  sendKeys();
  if (pad.axes.length) { send({ type: "gamepad", axes: [], buttons: [] }); padSent = ""; }
  $("input").textContent = `released (${why})`;
}
window.addEventListener("blur", () => releaseAll("window lost focus"));
document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll("tab hidden"); });
window.addEventListener("pagehide", () => releaseAll("page closed"));

setInterval(() => {
  sendKeys();
  if (padSent) send(JSON.parse(padSent));
}, HEARTBEAT_MS);

// --- gamepad (W3C standard mapping; the node negates the axes to joy's sign) ----------------
function pollGamepad() {
  const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter((p) => p) : [];
  const gp = pads.find((p) => p.mapping === "standard") || pads[0];
  if (gp && document.hasFocus()) {
    const axes = gp.axes.slice(0, 16).map((a) => Math.round(a * 100) / 100);
    const buttons = gp.buttons.slice(0, 32).map((b) => Math.round(b.value * 100) / 100);
    const text = JSON.stringify({ type: "gamepad", axes, buttons });
    if (text !== padSent) { ws && ws.readyState === WebSocket.OPEN && ws.send(text); padSent = text; }
    pad = { axes, buttons };
    $("gamepad").textContent = `${gp.id.slice(0, 40)} (${gp.mapping || "non-standard"})`;
  } else if (pad.axes.length) {
    send({ type: "gamepad", axes: [], buttons: [] });
    pad = { axes: [], buttons: [] };
    padSent = "";
    $("gamepad").textContent = gp ? "page not focused: ignored" : "none";
  }
  requestAnimationFrame(pollGamepad);
}
requestAnimationFrame(pollGamepad);

// --- buttons ---------------------------------------------------------------------------------
for (const button of document.querySelectorAll("#buttons button")) {
  button.addEventListener("click", () => send({ type: "episode", key: button.dataset.key }));
}

// --- frames: the newest only; a frame arriving while one decodes replaces the waiting one ------
const canvas = $("camera");
const ctx = canvas.getContext("2d");
let decoding = false;
let waiting = null;

function onFrame(buffer) {
  stats.frames += 1;
  waiting = buffer;
  if (!decoding) decodeNext();
}

function decodeNext() {
  const buffer = waiting;
  waiting = null;
  if (!buffer) { decoding = false; return; }
  decoding = true;
  const view = new DataView(buffer);
  const length = view.getUint32(0);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, length)));
  const blob = new Blob([new Uint8Array(buffer, 4 + length)], { type: "image/jpeg" });
  createImageBitmap(blob).then((bitmap) => {
    if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
      canvas.width = bitmap.width;
      canvas.height = bitmap.height;
    }
    ctx.drawImage(bitmap, 0, 0);
    bitmap.close();
    const now = performance.timeOrigin + performance.now(); // ms, this machine's wall clock
    stats.decoded += 1;
    stats.lastSeq = header.seq;
    stats.shown.push([header.sec, header.nanosec, now, header.rx * 1000]);
    if (stats.shown.length > 2000) stats.shown.splice(0, 1000);
    $("frame-seq").textContent = header.seq;
    $("frame-stamp").textContent = (header.sec + header.nanosec * 1e-9).toFixed(2);
  }).catch((err) => error(`camera frame: ${err}`)).finally(decodeNext);
}

// --- state -----------------------------------------------------------------------------------
function onText(msg) {
  if (msg.type === "hello") {
    bound = new Set(msg.keys);
    limits = msg.limits;
    $("keyhelp").textContent = msg.key_help;
  } else if (msg.type === "state") {
    stats.states += 1;
    render(msg);
  } else if (msg.type === "error") {
    stats.errors.push(msg);
    error(`${msg.field}: ${msg.message}`);
  }
}

function error(text) {
  const box = $("error");
  box.textContent = text;
  box.classList.remove("hidden");
  clearTimeout(error.timer);
  error.timer = setTimeout(() => box.classList.add("hidden"), 5000);
}

function badge(id, text, kind) {
  const el = $(id);
  el.textContent = text;
  el.className = `badge ${kind || ""}`;
}

const fmt = (v, digits = 3) => (v === null || v === undefined ? "-" : (v >= 0 ? "+" : "") + v.toFixed(digits));

function renderBars(label, executed) {
  const box = $("bars");
  if (!box.children.length) {
    for (const name of ["vx", "vy", "wz"]) {
      box.insertAdjacentHTML("beforeend",
        `<div class="axis"><span class="name">${name}</span><div>` +
        `<div class="track"><div class="fill label"></div></div>` +
        `<div class="track"><div class="fill executed"></div></div></div>` +
        `<span class="num"></span></div>`);
    }
  }
  [...box.children].forEach((row, i) => {
    const fills = row.querySelectorAll(".fill");
    [label, executed].forEach((values, j) => {
      const v = values ? values[i] / limits[i] : 0;
      const w = Math.min(Math.abs(v), 1) * 50;
      fills[j].style.left = `${v >= 0 ? 50 : 50 - w}%`;
      fills[j].style.width = `${w}%`;
    });
    row.querySelector(".num").textContent =
      `${fmt(label && label[i])}\n${fmt(executed && executed[i])}`;
  });
}

function renderSigma(sigma, label, executed) {
  const names = ["vx", "vy", "wz"];
  const table = $("sigma");
  table.innerHTML = "<tr><th></th>" + names.map((n) => `<th>${n}</th>`).join("") + "</tr>" +
    names.map((n, i) => `<tr><th>${n}</th>` +
      [0, 1, 2].map((j) => `<td>${sigma ? sigma[i][j].toExponential(2) : "-"}</td>`).join("") +
      "</tr>").join("");
  // The (vx, vy) plane: vx up, vy left (the robot's frame seen from above); the box is the limits.
  const scale = 80 / limits[0];
  const at = (vx, vy) => [-vy * scale, -vx * scale];
  const lim = limits[0];
  let svg = `<rect x="-80" y="-80" width="160" height="160" fill="none" stroke="#9ca3af" stroke-dasharray="4 3"/>` +
    `<line x1="-80" y1="0" x2="80" y2="0" stroke="#e5e7eb"/><line x1="0" y1="-80" x2="0" y2="80" stroke="#e5e7eb"/>` +
    `<text x="0" y="-106" font-size="10" fill="#6b7280" text-anchor="middle">vx +${lim} m/s</text>` +
    `<text x="0" y="112" font-size="10" fill="#6b7280" text-anchor="middle">-${lim}</text>` +
    `<text x="-104" y="-2" font-size="10" fill="#6b7280" text-anchor="middle">vy</text>` +
    `<text x="-104" y="10" font-size="10" fill="#6b7280" text-anchor="middle">+${lim}</text>`;
  const center = label ? [label[0], label[1]] : [0, 0];
  if (sigma) {
    const a = sigma[0][0], b = sigma[0][1], c = sigma[1][1];
    const mid = (a + c) / 2, half = Math.sqrt(((a - c) / 2) ** 2 + b * b);
    const l1 = Math.max(mid + half, 0), l2 = Math.max(mid - half, 0);
    const angle = 0.5 * Math.atan2(2 * b, a - c); // of the major axis, from vx towards vy
    for (const k of [1, 2]) {
      const points = [];
      for (let t = 0; t <= 64; t += 1) {
        const th = (t / 64) * 2 * Math.PI;
        const u = k * Math.sqrt(l1) * Math.cos(th), v = k * Math.sqrt(l2) * Math.sin(th);
        const dx = u * Math.cos(angle) - v * Math.sin(angle);
        const dy = u * Math.sin(angle) + v * Math.cos(angle);
        points.push(at(center[0] + dx, center[1] + dy).map((p) => p.toFixed(2)).join(","));
      }
      svg += `<polygon points="${points.join(" ")}" fill="${k === 1 ? "#2563eb33" : "none"}" stroke="#2563eb" stroke-width="${k === 1 ? 1.2 : 0.7}"/>`;
    }
  }
  const dot = (p, color) => { const [x, y] = at(p[0], p[1]); return `<circle cx="${x}" cy="${y}" r="3.5" fill="${color}"/>`; };
  if (label) svg += dot(label, "#2563eb");
  if (executed) svg += dot(executed, "#ea580c");
  $("ellipse").innerHTML = svg;
}

function render(s) {
  renderBars(s.label, s.executed);
  renderSigma(s.sigma, s.label, s.executed);
  $("sigma-from").textContent = s.sigma_from ? `from ${s.sigma_from}` : "(none yet)";
  let noise = null;
  if (s.injector) noise = s.injector.noise_on;
  if (noise === null) badge("noise", "noise ? (no injector status)", "");
  else badge("noise", `noise ${noise ? "ON" : "off"}${s.injector ? ` (${s.injector.mode})` : ""}`, noise ? "warn" : "");
  $("injector").textContent = s.injector ? `${s.injector.mode}, noise ${s.injector.noise_on ? "on" : "off"}` : "no status";
  const e = s.episode;
  $("episode").textContent = e ? `${e.episode} (seed ${e.seed}): ${e.message}` : "-";
  $("step").textContent = e ? e.step : "-";
  $("success").textContent = `${s.success.succeeded} of ${s.success.finished} finished`;
  const r = s.recorder;
  if (!r) badge("recording", "no recorder", "");
  else if (r.paused) badge("recording", "recording paused", "warn");
  else badge("recording", r.message === "recording" ? "● recording" : `recorder: ${r.message}`,
    r.message === "recording" ? "bad" : "");
  $("recorder").textContent = r ? `${r.message}${r.paused ? ", paused" : ""}; publishers: ` +
    Object.entries(r.matched).map(([t, n]) => `${t.split("/").slice(-2).join("/")} ${n}`).join(", ") : "no status";
  const drops = r ? Object.entries(r.drops) : [];
  $("drops").textContent = r ? (drops.length ? drops.map(([k, n]) => `${k} ${n}`).join(", ") : "none reported") : "-";
  const t = s.teleop;
  $("teleop").textContent = t ? `${t.input} (source ${t.source}, ${t.labels} labels)` : "no status";
  // Every key's result (dart/teleop/key_results), newest last; else the teleop's latest.
  $("lastkey").textContent = s.keys && s.keys.length ? s.keys.join("\n")
    : (t && t.key ? `${t.key}: ${t.result}` : "-");
  $("paused").classList.toggle("hidden", !(t && t.paused));
  const c = s.console;
  if (!held.size) $("input").textContent = `${c.input}; speeds ${c.speeds[0].toFixed(2)} m/s, ${c.speeds[1].toFixed(2)} rad/s`;
  else {
    // Held keys that move nothing say why: the console's latch (held through a silence: press
    // again) or the teleop's (its console hold ran out: it waits for a release).
    const teleopLatched = Boolean(t && t.latched);
    const moving = c.command.some((v) => v !== 0) && !teleopLatched;
    $("input").textContent = `${[...held.values()].join(" ")} held -> ` +
      (moving ? c.command.map((v) => v.toFixed(2)).join(" ")
        : `stopped (${teleopLatched ? `teleop: ${t.input}` : c.input})`);
  }
  $("trainer").textContent = s.trainer ? `round ${s.trainer.round}: ${s.trainer.state}` : "-";
  if (s.camera) $("camera-info").textContent = `${s.camera.width}x${s.camera.height}, ${s.camera.rate.toFixed(1)} Hz from the sim`;
}

connect();
