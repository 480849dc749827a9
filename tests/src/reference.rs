//! The reference implementation, driven from tests: lcm-gen's Python and C backends.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use lcmgen::{Dim, TypeRef, TypeSet};

use crate::harness::workspace_root;

fn lcm_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "lcm"))
        .collect();
    v.sort();
    v
}

/// The message catalogue's `.lcm` files (lcmtypes/).
pub fn catalogue_files() -> Vec<PathBuf> {
    lcm_files(&workspace_root().join("lcmtypes"))
}

/// The torture set's `.lcm` files (tests/lcm/).
pub fn torture_files() -> Vec<PathBuf> {
    lcm_files(&workspace_root().join("tests/lcm"))
}

/// The LCM 1.5 types' `.lcm` files (tests/lcm15/): arrays sized by constants.
pub fn lcm15_files() -> Vec<PathBuf> {
    lcm_files(&workspace_root().join("tests/lcm15"))
}

/// Catalogue and torture types, parsed by our generator.
pub fn all_types() -> (Vec<PathBuf>, TypeSet) {
    let mut files = catalogue_files();
    files.extend(torture_files());
    let set = TypeSet::from_paths(&files).expect("the project's .lcm files parse");
    (files, set)
}

/// How long one reference tool may run before `timeout` kills it.
const TOOL_TIMEOUT_SECS: u32 = 300;

/// `cmd` under coreutils' `timeout`, same arguments, environment and directory.
fn with_timeout(cmd: &Command) -> Command {
    let mut t = Command::new("timeout");
    t.args(["-k", "5", &TOOL_TIMEOUT_SECS.to_string()])
        .arg(cmd.get_program())
        .args(cmd.get_args());
    for (k, v) in cmd.get_envs() {
        match v {
            Some(v) => t.env(k, v),
            None => t.env_remove(k),
        };
    }
    if let Some(d) = cmd.get_current_dir() {
        t.current_dir(d);
    }
    t
}

