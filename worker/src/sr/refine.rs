//! The final refit of the Pareto front's members: multi-start parameter fits (structured
//! exponent starts 0, +-1, +-0.5, 2, the current values and a few seeded random ones, the best
//! kept) and the pruning of near-neutral parts (an exponent ~0, an exponent near a half
//! integer, an additive constant tiny against its term, a factor or divisor ~1), each kept only
//! if the caller's test (validation error within the selection rule's margin) accepts it. The
//! thesis calibrates every structure's parameters by a local search (4.2); this repeats that
//! search from several starts on the few formulas that can be reported.

use super::eval::{Data, Evaluator};
use super::expr::{Expr, Func, Node, children};
use super::local_search::{Effort, LocalSearch, Method, fit_all};
use super::simplify::{Simplified, tidy};
use crate::rng::Rng;

/// LM iterations per start.
const ITERATIONS: usize = 60;

/// Structured starts for exponents (|a|^k, (4.6)): the values physical laws use.
pub const EXPONENT_STARTS: [f64; 6] = [0.0, 1.0, -1.0, 0.5, -0.5, 2.0];

/// A parameter or constant within this of a neutral value (0 for an exponent, the nearest half
/// integer for an exponent, 1 for a factor) is a pruning candidate; an additive constant within
/// this share of its term's root mean square on the training rows.
const NEAR: f64 = 0.15;

/// A parameter within this share of an integer (of max(1, |integer|)) on every dataset becomes
/// that integer.
const SNAP: f64 = 0.05;

