//! Real-time scheduling for the control threads (`--realtime-priority N`): on a robot
//! computer that also runs a camera, a logger and the network, a control tick waits
//! behind whatever the kernel's fair scheduler picks first. Under `SCHED_FIFO` the
//! control thread runs the moment its deadline comes, before any ordinary thread, as
//! ros2_control and PX4 run theirs. It needs the right to (root, `CAP_SYS_NICE` or an
//! `RLIMIT_RTPRIO` of at least N: systemd's `LimitRTPRIO=`); without it the agent
//! says so and runs on at the normal priority. The threads sleep between deadlines, so
//! a real-time one never holds a core it does not use.

use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy,
    NormalThreadSchedulePolicy, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityOsValue, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The priorities `SCHED_FIFO` takes (`sched_get_priority_min/max` on Linux).
pub const PRIORITIES: std::ops::RangeInclusive<u8> = 1..=99;

/// The calling thread could not be made real-time.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "cannot run the control thread at real-time priority {priority} (SCHED_FIFO): {reason}; \
     run the agent as root, with CAP_SYS_NICE or with an RLIMIT_RTPRIO of at least \
     {priority} (systemd: LimitRTPRIO={priority}), or leave --realtime-priority out"
)]
pub struct RealtimeRefused {
    pub priority: u8,
    pub reason: String,
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99).
pub fn enter(priority: u8) -> Result<(), RealtimeRefused> {
    let refused = |reason: String| RealtimeRefused { priority, reason };
    if !PRIORITIES.contains(&priority) {
        return Err(refused(format!(
            "the priority must be {}–{}",
            PRIORITIES.start(),
            PRIORITIES.end()
        )));
    }
    let value = ThreadPriorityValue::try_from(priority).map_err(refused)?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| refused(format!("{e:?}")))
}

/// The calling thread could not be returned to the normal scheduler.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot return the control thread to the normal scheduler (SCHED_OTHER): {0}")]
pub struct LeaveRefused(String);

/// Returns the calling thread to the normal scheduler (`SCHED_OTHER`, nice 0).
pub fn leave() -> Result<(), LeaveRefused> {
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Os(ThreadPriorityOsValue::default()),
        ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
    )
    .map_err(|e| LeaveRefused(format!("{e:?}")))
}

/// Whether the calling thread runs under `SCHED_FIFO`.
pub fn is_realtime() -> bool {
    matches!(
        thread_schedule_policy(),
        Ok(ThreadSchedulePolicy::Realtime(
            RealtimeThreadSchedulePolicy::Fifo
        ))
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_becomes_real_time_or_is_told_why_not() {
        // On its own thread: the test harness's threads must stay as they are.
        let (outcome, realtime) = std::thread::spawn(|| (enter(10), is_realtime()))
            .join()
            .unwrap();
        match outcome {
            // Allowed (root or CAP_SYS_NICE, as on the CI machines): it took effect.
            Ok(()) => assert!(realtime, "enter(10) succeeded but the thread is not FIFO"),
            // Not allowed: a message that says what to do, and nothing changed.
            Err(e) => {
                assert!(!realtime);
                assert!(e.to_string().contains("LimitRTPRIO=10"), "{e}");
            }
        }
        assert!(!is_realtime(), "the test's own thread changed");
    }

    #[test]
    fn a_real_time_thread_leaves_for_the_normal_scheduler() {
        let (entered, left, realtime) =
            std::thread::spawn(|| (enter(10).is_ok(), leave(), is_realtime()))
                .join()
                .unwrap();
        // Leaving is allowed whether or not the thread could enter.
        assert_eq!(left, Ok(()));
        assert!(!realtime, "still FIFO after leave() (entered: {entered})");
    }

    #[test]
    fn priorities_outside_fifo_s_range_are_refused() {
        for bad in [0, 100, 255] {
            let e = std::thread::spawn(move || enter(bad))
                .join()
                .unwrap()
                .unwrap_err();
            assert!(e.reason.contains("1–99"), "{bad}: {e}");
        }
    }
}
