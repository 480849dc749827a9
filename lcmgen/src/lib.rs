//! `lcmgen`: the `.lcm` language to Rust, with lcm-gen's fingerprints and wire format.
//!
//! Use it from a build script:
//!
//! ```text
//! // build.rs
//! fn main() { lcmgen::build_script(&["lcm"], "lcmtypes.rs"); }
//! // lib.rs
//! include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));
//! ```
//!
//! Naming: one Rust module per LCM package (dotted packages nest), struct names in
//! UpperCamelCase of the LCM name (`hand_pose_t` → `HandPoseT`), fields keep their LCM names
//! (Rust keywords become raw identifiers, `type` → `r#type`), constants become associated
//! consts. Arrays of every kind are `Vec`s; encoding checks their lengths against the declared
//! sizes. A type may refer to types from other files given to the same run.

pub mod ast;
mod emit;
pub mod hash;
mod parse;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

pub use ast::{Const, ConstValue, Dim, Member, Primitive, Struct, TypeRef};
pub use emit::rust_type_name;

/// A problem in the `.lcm` input; `Display` is `file:line: message`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}:{line}: {message}", file.display())]
    Syntax {
        file: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A checked set of LCM types: every reference resolved, no duplicates, no infinite types.
#[derive(Debug, Clone)]
pub struct TypeSet {
    /// In input order.
    pub structs: Vec<Struct>,
    by_name: HashMap<String, Struct>,
}

impl TypeSet {
    /// Parses the given `.lcm` files (directories are searched for `*.lcm`, sorted).
    pub fn from_paths<P: AsRef<Path>>(paths: &[P]) -> Result<TypeSet, Error> {
        let mut structs = Vec::new();
        for f in lcm_files(paths)? {
            structs.extend(parse::parse_file(&f)?);
        }
        TypeSet::new(structs)
    }

    /// Parses one source text (for tests and tools).
    pub fn from_source(file: &Path, src: &str) -> Result<TypeSet, Error> {
        TypeSet::new(parse::parse_source(file, src)?)
    }

    fn new(mut structs: Vec<Struct>) -> Result<TypeSet, Error> {
        let err = |s: &Struct, line: usize, message: String| Error::Syntax {
            file: s.file.clone(),
            line,
            message,
        };
        let mut by_name: HashMap<String, Struct> = HashMap::new();
        for s in &structs {
            if let Some(prev) = by_name.get(&s.full_name()) {
                return Err(err(
                    s,
                    s.line,
                    format!(
                        "struct {} is already defined at {}:{}",
                        s.full_name(),
                        prev.file.display(),
                        prev.line
                    ),
                ));
            }
            by_name.insert(s.full_name(), s.clone());
        }
        // Resolve member types: unqualified names are in the struct's own package.
        for s in &mut structs {
            for m in &mut s.members {
                if let TypeRef::Struct(n) = &m.ty {
                    let full = if n.contains('.') || s.package.is_empty() {
                        n.clone()
                    } else {
                        format!("{}.{}", s.package, n)
                    };
                    if !by_name.contains_key(&full) {
                        return Err(Error::Syntax {
                            file: s.file.clone(),
                            line: m.line,
                            message: format!(
                                "unknown type `{n}` of member `{}` (looked for {full})",
                                m.name
                            ),
                        });
                    }
                    m.ty = TypeRef::Struct(full);
                }
            }
        }
        by_name = structs.iter().map(|s| (s.full_name(), s.clone())).collect();
        let set = TypeSet { structs, by_name };
        set.check_finite()?;
        emit::check_names(&set)?;
        Ok(set)
    }

    /// A struct that contains itself through scalar or fixed-size members would be infinite.
    fn check_finite(&self) -> Result<(), Error> {
        let mut done = HashSet::new();
        for s in &self.structs {
            self.visit_by_value(&s.full_name(), &mut Vec::new(), &mut done)?;
        }
        Ok(())
    }

    fn visit_by_value(
        &self,
        name: &str,
        stack: &mut Vec<String>,
        done: &mut HashSet<String>,
    ) -> Result<(), Error> {
        if done.contains(name) {
            return Ok(());
        }
        stack.push(name.to_owned());
        let s = &self.by_name[name];
        for m in &s.members {
            let TypeRef::Struct(child) = &m.ty else {
                continue;
            };
            if m.dims.iter().any(|d| matches!(d, Dim::Var { .. })) {
                continue;
            }
            if stack.contains(child) {
                return Err(Error::Syntax {
                    file: s.file.clone(),
                    line: m.line,
                    message: format!(
                        "member `{}` makes {child} contain itself by value ({} -> {child}): \
                         the type would be infinite; use a variable-length array",
                        m.name,
                        stack.join(" -> ")
                    ),
                });
            }
            self.visit_by_value(child, stack, done)?;
        }
        stack.pop();
        done.insert(name.to_owned());
        Ok(())
    }

    pub fn get(&self, full_name: &str) -> Option<&Struct> {
        self.by_name.get(full_name)
    }

    /// lcm-gen's fingerprint of a type of this set.
    pub fn fingerprint(&self, full_name: &str) -> u64 {
        hash::fingerprint(full_name, &self.by_name)
    }

    /// The Rust source of all types: modules per package, relative paths between them.
    pub fn to_rust(&self) -> String {
        emit::emit(self)
    }
}

fn lcm_files<P: AsRef<Path>>(paths: &[P]) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    for p in paths {
        let p = p.as_ref();
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|e| Error::Io {
                path: p.to_owned(),
                source: e,
            })?;
            let mut files: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "lcm"))
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.to_owned());
        }
    }
    Ok(out)
}

