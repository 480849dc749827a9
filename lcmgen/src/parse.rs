//! A parser for the `.lcm` language as lcm-gen 1.3–1.5 accepts it.

use std::path::{Path, PathBuf};

use crate::ast::{Const, ConstValue, Dim, Member, Primitive, Struct, TypeRef};
use crate::Error;

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    /// Identifiers, possibly dotted (`pkg.type_t`).
    Ident(String),
    /// Numeric literals as written (sign included).
    Number(String),
    Punct(char),
    Eof,
}

#[derive(Debug, Clone)]
struct Token {
    tok: Tok,
    line: usize,
    /// Comments between the previous token and this one: (line, text).
    comments: Vec<(usize, String)>,
}

fn lex(file: &Path, src: &str) -> Result<Vec<Token>, Error> {
    let err = |line: usize, message: String| Error::Syntax {
        file: file.to_owned(),
        line,
        message,
    };
    let chars: Vec<char> = src.chars().collect();
    let mut i = 0;
    let mut line = 1;
    let mut out = Vec::new();
    let mut comments = Vec::new();
    while i < chars.len() {
        let c = chars[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_whitespace() {
            i += 1;
        } else if c == '/' && chars.get(i + 1) == Some(&'/') {
            let start = i + 2;
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
            let text: String = chars[start..i].iter().collect();
            comments.push((line, text.trim_start_matches('/').trim().to_owned()));
        } else if c == '/' && chars.get(i + 1) == Some(&'*') {
            let start_line = line;
            let start = i + 2;
            i += 2;
            loop {
                if i + 1 >= chars.len() {
                    return Err(err(start_line, "unterminated /* comment".into()));
                }
                if chars[i] == '*' && chars[i + 1] == '/' {
                    break;
                }
                if chars[i] == '\n' {
                    line += 1;
                }
                i += 1;
            }
            let text: String = chars[start..i].iter().collect();
            i += 2;
            for l in text.lines() {
                let l = l.trim().trim_start_matches('*').trim();
                if !l.is_empty() {
                    comments.push((start_line, l.to_owned()));
                }
            }
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len()
                && (chars[i].is_ascii_alphanumeric() || chars[i] == '_' || chars[i] == '.')
            {
                i += 1;
            }
            out.push(Token {
                tok: Tok::Ident(chars[start..i].iter().collect()),
                line,
                comments: std::mem::take(&mut comments),
            });
        } else if c.is_ascii_digit()
            || ((c == '-' || c == '+' || c == '.')
                && chars
                    .get(i + 1)
                    .is_some_and(|d| d.is_ascii_digit() || *d == '.'))
        {
            let start = i;
            i += 1;
            while i < chars.len()
                && (chars[i].is_ascii_alphanumeric()
                    || chars[i] == '.'
                    || ((chars[i] == '-' || chars[i] == '+')
                        && matches!(chars[i - 1], 'e' | 'E')
                        && !chars[start..i].iter().any(|c| *c == 'x' || *c == 'X')))
            {
                i += 1;
            }
            out.push(Token {
                tok: Tok::Number(chars[start..i].iter().collect()),
                line,
                comments: std::mem::take(&mut comments),
            });
        } else if "{}[];,=".contains(c) {
            out.push(Token {
                tok: Tok::Punct(c),
                line,
                comments: std::mem::take(&mut comments),
            });
            i += 1;
        } else {
            return Err(err(line, format!("unexpected character {c:?}")));
        }
    }
    out.push(Token {
        tok: Tok::Eof,
        line,
        comments,
    });
    Ok(out)
}

struct Parser<'a> {
    file: &'a Path,
    toks: Vec<Token>,
    pos: usize,
}

