//! The SDK's command layer, loaded at run time, and the calls the MICO driver makes.

#![allow(unsafe_code)]

use std::os::raw::c_int;
use std::path::{Path, PathBuf};

use libloading::Library;

use crate::codes::{self, NO_ERROR_KINOVA};
use crate::types::{
    CartesianPosition, KinovaDevice, TrajectoryFifo, TrajectoryPoint, MAX_KINOVA_DEVICE,
};

/// The command layer's file name in the SDK folder (kinova-ros: `lib/x86_64-linux-gnu/`).
pub const COMMAND_LAYER: &str = "USBCommandLayerUbuntu.so";
/// The comm layer the command layer `dlopen`s by this bare name: its folder must be on the
/// dynamic loader's search path when the process starts (the file has no SONAME, so loading it
/// by its path first does not satisfy that `dlopen`).
pub const COMM_LAYER: &str = "USBCommLayerUbuntu.so";

/// What went wrong with the SDK.
#[derive(Debug, thiserror::Error)]
pub enum SdkError {
    #[error("no {file} in the Kinova SDK folder {}", dir.display())]
    Missing { dir: PathBuf, file: &'static str },
    #[error("cannot load {}: {source}", path.display())]
    Load {
        path: PathBuf,
        source: libloading::Error,
    },
    #[error("{} has no symbol {symbol} (is it Kinova's USB command layer?)", path.display())]
    Symbol { path: PathBuf, symbol: &'static str },
    #[error("{call} failed with {code} ({})", codes::name(*code))]
    Call { call: &'static str, code: i32 },
}

impl SdkError {
    /// The SDK's code, if a call returned one.
    pub fn code(&self) -> Option<i32> {
        match self {
            SdkError::Call { code, .. } => Some(*code),
            _ => None,
        }
    }
}

type NoArgs = unsafe extern "C" fn() -> c_int;
type GetDevicesFn = unsafe extern "C" fn(*mut KinovaDevice, *mut c_int) -> c_int;
type SetActiveDeviceFn = unsafe extern "C" fn(KinovaDevice) -> c_int;
type TrajectoryFn = unsafe extern "C" fn(TrajectoryPoint) -> c_int;
type CartesianFn = unsafe extern "C" fn(*mut CartesianPosition) -> c_int;
type FifoFn = unsafe extern "C" fn(*mut TrajectoryFifo) -> c_int;

/// The loaded command layer. Its functions are plain pointers into `_library`, which lives
/// as long as they do (it is the last field, so it is dropped last).
pub struct Sdk {
    init_api: NoArgs,
    close_api: NoArgs,
    get_devices: GetDevicesFn,
    set_active_device: SetActiveDeviceFn,
    start_control_api: NoArgs,
    stop_control_api: NoArgs,
    set_cartesian_control: NoArgs,
    move_home: NoArgs,
    init_fingers: NoArgs,
    erase_all_trajectories: NoArgs,
    send_basic_trajectory: TrajectoryFn,
    send_advance_trajectory: TrajectoryFn,
    get_cartesian_position: CartesianFn,
    get_global_trajectory_info: FifoFn,
    path: PathBuf,
    _library: Library,
}

impl std::fmt::Debug for Sdk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sdk").field("path", &self.path).finish()
    }
}

/// Whether `dir` is on `LD_LIBRARY_PATH` as this process was started with it (what the
/// command layer's bare-name `dlopen` of the comm layer needs).
pub fn search_path_holds(dir: &Path, ld_library_path: Option<&std::ffi::OsStr>) -> bool {
    let Ok(dir) = dir.canonicalize() else {
        return false;
    };
    ld_library_path
        .is_some_and(|p| std::env::split_paths(p).any(|d| d.canonicalize().is_ok_and(|d| d == dir)))
}

fn check(call: &'static str, code: c_int) -> Result<(), SdkError> {
    if code == NO_ERROR_KINOVA {
        Ok(())
    } else {
        Err(SdkError::Call { call, code })
    }
}

impl Sdk {
    /// Loads `dir/USBCommandLayerUbuntu.so` and resolves the 14 functions below; the comm
    /// layer must be beside it. Calls nothing yet.
    pub fn load(dir: &Path) -> Result<Sdk, SdkError> {
        for file in [COMMAND_LAYER, COMM_LAYER] {
            if !dir.join(file).is_file() {
                return Err(SdkError::Missing {
                    dir: dir.to_owned(),
                    file,
                });
            }
        }
        let path = dir.join(COMMAND_LAYER);
        // SAFETY: loading runs the library's initialisers; this is the command layer the user
        // named (kinova-ros' or the stand-in), whose initialisers only set up its own state.
        let library = unsafe { Library::new(&path) }.map_err(|source| SdkError::Load {
            path: path.clone(),
            source,
        })?;
        macro_rules! symbol {
            ($name:literal, $ty:ty) => {{
                // SAFETY: the symbol's type is the header's prototype of that name (extern
                // "C", references as pointers, structs by value as declared in `types`).
                let s = unsafe { library.get::<$ty>(concat!($name, "\0").as_bytes()) };
                *s.map_err(|_| SdkError::Symbol {
                    path: path.clone(),
                    symbol: $name,
                })?
            }};
        }
        Ok(Sdk {
            init_api: symbol!("InitAPI", NoArgs),
            close_api: symbol!("CloseAPI", NoArgs),
            get_devices: symbol!("GetDevices", GetDevicesFn),
            set_active_device: symbol!("SetActiveDevice", SetActiveDeviceFn),
            start_control_api: symbol!("StartControlAPI", NoArgs),
            stop_control_api: symbol!("StopControlAPI", NoArgs),
            set_cartesian_control: symbol!("SetCartesianControl", NoArgs),
            move_home: symbol!("MoveHome", NoArgs),
            init_fingers: symbol!("InitFingers", NoArgs),
            erase_all_trajectories: symbol!("EraseAllTrajectories", NoArgs),
            send_basic_trajectory: symbol!("SendBasicTrajectory", TrajectoryFn),
            send_advance_trajectory: symbol!("SendAdvanceTrajectory", TrajectoryFn),
            get_cartesian_position: symbol!("GetCartesianPosition", CartesianFn),
            get_global_trajectory_info: symbol!("GetGlobalTrajectoryInfo", FifoFn),
            path,
            _library: library,
        })
    }

