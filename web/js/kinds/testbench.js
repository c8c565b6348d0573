// testbench: the virtual test bench "measures" the built-in engines as the thesis's benches did
// (Table 3.2) and stores the static and transient datasets. Result: the produced datasets.

import { h } from '../dom.js';

export default {
  kind: 'testbench',
  title: 'Virtual test bench',
  summary: 'Measures the built-in engines on a virtual test bench as in Table 3.2: per engine a static set (a base map over speed and fuel plus single and double variations of boost, EGR rate, rail pressure, SOI and intake temperature in six operating points) and transient sets at 100 Hz (load steps, a load drop and open-loop actuator steps), with measurement noise and analyser lags. The datasets are stored and listed in the result.',
  datasets: { help: 'None: the bench produces datasets.' },
  metric: null,
  listsProduced: true, // the view links the stored datasets itself
  layout: ['engines', 'static_set', 'transients'],
  render(result, el) {
    const produced = result.produced_datasets || [];
    const idOf = (name) => produced.find((d) => d.name === name)?.id;
    el.append(h('p', {}, `Measured and stored ${result.datasets.length} dataset${result.datasets.length === 1 ? '' : 's'}:`),
      h('div', { class: 'scroll' }, h('table', { id: 'testbench-datasets' },
        h('thead', {}, h('tr', {}, h('th', {}, 'dataset'), h('th', {}, 'kind'), h('th', { class: 'num' }, 'rows'), h('th', { class: 'num' }, 'columns'), h('th', {}, 'next'))),
        h('tbody', {}, result.datasets.map((d) => {
          const id = idOf(d.name);
          const next = d.kind === 'static' ? 'qss' : d.kind === 'transient' ? 'vsensor' : null;
          return h('tr', {}, h('td', {}, id ? h('a', { href: `#/datasets/${id}` }, d.name) : d.name), h('td', {}, d.kind),
            h('td', { class: 'num' }, d.rows), h('td', { class: 'num' }, d.columns),
            h('td', {}, id && next ? h('a', { href: `#/new/${next}?dataset=${id}` }, `run ${next}`) : ''));
        })))));
  },
};
