// throwing-cgan studio: draw a room, press Plan, watch the throw. No build step, no network
// beyond the service that serves this file (GET /spec, /situations, /health; POST /plan, ...).
"use strict";

const $ = (id) => document.getElementById(id);
const canvas = $("room");
const ctx = canvas.getContext("2d");
// World window [m]: x from X0, z up to ZTOP, SCALE px per metre.
const SCALE = 375, X0 = -0.6, ZTOP = 1.66;
const px = (x) => (x - X0) * SCALE;
const pz = (z) => (ZTOP - z) * SCALE;
const wx = (u) => u / SCALE + X0;
const wz = (v) => ZTOP - v / SCALE;
const HANDLE = 9; // px of a box's resize corner

const state = { spec: null, boxes: [], selected: -1, drag: null, result: null, traj: null, anim: null };
window.studio = state; // for scripts and the browser test

// ------------------------------------------------------------------ the situation <-> the form
function checked(id) { return $(id).checked; }
function num(id) { return parseFloat($(id).value); }

function situationBody() {
  const s = { name: ($("name").value || "studio").replace(/[^A-Za-z0-9_.+-]/g, "_").slice(0, 64),
              description: "drawn in the studio" };
  if (state.boxes.length) s.box = state.boxes.map((b) => ({ x: [b.x0, b.x1], z: [b.z0, b.z1] }));
  if (checked("use-ceiling")) s.ceiling_z = num("ceiling_z");
  if (checked("use-basket")) s.basket = { x: [num("basket_x0"), num("basket_x1")], height: num("basket_h") };
  if (checked("use-behind")) s.behind_x_min = num("behind_x_min");
  if (checked("use-front")) s.front_x_max = num("front_x_max");
  if (checked("use-floor")) s.floor_min_height = num("floor_min_height");
  if (checked("use-velocity")) s.velocity_max = [num("vmax0"), num("vmax1"), num("vmax2")];
  if (!checked("use-basket")) {
    if ($("target_role").value === "condition") s.target_role = "condition";
    else s.landing_tolerance = num("landing_tolerance");
  }
  return s;
}

function setSituation(s, target) {
  $("name").value = s.name || "custom";
  state.boxes = (s.box || []).map((b) => ({ x0: b.x[0], x1: b.x[1], z0: b.z[0], z1: b.z[1] }));
  state.selected = -1;
  const opt = (key, box, set) => { $(box).checked = s[key] !== undefined && s[key] !== null; if ($(box).checked) set(s[key]); };
  opt("ceiling_z", "use-ceiling", (v) => { $("ceiling_z").value = v; });
  opt("basket", "use-basket", (v) => { $("basket_x0").value = v.x[0]; $("basket_x1").value = v.x[1]; $("basket_h").value = v.height; });
  opt("behind_x_min", "use-behind", (v) => { $("behind_x_min").value = v; });
  opt("front_x_max", "use-front", (v) => { $("front_x_max").value = v; });
  opt("floor_min_height", "use-floor", (v) => { $("floor_min_height").value = v; });
  opt("velocity_max", "use-velocity", (v) => { $("vmax0").value = v[0]; $("vmax1").value = v[1]; $("vmax2").value = v[2]; });
  $("target_role").value = s.target_role === "condition" ? "condition" : "window";
  $("landing_tolerance").value = s.landing_tolerance !== undefined && s.landing_tolerance !== null ? s.landing_tolerance : 0.03;
  if (target !== undefined && target !== null) $("target").value = target;
  else if (s.targets && s.targets.length) $("target").value = s.targets[0];
  state.traj = null;
  draw();
}

// ------------------------------------------------------------------ drawing
function restPose() {
  const sp = state.spec;
  if (!sp) return [0.6, 0.6, 0.3];
  return sp.joint_min.map((lo, i) => (lo + sp.joint_max[i]) / 2);
}

function jointsOf(q) {
  const sp = state.spec, L = sp ? sp.link_lengths : [0.3, 0.3, 0.18];
  let a = 0, x = 0, z = sp ? sp.shoulder_height : 0.9;
  const pts = [[x, z]];
  for (let i = 0; i < 3; i++) { a += q[i]; x += L[i] * Math.cos(a); z += L[i] * Math.sin(a); pts.push([x, z]); }
  return { pts, tipAngle: a };
}

