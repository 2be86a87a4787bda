// r1det annotator page: the queue of images the robot asks about, a box editor (pointer events: mouse,
// touch and pen alike) and a live viewer. No build step, no library: plain DOM, SVG and fetch.
// Every coordinate of a box is in image pixels [x1, y1, x2, y2]; the SVG's viewBox is the image, so a
// pointer position maps to image pixels through the SVG's screen matrix. Edits move box sides by whole
// pixels (a proposed box left alone is sent back exactly as it came).
// About 500 lines in one file on purpose: the page has no build step, and one script keeps it that way.
"use strict";

const $ = (id) => document.getElementById(id);
const SVGNS = "http://www.w3.org/2000/svg";
const LABEL = /^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$/;  // the detector's rule for class names
const HANDLES = ["nw", "n", "ne", "e", "se", "s", "sw", "w"];

const state = {
  requests: [],      // open requests, in the order this page shows them
  current: null,     // the request being edited
  boxes: [], labels: [], selected: -1,
  adding: false, drag: null, scale: 1,
  classes: [], sent: null,
  viewing: false, frameIndex: -1,
};

// ---------------------------------------------------------------- server events
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  ws.onopen = () => setConnection(true);
  ws.onclose = () => { setConnection(false); setTimeout(connect, 1000); };
  ws.onmessage = (e) => onEvent(JSON.parse(e.data));
}

function onEvent(ev) {
  if (ev.type === "state") {
    state.requests = ev.requests;
    state.frameIndex = -1;
    setClasses(ev.classes);
    $("speech").replaceChildren();
    ev.speech.forEach(said);
    showStatus(ev.status);
    if (state.current && !state.requests.some((r) => r.id === state.current.id)) state.current = null;
  } else if (ev.type === "request") {
    state.requests.push(ev.request);
  } else if (ev.type === "withdrawn") {
    state.requests = state.requests.filter((r) => r.id !== ev.id);
    if (state.current && state.current.id === ev.id) {
      if (state.sent !== ev.id) notice(`Request ${ev.id} withdrawn: ${ev.why}`);
      state.current = null;
    }
  } else if (ev.type === "classes") {
    setClasses(ev.classes);
  } else if (ev.type === "speak") {
    said(ev.text);
  } else if (ev.type === "command") {
    spoken(ev);
  } else if (ev.type === "status") {
    showStatus(ev.status);
  }
  refresh();
}

function setConnection(ok) {
  const c = $("connection");
  c.textContent = ok ? "connected" : "disconnected";
  c.className = ok ? "ok" : "bad";
}

function notice(text) { const n = $("notice"); n.textContent = text; n.hidden = false; }
function showError(text) { const n = $("error"); n.textContent = text; n.hidden = !text; }

function said(text) {
  const li = document.createElement("li");
  li.textContent = text;
  $("speech").prepend(li);
  $("said").textContent = "robot: " + text;
}

function setClasses(classes) {
  state.classes = classes || [];
  $("class-list").replaceChildren(...state.classes.map((c) => Object.assign(document.createElement("option"), { value: c })));
  $("classes").replaceChildren(...state.classes.map((c) => {
    const b = document.createElement("button");
    b.textContent = c;
    b.dataset.label = c;
    onTap(b, () => { $("label").value = c; applyLabel(); });
    return b;
  }));
}

// ---------------------------------------------------------------- the queue
function refresh() {
  $("queue-count").textContent = String(state.requests.length);
  if (!state.current && state.requests.length) load(state.requests[0]);
  if (!state.requests.length) { state.current = null; $("editor").toggleAttribute("hidden", true); $("empty").hidden = false; }
  $("requests").replaceChildren(...state.requests.map((r) => {
    const li = document.createElement("li");
    li.textContent = `${r.id} (${r.labels.length} boxes) ${r.reason}`;
    li.dataset.id = r.id;
    if (state.current && r.id === state.current.id) li.className = "current";
    return li;
  }));
}

