//! Physics audit: does the scene behave like a pot held in n real grippers, over many reset
//! draws and every kind of action sequence the agents can choose?
//!
//! For each policy and reset seed (the scene's reset noise of `PotLift::new(cfg, seed)`,
//! episode 0, as `sim_bridge probe --seeds` draws them) one full episode is played and followed
//! substep by substep. Per episode: the largest displacement of the pot's centre within one
//! control step, the highest rise and largest tilt, whether a grasp was lost ([`crate::grasp`]:
//! the scene's grasp test, both pads on the handle and grip point within `grasp_distance`,
//! failing for more than one control step in a row or at the last step),
//! and whether the pot left the table (its centre more than [`LEFT_TABLE_DROP`] below its
//! settled rest height, or outside the table top's footprint). The reset itself is checked too:
//! the settled state must have both grasps, the pot level and resting on the table.
//!
//! Policies ([`Policy::all`] for n arms): the constant joint-2 policies (stay, each arm lifting
//! alone, all lifting; for n > 2 also all but one), random joint actions (all 4^n, elbow
//! included), and the switching patterns the operators produce: the arms lift one at a time in
//! an order (every order of the n arms, each switch step drawn per seed), and alternation (the
//! lifting arm changes every k steps, k drawn per seed, going round the arms).
//!
//! Targets, checked by [`AuditReport::violations`]: no control step moves the pot more than
//! [`MAX_STEP_DISPLACEMENT`]; the pot never leaves the table; grasps held in every episode of the
//! stay policy and in at least [`MIN_HELD_SHARE`] of the others (two arms; n arms: in every
//! episode of every policy).

use std::time::Instant;

use qvec_core::draw::{DrawKey, Purpose};
use qvec_core::env::EnvError;

use crate::config::SceneConfig;
use crate::env::{PotLift, ARM_ACTIONS, LIFT};
use crate::mjcf::arm_names;

/// Largest pot displacement allowed in one control step, m (a lifting step moves it 2-5 mm).
pub const MAX_STEP_DISPLACEMENT: f64 = 0.03;
/// A pot whose centre is this far below its rest height has left the table top, m.
pub const LEFT_TABLE_DROP: f64 = 0.02;
/// Share of episodes with both grasps held throughout, for every policy but "stay" (100 %), two
/// arms; n arms: 100 % for every policy.
pub const MIN_HELD_SHARE: f64 = 0.995;
/// A settled reset whose pot is tilted more than this is not a resting state, deg.
pub const MAX_RESET_TILT_DEG: f64 = 2.0;

/// An action sequence of the audit, for n arms.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Policy {
    /// The same joint-2 choice every step: `lifts[i]` = arm i lifts (action [`LIFT`]), else 0.
    Constant { lifts: Vec<bool> },
    /// Uniform over the 4^n joint actions, drawn per (seed, step) and arm.
    Random { arms: usize },
    /// The arms in `order` lift one at a time; each hands over at a switch step drawn per seed
    /// (two arms: one switch in 10..50; n arms: the episode split at n - 1 drawn steps).
    InOrder { order: Vec<usize> },
    /// One arm lifts alone; every k steps (k drawn per seed, 1..10) the next arm takes over.
    Alternate { arms: usize },
}

impl Policy {
    /// Every policy of the audit for `arms` arms (two arms: the eight of docs/physics.md).
    pub fn all(arms: usize) -> Vec<Policy> {
        let alone = |k: usize| (0..arms).map(|i| i == k).collect::<Vec<_>>();
        let mut v = vec![Policy::Constant { lifts: vec![false; arms] }];
        v.extend((0..arms).map(|k| Policy::Constant { lifts: alone(k) }));
        if arms > 2 {
            v.extend((0..arms).map(|k| Policy::Constant { lifts: alone(k).iter().map(|l| !l).collect() }));
        }
        v.push(Policy::Constant { lifts: vec![true; arms] });
        v.push(Policy::Random { arms });
        v.extend(permutations(arms).into_iter().map(|order| Policy::InOrder { order }));
        v.push(Policy::Alternate { arms });
        v
    }

