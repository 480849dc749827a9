//! The safe LCM instance: publish, subscribe with guards, dispatch.

use std::ffi::CString;
use std::marker::PhantomData;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::codec::DecodeError;
use crate::ffi::{Delivery, Dispatch, Handled, RawLcm};
use crate::{Error, Message};

/// One LCM instance (one `lcm_t*`). `Send + Sync`; clone it cheaply to share.
#[derive(Clone)]
pub struct Lcm {
    raw: Arc<RawLcm>,
    url: Option<String>,
}

impl std::fmt::Debug for Lcm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lcm").field("url", &self.url).finish()
    }
}

/// A decoded (or undecodable) message handed to a typed handler.
#[derive(Debug)]
pub struct Received<T> {
    pub channel: String,
    /// When liblcm received it, µs since the epoch (receiver clock).
    pub recv_utime: i64,
    pub message: Result<T, DecodeError>,
}

/// A message as bytes, copied out of liblcm's buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    pub channel: String,
    pub recv_utime: i64,
    pub data: Vec<u8>,
}

/// Counters of one subscription, readable while it runs.
#[derive(Debug, Default)]
pub struct SubscriptionStats {
    received: AtomicU64,
    bytes: AtomicU64,
    decode_errors: AtomicU64,
    handler_panics: AtomicU64,
}

/// A snapshot of [`SubscriptionStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatsSnapshot {
    pub received: u64,
    pub bytes: u64,
    pub decode_errors: u64,
    pub handler_panics: u64,
}

impl SubscriptionStats {
    pub fn snapshot(&self) -> StatsSnapshot {
        StatsSnapshot {
            received: self.received.load(Ordering::Relaxed),
            bytes: self.bytes.load(Ordering::Relaxed),
            decode_errors: self.decode_errors.load(Ordering::Relaxed),
            handler_panics: self.handler_panics.load(Ordering::Relaxed),
        }
    }
}

/// Guard of a subscription: dropping it unsubscribes. Dropped inside a handler, the removal is
/// deferred until that dispatch returns (deliveries stop at once either way).
pub struct Subscription {
    raw: Arc<RawLcm>,
    id: u64,
    stats: Arc<SubscriptionStats>,
}

impl std::fmt::Debug for Subscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscription")
            .field("id", &self.id)
            .field("stats", &self.stats.snapshot())
            .finish()
    }
}

impl Subscription {
    pub fn stats(&self) -> StatsSnapshot {
        self.stats.snapshot()
    }

    /// A shared handle on the counters, e.g. for a heartbeat thread.
    pub fn stats_handle(&self) -> Arc<SubscriptionStats> {
        Arc::clone(&self.stats)
    }

    /// How many messages liblcm queues for this subscription before dropping (default 30).
    /// 0 means unlimited.
    pub fn set_queue_capacity(&self, capacity: usize) -> Result<(), Error> {
        let c = i32::try_from(capacity).map_err(|_| Error::QueueCapacity { capacity })?;
        if self.raw.set_queue_capacity(self.id, c) {
            Ok(())
        } else {
            Err(Error::QueueCapacity { capacity })
        }
    }
}

impl Drop for Subscription {
    fn drop(&mut self) {
        self.raw.unsubscribe(self.id);
    }
}

struct Target<F, T> {
    handler: Mutex<F>,
    stats: Arc<SubscriptionStats>,
    _type: PhantomData<fn() -> T>,
}

impl<F, T> Target<F, T> {
    fn call(&self, f: impl FnOnce(&mut F)) {
        // Poisoning only records an earlier panic, which is already counted.
        let mut h = self.handler.lock().unwrap_or_else(|e| e.into_inner());
        if let Err(payload) = catch_unwind(AssertUnwindSafe(|| f(&mut h))) {
            self.stats.handler_panics.fetch_add(1, Ordering::Relaxed);
            // Dropping the payload could panic again, outside any catch: leak it.
            std::mem::forget(payload);
        }
    }

    fn count(&self, d: &Delivery<'_>) {
        self.stats.received.fetch_add(1, Ordering::Relaxed);
        self.stats
            .bytes
            .fetch_add(d.data.len() as u64, Ordering::Relaxed);
    }
}

impl<T, F> Dispatch for Target<F, T>
where
    T: Message + 'static,
    F: FnMut(Received<T>) + Send + 'static,
{
    fn dispatch(&self, d: Delivery<'_>) {
        self.count(&d);
        let message = T::decode(d.data);
        if message.is_err() {
            self.stats.decode_errors.fetch_add(1, Ordering::Relaxed);
        }
        let rec = Received {
            channel: d.channel.to_owned(),
            recv_utime: d.recv_utime,
            message,
        };
        self.call(|h| h(rec));
    }
}

struct RawTag;

impl<F> Dispatch for Target<F, RawTag>
where
    F: FnMut(RawMessage) + Send + 'static,
{
    fn dispatch(&self, d: Delivery<'_>) {
        self.count(&d);
        let msg = RawMessage {
            channel: d.channel.to_owned(),
            recv_utime: d.recv_utime,
            data: d.data.to_vec(),
        };
        self.call(|h| h(msg));
    }
}