function load(req) {
  state.current = req;
  state.boxes = req.boxes.map((b) => b.slice());
  state.labels = req.labels.slice();
  state.selected = -1;
  state.sent = null;
  setAdding(false);
  showError("");
  const svg = $("editor");
  svg.setAttribute("viewBox", `0 0 ${req.width} ${req.height}`);
  const img = $("editor-image");
  img.setAttribute("width", String(req.width));
  img.setAttribute("height", String(req.height));
  img.setAttribute("href", req.image);
  svg.dataset.request = req.id;
  svg.toggleAttribute("hidden", false);  // an SVG element has no .hidden property
  $("empty").hidden = true;
  $("request-info").textContent = `${req.id}: ${req.width}x${req.height}, ${req.reason || "asked"}`;
  layout();
}

// The image as large as the stage allows: zoomed by a whole factor (image pixels stay on screen pixels),
// or shrunk to fit. Again when the window changes or the queue is shown (a hidden stage has no size).
function layout() {
  const req = state.current;
  const stage = $("stage");
  if (!req || !stage.clientWidth) return;
  const fit = Math.min((stage.clientWidth - 16) / req.width, (stage.clientHeight - 16) / req.height);
  state.scale = fit >= 1 ? Math.floor(fit) : Math.max(fit, 0.1);
  $("editor").setAttribute("width", String(req.width * state.scale));
  $("editor").setAttribute("height", String(req.height * state.scale));
  render();
}

// ---------------------------------------------------------------- drawing the boxes
function el(name, attrs) {
  const e = document.createElementNS(SVGNS, name);
  setAttrs(e, attrs);
  return e;
}

// The SVG nodes are updated in place, never replaced while a pointer is down on them: the target of a
// touch must stay in the document (Chromium's renderer crashes when a touched node is removed mid-gesture).
function render() {
  const group = $("boxes");
  while (group.children.length > state.boxes.length) group.lastChild.remove();
  while (group.children.length < state.boxes.length) {
    const g = el("g", {});
    g.append(el("rect", {}), el("text", {}));
    group.append(g);
  }
  state.boxes.forEach((b, i) => {
    const g = group.children[i];
    setAttrs(g, { class: i === state.selected ? "box selected" : "box", "data-index": i, "data-label": state.labels[i] });
    setAttrs(g.children[0], { x: b[0], y: b[1], width: b[2] - b[0], height: b[3] - b[1] });
    setAttrs(g.children[1], { x: b[0] + 3 / state.scale, y: b[1] + 16 / state.scale, "font-size": 15 / state.scale });
    g.children[1].textContent = state.labels[i];
  });
  const handles = $("handles");
  if (!handles.children.length) {
    for (const h of HANDLES) handles.append(el("rect", { class: "handle", "data-handle": h }));
  }
  handles.toggleAttribute("hidden", state.selected < 0);
  if (state.selected >= 0) {
    const [x1, y1, x2, y2] = state.boxes[state.selected];
    const coarse = matchMedia("(pointer: coarse)").matches;
    const s = (coarse ? 24 : 12) / state.scale;
    const xs = { w: x1, e: x2, "": (x1 + x2) / 2 }, ys = { n: y1, s: y2, "": (y1 + y2) / 2 };
    for (const r of handles.children) {
      const h = r.dataset.handle;
      const x = xs[h.replace(/[ns]/, "")], y = ys[h.replace(/[ew]/, "")];
      setAttrs(r, { x: x - s / 2, y: y - s / 2, width: s, height: s });
    }
  }
  $("delete").disabled = state.selected < 0;
  if (state.selected >= 0) $("label").value = state.labels[state.selected];
}

function setAttrs(e, attrs) {
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
}

function select(i) { state.selected = i; render(); }

function setAdding(on) {
  state.adding = on;
  $("add").classList.toggle("active", on);
  $("editor").classList.toggle("adding", on);
}

// ---------------------------------------------------------------- editing with pointers
function toImage(e) {
  const svg = $("editor");
  const p = svg.createSVGPoint();
  p.x = e.clientX;
  p.y = e.clientY;
  return p.matrixTransform(svg.getScreenCTM().inverse());
}

const clamp = (v, lo, hi) => Math.min(Math.max(v, lo), hi);

