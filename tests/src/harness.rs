//! Isolation for tests that use UDP multicast.
//!
//! [`isolated`] re-runs the calling test inside `unshare -n` (a private network namespace where
//! `lo` is up, multicast-capable and routes 224.0.0.0/4), so no datagram can leave the test and
//! parallel tests cannot hear each other. Where no namespace can be made (no privileges, no
//! `unshare`), it says so on stderr and runs the body in-process with `ttl=0` on a port unique to
//! the test. [`Children`] kills every process it started when dropped, pass or fail; inside a
//! namespace the re-run test is also the init of its own PID namespace, so nothing it started
//! outlives it, and a hung test is killed after [`NETNS_TIMEOUT_SECS`].

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;

/// Marks the re-executed test process; holds the test's name.
const INSIDE: &str = "TELESTUDY_TEST_NETNS";

/// Where a test body runs.
#[derive(Debug, Clone)]
pub struct TestNet {
    /// The LCM URL this test must use (unique group port per test).
    pub url: String,
    /// The multicast port of `url`.
    pub port: u16,
    /// True inside a private namespace, false in the `ttl=0` fallback.
    pub private: bool,
}

fn unique_port(name: &str) -> u16 {
    let mut h = DefaultHasher::new();
    name.hash(&mut h);
    std::process::id().hash(&mut h);
    20_000 + (h.finish() % 40_000) as u16
}

fn net_for(name: &str, private: bool) -> TestNet {
    let port = unique_port(name);
    TestNet {
        url: format!("udpm://239.255.76.67:{port}?ttl=0"),
        port,
        private,
    }
}

/// The shell prologue that makes multicast work on `lo` inside a fresh namespace.
pub const NETNS_SETUP: &str =
    "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo";

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|e| e == "0"))
        })
        .unwrap_or(false)
}

/// The `unshare` arguments that work here, if any (probed once).
fn unshare_args() -> Option<&'static [&'static str]> {
    static PROBE: OnceLock<Option<&'static [&'static str]>> = OnceLock::new();
    *PROBE.get_or_init(|| {
        let candidates: &[&'static [&'static str]] = if is_root() {
            &[&["--net"]]
        } else {
            &[&["--net", "--map-root-user"]]
        };
        candidates.iter().copied().find(|args| {
            Command::new("unshare")
                .args(*args)
                .args(["sh", "-c", NETNS_SETUP])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        })
    })
}

/// Seconds a test may run inside its namespace before it is killed (a hang fails the test
/// instead of stalling the suite).
pub const NETNS_TIMEOUT_SECS: u32 = 600;

/// Runs `body` for the test called `name` (its exact path as libtest prints it) in a private
/// network namespace, or in the `ttl=0` fallback. Use [`multicast_test!`](crate::multicast_test),
/// which passes the right name.
pub fn isolated(name: &str, body: impl FnOnce(&TestNet)) {
    if std::env::var(INSIDE).as_deref() == Ok(name) {
        body(&net_for(name, true));
        return;
    }
    let Some(args) = unshare_args() else {
        let net = net_for(name, false);
        eprintln!(
            "harness: no private network namespace can be made here; {name} runs with {}",
            net.url
        );
        body(&net);
        return;
    };
    let exe = std::env::current_exe().expect("test binary path");
    // setpriv: unshare dies with this test thread. --pid --fork --kill-child: the re-run test
    // is the namespace's init, so everything it started dies with it, grandchildren included.
    // --mount-proc: a /proc of that PID namespace, so /proc/<pid> of a child is the child's
    // (the LAN's hosts are entered through /proc/<pid>/ns/net).
    let out = Command::new("setpriv")
        .args(["--pdeathsig", "KILL", "--", "unshare"])
        .args(args)
        .args([
            "--pid",
            "--fork",
            "--kill-child",
            "--mount-proc",
            "--",
            "sh",
            "-c",
        ])
        .arg(format!(
            "{NETNS_SETUP} && exec timeout -k 5 {NETNS_TIMEOUT_SECS} \"$0\" \"$@\""
        ))
        .arg(&exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(INSIDE, name)
        .stdin(Stdio::null())
        .output()
        .expect("run unshare");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Shown by libtest when the test fails.
    println!("--- {name} in a private network namespace ---\n{stdout}\n{stderr}");
    assert!(
        out.status.success(),
        "{name} failed inside the namespace: {}",
        out.status
    );
    // A filter that matched nothing would pass silently: insist the body really ran.
    assert!(
        stdout.contains("test result: ok. 1 passed"),
        "{name} did not run inside the namespace"
    );
}

/// Runs the body of the enclosing `#[test]` in a private network namespace (see
/// [`isolated`]), under the test's own name (which libtest needs to re-run it there). The body
/// is an ordinary closure, so rustfmt formats it:
///
/// ```text
/// #[test]
/// fn pubsub() {
///     multicast_test!(|net| {
///         let lcm = Lcm::new(Some(&net.url)).unwrap();
///     });
/// }
/// ```
#[macro_export]
macro_rules! multicast_test {
    ($body:expr) => {{
        fn here() {}
        $crate::harness::isolated(
            $crate::harness::test_name(::std::any::type_name_of_val(&here)),
            $body,
        )
    }};
}

/// The libtest name of the test whose body holds a function with the type name `inner`:
/// `crate::path::to::test::here` → `path::to::test` (the crate is the test binary).
pub fn test_name(inner: &'static str) -> &'static str {
    let path = inner.strip_suffix("::here").unwrap_or(inner);
    path.split_once("::").map_or(path, |(_, rest)| rest)
}

/// Child processes that die with the test.
#[derive(Default)]
pub struct Children {
    children: Vec<(String, Child)>,
}

impl Children {
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts `cmd` (stdio as configured by the caller) and keeps it until drop.
    pub fn spawn(&mut self, name: &str, cmd: &mut Command) -> &mut Child {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.children.push((name.to_owned(), child));
        &mut self.children.last_mut().expect("just pushed").1
    }

    /// Sends SIGINT to the child `name` (how lcm-logger is told to finish its file) and waits
    /// for it to exit.
    pub fn interrupt(&mut self, name: &str) -> Output {
        let pid = self
            .children
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.id())
            .unwrap_or_else(|| panic!("no child {name}"));
        let sent = Command::new("kill")
            .args(["-INT", &pid.to_string()])
            .status()
            .expect("run kill");
        assert!(sent.success(), "kill -INT {pid}");
        self.wait(name)
    }

    /// Waits for the child `name` to exit on its own and returns its output.
    pub fn wait(&mut self, name: &str) -> Output {
        let i = self
            .children
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no child {name}"));
        let (_, child) = self.children.remove(i);
        child.wait_with_output().expect("wait for child")
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The workspace root (parent of this crate).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_owned()
}

/// The `telestudy` binary of this build (built by `make test` before the tests run).
pub fn telestudy_bin() -> PathBuf {
    build_bin("telestudy")
}

/// A binary of this build beside the test binary (`target/<profile>/<name>`), which must exist.
pub fn build_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let bin = exe
        .parent()
        .and_then(|d| d.parent())
        .map(|d| d.join(name))
        .expect("target layout");
    assert!(
        bin.exists(),
        "{} is missing: build it first (make test does: cargo build --workspace)",
        bin.display()
    );
    bin
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_test_name_is_the_path_below_the_crate() {
        fn here() {}
        assert_eq!(
            super::test_name(std::any::type_name_of_val(&here)),
            "harness::tests::the_test_name_is_the_path_below_the_crate"
        );
        assert_eq!(super::test_name("rig::udp_works::here"), "udp_works");
    }
}