/// Runs a command to completion (killed after 300 s), feeding `stdin`, and returns stdout;
/// panics with the whole story if it fails.
pub fn run(cmd: &mut Command, stdin: &str) -> String {
    let desc = format!("{cmd:?}");
    let mut child = with_timeout(cmd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {desc}: {e} (run `make test`, which installs it)"));
    let mut input = child.stdin.take().expect("piped stdin");
    let data = stdin.to_owned();
    let writer = std::thread::spawn(move || {
        let _ = input.write_all(data.as_bytes());
    });
    let out = child.wait_with_output().expect("wait");
    let _ = writer.join();
    assert!(
        out.status.success(),
        "{desc} failed: {}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// lcm-gen's Python types for `files`, in a temporary directory.
pub struct PyTypes {
    dir: tempfile::TempDir,
}

impl PyTypes {
    /// With the installed lcm-gen (Debian's 1.3.1).
    pub fn generate(files: &[PathBuf]) -> PyTypes {
        PyTypes::generate_with(Path::new("lcm-gen"), files)
    }

    /// With the given lcm-gen (e.g. [`venv_lcm_gen`]).
    pub fn generate_with(lcm_gen: &Path, files: &[PathBuf]) -> PyTypes {
        let dir = tempfile::tempdir().expect("tempdir");
        run(
            Command::new(lcm_gen)
                .arg("-p")
                .arg("--ppath")
                .arg(dir.path())
                .args(files),
            "",
        );
        PyTypes { dir }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Runs `tests/py/lcm_reference.py` with these types importable.
    pub fn reference(&self, python: &Path, args: &[&str], stdin: &str) -> String {
        let script = workspace_root().join("tests/py/lcm_reference.py");
        run(
            Command::new(python)
                .arg(script)
                .args(args)
                .env("PYTHONPATH", self.dir.path())
                .env("PYTHONDONTWRITEBYTECODE", "1"),
            stdin,
        )
    }
}

/// The system Python, enough for lcm-gen's generated code (pure `struct`).
pub fn system_python() -> PathBuf {
    PathBuf::from("python3")
}

/// A program of `.venv`, which `make test` (scripts/setup.sh test) creates with PyPI's lcm.
fn venv_program(name: &str) -> PathBuf {
    let p = workspace_root().join(".venv/bin").join(name);
    assert!(
        p.exists(),
        "{} is missing: `make test` (scripts/setup.sh test) creates .venv with PyPI's lcm",
        p.display()
    );
    p
}

/// The Python of `.venv`, which has PyPI's `lcm` module.
pub fn venv_python() -> PathBuf {
    venv_program("python")
}

/// PyPI's lcm-gen (1.5.x) in `.venv`.
pub fn venv_lcm_gen() -> PathBuf {
    venv_program("lcm-gen")
}

/// Whether `lcm_gen` generates Python for `source` (one `.lcm` file's text), as its exit status
/// says.
pub fn lcm_gen_accepts(lcm_gen: &Path, source: &str) -> bool {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("probe.lcm");
    std::fs::write(&file, source).expect("write probe");
    Command::new(lcm_gen)
        .arg("-p")
        .arg("--ppath")
        .arg(dir.path())
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", lcm_gen.display()))
        .success()
}

/// The type table that `lcm_reference.py random` fills values from (JSON).
pub fn type_table_json(set: &TypeSet) -> String {
    let mut out = String::from("{");
    for (i, s) in set.structs.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str(&format!("\n{:?}: [", s.full_name()));
        for (j, m) in s.members.iter().enumerate() {
            if j > 0 {
                out.push_str(", ");
            }
            let kind = match &m.ty {
                TypeRef::Primitive(p) => p.lcm_name().to_owned(),
                TypeRef::Struct(n) => format!("struct:{n}"),
            };
            let dims: Vec<String> = m
                .dims
                .iter()
                .map(|d| match d {
                    Dim::Const { size, .. } => size.to_string(),
                    Dim::Var { member } => format!("{member:?}"),
                })
                .collect();
            out.push_str(&format!(
                "[{:?}, {:?}, [{}]]",
                m.name,
                kind,
                dims.join(", ")
            ));
        }
        out.push(']');
    }
    out.push_str("\n}\n");
    out
}

/// lcm-gen's C types for `files`, compiled with a driver that prints fingerprints
/// (`fingerprints`) or decodes and re-encodes "NAME HEX" lines from stdin (`reencode`).
pub struct CTypes {
    _dir: tempfile::TempDir,
    exe: PathBuf,
}

fn c_name(full: &str) -> String {
    full.replace('.', "_")
}

/// Types that reach themselves through another type. lcm-gen's C backend emits circular
/// `#include`s for them that no C compiler accepts, so the C checks leave them out (Python
/// covers them).
pub fn mutually_recursive(set: &TypeSet) -> Vec<String> {
    fn reaches(set: &TypeSet, from: &str, target: &str, seen: &mut Vec<String>) -> bool {
        let Some(s) = set.get(from) else { return false };
        for m in &s.members {
            if let TypeRef::Struct(c) = &m.ty {
                if c == target {
                    return true;
                }
                if !seen.contains(c) {
                    seen.push(c.clone());
                    if reaches(set, c, target, seen) {
                        return true;
                    }
                }
            }
        }
        false
    }
    set.structs
        .iter()
        .map(|s| s.full_name())
        .filter(|n| {
            let s = set.get(n).expect("own type");
            s.members.iter().any(|m| match &m.ty {
                TypeRef::Struct(c) if c != n => reaches(set, c, n, &mut Vec::new()),
                _ => false,
            })
        })
        .collect()
}

impl CTypes {
    /// Builds the driver for every type of `set` but the [`mutually_recursive`] ones.
    pub fn build(files: &[PathBuf], set: &TypeSet) -> CTypes {
        let excluded = mutually_recursive(set);
        let structs: Vec<&lcmgen::Struct> = set
            .structs
            .iter()
            .filter(|s| !excluded.contains(&s.full_name()))
            .collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path();
        run(
            Command::new("lcm-gen")
                .args(["-c", "--c-no-pubsub", "--c-cpath"])
                .arg(d)
                .arg("--c-hpath")
                .arg(d)
                .args(files),
            "",
        );
        let mut main = String::from(
            "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n#include <stdint.h>\n",
        );
        for s in &structs {
            main.push_str(&format!("#include \"{}.h\"\n", c_name(&s.full_name())));
        }
        main.push_str(
            "static int hexval(char c){return c<='9'?c-'0':(c|32)-'a'+10;}\n\
             static void hex(const uint8_t*b,int n){for(int i=0;i<n;i++)printf(\"%02x\",b[i]);}\n\
             int main(int argc,char**argv){\n\
             if(argc>1&&!strcmp(argv[1],\"fingerprints\")){\n",
        );
        for s in &structs {
            let c = c_name(&s.full_name());
            main.push_str(&format!(
                "printf(\"%s %016llx\\n\",\"{}\",(unsigned long long)__{c}_get_hash());\n",
                s.full_name()
            ));
        }
        main.push_str(
            "return 0;}\n\
             static char line[1<<22]; static uint8_t in[1<<21];\n\
             while(fgets(line,sizeof line,stdin)){\n\
             char*sp=strchr(line,' '); if(!sp)continue; *sp=0; char*h=sp+1; int n=0;\n\
             while(h[0]&&h[0]!='\\n'&&h[1]){in[n++]=(uint8_t)(hexval(h[0])*16+hexval(h[1]));h+=2;}\n\
             int done=0;\n",
        );
        for s in &structs {
            let c = c_name(&s.full_name());
            main.push_str(&format!(
                "if(!strcmp(line,\"{full}\")){{ {c} m; done=1; if({c}_decode(in,0,n,&m)<0){{printf(\"%s ERR\\n\",line);continue;}}\n\
                 int sz={c}_encoded_size(&m); uint8_t*out=malloc(sz>0?sz:1); int w={c}_encode(out,0,sz,&m);\n\
                 printf(\"%s \",line); if(w<0)printf(\"ERR\"); else hex(out,sz); printf(\"\\n\"); free(out); {c}_decode_cleanup(&m); }}\n",
                full = s.full_name()
            ));
        }
        main.push_str("if(!done)printf(\"%s UNKNOWN\\n\",line);}\nreturn 0;}\n");
        std::fs::write(d.join("driver.c"), main).expect("write driver");
        let cflags = run(
            Command::new("pkg-config").args(["--cflags", "--libs", "lcm"]),
            "",
        );
        let exe = d.join("driver");
        let mut cc = Command::new("cc");
        cc.arg("-O1").arg("-o").arg(&exe).arg(d.join("driver.c"));
        for s in &structs {
            cc.arg(d.join(format!("{}.c", c_name(&s.full_name()))));
        }
        cc.arg(format!("-I{}", d.display()));
        cc.args(cflags.split_whitespace());
        run(&mut cc, "");
        CTypes { _dir: dir, exe }
    }

    pub fn run(&self, args: &[&str], stdin: &str) -> String {
        run(Command::new(&self.exe).args(args), stdin)
    }
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Bytes of lower- or upper-case hex.
pub fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("hex"))
        .collect()
}

/// Types with an array sized by an `int64_t` member: lcm-gen's Java backend emits
/// `new T[long]` for them, which javac rejects, so the Java check leaves them out.
pub fn int64_sized(set: &TypeSet) -> Vec<String> {
    set.structs
        .iter()
        .filter(|s| {
            s.members.iter().any(|m| {
                m.dims.iter().any(|d| match d {
                    Dim::Var { member } => s.members.iter().any(|x| {
                        &x.name == member && x.ty == TypeRef::Primitive(lcmgen::Primitive::Int64)
                    }),
                    Dim::Const { .. } => false,
                })
            })
        })
        .map(|s| s.full_name())
        .collect()
}

/// lcm-gen's Java types for `files` (what lcm-spy matches traffic against), compiled with a
/// driver that prints each class's `LCM_FINGERPRINT`; all types but the [`int64_sized`] ones.
pub fn java_fingerprints(files: &[PathBuf], set: &TypeSet) -> Vec<(String, u64)> {
    let excluded = int64_sized(set);
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let jar = "/usr/share/java/lcm.jar";
    assert!(
        Path::new(jar).exists(),
        "{jar} is missing (Debian package liblcm-java; `make test` installs it)"
    );
    run(
        Command::new("lcm-gen")
            .arg("-j")
            .arg("--jpath")
            .arg(d)
            .args(files),
        "",
    );
    let mut main = String::from(
        "public class Fingerprints { public static void main(String[] a) throws Exception {\n",
    );
    for s in set
        .structs
        .iter()
        .filter(|s| !excluded.contains(&s.full_name()))
    {
        main.push_str(&format!(
            "System.out.println(\"{0} \" + Long.toUnsignedString(Class.forName(\"{0}\").getField(\"LCM_FINGERPRINT\").getLong(null), 16));\n",
            s.full_name()
        ));
    }
    main.push_str("}}\n");
    std::fs::write(d.join("Fingerprints.java"), main).expect("write driver");
    let mut sources = Vec::new();
    let mut stack = vec![d.to_owned()];
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).expect("read_dir").flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "java")
                && !excluded
                    .iter()
                    .any(|n| path.ends_with(format!("{}.java", n.replace('.', "/"))))
            {
                sources.push(path);
            }
        }
    }
    let classes = d.join("classes");
    run(
        Command::new("javac")
            .args(["-nowarn", "-cp", jar, "-d"])
            .arg(&classes)
            .args(&sources),
        "",
    );
    let out = run(
        Command::new("java")
            .arg("-cp")
            .arg(format!("{jar}:{}", classes.display()))
            .arg("Fingerprints"),
        "",
    );
    out.lines()
        .filter_map(|l| l.split_once(' '))
        .map(|(n, h)| (n.to_owned(), u64::from_str_radix(h, 16).expect("hex")))
        .collect()
}
