// One run: status and controls, fitness over generations, a MAP-Elites run's archive, its best designs,
// generation statistics and its config. Polled while the run can still change.
import { archiveFacts, archiveHeatmap } from "./archive.js";
import {
  api, badge, chartLegend, el, fact, fitnessChart, fitnessText, fmt, paletteOf, percent, poll, setupToken,
  showError, thumbnail,
} from "./common.js";

const runId = Number(location.pathname.split("/").pop());
const LIVE = new Set(["running", "paused"]);
const ALLOWED = { pause: ["running"], resume: ["paused"], cancel: ["running", "paused"] };
let palette = null;
let shownConfig = false;
let lastKey = null;
let unit = "";

function summary(run) {
  const p = run.progress;
  document.getElementById("title").textContent = `#${run.id} ${run.name || "run"}`;
  document.getElementById("crumb").textContent = `#${run.id} ${run.name || ""}`;
  document.getElementById("status").replaceChildren(badge(run.status));
  document.getElementById("bar").style.width = `${percent(p).toFixed(1)}%`;
  document.getElementById("progress-text").textContent =
    `${p.evaluations_done.toLocaleString("en")} of ${p.evaluations_total.toLocaleString("en")} evaluations`;
  const best = p.best_individual_id
    ? el("a", { href: `/ui/individuals/${p.best_individual_id}`, text: fitnessText(p.best_fitness, run.fitness_unit) })
    : fitnessText(p.best_fitness, run.fitness_unit);
  document.getElementById("facts").replaceChildren(
    fact("Task", taskText(run.config && run.config.task, run.fitness_unit), { id: "fact-task" }),
    fact("Generation", `${p.generation} / ${p.generations}`, { id: "fact-generation" }),
    fact("Best fitness", best),
    fact("Fragile", String(p.fragile)),
    fact("Failed", String(p.failed)),
    fact("Jobs queued", String(p.jobs_queued)),
    fact("Jobs leased", String(p.jobs_leased)),
    fact("Jobs failed", String(p.jobs_failed)),
    fact("Seed", String(run.seed)),
  );
  const warning = document.getElementById("warning");
  warning.hidden = !run.warning && !run.error;
  warning.textContent = [run.error, run.warning].filter(Boolean).join(" · ");
  for (const button of document.querySelectorAll("[data-action]")) {
    button.disabled = !ALLOWED[button.dataset.action].includes(run.status);
  }
}

// What the run's fitness measures, in words (evolution/tasks.py).
function taskText(task, fitnessUnit) {
  if (!task || !task.kind) return "–";
  const [t0, t1] = [`${fmt(task.settle_time ?? 0)} s`, `${fmt(task.sim_time)} s`];
  const what = {
    locomotion: `horizontal distance of the centre of mass at ${t1} from where it was at ${t0}`,
    jumping: `peak height of the centre of mass above its height at ${t0}, until ${t1}`,
    directed: `travel of the centre of mass along ${fmt(task.direction_deg ?? 0)}° from ${t0} to ${t1}`,
  }[task.kind] || task.kind;
  return `${task.kind}: ${what}, in ${fitnessUnit || "the task's unit"}`;
}

function config(run) {
  if (shownConfig || !run.config) return;
  shownConfig = true;
  const c = run.config;
  const grid = c.grid ? `${c.grid.x} × ${c.grid.y} × ${c.grid.z}` : "–";
  const task = c.task || {};
  document.getElementById("config-facts").replaceChildren(
    fact("Grid", grid),
    fact("Population", `${c.population ?? "–"}${c.newcomers ? ` + ${c.newcomers} new` : ""}`),
    fact("Generations", String(c.generations ?? "–")),
    fact("Algorithm", c.algorithm || "–"),
    fact("Task", task.kind ? `${task.kind}, ${task.sim_time} s` : "–"),
    fact("Fragility threshold", fmt(c.fragility_threshold)),
  );
  document.getElementById("config").textContent = JSON.stringify(c, null, 2);
  document.getElementById("png").href = `/runs/${run.id}/fitness.png`;
}

function generations(stats) {
  const cell = (v) => el("td", { class: "num", text: fmt(v) });
  const rows = stats.slice().reverse().map((s) =>
    el("tr", {}, [s.generation, s.candidates, s.new, s.evaluated, s.selected, s.best, s.median, s.mean, s.invalid,
      s.diverged, s.failed].map(cell)),
  );
  document.querySelector("#generations tbody").replaceChildren(...rows);
  document.getElementById("generations-note").textContent =
    `Best, median and mean fitness in ${unit || "the task's unit"}; the run's evaluations are the sum of New.`;
  document.getElementById("chart").replaceChildren(fitnessChart(stats, unit));
  document.getElementById("chart-legend").replaceChildren(chartLegend());
}

function designs(best) {
  document.getElementById("no-best").hidden = best.length > 0;
  const cards = best.map((ind, rank) =>
    el(
      "a",
      { class: "design", href: `/ui/individuals/${ind.id}`, "data-individual": ind.id },
      thumbnail(ind.id, palette),
      el("div", { class: "rank" }, `#${rank + 1} · id ${ind.id} · gen ${ind.born}`),
      el("div", { class: "fit", text: fitnessText(ind.fitness, unit) }),
      ind.fragile ? badge("fragile") : null,
    ),
  );
  document.getElementById("best").replaceChildren(...cards);
}

function archive(found) {
  document.getElementById("archive-card").hidden = false;
  document.getElementById("no-archive").hidden = found.generation !== null;
  document.getElementById("archive-facts").replaceChildren(found.generation === null ? "" : archiveFacts(found));
  document.getElementById("archive").replaceChildren(found.generation === null ? "" : archiveHeatmap(found));
}

async function refresh() {
  const run = await api(`/runs/${runId}`);
  palette = palette || paletteOf(run.config);
  unit = run.fitness_unit;
  summary(run);
  config(run);
  const key = `${run.updated_at}:${run.progress.evaluations_done}:${run.status}`;
  if (key !== lastKey) {
    const elites = run.config && run.config.algorithm === "map_elites";
    const [stats, best, found] = await Promise.all([
      api(`/runs/${runId}/generations`),
      api(`/runs/${runId}/best?k=8`),
      elites ? api(`/runs/${runId}/archive`) : null,
    ]);
    generations(stats.data);
    designs(best.data);
    if (found) archive(found);
    lastKey = key;
  }
  return LIVE.has(run.status);
}

for (const button of document.querySelectorAll("[data-action]")) {
  button.addEventListener("click", async () => {
    const action = button.dataset.action;
    if (action === "cancel" && !confirm("Cancel this run? Its queued evaluations are dropped.")) return;
    const error = document.getElementById("action-error");
    try {
      summary(await api(`/runs/${runId}/${action}`, { method: "POST" }));
      showError(error, null);
      lastKey = null;
      await refresh();
    } catch (err) {
      const hint = err.status === 401 || err.status === 403 ? " (set the token at the top right)" : "";
      showError(error, { detail: `${action}: ${err.detail}${hint}` });
    }
  });
}

setupToken();
poll(refresh);