    pub fn arms(&self) -> usize {
        match self {
            Policy::Constant { lifts } => lifts.len(),
            Policy::Random { arms } | Policy::Alternate { arms } => *arms,
            Policy::InOrder { order } => order.len(),
        }
    }

    pub fn name(&self) -> String {
        let names = arm_names(self.arms());
        match self {
            Policy::Constant { lifts } if lifts.iter().all(|l| !l) => {
                format!("stay ({})", vec!["0"; lifts.len()].join(", "))
            }
            Policy::Constant { lifts } if lifts.iter().all(|&l| l) => {
                if lifts.len() == 2 { "both lift".into() } else { "all lift".into() }
            }
            Policy::Constant { lifts } if lifts.iter().filter(|&&l| l).count() == 1 => {
                format!("{} lifts", names[lifts.iter().position(|&l| l).unwrap()])
            }
            Policy::Constant { lifts } => {
                let who: Vec<&str> = names.iter().zip(lifts).filter(|(_, &l)| l).map(|(n, _)| n.as_str()).collect();
                format!("{} lift", who.join(" and "))
            }
            Policy::Random { arms } => format!("random ({} joint actions)", ARM_ACTIONS.len().pow(*arms as u32)),
            Policy::InOrder { order } => order.iter().map(|&k| names[k].as_str()).collect::<Vec<_>>().join(", then "),
            Policy::Alternate { .. } => "alternating arms".into(),
        }
    }

    fn is_stay(&self) -> bool {
        matches!(self, Policy::Constant { lifts } if lifts.iter().all(|l| !l))
    }

    /// A draw in [0, n) for this seed and policy (sub separates uses).
    fn draw(seed: u64, step: u64, sub: u64, n: u64) -> u64 {
        DrawKey { seed, episode: 0, step, sample: 0 }.u64(Purpose::RandomAction, sub) % n
    }

    /// The joint action at `step` of the episode with reset seed `seed`.
    pub fn joint(&self, seed: u64, step: u64) -> Vec<usize> {
        let arms = self.arms();
        let lift_alone = |arm: usize| (0..arms).map(|i| if i == arm { LIFT } else { 0 }).collect::<Vec<_>>();
        match self {
            Policy::Constant { lifts } => lifts.iter().map(|&l| if l { LIFT } else { 0 }).collect(),
            Policy::Random { .. } => {
                let k = ARM_ACTIONS.len() as u64;
                (0..arms).map(|i| Self::draw(seed, step, 1 + i as u64, k) as usize).collect()
            }
            Policy::InOrder { order } => {
                // Two arms: one switch in 10..50 (the draw of the two-arm audit). n arms: n - 1
                // switch steps, the k-th drawn in the k-th of n - 1 equal spans of 10..90.
                let mut turn = 0;
                if arms == 2 {
                    turn = (step >= 10 + Self::draw(seed, 0, 3, 41)) as usize;
                } else {
                    let span = 80 / (arms as u64 - 1);
                    for k in 0..arms as u64 - 1 {
                        if step >= 10 + k * span + Self::draw(seed, 0, 3 + k, span) {
                            turn = k as usize + 1;
                        }
                    }
                }
                lift_alone(order[turn])
            }
            Policy::Alternate { .. } => {
                let k = 1 + Self::draw(seed, 0, 4, 10);
                lift_alone(((step / k) % arms as u64) as usize)
            }
        }
    }
}

/// Every order of `0..n`, in lexicographic order.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![vec![]];
    }
    let mut out = Vec::new();
    for first in 0..n {
        for rest in permutations(n - 1) {
            let mut p = vec![first];
            p.extend(rest.into_iter().map(|x| if x >= first { x + 1 } else { x }));
            out.push(p);
        }
    }
    out
}

/// What one episode did to the pot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeAudit {
    pub seed: u64,
    /// Largest displacement of the pot's centre within one control step, m.
    pub max_step_displacement: f64,
    /// Fastest the pot's centre moved in any substep, m/s.
    pub max_speed: f64,
    pub max_height: f64,
    pub min_height: f64,
    pub max_tilt_deg: f64,
    /// A grasp failed the grasp test at some control step.
    pub grasp_lost: bool,
    pub left_table: bool,
    /// The settled reset: tilt, and every grasp.
    pub reset_tilt_deg: f64,
    pub reset_grasped: bool,
    /// Physics steps (settle phase included) whose constraint solver stopped at its iteration
    /// or line-search cap instead of converging: unconverged contact forces are what threw the
    /// pot before the solver settings were fixed.
    pub solver_capped: u64,
}

