// orthodem dashboard: jobs (live over server-sent events), submit form, results, calibrations and comparisons.
"use strict";

const $ = (sel) => document.querySelector(sel);
const MPA = 1e6;
const GPA = 1e9;
const PLANES = ["ij", "ik", "jk"];
const VOIGT = ["i", "j", "k", "jk", "ik", "ij"];
const PLOT_CONFIG = {displaylogo: false, responsive: true};
const streams = new Map();      // job id -> EventSource
const jobs = new Map();         // job id -> job
const selected = new Set();     // job ids ticked for comparison
const seenWarnings = new Map(); // job id -> the warnings of its result, once viewed

// ---------------------------------------------------------------- auth + fetch
const tokenInput = $("#token");
tokenInput.value = sessionStorage.getItem("orthodem-token") || "";
tokenInput.addEventListener("change", () => {
  sessionStorage.setItem("orthodem-token", tokenInput.value.trim());
  streams.forEach((s) => s.close()); streams.clear(); refresh();
});
function token() { return sessionStorage.getItem("orthodem-token") || ""; }
function authHeaders() { return token() ? {Authorization: "Bearer " + token()} : {}; }
function withToken(url) { return token() ? url + (url.includes("?") ? "&" : "?") + "access_token=" + encodeURIComponent(token()) : url; }
async function api(path, options = {}) {
  return fetch(path, {...options, headers: {...authHeaders(), ...(options.headers || {})}});
}
// {ok, body}; body.detail says why when not ok
async function getJSON(path) {
  const r = await api(path);
  let body;
  try { body = await r.json(); } catch (err) { body = {detail: `${r.status} ${r.statusText}`}; }
  return {ok: r.ok, body};
}
const detailText = (body) => [].concat(body.detail).join("\n");

// ------------------------------------------------------------------ formatting
// Result numbers are null where a figure is undefined (the result's warnings say why): shown as "—".
const isNum = (x) => typeof x === "number" && Number.isFinite(x);
// numerical noise (|x| below 1e-12 of its display unit: a lattice's ν of 2e-34) shows as 0
const NOISE = 1e-12;
const fmt = (x, digits = 4) => (!isNum(x) ? "—" : Math.abs(x) < NOISE ? "0" : x.toPrecision(digits));

// A log axis with labelled ticks at 1, 2 and 5 of every decade the values span (Plotly labels only the decades)
function logAxis(title, values) {
  const v = values.filter((x) => isNum(x) && x > 0);
  if (!v.length) return {title: {text: title}, type: "log"};
  const lo = Math.floor(Math.log10(Math.min(...v))), hi = Math.ceil(Math.log10(Math.max(...v)));
  const ticks = [];
  for (let d = lo; d <= hi; d++) for (const m of [1, 2, 5]) ticks.push(m * 10 ** d);
  return {title: {text: title}, type: "log", tickvals: ticks, ticktext: ticks.map((t) => +t.toPrecision(1) + "")};
}
const scaled = (x, unit) => (isNum(x) ? x / unit : null);
const mpa = (x) => scaled(x, MPA);
const fmtMPa = (x, digits = 5) => fmt(mpa(x), digits);
const pct = (x, digits = 3) => (isNum(x) ? fmt(100 * x, digits) + " %" : "—");
const vec = (v, digits = 2) => (Array.isArray(v) ? "(" + v.map((x) => fmt(x, digits)).join(", ") + ")" : "—");
const text = (x) => (x === null || x === undefined || x === "" ? "—" : String(x));

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
}

// A cell showing `shown`; with a key it carries the raw number as data-value ("" for null) for tests and copying.
function td(shown, key, value) {
  if (key === undefined) return `<td>${escapeHtml(shown)}</td>`;
  return `<td class="value" data-key="${escapeHtml(key)}" data-value="${isNum(value) ? value : ""}">${escapeHtml(shown)}</td>`;
}
const th = (label) => `<th>${escapeHtml(label)}</th>`;
const tr = (cells, cls = "") => `<tr${cls ? ` class="${cls}"` : ""}>${cells.join("")}</tr>`;

function fillTable(sel, head, rows) {
  $(sel).innerHTML = `<thead>${tr(head.map(th))}</thead><tbody>${rows.join("")}</tbody>`;
}

// A matrix as table rows; `labels` head the rows and columns; each cell keyed `${key}${row}${col}`.
function matrixHtml(m, key, {labels = null, unit = 1, digits = 4} = {}) {
  const head = labels ? `<thead>${tr(["<th></th>", ...labels.map(th)])}</thead>` : "";
  const rows = m.map((row, r) => tr([...(labels ? [th(labels[r])] : []),
    ...row.map((x, c) => td(fmt(scaled(x, unit), digits), `${key}${r}${c}`, x))]));
  return `${head}<tbody>${rows.join("")}</tbody>`;
}

function showWarnings(box, warnings) {
  const list = warnings || [];
  box.hidden = list.length === 0;
  box.querySelector("ul").innerHTML = list.map((w) => `<li>${escapeHtml(w)}</li>`).join("");
}

function layout(title, xtitle, ytitle, extra = {}) {
  return {title: {text: title}, xaxis: {title: {text: xtitle}}, yaxis: {title: {text: ytitle}},
          margin: {t: 40, r: 20, b: 50, l: 60}, ...extra};
}

