//! A tree as text (the service's own syntax, which [`parse`] reads back), LaTeX, a string
//! sympy's `parse_expr` reads, and a standalone C function, all with calib's exact semantics.
//!
//! Text syntax: `+ - * / ^`, unary `-`, `exp( )`, `log( )`, `sqrt( )`, `square( )`, numbers,
//! parameters `k1`..`k8`, column names (identifiers, or any name in backticks). `a / b` is the
//! protected division (4.5) and `a ^ b` the power (4.6) `exp(b log|a|) = |a|^b`; `log` and
//! `sqrt` act on `|a|` (log 0 = 0).
//!
//! The other notations spell these semantics out, so that each evaluates to what calib
//! computes: sympy writes a division by anything but a non-zero number as
//! `a/Piecewise((1, Eq(b, 0)), (b, True))` and the logarithm as
//! `log(Piecewise((1, Eq(a, 0)), (Abs(a), True)))`; LaTeX writes the same with
//! `\operatorname{nz}(u)` (u, or 1 where u = 0; defined in [`Exports::latex_definitions`]); C
//! calls `calib_pdiv`, `calib_plog` and `calib_ppow`, defined in the generated source. Columns
//! are written in sympy and C as identifiers that cannot be read as anything else: `v_` and the
//! name with every character other than an ASCII letter or digit replaced by `_`, made unique
//! with `_2`, `_3`, ... ([`symbols`] is the map, part of every `sr` result): `pi`, `lambda`,
//! `E`, `k1` or `p [bar]` become `v_pi`, `v_lambda`, `v_E`, `v_k1`, `v_p__bar_`.

use serde::{Deserialize, Serialize};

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
    C,
}

/// How one column is written in each notation.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Symbol {
    /// The column's name in the dataset.
    pub column: String,
    /// In the text syntax (in backticks where it is not a plain identifier or is reserved).
    pub text: String,
    /// The identifier in the sympy string and the C function.
    pub identifier: String,
    pub latex: String,
}

/// A formula in every notation, with the symbol map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Formula {
    pub text: String,
    pub latex: String,
    /// Definitions of the functions the LaTeX uses beyond standard notation (empty if none).
    pub latex_definitions: String,
    pub sympy: String,
    /// A standalone C99 function `double calib_formula(<inputs>, <parameters>)` with its
    /// helpers (`#include <math.h>`, link with `-lm`); arguments in the order of `variables`
    /// (by their identifiers) then `parameters`.
    pub c: String,
    pub nodes: usize,
    /// The size the search bounds (`max_nodes`) and ranks by: the nodes, with each weighted
    /// variable (a parameter times a variable, `k1 * x`) counted as one, as Operon counts its
    /// weighted leaves (0 in results stored before it).
    #[serde(default)]
    pub size: usize,
    pub variables: Vec<String>,
    pub parameters: Vec<String>,
    /// How each variable the formula uses is written in text, sympy, C and LaTeX.
    pub symbols: Vec<Symbol>,
}

/// The formula in every notation; `names` are all input names (the identifiers depend on them
/// all, so that a formula's symbols are the same whichever inputs it uses).
pub fn formula(e: &Expr, names: &[String]) -> Formula {
    let all = symbols(names);
    let vars = e.vars_used();
    Formula {
        text: text(e, names),
        latex: latex(e, names),
        latex_definitions: latex_definitions(e),
        sympy: sympy(e, names),
        c: c_function(e, names, "calib_formula"),
        nodes: e.len(),
        size: e.complexity(),
        variables: vars.iter().map(|&v| names[v as usize].clone()).collect(),
        parameters: e
            .params_used()
            .iter()
            .map(|k| format!("k{}", k + 1))
            .collect(),
        symbols: vars.iter().map(|&v| all[v as usize].clone()).collect(),
    }
}

fn is_identifier(s: &str) -> bool {
    let mut c = s.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|x| x.is_ascii_alphanumeric() || x == '_')
}

/// Every column's names in the notations, in the order of `names`.
pub fn symbols(names: &[String]) -> Vec<Symbol> {
    let mut used = std::collections::BTreeSet::new();
    names
        .iter()
        .map(|name| {
            let base: String = "v_"
                .chars()
                .chain(
                    name.chars()
                        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }),
                )
                .collect();
            let mut id = base.clone();
            let mut n = 1;
            while used.contains(&id) {
                n += 1;
                id = format!("{base}_{n}");
            }
            used.insert(id.clone());
            Symbol {
                column: name.clone(),
                text: text_name(name),
                identifier: id,
                latex: latex_name(name),
            }
        })
        .collect()
}

