// The 3D replay: a recorded trajectory (GET /individuals/{id}/trajectory) drawn with three.js as one
// deformed skin, the MP4's (engine/render.py): the body's exposed faces, their corners placed each frame
// from the voxels' positions and orientations and shared where voxels meet. Orbit and zoom with the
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

// Corner c of a voxel sits at lattice offset (c & 1, c >> 1 & 1, c >> 2 & 1) along (x, y, z), as in
// engine/render.py. The faces -x, +x, -y, +y, -z, +z list their corners counter-clockwise seen from
// outside (three.js's front side), each with its neighbour's lattice offset.
const CUBE_FACES = [
  [0, 4, 6, 2], [1, 3, 7, 5], [0, 1, 5, 4], [2, 6, 7, 3], [0, 2, 3, 1], [4, 5, 7, 6],
];
const FACE_OFFSETS = [[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]];
const MAX_LATTICE_KEY = 2 ** 40; // keys stay exact integers well within a double's 53 bits

// The lattice indices (n x [i, j, k]) as an Int32Array(3n), or null when they do not place each voxel
// on its own lattice cell (absent, the wrong length, not integers, or two voxels in one cell).
function latticeOf(voxelIndex, n) {
  if (!Array.isArray(voxelIndex) || voxelIndex.length !== n) return null;
  const ijk = new Int32Array(3 * n);
  for (let i = 0; i < n; i++) {
    const cell = voxelIndex[i];
    if (!Array.isArray(cell) || cell.length !== 3 || !cell.every((v) => Number.isInteger(v))) return null;
    ijk.set(cell, 3 * i);
  }
  return ijk;
}

// The surface's static topology. With a lattice, only the faces no neighbour covers are kept and the
// corners where voxels meet are one node (engine/render.py: build_mesh); without one, every voxel keeps
// its own 8 corners and 6 faces: loose oriented cubes, as the MP4 renderer draws a body off the lattice.
// Returns { nodeOf Int32Array(8n) (node of each voxel corner), nodeCount, faceVoxel Int32Array(F),
// faceNodes Int32Array(4F) (the corners of each face, counter-clockwise from outside), shared }.
export function skinTopology(voxelIndex, n) {
  const ijk = latticeOf(voxelIndex, n);
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; ijk && i < n; i++) {
    for (let a = 0; a < 3; a++) {
      lo[a] = Math.min(lo[a], ijk[3 * i + a]);
      hi[a] = Math.max(hi[a], ijk[3 * i + a]);
    }
  }
  // Shifted so that the lowest cell is 1: neighbours (-1) and far corners (+1) stay in 0 .. hi - lo + 2.
  const dims = lo.map((l, a) => hi[a] - l + 3);
  const key = (i, j, k) => i + dims[0] * (j + dims[1] * k);
  let cells = null;
  if (ijk && dims[0] * dims[1] * dims[2] < MAX_LATTICE_KEY) {
    cells = new Set();
    for (let i = 0; i < n; i++) {
      cells.add(key(ijk[3 * i] - lo[0] + 1, ijk[3 * i + 1] - lo[1] + 1, ijk[3 * i + 2] - lo[2] + 1));
    }
    if (cells.size !== n) cells = null; // two voxels in one cell: not a lattice
  }
  const nodeOf = new Int32Array(8 * n);
  const faceVoxel = [];
  const faceNodes = [];
  let nodeCount = 8 * n;
  if (cells === null) {
    for (let c = 0; c < 8 * n; c++) nodeOf[c] = c;
  } else {
    const nodes = new Map();
    for (let i = 0; i < n; i++) {
      const [x, y, z] = [0, 1, 2].map((a) => ijk[3 * i + a] - lo[a] + 1);
      for (let c = 0; c < 8; c++) {
        const k = key(x + (c & 1), y + ((c >> 1) & 1), z + ((c >> 2) & 1));
        if (!nodes.has(k)) nodes.set(k, nodes.size);
        nodeOf[8 * i + c] = nodes.get(k);
      }
    }
    nodeCount = nodes.size;
  }
  for (let i = 0; i < n; i++) {
    const base = cells && [0, 1, 2].map((a) => ijk[3 * i + a] - lo[a] + 1);
    for (let f = 0; f < 6; f++) {
      const d = FACE_OFFSETS[f];
      if (cells && cells.has(key(base[0] + d[0], base[1] + d[1], base[2] + d[2]))) continue;
      faceVoxel.push(i);
      for (const c of CUBE_FACES[f]) faceNodes.push(nodeOf[8 * i + c]);
    }
  }
  return {
    nodeOf, nodeCount, faceVoxel: Int32Array.from(faceVoxel), faceNodes: Int32Array.from(faceNodes),
    shared: cells !== null,
  };
}

const EDGE_SHADE = 0.55; // an outline's colour against its face's, as engine/render.py's Style.edge_shade

