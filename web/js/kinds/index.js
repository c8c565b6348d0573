// The job kinds the dashboard knows. Adding a kind is adding one module here: its form
// (params with defaults and explanations), its dataset needs, its live metric and its view.

import qss from './qss.js';
import ivs from './ivs.js';
import sr from './sr.js';
import simulate from './simulate.js';
import optimize from './optimize.js';
import vsensor from './vsensor.js';
import testbench from './testbench.js';
import spin from './spin.js';
import sweep from './sweep.js';

export const KINDS = [qss, ivs, sr, simulate, optimize, vsensor, testbench, spin, sweep];

export const kindOf = (name) => KINDS.find((k) => k.kind === name);
