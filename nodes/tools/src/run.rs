//! `qvec train` and `qvec eval`: one run of the node system (sim, one agent per agent, and a
//! recorder), started from its [`RunManifest`] and supervised to the end.
//!
//! Bad input is refused before any node starts, with an error naming the value. A run folder
//! (runs/NAME) holds a run once it has played an episode; a folder left by a run that failed at
//! start-up does not block its name. `--resume` continues from the newest checkpoint every agent
//! has, and drops the CSV rows of the episodes played again.

pub use crate::launch::NodeDds;
use crate::launch::{node_args, NodeOptions, NodeProc, NodeSpec, Placement, RunPaths};
use crate::manifest::{utc_now, RunManifest, Sim, Versions};
use anyhow::{anyhow, bail, Context, Result};
use qvec_core::{Config, Environment};
use qvec_args::{ConfigArgs, DdsArgs, DdsSettings};
use qvec_msgs::discovery::DiscoveryRange;
use qvec_scene::SceneChoice;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The options of one training run (`qvec train --help`).
#[derive(Clone, Debug, clap::Args)]
pub struct TrainArgs {
    /// Matrix-game mock sim instead of MuJoCo: table1 | table2 | table3 | pd | pennies, or a game
    /// file (TOML, qvec_core::games).
    #[arg(long)]
    pub mock: Option<String>,
    /// MuJoCo: the scene preset, case1 (-5,-5) | case2 (0,-5) | table3; three arms tri_case1 |
    /// tri_case2 | tri_asym (default case1, or case 1's scene of --arms arms).
    #[arg(long)]
    pub preset: Option<qvec_scene::Preset>,
    /// Elevation costs "c1,c2,...", over the scene's or the game's (tables: override the
    /// preset's; MuJoCo: one per arm).
    #[arg(long, allow_hyphen_values = true)]
    pub costs: Option<String>,
    /// MuJoCo: arms around the pot, one agent each (default 2, or the --preset's; 3..=6: the
    /// generated scenes). Without --costs every arm's cost is -5.
    #[arg(long)]
    pub arms: Option<usize>,
    /// Steps per episode (mock; default the game's).
    #[arg(long)]
    pub horizon: Option<u64>,
    /// The hyper-parameters: --config (default nodes/config/mock.toml or nodes/config/arms.toml),
    /// then --set, --operator, --seed.
    #[command(flatten)]
    pub cfg: ConfigArgs,
    /// Episodes to train (default 300 mock, 1000 MuJoCo).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Number of agents (default: the game's; the arms have 2).
    #[arg(long)]
    pub agents: Option<usize>,
    /// Run folder runs/NAME (default GAME-OPERATOR-sSEED).
    #[arg(long)]
    pub name: Option<String>,
    #[command(flatten)]
    pub net: NetArgs,
    /// Checkpoint every N episodes.
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Continue runs/NAME from its newest checkpoint common to all agents.
    #[arg(long)]
    pub resume: bool,
    /// Do not record the run to bags/NAME.mcap.
    #[arg(long)]
    pub no_record: bool,
    /// What the recording keeps: default (all but the training Q-values, a tenth of the bytes
    /// on MuJoCo: everything replay, re-simulation, the plots and the timeline's acting path
    /// need), all, or minimal (states, episode control and node status).
    #[arg(long, default_value = "default", value_parser = |s: &str| s.parse::<qvec_bag::RecordProfile>())]
    pub record_profile: qvec_bag::RecordProfile,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
    /// MuJoCo runs: open MuJoCo's viewer on the sim's scene (where a display exists; the run
    /// is unchanged by it).
    #[arg(long)]
    pub viewer: bool,
    /// Which cores the nodes may use: shared (the kernel's choice) or sim-apart (the sim alone
    /// on the first core, the agents and the recorder on the others; one run at a time).
    #[arg(long, value_enum, default_value_t = Placement::Shared)]
    pub placement: Placement,
    /// Folder of run folders.
    #[arg(long, default_value = "runs", hide = true)]
    pub runs_dir: PathBuf,
    /// A test's fault for the last agent (`agent --fault`; never in a real run).
    #[arg(long, hide = true)]
    pub agent_fault: Option<qvec_args::Fault>,
    /// Folder of bags.
    #[arg(long, default_value = "bags", hide = true)]
    pub bags_dir: PathBuf,
}

