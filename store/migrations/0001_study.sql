-- telestudy's study database, schema 1. Times are RFC 3339 UTC text (`*_at`) or µs since the
-- epoch on the rig's clock (`*utime`, virtual in lockstep runs). Names of tasks, controllers and
-- outcomes are the lower-case words of the CLI.

-- 'TSDY': marks the file as ours (a database that is not is refused).
PRAGMA application_id = 1414743129;

-- The study and the protocol it was frozen with (`telestudy init`): it never changes.
CREATE TABLE study (
    id            INTEGER PRIMARY KEY CHECK (id = 1),
    name          TEXT NOT NULL,
    kind          TEXT NOT NULL CHECK (kind IN ('study', 'demo')),
    created_at    TEXT NOT NULL,
    seed          INTEGER NOT NULL,
    protocol_toml TEXT NOT NULL,
    protocol_json TEXT NOT NULL
);

-- Pseudonymous participants only: a code, never a name.
CREATE TABLE participants (
    id          INTEGER PRIMARY KEY,
    code        TEXT NOT NULL UNIQUE CHECK (length(code) BETWEEN 1 AND 32),
    role        TEXT NOT NULL CHECK (role IN ('operator', 'bystander')),
    -- Enrolment order within the role: the participant's row of the counterbalancing.
    position    INTEGER NOT NULL CHECK (position >= 0),
    -- Operators: the arbitration gain on the mimic term.
    gain        REAL CHECK (gain IS NULL OR gain >= 0),
    simulated   INTEGER NOT NULL DEFAULT 0 CHECK (simulated IN (0, 1)),
    sim_seed    INTEGER,
    enrolled_at TEXT NOT NULL,
    UNIQUE (role, position)
);

-- An operator's blocks, in session order, and the controller of each.
CREATE TABLE blocks (
    id             INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants (id),
    idx            INTEGER NOT NULL CHECK (idx >= 0),
    controller     TEXT NOT NULL CHECK (controller IN ('mimic', 'intent', 'knitro')),
    UNIQUE (participant_id, idx)
);

-- The planned trials, stored at enrolment: the schedule. `trial` numbers a task's trials
-- within its block (training and analysed trials separately, from 1).
CREATE TABLE trials (
    id             INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants (id),
    block_id       INTEGER NOT NULL REFERENCES blocks (id),
    ord            INTEGER NOT NULL CHECK (ord >= 0),
    task           TEXT NOT NULL CHECK (task IN ('use', 'transfer', 'handover')),
    trial          INTEGER NOT NULL CHECK (trial >= 1),
    training       INTEGER NOT NULL CHECK (training IN (0, 1)),
    UNIQUE (participant_id, ord),
    UNIQUE (block_id, training, task, trial)
);

-- One run of the orchestrator for a participant (operator or bystander).
CREATE TABLE sessions (
    id             INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants (id),
    mode           TEXT NOT NULL CHECK (mode IN ('live', 'sim', 'lockstep', 'bystander')),
    host           TEXT NOT NULL,
    pid            INTEGER NOT NULL,
    started_at     TEXT NOT NULL,
    ended_at       TEXT,
    -- 'completed', 'quit', 'crashed' (found so by the next orchestrator).
    end_reason     TEXT
);

