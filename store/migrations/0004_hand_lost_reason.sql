-- HAND_POSE version 2 says why a sample is not tracked (hand_pose_t.lost: 0 tracked, 1 no hand
-- in view, 2 depth missing on the palm, 3 depth with no dominant surface, 4 landmarks unusable,
-- 5 no camera frame in time). `lost` is NULL in rows of version-1 messages (recorded before it
-- existed): they re-encode as version 1, byte for byte, and their only reason was "no hand".
ALTER TABLE hand_pose_rows ADD COLUMN lost INTEGER;

DROP VIEW hand_samples;
CREATE VIEW hand_samples AS
SELECT r.trial_id,
       r.run,
       h.utime,
       h.seq,
       h.tracking,
       h.confidence,
       h.x, h.y, h.z,
       h.qw, h.qx, h.qy, h.qz,
       h.thumb, h.index_finger, h.middle, h.ring, h.little,
       CASE
           WHEN h.tracking THEN NULL
           WHEN h.lost IS NULL OR h.lost = 1 THEN 'no_hand'
           WHEN h.lost = 2 THEN 'no_depth'
           WHEN h.lost = 3 THEN 'bad_depth'
           WHEN h.lost = 4 THEN 'bad_hand'
           WHEN h.lost = 5 THEN 'stale'
           ELSE 'code ' || h.lost
       END AS lost
FROM hand_pose_rows h
JOIN runs r ON r.id = h.run_id;

PRAGMA user_version = 4;
