//! Simplification of a found formula, keeping its accuracy: constant folding, algebraic
//! identities, parameter-only subtrees merged into one parameter, and parameters that do not
//! matter replaced by constants (the thesis observed unused parameters in its NOx formula,
//! 5.14-5.16), and parameter-free subtrees that are one number on the training rows (such as
//! exp(-0.5 p_mf) with p_mf in Pa) replaced by it. Every step that is not exact is refitted and
//! kept only if the fitness holds.

use super::eval::{Data, Evaluator, eval_scalar};
use super::expr::{Expr, Func, Node, children};
use super::local_search::{Effort, LocalSearch, Method, fit_all};

/// A simplified formula with its refitted parameters and training fitness.
#[derive(Debug, Clone, PartialEq)]
pub struct Simplified {
    pub expr: Expr,
    pub params: Vec<Vec<f64>>,
    pub fitness: f64,
}

/// LM iterations for refits during simplification.
const REFIT_ITERATIONS: usize = 60;

fn is_const(n: &[Node], c: f64) -> bool {
    n.len() == 1 && matches!(n[0], Node::Const(v) if v == c)
}

/// One bottom-up pass of constant folding and identities that hold wherever the tree is finite
/// (x+0, x-0, 0-x, x*1, x*0, x/1, 0/x, 1^x, x^0, --x, x-x).
fn fold_identities(nodes: &[Node], i: usize) -> Vec<Node> {
    let ([ia, ib], arity) = children(nodes, i);
    let node = nodes[i];
    let Node::Func(f) = node else {
        return vec![node];
    };
    let a = fold_identities(nodes, ia);
    if arity == 1 {
        if let [Node::Const(c)] = a[..] {
            return vec![Node::Const(super::eval::apply_scalar(f, c, 0.0))];
        }
        if f == Func::Neg && a.last() == Some(&Node::Func(Func::Neg)) {
            return a[..a.len() - 1].to_vec();
        }
        let mut out = a;
        out.push(node);
        return out;
    }
    let b = fold_identities(nodes, ib);
    if let ([Node::Const(x)], [Node::Const(y)]) = (&a[..], &b[..]) {
        return vec![Node::Const(super::eval::apply_scalar(f, *x, *y))];
    }
    let join = |a: Vec<Node>, b: Vec<Node>, f: Func| -> Vec<Node> {
        let mut out = a;
        out.extend(b);
        out.push(Node::Func(f));
        out
    };
    match f {
        Func::Add if is_const(&a, 0.0) => b,
        Func::Add | Func::Sub if is_const(&b, 0.0) => a,
        Func::Sub if is_const(&a, 0.0) => {
            let mut out = b;
            out.push(Node::Func(Func::Neg));
            out
        }
        Func::Sub if a == b => vec![Node::Const(0.0)],
        Func::Mul if is_const(&a, 1.0) => b,
        Func::Mul | Func::Div if is_const(&b, 1.0) => a,
        // a / 0 is a (4.5): never a literal division by zero, which sympy, LaTeX and C read
        // as infinite.
        Func::Div if is_const(&b, 0.0) => a,
        Func::Mul if is_const(&a, 0.0) || is_const(&b, 0.0) => vec![Node::Const(0.0)],
        // 0 / b is 0 also where b = 0 (4.5).
        Func::Div if is_const(&a, 0.0) => vec![Node::Const(0.0)],
        Func::Pow if is_const(&a, 1.0) || is_const(&b, 0.0) => vec![Node::Const(1.0)],
        // a * (1 / b) = a / b and (1 / b) * a = a / b where b != 0; where b = 0 both give a.
        Func::Mul
            if b.len() > 2
                && b[0] == Node::Const(1.0)
                && b.last() == Some(&Node::Func(Func::Div)) =>
        {
            join(a, b[1..b.len() - 1].to_vec(), Func::Div)
        }
        Func::Mul
            if a.len() > 2
                && a[0] == Node::Const(1.0)
                && a.last() == Some(&Node::Func(Func::Div)) =>
        {
            join(b, a[1..a.len() - 1].to_vec(), Func::Div)
        }
        // (X * k) * c = X * (k * c) with k a parameter, so that the merge step folds the
        // literal c (e.g. a unit factor of the scale-free search) into k.
        Func::Mul if let Some(m) = absorb(&a, &b).or_else(|| absorb(&b, &a)) => m,
        // |c|^Y = exp(Y ln|c|) (4.6), exact, with ln|c| moved next to a parameter factor of Y
        // so that the merge step folds it: c^(k x) becomes exp(k' x).
        Func::Pow
            if let [Node::Const(c)] = a[..]
                && c != 0.0
                && c.is_finite()
                && let Some(mut m) = absorb(&b, &[Node::Const(c.abs().ln())]) =>
        {
            m.push(Node::Func(Func::Exp));
            m
        }
        // |X|^Y * |X|^Y = |X|^(2 Y) (4.6), exact.
        Func::Mul if a == b && a.last() == Some(&Node::Func(Func::Pow)) => {
            let ([ia, ib], _) = children(&a, a.len() - 1);
            let (base, exponent) = (a[..=ia].to_vec(), a[ia + 1..=ib].to_vec());
            join(
                base,
                join(exponent, vec![Node::Const(2.0)], Func::Mul),
                Func::Pow,
            )
        }
        // k + (x + c) = (k + c) + x, and likewise for *, so that the merge step folds c into k.
        Func::Add | Func::Mul
            if let Some((k, x, c)) = regroup(&a, &b, f).or_else(|| regroup(&b, &a, f)) =>
        {
            join(join(k, c, f), x, f)
        }
        _ => join(a, b, f),
    }
}

