//! `qvec`: the launcher (train, eval, reproduce, report) and the scene's tools (probe, audit,
//! bench, classify, resim, agreement, expect, scene-config). The nodes it starts are separate programs
//! (agent, mock_sim, sim_bridge_node, recorder); `qvec` itself speaks no DDS.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use qvec_core::env::Environment;
use qvec_scene::{probe, PotLift, Preset, PresetScene, SceneChoice, SceneConfig, LIFT};

#[derive(Parser)]
#[command(name = "qvec", about = "qvec-arms: train, evaluate and reproduce runs of the node system; the MuJoCo scene's probe, physics audit, benchmark, behaviour classification and re-simulation")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train: start the sim (MuJoCo, or --mock GAME), one agent per agent and a recorder over
    /// DDS, supervise them, write runs/NAME/ (run.toml, CSVs, checkpoints, logs) and bags/NAME.mcap.
    Train(qvec_tools::run::TrainArgs),
    /// Greedy evaluation of a trained run from its checkpoints (runs/NAME/eval/); MuJoCo runs
    /// also get their behaviour class (runs/NAME/eval/behaviour.json).
    Eval(qvec_tools::run::EvalArgs),
    /// Reproduce the paper's section IV: every cell x seed trained, evaluated and classified,
    /// runs in parallel, resumable (a run made by other numerics, or with other settings than
    /// its cell has now, runs again); writes OUT/results.md with plots and OUT/results/runs/*.json.
    Reproduce(qvec_tools::reproduce::ReproduceArgs),
    /// One task of a `qvec reproduce --launcher slurm` job array: run $SLURM_ARRAY_TASK_ID of
    /// PLAN, exactly as a local slot runs it (the array's sbatch script calls this).
    #[command(hide = true)]
    SlurmTask(SlurmTaskArgs),
    /// A long recorded training run, watched: every node's resident memory each minute, the
    /// sim's step times, every message accounted for in the bag; writes OUT/soak-LABEL.json and
    /// OUT/soak.md (launch_scripts/soak.sh). Exit status 1 if a target fails.
    Soak(qvec_tools::soak::SoakArgs),
    /// Empirical 2x2 stage game of the four constant policies and the operators' picks.
    Probe(ProbeArgs),
    /// Control steps/s of the environment vs raw mj_step/s x substeps, single thread.
    Bench(BenchArgs),
    /// Render a recorded episode offscreen (headless: EGL, Mesa's software renderer without a
    /// GPU): the episode is re-simulated from the bag's joint actions and checked against the
    /// recording, then drawn from the MJCF cameras into OUT/epE-CAMERA.gif (animation),
    /// -sheet.png (key frames, left to right in time), -first.png, -last.png and, with --frames,
    /// OUT/frames/CAMERA-STEP.png
    Render(RenderArgs),
    /// Re-simulate a bag: feed its joint actions to the scene from each recorded reset and check
    /// every recorded state and reward (exit status 1 and the first divergence if one differs).
    Resim(ResimArgs),
    /// Operator agreement of a recorded MuJoCo evaluation: at every visited state, the true
    /// one-step game by simulation from that state, and whether the joint action taken was each
    /// operator's choice on it, whole and on which arms lift (qvec_tools::agreement). Prints one
    /// JSON line.
    Agreement(AgreementArgs),
    /// Classify the behaviour of an evaluation (qvec_scene::behaviour: no_arm, left, right, both,
    /// left_then_right, right_then_left, uneven, dropped; more arms: arm0, arm0+arm1,
    /// arm0_then_arm2, all, ...) from a bag's SimState diagnostics, or from a sim joint
    /// log re-simulated in the scene. Prints one JSON line: behaviour, mean final pot height and
    /// tilt, mean returns per arm, and with --expect CELL the expectation and pass.
    Classify(ClassifyArgs),
    /// Physics audit (qvec_scene::audit): every policy kind over many reset seeds; prints the
    /// figures per policy (largest pot move in one step, highest rise, largest tilt, grasps held,
    /// pot off the table) and writes them to --out as Markdown. Exit status 1 if a target fails.
    Audit(AuditArgs),
    /// The expected behaviour of a cell (the success rule), or with no cell every cell's, one
    /// per line: CELL<TAB>description<TAB>accepted codes.
    Expect(ExpectArgs),
    /// The numerics fingerprint of this build (qvec_tools::fingerprint): a hash of what the
    /// draws, operators, networks, Adam, replay buffer, step routine and MuJoCo scenes compute on
    /// fixed inputs, whole and per part, in the form of docs/results/fingerprint.txt. Every run
    /// records it; `qvec reproduce` runs again the results made by other numerics.
    Fingerprint(FingerprintArgs),
    /// How often a training schedule samples each deviation cell the operators read (one agent
    /// off the greedy joint action), replayed from the keyed exploration draws
    /// (qvec_core::exploration), for both exploration kinds and each arm count; prints Markdown.
    Exploration(ExplorationArgs),
    /// The effective scene configuration (TOML) for a cost preset or vector: the weights, gains
    /// and limits every run of that preset uses.
    SceneConfig(SceneConfigArgs),
    /// The MJCF of the pot lift for n arms (qvec_scene::mjcf: the arm attached n times around a
    /// round table, the pot with n handles, the grasp keyframe), to stdout or --out. The
    /// committed assets/three_arm_lift.xml and four_arm_lift.xml are its output.
    SceneMjcf(SceneMjcfArgs),
}

