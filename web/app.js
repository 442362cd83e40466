// hoigpt serve's page: dataset browser, text -> HOI, and up to two synchronised 3D views of the
// server's animated .glb files (three.js from /vendor, served from `make setup`'s assets).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const state = { views: [], playing: true, time: 0, duration: 0, fps: 20, frames: 0, offset: 0, limit: 20 };

async function api(path, body) {
  const r = await fetch(path, body ? { method: 'POST', headers: { 'Content-Type': 'application/json' },
                                       body: JSON.stringify(body) } : {});
  const j = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  if (!r.ok) throw new Error(j.error || `HTTP ${r.status}`);
  return j;
}

function showError(where, e) { $(where).textContent = e.message || String(e); }

// One 3D view: a floor, lights, orbit controls, and the loaded sequence's animation mixer.
function makeView(label) {
  const el = document.createElement('div');
  el.className = 'view';
  const tag = document.createElement('div');
  tag.className = 'label';
  tag.textContent = label;
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setClearColor(0xeeeeee);
  el.appendChild(renderer.domElement);
  el.appendChild(tag);
  $('views').appendChild(el);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(1, 2, 1);
  scene.add(sun);
  const grid = new THREE.GridHelper(2, 20, 0x999999, 0xcccccc);
  scene.add(grid);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 20);
  camera.position.set(0.6, 0.6, 0.9);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(0, 0.1, 0);
  controls.update();
  return { el, tag, renderer, scene, camera, controls, mixer: null, root: null };
}

function resize(v) {
  const w = v.el.clientWidth, h = v.el.clientHeight;
  if (w === 0 || h === 0) return;
  v.renderer.setSize(w, h, false);
  v.camera.aspect = w / h;
  v.camera.updateProjectionMatrix();
}

async function openGlb(url, label, info, pair) {
  if (!pair) {
    for (const v of state.views) v.el.remove();
    state.views = [];
  } else if (state.views.length === 2) {
    state.views.shift().el.remove();
  }
  const v = makeView(label);
  state.views.push(v);
  $('views').className = state.views.length === 2 ? 'two' : '';
  const gltf = await new GLTFLoader().loadAsync(url);
  v.root = gltf.scene;
  v.scene.add(v.root);
  v.mixer = new THREE.AnimationMixer(v.root);
  const clip = gltf.animations[0];
  if (clip) v.mixer.clipAction(clip).play();
  // Frame the whole motion: the objects' boxes at eight times (the hands' morph targets are in
  // their geometry's box already).
  const box = new THREE.Box3();
  for (let k = 0; k < 8; ++k) {
    v.mixer.setTime(clip ? (clip.duration * k) / 7 : 0);
    v.root.updateMatrixWorld(true);
    box.expandByObject(v.root);
  }
  v.mixer.setTime(0);
  const c = box.getCenter(new THREE.Vector3());
  const size = Math.max(0.3, box.getSize(new THREE.Vector3()).length());
  v.controls.target.copy(c);
  v.camera.position.copy(c).add(new THREE.Vector3(0.55, 0.5, 0.75).multiplyScalar(size * 1.1));
  v.controls.update();
  state.fps = info.fps || 20;
  state.frames = Math.max(...state.views.map((w) => w.frames || 0), info.frames || 1);
  v.frames = info.frames || 1;
  state.duration = (state.frames - 1) / state.fps;
  $('timeline').max = String(state.frames - 1);
  state.time = 0;
  for (const w of state.views) resize(w);
  showInfo(info);
}

// Captions under the timeline, and action spans with their hands and contact along it.
function showInfo(info) {
  $('captions').textContent = (info.captions || []).join('  |  ');
  const spans = $('spans');
  spans.innerHTML = '';
  const n = Math.max(1, info.frames || 1);
  (info.actions || []).forEach((a, k) => {
    const d = document.createElement('div');
    d.style.left = `${(100 * a.start) / n}%`;
    d.style.width = `${(100 * (a.end - a.start)) / n}%`;
    d.style.top = '0px';
    d.style.background = k % 2 ? '#9cf' : '#adf';
    d.textContent = `${a.name} (${(a.hands || []).join('+')})`;
    spans.appendChild(d);
  });
  for (const [side, color, top] of [['left', '#36c', 14], ['right', '#c63', 20]]) {
    const c = info[`contact_${side}`];
    if (!Array.isArray(c)) continue;
    c.forEach((on, t) => {
      if (!on) return;
      const d = document.createElement('div');
      d.style.left = `${(100 * t) / n}%`;
      d.style.width = `${100 / n}%`;
      d.style.top = `${top}px`;
      d.style.height = '5px';
      d.style.background = color;
      spans.appendChild(d);
    });
  }
}

