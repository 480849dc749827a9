//! The real MICO: a [`Driver`] over Kinova's USB SDK (`kinova::Sdk`, loaded at run time).
//!
//! Opening: `InitAPI`, `GetDevices`, `SetActiveDevice` (the first arm), `StartControlAPI`,
//! `SetCartesianControl`, `MoveHome` (waited for), `InitFingers`. Each control period
//! ([`Driver::step`], 100 Hz) reads `GetCartesianPosition` and feeds the target to the arm's
//! trajectory FIFO by the chosen [`Feed`]; a halt is `EraseAllTrajectories`; closing is a halt,
//! `StopControlAPI`, `CloseAPI`, also when the driver is dropped without being closed (a panic).
//! Frames and units are converted by `kinova::frames` only (the base frame: [`KinovaConfig`]).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use kinova::codes;
use kinova::frames::{self, BaseFrame};
use kinova::types::{
    TrajectoryPoint, UserPosition, CARTESIAN_POSITION, CARTESIAN_VELOCITY, POSITION_MODE,
};
use kinova::{Sdk, SdkError};

use crate::geometry::{angle_between, clamp_norm3, norm3, sub3};
use crate::mico::{ArmState, ArmTarget, Driver, DriverError};

/// How the planner's target reaches the arm's FIFO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feed {
    /// When the target changed: `EraseAllTrajectories`, then the target as one
    /// `CARTESIAN_POSITION` point with the command's speed caps (kinova-ros' way to a pose,
    /// repeated at the driver's rate). The arm's own trajectory generator moves it.
    Replace,
    /// Every period: a `CARTESIAN_VELOCITY` point toward the target, proportional to the
    /// error ([`VELOCITY_TAU_S`]) within the speed caps (kinova-ros' velocity control).
    Velocity,
}

impl Feed {
    pub fn name(self) -> &'static str {
        match self {
            Feed::Replace => "replace",
            Feed::Velocity => "velocity",
        }
    }

    pub fn parse(s: &str) -> Option<Feed> {
        match s {
            "replace" => Some(Feed::Replace),
            "velocity" => Some(Feed::Velocity),
            _ => None,
        }
    }
}

/// The velocity feed's time constant: the commanded velocity is the error over this, s.
pub const VELOCITY_TAU_S: f64 = 0.03;
/// Within this of the target the arm has arrived (m, rad, finger units): looser than the
/// simulation's, as a real arm's controller settles within a few millimetres.
const ARRIVED: (f64, f64, f64) = (2e-3, 0.01, 50.0);
/// How long `MoveHome` may take.
const HOME_TIMEOUT: Duration = Duration::from_secs(30);

/// Where the SDK is and how the arm stands on the table.
#[derive(Debug, Clone, PartialEq)]
pub struct KinovaConfig {
    /// The folder holding `USBCommandLayerUbuntu.so` and `USBCommLayerUbuntu.so`.
    pub sdk: PathBuf,
    /// Kinova's base frame in the table frame.
    pub frame: BaseFrame,
    pub feed: Feed,
}

/// The MICO through the SDK.
pub struct KinovaArm {
    sdk: Sdk,
    frame: BaseFrame,
    feed: Feed,
    target: Option<ArmTarget>,
    /// The target last put in the FIFO (replace feed).
    sent: Option<ArmTarget>,
    state: ArmState,
    closed: bool,
    /// The arm's serial number, as `GetDevices` gave it.
    serial: String,
}

fn call_error(e: SdkError) -> DriverError {
    match e {
        SdkError::Call { call, code } => DriverError::Call {
            call,
            code: code.into(),
            name: codes::name(code).to_string(),
            hint: codes::hint(code).to_string(),
        },
        other => DriverError::Setup(other.to_string()),
    }
}

