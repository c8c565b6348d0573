//! Expression trees as a flat postfix array of [`Node`]s (thesis 4.2, Fig. 4.3): no box per
//! node, children always precede their parent, the root is the last node.

/// Most parameters of a formula, k1..k16 (the LM normal equations are sized for it).
pub const MAX_PARAMS: usize = 16;

/// The functions a tree may use. Arity 2: add, sub, mul, div, pow; arity 1: the rest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Func {
    Add,
    Sub,
    Mul,
    /// Protected division (4.5): a / b, and a where b = 0.
    Div,
    /// Power (4.6): exp(b log|a|) = |a|^b.
    Pow,
    Exp,
    Neg,
    /// Protected logarithm: log|a|, and 0 where a = 0 (GPLab's `mylog` convention).
    Log,
    /// Protected square root: sqrt(|a|).
    Sqrt,
    Square,
}

impl Func {
    pub const ALL: [Func; 10] = [
        Func::Add,
        Func::Sub,
        Func::Mul,
        Func::Div,
        Func::Pow,
        Func::Exp,
        Func::Neg,
        Func::Log,
        Func::Sqrt,
        Func::Square,
    ];

    /// The name used in `params.functions`.
    pub fn name(self) -> &'static str {
        match self {
            Func::Add => "add",
            Func::Sub => "sub",
            Func::Mul => "mul",
            Func::Div => "div",
            Func::Pow => "pow",
            Func::Exp => "exp",
            Func::Neg => "neg",
            Func::Log => "log",
            Func::Sqrt => "sqrt",
            Func::Square => "square",
        }
    }

    pub fn parse(name: &str) -> Option<Func> {
        Func::ALL.iter().copied().find(|f| f.name() == name)
    }

    pub fn arity(self) -> usize {
        match self {
            Func::Add | Func::Sub | Func::Mul | Func::Div | Func::Pow => 2,
            Func::Exp | Func::Neg | Func::Log | Func::Sqrt | Func::Square => 1,
        }
    }
}

/// One node of a postfix tree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Node {
    /// Input variable (column index into the inputs).
    Var(u16),
    /// A fixed number (a constant or a random number drawn at creation).
    Const(f64),
    /// A free parameter k_{i+1}, calibrated per dataset by the local search.
    Param(u8),
    Func(Func),
}

impl Node {
    pub fn arity(self) -> usize {
        match self {
            Node::Func(f) => f.arity(),
            _ => 0,
        }
    }
}

/// A tree in postfix order. Invariant: well formed (every function has its operands before it,
/// exactly one value remains at the end).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Expr {
    pub nodes: Vec<Node>,
}

