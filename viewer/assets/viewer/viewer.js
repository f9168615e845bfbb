// The flyloop replay page. Everything it draws comes posed from `flyloop view` (see the
// launcher's view module): the page only places meshes, interpolates between stored samples,
// and plots. Scene units are millimetres, world z up, as in the sim.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const stateEl = document.getElementById('flyloop-state');
const report = (obj) => { stateEl.textContent = JSON.stringify(obj); };
window.addEventListener('error', (e) => report({ error: String(e.message || e) }));

const D = JSON.parse(document.getElementById('flyloop-data').textContent);
const M = D.meta;
const F = D.frames;
const W = F.wingbeat;
const N = W.length;
const f_hz = M.frequency_hz;
const nominalStep = M.decimation.row_stride / M.samples_per_wingbeat;
const params = new URLSearchParams(location.hash.slice(1));
const stripMode = params.has('strip');
const BG = new THREE.Color(0xe9eef3);
const SIDES = ['right', 'left'];

// ---------------------------------------------------------------- scene
const sceneEl = document.getElementById('scene');
const renderer = new THREE.WebGLRenderer({
  antialias: true, preserveDrawingBuffer: true, logarithmicDepthBuffer: true,
});
renderer.setPixelRatio(stripMode ? 1 : Math.min(window.devicePixelRatio || 1, 2));
sceneEl.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = BG;
// Fog a few camera distances out, so the floor's far lines fade into the sky instead of
// piling up at the horizon (its range follows the zoom: see render()).
scene.fog = new THREE.Fog(BG, 50, 500);
const sky = new THREE.HemisphereLight(0xffffff, 0x857b6e, 1.7);
sky.position.set(0, 0, 1); // sky above, ground below: world z is up
scene.add(sky);
const sun = new THREE.DirectionalLight(0xffffff, 1.9);
scene.add(sun, sun.target);

const camera = new THREE.PerspectiveCamera(40, 1, 0.02, 50000);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;

// The fly: body frame = this group's frame (x forward, y left, z up).
const fly = new THREE.Group();
scene.add(fly);
const [ax, ay, az] = M.body.semi_axes_mm;
const body = new THREE.Mesh(
  new THREE.SphereGeometry(1, 48, 24),
  new THREE.MeshStandardMaterial({ color: 0xb58540, roughness: 0.55 }),
);
body.scale.set(ax, ay, az);
fly.add(body);
// The head end: a darker head with red eyes, at the front (+x) of the body.
const headR = 0.8 * Math.min(ay, az);
const head = new THREE.Group();
head.position.set(ax * 0.92, 0, 0.15 * az);
head.add(new THREE.Mesh(new THREE.SphereGeometry(headR, 32, 16),
  new THREE.MeshStandardMaterial({ color: 0x7a4d22, roughness: 0.6 })));
for (const s of [1, -1]) {
  const eye = new THREE.Mesh(new THREE.SphereGeometry(0.5 * headR, 24, 12),
    new THREE.MeshStandardMaterial({ color: 0xc4202a, roughness: 0.35 }));
  eye.position.set(0.35 * headR, s * 0.62 * headR, 0.1 * headR);
  head.add(eye);
}
fly.add(head);

// Wings: the planform in the wing frame (x span, y towards the leading edge), posed at the
// hinge by the wing -> body rotation the sim computed.
const outline = M.wing.outline_mm;
const shape = new THREE.Shape(outline.map(([x, y]) => new THREE.Vector2(x, y)));
const wingGeom = new THREE.ShapeGeometry(shape, 24);
const half = Math.floor(outline.length / 2);
const leCurve = new THREE.CatmullRomCurve3(
  outline.slice(0, half).map(([x, y]) => new THREE.Vector3(x, y, 0)));
