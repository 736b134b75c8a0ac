// orthodem dashboard: jobs (live over server-sent events), submit form, results and comparisons.
"use strict";

const $ = (sel) => document.querySelector(sel);
const MPA = 1e6;
const PLOT_CONFIG = {displaylogo: false, responsive: true};
const streams = new Map();      // job id -> EventSource
const jobs = new Map();         // job id -> job
const selected = new Set();     // job ids ticked for comparison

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

// ------------------------------------------------------------------- job list
function wall(job) {
  if (!job.started_at) return "";
  const end = job.finished_at ? new Date(job.finished_at) : new Date();
  return ((end - new Date(job.started_at)) / 1000).toFixed(1) + " s";
}

function renderJobs() {
  const rows = [...jobs.values()].sort((a, b) => b.created_at.localeCompare(a.created_at));
  $("#jobs tbody").innerHTML = rows.map((j) => `
    <tr data-job="${j.id}">
      <td>${j.status === "succeeded" ? `<input type="checkbox" class="pick" ${selected.has(j.id) ? "checked" : ""}>` : ""}</td>
      <td>${escapeHtml(j.name)}</td>
      <td class="status status-${j.status}">${j.status}${j.attempts > 1 ? ` (attempt ${j.attempts})` : ""}</td>
      <td><progress max="1" value="${j.progress}"></progress> ${(100 * j.progress).toFixed(0)} %</td>
      <td>${j.created_at.replace("T", " ").slice(0, 19)}</td>
      <td>${wall(j)}</td>
      <td>${j.status === "succeeded" ? '<button class="view">view</button>' : ""}
          ${["queued", "running"].includes(j.status) ? '<button class="cancel">cancel</button>' : '<button class="rerun">re-run</button>'}
          <span class="error">${j.error ? escapeHtml(j.error) : ""}</span></td>
    </tr>`).join("");
  $("#compare-btn").disabled = selected.size < 1;
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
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

function numberList(text) {
  return text.split(/[,\s]+/).filter((t) => t.length).map(Number);
}

function specFromForm() {
  if ($("#advanced").open) return JSON.parse($("#spec-json").value);
  const f = form.elements;
  const spec = {
    name: f.name.value,
    specimen: {arrangement: f.arrangement.value, size: Number(f.size.value), element_radius: Number(f.element_radius.value),
               replicates: Number(f.replicates.value), seed: Number(f.seed.value)},
    bonds: {young_modulus: {i: Number(f.E_i.value), j: Number(f.E_j.value), k: Number(f.E_k.value)}, law: f.law.value},
    tests: {in_axis: [...form.querySelectorAll("input[name=axis]:checked")].map((c) => c.value),
            off_axis_deg: numberList(f.angles.value)},
    solver: {device: f.device.value},
  };
  const extra = form.dataset.solver ? JSON.parse(form.dataset.solver) : {};
  Object.assign(spec.solver, extra);
  return spec;
}

function fillForm(spec) {
  const f = form.elements;
  const s = spec.specimen || {}, b = spec.bonds || {}, t = spec.tests || {}, y = b.young_modulus || {};
  f.name.value = spec.name || "study";
  if (s.arrangement) f.arrangement.value = s.arrangement;
  if (s.size) f.size.value = s.size;
  if (s.element_radius) f.element_radius.value = s.element_radius;
  if (y.i) f.E_i.value = y.i; if (y.j) f.E_j.value = y.j; if (y.k) f.E_k.value = y.k;
  if (b.law) f.law.value = b.law;
  if (t.in_axis) form.querySelectorAll("input[name=axis]").forEach((c) => { c.checked = t.in_axis.includes(c.value); });
  if (t.off_axis_deg) f.angles.value = t.off_axis_deg.join(", ");
  if (s.replicates) f.replicates.value = s.replicates;
  if (s.seed !== undefined) f.seed.value = s.seed;
  const {device, ...solver} = spec.solver || {};
  if (device) f.device.value = device;
  form.dataset.solver = JSON.stringify(solver);
  $("#spec-json").value = JSON.stringify(spec, null, 2);
}

function clearErrors() {
  form.querySelectorAll(".invalid").forEach((el) => el.classList.remove("invalid"));
  form.querySelectorAll(".field-error").forEach((el) => el.remove());
  $("#form-error").textContent = "";
}

// Put each 422 message next to the field it names (longest field path first); the rest in generalEl.
function showErrors(messages, target_form = form, generalEl = $("#form-error"), byField = !$("#advanced").open) {
  const fields = [...target_form.querySelectorAll("[data-field]")].filter((el) => el.dataset.field)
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

async function submitSpec(spec) {
  const r = await api("/v1/jobs", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(spec)});
  const body = await r.json();
  if (r.status === 422) { showErrors([].concat(body.detail)); return null; }
  if (!r.ok) { $("#form-error").textContent = [].concat(body.detail).join("\n"); return null; }
  jobs.set(body.id, body); follow(body); renderJobs();
  return body;
}

form.addEventListener("submit", async (e) => {
  e.preventDefault();
  clearErrors();
  let spec;
  try { spec = specFromForm(); } catch (err) { $("#form-error").textContent = "spec JSON: " + err.message; return; }
  await submitSpec(spec);
});

document.querySelectorAll(".preset").forEach((b) => b.addEventListener("click", () => {
  clearErrors();
  fillForm(window.ORTHODEM_PRESETS[b.dataset.preset].spec);
}));
$("#advanced").addEventListener("toggle", () => { if ($("#advanced").open) $("#spec-json").value = JSON.stringify(specFromFormFields(), null, 2); });
function specFromFormFields() { const open = $("#advanced").open; $("#advanced").open = false; const s = specFromForm(); $("#advanced").open = open; return s; }

// -------------------------------------------------------------------- results
function mirrored(angles, values) {
  // E(alpha) on [0, 90] mirrored to a full turn: alpha, 180 - alpha, 180 + alpha, 360 - alpha
  const th = [], r = [];
  for (const [a, s] of [[0, 1], [180, -1], [180, 1], [360, -1]]) {
    const idx = s > 0 ? angles.map((_, k) => k) : angles.map((_, k) => angles.length - 1 - k);
    idx.forEach((k) => { th.push(a + s * angles[k]); r.push(values[k]); });
  }
  return {theta: th, r};
}

function layout(title, xtitle, ytitle, extra = {}) {
  return {title: {text: title}, xaxis: {title: {text: xtitle}}, yaxis: {title: {text: ytitle}},
          margin: {t: 40, r: 20, b: 50, l: 60}, ...extra};
}

// result numbers are null where a figure is undefined (the result's warnings say why)
const mpa = (e) => (e === null || e === undefined ? null : e / MPA);
const fmt = (x, digits) => (x === null || x === undefined ? "—" : x.toPrecision(digits));
const esc = (t) => String(t).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"})[c]);

async function showResult(id) {
  const r = await api(`/v1/jobs/${id}/result`);
  if (!r.ok) return;
  const res = await r.json();
  const job = jobs.get(id) || {name: res.spec.name};
  $("#result-panel").hidden = false;
  $("#result-panel").dataset.job = id;
  $("#result-name").textContent = job.name;
  $("#dl-json").href = withToken(`/v1/jobs/${id}/result`);
  $("#dl-h5").href = withToken(`/v1/jobs/${id}/result.h5`);
  $("#dl-vtk").href = withToken(`/v1/jobs/${id}/specimen.vtu`);
  $("#plot-3d").hidden = true;

  const rows = [];
  for (const [axis, v] of Object.entries(res.in_axis || {})) {
    rows.push(`<tr><th>E_${axis}</th><td class="value" data-key="E_${axis}" data-value="${v.E}">${fmt(mpa(v.E), 6)} MPa</td><td>± ${fmt(mpa(v.E_std), 3)}</td></tr>`);
  }
  if (res.anisotropy) {
    for (const k of ["Ei_Ej", "Ei_Ek", "Ej_Ek"]) {
      rows.push(`<tr><th>${k.replace("_", "/")}</th><td class="value" data-key="${k}" data-value="${res.anisotropy[k]}">${fmt(res.anisotropy[k], 5)}</td><td></td></tr>`);
    }
  }
  if (res.off_axis && res.off_axis.nrmse !== null && res.off_axis.nrmse !== undefined) {
    rows.push(`<tr><th>NRMSE (eq. 12)</th><td class="value" data-key="nrmse" data-value="${res.off_axis.nrmse}">${res.off_axis.nrmse.toPrecision(4)}</td><td></td></tr>`);
  }
  const fit = res.off_axis && res.off_axis.orthotropic_fit;
  const hasFit = fit && Number.isFinite(fit.G);
  if (hasFit) {
    rows.push(`<tr><th>G_ij (orthotropic fit)</th><td class="value" data-key="G" data-value="${fit.G}">${(fit.G / MPA).toPrecision(4)} MPa</td>` +
      `<td>rmse ${fmt(mpa(fit.rmse), 3)} MPa (Hankinson ${fmt(mpa(res.off_axis.hankinson_rmse), 3)})</td></tr>`);
  }
  rows.push(`<tr><th>timing</th><td>${fmt(res.timing.wall_s, 3)} s on ${res.timing.device}</td><td>${fmt(res.timing.bond_steps_per_s, 3)} bond-steps/s</td></tr>`);
  for (const w of res.warnings || []) rows.push(`<tr><th>warning</th><td colspan="2">${esc(w)}</td></tr>`);
  $("#summary tbody").innerHTML = rows.join("");

  const axes = Object.keys(res.in_axis || {});
  if (axes.length) {
    Plotly.newPlot("plot-inaxis", [{type: "bar", x: axes.map((a) => "E_" + a), y: axes.map((a) => mpa(res.in_axis[a].E)),
      error_y: {type: "data", array: axes.map((a) => mpa(res.in_axis[a].E_std)), visible: true}, name: "measured"}],
      layout("In-axis moduli", "axis", "E [MPa]"), PLOT_CONFIG);
  } else { Plotly.purge("plot-inaxis"); }
  const off = res.off_axis;
  if (off) {
    const a = off.angles_deg;
    const traces = [{x: a, y: off.E.map(mpa), error_y: {type: "data", array: off.E_std.map(mpa), visible: true},
                     mode: "lines+markers", name: "measured"}];
    if (off.E_hankinson) traces.push({x: a, y: off.E_hankinson.map(mpa), mode: "lines", name: "Hankinson (eq. 11)", line: {dash: "dash"}});
    if (hasFit) traces.push({x: a, y: fit.E_fit.map(mpa), mode: "lines", name: "orthotropic fit", line: {dash: "dot"}});
    Plotly.newPlot("plot-offaxis", traces, layout("Off-axis modulus", "angle α [°]", "E [MPa]"), PLOT_CONFIG);
    if (off.relative_error) {
      Plotly.newPlot("plot-relerr", [{x: a, y: off.relative_error.map((v) => (v === null ? null : 100 * v)), type: "bar", name: "relative error"}],
        layout("Relative error to Hankinson (eq. 13)", "angle α [°]", "relative error [%]"), PLOT_CONFIG);
    } else { Plotly.purge("plot-relerr"); }
    const m = mirrored(a, off.E.map(mpa));
    const polar = [{type: "scatterpolar", theta: m.theta, r: m.r, mode: "lines+markers", name: "measured"}];
    if (off.E_hankinson) { const h = mirrored(a, off.E_hankinson.map(mpa)); polar.push({type: "scatterpolar", theta: h.theta, r: h.r, mode: "lines", name: "Hankinson", line: {dash: "dash"}}); }
    if (hasFit) { const g = mirrored(a, fit.E_fit.map(mpa)); polar.push({type: "scatterpolar", theta: g.theta, r: g.r, mode: "lines", name: "orthotropic fit", line: {dash: "dot"}}); }
    Plotly.newPlot("plot-polar", polar, {title: {text: "E(α) [MPa], polar"}, margin: {t: 40, r: 30, b: 30, l: 30}}, PLOT_CONFIG);
  } else { ["plot-offaxis", "plot-relerr", "plot-polar"].forEach((p) => Plotly.purge(p)); }
}

$("#view3d").addEventListener("click", async () => {
  const id = $("#result-panel").dataset.job;
  const r = await api(`/v1/jobs/${id}/runs/0/elements`);
  const body = await r.json();
  const box = $("#plot-3d");
  box.hidden = false;
  if (!r.ok) { box.textContent = [].concat(body.detail).join(" "); return; }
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
  calForm.querySelectorAll(".field-error").forEach((el) => el.remove());
  calForm.querySelectorAll(".invalid").forEach((el) => el.classList.remove("invalid"));
  $("#calibrate-error").textContent = "";
  const body = {kind: "calibration", name: `calibration ${f.arrangement.value} ${f.law.value}`,
    specimen: {arrangement: f.arrangement.value, size: Number(f.size.value), replicates: Number(f.replicates.value)},
    bonds: {law: f.law.value, target: {E_i: Number(f.E_i.value), E_j: Number(f.E_j.value), E_k: Number(f.E_k.value)}},
    tolerance: Number(f.tolerance.value)};
  const r = await api("/v1/jobs", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
  const out = await r.json();
  if (!r.ok) { showErrors([].concat(out.detail), calForm, $("#calibrate-error"), true); return; }
  jobs.set(out.id, out); follow(out); renderJobs();
});

async function showCalibration(id) {
  const r = await api(`/v1/jobs/${id}/result`);
  if (!r.ok) return;
  const a = await r.json();
  $("#calibration-panel").hidden = false;
  $("#calibration-panel").dataset.job = id;
  $("#calibration-name").textContent = (jobs.get(id) || {}).name || id;
  const e = a.bond_young_modulus;
  $("#calibration-verdict").textContent = (a.reachable ? "reachable: " : "NOT reachable: ") +
    `E_bi = ${fmt(mpa(e.i), 5)} MPa, E_bj = ${fmt(mpa(e.j), 5)} MPa, E_bk = ${fmt(mpa(e.k), 5)} MPa` +
    (a.message ? ". " + a.message : "");
  $("#calibration-table tbody").innerHTML = a.iterations.map((it, k) => `<tr><td>${k + 1}</td>` +
    ["i", "j", "k"].map((x) => `<td>${fmt(mpa(it.bond_young_modulus[x]), 5)}</td>`).join("") +
    ["E_i", "E_j", "E_k"].map((x) => `<td>${fmt(mpa(it.achieved[x]), 5)}</td>`).join("") + "</tr>").join("");
}

// -------------------------------------------------------------------- compare
$("#compare-btn").addEventListener("click", async () => {
  const curves = [], polars = [];
  for (const id of selected) {
    const r = await api(`/v1/jobs/${id}/result`);
    if (!r.ok) continue;
    const res = await r.json();
    const name = (jobs.get(id) || {}).name || id;
    if (!res.off_axis) continue;
    const e = res.off_axis.E.map(mpa);
    curves.push({x: res.off_axis.angles_deg, y: e, mode: "lines+markers", name});
    const m = mirrored(res.off_axis.angles_deg, e);
    polars.push({type: "scatterpolar", theta: m.theta, r: m.r, mode: "lines", name});
  }
  $("#compare-panel").hidden = false;
  Plotly.newPlot("compare-curve", curves, layout("Off-axis moduli compared", "angle α [°]", "E [MPa]", {yaxis: {title: {text: "E [MPa]"}, type: "log"}}), PLOT_CONFIG);
  Plotly.newPlot("compare-polar", polars, {title: {text: "E(α) [MPa], polar"}, margin: {t: 40, r: 30, b: 30, l: 30}}, PLOT_CONFIG);
});

refresh();
setInterval(refresh, 5000);
setInterval(renderJobs, 1000);
