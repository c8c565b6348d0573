//! Random trees and the genetic operators of Table 4.2: subtree crossover, point mutation and
//! tree mutation (a subtree replaced by a new random tree up to the initial maximal level).

use super::expr::{Expr, Func, Node};
use crate::rng::Rng;

/// What trees are built from: the function set and the terminals (input variables, random
/// constants in [-1, 1], parameters k1..k_max).
#[derive(Debug, Clone, PartialEq)]
pub struct Grammar {
    pub unary: Vec<Func>,
    pub binary: Vec<Func>,
    pub vars: usize,
    pub params: usize,
}

/// Probability that a terminal is an input variable / a parameter (the rest are constants).
/// With no parameters allowed the parameter share goes to the variables.
const P_VAR: f64 = 0.55;
const P_PARAM: f64 = 0.3;

impl Grammar {
    pub fn new(functions: &[Func], vars: usize, params: usize) -> Self {
        Grammar {
            unary: functions.iter().copied().filter(|f| f.arity() == 1).collect(),
            binary: functions.iter().copied().filter(|f| f.arity() == 2).collect(),
            vars,
            params,
        }
    }

    pub fn terminal(&self, rng: &mut Rng) -> Node {
        let u = rng.uniform();
        let p_var = if self.params == 0 { P_VAR + P_PARAM } else { P_VAR };
        if u < p_var && self.vars > 0 {
            Node::Var(rng.below(self.vars) as u16)
        } else if u < P_VAR + P_PARAM && self.params > 0 {
            Node::Param(rng.below(self.params) as u8)
        } else {
            Node::Const(rng.range(-1.0, 1.0))
        }
    }

    fn function(&self, rng: &mut Rng) -> Func {
        let n = self.unary.len() + self.binary.len();
        let i = rng.below(n);
        if i < self.unary.len() { self.unary[i] } else { self.binary[i - self.unary.len()] }
    }

    /// Appends a random tree of depth <= `depth` in postfix order: `full` puts functions on
    /// every level above the last, otherwise (grow) each node is a function or a terminal.
    fn build(&self, rng: &mut Rng, depth: usize, full: bool, out: &mut Vec<Node>) {
        let n_funcs = self.unary.len() + self.binary.len();
        let n_terms = 3; // variables, constants, parameters as terminal kinds
        let leaf = depth <= 1 || n_funcs == 0 || (!full && rng.below(n_funcs + n_terms) >= n_funcs);
        if leaf {
            out.push(self.terminal(rng));
            return;
        }
        let f = self.function(rng);
        for _ in 0..f.arity() {
            self.build(rng, depth - 1, full, out);
        }
        out.push(Node::Func(f));
    }

    /// A random tree of depth <= `max_depth` and at most `max_nodes` nodes (ramped
    /// half-and-half: depth uniform in 2..=max_depth, grow or full at random; too large
    /// trees are redrawn).
    pub fn random_tree(&self, rng: &mut Rng, max_depth: usize, max_nodes: usize) -> Expr {
        let mut out = Vec::with_capacity(max_nodes);
        for attempt in 0..64 {
            out.clear();
            let top = max_depth.max(1);
            let depth = if top <= 2 { top } else { 2 + rng.below(top - 1) };
            let full = attempt < 32 && rng.uniform() < 0.5;
            self.build(rng, depth, full, &mut out);
            if out.len() <= max_nodes {
                return Expr::new(out);
            }
        }
        Expr::new(vec![self.terminal(rng)])
    }

    /// A node index, function nodes preferred 90 % of the time (Koza's crossover bias).
    fn pick_node(&self, e: &Expr, rng: &mut Rng) -> usize {
        let funcs = e.nodes.iter().filter(|n| n.arity() > 0).count();
        if funcs > 0 && rng.uniform() < 0.9 {
            let k = rng.below(funcs);
            e.nodes.iter().enumerate().filter(|(_, n)| n.arity() > 0).nth(k).map_or(0, |(i, _)| i)
        } else {
            rng.below(e.len())
        }
    }

    /// Subtree crossover: a random subtree of `a` replaced by a random subtree of `b`.
    pub fn crossover(&self, a: &Expr, b: &Expr, rng: &mut Rng) -> Expr {
        let at = self.pick_node(a, rng);
        let from = self.pick_node(b, rng);
        let start = b.subtree_start(from);
        a.replace_subtree(at, &b.nodes[start..=from])
    }

    /// Point mutation: every node mutated independently with probability 1/len (at least
    /// one): a function becomes another of the same arity, a terminal another terminal.
    pub fn point_mutation(&self, e: &Expr, rng: &mut Rng) -> Expr {
        let mut nodes = e.nodes.clone();
        let forced = rng.below(nodes.len());
        let p = 1.0 / nodes.len() as f64;
        for (i, n) in nodes.iter_mut().enumerate() {
            if i != forced && rng.uniform() >= p {
                continue;
            }
            *n = match *n {
                Node::Func(f) => {
                    let same = if f.arity() == 1 { &self.unary } else { &self.binary };
                    Node::Func(same[rng.below(same.len())])
                }
                Node::Const(c) if rng.uniform() < 0.5 => Node::Const(c + 0.1 * rng.normal()),
                _ => self.terminal(rng),
            };
        }
        Expr::new(nodes)
    }

    /// Tree mutation: a random subtree replaced by a new random tree up to the initial
    /// maximal level (Table 4.2).
    pub fn tree_mutation(&self, e: &Expr, rng: &mut Rng, max_depth: usize, max_nodes: usize) -> Expr {
        let at = rng.below(e.len());
        let new = self.random_tree(rng, max_depth, max_nodes);
        e.replace_subtree(at, &new.nodes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sr::expr::is_well_formed;

    #[test]
    fn random_trees_and_operators_keep_trees_well_formed_and_bounded() {
        let g = Grammar::new(&[Func::Add, Func::Mul, Func::Div, Func::Exp, Func::Pow, Func::Sqrt], 3, 8);
        let mut rng = Rng::new(5);
        let mut depths = [0usize; 8];
        let mut kinds = [0usize; 3];
        for _ in 0..2000 {
            let a = g.random_tree(&mut rng, 6, 25);
            let b = g.random_tree(&mut rng, 6, 25);
            assert!(a.len() <= 25 && a.depth() <= 6);
            depths[a.depth()] += 1;
            for n in &a.nodes {
                match n {
                    Node::Var(v) => assert!((*v as usize) < 3, "{v}"),
                    Node::Param(p) => assert!((*p as usize) < 8),
                    _ => {}
                }
                kinds[match n {
                    Node::Var(_) => 0,
                    Node::Param(_) => 1,
                    _ => 2,
                }] += 1;
            }
            for c in
                [g.crossover(&a, &b, &mut rng), g.point_mutation(&a, &mut rng), g.tree_mutation(&a, &mut rng, 6, 25)]
            {
                assert!(is_well_formed(&c.nodes));
            }
        }
        assert!(depths[2..=6].iter().all(|&d| d > 50), "ramped depths {depths:?}");
        assert!(kinds.iter().all(|&k| k > 500), "{kinds:?}");
    }
}
