//! CPU accounting of a node run, per process and per thread, from Linux's /proc.
//!
//! For every thread of every node process, `/proc/PID/task/TID/stat` gives the CPU time charged
//! to it (utime + stime, in clock ticks: the kernel charges each tick to the thread it
//! interrupts, so over the thousands of ticks of a window the share is exact to a few per cent)
//! and `/proc/PID/task/TID/status` its voluntary context switches (each one a sleep, so a
//! wake-up on the way back). Two snapshots, at known step counts of the sim, give each thread's
//! CPU and wake-ups per step over the window between them, beside the window's wall time.

use serde::Serialize;
use std::time::Instant;

/// One thread at one moment.
#[derive(Clone, Debug)]
struct ThreadSample {
    tid: u32,
    /// The kernel's name of the thread (15 characters at most).
    comm: String,
    cpu_ns: u64,
    wakeups: u64,
}

/// Every thread of the node processes at one moment, with the sim's step count then.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub steps: u64,
    at: Instant,
    /// (node name, pid, its threads).
    procs: Vec<(String, u32, Vec<ThreadSample>)>,
}

/// Clock ticks per second of /proc's stat times.
fn ticks_per_s() -> f64 {
    // SAFETY: sysconf reads a constant of the system.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

fn thread_sample(pid: u32, tid: u32) -> Option<ThreadSample> {
    let dir = format!("/proc/{pid}/task/{tid}");
    let stat = std::fs::read_to_string(format!("{dir}/stat")).ok()?;
    let status = std::fs::read_to_string(format!("{dir}/status")).ok()?;
    // "tid (comm) state ...": the fields after the comm, which may hold spaces; utime and stime
    // are the 14th and 15th fields of the line.
    let (head, rest) = stat.rsplit_once(") ")?;
    let comm = head.split_once(" (")?.1.to_string();
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    let cpu_ns = (ticks as f64 * 1e9 / ticks_per_s()) as u64;
    let wakeups = status.lines().find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))?.trim().parse().ok()?;
    Some(ThreadSample { tid, comm, cpu_ns, wakeups })
}

/// The threads of the running node processes `nodes` (name, pid); a process that has ended
/// is left out.
pub fn snapshot(nodes: &[(String, u32)], steps: u64) -> Snapshot {
    let at = Instant::now();
    let procs = nodes
        .iter()
        .filter_map(|(name, pid)| {
            let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
            let threads = tasks.filter_map(|t| t.ok()?.file_name().to_str()?.parse().ok()).filter_map(|tid| thread_sample(*pid, tid)).collect();
            Some((name.clone(), *pid, threads))
        })
        .collect();
    Snapshot { steps, at, procs }
}

impl Snapshot {
    /// Every process and thread of `earlier` is still here: no node has begun to shut down.
    pub fn keeps_every_thread_of(&self, earlier: &Snapshot) -> bool {
        earlier.procs.iter().all(|(_, pid, threads)| {
            self.procs.iter().find(|(_, p, _)| p == pid).is_some_and(|(_, _, now)| threads.iter().all(|t| now.iter().any(|x| x.tid == t.tid)))
        })
    }
}

/// What a thread does, from its name (RustDDS, ros2-client, smol and our nodes name theirs).
fn role(comm: &str, main: bool) -> String {
    if main {
        return "node thread (the protocol, the networks, the physics)".into();
    }
    match comm {
        "RustDDS Partici" => "RustDDS participant event loop".into(),
        "RustDDS discove" => "RustDDS discovery".into(),
        "dds-executor" => "ros2-client spinner (smol executor)".into(),
        "async-io" => "smol async-io reactor".into(),
        "stop-watchdog" => "stop watchdog".into(),
        "raw-readers" => "raw readers".into(),
        // libtorch's and OpenMP's workers carry the name of the thread that made them.
        other => format!("other ({other})"),
    }
}

/// Threads of one role in one process, per step of the window.
#[derive(Clone, Debug, Serialize)]
pub struct ThreadCpu {
    pub thread: String,
    pub threads: usize,
    pub cpu_us_per_step: f64,
    pub wakeups_per_step: f64,
}

/// One node process, per step of the window.
#[derive(Clone, Debug, Serialize)]
pub struct ProcessCpu {
    pub node: String,
    pub cpu_us_per_step: f64,
    pub wakeups_per_step: f64,
    pub threads: Vec<ThreadCpu>,
}

/// The node run's CPU between two snapshots.
#[derive(Clone, Debug, Serialize)]
pub struct CpuAccount {
    pub steps: u64,
    pub wall_us_per_step: f64,
    /// Every node process's CPU per step, summed.
    pub cpu_us_per_step: f64,
    /// CPU over wall time: how many cores the node system kept busy on average.
    pub cores_busy: f64,
    pub processes: Vec<ProcessCpu>,
}