/// Parameters that are the exponent of a power node (`|a|^k`), ascending.
fn exponent_params(e: &Expr) -> Vec<u8> {
    let mut v: Vec<u8> = (0..e.len())
        .filter(|&i| e.nodes[i] == Node::Func(Func::Pow))
        .filter_map(|i| match e.nodes[e.children(i).0[1]] {
            Node::Param(k) => Some(k),
            _ => None,
        })
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The starts tried for `e` from `params` (per dataset): the given values first, then the
/// exponent grid (every combination for up to two exponent parameters, otherwise each one
/// alone and all at once), then `random` seeded starts (exponents uniform in [-2, 2], other
/// parameters the current value times e^N(0, 1), sign flipped with probability 1/4).
pub fn starts(
    e: &Expr,
    params: &[Vec<f64>],
    seed: u64,
    key: u64,
    random: usize,
) -> Vec<Vec<Vec<f64>>> {
    let exps = exponent_params(e);
    let set = |assign: &[(u8, f64)]| -> Vec<Vec<f64>> {
        params
            .iter()
            .map(|ps| {
                let mut v = ps.clone();
                for &(k, x) in assign {
                    v[k as usize] = x;
                }
                v
            })
            .collect()
    };
    let mut out = vec![params.to_vec()];
    match exps[..] {
        [] => {}
        [a] => out.extend(EXPONENT_STARTS.iter().map(|&x| set(&[(a, x)]))),
        [a, b] => {
            for &x in &EXPONENT_STARTS {
                out.extend(EXPONENT_STARTS.iter().map(|&y| set(&[(a, x), (b, y)])));
            }
        }
        _ => {
            for &x in &EXPONENT_STARTS {
                out.extend(exps.iter().map(|&k| set(&[(k, x)])));
                out.push(set(&exps.iter().map(|&k| (k, x)).collect::<Vec<_>>()));
            }
        }
    }
    let used = e.params_used();
    for s in 0..random {
        let mut rng = Rng::derive(seed, &[0x3A17, key, s as u64]);
        out.push(
            params
                .iter()
                .map(|ps| {
                    let mut v = ps.clone();
                    for &k in &used {
                        let k = k as usize;
                        v[k] = if exps.contains(&(k as u8)) {
                            rng.range(-2.0, 2.0)
                        } else {
                            let flip = if rng.uniform() < 0.25 { -1.0 } else { 1.0 };
                            flip * v[k] * rng.normal().exp()
                        };
                    }
                    v
                })
                .collect(),
        );
    }
    out
}

/// Fits `e` from every start of [`starts`] (Levenberg-Marquardt) and keeps the lowest training
/// fitness (sum of the datasets' MSEs, thesis Sec. 5.5; the earliest start on ties). The given
/// values are a start, so the result is never worse than `params` refitted.
pub fn multistart(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    train: &[Data],
    seed: u64,
    key: u64,
    random: usize,
) -> Simplified {
    let ls = LocalSearch {
        method: Method::LevenbergMarquardt,
        iterations: ITERATIONS,
    };
    let mut effort = Effort::default();
    let mut best = Simplified {
        expr: e.clone(),
        params: params.to_vec(),
        fitness: super::local_search::fitness(ev, e, train, params),
    };
    if e.params_used().is_empty() {
        return best;
    }
    for mut ps in starts(e, params, seed, key, random) {
        let f = fit_all(ev, e, train, &mut ps, ls, &mut effort);
        if f < best.fitness {
            best.fitness = f;
            best.params = ps;
        }
    }
    best
}

/// The single number a lone parameter or constant subtree holds, per dataset.
fn leaf_values(nodes: &[Node], i: usize, params: &[Vec<f64>]) -> Option<Vec<f64>> {
    match nodes[i] {
        Node::Const(c) => Some(vec![c; params.len()]),
        Node::Param(k) => Some(params.iter().map(|ps| ps[k as usize]).collect()),
        _ => None,
    }
}

/// The values of every subtree of `e` on every dataset's rows: `[node][dataset][row]`.
fn subtree_values(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    data: &[Data],
) -> Vec<Vec<Vec<f64>>> {
    (0..e.len())
        .map(|i| {
            let sub = e.subtree(i);
            data.iter()
                .zip(params)
                .map(|(d, p)| {
                    let mut f = Vec::new();
                    ev.predict(&sub, d, p, &mut f);
                    f
                })
                .collect()
        })
        .collect()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The near-neutral edits of `e` (untidied), each a smaller or simpler formula, judged on the
/// training rows of every dataset with threshold [`NEAR`]:
/// - a parameter within [`SNAP`] of an integer becomes that integer (a factor ~1 goes);
/// - `|a|^k` (4.6) with k ~ 0 becomes 1; with k near a half integer h, the exponent becomes h;
/// - a term of a sum or difference whose RMS is small against the other's is dropped
///   (`c - t` becomes -t when c goes), e.g. an additive constant ~1e-3 of its term;
/// - a factor or divisor within [`NEAR`] of 1 on every row is dropped (a constant ~1, or a
///   column raised to ~0);
/// - a subtree that reads a column but is nearly constant on the rows (spread within
///   [`NEAR`] of its mean) becomes a parameter valued its mean, or that number if no
///   parameter is free among the first `width` (a distractor standing in for a constant).
pub fn neutral_edits(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    train: &[Data],
) -> Vec<(Expr, Vec<Vec<f64>>)> {
    let nodes = &e.nodes;
    let vals = subtree_values(ev, e, params, train);
    let mut out = Vec::new();
    let same = |e: Expr| (e, params.to_vec());
    let near = |v: &[f64], to: f64| v.iter().all(|x| (x - to).abs() <= NEAR);
    let all_rows = |i: usize, f: &dyn Fn(f64) -> bool| vals[i].iter().flatten().all(|&x| f(x));
    let reads_var = |i: usize| e.subtree(i).nodes.iter().any(|n| matches!(n, Node::Var(_)));
    let used = e.params_used();
    let free = free_parameter(e, params);
    for &k in &used {
        let v: Vec<f64> = params.iter().map(|ps| ps[k as usize]).collect();
        let r = v[0].round();
        if v.iter().all(|x| (x - r).abs() <= SNAP * r.abs().max(1.0)) {
            let by: Vec<Node> = nodes
                .iter()
                .map(|&n| {
                    if n == Node::Param(k) {
                        Node::Const(r)
                    } else {
                        n
                    }
                })
                .collect();
            out.push(same(Expr::new(by)));
        }
    }
    for i in 0..e.len() {
        let ([ia, ib], arity) = children(nodes, i);
        if arity > 0 && reads_var(i) {
            let (mut lo, mut hi, mut sum, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0);
            for &x in vals[i].iter().flatten() {
                (lo, hi, sum, n) = (lo.min(x), hi.max(x), sum + x, n + 1.0);
            }
            let mean = sum / n;
            if lo.is_finite() && hi.is_finite() && hi - lo <= NEAR * mean.abs() {
                let per: Vec<f64> = vals[i]
                    .iter()
                    .map(|v| v.iter().sum::<f64>() / v.len().max(1) as f64)
                    .collect();
                out.push(match free {
                    Some(k) => {
                        let mut ps = params.to_vec();
                        for (p, m) in ps.iter_mut().zip(&per) {
                            p[k as usize] = *m;
                        }
                        (e.replace_subtree(i, &[Node::Param(k)]), ps)
                    }
                    None => same(e.replace_subtree(i, &[Node::Const(mean)])),
                });
                continue;
            }
        }
        let Node::Func(f) = nodes[i] else { continue };
        if arity != 2 {
            continue;
        }
        let keep = |j: usize| e.subtree(j).nodes;
        match f {
            Func::Pow => {
                let Some(k) = leaf_values(nodes, ib, params) else {
                    continue;
                };
                if near(&k, 0.0) {
                    out.push(same(e.replace_subtree(i, &[Node::Const(1.0)])));
                    continue;
                }
                let h = (2.0 * k[0]).round() / 2.0;
                if near(&k, h) && nodes[ib] != Node::Const(h) {
                    out.push(same(e.replace_subtree(ib, &[Node::Const(h)])));
                }
            }
            Func::Add | Func::Sub => {
                for (small, other, other_first) in [(ib, ia, true), (ia, ib, false)] {
                    let tiny = vals[small]
                        .iter()
                        .zip(&vals[other])
                        .all(|(s, o)| rms(s) <= NEAR * rms(o));
                    if !tiny {
                        continue;
                    }
                    let mut by = keep(other);
                    if f == Func::Sub && !other_first {
                        by.push(Node::Func(Func::Neg));
                    }
                    out.push(same(e.replace_subtree(i, &by)));
                }
            }
            Func::Mul | Func::Div => {
                let sides: &[(usize, usize)] = if f == Func::Mul {
                    &[(ib, ia), (ia, ib)]
                } else {
                    &[(ib, ia)]
                };
                for &(one, other) in sides {
                    if all_rows(one, &|x| (x - 1.0).abs() <= NEAR) {
                        out.push(same(e.replace_subtree(i, &keep(other))));
                    }
                }
            }
            _ => {}
        }
    }
    out
}

/// The lowest parameter index that `e` does not use among the `params` vectors' width.
fn free_parameter(e: &Expr, params: &[Vec<f64>]) -> Option<u8> {
    let used = e.params_used();
    (0..params.first().map_or(0, Vec::len) as u8).find(|k| !used.contains(k))
}

/// The formula with one column replaced everywhere by its mean on the training rows (a
/// parameter valued each dataset's mean if one is free, else the mean over all of them), for
/// every column it reads: does it need that input at all? A column can stand in for what no
/// part near neutral shows, e.g. `k1 x1 + k2 x4` where k2 x4 stands in for an offset.
pub fn column_ablations(
    e: &Expr,
    params: &[Vec<f64>],
    train: &[Data],
) -> Vec<(Expr, Vec<Vec<f64>>)> {
    let free = free_parameter(e, params);
    let mut out = Vec::new();
    for v in e.vars_used() {
        let means: Vec<f64> = train.iter().map(|d| d.column_mean(v as usize)).collect();
        let (by, ps) = match free {
            Some(k) => {
                let mut ps = params.to_vec();
                for (p, m) in ps.iter_mut().zip(&means) {
                    p[k as usize] = *m;
                }
                (Node::Param(k), ps)
            }
            None => (
                Node::Const(means.iter().sum::<f64>() / means.len().max(1) as f64),
                params.to_vec(),
            ),
        };
        let nodes = e
            .nodes
            .iter()
            .map(|&n| if n == Node::Var(v) { by } else { n })
            .collect();
        out.push((Expr::new(nodes), ps));
    }
    out
}

/// Greedy pruning of `base` (already refitted): every near-neutral edit, then every column
/// ablation ([`column_ablations`]), is tidied, refitted from several starts and offered to
/// `accept` (which compares it with `base`, e.g. by validation error, and may refuse formulas
/// invalid over the box); the first accepted edit that makes the formula smaller, or equal in
/// size with fewer columns (then fewer parameters), is taken, and the search goes on from it. Returns the accepted formulas in order (empty if none). `stop` is
/// polled between refits.
pub fn prune(
    ev: &mut Evaluator,
    base: &Simplified,
    train: &[Data],
    seed: u64,
    key: u64,
    accept: &mut dyn FnMut(&mut Evaluator, &Simplified) -> bool,
    stop: &dyn Fn() -> bool,
) -> Vec<Simplified> {
    let mut chain: Vec<Simplified> = Vec::new();
    let mut cur = base.clone();
    let mut step = 0u64;
    'outer: while !stop() {
        let edits = neutral_edits(ev, &cur.expr, &cur.params, train);
        let ablations = column_ablations(&cur.expr, &cur.params, train);
        for (edit, ep) in edits.into_iter().chain(ablations) {
            if stop() {
                break 'outer;
            }
            let (cand, cp) = tidy(ev, &edit, &ep, train);
            let fewer = |e: &Expr| (e.vars_used().len(), e.params_used().len());
            let simpler = cand.len() < cur.expr.len()
                || (cand.len() == cur.expr.len() && fewer(&cand) < fewer(&cur.expr));
            if !simpler {
                continue;
            }
            step += 1;
            let fitted = multistart(ev, &cand, &cp, train, seed, key ^ (step << 32), 2);
            if fitted.fitness.is_finite() && accept(ev, &fitted) {
                chain.push(fitted.clone());
                cur = fitted;
                continue 'outer;
            }
        }
        break;
    }
    chain
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sr::format::{parse, text};

    fn names() -> Vec<String> {
        ["x1", "x2", "x3", "x4"].map(String::from).to_vec()
    }

    /// x1..x4 uniform in [0.5, 2], y = f(x) (1 + noise N(0, 1)), 200 rows.
    fn data(noise: f64, f: impl Fn(&[f64]) -> f64) -> Data {
        let mut r = Rng::new(8);
        let cols: Vec<Vec<f64>> = (0..4)
            .map(|_| (0..200).map(|_| r.range(0.5, 2.0)).collect())
            .collect();
        let y: Vec<f64> = (0..200)
            .map(|i| {
                f(&[cols[0][i], cols[1][i], cols[2][i], cols[3][i]]) * (1.0 + noise * r.normal())
            })
            .collect();
        let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
        Data::new(&refs, &y)
    }

    fn start(values: &[f64]) -> Vec<Vec<f64>> {
        let mut v = vec![0.0; 10];
        v[..values.len()].copy_from_slice(values);
        vec![v]
    }

    /// Prunes `f` (parameters `values`) with every edit accepted that keeps the training
    /// fitness within 10 % of the refitted formula's (so dropping a column it needs is
    /// refused); the chain's last formula.
    fn pruned(f: &str, values: &[f64], d: &Data) -> Option<Simplified> {
        let mut ev = Evaluator::new();
        let e = parse(f, &names(), 8).unwrap();
        let base = multistart(
            &mut ev,
            &e,
            &start(values),
            std::slice::from_ref(d),
            1,
            0,
            0,
        );
        let limit = 1.1 * base.fitness + 1e-30;
        let chain = prune(
            &mut ev,
            &base,
            std::slice::from_ref(d),
            1,
            0,
            &mut |_, c| c.fitness <= limit,
            &|| false,
        );
        chain.last().cloned()
    }

    /// y = 2 x1 + 0.3 fitted as `k1 x1 + k2 x4`: x4 stands in for the offset. Dropping its term
    /// loses the offset and is refused; replacing x4 by its mean (a free parameter) gives the
    /// truth, refitted exactly (then the factor 2.00 snaps). Every column the formula reads
    /// gets one ablation, valued its mean.
    #[test]
    fn a_column_standing_in_for_a_constant_is_ablated() {
        let n = names();
        let d = data(0.0, |x| 2.0 * x[0] + 0.3);
        let s = pruned("k1 * x1 + k2 * x4", &[2.0, 0.2], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "2 * x1 + k1", "k1 = 2.00 snaps too");
        let k = &s.params[0];
        assert!((k[0] - 0.3).abs() < 1e-9, "{k:?}");
        assert!(s.fitness < 1e-20, "{}", s.fitness);
        let e = parse("k1 * x1 + k2 * x4", &n, 8).unwrap();
        let ablations = column_ablations(&e, &start(&[2.0, 0.2]), std::slice::from_ref(&d));
        assert_eq!(ablations.len(), 2);
        let mean4 = d.column_mean(3);
        assert!((0.5..2.0).contains(&mean4));
        assert_eq!(text(&ablations[1].0, &n), "k1 * x1 + k2 * k3");
        assert_eq!(ablations[1].1[0][2], mean4);
        // no parameter free: the mean itself
        let full = start(&[2.0, 0.2, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        let e = parse(
            "k1 * x1 + k2 * x4 + k3 + k4 + k5 + k6 + k7 + k8 + k9 + k10",
            &n,
            10,
        )
        .unwrap();
        let ablations = column_ablations(&e, &full, std::slice::from_ref(&d));
        assert!(ablations[1].0.nodes.contains(&Node::Const(mean4)));
    }

    /// The relativistic mass m / sqrt(1 - (v/c)^2) with c = 2.5 as `k1 x1 (k2 + k3 x2^k4)^k5`:
    /// from the local optimum a random start reached, LM alone stays there; the structured
    /// exponent starts (k4 = 2, k5 = -0.5) reach the exact parameters.
    #[test]
    fn structured_exponent_starts_leave_a_local_optimum() {
        let d = data(0.0, |x| x[0] / (1.0 - (x[1] / 2.5).powi(2)).sqrt());
        let e = parse("k1 * x1 * (k2 + k3 * x2 ^ k4) ^ k5", &names(), 8).unwrap();
        let mut ev = Evaluator::new();
        let ls = LocalSearch {
            method: Method::LevenbergMarquardt,
            iterations: ITERATIONS,
        };
        let local = start(&[1.0, 1.0, 0.2, -0.3, 0.4]);
        let mut plain = local.clone();
        let f_plain = fit_all(
            &mut ev,
            &e,
            std::slice::from_ref(&d),
            &mut plain,
            ls,
            &mut Effort::default(),
        );
        let ms = multistart(&mut ev, &e, &local, std::slice::from_ref(&d), 1, 0, 0);
        assert!(
            f_plain > 1e-6,
            "the start is a local optimum: {f_plain} {plain:?}"
        );
        assert!(ms.fitness < 1e-20, "{} {:?}", ms.fitness, ms.params);
        let k = &ms.params[0];
        // k1 (k2 + k3 x^k4)^k5 is exact for k1 k2^k5 = 1, k3 / k2 = -1 / 6.25, k4 = 2, k5 = -0.5.
        assert!(
            (k[3] - 2.0).abs() < 1e-6 && (k[4] + 0.5).abs() < 1e-6,
            "{k:?}"
        );
        assert!((k[2] / k[1] + 0.16).abs() < 1e-6, "{k:?}");
        // Deterministic: the same starts give the same bits.
        let again = multistart(&mut ev, &e, &local, std::slice::from_ref(&d), 1, 0, 0);
        assert_eq!(again, ms);
        // The grid: the given start, then 6 x 6 exponent pairs, then the random starts.
        assert_eq!(starts(&e, &local, 1, 0, 3).len(), 1 + 36 + 3);
    }

    /// The shapes: an additive constant ~1e-3 of its term, a distractor raised to
    /// almost zero standing in for 1, a factor ~1, an exponent near 1/2, a column raised to ~0.
    #[test]
    fn near_neutral_parts_are_pruned_to_the_simple_formula() {
        let n = names();
        let d = data(0.01, |x| x[0] * x[1]);
        let s = pruned("(x1 + k1) * x2 * k2", &[-0.0035, 1.0], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "x1 * x2");
        let d = data(0.01, |x| x[0] / (x[1] + 1.0));
        let s = pruned("x1 / (x2 + x4 ^ k1)", &[0.0016], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "x1 / (x2 + 1)");
        let s = pruned("x1 / (x2 + k1 ^ x4)", &[-1.002], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "x1 / (x2 + 1)", "|-1.002|^x4 ~ 1");
        let d = data(0.01, |x| 3.0 * x[0].sqrt());
        let s = pruned("k1 * x1 ^ k2 * x3 ^ k3", &[3.0, 0.52, 0.001], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "3 * sqrt(x1)", "k1 = 3.00 snaps too");
        let d = data(0.01, |x| x[0] * x[2].sqrt() / 1.0004);
        let s = pruned("x1 * sqrt(x3) / k1", &[1.0004], &d).unwrap();
        assert_eq!(text(&s.expr, &n), "x1 * sqrt(x3)");
    }

    /// Parts that matter are no candidates, and a refused edit leaves the chain empty.
    #[test]
    fn parts_that_matter_stay() {
        let d = data(0.0, |x| x[0].powf(0.7) * (x[1] + 0.5));
        let mut ev = Evaluator::new();
        let e = parse("x1 ^ k1 * (x2 + k2)", &names(), 8).unwrap();
        let p = start(&[0.7, 0.5]);
        assert!(neutral_edits(&mut ev, &e, &p, std::slice::from_ref(&d)).is_empty());
        let e = parse("x1 ^ k1 * (x2 + k2)", &names(), 8).unwrap();
        let p = start(&[0.7, 0.001]);
        // k2 snapped to 0, and the term k2 dropped from x2 + k2: the same formula
        let edits = neutral_edits(&mut ev, &e, &p, std::slice::from_ref(&d));
        assert_eq!(edits.len(), 2);
        let chain = prune(
            &mut ev,
            &Simplified {
                expr: e,
                params: p,
                fitness: 0.0,
            },
            std::slice::from_ref(&d),
            1,
            0,
            &mut |_, _| false,
            &|| false,
        );
        assert!(chain.is_empty());
    }
}
