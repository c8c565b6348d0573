// The REST client: every call carries the bearer token kept in sessionStorage.

const TOKEN_KEY = 'calib.token';

export const token = {
  get: () => sessionStorage.getItem(TOKEN_KEY) || '',
  set(value) {
    if (value) sessionStorage.setItem(TOKEN_KEY, value);
    else sessionStorage.removeItem(TOKEN_KEY);
  },
};

/** A refusal from the API: `{"error": {"code", "message", "details"}}` (docs/api.md). */
export class ApiError extends Error {
  constructor(status, body) {
    super(body?.error?.message || `the server answered HTTP ${status}`);
    this.status = status;
    this.code = body?.error?.code || 'http_' + status;
    this.details = body?.error?.details || {};
  }
}

function headers(extra = {}) {
  const h = { ...extra };
  const t = token.get();
  if (t) h.Authorization = 'Bearer ' + t;
  return h;
}

async function refusal(response) {
  let body = null;
  try { body = await response.json(); } catch { /* not JSON */ }
  if (response.status === 401) window.dispatchEvent(new CustomEvent('calib:unauthorized'));
  return new ApiError(response.status, body);
}

/**
 * Calls `/api/v1{path}`. `body`: a FormData, a string/Blob (sent as `type`, default text/csv)
 * or anything else (sent as JSON). `as`: 'json' (default) or 'text'.
 */
export async function api(path, { method = 'GET', body, type, as = 'json', signal } = {}) {
  const init = { method, headers: headers(), signal };
  if (body !== undefined) {
    if (body instanceof FormData) init.body = body;
    else if (typeof body === 'string' || body instanceof Blob) {
      init.body = body;
      init.headers['Content-Type'] = type || 'text/csv';
    } else {
      init.body = JSON.stringify(body);
      init.headers['Content-Type'] = 'application/json';
    }
  }
  const r = await fetch('/api/v1' + path, init);
  if (!r.ok) throw await refusal(r);
  if (r.status === 204) return null;
  return as === 'text' ? r.text() : r.json();
}

/**
 * Downloads a file from the API (with the bearer token, which a plain link would not send):
 * fetches it, then saves it under the server's Content-Disposition name (or `fallback`).
 */
export async function download(path, fallback, { method = 'GET', body } = {}) {
  const init = { method, headers: headers() };
  if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers['Content-Type'] = 'application/json';
  }
  const r = await fetch('/api/v1' + path, init);
  if (!r.ok) throw await refusal(r);
  const name = /filename="([^"]+)"/.exec(r.headers.get('content-disposition') || '')?.[1] || fallback;
  const url = URL.createObjectURL(await r.blob());
  const a = document.createElement('a');
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);
export const isTerminal = (state) => TERMINAL.has(state);

/** Parses one Server-Sent Events block into {event, data, id}. */
export function parseEventBlock(block) {
  const ev = { event: 'message', data: '', id: null };
  const data = [];
  for (const line of block.split('\n')) {
    if (!line || line.startsWith(':')) continue;
    const colon = line.indexOf(':');
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? '' : line.slice(colon + 1);
    if (value.startsWith(' ')) value = value.slice(1);
    if (field === 'event') ev.event = value;
    else if (field === 'data') data.push(value);
    else if (field === 'id') ev.id = value;
  }
  ev.data = data.join('\n');
  return data.length ? ev : null;
}

/**
 * Follows a job's event stream with fetch() streaming (EventSource cannot send the
 * Authorization header). Reconnects with Last-Event-ID until the terminal `state` event.
 * Returns a function that stops watching.
 */
export function watchJob(jobId, { onProgress, onState, onError }) {
  const ctrl = new AbortController();
  let lastId = null;
  let finished = false;
  (async () => {
    while (!finished && !ctrl.signal.aborted) {
      try {
        const h = headers({ Accept: 'text/event-stream' });
        if (lastId) h['Last-Event-ID'] = lastId;
        const r = await fetch(`/api/v1/jobs/${encodeURIComponent(jobId)}/events`, { headers: h, signal: ctrl.signal });
        if (!r.ok) throw await refusal(r);
        const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
        let buf = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buf += value.replace(/\r\n?/g, '\n');
          let cut;
          while ((cut = buf.indexOf('\n\n')) >= 0) {
            const ev = parseEventBlock(buf.slice(0, cut));
            buf = buf.slice(cut + 2);
            if (!ev) continue;
            if (ev.id) lastId = ev.id;
            const data = JSON.parse(ev.data);
            if (ev.event === 'progress') onProgress?.(data);
            else if (ev.event === 'state') {
              onState?.(data);
              if (isTerminal(data.state)) finished = true;
            }
          }
        }
      } catch (e) {
        if (ctrl.signal.aborted) return;
        onError?.(e);
        if (e instanceof ApiError && e.status < 500) return;
      }
      if (!finished && !ctrl.signal.aborted) await new Promise((res) => setTimeout(res, 1000));
    }
  })();
  return () => { finished = true; ctrl.abort(); };
}
