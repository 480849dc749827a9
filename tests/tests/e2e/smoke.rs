//! The `telestudy` binary as a user runs it.

use std::process::Command;

use telestudy_tests::harness::telestudy_bin;
use telestudy_tests::multicast_test;

#[test]
fn smoke_sees_the_whole_catalogue_over_udpm() {
    multicast_test!(|net| {
        let out = Command::new(telestudy_bin())
            .args(["smoke", "--lcm-url", &net.url])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains("published 8 messages, received 8 back, 0 decode errors"),
            "{stdout}"
        );
        for (channel, ty) in lcmtypes::channels::CATALOGUE {
            let line = stdout
                .lines()
                .find(|l| l.starts_with(channel))
                .unwrap_or_else(|| panic!("no line for {channel}:\n{stdout}"));
            assert!(line.contains(ty), "{line}");
        }
    });
}

#[test]
fn smoke_uses_lcm_default_url() {
    multicast_test!(|net| {
        let out = Command::new(telestudy_bin())
            .arg("smoke")
            .env("LCM_DEFAULT_URL", &net.url)
            .output()
            .unwrap();
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains(&net.url));
    });
}

#[test]
fn bad_input_is_a_clear_error_and_a_failure() {
    for (args, needle) in [
        (&["smoke", "--lcm-url", "239.1.1.1"][..], "has no provider"),
        (&["smoke", "--lcm-url", "http://x"][..], "unknown provider"),
        (&["smoke", "--timeout=-1"][..], "not a positive number"),
        (&["smoke", "--timeout", "abc"][..], "not a positive number"),
        (&["nosuchcommand"][..], "unrecognized subcommand"),
    ] {
        let out = Command::new(telestudy_bin()).args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    // A provider liblcm cannot open: the whole chain is printed.
    let out = Command::new(telestudy_bin())
        .args(["smoke", "--lcm-url", "file:///nonexistent/dir/x.log?mode=r"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("telestudy: error: LCM transport: cannot create an LCM instance for file:"),
        "{err}"
    );
}