function dashedV(x, color, label) {
  ctx.save(); ctx.strokeStyle = color; ctx.setLineDash([6, 5]); ctx.beginPath();
  ctx.moveTo(px(x), 0); ctx.lineTo(px(x), canvas.height); ctx.stroke();
  ctx.fillStyle = color; ctx.fillText(label, px(x) + 4, 14); ctx.restore();
}

function dashedH(z, color, label) {
  ctx.save(); ctx.strokeStyle = color; ctx.setLineDash([6, 5]); ctx.beginPath();
  ctx.moveTo(0, pz(z)); ctx.lineTo(canvas.width, pz(z)); ctx.stroke();
  ctx.fillStyle = color; ctx.fillText(label, 6, pz(z) - 4); ctx.restore();
}

function draw(frame) {
  const sp = state.spec;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.font = "12px system-ui, sans-serif";
  // grid every 10 cm, labels every 50 cm
  ctx.strokeStyle = "#eee"; ctx.lineWidth = 1;
  for (let x = Math.ceil(X0 * 10) / 10; x < wx(canvas.width); x += 0.1) {
    ctx.beginPath(); ctx.moveTo(px(x), 0); ctx.lineTo(px(x), canvas.height); ctx.stroke();
  }
  for (let z = 0; z < ZTOP; z += 0.1) { ctx.beginPath(); ctx.moveTo(0, pz(z)); ctx.lineTo(canvas.width, pz(z)); ctx.stroke(); }
  ctx.fillStyle = "#999";
  for (let x = -0.5; x < wx(canvas.width); x += 0.5) ctx.fillText(`${x.toFixed(1)} m`, px(x) + 2, pz(0) + 14);
  // floor
  ctx.fillStyle = "#d9d4c7"; ctx.fillRect(0, pz(0), canvas.width, canvas.height - pz(0));
  // target range and target
  if (sp) {
    ctx.fillStyle = "rgba(45,125,70,0.15)";
    ctx.fillRect(px(sp.target_range[0]), pz(0), px(sp.target_range[1]) - px(sp.target_range[0]), 6);
  }
  const target = num("target");
  const win = windowOf(target);
  if (win) {  // the landing window asked for (the basket's inside, or target +- tolerance)
    ctx.fillStyle = "rgba(45,125,70,0.45)";
    ctx.fillRect(px(win[0]), pz(0) - 3, Math.max(2, px(win[1]) - px(win[0])), 6);
  }
  if (isFinite(target)) {
    ctx.fillStyle = "#2d7d46"; ctx.beginPath(); ctx.moveTo(px(target), pz(0));
    ctx.lineTo(px(target) - 7, pz(0) + 12); ctx.lineTo(px(target) + 7, pz(0) + 12); ctx.fill();
    ctx.fillText(`target ${target.toFixed(2)} m`, px(target) - 30, pz(0) + 26);
  }
  // limits of the arm
  if (checked("use-behind")) dashedV(num("behind_x_min"), "#b35c00", "wall behind");
  if (checked("use-front")) dashedV(num("front_x_max"), "#b35c00", "arm range");
  if (checked("use-floor")) dashedH(num("floor_min_height"), "#b35c00", "arm above");
  if (checked("use-ceiling")) {
    const z = num("ceiling_z");
    ctx.fillStyle = "rgba(80,80,80,0.35)"; ctx.fillRect(0, 0, canvas.width, pz(z));
    ctx.fillStyle = "#333"; ctx.fillText("ceiling", 6, pz(z) - 4);
  }
  if (checked("use-basket")) {
    const x0 = num("basket_x0"), x1 = num("basket_x1"), h = num("basket_h");
    const wall = sp ? sp.basket_wall : 0.01;
    ctx.fillStyle = "#7a4f2a";
    ctx.fillRect(px(x0 - wall / 2), pz(h), wall * SCALE, h * SCALE);
    ctx.fillRect(px(x1 - wall / 2), pz(h), wall * SCALE, h * SCALE);
    ctx.fillStyle = "rgba(122,79,42,0.12)"; ctx.fillRect(px(x0), pz(h), (x1 - x0) * SCALE, h * SCALE);
  }
  // boxes
  state.boxes.forEach((b, i) => {
    ctx.fillStyle = i === state.selected ? "rgba(60,90,160,0.75)" : "rgba(90,100,120,0.7)";
    ctx.fillRect(px(b.x0), pz(b.z1), (b.x1 - b.x0) * SCALE, (b.z1 - b.z0) * SCALE);
    ctx.fillStyle = "#fff"; ctx.fillRect(px(b.x1) - HANDLE, pz(b.z0) - HANDLE, HANDLE, HANDLE);
  });
  // MuJoCo's flight, where the plan was verified: the physical judge's ball path (blue)
  const mj = state.result && state.traj && state.result.trajectory_mujoco;
  if (mj) {
    ctx.strokeStyle = "rgba(40,90,200,0.7)"; ctx.setLineDash([2, 4]); ctx.beginPath();
    mj.ball.forEach((p, i) => { if (i) ctx.lineTo(px(p[0]), pz(p[1])); else ctx.moveTo(px(p[0]), pz(p[1])); });
    ctx.stroke(); ctx.setLineDash([]);
    if (mj.landing_x !== null) { ctx.fillStyle = "rgba(40,90,200,0.9)"; ctx.fillText("MuJoCo", px(mj.landing_x) - 20, pz(0) - 10); }
  }
  // the throw
  const tr = state.traj;
  let q = null, ball = null;
  if (tr) {
    const k = Math.max(0, Math.min(frame === undefined ? tr.times.length - 1 : frame, tr.times.length - 1));
    ctx.strokeStyle = "rgba(200,60,40,0.6)"; ctx.setLineDash([3, 3]); ctx.beginPath();
    for (let i = 0; i <= k; i++) { const p = tr.ball[i]; if (i) ctx.lineTo(px(p[0]), pz(p[1])); else ctx.moveTo(px(p[0]), pz(p[1])); }
    ctx.stroke(); ctx.setLineDash([]);
    drawArm(tr.joints[k].map((p) => [p[0], p[1]]), tr.tip_angle[k]);
    ball = tr.ball[k];
    if (tr.landing_x !== null && k === tr.times.length - 1) {
      ctx.strokeStyle = "#c83c28"; ctx.beginPath(); ctx.moveTo(px(tr.landing_x), pz(0) - 8); ctx.lineTo(px(tr.landing_x), pz(0) + 8); ctx.stroke();
    }
  } else {
    const j = jointsOf(restPose());
    drawArm(j.pts, j.tipAngle);
    ball = j.pts[3];
  }
  if (ball) {
    const r = sp ? sp.ball_radius : 0.02;
    ctx.fillStyle = "#c83c28"; ctx.beginPath(); ctx.arc(px(ball[0]), pz(ball[1]), Math.max(3, r * SCALE), 0, 2 * Math.PI); ctx.fill();
  }
  // boxes list
  $("boxes-list").textContent = state.boxes.length
    ? "boxes: " + state.boxes.map((b) => `[${b.x0.toFixed(2)}, ${b.x1.toFixed(2)}] × [${b.z0.toFixed(2)}, ${b.z1.toFixed(2)}]`).join("; ")
    : "no boxes (drag on the picture to draw one)";
}

