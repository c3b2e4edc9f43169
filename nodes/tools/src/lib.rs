//! qvec-arms' tools: they start, supervise and record node runs and read what runs leave.
//! `qvec train` and `qvec eval` ([`run`], [`launch`], [`manifest`]); the reproduction of the
//! paper's section IV ([`experiment`] its plan, [`reproduce`] its runs, local or on Slurm, and
//! its results page); the numerics fingerprint ([`fingerprint`]); operator agreement, plots,
//! headless rendering, re-simulation and the latency timeline of recorded runs; the soak. The
//! binaries: `qvec` (those, and the scene's probe, physics audit and behaviour classification),
//! `bag` (summary, plots, recovery) and `bench_nodes`.

pub mod launch;
pub mod agreement;
pub mod experiment;
pub mod fingerprint;
pub mod manifest;
pub mod plot;
pub mod progress;
pub mod render;
pub mod reproduce;
pub mod resim;
pub mod run;
pub mod soak;
pub mod timeline;

use anyhow::{Context, Result};
use qvec_scene::behaviour::{Episode, Series};
use std::collections::BTreeMap;

/// The episodes of a recorded evaluation (SimState diagnostics and rewards).
pub fn episodes_from_bag(bag: &qvec_bag::Bag) -> Result<Vec<Episode>> {
    let states = qvec_bag::summary::sim_states(bag)?;
    anyhow::ensure!(!states.is_empty(), "{}: no SimState messages", bag.path.display());
    let mut out: BTreeMap<u64, Episode> = BTreeMap::new();
    for ((e, t), s) in &states {
        let ep = out.entry(*e).or_insert_with(|| Episode { episode: *e, series: Series::default(), returns: vec![0.0; s.rewards.len().max(2)] });
        ep.series.push_diagnostics(&s.diagnostic_names, &s.diagnostics).with_context(|| format!("episode {e} step {t}"))?;
        if *t > 0 {
            // The reset state (step 0) carries no rewards; later states one per arm.
            if ep.returns.len() < s.rewards.len() {
                ep.returns.resize(s.rewards.len(), 0.0);
            }
            for (i, r) in s.rewards.iter().enumerate() {
                ep.returns[i] += *r as f64;
            }
        }
    }
    Ok(out.into_values().collect())
}

