// The operator HMI: a WebSocket to the server (telemetry in, commands out), a
// three.js view of the platform and uPlot plots, redrawn once per animation
// frame with every sample received since the last one.
import * as THREE from 'three';
import { OrbitControls } from 'three';

const WINDOW_S = 10;             // seconds of history in the plots
// telemetry older than this (no message, or the board's time not advancing) is
// stale: a frozen board must not look live, and only E-stop stays enabled
const STALE_MS = 250;
const WATCHDOG_MS = 20;          // the staleness check's period (detected within STALE_MS + this)
// a slider this close to home (mm, deg) snaps to home and sends it exactly
const DETENT = [1.0, 1.0, 1.0, 0.5, 0.5, 0.5];
const THIN_S = 0.0199;           // s between the history's points (50 Hz)
const AXES = ['x', 'y', 'z', 'φ', 'θ', 'ψ'];
const LEG_COLOURS = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b'];
const $ = (id) => document.getElementById(id);

const hmi = window.hmi = {
  info: null, last: null, connected: false, frames: 0, plotUpdates: 0,
  drawnPose: null, latencies: [], arrivalLatencies: [], frameMs: [], arrivals: [], replies: [],
  states: [],
  // staleness: arrival (performance.now() ms) of the last telemetry whose board
  // period differs from its predecessor's; each change of the verdict logged
  lastAdvance: null, lastPeriod: null, stale: true, staleLog: [],
  stats() {
    const now = performance.now();
    const recent = this.arrivals.filter((a) => now - a < 1000);
    const q = (xs, p) => { const s = [...xs].sort((a, b) => a - b); return s.length ? s[Math.floor(s.length * p)] : null; };
    return { rate_hz: recent.length, latency_median_ms: q(this.latencies, 0.5),
             latency_p95_ms: q(this.latencies, 0.95), samples: this.latencies.length,
             arrival_median_ms: q(this.arrivalLatencies, 0.5), frame_median_ms: q(this.frameMs, 0.5),
             frames: this.frames, plotUpdates: this.plotUpdates };
  },
};

// ---- messages -------------------------------------------------------------
function note(text) {
  const div = $('messages');
  const line = document.createElement('div');
  line.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  div.prepend(line);
  while (div.childNodes.length > 100) div.removeChild(div.lastChild);
}

// ---- the socket -----------------------------------------------------------
let ws = null;
let pending = [];                // telemetry received since the last frame
let nextId = 1;

function connect() {
  if (ws && ws.readyState <= 1) return;
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { hmi.connected = true; $('connect').textContent = 'connected'; note('connected'); };
  ws.onclose = () => {
    hmi.connected = false; $('connect').textContent = 'connect';
    watchdog();
    $('source').textContent = 'not connected'; note('disconnected');
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === 'telemetry') {
      hmi.arrivals.push(performance.now());
      if (hmi.arrivals.length > 400) hmi.arrivals.splice(0, hmi.arrivals.length - 400);
      hmi.arrivalLatencies.push(performance.timeOrigin + performance.now() - msg.ts);
      if (hmi.arrivalLatencies.length > 1000) hmi.arrivalLatencies.splice(0, hmi.arrivalLatencies.length - 1000);
      if (msg.period !== hmi.lastPeriod) { hmi.lastAdvance = performance.now(); hmi.lastPeriod = msg.period; }
      pending.push(msg);
      watchdog();
    } else if (msg.type === 'info') {
      setup(msg);
    } else if (msg.type === 'reply') {
      hmi.replies.push(msg);
      note(`${msg.command}: ${msg.ok ? 'ok' : 'refused'}${msg.reason ? ' – ' + msg.reason : ''}`);
    }
  };
}

function send(cmd) {
  if (!ws || ws.readyState !== 1) { note('not connected'); return null; }
  if (hmi.stale && cmd.type !== 'estop') { note(`${cmd.type}: refused, the telemetry is stale`); return null; }
  cmd.id = nextId++;
  ws.send(JSON.stringify(cmd));
  return cmd.id;
}
hmi.send = send;