impl KinovaArm {
    /// Loads the SDK, takes the arm and moves it home. The SDK folder must be on the loader's
    /// search path from the process' start (`telestudy node mico --kinova-sdk` re-executes
    /// itself so; see `kinova::COMM_LAYER`).
    pub fn open(config: &KinovaConfig) -> Result<KinovaArm, DriverError> {
        let path = std::env::var_os("LD_LIBRARY_PATH");
        if !kinova::search_path_holds(&config.sdk, path.as_deref()) {
            return Err(DriverError::Setup(format!(
                "the Kinova SDK folder {} is not on LD_LIBRARY_PATH, which its command layer \
                 needs to load {} (telestudy node mico --kinova-sdk sets it)",
                config.sdk.display(),
                kinova::COMM_LAYER
            )));
        }
        let sdk = Sdk::load(&config.sdk).map_err(call_error)?;
        let mut arm = KinovaArm {
            sdk,
            frame: config.frame,
            feed: config.feed,
            target: None,
            sent: None,
            state: ArmState {
                position: [0.0; 3],
                orientation: [1.0, 0.0, 0.0, 0.0],
                finger_turns: [0.0; 3],
                moving: false,
            },
            // Nothing to close until InitAPI went through.
            closed: true,
            serial: String::new(),
        };
        if let Err(e) = arm.sdk.init_api() {
            // kinova-ros closes the API whatever InitAPI said; so do we, and say InitAPI's code.
            let _ = arm.sdk.close_api();
            return Err(call_error(e));
        }
        arm.closed = false;
        if let Err(e) = arm.take() {
            // Let go of what was taken; the first error is the one to say.
            let _ = arm.close();
            return Err(e);
        }
        Ok(arm)
    }

    fn take(&mut self) -> Result<(), DriverError> {
        let devices = self.sdk.devices().map_err(call_error)?;
        let Some(device) = devices.first() else {
            return Err(call_error(SdkError::Call {
                call: "GetDevices",
                code: codes::ERROR_NO_DEVICE_FOUND,
            }));
        };
        self.serial = device.serial();
        self.sdk.set_active_device(device).map_err(call_error)?;
        self.sdk.start_control_api().map_err(call_error)?;
        self.sdk.set_cartesian_control().map_err(call_error)?;
        self.sdk.move_home().map_err(call_error)?;
        self.wait_until_still()?;
        self.sdk.init_fingers().map_err(call_error)?;
        self.wait_until_still()?;
        self.read()
    }

