// raftsweep dashboard: the pages at / (sweeps and calibrations), /sweeps/{id}, /runs/{id}
// and /calibrations/{id}, drawn from the JSON API under /api/v1. No build step and no
// dependencies but the vendored uPlot.
//
// window.raftsweep holds what the page shows (the figure's series, the runs table),
// so a browser test or a user at the console can read the plotted numbers.
'use strict';
(() => {
  const API = '/api/v1';
  const REFRESH_MS = 3000;
  const PALETTE = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#17becf',
    '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22'];
  // Counts: drawn as steps, with integer ticks.
  const INTEGER_METRICS = new Set(['step', 'rejected_steps', 'domains_lo', 'domains_ld',
    'domain_count', 'krylov_iters', 'stokes_solves', 'stokes_iters']);
  const UNITS = {
    t_s: 's', dt_s: 's', perimeter_R: 'R', isoline_length_R: 'R', wall_s: 's',
    max_speed_um_s: 'µm/s', kinetic_energy: 'E₀', energy_ch: 'E₀', energy_total: 'E₀',
  };
  // The solver's own diagnostics, listed apart from the physical observables in the
  // metric menus (which a user compares with microscopy first).
  const DIAGNOSTICS = new Set(['dt_s', 'step', 'rejected_steps', 'krylov_iters', 'wall_s',
    'normal_velocity_l2', 'divergence_l2', 'stokes_solves', 'stokes_iters']);
  // Fills a metric <select>: physical observables, then solver diagnostics, each an
  // <optgroup>, in the order given.
  function fillMetrics(select, metrics, chosen) {
    const group = (label, ms) => el('optgroup', { label },
      ms.map((m) => el('option', { value: m, selected: m === chosen }, m)));
    const physical = metrics.filter((m) => !DIAGNOSTICS.has(m));
    const solver = metrics.filter((m) => DIAGNOSTICS.has(m));
    select.append(group('physical observables', physical));
    if (solver.length) select.append(group('solver diagnostics', solver));
  }
  const INT_INCRS = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1e3, 2e3, 5e3, 1e4, 2e4, 5e4, 1e5, 1e6];
  const STATES = ['queued', 'running', 'retry_wait', 'succeeded', 'reused', 'failed', 'cancelled'];

  const page = { timer: null };
  window.raftsweep = page;

  // ---- small helpers ----

  function el(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v == null || v === false) continue;
      if (k === 'class') e.className = v;
      else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
      else if (k === 'dataset') Object.assign(e.dataset, v);
      else e.setAttribute(k, v === true ? '' : v);
    }
    for (const kid of kids.flat()) {
      if (kid != null) e.append(kid instanceof Node ? kid : String(kid));
    }
    return e;
  }

  // ---- the bearer token, when the server has tokens ----
  // Asked for on the first 401 and kept for this browser tab only (sessionStorage).
  const TOKEN_KEY = 'raftsweep-token';
  const NO_TOKEN = 'This server needs a token (role read or submit) and none was given: '
    + 'reload the page to enter one (raftsweep-server token create makes one).';
  let tokensRequired = false;
  let declined = false; // the prompt was dismissed: not asked again until a reload
  function authorized(opts) {
    const token = sessionStorage.getItem(TOKEN_KEY);
    if (!token) return opts || {};
    const o = Object.assign({}, opts);
    o.headers = Object.assign({}, o.headers, { Authorization: `Bearer ${token}` });
    return o;
  }
  function askForToken(detail) {
    tokensRequired = true;
    if (declined) return false;
    const t = window.prompt(`This server needs a token (role read or submit).\n${detail || ''}`);
    if (t && t.trim()) {
      sessionStorage.setItem(TOKEN_KEY, t.trim());
      return true;
    }
    declined = true;
    return false;
  }
  // fetch with the token; on a 401 the token is asked for (once for all the calls that
  // were in flight: a token another call got meanwhile is used) and the call repeated.
  async function fetchAuthorized(url, opts) {
    const sent = sessionStorage.getItem(TOKEN_KEY);
    let r = await fetch(url, authorized(opts));
    if (r.status === 401) {
      const p = await r.json().catch(() => ({}));
      const now = sessionStorage.getItem(TOKEN_KEY);
      const fresh = now && now !== sent;
      if (!fresh && !askForToken(p.detail)) throw new Error(NO_TOKEN);
      r = await fetch(url, authorized(opts));
    }
    return r;
  }
  // The readable message of a reply that is not ok (its problem+json title and detail).
  async function failure(r) {
    const p = await r.clone().json().catch(() => null);
    return p && p.title ? p.title + (p.detail ? `: ${p.detail}` : '') : `${r.status} ${r.statusText}`;
  }
  // Download links cannot carry a header: on a server with tokens, fetch the file with
  // the token and save it from memory. The saved copy's own link is marked so that its
  // click is the browser's (unmarked, this handler took it again and nothing was saved).
  // Without tokens the browser streams the file to disk itself.
  document.addEventListener('click', async (ev) => {
    const a = ev.target.closest && ev.target.closest('a[download]');
    if (!a || a.dataset.saved || !(tokensRequired || sessionStorage.getItem(TOKEN_KEY))) return;
    ev.preventDefault();
    const name = a.getAttribute('download') || 'download.csv';
    try {
      const r = await fetchAuthorized(a.href);
      if (!r.ok) throw new Error(await failure(r));
      const url = URL.createObjectURL(await r.blob());
      const tmp = el('a', { href: url, download: name, dataset: { saved: '1' } });
      document.body.append(tmp);
      tmp.click();
      tmp.remove();
      setTimeout(() => URL.revokeObjectURL(url), 60000);
    } catch (e) {
      window.alert(`${name}: ${e.message}`);
    }
  });

  // The message of a reply that is not ok, from its problem+json body (title, detail and
  // the fields named).
  function problemMessage(r, body) {
    let msg = `${r.status} ${r.statusText}`;
    if (body && body.title) {
      msg = body.title + (body.detail ? `: ${body.detail}` : '');
      if (body.errors && body.errors.length) {
        msg += ' — ' + body.errors.slice(0, 12).map((e) => `${e.field}: ${e.reason}`).join('; ');
      }
    }
    return msg;
  }

  async function api(path, opts) {
    const r = await fetchAuthorized(API + path, opts);
    const type = r.headers.get('content-type') || '';
    const body = type.includes('json') ? await r.json() : await r.text();
    if (!r.ok) throw new Error(problemMessage(r, body));
    return body;
  }

  // A reply's text and headers (an SVG the server drew), fetched as api() fetches JSON:
  // with the token, a problem reply thrown as its message.
  async function apiText(path) {
    const r = await fetchAuthorized(API + path);
    if (!r.ok) throw new Error(problemMessage(r, await r.json().catch(() => null)));
    return { text: await r.text(), headers: r.headers };
  }

  async function allRuns(id) {
    const runs = [];
    let cursor = null;
    do {
      const q = `limit=500${cursor ? `&cursor=${encodeURIComponent(cursor)}` : ''}`;
      const p = await api(`/sweeps/${id}/runs?${q}`);
      runs.push(...p.items);
      cursor = p.next_cursor;
    } while (cursor);
    return runs;
  }

  const num = (v) => (v == null ? '' : Number.isInteger(v) ? String(v) : String(+v.toPrecision(4)));
  const pct = (f) => `${(100 * f).toFixed(f > 0 && f < 0.01 ? 1 : 0)} %`;
  function duration(s) {
    if (s == null || !isFinite(s)) return '—';
    if (s < 90) return `${s.toFixed(0)} s`;
    if (s < 5400) return `${(s / 60).toFixed(0)} min`;
    return `${(s / 3600).toFixed(1)} h`;
  }
  const when = (iso) => (iso ? iso.replace('T', ' ').replace(/\.\d+Z$|Z$/, ' UTC') : '');
  const badge = (s) => el('span', { class: `state ${s}` }, s.replace('_', ' '));
  function bar(f) {
    const b = el('span', { class: 'bar', title: pct(f) }, el('span'));
    b.firstChild.style.width = `${Math.round(100 * f)}%`;
    return b;
  }
  function countsText(c) {
    return STATES.filter((s) => c[s] > 0).map((s) => `${c[s]} ${s.replace('_', ' ')}`).join(' · ') || 'no runs';
  }
  function tick(v) {
    if (v == null) return '';
    if (v === 0) return '0';
    const a = Math.abs(v);
    return a >= 1e-3 && a < 1e5 ? String(+v.toPrecision(3)) : v.toExponential(0).replace('e+', 'e');
  }
  // Ticks of the asinh time axis (linear below t1, logarithmic above): 0, then the
  // 1-2-5 steps of every decade from t1's to max's, thinned to whole decades when that
  // gives more than ten. uPlot's own splits for this scale step by whole decades only,
  // which left a run to t = 1 s with the ticks 0 and 1 and nothing between.
  function timeSplits(min, max, t1) {
    const ticks = min <= 0 && max >= 0 ? [0] : [];
    const candidates = [];
    for (let e = Math.floor(Math.log10(t1)); e <= Math.ceil(Math.log10(Math.max(max, t1))); e++) {
      for (const m of [1, 2, 5]) candidates.push(+(m * 10 ** e).toPrecision(12));
    }
    let within = candidates.filter((t) => t >= Math.max(min, t1 / 2) && t <= max);
    if (within.length > 10) within = within.filter((t) => Math.abs(Math.log10(t) % 1) < 1e-9);
    if (within.length > 10) within = within.filter((t, i) => i % 2 === 0);
    return ticks.concat(within);
  }
  // The time axis of every figure: on the asinh scale, the ticks of timeSplits.
  function timeAxis(asinh, t1) {
    return {
      label: 't (s)',
      values: (u, splits) => splits.map(tick),
      splits: asinh ? (u, i, min, max) => timeSplits(min, max, t1) : undefined,
      // Every split labelled: uPlot's default filter for a log-like scale keeps the
      // labels of whole decades only.
      filter: asinh ? (u, splits) => splits : undefined,
    };
  }
  function stopRefresh() {
    clearTimeout(page.timer);
    page.timer = null;
  }
  function later(fn) {
    stopRefresh();
    page.timer = setTimeout(fn, REFRESH_MS);
  }

  // The parameters that differ between cells, as legend labels ("η_lo = 1e-8 Pa·s·m",
  // "ch, level 4"); the flow parameters when none differs.
  const PARAMS = [
    ['model', '', ''],
    ['level', 'level', ''],
    ['line_tension_scale', 'k', ''],
    ['potential_root', 'a', ''],
    ['eta_lo_pa_s_m', 'η_lo', 'Pa·s·m'],
    ['eta_ld_pa_s_m', 'η_ld', 'Pa·s·m'],
    ['line_tension_pn', 'σ_γ', 'pN'],
  ];
  function varying(cells) {
    return PARAMS.filter(([k]) => new Set(cells.map((c) => c[k])).size > 1);
  }
  function cellLabel(cell, vary) {
    const ps = vary.length ? vary : PARAMS.filter(([, , unit]) => unit);
    return ps.map(([k, name, unit]) => (unit ? `${name} = ${num(cell[k])} ${unit}`
      : name === 'k' || name === 'a' ? `${name} = ${num(cell[k])}`
        : name ? `${name} ${cell[k]}` : String(cell[k]))).join(', ');
  }

  // The symmetric well's middle root: absent from a cell's stored solver when it is this.
  const SYMMETRIC_ROOT = 0.5;
  // The bulk potential's middle roots of a sweep, when not only the symmetric well.
  function rootsText(n) {
    const roots = (n.potential_root || []).length ? n.potential_root : [n.solver.potential_root ?? SYMMETRIC_ROOT];
    return roots.length === 1 && roots[0] === SYMMETRIC_ROOT ? '' : `, potential root a = ${roots.map(num).join(' and ')}`;
  }

  // The dimensionless numbers that say whether the flow can matter (docs/numerics.md).
  function flowNumbers(d) {
    return `Pe = ${num(d.peclet)} (V = ${num(d.velocity_scale_um_s)} µm/s), η_lo/η_ld = ${num(d.viscosity_ratio)}, ε/R = ${num(d.cahn)}, ε/h = ${num(d.epsilon_over_h)}`;
  }

  // A sortable table: columns [{key, label, num, render(row)}]; rows re-rendered by set().
  function sortableTable(columns, id) {
    const tbody = el('tbody');
    let rows = [];
    let sort = { key: null, dir: 1 };
    const head = el('tr', {}, columns.map((c) => el('th', {
      class: `sortable${c.num ? ' num' : ''}`,
      dataset: { key: c.key },
      onclick: () => {
        sort = { key: c.key, dir: sort.key === c.key ? -sort.dir : 1 };
        draw();
      },
    }, c.label)));
    const table = el('table', { id }, el('thead', {}, head), tbody);
    function value(r, c) {
      return c.sortValue ? c.sortValue(r) : r[c.key];
    }
    function draw() {
      const col = columns.find((c) => c.key === sort.key);
      const shown = col ? [...rows].sort((a, b) => {
        const x = value(a, col);
        const y = value(b, col);
        if (x == null) return 1;
        if (y == null) return -1;
        return (x < y ? -1 : x > y ? 1 : 0) * sort.dir;
      }) : rows;
      tbody.replaceChildren(...shown.map((r) => el('tr', { dataset: { id: r.id } },
        columns.map((c) => el('td', { class: c.num ? 'num' : null }, c.render ? c.render(r) : num(r[c.key]))))));
    }
    return { table, set(r) { rows = r; draw(); } };
  }

  // ---- the figure ----

  // Builds uPlot data and options for the cross-seed envelope of `metric`: per cell the
  // mean and a band (min–max or mean ± std), then the observations as markers.
  function envelopeFigure(stats, metric, band, axis, observations, width) {
    const times = new Set();
    for (const c of stats.cells) for (const p of c.points) if (p.metrics[metric]) times.add(p.t_s);
    for (const o of observations) times.add(o.t_s);
    const x = Float64Array.from(times).sort();
    const at = new Map();
    x.forEach((t, i) => at.set(t, i));
    const integer = INTEGER_METRICS.has(metric);
    // Every statistic is held from its output time to the next, the envelope check's
    // rule, so an observation drawn outside the band is one counted outside.
    const stepped = uPlot.paths.stepped({ align: 1 });
    const vary = varying(stats.cells);
    const data = [x];
    const series = [{ label: 't (s)', value: (u, v) => tick(v) }];
    const bands = [];
    const meta = [];
    stats.cells.forEach((c, k) => {
      const color = PALETTE[k % PALETTE.length];
      const mean = new Array(x.length).fill(null);
      const lo = new Array(x.length).fill(null);
      const hi = new Array(x.length).fill(null);
      for (const p of c.points) {
        const s = p.metrics[metric];
        if (!s) continue;
        const i = at.get(p.t_s);
        mean[i] = s.mean;
        if (band === 'std') {
          const sd = s.std == null ? 0 : s.std;
          lo[i] = s.mean - sd;
          hi[i] = s.mean + sd;
        } else {
          lo[i] = s.min;
          hi[i] = s.max;
        }
      }
      const label = `${cellLabel(c, vary)}, n = ${c.seeds_succeeded}`;
      const first = data.length;
      const [lowName, highName] = band === 'std' ? ['mean − std', 'mean + std'] : ['min', 'max'];
      data.push(mean, lo, hi);
      series.push(
        { label, stroke: color, width: 2, spanGaps: true, paths: stepped },
        { label: `${lowName}`, stroke: `${color}88`, width: 1, spanGaps: true, paths: stepped },
        { label: `${highName}`, stroke: `${color}88`, width: 1, spanGaps: true, paths: stepped },
      );
      bands.push({ series: [first + 2, first + 1], fill: `${color}2a` });
      meta.push({ cell_id: c.cell_id, label, seeds: c.seeds_succeeded, first, mean, lo, hi });
    });
    // Observations: one marker series per label (at most 8; the rest share one).
    const groups = new Map();
    for (const o of observations) {
      let g = o.label == null ? 'observed' : `observed: ${o.label}`;
      if (!groups.has(g) && groups.size >= 8) g = 'observed: other labels';
      if (!groups.has(g)) groups.set(g, new Array(x.length).fill(null));
      groups.get(g)[at.get(o.t_s)] = o.value;
    }
    const markers = ['#000000', '#6a1b9a', '#00695c', '#bf360c', '#283593', '#4e342e', '#37474f', '#827717', '#ad1457'];
    let g = 0;
    for (const [label, values] of groups) {
      const color = markers[g++ % markers.length];
      data.push(values);
      series.push({
        label, stroke: color, width: 0, paths: () => null,
        points: { show: true, size: 8, width: 1.5, stroke: color, fill: '#ffffffcc' },
      });
    }
    const positive = x.find((t) => t > 0);
    const xScale = axis === 'linear' ? { time: false }
      : { time: false, distr: 4, asinh: positive || 1 };
    const opts = {
      width, height: 440,
      scales: {
        x: xScale,
        y: integer ? { range: (u, lo, hi) => [Math.min(0, lo), Math.max(1, Math.ceil(hi * 1.05))] } : {},
      },
      axes: [
        timeAxis(axis !== 'linear', positive || 1),
        {
          label: metric + (UNITS[metric] ? ` (${UNITS[metric]})` : ''),
          size: 64,
          incrs: integer ? INT_INCRS : undefined,
          values: (u, splits) => splits.map((v) => (integer && !Number.isInteger(v) ? '' : tick(v))),
        },
      ],
      series, bands,
      legend: { live: true },
    };
    return { data, opts, meta, observed: observations.length, groups: [...groups.keys()], x };
  }

  // The cells ranked by fit to the observations, as `raftsweep envelope` shows them:
  // the server's ranking by the mean fair CRPS of each cell's seeds against the
  // observations (lower is better, ± its jackknife error across seeds), the fraction
  // inside beside it. Elements to show (none with fewer than two cells scored).
  function fitRanking(scores, cells) {
    if (scores.cells.length < 2) return [];
    const vary = varying(cells);
    const head = el('tr', {}, ...['rank', 'cell', 'CRPS', '± error', 'inside', 'fraction'].map((h) => el('th', {}, h)));
    const rows = scores.cells.map((c) => el('tr', {},
      el('td', { class: 'num' }, String(c.rank)),
      el('td', {}, cellLabel(c, vary)),
      el('td', { class: 'num' }, num(c.crps)),
      el('td', { class: 'num' }, c.std_error == null ? '—' : num(c.std_error)),
      el('td', { class: 'num' }, `${c.inside} of ${c.compared}`),
      el('td', { class: 'num' }, pct(c.fraction_inside))));
    return [
      el('h3', {}, 'Cells ranked by fit to the observations'),
      el('p', { class: 'note' }, 'The mean fair CRPS of each cell’s seeds against the observations (in the metric’s unit, lower is better), with its error across seeds: two cells whose scores differ by less than about twice their combined error are not told apart by these seeds.'),
      el('table', { class: 'ranking' }, el('thead', {}, head), el('tbody', {}, ...rows)),
    ];
  }

  // uPlot data and options for a contrast: a − b with its confidence band and the zero
  // line.
  function contrastFigure(c, axis, width) {
    const x = c.points.map((p) => p.t_s);
    const d = c.points.map((p) => p.difference);
    const lo = c.points.map((p) => p.ci_low);
    const hi = c.points.map((p) => p.ci_high);
    const zero = x.map(() => 0);
    const positive = x.find((t) => t > 0);
    const color = PALETTE[0];
    const opts = {
      width, height: 320,
      scales: { x: axis === 'linear' ? { time: false } : { time: false, distr: 4, asinh: positive || 1 } },
      axes: [
        timeAxis(axis !== 'linear', positive || 1),
        { label: `${c.metric}: a − b`, size: 64, values: (u, splits) => splits.map(tick) },
      ],
      series: [
        { label: 't (s)', value: (u, v) => tick(v) },
        { label: 'a − b', stroke: color, width: 2 },
        { label: `${Math.round(100 * c.confidence)} % CI low`, stroke: `${color}88`, width: 1 },
        { label: `${Math.round(100 * c.confidence)} % CI high`, stroke: `${color}88`, width: 1 },
        { label: '0', stroke: '#999999', width: 1, dash: [4, 4], points: { show: false } },
      ],
      bands: [{ series: [3, 2], fill: `${color}2a` }],
      legend: { live: true },
    };
    return { data: [x, d, lo, hi, zero], opts };
  }

  // ---- pages ----

  async function sweepsPage(app) {
    document.title = 'raftsweep: sweeps';
    const table = sortableTable([
      { key: 'id', label: 'id', num: true, render: (s) => el('a', { href: `/sweeps/${s.id}` }, s.id) },
      { key: 'name', label: 'name', render: (s) => el('a', { href: `/sweeps/${s.id}` }, s.name || '(unnamed)') },
      { key: 'state', label: 'state', render: (s) => badge(s.state) },
      { key: 'composition', label: 'composition', render: (s) => s.composition },
      { key: 'model', label: 'model', render: (s) => s.model.join(', '), sortValue: (s) => s.model.join() },
      { key: 'level', label: 'level', num: true, render: (s) => s.level.join(', '), sortValue: (s) => s.level[0] },
      { key: 'runs', label: 'runs', num: true },
      { key: 'counts', label: 'runs by state', render: (s) => countsText(s.counts), sortValue: (s) => s.counts.succeeded },
      { key: 'progress', label: 'progress', render: (s) => [bar(s.progress), ' ', pct(s.progress)] },
      { key: 'eta_s', label: 'ETA', num: true, render: (s) => (s.state === 'active' ? duration(s.eta_s) : '') },
      { key: 'created_at', label: 'created', render: (s) => when(s.created_at) },
    ], 'sweeps');
    const empty = el('p', { class: 'muted' });
    const calibrations = calibrationsTable();
    const noCalibrations = el('p', { class: 'muted' });
    app.replaceChildren(el('h1', {}, 'Sweeps'), table.table, empty,
      el('h2', {}, 'Calibrations'),
      el('p', { class: 'note' }, 'Searches for the parameters that reproduce measurements; each point is a sweep of one cell across seeds.'),
      calibrations.table, noCalibrations);
    const refresh = async () => {
      const [listing, cals] = await Promise.all([api('/sweeps?limit=200'), api('/calibrations')]);
      page.sweeps = listing.items;
      table.set(listing.items);
      empty.textContent = listing.items.length ? ''
        : 'No sweeps yet. Submit one with `raftsweep submit examples/quick.json` or POST /api/v1/sweeps.';
      page.calibrations = cals.calibrations;
      calibrations.set(cals.calibrations);
      noCalibrations.textContent = cals.calibrations.length ? ''
        : 'No calibrations yet. Start one with `raftsweep calibrate FILE` or POST /api/v1/calibrations.';
      if (listing.items.some((s) => s.state === 'active')
        || cals.calibrations.some((c) => c.state === 'running')) later(refresh);
    };
    await refresh();
  }

  // ---- calibrations ----

  // The free parameters as table titles and as `name = value` labels.
  const FREE = {
    line_tension_scale: ['k', ''],
    diffusivity_cm2_s: ['D', 'cm²/s'],
    eta_lo_pa_s_m: ['η_lo', 'Pa·s·m'],
    eta_ld_pa_s_m: ['η_ld', 'Pa·s·m'],
    line_tension_pn: ['σ_γ', 'pN'],
  };
  const freeName = (p) => (FREE[p] ? FREE[p][0] : p);
  const freeTitle = (p) => (FREE[p] && FREE[p][1] ? `${FREE[p][0]} (${FREE[p][1]})` : freeName(p));
  // 4 significant digits, scientific below 1e-3 and from 1e5 (D and J span decades:
  // 9.932e-5 reads where 0.00009932 does not).
  function sig(v) {
    if (v == null) return '—';
    const a = Math.abs(v);
    if (v === 0 || (a >= 1e-3 && a < 1e5)) return String(+v.toPrecision(4));
    return v.toExponential(3).replace(/\.?0+e/, 'e').replace('e+', 'e');
  }
  const freeValues = (names, x) => names.map((p, i) => `${freeName(p)} = ${sig(x[i])}`).join(', ');
  const jText = (j, se) => (j == null ? '—' : se == null ? sig(j) : `${sig(j)} ± ${sig(se)}`);
  // The compositions of a calibration's points by the names targets use (one entry,
  // the base's, when it lists none).
  function calibrationLabels(c) {
    const list = c.compositions || [];
    if (!list.length) return [typeof c.base.composition === 'string' ? c.base.composition : 'explicit'];
    return list.map((x) => (typeof x === 'string' ? x : 'explicit'));
  }
  const pointSweeps = (p) => (p.sweep_ids && p.sweep_ids.length ? p.sweep_ids : [p.sweep_id]);
  function targetSweeps(c) {
    if (c.target_sweep_ids && c.target_sweep_ids.length) return c.target_sweep_ids;
    return c.target_sweep_id != null ? [c.target_sweep_id] : [];
  }
  // Links to sweeps, `sweep 3` or `sweeps 3, 4` (just the numbers with `named` false).
  function sweepLinks(ids, named = true) {
    const out = named ? [ids.length > 1 ? 'sweeps ' : 'sweep '] : [];
    ids.forEach((id, i) => {
      if (i) out.push(', ');
      out.push(el('a', { href: `/sweeps/${id}` }, String(id)));
    });
    return out;
  }
  function budgetText(b) {
    const h = b.core_hours != null ? `${num(b.core_hours)} core-hours` : null;
    const p = b.points != null ? `${b.points} point${b.points === 1 ? '' : 's'}` : null;
    return p && h ? `${p} or ${h}, whichever first` : p || h || 'none';
  }
  // Points scored (evaluated or failed) and what the budget allows (the points issued
  // when only core-hours bound it): the progress bar's fraction.
  function scoredOf(v) {
    const p = v.progress;
    const total = Math.max(v.calibration.budget.points ?? p.issued, p.issued);
    return [p.evaluated + p.failed, total];
  }

  // The home page's list of calibrations.
  function calibrationsTable() {
    return sortableTable([
      { key: 'id', label: 'id', num: true, render: (c) => el('a', { href: `/calibrations/${c.id}` }, c.id) },
      { key: 'name', label: 'name', render: (c) => el('a', { href: `/calibrations/${c.id}` }, c.name) },
      { key: 'state', label: 'state', render: (c) => badge(c.state) },
      { key: 'free', label: 'varies', render: (c) => c.free.map(freeName).join(', '), sortValue: (c) => c.free.join() },
      { key: 'points', label: 'evaluated / issued', num: true, render: (c) => `${c.progress.evaluated} / ${c.progress.issued}`, sortValue: (c) => c.progress.evaluated },
      { key: 'best_objective', label: 'best J', num: true, render: (c) => (c.best_objective == null ? '—' : sig(c.best_objective)) },
      { key: 'best_x', label: 'best point', render: (c) => (c.best_x ? freeValues(c.free, c.best_x) : ''), sortValue: (c) => c.best_objective },
      { key: 'created_at', label: 'created', render: (c) => when(c.created_at) },
    ], 'calibrations');
  }

  // uPlot data and options for the objective by evaluation: J of each evaluated point
  // with ±SE bars (drawn by a hook: uPlot has no error bars), the region's members and
  // the best marked over it, and the running best (the lowest J of the points up to
  // each index) as a stepped line.
  function objectiveFigure(v, logY, width) {
    const x = v.points.map((p) => p.index);
    const j = v.points.map((p) => (p.objective == null ? null : p.objective));
    const se = v.points.map((p) => (p.std_error == null ? null : p.std_error));
    const region = v.points.map((p) => (p.in_region && p.objective != null ? p.objective : null));
    const best = v.points.map((p) => (p.index === v.best ? p.objective : null));
    let low = Infinity;
    const running = j.map((y) => {
      if (y != null && y < low) low = y;
      return low === Infinity ? null : low;
    });
    const positive = j.filter((y) => y != null && y > 0);
    const floor = positive.length ? Math.min(...positive) / 10 : 1e-12;
    // The y range holds every bar's top, not only the points (uPlot ranges the series).
    const tops = j.map((y, i) => (y == null ? null : y + (se[i] || 0))).filter((y) => y != null);
    const top = tops.length ? Math.max(...tops) : 1;
    const bars = (u) => {
      const ctx = u.ctx;
      ctx.save();
      ctx.beginPath();
      ctx.rect(u.bbox.left, u.bbox.top, u.bbox.width, u.bbox.height);
      ctx.clip();
      ctx.setLineDash([]);
      ctx.strokeStyle = `${PALETTE[0]}aa`;
      ctx.lineWidth = 1.5 * devicePixelRatio;
      const cap = 4 * devicePixelRatio;
      for (let i = 0; i < x.length; i++) {
        if (j[i] == null || se[i] == null) continue;
        const cx = u.valToPos(x[i], 'x', true);
        const lo = logY ? Math.max(j[i] - se[i], floor) : j[i] - se[i];
        const y0 = u.valToPos(lo, 'y', true);
        const y1 = u.valToPos(j[i] + se[i], 'y', true);
        ctx.beginPath();
        ctx.moveTo(cx, y0); ctx.lineTo(cx, y1);
        ctx.moveTo(cx - cap, y0); ctx.lineTo(cx + cap, y0);
        ctx.moveTo(cx - cap, y1); ctx.lineTo(cx + cap, y1);
        ctx.stroke();
      }
      ctx.restore();
    };
    const dots = (color, size, fill) => ({
      stroke: color, width: 0, paths: () => null,
      points: { show: true, size, width: 2, stroke: color, fill },
    });
    const opts = {
      width, height: 320,
      scales: {
        x: { time: false, range: (u, lo, hi) => [Math.min(lo, 1) - 0.5, Math.max(hi, 1) + 0.5] },
        y: logY ? { distr: 3, range: () => [floor, top * 1.5] }
          : { range: () => [0, top > 0 ? top * 1.08 : 1] },
      },
      axes: [
        { label: 'point (order proposed)', incrs: INT_INCRS, values: (u, splits) => splits.map((s) => (Number.isInteger(s) ? String(s) : '')) },
        { label: 'objective J (lower is better)', size: 64, values: (u, splits) => splits.map(tick) },
      ],
      series: [
        { label: 'point', value: (u, i) => (i == null ? '' : String(i)) },
        { label: 'J ± SE', ...dots(PALETTE[0], 7, '#ffffff') },
        { label: 'in the confidence region', ...dots(PALETTE[2], 9, `${PALETTE[2]}55`) },
        { label: 'best', ...dots(PALETTE[1], 13, `${PALETTE[1]}88`) },
        { label: 'running best', stroke: PALETTE[1], width: 1.5, dash: [5, 3], spanGaps: true, paths: uPlot.paths.stepped({ align: 1 }), points: { show: false } },
      ],
      hooks: { draw: [bars] },
      legend: { live: true },
    };
    const lift = (a) => (logY ? a.map((y) => (y == null ? null : Math.max(y, floor))) : a);
    return { data: [x, lift(j), lift(region), lift(best), lift(running)], opts, x, j, se, running };
  }

  async function calibrationPage(app, id) {
    let view = await api(`/calibrations/${id}`);
    const heading = el('h1');
    const facts = el('dl', { class: 'facts', id: 'calibration-facts' });
    const message = el('p', { class: 'error', id: 'action-error' });
    const actions = ['pause', 'resume', 'cancel'].map((a) => el('button', {
      id: `action-${a}`,
      onclick: async () => {
        if (a === 'cancel' && !window.confirm(`Cancel calibration ${id}? No more points are proposed and its points' unfinished sweeps are cancelled.`)) return;
        message.textContent = '';
        try {
          view = await api(`/calibrations/${id}/${a}`, { method: 'POST' });
          await show();
          followWhileRunning();
        } catch (e) {
          message.textContent = e.message;
        }
      },
    }, a));
    const logBox = el('input', { type: 'checkbox', id: 'objective-log' });
    const chart = el('div', { class: 'figure', id: 'objective' });
    const chartNote = el('p', { class: 'note', id: 'objective-note' });
    let points = null;
    const pointsBox = el('div');
    const pointsNote = el('p', { class: 'muted' });
    const bestBox = el('div', { id: 'best' });
    const regionBox = el('div', { id: 'region' });
    const axisSel = el('select', { id: 'envelope-axis' },
      el('option', { value: 'symlog' }, 'log time (t = 0 shown)'),
      el('option', { value: 'linear' }, 'linear time'));
    // A point on several compositions has one sweep each: the envelope shows one at a time.
    const labels = calibrationLabels(view.calibration);
    const compSel = el('select', { id: 'envelope-composition' },
      ...labels.map((l, i) => el('option', { value: String(i) }, l)));
    const compPick = labels.length > 1
      ? [el('label', { for: 'envelope-composition' }, 'composition'), compSel] : [];
    const envelope = el('div', { class: 'figure', id: 'best-envelope' });
    const envelopeNote = el('p', { class: 'note', id: 'best-envelope-note' });
    const spec = el('pre', { id: 'calibration-spec' });
    app.replaceChildren(
      heading,
      el('div', { class: 'toolbar' }, actions),
      message, facts,
      el('h2', {}, 'Objective by point'),
      el('div', { class: 'toolbar' }, el('label', {}, logBox, ' logarithmic J axis')),
      chart, chartNote,
      el('h2', {}, 'Points'),
      el('p', { class: 'note' }, labels.length > 1
        ? `Each point is one sweep per composition (${labels.join(', ')}), each of one cell across the calibration’s seeds (the same seeds at every point and composition, so differences are paired); each composition’s observations are scored against its own cell. J ± SE: the objective and its jackknife error across seeds.`
        : 'Each point is a sweep of one cell across the calibration’s seeds (the same seeds at every point, so differences are paired). J ± SE: the objective and its jackknife error across seeds.'),
      pointsBox,
      el('h2', {}, 'Best point and confidence region'),
      bestBox, regionBox,
      el('h2', {}, 'Best point against the target'),
      el('div', { class: 'toolbar' }, ...compPick, el('label', { for: 'envelope-axis' }, 'axis'), axisSel),
      envelope, envelopeNote,
      el('h2', {}, 'Specification'),
      el('details', {}, el('summary', {}, 'normalized (defaults filled in, target resolved)'), spec),
    );

    let plot = null;
    let envelopePlot = null;
    let envelopeKey = '';
    let shape = '';

    function showFacts() {
      const v = view;
      const c = v.calibration;
      const p = v.progress;
      document.title = `raftsweep: ${v.name}`;
      heading.replaceChildren(`Calibration ${v.id}: ${v.name} `, badge(v.state));
      const [done, total] = scoredOf(v);
      const last = c.first_seed + c.seeds_per_point - 1;
      facts.replaceChildren(...[
        ['varies', c.free.map((f) => `${freeTitle(f.param)} from ${sig(f.min)} to ${sig(f.max)} (${f.scale})`).join('; ')],
        ...(labels.length > 1 ? [['compositions', `${labels.join(', ')} (one sweep each per point)`]] : []),
        ['seeds', `${c.seeds_per_point} per point (seeds ${c.first_seed}–${last})`],
        ['budget', `${budgetText(c.budget)}; ${c.batch} points at a time`],
        ['progress', [bar(total ? done / total : 0), ' ', el('span', { id: 'calibration-progress' },
          `${p.evaluated} evaluated, ${p.failed} failed, ${p.pending} pending of ${p.issued} issued (budget ${budgetText(c.budget)}); ${sig(p.core_hours_issued)} core-hours issued`)]],
        ['target', [`${c.metric}: ${c.observations.length} observation${c.observations.length === 1 ? '' : 's'}`,
          ...(targetSweeps(c).length ? [' (including those of ', ...sweepLinks(targetSweeps(c)), ')'] : []),
          ...(labels.length > 1 ? [` (${labels.map((l) => `${l}: ${c.observations.filter((o) => o.composition === l).length}`).join(', ')})`] : []),
          c.speeds.length ? `; ${c.speeds.length} target speeds (weight ${num(c.speed_weight)})` : '']],
        ['objective', el('span', { class: 'note' }, v.objective)],
        ...(v.note ? [['note', el('span', { class: 'warn', id: 'calibration-note' }, v.note)]] : []),
        ['created', when(v.created_at)],
        ['updated', when(v.updated_at)],
      ].flatMap(([k, val]) => [el('dt', {}, k), el('dd', {}, val)]));
      const s = v.state;
      const enabled = { pause: s === 'running', resume: s === 'paused', cancel: s === 'running' || s === 'paused' };
      for (const b of actions) b.disabled = !enabled[b.textContent];
      spec.textContent = JSON.stringify(c, null, 2);
    }

    function showPoints() {
      const v = view;
      const names = v.calibration.free.map((f) => f.param);
      const ordered = (v.calibration.orderings || []).length > 0;
      const key = `${names.join()}|${ordered}`;
      if (key !== shape) {
        shape = key;
        points = sortableTable([
          { key: 'index', label: 'point', num: true, render: (p) => el('a', { href: `/sweeps/${p.sweep_id}`, title: `sweep ${p.sweep_id}` }, p.index) },
          { key: 'sweep_id', label: labels.length > 1 ? 'sweeps' : 'sweep', num: true, render: (p) => el('span', {}, ...sweepLinks(pointSweeps(p), false)) },
          ...names.map((n, i) => ({ key: `x${i}`, label: freeTitle(n), num: true, render: (p) => sig(p.x[i]), sortValue: (p) => p.x[i] })),
          { key: 'state', label: 'state', render: (p) => badge(p.state) },
          { key: 'objective', label: 'J ± SE', num: true, render: (p) => jText(p.objective, p.std_error) },
          { key: 'crps', label: 'CRPS', num: true, render: (p) => sig(p.crps) },
          { key: 'speed_term', label: 'speed term', num: true, render: (p) => sig(p.speed_term) },
          ...(ordered ? [{ key: 'ordering_term', label: 'ordering term', num: true, render: (p) => sig(p.ordering_term) }] : []),
          { key: 'fraction_inside', label: 'inside', num: true, render: (p) => (p.fraction_inside == null ? '—' : pct(p.fraction_inside)) },
          { key: 'seeds', label: 'seeds', num: true, render: (p) => (p.seeds == null ? '—' : p.seeds) },
          { key: 'in_region', label: 'region', render: (p) => (p.index === v.best ? el('span', { class: 'mark best' }, '★ best')
            : p.in_region ? el('span', { class: 'mark region' }, '● in region') : ''), sortValue: (p) => (p.index === v.best ? 0 : p.in_region ? 1 : 2) },
        ], 'points');
        pointsBox.replaceChildren(points.table, pointsNote);
      }
      points.set(v.points.map((p) => ({ ...p, id: p.index })));
      pointsNote.textContent = v.points.length ? '' : v.note || 'No points yet.';
    }

    function showBest() {
      const v = view;
      const names = v.calibration.free.map((f) => f.param);
      const b = v.points.find((p) => p.index === v.best);
      if (!b) {
        bestBox.replaceChildren(el('p', { class: 'muted' }, 'No point evaluated yet.'));
        regionBox.replaceChildren();
        return;
      }
      bestBox.replaceChildren(el('dl', { class: 'facts' }, ...[
        ['best point', [el('a', { href: `/sweeps/${b.sweep_id}`, id: 'best-link' }, `point ${b.index}`), ' (', ...sweepLinks(pointSweeps(b)), ')']],
        ...names.map((n, i) => [freeTitle(n), sig(b.x[i])]),
        ['J', jText(b.objective, b.std_error)],
        ['inside', b.fraction_inside == null ? '—' : `${pct(b.fraction_inside)} of the observations inside the seeds’ [min, max]`],
      ].flatMap(([k, val]) => [el('dt', {}, k), el('dd', {}, val)])));
      const r = v.region;
      if (!r) {
        regionBox.replaceChildren();
        return;
      }
      const head = el('tr', {}, ...['parameter', 'best', 'region from', 'region to', 'searched from', 'searched to'].map((h) => el('th', {}, h)));
      const rows = v.calibration.free.map((f, i) => el('tr', {},
        el('td', {}, freeTitle(f.param)),
        el('td', { class: 'num' }, sig(b.x[i])),
        el('td', { class: 'num' }, sig(r.lower[i])),
        el('td', { class: 'num' }, sig(r.upper[i])),
        el('td', { class: 'num' }, sig(f.min)),
        el('td', { class: 'num' }, sig(f.max))));
      regionBox.replaceChildren(
        el('p', {}, `Confidence region: ${r.members.length} of ${v.progress.evaluated} evaluated points (${r.members.join(', ')}).`),
        el('table', { class: 'ranking', id: 'region-bounds' }, el('thead', {}, head), el('tbody', {}, ...rows)),
        el('p', { class: 'note' }, `The region: ${r.rule}.`));
    }

    function drawObjective() {
      const v = view;
      const evaluated = v.points.filter((p) => p.objective != null);
      if (plot) plot.destroy();
      plot = null;
      chart.replaceChildren();
      const width = Math.max(480, Math.min(1360, app.clientWidth - 8));
      const fig = objectiveFigure(v, logBox.checked, width);
      if (evaluated.length) plot = new uPlot(fig.opts, fig.data, chart);
      else chart.append(el('p', { class: 'muted' }, 'No point evaluated yet.'));
      chartNote.textContent = evaluated.length
        ? 'Bars: ± one standard error across seeds. The region’s members are the points the seed noise cannot tell from the best.'
        : '';
      page.objective = {
        points: fig.x.length, evaluated: evaluated.length, x: fig.x, j: fig.j, se: fig.se,
        runningBest: fig.running, best: v.best ?? null,
        region: v.region ? v.region.members : [], drawn: !!plot, series: fig.opts.series.length - 1,
      };
    }

    async function drawEnvelope() {
      const v = view;
      const b = v.points.find((p) => p.index === v.best);
      const metric = v.calibration.metric;
      if (!b) {
        if (envelopePlot) envelopePlot.destroy();
        envelopePlot = null;
        envelope.replaceChildren(el('p', { class: 'muted' }, 'Drawn once a point is evaluated.'));
        envelopeNote.textContent = '';
        page.bestEnvelope = null;
        return;
      }
      const part = Math.min(Number(compSel.value) || 0, pointSweeps(b).length - 1);
      const sweepId = pointSweeps(b)[part];
      const composition = labels.length > 1 ? labels[part] : null;
      const key = JSON.stringify([sweepId, axisSel.value]);
      if (key === envelopeKey && envelopePlot) return;
      const stats = await api(`/sweeps/${sweepId}/stats?metric=${encodeURIComponent(metric)}`);
      const observed = v.calibration.observations
        .filter((o) => composition == null || o.composition === composition)
        .map((o) => ({ t_s: o.t_s, value: o.value, label: 'target' }));
      const width = Math.max(480, Math.min(1360, app.clientWidth - 8));
      const fig = envelopeFigure(stats, metric, 'minmax', axisSel.value, observed, width);
      if (envelopePlot) envelopePlot.destroy();
      envelope.replaceChildren();
      envelopePlot = new uPlot(fig.opts, fig.data, envelope);
      envelopeKey = key;
      envelopeNote.replaceChildren(
        `The best point’s sweep${composition ? ` on ${composition}` : ''} (`, el('a', { href: `/sweeps/${sweepId}` }, `sweep ${sweepId}`),
        `): the mean of ${metric} across its seeds with their min–max band, and the calibration’s ${observed.length} target observation${observed.length === 1 ? '' : 's'}${composition ? ` of ${composition}` : ''} as markers.`,
        axisSel.value === 'linear' ? '' : ` Time axis: linear below ${tick(fig.opts.scales.x.asinh)} s and logarithmic above.`);
      page.bestEnvelope = {
        sweep_id: sweepId, composition, metric, x: Array.from(fig.x),
        cells: fig.meta.map((m) => ({ cell_id: m.cell_id, mean: m.mean, low: m.lo, high: m.hi })),
        observations: fig.observed, series: fig.opts.series.length - 1,
      };
    }

    async function show() {
      page.calibration = view;
      showFacts();
      showPoints();
      showBest();
      drawObjective();
      await drawEnvelope();
      document.body.dataset.calibration = String((Number(document.body.dataset.calibration) || 0) + 1);
    }
    function showError(e) {
      message.textContent = e.message;
    }
    logBox.addEventListener('change', () => drawObjective());
    axisSel.addEventListener('change', () => drawEnvelope().catch(showError));
    compSel.addEventListener('change', () => drawEnvelope().catch(showError));
    // Polled while running, as the sweep page polls an active sweep.
    function followWhileRunning() {
      if (view.state === 'running') later(() => refresh().catch(showError));
      else stopRefresh();
    }
    async function refresh() {
      view = await api(`/calibrations/${id}`);
      await show();
      followWhileRunning();
    }
    await show();
    followWhileRunning();
  }

  async function sweepPage(app, id) {
    let sweep = await api(`/sweeps/${id}`);
    document.title = `raftsweep: ${sweep.name || `sweep ${id}`}`;
    const heading = el('h1');
    const facts = el('dl', { class: 'facts' });
    const message = el('p', { class: 'error', id: 'action-error' });
    const actions = ['cancel', 'pause', 'resume', 'retry'].map((a) => el('button', {
      id: `action-${a}`,
      onclick: async () => {
        if (a === 'cancel' && !window.confirm(`Cancel sweep ${id}? Its pending runs are cancelled and running ones stopped.`)) return;
        message.textContent = '';
        try {
          const reply = await api(`/sweeps/${id}/${a}`, { method: 'POST' });
          sweep = reply.sweep;
          showSweep();
          await refresh();
        } catch (e) {
          message.textContent = e.message;
        }
      },
    }, a));
    const downloads = ['results.csv', 'timeseries.csv', 'stats.csv', 'envelope.csv'].map((f) =>
      el('a', { href: `${API}/sweeps/${id}/${f}`, download: `sweep-${id}-${f}` }, f));

    // Figure controls.
    const metricSel = el('select', { id: 'metric' });
    const bandSel = el('select', { id: 'band' },
      el('option', { value: 'minmax' }, 'min–max across seeds'),
      el('option', { value: 'std' }, 'mean ± std'));
    const axisSel = el('select', { id: 'axis' },
      el('option', { value: 'symlog' }, 'log time (t = 0 shown)'),
      el('option', { value: 'linear' }, 'linear time'));
    const obsBox = el('input', { type: 'checkbox', id: 'show-observations', checked: true });
    // Pooled: each cell with every sweep's cells of its identity (one run per seed).
    const poolBox = el('input', { type: 'checkbox', id: 'pool' });
    // The figures' choices live in the URL (?metric=&band=&axis=&obs=0&pool=1&a=&b=
    // &from=&to=&margin=&slice=&slice_at=&slice_y=), so a link or a reload shows the
    // same figures.
    const wanted = new URLSearchParams(location.search);
    for (const [sel, key] of [[bandSel, 'band'], [axisSel, 'axis']]) {
      if ([...sel.options].some((o) => o.value === wanted.get(key))) sel.value = wanted.get(key);
    }
    if (wanted.get('obs') === '0') obsBox.checked = false;
    if (wanted.get('pool') === '1') poolBox.checked = true;
    const poolQuery = () => (poolBox.checked ? '&pool=identity' : '');
    const figure = el('div', { class: 'figure', id: 'figure' });
    const axisNote = el('p', { class: 'note', id: 'axis-note' });
    const inside = el('p', { id: 'inside' });
    const ranking = el('div', { id: 'fit-ranking' });
    // The figure as `raftsweep plot` draws it, rendered by the server with the choices
    // above (so a paper's figure and the CLI's are one).
    const svgLink = el('a', { id: 'figure-svg', download: `sweep-${id}-figure.svg` }, 'SVG');
    const pngLink = el('a', { id: 'figure-png', download: `sweep-${id}-figure.png` }, 'PNG');
    function figureLinks(metric) {
      const q = new URLSearchParams({ metric, band: bandSel.value, axis: axisSel.value, observations: String(obsBox.checked) });
      if (poolBox.checked) q.set('pool', 'identity');
      svgLink.href = `${API}/sweeps/${id}/figure.svg?${q}`;
      pngLink.href = `${API}/sweeps/${id}/figure.png?${q}`;
    }

    // The outcome against one parameter: the server's slice figure (`raftsweep slice`),
    // fetched with the token and shown from memory as an <img>, in which no script of
    // the SVG runs. Shown when a numeric parameter varies.
    const SLICE_KEYS = {
      level: 'level', line_tension_scale: 'k', potential_root: 'a', eta_lo_pa_s_m: 'eta_lo',
      eta_ld_pa_s_m: 'eta_ld', line_tension_pn: 'sigma',
    };
    const sliceParam = el('select', { id: 'slice-param' });
    const sliceAt = el('input', {
      type: 'number', id: 'slice-at', min: '0', step: 'any', placeholder: 'last',
      title: 'each cell at its last output at or before this time; empty: the last output time every cell has',
    });
    const sliceY = el('select', { id: 'slice-y' },
      el('option', { value: 'metric' }, 'the metric, mean and min–max across seeds'),
      el('option', { value: 'inside' }, 'fraction of observations inside'));
    const sliceImg = el('img', { id: 'slice-img', alt: 'the outcome against the chosen parameter', width: 720, height: 440, hidden: true });
    const sliceNote = el('p', { id: 'slice-note', class: 'note' });
    const sliceSvg = el('a', { id: 'slice-svg' }, 'SVG');
    const slicePng = el('a', { id: 'slice-png' }, 'PNG');
    const sliceSection = el('section', { id: 'slice', hidden: true },
      el('h2', {}, 'Outcome against parameters'),
      el('div', { class: 'toolbar' },
        el('label', { for: 'slice-param' }, 'against'), sliceParam,
        el('label', { for: 'slice-at' }, 'at t (s)'), sliceAt,
        el('label', { for: 'slice-y' }, 'showing'), sliceY,
        el('span', { class: 'muted' }, 'download figure:'), sliceSvg, slicePng),
      el('div', { class: 'figure' }, sliceImg), sliceNote);
    let sliceUrl = null;
    let sliceSeq = 0;
    async function drawSlice() {
      if (!sliceParam.options.length) return;
      const seq = ++sliceSeq;
      const metric = metricSel.value || wanted.get('metric') || 'domain_count';
      const y = sliceY.value;
      sliceAt.disabled = y === 'inside';
      const q = new URLSearchParams({ param: sliceParam.value, metric, y });
      if (y === 'metric' && sliceAt.value !== '') q.set('at', sliceAt.value);
      if (poolBox.checked) q.set('pool', 'identity');
      const name = `sweep-${id}-slice-${sliceParam.value}`;
      sliceSvg.href = `${API}/sweeps/${id}/slice.svg?${q}`;
      sliceSvg.setAttribute('download', `${name}.svg`);
      slicePng.href = `${API}/sweeps/${id}/slice.png?${q}`;
      slicePng.setAttribute('download', `${name}.png`);
      let drawn;
      try {
        const { text, headers } = await apiText(`/sweeps/${id}/slice.svg?${q}`);
        if (seq !== sliceSeq) return; // a later choice is on its way
        const url = URL.createObjectURL(new Blob([text], { type: 'image/svg+xml' }));
        sliceImg.src = url;
        sliceImg.hidden = false;
        if (sliceUrl) URL.revokeObjectURL(sliceUrl);
        sliceUrl = url;
        sliceNote.textContent = '';
        drawn = { points: Number(headers.get('raftsweep-slice-points')), at: headers.get('raftsweep-slice-at-s') };
      } catch (e) {
        if (seq !== sliceSeq) return;
        sliceImg.hidden = true;
        sliceNote.textContent = e.message;
        drawn = { points: 0, error: e.message };
      }
      page.slice = { param: sliceParam.value, metric, y, ...drawn, svg: sliceSvg.href };
      document.body.dataset.slice = String((Number(document.body.dataset.slice) || 0) + 1);
    }
    for (const s of [sliceParam, sliceAt, sliceY]) s.addEventListener('change', () => drawSlice());

    // Observations.
    const file = el('input', { type: 'file', id: 'observations-file', accept: '.csv,text/csv,.json,application/json' });
    const replace = el('input', { type: 'checkbox', id: 'observations-replace' });
    const obsStatus = el('p', { id: 'observations-status', class: 'note' });
    const upload = el('button', {
      id: 'observations-upload',
      onclick: async () => {
        const f = file.files[0];
        if (!f) {
          obsStatus.textContent = 'Choose a CSV file first (columns t_s, metric, value[, cell_id, label]).';
          return;
        }
        const json = f.name.endsWith('.json');
        try {
          const r = await api(`/sweeps/${id}/observations${replace.checked ? '?replace=true' : ''}`, {
            method: 'POST',
            headers: { 'Content-Type': json ? 'application/json' : 'text/csv' },
            body: await f.text(),
          });
          obsStatus.textContent = `Stored ${r.stored} observation${r.stored === 1 ? '' : 's'}` +
            (r.deleted ? `, replacing ${r.deleted}.` : '.');
          obsStatus.className = 'note';
          await drawFigure(true);
        } catch (e) {
          obsStatus.textContent = e.message;
          obsStatus.className = 'error';
        }
      },
    }, 'Upload');
    const clear = el('button', {
      id: 'observations-delete',
      onclick: async () => {
        if (!window.confirm('Delete every observation of this sweep?')) return;
        const r = await api(`/sweeps/${id}/observations`, { method: 'DELETE' });
        obsStatus.textContent = `Deleted ${r.deleted}.`;
        await drawFigure(true);
      },
    }, 'Delete all');

    // Runs.
    const stateFilter = el('select', { id: 'run-state' }, el('option', { value: '' }, 'every state'),
      STATES.map((s) => el('option', { value: s }, s.replace('_', ' '))));
    let vary = [];
    const runsTable = sortableTable([
      { key: 'id', label: 'run', num: true, render: (r) => el('a', { href: `/runs/${r.id}` }, r.id) },
      { key: 'cell', label: 'cell', render: (r) => cellLabel(r, vary), sortValue: (r) => r.cell_id },
      { key: 'seed', label: 'seed', num: true },
      { key: 'state', label: 'state', render: (r) => badge(r.state) },
      { key: 'attempts_used', label: 'attempts', num: true },
      { key: 't', label: 't (s)', num: true, render: (r) => `${num(r.progress.t_s)} / ${num(r.progress.t_final_s)}`, sortValue: (r) => r.progress.t_s },
      { key: 'wall', label: 'wall', num: true, render: (r) => duration(r.progress.wall_s), sortValue: (r) => r.progress.wall_s },
      { key: 'domain_count', label: 'domains (latest)', num: true },
      { key: 'error', label: 'error', render: (r) => r.error || '' },
    ], 'runs');
    stateFilter.addEventListener('change', () => showRuns());

    // Cells and the contrast of two of them.
    const cellsTable = sortableTable([
      { key: 'cell_id', label: 'cell', render: (c) => c.cell_id },
      { key: 'params', label: 'parameters', render: (c) => cellLabel(c, []), sortValue: (c) => c.position },
      { key: 'model', label: 'model', render: (c) => `${c.model}, level ${c.level}, k = ${num(c.line_tension_scale)}${c.potential_root !== SYMMETRIC_ROOT ? `, a = ${num(c.potential_root)}` : ''}` },
      { key: 'runs', label: 'runs', num: true, render: (c) => `${c.runs_succeeded} / ${c.runs}` },
      { key: 'pe', label: 'Pe', num: true, render: (c) => num(c.dimensionless.peclet), sortValue: (c) => c.dimensionless.peclet },
      { key: 'v', label: 'V (µm/s)', num: true, render: (c) => num(c.dimensionless.velocity_scale_um_s), sortValue: (c) => c.dimensionless.velocity_scale_um_s },
      { key: 'ratio', label: 'η_lo/η_ld', num: true, render: (c) => num(c.dimensionless.viscosity_ratio), sortValue: (c) => c.dimensionless.viscosity_ratio },
      { key: 'cahn', label: 'ε/R', num: true, render: (c) => num(c.dimensionless.cahn), sortValue: (c) => c.dimensionless.cahn },
      { key: 'eh', label: 'ε/h', num: true, render: (c) => num(c.dimensionless.epsilon_over_h), sortValue: (c) => c.dimensionless.epsilon_over_h },
    ], 'cells');
    const cellA = el('select', { id: 'contrast-a' });
    const cellB = el('select', { id: 'contrast-b' });
    const contrastBox = el('div', { class: 'figure', id: 'contrast' });
    const contrastNote = el('p', { id: 'contrast-note' });
    // The summary contrast: one pre-declared number per question (each seed's time
    // average over a window, then a permutation test and, with a margin, TOST) instead
    // of reading one interval per output time.
    const numberInput = (id, placeholder, title) => el('input', { type: 'number', id, step: 'any', min: '0', placeholder, title, class: 'narrow' });
    const summaryFrom = numberInput('summary-from', 'from s', 'start of the window, s');
    const summaryTo = numberInput('summary-to', 'to s', 'end of the window, s');
    const summaryMargin = numberInput('summary-margin', '± margin', 'equivalence margin, in the metric\'s units (optional)');
    // Kept in the URL as ?from=&to=&margin=.
    const summaryInputs = [[summaryFrom, 'from'], [summaryTo, 'to'], [summaryMargin, 'margin']];
    for (const [input, key] of summaryInputs) {
      if (wanted.get(key) && Number.isFinite(Number(wanted.get(key)))) input.value = wanted.get(key);
    }
    const contrastWindow = el('p', { id: 'contrast-window' });
    function summaryQuery() {
      if (summaryFrom.value === '' || summaryTo.value === '') return '';
      const margin = summaryMargin.value !== '' ? `&margin=${encodeURIComponent(summaryMargin.value)}` : '';
      return `&from_s=${encodeURIComponent(summaryFrom.value)}&to_s=${encodeURIComponent(summaryTo.value)}${margin}`;
    }
    function summaryText(s, metric, method) {
      const interval = s.ci_low != null
        ? ` [${num(s.ci_low)}, ${num(s.ci_high)}] (95 %)`
        : s.all_equal ? ' (every seed gives this difference, so there is no interval)' : ' (no interval: fewer than two seeds)';
      const seeds = `${s.n} ${method === 'paired' ? 'pairs of seeds' : 'seeds'}${s.left_out ? `, ${s.left_out} left out` : ''}`;
      let equivalence = '';
      if (s.margin != null) {
        equivalence = s.equivalent == null
          ? `; equivalence within ±${num(s.margin)} cannot be tested`
          : `; ${s.equivalent ? 'equivalent' : 'not shown equivalent'} within ±${num(s.margin)}${s.p_tost != null ? ` (TOST p = ${num(s.p_tost)})` : ''}`;
      }
      return `Time average of ${metric} over ${num(s.from_s)}–${num(s.to_s)} s: a − b = ${num(s.difference)}${interval}, `
        + `permutation p = ${num(s.p_permutation)} (${s.exact ? 'exact over' : 'Monte Carlo,'} ${s.permutations} assignments), ${seeds}${equivalence}.`;
    }
    let contrastPlot = null;
    // Each input's change asks again; a reply that arrives after a later request's is
    // dropped, so the page shows the contrast of the inputs as they are now.
    let contrastRequest = 0;
    async function drawContrast() {
      if (!cellA.value || !cellB.value) return;
      const metric = metricSel.value || 'domain_count';
      const q = `metric=${encodeURIComponent(metric)}&a=${encodeURIComponent(cellA.value)}&b=${encodeURIComponent(cellB.value)}${poolQuery()}${summaryQuery()}`;
      const request = ++contrastRequest;
      const c = await api(`/sweeps/${id}/contrasts?${q}`);
      if (request !== contrastRequest) return;
      const width = Math.max(480, Math.min(1360, app.clientWidth - 8));
      if (contrastPlot) contrastPlot.destroy();
      contrastBox.replaceChildren();
      const withCi = c.points.filter((p) => p.ci_low != null);
      const excluding = withCi.filter((p) => p.ci_low > 0 || p.ci_high < 0).length;
      if (c.points.length) {
        const fig = contrastFigure(c, axisSel.value, width);
        contrastPlot = new uPlot(fig.opts, fig.data, contrastBox);
      }
      contrastNote.replaceChildren(
        el('span', { id: 'contrast-summary' }, `${c.method}: ${excluding} of ${withCi.length} output times with an interval have a ${Math.round(100 * c.confidence)} % interval that excludes 0.`),
        el('span', { class: 'note' }, ` ${c.method_reason}.`),
        el('a', { href: `${API}/sweeps/${id}/contrasts.csv?${q}`, download: `sweep-${id}-contrast.csv` }, ' contrast.csv'),
      );
      contrastWindow.replaceChildren(c.summary
        ? el('span', { id: 'summary-text' }, summaryText(c.summary, metric, c.method))
        : el('span', { class: 'note' }, 'Give a window (and optionally a margin) for one pre-declared number instead of one interval per output time.'));
      page.contrast = { method: c.method, points: c.points.length, excluding, a: c.a.cell_id, b: c.b.cell_id, summary: c.summary || null };
    }
    for (const s of [cellA, cellB, ...summaryInputs.map(([input]) => input)]) s.addEventListener('change', () => drawContrast().catch((e) => { contrastNote.textContent = e.message; }));

    const specGiven = el('pre', { id: 'spec' });
    const specNormalized = el('pre', { id: 'normalized' });
    app.replaceChildren(
      heading,
      el('div', { class: 'toolbar' }, actions, el('span', { class: 'muted' }, 'CSV:'), downloads),
      message,
      facts,
      el('h2', {}, 'Domain coarsening across seeds'),
      el('div', { class: 'toolbar' },
        el('label', { for: 'metric' }, 'metric'), metricSel,
        el('label', { for: 'band' }, 'band'), bandSel,
        el('label', { for: 'axis' }, 'axis'), axisSel,
        el('label', {}, obsBox, ' observations'),
        el('label', { title: 'each cell with the cells of the same configuration and solver version in every sweep, one run per seed' }, poolBox, ' pool across sweeps'),
        el('span', { class: 'muted' }, 'download figure:'), svgLink, pngLink),
      figure, axisNote, inside, ranking,
      sliceSection,
      el('h2', {}, 'Cells'),
      el('p', { class: 'note' }, 'Pe = V·R/D compares transport by the line-tension-driven flow (speed scale V = σ_eff/η̄) with diffusion over the vesicle radius; ε/h is how many mesh cells the interface width spans.'),
      cellsTable.table,
      el('h2', {}, 'Contrast of two cells'),
      el('div', { class: 'toolbar' },
        el('label', { for: 'contrast-a' }, 'a'), cellA,
        el('label', { for: 'contrast-b' }, 'minus b'), cellB,
        el('label', { for: 'summary-from' }, 'summary over'), summaryFrom,
        el('label', { for: 'summary-to' }, '–'), summaryTo,
        el('label', { for: 'summary-margin' }, 's, margin'), summaryMargin),
      contrastWindow, contrastBox, contrastNote,
      el('h2', {}, 'Observations'),
      el('p', { class: 'note' }, 'Measured values to compare with the envelope: CSV with columns t_s, metric, value and optionally cell_id, label (e.g. one label per vesicle).'),
      el('div', { class: 'toolbar' }, file, el('label', {}, replace, ' replace existing'), upload, clear),
      obsStatus,
      el('h2', {}, 'Runs'),
      el('div', { class: 'toolbar' }, el('label', { for: 'run-state' }, 'show'), stateFilter),
      runsTable.table,
      el('h2', {}, 'Spec'),
      el('details', {}, el('summary', {}, 'as submitted'), specGiven),
      el('details', {}, el('summary', {}, 'normalized (defaults filled in, axes expanded)'), specNormalized),
    );

    function showSweep() {
      heading.replaceChildren(`Sweep ${sweep.id}: ${sweep.name || '(unnamed)'} `, badge(sweep.state));
      const n = sweep.normalized;
      const solver = n.solver;
      const c = sweep.counts;
      facts.replaceChildren(...[
        ['composition', `${n.composition.name} (area fraction ${num(n.composition.area_fraction)})`],
        ['model', `${(n.model.length ? n.model : [solver.model]).join(' and ')}, level ${(n.level.length ? n.level : [solver.level]).join(' and ')}, line-tension scale k = ${((n.line_tension_scale || []).length ? n.line_tension_scale : [solver.line_tension_scale ?? 1]).map(num).join(' and ')}${rootsText(n)}, to t = ${num(solver.t_final_s)} s`],
        ['cells × seeds', `${sweep.cells} × ${n.seeds.length} = ${sweep.runs} runs`],
        ['runs', countsText(c)],
        ['progress', [bar(sweep.progress), ' ', pct(sweep.progress),
          sweep.state === 'active' && sweep.eta_s != null ? ` · ETA ${duration(sweep.eta_s)}` : '']],
        ['created', when(sweep.created_at)],
        ...(sweep.calibration ? [['calibration', el('a', { href: `/calibrations/${sweep.calibration.calibration_id}` },
          `point ${sweep.calibration.point} of calibration ${sweep.calibration.calibration_id}`)]] : []),
        ...(sweep.warnings.length ? [['warnings', el('ul', { class: 'warn', id: 'warnings' }, ...sweep.warnings.map((w) => el('li', {}, w)))]] : []),
      ].flatMap(([k, v]) => [el('dt', {}, k), el('dd', {}, v)]));
      const s = sweep.state;
      const enabled = {
        cancel: s === 'active' || s === 'paused',
        pause: s === 'active',
        resume: s === 'paused',
        retry: s !== 'cancelled' && c.failed + c.cancelled > 0,
      };
      for (const b of actions) b.disabled = !enabled[b.textContent];
      specGiven.textContent = JSON.stringify(sweep.spec, null, 2);
      specNormalized.textContent = JSON.stringify(sweep.normalized, null, 2);
    }

    function showRuns() {
      const f = stateFilter.value;
      runsTable.set(f ? page.runs.filter((r) => r.state === f) : page.runs);
    }

    let plot = null;
    let shape = '';
    async function drawFigure(rebuild) {
      const metric = metricSel.value || wanted.get('metric') || 'domain_count';
      const wantObs = obsBox.checked;
      const [stats, obs, env] = await Promise.all([
        api(`/sweeps/${id}/stats?metric=${encodeURIComponent(metric)}${poolQuery()}`),
        wantObs ? api(`/sweeps/${id}/observations?metric=${encodeURIComponent(metric)}`) : null,
        wantObs ? api(`/sweeps/${id}/envelope?metric=${encodeURIComponent(metric)}${poolQuery()}`) : null,
      ]);
      if (!metricSel.options.length) {
        fillMetrics(metricSel, stats.metrics, metric);
      }
      vary = varying(stats.cells);
      figureLinks(metric);
      const width = Math.max(480, Math.min(1360, app.clientWidth - 8));
      const fig = envelopeFigure(stats, metric, bandSel.value, axisSel.value,
        obs ? obs.observations : [], width);
      const key = JSON.stringify([metric, bandSel.value, axisSel.value, fig.meta.length, fig.groups]);
      if (plot && !rebuild && key === shape) {
        plot.setData(fig.data);
      } else {
        if (plot) plot.destroy();
        figure.replaceChildren();
        plot = new uPlot(fig.opts, fig.data, figure);
        shape = key;
      }
      axisNote.textContent = axisSel.value === 'linear' ? ''
        : `Time axis: linear below ${tick(fig.opts.scales.x.asinh)} s and logarithmic above (asinh scale), so t = 0 is on the axis.`;
      if (env && env.rows.length) {
        const o = env.overall;
        const notCompared = env.rows.filter((r) => r.inside == null).length;
        const per = env.by_label.filter((l) => l.key != null)
          .map((l) => `${l.key} ${l.inside}/${l.compared}`).join(', ');
        inside.replaceChildren(
          el('span', { class: 'inside', id: 'inside-fraction' },
            o.fraction == null ? 'No observation lies within the computed times.'
              : `${o.inside} of ${o.compared} observation–cell pairs inside the computed [min, max] (${pct(o.fraction)})`),
          per ? `; by label: ${per}` : '',
          notCompared ? `; ${notCompared} outside the computed times, not compared` : '',
          el('span', { class: 'note', title: env.interpolation }, ' (between output times the band holds the earlier output, as drawn)'),
        );
        const scores = await api(`/sweeps/${id}/scores?metric=${encodeURIComponent(metric)}${poolQuery()}`);
        ranking.replaceChildren(...fitRanking(scores, stats.cells));
      } else {
        inside.replaceChildren(wantObs ? el('span', { class: 'note' }, 'No observations of this metric. Upload a CSV below to compare measured values with the envelope.') : '');
        ranking.replaceChildren();
      }
      page.figure = {
        metric, band: bandSel.value, axis: axisSel.value,
        x: Array.from(fig.x),
        cells: fig.meta.map((m) => ({ cell_id: m.cell_id, label: m.label, mean: m.mean, low: m.lo, high: m.hi })),
        bands: fig.opts.bands.length,
        series: fig.opts.series.length - 1,
        observations: fig.observed,
        inside: env ? env.overall : null,
        xTicks: fig.opts.axes[0].splits && fig.x.length ? fig.opts.axes[0].splits(plot, 0, fig.x[0], fig.x[fig.x.length - 1]) : null,
        drawnAtMs: performance.now(),
      };
      document.body.dataset.figure = String((Number(document.body.dataset.figure) || 0) + 1);
    }
    function keepInUrl() {
      const q = new URLSearchParams();
      if (metricSel.value) q.set('metric', metricSel.value);
      q.set('band', bandSel.value);
      q.set('axis', axisSel.value);
      if (!obsBox.checked) q.set('obs', '0');
      if (poolBox.checked) q.set('pool', '1');
      if (cellA.value) q.set('a', cellA.value);
      if (cellB.value) q.set('b', cellB.value);
      for (const [input, key] of summaryInputs) {
        if (input.value !== '') q.set(key, input.value);
      }
      if (sliceParam.value) q.set('slice', sliceParam.value);
      if (sliceAt.value !== '') q.set('slice_at', sliceAt.value);
      if (sliceY.value !== 'metric') q.set('slice_y', sliceY.value);
      history.replaceState(null, '', `${location.pathname}?${q}`);
    }
    for (const s of [metricSel, bandSel, axisSel, obsBox, poolBox, cellA, cellB, ...summaryInputs.map(([input]) => input), sliceParam, sliceAt, sliceY]) s.addEventListener('change', keepInUrl);
    for (const s of [metricSel, bandSel, axisSel, obsBox, poolBox]) s.addEventListener('change', () => drawFigure(true).catch(showError));
    for (const s of [metricSel, poolBox]) s.addEventListener('change', () => drawSlice());
    for (const s of [metricSel, axisSel, poolBox]) s.addEventListener('change', () => drawContrast().catch((e) => { contrastNote.textContent = e.message; }));
    function showError(e) {
      inside.replaceChildren(el('span', { class: 'error' }, e.message));
    }

    async function refresh() {
      const [s, runs, cells] = await Promise.all([api(`/sweeps/${id}`), allRuns(id), api(`/sweeps/${id}/cells`)]);
      sweep = s;
      page.sweep = s;
      page.runs = runs;
      cellsTable.set(cells.cells.map((c) => ({ ...c, id: c.cell_id })));
      if (!cellA.options.length) {
        const vary = varying(cells.cells);
        for (const [k, sel, key] of [[0, cellA, 'a'], [1, cellB, 'b']]) {
          const known = cells.cells.some((c) => c.cell_id === wanted.get(key));
          cells.cells.forEach((c, i) => sel.append(el('option', {
            value: c.cell_id, selected: known ? c.cell_id === wanted.get(key) : i === k,
          }, `${c.cell_id}: ${cellLabel(c, vary)}`)));
        }
      }
      if (!sliceParam.options.length) {
        const numeric = varying(cells.cells).filter(([k]) => SLICE_KEYS[k]);
        for (const [k, name] of numeric) sliceParam.append(el('option', { value: SLICE_KEYS[k] }, name));
        sliceSection.hidden = !numeric.length;
        // The slice's choices from the URL too (?slice=&slice_at=&slice_y=).
        if ([...sliceParam.options].some((o) => o.value === wanted.get('slice'))) sliceParam.value = wanted.get('slice');
        if (wanted.get('slice_at') && Number.isFinite(Number(wanted.get('slice_at')))) sliceAt.value = wanted.get('slice_at');
        if ([...sliceY.options].some((o) => o.value === wanted.get('slice_y'))) sliceY.value = wanted.get('slice_y');
      }
      showSweep();
      showRuns();
      await drawFigure(false);
      await drawSlice();
      if (cells.cells.length > 1) await drawContrast().catch((e) => { contrastNote.textContent = e.message; });
      if (sweep.state === 'active') later(() => refresh().catch(showError));
    }
    showSweep();
    await refresh();
  }

  async function runPage(app, id) {
    const heading = el('h1');
    const facts = el('dl', { class: 'facts' });
    const metricSel = el('select', { id: 'metric' });
    const axisSel = el('select', { id: 'axis' },
      el('option', { value: 'symlog' }, 'log time (t = 0 shown)'),
      el('option', { value: 'linear' }, 'linear time'));
    const figure = el('div', { class: 'figure', id: 'figure' });
    const attempts = sortableTable([
      { key: 'attempt', label: 'attempt', num: true },
      { key: 'worker_name', label: 'worker', render: (a) => `${a.worker_name} (#${a.worker_id})` },
      { key: 'started_at', label: 'started', render: (a) => when(a.started_at) },
      { key: 'ended_at', label: 'ended', render: (a) => when(a.ended_at) },
      { key: 'outcome', label: 'outcome', render: (a) => badge(a.outcome) },
      { key: 'samples', label: 'samples', num: true },
      { key: 'error', label: 'error', render: (a) => [a.error_class ? `${a.error_class}: ` : '', a.error || ''] },
    ], 'attempts');
    const provenance = el('pre', { id: 'provenance' });
    const config = el('pre', { id: 'config' });
    const snapshotsBox = el('div', { id: 'snapshots', class: 'snapshots' });
    const snapshotsHead = el('h2', { hidden: true }, 'Snapshots');
    app.replaceChildren(heading, facts,
      el('h2', {}, 'Time series'),
      el('div', { class: 'toolbar' }, el('label', { for: 'metric' }, 'metric'), metricSel,
        el('label', { for: 'axis' }, 'axis'), axisSel),
      figure,
      snapshotsHead, snapshotsBox,
      el('h2', {}, 'Attempts'), attempts.table,
      el('h2', {}, 'Provenance'),
      el('details', { open: true }, el('summary', {}, 'run.json of the succeeded attempt'), provenance),
      el('details', {}, el('summary', {}, 'solver configuration'), config));
    let plot = null;
    let run = null;
    let series = null;
    // The run's snapshots as the worker rendered them (colour bar, time label), each
    // fetched with the page's token and shown from memory; redrawn when more arrive.
    let shown = -1;
    async function showSnapshots() {
      const list = await api(`/runs/${id}/snapshots`);
      snapshotsHead.hidden = !list.snapshot_times_s.length;
      const ready = list.snapshots.filter((s) => s.png);
      if (ready.length === shown) return;
      shown = ready.length;
      const items = await Promise.all(ready.map(async (s) => {
        const r = await fetchAuthorized(s.png);
        const src = r.ok ? URL.createObjectURL(await r.blob()) : '';
        return el('figure', { class: 'snapshot' },
          el('img', { src, alt: `the phase field at t = ${num(s.t_s)} s`, width: 320, height: 320 }),
          el('figcaption', {}, `t = ${num(s.t_s)} s · `,
            el('a', { href: s.png, download: `run-${id}-t${s.t_s}s.png` }, 'PNG'), ' · ',
            s.vtu ? el('a', { href: s.vtu, download: `run-${id}-t${s.t_s}s.vtu` }, 'VTU (ParaView)') : ''));
      }));
      const missing = list.snapshot_times_s.length - ready.length;
      snapshotsBox.replaceChildren(...items,
        missing > 0 ? el('p', { class: 'note' }, `${missing} of ${list.snapshot_times_s.length} snapshot times not reached or not uploaded yet.`) : '');
      page.snapshots = ready.map((s) => ({ t_s: s.t_s, png: s.png, vtu: s.vtu }));
    }
    function draw() {
      const metric = metricSel.value || 'domain_count';
      const x = series.samples.map((s) => s.t_s);
      const y = series.samples.map((s) => s[metric]);
      const integer = INTEGER_METRICS.has(metric);
      const positive = x.find((t) => t > 0);
      const opts = {
        width: Math.max(480, Math.min(1360, app.clientWidth - 8)), height: 380,
        scales: { x: axisSel.value === 'linear' ? { time: false } : { time: false, distr: 4, asinh: positive || 1 } },
        axes: [
          timeAxis(axisSel.value !== 'linear', positive || 1),
          { label: metric + (UNITS[metric] ? ` (${UNITS[metric]})` : ''), size: 64, incrs: integer ? INT_INCRS : undefined,
            values: (u, s) => s.map((v) => (integer && !Number.isInteger(v) ? '' : tick(v))) },
        ],
        series: [{ label: 't (s)', value: (u, v) => tick(v) },
          { label: metric, stroke: PALETTE[0], width: 2, paths: uPlot.paths.stepped({ align: 1 }) }],
      };
      if (plot) plot.destroy();
      figure.replaceChildren();
      plot = new uPlot(opts, [x, y], figure);
      page.figure = { metric, x, y };
    }
    for (const s of [metricSel, axisSel]) s.addEventListener('change', draw);
    async function refresh() {
      [run, series] = await Promise.all([api(`/runs/${id}`), api(`/runs/${id}/timeseries`)]);
      page.run = run;
      document.title = `raftsweep: run ${id}`;
      heading.replaceChildren(`Run ${run.id} `, badge(run.state));
      const c = run.cell;
      const p = run.progress;
      facts.replaceChildren(...[
        ['sweep', el('a', { href: `/sweeps/${run.sweep_id}` }, `sweep ${run.sweep_id}`)],
        ['cell', `${cellLabel(c, [])} (${run.cell_id})`],
        ['composition', `${c.composition.name}, ${c.solver.model}, level ${c.solver.level}, k = ${num(c.solver.line_tension_scale ?? 1)}${(c.solver.potential_root ?? SYMMETRIC_ROOT) !== SYMMETRIC_ROOT ? `, potential root a = ${num(c.solver.potential_root)}` : ''}`],
        ['flow numbers', flowNumbers(run.dimensionless)],
        ['seed', run.seed],
        ...(run.reused_from != null ? [['result', ['reused from ', el('a', { href: `/runs/${run.reused_from}`, id: 'reused-from' }, `run ${run.reused_from}`), ' (same cell identity and seed, computed there)']]] : []),
        ['progress', `t = ${num(p.t_s)} of ${num(p.t_final_s)} s, ${p.steps} steps, wall ${duration(p.wall_s)}`],
        ['attempts', `${run.attempts_used} of ${run.max_attempts}`],
        ['outputs', run.samples],
        ['created', when(run.created_at)],
        ['finished', when(run.finished_at) || '—'],
        ...(run.error ? [['error', el('span', { class: 'error' }, run.error)]] : []),
      ].flatMap(([k, v]) => [el('dt', {}, k), el('dd', {}, v)]));
      attempts.set(run.attempts.map((a) => ({ ...a, id: a.attempt })));
      provenance.textContent = run.provenance ? JSON.stringify(run.provenance, null, 2) : 'Not yet: the run has not succeeded.';
      config.textContent = JSON.stringify(run.config, null, 2);
      if (!metricSel.options.length && series.samples.length) {
        const keys = Object.keys(series.samples[0]).filter((k) => k !== 'output_index' && k !== 't_s');
        fillMetrics(metricSel, keys, 'domain_count');
      }
      if (series.samples.length) draw();
      else figure.replaceChildren(el('p', { class: 'muted' }, 'No outputs yet.'));
      if (run.config.snapshot_times_s && run.config.snapshot_times_s.length) await showSnapshots();
      if (['queued', 'running', 'retry_wait'].includes(run.state)) later(() => refresh().catch(() => {}));
    }
    await refresh();
  }

  async function route() {
    stopRefresh();
    const app = document.getElementById('app');
    const path = location.pathname;
    let m;
    try {
      if (path === '/') await sweepsPage(app);
      else if ((m = path.match(/^\/sweeps\/(\d+)$/))) await sweepPage(app, Number(m[1]));
      else if ((m = path.match(/^\/runs\/(\d+)$/))) await runPage(app, Number(m[1]));
      else if ((m = path.match(/^\/calibrations\/(\d+)$/))) await calibrationPage(app, Number(m[1]));
      else app.replaceChildren(el('p', { class: 'error' }, `No page at ${path}.`));
    } catch (e) {
      app.replaceChildren(el('p', { class: 'error', id: 'page-error' }, e.message || String(e)));
    }
  }

  route();
})();
