//! OUT/results.md from the per-run results: one writer, driven by the plan's sections
//! ([`crate::experiment::Section`]).

use qvec_scene::PresetScene;
use super::agreement_tables::{own_agreement, write_agreement};
use super::args::ReproduceArgs;
use super::figures::episode_figures;
use super::plan::{outdated, Stale};
use super::store::{load_results, Layout, RunResult};
use crate::experiment::{self, Cell, CellSpec, Section};
use anyhow::{anyhow, Context, Result};
use qvec_scene::behaviour;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The 95 % Wilson score interval of a success rate of `k` out of `n` (z = 1.96): unlike the
/// normal approximation it stays inside [0, 1] and is not empty at 0/n or n/n.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_964f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((center - half).max(0.0), (center + half).min(1.0))
}

pub(crate) fn fmt_dur(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}h{:02}m{:02}s", s / 3600, s % 3600 / 60, s % 60)
}

/// How the runs of an invocation ran: in local slots, or as Slurm job arrays (their ids).
pub(crate) enum Ran {
    Slots(usize),
    Slurm(Vec<String>),
}

/// How, where and at which commit the runs of a results page were made.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Invocation {
    command: String,
    jobs: usize,
    /// The Slurm job arrays that ran the runs (absent: local slots, `jobs` of them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    slurm_arrays: Vec<String>,
    wall_s: f64,
    finished_utc: String,
    machine: String,
    load: String,
    commit: String,
}

impl Invocation {
    fn now(commit: &str, ran: &Ran, wall_s: f64, command: &str) -> Self {
        let (jobs, slurm_arrays) = match ran {
            Ran::Slots(n) => (*n, Vec::new()),
            Ran::Slurm(ids) => (0, ids.clone()),
        };
        let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| t.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())).unwrap_or_default();
        let mem_gb = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| t.lines().next().and_then(|l| l.split_whitespace().nth(1)).and_then(|kb| kb.parse::<f64>().ok())).map(|kb| kb / 1e6).unwrap_or(0.0);
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        Self {
            command: command.to_string(),
            jobs,
            slurm_arrays,
            wall_s,
            finished_utc: crate::manifest::utc_now(),
            machine: format!("{cores} cores ({cpu}), {mem_gb:.0} GB RAM, {}", std::fs::read_to_string("/proc/sys/kernel/osrelease").map(|r| format!("Linux {}", r.trim())).unwrap_or_default()),
            load: crate::manifest::load_average(),
            commit: commit.to_string(),
        }
    }
}

/// A cell's summary over its runs, as the results tables show it.
pub(crate) struct Summary {
    /// "s0: left 5/5 ✓, s1: ..." (no mark for a cell without an expectation).
    observed: String,
    /// "k/n" and its Wilson interval; "-" without an expectation.
    success: String,
    interval: String,
    dropped: usize,
    /// Means over the runs.
    height: f64,
    tilt: f64,
    returns: Vec<f64>,
}

/// What the page marks beside the results: the outdated ones and those a rerun changed.
pub(crate) struct Marks {
    pub(crate) old: Outdated,
    pub(crate) changes: Vec<super::changes::Change>,
}

/// The finished runs that are outdated ([`outdated`]: made by other numerics, or with other
/// settings than their cell has now), by run name; the page marks them until they are rerun.
pub(crate) struct Outdated(pub(crate) std::collections::BTreeMap<String, Stale>);

impl Outdated {
    pub(crate) fn of(l: &Layout, a: &ReproduceArgs, results: &[RunResult], current: &str) -> Outdated {
        let mut m = std::collections::BTreeMap::new();
        for r in results {
            let Ok(cell) = r.cell().parse::<Cell>() else { continue };
            match outdated(l, a, cell, r, current) {
                Ok(d) if !d.is_current() => {
                    m.insert(r.name.clone(), d);
                }
                Ok(_) => {}
                Err(e) => eprintln!("qvec reproduce: {}: cannot tell whether it was made with the current settings: {e:#}", r.name),
            }
        }
        Outdated(m)
    }

