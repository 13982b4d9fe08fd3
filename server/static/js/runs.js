// The runs page: every run with its status, progress, best fitness and a small fitness curve, polled.
import { api, ago, badge, el, fitnessText, percent, poll, setupToken, showError, sparkline } from "./common.js";

const body = document.querySelector("#runs tbody");
const curves = new Map(); // run id -> {key, stats}: generations are refetched only when the run changed

async function curve(run) {
  const key = `${run.updated_at}:${run.progress.evaluations_done}`;
  const known = curves.get(run.id);
  if (known && known.key === key) return known.stats;
  const stats = (await api(`/runs/${run.id}/generations`)).data;
  curves.set(run.id, { key, stats });
  return stats;
}

function row(run, stats) {
  const p = run.progress;
  const best = p.best_individual_id
    ? el("a", { href: `/ui/individuals/${p.best_individual_id}`, text: fitnessText(p.best_fitness, run.fitness_unit) })
    : fitnessText(p.best_fitness, run.fitness_unit);
  return el(
    "tr",
    { "data-run": run.id },
    el("td", {}, el("a", { href: `/ui/runs/${run.id}` }, `#${run.id} `, el("strong", { text: run.name || "run" }))),
    el("td", {}, badge(run.status)),
    el(
      "td",
      { class: "progress-cell" },
      el("div", { class: "bar" }, el("span", { style: `width:${percent(p).toFixed(1)}%` })),
      el(
        "small",
        { class: "progress-text" },
        `generation ${p.generation}/${p.generations} · ${p.evaluations_done.toLocaleString("en")}` +
          ` of ${p.evaluations_total.toLocaleString("en")} evaluations`,
      ),
    ),
    el("td", { class: "num" }, best),
    el("td", {}, sparkline(stats)),
    el("td", { class: "num" }, String(p.fragile)),
    el("td", { class: "muted", text: ago(run.updated_at) }),
  );
}

async function refresh() {
  const error = document.getElementById("error");
  try {
    const runs = (await api("/runs?limit=100")).data;
    const stats = await Promise.all(runs.map((run) => curve(run).catch(() => [])));
    body.replaceChildren(...runs.map((run, i) => row(run, stats[i])));
    document.getElementById("empty").hidden = runs.length > 0;
    document.getElementById("updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
    showError(error, null);
  } catch (err) {
    showError(error, err);
  }
  return true; // new runs may come at any time
}

setupToken();
poll(refresh);
