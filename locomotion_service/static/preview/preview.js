// The preview page: a session, its clip library, jobs, and the 3D player with its timeline.
// State a test (or a curious user) can read is on window.preview.state.
import { Api, saveSession, savedSession } from "./api.js";
import { Actor, ROLE_COLOURS, Stage } from "./player.js";
import { Timeline, fromAnalysis, fromReport, fromSynthesis } from "./timeline.js";

const CLIP_PLOTS = ["gait", "curves", "path"];
const STRETCH_PHASES = ["SS-MS", "MS-ES", "ES-SS"];
const $ = (selector) => document.querySelector(selector);

const state = { session: null, clips: [], jobs: [], view: null, job: null, plots: {}, path: [], errors: [],
  ready: false, timeline: null };
let api = null;
let stage = null;
let timeline = null;
let redrawPath = () => {};

function message(text, isError = true) {
  $("#message").textContent = text || "";
  $("#message").style.color = isError ? "#a02020" : "#2b6b2b";
  if (text && isError) state.errors.push(text);
}

function option(value, label) {
  const node = document.createElement("option");
  node.value = value;
  node.textContent = label;
  return node;
}

function button(label, onClick, className = "") {
  const node = document.createElement("button");
  node.type = "button";
  node.textContent = label;
  node.className = className;
  node.addEventListener("click", onClick);
  return node;
}

// --- session -----------------------------------------------------------------------------------
async function useSession(session) {
  api = new Api(session);
  try {
    await api.info();
  } catch (error) {
    api = null;
    saveSession(null);
    showSessionPanel();
    message(`That session cannot be used: ${error.message}`);
    return;
  }
  saveSession(session);
  state.session = { id: session.id };
  $("#session-label").textContent = `session ${session.id}`;
  $("#forget-session").hidden = false;
  $("#session-panel").hidden = true;
  $("#workspace").hidden = false;
  if (!stage) {
    stage = new Stage($("#viewport"), (frame) => onFrame(frame));
    window.preview.stage = stage;
    state.player = stage.state;
  }
  message("");
  const linked = openLinkedView();  // alongside the library listing
  await Promise.all([refreshClips(), refreshJobs(), linked]);
}

function showSessionPanel() {
  state.session = null;
  $("#session-label").textContent = "no session";
  $("#forget-session").hidden = true;
  $("#session-panel").hidden = false;
  $("#workspace").hidden = true;
}

// --- clips -------------------------------------------------------------------------------------
async function refreshClips() {
  state.clips = await api.clips();
  const list = $("#clip-list");
  list.replaceChildren();
  for (const clip of state.clips) {
    const item = document.createElement("li");
    item.dataset.clip = clip.id;
    const name = document.createElement("span");
    name.className = "name";
    name.textContent = clip.name;
    name.title = `${clip.name} (${clip.id})`;
    const meta = document.createElement("span");
    meta.className = "meta";
    meta.textContent = `${clip.frames} f · ${Math.round(clip.fps)} fps`;
    item.append(name, meta, button("Play", () => playClip(clip.id), "play-clip"),
      button("Delete", () => deleteClip(clip), "delete-clip"));
    if (state.view && state.view.kind === "clip" && state.view.id === clip.id) item.classList.add("active");
    list.append(item);
  }
  for (const select of document.querySelectorAll(".clip-select")) fillClipSelect(select);
  if (!$("#sources").children.length) addSourceRow();
  if (!$("#schedule").children.length) addSegmentRow();
  for (const select of document.querySelectorAll("#sources select, #schedule select")) fillClipSelect(select);
}

function fillClipSelect(select) {
  const chosen = select.value;
  select.replaceChildren(...state.clips.map((clip) => option(clip.id, clip.name)));
  if (state.clips.some((clip) => clip.id === chosen)) select.value = chosen;
}

async function uploadFiles(files) {
  for (const file of files) {
    message(`uploading ${file.name} ...`, false);
    try {
      await api.upload(file);
      message(`${file.name} added`, false);
    } catch (error) {
      message(`${file.name}: ${error.message}`);
    }
  }
  await refreshClips();
}