function estop() { send({ type: 'estop' }); hmi.estopAt = performance.now(); }

// ---- staleness ----------------------------------------------------------------
function watchdog() {
  const now = performance.now();
  const age = hmi.lastAdvance === null ? Infinity : now - hmi.lastAdvance;
  const stale = !hmi.connected || age > STALE_MS;
  const banner = $('stale-banner');
  if (stale) {
    banner.textContent = `STALE: ${!hmi.connected ? 'not connected' : age === Infinity ? 'no telemetry yet'
      : `no new telemetry for ${(age / 1000).toFixed(1)} s`} – commands disabled except E-STOP`;
  }
  if (stale === hmi.stale) return;
  hmi.stale = stale;
  banner.classList.toggle('live', !stale);
  $('state-banner').classList.toggle('stale', stale);
  for (const el of document.querySelectorAll('.cmd')) el.disabled = stale;
  if (stale) askReset(false);
  hmi.staleLog.push({ stale, at: now, lastAdvance: hmi.lastAdvance });
  if (hmi.staleLog.length > 100) hmi.staleLog.shift();
}

// ---- the 3D view -----------------------------------------------------------
const view = { };

function hexShape(points) {
  const c = points.reduce((a, p) => [a[0] + p[0] / points.length, a[1] + p[1] / points.length], [0, 0]);
  return [...points].sort((a, b) => Math.atan2(a[1] - c[1], a[0] - c[0]) - Math.atan2(b[1] - c[1], b[0] - c[0]));
}

function plateMesh(points, material) {
  const shape = new THREE.Shape(hexShape(points).map((p) => new THREE.Vector2(p[0], p[1])));
  const geo = new THREE.ExtrudeGeometry(shape, { depth: 0.008, bevelEnabled: false });
  return new THREE.Mesh(geo, material);
}

function setup3d(info) {
  const el = $('view3d');
  if (view.renderer) { el.removeChild(view.renderer.domElement); }
  // no MSAA: with software WebGL (no GPU) it made each frame ~3x dearer and the
  // telemetry wait behind it (median latency 44 -> 15 ms here)
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(el.clientWidth, el.clientHeight);
  renderer.setClearColor(0xffffff);
  el.appendChild(renderer.domElement);
  renderer.domElement.id = 'canvas3d';
  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(40, el.clientWidth / el.clientHeight, 0.01, 10);
  camera.up.set(0, 0, 1);
  camera.position.set(0.75, -0.85, 0.65);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(0, 0, 0.18);
  controls.update();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x888888, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(1, -1, 2);
  scene.add(sun);
  const grid = new THREE.GridHelper(0.8, 16, 0xbbbbbb, 0xdddddd);
  grid.rotation.x = Math.PI / 2;
  scene.add(grid);
  scene.add(new THREE.AxesHelper(0.1));
  const base = plateMesh(info.base_joints, new THREE.MeshStandardMaterial({ color: 0x607d8b }));
  base.position.z = -0.008;
  scene.add(base);
  const platform = plateMesh(info.platform_joints, new THREE.MeshStandardMaterial({ color: 0x43a047 }));
  scene.add(platform);
  const ghost = plateMesh(info.platform_joints, new THREE.MeshBasicMaterial(
    { color: 0x9e9e9e, transparent: true, opacity: 0.35, depthWrite: false }));
  scene.add(ghost);
  const legs = info.base_joints.map(() => {
    const m = new THREE.Mesh(new THREE.CylinderGeometry(0.006, 0.006, 1, 12),
                             new THREE.MeshStandardMaterial({ color: 0x888888 }));
    scene.add(m);
    return m;
  });
  Object.assign(view, { renderer, scene, camera, controls, platform, ghost, legs });
}

