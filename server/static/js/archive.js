// A MAP-Elites archive (GET /runs/{id}/archive) as a heatmap: one cell per archive cell, the first
// descriptor across, the second up, coloured by the elite's fitness; empty cells stay blank. Each filled
// cell links to its elite's page, like a "best designs" thumbnail.
import { el, fmt } from "./common.js";

const SVG = "http://www.w3.org/2000/svg";
// Viridis at five stops, interpolated linearly in RGB: the lowest fitness of the archive is the first
// colour, the highest the last (tests/server/test_dashboard.py computes the same colours).
export const FITNESS_STOPS = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];

function svg(tag, attrs = {}, text = null) {
  const node = document.createElementNS(SVG, tag);
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  if (text !== null) node.textContent = text;
  return node;
}

// The colour of t in [0, 1] on FITNESS_STOPS, as [r, g, b].
export function fitnessRgb(t) {
  const n = FITNESS_STOPS.length - 1;
  const pos = Math.min(Math.max(t, 0), 1) * n;
  const i = Math.min(Math.floor(pos), n - 1);
  const f = pos - i;
  return FITNESS_STOPS[i].map((a, k) => Math.round(a + (FITNESS_STOPS[i + 1][k] - a) * f));
}

// Where a fitness lies between the archive's lowest and highest (1 when they are equal).
function scaled(fitness, lo, hi) {
  return hi > lo ? (fitness - lo) / (hi - lo) : 1;
}

const rgb = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;

function rangeText(range) {
  return `[${fmt(range[0], 3)}, ${fmt(range[1], 3)}]`;
}

export function archiveHeatmap(archive, width = 760, height = 440) {
  const m = { left: 64, right: 150, top: 12, bottom: 52 };
  const [nx, ny] = archive.bins;
  const [xName, yName] = archive.descriptors;
  const [xRange, yRange] = archive.ranges;
  const pw = width - m.left - m.right;
  const ph = height - m.top - m.bottom;
  const cw = pw / nx;
  const ch = ph / ny;
  const root = svg("svg", {
    viewBox: `0 0 ${width} ${height}`, role: "img",
    "aria-label": `MAP-Elites archive over ${xName} and ${yName}, coloured by fitness`,
  });
  root.append(svg("rect", { x: m.left, y: m.top, width: pw, height: ph, class: "frame" }));
  const fits = archive.data.map((c) => c.fitness);
  const lo = Math.min(...fits);
  const hi = Math.max(...fits);
  for (const c of archive.data) {
    const [i, j] = c.index;
    const values = Object.entries(c.descriptors).map(([k, v]) => `${k} ${fmt(v, 3)}`).join(", ");
    const link = svg("a", {
      href: `/ui/individuals/${c.individual_id}`, class: "elite", "data-individual": c.individual_id,
      "data-cell": c.cell,
    });
    const rect = svg("rect", {
      x: m.left + i * cw, y: m.top + (ny - 1 - j) * ch, width: cw, height: ch,
      fill: rgb(fitnessRgb(scaled(c.fitness, lo, hi))),
    });
    rect.append(svg("title", {}, `id ${c.individual_id} · gen ${c.born} · fitness ${fmt(c.fitness)} ${
      archive.fitness_unit} · ${values} · ${c.n_voxels ?? "–"} voxels`));
    link.append(rect);
    root.append(link);
  }
  axes(root, archive, { m, pw, ph, width, height, xName, yName, xRange, yRange });
  if (archive.data.length > 0) legend(root, archive, lo, hi, { m, ph, width });
  return root;
}

function axes(root, archive, g) {
  const { m, pw, ph, height } = g;
  const bottom = m.top + ph;
  const tick = (x, y, text, anchor) => root.append(svg("text", { x, y, "text-anchor": anchor, class: "tick" }, text));
  tick(m.left, bottom + 16, fmt(g.xRange[0], 3), "start");
  tick(m.left + pw, bottom + 16, fmt(g.xRange[1], 3), "end");
  tick(m.left - 6, bottom, fmt(g.yRange[0], 3), "end");
  tick(m.left - 6, m.top + 10, fmt(g.yRange[1], 3), "end");
  root.append(svg("text", { x: m.left + pw / 2, y: height - 12, "text-anchor": "middle", class: "axis-title" },
    `${g.xName} ${rangeText(g.xRange)} · ${archive.bins[0]} bins`));
  const yTitle = svg("text", {
    x: 0, y: 0, "text-anchor": "middle", class: "axis-title",
    transform: `translate(${m.left - 34},${m.top + ph / 2}) rotate(-90)`,
  }, `${g.yName} ${rangeText(g.yRange)} · ${archive.bins[1]} bins`);
  root.append(yTitle);
}

function legend(root, archive, lo, hi, g) {
  const { m, ph, width } = g;
  const x = width - m.right + 28;
  const gradient = svg("linearGradient", { id: "fitness-scale", x1: 0, y1: 1, x2: 0, y2: 0 });
  FITNESS_STOPS.forEach((c, k) => {
    gradient.append(svg("stop", { offset: k / (FITNESS_STOPS.length - 1), "stop-color": rgb(c) }));
  });
  const defs = svg("defs");
  defs.append(gradient);
  root.append(defs);
  root.append(svg("rect", { x, y: m.top + 30, width: 16, height: ph - 30, fill: "url(#fitness-scale)", class: "scale" }));
  const title = svg("text", { x: x - 8, y: m.top + 6, class: "legend-title" });
  title.append(svg("tspan", { x: x - 8 }, "fitness "), svg("tspan", { x: x - 8, dy: 14 }, `(${archive.fitness_unit})`));
  root.append(title);
  root.append(svg("text", { x: x + 22, y: m.top + 40, class: "tick", "data-end": "max" }, fmt(hi)));
  if (hi > lo) root.append(svg("text", { x: x + 22, y: m.top + ph, class: "tick", "data-end": "min" }, fmt(lo)));
}

// The facts above the heatmap: generation, coverage and QD score.
export function archiveFacts(archive) {
  const share = `${(100 * archive.coverage).toFixed(1)} %`;
  return el(
    "span",
    { class: "muted" },
    `generation ${archive.generation} · ${archive.filled} of ${archive.cells} cells filled (${share}) · QD score ${
      fmt(archive.qd_score)} ${archive.fitness_unit}`,
  );
}
