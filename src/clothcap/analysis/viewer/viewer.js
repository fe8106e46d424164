// The report's mesh viewer: plays the embedded mesh sequence with three.js.
// Reads its data from <script id="viewer-data" type="application/json"> (written by
// clothcap.analysis.report); needs window.THREE and window.ClothcapOrbitControls, both
// inlined into the report before this script. World coordinates are metres, z up; three.js
// is y up, so everything in the world group is turned by -90 degrees about x.
(function () {
  "use strict";
  const THREE = window.THREE;
  const host = document.getElementById("viewer");
  const data = JSON.parse(document.getElementById("viewer-data").textContent);

  function decode(b64) {
    const s = atob(b64);
    const out = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out.buffer;
  }

  const nFrames = data.n_frames;
  const nVerts = data.n_vertices;
  const vert = data.vertices;
  const stored = vert.dtype === "float32"
    ? new Float32Array(decode(vert.b64))
    : new Int16Array(decode(vert.b64));
  const flags = new Uint8Array(decode(data.flags_b64));
  const faces = new Uint32Array(decode(data.faces_b64));
  const palette = data.palette.map((c) => new THREE.Color(c[0], c[1], c[2]).convertSRGBToLinear());

  const canvas = document.getElementById("viewer-canvas");
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: true });
  } catch (err) {
    host.insertAdjacentHTML("beforeend", "<p class='note'>This browser cannot start WebGL: " +
      String(err.message || err) + "</p>");
    console.error("clothcap viewer: WebGL unavailable", err);
    return;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf4f4f4);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 2.0));
  const world = new THREE.Group();
  world.rotation.x = -Math.PI / 2; // z-up world -> y-up three.js
  scene.add(world);

  // The cloth: one indexed geometry whose positions and colours change per frame.
  const geometry = new THREE.BufferGeometry();
  const position = new THREE.BufferAttribute(new Float32Array(nVerts * 3), 3);
  const colour = new THREE.BufferAttribute(new Float32Array(nVerts * 3), 3);
  position.setUsage(THREE.DynamicDrawUsage);
  colour.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute("position", position);
  geometry.setAttribute("color", colour);
  geometry.setIndex(new THREE.BufferAttribute(faces, 1));
  const cloth = new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({
    vertexColors: true, side: THREE.DoubleSide,
  }));
  cloth.frustumCulled = false;
  world.add(cloth);

  // Camera frusta: line segments computed in Python from each camera's centre, R, K and size.
  if (data.frusta_b64) {
    const seg = new Float32Array(decode(data.frusta_b64));
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(seg, 3));
    world.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0x303030 })));
  }

  const b = data.bounds; // world, metres
  const centre = new THREE.Vector3(b.centre[0], b.centre[2], -b.centre[1]);
  const grid = new THREE.GridHelper(b.grid_size, b.grid_divisions, 0xb0b0b0, 0xd0d0d0);
  grid.position.set(centre.x, b.floor_z, centre.z);
  scene.add(grid);

  const view = new THREE.PerspectiveCamera(45, 1, b.radius * 0.01, b.scene_radius * 20);
  const toward = new THREE.Vector3(b.view_dir[0], b.view_dir[2], -b.view_dir[1]).normalize();
  const dist = b.radius / Math.sin(THREE.MathUtils.degToRad(45 / 2));
  view.position.copy(centre).addScaledVector(toward, dist);
  view.lookAt(centre);
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(1, 2, 3);
  view.add(sun);
  scene.add(view);
  const controls = new window.ClothcapOrbitControls(view, canvas);
  controls.target.copy(centre);
  controls.update();

  const slider = document.getElementById("viewer-timeline");
  const button = document.getElementById("viewer-play");
  const counter = document.getElementById("viewer-frame");
  let frame = -1;

  function setFrame(f) {
    frame = Math.max(0, Math.min(nFrames - 1, f));
    const base = frame * nVerts * 3;
    const p = position.array;
    if (vert.dtype === "float32") {
      p.set(stored.subarray(base, base + nVerts * 3));
    } else {
      const o = vert.offset, s = vert.scale;
      for (let i = 0; i < nVerts * 3; i += 3) {
        p[i] = o[0] + s[0] * stored[base + i];
        p[i + 1] = o[1] + s[1] * stored[base + i + 1];
        p[i + 2] = o[2] + s[2] * stored[base + i + 2];
      }
    }
    const c = colour.array;
    for (let v = 0; v < nVerts; v++) {
      const k = palette[Math.min(flags[frame * nVerts + v], palette.length - 1)];
      c[3 * v] = k.r; c[3 * v + 1] = k.g; c[3 * v + 2] = k.b;
    }
    position.needsUpdate = true;
    colour.needsUpdate = true;
    geometry.computeVertexNormals();
    slider.value = String(frame);
    counter.textContent = "frame " + data.frame_indices[frame] + " (" + (frame + 1) + " / " +
      nFrames + ")";
  }

  let playing = false;
  let clock = null;
  const secondsPerFrame = data.stride / data.fps;
  function setPlaying(on) {
    playing = on && nFrames > 1;
    clock = null;
    button.textContent = playing ? "Pause" : "Play";
  }
  button.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => { setPlaying(false); setFrame(Number(slider.value)); });
  canvas.addEventListener("keydown", (e) => {
    if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
  });

  function resize() {
    const w = host.clientWidth || 800;
    const h = Math.round(Math.min(560, Math.max(320, w * 0.6)));
    renderer.setSize(w, h, true);
    view.aspect = w / h;
    view.updateProjectionMatrix();
  }
  window.addEventListener("resize", resize);
  resize();
  setFrame(0);

  renderer.setAnimationLoop((ms) => {
    if (playing) {
      if (clock === null) clock = ms;
      const steps = Math.floor((ms - clock) / 1000 / secondsPerFrame);
      if (steps > 0) {
        clock += steps * secondsPerFrame * 1000;
        setFrame((frame + steps) % nFrames);
      }
    }
    controls.update();
    renderer.render(scene, view);
  });
})();