    /// The page's and the log's count: "N of M results are outdated (K made by other numerics)".
    pub(crate) fn summary(&self, results: usize) -> String {
        let numerics = self.0.values().filter(|s| s.numerics.is_some()).count();
        format!("{} of {results} results are outdated ({numerics} made by other numerics)", self.0.len())
    }
}

impl Summary {
    fn of(rs: &[&RunResult], arms: usize, baseline: bool, old: &Outdated) -> Summary {
        let passed = rs.iter().filter(|r| r.report.pass == Some(true)).count();
        let (success, interval) = if baseline {
            ("-".to_string(), "-".to_string())
        } else {
            let (lo, hi) = wilson(passed, rs.len());
            (format!("{passed}/{}", rs.len()), format!("{lo:.2}-{hi:.2}"))
        };
        let n = rs.len() as f64;
        let mean = |f: &dyn Fn(&RunResult) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
        let mark = |r: &RunResult| match r.report.pass {
            Some(true) => " ✓",
            Some(false) => " ✗",
            None => "",
        };
        Summary {
            observed: rs
                .iter()
                .map(|r| format!("s{}: {} {}{}{}", r.seed, r.report.label, r.report.share, mark(r), if old.0.contains_key(&r.name) { " †" } else { "" }))
                .collect::<Vec<_>>()
                .join(", "),
            success,
            interval,
            dropped: rs.iter().map(|r| r.report.dropped_episodes).sum(),
            height: mean(&|r| r.report.final_pot_height_m),
            tilt: mean(&|r| r.report.final_tilt_deg),
            returns: (0..arms).map(|i| mean(&|r| r.report.returns.get(i).copied().unwrap_or(f64::NAN))).collect(),
        }
    }
}

/// The returns' column header(s) of a table row: one column per arm for two (left, right), one
/// column of them all for more.
pub(crate) fn returns_header(arms: usize) -> String {
    if arms == 2 {
        "return left | return right".into()
    } else {
        format!("returns ({})", qvec_scene::arm_names(arms).join(", "))
    }
}

/// Mean returns per arm as [`returns_header`]'s cells.
pub(crate) fn returns_cells(returns: &[f64]) -> String {
    let v: Vec<String> = returns.iter().map(|x| format!("{x:.0}")).collect();
    if v.len() == 2 { v.join(" | ") } else { v.join(", ") }
}

/// The results of one cell, in seed order.
pub(crate) fn of_cell<'a>(results: &'a [RunResult], cell: Cell) -> Vec<&'a RunResult> {
    let name = cell.to_string();
    results.iter().filter(|r| r.cell() == name).collect()
}

/// The cells of `sections` a table lists: those of the sections in `always`, and the others where
/// any of their runs has a result.
pub(crate) fn listed(results: &[RunResult], sections: &[Section], always: &[Section]) -> Vec<&'static CellSpec> {
    experiment::CELLS.iter().filter(|c| sections.contains(&c.section) && (always.contains(&c.section) || !of_cell(results, c.cell).is_empty())).collect()
}

/// A summary table: one row per cell, "not run" for a listed cell without results.
pub(crate) fn write_summary_table(md: &mut String, results: &[RunResult], cells: &[&CellSpec], arms: usize, marks: &Marks) {
    let _ = writeln!(md, "| cell | c | operator | expected | observed per seed (share of episodes) | success | 95 % interval | operator agreement | dropped episodes | final pot height (m) | final tilt (deg) | {} |", returns_header(arms));
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|{}", if arms == 2 { "---|---|" } else { "---|" });
    for spec in cells {
        let (cell, costs, method) = (spec.cell.to_string(), spec.cell.costs_label(), spec.cell.method);
        let exp = match (spec.expected, method) {
            (Some(_), _) => spec.description,
            (None, qvec_core::Method::QVector(op)) if op.is_mixed() => "(additional strategy; none)",
            (None, _) => "(baseline)",
        };
        let rs = of_cell(results, spec.cell);
        if rs.is_empty() {
            let _ = writeln!(md, "| {cell} | {costs} | {method} | {exp} | not run | - | - | - | - | - | - | {} |", if arms == 2 { "- | -" } else { "-" });
            continue;
        }
        let row = Summary::of(&rs, arms, spec.expected.is_none(), &marks.old);
        let _ = writeln!(
            md,
            "| {cell} | {costs} | {method} | {exp} | {} | {} | {} | {} | {} | {:.3} | {:.1} | {} |",
            row.observed,
            row.success,
            row.interval,
            own_agreement(&cell, &rs),
            row.dropped,
            row.height,
            row.tilt,
            returns_cells(&row.returns)
        );
    }
    md.push('\n');
}

