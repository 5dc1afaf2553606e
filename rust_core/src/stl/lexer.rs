//! Spec text to tokens, each with its char offset so errors can point at it.

use crate::error::{Error, Position, Result};

#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    Ident(String),
    Number(f64),
    LParen,
    RParen,
    LBracket,
    RBracket,
    Comma,
    Colon,
    Plus,
    Minus,
    Star,
    Slash,
    Lt,
    Le,
    Gt,
    Ge,
    Not,
    And,
    Or,
    Implies,
    Iff,
    Always,
    Eventually,
    Until,
    Unless,
    Next,
    Historically,
    Once,
    Since,
    Prev,
    True,
    False,
    Inf,
    Eof,
}

impl Tok {
    /// How the token reads in an error message.
    pub fn describe(&self) -> String {
        match self {
            Tok::Ident(name) => format!("name `{}`", shortened(name)),
            Tok::Number(v) => format!("number `{v}`"),
            Tok::Eof => "end of spec".to_string(),
            other => format!("`{}`", other.spelling()),
        }
    }

    fn spelling(&self) -> &'static str {
        match self {
            Tok::LParen => "(",
            Tok::RParen => ")",
            Tok::LBracket => "[",
            Tok::RBracket => "]",
            Tok::Comma => ",",
            Tok::Colon => ":",
            Tok::Plus => "+",
            Tok::Minus => "-",
            Tok::Star => "*",
            Tok::Slash => "/",
            Tok::Lt => "<",
            Tok::Le => "<=",
            Tok::Gt => ">",
            Tok::Ge => ">=",
            Tok::Not => "not",
            Tok::And => "and",
            Tok::Or => "or",
            Tok::Implies => "->",
            Tok::Iff => "<->",
            Tok::Always => "G",
            Tok::Eventually => "F",
            Tok::Until => "U",
            Tok::Unless => "W",
            Tok::Next => "X",
            Tok::Historically => "H",
            Tok::Once => "O",
            Tok::Since => "S",
            Tok::Prev => "Y",
            Tok::True => "true",
            Tok::False => "false",
            Tok::Inf => "inf",
            Tok::Ident(_) | Tok::Number(_) | Tok::Eof => "",
        }
    }
}

/// Words with a meaning in the language; they cannot name variables or regions.
pub const KEYWORDS: &[(&str, Tok)] = &[
    ("not", Tok::Not),
    ("and", Tok::And),
    ("or", Tok::Or),
    ("implies", Tok::Implies),
    ("iff", Tok::Iff),
    ("always", Tok::Always),
    ("G", Tok::Always),
    ("eventually", Tok::Eventually),
    ("F", Tok::Eventually),
    ("until", Tok::Until),
    ("U", Tok::Until),
    ("unless", Tok::Unless),
    ("W", Tok::Unless),
    ("next", Tok::Next),
    ("X", Tok::Next),
    ("historically", Tok::Historically),
    ("H", Tok::Historically),
    ("once", Tok::Once),
    ("O", Tok::Once),
    ("since", Tok::Since),
    ("S", Tok::Since),
    ("prev", Tok::Prev),
    ("Y", Tok::Prev),
    ("true", Tok::True),
    ("false", Tok::False),
    ("inf", Tok::Inf),
];

pub fn is_keyword(word: &str) -> bool {
    KEYWORDS.iter().any(|(k, _)| *k == word)
}

#[derive(Debug, Clone, PartialEq)]
pub struct Token {
    pub tok: Tok,
    /// Char offset of the token's first char.
    pub start: usize,
    /// Char offset one past its last char.
    pub end: usize,
}

/// Chars of the offending line shown on each side of the caret: a message
/// quotes the neighbourhood of the mistake, not a spec of megabytes.
pub const EXCERPT_CHARS: usize = 40;

/// Where a char offset is, plus the offending line around it (at most
/// [`EXCERPT_CHARS`] each side, `...` where it is cut) with a caret, for errors.
pub fn locate(text: &str, offset: usize) -> (Position, String) {
    let mut line = 1;
    let mut line_start = 0;
    for (i, c) in text.chars().enumerate() {
        if i >= offset {
            break;
        }
        if c == '\n' {
            line += 1;
            line_start = i + 1;
        }
    }
    let column = offset - line_start + 1;
    let from = line_start.max(offset.saturating_sub(EXCERPT_CHARS));
    let mut rest = text.chars().skip(from).take_while(|&c| c != '\n');
    let shown: String = rest.by_ref().take(offset - from + EXCERPT_CHARS + 1).collect();
    let (left, right) = (if from > line_start { "..." } else { "" }, if rest.next().is_some() { "..." } else { "" });
    let caret = format!("{}^", " ".repeat(left.len() + offset - from));
    (Position { line, column }, format!("  {left}{shown}{right}\n  {caret}"))
}

