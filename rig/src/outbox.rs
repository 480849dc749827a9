//! What a node publishes: the [`Outbox`] it is handed with every message and wake-up; the
//! executors (the `bus` module) send what it holds once the node returns.

use lcm::Message;

/// What a node publishes in answer to a message or a wake-up, in order.
#[derive(Debug, Default)]
pub struct Outbox {
    messages: Vec<(String, Vec<u8>)>,
    /// Messages the node built but that did not encode (inconsistent array lengths).
    pub encode_errors: u64,
}

impl Outbox {
    pub fn publish<T: Message>(&mut self, channel: &str, msg: &T) {
        match msg.encode() {
            Ok(bytes) => self.messages.push((channel.to_string(), bytes)),
            Err(_) => self.encode_errors += 1,
        }
    }

    pub fn publish_raw(&mut self, channel: &str, bytes: Vec<u8>) {
        self.messages.push((channel.to_string(), bytes));
    }

    /// What it holds, in order (for tests of what a node publishes).
    pub fn messages(&self) -> &[(String, Vec<u8>)] {
        &self.messages
    }

    /// Empties the outbox, for the executor that sends what it held.
    pub(crate) fn take(&mut self) -> Vec<(String, Vec<u8>)> {
        std::mem::take(&mut self.messages)
    }
}