/// For build scripts: generates `OUT_DIR/<out_name>` from the `.lcm` files or directories in
/// `inputs` (relative to the crate), declares rerun-if-changed for them, and on any error prints
/// `file:line: message` and fails the build.
pub fn build_script<P: AsRef<Path>>(inputs: &[P], out_name: &str) {
    if let Err(e) = try_build_script(inputs, out_name) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn try_build_script<P: AsRef<Path>>(inputs: &[P], out_name: &str) -> Result<(), Error> {
    for p in inputs {
        println!("cargo:rerun-if-changed={}", p.as_ref().display());
    }
    for f in lcm_files(inputs)? {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let out_dir = std::env::var_os("OUT_DIR")
        .map(PathBuf::from)
        .ok_or_else(|| Error::Io {
            path: PathBuf::from("OUT_DIR"),
            source: std::io::Error::other("OUT_DIR is not set: call build_script from build.rs"),
        })?;
    generate(inputs, &out_dir.join(out_name)).map(|_| ())
}

/// Parses `inputs` (files, or directories searched for `*.lcm`) and writes the Rust source to
/// `out`. Returns the checked types.
pub fn generate<P: AsRef<Path>>(inputs: &[P], out: &Path) -> Result<TypeSet, Error> {
    let set = TypeSet::from_paths(inputs)?;
    std::fs::write(out, set.to_rust()).map_err(|e| Error::Io {
        path: out.to_owned(),
        source: e,
    })?;
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(src: &str) -> Result<TypeSet, Error> {
        TypeSet::from_source(Path::new("t.lcm"), src)
    }

    fn err(src: &str) -> String {
        parse(src).expect_err("must be refused").to_string()
    }

    #[test]
    fn errors_name_file_and_line() {
        assert_eq!(
            err("package p;\nstruct a_t {\n  int32_t x\n}\n"),
            "t.lcm:4: expected `,` or `;` after member `x`, found `}`"
        );
        assert!(err("struct a_t {\n double v[n];\n int32_t n;\n}")
            .starts_with("t.lcm:2: array size `n`"));
        assert!(err("struct a_t {\n  foo_t f;\n}").starts_with("t.lcm:2: unknown type `foo_t`"));
        assert!(err("struct a_t { int8_t x; int8_t x; }").contains("declared twice"));
        assert!(err("struct a_t { const int8_t X = 300; }").contains("out of range"));
        assert!(err("struct a_t { const byte X = 3; }").contains("numeric primitive"));
        assert!(err("struct a_t { const string X = 3; }").contains("numeric primitive"));
        assert!(err("struct a_t { int8_t x[0]; }").contains("positive decimal"));
        assert!(err("struct a_t { int8_t x; }\nstruct a_t { int8_t y; }")
            .starts_with("t.lcm:2: struct a_t is already defined"));
        assert!(err("struct a_t { b_t b; }\nstruct b_t { a_t a[2]; }")
            .contains("contain itself by value"));
        assert!(err("struct a_t { a_t a; }").contains("contain itself by value"));
        assert!(err("/* open").contains("unterminated"));
        assert!(err("enum e { A, B };").contains("enum"));
        assert!(err("struct a_t { int8_t self; }").contains("cannot be a Rust identifier"));
        assert!(err("struct self { int8_t x; }").contains("cannot be a Rust identifier"));
        assert!(
            err("struct a_t { const int8_t super = 1; }").contains("cannot be a Rust identifier")
        );
        assert!(err("struct a_t { int8_t x; };").contains("lcm-gen rejects it"));
        assert!(err("struct a_t { const int8_t X = +5; }").contains("not an integer"));
        assert!(err("struct a_t { const int8_t X = 010; }").contains("leading zero"));
        assert!(err("struct a_t { int8_t x[010]; }").contains("positive decimal"));
        assert!(err("struct a_t { int8_t x; } package;").contains("package name"));
        assert!(
            err("struct a_t { int8_t x; }\n\n   $").starts_with("t.lcm:3: unexpected character")
        );
    }

    #[test]
    fn grammar_and_docs() {
        let set = parse(
            "// pkg doc\npackage p.q;\n/** A doc\n * block */\nstruct a_t {\n  int32_t n, m; // both\n  // the values\n  double v[n][2], w[m];\n  const int16_t K = -0x10, L = 7;\n  const double D = 1e-3;\n}\n",
        )
        .unwrap();
        let s = &set.structs[0];
        assert_eq!(s.full_name(), "p.q.a_t");
        assert_eq!(s.doc, ["A doc", "block"]);
        assert_eq!(s.members[0].doc, ["both"]);
        assert_eq!(s.members[1].doc, ["both"]);
        assert_eq!(s.members[2].doc, ["the values"]);
        assert_eq!(s.members[2].dims.len(), 2);
        assert_eq!(s.members[3].dims, [Dim::Var { member: "m".into() }]);
        assert_eq!(s.consts[0].value, ConstValue::Int(-16));
        assert_eq!(s.consts[1].value, ConstValue::Int(7));
        assert_eq!(s.consts[2].value, ConstValue::Float(1e-3));
        let rust = set.to_rust();
        assert!(rust.contains("pub mod p {"));
        assert!(rust.contains("pub mod q {"));
        assert!(rust.contains("pub struct AT {"));
        assert!(rust.contains("pub const K: i16 = -16;"));
        assert!(rust.contains("pub v: ::std::vec::Vec<::std::vec::Vec<f64>>,"));
    }

    #[test]
    fn generate_reports_the_failing_file() {
        let dir = std::env::temp_dir().join(format!("lcmgen-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("good.lcm"),
            "package g;\nstruct a_t { int8_t x; }\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("zbad.lcm"),
            "package g;\nstruct b_t {\n  a_t a;\n  int9_t y;\n}\n",
        )
        .unwrap();
        let out = dir.join("out.rs");
        let e = generate(&[&dir], &out).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}:4: unknown type `int9_t` of member `y` (looked for g.int9_t)",
                dir.join("zbad.lcm").display()
            )
        );
        assert!(!out.exists(), "nothing is written on error");
        std::fs::remove_file(dir.join("zbad.lcm")).unwrap();
        let set = generate(&[&dir], &out).unwrap();
        assert_eq!(set.structs.len(), 1);
        assert!(std::fs::read_to_string(&out)
            .unwrap()
            .contains("pub struct AT"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn what_lcm_gen_accepts_we_accept() {
        // Checked against lcm-gen 1.3.1: each of these generates code there.
        let set = parse(
            "package p; struct q.a_t { int8_t package; int8_t struct; int8_t const; }\n\
             struct b_t { int8_t x[0x3]; }\n\
             struct e_t { }\n\
             package r; struct c_t { p.b_t b; string string; }",
        )
        .unwrap();
        let names: Vec<String> = set.structs.iter().map(|s| s.full_name()).collect();
        assert_eq!(names, ["q.a_t", "p.b_t", "p.e_t", "r.c_t"]);
        assert_eq!(
            set.structs[1].members[0].dims,
            [Dim::Const {
                size: 3,
                text: "0x3".into()
            }]
        );
        let rust = set.to_rust();
        assert!(rust.contains("pub r#struct: i8,"));
        assert!(rust.contains("pub string: ::std::string::String,"));
    }

    #[test]
    fn names() {
        assert_eq!(rust_type_name("hand_pose_t"), "HandPoseT");
        assert_eq!(rust_type_name("x"), "X");
        assert_eq!(rust_type_name("_9lives"), "T9lives");
        let set = parse("struct k_t { int32_t type; string match; }").unwrap();
        let rust = set.to_rust();
        assert!(rust.contains("pub r#type: i32,"));
        assert!(rust.contains("pub r#match: ::std::string::String,"));
        assert!(err("struct a_b { int8_t x; }\nstruct aB { int8_t x; }")
            .contains("both become Rust type AB"));
    }

    /// LCM 1.5: a constant names a fixed size and is hashed as its value is written. The hash
    /// is what lcm-gen 1.5.3's Python backend prints for the same type (its
    /// `_get_hash_recursive` constant); tests/tests/e2e/conformance.rs runs the full check.
    #[test]
    fn constants_as_array_sizes_are_fixed_sizes() {
        let set = parse(
            "package lcmtest3;\nstruct arrays_t {\n const int8_t dim = 10;\n int8_t arr[dim];\n\
             const int32_t W = 0x3, H = 2;\n double grid[W][H];\n int32_t n;\n int16_t mixed[H][n];\n}\n",
        )
        .unwrap();
        let s = set.get("lcmtest3.arrays_t").unwrap();
        let text = |size: usize, t: &str| Dim::Const {
            size,
            text: t.into(),
        };
        assert_eq!(s.members[0].dims, [text(10, "10")]);
        assert_eq!(s.members[1].dims, [text(3, "0x3"), text(2, "2")]);
        assert_eq!(
            s.members[3].dims,
            [text(2, "2"), Dim::Var { member: "n".into() }]
        );
        assert_eq!(hash::base_hash(s) as u64, 0x464465de7b25dd4a);
        // What lcm-gen 1.5 refuses, and the sizes it accepts but cannot run.
        assert!(err("struct a_t { int8_t a[d]; const int8_t d = 2; }").contains("declared before"));
        assert!(
            err("struct a_t { const double d = 2; int8_t a[d]; }").contains("must be an integer")
        );
        assert!(err("struct a_t { const int8_t d = 0; int8_t a[d]; }").contains("must be positive"));
        assert!(
            err("struct a_t { const int8_t d = -1; int8_t a[d]; }").contains("must be positive")
        );
    }

    /// Values printed by lcm-gen 1.3.1's Python backend (`_get_hash_recursive` constants and
    /// packed fingerprints) for two small types; the full proof against the installed lcm-gen
    /// runs in tests/tests/e2e/conformance.rs.
    #[test]
    fn hash_matches_known_lcm_gen_values() {
        let set = parse(
            "package tp;\nstruct inner_t { int8_t a; double d[3]; }\n\
             struct outer_t { int32_t n, k; inner_t in; inner_t many[n]; string s[2]; boolean b;\n\
             byte raw[n]; float grid[n][4]; outer_t kids[k]; }",
        )
        .unwrap();
        assert_eq!(
            hash::base_hash(set.get("tp.inner_t").unwrap()) as u64,
            0xd74f1048705756ea
        );
        assert_eq!(
            hash::base_hash(set.get("tp.outer_t").unwrap()) as u64,
            0x8dd6ff1637fd4ce7
        );
        assert_eq!(
            set.fingerprint("tp.inner_t"),
            0xd74f1048705756eau64.rotate_left(1)
        );
        let inner = set.fingerprint("tp.inner_t");
        // outer: base + inner (scalar) + inner (array) + 0 (itself), rotated.
        let outer = 0x8dd6ff1637fd4ce7u64
            .wrapping_add(inner)
            .wrapping_add(inner)
            .rotate_left(1);
        assert_eq!(set.fingerprint("tp.outer_t"), outer);
    }
}
