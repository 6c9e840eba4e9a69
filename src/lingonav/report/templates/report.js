// lingonav report: the episode browser. Reads the inline JSON index, filters and pages it,
// and loads one episode's detail (and its scene's map) on demand with <script> tags, which
// work from file:// where fetch() does not. Maps are drawn on a <canvas>.
(function () {
  "use strict";
  const D = JSON.parse(document.getElementById("ln-data").textContent);
  const rows = D.index.rows;
  const runs = D.runs;
  const multi = runs.length > 1;
  const OUT = { S: "success", F: "failure", N: "not_found" };
  const OUT_LABEL = { success: "success", failure: "failure", not_found: "NOT_FOUND" };
  const state = { outcome: "all", run: 0, scene: "all", difficulty: "all", text: "", sort: "default", page: 0, selected: null };
  const details = {};   // k -> detail
  const scenes = {};    // scene index -> outline (with a loaded Image)
  const failed = {};    // asset path -> true (script failed to load)
  let highlight = null; // {run, pose}: the frame picked in the detail view
  const $ = (id) => document.getElementById(id);
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  const num = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));

  // ---- filters --------------------------------------------------------------------------
  function options(select, items) {
    select.innerHTML = items.map(([v, t]) => `<option value="${esc(v)}">${esc(t)}</option>`).join("");
  }
  const haveNF = rows.some((r) => r.r.some((x) => x[0] === "N"));
  const outcomeItems = [["all", "all"], ["success", "success"], ["failure", "failure"]];
  if (haveNF || D.task === "objectnav") outcomeItems.push(["not_found", "NOT_FOUND"]);
  if (multi) outcomeItems.push(["disagree", "runs disagree"]);
  options($("f-outcome"), outcomeItems);
  options($("f-run"), runs.map((r, i) => [String(i), r.label]));
  if (!multi) $("f-run-label").style.display = "none";
  const sceneCounts = {};
  rows.forEach((r) => { sceneCounts[r.s] = (sceneCounts[r.s] || 0) + 1; });
  options($("f-scene"), [["all", "all"]].concat(D.index.scenes.map((s, i) => [String(i), `${s} (${sceneCounts[i] || 0})`])));
  const levels = Array.from(new Set(rows.map((r) => r.d))).sort();
  options($("f-difficulty"), [["all", "all"]].concat(levels.map((l) => [l, l || "(none)"])));
  options($("f-sort"), [
    ["default", multi ? "runs differ most first" : "log order"],
    ["spl_asc", "SPL, lowest first"],
    ["dist_desc", "distance to goal, largest first"],
    ["steps_desc", "steps, most first"],
    ["len_desc", "shortest path, longest first"],
  ]);

  function matches(r) {
    const o = r.r[state.run][0];
    if (state.outcome === "disagree") {
      if (r.r.every((x) => x[0] === r.r[0][0])) return false;
    } else if (state.outcome !== "all" && OUT[o] !== state.outcome) return false;
    if (state.scene !== "all" && String(r.s) !== state.scene) return false;
    if (state.difficulty !== "all" && r.d !== state.difficulty) return false;
    if (state.text) {
      const t = state.text.toLowerCase();
      if (r.id.toLowerCase().indexOf(t) < 0 && r.i.toLowerCase().indexOf(t) < 0) return false;
    }
    return true;
  }
  function filtered() {
    const ks = [];
    for (let k = 0; k < rows.length; k++) if (matches(rows[k])) ks.push(k);
    const run = state.run;
    const key = {
      spl_asc: (k) => rows[k].r[run][1],
      dist_desc: (k) => -rows[k].r[run][2],
      steps_desc: (k) => -rows[k].r[run][3],
      len_desc: (k) => -rows[k].L,
    }[state.sort];
    if (key) ks.sort((a, b) => (key(a) - key(b)) || (a - b));
    return ks;
  }

  // ---- the episode table ------------------------------------------------------------------
  function badge(code) {
    const o = OUT[code];
    return `<span class="badge ${o}" data-outcome="${o}">${OUT_LABEL[o]}</span>`;
  }
  function renderHead() {
    const perRun = runs.map((r) => `<th><span class="swatch" style="background:${r.color}"></span>${multi ? esc(r.label) : "outcome"}</th><th>SPL</th><th>dist</th>`).join("");
    $("episode-table").tHead.innerHTML = `<tr><th>#</th><th>episode</th><th>scene</th><th>diff.</th>${perRun}<th>instruction</th></tr>`;
  }
  function renderTable() {
    const ks = filtered();
    const size = D.page_size;
    const pages = Math.max(1, Math.ceil(ks.length / size));
    state.page = Math.min(state.page, pages - 1);
    const shown = ks.slice(state.page * size, (state.page + 1) * size);
    const body = shown.map((k) => {
      const r = rows[k];
      const cells = r.r.map((x) => `<td class="outcome">${badge(x[0])}</td><td>${num(x[1], 2)}</td><td>${num(x[2], 2)}</td>`).join("");
      const sel = k === state.selected ? ' class="selected"' : "";
      return `<tr data-k="${k}" data-id="${esc(r.id)}"${sel}><td>${k + 1}</td><td>${esc(r.id)}</td><td>${esc(D.index.scenes[r.s])}</td><td>${esc(r.d)}</td>${cells}<td class="instr" title="${esc(r.i)}">${esc(r.i)}</td></tr>`;
    }).join("");
    $("episode-table").tBodies[0].innerHTML = body;
    $("ep-count").textContent = `${ks.length} of ${rows.length} episodes`;
    $("page-label").textContent = `page ${state.page + 1} of ${pages}`;
    $("prev").disabled = state.page === 0;
    $("next").disabled = state.page >= pages - 1;
  }
  function onFilter() {
    state.outcome = $("f-outcome").value;
    state.run = Number($("f-run").value || 0);
    state.scene = $("f-scene").value;
    state.difficulty = $("f-difficulty").value;
    state.text = $("f-text").value.trim();
    state.sort = $("f-sort").value;
    state.page = 0;
    renderTable();
  }
  ["f-outcome", "f-run", "f-scene", "f-difficulty", "f-sort"].forEach((id) => $(id).addEventListener("change", onFilter));
  $("f-text").addEventListener("input", onFilter);
  $("prev").addEventListener("click", () => { state.page--; renderTable(); });
  $("next").addEventListener("click", () => { state.page++; renderTable(); });
  $("episode-table").tBodies[0].addEventListener("click", (ev) => {
    const tr = ev.target.closest("tr[data-k]");
    if (tr) select(Number(tr.dataset.k));
  });

  // ---- loading details ----------------------------------------------------------------------
  function load(path, onFail) {
    if (failed[path]) { onFail(); return; }
    const s = document.createElement("script");
    s.src = D.assets + "/" + path;
    s.onerror = () => { failed[path] = true; s.remove(); onFail(); };
    s.onload = () => s.remove();
    document.head.appendChild(s);
  }
  window.LN = {
    onDetail(d) {
      details[d.k] = d;
      if (state.selected === d.k) showDetail();
    },
    onScene(s) {
      const img = new Image();
      img.onload = () => { s.ready = true; if (state.selected !== null && rows[state.selected].s === s.si) drawMap(); };
      img.src = s.image;
      s.img = img;
      scenes[s.si] = s;
    },
  };
  function select(k) {
    state.selected = k;
    highlight = null;
    history.replaceState(null, "", "#ep=" + encodeURIComponent(rows[k].id));
    document.querySelectorAll("#episode-table tr.selected").forEach((tr) => tr.classList.remove("selected"));
    const tr = document.querySelector(`#episode-table tr[data-k="${k}"]`);
    if (tr) tr.classList.add("selected");
    if (details[k]) { showDetail(); return; }
    $("detail").innerHTML = `<h3>${esc(rows[k].id)}</h3><p class="muted" id="detail-loading">loading\u2026</p>`;
    load(`episodes/${k}.js`, () => { if (state.selected === k) showMissing(k); });
  }

  function metricsTable(perRun) {
    const names = [];
    perRun.forEach((m) => Object.keys(m).forEach((n) => { if (names.indexOf(n) < 0) names.push(n); }));
    const head = runs.map((r) => `<th><span class="swatch" style="background:${r.color}"></span>${esc(r.label)}</th>`).join("");
    const body = names.map((n) => `<tr><th>${esc(n.replace(/_/g, " "))}</th>${perRun.map((m) => `<td>${typeof m[n] === "number" ? num(m[n], Number.isInteger(m[n]) ? 0 : 3) : "-"}</td>`).join("")}</tr>`).join("");
    return `<table class="ep-metrics" id="episode-metrics"><thead><tr><th>metric</th>${head}</tr></thead><tbody>${body}</tbody></table>`;
  }
  function header(r) {
    return `<h3>${esc(r.id)} <span class="muted">scene ${esc(D.index.scenes[r.s])}${r.d ? " \u00b7 " + esc(r.d) : ""} \u00b7 shortest path ${num(r.L, 2)} m</span></h3>`;
  }
  function showMissing(k) {
    const r = rows[k];
    const perRun = r.r.map((x) => ({ outcome: OUT_LABEL[OUT[x[0]]], spl: x[1], distance_to_goal: x[2], steps: x[3] }));
    $("detail").innerHTML = header(r) + `<div class="instruction">${esc(r.i)}</div>` +
      `<p class="note" id="detail-missing">This episode's map and frames were not pre-rendered (the report holds ${D.index.prerendered} of ${rows.length}). ` +
      "Open the report with <code>lingonav report RUN_DIR --serve</code> to render them on demand, or rebuild with <code>--details all</code>.</p>" +
      metricsTable(perRun.map((m) => Object.fromEntries(Object.entries(m).filter(([, v]) => typeof v === "number"))));
  }
  function showDetail() {
    const k = state.selected;
    const d = details[k];
    const r = rows[k];
    let h = header(r) + `<div class="instruction" id="instruction">${esc(d.instruction || "(no instruction)")}</div>`;
    h += `<canvas id="map" width="640" height="320"></canvas>`;
    h += `<div class="legend"><span style="color:#16a34a">- - reference</span>` + runs.map((x, i) => `<span style="color:${x.color}">\u2014 ${esc(x.label)}: ${OUT_LABEL[d.runs[i].outcome]}, ${d.runs[i].n_steps} actions</span>`).join("") + `<span>\u25cf start \u25a0 end \u2605 goal</span></div>`;
    d.runs.forEach((x, i) => {
      if (!x.frames.length) return;
      const what = D.graph_task ? "panoramas (left, front, right, back) at each viewpoint" : "egocentric frames";
      h += `<h3><span class="swatch" style="background:${runs[i].color}"></span>${esc(runs[i].label)}: ${what}${x.frames.length < x.trajectory.length ? ` <span class="muted">${x.frames.length} of ${x.trajectory.length}, evenly spaced</span>` : ""}</h3>`;
      h += `<div class="frames" data-run="${i}">` + x.frames.map((f) => `<figure class="frame" data-run="${i}" data-pose="${f.pose}" title="step ${f.step}: ${esc(f.action)}"><img alt="step ${f.step}" src="${f.image}"><figcaption>${f.step}: ${esc(f.action)}</figcaption></figure>`).join("") + "</div>";
    });
    if (d.runs.every((x) => !x.frames.length)) h += `<p class="muted">This report was built without frames (--frames 0).</p>`;
    h += "<h3>Metrics</h3>" + metricsTable(d.runs.map((x) => x.metrics));
    $("detail").innerHTML = h;
    $("detail").querySelectorAll(".frame").forEach((f) => f.addEventListener("click", () => {
      $("detail").querySelectorAll(".frame.selected").forEach((x) => x.classList.remove("selected"));
      f.classList.add("selected");
      highlight = { run: Number(f.dataset.run), pose: Number(f.dataset.pose) };
      drawMap();
    }));
    const si = r.s;
    if (scenes[si]) drawMap();
    else load(`scenes/${si}.js`, () => { $("map").insertAdjacentHTML("afterend", `<p class="note">map of scene ${esc(D.index.scenes[si])} not found in ${esc(D.assets)}/scenes</p>`); });
  }

  // ---- the map ------------------------------------------------------------------------------
  function drawMap() {
    const k = state.selected;
    const d = details[k];
    const canvas = $("map");
    if (!d || !canvas) return;
    const s = scenes[rows[k].s];
    if (!s || !s.ready) return;
    const [x0, y0, x1, y1] = s.extent;
    // 640 px wide, or less for a tall house so that the map fits beside the frames.
    const scale = Math.min(640 / (x1 - x0), 440 / (y1 - y0));
    const W = Math.round((x1 - x0) * scale);
    const H = Math.round((y1 - y0) * scale);
    canvas.width = W;
    canvas.height = H;
    const ctx = canvas.getContext("2d");
    const P = (p) => [(p[0] - x0) * scale, (y1 - p[1]) * scale];
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(s.img, 0, 0, W, H);
    ctx.lineCap = "round";
    ctx.lineJoin = "round";
    ctx.strokeStyle = "#c0392b";
    ctx.lineWidth = 3;
    s.doors.forEach((q) => { ctx.beginPath(); ctx.moveTo(...P([q[0], q[1]])); ctx.lineTo(...P([q[2], q[3]])); ctx.stroke(); });
    if (s.graph) {
      ctx.strokeStyle = "rgba(44,62,80,0.25)";
      ctx.lineWidth = 1;
      s.graph.edges.forEach(([a, b]) => { ctx.beginPath(); ctx.moveTo(...P(s.graph.nodes[a])); ctx.lineTo(...P(s.graph.nodes[b])); ctx.stroke(); });
      ctx.fillStyle = "rgba(44,62,80,0.45)";
      s.graph.nodes.forEach((n) => { const [u, v] = P(n); ctx.fillRect(u - 1.5, v - 1.5, 3, 3); });
    }
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    s.rooms.forEach(([cx, cy, t]) => {
      const [u, v] = P([cx, cy]);
      const w = ctx.measureText(t).width + 6;
      ctx.fillStyle = "rgba(255,255,255,0.7)";
      ctx.fillRect(u - w / 2, v - 7, w, 14);
      ctx.fillStyle = "#333";
      ctx.fillText(t, u, v);
    });
    const line = (pts, color, width, dash) => {
      if (!pts || pts.length < 1) return;
      ctx.setLineDash(dash || []);
      ctx.strokeStyle = color;
      ctx.lineWidth = width;
      ctx.beginPath();
      pts.forEach((p, i) => { const [u, v] = P(p); if (i) ctx.lineTo(u, v); else ctx.moveTo(u, v); });
      ctx.stroke();
      ctx.setLineDash([]);
    };
    const dot = (p, color, shape, size) => {
      const [u, v] = P(p);
      ctx.fillStyle = color;
      ctx.strokeStyle = "white";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      if (shape === "square") ctx.rect(u - size, v - size, 2 * size, 2 * size);
      else ctx.arc(u, v, size, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
    };
    (d.goal_nodes || []).forEach((p) => dot(p, "rgba(241,196,15,0.8)", "circle", 4));
    line(d.reference, "#16a34a", 3, [7, 5]);
    d.runs.forEach((x, i) => {
      line(x.trajectory, runs[i].color, 2.5);
      if (x.trajectory.length) {
        dot(x.trajectory[0], runs[i].color, "circle", 5);
        dot(x.trajectory[x.trajectory.length - 1], runs[i].color, "square", 5);
      }
    });
    if (d.goal) {
      const [u, v] = P(d.goal);
      ctx.fillStyle = "#f1c40f";
      ctx.strokeStyle = "#000";
      ctx.lineWidth = 1;
      ctx.beginPath();
      for (let j = 0; j < 10; j++) {
        const a = -Math.PI / 2 + (j * Math.PI) / 5;
        const rr = j % 2 ? 4 : 10;
        ctx[j ? "lineTo" : "moveTo"](u + rr * Math.cos(a), v + rr * Math.sin(a));
      }
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    }
    if (highlight) {
      const p = d.runs[highlight.run].trajectory[highlight.pose];
      if (p) {
        const [u, v] = P(p);
        ctx.strokeStyle = "#111";
        ctx.lineWidth = 2.5;
        ctx.beginPath();
        ctx.arc(u, v, 9, 0, 2 * Math.PI);
        ctx.stroke();
      }
    }
    canvas.dataset.drawn = String(k);
  }

  // ---- start --------------------------------------------------------------------------------
  renderHead();
  renderTable();
  const m = /^#ep=(.+)$/.exec(location.hash);
  if (m) {
    const id = decodeURIComponent(m[1]);
    const k = rows.findIndex((r) => r.id === id);
    if (k >= 0) select(k);
  }
  document.body.dataset.ready = "1";
  document.body.dataset.readyMs = String(Math.round(performance.now())); // time to a usable page, for tests
})();