function windowOf(target) {
  const sp = state.spec;
  if (checked("use-basket")) {
    const h = (sp ? sp.basket_wall : 0.01) / 2 + (sp ? sp.ball_radius : 0.02);
    return [num("basket_x0") + h, num("basket_x1") - h];
  }
  if ($("target_role").value === "condition" || !isFinite(target)) return null;
  const tol = num("landing_tolerance");
  return isFinite(tol) ? [target - tol, target + tol] : null;
}

function drawArm(pts, tipAngle) {
  ctx.lineCap = "round";
  ctx.strokeStyle = "#2d3e50"; ctx.lineWidth = 9;
  ctx.beginPath(); ctx.moveTo(px(pts[0][0]), pz(pts[0][1]));
  for (let i = 1; i < pts.length; i++) ctx.lineTo(px(pts[i][0]), pz(pts[i][1]));
  ctx.stroke();
  ctx.fillStyle = "#fff"; ctx.strokeStyle = "#2d3e50"; ctx.lineWidth = 2;
  for (let i = 0; i < pts.length - 1; i++) { ctx.beginPath(); ctx.arc(px(pts[i][0]), pz(pts[i][1]), 5, 0, 2 * Math.PI); ctx.fill(); ctx.stroke(); }
  // the bowl: an arc of radius bowl_radius, +-bowl_arc around -n, n = (cos psi, sin psi) the
  // opening normal, psi = the last link's absolute angle + bowl_normal_offset (throwing.kinematics)
  const sp = state.spec, tip = pts[pts.length - 1];
  const r = sp ? sp.bowl_radius : 0.1, rb = sp ? sp.ball_radius : 0.02, arc = sp ? sp.bowl_arc : 0.3;
  const psi = tipAngle + (sp ? sp.bowl_normal_offset : -Math.PI / 2);
  const nx = Math.cos(psi), nz = Math.sin(psi);
  const cx = tip[0] + nx * (r - rb), cz = tip[1] + nz * (r - rb);
  const phi = Math.atan2(nz, -nx); // canvas angle of -n (the canvas y axis points down)
  ctx.strokeStyle = "#555"; ctx.lineWidth = 4;
  ctx.beginPath(); ctx.arc(px(cx), pz(cz), r * SCALE, phi - arc, phi + arc); ctx.stroke();
  ctx.lineWidth = 1;
}