const KEYWORDS: [&str; 4] = ["package", "struct", "const", "enum"];

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl<'a> Parser<'a> {
    fn peek(&self) -> &Token {
        &self.toks[self.pos]
    }

    fn next(&mut self) -> Token {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }

    fn error<T>(&self, line: usize, message: impl Into<String>) -> Result<T, Error> {
        Err(Error::Syntax {
            file: self.file.to_owned(),
            line,
            message: message.into(),
        })
    }

    fn describe(t: &Tok) -> String {
        match t {
            Tok::Ident(s) => format!("`{s}`"),
            Tok::Number(s) => format!("number `{s}`"),
            Tok::Punct(c) => format!("`{c}`"),
            Tok::Eof => "end of file".into(),
        }
    }

    fn expect_punct(&mut self, c: char, context: &str) -> Result<Token, Error> {
        let t = self.next();
        if t.tok == Tok::Punct(c) {
            Ok(t)
        } else {
            self.error(
                t.line,
                format!("expected `{c}` {context}, found {}", Self::describe(&t.tok)),
            )
        }
    }

    /// A plain identifier (no dots) that is not a keyword.
    fn expect_name(&mut self, what: &str) -> Result<(String, Token), Error> {
        let t = self.next();
        match &t.tok {
            Tok::Ident(s) if is_identifier(s) => Ok((s.clone(), t.clone())),
            other => self.error(
                t.line,
                format!("expected {what}, found {}", Self::describe(other)),
            ),
        }
    }

    fn doc(t: &Token) -> Vec<String> {
        t.comments.iter().map(|(_, c)| c.clone()).collect()
    }

    /// Comments that start on `line` belong to the item just finished (trailing comments).
    fn take_trailing(&mut self, line: usize) -> Vec<String> {
        let t = &mut self.toks[self.pos];
        let (same, rest): (Vec<_>, Vec<_>) = t.comments.drain(..).partition(|(l, _)| *l == line);
        t.comments = rest;
        same.into_iter().map(|(_, c)| c).collect()
    }

    fn parse_file(&mut self) -> Result<Vec<Struct>, Error> {
        let mut package = String::new();
        let mut structs = Vec::new();
        loop {
            let t = self.next();
            match &t.tok {
                Tok::Eof => break,
                Tok::Ident(k) if k == "package" => {
                    // As lcm-gen: a package statement applies to the structs after it.
                    let p = self.next();
                    match &p.tok {
                        Tok::Ident(s) if s.split('.').all(is_identifier) => package = s.clone(),
                        other => {
                            return self.error(
                                p.line,
                                format!("expected a package name, found {}", Self::describe(other)),
                            )
                        }
                    }
                    self.expect_punct(';', "after the package name")?;
                }
                Tok::Ident(k) if k == "struct" => {
                    let s = self.parse_struct(&package, &t)?;
                    structs.push(s);
                }
                Tok::Ident(k) if k == "enum" => {
                    return self.error(t.line, "`enum` is deprecated in LCM and not supported; use int8_t/int32_t constants");
                }
                other => {
                    return self.error(
                        t.line,
                        format!(
                            "expected `package` or `struct`, found {}",
                            Self::describe(other)
                        ),
                    )
                }
            }
        }
        Ok(structs)
    }

    fn parse_struct(&mut self, package: &str, kw: &Token) -> Result<Struct, Error> {
        let t = self.next();
        // `struct pkg.name_t` names its own package, as lcm-gen allows.
        let (package, name) = match &t.tok {
            Tok::Ident(n) if n.split('.').all(is_identifier) => match n.rsplit_once('.') {
                Some((p, n)) => (p.to_owned(), n.to_owned()),
                None => (package.to_owned(), n.clone()),
            },
            other => {
                return self.error(
                    t.line,
                    format!("expected a struct name, found {}", Self::describe(other)),
                )
            }
        };
        self.expect_punct('{', "after the struct name")?;
        let mut s = Struct {
            package,
            name,
            members: Vec::new(),
            consts: Vec::new(),
            doc: Self::doc(kw),
            file: self.file.to_owned(),
            line: kw.line,
        };
        loop {
            let t = self.peek().clone();
            match &t.tok {
                Tok::Punct('}') => {
                    self.next();
                    if self.peek().tok == Tok::Punct(';') {
                        let l = self.peek().line;
                        return self.error(l, "`;` after a struct's `}`: lcm-gen rejects it");
                    }
                    break;
                }
                Tok::Ident(k) if k == "const" => {
                    self.next();
                    self.parse_const(&mut s, &t)?;
                }
                Tok::Ident(_) => {
                    self.next();
                    self.parse_member(&mut s, &t)?;
                }
                other => {
                    return self.error(
                        t.line,
                        format!(
                            "expected a member, `const` or `}}` in struct {}, found {}",
                            s.name,
                            Self::describe(other)
                        ),
                    )
                }
            }
        }
        Ok(s)
    }

    fn check_unique(&self, s: &Struct, name: &str, line: usize) -> Result<(), Error> {
        if s.members.iter().any(|m| m.name == name) || s.consts.iter().any(|c| c.name == name) {
            return self.error(
                line,
                format!("`{name}` is declared twice in struct {}", s.name),
            );
        }
        Ok(())
    }

    fn parse_const(&mut self, s: &mut Struct, kw: &Token) -> Result<(), Error> {
        let t = self.next();
        let ty = match &t.tok {
            Tok::Ident(n) => match Primitive::from_lcm(n) {
                // lcm-gen accepts only the numeric types other than byte here.
                Some(p)
                    if !matches!(p, Primitive::String | Primitive::Boolean | Primitive::Byte) =>
                {
                    p
                }
                _ => {
                    return self.error(
                        t.line,
                        format!("constants must have a numeric primitive type, not `{n}`"),
                    )
                }
            },
            other => {
                return self.error(
                    t.line,
                    format!("expected a constant type, found {}", Self::describe(other)),
                )
            }
        };
        let first = s.consts.len();
        loop {
            let (name, nt) = self.expect_name("a constant name")?;
            self.check_unique(s, &name, nt.line)?;
            self.expect_punct('=', "after the constant name")?;
            let v = self.next();
            let text = match &v.tok {
                Tok::Number(n) => n.clone(),
                other => {
                    return self.error(
                        v.line,
                        format!("expected a number, found {}", Self::describe(other)),
                    )
                }
            };
            let value = parse_const_value(ty, &text)
                .or_else(|m| self.error(v.line, format!("constant {name}: {m}")))?;
            s.consts.push(Const {
                name,
                ty,
                value,
                text,
                doc: if s.consts.len() == first {
                    Self::doc(kw)
                } else {
                    Self::doc(&nt)
                },
                line: nt.line,
            });
            let sep = self.next();
            match sep.tok {
                Tok::Punct(',') => continue,
                Tok::Punct(';') => {
                    let trailing = self.take_trailing(sep.line);
                    for c in &mut s.consts[first..] {
                        c.doc.extend(trailing.iter().cloned());
                    }
                    return Ok(());
                }
                ref other => {
                    return self.error(
                        sep.line,
                        format!(
                            "expected `,` or `;` after a constant, found {}",
                            Self::describe(other)
                        ),
                    )
                }
            }
        }
    }

    fn parse_member(&mut self, s: &mut Struct, type_tok: &Token) -> Result<(), Error> {
        let type_name = match &type_tok.tok {
            Tok::Ident(n) => n.clone(),
            _ => unreachable!("caller checked for an identifier"),
        };
        if KEYWORDS.contains(&type_name.as_str()) || !type_name.split('.').all(is_identifier) {
            return self.error(type_tok.line, format!("`{type_name}` is not a type name"));
        }
        let ty = match Primitive::from_lcm(&type_name) {
            Some(p) => TypeRef::Primitive(p),
            // Resolved to a fully qualified name later, when all files are known.
            None => TypeRef::Struct(type_name),
        };
        let first = s.members.len();
        loop {
            let (name, nt) = self.expect_name("a member name")?;
            self.check_unique(s, &name, nt.line)?;
            let mut dims = Vec::new();
            while self.peek().tok == Tok::Punct('[') {
                self.next();
                let d = self.next();
                let dim = match &d.tok {
                    Tok::Number(n) => match parse_size(n) {
                        Some(size) => Dim::Const { size, text: n.clone() },
                        None => return self.error(d.line, format!("array size `{n}` must be a positive decimal (no leading zero) or hex integer")),
                    },
                    // LCM 1.5: a constant declared before the array is a fixed size; lcm-gen
                    // 1.5 hashes (and writes into every backend) the constant's value as
                    // written, so `[dim]` with `dim = 10` is exactly `[10]`.
                    Tok::Ident(m) if s.consts.iter().any(|c| &c.name == m) => {
                        let c = s.consts.iter().find(|c| &c.name == m).expect("just found");
                        match c.value {
                            ConstValue::Int(v) if c.ty.is_integer() => {
                                // lcm-gen 1.5 takes zero and negative constants and emits code
                                // that cannot run; a literal size must be positive, so must this.
                                match usize::try_from(v).ok().filter(|v| *v > 0) {
                                    Some(size) => Dim::Const { size, text: c.text.clone() },
                                    None => return self.error(d.line, format!("array size `{m}` of `{name}` is the constant {v}; an array size must be positive")),
                                }
                            }
                            _ => return self.error(d.line, format!("array size `{m}` of `{name}` is a {} constant; it must be an integer", c.ty.lcm_name())),
                        }
                    }
                    Tok::Ident(m) => {
                        let ok = s.members.iter().any(|x| {
                            &x.name == m
                                && x.dims.is_empty()
                                && matches!(x.ty, TypeRef::Primitive(p) if p.is_integer())
                        });
                        if !ok {
                            return self.error(
                                d.line,
                                format!("array size `{m}` of `{name}` must be an integer member or an integer constant declared before it"),
                            );
                        }
                        Dim::Var { member: m.clone() }
                    }
                    other => {
                        return self.error(
                            d.line,
                            format!("expected an array size, found {}", Self::describe(other)),
                        )
                    }
                };
                dims.push(dim);
                self.expect_punct(']', "after the array size")?;
            }
            s.members.push(Member {
                name,
                ty: ty.clone(),
                dims,
                doc: if s.members.len() == first {
                    Self::doc(type_tok)
                } else {
                    Self::doc(&nt)
                },
                line: nt.line,
            });
            let sep = self.next();
            match sep.tok {
                Tok::Punct(',') => continue,
                Tok::Punct(';') => {
                    let trailing = self.take_trailing(sep.line);
                    for m in &mut s.members[first..] {
                        m.doc.extend(trailing.iter().cloned());
                    }
                    return Ok(());
                }
                ref other => {
                    return self.error(
                        sep.line,
                        format!(
                            "expected `,` or `;` after member `{}`, found {}",
                            s.members[s.members.len() - 1].name,
                            Self::describe(other)
                        ),
                    )
                }
            }
        }
    }
}

