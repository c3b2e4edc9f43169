//! `mock_sim --game table1 --episodes N`: the sim side of a run, driven by a matrix game
//! (the paper's Tables I-III or a TOML game file) instead of MuJoCo. Same topics and protocol
//! as the MuJoCo bridge.
use clap::Parser;
use qvec_core::games::{MatrixGame, StageGame};
use qvec_nodes::sim::{exit_with, SimArgs};

#[derive(Parser, Debug)]
#[command(name = "mock_sim", about = "Matrix-game stand-in for the MuJoCo sim bridge, over DDS.")]
struct Args {
    /// Preset game: table1, table2, table3, pd, pennies.
    #[arg(long, default_value = "table1", conflicts_with = "game_file")]
    game: String,
    /// A game file (TOML; see qvec_core::games).
    #[arg(long)]
    game_file: Option<std::path::PathBuf>,
    /// Elevation costs "c1,c2" for the paper's tables (overrides the preset's).
    #[arg(long)]
    costs: Option<String>,
    /// Steps per episode (default: the game's).
    #[arg(long)]
    horizon: Option<u64>,
    #[command(flatten)]
    sim: SimArgs,
}

fn build(args: &Args) -> anyhow::Result<MatrixGame> {
    if let Some(p) = &args.game_file {
        let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?;
        let g = MatrixGame::from_toml_str(&text)?;
        return Ok(match args.horizon {
            Some(h) => MatrixGame::new(g.stage_game().clone(), h)?,
            None => g,
        });
    }
    let horizon = args.horizon.unwrap_or(qvec_core::games::DEFAULT_HORIZON);
    let stage = match &args.costs {
        Some(c) => {
            let [a, b] = qvec_core::env::parse_costs(c)?;
            StageGame::preset_with_costs(&args.game, [a as f32, b as f32])?
        }
        None => StageGame::preset(&args.game)?,
    };
    Ok(MatrixGame::new(stage, horizon)?)
}

fn main() -> std::process::ExitCode {
    qvec_nodes::init_logging("mock_sim");
    let args = Args::parse();
    let env = build(&args);
    exit_with("mock_sim", args.sim, env)
}
