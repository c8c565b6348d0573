// Small DOM helpers: an element builder and number formatting.

/** h('div', {class: 'x', onclick: f}, child, ...): children are nodes, strings or arrays. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'class') el.className = v;
    else if (k === 'text') el.textContent = v;
    else if (k in el && typeof v !== 'string') el[k] = v;
    else el.setAttribute(k, v === true ? '' : v);
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else el.append(c instanceof Node ? c : String(c));
  }
}

/** A number for people: 4 significant digits, exponent for very large or small values. */
export function fmt(x) {
  if (x === null || x === undefined) return '–';
  if (typeof x !== 'number') return String(x);
  if (!Number.isFinite(x)) return String(x);
  if (x === 0) return '0';
  const a = Math.abs(x);
  if (a >= 1e5 || a < 1e-3) return x.toExponential(3);
  return Number(x.toPrecision(4)).toString();
}

export function when(iso) {
  if (!iso) return '–';
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? iso : d.toLocaleString();
}

export function stateBadge(state) {
  return h('span', { class: 'state ' + state }, state);
}

export function toast(message, bad = false) {
  const item = h('div', { class: bad ? 'bad' : '' }, message);
  document.getElementById('toast').append(item);
  setTimeout(() => item.remove(), 4000);
}

/** Splits one CSV line into cells (double quotes group; "" is a quote). */
export function splitCsvLine(line) {
  const cells = [];
  let cur = '', quoted = false;
  for (let i = 0; i < line.length; i++) {
    const c = line[i];
    if (quoted) {
      if (c === '"' && line[i + 1] === '"') { cur += '"'; i++; }
      else if (c === '"') quoted = false;
      else cur += c;
    } else if (c === '"') quoted = true;
    else if (c === ',') { cells.push(cur); cur = ''; }
    else cur += c;
  }
  cells.push(cur);
  return cells;
}

/** Parses our own CSV (`/datasets/{id}/csv`): header and numeric columns (text stays text). */
export function parseCsv(text) {
  const lines = text.split(/\r?\n/).filter((l) => l.length && !l.startsWith('#'));
  const header = splitCsvLine(lines[0] || '');
  const columns = header.map(() => []);
  for (const line of lines.slice(1)) {
    const cells = splitCsvLine(line);
    cells.forEach((c, i) => {
      if (i < columns.length) {
        const n = Number(c);
        columns[i].push(c.trim() !== '' && Number.isFinite(n) ? n : c);
      }
    });
  }
  return { header, columns };
}

/**
 * A button that downloads `path` from the API ([`download`] of api.js, passed in so that this
 * module needs no API client); failures become a toast.
 */
export function downloadButton(label, path, fallback, download, options) {
  return h('button', { type: 'button', class: 'secondary', 'data-download': fallback, onclick: async () => {
    try { await download(path, fallback, options); } catch (e) { toast(e.message, true); }
  } }, label);
}

/** Download buttons for the datasets a job produced (`produced_datasets`), as CSV. */
export function producedButtons(result, download) {
  const produced = result.produced_datasets || [];
  if (!produced.length) return [];
  return h('p', { class: 'downloads' }, 'Download: ', produced.map((d) => [downloadButton(`${d.name} (CSV)`,
    `/datasets/${encodeURIComponent(d.id)}/csv`, `${d.id}.csv`, download), ' ']));
}

/**
 * A dataset as pickers and lists name it: `name (kind, engine, rows rows)`, with the job that
 * produced it when a job did (derived datasets of one source are told apart by it).
 */
export function datasetLabel(d) {
  const engine = d.meta?.name || 'no engine';
  return `${d.name} (${d.kind}, ${engine}, ${d.rows} rows${d.source_job ? `, from ${d.source_job}` : ''})`;
}

/** `42 s`, `3 min 05 s`, `2 h 04 min` (as the terminal client writes durations). */
export function duration(seconds) {
  const s = Math.max(0, Math.round(seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, '0')} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor(s / 60) % 60).padStart(2, '0')} min`;
}

/**
 * Elapsed time and the estimated time left, linear in the fraction done (none before 1 %):
 * `12 s elapsed, about 30 s left`.
 */
export function timing(fraction, elapsedS) {
  const left = fraction > 0.01 && fraction < 1 ? `, about ${duration((elapsedS * (1 - fraction)) / fraction)} left` : '';
  return `${duration(elapsedS)} elapsed${left}`;
}

/**
 * A formula's LaTeX rendered as mathematics by the vendored KaTeX (`vendor/katex`), in a
 * `span.math` (`display`: a `div`); the LaTeX stays in `data-latex`. Without KaTeX or LaTeX,
 * the fallback text is shown.
 */
export function math(latex, fallback = '', display = false) {
  const el = h(display ? 'div' : 'span', { class: 'math', 'data-latex': latex || '' });
  if (latex && window.katex) {
    try {
      window.katex.render(latex, el, { displayMode: display, throwOnError: true, output: 'htmlAndMathml' });
      return el;
    } catch (e) {
      el.title = `not rendered: ${e.message}`;
    }
  }
  el.append(h('code', {}, fallback || latex || ''));
  return el;
}
