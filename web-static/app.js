// ccmpd dashboard: a single page over the study service's /v1 API (docs/dashboard.md).
// Views (location.hash): #/ studies and jobs, #/study/s1, #/job/j1, #/submit. Every view polls the
// API and redraws in place when the answer changed; nothing reloads the page.
(function () {
  'use strict';
  const fmt = Plot.fmt;
  const RESOLUTION_KEYS = ['/horizon', '/m', '/grid/dx', '/grid/resolution'];
  const AXES = ['x', 'y', 'z'];
  const $view = document.getElementById('view');

  // ---------- helpers ----------
  const h = Plot.h;

  class ApiError extends Error {
    constructor(status, problem) {
      super((problem && (problem.detail || problem.title)) || `HTTP ${status}`);
      this.status = status;
      this.problem = problem;
    }
  }

  async function api(path, opts) {
    const res = await fetch(path, Object.assign({headers: {'Accept': 'application/json'}}, opts || {}));
    const text = await res.text();
    let body = null;
    try { body = text ? JSON.parse(text) : null; } catch (e) { body = {detail: text}; }
    if (!res.ok) throw new ApiError(res.status, body);
    return body;
  }

  // replaceChildren without the nulls and falses of conditional parts.
  function put(el, ...kids) { el.replaceChildren(...kids.flat().filter((k) => k !== null && k !== undefined && k !== false)); }

  function badge(status) { return h('span', {class: `badge st-${status}`, 'data-status': status}, status); }

  function progressBar(frac, label) {
    const pct = Math.round(Math.max(0, Math.min(1, frac || 0)) * 100);
    return h('div', {class: 'progress', title: label || `${pct}%`, 'data-progress': String(pct)},
      h('div', {class: 'bar', style: `width:${pct}%`}), h('span', {class: 'pct'}, label || `${pct}%`));
  }

  function countsView(counts) {
    return h('span', {class: 'counts'}, Object.entries(counts || {}).filter(([, n]) => n > 0)
      .map(([s, n]) => h('span', {class: `badge st-${s}`, 'data-count': s}, `${n} ${s}`)));
  }

  function vec(v) {
    if (Array.isArray(v)) return v.map(fmt).join(', ');
    return fmt(v);
  }

  function norm(v) { return Array.isArray(v) ? Math.hypot(...v.map(Number)) : Math.abs(Number(v)); }

  function when(t) { return t ? new Date(t * 1000).toLocaleString() : ''; }

  function jobLink(id) { return h('a', {href: `#/job/${id}`, class: 'job-link'}, id); }

  function errorBox(e) { return h('div', {class: 'error-box'}, String(e && e.message ? e.message : e)); }

  // A poller calls fn now and again every `every(result)` ms until stopped.
  function poller(fn, every) {
    let stopped = false, timer = null;
    const tick = async () => {
      let again = 1500;
      try {
        const r = await fn();
        again = every ? every(r) : 1500;
        document.body.classList.remove('offline');
      } catch (e) {
        document.body.classList.add('offline');
        console.error(e);
      }
      if (!stopped && again) timer = setTimeout(tick, again);
    };
    tick();
    return {stop() { stopped = true; clearTimeout(timer); }};
  }

  // ---------- study list (home) ----------
  function homeView() {
    const studies = h('section', {id: 'studies'}, h('h2', {}, 'Studies'), h('p', {class: 'muted'}, 'loading…'));
    const jobs = h('section', {id: 'jobs'}, h('h2', {}, 'Jobs'));
    $view.replaceChildren(studies, jobs);
    let last = '';
    return poller(async () => {
      const [s, j] = await Promise.all([api('/v1/studies'), allJobs()]);
      const key = JSON.stringify([s, j]);
      if (key === last) return;
      last = key;
      studies.replaceChildren(h('h2', {}, 'Studies'), studyTable(s.studies));
      jobs.replaceChildren(h('h2', {}, 'Jobs'), jobTable(j.slice().reverse()));
    }, () => 1500);
  }

  async function allJobs() {
    let out = [], cursor = null;
    for (let page = 0; page < 20; page++) {
      const r = await api('/v1/jobs?limit=500' + (cursor ? `&cursor=${cursor}` : ''));
      out = out.concat(r.jobs);
      if (!r.next_cursor) break;
      cursor = r.next_cursor;
    }
    return out;
  }

  function studyTable(list) {
    if (!list.length) return h('p', {class: 'muted'}, 'No studies yet. ', h('a', {href: '#/submit'}, 'Submit one'), '.');
    return h('table', {class: 'list', id: 'study-table'},
      h('thead', {}, h('tr', {}, ['study', 'name', 'scene', 'sweep', 'points', 'status', 'progress', 'created'].map((t) => h('th', {}, t)))),
      h('tbody', {}, list.map((s) => h('tr', {'data-study': s.id},
        h('td', {}, h('a', {href: `#/study/${s.id}`}, s.id)),
        h('td', {}, s.name || '', s.description ? h('div', {class: 'muted small'}, s.description.slice(0, 120) + (s.description.length > 120 ? '…' : '')) : null),
        h('td', {}, s.scene || ''),
        h('td', {class: 'mono small'}, (s.sweep_keys || []).join(' ') + ` (${s.mode})`),
        h('td', {class: 'num'}, s.points),
        h('td', {}, countsView(s.counts)),
        h('td', {}, progressBar(s.progress)),
        h('td', {class: 'small'}, when(s.created_at))))));
  }

  function jobTable(list) {
    if (!list.length) return h('p', {class: 'muted'}, 'No jobs yet.');
    return h('table', {class: 'list', id: 'job-table'},
      h('thead', {}, h('tr', {}, ['job', 'scene', 'status', 'progress', 'e_r', 'wall s', 'created'].map((t) => h('th', {}, t)))),
      h('tbody', {}, list.slice(0, 200).map((j) => h('tr', {'data-job': j.id, title: j.error || null},
        h('td', {}, jobLink(j.id)),
        h('td', {}, j.scene),
        h('td', {}, badge(j.status)),
        h('td', {}, j.status === 'running' ? progressBar(j.progress, j.stage) : ''),
        h('td', {class: 'num', title: schemeEntries(j.summary).length ? 'e_r per typing (scheme 1, scheme 2), last step' : null}, jobErText(j)),
        h('td', {class: 'num'}, j.run ? fmt(j.run.wall_s) : ''),
        h('td', {class: 'small'}, when(j.created_at))))));
  }

  // ---------- study view ----------
  function studyView(id) {
    const head = h('section', {id: 'study-head'}, h('h2', {}, `Study ${id}`));
    const table = h('section', {id: 'study-points'});
    const plots = h('section', {id: 'study-plots', class: 'plots'});
    $view.replaceChildren(head, table, plots);
    const histories = {};
    let last = '';
    return poller(async () => {
      const [st, rep] = await Promise.all([api(`/v1/studies/${id}`), api(`/v1/studies/${id}/report`)]);
      for (const p of rep.points) {
        if (p.status === 'succeeded' && !(p.job in histories)) {
          try { histories[p.job] = (await api(`/v1/jobs/${p.job}/history`)).history || []; } catch (e) { histories[p.job] = []; }
        }
      }
      const key = JSON.stringify([st, rep, Object.keys(histories)]);
      if (key !== last) {
        last = key;
        renderStudy(head, table, plots, st, rep, histories);
      }
      return st.done;
    }, (done) => (done ? 5000 : 1000));
  }

  function renderStudy(head, table, plots, st, rep, histories) {
    const n = st.points.length;
    const finished = st.points.filter((p) => ['succeeded', 'failed', 'cancelled'].includes(p.status)).length;
    const running = st.points.filter((p) => p.status === 'running').reduce((a, p) => a + (p.progress || 0), 0);
    const csv = `/v1/studies/${st.id}/report?format=csv`;
    put(head,
      h('h2', {}, `Study ${st.id} `, h('span', {class: 'muted'}, st.name || '')),
      h('div', {class: 'row'}, countsView(st.counts), progressBar(n ? (finished + running) / n : 1, `${finished}/${n} done`),
        h('span', {class: 'state', id: 'study-state', 'data-done': String(st.done)}, st.done ? 'done' : 'running…')),
      h('div', {class: 'links'}, 'Download: ',
        h('a', {href: csv, id: 'csv-link', download: `${st.id}.csv`}, 'report CSV'), ' · ',
        h('a', {href: `/v1/studies/${st.id}/report`, id: 'json-link'}, 'report JSON'),
        st.done ? null : h('span', {}, ' · ', h('button', {id: 'cancel-study', onclick: async () => {
          await api(`/v1/studies/${st.id}/cancel`, {method: 'POST'});
        }}, 'cancel study'))));

    const keys = rep.sweep_keys || [];
    const dim = Math.max(1, rep.dim || 1);
    const comps = (q) => Array.from({length: dim}, (_, c) => `${q}${dim > 1 ? '_' + AXES[c] : ''}`);
    const cols = ['point', ...keys, 'job', 'status', 'horizon', 'm', 'dx', 'nodes', ...comps('e_r'), '|ΣF|', 'wall s', 'cpu s', 'peak MB', 'HDF5'];
    table.replaceChildren(h('h3', {}, 'Points'), h('table', {class: 'list', id: 'points-table'},
      h('thead', {}, h('tr', {}, cols.map((c) => h('th', {class: 'mono'}, c)))),
      h('tbody', {}, rep.points.map((p) => {
        const sp = st.points.find((q) => q.point === p.point) || {};
        return h('tr', {'data-point': p.point, 'data-status': p.status},
          h('td', {class: 'num'}, p.point),
          keys.map((k) => h('td', {class: 'num'}, fmt(p.values[k]))),
          h('td', {}, jobLink(p.job)),
          h('td', {}, badge(p.status), p.status === 'running' ? progressBar(sp.progress) : null,
            p.error ? h('div', {class: 'small error-text'}, p.error.slice(0, 160)) : null),
          h('td', {class: 'num'}, fmt(p.horizon)), h('td', {class: 'num'}, fmt(p.m)), h('td', {class: 'num'}, fmt(p.dx)),
          h('td', {class: 'num'}, fmt(p.nodes)),
          Array.from({length: dim}, (_, c) => h('td', {class: 'num'}, p.e_r ? fmt(p.e_r[c]) : '')),
          h('td', {class: 'num'}, p.sum_F ? fmt(norm(p.sum_F)) : ''),
          h('td', {class: 'num'}, fmt(p.wall_s)), h('td', {class: 'num'}, fmt(p.cpu_s)),
          h('td', {class: 'num'}, p.max_rss_kb ? fmt(p.max_rss_kb / 1024) : ''),
          h('td', {}, p.status === 'succeeded' ? h('a', {href: `/v1/jobs/${p.job}/result.h5`, class: 'h5-link'}, `${p.job}.h5`) : ''));
      }))));

    plots.replaceChildren();
    if (rep.trade_off) tradeOffCard(plots, rep.trade_off);
    const ok = rep.points.filter((p) => p.status === 'succeeded' && Array.isArray(p.e_r));
    if (!ok.length) { plots.appendChild(h('p', {class: 'muted'}, 'Plots appear as points finish.')); return; }
    const erSeries = (groupOf, xOf, groupName) => {
      const groups = new Map();
      for (const p of ok) {
        const g = groupOf(p);
        if (!groups.has(g)) groups.set(g, []);
        groups.get(g).push(p);
      }
      const out = [];
      for (const [g, members] of groups)
        for (let c = 0; c < dim; c++)
          out.push({name: `${groupName(g)}${dim > 1 ? ` (${AXES[c]})` : ''}`, mode: 'both',
            points: members.map((p) => ({x: xOf(p), y: p.e_r[c], label: `point ${p.point}`}))});
      return out;
    };
    const resolution = keys.some((k) => RESOLUTION_KEYS.includes(k));
    if (rep.trade_off) {
      // Crack runs: the per-component e_r of the final reactions is degenerate (e_r_x = 1 from one
      // pinned x dof); the trade-off above and the per-step e_r per typing below say what matters.
      historyPlot(plots, ok.map((p) => ({label: `p${p.point}`, history: histories[p.job] || []})));
      return;
    }
    if (resolution) {
      Plot.plot(plots, {id: 'plot-er-delta', title: 'e_r against δ', xlabel: 'δ', ylabel: 'e_r', xlog: true, ylog: true,
        series: erSeries((p) => p.m, (p) => p.horizon, (m) => `m = ${fmt(m)}`)});
      const ms = new Set(ok.map((p) => p.m));
      if (ms.size > 1)
        Plot.plot(plots, {id: 'plot-er-m', title: 'e_r against m', xlabel: 'm', ylabel: 'e_r', xlog: true, ylog: true,
          series: erSeries((p) => p.horizon, (p) => p.m, (d) => `δ = ${fmt(d)}`)});
      convergencePlot(plots, rep);
    } else if (keys.length) {
      const k = keys[0];
      const numeric = ok.every((p) => typeof p.values[k] === 'number');
      Plot.plot(plots, {id: 'plot-er-param', title: `e_r against ${k}`, xlabel: numeric ? k : 'point', ylabel: 'e_r', ylog: true,
        series: erSeries(() => 'all', (p) => (numeric ? p.values[k] : p.point), () => (dim > 1 ? 'e_r' : ''))});
    }
    Plot.plot(plots, {id: 'plot-er-time', title: 'error against run time', xlabel: 'wall s', ylabel: 'e_r', xlog: true, ylog: true,
      series: Array.from({length: dim}, (_, c) => ({name: dim > 1 ? `e_r_${AXES[c]}` : '', mode: 'points',
        points: ok.map((p) => ({x: p.wall_s, y: p.e_r[c], label: `point ${p.point}`}))}))});
    historyPlot(plots, ok.map((p) => ({label: `p${p.point}`, history: histories[p.job] || []})));
  }

  // ---------- the e_r trade-off of a switching study (crack scenes) ----------
  // The report's trade_off: e_r after cracking of each point's own typing (the mean over the steps
  // from the first broken bond on; the whisker reaches the max) against its final PD nodes and its
  // wall time. One marker per adaptive point, labelled by scheme and target; the scheme 1 and scheme 2
  // typings of the scheme 1 runs as distinct reference markers. Drawn with plotly.js where the build
  // has it, otherwise as SVG (plot.js) under a notice.
  const TRADE = {
    points: {name: 'adaptive points', symbol: 'circle', color: '#1f77b4', size: 10},
    scheme1: {name: 'scheme 1 (reference)', symbol: 'square', color: '#d62728', size: 13},
    scheme2: {name: 'scheme 2 (reference)', symbol: 'diamond', color: '#ff7f0e', size: 14},
  };
  const TRADE_AXES = [['pd_nodes', 'final PD nodes', 'trade-off-pd'], ['wall_s', 'wall time [s]', 'trade-off-wall']];

  // Points a log e_r axis can show: e_r > 0 and a finite x (PD nodes, wall s).
  function tradeOffGroups(t) {
    const shown = (p) => typeof p.e_r_mean === 'number' && p.e_r_mean > 0 && Number.isFinite(p.pd_nodes) && Number.isFinite(p.wall_s);
    const refs = (t.references || []).filter(shown);
    return {
      points: (t.points || []).filter((p) => p.scheme !== 'scheme1' && shown(p)).map((p) => Object.assign({text: `p${p.point} ${p.label}`}, p)),
      scheme1: refs.filter((r) => r.typing === 'scheme1').map((r) => Object.assign({text: r.label}, r)),
      scheme2: refs.filter((r) => r.typing === 'scheme2').map((r) => Object.assign({text: r.label}, r)),
    };
  }

  function tradeOffCard(container, t) {
    const groups = tradeOffGroups(t);
    const rows = [...(t.points || []).map((p) => ({kind: 'point', ...p})), ...(t.references || []).map((r) => ({kind: 'reference', ...r}))];
    const card = h('div', {class: 'card trade-off', id: 'trade-off', 'data-points': String(groups.points.length),
      'data-references': String(groups.scheme1.length + groups.scheme2.length)},
      h('h3', {}, 'Trade-off: e_r after cracking against PD nodes and run time'),
      h('table', {class: 'list', id: 'trade-off-table'},
        h('thead', {}, h('tr', {}, ['', 'point', 'job', 'scheme / typing', 'e_r mean', 'e_r max', 'PD nodes', 're-solves', 'target met', 'wall s']
          .map((c) => h('th', {}, c)))),
        h('tbody', {}, rows.map((r) => h('tr', {'data-kind': r.kind, 'data-point': r.point, 'data-typing': r.typing || r.scheme},
          h('td', {}, r.kind === 'reference' ? h('span', {class: 'badge'}, 'reference') : ''),
          h('td', {class: 'num'}, r.point), h('td', {}, jobLink(r.job)), h('td', {}, r.label),
          h('td', {class: 'num'}, fmt(r.e_r_mean)), h('td', {class: 'num'}, fmt(r.e_r_max)), h('td', {class: 'num'}, fmt(r.pd_nodes)),
          h('td', {class: 'num'}, r.adaptive_solves !== undefined ? fmt(r.adaptive_solves) : ''),
          h('td', {class: 'num'}, r.target_met_steps !== undefined ? `${r.target_met_steps} / ${r.coupled_steps}` : ''),
          h('td', {class: 'num', title: r.note || null}, fmt(r.wall_s) + (r.note ? ' *' : '')))))),
      h('p', {class: 'small muted'}, t.what || '', (t.references || []).some((r) => r.note) ? ' · * the scheme 1 run\'s wall time: it solves both typings' : ''));
    const figs = h('div', {class: 'plots', id: 'trade-off-plots'});
    card.appendChild(figs);
    container.appendChild(card);
    const lib = window.Fields && window.Fields.loadPlotly ? window.Fields.loadPlotly() : Promise.resolve(false);
    lib.then((have) => {
      if (!card.isConnected) return;  // redrawn meanwhile
      if (have) {
        for (const [key, title, id] of TRADE_AXES) {
          const el = h('div', {class: 'fieldmap tradeplot', id});
          figs.appendChild(el);
          tradeOffPlotly(el, groups, key, title).then(() => { el.dataset.drawn = 'plotly'; });
        }
        return;
      }
      card.insertBefore(h('div', {class: 'notice', id: 'trade-off-nolib'},
        'The interactive trade-off plots need plotly.js (served as vendor/plotly.min.js), which this build of ccmpd does not include ',
        '(`npm ci` in web-static/vendor, then rebuild; docs/dashboard.md): drawn as static SVG plots without labels instead.'), figs);
      for (const [key, title, id] of TRADE_AXES)
        Plot.plot(figs, {id, title: `e_r after cracking against ${title}`, xlabel: title, ylabel: 'e_r after cracking', ylog: true,
          series: Object.entries(TRADE).map(([g, st]) => ({name: st.name, mode: 'points', color: st.color,
            points: groups[g].map((p) => ({x: p[key], y: p.e_r_mean, label: p.text}))}))}).dataset.drawn = 'svg';
    });
    return card;
  }

  function tradeOffPlotly(el, groups, key, title) {
    const traces = Object.entries(TRADE).filter(([g]) => groups[g].length).map(([g, st]) => {
      const items = groups[g];
      return {type: 'scatter', mode: 'markers+text', name: st.name, meta: g, x: items.map((p) => p[key]), y: items.map((p) => p.e_r_mean),
        text: items.map((p) => p.text), textposition: 'top right', textfont: {size: 11, color: st.color}, cliponaxis: false,
        marker: {symbol: st.symbol, size: st.size, color: st.color, line: {color: '#fff', width: 1}},
        error_y: {type: 'data', symmetric: false, array: items.map((p) => (typeof p.e_r_max === 'number' ? Math.max(0, p.e_r_max - p.e_r_mean) : 0)),
          arrayminus: items.map(() => 0), color: st.color, thickness: 1.2, width: 4},
        customdata: items.map((p) => [p.e_r_max, p.job]),
        hovertemplate: `%{text}<br>e_r mean %{y:.3g}, max %{customdata[0]:.3g}<br>${title} %{x}<br>%{customdata[1]}<extra></extra>`};
    });
    el.dataset.traces = traces.map((t) => `${t.meta}:${t.x.length}`).join(' ');
    // Room on the right for the labels, which plotly's autorange does not count.
    const xs = traces.flatMap((t) => t.x);
    const lo = Math.min(...xs), hi = Math.max(...xs), span = hi - lo || Math.abs(hi) * 0.2 || 1;
    return Plotly.react(el, traces, {
      title: {text: `e_r after cracking against ${title}`, font: {size: 14}}, width: 600, height: 400,
      margin: {l: 70, r: 30, t: 40, b: 50}, xaxis: {title: {text: title}, zeroline: false, range: [lo - 0.1 * span, hi + 0.35 * span]},
      yaxis: {title: {text: 'e_r after cracking (mean; whisker: max)'}, type: 'log'},
      legend: {orientation: 'h', y: -0.2}, showlegend: true}, {displaylogo: false, responsive: false});
  }

  // |ΣF| against δ at fixed m with the report's least-squares line and the theory's slope.
  function convergencePlot(container, rep) {
    const fits = rep.convergence || [];
    if (!fits.length) return;
    const series = [], notes = [];
    fits.forEach((f, i) => {
      const color = Plot.COLORS[i % Plot.COLORS.length];
      const pts = f.horizon.map((d, k) => ({x: d, y: f.abs_sum_F[k], label: `point ${f.points[k]}`}));
      series.push({name: `|ΣF|, m = ${fmt(f.m)}`, mode: 'points', points: pts, color});
      const good = pts.filter((p) => p.x > 0 && p.y > 0);
      if (good.length >= 2) {
        const mx = good.reduce((a, p) => a + Math.log(p.x), 0) / good.length;
        const my = good.reduce((a, p) => a + Math.log(p.y), 0) / good.length;
        const xs = [Math.min(...good.map((p) => p.x)), Math.max(...good.map((p) => p.x))];
        const line = (slope) => xs.map((x) => ({x, y: Math.exp(my + slope * (Math.log(x) - mx))}));
        if (f.slope !== null) series.push({name: `fit: slope ${f.slope.toFixed(3)}`, mode: 'line', points: line(f.slope), color});
        series.push({name: `theory: slope ${f.theory}`, mode: 'line', dash: '5 4', points: line(f.theory), color: '#777'});
      }
      notes.push(`m = ${fmt(f.m)}: fitted slope ${f.slope === null ? 'n/a' : f.slope.toFixed(3)} (theory ${f.theory})`);
    });
    const fig = Plot.plot(container, {id: 'plot-convergence', title: '|ΣF| against δ at fixed m', xlabel: 'δ', ylabel: '|ΣF|',
      xlog: true, ylog: true, series, notes});
    fig.dataset.slope = fits.map((f) => (f.slope === null ? 'n/a' : f.slope.toFixed(3))).join(' ');
    fig.dataset.theory = fits.map((f) => f.theory).join(' ');
  }

  // Per-step e_r of crack runs: scheme 1 and scheme 2, and the run's own typing of an adaptive run
  // ("adaptive" for switching.scheme "e_r", "d2").
  function historyPlot(container, runs, id) {
    const series = [];
    for (const r of runs) {
      const steps = r.history.filter((s) => s && s.e_r && typeof s.e_r === 'object');
      if (!steps.length) continue;
      for (const scheme of ['scheme1', 'scheme2', 'adaptive', 'd2']) {
        const pts = steps.filter((s) => typeof s.e_r[scheme] === 'number').map((s) => ({x: s.step, y: s.e_r[scheme], label: `${r.label} step ${s.step}`}));
        if (pts.length) series.push({name: `${r.label ? r.label + ' ' : ''}${scheme}`, mode: 'both', points: pts, dash: scheme === 'scheme2' ? '4 3' : null});
      }
    }
    if (!series.length) return null;
    return Plot.plot(container, {id: id || 'plot-history', title: 'e_r per load step (crack runs)', xlabel: 'step', ylabel: 'e_r', ylog: true, series});
  }

  // ---------- job view ----------
  function jobView(id) {
    const head = h('section', {id: 'job-head'}, h('h2', {}, `Job ${id}`));
    const body = h('section', {id: 'job-body'});
    $view.replaceChildren(head, body);
    let spec = null, nodes = null, history = null, fields = null, last = '';
    return poller(async () => {
      const job = await api(`/v1/jobs/${id}`);
      if (!spec) spec = (await api(`/v1/jobs/${id}/spec`)).spec;
      const final = ['succeeded', 'failed', 'cancelled'].includes(job.status);
      if (job.status === 'succeeded') {
        if (!history) history = (await api(`/v1/jobs/${id}/history`)).history || [];
        if (!nodes) { try { nodes = await api(`/v1/jobs/${id}/nodes`); } catch (e) { nodes = {coordinates: []}; } }
        // The stored snapshot fields (issue 15): one card per job view, kept across redraws.
        if (!fields && window.Fields) fields = window.Fields.card(job.id, history.length ? history : (job.result && job.result.history) || []);
      }
      const key = JSON.stringify([job, !!spec, !!nodes, !!history]);
      if (key !== last) {
        last = key;
        renderJob(head, body, job, spec, nodes, history, fields);
      }
      return final;
    }, (final) => (final ? 0 : 1000));
  }

  // Per-scheme out-of-balance of crack runs (item 5 of issue 15): the summary's e_r_schemes, the e_r
  // of (89)/(91) for the scheme 1 and scheme 2 typings, last and largest over the steps, in place of
  // the per-component e_r (whose x component is degenerate: one pinned x dof gives e_r_x = 1).
  function schemeEntries(summary) {
    const e = summary && summary.e_r_schemes;
    if (!e || typeof e !== 'object') return [];
    return Object.entries(e).filter(([, v]) => v && typeof v === 'object');
  }

  function schemeText(v) {
    return `last ${fmt(v.last)}${v.last_step !== undefined ? ` (step ${v.last_step})` : ''} · max ${fmt(v.max)}` +
      (v.max_step !== undefined ? ` (step ${v.max_step})` : '');
  }

  function schemeRows(job) {
    return schemeEntries(job.summary).map(([k, v]) => [`e_r_schemes.${k}`, schemeText(v), v]);
  }

  function jobErText(j) {
    const sch = schemeEntries(j.summary);
    if (sch.length) return sch.map(([k, v]) => `${k.replace('scheme', 's')} ${fmt(v.last)}`).join(' · ');
    return j.summary && j.summary.e_r ? vec(j.summary.e_r) : '';
  }

  function renderJob(head, body, job, spec, nodes, history, fields) {
    put(head,
      h('h2', {}, `Job ${job.id} `, badge(job.status), h('span', {class: 'muted'}, ` ${job.scene || ''}`)),
      job.status === 'running' || job.status === 'queued' ? progressBar(job.progress, job.stage || job.status) : null,
      h('div', {class: 'links'},
        job.links && job.links.result_h5 ? [h('a', {href: job.links.result_h5, id: 'h5-link'}, 'result.h5'), ' · '] : null,
        h('a', {href: `/v1/jobs/${job.id}/history`}, 'history JSON'), ' · ',
        h('a', {href: `/v1/jobs/${job.id}`}, 'job JSON'),
        ['queued', 'running'].includes(job.status) ? [' · ', h('button', {id: 'cancel-job', onclick: async () => {
          await api(`/v1/jobs/${job.id}/cancel`, {method: 'POST'});
        }}, 'cancel')] : null),
      job.error ? h('pre', {class: 'error-box', id: 'job-error'}, job.error) : null,
      h('div', {class: 'small muted'}, `attempts ${job.attempts} · created ${when(job.created_at)}` +
        (job.finished_at ? ` · finished ${when(job.finished_at)}` : '') + ` · sha256 ${(job.spec_sha256 || '').slice(0, 12)}`));

    const parts = [];
    const r = job.result;
    if (r) {
      const rows = [['nodes', r.nodes], ['pd_nodes', r.pd_nodes], ['e_r', vec(r.e_r)], ['sum_F', vec(r.sum_F)],
        ['sum_abs_F', vec(r.sum_abs_F)]];
      if (r.F_analytical !== undefined) rows.push(['F_analytical', vec(r.F_analytical)]);
      if (r.gamma !== undefined) rows.push(['gamma', vec(r.gamma)]);
      if (r.horizon !== undefined) rows.push(['horizon', fmt(r.horizon)]);
      for (const row of schemeRows(job)) rows.push(row);
      if (job.run) rows.push(['wall s / cpu s / peak MB', `${fmt(job.run.wall_s)} / ${fmt(job.run.cpu_s)} / ${fmt(job.run.max_rss_kb / 1024)}`]);
      if (r.timings) rows.push(['timings', Object.entries(r.timings).map(([k, v]) => `${k} ${fmt(v)}`).join(', ')]);
      parts.push(h('div', {class: 'card'}, h('h3', {}, 'Result'), h('table', {class: 'kv', id: 'result-table'},
        h('tbody', {}, rows.map(([k, v, o]) => h('tr', {'data-key': k, 'data-last': o ? String(o.last) : null, 'data-max': o ? String(o.max) : null,
          title: o ? 'e_r of (89)/(91) for this typing: the last step and the largest over the steps' : null},
        h('th', {class: 'mono'}, k), h('td', {class: 'num'}, String(v))))))));
      if (Array.isArray(r.interfaces) && r.interfaces.length) parts.push(interfacesCard(r, spec, nodes));
      const hp = h('div', {class: 'card plots'});
      if (historyPlot(hp, [{label: '', history: history || r.history || []}], 'plot-job-history')) parts.push(hp);
    }
    if (fields) parts.push(fields);
    parts.push(h('div', {class: 'card'}, h('h3', {}, 'Resolved spec'), h('pre', {class: 'json', id: 'job-spec'}, JSON.stringify(spec, null, 2))));
    if (r) parts.push(h('details', {class: 'card'}, h('summary', {}, 'Full result document'), h('pre', {class: 'json'}, JSON.stringify(r, null, 2))));
    put(body, parts);
  }

  function interfacesCard(r, spec, nodes) {
    const card = h('div', {class: 'card', id: 'interfaces'}, h('h3', {}, 'Interfaces and out-of-balance'));
    const twoD = r.interfaces.some((i) => Array.isArray(i.extent));
    const cols = twoD ? ['side', 'position', 'normal', 'out_of_balance', 'nodes', 'F_analytical'] : ['position', 'normal', 'tau_num', 't_num', 'F_analytical'];
    card.appendChild(h('table', {class: 'list', id: 'interface-table'},
      h('thead', {}, h('tr', {}, cols.map((c) => h('th', {class: 'mono'}, c)))),
      h('tbody', {}, r.interfaces.map((i) => h('tr', {},
        twoD ? [h('td', {}, i.side || ''), h('td', {class: 'num'}, fmt(i.position)), h('td', {class: 'num'}, vec(i.normal)),
          h('td', {class: 'num'}, vec(i.out_of_balance)), h('td', {class: 'num'}, fmt(i.out_of_balance_nodes)), h('td', {class: 'num'}, vec(i.F_analytical))]
          : [h('td', {class: 'num'}, vec(i.position)), h('td', {class: 'num'}, vec(i.normal)), h('td', {class: 'num'}, vec(i.tau_num)),
            h('td', {class: 'num'}, vec(i.t_num)), h('td', {class: 'num'}, vec(i.F_analytical))])))));
    if (Array.isArray(r.corners) && r.corners.length)
      card.appendChild(h('table', {class: 'list', id: 'corner-table'},
        h('thead', {}, h('tr', {}, ['corner zone', 'position', 'out_of_balance', 'nodes'].map((c) => h('th', {class: 'mono'}, c)))),
        h('tbody', {}, r.corners.map((c) => h('tr', {}, h('td', {}, c.corner), h('td', {class: 'num'}, vec(c.position)),
          h('td', {class: 'num'}, vec(c.out_of_balance)), h('td', {class: 'num'}, fmt(c.nodes)))))));
    const n = nodes && nodes.coordinates ? nodes.coordinates.length / Math.max(1, nodes.dim) : 0;
    if (!n) return card;
    const d = nodes.dim;
    const pts = [];
    // plate2d stores the per-node out-of-balance map b (Σ b = ΣF, zero away from Γ); otherwise F = K u.
    const hasB = Array.isArray(nodes.out_of_balance) && nodes.out_of_balance.length === nodes.reactions.length;
    for (let i = 0; i < n; i++) {
      const F = nodes.reactions.slice(i * d, i * d + d);
      const B = hasB ? nodes.out_of_balance.slice(i * d, i * d + d) : null;
      pts.push({x: nodes.coordinates[i * d], y: d > 1 ? nodes.coordinates[i * d + 1] : 0, v: hasB ? norm(B) : norm(F), F});
    }
    const what = hasB ? 'out-of-balance map |b|' : 'nodal |F| (F = K u)';
    const unit = hasB ? '|b|' : '|F|';
    const dx = spec && spec.grid ? spec.grid.dx : null;
    if (twoD && d === 2) {
      // The interface Γ: each side coloured by its share of ΣF, corner zones as markers.
      const segs = r.interfaces.map((i) => {
        const horizontal = Math.abs(i.normal[1]) > 0.5;
        const [a, b] = i.extent;
        return horizontal ? {x1: a, y1: i.position, x2: b, y2: i.position, label: `${i.side} ${vec(i.out_of_balance)}`, value: vec(i.out_of_balance)}
          : {x1: i.position, y1: a, x2: i.position, y2: b, label: `${i.side} ${vec(i.out_of_balance)}`, value: vec(i.out_of_balance)};
      });
      const markers = (r.corners || []).map((c) => ({x: c.position[0], y: c.position[1], label: c.corner, value: vec(c.out_of_balance)}));
      const maps = h('div', {class: 'plots'});
      card.appendChild(maps);
      const fig = Plot.nodeMap(maps, {id: 'plot-nodemap', title: `${what} and Γ (whole plate)`,
        nodes: pts, dx, segments: segs, markers, unit, notes: [`all ${n} nodes; grey: ${unit} = 0; labels: out_of_balance (x, y) per side`]});
      fig.dataset.source = hasB ? 'out_of_balance' : 'reactions';
      const X = r.interfaces.map((i) => i.position);
      const lo = [Math.min(...r.interfaces.filter((i) => Math.abs(i.normal[0]) > 0.5).map((i) => i.position)),
        Math.min(...r.interfaces.filter((i) => Math.abs(i.normal[1]) > 0.5).map((i) => i.position))];
      const hi = [Math.max(...r.interfaces.filter((i) => Math.abs(i.normal[0]) > 0.5).map((i) => i.position)),
        Math.max(...r.interfaces.filter((i) => Math.abs(i.normal[1]) > 0.5).map((i) => i.position))];
      const pad = (r.horizon || 0) + 3 * (dx || 0);
      if (X.length && lo.every(Number.isFinite) && hi.every(Number.isFinite))
        Plot.nodeMap(maps, {id: 'plot-nodemap-zoom', title: `${what}: the band around Γ (δ + 3 dx)`, nodes: pts, dx, segments: segs, markers, unit,
          crop: {x0: lo[0] - pad, x1: hi[0] + pad, y0: lo[1] - pad, y1: hi[1] + pad},
          notes: ['same colour scale; hover a side or a corner for its out_of_balance']});
    } else {
      const pd = spec && spec.pd_region ? [spec.pd_region.min[0], spec.pd_region.max[0]] : null;
      const tol = 1e-9 * (dx || 1);
      const isPd = (x) => pd && x >= pd[0] - tol && x <= pd[1] + tol;
      const series = [
        {name: 'FEM nodes', mode: 'points', points: pts.filter((p) => !isPd(p.x)).map((p) => ({x: p.x, y: p.F[0]}))},
        {name: 'PD nodes', mode: 'points', points: pts.filter((p) => isPd(p.x)).map((p) => ({x: p.x, y: p.F[0]}))}];
      const ys = pts.map((p) => p.F[0]);
      const lo = Math.min(...ys), hi = Math.max(...ys);
      r.interfaces.forEach((i, k) => {
        const x = Array.isArray(i.position) ? i.position[0] : i.position;
        series.push({name: k ? '' : 'interfaces', mode: 'line', dash: '3 3', color: '#999', points: [{x, y: lo}, {x, y: hi}]});
      });
      Plot.plot(card, {id: 'plot-reactions', title: 'nodal reactions F = K u (out-of-balance at the interfaces)', xlabel: 'x', ylabel: 'F',
        series, notes: [`${n} nodes`]});
    }
    return card;
  }

  // ---------- submit ----------
  function encodePointerToken(k) { return String(k).replace(/~/g, '~0').replace(/\//g, '~1'); }

  // The document as a tree of fields; each leaf is an input bound to its JSON Pointer.
  function fieldTree(doc, onChange) {
    const root = h('div', {class: 'tree', id: 'field-tree'});
    const walk = (value, pointer, key, parent) => {
      const row = h('div', {class: 'field', 'data-pointer': pointer});
      const label = key === null ? null : h('span', {class: 'key mono'}, String(key));
      if (value !== null && typeof value === 'object') {
        row.classList.add('branch');
        row.appendChild(h('div', {class: 'branch-head'}, label, h('span', {class: 'muted small'}, Array.isArray(value) ? ` [${value.length}]` : ' {…}')));
        const kids = h('div', {class: 'children'});
        for (const [k, v] of Object.entries(value)) walk(v, `${pointer}/${encodePointerToken(k)}`, Array.isArray(value) ? Number(k) : k, kids);
        row.appendChild(kids);
      } else {
        const input = h('input', {class: 'mono', value: typeof value === 'string' ? value : JSON.stringify(value), 'data-pointer': pointer,
          'data-type': value === null ? 'null' : typeof value, spellcheck: 'false'});
        input.addEventListener('change', () => onChange(pointer, input));
        row.appendChild(h('label', {class: 'leaf'}, label, input));
      }
      parent.appendChild(row);
    };
    walk(doc, '', null, root);
    return root;
  }

  // Where each JSON Pointer's value (and, in objects, its key) starts and ends in valid JSON text.
  function pointerOffsets(text) {
    const map = new Map();
    let i = 0;
    const ws = () => { while (i < text.length && /\s/.test(text[i])) i++; };
    const str = () => {
      const s0 = i++;
      while (i < text.length && text[i] !== '"') i += text[i] === '\\' ? 2 : 1;
      i++;
      return JSON.parse(text.slice(s0, i));
    };
    const value = (ptr, key) => {
      ws();
      const start = i;
      if (text[i] === '{') {
        i++; ws();
        if (text[i] === '}') i++;
        else for (;;) {
          ws();
          const ks = i, k = str();
          ws(); i++;  // ':'
          value(`${ptr}/${encodePointerToken(k)}`, ks);
          ws();
          if (text[i++] !== ',') break;
        }
      } else if (text[i] === '[') {
        i++; ws();
        if (text[i] === ']') i++;
        else for (let n = 0; ; n++) {
          value(`${ptr}/${n}`, null);
          ws();
          if (text[i++] !== ',') break;
        }
      } else if (text[i] === '"') str();
      else while (i < text.length && !/[,\]\}\s]/.test(text[i])) i++;
      map.set(ptr, {start, end: i, key});
    };
    value('', null);
    return map;
  }

  function setPointer(doc, pointer, value) {
    const parts = pointer.split('/').slice(1).map((t) => t.replace(/~1/g, '/').replace(/~0/g, '~'));
    let o = doc;
    for (let i = 0; i < parts.length - 1; i++) o = o[Array.isArray(o) ? Number(parts[i]) : parts[i]];
    const last = parts[parts.length - 1];
    o[Array.isArray(o) ? Number(last) : last] = value;
  }

  function submitView() {
    const examples = h('select', {id: 'example-select'}, h('option', {value: ''}, '— start from an example in jobs/ —'));
    const text = h('textarea', {id: 'spec-text', rows: 24, spellcheck: 'false', placeholder: 'Paste a spec (one job) or a study ({"base", "sweep", "mode"}) as JSON'});
    const kind = h('span', {id: 'doc-kind', class: 'muted'});
    const force = h('input', {type: 'checkbox', id: 'force'});
    const status = h('div', {id: 'submit-status'});
    const treeBox = h('div', {id: 'tree-box'});
    let list = [];
    let errors = [];

    const parse = () => {
      try { return {doc: JSON.parse(text.value)}; } catch (e) { return {error: e.message}; }
    };
    const isStudy = (d) => d && typeof d === 'object' && !Array.isArray(d) && 'base' in d && 'sweep' in d;
    const redraw = () => {
      const p = parse();
      if (p.error) {
        kind.textContent = text.value.trim() ? 'not valid JSON' : '';
        treeBox.replaceChildren(text.value.trim() ? h('div', {class: 'field-error', 'data-pointer': ''}, `JSON: ${p.error}`) : '');
        return;
      }
      kind.textContent = isStudy(p.doc) ? 'a study (POST /v1/studies)' : 'a spec (POST /v1/jobs)';
      treeBox.replaceChildren(fieldTree(p.doc, (pointer, input) => {
        const cur = parse();
        if (cur.error) return;
        let v = input.value;
        const t = input.dataset.type;
        if (t !== 'string') { try { v = JSON.parse(v); } catch (e) { /* keep the text */ } }
        setPointer(cur.doc, pointer, v);
        text.value = JSON.stringify(cur.doc, null, 2);
        errors = [];
        redraw();
      }));
      showErrors();
    };
    // Each error goes to the field its pointer names, or to the nearest field above it (a missing key).
    const showErrors = () => {
      let offsets = null;
      try { offsets = pointerOffsets(text.value); } catch (e) { offsets = null; }
      const where = (ptr) => {
        for (let p = ptr; offsets; p = p.slice(0, p.lastIndexOf('/'))) {
          if (offsets.has(p)) return offsets.get(p);
          if (p === '') break;
        }
        return null;
      };
      treeBox.querySelectorAll('.field-error').forEach((e) => e.remove());
      treeBox.querySelectorAll('.field.invalid').forEach((e) => e.classList.remove('invalid'));
      for (const err of errors) {
        let ptr = err.pointer || '';
        let row = null;
        for (;;) {
          row = [...treeBox.querySelectorAll('.field')].find((f) => f.dataset.pointer === ptr);
          if (row || ptr === '') break;
          ptr = ptr.slice(0, ptr.lastIndexOf('/'));
        }
        const at = where(err.pointer || '');
        const line = at ? text.value.slice(0, at.key ?? at.start).split('\n').length : null;
        const msg = h('div', {class: 'field-error', 'data-pointer': err.pointer || '', 'data-line': line},
          h('span', {class: 'mono'}, err.pointer || '(document)'), ': ', err.detail || '', line ? ` (line ${line})` : '');
        if (row) {
          row.classList.add('invalid');
          const anchor = row.querySelector(':scope > label, :scope > .branch-head');
          (anchor || row).after(msg);
          if (err === errors[0] && at) {
            // Select the offending key and value in the text as well.
            text.focus();
            text.setSelectionRange(at.key ?? at.start, at.end);
            const lh = parseFloat(getComputedStyle(text).lineHeight) || 16;
            text.scrollTop = Math.max(0, (line - 3) * lh);
          }
        } else treeBox.prepend(msg);
      }
    };

    examples.addEventListener('change', () => {
      const ex = list.find((e) => e.path === examples.value);
      if (!ex) return;
      text.value = JSON.stringify(ex.doc, null, 2);
      errors = [];
      status.replaceChildren();
      redraw();
    });
    let debounce = null;
    text.addEventListener('input', () => { clearTimeout(debounce); debounce = setTimeout(() => { errors = []; redraw(); }, 300); });

    const submit = async (ev) => {
      ev.preventDefault();
      const p = parse();
      status.replaceChildren();
      if (p.error) { errors = []; redraw(); status.appendChild(errorBox(`not valid JSON: ${p.error}`)); return; }
      const study = isStudy(p.doc);
      const url = (study ? '/v1/studies' : '/v1/jobs') + (force.checked ? '?force=true' : '');
      try {
        const r = await api(url, {method: 'POST', headers: {'Content-Type': 'application/json'}, body: JSON.stringify(p.doc)});
        errors = [];
        redraw();
        const target = study ? `#/study/${r.id}` : `#/job/${r.id}`;
        status.appendChild(h('div', {class: 'ok-box', id: 'submit-ok'}, `Submitted ${r.id}${r.existing ? ' (an equal one already existed)' : ''}: `,
          h('a', {href: target}, `open ${r.id}`)));
        setTimeout(() => { if (location.hash === '#/submit') location.hash = target; }, 600);
      } catch (e) {
        const prob = e.problem || {};
        errors = Array.isArray(prob.errors) && prob.errors.length ? prob.errors : [{pointer: prob.pointer || '', detail: prob.detail || e.message}];
        status.appendChild(h('div', {class: 'error-box', id: 'submit-error'}, `${e.status} ${prob.title || ''}: ${errors.length} error(s), shown at their fields`));
        redraw();
      }
    };

    $view.replaceChildren(h('section', {id: 'submit'}, h('h2', {}, 'Submit a spec or a study'),
      h('form', {id: 'submit-form', onsubmit: submit},
        h('div', {class: 'row'}, examples, kind),
        h('div', {class: 'editor'},
          h('div', {class: 'col'}, text, h('div', {class: 'row'}, h('label', {}, force, ' force a rerun'),
            h('button', {type: 'submit', id: 'submit-button'}, 'Submit'))),
          h('div', {class: 'col'}, h('h3', {}, 'Fields'), treeBox)),
        status)));
    api('/v1/examples').then((r) => {
      list = r.examples;
      for (const k of ['spec', 'study']) {
        const g = h('optgroup', {label: k === 'spec' ? 'specs (one job)' : 'studies'});
        for (const e of list.filter((x) => x.kind === k)) g.appendChild(h('option', {value: e.path}, e.name));
        examples.appendChild(g);
      }
    }).catch((e) => status.appendChild(errorBox(e)));
    return {stop() {}};
  }

  // ---------- router ----------
  let current = null;
  function route() {
    if (current) current.stop();
    const hash = location.hash || '#/';
    let m;
    document.querySelectorAll('nav a').forEach((a) => a.classList.toggle('active', a.getAttribute('href') === hash));
    if ((m = hash.match(/^#\/study\/([^/]+)$/))) current = studyView(decodeURIComponent(m[1]));
    else if ((m = hash.match(/^#\/job\/([^/]+)$/))) current = jobView(decodeURIComponent(m[1]));
    else if (hash === '#/submit') current = submitView();
    else current = homeView();
  }
  window.addEventListener('hashchange', route);
  route();

  // Server health in the header.
  const health = document.getElementById('health');
  poller(async () => {
    try {
      const r = await api('/v1/health');
      health.textContent = `${r.status} · ${r.workers} worker(s) · ${r.code_version}`;
      health.className = 'ok';
    } catch (e) {
      health.textContent = 'server unreachable';
      health.className = 'bad';
    }
  }, () => 5000);
})();
