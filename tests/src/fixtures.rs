//! What the end-to-end tests of the study share: the `telestudy` binary run with a clean
//! environment, a small study in a temporary directory, the sessions the tests start, and a
//! private tmux server as the experimenter's terminal.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use planner::Controller;
use study::protocol::Protocol;

use crate::harness::telestudy_bin;

/// The `telestudy` binary with `args`, without `TELESTUDY_DB` and `LCM_DEFAULT_URL`, stdin null.
pub fn telestudy(args: &[&str]) -> Command {
    let mut c = Command::new(telestudy_bin());
    c.args(args)
        .env_remove("TELESTUDY_DB")
        .env_remove("LCM_DEFAULT_URL")
        .stdin(Stdio::null());
    c
}

/// Runs `args` to the end; its output.
pub fn run(args: &[&str]) -> Output {
    telestudy(args).output().expect("run telestudy")
}

/// Runs `args`, which must succeed; their stdout.
pub fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "telestudy {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `cmd` (any program) to the end, which must succeed; its output. A failure shows the
/// command, its exit status and its stderr.
pub fn succeeded(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run the command");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `args`, which must fail; their stderr.
pub fn refused(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        !out.status.success(),
        "telestudy {args:?} should have failed:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stderr).unwrap()
}

/// `p` as a `&str` (the tests' paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `telestudy sql --csv`: rows of comma-separated cells (header dropped).
pub fn sql(db: &Path, query: &str) -> Vec<String> {
    ok(&["sql", "--db", s(db), "--csv", query])
        .lines()
        .skip(1)
        .map(str::to_owned)
        .collect()
}

/// The single integer `query` answers with (one row, one cell).
pub fn count(db: &Path, query: &str) -> i64 {
    let rows = sql(db, query);
    assert_eq!(rows.len(), 1, "{query}: {rows:?}");
    rows[0]
        .parse()
        .unwrap_or_else(|_| panic!("{query}: {rows:?}"))
}

/// A small protocol (every controller once per task, no training) written to `dir`.
pub fn small_protocol(dir: &Path, edit: impl FnOnce(&mut Protocol)) -> PathBuf {
    let mut p = Protocol::paper();
    p.design.blocks = vec![Controller::Mimic, Controller::Knitro, Controller::Intent];
    p.design.trials_per_task = 1;
    p.design.training_per_task = 0;
    p.bystanders.sets_per_task = 1;
    p.bystanders.evaluators = 2;
    edit(&mut p);
    let f = dir.join("protocol.toml");
    std::fs::write(&f, p.to_toml()).unwrap();
    f
}

/// A study with `protocol` and the operator P01.
pub fn study(dir: &Path, protocol: &Path) -> PathBuf {
    let db = dir.join("study.db");
    ok(&["init", "--db", s(&db), "--protocol", s(protocol)]);
    ok(&[
        "participant",
        "add",
        "--db",
        s(&db),
        "--role",
        "operator",
        "--code",
        "P01",
    ]);
    db
}

/// P01's session on the lockstep rig, headless.
pub fn auto_session(db: &Path) -> [&str; 9] {
    [
        "session",
        "run",
        "--db",
        s(db),
        "--participant",
        "P01",
        "--sim",
        "--lockstep",
        "--auto",
    ]
}

/// P01's session on the lockstep rig, driven from its console (stdin), its lines on stdout.
pub fn console_session(db: &Path) -> Command {
    let mut c = telestudy(&[
        "session",
        "run",
        "--db",
        s(db),
        "--participant",
        "P01",
        "--sim",
        "--lockstep",
    ]);
    c.stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    c
}

/// A private tmux server with one pane: the experimenter's terminal.
pub struct Tmux {
    /// The server's socket name (`tmux -L`).
    socket: String,
    /// Where the socket lives (`TMUX_TMPDIR`).
    dir: PathBuf,
}

impl Tmux {
    /// `tmux` talking to this server (its socket in `dir`, no user configuration).
    fn cmd(&self) -> Command {
        let mut c = Command::new("tmux");
        c.env("TMUX_TMPDIR", &self.dir)
            .env("TERM", "xterm-256color")
            .env_remove("TMUX")
            .args(["-L", &self.socket, "-f", "/dev/null"]);
        c
    }

    /// Starts `shell` (a `sh -c` line) in a `width`×`height` pane.
    pub fn start(dir: &Path, width: u16, height: u16, shell: &str) -> Tmux {
        let t = Tmux {
            socket: format!("telestudy-{}", std::process::id()),
            dir: dir.to_owned(),
        };
        let st = t
            .cmd()
            .args(["new-session", "-d", "-s", "main", "-x"])
            .arg(width.to_string())
            .arg("-y")
            .arg(height.to_string())
            .args(["sh", "-c", shell])
            .status()
            .unwrap();
        assert!(st.success(), "tmux new-session: {st}");
        t
    }

    /// Sends `keys` to the pane as `tmux send-keys` takes them.
    pub fn keys(&self, keys: &[&str]) {
        let st = self
            .cmd()
            .args(["send-keys", "-t", "main"])
            .args(keys)
            .status()
            .unwrap();
        assert!(st.success(), "send-keys {keys:?}");
    }

    /// The pane's text as it is now.
    pub fn screen(&self) -> String {
        let out = self
            .cmd()
            .args(["capture-pane", "-p", "-t", "main"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Polls the screen until `ok` holds (a two-minute bound turns a hang into a failure).
    pub fn wait_for(&self, what: &str, ok: impl Fn(&str) -> bool) -> String {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        loop {
            let s = self.screen();
            if ok(&s) {
                return s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "waited for {what}; the screen:\n{s}"
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }

    /// Ends the server and so the pane's programs (the terminal goes away).
    pub fn kill(&self) {
        let _ = self.cmd().arg("kill-server").stderr(Stdio::null()).status();
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.kill();
    }
}