-- What was executed: one row per run of a planned trial. A run still 'running' when its
-- orchestrator died is marked 'aborted' by the next one, and the trial is run again. Controller,
-- task and gain are the ones executed (a deviation from the plan is visible here).
CREATE TABLE runs (
    id           INTEGER PRIMARY KEY,
    trial_id     INTEGER NOT NULL REFERENCES trials (id),
    session_id   INTEGER NOT NULL REFERENCES sessions (id),
    run          INTEGER NOT NULL CHECK (run >= 1),
    state        TEXT NOT NULL CHECK (state IN ('running', 'aborted', 'committed')),
    controller   TEXT NOT NULL CHECK (controller IN ('mimic', 'intent', 'knitro')),
    task         TEXT NOT NULL CHECK (task IN ('use', 'transfer', 'handover')),
    gain         REAL NOT NULL CHECK (gain >= 0),
    started_at   TEXT NOT NULL,
    start_utime  INTEGER NOT NULL,
    ended_at     TEXT,
    end_utime    INTEGER,
    outcome      TEXT CHECK (outcome IN ('success', 'fell', 'attempt_limit', 'timeout')),
    decided_by   TEXT CHECK (decided_by IN ('world', 'experimenter')),
    attempts     INTEGER CHECK (attempts >= 0),
    completion_s REAL,
    hand_path_m  REAL,
    robot_path_m REAL,
    abort_reason TEXT,
    UNIQUE (trial_id, run),
    CHECK (state != 'committed' OR (outcome IS NOT NULL AND end_utime IS NOT NULL))
);
-- A planned trial is committed at most once.
CREATE UNIQUE INDEX runs_one_commit ON runs (trial_id) WHERE state = 'committed';

-- Every grasp attempt of a run, as the world (or the experimenter) judged it.
CREATE TABLE attempts (
    run_id INTEGER NOT NULL REFERENCES runs (id),
    idx    INTEGER NOT NULL CHECK (idx >= 1),
    utime  INTEGER NOT NULL,
    result TEXT NOT NULL CHECK (result IN ('success', 'slip', 'fell')),
    PRIMARY KEY (run_id, idx)
);

