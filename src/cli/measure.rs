//! Measuring a mountsim process from outside, as `mountsim bench` does: a private network
//! namespace for its DDS traffic, its threads' CPU time and its memory from `/proc`, and its peak
//! resident memory from the kernel's own accounting (never by reading what the process prints).
//! And the machine's own timer floor ([`timer_floor`]): how late it wakes a thread that does
//! nothing, the bound under any live run's lateness.
//!
//! Linux only, like the live node's real-time setup.

use std::collections::BTreeMap;
use std::io::Read;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use mountsim::histogram::{Histogram, LATENESS_EXACT_US};

/// A network namespace with only loopback, multicast on: DDS traffic started in it never leaves
/// the machine. Deleted when dropped (processes still in it lose their network, not their life).
pub struct PrivateNetwork {
    name: String,
}

impl PrivateNetwork {
    /// A new namespace `mountsim-<tag>-<pid>`; `None` when that is not permitted (not root, no `ip`).
    pub fn create(tag: &str) -> Option<PrivateNetwork> {
        // SAFETY: getuid has no preconditions.
        if unsafe { libc::getuid() } != 0 {
            return None;
        }
        let name = format!("mountsim-{tag}-{}", std::process::id());
        let added = Command::new("ip")
            .args(["netns", "add", &name])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !added {
            return None;
        }
        let network = PrivateNetwork { name };
        let up = network
            .command("sh")
            .args([
                "-c",
                "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo",
            ])
            .status()
            .is_ok_and(|s| s.success());
        // Dropped (and so deleted) when loopback could not be set up.
        up.then_some(network)
    }

    /// `program` to run inside the namespace (`ip netns exec` execs in place: the child's pid is
    /// the program's own).
    pub fn command(&self, program: &str) -> Command {
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.name, program]);
        command
    }
}

impl Drop for PrivateNetwork {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .status();
    }
}

/// CPU seconds (user + system) of every thread of `pid`, keyed by (thread name, tid), from /proc.
pub fn thread_cpu(pid: u32) -> Vec<((String, String), f64)> {
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .filter_map(|t| t.ok())
        .filter_map(|t| {
            let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
            let name = stat.split('(').nth(1)?.split(')').next()?.to_string();
            let tid = t.file_name().to_string_lossy().into_owned();
            let rest: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
            // Fields 14 and 15 of stat (utime, stime) are 11 and 12 after the name.
            let cpu = rest.get(11)?.parse::<f64>().ok()? + rest.get(12)?.parse::<f64>().ok()?;
            Some(((name, tid), cpu / ticks))
        })
        .collect()
}

/// Resident memory of `pid` now, MiB.
pub fn rss_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kib: f64 = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kib / 1024.0)
}

/// A child in a process group of its own, killed with everything it started (a controller
/// beside the node, say) if the supervisor returns early or panics.
struct Supervised(Child);

impl Supervised {
    fn spawn(mut command: Command) -> std::io::Result<Supervised> {
        command.process_group(0).spawn().map(Supervised)
    }
}

impl Drop for Supervised {
    fn drop(&mut self) {
        // The group's id is the child's pid. SAFETY: kill has no memory preconditions; a group
        // that has already gone makes it fail harmlessly.
        unsafe { libc::kill(-(self.0.id() as libc::pid_t), libc::SIGKILL) };
        let _ = self.0.wait();
    }
}

/// What a watched process printed and how it looked from outside.
#[derive(Debug)]
pub struct Watched {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
    /// Wall-clock seconds from start to exit.
    pub wall_s: f64,
    /// CPU seconds per thread name (threads of one name summed).
    pub cpu_s: BTreeMap<String, f64>,
    /// Resident memory 5 s in and at the last sample, MiB.
    pub rss_mib: Option<(f64, f64)>,
}

