// spin: a test-only kind (server built with the test-jobs feature) that reports progress for a while.

import { h } from '../dom.js';

export default {
  kind: 'spin',
  title: 'Spin (test only)',
  summary: 'Spins for a given time reporting progress; only on servers built with the test-jobs feature.',
  datasets: { help: 'None needed.' },
  metric: ['elapsed'],
  layout: ['seconds'],
  render(result, el) {
    el.append(h('p', {}, `Spun for ${result.spun_seconds} s.`));
  },
};
