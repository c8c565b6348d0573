// End-to-end tests of the dashboard in Debian's headless Chromium against the real `calib`
// binary (built with --features test-jobs; its path in CALIB_BIN). Run: `npm ci && npm test`.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync, mkdirSync, readFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const here = dirname(fileURLToPath(import.meta.url));
const BIN = process.env.CALIB_BIN;
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const ARTIFACTS = join(here, 'artifacts');
const T = { timeout: 60_000 };

/** A `calib serve` on a free port with a fresh database; resolves once it listens. */
function serve(extra = [], addr = '127.0.0.1:0', { demo = false } = {}) {
  const dir = mkdtempSync(join(tmpdir(), 'calib-browser-'));
  const child = spawn(BIN, ['serve', '--addr', addr, '--db', join(dir, 'calib.db'), ...(demo ? [] : ['--no-demo']), ...extra],
    { stdio: ['ignore', 'ignore', 'pipe'], env: { ...process.env, RUST_LOG: 'info' } });
  let log = '';
  return new Promise((ok, fail) => {
    const timer = setTimeout(() => fail(new Error('calib did not start:\n' + log)), 30_000);
    child.stderr.on('data', (b) => {
      log += b;
      const m = log.match(/addr=(\S+)/);
      if (m && timer) {
        clearTimeout(timer);
        const url = 'http://' + m[1].replace('0.0.0.0', '127.0.0.1');
        ok({ url, log: () => log, stop() { child.kill('SIGINT'); rmSync(dir, { recursive: true, force: true }); } });
      }
    });
    child.on('exit', (code) => fail(new Error(`calib exited with ${code}:\n${log}`)));
  });
}

/** A static engine table with a 4 x 4 base map (as tests/e2e/util.rs qss_static_csv). */
function benchCsv() {
  let s = 'point_id,n_e,m_f,base_map,p_2,u_soi,nox,pm\n';
  let k = 0;
  for (const n of [1000, 2000, 3000, 4000]) {
    for (const mf of [0.5e-3, 1.5e-3, 2.5e-3, 3.5e-3]) {
      k += 1;
      s += `B${k},${n},${mf},1,${1e5 + 2e7 * mf + 10 * n},-2,${0.01 * mf * (1 + n / 4000)},${0.5 + 100 * mf}\n`;
    }
  }
  const p2 = 1e5 + 2e7 * 1.5e-3 + 20000;
  s += `V1,2000,1.5e-3,0,${p2 * 1.2},-2,${0.01 * 1.5e-3 * 0.8},0.9\n`;
  s += `V2,2000,1.5e-3,0,${p2},2,${0.01 * 1.5e-3 * 0.5},0.9\n`;
  return s;
}

/** Pixels of a canvas that are drawn (opaque and not white), and distinct colours among them. */
async function inked(locator) {
  return locator.evaluate((c) => {
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] > 0 && !(d[i] > 245 && d[i + 1] > 245 && d[i + 2] > 245)) {
        n++;
        colours.add((d[i] >> 4) * 256 + (d[i + 1] >> 4) * 16 + (d[i + 2] >> 4));
      }
    }
    return { n, colours: colours.size, total: c.width * c.height };
  });
}

let server, browser, page;
const problems = []; // page errors and console errors: none may be left at the end
// Console errors a step provokes on purpose (Chromium logs every 4xx answer): `allow(s)` lets
// errors containing `s` pass until the next `allow`, and `allowedSeen` counts them.
let allowed = null;
let allowedSeen = 0;
const allow = (s) => { allowed = s; allowedSeen = 0; };

before(async () => {
  assert.ok(BIN, 'set CALIB_BIN to the calib binary built with --features test-jobs');
  mkdirSync(ARTIFACTS, { recursive: true });
  server = await serve();
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
  const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
  page = await context.newPage();
  page.on('pageerror', (e) => problems.push('pageerror: ' + e.message));
  page.on('console', (m) => {
    if (m.type() !== 'error') return;
    if (allowed && m.text().includes(allowed)) allowedSeen++;
    else problems.push('console: ' + m.text());
  });
});

after(async () => {
  await browser?.close();
  server?.stop();
});

const shot = (name) => page.screenshot({ path: join(ARTIFACTS, name + '.png'), fullPage: true });

test('uploads a dataset with the file picker', T, async () => {
  await page.goto(server.url + '/');
  await page.setInputFiles('#upload-file', { name: 'bench.csv', mimeType: 'text/csv', buffer: Buffer.from(benchCsv()) });
  assert.equal(await page.inputValue('#upload-name'), 'bench', 'the name comes from the file');
  await page.selectOption('#upload-kind', 'static');
  await page.selectOption('#upload-engine', 'light_duty');
  await page.click('#upload-submit');
  await page.waitForSelector('#upload-ok');
  await page.waitForSelector('#dataset-list >> text=bench');
  await shot('01-uploaded');
});

test('refuses a bad file, pointing at the line and the cell', T, async () => {
  allow('status of 422');
  const bad = 'point_id,n_e,m_f,nox\nP1,1000,0.001,1e-5\nP2,2000,fast,2e-5\n';
  await page.setInputFiles('#upload-file', { name: 'bad.csv', mimeType: 'text/csv', buffer: Buffer.from(bad) });
  await page.fill('#upload-name', 'bad');
  await page.click('#upload-submit');
  const refusal = page.locator('#upload-refusal');
  await refusal.waitFor();
  const heading = await refusal.locator('h3').textContent();
  assert.match(heading, /line 3, column 3 \(m_f\)/);
  assert.equal(await refusal.locator('pre').getAttribute('data-line'), '3');
  assert.equal(await refusal.locator('mark').textContent(), 'fast', 'the offending cell is highlighted');
  assert.match(await refusal.locator('pre').textContent(), /P2,2000,fast,2e-5/);
  await shot('02-refused');
  assert.ok(allowedSeen >= 1, 'the 422 was seen');
  allow(null);
  assert.equal((await page.$$('#dataset-list tbody tr')).length, 1, 'nothing stored');
});

test('uploads a dataset dropped on the drop zone', T, async () => {
  const csv = 'point_id,n_e,m_f,nox,pm\nP1,1000,0.0010,1.0e-5,0.5\nP2,2000,0.0020,3.0e-5,0.7\n';
  const dropped = await page.evaluateHandle((text) => {
    const dt = new DataTransfer();
    dt.items.add(new File([text], 'dropped.csv', { type: 'text/csv' }));
    return dt;
  }, csv);
  await page.fill('#upload-name', '');
  await page.dispatchEvent('#drop-zone', 'dragover', { dataTransfer: dropped });
  await page.dispatchEvent('#drop-zone', 'drop', { dataTransfer: dropped });
  assert.equal(await page.inputValue('#upload-name'), 'dropped');
  await page.click('#upload-submit');
  await page.waitForSelector('#dataset-list >> text=dropped');
  assert.equal((await page.$$('#dataset-list tbody tr')).length, 2);
});