/// One policy over all seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyAudit {
    pub policy: Policy,
    pub episodes: Vec<EpisodeAudit>,
}

impl PolicyAudit {
    fn worst(&self, f: impl Fn(&EpisodeAudit) -> f64) -> (f64, u64) {
        self.episodes.iter().map(|e| (f(e), e.seed)).fold((f64::MIN, 0), |a, b| if b.0 > a.0 { b } else { a })
    }
    pub fn max_step_displacement(&self) -> (f64, u64) {
        self.worst(|e| e.max_step_displacement)
    }
    pub fn max_height(&self) -> (f64, u64) {
        self.worst(|e| e.max_height)
    }
    pub fn max_tilt_deg(&self) -> (f64, u64) {
        self.worst(|e| e.max_tilt_deg)
    }
    pub fn max_speed(&self) -> (f64, u64) {
        self.worst(|e| e.max_speed)
    }
    fn share(&self, f: impl Fn(&EpisodeAudit) -> bool) -> f64 {
        self.episodes.iter().filter(|e| f(e)).count() as f64 / self.episodes.len().max(1) as f64
    }
    pub fn held_share(&self) -> f64 {
        self.share(|e| !e.grasp_lost)
    }
    pub fn left_table_share(&self) -> f64 {
        self.share(|e| e.left_table)
    }
    /// Physics steps whose solver stopped at a cap, over all episodes.
    pub fn solver_capped(&self) -> u64 {
        self.episodes.iter().map(|e| e.solver_capped).sum()
    }
    /// Share of episodes every grasp must hold in: 100 % for stay and for n > 2 arms.
    pub fn needed_held_share(&self) -> f64 {
        if self.policy.is_stay() || self.policy.arms() > 2 {
            1.0
        } else {
            MIN_HELD_SHARE
        }
    }
    pub fn bad_reset_share(&self) -> f64 {
        self.share(|e| !e.reset_grasped || e.reset_tilt_deg > MAX_RESET_TILT_DEG)
    }
    /// Seeds of the episodes that broke a target (at most `n`).
    pub fn failing_seeds(&self, n: usize) -> Vec<u64> {
        self.episodes
            .iter()
            .filter(|e| e.max_step_displacement > MAX_STEP_DISPLACEMENT || e.left_table || e.grasp_lost)
            .map(|e| e.seed)
            .take(n)
            .collect()
    }
}

/// The whole audit.
#[derive(Clone, Debug)]
pub struct AuditReport {
    pub costs: Vec<f64>,
    pub seeds: u64,
    pub policies: Vec<PolicyAudit>,
    pub wall_s: f64,
    pub threads: usize,
}