// ------------------------------------------------------------------ editing boxes with the mouse
function mouse(ev) {
  const r = canvas.getBoundingClientRect();
  return { u: (ev.clientX - r.left) * canvas.width / r.width, v: (ev.clientY - r.top) * canvas.height / r.height };
}

function hit(m) {
  for (let i = state.boxes.length - 1; i >= 0; i--) {
    const b = state.boxes[i];
    const inX = m.u >= px(b.x0) && m.u <= px(b.x1), inZ = m.v >= pz(b.z1) && m.v <= pz(b.z0);
    if (Math.abs(m.u - px(b.x1)) <= HANDLE && Math.abs(m.v - pz(b.z0)) <= HANDLE) return { i, mode: "resize" };
    if (inX && inZ) return { i, mode: "move" };
  }
  return null;
}

canvas.addEventListener("mousedown", (ev) => {
  const m = mouse(ev), h = hit(m);
  canvas.focus();
  if (h) {
    state.selected = h.i;
    const b = state.boxes[h.i];
    state.drag = { mode: h.mode, i: h.i, start: m, orig: { ...b } };
  } else {
    const b = { x0: wx(m.u), x1: wx(m.u), z0: Math.max(0, wz(m.v)), z1: Math.max(0, wz(m.v)) };
    state.boxes.push(b);
    state.selected = state.boxes.length - 1;
    state.drag = { mode: "draw", i: state.selected, start: m, orig: { ...b } };
  }
  draw();
});

canvas.addEventListener("mousemove", (ev) => {
  const d = state.drag;
  if (!d) { const h = hit(mouse(ev)); canvas.style.cursor = h ? (h.mode === "resize" ? "nwse-resize" : "move") : "crosshair"; return; }
  const m = mouse(ev), b = state.boxes[d.i], o = d.orig;
  const dx = (m.u - d.start.u) / SCALE, dz = -(m.v - d.start.v) / SCALE;
  if (d.mode === "move") {
    const lift = Math.max(dz, -o.z0); // not below the floor
    Object.assign(b, { x0: o.x0 + dx, x1: o.x1 + dx, z0: o.z0 + lift, z1: o.z1 + lift });
  } else if (d.mode === "resize") {
    b.x1 = Math.max(o.x0 + 0.01, o.x1 + dx);
    b.z0 = Math.max(0, Math.min(o.z1 - 0.01, o.z0 + dz));
  } else {
    const x = wx(m.u), z = Math.max(0, wz(m.v));
    Object.assign(b, { x0: Math.min(o.x0, x), x1: Math.max(o.x0, x), z0: Math.min(o.z0, z), z1: Math.max(o.z0, z) });
  }
  state.traj = null;
  draw();
});

