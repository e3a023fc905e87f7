// The page script of cssc's HTML reports (src/html/mod.rs embeds it in every page). It reads
// the page's data from its non-executed elements (the JSON description #meta, one base64 blob
// per cloud) and builds the page with DOM calls only: every string from a run is set as
// textContent, links and pictures only to relative paths or embedded PNGs.
//
// The viewer draws the clouds as WebGL2 points: positions quantised to 16 bits over the page's
// bounding box (dequantised in the vertex shader), colour by RGB, by label (the palette, with a
// legend of the classes shown), observed / filled, or by the step that filled a point. Drag to
// orbit, right-drag or shift-drag to pan, wheel or pinch to zoom; the input camera and the
// chosen views are frusta, and clicking one (or its button) looks through it.
//
// `#view=N` in the address opens the page looking through view N (0 is the input camera).
// `#selftest` in the address runs a check after the first frame and writes what it found as
// JSON into <pre id="selftest">: the errors seen, the share of the canvas the cloud covers, how
// much of it changes after an orbit, the points shown, the legend (tests/report.rs).
"use strict";
(function () {
  const errors = [];
  window.addEventListener("error", (e) => errors.push(String(e.message || e)));
  const consoleError = console.error.bind(console);
  console.error = (...a) => {
    errors.push(a.map(String).join(" "));
    consoleError(...a);
  };
  const started = performance.now();
  const meta = JSON.parse(document.getElementById("meta").textContent);

  function el(tag, props, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(props || {})) {
      if (k === "text") e.textContent = v;
      else if (k === "class") e.className = v;
      else if (k === "on") for (const [ev, f] of Object.entries(v)) e.addEventListener(ev, f);
      else e[k] = v;
    }
    for (const k of kids) if (k != null) e.append(k);
    return e;
  }
  // a relative path of the run's files, each segment percent-encoded (never a scheme)
  function relative(p) {
    return String(p).split("/").map(encodeURIComponent).join("/");
  }
  function embedded(src) {
    return String(src).startsWith("data:image/png;base64,") ? src : "";
  }


  function section(s) {
    const box = el("section", {}, el("h2", { text: s.title || "" }));
    if (s.kind === "table") {
      const head = el("tr", {}, ...s.columns.map((c) => el("th", { text: c })));
      const body = s.rows.map((r) => el("tr", {}, ...r.map((c) => el("td", { text: c }))));
      box.append(el("div", { class: "table-wrap" }, el("table", {}, el("thead", {}, head), el("tbody", {}, ...body))));
    } else if (s.kind === "images") {
      box.append(el("div", { class: "figures" }, ...s.images.map((i) =>
        el("figure", {}, el("img", { src: embedded(i.src), alt: i.title }), el("figcaption", { text: i.title })))));
    } else if (s.kind === "files") {
      if (s.images.length) box.append(el("div", { class: "figures" }, ...s.images.map((i) =>
        el("figure", {}, el("img", { src: relative(i.src), alt: i.title, loading: "lazy" }), el("figcaption", { text: i.title })))));
      if (s.links.length) box.append(el("ul", { class: "links" }, ...s.links.map((l) =>
        el("li", {}, el("a", { href: relative(l.href), text: l.title })))));
    } else {
      box.append(el("p", { text: s.text || "" }));
    }
    return box;
  }

  // ---------------------------------------------------------------------------------------
  // small matrix helpers (column-major 4x4, as WebGL takes them)

  function mul(a, b) {
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++)
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  }
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => scale(a, 1 / Math.max(1e-12, Math.hypot(a[0], a[1], a[2])));
  function lookAt(eye, target, up) {
    const z = norm(sub(eye, target));
    const x = norm(cross(up, z));
    const y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
  }
  function perspective(fovy, aspect, n, f) {
    const t = 1 / Math.tan(fovy / 2);
    return new Float32Array([t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (f + n) / (n - f), -1, 0, 0, 2 * f * n / (n - f), 0]);
  }
  // a pinhole camera's projection (OpenCV intrinsics) for GL eye coordinates
  function intrinsics(v, n, f) {
    return new Float32Array([2 * v.fx / v.width, 0, 0, 0, 0, 2 * v.fy / v.height, 0, 0,
      -(2 * v.cx / v.width - 1), 2 * v.cy / v.height - 1, (f + n) / (n - f), -1, 0, 0, 2 * f * n / (n - f), 0]);
  }
  // GL view matrix of an OpenCV camera (x right, y down, z forward) from its world_from_camera
  function viewOf(v) {
    const m = v.world_from_camera;
    const r = [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]]; // columns: axes
    const t = [m[12], m[13], m[14]];
    const s = [1, -1, -1];
    const o = new Float32Array(16);
    for (let i = 0; i < 3; i++) {
      for (let j = 0; j < 3; j++) o[j * 4 + i] = s[i] * r[i][j];
      o[12 + i] = -s[i] * dot(r[i], t);
    }
    o[15] = 1;
    return o;
  }
  function camPoint(v, u, w, d) {
    const m = v.world_from_camera;
    const p = [(u - v.cx) / v.fx * d, (w - v.cy) / v.fy * d, d];
    return [0, 1, 2].map((i) => m[i] * p[0] + m[4 + i] * p[1] + m[8 + i] * p[2] + m[12 + i]);
  }

  // ---------------------------------------------------------------------------------------
  // the viewer

  function makeViewer() {
    const app = el("div", { class: "app" });
    const panel = el("aside", { id: "panel" });
    const stage = el("div", { id: "stage" });
    const canvas = el("canvas", { id: "gl" });
    const hud = el("div", { id: "hud" });
    stage.append(canvas, hud);
    app.append(panel, stage);
    document.body.append(app);
    const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error("this browser has no WebGL2");

    const origin = meta.origin, q = meta.scale;
    const lo = origin, hi = [0, 1, 2].map((k) => origin[k] + q[k] * 65535);
    const centre = scale(add(lo, hi), 0.5);
    const diag = Math.max(1e-3, Math.hypot(...sub(hi, lo)));

    function shader(type, src) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    }
    function program(vs, fs, attrs) {
      const p = gl.createProgram();
      gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
      gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
      attrs.forEach((a, i) => gl.bindAttribLocation(p, i, a));
      gl.linkProgram(p);
      if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
      return p;
    }
    const points = program(`#version 300 es
      in vec3 aQ; in vec3 aC; in float aL; in float aS;
      uniform mat4 uMVP; uniform vec3 uOrigin; uniform vec3 uScale; uniform float uSize;
      uniform int uMode; uniform vec3 uPalette[12]; uniform float uSteps;
      out vec3 vC;
      vec3 hue(float h) { return clamp(abs(mod(h * 6.0 + vec3(0, 4, 2), 6.0) - 3.0) - 1.0, 0.0, 1.0); }
      void main() {
        gl_Position = uMVP * vec4(uOrigin + aQ * uScale, 1.0);
        gl_PointSize = uSize;
        if (uMode == 0) vC = aC;
        else if (uMode == 1) vC = uPalette[min(int(aL), 11)];
        else if (aS < 0.5) vC = vec3(0.62);
        else if (uMode == 2) vC = vec3(1.0, 0.45, 0.12);
        else vC = hue(0.8 * (aS - 1.0) / max(1.0, uSteps - 1.0));
      }`, `#version 300 es
      precision mediump float; in vec3 vC; out vec4 o;
      void main() { o = vec4(vC, 1.0); }`, ["aQ", "aC", "aL", "aS"]);
    const lines = program(`#version 300 es
      in vec3 aP; uniform mat4 uMVP;
      void main() { gl_Position = uMVP * vec4(aP, 1.0); }`, `#version 300 es
      precision mediump float; uniform vec3 uColor; out vec4 o;
      void main() { o = vec4(uColor, 1.0); }`, ["aP"]);
    const loc = (p, n) => gl.getUniformLocation(p, n);

    // the clouds
    const layers = meta.layers.map((l) => {
      const bin = atob(document.getElementById(l.blob).textContent.trim());
      const bytes = new Uint8Array(bin.length);
      for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
      const m = l.shown;
      if (bytes.length !== 11 * m) throw new Error(`${l.name}: ${bytes.length} bytes for ${m} points`);
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      const s = shuffled(bytes, m);
      const parts = [[s.q, 3, gl.UNSIGNED_SHORT, false], [s.rgb, 3, gl.UNSIGNED_BYTE, true],
        [s.label, 1, gl.UNSIGNED_BYTE, false], [s.source, 1, gl.UNSIGNED_BYTE, false]];
      parts.forEach(([data, n, type, normalized], i) => {
        gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
        gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
        gl.enableVertexAttribArray(i);
        gl.vertexAttribPointer(i, n, type, normalized, 0, 0);
      });
      const labels = new Array(12).fill(0);
      for (const c of bytes.subarray(9 * m, 10 * m)) labels[Math.min(c, 11)]++;
      return { ...l, vao, on: l.visible, labels };
    });
    gl.bindVertexArray(null);
    const totalShown = layers.reduce((a, l) => a + l.shown, 0);

    // the points in a fixed random order, so that any prefix is an even sample: while the view
    // moves, a slow device draws a prefix (as many points as keep a frame near 30 ms)
    function shuffled(bytes, m) {
      const order = new Uint32Array(m);
      for (let i = 0; i < m; i++) order[i] = i;
      let x = 2463534242;
      for (let i = m - 1; i > 0; i--) {
        x ^= x << 13; x ^= x >>> 17; x ^= x << 5;
        const j = (x >>> 0) % (i + 1);
        const t = order[i]; order[i] = order[j]; order[j] = t;
      }
      const q = new Uint16Array(3 * m), rgb = new Uint8Array(3 * m);
      const label = new Uint8Array(m), source = new Uint8Array(m);
      const q0 = new Uint16Array(bytes.buffer, 0, 3 * m);
      for (let i = 0; i < m; i++) {
        const k = order[i];
        for (let a = 0; a < 3; a++) {
          q[3 * i + a] = q0[3 * k + a];
          rgb[3 * i + a] = bytes[6 * m + 3 * k + a];
        }
        label[i] = bytes[9 * m + k];
        source[i] = bytes[10 * m + k];
      }
      return { q, rgb, label, source };
    }

    // the frusta: apex, four corners at a depth of the scene's scale
    const views = meta.views || [];
    const frusta = views.map((v) => {
      const d = Math.max(0.15, 0.07 * diag);
      const apex = camPoint(v, v.cx, v.cy, 0);
      const c = [[0, 0], [v.width, 0], [v.width, v.height], [0, v.height]].map(([u, w]) => camPoint(v, u, w, d));
      const seg = [];
      for (let k = 0; k < 4; k++) seg.push(apex, c[k], c[k], c[(k + 1) % 4]);
      const top = camPoint(v, v.cx, -0.15 * v.height, d); // a tick on the image's top edge
      seg.push(c[0], top, top, c[1]);
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(seg.flat()), gl.STATIC_DRAW);
      gl.enableVertexAttribArray(0);
      gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 0, 0);
      gl.bindVertexArray(null);
      return { vao, count: seg.length, apex };
    });

    // state: an orbit about a target, or a view looked through
    const input = views.findIndex((v) => v.input);
    const orbit = { target: centre.slice(), dist: 0.9 * diag, yaw: 0, pitch: 0.35 };
    if (input >= 0) {
      const d = sub(frusta[input].apex, centre);
      orbit.yaw = Math.atan2(d[0], d[2]);
      orbit.pitch = Math.max(-1.4, Math.min(1.4, Math.atan2(d[1], Math.hypot(d[0], d[2])) + 0.25));
    }
    const state = { mode: 0, size: 2, through: -1 };

    // the panel
    const counts = el("div", { id: "stats" });
    panel.append(el("h3", { text: "Clouds" }));
    layers.forEach((l) => {
      const box = el("input", { type: "checkbox", checked: l.on, on: { change: () => { l.on = box.checked; refresh(); } } });
      const n = l.shown === l.points ? `${l.points.toLocaleString("en")} points`
        : `${l.shown.toLocaleString("en")} of ${l.points.toLocaleString("en")} points`;
      panel.append(el("label", {}, box, el("span", { text: l.name }), el("span", { class: "count", text: n })));
    });
    panel.append(counts);
    panel.append(el("h3", { text: "Colour" }));
    const maxSteps = Math.max(0, ...layers.map((l) => l.steps));
    const modes = [["rgb", "colour (RGB)"], ["labels", "labels"], ["source", "observed / filled"], ["step", "the step that filled it"]];
    const select = el("select", { on: { change: () => { state.mode = select.selectedIndex; refresh(); } } },
      ...modes.map(([v, t]) => el("option", { value: v, text: t })));
    panel.append(select);
    panel.append(el("h3", { text: "Point size" }));
    const size = el("input", { type: "range", min: 1, max: 10, step: 1, value: state.size,
      on: { input: () => { state.size = Number(size.value); draw(false); } } });
    panel.append(size);
    const buttons = el("div", { id: "views" });
    if (views.length) {
      panel.append(el("h3", { text: "Views (click one, or its frustum)" }));
      buttons.append(el("button", { text: "orbit", on: { click: () => through(-1) } }));
      views.forEach((v, i) => buttons.append(el("button", { text: v.name, on: { click: () => through(i) } })));
      panel.append(buttons);
    }
    panel.append(el("h3", { text: "Legend" }));
    const legend = el("div", { id: "legend" });
    panel.append(legend);

    function swatch(rgb, text) {
      const i = el("i");
      i.style.background = `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;
      return el("div", {}, i, el("span", { text }));
    }
    function refresh() {
      const on = layers.filter((l) => l.on);
      const shown = on.reduce((s, l) => s + l.shown, 0);
      const all = on.reduce((s, l) => s + l.points, 0);
      counts.textContent = shown === all
        ? `showing ${shown.toLocaleString("en")} points`
        : `showing ${shown.toLocaleString("en")} of ${all.toLocaleString("en")} points (subsampled evenly: at most ${meta.cap.toLocaleString("en")} a page)`;
      legend.replaceChildren();
      if (state.mode === 1) {
        for (let c = 0; c < 12; c++)
          if (on.some((l) => l.labels[c] > 0)) legend.append(swatch(meta.palette[c], meta.classes[c]));
      } else if (state.mode >= 2) {
        legend.append(swatch([158, 158, 158], "observed (the input)"));
        if (state.mode === 2) legend.append(swatch([255, 115, 31], "filled by the completion"));
        else for (let s = 1; s <= maxSteps; s++) legend.append(swatch(hueRgb(0.8 * (s - 1) / Math.max(1, maxSteps - 1)), `filled at step ${s}`));
      } else {
        legend.append(el("span", { class: "count", text: "each point's own colour" }));
      }
      buttons.querySelectorAll("button").forEach((b, i) => b.classList.toggle("on", i - 1 === state.through));
      draw();
    }
    function hueRgb(h) {
      return [0, 4, 2].map((o) => Math.round(255 * Math.min(1, Math.max(0, Math.abs(((h * 6 + o) % 6) - 3) - 1))));
    }

    // the matrices of the current view
    function matrices() {
      const w = canvas.width, h = canvas.height;
      if (state.through >= 0) {
        const v = views[state.through];
        // the largest viewport of the camera's aspect
        const a = v.width / v.height;
        const vw = Math.min(w, h * a), vh = vw / a;
        return { mvp: mul(intrinsics(v, 0.02 * diag, 10 * diag), viewOf(v)), vp: [(w - vw) / 2, (h - vh) / 2, vw, vh] };
      }
      const o = orbit;
      const eye = add(o.target, scale([Math.cos(o.pitch) * Math.sin(o.yaw), Math.sin(o.pitch), Math.cos(o.pitch) * Math.cos(o.yaw)], o.dist));
      // the narrower side keeps a 0.9 rad field of view (a phone held upright sees the room whole)
      const fovy = w >= h ? 0.9 : 2 * Math.atan(Math.tan(0.45) * h / w);
      return { mvp: mul(perspective(fovy, w / h, 0.01 * o.dist, 10 * diag + o.dist), lookAt(eye, o.target, [0, 1, 0])), vp: [0, 0, w, h], eye };
    }
    function resize() {
      const dpr = Math.min(2, window.devicePixelRatio || 1);
      const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
      if (canvas.width !== w || canvas.height !== h) {
        canvas.width = w;
        canvas.height = h;
      }
    }
    // while the view moves: draw at most `budget` points (all where the device keeps up)
    let budget = Infinity, raf = 0, idle = 0;
    function moving() {
      if (raf) return;
      raf = requestAnimationFrame(() => {
        raf = 0;
        const t = performance.now();
        draw(true);
        gl.finish();
        const dt = performance.now() - t;
        const drawn = Math.min(budget, totalShown);
        if (dt > 40) budget = Math.max(20000, Math.floor(drawn * 30 / dt));
        else if (dt < 15 && budget < totalShown) budget = Math.min(totalShown, Math.floor(drawn * 1.5));
        clearTimeout(idle);
        idle = setTimeout(() => draw(false), 180);
      });
    }
    function draw(fast) {
      resize();
      const m = matrices();
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(0.118, 0.118, 0.133, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.viewport(...m.vp.map(Math.round));
      gl.enable(gl.DEPTH_TEST);
      gl.useProgram(points);
      gl.uniformMatrix4fv(loc(points, "uMVP"), false, m.mvp);
      gl.uniform3fv(loc(points, "uOrigin"), origin);
      gl.uniform3fv(loc(points, "uScale"), q);
      gl.uniform1f(loc(points, "uSize"), state.size);
      gl.uniform1i(loc(points, "uMode"), state.mode);
      gl.uniform3fv(loc(points, "uPalette"), meta.palette.flat().map((c) => c / 255));
      gl.uniform1f(loc(points, "uSteps"), maxSteps);
      const part = fast && budget < totalShown ? budget / totalShown : 1;
      for (const l of layers) {
        if (!l.on) continue;
        gl.bindVertexArray(l.vao);
        gl.drawArrays(gl.POINTS, 0, Math.ceil(l.shown * part));
      }
      gl.useProgram(lines);
      gl.uniformMatrix4fv(loc(lines, "uMVP"), false, m.mvp);
      frusta.forEach((f, i) => {
        if (i === state.through) return;
        gl.uniform3fv(loc(lines, "uColor"), views[i].input ? [1, 1, 1] : [1, 0.55, 0.15]);
        gl.bindVertexArray(f.vao);
        gl.drawArrays(gl.LINES, 0, f.count);
      });
      gl.bindVertexArray(null);
      hud.textContent = state.through >= 0 ? `looking through ${views[state.through].name} (drag to orbit again)`
        : "drag: orbit · right-drag or shift-drag: pan · wheel or pinch: zoom · click a frustum: look through it";
    }
    function through(i) {
      if (i < 0 && state.through >= 0) {
        // orbit on from the camera looked through
        const v = views[state.through];
        const eye = frusta[state.through].apex;
        const fwd = norm(sub(camPoint(v, v.cx, v.cy, 1), eye));
        const d = Math.max(0.2 * diag, dot(sub(centre, eye), fwd));
        orbit.target = add(eye, scale(fwd, d));
        orbit.dist = d;
        const back = scale(fwd, -1);
        orbit.yaw = Math.atan2(back[0], back[2]);
        orbit.pitch = Math.asin(Math.max(-1, Math.min(1, back[1])));
      }
      state.through = i;
      refresh();
    }
    // the frustum whose apex is nearest a click, within 20 pixels
    function pick(x, y) {
      const m = matrices();
      const dpr = canvas.width / canvas.clientWidth;
      let best = -1, bd = 20 * dpr;
      frusta.forEach((f, i) => {
        const p = f.apex, M = m.mvp;
        const c = [0, 1, 2, 3].map((r) => M[r] * p[0] + M[4 + r] * p[1] + M[8 + r] * p[2] + M[12 + r]);
        if (c[3] <= 0) return;
        const sx = m.vp[0] + (c[0] / c[3] * 0.5 + 0.5) * m.vp[2];
        const sy = canvas.height - (m.vp[1] + (c[1] / c[3] * 0.5 + 0.5) * m.vp[3]);
        const d = Math.hypot(sx - x * dpr, sy - y * dpr);
        if (d < bd) { bd = d; best = i; }
      });
      return best;
    }

    // input: pointers (mouse, touch, pen), wheel
    const down = new Map();
    let moved = 0;
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    canvas.addEventListener("pointerdown", (e) => {
      canvas.setPointerCapture(e.pointerId);
      down.set(e.pointerId, { x: e.clientX, y: e.clientY, pan: e.button !== 0 || e.shiftKey });
      moved = 0;
    });
    canvas.addEventListener("pointermove", (e) => {
      const p = down.get(e.pointerId);
      if (!p) return;
      const dx = e.clientX - p.x, dy = e.clientY - p.y;
      moved += Math.abs(dx) + Math.abs(dy);
      if (state.through >= 0 && moved > 4) through(-1);
      if (down.size === 2) {
        // two fingers: pinch zooms, moving them together pans
        const before = gap();
        p.x = e.clientX;
        p.y = e.clientY;
        const after = gap();
        if (before > 0 && after > 0) orbit.dist *= before / after;
        panBy(dx / 2, dy / 2);
      } else if (p.pan) {
        p.x = e.clientX;
        p.y = e.clientY;
        panBy(dx, dy);
      } else {
        p.x = e.clientX;
        p.y = e.clientY;
        orbit.yaw -= dx * 0.006;
        orbit.pitch = Math.max(-1.5, Math.min(1.5, orbit.pitch + dy * 0.006));
      }
      moving();
    });
    function gap() {
      const [a, b] = [...down.values()];
      return Math.hypot(a.x - b.x, a.y - b.y);
    }
    // move the target with the drag: the scene follows the pointer
    function panBy(dx, dy) {
      const f = orbit.dist * 1.6 / Math.max(1, canvas.clientHeight);
      const right = [Math.cos(orbit.yaw), 0, -Math.sin(orbit.yaw)];
      orbit.target = add(orbit.target, add(scale(right, -dx * f), [0, dy * f, 0]));
    }
    const up = (e) => {
      const was = down.get(e.pointerId);
      down.delete(e.pointerId);
      if (was && moved <= 4 && down.size === 0) {
        const r = canvas.getBoundingClientRect();
        const i = pick(e.clientX - r.left, e.clientY - r.top);
        if (i >= 0) through(i);
      }
    };
    canvas.addEventListener("pointerup", up);
    canvas.addEventListener("pointercancel", up);
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      if (state.through >= 0) through(-1);
      orbit.dist = Math.max(0.01 * diag, Math.min(20 * diag, orbit.dist * Math.exp(e.deltaY * 0.0012)));
      moving();
    }, { passive: false });
    window.addEventListener("resize", () => draw(false));
    refresh();
    const firstFrame = performance.now();
    return { gl, canvas, draw, layers, orbit, legend, counts, refresh, firstFrame, state, through };
  }

  // ---------------------------------------------------------------------------------------

  function selftest() {
    const out = { errors, webgl: !!viewer };
    if (viewer) {
      const { gl, canvas } = viewer;
      const read = () => {
        viewer.draw();
        const px = new Uint8Array(canvas.width * canvas.height * 4);
        gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
        return px;
      };
      const bg = [30, 30, 34];
      const a = read();
      let cloud = 0;
      for (let i = 0; i < a.length; i += 4)
        if (Math.abs(a[i] - bg[0]) + Math.abs(a[i + 1] - bg[1]) + Math.abs(a[i + 2] - bg[2]) > 6) cloud++;
      viewer.orbit.yaw += 0.7;
      const b = read();
      let changed = 0;
      for (let i = 0; i < a.length; i += 4) if (a[i] !== b[i] || a[i + 1] !== b[i + 1] || a[i + 2] !== b[i + 2]) changed++;
      const n = a.length / 4;
      viewer.state.mode = 1;
      viewer.refresh();
      out.legend = [...viewer.legend.querySelectorAll("span")].map((s) => s.textContent);
      viewer.state.mode = 0;
      viewer.refresh();
      // the time of a frame (drawn and finished), over five orbit steps
      const t0 = performance.now();
      for (let k = 0; k < 5; k++) {
        viewer.orbit.yaw += 0.05;
        viewer.draw();
        gl.finish();
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
      }
      out.frame_ms = (performance.now() - t0) / 5;
      out.share = cloud / n;
      out.changed = changed / n;
      out.canvas = [canvas.width, canvas.height];
      out.layers = viewer.layers.map((l) => ({ name: l.name, shown: l.shown, points: l.points, visible: l.on }));
      out.stats = viewer.counts.textContent;
      out.load_ms = viewer.firstFrame;
      out.setup_ms = viewer.firstFrame - started;
    }
    out.sections = document.querySelectorAll("main.sections section").length;
    out.links = [...document.querySelectorAll("a")].map((a) => a.getAttribute("href"));
    out.images = [...document.querySelectorAll("img")].map((i) => i.getAttribute("src").slice(0, 40));
    out.text = document.body.innerText.slice(0, 20000);
    document.body.append(el("pre", { id: "selftest", text: JSON.stringify(out) }));
  }
  // ---------------------------------------------------------------------------------------
  // the page: its title, the viewer, the sections below (run last, once every helper exists)

  document.body.append(el("header", {}, el("h1", { text: meta.title })));
  var viewer = null;
  try {
    if (document.body.classList.contains("viewer")) viewer = makeViewer();
  } catch (e) {
    errors.push("viewer: " + e);
    document.body.append(el("p", { class: "error", text: "The 3-D viewer could not start: " + e }));
  }
  const below = el("main", { class: "sections" });
  for (const s of meta.sections || []) below.append(section(s));
  document.body.append(below);
  // `#view=N` opens looking through view N (0: the input camera)
  const look = location.hash.match(/^#view=(\d+)$/);
  if (look && viewer && Number(look[1]) < (meta.views || []).length) viewer.through(Number(look[1]));
  if (location.hash === "#selftest") selftest();
})();
