//! The comm layer's stand-in: the part of Kinova's SDK that finds the arm on USB. An arm is
//! there unless `KINOVA_STANDIN_ARM=none` (then `InitCommunication` says 1015,
//! `ERROR_NO_DEVICE_FOUND`, as the real layer does with nothing on USB).

use std::os::raw::c_int;

const NO_ERROR_KINOVA: c_int = 1;
const ERROR_NO_DEVICE_FOUND: c_int = 1015;

fn arm_present() -> bool {
    std::env::var("KINOVA_STANDIN_ARM").map_or(true, |v| v != "none")
}

/// `int InitCommunication(void)`.
#[no_mangle]
pub extern "C" fn InitCommunication() -> c_int {
    if arm_present() {
        NO_ERROR_KINOVA
    } else {
        ERROR_NO_DEVICE_FOUND
    }
}

/// `int CloseCommunication(void)`.
#[no_mangle]
pub extern "C" fn CloseCommunication() -> c_int {
    NO_ERROR_KINOVA
}

/// `int GetDeviceCount(int &result)`.
///
/// # Safety
/// `result` is null or points to a writable int.
#[no_mangle]
pub unsafe extern "C" fn GetDeviceCount(result: *mut c_int) -> c_int {
    // SAFETY: the caller passes a valid int (a C++ reference) or null.
    if let Some(r) = unsafe { result.as_mut() } {
        *r = NO_ERROR_KINOVA;
    }
    c_int::from(arm_present())
}