/// DDS options a run's nodes share: the nodes' own ([`DdsArgs`]: domain, discovery, keystore,
/// enclave override), passed on to each, and the per-step peer timeout.
#[derive(Clone, Debug, clap::Args)]
pub struct NetArgs {
    #[command(flatten)]
    pub dds: DdsArgs,
    /// Per-step wait for a peer before a node stops with an error naming it, ms.
    #[arg(long, default_value_t = 10_000)]
    pub peer_timeout_ms: u64,
}

impl NetArgs {
    /// The domain id, discovery range (ROS 2's rules, the nodes' own resolution) and keystore
    /// the nodes will run with, checked before any starts.
    pub fn resolve(&self) -> Result<DdsSettings> {
        let s = self.dds.resolve()?;
        anyhow::ensure!(
            s.discovery.range != DiscoveryRange::Off,
            "discovery range OFF (from {}): the nodes would find no peer; use localhost or subnet",
            s.discovery.source
        );
        if let Some(k) = &s.keystore {
            let enclaves = k.dir.join("enclaves");
            anyhow::ensure!(
                enclaves.is_dir(),
                "keystore {} (from {}) has no enclaves/ folder; expected a keystore made by launch_scripts/keystore.sh",
                k.dir.display(),
                k.source
            );
        }
        Ok(s)
    }

    /// What the nodes are started with: the resolved settings written out (the keystore
    /// absolute, so that the nodes need not share the launcher's folder or environment).
    pub fn node_options(&self, s: &DdsSettings) -> Result<(u16, String, NodeDds)> {
        let keystore = s.keystore.as_ref().map(|k| std::path::absolute(&k.dir)).transpose()?;
        let enclave = s.keystore.as_ref().and_then(|k| k.enclave_override.clone());
        Ok((s.domain_id, s.discovery.range.cli_name().to_string(), NodeDds { keystore, enclave }))
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Ended {
    /// Every node exited 0 after the last episode.
    Finished,
    /// Stopped by a signal; `--resume` continues.
    Stopped,
    /// A node failed: its name and last error line.
    Failed(String),
}

/// A matrix game by preset name or file, with the launcher's cost and horizon overrides
/// (checked by building it as the mock sim will).
fn mock_sim(game: &str, costs: Option<&str>, horizon: Option<u64>) -> Result<(Sim, usize)> {
    let costs = costs.map(|c| qvec_core::env::parse_costs(c).map(|[a, b]| [a as f32, b as f32])).transpose()?;
    let (label, text) = if qvec_core::games::names_a_file(game) {
        let p = Path::new(game);
        let text = std::fs::read_to_string(p).map_err(|e| anyhow!("--mock {game}: cannot read the game file: {e}"))?;
        (p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "game".into()), Some(text))
    } else {
        (game.to_string(), None)
    };
    let g = qvec_core::games::build_game(game, text.as_deref(), costs, horizon).map_err(|e| anyhow!("--mock {game}: {e}"))?;
    let costs = if text.is_some() { None } else { costs };
    Ok((Sim::Mock { game: label, game_file: text, costs, horizon }, g.spec().n_agents()))
}

/// Rows of a CSV (header excluded); 0 if it does not exist.
pub fn csv_rows(p: &Path) -> usize {
    std::fs::read_to_string(p).map(|t| t.lines().skip(1).filter(|l| !l.trim().is_empty()).count()).unwrap_or(0)
}

/// Keep the header and the rows whose first column (the episode) is below `episode`.
fn truncate_csv(p: &Path, episode: u64) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(p) else { return Ok(()) };
    let mut out = String::new();
    for (i, l) in text.lines().enumerate() {
        let keep = i == 0 || l.split(',').next().and_then(|e| e.trim().parse::<u64>().ok()).is_some_and(|e| e < episode);
        if keep {
            out.push_str(l);
            out.push('\n');
        }
    }
    std::fs::write(p, out).with_context(|| format!("cannot rewrite {}", p.display()))
}

