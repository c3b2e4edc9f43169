//! `sim_bridge_node --preset case1 --episodes N`: the MuJoCo sim side of a run over DDS. Runs
//! the pot lift of two or more arms, applies the joint action once it holds every agent's component, and
//! publishes the next state and each arm's reward: the same topics and protocol as `mock_sim`
//! (the protocol itself is `qvec_nodes::sim`). Its options: `qvec_args::SimBridgeArgs`.
use clap::Parser;
use qvec_args::SimBridgeArgs;
use qvec_msgs::Role;
use qvec_nodes::sim::exit_with;
use qvec_scene::config::{SceneChoice, SceneConfig};
use qvec_scene::env::PotLift;
use qvec_scene::viewer::Viewed;

fn build(args: &SimBridgeArgs) -> anyhow::Result<Viewed> {
    let file = match (args.scene_text()?, &args.scene_config) {
        (Some(text), Some(p)) => Some(toml::from_str::<SceneConfig>(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?),
        _ => None,
    };
    let cfg = SceneChoice { base: file, preset: args.preset, arms: None, costs: args.costs.clone() }.build()?;
    Ok(Viewed::new(PotLift::new(cfg, args.seed)?, args.viewer))
}

fn main() {
    qvec_nodes::init_logging("sim_bridge");
    let args = SimBridgeArgs::parse();
    let env = build(&args);
    exit_with(Role::SimBridge, args.sim, env)
}