-- The grasp at the end of a run: the last plan (operator's features as the robot's schema sees
-- them, the robot's configuration) and the arm's last reported state; JSON arrays.
CREATE TABLE grasps (
    run_id          INTEGER PRIMARY KEY REFERENCES runs (id),
    plan_utime      INTEGER NOT NULL,
    human_features  TEXT NOT NULL,
    robot_features  TEXT NOT NULL,
    p_task          TEXT NOT NULL,
    p_robot         TEXT NOT NULL,
    objective       REAL NOT NULL,
    arm_position    TEXT,
    arm_orientation TEXT,
    finger_turns    TEXT
);

-- The questionnaire (from the protocol) and its answers.
CREATE TABLE likert_items (
    id       INTEGER PRIMARY KEY,
    item     TEXT NOT NULL UNIQUE,
    idx      INTEGER NOT NULL UNIQUE,
    text     TEXT NOT NULL,
    polarity TEXT NOT NULL CHECK (polarity IN ('positive', 'negative')),
    points   INTEGER NOT NULL CHECK (points BETWEEN 2 AND 11)
);

CREATE TABLE answers (
    run_id  INTEGER NOT NULL REFERENCES runs (id),
    item_id INTEGER NOT NULL REFERENCES likert_items (id),
    value   INTEGER NOT NULL CHECK (value >= 1),
    PRIMARY KEY (run_id, item_id)
);

-- What the experimenter (or the orchestrator) did: notes, pauses, overrides, e-stops, aborts.
CREATE TABLE events (
    id         INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions (id),
    run_id     INTEGER REFERENCES runs (id),
    at         TEXT NOT NULL,
    utime      INTEGER NOT NULL,
    kind       TEXT NOT NULL CHECK (kind IN ('note', 'pause', 'resume', 'override', 'retry',
                   'estop', 'estop_reset', 'abort', 'takeover', 'missing_streams', 'quit')),
    detail     TEXT NOT NULL DEFAULT ''
);

-- Per run: each node's last heartbeat, and per channel what was received.
CREATE TABLE node_health (
    run_id        INTEGER NOT NULL REFERENCES runs (id),
    node          TEXT NOT NULL,
    state         INTEGER NOT NULL,
    messages_in   INTEGER NOT NULL,
    messages_out  INTEGER NOT NULL,
    decode_errors INTEGER NOT NULL,
    seq_gaps      INTEGER NOT NULL,
    detail        TEXT NOT NULL,
    beat_utime    INTEGER NOT NULL,
    PRIMARY KEY (run_id, node)
);

CREATE TABLE channel_stats (
    run_id        INTEGER NOT NULL REFERENCES runs (id),
    channel       TEXT NOT NULL,
    messages      INTEGER NOT NULL,
    bytes         INTEGER NOT NULL,
    seq_gaps      INTEGER NOT NULL,
    decode_errors INTEGER NOT NULL,
    PRIMARY KEY (run_id, channel)
);

-- Every LCM message of a session, as received: run_id is null between trials. `fingerprint`
-- is the payload's first 8 bytes (big-endian, as a signed 64-bit integer); the payload is the
-- message exactly as it came off the wire.
CREATE TABLE messages (
    id          INTEGER PRIMARY KEY,
    session_id  INTEGER NOT NULL REFERENCES sessions (id),
    run_id      INTEGER REFERENCES runs (id),
    recv_utime  INTEGER NOT NULL,
    utime       INTEGER,
    channel     TEXT NOT NULL,
    fingerprint INTEGER,
    payload     BLOB NOT NULL
);
CREATE INDEX messages_by_run ON messages (run_id, channel, recv_utime);

-- What the message writer did per session: nothing is dropped silently.
CREATE TABLE log_stats (
    session_id INTEGER PRIMARY KEY REFERENCES sessions (id),
    logged     INTEGER NOT NULL,
    dropped    INTEGER NOT NULL,
    batches    INTEGER NOT NULL
);

-- HAND_POSE and GRASP_PLAN during runs, decoded as they were logged (see the views).
CREATE TABLE hand_pose_rows (
    message_id   INTEGER PRIMARY KEY REFERENCES messages (id),
    run_id       INTEGER NOT NULL REFERENCES runs (id),
    utime        INTEGER NOT NULL,
    seq          INTEGER NOT NULL,
    tracking     INTEGER NOT NULL,
    confidence   REAL NOT NULL,
    x REAL, y REAL, z REAL,
    qw REAL, qx REAL, qy REAL, qz REAL,
    thumb REAL, index_finger REAL, middle REAL, ring REAL, little REAL
);
CREATE INDEX hand_pose_by_run ON hand_pose_rows (run_id, utime);

CREATE TABLE plan_rows (
    message_id  INTEGER PRIMARY KEY REFERENCES messages (id),
    run_id      INTEGER NOT NULL REFERENCES runs (id),
    utime       INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    hand_seq    INTEGER NOT NULL,
    controller  TEXT,
    status      INTEGER NOT NULL,
    objective   REAL NOT NULL,
    iterations  INTEGER NOT NULL,
    solve_us    INTEGER NOT NULL,
    gamma       REAL NOT NULL,
    p_use REAL, p_transfer REAL, p_handover REAL,
    -- The robot's configuration (MICO schema: palm relative to the cup, rotation vector,
    -- three finger closures) and the operator's hand in the same schema.
    r_x REAL, r_y REAL, r_z REAL, r_rx REAL, r_ry REAL, r_rz REAL, r_f1 REAL, r_f2 REAL, r_f3 REAL,
    h_x REAL, h_y REAL, h_z REAL, h_rx REAL, h_ry REAL, h_rz REAL, h_f1 REAL, h_f2 REAL, h_f3 REAL,
    -- P^R over the task combinations k (bit 0 use, bit 1 transfer, bit 2 handover); P^H is
    -- eq. 1 of p_use, p_transfer, p_handover.
    pr_0 REAL, pr_1 REAL, pr_2 REAL, pr_3 REAL, pr_4 REAL, pr_5 REAL, pr_6 REAL, pr_7 REAL
);
CREATE INDEX plan_by_run ON plan_rows (run_id, utime);

-- Bystander sets: the same operator, task and trial index under each controller.
CREATE TABLE bystander_sets (
    id          INTEGER PRIMARY KEY,
    task        TEXT NOT NULL CHECK (task IN ('use', 'transfer', 'handover')),
    operator_id INTEGER NOT NULL REFERENCES participants (id),
    trial       INTEGER NOT NULL,
    UNIQUE (task, operator_id, trial)
);

CREATE TABLE set_members (
    id         INTEGER PRIMARY KEY,
    set_id     INTEGER NOT NULL REFERENCES bystander_sets (id),
    controller TEXT NOT NULL CHECK (controller IN ('mimic', 'intent', 'knitro')),
    run_id     INTEGER NOT NULL REFERENCES runs (id),
    UNIQUE (set_id, controller)
);