/// The newest episode whose checkpoint every agent has, and those checkpoints.
fn newest_common_checkpoint(dir: &Path, agents: usize) -> Option<(u64, Vec<PathBuf>)> {
    let mut episodes: Vec<u64> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            n.strip_prefix("agent0-ep")?.strip_suffix(".ckpt")?.parse().ok()
        })
        .collect();
    episodes.sort_unstable();
    episodes.into_iter().rev().find_map(|e| {
        let files: Vec<PathBuf> = (0..agents).map(|i| dir.join(format!("agent{i}-ep{e:06}.ckpt"))).collect();
        files.iter().all(|f| f.exists()).then_some((e, files))
    })
}

/// The checkpoints a resumed run starts from, loaded as each agent will load its own: a file
/// that is damaged, of another configuration or agent, or of another episode than its name says
/// is refused here, naming it, before any node starts.
fn check_checkpoints(sim: &Sim, config: &Config, episode: u64, files: &[PathBuf]) -> Result<()> {
    let spec = match sim {
        Sim::Mock { game, game_file, costs, horizon } => qvec_core::games::build_game(game, game_file.as_deref(), *costs, *horizon)?.spec().clone(),
        Sim::Mujoco { scene } => qvec_scene::PotLift::new(scene.clone(), config.seed)?.spec().clone(),
    };
    for (i, f) in files.iter().enumerate() {
        let agent = qvec_core::Agent::load_checkpoint(f, i, &spec, config).map_err(|e| anyhow!("{e}"))?;
        let held = agent.counters().episodes;
        anyhow::ensure!(held == episode, "checkpoint {} holds agent {i} after {held} episodes, not {episode} as its name says", f.display());
    }
    Ok(())
}

/// Check a run name: it becomes a folder and part of file names.
fn check_name(name: &str) -> Result<()> {
    anyhow::ensure!(
        !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)) && !name.starts_with('.'),
        "--name {name:?}: use letters, digits, '.', '_' and '-'"
    );
    Ok(())
}

/// What `qvec train` will do: the manifest and how to start the nodes. Everything is checked
/// here, before any file is written or node started.
pub struct TrainPlan {
    pub manifest: RunManifest,
    pub paths: RunPaths,
    pub opts: NodeOptions,
    /// Rows of the episodes before `start_episode` to keep in the CSVs (resume).
    pub resumed_from: Option<u64>,
}

/// What `qvec train` with these options plays and learns with: the sim, its number of agents,
/// the agents' hyper-parameters, and the default episode count.
pub fn sim_and_config(a: &TrainArgs, root: &Path) -> Result<(Sim, usize, Config, u64)> {
    let (sim, game_agents, default_config, default_episodes) = match &a.mock {
        Some(g) => {
            if let Some(p) = a.preset {
                bail!("--preset {p} is a MuJoCo scene; a matrix game is --mock {g} alone (its costs: --costs c1,c2)");
            }
            let (sim, n) = mock_sim(g, a.costs.as_deref(), a.horizon)?;
            (sim, n, "nodes/config/mock.toml", 300)
        }
        None => {
            anyhow::ensure!(a.horizon.is_none(), "--horizon applies to the mock sim; the MuJoCo scene's horizon is its configuration's");
            let scene = SceneChoice { base: None, preset: a.preset, arms: a.arms, costs: a.costs.clone() }.build()?;
            let n = scene.arms;
            (Sim::Mujoco { scene }, n, "nodes/config/arms.toml", 1000)
        }
    };
    let config = a.cfg.load_or(&root.join(default_config))?;
    Ok((sim, game_agents, config, default_episodes))
}

