//! The only `unsafe` code of the workspace: the bindgen declarations and the two owner types
//! over liblcm's raw pointers (`RawLcm` over `lcm_t*`, `RawEventLog` over `lcm_eventlog_t*`).
//!
//! Everything here upholds liblcm's rules so that the safe layer above cannot break them:
//! - only one thread is inside `lcm_handle_timeout` at a time (the dispatch lock);
//! - a subscription is never removed from inside a dispatch of the same instance (upstream
//!   overruns a buffer up to 1.5.2); such removals are deferred until the dispatch returns;
//! - a handler's state outlives its C subscription (removed from C first, then freed);
//! - received bytes are only borrowed for the duration of the callback;
//! - a panic in a handler never unwinds into C.
#![allow(unsafe_code)]

use std::cell::RefCell;
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard, TryLockError};

#[allow(
    non_camel_case_types,
    non_upper_case_globals,
    non_snake_case,
    dead_code,
    clippy::all
)]
mod sys {
    include!(concat!(env!("OUT_DIR"), "/bindings.rs"));
}

/// One received message as liblcm hands it over; borrowed only during the callback.
pub(crate) struct Delivery<'a> {
    pub channel: &'a str,
    pub data: &'a [u8],
    pub recv_utime: i64,
}

/// What a subscription hands each delivery to, on the dispatching thread (the typed and raw
/// handlers of `lcm.rs`). It must not panic into C: the trampoline catches any unwinding.
pub(crate) trait Dispatch: Send + Sync + 'static {
    fn dispatch(&self, delivery: Delivery<'_>);
}

/// Handler state shared between the registry (which owns it) and the C callback (which
/// borrows it through the user-data pointer).
struct Slot<D> {
    dead: AtomicBool,
    target: D,
}

extern "C" fn trampoline<D: Dispatch>(
    rbuf: *const sys::lcm_recv_buf_t,
    channel: *const c_char,
    user: *mut c_void,
) {
    // A panic must never unwind into C; the Dispatch impl counts panics itself, this is the
    // last line of defence.
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        if rbuf.is_null() || user.is_null() {
            return;
        }
        // SAFETY: `user` is the address of a `Slot<D>` boxed in the registry of the RawLcm that
        // made this subscription; the box is freed only after `lcm_unsubscribe` returned and
        // never while a dispatch of that instance runs (dispatch lock / deferral).
        let slot = unsafe { &*(user as *const Slot<D>) };
        if slot.dead.load(Ordering::Acquire) {
            return;
        }
        // SAFETY: liblcm passes a valid receive buffer for the duration of the callback.
        let rb = unsafe { &*rbuf };
        let data: &[u8] = if rb.data.is_null() || rb.data_size == 0 {
            &[]
        } else {
            // SAFETY: data points to data_size readable bytes during the callback.
            unsafe { std::slice::from_raw_parts(rb.data as *const u8, rb.data_size as usize) }
        };
        let channel_cow = if channel.is_null() {
            std::borrow::Cow::Borrowed("")
        } else {
            // SAFETY: liblcm passes a NUL-terminated channel name valid during the callback.
            unsafe { CStr::from_ptr(channel) }.to_string_lossy()
        };
        slot.target.dispatch(Delivery {
            channel: &channel_cow,
            data,
            recv_utime: rb.recv_utime,
        });
    }));
    // Dropping a panic payload can itself panic, and that would unwind into C: leak it.
    if let Err(payload) = outcome {
        std::mem::forget(payload);
    }
}

struct Registered {
    sub: NonNull<sys::lcm_subscription_t>,
    /// The `Slot<D>` from `Box::into_raw`; freed by `drop_slot` only after the C side forgot it.
    slot: *mut (),
    dead: *const AtomicBool,
    drop_slot: unsafe fn(*mut ()),
}

/// Frees a slot made by `RawLcm::subscribe::<D>`.
///
/// # Safety
/// `p` came from `Box::into_raw(Box<Slot<D>>)` and is freed once, when no callback can use it.
unsafe fn drop_slot<D>(p: *mut ()) {
    // SAFETY: the caller's contract above: `p` is this function's `Slot<D>`, freed once.
    drop(unsafe { Box::from_raw(p as *mut Slot<D>) });
}

