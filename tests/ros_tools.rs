//! The arms in the tools roboticists use, checked with readers that know nothing of qvec-arms:
//!
//! - a recorded MuJoCo run holds `/joint_states`, `/tf`, `/tf_static` and `/robot_description`;
//!   the URDF parses with `urdf-rs`; the tf tree is complete and connected and agrees with the
//!   URDF's tree; forward kinematics of the recorded joint angles through the parsed URDF puts
//!   every link within 1 mm (and 1 mrad) of the recorded frames at every state, and the
//!   recorded frames are MuJoCo's body poses (the first state against the scene re-built
//!   in-process); the PyPI MCAP readers decode the new topics;
//! - training writes TensorBoard event files whose scalars, read back by TensorBoard's own
//!   `EventAccumulator`, equal the run's CSVs.

use qvec_bag::Bag;
use qvec_core::env::Environment;
use qvec_msgs::{JointState, RosString, SimState, TFMessage, TransformStamped};
use qvec_system_tests::{bin, domain, pytools, root, DDS_ENV};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// `qvec train` of a short MuJoCo run (learning from the second episode on) in a folder of its
/// own; returns the folder, the run folder and the bag.
fn train(tag: &str, dom: u16, episodes: u64) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::Builder::new().prefix(&format!("qvec-ros-{tag}-")).tempdir().unwrap();
    let mut c = Command::new(bin("qvec"));
    c.args(["train", "--preset", "case1", "--episodes", &episodes.to_string(), "--name", tag, "--quiet"]);
    c.args(["--set", "learning_starts=120", "--set", "batch_size=16", "--seed", "3"]);
    c.args(["--domain-id", &dom.to_string(), "--runs-dir"]).arg(dir.path().join("runs")).arg("--bags-dir").arg(dir.path().join("bags"));
    for k in DDS_ENV {
        c.env_remove(k);
    }
    let o = c.output().expect("run qvec train");
    assert!(o.status.success(), "qvec train failed:\n{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let run = dir.path().join("runs").join(tag);
    let bag = dir.path().join("bags").join(format!("{tag}.mcap"));
    (dir, run, bag)
}

/// A rigid transform: rotation (row-major 3x3) and translation.
#[derive(Clone, Copy, Debug)]
struct Pose {
    r: [[f64; 3]; 3],
    t: [f64; 3],
}

impl Pose {
    const IDENTITY: Pose = Pose { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// URDF's origin: R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF specification, "origin").
    fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Pose {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        let r = [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ];
        Pose { r, t: xyz }
    }

    /// Rotation by `angle` about the unit `axis` (Rodrigues).
    fn rotation(axis: [f64; 3], angle: f64) -> Pose {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let [x, y, z] = [axis[0] / n, axis[1] / n, axis[2] / n];
        let (s, c) = angle.sin_cos();
        let v = 1.0 - c;
        let r = [
            [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
            [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
            [z * x * v - y * s, z * y * v + x * s, c + z * z * v],
        ];
        Pose { r, t: [0.0; 3] }
    }

    fn translation(t: [f64; 3]) -> Pose {
        Pose { t, ..Pose::IDENTITY }
    }

    /// A tf transform (quaternion x, y, z, w).
    fn of_tf(t: &TransformStamped) -> Pose {
        let (q, v) = (t.transform.rotation, t.transform.translation);
        Pose::of_parts([v.x, v.y, v.z], [q.w, q.x, q.y, q.z])
    }

    /// A translation and a unit quaternion (w, x, y, z), MuJoCo's order.
    fn of_parts(t: [f64; 3], [w, x, y, z]: [f64; 4]) -> Pose {
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ];
        Pose { r, t }
    }

    fn then(&self, o: &Pose) -> Pose {
        let mut r = [[0.0; 3]; 3];
        let mut t = self.t;
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| self.r[i][k] * o.r[k][j]).sum();
            }
            t[i] += (0..3).map(|k| self.r[i][k] * o.t[k]).sum::<f64>();
        }
        Pose { r, t }
    }

    fn distance(&self, o: &Pose) -> f64 {
        (0..3).map(|i| (self.t[i] - o.t[i]).powi(2)).sum::<f64>().sqrt()
    }

    /// The angle of the rotation between the two, rad.
    fn angle_to(&self, o: &Pose) -> f64 {
        let trace: f64 = (0..3).map(|i| (0..3).map(|k| self.r[k][i] * o.r[k][i]).sum::<f64>()).sum();
        ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }
}

