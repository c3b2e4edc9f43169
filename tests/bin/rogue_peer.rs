//! A misbehaving peer for the robustness tests: it joins a run and, for every sim state it sees,
//! publishes malformed Q-values (unknown agent id, wrong lengths, NaN/inf, bad kind) and
//! messages of another run id, then keeps going until killed. With `--forge-agent I` it instead
//! speaks for agent I with well-formed messages: acting Q-values and an action for every state,
//! and a status saying agent I failed.
//!
//! Under DDS Security (`--keystore`, `--enclave`) a publisher its permissions deny is reported
//! ("rogue_peer: denied publisher on TOPIC: ...") and the peer goes on with what it may do. It
//! ends (at `--seconds`, or at SIGTERM: a test stops it once the run it watched is over) with
//! one line counting what it received and sent: "rogue_peer: received N sim states, sent M
//! messages".
//!
//! It prints "rogue_peer: heard the sim's START" at the first START of its run.
//!
//! With `--stream-every-ms N` it is instead a stream of handshakes: every N ms it makes a new
//! participant (a new GUID, so every secured node of the run gets new handshake requests and
//! must refuse them again), keeps each for `--stream-keep-ms`, and ends with "rogue_peer: N
//! participants in a handshake stream". One process, so the stream costs the host little CPU
//! beside the participants' own work.

use clap::Parser;
use qvec_msgs::{AgentAction, Header, NodeStatus, QValues};
use qvec_nodes::{DdsNode, Incoming, Topic};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static TERM: AtomicBool = AtomicBool::new(false);

extern "C" fn on_term(_: libc::c_int) {
    TERM.store(true, Ordering::Relaxed);
}

