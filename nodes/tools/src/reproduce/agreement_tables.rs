//! The results page's operator agreement: pooled over a cell's runs, per operator, and on which
//! arms lift.

use super::store::RunResult;
use crate::agreement::Agreement;
use crate::experiment::Cell;
use std::fmt::Write as _;

/// The operator whose agreement a cell is judged by (none for the independent learners, which
/// apply no operator, and for the distribution operators).
pub(crate) fn agreement_op(cell: &str) -> Option<&'static str> {
    match cell.parse::<Cell>().ok()?.method {
        // A distribution operator's choice is sampled from a distribution, not one of a set of
        // joint actions; the agreement table gives its NashConv on the true game instead.
        qvec_core::Method::QVector(op) if op.is_mixed() => None,
        qvec_core::Method::QVector(op) => Some(op.name()),
        qvec_core::Method::Independent => None,
    }
}

/// Agreement pooled over runs: states where the learned joint action was `op`'s choice, over
/// all states (None when no run has it).
pub(crate) fn pooled_agreement(rs: &[&RunResult], op: &str) -> Option<(usize, usize)> {
    let with: Vec<&Agreement> = rs.iter().filter_map(|r| r.agreement.as_ref()).collect();
    (!with.is_empty()).then(|| (with.iter().map(|a| a.matched.get(op).copied().unwrap_or(0)).sum(), with.iter().map(|a| a.states).sum()))
}

/// [`pooled_agreement`] on the lift components: None unless every run with an agreement has them
/// (a share over some runs' states is not the cell's).
pub(crate) fn pooled_lift_agreement(rs: &[&RunResult], op: &str) -> Option<(usize, usize)> {
    pool_lifts(&rs.iter().filter_map(|r| r.agreement.as_ref()).collect::<Vec<_>>(), op)
}

/// (lift matches, states) summed over `with`; None where it is empty or one lacks the lift counts.
pub(crate) fn pool_lifts(with: &[&Agreement], op: &str) -> Option<(usize, usize)> {
    let lifted: Option<Vec<(usize, usize)>> = with.iter().map(|a| Some((a.lift_matched.as_ref()?.get(op).copied().unwrap_or(0), a.states))).collect();
    lifted.filter(|v| !v.is_empty()).map(|v| (v.iter().map(|x| x.0).sum(), v.iter().map(|x| x.1).sum()))
}

/// A pooled (matches, states) as the tables print it.
pub(crate) fn share((k, n): (usize, usize)) -> String {
    format!("{:.2}", k as f64 / n.max(1) as f64)
}

/// An agreement table's rate columns, one per operator of `ops` (`pooled` in the same order),
/// the cell's own operator in bold.
pub(crate) fn rate_cells(cell: &str, ops: &[&str], pooled: &[(usize, usize)]) -> String {
    let own = agreement_op(cell);
    ops.iter().zip(pooled).map(|(op, &p)| if own == Some(*op) { format!("**{}**", share(p)) } else { share(p) }).collect::<Vec<_>>().join(" | ")
}

/// A cell's agreement with its own operator, pooled over its runs ("-" without one), and over
/// how many of them where not every run has it; then on which arms lift, where every run has it.
pub(crate) fn own_agreement(cell: &str, rs: &[&RunResult]) -> String {
    let with = rs.iter().filter(|r| r.agreement.is_some()).count();
    let part = if with < rs.len() { format!(" ({with} of {} runs)", rs.len()) } else { String::new() };
    let Some(op) = agreement_op(cell) else { return "-".into() };
    let Some(whole) = pooled_agreement(rs, op) else { return "-".into() };
    let lift = pooled_lift_agreement(rs, op).map(|p| format!("; lifts {}", share(p))).unwrap_or_default();
    format!("{}{lift}{part}", share(whole))
}