#[derive(clap::Args)]
struct SceneMjcfArgs {
    /// Arms (3..=6).
    #[arg(long)]
    arms: usize,
    /// Write here instead of stdout (e.g. assets/three_arm_lift.xml).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

/// Empirical lift/hold stage game (2^n cells: each arm's joint 2 lifts or holds) and the
/// operators' picks.
#[derive(clap::Args)]
struct ProbeArgs {
    /// Cost vector c = (c1, ..., cn), e.g. "-5,-5".
    #[arg(long, allow_hyphen_values = true)]
    costs: Option<String>,
    /// Scene preset (case1, case2, table3; three arms tri_case1, tri_case2, tri_asym); --costs
    /// overrides its costs. Default: case 1 of --arms.
    #[arg(long)]
    preset: Option<Preset>,
    /// Arms around the pot (without --preset: every arm's cost -5, then --costs).
    #[arg(long)]
    arms: Option<usize>,
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Play the game from the state after this many left-only lifting steps (the paper's
    /// Table III: which arm moves next once the left arm has lifted alone).
    #[arg(long, default_value_t = 0)]
    after_left: u64,
    /// Instead: the one-step game at the state a lead-in reaches (repeatable): `b10` = every
    /// arm lifts 10 steps, `l4` the left alone 4, `r4` the right alone (two arms), `101x4` the
    /// arms marked 1 lift 4 steps (one digit per arm), joined by commas.
    #[arg(long = "at", value_name = "LEAD_IN")]
    at: Vec<String>,
    /// TOML patch of the scene configuration (repeatable), e.g.
    /// `--scene 'weights = { height = 800.0 }'`: the game under a reward being tuned.
    #[arg(long = "scene", value_name = "TOML")]
    scene: Vec<String>,
    /// Instead: play an episode on the true one-step game with this operator (repeatable):
    /// at each state the operator's pick on every joint action's simulated reward, as if
    /// the agents had learned the immediate game exactly; prints the joint-2 course and the
    /// behaviour class.
    #[arg(long = "rollout", value_name = "OPERATOR")]
    rollout: Vec<String>,
}

/// Control steps/s of the environment vs raw mj_step/s x substeps, single thread.
#[derive(clap::Args)]
struct BenchArgs {
    #[arg(long, default_value_t = 4)]
    episodes: u64,
}

/// Render a recorded episode offscreen (headless: EGL, Mesa's software renderer without a
/// GPU): the episode is re-simulated from the bag's joint actions and checked against the
/// recording, then drawn from the MJCF cameras into OUT/epE-CAMERA.gif (animation),
/// -sheet.png (key frames, left to right in time), -first.png, -last.png and, with --frames,
/// OUT/frames/CAMERA-STEP.png
#[derive(clap::Args)]
struct RenderArgs {
    /// A run's bag (evaluation or training), e.g. bags/NAME-eval.mcap.
    bag: std::path::PathBuf,
    /// Episode (default: the bag's first).
    #[arg(long)]
    episode: Option<u64>,
    /// Camera: front, close (the pot and the grippers), side; more arms also top (repeatable; default front).
    #[arg(long = "camera")]
    cameras: Vec<String>,
    #[arg(long, default_value_t = 480)]
    width: u32,
    #[arg(long, default_value_t = 360)]
    height: u32,
    /// Animation frames per second (the scene runs 4 control steps per second).
    #[arg(long, default_value_t = 8.0)]
    fps: f64,
    /// Draw every k-th control step (the last step is always drawn).
    #[arg(long, default_value_t = 1)]
    every: u64,
    /// Also write every frame as a PNG.
    #[arg(long)]
    frames: bool,
    /// Output folder (default: renders/BAG-STEM next to the bag's folder).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// No progress display.
    #[arg(long)]
    quiet: bool,
}

/// Re-simulate a bag: feed its joint actions to the scene from each recorded reset and check
/// every recorded state and reward (exit status 1 and the first divergence if one differs).
#[derive(clap::Args)]
struct ResimArgs {
    bag: std::path::PathBuf,
    /// Scene preset (default: the bag's metadata, else case1).
    #[arg(long)]
    preset: Option<Preset>,
    /// Costs "c1,...,cn", one per arm (default: the bag's metadata).
    #[arg(long, allow_hyphen_values = true)]
    costs: Option<String>,
    /// Env seed (default: the bag's metadata).
    #[arg(long)]
    seed: Option<u64>,
    /// Absolute tolerance per state component.
    #[arg(long, default_value_t = qvec_tools::resim::DEFAULT_STATE_TOL)]
    state_tol: f64,
    /// Absolute tolerance per reward.
    #[arg(long, default_value_t = qvec_tools::resim::DEFAULT_REWARD_TOL)]
    reward_tol: f64,
    /// Only these episodes (repeatable).
    #[arg(long = "episode")]
    episodes: Vec<u64>,
    /// Re-simulate a damaged bag up to its damage.
    #[arg(long)]
    lenient: bool,
}

/// Operator agreement of a recorded MuJoCo evaluation: at every visited state, the true
/// one-step game by simulation from that state, and whether the joint action taken was each
/// operator's choice on it, whole and on which arms lift (qvec_tools::agreement). Prints one
/// JSON line.
#[derive(clap::Args)]
struct AgreementArgs {
    bag: std::path::PathBuf,
    /// Also print every visited state (JSON lines before the summary): the joint action taken,
    /// each operator's choices and the true one-step game.
    #[arg(long)]
    states: bool,
}

/// Classify the behaviour of an evaluation (qvec_scene::behaviour: no_arm, left, right, both,
/// left_then_right, right_then_left, uneven, dropped) from a bag's SimState diagnostics, or from a sim joint
/// log re-simulated in the scene. Prints one JSON line: behaviour, mean final pot height and
/// tilt, mean returns per arm, and with --expect CELL the expectation and pass.
#[derive(clap::Args)]
struct ClassifyArgs {
    /// Evaluation bag (.mcap).
    bag: Option<std::path::PathBuf>,
    /// Sim joint log (runs/NAME/eval/joints.csv) instead of a bag; re-simulated with --costs
    /// and --seed (default: the run's settings.env next to it, else case1 and 0).
    #[arg(long, conflicts_with = "bag")]
    joint_log: Option<std::path::PathBuf>,
    /// Scene preset, for --joint-log (default: the run's settings.env, else case1).
    #[arg(long)]
    preset: Option<Preset>,
    /// Costs "c1,...,cn" (one per arm) over the preset's, for --joint-log.
    #[arg(long, allow_hyphen_values = true)]
    costs: Option<String>,
    /// Env seed, for --joint-log.
    #[arg(long)]
    seed: Option<u64>,
    /// Cell of the reproduction's plan (case1-max, ..., tri_asym-maximin): add its expected
    /// behaviour and pass.
    #[arg(long)]
    expect: Option<qvec_tools::experiment::Cell>,
    /// Override a classification threshold (repeatable), e.g. `--threshold both_min_height=0.06`;
    /// the names and defaults are qvec_scene::behaviour::Thresholds (printed in the JSON).
    #[arg(long = "threshold", value_name = "NAME=VALUE")]
    thresholds: Vec<String>,
}

/// Physics audit (qvec_scene::audit): every policy kind over many reset seeds; prints the
/// figures per policy (largest pot move in one step, highest rise, largest tilt, grasps held,
/// pot off the table) and writes them to --out as Markdown. Exit status 1 if a target fails.
#[derive(clap::Args)]
struct AuditArgs {
    /// Scene presets to audit (repeatable; default: the presets for --arms, or for an arm count
    /// without presets its case-1 scene).
    #[arg(long = "preset")]
    presets: Vec<Preset>,
    /// Arms around the pot (2: the paper's scene; 3..=6: the generated scenes, qvec_scene::mjcf).
    #[arg(long, default_value_t = 2)]
    arms: usize,
    /// Reset seeds per policy.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
    /// TOML patch of the scene configuration (repeatable), as for probe.
    #[arg(long = "scene", value_name = "TOML")]
    scene: Vec<String>,
    /// Write the report here (Markdown), e.g. docs/physics.md.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Write the figures here as JSON.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Audit only these policies (repeatable; names as in the report's first column, e.g.
    /// "arm2 lifts"): to study one failure over many seeds. Not with --out, whose document is
    /// the whole audit.
    #[arg(long = "policy", value_name = "NAME")]
    policies: Vec<String>,
}

/// The numerics fingerprint of this build, in the form of docs/results/fingerprint.txt.
#[derive(clap::Args)]
struct FingerprintArgs {
    /// Also write it, with the file's explanation, to docs/results/fingerprint.txt: the
    /// fingerprint of the code that made the committed results (after rerunning them).
    #[arg(long)]
    write_golden: bool,
}

/// The expected behaviour of a cell (the success rule), or with no cell every cell's, one
/// per line: CELL<TAB>description<TAB>accepted codes.
#[derive(clap::Args)]
struct ExpectArgs {
    cell: Option<qvec_tools::experiment::Cell>,
}

/// Deviation samples of a training schedule (qvec_core::exploration).
#[derive(clap::Args)]
struct ExplorationArgs {
    /// Hyper-parameters (TOML; default nodes/config/arms.toml, the MuJoCo runs').
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Override one hyper-parameter (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Arm counts (agents of 4 actions each), comma-separated.
    #[arg(long, default_value = "2,3,4")]
    arms: String,
    /// Training episodes (the reproduction's: 150).
    #[arg(long, default_value_t = 150)]
    episodes: u64,
    /// Steps per episode (the MuJoCo scene's: 100).
    #[arg(long, default_value_t = 100)]
    horizon: u64,
    /// Seeds 0..N; the table gives the fewest samples of any cell over them and the mean.
    #[arg(long, default_value_t = 6)]
    seeds: u64,
}

/// The effective scene configuration (TOML) for a cost preset or vector: the weights, gains
/// and limits every run of that preset uses.
#[derive(clap::Args)]
struct SceneConfigArgs {
    #[arg(long, default_value = "case1")]
    preset: Preset,
    /// Costs "c1,...,cn" over the preset's.
    #[arg(long, allow_hyphen_values = true)]
    costs: Option<String>,
}

/// Costs and seed of the run a joint log belongs to (runs/NAME/settings.env, written by train.sh).
fn run_settings(joint_log: &std::path::Path) -> (Option<String>, Option<u64>) {
    for dir in joint_log.ancestors().skip(1).take(2) {
        if let Ok(text) = std::fs::read_to_string(dir.join("settings.env")) {
            let get = |k: &str| {
                text.lines()
                    .find_map(|l| l.strip_prefix(&format!("{k}=")))
                    .map(|v| v.trim_matches(|c| c == '\'' || c == '"').replace('\\', ""))
                    .filter(|v| !v.is_empty() && v != "''")
            };
            return (get("costs"), get("seed").and_then(|s| s.parse().ok()));
        }
    }
    (None, None)
}

fn main() -> std::process::ExitCode {
    // Errors are for people: one line with its causes, no backtrace; status 2 for bad input.
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    let root = qvec_tools::launch::repo_root()?;
    match cli.cmd {
        Cmd::Train(a) => train(a, &root, &stop),
        Cmd::Reproduce(a) => reproduce(a, &root, &stop),
        Cmd::SlurmTask(a) => {
            let code = qvec_tools::reproduce::slurm::task(&a.plan, a.index, &root, &stop)?;
            std::process::exit(code)
        }
        Cmd::Eval(a) => eval(a, &root, &stop),
        Cmd::Soak(a) => soak(a, &root, &stop),
        Cmd::Classify(a) => classify(a),
        Cmd::Audit(a) => audit(a),
        Cmd::Expect(a) => expect(a),
        Cmd::Fingerprint(a) => fingerprint(a, &root),
        Cmd::Exploration(a) => exploration(a),
        Cmd::SceneConfig(a) => scene_config(a),
        Cmd::SceneMjcf(SceneMjcfArgs { arms, out }) => {
            let xml = qvec_scene::mjcf::scene(arms)?;
            match out {
                Some(p) => std::fs::write(&p, xml).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display())),
                None => Ok(print!("{xml}")),
            }
        }
        Cmd::Render(a) => render(a),
        Cmd::Agreement(a) => agreement(a),
        Cmd::Resim(a) => resim(a),
        Cmd::Probe(a) => probe(a),
        Cmd::Bench(a) => bench(a),
    }
}

#[derive(clap::Args)]
struct SlurmTaskArgs {
    /// The array's plan (runs/slurm/TAG-...-Narms.plan.json).
    plan: std::path::PathBuf,
    /// The run of the plan (default $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    index: Option<usize>,
}

fn train(a: qvec_tools::run::TrainArgs, root: &std::path::Path, stop: &std::sync::atomic::AtomicBool) -> Result<()> {
    use qvec_tools::run::Ended;
    let (plan, ended) = qvec_tools::run::train(&a, root, stop)?;
    let dir = plan.paths.dir.display();
    match ended {
        Ended::Finished => eprintln!("qvec train: done: {dir} (returns.csv, agent*.csv, checkpoints/{})", plan.paths.bag.as_ref().map(|b| format!(", {}", b.display())).unwrap_or_default()),
        Ended::Stopped => {
            eprintln!("qvec train: stopped; continue with the same options and --resume (runs/{}, checkpoints every {} episodes)", plan.manifest.name, a.checkpoint_every);
            std::process::exit(130);
        }
        Ended::Failed(why) => {
            eprintln!("qvec train: run {} failed: {why}\nqvec train: see {}/logs/\n{}", plan.manifest.name, dir, plan.paths.log_tails(8));
            std::process::exit(1);
        }
    }
    Ok(())
}

fn reproduce(a: qvec_tools::reproduce::ReproduceArgs, root: &std::path::Path, stop: &std::sync::atomic::AtomicBool) -> Result<()> {
    let cmdline = format!(
        "launch_scripts/reproduce.sh{}",
        std::env::args().skip(2).map(|x| format!(" {}", if x.contains(' ') { format!("'{x}'") } else { x })).collect::<String>()
    );
    let failed = qvec_tools::reproduce::reproduce(&a, root, stop, &cmdline)?;
    if stop.load(std::sync::atomic::Ordering::Relaxed) {
        std::process::exit(130);
    }
    if failed > 0 {
        std::process::exit(1);
    }
    Ok(())
}

fn soak(a: qvec_tools::soak::SoakArgs, root: &std::path::Path, stop: &std::sync::atomic::AtomicBool) -> Result<()> {
    let cmdline = format!("qvec{}", std::env::args().skip(1).map(|x| format!(" {x}")).collect::<String>());
    let r = qvec_tools::soak::soak(&a, root, stop, &cmdline)?;
    let v = r.violations();
    for line in &v {
        eprintln!("qvec soak {}: FAIL: {line}", r.label);
    }
    if v.is_empty() {
        eprintln!("qvec soak {}: all targets met", r.label);
    } else {
        std::process::exit(1);
    }
    Ok(())
}

fn eval(a: qvec_tools::run::EvalArgs, root: &std::path::Path, stop: &std::sync::atomic::AtomicBool) -> Result<()> {
    use qvec_tools::run::Ended;
    let (m, paths, ended) = qvec_tools::run::eval(&a, root, stop)?;
    match ended {
        Ended::Finished => {}
        Ended::Stopped => std::process::exit(130),
        Ended::Failed(why) => {
            eprintln!("qvec eval: evaluation of {} failed: {why}\nqvec eval: see {}/logs/\n{}", a.name, paths.dir.display(), paths.log_tails(8));
            std::process::exit(1);
        }
    }
    println!("{}", qvec_tools::run::eval_summary(&m, &paths)?);
    Ok(())
}

fn classify(ClassifyArgs { bag, joint_log, preset, costs, seed, expect, thresholds }: ClassifyArgs) -> Result<()> {
    use qvec_scene::behaviour;
    let th = behaviour::Thresholds::default().with_overrides(&thresholds)?;
    let (source, episodes) = match (bag, joint_log) {
        (Some(b), _) => {
            let bag = qvec_bag::Bag::open(&b)?;
            (b, qvec_tools::episodes_from_bag(&bag)?)
        }
        (None, Some(log)) => {
            // The options, or else what the run recorded (settings.env); without either, build()
            // gives case 1's scene.
            let (run_costs, run_seed) = run_settings(&log);
            let choice = match (preset, costs) {
                (None, None) => SceneChoice::of_record(None, run_costs.as_deref())?,
                (preset, costs) => SceneChoice { preset, costs, ..Default::default() },
            };
            let seed = seed.or(run_seed).unwrap_or(0);
            (log.clone(), behaviour::episodes_from_joint_log(&log, choice.build()?, seed)?)
        }
        (None, None) => anyhow::bail!("classify: give a BAG or --joint-log CSV"),
    };
    let name = expect.map(|c| c.to_string()).unwrap_or_default();
    let mut v = serde_json::to_value(behaviour::report(&episodes, &th, expect.map(|c| c.spec().expectation(&name)))?)?;
    v["source"] = source.display().to_string().into();
    println!("{v}");
    Ok(())
}

fn audit(AuditArgs { presets, arms, seeds, threads, scene, out, json, policies: only }: AuditArgs) -> Result<()> {
    qvec_scene::mjcf::scene_file(arms)?;
    let mut configs = Vec::new();
    for p in &presets {
        configs.push((p.to_string(), p.scene()));
    }
    if presets.is_empty() {
        for p in Preset::ALL.into_iter().filter(|p| p.arms() == arms) {
            configs.push((p.to_string(), p.scene()));
        }
        if configs.is_empty() {
            configs.push((format!("{arms} arms, c = -5 each"), SceneConfig::for_arms(arms)));
        }
    }
    if let Some((p, cfg)) = configs.iter().find(|(_, c)| c.arms != arms) {
        anyhow::bail!("--preset {p} is a scene of {} arms; --arms is {arms}", cfg.arms);
    }
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let mut policies = qvec_scene::audit::Policy::all(arms);
    if !only.is_empty() {
        anyhow::ensure!(out.is_none(), "--policy with --out: the document is the whole audit; write a partial one with --json");
        let names: Vec<String> = policies.iter().map(|p| p.name()).collect();
        if let Some(bad) = only.iter().find(|n| !names.contains(n)) {
            anyhow::bail!("--policy {bad:?}: no such policy for {arms} arms; expected one of {names:?}");
        }
        policies.retain(|p| only.contains(&p.name()));
    }
    let mut md = String::new();
    let mut all_json = Vec::new();
    let mut failed = Vec::new();
    // The build's checkout, taken before hours of simulation so that a commit made meanwhile is
    // not credited with the figures.
    let commit = qvec_tools::manifest::Versions::current(&qvec_tools::launch::repo_root()?).git_commit;
    // The policies are fixed, so presets that differ only in the reward (costs, weights) have
    // the same physics: each distinct physics is simulated once.
    let mut simulated: Vec<(String, SceneConfig)> = Vec::new();
    for (preset, cfg) in &configs {
        let cfg = cfg.patched(&scene)?;
        let physics = SceneConfig { costs: Vec::new(), weights: Default::default(), ..cfg.clone() };
        if let Some((first, _)) = simulated.iter().find(|(_, p)| *p == physics) {
            let costs = cfg.costs.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", ");
            let line = format!("Costs c = ({costs}); the rest of the scene is {first}'s, and the costs enter only the reward, not the physics under fixed policies: {first}'s figures are this preset's (not simulated again).\n\n");
            println!("## {preset}\n\n{line}");
            md.push_str(&format!("## {preset}\n\n{line}"));
            continue;
        }
        simulated.push((preset.clone(), physics));
        let step = (seeds * policies.len() as u64 / 20).max(1);
        let progress = |done: u64, total: u64| {
            if done % step == 0 || done == total {
                eprintln!("audit {preset}: {done}/{total} episodes");
            }
        };
        let r = qvec_scene::audit::audit(&cfg, seeds, &policies, threads, &progress)?;
        let table = r.markdown();
        println!("## {preset}\n\n{table}");
        let v = r.violations();
        for line in &v {
            println!("FAIL {preset}: {line}");
        }
        if v.is_empty() {
            println!("all targets met ({preset})\n");
        }
        md.push_str(&format!("## {preset}\n\n{table}\n"));
        md.push_str(&if v.is_empty() { "All targets met.\n\n".to_string() } else { v.iter().map(|l| format!("- FAIL: {l}\n")).collect::<String>() + "\n" });
        let mut j = r.json();
        j["preset"] = preset.clone().into();
        all_json.push(j);
        failed.extend(v);
    }
    if let Some(path) = out {
        let section = qvec_scene::audit::document(&md, arms, seeds, &scene, &commit, &qvec_tools::manifest::load_average());
        let existing = std::fs::read_to_string(&path).ok();
        std::fs::write(&path, qvec_scene::audit::merge_document(existing.as_deref(), arms, &section))?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&all_json)? + "\n")?;
        eprintln!("wrote {}", path.display());
    }
    if !failed.is_empty() {
        std::process::exit(1);
    }
    Ok(())
}

