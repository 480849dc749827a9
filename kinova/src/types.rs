//! The SDK's C types (`KinovaTypes.h`, `Kinova.API.USBCommLayerUbuntu.h`): 4-byte floats and
//! ints, no padding, enums as `int`. The header's structs have non-virtual member functions
//! (`InitStruct`), which do not change their layout. Only the fields the driver uses are
//! documented; the rest keep the header's names, lower-cased.

use std::os::raw::{c_char, c_float, c_int, c_uint};

/// `POSITION_TYPE`: how a trajectory point's values are read.
pub type PositionType = c_int;
pub const NOMOVEMENT_POSITION: PositionType = 0;
pub const CARTESIAN_POSITION: PositionType = 1;
pub const ANGULAR_POSITION: PositionType = 2;
/// A velocity vector, passed in the position's fields (m/s, rad/s).
pub const CARTESIAN_VELOCITY: PositionType = 7;
pub const ANGULAR_VELOCITY: PositionType = 8;
pub const TIME_DELAY: PositionType = 12;

/// `HAND_MODE`: how a point's finger values are read.
pub type HandMode = c_int;
pub const HAND_NOMOVEMENT: HandMode = 0;
pub const POSITION_MODE: HandMode = 1;
pub const VELOCITY_MODE: HandMode = 2;

/// `MAX_KINOVA_DEVICE`: the size of `GetDevices`' array.
pub const MAX_KINOVA_DEVICE: usize = 20;
/// `SERIAL_LENGTH`.
pub const SERIAL_LENGTH: usize = 20;

/// `CartesianInfo`: metres and radians (Euler XYZ, see [`crate::frames`]) in the arm's base frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CartesianInfo {
    pub x: c_float,
    pub y: c_float,
    pub z: c_float,
    pub theta_x: c_float,
    pub theta_y: c_float,
    pub theta_z: c_float,
}

/// `FingersPosition`: the fingers' encoder units (MICO: 0 open … about 6800 closed).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FingersPosition {
    pub finger1: c_float,
    pub finger2: c_float,
    pub finger3: c_float,
}

/// `AngularInfo`: one value per actuator.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AngularInfo {
    pub actuator1: c_float,
    pub actuator2: c_float,
    pub actuator3: c_float,
    pub actuator4: c_float,
    pub actuator5: c_float,
    pub actuator6: c_float,
    pub actuator7: c_float,
}

/// `CartesianPosition`: what `GetCartesianPosition` fills.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CartesianPosition {
    pub coordinates: CartesianInfo,
    pub fingers: FingersPosition,
}

/// `Limitation`: for a Cartesian point, `speed_parameter1` is the translation speed (m/s) and
/// `speed_parameter2` the orientation speed (rad/s); the header marks the rest unused.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Limitation {
    pub speed_parameter1: c_float,
    pub speed_parameter2: c_float,
    pub speed_parameter3: c_float,
    pub force_parameter1: c_float,
    pub force_parameter2: c_float,
    pub force_parameter3: c_float,
    pub acceleration_parameter1: c_float,
    pub acceleration_parameter2: c_float,
    pub acceleration_parameter3: c_float,
}

/// `UserPosition`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UserPosition {
    pub type_: PositionType,
    pub delay: c_float,
    pub cartesian_position: CartesianInfo,
    pub actuators: AngularInfo,
    pub hand_mode: HandMode,
    pub fingers: FingersPosition,
}

/// `TrajectoryPoint`: what `SendBasicTrajectory` / `SendAdvanceTrajectory` take, by value.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrajectoryPoint {
    pub position: UserPosition,
    /// 1: `limitations` apply (`SendAdvanceTrajectory` only).
    pub limitations_active: c_int,
    pub synchro_type: c_int,
    pub limitations: Limitation,
}

/// `TrajectoryFIFO`: what `GetGlobalTrajectoryInfo` fills.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrajectoryFifo {
    pub trajectory_count: c_uint,
    pub used_percentage: c_float,
    pub max_size: c_uint,
}

/// `KinovaDevice`: one arm on the bus, as `GetDevices` lists it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinovaDevice {
    pub serial_number: [c_char; SERIAL_LENGTH],
    pub model: [c_char; SERIAL_LENGTH],
    pub version_major: c_int,
    pub version_minor: c_int,
    pub version_release: c_int,
    pub device_type: c_int,
    pub device_id: c_int,
}

impl Default for KinovaDevice {
    fn default() -> Self {
        KinovaDevice {
            serial_number: [0; SERIAL_LENGTH],
            model: [0; SERIAL_LENGTH],
            version_major: 0,
            version_minor: 0,
            version_release: 0,
            device_type: 0,
            device_id: 0,
        }
    }
}

/// A NUL-terminated (or full) C char array as text.
pub fn c_text(chars: &[c_char]) -> String {
    let bytes: Vec<u8> = chars
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).trim().to_string()
}

impl KinovaDevice {
    pub fn serial(&self) -> String {
        c_text(&self.serial_number)
    }

