//! `mock_sim --game table1 --episodes N`: the sim side of a run, driven by a matrix game
//! (the paper's Tables I-III or a TOML game file) instead of MuJoCo. Same topics and protocol
//! as the MuJoCo bridge. Its options: `qvec_args::MockSimArgs`.
use clap::Parser;
use qvec_args::MockSimArgs;
use qvec_msgs::Role;
use qvec_nodes::sim::exit_with;

fn main() {
    qvec_nodes::init_logging("mock_sim");
    let args = MockSimArgs::parse();
    let env = args.game();
    exit_with(Role::MockSim, args.sim, env)
}