/// `m * c` with the constant `c` moved next to a parameter factor of `m`: m = k gives `k * c`,
/// a product, quotient (numerator: (x / y) c = (x c) / y, also where y = 0 (4.5)) or negation
/// passes it down. `None` if `c` is not a constant, `m` has no variable or no such parameter.
fn absorb(m: &[Node], c: &[Node]) -> Option<Vec<Node>> {
    // Without a variable, the merge step folds the whole subtree into one parameter anyway.
    if !matches!(c, [Node::Const(_)]) || !m.iter().any(|n| matches!(n, Node::Var(_))) {
        return None;
    }
    fn down(m: &[Node], c: Node) -> Option<Vec<Node>> {
        match m.last()? {
            Node::Param(_) if m.len() == 1 => Some(vec![m[0], c, Node::Func(Func::Mul)]),
            Node::Func(f @ (Func::Mul | Func::Div)) => {
                let ([ia, ib], _) = children(m, m.len() - 1);
                let (x, y) = (&m[..=ia], &m[ia + 1..=ib]);
                let try_y = if *f == Func::Mul { down(y, c) } else { None };
                if let Some(y2) = try_y {
                    let mut out = x.to_vec();
                    out.extend(y2);
                    out.push(Node::Func(*f));
                    return Some(out);
                }
                let x2 = down(x, c)?;
                let mut out = x2;
                out.extend_from_slice(y);
                out.push(Node::Func(*f));
                Some(out)
            }
            Node::Func(Func::Neg) => {
                let mut out = down(&m[..m.len() - 1], c)?;
                out.push(Node::Func(Func::Neg));
                Some(out)
            }
            _ => None,
        }
    }
    down(m, c[0])
}

/// For `p` a lone parameter and `q` = `x f c` or `c f x` with `c` a constant: (p, x, c).
fn regroup(p: &[Node], q: &[Node], f: Func) -> Option<(Vec<Node>, Vec<Node>, Vec<Node>)> {
    if !matches!(p, [Node::Param(_)]) || q.last() != Some(&Node::Func(f)) {
        return None;
    }
    let ([ia, ib], _) = children(q, q.len() - 1);
    let (x, y) = (&q[..=ia], &q[ia + 1..=ib]);
    match (x, y) {
        (_, [Node::Const(_)]) => Some((p.to_vec(), x.to_vec(), y.to_vec())),
        ([Node::Const(_)], _) => Some((p.to_vec(), y.to_vec(), x.to_vec())),
        _ => None,
    }
}

/// Constant folding and identities to a fixed point.
pub fn fold(e: &Expr) -> Expr {
    let mut cur = e.clone();
    for _ in 0..16 {
        let next = Expr::new(fold_identities(&cur.nodes, cur.len() - 1));
        if next == cur {
            break;
        }
        cur = next;
    }
    cur
}