const wings = SIDES.map((side, i) => {
  const g = new THREE.Group();
  g.position.fromArray(M.wing.hinges_mm[i]);
  const color = i === 0 ? 0x3f7fd0 : 0x3c9f5c;
  g.add(new THREE.Mesh(wingGeom, new THREE.MeshStandardMaterial({
    color, transparent: true, opacity: 0.55, side: THREE.DoubleSide, depthWrite: false,
    roughness: 0.4,
  })));
  g.add(new THREE.LineLoop(new THREE.BufferGeometry().setFromPoints(
    outline.map(([x, y]) => new THREE.Vector3(x, y, 0))),
  new THREE.LineBasicMaterial({ color: 0x22313f })));
  g.add(new THREE.Mesh(new THREE.TubeGeometry(leCurve, 48, 0.022, 6),
    new THREE.MeshStandardMaterial({ color: 0x1b2a38 })));
  const tip = new THREE.Object3D();
  tip.position.set(M.wing.length_mm, 0, 0);
  g.add(tip);
  fly.add(g);
  return { group: g, tip };
});

// Halteres: a stalk from the base to the knob, the knob where the sensors' model puts it.
const halteres = SIDES.map((side, i) => {
  const base = new THREE.Vector3().fromArray(M.halteres.bases_mm[i]);
  const geom = new THREE.BufferGeometry().setFromPoints([base, base.clone()]);
  const stalk = new THREE.Line(geom, new THREE.LineBasicMaterial({ color: 0x4a3a22 }));
  const knob = new THREE.Mesh(new THREE.SphereGeometry(0.075, 16, 8),
    new THREE.MeshStandardMaterial({ color: 0xe0b040, roughness: 0.5 }));
  fly.add(stalk, knob);
  return { base, geom, knob };
});

// Trajectory: the whole path in grey, the path so far in blue.
const path = new THREE.BufferAttribute(new Float32Array(F.pos_mm), 3);
const mkLine = (color) => {
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', path);
  return new THREE.Line(g, new THREE.LineBasicMaterial({ color }));
};
const pathAll = mkLine(0xa7afb8);
const pathPast = mkLine(0x1f5fa8);
scene.add(pathAll, pathPast);

// Ground: a grid under the lowest point of the path, with square cells of a round size.
let lo = [Infinity, Infinity, Infinity];
let hi = [-Infinity, -Infinity, -Infinity];
for (let i = 0; i < N; i++) {
  for (let k = 0; k < 3; k++) {
    lo[k] = Math.min(lo[k], F.pos_mm[3 * i + k]);
    hi[k] = Math.max(hi[k], F.pos_mm[3 * i + k]);
  }
}
const groundZ = lo[2] - 2.5 * M.body.length_mm;
// Wide enough to be seen from near the fly at any height: the floor must reach the horizon
// of a camera looking slightly down from the highest point.
const span = Math.max(hi[0] - lo[0], hi[1] - lo[1]) + 8 * (hi[2] - groundZ) + 40;
let cell = 1;
for (const c of [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000]) {
  cell = c;
  if (span / c <= 120) break;
}
const cells = 2 * Math.ceil(span / cell / 2);
const grid = new THREE.GridHelper(cells * cell, cells, 0x8e99a4, 0xc6cdd4);
grid.rotation.x = Math.PI / 2;
grid.position.set(Math.round((lo[0] + hi[0]) / 2 / cell) * cell,
  Math.round((lo[1] + hi[1]) / 2 / cell) * cell, groundZ);
scene.add(grid);
// The fly's foot point on the ground and a plumb line to it: where it is over the floor.
const foot = new THREE.Mesh(new THREE.CircleGeometry(0.6, 32),
  new THREE.MeshBasicMaterial({ color: 0x55606b, transparent: true, opacity: 0.35 }));
const plumbGeom = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]);
const plumb = new THREE.Line(plumbGeom, new THREE.LineDashedMaterial({
  color: 0x8e99a4, dashSize: 1, gapSize: 1 }));
scene.add(foot, plumb);
const context = [pathAll, pathPast, grid, foot, plumb];

// ---------------------------------------------------------------- replay
const qTmp = new THREE.Quaternion();
const qTmp2 = new THREE.Quaternion();
const quatAt = (arr, i, k) => qTmp.set(arr[4 * i + k + 1], arr[4 * i + k + 2],
  arr[4 * i + k + 3], arr[4 * i + k]);
