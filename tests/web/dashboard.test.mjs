// The dashboard in a real headless browser: Debian's chromium driven by playwright-core (no browser
// download). Started by tests/web/run.sh with a server holding a finished table 3 study (STUDY), a
// plate2d job (PLATE_JOB) and a small crack run (CRACK_JOB). Expected counts come from the study
// file and the API, never from constants.
import {describe, it, before, after} from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import {chromium} from 'playwright-core';

const BASE = process.env.BASE_URL;
const SRC = process.env.SOURCE_DIR;
const STUDY = process.env.STUDY;
const PLATE = process.env.PLATE_JOB;
const CRACK = process.env.CRACK_JOB;
const BROKEN = process.env.BROKEN_JOB;  // a tiny brokenshire run (3D) with snapshots
const SWITCHING = process.env.SWITCHING_STUDY;  // scheme 1 and "e_r" points of a small crack spec
const SHOTS = process.env.SCREENSHOTS || os.tmpdir();
assert.ok(BASE && SRC && STUDY && PLATE && CRACK && BROKEN && SWITCHING, 'run through tests/web/run.sh');

const api = async (p, opts) => {
  const r = await fetch(BASE + p, opts);
  const body = await r.json();
  return {status: r.status, body};
};

let browser, context, page;
const consoleErrors = [];