fn cstring(s: &str, what: &'static str) -> Result<CString, Error> {
    CString::new(s).map_err(|_| Error::Nul { what })
}

impl Lcm {
    /// Creates an instance. `None` uses `LCM_DEFAULT_URL` or liblcm's default
    /// (`udpm://239.255.76.67:7667?ttl=0`).
    pub fn new(url: Option<&str>) -> Result<Lcm, Error> {
        let c = url.map(|u| cstring(u, "LCM URL")).transpose()?;
        let raw = RawLcm::create(c.as_deref()).ok_or_else(|| Error::Create {
            url: url
                .map(str::to_owned)
                .or_else(|| std::env::var("LCM_DEFAULT_URL").ok())
                .unwrap_or_else(|| "(liblcm default)".to_owned()),
        })?;
        Ok(Lcm {
            raw: Arc::new(raw),
            url: url.map(str::to_owned),
        })
    }

    /// The URL given to [`Lcm::new`], if any.
    pub fn url(&self) -> Option<&str> {
        self.url.as_deref()
    }

    pub fn publish<T: Message>(&self, channel: &str, msg: &T) -> Result<(), Error> {
        let bytes = msg.encode()?;
        self.publish_raw(channel, &bytes)
    }

    pub fn publish_raw(&self, channel: &str, data: &[u8]) -> Result<(), Error> {
        let c = cstring(channel, "channel name")?;
        match self.raw.publish(&c, data) {
            0 => Ok(()),
            _ => Err(Error::Publish {
                channel: channel.to_owned(),
                len: data.len(),
            }),
        }
    }

    fn subscribe_target<D: Dispatch>(
        &self,
        channel_regex: &str,
        target: D,
        stats: Arc<SubscriptionStats>,
    ) -> Result<Subscription, Error> {
        // liblcm anchors as ^…$ without grouping, so `A|B` would match `Axyz`: group it.
        let c = cstring(&format!("({channel_regex})"), "channel regex")?;
        let id = self
            .raw
            .subscribe(&c, target)
            .ok_or_else(|| Error::Subscribe {
                channel: channel_regex.to_owned(),
            })?;
        Ok(Subscription {
            raw: Arc::clone(&self.raw),
            id,
            stats,
        })
    }

    /// Subscribes a typed handler. `channel_regex` is anchored (`^…$`) by liblcm. Messages that
    /// do not decode reach the handler as `Err` and are counted in the subscription's stats.
    pub fn subscribe<T, F>(&self, channel_regex: &str, handler: F) -> Result<Subscription, Error>
    where
        T: Message + 'static,
        F: FnMut(Received<T>) + Send + 'static,
    {
        let stats = Arc::new(SubscriptionStats::default());
        let target = Target::<F, T> {
            handler: Mutex::new(handler),
            stats: Arc::clone(&stats),
            _type: PhantomData,
        };
        self.subscribe_target(channel_regex, target, stats)
    }

    /// Subscribes a handler to the raw bytes (copied out of liblcm's buffer).
    pub fn subscribe_raw<F>(&self, channel_regex: &str, handler: F) -> Result<Subscription, Error>
    where
        F: FnMut(RawMessage) + Send + 'static,
    {
        let stats = Arc::new(SubscriptionStats::default());
        let target = Target::<F, RawTag> {
            handler: Mutex::new(handler),
            stats: Arc::clone(&stats),
            _type: PhantomData,
        };
        self.subscribe_target(channel_regex, target, stats)
    }

    /// Waits up to `timeout` for one message and dispatches it. `Ok(true)` if one was handled;
    /// `Ok(false)` on timeout or when a signal interrupted the wait. Only one thread dispatches
    /// at a time; calling this from a handler is an error.
    pub fn handle_timeout(&self, timeout: Duration) -> Result<bool, Error> {
        // Round up: a sub-millisecond timeout must not become a busy loop of zero waits.
        let ms = timeout.as_micros().div_ceil(1000);
        let ms = i32::try_from(ms).unwrap_or(i32::MAX);
        match self.raw.handle_timeout(ms) {
            Handled::Message => Ok(true),
            Handled::Timeout => Ok(false),
            Handled::Error(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(false),
            Handled::Error(e) => Err(Error::Handle(e)),
            Handled::Reentrant => Err(Error::Reentrant),
        }
    }

    /// Datagrams the kernel dropped at this process's receive sockets on this instance's
    /// `udpm://` port since they opened (a full socket buffer); `None` for other providers or
    /// where the socket is not found. See [`crate::socket`].
    pub fn socket_drops(&self) -> Option<u64> {
        let url = match &self.url {
            Some(u) => crate::Url::parse(u).ok()?,
            None => crate::Url::effective(None).ok()?,
        };
        crate::socket::udp_drops(url.udpm_port()?)
    }

    /// The file descriptor that becomes readable when a message is waiting, for poll loops.
    pub fn fileno(&self) -> std::os::fd::RawFd {
        self.raw.fileno()
    }
}

impl std::os::fd::AsRawFd for Lcm {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.fileno()
    }
}
