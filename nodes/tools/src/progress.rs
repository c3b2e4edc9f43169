//! Progress a person can read: a bar with rate and ETA on a terminal (indicatif), plain
//! timestamped lines when stderr is not a terminal (CI, logs, `> file`), at most one per
//! `interval` and one at the end, so logs stay short.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often plain-line mode prints (`QVEC_PROGRESS_SECS` overrides; default 10 s).
fn plain_interval() -> Duration {
    std::env::var("QVEC_PROGRESS_SECS").ok().and_then(|s| s.parse::<f64>().ok()).filter(|s| *s >= 0.0).map(Duration::from_secs_f64).unwrap_or(Duration::from_secs(10))
}

pub struct Progress {
    bar: ProgressBar,
    label: String,
    unit: String,
    /// Plain-line mode: when the last line was printed (None: not yet).
    plain: Option<Mutex<Option<Instant>>>,
    started: Instant,
    /// Position at the start (a resumed run): the rate counts only what this display saw.
    origin: std::sync::atomic::AtomicU64,
    interval: Duration,
    quiet: bool,
}

impl Progress {
    /// A display of `total` `unit`s (e.g. "episodes") labelled `label`; `quiet` shows nothing.
    pub fn new(label: &str, unit: &str, total: u64, quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal() && !quiet;
        let bar = if tty {
            let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr_with_hz(4));
            b.set_style(
                ProgressStyle::with_template(&format!(
                    "{{prefix:.bold}} [{{elapsed_precise}}] {{bar:30.cyan/blue}} {{pos}}/{{len}} {unit}  {{rate}}  ETA {{eta}}  {{wide_msg}}"
                ))
                .expect("progress template")
                .with_key("rate", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.2}/s", s.per_sec());
                })
                .progress_chars("=> "),
            );
            b.set_prefix(label.to_string());
            b
        } else {
            ProgressBar::hidden()
        };
        bar.set_length(total);
        Self {
            bar,
            label: label.to_string(),
            unit: unit.to_string(),
            plain: (!tty && !quiet).then(|| Mutex::new(None)),
            started: Instant::now(),
            origin: std::sync::atomic::AtomicU64::new(0),
            interval: plain_interval(),
            quiet,
        }
    }

    /// Nothing shown (tests, library callers).
    pub fn hidden() -> Self {
        Self::new("", "", 0, true)
    }

    /// Starts counting at `pos` (e.g. the first episode of a resumed run).
    pub fn set_origin(&self, pos: u64) {
        self.origin.store(pos, std::sync::atomic::Ordering::Relaxed);
        self.bar.set_position(pos);
        self.bar.reset_eta();
    }

    pub fn set_length(&self, n: u64) {
        self.bar.set_length(n);
    }

    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        self.plain_line(false);
    }

    pub fn set_position(&self, pos: u64) {
        if pos != self.bar.position() {
            self.bar.set_position(pos);
            self.plain_line(false);
        }
    }

    pub fn set_message(&self, msg: String) {
        if msg != self.bar.message() {
            self.bar.set_message(msg);
            self.plain_line(false);
        }
    }

    /// A line above the bar (or a plain line).
    pub fn println(&self, line: &str) {
        if self.quiet {
            return;
        }
        if self.plain.is_some() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    pub fn finish(&self) {
        self.plain_line(true);
        self.bar.finish();
    }

    /// The plain line: "[label] 12/150 episodes, 1.3/s, ETA 1m38s: message".
    pub fn line(&self) -> String {
        let (pos, len) = (self.bar.position(), self.bar.length().unwrap_or(0));
        let secs = self.started.elapsed().as_secs_f64().max(1e-3);
        let rate = pos.saturating_sub(self.origin.load(std::sync::atomic::Ordering::Relaxed)) as f64 / secs;
        let eta = if rate > 0.0 && len > pos { fmt_secs((len - pos) as f64 / rate) } else if len > 0 && pos >= len { "0s".into() } else { "?".into() };
        let msg = self.bar.message();
        let msg = if msg.is_empty() { String::new() } else { format!(": {msg}") };
        format!("[{}] {pos}/{len} {}, {rate:.2}/s, ETA {eta}{msg}", self.label, self.unit)
    }

    fn plain_line(&self, last: bool) {
        let Some(p) = &self.plain else { return };
        let mut t = p.lock().unwrap();
        if last || t.is_none_or(|t| t.elapsed() >= self.interval) {
            eprintln!("{}", self.line());
            *t = Some(Instant::now());
        }
    }
}

/// 95 s as "1m35s", 3700 s as "1h01m40s".
pub fn fmt_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, x) => format!("{x}s"),
        (0, m, x) => format!("{m}m{x:02}s"),
        (h, m, x) => format!("{h}h{m:02}m{x:02}s"),
    }
}
