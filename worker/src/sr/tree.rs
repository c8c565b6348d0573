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
    /// Probability that a variable leaf of a new random tree is a weighted variable
    /// (`k * x` with a parameter of its own while one is free).
    pub weighted: f64,
}

/// Probability that a terminal is an input variable / a parameter (the rest are constants).
/// With no parameters allowed the parameter share goes to the variables.
const P_VAR: f64 = 0.55;
const P_PARAM: f64 = 0.3;

impl Grammar {
    pub fn new(functions: &[Func], vars: usize, params: usize) -> Self {
        Grammar {
            unary: functions
                .iter()
                .copied()
                .filter(|f| f.arity() == 1)
                .collect(),
            binary: functions
                .iter()
                .copied()
                .filter(|f| f.arity() == 2)
                .collect(),
            vars,
            params,
            weighted: 0.0,
        }
    }

    /// The grammar with a share `p` of weighted variable leaves in new trees.
    pub fn with_weighted_variables(self, p: f64) -> Self {
        Grammar {
            weighted: p,
            ..self
        }
    }

    pub fn terminal(&self, rng: &mut Rng) -> Node {
        let u = rng.uniform();
        let p_var = if self.params == 0 {
            P_VAR + P_PARAM
        } else {
            P_VAR
        };
        if u < p_var && self.vars > 0 {
            Node::Var(rng.below(self.vars) as u16)
        } else if u < P_VAR + P_PARAM && self.params > 0 {
            Node::Param(rng.below(self.params) as u8)
        } else {
            Node::Const(rng.range(-1.0, 1.0))
        }
    }

    /// The lowest parameter index not used in `nodes`, or a random one when all are.
    fn free_param(&self, rng: &mut Rng, nodes: &[Node], taken: u64) -> u8 {
        let used = taken | param_mask(nodes);
        let free = (!used).trailing_zeros() as usize;
        if free < self.params {
            free as u8
        } else {
            rng.below(self.params) as u8
        }
    }

    fn function(&self, rng: &mut Rng) -> Func {
        let n = self.unary.len() + self.binary.len();
        let i = rng.below(n);
        if i < self.unary.len() {
            self.unary[i]
        } else {
            self.binary[i - self.unary.len()]
        }
    }

    /// Appends a random tree of depth <= `depth` in postfix order: `full` puts functions on
    /// every level above the last, otherwise (grow) each node is a function or a terminal. A
    /// weighted variable (`k * x`, three nodes, see [`Grammar::weighted`]) is one leaf; its k
    /// is the lowest parameter not in `taken` or the tree so far, while there is one.
    fn build(&self, rng: &mut Rng, depth: usize, full: bool, taken: u64, out: &mut Vec<Node>) {
        let n_funcs = self.unary.len() + self.binary.len();
        let n_terms = 3; // variables, constants, parameters as terminal kinds
        let leaf = depth <= 1 || n_funcs == 0 || (!full && rng.below(n_funcs + n_terms) >= n_funcs);
        if leaf {
            let t = self.terminal(rng);
            if matches!(t, Node::Var(_))
                && self.params > 0
                && self.weighted > 0.0
                && rng.uniform() < self.weighted
            {
                out.push(Node::Param(self.free_param(rng, out, taken)));
                out.push(t);
                out.push(Node::Func(Func::Mul));
            } else {
                out.push(t);
            }
            return;
        }
        let f = self.function(rng);
        for _ in 0..f.arity() {
            self.build(rng, depth - 1, full, taken, out);
        }
        out.push(Node::Func(f));
    }

    /// A random tree of depth <= `max_depth` and at most `max_nodes` nodes (ramped
    /// half-and-half: depth uniform in 2..=max_depth, grow or full at random; too large
    /// trees are redrawn).
    pub fn random_tree(&self, rng: &mut Rng, max_depth: usize, max_nodes: usize) -> Expr {
        self.random_subtree(rng, max_depth, max_nodes, 0)
    }

