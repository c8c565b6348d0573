// The calib dashboard: hash routes over the REST API (docs/api.md). No build step.

import { api, token, watchJob, isTerminal, ApiError, download } from './api.js';
import { h, fmt, when, stateBadge, toast, splitCsvLine, parseCsv, downloadButton, datasetLabel, timing } from './dom.js';
import { liveChart, scatter, lineChart } from './plot.js';
import { KINDS, kindOf } from './kinds/index.js';
import { formFields } from './schema.js';
import { OUTPUTS, codeButton, modelsOf, srJobFor, srJobLabel, srJobsWithTargets, validityLines } from './models.js';

const main = document.getElementById('main');
let leave = null; // stops the current page's streams

const routes = [
  [/^#\/datasets\/([^/]+)$/, datasetPage],
  [/^#\/datasets$/, datasetsPage],
  [/^#\/jobs\/([^/]+)$/, jobPage],
  [/^#\/jobs$/, jobsPage],
  [/^#\/new(?:\/([a-z_]+))?(?:\?.*)?$/, newJobPage],
  [/^#\/models$/, modelsPage],
];

async function route() {
  if (leave) { leave(); leave = null; }
  const hash = location.hash || '#/datasets';
  const [re, page] = routes.find(([re]) => re.test(hash)) || [/^/, datasetsPage];
  const args = (hash.match(re) || []).slice(1).map((a) => a && decodeURIComponent(a));
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (hash.startsWith('#/' + a.dataset.nav)) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  main.replaceChildren(h('p', { class: 'muted' }, 'Loading…'));
  try {
    await page(...args);
  } catch (e) {
    main.replaceChildren(h('h1', {}, 'Something went wrong'), errorBox(e));
  }
  main.focus({ preventScroll: true });
}

function errorBox(e) {
  const msg = e instanceof ApiError ? `${e.message} (${e.code})` : String(e.message || e);
  return h('p', { class: 'refusal', role: 'alert' }, msg,
    e instanceof ApiError && e.status === 401 ? ' Enter the API token at the top right.' : '');
}

// ---------------------------------------------------------------- datasets

async function datasetsPage() {
  const [{ datasets }, { engines }] = await Promise.all([api('/datasets'), api('/engines')]);
  // demoNotice gives null when there is nothing to point at: left out, not shown as text.
  main.replaceChildren(...[h('h1', {}, 'Datasets'), await demoNotice(datasets), uploadCard(engines), listCard(datasets)].filter(Boolean));
}

/** On an empty database the server queues a testbench job that measures the demo datasets: point at it. */
async function demoNotice(datasets) {
  if (datasets.length) return null;
  const { jobs } = await api('/jobs?kind=testbench');
  const pending = (jobs || []).find((j) => !isTerminal(j.state));
  return pending ? h('p', { class: 'card', id: 'demo-notice' }, 'The virtual test bench is measuring the demo datasets: ',
    h('a', { href: `#/jobs/${pending.id}` }, 'watch its job'), '. They appear here when it is done.') : null;
}

function listCard(datasets) {
  if (!datasets.length) return h('div', { class: 'card', id: 'dataset-card' }, h('p', { class: 'muted' }, 'No datasets yet: upload one above.'));
  return h('div', { class: 'card scroll', id: 'dataset-card' }, h('table', { id: 'dataset-list' },
    h('thead', {}, h('tr', {}, ['name', 'kind', 'engine', 'rows', 'columns', 'uploaded', 'id'].map((c) => h('th', { class: c === 'rows' ? 'num' : '' }, c)))),
    h('tbody', {}, [...datasets].reverse().map((d) => h('tr', {},
      h('td', {}, h('a', { href: `#/datasets/${d.id}` }, d.name)), h('td', {}, d.kind), h('td', { class: 'small' }, d.meta?.name || '–'), h('td', { class: 'num' }, d.rows),
      h('td', { class: 'small' }, (d.columns || []).join(', ')), h('td', { class: 'small' }, when(d.created_at)),
      h('td', { class: 'small muted' }, d.id))))));
}

function uploadCard(engines) {
  const file = h('input', { type: 'file', id: 'upload-file', accept: '.csv,text/csv' });
  const name = h('input', { id: 'upload-name', placeholder: 'from the file name' });
  const kind = h('select', { id: 'upload-kind' }, ['static', 'transient', 'table'].map((k) => h('option', { value: k }, k)));
  const engine = h('select', { id: 'upload-engine' }, h('option', { value: '' }, '(none)'),
    engines.map((e) => h('option', { value: e.name }, e.name)));
  const out = h('div', { id: 'upload-result', 'aria-live': 'polite' });
  const drop = h('div', { class: 'drop', id: 'drop-zone' }, 'Drop a CSV file here, or choose one: ', file);
  let chosen = null;
  const pick = (f) => {
    chosen = f;
    if (f && !name.value) name.value = f.name.replace(/\.csv$/i, '');
    out.replaceChildren(f ? h('p', { class: 'small' }, `Selected ${f.name} (${f.size} bytes).`) : '');
  };
  file.addEventListener('change', () => pick(file.files[0]));
  drop.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
  drop.addEventListener('dragleave', () => drop.classList.remove('over'));
  drop.addEventListener('drop', (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    if (e.dataTransfer.files[0]) pick(e.dataTransfer.files[0]);
  });
  const submit = h('button', { type: 'submit', id: 'upload-submit' }, 'Upload');
  const form = h('form', { class: 'card', id: 'upload-form' }, h('h2', {}, 'Upload'), drop,
    h('div', { class: 'row' }, field('Name', name), field('Kind', kind), field('Engine', engine, 'Built-in engine metadata (needed by some job kinds).'), submit), out);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    if (!chosen) { out.replaceChildren(h('p', { class: 'field-error' }, 'Choose a file first.')); return; }
    submit.disabled = true;
    const text = await chosen.text();
    const q = new URLSearchParams({ name: name.value || chosen.name, kind: kind.value });
    if (engine.value) q.set('engine', engine.value);
    try {
      const ds = await api('/datasets?' + q, { method: 'POST', body: text, type: 'text/csv' });
      out.replaceChildren(h('p', { id: 'upload-ok' }, 'Stored ', h('a', { href: `#/datasets/${ds.id}` }, ds.name), ` (${ds.rows} rows).`));
      toast(`Uploaded ${ds.name}`);
      const { datasets } = await api('/datasets');
      document.getElementById('dataset-card')?.replaceWith(listCard(datasets));
    } catch (err) {
      out.replaceChildren(refusalView(err, text));
    } finally {
      submit.disabled = false;
    }
  });
  return form;
}

/** The refusal of an upload, with the offending line of the file and its cell highlighted. */
function refusalView(err, text) {
  if (!(err instanceof ApiError)) return errorBox(err);
  const d = err.details || {};
  const box = h('div', { class: 'refusal', role: 'alert', id: 'upload-refusal' },
    h('h3', {}, 'Refused' + (d.line ? ` at line ${d.line}` : '') + (d.column ? `, column ${d.column}` : '') + (d.column_name ? ` (${d.column_name})` : '')),
    h('p', {}, err.message), d.rule ? h('p', { class: 'small muted' }, 'rule: ', h('code', {}, d.rule)) : null);
  if (d.line) {
    const lines = text.split(/\r?\n/);
    const line = lines[d.line - 1];
    if (line !== undefined) {
      const pre = h('pre', { 'data-line': d.line }, h('span', { class: 'lineno' }, `${d.line} │ `));
      if (d.column) {
        const cells = splitCsvLine(line);
        cells.forEach((c, i) => {
          if (i) pre.append(',');
          pre.append(i === d.column - 1 ? h('mark', { title: `column ${d.column}` }, c === '' ? '\u2423' : c) : c);
        });
      } else pre.append(line);
      box.append(pre);
    }
  }
  return box;
}

function field(label, input, help) {
  const id = input.id || 'f-' + Math.random().toString(36).slice(2);
  input.id = id;
  return h('div', { class: 'field' }, h('label', { for: id }, label), input, help ? h('span', { class: 'help' }, help) : null);
}

async function datasetPage(id) {
  const ds = await api(`/datasets/${encodeURIComponent(id)}`);
  const csv = parseCsv(await api(`/datasets/${encodeURIComponent(id)}/csv`, { as: 'text' }));
  const numeric = csv.header.filter((_, i) => csv.columns[i].some((v) => typeof v === 'number'));
  const units = new Map((ds.stats || []).map((s) => [s.name, s.unit]));
  const withUnit = (c) => (units.get(c) && units.get(c) !== '-' ? `${c} [${units.get(c)}]` : c);
  const stats = h('table', { id: 'column-stats' },
    h('thead', {}, h('tr', {}, h('th', {}, 'column'), h('th', {}, 'unit'), ['min', 'mean', 'max'].map((c) => h('th', { class: 'num' }, c)))),
    h('tbody', {}, (ds.stats || []).map((s) => h('tr', {}, h('td', {}, s.name), h('td', { class: 'small' }, s.unit ?? '–'),
      h('td', { class: 'num' }, fmt(s.min)), h('td', { class: 'num' }, fmt(s.mean)), h('td', { class: 'num' }, fmt(s.max))))));
  // A transient is a time series: its signals are plotted against t (a scatter of n_e against
  // nox at one speed would be a vertical line).
  const timeSeries = ds.kind === 'transient' && numeric.includes('t');
  const sel = (id, pick) => h('select', { id }, numeric.map((c) => h('option', { value: c, selected: c === pick }, c)));
  const firstOf = (names, fallback) => names.find((n) => numeric.includes(n)) || fallback;
  const xs = sel('scatter-x', timeSeries ? 't' : firstOf(['n_e'], numeric[0]));
  const ys = sel('scatter-y', firstOf(timeSeries ? ['nox', 'n_e'] : ['nox'], numeric.find((c) => c !== xs.value) || numeric[0]));
  const plot = h('div', { class: 'plot', 'data-plot': 'scatter' });
  const plotTitle = h('h2', {}, 'Scatter plot');
  const draw = () => {
    plot.replaceChildren();
    const col = (n) => csv.columns[csv.header.indexOf(n)].map((v) => (typeof v === 'number' ? v : NaN));
    const against = timeSeries && xs.value === 't';
    plot.dataset.plot = against ? 'timeseries' : 'scatter';
    plotTitle.textContent = against ? 'Signal against time' : 'Scatter plot';
    if (against) {
      lineChart(plot, { x: col('t'), xLabel: withUnit('t'), yLabel: withUnit(ys.value),
        series: [{ label: ys.value, values: col(ys.value).map((v) => (Number.isFinite(v) ? v : null)) }] });
    } else scatter(plot, [{ label: ds.name, xs: col(xs.value), ys: col(ys.value) }], { xLabel: withUnit(xs.value), yLabel: withUnit(ys.value) });
  };
  xs.addEventListener('change', draw);
  ys.addEventListener('change', draw);
  const del = h('button', { type: 'button', class: 'danger', onclick: async () => {
    if (!confirm(`Delete ${ds.name}?`)) return;
    try { await api(`/datasets/${encodeURIComponent(id)}`, { method: 'DELETE' }); location.hash = '#/datasets'; } catch (e) { toast(e.message, true); }
  } }, 'Delete');
  const csvName = `${ds.name.replace(/[^A-Za-z0-9._-]+/g, '_')}.csv`;
  const csvLink = h('a', { class: 'button secondary', id: 'dataset-csv', href: `/api/v1/datasets/${encodeURIComponent(id)}/csv`, download: csvName,
    // With a token the download goes through fetch (a plain link cannot send the Authorization header).
    onclick: async (e) => {
      if (!token.get()) return;
      e.preventDefault();
      try { await download(`/datasets/${encodeURIComponent(id)}/csv`, csvName); } catch (err) { toast(err.message, true); }
    } }, 'Download CSV');
  main.replaceChildren(h('h1', {}, ds.name),
    h('div', { class: 'card' }, h('dl', { class: 'kv' },
      h('dt', {}, 'id'), h('dd', {}, ds.id), h('dt', {}, 'kind'), h('dd', {}, ds.kind), h('dt', {}, 'rows'), h('dd', {}, ds.rows),
      h('dt', {}, ds.source_job ? 'produced' : 'uploaded'), h('dd', {}, when(ds.created_at)),
      h('dt', {}, 'produced by'), h('dd', { id: 'dataset-source' }, ds.source_job ? h('a', { href: `#/jobs/${ds.source_job}` }, ds.source_job) : h('span', { class: 'muted' }, 'an upload')),
      h('dt', {}, 'sha256'), h('dd', { class: 'small' }, ds.sha256)),
    h('p', {}, h('a', { class: 'button secondary', href: `#/new/${ds.kind === 'transient' ? 'vsensor' : 'qss'}?dataset=${ds.id}` }, 'Run a job on it'), ' ', csvLink, ' ', del)),
    engineCard(ds.meta),
    h('div', { class: 'grid2' },
      h('div', { class: 'card scroll' }, h('h2', {}, 'Column statistics'), stats),
      h('div', { class: 'card' }, plotTitle, h('div', { class: 'row' }, field('x', xs), field('y', ys)), plot)));
  if (numeric.length) draw();
}

/** The engine metadata a dataset carries (docs/data-format.md), with units. */
function engineCard(meta) {
  if (!meta) return h('div', { class: 'card', id: 'dataset-engine' }, h('h2', {}, 'Engine'), h('p', { class: 'muted' }, 'No engine metadata.'));
  const rows = [
    ['name', meta.name, ''], ['displacement V_d', meta.displacement * 1e3, 'l'], ['stroke S', meta.stroke * 1e3, 'mm'],
    ['cylinders n_cyl', meta.cylinders, ''], ['compression ratio r_c', meta.compression_ratio, ''],
    ['lower heating value H_l', meta.lower_heating_value / 1e6, 'MJ/kg'], ['stoichiometric air/fuel ratio σ_0', meta.stoich_afr, ''],
  ];
  return h('div', { class: 'card', id: 'dataset-engine' }, h('h2', {}, 'Engine'), h('dl', { class: 'kv' },
    rows.map(([k, v, u]) => [h('dt', {}, k), h('dd', { 'data-key': k.split(' ')[0] }, typeof v === 'number' ? fmt(v) + (u ? ` ${u}` : '') : v ?? '–')])));
}

// ---------------------------------------------------------------- jobs

/** A job's progress in one line: a finished job says how it ended, not its last phase. */
function progressText(j) {
  const p = j.progress;
  if (j.state === 'succeeded') return '100 % done';
  if (!p) return '–';
  const pct = `${Math.round(100 * (p.fraction || 0))} %`;
  return isTerminal(j.state) ? `${j.state} at ${pct} ${p.phase || ''}`.trim() : `${pct} ${p.phase || ''}`.trim();
}

async function jobsPage() {
  const { jobs } = await api('/jobs');
  main.replaceChildren(h('h1', {}, 'Jobs'), h('p', {}, h('a', { class: 'button', href: '#/new' }, 'New job')),
    h('div', { class: 'card scroll' }, jobs.length ? h('table', { id: 'job-list' },
      h('thead', {}, h('tr', {}, ['job', 'kind', 'state', 'progress', 'created', 'finished'].map((c) => h('th', {}, c)))),
      h('tbody', {}, [...jobs].reverse().map((j) => h('tr', {}, h('td', {}, h('a', { href: `#/jobs/${j.id}` }, j.id)), h('td', {}, j.kind),
        h('td', {}, stateBadge(j.state)), h('td', { class: 'small' }, progressText(j)),
        h('td', { class: 'small' }, when(j.created_at)), h('td', { class: 'small' }, when(j.finished_at))))))
      : h('p', { class: 'muted' }, 'No jobs yet.')));
}

/** Reads a form input back into a parameter value; undefined = leave to the server's default. */
function readParam(p, input) {
  if (p.type === 'set') {
    // Always sent: its default may follow another field (optimize's inputs follow the case).
    const v = [...input.querySelectorAll('input:checked')].map((c) => c.value);
    if (p.required && !v.length) throw fieldError(p.name, 'choose at least one');
    return v;
  }
  const raw = input.type === 'checkbox' ? input.checked : input.value.trim();
  if (p.type === 'bool') return raw === Boolean(p.default) ? undefined : raw;
  if (raw === '') {
    if (p.required) throw fieldError(p.name, 'required');
    return undefined;
  }
  let v;
  if (p.type === 'int' || p.type === 'number') {
    v = Number(raw);
    if (!Number.isFinite(v) || (p.type === 'int' && !Number.isInteger(v))) throw fieldError(p.name, `not ${p.type === 'int' ? 'a whole number' : 'a number'}`);
  } else if (p.type === 'list') v = raw.split(',').map((s) => s.trim()).filter(Boolean);
  else if (p.type === 'numbers') {
    v = raw.split(',').map((s) => s.trim()).filter(Boolean).map(Number);
    if (!v.every(Number.isFinite)) throw fieldError(p.name, 'not a list of numbers');
  }
  else if (p.type === 'json') {
    try { v = JSON.parse(raw); } catch { throw fieldError(p.name, 'not JSON'); }
  } else v = raw;
  if (!p.required && JSON.stringify(v) === JSON.stringify(p.default)) return undefined;
  return v;
}

function fieldError(name, message) {
  const e = new Error(message);
  e.field = 'params.' + name;
  return e;
}

/**
 * The options of an enum param: `p.options` is a list of values or of {value, label}, or a
 * function of the form's context ({models}) returning one (pickers of server resources).
 */
function optionsOf(p, context) {
  const list = typeof p.options === 'function' ? p.options(context) : p.options;
  return list.map((o) => (typeof o === 'object' ? o : { value: o, label: o }));
}

function paramInput(p, context) {
  const input = paramControl(p, context);
  if (p.schema) input.dataset.schema = p.formDefault ? 'form-default' : 'default';
  if (p.schema && !p.formHelp) input.dataset.help = 'schema';
  return input;
}

function paramControl(p, context) {
  const id = 'param-' + p.name;
  const show = (v) => (v === null || v === undefined ? '' : p.type === 'json' ? JSON.stringify(v) : Array.isArray(v) ? v.join(', ') : typeof v === 'object' ? JSON.stringify(v) : String(v));
  let input;
  if (p.type === 'bool') input = h('input', { type: 'checkbox', id, checked: Boolean(p.default) });
  else if (p.type === 'enum') input = h('select', { id, 'aria-describedby': id + '-help' }, optionsOf(p, context).map((o) => h('option', { value: o.value, selected: o.value === p.default }, o.label)));
  else if (p.type === 'set') {
    // A group of checkboxes; the label's `for` points at the group, which takes the focus.
    input = h('div', { id, class: 'checks', role: 'group', tabindex: '-1', 'aria-describedby': id + '-help' },
      optionsOf(p, context).map((o) => h('label', {}, h('input', { type: 'checkbox', value: o.value, checked: (p.default || []).includes(o.value) }), ' ', o.label)));
  }
  else input = h('input', { id, value: show(p.default), inputmode: p.type === 'int' || p.type === 'number' ? 'decimal' : undefined,
    placeholder: p.placeholder ?? (p.default === null ? 'default' : undefined), 'aria-describedby': id + '-help' });
  return input;
}

async function newJobPage(kindName) {
  const query = new URLSearchParams(location.hash.split('?')[1] || '');
  const preselect = query.get('dataset');
  const { datasets } = await api('/datasets');
  // Server resources the pickers offer (a model id for vsensor and optimize).
  const context = { models: (await api('/models').catch(() => null))?.models || [],
    engines: (await api('/engines').catch(() => null))?.engines || [] };
  // Only the kinds this server runs (a release build has no test-only kinds), each with its
  // contract: the params schema the form is built from and the dataset needs.
  const contracts = new Map(((await api('/kinds').catch(() => null))?.kinds || []).map((k) => [k.kind, k]));
  const offered = KINDS.filter((k) => contracts.has(k.kind));
  const kindSel = h('select', { id: 'job-kind' }, offered.map((k) => h('option', { value: k.kind, selected: k.kind === (kindName || 'qss') }, `${k.kind} — ${k.title}`)));
  const body = h('div');
  const form = h('form', { class: 'card', id: 'job-form' }, h('div', { class: 'row' }, field('Kind', kindSel)), body);
  main.replaceChildren(h('h1', {}, 'New job'), form);
  let current = null;
  const build = () => {
    const kind = kindOf(kindSel.value);
    const contract = contracts.get(kind.kind);
    const needs = contract.datasets; // {min, max, kinds}: kinds null = any with the needed columns
    const fields = formFields(kind, contract);
    const inputs = new Map();
    const errs = new Map();
    const usable = [...datasets].reverse().filter((d) => !needs.kinds || needs.kinds.includes(d.kind));
    // The dataset chosen first: the link's, else the newest of the kind the job is usually run
    // on (`datasets.prefer`: ivs and sr on a qss derived table), else the newest usable.
    const first = preselect || (needs.min > 0 ? (usable.find((d) => d.kind === kind.datasets.prefer) || usable[0])?.id : null);
    const dsSel = h('select', { id: 'job-datasets', multiple: needs.max > 1, size: needs.max > 1 ? Math.min(6, Math.max(2, usable.length)) : undefined },
      needs.max <= 1 && needs.min === 0 ? h('option', { value: '' }, '(none)') : null,
      usable.map((d) => h('option', { value: d.id, selected: d.id === first }, datasetLabel(d))));
    const dsErr = h('span', { class: 'err', id: 'err-datasets' });
    const seed = h('input', { id: 'job-seed', value: '0', inputmode: 'numeric' });
    const seedErr = h('span', { class: 'err' });
    const fieldOf = (p) => {
        const input = paramInput(p, context);
        inputs.set(p.name, input);
        const err = h('span', { class: 'err', id: 'err-' + p.name });
        errs.set('params.' + p.name, err);
        if (p.field) errs.set(p.field, err); // a server field this form field stands for
        const name = (p.label || p.name) + (p.required ? ' *' : '');
        // A checkbox group is named by aria-labelledby (a label's `for` needs a form control).
        const label = p.type === 'set' ? h('span', { class: 'label', id: input.id + '-label' }, name) : h('label', { for: input.id }, name);
        if (p.type === 'set') input.setAttribute('aria-labelledby', input.id + '-label');
        const shown = p.type === 'set' || p.required || p.default === null || p.default === undefined || p.default === '' ? ''
          : ` Default: ${Array.isArray(p.default) ? p.default.join(', ') : typeof p.default === 'object' ? JSON.stringify(p.default) : p.default}.`;
        const range = p.min !== undefined || p.max !== undefined ? ` Range: ${p.min ?? '−∞'} … ${p.max ?? '∞'}.` : '';
        return h('div', { class: 'field' }, label, input, h('span', { class: 'help', id: input.id + '-help' }, p.help, shown, range), err);
    };
    // Params with `group: 'title'` sit in a closed <details> of that title (e.g. path constraints).
    const groups = new Map();
    // `when(context)` false: the field does not apply on this server (e.g. no combustion models) and is left out.
    const shownParams = fields.filter((p) => !p.when || p.when(context));
    for (const p of shownParams.filter((q) => q.group)) groups.set(p.group, [...(groups.get(p.group) || []), p]);
    // The schema's params the form leaves to toParams (or to the API) are named on the fieldset.
    const params = h('fieldset', { class: 'params', 'data-hidden-params': fields.hidden.join(' ') }, h('legend', {}, 'Parameters'),
      shownParams.filter((p) => !p.group).map(fieldOf),
      [...groups].map(([title, ps]) => h('details', { class: 'group' }, h('summary', {}, title), ps.map(fieldOf))));
    errs.set('datasets', dsErr);
    errs.set('seed', seedErr);
    const general = h('p', { class: 'field-error', id: 'job-error', role: 'alert' });
    body.replaceChildren(h('p', {}, kind.summary),
      h('div', { class: 'row' }, h('div', { class: 'field' }, h('label', { for: dsSel.id }, 'Datasets'), dsSel, h('span', { class: 'help' }, kind.datasets.help), dsErr),
        h('div', { class: 'field' }, h('label', { for: seed.id }, 'Seed'), seed, h('span', { class: 'help' }, 'Same seed and parameters, same result.'), seedErr)),
      params, general, h('button', { type: 'submit', id: 'job-submit' }, 'Submit'));
    current = { kind, fields, inputs, errs, dsSel, seed, general };
    // Fields that follow others (optimize's inputs follow the case, vsensor's engine the dataset).
    kind.wire?.(inputs, context, { dsSel, datasets });
    for (const [k, v] of query) { // links may preset a field: #/new/vsensor?model=mdl_...
      const input = inputs.get(k);
      if (input && 'value' in input && input.type !== 'checkbox') input.value = v;
    }
  };
  kindSel.addEventListener('change', build);
  build();
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    const { kind, fields, inputs, errs, dsSel, seed, general } = current;
    for (const el of errs.values()) el.textContent = '';
    general.textContent = '';
    const show = (fieldPath, message) => {
      // The most specific field standing for the path (params.cost.w before params.cost).
      const key = [...errs.keys()].filter((k) => fieldPath === k || fieldPath.startsWith(k + '[') || fieldPath.startsWith(k + '.'))
        .sort((a, b) => b.length - a.length)[0];
      const target = key ? errs.get(key) : general;
      target.textContent = key ? message : `${fieldPath}: ${message}`;
      const group = target.closest('details');
      if (group) group.open = true;
      target.parentElement.querySelector('input, select, textarea, [role=group]')?.focus();
    };
    try {
      const params = {};
      for (const p of fields) {
        if (!inputs.has(p.name)) continue; // left out by `when`
        const v = readParam(p, inputs.get(p.name));
        if (v !== undefined) params[p.name] = v;
        else if (p.local) params[p.name] = p.default; // form-only fields: kind.toParams turns them into params
      }
      const spec = { kind: kind.kind, datasets: [...dsSel.selectedOptions].map((o) => o.value).filter(Boolean),
        params: kind.toParams ? kind.toParams(params) : params, seed: Number(seed.value || 0) };
      const job = await api('/jobs', { method: 'POST', body: spec });
      location.hash = `#/jobs/${job.id}`;
    } catch (err) {
      if (err.field) show(err.field, err.message);
      else if (err instanceof ApiError && err.details?.field) show(err.details.field, err.message);
      else general.textContent = err.message;
    }
  });
}

async function jobPage(id) {
  let job = await api(`/jobs/${encodeURIComponent(id)}`);
  const kind = kindOf(job.kind);
  const badge = h('span', { id: 'job-state' }, stateBadge(job.state));
  const bar = h('div', { style: `width: ${100 * (job.progress?.fraction || 0)}%` });
  const barBox = h('div', { class: 'bar', id: 'job-progress', role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': 100, 'aria-label': 'progress' }, bar);
  const pct = h('span', { id: 'job-percent' });
  const phase = h('span', { id: 'job-phase' });
  const message = h('span', { id: 'job-message', class: 'muted' });
  const clock = h('span', { id: 'job-timing', class: 'small muted' });
  const live = h('div', { id: 'job-live' }); // the kind's view of a progress report (sr: the best formula)
  const chartBox = h('div', { class: 'plot', 'data-plot': 'live' });
  const chart = liveChart(chartBox, { names: kind?.metric || null, xLabel: kind?.metricX || 'progress report', xKey: kind?.metricXKey,
    yLabel: kind?.metricY || (kind?.metric || []).join(', ') });
  const cancel = h('button', { type: 'button', class: 'danger', id: 'job-cancel', onclick: async () => {
    cancel.disabled = true;
    try { await api(`/jobs/${encodeURIComponent(id)}/cancel`, { method: 'POST' }); toast('Cancel requested'); } catch (e) { toast(e.message, true); cancel.disabled = false; }
  } }, 'Cancel');
  const resultBox = h('section', { id: 'job-result' });
  const childrenBox = h('section', { id: 'job-children' }); // a sweep's children while it runs
  // Only the latest fetch is shown, and none once the sweep succeeded (its result lists them).
  let childrenFetch = 0;
  const showChildren = async () => {
    if (!kind?.children) return;
    const n = ++childrenFetch;
    const box = h('div');
    try { await kind.children(job, box); } catch (e) { box.replaceChildren(errorBox(e)); }
    if (n === childrenFetch && job.state !== 'succeeded') childrenBox.replaceChildren(box);
  };
  const errorLine = h('p', { class: 'field-error', id: 'job-error' });
  let latest = job.progress || {};
  const setProgress = (p) => {
    if (!p) return;
    latest = p;
    const f = Math.max(0, Math.min(1, p.fraction || 0));
    bar.style.width = `${100 * f}%`;
    barBox.setAttribute('aria-valuenow', Math.round(100 * f));
    pct.textContent = `${Math.round(100 * f)} %`;
    phase.textContent = p.phase || '';
    message.textContent = p.message || '';
    if (kind?.live && !isTerminal(job.state)) live.replaceChildren(kind.live(p) || '');
  };
  // Elapsed time since the job started and the time left, linear in the fraction done.
  const tick = () => {
    if (!job.started_at) { clock.textContent = job.state === 'queued' ? 'queued' : ''; return; }
    const end = job.finished_at ? Date.parse(job.finished_at) : Date.now();
    const elapsed = Math.max(0, (end - Date.parse(job.started_at)) / 1000);
    clock.textContent = isTerminal(job.state) ? `took ${timing(1, elapsed).replace(' elapsed', '')}` : timing(latest.fraction || 0, elapsed);
  };
  const ticker = setInterval(tick, 1000);
  const setState = (state, error) => {
    job.state = state;
    badge.replaceChildren(stateBadge(state));
    cancel.hidden = isTerminal(state);
    if (isTerminal(state)) {
      live.replaceChildren();
      // The last report's phase is the one the job was in; a succeeded job is done.
      if (state === 'succeeded') { phase.textContent = 'done'; pct.textContent = '100 %'; }
      else phase.textContent = `${state} during ${latest.phase || 'its first phase'}`;
    }
    errorLine.textContent = error ? (typeof error === 'string' ? error : JSON.stringify(error)) : '';
  };
  main.replaceChildren(h('h1', {}, `${job.kind} job `, h('code', { class: 'small' }, job.id), ' ', badge),
    h('div', { class: 'card' },
      h('dl', { class: 'kv' }, h('dt', {}, 'datasets'), h('dd', {}, job.datasets?.length ? job.datasets.map((d, i) => [i ? ', ' : '', h('a', { href: `#/datasets/${d}` }, d)]) : h('span', { class: 'muted' }, 'none')),
        h('dt', {}, 'created'), h('dd', {}, when(job.created_at)), h('dt', {}, 'attempts'), h('dd', {}, job.attempts),
        job.parent ? [h('dt', {}, 'sweep'), h('dd', {}, h('a', { href: `#/jobs/${job.parent}`, id: 'job-parent' }, job.parent))] : ''),
      h('h2', {}, 'Progress'), barBox, h('p', {}, pct, ' ', h('strong', {}, phase), ' ', message, ' ', cancel), h('p', {}, clock), live, errorLine, chartBox, childrenBox),
    resultBox);
  setProgress(job.progress);
  setState(job.state, job.error);
  tick();
  const showResult = async () => {
    const result = await api(`/jobs/${encodeURIComponent(id)}/result`);
    setProgress({ ...latest, fraction: 1 });
    setState(job.state, job.error);
    resultBox.replaceChildren(h('h2', {}, 'Result'));
    const card = h('div', { class: 'card' });
    resultBox.append(card);
    if (kind) kind.render(result, card, { job });
    else card.append(h('p', { class: 'muted' }, `No view for kind ${job.kind} yet; the raw result is below.`));
    const produced = result.produced_datasets || [];
    if (produced.length && !kind?.listsProduced) {
      card.append(h('p', {}, 'Produced datasets: ', produced.map((d, i) => [i ? ', ' : '', h('a', { href: `#/datasets/${d.id}` }, d.name)])));
    }
    card.append(h('details', {}, h('summary', {}, 'Result JSON'), h('pre', { class: 'json' }, JSON.stringify(result, null, 1).slice(0, 200000))));
  };
  if (isTerminal(job.state)) clearInterval(ticker);
  await showChildren();
  if (job.state === 'succeeded') { await showResult(); return; }
  if (isTerminal(job.state)) return;
  const stream = watchJob(id, {
    onProgress: (p) => {
      if (job.state === 'queued') { setState('running'); job.started_at ||= new Date().toISOString(); }
      setProgress(p); chart.push(p.metrics); showChildren();
    },
    onState: async (s) => {
      if (isTerminal(s.state)) {
        clearInterval(ticker);
        // The server's start and end times for "took …".
        try { Object.assign(job, await api(`/jobs/${encodeURIComponent(id)}`), { state: s.state }); } catch { /* keep the local times */ }
        tick();
      }
      setState(s.state, s.error);
      if (isTerminal(s.state) && kind?.children) { if (s.state === 'succeeded') { childrenFetch++; childrenBox.replaceChildren(); } else await showChildren(); }
      if (s.state === 'succeeded') {
        try { await showResult(); } catch (e) { resultBox.replaceChildren(errorBox(e)); }
      }
    },
    onError: (e) => toast(`Event stream: ${e.message}`, true),
  });
  leave = () => { clearInterval(ticker); stream(); };
}

// ---------------------------------------------------------------- models

/**
 * Raw emission models (thesis 5.8): the base maps of a qss job and the NOx / PM correction
 * formulas of sr jobs, frozen on the server. vsensor and optimize jobs name one by id.
 */
async function modelsPage() {
  const [{ models }, { jobs }] = await Promise.all([api('/models'), api('/jobs?state=succeeded')]);
  const done = (kind) => [...jobs].reverse().filter((j) => j.kind === kind);
  const jobOption = (j) => h('option', { value: j.id }, `${j.id} (${when(j.finished_at)})`);
  const name = h('input', { id: 'model-name', placeholder: 'e.g. light duty NOx' });
  const qss = h('select', { id: 'model-qss' }, done('qss').map(jobOption));
  const srJobs = await srJobsWithTargets(api, done('sr'));
  const srOption = (j) => h('option', { value: j.id }, `${srJobLabel(j)} (${when(j.finished_at)})`);
  const source = (out) => ({
    job: h('select', { id: `model-${out}-job` }, h('option', { value: '' }, '(none)'), srJobs.map(srOption)),
    dataset: h('input', { id: `model-${out}-dataset`, value: '0', inputmode: 'numeric', size: 4 }),
  });
  const sources = Object.fromEntries(OUTPUTS.map((o) => [o.name, source(o.name)]));
  // Only an sr job on the output's correction factor is preselected (NOx's, as before).
  const nox = srJobFor(OUTPUTS[0], srJobs);
  if (nox) sources.nox.job.value = nox.id;
  const errs = {};
  const errFor = (key) => (errs[key] = h('span', { class: 'err', id: `err-model-${key.replace('.', '-')}` }));
  const general = h('p', { class: 'field-error', id: 'model-error', role: 'alert' });
  const submit = h('button', { type: 'submit', id: 'model-submit' }, 'Create');
  const fieldWith = (label, input, help, key) => h('div', { class: 'field' }, h('label', { for: input.id }, label), input,
    help ? h('span', { class: 'help' }, help) : null, errFor(key));
  const form = h('form', { class: 'card', id: 'model-form' }, h('h2', {}, 'New model'),
    h('p', { class: 'small muted' }, 'A model multiplies the base maps of a qss job by the correction formulas of sr jobs, with the parameters an sr job fitted for one of its datasets. A raw emission model has NOx and/or PM outputs (thesis 5.8, 5.13; the sr job models gamma_nox or gamma_pm), a combustion model the burn positions φ_B50 and/or φ_B90 as start of injection plus a corrected duration (6.5-6.10; the sr job models gamma_dphi_soi_b50 or _b90 of a qss job run with these outputs). Give at least one output.'),
    h('div', { class: 'row' }, fieldWith('Name', name, null, 'name'), fieldWith('qss job', qss, 'Its base maps over (c_m, p_mf).', 'qss_job')),
    OUTPUTS.map((o, i) => h('div', { class: 'row' },
      fieldWith(`${o.label}: sr job`, sources[o.name].job, `The correction formula of ${o.label} (an sr job on ${o.target}).`, `${o.name}.sr_job`),
      fieldWith(`${o.label}: dataset index`, sources[o.name].dataset, i === 0 ? 'Whose parameters (0: the first dataset of the sr job).' : null, `${o.name}.dataset`),
      i === OUTPUTS.length - 1 ? submit : null)), general);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    for (const el of Object.values(errs)) el.textContent = '';
    general.textContent = '';
    const body = { name: name.value.trim(), qss_job: qss.value };
    for (const [out, src] of Object.entries(sources)) {
      if (src.job.value) body[out] = { sr_job: src.job.value, dataset: Number(src.dataset.value || 0) };
    }
    submit.disabled = true;
    try {
      const m = await api('/models', { method: 'POST', body });
      toast(`Created model ${m.name}`);
      await modelsPage();
    } catch (err) {
      // The server names the output (`nox`) for a missing formula: shown at its sr job.
      const field = OUTPUTS.some((o) => o.name === err.details?.field) ? `${err.details.field}.sr_job` : err.details?.field;
      const key = err instanceof ApiError && Object.keys(errs).filter((k) => field === k || field?.startsWith(k + '.'))
        .sort((a, b) => b.length - a.length)[0];
      if (key) { errs[key].textContent = err.message; errs[key].parentElement.querySelector('input, select')?.focus(); }
      else general.textContent = err.message;
    } finally {
      submit.disabled = false;
    }
  });
  const src = (s) => (s ? [h('a', { href: `#/jobs/${s.sr_job}` }, s.sr_job), s.dataset ? ` [dataset ${s.dataset}]` : ''] : '–');
  const list = models.length ? h('div', { class: 'card scroll' }, h('table', { id: 'model-list' },
    h('thead', {}, h('tr', {}, ['name', 'id', 'qss job', 'formulas (sr jobs)', 'needs columns', 'validity and quality', 'created', ''].map((c) => h('th', {}, c)))),
    h('tbody', {}, [...models].reverse().map((m) => h('tr', { 'data-model': m.id }, h('td', {}, m.name), h('td', { class: 'small' }, m.id),
      h('td', { class: 'small' }, m.sources?.qss_job ? h('a', { href: `#/jobs/${m.sources.qss_job}` }, m.sources.qss_job) : '–'),
      h('td', { class: 'small' }, OUTPUTS.filter((o) => m.sources?.[o.name]).map((o) => h('div', {}, `${o.label}: `, src(m.sources[o.name])))),
      h('td', { class: 'small' }, (m.sources?.required_columns || []).join(', ')),
      h('td', { class: 'small model-validity' }, validityLines(m).map((l) => h('div', {}, l))), h('td', { class: 'small' }, when(m.created_at)),
      h('td', {}, modelsOf([m], 'emission').length ? [h('a', { class: 'button secondary', href: `#/new/vsensor?model=${m.id}` }, 'Virtual sensor'), ' ']
        : [h('a', { class: 'button secondary', href: `#/new/vsensor?combustion_model=${m.id}` }, 'Virtual sensor'), ' '],
        codeButton(m, download, downloadButton), ' ',
        h('button', { type: 'button', class: 'danger', 'aria-label': `Delete ${m.name}`, onclick: async () => {
          if (!confirm(`Delete model ${m.name}?`)) return;
          try { await api(`/models/${encodeURIComponent(m.id)}`, { method: 'DELETE' }); toast(`Deleted ${m.name}`); await modelsPage(); } catch (err) { toast(err.message, true); }
        } }, 'Delete')))))))
    : h('div', { class: 'card' }, h('p', { class: 'muted', id: 'model-none' }, 'No models yet: create one from a qss job and an sr job below.'));
  main.replaceChildren(h('h1', {}, 'Models'), list, form);
}

// ---------------------------------------------------------------- token and start

const tokenForm = document.getElementById('token-form');
const tokenInput = document.getElementById('token-input');
tokenInput.value = token.get();
tokenForm.addEventListener('submit', (e) => {
  e.preventDefault();
  token.set(tokenInput.value.trim());
  toast(token.get() ? 'Token set for this session' : 'Token cleared');
  route();
});
window.addEventListener('calib:unauthorized', () => tokenInput.focus());
window.addEventListener('hashchange', route);
route();