function onPointerDown(e) {
  if (!state.current || state.drag || e.button > 0) return;
  const p = toImage(e);
  const W = state.current.width, H = state.current.height;
  const target = e.target;
  if (state.adding) {
    const start = { x: clamp(Math.round(p.x), 0, W), y: clamp(Math.round(p.y), 0, H) };
    state.drag = { mode: "draw", start, end: start };
  } else if (target.dataset && target.dataset.handle) {
    state.drag = { mode: "resize", handle: target.dataset.handle, i: state.selected, start: p,
                   orig: state.boxes[state.selected].slice() };
  } else if (target.closest && target.closest("g.box")) {
    const i = Number(target.closest("g.box").dataset.index);
    select(i);
    state.drag = { mode: "move", i, start: p, orig: state.boxes[i].slice() };
  } else {
    select(-1);
    return;
  }
  state.drag.pointer = e.pointerId;
  $("editor").setPointerCapture(e.pointerId);
  e.preventDefault();
}

function onPointerMove(e) {
  const d = state.drag;
  if (!d || e.pointerId !== d.pointer) return;
  const p = toImage(e);
  const W = state.current.width, H = state.current.height;
  if (d.mode === "draw") {
    d.end = { x: clamp(Math.round(p.x), 0, W), y: clamp(Math.round(p.y), 0, H) };
    const r = $("rubber");
    const [x1, y1, x2, y2] = ordered(d.start, d.end);
    for (const [k, v] of Object.entries({ x: x1, y: y1, width: x2 - x1, height: y2 - y1 })) r.setAttribute(k, String(v));
    r.toggleAttribute("hidden", false);
    return;
  }
  const dx = Math.round(p.x - d.start.x), dy = Math.round(p.y - d.start.y);
  const o = d.orig, b = state.boxes[d.i];
  if (d.mode === "move") {
    const mx = clamp(dx, Math.min(0, -o[0]), Math.max(0, W - o[2]));
    const my = clamp(dy, Math.min(0, -o[1]), Math.max(0, H - o[3]));
    state.boxes[d.i] = [o[0] + mx, o[1] + my, o[2] + mx, o[3] + my];
  } else {
    if (d.handle.includes("w")) b[0] = clamp(o[0] + dx, 0, o[2] - 1);
    if (d.handle.includes("e")) b[2] = clamp(o[2] + dx, o[0] + 1, W);
    if (d.handle.includes("n")) b[1] = clamp(o[1] + dy, 0, o[3] - 1);
    if (d.handle.includes("s")) b[3] = clamp(o[3] + dy, o[1] + 1, H);
  }
  render();
}

function onPointerUp(e) {
  const d = state.drag;
  if (!d || e.pointerId !== d.pointer) return;
  state.drag = null;
  if (d.mode === "draw") {
    $("rubber").toggleAttribute("hidden", true);
    const [x1, y1, x2, y2] = ordered(d.start, d.end);
    setAdding(false);
    if (e.type === "pointerup" && x2 - x1 >= 2 && y2 - y1 >= 2) {
      state.boxes.push([x1, y1, x2, y2]);
      state.labels.push(nextLabel());
      select(state.boxes.length - 1);
    }
  }
}

function ordered(a, b) { return [Math.min(a.x, b.x), Math.min(a.y, b.y), Math.max(a.x, b.x), Math.max(a.y, b.y)]; }

function nextLabel() {
  const typed = $("label").value.trim();
  return LABEL.test(typed) ? typed : (state.classes[0] || "object");
}

function applyLabel() {
  const value = $("label").value.trim();
  const ok = LABEL.test(value);
  $("label").classList.toggle("invalid", !ok);
  if (!ok) { if (value) showError("a label is 1-64 letters, digits, '_', '.' or '-' (no spaces, no slash)"); return; }
  showError("");
  if (state.selected >= 0) { state.labels[state.selected] = value; render(); }
}

function deleteSelected() {
  if (state.selected < 0) return;
  state.boxes.splice(state.selected, 1);
  state.labels.splice(state.selected, 1);
  select(-1);
}