// `played_s`: animation time credited to playing so far, s (wall time, at most 0.1 s a frame).
const cur = { w: W[0], i: 0, j: 0, s: 0, playing: false, speed: 1 / 250, played_s: 0 };

function locate(w) {
  if (!(w > W[0])) return { i: 0, j: 0, s: 0 };
  if (w >= W[N - 1]) return { i: N - 1, j: N - 1, s: 0 };
  let a = 0;
  let b = N - 1;
  while (b - a > 1) {
    const m = (a + b) >> 1;
    if (W[m] <= w) a = m; else b = m;
  }
  const gap = W[b] - W[a];
  // A gap left by the decimation (skipped wingbeats) is held, not interpolated across.
  if (gap > 1.5 * nominalStep) return { i: a, j: a, s: 0 };
  const s = (w - W[a]) / gap;
  return s < 1e-9 ? { i: a, j: a, s: 0 } : { i: a, j: b, s };
}

const v3 = (arr, i, k = 0) => new THREE.Vector3(arr[3 * i + k], arr[3 * i + k + 1], arr[3 * i + k + 2]);
const lerp3 = (arr, i, j, s, k = 0) => v3(arr, i, k).lerp(v3(arr, j, k), s);
function slerpQ(arr, stride, i, j, s, k) {
  const a = new THREE.Quaternion(arr[stride * i + k + 1], arr[stride * i + k + 2],
    arr[stride * i + k + 3], arr[stride * i + k]);
  if (s === 0) return a;
  const b = new THREE.Quaternion(arr[stride * j + k + 1], arr[stride * j + k + 2],
    arr[stride * j + k + 3], arr[stride * j + k]);
  return a.slerp(b, s);
}

let lastFlyPos = null;
function pose(w) {
  const L = locate(w);
  Object.assign(cur, L, { w: Math.min(Math.max(w, W[0]), W[N - 1]) });
  const { i, j, s } = L;
  const p = lerp3(F.pos_mm, i, j, s);
  fly.position.copy(p);
  fly.quaternion.copy(slerpQ(F.q, 4, i, j, s, 0));
  for (let k = 0; k < 2; k++) {
    wings[k].group.quaternion.copy(slerpQ(F.wing_q, 8, i, j, s, 4 * k));
    const knob = lerp3(F.knob_mm, i, j, s, 3 * k);
    halteres[k].knob.position.copy(knob);
    const pos = halteres[k].geom.attributes.position;
    pos.setXYZ(1, knob.x, knob.y, knob.z);
    pos.needsUpdate = true;
  }
  pathPast.geometry.setDrawRange(0, i + 1);
  foot.position.set(p.x, p.y, groundZ + 0.01);
  const pp = plumbGeom.attributes.position;
  pp.setXYZ(0, p.x, p.y, p.z);
  pp.setXYZ(1, p.x, p.y, groundZ);
  pp.needsUpdate = true;
  plumb.computeLineDistances();
  // The camera follows the fly: target and camera move with it, the view direction stays.
  if (lastFlyPos) {
    const d = p.clone().sub(lastFlyPos);
    camera.position.add(d);
    controls.target.add(d);
  } else {
    controls.target.copy(p);
    camera.position.copy(p).add(new THREE.Vector3(6.5, -8.5, 3.8));
  }
  lastFlyPos = p.clone();
  controls.update();
  sun.position.copy(p).add(new THREE.Vector3(4, -6, 10));
  sun.target.position.copy(p);
}

function nearest() { return cur.s < 0.5 ? cur.i : cur.j; }

