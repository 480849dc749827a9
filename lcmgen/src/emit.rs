//! Rust source for a checked [`TypeSet`].

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write;

use crate::ast::{ConstValue, Dim, Member, Primitive, Struct, TypeRef};
use crate::{Error, TypeSet};

const RUST_KEYWORDS: [&str; 38] = [
    "as", "async", "await", "break", "const", "continue", "dyn", "else", "enum", "extern", "false",
    "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref",
    "return", "static", "struct", "trait", "true", "type", "unsafe", "use", "where", "while",
    "abstract", "become", "box", "do",
];
const RUST_KEYWORDS_2: [&str; 9] = [
    "final", "macro", "override", "priv", "typeof", "unsized", "virtual", "yield", "try",
];
/// Keywords that cannot be raw identifiers.
const NOT_RAW: [&str; 5] = ["self", "Self", "super", "crate", "_"];

fn ident(name: &str) -> String {
    if RUST_KEYWORDS.contains(&name) || RUST_KEYWORDS_2.contains(&name) || name == "gen" {
        format!("r#{name}")
    } else {
        name.to_owned()
    }
}

/// `hand_pose_t` → `HandPoseT`.
pub fn rust_type_name(lcm_name: &str) -> String {
    let mut out = String::new();
    for part in lcm_name.split('_').filter(|p| !p.is_empty()) {
        let mut cs = part.chars();
        if let Some(c) = cs.next() {
            out.extend(c.to_uppercase());
            out.push_str(cs.as_str());
        }
    }
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, 'T');
    }
    out
}

fn module_name(part: &str) -> String {
    ident(part)
}

/// Rejects names that would not make valid, distinct Rust items.
pub(crate) fn check_names(set: &TypeSet) -> Result<(), Error> {
    let mut seen: HashMap<(String, String), &Struct> = HashMap::new();
    for s in &set.structs {
        let key = (s.package.clone(), rust_type_name(&s.name));
        if let Some(prev) = seen.insert(key.clone(), s) {
            return Err(Error::Syntax {
                file: s.file.clone(),
                line: s.line,
                message: format!(
                    "struct {} and {} (at {}:{}) both become Rust type {}",
                    s.name,
                    prev.name,
                    prev.file.display(),
                    prev.line,
                    key.1
                ),
            });
        }
        let type_name = rust_type_name(&s.name);
        for part in s
            .package
            .split('.')
            .chain(std::iter::once(type_name.as_str()))
            .chain(s.members.iter().map(|m| m.name.as_str()))
            .chain(s.consts.iter().map(|c| c.name.as_str()))
        {
            if NOT_RAW.contains(&part) {
                return Err(Error::Syntax {
                    file: s.file.clone(),
                    line: s.line,
                    message: format!("`{part}` cannot be a Rust identifier; rename it"),
                });
            }
        }
    }
    Ok(())
}

fn package_path(package: &str) -> Vec<String> {
    if package.is_empty() {
        Vec::new()
    } else {
        package.split('.').map(str::to_owned).collect()
    }
}

/// Path from a module at `depth` to the Rust type of `full_name`.
fn type_path(set: &TypeSet, full_name: &str, depth: usize) -> String {
    let s = set
        .get(full_name)
        .expect("TypeSet resolved every reference");
    let mut p = if depth == 0 {
        "self::".to_owned()
    } else {
        "super::".repeat(depth)
    };
    for part in package_path(&s.package) {
        p.push_str(&module_name(&part));
        p.push_str("::");
    }
    p.push_str(&rust_type_name(&s.name));
    p
}

struct Ctx<'a> {
    set: &'a TypeSet,
    depth: usize,
}

impl Ctx<'_> {
    fn scalar_type(&self, ty: &TypeRef) -> String {
        match ty {
            // Fully qualified: a user type may well be called `string` (Rust `String`).
            TypeRef::Primitive(Primitive::String) => "::std::string::String".to_owned(),
            TypeRef::Primitive(p) => p.rust_name().to_owned(),
            TypeRef::Struct(n) => type_path(self.set, n, self.depth),
        }
    }

    fn member_type(&self, m: &Member) -> String {
        let mut t = self.scalar_type(&m.ty);
        for _ in &m.dims {
            t = format!("::std::vec::Vec<{t}>");
        }
        t
    }
}