impl Drop for Registered {
    fn drop(&mut self) {
        // SAFETY: the registry drops an entry only after lcm_unsubscribe or lcm_destroy.
        unsafe { (self.drop_slot)(self.slot) }
    }
}

// SAFETY: the pointers are only used under the registry mutex with liblcm's own internal
// locking; the slot they point to is Send + Sync (D: Dispatch).
unsafe impl Send for Registered {}

#[derive(Default)]
struct Registry {
    next_id: u64,
    subs: HashMap<u64, Registered>,
    /// Unsubscriptions asked for while a dispatch was running; done before it ends.
    pending: Vec<u64>,
    /// True while a thread holds the dispatch lock for a dispatch: it drains `pending` and
    /// clears this flag under the registry lock, so nothing pushed while it is set is stranded.
    dispatching: bool,
}

thread_local! {
    /// Addresses of the RawLcm instances this thread is dispatching for right now.
    static DISPATCHING: RefCell<Vec<usize>> = const { RefCell::new(Vec::new()) };
}

/// Result of `RawLcm::handle_timeout`.
pub(crate) enum Handled {
    Message,
    Timeout,
    Error(std::io::Error),
    Reentrant,
}

/// Owner of one `lcm_t*`.
pub(crate) struct RawLcm {
    ptr: NonNull<sys::lcm_t>,
    dispatch: Mutex<()>,
    registry: Mutex<Registry>,
}