pub fn plan_train(a: &TrainArgs, root: &Path) -> Result<TrainPlan> {
    let (sim, game_agents, config, default_episodes) = sim_and_config(a, root)?;
    anyhow::ensure!(a.arms.is_none() || a.mock.is_none(), "--arms is for the MuJoCo scene; a matrix game's agents are --agents");
    if let Some(n) = a.agents {
        anyhow::ensure!(n >= 1, "--agents {n}: expected at least 1");
        anyhow::ensure!(n == game_agents, "--agents {n}: the {} has {game_agents} agents", sim.label());
    }
    let episodes = a.episodes.unwrap_or(default_episodes);
    anyhow::ensure!(episodes >= 1, "--episodes {episodes}: expected at least 1");
    anyhow::ensure!(a.checkpoint_every >= 1, "--checkpoint-every {}: expected at least 1", a.checkpoint_every);
    let name = a.name.clone().unwrap_or_else(|| format!("{}-{}-s{}", sim.label(), config.method, config.seed));
    check_name(&name)?;
    let dds = a.net.resolve()?;
    let (domain_id, discovery, node_dds) = a.net.node_options(&dds)?;
    let dir = if a.runs_dir.is_absolute() { a.runs_dir.join(&name) } else { root.join(&a.runs_dir).join(&name) };
    let bags = if a.bags_dir.is_absolute() { a.bags_dir.clone() } else { root.join(&a.bags_dir) };
    let played = csv_rows(&dir.join("returns.csv"));
    let mut start_episode = 0;
    let mut resume = Vec::new();
    if a.resume {
        let old = RunManifest::read(&dir.join(crate::manifest::FILE)).with_context(|| format!("--resume: {} holds no run to continue", dir.display()))?;
        anyhow::ensure!(
            old.config == config && old.sim == sim,
            "--resume {name}: the run was started with another configuration or sim; continue it with the same options (see {})",
            dir.join(crate::manifest::FILE).display()
        );
        let now = crate::fingerprint::current()?;
        anyhow::ensure!(
            old.fingerprint.as_deref() == Some(now.digest.as_str()),
            "--resume {name}: the run was started by a build of other numerics (fingerprint {}, this build's {}), so its episodes \
             from here on would not be the same run's; continue it with the build that started it, or start it afresh without --resume \
             after removing {}",
            old.fingerprint.as_deref().map_or("none", crate::fingerprint::short),
            now.short(),
            dir.display()
        );
        if let Some((e, files)) = newest_common_checkpoint(&dir.join("checkpoints"), game_agents) {
            check_checkpoints(&sim, &config, e, &files).with_context(|| format!("--resume {name}"))?;
            start_episode = e;
            resume = files;
        }
        anyhow::ensure!(start_episode < episodes, "--resume {name}: its checkpoints are at episode {start_episode}, not before --episodes {episodes}");
    } else if played > 0 {
        bail!("{} already holds a run ({played} episodes); use --resume to continue it or --name for a new one", dir.display());
    }
    let bag = (!a.no_record).then(|| bags.join(if start_episode > 0 { format!("{name}-from{start_episode}.mcap") } else { format!("{name}.mcap") }));
    let manifest = RunManifest {
        name: name.clone(),
        run_id: name.clone(),
        purpose: "train".into(),
        eval_of: None,
        checkpoint: None,
        agents: game_agents,
        episodes,
        start_episode,
        domain_id,
        discovery,
        namespace: qvec_msgs::DEFAULT_NAMESPACE.into(),
        record: bag.is_some(),
        record_profile: a.record_profile,
        created_at: utc_now(),
        fingerprint: Some(crate::fingerprint::current()?.digest.clone()),
        versions: Versions::current(root),
        config,
        sim,
    };
    Ok(TrainPlan {
        manifest,
        paths: RunPaths { dir, bag },
        opts: NodeOptions {
            peer_timeout_ms: a.net.peer_timeout_ms,
            checkpoint_every: a.checkpoint_every,
            resume,
            eval: false,
            dds: node_dds,
            viewer: a.viewer,
            agent_fault: a.agent_fault,
            placement: a.placement,
        },
        resumed_from: a.resume.then_some(start_episode),
    })
}