fn doc_attrs(out: &mut String, indent: &str, doc: &[String]) {
    for line in doc {
        let _ = writeln!(out, "{indent}#[doc = {:?}]", format!(" {line}"));
    }
}

/// Default value of a member: declared sizes filled, variable dimensions empty.
fn default_expr(dims: &[Dim]) -> String {
    match dims.first() {
        None => "::core::default::Default::default()".to_owned(),
        Some(Dim::Var { .. }) => "::std::vec::Vec::new()".to_owned(),
        Some(Dim::Const { size, .. }) => format!(
            "(0..{size}usize).map(|_| {}).collect()",
            default_expr(&dims[1..])
        ),
    }
}

fn encode_stmt(m: &Member, expr: &str, dims: &[Dim], level: usize, out: &mut String, indent: &str) {
    let field = &m.name;
    match dims.first() {
        None => match m.ty {
            TypeRef::Primitive(Primitive::String) => {
                let _ = writeln!(
                    out,
                    "{indent}::lcm::codec::encode_str(&{expr}, {field:?}, buf)?;"
                );
            }
            _ => {
                let _ = writeln!(out, "{indent}::lcm::Codec::encode_one(&{expr}, buf)?;");
            }
        },
        Some(d) => {
            let size = match d {
                Dim::Const { size, .. } => format!("{size}usize"),
                Dim::Var { member } => format!(
                    "::lcm::codec::encode_dim(self.{} as i64, {field:?})?",
                    ident(member)
                ),
            };
            let _ = writeln!(
                out,
                "{indent}::lcm::codec::check_len({field:?}, {expr}.len(), {size})?;"
            );
            let _ = writeln!(out, "{indent}for v{level} in {expr}.iter() {{");
            encode_stmt(
                m,
                &format!("(*v{level})"),
                &dims[1..],
                level + 1,
                out,
                &format!("{indent}    "),
            );
            let _ = writeln!(out, "{indent}}}");
        }
    }
}

fn decode_expr(ctx: &Ctx<'_>, m: &Member, dims: &[Dim], level: usize) -> String {
    match dims.first() {
        None => format!(
            "<{} as ::lcm::Codec>::decode_one(r)?",
            ctx.scalar_type(&m.ty)
        ),
        Some(d) => {
            let size = match d {
                Dim::Const { size, .. } => format!("{size}usize"),
                Dim::Var { member } => {
                    format!("::lcm::codec::decode_dim(f_{member} as i64, {:?})?", m.name)
                }
            };
            format!(
                "{{ let n{level} = {size}; r.elements(n{level}, {:?})?; let mut a{level} = ::std::vec::Vec::with_capacity(r.capacity_hint(n{level})); for _ in 0..n{level} {{ a{level}.push({}); }} a{level} }}",
                m.name,
                decode_expr(ctx, m, &dims[1..], level + 1)
            )
        }
    }
}

fn random_expr(ctx: &Ctx<'_>, m: &Member, dims: &[Dim]) -> String {
    match dims.first() {
        None => match &m.ty {
            TypeRef::Primitive(_) => format!(
                "<{} as ::lcm::Random>::random(rng, depth)",
                ctx.scalar_type(&m.ty)
            ),
            TypeRef::Struct(_) => format!(
                "<{} as ::lcm::Random>::random(rng, depth.saturating_sub(1))",
                ctx.scalar_type(&m.ty)
            ),
        },
        Some(d) => {
            let size = match d {
                Dim::Const { size, .. } => format!("{size}usize"),
                Dim::Var { member } => format!("(f_{member} as usize)"),
            };
            format!(
                "(0..{size}).map(|_| {}).collect()",
                random_expr(ctx, m, &dims[1..])
            )
        }
    }
}

