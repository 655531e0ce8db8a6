// The live panel: the design shown runs on the brick while Kc is changed, its angles, command
// and loop times streamed back (decimated for the display). Its own panel and its own API
// (/api/live/*); it reads the page's controls through window.studio.readControls.
(() => {
  "use strict";
  const live = window.studioLive = { status: "idle", rows: 0, acks: [], error: null, polls: 0, range: null };
  const MAX_POINTS = 3000;
  const el = (tag, attrs = {}, text = "") => {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text) e.textContent = text;
    return e;
  };
  const field = (id, label, value, title) => {
    const l = el("label", { class: "field", title }, label + " ");
    const i = el("input", { type: "text", id, value, spellcheck: "false", "aria-label": label });
    l.append(i);
    return l;
  };

  function build() {
    // a panel over the page, opened from a corner button: it adds nothing to the page's
    // layout (the views keep their place and the page its height)
    const p = el("div", { class: "panel", id: "panel-live", role: "dialog", "aria-label": "Live tuning on the brick" });
    const open = el("button", { type: "button", id: "live-open", title: "Run the design on the brick and tune Kc while it runs" }, "Live on the brick");
    const close = el("button", { type: "button", id: "live-close", title: "Hide the panel (a run goes on)" }, "hide");
    const head = el("h3", {}, "Live tuning on the brick ");
    head.append(close);
    p.append(head);
    const link = el("div", { class: "live-row" });
    link.append(field("live-host", "host", "robot@ev3dev.local", "[USER@]HOST of the brick (ev3dev, SSH)"),
      field("live-port", "port", "22", "SSH port"),
      field("live-identity", "key", "", "Private key file (empty: your SSH agent and configuration)"),
      field("live-known-hosts", "known_hosts", "", "The known_hosts file (empty: ~/.ssh/known_hosts)"),
      field("live-accept", "host key", "", "Trust an unknown host key with this SHA256 fingerprint"),
      field("live-duration", "run s", "10", "Length of the run, s"),
      field("live-timeout", "link timeout s", "0.5", "The brick stops the motors after this long without the studio"),
      field("live-delay", "countdown s", "3", "Countdown on the brick before the motors move"));
    const ctl = el("div", { class: "live-row" });
    const start = el("button", { type: "button", id: "live-start", title: "Run the design shown on the brick" }, "Run on the brick");
    const stop = el("button", { type: "button", id: "live-stop", class: "stop", title: "Stop the motors now" }, "STOP");
    const kc = field("live-kc", "Kc", "", "The gain to send (%/deg)");
    const over = el("label", { class: "field", title: "Send a Kc outside the certified range" });
    over.append(el("input", { type: "checkbox", id: "live-override" }), document.createTextNode(" override"));
    const send = el("button", { type: "button", id: "live-send", title: "Send Kc: the brick applies it at its next sample" }, "Send Kc");
    const sendFam = el("button", { type: "button", id: "live-send-family", title: "Send the page's controller family design (its parameters): the brick applies it at its next sample; without override only a design certified over the page's model box" }, "Send family");
    ctl.append(start, stop, kc, over, send, sendFam);
    p.append(link, ctl, el("p", { class: "caption", id: "live-range" }, "certified Kc range: start a run"),
      el("p", { class: "readout", id: "live-status", role: "status" }, "not running"),
      el("div", { class: "msg", id: "live-msg", role: "alert" }),
      el("div", { class: "plot", id: "live-plot" }),
      el("p", { class: "readout", id: "live-timing" }), el("ul", { class: "why", id: "live-acks" }));
    p.hidden = true;
    document.body.append(p, open);
    document.getElementById("live-msg").hidden = true;
    open.addEventListener("click", () => { p.hidden = !p.hidden; if (!p.hidden) draw(); });
    close.addEventListener("click", () => { p.hidden = true; });
    start.addEventListener("click", () => act(startRun));
    stop.addEventListener("click", () => act(() => post("stop", {})));
    send.addEventListener("click", () => act(sendKc));
    sendFam.addEventListener("click", () => act(sendFamily));
    return p;
  }

  async function post(name, body) {
    const res = await fetch("/api/live/" + name, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    let data;
    try { data = await res.json(); } catch (e) { data = { error: `${res.status} ${res.statusText}` }; }
    if (!res.ok) throw new Error(data.error || `request failed (${res.status})`);
    return data;
  }

  function message(text) {
    const m = document.getElementById("live-msg");
    m.textContent = text || "";
    m.hidden = !text;
    live.error = text || null;
  }

  async function act(work) {
    message("");
    try { await work(); } catch (e) { message(e.message); }
  }

  const value = (id) => document.getElementById(id).value.trim();
  const num = (id) => Number(value(id));
  let data = null, next = 0, every = 1, ts = 0.005, timer = null, plot = null;

  async function startRun() {
    if (!window.studio || !window.studio.readControls) throw new Error("the page has not loaded its controls yet");
    const body = { host: value("live-host"), port: num("live-port"), controls: window.studio.readControls(),
      duration_s: num("live-duration"), timeout_s: num("live-timeout"), start_delay_s: num("live-delay") };
    for (const [k, id] of [["identity", "live-identity"], ["known_hosts", "live-known-hosts"], ["accept_host_key", "live-accept"]]) {
      if (value(id)) body[k] = value(id);
    }
    const r = await post("start", body);
    live.range = r.kc_range;
    ts = r.ts_s;
    every = Math.max(1, Math.round(0.02 / ts)); // about 50 points a second on the plot
    next = 0;
    data = [[], [], [], [], []];
    live.acks = [];
    document.getElementById("live-acks").textContent = "";
    document.getElementById("live-kc").value = String(r.kc);
    document.getElementById("live-range").textContent =
      `certified Kc range: ${r.kc_range[0].toPrecision(4)} to ${r.kc_range[1].toPrecision(4)} %/deg (outside: override)`;
    live.status = "starting";
    if (timer) clearTimeout(timer);
    poll();
  }

  async function sendKc() {
    const r = await post("set", { kc: num("live-kc"), override: document.getElementById("live-override").checked });
    live.sent = r.seq;
  }

  // the page's family control as /api/family has it: the family, its method and the
  // parameters of the design shown (the server certifies it over the run's model box)
  async function sendFamily() {
    const name = document.getElementById("family-name").value;
    const f = window.studio && window.studio.family;
    if (!name || !f) throw new Error("no controller family on the page: choose one first");
    const family = { name, method: document.getElementById("family-method").value, params: f.parameters };
    const r = await post("set", { family, override: document.getElementById("live-override").checked });
    live.sent = r.seq; live.family = r;
  }

  function draw() {
    const host = document.getElementById("live-plot");
    if (!window.uPlot || !host || !data) return;
    const w = Math.max(300, Math.min(600, host.clientWidth || 600));
    if (!plot) {
      plot = new window.uPlot({ width: w, height: 220, scales: { x: { time: false } },
        series: [{ label: "t s" }, { label: "ref deg", stroke: "#888" }, { label: "left deg", stroke: "#1f77b4" },
          { label: "right deg", stroke: "#2ca02c" }, { label: "command %", stroke: "#d62728", scale: "pct" }],
        axes: [{}, { label: "deg" }, { side: 1, scale: "pct", label: "%", grid: { show: false } }] }, data, host);
    } else plot.setData(data);
  }

  async function poll() {
    let r;
    try {
      r = await post("poll", { since: next, every });
    } catch (e) { message(e.message); timer = setTimeout(poll, 500); return; }
    live.polls += 1;
    const c = r.columns, at = (n) => c.indexOf(n);
    if (c.length) {
      for (const row of r.rows) {
        data[0].push(row[at("sample")] * ts); data[1].push(row[at("ref_left_deg")]);
        data[2].push(row[at("angle_left_deg")]); data[3].push(row[at("angle_right_deg")]);
        data[4].push(row[at("command_left_pct")]);
      }
      if (data[0].length > MAX_POINTS) data = data.map((s) => s.slice(-MAX_POINTS));
      // the next decimated row: a multiple of `every` past the last one asked for
      next = Math.ceil(r.next / every) * every;
    }
    const st = r.state;
    live.rows = st.rows; live.status = st.status; live.end = st.end; live.acks = st.acks;
    const acks = document.getElementById("live-acks");
    acks.textContent = "";
    for (const a of st.acks) acks.append(el("li", {}, `${a.applied ? "applied" : "refused"}: ${a.text} (sent after row ${a.after})`));
    const t = r.timing;
    document.getElementById("live-timing").textContent = t.max_period_s === null ? "" :
      `loop times over ${t.rows} samples: mean ${(t.mean_period_s * 1e3).toFixed(2)} ms, longest ${(t.max_period_s * 1e3).toFixed(2)} ms, ${t.skipped} skipped`;
    document.getElementById("live-status").textContent = st.status === "running" ? `running: ${st.rows} samples` :
      `${st.status}${st.end ? ": " + st.end : ""}${st.failure ? " (" + st.failure + ")" : ""}`;
    draw();
    if (st.status === "running" || st.status === "starting") timer = setTimeout(poll, 200);
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", build);
  else build();
})();
