// The page of `tune serve`: plain fetch() against the same JSON API as any client (no build step, no inline script).
// Everything a job carries (its options, file names, error lines, results) is put on the page as text, never as HTML.
"use strict";

const view = document.getElementById("view");
const tokenInput = document.getElementById("token");
tokenInput.value = sessionStorage.getItem("quadtune-token") || "";
tokenInput.addEventListener("change", () => { sessionStorage.setItem("quadtune-token", tokenInput.value); route(); });
let generation = 0; // bumped on every page change: a poll of an older page stops

// Poll with setTimeout after each answer, never setInterval: a slow answer delays the next poll instead of piling them up.
function poll(fn, ms) {
  const mine = generation;
  const tick = async () => {
    if (mine !== generation) return;
    let again = false;
    try { again = await fn(); } catch (e) {
      // a 4xx (no such job, a wrong or missing token) will not mend by itself: say so and stop; anything else is retried
      if (e.status >= 400 && e.status < 500) { view.replaceChildren(el("p", { class: "error", id: "refused" }, e.message)); return; }
      again = true;
    }
    if (again && mine === generation) setTimeout(tick, ms);
  };
  return tick();
}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v == null) continue;
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v); else node.setAttribute(k, v);
  }
  for (const c of children) if (c != null) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs = {}, ...children) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

function headers() { return tokenInput.value ? { Authorization: "Bearer " + tokenInput.value } : {}; }

async function api(path, options = {}) {
  const reply = await fetch(path, { ...options, headers: headers() });
  const type = reply.headers.get("content-type") || "";
  const body = type.includes("json") ? await reply.json() : await reply.text();
  if (!reply.ok) {
    const error = new Error((body && body.detail) || body || reply.statusText);
    error.status = reply.status;
    throw error;
  }
  return body;
}

// An artifact is an attachment behind the token: fetched with it, shown from a blob URL.
async function blobURL(url) {
  const reply = await fetch(url, { headers: headers() });
  if (!reply.ok) throw new Error(`${url}: ${reply.status}`);
  return URL.createObjectURL(await reply.blob());
}

const seconds = (s) => (s == null ? "" : s < 100 ? s.toFixed(1) + " s" : (s / 60).toFixed(1) + " min");
const optionsText = (o) => Object.entries(o).map(([k, v]) => (v === true ? "--" + k : `--${k} ${v}`)).join(" ");
const num = (v, digits = 3) => (v == null ? "" : typeof v === "number" ? Number(v.toPrecision(digits)).toString() : String(v));
const percent = (v) => (v == null ? "" : (100 * v).toFixed(1) + " %");

// What a job's state means to its reader: exit 1 is a command that ran and says a design fails the spec.
function verdict(job) {
  if (job.state === "done" && job.exit_code === 1) return { text: "fails the spec", cls: "state-fails" };
  return { text: job.state, cls: "state-" + job.state };
}

async function updateHealth() {
  const health = await api("/api/health");
  document.getElementById("health").textContent =
    `v${health.version} · ${health.workers} workers · ${health.jobs.running} running, ${health.jobs.queued} queued`;
}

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
    const box = el("input", { type: "checkbox", title: "pick 2 to 4 designs to compare" });
    box.checked = picked.has(job.id);
    box.disabled = job.command !== "design" || job.state !== "done";
    box.addEventListener("change", () => { box.checked ? picked.add(job.id) : picked.delete(job.id); updateCompare(); });
    const v = verdict(job);
    tbody.append(el("tr", { "data-job": job.id },
      el("td", {}, box), el("td", {}, el("a", { href: "#/job/" + job.id }, job.id)), el("td", {}, job.command),
      el("td", { class: "options" }, optionsText(job.options)), el("td", { class: v.cls }, v.text),
      el("td", {}, job.error || job.progress), el("td", {}, seconds(job.wall_time))));
  }
  if (jobs.length) oldest = Math.min(oldest ?? Infinity, ...jobs.map((j) => j.created));
  updateCompare();
  await updateHealth();
}

