// The header's worker indicator, on every page (layout.html loads this module): how many workers this
// server heard from within its lease time (GET /workers), polled. Pages import workersNow() to say
// what a queued job waits for.
import { api, poll } from "./common.js";

// "no worker connected", "1 worker connected", "3 workers connected".
export function workersText(count) {
  if (count === 0) return "no worker connected";
  return `${count} worker${count === 1 ? "" : "s"} connected`;
}

// One line per worker for the indicator's tooltip: when it was last heard from and what it holds.
function describe(workers) {
  if (workers.count === 0) {
    return `No worker claimed a job or sent a heartbeat in the last ${workers.within_s} s. ` +
      `Start one: voxevo worker --server ${location.origin}`;
  }
  const lines = workers.data.map((w) => {
    const holding = w.job_ids.length ? `holding job ${w.job_ids.join(", ")}` : "idle";
    return `${w.worker_id}: heard ${Math.round(w.seen_s)} s ago, ${holding}`;
  });
  if (workers.count > workers.data.length) lines.push(`and ${workers.count - workers.data.length} more`);
  return lines.join("\n");
}

function show(workers) {
  const node = document.getElementById("workers");
  if (!node) return;
  node.hidden = workers === null;
  if (workers === null) return;
  node.classList.toggle("none", workers.count === 0);
  node.querySelector(".workers-text").textContent = workersText(workers.count);
  node.title = describe(workers);
}

// The server's current GET /workers answer ({ data, count, within_s }); the indicator shows it too.
export async function workersNow() {
  const workers = await api("/workers");
  show(workers);
  return workers;
}

poll(async () => {
  try {
    await workersNow();
  } catch {
    show(null); // a server without GET /workers: no indicator rather than a wrong one
  }
  return true;
});
