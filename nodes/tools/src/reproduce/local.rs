//! The local launcher: parallel slots on this machine, slot k on DDS domain --domain-base + k.

use super::args::ReproduceArgs;
use super::run::{run_guarded, verdict_line};
use super::store::{write_result, Layout};
use crate::experiment::Cell;
use crate::run::csv_rows;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The local scheduler: `jobs` slots on this machine, slot k on DDS domain base + k. Returns the
/// runs done and the names of the failed ones.
pub(crate) fn run_slots(l: &Layout, a: &ReproduceArgs, queue: VecDeque<(Cell, u64)>, jobs: usize, total: usize, done_before: usize, stop: &AtomicBool) -> (usize, Vec<String>) {
    // Overall progress in training episodes (the runs' evaluations are short beside them).
    let progress = crate::progress::Progress::new("reproduce", "episodes", queue.len() as u64 * a.episodes, a.quiet);
    let progress = &progress;
    let queue = Arc::new(Mutex::new(queue));
    let finished = Arc::new(Mutex::new((0usize, Vec::<String>::new())));
    let states: Vec<Arc<Mutex<String>>> = (0..jobs).map(|_| Arc::new(Mutex::new(String::new()))).collect();
    let running: Vec<Arc<Mutex<Option<(Cell, u64)>>>> = (0..jobs).map(|_| Arc::new(Mutex::new(None))).collect();
    std::thread::scope(|scope| {
        for k in 0..jobs {
            let (queue, finished, state, slot) = (queue.clone(), finished.clone(), states[k].clone(), running[k].clone());
            scope.spawn(move || loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let Some((cell, seed)) = queue.lock().unwrap().pop_front() else { return };
                *slot.lock().unwrap() = Some((cell, seed));
                let name = l.name(&cell.to_string(), seed);
                // The slot must be freed whatever happens, or the progress loop below waits on it for ever.
                match run_guarded(l, a, cell, seed, a.domain_base + k as u16, stop, &state) {
                    Ok(r) => match write_result(l, cell, seed, &r) {
                        Ok(_) => {
                            progress.println(&format!("qvec reproduce: {}", verdict_line(&r)));
                            finished.lock().unwrap().0 += 1;
                        }
                        // The run's result is what counts it as done: without it, it failed.
                        Err(e) => {
                            progress.println(&format!("qvec reproduce: {name} failed: {e:#}"));
                            finished.lock().unwrap().1.push(name);
                        }
                    },
                    Err(e) if stop.load(Ordering::Relaxed) => progress.println(&format!("qvec reproduce: {name} stopped ({e:#}); it resumes on the next call")),
                    Err(e) => {
                        progress.println(&format!("qvec reproduce: {name} failed: {e:#}"));
                        finished.lock().unwrap().1.push(name);
                    }
                }
                *slot.lock().unwrap() = None;
            });
        }
        // Progress: per slot, the run and its phase; overall rate and ETA from the episodes done.
        loop {
            let mut played = 0u64;
            let busy: Vec<String> = running
                .iter()
                .zip(&states)
                .filter_map(|(slot, st)| {
                    let (c, s) = (*slot.lock().unwrap())?;
                    let phase = st.lock().unwrap().clone();
                    let e = csv_rows(&l.run_dir(&l.name(&c.to_string(), s)).join("returns.csv")) as u64;
                    played += if phase == "eval" { a.episodes } else { e.min(a.episodes) };
                    Some(if phase == "eval" { format!("{c} s{s} eval") } else { format!("{c} s{s} ep {e}/{}", a.episodes) })
                })
                .collect();
            let (done, failed) = { let f = finished.lock().unwrap(); (f.0, f.1.len()) };
            let left = queue.lock().unwrap().len() + busy.len();
            // Stopped (SIGINT, SIGTERM): the slots take no more runs, so the queue stays as it is.
            if busy.is_empty() && (left == 0 || stop.load(Ordering::Relaxed)) {
                break;
            }
            progress.set_position((done + failed) as u64 * a.episodes + played);
            progress.set_message(format!("runs {}/{total} done (failed {failed}) | running: {}", done_before + done, if busy.is_empty() { "none".into() } else { busy.join(", ") }));
            std::thread::sleep(Duration::from_millis(500));
        }
        progress.finish();
    });
    let f = finished.lock().unwrap();
    (f.0, f.1.clone())
}
