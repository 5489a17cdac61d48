// The 3D player: skeletons from BVH (three.js's BVHLoader), a ground grid in leg lengths,
// footprints at the clip's mid-stances, an orbit camera, playback at each clip's real fps.
import * as THREE from "three";
import { BVHLoader } from "three/addons/loaders/BVHLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

// The same colours as the plots: input, source, output.
export const ROLE_COLOURS = { clip: "#1f77b4", input: "#1f77b4", source: "#ff7f0e", output: "#2ca02c" };
const UP_ROTATION = { y: [0, 0, 0], z: [-Math.PI / 2, 0, 0], x: [0, 0, Math.PI / 2] };
// The camera looks at the walkers from the front right and a little above; they fill this share of the
// view's height (and at most WIDTH_FILL of its width when several stand side by side).
const VIEW_DIRECTION = new THREE.Vector3(3.5, 1.3, 4.5).normalize();
const HEIGHT_FILL = 0.6;
const WIDTH_FILL = 0.85;
const GROUND_AXES = { y: [0, 2], z: [0, 1], x: [1, 2] };

function frameTimeOf(text) {
  const match = /Frame Time:\s*([0-9.eE+-]+)/.exec(text);
  return match ? parseFloat(match[1]) : 1 / 30;
}

// The largest range of any of the x, y, z columns of a position track's values.
function spread(values) {
  let largest = 0;
  for (let axis = 0; axis < 3; axis += 1) {
    let low = Infinity;
    let high = -Infinity;
    for (let i = axis; i < values.length; i += 3) {
      low = Math.min(low, values[i]);
      high = Math.max(high, values[i]);
    }
    largest = Math.max(largest, high - low);
  }
  return largest;
}

