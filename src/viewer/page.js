// kinirl viewer: draws a traced training step or a prediction from the JSON in #viewer-data
// (written by src/viewer/mod.rs). Plain script, no libraries, nothing fetched.
//
// Cells are (x, y) = (row, column), row 0 at the top, as everywhere in kinirl. Maps are
// row-major little-endian f32 arrays, base64-encoded.
"use strict";
(function () {
  const errors = [];
  window.addEventListener("error", (e) => errors.push(String(e.message)));
  document.addEventListener("securitypolicyviolation", (e) =>
    errors.push("blocked by the content security policy: " + e.violatedDirective + " " + e.blockedURI));

  const DATA = JSON.parse(document.getElementById("viewer-data").textContent);
  const ROWS = DATA.rows;
  const COLS = DATA.cols;
  const FRAMES = DATA.frames;
  const $ = (id) => document.getElementById(id);

  // ---- colour maps -------------------------------------------------------------------------
  // Viridis at the nine stops kinirl's PNGs use (src/viz.rs); cividis (plotly's stops); and
  // ColorBrewer's purple-orange for signed maps. All three are readable with colour blindness.
  const CMAPS = {
    viridis: [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
      [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]],
    cividis: [[0, 32, 76], [0, 42, 102], [0, 52, 110], [39, 63, 108], [60, 74, 107], [76, 85, 107],
      [91, 95, 109], [104, 106, 112], [117, 117, 117], [131, 129, 120], [146, 140, 120],
      [161, 152, 118], [176, 165, 114], [192, 177, 109], [209, 191, 102], [225, 204, 92],
      [243, 219, 79], [255, 233, 69]],
  };
  const DIVERGING = [[127, 59, 8], [179, 88, 6], [224, 130, 20], [253, 184, 99], [254, 224, 182],
    [247, 247, 247], [216, 218, 235], [178, 171, 210], [128, 115, 172], [84, 39, 136], [45, 0, 75]];
  const NAN_COLOUR = [255, 0, 255];
  const LOG_EPS = 1e-3; // as the PNGs' Scale::Log(1e-3)

  function ramp(stops, t) {
    if (!Number.isFinite(t)) return NAN_COLOUR;
    const u = Math.min(1, Math.max(0, t)) * (stops.length - 1);
    const i = Math.min(stops.length - 2, Math.floor(u));
    const f = u - i;
    return [0, 1, 2].map((k) => Math.round(stops[i][k] * (1 - f) + stops[i + 1][k] * f));
  }

  // A map's scale: value -> [0, 1], and back for the legend's ticks.
  function makeScale(kind, values) {
    let lo = Infinity;
    let hi = -Infinity;
    for (const v of values) {
      if (Number.isFinite(v)) {
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
    if (lo > hi) { lo = 0; hi = 0; }
    let f = (v) => v;
    let inv = (u) => u;
    if (kind === "unit") { lo = 0; hi = 1; }
    if (kind === "log") {
      f = (v) => Math.log(v + LOG_EPS);
      inv = (u) => Math.exp(u) - LOG_EPS;
      lo = f(lo);
      hi = f(hi);
    }
    if (kind === "diverging") {
      const m = Math.max(Math.abs(lo), Math.abs(hi));
      lo = -m;
      hi = m;
    }
    const flat = !(hi > lo);
    const span = flat ? 1 : hi - lo;
    return {
      kind, flat, lo, hi,
      stops: () => (kind === "diverging" ? DIVERGING : CMAPS[state.cmap]),
      t: (v) => (f(v) - lo) / span,
      value: (t) => inv(lo + t * span),
    };
  }

  // [min, max] of an array (without spreading it into arguments: a long run has many steps).
  const extent = (values) => values.reduce(([lo, hi], v) => [Math.min(lo, v), Math.max(hi, v)], [Infinity, -Infinity]);

  function fmt(v) {
    if (v === null || v === undefined) return "—";
    if (typeof v === "boolean") return v ? "yes" : "no";
    if (typeof v !== "number") return String(v);
    if (!Number.isFinite(v)) return String(v);
    if (v === 0) return "0";
    const a = Math.abs(v);
    return a >= 1e-3 && a < 1e5 ? String(Number(v.toPrecision(5))) : v.toExponential(4);
  }

  function decode(b64) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }

  // Decoded maps of a frame, by name (decoded on first use).
  const decoded = new Map();
  function frameMaps(i) {
    if (!decoded.has(i)) {
      const maps = {};
      for (const m of FRAMES[i].maps) {
        const values = decode(m.data);
        maps[m.name] = { meta: m, values, scale: makeScale(m.scale, values) };
      }
      decoded.set(i, maps);
    }
    return decoded.get(i);
  }

  // ---- state -------------------------------------------------------------------------------
  const MAP_LIST = FRAMES[0].maps.map((m) => ({ name: m.name, title: m.title, group: m.group }));
  const POLICY = DATA.actions.map((a) => Object.assign({ map: "policy_" + a.name }, a));
  const HAS_POLICY = POLICY.every((a) => MAP_LIST.some((m) => m.name === a.map));
  const state = {
    frame: 0,
    main: MAP_LIST.some((m) => m.name === "reward") ? "reward" : MAP_LIST[0].name,
    cmap: "viridis",
    hover: null,
    pin: null,
    arrows: HAS_POLICY,
    paths: {},
  };
  for (const p of FRAMES[0].paths) state.paths[p.name] = true;
  const cell = () => state.hover || state.pin;

  // ---- drawing helpers ---------------------------------------------------------------------
  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }
  const SVG_NS = "http://www.w3.org/2000/svg"; // a namespace name, not a resource
  function svg(tag, attrs, text) {
    const e = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function paint(canvas, entry) {
    const ctx = canvas.getContext("2d");
    const img = ctx.createImageData(COLS, ROWS);
    if (entry) {
      const stops = entry.scale.stops();
      for (let i = 0; i < ROWS * COLS; i++) {
        const c = ramp(stops, entry.scale.t(entry.values[i]));
        img.data[4 * i] = c[0];
        img.data[4 * i + 1] = c[1];
        img.data[4 * i + 2] = c[2];
        img.data[4 * i + 3] = 255;
      }
    }
    ctx.putImageData(img, 0, 0);
  }

  function legend(box, entry) {
    box.textContent = "";
    if (!entry) return;
    const s = entry.scale;
    const bar = el("canvas", { width: 256, height: 1 });
    const ctx = bar.getContext("2d");
    const img = ctx.createImageData(256, 1);
    for (let i = 0; i < 256; i++) {
      const c = ramp(s.stops(), i / 255);
      img.data.set([c[0], c[1], c[2], 255], 4 * i);
    }
    ctx.putImageData(img, 0, 0);
    box.append(bar);
    const ticks = el("div", { class: "ticks" });
    for (const t of [0, 0.25, 0.5, 0.75, 1]) {
      ticks.append(el("span", {}, s.flat ? (t === 0 ? fmt(s.value(0)) : "") : fmt(s.value(t))));
    }
    box.append(ticks);
    const how = {
      linear: "linear from the map's minimum to its maximum",
      log: "logarithmic, ln(v + 0.001), from the minimum to the maximum",
      diverging: "symmetric about 0 (orange below, purple above)",
      unit: "fixed from 0 to 1",
    }[s.kind];
    box.append(el("div", { class: "caption" }, entry.meta.title + ": " + (s.flat ? "constant" : how)));
  }

  // ---- the main view -----------------------------------------------------------------------
  const CELL_PX = Math.max(2, Math.floor(480 / Math.max(ROWS, COLS)));
  const heat = $("heat");
  const overlay = $("overlay");
  heat.width = COLS;
  heat.height = ROWS;
  heat.style.width = COLS * CELL_PX + "px";
  heat.style.height = ROWS * CELL_PX + "px";
  overlay.width = COLS * CELL_PX;
  overlay.height = ROWS * CELL_PX;

  const PATH_STYLE = {
    past: { colour: "#d55e00", dash: [] },
    future: { colour: "#ffffff", dash: [] },
    sampled: { colours: ["#56b4e9", "#f0e442", "#009e73", "#cc79a7", "#e69f00"], dash: [5, 3] },
  };
  function pathColour(p, k) {
    const s = PATH_STYLE[p.kind];
    return s.colour || s.colours[k % s.colours.length];
  }

  function centre(x, y) {
    return [(y + 0.5) * CELL_PX, (x + 0.5) * CELL_PX];
  }

  function drawOverlay() {
    const ctx = overlay.getContext("2d");
    ctx.clearRect(0, 0, overlay.width, overlay.height);
    const maps = frameMaps(state.frame);
    if (state.arrows && HAS_POLICY) {
      // The mean move E[(dx, dy)] under π(·|s) on a coarse lattice; a full-length arrow is a
      // deterministic policy, a dot a uniform one.
      const k = Math.max(1, Math.round(Math.max(ROWS, COLS) / 20));
      ctx.lineCap = "round";
      for (let x = Math.floor(k / 2); x < ROWS; x += k) {
        for (let y = Math.floor(k / 2); y < COLS; y += k) {
          let dx = 0;
          let dy = 0;
          for (const a of POLICY) {
            const p = maps[a.map].values[x * COLS + y];
            dx += p * a.dx;
            dy += p * a.dy;
          }
          const [cx, cy] = centre(x, y);
          const len = 0.9 * k * CELL_PX;
          const ex = cx + dy * len;
          const ey = cy + dx * len;
          for (const [colour, width] of [["rgba(0,0,0,0.7)", 3], ["#ffffff", 1.2]]) {
            ctx.strokeStyle = colour;
            ctx.lineWidth = width;
            ctx.beginPath();
            ctx.moveTo(cx, cy);
            ctx.lineTo(ex, ey);
            const ang = Math.atan2(ey - cy, ex - cx);
            const head = Math.min(4, Math.hypot(ex - cx, ey - cy) * 0.5);
            ctx.moveTo(ex, ey);
            ctx.lineTo(ex - head * Math.cos(ang - 0.5), ey - head * Math.sin(ang - 0.5));
            ctx.moveTo(ex, ey);
            ctx.lineTo(ex - head * Math.cos(ang + 0.5), ey - head * Math.sin(ang + 0.5));
            ctx.stroke();
          }
        }
      }
    }
    let sampled = 0;
    for (const p of FRAMES[state.frame].paths) {
      const k = p.kind === "sampled" ? sampled++ : 0;
      if (!state.paths[p.name] || p.cells.length === 0) continue;
      for (const [colour, width] of [["rgba(0,0,0,0.8)", 4], [pathColour(p, k), 2]]) {
        ctx.strokeStyle = colour;
        ctx.lineWidth = width;
        ctx.setLineDash(PATH_STYLE[p.kind].dash);
        ctx.beginPath();
        p.cells.forEach(([x, y], i) => {
          const [cx, cy] = centre(x, y);
          if (i === 0) ctx.moveTo(cx, cy); else ctx.lineTo(cx, cy);
        });
        if (p.cells.length === 1) ctx.lineTo(centre(...p.cells[0])[0] + 0.1, centre(...p.cells[0])[1]);
        ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    for (const [c, colour, width] of [[state.pin, "#ffffff", 3], [state.hover, "#ffffff", 1.5]]) {
      if (!c) continue;
      ctx.strokeStyle = "#000000";
      ctx.lineWidth = width + 2;
      ctx.strokeRect(c[1] * CELL_PX - 1, c[0] * CELL_PX - 1, CELL_PX + 2, CELL_PX + 2);
      ctx.strokeStyle = colour;
      ctx.lineWidth = width;
      ctx.strokeRect(c[1] * CELL_PX - 1, c[0] * CELL_PX - 1, CELL_PX + 2, CELL_PX + 2);
    }
  }

  function drawMain() {
    const entry = frameMaps(state.frame)[state.main];
    paint(heat, entry);
    legend($("legend"), entry);
    drawOverlay();
    for (const f of document.querySelectorAll("#maps figure")) {
      f.classList.toggle("selected", f.dataset.map === state.main);
    }
    for (const r of document.querySelectorAll("#readout-table tr[data-map]")) {
      r.classList.toggle("current", r.dataset.map === state.main);
    }
  }

  function cellAt(canvas, e) {
    const r = canvas.getBoundingClientRect();
    const y = Math.floor(((e.clientX - r.left) / r.width) * COLS);
    const x = Math.floor(((e.clientY - r.top) / r.height) * ROWS);
    return x >= 0 && x < ROWS && y >= 0 && y < COLS ? [x, y] : null;
  }

  function hoverable(canvas) {
    canvas.addEventListener("mousemove", (e) => { state.hover = cellAt(canvas, e); showCell(); });
    canvas.addEventListener("mouseleave", () => { state.hover = null; showCell(); });
  }

  // ---- thumbnails --------------------------------------------------------------------------
  const thumbs = {};
  function buildThumbnails() {
    const groups = [];
    for (const m of MAP_LIST) if (!groups.includes(m.group)) groups.push(m.group);
    for (const g of groups) {
      const panel = el("div", { class: "group-panel" });
      panel.append(el("h2", {}, g));
      const row = el("div", { class: "thumbs" });
      for (const m of MAP_LIST.filter((m) => m.group === g)) {
        const fig = el("figure", { "data-map": m.name, title: "click to show " + m.title + " above" });
        const c = el("canvas", { width: COLS, height: ROWS });
        const cap = el("figcaption");
        cap.append(el("div", {}, m.title));
        const range = el("div", { class: "range" });
        cap.append(range);
        fig.append(c, cap);
        fig.addEventListener("click", () => selectMap(m.name));
        hoverable(c);
        row.append(fig);
        thumbs[m.name] = { canvas: c, range };
      }
      panel.append(row);
      $("maps").append(panel);
    }
  }

  function drawThumbnails() {
    const maps = frameMaps(state.frame);
    for (const [name, t] of Object.entries(thumbs)) {
      const entry = maps[name];
      paint(t.canvas, entry);
      const s = entry && entry.scale;
      if (!s) t.range.textContent = "—";
      else if (s.flat) t.range.textContent = "constant " + fmt(s.value(0));
      else t.range.textContent = fmt(s.value(0)) + " … " + fmt(s.value(1));
    }
  }

  function selectMap(name) {
    state.main = name;
    $("map-select").value = name;
    drawMain();
  }

  // ---- the readout -------------------------------------------------------------------------
  function buildReadout() {
    const table = $("readout-table");
    let group = null;
    for (const m of MAP_LIST) {
      if (m.group !== group) {
        group = m.group;
        const tr = el("tr", { class: "group" });
        tr.append(el("td", { colspan: 3 }, group));
        table.append(tr);
      }
      const tr = el("tr", { "data-map": m.name });
      const value = el("td", { class: "value", "data-map": m.name }, "—");
      tr.append(el("td", { class: "swatch" }), el("td", {}, m.title), value);
      tr.addEventListener("click", () => selectMap(m.name));
      table.append(tr);
    }
  }

  function showCell() {
    const c = cell();
    const maps = frameMaps(state.frame);
    const how = state.hover ? "hovered" : state.pin ? "pinned" : "";
    $("cell-label").textContent = c ? "cell (x, y) = (" + c[0] + ", " + c[1] + ") · " + how : "cell — hover the map";
    for (const td of document.querySelectorAll("#readout-table td.value")) {
      const entry = maps[td.dataset.map];
      const swatch = td.parentElement.firstChild;
      if (!c || !entry) {
        td.textContent = "—";
        swatch.style.background = "";
        continue;
      }
      const v = entry.values[c[0] * COLS + c[1]];
      td.textContent = fmt(v);
      const rgb = ramp(entry.scale.stops(), entry.scale.t(v));
      swatch.style.background = "rgb(" + rgb.join(",") + ")";
    }
    $("policy-line").textContent = c && HAS_POLICY
      ? "π(·|s): " + POLICY.map((a) => a.name + " " + fmt(maps[a.map].values[c[0] * COLS + c[1]])).join(" · ")
      : "";
    drawOverlay();
  }

  // ---- the step's summary, tape and layer charts -------------------------------------------
  function showInfo() {
    const f = FRAMES[state.frame];
    $("info-title").textContent = f.label;
    const table = $("info-table");
    table.textContent = "";
    for (const [k, v] of f.info) {
      const tr = el("tr");
      tr.append(el("td", {}, k), el("td", {}, fmt(v)));
      table.append(tr);
    }
  }

  function showTape() {
    const tape = FRAMES[state.frame].tape;
    $("tape-section").hidden = !tape;
    if (!tape) return;
    const table = $("tape");
    table.textContent = "";
    const head = el("tr");
    for (const h of ["node", "op", "inputs", "shape", "|x|", "|dL/dx|", "parameter / layer"]) {
      head.append(el("th", {}, h));
    }
    table.append(head);
    for (const n of tape) {
      const tr = el("tr");
      tr.append(
        el("td", { class: "num" }, "%" + n.id),
        el("td", {}, n.op),
        el("td", {}, n.inputs.map((i) => "%" + i).join(", ")),
        el("td", {}, "[" + n.shape.join(", ") + "]"),
        el("td", { class: "num" }, fmt(n.value_norm)),
        el("td", { class: "num" }, fmt(n.grad_norm)),
        el("td", {}, n.label),
      );
      table.append(tr);
    }
  }

  // Horizontal bar chart: one row per label, one bar per series; log scale when asked.
  function barChart(title, labels, series, log) {
    const rowH = 8 + 11 * series.length;
    const left = 170;
    const width = 460;
    const height = 40 + rowH * labels.length + 16 * series.length;
    const s = svg("svg", { width, height, role: "img", "aria-label": title });
    s.append(svg("text", { x: 8, y: 16, "font-weight": "bold" }, title));
    const vals = series.flatMap((sr) => sr.values).filter((v) => Number.isFinite(v) && (!log || v > 0));
    const [vmin, vmax] = vals.length ? extent(vals) : [1, 1];
    const hi = vmax;
    const lo = log ? vmin / 2 : Math.min(0, vmin);
    const pos = (v) => {
      if (!Number.isFinite(v) || (log && v <= 0)) return null;
      const u = log ? (Math.log(v) - Math.log(lo)) / (Math.log(hi) - Math.log(lo) || 1) : (v - lo) / (hi - lo || 1);
      return left + u * (width - left - 60);
    };
    const zero = log ? left : pos(0);
    labels.forEach((label, i) => {
      const y = 28 + i * rowH;
      s.append(svg("text", { x: left - 6, y: y + rowH / 2 + 3, "text-anchor": "end" }, label));
      series.forEach((sr, k) => {
        const v = sr.values[i];
        const p = pos(v);
        const yb = y + 4 + 11 * k;
        if (p !== null) {
          const w = Math.max(1, Math.abs(p - zero));
          s.append(svg("rect", { x: Math.min(zero, p), y: yb, width: w, height: 9, fill: sr.colour }));
        }
        s.append(svg("text", { x: (p === null ? zero : Math.max(zero, p)) + 4, y: yb + 8, "font-size": 10 }, fmt(v)));
      });
    });
    series.forEach((sr, k) => {
      const y = height - 8 - 16 * (series.length - 1 - k);
      s.append(svg("rect", { x: left, y: y - 8, width: 10, height: 8, fill: sr.colour }));
      s.append(svg("text", { x: left + 14, y }, sr.name + (log ? " (log scale)" : "")));
    });
    return s;
  }

  function showLayers() {
    const layers = FRAMES[state.frame].layers;
    const tape = FRAMES[state.frame].tape;
    $("stats").hidden = !layers;
    if (!layers) return;
    const box = $("layer-charts");
    box.textContent = "";
    const acts = Object.entries(layers.activations).sort(([, a], [, b]) => a.node - b.node);
    const labels = acts.map(([k]) => k);
    box.append(barChart("activations of each conv layer", labels, [
      { name: "mean", values: acts.map(([, a]) => a.mean), colour: "#0072b2" },
      { name: "std", values: acts.map(([, a]) => a.std), colour: "#56b4e9" },
    ], false));
    box.append(barChart("share of exact zeros (dead ReLUs)", labels, [
      { name: "zero fraction", values: acts.map(([, a]) => a.zero_fraction), colour: "#009e73" },
    ], false));
    if (tape) {
      const convs = tape.filter((n) => n.op === "conv2d");
      box.append(barChart("norms along the tape", convs.map((n) => n.label), [
        { name: "|x|", values: convs.map((n) => n.value_norm), colour: "#0072b2" },
        { name: "|dL/dx|", values: convs.map((n) => n.grad_norm), colour: "#d55e00" },
      ], true));
    }
    const params = layers.parameters;
    box.append(barChart("parameters: gradient, weight and update", params.map((p) => p.name), [
      { name: "‖∇θ‖", values: params.map((p) => p.grad_norm), colour: "#d55e00" },
      { name: "‖θ‖", values: params.map((p) => p.weight_norm), colour: "#0072b2" },
      { name: "‖Δθ‖ of the optimizer step", values: params.map((p) => p.update_norm), colour: "#cc79a7" },
    ], true));
  }

  // ---- the training curve ------------------------------------------------------------------
  const SHOWN_STEPS = FRAMES.map((f) => f.step);
  function lineChart(title, series, log) {
    const curve = DATA.curve;
    const width = 560;
    const height = 200;
    const m = { l: 56, r: 12, t: 28 + 14 * series.length, b: 34 };
    const s = svg("svg", { width, height, role: "img", "aria-label": title });
    s.append(svg("text", { x: 8, y: 16, "font-weight": "bold" }, title));
    const steps = curve.step;
    const [x0, xmax] = extent(steps.concat(DATA.traced_steps));
    const x1 = Math.max(xmax, x0 + 1);
    const ys = series.flatMap((sr) => sr.values).filter((v) => v !== null && Number.isFinite(v) && (!log || v > 0));
    const tf = log ? Math.log10 : (v) => v;
    let [y0, y1] = ys.length ? extent(ys).map(tf) : [0, 1];
    if (!(y1 > y0)) { y0 -= 0.5; y1 += 0.5; }
    const px = (v) => m.l + ((v - x0) / (x1 - x0)) * (width - m.l - m.r);
    const py = (v) => height - m.b - ((tf(v) - y0) / (y1 - y0)) * (height - m.t - m.b);
    s.append(svg("line", { class: "axis", x1: m.l, y1: height - m.b, x2: width - m.r, y2: height - m.b }));
    s.append(svg("line", { class: "axis", x1: m.l, y1: m.t, x2: m.l, y2: height - m.b }));
    for (let i = 0; i <= 4; i++) {
      const xv = Math.round(x0 + ((x1 - x0) * i) / 4);
      s.append(svg("text", { x: px(xv), y: height - m.b + 14, "text-anchor": "middle" }, String(xv)));
      const yv = log ? Math.pow(10, y0 + ((y1 - y0) * i) / 4) : y0 + ((y1 - y0) * i) / 4;
      s.append(svg("text", { x: m.l - 4, y: py(yv) + 4, "text-anchor": "end" }, fmt(yv)));
    }
    const xlabel = "step" + (log ? " (values on a log scale)" : "");
    s.append(svg("text", { x: (m.l + width) / 2, y: height - 4, "text-anchor": "middle" }, xlabel));
    for (const t of DATA.traced_steps) {
      const k = SHOWN_STEPS.indexOf(t);
      const cls = "marker" + (k >= 0 ? " shown" : "") + (k === state.frame ? " current" : "");
      const line = svg("line", { class: cls, x1: px(t), y1: m.t, x2: px(t), y2: height - m.b });
      line.append(svg("title", {}, "traced step " + t + (k >= 0 ? "" : " (not inlined)")));
      if (k >= 0) line.addEventListener("click", () => setFrame(k));
      s.append(line);
    }
    series.forEach((sr, k) => {
      const pts = [];
      steps.forEach((st, i) => {
        const v = sr.values[i];
        if (v !== null && Number.isFinite(v) && (!log || v > 0)) pts.push(px(st).toFixed(1) + "," + py(v).toFixed(1));
      });
      s.append(svg("polyline", { points: pts.join(" "), fill: "none", stroke: sr.colour, "stroke-width": 1.5 }));
      if (sr.dots) for (const p of pts) {
        const [cx, cy] = p.split(",");
        s.append(svg("circle", { cx, cy, r: 2.5, fill: sr.colour }));
      }
      s.append(svg("rect", { x: m.l, y: 26 + 14 * k, width: 10, height: 3, fill: sr.colour }));
      s.append(svg("text", { x: m.l + 14, y: 31 + 14 * k }, sr.name));
    });
    return s;
  }

  function showCurve() {
    const c = DATA.curve;
    $("training").hidden = !c;
    if (!c) return;
    const box = $("curve");
    box.textContent = "";
    box.append(lineChart("negative log-likelihood per path point", [
      { name: "train (batch)", values: c.nll, colour: "#0072b2" },
      { name: "validation", values: c.val_nll, colour: "#d55e00", dots: true },
    ], false));
    box.append(lineChart("gradient norm ‖∇θ‖", [
      { name: "all parameters", values: c.grad_norm, colour: "#009e73" },
    ], true));
  }

  // ---- steps and controls ------------------------------------------------------------------
  function setFrame(i) {
    state.frame = Math.max(0, Math.min(FRAMES.length - 1, i));
    $("slider").value = String(state.frame);
    const label = FRAMES[state.frame].label;
    $("step-label").textContent = label + " (" + (state.frame + 1) + " of " + FRAMES.length + " shown)";
    drawMain();
    drawThumbnails();
    showCell();
    showInfo();
    showTape();
    showLayers();
    showCurve();
  }

  function movePin(dx, dy) {
    const c = state.pin || [Math.floor(ROWS / 2), Math.floor(COLS / 2)];
    state.pin = [Math.max(0, Math.min(ROWS - 1, c[0] + dx)), Math.max(0, Math.min(COLS - 1, c[1] + dy))];
    showCell();
  }

  function buildControls() {
    const sel = $("map-select");
    for (const m of MAP_LIST) sel.append(el("option", { value: m.name }, m.group + " · " + m.title));
    sel.value = state.main;
    sel.addEventListener("change", () => selectMap(sel.value));
    $("cmap-select").addEventListener("change", (e) => {
      state.cmap = e.target.value;
      setFrame(state.frame);
    });
    const box = $("overlays");
    const toggle = (label, on, change) => {
      const input = el("input", { type: "checkbox" });
      input.checked = on;
      input.addEventListener("change", () => { change(input.checked); drawOverlay(); });
      const l = el("label");
      l.append(input, " " + label);
      box.append(l);
    };
    if (HAS_POLICY) toggle("policy arrows (mean move)", state.arrows, (on) => { state.arrows = on; });
    let sampled = 0;
    for (const p of FRAMES[0].paths) {
      const k = p.kind === "sampled" ? sampled++ : 0;
      toggle(p.name, true, (on) => { state.paths[p.name] = on; });
      box.lastChild.style.borderBottom = "3px solid " + pathColour(p, k);
    }
    hoverable(overlay);
    overlay.addEventListener("click", (e) => {
      const c = cellAt(overlay, e);
      state.pin = c && state.pin && c[0] === state.pin[0] && c[1] === state.pin[1] ? null : c;
      showCell();
    });
    const slider = $("slider");
    slider.max = String(FRAMES.length - 1);
    slider.addEventListener("input", () => setFrame(Number(slider.value)));
    $("prev").addEventListener("click", () => setFrame(state.frame - 1));
    $("next").addEventListener("click", () => setFrame(state.frame + 1));
    $("stepper").hidden = FRAMES.length < 2;
    $("step-hint").hidden = FRAMES.length < 2;
    document.addEventListener("keydown", (e) => {
      if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
      const moves = { ArrowUp: [-1, 0], ArrowDown: [1, 0], ArrowLeft: [0, -1], ArrowRight: [0, 1] };
      if (e.shiftKey && moves[e.key]) movePin(...moves[e.key]);
      else if (e.key === "ArrowLeft") setFrame(state.frame - 1);
      else if (e.key === "ArrowRight") setFrame(state.frame + 1);
      else if (e.key === "Home") setFrame(0);
      else if (e.key === "End") setFrame(FRAMES.length - 1);
      else if (e.key === "Escape") { state.pin = null; showCell(); }
      else return;
      e.preventDefault();
    });
    if (DATA.notice) {
      $("notice").textContent = DATA.notice;
      $("notice").hidden = false;
    }
    $("footer").textContent = "kinirl " + DATA.code_version + " · " + ROWS + " × " + COLS + " grid · actions " +
      DATA.actions.map((a) => a.name + " (" + a.dx + ", " + a.dy + ")").join(", ") + " in (x, y) = (row, column)";
  }

  // ---- self-test (#selftest&x=…&y=…): what the browser tests check -------------------------
  function selftest() {
    const params = new URLSearchParams(location.hash.slice(1));
    const at = [Number(params.get("x") || Math.floor(ROWS / 2)), Number(params.get("y") || Math.floor(COLS / 2))];
    // Read a copy, so that no canvas is read back twice (Chromium warns about that).
    const pixels = (canvas) => {
      const copy = el("canvas", { width: canvas.width, height: canvas.height });
      const ctx = copy.getContext("2d");
      ctx.drawImage(canvas, 0, 0);
      return ctx.getImageData(0, 0, copy.width, copy.height).data;
    };
    const colours = (canvas) => {
      const d = pixels(canvas);
      const seen = new Set();
      for (let i = 0; i < d.length; i += 4) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
      return seen.size;
    };
    const opaque = (canvas) => {
      const d = pixels(canvas);
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      return n;
    };
    const snapshot = () => {
      const values = {};
      for (const td of document.querySelectorAll("#readout-table td.value")) values[td.dataset.map] = td.textContent;
      return {
        label: FRAMES[state.frame].label,
        cell: cell(),
        cell_text: $("cell-label").textContent,
        policy: $("policy-line").textContent,
        values,
      };
    };
    const mouse = (type, c) => {
      const r = overlay.getBoundingClientRect();
      overlay.dispatchEvent(new MouseEvent(type, {
        bubbles: true,
        clientX: r.left + ((c[1] + 0.5) * r.width) / COLS,
        clientY: r.top + ((c[0] + 0.5) * r.height) / ROWS,
      }));
    };
    const out = { kind: DATA.kind, frames: FRAMES.length, maps: MAP_LIST.length };
    out.heat_colours = colours(heat);
    out.thumbnails_painted = Object.values(thumbs).filter((t) => pixels(t.canvas)[3] === 255).length;
    out.charts = document.querySelectorAll("svg").length;
    out.tape_rows = document.querySelectorAll("#tape tr").length;
    out.info = {};
    for (const tr of document.querySelectorAll("#info-table tr")) {
      out.info[tr.cells[0].textContent] = tr.cells[1].textContent;
    }
    mouse("mousemove", at);
    out.hover = snapshot();
    mouse("click", at);
    overlay.dispatchEvent(new MouseEvent("mouseleave"));
    out.pinned = snapshot();
    const slider = $("slider");
    slider.value = String(FRAMES.length - 1);
    slider.dispatchEvent(new Event("input"));
    out.after_slider = snapshot();
    document.body.dispatchEvent(new KeyboardEvent("keydown", { key: "ArrowLeft", bubbles: true }));
    out.after_key = snapshot();
    out.overlay_pixels = opaque(overlay);
    const boxes = document.querySelectorAll("#overlays input");
    for (const b of boxes) { b.checked = false; b.dispatchEvent(new Event("change")); }
    out.overlay_pixels_without_paths = opaque(overlay);
    for (const b of boxes) { b.checked = true; b.dispatchEvent(new Event("change")); }
    out.path_toggles = FRAMES[0].paths.map((p) => p.name);
    out.resources = performance.getEntriesByType("resource").map((e) => e.name);
    out.errors = errors;
    const pre = $("selftest-result");
    pre.textContent = JSON.stringify(out);
    pre.hidden = false;
  }

  // The URL fragment can open a view: #step=N&map=NAME&pin=X,Y.
  function openFromHash() {
    const params = new URLSearchParams(location.hash.slice(1));
    const pin = (params.get("pin") || "").split(",").map(Number);
    if (pin.length === 2 && pin.every((v) => Number.isInteger(v))) state.pin = pin;
    if (MAP_LIST.some((m) => m.name === params.get("map"))) state.main = params.get("map");
    $("map-select").value = state.main;
    const k = SHOWN_STEPS.indexOf(Number(params.get("step")));
    setFrame(k >= 0 ? k : 0);
  }

  buildControls();
  buildThumbnails();
  buildReadout();
  openFromHash();
  if (location.hash.startsWith("#selftest")) {
    try {
      selftest();
    } catch (e) {
      errors.push("self-test: " + e.message);
      $("selftest-result").textContent = JSON.stringify({ errors });
    }
  }
})();