fn text_name(name: &str) -> String {
    if is_identifier(name) && !is_reserved(name) {
        name.to_string()
    } else {
        format!("`{name}`")
    }
}

fn latex_name(name: &str) -> String {
    let mut s = String::new();
    for c in name.chars() {
        match c {
            '\\' => s.push_str("\\backslash{}"),
            '_' | '#' | '$' | '%' | '&' | '{' | '}' => {
                s.push('\\');
                s.push(c);
            }
            '^' => s.push_str("\\hat{}"),
            '~' => s.push_str("\\sim{}"),
            ' ' => s.push_str("\\ "),
            c if c.is_control() => s.push_str("\\ "),
            c => s.push(c),
        }
    }
    format!("\\mathrm{{{s}}}")
}

fn number(c: f64, style: Style) -> String {
    if !c.is_finite() {
        let s = match (style, c.is_nan()) {
            (Style::C, true) => "NAN",
            (Style::C, false) => "INFINITY",
            (Style::Sympy, true) => "nan",
            (Style::Sympy, false) => "oo",
            (Style::Latex, true) => "\\mathrm{NaN}",
            (Style::Latex, false) => "\\infty",
            (Style::Text, true) => "NaN",
            (Style::Text, false) => "inf",
        };
        return if c.is_sign_negative() && !c.is_nan() {
            format!("-{s}")
        } else {
            s.to_string()
        };
    }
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
        // A C double literal (so that no integer arithmetic ever happens).
        Style::C if !s.contains(['.', 'e']) => format!("{s}.0"),
        _ => s,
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

/// A number that is certainly not zero: the only divisor written as a plain division.
fn nonzero_literal(n: Node) -> bool {
    matches!(n, Node::Const(c) if c != 0.0 && !c.is_nan())
}

fn render(nodes: &[Node], i: usize, leaves: &[String], style: Style) -> (String, u8) {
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
        Node::Var(v) => (leaves[v as usize].clone(), P_ATOM),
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
            let a = render(nodes, ia, leaves, style);
            let b = || render(nodes, ib, leaves, style);
            let call = |name: &str, arg: &str| match style {
                Style::Latex => format!("\\{name}\\left({arg}\\right)"),
                _ => format!("{name}({arg})"),
            };
            let abs = |arg: &str| match style {
                Style::Latex => format!("\\left|{arg}\\right|"),
                Style::C => format!("fabs({arg})"),
                _ => format!("Abs({arg})"),
            };
            // u, or 1 where u = 0.
            let nonzero = |u: &str| match style {
                Style::Latex => format!("\\operatorname{{nz}}\\left({u}\\right)"),
                _ => format!("Piecewise((1, Eq({u}, 0)), ({u}, True))"),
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
                    let d = b().0;
                    let d = if nonzero_literal(nodes[ib]) {
                        d
                    } else {
                        nonzero(&d)
                    };
                    (format!("\\frac{{{}}}{{{d}}}", a.0), P_ATOM)
                }
                Func::Div if style == Style::Text || nonzero_literal(nodes[ib]) => (
                    format!("{} / {}", wrap(a, P_MUL), wrap(b(), P_MUL + 1)),
                    P_MUL,
                ),
                Func::Div if style == Style::C => {
                    (format!("calib_pdiv({}, {})", a.0, b().0), P_ATOM)
                }
                Func::Div => (format!("{} / {}", wrap(a, P_MUL), nonzero(&b().0)), P_MUL),
                // A negated number keeps its parentheses so that it reads back as a negation.
                Func::Neg if matches!(nodes[ia], Node::Const(_)) => (format!("-({})", a.0), P_NEG),
                Func::Neg => (format!("-{}", wrap(a, P_POW)), P_NEG),
                Func::Pow if style == Style::C => {
                    (format!("calib_ppow({}, {})", a.0, b().0), P_ATOM)
                }
                Func::Pow => {
                    let positive_base = matches!(nodes[ia], Node::Const(c) if c > 0.0);
                    let base = match style {
                        Style::Text => wrap(a, P_ATOM),
                        _ if positive_base => a.0,
                        _ => abs(&a.0),
                    };
                    match style {
                        Style::Sympy => (format!("{base}**{}", wrap(b(), P_ATOM)), P_POW),
                        Style::Latex => (format!("{base}^{{{}}}", b().0), P_POW),
                        _ => (format!("{base}^{}", wrap(b(), P_POW)), P_POW),
                    }
                }
                Func::Exp => (call("exp", &a.0), P_ATOM),
                Func::Log => match style {
                    Style::Text => (call("log", &a.0), P_ATOM),
                    Style::C => (format!("calib_plog({})", a.0), P_ATOM),
                    Style::Latex => (format!("\\log {}", nonzero(&abs(&a.0))), P_ATOM),
                    Style::Sympy => (
                        format!(
                            "log(Piecewise((1, Eq({0}, 0)), ({1}, True)))",
                            a.0,
                            abs(&a.0)
                        ),
                        P_ATOM,
                    ),
                },
                Func::Sqrt => match style {
                    Style::Text => (call("sqrt", &a.0), P_ATOM),
                    Style::Latex => (format!("\\sqrt{{{}}}", abs(&a.0)), P_ATOM),
                    _ => (call("sqrt", &abs(&a.0)), P_ATOM),
                },
                Func::Square => match style {
                    Style::Text => (call("square", &a.0), P_ATOM),
                    Style::Latex => (format!("{}^{{2}}", wrap(a, P_ATOM)), P_POW),
                    Style::C => (format!("calib_square({})", a.0), P_ATOM),
                    Style::Sympy => (format!("{}**2", wrap(a, P_ATOM)), P_POW),
                },
            }
        }
    }
}