fn parse_const_value(ty: Primitive, text: &str) -> Result<ConstValue, String> {
    if text.starts_with('+') {
        return Err(format!(
            "`{text}` is not an integer or number (lcm-gen rejects a leading +)"
        ));
    }
    match ty {
        Primitive::Float | Primitive::Double => {
            let v: f64 = text
                .parse()
                .map_err(|_| format!("`{text}` is not a number"))?;
            if !v.is_finite() || (ty == Primitive::Float && !(v as f32).is_finite()) {
                return Err(format!("`{text}` is out of range for {}", ty.lcm_name()));
            }
            Ok(ConstValue::Float(v))
        }
        _ => {
            let (neg, body) = match text.strip_prefix('-') {
                Some(b) => (true, b),
                None => (false, text),
            };
            // lcm-gen copies the text into C and Java, where a leading 0 means octal (and
            // Python 3 rejects it): refuse the ambiguity.
            if body.len() > 1
                && body.starts_with('0')
                && !body.starts_with("0x")
                && !body.starts_with("0X")
            {
                return Err(format!(
                    "`{text}` has a leading zero, which C and Java read as octal"
                ));
            }
            let mag =
                if let Some(h) = body.strip_prefix("0x").or_else(|| body.strip_prefix("0X")) {
                    i128::from_str_radix(h, 16)
                } else {
                    body.parse::<i128>()
                }
                .map_err(|_| format!("`{text}` is not an integer"))?;
            let v = if neg { -mag } else { mag };
            let (lo, hi): (i128, i128) = match ty {
                Primitive::Int8 => (i8::MIN.into(), i8::MAX.into()),
                Primitive::Int16 => (i16::MIN.into(), i16::MAX.into()),
                Primitive::Int32 => (i32::MIN.into(), i32::MAX.into()),
                Primitive::Byte => (0, 255),
                _ => (i64::MIN.into(), i64::MAX.into()),
            };
            if v < lo || v > hi {
                return Err(format!("`{text}` is out of range for {}", ty.lcm_name()));
            }
            Ok(ConstValue::Int(v as i64))
        }
    }
}

/// An array size as lcm-gen accepts it and C, Java and Python all read the same way.
fn parse_size(text: &str) -> Option<usize> {
    let v = if let Some(h) = text.strip_prefix("0x").or_else(|| text.strip_prefix("0X")) {
        usize::from_str_radix(h, 16).ok()?
    } else if text.starts_with('0') || !text.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    } else {
        text.parse().ok()?
    };
    (v > 0).then_some(v)
}

/// Parses one `.lcm` source; struct member types are left as written.
pub fn parse_source(file: &Path, src: &str) -> Result<Vec<Struct>, Error> {
    let toks = lex(file, src)?;
    let mut p = Parser { file, toks, pos: 0 };
    p.parse_file()
}

/// Reads and parses one `.lcm` file.
pub fn parse_file(path: &Path) -> Result<Vec<Struct>, Error> {
    let src = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: PathBuf::from(path),
        source: e,
    })?;
    parse_source(path, &src)
}