// The body's surface as one mesh whose corners move every frame. Each voxel gives an estimate of each
// of its 8 corners (its centre plus its orientation applied to the half-edge offsets); a node shared by
// several voxels sits at the mean of their estimates (engine/render.py: cube_corners, hex_corners), so
// the skin stays closed however the voxels shear, stretch and turn. Each face keeps its own 4 vertices
// and a flat normal from its diagonals, shaded flat like the MP4's quads, and is outlined in a darker
// shade of its colour as the MP4 outlines them.
export class Skin {
  constructor(header) {
    const n = header.voxels;
    const topo = skinTopology(header.voxel_index, n);
    this.n = n;
    this.half = 0.5 * header.voxel_size;
    this.topo = topo;
    this.faces = topo.faceVoxel.length;
    this.shared = topo.shared;
    this.nodes = new Float64Array(3 * topo.nodeCount);
    const counts = new Float64Array(topo.nodeCount);
    for (const node of topo.nodeOf) counts[node] += 1;
    this.weight = counts.map((c) => (c ? 1 / c : 0));
    this.q0 = new THREE.Quaternion();
    this.q1 = new THREE.Quaternion();

    const F = this.faces;
    this.position = new THREE.BufferAttribute(new Float32Array(12 * F), 3).setUsage(THREE.DynamicDrawUsage);
    this.normal = new THREE.BufferAttribute(new Float32Array(12 * F), 3).setUsage(THREE.DynamicDrawUsage);
    const colors = new THREE.BufferAttribute(this.faceColors(header), 3);
    const Index = 4 * F > 65535 ? Uint32Array : Uint16Array;
    const triangles = new Index(6 * F);
    const outline = new Index(8 * F);
    for (let f = 0; f < F; f++) {
      const v = 4 * f;
      triangles.set([v, v + 1, v + 2, v, v + 2, v + 3], 6 * f);
      outline.set([v, v + 1, v + 1, v + 2, v + 2, v + 3, v + 3, v], 8 * f);
    }
    const surface = new THREE.BufferGeometry();
    surface.setAttribute("position", this.position);
    surface.setAttribute("normal", this.normal);
    surface.setAttribute("color", colors);
    surface.setIndex(new THREE.BufferAttribute(triangles, 1));
    const edges = new THREE.BufferGeometry(); // the same vertices, joined round each face
    edges.setAttribute("position", this.position);
    edges.setAttribute("color", colors);
    edges.setIndex(new THREE.BufferAttribute(outline, 1));

    // Faces sit a little behind their outlines in depth, so the lines are not lost in the faces.
    const material = new THREE.MeshStandardMaterial({
      vertexColors: true, roughness: 0.75, metalness: 0.0,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,
    });
    this.mesh = new THREE.Mesh(surface, material);
    this.mesh.castShadow = true;
    this.mesh.receiveShadow = true;
    this.mesh.frustumCulled = false; // the corners move every frame: no fixed bounds to cull by
    const shade = new THREE.Color().setRGB(EDGE_SHADE, EDGE_SHADE, EDGE_SHADE, THREE.SRGBColorSpace);
    this.edges = new THREE.LineSegments(edges, new THREE.LineBasicMaterial({ vertexColors: true, color: shade }));
    this.edges.frustumCulled = false;
  }

  // (12F) per-vertex colours, each face in its voxel's material colour (sRGB in the header).
  faceColors(header) {
    const out = new Float32Array(12 * this.faces);
    const color = new THREE.Color();
    const grey = { color: [0.6, 0.6, 0.6, 1] };
    this.topo.faceVoxel.forEach((voxel, f) => {
      const m = header.materials[header.voxel_material[voxel] - 1] || grey;
      color.setRGB(m.color[0], m.color[1], m.color[2], THREE.SRGBColorSpace);
      for (let k = 0; k < 4; k++) color.toArray(out, 12 * f + 3 * k);
    });
    return out;
  }

  // Moves the surface to the fractional frame f0 + a (f1 the next frame): each voxel's position is
  // interpolated and its orientation slerped, then its corners are estimated and averaged per node.
  // Writes into the buffers made once; nothing is allocated.
  update(positions, orientations, f0, f1, a) {
    const { n, half, nodes, weight, q0, q1 } = this;
    const { nodeOf } = this.topo;
    nodes.fill(0);
    for (let i = 0; i < n; i++) {
      const p0 = (f0 * n + i) * 3;
      const p1 = (f1 * n + i) * 3;
      const px = positions[p0] + a * (positions[p1] - positions[p0]);
      const py = positions[p0 + 1] + a * (positions[p1 + 1] - positions[p0 + 1]);
      const pz = positions[p0 + 2] + a * (positions[p1 + 2] - positions[p0 + 2]);
      const o0 = (f0 * n + i) * 4;
      const o1 = (f1 * n + i) * 4;
      q0.set(orientations[o0 + 1], orientations[o0 + 2], orientations[o0 + 3], orientations[o0]);
      q1.set(orientations[o1 + 1], orientations[o1 + 2], orientations[o1 + 3], orientations[o1]);
      q0.slerp(q1, a).normalize();
      const { x, y, z, w } = q0;
      // The rotation matrix, local to global (engine/render.py: quat_to_matrix).
      const r00 = 1 - 2 * (y * y + z * z), r01 = 2 * (x * y - w * z), r02 = 2 * (x * z + w * y);
      const r10 = 2 * (x * y + w * z), r11 = 1 - 2 * (x * x + z * z), r12 = 2 * (y * z - w * x);
      const r20 = 2 * (x * z - w * y), r21 = 2 * (y * z + w * x), r22 = 1 - 2 * (x * x + y * y);
      for (let c = 0; c < 8; c++) {
        const sx = c & 1 ? half : -half;
        const sy = c & 2 ? half : -half;
        const sz = c & 4 ? half : -half;
        const k = 3 * nodeOf[8 * i + c];
        nodes[k] += px + r00 * sx + r01 * sy + r02 * sz;
        nodes[k + 1] += py + r10 * sx + r11 * sy + r12 * sz;
        nodes[k + 2] += pz + r20 * sx + r21 * sy + r22 * sz;
      }
    }
    for (let j = 0; j < weight.length; j++) {
      nodes[3 * j] *= weight[j];
      nodes[3 * j + 1] *= weight[j];
      nodes[3 * j + 2] *= weight[j];
    }
    this.writeFaces();
  }

