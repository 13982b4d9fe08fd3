// Shared helpers of the dashboard pages: the JSON API, the bearer token, formatting, small charts and
// voxel thumbnails drawn from an individual's decoded grid.

const TOKEN_KEY = "voxevo.token";
export const POLL_MS = 2000;

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

// Calls the JSON API. Writing requests carry the bearer token when one is stored (server/api/deps.py).
export async function api(path, { method = "GET", raw = false } = {}) {
  const headers = { Accept: "application/json" };
  if (method !== "GET" && token()) headers.Authorization = `Bearer ${token()}`;
  const response = await fetch(path, { method, headers, cache: "no-store" });
  if (raw) return response;
  let data = null;
  try {
    data = await response.json();
  } catch {
    data = null;
  }
  if (!response.ok) throw new ApiError(response.status, (data && data.detail) || response.statusText);
  return data;
}

// The token field in the header: shown when the server wants a token, kept for this browser tab.
export async function setupToken() {
  const form = document.getElementById("token-form");
  const input = document.getElementById("token-input");
  const state = document.getElementById("token-state");
  let health = null;
  try {
    health = await api("/health");
  } catch {
    return null;
  }
  if (!health.token_required) return health;
  form.hidden = false;
  const show = () => {
    state.textContent = token() ? "set for this tab" : "needed to pause, cancel or record";
  };
  input.value = token();
  show();
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    const value = input.value.trim();
    if (value) sessionStorage.setItem(TOKEN_KEY, value);
    else sessionStorage.removeItem(TOKEN_KEY);
    show();
  });
  return health;
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else if (key === "style") node.style.cssText = value; // CSSOM: the page's CSP refuses style attributes
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

export function fmt(value, digits = 4) {
  if (value === null || value === undefined) return "–";
  if (typeof value !== "number") return String(value);
  if (Number.isInteger(value) && Math.abs(value) < 1e9) return value.toLocaleString("en");
  if (value === 0) return "0";
  const abs = Math.abs(value);
  if (abs >= 1e-3 && abs < 1e6) return Number(value.toPrecision(digits)).toString();
  return value.toExponential(digits - 1);
}

// A fitness with its unit ("12.3 voxel lengths"), or "–" when there is none yet.
export function fitnessText(value, unit) {
  return value === null || value === undefined || !unit ? fmt(value) : `${fmt(value)} ${unit}`;
}

export function ago(seconds) {
  if (!seconds) return "–";
  const dt = Math.max(0, Date.now() / 1000 - seconds);
  if (dt < 60) return `${Math.round(dt)} s ago`;
  if (dt < 3600) return `${Math.round(dt / 60)} min ago`;
  if (dt < 86400) return `${Math.round(dt / 3600)} h ago`;
  return new Date(seconds * 1000).toLocaleDateString();
}

export function badge(text, kind = text) {
  return el("span", { class: `badge ${kind}`, text });
}

export function fact(label, value, attrs = {}) {
  return el("div", attrs, el("dt", { text: label }), el("dd", {}, value));
}

export function percent(progress) {
  const total = progress.evaluations_total || 0;
  return total ? Math.min(100, (100 * progress.evaluations_done) / total) : 0;
}

const SVG = "http://www.w3.org/2000/svg";

function svg(tag, attrs = {}) {
  const node = document.createElementNS(SVG, tag);
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  return node;
}

// A small line of the best fitness per generation.
export function sparkline(stats, width = 120, height = 28) {
  const root = svg("svg", { width, height, viewBox: `0 0 ${width} ${height}`, class: "spark" });
  const points = stats.filter((s) => s.best !== null).map((s) => [s.generation, s.best]);
  if (points.length === 0) return root;
  const [x0, x1] = extent(points.map((p) => p[0]));
  const [y0, y1] = extent(points.map((p) => p[1]));
  const sx = (x) => (x1 === x0 ? width / 2 : 2 + ((x - x0) / (x1 - x0)) * (width - 4));
  const sy = (y) => (y1 === y0 ? height / 2 : height - 3 - ((y - y0) / (y1 - y0)) * (height - 6));
  const line = points.length === 1 ? [[0, points[0][1]], [width, points[0][1]]] : points;
  const coords = line.map(([x, y]) => `${points.length === 1 ? x : sx(x).toFixed(1)},${sy(y).toFixed(1)}`);
  root.append(svg("polyline", { points: coords.join(" ") }));
  return root;
}

function extent(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return [lo, hi];
}

function ticks(lo, hi, count = 5) {
  if (hi === lo) return [lo];
  const step0 = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(step0));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0) || step0;
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(Number(t.toPrecision(12)));
  return out;
}