-- What each evaluator saw: the sets in order, each member under a blind label.
CREATE TABLE presentations (
    evaluator_id INTEGER NOT NULL REFERENCES participants (id),
    set_id       INTEGER NOT NULL REFERENCES bystander_sets (id),
    position     INTEGER NOT NULL,
    label        TEXT NOT NULL CHECK (label IN ('A', 'B', 'C')),
    member_id    INTEGER NOT NULL REFERENCES set_members (id),
    PRIMARY KEY (evaluator_id, set_id, label),
    UNIQUE (evaluator_id, set_id, member_id)
);

CREATE TABLE rankings (
    evaluator_id INTEGER NOT NULL REFERENCES participants (id),
    set_id       INTEGER NOT NULL REFERENCES bystander_sets (id),
    criterion    TEXT NOT NULL,
    member_id    INTEGER NOT NULL REFERENCES set_members (id),
    rank         INTEGER NOT NULL CHECK (rank BETWEEN 1 AND 3),
    PRIMARY KEY (evaluator_id, set_id, criterion, member_id),
    UNIQUE (evaluator_id, set_id, criterion, rank)
);

-- ---------------------------------------------------------------------------------------------
-- Views: a contract for analysis tools (R, pandas, DuckDB). Columns are added, never renamed.

CREATE VIEW trial_results AS
SELECT t.id AS trial_id,
       p.code AS participant,
       b.idx + 1 AS block,
       r.controller,
       r.task,
       t.trial,
       t.training,
       r.outcome,
       (r.outcome = 'success') AS success,
       r.attempts,
       r.completion_s,
       r.hand_path_m,
       r.robot_path_m
FROM runs r
JOIN trials t ON t.id = r.trial_id
JOIN blocks b ON b.id = t.block_id
JOIN participants p ON p.id = t.participant_id
WHERE r.state = 'committed';

CREATE VIEW likert_answers AS
SELECT p.code AS participant,
       t.id AS trial_id,
       r.controller,
       r.task,
       i.item,
       i.polarity,
       a.value
FROM answers a
JOIN runs r ON r.id = a.run_id AND r.state = 'committed'
JOIN trials t ON t.id = r.trial_id
JOIN participants p ON p.id = t.participant_id
JOIN likert_items i ON i.id = a.item_id;

CREATE VIEW rankings_long AS
SELECT e.code AS evaluator,
       s.id AS set_id,
       s.task,
       k.criterion,
       m.controller,
       k.rank
FROM rankings k
JOIN participants e ON e.id = k.evaluator_id
JOIN bystander_sets s ON s.id = k.set_id
JOIN set_members m ON m.id = k.member_id;

CREATE VIEW hand_samples AS
SELECT r.trial_id,
       r.run,
       h.utime,
       h.seq,
       h.tracking,
       h.confidence,
       h.x, h.y, h.z,
       h.qw, h.qx, h.qy, h.qz,
       h.thumb, h.index_finger, h.middle, h.ring, h.little
FROM hand_pose_rows h
JOIN runs r ON r.id = h.run_id;

CREATE VIEW plans AS
SELECT r.trial_id,
       r.run,
       g.utime,
       g.controller,
       g.seq,
       g.hand_seq,
       g.status,
       g.objective,
       g.iterations,
       g.solve_us,
       g.gamma,
       g.p_use, g.p_transfer, g.p_handover,
       g.r_x, g.r_y, g.r_z, g.r_rx, g.r_ry, g.r_rz, g.r_f1, g.r_f2, g.r_f3,
       g.h_x, g.h_y, g.h_z, g.h_rx, g.h_ry, g.h_rz, g.h_f1, g.h_f2, g.h_f3,
       g.pr_0, g.pr_1, g.pr_2, g.pr_3, g.pr_4, g.pr_5, g.pr_6, g.pr_7
FROM plan_rows g
JOIN runs r ON r.id = g.run_id;

-- The schema version, for tools that do not read sqlx's _sqlx_migrations.
PRAGMA user_version = 1;