async function deleteClip(clip) {
  if (!window.confirm(`Delete the clip ${clip.name}?`)) return;
  try {
    await api.deleteClip(clip.id);
  } catch (error) {
    message(error.message);
  }
  await refreshClips();
}

async function playClip(id) {
  message("");
  const early = prefetched.get(id);
  prefetched.delete(id);
  const [clip, text] = await (early || Promise.all([api.clip(id), api.clipBvh(id)]));
  const actor = new Actor(text, { role: "clip", name: clip.name, analysis: clip.analysis });
  state.view = { kind: "clip", id, name: clip.name };
  state.job = null;
  redrawPath = () => {};
  stage.drawPath([]);
  $("#viewer-title").textContent = `${clip.name} — ${clip.frames} frames at ${clip.fps.toFixed(2)} fps, ${clip.joints} joints`;
  $("#layout-choice").hidden = true;
  stage.show([actor]);
  syncPlayButton();
  state.timeline = fromAnalysis(clip.analysis);
  timeline.render(state.timeline);
  legend([actor]);
  $("#quality").replaceChildren();
  document.querySelectorAll("#clip-list li").forEach((li) => li.classList.toggle("active", li.dataset.clip === id));
  if (isSynthesizeTab()) startPathDrawing(actor);
  await showPlots("clips", id, CLIP_PLOTS);
}

// --- jobs --------------------------------------------------------------------------------------
async function refreshJobs() {
  state.jobs = await api.jobs();
  const list = $("#job-list");
  list.replaceChildren();
  for (const job of state.jobs.slice().reverse()) {
    const item = document.createElement("li");
    item.dataset.job = job.id;
    const name = document.createElement("span");
    name.className = "name";
    name.textContent = `${job.kind} ${job.id}`;
    const meta = document.createElement("span");
    meta.className = "meta";
    meta.textContent = job.status;
    item.append(name, meta);
    if (job.status === "succeeded") item.append(button("Play", () => playJob(job.id), "play-job"));
    list.append(item);
  }
}

function clipName(id) {
  const clip = state.clips.find((c) => c.id === id);
  return clip ? clip.name : id;
}

function sourceRow() {
  const row = document.createElement("div");
  row.className = "source-row";
  const select = document.createElement("select");
  select.name = "source";
  fillClipSelect(select);
  if (state.clips.length > 1) select.selectedIndex = Math.min(1 + $("#sources").children.length, state.clips.length - 1);
  const weight = document.createElement("input");
  Object.assign(weight, { type: "range", min: "0.05", max: "1", step: "0.05", value: "1", name: "weight" });
  const shown = document.createElement("output");
  shown.textContent = "1.00";
  weight.addEventListener("input", () => { shown.textContent = Number(weight.value).toFixed(2); });
  row.append(select, weight, shown, button("×", () => row.remove()));
  return row;
}

function addSourceRow() {
  $("#sources").append(sourceRow());
}

function addSegmentRow() {
  const row = document.createElement("div");
  row.className = "segment-row";
  const select = document.createElement("select");
  select.name = "timing";
  fillClipSelect(select);
  const until = document.createElement("input");
  Object.assign(until, { type: "number", min: "0.05", max: "1", step: "0.05", placeholder: "until (end)", name: "until" });
  until.style.width = "7em";
  row.append(select, until, button("×", () => row.remove()));
  $("#schedule").append(row);
}

function buildStretchSliders() {
  const box = $("#stretch");
  for (const phase of STRETCH_PHASES) {
    const row = document.createElement("div");
    row.className = "stretch-row";
    const label = document.createElement("span");
    label.textContent = phase;
    const slider = document.createElement("input");
    Object.assign(slider, { type: "range", min: "0.5", max: "2", step: "0.05", value: "1" });
    slider.dataset.phase = phase;
    const shown = document.createElement("output");
    shown.textContent = "×1.00";
    slider.addEventListener("input", () => { shown.textContent = `×${Number(slider.value).toFixed(2)}`; });
    row.append(label, slider, shown);
    box.append(row);
  }
}