/// Maximal subtrees without variables that hold a parameter used nowhere else become that one
/// parameter, valued per dataset (exact: the values are the subtree's values).
pub fn merge_parameter_subtrees(e: &Expr, params: &[Vec<f64>]) -> (Expr, Vec<Vec<f64>>) {
    let n = e.len();
    let mut var_free = vec![false; n];
    let mut has_param = vec![false; n];
    for i in 0..n {
        let ([a, b], arity) = children(&e.nodes, i);
        (var_free[i], has_param[i]) = match (e.nodes[i], arity) {
            (Node::Var(_), _) => (false, false),
            (Node::Param(_), _) => (true, true),
            (Node::Const(_), _) => (true, false),
            (_, 1) => (var_free[a], has_param[a]),
            _ => (var_free[a] && var_free[b], has_param[a] || has_param[b]),
        };
    }
    let mut count = [0usize; 256];
    for node in &e.nodes {
        if let Node::Param(p) = node {
            count[*p as usize] += 1;
        }
    }
    let mut params = params.to_vec();
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    // Walk the subtrees in postfix order; a maximal mergeable subtree is emitted as one node.
    let mut parent_var_free = vec![false; n];
    for (j, &free) in var_free.iter().enumerate() {
        let ([a, b], arity) = children(&e.nodes, j);
        for c in [a, b].into_iter().take(arity) {
            parent_var_free[c] = free;
        }
    }
    while i < n {
        // Is there a maximal subtree starting at i?
        let mut end = None;
        for j in i..n {
            if e.subtree_start(j) == i
                && var_free[j]
                && has_param[j]
                && !parent_var_free[j]
                && e.nodes[j].arity() > 0
            {
                end = Some(j);
            }
        }
        if let Some(j) = end {
            let sub = &e.nodes[i..=j];
            let mut inside = [0usize; 256];
            for node in sub {
                if let Node::Param(p) = node {
                    inside[*p as usize] += 1;
                }
            }
            let own = (0..256).find(|&p| inside[p] > 0 && inside[p] == count[p]);
            if let Some(p) = own {
                for ps in params.iter_mut() {
                    ps[p] = eval_scalar(sub, ps);
                }
                out.push(Node::Param(p as u8));
                i = j + 1;
                continue;
            }
        }
        out.push(e.nodes[i]);
        i += 1;
    }
    (Expr::new(out), params)
}

/// Renumbers the parameters used to k1, k2, ... in order of first appearance.
pub fn compact_parameters(e: &Expr, params: &[Vec<f64>]) -> (Expr, Vec<Vec<f64>>) {
    let mut map = [u8::MAX; 256];
    let mut next = 0u8;
    let mut nodes = e.nodes.clone();
    for node in nodes.iter_mut() {
        if let Node::Param(p) = node {
            if map[*p as usize] == u8::MAX {
                map[*p as usize] = next;
                next += 1;
            }
            *p = map[*p as usize];
        }
    }
    let width = params.first().map_or(0, Vec::len);
    let new = params
        .iter()
        .map(|ps| {
            let mut v = vec![0.0; width];
            for (old, &to) in map.iter().enumerate().take(ps.len()) {
                if to != u8::MAX {
                    v[to as usize] = ps[old];
                }
            }
            v
        })
        .collect();
    (Expr::new(nodes), new)
}

/// `|S|^c` for c in {1, -1, 2, 0.5} written as S, 1/S, S*S, sqrt(S) where S > 0 on every row.
fn strength_reduce(ev: &mut Evaluator, e: &Expr, params: &[Vec<f64>], data: &[Data]) -> Expr {
    for i in 0..e.len() {
        let Node::Func(Func::Pow) = e.nodes[i] else {
            continue;
        };
        let ([ia, ib], _) = children(&e.nodes, i);
        let Node::Const(c) = e.nodes[ib] else {
            continue;
        };
        if ![1.0, -1.0, 2.0, 0.5].contains(&c) {
            continue;
        }
        let base = e.subtree(ia);
        let mut vals = Vec::new();
        let positive = data.iter().zip(params).all(|(d, p)| {
            ev.predict(&base, d, p, &mut vals);
            vals.iter().all(|v| *v > 0.0 && v.is_finite())
        });
        if !positive {
            continue;
        }
        let mut by = base.nodes.clone();
        match c {
            1.0 => {}
            -1.0 => {
                by.insert(0, Node::Const(1.0));
                by.push(Node::Func(Func::Div));
            }
            2.0 => by.push(Node::Func(Func::Square)),
            _ => by.push(Node::Func(Func::Sqrt)),
        }
        return strength_reduce(ev, &e.replace_subtree(i, &by), params, data);
    }
    e.clone()
}

