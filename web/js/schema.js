// Job forms from the server's contract: each kind's params schema (GET /api/v1/kinds, JSON
// Schema derived from the worker's Rust types) gives the fields, their types, defaults, ranges
// and help (the types' doc strings). A kind module adds only presentation: the order of the
// first fields (`layout`), per-field overrides (`fields`: pickers of server resources, labels,
// hidden fields), and form-only fields (`local`) that its `toParams` turns into params.

/** Follows `$ref` into the schema's `$defs` and `anyOf [T, null]`; `nullable` says whether null is allowed. */
function resolve(root, s) {
  let nullable = false;
  for (;;) {
    if (s?.$ref?.startsWith('#/$defs/')) s = root.$defs?.[s.$ref.slice(8)] || {};
    else if (Array.isArray(s?.anyOf) && s.anyOf.length === 2 && s.anyOf[1].type === 'null') { nullable = true; s = s.anyOf[0]; }
    else return { s: s || {}, nullable };
  }
}

/** A doc string as help text: rustdoc links and line breaks removed. */
export function helpText(doc) {
  return (doc || '').replace(/\[`([^`\]]+)`\]/g, '$1').replace(/\s*\n\s*/g, ' ').trim();
}

/** The form field of one schema property. */
export function fieldOf(root, name, prop, required) {
  const { s, nullable: wrapped } = resolve(root, prop);
  const types = [].concat(s.type || []);
  const nullable = wrapped || types.includes('null');
  const t = types.find((x) => x !== 'null');
  const consts = Array.isArray(s.oneOf) && s.oneOf.length && s.oneOf.every((o) => 'const' in o) ? s.oneOf : null;
  let type;
  let options;
  if (consts) {
    type = 'enum';
    options = consts.map((o) => ({ value: o.const, label: o.description ? `${o.const} — ${helpText(o.description).split('. ')[0].replace(/\.$/, '')}` : o.const }));
  } else if (Array.isArray(s.enum)) {
    type = 'enum';
    options = s.enum;
  } else if (t === 'integer') type = 'int';
  else if (t === 'number') type = 'number';
  else if (t === 'boolean') type = 'bool';
  else if (t === 'string') type = 'string';
  else if (t === 'array') {
    const items = resolve(root, s.items).s;
    type = items.type === 'string' ? 'list' : items.type === 'number' || items.type === 'integer' ? 'numbers' : 'json';
  } else type = 'json';
  const field = {
    name, type, required, help: helpText(prop.description || s.description),
    default: 'default' in prop ? prop.default : required ? (prop.examples?.[0] ?? s.examples?.[0] ?? null) : null,
    min: s.minimum ?? s.exclusiveMinimum, max: s.maximum ?? s.exclusiveMaximum, schema: true,
  };
  if (options) field.options = nullable && field.default === null ? [{ value: '', label: '(default)' }, ...options] : options;
  return field;
}

/**
 * The form fields of `kind` (its module) from its `contract` (an entry of GET /api/v1/kinds):
 * first the required and the `layout` fields in that order, then every other param of the
 * schema in a closed "More parameters" group. `kind.fields[name]` overrides what the schema
 * says about presentation (`hidden: true` leaves a param to `toParams`).
 */
export function formFields(kind, contract) {
  const schema = contract?.params || { properties: {} };
  const required = new Set(schema.required || []);
  const overrides = kind.fields || {};
  const local = new Map((kind.local || []).map((p) => [p.name, { ...p, local: true }]));
  const fromSchema = new Map(Object.entries(schema.properties || {}).map(([name, prop]) => {
    const f = { ...fieldOf(schema, name, prop, required.has(name)), ...overrides[name] };
    if (overrides[name] && 'default' in overrides[name]) f.formDefault = true; // the form's own default, not the schema's
    if (overrides[name] && 'help' in overrides[name]) f.formHelp = true; // prose beyond the doc string
    return [name, f];
  }));
  const first = [...required, ...(kind.layout || [])].filter((n, i, all) => all.indexOf(n) === i);
  const out = [];
  for (const n of first) {
    const f = fromSchema.get(n) || local.get(n);
    if (f && !f.hidden) out.push(f);
  }
  for (const [n, f] of local) if (!first.includes(n)) out.push(f);
  const rest = [...fromSchema.keys()].filter((n) => !first.includes(n)).sort();
  for (const n of rest) {
    const f = fromSchema.get(n);
    if (!f.hidden) out.push({ group: 'More parameters', ...f });
  }
  out.hidden = [...fromSchema.values()].filter((f) => f.hidden).map((f) => f.name);
  return out;
}
