//! A raw emission model (or combustion model) as one standalone C99 source: `int
//! calib_model(const double in[], double out[])` evaluates the model for one operating point
//! exactly as [`RawEmissionModel::predict`] does, with only `<math.h>`.
//!
//! Per call: c_m (5.1) and p_mf (5.2) from n_e [rpm] and m_f [kg/s] with the engine constants
//! baked in; the base-map weights at (c_m, p_mf) by the service's rule (normalised to the
//! base-map points' bounding box, barycentric on the first triangle that holds the point with
//! the same tolerance, else the nearest point of the hull's boundary, ties to the first edge);
//! gamma_u = (u + shift) / u_0 (5.6); the correction formula, written by the `sr` exporter
//! ([`crate::sr::format::c_function`], calib's protected division, log and power); then (5.8),
//! (5.13), (6.5), (6.8). Compile with `-std=c99` (or `-ffp-contract=off`) so that the compiler
//! does not fuse multiplications and additions, and link with `-lm`.

use crate::emission_model::RawEmissionModel;
use crate::meta::EngineMeta;
use crate::qss::{ON_EDGE, Output, shift_of};
use crate::sr::format;

/// A C double literal that reads back to the same `f64`.
fn lit(v: f64) -> String {
    if v.is_nan() {
        "NAN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "INFINITY".into()
        } else {
            "-INFINITY".into()
        }
    } else {
        format!("{v:e}")
    }
}