function transferRequest() {
  const form = $("#transfer-form");
  const timing = [...document.querySelectorAll("#sources .source-row")].map((row) => ({
    clip: row.querySelector("select").value, weight: Number(row.querySelector("input").value) }));
  const stretch = {};
  for (const slider of document.querySelectorAll("#stretch input")) {
    if (Number(slider.value) !== 1) stretch[slider.dataset.phase] = Number(slider.value);
  }
  const request = { kind: "transfer", input: form.input.value, timing, method: form.method.value,
    warp: form.warp.value, shift: form.shift.checked, scale: form.scale.checked, cycles: Number(form.cycles.value) || 1 };
  if (Object.keys(stretch).length) request.stretch = stretch;
  return request;
}

function synthesizeRequest() {
  const form = $("#synthesize-form");
  const rows = [...document.querySelectorAll("#schedule .segment-row")];
  const schedule = rows.map((row, index) => {
    const segment = { timing: row.querySelector("select").value };
    const until = Number(row.querySelector("input").value);
    if (index < rows.length - 1 && until > 0) segment.until = until;
    return segment;
  });
  return { kind: "synthesize", input: form.input.value, path: { points: state.path.map((p) => p.clip) }, schedule,
    foot_lock: form.foot_lock.checked };
}

async function startJob(request) {
  try {
    const accepted = await api.startJob(request);
    state.job = { id: accepted.id, status: accepted.status, progress: 0 };
    await refreshJobs();
    await watchJob(accepted.id);
  } catch (error) {
    message(`the job was not started: ${error.message}`);
  }
}

async function watchJob(id) {
  const box = $("#job-progress");
  box.hidden = false;
  for (;;) {
    const job = await api.job(id);
    state.job = { id, status: job.status, progress: job.progress, message: job.message };
    box.querySelector("progress").value = job.progress;
    box.querySelector("span").textContent = `${job.status} ${Math.round(job.progress * 100)}% ${job.message || ""}`;
    if (["succeeded", "failed", "cancelled"].includes(job.status)) {
      await refreshJobs();
      if (job.status === "succeeded") await playJob(id);
      else message(`job ${id} ${job.status}: ${job.error || ""}`);
      return;
    }
    await new Promise((resolve) => setTimeout(resolve, 250));
  }
}

function jobClips(job) {
  const params = job.params;
  let sources = [];
  if (job.kind === "transfer") {
    sources = typeof params.timing === "string" ? [params.timing] : (params.timing || []).map((t) => t.clip);
  } else if (job.kind === "synthesize") {
    const segments = Array.isArray(params.schedule) ? params.schedule : (params.schedule.segments || []);
    sources = segments.map((s) => (typeof s.timing === "string" ? s.timing : (s.timing[0] || {}).clip));
  }
  return { input: params.input, source: sources.find((id) => id && id !== params.input) || sources[0] || null };
}

async function loadClipActor(id, role) {
  const [clip, text] = await Promise.all([api.clip(id), api.clipBvh(id)]);
  return new Actor(text, { role, name: clip.name, analysis: clip.analysis });
}

