// ivs: input variable selection by a genetic algorithm over network fits (thesis 4.1, 5.4).

import { h, fmt } from '../dom.js';
import { lineChart } from '../plot.js';
import { api } from '../api.js';

export default {
  kind: 'ivs',
  title: 'Input variable selection',
  summary: 'A genetic algorithm searches the subset of candidate inputs whose small neural network predicts the target best on validation rows, penalising subsets larger than n_desired (thesis 4.1, Table 4.1, 5.4).',
  datasets: { help: 'One or more datasets (one per engine) with the target and candidate columns, e.g. the derived dataset of a qss job.', prefer: 'derived' },
  metric: ['best', 'mean'],
  metricX: 'generation',
  metricXKey: 'generation',
  metricY: 'fitness J',
  layout: ['target', 'candidates', 'always_in', 'n_desired', 'population', 'generations', 'hidden_neurons', 'restarts',
    'train_fraction', 'split_column', 'mutation', 'elite_fraction', 'crossover_fraction', 'top_k', 'costs'],
  render(result, el) {
    // The result names datasets by id: show their names once known.
    api('/datasets').then(({ datasets }) => {
      for (const th of el.querySelectorAll('th[data-dataset]')) {
        const d = datasets.find((x) => x.id === th.dataset.dataset);
        if (d) { th.textContent = `R² ${d.name}`; th.title = d.id; }
      }
    }).catch(() => {});
    const best = result.best;
    el.append(h('p', {}, 'Best subset: ', h('strong', {}, [...result.always_in, ...best.inputs].join(', ') || '(none)'),
      ` — fitness J ${fmt(best.fitness)}, validation MSE sum ${fmt(best.mse_sum)}; ${result.networks_trained} networks trained, ${result.unique_subsets} distinct subsets.`));
    const front = result.front.filter((f) => f.entries.length);
    const grid = h('div', { class: 'grid2' });
    const p1 = h('div', { class: 'plot', 'data-plot': 'ivs-front' });
    const p2 = h('div', { class: 'plot', 'data-plot': 'ivs-history' });
    grid.append(h('div', {}, h('h3', {}, 'Pareto front: error against number of inputs'), p1),
      h('div', {}, h('h3', {}, 'Fitness per generation'), p2));
    el.append(grid);
    lineChart(p1, { x: front.map((f) => f.size), xLabel: 'selected inputs', yLabel: 'validation MSE (sum)', points: true, integerX: true, logY: true,
      series: [{ label: 'best subset', values: front.map((f) => f.entries[0].mse_sum) }] });
    const hist = result.history || [];
    lineChart(p2, { x: hist.map((g) => g.generation), xLabel: 'generation', yLabel: 'fitness J', integerX: true, logY: true,
      series: [{ label: 'best', values: hist.map((g) => g.best) }, { label: 'mean', values: hist.map((g) => g.mean) }] });
    const ids = result.datasets.map((d) => d.dataset);
    el.append(h('h3', {}, 'Best subsets per size (Tables 5.2, 5.3)'), h('div', { class: 'scroll' }, h('table', { id: 'ivs-subsets' },
      h('thead', {}, h('tr', {}, h('th', { class: 'num' }, 'size'), h('th', { class: 'num' }, 'rank'), h('th', {}, 'inputs'),
        h('th', { class: 'num' }, 'J'), h('th', { class: 'num' }, 'MSE sum'), ids.map((id) => h('th', { class: 'num', 'data-dataset': id }, `R² ${id}`)))),
      h('tbody', {}, front.flatMap((f) => f.entries.map((e, k) => h('tr', {},
        h('td', { class: 'num' }, f.size), h('td', { class: 'num' }, k + 1), h('td', {}, e.inputs.join(', ') || '–'),
        h('td', { class: 'num' }, fmt(e.fitness)), h('td', { class: 'num' }, fmt(e.mse_sum)),
        ids.map((id) => h('td', { class: 'num' }, fmt(e.datasets.find((d) => d.dataset === id)?.r2))))))))));
  },
};