function updateCompare() {
  const button = document.getElementById("compare");
  if (button) button.disabled = picked.size < 2 || picked.size > 4;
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

// ------------------------------------------------------------------ results as tables

const METRICS = [["rise_time", "rise [s]"], ["settling_time", "settling [s]"], ["overshoot", "overshoot [%]"],
  ["steady_state_error", "ss error [%]"], ["peak_u", "peak |u| [PWM]"]];
const MARGINS = [["gain_margin_upper_db", "gain margin [dB]"], ["phase_margin_deg", "phase margin [deg]"],
  ["delay_margin_ms", "delay margin [ms]"], ["disk_margin", "disk margin"]];

const passCell = (pass) => el("td", { class: pass ? "pass" : "fail" }, pass ? "PASS" : "FAIL");
const worstMargin = (d, key) => (d.margins && d.margins.worst && d.margins.worst[key] ? d.margins.worst[key].value : null);
const gainValue = (v) => (Array.isArray(v) ? "[" + v.map(gainValue).join(", ") + "]"
  : v !== null && typeof v === "object" ? "{" + gainsText(v) + "}" : num(v, 4));  // a 2dof's model is a table of its own
const gainsText = (g) => Object.entries(g || {}).map(([k, v]) => `${k} = ${gainValue(v)}`).join(", ");

function designTable(results) {
  const head = el("tr", {}, ...["file", "verdict", "recommended", "binds", "margin", ...METRICS.map((m) => "worst " + m[1]),
    ...MARGINS.map((m) => m[1])].map((h) => el("th", {}, h)));
  const columns = 5 + METRICS.length + MARGINS.length;
  // each design's gains on a row of their own under it, the table's whole width: a column of them did not fit 1280 px
  const rows = results.designs.flatMap((d) => [el("tr", { "data-file": d.file },
    el("td", {}, d.file), passCell(d.pass), el("td", {}, d.recommended ? "recommended" : ""),
    el("td", { title: d.binding_scenario || "" }, d.binding || ""), el("td", {}, percent(d.margin)),
    ...METRICS.map(([k]) => el("td", {}, num(d.worst && d.worst[k]))),
    ...MARGINS.map(([k]) => el("td", {}, num(worstMargin(d, k))))),
    el("tr", { class: "gains-row", "data-gains": d.file }, el("td", { class: "gains", colspan: String(columns) },
      "gains: " + gainsText(d.gains)))]);
  return el("div", { class: "scroll" }, el("h3", {}, "Designs (worst case over the uncertainty set)"),
    el("table", { class: "results design" }, head, ...rows));
}

function sweepTable(results) {
  const rows = results.designs.map((d) => el("tr", { "data-file": d.file },
    el("td", {}, d.file), el("td", { class: d.pass ? "pass" : "fail" }, percent(d.yield)),
    el("td", {}, (d.worst && d.worst.binding) || ""), el("td", {}, d.worst && d.worst.margin != null ? percent(d.worst.margin) : ""),
    el("td", {}, d.worst ? d.worst.label || "" : ""),
    el("td", {}, Object.entries(d.failures_by_binding || {}).map(([k, v]) => `${k}: ${v}`).join(", "))));
  return el("div", { class: "scroll" },
    el("h3", {}, `Yield over ${results.samples} scenarios (threshold ${(100 * results.threshold).toFixed(0)} %)`),
    el("table", { class: "results yield" }, el("tr", {}, ...["file", "yield", "worst case binds", "worst margin", "worst scenario",
      "failures by requirement"].map((h) => el("th", {}, h))), ...rows));
}

// ------------------------------------------------------------------ one job

async function jobPane(id, pane) {
  const job = await api("/api/jobs/" + id);
  const v = verdict(job);
  const parts = [
    el("h2", {}, `${job.command} ${job.id}`),
    el("p", {}, el("code", { class: "argv" }, "tune " + job.argv.join(" "))),
    el("p", {}, "state ", el("b", { class: v.cls, id: "state" }, v.text),
      job.exit_code != null ? ` (exit ${job.exit_code})` : "", " · queued ", seconds(job.queued_time), " · ran ", seconds(job.wall_time)),
  ];
  if (job.parent) parts.push(el("p", { id: "lineage" }, "gain files from design ", el("a", { href: "#/job/" + job.parent }, job.parent)));
  if (job.state === "queued" || job.state === "running") {
    const stage = job.state === "queued" ? "waiting for a worker" : job.progress || "started";
    parts.push(el("p", { id: "stage" }, "stage: ", el("b", {}, stage)));
    if (job.fraction != null) parts.push(el("progress", { max: 1, value: job.fraction }));
    parts.push(el("button", { onclick: async () => { await api(`/api/jobs/${id}/cancel`, { method: "POST" }); } }, "Cancel"));
  }
  if (job.note) parts.push(el("p", { class: "hint" }, job.note));
  if (job.error) parts.push(el("p", { class: "error", id: "error" }, job.error));
  if (job.state === "failed") {
    const stderr = await api(`/api/jobs/${id}/log/stderr`);
    if (stderr) parts.push(el("h3", {}, "stderr"), el("pre", { id: "stderr" }, stderr));
  }
  if (job.state === "done" || job.state === "failed") {
    const results = job.results || {};
    if (results.error) parts.push(el("p", { class: "error" }, results.error));
    if (results.kind === "design") parts.push(designTable(results));
    if (results.kind === "sweep") parts.push(sweepTable(results));
    if (job.children.length) {
      parts.push(el("h3", {}, "Sweeps of this design"), el("ul", { id: "children" }, ...job.children.map((c) =>
        el("li", {}, el("a", { href: "#/job/" + c.id }, c.id), ` ${c.command}, ${c.state}`))));
    }
    if (job.command === "design" && job.state === "done") {
      parts.push(el("button", { onclick: () => sweepOf(id) }, "Sweep the recommended designs (2,000 scenarios)"));
    }
    const artifacts = await api(`/api/jobs/${id}/artifacts`);
    const plots = el("div", { class: "plots" });
    for (const a of artifacts.filter((a) => a.path.endsWith(".png"))) {
      const img = el("img", { alt: a.path, title: a.path });
      blobURL(a.url).then((u) => { img.src = u; });
      plots.append(img);
    }
    parts.push(plots);
    parts.push(el("h3", {}, "Files"), el("ul", { id: "files" }, ...artifacts.map((a) => el("li", {}, download(a), ` (${a.size} bytes)`))));
    const stdout = await api(`/api/jobs/${id}/log/stdout`);
    if (stdout) parts.push(el("details", {}, el("summary", {}, "output"), el("pre", {}, stdout)));
  }
  if (!["queued", "running"].includes(job.state)) {
    parts.push(el("p", {}, el("button", { id: "delete", onclick: async () => {
      if (!confirm(`Delete job ${id} and its files?`)) return;
      await api(`/api/jobs/${id}`, { method: "DELETE" });
      location.hash = "#/";
    } }, "Delete this job")));
  }
  pane.replaceChildren(...parts);
  return job;
}

function download(a) {
  const name = a.path.split("/").pop();
  const link = el("a", { href: "#", download: name, "data-url": a.url }, a.path);
  link.addEventListener("click", async (e) => {
    e.preventDefault();
    const u = await blobURL(a.url);
    const save = el("a", { href: u, download: name });
    document.body.append(save);
    save.click();
    save.remove();
    setTimeout(() => URL.revokeObjectURL(u), 10000);
  });
  return link;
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
    await updateHealth();
    return job.state === "queued" || job.state === "running";
  }, 1000);
}