    pub fn model_name(&self) -> String {
        c_text(&self.model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    /// Sizes and offsets as g++ 12.2 (x86-64, `-std=c++11`) reports them for the structs of
    /// kinova-ros' `KinovaTypes.h` and `Kinova.API.USBCommLayerUbuntu.h` (commit 924781d3),
    /// measured once with `sizeof`/`offsetof` on the header (not kept here).
    #[test]
    fn layouts_are_the_headers() {
        assert_eq!(
            (size_of::<CartesianInfo>(), align_of::<CartesianInfo>()),
            (24, 4)
        );
        assert_eq!(
            [
                offset_of!(CartesianInfo, x),
                offset_of!(CartesianInfo, y),
                offset_of!(CartesianInfo, z),
                offset_of!(CartesianInfo, theta_x),
                offset_of!(CartesianInfo, theta_y),
                offset_of!(CartesianInfo, theta_z),
            ],
            [0, 4, 8, 12, 16, 20]
        );
        assert_eq!(
            (size_of::<FingersPosition>(), align_of::<FingersPosition>()),
            (12, 4)
        );
        assert_eq!(
            [
                offset_of!(FingersPosition, finger1),
                offset_of!(FingersPosition, finger2),
                offset_of!(FingersPosition, finger3),
            ],
            [0, 4, 8]
        );
        assert_eq!(
            (size_of::<AngularInfo>(), align_of::<AngularInfo>()),
            (28, 4)
        );
        assert_eq!(
            [
                offset_of!(AngularInfo, actuator1),
                offset_of!(AngularInfo, actuator7)
            ],
            [0, 24]
        );
        assert_eq!(
            (
                size_of::<CartesianPosition>(),
                align_of::<CartesianPosition>()
            ),
            (36, 4)
        );
        assert_eq!(
            [
                offset_of!(CartesianPosition, coordinates),
                offset_of!(CartesianPosition, fingers),
            ],
            [0, 24]
        );
        assert_eq!((size_of::<Limitation>(), align_of::<Limitation>()), (36, 4));
        assert_eq!(
            [
                offset_of!(Limitation, speed_parameter1),
                offset_of!(Limitation, speed_parameter2),
                offset_of!(Limitation, speed_parameter3),
                offset_of!(Limitation, force_parameter1),
                offset_of!(Limitation, acceleration_parameter3),
            ],
            [0, 4, 8, 12, 32]
        );
        assert_eq!(
            (size_of::<UserPosition>(), align_of::<UserPosition>()),
            (76, 4)
        );
        assert_eq!(
            [
                offset_of!(UserPosition, type_),
                offset_of!(UserPosition, delay),
                offset_of!(UserPosition, cartesian_position),
                offset_of!(UserPosition, actuators),
                offset_of!(UserPosition, hand_mode),
                offset_of!(UserPosition, fingers),
            ],
            [0, 4, 8, 32, 60, 64]
        );
        assert_eq!(
            (size_of::<TrajectoryPoint>(), align_of::<TrajectoryPoint>()),
            (120, 4)
        );
        assert_eq!(
            [
                offset_of!(TrajectoryPoint, position),
                offset_of!(TrajectoryPoint, limitations_active),
                offset_of!(TrajectoryPoint, synchro_type),
                offset_of!(TrajectoryPoint, limitations),
            ],
            [0, 76, 80, 84]
        );
        assert_eq!(
            (size_of::<TrajectoryFifo>(), align_of::<TrajectoryFifo>()),
            (12, 4)
        );
        assert_eq!(
            [
                offset_of!(TrajectoryFifo, trajectory_count),
                offset_of!(TrajectoryFifo, used_percentage),
                offset_of!(TrajectoryFifo, max_size),
            ],
            [0, 4, 8]
        );
        assert_eq!(
            (size_of::<KinovaDevice>(), align_of::<KinovaDevice>()),
            (60, 4)
        );
        assert_eq!(
            [
                offset_of!(KinovaDevice, serial_number),
                offset_of!(KinovaDevice, model),
                offset_of!(KinovaDevice, version_major),
                offset_of!(KinovaDevice, version_minor),
                offset_of!(KinovaDevice, version_release),
                offset_of!(KinovaDevice, device_type),
                offset_of!(KinovaDevice, device_id),
            ],
            [0, 20, 40, 44, 48, 52, 56]
        );
        // Enums are C ints (g++: sizeof(POSITION_TYPE) == sizeof(HAND_MODE) == 4).
        assert_eq!((size_of::<PositionType>(), size_of::<HandMode>()), (4, 4));
        assert_eq!(
            (CARTESIAN_POSITION, CARTESIAN_VELOCITY, POSITION_MODE),
            (1, 7, 1)
        );
    }

    #[test]
    fn device_text_stops_at_the_nul() {
        let mut d = KinovaDevice::default();
        for (i, b) in b"PJ00900006161920".iter().enumerate() {
            d.serial_number[i] = *b as c_char;
        }
        assert_eq!(d.serial(), "PJ00900006161920");
        assert_eq!(d.model_name(), "");
    }
}
