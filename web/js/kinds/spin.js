// spin: a test-only kind (server built with the test-jobs feature) that reports progress for a while.

import { h } from '../dom.js';

export default {
  kind: 'spin',
  title: 'Spin (test only)',
  summary: 'Spins for a given time reporting progress; only on servers built with the test-jobs feature.',
  datasets: { min: 0, max: 8, kinds: null, help: 'None needed.' },
  metric: ['elapsed'],
  params: [
    { name: 'seconds', type: 'number', required: true, default: 3, help: 'How long to spin [s], 0 to 600.' },
  ],
  render(result, el) {
    el.append(h('p', {}, `Spun for ${result.spun_seconds} s.`));
  },
};
