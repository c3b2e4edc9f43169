//! What a rerun changed: OUT/results/changes.toml lists the runs whose class differs from the
//! result they replaced (a rerun at other numerics), with the class before and why. The report
//! shows them in their cells' sections, beside the class the run has now and how many of the
//! cell's runs have each class, and flags an entry that no longer describes its run.

use super::store::{Layout, RunResult};
use anyhow::{Context, Result};
use serde::Deserialize;
use std::fmt::Write as _;

pub(crate) const FILE: &str = "results/changes.toml";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    run: Vec<Change>,
}

/// One run whose class a rerun changed.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub(crate) struct Change {
    pub(crate) name: String,
    /// The replaced result's class and share ("left 5/5").
    pub(crate) before: String,
    /// Where the replaced result is: the commit whose docs/results/runs/NAME.json it is.
    pub(crate) before_commit: String,
    /// The class and share the rerun made ("right then left 5/5"): checked against the result.
    pub(crate) now: String,
    pub(crate) why: String,
}

/// The changes of OUT/results/changes.toml (none without the file).
pub(crate) fn load(l: &Layout) -> Result<Vec<Change>> {
    let path = l.out.join(FILE);
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let f: File = toml::from_str(&text).with_context(|| format!("{}: expected [[run]] tables of name, before, before_commit, now and why", path.display()))?;
    Ok(f.run)
}

/// The entry of run `name`, if it has one.
pub(crate) fn of<'a>(changes: &'a [Change], name: &str) -> Option<&'a Change> {
    changes.iter().find(|c| c.name == name)
}

/// A run's class as the tables and changes.toml write it.
pub(crate) fn class(r: &RunResult) -> String {
    format!("{} {}", r.report.label, r.report.share)
}

/// Warnings for entries that name no result here or whose `now` is not their run's class.
pub(crate) fn check(changes: &[Change], results: &[RunResult]) -> Vec<String> {
    changes
        .iter()
        .filter_map(|c| match results.iter().find(|r| r.name == c.name) {
            None => Some(format!("{FILE}: {} has no result here", c.name)),
            Some(r) if class(r) != c.now => Some(format!("{FILE}: {} is now \"{}\", not \"{}\" as the entry says: it changed again; write the entry anew", c.name, class(r), c.now)),
            Some(_) => None,
        })
        .collect()
}

/// The paragraph of a cell's changed runs (nothing where none is listed).
pub(crate) fn write_cell_changes(md: &mut String, changes: &[Change], rs: &[&RunResult]) {
    let lines: Vec<String> = rs
        .iter()
        .filter_map(|r| {
            let c = of(changes, &r.name)?;
            // Runs of the cell whose class (its label, whatever its share) is that of `k`.
            let count = |k: &str| rs.iter().filter(|x| x.report.label == label_of(k)).count();
            let stale = if class(r) != c.now { format!(" ⚠ the entry says \"{}\": the run changed again since", c.now) } else { String::new() };
            Some(format!(
                "- seed {}: **{}** before (`{}`) -> **{}** now{stale} (the cell's {} runs now: {} of the class before, {} of the class now). {}",
                r.seed,
                c.before,
                c.before_commit,
                class(r),
                rs.len(),
                count(&c.before),
                count(&class(r)),
                c.why
            ))
        })
        .collect();
    if lines.is_empty() {
        return;
    }
    let _ = writeln!(md, "**Changed by the rerun** at this code's numerics (`{FILE}`: the result each replaced, and why):\n");
    for l in lines {
        let _ = writeln!(md, "{l}");
    }
    md.push('\n');
}

/// "left then right 5/5" -> "left then right".
fn label_of(class: &str) -> &str {
    match class.rsplit_once(' ') {
        Some((label, share)) if share.contains('/') => label,
        _ => class,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_entry_is_shown_in_its_cell_and_flagged_when_its_run_changed_again() {
        let text = r#"
[[run]]
name = "repro-case1-nash-s1-e150"
before = "left 5/5"
before_commit = "beb2951"
now = "right then left 5/5"
why = "Both are accepted."
"#;
        let changes = toml::from_str::<File>(text).unwrap().run;
        let mut r: RunResult = serde_json::from_str(include_str!("../../../../docs/results/runs/repro-case1-nash-s1-e150.json")).unwrap();
        r.report.label = "right then left".into();
        r.report.share = "5/5".into();
        let mut other = r.clone();
        other.name = "repro-case1-nash-s0-e150".into();
        other.report.label = "left".into();
        let rs = [&r, &other];
        let mut md = String::new();
        write_cell_changes(&mut md, &changes, &rs);
        assert!(md.contains("seed 1: **left 5/5** before (`beb2951`) -> **right then left 5/5** now (the cell's 2 runs now: 1 of the class before, 1 of the class now). Both are accepted."), "{md}");
        assert!(check(&changes, &[r.clone(), other.clone()]).is_empty());

        r.report.label = "right".into();
        let mut md = String::new();
        write_cell_changes(&mut md, &changes, &[&r, &other]);
        assert!(md.contains("⚠ the entry says \"right then left 5/5\""), "{md}");
        let w = check(&changes, &[r, other.clone()]);
        assert!(w.len() == 1 && w[0].contains("is now \"right 5/5\""), "{w:?}");
        assert!(check(&changes, &[other])[0].contains("has no result here"));
        assert!(toml::from_str::<File>("[[run]]\nname = \"x\"\n").is_err());
    }
}