fn leaves(names: &[String], style: Style) -> Vec<String> {
    match style {
        Style::Text => names.iter().map(|n| text_name(n)).collect(),
        Style::Latex => names.iter().map(|n| latex_name(n)).collect(),
        Style::Sympy | Style::C => symbols(names).into_iter().map(|s| s.identifier).collect(),
    }
}

fn write(e: &Expr, names: &[String], style: Style) -> String {
    render(&e.nodes, e.len() - 1, &leaves(names, style), style).0
}

/// The formula in the service's text syntax (parsed back by [`parse`]).
pub fn text(e: &Expr, names: &[String]) -> String {
    write(e, names, Style::Text)
}

/// The formula for `sympy.parse_expr` (parameters as symbols k1, k2, ...; columns by their
/// [`symbols`] identifiers).
pub fn sympy(e: &Expr, names: &[String]) -> String {
    write(e, names, Style::Sympy)
}

/// The formula in LaTeX (math mode, parameters k_{1}, k_{2}, ...); see [`latex_definitions`].
pub fn latex(e: &Expr, names: &[String]) -> String {
    write(e, names, Style::Latex)
}

/// The definition of `\operatorname{nz}` if the LaTeX of `e` uses it, else empty.
pub fn latex_definitions(e: &Expr) -> String {
    let uses = e.nodes.iter().enumerate().any(|(i, n)| match n {
        Node::Func(Func::Log) => true,
        Node::Func(Func::Div) => !nonzero_literal(e.nodes[i - 1]),
        _ => false,
    });
    if uses {
        "\\operatorname{nz}(u) = \\begin{cases} u & u \\neq 0 \\\\ 1 & u = 0 \\end{cases}".into()
    } else {
        String::new()
    }
}

/// The helpers the C functions call, guarded so that several formulas fit in one file.
const C_HELPERS: &str = "#include <math.h>

#ifndef CALIB_SR_HELPERS
#define CALIB_SR_HELPERS
/* calib's semantics: protected division (a where b = 0), protected log (log|a|, 0 at a = 0),
 * power |a|^b = exp(b log|a|). */
static inline double calib_pdiv(double a, double b) { return b == 0.0 ? a : a / b; }
static inline double calib_plog(double a) { return a == 0.0 ? 0.0 : log(fabs(a)); }
static inline double calib_ppow(double a, double b) { return exp(b * log(fabs(a))); }
static inline double calib_square(double a) { return a * a; }
#endif
";