/// An operator agreement section: per cell, pooled over its seeds and evaluation episodes,
/// the share of visited states where the learned joint action was each operator's choice on
/// the true one-step game; the cell's own operator in bold. The two-arm section says what is
/// measured; a section for more arms refers to it.
pub(crate) fn write_agreement(md: &mut String, results: &[RunResult], cells: &[&str], arms: usize) {
    let ops: Vec<&str> = qvec_core::Operator::ALL.iter().map(|o| o.name()).collect();
    let joint_actions = qvec_scene::ARM_ACTIONS.len().pow(arms as u32);
    if arms == 2 {
        let _ = writeln!(
            md,
            "## Operator agreement\n\n`qvec_tools::agreement` (`qvec agreement BAG`): at every state a greedy evaluation episode \
             visited, the true one-step game r^i(s, a) of all {joint_actions} joint actions, simulated from that state's full MuJoCo state, and \
             whether the joint action the agents took there is among each operator's choices on it (ties within {} reward). Pooled \
             over a cell's seeds and evaluation episodes; the cell's own operator in bold (the independent learners apply none). The \
             learned Q^i(s, a) = r^i + gamma V^i(s') also values the next state (gamma: see the hyper-parameters below), so an \
             operator on the learned game may rightly differ from the one-step game where the joint actions lead to states of \
             different value: agreement measures how much of the policy the immediate game explains, not a pass mark.\n",
            crate::agreement::TIE_TOLERANCE,
        );
        let _ = writeln!(
            md,
            "NashConv (`qvec_core::strategies::nash_conv`): at every visited state, what the arms together could gain by each \
             deviating alone from the cell's choice (its joint action, or a distribution operator's distribution), on the learned \
             game (the recorded acting Q-values, the choice recomputed from them as the agents made it) and on the true one-step \
             game; the mean over the states, in reward units. Zero on the learned game for an equilibrium operator.\n"
        );
    } else {
        let _ = writeln!(
            md,
            "## Operator agreement ({arms} arms)\n\nAs for two arms (Operator agreement, above), on the true one-step game of all \
             {joint_actions} joint actions at every visited state; NashConv likewise, summed over the {arms} arms' deviations.\n"
        );
    }
    let _ = writeln!(md, "| cell | runs | states | {} | NashConv learned | NashConv true |", ops.join(" | "));
    let _ = writeln!(md, "|---|---|---|{}---|---|", "---|".repeat(ops.len()));
    for &cell in cells {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell && r.agreement.is_some()).collect();
        if rs.is_empty() {
            continue;
        }
        let whole: Vec<(usize, usize)> = ops.iter().map(|op| pooled_agreement(&rs, op).expect("runs with agreement")).collect();
        let rates = rate_cells(cell, &ops, &whole);
        let states: usize = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| a.states).sum();
        // State-weighted over the runs, where every run has it.
        let pooled = |f: fn(&Agreement) -> Option<f64>| -> String {
            let parts: Option<Vec<(f64, usize)>> = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| f(a).map(|x| (x, a.states))).collect();
            parts.map(|p| format!("{:.3}", p.iter().map(|(x, n)| x * *n as f64).sum::<f64>() / states.max(1) as f64)).unwrap_or_else(|| "-".into())
        };
        let _ = writeln!(
            md,
            "| {cell} | {} | {states} | {} | {} | {} |",
            rs.len(),
            rates,
            pooled(|a| a.nash_conv_learned),
            pooled(|a| a.nash_conv_true)
        );
    }
    md.push('\n');
    write_lift_agreement(md, results, cells, &ops);
}

/// The agreement on the lift components alone, for the cells whose every run has it.
pub(crate) fn write_lift_agreement(md: &mut String, results: &[RunResult], cells: &[&str], ops: &[&str]) {
    let rows: Vec<(&str, Vec<&RunResult>, Vec<(usize, usize)>)> = cells
        .iter()
        .filter_map(|&cell| {
            let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell && r.agreement.is_some()).collect();
            let pooled = ops.iter().map(|op| pooled_lift_agreement(&rs, op)).collect::<Option<Vec<_>>>()?;
            Some((cell, rs, pooled))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "On which arms lift (`qvec_scene::lifts`): the same states, a match where the arms that elevated joint 2 are exactly \
         those of one of the operator's choices, whatever the elbows did. A holding arm's elbow move changes its reward by more \
         than the tie tolerance, so the whole joint action above also asks whether the holding arms moved their elbows as the \
         one-step game prefers; this asks only whether the arms the operator would lift lifted.\n"
    );
    let _ = writeln!(md, "| cell | runs | states | {} |", ops.iter().map(|op| format!("{op} (lifts)")).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(md, "|---|---|---|{}", "---|".repeat(ops.len()));
    for (cell, rs, pooled) in rows {
        let states: usize = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| a.states).sum();
        let _ = writeln!(md, "| {cell} | {} | {states} | {} |", rs.len(), rate_cells(cell, ops, &pooled));
    }
    md.push('\n');
}
