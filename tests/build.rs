//! Generates the torture types used to prove the generator against lcm-gen.
fn main() {
    lcmgen::build_script(&["lcm"], "torture.rs");
}