#[derive(Parser)]
struct Args {
    /// Domain and discovery range, as every node takes them.
    #[command(flatten)]
    dds: qvec_nodes::discovery::DdsArgs,
    #[arg(long, default_value = "/qvec")]
    namespace: String,
    #[arg(long)]
    run_id: String,
    /// Joint action space size of the run.
    #[arg(long, default_value_t = 4)]
    n_joint: u32,
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    /// Forge well-formed messages as this agent instead of sending malformed ones.
    #[arg(long)]
    forge_agent: Option<u32>,
    /// Agents of the run (for the forged action's joint action).
    #[arg(long, default_value_t = 2)]
    n_agents: u32,
    /// ROS 2 node name (a secured peer's permissions cover its node's parameter services by
    /// name: the observer's enclave needs "observer").
    #[arg(long, default_value = "rogue_peer")]
    node_name: String,
    /// A new participant every this many ms, instead of one peer (a handshake stream).
    #[arg(long)]
    stream_every_ms: Option<u64>,
    /// How long each participant of the stream lives, ms.
    #[arg(long, default_value_t = 1000)]
    stream_keep_ms: u64,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGTERM, on_term as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
    let dds = a.dds.resolve()?;
    let end = Instant::now() + Duration::from_secs(a.seconds);
    if let Some(every) = a.stream_every_ms {
        let (every, keep) = (Duration::from_millis(every.max(1)), Duration::from_millis(a.stream_keep_ms));
        let mut alive: std::collections::VecDeque<(Instant, DdsNode)> = Default::default();
        let mut made = 0u64;
        let mut next = Instant::now();
        while Instant::now() < end && !TERM.load(Ordering::Relaxed) {
            while alive.front().is_some_and(|(t, _)| t.elapsed() >= keep) {
                alive.pop_front();
            }
            if Instant::now() >= next {
                let mut n = DdsNode::new(&dds, &a.namespace, &a.node_name, &[])?;
                n.subscribe::<qvec_msgs::SimState>(Topic::SimState, Incoming::Sim)?;
                alive.push_back((Instant::now(), n));
                made += 1;
                next += every;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        drop(alive);
        eprintln!("rogue_peer: {made} participants in a handshake stream");
        return Ok(());
    }
    let mut node = DdsNode::new(&dds, &a.namespace, &a.node_name, &[])?;
    fn allowed<T>(topic: Topic, p: anyhow::Result<T>) -> Option<T> {
        p.map_err(|e| eprintln!("rogue_peer: denied publisher on {}: {e:#}", topic.full_name("/qvec"))).ok()
    }
    let q_pub = allowed(Topic::QValues, node.publisher::<QValues>(Topic::QValues));
    let action_pub = allowed(Topic::AgentAction, node.publisher::<AgentAction>(Topic::AgentAction));
    let status_pub = allowed(Topic::NodeStatus, node.publisher::<NodeStatus>(Topic::NodeStatus));
    node.subscribe::<qvec_msgs::SimState>(Topic::SimState, Incoming::Sim)?;
    node.subscribe::<qvec_msgs::EpisodeControl>(Topic::EpisodeControl, Incoming::Control)?;
    let (mut sent, mut states, mut heard_start) = (0u64, 0u64, false);
    while Instant::now() < end && !TERM.load(Ordering::Relaxed) {
        let s = match node.recv_until(Instant::now() + Duration::from_millis(200)) {
            Some(Incoming::Sim(s)) => s,
            // The event a test waits for before it starts the run's agents: this peer and the
            // sim have found each other.
            Some(Incoming::Control(c)) if !heard_start && c.run_id == a.run_id && c.command == qvec_msgs::EpisodeControl::START => {
                heard_start = true;
                eprintln!("rogue_peer: heard the sim's START");
                continue;
            }
            _ => continue,
        };
        states += 1;
        if s.done {
            continue;
        }
        let m = a.n_joint as usize;
        if let Some(me) = a.forge_agent {
            let q = QValues::acting(&a.run_id, me, s.episode, s.step, (0..m).map(|j| j as f32).collect());
            let action = (s.step % 2) as u32;
            let mut joint = vec![0u32; a.n_agents as usize];
            joint[me as usize] = action;
            let act = AgentAction {
                header: Header::now(),
                run_id: a.run_id.clone(),
                agent_id: me,
                episode: s.episode,
                step: s.step,
                action,
                joint_actions: joint,
                ..Default::default()
            };
            let status = NodeStatus {
                header: Header::now(),
                run_id: a.run_id.clone(),
                node_name: format!("agent_{me}"),
                role: "agent".into(),
                agent_id: me as i32,
                state: NodeStatus::STATE_ERROR,
                reason: "forged failure".into(),
                ..Default::default()
            };
            sent += q_pub.as_ref().map_or(0, |p| p.publish(q).is_ok() as u64);
            sent += action_pub.as_ref().map_or(0, |p| p.publish(act).is_ok() as u64);
            sent += status_pub.as_ref().map_or(0, |p| p.publish(status).is_ok() as u64);
            continue;
        }
        let base = QValues {
            header: Header::now(),
            run_id: a.run_id.clone(),
            agent_id: 0,
            episode: s.episode,
            step: s.step,
            round: 0,
            kind: QValues::KIND_ACTING,
            batch_digest: 0,
            batch_size: 1,
            row_offset: 0,
            rows: 1,
            n_joint: a.n_joint,
            values: vec![0.0; m],
        };
        let mut bad = Vec::new();
        bad.push(QValues { agent_id: 7, ..base.clone() }); // unknown agent id
        bad.push(QValues { agent_id: 1, values: vec![1.0; m + 1], ..base.clone() }); // wrong length
        bad.push(QValues { agent_id: 0, values: vec![f32::NAN; m], ..base.clone() }); // NaN
        bad.push(QValues { agent_id: 1, values: vec![f32::INFINITY; m], ..base.clone() }); // inf
        bad.push(QValues { agent_id: 0, n_joint: a.n_joint + 3, ..base.clone() }); // wrong n_joint
        bad.push(QValues { agent_id: 1, kind: 9, ..base.clone() }); // unknown kind
        bad.push(QValues { run_id: "someone-else".into(), ..base.clone() }); // other run
        for b in bad {
            sent += q_pub.as_ref().map_or(0, |p| p.publish(b).is_ok() as u64);
        }
    }
    eprintln!("rogue_peer: received {states} sim states, sent {sent} messages");
    Ok(())
}
