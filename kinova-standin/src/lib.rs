//! A stand-in for Kinova's USB command layer, for tests and for a lab without an arm: the
//! symbols the MICO driver calls, with the SDK's C layouts (`kinova::types`), around the
//! simulated MICO (`rig::mico::SimArm`, in Kinova's base frame) behind a trajectory FIFO, as the
//! arm's controller has one.
//!
//! - `InitAPI` loads the comm layer **by bare name** (`USBCommLayerUbuntu.so`), as the real
//!   command layer does: 2002 (`ERROR_LOAD_COMM_DLL`) unless its folder is on the loader's
//!   search path; the comm layer's `InitCommunication` then says whether an arm is there (1015).
//! - A `CARTESIAN_POSITION` point is executed after the ones before it: the arm moves to it at
//!   its speed limits (the point's `Limitations` when active, else the MICO's defaults) and
//!   then takes the next. A `CARTESIAN_VELOCITY` point is held for [`VELOCITY_HOLD_S`] only, so
//!   velocities must keep coming. `EraseAllTrajectories` empties the FIFO and stops the arm.
//! - Time is the host's monotonic clock since `InitAPI`, times `KINOVA_STANDIN_TIME_SCALE`
//!   (default 1) to follow a rig run faster than the wall clock; the arm integrates on each call.
//! - Every call is appended to `KINOVA_STANDIN_LOG` (when set) as one line:
//!   `<µs since the epoch> <Call> <what it carried>`.

use std::collections::VecDeque;
use std::fs::File;
use std::io::Write;
use std::os::raw::c_int;
use std::sync::Mutex;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use kinova::codes::{ERROR_LOAD_COMM_DLL, NO_ERROR_KINOVA};
use kinova::frames::{compose, euler_xyz_from_quat, from_rotation_vector, quat_from_euler_xyz};
use kinova::types::{
    CartesianPosition, KinovaDevice, TrajectoryFifo, TrajectoryPoint, CARTESIAN_POSITION,
    CARTESIAN_VELOCITY, POSITION_MODE,
};
use rig::geometry::{clamp_norm3, norm3};
use rig::mico::{ArmTarget, Driver, MicoConfig, SimArm};

/// How long the arm follows one velocity point, s (one 100 Hz control period).
pub const VELOCITY_HOLD_S: f64 = 0.01;
/// The FIFO's capacity (`GetGlobalTrajectoryInfo`'s `MaxSize`).
pub const FIFO_SIZE: usize = 64;
/// The stand-in's home in Kinova's base frame: the study's home above the base with the base
/// frame turned half a turn from the table's (the default `--base-yaw-deg 180`).
pub const HOME: [f64; 3] = [0.0, -0.25, 0.30];
const HOME_ORIENTATION: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

const ERROR_API_NOT_INITIALIZED: c_int = 2101;
const ERROR_INVALID_PARAM: c_int = 2100;
const ERROR_INIT_COMM_METHOD: c_int = 2006;
const ERROR_OPERATION_INCOMPLETED: c_int = 1016;

#[derive(Debug, Clone, Copy)]
enum Point {
    Position(ArmTarget),
    /// m/s and rad/s (base frame), already within the arm's limits; fingers as targets.
    Velocity {
        linear: [f64; 3],
        angular: [f64; 3],
        fingers: [f64; 3],
    },
}

struct Arm {
    sim: SimArm,
    fifo: VecDeque<Point>,
    /// The point being executed and, for a velocity, when it ends (µs).
    current: Option<(Point, Option<i64>)>,
    start: Instant,
    scale: f64,
    /// When the arm last finished a point (or was last found idle), µs.
    free_since: i64,
    control: bool,
    _comm: libloading::Library,
}

struct StandIn {
    arm: Option<Arm>,
    log: Option<File>,
}

static STATE: Mutex<StandIn> = Mutex::new(StandIn {
    arm: None,
    log: None,
});

fn wall_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

impl StandIn {
    fn record(&mut self, call: &str, detail: std::fmt::Arguments) {
        if self.log.is_none() {
            if let Some(path) = std::env::var_os("KINOVA_STANDIN_LOG") {
                self.log = File::options().create(true).append(true).open(path).ok();
            }
        }
        if let Some(f) = &mut self.log {
            // One write per line, so a reader never sees half a call.
            let line = format!("{} {call} {detail}\n", wall_us());
            let _ = f.write_all(line.as_bytes());
        }
    }
}

impl Arm {
    fn now(&self) -> i64 {
        (self.start.elapsed().as_secs_f64() * self.scale * 1e6) as i64
    }

    fn defaults() -> (f64, f64) {
        let c = MicoConfig::default();
        (c.max_linear_speed, c.max_angular_speed)
    }