function resize(w, h) {
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

function render() {
  const d = camera.position.distanceTo(controls.target);
  scene.fog.near = 6 * d;
  scene.fog.far = 60 * d;
  renderer.render(scene, camera);
}

// The rotation angle from the run's final attitude, deg (the strip's captions).
function offFinalDeg(i) {
  const a = quatAt(F.q, i, 0).clone();
  const b = quatAt(F.q, N - 1, 0);
  return THREE.MathUtils.radToDeg(2 * Math.acos(Math.min(1, Math.abs(a.dot(b)))));
}

// ---------------------------------------------------------------- state, for people and tests
function flyScreenBox() {
  const box = new THREE.Box3().setFromObject(fly);
  const size = renderer.getDrawingBufferSize(new THREE.Vector2());
  let x0 = Infinity; let y0 = Infinity; let x1 = -Infinity; let y1 = -Infinity;
  for (let c = 0; c < 8; c++) {
    const v = new THREE.Vector3(c & 1 ? box.max.x : box.min.x, c & 2 ? box.max.y : box.min.y,
      c & 4 ? box.max.z : box.min.z).project(camera);
    const x = (v.x + 1) / 2 * size.x;
    const y = (1 - v.y) / 2 * size.y;
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  return [x0, y0, x1, y1].map(Math.round);
}

function commandsAt(w) {
  const c = D.commands;
  const out = {};
  let k = -1;
  for (let m = 0; m < c.wingbeat.length && c.wingbeat[m] <= w; m++) k = m;
  for (const name of Object.keys(c.modes)) out[name] = k < 0 ? 0 : c.modes[name][k];
  return out;
}

const round = (x, d = 5) => Math.round(x * 10 ** d) / 10 ** d;
const arr3 = (v) => [round(v.x), round(v.y), round(v.z)];

function state() {
  fly.updateMatrixWorld(true);
  const k = nearest();
  const a = F.angles_rad;
  const e = F.euler_deg;
  return {
    ready: true,
    three_version: M.three_version,
    run: M.run,
    fly: M.fly,
    wingbeat: round(cur.w, 6),
    t_s: round(cur.w / f_hz, 9),
    frame: k,
    frames: N,
    interpolated: cur.s > 0,
    playing: cur.playing,
    speed: cur.speed,
    played_s: round(cur.played_s, 6),
    timeline: {
      start_wingbeat: W[0],
      end_wingbeat: W[N - 1],
      run_wingbeats: M.run_wingbeats,
      duration_s: (W[N - 1] - W[0]) / f_hz,
      slider_min: Number(scrub.min),
      slider_max: Number(scrub.max),
      event_marks: marks.children.length,
    },
    decimation: M.decimation,
    body: {
      pos_mm: arr3(fly.position),
      quaternion_wxyz: [fly.quaternion.w, fly.quaternion.x, fly.quaternion.y, fly.quaternion.z].map((x) => round(x)),
      euler_deg: { pitch: e[3 * k], roll: e[3 * k + 1], yaw: e[3 * k + 2] },
      pitch_from_trim_deg: F.pitch_from_trim_deg[k],
    },
    wings: SIDES.map((side, n) => ({
      side,
      angles_rad: { stroke: a[6 * k + 3 * n], deviation: a[6 * k + 3 * n + 1], pitch: a[6 * k + 3 * n + 2] },
      tip_world_mm: arr3(wings[n].tip.getWorldPosition(new THREE.Vector3())),
      leading_edge_dir_world: arr3(new THREE.Vector3(0, 1, 0)
        .applyQuaternion(wings[n].group.getWorldQuaternion(new THREE.Quaternion()))),
    })),
    halteres: SIDES.map((side, n) => ({
      side, knob_world_mm: arr3(halteres[n].knob.getWorldPosition(new THREE.Vector3())),
    })),
    commands: commandsAt(cur.w),
    fly_screen_box: flyScreenBox(),
    canvas: [renderer.domElement.width, renderer.domElement.height],
  };
}

// Pixel counts of what is drawn: the whole scene, the fly alone, the wings alone (with a
// coarse occupancy map of the wings, to tell two wing poses apart).
function pixelStats() {
  const gl = renderer.getContext();
  const size = renderer.getDrawingBufferSize(new THREE.Vector2());
  const [w, h] = [size.x, size.y];
  const buf = new Uint8Array(w * h * 4);
  const grab = () => { render(); gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, buf); };
  const hidden = [];
  const hide = (objs) => objs.forEach((o) => { if (o.visible) { o.visible = false; hidden.push(o); } });
  hide([fly, ...context]);
  grab();
  const bg = [buf[0], buf[1], buf[2]];
  const isBg = (p) => Math.abs(buf[p] - bg[0]) + Math.abs(buf[p + 1] - bg[1]) + Math.abs(buf[p + 2] - bg[2]) < 24;
  const count = (box) => {
    let n = 0;
    const [x0, y0, x1, y1] = box || [0, 0, w - 1, h - 1];
    for (let y = Math.max(0, y0); y <= Math.min(h - 1, y1); y++) {
      const row = h - 1 - y; // readPixels starts at the bottom row
      for (let x = Math.max(0, x0); x <= Math.min(w - 1, x1); x++) if (!isBg(4 * (row * w + x))) n++;
    }
    return n;
  };
  hidden.forEach((o) => { o.visible = true; });
  hidden.length = 0;
  const box = flyScreenBox();
  grab();
  const inBox = count(box);
  const boxArea = Math.max(0, box[2] - box[0] + 1) * Math.max(0, box[3] - box[1] + 1);
  hide(context);
  grab();
  const flyOnly = count();
  hide([body, head, ...halteres.map((x) => x.knob)]);
  fly.children.forEach((c) => { if (c.isLine) hide([c]); });
  grab();
  const wingOnly = count();
  const gx = 48; const gy = 36;
  let map = '';
  for (let cy = 0; cy < gy; cy++) {
    for (let cx = 0; cx < gx; cx++) {
      const cell = [Math.floor(cx * w / gx), Math.floor(cy * h / gy),
        Math.floor((cx + 1) * w / gx) - 1, Math.floor((cy + 1) * h / gy) - 1];
      map += count(cell) > 0 ? '1' : '0';
    }
  }
  hidden.forEach((o) => { o.visible = true; });
  render();
  return { background: bg, fly_box: box, fly_box_area: boxArea, non_background_in_fly_box: inBox,
    fly_pixels: flyOnly, wing_pixels: wingOnly, wing_map: map, map_size: [gx, gy] };
}

// ---------------------------------------------------------------- interactive page
const scrub = document.getElementById('scrub');
const marks = document.getElementById('marks');
const hud = document.getElementById('hud');
const playBtn = document.getElementById('play');
const speedIn = document.getElementById('speed');
const speedLabel = document.getElementById('speedlabel');
const wbLabel = document.getElementById('wblabel');
scrub.min = W[0];
scrub.max = W[N - 1];
scrub.step = Math.min(0.01, nominalStep);

const range = W[N - 1] - W[0] || 1;
for (const ev of D.events) {
  const m = document.createElement('div');
  m.style.left = `${(100 * (ev.wingbeat - W[0])) / range}%`;
  m.title = `wingbeat ${ev.wingbeat}: ${ev.text}`;
  if (ev.event === 'segment') m.className = 'segment';
  marks.appendChild(m);
}
document.getElementById('events').textContent = D.events.length
  ? D.events.map((ev) => `wingbeat ${ev.wingbeat}: ${ev.event}`).join('\n')
  : 'none in this run (swaps and faults appear here and as marks on the timeline)';
document.getElementById('events').style.whiteSpace = 'pre-line';

const dec = M.decimation;
document.getElementById('about').innerHTML = [
  `<b>${M.run}</b> &middot; fly ${M.fly} &middot; ${f_hz} Hz &middot; ${M.run_wingbeats} wingbeats`,
  `${dec.frames} frames of ${dec.rows} samples: ${dec.samples_per_wingbeat_shown} per wingbeat` +
    (dec.wingbeat_stride > 1 ? `, every ${dec.wingbeat_stride}th wingbeat` : ''),
  'right wing blue, left wing green, leading edges dark; red eyes mark the head; yellow knobs: halteres',
  'drag to orbit, wheel to zoom, right-drag to pan; space: play/pause; arrows: step',
].join('<br>');

// Plots: a cached picture of each series, with the cursor drawn over it.
// Pitch as timeseries.csv's pitch_from_trim_deg (unwrapped: it does not fold at
// nose-vertical as the Euler pitch does), 0 at trim; roll and yaw by flyloop's one definition
// (the attitude afferents' Euler angles, kept through nose-vertical, yaw continuous).
const PLOTS = [
  { id: 'plot-pitch', series: (n) => F.pitch_from_trim_deg[n], ref: 0 },
  { id: 'plot-roll', series: (n) => F.euler_deg[3 * n + 1] },
  { id: 'plot-yaw', series: (n) => F.euler_deg[3 * n + 2] },
];
const CMD_COLORS = ['#1f5fa8', '#c4202a', '#2f8f46', '#8a4fc9', '#c77a12', '#3a9aa8', '#6b6b6b', '#b03a7a', '#4c6b1f'];
function setupPlot(canvas, series, opts) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(200, canvas.clientWidth) * dpr;
  const h = Math.max(80, canvas.clientHeight) * dpr;
  canvas.width = w; canvas.height = h;
  let ymin = Infinity; let ymax = -Infinity;
  for (const s of series) for (const y of s.y) if (Number.isFinite(y)) { ymin = Math.min(ymin, y); ymax = Math.max(ymax, y); }
  if (opts.ref !== undefined) { ymin = Math.min(ymin, opts.ref); ymax = Math.max(ymax, opts.ref); }
  if (!Number.isFinite(ymin)) { ymin = -1; ymax = 1; }
  if (ymax - ymin < 1e-9) { ymin -= 1; ymax += 1; }
  const pad = 0.08 * (ymax - ymin);
  ymin -= pad; ymax += pad;
  const L = 40 * dpr; const R = 6 * dpr; const T = 5 * dpr; const B = 14 * dpr;
  const X = (x) => L + ((x - W[0]) / range) * (w - L - R);
  const Y = (y) => T + (1 - (y - ymin) / (ymax - ymin)) * (h - T - B);
  const cache = document.createElement('canvas');
  cache.width = w; cache.height = h;
  const g = cache.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, w, h);
  g.strokeStyle = '#d5dbe1'; g.lineWidth = dpr;
  g.strokeRect(L, T, w - L - R, h - T - B);
  g.fillStyle = '#5b6875'; g.font = `${10 * dpr}px sans-serif`;
  g.textAlign = 'right';
  g.fillText(ymax.toPrecision(3), L - 3 * dpr, T + 9 * dpr);
  g.fillText(ymin.toPrecision(3), L - 3 * dpr, h - B);
  g.textAlign = 'left'; g.fillText(`${W[0]}`, L, h - 2 * dpr);
  g.textAlign = 'right'; g.fillText(`${W[N - 1]} wingbeats`, w - R, h - 2 * dpr);
  for (const ev of D.events) {
    g.strokeStyle = ev.event === 'segment' ? '#7a4fc9' : '#d1343a';
    g.beginPath(); g.moveTo(X(ev.wingbeat), T); g.lineTo(X(ev.wingbeat), h - B); g.stroke();
  }
  if (opts.ref !== undefined) {
    g.setLineDash([4 * dpr, 3 * dpr]); g.strokeStyle = '#8e99a4';
    g.beginPath(); g.moveTo(L, Y(opts.ref)); g.lineTo(w - R, Y(opts.ref)); g.stroke();
    g.setLineDash([]);
  }
  for (const s of series) {
    g.strokeStyle = s.color; g.lineWidth = 1.3 * dpr; g.beginPath();
    let prevY = null;
    for (let n = 0; n < s.x.length; n++) {
      const x = X(s.x[n]); const y = Y(s.y[n]);
      if (n === 0) g.moveTo(x, y);
      else if (s.step) { g.lineTo(x, prevY); g.lineTo(x, y); } else g.lineTo(x, y);
      prevY = y;
    }
    g.stroke();
  }
  const ctx = canvas.getContext('2d');
  canvas.onclick = (ev) => {
    const r = canvas.getBoundingClientRect();
    const x = ((ev.clientX - r.left) * dpr - L) / (w - L - R);
    seek(W[0] + Math.min(1, Math.max(0, x)) * range);
  };
  return (wb, values) => {
    ctx.drawImage(cache, 0, 0);
    ctx.strokeStyle = '#1d2733'; ctx.lineWidth = dpr;
    ctx.beginPath(); ctx.moveTo(X(wb), T); ctx.lineTo(X(wb), h - B); ctx.stroke();
    values.forEach((v, n) => {
      if (!Number.isFinite(v)) return;
      ctx.fillStyle = series[n].color;
      ctx.beginPath(); ctx.arc(X(wb), Y(v), 3 * dpr, 0, 2 * Math.PI); ctx.fill();
    });
  };
}
let plotDrawers = [];
function setupPlots() {
  plotDrawers = PLOTS.map((p) => {
    const y = W.map((_, n) => p.series(n));
    const draw = setupPlot(document.getElementById(p.id), [{ x: W, y, color: '#1f5fa8' }], p);
    return () => draw(cur.w, [p.series(nearest())]);
  });
  const names = Object.keys(D.commands.modes);
  const cmdSeries = names.map((name, n) => ({
    x: D.commands.wingbeat, y: D.commands.modes[name], color: CMD_COLORS[n % CMD_COLORS.length], step: true,
  }));
  const drawCmd = setupPlot(document.getElementById('plot-cmd'), cmdSeries, {});
  const cmdValues = document.getElementById('cmdvalues');
  plotDrawers.push(() => {
    const now = commandsAt(cur.w);
    drawCmd(cur.w, names.map((n) => now[n]));
    cmdValues.innerHTML = names.length
      ? names.map((n, k) => `<span style="color:${cmdSeries[k].color}">&#9632;</span> ${n} ${now[n].toPrecision(4)}`).join('<br>')
      : 'no commands (open loop)';
  });
}