function setFrame(t) {
  state.time = Math.min(Math.max(t, 0), state.duration);
  for (const v of state.views) if (v.mixer) v.mixer.setTime(state.time);
  const f = Math.round(state.time * state.fps);
  $('timeline').value = String(f);
  $('frame').textContent = `frame ${f} / ${state.frames - 1}, ${state.time.toFixed(2)} s`;
}

let last = performance.now();
function tick(now) {
  const dt = (now - last) / 1000;
  last = now;
  if (state.playing && state.duration > 0) {
    let t = state.time + dt * Number($('speed').value);
    if (t > state.duration) t = 0;
    setFrame(t);
  }
  for (const v of state.views) {
    resize(v);
    v.renderer.render(v.scene, v.camera);
  }
  requestAnimationFrame(tick);
}

async function listSequences() {
  const name = $('dataset').value;
  if (!name) return;
  const q = encodeURIComponent($('search').value);
  try {
    const j = await api(`/api/datasets/${encodeURIComponent(name)}/sequences?offset=${state.offset}&limit=${state.limit}&q=${q}`);
    const list = $('list');
    list.innerHTML = '';
    for (const s of j.items) {
      const d = document.createElement('div');
      d.className = 'seq';
      d.dataset.id = s.id;
      d.textContent = `${s.id} · ${s.object} · ${s.frames} frames — ${s.captions[0] || ''}`;
      d.onclick = () => openSequence(name, s.id);
      list.appendChild(d);
    }
    $('pageinfo').textContent = `${j.total ? state.offset + 1 : 0}–${state.offset + j.items.length} of ${j.total}`;
    $('status').textContent = '';
  } catch (e) { showError('status', e); }
}

async function openSequence(name, id) {
  try {
    const info = await api(`/api/datasets/${encodeURIComponent(name)}/sequences/${encodeURIComponent(id)}`);
    await openGlb(`/api/datasets/${encodeURIComponent(name)}/sequences/${encodeURIComponent(id)}.glb`,
                  `${name}/${id}`, info, $('pair').checked);
    $('status').textContent = '';
  } catch (e) { showError('status', e); }
}

async function generate() {
  $('go').disabled = true;
  $('genstatus').className = '';
  $('genstatus').textContent = 'generating…';
  const t0 = performance.now();
  try {
    const j = await api('/api/generate', { text: $('text').value, seconds: Number($('seconds').value),
                                           samples: Number($('samples').value) });
    j.sequences.forEach((s, k) => {
      s.captions = [j.text];
      openGlb(s.glb, `sample ${k + 1}`, s, k > 0);
    });
    $('genstatus').textContent = `${j.sequences.length} sequence(s) in ${((performance.now() - t0) / 1000).toFixed(1)} s`;
  } catch (e) {
    $('genstatus').className = 'error';
    showError('genstatus', e);
  }
  $('go').disabled = false;
}

async function start() {
  try {
    const status = await api('/api/status');
    if (!status.tasks) {
      $('go').disabled = true;
      $('genstatus').className = 'error';
      $('genstatus').textContent = `generation is unavailable: ${status.tasks_unavailable}`;
    }
    const sets = await api('/api/datasets');
    for (const s of sets) {
      const o = document.createElement('option');
      o.value = s.name;
      o.textContent = `${s.name} (${s.sequences})`;
      $('dataset').appendChild(o);
    }
    await listSequences();
    // #open=NAME/ID opens a sequence at once (links, the browser test)
    const m = /open=([^/&]+)\/([^&]+)/.exec(location.hash);
    if (m) {
      $('dataset').value = decodeURIComponent(m[1]);
      await openSequence(decodeURIComponent(m[1]), decodeURIComponent(m[2]));
    }
  } catch (e) { showError('status', e); }
  $('dataset').onchange = () => { state.offset = 0; listSequences(); };
  $('search').oninput = () => { state.offset = 0; listSequences(); };
  $('prev').onclick = () => { state.offset = Math.max(0, state.offset - state.limit); listSequences(); };
  $('next').onclick = () => { state.offset += state.limit; listSequences(); };
  $('go').onclick = generate;
  $('play').onclick = () => { state.playing = !state.playing; $('play').textContent = state.playing ? 'Pause' : 'Play'; };
  $('timeline').oninput = () => { state.playing = false; $('play').textContent = 'Play'; setFrame(Number($('timeline').value) / state.fps); };
  requestAnimationFrame(tick);
}
start();
window.hoigpt = { state, setFrame, openSequence };  // for the browser test