    /// Integrates the arm to now, taking the FIFO's points in turn: a point waiting behind
    /// another starts when that one ended, not at the next call.
    fn advance(&mut self) {
        let now = self.now();
        loop {
            match self.current {
                Some((Point::Velocity { .. }, Some(until))) if now >= until => {
                    // SimArm's Driver calls cannot fail.
                    let _ = self.sim.step(until);
                    let _ = self.sim.halt(until);
                    self.free_since = until;
                    self.current = None;
                }
                Some((Point::Position(_), _)) => {
                    let _ = self.sim.step(now);
                    if self.sim.state().moving {
                        return;
                    }
                    self.free_since = now;
                    self.current = None;
                }
                Some(_) => {
                    let _ = self.sim.step(now);
                    return;
                }
                None => {
                    let Some(next) = self.fifo.pop_front() else {
                        let _ = self.sim.step(now);
                        self.free_since = now;
                        return;
                    };
                    self.start(next, self.free_since.min(now));
                }
            }
        }
    }

    fn start(&mut self, next: Point, at: i64) {
        match next {
            Point::Position(t) => {
                let _ = self.sim.set_target(&t, at);
                self.current = Some((next, None));
            }
            Point::Velocity {
                linear,
                angular,
                fingers,
            } => {
                // Where one hold at this velocity takes the arm from where it is.
                let h = VELOCITY_HOLD_S;
                let _ = self.sim.step(at);
                let st = self.sim.state();
                let target = ArmTarget {
                    position: std::array::from_fn(|i| st.position[i] + linear[i] * h),
                    orientation: compose(
                        from_rotation_vector(angular.map(|x| x * h)),
                        st.orientation,
                    ),
                    finger_turns: fingers,
                    max_linear_speed: norm3(linear).max(1e-9),
                    max_angular_speed: norm3(angular).max(1e-9),
                };
                let _ = self.sim.set_target(&target, at);
                self.current = Some((next, Some(at + (h * 1e6) as i64)));
            }
        }
    }

    fn erase(&mut self) {
        let now = self.now();
        self.fifo.clear();
        self.current = None;
        let _ = self.sim.halt(now);
        self.free_since = now;
    }

    /// The FIFO's point for `p`.
    fn point(&self, p: &TrajectoryPoint, advanced: bool) -> Result<Point, c_int> {
        let (lin, ang) = if p.limitations_active == 1 {
            (
                p.limitations.speed_parameter1 as f64,
                p.limitations.speed_parameter2 as f64,
            )
        } else {
            Arm::defaults()
        };
        let u = &p.position;
        let s = self.sim.state();
        let fingers = if u.hand_mode == POSITION_MODE {
            [u.fingers.finger1, u.fingers.finger2, u.fingers.finger3].map(|f| f as f64)
        } else {
            s.finger_turns
        };
        let c = &u.cartesian_position;
        let v = [c.x, c.y, c.z].map(|x| x as f64);
        let w = [c.theta_x, c.theta_y, c.theta_z].map(|x| x as f64);
        if v.iter().chain(&w).any(|x| !x.is_finite()) || lin <= 0.0 || ang <= 0.0 {
            return Err(ERROR_INVALID_PARAM);
        }
        match u.type_ {
            CARTESIAN_POSITION => Ok(Point::Position(ArmTarget {
                position: v,
                orientation: quat_from_euler_xyz(w),
                finger_turns: fingers,
                max_linear_speed: lin,
                max_angular_speed: ang,
            })),
            CARTESIAN_VELOCITY if advanced => {
                // At the commanded velocity, within the arm's limits.
                let (speed_cap, turn_cap) = Arm::defaults();
                Ok(Point::Velocity {
                    linear: clamp_norm3(v, speed_cap),
                    angular: clamp_norm3(w, turn_cap),
                    fingers,
                })
            }
            _ => Err(ERROR_INVALID_PARAM),
        }
    }
}

fn with<R>(f: impl FnOnce(&mut StandIn) -> R) -> R {
    let mut s = STATE.lock().unwrap_or_else(|e| e.into_inner());
    f(&mut s)
}

/// Runs `f` on the initialised arm (advanced to now), or says 2101.
fn with_arm(call: &str, f: impl FnOnce(&mut Arm) -> (c_int, String)) -> c_int {
    with(|s| {
        let (code, detail) = match &mut s.arm {
            Some(arm) => {
                arm.advance();
                f(arm)
            }
            None => (ERROR_API_NOT_INITIALIZED, String::new()),
        };
        s.record(call, format_args!("{code} {detail}"));
        code
    })
}