async function playJob(id) {
  message("");
  const [job, report, text] = await Promise.all([api.job(id), api.report(id), api.resultBvh(id)]);
  const clips = jobClips(job);
  const actors = [];
  for (const [role, clipId] of [["input", clips.input], ["source", clips.source]]) {
    if (!clipId) continue;
    try {
      actors.push(await loadClipActor(clipId, role));
    } catch (error) {
      message(`the ${role} clip ${clipId} cannot be shown: ${error.message}`);
    }
  }
  // The output's key times come from the report (a transfer's), which also places its footprints.
  const frames = Number((/Frames:\s*(\d+)/.exec(text) || [0, 0])[1]);
  const frameTime = Number((/Frame Time:\s*([0-9.eE+-]+)/.exec(text) || [0, 1 / 30])[1]);
  const outputTimeline = job.kind === "synthesize" ? fromSynthesis(report, frames, 1 / frameTime)
    : fromReport(report, frames, 1 / frameTime);
  const output = new Actor(text, { role: "output", name: `${job.kind} result`,
    analysis: actors[0] ? { up_axis: actors[0].upAxis, leg_length: actors[0].legLength,
      rig: actors[0].analysis && actors[0].analysis.rig, stances: outputTimeline.stances } : null });
  actors.push(output);
  // A transfer's input and source loop over their cycles, restarting with the output: in step.
  const cycles = { input: report.input_cycle, source: (report.source_cycles || [])[0] };
  for (const actor of actors) {
    const cycle = cycles[actor.role];
    if (job.kind === "transfer" && cycle && cycle.end > cycle.start) actor.playRange(cycle.start, cycle.end);
  }
  state.view = { kind: "job", id, name: `${job.kind} ${id}` };
  state.job = { id, status: job.status, progress: 1, report };
  $("#viewer-title").textContent = `${job.kind} ${id}: ${actors.map((a) => `${a.role} ${a.name}`).join(", ")}`;
  $("#layout-choice").hidden = actors.length < 2;
  stage.state.layout = $("#layout").value;
  stage.show(actors);
  syncPlayButton();
  stage.pathListener = null;
  // A synthesis's path, drawn where the output walks it (again whenever the layout moves the output).
  const pathPoints = job.kind === "synthesize" && job.params.path && job.params.path.points;
  const scale = job.params.path && job.params.path.units === "leg" ? output.legLength : 1;
  redrawPath = () => stage.drawPath(pathPoints ? pathPoints.map(([a, b]) => output.scenePoint([a * scale, b * scale])) : []);
  redrawPath();
  state.timeline = outputTimeline;
  for (const segment of state.timeline.segments || []) segment.label = clipName(segment.label);
  timeline.render(state.timeline);
  legend(actors);
  if (report.quality) showQuality(report.quality, "Quality of the result");
  else showQuality(synthesisFigures(report), "What the synthesis measured (leg lengths, seconds)");
  await showPlots("jobs", id, reportPlots(report));
}

// The plots a report can draw (as locomotion.plots.report_kinds says): the phase plots need a transfer report.
function reportPlots(report) {
  const kinds = ["gait", "curves"];
  if (report.labels && report.input_phases) kinds.push("phases", "upper-body", "warp");
  kinds.push("path");
  if (report.quality && typeof report.quality === "object") kinds.push("quality");
  return kinds;
}

function legend(actors) {
  const box = $("#legend");
  box.replaceChildren();
  for (const actor of actors) {
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = ROLE_COLOURS[actor.role];
    box.append(swatch, document.createTextNode(`${actor.role === "clip" ? "" : `${actor.role}: `}${actor.name}`));
  }
}

function flatten(value, prefix = "", rows = []) {
  if (value && typeof value === "object" && !Array.isArray(value)) {
    for (const [key, inner] of Object.entries(value)) flatten(inner, prefix ? `${prefix} ${key}` : key, rows);
  } else if (typeof value === "number") {
    rows.push([prefix, Number.isInteger(value) ? String(value) : value.toFixed(3)]);
  } else if (typeof value === "string" || typeof value === "boolean") {
    rows.push([prefix, String(value)]);
  }
  return rows;
}

// What a synthesis report measured, for the figures table when the report has no quality block.
function synthesisFigures(report) {
  if (!("path_error" in report)) return null;
  const keys = ["walked_legs", "path_length_legs", "path_error", "end_distance_legs", "foot_skate", "seam_jumps"];
  return Object.fromEntries(keys.filter((key) => key in report).map((key) => [key, report[key]]));
}

