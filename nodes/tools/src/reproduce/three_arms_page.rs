//! The generated part of docs/three-arms.md: the three-arm cells' results, rewritten by every
//! report between two markers, so that the page's table is what the results are. The prose
//! around the markers (why a cell reaches its expectation or not) is written by hand.

use super::agreement_tables::{agreement_op, pooled_agreement, pooled_lift_agreement, share};
use super::report::{listed, of_cell, wilson, Marks};
use super::store::{Layout, RunResult};
use crate::experiment::Section;
use anyhow::{anyhow, Context, Result};
use std::fmt::Write as _;

pub(crate) const PAGE: &str = "three-arms.md";
pub(crate) const BEGIN: &str = "<!-- qvec reproduce writes the three-arm results from here (docs/three-arms.md's own prose is above and below) -->";
pub(crate) const END: &str = "<!-- qvec reproduce writes up to here -->";

/// Rewrite OUT/three-arms.md's generated part from `results`. A sandbox OUT starts from the
/// repository's page, which it leaves as it is.
pub(crate) fn update(l: &Layout, results: &[RunResult], marks: &Marks) -> Result<()> {
    let cells = listed(results, &[Section::ThreeArms], &[]);
    if cells.is_empty() {
        return Ok(());
    }
    let path = l.out.join(PAGE);
    let source = if path.exists() { path.clone() } else { l.root.join(super::store::DEFAULT_OUT).join(PAGE) };
    let page = std::fs::read_to_string(&source).with_context(|| format!("cannot read {}", source.display()))?;
    let block = block(results, &cells, marks);
    let new = splice(&page, &block).map_err(|e| anyhow!("{}: {e}", source.display()))?;
    if new != page || source != path {
        std::fs::write(&path, new).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// `page` with the text between [`BEGIN`] and [`END`] replaced by `block`.
pub(crate) fn splice(page: &str, block: &str) -> Result<String, String> {
    let missing = |m: &str| format!("expected the marker line `{m}` once, found it {} times", page.matches(m).count());
    if page.matches(BEGIN).count() != 1 {
        return Err(missing(BEGIN));
    }
    if page.matches(END).count() != 1 {
        return Err(missing(END));
    }
    let (head, rest) = page.split_once(BEGIN).expect("counted");
    let Some((_, tail)) = rest.split_once(END) else {
        return Err(format!("expected the marker line `{END}` after `{BEGIN}`"));
    };
    Ok(format!("{head}{BEGIN}\n\n{block}\n{END}{tail}"))
}

/// The table of every three-arm cell's runs, the count of those that reach their expectation,
/// and the agreement on which arms lift, pooled per cell.
fn block(results: &[RunResult], cells: &[&crate::experiment::CellSpec], marks: &Marks) -> String {
    let mut md = String::new();
    let seeds = |rs: &[&RunResult]| rs.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ");
    let _ = writeln!(md, "| cell | expected | reached (95 % interval) | class per seed (share of the evaluation episodes) | dropped episodes |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    let (mut runs, mut reached, mut episodes, mut dropped, mut stale) = (0, 0, 0, 0, 0);
    for spec in cells {
        let rs = of_cell(results, spec.cell);
        let k = rs.iter().filter(|r| r.report.pass == Some(true)).count();
        let (lo, hi) = wilson(k, rs.len());
        let classes = rs
            .iter()
            .map(|r| {
                let mark = if r.report.pass == Some(false) { " ✗" } else { "" };
                // "5/5" goes without saying; "3/5" is said.
                let full = r.report.share.split_once('/').is_some_and(|(k, n)| k == n);
                let share = if full { String::new() } else { format!(" ({})", r.report.share) };
                format!("s{}: {}{share}{mark}{}", r.seed, r.report.label, if marks.old.0.contains_key(&r.name) { " †" } else { "" })
            })
            .collect::<Vec<_>>()
            .join(", ");
        let d: usize = rs.iter().map(|r| r.report.dropped_episodes).sum();
        let _ = writeln!(md, "| {} | {} | **{k}/{}** ({lo:.2}-{hi:.2}) | {classes} | {d} |", spec.cell, spec.description, rs.len());
        runs += rs.len();
        reached += k;
        dropped += d;
        episodes += rs.iter().map(|r| r.report.per_episode.len()).sum::<usize>();
        stale += rs.iter().filter(|r| marks.old.0.contains_key(&r.name)).count();
    }
    let _ = writeln!(
        md,
        "\n{reached} of {runs} runs reach their cell's expected behaviour; {dropped} of their {episodes} evaluation episodes are dropped. \
         ✗ marks a run that misses, † one that is outdated ({stale} of {runs}: made by other numerics or settings than the code's; \
         docs/results.md says what differs). Written by `qvec reproduce` from docs/results/runs/*.json.\n"
    );
    for spec in cells {
        let rs = of_cell(results, spec.cell);
        if rs.iter().any(|r| super::changes::of(&marks.changes, &r.name).is_some()) {
            let _ = writeln!(md, "{}:\n", spec.cell);
            super::changes::write_cell_changes(&mut md, &marks.changes, &rs);
        }
    }
    let rows: Vec<String> = cells
        .iter()
        .filter_map(|spec| {
            let name = spec.cell.to_string();
            let rs: Vec<&RunResult> = of_cell(results, spec.cell).into_iter().filter(|r| r.agreement.is_some()).collect();
            let op = agreement_op(&name)?;
            let (whole, lifts) = (pooled_agreement(&rs, op)?, pooled_lift_agreement(&rs, op)?);
            let k = rs.iter().filter(|r| r.report.pass == Some(true)).count();
            Some(format!("| {name} | {} | {} | {} | {k}/{} |", seeds(&rs), share(whole), share(lifts), rs.len()))
        })
        .collect();
    if !rows.is_empty() {
        let _ = writeln!(md, "The operator agreement with the cell's own operator, pooled over the runs that have it (section \"Reading the operator agreement\" below):\n");
        let _ = writeln!(md, "| cell | seeds | whole joint action | which arms lift | reached |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        for r in rows {
            let _ = writeln!(md, "{r}");
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_only_the_marked_part_and_names_a_missing_marker() {
        let page = format!("# Page\n\nprose\n{BEGIN}\nold table\n{END}\nmore prose\n");
        assert_eq!(splice(&page, "new table\n").unwrap(), format!("# Page\n\nprose\n{BEGIN}\n\nnew table\n\n{END}\nmore prose\n"));
        let e = splice("# Page\n", "x").unwrap_err();
        assert!(e.contains(BEGIN) && e.contains("0 times"), "{e}");
        let twice = format!("{BEGIN}\n{END}\n{BEGIN}\n{END}\n");
        assert!(splice(&twice, "x").unwrap_err().contains("2 times"));
        let reversed = format!("{END}\n{BEGIN}\n");
        assert!(splice(&reversed, "x").unwrap_err().contains("after"));
    }
}
