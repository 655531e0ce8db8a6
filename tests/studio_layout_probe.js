// The studio's layout as measured by tests/test_studio_e2e.py (evaluated in the page).
() => {
  const out = { scrollWidth: document.documentElement.scrollWidth, innerWidth: window.innerWidth,
    cut: [], wide: [], overlaps: [], selects: [] };
  const name = (e) => e.id ? "#" + e.id : (e.tagName.toLowerCase() + (e.className && typeof e.className === "string" ? "." + e.className.trim().split(/\s+/).join(".") : "")) +
    (e.closest("[id]") ? " in #" + e.closest("[id]").id : "");
  const visible = (e) => { const r = e.getBoundingClientRect(); return r.width > 0 && r.height > 0 && getComputedStyle(e).visibility !== "hidden"; };
  // text cut by its box: an element that clips (overflow hidden / ellipsis) narrower than its content
  for (const e of document.querySelectorAll("body *")) {
    if (!visible(e) || e.closest(".uplot .u-wrap") || e.tagName === "PRE" || e.tagName === "CANVAS") continue;
    const st = getComputedStyle(e);
    if (st.overflowX !== "visible" && e.scrollWidth > e.clientWidth + 1 && e.textContent.trim()) out.cut.push([name(e), e.scrollWidth, e.clientWidth, e.textContent.trim().slice(0, 40)]);
  }
  // nothing wider than its panel or group
  for (const e of document.querySelectorAll(".panel, .group, #views, #sidebar, header, main")) {
    if (!visible(e)) continue;
    if (e.scrollWidth > e.clientWidth + 1) out.wide.push([name(e), e.scrollWidth, e.clientWidth]);
  }
  // a select shows its chosen option whole
  const g = document.createElement("canvas").getContext("2d");
  for (const s of document.querySelectorAll("select")) {
    if (!visible(s)) continue;
    const st = getComputedStyle(s); g.font = `${st.fontSize} ${st.fontFamily}`;
    const txt = s.options[s.selectedIndex] ? s.options[s.selectedIndex].text : "";
    const room = s.clientWidth - parseFloat(st.paddingLeft) - parseFloat(st.paddingRight) - 18;
    if (g.measureText(txt).width > room) out.selects.push([name(s), txt, Math.round(g.measureText(txt).width), Math.round(room)]);
  }
  // a block of text occupies its text, not its padding (a title leaves room for the buttons)
  const TEXT = new Set(["H3", "P"]);
  const union = (rs) => ({ left: Math.min(...rs.map((r) => r.left)), right: Math.max(...rs.map((r) => r.right)),
    top: Math.min(...rs.map((r) => r.top)), bottom: Math.max(...rs.map((r) => r.bottom)) });
  const box = (e) => {
    // a button bar occupies its buttons (it is a full-width row, empty but for them)
    if (e.classList.contains("plotbar")) return union([...e.children].map((b) => b.getBoundingClientRect()));
    if (!TEXT.has(e.tagName) && !e.classList.contains("maptitle")) return e.getBoundingClientRect();
    const rg = document.createRange(); rg.selectNodeContents(e);
    const rs = [...rg.getClientRects()];
    if (!rs.length) return e.getBoundingClientRect();
    return union(rs);
  };
  // nothing drawn over anything else inside a panel
  const SEL = "h3, p, .plotbar, .u-legend, .u-wrap, table, .identbar, .familybar, #family-params, .maptitle, .colorbar, .readout, .msg, .kcbar, .kcinfo";
  for (const p of document.querySelectorAll(".panel")) {
    if (!visible(p)) continue;
    const els = [...p.querySelectorAll(SEL)].filter(visible);
    for (let i = 0; i < els.length; i++) for (let j = i + 1; j < els.length; j++) {
      const a = els[i], b = els[j];
      if (a.contains(b) || b.contains(a)) continue;
      const ra = box(a), rb = box(b);
      const w = Math.min(ra.right, rb.right) - Math.max(ra.left, rb.left), h = Math.min(ra.bottom, rb.bottom) - Math.max(ra.top, rb.top);
      if (w > 1 && h > 1) out.overlaps.push([name(a), name(b), Math.round(w), Math.round(h)]);
    }
  }
  return out;
}
