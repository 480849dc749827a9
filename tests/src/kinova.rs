//! The stand-in Kinova SDK (`kinova-standin`, `kinova-standin-comm`) laid out as kinova-ros
//! lays out the real one, and its call log read back.

use std::path::{Path, PathBuf};

use crate::harness::telestudy_bin;

/// The stand-in's two libraries of this build (`make test` builds them with the workspace).
fn built(file: &str) -> PathBuf {
    let p = telestudy_bin()
        .parent()
        .expect("target/<profile>")
        .join(file);
    assert!(
        p.exists(),
        "{} is missing: build it first (make test does: cargo build --workspace)",
        p.display()
    );
    p
}

/// A folder in `dir` holding the stand-in as `USBCommandLayerUbuntu.so` and its comm layer as
/// `USBCommLayerUbuntu.so`, what `--kinova-sdk` takes.
pub fn standin_sdk(dir: &Path) -> PathBuf {
    let sdk = dir.join("kinova-sdk");
    std::fs::create_dir_all(&sdk).unwrap();
    std::fs::copy(
        built("libkinova_standin.so"),
        sdk.join(kinova::COMMAND_LAYER),
    )
    .unwrap();
    std::fs::copy(
        built("libkinova_standin_comm.so"),
        sdk.join(kinova::COMM_LAYER),
    )
    .unwrap();
    sdk
}

/// A folder whose "command layer" is the comm layer: a library without `InitAPI`.
pub fn sdk_without_symbols(dir: &Path) -> PathBuf {
    let sdk = dir.join("not-the-sdk");
    std::fs::create_dir_all(&sdk).unwrap();
    let comm = built("libkinova_standin_comm.so");
    std::fs::copy(&comm, sdk.join(kinova::COMMAND_LAYER)).unwrap();
    std::fs::copy(&comm, sdk.join(kinova::COMM_LAYER)).unwrap();
    sdk
}

/// One recorded SDK call: when (µs since the epoch), which, its return code, what it carried.
#[derive(Debug, Clone, PartialEq)]
pub struct Call {
    pub utime: i64,
    pub name: String,
    pub code: i32,
    pub detail: String,
}

/// The calls the stand-in recorded in `log` (`KINOVA_STANDIN_LOG`), in order.
pub fn calls(log: &Path) -> Vec<Call> {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines()
        .map(|l| {
            let mut f = l.splitn(4, ' ');
            let utime = f.next().and_then(|v| v.parse().ok()).expect("utime");
            let name = f.next().expect("call").to_string();
            let code = f.next().and_then(|v| v.trim().parse().ok()).expect("code");
            Call {
                utime,
                name,
                code,
                detail: f.next().unwrap_or("").to_string(),
            }
        })
        .collect()
}
