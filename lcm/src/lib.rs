//! `lcm`: telestudy's binding to liblcm and the LCM wire format.
//!
//! - [`Lcm`]: one LCM instance (publish, subscribe with guards, `handle_timeout`, fd for poll).
//! - [`Message`] / [`codec`]: the wire format that the `lcmgen` generator targets.
//! - [`eventlog`]: LCM log files, compatible with `lcm-logger` / `lcm-logplayer`.
//!
//! All `unsafe` code of the workspace is in the private `ffi` module of this crate.
#![deny(unsafe_code)]

pub mod codec;
pub mod eventlog;
mod ffi;
mod lcm;
mod message;
pub mod random;
pub mod socket;

pub use crate::codec::{Codec, DecodeError, EncodeError};
pub use crate::eventlog::{Event, EventLogReader, EventLogWriter};
pub use crate::lcm::{Lcm, RawMessage, Received, StatsSnapshot, Subscription, SubscriptionStats};
pub use crate::message::Message;
pub use crate::random::{Random, SplitMix64};

use std::path::PathBuf;

/// Errors of the binding. Decode errors of received messages are not here: they reach the
/// handler as values (see [`Received`]).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot create an LCM instance for {url} (for udpm: is there a multicast route? `ip route add 224.0.0.0/4 dev lo` for one machine)")]
    Create { url: String },
    #[error("{what} contains a NUL byte")]
    Nul { what: &'static str },
    #[error("publishing {len} bytes on channel {channel:?} failed")]
    Publish { channel: String, len: usize },
    #[error("subscribing to {channel:?} failed (invalid regex?)")]
    Subscribe { channel: String },
    #[error("cannot set queue capacity {capacity}")]
    QueueCapacity { capacity: usize },
    #[error("lcm_handle_timeout failed")]
    Handle(#[source] std::io::Error),
    #[error("handle_timeout called from inside a handler of the same LCM instance")]
    Reentrant,
    #[error("cannot encode message")]
    Encode(#[from] EncodeError),
    #[error("cannot decode message")]
    Decode(#[source] DecodeError),
    #[error("event log {}: {what}", path.display())]
    EventLog { path: PathBuf, what: String },
}

/// A validated LCM URL (`provider://network?options`), e.g. `udpm://239.255.76.67:7667?ttl=0`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Url(String);

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UrlError {
    #[error("LCM URL {0:?} has no provider (expected e.g. udpm://239.255.76.67:7667?ttl=0)")]
    NoProvider(String),
    #[error(
        "LCM URL {url:?}: unknown provider {provider:?} (known: udpm, mpudpm, memq, file, tcpq)"
    )]
    UnknownProvider { url: String, provider: String },
    #[error("LCM URL {0:?} contains a NUL byte")]
    Nul(String),
}

impl Url {
    pub fn parse(s: &str) -> Result<Url, UrlError> {
        if s.contains('\0') {
            return Err(UrlError::Nul(s.to_owned()));
        }
        let Some((provider, _)) = s.split_once("://") else {
            return Err(UrlError::NoProvider(s.to_owned()));
        };
        if !["udpm", "mpudpm", "memq", "file", "tcpq"].contains(&provider) {
            return Err(UrlError::UnknownProvider {
                url: s.to_owned(),
                provider: provider.to_owned(),
            });
        }
        Ok(Url(s.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// liblcm's default URL.
    pub const LIBLCM_DEFAULT: &'static str = "udpm://239.255.76.67:7667?ttl=0";

    /// The URL an instance made with `url` uses: `url`, else `$LCM_DEFAULT_URL`, else liblcm's
    /// default.
    pub fn effective(url: Option<&Url>) -> Result<Url, UrlError> {
        match url {
            Some(u) => Ok(u.clone()),
            None => Url::parse(
                &std::env::var("LCM_DEFAULT_URL").unwrap_or_else(|_| Self::LIBLCM_DEFAULT.into()),
            ),
        }
    }

    /// The UDP port of a `udpm://` URL (liblcm's 7667 when it names none); `None` for other
    /// providers.
    pub fn udpm_port(&self) -> Option<u16> {
        let rest = self.0.strip_prefix("udpm://")?;
        let network = rest.split('?').next().unwrap_or("");
        match network.rsplit_once(':') {
            Some((_, port)) => port.parse().ok(),
            None => Some(7667),
        }
    }

    /// The value of option `key` (`?key=value&…`), if the URL sets it.
    pub fn option(&self, key: &str) -> Option<&str> {
        let query = self.0.split_once('?').map_or("", |(_, q)| q);
        query
            .split('&')
            .filter_map(|kv| kv.split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v)
    }

    /// The multicast group of a `udpm://` URL (liblcm's 239.255.76.67 when it names none).
    pub fn udpm_group(&self) -> Option<std::net::Ipv4Addr> {
        let rest = self.0.strip_prefix("udpm://")?;
        let network = rest.split('?').next().unwrap_or("");
        let host = network.rsplit_once(':').map_or(network, |(h, _)| h);
        if host.is_empty() {
            return Some(std::net::Ipv4Addr::new(239, 255, 76, 67));
        }
        host.parse().ok()
    }

    /// This URL with `key=value` among its options, unless it sets `key` already (the
    /// caller's choice wins).
    pub fn with_default_option(&self, key: &str, value: &str) -> Url {
        let query = self.0.split_once('?').map_or("", |(_, q)| q);
        if query.split('&').any(|kv| kv.split('=').next() == Some(key)) {
            return self.clone();
        }
        let sep = if self.0.contains('?') { '&' } else { '?' };
        Url(format!("{}{sep}{key}={value}", self.0))
    }
}

impl std::str::FromStr for Url {
    type Err = UrlError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Url::parse(s)
    }
}

impl std::fmt::Display for Url {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod url_tests {
    use super::*;

    #[test]
    fn urls_are_validated() {
        assert!(Url::parse("udpm://239.255.76.67:7667?ttl=0").is_ok());
        assert!(Url::parse("memq://").is_ok());
        assert!(matches!(
            Url::parse("239.255.76.67"),
            Err(UrlError::NoProvider(_))
        ));
        assert!(matches!(
            Url::parse("http://x"),
            Err(UrlError::UnknownProvider { .. })
        ));
        assert!(matches!(Url::parse("udpm://\0"), Err(UrlError::Nul(_))));
    }

    #[test]
    fn udpm_ports() {
        let port = |u: &str| Url::parse(u).unwrap().udpm_port();
        assert_eq!(port("udpm://239.255.76.67:7668?ttl=0"), Some(7668));
        assert_eq!(port("udpm://239.255.76.67"), Some(7667));
        assert_eq!(port("udpm://239.255.76.67:x"), None);
        assert_eq!(port("memq://"), None);
    }

    #[test]
    fn options_and_groups() {
        let u = Url::parse("udpm://239.255.76.68:7668?ttl=1&recv_buf_size=9").unwrap();
        assert_eq!(
            (u.option("ttl"), u.option("recv_buf_size")),
            (Some("1"), Some("9"))
        );
        assert_eq!(u.option("x"), None);
        assert_eq!(
            u.udpm_group(),
            Some(std::net::Ipv4Addr::new(239, 255, 76, 68))
        );
        let bare = Url::parse("udpm://").unwrap();
        assert_eq!(
            bare.udpm_group(),
            Some(std::net::Ipv4Addr::new(239, 255, 76, 67))
        );
        assert_eq!(Url::parse("memq://").unwrap().udpm_group(), None);
    }

    #[test]
    fn default_options_are_added_unless_set() {
        let u = Url::parse("udpm://239.255.76.67:7667?ttl=0").unwrap();
        assert_eq!(
            u.with_default_option("recv_buf_size", "4194304").as_str(),
            "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304"
        );
        let set = Url::parse("udpm://239.255.76.67:7667?recv_buf_size=1024").unwrap();
        assert_eq!(set.with_default_option("recv_buf_size", "4194304"), set);
        let bare = Url::parse("udpm://239.255.76.67:7667").unwrap();
        assert_eq!(
            bare.with_default_option("ttl", "0").as_str(),
            "udpm://239.255.76.67:7667?ttl=0"
        );
    }
}

#[cfg(test)]
mod static_tests {
    // The owner of an LCM instance is shared across threads: publish from anywhere, dispatch
    // from one thread.
    const _: () = {
        const fn send_sync<T: Send + Sync>() {}
        send_sync::<crate::Lcm>();
        send_sync::<crate::Subscription>();
    };
}
