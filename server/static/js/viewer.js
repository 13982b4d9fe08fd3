// The 3D replay: a recorded trajectory (GET /individuals/{id}/trajectory) drawn with three.js, one
// instanced box per voxel moved by its position and orientation at each frame. Orbit and zoom with the
// mouse; play, pause, scrub and speed from the page.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

// Reads the wire format of server/trajectories.py: b"VXTR", uint32 header length, JSON header, then
// little-endian float32 times (T), positions (T x n x 3) and orientations (T x n x 4, w x y z).
export function parseTrajectory(buffer) {
  const bytes = new Uint8Array(buffer);
  const magic = String.fromCharCode(...bytes.subarray(0, 4));
  if (bytes.length < 8 || magic !== "VXTR") throw new Error("not a voxevo trajectory");
  const size = new DataView(buffer).getUint32(4, true);
  const header = JSON.parse(new TextDecoder().decode(bytes.subarray(8, 8 + size)));
  const T = header.frames;
  const n = header.voxels;
  let offset = 8 + size;
  const times = new Float32Array(buffer, offset, T);
  offset += 4 * T;
  const positions = new Float32Array(buffer, offset, T * n * 3);
  offset += 12 * T * n;
  const orientations = new Float32Array(buffer, offset, T * n * 4);
  return { header, times, positions, orientations };
}

function checker(light, dark) {
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = 64;
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = light;
  ctx.fillRect(0, 0, 64, 64);
  ctx.fillStyle = dark;
  ctx.fillRect(0, 0, 32, 32);
  ctx.fillRect(32, 32, 32, 32);
  const texture = new THREE.CanvasTexture(canvas);
  texture.wrapS = texture.wrapT = THREE.RepeatWrapping;
  texture.magFilter = THREE.NearestFilter;
  texture.colorSpace = THREE.SRGBColorSpace;
  return texture;
}

export class Replay {
  constructor(canvas, trajectory) {
    this.canvas = canvas;
    this.traj = trajectory;
    const h = trajectory.header;
    this.n = h.voxels;
    this.frames = h.frames;
    this.fps = h.fps;
    this.vs = h.voxel_size;
    this.time = trajectory.times[0];
    this.speed = 1;
    this.playing = false;
    this.follow = true;
    this.dirty = true;
    this.listeners = [];

    const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    renderer.shadowMap.enabled = true;
    renderer.shadowMap.type = THREE.PCFSoftShadowMap;
    this.renderer = renderer;

    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0xdfe6ef);
    this.scene = scene;
    const vs = this.vs;
    this.camera = new THREE.PerspectiveCamera(40, 16 / 9, vs * 0.05, vs * 5000);
    this.camera.up.set(0, 0, 1);

    const hemi = new THREE.HemisphereLight(0xffffff, 0x8a96a8, 1.5);
    hemi.position.set(0, 0, 1);
    scene.add(hemi);
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.castShadow = true;
    sun.shadow.mapSize.set(1024, 1024);
    sun.shadow.bias = -0.0005;
    scene.add(sun, sun.target);
    this.sun = sun;

    const box = new THREE.BoxGeometry(vs * 0.97, vs * 0.97, vs * 0.97);
    const material = new THREE.MeshStandardMaterial({ roughness: 0.75, metalness: 0.0 });
    const mesh = new THREE.InstancedMesh(box, material, this.n);
    mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
    mesh.castShadow = true;
    mesh.receiveShadow = true;
    mesh.frustumCulled = false;
    const color = new THREE.Color();
    for (let i = 0; i < this.n; i++) {
      const m = h.materials[h.voxel_material[i] - 1] || { color: [0.6, 0.6, 0.6, 1] };
      color.setRGB(m.color[0], m.color[1], m.color[2], THREE.SRGBColorSpace);
      mesh.setColorAt(i, color);
    }
    scene.add(mesh);
    this.mesh = mesh;

    this.start = this.centroid(0);
    this.radius = this.extentOf(0);
    if (h.floor) {
      // The engine's floor: voxel centres rest at z = 0, so the plane is half a voxel lower.
      const span = Math.max(400 * vs, 60 * this.radius);
      const tile = 2 * vs;
      const texture = checker("#d6d6d1", "#a8a8a3");
      texture.repeat.set(span / (2 * tile), span / (2 * tile));
      const floor = new THREE.Mesh(
        new THREE.PlaneGeometry(span, span),
        new THREE.MeshStandardMaterial({ map: texture, roughness: 1.0 }),
      );
      floor.position.set(this.start.x, this.start.y, -0.5 * vs);
      floor.receiveShadow = true;
      scene.add(floor);
      scene.fog = new THREE.Fog(0xdfe6ef, this.radius * 12, this.radius * 40);
    }

    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = true;
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.resetView();

    this.q0 = new THREE.Quaternion();
    this.q1 = new THREE.Quaternion();
    this.p = new THREE.Vector3();
    this.matrix = new THREE.Matrix4();
    this.one = new THREE.Vector3(1, 1, 1);
    this.lastCentre = this.start.clone();

