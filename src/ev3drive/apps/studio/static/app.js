// ev3drive design studio: plain JavaScript plus the vendored uPlot; talks only to its own server.
// Every number drawn comes from the server's answer (the library's sampled loop and spec judge);
// this file only arranges them.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const state = {
    schema: null, data: null, interval: null, intervalWanted: null,
    inflight: false, dirty: false, pendingT0: null, lastInputT: null, lastExport: null,
    seq: 0, client: Math.random().toString(36).slice(2, 12),
    designs: [],
    // name -> {shown, value}: the text a box shows and the exact value it stands for. A box
    // whose text is still what the page wrote sends that exact value (1/6, not the 0.166667
    // it displays); a box the student edited sends the text typed, as typed.
    exact: {},
  };
  // What tests and the benchmark read: counts and timings of the updates shown.
  const studio = window.studio = {
    updates: 0, errors: 0, intervals: 0, busy: true, lastMs: NaN, history: [], error: null,
    offline: false, plots: {},
  };

  const fmt = (v, d = 4) => (v === null || v === undefined || !isFinite(v)) ? "-" :
    String(parseFloat(Number(v).toPrecision(d)));
  const esc = (s) => String(s).replace(/[&<>"]/g,
    (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  // the palette's custom properties, read once: getComputedStyle after a DOM write forces a
  // style recalculation, and the renderers ask for colours many times per update
  const cssCache = new Map();
  const css = (name) => {
    if (!cssCache.has(name)) cssCache.set(name, getComputedStyle(document.documentElement).getPropertyValue(name).trim());
    return cssCache.get(name);
  };
  // a text written only when it changes: an unchanged view costs no layout
  const setText = (el, t) => { if (el.textContent !== t) el.textContent = t; };
  const setHTML = (el, h) => { if (el._html !== h) { el.innerHTML = h; el._html = h; } };
  const NUL = (a) => a.map((v) => (v === null ? null : v));
  // the text a box shows for a value: a number to 6 digits (display only), text as it is
  const shown = (v) => (typeof v === "number" ? String(parseFloat(v.toPrecision(6))) : String(v));
  // a box's text as a number, for placing its slider only ("1/6" included); never sent
  const numeric = (t) => {
    const m = /^\s*([-+]?[0-9.]+(?:e[-+]?\d+)?)\s*\/\s*([0-9.]+(?:e[-+]?\d+)?)\s*$/i.exec(String(t));
    return m ? Number(m[1]) / Number(m[2]) : Number(t);
  };

  // ---------------------------------------------------------------- plots (uPlot)
  // A plot keeps its uPlot instance; an update only replaces the data (fast) and keeps the
  // user's zoom. Drag: box zoom; wheel: zoom at the pointer; shift+drag: pan; double-click:
  // reset. The legend shows the values under the cursor (hover readout).
  // Only what can be seen is drawn: a plot scrolled out of view (or in a hidden panel) keeps
  // the newest series and data (`pending`) and draws them when it comes into view, so an
  // update costs the plots on the screen, not all eighteen.
  const plotOf = new Map(), plotWidth = new Map();
  const seen = new IntersectionObserver((entries) => {
    for (const e of entries) {
      const p = plotOf.get(e.target);
      if (!p) continue;
      p.visible = e.isIntersecting;
      if (p.visible) p.flush();
    }
  }, { rootMargin: "200px 0px" });
  // widths from the layout the browser already did (no forced layout in the renderers)
  // (clientWidth, padding included, as uPlot is sized; read here the layout is already done)
  const widths = new ResizeObserver((entries) => { for (const e of entries) plotWidth.set(e.target, e.target.clientWidth); });
  // (none yet, or 0 while hidden: a panel just shown is measured)
  const widthOf = (el) => plotWidth.get(el) || el.clientWidth;
  studio.deferred = 0; // draws put off while out of view
  class Plot {
    constructor(id, cfg) {
      this.id = id; this.cfg = cfg; this.el = $(id); this.u = null; this.zoomed = false;
      this.sig = ""; this.data = null; this.marks = []; this.pending = null;
      this.visible = true; // until the observer's first report
      studio.plots[id] = this;
      plotOf.set(this.el, this);
      seen.observe(this.el);
      widths.observe(this.el);
      const bar = document.createElement("div");
      bar.className = "plotbar";
      bar.innerHTML = `<button type="button" data-act="png" title="Download the plot as PNG">PNG</button>` +
        `<button type="button" data-act="svg" title="Download the plot as SVG (vector: curves, axes, marks)">SVG</button>` +
        `<button type="button" data-act="csv" title="Download the plotted data as CSV">CSV</button>` +
        `<button type="button" data-act="reset" title="Reset zoom (or double-click the plot)">reset</button>`;
      // beside the panel's title when the plot comes right under it (the title leaves room),
      // else on a line of its own: never over a legend, a readout or a table
      if (this.el.previousElementSibling && this.el.previousElementSibling.tagName === "H3") bar.classList.add("by-title");
      this.el.before(bar);
      bar.addEventListener("click", (ev) => {
        const act = ev.target.dataset && ev.target.dataset.act;
        if (act === "png") this.png();
        else if (act === "svg") this.svg();
        else if (act === "csv") this.csv();
        else if (act === "reset") this.reset();
      });
    }
    size() {
      // the height is the plot's own (CSS class); uPlot's legend goes below it
      const w = Math.max(widthOf(this.el), 200);
      const h = this.el.classList.contains("short") ? 170 : this.el.classList.contains("tall") ? 280 : 220;
      return { width: w, height: h };
    }
    // series: [{label, stroke, dash, width, scale, fill}], data: [x, y1, ...] (mode 1) or
    // [null, [x, y], ...] (xy)
    draw(series, data, opts = {}) {
      // what the plot shows is known at once (legend labels, data, CSV); the pixels wait
      // until the plot can be seen
      this.data = data; this.series = series; this.opts = opts;
      if (!this.visible) { this.pending = [series, data, opts]; studio.deferred += 1; return; }
      this.pending = null;
      this.paint(series, data, opts);
    }
    // the plot's panel was just shown: draw at once (the observer says so a frame later, and
    // puts the plot off again if the panel is out of view)
    show() { this.visible = true; }
    // the draw put off while the plot was out of view (also before an export of it)
    flush() {
      if (!this.pending) return;
      const [series, data, opts] = this.pending;
      this.pending = null;
      this.paint(series, data, opts);
    }
    paint(series, data, opts) {
      const sig = JSON.stringify([series.map((s) => [s.label, s.scale || "y"]), opts.sig || ""]);
      // while a pole is dragged the axes stay where they were: the view must not move under
      // the pointer (the fitted view follows the poles once the drag ends)
      const held = this.holdRanges && this.u ? { x: [this.u.scales.x.min, this.u.scales.x.max], y: [this.u.scales.y.min, this.u.scales.y.max] } : null;
      if (this.u && sig === this.sig) {
        this.u.setData(data, !this.zoomed && !held);
        if (held) this.applyRanges(held);
        else if (!this.zoomed && opts.ranges) this.applyRanges(opts.ranges);
        this.u.redraw(false, true);
        return;
      }
      if (this.u) this.u.destroy();
      this.sig = sig;
      this.zoomed = false;
      const xy = !!this.cfg.xy;
      const scales = { x: { time: false, distr: this.cfg.logx ? 3 : 1 }, y: {} };
      if (xy) { scales.x.auto = false; scales.y.auto = false; }
      const axes = [{ label: this.cfg.xlabel || "", size: 36, labelSize: 16, gap: 2 },
        { label: this.cfg.ylabel || "", size: 56, labelSize: 16 }];
      // fixed ticks (a map's cell centres: the same Ts and Kc scale on both of its panels)
      if (this.cfg.xsplits) axes[0].splits = () => this.cfg.xsplits;
      if (this.cfg.ysplits) axes[1].splits = () => this.cfg.ysplits;
      for (const s of series) {
        if (s.scale && s.scale !== "y" && !scales[s.scale]) {
          scales[s.scale] = {};
          axes.push({ scale: s.scale, side: 1, label: s.axisLabel || s.scale, size: 56,
            labelSize: 16, grid: { show: false }, stroke: s.stroke });
        }
      }
      const useries = [xy ? {} : { label: this.cfg.xlabel || "x", value: (u, v) => fmt(v, 5) }];
      for (const s of series) {
        useries.push({
          label: s.label, stroke: s.stroke, width: s.width || 1.5, dash: s.dash, scale: s.scale || "y",
          fill: s.fill, spanGaps: false, points: { show: !!s.points, size: 5, fill: s.stroke },
          paths: s.points ? () => null : undefined,
          value: (u, v) => (v === null || v === undefined ? "-" : fmt(v, 5)),
          ...(xy ? { facets: [{ scale: "x", auto: false }, { scale: "y", auto: false }] } : {}),
        });
      }
      const self = this;
      const o = {
        ...this.size(), mode: xy ? 2 : 1, scales, axes, series: useries,
        legend: { live: true },
        cursor: { drag: { x: true, y: xy, uni: 30, setScale: true }, dataIdx: xy ? undefined : undefined },
        hooks: {
          draw: [(u) => { for (const f of self.marks) f(u, u.ctx); if (self.opts.onDraw) self.opts.onDraw(u, u.ctx); }],
          setSelect: [(u) => { if (u.select.width > 3) self.zoomed = true; }],
          ready: [(u) => self.interact(u)],
        },
      };
      if (xy) o.cursor.points = { show: false };
      this.u = new uPlot(o, data, this.el);
      if (held || opts.ranges) this.applyRanges(held || opts.ranges);
      this.u.over.addEventListener("dblclick", () => this.reset());
    }
    applyRanges(r) {
      this.u.batch(() => {
        for (const k in r) if (r[k]) this.u.setScale(k, { min: r[k][0], max: r[k][1] });
      });
    }
    reset() {
      this.zoomed = false;
      this.flush();
      if (!this.u) return;
      this.u.setData(this.data, true);
      if (this.opts && this.opts.ranges) this.applyRanges(this.opts.ranges);
    }
    interact(u) {
      const over = u.over;
      // Dragging a closed-loop pole (this.poles: {points(), drag(x, y, timeStamp)}) instead of
      // zooming: a press within 10 px of one of the poles drawn.
      // the pole or marker under the pointer (within 10 px): the nearest, the loop's own poles
      // (listed first) winning within 2 px of the nearest; or null
      const nearPole = (ev) => {
        if (!this.poles) return null;
        const rect = over.getBoundingClientRect(), x = ev.clientX - rect.left, y = ev.clientY - rect.top;
        const near = this.poles.points().map((p) => [p, Math.hypot(u.valToPos(p[0], "x") - x, u.valToPos(p[1], "y") - y)]).filter((e) => e[1] <= 10);
        if (!near.length) return null;
        const best = Math.min(...near.map((e) => e[1]));
        return near.find((e) => e[1] <= best + 2)[0];
      };
      // the gain curve under the pointer (this.gain: {series, drag(dB)}; within 8 px), or false
      const nearGain = (ev) => {
        if (!this.gain || !this.data) return false;
        const rect = over.getBoundingClientRect(), x = ev.clientX - rect.left, y = ev.clientY - rect.top;
        const i = u.posToIdx(x), v = this.data[this.gain.series][i];
        return v !== null && v !== undefined && Math.abs(u.valToPos(v, "y") - y) <= 8;
      };
      over.addEventListener("mousemove", (ev) => {
        if (ev.buttons) return;
        if (this.poles) over.style.cursor = nearPole(ev) ? "grab" : "";
        else if (this.gain) over.style.cursor = nearGain(ev) ? "ns-resize" : "";
      });
      // Dragging the magnitude curve up or down by D dB multiplies the gain by 10^(D/20)
      // (|Kc G| in dB moves rigidly with Kc), as in Control System Designer's Bode editor.
      over.addEventListener("mousedown", (ev) => {
        if (ev.shiftKey || ev.button !== 0 || !nearGain(ev)) return;
        ev.preventDefault(); ev.stopImmediatePropagation();
        this.holdRanges = true; hist.gesture = "kc";
        // the pointer's travel on the screen from the press, in the axis held at the press: a
        // view above that grows while the answers come (a longer readout) does not move it
        const top = over.getBoundingClientRect().top, y0 = u.posToVal(ev.clientY - top, "y");
        const start = this.gain.start();
        const move = (e) => {
          const cur = this.u;
          if (!cur) return;
          this.gain.drag(start, cur.posToVal(e.clientY - top, "y") - y0, e.timeStamp);
        };
        const up = () => {
          this.holdRanges = false;
          whenSettled("gesture", () => state.inflight || state.dirty || state.answer, () => { if (hist.gesture === "kc") hist.gesture = null; });
          if (this.u && !this.zoomed && this.opts && this.opts.ranges) this.applyRanges(this.opts.ranges);
          window.removeEventListener("mousemove", move); window.removeEventListener("mouseup", up);
        };
        window.addEventListener("mousemove", move);
        window.addEventListener("mouseup", up);
      }, true);
      over.addEventListener("mousedown", (ev) => {
        const grabbed = ev.shiftKey || ev.button !== 0 ? null : nearPole(ev);
        if (!grabbed) return;
        // the locus is symmetric about the real axis: the grabbed pole stays on its own half
        // (a pointer crossing the axis is mirrored), so the drag follows that branch instead of
        // jumping to the conjugate one
        const side = grabbed[1] > 0 ? 1 : grabbed[1] < 0 ? -1 : 0;
        // uPlot's own box-zoom listener sits on the same element: stop it too
        ev.preventDefault(); ev.stopImmediatePropagation();
        over.style.cursor = "grabbing";
        this.holdRanges = true;
        poleDrag.kc = undefined;
        hist.gesture = "kc"; // one undo step for the whole drag
        const move = (e) => {
          // this.u, not u: an update during the drag may rebuild the plot (new legend)
          const cur = this.u;
          if (!cur) return; // the views were cleared (a refused input) during the drag
          const rect = cur.over.getBoundingClientRect();
          const y = cur.posToVal(e.clientY - rect.top, "y");
          this.poles.drag(cur.posToVal(e.clientX - rect.left, "x"), side ? side * Math.abs(y) : y, e.timeStamp, grabbed);
        };
        const up = () => {
          this.holdRanges = false;
          // the drag's last answers may still come: they stay in the drag's undo step
          whenSettled("gesture", () => poleDrag.inflight || poleDrag.next || state.inflight || state.dirty || state.answer, () => { if (hist.gesture === "kc") hist.gesture = null; });
          if (this.u) { this.u.over.style.cursor = ""; if (!this.zoomed && this.opts && this.opts.ranges) this.applyRanges(this.opts.ranges); }
          window.removeEventListener("mousemove", move); window.removeEventListener("mouseup", up);
        };
        window.addEventListener("mousemove", move);
        window.addEventListener("mouseup", up);
      }, true);
      over.addEventListener("wheel", (ev) => {
        ev.preventDefault();
        const f = ev.deltaY < 0 ? 0.8 : 1.25;
        const rect = over.getBoundingClientRect();
        const zoomKey = (key, frac) => {
          const sc = u.scales[key];
          if (sc.min === null || sc.max === null) return;
          const log = sc.distr === 3;
          const lo = log ? Math.log10(sc.min) : sc.min, hi = log ? Math.log10(sc.max) : sc.max;
          const at = lo + frac * (hi - lo);
          const nlo = at - (at - lo) * f, nhi = at + (hi - at) * f;
          u.setScale(key, log ? { min: 10 ** nlo, max: 10 ** nhi } : { min: nlo, max: nhi });
        };
        u.batch(() => {
          zoomKey("x", (ev.clientX - rect.left) / rect.width);
          if (this.cfg.xy) zoomKey("y", 1 - (ev.clientY - rect.top) / rect.height);
        });
        this.zoomed = true;
      }, { passive: false });
      over.addEventListener("mousedown", (ev) => {
        if (!ev.shiftKey) return;
        ev.preventDefault(); ev.stopPropagation();
        const x0 = ev.clientX, y0 = ev.clientY;
        const sx = { ...u.scales.x }, sy = { ...u.scales.y };
        const move = (e) => {
          const w = over.clientWidth, h = over.clientHeight;
          const log = sx.distr === 3;
          const lo = log ? Math.log10(sx.min) : sx.min, hi = log ? Math.log10(sx.max) : sx.max;
          const d = -(e.clientX - x0) / w * (hi - lo);
          u.batch(() => {
            u.setScale("x", log ? { min: 10 ** (lo + d), max: 10 ** (hi + d) } : { min: lo + d, max: hi + d });
            if (this.cfg.xy) {
              const dy = (e.clientY - y0) / h * (sy.max - sy.min);
              u.setScale("y", { min: sy.min + dy, max: sy.max + dy });
            }
          });
          this.zoomed = true;
        };
        const up = () => { window.removeEventListener("mousemove", move); window.removeEventListener("mouseup", up); };
        window.addEventListener("mousemove", move);
        window.addEventListener("mouseup", up);
      }, true);
    }
    // every plot, in view or not: a resize is rare, and the page's layout must fit at once
    resize() { if (this.u) this.u.setSize(this.size()); }
    // no curves the page can vouch for: the plot is emptied until the next answer draws it
    clear() {
      if (this.u) this.u.destroy();
      this.u = null; this.sig = ""; this.data = null; this.marks = []; this.pending = null;
    }
    // an export of a plot out of view: its put-off draw now, committed at once (uPlot would
    // commit in a microtask, after the export has read the scales)
    drawNow() {
      if (!this.pending) return;
      this.flush();
      if (this.u) this.u.batch(() => {});
    }
    png() {
      this.drawNow();
      if (!this.u) return;
      // uPlot draws axes, grid and traces on one canvas; add a white background and the title
      const src = this.u.ctx.canvas, c = document.createElement("canvas");
      c.width = src.width; c.height = src.height + 24 * devicePixelRatio;
      const g = c.getContext("2d");
      g.fillStyle = "#fff"; g.fillRect(0, 0, c.width, c.height);
      g.fillStyle = "#1d232b"; g.font = `${12 * devicePixelRatio}px sans-serif`;
      const title = this.el.closest(".panel").querySelector("h3").textContent;
      g.fillText(title, 6 * devicePixelRatio, 16 * devicePixelRatio);
      g.fillText(this.series.map((s) => s.label).filter(Boolean).join("  |  "), 6 * devicePixelRatio, c.height - 4 * devicePixelRatio);
      g.drawImage(src, 0, 20 * devicePixelRatio);
      c.toBlob((b) => downloadBlob(`${this.id}.png`, b));
    }
    // The same picture as vector graphics: the axes from uPlot's own ticks, each series one
    // <path> (split at gaps) in the current zoom, and the canvas marks (poles, bands, margin
    // bars) replayed through SvgCtx. Coordinates are canvas pixels, as uPlot draws them.
    svgText() {
      this.drawNow();
      const u = this.u, dpr = devicePixelRatio, cw = u.ctx.canvas.width, ch = u.ctx.canvas.height;
      const top = 20 * dpr, H = ch + top + 24 * dpr, b = u.bbox, f = (v) => +v.toFixed(2);
      const fs = 11 * dpr;
      const out = [`<svg xmlns="http://www.w3.org/2000/svg" width="${f(cw / dpr)}" height="${f(H / dpr)}" viewBox="0 0 ${cw} ${H}" font-family="sans-serif">`,
        `<rect width="${cw}" height="${H}" fill="#fff"/>`,
        `<text x="${6 * dpr}" y="${16 * dpr}" font-size="${12 * dpr}" fill="#1d232b">${esc(this.el.closest(".panel").querySelector("h3").textContent)}</text>`,
        `<g transform="translate(0 ${top})">`,
        `<defs><clipPath id="${this.id}-clip"><rect x="${f(b.left)}" y="${f(b.top)}" width="${f(b.width)}" height="${f(b.height)}"/></clipPath></defs>`,
        `<g class="axes" stroke="#888" fill="#333" font-size="${fs}">`,
        `<rect x="${f(b.left)}" y="${f(b.top)}" width="${f(b.width)}" height="${f(b.height)}" fill="none"/>`];
      u.axes.forEach((ax, i) => {
        if (!ax._splits || ax.show === false) return;
        const key = ax.scale || (i === 0 ? "x" : "y"), horiz = i === 0 || ax.side === 2 || ax.side === 0;
        ax._splits.forEach((v, j) => {
          const p = u.valToPos(v, key, true), lab = ax._values ? ax._values[j] : fmt(v, 4);
          if (!isFinite(p)) return;
          if (horiz) {
            out.push(`<line x1="${f(p)}" y1="${f(b.top)}" x2="${f(p)}" y2="${f(b.top + b.height)}" stroke="#e3e3e3"/>`,
              `<text x="${f(p)}" y="${f(b.top + b.height + fs + 3 * dpr)}" text-anchor="middle" stroke="none">${esc(lab)}</text>`);
          } else {
            const right = ax.side === 1, x = right ? b.left + b.width + 4 * dpr : b.left - 4 * dpr;
            if (!right) out.push(`<line x1="${f(b.left)}" y1="${f(p)}" x2="${f(b.left + b.width)}" y2="${f(p)}" stroke="#e3e3e3"/>`);
            out.push(`<text x="${f(x)}" y="${f(p + fs / 3)}" text-anchor="${right ? "start" : "end"}" stroke="none">${esc(lab)}</text>`);
          }
        });
      });
      out.push(`<text x="${f(b.left + b.width / 2)}" y="${f(ch - 2 * dpr)}" text-anchor="middle" stroke="none">${esc(this.cfg.xlabel || "")}</text>`,
        `<text transform="translate(${f(12 * dpr)} ${f(b.top + b.height / 2)}) rotate(-90)" text-anchor="middle" stroke="none">${esc(this.cfg.ylabel || "")}</text>`, "</g>");
      const rec = new SvgCtx();
      for (const m of this.marks) m(u, rec);
      out.push(`<g class="marks" clip-path="url(#${this.id}-clip)">${rec.out.join("")}</g>`, `<g class="series" clip-path="url(#${this.id}-clip)" fill="none">`);
      const xy = !!this.cfg.xy;
      this.series.forEach((s, k) => {
        if (!s.stroke || /rgba\(0, ?0, ?0, ?0\)/.test(s.stroke)) return; // a hidden legend entry
        const xs = xy ? this.data[k + 1][0] : this.data[0], ys = xy ? this.data[k + 1][1] : this.data[k + 1];
        const key = s.scale || "y";
        let d = "", pen = false, pts = 0;
        for (let i = 0; i < xs.length; i++) {
          const x = xs[i], y = ys[i];
          if (x === null || y === null || x === undefined || y === undefined || !isFinite(x) || !isFinite(y)) { pen = false; continue; }
          const px = u.valToPos(x, "x", true), py = u.valToPos(y, key, true);
          if (!isFinite(px) || !isFinite(py)) { pen = false; continue; }
          d += `${pen ? "L" : "M"}${f(px)} ${f(py)}`; pen = true; pts++;
        }
        const dash = s.dash ? ` stroke-dasharray="${s.dash.map((v) => v * dpr).join(" ")}"` : "";
        out.push(`<path data-series="${esc(s.label)}" data-points="${pts}" ${svgPaint("stroke", s.stroke)} stroke-width="${(s.width || 1.5) * dpr}"${dash} d="${d}"/>`);
      });
      out.push("</g></g>");
      let lx = 6 * dpr;
      const ly = H - 8 * dpr;
      out.push(`<g class="legend" font-size="${fs}">`);
      for (const s of this.series) {
        if (!s.label || !s.stroke || /rgba\(0, ?0, ?0, ?0\)/.test(s.stroke)) continue;
        out.push(`<line x1="${f(lx)}" y1="${f(ly - fs / 3)}" x2="${f(lx + 14 * dpr)}" y2="${f(ly - fs / 3)}" stroke="${esc(s.stroke)}" stroke-width="${2 * dpr}"/>`,
          `<text x="${f(lx + 18 * dpr)}" y="${f(ly)}" fill="#1d232b">${esc(s.label)}</text>`);
        lx += (24 + 6.5 * s.label.length) * dpr;
      }
      out.push("</g></svg>");
      return out.join("\n") + "\n";
    }
    svg() { this.drawNow(); if (this.u) download(`${this.id}.svg`, this.svgText(), "image/svg+xml"); }
    csvText() {
      const names = this.series.map((s) => s.label || "series");
      const rows = [];
      if (this.cfg.xy) {
        rows.push(names.flatMap((n) => [`${n} x`, `${n} y`]).join(","));
        const n = Math.max(...this.data.slice(1).map((d) => d[0].length));
        for (let i = 0; i < n; i++) {
          rows.push(this.data.slice(1).flatMap((d) => [d[0][i], d[1][i]]).map((v) => (v === null || v === undefined ? "" : v)).join(","));
        }
      } else {
        rows.push([this.cfg.xlabel || "x", ...names].join(","));
        for (let i = 0; i < this.data[0].length; i++) {
          rows.push(this.data.map((d) => (d[i] === null || d[i] === undefined ? "" : d[i])).join(","));
        }
      }
      return rows.join("\n") + "\n";
    }
    csv() { download(`${this.id}.csv`, this.csvText(), "text/csv"); }
  }

  // "rgba(r,g,b,a)" as an SVG paint plus its opacity attribute (SVG 1.1 readers lack rgba())
  function svgPaint(attr, c) {
    const m = /^rgba\(([^,]+),([^,]+),([^,]+),([^)]+)\)$/.exec(String(c).replace(/\s/g, ""));
    return m ? `${attr}="rgb(${m[1]},${m[2]},${m[3]})" ${attr}-opacity="${m[4]}"` : `${attr}="${esc(c)}"`;
  }
  // The part of the canvas 2D API the marks use, recorded as SVG elements (for Plot.svgText).
  class SvgCtx {
    constructor() {
      this.out = []; this.stack = []; this.d = "";
      this.fillStyle = "#000"; this.strokeStyle = "#000"; this.lineWidth = 1; this.dash = [];
    }
    save() { this.stack.push([this.fillStyle, this.strokeStyle, this.lineWidth, this.dash]); }
    restore() { if (this.stack.length) [this.fillStyle, this.strokeStyle, this.lineWidth, this.dash] = this.stack.pop(); }
    setLineDash(a) { this.dash = a; }
    beginPath() { this.d = ""; }
    moveTo(x, y) { this.d += `M${+x.toFixed(2)} ${+y.toFixed(2)}`; }
    lineTo(x, y) { this.d += `${this.d ? "L" : "M"}${+x.toFixed(2)} ${+y.toFixed(2)}`; }
    closePath() { this.d += "Z"; }
    arc(x, y, r) { // only full circles are drawn by the marks
      this.d += `M${+(x + r).toFixed(2)} ${+y.toFixed(2)}A${r} ${r} 0 1 0 ${+(x - r).toFixed(2)} ${+y.toFixed(2)}A${r} ${r} 0 1 0 ${+(x + r).toFixed(2)} ${+y.toFixed(2)}`;
    }
    stroke() {
      const dash = this.dash.length ? ` stroke-dasharray="${this.dash.join(" ")}"` : "";
      this.out.push(`<path d="${this.d}" fill="none" ${svgPaint("stroke", this.strokeStyle)} stroke-width="${this.lineWidth}"${dash}/>`);
    }
    fill() { this.out.push(`<path d="${this.d}" ${svgPaint("fill", this.fillStyle)} stroke="none"/>`); }
    fillRect(x, y, w, h) {
      this.out.push(`<rect x="${+x.toFixed(2)}" y="${+y.toFixed(2)}" width="${+w.toFixed(2)}" height="${+h.toFixed(2)}" ${svgPaint("fill", this.fillStyle)}/>`);
    }
  }

  // canvas helpers for markers drawn in plot coordinates
  function mark(u, ctx, x, y, shape, color, size = 5) {
    if (x === null || y === null || !isFinite(x) || !isFinite(y)) return;
    const px = u.valToPos(x, "x", true), py = u.valToPos(y, "y", true);
    const r = size * devicePixelRatio;
    ctx.save();
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = 2 * devicePixelRatio;
    ctx.beginPath();
    if (shape === "x") { ctx.moveTo(px - r, py - r); ctx.lineTo(px + r, py + r); ctx.moveTo(px - r, py + r); ctx.lineTo(px + r, py - r); ctx.stroke(); }
    else if (shape === "square") { ctx.fillRect(px - r, py - r, 2 * r, 2 * r); }
    else if (shape === "plus") { ctx.moveTo(px - r, py); ctx.lineTo(px + r, py); ctx.moveTo(px, py - r); ctx.lineTo(px, py + r); ctx.stroke(); }
    else { ctx.arc(px, py, r, 0, 2 * Math.PI); ctx.stroke(); }
    ctx.restore();
  }
  function band(u, ctx, scale, lo, hi, color) { // a horizontal band across the plot
    const top = u.valToPos(hi, scale, true), bot = u.valToPos(lo, scale, true);
    const { left, width, top: t0, height } = u.bbox;
    const a = Math.max(t0, Math.min(top, bot)), b = Math.min(t0 + height, Math.max(top, bot));
    if (b <= a) return;
    ctx.save(); ctx.fillStyle = color; ctx.fillRect(left, a, width, b - a); ctx.restore();
  }
  function hline(u, ctx, y, color, dash) { // a requirement's bound across the plot
    if (y === null || !isFinite(y)) return;
    const py = u.valToPos(y, "y", true);
    ctx.save(); ctx.strokeStyle = color; ctx.setLineDash(dash || []); ctx.lineWidth = 1.5 * devicePixelRatio;
    ctx.beginPath(); ctx.moveTo(u.bbox.left, py); ctx.lineTo(u.bbox.left + u.bbox.width, py); ctx.stroke(); ctx.restore();
  }
  // a spec's row of the last answer: does the linear model or the robot fail it?
  const fails = (d, key) => { const r = d.specs.find((x) => x.key === key); return !!r && (!r.linear.ok || !r.robot.ok); };
  function vline(u, ctx, x, color) {
    if (x === null || !isFinite(x)) return;
    const px = u.valToPos(x, "x", true);
    ctx.save(); ctx.strokeStyle = color; ctx.setLineDash([4, 3]); ctx.lineWidth = devicePixelRatio;
    ctx.beginPath(); ctx.moveTo(px, u.bbox.top); ctx.lineTo(px, u.bbox.top + u.bbox.height); ctx.stroke(); ctx.restore();
  }
  function finite(arrs) {
    let lo = Infinity, hi = -Infinity;
    for (const a of arrs) for (const v of a) if (v !== null && isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
    if (!isFinite(lo)) return [0, 1];
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    const p = 0.06 * (hi - lo);
    return [lo - p, hi + p];
  }
  function equalRanges(el, xr, yr) { // same units per pixel on both axes (paths, poles)
    const w = Math.max(widthOf(el) - 70, 50), h = Math.max((el.classList.contains("tall") ? 280 : 220) - 60, 50);
    const s = Math.max((xr[1] - xr[0]) / w, (yr[1] - yr[0]) / h);
    const cx = (xr[0] + xr[1]) / 2, cy = (yr[0] + yr[1]) / 2;
    return { x: [cx - s * w / 2, cx + s * w / 2], y: [cy - s * h / 2, cy + s * h / 2] };
  }

  // A dragged pole -> Kc: the server finds the gain whose sampled closed-loop pole is nearest
  // (kc_for_pole); the page only maps the pointer to plot coordinates. One request at a time,
  // the newest pointer position kept, so the drag converges on where the pointer stops.
  const poleDrag = { inflight: false, next: null };
  function dragPole(plane, x, y, t) {
    poleDrag.next = { plane, x, y, t };
    studio.poleDragBusy = true; // until the newest position's answer is applied
    if (!poleDrag.inflight) sendPoleDrag();
  }
  // A family's zero or pole dragged on the locus: the server moves it (the family's own rule
  // from the point to its parameters, design.families) and answers the new design; one request
  // at a time, the newest position kept.
  const famDrag = { next: null, inflight: false };
  function dragSingularity(index, x, y, plane = "s") {
    famDrag.next = { index, point: [x, y], plane };
    studio.familyDragBusy = true;
    if (!famDrag.inflight) sendSingularityDrag();
  }
  async function sendSingularityDrag() {
    const job = famDrag.next;
    famDrag.next = null;
    if (!job || !isFinite(job.point[0]) || !isFinite(job.point[1]) || !$("family-name").value) { studio.familyDragBusy = false; return; }
    famDrag.inflight = true;
    try {
      const family = { name: $("family-name").value, method: $("family-method").value, params: familyParams() };
      const r = await api("/api/family", { controls: readControls(), family, drag: job });
      studio.family = r; studio.familyViews = (studio.familyViews || 0) + 1; studio.familyError = null;
      studio.familyDrags = (studio.familyDrags || 0) + 1;
      $("msg-family").hidden = true;
      renderFamily(r, true); // the boxes take the dragged parameters
      if (state.data) { renderLocus(state.data); renderZ(state.data); }
    } catch (e) {
      if (!e.offline) { $("msg-family").textContent = "Not applied: " + e.message; $("msg-family").hidden = false; }
    } finally {
      famDrag.inflight = false;
      if (famDrag.next) sendSingularityDrag();
      else studio.familyDragBusy = false;
    }
  }
  async function sendPoleDrag() {
    const job = poleDrag.next;
    poleDrag.next = null;
    if (!job || !isFinite(job.x) || !isFinite(job.y)) { studio.poleDragBusy = false; return; }
    poleDrag.inflight = true;
    try {
      // from the gain shown (the last answer during a drag): the pole moves along its branch,
      // at most a factor 1.5 per answer, so a small drag is a small change of Kc
      const near = poleDrag.kc ?? (state.data ? state.data.root_locus.kc : undefined);
      const body = { controls: readControls(), point: [job.x, job.y], plane: job.plane };
      if (near !== undefined) body.near_kc = near;
      const r = await api("/api/locus_kc", body);
      const moved = r.kc !== near;
      poleDrag.kc = r.kc;
      setValues({ kc: r.kc });
      studio.poleDrags = (studio.poleDrags || 0) + 1;
      studio.lastPoleKc = r.kc;
      schedule(job.t);
      // stopped at the window's edge with the pointer still ahead: follow on from there, while
      // the gain still moves and for a bounded number of steps (a pointer beyond the branch's
      // reach must not keep the drag busy forever)
      const follow = job.follow || 0;
      if (r.at_edge && !poleDrag.next && moved && follow < 24)
        poleDrag.next = { ...job, follow: follow + 1 };
    } catch (e) {
      showError(e);
    } finally {
      poleDrag.inflight = false;
      if (poleDrag.next) sendPoleDrag();
      else { studio.poleDragBusy = false; checkSettled(); }
    }
  }

  let P = null; // the plots, made once the page is laid out
  function makePlots() {
    P = {
      step: new Plot("plot-step", { xlabel: "t s", ylabel: "angle deg" }),
      tri: new Plot("plot-tri", { xlabel: "t s", ylabel: "angle deg" }),
      cmd: new Plot("plot-cmd", { xlabel: "t s", ylabel: "u %" }),
      mag: new Plot("plot-bode-mag", { xlabel: "w rad/s", ylabel: "dB", logx: true }),
      phase: new Plot("plot-bode-phase", { xlabel: "w rad/s", ylabel: "phase deg", logx: true }),
      rel: new Plot("plot-rel", { xlabel: "w rad/s", ylabel: "dB", logx: true }),
      locus: new Plot("plot-locus", { xlabel: "Re s 1/s", ylabel: "Im s rad/s", xy: true }),
      zplane: new Plot("plot-zplane", { xlabel: "Re z", ylabel: "Im z", xy: true }),
      nyquist: new Plot("plot-nyquist", { xlabel: "Re L", ylabel: "Im L", xy: true }),
      nichols: new Plot("plot-nichols", { xlabel: "arg L deg", ylabel: "|L| dB", xy: true }),
      xy: new Plot("plot-xy", { xlabel: "x cm", ylabel: "y cm", xy: true }),
      ident: new Plot("plot-ident", { xlabel: "t s", ylabel: "angle deg" }),
      compare: new Plot("plot-compare", { xlabel: "t s", ylabel: "angle deg" }),
      // xy: under jitter the timed run's samples are not on the fixed run's time grid
      timing: new Plot("plot-timing", { xlabel: "t s", ylabel: "angle deg", xy: true }),
      fstep: new Plot("plot-family-step", { xlabel: "t s", ylabel: "angle deg" }),
      ftri: new Plot("plot-family-tri", { xlabel: "t s", ylabel: "angle deg" }),
      map0: new Plot("plot-map-0", { xlabel: "Kc %/deg", ylabel: "Ts ms", xy: true }),
      map1: new Plot("plot-map-1", { xlabel: "Kc %/deg", ylabel: "Ts ms", xy: true }),
    };
    const closed = () => state.data && state.data.mode === "closed-loop";
    // the family's zeros and poles of C(s), tagged with their index (dragging one moves it)
    const famPoints = (plane = "s") => (studio.family ? studio.family.singularities.map((sg, i) => Object.assign([sg[plane][0], sg[plane][1]], { fam: i })) : []);
    P.locus.poles = { // the squares drawn: continuous and sampled poles in the s-plane
      // the loop's own poles first: they win where a family's marker is as near
      points: () => [...(closed() ? [...state.data.root_locus.poles_sampled, ...state.data.root_locus.poles_continuous] : []), ...famPoints()],
      drag: (x, y, t, grabbed) => (grabbed && grabbed.fam !== undefined ? dragSingularity(grabbed.fam, x, y) : dragPole("s", x, y, t)),
    };
    const kcSpec = () => state.schema.controls.find((x) => x.name === "kc");
    P.mag.gain = { // |L(z)|, the first series: dragging it scales Kc (closed loop)
      series: 1,
      start: () => (closed() ? state.data.root_locus.kc : null),
      drag: (kc0, dB, t) => {
        if (kc0 === null || !isFinite(dB)) return;
        const sp = kcSpec(), kc = Math.min(sp.hi, Math.max(sp.lo, kc0 * Math.pow(10, dB / 20)));
        setValues({ kc });
        studio.gainDrags = (studio.gainDrags || 0) + 1;
        schedule(t);
      },
    };
    P.zplane.poles = { // the sampled loop's poles, then the family's zeros and poles at exp(s Ts)
      points: () => [...(closed() ? state.data.root_locus.poles_sampled_z : []), ...famPoints("z")],
      drag: (x, y, t, grabbed) => (grabbed && grabbed.fam !== undefined ? dragSingularity(grabbed.fam, x, y, "z") : dragPole("z", x, y, t)),
    };
  }

  // ---------------------------------------------------------------- controls
  // A control with `snap` (Ts) steps through the server's list: its slider is the list index.
  const nearestIndex = (list, v) => list.reduce((best, x, i) =>
    (Math.abs(Math.log(x / v)) < Math.abs(Math.log(list[best] / v)) ? i : best), 0);
  const sliderPos = (spec, v) => {
    if (spec.snap) return nearestIndex(spec.snap, v);
    const f = spec.log ? Math.log(v / spec.slider_lo) / Math.log(spec.slider_hi / spec.slider_lo)
      : (v - spec.slider_lo) / (spec.slider_hi - spec.slider_lo);
    return Math.round(1000 * Math.min(1, Math.max(0, f)));
  };
  const sliderValue = (spec, pos) => {
    if (spec.snap) return spec.snap[Math.min(spec.snap.length - 1, Math.max(0, pos))];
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
        `<input type="text" class="num" id="num-${spec.name}" inputmode="decimal" spellcheck="false" aria-label="${esc(spec.label)}">` +
        `<div class="msg" id="msg-${spec.name}" role="alert" hidden></div>`;
      groups.get(spec.group).appendChild(row);
      const rng = row.querySelector("input[type=range]");
      const num = row.querySelector("input.num");
      if (spec.snap) rng.max = String(spec.snap.length - 1);
      rng.addEventListener("change", () => { // the slide ends once its last answer is drawn
        whenSettled("gesture", () => state.inflight || state.dirty || state.answer, () => { if (hist.gesture === spec.name) hist.gesture = null; });
      });
      rng.addEventListener("input", (ev) => {
        hist.gesture = spec.name; // one undo step for the whole slide
        setBox(spec.name, sliderValue(spec, +rng.value)); // the slider's value is what it shows
        schedule(ev.timeStamp || performance.now());
      });
      num.addEventListener("change", (ev) => {
        const v = numeric(num.value);
        if (num.value.trim() !== "" && isFinite(v) && v > 0) rng.value = sliderPos(spec, v);
        schedule(ev.timeStamp || performance.now());
      });
      if (spec.name === "kc") {
        const bar = document.createElement("div");
        bar.className = "kcbar"; bar.id = "kcbar";
        bar.title = "green: feasible Kc over the model box; white: recommended; blue triangle: current Kc; red: the model point saturates; black: unstable";
        const info = document.createElement("div");
        info.className = "kcinfo"; info.id = "kcinfo";
        row.appendChild(bar);
        row.appendChild(info);
      }
    }
    buildTiming();
    wireTargets();
    setValues(schema.defaults);
    // a lab's saved margin targets are the page's starting ones
    const saved = schema.lab && schema.lab.targets;
    if (saved) for (const k of TARGETS) if (saved[k] !== null && saved[k] !== undefined) $("num-target_" + k).value = String(saved[k]);
    $("mode").addEventListener("change", (ev) => { dimGroups(); schedule(ev.timeStamp); });
    $("disturbance").addEventListener("change", (ev) => schedule(ev.timeStamp));
  }

  // ---------------------------------------------------------------- on-brick timing
  // The fields of `verify --timing jitter:MEAN,SD,GAP_PROB,GAP_MS --seed S --delay D`; the
  // defaults are the brick's measured loop (6 ms, gaps of 150 ms). The server validates them.
  const TIMING = [
    { name: "mean_ms", label: "mean", unit: "ms", value: "6", jitter: true },
    { name: "sd_ms", label: "SD", unit: "ms", value: "1", jitter: true },
    { name: "gap_prob", label: "gap prob", unit: "", value: "0.01", jitter: true },
    { name: "gap_ms", label: "gap", unit: "ms", value: "150", jitter: true },
    { name: "seed", label: "seed", unit: "", value: "0", jitter: true },
    { name: "delay", label: "delay", unit: "samples", value: "0", jitter: false },
  ];
  function buildTiming() {
    const host = $("timing-fields");
    for (const f of TIMING) {
      const row = document.createElement("div");
      row.className = "ctl ctl-timing";
      row.dataset.jitter = f.jitter ? "1" : "";
      row.innerHTML = `<label for="num-timing_${f.name}"><b>${esc(f.label)}</b> <span class="unit">${esc(f.unit)}</span></label>` +
        `<input type="text" class="num" id="num-timing_${f.name}" inputmode="decimal" spellcheck="false" aria-label="timing ${esc(f.label)}" value="${esc(f.value)}">` +
        `<div class="msg" id="msg-timing_${f.name}" role="alert" hidden></div>`;
      host.appendChild(row);
      row.querySelector("input").addEventListener("change", () => { requestTiming(); if (f.name === "delay") requestMapCell(); });
    }
    $("timing-kind").addEventListener("change", () => { showTimingFields(); requestTiming(); });
    showTimingFields();
  }
  function showTimingFields() {
    const jitter = $("timing-kind").value === "jitter";
    for (const row of document.querySelectorAll(".ctl-timing")) row.hidden = !!row.dataset.jitter && !jitter;
  }
  function readTiming() {
    const kind = $("timing-kind").value, out = { kind };
    for (const f of TIMING) if (kind === "jitter" || !f.jitter) out[f.name] = $("num-timing_" + f.name).value;
    return out;
  }
  // One timing check at a time; a change while one runs asks for one more with the newest values.
  const timingJob = { inflight: false, again: false };
  async function requestTiming() {
    // fixed Ts without delay is what the table above already judges: no second verification
    // on every change (it costs more server time than the update itself)
    if ($("timing-kind").value === "fixed" && $("num-timing_delay").value.trim() === "0" && !timingJob.inflight) {
      clearTimingMessages();
      studio.timing = null;
      const v = $("timing-verdict");
      // (on every answer: only what differs is written, else each write is layout work)
      if (v.className !== "why") v.className = "why";
      if (v.dataset.verdict !== "") v.dataset.verdict = "";
      setText(v, "Fixed Ts without delay is the detailed robot's column above. Choose jitter (the brick's loop times) or a delay of 1 sample to check the design under them.");
      if ($("timing-table").firstChild) $("timing-table").innerHTML = "";
      if (!$("timing-plot-wrap").hidden) $("timing-plot-wrap").hidden = true;
      return;
    }
    if (timingJob.inflight) { timingJob.again = true; return; }
    timingJob.inflight = true; timingJob.again = false;
    studio.timingBusy = true;
    try {
      const r = await api("/api/timing", { controls: readControls(), timing: readTiming() });
      clearTimingMessages();
      studio.timing = r; studio.timingChecks = (studio.timingChecks || 0) + 1;
      if ($("timing-plot-wrap").hidden) { $("timing-plot-wrap").hidden = false; P.timing.show(); }
      renderTiming(r);
    } catch (e) {
      if (e.offline) return;
      clearTimingMessages();
      const field = e.field && e.field.startsWith("timing_") ? e.field : null;
      const box = field && $("msg-" + field);
      studio.timingError = e.message;
      $("timing-verdict").className = "why warn";
      $("timing-verdict").textContent = "Timing check not run: " + e.message;
      $("timing-verdict").dataset.verdict = "";
      studio.timing = null;
      $("timing-table").innerHTML = ""; $("timing-plot-wrap").hidden = true; P.timing.clear();
      if (box) { box.textContent = "Not applied: " + e.message; box.hidden = false; $("num-" + field).classList.add("invalid"); }
    } finally {
      timingJob.inflight = false;
      if (timingJob.again) requestTiming();
      else studio.timingBusy = false;
    }
  }
  function clearTimingMessages() {
    studio.timingError = null;
    for (const f of TIMING) {
      const msg = $("msg-timing_" + f.name), num = $("num-timing_" + f.name);
      if (!msg.hidden) msg.hidden = true;
      if (num.classList.contains("invalid")) num.classList.remove("invalid");
    }
  }
  function renderTiming(r) {
    const sch = r.schedule, verdictOf = (x) => (x.passed ? "PASS" : "FAIL");
    const what = sch.kind === "fixed" ? `fixed Ts = ${fmt(r.ts_s * 1e3, 4)} ms` :
      `${sch.describe}: ${sch.n_intervals} intervals, median ${fmt(sch.median_interval_ms, 4)} ms, max ${fmt(sch.max_interval_ms, 4)} ms`;
    const v = $("timing-verdict");
    v.className = "why " + (r.timed.passed ? "ok" : "warn");
    v.dataset.verdict = verdictOf(r.timed);
    v.textContent = `Under ${what} (delay ${r.delay}): ${verdictOf(r.timed)}; at fixed Ts with the same delay: ${verdictOf(r.fixed)}.`;
    const cell = (x) => `<td class="${x.robot.ok ? "pass" : "fail"}"><b class="${x.robot.ok ? "pass" : "fail"}">${x.robot.ok ? "PASS" : "FAIL"}</b> ${esc(fmt(x.robot.value, 4))} ${esc(x.robot.unit)} (margin ${esc(fmt(x.robot.margin, 3))})</td>`;
    $("timing-table").innerHTML = `<tr><th>spec (worse wheel)</th><th>fixed Ts</th><th>under the timing</th></tr>` +
      r.fixed.specs.map((f, i) => `<tr data-spec="${esc(f.key)}"><th>${esc(f.name)}</th>${cell(f)}${cell(r.timed.specs[i])}</tr>`).join("");
    const a = r.fixed.triangle, b = r.timed.triangle, c = (n) => css(n);
    const series = [{ label: "reference", stroke: c("--c-ref"), dash: [5, 4] },
      { label: "fixed Ts left", stroke: c("--c-left"), dash: [4, 3] }, { label: "fixed Ts right", stroke: c("--c-right"), dash: [4, 3] },
      { label: "timed left", stroke: c("--c-left") }, { label: "timed right", stroke: c("--c-right") }];
    const data = [null, [a.t, NUL(a.ref)], [a.t, NUL(a.robot_left)], [a.t, NUL(a.robot_right)], [b.t, NUL(b.robot_left)], [b.t, NUL(b.robot_right)]];
    P.timing.draw(series, data, { ranges: { x: finite([a.t, b.t]), y: finite([a.ref, a.robot_left, b.robot_left, a.robot_right, b.robot_right]) } });
  }

  // ---------------------------------------------------------------- controller families
  // The family's parameters come from the server (its rule over the box); the boxes send their
  // raw text back and the server validates it. One request at a time, the newest kept.
  const familyJob = { inflight: false, again: false, reset: false };
  function familyParams() {
    const out = {};
    for (const el of document.querySelectorAll("#family-params input.num")) {
      // unchanged since the server sent it: its exact value, not the 6 digits shown
      out[el.dataset.param] = el.value === el.dataset.shown ? Number(el.dataset.exact) : el.value;
    }
    return out;
  }
  async function requestFamily(reset = false) {
    const name = $("family-name").value;
    if (!name) { // no family chosen: none drawn on the planes
      if (studio.family) { clearFamily(); if (state.data) { renderLocus(state.data); renderZ(state.data); } }
      return;
    }
    familyJob.reset = familyJob.reset || reset;
    if (familyJob.inflight) { familyJob.again = true; return; }
    familyJob.inflight = true; familyJob.again = false;
    const fresh = familyJob.reset; familyJob.reset = false;
    studio.familyBusy = true;
    const family = { name, method: $("family-method").value };
    if (!fresh) family.params = familyParams();
    try {
      const r = await api("/api/family", { controls: readControls(), family });
      studio.family = r; studio.familyViews = (studio.familyViews || 0) + 1; studio.familyError = null;
      $("msg-family").hidden = true;
      renderFamily(r, fresh);
      if (state.data) { renderLocus(state.data); renderZ(state.data); } // its zeros and poles
    } catch (e) {
      if (e.offline) return;
      studio.familyError = e.message;
      for (const el of document.querySelectorAll("#family-params input.num")) el.classList.remove("invalid");
      const box = e.field && $("num-" + e.field);
      if (box && box.closest("#family-params")) box.classList.add("invalid");
      $("msg-family").textContent = "Not applied: " + e.message;
      $("msg-family").hidden = false;
      clearFamily(); // the certificate shown was of other parameters
    } finally {
      familyJob.inflight = false;
      if (familyJob.again) requestFamily();
      else studio.familyBusy = false;
    }
  }
  function clearFamily() {
    studio.family = null;
    $("family-verdict").hidden = true; $("family-verdict").dataset.verdict = "";
    $("family-table").innerHTML = ""; $("family-eq").textContent = "";
    $("family-plots").hidden = true;
    P.fstep.clear(); P.ftri.clear();
  }
  function renderFamily(r, rebuild) {
    const host = $("family-params");
    const have = Object.keys(familyParams());
    const names = Object.keys(r.parameters);
    if (rebuild || have.join() !== names.join()) {
      host.innerHTML = "";
      for (const n of names) {
        const id = "family_" + n.replace(/\./g, "_");
        const wrap = document.createElement("label");
        wrap.className = "fparam";
        wrap.innerHTML = `<b>${esc(n)}</b><input type="text" class="num" id="num-${id}" data-param="${esc(n)}" inputmode="decimal" spellcheck="false" aria-label="${esc(n)}">`;
        host.appendChild(wrap);
        const inp = wrap.querySelector("input");
        inp.value = shown(Number(r.parameters[n]));
        inp.dataset.shown = inp.value;
        inp.dataset.exact = String(r.parameters[n]); // JS's shortest exact repr of the double
        inp.addEventListener("change", () => requestFamily());
      }
    }
    for (const el of host.querySelectorAll("input.num")) el.classList.remove("invalid");
    const cert = r.certificate, v = $("family-verdict"), b = cert.box;
    v.hidden = false;
    v.className = "why " + (cert.passed ? "ok" : "warn");
    v.dataset.verdict = cert.passed ? "PASS" : "FAIL";
    v.textContent = `${r.family} ${cert.passed ? "meets all three specs over" : "fails a spec in"} the box Km ${fmt(b.km_min)}-${fmt(b.km_max)}, Tm ${fmt(b.tm_min_s)}-${fmt(b.tm_max_s)} s ` +
      `(${cert.points} points): smallest headroom ${cert.min_headroom_pct === null ? cert.min_headroom_text : fmt(cert.min_headroom_pct, 3) + " %"} ("${cert.binding}" at ${cert.worst_where}).`;
    $("family-table").innerHTML = `<tr><th>over the box</th><th>worst value</th><th>where</th></tr>` + cert.rows.map((x) =>
      `<tr data-row="${esc(x.key)}"><th>${esc(x.label)}</th><td class="${x.ok === null ? "" : x.ok ? "pass" : "fail"}">${x.value === null ? esc(x.text.replace(/ at .*$/, "")) : esc(fmt(x.value, 4)) + " " + esc(x.unit)}</td><td>${esc(x.where || "")}</td></tr>`).join("");
    $("family-eq").textContent = `C(z) at Ts = ${fmt(r.design.ts_s * 1e3, 4)} ms (${r.design.method}): ${r.design.difference_equation}`;
    if ($("family-plots").hidden) { $("family-plots").hidden = false; P.fstep.show(); P.ftri.show(); }
    const c = (n) => css(n);
    const inf = r.step_info;
    for (const [plot, v2, title] of [[P.fstep, r.step, "step"], [P.ftri, r.triangle, "triangle"]]) {
      plot.draw([{ label: "reference", stroke: c("--c-ref"), dash: [5, 4] }, { label: `${r.family} loop`, stroke: c("--c-samp") },
        { label: `P at Kc = ${fmt(r.p_kc)}`, stroke: c("--c-lin"), dash: [4, 3] }],
      [v2.t, NUL(v2.ref), NUL(v2.linear), NUL(v2.p_linear)], { sig: title });
    }
    studio.familyStep = inf.diverged ? "diverges" : `overshoot ${fmt(inf.overshoot_pct, 3)} %`;
  }

  // ---------------------------------------------------------------- precomputed map
  // The server validates map.json and sends the cells (edges, colours of map.png, outline);
  // the page draws them and asks the server which cell holds the current (Kc, Ts, delay).
  async function loadMap(text, name) {
    const msg = $("msg-map");
    try {
      const r = await api("/api/map", { text, name });
      msg.hidden = true; msg.textContent = "";
      state.map = r; studio.map = r; studio.mapError = null;
      studio.maps = (studio.maps || 0) + 1;
      $("map-name").textContent = name;
      if ($("panel-map").hidden) { $("panel-map").hidden = false; P.map0.show(); P.map1.show(); }
      renderMap();
      requestMapCell();
    } catch (e) {
      if (e.offline) return;
      studio.mapError = e.message;
      msg.textContent = "Map not loaded: " + e.message;
      msg.hidden = false;
    }
  }
  function renderMap() {
    const m = state.map, cur = studio.mapCell;
    if (!m) return;
    $("map-caption").textContent = `(${m.name}: ${m.robots} robots per cell, seed ${m.seed}; every robot passes inside the black outline; ${m.colormap})`;
    // one colour bar for both panels: the server's stops of map.png's scale
    $("map-colorbar-grad").style.background = `linear-gradient(to right, ${m.scale.map(([r, c]) => `${c} ${(100 * r).toFixed(1)}%`).join(", ")})`;
    $("map-colorbar").hidden = false;
    [P.map0, P.map1].forEach((plot, i) => {
      const cell = plot.el.parentElement, panel = m.panels[i];
      if (cell.hidden && panel) plot.show();
      cell.hidden = !panel;
      if (!panel) return;
      plot.cfg.xsplits = m.kc; plot.cfg.ysplits = m.ts_ms; // the cells' centres, on both panels
      plot.marks = [(u, ctx) => {
        for (let t = 0; t < m.ts_ms.length; t++) {
          for (let k = 0; k < m.kc.length; k++) {
            const x0 = u.valToPos(m.kc_edges[k], "x", true), x1 = u.valToPos(m.kc_edges[k + 1], "x", true);
            const y0 = u.valToPos(m.ts_edges_ms[t], "y", true), y1 = u.valToPos(m.ts_edges_ms[t + 1], "y", true);
            ctx.fillStyle = panel.color[t][k];
            ctx.fillRect(Math.min(x0, x1), Math.min(y0, y1), Math.abs(x1 - x0) + 0.5, Math.abs(y1 - y0) + 0.5);
          }
        }
        ctx.save(); ctx.strokeStyle = "#000"; ctx.lineWidth = 2 * devicePixelRatio; ctx.beginPath();
        for (const [xa, ya, xb, yb] of panel.outline) {
          ctx.moveTo(u.valToPos(xa, "x", true), u.valToPos(ya, "y", true));
          ctx.lineTo(u.valToPos(xb, "x", true), u.valToPos(yb, "y", true));
        }
        ctx.stroke(); ctx.restore();
      }];
      const here = cur && cur.key === m.key && cur.delay === panel.delay;
      const title = `delay ${panel.delay}: every robot passes in ${panel.n_feasible} of ${panel.cells} cells`;
      plot.el.dataset.title = title;
      plot.draw([{ label: here ? "current design (Kc, Ts)" : "current design: other delay", stroke: "#e0731a", points: true }],
        [null, here ? [[cur.kc], [cur.ts_s * 1e3]] : [[], []]],
        { ranges: { x: [m.kc_edges[0], m.kc_edges[m.kc_edges.length - 1]], y: [m.ts_edges_ms[0], m.ts_edges_ms[m.ts_edges_ms.length - 1]] },
          sig: title, onDraw: (u, ctx) => { // over the cells: a white ring and an orange cross
            if (here) { mark(u, ctx, cur.kc, cur.ts_s * 1e3, "o", "#fff", 8); mark(u, ctx, cur.kc, cur.ts_s * 1e3, "x", "#e0731a", 5); } } });
      let h = cell.querySelector(".maptitle");
      if (!h) { h = document.createElement("div"); h.className = "maptitle caption"; cell.prepend(h); }
      h.textContent = title;
    });
  }
  const mapJob = { inflight: false, again: false };
  async function requestMapCell() {
    if (!state.map) return;
    if (mapJob.inflight) { mapJob.again = true; return; }
    mapJob.inflight = true; mapJob.again = false;
    try {
      const delay = Number($("num-timing_delay").value);
      const r = await api("/api/map_cell", { key: state.map.key, controls: readControls(), delay: delay === 1 ? 1 : 0 });
      studio.mapCell = r; studio.mapCells = (studio.mapCells || 0) + 1;
      const c = r.cell;
      $("map-marker").textContent = `Current design Kc = ${fmt(r.kc)}, Ts = ${fmt(r.ts_s * 1e3)} ms, delay ${r.delay} (the timing control's): ` +
        (c ? `in the cell Kc = ${fmt(c.kc)}, Ts = ${fmt(c.ts_s * 1e3)} ms: pass rate ${fmt(c.pass_rate)} (${c.failed} of ${c.robots} robots fail), ` +
          (c.feasible ? "inside the region where every robot passes." : "outside the region where every robot passes.") : r.reason + ".");
      renderMap();
    } catch (e) {
      if (!e.offline) {
        $("map-marker").textContent = "Current design not placed: " + e.message;
        studio.mapCell = null; renderMap(); // the marker was of another design
      }
    } finally {
      mapJob.inflight = false;
      if (mapJob.again) requestMapCell();
    }
  }

  function setBox(name, v) {
    const t = shown(v);
    $("num-" + name).value = t;
    state.exact[name] = { shown: t, value: v };
  }
  // what a box stands for: the exact value the page wrote there, or the text typed over it
  function boxValue(name) {
    const text = $("num-" + name).value, e = state.exact[name];
    return e && e.shown === text ? e.value : text;
  }
  function setValues(values) {
    for (const spec of state.schema.controls) {
      if (!(spec.name in values)) continue;
      const v = values[spec.name];
      setBox(spec.name, v);
      const x = numeric(v);
      if (isFinite(x) && x > 0) $("rng-" + spec.name).value = sliderPos(spec, x);
    }
    if ("mode" in values) $("mode").value = values.mode;
    if ("disturbance" in values) $("disturbance").checked = !!values.disturbance;
    dimGroups();
  }

  function dimGroups() {
    const closed = $("mode").value === "closed-loop";
    for (const sec of document.querySelectorAll(".group[data-group]")) {
      const g = sec.dataset.group;
      sec.classList.toggle("dim", (closed && g === "Open-loop controller") || (!closed && g === "Feedback"));
    }
  }

  // The raw text of every box goes to the server, which validates it (and names what is wrong).
  // The margin targets as typed (empty: none); the server validates and judges them.
  const TARGETS = ["gain_margin_db", "phase_margin_deg"];
  function readTargets() {
    const out = {};
    for (const k of TARGETS) { const v = $("num-target_" + k).value.trim(); out[k] = v === "" ? null : v; }
    return out;
  }
  function wireTargets() {
    for (const k of TARGETS) $("num-target_" + k).addEventListener("change", (ev) => schedule(ev.timeStamp || performance.now()));
  }
  function renderTargets(d) {
    const host = $("targets-verdict"), t = d.bode.targets, rb = d.bode.ramp_bound;
    for (const k of TARGETS) { // written only when they change: an unchanged view costs no style pass
      const msg = $("msg-target_" + k), num = $("num-target_" + k);
      if (!msg.hidden) msg.hidden = true;
      if (num.classList.contains("invalid")) num.classList.remove("invalid");
    }
    const rows = t.map((x) => {
      const v = x.status === "pass" ? "PASS" : x.status === "fail" ? "FAIL" : "not meaningful";
      return `<div data-target="${esc(x.target)}" data-verdict="${esc(v)}"><b class="${x.passed ? "pass" : "fail"}">${v}</b> ${esc(x.detail)}</div>`;
    });
    rows.push(`<div data-target="ramp_bound" data-verdict="${rb.met ? "PASS" : "FAIL"}"><b class="${rb.met ? "pass" : "fail"}">${rb.met ? "PASS" : "FAIL"}</b> ` +
      `ramp error as a bound on |L|: Kv = Kc Km = ${esc(fmt(rb.kv, 4))} 1/s, at least ${esc(fmt(rb.kv_min, 4))} 1/s (the low-frequency line on the Bode magnitude)</div>`);
    setHTML(host, rows.join(""));
    studio.targets = t;
  }
  function targetOf(d, name) { return d.bode.targets.find((x) => x.target === name) || null; }
  const verdictColor = (x) => (x && x.status === "pass" ? "#17803d" : "#c62828");

  function readControls() {
    const out = { mode: $("mode").value, disturbance: $("disturbance").checked };
    for (const spec of state.schema.controls) out[spec.name] = boxValue(spec.name);
    return out;
  }
  studio.readControls = readControls; // the live panel (live.js) runs the design shown

  // ---------------------------------------------------------------- undo and redo
  // Every design the views were computed for (the controls as sent), in order. A continuous
  // gesture (a slider moved, a pole dragged) is one entry: its updates replace each other.
  const hist = { list: [], at: -1, restoring: false, gesture: null, gestureAt: -1 };
  studio.undo = { at: -1, n: 0 };
  function recordDesign(controls) {
    if (hist.restoring) { hist.restoring = false; return; } // the undo/redo's own update
    const cur = hist.list[hist.at];
    if (cur && JSON.stringify(cur) === JSON.stringify(controls)) return;
    const changed = cur ? Object.keys(controls).filter((k) => JSON.stringify(cur[k]) !== JSON.stringify(controls[k])) : [];
    const prev = hist.list[hist.at - 1];
    const sameGesture = hist.gesture && hist.gestureAt === hist.at && hist.at > 0 && changed.length === 1 && changed[0] === hist.gesture &&
      Object.keys(controls).every((k) => k === hist.gesture || JSON.stringify(prev[k]) === JSON.stringify(controls[k]));
    if (sameGesture) hist.list[hist.at] = { ...controls };
    else {
      hist.list.splice(hist.at + 1);
      hist.list.push({ ...controls });
      hist.at = hist.list.length - 1;
      if (hist.list.length > 200) { hist.list.shift(); hist.at -= 1; }
      hist.gestureAt = hist.gesture ? hist.at : -1;
    }
    showUndo();
  }
  function showUndo() {
    studio.undo = { at: hist.at, n: hist.list.length };
    $("undo").disabled = hist.at <= 0;
    $("redo").disabled = hist.at >= hist.list.length - 1;
  }
  function undoRedo(step) {
    const to = hist.at + step;
    if (to < 0 || to >= hist.list.length) return;
    hist.at = to; hist.restoring = true; hist.gesture = null;
    setValues(hist.list[to]);
    showUndo();
    schedule(performance.now());
  }

  // ---------------------------------------------------------------- talking to the server
  async function api(path, body, seq) {
    const headers = { "Content-Type": "application/json" };
    if (seq !== undefined) { headers["X-Studio-Client"] = state.client; headers["X-Studio-Seq"] = String(seq); }
    let res;
    try {
      res = await fetch(path, { method: "POST", headers, body: JSON.stringify(body) });
    } catch (e) {
      setOffline(true);
      const err = new Error("server not reachable");
      err.offline = true;
      throw err;
    }
    setOffline(false);
    let data;
    try { data = await res.json(); } catch (e) { data = { error: `${res.status} ${res.statusText}` }; }
    if (!res.ok) {
      const err = new Error(data.error || `request failed (${res.status})`);
      err.field = data.field; err.status = res.status;
      throw err;
    }
    return data;
  }

  function setOffline(off) {
    if (studio.offline === off) return;
    studio.offline = off;
    $("offline").hidden = !off;
    document.body.classList.toggle("offline", off);
    if (off) $("status").textContent = "server not reachable";
  }

  function schedule(t0) {
    const now = performance.now();
    const t = (typeof t0 === "number" && t0 > 0 && t0 <= now) ? t0 : now;
    if (state.pendingT0 === null) state.pendingT0 = t;
    state.lastInputT = t; // the newest input: what the next request will show
    studio.busy = true;
    if (state.inflight) { state.dirty = true; return; }
    sendUpdate();
  }

  // One /api/update in flight at a time. Its answer is drawn in the next animation frame (two
  // answers arriving within one frame: only the newer is drawn), and a change made meanwhile
  // goes out as soon as the answer arrives, before it is drawn: the server computes the next
  // views while the browser draws these.
  const idents = new Map(); // identification views by key (the answers that say "same")
  async function sendUpdate() {
    state.inflight = true;
    state.dirty = false;
    const t0 = state.pendingT0;
    const tShown = state.lastInputT ?? t0; // the newest input this request's controls hold
    state.pendingT0 = null;
    const controls = readControls();
    const seq = ++state.seq;
    let answer = null;
    try {
      const tReq = performance.now();
      const key = state.data && state.data.ident.key;
      const have = key ? { ident: key } : {};
      const data = await api("/api/update", { controls, have, targets: readTargets() }, seq);
      answer = { data, controls, t0, tShown, tReq, tResp: performance.now(), have: key };
    } catch (e) {
      if (e.status !== 409) {
        state.answer = null; // an answer not drawn yet is older than this refusal
        showError(e); if (!e.offline) clearViews();
      }
    } finally {
      state.inflight = false;
      if (state.dirty) sendUpdate();
    }
    if (answer) {
      const prev = state.answer;
      if (prev) answer.t0 = Math.min(prev.t0, answer.t0); // its inputs are shown by this one
      state.answer = answer;
      if (!prev) requestAnimationFrame(drawAnswer);
    } else settleBusy();
  }
  // busy until nothing is in flight, waiting or undrawn, two frames on (tests and the
  // benchmark wait for it)
  function settleBusy() {
    requestAnimationFrame(() => requestAnimationFrame(() => { studio.busy = state.inflight || state.dirty || !!state.answer; checkSettled(); }));
  }
  // What waits for the updates to settle (a gesture's undo step ends once its last answer is
  // drawn) is checked when they settle, not polled: a poll per animation frame, started anew
  // by each key press of a slide, kept the page asking for frames throughout a drag, on the
  // main thread the answers wait for. One waiter per key: a slide's key presses (a change
  // event each) replace each other.
  const settleWaiters = new Map();
  function whenSettled(key, busy, fn) {
    settleWaiters.set(key, { busy, fn });
    checkSettled();
  }
  function checkSettled() {
    for (const [key, w] of settleWaiters) if (!w.busy()) { settleWaiters.delete(key); w.fn(); }
  }
  function drawAnswer() {
    const a = state.answer;
    state.answer = null;
    if (!a) return;
    const { data, controls, t0, tShown, tReq, tResp } = a;
    const tDraw = performance.now();
    // the identification test did not change (a Kc change): keep the view and its plot
    const identSame = !!data.ident.same;
    if (identSame) data.ident = idents.get(a.have) || (state.data && state.data.ident);
    else if (data.ident.key) { idents.set(data.ident.key, data.ident); if (idents.size > 4) idents.delete(idents.keys().next().value); }
    state.identSame = identSame && !!state.data && state.data.ident === data.ident;
    clearError();
    state.data = data; studio.data = data;
    state.controls = controls;
    recordDesign(controls);
    if (data.interval) {
      const fresh = !state.interval || state.interval.key !== data.interval.key;
      state.interval = data.interval;
      if (fresh) { studio.intervals += 1; document.body.dataset.intervals = String(studio.intervals); }
    }
    renderAll(data);
    requestTiming(); // the same design under the timing model (its own request)
    requestMapCell(); // and its place on a loaded map
    requestFamily(); // and the chosen family on the new box, Ts or Kc
    const tRendered = performance.now();
    // posted from this animation frame: delivered once the frame it drew has been painted
    const ch = new MessageChannel();
    ch.port1.onmessage = () => {
      const tPaint = performance.now();
      studio.updates += 1;
      studio.lastMs = tPaint - t0;
      studio.history.push({ total: studio.lastMs, server: data.server_ms, roundTrip: tResp - tReq,
        render: tRendered - tDraw, wait: tDraw - tResp, t0, tPaint, trail: tPaint - tShown });
      if (studio.history.length > 400) studio.history.shift();
      document.body.dataset.updates = String(studio.updates);
      setText($("status"), `updated in ${studio.lastMs.toFixed(0)} ms (server ${data.server_ms.toFixed(0)} ms)`);
    };
    ch.port2.postMessage(0);
    if (!data.interval && state.intervalWanted !== data.interval_key) fetchInterval(controls, data.interval_key);
    settleBusy();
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
      setText($("interval-text"), "feasible Kc interval: " + e.message);
    } finally {
      if (state.intervalWanted === key) state.intervalWanted = null;
    }
  }

  // A refusal is shown next to the field it names (or at the top of the controls).
  function showError(e) {
    studio.errors += 1;
    studio.error = e.message;
    document.body.dataset.errors = String(studio.errors);
    clearFieldMessages();
    if (e.offline) return; // the offline banner says it
    $("views").classList.add("stale");
    const msg = e.field && $("msg-" + e.field);
    if (msg) {
      msg.textContent = "Not applied: " + e.message;
      msg.hidden = false;
      $("num-" + e.field).classList.add("invalid");
      msg.scrollIntoView({ block: "nearest" });
    } else {
      const box = $("general-msg");
      box.textContent = "Not applied: " + e.message;
      box.hidden = false;
    }
    $("status").textContent = "input refused: see the message by the control";
  }
  // The views were of other controls: verdicts, readouts and plots go until an input is accepted.
  const MAIN_PLOTS = ["step", "tri", "cmd", "mag", "phase", "rel", "locus", "zplane", "nyquist", "xy", "ident"];
  function clearViews() {
    state.data = null; studio.data = null; state.identSame = false;
    const body = document.querySelector("#specs tbody");
    body._shape = null;
    body.innerHTML =
      `<tr class="cleared"><td colspan="3">No verdicts: the last input was refused (see the message by the control). The views return once it is corrected.</td></tr>`;
    for (const id of ["kc-why", "margins", "step-readout", "step-caption", "fit", "locus-caption", "rel-caption", "xy-caption", "kcinfo"]) {
      const el = $(id);
      if (el) { el.textContent = ""; if (id === "kc-why") el.className = "why"; }
    }
    $("kcbar").replaceChildren(); $("kcbar")._marks = "";
    for (const k of MAIN_PLOTS) P[k].clear();
    studio.cleared = (studio.cleared || 0) + 1;
  }
  function clearFieldMessages() {
    // called on every answer: nothing is written to what is already clear
    for (const el of document.querySelectorAll(".msg")) { if (!el.hidden) el.hidden = true; if (el.firstChild) el.textContent = ""; }
    for (const el of document.querySelectorAll("input.num.invalid")) el.classList.remove("invalid");
    if (!$("general-msg").hidden) $("general-msg").hidden = true;
  }
  function clearError() {
    studio.error = null;
    if ($("views").classList.contains("stale")) $("views").classList.remove("stale");
    clearFieldMessages();
  }

  // ---------------------------------------------------------------- rendering
  function renderAll(d) {
    renderSpecs(d);
    renderResponse(P.step, d.step, d, true);
    renderResponse(P.tri, d.triangle, d, false);
    renderCommand(d);
    renderBode(d);
    renderRel(d);
    renderLocus(d);
    renderZ(d);
    renderNyquist(d);
    renderNichols(d);
    renderTargets(d);
    renderXY(d);
    if (!state.identSame) renderIdent(d);
    renderInterval();
  }

  function cellMargin(r) {
    if (r.unit === "|z|") return `max |z| ${fmt(r.value, 4)} (stable below 1)`;
    if (r.unit === "reversals") return r.value === null ? "does not settle" : `${fmt(r.value, 3)} reversals (at most ${fmt(r.value + r.margin, 3)})`;
    if (r.margin === null) return "";
    return `margin ${r.margin > 0 ? "+" : ""}${fmt(r.margin, 3)} ${r.unit}`;
  }
  function renderSpecs(d) {
    const rows = d.specs.map((s) => {
      const cell = (r, model) => `<td class="verdict ${r.ok ? "pass" : "fail"}" data-spec="${s.key}" data-model="${model}">` +
        `<b>${r.ok ? "PASS" : "FAIL"}</b><span class="margin">${esc(cellMargin(r))}</span><small>${esc(r.text)}</small></td>`;
      return [`<th>${esc(s.name)}</th>`, cell(s.linear, "linear"), cell(s.robot, "robot")];
    });
    // along a drag most cells keep their text: only the cells that changed are rewritten
    // (rewriting the table laid out and painted all of it on every update)
    const body = document.querySelector("#specs tbody");
    const shape = d.specs.map((s) => s.key).join("|");
    if (body._shape !== shape) {
      body.innerHTML = rows.map((r) => `<tr>${r.join("")}</tr>`).join("");
      body._shape = shape;
      rows.forEach((r, i) => r.forEach((h, j) => { body.rows[i].cells[j]._html = h; }));
      return;
    }
    rows.forEach((r, i) => r.forEach((h, j) => {
      const tr = body.rows[i];
      if (tr.cells[j]._html === h) return;
      tr.cells[j].outerHTML = h;
      tr.cells[j]._html = h;
    }));
  }

  // The linear model and the robot on separate y-axes once G(s)'s range is far from the
  // robot's (a diverging loop): the robot keeps its own scale and stays readable.
  function renderResponse(plot, v, d, isStep) {
    const robot = finite([v.ref, v.robot_left, v.robot_right]);
    const lin = finite([v.linear]);
    const span = robot[1] - robot[0];
    const apart = !(lin[0] >= robot[0] - span && lin[1] <= robot[1] + span);
    const linScale = apart ? "lin" : "y";
    const c = (n) => css(n);
    const series = [
      { label: "reference", stroke: c("--c-ref"), dash: [5, 4] },
      { label: apart ? "G(s) (right axis)" : "G(s)", stroke: c("--c-lin"), scale: linScale, axisLabel: "G(s) deg (own axis)" },
      { label: "robot left", stroke: c("--c-left") },
      { label: "robot right", stroke: c("--c-right") },
    ];
    const lim = d.limits.ramp_error_deg;
    plot.marks = isStep ? [(u, ctx) => { // the step's characteristics, from the server's step_info
      const fin = v.final_deg, st = v.start_s;
      band(u, ctx, "y", 0.98 * fin, 1.02 * fin, "rgba(31,111,209,0.08)"); // the 2 % settling band
      for (const [k, color] of [["linear", css("--c-lin")], ["robot_left", css("--c-left")]]) {
        const inf = v.info[k];
        if (!inf || inf.diverged) continue;
        if (inf.settling_s !== null) vline(u, ctx, st + inf.settling_s, color);
        const ys = v[k];
        let at = -1;
        for (let i = 0; i < ys.length; i++) if (ys[i] !== null && (at < 0 || ys[i] > ys[at])) at = i;
        if (at >= 0) mark(u, ctx, v.t[at], ys[at], "o", color, 4); // the peak (overshoot)
      }
    }] : [(u, ctx) => { // the ramp-error limit around the reference
      const xs = u.data[0], ref = u.data[1];
      // the ramp-error requirement: green while met, red where the table says it fails
      ctx.save(); ctx.fillStyle = fails(d, "ramp") ? "rgba(198,40,40,0.16)" : "rgba(23,128,61,0.10)"; ctx.beginPath();
      for (let i = 0; i < xs.length; i++) ctx.lineTo(u.valToPos(xs[i], "x", true), u.valToPos(ref[i] + lim, "y", true));
      for (let i = xs.length - 1; i >= 0; i--) ctx.lineTo(u.valToPos(xs[i], "x", true), u.valToPos(ref[i] - lim, "y", true));
      ctx.closePath(); ctx.fill(); ctx.restore();
    }];
    plot.draw(series, [v.t, NUL(v.ref), NUL(v.linear), NUL(v.robot_left), NUL(v.robot_right)],
      { sig: apart ? "apart" : "shared", ranges: apart ? { y: robot } : null });
    plot.el.dataset.linearAxis = apart ? "own" : "shared";
    if (isStep) {
      const inf = v.info;
      const one = (k, name) => inf[k].diverged ? `${name}: diverges` :
        `${name}: overshoot ${fmt(inf[k].overshoot_pct, 3)} %, rise ${fmt(inf[k].rise_s, 3)} s, settling (2 %) ${fmt(inf[k].settling_s, 3)} s, ` +
        `steady-state error ${fmt(inf[k].final_error_deg, 3)} deg`;
      setText($("step-readout"), [one("linear", "G(s)"), one("robot_left", "robot left"), one("robot_right", "robot right")].join(" | "));
      setText($("step-caption"), `(${fmt(v.final_deg)} deg step at ${fmt(v.start_s)} s; o peak, dashed settling time, shaded the 2 % band${apart ? "; G(s) diverges: its own axis at right" : ""})`);
    }
  }

  function renderCommand(d) {
    const c = d.command, lim = c.limit_pct;
    const sat = fails(d, "saturation");
    P.cmd.el.dataset.requirement = sat ? "violated" : "met";
    P.cmd.marks = [(u, ctx) => {
      // the saturation limit: a grey dashed bound while met, solid red once the command passes it
      for (const y of [lim, -lim]) hline(u, ctx, y, sat ? "#c62828" : "#8a929c", sat ? [] : [5, 4]);
      // the peak command of the robot (the saturation spec's value), marked where it occurs
      let at = -1, k = "robot_left";
      for (const key of ["robot_left", "robot_right"]) c[key].forEach((y, i) => { if (y !== null && (at < 0 || Math.abs(y) > Math.abs(c[k][at]))) { at = i; k = key; } });
      if (at >= 0) mark(u, ctx, c.t[at], c[k][at], "o", sat ? "#c62828" : "#1d232b", 4);
      band(u, ctx, "y", lim, 1e12, "rgba(198,40,40,0.10)");
      band(u, ctx, "y", -1e12, -lim, "rgba(198,40,40,0.10)");
    }];
    const r = finite([c.linear, c.robot_left, c.robot_right, [lim, -lim]]);
    const rr = finite([c.robot_left, c.robot_right, [lim * 1.2, -lim * 1.2]]);
    const apart = r[1] - r[0] > 4 * (rr[1] - rr[0]);
    P.cmd.draw([{ label: apart ? "G(s) loop (right axis)" : "G(s) loop", stroke: css("--c-lin"), scale: apart ? "lin" : "y", axisLabel: "G(s) u % (own axis)" },
      { label: "robot left", stroke: css("--c-left") }, { label: "robot right", stroke: css("--c-right") }],
    [c.t, NUL(c.linear), NUL(c.robot_left), NUL(c.robot_right)], { sig: apart ? "apart" : "shared", ranges: apart ? { y: rr } : null });
  }

  function renderBode(d) {
    const b = d.bode, open = d.mode === "open-loop", m = b.margins;
    $("bode-title").textContent = open ? "Bode: L = Kc G (feedback view), S, T, and the open-loop series T_OL = G C_OL" : "Bode: L = Kc G, S = 1/(1+L), T = L/(1+L)";
    const c = (n) => css(n);
    const mag = [
      { label: "|L(z)|", stroke: c("--c-samp") }, { label: "|L(s)|", stroke: c("--c-lin"), dash: [4, 3] },
      { label: "|S(z)|", stroke: c("--c-s") }, { label: "|T(z)|", stroke: c("--c-t") },
    ];
    const data = [b.w, NUL(b.ld_mag_db), NUL(b.lc_mag_db), NUL(b.s_mag_db), NUL(b.t_mag_db)];
    if (open && b.tol_mag_db) { mag.push({ label: "|T_OL|", stroke: c("--c-tol") }); data.push(NUL(b.tol_mag_db)); }
    // the ramp-error spec as a bound: |L| must stay above this line at low frequency
    const rb = b.ramp_bound, bound = new Map(rb.w.map((w, i) => [w, rb.db[i]]));
    mag.push({ label: "ramp bound", stroke: rb.met ? "rgba(23,128,61,0.8)" : "#c62828", dash: [2, 3], width: 2 });
    data.push(b.w.map((w) => (bound.has(w) ? bound.get(w) : null)));
    const gm = targetOf(d, "gain_margin"), pm = targetOf(d, "phase_margin");
    P.mag.marks = [(u, ctx) => {
      vline(u, ctx, m.gain_crossover_rad_s, "#c62828"); vline(u, ctx, m.phase_crossover_rad_s, "#555");
      if (gm) hline(u, ctx, -gm.required, verdictColor(gm), [6, 4]); // |L| at the phase crossover must be below
    }];
    P.mag.draw(mag, data, { sig: open ? "open" : "closed" });
    const ph = [{ label: "arg L(z)", stroke: c("--c-samp") }, { label: "arg L(s)", stroke: c("--c-lin"), dash: [4, 3] }];
    const pdata = [b.w, NUL(b.ld_phase_deg), NUL(b.lc_phase_deg)];
    if (open && b.tol_phase_deg) { ph.push({ label: "arg T_OL", stroke: c("--c-tol") }); pdata.push(NUL(b.tol_phase_deg)); }
    P.phase.marks = [(u, ctx) => {
      band(u, ctx, "y", -180.5, -179.5, "rgba(0,0,0,0.5)");
      if (pm) hline(u, ctx, -180 + pm.required, verdictColor(pm), [6, 4]); // the phase at crossover must be above
      vline(u, ctx, m.gain_crossover_rad_s, "#c62828"); vline(u, ctx, m.phase_crossover_rad_s, "#555");
      if (!m.unstable && m.phase_margin_deg !== null && m.gain_crossover_rad_s !== null) {
        const x = u.valToPos(m.gain_crossover_rad_s, "x", true);
        const y0 = u.valToPos(-180, "y", true), y1 = u.valToPos(-180 + m.phase_margin_deg, "y", true);
        ctx.save(); ctx.strokeStyle = "#c62828"; ctx.lineWidth = 3 * devicePixelRatio; ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke(); ctx.restore();
      }
    }];
    const pr = finite([b.ld_phase_deg, b.lc_phase_deg, [-190, 0]]);
    P.phase.draw(ph, pdata, { sig: open ? "open" : "closed", ranges: { y: [Math.max(pr[0], -400), Math.min(pr[1], 20)] } });
    // an unstable loop's "margins" are negative distances past instability: say unstable
    const sampledText = m.unstable
      ? `Sampled loop: unstable (Kc = ${fmt(d.root_locus.kc)} is past the stability limit Kc = ${fmt(m.kc_stability_limit)}): no gain or phase margin; peak |S| not defined. `
      : null;
    setText($("margins"), sampledText ? sampledText +
      `Continuous L(s): phase margin ${fmt(m.phase_margin_continuous_deg, 3)} deg, infinite gain margin. Nyquist frequency ${fmt(b.nyquist_rad_s, 3)} rad/s.` :
      `Sampled loop: gain margin ${fmt(m.gain_margin_db, 3)} dB (x${fmt(m.gain_margin, 3)}) at ${fmt(m.phase_crossover_rad_s, 3)} rad/s ` +
      `(stable for Kc < ${fmt(m.kc_stability_limit)}); phase margin ${fmt(m.phase_margin_deg, 3)} deg at ${fmt(m.gain_crossover_rad_s, 3)} rad/s ` +
      `(red bar); peak |S| ${fmt(m.peak_sensitivity, 3)}. Continuous L(s): phase margin ${fmt(m.phase_margin_continuous_deg, 3)} deg, infinite gain margin. ` +
      `Nyquist frequency ${fmt(b.nyquist_rad_s, 3)} rad/s.`);
  }

  function renderRel(d) {
    const r = d.bode.relative_sensitivity, c = (n) => css(n);
    P.rel.draw([
      { label: "closed loop, Km", stroke: c("--c-lin") }, { label: "closed loop, Tm", stroke: c("--c-samp") },
      { label: "open loop, Km", stroke: c("--c-lin"), dash: [5, 4] }, { label: "open loop, Tm", stroke: c("--c-samp"), dash: [5, 4] },
    ], [d.bode.w, NUL(r.cl_km_db), NUL(r.cl_tm_db), NUL(r.ol_km_db), NUL(r.ol_tm_db)]);
    setText($("rel-caption"), "Closed loop = S0 x open loop (handout 3.2): feedback divides the model's relative error by |1 + L| " +
      "below the crossover. Evaluated at the model point Km, Tm with Kc (and To for the open loop).");
  }

  // The locus view fitted to what a student reads on it: the open-loop poles, the current
  // closed-loop poles and the feasible segment (not the far ends of the branches, which
  // squeezed the poles at 0 and -1/Tm into one point), with a margin around them.
  function locusView(r, feasible) {
    const xs = [0], ys = [0];
    const add = (p) => { if (p && p[0] !== null && p[1] !== null && isFinite(p[0]) && isFinite(p[1])) { xs.push(p[0]); ys.push(p[1]); } };
    for (const p of [...r.open_loop_poles, ...r.poles_continuous, ...r.poles_sampled]) add(p);
    // the family's zeros and poles, but not a derivative filter's far pole (-N/Td): it would
    // squeeze the poles that matter into a few pixels
    if (studio.family) for (const sg of studio.family.singularities) if (sg.s[0] > -200) add(sg.s);
    for (const [re, im] of feasible) re.forEach((x, i) => add([x, im[i]]));
    // and room to drag: the branches up to 1.6 times the current gain
    for (const br of [...r.continuous, ...r.sampled]) br.re.forEach((x, i) => { if (r.gains[i] <= 1.6 * r.kc) add([x, br.im[i]]); });
    const lo = Math.min(...xs), hi = Math.max(...xs), top = Math.max(...ys.map(Math.abs));
    const span = Math.max(hi - lo, 2 * top, 1e-9), pad = 0.15 * span;
    return [[lo - pad, hi + pad], [-top - pad, top + pad]];
  }
  function renderLocus(d) {
    const r = d.root_locus, c = (n) => css(n);
    const iv = state.interval && state.interval.key === d.interval_key ? state.interval : null;
    const series = [
      { label: "continuous", stroke: c("--c-lin") }, { label: "continuous, branch 2", stroke: c("--c-lin") },
      { label: "sampled, s = ln(z)/Ts", stroke: c("--c-samp") }, { label: "sampled, branch 2", stroke: c("--c-samp") },
      { label: iv && iv.feasible ? "feasible Kc" : (iv ? "feasible Kc: none" : "feasible Kc: computing..."), stroke: iv && iv.feasible ? c("--c-feas") : "rgba(0,0,0,0)", width: 6 },
      { label: "feasible, branch 2", stroke: iv && iv.feasible ? c("--c-feas") : "rgba(0,0,0,0)", width: 6 },
    ];
    const data = [null, [r.continuous[0].re, r.continuous[0].im], [r.continuous[1].re, r.continuous[1].im],
      [r.sampled[0].re, r.sampled[0].im], [r.sampled[1].re, r.sampled[1].im]];
    for (const br of r.sampled) {
      const inI = (i) => iv && iv.feasible && r.gains[i] >= iv.kc_min && r.gains[i] <= iv.kc_max;
      data.push([br.re.map((x, i) => (inI(i) ? x : null)), br.im.map((y, i) => (inI(i) ? y : null))]);
    }
    const unstable = fails(d, "stability");
    P.locus.el.dataset.requirement = unstable ? "violated" : "met";
    P.locus.marks = [(u, ctx) => {
      // the stability boundary: Re s > 0 shaded, the imaginary axis red once a pole is past it
      const x0 = u.valToPos(0, "x", true), right = u.bbox.left + u.bbox.width;
      if (x0 < right) { ctx.save(); ctx.fillStyle = unstable ? "rgba(198,40,40,0.14)" : "rgba(198,40,40,0.05)"; ctx.fillRect(Math.max(x0, u.bbox.left), u.bbox.top, right - Math.max(x0, u.bbox.left), u.bbox.height); ctx.restore(); }
      vline(u, ctx, 0, unstable ? "#c62828" : "#999");
      for (const p of r.open_loop_poles) mark(u, ctx, p[0], p[1], "x", "#1d232b", 6);
      for (const p of r.poles_continuous) mark(u, ctx, p[0], p[1], "square", c("--c-lin"), 4);
      for (const p of r.poles_sampled) mark(u, ctx, p[0], p[1], "square", c("--c-samp"), 4);
      // the chosen family's C(s): zeros as circles, poles as crosses (drag them)
      famMarks(u, ctx, "s");
    }];
    const rg = equalRanges(P.locus.el, ...locusView(r, data.slice(5)));
    P.locus.draw(series, data, { sig: String(!!iv) + (iv && iv.feasible), ranges: rg });
    P.locus.el.dataset.feasibleLegend = series[4].label;
    const pz = r.poles_sampled_z.map((p) => `${fmt(p[0], 4)}${p[1] >= 0 ? "+" : "-"}${fmt(Math.abs(p[1]), 3)}j`);
    setText($("locus-caption"), `Closed-loop poles at Kc = ${fmt(r.kc)}: z = ${pz.join(", ")}; ` +
      `the sampled loop crosses into Re s > 0 at Kc = ${fmt(r.kc_stability_limit)}.`);
  }

  // A family's zeros (circles) and poles (crosses) on the s- or z-plane: the loop's controller
  // in purple, a 2-DOF design's feedforward C_OL (off the loop: it shapes the response to the
  // reference, not these poles) in teal.
  function famMarks(u, ctx, plane) {
    if (!studio.family) return;
    for (const sg of studio.family.singularities) {
      mark(u, ctx, sg[plane][0], sg[plane][1], sg.kind === "zero" ? "circle" : "x", sg.part === "feedforward" ? css("--c-tol") : "#8e24aa", 6);
    }
  }
  function renderZ(d) {
    const r = d.root_locus, c = (n) => css(n);
    const th = Array.from({ length: 181 }, (_, i) => (2 * Math.PI * i) / 180);
    const unstable = fails(d, "stability");
    P.zplane.el.dataset.requirement = unstable ? "violated" : "met";
    // the stability boundary: red once a closed-loop pole is outside it
    const series = [{ label: unstable ? "unit circle (a pole outside: unstable)" : "unit circle", stroke: unstable ? "#c62828" : "#888", dash: unstable ? undefined : [4, 3], width: unstable ? 2 : 1 },
      { label: "sampled locus", stroke: c("--c-samp") }, { label: "branch 2", stroke: c("--c-samp") }];
    const data = [null, [th.map(Math.cos), th.map(Math.sin)], [r.sampled_z[0].re, r.sampled_z[0].im], [r.sampled_z[1].re, r.sampled_z[1].im]];
    P.zplane.marks = [(u, ctx) => {
      for (const p of r.open_loop_poles_z) mark(u, ctx, p[0], p[1], "x", "#1d232b", 6);
      for (const p of r.poles_sampled_z) mark(u, ctx, p[0], p[1], "square", c("--c-samp"), 4);
      famMarks(u, ctx, "z"); // the family's zeros and poles at z = exp(s Ts) (drag them)
    }];
    const fz = studio.family ? studio.family.singularities.map((sg) => sg.z) : [];
    const pts = [...r.poles_sampled_z.map((p) => p[0]), ...fz.map((p) => p[0]), -1.1, 1.1];
    const ptsy = [...r.poles_sampled_z.map((p) => p[1]), ...fz.map((p) => p[1]), -1.1, 1.1];
    P.zplane.draw(series, data, { ranges: equalRanges(P.zplane.el, finite([pts]), finite([ptsy])) });
  }

  function renderNyquist(d) {
    const b = d.bode, c = (n) => css(n);
    const neg = (a) => a.map((v) => (v === null ? null : -v));
    P.nyquist.marks = [(u, ctx) => mark(u, ctx, -1, 0, "plus", "#c62828", 7)];
    // the view: around -1 and the part of the curve that matters (the start is near -inf)
    const xr = [-3, 1], yr = [-2.5, 2.5];
    P.nyquist.draw([{ label: "L(e^jwTs), w > 0", stroke: c("--c-samp") }, { label: "w < 0", stroke: c("--c-samp"), dash: [4, 3] }],
      [null, [b.ld_re, b.ld_im], [b.ld_re, neg(b.ld_im)]], { ranges: equalRanges(P.nyquist.el, xr, yr) });
  }

  // Nichols: |L| in dB against its unwrapped phase, sampled and continuous; the critical point
  // (-180 deg, 0 dB) and the margin targets: |L| at most -GM dB where the phase is -180 deg,
  // the phase at least -180 + PM deg where |L| is 0 dB.
  function renderNichols(d) {
    const b = d.bode, c = (n) => css(n);
    const gm = targetOf(d, "gain_margin"), pm = targetOf(d, "phase_margin");
    P.nichols.marks = [(u, ctx) => {
      mark(u, ctx, -180, 0, "plus", "#c62828", 7);
      if (gm) hline(u, ctx, -gm.required, verdictColor(gm), [6, 4]);
      if (pm) vline(u, ctx, -180 + pm.required, verdictColor(pm));
    }];
    const ph = finite([b.ld_phase_deg, b.lc_phase_deg, [-200, -90]]);
    const xr = [Math.max(ph[0], -360), Math.min(ph[1], 0)];
    P.nichols.draw([{ label: "L(z)", stroke: c("--c-samp") }, { label: "L(s)", stroke: c("--c-lin"), dash: [4, 3] }],
      [null, [b.ld_phase_deg, NUL(b.ld_mag_db)], [b.lc_phase_deg, NUL(b.lc_mag_db)]],
      { ranges: { x: xr, y: [-40, 40] } });
  }

  function renderXY(d) {
    const xy = d.xy, n = xy.x_cm.length;
    P.xy.marks = [(u, ctx) => { mark(u, ctx, xy.x_cm[0], xy.y_cm[0], "o", "#333"); mark(u, ctx, xy.x_cm[n - 1], xy.y_cm[n - 1], "x", css("--c-lin")); }];
    P.xy.draw([{ label: "path", stroke: css("--c-lin") }], [null, [xy.x_cm, xy.y_cm]],
      { ranges: equalRanges(P.xy.el, finite([xy.x_cm]), finite([xy.y_cm])) });
    setText($("xy-caption"), `(start o, end x; final heading ${fmt(xy.final_heading_deg, 3)} deg)`);
  }

  function renderIdent(d) {
    const g = d.ident, c = (n) => css(n);
    P.ident.draw([{ label: "measured left", stroke: c("--c-left") }, { label: "measured right", stroke: c("--c-right") },
      { label: "model left", stroke: c("--c-left"), dash: [5, 3] }, { label: "model right", stroke: c("--c-right"), dash: [5, 3] }],
    [g.t, NUL(g.measured_left), NUL(g.measured_right), NUL(g.model_left), NUL(g.model_right)]);
    setText($("fit"), `fit of G(s) with Km = ${fmt(g.km)}, Tm = ${fmt(g.tm_s)} s at Vm = ${fmt(g.vm_pct)} %: ` +
      `left ${fmt(g.fit_pct.left, 4)} %, right ${fmt(g.fit_pct.right, 4)} % (100 (1 - |y - y_model| / |y - mean y|))` +
      (g.disturbance ? ". SW5 is up: the pushes disturb the test (the handout identifies with SW5 down)." : ""));
  }

  function renderInterval() {
    const d = state.data;
    if (!d) return;
    const spec = state.schema.controls.find((s) => s.name === "kc");
    const bar = $("kcbar");
    const pct = (v) => (sliderPos(spec, v) / 10).toFixed(2) + "%";
    const iv = state.interval && state.interval.key === d.interval_key ? state.interval : null;
    // the bar's marks, rebuilt only when they change (positions through the CSSOM: the
    // page's CSP refuses style attributes in markup)
    const parts = [];
    const add = (cls, left, width, title, id) => parts.push([cls, left, width, title, id]);
    if (iv && iv.feasible) {
      const a = sliderPos(spec, iv.kc_min) / 10, b = sliderPos(spec, iv.kc_max) / 10;
      add("band", a + "%", Math.max(b - a, 0.4) + "%", `feasible ${fmt(iv.kc_min)} < Kc < ${fmt(iv.kc_max)}`);
      if (iv.recommended_kc) add("tick rec", pct(iv.recommended_kc), null, `recommended ${fmt(iv.recommended_kc)}`);
    }
    const lim = d.kc_limits;
    if (lim.saturation) add("tick sat", pct(lim.saturation), null, `model point saturates above ${fmt(lim.saturation)}`);
    if (lim.stability) add("tick stab", pct(lim.stability), null, `model point unstable above ${fmt(lim.stability)}`);
    const kc = d.root_locus.kc;
    const inside = iv && iv.feasible && kc >= iv.kc_min && kc <= iv.kc_max;
    add("tick cur" + (iv ? (inside ? " in" : " out") : ""), pct(kc), null, `current Kc = ${fmt(kc)}`, "kc-current");
    const key = JSON.stringify(parts);
    if (bar._marks !== key) {
      bar._marks = key;
      bar.replaceChildren(...parts.map(([cls, left, width, title, id]) => {
        const el = document.createElement("div");
        el.className = cls; el.style.left = left;
        if (width) el.style.width = width;
        el.title = title;
        if (id) el.id = id;
        return el;
      }));
    }
    setText($("interval-text"), iv ? (iv.feasible
      ? `Feasible Kc over the box Km ${fmt(iv.box.km_min)}-${fmt(iv.box.km_max)}, Tm ${fmt(iv.box.tm_min_s)}-${fmt(iv.box.tm_max_s)} s: ` +
        `${fmt(iv.kc_min)} < Kc < ${fmt(iv.kc_max)} (lower: ${iv.lower.spec}; upper: ${iv.upper.spec} at ${iv.upper.where}); recommended ${fmt(iv.recommended_kc)}.`
      : `No feasible Kc over the box: ${iv.conflict}`) : "Feasible Kc over the box: computing...");
    setText($("kcinfo"), (iv && iv.feasible ? `box: ${fmt(iv.kc_min)}-${fmt(iv.kc_max)}; ` : "") +
      `model point: saturates > ${fmt(lim.saturation)}, unstable > ${fmt(lim.stability)}`);
    // one line: why this Kc can pass on the robot and fail at a corner of the box
    const h = d.headroom, why = $("kc-why");
    if (!h) { why.textContent = "Open loop: the feasible interval and headroom are for the Kc feedback."; why.className = "why"; return; }
    const spot = h.smallest_spec === "ramp error" ? h.ramp_where : h.smallest_spec === "no saturation" ? h.saturation_where : h.stability_where;
    const allPass = d.specs.every((s) => s.linear.ok && s.robot.ok);
    if (h.unstable) { // the library gives no headroom number for a diverging loop
      why.className = "why warn";
      why.textContent = `Kc = ${fmt(kc)} is unstable at ${h.stability_where} of the model box ` +
        `(Kc ${fmt(100 * -h.stability, 3)} % past that point's stability limit): no saturation or ramp headroom exists for a diverging loop.`;
    } else if (h.smallest < 0) {
      why.className = "why warn";
      why.textContent = `Kc = ${fmt(kc)} ${allPass ? "passes on the built-in robot (one model point) but" : ""} fails "${h.smallest_spec}" at ${spot} of the model box ` +
        `(headroom ${fmt(100 * h.smallest, 3)} %): the table judges one robot, the interval must hold for every Km, Tm in the box.`;
    } else {
      why.className = "why ok";
      why.textContent = `Kc = ${fmt(kc)} holds over the whole model box: smallest headroom ${fmt(100 * h.smallest, 3)} % ("${h.smallest_spec}" at ${spot}).`;
    }
  }

  // ---------------------------------------------------------------- designs
  function storeDesign() {
    const d = state.data;
    if (!d) return;
    const n = state.designs.length + 1;
    state.designs.push({ name: `#${n} ${d.mode} Kc ${fmt(d.root_locus.kc)}`, controls: { ...state.controls }, specs: d.specs,
      step: { t: d.step.t, y: d.step.robot_left, lin: d.step.linear }, info: d.step.info, headroom: d.headroom });
    renderDesigns();
  }
  function renderDesigns() {
    const panel = $("panel-designs");
    if (panel.hidden && state.designs.length) P.compare.show();
    panel.hidden = state.designs.length === 0;
    if (panel.hidden) return;
    const ds = state.designs;
    const head = `<tr><th></th>${ds.map((x, i) => `<th>${esc(x.name)} <button type="button" data-load="${i}">load</button></th>`).join("")}</tr>`;
    const keys = ["km", "tm_s", "kc", "ts_s", "thdot_ref_deg_s", "battery_v"];
    const rows = keys.map((k) => `<tr><th>${esc(k)}</th>${ds.map((x) => `<td>${esc(x.controls[k])}</td>`).join("")}</tr>`);
    const specRows = ds[0].specs.map((s, j) => `<tr><th>${esc(s.name)}</th>${ds.map((x) => {
      const r = x.specs[j];
      return `<td><b class="${r.linear.ok ? "pass" : "fail"}">${r.linear.ok ? "PASS" : "FAIL"}</b> / <b class="${r.robot.ok ? "pass" : "fail"}">${r.robot.ok ? "PASS" : "FAIL"}</b></td>`;
    }).join("")}</tr>`);
    const os = `<tr><th>overshoot robot L</th>${ds.map((x) => `<td>${x.info.robot_left.diverged ? "-" : fmt(x.info.robot_left.overshoot_pct, 3) + " %"}</td>`).join("")}</tr>`;
    const hr = `<tr><th>box headroom</th>${ds.map((x) => `<td>${!x.headroom ? "-" : x.headroom.unstable ? "unstable" : fmt(100 * x.headroom.smallest, 3) + " % (" + esc(x.headroom.smallest_spec) + ")"}</td>`).join("")}</tr>`;
    $("designs-table").innerHTML = `<table class="cmp">${head}${rows.join("")}${specRows.join("")}${os}${hr}</table><small>spec cells: linear / robot</small>`;
    const palette = ["#1f6fd1", "#e0731a", "#22945a", "#8d3fc2", "#c62828", "#0f8a8a"];
    // every stored step is on the same Ts grid only if Ts matches: resample onto the first's t
    const t = ds[0].step.t;
    const series = ds.map((x, i) => ({ label: x.name, stroke: palette[i % palette.length] }));
    const data = [t, ...ds.map((x) => t.map((tv) => { // nearest sample of each design's own grid
      const k = Math.min(x.step.t.length - 1, Math.max(0, Math.round((tv - x.step.t[0]) / (x.step.t[1] - x.step.t[0]))));
      return x.step.y[k];
    }))];
    P.compare.draw(series, data);
  }

  // ---------------------------------------------------------------- buttons
  function downloadBlob(name, blob) {
    const url = URL.createObjectURL(blob);
    const a = document.createElement("a");
    a.href = url; a.download = name;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }
  function download(name, text, type) { downloadBlob(name, new Blob([text], { type })); }

  async function withButton(btn, work) {
    btn.disabled = true;
    try { await work(); } catch (e) { showError(e); } finally { btn.disabled = false; }
  }

  function wireButtons() {
    $("undo").addEventListener("click", () => undoRedo(-1));
    $("redo").addEventListener("click", () => undoRedo(1));
    document.addEventListener("keydown", (ev) => {
      if (!(ev.ctrlKey || ev.metaKey)) return;
      const t = ev.target;
      if (t && (t.tagName === "INPUT" && t.type === "text" || t.tagName === "TEXTAREA")) return; // the box's own undo
      const k = ev.key.toLowerCase();
      if (k === "z" && !ev.shiftKey) { ev.preventDefault(); undoRedo(-1); }
      else if ((k === "z" && ev.shiftKey) || k === "y") { ev.preventDefault(); undoRedo(1); }
    });
    $("store").addEventListener("click", storeDesign);
    $("designs-table").addEventListener("click", (ev) => {
      const i = ev.target.dataset && ev.target.dataset.load;
      if (i !== undefined) { setValues(state.designs[+i].controls); schedule(performance.now()); }
    });
    $("save").addEventListener("click", () => withButton($("save"), async () => {
      // in a lab the margin targets are saved with the design
      const r = await api("/api/save", { controls: readControls(), targets: readTargets() });
      download(r.filename, r.toml, "application/toml");
      // in a lab the server also recorded the design in lab.toml: say where, and what
      const lab = r.lab;
      const said = !lab ? `saved ${r.filename}` : lab.saved ?
        `saved into lab ${lab.file}: ${lab.saved} (and downloaded ${r.filename})` :
        `downloaded ${r.filename}; the identification mode has no design to save into lab ${lab.file}`;
      $("status").textContent = said;
      studio.saved = said;
      const note = $("lab-saved");
      note.textContent = said; note.hidden = !lab;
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
      } catch (e) { showError(e); }
    });
    $("family-name").addEventListener("change", () => requestFamily(true));
    $("family-method").addEventListener("change", () => requestFamily());
    $("family-rule").addEventListener("click", () => requestFamily(true));
    $("map-file").addEventListener("change", async (ev) => {
      const file = ev.target.files[0];
      if (!file) return;
      const text = await file.text();
      ev.target.value = "";
      await loadMap(text, file.name);
    });
    $("programs").addEventListener("click", () => withButton($("programs"), async () => {
      const target = $("export-target").value;
      const r = await api("/api/programs", { controls: readControls(), target });
      state.lastExport = r;
      $("export-title").textContent = `Programs for ${target} (what \`ev3drive export --target ${target}\` writes)`;
      const host = $("export-files");
      host.innerHTML = "";
      for (const name of Object.keys(r.files).sort()) {
        const b = document.createElement("button");
        b.type = "button"; b.textContent = name; b.dataset.file = name;
        b.addEventListener("click", () => download(name, r.files[name], "text/plain"));
        host.appendChild(b);
      }
      $("export-text").textContent = r.files["export.json"];
      $("panel-export").hidden = false;
    }));
    $("export").addEventListener("click", () => withButton($("export"), async () => {
      const r = await api("/api/export", readControls());
      const ol = r.open_loop, fb = r.feedback;
      $("export-title").textContent = "Discrete controllers (powers of z^-1, den[0] = 1)";
      const host = $("export-files");
      host.innerHTML = "";
      const b = document.createElement("button");
      b.type = "button"; b.textContent = "ev3drive-controllers.json"; b.dataset.file = b.textContent;
      b.addEventListener("click", () => download(b.textContent, JSON.stringify(r, null, 2), "application/json"));
      host.appendChild(b);
      $("export-text").textContent = [
        `Open-loop controller C_OL(z) (Tustin at Ts = ${r.ts_s} s; Km0 = ${ol.km0}, Tm0 = ${ol.tm0_s}, To = ${ol.to_s}), on the reference:`,
        `  num = [${ol.num_z.join(", ")}]`, `  den = [${ol.den_z.join(", ")}]`, `  ${ol.difference_equation}`,
        "", "Feedback controller C_CL = Kc, on the error:",
        `  num = [${fb.num_z.join(", ")}]  den = [${fb.den_z.join(", ")}]`, `  ${fb.difference_equation}`,
        "", "MATLAB:", r.matlab, "", r.note,
      ].join("\n");
      $("panel-export").hidden = false;
    }));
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
      resizeTimer = setTimeout(() => { for (const k in P) P[k].resize(); if (state.data) renderAll(state.data); }, 100);
    });
  }

  // ---------------------------------------------------------------- start
  // The sticky sidebar and banner sit under the header, whose height grows when it wraps.
  function trackHeader() {
    const h = document.querySelector("header");
    const set = () => document.documentElement.style.setProperty("--header-h", `${Math.ceil(h.getBoundingClientRect().height)}px`);
    set();
    new ResizeObserver(set).observe(h);
  }
  async function start() {
    trackHeader();
    const gm = document.createElement("div");
    gm.id = "general-msg"; gm.className = "msg general"; gm.setAttribute("role", "alert"); gm.hidden = true;
    $("sidebar").prepend(gm);
    try {
      const res = await fetch("/api/schema");
      state.schema = await res.json();
    } catch (e) {
      setOffline(true);
      return;
    }
    buildControls(state.schema);
    makePlots();
    wireButtons();
    // a stopped server shows at once, not only at the next change
    setInterval(async () => {
      if (!studio.offline) return;
      try { await fetch("/api/schema", { cache: "no-store" }); setOffline(false); } catch (e) { /* still down */ }
    }, 3000);
    schedule(performance.now());
  }
  document.addEventListener("DOMContentLoaded", start);
})();