/// Play one episode of `policy` from reset seed `seed` and follow the pot.
pub fn audit_episode(env: &mut PotLift, policy: &Policy, seed: u64) -> Result<EpisodeAudit, EnvError> {
    env.set_seed(seed);
    let mut capped = 0u64;
    env.reset_observed(0, &mut |d| capped += solver_capped(d) as u64)?;
    let pot = env.pot_body();
    let r0 = env.reading();
    let rest = env.data().xpos()[pot];
    let mut a = EpisodeAudit {
        seed,
        reset_tilt_deg: r0.tilt.to_degrees(),
        reset_grasped: r0.grasp.iter().all(|&g| g),
        min_height: 0.0,
        ..Default::default()
    };
    let dt = env.model().opt().timestep;
    let table = env.table_half_size();
    let mut grasps = vec![crate::grasp::GraspWatch::default(); r0.grasp.len()];
    for (w, &g) in grasps.iter_mut().zip(&r0.grasp) {
        w.observe(g);
    }
    let horizon = env.config().horizon;
    for t in 0..horizon {
        let start = env.data().xpos()[pot];
        let mut prev = start;
        let mut furthest: f64 = 0.0;
        let mut fastest: f64 = 0.0;
        let joint = policy.joint(seed, t);
        let s = env.step_observed(&joint, &mut |d| {
            capped += solver_capped(d) as u64;
            let p = d.xpos()[pot];
            furthest = furthest.max(dist(&p, &start));
            fastest = fastest.max(dist(&p, &prev) / dt);
            prev = p;
        })?;
        let r = env.reading();
        let p = env.data().xpos()[pot];
        a.max_step_displacement = a.max_step_displacement.max(furthest);
        a.max_speed = a.max_speed.max(fastest);
        a.max_height = a.max_height.max(r.height);
        a.min_height = a.min_height.min(r.height);
        a.max_tilt_deg = a.max_tilt_deg.max(r.tilt.to_degrees());
        for (w, &g) in grasps.iter_mut().zip(&r.grasp) {
            w.observe(g);
        }
        a.left_table |= p[2] < rest[2] - LEFT_TABLE_DROP || p[0].abs() > table[0] || p[1].abs() > table[1];
        if s.done() {
            break;
        }
    }
    a.grasp_lost = !grasps.iter().all(|w| w.held_to_end());
    a.solver_capped = capped;
    Ok(a)
}