describe('ccmpd dashboard', () => {
  before(async () => {
    browser = await chromium.launch({
      executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
      headless: true,
      args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
        '--disable-sync', '--disable-quic', '--no-first-run'],  // playwright adds a fresh, temporary profile
    });
    context = await browser.newContext({viewport: {width: 1400, height: 1000}});
    // Loopback only: refuse anything that is not the test server.
    await context.route('**/*', (route) => (route.request().url().startsWith(BASE) ? route.continue() : route.abort()));
    page = await context.newPage();
    // 4xx answers are expected (the bad-spec tests); chromium logs each as a console error.
    page.on('console', (m) => { if (m.type() === 'error' && !m.text().startsWith('Failed to load resource')) consoleErrors.push(m.text()); });
    page.on('pageerror', (e) => consoleErrors.push(String(e)));
  });

  after(async () => {
    if (browser) await browser.close();
  });

  it('lists the study with its status counts and progress', async () => {
    const {body: st} = await api(`/v1/studies/${STUDY}`);
    await page.goto(BASE + '/');
    const row = page.locator(`#study-table tr[data-study="${STUDY}"]`);
    await row.waitFor();
    assert.equal(await row.locator('[data-count="succeeded"]').textContent(), `${st.counts.succeeded} succeeded`);
    assert.equal(await row.locator('.progress').getAttribute('data-progress'), '100');
    // The jobs list holds the study's jobs and the two single jobs.
    for (const p of st.points) await page.locator(`#job-table tr[data-job="${p.job}"]`).waitFor();
    await page.locator(`#job-table tr[data-job="${PLATE}"]`).waitFor();
  });

  it('the study list updates live, without reloading', async () => {
    await page.goto(BASE + '/');
    await page.locator(`#study-table tr[data-study="${STUDY}"]`).waitFor();
    await page.evaluate(() => { window.__noReload = true; });
    const doc = fs.readFileSync(path.join(SRC, 'jobs/studies/table2.json'), 'utf8');
    const {status, body} = await api('/v1/studies', {method: 'POST', headers: {'Content-Type': 'application/json'}, body: doc});
    assert.equal(status, 202);
    const row = page.locator(`#study-table tr[data-study="${body.id}"]`);
    await row.waitFor();
    await row.locator('.progress[data-progress="100"]').waitFor({timeout: 120000});
    const {body: st} = await api(`/v1/studies/${body.id}`);
    assert.equal(st.done, true);
    assert.equal(await row.locator('[data-count="succeeded"]').textContent(), `${st.counts.succeeded} succeeded`);
    assert.equal(await page.evaluate(() => window.__noReload), true, 'the list updated in place');
    await page.screenshot({path: path.join(SHOTS, 'home.png'), fullPage: true});
  });

  it('study view: points table and plots with the right number of points', async () => {
    const study = JSON.parse(fs.readFileSync(path.join(SRC, 'jobs/studies/table3.json'), 'utf8'));
    const npoints = Object.values(study.sweep)[0].length;
    const {body: rep} = await api(`/v1/studies/${STUDY}/report`);
    assert.equal(rep.points.length, npoints);
    const ok = rep.points.filter((p) => p.status === 'succeeded');
    assert.equal(ok.length, npoints, 'every table 3 point succeeded');

    await page.goto(`${BASE}/#/study/${STUDY}`);
    await page.locator('#plot-er-delta svg').waitFor();
    assert.equal(await page.locator('#points-table tbody tr').count(), npoints);
    assert.equal(await page.locator('#points-table a.h5-link').count(), npoints);
    const circles = async (id) => page.locator(`#${id} circle.pt`).count();
    const positive = ok.filter((p) => p.e_r[0] > 0).length;
    assert.equal(await circles('plot-er-delta'), positive);
    assert.equal(await page.locator('#plot-er-delta').getAttribute('data-points'), String(positive));
    const ms = new Set(ok.map((p) => p.m));
    if (ms.size > 1) assert.equal(await circles('plot-er-m'), positive);
    assert.equal(await circles('plot-er-time'), ok.filter((p) => p.e_r[0] > 0 && p.wall_s > 0).length);

    // |ΣF| against δ at m = 3 with the report's fitted slope beside the theory's (2 in 1D).
    assert.ok(rep.convergence.length >= 1, 'table 3 has a δ-convergence group');
    const fit = rep.convergence[0];
    assert.equal(await circles('plot-convergence'), fit.points.length);
    assert.equal(await page.locator('#plot-convergence path.line').count(), 2 * rep.convergence.length);
    const caption = await page.locator('#plot-convergence figcaption').textContent();
    assert.ok(caption.includes(`fitted slope ${fit.slope.toFixed(3)} (theory ${fit.theory})`), caption);
    assert.equal(fit.theory, 2);

    // The plotted points sit where their values say: larger δ further right (log axis).
    const xs = await page.locator('#plot-convergence circle.pt').evaluateAll((cs) => cs.map((c) => Number(c.getAttribute('cx'))));
    const order = fit.horizon.map((d, i) => [d, xs[i]]).sort((a, b) => a[0] - b[0]);
    for (let i = 1; i < order.length; i++) assert.ok(order[i][1] > order[i - 1][1], `cx grows with δ: ${JSON.stringify(order)}`);

    // Download links answer.
    const csvHref = await page.locator('#csv-link').getAttribute('href');
    const csv = await (await fetch(BASE + csvHref)).text();
    assert.equal(csv.split('\n').filter((l) => l && !l.startsWith('#')).length, npoints + 1);
    const h5Href = await page.locator('#points-table a.h5-link').first().getAttribute('href');
    const h5 = await fetch(BASE + h5Href);
    assert.equal(h5.status, 200);
    assert.equal(Buffer.from(await h5.arrayBuffer()).subarray(1, 4).toString(), 'HDF');

    await page.screenshot({path: path.join(SHOTS, 'study.png'), fullPage: true});
  });

  // ---------- the e_r trade-off of a switching study ----------
  // What the view must draw, from the report: the adaptive points (not scheme 1: it is the
  // reference) and the two reference points, where e_r after cracking is positive.
  const tradeOffExpected = async () => {
    const {body: rep} = await api(`/v1/studies/${SWITCHING}/report`);
    assert.equal(rep.counts.succeeded, rep.points.length, 'every switching point succeeded');
    const t = rep.trade_off;
    assert.ok(t, 'the report has a trade_off section');
    const shown = (p) => p.e_r_mean > 0;
    const points = t.points.filter((p) => p.scheme !== 'scheme1' && shown(p));
    const refs = (typing) => t.references.filter((r) => r.typing === typing && shown(r));
    assert.ok(points.length >= 2, 'two "e_r" points');
    assert.equal(refs('scheme1').length, 1);
    assert.equal(refs('scheme2').length, 1);
    return {t, groups: {points, scheme1: refs('scheme1'), scheme2: refs('scheme2')}};
  };

  it('switching study: the trade-off plots e_r after cracking against PD nodes and wall time', async (t) => {
    const {t: trade, groups} = await tradeOffExpected();
    await page.goto(`${BASE}/#/study/${SWITCHING}`);
    await page.locator('#trade-off-table').waitFor();
    assert.equal(await page.locator('#trade-off-table tbody tr').count(), trade.points.length + trade.references.length);
    assert.equal(await page.locator('#trade-off-table tr[data-kind="reference"]').count(), trade.references.length);
    if (!(await plotlyBuiltIn())) {
      await page.locator('#trade-off-nolib').waitFor();
      t.skip('this build has no plotly.js: the SVG fallback is checked below');
      return;
    }
    for (const [id, key] of [['trade-off-pd', 'pd_nodes'], ['trade-off-wall', 'wall_s']]) {
      await page.locator(`#${id}[data-drawn="plotly"]`).waitFor({timeout: 30000});
      // One trace per group, holding exactly the report's numbers; plotly drew one marker for each.
      const traces = await page.locator(`#${id}`).evaluate((gd) => gd.data.map((d) => ({meta: d.meta, x: d.x, y: d.y, text: d.text})));
      assert.deepEqual(traces.map((d) => d.meta), ['points', 'scheme1', 'scheme2'], id);
      for (const d of traces) {
        const want = groups[d.meta];
        assert.deepEqual(d.x, want.map((p) => p[key]), `${id} ${d.meta} x`);
        assert.deepEqual(d.y, want.map((p) => p.e_r_mean), `${id} ${d.meta} y`);
        for (const [i, p] of want.entries()) assert.ok(d.text[i].includes(p.label), `${id}: label ${d.text[i]} names ${p.label}`);
      }
      const total = groups.points.length + groups.scheme1.length + groups.scheme2.length;
      assert.equal(await page.locator(`#${id} .scatterlayer .trace .points path.point`).count(), total, `${id}: markers drawn`);
      assert.equal(await page.locator(`#${id}`).evaluate((gd) => gd.layout.yaxis.type), 'log');
    }
    await page.locator('#trade-off').screenshot({path: path.join(SHOTS, 'tradeoff.png')});
  });

  it('switching study without plotly.js: a notice and the same points as SVG', async () => {
    const {groups} = await tradeOffExpected();
    const block = (route) => route.fulfill({status: 404, contentType: 'application/problem+json', body: '{"status":404}'});
    await page.route(`${BASE}/vendor/plotly.min.js`, block);
    await page.goto(`${BASE}/#/study/${SWITCHING}`);
    await page.reload();
    await page.locator('#trade-off-nolib').waitFor();
    assert.ok((await page.locator('#trade-off-nolib').textContent()).includes('plotly.js'));
    for (const id of ['trade-off-pd', 'trade-off-wall']) {
      await page.locator(`#${id} svg`).waitFor();
      for (const [g, name] of [['points', 'adaptive points'], ['scheme1', 'scheme 1 (reference)'], ['scheme2', 'scheme 2 (reference)']])
        assert.equal(await page.locator(`#${id} g.series[data-name="${name}"] circle.pt`).count(), groups[g].length, `${id} ${g}`);
    }
    // Larger PD nodes further right: the points sit where the report says.
    const xs = await page.locator('#trade-off-pd g.series[data-name="adaptive points"] circle.pt').evaluateAll((cs) => cs.map((c) => Number(c.getAttribute('cx'))));
    const order = groups.points.map((p, i) => [p.pd_nodes, xs[i]]).sort((a, b) => a[0] - b[0]);
    for (let i = 1; i < order.length; i++) assert.ok(order[i][0] === order[i - 1][0] || order[i][1] > order[i - 1][1], JSON.stringify(order));
    await page.unroute(`${BASE}/vendor/plotly.min.js`, block);
  });

  it('job view: resolved spec, result and the out-of-balance map of a plate2d run', async () => {
    const {body: job} = await api(`/v1/jobs/${PLATE}`);
    assert.equal(job.status, 'succeeded');
    await page.goto(`${BASE}/#/job/${PLATE}`);
    await page.locator('#plot-nodemap svg').waitFor();
    assert.equal(await page.locator('#plot-nodemap').getAttribute('data-nodes'), String(job.result.nodes));
    assert.equal(await page.locator('#plot-nodemap line.interface').count(), job.result.interfaces.length);
    assert.equal(await page.locator('#interface-table tbody tr').count(), job.result.interfaces.length);
    // The map is plate2d's per-node out-of-balance map b: one coloured cell per node with b != 0.
    const {body: nodes} = await api(`/v1/jobs/${PLATE}/nodes`);
    assert.equal(nodes.out_of_balance.length, 2 * job.result.nodes);
    let nonzero = 0;
    for (let i = 0; i < job.result.nodes; i++) if (nodes.out_of_balance[2 * i] !== 0 || nodes.out_of_balance[2 * i + 1] !== 0) nonzero++;
    assert.ok(nonzero > 0);
    assert.equal(await page.locator('#plot-nodemap').getAttribute('data-source'), 'out_of_balance');
    assert.equal(await page.locator('#plot-nodemap').getAttribute('data-coloured'), String(nonzero));
    assert.equal(await page.locator('#plot-nodemap rect.node.hot').count(), nonzero);
    const spec = JSON.parse(await page.locator('#job-spec').textContent());
    assert.deepEqual(spec.grid, job.result.spec.grid);
    const er = await page.locator('#result-table tr[data-key="e_r"] td').textContent();
    assert.ok(er.length > 0);
    await page.screenshot({path: path.join(SHOTS, 'job-plate2d.png'), fullPage: true});
  });

  it('crack run: per-step e_r of scheme 1 and scheme 2', async () => {
    const {body: job} = await api(`/v1/jobs/${CRACK}`);
    // A crack run through the service (its resolved spec keeps integral numbers integers, so the
    // engine's schema accepts /loading/steps and the other integer keys).
    assert.equal(job.status, 'succeeded', job.error);
    const {body: hist} = await api(`/v1/jobs/${CRACK}/history`);
    assert.ok(hist.history.length > 0);
    const expected = (scheme) => hist.history.filter((s) => s.e_r && s.e_r[scheme] > 0).length;
    await page.goto(`${BASE}/#/job/${CRACK}`);
    await page.locator('#plot-job-history svg').waitFor();
    for (const scheme of ['scheme1', 'scheme2']) {
      const n = await page.locator(`#plot-job-history g.series[data-name="${scheme}"] circle.pt`).count();
      assert.equal(n, expected(scheme), scheme);
    }
  });

  it('crack run from the engine: the job view plots e_r per step for both schemes', async () => {
    // The job and history documents are the service's format around a real `ccmpd run` result of
    // the same spec, served by a route stub (the service cannot run it yet: see the test above).
    const result = JSON.parse(fs.readFileSync(process.env.CRACK_RESULT, 'utf8'));
    assert.ok(Array.isArray(result.history) && result.history.length > 0);
    const id = 'j900001';
    const job = {id, status: 'succeeded', progress: 1, stage: 'done', scene: result.scene, attempts: 1, created_at: 1, finished_at: 2,
      result, run: {wall_s: 1, cpu_s: 1, max_rss_kb: 1024}, links: {self: `/v1/jobs/${id}`, history: `/v1/jobs/${id}/history`}};
    const stub = async (route) => {
      const u = new URL(route.request().url()).pathname;
      const body = u.endsWith('/history') ? {id, status: 'succeeded', history: result.history, attempts: []}
        : u.endsWith('/spec') ? {id, spec: result.spec} : u.endsWith('/nodes') ? {id, dim: 2, coordinates: [], reactions: []} : job;
      await route.fulfill({status: 200, contentType: 'application/json', body: JSON.stringify(body)});
    };
    await page.route(`${BASE}/v1/jobs/${id}**`, stub);
    await page.goto(`${BASE}/#/job/${id}`);
    await page.locator('#plot-job-history svg').waitFor();
    for (const scheme of ['scheme1', 'scheme2']) {
      const expected = result.history.filter((st) => st.e_r && st.e_r[scheme] > 0).length;
      assert.ok(expected > 0, scheme);
      assert.equal(await page.locator(`#plot-job-history g.series[data-name="${scheme}"] circle.pt`).count(), expected, scheme);
    }
    await page.screenshot({path: path.join(SHOTS, 'job-crack.png'), fullPage: true});
    await page.unroute(`${BASE}/v1/jobs/${id}**`, stub);
  });

  // ---------- field views (issue 15) ----------
  // Whether this build embeds plotly.js (web-static/vendor, from npm); without it the job view must
  // say so instead of drawing maps (checked below either way).
  const plotlyBuiltIn = async () => (await fetch(`${BASE}/vendor/plotly.min.js`)).status === 200;
  const field = async (job, name, step, extra) => {
    const q = new URLSearchParams(Object.assign(step === null ? {} : {step: String(step)}, extra || {}));
    const r = await api(`/v1/jobs/${job}/fields/${name}?${q}`);
    assert.equal(r.status, 200, `${name} step ${step}: ${JSON.stringify(r.body).slice(0, 200)}`);
    return r.body;
  };
  // The non-empty cells plotly computed for a heatmap (its calcdata), i.e. what it drew.
  const drawnCells = (sel) => page.locator(sel).evaluate((gd) => {
    const z = gd.calcdata[0][0].z;
    let n = 0;
    for (const row of z) for (const v of row) if (v !== null && v !== undefined && Number.isFinite(v)) n++;
    return n;
  });
  const MAX_POINTS_2D = 250000;  // web-static/fields.js

  it('the embedded plotly.js is the one npm installed', async () => {
    const lib = path.join(SRC, 'web-static/vendor/node_modules/plotly.js-dist-min/plotly.min.js');
    const r = await fetch(`${BASE}/vendor/plotly.min.js`);
    if (!fs.existsSync(lib)) { assert.equal(r.status, 404); return; }
    assert.equal(r.status, 200);
    assert.equal(r.headers.get('content-type'), 'application/javascript; charset=utf-8');  // not compressed (web.cpp)
    // A browser's Accept-Encoding must not make the server brotli-compress 4.8 MB on every page load.
    const t0 = Date.now();
    const br = await fetch(`${BASE}/vendor/plotly.min.js`, {headers: {'Accept-Encoding': 'gzip, deflate, br'}});
    await br.arrayBuffer();
    assert.equal(br.headers.get('content-encoding'), null);
    assert.ok(Date.now() - t0 < 10000, `served in ${Date.now() - t0} ms`);
    assert.ok(Buffer.from(await r.arrayBuffer()).equals(fs.readFileSync(lib)), 'served bytes equal node_modules');
  });

  it('crack run: maps of damage, node type and log10 D2 with the right number of cells, and the step slider', async (t) => {
    const {body: idx} = await api(`/v1/jobs/${CRACK}/fields`);
    assert.equal(idx.dim, 2);
    const spec = JSON.parse(fs.readFileSync(path.join(SRC, 'tests/web/specs/crack_small.json'), 'utf8'));
    const steps = idx.steps.map((s) => s.step);
    for (const s of spec.snapshots.steps) assert.ok(steps.includes(s), `snapshot step ${s} stored: ${steps}`);
    assert.ok(steps.length >= 2);
    await page.goto(`${BASE}/#/job/${CRACK}`);
    if (!(await plotlyBuiltIn())) {
      await page.locator('#fields-nolib').waitFor();
      t.skip('this build has no plotly.js (web-static/vendor not installed)');
      return;
    }
    const last = steps[steps.length - 1], first = steps[0];
    await page.locator(`#field-maps[data-step="${last}"]`).waitFor({timeout: 30000});
    assert.equal(await page.locator('#field-step-label').getAttribute('data-step'), String(last));
    // One drawn cell per node the endpoint serves for that step (all of them, or the decimated set).
    const dmg = await field(CRACK, 'damage', last, {max_points: MAX_POINTS_2D});
    const rows = dmg.shape[0];
    assert.equal(rows, Array.isArray(dmg.nodes) ? dmg.nodes.length : idx.nodes);
    for (const id of ['field-damage', 'field-node-type']) {
      assert.equal(await page.locator(`#${id}`).getAttribute('data-points'), String(rows), id);
      assert.equal(await drawnCells(`#${id}`), rows, `${id}: plotly's cells`);
    }
    const d2 = await field(CRACK, 'D2', last, {max_points: MAX_POINTS_2D});
    const positive = d2.data.filter((v) => v > 0).length;
    assert.ok(positive > 0);
    assert.equal(await page.locator('#field-D2').getAttribute('data-points'), String(positive));
    assert.equal(await drawnCells('#field-D2'), positive);
    // Both typings: the PD nodes of scheme 1 and of scheme 2 as the endpoint has them.
    const t1 = await field(CRACK, 'node_type', last, {max_points: MAX_POINTS_2D});
    assert.equal(await page.locator('#field-node-type').getAttribute('data-pd'), String(t1.data.filter((v) => v > 0.5).length));
    if (idx.steps.find((s) => s.step === last).fields.includes('node_type_scheme2')) {
      const t2 = await field(CRACK, 'node_type_scheme2', last, {max_points: MAX_POINTS_2D});
      assert.equal(await page.locator('#field-node-type').getAttribute('data-pd-scheme2'), String(t2.data.filter((v) => v > 0.5).length));
    }
    await page.locator('#field-damage').screenshot({path: path.join(SHOTS, 'field-damage.png')});
    await page.locator('#field-node-type').screenshot({path: path.join(SHOTS, 'field-node-type.png')});
    await page.locator('#field-D2').screenshot({path: path.join(SHOTS, 'field-D2.png')});

    // The slider: to the first stored step; the label, the fetched fields and the maps follow.
    const fetched = [];
    const onRequest = (r) => { if (r.url().includes(`/v1/jobs/${CRACK}/fields/`)) fetched.push(new URL(r.url())); };
    page.on('request', onRequest);
    const zBefore = await page.locator('#field-node-type').evaluate((gd) => JSON.stringify(gd.data[0].z));
    await page.locator('#field-step').fill('0');
    assert.equal(await page.locator('#field-step-label').getAttribute('data-step'), String(first));
    assert.ok((await page.locator('#field-step-label').textContent()).startsWith(`step ${first} `));
    await page.locator(`#field-maps[data-step="${first}"]`).waitFor({timeout: 30000});
    page.off('request', onRequest);
    for (const name of ['damage', 'node_type', 'D2'])
      assert.ok(fetched.some((u) => u.pathname.endsWith(`/fields/${name}`) && u.searchParams.get('step') === String(first)), `${name} of step ${first} fetched`);
    const dmg0 = await field(CRACK, 'damage', first, {max_points: MAX_POINTS_2D});
    assert.equal(await page.locator('#field-damage').getAttribute('data-points'), String(dmg0.shape[0]));
    const t10 = await field(CRACK, 'node_type', first, {max_points: MAX_POINTS_2D});
    const zAfter = await page.locator('#field-node-type').evaluate((gd) => JSON.stringify(gd.data[0].z));
    if (JSON.stringify(t10.data) !== JSON.stringify(t1.data)) assert.notEqual(zAfter, zBefore, 'the node-type map changed with the step');
    // The crack tip path drawn on the damage map holds the steps up to the shown one.
    const tipSteps = (await api(`/v1/jobs/${CRACK}/history`)).body.history.filter((s) => Array.isArray(s.crack_tip) && s.step <= first).length;
    assert.equal(await page.locator('#field-damage').evaluate((gd) => (gd.data[1] ? gd.data[1].x.length : 0)), tipSteps);
    await page.locator('#field-step').fill(String(steps.length - 1));
    await page.locator(`#field-maps[data-step="${last}"]`).waitFor({timeout: 30000});
    await page.locator('#fields').screenshot({path: path.join(SHOTS, 'fields-2d.png')});
  });

  it('crack run: load-displacement curve, crack tip path and the per-scheme e_r of the summary', async () => {
    const {body: job} = await api(`/v1/jobs/${CRACK}`);
    assert.equal(job.status, 'succeeded', job.error);
    const {body: hist} = await api(`/v1/jobs/${CRACK}/history`);
    await page.goto(`${BASE}/#/job/${CRACK}`);
    await page.locator('#plot-load-displacement svg').waitFor();
    const ld = hist.history.filter((s) => typeof s.u_C === 'number' && typeof s.F_C === 'number').length;
    assert.equal(ld, hist.history.length);
    assert.equal(await page.locator('#plot-load-displacement g.series[data-name="F_C"] circle.pt').count(), ld);
    const tips = hist.history.filter((s) => Array.isArray(s.crack_tip)).length;
    assert.ok(tips > 0);
    assert.equal(await page.locator('#plot-crack-tip g.series[data-name="crack tip"] circle.pt').count(), tips);
    // The summary's e_r per scheme (e_r of (89)/(91) for the scheme 1 and scheme 2 typings).
    const schemes = job.summary.e_r_schemes;
    assert.ok(schemes && schemes.scheme1 && schemes.scheme2, `e_r_schemes in the summary: ${JSON.stringify(job.summary)}`);
    for (const [k, v] of Object.entries(schemes)) {
      const row = page.locator(`#result-table tr[data-key="e_r_schemes.${k}"]`);
      await row.waitFor();
      assert.equal(await row.getAttribute('data-last'), String(v.last), k);
      assert.equal(await row.getAttribute('data-max'), String(v.max), k);
    }
    await page.locator('#result-table').screenshot({path: path.join(SHOTS, 'result-schemes.png')});
  });

  it('brokenshire run: the crack surface in 3D and sections', async (t) => {
    const {body: job} = await api(`/v1/jobs/${BROKEN}`);
    assert.equal(job.status, 'succeeded', job.error);
    const {body: idx} = await api(`/v1/jobs/${BROKEN}/fields`);
    assert.equal(idx.dim, 3);
    assert.ok(idx.steps.length >= 1);
    await page.goto(`${BASE}/#/job/${BROKEN}`);
    if (!(await plotlyBuiltIn())) { await page.locator('#fields-nolib').waitFor(); t.skip('no plotly.js in this build'); return; }
    const last = idx.steps[idx.steps.length - 1].step;
    await page.locator(`#field-maps[data-step="${last}"]`).waitFor({timeout: 60000});
    const dmg = await field(BROKEN, 'damage', last, {});
    const threshold = Number(await page.locator('#field-threshold').inputValue());
    const above = dmg.data.filter((v) => v > threshold).length;
    assert.ok(above > 0, 'the tiny run has damaged nodes');
    assert.equal(await page.locator('#field-3d').getAttribute('data-points'), String(above));
    assert.equal(await page.locator('#field-3d').evaluate((gd) => gd.data[0].x.length), above);
    // A section: one cell per node of the plane.
    const coords = await field(BROKEN, 'coordinates', null, {});
    const axis = await page.locator('#section-axis').inputValue();
    const a = ['x', 'y', 'z'].indexOf(axis);
    const planes = [...new Set(Array.from({length: coords.shape[0]}, (_, r) => coords.data[r * 3 + a]))].sort((p, q) => p - q);
    const plane = planes[Number(await page.locator('#section-pos').inputValue())];
    const inPlane = Array.from({length: coords.shape[0]}, (_, r) => coords.data[r * 3 + a]).filter((v) => v === plane).length;
    assert.equal(await page.locator('#field-damage').getAttribute('data-points'), String(inPlane));
    assert.equal(await drawnCells('#field-damage'), inPlane);
    await page.locator('#field-3d').screenshot({path: path.join(SHOTS, 'field-3d.png')});
    await page.locator('#fields').screenshot({path: path.join(SHOTS, 'fields-3d.png')});
  });

  it('without plotly.js the field view says so and the rest of the job view still draws', async () => {
    const block = (route) => route.fulfill({status: 404, contentType: 'application/problem+json', body: '{"status":404}'});
    await page.route(`${BASE}/vendor/plotly.min.js`, block);
    await page.goto(`${BASE}/#/job/${CRACK}`);
    await page.reload();
    await page.locator('#fields-nolib').waitFor();
    assert.ok((await page.locator('#fields-nolib').textContent()).includes('plotly.js'));
    assert.equal(await page.locator('#field-maps').count(), 0);
    await page.locator('#plot-load-displacement svg').waitFor();
    await page.locator('#plot-job-history svg').waitFor();
    await page.locator('#fields').screenshot({path: path.join(SHOTS, 'fields-nolib.png')});
    await page.unroute(`${BASE}/vendor/plotly.min.js`, block);
  });

  it('a job submitted through the form runs to completion and shows up', async () => {
    await page.goto(`${BASE}/#/submit`);
    await page.locator('#example-select option[value="jobs/bar1d/case_a.json"]').waitFor({state: 'attached'});
    await page.selectOption('#example-select', 'jobs/bar1d/case_a.json');
    await page.locator('#field-tree').waitFor();
    // Edit one field in the field tree: a new spec, so a new job.
    const E = page.locator('input[data-pointer="/material/E"]');
    await E.fill('2');
    await E.dispatchEvent('change');
    assert.equal(JSON.parse(await page.locator('#spec-text').inputValue()).material.E, 2);
    await page.evaluate(() => { window.__noReload = true; });
    await page.click('#submit-button');
    await page.locator('#submit-ok').waitFor();
    await page.waitForURL(/#\/job\/j\d+$/);
    const id = page.url().split('/').pop();
    await page.locator('#job-head [data-status="succeeded"]').waitFor({timeout: 120000});
    assert.equal(await page.evaluate(() => window.__noReload), true, 'the page updated in place');
    const {body: job} = await api(`/v1/jobs/${id}`);
    assert.equal(job.status, 'succeeded');
    assert.equal(job.result.spec.material.E, 2);
    await page.locator('#result-table').waitFor();
    await page.click('nav a[href="#/"]');
    await page.locator(`#job-table tr[data-job="${id}"] [data-status="succeeded"]`).waitFor();
  });

  it('a bad spec shows its error at the offending field', async () => {
    await page.goto(`${BASE}/#/submit`);
    await page.locator('#example-select option[value="jobs/bar1d/case_a.json"]').waitFor({state: 'attached'});
    await page.selectOption('#example-select', 'jobs/bar1d/case_a.json');
    const dx = page.locator('input[data-pointer="/grid/dx"]');
    await dx.fill('-1');
    await dx.dispatchEvent('change');
    const bad = JSON.parse(await page.locator('#spec-text').inputValue());
    const {status, body: prob} = await api('/v1/jobs', {method: 'POST', headers: {'Content-Type': 'application/json'}, body: JSON.stringify(bad)});
    assert.equal(status, 422);
    assert.equal(prob.pointer, '/grid/dx');
    await page.click('#submit-button');
    await page.locator('#submit-error').waitFor();
    const field = page.locator('.field[data-pointer="/grid/dx"]');
    await field.locator('.field-error').waitFor();
    assert.ok(await field.evaluate((f) => f.classList.contains('invalid')));
    assert.ok((await field.locator('.field-error').textContent()).includes(prob.errors[0].detail));
    // ... and the key and value are selected in the text, on the line the message names.
    const sel = await page.locator('#spec-text').evaluate((t) => ({text: t.value.slice(t.selectionStart, t.selectionEnd),
      line: t.value.slice(0, t.selectionStart).split('\n').length}));
    assert.match(sel.text, /^"dx"\s*:\s*-1$/);
    assert.equal(await field.locator('.field-error').getAttribute('data-line'), String(sel.line));
    await page.screenshot({path: path.join(SHOTS, 'submit-error.png'), fullPage: true});
  });

  it('a bad study value shows its error at the sweep entry', async () => {
    await page.goto(`${BASE}/#/submit`);
    await page.locator('#example-select option[value="jobs/studies/table3.json"]').waitFor({state: 'attached'});
    await page.selectOption('#example-select', 'jobs/studies/table3.json');
    const v = page.locator('input[data-pointer="/sweep/~1grid~1dx/2"]');
    await v.fill('-0.25');
    await v.dispatchEvent('change');
    await page.click('#submit-button');
    const field = page.locator('.field[data-pointer="/sweep/~1grid~1dx/2"]');
    await field.locator('.field-error').waitFor();
    assert.ok(await field.evaluate((f) => f.classList.contains('invalid')));
  });

  it('logged no script errors', () => {
    assert.deepEqual(consoleErrors, []);
  });
});
