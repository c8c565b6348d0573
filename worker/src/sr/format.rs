//! A tree as text (the service's own syntax, which [`parse`] reads back), LaTeX, and a string
//! sympy's `parse_expr` reads.
//!
//! Text syntax: `+ - * / ^`, unary `-`, `exp( )`, `log( )`, `sqrt( )`, `square( )`, numbers,
//! parameters `k1`..`k8`, column names (identifiers, or any name in backticks). `a / b` is the
//! protected division (4.5) and `a ^ b` the power (4.6) `exp(b log|a|) = |a|^b`; `log` and
//! `sqrt` act on `|a|` (log 0 = 0). The sympy form spells these out with `Abs`, except the
//! division's protection (b = 0 gives a), which sympy's `a/b` drops.

use super::expr::{Expr, Func, Node, children};

const P_ADD: u8 = 1;
const P_MUL: u8 = 2;
const P_NEG: u8 = 3;
const P_POW: u8 = 4;
const P_ATOM: u8 = 5;

/// Which notation to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Style {
    Text,
    Sympy,
    Latex,
}

fn is_identifier(s: &str) -> bool {
    let mut c = s.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|x| x.is_ascii_alphanumeric() || x == '_')
}

fn number(c: f64, style: Style) -> String {
    let a = c.abs();
    let s = if a != 0.0 && !(1e-4..1e15).contains(&a) {
        format!("{c:e}")
    } else {
        format!("{c}")
    };
    match style {
        Style::Latex => match s.split_once('e') {
            Some((m, e)) => format!("{m} \\cdot 10^{{{e}}}"),
            None => s,
        },
        _ => s,
    }
}

fn var_name(name: &str, style: Style) -> String {
    match style {
        Style::Text if is_identifier(name) && !is_reserved(name) => name.to_string(),
        Style::Text => format!("`{name}`"),
        Style::Sympy => {
            let mut s: String = name
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            if !s.starts_with(|c: char| c.is_ascii_alphabetic())
                || matches!(s.as_str(), "E" | "I" | "N" | "O" | "Q" | "S")
            {
                s = format!("v_{s}");
            }
            s
        }
        Style::Latex => format!(
            "\\mathrm{{{}}}",
            name.replace('\\', "\\backslash ").replace('_', "\\_")
        ),
    }
}

/// Names the text syntax reads as something else (functions, parameters).
fn is_reserved(name: &str) -> bool {
    matches!(name, "exp" | "log" | "sqrt" | "square") || param_index(name).is_some()
}

fn param_index(name: &str) -> Option<usize> {
    let n: usize = name.strip_prefix('k')?.parse().ok()?;
    (n >= 1 && name[1..] == n.to_string()).then_some(n)
}