/// A name as a message shows it: whole up to [`EXCERPT_CHARS`] chars, else
/// its start and its length.
pub fn shortened(name: &str) -> String {
    let length = name.chars().count();
    if length <= EXCERPT_CHARS {
        name.to_string()
    } else {
        format!("{}... ({length} characters)", name.chars().take(EXCERPT_CHARS).collect::<String>())
    }
}

pub fn syntax_error(text: &str, offset: usize, message: impl Into<String>) -> Error {
    let (at, excerpt) = locate(text, offset);
    Error::Syntax { message: message.into(), at, excerpt }
}

/// The chars at the lexer's position, for `starts_with` on operators.
struct Ahead<'a>(&'a [char]);

impl Ahead<'_> {
    fn starts_with(&self, s: &str) -> bool {
        s.chars().count() <= self.0.len() && s.chars().zip(self.0).all(|(a, &b)| a == b)
    }
}

pub fn tokenize(text: &str) -> Result<Vec<Token>> {
    let chars: Vec<char> = text.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let start = i;
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c == '#' {
            // Comment to end of line.
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
            continue;
        }
        // the next chars, compared in place (no string made per token)
        let ahead = &chars[i..chars.len().min(i + 3)];
        let two = Ahead(ahead);
        let (tok, len) = if two.starts_with("<->") {
            (Tok::Iff, 3)
        } else if two.starts_with("->") {
            (Tok::Implies, 2)
        } else if two.starts_with("<=") {
            (Tok::Le, 2)
        } else if two.starts_with(">=") {
            (Tok::Ge, 2)
        } else if two.starts_with("&&") {
            (Tok::And, 2)
        } else if two.starts_with("||") {
            (Tok::Or, 2)
        } else {
            match c {
                '(' => (Tok::LParen, 1),
                ')' => (Tok::RParen, 1),
                '[' => (Tok::LBracket, 1),
                ']' => (Tok::RBracket, 1),
                ',' => (Tok::Comma, 1),
                ':' => (Tok::Colon, 1),
                '+' => (Tok::Plus, 1),
                '-' => (Tok::Minus, 1),
                '*' => (Tok::Star, 1),
                '/' => (Tok::Slash, 1),
                '<' => (Tok::Lt, 1),
                '>' => (Tok::Gt, 1),
                '!' => (Tok::Not, 1),
                '&' => (Tok::And, 1),
                '|' => (Tok::Or, 1),
                '=' => {
                    return Err(syntax_error(
                        text,
                        start,
                        "`=` is not an operator here; compare with <, <=, > or >= (equality has no useful robustness)",
                    ))
                }
                _ if c.is_ascii_digit() || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit())) => {
                    let (value, len) = lex_number(text, &chars, i)?;
                    (Tok::Number(value), len)
                }
                _ if c.is_alphabetic() || c == '_' => {
                    let mut j = i;
                    while j < chars.len() && (chars[j].is_alphanumeric() || chars[j] == '_') {
                        j += 1;
                    }
                    let word: String = chars[i..j].iter().collect();
                    let tok = KEYWORDS
                        .iter()
                        .find(|(k, _)| *k == word)
                        .map(|(_, t)| t.clone())
                        .unwrap_or(Tok::Ident(word));
                    (tok, j - i)
                }
                _ => {
                    return Err(syntax_error(text, start, format!("unexpected character `{c}`")));
                }
            }
        };
        i += len;
        tokens.push(Token { tok, start, end: i });
    }
    tokens.push(Token { tok: Tok::Eof, start: chars.len(), end: chars.len() });
    Ok(tokens)
}

fn lex_number(text: &str, chars: &[char], start: usize) -> Result<(f64, usize)> {
    let mut j = start;
    let digits = |j: &mut usize| {
        while *j < chars.len() && chars[*j].is_ascii_digit() {
            *j += 1;
        }
    };
    digits(&mut j);
    if j < chars.len() && chars[j] == '.' {
        j += 1;
        digits(&mut j);
    }
    if j < chars.len() && (chars[j] == 'e' || chars[j] == 'E') {
        let mut k = j + 1;
        if k < chars.len() && (chars[k] == '+' || chars[k] == '-') {
            k += 1;
        }
        if k < chars.len() && chars[k].is_ascii_digit() {
            j = k;
            digits(&mut j);
        } else {
            return Err(syntax_error(text, j, "exponent of a number needs digits, as in 1e-3"));
        }
    }
    if j < chars.len() && (chars[j].is_alphabetic() || chars[j] == '_') {
        return Err(syntax_error(
            text,
            j,
            "a number runs into a name; put an operator between them (e.g. 2 * x)",
        ));
    }
    let literal: String = chars[start..j].iter().collect();
    let value: f64 = literal
        .parse()
        .map_err(|_| syntax_error(text, start, format!("`{literal}` is not a number")))?;
    if !value.is_finite() {
        return Err(syntax_error(text, start, format!("`{literal}` is too large for a 64-bit float")));
    }
    Ok((value, j - start))
}
