// sandwarp studio page: sends actions over the WebSocket, draws the frames the server streams.
// No build step; the page holds no state the server does not also hold.
"use strict";

const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");
const studio = { frames: 0, status: null, hello: null, files: {}, errors: [] };
window.studio = studio;  // read by the end-to-end test and handy in the console

let ws = null;
// Beyond loopback the studio needs the token of the URL it printed (?token=…) on every request.
const token = new URLSearchParams(location.search).get("token");
const withToken = (url) => token ? `${url}${url.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : url;
let imageSize = [128, 128];  // picture (H, W) in px: the coordinates of every action
let playing = true;
let view = "top";

function log(text, cls) {
  const line = document.createElement("div");
  line.textContent = text;
  if (cls) line.className = cls;
  $("log").prepend(line);
}

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
}

function slider(id, value, max) {
  const el = $(id);
  if (max !== undefined) el.max = max;
  el.value = value;
  const show = () => { $(id + "-v").textContent = el.value; };
  el.addEventListener("input", show);
  show();
}

function onHello(h) {
  studio.hello = h;
  imageSize = h.image_size;
  canvas.width = h.view_size[1];
  canvas.height = h.view_size[0];
  const d = h.defaults;
  slider("radius", d.radius, d.max_radius);
  slider("strength", d.strength);
  slider("rate", d.rate, d.max_rate);
  slider("safe", d.safe_radius, Math.max(...imageSize));
  $("process").disabled = !h.can_process;
  log(`connected: ${imageSize[1]}×${imageSize[0]} px picture on ${h.device}, ${h.fps} ticks per simulated second`);
}

let preparing = null;  // {stage, since} while the studio prepares the sand
setInterval(() => {
  if (preparing) {
    const secs = Math.round((performance.now() - preparing.since) / 1000);
    $("status").textContent = `preparing: ${preparing.stage} (${secs} s)`;
  }
}, 500);

function onPreparing(m) {
  preparing = { stage: m.stage, since: preparing ? preparing.since : performance.now() };
  log(`preparing: ${m.stage}`);
}

function onStatus(s) {
  preparing = null;
  studio.status = s;
  playing = s.playing;
  $("play").textContent = playing ? "pause" : "play";
  $("freeze").checked = s.freeze;
  $("status").textContent = `t = ${s.time.toFixed(3)} s · ${s.particles} particles · ${s.actions} actions · ` +
    `${s.fps.toFixed(1)} frames/s · ${s.process ? "drawing process" : (playing ? "running" : "paused")}`;
}

function onFile(f) {
  studio.files[f.kind] = f;
  let a = $("file-" + f.kind);
  if (!a) {
    a = document.createElement("a");
    a.id = "file-" + f.kind;
    $("files").append(a);
  }
  a.href = withToken(f.url);
  a.download = f.name;
  a.textContent = `download ${f.name}`;
  log(f.replay ? `wrote ${f.name}; replay: ${f.replay}` : `wrote ${f.name}`);
}

async function onFrame(data) {
  const bitmap = await createImageBitmap(new Blob([data], { type: "image/jpeg" }));
  if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
    canvas.width = bitmap.width;
    canvas.height = bitmap.height;
  }
  ctx.drawImage(bitmap, 0, 0);
  bitmap.close();
  studio.frames += 1;
}

function connect() {
  ws = new WebSocket(withToken(`ws://${location.host}/ws`));
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { onFrame(ev.data); return; }
    const m = JSON.parse(ev.data);
    if (m.type === "hello") { preparing = null; onHello(m); }
    else if (m.type === "preparing") onPreparing(m);
    else if (m.type === "status") onStatus(m);
    else if (m.type === "file") onFile(m);
    else if (m.type === "error") { studio.errors.push(m.message); log(m.message, "error"); }
    else if (m.type === "notice") log(m.message);
  };
  ws.onclose = () => {
    $("status").textContent = "disconnected: retrying…";
    setTimeout(connect, 1000);
  };
}

// -- the hand on the canvas: picture-pixel samples, sent at most once per animation frame -------

let down = false;
let pending = [];
let flushQueued = false;

function picturePoint(ev) {
  const r = canvas.getBoundingClientRect();
  const x = Math.min(Math.max((ev.clientX - r.left) / r.width, 0), 1) * imageSize[1];
  const y = Math.min(Math.max((ev.clientY - r.top) / r.height, 0), 1) * imageSize[0];
  return [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
}

function flush() {
  flushQueued = false;
  if (pending.length) send({ op: "pointer", phase: "move", points: pending.splice(0, 500) });
}

canvas.addEventListener("pointerdown", (ev) => {
  if (view !== "top") { log("switch to the top-down view to draw"); return; }
  canvas.setPointerCapture(ev.pointerId);
  down = true;
  pending = [];
  const tool = document.querySelector("input[name=tool]:checked").value;
  send({ op: "pointer", phase: "down", tool, points: [picturePoint(ev)], radius: +$("radius").value,
         strength: +$("strength").value, rate: +$("rate").value });
});
canvas.addEventListener("pointermove", (ev) => {
  if (!down) return;
  pending.push(picturePoint(ev));
  if (!flushQueued) { flushQueued = true; requestAnimationFrame(flush); }
});
function release(ev) {
  if (!down) return;
  down = false;
  flush();
  send({ op: "pointer", phase: "up", points: [] });
}
canvas.addEventListener("pointerup", release);
canvas.addEventListener("pointercancel", release);

// -- buttons -----------------------------------------------------------------------------------

$("play").onclick = () => send({ op: playing ? "pause" : "play" });
for (const op of ["undo", "reset", "process", "save_state", "export_edits", "export_video"]) {
  $(op).onclick = () => send({ op });
}
function sendFreeze() {
  send({ op: "freeze", on: $("freeze").checked, safe_radius: +$("safe").value,
         speed_threshold: studio.hello ? studio.hello.defaults.speed_threshold : 0.05 });
}
$("freeze").onchange = sendFreeze;
$("safe").onchange = () => { if ($("freeze").checked) sendFreeze(); };
$("mode").onchange = () => { view = $("mode").value; send({ op: "view", mode: view }); };

connect();