const Y = new THREE.Vector3(0, 1, 0);
function placePose(obj, q) {
  obj.position.set(q[0], q[1], q[2]);
  obj.rotation.set(q[3], q[4], q[5], 'ZYX');       // R = Rz(psi) Ry(theta) Rx(phi)
  obj.updateMatrixWorld();
}

function forceColour(value, lo, hi) {
  const s = Math.min(1, Math.max(0, (value - lo) / Math.max(hi - lo, 1e-9)));
  return new THREE.Color().setHSL(0.66 * (1 - s), 0.85, 0.45);   // blue (low) .. red (high)
}

// the reference is drawn only when there is one: not in FAULT, where the board
// reports an all-zero reference (a ghost on the base, a meaningless e_t)
function hasReference(m) {
  return m.state !== 'FAULT' && m.q_des.some((v) => v !== 0);
}

function draw3d(msg, range) {
  if (!view.renderer) return;
  placePose(view.platform, msg.q_hat);
  view.ghost.visible = hmi.referenceShown = hasReference(msg);
  if (view.ghost.visible) placePose(view.ghost, msg.q_des);
  const info = hmi.info;
  const duty = msg.duty;
  for (let i = 0; i < 6; i++) {
    const b = new THREE.Vector3(...info.base_joints[i]);
    const p = new THREE.Vector3(...info.platform_joints[i]).applyMatrix4(view.platform.matrixWorld);
    const d = new THREE.Vector3().subVectors(p, b);
    const leg = view.legs[i];
    leg.position.copy(b).addScaledVector(d, 0.5);
    leg.scale.set(1, d.length(), 1);
    leg.quaternion.setFromUnitVectors(Y, d.clone().normalize());
    leg.material.color.copy(duty ? forceColour(duty[i], -1, 1) : forceColour(msg.F[i], range[0], range[1]));
  }
  view.controls.update();
  view.renderer.render(view.scene, view.camera);
  hmi.drawnPose = msg.q_hat.slice();
}

// ---- plots ---------------------------------------------------------------
const plots = {};
hmi.plots = plots;
let buf = null;

function series(labels, colours, dashed = []) {
  // references: the measured series' colour, half transparent (a dashed stroke
  // costs several times a plain one in a software-rendered canvas)
  return [{}, ...labels.map((l, i) => ({ label: l, width: 1,
                                         stroke: dashed.includes(i) ? `${colours[i]}80` : colours[i] }))];
}

// a plot fills its box (a quarter of the column, whatever the window): uPlot's
// height is its canvas', the title and legend come on top of it
function plotSize(el, plot = null) {
  const part = (sel) => (plot ? plot.root.querySelector(sel)?.offsetHeight || 0 : 28);
  const extra = part('.u-title') + part('.u-legend');
  return { width: Math.max(200, el.clientWidth - 2), height: Math.max(50, el.clientHeight - extra - 2) };
}
function fitPlots() {
  for (const [k, p] of Object.entries(plots)) p.setSize(plotSize($(`plot-${k}`), p));
}

function makePlot(id, title, labels, colours, dashed, yLabel, log = false) {
  const el = $(id);
  const opts = { title, ...plotSize(el),
                 scales: { x: { time: false }, y: log ? { distr: 3 } : {} },
                 axes: [{ label: 't [s]', size: 30 }, { label: yLabel, size: 50 }],
                 legend: { live: false }, cursor: { show: false },
                 series: series(labels, colours, dashed) };
  return new uPlot(opts, [[], ...labels.map(() => [])], el);
}

