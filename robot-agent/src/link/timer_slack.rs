//! Timer slack for the control threads. Linux lets a sleeping thread's timer fire up to
//! its "slack" late (50 µs by default) so that wake-ups can be grouped; a control tick
//! every 10 ms gains nothing from grouping and loses that much precision. With the
//! slack at 1 µs a sleep wakes as early as the kernel can manage, which is what lets a
//! single robot's thread sleep to its deadline instead of spinning through the last
//! part of it (the spin was over half of the agent's CPU).

/// The slack the control threads ask for, in nanoseconds (the kernel's smallest is 1).
pub const CONTROL_THREAD_SLACK_NS: u64 = 1_000;

/// Sets the calling thread's timer slack to [`CONTROL_THREAD_SLACK_NS`]; false where
/// the kernel refused or the platform has no such setting (the thread then keeps its
/// default, which costs only precision).
pub fn tighten() -> bool {
    #[cfg(target_os = "linux")]
    {
        nix::sys::prctl::set_timerslack(CONTROL_THREAD_SLACK_NS).is_ok()
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calling thread's timer slack, as the kernel reports it.
    #[cfg(target_os = "linux")]
    fn current_ns() -> u64 {
        nix::sys::prctl::get_timerslack().unwrap() as u64
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn a_control_thread_s_timers_are_tightened_and_no_other_thread_s() {
        // On its own thread: the harness's threads keep theirs.
        let before = current_ns();
        let (tightened, during) = std::thread::spawn(|| (tighten(), current_ns()))
            .join()
            .unwrap();
        assert!(tightened);
        assert_eq!(during, CONTROL_THREAD_SLACK_NS);
        assert_ne!(before, CONTROL_THREAD_SLACK_NS);
        assert_eq!(current_ns(), before, "the test's own thread changed");
    }
}