fn exploration(a: ExplorationArgs) -> Result<()> {
    use qvec_core::exploration::deviation_samples;
    let path = match &a.config {
        Some(p) => p.clone(),
        None => qvec_tools::launch::repo_root()?.join("nodes/config/arms.toml"),
    };
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut base = qvec_core::Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for s in &a.sets {
        base.set_pair(s)?;
    }
    anyhow::ensure!(a.seeds >= 1 && a.episodes >= 1 && a.horizon >= 1, "--seeds, --episodes and --horizon must be at least 1");
    let arms: Vec<usize> = a
        .arms
        .split(',')
        .map(|x| x.trim().parse::<usize>().ok().filter(|n| (1..=8).contains(n)).ok_or_else(|| anyhow::anyhow!("--arms {x:?}: expected arm counts 1 to 8, comma-separated")))
        .collect::<Result<_>>()?;
    println!(
        "Deviation samples of {} training episodes of {} steps ({}; epsilon {} to {} over {} steps), seeds 0-{}: steps whose joint action \
         differs from the greedy one in exactly one agent's component, per (agent, action) deviation cell.\n",
        a.episodes, a.horizon, path.display(), base.epsilon_start, base.epsilon_end, base.epsilon_decay_steps, a.seeds - 1
    );
    println!("| arms | joint actions | exploration | unilateral steps (share) | two or more off (share) | samples per deviation cell: fewest, mean |");
    println!("|---|---|---|---|---|---|");
    for n in arms {
        let space = qvec_core::JointSpace::new(&vec![qvec_scene::ARM_ACTIONS.len(); n])?;
        for exploration in [qvec_core::Exploration::Joint, qvec_core::Exploration::PerAgent] {
            let (mut uni, mut multi, mut steps, mut fewest, mut mean) = (0u64, 0u64, 0u64, u64::MAX, 0.0);
            for seed in 0..a.seeds {
                let cfg = qvec_core::Config { seed, exploration, ..base.clone() };
                let d = deviation_samples(&cfg, &space, a.episodes, a.horizon, 0);
                let (lo, m) = d.cell_min_mean();
                uni += d.unilateral_steps;
                multi += d.multilateral_steps;
                steps += d.steps;
                fewest = fewest.min(lo);
                mean += m / a.seeds as f64;
            }
            let name = serde_json::to_value(exploration)?.as_str().unwrap_or("?").to_string();
            println!(
                "| {n} | {} | {name} | {:.0} ({:.1} %) | {:.0} ({:.1} %) | {fewest}, {mean:.0} |",
                space.len(),
                uni as f64 / a.seeds as f64,
                100.0 * uni as f64 / steps as f64,
                multi as f64 / a.seeds as f64,
                100.0 * multi as f64 / steps as f64
            );
        }
    }
    Ok(())
}