// A report's quality block ({input, sources, output, phase_factors, most_compressed, most_stretched,
// warnings}): the measures side by side, input / sources / output, then the phase factors and the warnings.
function qualityTable(quality) {
  const columns = [["input", quality.input], ...(quality.sources || []).map((m, k) => [`source ${k + 1}`, m]),
    ["output", quality.output]].filter(([, m]) => m && typeof m === "object");
  const table = document.createElement("table");
  table.className = "quality-measures";
  table.createCaption().textContent = "Quality of the result";
  const head = table.createTHead().insertRow();
  for (const label of ["measure", ...columns.map(([name, m]) => m.name || name)]) {
    const cell = document.createElement("th");
    cell.textContent = label;
    head.append(cell);
  }
  const body = table.createTBody();
  const values = columns.map(([, m]) => Object.fromEntries(flatten(m)));
  const names = [...new Set(values.flatMap((v) => Object.keys(v)))].filter((name) => name !== "name");
  for (const name of names) {
    const row = body.insertRow();
    row.insertCell().textContent = name.replaceAll("_", " ");
    for (const v of values) row.insertCell().textContent = v[name] ?? "";
  }
  for (const [label, value] of flatten({ "phase factor": quality.phase_factors || {},
    "most compressed": quality.most_compressed || {}, "most stretched": quality.most_stretched || {} })) {
    const row = body.insertRow();
    row.insertCell().textContent = label.replaceAll("_", " ");
    const cell = row.insertCell();
    cell.colSpan = columns.length;
    cell.textContent = value;
  }
  return table;
}

function showQuality(quality, caption = "") {
  const box = $("#quality");
  box.replaceChildren();
  if (!quality) return;
  if (quality.input && quality.output) {
    box.append(qualityTable(quality));
    const warnings = document.createElement("ul");
    warnings.className = "quality-warnings";
    for (const warning of quality.warnings || []) warnings.append(Object.assign(document.createElement("li"),
      { textContent: warning }));
    if (!(quality.warnings || []).length) warnings.append(Object.assign(document.createElement("li"),
      { textContent: "no naturalness warnings" }));
    box.append(warnings);
    return;
  }
  const table = document.createElement("table");
  table.createCaption().textContent = caption;
  for (const [name, value] of flatten(quality)) {
    const row = table.insertRow();
    row.insertCell().textContent = name;
    row.insertCell().textContent = value;
  }
  box.append(table);
}

async function showPlots(owner, id, kinds) {
  const box = $("#plots");
  box.replaceChildren();
  state.plots = {};
  const view = state.view;
  await Promise.all(kinds.map(async (kind) => {
    const figure = document.createElement("figure");
    figure.dataset.kind = kind;
    const caption = document.createElement("figcaption");
    caption.textContent = kind;
    figure.append(caption);
    box.append(figure);
    try {
      const blob = await api.plot(owner, id, kind);
      if (state.view !== view) return;
      const image = document.createElement("img");
      image.alt = `${kind} plot`;
      image.src = URL.createObjectURL(blob);
      figure.prepend(image);
      state.plots[kind] = "ok";
    } catch (error) {
      caption.textContent = `${kind}: ${error.message}`;
      state.plots[kind] = error.status || "error";
    }
  }));
}

// --- player glue -------------------------------------------------------------------------------
function onFrame(frame) {
  const s = stage.state;
  $("#clock").textContent = `frame ${frame} / ${s.frames} · ${s.fps.toFixed(2)} fps · ${(frame / (s.fps || 1)).toFixed(2)} s`;
  if (timeline) timeline.setFrame(frame);
}

function syncPlayButton() {
  $("#play").textContent = stage.state.playing ? "Pause" : "Play";
}

function isSynthesizeTab() {
  return !$("#synthesize-form").hidden;
}

function startPathDrawing(actor) {
  state.path = [];
  stage.drawPath([]);
  $("#path-count").textContent = "0 points";
  stage.pathListener = (world) => {
    state.path.push({ x: world.x, z: world.z, clip: actor.groundPoint(world) });
    stage.drawPath(state.path);
    $("#path-count").textContent = `${state.path.length} points (on ${actor.name})`;
  };
}

function switchTab(id) {
  document.querySelectorAll(".tab").forEach((tab) => tab.classList.toggle("active", tab.dataset.tab === id));
  document.querySelectorAll(".job-form").forEach((form) => { form.hidden = form.id !== id; });
  if (id === "synthesize-form") {
    const input = $("#synthesize-form").input.value;
    if (input) playClip(input).catch((error) => message(error.message));
  } else {
    stage.pathListener = null;
    stage.drawPath([]);
  }
}