// SAFETY: every liblcm call is internally synchronised (lcm.h); the one rule it does not enforce,
// a single dispatching thread, is enforced by `dispatch`.
unsafe impl Send for RawLcm {}
// SAFETY: as for Send: shared references only make liblcm calls, which it synchronises.
unsafe impl Sync for RawLcm {}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A poisoned lock only means a panic elsewhere; the protected data stays consistent
    // because every critical section here is panic-free bookkeeping.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl RawLcm {
    pub fn create(url: Option<&CStr>) -> Option<RawLcm> {
        let p = url.map_or(std::ptr::null(), |u| u.as_ptr());
        // SAFETY: p is null or a valid C string; lcm_create copies what it needs.
        let ptr = NonNull::new(unsafe { sys::lcm_create(p) })?;
        Some(RawLcm {
            ptr,
            dispatch: Mutex::new(()),
            registry: Mutex::new(Registry::default()),
        })
    }

    fn key(&self) -> usize {
        self.ptr.as_ptr() as usize
    }

    fn in_dispatch(&self) -> bool {
        let key = self.key();
        DISPATCHING.with(|d| d.borrow().contains(&key))
    }

    pub fn fileno(&self) -> c_int {
        // SAFETY: ptr is a live lcm_t.
        unsafe { sys::lcm_get_fileno(self.ptr.as_ptr()) }
    }

    /// Returns liblcm's status (0 on success).
    pub fn publish(&self, channel: &CStr, data: &[u8]) -> c_int {
        let Ok(len) = u32::try_from(data.len()) else {
            return -1;
        };
        // SAFETY: channel is a C string, data is len readable bytes; liblcm copies both.
        unsafe {
            sys::lcm_publish(
                self.ptr.as_ptr(),
                channel.as_ptr(),
                data.as_ptr() as *const c_void,
                len as _,
            )
        }
    }

    pub fn subscribe<D: Dispatch>(&self, channel: &CStr, target: D) -> Option<u64> {
        // One raw pointer for the slot's whole life: moving a Box would invalidate pointers
        // derived from it, so the Box exists only at creation and at destruction.
        let slot: *mut Slot<D> = Box::into_raw(Box::new(Slot {
            dead: AtomicBool::new(false),
            target,
        }));
        // SAFETY: slot is valid; addr_of! makes no intermediate reference.
        let dead = unsafe { std::ptr::addr_of!((*slot).dead) };
        let mut reg = lock(&self.registry);
        // SAFETY: the slot outlives the subscription (see Registered); trampoline::<D> matches
        // the user-data type.
        let sub = unsafe {
            sys::lcm_subscribe(
                self.ptr.as_ptr(),
                channel.as_ptr(),
                Some(trampoline::<D>),
                slot as *mut c_void,
            )
        };
        let Some(sub) = NonNull::new(sub) else {
            // SAFETY: never handed to C successfully; freed once.
            unsafe { drop_slot::<D>(slot as *mut ()) };
            return None;
        };
        let id = reg.next_id;
        reg.next_id += 1;
        reg.subs.insert(
            id,
            Registered {
                sub,
                slot: slot as *mut (),
                dead,
                drop_slot: drop_slot::<D>,
            },
        );
        Some(id)
    }

    pub fn set_queue_capacity(&self, id: u64, capacity: c_int) -> bool {
        let reg = lock(&self.registry);
        match reg.subs.get(&id) {
            // SAFETY: the subscription is registered, hence still subscribed.
            Some(r) => unsafe {
                sys::lcm_subscription_set_queue_capacity(r.sub.as_ptr(), capacity) == 0
            },
            None => false,
        }
    }

    /// Stops deliveries to `id` at once; frees it now, or when the running dispatch ends.
    pub fn unsubscribe(&self, id: u64) {
        {
            let reg = lock(&self.registry);
            if let Some(r) = reg.subs.get(&id) {
                // SAFETY: `dead` points into the slot owned by this registry entry.
                unsafe { &*r.dead }.store(true, Ordering::Release);
            }
        }
        if self.in_dispatch() {
            lock(&self.registry).pending.push(id);
            return;
        }
        loop {
            match self.dispatch.try_lock() {
                Ok(_guard) => return self.remove(id),
                Err(TryLockError::Poisoned(e)) => {
                    let _guard = e.into_inner();
                    return self.remove(id);
                }
                Err(TryLockError::WouldBlock) => {
                    let mut reg = lock(&self.registry);
                    if reg.dispatching {
                        // The dispatcher drains this before it clears `dispatching`.
                        reg.pending.push(id);
                        return;
                    }
                    // The lock holder is between dispatches: try again.
                    drop(reg);
                    std::thread::yield_now();
                }
            }
        }
    }

    /// Caller holds the dispatch lock, and is not inside a dispatch.
    fn remove(&self, id: u64) {
        let removed = lock(&self.registry).subs.remove(&id);
        if let Some(r) = removed {
            // SAFETY: not inside a dispatch of this instance; the subscription is live.
            unsafe { sys::lcm_unsubscribe(self.ptr.as_ptr(), r.sub.as_ptr()) };
            drop(r);
        }
    }

    /// Caller holds the dispatch lock. With `finish`, clears `dispatching` once nothing is left.
    fn drain_pending(&self, finish: bool) {
        loop {
            let batch = {
                let mut reg = lock(&self.registry);
                if reg.pending.is_empty() {
                    if finish {
                        reg.dispatching = false;
                    }
                    return;
                }
                std::mem::take(&mut reg.pending)
            };
            for id in batch {
                self.remove(id);
            }
        }
    }

    pub fn handle_timeout(&self, timeout_ms: c_int) -> Handled {
        if self.in_dispatch() {
            return Handled::Reentrant;
        }
        let _guard = lock(&self.dispatch);
        lock(&self.registry).dispatching = true;
        self.drain_pending(false);
        let key = self.key();
        DISPATCHING.with(|d| d.borrow_mut().push(key));
        // SAFETY: ptr is live; only this thread dispatches (dispatch lock).
        let rc = unsafe { sys::lcm_handle_timeout(self.ptr.as_ptr(), timeout_ms) };
        // Read errno before anything else can change it.
        let err = (rc < 0).then(std::io::Error::last_os_error);
        DISPATCHING.with(|d| {
            let mut d = d.borrow_mut();
            if let Some(pos) = d.iter().rposition(|k| *k == key) {
                d.remove(pos);
            }
        });
        self.drain_pending(true);
        match (rc, err) {
            (r, _) if r > 0 => Handled::Message,
            (0, _) => Handled::Timeout,
            (_, e) => Handled::Error(
                e.unwrap_or_else(|| std::io::Error::other("lcm_handle_timeout failed")),
            ),
        }
    }
}

