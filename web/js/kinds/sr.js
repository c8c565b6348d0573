// sr: symbolic regression of a model structure with per-dataset parameters (thesis 4.2, 5.5).

import { h, fmt, math } from '../dom.js';
import { lineChart, scatter } from '../plot.js';

/** A formula's size as the search bounds it (nodes, a weighted variable k·x counting one);
 * results stored before `size` existed have only `nodes`. */
const size = (q) => q.size || q.nodes;

export default {
  kind: 'sr',
  title: 'Symbolic regression',
  summary: 'Genetic programming searches one formula structure for the target; its parameters are calibrated per dataset by local search, and the fitness is the sum of the datasets\u2019 MSEs (thesis 4.2, Table 4.2, 5.5).',
  datasets: { help: 'One to eight datasets with the target and input columns (one structure, parameters per dataset).', prefer: 'derived' },
  metric: ['best'],
  metricX: 'generation',
  metricXKey: 'generation',
  metricY: 'best fitness',
  /** While the search runs: the generation's best formula, from the progress message. */
  live(p) {
    const m = /best formula (.+)$/.exec(p.message || '');
    return m ? h('p', { class: 'small' }, 'Current best formula: ', h('code', { id: 'sr-live-formula' }, m[1])) : null;
  },
  layout: ['target', 'inputs', 'functions', 'population', 'generations', 'max_nodes', 'max_params', 'local_search',
    'train_fraction', 'time_limit_s', 'target_mse', 'formula', 'linear_scaling',
    'weighted_variables'],
  render(result, el) {
    const f = result.formula;
    el.append(h('p', {}, 'Formula (size ', size(f), ', ', f.nodes, ' nodes): '), h('div', { class: 'formula', id: 'sr-formula' }, math(f.latex, f.text, true)),
      f.latex_definitions ? h('p', { class: 'small' }, 'where ', math(f.latex_definitions)) : '', // (append() would write null)
      h('pre', { class: 'json', 'data-formula': '' }, f.text),
      h('details', {}, h('summary', {}, 'LaTeX, SymPy and C'), h('pre', { class: 'json' },
        f.latex + (f.latex_definitions ? '\nwhere ' + f.latex_definitions : '') + '\n\n' + f.sympy + '\n\n' + (f.c || ''))));
    el.append(h('h3', {}, 'Parameters per dataset'), h('div', { class: 'scroll' }, h('table', { id: 'sr-parameters' },
      h('thead', {}, h('tr', {}, h('th', {}, 'dataset'), f.parameters.map((p) => h('th', { class: 'num' }, p)),
        h('th', { class: 'num' }, 'R² train'), h('th', { class: 'num' }, 'R² validation'), h('th', { class: 'num' }, 'RMSE validation'))),
      h('tbody', {}, result.datasets.map((d) => h('tr', {}, h('td', {}, d.name || d.dataset_id),
        f.parameters.map((p) => h('td', { class: 'num' }, fmt(d.parameters[p]))),
        h('td', { class: 'num' }, fmt(d.train.r2)), h('td', { class: 'num' }, fmt(d.validation?.r2)), h('td', { class: 'num' }, fmt(d.validation?.rmse))))))));
    const grid = h('div', { class: 'grid2' });
    el.append(h('h3', {}, 'Measured against predicted (Fig. 5.7, 5.8)'), grid);
    for (const d of result.datasets) {
      const p = h('div', { class: 'plot', 'data-plot': 'sr-fit' });
      grid.append(h('div', {}, h('h4', {}, d.name || d.dataset_id), p));
      scatter(p, [
        { label: 'training', xs: d.train_points.measured, ys: d.train_points.predicted },
        { label: 'validation', xs: d.validation_points.measured, ys: d.validation_points.predicted },
      ], { xLabel: 'measured', yLabel: 'predicted', identity: true, height: 300 });
    }
    // Residuals (measured − predicted) against the prediction: structure left in them shows as a trend.
    const residuals = h('div', { class: 'grid2' });
    el.append(h('h3', {}, 'Residuals against predicted'), residuals);
    const minus = (pts) => pts.measured.map((m, i) => m - pts.predicted[i]);
    for (const d of result.datasets) {
      const p = h('div', { class: 'plot', 'data-plot': 'sr-residuals' });
      residuals.append(h('div', {}, h('h4', {}, d.name || d.dataset_id), p));
      scatter(p, [
        { label: 'training', xs: d.train_points.predicted, ys: minus(d.train_points) },
        { label: 'validation', xs: d.validation_points.predicted, ys: minus(d.validation_points) },
      ], { xLabel: 'predicted', yLabel: 'measured − predicted', zero: true, height: 260 });
    }
    const front = [...(result.pareto_front || [])].sort((a, b) => size(a) - size(b));
    if (front.length) {
      // The hall of fame: the best formula of every size on the front, the reported one marked.
      const chosen = (q) => q.chosen || (!front.some((r) => r.chosen) && q.text === f.text);
      el.append(h('h3', {}, 'Hall of fame: the front of error against size'), h('div', { class: 'scroll' }, h('table', { id: 'sr-front' },
        h('thead', {}, h('tr', {}, h('th', {}, ''), h('th', { class: 'num', title: 'nodes, a weighted variable k·x counting one' }, 'size'), h('th', { class: 'num' }, 'training error'),
          h('th', { class: 'num' }, 'validation error'), h('th', {}, 'formula'))),
        h('tbody', {}, front.map((q) => h('tr', { class: chosen(q) ? 'chosen' : '', 'aria-current': chosen(q) ? 'true' : null, 'data-size': size(q) },
          h('td', {}, chosen(q) ? h('span', { class: 'mark', title: 'the reported formula (selection rule)' }, '✓ chosen') : ''),
          h('td', { class: 'num' }, size(q)), h('td', { class: 'num' }, fmt(q.train_fitness)), h('td', { class: 'num' }, fmt(q.validation_fitness)),
          h('td', {}, math(q.latex, q.text))))))),
      h('p', { class: 'small muted' }, 'Errors: the sum of the datasets\u2019 MSEs (thesis 5.5). The chosen formula is the smallest within the selection rule\u2019s margin of the best validation error.'));
      const p = h('div', { class: 'plot', 'data-plot': 'sr-front' });
      el.append(h('h3', {}, 'Error against size (Fig. 5.5)'), p);
      lineChart(p, { x: front.map(size), xLabel: 'size', yLabel: 'fitness', points: true, integerX: true, logY: true,
        series: [{ label: 'training', values: front.map((q) => q.train_fitness) }, { label: 'validation', values: front.map((q) => q.validation_fitness) }] });
    }
  },
};