fn render(nodes: &[Node], i: usize, names: &[String], style: Style) -> (String, u8) {
    let wrap = |(s, p): (String, u8), min: u8| -> String {
        if p < min {
            match style {
                Style::Latex => format!("\\left({s}\\right)"),
                _ => format!("({s})"),
            }
        } else {
            s
        }
    };
    let ([ia, ib], _) = children(nodes, i);
    match nodes[i] {
        Node::Var(v) => (var_name(&names[v as usize], style), P_ATOM),
        Node::Param(p) => (
            if style == Style::Latex {
                format!("k_{{{}}}", p + 1)
            } else {
                format!("k{}", p + 1)
            },
            P_ATOM,
        ),
        Node::Const(c) if c < 0.0 || (c == 0.0 && c.is_sign_negative()) => {
            (wrap((number(c, style), P_ADD), P_ATOM), P_ATOM)
        }
        Node::Const(c) => (number(c, style), P_ATOM),
        Node::Func(f) => {
            let a = render(nodes, ia, names, style);
            let b = || render(nodes, ib, names, style);
            let call = |name: &str, arg: (String, u8)| match style {
                Style::Latex => format!("\\{name}\\left({}\\right)", arg.0),
                _ => format!("{name}({})", arg.0),
            };
            let abs = |arg: (String, u8)| match style {
                Style::Latex => format!("\\left|{}\\right|", arg.0),
                _ => format!("Abs({})", arg.0),
            };
            match f {
                Func::Add => (
                    format!("{} + {}", wrap(a, P_ADD), wrap(b(), P_ADD + 1)),
                    P_ADD,
                ),
                Func::Sub => (
                    format!("{} - {}", wrap(a, P_ADD), wrap(b(), P_ADD + 1)),
                    P_ADD,
                ),
                Func::Mul => {
                    let op = if style == Style::Latex {
                        " \\cdot "
                    } else {
                        " * "
                    };
                    (
                        format!("{}{op}{}", wrap(a, P_MUL), wrap(b(), P_MUL + 1)),
                        P_MUL,
                    )
                }
                Func::Div if style == Style::Latex => {
                    (format!("\\frac{{{}}}{{{}}}", a.0, b().0), P_ATOM)
                }
                Func::Div => (
                    format!("{} / {}", wrap(a, P_MUL), wrap(b(), P_MUL + 1)),
                    P_MUL,
                ),
                // A negated number keeps its parentheses so that it reads back as a negation.
                Func::Neg if matches!(nodes[ia], Node::Const(_)) => (format!("-({})", a.0), P_NEG),
                Func::Neg => (format!("-{}", wrap(a, P_POW)), P_NEG),
                Func::Pow => {
                    let positive_base = matches!(nodes[ia], Node::Const(c) if c > 0.0);
                    let base = match style {
                        Style::Text => wrap(a, P_ATOM),
                        _ if positive_base => a.0,
                        _ => abs(a),
                    };
                    match style {
                        Style::Text => (format!("{base}^{}", wrap(b(), P_POW)), P_POW),
                        Style::Sympy => (format!("{base}**{}", wrap(b(), P_ATOM)), P_POW),
                        Style::Latex => (format!("{base}^{{{}}}", b().0), P_POW),
                    }
                }
                Func::Exp => (call("exp", a), P_ATOM),
                Func::Log if style == Style::Text => (call("log", a), P_ATOM),
                Func::Log => (call("log", (abs(a), P_ATOM)), P_ATOM),
                Func::Sqrt if style == Style::Text => (call("sqrt", a), P_ATOM),
                Func::Sqrt if style == Style::Latex => (format!("\\sqrt{{{}}}", abs(a)), P_ATOM),
                Func::Sqrt => (call("sqrt", (abs(a), P_ATOM)), P_ATOM),
                Func::Square if style == Style::Text => (call("square", a), P_ATOM),
                Func::Square if style == Style::Latex => {
                    (format!("{}^{{2}}", wrap(a, P_ATOM)), P_POW)
                }
                Func::Square => (format!("{}**2", wrap(a, P_ATOM)), P_POW),
            }
        }
    }
}

/// The formula in the service's text syntax (parsed back by [`parse`]).
pub fn text(e: &Expr, names: &[String]) -> String {
    render(&e.nodes, e.len() - 1, names, Style::Text).0
}

/// The formula for `sympy.parse_expr` (parameters as symbols k1..k8).
pub fn sympy(e: &Expr, names: &[String]) -> String {
    render(&e.nodes, e.len() - 1, names, Style::Sympy).0
}

/// The formula in LaTeX (math mode, parameters k_{1}..k_{8}).
pub fn latex(e: &Expr, names: &[String]) -> String {
    render(&e.nodes, e.len() - 1, names, Style::Latex).0
}

/// A formula the text parser refused: where (character offset) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at character {at}: {message}")]
pub struct ParseError {
    pub at: usize,
    pub message: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    /// A name, and whether it was written in backticks (then never a function or parameter).
    Ident(String, bool),
    Sym(char),
}

