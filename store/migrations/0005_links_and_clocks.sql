-- What a link did besides losing messages, per publisher and channel: `late` messages arrived
-- after later ones (reordered; their gap taken back off `seq_gaps`), `duplicates` arrived
-- twice. Sessions logged before this migration counted neither: 0 there means not counted
-- (and a reordered message was then counted as a gap).
ALTER TABLE log_publishers ADD COLUMN late INTEGER NOT NULL DEFAULT 0;
ALTER TABLE log_publishers ADD COLUMN duplicates INTEGER NOT NULL DEFAULT 0;

-- Each node's clock against the orchestrator's, from its heartbeats (µs it was ahead, less the
-- least delay over its last eight heartbeats): at the session's end, and the least and the
-- most over the session. NULL: not estimated (sessions before this migration).
ALTER TABLE log_nodes ADD COLUMN clock_ahead_us INTEGER;
ALTER TABLE log_nodes ADD COLUMN clock_ahead_least_us INTEGER;
ALTER TABLE log_nodes ADD COLUMN clock_ahead_most_us INTEGER;

PRAGMA user_version = 5;
