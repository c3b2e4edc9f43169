//! `sim_bridge_node --preset case1 --episodes N`: the MuJoCo sim side of a run over DDS. Runs
//! the two-arm pot lift, applies the joint action once it holds every agent's component, and
//! publishes the next state and each arm's reward: the same topics and protocol as `mock_sim`
//! (the protocol itself is `qvec_nodes::sim`).
use clap::Parser;
use qvec_nodes::sim::{exit_with, SimArgs};
use qvec_scene::config::SceneConfig;
use qvec_scene::env::TwoArmLift;
use qvec_scene::viewer::Viewed;

#[derive(Parser, Debug)]
#[command(name = "sim_bridge_node", about = "MuJoCo two-arm pot-lift sim bridge, over DDS.")]
struct Args {
    /// Scene preset: case1 (c = (-5,-5), the default without --scene-config), case2 (c = (0,-5))
    /// or table3 (case 2 with the delta effect of the paper's Table III); with --scene-config only
    /// its costs apply.
    #[arg(long)]
    preset: Option<String>,
    /// Elevation costs "c1,c2", or a preset name (overrides --preset).
    #[arg(long)]
    costs: Option<String>,
    /// Scene configuration (TOML, qvec_scene::config::SceneConfig); preset and costs apply on top.
    #[arg(long)]
    scene_config: Option<std::path::PathBuf>,
    /// Seed of the initial-joint noise (episode e uses (seed, e)).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Open MuJoCo's viewer on the running scene (where a display exists; otherwise one line
    /// says so and the run goes on). It shows a copy of the scene, so the run is unchanged.
    #[arg(long)]
    viewer: bool,
    #[command(flatten)]
    sim: SimArgs,
}

fn build(args: &Args) -> anyhow::Result<Viewed> {
    let mut cfg = match &args.scene_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?;
            toml::from_str::<SceneConfig>(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => SceneConfig::default(),
    };
    // A scene file carries its costs; a preset (or case1 without a file) sets them. Without a
    // file the preset is the whole scene (table3 also sets reward weights).
    match (&args.preset, &args.scene_config) {
        (Some(p), None) => cfg = SceneConfig::preset(p)?,
        (Some(p), Some(_)) => cfg.costs = SceneConfig::preset(p)?.costs,
        (None, None) => cfg.costs = SceneConfig::preset("case1")?.costs,
        (None, Some(_)) => {}
    }
    match args.costs.as_deref() {
        Some(c) if qvec_scene::config::PRESETS.contains(&c) => cfg.costs = SceneConfig::preset(c)?.costs,
        Some(c) => cfg.costs = qvec_scene::config::parse_costs(c)?,
        None => {}
    }
    Ok(Viewed::new(TwoArmLift::new(cfg, args.seed)?, args.viewer))
}

fn main() -> std::process::ExitCode {
    qvec_nodes::init_logging("sim_bridge");
    let args = Args::parse();
    let env = build(&args);
    exit_with("sim_bridge", args.sim, env)
}
