//! Tokens to a well-scoped `Formula`.
//!
//! Precedence follows rtamt's STL grammar so its users read specs the same
//! way, from tightest to loosest:
//!
//! 1. arithmetic: unary `-`, then `*` `/`, then `+` `-` (left-associative; the
//!    usual convention, where rtamt reads `a - b + c` as `a - (b + c)`)
//! 2. comparisons `<` `<=` `>` `>=` (not chained)
//! 3. prefix operators `not` `!` `G` `F` `H` `O` `X` `Y` and their word forms:
//!    they apply to the smallest formula that follows, so `G p and q` is
//!    `(G p) and q`; write `G (p and q)` for the other reading
//! 4. `U` / `until`, then `W` / `unless`, then `S` / `since`
//! 5. `and` `&` `&&`, then `or` `|` `||`, then `->` `implies`, then `<->` `iff`
//!
//! Every binary operator is left-associative (`a -> b -> c` is
//! `(a -> b) -> c`, as in rtamt).

use std::collections::HashMap;
use std::sync::Arc;

use super::ast::{BinOp, CmpOp, Expr, Formula, Func, Interval};
use super::lexer::{locate, shortened, syntax_error, tokenize, Tok, Token};
use crate::error::{Error, Result};
use crate::geometry::Regions;

/// The names a spec may use.
#[derive(Debug, Clone, Copy)]
pub struct Scope<'a> {
    pub variables: &'a [String],
    pub regions: &'a Regions,
}

/// Parses `text` into a formula whose names are resolved in `scope`.
pub fn parse(text: &str, scope: Scope<'_>) -> Result<Formula> {
    if let Some(at) = parenthesis_beyond_the_limit(text) {
        return Err(syntax_error(text, at, format!("the spec nests deeper than {MAX_DEPTH} levels (parentheses)")));
    }
    let tokens = tokenize(text)?;
    let variables = scope.variables.iter().enumerate().map(|(i, v)| (v.as_str(), i)).collect();
    crate::work::add(scope.variables.len() + tokens.len());
    let closing = matching_parens(&tokens);
    let mut parser = Parser { text, tokens, pos: 0, scope, depth: 0, variables, closing };
    if parser.peek() == &Tok::Eof {
        return Err(syntax_error(text, 0, "the spec is empty; write a formula such as `G (x > 0)`"));
    }
    let (formula, _) = parser.formula(0)?;
    if parser.peek() != &Tok::Eof {
        let tok = parser.peek().clone();
        return Err(parser.error_here(format!(
            "unexpected {} after a complete formula; a binary operator (and, or, ->, U, ...) or the end was expected",
            tok.describe()
        )));
    }
    Ok(formula)
}

/// Interval bounds are exact integers up to here (f64 has 53 bits).
const MAX_STEPS: f64 = 1e15;

/// Deep nesting is refused rather than overflowing the stack: both the
/// parser's own recursion and the depth of the tree it builds (every walk
/// over a formula recurses once per level) stay below this. The deepest
/// accepted spec of any shape needs at most 176 KiB of thread stack
/// (measured on the release build through Python: `abs(`, `sin(` or
/// `max(x, ` nested 197 deep);
/// 256 KiB is the documented minimum (docs/design/hardening.md, "Stack"). A chain of a non-associative operator (`U`, `->`,
/// `+`, ...) adds one level per operator; `and` / `or` chains are balanced
/// (`Formula::balanced`) and add log2 of their length.
pub const MAX_DEPTH: usize = 200;

struct Parser<'a> {
    text: &'a str,
    tokens: Vec<Token>,
    pos: usize,
    scope: Scope<'a>,
    depth: usize,
    /// The scope's variables by name (a spec may declare 10^5 of them).
    variables: HashMap<&'a str, usize>,
    /// For each `(` token, the index of its matching `)` (`usize::MAX`: none).
    closing: Vec<usize>,
}