/// A C comment's text with nothing that could end the comment or the line.
fn c_comment(s: &str) -> String {
    s.replace("*/", "* /")
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

/// A standalone C99 function `double <name>(inputs..., parameters...)` computing the formula
/// exactly as calib does, with the helpers it needs. Arguments: the variables the formula uses
/// (by their [`symbols`] identifiers, in column order), then its parameters k1, k2, ...
pub fn c_function(e: &Expr, names: &[String], name: &str) -> String {
    let syms = symbols(names);
    let mut args: Vec<String> = Vec::new();
    let mut doc = String::new();
    for v in e.vars_used() {
        let s = &syms[v as usize];
        args.push(format!("double {}", s.identifier));
        doc.push_str(&format!(
            " *   {}: column `{}`\n",
            s.identifier,
            c_comment(&s.column)
        ));
    }
    for k in e.params_used() {
        args.push(format!("double k{}", k + 1));
    }
    let args = if args.is_empty() {
        "void".to_string()
    } else {
        args.join(", ")
    };
    format!(
        "{C_HELPERS}\n/* {}\n{doc} */\ndouble {name}({args}) {{\n    return {};\n}}\n",
        c_comment(&text(e, names)),
        write(e, names, Style::C)
    )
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
            "Abs(v_x1 * v_p_2_Pa_ * (v_x1 + k3))**(k5 * (v_E / Piecewise((1, Eq(v_x1, 0)), (v_x1, True)) + k4)) - (-0.5)"
        );
        assert_eq!(
            latex(&e, &n),
            "\\left|\\mathrm{x1} \\cdot \\mathrm{p\\_2[Pa]} \\cdot \\left(\\mathrm{x1} + k_{3}\\right)\\right|^{k_{5} \\cdot \\left(\\frac{\\mathrm{E}}{\\operatorname{nz}\\left(\\mathrm{x1}\\right)} + k_{4}\\right)} - \\left(-0.5\\right)"
        );
        assert!(latex_definitions(&e).contains("\\operatorname{nz}(u)"));
        assert_eq!(
            c_function(&e, &n, "f").lines().rev().nth(1).unwrap(),
            "    return calib_ppow(v_x1 * v_p_2_Pa_ * (v_x1 + k3), k5 * (calib_pdiv(v_E, v_x1) + k4)) - (-0.5);"
        );
        // Dividing by a non-zero number is a plain division everywhere; log is protected.
        let e = parse("log(E) / 2 + x1 / -0.5", &n, 8).unwrap();
        assert_eq!(
            sympy(&e, &n),
            "log(Piecewise((1, Eq(v_E, 0)), (Abs(v_E), True))) / 2 + v_x1 / (-0.5)"
        );
        assert!(c_function(&e, &n, "f").contains("return calib_plog(v_E) / 2.0 + v_x1 / (-0.5);"));
        assert_eq!(latex_definitions(&parse("x1 / 2", &n, 8).unwrap()), "");
        assert_eq!(parse("exp(-x1) ^ 2", &n, 8).unwrap().nodes.len(), 5);
    }

    #[test]
    fn symbols_escape_reserved_and_colliding_names() {
        let n: Vec<String> = ["pi", "k1", "E", "v_E", "p [bar]", "p_[bar]", "a*/b", "x1"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let s = symbols(&n);
        let ids: Vec<&str> = s.iter().map(|s| s.identifier.as_str()).collect();
        assert_eq!(
            ids,
            [
                "v_pi",
                "v_k1",
                "v_E",
                "v_v_E",
                "v_p__bar_",
                "v_p__bar__2",
                "v_a__b",
                "v_x1"
            ]
        );
        assert_eq!(s[1].text, "`k1`");
        assert_eq!(s[4].latex, "\\mathrm{p\\ [bar]}");
        // A column named k1 next to the parameter k1: both survive, distinct, in every notation.
        let e = parse("`k1` * k1 + `a*/b`", &n, 8).unwrap();
        let f = formula(&e, &n);
        assert_eq!(f.text, "`k1` * k1 + `a*/b`");
        assert_eq!(f.sympy, "v_k1 * k1 + v_a__b");
        assert_eq!(f.variables, ["k1", "a*/b"]);
        assert_eq!(f.parameters, ["k1"]);
        assert_eq!(f.symbols, [s[1].clone(), s[6].clone()]);
        assert!(f.c.contains("double calib_formula(double v_k1, double v_a__b, double k1)"));
        // The column name in the C comment cannot end the comment.
        assert!(f.c.contains("column `a* /b`"), "{}", f.c);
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