/// Whether the last physics step's constraint solver hit a cap in any island: the Newton
/// iterations (`option iterations`) or a line search (`ls_iterations`).
pub fn solver_capped(d: &mujoco_rs::prelude::MjData<std::sync::Arc<mujoco_rs::prelude::MjModel>>) -> bool {
    let opt = d.model().opt();
    let per_island = mujoco_rs::mujoco_c::mjNSOLVER as usize;
    d.solver_niter().iter().enumerate().any(|(island, &n)| {
        let n = n.max(0) as usize;
        n >= opt.iterations as usize
            || d.solver()[island * per_island..island * per_island + n.min(per_island)].iter().any(|s| s.neval >= opt.ls_iterations)
    })
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Audit `policies` over reset seeds `0..seeds` on `threads` threads (seeds are split between
/// them; every episode is a pure function of its seed, so the result does not depend on the
/// split). `progress` is called after every finished episode with (done, total).
pub fn audit(
    cfg: &SceneConfig,
    seeds: u64,
    policies: &[Policy],
    threads: usize,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<AuditReport, EnvError> {
    if seeds == 0 {
        return Err(EnvError::new("physics audit needs at least one seed"));
    }
    let threads = threads.clamp(1, 64);
    let t0 = Instant::now();
    let total = seeds * policies.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let mut out = Vec::new();
    if let Some(p) = policies.iter().find(|p| p.arms() != cfg.arms) {
        return Err(EnvError::new(format!("audit policy {:?} is for {} arms; the scene has {}", p.name(), p.arms(), cfg.arms)));
    }
    for policy in policies {
        let chunks: Vec<Result<Vec<EpisodeAudit>, EnvError>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads as u64)
                .map(|k| {
                    let done = &done;
                    s.spawn(move || -> Result<Vec<EpisodeAudit>, EnvError> {
                        let mut env = PotLift::new(cfg.clone(), 0)?;
                        let mut v = Vec::new();
                        for seed in (k..seeds).step_by(threads) {
                            v.push(audit_episode(&mut env, policy, seed)?);
                            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
                        }
                        Ok(v)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("audit thread panicked")).collect()
        });
        let mut episodes = Vec::new();
        for c in chunks {
            episodes.extend(c?);
        }
        episodes.sort_by_key(|e| e.seed);
        out.push(PolicyAudit { policy: policy.clone(), episodes });
    }
    Ok(AuditReport { costs: cfg.costs.clone(), seeds, policies: out, wall_s: t0.elapsed().as_secs_f64(), threads })
}

impl AuditReport {
    /// Every broken target, in words (empty: the scene passes).
    pub fn violations(&self) -> Vec<String> {
        let mut v = Vec::new();
        for p in &self.policies {
            let name = p.policy.name();
            let (d, s) = p.max_step_displacement();
            if d > MAX_STEP_DISPLACEMENT {
                v.push(format!("{name}: the pot moved {d:.3} m in one control step (seed {s}; limit {MAX_STEP_DISPLACEMENT} m)"));
            }
            let left = p.left_table_share();
            if left > 0.0 {
                let seeds: Vec<u64> = p.episodes.iter().filter(|e| e.left_table).map(|e| e.seed).take(5).collect();
                v.push(format!("{name}: the pot left the table in {:.1} % of episodes (seeds {seeds:?})", 100.0 * left));
            }
            let held = p.held_share();
            let need = p.needed_held_share();
            if held < need {
                let seeds: Vec<u64> = p.episodes.iter().filter(|e| e.grasp_lost).map(|e| e.seed).take(5).collect();
                v.push(format!("{name}: grasps held in {:.1} % of episodes, need {:.1} % (seeds {seeds:?})", 100.0 * held, 100.0 * need));
            }
            let bad_reset = p.bad_reset_share();
            if bad_reset > 0.0 {
                v.push(format!("{name}: {:.1} % of resets are not a resting grasp (tilt > {MAX_RESET_TILT_DEG} deg or a grasp missing)", 100.0 * bad_reset));
            }
        }
        v
    }

    /// The audit as a Markdown table (one row per policy).
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Costs c = ({}), {} reset seeds per policy, {} episodes in all, {:.0} s wall on {} thread(s).\n\n",
            self.costs.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", "),
            self.seeds,
            self.seeds * self.policies.len() as u64,
            self.wall_s,
            self.threads
        );
        s.push_str("| policy | largest pot move in one step (m) | fastest pot (m/s) | highest rise (m) | largest tilt (deg) | grasps held | pot left the table | resets not at rest | solver steps at a cap |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|\n");
        for p in &self.policies {
            let (d, ds) = p.max_step_displacement();
            let (v, _) = p.max_speed();
            let (h, _) = p.max_height();
            let (t, ts) = p.max_tilt_deg();
            s.push_str(&format!(
                "| {} | {:.4} (seed {ds}) | {:.3} | {:.3} | {:.1} (seed {ts}) | {:.1} % | {:.1} % | {:.1} % | {} |\n",
                p.policy.name(),
                d,
                v,
                h,
                t,
                100.0 * p.held_share(),
                100.0 * p.left_table_share(),
                100.0 * p.bad_reset_share(),
                p.solver_capped()
            ));
        }
        s
    }

    /// The audit as JSON (per policy: the figures above and the failing seeds).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "costs": self.costs,
            "seeds": self.seeds,
            "wall_s": self.wall_s,
            "threads": self.threads,
            "targets": {"max_step_displacement_m": MAX_STEP_DISPLACEMENT, "min_held_share": MIN_HELD_SHARE, "stay_held_share": 1.0, "left_table_share": 0.0},
            "policies": self.policies.iter().map(|p| serde_json::json!({
                "policy": p.policy.name(),
                "max_step_displacement_m": p.max_step_displacement().0,
                "max_speed_m_s": p.max_speed().0,
                "max_height_m": p.max_height().0,
                "max_tilt_deg": p.max_tilt_deg().0,
                "held_share": p.held_share(),
                "left_table_share": p.left_table_share(),
                "bad_reset_share": p.bad_reset_share(),
                "solver_capped_steps": p.solver_capped(),
                "failing_seeds": p.failing_seeds(20),
            })).collect::<Vec<_>>(),
            "violations": self.violations(),
        })
    }
}

