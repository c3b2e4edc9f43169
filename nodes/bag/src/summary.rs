//! What a bag holds, for people: episodes, steps, returns per agent and total, message counts
//! per topic, duration, the run config.

use crate::{Bag, Result, ENV_METADATA, RUN_METADATA};
use qvec_msgs::SimState;
use std::collections::BTreeMap;
use std::fmt::Write;

/// One episode's outcome, from the SimState messages (a state the sim re-sent counts once).
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeRow {
    pub episode: u64,
    /// Steps played (the last step id seen).
    pub steps: u64,
    /// Sum of each agent's rewards over the episode.
    pub returns: Vec<f64>,
    pub total: f64,
    /// The episode reached its end (a done state was recorded).
    pub complete: bool,
}

/// The distinct SimStates of the bag's own run by (episode, step): the first copy of each.
///
/// A recorder keeps every message of its namespace, whatever its run id, so another run on the
/// same domain and namespace (a stranger, a test beside a reproduction) is in the bag too. Its
/// states are not this run's, and one of them with the same (episode, step) would otherwise
/// take this run's place: only the run the bag's metadata names (`run_id`) is kept. A bag whose
/// metadata names none keeps every state. [`foreign_states`] counts the others, and the
/// summary shows them.
pub fn sim_states(bag: &Bag) -> Result<BTreeMap<(u64, u64), SimState>> {
    let own = own_run_id(bag);
    let mut out = BTreeMap::new();
    for (_, s) in bag.decode_all::<SimState>("sim_state")? {
        if own.is_some_and(|r| r != s.run_id) {
            continue;
        }
        out.entry((s.episode, s.step)).or_insert(s);
    }
    Ok(out)
}

/// The run id the bag's metadata names (`qvec_run`'s `run_id`).
pub fn own_run_id(bag: &Bag) -> Option<&str> {
    bag.metadata_named(RUN_METADATA).and_then(|m| m.get("run_id")).map(String::as_str)
}

/// The SimStates of other runs than the bag's own ([`sim_states`]), counted by their run id.
pub fn foreign_states(bag: &Bag) -> Result<BTreeMap<String, usize>> {
    let mut out = BTreeMap::new();
    if let Some(own) = own_run_id(bag) {
        for (_, s) in bag.decode_all::<SimState>("sim_state")? {
            if s.run_id != own {
                *out.entry(s.run_id).or_insert(0) += 1;
            }
        }
    }
    Ok(out)
}

/// Per-episode returns of a bag.
pub fn episodes(bag: &Bag) -> Result<Vec<EpisodeRow>> {
    let mut rows: BTreeMap<u64, EpisodeRow> = BTreeMap::new();
    for ((e, t), s) in sim_states(bag)? {
        let row = rows.entry(e).or_insert_with(|| EpisodeRow { episode: e, steps: 0, returns: vec![], total: 0.0, complete: false });
        row.steps = row.steps.max(t);
        if t > 0 {
            if row.returns.len() < s.rewards.len() {
                row.returns.resize(s.rewards.len(), 0.0);
            }
            for (i, r) in s.rewards.iter().enumerate() {
                row.returns[i] += *r as f64;
            }
        }
        row.complete |= s.done;
    }
    Ok(rows
        .into_values()
        .map(|mut r| {
            r.total = r.returns.iter().sum();
            r
        })
        .collect())
}

/// The whole summary, as text.
pub fn render(bag: &Bag) -> Result<String> {
    let mut o = String::new();
    let _ = writeln!(o, "bag:       {}", bag.path.display());
    let _ = writeln!(o, "size:      {} bytes, {} chunks, profile {:?}, written by {:?}", bag.len, bag.chunks, bag.profile, bag.library);
    match &bag.damage {
        None => {
            let _ = writeln!(o, "state:     complete");
        }
        Some(d) => {
            let _ = writeln!(o, "state:     DAMAGED at byte {}: {} (showing the {} messages before it; `bag recover` fixes the file)", d.offset, d.detail, bag.messages.len());
        }
    }
    let (first, last) = bag
        .messages
        .iter()
        .fold((u64::MAX, 0u64), |(a, b), m| (a.min(m.log_time), b.max(m.log_time)));
    if !bag.messages.is_empty() {
        let _ = writeln!(o, "duration:  {:.3} s ({} messages)", (last - first) as f64 * 1e-9, bag.messages.len());
        let _ = writeln!(o, "start:     {} ns since the Unix epoch", first);
    } else {
        let _ = writeln!(o, "duration:  0 s (no messages)");
    }
    let _ = writeln!(o, "topics:");
    for c in bag.channels.values() {
        let n = bag.messages.iter().filter(|m| m.channel == c.id).count();
        let _ = writeln!(o, "  {:<28} {:>9} msgs  {}  [{}]", c.topic, n, c.schema_name, c.message_encoding);
    }
    for name in [RUN_METADATA, ENV_METADATA] {
        if let Some(m) = bag.metadata_named(name) {
            let _ = writeln!(o, "{name}:");
            for (k, v) in m {
                if v.contains('\n') || v.len() > 100 {
                    let _ = writeln!(o, "  {k}: ({} bytes; `bag summary --full` prints it)", v.len());
                } else {
                    let _ = writeln!(o, "  {k} = {v}");
                }
            }
        }
    }
    let rows = episodes(bag)?;
    for (run, count) in foreign_states(bag)? {
        let _ = writeln!(o, "other run: {count} states of run {run:?} (not this run's {:?}: left out of the episodes below)", own_run_id(bag).unwrap_or_default());
    }
    let n = rows.iter().map(|r| r.returns.len()).max().unwrap_or(0);
    let steps: u64 = rows.iter().map(|r| r.steps).sum();
    let _ = writeln!(o, "episodes:  {} ({} steps)", rows.len(), steps);
    if !rows.is_empty() {
        let mut head = format!("  {:>7} {:>6}", "episode", "steps");
        for i in 0..n {
            let _ = write!(head, " {:>10}", format!("return_{i}"));
        }
        let _ = write!(head, " {:>10}", "total");
        let _ = writeln!(o, "{head}");
        for r in &rows {
            let mut line = format!("  {:>7} {:>6}", r.episode, r.steps);
            for i in 0..n {
                let _ = write!(line, " {:>10.3}", r.returns.get(i).copied().unwrap_or(0.0));
            }
            let _ = write!(line, " {:>10.3}{}", r.total, if r.complete { "" } else { "  (incomplete)" });
            let _ = writeln!(o, "{line}");
        }
    }
    Ok(o)
}
