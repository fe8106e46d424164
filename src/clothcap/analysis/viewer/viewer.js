// The report's mesh viewer: plays the embedded mesh sequence with three.js.
// Reads its data from <script id="viewer-data" type="application/json"> (written by
// clothcap.analysis.report); needs window.THREE and window.ClothcapOrbitControls, both
// inlined into the report before this script. World coordinates are metres, z up; three.js
// is y up, so everything in the world group is turned by -90 degrees about x.
// The cloth is drawn per face corner (3 F vertices, not indexed) so that a vertex on a seam can
// carry one UV per panel; smooth normals are computed over the shared vertices each frame and
// copied to the corners, so the folds shade without creases at the seams.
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
  const nCorners = faces.length;
  const textured = Boolean(data.texture && data.uvs_b64);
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
  // Drawn on demand: only after something changed (frame, view, texture, toggles, size).
  let dirty = true;
  function redraw() { dirty = true; }

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf4f4f4);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 1.0));
  const world = new THREE.Group();
  world.rotation.x = -Math.PI / 2; // z-up world -> y-up three.js
  scene.add(world);

  // The cloth: one geometry of face corners whose positions, normals and colours change per
  // frame; the UVs (the panels' flat layout on the print) are fixed.
  const geometry = new THREE.BufferGeometry();
  const position = new THREE.BufferAttribute(new Float32Array(nCorners * 3), 3);
  const normal = new THREE.BufferAttribute(new Float32Array(nCorners * 3), 3);
  const colour = new THREE.BufferAttribute(new Float32Array(nCorners * 3), 3);
  for (const a of [position, normal, colour]) a.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute("position", position);
  geometry.setAttribute("normal", normal);
  geometry.setAttribute("color", colour);
  const flagMaterial = new THREE.MeshLambertMaterial({
    vertexColors: true, side: THREE.DoubleSide,
  });
  let printMaterial = null;
  if (textured) {
    const uvs = new Float32Array(decode(data.uvs_b64));
    geometry.setAttribute("uv", new THREE.BufferAttribute(uvs, 2));
    // The PNG's row 0 is the print's top; flipY (the default) puts v = 0 at its bottom row.
    const texture = new THREE.TextureLoader().load(data.texture, redraw);
    texture.colorSpace = THREE.SRGBColorSpace;
    texture.anisotropy = 4;
    printMaterial = new THREE.MeshLambertMaterial({ map: texture, side: THREE.DoubleSide });
  }
  const cloth = new THREE.Mesh(geometry, printMaterial || flagMaterial);
  cloth.frustumCulled = false;
  world.add(cloth);

  // Camera frusta: line segments computed in Python from each camera's centre, R, K and size.
  let frusta = null;
  if (data.frusta_b64) {
    const seg = new Float32Array(decode(data.frusta_b64));
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(seg, 3));
    frusta = new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0x303030 }));
    frusta.frustumCulled = false;
    world.add(frusta);
  }

  const b = data.bounds; // world, metres
  const centre = new THREE.Vector3(b.centre[0], b.centre[2], -b.centre[1]);
  const grid = new THREE.GridHelper(b.grid_size, b.grid_divisions, 0xb0b0b0, 0xd0d0d0);
  grid.position.set(centre.x, b.floor_z, centre.z);
  scene.add(grid);

  const vp = new Float32Array(nVerts * 3); // a frame's vertex positions, world
  const vn = new Float32Array(nVerts * 3); // and smooth (area-weighted) vertex normals
  function framePositions(f, out) {
    const base = f * nVerts * 3;
    if (vert.dtype === "float32") {
      out.set(stored.subarray(base, base + nVerts * 3));
    } else {
      const o = vert.offset, s = vert.scale;
      for (let i = 0; i < nVerts * 3; i += 3) {
        out[i] = o[0] + s[0] * stored[base + i];
        out[i + 1] = o[1] + s[1] * stored[base + i + 1];
        out[i + 2] = o[2] + s[2] * stored[base + i + 2];
      }
    }
  }

  const FOV = 45;
  const view = new THREE.PerspectiveCamera(FOV, 1, b.radius * 0.01, b.scene_radius * 20);
  const sun = new THREE.DirectionalLight(0xffffff, 2.0); // oblique, so folds cast relief
  sun.position.set(-1.5, 2, 1.5);
  view.add(sun);
  scene.add(view);
  const controls = new window.ClothcapOrbitControls(view, canvas);
  controls.addEventListener("change", redraw);

  // Frame the cloth: look along view_dir at the cloth's vertices over (up to 32 of) the
  // frames, from the distance where all of them fall inside 92% of the canvas.
  function fitCloth() {
    const toward = new THREE.Vector3(b.view_dir[0], b.view_dir[2], -b.view_dir[1]).normalize();
    const right = new THREE.Vector3().crossVectors(new THREE.Vector3(0, 1, 0), toward);
    if (right.lengthSq() < 1e-12) right.set(1, 0, 0);
    right.normalize();
    const up = new THREE.Vector3().crossVectors(toward, right);
    const tanY = 0.92 * Math.tan(THREE.MathUtils.degToRad(FOV / 2));
    const tanX = tanY * view.aspect;
    const axes = [toward, right, up].map((a) => [a.x, -a.z, a.y]); // three.js -> world
    const pts = [], step = Math.max(1, Math.floor(nFrames / 32));
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (let f = 0; f < nFrames; f += step) {
      framePositions(f, vp);
      for (let i = 0; i < nVerts * 3; i += 3) {
        const q = [vp[i] - b.centre[0], vp[i + 1] - b.centre[1], vp[i + 2] - b.centre[2]];
        const [d, x, y] = axes.map((a) => a[0] * q[0] + a[1] * q[1] + a[2] * q[2]);
        pts.push(d, x, y);
        x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    }
    const xc = 0.5 * (x0 + x1), yc = 0.5 * (y0 + y1);
    let dist = b.radius * 0.05;
    for (let k = 0; k < pts.length; k += 3) {
      const sideways = Math.max(Math.abs(pts[k + 1] - xc) / tanX, Math.abs(pts[k + 2] - yc) / tanY);
      dist = Math.max(dist, pts[k] + sideways);
    }
    const target = centre.clone().addScaledVector(right, xc).addScaledVector(up, yc);
    view.position.copy(target).addScaledVector(toward, dist);
    view.lookAt(target);
    controls.target.copy(target);
    controls.update();
  }

  const slider = document.getElementById("viewer-timeline");
  const button = document.getElementById("viewer-play");
  const counter = document.getElementById("viewer-frame");
  let frame = -1;

  function setFrame(f) {
    frame = Math.max(0, Math.min(nFrames - 1, f));
    framePositions(frame, vp);
    vn.fill(0);
    for (let k = 0; k < nCorners; k += 3) {
      const ia = 3 * faces[k], ib = 3 * faces[k + 1], ic = 3 * faces[k + 2];
      const ux = vp[ib] - vp[ia], uy = vp[ib + 1] - vp[ia + 1], uz = vp[ib + 2] - vp[ia + 2];
      const wx = vp[ic] - vp[ia], wy = vp[ic + 1] - vp[ia + 1], wz = vp[ic + 2] - vp[ia + 2];
      const nx = uy * wz - uz * wy, ny = uz * wx - ux * wz, nz = ux * wy - uy * wx;
      for (const i of [ia, ib, ic]) { vn[i] += nx; vn[i + 1] += ny; vn[i + 2] += nz; }
    }
    for (let i = 0; i < nVerts * 3; i += 3) {
      const len = Math.hypot(vn[i], vn[i + 1], vn[i + 2]) || 1;
      vn[i] /= len; vn[i + 1] /= len; vn[i + 2] /= len;
    }
    const p = position.array, n = normal.array, c = colour.array;
    const fl = frame * nVerts;
    for (let k = 0; k < nCorners; k++) {
      const v = faces[k], i = 3 * v, j = 3 * k;
      p[j] = vp[i]; p[j + 1] = vp[i + 1]; p[j + 2] = vp[i + 2];
      n[j] = vn[i]; n[j + 1] = vn[i + 1]; n[j + 2] = vn[i + 2];
      const q = palette[Math.min(flags[fl + v], palette.length - 1)];
      c[j] = q.r; c[j + 1] = q.g; c[j + 2] = q.b;
    }
    position.needsUpdate = true;
    normal.needsUpdate = true;
    colour.needsUpdate = true;
    redraw();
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
  const colourSelect = document.getElementById("viewer-colour");
  const legend = document.getElementById("viewer-legend");
  if (colourSelect && printMaterial) {
    colourSelect.addEventListener("change", () => {
      const flagsShown = colourSelect.value === "flags";
      cloth.material = flagsShown ? flagMaterial : printMaterial;
      legend.hidden = !flagsShown;
      redraw();
    });
  }
  const frustaBox = document.getElementById("viewer-frusta");
  if (frustaBox && frusta) {
    frustaBox.addEventListener("change", () => { frusta.visible = frustaBox.checked; redraw(); });
  }
  document.getElementById("viewer-fit").addEventListener("click", fitCloth);

  function resize() {
    const w = host.clientWidth || 800;
    const h = Math.round(Math.min(560, Math.max(320, w * 0.75)));
    renderer.setSize(w, h, true);
    view.aspect = w / h;
    view.updateProjectionMatrix();
    redraw();
  }
  window.addEventListener("resize", resize);
  resize();
  fitCloth();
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
    if (dirty) {
      dirty = false;
      renderer.render(scene, view);
    }
  });
})();