/// The section of docs/physics.md for `arms` arms: what the audit checks, how to rerun it, then
/// the tables, between markers that [`merge_document`] finds. `commit` is the checkout's and
/// `load` the machine's load average at the end (the launcher knows both: `qvec_tools::manifest`).
pub fn document(tables: &str, arms: usize, seeds: u64, scene: &[String], commit: &str, load: &str) -> String {
    let patch = scene.iter().map(|p| format!(" --scene '{p}'")).collect::<String>();
    let arms_flag = if arms == 2 { String::new() } else { format!(" --arms {arms}") };
    let policies = if arms == 2 {
        "the four constant joint-2 policies, random joint actions (all 16, elbow included), one arm \
         lifting and then the other (switch step drawn per seed, 10-50), and arms alternating every \
         k steps (k drawn, 1-10)"
            .to_string()
    } else {
        format!(
            "the constant joint-2 policies (stay, each arm alone, all but one, all), random joint \
             actions (all {}, elbow included), the arms lifting one at a time in every one of the {} \
             orders (each of the {} switch steps drawn per seed in its share of steps 10-90), and arms \
             taking turns every k steps (k drawn, 1-10)",
            ARM_ACTIONS.len().pow(arms as u32),
            permutations(arms).len(),
            arms - 1
        )
    };
    let held = if arms == 2 {
        format!("target 100 % for stay, >= {:.1} % for the others", 100.0 * MIN_HELD_SHARE)
    } else {
        "target 100 % for every policy".to_string()
    };
    format!(
        "{begin}\n# {arms} arms\n\n\
         Generated by `target/release/qvec audit{arms_flag} --seeds {seeds}{patch} --out docs/physics.md` \
         (qvec_scene::audit) at commit {commit}; load average at the end: {load}. Do not edit by hand.\n\n\
         Each policy plays one full episode (100 control steps of 125 physics steps) from each reset \
         seed; the pot is followed through every physics step. Policies: {policies}.\n\n\
         - largest pot move in one step: the farthest the pot's centre got from where it was at the \
         start of a control step, within that step (target <= {MAX_STEP_DISPLACEMENT} m; a lifting \
         step moves it 2-5 mm);\n\
         - grasps held: share of episodes in which every grasp held (qvec_scene::grasp: the scene's \
         grasp test, both pads on the handle and grip point within 5 cm, failing for no more than \
         one control step in a row and not at the last step) ({held});\n\
         - pot left the table: its centre sank more than {LEFT_TABLE_DROP} m below its settled rest \
         height, or left the table top's footprint (target 0 %);\n\
         - resets not at rest: settled resets without every grasp or tilted more than \
         {MAX_RESET_TILT_DEG} deg;\n\
         - solver steps at a cap: physics steps (settle phase included) whose constraint solver \
         stopped at its Newton-iteration or line-search cap instead of converging.\n\n\
         The costs enter only the reward, not the physics: every preset must give the same figures.\n\n{tables}{end}\n",
        begin = marker(arms, "begin"),
        end = marker(arms, "end"),
    )
}

fn marker(arms: usize, which: &str) -> String {
    format!("<!-- qvec audit --arms {arms}: {which} -->")
}

/// docs/physics.md with the section of `arms` arms (from [`document`]) put in: in place of that
/// arm count's section, else after the others, arm counts in order. A file without sections is
/// one written before there were several arm counts: it is taken whole as the two-arm section.
pub fn merge_document(existing: Option<&str>, arms: usize, section: &str) -> String {
    const TITLE: &str = "# Physics audit of the pot-lift scene\n\nOne section per arm count, each written by its own audit run.\n\n";
    let mut sections: Vec<(usize, String)> = Vec::new();
    if let Some(text) = existing {
        let mut rest = text;
        let mut found = false;
        while let Some(b) = rest.find("<!-- qvec audit --arms ") {
            let after = &rest[b + "<!-- qvec audit --arms ".len()..];
            let Some(n) = after.split(':').next().and_then(|n| n.parse::<usize>().ok()) else { break };
            let end = marker(n, "end");
            let Some(e) = rest.find(&end) else { break };
            sections.push((n, rest[b..e + end.len()].to_string() + "\n"));
            rest = &rest[e + end.len()..];
            found = true;
        }
        if !found && !text.trim().is_empty() {
            let body = text.replacen("# Physics audit of the pot-lift scene\n\n", "# 2 arms\n\n", 1);
            sections.push((2, format!("{}\n{}{}\n", marker(2, "begin"), body.trim_end_matches('\n').to_string() + "\n", marker(2, "end"))));
        }
    }
    sections.retain(|(n, _)| *n != arms);
    sections.push((arms, section.to_string()));
    sections.sort_by_key(|(n, _)| *n);
    TITLE.to_string() + &sections.into_iter().map(|(_, s)| s).collect::<Vec<_>>().join("\n")
}