/// Every frame's pose in `root`, composing the tf transforms (child -> (parent, pose)).
fn world_poses(tf: &BTreeMap<String, (String, Pose)>, root: &str) -> BTreeMap<String, Pose> {
    fn pose_of(f: &str, tf: &BTreeMap<String, (String, Pose)>, root: &str, seen: &mut BTreeMap<String, Pose>, depth: usize) -> Pose {
        if f == root {
            return Pose::IDENTITY;
        }
        if let Some(p) = seen.get(f) {
            return *p;
        }
        assert!(depth < 64, "tf has a cycle through {f}");
        let (parent, local) = tf.get(f).unwrap_or_else(|| panic!("frame {f:?} has no transform to its parent: the tf tree is not connected"));
        let p = pose_of(parent, tf, root, seen, depth + 1).then(local);
        seen.insert(f.to_string(), p);
        p
    }
    let mut seen = BTreeMap::new();
    for f in tf.keys() {
        pose_of(f, tf, root, &mut seen, 0);
    }
    seen
}

/// Every URDF link's pose in the root by forward kinematics of `q` (joint name -> position),
/// the floating joints' poses taken from `floating` (child link -> pose in its parent).
fn urdf_poses(robot: &urdf_rs::Robot, q: &BTreeMap<String, f64>, floating: &BTreeMap<String, Pose>) -> BTreeMap<String, Pose> {
    let by_child: BTreeMap<&str, &urdf_rs::Joint> = robot.joints.iter().map(|j| (j.child.link.as_str(), j)).collect();
    let mut out = BTreeMap::new();
    fn pose(link: &str, by_child: &BTreeMap<&str, &urdf_rs::Joint>, q: &BTreeMap<String, f64>, floating: &BTreeMap<String, Pose>, out: &mut BTreeMap<String, Pose>) -> Pose {
        if let Some(p) = out.get(link) {
            return *p;
        }
        let Some(j) = by_child.get(link) else { return Pose::IDENTITY };
        let parent = pose(&j.parent.link, by_child, q, floating, out);
        let origin = Pose::from_xyz_rpy(*j.origin.xyz, *j.origin.rpy);
        let axis = *j.axis.xyz;
        let motion = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                Pose::rotation(axis, *q.get(&j.name).unwrap_or_else(|| panic!("/joint_states lacks joint {:?}", j.name)))
            }
            urdf_rs::JointType::Prismatic => {
                let d = *q.get(&j.name).unwrap_or_else(|| panic!("/joint_states lacks joint {:?}", j.name));
                Pose::translation([axis[0] * d, axis[1] * d, axis[2] * d])
            }
            urdf_rs::JointType::Fixed => Pose::IDENTITY,
            urdf_rs::JointType::Floating => {
                let p = parent.then(floating.get(link).unwrap_or_else(|| panic!("no pose for the floating link {link:?}")));
                out.insert(link.to_string(), p);
                return p;
            }
            ref other => panic!("joint {:?}: unexpected type {other:?}", j.name),
        };
        let p = parent.then(&origin).then(&motion);
        out.insert(link.to_string(), p);
        p
    }
    for l in &robot.links {
        pose(&l.name, &by_child, q, floating, &mut out);
    }
    out
}

fn tf_map(m: &TFMessage) -> BTreeMap<String, (String, Pose)> {
    m.transforms.iter().map(|t| (t.child_frame_id.clone(), (t.header.frame_id.clone(), Pose::of_tf(t)))).collect()
}

