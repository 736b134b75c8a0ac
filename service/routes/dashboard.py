"""``GET /``: a minimal dashboard (job list with live progress, JSON submit form).

The full dashboard with plots is its own issue; this page already lets a
person submit a spec, watch jobs progress and download their results.
"""

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

router = APIRouter(tags=["dashboard"])

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>orthodem</title>
<style>
body{font-family:system-ui,sans-serif;margin:2rem;max-width:70rem}
table{border-collapse:collapse;width:100%}td,th{border-bottom:1px solid #ddd;padding:.3rem .5rem;text-align:left}
progress{width:8rem}textarea{width:100%;height:12rem;font-family:monospace}.err{color:#b00020;white-space:pre-wrap}
</style></head><body>
<h1>orthodem</h1>
<p>Orthotropic elastic solids with beam-bonded discrete elements. API: <a href="/docs">/docs</a>.</p>
<h2>Submit a study</h2>
<textarea id="spec">{
  "name": "regular lattice, in-axis, 7^3",
  "specimen": {"arrangement": "regular", "size": 0.0033334, "element_radius": 0.0002381},
  "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": []}
}</textarea>
<p><button id="submit">Submit</button> <span id="error" class="err"></span></p>
<h2>Jobs</h2>
<table><thead><tr><th>name</th><th>status</th><th>progress</th><th>created</th><th></th></tr></thead>
<tbody id="jobs"></tbody></table>
<script>
const token = sessionStorage.getItem("orthodem-token");
const headers = token ? {"Authorization": "Bearer " + token} : {};
async function refresh() {
  const r = await fetch("/v1/jobs?limit=50", {headers});
  if (!r.ok) return;
  const body = await r.json();
  document.getElementById("jobs").innerHTML = body.data.map(j => `<tr><td>${j.name}</td><td>${j.status}</td>
    <td><progress max="1" value="${j.progress}"></progress></td><td>${j.created_at}</td>
    <td>${j.status === "succeeded" ? `<a href="/v1/jobs/${j.id}/result">JSON</a> <a href="/v1/jobs/${j.id}/result.h5">HDF5</a>` :
        (j.status === "queued" || j.status === "running") ? `<button onclick="cancelJob('${j.id}')">cancel</button>` : (j.error || "")}</td></tr>`).join("");
}
async function cancelJob(id) { await fetch("/v1/jobs/" + id, {method: "DELETE", headers}); refresh(); }
document.getElementById("submit").onclick = async () => {
  const err = document.getElementById("error"); err.textContent = "";
  let spec; try { spec = JSON.parse(document.getElementById("spec").value); } catch (e) { err.textContent = e; return; }
  const r = await fetch("/v1/jobs", {method: "POST", headers: {...headers, "Content-Type": "application/json"}, body: JSON.stringify(spec)});
  if (!r.ok) { const b = await r.json(); err.textContent = [].concat(b.detail).join("\\n"); }
  refresh();
};
refresh(); setInterval(refresh, 1000);
</script></body></html>"""


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def dashboard() -> str:
    return PAGE