/// How long the launcher waits, after it sent SIGTERM, for a node to end before it kills it:
/// a node ends by itself within its own grace (`qvec_nodes::stop::GRACE`), so only one that
/// ignores signals altogether is killed, and the launcher has ended within 5 s of its own signal.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// Start a run's nodes and supervise them to the end: a node that fails stops the others, a
/// signal (`stop`) stops them all cleanly. A node still running [`STOP_GRACE`] after it was told
/// to stop is killed, and every node that had to be ended so is named on stderr. `progress` is
/// called about once a second with the node processes.
pub fn supervise(specs: &[NodeSpec], paths: &RunPaths, placement: Placement, stop: &AtomicBool, progress: &mut dyn FnMut(&[NodeProc])) -> Result<Ended> {
    let mut procs = Vec::new();
    for s in specs {
        procs.push(NodeProc::spawn(s, &paths.log(&s.name), &placement.spawn_options(&s.name)?)?);
    }
    let mut stopping: Option<Instant> = None;
    let mut failed: Option<String> = None;
    let mut last_progress = Instant::now();
    loop {
        let mut running = 0;
        for p in procs.iter_mut() {
            match p.try_status() {
                None => running += 1,
                Some(s) if !s.success() && stopping.is_none() && failed.is_none() => {
                    failed = Some(format!("{} exited with {s}: {}", p.name, p.error_line().unwrap_or_else(|| "no error line".into())));
                }
                Some(_) => {}
            }
        }
        if running == 0 {
            break;
        }
        match stopping {
            None if failed.is_some() || stop.load(Ordering::Relaxed) => {
                stopping = Some(Instant::now());
                for p in &procs {
                    p.signal(libc::SIGTERM);
                }
            }
            Some(since) if since.elapsed() >= STOP_GRACE => {
                for p in procs.iter_mut() {
                    if p.try_status().is_some() {
                        continue;
                    }
                    eprintln!("qvec: {} did not end within {:.0} s of SIGTERM; killed (its log: {})", p.name, STOP_GRACE.as_secs_f64(), p.log.display());
                    p.kill();
                }
                continue;
            }
            _ => {}
        }
        if last_progress.elapsed() >= Duration::from_secs(1) {
            progress(&procs);
            last_progress = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if stopping.is_some() {
        for p in procs.iter_mut() {
            if p.try_status().and_then(|s| s.code()) == Some(qvec_args::EXIT_STUCK) {
                eprintln!("qvec: {}: {}", p.name, p.error_line().unwrap_or_else(|| "ended by its watchdog, no error line".into()));
            }
        }
    }
    progress(&procs);
    if let Some(f) = failed {
        return Ok(Ended::Failed(f));
    }
    if stop.load(Ordering::Relaxed) {
        return Ok(Ended::Stopped);
    }
    // Every node exited 0; a node that printed an error line still failed its job.
    for p in &procs {
        if let Some(l) = p.error_line() {
            return Ok(Ended::Failed(format!("{}: {l}", p.name)));
        }
    }
    Ok(Ended::Finished)
}

/// Progress of a run from the sim's returns.csv: episodes played (bar, rate, ETA) and the last
/// episode's returns.
pub struct EpisodeProgress {
    csv: PathBuf,
    bar: crate::progress::Progress,
}

impl EpisodeProgress {
    pub fn new(label: &str, csv: PathBuf, first: u64, total: u64, quiet: bool) -> Self {
        let bar = crate::progress::Progress::new(label, "episodes", total, quiet);
        bar.set_origin(first);
        Self { csv, bar }
    }

    /// Reads the episodes played so far.
    pub fn show(&mut self) {
        // The returns by column name, as the plots read them (a line being written may not parse yet).
        let Ok(text) = std::fs::read_to_string(&self.csv) else { return };
        let Ok(r) = crate::plot::parse_csv(&text) else { return };
        let Some(&e) = r.episodes.last() else { return };
        let returns = r.agents.iter().filter_map(|a| a.last()).map(|v| format!("{v:.1}")).collect::<Vec<_>>().join(" ");
        self.bar.set_message(format!("returns {returns}"));
        self.bar.set_position(e + 1);
    }

    pub fn finish(&mut self) {
        self.show();
        self.bar.finish();
    }
}

/// Run `qvec train` to the end.
/// The per-episode CSVs of a run folder, which a resume cuts back to the checkpoint.
fn run_csvs(agents: usize) -> impl Iterator<Item = String> {
    ["returns.csv", "joints.csv", "reward_terms.csv"].into_iter().map(String::from).chain((0..agents).map(|i| format!("agent{i}.csv")))
}

pub fn train(a: &TrainArgs, root: &Path, stop: &AtomicBool) -> Result<(TrainPlan, Ended)> {
    let plan = plan_train(a, root)?;
    let dir = &plan.paths.dir;
    std::fs::create_dir_all(plan.paths.checkpoints()).with_context(|| format!("cannot create {}", dir.display()))?;
    if let Some(b) = &plan.paths.bag {
        std::fs::create_dir_all(b.parent().expect("bag folder"))?;
    }
    match plan.resumed_from {
        Some(e) => {
            eprintln!("qvec train: resuming {} from episode {e}", plan.manifest.name);
            for f in run_csvs(plan.manifest.agents) {
                truncate_csv(&dir.join(f), e)?;
            }
        }
        None => {
            // A folder left by a failed start: begin afresh.
            for f in run_csvs(plan.manifest.agents) {
                let _ = std::fs::remove_file(dir.join(f));
            }
            let _ = std::fs::remove_dir_all(dir.join(crate::launch::TENSORBOARD_DIR));
        }
    }
    if a.viewer && a.mock.is_some() {
        eprintln!("qvec train: --viewer shows the MuJoCo scene; a --mock run has none, going on without it");
    }
    let specs = node_args(&plan.manifest, &plan.paths, &plan.opts)?;
    let m = &plan.manifest;
    eprintln!(
        "qvec train: run {} on domain {} (discovery {}): {}; logs in {}",
        m.name,
        m.domain_id,
        m.discovery,
        specs.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(" "),
        dir.join("logs").display()
    );
    let mut progress = EpisodeProgress::new("train", dir.join("returns.csv"), m.start_episode, m.episodes, a.quiet);
    let ended = supervise(&specs, &plan.paths, plan.opts.placement, stop, &mut |_| progress.show())?;
    progress.finish();
    let played = csv_rows(&dir.join("returns.csv"));
    let want = m.episodes as usize;
    if ended == Ended::Finished && played < want {
        return Ok((plan, Ended::Failed(format!("the sim exited after {played} of {want} episodes"))));
    }
    Ok((plan, ended))
}

/// The options of `qvec eval`.
#[derive(Clone, Debug, clap::Args)]
pub struct EvalArgs {
    /// The training run (runs/NAME).
    #[arg(long)]
    pub name: String,
    /// last (the exit checkpoint) or an episode number (agent<i>-ep<N>).
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    /// Greedy episodes, each from its own reset noise.
    #[arg(long, default_value_t = 5)]
    pub episodes: u64,
    /// Record the evaluation to this bag (default bags/NAME-eval.mcap; --no-record: none).
    #[arg(long)]
    pub bag: Option<PathBuf>,
    #[arg(long)]
    pub no_record: bool,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub net: NetArgs,
    #[arg(long, default_value = "runs", hide = true)]
    pub runs_dir: PathBuf,
    #[arg(long, default_value = "bags", hide = true)]
    pub bags_dir: PathBuf,
}

/// Run `qvec eval`: the trained agents, greedy, on fresh episodes. Returns the evaluation's
/// folder, its bag and how it ended.
pub fn eval(a: &EvalArgs, root: &Path, stop: &AtomicBool) -> Result<(RunManifest, RunPaths, Ended)> {
    anyhow::ensure!(a.episodes >= 1, "--episodes {}: expected at least 1", a.episodes);
    let run_dir = if a.runs_dir.is_absolute() { a.runs_dir.join(&a.name) } else { root.join(&a.runs_dir).join(&a.name) };
    let trained = RunManifest::read(&run_dir.join(crate::manifest::FILE)).with_context(|| format!("--name {}: no trained run there (train with qvec train first)", a.name))?;
    let ckpts: Vec<PathBuf> = (0..trained.agents)
        .map(|i| {
            if a.checkpoint == "last" {
                run_dir.join("checkpoints").join(format!("agent{i}-last.ckpt"))
            } else {
                let e: u64 = a.checkpoint.parse().unwrap_or(u64::MAX);
                run_dir.join("checkpoints").join(format!("agent{i}-ep{e:06}.ckpt"))
            }
        })
        .collect();
    anyhow::ensure!(a.checkpoint == "last" || a.checkpoint.parse::<u64>().is_ok(), "--checkpoint {}: expected last or an episode number", a.checkpoint);
    for c in &ckpts {
        anyhow::ensure!(c.exists(), "checkpoint {} not found", c.display());
    }
    let dds = a.net.resolve()?;
    let (domain_id, discovery, node_dds) = a.net.node_options(&dds)?;
    let bags = if a.bags_dir.is_absolute() { a.bags_dir.clone() } else { root.join(&a.bags_dir) };
    let bag = if a.no_record { None } else { Some(a.bag.clone().unwrap_or_else(|| bags.join(format!("{}-eval.mcap", a.name)))) };
    let dir = run_dir.join("eval");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    if let Some(b) = &bag {
        if let Some(d) = b.parent() {
            std::fs::create_dir_all(d)?;
        }
    }
    let manifest = RunManifest {
        name: format!("{}-eval", a.name),
        run_id: format!("{}-eval", a.name),
        purpose: "eval".into(),
        eval_of: Some(a.name.clone()),
        checkpoint: Some(a.checkpoint.clone()),
        episodes: a.episodes,
        start_episode: 0,
        domain_id,
        discovery,
        record: bag.is_some(),
        created_at: utc_now(),
        // The numerics of the evaluation, which may be another build's than the training's.
        fingerprint: Some(crate::fingerprint::current()?.digest.clone()),
        versions: Versions::current(root),
        ..trained
    };
    let paths = RunPaths { dir, bag };
    let opts = NodeOptions {
        peer_timeout_ms: a.net.peer_timeout_ms,
        checkpoint_every: 1,
        resume: ckpts,
        eval: true,
        dds: node_dds,
        viewer: false,
        agent_fault: None,
        placement: Placement::Shared,
    };
    let specs = node_args(&manifest, &paths, &opts)?;
    let mut progress = EpisodeProgress::new("eval", paths.dir.join("returns.csv"), 0, a.episodes, a.quiet);
    let ended = supervise(&specs, &paths, opts.placement, stop, &mut |_| progress.show())?;
    progress.finish();
    Ok((manifest, paths, ended))
}

/// The evaluation's summary: mean returns, and the behaviour class (MuJoCo: from the bag, or
/// the joint log re-simulated; written to behaviour.json) or each agent's action shares (games).
pub fn eval_summary(m: &RunManifest, paths: &RunPaths) -> Result<String> {
    let mut out = String::new();
    let returns = std::fs::read_to_string(paths.file("returns.csv")).context("the evaluation's returns.csv")?;
    let rows: Vec<Vec<f64>> = returns.lines().skip(1).map(|l| l.split(',').filter_map(|x| x.trim().parse().ok()).collect()).collect();
    let n = m.agents;
    let mean = |k: usize| rows.iter().map(|r| r.get(k).copied().unwrap_or(0.0)).sum::<f64>() / rows.len().max(1) as f64;
    out.push_str(&format!(
        "Greedy evaluation of {} ({} episodes, {}): mean returns {} (total {:.2})\n",
        m.eval_of.as_deref().unwrap_or(&m.name),
        rows.len(),
        m.config.method.describe(),
        (0..n).map(|i| format!("{:.2}", mean(2 + i))).collect::<Vec<_>>().join(" "),
        mean(2 + n)
    ));
    match &m.sim {
        Sim::Mujoco { scene } => {
            let episodes = match &paths.bag {
                Some(b) => crate::episodes_from_bag(&qvec_bag::Bag::open(b)?)?,
                None => qvec_scene::behaviour::episodes_from_joint_log(&paths.file("joints.csv"), scene.clone(), m.config.seed)?,
            };
            let v = serde_json::to_string(&qvec_scene::behaviour::report(&episodes, &qvec_scene::behaviour::Thresholds::default(), None)?)?;
            std::fs::write(paths.file("behaviour.json"), format!("{v}\n"))?;
            out.push_str(&v);
        }
        Sim::Mock { .. } => {
            let joints = std::fs::read_to_string(paths.file("joints.csv")).context("the evaluation's joints.csv")?;
            let actions: Vec<Vec<usize>> = joints.lines().skip(1).map(|l| l.split(',').skip(3).take(n).filter_map(|x| x.parse().ok()).collect()).collect();
            for i in 0..n {
                let mut counts = std::collections::BTreeMap::new();
                for a in &actions {
                    *counts.entry(a[i]).or_insert(0usize) += 1;
                }
                let shares: Vec<String> = counts.iter().map(|(k, c)| format!("action {k} {:.0} %", 100.0 * *c as f64 / actions.len().max(1) as f64)).collect();
                out.push_str(&format!("agent {i}: {}\n", shares.join(", ")));
            }
        }
    }
    Ok(out)
}
