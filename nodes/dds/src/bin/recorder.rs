//! `recorder --output bags/RUN.mcap`: record every topic of a run (see `qvec_nodes::recorder`).
use clap::Parser;

fn main() {
    qvec_nodes::init_logging("recorder");
    let args = qvec_nodes::recorder::RecorderArgs::parse();
    let Some(stop) = qvec_nodes::stop::on_signals_or_report("recorder") else { qvec_nodes::stop::end(1) };
    qvec_nodes::stop::end(match qvec_nodes::recorder::run(args, stop) {
        Ok(r) => {
            let topics: Vec<String> = r.per_topic.iter().map(|(t, n)| format!("{t} {n}")).collect();
            let skipped: Vec<String> = r.skipped.iter().map(|(t, n)| format!("{t} {n}")).collect();
            qvec_nodes::report!(
                "recorder: {} messages ({}){}{}",
                r.messages,
                topics.join(", "),
                if skipped.is_empty() { String::new() } else { format!("; left out by the profile: {}", skipped.join(", ")) },
                if r.interrupted { ", stopped by signal" } else { "" }
            );
            0
        }
        Err(e) => {
            qvec_nodes::report!("error: {e:#}");
            1
        }
    })
}
