// pap annotate: the browser side. The server does the geometry and the segmentation;
// this page shows the panorama (OpenSeadragon over the tile pyramid, wrapping at the seam),
// sends prompts in ERP image coordinates (pixel corners at integers) and shows the mask tiles.
// Every value from the server is put on the page as a text node (h() below), never as HTML: a dataset
// file is not trusted, and the server's Content-Security-Policy (script-src 'self') backs this up.
"use strict";

const $ = (sel) => document.querySelector(sel);

// The token came in the URL once and the server set its cookie: drop it from the address bar and the history.
(() => {
  const u = new URL(location.href);
  if (u.searchParams.has("token")) { u.searchParams.delete("token"); history.replaceState(history.state, "", u.pathname + u.search + u.hash); }
})();

// An element with attributes and children; strings become text nodes.
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") el.className = v; else if (k === "style") Object.assign(el.style, v); else el.setAttribute(k, v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined && c !== false) el.append(c instanceof Node ? c : String(c));
  return el;
}
const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs, text) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  if (text !== undefined) el.textContent = text;
  return el;
}
const list = (v) => (Array.isArray(v) ? v : []);
const S = {
  client: sessionStorage.getItem("pap-client") || Math.random().toString(36).slice(2, 12),
  mode: "annotate", rows: [], progress: {}, scene: null, reviewRound: 1,
  id: null, item: null, version: 0, draft: null, questions: [],
  tool: "pos", viewer: null, image: null, mask: null, maskRev: -1,
  drag: null, busy: false, maskOpacity: $("#opacity").value / 100,
};
sessionStorage.setItem("pap-client", S.client);
$("#annotator").value = localStorage.getItem("pap-annotator") || "";
$("#annotator").addEventListener("change", (e) => localStorage.setItem("pap-annotator", e.target.value.trim()));