/// A table's operator agreement and then each of its cells' own section.
pub(crate) fn write_agreement_and_cells(md: &mut String, l: &Layout, results: &[RunResult], cells: &[&CellSpec], arms: usize, marks: &Marks) -> Result<()> {
    let names: Vec<String> = cells.iter().map(|c| c.cell.to_string()).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    if arms == 2 || results.iter().any(|r| names.contains(&r.cell()) && r.agreement.is_some()) {
        write_agreement(md, results, &names, arms);
    }
    for spec in cells {
        let rs = of_cell(results, spec.cell);
        if !rs.is_empty() {
            write_cell(md, l, spec, &rs, marks)?;
        }
    }
    Ok(())
}

/// The two-arm sections: the paper's cells always, the Table III cells, baselines and
/// distribution operators where run; one table, its agreement, then each cell.
pub(crate) fn write_two_arms(md: &mut String, l: &Layout, results: &[RunResult], marks: &Marks) -> Result<()> {
    let cells = listed(results, &[Section::Paper, Section::TableIii, Section::Baselines, Section::Strategies], &[Section::Paper]);
    write_summary_table(md, results, &cells, 2, marks);
    write_agreement_and_cells(md, l, results, &cells, 2, marks)
}

/// The three-arm section: its own summary and cells, where any was run.
pub(crate) fn write_three_arms(md: &mut String, l: &Layout, results: &[RunResult], marks: &Marks) -> Result<()> {
    if listed(results, &[Section::ThreeArms], &[]).is_empty() {
        return Ok(());
    }
    let _ = writeln!(
        md,
        "# Three arms\n\nThree UR5e arms around one pot (`assets/three_arm_lift.xml`), one agent each, 64 joint actions; \
         the scene, the cost presets, the probed one-step games and every cell's expected behaviour are in docs/three-arms.md, \
         written there before these runs. Classes as above for n arms (`qvec_scene::behaviour`): the arms that lifted, in phases \
         (`+` joins arms that lifted together, `_then_` a later phase that started once every arm of the one before had mostly \
         finished), \"all\" for all three together with the pot high and level, \"dropped\" as above. Success rule: \
         `qvec_tools::experiment::CELLS`. Operator agreement: the share of visited states where the joint action taken \
         was the cell's operator's choice on the true one-step game, and after \"lifts\" where the arms that lifted were those \
         of one of its choices (both below).\n"
    );
    let cells = listed(results, &[Section::ThreeArms], &[Section::ThreeArms]);
    write_summary_table(md, results, &cells, 3, marks);
    write_agreement_and_cells(md, l, results, &cells, 3, marks)
}

/// A cell's section: per-seed table, training returns, one evaluation episode drawn.
pub(crate) fn write_cell(md: &mut String, l: &Layout, spec: &CellSpec, rs: &[&RunResult], marks: &Marks) -> Result<()> {
    write_seed_table(md, spec, rs, marks);
    write_returns_plot(md, l, spec, rs);
    write_episode_figures(md, l, spec, rs);
    Ok(())
}