#[test]
fn mujoco_bag_holds_the_robot_model_and_frames_that_agree_with_it() {
    let episodes = 2;
    let (_dir, _run, bag_path) = train("robot", domain(80), episodes);
    let bag = Bag::open(&bag_path).unwrap();
    let states: Vec<SimState> = bag.decode_all::<SimState>("sim_state").unwrap().into_iter().map(|(_, m)| m).collect();
    let joints: Vec<JointState> = bag.decode_all::<JointState>("joint_states").unwrap().into_iter().map(|(_, m)| m).collect();
    let tf: Vec<TFMessage> = bag.decode_all::<TFMessage>("tf").unwrap().into_iter().map(|(_, m)| m).collect();
    let statics: Vec<TFMessage> = bag.decode_all::<TFMessage>("tf_static").unwrap().into_iter().map(|(_, m)| m).collect();
    let descriptions: Vec<RosString> = bag.decode_all::<RosString>("robot_description").unwrap().into_iter().map(|(_, m)| m).collect();
    let topics: BTreeSet<&str> = bag.channels.values().map(|c| c.topic.as_str()).collect();
    for t in ["/joint_states", "/tf", "/tf_static", "/robot_description"] {
        assert!(topics.contains(t), "the bag has no {t}: {topics:?}");
    }
    assert_eq!((descriptions.len(), statics.len()), (1, 1), "the latched topics hold one message each");
    // One joint state and one tf message per published state (SimState resends aside).
    let distinct: BTreeSet<(u64, u64)> = states.iter().map(|s| (s.episode, s.step)).collect();
    assert_eq!(distinct.len(), (episodes * 101) as usize);
    assert_eq!((joints.len(), tf.len()), (distinct.len(), distinct.len()));

    // The joint states: every arm joint and finger, per arm, stamped as the state; the arm
    // joints are the state's (the observation is their f32).
    let mut expected_names = Vec::new();
    for arm in ["left", "right"] {
        for j in qvec_scene::env::ARM_JOINTS.iter().chain(&["finger_a", "finger_b"]) {
            expected_names.push(format!("{arm}_{j}"));
        }
    }
    let first_of: BTreeMap<(u64, u64), &SimState> = states.iter().rev().map(|s| ((s.episode, s.step), s)).collect();
    let ordered: Vec<&SimState> = first_of.values().copied().collect();
    for (k, (js, s)) in joints.iter().zip(&ordered).enumerate() {
        let mut names = js.name.clone();
        names.sort();
        let mut want = expected_names.clone();
        want.sort();
        assert_eq!(names, want, "joint state {k}");
        assert_eq!((js.position.len(), js.velocity.len()), (js.name.len(), js.name.len()));
        assert_eq!(js.header.stamp, s.header.stamp, "joint state {k} is stamped as its state (episode {} step {})", s.episode, s.step);
        for (i, n) in s.joint_state.name.iter().enumerate() {
            let at = js.name.iter().position(|x| x == n).unwrap_or_else(|| panic!("{n} missing from /joint_states"));
            assert_eq!(js.position[at] as f32, s.observation[i], "{n} at episode {} step {}", s.episode, s.step);
        }
    }

    // The URDF parses, names every body, and its moving joints are the joint states'.
    let urdf = &descriptions[0].data;
    let robot = urdf_rs::read_from_string(urdf).unwrap_or_else(|e| panic!("the URDF does not parse: {e}\n{urdf}"));
    assert_eq!(robot.name, "two_arm_lift");
    let links: BTreeSet<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    for l in ["world", "table", "pot", "left_base", "left_wrist_3_link", "left_gripper", "right_finger_b"] {
        assert!(links.contains(l), "URDF lacks link {l}: {links:?}");
    }
    let moving: BTreeSet<String> = robot
        .joints
        .iter()
        .filter(|j| matches!(j.joint_type, urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic | urdf_rs::JointType::Continuous))
        .map(|j| j.name.clone())
        .collect();
    assert_eq!(moving, expected_names.iter().cloned().collect::<BTreeSet<_>>());
    for j in robot.joints.iter().filter(|j| moving.contains(&j.name)) {
        assert!(j.limit.upper > j.limit.lower && j.limit.effort > 0.0 && j.limit.velocity > 0.0, "joint {} limits {:?}", j.name, j.limit);
    }
    let shoulder = robot.joints.iter().find(|j| j.name == "left_shoulder_lift").unwrap();
    assert_eq!((shoulder.limit.effort, shoulder.parent.link.as_str()), (150.0, "left_shoulder_link"));
    let visuals: usize = robot.links.iter().map(|l| l.visual.len()).sum();
    assert!(visuals >= 30, "{visuals} visuals");
    // A tree: one root, every other link the child of exactly one joint.
    let children: Vec<&str> = robot.joints.iter().map(|j| j.child.link.as_str()).collect();
    assert_eq!(children.len(), links.len() - 1);
    assert_eq!(children.iter().collect::<BTreeSet<_>>().len(), children.len());
    assert!(!children.contains(&"world"));

    // The tf tree (the static frames and each state's moving ones): complete (every URDF link
    // but the root is a frame, with the URDF's parent) and connected to "world".
    let urdf_parent: BTreeMap<&str, &str> = robot.joints.iter().map(|j| (j.child.link.as_str(), j.parent.link.as_str())).collect();
    let fixed = tf_map(&statics[0]);
    for (k, m) in tf.iter().enumerate() {
        let mut frames = fixed.clone();
        for (child, v) in tf_map(m) {
            assert!(frames.insert(child.clone(), v).is_none(), "message {k}: frame {child} is both static and moving");
        }
        let got: BTreeSet<&str> = frames.keys().map(String::as_str).collect();
        assert_eq!(got, urdf_parent.keys().copied().collect::<BTreeSet<_>>(), "tf message {k}: the frames are not the URDF's links");
        for (child, (parent, _)) in &frames {
            assert_eq!(urdf_parent[child.as_str()], parent, "frame {child}'s parent");
        }
        assert!(m.transforms.iter().all(|t| t.header.stamp == ordered[k].header.stamp), "tf message {k} is stamped as its state");

        // Forward kinematics of the recorded angles through the URDF against the frames.
        let world = world_poses(&frames, "world");
        let q: BTreeMap<String, f64> = joints[k].name.iter().cloned().zip(joints[k].position.iter().copied()).collect();
        let floating: BTreeMap<String, Pose> = robot
            .joints
            .iter()
            .filter(|j| matches!(j.joint_type, urdf_rs::JointType::Floating))
            .map(|j| (j.child.link.clone(), frames[&j.child.link].1))
            .collect();
        let fk = urdf_poses(&robot, &q, &floating);
        for (link, p) in &world {
            let (d, a) = (fk[link].distance(p), fk[link].angle_to(p));
            assert!(d < 1e-3 && a < 1e-3, "state {k}: link {link} is {:.3} mm and {a:.2e} rad from its recorded frame", d * 1e3);
        }
    }

    // The frames are MuJoCo's body poses: the first state against the scene built in-process
    // from the bag's manifest (a reset is deterministic given the seed).
    let (cfg, seed) = qvec_tools::resim::scene_of(&bag, None, None, None).unwrap();
    let mut env = qvec_scene::PotLift::new(cfg, seed).unwrap();
    env.reset(0).unwrap();
    let first = ordered.iter().position(|s| (s.episode, s.step) == (0, 0)).unwrap();
    let mut frames = fixed.clone();
    frames.extend(tf_map(&tf[first]));
    let world = world_poses(&frames, "world");
    let model = env.model();
    let mut compared = 0;
    for b in 1..model.ffi().nbody as usize {
        let name = model.id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, b).unwrap();
        let x = env.data().xpos()[b];
        let d = world[name].distance(&Pose::translation(x));
        assert!(d < 1e-3, "body {name}: the recorded frame is {:.3} mm from MuJoCo's xpos", d * 1e3);
        compared += 1;
    }
    assert_eq!(compared, world.len());

    // The shipped Foxglove layout's 3D panel resolves against this bag: its topics are channels
    // of the types the panel draws, the URDF layer reads /robot_description, and the frames it
    // follows and draws the grid in are in the tf tree.
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root().join("docs/foxglove/qvec-layout.json")).unwrap()).unwrap();
    let panel = &layout["configById"]["3D!arms"];
    assert!(layout.to_string().contains("\"3D!arms\""), "the 3D panel is not placed in the layout");
    let schema_of = |topic: &str| bag.channels.values().find(|c| c.topic == topic).map(|c| c.schema_name.clone());
    let mut resolved = 0;
    for (topic, _) in panel["topics"].as_object().unwrap() {
        let want = if topic.starts_with("/tf") { "tf2_msgs/msg/TFMessage" } else { "std_msgs/msg/String" };
        assert_eq!(schema_of(topic).as_deref(), Some(want), "3D panel topic {topic}");
        resolved += 1;
    }
    let urdf_layers: Vec<&serde_json::Value> = panel["layers"].as_object().unwrap().values().filter(|l| l["layerId"] == "foxglove.Urdf").collect();
    assert_eq!(urdf_layers.len(), 1);
    assert_eq!((urdf_layers[0]["sourceType"].as_str(), schema_of(urdf_layers[0]["topic"].as_str().unwrap()).as_deref()), (Some("topic"), Some("std_msgs/msg/String")));
    let all_frames: BTreeSet<String> = fixed.keys().cloned().chain(fixed.values().map(|(p, _)| p.clone())).collect();
    for frame in [panel["followTf"].as_str().unwrap(), panel["layers"]["grid"]["frameId"].as_str().unwrap()] {
        assert!(all_frames.contains(frame), "the 3D panel's frame {frame:?} is not in the tf tree");
    }
    assert_eq!(resolved, 3);

    // The standard Python readers decode every message of the new topics.
    let out = Command::new("python3")
        .arg(root().join("launch_scripts/check_bag.py"))
        .arg("--json")
        .arg(&bag_path)
        .env("PYTHONPATH", pytools(&[]))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["counts"]["/tf"], tf.len());
    assert_eq!(r["counts"]["/joint_states"], joints.len());
    assert_eq!(r["counts"]["/tf_static"], 1);
    assert_eq!(r["first"]["/robot_description"]["message"]["data"], urdf.as_str());
    assert_eq!(r["first"]["/tf_static"]["message"]["transforms"].as_array().unwrap().len(), statics[0].transforms.len());
    assert_eq!(r["first"]["/joint_states"]["message"]["name"].as_array().unwrap().len(), expected_names.len());
}