/// All of a pipe, read on a thread of its own so that the child never blocks on a full pipe.
fn read_all(mut pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let _ = pipe.read_to_end(&mut bytes);
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

/// Runs `command` to its end (its output read as it comes), sampling its threads and memory
/// every `every`. Whatever the child started is killed once it has ended.
pub fn watch(mut command: Command, every: Duration) -> std::io::Result<Watched> {
    command.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = Supervised::spawn(command)?;
    let pid = child.0.id();
    let stdout = read_all(child.0.stdout.take().expect("stdout is piped"));
    let stderr = read_all(child.0.stderr.take().expect("stderr is piped"));
    let started = Instant::now();
    let (mut first_rss, mut last_rss) = (None, None);
    // Per thread the largest CPU time seen: threads end (and leave /proc) before the process does.
    let mut per_thread: BTreeMap<(String, String), f64> = BTreeMap::new();
    let status = loop {
        if let Some(status) = child.0.try_wait()? {
            break status;
        }
        std::thread::sleep(every);
        if let Some(r) = rss_mib(pid) {
            if started.elapsed() > Duration::from_secs(5) && first_rss.is_none() {
                first_rss = Some(r);
            }
            last_rss = Some(r);
        }
        for (name, seconds) in thread_cpu(pid) {
            let entry = per_thread.entry(name).or_insert(0.0);
            *entry = entry.max(seconds);
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    // Ends the rest of the group, which also closes any copy of the pipes it held.
    drop(child);
    let stdout = stdout.join().unwrap_or_default();
    let stderr = stderr.join().unwrap_or_default();
    let mut cpu_s = BTreeMap::new();
    for ((name, _), seconds) in per_thread {
        *cpu_s.entry(name).or_insert(0.0) += seconds;
    }
    Ok(Watched {
        status,
        stdout,
        stderr,
        wall_s,
        cpu_s,
        rss_mib: first_rss.zip(last_rss),
    })
}

/// Runs `command` to its end (output discarded, stderr kept for errors) and returns its exit
/// status, its stderr and its peak resident memory in MiB, as the kernel accounted it (`wait4`).
pub fn peak_rss(mut command: Command) -> std::io::Result<(ExitStatus, String, f64)> {
    command.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut child = Supervised::spawn(command)?;
    let reader = read_all(child.0.stderr.take().expect("stderr is piped"));
    let pid = child.0.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value for the kernel to overwrite.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `status` and `usage` are valid for writes; `pid` is our own unwaited child.
    let waited = loop {
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if r >= 0 || std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
            break r;
        }
    };
    if waited < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // The child is reaped: `Supervised` must neither kill a recycled pid's group nor wait again.
    std::mem::forget(child);
    let stderr = reader.join().unwrap_or_default();
    // ru_maxrss is in KiB on Linux.
    Ok((
        ExitStatus::from_raw(status),
        stderr,
        usage.ru_maxrss as f64 / 1024.0,
    ))
}

/// The longest floor measurement, s (its wake-ups are kept, 4 bytes each).
pub const FLOOR_MAX_SECONDS: f64 = 600.0;

/// How late one thread that only sleeps to absolute deadlines woke (1 µs timer slack, as the
/// tick thread). On a virtual machine whose CPUs the host stalls, every thread on a stalled
/// CPU is late, real-time or not: no live run on it can do better.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct TimerFloor {
    /// The CPU the sleeper was pinned to (`None`: wherever the scheduler put it).
    pub cpu: Option<usize>,
    /// Whether it ran as SCHED_FIFO at the priority asked for.
    pub realtime: bool,
    pub wake_ups: u64,
    /// The sleeper's period, µs (the node's tick: 250).
    pub period_us: u32,
    /// Share of wake-ups more than one period late.
    pub overrun_share: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Wake-ups more than 10 ms late: stalls of the machine, not jitter.
    pub stalls_over_10ms: u64,
}

/// Sleeps to deadlines `period` apart for `seconds` on a thread of its own, pinned to `cpu` if
/// given, as SCHED_FIFO at `rt_priority` if given and permitted (memory locked, as the node's
/// tick). A longer period costs the machine less and still sees every stall longer than it.
pub fn timer_floor(
    seconds: f64,
    period: Duration,
    cpu: Option<usize>,
    rt_priority: Option<i32>,
) -> TimerFloor {
    let period = period.max(Duration::from_micros(1));
    let ticks = (seconds.clamp(0.0, FLOOR_MAX_SECONDS) / period.as_secs_f64()) as usize;
    let sleeper = std::thread::spawn(move || {
        if let Some(cpu) = cpu {
            // SAFETY: an all-zero cpu_set_t is valid; sched_setaffinity on the calling thread
            // with an initialised set; failure only leaves the sleeper unpinned.
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
            }
        }
        let realtime = mountsim::rig::clock::prepare_for_deadlines(rt_priority);
        // Counted, not kept: 600 s at a 10 µs period would be 240 MB of wake-ups.
        let late = Histogram::new(LATENESS_EXACT_US);
        let start = Instant::now();
        for k in 0..ticks as u32 {
            let deadline = start + period * k;
            let now = Instant::now();
            if now < deadline {
                std::thread::sleep(deadline - now);
            }
            late.add(deadline.elapsed().as_secs_f64() * 1e6);
        }
        (realtime, late)
    });
    let (realtime, late) = sleeper
        .join()
        .unwrap_or_else(|_| (Default::default(), Histogram::new(LATENESS_EXACT_US)));
    let period_us = period.as_micros().min(u32::MAX as u128) as u32;
    let n = late.count();
    TimerFloor {
        cpu,
        realtime,
        wake_ups: n,
        period_us,
        overrun_share: late.above(f64::from(period_us)) as f64 / n.max(1) as f64,
        p99_us: late.percentile(0.99),
        p999_us: late.percentile(0.999),
        max_us: late.max(),
        stalls_over_10ms: late.above(10_000.0),
    }
}