/// The values a parameter-free subtree that reads an input takes on the rows, if it takes one
/// value on every row of every dataset (spread at most 1e-9 of max(|value|, 1)), e.g.
/// exp(-0.5 p_mf) = 0 with p_mf in Pa. `None` for any other subtree.
fn data_constant(
    ev: &mut Evaluator,
    sub: &Expr,
    params: &[Vec<f64>],
    data: &[Data],
) -> Option<f64> {
    let reads_input = sub.nodes.iter().any(|n| matches!(n, Node::Var(_)));
    let has_param = sub.nodes.iter().any(|n| matches!(n, Node::Param(_)));
    if !reads_input || has_param {
        return None;
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut vals = Vec::new();
    for (d, p) in data.iter().zip(params) {
        ev.predict(sub, d, p, &mut vals);
        for &v in &vals {
            if !v.is_finite() {
                return None;
            }
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let c = 0.5 * (lo + hi);
    (lo <= hi && hi - lo <= 1e-9 * c.abs().max(1.0)).then_some(c)
}

/// The exact rewrites together: merge, fold, strength reduction, compact.
pub(super) fn tidy(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    data: &[Data],
) -> (Expr, Vec<Vec<f64>>) {
    let (e, p) = merge_parameter_subtrees(e, params);
    let e = fold(&e);
    let e = fold(&strength_reduce(ev, &e, &p, data));
    let (e, p) = merge_parameter_subtrees(&e, &p);
    compact_parameters(&e, &p)
}

/// Simplifies `e` fitted on `train` (fitness = sum of MSEs, 5.5). A parameter is replaced by
/// 0, 1, -1 or its common integer value if, after refitting the others (LM), the fitness
/// stays within `tolerance` (relative, plus 1e-12 of the target variance). The result is never
/// less accurate than that bound; if nothing holds, the tidied original is returned. `stop`
/// is polled between refits (cancel): the best so far is returned once it says so.
pub fn simplify(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    train: &[Data],
    tolerance: f64,
    stop: &dyn Fn() -> bool,
) -> Simplified {
    let ls = LocalSearch {
        method: Method::LevenbergMarquardt,
        iterations: REFIT_ITERATIONS,
    };
    let scale: f64 = train.iter().map(Data::y_variance).sum::<f64>() * 1e-12;
    let (expr, mut p) = tidy(ev, e, params, train);
    let mut effort = Effort::default();
    let mut fitness = fit_all(ev, &expr, train, &mut p, ls, &mut effort);
    let original = super::local_search::fitness(ev, e, train, params);
    let mut best = Simplified {
        expr,
        params: p,
        fitness,
    };
    if best.fitness > original {
        // Tidying is exact; a refit can only land elsewhere. Keep the original values then.
        let (expr, p) = tidy(ev, e, params, train);
        best = Simplified {
            fitness: super::local_search::fitness(ev, &expr, train, &p),
            expr,
            params: p,
        };
    }
    let bound = |f: f64| f * (1.0 + tolerance) + scale;
    let limit = bound(best.fitness.min(original));
    // Subtrees that are one number on the data become that number (largest first: in postfix
    // an ancestor comes after its descendants), kept if the refitted fitness holds.
    let mut i = best.expr.len();
    while i > 0 && !stop() {
        i -= 1;
        let sub = best.expr.subtree(i);
        let Some(c) = data_constant(ev, &sub, &best.params, train) else {
            continue;
        };
        let (cand, mut cp) = tidy(
            ev,
            &best.expr.replace_subtree(i, &[Node::Const(c)]),
            &best.params,
            train,
        );
        fitness = fit_all(ev, &cand, train, &mut cp, ls, &mut effort);
        if fitness <= limit {
            best = Simplified {
                expr: cand,
                params: cp,
                fitness,
            };
            i = best.expr.len();
        }
    }
    'outer: loop {
        for k in best.expr.params_used() {
            let values: Vec<f64> = best.params.iter().map(|ps| ps[k as usize]).collect();
            let mut candidates = vec![0.0, 1.0, -1.0];
            let r = values[0].round();
            if r != 0.0
                && values
                    .iter()
                    .all(|v| (v - r).abs() <= 1e-6 * r.abs().max(1.0))
                && !candidates.contains(&r)
            {
                candidates.push(r);
            }
            for c in candidates {
                if stop() {
                    break 'outer;
                }
                let nodes: Vec<Node> = best
                    .expr
                    .nodes
                    .iter()
                    .map(|&n| {
                        if n == Node::Param(k) {
                            Node::Const(c)
                        } else {
                            n
                        }
                    })
                    .collect();
                let (cand, mut cp) = tidy(ev, &Expr::new(nodes), &best.params, train);
                fitness = fit_all(ev, &cand, train, &mut cp, ls, &mut effort);
                if fitness <= limit {
                    best = Simplified {
                        expr: cand,
                        params: cp,
                        fitness,
                    };
                    continue 'outer;
                }
            }
        }
        break;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sr::format::{parse, text};

    fn names() -> Vec<String> {
        vec!["x1".into(), "x2".into(), "x3".into()]
    }

    fn data(f: impl Fn(f64, f64, f64) -> f64) -> Data {
        let mut r = crate::rng::Rng::new(8);
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|_| (0..100).map(|_| r.range(0.5, 2.0)).collect())
            .collect();
        let y: Vec<f64> = (0..100)
            .map(|i| f(cols[0][i], cols[1][i], cols[2][i]))
            .collect();
        let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
        Data::new(&refs, &y)
    }

    #[test]
    fn folding_and_identities() {
        let n = names();
        let e = parse(
            "(x1 * 1 + 0) * (2 * 3) + x2 ^ 0 - (x3 - x3) + -(-x2) * (1 / x3)",
            &n,
            8,
        )
        .unwrap();
        assert_eq!(text(&fold(&e), &n), "x1 * 6 + 1 + x2 / x3");
    }

    /// |c|^(k x) = exp(k ln|c| x) (4.6): the literal base folds into the weight, exactly.
    #[test]
    fn a_literal_base_to_a_weighted_power_becomes_an_exponential() {
        let n = names();
        let d = data(|a, b, _| b * (-a).exp());
        let e = parse("0.437 ^ (k1 * x1) * x2", &n, 8).unwrap();
        let k = 1.0 / 0.437f64.ln().abs();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![k]],
            std::slice::from_ref(&d),
            1e-6,
            &|| false,
        );
        assert_eq!(text(&s.expr, &n), "exp((-1) * x1) * x2", "k' = -1 snaps");
        assert!(s.fitness < 1e-20, "{}", s.fitness);
        // the sign of the base does not matter (4.6); without a weight nothing changes
        let e = fold(&parse("(-2) ^ (x1 * k1)", &n, 8).unwrap());
        assert_eq!(text(&e, &n), "exp(x1 * (k1 * 0.6931471805599453))");
        let e = fold(&parse("2 ^ x1", &n, 8).unwrap());
        assert_eq!(text(&e, &n), "2^x1");
    }

    /// A division by what folds to zero is its numerator (4.5), never a literal `/ 0`.
    #[test]
    fn a_division_by_zero_folds_to_the_numerator() {
        let n = names();
        for (f, want) in [
            ("x1 * x2 / (x3 - x3)", "x1 * x2"),
            ("(x1 + k1) / (k2 * 0) * x3", "(x1 + k1) * x3"),
            ("x1 / -0 + 2 / 0", "x1 + 2"),
            ("x2 / (x1 * (x3 - x3) + 0 * k1)", "x2"),
        ] {
            let e = fold(&parse(f, &n, 8).unwrap());
            assert_eq!(text(&e, &n), want, "{f}");
            assert!(!crate::sr::format::sympy(&e, &n).contains("Piecewise"));
        }
        // Through simplify: a parameter snapped to 0 in a denominator leaves no `/ 0`.
        let d = data(|a, b, _| 2.0 * a * b);
        let e = parse("k1 * x1 * x2 / (k2 * x3)", &n, 8).unwrap();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![2.0, 0.0]],
            std::slice::from_ref(&d),
            1e-6,
            &|| false,
        );
        let t = text(&s.expr, &n);
        assert!(!t.contains('/'), "{t}");
        assert!(s.fitness < 1e-20, "{t} {}", s.fitness);
    }

    #[test]
    fn parameter_subtrees_merge_and_useless_parameters_go() {
        let n = names();
        let d = data(|a, b, c| 2.5 * a * b / c);
        // k1 * k2 merges into one parameter; x1 ^ k3 with k3 = 1 becomes x1; k4 * 0 + ... goes.
        let e = parse("k1 * k2 * x1 ^ k3 * x2 / x3 + k4 * x1 * 0.000001", &n, 8).unwrap();
        let params = vec![vec![0.5, 5.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]];
        let mut ev = Evaluator::new();
        let s = simplify(
            &mut ev,
            &e,
            &params,
            std::slice::from_ref(&d),
            1e-6,
            &|| false,
        );
        assert_eq!(text(&s.expr, &n), "k1 * x1 * x2 / x3");
        assert!((s.params[0][0] - 2.5).abs() < 1e-9, "{:?}", s.params);
        assert!(s.fitness < 1e-20);
    }

    #[test]
    fn a_subtree_that_is_one_number_on_the_data_folds() {
        // exp(-1e6 x2) is 0 on every row (x2 >= 0.5): found as exp(p_mf * -0.5) with p_mf in Pa.
        let n = names();
        let d = data(|a, _, _| 2.5 * a);
        let e = parse("k1 * x1 + exp(x2 * -1000000) * x3", &n, 8).unwrap();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![2.5; 8]],
            std::slice::from_ref(&d),
            1e-6,
            &|| false,
        );
        assert_eq!(text(&s.expr, &n), "k1 * x1");
        assert!((s.params[0][0] - 2.5).abs() < 1e-9 && s.fitness < 1e-20);
        // A subtree that varies stays.
        let e = parse("k1 * x1 + exp(x2 * -1) * 0.000001", &n, 8).unwrap();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![2.5; 8]],
            std::slice::from_ref(&d),
            1e-12,
            &|| false,
        );
        assert!(text(&s.expr, &n).contains("x2"), "{}", text(&s.expr, &n));
    }

    #[test]
    fn constants_next_to_a_parameter_fold_into_it() {
        let n = names();
        let d = data(|a, b, _| (a - 1.5) * 2.0 * b);
        let e = parse("(k1 + (x1 + 2.5)) * (k2 * (3 * x2))", &n, 8).unwrap();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![-4.0, 2.0 / 3.0]],
            std::slice::from_ref(&d),
            1e-6,
            &|| false,
        );
        // k2 * 3 merged into one parameter, whose value 2 is then a plain integer.
        assert_eq!(text(&s.expr, &n), "(k1 + x1) * (2 * x2)");
        assert!((s.params[0][0] + 1.5).abs() < 1e-9, "{:?}", s.params);
    }

    #[test]
    fn unit_factors_and_repeated_powers_fold_into_parameters() {
        let n = names();
        let d = data(|a, b, _| 3.0 * a * b.powf(1.4));
        // What the scale-free search writes back: x1 / 1000 next to k1, the target times 1000.
        let e = parse("x1 * 0.001 * k1 * (x2 ^ k2 * x2 ^ k2) * 1000", &n, 8).unwrap();
        let params = vec![vec![3.0, 0.7]];
        let mut ev = Evaluator::new();
        let (f, p) = tidy(&mut ev, &e, &params, std::slice::from_ref(&d));
        assert_eq!(text(&f, &n), "k1 * x1 * x2^k2");
        assert!(
            (p[0][0] - 3.0).abs() < 1e-12 && (p[0][1] - 1.4).abs() < 1e-12,
            "{p:?}"
        );
        let (mut before, mut after) = (vec![], vec![]);
        ev.predict(&e, &d, &params[0], &mut before);
        ev.predict(&f, &d, &p[0], &mut after);
        for (a, b) in before.iter().zip(&after) {
            assert!((a - b).abs() <= 1e-12 * a.abs(), "{a} {b}");
        }
    }

    #[test]
    fn a_parameter_that_matters_stays() {
        let n = names();
        let d = data(|a, b, _| a.powf(0.7) * b);
        let e = parse("x1 ^ k1 * x2", &n, 8).unwrap();
        let s = simplify(
            &mut Evaluator::new(),
            &e,
            &[vec![0.7; 8]],
            std::slice::from_ref(&d),
            1e-3,
            &|| false,
        );
        assert_eq!(text(&s.expr, &n), "x1^k1 * x2");
        assert!((s.params[0][0] - 0.7).abs() < 1e-9);
    }
}