function updateUi() {
  const k = nearest();
  const e = F.euler_deg;
  const a = F.angles_rad;
  const deg = (x) => (x * 180 / Math.PI).toFixed(1);
  hud.innerHTML = `<b>wingbeat ${cur.w.toFixed(3)}</b> &middot; t = ${(1e3 * cur.w / f_hz).toFixed(2)} ms`
    + ` &middot; pitch from trim ${F.pitch_from_trim_deg[k].toFixed(1)}&deg; roll ${e[3 * k + 1].toFixed(1)}&deg; yaw ${e[3 * k + 2].toFixed(1)}&deg;<br>`
    + `right wing: stroke ${deg(a[6 * k])}&deg; deviation ${deg(a[6 * k + 1])}&deg; pitch ${deg(a[6 * k + 2])}&deg;`
    + ` &middot; frame ${k + 1}/${N}${cur.s > 0 ? ' (interpolated)' : ''}`;
  scrub.value = cur.w;
  wbLabel.textContent = `${cur.w.toFixed(2)} / ${W[N - 1]}`;
  playBtn.textContent = cur.playing ? 'pause' : 'play';
  const inv = 1 / cur.speed;
  speedLabel.textContent = inv < 1.05 ? 'real time' : `1/${inv < 20 ? inv.toFixed(1) : Math.round(inv)} of real time`;
  plotDrawers.forEach((d) => d());
}