// ---------------------------------------------------------------- answers
async function send(boxes, labels) {
  const req = state.current;
  if (!req) return;
  const name = $("name").value.trim();
  localStorage.setItem("r1det-annotator-name", name);
  state.sent = req.id;
  let reply, body;
  try {
    reply = await fetch("/api/answer", { method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ request_id: req.id, annotator: name, boxes, labels }) });
    body = await reply.json();
  } catch (err) {
    state.sent = null;
    showError(`the answer did not reach the robot: ${err}`);
    return;
  }
  if (!reply.ok) {
    state.sent = null;
    showError(`refused (${reply.status}): ${body.error}`);
    return;
  }
  notice(`Sent ${body.boxes} boxes for ${req.id}. Thank you!`);
  state.requests = state.requests.filter((r) => r.id !== req.id);
  state.current = null;
  refresh();
}

function skip() {
  const req = state.current;
  if (!req) return;
  if (state.requests.length < 2) { notice("no other request to show"); return; }
  state.requests = state.requests.filter((r) => r.id !== req.id).concat([req]);
  state.current = null;
  refresh();
}

// A spoken command acts as the buttons do: "select" picks the next box, "label <name>" names the selected
// (or next added) box, "add" starts drawing one, then "delete", "done" (submit), "nothing", "skip".
function spoken(ev) {
  if (!state.current) return;
  const n = state.boxes.length;
  if (ev.command === "select" && n) select((state.selected + 1) % n);
  else if (ev.command === "label") { $("label").value = ev.label; applyLabel(); }
  else if (ev.command === "add") setAdding(true);
  else if (ev.command === "delete") deleteSelected();
  else if (ev.command === "done") send(state.boxes, state.labels);
  else if (ev.command === "nothing") send([], []);
  else if (ev.command === "skip") skip();
}

// ---------------------------------------------------------------- live viewer
async function frameLoop() {
  while (state.viewing) {
    let r;
    try {
      r = await fetch(`/api/frame?after=${state.frameIndex}`);
    } catch (err) {
      await new Promise((ok) => setTimeout(ok, 1000));
      continue;
    }
    if (r.status === 204) continue;
    if (!r.ok) { await new Promise((ok) => setTimeout(ok, 1000)); continue; }
    const index = Number(r.headers.get("X-Frame"));
    const seq = r.headers.get("X-Seq");
    const dets = JSON.parse(r.headers.get("X-Detections") || "null");
    const bitmap = await createImageBitmap(await r.blob());
    drawFrame(bitmap, dets);
    $("frame-info").textContent = `frame ${seq}` + (dets ? `, ${dets.labels.length} detections on frame ${dets.image_seq}` : "");
    $("frame").dataset.seq = seq;
    state.frameIndex = index;
    await new Promise((ok) => requestAnimationFrame(ok));  // the next frame once this one is on screen
  }
}

function drawFrame(bitmap, dets) {
  const c = $("frame");
  if (c.width !== bitmap.width || c.height !== bitmap.height) { c.width = bitmap.width; c.height = bitmap.height; }
  const live = $("live");
  const fit = Math.min((live.clientWidth - 16) / c.width, (live.clientHeight - 48) / c.height);
  c.style.width = `${c.width * (fit >= 1 ? Math.floor(fit) : fit)}px`;  // whole zoom, as the editor
  const g = c.getContext("2d");
  g.drawImage(bitmap, 0, 0);
  if (!dets) return;
  g.lineWidth = 2;
  g.font = "bold 15px system-ui, sans-serif";
  dets.boxes.forEach(([x1, y1, x2, y2], i) => {
    g.strokeStyle = "#42a5f5";
    g.strokeRect(x1, y1, x2 - x1, y2 - y1);
    const text = `${dets.labels[i]} ${dets.scores[i].toFixed(2)}`;
    g.fillStyle = "#000";
    g.fillRect(x1, Math.max(0, y1 - 18), g.measureText(text).width + 6, 18);
    g.fillStyle = "#fff";
    g.fillText(text, x1 + 3, Math.max(14, y1 - 4));
  });
}

// ---------------------------------------------------------------- the robot's state and counts
// ev.status: {robot: {state, step, steps, paused}, selector: {seen, asked, self_labelled},
// tracker: {answered, to_human}}, each with port, reachable and error; a peer not asked is absent.
const COUNTS = {
  selector: [["seen", "frames seen"], ["asked", "asked"], ["self_labelled", "self-labelled"]],
  tracker: [["answered", "answered from its tracks"], ["to_human", "sent to a human"]],
};