function setupPlots() {
  for (const k of Object.keys(plots)) { plots[k].destroy(); delete plots[k]; }
  const c3 = ['#1f77b4', '#ff7f0e', '#2ca02c'];
  plots.pos = makePlot('plot-pos', 'position vs reference', ['x', 'y', 'z − z_home', 'x ref', 'y ref', 'z ref'],
                       [...c3, ...c3], [3, 4, 5], 'mm');
  plots.ang = makePlot('plot-ang', 'attitude vs reference', ['φ', 'θ', 'ψ', 'φ ref', 'θ ref', 'ψ ref'],
                       [...c3, ...c3], [3, 4, 5], 'deg');
  plots.err = makePlot('plot-err', 'errors', ['e_t', 'e_l'], ['#d32f2f', '#1976d2'], [], 'norm', true);
  plots.force = makePlot('plot-force', 'leg forces', ['1', '2', '3', '4', '5', '6'], LEG_COLOURS, [], 'N');
  fitPlots();
  requestAnimationFrame(fitPlots);              // again once the legends are laid out
  buf = { t: [], pos: [[], [], [], [], [], []], ang: [[], [], [], [], [], []], err: [[], []],
          force: [[], [], [], [], [], []] };
}

// the plots' time: the source's t, shifted so that it goes on past a board's
// RESET (its t restarts at 0) instead of jumping back
const clock = { offset: 0, lastRaw: null, last: null };
function sessionTime(m) {
  if (clock.lastRaw !== null && m.t < clock.lastRaw) clock.offset = clock.last + hmi.info.sample_time - m.t;
  clock.lastRaw = m.t;
  clock.last = m.t + clock.offset;
  return clock.last;
}
hmi.plotTimes = () => (buf ? buf.t.slice() : []);

function pushSample(m) {
  // the history at most every THIN_S: a sample that follows its predecessor by
  // less replaces it (the newest sample is always drawn; older ones thin out)
  const n = buf.t.length;
  if (n >= 2 && buf.t[n - 1] - buf.t[n - 2] < THIN_S) {
    buf.t.pop();
    for (const key of ['pos', 'ang', 'err', 'force']) for (const a of buf[key]) a.pop();
  }
  buf.t.push(sessionTime(m));
  const ref = hasReference(m);
  for (let i = 0; i < 3; i++) {
    const off = i === 2 ? hmi.info.home[2] : 0;      // z about the home height
    buf.pos[i].push((m.q_hat[i] - off) * 1e3); buf.pos[i + 3].push(ref ? (m.q_des[i] - off) * 1e3 : null);
    buf.ang[i].push(m.q_hat[i + 3] * 180 / Math.PI); buf.ang[i + 3].push(ref ? m.q_des[i + 3] * 180 / Math.PI : null);
  }
  buf.err[0].push(m.e_t === null || !ref ? null : Math.max(m.e_t, 1e-6));
  buf.err[1].push(m.e_l === null ? null : Math.max(m.e_l, 1e-6));
  const f = m.duty || m.F;
  for (let i = 0; i < 6; i++) buf.force[i].push(f[i]);
}

function trim() {
  const t0 = buf.t[buf.t.length - 1] - WINDOW_S;
  let n = 0;
  while (n < buf.t.length && buf.t[n] < t0) n++;
  if (n === 0) return;
  buf.t.splice(0, n);
  for (const key of ['pos', 'ang', 'err', 'force']) for (const a of buf[key]) a.splice(0, n);
}

function forceRange() {
  let lo = Infinity, hi = -Infinity;
  for (const a of buf.force) for (const v of a) { if (v < lo) lo = v; if (v > hi) hi = v; }
  if (!isFinite(lo)) return [0, 1];
  if (hi - lo < 0.2) { const c = 0.5 * (lo + hi); lo = c - 0.1; hi = c + 0.1; }
  return [lo, hi];
}

