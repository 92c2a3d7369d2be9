// pvfc report: time plots, the image plane and the animated scene of one or more runs.
// Written for pvfc (no library); the data is the JSON in the element #pvfc-data, made by
// crates/pvfc/src/report/html.rs. Canvas 2-D only, so the page works offline in any browser.
"use strict";
(function () {
  const RUNS = JSON.parse(document.getElementById("pvfc-data").textContent);
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
  const RUN_DASH = [[], [8, 4], [2, 3], [10, 3, 2, 3]];
  const RUN_COLOR = ["#1f4e9c", "#c0392b", "#1e8449", "#8e44ad"];
  const MARKS = {
    fallback: { color: "#d62728", name: "fallback (CLF law)" },
    deadline: { color: "#ff7f0e", name: "deadline miss" },
    vision: { color: "#9467bd", name: "vision failure" },
    frame: { color: "#8c564b", name: "frame event" },
    occlusion: { color: "rgba(148,103,189,0.16)", name: "occlusion" },
    motion: { color: "rgba(44,160,44,0.10)", name: "target moving" },
    lost: { color: "#000000", name: "target lost" },
    diverged: { color: "#000000", name: "diverged" },
  };
  const AXIS_NAMES = ["x", "y", "z"];

  // ---------- state shared by every view ----------
  const tMax = Math.max(...RUNS.map((r) => last(r.columns.t)));
  const state = { t: 0, v0: 0, v1: tMax > 0 ? tMax : 1, playing: false, speed: 1, hover: null };
  const plots = [];

  function last(a) { return a && a.length ? a[a.length - 1] : 0; }
  function range(n) { return Array.from({ length: n }, (_, i) => i); }
  function el(tag, attrs, parent) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "text") e.textContent = v; else e.setAttribute(k, v);
    }
    if (parent) parent.appendChild(e);
    return e;
  }
  // Index of the last element of the sorted array a that is <= x (0 if none).
  function indexAt(a, x) {
    let lo = 0, hi = a.length - 1;
    if (hi < 0 || x <= a[0]) return 0;
    if (x >= a[hi]) return hi;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (a[mid] <= x) lo = mid; else hi = mid;
    }
    return lo;
  }
  function fmt(x) {
    if (x === null || x === undefined || !isFinite(x)) return "–";
    const a = Math.abs(x);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return x.toExponential(3);
    return x.toPrecision(4).replace(/(\.\d*?)0+$/, "$1").replace(/\.$/, "");
  }
  function setupCanvas(c, w, h) {
    const dpr = window.devicePixelRatio || 1;
    c.width = Math.round(w * dpr);
    c.height = Math.round(h * dpr);
    c.style.width = w + "px";
    c.style.height = h + "px";
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return ctx;
  }
  function niceTicks(lo, hi, count) {
    const span = hi - lo;
    if (!(span > 0)) return [lo];
    const raw = span / count;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return out;
  }

  // ---------- header: runs, notes, summary ----------
  function dashSwatch(parent, color, dash) {
    const holder = document.createElement("span");
    holder.innerHTML = '<svg width="36" height="10"><line x1="1" y1="5" x2="35" y2="5" stroke="' + color +
      '" stroke-width="2.5"' + (dash.length ? ' stroke-dasharray="' + dash.join(" ") + '"' : "") + "></line></svg>";
    parent.appendChild(holder.firstChild);
  }
  function buildHeader() {
    const legend = document.getElementById("runs-legend");
    RUNS.forEach((r, k) => {
      const s = el("span", {}, legend);
      dashSwatch(s, RUN_COLOR[k % RUN_COLOR.length], RUN_DASH[k % RUN_DASH.length]);
      s.appendChild(document.createTextNode(r.label + " — " + r.dir));
    });
    const notes = document.getElementById("notes");
    for (const r of RUNS) if (r.note && !r.note.startsWith("scenario from")) el("p", { text: r.label + ": " + r.note }, notes);
    const keys = [];
    for (const r of RUNS) for (const [k] of r.table) if (!keys.includes(k)) keys.push(k);
    const table = el("table", { class: "summary" }, document.getElementById("summary"));
    const head = el("tr", {}, el("thead", {}, table));
    el("th", { text: "" }, head);
    RUNS.forEach((r, k) => {
      const th = el("th", {}, head);
      dashSwatch(th, RUN_COLOR[k % RUN_COLOR.length], RUN_DASH[k % RUN_DASH.length]);
      th.appendChild(document.createTextNode(r.label));
    });
    const body = el("tbody", {}, table);
    for (const key of keys) {
      const tr = el("tr", {}, body);
      el("th", { text: key }, tr);
      for (const r of RUNS) {
        const row = r.table.find(([k]) => k === key);
        el("td", { text: row ? row[1] : "–" }, tr);
      }
    }
  }

  // ---------- time plots ----------
  function joints(r, prefix) { return range(r.joints).map((i) => prefix + (i + 1)); }
  function limitLines(kind) {
    return (r) => {
      const out = [];
      (r.limits || []).forEach((l, i) => {
        if (!l) return;
        const color = COLORS[i % COLORS.length];
        if (kind === "position") {
          if (l.lower !== undefined) out.push({ y: l.lower, color, label: "q" + (i + 1) + " lower limit" });
          if (l.upper !== undefined) out.push({ y: l.upper, color, label: "q" + (i + 1) + " upper limit" });
        } else if (l[kind] !== undefined) {
          const sym = kind === "velocity" ? "q̇" : "τ";
          out.push({ y: l[kind], color, label: sym + (i + 1) + " limit" });
          out.push({ y: -l[kind], color, label: "−" + sym + (i + 1) + " limit" });
        }
      });
      return out;
    };
  }
  const PANELS = [
    { title: "Joint angles q", unit: "rad", cols: (r) => joints(r, "q"), lines: limitLines("position") },
    { title: "Joint velocities q̇", unit: "rad/s", cols: (r) => joints(r, "dq"), lines: limitLines("velocity") },
    { title: "Commanded joint torques τ (the plant clips at τ̄)", unit: "N·m", cols: (r) => joints(r, "tau"), lines: limitLines("effort") },
    { title: "Actual control error e(g_d⁻¹ g_ho): position part", unit: "m", cols: () => ["er_px", "er_py", "er_pz"] },
    { title: "Actual control error e(g_d⁻¹ g_ho): rotation part", unit: "rad", cols: () => ["er_rx", "er_ry", "er_rz"] },
    { title: "Estimated control error e_c (used by the controller): position", unit: "m", cols: () => ["ec_px", "ec_py", "ec_pz"] },
    { title: "Estimated control error e_c: rotation", unit: "rad", cols: () => ["ec_rx", "ec_ry", "ec_rz"] },
    { title: "Estimation error e_e (from the image): position", unit: "m", cols: () => ["ee_px", "ee_py", "ee_pz"] },
    { title: "Estimation error e_e: rotation", unit: "rad", cols: () => ["ee_rx", "ee_ry", "ee_rz"] },
    { title: "Hand p_wh and target p_wo positions", unit: "m", cols: () => ["pwh_x", "pwh_y", "pwh_z", "pwo_x", "pwo_y", "pwo_z"] },
    { title: "Energy V(x), eq. (19)", unit: "J, m², rad² (weighted sum)", cols: () => ["energy"], log: true },
    { title: "Stage cost l(x, u), eq. (23)", unit: "weighted sum of squares", cols: () => ["stage_cost"], log: true },
    { title: "‖x‖ of the true error state", unit: "rad/s, m, rad (mixed)", cols: () => ["state_norm"], log: true },
    { title: "Solver residual ‖F‖ at the last update", unit: "–", cols: () => ["residual"], log: true },
    { title: "Solver update time (wall clock) against the control period", unit: "µs", cols: () => ["update_us"], log: true,
      lines: (r) => (r.period_us ? [{ y: r.period_us, color: "#ff7f0e", label: "control period" }] : []) },
  ];
  function componentLabel(col) {
    const m = /^(er|ec|ee)_(p|r)([xyz])$/.exec(col);
    if (m) return (m[2] === "p" ? "p_" : "r_") + m[3];
    const p = /^(pwh|pwo)_([xyz])$/.exec(col);
    if (p) return (p[1] === "pwh" ? "hand " : "target ") + p[2];
    return col;
  }

  class Plot {
    constructor(spec, parent) {
      this.spec = spec;
      this.log = !!spec.log;
      this.series = [];
      this.lines = [];
      const comps = [];
      const zero = {}, empty = {};
      RUNS.forEach((r, k) => {
        for (const col of spec.cols(r)) {
          const y = r.columns[col];
          if (!comps.includes(col)) { comps.push(col); zero[col] = true; empty[col] = true; }
          if (!y) continue;
          let finite = false, nonzero = false;
          for (const v of y) { if (v !== null && isFinite(v)) { finite = true; if (v !== 0) { nonzero = true; break; } } }
          if (finite) empty[col] = false;
          if (nonzero) zero[col] = false;
          this.series.push({ col, run: k, t: r.columns.t, y, color: null, finite });
        }
        for (const l of (spec.lines ? spec.lines(r) : [])) this.lines.push(Object.assign({ run: k }, l));
      });
      const zeroCols = comps.filter((c) => zero[c] && !empty[c]);
      const emptyCols = comps.filter((c) => empty[c]);
      const shown = comps.filter((c) => !zero[c] && !empty[c]);
      this.series = this.series.filter((s) => shown.includes(s.col) && s.finite);
      this.visible = {};
      shown.forEach((c, i) => { this.visible[c] = true; this.colorOf = this.colorOf || {}; this.colorOf[c] = COLORS[i % COLORS.length]; });
      for (const s of this.series) s.color = this.colorOf[s.col];

      const div = el("div", { class: "panel" }, parent);
      el("h3", { text: spec.title + " [" + spec.unit + "]" }, div);
      const notes = [];
      if (zeroCols.length) notes.push("identically zero, not drawn: " + zeroCols.map(componentLabel).join(", "));
      if (emptyCols.length) notes.push("not recorded: " + emptyCols.map(componentLabel).join(", "));
      if (this.lines.length) notes.push("thin dashed lines: limits");
      const note = el("p", { class: "note", text: notes.join("; ") }, div);
      if (!notes.length) note.style.display = "none";
      const legend = el("div", { class: "legend" }, div);
      for (const c of shown) {
        const b = el("button", { type: "button" }, legend);
        const sw = el("i", {}, b);
        sw.style.background = this.colorOf[c];
        b.appendChild(document.createTextNode(componentLabel(c)));
        b.addEventListener("click", () => {
          this.visible[c] = !this.visible[c];
          b.classList.toggle("off", !this.visible[c]);
          this.draw();
        });
      }
      if (spec.log !== undefined) {
        const lb = el("label", {}, legend);
        const cb = el("input", { type: "checkbox" }, lb);
        cb.checked = this.log;
        lb.appendChild(document.createTextNode(" log scale"));
        cb.addEventListener("change", () => { this.log = cb.checked; this.draw(); });
      }
      const stack = el("div", { class: "stack" }, div);
      this.base = el("canvas", { class: "base" }, stack);
      this.overlay = el("canvas", { class: "overlay" }, stack);
      this.w = 720; this.h = 250;
      this.m = { l: 72, r: 14, t: 10, b: 40 };
      this.ctx = setupCanvas(this.base, this.w, this.h);
      this.octx = setupCanvas(this.overlay, this.w, this.h);
      this.drag = null;
      this.empty = shown.length === 0;
      this.attach();
    }
    xOf(t) { return this.m.l + (t - state.v0) / (state.v1 - state.v0) * (this.w - this.m.l - this.m.r); }
    tOf(x) { return state.v0 + (x - this.m.l) / (this.w - this.m.l - this.m.r) * (state.v1 - state.v0); }
    yOf(v) {
      const [lo, hi] = this.yr;
      const f = this.log ? (Math.log10(v) - lo) / (hi - lo) : (v - lo) / (hi - lo);
      return this.h - this.m.b - f * (this.h - this.m.t - this.m.b);
    }
    yValue(py) {
      const [lo, hi] = this.yr;
      const f = (this.h - this.m.b - py) / (this.h - this.m.t - this.m.b);
      const v = lo + f * (hi - lo);
      return this.log ? Math.pow(10, v) : v;
    }
    computeY() {
      let lo = Infinity, hi = -Infinity;
      const take = (v) => {
        if (v === null || !isFinite(v)) return;
        if (this.log) { if (v <= 0) return; v = Math.log10(v); }
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      };
      for (const s of this.series) {
        if (!this.visible[s.col]) continue;
        const a = Math.max(0, indexAt(s.t, state.v0) - 1), b = Math.min(s.t.length - 1, indexAt(s.t, state.v1) + 1);
        for (let i = a; i <= b; i++) take(s.y[i]);
      }
      if (!isFinite(lo)) { lo = -1; hi = 1; }
      // A limit widens the axis only when it is near the data (far limits would flatten it).
      const span = Math.max(hi - lo, 1e-12);
      for (const l of this.lines) {
        const v = this.log ? (l.y > 0 ? Math.log10(l.y) : NaN) : l.y;
        if (isFinite(v) && v > lo - span && v < hi + span) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      }
      if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) { const d = this.log ? 0.5 : Math.max(Math.abs(hi) * 0.1, 1e-9); lo -= d; hi += d; }
      const pad = (hi - lo) * 0.05;
      this.yr = [lo - pad, hi + pad];
    }
    draw() {
      const ctx = this.ctx, m = this.m, w = this.w, h = this.h;
      ctx.clearRect(0, 0, w, h);
      this.computeY();
      ctx.font = "11px system-ui, sans-serif";
      ctx.fillStyle = "#333";
      ctx.strokeStyle = "#e6e6e6";
      ctx.lineWidth = 1;
      // Grid and ticks.
      const xt = niceTicks(state.v0, state.v1, 8);
      ctx.textAlign = "center";
      ctx.textBaseline = "top";
      for (const t of xt) {
        const x = this.xOf(t);
        ctx.beginPath(); ctx.moveTo(x, m.t); ctx.lineTo(x, h - m.b); ctx.stroke();
        ctx.fillText(fmt(t), x, h - m.b + 4);
      }
      ctx.fillText("t [s]", (m.l + w - m.r) / 2, h - 16);
      ctx.textAlign = "right";
      ctx.textBaseline = "middle";
      let yt;
      if (this.log) {
        yt = [];
        for (let e = Math.ceil(this.yr[0]); e <= Math.floor(this.yr[1]); e++) yt.push(Math.pow(10, e));
        if (yt.length > 8) yt = yt.filter((_, i) => i % Math.ceil(yt.length / 8) === 0);
        if (yt.length < 2) yt = niceTicks(Math.pow(10, this.yr[0]), Math.pow(10, this.yr[1]), 4).filter((v) => v > 0);
      } else {
        yt = niceTicks(this.yr[0], this.yr[1], 6);
      }
      for (const v of yt) {
        const y = this.yOf(v);
        if (y < m.t - 1 || y > h - m.b + 1) continue;
        ctx.beginPath(); ctx.moveTo(m.l, y); ctx.lineTo(w - m.r, y); ctx.stroke();
        ctx.fillText(this.log ? v.toExponential(0) : fmt(v), m.l - 5, y);
      }
      ctx.save();
      ctx.translate(14, (m.t + h - m.b) / 2);
      ctx.rotate(-Math.PI / 2);
      ctx.textAlign = "center";
      ctx.fillText("[" + this.spec.unit + "]", 0, 0);
      ctx.restore();
      ctx.strokeStyle = "#888";
      ctx.strokeRect(m.l, m.t, w - m.l - m.r, h - m.t - m.b);
      // Everything inside the axes is clipped to them.
      ctx.save();
      ctx.beginPath();
      ctx.rect(m.l, m.t, w - m.l - m.r, h - m.t - m.b);
      ctx.clip();
      this.drawMarks(ctx);
      for (const l of this.lines) {
        const y = this.yOf(l.y);
        ctx.strokeStyle = l.color;
        ctx.lineWidth = 1;
        ctx.setLineDash([4, 4]);
        ctx.beginPath(); ctx.moveTo(m.l, y); ctx.lineTo(w - m.r, y); ctx.stroke();
      }
      for (const s of this.series) {
        if (!this.visible[s.col]) continue;
        ctx.strokeStyle = s.color;
        ctx.lineWidth = 1.6;
        ctx.setLineDash(RUN_DASH[s.run % RUN_DASH.length]);
        ctx.beginPath();
        const a = Math.max(0, indexAt(s.t, state.v0) - 1), b = Math.min(s.t.length - 1, indexAt(s.t, state.v1) + 1);
        let pen = false;
        for (let i = a; i <= b; i++) {
          const v = s.y[i];
          if (v === null || !isFinite(v) || (this.log && v <= 0)) { pen = false; continue; }
          const x = this.xOf(s.t[i]), y = this.yOf(v);
          if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
          pen = true;
        }
        ctx.stroke();
      }
      ctx.setLineDash([]);
      ctx.restore();
      if (this.empty) {
        ctx.textAlign = "center";
        ctx.fillStyle = "#999";
        ctx.fillText("nothing to draw (see the note above)", (m.l + w) / 2, h / 2);
      }
      this.drawOverlay();
    }
    drawMarks(ctx) {
      const m = this.m;
      RUNS.forEach((r) => {
        for (const mk of r.marks) {
          const style = MARKS[mk.kind] || MARKS.frame;
          if (mk.until !== undefined) {
            if (mk.until < state.v0 || mk.t > state.v1) continue;
            ctx.fillStyle = style.color;
            const x0 = this.xOf(mk.t), x1 = this.xOf(mk.until);
            ctx.fillRect(x0, m.t, Math.max(1, x1 - x0), this.h - m.t - m.b);
          } else {
            if (mk.t < state.v0 || mk.t > state.v1) continue;
            const x = this.xOf(mk.t);
            ctx.strokeStyle = style.color;
            ctx.fillStyle = style.color;
            if (mk.kind === "deadline") {
              // Frequent and harmless in a deterministic run: a tick on the top edge only.
              ctx.beginPath(); ctx.moveTo(x - 3, m.t); ctx.lineTo(x + 3, m.t); ctx.lineTo(x, m.t + 7); ctx.closePath(); ctx.fill();
              continue;
            }
            ctx.lineWidth = 1;
            ctx.setLineDash([2, 2]);
            ctx.beginPath(); ctx.moveTo(x, m.t); ctx.lineTo(x, this.h - m.b); ctx.stroke();
            ctx.setLineDash([]);
          }
        }
      });
    }
    drawOverlay() {
      const ctx = this.octx, m = this.m, w = this.w, h = this.h;
      ctx.clearRect(0, 0, w, h);
      // The animation's time.
      if (state.t >= state.v0 && state.t <= state.v1) {
        const x = this.xOf(state.t);
        ctx.strokeStyle = "rgba(220,0,0,0.8)";
        ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.moveTo(x, m.t); ctx.lineTo(x, h - m.b); ctx.stroke();
      }
      if (this.drag && this.drag.mode === "zoom") {
        ctx.fillStyle = "rgba(31,119,180,0.15)";
        const x0 = Math.min(this.drag.x0, this.drag.x), x1 = Math.max(this.drag.x0, this.drag.x);
        ctx.fillRect(x0, m.t, x1 - x0, h - m.t - m.b);
      }
      if (!state.hover) return;
      const th = state.hover.t;
      if (th < state.v0 || th > state.v1) return;
      const x = this.xOf(th);
      ctx.strokeStyle = "rgba(0,0,0,0.35)";
      ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(x, m.t); ctx.lineTo(x, h - m.b); ctx.stroke();
      if (state.hover.plot !== this) return;
      const lines = ["t = " + fmt(th) + " s"];
      for (const s of this.series) {
        if (!this.visible[s.col]) continue;
        const i = indexAt(s.t, th);
        const v = s.y[i];
        if (v !== null && isFinite(v)) {
          ctx.fillStyle = s.color;
          ctx.beginPath(); ctx.arc(this.xOf(s.t[i]), this.yOf(this.log ? Math.max(v, 1e-300) : v), 3, 0, 2 * Math.PI); ctx.fill();
        }
        const who = RUNS.length > 1 ? " (" + RUNS[s.run].label + ")" : "";
        lines.push(componentLabel(s.col) + who + " = " + fmt(v) + " " + this.spec.unit);
      }
      const tol = 3 * (state.v1 - state.v0) / (w - m.l - m.r);
      RUNS.forEach((r) => {
        for (const mk of r.marks) {
          const hit = mk.until !== undefined ? th >= mk.t && th <= mk.until : Math.abs(mk.t - th) <= tol;
          if (hit && lines.length < 14) lines.push("● " + mk.text);
        }
      });
      ctx.font = "11px system-ui, sans-serif";
      const bw = Math.max(...lines.map((l) => ctx.measureText(l).width)) + 12, bh = 15 * lines.length + 8;
      let bx = x + 12;
      if (bx + bw > w - m.r) bx = x - 12 - bw;
      const by = m.t + 4;
      ctx.fillStyle = "rgba(255,255,255,0.92)";
      ctx.strokeStyle = "#999";
      ctx.fillRect(bx, by, bw, bh);
      ctx.strokeRect(bx, by, bw, bh);
      ctx.fillStyle = "#222";
      ctx.textAlign = "left";
      ctx.textBaseline = "top";
      lines.forEach((l, i) => ctx.fillText(l, bx + 6, by + 4 + 15 * i));
    }
    attach() {
      const c = this.overlay;
      const pos = (e) => { const b = c.getBoundingClientRect(); return { x: e.clientX - b.left, y: e.clientY - b.top }; };
      c.addEventListener("contextmenu", (e) => e.preventDefault());
      c.addEventListener("mousedown", (e) => {
        const p = pos(e);
        const mode = e.shiftKey || e.button === 2 ? "pan" : "zoom";
        this.drag = { mode, x0: p.x, x: p.x, v0: state.v0, v1: state.v1 };
        e.preventDefault();
      });
      window.addEventListener("mousemove", (e) => {
        if (!this.drag) return;
        const p = pos(e);
        this.drag.x = p.x;
        if (this.drag.mode === "pan") {
          const dt = (p.x - this.drag.x0) / (this.w - this.m.l - this.m.r) * (this.drag.v1 - this.drag.v0);
          setView(this.drag.v0 - dt, this.drag.v1 - dt);
        } else {
          this.drawOverlay();
        }
      });
      window.addEventListener("mouseup", () => {
        const d = this.drag;
        if (!d) return;
        this.drag = null;
        if (d.mode === "zoom") {
          if (Math.abs(d.x - d.x0) > 4) {
            const a = this.tOf(Math.min(d.x, d.x0)), b = this.tOf(Math.max(d.x, d.x0));
            setView(a, b);
          } else {
            setTime(this.tOf(d.x0));
          }
        }
        this.drawOverlay();
      });
      c.addEventListener("mousemove", (e) => {
        state.hover = { plot: this, t: this.tOf(pos(e).x) };
        for (const p of plots) p.drawOverlay();
      });
      c.addEventListener("mouseleave", () => {
        state.hover = null;
        for (const p of plots) p.drawOverlay();
      });
      c.addEventListener("wheel", (e) => {
        e.preventDefault();
        const t = this.tOf(pos(e).x);
        const f = e.deltaY > 0 ? 1.25 : 0.8;
        setView(t - (t - state.v0) * f, t + (state.v1 - t) * f);
      }, { passive: false });
      c.addEventListener("dblclick", () => setView(0, tMax));
    }
  }

  function setView(a, b) {
    const span = Math.min(Math.max(b - a, tMax * 1e-5, 1e-9), tMax > 0 ? tMax : 1);
    if (a < 0) a = 0;
    if (a + span > tMax) a = Math.max(0, tMax - span);
    state.v0 = a;
    state.v1 = a + span;
    for (const p of plots) p.draw();
  }

  function buildPlots() {
    const parent = document.getElementById("plots");
    const kinds = {};
    for (const r of RUNS) for (const mk of r.marks) kinds[mk.kind] = (kinds[mk.kind] || 0) + 1;
    const ml = el("p", { class: "help" }, parent.parentNode.insertBefore(el("div"), parent));
    const ks = Object.keys(kinds);
    ml.textContent = ks.length
      ? "Marks: " + ks.map((k) => (MARKS[k] || MARKS.frame).name + " (" + kinds[k] + ")").join(", ") +
        ". Lines are instants, shaded bands intervals; hover a mark for its text. Runs: solid, dashed, dotted, in the order of the legend above."
      : "No events were recorded (no fallbacks, deadline misses, vision failures, occlusions or target motion).";
    ml.parentNode.insertBefore(markLegend(ks), ml.nextSibling);
    for (const spec of PANELS) plots.push(new Plot(spec, parent));
    for (const p of plots) p.draw();
  }
  function markLegend(kinds) {
    const d = el("div", { class: "legend" });
    for (const k of kinds) {
      const s = el("span", {}, d);
      const i = el("i", {}, s);
      i.style.cssText = "display:inline-block;width:14px;height:10px;margin:0 4px 0 10px;background:" + (MARKS[k] || MARKS.frame).color;
      s.appendChild(document.createTextNode((MARKS[k] || MARKS.frame).name));
    }
    return d;
  }

  // ---------- the scene ----------
  const sceneRuns = RUNS.map((r, k) => ({ r, k })).filter((x) => x.r.scene);
  const view = { yaw: 0, pitch: 0, zoom: 1 };
  function resetView() {
    const planar = sceneRuns.length && sceneRuns[0].r.scene.static.planar;
    view.yaw = planar ? -Math.PI / 2 : -0.9;
    view.pitch = planar ? Math.PI / 2 : 0.45;
    view.zoom = 1;
  }
  resetView();
  let bounds = null;
  function sceneBounds() {
    const pts = [];
    for (const { r } of sceneRuns) {
      const s = r.scene;
      pts.push(s.static.camera.p, ...s.static.frustum);
      for (const f of s.frames) pts.push(...f.joints, f.object.p, f.desired.p, ...f.points);
    }
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (const p of pts) for (let i = 0; i < 3; i++) { lo[i] = Math.min(lo[i], p[i]); hi[i] = Math.max(hi[i], p[i]); }
    const c = lo.map((v, i) => (v + hi[i]) / 2);
    let rad = 0;
    for (const p of pts) rad = Math.max(rad, Math.hypot(p[0] - c[0], p[1] - c[1], p[2] - c[2]));
    return { c, rad: rad > 0 ? rad : 1 };
  }
  function basis() {
    const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    const d = [cp * cy, cp * sy, sp];
    const right = [-sy, cy, 0];
    const up = [d[1] * right[2] - d[2] * right[1], d[2] * right[0] - d[0] * right[2], d[0] * right[1] - d[1] * right[0]];
    return { d, right, up };
  }
  function drawScene() {
    const c = document.getElementById("scene");
    const w = 760, h = 560;
    const ctx = c._ctx || (c._ctx = setupCanvas(c, w, h));
    ctx.clearRect(0, 0, w, h);
    ctx.font = "12px system-ui, sans-serif";
    if (!sceneRuns.length) {
      ctx.fillStyle = "#999";
      ctx.textAlign = "center";
      ctx.fillText("no scene: the runs' scenarios could not be rebuilt (see the notes above)", w / 2, h / 2);
      return;
    }
    bounds = bounds || sceneBounds();
    const B = basis();
    const s = Math.min(w, h) / (2.1 * bounds.rad) * view.zoom;
    const P = (p) => {
      const q = [p[0] - bounds.c[0], p[1] - bounds.c[1], p[2] - bounds.c[2]];
      return [w / 2 + s * (q[0] * B.right[0] + q[1] * B.right[1] + q[2] * B.right[2]),
        h / 2 - s * (q[0] * B.up[0] + q[1] * B.up[1] + q[2] * B.up[2])];
    };
    const line = (a, b, color, width, dash) => {
      const pa = P(a), pb = P(b);
      ctx.strokeStyle = color; ctx.lineWidth = width || 1; ctx.setLineDash(dash || []);
      ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
      ctx.setLineDash([]);
    };
    const L = 0.12 * bounds.rad;
    const axes = (f, width, dash, alpha) => {
      ["rgba(214,39,40,", "rgba(44,160,44,", "rgba(31,119,180,"].forEach((col, i) => {
        const e = [f.p[0] + L * f.axes[i][0], f.p[1] + L * f.axes[i][1], f.p[2] + L * f.axes[i][2]];
        line(f.p, e, col + (alpha || 1) + ")", width, dash);
      });
    };
    const label = (p, text, color) => {
      const q = P(p);
      ctx.fillStyle = color || "#444"; ctx.textAlign = "left"; ctx.textBaseline = "bottom";
      ctx.fillText(text, q[0] + 5, q[1] - 3);
    };
    // Ground grid (z = 0) for 3-D arms, world axes at the origin.
    const st0 = sceneRuns[0].r.scene.static;
    if (!st0.planar) {
      const step = Math.pow(10, Math.floor(Math.log10(bounds.rad))) / 2;
      const n = Math.ceil(bounds.rad / step);
      const gx = Math.round(bounds.c[0] / step) * step, gy = Math.round(bounds.c[1] / step) * step;
      for (let i = -n; i <= n; i++) {
        line([gx + i * step, gy - n * step, 0], [gx + i * step, gy + n * step, 0], "#eee", 1);
        line([gx - n * step, gy + i * step, 0], [gx + n * step, gy + i * step, 0], "#eee", 1);
      }
    }
    axes({ p: [0, 0, 0], axes: [[1, 0, 0], [0, 1, 0], [0, 0, 1]] }, 1, [], 0.35);
    label([0, 0, 0], "Σw", "#888");
    // Camera and frustum (of the first run with a scene).
    const cam = st0.camera;
    axes(cam, 2);
    label(cam.p, "camera Σc");
    st0.frustum.forEach((corner, i) => {
      line(cam.p, corner, "rgba(0,0,0,0.35)", 1);
      line(corner, st0.frustum[(i + 1) % 4], "rgba(0,0,0,0.35)", 1);
    });
    for (const { r, k } of sceneRuns) {
      const fr = r.scene.frames;
      const i = indexAt(fr.map((f) => f.t), state.t);
      const f = fr[i];
      const color = RUN_COLOR[k % RUN_COLOR.length];
      // Target: plate through its points, object frame, desired hand pose.
      ctx.fillStyle = "rgba(120,120,120,0.18)";
      ctx.beginPath();
      f.points.forEach((p, j) => { const q = P(p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
      ctx.closePath(); ctx.fill();
      for (const p of f.points) { const q = P(p); ctx.fillStyle = "#555"; ctx.beginPath(); ctx.arc(q[0], q[1], 3, 0, 2 * Math.PI); ctx.fill(); }
      axes(f.object, 1.5, [], 0.7);
      if (k === sceneRuns[0].k) label(f.object.p, "object Σo", "#666");
      axes(f.desired, 1.5, [5, 4]);
      if (k === sceneRuns[0].k) label(f.desired.p, "desired g_wo g_d⁻¹", "#666");
      // Hand path so far.
      ctx.strokeStyle = color; ctx.globalAlpha = 0.35; ctx.lineWidth = 1; ctx.setLineDash(RUN_DASH[k % RUN_DASH.length]);
      ctx.beginPath();
      for (let j = 0; j <= i; j++) { const q = P(fr[j].hand.p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); }
      ctx.stroke(); ctx.globalAlpha = 1; ctx.setLineDash([]);
      // Arm.
      ctx.strokeStyle = color; ctx.lineWidth = 5; ctx.lineCap = "round"; ctx.lineJoin = "round";
      ctx.beginPath();
      f.joints.forEach((p, j) => { const q = P(p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
      ctx.stroke();
      ctx.lineCap = "butt";
      for (const p of f.joints) { const q = P(p); ctx.fillStyle = "#fff"; ctx.strokeStyle = color; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(q[0], q[1], 4, 0, 2 * Math.PI); ctx.fill(); ctx.stroke(); }
      axes(f.hand, 2.5);
      const hq = P(f.hand.p);
      ctx.fillStyle = color; ctx.textAlign = "left"; ctx.textBaseline = "bottom";
      ctx.fillText(sceneRuns.length > 1 ? "hand (" + r.label + ")" : "hand Σh", hq[0] + 8, hq[1] - 4 + 14 * sceneRuns.findIndex((x) => x.k === k));
    }
    ctx.fillStyle = "#333"; ctx.textAlign = "left"; ctx.textBaseline = "top";
    ctx.fillText("t = " + state.t.toFixed(3) + " s   view: yaw " + (view.yaw * 180 / Math.PI).toFixed(0) + "°, elevation " + (view.pitch * 180 / Math.PI).toFixed(0) + "°", 8, 8);
    const bar = Math.pow(10, Math.floor(Math.log10(bounds.rad)));
    ctx.strokeStyle = "#333"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(w - 20 - s * bar, h - 20); ctx.lineTo(w - 20, h - 20); ctx.stroke();
    ctx.textAlign = "right"; ctx.textBaseline = "bottom";
    ctx.fillText(fmt(bar) + " m", w - 20, h - 24);
  }
  function attachScene() {
    const c = document.getElementById("scene");
    let drag = null;
    c.addEventListener("mousedown", (e) => { drag = { x: e.clientX, y: e.clientY, yaw: view.yaw, pitch: view.pitch }; c.style.cursor = "grabbing"; e.preventDefault(); });
    window.addEventListener("mousemove", (e) => {
      if (!drag) return;
      view.yaw = drag.yaw - (e.clientX - drag.x) * 0.01;
      view.pitch = Math.max(-Math.PI / 2, Math.min(Math.PI / 2, drag.pitch + (e.clientY - drag.y) * 0.01));
      drawScene();
    });
    window.addEventListener("mouseup", () => { drag = null; c.style.cursor = "grab"; });
    c.addEventListener("wheel", (e) => { e.preventDefault(); view.zoom *= e.deltaY > 0 ? 0.9 : 1.1; drawScene(); }, { passive: false });
    document.getElementById("view-reset").addEventListener("click", () => { resetView(); drawScene(); });
  }

  // ---------- the image plane ----------
  // A pixels-mode run's camera frames (re-rendered at the true pose, half size), decoded once.
  const framesRun = RUNS.find((r) => r.camera_frames && r.camera_frames.frames.length);
  const cameraFrames = framesRun ? framesRun.camera_frames.frames.map((f) => {
    const img = new Image();
    img.addEventListener("load", () => drawImage());
    img.setAttribute("src", "data:image/png;base64," + f.png);
    return { t: f.t, img };
  }) : [];
  function drawImage() {
    const c = document.getElementById("image");
    const w = 640, h = 480;
    const ctx = c._ctx || (c._ctx = setupCanvas(c, w, h));
    ctx.clearRect(0, 0, w, h);
    ctx.font = "11px system-ui, sans-serif";
    const size = (RUNS.find((r) => r.image_size) || {}).image_size || [640, 480];
    const m = { l: 46, r: 14, t: 14, b: 40 };
    // The window shown: the whole image, or the box around every feature path.
    let win = [0, 0, size[0], size[1]];
    if (document.getElementById("image-zoom").checked) {
      const lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
      for (const r of RUNS) for (const prefix of ["f", "fbar"]) for (let p = 1; p <= 4; p++) {
        ["_u", "_v"].forEach((c, j) => {
          for (const v of r.columns[prefix + p + c] || []) if (v !== null) { lo[j] = Math.min(lo[j], v); hi[j] = Math.max(hi[j], v); }
        });
      }
      if (isFinite(lo[0]) && isFinite(lo[1])) {
        const pad = 0.12 * Math.max(hi[0] - lo[0], hi[1] - lo[1], 10);
        win = [lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad];
      }
    }
    const s = Math.min((w - m.l - m.r) / (win[2] - win[0]), (h - m.t - m.b) / (win[3] - win[1]));
    const X = (u) => m.l + (u - win[0]) * s, Y = (v) => m.t + (v - win[1]) * s;
    ctx.save();
    ctx.beginPath(); ctx.rect(m.l, m.t, (win[2] - win[0]) * s, (win[3] - win[1]) * s); ctx.clip();
    ctx.strokeStyle = "#eee"; ctx.fillStyle = "#333"; ctx.lineWidth = 1;
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    if (cameraFrames.length) {
      const f = cameraFrames[indexAt(cameraFrames.map((c) => c.t), state.t)];
      if (f.img.complete && f.img.naturalWidth) {
        ctx.globalAlpha = 0.75;
        ctx.drawImage(f.img, X(0), Y(0), size[0] * s, size[1] * s);
        ctx.globalAlpha = 1;
      }
    }
    const bottom = Y(win[3]);
    ctx.restore();
    ctx.strokeStyle = "#e6e6e6"; ctx.fillStyle = "#333"; ctx.lineWidth = 1;
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    for (const u of niceTicks(win[0], win[2], 6)) { ctx.beginPath(); ctx.moveTo(X(u), Y(win[1])); ctx.lineTo(X(u), bottom); ctx.stroke(); ctx.fillText(fmt(u), X(u), bottom + 3); }
    ctx.fillText("u [px]", X((win[0] + win[2]) / 2), bottom + 18);
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (const v of niceTicks(win[1], win[3], 5)) { ctx.beginPath(); ctx.moveTo(X(win[0]), Y(v)); ctx.lineTo(X(win[2]), Y(v)); ctx.stroke(); ctx.fillText(fmt(v), X(win[0]) - 4, Y(v)); }
    ctx.save(); ctx.translate(10, Y((win[1] + win[3]) / 2)); ctx.rotate(-Math.PI / 2); ctx.textAlign = "center"; ctx.fillText("v [px]", 0, 0); ctx.restore();
    ctx.save();
    ctx.beginPath(); ctx.rect(X(win[0]), Y(win[1]), (win[2] - win[0]) * s, (win[3] - win[1]) * s); ctx.clip();
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
    ctx.strokeRect(X(0), Y(0), size[0] * s, size[1] * s);
    let any = false;
    RUNS.forEach((r, k) => {
      const t = r.columns.t;
      const i = indexAt(t, state.t);
      for (const [prefix, dash, width] of [["f", [], 1.2], ["fbar", k === 0 ? [6, 4] : [2, 3], 1.6]]) {
        for (let p = 1; p <= 4; p++) {
          const u = r.columns[prefix + p + "_u"], v = r.columns[prefix + p + "_v"];
          if (!u || !v) continue;
          any = true;
          const color = COLORS[(p - 1) % COLORS.length];
          ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash);
          ctx.beginPath();
          let pen = false, first = null, lastPt = null;
          for (let j = 0; j < u.length; j++) {
            if (u[j] === null || v[j] === null) { pen = false; continue; }
            const x = X(u[j]), y = Y(v[j]);
            if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
            pen = true;
            if (!first) first = [x, y];
            lastPt = [x, y];
          }
          ctx.stroke(); ctx.setLineDash([]);
          if (first) { ctx.lineWidth = 1.2; ctx.beginPath(); ctx.arc(first[0], first[1], 5, 0, 2 * Math.PI); ctx.stroke(); }
          if (lastPt) { ctx.lineWidth = 1.2; ctx.strokeRect(lastPt[0] - 4, lastPt[1] - 4, 8, 8); }
          if (u[i] !== null && v[i] !== null) {
            ctx.beginPath(); ctx.arc(X(u[i]), Y(v[i]), prefix === "f" ? 4 : 6, 0, 2 * Math.PI);
            if (prefix === "f") { ctx.fillStyle = color; ctx.fill(); } else { ctx.lineWidth = 2; ctx.stroke(); }
          }
          if (prefix === "f" && k === 0 && first) { ctx.fillStyle = color; ctx.textAlign = "left"; ctx.textBaseline = "bottom"; ctx.fillText("f" + p, first[0] + 6, first[1] - 4); }
        }
      }
    });
    ctx.restore();
    ctx.fillStyle = "#333"; ctx.textAlign = "left"; ctx.textBaseline = "top";
    ctx.fillText("t = " + state.t.toFixed(3) + " s", m.l + 6, m.t + 6);
    if (!any) { ctx.textAlign = "center"; ctx.fillStyle = "#999"; ctx.fillText("no feature columns in these trajectories (written by an older pvfc)", w / 2, h / 2); }
  }

  // ---------- time, animation ----------
  const slider = document.getElementById("slider");
  function setTime(t) {
    state.t = Math.max(0, Math.min(tMax, t));
    slider.value = String(Math.round(state.t / (tMax || 1) * 1000));
    document.getElementById("time").textContent = "t = " + state.t.toFixed(3) + " s";
    drawScene();
    drawImage();
    for (const p of plots) p.drawOverlay();
  }
  function attachControls() {
    const play = document.getElementById("play");
    let lastStamp = null;
    const tick = (stamp) => {
      if (!state.playing) return;
      if (lastStamp !== null) {
        const t = state.t + (stamp - lastStamp) / 1000 * state.speed;
        setTime(t);
        if (t >= tMax) { state.playing = false; play.textContent = "▶ play"; }
      }
      lastStamp = stamp;
      if (state.playing) requestAnimationFrame(tick);
    };
    play.addEventListener("click", () => {
      state.playing = !state.playing;
      play.textContent = state.playing ? "❚❚ pause" : "▶ play";
      if (state.playing) {
        if (state.t >= tMax) setTime(0);
        lastStamp = null;
        requestAnimationFrame(tick);
      }
    });
    slider.addEventListener("input", () => setTime(Number(slider.value) / 1000 * tMax));
    document.getElementById("speed").addEventListener("change", (e) => { state.speed = Number(e.target.value); });
    document.getElementById("image-zoom").addEventListener("change", drawImage);
  }

  // `#selftest` in the address drives the page's own handlers with synthetic events (drag to
  // zoom, wheel, double-click, shift-drag to pan, hover, legend toggle, click to seek, the
  // slider, orbiting the scene) and writes what failed, or "ok", to body[data-selftest].
  function selftest() {
    const fail = [];
    const check = (ok, what) => { if (!ok) fail.push(what); };
    const p = plots.find((q) => !q.empty);
    if (!p || !(tMax > 0)) return "no plot to test";
    const rect = p.overlay.getBoundingClientRect();
    const at = (t) => ({ clientX: rect.left + p.xOf(t), clientY: rect.top + p.h / 2, bubbles: true });
    const mouse = (target, type, opts) => target.dispatchEvent(new MouseEvent(type, Object.assign({ button: 0 }, opts)));
    const near = (a, b) => Math.abs(a - b) <= 0.02 * tMax;
    setView(0, tMax);
    mouse(p.overlay, "mousedown", at(0.25 * tMax));
    mouse(window, "mousemove", at(0.5 * tMax));
    mouse(window, "mouseup", at(0.5 * tMax));
    check(near(state.v0, 0.25 * tMax) && near(state.v1, 0.5 * tMax), "drag to zoom: view " + state.v0 + ".." + state.v1);
    const span = state.v1 - state.v0;
    p.overlay.dispatchEvent(new WheelEvent("wheel", Object.assign(at((state.v0 + state.v1) / 2), { deltaY: 100, cancelable: true })));
    check(state.v1 - state.v0 > 1.2 * span, "wheel zooms out");
    const before = state.v0;
    mouse(p.overlay, "mousedown", Object.assign(at(state.v0 + 0.5 * (state.v1 - state.v0)), { shiftKey: true }));
    const moved = at(state.v0 + 0.5 * (state.v1 - state.v0));
    moved.clientX -= 100;
    mouse(window, "mousemove", moved);
    mouse(window, "mouseup", moved);
    check(state.v0 > before, "shift-drag pans");
    mouse(p.overlay, "dblclick", at(state.v0));
    check(state.v0 === 0 && near(state.v1, tMax), "double-click resets");
    mouse(p.overlay, "mousemove", at(0.3 * tMax));
    check(state.hover && state.hover.plot === p && near(state.hover.t, 0.3 * tMax), "hover readout");
    mouse(p.overlay, "mouseleave", at(0.3 * tMax));
    const button = p.overlay.closest(".panel").querySelector(".legend button");
    const col = Object.keys(p.visible)[0];
    button.click();
    check(p.visible[col] === false && button.classList.contains("off"), "legend hides a series");
    button.click();
    check(p.visible[col] === true, "legend shows it again");
    mouse(p.overlay, "mousedown", at(0.6 * tMax));
    mouse(window, "mouseup", at(0.6 * tMax));
    check(near(state.t, 0.6 * tMax), "click moves the animation: t = " + state.t);
    slider.value = "250";
    slider.dispatchEvent(new Event("input"));
    check(near(state.t, 0.25 * tMax), "the slider sets the time");
    if (sceneRuns.length) {
      const sc = document.getElementById("scene").getBoundingClientRect();
      const yaw = view.yaw;
      mouse(document.getElementById("scene"), "mousedown", { clientX: sc.left + 100, clientY: sc.top + 100 });
      mouse(window, "mousemove", { clientX: sc.left + 160, clientY: sc.top + 120 });
      mouse(window, "mouseup", { clientX: sc.left + 160, clientY: sc.top + 120 });
      check(view.yaw !== yaw, "dragging the scene orbits it");
      resetView();
    }
    setView(0, tMax);
    setTime(0);
    return fail.length ? fail.join("; ") : "ok";
  }

  function main() {
    buildHeader();
    buildPlots();
    attachScene();
    attachControls();
    // `#t=1.5` in the address opens the report at that time (also how a test advances it).
    const m = /t=([0-9.eE+-]+)/.exec(window.location.hash);
    setTime(m ? Number(m[1]) : 0);
    if (/selftest/.test(window.location.hash)) document.body.setAttribute("data-selftest", selftest());
    // Milliseconds from the start of navigation to a drawn page.
    document.body.setAttribute("data-load-ms", String(Math.round(performance.now())));
    document.body.setAttribute("data-ready", "1");
  }
  try {
    main();
  } catch (e) {
    const p = document.createElement("pre");
    p.id = "script-error";
    p.style.color = "#b00";
    p.textContent = "report script failed: " + (e && e.stack ? e.stack : e);
    document.body.insertBefore(p, document.body.firstChild);
    throw e;
  }
})();
