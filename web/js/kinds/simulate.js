// simulate: one run of the mean-value engine model on a test bench in speed control, driven by
// the baseline ECU with a load-torque step (thesis 7.1). Result: trajectories and totals.

import { h, fmt, producedButtons } from '../dom.js';
import { download } from '../api.js';
import { timePanels, totalsTable } from '../trajectories.js';

export default {
  kind: 'simulate',
  title: 'Engine simulation',
  summary: 'Runs the mean-value engine model (thesis 7.1) at an imposed engine speed, its actuators set by the baseline (series) ECU while the bench applies a load-torque step. Returns the trajectories of inputs, boost, EGR rate, λ, torque, NOx and PM and the totals of the run (as Fig. 7.8-7.17, Tables 7.5-7.7).',
  datasets: { help: 'None: the engine is simulated.' },
  metric: null,
  layout: ['engine', 'speed', 'duration', 'load_before', 'load_after', 'step_at', 'output_rate'],
  fields: {
    engine: { type: 'enum', options: ['light_duty', 'heavy_duty'], help: 'Built-in engine: light_duty (3.0 l V6, 440 N m rated, 800-4200 rpm) or heavy_duty (950 N m rated, 600-2500 rpm).' },
    speed: { type: 'number' }, // a constant here; the API also takes a trajectory
    // The form drives the baseline ECU with a load step (toParams); open-loop inputs are the API's.
    ecu: { hidden: true },
    inputs: { hidden: true },
  },
  // Form-only fields: toParams turns them into params.ecu.
  local: [
    { name: 'load_before', type: 'number', default: 50, help: 'Load torque before the step [N m] (the ECU sets fuel and actuators to follow it).' },
    { name: 'load_after', type: 'number', default: 200, field: 'params.ecu', help: 'Load torque after the step [N m], up to 1.1 times the rated torque.' },
    { name: 'step_at', type: 'number', default: 2, help: 'Time of the load step [s].' },
  ],
  /** The baseline ECU follows a load-torque profile held at `load_before` until `step_at`. */
  toParams({ load_before, load_after, step_at, ...rest }) {
    const step = Math.max(0, step_at);
    const load = step > 0 ? { t: [0, step], v: [load_before, load_after], interp: 'hold' } : load_after;
    return { ...rest, ecu: { load_torque: load } };
  },
  render(result, el) {
    const t = result.t;
    el.append(h('p', {}, `${result.engine}: ${fmt(t[t.length - 1] ?? 0)} s at ${fmt(result.output_rate)} Hz (${t.length} samples).`));
    el.append(producedButtons(result, download));
    el.append(h('h3', {}, 'Totals (as Tables 7.5-7.7)'), totalsTable([{ label: 'run', totals: result.totals }], { id: 'simulate-totals' }));
    el.append(h('h3', {}, 'Trajectories (as Fig. 7.8-7.17)'));
    timePanels(el, [{ label: 'run', t, series: result.series }]);
  },
};