    new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
    this.resize();
    this.apply();
    this.clock = performance.now();
    const loop = (now) => {
      this.tick(now);
      this.raf = requestAnimationFrame(loop);
    };
    this.raf = requestAnimationFrame(loop);
  }

  get duration() {
    return this.traj.times[this.frames - 1] - this.traj.times[0];
  }

  // Frame index (fractional) of the current time.
  get frame() {
    return Math.min(this.frames - 1, Math.max(0, (this.time - this.traj.times[0]) * this.fps));
  }

  centroid(frame) {
    const pos = this.traj.positions;
    const base = frame * this.n * 3;
    const c = new THREE.Vector3();
    for (let i = 0; i < this.n; i++) c.x += pos[base + 3 * i], c.y += pos[base + 3 * i + 1], c.z += pos[base + 3 * i + 2];
    return c.multiplyScalar(1 / this.n);
  }

  extentOf(frame) {
    const c = this.centroid(frame);
    const pos = this.traj.positions;
    const base = frame * this.n * 3;
    let r = 0;
    for (let i = 0; i < this.n; i++) {
      const dx = pos[base + 3 * i] - c.x;
      const dy = pos[base + 3 * i + 1] - c.y;
      const dz = pos[base + 3 * i + 2] - c.z;
      r = Math.max(r, Math.hypot(dx, dy, dz));
    }
    return r + this.vs;
  }

  // The camera of the MP4 renderer (engine/render.py): azimuth -60 degrees, elevation 25, the body in view.
  resetView() {
    const target = this.centroid(Math.round(this.frame));
    target.z = this.start.z;
    const distance = Math.max((1.25 * this.radius) / Math.sin((20 * Math.PI) / 180), 4 * this.vs);
    const az = (-60 * Math.PI) / 180;
    const el = (25 * Math.PI) / 180;
    const offset = new THREE.Vector3(Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el));
    this.controls.target.copy(target);
    this.camera.position.copy(target).addScaledVector(offset, distance);
    this.camera.near = distance / 200;
    this.camera.far = distance * 200;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.lastCentre = target.clone();
    this.dirty = true;
  }

  resize() {
    const box = this.canvas.parentElement.getBoundingClientRect();
    const w = Math.max(1, Math.round(box.width));
    const h = Math.max(1, Math.round(box.height));
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  // Places every voxel at the current (fractional) frame: positions interpolated, orientations slerped.
  apply() {
    const { positions, orientations } = this.traj;
    const f = this.frame;
    const f0 = Math.floor(f);
    const f1 = Math.min(this.frames - 1, f0 + 1);
    const a = f - f0;
    const n = this.n;
    for (let i = 0; i < n; i++) {
      const p0 = (f0 * n + i) * 3;
      const p1 = (f1 * n + i) * 3;
      this.p.set(
        positions[p0] + a * (positions[p1] - positions[p0]),
        positions[p0 + 1] + a * (positions[p1 + 1] - positions[p0 + 1]),
        positions[p0 + 2] + a * (positions[p1 + 2] - positions[p0 + 2]),
      );
      const o0 = (f0 * n + i) * 4;
      const o1 = (f1 * n + i) * 4;
      this.q0.set(orientations[o0 + 1], orientations[o0 + 2], orientations[o0 + 3], orientations[o0]);
      this.q1.set(orientations[o1 + 1], orientations[o1 + 2], orientations[o1 + 3], orientations[o1]);
      this.q0.slerp(this.q1, a).normalize();
      this.matrix.compose(this.p, this.q0, this.one);
      this.mesh.setMatrixAt(i, this.matrix);
    }
    this.mesh.instanceMatrix.needsUpdate = true;
    const centre = this.centroid(f0);
    if (this.follow) {
      const shift = new THREE.Vector3(centre.x - this.lastCentre.x, centre.y - this.lastCentre.y, 0);
      this.controls.target.add(shift);
      this.camera.position.add(shift);
    }
    this.lastCentre = centre;
    const t = this.controls.target;
    this.sun.target.position.copy(t);
    this.sun.position.set(t.x + 4 * this.radius, t.y - 3 * this.radius, t.z + 8 * this.radius);
    const cam = this.sun.shadow.camera;
    const r = 3 * this.radius;
    Object.assign(cam, { left: -r, right: r, top: r, bottom: -r, near: this.radius, far: 20 * this.radius });
    cam.updateProjectionMatrix();
    this.dirty = true;
    for (const listener of this.listeners) listener(this);
  }

  tick(now) {
    const dt = Math.min(0.1, (now - this.clock) / 1000);
    this.clock = now;
    if (this.playing) {
      this.time += dt * this.speed;
      const end = this.traj.times[this.frames - 1];
      if (this.time > end) this.time = this.traj.times[0] + ((this.time - this.traj.times[0]) % Math.max(this.duration, 1e-9));
      this.apply();
    }
    if (this.controls.update() || this.dirty) {
      this.renderer.render(this.scene, this.camera);
      this.dirty = false;
    }
  }

  onChange(listener) {
    this.listeners.push(listener);
  }

  play() {
    if (this.frame >= this.frames - 1) this.time = this.traj.times[0];
    this.playing = true;
    this.clock = performance.now();
    this.apply();
  }

  pause() {
    this.playing = false;
    this.apply();
  }

  // Jumps to a (fractional) frame index and draws it at once.
  seek(frame) {
    this.time = this.traj.times[0] + Math.min(this.frames - 1, Math.max(0, frame)) / this.fps;
    this.apply();
    this.renderer.render(this.scene, this.camera);
    this.dirty = false;
  }

  setFollow(follow) {
    this.follow = follow;
    this.lastCentre = this.centroid(Math.floor(this.frame));
  }
}