test('dataset page shows column statistics and a scatter plot', T, async () => {
  await page.click('#dataset-list >> text=bench');
  await page.waitForSelector('#column-stats tbody tr');
  const rows = await page.$$eval('#column-stats tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  const ne = rows.find((r) => r[0] === 'n_e');
  assert.equal(ne[1], 'rpm', 'the unit (docs/data-format.md)');
  assert.deepEqual(ne.slice(2), ['1000', '2444', '4000'], 'min, mean (16 points at 2500 rpm on average, 2 at 2000), max');
  await page.selectOption('#scatter-x', 'm_f');
  await page.selectOption('#scatter-y', 'p_2');
  const canvas = page.locator('[data-plot=scatter] canvas').first();
  await canvas.waitFor();
  const ink = await inked(canvas);
  assert.ok(ink.n > 500, `scatter drawn: ${JSON.stringify(ink)}`);
  await shot('03-dataset');
});

/** Reads the progress bar's width in percent. */
const barWidth = () => page.$eval('#job-progress > div', (d) => parseFloat(d.style.width) || 0);

test('a spin job moves the progress bar live and charts its metric', T, async () => {
  await page.goto(server.url + '/#/new/spin');
  await page.fill('#param-seconds', '3');
  await page.click('#job-submit');
  await page.waitForSelector('#job-progress');
  const seen = [];
  for (let i = 0; i < 40; i++) {
    seen.push(await barWidth());
    if ((await page.textContent('#job-state')) === 'succeeded') break;
    await page.waitForTimeout(100);
  }
  await page.waitForSelector('#job-state >> text=succeeded');
  const mid = seen.filter((w) => w > 0 && w < 100);
  assert.ok(new Set(mid).size >= 3, `the bar moved through several widths: ${seen}`);
  assert.ok(seen.every((w, i) => i === 0 || w >= seen[i - 1]), `never backwards: ${seen}`);
  assert.equal(await barWidth(), 100);
  assert.equal(await page.textContent('#job-phase'), 'done', 'a finished job shows its end, not its last phase');
  const ink = await inked(page.locator('[data-plot=live] canvas').first());
  assert.ok(ink.n > 200, `metric chart drawn: ${JSON.stringify(ink)}`);
  const live = page.locator('[data-plot=live]');
  assert.equal(await live.getAttribute('data-x-label'), 'progress report');
  assert.ok((await live.getAttribute('data-y-label')).length > 0, 'the y axis is labelled');
  await page.waitForSelector('#job-timing >> text=/^took \\d+ s$/');
  await shot('04-spin');
});

test('every job form is built from its kind\u2019s params schema: fields, defaults, ranges and help', T, async () => {
  const { kinds } = await (await page.request.get(`${server.url}/api/v1/kinds`)).json();
  assert.ok(kinds.length >= 7, 'every kind is served');
  const resolve = (root, s) => {
    for (;;) {
      if (s?.$ref) s = root.$defs[s.$ref.replace('#/$defs/', '')];
      else if (s?.anyOf?.length === 2 && s.anyOf[1].type === 'null') s = s.anyOf[0];
      else return s;
    }
  };
  for (const { kind } of kinds) {
    // Fetched per kind, as a client would, not taken from the list.
    const contract = await (await page.request.get(`${server.url}/api/v1/kinds/${kind}`)).json();
    const schema = contract.params;
    await page.goto(`${server.url}/#/new/${kind}`);
    await page.waitForSelector('#job-form fieldset.params');
    assert.equal(await page.inputValue('#job-kind'), kind);
    const hidden = (await page.getAttribute('#job-form fieldset.params', 'data-hidden-params')).split(' ').filter(Boolean);
    for (const [name, prop] of Object.entries(schema.properties)) {
      const id = `#param-${name}`;
      if (hidden.includes(name)) {
        assert.equal(await page.$(id), null, `${kind}.${name} is left to the kind's own fields`);
        continue;
      }
      const input = await page.$(id);
      if (!input && name === 'combustion_model') continue; // shown only where the server has combustion models
      assert.ok(input, `${kind}: the schema's \`${name}\` has a field`);
      const help = await page.textContent(`${id}-help`);
      if ((await input.getAttribute('data-help')) === 'schema') {
        const words = (prop.description || '').replace(/\[`([^`\]]+)`\]/g, '$1').replace(/\s*\n\s*/g, ' ').split(' ').slice(0, 4).join(' ');
        assert.ok(words && help.includes(words), `${kind}.${name}: help "${help}" from the doc string "${words}…"`);
      }
      const s = resolve(schema, prop);
      const lo = s.minimum ?? s.exclusiveMinimum;
      const hi = s.maximum ?? s.exclusiveMaximum;
      if (lo !== undefined || hi !== undefined) assert.ok(help.includes(`Range: ${lo ?? '−∞'} … ${hi ?? '∞'}.`), `${kind}.${name}: the range is shown in "${help}"`);
      if ((await input.getAttribute('data-schema')) !== 'default') continue; // the form's own preset (pickers of models, the case's inputs)
      const required = (schema.required || []).includes(name);
      const expected = 'default' in prop ? prop.default : required ? (prop.examples?.[0] ?? null) : null;
      if ((await input.getAttribute('type')) === 'checkbox') {
        assert.equal(await input.isChecked(), Boolean(expected), `${kind}.${name}: default ${expected}`);
        continue;
      }
      const types = [].concat(s.type || []);
      const constEnum = s.oneOf?.length && s.oneOf.every((o) => 'const' in o);
      const simpleArray = types.includes('array') && ['string', 'number', 'integer'].includes(resolve(schema, s.items)?.type);
      const select = (await input.evaluate((e) => e.tagName)) === 'SELECT';
      const shown = expected === null ? '' : select ? String(expected) : simpleArray ? expected.join(', ')
        : constEnum || s.enum || types.some((t) => ['string', 'number', 'integer'].includes(t)) ? String(expected) : JSON.stringify(expected);
      assert.equal(await input.inputValue(), shown, `${kind}.${name}: the form shows the schema's default`);
    }
  }
});

test('a qss job runs to the end and its base map is drawn', T, async () => {
  await page.goto(server.url + '/#/new/qss');
  await page.waitForSelector('#param-grid');
  assert.equal(await page.inputValue('#param-grid'), '30', 'defaults are filled in');
  assert.equal(await page.inputValue('#param-outputs'), 'nox, pm');
  assert.match(await page.textContent('#param-grid-help'), /Points per axis/);
  assert.match(await page.textContent('#job-datasets option:checked'), /^dropped /, 'the newest static dataset is chosen');
  const bench = await page.$eval('#job-datasets', (s) => [...s.options].find((o) => o.text.startsWith('bench ')).value);
  await page.selectOption('#job-datasets', bench);
  await shot('05a-qss-form');
  await page.fill('#param-grid', '40');
  await page.click('#job-submit');
  await page.waitForSelector('#job-state >> text=succeeded', { timeout: 30_000 });
  const canvas = page.locator('[data-plot=qss-map] canvas');
  await canvas.waitFor();
  const ink = await inked(canvas);
  assert.ok(ink.n > ink.total / 4, `heat map covers the plot: ${JSON.stringify(ink)}`);
  assert.ok(ink.colours > 20, `a colour ramp, not one fill: ${JSON.stringify(ink)}`);
  assert.equal(await barWidth(), 100);
  const tabs = await page.$$eval('.tabs button', (bs) => bs.map((b) => b.textContent));
  assert.ok(tabs.includes('nox') && tabs.includes('p_2'), `${tabs}`);
  await shot('05-qss');
  await page.click('.tabs button[data-column=p_2]');
  assert.equal(await page.getAttribute('.tabs button[data-column=p_2]', 'aria-pressed'), 'true');
  const ink2 = await inked(page.locator('[data-plot=qss-map] canvas'));
  assert.ok(ink2.n > ink2.total / 4);
  // The job list shows it.
  await page.click('nav >> text=Jobs');
  await page.waitForSelector('#job-list >> text=qss');
  assert.ok((await page.$$('#job-list .state.succeeded')).length >= 2);
  await shot('06-jobs');
});

test('a refused job spec is shown at its field', T, async () => {
  allow('status of 422');
  await page.goto(server.url + '/#/new/qss');
  await page.fill('#param-grid', '1');
  await page.click('#job-submit');
  await page.waitForSelector('#err-grid:not(:empty)');
  assert.match(await page.textContent('#err-grid'), /grid/);
  assert.ok(allowedSeen >= 1);
  allow(null);
});

test('cancel stops a running job', T, async () => {
  await page.goto(server.url + '/#/new/spin');
  await page.fill('#param-seconds', '60');
  await page.click('#job-submit');
  await page.waitForFunction(() => parseFloat(document.querySelector('#job-progress > div')?.style.width) > 0);
  await page.keyboard.press('Tab'); // keyboard focus must not break anything
  await page.click('#job-cancel');
  await page.waitForSelector('#job-state >> text=cancelled', { timeout: 10_000 });
  assert.equal(await page.isVisible('#job-cancel'), false);
});

test('with a token the dashboard works, event stream included', T, async () => {
  const secured = await serve(['--tokens', 'browser-token'], '0.0.0.0:0');
  try {
    allow('status of 401');
    await page.goto(secured.url + '/');
    await page.waitForSelector('.refusal >> text=token');
    await page.fill('#token-input', 'browser-token');
    await page.press('#token-input', 'Enter');
    await page.waitForSelector('#upload-form');
    assert.ok(allowedSeen >= 1);
    allow(null);
    assert.equal(await page.evaluate(() => sessionStorage.getItem('calib.token')), 'browser-token');
    await page.goto(secured.url + '/#/new/spin');
    await page.fill('#param-seconds', '1');
    await page.click('#job-submit');
    await page.waitForSelector('#job-state >> text=succeeded', { timeout: 20_000 });
    assert.equal(await barWidth(), 100);
  } finally {
    secured.stop();
  }
});

/**
 * A table with a planted law: y = a x1 exp(0.5 x2) (+ 1 % noise); x3 and x4 are distractors.
 * Two datasets (a = 2 and a = 3) share the structure, as two engines would.
 */
function plantedCsv(a, seed) {
  let state = seed;
  const next = () => { state = (state * 1103515245 + 12345) % 2147483648; return state / 2147483648; };
  let s = 'x1,x2,x3,x4,y\n';
  for (let i = 0; i < 80; i++) {
    const x1 = 0.5 + next(), x2 = 2 * next() - 1, x3 = next(), x4 = next();
    s += `${x1},${x2},${x3},${x4},${a * x1 * Math.exp(0.5 * x2) * (1 + 0.01 * (next() - 0.5))}\n`;
  }
  return s;
}

let planted = []; // ids of the two planted datasets
let simulateJob = null; // the simulate job's page

async function uploadPlanted() {
  if (planted.length) return planted;
  for (const [name, a, seed] of [['planted_a', 2, 7], ['planted_b', 3, 11]]) {
    const r = await page.request.post(`${server.url}/api/v1/datasets?name=${name}&kind=table`, { data: plantedCsv(a, seed), headers: { 'Content-Type': 'text/csv' } });
    assert.equal(r.status(), 201, await r.text());
    planted.push((await r.json()).id);
  }
  return planted;
}

/** Fills the job form of `kind` with `fields` (param name -> text), submits, waits for the end. */
async function runJob(kind, datasets, fields, { timeout = 40_000, stay = false } = {}) {
  if (!stay) await page.goto(`${server.url}/#/new/${kind}`);
  await page.waitForSelector('#job-submit');
  if (datasets) await page.selectOption('#job-datasets', datasets);
  for (const [name, value] of Object.entries(fields)) {
    if (typeof value === 'boolean') await page.setChecked('#param-' + name, value);
    else await page.fill('#param-' + name, value);
  }
  await page.click('#job-submit');
  await page.waitForSelector('#job-progress');
  await page.waitForSelector('#job-state >> text=succeeded', { timeout });
  await page.waitForSelector('#job-result .card');
  const id = decodeURIComponent(page.url().split('#/jobs/')[1]);
  const r = await page.request.get(`${server.url}/api/v1/jobs/${id}/result`);
  return r.json();
}

test('a real ivs job runs to the end: the Pareto front, the history and the table of best subsets', T, async () => {
  const ids = await uploadPlanted();
  const result = await runJob('ivs', ids, { target: 'y', population: '20', generations: '3', n_desired: '2', hidden_neurons: '3', restarts: '1' });
  assert.equal(await barWidth(), 100);
  for (const plot of ['ivs-front', 'ivs-history']) {
    const ink = await inked(page.locator(`[data-plot=${plot}] canvas`).first());
    assert.ok(ink.n > 300, `${plot} drawn: ${JSON.stringify(ink)}`);
  }
  const entries = result.front.reduce((n, f) => n + f.entries.length, 0);
  assert.ok(entries >= 2, `a front with several subsets: ${entries}`);
  assert.equal((await page.$$('#ivs-subsets tbody tr')).length, entries, 'one row per subset on the front');
  assert.equal(result.history.length, 3, 'one history entry per generation');
  assert.match(await page.textContent('#job-result'), new RegExp('Best subset: ' + [...result.always_in, ...result.best.inputs].join(', ')));
  await page.waitForSelector('#ivs-subsets thead th >> text=R² planted_b');
  const header = await page.$$eval('#ivs-subsets thead th', (ths) => ths.map((t) => t.textContent));
  assert.ok(['planted_a', 'planted_b'].every((n) => header.includes(`R² ${n}`)), `an R² column per dataset, by name: ${header}`);
  // (The live metric chart is checked on the spin job: a job this small can end before a second
  // throttled report, so whether its chart has lines depends on the machine's speed.)
  await shot('08-ivs');
});

test('a real sr job runs to the end: formula, parameters per dataset, fits and the front', T, async () => {
  const ids = await uploadPlanted();
  const result = await runJob('sr', ids, { target: 'y', inputs: 'x1, x2', population: '50', generations: '3' });
  assert.equal(await page.textContent('[data-formula]'), result.formula.text);
  assert.equal((await page.$$('[data-plot=sr-fit]')).length, 2, 'one measured-against-predicted plot per dataset');
  for (const canvas of await page.locator('[data-plot=sr-fit] canvas').all()) {
    const ink = await inked(canvas);
    assert.ok(ink.n > 300, JSON.stringify(ink));
  }
  if (result.pareto_front?.length) {
    const ink = await inked(page.locator('[data-plot=sr-front] canvas').first());
    assert.ok(ink.n > 300, `front drawn: ${JSON.stringify(ink)}`);
  }
  const rows = await page.$$eval('#sr-parameters tbody tr', (trs) => trs.map((tr) => tr.cells[0].textContent));
  assert.equal(rows.length, 2, `a parameter row per dataset: ${rows}`);
  assert.match(rows.join(' '), /planted_a/, 'datasets are named');
  // The hall of fame: a row per front member, the reported formula's marked, formulas as mathematics.
  const fame = await page.$$eval('#sr-front tbody tr', (trs) => trs.map((tr) => ({ chosen: tr.classList.contains('chosen'),
    size: Number(tr.dataset.size), mark: tr.cells[0].textContent, katex: !!tr.cells[4].querySelector('.katex-html'),
    shown: tr.cells[4].querySelector('.katex-html')?.textContent || tr.cells[4].textContent })));
  assert.equal(fame.length, result.pareto_front.length, 'one row per front member');
  assert.deepEqual(fame.filter((r) => r.chosen).map((r) => r.size), [result.formula.size], 'exactly the reported formula is marked');
  assert.equal(fame.find((r) => r.chosen).mark, '✓ chosen');
  assert.ok(fame.every((r) => r.katex), 'every formula rendered by KaTeX');
  assert.ok(fame.every((r) => !/\\[a-z]+|[{}^]/.test(r.shown)), `no raw LaTeX shown: ${fame.map((r) => r.shown)}`);
  assert.ok(await page.isVisible('#sr-formula .katex-display'), 'the reported formula as displayed mathematics');
  const stray = await page.$eval('#job-result .card', (c) => [...c.childNodes].filter((n) => n.nodeType === 3 && n.textContent.trim()).map((n) => n.textContent));
  assert.deepEqual(stray, [], 'no stray text (a literal null) in the result view');
  assert.equal(await page.getAttribute('#sr-formula .math', 'data-latex'), result.formula.latex);
  assert.equal((await page.$$('[data-plot=sr-residuals]')).length, 2, 'one residual plot per dataset');
  for (const canvas of await page.locator('[data-plot=sr-residuals] canvas').all()) {
    const ink = await inked(canvas);
    assert.ok(ink.n > 300, `residuals drawn: ${JSON.stringify(ink)}`);
  }
  await shot('09-sr');
});

test('a sweep shows its children: state, seed, inputs, score, the best marked and linked both ways', T, async () => {
  const ids = await uploadPlanted();
  const spec = { kind: 'sr', datasets: ids, params: { target: 'y', population: 30, generations: 3 },
    sweep: { seeds: [1, 2], inputs: [['x1'], ['x1', 'x2']] } };
  const r = await page.request.post(`${server.url}/api/v1/jobs`, { data: spec });
  assert.equal(r.status(), 202, await r.text());
  const parent = (await r.json()).id;
  await page.goto(`${server.url}/#/jobs/${parent}`);
  await page.waitForSelector('#job-state >> text=succeeded', { timeout: 40_000 });
  await page.waitForSelector('#sweep-children tbody tr');
  const result = await (await page.request.get(`${server.url}/api/v1/jobs/${parent}/result`)).json();
  const rows = await page.$$eval('#sweep-children tbody tr', (trs) => trs.map((tr) => ({ id: tr.dataset.child, best: tr.classList.contains('chosen'),
    mark: tr.cells[0].textContent, href: tr.cells[1].querySelector('a').getAttribute('href'), state: tr.cells[2].dataset.state,
    seed: tr.cells[3].textContent, inputs: tr.cells[4].textContent, score: tr.cells[5].textContent, formula: tr.cells[6].textContent })));
  assert.equal(rows.length, 4, 'one row per child');
  assert.deepEqual(rows.map((x) => x.id), result.children.map((c) => c.id));
  assert.deepEqual(rows.map((x) => [x.seed, x.inputs]), [['1', 'x1'], ['2', 'x1'], ['1', 'x1, x2'], ['2', 'x1, x2']]);
  assert.ok(rows.every((x) => x.state === 'succeeded' && x.href === `#/jobs/${x.id}` && x.score !== ''), JSON.stringify(rows));
  assert.deepEqual(rows.map((x) => x.formula), result.children.map((c) => c.formula));
  // The best is the child of least validation error, and the only one marked.
  const least = result.children.reduce((a, b) => (b.validation_error < a.validation_error ? b : a));
  assert.deepEqual(rows.filter((x) => x.best).map((x) => x.id), [least.id]);
  assert.equal(rows.find((x) => x.best).mark, '✓ best');
  assert.equal(await page.getAttribute('#sweep-best', 'href'), `#/jobs/${least.id}`);
  await shot('09b-sweep');
  await page.click('#sweep-best');
  await page.waitForSelector('#job-parent');
  assert.equal(await page.getAttribute('#job-parent', 'href'), `#/jobs/${parent}`, 'a child links its sweep');
  // A long sweep shows its children live; cancel on the sweep's page cancels every child.
  const long = { ...spec, params: { ...spec.params, inputs: ['x1', 'x2'], population: 400, generations: 100000 }, sweep: { seeds: [1, 2, 3] } };
  const lr = await page.request.post(`${server.url}/api/v1/jobs`, { data: long });
  const lp = (await lr.json()).id;
  await page.goto(`${server.url}/#/jobs/${lp}`);
  await page.waitForSelector('#sweep-children td[data-state=running]', { timeout: 20_000 });
  assert.equal((await page.$$('#sweep-children tbody tr')).length, 3);
  await page.click('#job-cancel');
  await page.waitForSelector('#job-state >> text=cancelled', { timeout: 20_000 });
  await page.waitForFunction(() => { const s = [...document.querySelectorAll('#sweep-children td[data-state]')].map((td) => td.dataset.state);
    return s.length === 3 && s.every((x) => x === 'cancelled'); }, null, { timeout: 10_000 });
  assert.match(await page.textContent('#sweep-summary'), /0 succeeded, 3 failed or cancelled; no best/);
});

test('a real simulate job: trajectories on a shared time axis and the totals', T, async () => {
  await page.goto(`${server.url}/#/new/simulate`);
  await page.waitForSelector('#param-speed');
  assert.equal(await page.inputValue('#param-speed'), '2000', 'defaults are filled in');
  assert.equal(await page.inputValue('#param-load_after'), '200');
  assert.match(await page.textContent('#param-load_after-help'), /after the step/);
  await shot('10a-simulate-form');
  const result = await runJob('simulate', null, { duration: '2', step_at: '0.5', output_rate: '50' }, { stay: true });
  assert.equal(result.t.length, 100, '2 s at 50 Hz');
  const panels = page.locator('[data-plot=trajectory]');
  const names = await panels.evaluateAll((ps) => ps.map((p) => p.dataset.panel));
  for (const p of ['actuators', 'p_2', 'egr_rate', 'lambda', 't_e', 'nox', 'pm']) assert.ok(names.includes(p), `panel ${p}: ${names}`);
  for (const canvas of await page.locator('[data-plot=trajectory] canvas').all()) {
    const ink = await inked(canvas);
    assert.ok(ink.n > 300, JSON.stringify(ink));
  }
  // The load step reached the engine: the torque after it is far above the torque before.
  const te = result.series.t_e;
  assert.ok(te[te.length - 1] > te[20] + 50, `torque follows the load step: ${te[20]} -> ${te[te.length - 1]}`);
  const totals = await page.$$eval('#simulate-totals tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  assert.equal(totals.length, 7);
  assert.equal(totals[0][2], String(Number(result.totals.m_f.toPrecision(4))), 'fuel total as the result says');
  assert.ok(totals.every((r) => r[2] !== '–' && Number.isFinite(Number(r[2]))), JSON.stringify(totals));
  simulateJob = page.url();
  await shot('10-simulate');
});

test('a refused load step is shown at the load field of the simulate form', T, async () => {
  allow('status of 422');
  await page.goto(`${server.url}/#/new/simulate`);
  await page.waitForSelector('#param-load_after');
  await page.fill('#param-load_after', '5000');
  await page.click('#job-submit');
  await page.waitForSelector('#err-load_after:not(:empty)');
  assert.match(await page.textContent('#err-load_after'), /between/, 'the server\'s bound of params.ecu.load_torque');
  assert.ok(allowedSeen >= 1);
  allow(null);
});

test('a real testbench job measures an engine and links the datasets it stored', T, async () => {
  await page.goto(`${server.url}/#/new/testbench`);
  await page.waitForSelector('#param-engines');
  assert.equal(await page.inputValue('#param-engines'), 'light_duty, heavy_duty', 'defaults are filled in');
  assert.equal(await page.isChecked('#param-transients'), true);
  const result = await runJob('testbench', null, { engines: 'light_duty', transients: false }, { timeout: 60_000, stay: true });
  assert.ok(result.datasets.length >= 1 && result.datasets.every((d) => d.kind === 'static'), JSON.stringify(result.datasets));
  const links = await page.$$eval('#testbench-datasets tbody a[href^="#/datasets/"]', (as) => as.map((a) => a.textContent));
  assert.deepEqual(links, result.datasets.map((d) => d.name), 'each dataset links to its page');
  assert.doesNotMatch(await page.textContent('#job-result'), /Produced datasets:/, 'listed once, in the table');
  await page.waitForTimeout(300); // the progress bar's transition
  await shot('11-testbench');
  await page.click(`#testbench-datasets >> text=${result.datasets[0].name}`);
  await page.waitForSelector('#column-stats tbody tr');
});

let optimizeJob = null; // the optimize job's page, revisited on the tablet

test('a real optimize job from its form: the live cost chart, trajectories, totals and solver statistics', T, async () => {
  await page.goto(`${server.url}/#/new/optimize`);
  await page.waitForSelector('#param-grid');
  assert.equal(await page.inputValue('#param-engine'), 'light_duty', 'defaults are filled in');
  assert.equal(await page.inputValue('#param-case'), 'load_step');
  assert.equal(await page.inputValue('#param-grid'), '0.1');
  assert.equal(await page.inputValue('#param-max_iterations'), '100');
  assert.equal(await page.inputValue('#param-emission_model'), 'ground_truth');
  const checked = () => page.$$eval('#param-inputs input:checked', (cs) => cs.map((c) => c.value));
  assert.deepEqual(await checked(), ['u_vtg', 'u_egr'], 'the load step\u2019s inputs');
  assert.match(await page.textContent('#param-grid-help'), /divide the window/);
  // The case sets its inputs and window (keyboard: the case select takes arrow keys).
  await page.focus('#param-case');
  await page.selectOption('#param-case', 'load_drop');
  assert.deepEqual(await checked(), ['u_vtg', 'u_egr', 'u_thr']);
  assert.match(await page.getAttribute('#param-window', 'placeholder'), /0\.3, 1\.5/);
  await page.selectOption('#param-case', 'load_step');
  await shot('13a-optimize-form');
  // A small budget: u_egr on two grids (5 and 10 segments), 12 iterations each.
  await page.uncheck('#param-inputs input[value=u_vtg]');
  await page.fill('#param-grid', '0.2');
  await page.fill('#param-grids', '0.4, 0.2');
  await page.fill('#param-max_iterations', '12');
  await page.click('#job-submit');
  await page.waitForSelector('#job-progress');
  const seen = [];
  for (let i = 0; i < 300 && (await page.textContent('#job-state')) !== 'succeeded'; i++) {
    seen.push(await barWidth());
    await page.waitForTimeout(50);
  }
  await page.waitForSelector('#job-state >> text=succeeded', { timeout: 40_000 });
  await page.waitForSelector('#job-result .card');
  const id = decodeURIComponent(page.url().split('#/jobs/')[1]);
  const result = await (await page.request.get(`${server.url}/api/v1/jobs/${id}/result`)).json();
  assert.deepEqual(result.inputs, ['u_egr']);
  assert.deepEqual(result.stages.map((s) => s.grid.segments), [5, 10]);
  assert.ok(new Set(seen.filter((w) => w > 0 && w < 100)).size >= 2, `the bar moved: ${seen}`);
  // The cost chart was fed by the progress events.
  const points = Number(await page.getAttribute('[data-plot=live]', 'data-points'));
  assert.ok(points >= 3, `cost reports charted: ${points}`);
  const live = await inked(page.locator('[data-plot=live] canvas').first());
  assert.ok(live.n > 200, `live cost chart drawn: ${JSON.stringify(live)}`);
  // Trajectories, reference against optimized, on the shared time axis.
  const names = await page.locator('[data-plot=trajectory]').evaluateAll((ps) => ps.map((p) => p.dataset.panel));
  for (const p of ['actuators', 'p_2', 'egr_rate', 'lambda', 't_e', 'nox', 'pm']) assert.ok(names.includes(p), `panel ${p}: ${names}`);
  for (const canvas of await page.locator('[data-plot=trajectory] canvas').all()) {
    const ink = await inked(canvas);
    assert.ok(ink.n > 300, JSON.stringify(ink));
  }
  const legend = await page.textContent('[data-panel=actuators]');
  assert.match(legend, /u_egr reference/);
  assert.match(legend, /u_egr optimized/);
  // The totals table: reference and optimized, each with its percentage of the reference.
  const totals = await page.$$eval('#optimize-totals tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  assert.equal(totals.length, 2);
  assert.equal(totals[0][0], 'reference');
  assert.match(totals[1][0], /optimized \(u_egr\)/);
  assert.equal(totals[1][2], `${Number(result.totals[1].totals.m_nox.toPrecision(4))} (${result.totals[1].percent.m_nox.toFixed(1)} %)`, 'NOx as the result says');
  assert.match(totals[0][1], /\(100\.0 %\)/);
  // The horizon's totals beside the window's (same row of the page), as the result says; no
  // ground-truth table with the ground truth as the emission model.
  const horizon = await page.$$eval('#optimize-totals-horizon tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  assert.equal(horizon[1][3], `${Number(result.totals_horizon[1].totals.m_pm.toPrecision(4))} (${result.totals_horizon[1].percent.m_pm.toFixed(1)} %)`, 'horizon PM as the result says');
  const [win, hor] = [await page.locator('#optimize-totals').boundingBox(), await page.locator('#optimize-totals-horizon').boundingBox()];
  assert.ok(Math.abs(win.y - hor.y) < 2 && hor.x > win.x + win.width - 1, `side by side: ${JSON.stringify([win, hor])}`);
  assert.match(await page.textContent('#optimize-totals-scopes'), /Window 0\.3-2\.3 s.*Horizon 0-3\.99 s/s);
  assert.equal(await page.$('#optimize-totals-ground-truth'), null);
  // The cost chart's scale: linear unless the costs span more than a decade.
  const costs = result.stages.flatMap((s) => s.result.history.map((r) => r.cost));
  assert.ok(Math.max(...costs) < 10 * Math.min(...costs), `${costs}`);
  assert.equal(await page.getAttribute('[data-plot=optimize-history]', 'data-scale'), 'linear');
  // Solver statistics.
  const stats = await page.textContent('#optimize-stats');
  assert.match(stats, new RegExp(`iterations${result.iterations}`));
  assert.match(stats, new RegExp(`cost evaluations${result.evaluations}`));
  assert.equal((await page.$$('#optimize-stages tbody tr')).length, 2, 'one row per grid');
  const history = await inked(page.locator('[data-plot=optimize-history] canvas').first());
  assert.ok(history.n > 300, `cost history drawn: ${JSON.stringify(history)}`);
  assert.equal(await page.textContent('#optimize-cost'), String(Number(result.optimized_cost.toPrecision(4))));
  optimizeJob = page.url();
  await page.waitForTimeout(300); // the progress bar's transition
  await shot('13-optimize');
});

test('a refused optimize spec is shown at its field', T, async () => {
  allow('status of 422');
  await page.goto(`${server.url}/#/new/optimize`);
  await page.waitForSelector('#param-grid');
  await page.fill('#param-grid', '0.3');
  await page.click('#job-submit');
  await page.waitForSelector('#err-grid:not(:empty)');
  assert.match(await page.textContent('#err-grid'), /divide the window/);
  await page.selectOption('#param-cost_type', 'emissions');
  await page.fill('#param-grid', '0.1');
  await page.fill('#param-w', '-1');
  await page.click('#job-submit');
  await page.waitForSelector('#err-w:not(:empty)');
  assert.match(await page.textContent('#err-w'), /positive/, 'params.cost.w lands at w, not at cost');
  assert.equal(await page.textContent('#err-cost_type'), '');
  // The path constraints sit in a closed group, opened with the keyboard.
  await page.fill('#param-w', '10');
  assert.equal(await page.isVisible('#param-lambda_min'), false);
  await page.focus('details.group > summary');
  await page.keyboard.press('Enter');
  await page.fill('#param-lambda_min', '0.5');
  await page.click('#job-submit');
  await page.waitForSelector('#err-lambda_min:not(:empty)');
  assert.match(await page.textContent('#err-lambda_min'), /between/);
  assert.ok(allowedSeen >= 3);
  allow(null);
});

/** POSTs a job over REST and waits for its end; returns [id, result]. */
async function restJob(spec) {
  const r = await page.request.post(`${server.url}/api/v1/jobs`, { data: spec });
  assert.equal(r.status(), 202, await r.text());
  const { id } = await r.json();
  for (let i = 0; i < 600; i++) {
    const job = await (await page.request.get(`${server.url}/api/v1/jobs/${id}`)).json();
    if (job.state === 'succeeded') return [id, await (await page.request.get(`${server.url}/api/v1/jobs/${id}/result`)).json()];
    assert.ok(!['failed', 'cancelled'].includes(job.state), JSON.stringify(job));
    await new Promise((ok) => setTimeout(ok, 100));
  }
  throw new Error(`job ${id} did not finish`);
}

let vsensorSetup = null;

/** A model's prerequisites, over REST: the bench's light-duty sets, a qss job, an sr job. */
async function modelPrerequisites() {
  if (vsensorSetup) return vsensorSetup;
  const [, bench] = await restJob({ kind: 'testbench', params: { engines: ['light_duty'] } });
  const id = (name) => bench.produced_datasets.find((d) => d.name === name).id;
  const [qssJob, qss] = await restJob({ kind: 'qss', datasets: [id('light_duty static')] });
  const [srJob] = await restJob({ kind: 'sr', datasets: [qss.produced_datasets[0].id], seed: 5,
    params: { target: 'gamma_nox', inputs: ['gamma_x_o2', 'gamma_phi_b50'], population: 60, generations: 4 } });
  vsensorSetup = { qssJob, srJob, staticSet: id('light_duty static'), step: id('light_duty load step 20-80 % at 2250 rpm') };
  return vsensorSetup;
}

test('the models page creates a model from a qss and an sr job, lists and deletes it', T, async () => {
  const { qssJob, srJob } = await modelPrerequisites();
  await page.goto(`${server.url}/#/models`);
  await page.waitForSelector('#model-form');
  assert.equal(await page.getAttribute('nav a[data-nav=models]', 'aria-current'), 'page');
  assert.ok(await page.isVisible('#model-none'), 'no models yet');
  // The picker names each sr job's target and inputs, and preselects only one on the output's.
  assert.match(await page.textContent(`#model-nox-job option[value="${srJob}"]`), /gamma_nox from gamma_x_o2, gamma_phi_b50/);
  assert.equal(await page.inputValue('#model-nox-job'), srJob, 'the sr job on gamma_nox for NOx');
  assert.equal(await page.inputValue('#model-pm-job'), '', 'no sr job on gamma_pm: none for PM');
  // A refusal lands at its field: a model needs a formula.
  allow('status of 422');
  await page.fill('#model-name', 'no formula');
  await page.selectOption('#model-qss', qssJob);
  await page.selectOption('#model-nox-job', '');
  await page.click('#model-submit');
  await page.waitForSelector('#err-model-nox-sr_job:not(:empty)');
  assert.match(await page.textContent('#err-model-nox-sr_job'), /at least one output: nox, pm/, 'at the NOx formula’s field');
  assert.equal(await page.evaluate(() => document.activeElement.id), 'model-nox-job', 'the field has the focus');
  assert.ok(allowedSeen >= 1);
  allow(null);
  // Created with the keyboard: fields filled, Enter submits.
  await page.fill('#model-name', 'light duty NOx');
  await page.selectOption('#model-nox-job', srJob);
  await page.press('#model-name', 'Enter');
  await page.waitForSelector('#model-list >> text=light duty NOx');
  const row = page.locator('#model-list tbody tr').first();
  assert.match(await row.textContent(), new RegExp(qssJob));
  assert.match(await row.textContent(), /phi_b50/, 'the columns the model needs');
  // Where it was fitted and how well: the base-map region, the inputs' ranges, R² and RMSE.
  const validity = await row.locator('.model-validity').textContent();
  assert.match(validity, /base maps: c_m \[[-+\d.e]+, [-+\d.e]+\] m\/s, p_mf \[[-+\d.e]+, [-+\d.e]+\] Pa \(\d+ points, hull of \d+\)/, validity);
  assert.match(validity, /NOx inputs: (gamma_x_o2|gamma_phi_b50) \[/, validity);
  assert.match(validity, /NOx quality of gamma_nox on light-duty[^:]*: train R² [-+\d.e]+, RMSE [+\d.e]+ \(\d+ rows\)/, validity);
  await shot('14-models');
  // A second model, deleted again.
  const r = await page.request.post(`${server.url}/api/v1/models`, { data: { name: 'to delete', qss_job: qssJob, nox: { sr_job: srJob } } });
  assert.equal(r.status(), 201, await r.text());
  const doomed = (await r.json()).id;
  await page.reload();
  await page.waitForSelector(`#model-list tr[data-model=${doomed}]`);
  page.once('dialog', (d) => d.accept());
  await page.click(`#model-list tr[data-model=${doomed}] button.danger`);
  await page.waitForSelector(`#model-list tr[data-model=${doomed}]`, { state: 'detached' });
  assert.equal((await page.$$('#model-list tbody tr')).length, 1);
});

test('a real vsensor job from its form: measured, estimated and quasi-static curves and the error table', T, async () => {
  const { step, qssJob, srJob, staticSet } = await modelPrerequisites();
  const { models } = await (await page.request.get(`${server.url}/api/v1/models`)).json();
  let model = models.find((m) => m.name === 'light duty NOx'); // the models test's
  if (!model) {
    const r = await page.request.post(`${server.url}/api/v1/models`, { data: { name: 'light duty NOx', qss_job: qssJob, nox: { sr_job: srJob } } });
    model = await r.json();
  }
  // A combustion model (thesis 6.5-6.10): qss maps the burn duration from SOI, sr corrects it.
  const [cqssJob, cqss] = await restJob({ kind: 'qss', datasets: [staticSet],
    params: { outputs: ['nox', 'phi_b50'] } });
  const [burnJob] = await restJob({ kind: 'sr', datasets: [cqss.produced_datasets[0].id], seed: 3,
    params: { target: 'gamma_dphi_soi_b50', inputs: ['gamma_m_e', 'gamma_p_f'], population: 60, generations: 4 } });
  const cr = await page.request.post(`${server.url}/api/v1/models`, { data: { name: 'light duty combustion', qss_job: cqssJob, phi_b50: { sr_job: burnJob } } });
  assert.equal(cr.status(), 201, await cr.text());
  const combustion = await cr.json();
  // From the models page's link, which presets the model.
  await page.goto(`${server.url}/#/models`);
  await page.reload(); // the models test may have left the page here, with the list of then
  assert.match(await page.textContent(`#model-list tr[data-model=${combustion.id}]`), /φ_B50: /, 'the combustion model lists its formula');
  await page.click(`#model-list tr[data-model=${model.id}] a >> text=Virtual sensor`);
  await page.waitForSelector('#param-model');
  assert.equal(await page.inputValue('#param-model'), model.id);
  assert.equal(await page.inputValue('#param-engine'), 'light_duty');
  assert.equal(await page.inputValue('#param-filter_window_s'), '0.1', 'defaults are filled in');
  assert.equal(await page.inputValue('#param-output_rate_hz'), '10');
  assert.equal(await page.inputValue('#param-combustion_model'), '', 'no combustion model unless chosen');
  const emission = await page.$$eval('#param-model option', (os) => os.map((o) => o.value));
  assert.ok(!emission.includes(combustion.id), `the emission model picker offers no combustion model: ${emission}`);
  await page.selectOption('#param-combustion_model', combustion.id);
  const options = await page.$$eval('#job-datasets option', (os) => os.map((o) => o.text));
  assert.ok(options.every((o) => /\(transient,/.test(o)), `transient datasets only: ${options}`);
  await page.selectOption('#job-datasets', step);
  await page.fill('#param-output_rate_hz', '20');
  await shot('15a-vsensor-form');
  await page.click('#job-submit');
  await page.waitForSelector('#job-state >> text=succeeded', { timeout: 30_000 });
  await page.waitForSelector('#job-result .card');
  const id = decodeURIComponent(page.url().split('#/jobs/')[1]);
  const result = await (await page.request.get(`${server.url}/api/v1/jobs/${id}/result`)).json();
  assert.equal(result.decimation, Math.round(1 / (20 * result.sample_period)), 'the curves at 20 Hz');
  assert.equal(result.t.length, Math.ceil(result.rows / result.decimation));
  // One plot per signal, whatever the signals are.
  const plotted = await page.locator('[data-plot=vsensor]').evaluateAll((ps) => ps.map((p) => p.dataset.signal));
  assert.deepEqual(plotted, result.signals.map((s) => s.name));
  const phi = result.signals.find((x) => x.name === 'phi_b50');
  assert.ok(phi && phi.measured && phi.quasi_static, 'the combustion model estimates phi_b50');
  for (const canvas of await page.locator('[data-plot=vsensor] canvas').all()) {
    const ink = await inked(canvas);
    assert.ok(ink.n > 300, JSON.stringify(ink));
  }
  const nox = await page.textContent('[data-plot=vsensor][data-signal=nox]');
  for (const label of ['measured', 'estimated', 'quasi-static']) assert.match(nox, new RegExp(label), `nox legend: ${label}`);
  // The error table: a row per signal; NOx with the estimate's and the quasi-static figures.
  const rows = await page.$$eval('#vsensor-errors tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  assert.equal(rows.length, result.signals.length);
  const n = rows.find((r) => r[0] === 'nox');
  const s = result.signals.find((x) => x.name === 'nox');
  assert.equal(n[1], 'mg/s');
  assert.equal(n[2], String(Number((s.error.rmse * 1e6).toPrecision(4))), 'RMSE in mg/s');
  assert.equal(n[3], String(Number(s.error.r2.toPrecision(4))));
  assert.equal(n[4], `${(100 * s.error.integral_relative_error).toFixed(1)} %`);
  assert.equal(n[7], `${(100 * s.quasi_static_error.integral_relative_error).toFixed(1)} %`);
  assert.ok(n.slice(2).every((v) => v !== '–'), JSON.stringify(n));
  await shot('15-vsensor');
  // The optimize form offers the model beside the ground truth.
  await page.goto(`${server.url}/#/new/optimize`);
  await page.waitForSelector('#param-emission_model');
  const offered = await page.$$eval('#param-emission_model option', (os) => os.map((o) => o.value));
  assert.deepEqual(offered, ['ground_truth', model.id], 'emission models only');
});

/** Clicks a download button and returns the download and the response that carried it. */
async function downloadBy(selector, urlPart) {
  const [dl, resp] = await Promise.all([
    page.waitForEvent('download'),
    page.waitForResponse((r) => r.url().includes(urlPart)),
    page.click(selector),
  ]);
  return { name: dl.suggestedFilename(), type: resp.headers()['content-type'] || '', text: readFileSync(await dl.path(), 'utf8') };
}

test('every export button downloads a file with its content type', { timeout: 180_000 }, async () => {
  const { qssJob, srJob, step } = await modelPrerequisites();
  // qss: base maps as CSV and DCM
  await page.goto(`${server.url}/#/jobs/${qssJob}`);
  await page.waitForSelector(`[data-download="${qssJob}_base_maps.dcm"]`);
  let f = await downloadBy(`[data-download="${qssJob}_base_maps.dcm"]`, '/base_maps?format=dcm');
  assert.equal(f.name, `${qssJob}_base_maps.dcm`);
  assert.match(f.type, /^application\/x-dcm/);
  assert.match(f.text, /KONSERVIERUNG_FORMAT 2.0/);
  assert.match(f.text, /EINHEIT_X "rpm"/);
  f = await downloadBy(`[data-download="${qssJob}_base_maps.csv"]`, '/base_maps?format=csv');
  assert.match(f.type, /^text\/csv/);
  assert.match(f.text, /^n_e,q_inj,c_m,p_mf,inside,/);
  await shot('17-qss-exports');
  // models page: the C code
  const r = await page.request.post(`${server.url}/api/v1/models`, { data: { name: 'export model', qss_job: qssJob, nox: { sr_job: srJob } } });
  assert.equal(r.status(), 201, await r.text());
  const model = (await r.json()).id;
  await page.goto(`${server.url}/#/models`);
  await page.waitForSelector(`[data-download="${model}.c"]`);
  f = await downloadBy(`[data-download="${model}.c"]`, `/models/${model}/code`);
  assert.equal(f.name, `${model}.c`);
  assert.match(f.type, /^text\/x-csrc/);
  assert.match(f.text, /int calib_model\(const double in\[CALIB_MODEL_N_IN\]/);
  // simulate, optimize and vsensor: their transient datasets as CSV
  const [sim] = await restJob({ kind: 'simulate', params: { engine: 'light_duty', speed: 2000, duration: 0.5,
    ecu: { load_torque: { t: [0, 0.2], v: [80, 200], interp: 'hold' } } } });
  const [opt] = await restJob({ kind: 'optimize', params: { inputs: ['u_vtg'], grid: 0.5, grids: [0.5], max_iterations: 2 } });
  const [vs] = await restJob({ kind: 'vsensor', datasets: [step], params: { model, engine: 'light_duty' } });
  for (const [job, first] of [[sim, 't,'], [opt, 't,n_e,m_f,'], [vs, 't,n_e,m_f,']]) {
    await page.goto(`${server.url}/#/jobs/${job}`);
    const button = page.locator('.downloads [data-download]').first();
    await button.waitFor();
    const name = await button.getAttribute('data-download');
    f = await downloadBy(`.downloads [data-download="${name}"]`, '/csv');
    assert.equal(f.name, name);
    assert.match(f.type, /^text\/csv/);
    assert.ok(f.text.startsWith(first), `${job}: ${f.text.slice(0, 60)}`);
  }
  await shot('18-vsensor-export');
});

test('the datasets page shows no stray null and lists each dataset’s engine', T, async () => {
  await page.goto(server.url + '/#/datasets');
  await page.waitForSelector('#dataset-list');
  const texts = await page.$eval('#main', (m) => [...m.childNodes].filter((n) => n.nodeType === 3).map((n) => n.textContent.trim()).filter(Boolean));
  assert.deepEqual(texts, [], 'no text nodes (a literal null) between the cards');
  assert.ok(!/\bnull\b/.test(await page.textContent('#main')), 'no "null" anywhere');
  const { engines } = await (await page.request.get(`${server.url}/api/v1/engines`)).json();
  const light = engines.find((e) => e.name === 'light_duty').meta.name;
  const bench = await page.$$eval('#dataset-list tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)).find((r) => r[0] === 'bench'));
  assert.equal(bench[2], light, 'the engine column');
});

/** A qss job on `ds` through the API; returns [job id, result]. */
async function qssOn(ds, params) {
  const r = await page.request.post(`${server.url}/api/v1/jobs`, { data: { kind: 'qss', datasets: [ds], params } });
  const { id } = await r.json();
  for (let i = 0; i < 300; i++) {
    const j = await (await page.request.get(`${server.url}/api/v1/jobs/${id}`)).json();
    if (j.state === 'succeeded') return [id, await (await page.request.get(`${server.url}/api/v1/jobs/${id}/result`)).json()];
    assert.ok(!['failed', 'cancelled'].includes(j.state), JSON.stringify(j));
    await page.waitForTimeout(100);
  }
  throw new Error('qss did not finish');
}

test('pickers name each dataset by name, kind, engine and producing job; ivs and sr start on a derived table', T, async () => {
  const { datasets } = await (await page.request.get(`${server.url}/api/v1/datasets`)).json();
  const bench = datasets.find((d) => d.name === 'bench');
  // Two qss runs of one source with other outputs and candidates: two names, not "bench qss" twice.
  const [jobA, a] = await qssOn(bench.id, { outputs: ['nox'], candidates: ['p_2'] });
  const [jobB, b] = await qssOn(bench.id, { outputs: ['nox', 'pm'], candidates: ['u_soi'] });
  assert.equal(a.produced_datasets[0].name, 'bench qss (nox; p_2)');
  assert.equal(b.produced_datasets[0].name, 'bench qss (nox, pm; u_soi)');
  const { engines } = await (await page.request.get(`${server.url}/api/v1/engines`)).json();
  const light = engines.find((e) => e.name === 'light_duty').meta.name;
  for (const kind of ['sr', 'ivs']) {
    await page.goto(`${server.url}/#/new/${kind}`);
    await page.waitForSelector('#job-datasets option', { state: 'attached' });
    const chosen = await page.$$eval('#job-datasets option:checked', (os) => os.map((o) => o.value));
    assert.deepEqual(chosen, [b.produced_datasets[0].id], `${kind} starts on the newest derived table`);
    const labels = await page.$$eval('#job-datasets option', (os) => os.map((o) => o.text));
    assert.ok(labels.includes(`bench qss (nox; p_2) (derived, ${light}, 18 rows, from ${jobA})`), labels.join('\n'));
    assert.ok(labels.includes(`bench qss (nox, pm; u_soi) (derived, ${light}, 18 rows, from ${jobB})`), labels.join('\n'));
    const derived = labels.filter((l) => l.includes('(derived,'));
    assert.equal(new Set(derived).size, derived.length, `no two derived tables read the same: ${derived}`);
  }
  await page.goto(`${server.url}/#/new/qss`);
  await page.waitForSelector('#job-datasets option', { state: 'attached' });
  const labels = await page.$$eval('#job-datasets option', (os) => os.map((o) => o.text));
  assert.ok(labels.includes(`bench (static, ${light}, 18 rows)`), labels.join('\n'));
  await shot('17-pickers');
});

/** A transient of 2 s at 10 Hz with a NOx step at 1 s, for `engine`. */
async function uploadTransient(name, engine) {
  let csv = 't,n_e,m_f,nox\n';
  for (let i = 0; i < 20; i++) csv += `${(i / 10).toFixed(1)},2000,${i < 10 ? 1e-3 : 2e-3},${i < 10 ? 1e-5 : 3e-5}\n`;
  const r = await page.request.post(`${server.url}/api/v1/datasets?name=${encodeURIComponent(name)}&kind=transient&engine=${engine}`,
    { data: csv, headers: { 'Content-Type': 'text/csv' } });
  assert.ok([200, 201].includes(r.status()), await r.text());
  return (await r.json()).id;
}

test('dataset page: units, engine metadata, the producing job, a CSV download and a transient against time', T, async () => {
  const { datasets } = await (await page.request.get(`${server.url}/api/v1/datasets`)).json();
  const derived = datasets.find((d) => d.name === 'bench qss (nox; p_2)');
  await page.goto(`${server.url}/#/datasets/${derived.id}`);
  await page.waitForSelector('#column-stats tbody tr');
  const units = Object.fromEntries(await page.$$eval('#column-stats tbody tr', (trs) => trs.map((tr) => [tr.cells[0].textContent, tr.cells[1].textContent])));
  assert.equal(units.n_e, 'rpm');
  assert.equal(units.c_m, 'm/s');
  assert.equal(units.u0_p_2, 'Pa');
  assert.equal(units.gamma_nox, '-');
  assert.equal(units.mu_nox, '–', 'a column data-format.md gives no unit');
  assert.equal(await page.textContent('#dataset-source a'), derived.source_job);
  assert.equal(await page.getAttribute('#dataset-source a', 'href'), `#/jobs/${derived.source_job}`);
  const light = (await (await page.request.get(`${server.url}/api/v1/engines`)).json()).engines.find((e) => e.name === 'light_duty').meta;
  assert.equal(await page.textContent('#dataset-engine dd[data-key=name]'), light.name);
  assert.equal(await page.textContent('#dataset-engine dd[data-key=displacement]'), `${Number((light.displacement * 1e3).toPrecision(4))} l`);
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#dataset-csv')]);
  const served = await (await page.request.get(`${server.url}/api/v1/datasets/${derived.id}/csv`)).text();
  const { readFileSync } = await import('node:fs');
  assert.equal(readFileSync(await download.path(), 'utf8'), served, 'the download is the dataset’s CSV');
  assert.match(download.suggestedFilename(), /\.csv$/);
  // A transient: a signal against time by default.
  const step = await uploadTransient('nox step', 'light_duty');
  await page.goto(`${server.url}/#/datasets/${step}`);
  await page.waitForSelector('[data-plot=timeseries] canvas');
  assert.equal(await page.inputValue('#scatter-x'), 't');
  assert.equal(await page.inputValue('#scatter-y'), 'nox');
  const ink = await inked(page.locator('[data-plot=timeseries] canvas').first());
  assert.ok(ink.n > 300, `drawn: ${JSON.stringify(ink)}`);
  await shot('18-transient');
  await page.selectOption('#scatter-x', 'n_e');
  await page.waitForSelector('[data-plot=scatter] canvas');
});

test('vsensor’s engine follows the chosen dataset', T, async () => {
  const heavy = await uploadTransient('heavy step', 'heavy_duty');
  const light = await uploadTransient('light step', 'light_duty');
  await page.goto(`${server.url}/#/new/vsensor?dataset=${heavy}`);
  await page.waitForSelector('#param-engine');
  assert.equal(await page.inputValue('#param-engine'), 'heavy_duty');
  await page.selectOption('#job-datasets', light);
  assert.equal(await page.inputValue('#param-engine'), 'light_duty');
  await page.selectOption('#job-datasets', heavy);
  assert.equal(await page.inputValue('#param-engine'), 'heavy_duty');
});

test('a running sr job shows its current best formula, the elapsed time and the time left', T, async () => {
  const ids = await uploadPlanted();
  await page.goto(`${server.url}/#/new/sr`);
  await page.waitForSelector('#job-submit');
  await page.selectOption('#job-datasets', ids);
  await page.fill('#param-target', 'y');
  await page.fill('#param-inputs', 'x1, x2, x3');
  await page.fill('#param-population', '300');
  await page.fill('#param-generations', '500');
  await page.click('#job-submit');
  await page.waitForSelector('#sr-live-formula', { timeout: 30_000 });
  const formula = await page.textContent('#sr-live-formula');
  assert.ok(formula.length > 0, 'a formula');
  assert.match(await page.textContent('#job-message'), /best formula \S/, 'taken from the progress message');
  await page.waitForSelector('#job-timing >> text=/\\d+ s elapsed, about .+ left/', { timeout: 20_000 });
  const live = page.locator('[data-plot=live]');
  assert.equal(await live.getAttribute('data-x-label'), 'generation');
  assert.match(await live.getAttribute('data-y-label'), /best fitness/);
  await shot('19-sr-live');
  await page.click('#job-cancel');
  await page.waitForSelector('#job-state >> text=cancelled', { timeout: 20_000 });
  assert.match(await page.textContent('#job-phase'), /^cancelled during /);
  assert.equal(await page.$('#sr-live-formula'), null, 'no live formula once the job ended');
  await page.click('nav >> text=Jobs');
  await page.waitForSelector('#job-list');
  const progress = await page.$$eval('#job-list tbody tr', (trs) => trs.map((tr) => [tr.cells[2].textContent, tr.cells[3].textContent]));
  assert.ok(progress.filter(([s]) => s === 'succeeded').every(([, p]) => p === '100 % done'), JSON.stringify(progress));
  assert.ok(progress.some(([s, p]) => s === 'cancelled' && /^cancelled at \d+ % /.test(p)), JSON.stringify(progress));
});

test('an optimize job with a fitted model shows window, horizon and ground-truth totals side by side, its cost chart log-scaled when it spans decades', T, async () => {
  // The emission cost needs NOx and PM: the prerequisites' NOx formula and one on gamma_pm.
  const { qssJob, srJob } = await modelPrerequisites();
  const qss = await (await page.request.get(`${server.url}/api/v1/jobs/${qssJob}/result`)).json();
  const [pmJob] = await restJob({ kind: 'sr', datasets: [qss.produced_datasets[0].id], seed: 5,
    params: { target: 'gamma_pm', inputs: ['gamma_x_o2', 'gamma_phi_b50'], population: 60, generations: 4 } });
  const mr = await page.request.post(`${server.url}/api/v1/models`, { data: { name: 'light duty NOx and PM', qss_job: qssJob, nox: { sr_job: srJob }, pm: { sr_job: pmJob } } });
  assert.equal(mr.status(), 201, await mr.text());
  const model = await mr.json();
  const [id, result] = await restJob({ kind: 'optimize', params: { inputs: ['u_egr'], grid: 0.5, grids: [0.5], max_iterations: 6, emission_model: model.id } });
  await page.goto(`${server.url}/#/jobs/${encodeURIComponent(id)}`);
  await page.waitForSelector('#optimize-totals-ground-truth');
  const boxes = [];
  for (const t of ['#optimize-totals', '#optimize-totals-horizon', '#optimize-totals-ground-truth']) {
    const rows = await page.$$eval(`${t} tbody tr`, (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
    assert.equal(rows.length, 2, t);
    boxes.push(await page.locator(t).boundingBox());
  }
  const truth = await page.$$eval('#optimize-totals-ground-truth tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  assert.equal(truth[1][3], `${Number(result.totals_ground_truth[1].totals.m_pm.toPrecision(4))} (${result.totals_ground_truth[1].percent.m_pm.toFixed(1)} %)`);
  // Side by side on the desktop viewport: the three start on one line, left to right.
  assert.ok(boxes.every((b) => Math.abs(b.y - boxes[0].y) < 2) && boxes[0].x < boxes[1].x && boxes[1].x < boxes[2].x, JSON.stringify(boxes));
  const costs = result.stages.flatMap((s) => s.result.history.map((r) => r.cost));
  const decades = Math.max(...costs) > 10 * Math.min(...costs);
  assert.equal(await page.getAttribute('[data-plot=optimize-history]', 'data-scale'), decades ? 'log' : 'linear', `${costs}`);
  if (decades) assert.match(await page.textContent('#job-result'), /Cost per iteration, grid after grid \(log scale\)/);
  await shot('13b-optimize-fitted');
  const ink = await inked(page.locator('[data-plot=optimize-history] canvas').first());
  assert.ok(ink.n > 300, JSON.stringify(ink));
});

test('on an empty database the datasets page points at the job measuring the demo data', T, async () => {
  const demo = await serve([], '127.0.0.1:0', { demo: true });
  try {
    await page.goto(demo.url + '/#/datasets');
    await page.waitForSelector('#demo-notice');
    await page.click('#demo-notice a');
    await page.waitForSelector('#job-progress');
    assert.match(await page.textContent('h1'), /^testbench job/);
    await shot('12-demo');
  } finally {
    await page.goto('about:blank'); // close the event stream before the server goes
    demo.stop();
  }
});

test('readable on a tablet', T, async () => {
  await page.setViewportSize({ width: 768, height: 1024 });
  await page.goto(server.url + '/#/datasets');
  await page.waitForSelector('#dataset-list');
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  assert.ok(overflow <= 0, `no horizontal scrolling: ${overflow}px`);
  await shot('07-tablet');
  if (simulateJob) {
    await page.goto(simulateJob);
    await page.waitForSelector('[data-plot=trajectory] canvas');
    await page.waitForTimeout(200); // the charts follow their containers' width
    const wide = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
    assert.ok(wide <= 0, `simulate result without horizontal scrolling: ${wide}px`);
    await shot('07b-tablet-simulate');
  }
  if (optimizeJob) {
    await page.goto(optimizeJob);
    await page.waitForSelector('#optimize-totals');
    await page.waitForTimeout(200);
    const wide = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
    assert.ok(wide <= 0, `optimize result without horizontal scrolling: ${wide}px`);
    await shot('07c-tablet-optimize');
  }
});

test('no page errors and no unexpected console errors', () => {
  assert.deepEqual(problems, []);
});