fn fingerprint(a: FingerprintArgs, root: &std::path::Path) -> Result<()> {
    let t = Instant::now();
    let fp = qvec_tools::fingerprint::compute(root)?;
    eprintln!("qvec fingerprint: computed in {:.2} s (load average {})", t.elapsed().as_secs_f64(), qvec_tools::manifest::load_average());
    print!("{}", fp.to_text());
    if a.write_golden {
        let path = root.join(qvec_tools::fingerprint::GOLDEN);
        std::fs::write(&path, qvec_tools::fingerprint::golden_text(&fp)).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("qvec fingerprint: wrote {}", path.display());
    }
    Ok(())
}

fn expect(ExpectArgs { cell }: ExpectArgs) -> Result<()> {
    let codes = |s: &qvec_tools::experiment::CellSpec| s.expected.map_or("-".into(), |e| e.iter().map(|b| b.code()).collect::<Vec<_>>().join(","));
    match cell {
        Some(c) => println!("{}", c.spec().description),
        None => {
            for s in qvec_tools::experiment::CELLS.iter() {
                println!("{}\t{}\t{}", s.cell, s.description, codes(s));
            }
        }
    }
    Ok(())
}

fn scene_config(SceneConfigArgs { preset, costs }: SceneConfigArgs) -> Result<()> {
    let cfg = SceneChoice { preset: Some(preset), costs, ..Default::default() }.build()?;
    print!("{}", toml::to_string(&cfg)?);
    Ok(())
}