    /// Waits (wall clock) until the FIFO is empty and two reads 50 ms apart agree.
    fn wait_until_still(&mut self) -> Result<(), DriverError> {
        let start = Instant::now();
        let mut last: Option<ArmState> = None;
        loop {
            self.read()?;
            let fifo = self.sdk.global_trajectory_info().map_err(call_error)?;
            let s = self.state;
            let still = last.is_some_and(|l| {
                norm3(sub3(l.position, s.position)) < 5e-4
                    && angle_between(l.orientation, s.orientation) < 1e-3
                    && (0..3).all(|i| (l.finger_turns[i] - s.finger_turns[i]).abs() < 5.0)
            });
            if fifo.trajectory_count == 0 && still {
                return Ok(());
            }
            if start.elapsed() > HOME_TIMEOUT {
                return Err(DriverError::Lost(format!(
                    "the arm did not come to rest within {} s of MoveHome",
                    HOME_TIMEOUT.as_secs()
                )));
            }
            last = Some(s);
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The arm's serial number.
    pub fn serial(&self) -> &str {
        &self.serial
    }

    fn read(&mut self) -> Result<(), DriverError> {
        let c = self.sdk.cartesian_position().map_err(call_error)?;
        let (position, orientation) = self.frame.from_kinova(&c.coordinates);
        let finger_turns = frames::fingers_from_sdk(&c.fingers);
        let moving = self.target.is_some_and(|t| {
            let (p, o, f) = ARRIVED;
            norm3(sub3(t.position, position)) > p
                || angle_between(t.orientation, orientation) > o
                || (0..3).any(|i| (t.finger_turns[i] - finger_turns[i]).abs() > f)
        });
        self.state = ArmState {
            position,
            orientation,
            finger_turns,
            moving,
        };
        Ok(())
    }

    /// The trajectory point that asks for `t` (position feed).
    pub fn position_point(&self, t: &ArmTarget) -> TrajectoryPoint {
        let mut p = TrajectoryPoint {
            position: UserPosition {
                type_: CARTESIAN_POSITION,
                cartesian_position: self.frame.to_kinova(t.position, t.orientation),
                hand_mode: POSITION_MODE,
                fingers: frames::fingers_to_sdk(t.finger_turns),
                ..Default::default()
            },
            limitations_active: 1,
            ..Default::default()
        };
        p.limitations.speed_parameter1 = t.max_linear_speed as f32;
        p.limitations.speed_parameter2 = t.max_angular_speed as f32;
        p
    }

    /// The velocity point toward `t` from the arm's last read state (velocity feed).
    pub fn velocity_point(&self, t: &ArmTarget) -> TrajectoryPoint {
        let s = &self.state;
        let linear = clamp_norm3(
            sub3(t.position, s.position).map(|e| e / VELOCITY_TAU_S),
            t.max_linear_speed,
        );
        let error = frames::rotation_vector(frames::compose(
            t.orientation,
            [
                s.orientation[0],
                -s.orientation[1],
                -s.orientation[2],
                -s.orientation[3],
            ],
        ));
        let angular = clamp_norm3(error.map(|e| e / VELOCITY_TAU_S), t.max_angular_speed);
        let (v, w) = (
            self.frame.vector_to_kinova(linear),
            self.frame.vector_to_kinova(angular),
        );
        let mut p = TrajectoryPoint {
            position: UserPosition {
                type_: CARTESIAN_VELOCITY,
                hand_mode: POSITION_MODE,
                fingers: frames::fingers_to_sdk(t.finger_turns),
                ..Default::default()
            },
            ..Default::default()
        };
        let c = &mut p.position.cartesian_position;
        (c.x, c.y, c.z) = (v[0] as f32, v[1] as f32, v[2] as f32);
        (c.theta_x, c.theta_y, c.theta_z) = (w[0] as f32, w[1] as f32, w[2] as f32);
        p
    }
}

impl Driver for KinovaArm {
    fn set_target(&mut self, target: &ArmTarget, _now: i64) -> Result<(), DriverError> {
        // Sent at the driver's rate, by `step`.
        self.target = Some(*target);
        Ok(())
    }

    fn halt(&mut self, _now: i64) -> Result<(), DriverError> {
        self.target = None;
        self.sent = None;
        self.sdk.erase_all_trajectories().map_err(call_error)?;
        self.state.moving = false;
        Ok(())
    }

    fn step(&mut self, _now: i64) -> Result<(), DriverError> {
        self.read()?;
        let Some(t) = self.target else {
            return Ok(());
        };
        match self.feed {
            Feed::Replace => {
                if self.sent != Some(t) {
                    self.sdk.erase_all_trajectories().map_err(call_error)?;
                    let p = self.position_point(&t);
                    self.sdk.send_advance_trajectory(&p).map_err(call_error)?;
                    self.sent = Some(t);
                }
            }
            Feed::Velocity => {
                if self.state.moving {
                    let p = self.velocity_point(&t);
                    self.sdk.send_advance_trajectory(&p).map_err(call_error)?;
                }
            }
        }
        Ok(())
    }

    fn state(&self) -> ArmState {
        self.state
    }

    fn close(&mut self) -> Result<(), DriverError> {
        if self.closed {
            return Ok(());
        }
        self.closed = true;
        // Every step is tried, the first failure is the one reported.
        let erased = self.sdk.erase_all_trajectories();
        let stopped = self.sdk.stop_control_api();
        let closed = self.sdk.close_api();
        erased.and(stopped).and(closed).map_err(call_error)
    }
}

impl Drop for KinovaArm {
    fn drop(&mut self) {
        // A path that did not close (a panic): leave the arm stopped and the API closed.
        let _ = self.close();
    }
}
