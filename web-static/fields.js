// Field views of the job page (issue 15, docs/dashboard.md): the stored snapshot fields of a run
// (GET /v1/jobs/{id}/fields and /fields/{name}?step=K), drawn with plotly.js (web-static/vendor,
// installed from npm and embedded at build time). 2D runs: maps of damage, node type (scheme 1 and
// scheme 2 typings in one map) and log10 D²(u) with a step slider; 3D runs: the crack surface
// (nodes with damage above a threshold) in an interactive 3D view, and the same three maps on a
// section plane. The load–displacement curve and the crack tip path come from the job's history and
// are drawn with plot.js (SVG), so they show even where plotly.js is missing.
(function () {
  'use strict';
  const fmt = Plot.fmt;
  const MAX_POINTS_2D = 250000;  // decimation asked of the server for 2D maps (JSON)
  const AXES = ['x', 'y', 'z'];
  const CONFIG = {displaylogo: false, responsive: false, modeBarButtonsToRemove: ['lasso2d', 'select2d']};
  const NODE_TYPES = [['FEM', '#dbe4f0'], ['PD (both schemes)', '#c62828'], ['PD in scheme 2 only', '#ff9f40'], ['PD in scheme 1 only', '#7b4fb0']];
  const DAMAGE_SCALE = [[0, '#f4f4f4'], [0.15, '#fde0a8'], [0.4, '#f59044'], [0.7, '#d7301f'], [1, '#6b0000']];

  const h = Plot.h;

  async function getJSON(url) {
    const res = await fetch(url, {headers: {'Accept': 'application/json'}});
    const text = await res.text();
    let body = null;
    try { body = text ? JSON.parse(text) : null; } catch (e) { body = {detail: text}; }
    if (!res.ok) {
      const err = new Error((body && (body.detail || body.title)) || `HTTP ${res.status}`);
      err.status = res.status;
      throw err;
    }
    return body;
  }

  // One field: {shape: [rows, cols], data: array of rows*cols numbers, nodes: node index per row or null}.
  async function fetchField(job, name, step, opts) {
    const q = new URLSearchParams();
    if (step !== null && step !== undefined) q.set('step', String(step));
    if (opts && opts.maxPoints) q.set('max_points', String(opts.maxPoints));
    if (opts && opts.binary) {
      q.set('format', 'binary');
      const res = await fetch(`/v1/jobs/${job}/fields/${name}?${q}`, {headers: {'Accept': 'application/octet-stream'}});
      if (res.ok) {
        const shape = (res.headers.get('X-Field-Shape') || '').split(',').filter((s) => s !== '').map(Number);
        const data = new Float64Array(await res.arrayBuffer());
        if (!shape.length) shape.push(data.length);
        return {shape, data, nodes: null};
      }
      q.delete('format');  // fall back to JSON
    }
    const f = await getJSON(`/v1/jobs/${job}/fields/${name}?${q}`);
    return {shape: f.shape || [f.data.length], data: f.data, nodes: Array.isArray(f.nodes) ? f.nodes : null};
  }

  // plotly.js (≈ 4.8 MB) is loaded only when a view has something to draw with it (a job view's fields,
  // a study's trade-off), once per page.
  let plotlyLoading = null;
  function loadPlotly() {
    if (window.Plotly && typeof window.Plotly.react === 'function') return Promise.resolve(true);
    if (!plotlyLoading)
      plotlyLoading = new Promise((resolve) => {
        const s = document.createElement('script');
        s.src = 'vendor/plotly.min.js';
        s.onload = () => resolve(!!(window.Plotly && typeof window.Plotly.react === 'function'));
        s.onerror = () => { plotlyLoading = null; s.remove(); resolve(false); };
        document.head.appendChild(s);
      });
    return plotlyLoading;
  }

  const rows = (f) => f.shape[0];
  const cols = (f) => (f.shape.length > 1 ? f.shape[1] : 1);

  // ---------- history-based plots (SVG, no library) ----------
  function loadedPoint(history) {
    const first = history.find((s) => s && typeof s === 'object') || {};
    for (const p of ['C', 'A', 'B', 'D']) if (typeof first[`u_${p}`] === 'number' && typeof first[`F_${p}`] === 'number') return p;
    return null;
  }

  function loadDisplacementPlot(container, history, step) {
    const p = loadedPoint(history);
    if (!p) return null;
    const steps = history.filter((s) => typeof s[`u_${p}`] === 'number' && typeof s[`F_${p}`] === 'number');
    if (!steps.length) return null;
    // u = -λ (imposed downwards); show the displacement and the load as positive numbers.
    const su = steps.reduce((a, s) => a + s[`u_${p}`], 0) < 0 ? -1 : 1;
    const sf = steps.reduce((a, s) => a + s[`F_${p}`], 0) < 0 ? -1 : 1;
    const xl = `${su < 0 ? '−' : ''}u_${p}`, yl = `${sf < 0 ? '−' : ''}F_${p}`;
    const series = [{name: `F_${p}`, mode: 'both', points: steps.map((s) => ({x: su * s[`u_${p}`], y: sf * s[`F_${p}`], label: `step ${s.step}`}))}];
    const k2 = `F_${p}_scheme2`;
    const s2 = steps.filter((s) => typeof s[k2] === 'number');
    if (s2.length) series.push({name: k2, mode: 'both', dash: '4 3', points: s2.map((s) => ({x: su * s[`u_${p}`], y: sf * s[k2], label: `step ${s.step}`}))});
    const cur = steps.find((s) => s.step === step);
    if (cur) series.push({name: `step ${step}`, mode: 'points', color: '#111', points: [{x: su * cur[`u_${p}`], y: sf * cur[`F_${p}`], label: `step ${step}`}]});
    const fig = Plot.plot(container, {id: 'plot-load-displacement', title: `load–displacement (point ${p})`, xlabel: xl, ylabel: yl, series,
      notes: [`${steps.length} steps from the job's history; ${s2.length ? 'dashed: scheme 2 typing; ' : ''}black: the shown snapshot step`]});
    fig.dataset.steps = String(steps.length);
    return fig;
  }

  function crackTipPlot(container, history, step) {
    const tips = history.filter((s) => Array.isArray(s.crack_tip) && s.crack_tip.length >= 2 && s.crack_tip.every(Number.isFinite));
    let fig = null;
    if (tips.length) {
      const upto = tips.filter((s) => s.step <= step);
      const series = [{name: 'crack tip', mode: 'both', points: tips.map((s) => ({x: s.crack_tip[0], y: s.crack_tip[1], label: `step ${s.step}`}))}];
      if (upto.length) {
        const t = upto[upto.length - 1];
        series.push({name: `step ${step}`, mode: 'points', color: '#111', points: [{x: t.crack_tip[0], y: t.crack_tip[1], label: `step ${t.step}`}]});
      }
      fig = Plot.plot(container, {id: 'plot-crack-tip', title: 'crack tip path', xlabel: 'x', ylabel: 'y', series,
        notes: [`crack_tip of each of ${tips.length} steps (history)`]});
    } else {
      const fronts = history.filter((s) => typeof s.crack_front === 'number');
      if (!fronts.length) return null;
      const series = [{name: 'crack front', mode: 'both', points: fronts.map((s) => ({x: s.step, y: s.crack_front, label: `step ${s.step}`}))}];
      const cur = fronts.find((s) => s.step === step);
      if (cur) series.push({name: `step ${step}`, mode: 'points', color: '#111', points: [{x: cur.step, y: cur.crack_front, label: `step ${step}`}]});
      fig = Plot.plot(container, {id: 'plot-crack-tip', title: 'crack front: distance from the notch tip line', xlabel: 'step', ylabel: 'crack_front', series,
        notes: [`crack_front of each of ${fronts.length} steps (history)`]});
    }
    fig.dataset.steps = String(tips.length || history.filter((s) => typeof s.crack_front === 'number').length);
    return fig;
  }

  // ---------- maps (plotly heatmaps over the node grid) ----------
  function nodeTypeCode(t1, t2) {
    const a = t1 > 0.5, b = t2 === undefined ? a : t2 > 0.5;
    return a && b ? 1 : b ? 2 : a ? 3 : 0;
  }

  function discreteScale(colors) {
    const n = colors.length, out = [];
    colors.forEach((c, i) => { out.push([i / n, c], [(i + 1) / n, c]); });
    return out;
  }

  // pts: {x: [], y: [], values: {damage, nodeType, logD2}} on one plane; draws three maps.
  function drawMaps(els, pts, labels, tip) {
    const {x, y} = pts;
    const span = (a) => {
      let lo = Infinity, hi = -Infinity;
      for (const v of a) { if (v < lo) lo = v; if (v > hi) hi = v; }
      return [lo, hi];
    };
    const [x0, x1] = span(x), [y0, y1] = span(y);
    const aspect = Math.max(0.05, Math.min(20, (y1 - y0) / Math.max(1e-12, x1 - x0)));
    const W = 640, plotW = W - 150;
    const H = Math.max(220, Math.min(620, Math.round(plotW * aspect) + 110));
    const layout = (title) => ({title: {text: title, font: {size: 14}, x: 0.02}, width: W, height: H,
      margin: {l: 55, r: 20, t: 40, b: 45}, xaxis: {title: {text: labels[0]}, constrain: 'domain'},
      yaxis: {title: {text: labels[1]}, scaleanchor: 'x', scaleratio: 1, constrain: 'domain'}, legend: {orientation: 'h', y: -0.18}});
    const count = (z) => z.reduce((a, v) => a + (v === null || !Number.isFinite(v) ? 0 : 1), 0);
    const hover = (what) => `${labels[0]} %{x:.4g}<br>${labels[1]} %{y:.4g}<br>${what}<extra></extra>`;
    const done = [];

    const dmg = pts.values.damage;
    if (dmg) {
      const traces = [{type: 'heatmap', x, y, z: dmg, zmin: 0, zmax: 1, colorscale: DAMAGE_SCALE, hovertemplate: hover('damage %{z:.3f}'),
        colorbar: {title: {text: 'damage'}, len: 0.9}, name: 'damage'}];
      if (tip && tip.x.length) traces.push({type: 'scatter', mode: 'lines+markers', x: tip.x, y: tip.y, name: 'crack tip path',
        line: {color: '#1f4fa8', width: 2}, marker: {size: 5, color: '#1f4fa8'}, hovertemplate: 'crack tip %{x:.4g}, %{y:.4g}<extra></extra>'});
      done.push(Plotly.react(els.damage, traces, layout(`damage · ${pts.title}`), CONFIG));
      els.damage.dataset.points = String(count(dmg));
    }
    const nt = pts.values.nodeType;
    if (nt) {
      const present = NODE_TYPES.slice(0, nt.includes(3) ? 4 : pts.values.hasScheme2 ? 3 : 2);
      done.push(Plotly.react(els.nodeType, [{type: 'heatmap', x, y, z: nt, zmin: -0.5, zmax: present.length - 0.5,
        colorscale: discreteScale(present.map((t) => t[1])), hovertemplate: hover('type %{z} (0 FEM, 1 PD, 2 PD scheme 2 only)'),
        colorbar: {tickvals: present.map((_, i) => i), ticktext: present.map((t) => t[0]), len: 0.9}, name: 'node type'}],
      layout(`node type${pts.values.hasScheme2 ? ': scheme 1 and scheme 2 typings' : ''} · ${pts.title}`), CONFIG));
      els.nodeType.dataset.points = String(count(nt));
      els.nodeType.dataset.pd = String(nt.filter((v) => v === 1 || v === 3).length);
      els.nodeType.dataset.pdScheme2 = String(nt.filter((v) => v === 1 || v === 2).length);
    }
    const d2 = pts.values.logD2;
    if (d2) {
      const fin = d2.filter((v) => v !== null && Number.isFinite(v));
      const lo = fin.length ? Math.min(...fin) : 0, hi = fin.length ? Math.max(...fin) : 1;
      done.push(Plotly.react(els.D2, [{type: 'heatmap', x, y, z: d2, zmin: Math.max(lo, hi - 12), zmax: hi, colorscale: 'Viridis',
        hovertemplate: hover('log10 D² %{z:.3f}'), colorbar: {title: {text: 'log10 D²'}, len: 0.9}, name: 'log10 D2'}],
      layout(`log10 D²(u) · ${pts.title}`), CONFIG));
      els.D2.dataset.points = String(count(d2));
      els.D2.dataset.skipped = String(d2.length - count(d2));
    }
    return Promise.all(done);
  }

  // ---------- the card ----------
  function card(jobId, history) {
    history = (history || []).filter((s) => s && typeof s === 'object');
    const root = h('div', {class: 'card', id: 'fields'}, h('h3', {}, 'Fields'));
    const status = h('div', {class: 'muted small', id: 'fields-status'}, 'loading the stored fields…');
    root.appendChild(status);
    load(jobId, history, root, status).catch((e) => {
      status.replaceChildren(h('div', {class: 'error-box', id: 'fields-error'}, `fields: ${e.message || e}`));
    });
    return root;
  }

  async function load(jobId, history, root, status) {
    let idx;
    try {
      idx = await getJSON(`/v1/jobs/${jobId}/fields`);
    } catch (e) {
      if (e.status !== 404) throw e;
      // A result without stored fields (a file written before issue 15): the history plots only.
      const curves = h('div', {class: 'plots', id: 'field-curves'});
      const ld = loadDisplacementPlot(curves, history, null), tip = crackTipPlot(curves, history, Infinity);
      if (!ld && !tip) { root.remove(); return; }
      status.replaceChildren(h('span', {id: 'fields-none'}, `no stored fields (${e.message}); from the history:`));
      root.appendChild(curves);
      return;
    }
    const steps = (idx.steps || []).slice().sort((a, b) => a.step - b.step);
    root.dataset.dim = String(idx.dim);
    root.dataset.nodes = String(idx.nodes);
    root.dataset.steps = String(steps.length);
    const haveLib = steps.length ? await loadPlotly() : false;
    const slider = h('input', {type: 'range', id: 'field-step', min: 0, max: Math.max(0, steps.length - 1), step: 1, value: Math.max(0, steps.length - 1)});
    const label = h('span', {id: 'field-step-label', class: 'mono'});
    const threshold = h('input', {type: 'number', id: 'field-threshold', min: 0, max: 1, step: 'any', value: 0.5, class: 'mono', title: 'default: 0.5, or half the largest damage of the step where that is below 1'});
    const sectionAxis = h('select', {id: 'section-axis'}, AXES.map((a) => h('option', {value: a}, `${a} = const`)));
    const sectionPos = h('input', {type: 'range', id: 'section-pos', min: 0, max: 0, step: 1, value: 0});
    const sectionLabel = h('span', {id: 'section-label', class: 'mono small'});
    const maps = h('div', {class: 'plots', id: 'field-maps'});
    const els = {damage: h('div', {class: 'fieldmap', id: 'field-damage', 'data-field': 'damage'}),
      nodeType: h('div', {class: 'fieldmap', id: 'field-node-type', 'data-field': 'node_type'}),
      D2: h('div', {class: 'fieldmap', id: 'field-D2', 'data-field': 'D2'}),
      surface: h('div', {class: 'fieldmap', id: 'field-3d', 'data-field': 'damage'})};
    const curves = h('div', {class: 'plots', id: 'field-curves'});
    const info = h('div', {class: 'small muted', id: 'fields-info'});
    const controls = h('div', {class: 'row field-controls'},
      h('label', {}, 'snapshot step ', slider), label,
      idx.dim === 3 ? [h('label', {}, ' crack surface: damage > ', threshold), h('label', {}, ' section ', sectionAxis, sectionPos), sectionLabel] : null);
    status.replaceChildren(`${idx.dim}D · ${idx.nodes} nodes · ${idx.cells || 0} cells · ${steps.length} stored snapshot step(s)` +
      (steps.length ? `: ${steps.map((s) => s.step).join(', ')}` : ''));
    if (!steps.length) {
      root.appendChild(h('p', {class: 'muted', id: 'fields-none'}, 'This run stored no snapshot steps (add "snapshots": {"every": N} or {"steps": [...]} to the spec).'));
    } else {
      root.appendChild(controls);
    }
    if (steps.length && !haveLib) {
      root.appendChild(h('div', {class: 'notice', id: 'fields-nolib'},
        'The field maps need plotly.js (served as vendor/plotly.min.js), which this build of ccmpd does not include. ',
        'Install it with `npm ci` in web-static/vendor (configuring with npm on the PATH does it), then rebuild; ',
        'see docs/dashboard.md. The history plots below do not need it.'));
    } else if (steps.length) {
      if (idx.dim === 3) maps.append(els.surface, els.damage, els.nodeType, els.D2);
      else maps.append(els.damage, els.nodeType, els.D2);
      root.appendChild(maps);
    }
    root.append(info, curves);

    const stepAt = () => steps[Number(slider.value)] || null;
    const drawCurves = () => {
      const s = stepAt();
      curves.replaceChildren();
      loadDisplacementPlot(curves, history, s ? s.step : null);
      crackTipPlot(curves, history, s ? s.step : Infinity);
    };
    const setLabel = () => {
      const s = stepAt();
      label.textContent = s ? `step ${s.step} (${Number(slider.value) + 1} of ${steps.length}) · load ${fmt(s.load)}` : '';
      label.dataset.step = s ? String(s.step) : '';
    };
    setLabel();
    drawCurves();
    if (!haveLib || !steps.length) return;

    // Node coordinates once; the fields of each step on demand (cached).
    const dim = idx.dim;
    const binary = dim === 3;  // 3D: every node (the crack surface must not be decimated away)
    const coords = await fetchField(jobId, 'coordinates', null, binary ? {binary: true} : {maxPoints: MAX_POINTS_2D});
    const crow = new Map();  // node index -> coordinate row (decimated coordinates)
    if (coords.nodes) coords.nodes.forEach((n, r) => crow.set(n, r));
    const coordOf = (node, c) => {
      const r = coords.nodes ? crow.get(node) : node;
      return r === undefined ? NaN : coords.data[r * cols(coords) + c];
    };
    const cache = new Map();
    const getStep = (s) => {
      if (!cache.has(s.step)) {
        const has = (n) => !Array.isArray(s.fields) || s.fields.includes(n);
        const opts = binary ? {binary: true} : {maxPoints: MAX_POINTS_2D};
        const want = ['damage', 'node_type', 'node_type_scheme2', 'D2'].filter(has);
        cache.set(s.step, Promise.all(want.map((n) => fetchField(jobId, n, s.step, opts).then((f) => [n, f])))
          .then((list) => Object.fromEntries(list)).catch((e) => { cache.delete(s.step); throw e; }));
      }
      return cache.get(s.step);
    };

    // 3D: the tensor grid's planes for sections.
    let planes = null;
    if (dim === 3) {
      planes = AXES.map((_, a) => {
        const vals = new Set();
        for (let r = 0; r < rows(coords); r++) vals.add(coords.data[r * cols(coords) + a]);
        return [...vals].sort((p, q) => p - q);
      });
      const setAxis = () => {
        const a = AXES.indexOf(sectionAxis.value);
        sectionPos.max = String(planes[a].length - 1);
        sectionPos.value = String(Math.floor((planes[a].length - 1) / 2));
      };
      sectionAxis.value = 'z';
      setAxis();
      sectionAxis.addEventListener('change', () => { setAxis(); redraw(); });
      sectionPos.addEventListener('input', () => redraw());
      threshold.addEventListener('change', () => { threshold.dataset.user = '1'; redraw(); });
    }

    let seq = 0;
    const redraw = async () => {
      const my = ++seq;
      const s = stepAt();
      const f = await getStep(s);
      if (my !== seq) return;  // the slider moved on
      const fieldRow = (name) => f[name];
      const dm = fieldRow('damage'), t1 = fieldRow('node_type'), t2 = fieldRow('node_type_scheme2'), d2 = fieldRow('D2');
      const base = dm || t1 || d2;
      const n = rows(base);
      const nodeOf = (fld, r) => (fld.nodes ? fld.nodes[r] : r);
      // Rows of every field are the same nodes (same decimation); checked on the first one.
      const tipPts = history.filter((q) => Array.isArray(q.crack_tip) && q.step <= s.step);
      let pts, labels, tip = null;
      if (dim !== 3) {
        const x = new Array(n), y = new Array(n);
        for (let r = 0; r < n; r++) { const nd = nodeOf(base, r); x[r] = coordOf(nd, 0); y[r] = coordOf(nd, 1); }
        pts = {x, y, title: `step ${s.step}`, values: {}};
        labels = ['x', 'y'];
        tip = {x: tipPts.map((q) => q.crack_tip[0]), y: tipPts.map((q) => q.crack_tip[1])};
      } else {
        const a = AXES.indexOf(sectionAxis.value), plane = planes[a][Number(sectionPos.value)];
        const [b, c] = [0, 1, 2].filter((k) => k !== a);
        const sel = [];
        for (let r = 0; r < n; r++) if (coordOf(nodeOf(base, r), a) === plane) sel.push(r);
        pts = {x: sel.map((r) => coordOf(nodeOf(base, r), b)), y: sel.map((r) => coordOf(nodeOf(base, r), c)),
          title: `step ${s.step}, section ${AXES[a]} = ${fmt(plane)}`, values: {}, sel};
        labels = [AXES[b], AXES[c]];
        sectionLabel.textContent = `${AXES[a]} = ${fmt(plane)} (${sel.length} nodes)`;
      }
      const pick = (fld, fn) => {
        if (!fld) return null;
        const out = [];
        const rs = pts.sel || null;
        const m = rs ? rs.length : n;
        for (let i = 0; i < m; i++) { const r = rs ? rs[i] : i; out.push(fn(fld.data[r * cols(fld)], r)); }
        return out;
      };
      pts.values.damage = pick(dm, (v) => v);
      pts.values.nodeType = t1 ? pick(t1, (v, r) => nodeTypeCode(v, t2 ? t2.data[r] : undefined)) : null;
      pts.values.hasScheme2 = !!t2;
      pts.values.logD2 = pick(d2, (v) => (v > 0 && Number.isFinite(v) ? Math.log10(v) : null));
      const jobs = [drawMaps(els, pts, labels, tip)];
      if (dim === 3 && dm) {
        // Until the user sets one: 0.5, or half the step's largest damage where that is below 1
        // (a run with a few broken bonds, e.g. the tiny Brokenshire test, has damage ≈ 0.05).
        if (!threshold.dataset.user) {
          let mx = 0;
          for (let r = 0; r < rows(dm); r++) if (dm.data[r] > mx) mx = dm.data[r];
          threshold.value = String(mx >= 1 || mx === 0 ? 0.5 : Number((mx / 2).toPrecision(2)));
        }
        jobs.push(drawSurface(els.surface, coords, coordOf, dm, Number(threshold.value), s));
      }
      await Promise.all(jobs);
      if (my !== seq) return;
      for (const e of Object.values(els)) e.dataset.step = String(s.step);
      maps.dataset.step = String(s.step);
      maps.dataset.nodes = String(n);
      info.textContent = `step ${s.step}: ${n} node(s) per map` + (base.nodes ? ` (decimated by the server from ${idx.nodes}; max_points ${MAX_POINTS_2D})` : '') +
        '; scroll or drag to zoom, hover a cell for its value';
    };

    let timer = null;
    slider.addEventListener('input', () => {
      setLabel();
      drawCurves();
      clearTimeout(timer);
      timer = setTimeout(() => redraw().catch((e) => { info.replaceChildren(h('span', {class: 'error-text'}, `fields: ${e.message}`)); }), 60);
    });
    await redraw();
  }

  function drawSurface(el, coords, coordOf, dm, threshold, s) {
    const x = [], y = [], z = [], v = [];
    const n = rows(dm);
    let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let r = 0; r < rows(coords); r++)
      for (let a = 0; a < 3; a++) {
        const c = coords.data[r * cols(coords) + a];
        if (c < lo[a]) lo[a] = c;
        if (c > hi[a]) hi[a] = c;
      }
    for (let r = 0; r < n; r++) {
      const d = dm.data[r];
      if (!(d > threshold)) continue;
      const nd = dm.nodes ? dm.nodes[r] : r;
      x.push(coordOf(nd, 0)); y.push(coordOf(nd, 1)); z.push(coordOf(nd, 2)); v.push(d);
    }
    // The prism's bounding box as twelve edges.
    const bx = [], by = [], bz = [];
    const corner = (i) => [i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]];
    for (const [i, j] of [[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]]) {
      const p = corner(i), q = corner(j);
      bx.push(p[0], q[0], null); by.push(p[1], q[1], null); bz.push(p[2], q[2], null);
    }
    el.dataset.points = String(x.length);
    el.dataset.threshold = String(threshold);
    const span = hi.map((h2, a) => Math.max(1e-12, h2 - lo[a])), m = Math.max(...span);
    return Plotly.react(el, [
      {type: 'scatter3d', mode: 'markers', x, y, z, name: `damage > ${threshold}`,
        marker: {size: 4, color: v, cmin: 0, cmax: Math.max(threshold * 1.01, ...v), colorscale: DAMAGE_SCALE, colorbar: {title: {text: 'damage'}, len: 0.8}},
        hovertemplate: 'x %{x:.4g}<br>y %{y:.4g}<br>z %{z:.4g}<br>damage %{marker.color:.3f}<extra></extra>'},
      {type: 'scatter3d', mode: 'lines', x: bx, y: by, z: bz, name: 'specimen', line: {color: '#8a94a6', width: 2}, hoverinfo: 'skip'}],
    {title: {text: `crack surface: ${x.length} nodes with damage > ${threshold} · step ${s.step}`, font: {size: 14}, x: 0.02},
      width: 1340, height: 560, margin: {l: 0, r: 0, t: 40, b: 0}, showlegend: true, legend: {x: 0.02, y: 0.92},
      scene: {aspectmode: 'manual', aspectratio: {x: span[0] / m * 2, y: span[1] / m * 2, z: span[2] / m * 2},
        xaxis: {range: [lo[0], hi[0]]}, yaxis: {range: [lo[1], hi[1]]}, zaxis: {range: [lo[2], hi[2]]},
        camera: {eye: {x: 1.1, y: -1.6, z: 1.0}}}}, CONFIG);
  }

  window.Fields = {card, loadDisplacementPlot, crackTipPlot, loadPlotly};
})();