// One skeleton playing one clip. Everything it draws lives in `group`, whose position
// places it beside the others; `holder` turns the clip's axes and units into the scene's.
export class Actor {
  constructor(text, { role = "clip", name = "", analysis = null } = {}) {
    const parsed = new BVHLoader().parse(text);
    this.role = role;
    this.name = name;
    this.analysis = analysis;
    this.frameTime = frameTimeOf(text);
    this.bones = parsed.skeleton.bones;
    this.joints = this.bones.filter((bone) => bone.name !== "ENDSITE");
    this.jointCount = this.joints.length;
    this.tracks = parsed.clip.tracks.map((track) => {
      const [boneName, property] = [track.name.slice(0, track.name.lastIndexOf(".")),
        track.name.slice(track.name.lastIndexOf(".") + 1)];
      return { bone: parsed.skeleton.getBoneByName(boneName), property, values: track.values };
    }).filter((track) => track.bone);
    this.frames = parsed.clip.tracks.length ? parsed.clip.tracks[0].times.length : 1;
    this.range = [0, this.frames];  // the frames it plays, looped: all, or a loop cycle
    this.duration = this.frames * this.frameTime;
    this.upAxis = (analysis && analysis.up_axis) || "y";
    this.legLength = (analysis && analysis.leg_length) || this.estimateLegLength();
    this.frame = -1;

    this.group = new THREE.Group();
    this.holder = new THREE.Group();
    this.holder.rotation.set(...UP_ROTATION[this.upAxis]);
    this.holder.scale.setScalar(1 / this.legLength);
    this.holder.add(this.bones[0]);
    this.group.add(this.holder);
    const colour = new THREE.Color(ROLE_COLOURS[role] || ROLE_COLOURS.clip);
    // A joint that translates freely under its parent (Bandai's Hips under a still joint_Root) is not
    // joined to it by a bone: that line would run from the ground origin to the walker.
    const free = new Set(this.tracks.filter((t) => t.property === "position" && t.bone !== this.bones[0]
      && spread(t.values) > 1e-6 * this.legLength).map((t) => t.bone));
    this.links = this.bones.filter((bone) => bone.parent && bone.parent.isBone && !free.has(bone));
    // The bone that carries the walk (the camera follows it): the rig's pelvis, else a freely moving joint.
    const pelvisName = analysis && analysis.rig && analysis.rig.pelvis;
    this.pelvis = this.bones.find((bone) => bone.name === pelvisName) || [...free][0] || this.bones[0];
    // Joints drawn as dots: all but a root that stands still on the ground while the pelvis walks away.
    this.dots = this.joints.filter((bone) => bone !== this.bones[0] || !free.size);
    this.pointGeometry = new THREE.BufferGeometry();
    this.pointGeometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(this.dots.length * 3), 3));
    this.group.add(new THREE.Points(this.pointGeometry, new THREE.PointsMaterial({ color: colour, size: 0.06 })));
    this.lineGeometry = new THREE.BufferGeometry();
    this.lineGeometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(this.links.length * 6), 3));
    this.group.add(new THREE.LineSegments(this.lineGeometry, new THREE.LineBasicMaterial({ color: colour })));
    this.settleOnGround();
    this.footprints = this.makeFootprints(colour);
    this.group.add(this.footprints);
    this.setFrame(0);
  }

  estimateLegLength() {
    this.applyFrame(0);
    this.bones[0].updateMatrixWorld(true);
    const box = new THREE.Box3();
    for (const bone of this.joints) box.expandByPoint(bone.getWorldPosition(new THREE.Vector3()));
    const size = box.getSize(new THREE.Vector3());
    return Math.max(size.x, size.y, size.z) / 2 || 1;
  }

  applyFrame(frame) {
    for (const track of this.tracks) {
      const width = track.property === "quaternion" ? 4 : 3;
      track.bone[track.property].fromArray(track.values, frame * width);
    }
  }

  worldPosition(bone) {
    return this.group.worldToLocal(bone.getWorldPosition(new THREE.Vector3()));
  }

  // Put the lowest joint position seen (over a sample of frames) on the grid.
  settleOnGround() {
    let lowest = Infinity;
    const step = Math.max(1, Math.floor(this.frames / 60));
    for (let frame = 0; frame < this.frames; frame += step) {
      this.applyFrame(frame);
      this.group.updateMatrixWorld(true);
      for (const bone of this.joints) lowest = Math.min(lowest, this.worldPosition(bone).y);
    }
    if (Number.isFinite(lowest)) this.holder.position.y = -lowest;
    this.group.updateMatrixWorld(true);
  }

  // A flat mark on the ground between ankle and toe at each stance's mid-stance.
  makeFootprints(colour) {
    const prints = new THREE.Group();
    const stances = (this.analysis && this.analysis.stances) || [];
    const rig = (this.analysis && this.analysis.rig) || {};
    this.footprintCount = 0;
    for (const stance of stances) {
      const ankle = this.bones.find((bone) => bone.name === rig[`${stance.foot}_ankle`]);
      const toe = this.bones.find((bone) => bone.name === rig[`${stance.foot}_toe`]) || ankle;
      if (!ankle || stance.ms >= this.frames) continue;
      this.applyFrame(stance.ms);
      this.group.updateMatrixWorld(true);
      const a = this.worldPosition(ankle);
      const b = this.worldPosition(toe);
      const along = new THREE.Vector2(b.x - a.x, b.z - a.z);
      const length = Math.max(along.length(), 0.12);
      const shape = new THREE.Mesh(new THREE.CircleGeometry(0.5, 20), new THREE.MeshBasicMaterial({
        color: stance.foot === "left" ? colour.clone().offsetHSL(0, 0, 0.2) : colour, transparent: true,
        opacity: 0.55, side: THREE.DoubleSide, depthWrite: false }));
      shape.scale.set(length * 1.3, 0.09, 1);
      shape.rotation.x = -Math.PI / 2;
      shape.rotation.z = Math.atan2(-along.y, along.x);
      shape.position.set((a.x + b.x) / 2, 0.003, (a.z + b.z) / 2);
      shape.userData.ms = stance.ms;
      prints.add(shape);
      this.footprintCount += 1;
    }
    return prints;
  }

  setFrame(frame) {
    frame = Math.min(Math.max(frame, 0), this.frames - 1);
    if (frame === this.frame) return;
    this.frame = frame;
    this.applyFrame(frame);
    this.group.updateMatrixWorld(true);
    const lines = this.lineGeometry.attributes.position;
    this.links.forEach((bone, index) => {
      const a = this.worldPosition(bone.parent);
      const b = this.worldPosition(bone);
      lines.setXYZ(index * 2, a.x, a.y, a.z);
      lines.setXYZ(index * 2 + 1, b.x, b.y, b.z);
    });
    lines.needsUpdate = true;
    const points = this.pointGeometry.attributes.position;
    this.dots.forEach((bone, index) => {
      const p = this.worldPosition(bone);
      points.setXYZ(index, p.x, p.y, p.z);
    });
    points.needsUpdate = true;
  }

  // Play only frames [start, end) (a job's input and source play their loop cycle, in step with the output).
  playRange(start, end) {
    start = Math.min(Math.max(0, Math.round(start)), this.frames - 1);
    end = Math.min(Math.max(start + 1, Math.round(end)), this.frames);
    this.range = [start, end];
    this.duration = (end - start) * this.frameTime;
    this.footprints.children.forEach((print, index) => {
      const ms = print.userData.ms;
      print.visible = ms >= start && ms < end;
    });
  }

  frameAt(seconds) {
    const [start, end] = this.range;
    return start + (Math.floor((seconds % this.duration) / this.frameTime + 1e-6) % (end - start));
  }

  rootPosition() {
    return this.worldPosition(this.pelvis).add(this.group.position);
  }

  // The scene box of the joints as they stand at the current frame.
  expandBox(box) {
    for (const bone of this.dots) box.expandByPoint(this.worldPosition(bone).add(this.group.position));
    return box;
  }

  // A ground point (scene coordinates) as the clip's [a, b] ground-plane coordinates (clip units).
  groundPoint(world) {
    const local = this.holder.worldToLocal(world.clone());
    const [a, b] = GROUND_AXES[this.upAxis];
    return [local.getComponent(a), local.getComponent(b)];
  }

  // The clip's ground-plane point [a, b] (clip units) in scene coordinates (the inverse of groundPoint).
  scenePoint([a, b]) {
    const [ia, ib] = GROUND_AXES[this.upAxis];
    const local = new THREE.Vector3();
    local.setComponent(ia, a);
    local.setComponent(ib, b);
    this.group.updateMatrixWorld(true);
    return this.holder.localToWorld(local);
  }

  dispose() {
    this.group.traverse((node) => {
      if (node.geometry) node.geometry.dispose();
      if (node.material) node.material.dispose();
    });
  }
}