/// The char offset of the first `(` nested deeper than [`MAX_DEPTH`], by
/// one pass over the chars before anything is tokenized: each level of
/// parentheses is at least one level of the parser, which refuses such a
/// spec anyway, so `not(` nested 10^6 deep is refused at once. (A `)` that
/// closes an interval, `[0,inf)`, only makes this undercount: the parser
/// still checks.)
fn parenthesis_beyond_the_limit(text: &str) -> Option<usize> {
    let (mut depth, mut comment) = (0usize, false);
    for (i, c) in text.chars().enumerate() {
        match c {
            '\n' => comment = false,
            _ if comment => {}
            '#' => comment = true,
            '(' => {
                depth += 1;
                if depth > MAX_DEPTH {
                    return Some(i);
                }
            }
            ')' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    None
}

/// The matching `)` of every `(` token, in one pass: deciding what a `(`
/// opens looks past its `)`, and a scan there from each `(` would make
/// `not(not(...))` quadratic in its length. An interval (`[0,inf)` may
/// close with `)`) is skipped whole.
fn matching_parens(tokens: &[Token]) -> Vec<usize> {
    let mut closing = vec![usize::MAX; tokens.len()];
    let mut open = Vec::new();
    let mut i = 0;
    while i < tokens.len() {
        match tokens[i].tok {
            Tok::LBracket => {
                while i + 1 < tokens.len() && !matches!(tokens[i].tok, Tok::RBracket | Tok::RParen | Tok::Eof) {
                    i += 1;
                }
            }
            Tok::LParen => open.push(i),
            Tok::RParen => {
                if let Some(o) = open.pop() {
                    closing[o] = i;
                }
            }
            _ => {}
        }
        i += 1;
    }
    crate::work::add(tokens.len());
    closing
}

fn binary_power(tok: &Tok) -> Option<u8> {
    Some(match tok {
        Tok::Until => 12,
        Tok::Unless => 11,
        Tok::Since => 10,
        Tok::And => 9,
        Tok::Or => 8,
        Tok::Implies => 7,
        Tok::Iff => 6,
        _ => return None,
    })
}

impl<'a> Parser<'a> {
    fn peek(&self) -> &Tok {
        &self.tokens[self.pos].tok
    }

    fn peek_at(&self, offset: usize) -> &Tok {
        let i = (self.pos + offset).min(self.tokens.len() - 1);
        &self.tokens[i].tok
    }

    fn bump(&mut self) -> Token {
        let token = self.tokens[self.pos].clone();
        if self.pos < self.tokens.len() - 1 {
            self.pos += 1;
        }
        token
    }

    fn error_here(&self, message: String) -> Error {
        syntax_error(self.text, self.tokens[self.pos].start, message)
    }

    fn expect(&mut self, want: Tok, context: &str) -> Result<Token> {
        if *self.peek() == want {
            Ok(self.bump())
        } else {
            let found = self.peek().describe();
            Err(self.error_here(format!("expected {} {context}, found {found}", Tok::describe(&want))))
        }
    }

    fn enter(&mut self) -> Result<()> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.error_here(format!("the spec nests deeper than {MAX_DEPTH} levels")));
        }
        Ok(())
    }

    /// The tree depth `levels`, refused beyond [`MAX_DEPTH`] before the tree
    /// grows any deeper.
    fn levels(&self, levels: usize) -> Result<usize> {
        if levels > MAX_DEPTH {
            return Err(self.error_here(format!(
                "the spec nests deeper than {MAX_DEPTH} levels (each operator of a chain of `U`, `W`, `S`, `->`, `<->`, `+`, `-`, `*` or `/` adds one; `and` and `or` chains of any length are fine); split it into smaller specs or regroup it"
            )));
        }
        Ok(levels)
    }

    /// A formula and its tree depth.
    fn formula(&mut self, min_power: u8) -> Result<(Formula, usize)> {
        self.enter()?;
        let (mut left, mut depth) = self.unary()?;
        while let Some(power) = binary_power(self.peek()) {
            if power < min_power {
                break;
            }
            let op = self.bump().tok;
            if matches!(op, Tok::And | Tok::Or) {
                // The whole chain at this level at once, balanced.
                let mut parts = vec![left];
                loop {
                    let (right, _) = self.formula(power + 1)?;
                    parts.push(right);
                    if *self.peek() != op {
                        break;
                    }
                    self.bump();
                }
                left = Formula::balanced(op == Tok::And, parts);
                depth = self.levels(left.depth())?;
                continue;
            }
            let interval = match op {
                Tok::Until | Tok::Unless | Tok::Since => self.optional_interval()?,
                _ => Interval::UNBOUNDED,
            };
            let (right, right_depth) = self.formula(power + 1)?;
            depth = self.levels(1 + depth.max(right_depth))?;
            let (l, right) = (Arc::new(left), Arc::new(right));
            left = match op {
                Tok::Until => Formula::Until(interval, l, right),
                Tok::Unless => Formula::Unless(interval, l, right),
                Tok::Since => Formula::Since(interval, l, right),
                Tok::Implies => Formula::Implies(l, right),
                Tok::Iff => Formula::Iff(l, right),
                _ => unreachable!("binary_power admits only binary operators"),
            };
        }
        self.depth -= 1;
        Ok((left, depth))
    }

    /// Prefix operators and the formula they apply to. The operators are
    /// collected in a loop, not by recursion, so `not not ... x > 0` costs
    /// no stack.
    fn unary(&mut self) -> Result<(Formula, usize)> {
        self.enter()?;
        let mut prefixes = Vec::new();
        loop {
            let op = self.peek().clone();
            let interval = match op {
                Tok::Not | Tok::Next | Tok::Prev => {
                    self.bump();
                    Interval::UNBOUNDED
                }
                Tok::Always | Tok::Eventually | Tok::Historically | Tok::Once => {
                    self.bump();
                    self.optional_interval()?
                }
                _ => break,
            };
            prefixes.push((op, interval));
            self.levels(prefixes.len() + 1)?;
        }
        let (mut f, mut depth) = self.primary()?;
        for (op, interval) in prefixes.into_iter().rev() {
            depth = self.levels(depth + 1)?;
            let operand = Arc::new(f);
            f = match op {
                Tok::Not => Formula::Not(operand),
                Tok::Next => Formula::Next(operand),
                Tok::Prev => Formula::Prev(operand),
                Tok::Always => Formula::Always(interval, operand),
                Tok::Eventually => Formula::Eventually(interval, operand),
                Tok::Historically => Formula::Historically(interval, operand),
                _ => Formula::Once(interval, operand),
            };
        }
        self.depth -= 1;
        Ok((f, depth))
    }

    fn primary(&mut self) -> Result<(Formula, usize)> {
        match self.peek().clone() {
            Tok::True => {
                self.bump();
                Ok((Formula::True, 1))
            }
            Tok::False => {
                self.bump();
                Ok((Formula::False, 1))
            }
            Tok::Ident(name) if name == "in" && *self.peek_at(1) == Tok::LParen => {
                self.bump();
                self.bump();
                let region = self.region_name()?;
                self.expect(Tok::RParen, "to close `in(`")?;
                Ok((Formula::In(region), 1))
            }
            Tok::LParen if !self.paren_opens_expression() => {
                self.bump();
                let inner = self.formula(0)?;
                self.expect(Tok::RParen, "to close the parenthesis")?;
                Ok(inner)
            }
            Tok::LParen | Tok::Ident(_) | Tok::Number(_) | Tok::Minus => self.comparison(),
            other => Err(self.error_here(format!(
                "expected a formula (a comparison such as `x > 1`, `in(R)`, `true`, `not ...`, `G ...`, or a parenthesis), found {}",
                other.describe()
            ))),
        }
    }

    /// `(` starts an arithmetic term, not a sub-formula, when the token after
    /// its matching `)` continues a term or a comparison.
    fn paren_opens_expression(&self) -> bool {
        crate::work::add(1);
        let Some(next) = self.closing.get(self.pos).filter(|&&c| c != usize::MAX).map(|&c| &self.tokens[(c + 1).min(self.tokens.len() - 1)].tok) else {
            return false;
        };
        matches!(next, Tok::Plus | Tok::Minus | Tok::Star | Tok::Slash | Tok::Lt | Tok::Le | Tok::Gt | Tok::Ge)
    }

    fn comparison(&mut self) -> Result<(Formula, usize)> {
        let (left, left_depth) = self.expr(0)?;
        let op = match self.peek() {
            Tok::Lt => CmpOp::Lt,
            Tok::Le => CmpOp::Le,
            Tok::Gt => CmpOp::Gt,
            Tok::Ge => CmpOp::Ge,
            other => {
                let found = other.describe();
                return Err(self.error_here(format!(
                    "expected a comparison (<, <=, > or >=) after the term, found {found}; a term alone is not a formula"
                )));
            }
        };
        self.bump();
        let (right, right_depth) = self.expr(0)?;
        if matches!(self.peek(), Tok::Lt | Tok::Le | Tok::Gt | Tok::Ge) {
            return Err(self.error_here(
                "comparisons do not chain; write `1 < x and x < 2` instead of `1 < x < 2`".to_string(),
            ));
        }
        Ok((Formula::Cmp(op, left, right), self.levels(1 + left_depth.max(right_depth))?))
    }

    /// A term and its tree depth.
    fn expr(&mut self, min_power: u8) -> Result<(Expr, usize)> {
        self.enter()?;
        let (mut left, mut depth) = self.expr_unary()?;
        loop {
            let (op, power) = match self.peek() {
                Tok::Plus => (BinOp::Add, 1),
                Tok::Minus => (BinOp::Sub, 1),
                Tok::Star => (BinOp::Mul, 2),
                Tok::Slash => (BinOp::Div, 2),
                _ => break,
            };
            if power < min_power {
                break;
            }
            self.bump();
            let (right, right_depth) = self.expr(power + 1)?;
            depth = self.levels(1 + depth.max(right_depth))?;
            left = Expr::Bin(op, Box::new(left), Box::new(right));
        }
        self.depth -= 1;
        Ok((left, depth))
    }

    fn expr_unary(&mut self) -> Result<(Expr, usize)> {
        if *self.peek() == Tok::Minus {
            self.bump();
            self.enter()?;
            let (operand, depth) = self.expr_unary()?;
            self.depth -= 1;
            // Literal folding keeps `-1.5` one constant, so printing and
            // re-parsing give the same tree.
            return Ok(match operand {
                Expr::Const(c) => (Expr::Const(-c), depth),
                other => (Expr::Neg(Box::new(other)), self.levels(depth + 1)?),
            });
        }
        self.expr_primary()
    }

    fn expr_primary(&mut self) -> Result<(Expr, usize)> {
        let token = self.tokens[self.pos].clone();
        match token.tok {
            Tok::Number(v) => {
                self.bump();
                Ok((Expr::Const(v), 1))
            }
            Tok::LParen => {
                self.bump();
                let inner = self.expr(0)?;
                self.expect(Tok::RParen, "to close the parenthesis")?;
                Ok(inner)
            }
            Tok::Ident(ref name) if *self.peek_at(1) == Tok::LParen && Func::from_name(name).is_some() => {
                let f = Func::from_name(name).expect("matched by the guard");
                self.call(f)
            }
            Tok::Ident(ref name) if name == "abs" && *self.peek_at(1) == Tok::LParen => {
                self.bump();
                self.bump();
                let (inner, depth) = self.expr(0)?;
                self.expect(Tok::RParen, "to close `abs(`")?;
                Ok((Expr::Abs(Box::new(inner)), self.levels(depth + 1)?))
            }
            Tok::Ident(ref name) if name == "dist" && *self.peek_at(1) == Tok::LParen => {
                self.bump();
                self.bump();
                let region = self.region_name()?;
                self.expect(Tok::RParen, "to close `dist(`")?;
                Ok((Expr::Dist(region), 1))
            }
            Tok::Ident(ref name) if name == "in" && *self.peek_at(1) == Tok::LParen => Err(self.error_here(
                "`in(R)` is a formula, not a number; compare its distance with `dist(R)` instead".to_string(),
            )),
            Tok::Ident(ref name) => match self.variables.get(name.as_str()) {
                Some(&index) => {
                    self.bump();
                    Ok((Expr::Var(index), 1))
                }
                None => {
                    let (at, excerpt) = locate(self.text, token.start);
                    Err(Error::UnknownVariable {
                        name: shortened(name),
                        // a mistyped keyword (`alwyas`) reads as a variable, so keywords are suggested too
                        known: list_names(self.scope.variables, "variables=(...)")
                            + &crate::suggest::did_you_mean(
                                name,
                                self.scope.variables.iter().map(String::as_str).chain(
                                    super::lexer::KEYWORDS.iter().map(|(k, _)| *k).filter(|k| k.len() > 1),
                                ),
                            ),
                        at,
                        excerpt,
                    })
                }
            },
            other => Err(self.error_here(format!(
                "expected a term (a number, a variable, a function such as abs(x), sin(x) or min(a, b), dist(R) or a parenthesis), found {}",
                other.describe()
            ))),
        }
    }

    /// `f(arg, ...)` from its name on: the arguments, counted against the
    /// function's arity.
    fn call(&mut self, f: Func) -> Result<(Expr, usize)> {
        self.bump();
        self.bump();
        let (mut args, mut depth) = (Vec::new(), 0);
        loop {
            let (arg, arg_depth) = self.expr(0)?;
            args.push(arg);
            depth = depth.max(arg_depth);
            if *self.peek() != Tok::Comma {
                break;
            }
            self.bump();
        }
        if args.len() != f.arity() {
            let (name, parameters) = (f.name(), f.parameters());
            let takes = match parameters.len() {
                1 => "one argument".to_string(),
                k => format!("{k} arguments ({})", parameters.join(", ")),
            };
            return Err(self.error_here(format!(
                "`{name}` takes {takes}, found {}; write {name}({})",
                args.len(),
                parameters.join(", ")
            )));
        }
        self.expect(Tok::RParen, &format!("to close `{}(`", f.name()))?;
        Ok((Expr::Call(f, args), self.levels(depth + 1)?))
    }

    fn region_name(&mut self) -> Result<usize> {
        let token = self.tokens[self.pos].clone();
        let Tok::Ident(name) = token.tok else {
            let found = token.tok.describe();
            return Err(self.error_here(format!("expected a region name, found {found}")));
        };
        match self.scope.regions.index_of(&name) {
            Some(index) => {
                self.bump();
                Ok(index)
            }
            None => {
                let (at, excerpt) = locate(self.text, token.start);
                Err(Error::UnknownRegion {
                    known: list_names(self.scope.regions.names(), "regions={...}")
                        + &crate::suggest::did_you_mean(&name, self.scope.regions.names().iter().map(String::as_str)),
                    name: shortened(&name),
                    at,
                    excerpt,
                })
            }
        }
    }

    fn optional_interval(&mut self) -> Result<Interval> {
        if *self.peek() != Tok::LBracket {
            return Ok(Interval::UNBOUNDED);
        }
        let open = self.bump();
        let lo = self.step_count("the interval's lower bound")?;
        match self.peek() {
            Tok::Comma | Tok::Colon => {
                self.bump();
            }
            other => {
                let found = other.describe();
                return Err(self.error_here(format!("expected `,` between the interval's bounds, found {found}")));
            }
        }
        let hi = if *self.peek() == Tok::Inf {
            self.bump();
            match self.peek() {
                Tok::RParen | Tok::RBracket => {
                    self.bump();
                }
                other => {
                    let found = other.describe();
                    return Err(self.error_here(format!("expected `)` after `inf`, found {found}")));
                }
            }
            None
        } else {
            let hi = self.step_count("the interval's upper bound")?;
            match self.peek() {
                Tok::RBracket => {
                    self.bump();
                }
                Tok::RParen => {
                    let (at, excerpt) = locate(self.text, self.tokens[self.pos].start);
                    return Err(Error::Interval {
                        message: format!(
                            "a half-open interval `[{lo},{hi})` is ambiguous in steps; write the closed `[{lo},{}]`",
                            hi.saturating_sub(1)
                        ),
                        at,
                        excerpt,
                    });
                }
                other => {
                    let found = other.describe();
                    return Err(self.error_here(format!("expected `]` to close the interval, found {found}")));
                }
            }
            Some(hi)
        };
        if let Some(hi) = hi {
            if lo > hi {
                let (at, excerpt) = locate(self.text, open.start);
                return Err(Error::Interval {
                    message: format!("interval [{lo},{hi}] is inverted (lower bound above upper bound); write [{hi},{lo}]"),
                    at,
                    excerpt,
                });
            }
        }
        Ok(Interval { lo, hi })
    }

    fn step_count(&mut self, what: &str) -> Result<u64> {
        let token = self.tokens[self.pos].clone();
        match token.tok {
            Tok::Number(v) if v >= 0.0 && v.fract() == 0.0 && v <= MAX_STEPS => {
                self.bump();
                Ok(v as u64)
            }
            Tok::Number(v) => {
                let (at, excerpt) = locate(self.text, token.start);
                let message = if v > MAX_STEPS {
                    format!("{what} `{v}` is beyond {MAX_STEPS} steps; write `inf` for an unbounded interval")
                } else {
                    format!("{what} `{v}` is not a whole, non-negative number of steps (time is discrete)")
                };
                Err(Error::Interval {
                    message,
                    at,
                    excerpt,
                })
            }
            Tok::Minus => {
                let (at, excerpt) = locate(self.text, token.start);
                Err(Error::Interval { message: format!("{what} cannot be negative"), at, excerpt })
            }
            other => Err(self.error_here(format!("expected {what} (a whole number of steps), found {}", other.describe()))),
        }
    }
}

fn list_names(names: &[String], how_to_add: &str) -> String {
    if names.is_empty() {
        format!("none (give them with {how_to_add})")
    } else {
        crate::suggest::listing(names.iter().map(String::as_str), |n| format!("`{n}`"))
    }
}