/// The cell's heading and one row per seed, then what is outdated among them.
fn write_seed_table(md: &mut String, spec: &CellSpec, rs: &[&RunResult], marks: &Marks) {
    let (cell, arms) = (&spec.cell.to_string(), spec.cell.arms());
    let names = qvec_scene::arm_names(arms).join(", ");
    let _ = writeln!(md, "## {cell}\n\nExpected: {}.\n", spec.description);
    let _ = writeln!(md, "| seed | behaviour | share | episodes | pass | dropped | final pot height (m) | final tilt (deg) | max tilt (deg) | {} | max joint-2 travel (rad) | lift start step ({names}) | train wall | eval wall |", returns_header(arms));
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|{}---|---|---|---|", if arms == 2 { "---|---|" } else { "---|" });
    for r in rs {
        let p = &r.report;
        let dropped = if p.dropped.is_empty() {
            "0".to_string()
        } else {
            format!("{}: {}", p.dropped.len(), p.dropped.iter().map(|d| format!("ep {} {}", d.episode, d.why)).collect::<Vec<_>>().join("; "))
        };
        let step = |s: Option<usize>| s.map(|x| x.to_string()).unwrap_or_else(|| "-".into());
        let _ = writeln!(
            md,
            "| {}{} | {} | {} | {} | {} | {dropped} | {:.3} | {:.1} | {:.1} | {} | {} | {} | {:.0} s | {:.0} s |",
            r.seed,
            if marks.old.0.contains_key(&r.name) { " †" } else { "" },
            p.label,
            p.share,
            p.per_episode.join(" "),
            match p.pass {
                Some(true) => "yes",
                Some(false) => "no",
                None => "-",
            },
            p.final_pot_height_m,
            p.final_tilt_deg,
            p.max_tilt_deg,
            returns_cells(&p.returns),
            p.max_j2_travel.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", "),
            p.lift_start_step.iter().map(|&x| step(x)).collect::<Vec<_>>().join(", "),
            r.train_wall_s,
            r.eval_wall_s
        );
    }
    md.push('\n');
    let differ: Vec<String> = rs.iter().filter_map(|r| marks.old.0.get(&r.name).map(|d| format!("seed {} ({})", r.seed, d.reasons().join("; ")))).collect();
    if !differ.is_empty() {
        let _ = writeln!(
            md,
            "**Outdated** (marked † above): made by other numerics (another numerics fingerprint than this code's, or none) or \
             with other settings than the cell has now, recorded -> now; `qvec reproduce` runs them again: {}.\n",
            differ.join(", ")
        );
    }
    super::changes::write_cell_changes(md, &marks.changes, rs);
}

/// The training returns over the cell's seeds whose run folders are here.
fn write_returns_plot(md: &mut String, l: &Layout, spec: &CellSpec, rs: &[&RunResult]) {
    let (cell, arms) = (&spec.cell.to_string(), spec.cell.arms());
    // The runs whose folders are on this machine: a cell run in parts on several machines (or
    // sessions) is plotted from what is here, and the title names those seeds.
    let here: Vec<&RunResult> = rs.iter().copied().filter(|r| l.run_dir(&r.name).join("returns.csv").exists()).collect();
    let runs: Vec<PathBuf> = here.iter().map(|r| l.run_dir(&r.name)).collect();
    let seeds_here = here.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ");
    let png = l.out.join("results").join(format!("{}-{cell}-e{}.png", l.tag, l.episodes));
    let smooth = if l.episodes < 10 { 1 } else { 10 };
    let plotted = if runs.is_empty() && png.exists() {
        // A page rebuilt where the runs' folders are not (a fresh clone): the plot that was
        // drawn from them stays.
        Ok(vec![png.clone()])
    } else if runs.is_empty() {
        Err(anyhow!("no runs/ folders of these runs on this machine"))
    } else {
        let args = crate::plot::PlotArgs {
            inputs: runs.iter().map(|d| d.join("returns.csv")).collect(),
            out: png.clone(),
            title: Some(format!("{cell}: training returns, {} seed(s) ({seeds_here}), mean and band", runs.len())),
            smooth,
            size: "900,520".into(),
        };
        crate::plot::plot(&args)
    };
    match plotted {
        Ok(_) => {
            let _ = writeln!(md, "![training returns {cell}]({})\n", png.strip_prefix(&l.out).unwrap_or(&png).display());
            let colours = if arms == 2 { "left arm orange, right arm green" } else { "agent (arm) 0 orange, 1 green, 2 red" };
            let _ = writeln!(md, "Training returns per episode over the seeds (moving average of {smooth}): {colours}, total blue.\n");
        }
        Err(e) => {
            let _ = writeln!(md, "Plot not drawn: {e:#}\n");
        }
    }
}