impl Drop for RawLcm {
    fn drop(&mut self) {
        // SAFETY: no other reference exists (we are in drop); destroying the instance also
        // frees its subscriptions, after which the slots can go.
        unsafe { sys::lcm_destroy(self.ptr.as_ptr()) };
        lock(&self.registry).subs.clear();
    }
}

/// One event of an LCM log file as owned Rust values.
pub(crate) struct RawEvent {
    pub eventnum: i64,
    pub timestamp: i64,
    pub channel: Vec<u8>,
    pub data: Vec<u8>,
}

/// Owner of one `lcm_eventlog_t*`.
pub(crate) struct RawEventLog {
    ptr: NonNull<sys::lcm_eventlog_t>,
}

// SAFETY: the log is a FILE* plus bookkeeping, usable from any one thread at a time (&mut self).
unsafe impl Send for RawEventLog {}

impl RawEventLog {
    pub fn open(path: &CStr, mode: &CStr) -> Option<RawEventLog> {
        // SAFETY: both are valid C strings.
        let ptr = unsafe { sys::lcm_eventlog_create(path.as_ptr(), mode.as_ptr()) };
        NonNull::new(ptr).map(|ptr| RawEventLog { ptr })
    }

    /// `None` at the end of the log or at a corrupt tail (liblcm does not tell them apart).
    pub fn read_next(&mut self) -> Option<RawEvent> {
        // SAFETY: ptr is live and used by this thread only (&mut self).
        let ev = unsafe { sys::lcm_eventlog_read_next_event(self.ptr.as_ptr()) };
        if ev.is_null() {
            return None;
        }
        // SAFETY: a non-null event is fully initialised by liblcm until freed below.
        let out = unsafe {
            let e = &*ev;
            let channel = if e.channel.is_null() || e.channellen <= 0 {
                Vec::new()
            } else {
                std::slice::from_raw_parts(e.channel as *const u8, e.channellen as usize).to_vec()
            };
            let data = if e.data.is_null() || e.datalen <= 0 {
                Vec::new()
            } else {
                std::slice::from_raw_parts(e.data as *const u8, e.datalen as usize).to_vec()
            };
            RawEvent {
                eventnum: e.eventnum,
                timestamp: e.timestamp,
                channel,
                data,
            }
        };
        // SAFETY: ev came from lcm_eventlog_read_next_event and is freed once.
        unsafe { sys::lcm_eventlog_free_event(ev) };
        Some(out)
    }

    /// liblcm numbers written events with its own counter (starting at 0 on every open); set it
    /// so that appended events continue the numbering of the existing log.
    pub fn set_next_eventnum(&mut self, n: i64) {
        // SAFETY: ptr is live; eventcount is a plain public field of lcm_eventlog_t.
        unsafe { (*self.ptr.as_ptr()).eventcount = n };
    }

    pub fn seek_to_timestamp(&mut self, ts: i64) -> bool {
        // SAFETY: ptr is live.
        unsafe { sys::lcm_eventlog_seek_to_timestamp(self.ptr.as_ptr(), ts) == 0 }
    }

    pub fn write(&mut self, eventnum: i64, timestamp: i64, channel: &CString, data: &[u8]) -> bool {
        let (Ok(channellen), Ok(datalen)) = (
            i32::try_from(channel.as_bytes().len()),
            i32::try_from(data.len()),
        ) else {
            return false;
        };
        let mut ev = sys::lcm_eventlog_event_t {
            eventnum,
            timestamp,
            channellen,
            datalen,
            channel: channel.as_ptr() as *mut c_char,
            data: data.as_ptr() as *mut c_void,
        };
        // SAFETY: liblcm only reads the event's buffers, which live across the call.
        unsafe { sys::lcm_eventlog_write_event(self.ptr.as_ptr(), &mut ev) == 0 }
    }
}

impl Drop for RawEventLog {
    fn drop(&mut self) {
        // SAFETY: ptr is live and dropped once; destroy flushes and closes the file.
        unsafe { sys::lcm_eventlog_destroy(self.ptr.as_ptr()) };
    }
}
