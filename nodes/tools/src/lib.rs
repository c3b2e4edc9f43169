//! qvec-arms tools that need no DDS: plots of returns, re-simulation of recorded episodes, and
//! reading recorded evaluations into the scene's behaviour classes. The binaries: `qvec` (the
//! scene's probe, benchmark, physics audit, behaviour classification, re-simulation), `bag`
//! (summary, plots, recovery) and `bench_nodes`.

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