fn render(RenderArgs { bag, episode, cameras, width, height, fps, every, frames, out, quiet }: RenderArgs) -> Result<()> {
    let cameras = if cameras.is_empty() { vec!["front".to_string()] } else { cameras };
    let stem = bag.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "bag".into());
    let out = out.unwrap_or_else(|| bag.parent().unwrap_or(std::path::Path::new(".")).join("renders").join(&stem));
    let o = qvec_tools::render::RenderOptions { episode, cameras, width, height, every, fps, out, png_frames: frames };
    let progress = qvec_tools::progress::Progress::new("render", "frames", 0, quiet);
    let done = qvec_tools::render::render_bag(&bag, &o, &progress)?;
    progress.finish();
    for r in done {
        println!(
            "{} episode {} ({} frames): {}, {}, {}, {}{}",
            r.camera,
            r.episode,
            r.steps.len(),
            r.animation.display(),
            r.sheet.display(),
            r.first.display(),
            r.last.display(),
            r.frames_dir.map(|d| format!(", {}/", d.display())).unwrap_or_default()
        );
    }
    Ok(())
}

fn agreement(AgreementArgs { bag, states }: AgreementArgs) -> Result<()> {
    let a = qvec_tools::agreement::agreement_with(&qvec_bag::Bag::open(&bag)?, &mut |c| {
        if states {
            // A closed pipe (`| head`) ends the listing, not the program.
            use std::io::Write as _;
            let _ = writeln!(std::io::stdout(), "{}", serde_json::to_string(&c).expect("serialises"));
        }
    })?;
    let rates: std::collections::BTreeMap<&str, f64> = a.matched.keys().map(|k| (k.as_str(), a.rate(k).unwrap_or(0.0))).collect();
    let lift_rates: std::collections::BTreeMap<&str, f64> = a.matched.keys().filter_map(|k| Some((k.as_str(), a.lift_rate(k)?))).collect();
    println!(
        "{}",
        serde_json::json!({ "bag": bag.display().to_string(), "states": a.states, "tie_tolerance": a.tie_tolerance, "matched": a.matched, "rate": rates, "lift_matched": a.lift_matched, "lift_rate": lift_rates, "nash_conv_learned": a.nash_conv_learned, "nash_conv_true": a.nash_conv_true })
    );
    Ok(())
}

