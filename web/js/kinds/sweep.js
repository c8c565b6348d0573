// sweep: a parent job whose children (sr or ivs jobs over seeds and input subsets) any worker
// runs; it computes nothing itself (docs/api.md, "Sweeps"). Not offered as a form: a sweep is
// submitted as a job spec with a `sweep` field.

import { h, fmt, stateBadge } from '../dom.js';
import { api, isTerminal } from '../api.js';

/** The children table: state, seed, inputs, score and formula per child, the best marked. */
function table(rows, kind) {
  return h('div', { class: 'scroll' }, h('table', { id: 'sweep-children' },
    h('thead', {}, h('tr', {}, h('th', {}, ''), h('th', {}, 'child'), h('th', {}, 'state'), h('th', { class: 'num' }, 'seed'),
      h('th', {}, 'inputs'), h('th', { class: 'num' }, 'validation error'), h('th', {}, kind === 'ivs' ? '' : 'formula'))),
    h('tbody', {}, rows.map((c) => h('tr', { 'data-child': c.id, class: c.best ? 'chosen' : '', 'aria-current': c.best ? 'true' : null },
      h('td', {}, c.best ? h('span', { class: 'mark', title: 'least validation error' }, '✓ best') : ''),
      h('td', {}, h('a', { href: `#/jobs/${c.id}` }, h('code', { class: 'small' }, c.id))),
      h('td', { 'data-state': c.state }, stateBadge(c.state), c.error ? h('div', { class: 'small field-error' }, c.error) : ''),
      h('td', { class: 'num' }, c.seed ?? ''),
      h('td', { class: 'small' }, (c.inputs || []).join(', ')),
      h('td', { class: 'num' }, fmt(c.validation_error)),
      h('td', { class: 'small' }, c.formula ? h('code', {}, c.formula) : ''))))));
}

/** The rows while the sweep runs: the children as the job list shows them. */
async function liveRows(id) {
  const list = await api(`/jobs?parent=${encodeURIComponent(id)}`);
  return list.jobs.map((j) => ({ id: j.id, state: j.state, error: j.error }));
}

export default {
  kind: 'sweep',
  title: 'Sweep',
  summary: 'Child jobs over seeds and input subsets; the best child by validation error.',
  datasets: { help: 'The children\u2019s datasets.' },
  metric: ['succeeded', 'failed', 'cancelled'],
  /** Fills `el` with the children: from the gathered result once the sweep ended, else live. */
  async children(job, el) {
    if (isTerminal(job.state)) {
      if (job.state !== 'succeeded') this.render(await api(`/jobs/${encodeURIComponent(job.id)}/result`), el);
      return;
    }
    el.replaceChildren(h('h3', {}, 'Children'), table(await liveRows(job.id), ''));
  },
  render(result, el) {
    el.replaceChildren(h('p', { id: 'sweep-summary' }, `${result.children.length} ${result.kind} children: ${result.succeeded} succeeded`,
      result.failed.length ? `, ${result.failed.length} failed or cancelled` : '',
      result.best ? ['; best ', h('a', { href: `#/jobs/${result.best}`, id: 'sweep-best' }, result.best), ' (least validation error)'] : '; no best (no child succeeded)'),
    h('h3', {}, 'Children'), table(result.children, result.kind));
  },
};