function wire() {
  $("#create-session").addEventListener("click", async () => {
    try {
      const created = await Api.createSession($("#with-examples").checked);
      await useSession(created);
    } catch (error) {
      message(`no session: ${error.message}`);
    }
  });
  $("#join-session").addEventListener("submit", (event) => {
    event.preventDefault();
    useSession({ id: $("#join-id").value.trim(), token: $("#join-token").value.trim() });
  });
  $("#forget-session").addEventListener("click", () => { saveSession(null); api = null; showSessionPanel(); });
  const zone = $("#drop-zone");
  zone.addEventListener("dragover", (event) => { event.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (event) => {
    event.preventDefault();
    zone.classList.remove("over");
    uploadFiles([...event.dataTransfer.files]);
  });
  $("#file-input").addEventListener("change", (event) => uploadFiles([...event.target.files]));
  $("#play").addEventListener("click", () => {
    stage.setPlaying(!stage.state.playing);
    syncPlayButton();
  });
  $("#layout").addEventListener("change", (event) => {
    stage.arrange(event.target.value);
    redrawPath();
  });
  $("#follow").addEventListener("change", (event) => { stage.state.follow = event.target.checked; });
  $("#speed").addEventListener("change", (event) => { stage.state.speed = Number(event.target.value) || 1; });
  document.addEventListener("keydown", (event) => {
    if (!stage || !stage.primary || event.target.closest("input, select, textarea, button")) return;
    if (event.key === " ") {
      event.preventDefault();
      stage.setPlaying(!stage.state.playing);
    } else if (event.key === "ArrowRight" || event.key === "ArrowLeft") {
      event.preventDefault();
      stage.step(event.key === "ArrowRight" ? 1 : -1);
    } else {
      return;
    }
    syncPlayButton();
  });
  $("#add-source").addEventListener("click", addSourceRow);
  $("#add-segment").addEventListener("click", addSegmentRow);
  $("#clear-path").addEventListener("click", () => {
    state.path = [];
    stage.drawPath([]);
    $("#path-count").textContent = "0 points";
  });
  document.querySelectorAll(".tab").forEach((tab) => tab.addEventListener("click", () => switchTab(tab.dataset.tab)));
  $("#synthesize-form").input.addEventListener("change", () => switchTab("synthesize-form"));
  $("#transfer-form").addEventListener("submit", (event) => { event.preventDefault(); startJob(transferRequest()); });
  $("#synthesize-form").addEventListener("submit", (event) => {
    event.preventDefault();
    if (state.path.length < 2) {
      message("click at least two points on the ground for the path");
      return;
    }
    startJob(synthesizeRequest());
  });
  buildStretchSliders();
  timeline = new Timeline($("#timeline"), (frame) => {
    stage.seekFrame(frame);
  });
}

window.preview = { state, startJob, playClip, playJob, transferRequest, synthesizeRequest, showQuality };
window.addEventListener("error", (event) => state.errors.push(String(event.message)));
window.addEventListener("unhandledrejection", (event) => {
  const text = event.reason && event.reason.message ? event.reason.message : String(event.reason);
  state.errors.push(text);
  message(text);
});

// A link to a view: /#clip=<id> or /#job=<id> opens it once the session (from sessionStorage) is there;
// a linked clip's documents are asked for at once, alongside the session check and the library.
const prefetched = new Map();

function prefetchLinkedClip(session) {
  const match = /^#clip=([\w-]+)$/.exec(window.location.hash);
  if (!match || !session) return;
  const early = new Api(session);
  const both = Promise.all([early.clip(match[1]), early.clipBvh(match[1])]);
  both.catch(() => prefetched.delete(match[1]));  // playClip asks again and reports the error
  prefetched.set(match[1], both);
}

async function openLinkedView() {
  const match = /^#(clip|job)=([\w-]+)$/.exec(window.location.hash);
  if (!match || !api) return;
  if (match[1] === "clip") await playClip(match[2]);
  else await playJob(match[2]);
}

wire();
const saved = savedSession();
prefetchLinkedClip(saved);
(saved ? useSession(saved) : Promise.resolve())
  .catch((error) => message(error.message))
  .finally(() => { state.ready = true; state.readyAt = performance.now(); });