/// The CSV as columns by name.
fn csv_columns(p: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut cols: BTreeMap<String, Vec<f64>> = header.iter().map(|h| (h.to_string(), Vec::new())).collect();
    for l in lines {
        for (h, v) in header.iter().zip(l.split(',')) {
            cols.get_mut(*h).unwrap().push(v.parse().unwrap_or_else(|e| panic!("{}: {h} = {v:?}: {e}", p.display())));
        }
    }
    cols
}

/// TensorBoard's scalars (run -> tag -> [(step, value)]) equal the CSV column at every episode,
/// as f32 (TensorBoard's simple_value).
fn assert_series(tb: &serde_json::Value, run: &str, tag: &str, csv: &[f64]) {
    let points = tb[run][tag].as_array().unwrap_or_else(|| panic!("TensorBoard run {run} has no scalar {tag}: {}", tb[run]));
    let got: Vec<(u64, f32)> = points.iter().map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap() as f32)).collect();
    let want: Vec<(u64, f32)> = csv.iter().enumerate().map(|(e, v)| (e as u64, *v as f32)).collect();
    assert_eq!(got, want, "{run}/{tag}");
}

#[test]
fn training_writes_tensorboard_scalars_equal_to_its_csvs() {
    let episodes = 3;
    let (_dir, run, _bag) = train("tboard", domain(81), episodes);
    let out = Command::new("python3")
        .arg(root().join("launch_scripts/read_tensorboard.py"))
        .arg("--json")
        .arg(run.join("tensorboard"))
        .env("PYTHONPATH", pytools(&["--tensorboard"]))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let tb: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let runs: BTreeSet<&str> = tb.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(runs, BTreeSet::from(["agent0", "agent1", "sim"]));
    for i in 0..2 {
        let a = csv_columns(&run.join(format!("agent{i}.csv")));
        let name = format!("agent{i}");
        assert_eq!(a["episode"], (0..episodes).map(|e| e as f64).collect::<Vec<_>>());
        for (tag, col) in [
            ("episode/return", format!("return_{i}")),
            ("episode/total_return", "total".into()),
            ("episode/steps", "steps".into()),
            ("train/loss", "mean_loss".into()),
            ("train/updates", "updates".into()),
            ("train/mean_q", "mean_q".into()),
            ("explore/epsilon", "epsilon".into()),
            ("explore/explored_steps", "explored".into()),
            ("operator/mean_nash_conv", "mean_nash_conv".into()),
            ("operator/outcome_unique", "outcome_unique".into()),
            ("operator/outcome_tie", "outcome_tie".into()),
            ("operator/outcome_no_pure_nash", "outcome_no_pure_nash".into()),
            ("operator/outcome_mixed", "outcome_mixed".into()),
        ] {
            assert_series(&tb, &name, tag, &a[&col]);
        }
        // Learning ran, so the curves are not all zeros.
        assert!(a["updates"].iter().sum::<f64>() > 0.0 && a["mean_loss"].iter().any(|l| *l > 0.0) && a["mean_q"].iter().any(|q| *q != 0.0), "{a:?}");
    }
    let returns = csv_columns(&run.join("returns.csv"));
    assert_series(&tb, "sim", "episode/return_agent0", &returns["return_0"]);
    assert_series(&tb, "sim", "episode/return_agent1", &returns["return_1"]);
    assert_series(&tb, "sim", "episode/total_return", &returns["total"]);
    let terms = csv_columns(&run.join("reward_terms.csv"));
    let mut checked = 0;
    for i in 0..2 {
        for term in qvec_scene::REWARD_TERMS {
            assert_series(&tb, "sim", &format!("reward_terms/agent{i}/{term}"), &terms[&format!("agent{i}_{term}")]);
            checked += 1;
        }
    }
    assert_eq!(checked, 8);
    // The terms add up to the returns (each step's terms sum to its reward).
    for e in 0..episodes as usize {
        for i in 0..2 {
            let sum: f64 = qvec_scene::REWARD_TERMS.iter().map(|t| terms[&format!("agent{i}_{t}")][e]).sum();
            assert!((sum - returns[&format!("return_{i}")][e]).abs() < 1e-3, "episode {e} agent {i}: terms {sum} vs return");
        }
    }
}

