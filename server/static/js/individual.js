// One individual: metrics and fragility, downloads, the 3D replay and its lineage.
import {
  ApiError, api, badge, drawVoxels, el, fact, fmt, paletteOf, setupToken, showError,
} from "./common.js";
import { workersNow } from "./workers.js";

const id = Number(location.pathname.split("/").pop());
const message = document.getElementById("viewer-msg");

function say(text, ...extra) {
  message.hidden = false;
  message.replaceChildren(el("div", { text }), ...extra);
}

function fragility(ind, run) {
  const threshold = run.config && run.config.fragility_threshold;
  if (ind.status !== "ok") {
    const reason = ind.error || (ind.metrics && ind.metrics.reason) || "no reason recorded";
    return [badge(ind.status), `Not evaluated to a fitness: ${reason}`];
  }
  if (ind.fragile === null || ind.fragile === undefined) {
    return [
      badge("not checked", "pending"),
      "Not re-evaluated: only individuals that raised the run's best fitness are simulated again at half the time step.",
    ];
  }
  const change = ind.fitness_half !== null && ind.fitness !== 0
    ? Math.abs(ind.fitness_half - ind.fitness) / Math.abs(ind.fitness)
    : Infinity;
  const changeText = Number.isFinite(change) ? `${fmt(100 * change, 3)} %` : "an unbounded amount";
  const limit = threshold === undefined ? "the threshold" : `the threshold ${fmt(100 * threshold, 3)} %`;
  const verdict = ind.fragile ? "more than" : "within";
  const text =
    `At half the time step its fitness is ${fmt(ind.fitness_half)} against ${fmt(ind.fitness)}: ` +
    `it moves by ${changeText}, ${verdict} ${limit}` +
    (ind.fragile ? ", so the design is taken to exploit the integrator rather than the physics." : ".");
  return [ind.fragile ? badge("fragile") : badge("robust"), text];
}

function facts(ind, run) {
  const parents = ind.parent_ids.length
    ? ind.parent_ids.flatMap((p, i) => [i ? ", " : "", el("a", { href: `/ui/individuals/${p}`, text: `#${p}` })])
    : ["–"];
  document.getElementById("facts").replaceChildren(
    fact("Fitness", fmt(ind.fitness)),
    fact("Fitness at half dt", fmt(ind.fitness_half)),
    fact("Born in generation", String(ind.born)),
    fact("Age", String(ind.age)),
    fact("Variation", ind.variation),
    fact("Parents", el("span", {}, ...parents)),
    fact("Run", el("a", { href: `/ui/runs/${run.id}`, text: `#${run.id} ${run.name || ""}` })),
    fact("Evaluated by", ind.reused_from ? `reused from #${ind.reused_from}` : ind.worker_id || "–"),
  );
  const rows = [];
  for (const [key, value] of Object.entries(ind.objectives || {})) rows.push([`objective: ${key}`, value]);
  for (const [key, value] of Object.entries(ind.metrics || {})) {
    if (key === "phenotype") continue; // a long key, not a measurement
    rows.push([key, typeof value === "object" && value !== null ? JSON.stringify(value) : value]);
  }
  if (ind.eval_wall_s !== null) rows.push(["evaluation wall time (s)", ind.eval_wall_s]);
  if (ind.error) rows.push(["error", ind.error]);
  if (!rows.length) rows.push(["(none recorded)", null]);
  document.querySelector("#metrics tbody").replaceChildren(
    ...rows.map(([k, v]) => el("tr", {}, el("th", { text: k }), el("td", { text: fmt(v) }))),
  );
}

async function downloads(ind) {
  const list = document.getElementById("downloads");
  const link = (href, text, name) => el("li", {}, el("a", { href, download: name, text }));
  const items = [
    link(`/individuals/${id}/scene.vxa`, "Scene as VXA (VoxCAD, voxcraft)", `individual-${id}.vxa`),
    link(`/individuals/${id}`, "Individual as JSON (genome, grid, metrics)", `individual-${id}.json`),
  ];
  const video = el("li", { id: "video-item", class: "muted", text: "MP4: checking…" });
  list.replaceChildren(...items, video);
  if (ind.status === "invalid") {
    video.textContent = "MP4: an invalid body has nothing to render";
    return;
  }
  const response = await api(`/individuals/${id}/video`, { raw: true });
  if (response.status === 200) {
    if (response.body) response.body.cancel();
    video.className = "";
    video.replaceChildren(el("a", { href: `/individuals/${id}/video`, download: `individual-${id}.mp4`, text: "Replay as MP4" }));
    return;
  }
  const detail = await response.json().catch(() => ({}));
  if (response.status === 202) {
    video.replaceChildren(...(await waitingFor(detail, "video")));
    setTimeout(() => downloads(ind), 4000);
    return;
  }
  const render = el("button", { type: "button", text: response.status === 409 ? "Render again" : "Render MP4" });
  const error = el("span", { class: "error" });
  render.addEventListener("click", async () => {
    try {
      await api(`/individuals/${id}/video`, { method: "POST" });
      downloads(ind);
    } catch (err) {
      error.textContent = ` ${err.detail}`;
    }
  });
  video.className = "";
  video.replaceChildren(
    response.status === 409 ? `MP4: ${detail.detail || "rendering failed"} ` : "MP4: not rendered yet ",
    render,
    error,
  );
}

