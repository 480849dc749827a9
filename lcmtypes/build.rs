//! The `.lcm` files in this directory are the single source of truth for the catalogue.
fn main() {
    lcmgen::build_script(&["."], "lcmtypes.rs");
}