fn resim(ResimArgs { bag, preset, costs, seed, state_tol, reward_tol, episodes, lenient }: ResimArgs) -> Result<()> {
    let b = if lenient { qvec_bag::Bag::open_lenient(&bag)? } else { qvec_bag::Bag::open(&bag)? };
    let (cfg, seed) = qvec_tools::resim::scene_of(&b, preset, costs.as_deref(), seed)?;
    let only = (!episodes.is_empty()).then_some(episodes.as_slice());
    let r = qvec_tools::resim::resim(&b, cfg, seed, state_tol, reward_tol, only)?;
    println!(
        "{}: {} episodes, {} steps re-simulated (seed {seed}); max |state diff| {:.3e} (tol {state_tol:.0e}), max |reward diff| {:.3e} (tol {reward_tol:.0e})",
        bag.display(),
        r.episodes,
        r.steps,
        r.max_state_diff,
        r.max_reward_diff
    );
    match r.divergence {
        None => println!("reproduced: every recorded state and reward within tolerance"),
        Some(d) => {
            println!("{d}");
            std::process::exit(1);
        }
    }
    Ok(())
}

fn probe(ProbeArgs { costs, preset, arms, seeds, after_left, at, scene, rollout }: ProbeArgs) -> Result<()> {
    let mut cfg = SceneChoice { base: None, preset, arms, costs }.build()?;
    if !scene.is_empty() {
        cfg = cfg.patched(&scene)?;
    }
    let t = Instant::now();
    if !rollout.is_empty() {
        let mut env = PotLift::new(cfg.clone(), 0)?;
        for op in &rollout {
            let o: qvec_core::Operator = op.parse().map_err(|e: String| anyhow::anyhow!("--rollout {op}: {e}"))?;
            let (joints, c) = probe::one_step_rollout(&mut env, o, 0)?;
            // Runs of equal joint actions, as (left, right) per-arm action indices x steps.
            let mut runs: Vec<(usize, usize)> = Vec::new();
            for &j in &joints {
                match runs.last_mut() {
                    Some((k, n)) if *k == j => *n += 1,
                    _ => runs.push((j, 1)),
                }
            }
            let space = qvec_core::JointSpace::new(&env.spec().action_sizes)?;
            let course: Vec<String> = runs
                .iter()
                .map(|(j, n)| {
                    let a = space.decode(*j);
                    format!("({})x{n}", a.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","))
                })
                .collect();
            println!(
                "{o}: {} (joint-2 travel {} rad; pot {:.3} m up at the end, tilt at most {:.1} deg); actions ({}) x steps: {}",
                c.behaviour,
                c.max_travel.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", "),
                c.final_height,
                c.max_tilt_deg,
                qvec_scene::arm_names(cfg.arms).join(", "),
                course.join(" ")
            );
        }
        println!("({:.1} s)", t.elapsed().as_secs_f64());
        return Ok(());
    }
    if !at.is_empty() {
        let leads = at.iter().map(|l| probe::lead_in(l, cfg.arms)).collect::<Result<Vec<_>, _>>()?;
        let mut env = PotLift::new(cfg.clone(), 0)?;
        let names = qvec_scene::arm_names(cfg.arms).join(", ");
        println!(
            "one-step games, c = ({}): reward ({names}) of one more step of each joint-2 action",
            cfg.costs.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", ")
        );
        for (name, lead) in at.iter().zip(&leads) {
            let (game, cells) = probe::step_game(&mut env, lead)?;
            print!("{}", probe::render_step(name, &game, &cells));
        }
        println!("({:.1} s)", t.elapsed().as_secs_f64());
        return Ok(());
    }
    let game = probe::stage_game_after(&cfg, seeds, after_left)?;
    if after_left > 0 {
        println!("from the state after {after_left} steps of arm 0 (the left arm) lifting alone (returns of the remaining steps)");
    }
    print!("{}", game.render());
    println!("({} seeds, {:.1} s)", seeds, t.elapsed().as_secs_f64());
    Ok(())
}