/// CPU per step between `a` and `b` (b later, more steps). A thread that is not in `a` counts
/// from zero (it started in the window); one that ended before `b` would be lost, so the caller
/// takes `b` only while [`Snapshot::keeps_every_thread_of`] `a`.
pub fn account(a: &Snapshot, b: &Snapshot) -> Option<CpuAccount> {
    let steps = b.steps.checked_sub(a.steps).filter(|&s| s > 0)?;
    let per_step = |x: u64| x as f64 / steps as f64;
    let mut processes = Vec::new();
    for (name, pid, threads) in &b.procs {
        let before: &[ThreadSample] = a.procs.iter().find(|(_, p, _)| p == pid).map_or(&[], |(_, _, t)| t.as_slice());
        let mut roles: Vec<ThreadCpu> = Vec::new();
        for t in threads {
            let (cpu0, wake0) = before.iter().find(|x| x.tid == t.tid).map_or((0, 0), |x| (x.cpu_ns, x.wakeups));
            let r = role(&t.comm, t.tid == *pid);
            let (cpu, wake) = (per_step(t.cpu_ns.saturating_sub(cpu0)) / 1e3, per_step(t.wakeups.saturating_sub(wake0)));
            match roles.iter_mut().find(|x| x.thread == r) {
                Some(x) => {
                    x.threads += 1;
                    x.cpu_us_per_step += cpu;
                    x.wakeups_per_step += wake;
                }
                None => roles.push(ThreadCpu { thread: r, threads: 1, cpu_us_per_step: cpu, wakeups_per_step: wake }),
            }
        }
        roles.sort_by(|x, y| y.cpu_us_per_step.total_cmp(&x.cpu_us_per_step));
        processes.push(ProcessCpu {
            node: name.clone(),
            cpu_us_per_step: roles.iter().map(|r| r.cpu_us_per_step).sum(),
            wakeups_per_step: roles.iter().map(|r| r.wakeups_per_step).sum(),
            threads: roles,
        });
    }
    let wall_us_per_step = b.at.duration_since(a.at).as_secs_f64() * 1e6 / steps as f64;
    let cpu_us_per_step = processes.iter().map(|p| p.cpu_us_per_step).sum();
    Some(CpuAccount { steps, wall_us_per_step, cpu_us_per_step, cores_busy: cpu_us_per_step / wall_us_per_step, processes })
}

impl CpuAccount {
    pub fn print(&self) {
        println!(
            "CPU per step over {} steps: {:.0} us in {:.0} us of wall time ({:.2} cores busy)",
            self.steps, self.cpu_us_per_step, self.wall_us_per_step, self.cores_busy
        );
        for p in &self.processes {
            println!("  {:<10} {:>7.0} us  {:>5.1} wake-ups", p.node, p.cpu_us_per_step, p.wakeups_per_step);
            for t in &p.threads {
                if t.cpu_us_per_step >= 1.0 || t.wakeups_per_step >= 0.1 {
                    println!("    {:<52} {:>7.0} us  {:>5.1} wake-ups", t.thread, t.cpu_us_per_step, t.wakeups_per_step);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_thread_is_charged_its_cpu() {
        let me = std::process::id();
        let nodes = vec![("me".to_string(), me)];
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
        let worker = std::thread::Builder::new()
            .name("raw-readers".into())
            .spawn(move || {
                ready_tx.send(()).unwrap();
                let t = Instant::now();
                let mut x = 0u64;
                while rx.try_recv().is_err() || t.elapsed().as_millis() < 300 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                x
            })
            .unwrap();
        ready_rx.recv().unwrap();
        let a = snapshot(&nodes, 0);
        std::thread::sleep(std::time::Duration::from_millis(400));
        let b = snapshot(&nodes, 10);
        tx.send(()).unwrap();
        worker.join().unwrap();
        let acc = account(&a, &b).expect("steps in the window");
        let p = &acc.processes[0];
        let busy = p.threads.iter().find(|t| t.thread == "raw readers").expect("the worker's role");
        // 400 ms of a busy thread over 10 steps: about 40,000 us a step (ticks of 10 ms).
        assert!(busy.cpu_us_per_step > 20_000.0, "{acc:?}");
    }
}

/// One SCHED_IDLE thread per allowed core that spins while it lives (`--keep-warm`): a core then never
/// goes idle, so a node that wakes finds its virtual CPU running and its caches as it left
/// them. SCHED_IDLE threads run only when nothing else can, and any other thread that wakes
/// takes the core from them at once; what they cost is the machine's idle time, not the nodes'.
pub struct KeepWarm {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl KeepWarm {
    /// One spinner on each core this process may use.
    pub fn start() -> anyhow::Result<KeepWarm> {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut threads = Vec::new();
        for core in qvec_tools::launch::allowed_cores()? {
            let stop = stop.clone();
            threads.push(std::thread::Builder::new().name(format!("keep-warm-{core}")).spawn(move || {
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: acts on the calling thread only, with the struct it is given.
                let idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
                // A spinner that is not idle, or not on its core, would take the nodes' time.
                if !idle || qvec_tools::launch::confine_to(&[core]).is_err() {
                    eprintln!("bench_nodes --keep-warm: cannot make a SCHED_IDLE spinner on core {core}: {}", std::io::Error::last_os_error());
                    return;
                }
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    std::hint::spin_loop();
                }
            })?);
        }
        Ok(KeepWarm { stop, threads })
    }
}

impl Drop for KeepWarm {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