// ------------------------------------------------------------------ 2 to 4 designs compared

const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];

async function comparePage(ids) {
  const jobs = await Promise.all(ids.map((id) => api("/api/jobs/" + id)));
  const designs = [];
  for (const job of jobs) {
    const all = (job.results && job.results.designs) || [];
    const chosen = all.length > 1 ? all.filter((d) => d.recommended) : all;
    for (const d of chosen) designs.push({ ...d, job: job.id });
  }
  const shown = designs.slice(0, 4);
  const name = (d) => `${d.file} (${d.job.slice(-8)})`;
  const units = [...new Set(shown.filter((d) => d.step).map((d) => d.step.unit))];
  if (units.length > 1) {  // an angle in deg and a rate in deg/s on one axis would read as one quantity
    view.replaceChildren(el("p", { class: "error", id: "refused" },
      `these designs' step responses are in ${units.join(" and ")}: compare designs whose responses share a unit`));
    return;
  }
  const rows = [
    ["verdict", (d) => passCell(d.pass)], ["binds", (d) => el("td", {}, d.binding || "")],
    ["margin", (d) => el("td", {}, percent(d.margin))],
    ...METRICS.map(([k, label]) => ["worst " + label, (d) => el("td", {}, num(d.worst && d.worst[k]))]),
    ...METRICS.map(([k, label]) => ["nominal " + label, (d) => el("td", {}, num(d.nominal && d.nominal[k]))]),
    ...MARGINS.map(([k, label]) => [label, (d) => el("td", {}, num(worstMargin(d, k)))]),
    ["gains", (d) => el("td", { class: "gains" }, gainsText(d.gains))],
  ];
  const table = el("table", { class: "results compare" },
    el("tr", {}, el("th", {}, ""), ...shown.map((d, i) => el("th", { style: null },
      el("span", { class: "swatch swatch-" + i }), name(d), el("br"), el("a", { href: "#/job/" + d.job }, "job")))),
    ...rows.map(([label, cell]) => el("tr", {}, el("th", {}, label), ...shown.map(cell))));
  const note = designs.length > 4 ? el("p", { class: "hint" }, `${designs.length} designs picked: the first 4 are shown`) : null;
  view.replaceChildren(el("section", { class: "card compare-view" }, el("h2", {}, `${shown.length} designs compared`), note,
    el("div", { class: shown.length > 2 ? "side stacked" : "side" }, el("div", { class: "scroll" }, table), stepPlot(shown, name))));
}

