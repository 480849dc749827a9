-- What UDP lost before the log could record it, counted, never hidden (a session's listener
-- cannot log a datagram it never received, but every message carries its publisher's `seq`
-- and every heartbeat its node's `messages_out`).
-- `lost`: messages counted missing (per publisher the larger of its sequence gaps and its
-- heartbeats' deficit, summed); `socket_overflow`: datagrams the listening socket itself
-- dropped (the kernel's count, as SO_RXQ_OVFL reports it). NULL: not counted (a session
-- logged before this column existed, or a transport without a socket, e.g. memq://).
ALTER TABLE log_stats ADD COLUMN lost INTEGER;
ALTER TABLE log_stats ADD COLUMN socket_overflow INTEGER;

-- Per publisher and channel: messages received, and the gaps in their sequence numbers.
CREATE TABLE log_publishers (
    session_id INTEGER NOT NULL REFERENCES sessions (id),
    publisher  TEXT NOT NULL,
    channel    TEXT NOT NULL,
    received   INTEGER NOT NULL,
    seq_gaps   INTEGER NOT NULL,
    PRIMARY KEY (session_id, publisher, channel)
);

-- Per node that sent heartbeats: between its first and its last heartbeat heard, what it said
-- it published (`messages_out` difference) against what was received from it (`received`);
-- `lost` is the difference (what it published that never arrived, plus what earlier lives of
-- a restarted node lost), `farewell` whether its
-- last heartbeat heard was its STOPPING one.
CREATE TABLE log_nodes (
    session_id   INTEGER NOT NULL REFERENCES sessions (id),
    node         TEXT NOT NULL,
    heartbeats   INTEGER NOT NULL,
    first_out    INTEGER NOT NULL,
    messages_out INTEGER NOT NULL,
    received     INTEGER NOT NULL,
    lost         INTEGER NOT NULL,
    farewell     INTEGER NOT NULL,
    PRIMARY KEY (session_id, node)
);

PRAGMA user_version = 2;