// ---- status ----------------------------------------------------------------
function showStatus(m) {
  const st = $('state-banner');
  st.textContent = `supervisor: ${m.state}${m.fault ? ` – fault: ${m.fault}` : ''}`;
  st.className = `banner state-${m.state}${hmi.stale ? ' stale' : ''}`;
  hmi.shownState = m.state;
  $('st-fault').textContent = m.fault || 'none';
  $('st-status').textContent = m.status;
  $('st-misses').textContent = m.misses;
  $('st-link').textContent = `${m.link.kind}, quality ${(100 * m.link.quality).toFixed(0)} %`
    + (m.link.rtt_ms != null ? `, rtt ${m.link.rtt_ms.toFixed(1)} ms` : '');
  $('st-loss').textContent = `${(100 * m.link.loss).toFixed(1)} %`;
  const s = hmi.stats();
  $('st-rate').textContent = `${s.rate_hz} Hz`;
  $('st-latency').textContent = s.latency_median_ms == null ? '–' : `${s.latency_median_ms.toFixed(1)} ms`;
  $('st-t').textContent = `${m.t.toFixed(2)} s`;
  const e_t = hasReference(m) ? m.e_t : null;
  $('st-err').textContent = `${e_t == null ? '–' : e_t.toFixed(4)} / ${m.e_l == null ? '–' : m.e_l.toFixed(4)}`;
}

// ---- the frame loop ------------------------------------------------------
function frame() {
  requestAnimationFrame(frame);
  watchdog();
  if (!pending.length || !buf) return;
  const started = performance.now();
  const batch = pending;
  pending = [];
  for (const m of batch) {
    pushSample(m);
    if (hmi.last && hmi.last.state !== m.state) hmi.states.push({ state: m.state, at: performance.now(), t: m.t });
    hmi.last = m;
  }
  trim();
  const range = forceRange();
  const last = batch[batch.length - 1];
  draw3d(last, range);
  plots.pos.setData([buf.t, ...buf.pos]);
  plots.ang.setData([buf.t, ...buf.ang]);
  plots.err.setData([buf.t, ...buf.err]);
  plots.force.setData([buf.t, ...buf.force]);
  hmi.plotUpdates++;
  showStatus(last);
  $('legend3d').textContent = last.duty ? 'legs: duty, blue −1 … red +1'
    : `legs: force, blue ${range[0].toFixed(2)} N … red ${range[1].toFixed(2)} N`
      + (hasReference(last) ? '; grey ghost: desired pose' : '; no reference');
  // uPlot draws in a microtask queued by setData: this one runs after it (FIFO), so
  // "drawn" is when the plots and the 3D view of this frame have been drawn
  queueMicrotask(() => {
    const drawnAt = performance.timeOrigin + performance.now();
    for (const m of batch) hmi.latencies.push(drawnAt - m.ts);
    if (hmi.latencies.length > 1000) hmi.latencies.splice(0, hmi.latencies.length - 1000);
    hmi.frameMs.push(drawnAt - performance.timeOrigin - started);
    if (hmi.frameMs.length > 200) hmi.frameMs.splice(0, hmi.frameMs.length - 200);
    hmi.frames++;
  });
}

// ---- controls -------------------------------------------------------------
function setupControls(info) {
  const box = $('sliders');
  box.innerHTML = '';
  for (let i = 0; i < 6; i++) {
    const scale = i < 3 ? 1e3 : 180 / Math.PI;
    const unit = i < 3 ? 'mm' : 'deg';
    // the step grid anchored at home (home is a slider position), inside the workspace
    const step = i < 3 ? 0.5 : 0.1;
    const home = info.home[i] * scale;
    const [lo, hi] = info.workspace[i].map((v) => v * scale);
    const min = home - Math.floor((home - lo) / step + 1e-9) * step;
    const max = home + Math.floor((hi - home) / step + 1e-9) * step;
    const row = document.createElement('div');
    row.className = 'slider';
    row.innerHTML = `<label for="pose-${i}">${AXES[i]}</label>
      <input type="range" class="cmd" id="pose-${i}" min="${min}" max="${max}" step="${step}" value="${home}">
      <span id="pose-${i}-value"></span>
      <div class="lim"><span>${lo.toFixed(1)}</span><span>${unit}</span><span>${hi.toFixed(1)}</span></div>`;
    box.appendChild(row);
    const input = row.querySelector('input');
    const show = () => {
      const atHome = Math.abs(+input.value - home) <= DETENT[i];
      if (atHome) input.value = home;                       // the detent
      const label = row.querySelector(`#pose-${i}-value`);
      label.textContent = `${(+input.value).toFixed(1)} ${unit}`;
      label.className = atHome ? 'at-home' : '';
      label.title = atHome ? 'home (the detent: sent exactly)' : '';
    };
    input.addEventListener('input', show);
    show();
  }
  const sel = $('scenario');
  sel.innerHTML = '';
  for (const name of [...info.scenarios, 'uploaded']) {
    const o = document.createElement('option');
    o.value = o.textContent = name;
    sel.appendChild(o);
  }
}

