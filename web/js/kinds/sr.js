// sr: symbolic regression of a model structure with per-dataset parameters (thesis 4.2, 5.5).

import { h, fmt } from '../dom.js';
import { lineChart, scatter } from '../plot.js';

export default {
  kind: 'sr',
  title: 'Symbolic regression',
  summary: 'Genetic programming searches one formula structure for the target; its parameters are calibrated per dataset by local search, and the fitness is the sum of the datasets\u2019 MSEs (thesis 4.2, Table 4.2, 5.5).',
  datasets: { help: 'One to eight datasets with the target and input columns (one structure, parameters per dataset).' },
  metric: ['best'],
  layout: ['target', 'inputs', 'functions', 'population', 'generations', 'max_nodes', 'max_params', 'local_search',
    'train_fraction', 'time_limit_s', 'target_mse', 'formula', 'linear_scaling'],
  render(result, el) {
    const f = result.formula;
    el.append(h('p', {}, 'Formula (', f.nodes, ' nodes): '), h('pre', { class: 'json', 'data-formula': '' }, f.text),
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
    const front = [...(result.pareto_front || [])].sort((a, b) => a.nodes - b.nodes);
    if (front.length) {
      const p = h('div', { class: 'plot', 'data-plot': 'sr-front' });
      el.append(h('h3', {}, 'Error against size (Fig. 5.5)'), p);
      lineChart(p, { x: front.map((q) => q.nodes), xLabel: 'nodes', yLabel: 'fitness', points: true, integerX: true, logY: true,
        series: [{ label: 'training', values: front.map((q) => q.train_fitness) }, { label: 'validation', values: front.map((q) => q.validation_fitness) }] });
    }
  },
};