    /// [`Grammar::random_tree`] for a tree that will sit beside the parameters in `taken` (a
    /// bit per index): its weighted variables take other parameters while there are any.
    fn random_subtree(
        &self,
        rng: &mut Rng,
        max_depth: usize,
        max_nodes: usize,
        taken: u64,
    ) -> Expr {
        let mut out = Vec::with_capacity(max_nodes);
        for attempt in 0..64 {
            out.clear();
            let top = max_depth.max(1);
            let depth = if top <= 2 {
                top
            } else {
                2 + rng.below(top - 1)
            };
            let full = attempt < 32 && rng.uniform() < 0.5;
            self.build(rng, depth, full, taken, &mut out);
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
            e.nodes
                .iter()
                .enumerate()
                .filter(|(_, n)| n.arity() > 0)
                .nth(k)
                .map_or(0, |(i, _)| i)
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
                    let same = if f.arity() == 1 {
                        &self.unary
                    } else {
                        &self.binary
                    };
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
    pub fn tree_mutation(
        &self,
        e: &Expr,
        rng: &mut Rng,
        max_depth: usize,
        max_nodes: usize,
    ) -> Expr {
        let at = rng.below(e.len());
        let new = self.random_subtree(rng, max_depth, max_nodes, param_mask(&e.nodes));
        e.replace_subtree(at, &new.nodes)
    }
}

/// The parameter indices in `nodes`, a bit per index.
fn param_mask(nodes: &[Node]) -> u64 {
    nodes.iter().fold(0, |m, n| match n {
        Node::Param(p) => m | 1 << p,
        _ => m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sr::expr::is_well_formed;

    /// With every variable leaf weighted, each variable of a new tree sits in `k * x`, and the
    /// k are distinct while the parameters last (also beside the host's in tree mutation).
    #[test]
    fn weighted_variable_leaves_take_parameters_of_their_own() {
        let g =
            Grammar::new(&[Func::Add, Func::Mul, Func::Exp], 3, 16).with_weighted_variables(1.0);
        let mut rng = Rng::new(7);
        let mut weighted = 0;
        for _ in 0..500 {
            let e = g.random_tree(&mut rng, 4, 40);
            let mut ks = Vec::new();
            for (i, n) in e.nodes.iter().enumerate() {
                if let Node::Var(_) = n {
                    assert!(
                        matches!(e.nodes[i - 1], Node::Param(_))
                            && e.nodes[i + 1] == Node::Func(Func::Mul),
                        "{:?}",
                        e.nodes
                    );
                    let Node::Param(k) = e.nodes[i - 1] else {
                        unreachable!()
                    };
                    ks.push(k);
                    weighted += 1;
                }
            }
            let n = ks.len();
            ks.sort_unstable();
            ks.dedup();
            assert_eq!(ks.len(), n, "{:?}", e.nodes);
            let host = Expr::new(vec![Node::Param(0), Node::Var(0), Node::Func(Func::Mul)]);
            let m = g.tree_mutation(&host, &mut rng, 3, 40);
            for i in 1..m.len().saturating_sub(1) {
                let host_leaf = i == 1 && m.nodes[..3] == host.nodes[..];
                if let (Node::Param(k), Node::Var(_), Node::Func(Func::Mul)) =
                    (m.nodes[i - 1], m.nodes[i], m.nodes[i + 1])
                {
                    assert!(host_leaf || k != 0, "{:?}", m.nodes);
                }
            }
        }
        assert!(weighted > 500, "{weighted}");
        // without weights, no draw is spent: the same trees as a grammar that never had them
        let plain = Grammar::new(&[Func::Add, Func::Mul, Func::Exp], 3, 16);
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        for _ in 0..50 {
            assert_eq!(
                plain.random_tree(&mut a, 5, 25),
                plain
                    .clone()
                    .with_weighted_variables(0.0)
                    .random_tree(&mut b, 5, 25)
            );
        }
    }

    #[test]
    fn random_trees_and_operators_keep_trees_well_formed_and_bounded() {
        let g = Grammar::new(
            &[
                Func::Add,
                Func::Mul,
                Func::Div,
                Func::Exp,
                Func::Pow,
                Func::Sqrt,
            ],
            3,
            8,
        );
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
            for c in [
                g.crossover(&a, &b, &mut rng),
                g.point_mutation(&a, &mut rng),
                g.tree_mutation(&a, &mut rng, 6, 25),
            ] {
                assert!(is_well_formed(&c.nodes));
            }
        }
        assert!(
            depths[2..=6].iter().all(|&d| d > 50),
            "ramped depths {depths:?}"
        );
        assert!(kinds.iter().all(|&k| k > 500), "{kinds:?}");
    }
}
