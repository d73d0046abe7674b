/* pumactl replay page: draws the recorded run window.PUMACTL_REPLAY (pumactl/replay.py) with
 * three.js (the global THREE of three.min.js). The arm and its translucent reference ("ghost")
 * are the model's own geoms placed at the recorded body poses (xpos, xquat); nothing is
 * simulated here. MuJoCo's world is z-up and its quaternions are (w, x, y, z).
 * Test hook: window.pumactlReplay (setFrame, pose, ghostPose, frame, time_s, ready). */
(function () {
  "use strict";
  var D = window.PUMACTL_REPLAY;
  var T = window.THREE;
  var root = document.getElementById("replay");
  if (!root) { return; }
  if (!D || !T) {
    root.insertAdjacentHTML("afterbegin", "<p>The replay's data or three.js did not load.</p>");
    return;
  }
  var canvas = document.getElementById("replay-canvas");
  var slider = document.getElementById("replay-slider");
  var playButton = document.getElementById("replay-play");
  var timeLabel = document.getElementById("replay-time");
  var speedSelect = document.getElementById("replay-speed");
  var layoutSelect = document.getElementById("replay-layout");
  var ghostBox = document.getElementById("replay-ghost");
  var scenarioSelect = document.getElementById("replay-scenario");
  var runsBox = document.getElementById("replay-runs");
  var readout = document.getElementById("replay-readout");
  var labelsBox = root.querySelector(".replay-labels");

  var nFrames = D.time_s.length;
  var fps = D.fps;
  var renderer = new T.WebGLRenderer({ canvas: canvas, antialias: true,
                                       preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  var scene = new T.Scene();
  scene.background = new T.Color(0x26313d);
  scene.add(new T.HemisphereLight(0xf2f4ff, 0x3a3f46, 1.9));
  var key = new T.DirectionalLight(0xffffff, 1.7);
  key.position.set(1.5, -1.5, 3.0);
  scene.add(key);
  var fill = new T.DirectionalLight(0xdfe4ff, 0.6);
  fill.position.set(-1.5, 1.0, 2.5);
  scene.add(fill);

  // ------------------------------------------------------------------ geometry from geoms
  function srgb(rgba) { return new T.Color().setRGB(rgba[0], rgba[1], rgba[2], T.SRGBColorSpace); }

  function geometry(g, scn) {
    var s = g.size, geo;
    if (g.type === "sphere") { geo = new T.SphereGeometry(s[0], 32, 16); }
    else if (g.type === "ellipsoid") { geo = new T.SphereGeometry(1, 32, 16); geo.scale(s[0], s[1], s[2]); }
    else if (g.type === "capsule") { geo = new T.CapsuleGeometry(s[0], 2 * s[1], 8, 24); geo.rotateX(Math.PI / 2); }
    else if (g.type === "cylinder") { geo = new T.CylinderGeometry(s[0], s[0], 2 * s[1], 40); geo.rotateX(Math.PI / 2); }
    else if (g.type === "box") { geo = new T.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]); }
    else if (g.type === "mesh") {
      var m = scn.meshes[g.mesh];
      geo = new T.BufferGeometry();
      geo.setAttribute("position", new T.Float32BufferAttribute(m.vert, 3));
      geo.setIndex(m.face);
      geo.computeVertexNormals();
    } else { return null; }
    return geo;
  }

  // One arm: a root group (its place in the layout) holding one group per body, each holding
  // its geoms at their pose in the body frame.
  function buildArm(scn, ghost) {
    var top = new T.Group();
    var bodies = scn.bodies.map(function () { var b = new T.Group(); top.add(b); return b; });
    var meshes = [];
    scn.geoms.forEach(function (g) {
      if (ghost && scn.static[g.body]) { return; }  // the ghost is the moving arm only
      var geo = geometry(g, scn);
      if (!geo) { return; }
      var mat;
      if (ghost) {
        var c = srgb(D.ghost_style.rgba);
        mat = new T.MeshStandardMaterial({ color: c, emissive: c.clone().multiplyScalar(0.25),
                                           transparent: true, opacity: D.ghost_style.rgba[3],
                                           depthWrite: false, roughness: 0.6 });
      } else {
        mat = new T.MeshStandardMaterial({ color: srgb(g.rgba), roughness: 0.55,
                                           metalness: 0.05 });
      }
      var mesh = new T.Mesh(geo, mat);
      mesh.position.set(g.pos[0], g.pos[1], g.pos[2]);
      mesh.quaternion.set(g.quat[1], g.quat[2], g.quat[3], g.quat[0]);
      if (ghost) { mesh.scale.setScalar(D.ghost_style.scale); mesh.renderOrder = 1; }
      mesh.userData.own = mat.color.clone();
      mesh.userData.fixed = scn.static[g.body];
      bodies[g.body].add(mesh);
      meshes.push(mesh);
    });
    return { top: top, bodies: bodies, meshes: meshes };
  }

  function placeBodies(arm, rec, f) {
    var k = Math.min(Math.floor(f), nFrames - 1), a = f - k;
    var k1 = Math.min(k + 1, nFrames - 1);
    var p0 = rec.pos[k], p1 = rec.pos[k1], q0 = rec.quat[k], q1 = rec.quat[k1];
    var qa = new T.Quaternion(), qb = new T.Quaternion();
    arm.bodies.forEach(function (b, i) {
      if (a === 0) {
        b.position.set(p0[3 * i], p0[3 * i + 1], p0[3 * i + 2]);
        b.quaternion.set(q0[4 * i + 1], q0[4 * i + 2], q0[4 * i + 3], q0[4 * i]);
        return;
      }
      b.position.set(p0[3 * i] + a * (p1[3 * i] - p0[3 * i]),
                     p0[3 * i + 1] + a * (p1[3 * i + 1] - p0[3 * i + 1]),
                     p0[3 * i + 2] + a * (p1[3 * i + 2] - p0[3 * i + 2]));
      qa.set(q0[4 * i + 1], q0[4 * i + 2], q0[4 * i + 3], q0[4 * i]);
      qb.set(q1[4 * i + 1], q1[4 * i + 2], q1[4 * i + 3], q1[4 * i]);
      b.quaternion.slerpQuaternions(qa, qb, a);
    });
  }

  var runs = D.runs.map(function (r) {
    var scn = D.scenes[r.scene];
    var arm = buildArm(scn, false);
    scene.add(arm.top);
    var ghost = null;
    if (r.ghost !== null) { ghost = buildArm(D.scenes[D.ghosts[r.ghost].scene], true); scene.add(ghost.top); }
    return { rec: r, arm: arm, ghost: ghost, shown: true, colour: new T.Color(r.colour) };
  });

  // ------------------------------------------------------------------ floor and layout
  var lo = D.extent_m[0], hi = D.extent_m[1];
  var reach = Math.max(hi[0] - lo[0], hi[1] - lo[1], 0.8) + 0.5;  // one arm's footprint [m]
  var cam0 = D.camera;
  var forward = new T.Vector3().fromArray(cam0.lookat).sub(new T.Vector3().fromArray(cam0.pos));
  var right = new T.Vector3(forward.y, -forward.x, 0).normalize();  // forward × z, horizontal
  var floorSize = Math.ceil(reach * Math.max(1, runs.length) + 2);
  var floor = new T.Mesh(new T.PlaneGeometry(floorSize, floorSize),
                         new T.MeshStandardMaterial({ color: 0x3a3e44, roughness: 0.95 }));
  scene.add(floor);
  var grid = new T.GridHelper(floorSize, floorSize * 4, 0x6b727c, 0x4d535b);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in x-z; MuJoCo's floor is x-y
  grid.position.z = 0.001;
  scene.add(grid);

  var camera = new T.PerspectiveCamera(cam0.fovy_deg, 2, 0.05, 100);
  camera.up.set(0, 0, 1);
  var controls = new T.OrbitControls(camera, canvas);
  controls.enableDamping = false;
  var layout = "side";

  // several scenarios: one at a time (the select), its runs side by side or overlaid
  var scenarios = [];
  D.runs.forEach(function (r) { if (scenarios.indexOf(r.scenario) < 0) { scenarios.push(r.scenario); } });
  var scenarioNow = scenarios.indexOf(D.scenario) >= 0 ? D.scenario : scenarios[0];
  function visible(r) { return r.shown && r.rec.scenario === scenarioNow; }
  function shownRuns() { return runs.filter(visible); }

  function applyLayout() {
    var shown = shownRuns(), n = shown.length, seen = {};
    runs.forEach(function (r) {
      var i = shown.indexOf(r);
      var offset = (layout === "side" && i >= 0) ? (i - (n - 1) / 2) * reach : 0;
      r.arm.top.position.copy(right).multiplyScalar(offset);
      r.arm.top.visible = visible(r);
      var overlaid = layout === "overlay" && n > 1;
      r.arm.meshes.forEach(function (m) {
        // overlaid: each arm in its controller's colour; where arms coincide the first one
        // shown wins the depth test (polygon offset) instead of flickering, and the fixed
        // base is drawn once
        m.material.color.copy(m.userData.own);
        if (overlaid) { m.material.color.lerp(r.colour, 0.7); }
        m.material.polygonOffset = overlaid && i > 0;
        m.material.polygonOffsetFactor = overlaid ? i : 0;
        m.material.polygonOffsetUnits = overlaid ? 4 * i : 0;
        m.visible = !(overlaid && i > 0 && m.userData.fixed);
      });
      if (r.ghost) {
        r.ghost.top.position.copy(r.arm.top.position);
        var dup = layout === "overlay" && seen[r.rec.ghost];  // one ghost per reference
        r.ghost.top.visible = visible(r) && ghostBox.checked && !dup;
        if (visible(r)) { seen[r.rec.ghost] = true; }
      }
    });
    fitCamera(layout === "side" ? Math.max(n, 1) : 1);
    draw();
  }

  function fitCamera(nArms) {
    var w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
    camera.aspect = w / h;
    var look = new T.Vector3().fromArray(cam0.lookat);
    var dir = new T.Vector3().fromArray(cam0.pos).sub(look);
    var d0 = dir.length();
    var halfW = 0.5 * reach * nArms;
    var tanH = Math.tan(camera.fov * Math.PI / 360) * camera.aspect;
    var d = Math.max(d0, 1.05 * halfW / tanH + 0.5 * reach);
    camera.position.copy(look).addScaledVector(dir.normalize(), d);
    camera.near = 0.02 * d;
    camera.far = 20 * d + floorSize;
    camera.updateProjectionMatrix();
    controls.target.copy(look);
    controls.update();
  }

  // ------------------------------------------------------------------ time and readout
  var state = { f: 0, playing: false, speed: 1, last: null };

  function fmt(x, digits, sign) {
    var s = x.toFixed(digits);
    return sign && x >= 0 ? "+" + s : s;
  }

  // Everything from the data (labels, scenarios, colours) goes into the page as text nodes
  // and style properties, never as markup: a colour that is no colour is ignored.
  function el(tag, text) {
    var node = document.createElement(tag);
    if (text !== undefined) { node.textContent = String(text); }
    return node;
  }

  function runName(r) {
    return r.rec.label + (r.rec.scenario ? " · " + r.rec.scenario : "");
  }

  function buildReadout() {
    readout.textContent = "";
    var head = el("tr");
    head.appendChild(el("th", "run"));
    head.appendChild(el("th", "max|e| [°]"));
    D.joints.forEach(function (j, i) { head.appendChild(el("th", "e" + (i + 1) + " [°]")); });
    readout.appendChild(head);
    runs.forEach(function (r, i) {
      var row = el("tr");
      row.id = "replay-row-" + i;
      var name = el("td");
      var swatch = el("span");
      swatch.className = "replay-swatch";
      swatch.style.background = String(r.rec.colour);
      name.appendChild(swatch);
      name.appendChild(document.createTextNode(runName(r)));
      row.appendChild(name);
      for (var j = 0; j <= D.joints.length; j++) {
        var cell = el("td");
        cell.className = "num";
        row.appendChild(cell);
      }
      readout.appendChild(row);
    });
  }

  function updateReadout(k) {
    runs.forEach(function (r, i) {
      var row = document.getElementById("replay-row-" + i);
      row.style.display = r.rec.scenario === scenarioNow ? "" : "none";
      var cells = row.cells;
      var e = r.rec.error_deg ? r.rec.error_deg[k] : null;
      cells[1].textContent = e ? fmt(Math.max.apply(null, e.map(Math.abs)), 3, false) : "–";
      for (var j = 0; j < D.joints.length; j++) { cells[2 + j].textContent = e ? fmt(e[j], 3, true) : "–"; }
    });
  }

  function buildLabels() {
    labelsBox.textContent = "";
    runs.forEach(function (r) {
      var div = el("div", runName(r));
      div.className = "replay-label";
      div.style.borderColor = String(r.rec.colour);
      labelsBox.appendChild(div);
    });
  }

  var above = new T.Vector3();
  function placeLabels() {
    var shown = shownRuns(), divs = labelsBox.children;
    var w = canvas.clientWidth, h = canvas.clientHeight;
    runs.forEach(function (r, i) {
      var div = divs[i];
      if (!visible(r)) { div.style.display = "none"; return; }
      div.style.display = "";
      if (layout === "overlay" && shown.length > 1) {  // a legend, top left
        div.style.left = "8px";
        div.style.top = (8 + 24 * shown.indexOf(r)) + "px";
        div.style.transform = "none";
        return;
      }
      above.set(0, 0, hi[2] + 0.25).add(r.arm.top.position).project(camera);
      div.style.left = ((above.x + 1) / 2 * w) + "px";
      div.style.top = Math.max(4, (1 - above.y) / 2 * h) + "px";
      div.style.transform = "translate(-50%, 0)";
    });
  }

  function setFrame(f) {
    state.f = Math.max(0, Math.min(nFrames - 1, f));
    var k = Math.round(state.f);
    runs.forEach(function (r) {
      placeBodies(r.arm, r.rec, state.f);
      if (r.ghost) { placeBodies(r.ghost, D.ghosts[r.rec.ghost], state.f); }
    });
    slider.value = String(Math.floor(state.f + 1e-9));
    var t = D.time_s[Math.floor(state.f)] + (state.f - Math.floor(state.f)) / fps;
    timeLabel.textContent = "t = " + t.toFixed(3) + " s";
    hook.frame = state.f;
    hook.time_s = t;
    updateReadout(k);
    draw();
  }

  function draw() {
    renderer.render(scene, camera);
    placeLabels();
  }

  function resize() {
    var w = Math.max(320, canvas.parentElement.clientWidth);
    var h = Math.round(Math.min(620, Math.max(300, 0.5 * w)));
    renderer.setSize(w, h, true);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    draw();
  }

  function tick(now) {
    if (state.playing) {
      if (state.last !== null) {
        var f = state.f + (now - state.last) / 1000 * fps * state.speed;
        if (f >= nFrames - 1) { f = nFrames - 1; setPlaying(false); }
        setFrame(f);
      }
      state.last = now;
      window.requestAnimationFrame(tick);
    }
  }

  function setPlaying(on) {
    state.playing = on;
    state.last = null;
    playButton.textContent = on ? "Pause" : "Play";
    if (on) {
      if (state.f >= nFrames - 1) { setFrame(0); }
      window.requestAnimationFrame(tick);
    }
  }

  // ------------------------------------------------------------------ controls
  slider.max = String(nFrames - 1);
  playButton.addEventListener("click", function () { setPlaying(!state.playing); });
  slider.addEventListener("input", function () { setPlaying(false); setFrame(Number(slider.value)); });
  speedSelect.addEventListener("change", function () { state.speed = Number(speedSelect.value); });
  layoutSelect.addEventListener("change", function () { layout = layoutSelect.value; applyLayout(); });
  ghostBox.addEventListener("change", applyLayout);
  controls.addEventListener("change", draw);
  runsBox.textContent = "";
  if (runs.length > 1) {
    runs.forEach(function (r, i) {
      var lab = el("label"), box = el("input");
      box.type = "checkbox";
      box.dataset.run = String(i);
      box.checked = true;
      lab.appendChild(document.createTextNode(" "));
      lab.appendChild(box);
      lab.appendChild(document.createTextNode(" " + runName(r)));
      runsBox.appendChild(document.createTextNode(" "));
      runsBox.appendChild(lab);
    });
  }
  Array.prototype.forEach.call(runsBox.querySelectorAll("input"), function (box) {
    box.addEventListener("change", function () { runs[Number(box.dataset.run)].shown = box.checked; applyLayout(); });
  });
  function showScenarioBoxes() {
    Array.prototype.forEach.call(runsBox.querySelectorAll("input"), function (box) {
      box.parentElement.style.display = runs[Number(box.dataset.run)].rec.scenario === scenarioNow ? "" : "none";
    });
  }
  scenarioSelect.textContent = "";
  scenarios.forEach(function (name) {
    var opt = el("option", name);
    opt.value = String(name);
    opt.selected = name === scenarioNow;
    scenarioSelect.appendChild(opt);
  });
  if (scenarios.length < 2) { scenarioSelect.parentElement.style.display = "none"; }
  function setScenario(name) {
    scenarioNow = name;
    scenarioSelect.value = name;
    showScenarioBoxes();
    applyLayout();
    setFrame(state.f);
  }
  scenarioSelect.addEventListener("change", function () { setScenario(scenarioSelect.value); });
  showScenarioBoxes();
  if (runs.length < 2) { layoutSelect.parentElement.style.display = "none"; }
  if (typeof ResizeObserver !== "undefined") { new ResizeObserver(resize).observe(canvas.parentElement); }

  function vec(v) { return [v.x, v.y, v.z]; }
  function wxyz(q) { return [q.w, q.x, q.y, q.z]; }
  var hook = {
    ready: false, anchored: false, frame: 0, time_s: 0, nFrames: nFrames, fps: fps,
    setFrame: function (k) { setPlaying(false); setFrame(k); return hook.time_s; },
    setLayout: function (name) { layoutSelect.value = name; layout = name; applyLayout(); },
    setScenario: function (name) { setScenario(name); },
    scenario: function () { return scenarioNow; },
    // the drawn body's pose in its arm's frame (the recorded xpos [m], xquat (w, x, y, z))
    pose: function (r, b) { var g = runs[r].arm.bodies[b]; return { pos: vec(g.position), quat: wxyz(g.quaternion) }; },
    ghostPose: function (r, b) { var g = runs[r].ghost.bodies[b]; return { pos: vec(g.position), quat: wxyz(g.quaternion) }; },
    bodies: function (r) { return D.scenes[runs[r].rec.scene].bodies.slice(); }
  };
  window.pumactlReplay = hook;

  buildReadout();
  buildLabels();
  resize();
  applyLayout();
  setFrame(0);
  keepAnchor();
  hook.ready = true;

  // A link to the replay's section (index.html#replay-in-3d) must land on it with the scene
  // drawn: the browser jumps to the anchor while the page is still being laid out (the
  // canvas, the readout table, figures and videos get their sizes later), so jump again
  // once each has its size and after the first frame is drawn, until the reader scrolls.
  function keepAnchor() {
    var id = "";
    try { id = decodeURIComponent(window.location.hash.slice(1)); } catch (e) { return; }
    var target = id ? document.getElementById(id) : null;
    if (!target || !target.contains(root)) { return; }
    var left = false;
    ["wheel", "keydown", "mousedown", "touchstart"].forEach(function (name) {
      window.addEventListener(name, function () { left = true; }, { passive: true });
    });
    function jump() {
      if (left) { return; }
      target.scrollIntoView({ block: "start" });
      hook.anchored = true;
      draw();
    }
    jump();
    window.requestAnimationFrame(jump);
    window.addEventListener("load", jump);
    Array.prototype.forEach.call(document.querySelectorAll("img, video"), function (el) {
      el.addEventListener(el.tagName === "VIDEO" ? "loadedmetadata" : "load", jump);
    });
  }
}());