/// What the behaviour looks like: one evaluation episode of the first seed that passed
/// (else the first), drawn from its bag, and the course of all its evaluation episodes.
fn write_episode_figures(md: &mut String, l: &Layout, spec: &CellSpec, rs: &[&RunResult]) {
    let cell = &spec.cell.to_string();
    if let Some(r) = rs.iter().find(|r| r.report.pass == Some(true)).or(rs.first()) {
        match episode_figures(l, cell, r) {
            Ok(f) => {
                let rel = |p: &Path| p.strip_prefix(&l.out).unwrap_or(p).display().to_string();
                let _ = writeln!(
                    md,
                    "Seed {}, evaluation episode {} (`{}`, class {}): first and last frame from the close camera on the pot and the grippers ([animation]({}), [key frames]({}), [wide view, last frame]({}), [{} view, last frame]({})), and the course of its {} evaluation episodes.\n",
                    r.seed,
                    f.episode,
                    r.source,
                    r.report.per_episode.first().map(String::as_str).unwrap_or("?"),
                    rel(&f.animation),
                    rel(&f.sheet),
                    rel(&f.wide_last),
                    f.view,
                    rel(&f.side_last),
                    f.episodes
                );
                let _ = writeln!(md, "![first and last frame {cell}]({})\n", rel(&f.frames));
                let _ = writeln!(md, "![evaluation episodes {cell}: pot height, tilt, joint-2 travel]({})\n", rel(&f.course));
            }
            Err(e) => {
                let _ = writeln!(md, "Frames not drawn: {e:#}\n");
            }
        }
    }
}

/// The agents' hyper-parameters (the first run's) and the scene.
pub(crate) fn write_settings(md: &mut String, l: &Layout, a: &ReproduceArgs, first: &RunResult) -> Result<()> {
    let _ = writeln!(md, "## Hyper-parameters\n");
    let _ = writeln!(
        md,
        "Agents (the effective `qvec_core::Config` of the runs, from the first run's manifest, or its config.toml for runs made before the manifest; `seed` and `method` (the operator, or the independent learner) are per run){}:\n",
        if a.sets.is_empty() { String::new() } else { format!("; overrides: `{}`", a.sets.join(" ")) }
    );
    let config = crate::manifest::RunManifest::read(&l.run_dir(&first.name).join(crate::manifest::FILE))
        .or_else(|_| {
            let bag = qvec_bag::Bag::open(&l.source(first))?;
            crate::manifest::RunManifest::of_bag(&bag)?.ok_or_else(|| anyhow!("no manifest"))
        })
        .map(|m| m.config)
        // Runs made before the manifest existed keep the agents' config.toml.
        .or_else(|_| {
            let text = std::fs::read_to_string(l.run_dir(&first.name).join("config.toml"))?;
            qvec_core::Config::from_toml_str(&text).map_err(|e| anyhow!("{e}"))
        })
        .ok();
    md.push_str("```toml\n");
    match &config {
        Some(c) => {
            for line in c.to_toml_string().lines().filter(|l| !l.starts_with("seed =") && !l.starts_with("method =")) {
                let _ = writeln!(md, "{line}");
            }
        }
        None => md.push_str("# (neither the run folder nor the evaluation bag of the first run is on this machine)\n"),
    }
    md.push_str("```\n\n");
    let _ = writeln!(md, "Scene (`qvec scene-config --preset case1`; case2 differs only in `costs = [0.0, -5.0]`, table3 (the Table III cells) is case2 with `weights.angle_sq = {}`, `weights.angle_sq_above = {}`; the torque limits are the MJCF motors' `ctrlrange`, 150 N m for joints 1-3 and 28 N m for the wrists):\n", qvec_scene::config::TABLE3_ANGLE_SQ, qvec_scene::config::TABLE3_ANGLE_SQ_ABOVE);
    let _ = writeln!(md, "```toml\n{}```\n", toml::to_string(&qvec_scene::Preset::Case1.scene())?);
    Ok(())
}