function lineage(nodes) {
  const byLocal = new Map(nodes.map((n) => [n.local_id, n]));
  const seen = new Set();
  const item = (node) => {
    const label = el(
      "span",
      { class: `node${node.depth === 0 ? " here" : ""}` },
      node.depth === 0 ? el("span", { text: `#${node.id}` }) : el("a", { href: `/ui/individuals/${node.id}`, text: `#${node.id}` }),
      el("span", { class: "meta", text: `gen ${node.born} · ${node.variation} · fitness ${fmt(node.fitness)}` }),
    );
    const li = el("li", { "data-individual": node.id }, label);
    if (seen.has(node.id)) {
      li.append(el("span", { class: "meta", text: " (shown above)" }));
      return li;
    }
    seen.add(node.id);
    const parents = node.parent_ids.map((p) => byLocal.get(p)).filter(Boolean);
    if (parents.length) li.append(el("ul", {}, ...parents.map(item)));
    return li;
  };
  const root = nodes.find((n) => n.depth === 0);
  document.getElementById("ancestors").replaceChildren(root ? el("ul", {}, item(root)) : "–");
}

function children(list) {
  const node = document.getElementById("children");
  if (!list.length) {
    node.replaceChildren(el("li", { class: "muted", text: "No children (yet)." }));
    return;
  }
  node.replaceChildren(
    ...list.map((c) =>
      el(
        "li",
        { "data-individual": c.id },
        el("a", { href: `/ui/individuals/${c.id}`, text: `#${c.id}` }),
        el("span", { class: "muted", text: ` gen ${c.born} · ${c.variation} · fitness ${fmt(c.fitness)}` }),
      ),
    ),
  );
}

async function record(url) {
  try {
    await api(url, { method: "POST" });
    replay();
  } catch (err) {
    const hint = err.status === 401 || err.status === 403 ? " Set the token at the top right." : "";
    say(`Could not ask for the replay: ${err.detail}.${hint}`, el("button", { type: "button", text: "Try again", onclick: () => record(url) }));
  }
}

// What a pending render waits for, as say()'s arguments: the worker working on its job, or the queue
// and how many workers are connected, or, with none connected, how to start one. `what` names the
// work: the replay (a trajectory the worker simulates and sends) or the video (an MP4 it renders).
const WORK = {
  replay: { doing: "Recording the replay", busy: "is simulating it", sends: "sends the trajectory here", records: "records it" },
  video: { doing: "MP4", busy: "is rendering it", sends: "sends the video here", records: "renders it" },
};

async function waitingFor(pending, what = "replay") {
  const w = WORK[what];
  const job = pending.job_id ? `job ${pending.job_id}` : "its job";
  const workers = await workersNow().catch(() => null);
  if (workers === null) return [`${w.doing}: ${job} waits for a worker to take it; the worker ${w.sends}…`];
  const holder = workers.data.find((x) => x.job_ids.includes(pending.job_id));
  if (holder) return [`${w.doing}: worker ${holder.worker_id} ${w.busy} (${job}) and ${w.sends}…`];
  if (workers.count > 0) {
    const which = workers.count === 1 ? "the one connected worker" : `one of the ${workers.count} connected workers`;
    return [`${w.doing}: ${job} is queued, waiting for ${which} to take it…`];
  }
  return [
    `Waiting for a worker: ${job} is queued, but no worker is connected to this server, so nothing ${w.records} yet.`,
    el("div", {}, "Start one beside the server: ", el("code", { text: `voxevo worker --server ${location.origin}` }),
      ", or serve with ", el("code", { text: "voxevo serve --workers 1" }), "."),
  ];
}