fn emit_struct(ctx: &Ctx<'_>, s: &Struct, out: &mut String, ind: &str) {
    let name = rust_type_name(&s.name);
    let full = s.full_name();
    let i2 = format!("{ind}    ");
    let i3 = format!("{ind}        ");
    let mut doc = s.doc.clone();
    if !doc.is_empty() {
        doc.push(String::new());
    }
    doc.push(format!("LCM type `{full}` ({}:{}).", file_name(s), s.line));
    doc_attrs(out, ind, &doc);
    let _ = writeln!(out, "{ind}#[derive(Debug, Clone, PartialEq)]");
    let _ = writeln!(out, "{ind}pub struct {name} {{");
    for m in &s.members {
        doc_attrs(out, &i2, &m.doc);
        let _ = writeln!(out, "{i2}pub {}: {},", ident(&m.name), ctx.member_type(m));
    }
    let _ = writeln!(out, "{ind}}}\n");

    if !s.consts.is_empty() {
        // Constants keep their `.lcm` names (lower case is legal there, e.g. `dim`).
        let _ = writeln!(out, "{ind}#[allow(non_upper_case_globals)]");
        let _ = writeln!(out, "{ind}impl {name} {{");
    }
    for c in &s.consts {
        doc_attrs(out, &i2, &c.doc);
        let v = match c.value {
            ConstValue::Int(v) => format!("{v}"),
            ConstValue::Float(v) if c.ty == Primitive::Float => format!("{:?}", v as f32),
            ConstValue::Float(v) => format!("{v:?}"),
        };
        let _ = writeln!(
            out,
            "{i2}pub const {}: {} = {v};",
            ident(&c.name),
            c.ty.rust_name()
        );
    }
    if !s.consts.is_empty() {
        let _ = writeln!(out, "{ind}}}\n");
    }

    let _ = writeln!(out, "{ind}impl ::core::default::Default for {name} {{");
    let _ = writeln!(out, "{i2}fn default() -> Self {{");
    let _ = writeln!(out, "{i3}Self {{");
    for m in &s.members {
        let _ = writeln!(
            out,
            "{i3}    {}: {},",
            ident(&m.name),
            default_expr(&m.dims)
        );
    }
    let _ = writeln!(out, "{i3}}}\n{i2}}}\n{ind}}}\n");

    let _ = writeln!(out, "{ind}impl ::lcm::Codec for {name} {{");
    let _ = writeln!(out, "{i2}fn encode_one(&self, buf: &mut ::std::vec::Vec<u8>) -> ::core::result::Result<(), ::lcm::EncodeError> {{");
    for m in &s.members {
        encode_stmt(m, &format!("self.{}", ident(&m.name)), &m.dims, 0, out, &i3);
    }
    let _ = writeln!(
        out,
        "{i3}let _ = buf;\n{i3}::core::result::Result::Ok(())\n{i2}}}\n"
    );
    let _ = writeln!(out, "{i2}fn decode_one(r: &mut ::lcm::codec::Reader<'_>) -> ::core::result::Result<Self, ::lcm::DecodeError> {{");
    let _ = writeln!(out, "{i3}r.enter()?;");
    for m in &s.members {
        let _ = writeln!(
            out,
            "{i3}let f_{} = {};",
            m.name,
            decode_expr(ctx, m, &m.dims, 0)
        );
    }
    let _ = writeln!(out, "{i3}r.leave();");
    let _ = writeln!(out, "{i3}::core::result::Result::Ok(Self {{");
    for m in &s.members {
        let _ = writeln!(out, "{i3}    {}: f_{},", ident(&m.name), m.name);
    }
    let _ = writeln!(out, "{i3}}})\n{i2}}}\n{ind}}}\n");

    let _ = writeln!(out, "{ind}impl ::lcm::Message for {name} {{");
    let _ = writeln!(
        out,
        "{i2}const FINGERPRINT: u64 = {:#018x};",
        ctx.set.fingerprint(&full)
    );
    let _ = writeln!(out, "{i2}const TYPE_NAME: &'static str = {full:?};");
    let _ = writeln!(out, "{ind}}}\n");

    // Length members are drawn small (and 0 once the depth is spent) so arrays agree with them.
    let lengths: Vec<&str> = s
        .members
        .iter()
        .flat_map(|m| m.dims.iter())
        .filter_map(|d| match d {
            Dim::Var { member } => Some(member.as_str()),
            Dim::Const { .. } => None,
        })
        .collect();
    let _ = writeln!(out, "{ind}impl ::lcm::Random for {name} {{");
    let _ = writeln!(
        out,
        "{i2}fn random(rng: &mut ::lcm::SplitMix64, depth: u32) -> Self {{"
    );
    for m in &s.members {
        let e = if lengths.contains(&m.name.as_str()) {
            format!(
                "::lcm::random::random_len(rng, depth) as {}",
                ctx.scalar_type(&m.ty)
            )
        } else {
            random_expr(ctx, m, &m.dims)
        };
        let _ = writeln!(out, "{i3}let f_{} = {e};", m.name);
    }
    let _ = writeln!(out, "{i3}let _ = (rng, depth);");
    let _ = writeln!(out, "{i3}Self {{");
    for m in &s.members {
        let _ = writeln!(out, "{i3}    {}: f_{},", ident(&m.name), m.name);
    }
    let _ = writeln!(out, "{i3}}}\n{i2}}}\n{ind}}}\n");
}

