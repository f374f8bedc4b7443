// Struct2Hair demo page: submit a portrait, follow the job, view the hair in 3D.
// three.js comes from /static/node_modules (npm), never from a CDN.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const $ = (id) => document.getElementById(id);
const state = $("state");
const POLL_MS = 500;

function record(fields) {
  for (const [key, value] of Object.entries(fields)) state.dataset[key] = String(value);
  state.textContent = JSON.stringify(state.dataset);
}

function apiKey() { return $("api-key").value.trim(); }

async function api(path, options = {}) {
  const headers = Object.assign({ "X-API-Key": apiKey() }, options.headers || {});
  const response = await fetch(path, Object.assign({}, options, { headers }));
  if (!response.ok) {
    let message = `HTTP ${response.status}`;
    try { const body = await response.json(); message = `${body.error.code}: ${body.error.message}`; }
    catch (_) { /* not JSON */ }
    throw new Error(message);
  }
  return response;
}

function showError(message) {
  $("job-error").hidden = false;
  $("job-error").textContent = message;
  record({ error: message });
}

async function submit(event) {
  event.preventDefault();
  localStorage.setItem("struct2hair-key", apiKey());
  const form = new FormData();
  form.append("portrait", $("portrait").files[0]);
  if ($("trimap").files.length) form.append("trimap", $("trimap").files[0]);
  else if ($("mask").files.length) form.append("mask", $("mask").files[0]);
  form.append("options", JSON.stringify({
    n_strands: Number($("n-strands").value), method: $("method").value }));
  $("job-error").hidden = true;
  try {
    const response = await api("/v1/jobs", { method: "POST", body: form });
    const job = await response.json();
    history.replaceState(null, "", `?job=${job.id}`);
    follow(job.id);
  } catch (error) { showError(error.message); record({ status: "rejected" }); }
}

async function follow(jobId) {
  $("job-id").textContent = jobId;
  for (;;) {
    let job;
    try { job = await (await api(`/v1/jobs/${jobId}`)).json(); }
    catch (error) { showError(error.message); record({ status: "unknown" }); return; }
    $("job-status").textContent = job.status;
    $("job-stage").textContent = job.stage ? `(${job.stage})` : "";
    $("job-progress").value = job.progress;
    record({ status: job.status, stage: job.stage || "" });
    if (job.status === "succeeded") { await showResult(jobId); return; }
    if (job.status === "failed" || job.status === "cancelled") {
      showError(job.error ? `${job.error.code}: ${job.error.message}` : job.status);
      return;
    }
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
  }
}

function makeViewer() {
  const container = $("viewer");
  let renderer = null;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (error) {
    record({ renderer: "unavailable" });
    return null;
  }
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(container.clientWidth || 640, container.clientHeight || 480);
  container.replaceChildren(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xe8e8ec);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
  const light = new THREE.DirectionalLight(0xffffff, 1.5);
  light.position.set(1, 2, 3);
  scene.add(light);
  const camera = new THREE.PerspectiveCamera(35, (container.clientWidth || 640) / (container.clientHeight || 480), 0.01, 10);
  const controls = new OrbitControls(camera, renderer.domElement);
  const target = new THREE.Vector3(0, 0.02, 0);
  // Head frame: +Y up, +Z out of the face; the camera orbits at 0.75 m.
  const VIEWS = { front: [0, 0.05, 0.75], side: [0.75, 0.05, 0], back: [0, 0.05, -0.75] };
  function look(name) {
    camera.position.set(...VIEWS[name]);
    controls.target.copy(target);
    controls.update();
    record({ view: name });
  }
  look("front");
  renderer.setAnimationLoop(() => { controls.update(); renderer.render(scene, camera); });
  record({ renderer: "webgl" });
  return { scene, look };
}

const shown = { viewer: null, strands: null, cards: null, cardLods: [], budgets: null, jobId: null };

function pressed(button, on) { button.setAttribute("aria-pressed", on ? "true" : "false"); }

function showHairColor(hex) {
  $("hair-hex").textContent = hex;
  $("swatch").style.background = hex;
  record({ color: hex });
}

function selectLod(index) {
  shown.cardLods.forEach((node, i) => { node.visible = i === index; });
  const lod = shown.budgets ? shown.budgets.lods[index] : null;
  if (lod) {
    $("triangles").textContent = `${lod.cards} cards, ${lod.triangles.toLocaleString()} triangles`;
    record({ lod: index, triangles: lod.triangles });
  }
}

