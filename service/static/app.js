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
  form.append("options", JSON.stringify({ n_strands: Number($("n-strands").value) }));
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
  camera.position.set(0, 0.05, 0.75);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(0, 0.02, 0);
  controls.update();
  renderer.setAnimationLoop(() => { controls.update(); renderer.render(scene, camera); });
  record({ renderer: "webgl" });
  return { scene };
}

async function showResult(jobId) {
  const buffer = await (await api(`/v1/jobs/${jobId}/result.glb`)).arrayBuffer();
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, "", resolve, reject));
  let meshes = 0, lines = 0;
  gltf.scene.traverse((node) => {
    if (node.isMesh) meshes += 1;
    if (node.isLine || node.isLineSegments) {
      lines += 1;
      node.material = new THREE.LineBasicMaterial({ color: 0x3b2414 });
    }
  });
  const viewer = makeViewer();
  if (viewer) viewer.scene.add(gltf.scene);
  $("downloads").hidden = false;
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
    link.download = `${jobId}.${path.replace(/^result\./, "")}`;
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 1000);
  } catch (error) { showError(error.message); }
}

// The key may come from the URL fragment (#key=..., never sent to the server) or storage.
const fragment = new URLSearchParams(location.hash.slice(1));
$("api-key").value = fragment.get("key") || localStorage.getItem("struct2hair-key") || "";
$("submit-form").addEventListener("submit", submit);
for (const link of document.querySelectorAll("#downloads a")) link.addEventListener("click", download);
const watched = new URLSearchParams(location.search).get("job");
record({ status: watched ? "watching" : "idle" });
if (watched) follow(watched);
