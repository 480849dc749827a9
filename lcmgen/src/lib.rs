//! `lcmgen`: the `.lcm` language to Rust, with lcm-gen's fingerprints and wire format.
//!
//! Use it from a build script:
//!
//! ```no_run
//! // build.rs
//! fn main() {
//!     lcmgen::build_script(&["lcm"], "lcmtypes.rs");
//! }
//! // lib.rs: include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));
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
    let files = lcm_files(inputs)?;
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let set = TypeSet::from_paths(&files)?;
    let out_dir = std::env::var_os("OUT_DIR").map(PathBuf::from).ok_or_else(|| Error::Io {
        path: PathBuf::from("OUT_DIR"),
        source: std::io::Error::other("OUT_DIR is not set: call build_script from build.rs"),
    })?;
    let out = out_dir.join(out_name);
    std::fs::write(&out, set.to_rust()).map_err(|e| Error::Io { path: out, source: e })
}
