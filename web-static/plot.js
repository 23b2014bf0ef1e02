// Small SVG plots for the ccmpd dashboard: scatter/line plots with linear or log axes, and a node
// map (a colour per node). No dependencies. Data points are <circle class="pt">; fitted and
// reference lines are <path class="line">, so a test can count what was plotted.
(function () {
  'use strict';
  const NS = 'http://www.w3.org/2000/svg';
  const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#17becf', '#8c564b', '#e377c2'];

  // An HTML element with attributes (class, text, on<event>, the rest as attributes) and children
  // (elements, strings, numbers; null/false skipped): the dashboard's one DOM builder.
  function h(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null || v === false) continue;
      if (k === 'class') e.className = v;
      else if (k === 'text') e.textContent = v;
      else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
      else e.setAttribute(k, v === true ? '' : String(v));
    }
    for (const c of children.flat()) {
      if (c === null || c === undefined || c === false) continue;
      e.appendChild(typeof c === 'string' || typeof c === 'number' ? document.createTextNode(String(c)) : c);
    }
    return e;
  }

  function el(name, attrs, parent) {
    const e = document.createElementNS(NS, name);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v) {
    if (v === null || v === undefined || Number.isNaN(v)) return '–';
    if (typeof v !== 'number') return String(v);
    if (v === 0) return '0';
    const a = Math.abs(v);
    if (a >= 1e-3 && a < 1e5) return String(Number(v.toPrecision(4)));
    return v.toExponential(2);
  }

  function niceStep(span, n) {
    const raw = span / Math.max(1, n);
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / p;
    return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * p;
  }

  function linTicks(lo, hi) {
    const step = niceStep(hi - lo, 5);
    const out = [];
    for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
    return out;
  }

  function logTicks(lo, hi) {  // lo, hi: log10 values
    const out = [];
    const a = Math.floor(lo), b = Math.ceil(hi);
    const mult = b - a <= 3 ? [1, 2, 5] : [1];
    const every = Math.max(1, Math.ceil((b - a) / 8));
    for (let d = a; d <= b; d += every)
      for (const m of mult) {
        const t = Math.log10(m) + d;
        if (t >= lo - 1e-9 && t <= hi + 1e-9) out.push(t);
      }
    if (out.length >= 3) return out;
    // Less than a decade: plain ticks of the values themselves, placed on the log axis.
    return linTicks(Math.pow(10, lo), Math.pow(10, hi)).filter((v) => v > 0).map(Math.log10);
  }

  function tickLabel(t, log) {
    return log ? fmt(Math.pow(10, t)) : fmt(t);
  }

  function axisRange(values, log) {
    let lo = Math.min(...values), hi = Math.max(...values);
    if (!Number.isFinite(lo)) return [0, 1];
    if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) {
      const d = log ? 0.5 : Math.abs(hi) * 0.1 || 1;
      lo -= d; hi += d;
    }
    const pad = (hi - lo) * 0.06;
    return [lo - pad, hi + pad];
  }

  /**
   * plot(container, {id, title, xlabel, ylabel, xlog, ylog, series: [{name, points: [{x, y, label}],
   *      mode: 'points' | 'line' | 'both', dash, color}], notes: [text]})
   * Points that a log axis cannot show (≤ 0, not finite) are counted in data-skipped.
   */
  function plot(container, opts) {
    const W = opts.width || 560, H = opts.height || 340;
    const M = {l: 70, r: 16, t: 28, b: 46};
    const wrap = document.createElement('figure');
    wrap.className = 'plot';
    if (opts.id) wrap.id = opts.id;
    const svg = el('svg', {viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: 'img'});
    wrap.appendChild(svg);
    const tx = (v) => (opts.xlog ? Math.log10(v) : v);
    const ty = (v) => (opts.ylog ? Math.log10(v) : v);
    const ok = (p) => Number.isFinite(p.x) && Number.isFinite(p.y) && (!opts.xlog || p.x > 0) && (!opts.ylog || p.y > 0);
    let skipped = 0, shown = 0;
    const series = (opts.series || []).map((s, i) => {
      const pts = [];
      for (const p of s.points) {
        if (ok(p)) pts.push(p);
        else if (s.mode !== 'line') skipped++;
      }
      return Object.assign({}, s, {pts, color: s.color || COLORS[i % COLORS.length]});
    });
    const xs = [], ys = [];
    for (const s of series) for (const p of s.pts) { xs.push(tx(p.x)); ys.push(ty(p.y)); }
    const [x0, x1] = axisRange(xs, opts.xlog);
    const [y0, y1] = axisRange(ys, opts.ylog);
    const px = (v) => M.l + ((tx(v) - x0) / (x1 - x0)) * (W - M.l - M.r);
    const py = (v) => H - M.b - ((ty(v) - y0) / (y1 - y0)) * (H - M.t - M.b);

    el('rect', {x: M.l, y: M.t, width: W - M.l - M.r, height: H - M.t - M.b, class: 'frame'}, svg);
    const grid = el('g', {class: 'grid'}, svg);
    for (const t of opts.xlog ? logTicks(x0, x1) : linTicks(x0, x1)) {
      const X = M.l + ((t - x0) / (x1 - x0)) * (W - M.l - M.r);
      el('line', {x1: X, x2: X, y1: M.t, y2: H - M.b}, grid);
      el('text', {x: X, y: H - M.b + 14, 'text-anchor': 'middle', class: 'tick'}, svg).textContent = tickLabel(t, opts.xlog);
    }
    for (const t of opts.ylog ? logTicks(y0, y1) : linTicks(y0, y1)) {
      const Y = H - M.b - ((t - y0) / (y1 - y0)) * (H - M.t - M.b);
      el('line', {x1: M.l, x2: W - M.r, y1: Y, y2: Y}, grid);
      el('text', {x: M.l - 5, y: Y + 4, 'text-anchor': 'end', class: 'tick'}, svg).textContent = tickLabel(t, opts.ylog);
    }
    el('text', {x: (M.l + W - M.r) / 2, y: H - 8, 'text-anchor': 'middle', class: 'axis-label'}, svg).textContent =
        (opts.xlabel || '') + (opts.xlog ? ' (log)' : '');
    el('text', {x: 14, y: (M.t + H - M.b) / 2, 'text-anchor': 'middle', class: 'axis-label',
      transform: `rotate(-90 14 ${(M.t + H - M.b) / 2})`}, svg).textContent = (opts.ylabel || '') + (opts.ylog ? ' (log)' : '');
    if (opts.title) el('text', {x: M.l, y: 18, class: 'plot-title'}, svg).textContent = opts.title;

    // Legend (below the data, so that no point hides behind it)
    const named = series.filter((s) => s.name);
    const lg = el('g', {class: 'legend'}, svg);
    if (named.length)
      el('rect', {x: W - M.r - 196, y: M.t + 2, width: 192, height: named.length * 15 + 4, class: 'legend-bg'}, lg);
    named.forEach((s, i) => {
      const y = M.t + 12 + i * 15;
      const x = W - M.r - 190;
      if (s.mode === 'line') el('line', {x1: x, x2: x + 16, y1: y - 4, y2: y - 4, stroke: s.color, 'stroke-dasharray': s.dash || 'none', 'stroke-width': 2}, lg);
      else el('circle', {cx: x + 8, cy: y - 4, r: 4, fill: s.color}, lg);
      el('text', {x: x + 22, y, class: 'legend-text'}, lg).textContent = s.name;
    });
    for (const s of series) {
      const g = el('g', {class: 'series', 'data-name': s.name || ''}, svg);
      if ((s.mode === 'line' || s.mode === 'both') && s.pts.length > 1) {
        const pts = s.mode === 'both' ? s.pts.slice().sort((a, b) => a.x - b.x) : s.pts;
        const d = pts.map((p, i) => `${i ? 'L' : 'M'}${px(p.x).toFixed(1)},${py(p.y).toFixed(1)}`).join(' ');
        el('path', {d, class: 'line', stroke: s.color, 'stroke-dasharray': s.dash || 'none', fill: 'none'}, g);
      }
      if (s.mode !== 'line') {
        for (const p of s.pts) {
          const c = el('circle', {cx: px(p.x).toFixed(1), cy: py(p.y).toFixed(1), r: 4, fill: s.color, class: 'pt'}, g);
          el('title', {}, c).textContent = `${p.label ? p.label + ': ' : ''}${opts.xlabel || 'x'} = ${fmt(p.x)}, ${opts.ylabel || 'y'} = ${fmt(p.y)}`;
          shown++;
        }
      }
    }
    wrap.dataset.points = String(shown);
    wrap.dataset.skipped = String(skipped);
    const cap = document.createElement('figcaption');
    const notes = (opts.notes || []).slice();
    if (skipped) notes.push(`${skipped} point(s) not shown (zero or negative on a log axis)`);
    cap.textContent = notes.join(' · ');
    wrap.appendChild(cap);
    container.appendChild(wrap);
    return wrap;
  }

  // Perceptual-ish colour ramp (viridis endpoints) for t in [0, 1].
  function ramp(t) {
    const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
    const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
    const i = Math.min(stops.length - 2, Math.floor(x)), f = x - i;
    const c = stops[i].map((a, k) => Math.round(a + (stops[i + 1][k] - a) * f));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }

  /**
   * nodeMap(container, {id, title, nodes: [{x, y, v}], dx, segments: [{x1, y1, x2, y2, label, value}],
   *         markers: [{x, y, label, value}], unit})
   * Nodes with v = 0 are drawn grey; others coloured by log10|v|. Segments (interface sides) and
   * markers (corner zones) are drawn on top with their labels.
   */
  function nodeMap(container, opts) {
    const H = opts.height || 420;
    const M = {l: 16, r: 90, t: 28, b: 36};
    const wrap = document.createElement('figure');
    wrap.className = 'plot nodemap';
    if (opts.id) wrap.id = opts.id;
    const box = opts.crop;  // {x0, x1, y0, y1}: only nodes inside are drawn
    const nodes = (opts.nodes || []).filter((n) => !box || (n.x >= box.x0 && n.x <= box.x1 && n.y >= box.y0 && n.y <= box.y1));
    let xmin = Infinity, xmax = -Infinity, ymin = Infinity, ymax = -Infinity;
    for (const n of nodes) {
      xmin = Math.min(xmin, n.x); xmax = Math.max(xmax, n.x); ymin = Math.min(ymin, n.y); ymax = Math.max(ymax, n.y);
    }
    const s = (H - M.t - M.b) / Math.max(1e-12, ymax - ymin);
    const W = Math.max(opts.minWidth || 380, Math.min(opts.maxWidth || 900, M.l + M.r + (xmax - xmin) * s));
    const sx = (W - M.l - M.r) / Math.max(1e-12, xmax - xmin);
    const scale = Math.min(s, sx);
    const svg = el('svg', {viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: 'img'});
    wrap.appendChild(svg);
    const sScale = scale;
    const px = (x) => M.l + (x - xmin) * sScale, py = (y) => H - M.b - (y - ymin) * sScale;
    let lmax = -Infinity, lminData = Infinity;
    for (const n of opts.nodes || []) {  // one colour scale for the whole map and its crops
      const a = Math.abs(n.v);
      if (a > 0) { lmax = Math.max(lmax, Math.log10(a)); lminData = Math.min(lminData, Math.log10(a)); }
    }
    if (!Number.isFinite(lmax)) { lmax = 0; lminData = -1; }
    const lmin = Math.max(lmax - 8, Math.min(lminData, lmax - 1));
    const cell = Math.max(1, (opts.dx || 1) * sScale);
    const g = el('g', {class: 'nodes'}, svg);
    let coloured = 0;
    for (const n of nodes) {
      const a = Math.abs(n.v);
      const fill = a > 0 ? ramp((Math.log10(a) - lmin) / Math.max(1e-12, lmax - lmin)) : '#e8e8e8';
      if (a > 0) coloured++;
      el('rect', {x: (px(n.x) - cell / 2).toFixed(2), y: (py(n.y) - cell / 2).toFixed(2), width: cell.toFixed(2), height: cell.toFixed(2), fill, class: a > 0 ? 'node hot' : 'node'}, g);
    }
    for (const seg of opts.segments || []) {
      const l = el('line', {x1: px(seg.x1), y1: py(seg.y1), x2: px(seg.x2), y2: py(seg.y2), class: 'interface'}, svg);
      el('title', {}, l).textContent = `${seg.label}: ${seg.value}`;
      const mx = (px(seg.x1) + px(seg.x2)) / 2, my = (py(seg.y1) + py(seg.y2)) / 2;
      el('text', {x: mx + 4, y: my - 4, class: 'seg-label'}, svg).textContent = seg.label;
    }
    for (const mk of opts.markers || []) {
      const c = el('circle', {cx: px(mk.x), cy: py(mk.y), r: 5, class: 'corner'}, svg);
      el('title', {}, c).textContent = `${mk.label}: ${mk.value}`;
    }
    // colour bar
    const cb = el('g', {class: 'colorbar'}, svg);
    for (let i = 0; i < 50; i++)
      el('rect', {x: W - M.r + 20, y: M.t + (H - M.t - M.b) * (1 - (i + 1) / 50), width: 14, height: (H - M.t - M.b) / 50 + 0.5, fill: ramp(i / 49)}, cb);
    el('text', {x: W - M.r + 38, y: M.t + 8, class: 'tick'}, cb).textContent = fmt(Math.pow(10, lmax));
    el('text', {x: W - M.r + 38, y: H - M.b, class: 'tick'}, cb).textContent = fmt(Math.pow(10, lmin));
    el('text', {x: W - M.r + 20, y: H - M.b + 16, class: 'tick'}, cb).textContent = opts.unit || '|v|';
    if (opts.title) el('text', {x: M.l, y: 18, class: 'plot-title'}, svg).textContent = opts.title;
    wrap.dataset.nodes = String(nodes.length);
    wrap.dataset.coloured = String(coloured);
    const cap = document.createElement('figcaption');
    cap.textContent = (opts.notes || []).join(' · ');
    wrap.appendChild(cap);
    container.appendChild(wrap);
    return wrap;
  }

  window.Plot = {plot, nodeMap, fmt, h, COLORS};
})();