async function replay() {
  const url = `/individuals/${id}/trajectory`;
  const response = await api(url, { raw: true });
  if (response.status === 200) {
    const { parseTrajectory } = await import("./viewer.js");
    start(parseTrajectory(await response.arrayBuffer()));
    return;
  }
  const body = await response.json().catch(() => ({}));
  if (response.status === 202) {
    say(...(await waitingFor(body)));
    setTimeout(replay, 1000 * (body.retry_after_s || 2));
  } else if (response.status === 404) {
    const workers = await workersNow().catch(() => null);
    const none = workers && workers.count === 0 ? " No worker is connected to this server now." : "";
    say(
      `This replay has not been recorded yet. A worker records it once asked (as for a video).${none}`,
      el("button", { type: "button", class: "primary", text: "Record the replay", onclick: () => record(url) }),
    );
  } else if (response.status === 409) {
    say(body.detail || "Recording failed.", el("button", { type: "button", text: "Try again", onclick: () => record(url) }));
  } else {
    say(`The replay could not be read: ${body.detail || response.statusText}`);
  }
}

async function start(trajectory) {
  const { Replay } = await import("./viewer.js");
  const canvas = document.getElementById("replay-canvas");
  let viewer;
  try {
    viewer = new Replay(canvas, trajectory);
  } catch (err) {
    say(`The 3D view needs WebGL, which this browser does not offer (${err.message}).`);
    return;
  }
  window.voxevoReplay = viewer; // for tests and the console
  message.hidden = true;
  const h = trajectory.header;
  const player = document.getElementById("player");
  const play = document.getElementById("play");
  const scrub = document.getElementById("scrub");
  const time = document.getElementById("time");
  player.hidden = false;
  scrub.max = String(h.frames - 1);
  scrub.step = "any";
  viewer.onChange((v) => {
    if (document.activeElement !== scrub) scrub.value = String(v.frame);
    const t = v.time - trajectory.times[0];
    time.textContent = `t ${t.toFixed(2)} s / ${v.duration.toFixed(2)} s`;
    play.textContent = v.playing ? "Pause" : "Play";
  });
  play.addEventListener("click", () => (viewer.playing ? viewer.pause() : viewer.play()));
  scrub.addEventListener("input", () => {
    viewer.playing = false;
    viewer.seek(Number(scrub.value));
  });
  document.getElementById("speed").addEventListener("change", (e) => (viewer.speed = Number(e.target.value)));
  document.getElementById("follow").addEventListener("change", (e) => viewer.setFollow(e.target.checked));
  document.getElementById("reset-view").addEventListener("click", () => viewer.resetView());
  viewer.seek(0);
  const used = [...new Set(h.voxel_material)].sort((a, b) => a - b);
  document.getElementById("legend").replaceChildren(
    ...used.map((k) => {
      const m = h.materials[k - 1];
      const [r, g, b] = m.color.map((c) => Math.round(255 * c));
      const count = h.voxel_material.filter((v) => v === k).length;
      return el("li", {}, el("i", { style: `background:rgb(${r},${g},${b})` }), `${m.name} (${count})`);
    }),
    ...(h.floor ? [] : [el("li", { class: "muted", text: "no floor in this scene" })]),
  );
  const note = [`${h.frames} frames at ${fmt(h.fps)} fps, ${h.voxels} voxels`];
  if (h.fitness !== undefined && h.fitness !== null) {
    note.push(`replayed fitness ${fmt(h.fitness)}${h.matches ? " (equals the stored one)" : " (differs from the stored one)"}`);
  }
  document.getElementById("replay-note").textContent = note.join(" · ");
}

async function main() {
  setupToken();
  let ind;
  try {
    ind = await api(`/individuals/${id}`);
  } catch (err) {
    say(err instanceof ApiError ? err.detail : String(err));
    return;
  }
  const run = await api(`/runs/${ind.run_id}`);
  document.getElementById("title").textContent = `Individual #${ind.id}`;
  document.getElementById("crumb").textContent = `individual #${ind.id}`;
  const runLink = document.getElementById("run-link");
  runLink.href = `/ui/runs/${run.id}`;
  runLink.textContent = `#${run.id} ${run.name || ""}`;
  document.getElementById("status").replaceChildren(badge(ind.status));
  const [tag, why] = fragility(ind, run);
  document.getElementById("fragile").replaceChildren(ind.status === "ok" ? tag : "");
  document.getElementById("why").textContent = why;
  facts(ind, run);
  drawVoxels(document.getElementById("thumb"), ind.grid, paletteOf(run.config));
  downloads(ind).catch((err) => showError(document.getElementById("video-item"), err));
  api(`/individuals/${id}/lineage`).then((l) => lineage(l.data));
  api(`/individuals/${id}/children`).then((c) => children(c.data));
  if (ind.status === "invalid") say("An invalid body has nothing to replay.");
  else replay();
}

main();