function showStatus(status) {
  const robot = status ? status.robot : undefined;
  const line = $("robot-state");
  line.textContent = robotLine(status, robot);
  line.className = robot && robot.error ? "bad" : "";
  line.dataset.state = robot && !robot.error ? robot.state : "";
  const rows = [];
  for (const [peer, fields] of Object.entries(COUNTS)) {
    const p = status ? status[peer] : undefined;
    if (!p) continue;
    const head = document.createElement("th");
    head.colSpan = 2;
    head.textContent = peer;
    rows.push(tableRow([head]));
    if (p.error) rows.push(countRow(peer, "error", p.error, ""));
    else fields.forEach(([key, label]) => rows.push(countRow(peer, key, label, String(p[key]))));
  }
  $("counts").replaceChildren(...rows);
}

function robotLine(status, robot) {
  if (!status) return "no status yet";
  if (!robot) return "robot: not asked (no manager_rpc)";
  if (robot.error) return `robot: ${robot.error}`;
  let text = `robot: ${robot.state.replaceAll("_", " ")}`;
  if (robot.steps) text += `, exploration step ${robot.step}/${robot.steps}`;
  if (robot.paused) text += `, paused (${robot.paused})`;
  return text;
}

function countRow(peer, key, label, value) {
  const name = document.createElement("td"), n = document.createElement("td");
  name.textContent = label;
  n.textContent = value;
  n.className = "n";
  if (key === "error") name.className = "bad";
  const tr = tableRow([name, n]);
  tr.dataset.count = `${peer}.${key}`;
  return tr;
}

function tableRow(cells) {
  const tr = document.createElement("tr");
  tr.append(...cells);
  return tr;
}

function show(view) {
  for (const tab of document.querySelectorAll(".tab")) tab.classList.toggle("active", tab.dataset.view === view);
  $("queue").hidden = view !== "queue";
  $("viewer").hidden = view !== "viewer";
  if (view === "queue") layout();
  const viewing = view === "viewer";
  if (viewing && !state.viewing) { state.viewing = true; frameLoop(); }
  state.viewing = viewing;
}

// ---------------------------------------------------------------- wiring
// A button acts when a pointer that went down on it comes up on it. Not on "click": a browser makes a
// click of a touch only when it judges the touch a tap (short, not a long press), so a slow finger, or a
// busy tablet, would lose it. Keyboard activation (Enter, Space) still comes as a click with detail 0.
function onTap(button, action) {
  let down = null;
  button.addEventListener("pointerdown", (e) => { down = e.pointerId; });
  button.addEventListener("pointercancel", () => { down = null; });
  button.addEventListener("pointerup", (e) => {
    const on = button.contains(document.elementFromPoint(e.clientX, e.clientY));
    if (down === e.pointerId && on && !button.disabled) action(e);
    down = null;
  });
  button.addEventListener("click", (e) => { if (e.detail === 0 && !button.disabled) action(e); });
}

function main() {
  const params = new URLSearchParams(location.search);
  $("name").value = params.get("name") || localStorage.getItem("r1det-annotator-name") || "web";
  if (params.has("token")) history.replaceState(null, "", "/");  // the cookie carries it from now on
  const svg = $("editor");
  svg.addEventListener("pointerdown", onPointerDown);
  svg.addEventListener("pointermove", onPointerMove);
  svg.addEventListener("pointerup", onPointerUp);
  svg.addEventListener("pointercancel", onPointerUp);
  onTap($("add"), () => setAdding(!state.adding));
  onTap($("delete"), deleteSelected);
  $("label").addEventListener("change", applyLabel);
  onTap($("submit"), () => send(state.boxes, state.labels));
  onTap($("nothing"), () => send([], []));
  onTap($("skip"), skip);
  onTap($("notice"), () => { $("notice").hidden = true; });
  for (const tab of document.querySelectorAll(".tab")) onTap(tab, () => show(tab.dataset.view));
  window.addEventListener("resize", () => { if (!state.drag) layout(); });
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement) return;
    if (e.key === "Delete" || e.key === "Backspace") deleteSelected();
    if (e.key === "Escape") { setAdding(false); select(-1); }
  });
  connect();
}

main();