impl Expr {
    /// Wraps a postfix node list; panics if it is not a single well-formed tree.
    pub fn new(nodes: Vec<Node>) -> Self {
        assert!(is_well_formed(&nodes), "malformed postfix tree");
        Expr { nodes }
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The formula's size as the search bounds and ranks it: its nodes, with a weighted
    /// variable, a parameter times a variable (`k1 * x`, either order), counted as one node,
    /// as Operon's length counts its weighted leaves. So a size bound buys the same
    /// expressiveness in calib's explicit k1..k8 as in a search with weighted variables.
    pub fn complexity(&self) -> usize {
        complexity(&self.nodes)
    }

    /// Start index of the subtree whose root is node `end` (inclusive range `start..=end`).
    pub fn subtree_start(&self, end: usize) -> usize {
        subtree_start(&self.nodes, end)
    }

    /// Depth of the tree (a single terminal has depth 1).
    pub fn depth(&self) -> usize {
        let mut stack: Vec<usize> = Vec::with_capacity(self.nodes.len());
        for n in &self.nodes {
            let a = n.arity();
            let d = (0..a).map(|_| stack.pop().unwrap_or(0)).max().unwrap_or(0) + 1;
            stack.push(d);
        }
        stack.pop().unwrap_or(0)
    }

    /// The subtree rooted at node `end` as its own expression.
    pub fn subtree(&self, end: usize) -> Expr {
        Expr {
            nodes: self.nodes[self.subtree_start(end)..=end].to_vec(),
        }
    }

    /// A copy with the subtree rooted at `end` replaced by `by`.
    pub fn replace_subtree(&self, end: usize, by: &[Node]) -> Expr {
        let start = self.subtree_start(end);
        let mut nodes = Vec::with_capacity(self.nodes.len() - (end + 1 - start) + by.len());
        nodes.extend_from_slice(&self.nodes[..start]);
        nodes.extend_from_slice(by);
        nodes.extend_from_slice(&self.nodes[end + 1..]);
        Expr { nodes }
    }

    /// Distinct parameter indices used, ascending.
    pub fn params_used(&self) -> Vec<u8> {
        let mut v: Vec<u8> = self
            .nodes
            .iter()
            .filter_map(|n| {
                if let Node::Param(p) = n {
                    Some(*p)
                } else {
                    None
                }
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Distinct input variables used, ascending.
    pub fn vars_used(&self) -> Vec<u16> {
        let mut v: Vec<u16> = self
            .nodes
            .iter()
            .filter_map(|n| if let Node::Var(i) = n { Some(*i) } else { None })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Children (node indices) of node `i`: `[first, second]` for binary, `[only]` for unary.
    pub fn children(&self, i: usize) -> ([usize; 2], usize) {
        children(&self.nodes, i)
    }
}

/// Start of the subtree ending at `end` in a postfix list.
pub fn subtree_start(nodes: &[Node], end: usize) -> usize {
    let mut need = 1usize;
    let mut i = end + 1;
    while need > 0 {
        i -= 1;
        need = need - 1 + nodes[i].arity();
    }
    i
}

/// Children of node `i` in a postfix list and how many there are.
pub fn children(nodes: &[Node], i: usize) -> ([usize; 2], usize) {
    match nodes[i].arity() {
        0 => ([0, 0], 0),
        1 => ([i - 1, 0], 1),
        _ => {
            let second = i - 1;
            let first = subtree_start(nodes, second) - 1;
            ([first, second], 2)
        }
    }
}

/// [`Expr::complexity`] of a postfix node list.
pub fn complexity(nodes: &[Node]) -> usize {
    let weighted = nodes
        .windows(3)
        .filter(|w| {
            matches!(
                w,
                [Node::Param(_), Node::Var(_), Node::Func(Func::Mul)]
                    | [Node::Var(_), Node::Param(_), Node::Func(Func::Mul)]
            )
        })
        .count();
    nodes.len() - 2 * weighted
}

/// True if `nodes` is exactly one postfix tree.
pub fn is_well_formed(nodes: &[Node]) -> bool {
    let mut depth = 0usize;
    for n in nodes {
        let a = n.arity();
        if depth < a {
            return false;
        }
        depth = depth - a + 1;
    }
    depth == 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_weighted_variable_counts_as_one_node() {
        use Node::*;
        let mul = Func(super::Func::Mul);
        let add = Func(super::Func::Add);
        // k1 * x1 + x2 * k2: 7 nodes, two weighted variables
        let e = Expr::new(vec![Param(0), Var(0), mul, Var(1), Param(1), mul, add]);
        assert_eq!((e.len(), e.complexity()), (7, 3));
        // (k1 * x1) * x2: the outer product is not a weighted variable
        let e = Expr::new(vec![Param(0), Var(0), mul, Var(1), mul]);
        assert_eq!(e.complexity(), 3);
        // k1 * k2, x1 * x2, k1 + x1, 2 * x1: no weighted variable
        for pair in [[Param(0), Param(1)], [Var(0), Var(1)], [Const(2.0), Var(0)]] {
            assert_eq!(Expr::new(vec![pair[0], pair[1], mul]).complexity(), 3);
        }
        assert_eq!(Expr::new(vec![Param(0), Var(0), add]).complexity(), 3);
    }

    fn sample() -> Expr {
        // (x0 + k0) * exp(x1)
        Expr::new(vec![
            Node::Var(0),
            Node::Param(0),
            Node::Func(Func::Add),
            Node::Var(1),
            Node::Func(Func::Exp),
            Node::Func(Func::Mul),
        ])
    }

    #[test]
    fn structure_queries() {
        let e = sample();
        assert_eq!(e.depth(), 3);
        assert_eq!(e.subtree_start(5), 0);
        assert_eq!(e.subtree_start(4), 3);
        assert_eq!(e.subtree_start(2), 0);
        assert_eq!(e.children(5), ([2, 4], 2));
        assert_eq!(e.children(4), ([3, 0], 1));
        assert_eq!(e.params_used(), vec![0]);
        assert_eq!(e.vars_used(), vec![0, 1]);
        let r = e.replace_subtree(2, &[Node::Const(2.0)]);
        assert!(is_well_formed(&r.nodes));
        assert_eq!(r.len(), 4);
        assert!(!is_well_formed(&[Node::Var(0), Node::Var(1)]));
        assert!(!is_well_formed(&[Node::Func(Func::Exp)]));
    }
}
