// The page of `tune serve`: plain fetch() against the same JSON API as any client (no build step).
"use strict";

const view = document.getElementById("view");
const tokenInput = document.getElementById("token");
tokenInput.value = localStorage.getItem("quadtune-token") || "";
tokenInput.addEventListener("change", () => localStorage.setItem("quadtune-token", tokenInput.value));
let generation = 0; // bumped on every page change: a poll of an older page stops

// Poll with setTimeout after each answer, never setInterval: a slow answer delays the next poll instead of piling them up.
function poll(fn, ms) {
  const mine = generation;
  const tick = async () => {
    if (mine !== generation) return;
    let again = false;
    try { again = await fn(); } catch (e) { again = true; }
    if (again && mine === generation) setTimeout(tick, ms);
  };
  return tick();
}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v); else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

async function api(path, options = {}) {
  const headers = tokenInput.value ? { Authorization: "Bearer " + tokenInput.value } : {};
  const reply = await fetch(path, { ...options, headers });
  const type = reply.headers.get("content-type") || "";
  const body = type.includes("json") ? await reply.json() : await reply.text();
  if (!reply.ok) throw new Error(body.detail || body || reply.statusText);
  return body;
}

const seconds = (s) => (s == null ? "" : s < 100 ? s.toFixed(1) + " s" : (s / 60).toFixed(1) + " min");
const optionsText = (o) => Object.entries(o).map(([k, v]) => (v === true ? "--" + k : `--${k} ${v}`)).join(" ");

// ------------------------------------------------------------------ the job list and the design form

let oldest = null;
const picked = new Set();

async function home() {
  view.replaceChildren(document.getElementById("home").content.cloneNode(true));
  oldest = null;
  picked.clear();
  document.getElementById("design-form").addEventListener("submit", submitDesign);
  document.getElementById("more").addEventListener("click", () => listJobs(true));
  document.getElementById("compare").addEventListener("click", () => { location.hash = "#/compare/" + [...picked].join("/"); });
  await poll(async () => { await listJobs(false); return true; }, 2000);
}

async function listJobs(older) {
  const tbody = document.querySelector("#jobs tbody");
  if (!tbody) return;
  const shown = tbody.children.length;
  const query = older && oldest != null ? `?before=${oldest}` : `?limit=${Math.min(1000, Math.max(100, shown))}`;
  const jobs = await api("/api/jobs" + query);
  if (!older) tbody.replaceChildren();
  for (const job of jobs) {
    const box = el("input", { type: "checkbox", title: "pick for side-by-side" });
    box.checked = picked.has(job.id);
    box.disabled = job.command !== "design" || job.state !== "done";
    box.addEventListener("change", () => { box.checked ? picked.add(job.id) : picked.delete(job.id); updateCompare(); });
    tbody.append(el("tr", { "data-job": job.id },
      el("td", {}, box), el("td", {}, el("a", { href: "#/job/" + job.id }, job.id)), el("td", {}, job.command),
      el("td", {}, optionsText(job.options)), el("td", { class: "state-" + job.state }, job.state),
      el("td", {}, job.error || job.progress), el("td", {}, seconds(job.wall_time))));
  }
  if (jobs.length) oldest = Math.min(oldest ?? Infinity, ...jobs.map((j) => j.created));
  const health = await api("/api/health");
  document.getElementById("health").textContent =
    `v${health.version} · ${health.workers} workers · ${health.jobs.running} running, ${health.jobs.queued} queued`;
}

function updateCompare() {
  const button = document.getElementById("compare");
  if (button) button.disabled = picked.size !== 2;
}

async function submitDesign(event) {
  event.preventDefault();
  const form = event.target;
  const error = document.getElementById("design-error");
  error.textContent = "";
  const options = { axis: form.axis.value, controller: form.controller.value, seed: Number(form.seed.value) };
  if (form.nominal.checked) options.nominal = true;
  if (form.extra.value.trim()) {
    try { Object.assign(options, JSON.parse(form.extra.value)); } catch (e) { error.textContent = "more options: " + e.message; return; }
  }
  const data = new FormData();
  if (form.rig.value) options.rig = form.rig.value;
  else if (form.rigfile.files[0]) data.append("rig", form.rigfile.files[0]);
  if (form.specfile.files[0]) data.append("spec", form.specfile.files[0]);
  data.append("options", JSON.stringify(options));
  try {
    const reply = await api("/api/jobs/design", { method: "POST", body: data });
    location.hash = "#/job/" + reply.job.id;
  } catch (e) {
    error.textContent = e.message;
  }
}