/// Where the invocations that ran the runs are kept beside the per-run results (appended, one per call
/// that ran or completed runs), so that a page rebuilt with --report-only still says how, where
/// and at which commit they were made. An older record is one object.
pub(crate) fn invocation_record(l: &Layout) -> PathBuf {
    l.out.join("results/invocation.json")
}

/// The recorded invocations, this one appended (and written) unless it only rebuilds the page.
pub(crate) fn record_invocation(l: &Layout, a: &ReproduceArgs, ran: &Ran, (started, commit): (Instant, &str), cmdline: &str, any_results: bool) -> Result<Vec<Invocation>> {
    let record = invocation_record(l);
    let mut invs: Vec<Invocation> = std::fs::read_to_string(&record)
        .ok()
        .and_then(|t| serde_json::from_str::<Vec<Invocation>>(&t).ok().or_else(|| serde_json::from_str::<Invocation>(&t).ok().map(|i| vec![i])))
        .unwrap_or_default();
    if !a.report_only && any_results {
        invs.push(Invocation::now(commit, ran, started.elapsed().as_secs_f64(), cmdline));
        std::fs::write(&record, serde_json::to_string_pretty(&invs)? + "\n").with_context(|| format!("cannot write {}", record.display()))?;
    }
    Ok(invs)
}

/// The runs' wall time, the invocations that made them and on which machine, and the commands.
pub(crate) fn write_machine(md: &mut String, l: &Layout, a: &ReproduceArgs, results: &[RunResult], invs: &[Invocation], cmdline: &str) {
    let wall: f64 = results.iter().map(|r| r.train_wall_s + r.eval_wall_s).sum();
    let _ = writeln!(md, "## Wall time and machine\n");
    let _ = writeln!(md, "- sum of the runs' train + eval wall times: {} ({} runs)", fmt_dur(wall), results.len());
    if invs.is_empty() {
        let _ = writeln!(md, "- the invocations that ran them left no record in `{}`", invocation_record(l).display());
    }
    for i in invs {
        let _ = writeln!(
            md,
            "- `{}`: {} {}, finished {}; machine: {}, load average at the end {}; git commit {}",
            i.command,
            fmt_dur(i.wall_s),
            if i.slurm_arrays.is_empty() { format!("with --jobs {}", i.jobs) } else { format!("as Slurm job array(s) {} (each run's host in its result's `slurm`; the machine below is the submitting one)", i.slurm_arrays.join(", ")) },
            i.finished_utc,
            i.machine,
            i.load,
            i.commit
        );
    }
    if a.report_only {
        let _ = writeln!(md, "- this page rebuilt from the per-run results by `{cmdline}` at commit {}", crate::manifest::Versions::current(&l.root).git_commit);
    }
    let commands: Vec<&str> = if invs.is_empty() { vec![cmdline] } else { invs.iter().map(|i| i.command.as_str()).collect() };
    let cmdline = commands.join("\n");
    let _ = writeln!(md, "\n## Command\n\n```sh\n{cmdline}\n```");
}