fn file_name(s: &Struct) -> String {
    s.file
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[derive(Default)]
struct ModTree<'a> {
    structs: Vec<&'a Struct>,
    children: BTreeMap<String, ModTree<'a>>,
}

fn emit_tree(set: &TypeSet, tree: &ModTree<'_>, depth: usize, out: &mut String) {
    let ind = "    ".repeat(depth);
    let ctx = Ctx { set, depth };
    for s in &tree.structs {
        emit_struct(&ctx, s, out, &ind);
    }
    for (name, child) in &tree.children {
        let _ = writeln!(out, "{ind}/// LCM package module.");
        let _ = writeln!(out, "{ind}pub mod {} {{", module_name(name));
        emit_tree(set, child, depth + 1, out);
        let _ = writeln!(out, "{ind}}}");
    }
}

pub(crate) fn emit(set: &TypeSet) -> String {
    let mut root = ModTree::default();
    for s in &set.structs {
        let mut node = &mut root;
        for part in package_path(&s.package) {
            node = node.children.entry(part).or_default();
        }
        node.structs.push(s);
    }
    let mut out = String::from("// @generated by lcmgen from .lcm files: edit those, not this.\n");
    emit_tree(set, &root, 0, &mut out);
    emit_registry(set, &mut out);
    out
}

/// Name-based access to every type of the set, for tools (decode any channel by fingerprint)
/// and conformance tests (drive every type from one loop).
fn emit_registry(set: &TypeSet, out: &mut String) {
    out.push_str("/// Every type of this set: (LCM name, fingerprint).\n");
    out.push_str("pub const TYPES: &[(&str, u64)] = &[\n");
    for s in &set.structs {
        let _ = writeln!(
            out,
            "    ({:?}, {:#018x}),",
            s.full_name(),
            set.fingerprint(&s.full_name())
        );
    }
    out.push_str("];\n\n");
    out.push_str("/// Decodes `bytes` (with fingerprint) as the type named `name` and encodes the value again.\n");
    out.push_str("/// `None` for an unknown name.\n");
    out.push_str("pub fn reencode(name: &str, bytes: &[u8]) -> ::core::option::Option<::core::result::Result<::std::vec::Vec<u8>, ::lcm::Error>> {\n");
    out.push_str("    fn re<T: ::lcm::Message>(bytes: &[u8]) -> ::core::result::Result<::std::vec::Vec<u8>, ::lcm::Error> {\n");
    out.push_str("        let v = T::decode(bytes).map_err(::lcm::Error::Decode)?;\n        ::core::result::Result::Ok(v.encode()?)\n    }\n");
    name_match(set, out, |t| format!("re::<{t}>(bytes)"));
    out.push('\n');
    out.push_str(
        "/// A random valid message of the type named `name`, encoded with fingerprint.\n",
    );
    out.push_str("pub fn random_encoded(name: &str, seed: u64, depth: u32) -> ::core::option::Option<::core::result::Result<::std::vec::Vec<u8>, ::lcm::EncodeError>> {\n");
    out.push_str("    fn rnd<T: ::lcm::Message + ::lcm::Random>(seed: u64, depth: u32) -> ::core::result::Result<::std::vec::Vec<u8>, ::lcm::EncodeError> {\n");
    out.push_str("        ::lcm::Message::encode(&<T as ::lcm::Random>::random(&mut ::lcm::SplitMix64::new(seed), depth))\n    }\n");
    name_match(set, out, |t| format!("rnd::<{t}>(seed, depth)"));
}

/// The body of a registry function: `call(rust_type)` for the type named `name`, else `None`.
fn name_match(set: &TypeSet, out: &mut String, call: impl Fn(&str) -> String) {
    out.push_str("    ::core::option::Option::Some(match name {\n");
    for s in &set.structs {
        let t = type_path(set, &s.full_name(), 0);
        let _ = writeln!(out, "        {:?} => {},", s.full_name(), call(&t));
    }
    out.push_str("        _ => return ::core::option::Option::None,\n    })\n}\n");
}
