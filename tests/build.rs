//! Generates the torture types used to prove the generator against lcm-gen (1.3.1: `lcm/`;
//! the LCM 1.5 constructs 1.3.1 refuses: `lcm15/`).
fn main() {
    lcmgen::build_script(&["lcm"], "torture.rs");
    lcmgen::build_script(&["lcm15"], "lcm15.rs");
}
