//! `run_sim_hw` (what `pipescout sim-hw` runs) starts, serves, and ends on Ctrl-C.
//! Its own test binary: it raises SIGINT in the test process.

use std::time::Duration;

#[test]
fn sim_hw_runs_until_ctrl_c() {
    let profile = pipescout::profile::Profile::demo();
    let t = std::thread::spawn(move || pipescout::hw::run_sim_hw(&profile));
    // The SIGINT handler is installed right after the ptys are opened.
    std::thread::sleep(Duration::from_millis(1500));
    assert!(!t.is_finished(), "sim-hw ended by itself");
    // SAFETY: plain libc calls with no pointers; the handler tokio installed catches SIGINT.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGINT);
    }
    let r = t.join().expect("no panic");
    assert!(r.is_ok(), "{r:?}");
}