fn bench(BenchArgs { episodes }: BenchArgs) -> Result<()> {
    let cfg = SceneConfig::default();
    let substeps = cfg.substeps as u64;
    let horizon = cfg.horizon;
    let mut env = PotLift::new(cfg, 0)?;
    // Both arms lifting: the scene's busiest contact set. Resets (settle phase) are
    // timed apart. The raw baseline replays each episode's logged ctrl vectors through
    // bare mj_step from the same reset state, so both see the same trajectory.
    let (mut env_s, mut raw_s, mut reset_s) = (0.0, 0.0, 0.0);
    let progress = qvec_tools::progress::Progress::new("bench", "episodes", episodes, false);
    for ep in 0..episodes {
        progress.inc(1);
        let t = Instant::now();
        env.reset(ep)?;
        reset_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        for _ in 0..horizon {
            env.step(&[LIFT, LIFT])?;
        }
        env_s += t.elapsed().as_secs_f64();
        env.reset(ep)?;
        env.log_ctrl(true);
        for _ in 0..horizon {
            env.step(&[LIFT, LIFT])?;
        }
        let log = env.log_ctrl(false).expect("log was on");
        env.reset(ep)?;
        let t = Instant::now();
        env.replay_raw(&log);
        raw_s += t.elapsed().as_secs_f64();
    }
    progress.finish();
    let steps = episodes * horizon;
    let env_rate = steps as f64 / env_s;
    let raw_rate = (steps * substeps) as f64 / raw_s;
    println!("environment: {env_rate:.1} control steps/s ({steps} steps, {substeps} substeps each)");
    println!("raw mj_step: {raw_rate:.0} steps/s = {:.1} control steps/s", raw_rate / substeps as f64);
    println!("environment / raw: {:.3}", env_rate / (raw_rate / substeps as f64));
    println!("reset (settle phase): {:.1} ms each", 1e3 * reset_s / episodes as f64);
    Ok(())
}