fn tokenize(s: &str) -> Result<Vec<(usize, Tok)>, ParseError> {
    let err = |at: usize, m: &str| ParseError {
        at,
        message: m.to_string(),
    };
    let b: Vec<char> = s.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let st = i;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == '.') {
                i += 1;
            }
            if i < b.len() && (b[i] == 'e' || b[i] == 'E') {
                let save = i;
                i += 1;
                if i < b.len() && (b[i] == '+' || b[i] == '-') {
                    i += 1;
                }
                if i < b.len() && b[i].is_ascii_digit() {
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    i = save;
                }
            }
            let t: String = b[st..i].iter().collect();
            let v: f64 = t
                .parse()
                .map_err(|_| err(st, &format!("`{t}` is not a number")))?;
            out.push((st, Tok::Num(v)));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let st = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == '_') {
                i += 1;
            }
            out.push((st, Tok::Ident(b[st..i].iter().collect(), false)));
        } else if c == '`' {
            let st = i;
            i += 1;
            while i < b.len() && b[i] != '`' {
                i += 1;
            }
            if i >= b.len() {
                return Err(err(st, "unterminated `name`"));
            }
            out.push((st, Tok::Ident(b[st + 1..i].iter().collect(), true)));
            i += 1;
        } else if "+-*/^()".contains(c) {
            out.push((i, Tok::Sym(c)));
            i += 1;
        } else {
            return Err(err(i, &format!("unexpected character `{c}`")));
        }
    }
    Ok(out)
}

/// The most nodes a parsed formula may have: the largest tree the search builds
/// (`params.max_nodes` is at most this), so every formula the service writes parses back.
pub const MAX_FORMULA_NODES: usize = 255;
/// The deepest nesting a formula may have (parentheses, function calls, signs and powers,
/// each counts one level): deeper than any tree of [`MAX_FORMULA_NODES`] nodes can print,
/// and shallow enough that the recursive parser stays far inside a thread's stack.
pub const MAX_FORMULA_DEPTH: usize = 256;