/// `int InitAPI(void)`.
#[no_mangle]
pub extern "C" fn InitAPI() -> c_int {
    with(|s| {
        // SAFETY: loading the comm layer stand-in runs no initialiser of its own.
        let comm = unsafe { libloading::Library::new(kinova::COMM_LAYER) };
        let code = match comm {
            Err(_) => ERROR_LOAD_COMM_DLL,
            Ok(comm) => {
                // SAFETY: `int InitCommunication(void)`, the comm layer's prototype.
                let init =
                    unsafe { comm.get::<unsafe extern "C" fn() -> c_int>(b"InitCommunication\0") };
                match init {
                    Err(_) => ERROR_INIT_COMM_METHOD,
                    Ok(init) => {
                        // SAFETY: resolved above from the loaded comm layer.
                        let code = unsafe { init() };
                        if code == NO_ERROR_KINOVA {
                            let scale = std::env::var("KINOVA_STANDIN_TIME_SCALE")
                                .ok()
                                .and_then(|v| v.parse::<f64>().ok())
                                .filter(|v| v.is_finite() && *v > 0.0)
                                .unwrap_or(1.0);
                            s.arm = Some(Arm {
                                sim: SimArm::at(HOME, HOME_ORIENTATION),
                                fifo: VecDeque::new(),
                                current: None,
                                start: Instant::now(),
                                scale,
                                free_since: 0,
                                control: false,
                                _comm: comm,
                            });
                        }
                        code
                    }
                }
            }
        };
        s.record("InitAPI", format_args!("{code}"));
        code
    })
}

/// `int CloseAPI(void)`.
#[no_mangle]
pub extern "C" fn CloseAPI() -> c_int {
    with(|s| {
        s.arm = None;
        s.record("CloseAPI", format_args!("{NO_ERROR_KINOVA}"));
        NO_ERROR_KINOVA
    })
}

/// `int GetDevices(KinovaDevice devices[MAX_KINOVA_DEVICE], int &result)`.
///
/// # Safety
/// `devices` points to `MAX_KINOVA_DEVICE` devices, `result` to an int (or either is null).
#[no_mangle]
pub unsafe extern "C" fn GetDevices(devices: *mut KinovaDevice, result: *mut c_int) -> c_int {
    let present = with(|s| s.arm.is_some());
    let mut d = KinovaDevice::default();
    for (i, b) in b"STANDIN-0001".iter().enumerate() {
        d.serial_number[i] = *b as std::os::raw::c_char;
    }
    for (i, b) in b"MICO".iter().enumerate() {
        d.model[i] = *b as std::os::raw::c_char;
    }
    d.device_id = 1;
    let (n, code) = if present {
        (1, NO_ERROR_KINOVA)
    } else {
        (0, ERROR_API_NOT_INITIALIZED)
    };
    // SAFETY: the caller's array holds MAX_KINOVA_DEVICE ≥ 1 devices; `result` an int.
    unsafe {
        if n > 0 && !devices.is_null() {
            *devices = d;
        }
        if let Some(r) = result.as_mut() {
            *r = code;
        }
    }
    with(|s| s.record("GetDevices", format_args!("{code} {n}")));
    n
}

/// `int SetActiveDevice(KinovaDevice device)`.
#[no_mangle]
pub extern "C" fn SetActiveDevice(device: KinovaDevice) -> c_int {
    with_arm("SetActiveDevice", |_| (NO_ERROR_KINOVA, device.serial()))
}

/// `int StartControlAPI(void)`.
#[no_mangle]
pub extern "C" fn StartControlAPI() -> c_int {
    with_arm("StartControlAPI", |a| {
        a.control = true;
        (NO_ERROR_KINOVA, String::new())
    })
}

/// `int StopControlAPI(void)`.
#[no_mangle]
pub extern "C" fn StopControlAPI() -> c_int {
    with_arm("StopControlAPI", |a| {
        a.control = false;
        a.erase();
        (NO_ERROR_KINOVA, String::new())
    })
}

/// `int SetCartesianControl(void)`.
#[no_mangle]
pub extern "C" fn SetCartesianControl() -> c_int {
    with_arm("SetCartesianControl", |_| (NO_ERROR_KINOVA, String::new()))
}

/// `int MoveHome(void)`: the FIFO is replaced by the home pose.
#[no_mangle]
pub extern "C" fn MoveHome() -> c_int {
    with_arm("MoveHome", |a| {
        let (lin, ang) = Arm::defaults();
        a.erase();
        a.fifo.push_back(Point::Position(ArmTarget {
            position: HOME,
            orientation: HOME_ORIENTATION,
            finger_turns: a.sim.state().finger_turns,
            max_linear_speed: lin,
            max_angular_speed: ang,
        }));
        a.advance();
        (NO_ERROR_KINOVA, String::new())
    })
}

