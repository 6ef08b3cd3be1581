//! What the benchmarks measure and how they summarise it (Linux `/proc`).

/// The `p` quantile (0..=1) of `sorted`, nearest rank; `None` when empty.
pub fn percentile<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    let last = sorted.len().checked_sub(1)?;
    sorted
        .get((last as f64 * p.clamp(0.0, 1.0)).round() as usize)
        .copied()
}

/// The `p` quantile of nanosecond samples, in µs (NaN when there are none).
pub fn percentile_us(sorted_ns: &[u64], p: f64) -> f64 {
    percentile(sorted_ns, p).map_or(f64::NAN, |ns| ns as f64 / 1000.0)
}

/// A `/proc/PID/status` memory line (`VmRSS:`, `VmHWM:`) in MiB; `pid` may be "self".
pub fn memory_mib(pid: &str, field: &str) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The scheduling policy in a `/proc/…/stat` text (stat(5)'s 41st field: 0 normal, 1
/// FIFO). The fields are counted after the `(comm)`, which may hold spaces.
pub fn scheduling_policy(stat: &str) -> Option<u32> {
    let (_, rest) = stat.rsplit_once(')')?;
    rest.split_whitespace().nth(41 - 3)?.parse().ok()
}

/// CPU seconds used so far by process `pid` ("self" for this one).
pub fn cpu_s(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    // Fields 14 and 15 of stat(5), counted from the state field (3) here.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // USER_HZ is 100 on every mainstream Linux.
    Some((utime + stime) / 100.0)
}
