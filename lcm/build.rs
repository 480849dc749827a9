//! Finds liblcm with pkg-config and generates the raw FFI declarations with bindgen.
use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=wrapper.h");
    println!("cargo:rerun-if-changed=build.rs");
    // What bindgen and clang-sys read besides the headers (those come from CargoCallbacks).
    for var in [
        "LIBCLANG_PATH",
        "BINDGEN_EXTRA_CLANG_ARGS",
        "LLVM_CONFIG_PATH",
    ] {
        println!("cargo:rerun-if-env-changed={var}");
    }
    // pkg-config itself reports rerun-if-env-changed for PKG_CONFIG_PATH and friends.
    let lib = match pkg_config::Config::new()
        .atleast_version("1.3.1")
        .probe("lcm")
    {
        Ok(lib) => lib,
        Err(e) => {
            // A build script can only fail loudly; say what to install.
            eprintln!(
                "liblcm was not found by pkg-config ({e}).\n\
                 Install it with `make setup` (Debian: liblcm-dev libglib2.0-dev pkg-config \
                 libclang-dev) or set PKG_CONFIG_PATH to an LCM built from source."
            );
            std::process::exit(1);
        }
    };
    let mut builder = bindgen::Builder::default()
        .header("wrapper.h")
        .allowlist_function("lcm_.*")
        .allowlist_type("lcm_.*")
        .allowlist_var("LCM_.*")
        .layout_tests(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for path in &lib.include_paths {
        builder = builder.clang_arg(format!("-I{}", path.display()));
    }
    let bindings = builder.generate().unwrap_or_else(|e| {
        eprintln!("bindgen failed on lcm/wrapper.h: {e} (is libclang-dev installed?)");
        std::process::exit(1);
    });
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    bindings
        .write_to_file(out.join("bindings.rs"))
        .expect("OUT_DIR is writable");
}