/// [`timer_floor`] on every CPU this process may run on, all at once: the tick thread shares
/// whichever CPU it is on with one of them, so a stall it saw is seen there too.
pub fn timer_floor_per_cpu(
    seconds: f64,
    period: Duration,
    rt_priority: Option<i32>,
) -> Vec<TimerFloor> {
    // SAFETY: an all-zero cpu_set_t is valid for the kernel to fill.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is valid for writes of its size.
    let got =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    let cpus: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `cpu` is below CPU_SETSIZE.
        .filter(|&cpu| got == 0 && unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect();
    if cpus.is_empty() {
        return vec![timer_floor(seconds, period, None, rt_priority)];
    }
    let sleepers: Vec<_> = cpus
        .into_iter()
        .map(|cpu| std::thread::spawn(move || timer_floor(seconds, period, Some(cpu), rt_priority)))
        .collect();
    sleepers.into_iter().filter_map(|s| s.join().ok()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_rss_is_the_childs_own() {
        // A shell that holds ~64 MiB (a string doubled 26 times) peaks well above one that does
        // nothing; both are measured by the kernel, not by anything they print.
        let mut idle = Command::new("sh");
        idle.args(["-c", "true"]);
        let (status, _, small) = peak_rss(idle).unwrap();
        assert!(status.success());
        let mut big = Command::new("sh");
        big.args([
            "-c",
            "s=x; i=0; while [ $i -lt 26 ]; do s=$s$s; i=$((i+1)); done; echo ${#s} >&2",
        ]);
        let (status, stderr, large) = peak_rss(big).unwrap();
        assert!(status.success());
        assert_eq!(stderr.trim(), (1u64 << 26).to_string());
        assert!(large > small + 50.0, "{small} MiB vs {large} MiB");
    }

    #[test]
    fn watch_reads_everything_and_ends_what_the_child_started() {
        // 1 MiB on stdout would block a child whose pipe nobody reads until it exits.
        let marker = format!("{}.5", 1000 + std::process::id() % 1000);
        let mut command = Command::new("sh");
        command.args([
            "-c",
            &format!("sleep {marker} & head -c 1048576 /dev/zero | tr '\\0' x"),
        ]);
        let watched = watch(command, Duration::from_millis(20)).unwrap();
        assert!(watched.status.success());
        assert_eq!(watched.stdout.len(), 1 << 20);
        let alive = std::fs::read_dir("/proc").unwrap().flatten().any(|p| {
            std::fs::read(p.path().join("cmdline"))
                .is_ok_and(|c| c.split(|&b| b == 0).any(|arg| arg == marker.as_bytes()))
        });
        assert!(!alive, "the child's background process outlived it");
    }
}