window.addEventListener("mouseup", () => {
  const d = state.drag;
  state.drag = null;
  if (!d) return;
  const b = state.boxes[d.i];
  const r3 = (v) => Math.round(v * 1000) / 1000;
  Object.assign(b, { x0: r3(b.x0), x1: r3(b.x1), z0: r3(b.z0), z1: r3(b.z1) });
  if (b.x1 - b.x0 < 0.01 || b.z1 - b.z0 < 0.01) { state.boxes.splice(d.i, 1); state.selected = -1; }
  draw();
});

canvas.addEventListener("dblclick", (ev) => {
  const h = hit(mouse(ev));
  if (h) { state.boxes.splice(h.i, 1); state.selected = -1; state.traj = null; draw(); }
});

canvas.addEventListener("keydown", (ev) => {
  if ((ev.key === "Delete" || ev.key === "Backspace") && state.selected >= 0) {
    state.boxes.splice(state.selected, 1); state.selected = -1; state.traj = null; draw();
  }
});

document.querySelectorAll("#form input, #form select").forEach((el) => el.addEventListener("input", () => { if (!state.anim) draw(); }));

// ------------------------------------------------------------------ talking to the service
function setStatus(text, st) { $("status").textContent = text; $("status").dataset.state = st; }

async function post(path, body) {
  const res = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  return res;
}

function explain(res, body) {
  if (res.status === 422 && body && Array.isArray(body.detail)) {
    return body.detail.map((d) => `${(d.loc || []).slice(1).join(".") || "body"}: ${d.msg}`).join("; ");
  }
  if (res.status === 503) return "the service is busy: " + (body && body.detail ? body.detail : "retry shortly");
  return `HTTP ${res.status}: ${body && body.detail ? JSON.stringify(body.detail) : ""}`;
}

function planBody() {
  const body = { situation: situationBody(), seed: parseInt($("seed").value, 10) || 0,
                 method: $("method").value, space: $("space").value, verify: checked("verify") };
  if (!checked("use-basket")) body.target = num("target");
  const budget = parseInt($("budget").value, 10);
  if (isFinite(budget)) body.budget = budget;
  return body;
}

async function plan() {
  const body = planBody();
  window.lastRequest = body;
  $("plan").disabled = true;
  setStatus("planning…", "running");
  const t0 = performance.now();
  let res, data;
  try {
    res = await post("/plan", body);
    data = await res.json();
  } catch (e) {
    setStatus("no answer from the service: " + e, "error"); $("plan").disabled = false; return;
  }
  const ms = performance.now() - t0;
  $("plan").disabled = false;
  if (!res.ok) { setStatus(explain(res, data), "error"); return; }
  window.lastResult = data;
  state.result = data;
  showResult(data, ms);
  state.traj = data.trajectory;
  $("replay").disabled = false;
  $("download-motion").disabled = false;
  animate();
}

function fmt(v, d) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }

function showResult(r, ms) {
  $("solved").textContent = r.solved ? "yes" : "no";
  $("clean").textContent = r.clean_on_mujoco === null || r.clean_on_mujoco === undefined ? "not judged"
    : (r.clean_on_mujoco ? "yes" : "no");
  const w = r.window || {};
  $("window").textContent = w.kind === "none" ? "none (target_role condition)"
    : `${fmt(w.lo, 3)}–${fmt(w.hi, 3)}${w.kind === "basket" ? " (the basket)" : ""}`;
  $("landing").textContent = fmt(r.landing_x, 4);
  $("landing").dataset.value = r.landing_x === null ? "" : String(r.landing_x);
  $("objective").textContent = r.objective === null ? "∞" : Number(r.objective).toPrecision(4);
  $("evaluations").textContent = r.evaluations;
  $("seconds").textContent = fmt(r.seconds, 3);
  $("roundtrip").textContent = fmt(ms, 0);
  $("mujoco").textContent = r.mujoco
    ? `landing ${fmt(r.mujoco.landing_x, 4)} m, ${r.mujoco.solved ? "solved" : "not solved"}, arm contacts ${r.mujoco.arm_obstacle_contacts}, ball ${r.mujoco.ball_obstacle_contact ? "touches" : "clear"}`
    : "not judged";
  const rows = Object.entries(r.terms || {}).map(([k, v]) => `<tr><th>${k}</th><td>${Number(v).toPrecision(3)}</td></tr>`);
  $("terms").innerHTML = rows.join("");
  const what = r.solved ? (r.verdict || "solved") : `not solved (${r.stop_reason})`;
  setStatus(`${what}: landing ${fmt(r.landing_x, 3)} m for target ${fmt(r.target, 2)} m after ${r.evaluations} evaluations in ${fmt(r.seconds, 3)} s (${fmt(ms, 0)} ms round trip)`,
            r.solved && r.clean_on_mujoco !== false ? "done" : "unsolved");
}