/// Every scene's URDF, for every arm count with a committed scene: forward kinematics of the
/// joint angles through the parsed URDF puts every body where MuJoCo has it (its `xpos`, `xquat`),
/// along an episode of random joint actions, in process (no DDS).
#[test]
fn every_scenes_urdf_moves_as_mujoco_does() {
    for arms in [2, 3, 4] {
        let cfg = qvec_scene::SceneConfig::for_arms(arms);
        let mut env = qvec_scene::PotLift::new(cfg, 11).unwrap();
        let model = env.robot_model().unwrap().expect("the scene has a robot model");
        let robot = urdf_rs::read_from_string(&model.urdf).unwrap_or_else(|e| panic!("{arms} arms: the URDF does not parse: {e}"));
        assert_eq!(robot.links.len(), env.model().ffi().nbody as usize, "{arms} arms: one link per body");
        env.reset(0).unwrap();
        let mut worst: f64 = 0.0;
        for step in 0..12u64 {
            if step > 0 {
                let joint: Vec<usize> = (0..arms).map(|a| (step as usize * 7 + a * 3) % 4).collect();
                env.step(&joint).unwrap();
            }
            let state = env.robot_state().unwrap();
            let q: BTreeMap<String, f64> = state.joint_names.iter().cloned().zip(state.position.iter().copied()).collect();
            let floating: BTreeMap<String, Pose> = state
                .frames
                .iter()
                .filter(|f| robot.joints.iter().any(|j| j.child.link == f.child && matches!(j.joint_type, urdf_rs::JointType::Floating)))
                .map(|f| (f.child.clone(), Pose::of_parts(f.translation, f.rotation)))
                .collect();
            assert_eq!(floating.len(), 1, "{arms} arms: the pot floats");
            let fk = urdf_poses(&robot, &q, &floating);
            // MuJoCo's own poses of this state: its kinematics on a copy (the simulation's data
            // holds the poses of the last physics step's start).
            let mut kin = env.data().clone();
            kin.kinematics();
            let m = env.model();
            for b in 1..m.ffi().nbody as usize {
                let name = m.id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, b).unwrap();
                let mj = Pose::of_parts(kin.xpos()[b], kin.xquat()[b]);
                let (d, a) = (fk[name].distance(&mj), fk[name].angle_to(&mj));
                assert!(d < 1e-6 && a < 1e-6, "{arms} arms, step {step}: body {name} is {d:.2e} m and {a:.2e} rad from MuJoCo's pose");
                worst = worst.max(d);
            }
        }
        eprintln!("{arms} arms: URDF forward kinematics within {worst:.1e} m of MuJoCo's body positions");
    }
}