// Fitness over generations: the best, the median, the interquartile band and the full range.
export function fitnessChart(stats, unit = "", width = 1180, height = 300) {
  const m = { left: 70, right: 14, top: 10, bottom: 34 };
  const root = svg("svg", { viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": "fitness per generation" });
  const rows = stats.filter((s) => s.best !== null);
  if (rows.length === 0) {
    const text = svg("text", { x: width / 2, y: height / 2, "text-anchor": "middle" });
    text.textContent = "no generation evaluated yet";
    root.append(text);
    return root;
  }
  const values = rows.flatMap((s) => [s.best, s.median, s.worst ?? s.median]);
  let [y0, y1] = extent(values);
  if (y1 === y0) {
    y0 -= Math.abs(y0) * 0.1 || 1;
    y1 += Math.abs(y1) * 0.1 || 1;
  }
  const pad = (y1 - y0) * 0.06;
  y0 -= pad;
  y1 += pad;
  const [g0, g1raw] = extent(rows.map((s) => s.generation));
  const g1 = g1raw === g0 ? g0 + 1 : g1raw;
  const sx = (g) => m.left + ((g - g0) / (g1 - g0)) * (width - m.left - m.right);
  const sy = (y) => height - m.bottom - ((y - y0) / (y1 - y0)) * (height - m.top - m.bottom);
  for (const t of ticks(y0, y1)) {
    root.append(svg("line", { x1: m.left, x2: width - m.right, y1: sy(t), y2: sy(t), class: "grid" }));
    const label = svg("text", { x: m.left - 6, y: sy(t) + 4, "text-anchor": "end" });
    label.textContent = fmt(t, 3);
    root.append(label);
  }
  for (const t of ticks(g0, g1, Math.min(8, g1 - g0)).filter((t) => Number.isInteger(t))) {
    const label = svg("text", { x: sx(t), y: height - m.bottom + 16, "text-anchor": "middle" });
    label.textContent = String(t);
    root.append(label);
  }
  const axisLabel = svg("text", { x: (m.left + width - m.right) / 2, y: height - 4, "text-anchor": "middle" });
  axisLabel.textContent = "generation";
  root.append(axisLabel);
  const yMid = (m.top + height - m.bottom) / 2;
  const yLabel = svg("text", { x: 14, y: yMid, "text-anchor": "middle", transform: `rotate(-90 14 ${yMid})`,
    class: "y-label" });
  yLabel.textContent = unit ? `fitness (${unit})` : "fitness";
  root.append(yLabel);
  root.append(svg("line", { x1: m.left, x2: width - m.right, y1: height - m.bottom, y2: height - m.bottom, class: "axis" }));
  root.append(svg("line", { x1: m.left, x2: m.left, y1: m.top, y2: height - m.bottom, class: "axis" }));
  const band = (lo, hi, cls) => {
    const top = rows.map((s) => `${sx(s.generation).toFixed(1)},${sy(hi(s)).toFixed(1)}`);
    const bottom = rows.slice().reverse().map((s) => `${sx(s.generation).toFixed(1)},${sy(lo(s)).toFixed(1)}`);
    root.append(svg("polygon", { points: top.concat(bottom).join(" "), class: cls }));
  };
  band((s) => s.worst ?? s.median, (s) => s.best, "range");
  band((s) => s.q1 ?? s.median, (s) => s.q3 ?? s.median, "iqr");
  const line = (get, cls) => {
    const pts = rows.map((s) => `${sx(s.generation).toFixed(1)},${sy(get(s)).toFixed(1)}`);
    root.append(svg("polyline", { points: pts.join(" "), class: cls }));
  };
  line((s) => s.median, "median");
  line((s) => s.best, "best");
  for (const s of rows) root.append(svg("circle", { cx: sx(s.generation), cy: sy(s.best), r: 2.5, fill: "#2f6fd6" }));
  return root;
}

export function chartLegend() {
  const item = (color, opacity, text) =>
    el("span", {}, el("i", { style: `background:${color};opacity:${opacity}` }), text);
  return el(
    "div",
    { class: "legend-row" },
    item("#2f6fd6", 1, "best"),
    item("#e0553a", 1, "median"),
    item("#e0553a", 0.35, "interquartile range"),
    item("#e0553a", 0.14, "worst to best"),
  );
}

// The run config's palette in grid order (1 soft, 2 stiff, 3 muscle+, 4 muscle-; evolution/config.py).
export function paletteOf(config) {
  const p = (config && config.palette) || {};
  const order = ["soft", "stiff", "muscle_pos", "muscle_neg"];
  const fallback = [[0, 1, 1, 1], [0, 0, 1, 1], [1, 0, 0, 1], [0, 1, 0, 1]];
  return order.map((key, i) => ({
    name: (p[key] && p[key].name) || key,
    color: (p[key] && p[key].color) || fallback[i],
  }));
}

function shade(rgb, factor) {
  const c = rgb.slice(0, 3).map((v) => Math.round(255 * Math.min(1, Math.max(0, v * factor))));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

// A drawing of a voxel grid (grid[x][y][z], 0 empty, k = palette[k - 1]) on a 2D canvas, seen from
// the side the MP4 renderer and the 3D viewer look from (engine/render.py's Camera: azimuth -60 degrees
// around +z from +x, elevation 25), orthographic: only faces without a neighbour that face the
// camera, far cubes first.
export const THUMB_AZIMUTH = -60;
export const THUMB_ELEVATION = 25;

export function drawVoxels(canvas, grid, palette) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width;
  const H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  if (!Array.isArray(grid) || grid.length === 0) {
    ctx.fillStyle = "#98a2b3";
    ctx.font = "12px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.fillText("no body", W / 2, H / 2);
    return;
  }
  const X = grid.length;
  const Y = grid[0].length;
  const Z = grid[0][0].length;
  const at = (x, y, z) => (x < 0 || y < 0 || z < 0 || x >= X || y >= Y || z >= Z ? 0 : grid[x][y][z]);
  const az = (THUMB_AZIMUTH * Math.PI) / 180;
  const elev = (THUMB_ELEVATION * Math.PI) / 180;
  // camera_basis of engine/render.py: offset points from the body to the eye; right and up span the screen
  const offset = [Math.cos(elev) * Math.cos(az), Math.cos(elev) * Math.sin(az), Math.sin(elev)];
  const right = [-Math.sin(az), Math.cos(az), 0];
  const up = [-Math.sin(elev) * Math.cos(az), -Math.sin(elev) * Math.sin(az), Math.cos(elev)];
  const dot = (a, x, y, z) => a[0] * x + a[1] * y + a[2] * z;
  const proj = (x, y, z) => [dot(right, x, y, z), -dot(up, x, y, z)];
  const corners = [];
  for (const x of [0, X]) for (const y of [0, Y]) for (const z of [0, Z]) corners.push(proj(x, y, z));
  const [u0, u1] = extent(corners.map((c) => c[0]));
  const [v0, v1] = extent(corners.map((c) => c[1]));
  const s = Math.min((W - 8) / (u1 - u0), (H - 8) / (v1 - v0));
  const ox = (W - s * (u1 + u0)) / 2;
  const oy = (H - s * (v1 + v0)) / 2;
  const P = (x, y, z) => {
    const [u, v] = proj(x, y, z);
    return [ox + s * u, oy + s * v];
  };
  const cells = [];
  for (let x = 0; x < X; x++) for (let y = 0; y < Y; y++) for (let z = 0; z < Z; z++) {
    if (grid[x][y][z] > 0) cells.push([x, y, z, dot(offset, x, y, z)]);
  }
  cells.sort((a, b) => a[3] - b[3]);
  ctx.lineJoin = "round";
  ctx.lineWidth = Math.max(0.5, s * 0.04);
  const face = (pts, fill) => {
    ctx.beginPath();
    pts.forEach(([px, py], i) => (i ? ctx.lineTo(px, py) : ctx.moveTo(px, py)));
    ctx.closePath();
    ctx.fillStyle = fill;
    ctx.fill();
    ctx.strokeStyle = "rgba(20,30,45,0.35)";
    ctx.stroke();
  };
  // the three axis directions the camera sees (the sign of each component of offset), the top lit most
  const sx = offset[0] >= 0 ? 1 : 0;
  const sy = offset[1] >= 0 ? 1 : 0;
  for (const [x, y, z] of cells) {
    const rgb = (palette[grid[x][y][z] - 1] || { color: [0.6, 0.6, 0.6, 1] }).color;
    const fx = x + sx; // the x face the camera sees: x + 1 from +x, x from -x
    const fy = y + sy;
    if (!at(x, y, z + 1)) face([P(x, y, z + 1), P(x + 1, y, z + 1), P(x + 1, y + 1, z + 1), P(x, y + 1, z + 1)], shade(rgb, 1.0));
    if (!at(x + 2 * sx - 1, y, z)) face([P(fx, y, z), P(fx, y + 1, z), P(fx, y + 1, z + 1), P(fx, y, z + 1)], shade(rgb, 0.78));
    if (!at(x, y + 2 * sy - 1, z)) face([P(x, fy, z), P(x + 1, fy, z), P(x + 1, fy, z + 1), P(x, fy, z + 1)], shade(rgb, 0.6));
  }
}

// Individuals fetched once per page (their genome and grid never change).
const individuals = new Map();

export function individual(id) {
  if (!individuals.has(id)) {
    const pending = api(`/individuals/${id}`);
    pending.catch(() => individuals.delete(id));
    individuals.set(id, pending);
  }
  return individuals.get(id);
}

export function thumbnail(id, palette, size = 120) {
  const canvas = el("canvas", { width: size * 2, height: size * 2, "data-individual": id });
  individual(id)
    .then((ind) => drawVoxels(canvas, ind.grid, palette))
    .catch(() => drawVoxels(canvas, null, palette));
  return canvas;
}

export function showError(node, error) {
  if (!node) return;
  node.hidden = !error;
  node.textContent = error ? (error.detail || String(error)) : "";
}

// Polls `refresh` every POLL_MS while it returns true, skipping while the tab is hidden.
export function poll(refresh) {
  let timer = null;
  const tick = async () => {
    let again = true;
    if (!document.hidden) {
      try {
        again = await refresh();
      } catch (error) {
        console.warn("refresh failed", error);
      }
    }
    if (again !== false) timer = setTimeout(tick, POLL_MS);
  };
  tick();
  return () => clearTimeout(timer);
}
