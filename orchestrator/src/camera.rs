//! The camera bridge as a child process: `scripts/camera_bridge.py` (built into the binary, so
//! the binary and its bridge always match) run by the camera venv's Python, its stdout lines
//! handed over on a channel. The bridge does sensor I/O only; what its lines mean is
//! `rig::camera` (tracking) and `rig::calibration` (the table frame).

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;

/// The bridge's source.
pub const BRIDGE: &str = include_str!("../../scripts/camera_bridge.py");

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(
        "no camera bridge Python at {0}: run `scripts/setup.sh camera` in the repository (it makes .venv-camera), or pass --python / set TELESTUDY_CAMERA_PYTHON"
    )]
    NoPython(PathBuf),
    #[error("starting the camera bridge ({0})")]
    Spawn(PathBuf, #[source] std::io::Error),
    #[error("the camera bridge exited with {0} (its error is above)")]
    Failed(std::process::ExitStatus),
    #[error("waiting for the camera bridge")]
    Wait(#[source] std::io::Error),
}

/// The Python to run the bridge with: `explicit`, else $TELESTUDY_CAMERA_PYTHON, else
/// `.venv-camera/bin/python` under the current directory (the repository's root).
pub fn python(explicit: Option<&Path>) -> Result<PathBuf, BridgeError> {
    let p = explicit
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("TELESTUDY_CAMERA_PYTHON").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(".venv-camera/bin/python"));
    if p.is_file() {
        Ok(p)
    } else {
        Err(BridgeError::NoPython(p))
    }
}

/// A running bridge; killed when dropped before it ended.
pub struct Bridge {
    child: Child,
}

impl Bridge {
    /// Runs `bridge ARGS`; its stdout lines arrive on the receiver (which disconnects when the
    /// bridge's output ends); its stderr is ours.
    pub fn spawn(
        python: &Path,
        args: &[String],
    ) -> Result<(Bridge, Receiver<String>), BridgeError> {
        let mut child = Command::new(python)
            .arg("-c")
            .arg(BRIDGE)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| BridgeError::Spawn(python.to_path_buf(), e))?;
        let out = child.stdout.take().expect("stdout is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok((Bridge { child }, rx))
    }

    /// Waits for the bridge to end: an error if it failed.
    pub fn wait(mut self) -> Result<(), BridgeError> {
        let status = self.child.wait().map_err(BridgeError::Wait)?;
        if status.success() {
            Ok(())
        } else {
            Err(BridgeError::Failed(status))
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