    /// The command layer's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn no_args(&self, call: &'static str, f: NoArgs) -> Result<(), SdkError> {
        // SAFETY: `f` was resolved from this (still loaded) library under the name `call`,
        // whose prototype is `int f(void)`.
        check(call, unsafe { f() })
    }

    pub fn init_api(&self) -> Result<(), SdkError> {
        self.no_args("InitAPI", self.init_api)
    }

    pub fn close_api(&self) -> Result<(), SdkError> {
        self.no_args("CloseAPI", self.close_api)
    }

    /// The arms on USB (`GetDevices` returns their count and its error in `result`).
    pub fn devices(&self) -> Result<Vec<KinovaDevice>, SdkError> {
        let mut list = [KinovaDevice::default(); MAX_KINOVA_DEVICE];
        let mut result: c_int = NO_ERROR_KINOVA;
        // SAFETY: `int GetDevices(KinovaDevice devices[MAX_KINOVA_DEVICE], int &result)`: the
        // array has MAX_KINOVA_DEVICE entries, `result` is a valid int.
        let n = unsafe { (self.get_devices)(list.as_mut_ptr(), &mut result) };
        check("GetDevices", result)?;
        let n = usize::try_from(n).unwrap_or(0).min(MAX_KINOVA_DEVICE);
        Ok(list[..n].to_vec())
    }

    pub fn set_active_device(&self, device: &KinovaDevice) -> Result<(), SdkError> {
        // SAFETY: `int SetActiveDevice(KinovaDevice device)`, by value.
        check("SetActiveDevice", unsafe {
            (self.set_active_device)(*device)
        })
    }

