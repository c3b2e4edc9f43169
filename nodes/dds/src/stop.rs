//! Stopping when told. SIGINT and SIGTERM set a flag that every wait of a node checks, so a node
//! normally ends cleanly (exit checkpoints, CSVs, the bag's index) within a few milliseconds.
//! A node whose thread is blocked where no flag is checked (inside a DDS call that does not
//! return, say) would ignore the signal for ever and hold up whoever stopped it. So a watchdog
//! thread, started with the flag, gives the node [`GRACE`] after the signal; if the process is
//! still there then, it says what the node was doing ([`doing`]) and exits with [`EXIT_STUCK`].
//! A node that has closed everything ends its process with [`end`], which skips the C++ static
//! destructors that alone could outlast the grace on a loaded machine.
//!
//! What the node is doing is kept as two `&'static str` (an activity and its object, such as
//! "publishing" and a topic's name) behind a mutex no other thread holds for long: marking it
//! costs no allocation on the hot path of the lock-step exchange.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a node has, after SIGINT or SIGTERM, to end by itself.
pub const GRACE: Duration = Duration::from_millis(1500);
pub use qvec_args::EXIT_STUCK;

/// (activity, object) of the node's main thread.
static DOING: Mutex<(&str, &str)> = Mutex::new(("starting", ""));

/// Marks what the node's main thread does until the returned guard is dropped, when the mark
/// it replaced is back.
pub fn doing(activity: &'static str, object: &'static str) -> Doing {
    let before = std::mem::replace(&mut *lock(), (activity, object));
    Doing { before }
}

/// What [`doing`] marked last, in words ("publishing on q_values").
pub fn now_doing() -> String {
    match *lock() {
        (a, "") => a.to_string(),
        (a, o) => format!("{a} {o}"),
    }
}

fn lock() -> std::sync::MutexGuard<'static, (&'static str, &'static str)> {
    DOING.lock().unwrap_or_else(|p| p.into_inner())
}

/// Restores the mark [`doing`] replaced.
#[must_use = "the mark lasts as long as the guard"]
pub struct Doing {
    before: (&'static str, &'static str),
}

impl Drop for Doing {
    fn drop(&mut self) {
        *lock() = self.before;
    }
}

/// The flag SIGINT and SIGTERM set, with the watchdog behind it (see the module's docs). `node`
/// names the process in the watchdog's error line. A second signal is not needed: the watchdog
/// ends the process on its own.
pub fn on_signals(node: &str) -> std::io::Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = Arc::new(AtomicBool::new(false));
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    let (set, node) = (flag.clone(), node.to_string());
    std::thread::Builder::new().name("stop-watchdog".into()).spawn(move || {
        let Some(sig) = signals.forever().next() else { return };
        set.store(true, Ordering::SeqCst);
        std::thread::sleep(GRACE);
        let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
        crate::report!("error: {node} did not stop within {:.1} s of {name}: stuck {}; exiting without a clean shutdown", GRACE.as_secs_f64(), now_doing());
        // SAFETY: _exit ends the process at once; no destructor (which could block on the same
        // stuck lock) runs.
        unsafe { libc::_exit(EXIT_STUCK) }
    })?;
    Ok(flag)
}

/// Ends a node's process with `code` once it has saved, synced and closed all it owns: stdout
/// and stderr are flushed, and then the process ends at once, without the C++ static
/// destructors a normal exit runs. libtorch's deregister every operator of its dispatcher, which
/// `perf record` of an agent's exit put at 0.5-0.7 s on the main thread after its DDS
/// participant had closed (load 6); on a loaded machine that alone held stopping agents past
/// [`GRACE`]. They free only memory, which the kernel reclaims anyway.
pub fn end(code: u8) -> ! {
    use std::io::Write as _;
    *lock() = ("ending the process", "");
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: _exit ends the process; nothing of the node's is left unwritten (see above).
    unsafe { libc::_exit(code as i32) }
}

/// [`on_signals`] for a node's `main`: the flag, or None once the error has been reported (the
/// node then exits with failure).
pub fn on_signals_or_report(node: &str) -> Option<Arc<AtomicBool>> {
    on_signals(node).map_err(|e| crate::report!("error: cannot install the SIGINT/SIGTERM handlers: {e}")).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mark_lasts_as_long_as_its_guard() {
        let outer = doing("waiting for", "sim_state");
        assert_eq!(now_doing(), "waiting for sim_state");
        {
            let _inner = doing("publishing on", "q_values");
            assert_eq!(now_doing(), "publishing on q_values");
        }
        assert_eq!(now_doing(), "waiting for sim_state");
        drop(outer);
        assert_eq!(now_doing(), "starting");
    }
}