let dirty = true;
function seek(w) {
  pose(Number(w));
  dirty = true;
}
function setSpeed(factor) {
  cur.speed = Math.min(1, Math.max(1e-3, Number(factor)));
  speedIn.value = Math.log10(cur.speed);
  dirty = true;
}
let lastT = null;
function tick(t) {
  if (cur.playing && lastT !== null) {
    // At most a tenth of a second per frame, so a tab that was in the background does not jump.
    const dt = Math.min(0.1, (t - lastT) / 1000);
    cur.played_s += dt;
    let w = cur.w + dt * cur.speed * f_hz;
    if (w >= W[N - 1]) { w = W[N - 1]; cur.playing = false; }
    seek(w);
  }
  lastT = t;
  if (dirty) { render(); updateUi(); dirty = false; }
  requestAnimationFrame(tick);
}

function startInteractive() {
  const fit = () => resize(sceneEl.clientWidth || 800, sceneEl.clientHeight || 600);
  // Redrawn at once, not on the next animation frame: a headless browser taking a
  // screenshot may never run one.
  new ResizeObserver(() => { fit(); setupPlots(); render(); updateUi(); dirty = false; }).observe(sceneEl);
  fit();
  setupPlots();
  controls.addEventListener('change', () => { dirty = true; });
  playBtn.onclick = () => {
    if (!cur.playing && cur.w >= W[N - 1]) seek(W[0]);
    cur.playing = !cur.playing; dirty = true;
  };
  document.getElementById('prev').onclick = () => seek(cur.w - 1);
  document.getElementById('next').onclick = () => seek(cur.w + 1);
  scrub.oninput = () => { cur.playing = false; seek(scrub.value); };
  speedIn.oninput = () => setSpeed(Math.pow(10, Number(speedIn.value)));
  window.addEventListener('keydown', (ev) => {
    if (ev.key === ' ') { playBtn.onclick(); ev.preventDefault(); }
    if (ev.key === 'ArrowRight') seek(cur.w + (ev.shiftKey ? nominalStep : 1));
    if (ev.key === 'ArrowLeft') seek(cur.w - (ev.shiftKey ? nominalStep : 1));
  });
  seek(W[0]);
  requestAnimationFrame(tick);
}