// A ground grid of one-leg-length cells, `half` cells each way, drawn as one short segment per cell edge:
// long lines that pass behind the camera are dropped whole by some WebGL implementations (SwiftShader).
function groundGrid(half) {
  const points = [];
  for (let a = -half; a <= half; a += 1) {
    for (let b = -half; b < half; b += 1) {
      points.push(b, 0, a, b + 1, 0, a, a, 0, b, a, 0, b + 1);
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: "#c4cbd2" }));
}

// The scene, its camera and the clock that plays every actor in step (each loops on its own length).
export class Stage {
  constructor(canvas, onFrame) {
    this.canvas = canvas;
    this.onFrame = onFrame;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color("#f4f5f7");
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.01, 500);
    this.camera.position.set(3.5, 2.2, 4.5);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0, 0.9, 0);
    this.controls.update();
    this.grid = groundGrid(16);
    this.scene.add(this.grid);
    this.pathGroup = new THREE.Group();
    this.scene.add(this.pathGroup);
    this.actors = [];
    this.state = { playing: false, time: 0, frame: 0, frames: 0, fps: 0, duration: 0, jointCount: 0,
      actors: [], layout: "side", follow: true, renders: 0, shownAt: null, firstFrameAt: null, speed: 1 };
    this.path = [];
    this.pathListener = null;
    this.raycaster = new THREE.Raycaster();
    this.installPathClicks();
    this.last = performance.now();
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  resize() {
    const width = this.canvas.clientWidth || 640;
    const height = this.canvas.clientHeight || 360;
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
  }

  // The primary actor drives the clock display and the timeline: the output of a job, else the clip.
  get primary() {
    return this.actors[this.actors.length - 1] || null;
  }

  show(actors) {
    for (const actor of this.actors) {
      this.scene.remove(actor.group);
      actor.dispose();
    }
    this.actors = actors;
    for (const actor of actors) this.scene.add(actor.group);
    this.last = performance.now();
    this.renderer.setAnimationLoop(() => this.tick());  // from the first show on: nothing to draw before
    this.state.time = 0;
    this.state.playing = actors.length > 0;
    this.state.shownAt = performance.now();  // ms since navigation start, like firstFrameAt
    this.state.firstFrameAt = null;
    const primary = this.primary;
    Object.assign(this.state, {
      frames: primary ? primary.frames : 0, fps: primary ? 1 / primary.frameTime : 0,
      duration: primary ? primary.duration : 0, jointCount: primary ? primary.jointCount : 0,
      actors: actors.map((a) => ({ role: a.role, name: a.name, jointCount: a.jointCount, frames: a.frames,
        fps: 1 / a.frameTime, frame: 0, footprints: a.footprintCount })),
    });
    this.arrange(this.state.layout);
  }

  // Aim the camera at the actors' joints as they stand: from VIEW_DIRECTION, at the distance where the box
  // around them fills HEIGHT_FILL of the view's height (or WIDTH_FILL of its width, if that is further).
  // The box is measured in the scene, so the framing is the same whatever the clip's units or leg length.
  frameView() {
    const box = new THREE.Box3();
    for (const actor of this.actors) actor.expandBox(box);
    if (box.isEmpty()) return;
    const size = box.getSize(new THREE.Vector3());
    const centre = box.getCenter(new THREE.Vector3());
    const tangent = Math.tan(THREE.MathUtils.degToRad(this.camera.fov) / 2);
    const byHeight = size.y / HEIGHT_FILL / (2 * tangent);
    const byWidth = Math.hypot(size.x, size.z) / WIDTH_FILL / (2 * tangent * this.camera.aspect);
    this.controls.target.copy(centre);
    this.camera.position.copy(centre).addScaledVector(VIEW_DIRECTION, Math.max(byHeight, byWidth, 1e-3));
    this.controls.update();
    const root = this.primary.rootPosition();
    this.grid.position.set(Math.round(root.x), 0, Math.round(root.z));
  }

  // Side by side: actors in a row across the first one's direction of travel; overlaid: all at the origin.
  arrange(layout) {
    this.state.layout = layout;
    const first = this.actors[0];
    let across = new THREE.Vector3(1, 0, 0);
    if (first && first.frames > 1) {
      first.setFrame(first.range[0]);
      const start = first.worldPosition(first.pelvis);
      first.setFrame(first.range[1] - 1);
      const travel = first.worldPosition(first.pelvis).sub(start).setY(0);
      if (travel.length() > 0.2) across = new THREE.Vector3(-travel.z, 0, travel.x).normalize();
    }
    // Each actor starts where the others start (its root at the first frame it plays), then steps aside.
    this.actors.forEach((actor, index) => {
      const slot = layout === "side" ? index - (this.actors.length - 1) / 2 : 0;
      actor.setFrame(actor.range[0]);
      const start = actor.worldPosition(actor.pelvis).setY(0);
      actor.group.position.copy(across).multiplyScalar(slot * 1.2).sub(start);
      actor.frame = -1;
    });
    this.advance(0);
    this.frameView();
  }

  setPlaying(playing) {
    this.state.playing = playing;
  }

  seekFrame(frame) {
    const primary = this.primary;
    if (!primary) return;
    this.state.time = Math.min(Math.max(frame, 0), primary.frames - 1) * primary.frameTime;
    this.advance(0);
  }

  // One frame of the primary clip forward (or back), paused.
  step(frames) {
    const primary = this.primary;
    if (!primary) return;
    this.state.playing = false;
    const [start, end] = primary.range;
    const length = end - start;
    this.seekFrame(start + ((((primary.frame - start + frames) % length) + length) % length));
  }

  advance(seconds) {
    const primary = this.primary;
    if (!primary) return;
    this.state.time += seconds;
    if (this.state.time >= primary.duration) this.state.time %= primary.duration;
    this.actors.forEach((actor, index) => {
      const frame = actor.frameAt(this.state.time);
      actor.setFrame(frame);
      this.state.actors[index].frame = frame;
    });
    this.state.frame = primary.frame;
    if (this.state.follow && seconds > 0) this.follow(primary);
    if (this.onFrame) this.onFrame(this.state.frame);
  }

  // Keep the camera on the walker: move target and camera by the root's horizontal motion.
  follow(actor) {
    const root = actor.rootPosition();
    const shift = new THREE.Vector3(root.x - this.controls.target.x, 0, root.z - this.controls.target.z);
    this.controls.target.add(shift);
    this.camera.position.add(shift);
    this.grid.position.set(Math.round(root.x), 0, Math.round(root.z));  // whole cells: the lines stay put
  }

  tick() {
    const now = performance.now();
    const seconds = Math.min((now - this.last) / 1000, 0.25);
    this.last = now;
    if (this.state.playing) this.advance(seconds * this.state.speed);
    this.controls.update();
    this.renderer.render(this.scene, this.camera);
    this.state.renders += 1;
    if (this.state.firstFrameAt === null && this.actors.length) this.state.firstFrameAt = performance.now();
  }

  // Path drawing for a synthesize job: a click (not a drag) on the ground adds a point.
  installPathClicks() {
    let down = null;
    this.canvas.addEventListener("pointerdown", (event) => { down = [event.clientX, event.clientY]; });
    this.canvas.addEventListener("pointerup", (event) => {
      if (!this.pathListener || !down) return;
      if (Math.hypot(event.clientX - down[0], event.clientY - down[1]) > 4) return;
      const hit = this.groundHit(event.clientX, event.clientY);
      if (hit) this.pathListener(hit);
    });
  }

  groundHit(clientX, clientY) {
    const box = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - box.left) / box.width) * 2 - 1, -((clientY - box.top) / box.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    const hit = new THREE.Vector3();
    return this.raycaster.ray.intersectPlane(new THREE.Plane(new THREE.Vector3(0, 1, 0), 0), hit) ? hit : null;
  }

  drawPath(points) {
    this.pathGroup.clear();
    if (!points.length) return;
    const positions = points.map((p) => new THREE.Vector3(p.x, 0.01, p.z));
    this.pathGroup.add(new THREE.Line(new THREE.BufferGeometry().setFromPoints(positions),
      new THREE.LineBasicMaterial({ color: "#d62728" })));
    this.pathGroup.add(new THREE.Points(new THREE.BufferGeometry().setFromPoints(positions),
      new THREE.PointsMaterial({ color: "#d62728", size: 0.12 })));
  }
}