// the sliders' pose (SI); an axis in its home detent is exactly home
function sliderPose() {
  return [0, 1, 2, 3, 4, 5].map((i) => {
    const scale = i < 3 ? 1e3 : 180 / Math.PI;
    const v = +$(`pose-${i}`).value;
    return Math.abs(v - hmi.info.home[i] * scale) <= DETENT[i] ? hmi.info.home[i] : v / scale;
  });
}
hmi.sliderPose = sliderPose;
hmi.setSliders = (q) => {
  q.forEach((v, i) => {
    const el = $(`pose-${i}`);
    el.value = v * (i < 3 ? 1e3 : 180 / Math.PI);
    el.dispatchEvent(new Event('input'));
  });
};

function setup(info) {
  hmi.info = info;
  $('source').textContent = info.source;
  setup3d(info);
  setupPlots();
  setupControls(info);
  for (const el of document.querySelectorAll('.cmd')) el.disabled = hmi.stale;
}

// reset leaves FAULT: asked, then confirmed on the page (away from E-STOP)
let resetTimer = null;
function askReset(show) {
  $('reset-ask').hidden = !show;
  clearTimeout(resetTimer);
  if (show) resetTimer = setTimeout(() => askReset(false), 8000);
}

window.addEventListener('resize', () => {
  fitPlots();
  if (view.renderer) {
    const el = $('view3d');
    view.renderer.setSize(el.clientWidth, el.clientHeight);
    view.camera.aspect = el.clientWidth / el.clientHeight;
    view.camera.updateProjectionMatrix();
  }
});

$('connect').addEventListener('click', connect);
$('estop').addEventListener('click', estop);
$('reset').addEventListener('click', () => askReset(true));
$('reset-cancel').addEventListener('click', () => askReset(false));
$('reset-confirm').addEventListener('click', () => { askReset(false); send({ type: 'reset' }); });
$('home').addEventListener('click', () => { send({ type: 'home' }); if (hmi.info) hmi.setSliders(hmi.info.home); });
$('send-pose').addEventListener('click', () => send({ type: 'pose', q: sliderPose() }));
$('start').addEventListener('click', () => send({ type: 'scenario', name: $('scenario').value }));
$('stop').addEventListener('click', () => send({ type: 'stop' }));
$('upload').addEventListener('click', async () => {
  const file = $('csv').files[0];
  if (!file) { note('choose a CSV file first'); return; }
  const lim = hmi.info.upload_limits;
  if (file.size > lim.bytes) {
    note(`upload: ${file.name} has ${file.size} bytes; at most ${lim.bytes} (${lim.rows} rows, ${lim.span_s} s)`);
    return;
  }
  send({ type: 'upload', name: file.name, csv: await file.text() });
});
window.addEventListener('keydown', (ev) => {
  if (ev.key === 'Escape' || (ev.key === ' ' && ev.target.tagName !== 'INPUT' && ev.target.tagName !== 'SELECT')) {
    ev.preventDefault();
    estop();
  }
});

connect();
setInterval(watchdog, WATCHDOG_MS);
requestAnimationFrame(frame);