struct Parser<'a> {
    toks: Vec<(usize, Tok)>,
    pos: usize,
    names: &'a [String],
    max_params: usize,
    out: Vec<Node>,
    end: usize,
    depth: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|t| &t.1)
    }
    fn at(&self) -> usize {
        self.toks.get(self.pos).map_or(self.end, |t| t.0)
    }
    fn err<T>(&self, m: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError {
            at: self.at(),
            message: m.into(),
        })
    }
    fn push(&mut self, node: Node) -> Result<(), ParseError> {
        if self.out.len() >= MAX_FORMULA_NODES {
            return self.err(format!(
                "the formula has more than {MAX_FORMULA_NODES} nodes"
            ));
        }
        self.out.push(node);
        Ok(())
    }
    fn eat(&mut self, c: char) -> bool {
        if self.peek() == Some(&Tok::Sym(c)) {
            self.pos += 1;
            true
        } else {
            false
        }
    }
    fn expr(&mut self) -> Result<(), ParseError> {
        self.term()?;
        loop {
            if self.eat('+') {
                self.term()?;
                self.push(Node::Func(Func::Add))?;
            } else if self.eat('-') {
                self.term()?;
                self.push(Node::Func(Func::Sub))?;
            } else {
                return Ok(());
            }
        }
    }
    fn term(&mut self) -> Result<(), ParseError> {
        self.unary()?;
        loop {
            if self.eat('*') {
                self.unary()?;
                self.push(Node::Func(Func::Mul))?;
            } else if self.eat('/') {
                self.unary()?;
                self.push(Node::Func(Func::Div))?;
            } else {
                return Ok(());
            }
        }
    }
    /// Every recursion of the grammar passes through here, so the depth is counted here.
    fn unary(&mut self) -> Result<(), ParseError> {
        if self.depth >= MAX_FORMULA_DEPTH {
            return self.err(format!(
                "the formula nests deeper than {MAX_FORMULA_DEPTH} levels"
            ));
        }
        self.depth += 1;
        let r = self.signed();
        self.depth -= 1;
        r
    }
    fn signed(&mut self) -> Result<(), ParseError> {
        if self.eat('-') {
            // `-` directly before a number (not raised to a power) is a negative constant.
            let next = self.toks.get(self.pos + 1).map(|t| &t.1);
            if let Some(Tok::Num(v)) = self.peek().cloned()
                && next != Some(&Tok::Sym('^'))
            {
                self.pos += 1;
                self.push(Node::Const(-v))?;
                return Ok(());
            }
            self.unary()?;
            self.push(Node::Func(Func::Neg))?;
            return Ok(());
        }
        self.power()
    }
    fn power(&mut self) -> Result<(), ParseError> {
        self.atom()?;
        if self.eat('^') {
            self.unary()?;
            self.push(Node::Func(Func::Pow))?;
        }
        Ok(())
    }
    fn atom(&mut self) -> Result<(), ParseError> {
        match self.peek().cloned() {
            Some(Tok::Num(v)) => {
                self.pos += 1;
                self.push(Node::Const(v))?;
            }
            Some(Tok::Sym('(')) => {
                self.pos += 1;
                self.expr()?;
                if !self.eat(')') {
                    return self.err("expected `)`");
                }
            }
            Some(Tok::Ident(name, quoted)) => {
                self.pos += 1;
                let func = if quoted {
                    None
                } else {
                    Func::parse(&name).filter(|f| f.arity() == 1 && f != &Func::Neg)
                };
                if let Some(f) = func {
                    if !self.eat('(') {
                        return self.err(format!("expected `(` after `{name}`"));
                    }
                    self.expr()?;
                    if !self.eat(')') {
                        return self.err("expected `)`");
                    }
                    self.push(Node::Func(f))?;
                } else if let Some(k) = param_index(&name).filter(|_| !quoted) {
                    if k > self.max_params {
                        self.pos -= 1;
                        return self.err(format!(
                            "parameter `{name}` exceeds the {} allowed",
                            self.max_params
                        ));
                    }
                    self.push(Node::Param((k - 1) as u8))?;
                } else if let Some(v) = self.names.iter().position(|n| *n == name) {
                    self.push(Node::Var(v as u16))?;
                } else {
                    self.pos -= 1;
                    return self.err(format!("`{name}` is not one of the inputs"));
                }
            }
            _ => return self.err("expected a number, a name or `(`"),
        }
        Ok(())
    }
}

