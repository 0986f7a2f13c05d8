// The report viewer (pipeline/eval/report/html.py): one image at a time, shared zoom and pan,
// exposure, relative-error view. Pixels come from view/<key>.js scripts (float16 RGB) that call
// IRF_DATA; the tone map and the error are those of pipeline.imaging.tonemap and
// pipeline.eval.metrics.relative_error_image.
"use strict";
(function () {
  const P = IRF_PAGE;
  const W = P.width, H = P.height;
  const view = document.getElementById("view");
  const pixels = document.getElementById("pixels");
  const ctx = view.getContext("2d");
  const pctx = pixels.getContext("2d");
  pixels.width = W; pixels.height = H;
  const byKey = new Map(P.entries.map((e, i) => [e.key, Object.assign({index: i}, e)]));
  const data = new Map();     // key -> Float32Array (W * H * 3)
  const waiting = new Map();  // key -> [resolve...]
  const state = {key: P.entries.length ? P.entries[0].key : null, exposure: 0, error: false,
                 zoom: 1, x: 0, y: 0};

  // float16 -> float32 for every bit pattern, once.
  const HALF = new Float32Array(65536);
  for (let h = 0; h < 65536; h++) {
    const s = h & 0x8000 ? -1 : 1, e = (h >> 10) & 0x1f, m = h & 0x3ff;
    HALF[h] = e === 0 ? s * m * Math.pow(2, -24)
      : e === 31 ? (m ? NaN : s * Infinity) : s * (1 + m / 1024) * Math.pow(2, e - 15);
  }

  window.IRF_DATA = function (key, w, h, b64) {
    const bin = atob(b64);
    const u16 = new Uint16Array(bin.length >> 1);
    for (let i = 0; i < u16.length; i++) {
      u16[i] = bin.charCodeAt(2 * i) | (bin.charCodeAt(2 * i + 1) << 8);
    }
    const f = new Float32Array(u16.length);
    for (let i = 0; i < f.length; i++) f[i] = HALF[u16[i]];
    data.set(key, f);
    for (const done of waiting.get(key) || []) done(f);
    waiting.delete(key);
  };

  function load(key) {
    if (data.has(key)) return Promise.resolve(data.get(key));
    return new Promise(function (resolve) {
      if (!waiting.has(key)) {
        waiting.set(key, []);
        const s = document.createElement("script");
        s.src = P.view_dir + "/" + encodeURIComponent(key) + ".js";
        document.head.appendChild(s);
      }
      waiting.get(key).push(resolve);
    });
  }

  const srgb = x => x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055;
  const [LR, LG, LB] = P.luminance;
  const BAD = P.nonfinite_rgb;

  function toneMap(f, out) {
    const k = Math.pow(2, state.exposure);
    for (let i = 0, j = 0; i < W * H; i++, j += 3) {
      let r = f[j], g = f[j + 1], b = f[j + 2];
      const o = 4 * i;
      if (!isFinite(r) || !isFinite(g) || !isFinite(b)) {
        out[o] = BAD[0]; out[o + 1] = BAD[1]; out[o + 2] = BAD[2]; out[o + 3] = 255; continue;
      }
      r = Math.max(r * k, 0); g = Math.max(g * k, 0); b = Math.max(b * k, 0);
      const d = 1 + r * LR + g * LG + b * LB;
      out[o] = Math.round(srgb(Math.min(r / d, 1)) * 255);
      out[o + 1] = Math.round(srgb(Math.min(g / d, 1)) * 255);
      out[o + 2] = Math.round(srgb(Math.min(b / d, 1)) * 255);
      out[o + 3] = 255;
    }
  }

  const E = P.error, LO = Math.log10(E.lo), HI = Math.log10(E.hi), N = E.lut.length;
  function errorMap(f, ref, out) {
    for (let i = 0, j = 0; i < W * H; i++, j += 3) {
      let e = 0, bad = false;
      for (let c = 0; c < 3; c++) {
        const d = f[j + c] - ref[j + c];
        if (!isFinite(f[j + c])) bad = true;
        e += d * d / (ref[j + c] * ref[j + c] + E.epsilon);
      }
      const o = 4 * i;
      let col;
      if (bad || !isFinite(e)) col = BAD;
      else {
        const t = e / 3 <= E.lo ? 0 : (Math.log10(e / 3) - LO) / (HI - LO);
        col = E.lut[Math.max(0, Math.min(N - 1, Math.round(t * (N - 1))))];
      }
      out[o] = col[0]; out[o + 1] = col[1]; out[o + 2] = col[2]; out[o + 3] = 255;
    }
  }

  function fit() {
    const vp = view.parentElement.getBoundingClientRect();
    view.width = Math.max(1, Math.floor(vp.width));
    view.height = Math.max(1, Math.floor(vp.height));
    state.zoom = Math.min(view.width / W, view.height / H);
    state.x = (view.width - W * state.zoom) / 2;
    state.y = (view.height - H * state.zoom) / 2;
  }

  function draw() {
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#222";
    ctx.fillRect(0, 0, view.width, view.height);
    ctx.imageSmoothingEnabled = false;
    ctx.setTransform(state.zoom, 0, 0, state.zoom, state.x, state.y);
    ctx.drawImage(pixels, 0, 0);
    view.dataset.zoom = state.zoom.toFixed(4);
    view.dataset.pan = state.x.toFixed(1) + "," + state.y.toFixed(1);
    document.getElementById("zoom-value").textContent = "zoom " + state.zoom.toFixed(2) + "x";
  }

  let pending = 0;
  async function show() {
    const e = byKey.get(state.key);
    if (!e) return;
    const ticket = ++pending;
    const err = state.error && e.kind === "method";
    const [f, ref] = await Promise.all([load(e.key), err ? load(e.reference) : null]);
    if (ticket !== pending) return;  // a later flip won
    const img = pctx.createImageData(W, H);
    if (err) errorMap(f, ref, img.data); else toneMap(f, img.data);
    pctx.putImageData(img, 0, 0);
    view.dataset.shown = e.key;
    view.dataset.mode = err ? "error" : "image";
    view.dataset.exposure = String(state.exposure);
    document.getElementById("shown-label").textContent = e.label + (err ? ": relative error" : "");
    const table = document.getElementById("numbers");
    table.replaceChildren(...e.numbers.map(function (row) {
      const tr = document.createElement("tr");
      const th = document.createElement("th"); th.textContent = row[0];
      const td = document.createElement("td"); td.textContent = row[1];
      tr.append(th, td);
      return tr;
    }));
    for (const b of document.querySelectorAll(".tab")) {
      b.classList.toggle("active", b.dataset.key === e.key);
    }
    document.getElementById("colorbar-box").hidden = !err;
    draw();
    // The neighbours, so that the next flip is instant.
    for (const d of [-1, 1]) {
      const n = P.entries[(e.index + d + P.entries.length) % P.entries.length];
      if (n) load(n.key);
    }
  }

  function select(index) {
    const n = P.entries.length;
    if (!n) return;
    state.key = P.entries[((index % n) + n) % n].key;
    show();
  }

  function zoomAt(factor, cx, cy) {
    const z = Math.max(0.05, Math.min(256, state.zoom * factor));
    state.x = cx - (cx - state.x) * z / state.zoom;
    state.y = cy - (cy - state.y) * z / state.zoom;
    state.zoom = z;
    draw();
  }

  function setExposure(v) {
    state.exposure = Math.max(-8, Math.min(8, v));
    document.getElementById("exposure").value = String(state.exposure);
    document.getElementById("exposure-value").textContent = String(state.exposure);
    show();
  }

  document.addEventListener("keydown", function (ev) {
    if (ev.target instanceof HTMLInputElement && ev.target.type === "range") return;
    const i = byKey.get(state.key).index;
    const k = ev.key;
    if (k === "ArrowDown" || k === "j") select(i + 1);
    else if (k === "ArrowUp" || k === "k") select(i - 1);
    else if (k >= "1" && k <= "9") select(Number(k) - 1);
    else if (k === "x") { state.error = !state.error; document.getElementById("error").checked = state.error; show(); }
    else if (k === "e") setExposure(state.exposure + 0.5);
    else if (k === "E") setExposure(state.exposure - 0.5);
    else if (k === "+" || k === "=") zoomAt(2, view.width / 2, view.height / 2);
    else if (k === "-") zoomAt(0.5, view.width / 2, view.height / 2);
    else if (k === "0") { fit(); draw(); }
    else return;
    ev.preventDefault();
  });
  for (const b of document.querySelectorAll(".tab")) {
    b.addEventListener("click", () => { state.key = b.dataset.key; show(); });
  }
  document.getElementById("exposure").addEventListener("input",
    ev => setExposure(Number(ev.target.value)));
  document.getElementById("error").addEventListener("change",
    ev => { state.error = ev.target.checked; show(); });
  view.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    const r = view.getBoundingClientRect();
    zoomAt(ev.deltaY < 0 ? 1.25 : 0.8, ev.clientX - r.left, ev.clientY - r.top);
  }, {passive: false});
  let drag = null;
  view.addEventListener("mousedown", ev => { drag = [ev.clientX, ev.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", function (ev) {
    const r = view.getBoundingClientRect();
    const px = Math.floor((ev.clientX - r.left - state.x) / state.zoom);
    const py = Math.floor((ev.clientY - r.top - state.y) / state.zoom);
    const f = data.get(state.key);
    if (f && px >= 0 && py >= 0 && px < W && py < H) {
      const j = 3 * (py * W + px);
      document.getElementById("pixel-value").textContent =
        "(" + px + ", " + py + "): " + [f[j], f[j + 1], f[j + 2]].map(v => v.toPrecision(4)).join(" ");
    }
    if (!drag) return;
    state.x += ev.clientX - drag[0]; state.y += ev.clientY - drag[1];
    drag = [ev.clientX, ev.clientY];
    draw();
  });
  window.addEventListener("resize", function () { fit(); draw(); });

  const bar = document.getElementById("colorbar").getContext("2d");
  for (let i = 0; i < 256; i++) {
    const c = E.lut[Math.round(i / 255 * (N - 1))];
    bar.fillStyle = "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")";
    bar.fillRect(i, 0, 1, 12);
  }
  fit();
  window.IRF_STATE = state;
  show();
})();
