-- A run's HAND_POSE and GRASP_PLAN messages (nine in ten of a study's bytes) were stored
-- twice: as their payload and as their decoded row. From this schema on, a message whose row
-- re-encodes to exactly its payload (the writer re-encodes every one and compares byte for
-- byte) is stored as the row alone, with an empty payload (a row is made only of a payload
-- that decoded, so an empty payload with a row is one the row holds);
-- `telestudy log export`, replay and import re-encode it, byte for byte. What a plan's row
-- lacked to re-encode it is added here: the hand sample's utime, the arbitration weights
-- (eq. 8-9) and the status text (P^H is eq. 1 of p_use, p_transfer, p_handover, recomputed).
-- Messages logged before this schema keep their payloads (these columns are NULL there).
-- In SQL, `length(payload) = 0` during a run of HAND_POSE or GRASP_PLAN marks a message held by
-- its row.
ALTER TABLE plan_rows ADD COLUMN hand_utime INTEGER;
ALTER TABLE plan_rows ADD COLUMN status_text TEXT;
ALTER TABLE plan_rows ADD COLUMN w_0 REAL;
ALTER TABLE plan_rows ADD COLUMN w_1 REAL;
ALTER TABLE plan_rows ADD COLUMN w_2 REAL;
ALTER TABLE plan_rows ADD COLUMN w_3 REAL;
ALTER TABLE plan_rows ADD COLUMN w_4 REAL;
ALTER TABLE plan_rows ADD COLUMN w_5 REAL;
ALTER TABLE plan_rows ADD COLUMN w_6 REAL;
ALTER TABLE plan_rows ADD COLUMN w_7 REAL;
ALTER TABLE plan_rows ADD COLUMN w_8 REAL;

-- The only query of messages by run is a run's messages in id order (replay, export of a
-- run): an index on run_id alone serves it (SQLite appends the rowid to every index entry);
-- channel and recv_utime in it served no query.
DROP INDEX messages_by_run;
CREATE INDEX messages_by_run ON messages (run_id);

PRAGMA user_version = 3;
