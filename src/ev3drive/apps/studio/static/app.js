// ev3drive design studio: vanilla JavaScript, no libraries, talks only to its own server.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const state = {
    schema: null,         // controls table from /api/schema
    data: null,           // last good views
    interval: null,       // last feasible-interval view
    intervalWanted: null, // key of the interval request in flight
    inflight: false,
    dirty: false,
    pendingT0: null,      // performance.now() of the oldest change not yet shown
    lastExport: null,
  };
  // What tests and the benchmark read: counts and timings of the updates shown.
  const studio = window.studio = {
    updates: 0, errors: 0, intervals: 0, busy: true, lastMs: NaN, lastServerMs: NaN, lastRenderMs: NaN,
    history: [], error: null,
  };

  // ---------------------------------------------------------------- formatting helpers
  const fmt = (v, d = 4) => (v === null || v === undefined || !isFinite(v)) ? "-" :
    String(parseFloat(Number(v).toPrecision(d)));
  const esc = (s) => String(s).replace(/[&<>"]/g,
    (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  // ---------------------------------------------------------------- the SVG plot helper
  function niceStep(span, n) {
    const raw = span / Math.max(n, 1);
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const m = raw / p;
    return (m < 1.5 ? 1 : m < 3 ? 2 : m < 7 ? 5 : 10) * p;
  }
  function ticks(lo, hi, n) {
    const st = niceStep(hi - lo, n);
    const out = [];
    for (let v = Math.ceil(lo / st) * st; v <= hi + st * 1e-9; v += st) {
      out.push(Math.abs(v) < st * 1e-9 ? 0 : v);
    }
    return out;
  }
  function extent(series, key, pad) {
    let lo = Infinity, hi = -Infinity;
    for (const s of series) {
      for (const v of s[key]) {
        if (v !== null && isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
      }
    }
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-12) { lo -= 1; hi += 1; }
    const p = (hi - lo) * pad;
    return [lo - p, hi + p];
  }
  function tickLabel(v) {
    const a = Math.abs(v);
    if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(0);
    return String(parseFloat(v.toPrecision(6)));
  }

  // opts: series [{x, y, cls, label}], xlim, ylim, logx, hlines [{y, cls}], vlines [{x, cls}],
  // markers [{x, y, cls, shape}], equal, xlabel, ylabel, legend (default true)
  function plot(svg, opts) {
    const W = svg.clientWidth || 440, H = svg.clientHeight || 200;
    const L = 50, R = 8, T = opts.legend === false ? 8 : 18, B = 26;
    const pw = Math.max(W - L - R, 10), ph = Math.max(H - T - B, 10);
    const series = opts.series.filter((s) => s && s.x && s.y);
    const tx = opts.logx ? (v) => Math.log10(v) : (v) => v;
    let [x0, x1] = opts.xlim || extent(series.map((s) => ({ x: s.x.map(tx) })), "x", 0);
    if (opts.xlim && opts.logx) { x0 = tx(opts.xlim[0]); x1 = tx(opts.xlim[1]); }
    let [y0, y1] = opts.ylim || extent(series, "y", 0.06);
    if (opts.equal) { // same scale on both axes (the robot's path)
      const sx = (x1 - x0) / pw, sy = (y1 - y0) / ph, s = Math.max(sx, sy);
      const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
      x0 = cx - s * pw / 2; x1 = cx + s * pw / 2; y0 = cy - s * ph / 2; y1 = cy + s * ph / 2;
    }
    const X = (v) => L + (tx(v) - x0) / (x1 - x0) * pw;
    const Y = (v) => T + (y1 - v) / (y1 - y0) * ph;
    const id = svg.id + "-clip";
    const parts = [`<defs><clipPath id="${id}"><rect x="${L}" y="${T}" width="${pw}" height="${ph}"/></clipPath></defs>`];
    // grid and ticks
    const yt = ticks(y0, y1, Math.max(2, Math.floor(ph / 32)));
    for (const v of yt) {
      const y = Y(v).toFixed(1);
      parts.push(`<line class="grid" x1="${L}" x2="${L + pw}" y1="${y}" y2="${y}"/>`);
      parts.push(`<text x="${L - 4}" y="${+y + 3}" text-anchor="end">${tickLabel(v)}</text>`);
    }
    let xt;
    if (opts.logx) {
      xt = [];
      for (let e = Math.ceil(x0); e <= Math.floor(x1); e++) xt.push(Math.pow(10, e));
    } else {
      xt = ticks(x0, x1, Math.max(2, Math.floor(pw / 60)));
    }
    for (const v of xt) {
      const x = X(v).toFixed(1);
      parts.push(`<line class="grid" x1="${x}" x2="${x}" y1="${T}" y2="${T + ph}"/>`);
      parts.push(`<text x="${x}" y="${T + ph + 12}" text-anchor="middle">${tickLabel(v)}</text>`);
    }
    if (y0 < 0 && y1 > 0 && !opts.noZero) {
      const y = Y(0).toFixed(1);
      parts.push(`<line class="zero" x1="${L}" x2="${L + pw}" y1="${y}" y2="${y}"/>`);
    }
    parts.push(`<rect class="axis" x="${L}" y="${T}" width="${pw}" height="${ph}"/>`);
    if (opts.xlabel) parts.push(`<text x="${L + pw}" y="${H - 2}" text-anchor="end">${esc(opts.xlabel)}</text>`);
    if (opts.ylabel) parts.push(`<text transform="translate(10 ${T + ph / 2}) rotate(-90)" text-anchor="middle">${esc(opts.ylabel)}</text>`);
    // data
    const body = [];
    for (const h of opts.hlines || []) {
      if (h.y === null || !isFinite(h.y)) continue;
      const y = Y(h.y).toFixed(1);
      body.push(`<line class="series ${h.cls}" x1="${L}" x2="${L + pw}" y1="${y}" y2="${y}"/>`);
    }
    for (const v of opts.vlines || []) {
      if (v.x === null || !isFinite(v.x) || (opts.logx && v.x <= 0)) continue;
      const x = X(v.x).toFixed(1);
      body.push(`<line class="series ${v.cls}" x1="${x}" x2="${x}" y1="${T}" y2="${T + ph}"/>`);
    }
    for (const s of series) {
      let d = "", pen = false;
      const n = Math.min(s.x.length, s.y.length);
      for (let i = 0; i < n; i++) {
        const xv = s.x[i], yv = s.y[i];
        if (xv === null || yv === null || !isFinite(xv) || !isFinite(yv) || (opts.logx && xv <= 0)) {
          pen = false; continue;
        }
        d += (pen ? "L" : "M") + X(xv).toFixed(1) + " " + Y(yv).toFixed(1);
        pen = true;
      }
      if (d) body.push(`<path class="series ${s.cls}" d="${d}"/>`);
    }
    for (const m of opts.markers || []) {
      if (m.x === null || m.y === null || !isFinite(m.x) || !isFinite(m.y)) continue;
      const x = X(m.x), y = Y(m.y), r = 4;
      if (m.shape === "o") body.push(`<circle class="${m.cls}" cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="${r}"/>`);
      else body.push(`<path class="${m.cls}" d="M${x - r} ${y - r}L${x + r} ${y + r}M${x - r} ${y + r}L${x + r} ${y - r}"/>`);
    }
    parts.push(`<g clip-path="url(#${id})">${body.join("")}</g>`);
    if (opts.legend !== false) {
      let lx = L + 4;
      const items = [...series, ...(opts.legendExtra || [])].filter((s) => s.label);
      parts.push('<g class="legend">');
      for (const s of items) {
        parts.push(`<line class="series ${s.cls}" x1="${lx}" x2="${lx + 16}" y1="9" y2="9"/>`);
        parts.push(`<text x="${lx + 19}" y="12">${esc(s.label)}</text>`);
        lx += 26 + 5.6 * s.label.length;
      }
      parts.push("</g>");
    }
    svg.innerHTML = parts.join("");
  }

  // ---------------------------------------------------------------- controls
  const sliderPos = (spec, v) => {
    const f = spec.log ? Math.log(v / spec.slider_lo) / Math.log(spec.slider_hi / spec.slider_lo)
      : (v - spec.slider_lo) / (spec.slider_hi - spec.slider_lo);
    return Math.round(1000 * Math.min(1, Math.max(0, f)));
  };
  const sliderValue = (spec, pos) => {
    const f = pos / 1000;
    const v = spec.log ? spec.slider_lo * Math.pow(spec.slider_hi / spec.slider_lo, f)
      : spec.slider_lo + f * (spec.slider_hi - spec.slider_lo);
    return parseFloat(v.toPrecision(4));
  };

  function buildControls(schema) {
    const host = $("controls");
    const groups = new Map();
    for (const spec of schema.controls) {
      if (!groups.has(spec.group)) {
        const sec = document.createElement("section");
        sec.className = "group";
        sec.dataset.group = spec.group;
        sec.innerHTML = `<h2>${esc(spec.group)}</h2>`;
        host.appendChild(sec);
        groups.set(spec.group, sec);
      }
      const row = document.createElement("div");
      row.className = "ctl";
      row.dataset.name = spec.name;
      row.innerHTML =
        `<label for="num-${spec.name}" title="${esc(spec.help)}"><b>${esc(spec.label)}</b> ` +
        `<span class="unit">${esc(spec.unit)}</span></label>` +
        `<input type="range" id="rng-${spec.name}" min="0" max="1000" step="1" aria-label="${esc(spec.label)} slider">` +
        `<input type="text" class="num" id="num-${spec.name}" inputmode="decimal" spellcheck="false" aria-label="${esc(spec.label)}">`;
      groups.get(spec.group).appendChild(row);
      const rng = row.querySelector("input[type=range]");
      const num = row.querySelector("input.num");
      rng.addEventListener("input", (ev) => {
        num.value = String(sliderValue(spec, +rng.value));
        schedule(ev.timeStamp || performance.now());
      });
      num.addEventListener("change", (ev) => {
        const v = Number(num.value);
        if (num.value.trim() !== "" && isFinite(v)) rng.value = sliderPos(spec, v);
        schedule(ev.timeStamp || performance.now());
      });
      if (spec.name === "kc") {
        const bar = document.createElement("div");
        bar.className = "kcbar";
        bar.id = "kcbar";
        bar.title = "green: feasible Kc over the model box; red: the model point saturates; black: unstable";
        const info = document.createElement("div");
        info.className = "kcinfo";
        info.id = "kcinfo";
        row.appendChild(document.createElement("span"));
        row.appendChild(bar);
        row.appendChild(document.createElement("span"));
        row.appendChild(info);
      }
    }
    setValues(schema.defaults);
    $("mode").addEventListener("change", (ev) => { dimGroups(); schedule(ev.timeStamp); });
    $("disturbance").addEventListener("change", (ev) => schedule(ev.timeStamp));
  }

  function setValues(values) {
    for (const spec of state.schema.controls) {
      if (!(spec.name in values)) continue;
      const v = values[spec.name];
      $("num-" + spec.name).value = String(typeof v === "number" ? parseFloat(v.toPrecision(6)) : v);
      if (isFinite(Number(v))) $("rng-" + spec.name).value = sliderPos(spec, Number(v));
    }
    if ("mode" in values) $("mode").value = values.mode;
    if ("disturbance" in values) $("disturbance").checked = !!values.disturbance;
    dimGroups();
  }

  function dimGroups() {
    const closed = $("mode").value === "closed-loop";
    for (const sec of document.querySelectorAll(".group[data-group]")) {
      const g = sec.dataset.group;
      sec.classList.toggle("dim", (closed && g === "Open-loop controller") ||
        (!closed && g === "Feedback"));
    }
  }

  // The raw text of every box goes to the server, which validates it (and names what is wrong).
  function readControls() {
    const out = { mode: $("mode").value, disturbance: $("disturbance").checked };
    for (const spec of state.schema.controls) out[spec.name] = $("num-" + spec.name).value;
    return out;
  }

  // ---------------------------------------------------------------- talking to the server
  async function api(path, body) {
    const res = await fetch(path, {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
    let data;
    try { data = await res.json(); } catch (e) { data = { error: `${res.status} ${res.statusText}` }; }
    if (!res.ok) {
      const err = new Error(data.error || `request failed (${res.status})`);
      err.field = data.field;
      throw err;
    }
    return data;
  }

  function schedule(t0) {
    const now = performance.now();
    // Event timeStamps share performance.now()'s clock; guard against odd values.
    const t = (typeof t0 === "number" && t0 > 0 && t0 <= now) ? t0 : now;
    if (state.pendingT0 === null) state.pendingT0 = t;
    studio.busy = true;
    if (state.inflight) { state.dirty = true; return; }
    sendUpdate();
  }

  async function sendUpdate() {
    state.inflight = true;
    state.dirty = false;
    const t0 = state.pendingT0;
    state.pendingT0 = null;
    const controls = readControls();
    try {
      const tReq = performance.now();
      const data = await api("/api/update", controls);
      const tResp = performance.now();
      clearError();
      state.data = data;
      if (data.interval) {
        const fresh = !state.interval || state.interval.key !== data.interval.key;
        state.interval = data.interval;
        if (fresh) studio.intervals += 1;
      }
      renderAll(data);
      const tRendered = performance.now();
      // The views count as updated once painted: two animation frames later.
      requestAnimationFrame(() => requestAnimationFrame(() => {
        const tPaint = performance.now();
        studio.updates += 1;
        studio.lastMs = tPaint - t0;
        studio.lastServerMs = data.server_ms;
        studio.lastRoundTripMs = tResp - tReq;
        studio.lastRenderMs = tRendered - tResp;
        studio.history.push({ total: studio.lastMs, server: data.server_ms,
          roundTrip: tResp - tReq, render: tRendered - tResp });
        if (studio.history.length > 200) studio.history.shift();
        document.body.dataset.updates = String(studio.updates);
        $("status").textContent = `updated in ${studio.lastMs.toFixed(0)} ms ` +
          `(server ${data.server_ms.toFixed(0)} ms, drawing ${studio.lastRenderMs.toFixed(0)} ms)`;
      }));
      if (!data.interval && state.intervalWanted !== data.interval_key) fetchInterval(controls, data.interval_key);
    } catch (e) {
      showError(e.message, e.field);
    } finally {
      state.inflight = false;
      if (state.dirty) sendUpdate();
      else requestAnimationFrame(() => requestAnimationFrame(() => {
        studio.busy = state.inflight || state.dirty;
      }));
    }
  }

  async function fetchInterval(controls, key) {
    state.intervalWanted = key;
    try {
      const iv = await api("/api/interval", controls);
      if (state.data && state.data.interval_key === iv.key) {
        state.interval = iv;
        renderInterval();
        renderLocus(state.data);
        studio.intervals += 1;
        document.body.dataset.intervals = String(studio.intervals);
      }
    } catch (e) {
      $("interval-text").textContent = "feasible Kc interval: " + e.message;
    } finally {
      if (state.intervalWanted === key) state.intervalWanted = null;
    }
  }

  function showError(message, field) {
    studio.errors += 1;
    studio.error = message;
    document.body.dataset.errors = String(studio.errors);
    const box = $("error");
    box.textContent = "Not applied: " + message;
    box.hidden = false;
    $("views").classList.add("stale");
    for (const el of document.querySelectorAll("input.num.invalid")) el.classList.remove("invalid");
    if (field && $("num-" + field)) $("num-" + field).classList.add("invalid");
    $("status").textContent = "input refused (see the message)";
  }
  function clearError() {
    studio.error = null;
    $("error").hidden = true;
    $("views").classList.remove("stale");
    for (const el of document.querySelectorAll("input.num.invalid")) el.classList.remove("invalid");
  }

  // ---------------------------------------------------------------- rendering
  function renderAll(d) {
    renderSpecs(d);
    renderBode(d);
    renderLocus(d);
    renderResponses(d);
    renderCommand(d);
    renderXY(d);
    renderIdent(d);
    renderInterval();
  }

  function renderSpecs(d) {
    const rows = d.specs.map((s) => {
      const cell = (r, model) => {
        let m = "";
        if (r.unit === "x") m = `<span class="margin">gain margin x${fmt(r.margin, 3)}</span>`;
        else if (r.margin !== null) m = `<span class="margin">margin ${r.margin > 0 ? "+" : ""}${fmt(r.margin, 3)} ${r.unit}</span>`;
        return `<td class="verdict ${r.ok ? "pass" : "fail"}" data-spec="${s.key}" data-model="${model}">` +
          `<b>${r.ok ? "PASS" : "FAIL"}</b>${m}<small>${esc(r.text)}</small></td>`;
      };
      return `<tr><th>${esc(s.name)}</th>${cell(s.linear, "linear")}${cell(s.robot, "robot")}</tr>`;
    });
    document.querySelector("#specs tbody").innerHTML = rows.join("");
  }

  function renderBode(d) {
    const b = d.bode, open = d.mode === "open-loop";
    $("bode-title").textContent = open ? "Bode of L = Kc G, and of the open-loop series T_OL = G C_OL"
      : "Bode of L = Kc G";
    const m = b.margins;
    const mag = [
      { x: b.w, y: b.lc_mag_db, cls: "s-lin", label: "L(s)" },
      { x: b.w, y: b.ld_mag_db, cls: "s-samp", label: "L(z), ZOH at Ts" },
    ];
    const ph = [
      { x: b.w, y: b.lc_phase_deg, cls: "s-lin", label: "L(s)" },
      { x: b.w, y: b.ld_phase_deg, cls: "s-samp", label: "L(z)" },
    ];
    if (open && b.tol_mag_db) {
      mag.push({ x: b.w, y: b.tol_mag_db, cls: "s-tol", label: "T_OL" });
      ph.push({ x: b.w, y: b.tol_phase_deg, cls: "s-tol", label: "T_OL" });
    }
    const vl = [{ x: m.gain_crossover_rad_s, cls: "s-mark" }, { x: m.phase_crossover_rad_s, cls: "s-mark" }];
    plot($("plot-bode-mag"), { series: mag, logx: true, ylabel: "|L| dB", hlines: [{ y: 0, cls: "s-ref" }], vlines: vl });
    const yl = extent(ph, "y", 0.05);
    plot($("plot-bode-phase"), { series: ph, logx: true, ylabel: "phase deg", xlabel: "rad/s",
      ylim: [Math.max(yl[0], -400), Math.min(yl[1], 20)], hlines: [{ y: -180, cls: "s-ref" }], vlines: vl, legend: false });
    $("margins").textContent =
      `sampled loop: gain margin ${fmt(m.gain_margin_db, 3)} dB (x${fmt(m.gain_margin, 3)}) at ` +
      `${fmt(m.phase_crossover_rad_s, 3)} rad/s, i.e. stable for Kc < ${fmt(m.kc_stability_limit)}; ` +
      `phase margin ${fmt(m.phase_margin_deg, 3)} deg at ${fmt(m.gain_crossover_rad_s, 3)} rad/s ` +
      `(continuous L(s): ${fmt(m.phase_margin_continuous_deg, 3)} deg, infinite gain margin). ` +
      `Nyquist ${fmt(b.nyquist_rad_s, 3)} rad/s.`;
  }

  function renderLocus(d) {
    const r = d.root_locus, v = r.view;
    const series = [];
    r.continuous.forEach((br, i) => series.push({ x: br.re, y: br.im, cls: "s-lin", label: i ? "" : "continuous" }));
    r.sampled.forEach((br, i) => series.push({ x: br.re, y: br.im, cls: "s-samp", label: i ? "" : "sampled, s = ln(z)/Ts" }));
    const iv = state.interval;
    if (iv && iv.feasible && iv.key === d.interval_key) {
      // the part of the sampled locus where Kc is in the feasible interval
      for (const br of r.sampled) {
        const re = br.re.map((x, i) => (r.gains[i] >= iv.kc_min && r.gains[i] <= iv.kc_max) ? x : null);
        series.push({ x: re, y: br.im, cls: "s-feas", label: "" });
      }
    }
    const markers = [
      ...r.poles_continuous.map((p) => ({ x: p[0], y: p[1], cls: "m-lin" })),
      ...r.poles_sampled.map((p) => ({ x: p[0], y: p[1], cls: "m-samp" })),
      // open-loop poles of G: the integrator and -1/Tm
      { x: 0, y: 0, cls: "m-open", shape: "o" },
      { x: -1 / d.ident.tm_s, y: 0, cls: "m-open", shape: "o" },
    ];
    plot($("plot-locus"), { series, markers, xlim: [v.xmin, v.xmax], ylim: [v.ymin, v.ymax],
      xlabel: "Re s (1/s)", ylabel: "Im s (rad/s)", vlines: [{ x: 0, cls: "s-ref" }],
      legendExtra: iv && iv.feasible ? [{ cls: "s-feas", label: "feasible Kc" }] : [] });
    const pz = r.poles_sampled_z.map((p) => `${fmt(p[0], 4)}${p[1] >= 0 ? "+" : "-"}${fmt(Math.abs(p[1]), 3)}j`);
    $("locus-caption").textContent = `x: closed-loop poles at Kc = ${fmt(r.kc)} (z = ${pz.join(", ")}); ` +
      `the sampled loop crosses into Re s > 0 at Kc = ${fmt(r.kc_stability_limit)}.`;
  }

  function renderResponses(d) {
    const pair = (v, linId, robId, ylabel) => {
      const all = [{ y: v.ref }, { y: v.linear }, { y: v.robot_left }, { y: v.robot_right }];
      const ylim = extent(all, "y", 0.06);
      plot($(linId), { series: [{ x: v.t, y: v.ref, cls: "s-ref", label: "reference" },
        { x: v.t, y: v.linear, cls: "s-lin", label: "G(s)" }], ylim, ylabel, xlabel: "s" });
      plot($(robId), { series: [{ x: v.t, y: v.ref, cls: "s-ref", label: "reference" },
        { x: v.t, y: v.robot_left, cls: "s-left", label: "left" },
        { x: v.t, y: v.robot_right, cls: "s-right", label: "right" }], ylim, ylabel, xlabel: "s" });
    };
    pair(d.step, "plot-step-lin", "plot-step-robot", "angle deg");
    pair(d.triangle, "plot-tri-lin", "plot-tri-robot", "angle deg");
    $("step-caption").textContent = `(${fmt(+$("num-step_deg").value)} deg step at 0.1 s)`;
  }

  function renderCommand(d) {
    const c = d.command;
    plot($("plot-command"), {
      series: [{ x: c.t, y: c.linear, cls: "s-lin", label: "G(s) loop" },
        { x: c.t, y: c.robot_left, cls: "s-left", label: "robot left" },
        { x: c.t, y: c.robot_right, cls: "s-right", label: "robot right" }],
      hlines: [{ y: c.limit_pct, cls: "s-lim" }, { y: -c.limit_pct, cls: "s-lim" }],
      legendExtra: [{ cls: "s-lim", label: "+/-100 %" }], ylabel: "u %", xlabel: "s",
    });
  }

  function renderXY(d) {
    const xy = d.xy, n = xy.x_cm.length;
    plot($("plot-xy"), {
      series: [{ x: xy.x_cm, y: xy.y_cm, cls: "s-lin", label: "path" }],
      markers: [{ x: xy.x_cm[0], y: xy.y_cm[0], cls: "m-open", shape: "o" },
        { x: xy.x_cm[n - 1], y: xy.y_cm[n - 1], cls: "m-lin" }],
      equal: true, xlabel: "x cm", ylabel: "y cm",
    });
    $("xy-caption").textContent = `(start o, end x; final heading ${fmt(xy.final_heading_deg, 3)} deg)`;
  }

  function renderIdent(d) {
    const g = d.ident;
    plot($("plot-ident"), {
      series: [{ x: g.t, y: g.measured_left, cls: "s-left", label: "measured left" },
        { x: g.t, y: g.measured_right, cls: "s-right", label: "measured right" },
        { x: g.t, y: g.model_left, cls: "s-mleft", label: "model left" },
        { x: g.t, y: g.model_right, cls: "s-mright", label: "model right" }],
      ylabel: "angle deg", xlabel: "s",
    });
    $("fit").textContent = `fit of G(s) with Km = ${fmt(g.km)}, Tm = ${fmt(g.tm_s)} s at Vm = ` +
      `${fmt(g.vm_pct)} %: left ${fmt(g.fit_pct.left, 4)} %, right ${fmt(g.fit_pct.right, 4)} % ` +
      "(100 (1 - |y - y_model| / |y - mean y|))" +
      (g.disturbance ? ". SW5 is up: the pushes disturb the test (the handout identifies with SW5 down)." : "");
  }

  function renderInterval() {
    const d = state.data;
    if (!d) return;
    const spec = state.schema.controls.find((s) => s.name === "kc");
    const bar = $("kcbar");
    const pct = (v) => (sliderPos(spec, v) / 10).toFixed(2) + "%";
    const parts = [];
    const iv = state.interval && state.interval.key === d.interval_key ? state.interval : null;
    bar.innerHTML = "";
    const add = (cls, left, width, title) => {
      const el = document.createElement("div");
      el.className = cls;
      el.style.left = left;
      if (width) el.style.width = width;
      el.title = title;
      bar.appendChild(el);
    };
    if (iv && iv.feasible) {
      const a = sliderPos(spec, iv.kc_min) / 10, b = sliderPos(spec, iv.kc_max) / 10;
      add("band", a + "%", Math.max(b - a, 0.4) + "%", `feasible ${fmt(iv.kc_min)} < Kc < ${fmt(iv.kc_max)}`);
      if (iv.recommended_kc) add("tick rec", pct(iv.recommended_kc), null, `recommended ${fmt(iv.recommended_kc)}`);
    }
    const lim = d.kc_limits;
    if (lim.saturation) add("tick sat", pct(lim.saturation), null, `model point saturates above ${fmt(lim.saturation)}`);
    if (lim.stability) add("tick stab", pct(lim.stability), null, `model point unstable above ${fmt(lim.stability)}`);
    if (iv) {
      parts.push(iv.feasible
        ? `Feasible Kc over the box Km ${fmt(iv.box.km_min)}-${fmt(iv.box.km_max)}, Tm ${fmt(iv.box.tm_min_s)}-${fmt(iv.box.tm_max_s)} s: ` +
          `${fmt(iv.kc_min)} < Kc < ${fmt(iv.kc_max)} (lower: ${iv.lower.spec}; upper: ${iv.upper.spec} at ${iv.upper.where}); ` +
          `recommended ${fmt(iv.recommended_kc)}.`
        : `No feasible Kc over the box: ${iv.conflict}`);
    } else {
      parts.push("Feasible Kc over the box: computing...");
    }
    $("interval-text").textContent = parts.join(" ");
    $("kcinfo").textContent = (iv && iv.feasible ? `feasible ${fmt(iv.kc_min)}-${fmt(iv.kc_max)}; ` : "") +
      `model point: saturates > ${fmt(lim.saturation)}, unstable > ${fmt(lim.stability)}`;
  }

  // ---------------------------------------------------------------- buttons
  function download(name, text, type) {
    const url = URL.createObjectURL(new Blob([text], { type }));
    const a = document.createElement("a");
    a.href = url;
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }

  async function withButton(btn, work) {
    btn.disabled = true;
    try { await work(); } catch (e) { showError(e.message, e.field); } finally { btn.disabled = false; }
  }

  function wireButtons() {
    $("save").addEventListener("click", () => withButton($("save"), async () => {
      const r = await api("/api/save", readControls());
      download(r.filename, r.toml, "application/toml");
      $("status").textContent = `saved ${r.filename}`;
    }));
    $("load").addEventListener("change", async (ev) => {
      const file = ev.target.files[0];
      if (!file) return;
      const text = await file.text();
      ev.target.value = "";
      try {
        const r = await api("/api/load", { text, name: file.name });
        setValues(r.controls);
        const notes = $("notes");
        notes.hidden = !r.notes.length;
        notes.textContent = r.notes.length ? `Loaded ${file.name}; ` + r.notes.join("; ") : "";
        $("status").textContent = `loaded ${file.name}`;
        schedule(performance.now());
      } catch (e) { showError(e.message, e.field); }
    });
    $("export").addEventListener("click", () => withButton($("export"), async () => {
      const r = await api("/api/export", readControls());
      state.lastExport = r;
      const ol = r.open_loop, fb = r.feedback;
      $("export-text").textContent = [
        `Open-loop controller C_OL(z) (Tustin at Ts = ${r.ts_s} s; Km0 = ${ol.km0}, Tm0 = ${ol.tm0_s}, To = ${ol.to_s}), on the reference:`,
        `  num = [${ol.num_z.join(", ")}]`, `  den = [${ol.den_z.join(", ")}]`, `  ${ol.difference_equation}`,
        "", "Feedback controller C_CL = Kc, on the error:",
        `  num = [${fb.num_z.join(", ")}]  den = [${fb.den_z.join(", ")}]`, `  ${fb.difference_equation}`,
        "", "MATLAB:", r.matlab, "", r.note,
      ].join("\n");
      $("panel-export").hidden = false;
    }));
    $("export-download").addEventListener("click", () => {
      if (state.lastExport) download("ev3drive-controllers.json", JSON.stringify(state.lastExport, null, 2), "application/json");
    });
    $("autofit").addEventListener("click", () => withButton($("autofit"), async () => {
      const r = await api("/api/identify", readControls());
      setValues({ km: r.km, tm_s: r.tm_s });
      const w = r.wheels, id = r.ident;
      const wheel = (x, name) => `${name} Km ${fmt(x.km)} [${fmt(x.km_ci95[0])}, ${fmt(x.km_ci95[1])}], ` +
        `Tm ${fmt(x.tm_s)} s [${fmt(x.tm_ci95_s[0])}, ${fmt(x.tm_ci95_s[1])}], offset ${fmt(x.offset_deg, 3)} deg`;
      $("autofit-result").textContent = `Auto-fit: Km = ${fmt(r.km)}, Tm = ${fmt(r.tm_s)} s (${r.criterion}): ` +
        `fit left ${fmt(r.fit_pct.left)} %, right ${fmt(r.fit_pct.right)} %. ` +
        `Least squares with initial angle and delay (ev3drive identify): ${wheel(w.left, "left")}; ` +
        `${wheel(w.right, "right")} (95 % intervals); shared pair Km ${fmt(id.km)}, Tm ${fmt(id.tm_s)} s ` +
        `(fit ${fmt(id.fit_pct.left)} / ${fmt(id.fit_pct.right)} % with the offsets, which absorb the backlash).`;
      schedule(performance.now());
    }));
    let resizeTimer = null;
    window.addEventListener("resize", () => {
      clearTimeout(resizeTimer);
      resizeTimer = setTimeout(() => { if (state.data) renderAll(state.data); }, 100);
    });
  }

  // ---------------------------------------------------------------- start
  async function start() {
    try {
      const res = await fetch("/api/schema");
      state.schema = await res.json();
    } catch (e) {
      showError("cannot reach the studio server: " + e.message);
      return;
    }
    buildControls(state.schema);
    wireButtons();
    schedule(performance.now());
  }
  document.addEventListener("DOMContentLoaded", start);
})();