function animate() {
  const tr = state.traj;
  if (!tr) return;
  if (state.anim) cancelAnimationFrame(state.anim);
  const speed = parseFloat($("speed").value) || 1, start = performance.now();
  const step = () => {
    const t = (performance.now() - start) / 1000 * speed;
    const k = Math.floor(t * tr.fps);
    draw(k);
    if (k < tr.times.length - 1) state.anim = requestAnimationFrame(step); else state.anim = null;
  };
  step();
}

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob); a.download = name; document.body.appendChild(a); a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

$("plan").addEventListener("click", plan);
$("replay").addEventListener("click", animate);
$("download-motion").addEventListener("click", async () => {
  const r = state.result;
  if (!r) return;
  const res = await post("/export/motion", { theta_init: r.theta_init, weights: r.weights, situation: r.situation,
                                             target: r.target, trajectories: false });
  if (!res.ok) { setStatus(explain(res, await res.json()), "error"); return; }
  download(await res.blob(), "motion.npz");
});
$("download-situation").addEventListener("click", async () => {
  const res = await post("/export/situation", { situation: situationBody() });
  if (!res.ok) { setStatus(explain(res, await res.json()), "error"); return; }
  download(await res.blob(), `${situationBody().name}.toml`);
});
$("load-toml").addEventListener("change", async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  const res = await post("/import/situation", { toml: await file.text() });
  const data = await res.json();
  if (!res.ok) { setStatus(explain(res, data), "error"); return; }
  setSituation(data.situation);
  setStatus(`loaded ${file.name}`, "idle");
});
$("builtin").addEventListener("change", () => {
  const s = state.situations.find((x) => x.name === $("builtin").value);
  if (s) setSituation(s.situation, s.default_target);
});

// The search fields' help, bounds and choices come from the service's request declaration
// (PlanRequest in /openapi.json: search.requests.SearchRequest), the same one as the CLI's flags.
async function formFromContract() {
  try {
    const doc = await (await fetch("/openapi.json")).json();
    const props = doc.components.schemas.PlanRequest.properties;
    for (const [id, key] of [["space", "space"], ["method", "method"], ["budget", "budget"], ["seed", "seed"],
                             ["verify", "verify"], ["target", "target"]]) {
      const p = props[key];
      if (!p) continue;
      if (p.description) $(id).title = p.description;
      const lo = p.minimum !== undefined ? p.minimum : (p.anyOf || []).map((a) => a.minimum).find((v) => v !== undefined);
      if (lo !== undefined && $(id).type === "number" && id !== "target") $(id).min = lo;
      const choices = p.enum || (p.anyOf || []).map((a) => a.enum).find((v) => v);
      if (choices && $(id).tagName === "SELECT") {
        $(id).innerHTML = choices.map((c) => `<option>${c}</option>`).join("");
        if (p.default !== undefined) $(id).value = p.default;
      }
    }
  } catch (e) { /* the form keeps its own defaults */ }
}

async function start() {
  try {
    state.spec = await (await fetch("/spec")).json();
    state.situations = await (await fetch("/situations")).json();
    const h = await (await fetch("/health")).json();
    $("health").textContent = `generator ${h.generator} (${h.family}) · ${h.workers} workers`;
    const sel = $("builtin");
    for (const s of state.situations) {
      const o = document.createElement("option");
      o.value = s.name; o.textContent = `${s.name} — ${s.description}`.slice(0, 90);
      sel.appendChild(o);
    }
    $("target").min = state.spec.target_range[0]; $("target").max = state.spec.target_range[1];
    await formFromContract();
    document.body.dataset.ready = "1";
  } catch (e) {
    $("health").textContent = "service unreachable: " + e;
  }
  draw();
}
start();