// ------------------------------------------------------------------- job list
// "42 s", "3.5 min", "2.1 h"
function duration(seconds) {
  if (seconds < 90) return `${seconds.toFixed(seconds < 10 ? 1 : 0)} s`;
  if (seconds < 5400) return `${(seconds / 60).toFixed(1)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

// The time left of a running job from its progress so far (blank until 2 % of it is done)
function eta(job) {
  if (job.status !== "running" || !job.started_at || job.progress < 0.02) return "";
  const elapsed = (new Date() - new Date(job.started_at)) / 1000;
  return duration(elapsed * (1 - job.progress) / job.progress);
}

function wall(job) {
  if (!job.started_at) return "";
  const end = job.finished_at ? new Date(job.finished_at) : new Date();
  return ((end - new Date(job.started_at)) / 1000).toFixed(1) + " s";
}

// What a succeeded job's numbers carry: its message when not clean (runs that did not converge, a target out
// of reach), else the count of its result's warnings once viewed; the warnings themselves in the tooltip.
function jobWarning(j) {
  if (j.status !== "succeeded") return null;
  const seen = seenWarnings.get(j.id) || [];
  const clean = j.kind === "calibration" ? "reachable" : "done";
  const short = j.message && j.message !== clean ? j.message : seen.length ? `${seen.length} warning(s)` : "";
  return short ? {short, full: seen.length ? seen.join("\n") : short} : null;
}

function jobRow(j) {
  const w = jobWarning(j);
  return `
    <tr data-job="${escapeHtml(j.id)}"${w ? ' class="has-warnings"' : ""}>
      <td>${j.status === "succeeded" ? `<input type="checkbox" class="pick" ${selected.has(j.id) ? "checked" : ""}>` : ""}</td>
      <td>${escapeHtml(j.name)}</td>
      <td class="status status-${escapeHtml(j.status)}">${escapeHtml(j.status)}${j.attempts > 1 ? ` (attempt ${j.attempts})` : ""}
          ${w ? `<span class="job-warning" title="${escapeHtml(w.full)}">⚠ ${escapeHtml(w.short)}</span>` : ""}</td>
      <td><progress max="1" value="${j.progress}"></progress> ${(100 * j.progress).toFixed(0)} %
          <small class="phase">${["queued", "running"].includes(j.status) ? escapeHtml(j.message || "") : ""}</small></td>
      <td class="eta">${eta(j)}</td>
      <td>${escapeHtml(j.created_at.replace("T", " ").slice(0, 19))}</td>
      <td>${wall(j)}</td>
      <td>${j.status === "succeeded" ? '<button class="view">view</button>' : ""}
          ${["queued", "running"].includes(j.status) ? '<button class="cancel">cancel</button>' : '<button class="rerun">re-run</button>'}
          <span class="error">${j.error ? escapeHtml(j.error) : ""}</span></td>
    </tr>`;
}

function renderJobs() {
  const rows = [...jobs.values()].sort((a, b) => b.created_at.localeCompare(a.created_at));
  $("#jobs tbody").innerHTML = rows.map(jobRow).join("");
  $("#compare-btn").disabled = selected.size < 1;
}

function follow(job) {
  if (streams.has(job.id) || !["queued", "running"].includes(job.status)) return;
  const source = new EventSource(withToken(`/v1/jobs/${job.id}/events`));
  source.addEventListener("job", (e) => {
    const j = JSON.parse(e.data);
    jobs.set(j.id, j);
    renderJobs();
    if (!["queued", "running"].includes(j.status)) { source.close(); streams.delete(j.id); }
  });
  source.onerror = () => { source.close(); streams.delete(job.id); };
  streams.set(job.id, source);
}

async function refresh() {
  const r = await api("/v1/jobs?limit=100");
  if (!r.ok) return;
  const body = await r.json();
  jobs.clear();
  body.data.forEach((j) => { jobs.set(j.id, j); follow(j); });
  renderJobs();
}

$("#jobs tbody").addEventListener("click", async (e) => {
  const row = e.target.closest("tr");
  if (!row) return;
  const id = row.dataset.job;
  if (e.target.classList.contains("view")) (jobs.get(id) || {}).kind === "calibration" ? showCalibration(id) : showResult(id);
  if (e.target.classList.contains("cancel")) { await api(`/v1/jobs/${id}`, {method: "DELETE"}); }
  if (e.target.classList.contains("rerun")) {
    const spec = await (await api(`/v1/jobs/${id}/spec`)).json();
    await submitSpec(spec);
  }
  if (e.target.classList.contains("pick")) {
    e.target.checked ? selected.add(id) : selected.delete(id);
    $("#compare-btn").disabled = selected.size < 1;
  }
});

// --------------------------------------------------------------------- submit
const form = $("#study-form");

// Form element -> spec path and how it reads: text and number (blank: the spec's default), checks, flag,
// strain (a number, or "off" for null). Off-axis planes and angles are read together (offAxisFromForm).
const FIELDS = [
  ["name", "name", "text"], ["arrangement", "specimen.arrangement", "text"], ["size", "specimen.size", "number"],
  ["element_radius", "specimen.element_radius", "number"], ["replicates", "specimen.replicates", "number"],
  ["seed", "specimen.seed", "number"], ["E_i", "bonds.young_modulus.i", "number"],
  ["E_j", "bonds.young_modulus.j", "number"], ["E_k", "bonds.young_modulus.k", "number"], ["law", "bonds.law", "text"],
  ["axis", "tests.in_axis", "checks"], ["shear", "tests.shear", "checks"], ["constants", "tests.constants", "flag"],
  ["strain", "tests.strain", "number"], ["small_strain", "tests.small_strain", "strain"],
  ["preset", "solver.preset", "text"], ["rotation", "solver.rotation", "text"], ["max_steps", "solver.max_steps", "number"],
  ["device", "solver.device", "text"],
];
const OFF_AXIS_PATHS = ["tests.off_axis", "tests.off_axis_deg"];

function numberList(t) {
  return t.split(/[,\s]+/).filter((x) => x.length).map(Number);
}
// a number field: blank is undefined (the default); what is not a number goes as typed, for the server to name
function numberOrText(t) {
  const s = t.trim();
  return s === "" ? undefined : Number.isFinite(Number(s)) ? Number(s) : s;
}

function getPath(obj, path) { return path.split(".").reduce((o, k) => (o && typeof o === "object" ? o[k] : undefined), obj); }
function setPath(obj, path, value) {
  const keys = path.split("."), last = keys.pop();
  const parent = keys.reduce((o, k) => (o[k] = o[k] && typeof o[k] === "object" ? o[k] : {}), obj);
  if (value === undefined) delete parent[last]; else parent[last] = value;
}
const ticked = (name) => [...form.querySelectorAll(`input[name=${name}]:checked`)].map((c) => c.value);
const tick = (name, values) => form.querySelectorAll(`input[name=${name}]`).forEach((c) => { c.checked = values.includes(c.value); });

function readField(name, kind) {
  const el = form.elements[name];
  if (kind === "checks") return ticked(name);
  if (kind === "flag") return el.checked;
  if (kind === "strain" && ["off", "none", "null"].includes(el.value.trim().toLowerCase())) return null;
  if (kind === "text") return el.value === "" ? undefined : el.value;
  return numberOrText(el.value);
}

function writeField(name, kind, value) {
  const el = form.elements[name];
  if (kind === "checks") { tick(name, value || []); return; }
  if (kind === "flag") { el.checked = Boolean(value); return; }
  el.value = value === null && kind === "strain" ? "off" : value ?? "";
  if (el.tagName === "SELECT" && el.selectedIndex < 0) el.selectedIndex = 0;   // the spec's default is listed first
}

// off-axis tests: the planes ticked at the angles given (tests.off_axis; the shorthand off_axis_deg left empty)
function offAxisFromForm() {
  const angles = numberList(form.elements.angles.value);
  return angles.length ? {off_axis_deg: [], off_axis: {planes: ticked("plane"), angles_deg: angles}} : {off_axis_deg: []};
}

function offAxisToForm(tests) {
  const shorthand = tests.off_axis_deg || [], off = tests.off_axis || {planes: [], angles_deg: []};
  const planes = shorthand.length ? [...new Set(["ij", ...off.planes])] : off.planes;
  tick("plane", planes.length ? planes : ["ij"]);
  form.elements.angles.value = [...new Set([...shorthand, ...off.angles_deg])].sort((a, b) => a - b).join(", ");
}

// the nine constants run in-axis X, Y, Z and shear in the three planes: the boxes say so
function syncConstants() {
  if (form.elements.constants.checked) { tick("axis", ["x", "y", "z"]); tick("shear", PLANES); }
}
form.elements.constants.addEventListener("change", syncConstants);

function specFromForm() {
  const spec = JSON.parse(form.dataset.extra || "{}");
  for (const [name, path, kind] of FIELDS) setPath(spec, path, readField(name, kind));
  Object.assign(spec.tests, offAxisFromForm());
  return spec;
}

function fillForm(spec) {
  const extra = JSON.parse(JSON.stringify(spec));
  for (const [name, path, kind] of FIELDS) { writeField(name, kind, getPath(spec, path)); setPath(extra, path, undefined); }
  offAxisToForm(spec.tests || {});
  syncConstants();
  OFF_AXIS_PATHS.forEach((p) => setPath(extra, p, undefined));
  form.dataset.extra = JSON.stringify(extra);   // what the fields do not show travels as it was
  $("#spec-json").value = JSON.stringify(spec, null, 2);
}

function clearErrors(target = form, generalEl = $("#form-error")) {
  target.querySelectorAll(".invalid").forEach((el) => el.classList.remove("invalid"));
  target.querySelectorAll(".field-error").forEach((el) => el.remove());
  generalEl.textContent = "";
}

// Put each 422 message next to the field it names (longest field path first); the rest in generalEl.
function showErrors(messages, targetForm = form, generalEl = $("#form-error"), byField = !$("#advanced").open) {
  const fields = [...targetForm.querySelectorAll("[data-field]")].filter((el) => el.dataset.field)
    .sort((a, b) => b.dataset.field.length - a.dataset.field.length);
  const general = [];
  for (const msg of messages) {
    const target = byField ? fields.find((el) => msg.startsWith(el.dataset.field + " ") || msg.startsWith(el.dataset.field + ".")) : null;
    if (!target) { general.push(msg); continue; }
    target.classList.add("invalid");
    const note = document.createElement("span");
    note.className = "error field-error";
    note.dataset.errorFor = target.dataset.field;
    note.textContent = msg;
    (target.closest("label") || target).appendChild(note);
  }
  generalEl.textContent = general.join("\n");
}

async function postJob(spec, targetForm, generalEl, byField) {
  const r = await api("/v1/jobs", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(spec)});
  const body = await r.json();
  if (r.status === 422) { showErrors([].concat(body.detail), targetForm, generalEl, byField); return null; }
  if (!r.ok) { generalEl.textContent = detailText(body); return null; }
  jobs.set(body.id, body); follow(body); renderJobs();
  return body;
}
const submitSpec = (spec) => postJob(spec, form, $("#form-error"), !$("#advanced").open);

// The cost line beside Submit: POST /v1/estimate of the form's spec (null where it does not validate)
let lastCost = null;
async function updateCost() {
  let spec;
  try { spec = $("#advanced").open ? JSON.parse($("#spec-json").value) : specFromForm(); } catch (err) { return null; }
  const r = await api("/v1/estimate", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(spec)});
  if (!r.ok) { $("#cost").textContent = ""; lastCost = null; return null; }
  lastCost = await r.json();
  $("#cost").textContent = `≈ ${lastCost.runs} runs of ${lastCost.elements.toLocaleString("en")} elements, ` +
    `about ${duration(lastCost.seconds)} on ${lastCost.device}`;
  $("#cost").dataset.seconds = lastCost.seconds;
  return lastCost;
}
let costTimer = null;
form.addEventListener("input", () => { clearTimeout(costTimer); costTimer = setTimeout(updateCost, 300); });
form.addEventListener("change", () => { clearTimeout(costTimer); costTimer = setTimeout(updateCost, 300); });

form.addEventListener("submit", async (e) => {
  e.preventDefault();
  clearErrors();
  let spec;
  try { spec = $("#advanced").open ? JSON.parse($("#spec-json").value) : specFromForm(); } catch (err) {
    $("#form-error").textContent = "spec JSON: " + err.message; return;
  }
  const cost = await updateCost();
  if (cost && cost.seconds > 60 &&
      !window.confirm(`This study is estimated at about ${duration(cost.seconds)} on ${cost.device} ` +
                      `(${cost.runs} runs of ${cost.elements.toLocaleString("en")} elements). Submit it?`)) return;
  await submitSpec(spec);
});

document.querySelectorAll(".preset").forEach((b) => b.addEventListener("click", () => {
  clearErrors();
  fillForm(window.ORTHODEM_PRESETS[b.dataset.preset].spec);
  updateCost();
}));
// The form opens on a study that answers in seconds (the spec's own defaults stay the paper's)
fillForm(window.ORTHODEM_PRESETS.quick.spec);
updateCost();
$("#advanced").addEventListener("toggle", () => { if ($("#advanced").open) $("#spec-json").value = JSON.stringify(specFromForm(), null, 2); });

// ------------------------------------------------------------ result: tables
function summaryRows(res) {
  const rows = [];
  const an = res.anisotropy;
  if (an) {
    for (const k of ["Ei_Ej", "Ei_Ek", "Ej_Ek"]) {
      rows.push(tr([th(k.replace("_", "/")), td(fmt(an[k], 5), k, an[k]), td("± " + fmt((an.std || {})[k], 3))]));
    }
  }
  const t = res.timing || {};
  rows.push(tr([th("timing"), td(`${fmt(t.wall_s, 3)} s on ${text(t.device)}`), td(`${fmt(t.bond_steps_per_s, 3)} bond-steps/s`)]));
  const runs = res.runs || [];
  rows.push(tr([th("runs"), td(runsText(runs), "runs_unconverged", unconverged(runs)), td("")]));
  return rows;
}

function renderSpecimens(specimens) {
  fillTable("#specimens", ["replicate", "elements", "bonds", "volume fraction", "coordination",
    "bonds within 10° of i / j / k [%]", "fabric tensor <n n>"], specimens.map((s) => {
    const f = s.fabric || {};
    const share = Array.isArray(f.axis_share) ? f.axis_share.map((x) => fmt(100 * x, 3)).join(" / ") : "—";
    return tr([td(String(s.replicate)), td(String(s.elements)), td(String(s.bonds)),
      td(fmt(s.volume_fraction, 4), `vf${s.replicate}`, s.volume_fraction), td(fmt(s.coordination, 4), `z${s.replicate}`, s.coordination),
      td(share, `share${s.replicate}`, null),
      `<td>${Array.isArray(f.tensor) ? `<table class="mini">${matrixHtml(f.tensor, `fabric${s.replicate}_`, {digits: 3})}</table>` : "—"}</td>`]);
  }));
}

function poissonText(p) {
  return p ? Object.entries(p).map(([lat, nu]) => `ν_${lat} ${fmt(nu, 4)}`).join(", ") : "—";
}

function renderInAxis(inAxis) {
  fillTable("#in-axis", ["axis", "E [MPa]", "± std", "E small strain [MPa]", "± std", "E / E_small − 1",
    "Poisson's ratios", "replicates", "left out", "note"], Object.entries(inAxis).map(([a, v]) => tr([
    th(a), td(fmtMPa(v.E), `E_${a}`, v.E), td(fmtMPa(v.E_std, 3), `E_std_${a}`, v.E_std),
    td(fmtMPa(v.E_small_strain), `E_small_${a}`, v.E_small_strain), td(fmtMPa(v.E_small_strain_std, 3)),
    td(pct(v.nonlinearity, 3), `nl_${a}`, v.nonlinearity), td(poissonText(v.poisson)),
    td(String((v.E_replicates || []).length)), td((v.replicates_left_out || []).join(", ") || "—"), td(text(v.E_reason))])));
}

const MODULI = ["E_i", "E_j", "E_k", "G_ij", "G_ik", "G_jk"];
const POISSON_PAIRS = [["ij", "nu_ij", "nu_ji"], ["ik", "nu_ik", "nu_ki"], ["jk", "nu_jk", "nu_kj"]];

function renderConstants(res) {
  const c = res.constants, sd = res.constants_std || {}, rec = res.reciprocity || {};
  $("#constants-block").hidden = !c;
  if (!c) return;
  const strain = res.constants_strain, shear = res.spec.tests.shear_strain;
  $("#constants-strain").textContent = strain == null ? "" :
    `E and ν read at ${+(100 * strain).toPrecision(3)} % plate strain, G at ${+(100 * shear).toPrecision(3)} % shear strain`;
  $("#constants-strain").dataset.value = strain ?? "";
  fillTable("#constants", ["modulus", "value [MPa]", "± std"],
    MODULI.map((k) => tr([th(mat(k)), td(fmtMPa(c[k]), k, c[k]), td(fmtMPa(sd[k], 3), `${k}_std`, sd[k])])));
  fillTable("#poisson", ["plane ab", "ν_ab", "± std", "reverse ν_ba", "± std", "reciprocity"],
    POISSON_PAIRS.map(([plane, ab, ba]) => tr([th(mat(plane)), td(fmt(c[ab], 4), ab, c[ab]), td(fmt(sd[ab], 2), `${ab}_std`, sd[ab]),
      td(fmt(c[ba], 4), ba, c[ba]), td(fmt(sd[ba], 2), `${ba}_std`, sd[ba]),
      td(fmt(rec[plane], 3), `reciprocity_${plane}`, rec[plane])])));
  renderCompliance(res);
}

function renderCompliance(res) {
  const S = res.compliance;
  $("#compliance").hidden = !S;
  $("#compliance").innerHTML = S ? `<caption>compliance S [1/GPa], Voigt order (i, j, k, jk, ik, ij)</caption>` +
    matrixHtml(S, "S", {labels: VOIGT, unit: 1 / GPA, digits: 4}) : "";
  const pd = res.positive_definite;
  $("#compliance-note").innerHTML = S
    ? `positive definite: <strong class="value" data-key="positive_definite" data-value="${pd}">${pd ? "yes" : "NO"}</strong>`
    : escapeHtml(text(res.compliance_reason));
}

function renderShear(shear) {
  $("#shear-block").hidden = !shear;
  if (!shear) return;
  fillTable("#shear", ["plane", "G [MPa]", "± std", "replicates [MPa]", "note"], Object.entries(shear).map(([p, v]) => tr([
    th(p), td(fmtMPa(v.G), `shear_G_${p}`, v.G), td(fmtMPa(v.G_std, 3)),
    td((v.G_replicates || []).map((g) => fmtMPa(g, 4)).join(", ") || "—"), td(text(v.G_reason))])));
}

function renderOffAxisTable(planes) {
  const entries = Object.entries(planes);
  $("#offaxis-block").hidden = entries.length === 0;
  fillTable("#offaxis", ["plane", "angles [°]", "NRMSE (eq. 12)", "Hankinson rmse [MPa]", "fit G [MPa]", "fit ν",
    "fit rmse [MPa]", "note"], entries.map(([p, o]) => {
    const fit = o.orthotropic_fit || {};
    return tr([th(p), td(o.angles_deg.join(", ")), td(fmt(o.nrmse, 4), `nrmse_${p}`, o.nrmse),
      td(fmtMPa(o.hankinson_rmse, 4)), td(fmtMPa(fit.G, 4), `G_fit_${p}`, fit.G), td(fmt(fit.nu, 4)),
      td(fmtMPa(fit.rmse, 3)), td([o.nrmse_reason, fit.reason].filter(Boolean).join("; ") || "—")]);
  }));
}

const runConverged = (r) => (r.certificate ? r.certificate.converged : r.converged);
const unconverged = (runs) => runs.filter((r) => !runConverged(r)).length;
const runsText = (runs) => `${runs.length} (${unconverged(runs)} not converged)`;
// The runs table: header, the key of its cells (for tests) and the cell's shown text and number.
const RUN_COLUMNS = [
  ["test", null, (r) => [text(r.test)]], ["axis", null, (r) => [text(r.axis)]], ["plane", null, (r) => [text(r.plane)]],
  ["angle [°]", "angle", (r) => [fmt(r.angle_deg, 3), r.angle_deg]], ["replicate", null, (r) => [String(r.replicate)]],
  ["strain level", null, (r) => [text(r.strain_level)]], ["plate strain", "plate_strain", (r) => [fmt(r.plate_strain, 3), r.plate_strain]],
  ["E or G [MPa]", "E", (r) => [fmtMPa(r.E), r.E]], ["status", null, (r) => [text(r.status)]],
  ["converged", null, (r) => [runConverged(r) ? "yes" : "NO"]], ["reason", null, (r) => [text((r.certificate || {}).reason)]],
  ["kinetic / elastic", "ke", (r) => [fmt((r.certificate || r).kinetic_to_elastic, 2), (r.certificate || r).kinetic_to_elastic]],
  ["residual", "residual", (r) => [fmt((r.certificate || {}).residual, 2), (r.certificate || {}).residual]],
  ["E change", "e_change", (r) => [fmt((r.certificate || {}).e_change, 2), (r.certificate || {}).e_change]],
  ["rigid rotation [°]", "rotation", (r) => [`${fmt(r.rotation_deg, 2)} ${vec(r.rigid_rotation_deg)}`, r.rotation_deg]],
  ["constraint couple [N m]", null, (r) => [vec(r.constraint_couple)]],
  ["rigid work share", "rigid_work_share", (r) => [fmt(r.rigid_work_share, 2), r.rigid_work_share]],
  ["steps", null, (r) => [String(r.steps)]],
];

function renderRuns(runs) {
  $("#runs-count").textContent = runsText(runs);
  $("#runs-block").open = unconverged(runs) > 0;
  fillTable("#runs", ["#", ...RUN_COLUMNS.map((c) => c[0])], runs.map((r, n) => tr([td(String(n)),
    ...RUN_COLUMNS.map(([, key, cell]) => { const [shown, value] = cell(r); return key ? td(shown, `${key}${n}`, value) : td(shown); })],
  runConverged(r) ? "" : "unconverged")));
}

// ------------------------------------------------------------- result: plots
function mirrored(angles, values) {
  // E(alpha) on [0, 90] mirrored to a full turn: alpha, 180 - alpha, 180 + alpha, 360 - alpha
  const th_ = [], r = [];
  for (const [a, s] of [[0, 1], [180, -1], [180, 1], [360, -1]]) {
    const idx = s > 0 ? angles.map((_, k) => k) : angles.map((_, k) => angles.length - 1 - k);
    idx.forEach((k) => { th_.push(a + s * angles[k]); r.push(values[k]); });
  }
  return {theta: th_, r};
}

// the off-axis curves of one plane: measured (with its std), Hankinson, orthotropic fit, small strain
function planeCurves(o) {
  const fit = o.orthotropic_fit || {};
  return [
    {name: "measured", y: o.E, std: o.E_std},
    Array.isArray(o.E_hankinson) && {name: "Hankinson (eq. 11)", y: o.E_hankinson, dash: "dash"},
    Array.isArray(fit.E_fit) && {name: "orthotropic fit", y: fit.E_fit, dash: "dot"},
    Array.isArray(o.E_small_strain) && {name: "small strain", y: o.E_small_strain, dash: "dashdot"},
  ].filter(Boolean);
}

function cartesianTrace(angles, c) {
  const t = {x: angles, y: c.y.map(mpa), name: c.name, mode: c.std ? "lines+markers" : "lines", line: {dash: c.dash || "solid"}};
  if (c.std) t.error_y = {type: "data", array: c.std.map(mpa), visible: true};
  return t;
}

function polarTrace(angles, c) {
  const m = mirrored(angles, c.y.map(mpa));
  return {type: "scatterpolar", theta: m.theta, r: m.r, name: c.name, mode: c.std ? "markers" : "lines", line: {dash: c.dash || "solid"}};
}

function plotPlanes(planes) {
  const box = $("#plane-plots");
  box.querySelectorAll(".js-plotly-plot").forEach((el) => Plotly.purge(el));
  box.innerHTML = Object.keys(planes).map(escapeHtml)
    .map((p) => `<div id="plot-offaxis-${p}" class="plot"></div><div id="plot-polar-${p}" class="plot"></div>`).join("");
  for (const [p, o] of Object.entries(planes)) {
    const curves = planeCurves(o), a = o.angles_deg;
    const towards = `α from ${p[0]} towards ${p[1]}`;
    Plotly.newPlot(`plot-offaxis-${p}`, curves.map((c) => cartesianTrace(a, c)),
      layout(`Off-axis modulus, plane ${p}`, `angle α [°] (${towards})`, "E [MPa]"), PLOT_CONFIG);
    Plotly.newPlot(`plot-polar-${p}`, curves.map((c) => polarTrace(a, c)),
      {title: {text: `Plane ${p}: E(α) [MPa], polar`}, margin: {t: 40, r: 30, b: 30, l: 30}}, PLOT_CONFIG);
  }
}

function plotInAxis(inAxis) {
  const axes = Object.keys(inAxis);
  if (!axes.some((a) => isNum(inAxis[a].E) || isNum(inAxis[a].E_small_strain))) { Plotly.purge("plot-inaxis"); return; }
  const bars = (name, key, std) => ({type: "bar", name, x: axes.map((a) => "E_" + a), y: axes.map((a) => mpa(inAxis[a][key])),
    error_y: {type: "data", array: axes.map((a) => mpa(inAxis[a][std])), visible: true}});
  const traces = [bars("E", "E", "E_std")];
  if (axes.some((a) => isNum(inAxis[a].E_small_strain))) traces.push(bars("E small strain", "E_small_strain", "E_small_strain_std"));
  const all = traces.flatMap((t) => t.y);
  Plotly.newPlot("plot-inaxis", traces, layout("In-axis moduli", "axis", "E [MPa]",
    {barmode: "group", yaxis: logAxis("E [MPa]", all)}), PLOT_CONFIG);
}

function plotRelativeError(planes) {
  const withErr = Object.entries(planes).filter(([, o]) => Array.isArray(o.relative_error));
  if (!withErr.length) { Plotly.purge("plot-relerr"); return; }
  Plotly.newPlot("plot-relerr", withErr.map(([p, o]) => ({type: "bar", name: `plane ${p}`, x: o.angles_deg,
    y: o.relative_error.map((v) => (isNum(v) ? 100 * v : null))})),
  layout("Relative error to Hankinson (eq. 13)", "angle α [°]", "relative error [%]"), PLOT_CONFIG);
}

const offAxisPlanes = (res) => res.off_axis_planes || (res.off_axis ? {ij: res.off_axis} : {});

// ------------------------------------------------------------------ result view
function clearResult() {
  ["#summary tbody", "#specimens", "#in-axis", "#constants", "#poisson", "#compliance", "#shear", "#offaxis", "#runs"]
    .forEach((sel) => { $(sel).innerHTML = ""; });
  ["plot-inaxis", "plot-relerr"].forEach((p) => Plotly.purge(p));
  plotPlanes({});
  ["#constants-block", "#shear-block", "#offaxis-block", "#plot-3d"].forEach((sel) => { $(sel).hidden = true; });
  $("#runs-count").textContent = "";
  $("#result-error").textContent = "";
  showWarnings($("#result-warnings"), []);
}

// Material axes as a wood engineer reads them: i, j, k shown as L, R, T where chosen (the keys stay i, j, k)
const WOOD = {i: "L", j: "R", k: "T"};
const woodAxes = () => $("#axis-names") && $("#axis-names").value === "LRT";
function mat(name) {
  if (!woodAxes()) return name;
  return name.replace(/^(E|G|nu|ν)_([ijk]+)$/, (m, q, ax) => `${q}_${[...ax].map((a) => WOOD[a]).join("")}`)
             .replace(/^([ijk]{2})$/, (m, ax) => [...ax].map((a) => WOOD[a]).join(""));
}
let lastResult = null;

function renderResult(res) {
  lastResult = res;
  showWarnings($("#result-warnings"), res.warnings);
  $("#summary tbody").innerHTML = summaryRows(res).join("");
  renderSpecimens(res.specimens || []);
  renderInAxis(res.in_axis || {});
  renderConstants(res);
  renderShear(res.shear);
  const planes = offAxisPlanes(res);
  renderOffAxisTable(planes);
  renderRuns(res.runs || []);
  plotInAxis(res.in_axis || {});
  plotRelativeError(planes);
  plotPlanes(planes);
}

async function showResult(id) {
  const job = jobs.get(id) || {};
  $("#result-panel").hidden = false;
  $("#result-panel").dataset.job = id;
  $("#result-name").textContent = job.name || id;
  $("#dl-json").href = withToken(`/v1/jobs/${id}/result`);
  $("#dl-h5").href = withToken(`/v1/jobs/${id}/result.h5`);
  $("#dl-vtk").href = withToken(`/v1/jobs/${id}/specimen.vtu`);
  clearResult();
  const {ok, body} = await getJSON(`/v1/jobs/${id}/result`);
  if (!ok) { $("#result-error").textContent = "the result does not show: " + detailText(body); return; }
  seenWarnings.set(id, body.warnings || []);
  renderJobs();
  renderResult(body);
  $("#result-panel").dataset.shown = id;
}

$("#axis-names").addEventListener("change", () => { if (lastResult) renderResult(lastResult); });

$("#view3d").addEventListener("click", async () => {
  const id = $("#result-panel").dataset.job;
  const {ok, body} = await getJSON(`/v1/jobs/${id}/runs/0/elements`);
  const box = $("#plot-3d");
  box.hidden = false;
  if (!ok) { box.textContent = detailText(body); return; }
  const disp = body.displacement.map((d) => Math.hypot(...d));
  Plotly.newPlot(box, [{type: "scatter3d", mode: "markers", x: body.position.map((p) => p[0]), y: body.position.map((p) => p[1]),
    z: body.position.map((p) => p[2]), marker: {size: 3, color: disp, colorscale: "Viridis", colorbar: {title: {text: "|u| [m]"}}}}],
    {title: {text: `Specimen of run 0 (${body.position.length} elements), coloured by displacement`}, margin: {t: 40, r: 0, b: 0, l: 0}}, PLOT_CONFIG);
});

// ---------------------------------------------------------------- calibration
const calForm = $("#calibrate-form");
calForm.addEventListener("submit", async (e) => {
  e.preventDefault();
  const f = calForm.elements;
  clearErrors(calForm, $("#calibrate-error"));
  const body = {kind: "calibration", name: `calibration ${f.arrangement.value} ${f.law.value}`,
    specimen: {arrangement: f.arrangement.value, size: Number(f.size.value), replicates: Number(f.replicates.value)},
    bonds: {law: f.law.value, target: {E_i: Number(f.E_i.value), E_j: Number(f.E_j.value), E_k: Number(f.E_k.value)}},
    tolerance: Number(f.tolerance.value)};
  await postJob(body, calForm, $("#calibrate-error"), true);
});

// a targeted quantity: moduli (E_*, G_*) in MPa, ratios and Poisson's ratios as they are
const isModulus = (key) => /^[EG]_/.test(key);
const quantity = (key, x) => (isModulus(key) ? fmtMPa(x) : fmt(x, 5));
const quantityLabel = (key) => (isModulus(key) ? `${key} [MPa]` : key);

function renderResiduals(a) {
  const res = a.residuals;
  $("#calibration-residuals-block").hidden = !res;
  if (!res) return;
  const targets = a.targets || {}, achieved = a.achieved || {};
  fillTable("#calibration-residuals", ["quantity", "target", "achieved", "residual"], Object.keys(res).map((k) => tr([
    th(quantityLabel(k)), td(quantity(k, targets[k]), `target_${k}`, targets[k]),
    td(quantity(k, achieved[k]), `achieved_${k}`, achieved[k]), td(fmt(res[k], 4), `residual_${k}`, res[k])])));
}

function parameterText(v) {
  if (isNum(v)) return fmt(v, 5);
  if (v && typeof v === "object") return Object.entries(v).map(([k, x]) => `${k}: ${parameterText(x)}`).join(", ");
  return text(v);
}

function renderParameters(params) {
  $("#calibration-parameters-block").hidden = !params;
  if (!params) return;
  fillTable("#calibration-parameters", ["parameter", "value"], Object.entries(params).map(([k, v]) => tr([
    th(k), td(parameterText(v), `param_${k}`, isNum(v) ? v : null)])));
}

function plotHistory(history) {
  const box = $("#calibration-history");
  box.hidden = !(Array.isArray(history) && history.length);
  if (box.hidden) { Plotly.purge(box); return; }
  const x = history.map((h) => h.evaluations);
  const line = (name, key, dash) => ({x, y: history.map((h) => (isNum(h[key]) && h[key] > 0 ? h[key] : null)),
    name, mode: "lines+markers", line: {dash}});
  Plotly.newPlot(box, [line("best", "best", "solid"), line("mean", "mean", "dot")],
    layout("Search convergence", "evaluations", "objective (Σ w log² residual)", {yaxis: {title: {text: "objective (Σ w log² residual)"}, type: "log"}}),
    PLOT_CONFIG);
}

function renderIterations(iterations) {
  $("#calibration-table tbody").innerHTML = iterations.map((it, k) => tr([td(String(k + 1)),
    ...["i", "j", "k"].map((x) => td(fmtMPa((it.bond_young_modulus || {})[x]))),
    ...["E_i", "E_j", "E_k"].map((x) => td(fmtMPa((it.achieved || {})[x])))])).join("");
}

function verdict(a) {
  const e = a.bond_young_modulus;
  const moduli = e ? `E_bi = ${fmtMPa(e.i)} MPa, E_bj = ${fmtMPa(e.j)} MPa, E_bk = ${fmtMPa(e.k)} MPa` : "";
  return (a.reachable ? "reachable: " : "NOT reachable: ") + moduli + (a.message ? ". " + a.message : "");
}

async function showCalibration(id) {
  $("#calibration-panel").hidden = false;
  $("#calibration-panel").dataset.job = id;
  $("#calibration-name").textContent = (jobs.get(id) || {}).name || id;
  const {ok, body: a} = await getJSON(`/v1/jobs/${id}/result`);
  if (!ok) { $("#calibration-verdict").textContent = "the answer does not show: " + detailText(a); return; }
  seenWarnings.set(id, a.warnings || []);
  renderJobs();
  showWarnings($("#calibration-warnings"), a.warnings);
  $("#calibration-verdict").textContent = verdict(a);
  renderResiduals(a);
  renderParameters(a.parameters);
  plotHistory(a.history);
  renderIterations(a.iterations || []);
  $("#calibration-panel").dataset.shown = id;
}

// -------------------------------------------------------------------- compare
$("#compare-btn").addEventListener("click", async () => {
  const curves = [], polars = [];
  for (const id of selected) {
    const {ok, body: res} = await getJSON(`/v1/jobs/${id}/result`);
    if (!ok || !res.off_axis) continue;
    const c = {name: (jobs.get(id) || {}).name || id, y: res.off_axis.E};
    curves.push(cartesianTrace(res.off_axis.angles_deg, c));
    polars.push(polarTrace(res.off_axis.angles_deg, c));
  }
  $("#compare-panel").hidden = false;
  Plotly.newPlot("compare-curve", curves, layout("Off-axis moduli compared (plane ij)", "angle α [°]", "E [MPa]",
    {yaxis: logAxis("E [MPa]", curves.flatMap((c) => c.y))}), PLOT_CONFIG);
  Plotly.newPlot("compare-polar", polars, {title: {text: "E(α) [MPa], polar (plane ij)"}, margin: {t: 40, r: 30, b: 30, l: 30}}, PLOT_CONFIG);
});

refresh();
setInterval(refresh, 5000);
setInterval(renderJobs, 1000);