    pub fn start_control_api(&self) -> Result<(), SdkError> {
        self.no_args("StartControlAPI", self.start_control_api)
    }

    pub fn stop_control_api(&self) -> Result<(), SdkError> {
        self.no_args("StopControlAPI", self.stop_control_api)
    }

    pub fn set_cartesian_control(&self) -> Result<(), SdkError> {
        self.no_args("SetCartesianControl", self.set_cartesian_control)
    }

    pub fn move_home(&self) -> Result<(), SdkError> {
        self.no_args("MoveHome", self.move_home)
    }

    pub fn init_fingers(&self) -> Result<(), SdkError> {
        self.no_args("InitFingers", self.init_fingers)
    }

    pub fn erase_all_trajectories(&self) -> Result<(), SdkError> {
        self.no_args("EraseAllTrajectories", self.erase_all_trajectories)
    }

    pub fn send_basic_trajectory(&self, point: &TrajectoryPoint) -> Result<(), SdkError> {
        // SAFETY: `int SendBasicTrajectory(TrajectoryPoint trajectory)`, by value.
        check("SendBasicTrajectory", unsafe {
            (self.send_basic_trajectory)(*point)
        })
    }

    pub fn send_advance_trajectory(&self, point: &TrajectoryPoint) -> Result<(), SdkError> {
        // SAFETY: `int SendAdvanceTrajectory(TrajectoryPoint trajectory)`, by value.
        check("SendAdvanceTrajectory", unsafe {
            (self.send_advance_trajectory)(*point)
        })
    }

    pub fn cartesian_position(&self) -> Result<CartesianPosition, SdkError> {
        let mut p = CartesianPosition::default();
        // SAFETY: `int GetCartesianPosition(CartesianPosition &Response)`: a valid struct.
        check("GetCartesianPosition", unsafe {
            (self.get_cartesian_position)(&mut p)
        })?;
        Ok(p)
    }

    pub fn global_trajectory_info(&self) -> Result<TrajectoryFifo, SdkError> {
        let mut f = TrajectoryFifo::default();
        // SAFETY: `int GetGlobalTrajectoryInfo(TrajectoryFIFO &Response)`: a valid struct.
        check("GetGlobalTrajectoryInfo", unsafe {
            (self.get_global_trajectory_info)(&mut f)
        })?;
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_both_layers_is_named() {
        let dir = std::env::temp_dir().join(format!("kinova-sdk-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = Sdk::load(&dir).unwrap_err();
        assert!(e.to_string().contains(COMMAND_LAYER), "{e}");
        std::fs::write(dir.join(COMMAND_LAYER), b"not an ELF").unwrap();
        let e = Sdk::load(&dir).unwrap_err();
        assert!(e.to_string().contains(COMM_LAYER), "{e}");
        std::fs::write(dir.join(COMM_LAYER), b"not an ELF").unwrap();
        let e = Sdk::load(&dir).unwrap_err();
        assert!(matches!(e, SdkError::Load { .. }), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_search_path_is_compared_as_folders() {
        let base = std::env::temp_dir().join(format!("kinova-path-test-{}", std::process::id()));
        let (here, other) = (base.join("sdk"), base.join("other"));
        std::fs::create_dir_all(&here).unwrap();
        std::fs::create_dir_all(&other).unwrap();
        // The same folder spelt another way still counts.
        let spelt = base.join("other/../sdk");
        let both = std::env::join_paths([other.clone(), spelt]).unwrap();
        assert!(search_path_holds(&here, Some(&both)));
        assert!(!search_path_holds(&here, None));
        let only_other = std::env::join_paths([other]).unwrap();
        assert!(!search_path_holds(&here, Some(&only_other)));
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn call_errors_name_the_code() {
        let e = check("InitAPI", 1015).unwrap_err();
        assert_eq!(
            e.to_string(),
            "InitAPI failed with 1015 (ERROR_NO_DEVICE_FOUND)"
        );
        assert_eq!(e.code(), Some(1015));
        assert!(check("InitAPI", 1).is_ok());
    }
}