// One SVG plot: the nominal step responses of every design, over one another, with the reference.
function stepPlot(designs, name) {
  const W = 560, H = 360, L = 52, R = 12, T = 14, B = 40;
  const steps = designs.map((d) => d.step).filter((s) => s && s.t);
  const tMax = Math.max(...steps.map((s) => s.t[s.t.length - 1]), 1);
  const ref = steps.length ? steps[0].reference : 1;
  const yMax = Math.max(ref * 1.3, ...steps.flatMap((s) => s.y)), yMin = Math.min(0, ...steps.flatMap((s) => s.y));
  const x = (t) => L + (t / tMax) * (W - L - R), y = (v) => T + (1 - (v - yMin) / (yMax - yMin)) * (H - T - B);
  const plot = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "overlay", role: "img", "aria-label": "step responses" });
  for (let k = 0; k <= 5; k++) {
    const t = (tMax * k) / 5, v = yMin + ((yMax - yMin) * k) / 5;
    plot.append(svg("line", { x1: x(t), x2: x(t), y1: T, y2: H - B, class: "grid" }),
      svg("text", { x: x(t), y: H - B + 16, "text-anchor": "middle" }, t.toFixed(1)),
      svg("line", { x1: L, x2: W - R, y1: y(v), y2: y(v), class: "grid" }),
      svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" }, v.toFixed(1)));
  }
  plot.append(svg("line", { x1: L, x2: W - R, y1: y(ref), y2: y(ref), class: "reference" }));
  designs.forEach((d, i) => {
    if (!d.step) return;
    const points = d.step.t.map((t, k) => `${x(t).toFixed(1)},${y(d.step.y[k]).toFixed(1)}`).join(" ");
    plot.append(svg("polyline", { points, class: "step", stroke: COLOURS[i], "data-design": name(d) }, svg("title", {}, name(d))));
  });
  const unit = steps.length ? steps[0].unit : "deg";
  plot.append(svg("text", { x: (L + W - R) / 2, y: H - 6, "text-anchor": "middle" }, "t [s]"),
    svg("text", { x: 12, y: (T + H - B) / 2, transform: `rotate(-90 12 ${(T + H - B) / 2})`, "text-anchor": "middle" },
      `nominal step [${unit}]`));
  const legend = el("ul", { class: "legend" }, ...designs.map((d, i) => el("li", {}, el("span", { class: "swatch swatch-" + i }), name(d))));
  return el("figure", { class: "plot" }, plot, legend);
}

async function route() {
  generation += 1;
  const parts = location.hash.replace(/^#\/?/, "").split("/").filter((p) => p);
  try {
    if (parts[0] === "job" && parts[1]) await jobPage(parts[1]);
    else if (parts[0] === "compare" && parts.length >= 3) await comparePage(parts.slice(1, 5));
    else await home();
  } catch (e) {
    view.replaceChildren(el("p", { class: "error" }, e.message));
  }
}

window.addEventListener("hashchange", route);
route();