/// Parses a formula in the text syntax over the given input names and parameters k1..k_max.
pub fn parse(s: &str, names: &[String], max_params: usize) -> Result<Expr, ParseError> {
    let toks = tokenize(s)?;
    let mut p = Parser {
        toks,
        pos: 0,
        names,
        max_params,
        out: Vec::new(),
        end: s.chars().count(),
        depth: 0,
    };
    p.expr()?;
    if p.pos < p.toks.len() {
        return p.err("unexpected input after the formula");
    }
    Ok(Expr::new(p.out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sr::eval::{Data, Evaluator};
    use crate::sr::tree::Grammar;

    fn names() -> Vec<String> {
        vec!["x1".into(), "p_2[Pa]".into(), "E".into()]
    }

    #[test]
    fn thesis_style_formula_in_three_notations() {
        let n = names();
        let e = parse(
            "(x1 * `p_2[Pa]` * (x1 + k3))^(k5 * (E / x1 + k4)) - -0.5",
            &n,
            8,
        )
        .unwrap();
        assert_eq!(
            text(&e, &n),
            "(x1 * `p_2[Pa]` * (x1 + k3))^(k5 * (E / x1 + k4)) - (-0.5)"
        );
        assert_eq!(
            sympy(&e, &n),
            "Abs(x1 * p_2_Pa_ * (x1 + k3))**(k5 * (v_E / x1 + k4)) - (-0.5)"
        );
        assert_eq!(
            latex(&e, &n),
            "\\left|\\mathrm{x1} \\cdot \\mathrm{p\\_2[Pa]} \\cdot \\left(\\mathrm{x1} + k_{3}\\right)\\right|^{k_{5} \\cdot \\left(\\frac{\\mathrm{E}}{\\mathrm{x1}} + k_{4}\\right)} - \\left(-0.5\\right)"
        );
        assert_eq!(parse("exp(-x1) ^ 2", &n, 8).unwrap().nodes.len(), 5);
    }

    #[test]
    fn refusals_name_the_place() {
        let n = names();
        assert_eq!(parse("x1 + y", &n, 8).unwrap_err().at, 5);
        assert!(
            parse("k9 * x1", &n, 8)
                .unwrap_err()
                .message
                .contains("exceeds")
        );
        assert!(parse("(x1 + 1", &n, 8).is_err());
        assert!(parse("x1 x1", &n, 8).is_err());
        assert!(parse("exp x1", &n, 8).is_err());
        assert!(parse("", &n, 8).is_err());
        assert!(parse("x1 $ 2", &n, 8).is_err());
    }

    /// Deep nesting and long formulas are refused with a message, never by exhausting the
    /// stack (the parser recurses once per level).
    #[test]
    fn formulas_are_bounded_in_depth_and_size() {
        let n = names();
        let nested = |k: usize| format!("{}x1{}", "(".repeat(k), ")".repeat(k));
        assert_eq!(
            parse(&nested(MAX_FORMULA_DEPTH - 1), &n, 8)
                .unwrap()
                .nodes
                .len(),
            1
        );
        let e = parse(&nested(MAX_FORMULA_DEPTH), &n, 8).unwrap_err();
        assert!(e.message.contains("nests deeper than 256"), "{e}");
        assert_eq!(
            e.at, MAX_FORMULA_DEPTH,
            "refused at the first paren too deep"
        );
        let e = parse(&nested(6000), &n, 8).unwrap_err();
        assert!(e.message.contains("nests deeper"), "{e}");
        let e = parse(&format!("{}x1", "-".repeat(6000)), &n, 8).unwrap_err();
        assert!(e.message.contains("nests deeper"), "{e}");
        // Powers nest to the right, but their bases are pushed first: the size bound bites.
        let e = parse(&format!("{}x1", "x1^".repeat(6000)), &n, 8).unwrap_err();
        assert!(e.message.contains("more than 255 nodes"), "{e}");
        let e = parse(&format!("{}x1", "k1*".repeat(6000)), &n, 8).unwrap_err();
        assert!(e.message.contains("more than 255 nodes"), "{e}");
        // 128 leaves and 127 operators: exactly the largest tree.
        let widest = format!("x1{}", " + x1".repeat(127));
        assert_eq!(
            parse(&widest, &n, 8).unwrap().nodes.len(),
            MAX_FORMULA_NODES
        );
        assert!(parse(&format!("{widest} + x1"), &n, 8).is_err());
    }

    /// Random trees survive text -> parse with identical values on data.
    #[test]
    fn text_round_trip_keeps_values() {
        let n = names();
        let g = Grammar::new(&crate::sr::expr::Func::ALL, 3, 8);
        let mut rng = Rng::new(2);
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|_| (0..50).map(|_| rng.range(-2.0, 2.0)).collect())
            .collect();
        let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
        let d = Data::new(&refs, &cols[0]);
        let p: Vec<f64> = (0..8).map(|_| rng.range(-1.0, 1.0)).collect();
        let mut ev = Evaluator::new();
        for _ in 0..500 {
            let e = g.random_tree(&mut rng, 6, 40);
            let t = text(&e, &n);
            let back = parse(&t, &n, 8).unwrap_or_else(|err| panic!("{t}: {err}"));
            assert_eq!(text(&back, &n), t);
            let (mut a, mut b) = (vec![], vec![]);
            ev.predict(&e, &d, &p, &mut a);
            ev.predict(&back, &d, &p, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                    "{t}: {x} vs {y}"
                );
            }
        }
    }
}