// ------------------------------------------------------------------ HTTP
async function api(method, url, body, extra) {
  const headers = Object.assign({ "X-Client": S.client, "X-Annotator": $("#annotator").value.trim() }, extra || {});
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(url, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const data = r.headers.get("content-type")?.includes("json") ? await r.json() : null;
  if (!r.ok) { const e = new Error((data && data.detail) || r.statusText); e.status = r.status; e.data = data; throw e; }
  return { data, etag: r.headers.get("etag") };
}
const versionOf = (etag) => parseInt(String(etag).replace(/\D/g, ""), 10);

function message(text, kind, buttons) {
  const m = $("#message");
  m.className = kind || "";
  m.textContent = text || "";
  for (const [label, fn] of buttons || []) { const b = document.createElement("button"); b.textContent = label; b.onclick = fn; m.appendChild(b); }
}

// ------------------------------------------------------------------ lists
async function loadList() {
  const { data } = await api("GET", "/api/items");
  S.rows = data.items; S.progress = data.progress; S.reviewRound = data.review_round;
  $("#round").textContent = `round ${S.reviewRound}`;
  renderLists();
}

function visibleRows() {
  return S.rows.filter((r) => (S.mode === "review" ? r.needs_review : true));
}

function renderLists() {
  const scenes = $("#scenes"); scenes.replaceChildren();
  let done = 0, total = 0, review = 0;
  for (const [scene, p] of Object.entries(S.progress)) {
    done += p.done; total += p.total;
    const pending = S.rows.filter((r) => r.scene === scene && r.needs_review).length;
    review += pending;
    const li = h("li", {},
      h("span", {}, scene, h("div", { class: "bar" }, h("i", { style: { width: `${(100 * p.done) / Math.max(1, p.total)}%` } }))),
      h("span", { class: "muted" }, `${p.done}/${p.total}${S.mode === "review" ? ` · ${pending} to review` : ""}`));
    li.title = `to do ${p.todo}, annotated ${p.annotated}, approved ${p.approved}, flagged ${p.flagged}, rejected ${p.rejected}`;
    li.classList.toggle("on", scene === S.scene);
    li.onclick = () => { S.scene = scene === S.scene ? null : scene; renderLists(); };
    scenes.appendChild(li);
  }
  $("#overall").textContent = S.mode === "review" ? `${review} to review` : `${done} done / ${total - done} left`;
  const items = $("#items"); items.replaceChildren();
  const rows = visibleRows().filter((r) => !S.scene || r.scene === S.scene);
  $("#items-title").textContent = `${S.mode === "review" ? "To review" : "Samples"} (${rows.length})`;
  for (const r of rows) {
    const li = h("li", {},
      h("span", {}, r.object, h("br"), h("span", { class: "muted small" }, `${r.scene_id} · ${r.questions} q${r.pseudo ? " · pseudo-label" : ""}`)),
      h("span", { class: `badge ${r.status}` }, r.status));
    li.dataset.id = r.id;
    li.classList.toggle("on", r.id === S.id);
    li.onclick = () => openItem(r.id);
    items.appendChild(li);
  }
}

function renderSkipped(skipped) {
  $("#skipped-box").hidden = !skipped.length;
  $("#skipped-title").textContent = `Skipped (${skipped.length}): malformed files`;
  $("#skipped").replaceChildren(...skipped.map((s) => h("li", {}, s)));
}

// ------------------------------------------------------------------ viewer
function makeViewer() {
  S.viewer = OpenSeadragon({
    // The canvas drawer, never the HTML one: in OSD 6 a wrapped copy of a tile shares the tile's cache record
    // (its key comes from the wrapped column), and the HTML drawer keeps one DOM element per record, so the
    // element sits wherever the last copy was drawn (tile 1/0_0 at x 1.0..1.5, the left half black at Fit).
    element: $("#viewer"), showNavigationControl: false, wrapHorizontal: true, drawer: "canvas",
    gestureSettingsMouse: { clickToZoom: false, dblClickToZoom: false, flickEnabled: false },
    zoomPerScroll: 1.25, animationTime: 0.35, maxZoomPixelRatio: 6, visibilityRatio: 0, imageLoaderLimit: 8,
    immediateRender: false, blendTime: 0.1, preserveImageSizeOnResize: true,
  });
  const v = S.viewer;
  v.addHandler("canvas-click", onClick);
  v.addHandler("canvas-nonprimary-press", (e) => { if (e.button === 2) addPoint(e.position, 0); });
  v.addHandler("canvas-press", onPress);
  v.addHandler("canvas-drag", onDrag);
  v.addHandler("canvas-release", onRelease);
  v.addHandler("update-viewport", drawMarks);
  v.addHandler("animation", drawMarks);
  // The mask's opacity is applied tile by tile (see maskSource). The canvas drawer draws every tile one pixel
  // larger than it is (so opaque tiles leave no gap); the semi-transparent mask would be blended twice in that
  // pixel, a line along each tile edge. So each mask tile is clipped to its own bounds, on whole device pixels
  // (neighbours share the edge: every pixel is drawn once). The drawer restores the context after the tile.
  v.addHandler("tile-drawing", (e) => {
    if (!e.tiledImage.source.isMask) return;
    const ctx = e.context, b = e.tile.bounds, ib = e.tiledImage.getBounds(true), r = OpenSeadragon.pixelDensityRatio;
    const px = (x, y) => S.viewer.viewport.pixelFromPointNoRotate(new OpenSeadragon.Point(ib.x + x * ib.width, ib.y + y * ib.width), true);
    const a = px(b.x, b.y), c = px(b.x + b.width, b.y + b.height);
    const x0 = Math.round(a.x * r), y0 = Math.round(a.y * r), x1 = Math.round(c.x * r), y1 = Math.round(c.y * r);
    const src = e.rendered.canvas, sb = e.tile.sourceBounds;
    ctx.globalAlpha *= S.maskOpacity;
    ctx.drawImage(src, 0, 0, sb ? Math.min(sb.width, src.width) : src.width, sb ? Math.min(sb.height, src.height) : src.height, x0, y0, x1 - x0, y1 - y0);
    ctx.globalAlpha = 0;  // the drawer's own drawImage that follows draws nothing
  });
  $("#viewer").addEventListener("contextmenu", (e) => e.preventDefault());
}

function pyramidSource(url) {
  const it = S.item, maxLevel = Math.ceil(Math.log2(Math.max(it.width, it.height)));
  return {
    width: it.width, height: it.height, tileSize: it.tile, tileOverlap: 0,
    minLevel: maxLevel - (it.levels - 1), maxLevel,
    getTileUrl: (level, x, y) => url(maxLevel - level, x, y),
  };
}

// The mask layer draws straight onto the canvas, like the panorama: the canvas drawer routes an upper image
// with transparency or opacity < 1 through a scratch canvas that it clears and blends only inside the image's
// own bounds (x 0..1), which drops every wrapped mask tile. So its tiles are declared opaque (their PNG alpha
// still blends, drawImage keeps it) and its opacity is the tile-drawing handler's globalAlpha.
function maskSource(url) {
  return Object.assign(pyramidSource(url), { isMask: true, hasTransparency: () => false });
}

function openImage() {
  const id = S.id;
  S.mask = null; S.maskRev = -1;
  S.viewer.open({ tileSource: pyramidSource((k, x, y) => `/api/items/${id}/tiles/${k}/${x}_${y}.jpg`), success: (e) => { S.image = e.item; showMask(); } });
}

function showMask() {
  if (!S.image || !S.draft || S.draft.rev === S.maskRev) return;
  const rev = S.draft.rev, id = S.id, old = S.mask;
  S.maskRev = rev;
  S.viewer.addTiledImage({
    tileSource: maskSource((k, x, y) => `/api/items/${id}/draft/${S.client}/${rev}/${k}/${x}_${y}.png`),
    x: 0, y: 0, width: 1,
    success: (e) => {
      if (S.maskRev !== rev) { S.viewer.world.removeItem(e.item); return; }
      S.mask = e.item;
      const drop = () => { if (old) S.viewer.world.removeItem(old); };
      e.item.getFullyLoaded() ? drop() : e.item.addOnceHandler("fully-loaded-change", drop);
    },
  });
}

// Page position <-> ERP image coordinates (x may leave [0, W) on the wrapped copies).
const toImage = (pos) => S.image.viewerElementToImageCoordinates(pos);
const toElement = (x, y) => S.image.imageToViewerElementCoordinates(new OpenSeadragon.Point(x, y));

function screenToImageRadius(r) {
  const a = toImage(new OpenSeadragon.Point(0, 0)), b = toImage(new OpenSeadragon.Point(r, 0));
  return Math.abs(b.x - a.x);
}

function contextDeg() {
  const b = S.viewer.viewport.getBounds();
  return Math.max(10, Math.min(120, 0.6 * 360 * b.width));
}

// ------------------------------------------------------------------ gestures
function onClick(e) {
  if (!e.quick || !S.image || S.drag) return;
  if (S.tool === "pos" || S.tool === "neg") { e.preventDefaultAction = true; addPoint(e.position, S.tool === "pos" ? 1 : 0); }
  if (S.tool === "brush" || S.tool === "erase") { e.preventDefaultAction = true; stroke([toImage(e.position)]); }
}

function onPress(e) {
  if (!S.image) return;
  const shift = e.originalEvent && e.originalEvent.shiftKey;
  if (S.tool === "box" || shift) S.drag = { kind: "box", start: toImage(e.position), end: toImage(e.position) };
  else if (S.tool === "brush" || S.tool === "erase") S.drag = { kind: "stroke", points: [toImage(e.position)] };
}

function onDrag(e) {
  if (!S.drag) return;
  e.preventDefaultAction = true;
  const p = toImage(e.position);
  if (S.drag.kind === "box") S.drag.end = p; else S.drag.points.push(p);
  drawMarks();
}

function onRelease() {
  const d = S.drag;
  if (!d) return;
  setTimeout(() => { S.drag = null; drawMarks(); }, 0);
  if (d.kind === "box") {
    const x0 = Math.min(d.start.x, d.end.x), x1 = Math.max(d.start.x, d.end.x), y0 = Math.min(d.start.y, d.end.y), y1 = Math.max(d.start.y, d.end.y);
    if (Math.abs(x1 - x0) > 2 && Math.abs(y1 - y0) > 2) run("prompt", { box: [x0, y0, x1, y1] });
  } else if (d.points.length > 1) stroke(d.points);
}

function addPoint(pos, label) {
  if (!S.image) return;
  const p = toImage(pos);
  if (p.y < 0 || p.y > S.item.height) return;
  run("prompt", { point: [p.x, p.y], label, context_deg: contextDeg() });
}

function stroke(points) {
  const radius = screenToImageRadius(+$("#brush-size").value);
  run("brush", { points: points.map((p) => [p.x, p.y]), radius, erase: S.tool === "erase" });
}

async function run(what, body) {
  if (!S.id || S.busy) return;
  S.busy = true; $("#busy").hidden = false;
  try {
    const { data } = await api("POST", `/api/items/${S.id}/draft/${what}`, body);
    setDraft(data);
  } catch (err) {
    if (err.status === 404 && String(err.message).includes("working mask")) { await newDraft("saved"); message("the server restarted: your working mask was reset", "err"); }
    else message(err.message, "err");
  } finally { S.busy = false; $("#busy").hidden = true; }
}

function setDraft(d, fresh) {
  S.draft = d;
  setDirty(!fresh);
  const pct = (100 * d.mask_fraction).toPrecision(3);
  $("#maskinfo").textContent = d.mask_pixels ? `mask ${d.mask_pixels.toLocaleString()} px (${pct}%)` : "no mask yet";
  $("#maskinfo").dataset.pixels = d.mask_pixels;
  $("#undo").disabled = !d.can_undo;
  showMask(); drawMarks();
}

async function newDraft(start) { const { data } = await api("POST", `/api/items/${S.id}/draft`, { start }); setDraft(data, true); }

// Unsaved changes: the Save button says so, and leaving the page asks first.
function setDirty(on) { S.dirty = on; $("#save").textContent = on ? "Save *" : "Save"; $("#save").title = on ? "unsaved changes (Ctrl+S)" : "Ctrl+S"; }
window.addEventListener("beforeunload", (e) => { if (S.dirty) e.preventDefault(); });

// Points, the box and the stroke being drawn, in screen space over the viewer (repeated across the seam).
function drawMarks() {
  const marks = $("#marks"), v = $("#viewer");
  marks.setAttribute("viewBox", `0 0 ${v.clientWidth} ${v.clientHeight}`);
  marks.style.top = v.offsetTop + "px"; marks.style.height = v.clientHeight + "px";
  if (!S.image || !S.item) { marks.replaceChildren(); return; }
  const W = S.item.width, out = [];
  const copies = (x, y, f) => { for (const k of [-1, 0, 1]) { const p = toElement(x + k * W, y); if (p.x > -50 && p.x < v.clientWidth + 50) f(p); } };
  const d = S.draft;
  if (d && d.box) {
    const [x0, y0, x1, y1] = d.box;
    for (const k of [-1, 0, 1]) {
      const a = toElement(x0 + k * W, y0), b = toElement(x1 + k * W, y1);
      out.push(svg("rect", { x: a.x, y: a.y, width: b.x - a.x, height: b.y - a.y, fill: "none", stroke: "#ffbe00", "stroke-width": 2, "stroke-dasharray": "6 4" }));
    }
  }
  if (d) d.points.forEach(([x, y], i) => copies(x, y, (p) => {
    const c = d.labels[i] ? "#35d07f" : "#ff5a5f";
    out.push(svg("circle", { cx: p.x, cy: p.y, r: 7, fill: c, stroke: "#000", "stroke-width": 2 }));
    out.push(svg("text", { x: p.x, y: p.y + 4, "text-anchor": "middle", "font-size": 11, "font-weight": 700, fill: "#000" }, d.labels[i] ? "+" : "−"));
  }));
  const g = S.drag;
  if (g && g.kind === "box") {
    const a = toElement(Math.min(g.start.x, g.end.x), Math.min(g.start.y, g.end.y)), b = toElement(Math.max(g.start.x, g.end.x), Math.max(g.start.y, g.end.y));
    out.push(svg("rect", { x: a.x, y: a.y, width: b.x - a.x, height: b.y - a.y, fill: "rgba(255,190,0,.12)", stroke: "#ffbe00", "stroke-width": 2 }));
  }
  if (g && g.kind === "stroke") {
    const pts = g.points.map((p) => toElement(p.x, p.y)).map((p) => `${p.x},${p.y}`).join(" ");
    out.push(svg("polyline", { points: pts, fill: "none", stroke: S.tool === "erase" ? "#ff5a5f" : "#ffbe00", "stroke-opacity": 0.6, "stroke-width": 2 * $("#brush-size").value, "stroke-linecap": "round", "stroke-linejoin": "round" }));
  }
  marks.replaceChildren(...out);
}

// ------------------------------------------------------------------ the sample
async function openItem(id) {
  if (S.dirty && id !== S.id && !confirm("Leave this sample without saving its mask?")) return;
  let got;
  try { got = await api("GET", `/api/items/${id}`); } catch (err) {
    message(err.message, "err");
    if (err.status === 422) { await refreshSkipped(); await loadList(); }
    return;
  }
  const { data, etag } = got;
  S.id = id; S.item = data; S.version = versionOf(etag);
  setQuestions(data.state);
  renderSample();
  await newDraft("saved");
  openImage();
  renderLists();
  message("");
}

function setQuestions(state) {
  S.questions = list(state.questions).map((q) => ({ text: String(q.text), original: typeof q.original === "string" ? q.original : null, decision: String(q.decision), models: list(q.models).map(String) }));
  $("#object").value = state.object;
}

function renderSample() {
  const it = S.item, st = it.state;
  $("#empty-note").hidden = true; $("#panel").hidden = false;
  const models = list(st.models);
  $("#sample-title").replaceChildren(h("b", {}, st.object), " ", h("span", { class: `badge ${it.status}` }, it.status),
    h("span", { class: "where" }, `${st.scene_type} / ${st.scene_id} · ${it.width}×${it.height} · version ${S.version}${models.length ? " · proposed by " + models.join(", ") : ""}`));
  const flags = list(st.reviews).filter((r) => r.verdict === "flag");
  $("#flagnote").hidden = it.status !== "flagged";
  if (it.status === "flagged" && flags.length) $("#flagnote").textContent = `Flagged by ${flags.at(-1).who}: ${flags.at(-1).note}`;
  $("#annotate-actions").hidden = S.mode === "review";
  $("#review-actions").hidden = S.mode !== "review";
  renderQuestions();
  const entries = list(st.history).slice().reverse().map((e) => h("li", {}, `${e.when} · ${e.who} · ${e.action}${e.note ? " · " + e.note : ""}${Array.isArray(e.prompts) ? ` · ${e.prompts.length} prompt(s)` : ""}`));
  $("#history").replaceChildren(...(entries.length ? entries : [h("li", {}, "nothing yet")]));
}

function renderQuestions() {
  const ol = $("#questions"); ol.replaceChildren();
  S.questions.forEach((q, i) => {
    const edited = q.decision !== "rejected" && q.original && q.text.trim() !== q.original;
    const shown = edited ? "edited" : q.decision;
    const ta = h("textarea", { rows: 2 });
    const li = h("li", {}, ta, h("div", { class: "qrow" },
      h("button", { "data-d": "accepted" }, "Accept"), h("button", { "data-d": "rejected" }, "Reject"),
      h("span", { class: "muted" }, q.models.length ? q.models.join(", ") : q.original ? "" : "added"),
      h("span", { class: "state" }, shown)));
    li.className = shown;
    ta.value = q.text;
    ta.oninput = () => { q.text = ta.value; if (q.decision === "pending") q.decision = "accepted"; const e = q.original && q.text.trim() !== q.original; li.className = q.decision === "rejected" ? "rejected" : e ? "edited" : q.decision; li.querySelector(".state").textContent = li.className; };
    li.querySelectorAll("button").forEach((b) => (b.onclick = () => { q.decision = b.dataset.d; renderQuestions(); }));
    ol.appendChild(li);
  });
}

function nextItem() {
  const rows = visibleRows();
  const want = (r) => (S.mode === "review" ? r.needs_review : r.status === "todo" || r.status === "flagged");
  const i = rows.findIndex((r) => r.id === S.id);
  const next = rows.slice(i + 1).find(want) || rows.find((r) => want(r) && r.id !== S.id);
  if (next) openItem(next.id); else message(S.mode === "review" ? "nothing left to review" : "nothing left to do", "ok");
}

async function write(what, body) {
  try {
    const { data, etag } = await api("POST", `/api/items/${S.id}/${what}`, body, { "If-Match": `"v${S.version}"` });
    S.version = versionOf(etag); S.item.state = data.state; S.item.status = data.status;
    if (what === "save") setDirty(false);
    setQuestions(data.state); renderSample();
    await loadList();
    message(`${what === "save" ? "saved" : what === "reject" ? "rejected" : "recorded"} (version ${S.version})`, "ok");
    return true;
  } catch (err) {
    if (err.status === 409) {
      const theirs = err.data.state;
      message(`${err.message}.`, "err", [
        ["Load theirs", () => openItem(S.id)],
        [`Keep mine over v${theirs.version}`, () => { S.version = theirs.version; message("version updated: press the button again to overwrite", "err"); }],
      ]);
    } else message(err.message, "err");
    return false;
  }
}

// ------------------------------------------------------------------ controls
function setTool(t) { S.tool = t; document.querySelectorAll("#tools button").forEach((b) => b.classList.toggle("on", b.dataset.tool === t)); }
document.querySelectorAll("#tools button").forEach((b) => (b.onclick = () => setTool(b.dataset.tool)));
document.querySelectorAll("#modes button").forEach((b) => (b.onclick = () => {
  S.mode = b.dataset.mode;
  document.querySelectorAll("#modes button").forEach((x) => x.classList.toggle("on", x === b));
  renderLists(); if (S.item) renderSample();
}));
$("#undo").onclick = () => run("undo");
$("#clear").onclick = () => run("clear");
$("#home").onclick = () => S.viewer.viewport.goHome();
$("#opacity").oninput = (e) => { S.maskOpacity = e.target.value / 100; S.viewer.forceRedraw(); };
$("#add-q").onclick = () => { S.questions.push({ text: "", original: null, decision: "accepted", models: [] }); renderQuestions(); $("#questions li:last-child textarea").focus(); };
$("#accept-all").onclick = () => { S.questions.forEach((q) => { if (q.decision === "pending") q.decision = "accepted"; }); renderQuestions(); };
$("#save").onclick = () => write("save", { questions: S.questions, object: $("#object").value });
$("#reject").onclick = () => { const reason = prompt("Why is this object rejected? (ambiguous, not visible, ...)"); if (reason !== null) write("reject", { reason }); };
$("#next").onclick = nextItem;
$("#next-review").onclick = nextItem;
$("#approve").onclick = async () => { if (await write("review", { verdict: "approve", note: $("#review-note").value })) { $("#review-note").value = ""; nextItem(); } };
$("#flag").onclick = async () => { if (await write("review", { verdict: "flag", note: $("#review-note").value })) { $("#review-note").value = ""; nextItem(); } };
document.addEventListener("keydown", (e) => {
  if ((e.ctrlKey || e.metaKey) && e.key === "s") { e.preventDefault(); if (S.mode === "annotate") $("#save").click(); return; }
  if (e.target.matches("input, textarea")) return;
  const keys = { p: "pos", n: "neg", b: "box", r: "brush", e: "erase", h: "pan" };
  if (keys[e.key]) setTool(keys[e.key]);
  else if (e.key === "z" || ((e.ctrlKey || e.metaKey) && e.key === "z")) run("undo");
  else if (e.key === "0") S.viewer.viewport.goHome();
});

// For tests and scripts: where an ERP image point is on the page.
window.app = {
  S,
  imageToPage(x, y) { const p = toElement(x, y), r = $("#viewer").getBoundingClientRect(); return { x: r.left + p.x, y: r.top + p.y }; },
  // Tiles loaded, no request in flight, and the view at rest (not animating towards a new zoom or centre).
  ready() {
    const vp = S.viewer.viewport;
    const still = Math.abs(vp.getZoom(true) - vp.getZoom(false)) < 1e-9 && vp.getCenter(true).distanceTo(vp.getCenter(false)) < 1e-9;
    return !!(still && S.image && S.image.getFullyLoaded() && (!S.mask || S.mask.getFullyLoaded()) && !S.busy && S.maskRev === (S.draft && S.draft.rev));
  },
};

async function refreshSkipped() { const { data } = await api("GET", "/api/info"); renderSkipped(list(data.skipped)); }

(async function main() {
  makeViewer();
  const { data } = await api("GET", "/api/info");
  $("#dataset").textContent = data.shown_as;
  $("#dataset").title = data.dataset;
  renderSkipped(list(data.skipped));
  if (!$("#annotator").value) $("#annotator").placeholder = data.user;
  await loadList();
  const wanted = new URLSearchParams(location.search).get("item");
  if (wanted) openItem(wanted);
})();