  // Copies each face's 4 nodes into its vertices and gives them the face's normal, the cross product
  // of its diagonals (a bent quad's mean normal, as engine/render.py shades it).
  writeFaces() {
    const { nodes } = this;
    const { faceNodes } = this.topo;
    const pos = this.position.array;
    const nrm = this.normal.array;
    for (let f = 0; f < this.faces; f++) {
      const a = 3 * faceNodes[4 * f];
      const b = 3 * faceNodes[4 * f + 1];
      const c = 3 * faceNodes[4 * f + 2];
      const d = 3 * faceNodes[4 * f + 3];
      const ux = nodes[c] - nodes[a], uy = nodes[c + 1] - nodes[a + 1], uz = nodes[c + 2] - nodes[a + 2];
      const vx = nodes[d] - nodes[b], vy = nodes[d + 1] - nodes[b + 1], vz = nodes[d + 2] - nodes[b + 2];
      let nx = uy * vz - uz * vy;
      let ny = uz * vx - ux * vz;
      let nz = ux * vy - uy * vx;
      const length = Math.hypot(nx, ny, nz) || 1;
      nx /= length;
      ny /= length;
      nz /= length;
      const o = 12 * f;
      for (let k = 0; k < 4; k++) {
        const node = k === 0 ? a : k === 1 ? b : k === 2 ? c : d;
        pos[o + 3 * k] = nodes[node];
        pos[o + 3 * k + 1] = nodes[node + 1];
        pos[o + 3 * k + 2] = nodes[node + 2];
        nrm[o + 3 * k] = nx;
        nrm[o + 3 * k + 1] = ny;
        nrm[o + 3 * k + 2] = nz;
      }
    }
    this.position.needsUpdate = true;
    this.normal.needsUpdate = true;
  }
}

// Towards the sun: the MP4's light (engine/render.py's Style), 35 degrees round from the first camera's
// azimuth (-60) and 55 degrees up.
const SUN_AZIMUTH = (-25 * Math.PI) / 180;
const SUN_ELEVATION = (55 * Math.PI) / 180;
const SUN = new THREE.Vector3(
  Math.cos(SUN_ELEVATION) * Math.cos(SUN_AZIMUTH), Math.cos(SUN_ELEVATION) * Math.sin(SUN_AZIMUTH), Math.sin(SUN_ELEVATION),
);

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

    // The body's skin (a payload whose voxel_index is no lattice draws loose oriented cubes instead).
    this.skin = new Skin(h);
    scene.add(this.skin.mesh, this.skin.edges);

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
    this.centre = new THREE.Vector3();
    this.lastCentre = this.start.clone();
    this.resetView();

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

  // The voxels' mean position at a frame, written into `c` (a new vector when none is given).
  centroid(frame, c = new THREE.Vector3()) {
    const pos = this.traj.positions;
    const base = frame * this.n * 3;
    c.set(0, 0, 0);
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
    this.lastCentre.copy(target);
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

  // Draws the body at the current (fractional) frame, moves a following camera with the body's
  // centre and keeps the sun (the MP4's light) over it.
  apply() {
    const f = this.frame;
    const f0 = Math.floor(f);
    const f1 = Math.min(this.frames - 1, f0 + 1);
    this.skin.update(this.traj.positions, this.traj.orientations, f0, f1, f - f0);
    const centre = this.centroid(f0, this.centre);
    if (this.follow) {
      const dx = centre.x - this.lastCentre.x;
      const dy = centre.y - this.lastCentre.y;
      this.controls.target.x += dx;
      this.controls.target.y += dy;
      this.camera.position.x += dx;
      this.camera.position.y += dy;
    }
    this.lastCentre.copy(centre);
    const t = this.controls.target;
    this.sun.target.position.copy(t);
    this.sun.position.copy(t).addScaledVector(SUN, 8 * this.radius);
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
    this.centroid(Math.floor(this.frame), this.lastCentre);
  }
}