async function loadCards() {
  const buffer = await (await api(`/v1/jobs/${shown.jobId}/result.cards.glb`)).arrayBuffer();
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, "", resolve, reject));
  const json = gltf.parser.json;
  shown.budgets = json.asset.extras.hair_cards;
  // LOD 0 is in the scene; the coarser levels (MSFT_lod ids) are nodes outside it.
  const group = new THREE.Group();
  const lod0 = json.nodes.findIndex((n) => n.name === "hair_cards_lod0");
  const ids = [lod0, ...((json.nodes[lod0].extensions || {}).MSFT_lod || { ids: [] }).ids];
  shown.cardLods = await Promise.all(ids.map((i) => gltf.parser.getDependency("node", i)));
  for (const node of shown.cardLods) group.add(node);
  const select = $("lod");
  select.replaceChildren(...shown.budgets.lods.map((lod, i) => {
    const option = document.createElement("option");
    option.value = String(i);
    option.textContent = `${i} (${lod.cards} cards)`;
    return option;
  }));
  return group;
}

async function showMode(mode) {
  pressed($("show-strands"), mode === "strands");
  pressed($("show-cards"), mode === "cards");
  $("lod-label").hidden = mode !== "cards";
  try {
    if (mode === "cards" && !shown.cards) {
      $("triangles").textContent = "building hair cards…";
      shown.cards = await loadCards();
      if (shown.viewer) shown.viewer.scene.add(shown.cards);
    }
  } catch (error) { showError(error.message); return; }
  if (shown.strands) shown.strands.visible = mode === "strands";
  if (shown.cards) shown.cards.visible = mode === "cards";
  if (mode === "cards") selectLod(Number($("lod").value || 0));
  else $("triangles").textContent = shown.lineCount ? `${shown.lineCount.toLocaleString()} strand segments` : "";
  record({ mode, cards: shown.cards ? shown.cardLods.length : 0 });
}

async function showResult(jobId) {
  shown.jobId = jobId;
  const buffer = await (await api(`/v1/jobs/${jobId}/result.glb`)).arrayBuffer();
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, "", resolve, reject));
  let meshes = 0, lines = 0, segments = 0, color = null;
  gltf.scene.traverse((node) => {
    if (node.isMesh) meshes += 1;
    if (node.isLine || node.isLineSegments) {
      lines += 1;
      segments += node.geometry.index ? node.geometry.index.count / 2 : 0;
      color = color || node.material.color;  // the hair's colour, from the glTF material
    }
  });
  const extras = gltf.parser.json.asset.extras || {};
  showHairColor(extras.hair_color || (color ? `#${color.getHexString(THREE.SRGBColorSpace)}` : "#5c3d26"));
  shown.lineCount = segments;
  shown.strands = gltf.scene;
  shown.viewer = makeViewer();
  if (shown.viewer) shown.viewer.scene.add(gltf.scene);
  $("result").hidden = false;
  $("downloads").hidden = false;
  await showMode("strands");
  record({ meshes, lines, loaded: "glb" });
}

async function download(event) {
  event.preventDefault();
  const jobId = $("job-id").textContent;
  const path = event.target.dataset.path;
  try {
    const blob = await (await api(`/v1/jobs/${jobId}/${path}`)).blob();
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = `${jobId}.${path.replace(/^result\./, "").replace("glb?compact=true", "compact.glb")}`;
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 1000);
  } catch (error) { showError(error.message); }
}

// The key may come from the URL fragment (#key=..., never sent to the server) or storage.
const fragment = new URLSearchParams(location.hash.slice(1));
$("api-key").value = fragment.get("key") || localStorage.getItem("struct2hair-key") || "";
$("submit-form").addEventListener("submit", submit);
$("portrait").addEventListener("change", () => {
  const file = $("portrait").files[0];
  if (!file) return;
  $("portrait-preview").src = URL.createObjectURL(file);
  $("portrait-figure").hidden = false;
});
$("show-strands").addEventListener("click", () => showMode("strands"));
$("show-cards").addEventListener("click", () => showMode("cards"));
$("lod").addEventListener("change", () => selectLod(Number($("lod").value)));
for (const button of document.querySelectorAll("#controls [data-view]")) {
  button.addEventListener("click", () => shown.viewer && shown.viewer.look(button.dataset.view));
}
for (const link of document.querySelectorAll("#downloads a")) link.addEventListener("click", download);
const watched = new URLSearchParams(location.search).get("job");
record({ status: watched ? "watching" : "idle" });
if (watched) follow(watched);