// The frame strip: one tile per wingbeat, the same view in each (from the fly's right, world
// -y, a little ahead and above), following the fly.
function startStrip(list) {
  document.body.classList.add('strip');
  const [tw, th] = (params.get('tile') || '320x270').split('x').map(Number);
  resize(tw, th);
  const strip = document.getElementById('strip');
  for (const w of list) {
    lastFlyPos = null;
    pose(w);
    const p = fly.position;
    controls.target.copy(p);
    camera.position.copy(p).add(new THREE.Vector3(2.6, -7.6, 2.4));
    controls.update();
    render();
    const fig = document.createElement('figure');
    const c = document.createElement('canvas');
    c.width = tw; c.height = th;
    c.getContext('2d').drawImage(renderer.domElement, 0, 0, tw, th);
    const cap = document.createElement('figcaption');
    cap.textContent = `wingbeat ${cur.w.toFixed(2)} (${(1e3 * cur.w / f_hz).toFixed(0)} ms): `
      + `${offFinalDeg(nearest()).toFixed(0)}\u00b0 off final attitude`;
    fig.append(c, cap);
    strip.appendChild(fig);
  }
  renderer.domElement.remove();
  report({ ready: true, strip: list, tile: [tw, th] });
}

window.flyloop = {
  seek: (w) => { seek(w); render(); updateUi(); return state(); },
  play: () => { cur.playing = true; dirty = true; },
  pause: () => { cur.playing = false; dirty = true; },
  setSpeed,
  state,
  pixelStats,
};

const nums = (s) => s.split(',').map(Number).filter(Number.isFinite);
if (stripMode) {
  startStrip(nums(params.get('strip')));
} else {
  startInteractive();
  if (params.has('speed')) setSpeed(Number(params.get('speed')));
  if (params.has('seek')) {
    window.flyloop.seek(Number(params.get('seek')));
    report(state());
  }
  if (params.has('play')) {
    // `#play=MS`: play from the start (or from `seek`), and write the state again MS
    // milliseconds later (0: never).
    window.flyloop.play();
    const ms = Number(params.get('play'));
    if (ms > 0) setTimeout(() => report(state()), ms);
  } else if (params.has('seek')) {
    // shown, state written above
  } else if (params.has('test')) {
    const out = nums(params.get('test')).map((w) => {
      window.flyloop.seek(w);
      return { state: state(), pixels: pixelStats() };
    });
    report({ ready: true, steps: out });
  }
}