// ------------------------------------------------------------------ one job, and two side by side

async function jobPane(id, pane) {
  const job = await api("/api/jobs/" + id);
  const head = el("div", {},
    el("h2", {}, `${job.command} ${job.id}`),
    el("p", {}, el("code", {}, "tune " + job.argv.join(" "))),
    el("p", {}, "state ", el("b", { class: "state-" + job.state, id: "state" }, job.state),
      job.exit_code != null ? ` (exit ${job.exit_code})` : "", " · queued ", seconds(job.queued_time), " · ran ", seconds(job.wall_time)));
  const parts = [head];
  if (job.state === "queued" || job.state === "running") {
    parts.push(el("p", {}, el("progress", { max: 1, value: job.fraction ?? 0 }), " ", job.progress));
    parts.push(el("button", { onclick: async () => { await api(`/api/jobs/${id}/cancel`, { method: "POST" }); } }, "Cancel"));
  }
  if (job.note) parts.push(el("p", { class: "hint" }, job.note));
  if (job.error) parts.push(el("p", { class: "error" }, job.error));
  if (job.state === "done" || job.state === "failed") {
    const artifacts = await api(`/api/jobs/${id}/artifacts`);
    const plots = el("div", { class: "plots" });
    for (const a of artifacts.filter((a) => a.path.endsWith(".png"))) plots.append(el("img", { src: a.url, alt: a.path, title: a.path }));
    parts.push(plots);
    const summary = artifacts.find((a) => a.path === "summary.json");
    if (summary) parts.push(yieldTable(await api(summary.url)));
    if (job.command === "design" && job.state === "done") {
      parts.push(el("button", { onclick: () => sweepOf(id) }, "Sweep the recommended designs (2,000 scenarios)"));
    }
    parts.push(el("h3", {}, "Files"), el("ul", { id: "files" }, ...artifacts.map((a) =>
      el("li", {}, el("a", { href: a.url, download: a.path.split("/").pop() }, a.path), ` (${a.size} bytes)`))));
    const md = artifacts.find((a) => a.path === "summary.md");
    if (md) parts.push(el("h3", {}, "summary.md"), el("pre", {}, await (await fetch(md.url)).text()));
    const stdout = await api(`/api/jobs/${id}/log/stdout`);
    if (stdout) parts.push(el("h3", {}, "output"), el("pre", {}, stdout));
  }
  pane.replaceChildren(...parts);
  return job;
}

function yieldTable(summary) {
  const rows = summary.designs.map((d) => el("tr", {},
    el("td", {}, d.file), el("td", { class: d.pass ? "" : "fail" }, (100 * d.yield).toFixed(2) + " %"),
    el("td", {}, d.worst.binding ?? ""), el("td", {}, d.worst.margin == null ? "" : d.worst.margin.toFixed(3))));
  return el("div", {}, el("h3", {}, `Yield over ${summary.samples} scenarios (threshold ${(100 * summary.threshold).toFixed(0)} %)`),
    el("table", { class: "yield" }, el("tr", {}, el("th", {}, "file"), el("th", {}, "yield"), el("th", {}, "worst case binds"),
      el("th", {}, "worst margin")), ...rows));
}

async function sweepOf(id) {
  const data = new FormData();
  data.append("from_job", id);
  data.append("options", JSON.stringify({ samples: 2000 }));
  const reply = await api("/api/jobs/sweep", { method: "POST", body: data });
  location.hash = "#/job/" + reply.job.id;
}

async function jobPage(id) {
  const pane = el("section", { class: "card" });
  view.replaceChildren(pane);
  await poll(async () => {
    const job = await jobPane(id, pane);
    return job.state === "queued" || job.state === "running";
  }, 1000);
}

async function comparePage(a, b) {
  const left = el("section", { class: "card" }), right = el("section", { class: "card" });
  view.replaceChildren(el("div", { class: "side" }, left, right));
  await Promise.all([jobPane(a, left), jobPane(b, right)]);
}

async function route() {
  generation += 1;
  const parts = location.hash.replace(/^#\/?/, "").split("/");
  try {
    if (parts[0] === "job" && parts[1]) await jobPage(parts[1]);
    else if (parts[0] === "compare" && parts[2]) await comparePage(parts[1], parts[2]);
    else await home();
  } catch (e) {
    view.replaceChildren(el("p", { class: "error" }, e.message));
  }
}

window.addEventListener("hashchange", route);
route();