/// A C string literal of a column name (printable by the name rules; quotes and backslashes
/// escaped).
fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' | '\\' => {
                out.push('\\');
                out.push(c);
            }
            c if c.is_control() => out.push(' '),
            // `?` escaped against trigraphs
            '?' => out.push_str("\\?"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A comment's text that cannot end the comment.
fn comment(s: &str) -> String {
    s.replace("*/", "* /")
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

fn array(values: impl IntoIterator<Item = String>) -> String {
    let v: Vec<String> = values.into_iter().collect();
    let mut out = String::new();
    for (k, chunk) in v.chunks(4).enumerate() {
        if k > 0 {
            out.push('\n');
        }
        out.push_str("    ");
        out.push_str(&chunk.join(", "));
        out.push(',');
    }
    out
}

/// The C source of `model` for the engine `meta` (stroke, displacement, cylinders, lower
/// heating value); `title` goes into the header comment.
pub fn model_c(model: &RawEmissionModel, meta: &EngineMeta, title: &str) -> String {
    let inputs = model.required_columns();
    let outputs = model.outputs();
    let mesh = model.mesh();
    let spec = model.spec();
    let idx = |c: &str| {
        inputs
            .iter()
            .position(|x| x == c)
            .expect("a required column")
    };
    let mut s = String::new();
    s.push_str(&format!(
        "/* {}\n *\n * The raw emission model of calib (thesis 5.2, 5.8, 5.13; combustion model 6.5, 6.8)\n\
         * for one operating point: int calib_model(const double in[CALIB_MODEL_N_IN],\n\
         * double out[CALIB_MODEL_N_OUT]); returns 0, or 1 (outputs NaN) when n_e <= 0 or NaN.\n *\n\
         * Inputs, in this order (units of calib's docs/data-format.md):\n",
        comment(title)
    ));
    for (k, c) in inputs.iter().enumerate() {
        s.push_str(&format!(" *   in[{k}]  {}\n", comment(c)));
    }
    s.push_str(" * Outputs:\n");
    for (k, o) in outputs.iter().enumerate() {
        let unit = match o {
            Output::Nox => "NOx mass flow [kg/s] (5.8)",
            Output::Pm => "filter smoke number [FSN] (5.13)",
            Output::PhiB50 => "combustion centre [deg CA aTDC] (6.5)",
            Output::PhiB90 => "90 % burnt [deg CA aTDC] (6.8)",
        };
        s.push_str(&format!(" *   out[{k}] {}: {unit}\n", o.column()));
    }
    s.push_str(&format!(
        " * Engine: {} (stroke {} m, displacement {} m^3, {} cylinders, H_l {} J/kg).\n\
         * Outside the hull of the base-map points every base map takes the value of the nearest\n\
         * point of the hull's boundary (in coordinates normalised to the points' bounding box).\n\
         * Compile with -std=c99 (or -ffp-contract=off); link with -lm.\n */\n\n",
        comment(&meta.name),
        lit(meta.stroke),
        lit(meta.displacement),
        meta.cylinders,
        lit(meta.lower_heating_value)
    ));
    s.push_str("#include <math.h>\n\n");
    s.push_str(&format!(
        "#define CALIB_MODEL_N_IN {}\n#define CALIB_MODEL_N_OUT {}\n\n",
        inputs.len(),
        outputs.len()
    ));
    s.push_str(&format!(
        "static const char *const calib_model_inputs[CALIB_MODEL_N_IN] = {{\n{}\n}};\n",
        array(inputs.iter().map(|c| c_string(c)))
    ));
    s.push_str(&format!(
        "static const char *const calib_model_outputs[CALIB_MODEL_N_OUT] = {{\n{}\n}};\n\n",
        array(outputs.iter().map(|o| c_string(o.column())))
    ));
    // the mesh
    let (lo, span) = mesh.normalisation();
    let pts = mesh.unit_points();
    s.push_str(&format!(
        "#define CALIB_M_POINTS {}\n#define CALIB_M_TRIANGLES {}\n#define CALIB_M_BOUNDARY {}\n",
        pts.len(),
        mesh.triangles().len(),
        mesh.boundary().len()
    ));
    s.push_str(&format!(
        "static const double calib_m_lo[2] = {{{}, {}}};\nstatic const double calib_m_span[2] = {{{}, {}}};\n",
        lit(lo[0]),
        lit(lo[1]),
        lit(span[0]),
        lit(span[1])
    ));
    s.push_str(&format!(
        "/* base-map points, normalised */\nstatic const double calib_m_pts[CALIB_M_POINTS][2] = {{\n{}\n}};\n",
        array(pts.iter().map(|p| format!("{{{}, {}}}", lit(p[0]), lit(p[1]))))
    ));
    s.push_str(&format!(
        "static const int calib_m_tri[CALIB_M_TRIANGLES][3] = {{\n{}\n}};\n",
        array(
            mesh.triangles()
                .iter()
                .map(|t| format!("{{{}, {}, {}}}", t[0], t[1], t[2]))
        )
    ));
    s.push_str(&format!(
        "static const int calib_m_bnd[CALIB_M_BOUNDARY][2] = {{\n{}\n}};\n\n",
        array(
            mesh.boundary()
                .iter()
                .map(|e| format!("{{{}, {}}}", e[0], e[1]))
        )
    ));
    for m in &spec.maps {
        s.push_str(&format!(
            "/* base map of {} (shift {} added to the column first) */\nstatic const double calib_m_map_{}[CALIB_M_POINTS] = {{\n{}\n}};\n",
            comment(&m.column),
            lit(shift_of(&m.column)),
            idx(&m.column),
            array(m.values.iter().map(|&v| lit(v)))
        ));
    }
    for o in &outputs {
        let out = spec.output(*o).expect("the model has it");
        s.push_str(&format!(
            "/* base map of the scaled {} */\nstatic const double calib_m_base_{}[CALIB_M_POINTS] = {{\n{}\n}};\n",
            o.column(),
            o.column(),
            array(out.base_values.iter().map(|&v| lit(v)))
        ));
    }
    s.push_str(&format!(
        "
static double calib_m_orient(const double a[2], const double b[2], const double c[2]) {{
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
}}

/* Interpolation weights at (c_m, p_mf) (5.7): barycentric in the first triangle that holds
 * the point (weights >= -{on_edge}); else the nearest point of the boundary. */
static void calib_m_locate(double c_m, double p_mf, int v[3], double w[3]) {{
    double p[2];
    double best = INFINITY, bt = 0.0;
    int k, ba = 0, bb = 0;
    p[0] = (c_m - calib_m_lo[0]) / calib_m_span[0];
    p[1] = (p_mf - calib_m_lo[1]) / calib_m_span[1];
    for (k = 0; k < CALIB_M_TRIANGLES; k++) {{
        const double *a = calib_m_pts[calib_m_tri[k][0]];
        const double *b = calib_m_pts[calib_m_tri[k][1]];
        const double *c = calib_m_pts[calib_m_tri[k][2]];
        double area = calib_m_orient(a, b, c);
        double w0 = calib_m_orient(p, b, c) / area;
        double w1 = calib_m_orient(a, p, c) / area;
        double w2 = calib_m_orient(a, b, p) / area;
        if (w0 >= -{on_edge} && w1 >= -{on_edge} && w2 >= -{on_edge}) {{
            v[0] = calib_m_tri[k][0]; v[1] = calib_m_tri[k][1]; v[2] = calib_m_tri[k][2];
            w[0] = w0; w[1] = w1; w[2] = w2;
            return;
        }}
    }}
    for (k = 0; k < CALIB_M_BOUNDARY; k++) {{
        const double *pa = calib_m_pts[calib_m_bnd[k][0]];
        const double *pb = calib_m_pts[calib_m_bnd[k][1]];
        double ex = pb[0] - pa[0], ey = pb[1] - pa[1];
        double t = ((p[0] - pa[0]) * ex + (p[1] - pa[1]) * ey) / (ex * ex + ey * ey);
        double dx, dy, d;
        t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
        dx = p[0] - (pa[0] + t * ex);
        dy = p[1] - (pa[1] + t * ey);
        d = dx * dx + dy * dy;
        if (d < best) {{
            best = d; ba = calib_m_bnd[k][0]; bb = calib_m_bnd[k][1]; bt = t;
        }}
    }}
    v[0] = ba; v[1] = bb; v[2] = ba;
    w[0] = 1.0 - bt; w[1] = bt; w[2] = 0.0;
}}

static double calib_m_apply(const int v[3], const double w[3], const double *values) {{
    return w[0] * values[v[0]] + w[1] * values[v[1]] + w[2] * values[v[2]];
}}
",
        on_edge = lit(ON_EDGE)
    ));
    // the correction formulas, by the sr exporter
    let mut calls = Vec::new();
    for o in &outputs {
        let (expr, names, params) = model.correction(*o).expect("the model has it");
        let fname = format!("calib_m_gamma_{}", o.column());
        s.push('\n');
        s.push_str(&format::c_function(expr, names, &fname));
        let mut args: Vec<String> = Vec::new();
        for v in expr.vars_used() {
            let name = &names[v as usize];
            args.push(match name.as_str() {
                "c_m" => "c_m".to_string(),
                "p_mf" => "p_mf".to_string(),
                _ => {
                    let u = name.strip_prefix("gamma_").expect("checked by the model");
                    format!(
                        "(in[{k}] + {}) / calib_m_apply(v, w, calib_m_map_{k})",
                        lit(shift_of(u)),
                        k = idx(u)
                    )
                }
            });
        }
        for k in expr.params_used() {
            args.push(lit(params[k as usize]));
        }
        calls.push((o, fname, args));
    }
    s.push_str(
        "
int calib_model(const double in[CALIB_MODEL_N_IN], double out[CALIB_MODEL_N_OUT]) {
    const double pi = 3.14159265358979323846;
    int v[3];
    double w[3], w_e, c_m, p_mf, gamma, mu_0;
",
    );
    s.push_str(&format!(
        "    if (!(in[{n}] > 0.0)) {{
        int k;
        for (k = 0; k < CALIB_MODEL_N_OUT; k++) out[k] = NAN;
        return 1;
    }}
    /* (5.1), (5.2) */
    w_e = 2.0 * pi * in[{n}] / 60.0;
    c_m = w_e * {stroke} / pi;
    p_mf = {lhv} * in[{m}] * 4.0 * pi / ({disp} * w_e);
    calib_m_locate(c_m, p_mf, v, w);
    (void)c_m; (void)p_mf;
",
        n = idx("n_e"),
        m = idx("m_f"),
        stroke = lit(meta.stroke),
        lhv = lit(meta.lower_heating_value),
        disp = lit(meta.displacement),
    ));
    for (k, (o, fname, args)) in calls.iter().enumerate() {
        let estimate = match o {
            Output::Nox => format!("gamma * mu_0 * in[{}]", idx("m_f")),
            Output::Pm => "(mu_0 + 1.0) * gamma - 1.0".to_string(),
            Output::PhiB50 | Output::PhiB90 => format!("gamma * mu_0 + in[{}]", idx("u_soi")),
        };
        s.push_str(&format!(
            "    /* {col} */\n    gamma = {fname}({args});\n    mu_0 = calib_m_apply(v, w, calib_m_base_{col});\n    out[{k}] = {estimate};\n",
            col = o.column(),
            args = args.join(", "),
        ));
    }
    s.push_str("    return 0;\n}\n");
    s
}
