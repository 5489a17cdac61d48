// The timeline under the player (SVG): a row per foot with its stances split into the phases
// FS (SS..FF), FF (FF..HO) and PO (HO..ES), a mark per key time (SS, MS, ES), the loop cycle,
// seconds along the bottom and a cursor; drag anywhere on it to scrub.
const SVG = "http://www.w3.org/2000/svg";
const ROWS = { left: 0, right: 1 };
const WIDTH = 1000;
const ROW_HEIGHT = 26;
const TOP = 18;
const LEFT = 48;

function element(name, attributes = {}, text = "") {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, String(value));
  if (text) node.textContent = text;
  return node;
}

// Timeline data from a clip's analysis: stances (with ff/ho) and the loop cycle.
export function fromAnalysis(analysis) {
  const stances = (analysis.stances || []).map((s) => ({ foot: s.foot, ss: s.ss, ff: s.ff ?? s.ss, ms: s.ms,
    ho: s.ho ?? s.ms, es: s.es }));
  const marks = [];
  for (const s of stances) for (const key of ["ss", "ms", "es"]) marks.push({ foot: s.foot, key: key.toUpperCase(), frame: s[key] });
  return { frames: analysis.frames, fps: analysis.fps, stances, marks, cycle: analysis.cycle || null };
}

// Timeline data from a transfer report: the output's key times (labels such as "MS_L"), per output cycle.
export function fromReport(report, frames, fps) {
  const labels = report.labels || [];
  const times = report.output_keytimes || [];
  const marks = [];
  times.forEach((frame, index) => {
    const label = labels[index % Math.max(labels.length, 1)] || "";
    const [key, side] = label.split("_");
    if (!key) return;
    marks.push({ foot: side === "R" ? "right" : "left", key, frame: Math.round(frame) });
  });
  const stances = [];
  for (const foot of ["left", "right"]) {
    const own = marks.filter((m) => m.foot === foot);
    own.forEach((mark, index) => {
      if (mark.key !== "SS") return;
      const ms = own.slice(index + 1).find((m) => m.key === "MS");
      const es = own.slice(index + 1).find((m) => m.key === "ES");
      if (ms && es) stances.push({ foot, ss: mark.frame, ff: mark.frame, ms: ms.frame, ho: ms.frame, es: es.frame });
    });
  }
  return { frames, fps, stances, marks, cycle: null };
}

// Timeline data from a synthesis report: its schedule segments (frame ranges of the output), no key times.
export function fromSynthesis(report, frames, fps) {
  const segments = (report.segments || []).filter((s) => Array.isArray(s.frames)).map((s) => ({
    label: String(s.timing), from: s.frames[0], to: s.frames[1] }));
  return { frames, fps, stances: [], marks: [], cycle: null, segments };
}

export class Timeline {
  constructor(svg, onScrub) {
    this.svg = svg;
    this.onScrub = onScrub;
    this.data = null;
    this.cursor = null;
    let dragging = false;
    const scrub = (event) => {
      if (!this.data) return;
      const box = svg.getBoundingClientRect();
      const x = ((event.clientX - box.left) / box.width) * WIDTH;
      this.onScrub(Math.round(this.frameAt(x)));
    };
    svg.addEventListener("pointerdown", (event) => { dragging = true; svg.setPointerCapture(event.pointerId); scrub(event); });
    svg.addEventListener("pointermove", (event) => { if (dragging) scrub(event); });
    svg.addEventListener("pointerup", () => { dragging = false; });
  }

  x(frame) {
    return LEFT + (frame / Math.max(this.data.frames - 1, 1)) * (WIDTH - LEFT - 8);
  }

  frameAt(x) {
    const frame = ((x - LEFT) / (WIDTH - LEFT - 8)) * Math.max(this.data.frames - 1, 1);
    return Math.min(Math.max(frame, 0), this.data.frames - 1);
  }

  render(data) {
    this.data = data;
    const svg = this.svg;
    svg.replaceChildren();
    const height = TOP + ROW_HEIGHT * 2 + 22;
    svg.setAttribute("viewBox", `0 0 ${WIDTH} ${height}`);
    if (!data || !data.frames) return;
    for (const [foot, row] of Object.entries(ROWS)) {
      const y = TOP + row * ROW_HEIGHT;
      svg.append(element("text", { x: 4, y: y + 16, class: "foot-label" }, foot));
      svg.append(element("rect", { x: LEFT, y: y + 4, width: WIDTH - LEFT - 8, height: ROW_HEIGHT - 8, class: "swing" }));
    }
    for (const s of data.stances) {
      const y = TOP + ROWS[s.foot] * ROW_HEIGHT + 4;
      for (const [phase, from, to] of [["fs", s.ss, s.ff], ["ff", s.ff, s.ho], ["po", s.ho, s.es]]) {
        if (to <= from) continue;
        svg.append(element("rect", { x: this.x(from), y, width: this.x(to) - this.x(from), height: ROW_HEIGHT - 8,
          class: `phase ${phase}`, "data-foot": s.foot }));
      }
    }
    for (const segment of data.segments || []) {
      const x0 = this.x(segment.from);
      const x1 = this.x(segment.to);
      svg.append(element("rect", { x: x0, y: 2, width: Math.max(x1 - x0, 1), height: 12, class: "segment" }));
      svg.append(element("text", { x: x0 + 3, y: 11, class: "segment-label" }, segment.label));
    }
    if (data.cycle) {
      const x0 = this.x(data.cycle.start);
      const x1 = this.x(data.cycle.end);
      svg.append(element("rect", { x: x0, y: 2, width: x1 - x0, height: 8, class: "cycle" }));
      svg.append(element("text", { x: x0 + 3, y: 9, class: "cycle-label" }, "loop cycle"));
    }
    for (const mark of data.marks) {
      const y = TOP + ROWS[mark.foot] * ROW_HEIGHT;
      const x = this.x(mark.frame);
      const line = element("line", { x1: x, x2: x, y1: y + 1, y2: y + ROW_HEIGHT - 1,
        class: `keymark ${mark.key.toLowerCase()}`, "data-foot": mark.foot, "data-key": mark.key, "data-frame": mark.frame });
      line.append(element("title", {}, `${mark.key} ${mark.foot} at frame ${mark.frame} (${(mark.frame / data.fps).toFixed(2)} s)`));
      svg.append(line);
    }
    const axisY = TOP + ROW_HEIGHT * 2 + 2;
    const seconds = (data.frames - 1) / data.fps;
    const step = seconds > 20 ? 5 : seconds > 8 ? 2 : seconds > 3 ? 1 : 0.5;
    for (let t = 0; t <= seconds + 1e-9; t += step) {
      const x = this.x(t * data.fps);
      svg.append(element("line", { x1: x, x2: x, y1: axisY, y2: axisY + 4, class: "tick" }));
      svg.append(element("text", { x, y: axisY + 15, class: "tick-label" }, `${+t.toFixed(1)} s`));
    }
    this.cursor = element("line", { x1: LEFT, x2: LEFT, y1: 0, y2: axisY, class: "cursor" });
    svg.append(this.cursor);
  }

  setFrame(frame) {
    if (!this.cursor || !this.data) return;
    const x = this.x(Math.min(frame, this.data.frames - 1));
    this.cursor.setAttribute("x1", x);
    this.cursor.setAttribute("x2", x);
  }
}