/// `int InitFingers(void)`: the fingers open.
#[no_mangle]
pub extern "C" fn InitFingers() -> c_int {
    with_arm("InitFingers", |a| {
        let (lin, ang) = Arm::defaults();
        let s = a.sim.state();
        a.fifo.push_back(Point::Position(ArmTarget {
            position: s.position,
            orientation: s.orientation,
            finger_turns: [0.0; 3],
            max_linear_speed: lin,
            max_angular_speed: ang,
        }));
        a.advance();
        (NO_ERROR_KINOVA, String::new())
    })
}

/// `int EraseAllTrajectories(void)`.
#[no_mangle]
pub extern "C" fn EraseAllTrajectories() -> c_int {
    with_arm("EraseAllTrajectories", |a| {
        let n = a.fifo.len() + usize::from(a.current.is_some());
        a.erase();
        (NO_ERROR_KINOVA, format!("erased={n}"))
    })
}

fn send(call: &str, point: &TrajectoryPoint, advanced: bool) -> c_int {
    with_arm(call, |a| {
        let c = &point.position.cartesian_position;
        let f = &point.position.fingers;
        let detail = format!(
            "type={} xyz={:.4},{:.4},{:.4} theta={:.4},{:.4},{:.4} fingers={:.0},{:.0},{:.0} limits={}",
            point.position.type_,
            c.x,
            c.y,
            c.z,
            c.theta_x,
            c.theta_y,
            c.theta_z,
            f.finger1,
            f.finger2,
            f.finger3,
            point.limitations_active
        );
        if !a.control {
            return (ERROR_API_NOT_INITIALIZED, detail);
        }
        if a.fifo.len() >= FIFO_SIZE {
            return (ERROR_OPERATION_INCOMPLETED, detail);
        }
        match a.point(point, advanced) {
            Ok(p) => {
                a.fifo.push_back(p);
                a.advance();
                (NO_ERROR_KINOVA, detail)
            }
            Err(code) => (code, detail),
        }
    })
}

/// `int SendBasicTrajectory(TrajectoryPoint trajectory)`: its limitations are ignored.
#[no_mangle]
pub extern "C" fn SendBasicTrajectory(trajectory: TrajectoryPoint) -> c_int {
    let mut p = trajectory;
    p.limitations_active = 0;
    send("SendBasicTrajectory", &p, false)
}

/// `int SendAdvanceTrajectory(TrajectoryPoint trajectory)`.
#[no_mangle]
pub extern "C" fn SendAdvanceTrajectory(trajectory: TrajectoryPoint) -> c_int {
    send("SendAdvanceTrajectory", &trajectory, true)
}

/// `int GetCartesianPosition(CartesianPosition &Response)`.
///
/// # Safety
/// `response` points to a writable `CartesianPosition` (or is null: 2100).
#[no_mangle]
pub unsafe extern "C" fn GetCartesianPosition(response: *mut CartesianPosition) -> c_int {
    // SAFETY: a C++ reference: valid or (by mistake) null, which is refused.
    let Some(out) = (unsafe { response.as_mut() }) else {
        return ERROR_INVALID_PARAM;
    };
    with_arm("GetCartesianPosition", |a| {
        let s = a.sim.state();
        let e = euler_xyz_from_quat(s.orientation);
        out.coordinates.x = s.position[0] as f32;
        out.coordinates.y = s.position[1] as f32;
        out.coordinates.z = s.position[2] as f32;
        out.coordinates.theta_x = e[0] as f32;
        out.coordinates.theta_y = e[1] as f32;
        out.coordinates.theta_z = e[2] as f32;
        out.fingers.finger1 = s.finger_turns[0] as f32;
        out.fingers.finger2 = s.finger_turns[1] as f32;
        out.fingers.finger3 = s.finger_turns[2] as f32;
        let p = s.position;
        (
            NO_ERROR_KINOVA,
            format!("xyz={:.4},{:.4},{:.4}", p[0], p[1], p[2]),
        )
    })
}

/// `int GetGlobalTrajectoryInfo(TrajectoryFIFO &Response)`.
///
/// # Safety
/// `response` points to a writable `TrajectoryFIFO` (or is null: 2100).
#[no_mangle]
pub unsafe extern "C" fn GetGlobalTrajectoryInfo(response: *mut TrajectoryFifo) -> c_int {
    // SAFETY: a C++ reference: valid or (by mistake) null, which is refused.
    let Some(out) = (unsafe { response.as_mut() }) else {
        return ERROR_INVALID_PARAM;
    };
    with_arm("GetGlobalTrajectoryInfo", |a| {
        let n = a.fifo.len() + usize::from(a.current.is_some());
        *out = TrajectoryFifo {
            trajectory_count: n as u32,
            used_percentage: 100.0 * n as f32 / FIFO_SIZE as f32,
            max_size: FIFO_SIZE as u32,
        };
        (NO_ERROR_KINOVA, format!("count={n}"))
    })
}