/// The page's title and what it is: how runs are named, trained, evaluated and classified.
pub(crate) fn write_intro(md: &mut String, l: &Layout, a: &ReproduceArgs) {
    let th = behaviour::Thresholds::default();
    let _ = writeln!(md, "# Reproduction of the paper's section IV\n");
    let _ = writeln!(
        md,
        "Generated by `qvec reproduce` (`launch_scripts/reproduce.sh`) on {} from the per-run results in `{}`; do not edit by hand. \
         Runs: `runs/{tag}-CELL-sSEED-e{e}`, evaluation bags `bags/{tag}-CELL-sSEED-e{e}-eval.mcap`. Training: {e} episodes per \
         run; evaluation: {} greedy episode(s) per run, each from its own reset noise; a run's behaviour is the most frequent class \
         of its episodes, shown with its share (\"4/5\"). Behaviour classes and thresholds: `qvec_scene::behaviour` (outcome-aware: \
         an arm lifted when its joint-2 travel reached {} rad *and* its handle rose {} cm; \"both\" needs the pot {} cm up at the \
         end, never tilted past {} deg, both grasps held; one then the other: the later arm's lift starts after the earlier one \
         reached {} % of its travel; an episode whose pot was thrown (> {} cm in one step), fell ({} cm below its rest height), \
         tipped past {} deg or slipped out of a grasp (its grasp test failing for more than one control step in a row, or at the \
         end: `qvec_scene::grasp`, as the physics audit counts it) is \"dropped\" and never passes; every threshold as \
         `qvec_scene::behaviour::Thresholds::default()` has it: {}). Success rule: `qvec_tools::experiment::CELLS` (`qvec expect`). Bar: 5 of 6 \
         seeds; the interval is the 95 % Wilson score interval of the success rate over the seeds run. The Table III cells (case 2 \
         costs on the `table3` scene preset, docs/reward-design.md section 5; bars 2 of 6 seeds \"left then right\" for Nash, 5 of 6 \
         \"left\" for Max). Baselines (not \
         the paper's operators, no expected behaviour; welfare: argmax of the summed \
         Q-values, exchanged like the operators; independent: each agent learns Q over its own actions and exchanges nothing). \
         Additional strategies (not the paper's; docs/strategies.md): the correlated-equilibrium operators `ce_utilitarian`, \
         `ce_egalitarian` and the mixed Nash operator `nash_mixed`, expected to lift the left arm on case 2 where both probes of \
         the one-step games say so and without an expectation on case 1, where they disagree.\n",
        crate::manifest::utc_now(),
        l.out.join("results/runs").strip_prefix(&l.root).unwrap_or(&l.out).display(),
        a.eval_episodes,
        th.lifted,
        th.handle_rise * 100.0,
        th.both_min_height * 100.0,
        th.both_max_tilt_deg,
        th.finished * 100.0,
        th.thrown_step * 100.0,
        th.fallen * 100.0,
        th.tipped_deg,
        toml::to_string(&th).map(|s| s.lines().map(|l| format!("`{l}`")).collect::<Vec<_>>().join(", ")).unwrap_or_default(),
        tag = l.tag,
        e = l.episodes
    );
}

pub(crate) fn write_report(l: &Layout, a: &ReproduceArgs, ran: Ran, (started, commit): (Instant, &str), cmdline: &str) -> Result<()> {
    let results = load_results(l)?;
    let fingerprint = crate::fingerprint::current()?;
    let marks = Marks { old: Outdated::of(l, a, &results, &fingerprint.digest), changes: super::changes::load(l)? };
    for w in super::changes::check(&marks.changes, &results) {
        eprintln!("qvec reproduce: {w}");
    }
    // The invocations are recorded before the page is written, so that the page names this one.
    let invocations = record_invocation(l, a, &ran, (started, commit), cmdline, !results.is_empty())?;
    let mut md = String::new();
    write_intro(&mut md, l, a);
    let _ = writeln!(
        md,
        "**{}**, marked † in the tables. This code's numerics fingerprint (`qvec fingerprint`) is `{}`: a result that records \
         another (made by code that computes other numbers) or none (made before fingerprints), or whose evaluation bag records \
         other settings than its cell has now, is outdated, and `qvec reproduce` of its cells runs it again.\n",
        marks.old.summary(results.len()),
        fingerprint.short()
    );
    let changed = results.iter().filter(|r| super::changes::of(&marks.changes, &r.name).is_some()).count();
    if changed > 0 {
        let _ = writeln!(
            md,
            "**{changed} runs changed class** when they were made again at these numerics: each cell's section says which, from what \
             and why (`{}`).\n",
            super::changes::FILE
        );
    }
    write_two_arms(&mut md, l, &results, &marks)?;
    write_three_arms(&mut md, l, &results, &marks)?;
    if let Some(first) = results.first() {
        write_settings(&mut md, l, a, first)?;
        write_machine(&mut md, l, a, &results, &invocations, cmdline);
    }
    let path = l.out.join("results.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))?;
    super::three_arms_page::update(l, &results, &marks)?;
    eprintln!("qvec reproduce: wrote {}; {}", path.display(), marks.old.summary(results.len()));
    Ok(())
}
