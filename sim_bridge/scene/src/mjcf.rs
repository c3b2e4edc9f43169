//! The MJCF of the pot lift for n arms, generated from one template: the arm is
//! `assets/ur5e_2f85.xml`, attached n times with MuJoCo's `<attach prefix=...>`; the table,
//! the pot with its n handles, the cameras and the `grasp` keyframe are written here from the
//! numbers of the two-arm scene (`assets/two_arm_lift.xml`, which stays the n = 2 scene).
//!
//! The geometry is the two-arm scene's turned about the pot: arm k's base stands at radius
//! [`ARM_RADIUS`] at angle phi_k = -90 deg + k 360/n deg (arm 0 where the two-arm scene's left
//! arm stands), facing the pot (mount yaw phi_k + 180 deg), and grips a handle bar at radius
//! [`HANDLE_RADIUS`] at the same angle. Every arm-handle pair is the two-arm scene's left pair
//! turned by phi_k + 90 deg, so the grasp keyframe's joint angles are the same for every arm and
//! every n (the two-arm scene's right arm is its left turned by 180 deg, with the same angles).
//!
//! `qvec scene-mjcf --arms N` prints a scene; the committed `assets/three_arm_lift.xml` and
//! `assets/four_arm_lift.xml` are that output, and a test keeps them so.

use std::f64::consts::PI;
use std::fmt::Write;

use qvec_core::env::EnvError;

/// The joint-2 soft limit of the scenes of more than two arms, rad (two arms: 0.45). A lone
/// arm tilts the pot about the line through the other handles, which is closer to it than the
/// other handle of two arms (0.24 m instead of 0.32 m for three): at 0.45 rad it tilted the pot
/// 43 deg and lost a grasp in 3 of 6 seeds at its soft limit (`cargo run --example lone_lift
/// -- 3 0.45`), at 0.35 rad 32 deg (the two-arm scene's lone lift: 30 deg) and none.
pub const N_ARM_MAX_TRAVEL: f64 = 0.35;

/// The grip force of the scenes of more than two arms, N per finger (two arms: the arm file's
/// 30 N). A lone lifter tilts the pot about its own handle bar, which then turns between the
/// flat pads. At 30 N the square bar pushed a pad off at 22-29 deg of tilt, for two control
/// steps (a slip) in 4 of 3,000 lone lifts over 1,000 seeds and for one step in others; at 45 N
/// every grasp held in all 3,000, and no pad left its bar at those seeds. More friction on the
/// bars (1.5 and 2 instead of 1) did not stop it (`cargo run -p qvec-scene --example lone_lift`,
/// docs/three-arms.md).
pub const N_ARM_GRIP_FORCE: f64 = 45.0;


/// Arm counts the generator writes (more arms leave too little rim for the handles on a pot
/// of this size; nothing else limits n).
pub const ARM_COUNTS: std::ops::RangeInclusive<usize> = 3..=6;

/// The arm bases' distance from the pot's axis, m (two-arm scene: y = -/+0.56).
pub const ARM_RADIUS: f64 = 0.56;
/// The close camera's distance from the pot's axis, m (the two-arm scene's `close`).
pub const CLOSE_CAMERA_DISTANCE: f64 = 1.0;
/// Height of the arm bases, m.
pub const ARM_BASE_Z: f64 = 0.912;
/// The gripped bars' distance from the pot's axis, m (two-arm scene: y = -/+0.16).
pub const HANDLE_RADIUS: f64 = 0.16;
/// The pot's mass, kg: robosuite's pot (1.21 kg; the two-arm scene's 1.20 kg), the same pot for
/// every n, so that each of n arms carries 1/n of it.
pub const POT_MASS: f64 = 1.20;
/// The arm joint angles of the grasp keyframe: the two-arm scene's (pan, lift, elbow, wrist
/// 1-3), solved there by damped least squares from robosuite's default UR5e pose.
pub const GRASP_ANGLES: [f64; 6] = [-0.34160523, -1.44427269, 2.40819657, -2.53472021, -1.57079633, -1.91240156];
/// Finger opening at the grasp, m (each pad's face on the 20 mm bar).
pub const GRASP_FINGER: f64 = 0.0325;

/// The agents' arm names, in agent order: the prefixes of the arm's bodies, joints and
/// actuators in the MJCF and of the scene's per-arm diagnostics. Two arms keep the paper's
/// "left" and "right"; n arms are "arm0" ... "arm{n-1}", arm 0 where "left" stands.
pub fn arm_names(n: usize) -> Vec<String> {
    if n == 2 {
        vec!["left".into(), "right".into()]
    } else {
        (0..n).map(|k| format!("arm{k}")).collect()
    }
}

/// The repository file of the n-arm scene.
pub fn scene_file(n: usize) -> Result<&'static str, EnvError> {
    match n {
        2 => Ok("assets/two_arm_lift.xml"),
        3 => Ok("assets/three_arm_lift.xml"),
        4 => Ok("assets/four_arm_lift.xml"),
        5 => Ok("assets/five_arm_lift.xml"),
        6 => Ok("assets/six_arm_lift.xml"),
        _ => Err(EnvError::new(format!(
            "a pot-lift scene for {n} arms: expected 2 (assets/two_arm_lift.xml) or {}..={} (generated)",
            ARM_COUNTS.start(),
            ARM_COUNTS.end()
        ))),
    }
}

/// The scene's name (its MJCF model name and [`qvec_core::env::EnvSpec::name`]).
pub fn scene_name(n: usize) -> String {
    match n {
        2..=6 => format!("{}_arm_lift", ["two", "three", "four", "five", "six"][n - 2]),
        _ => format!("{n}_arm_lift"),
    }
}

/// Angle of arm k of n around the pot, rad.
pub fn arm_angle(n: usize, k: usize) -> f64 {
    -PI / 2.0 + 2.0 * PI * k as f64 / n as f64
}

/// The pot's radius for n handles, m: the two-arm scene's 0.07 m (robosuite's 0.14 m pot) while
/// n handle loops (0.11 m wide each) leave at least 3 cm of rim between them, else just enough.
pub fn pot_radius(n: usize) -> f64 {
    let needed = n as f64 * (0.11 + 0.03) / (2.0 * PI);
    (needed * 200.0).ceil().max(14.0) / 200.0
}

fn f(x: f64) -> String {
    // Nine decimals (the two-arm scene's angles carry eight), trailing zeros cut, no "-0".
    let s = format!("{:.9}", x);
    let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

fn v3(a: f64, b: f64, c: f64) -> String {
    format!("{} {} {}", f(a), f(b), f(c))
}

/// Wall segments of the round pot.
const WALLS: usize = 16;
const WALL_HALF_THICK: f64 = 0.005;
const WALL_HALF_HEIGHT: f64 = 0.065;
const BASE_HALF_THICK: f64 = 0.005;
/// Handle loop: gripped bar 0.11 m long, 20 x 20 mm, side bars at +-0.045 m out to 0.17 m.
const BAR_HALF_LEN: f64 = 0.055;
const BAR_HALF: f64 = 0.01;
const SIDE_OFFSET: f64 = 0.045;
const LOOP_OUTER: f64 = 0.17;
/// Height of the handles above the pot's centre, m (level with the rim, as in the two-arm pot).
const HANDLE_Z: f64 = 0.06;

/// The pot's dimensions for n arms, m, and the density that gives it [`POT_MASS`].
struct Pot {
    radius: f64,
    /// Half side of the collision base: the largest square inside the pot's round base.
    base_half: f64,
    wall_half_w: f64,
    side_half: f64,
    side_mid: f64,
    density: f64,
}

impl Pot {
    fn new(n: usize) -> Pot {
        let r = pot_radius(n);
        let base_half = f64::floor(r / 2f64.sqrt() * 1000.0) / 1000.0;
        let wall_half_w = (r - WALL_HALF_THICK) * (PI / WALLS as f64).tan() + WALL_HALF_THICK;
        let side_half = (LOOP_OUTER - r) / 2.0;
        let side_mid = (LOOP_OUTER + r) / 2.0;
        // Base, walls and handle loops, boxes as MuJoCo sums them.
        let volume = 8.0 * base_half * base_half * BASE_HALF_THICK
            + WALLS as f64 * 8.0 * wall_half_w * WALL_HALF_THICK * WALL_HALF_HEIGHT
            + n as f64 * 8.0 * (BAR_HALF_LEN * BAR_HALF * BAR_HALF + 2.0 * BAR_HALF * side_half * BAR_HALF);
        Pot { radius: r, base_half, wall_half_w, side_half, side_mid, density: POT_MASS / volume }
    }
}

/// The MJCF of the n-arm scene (n in [`ARM_COUNTS`]).
pub fn scene(n: usize) -> Result<String, EnvError> {
    if !ARM_COUNTS.contains(&n) {
        return Err(EnvError::new(format!(
            "the scene generator writes {}..={} arms, got {n} (two arms: assets/two_arm_lift.xml)",
            ARM_COUNTS.start(),
            ARM_COUNTS.end()
        )));
    }
    let pot = Pot::new(n);
    let mut s = String::new();
    header_comment(&mut s, n, &pot);
    options_assets_defaults(&mut s, n, &pot);
    world_fixed(&mut s, n);
    pot_body(&mut s, n, &pot);
    arm_mounts(&mut s, n);
    keyframe(&mut s, n);
    Ok(s)
}

/// What the scene is and where its numbers come from (the file's leading comment).
fn header_comment(w: &mut String, n: usize, pot: &Pot) {
    let r = pot.radius;
    let _ = writeln!(w, "<!--");
    let _ = writeln!(w, "  {n} UR5e arms lifting one pot: the two-arm scene (assets/two_arm_lift.xml) generalised to n arms");
    let _ = writeln!(w, "  around a round table. GENERATED by `qvec scene-mjcf --arms {n}` (qvec_scene::mjcf); do not edit by hand.");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  Arm k (agent k, prefix \"arm{{k}}_\") stands at radius {} m, angle -90 + k * {} deg, base at z = {} m,", f(ARM_RADIUS), f(360.0 / n as f64), f(ARM_BASE_Z));
    let _ = writeln!(w, "  facing the pot; arm0 stands where the two-arm scene's left arm does. Its handle bar is at radius");
    let _ = writeln!(w, "  {} m at the same angle, so every arm-handle pair is the two-arm scene's left pair turned about the", f(HANDLE_RADIUS));
    let _ = writeln!(w, "  pot, and the grasp keyframe's joint angles are the two-arm scene's for every arm.");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  Pot: round, radius {} m, rim 0.14 m above the base as the two-arm pot; {} kg in all (robosuite's pot,", f(r), f(POT_MASS));
    let _ = writeln!(w, "  1.21 kg, as the two-arm scene), the density chosen for that mass. Friction, contact parameters");
    let _ = writeln!(w, "  and handle bars as the two-arm scene (pads and handles as robosuite's). Collision: a square base");
    let _ = writeln!(w, "  inside the round one rests on the table (box-box: a stable 4-point face contact) and the walls");
    let _ = writeln!(w, "  catch a dropped pot (bit 1); the pads touch only the gripped bars (bit 2). The table's round top");
    let _ = writeln!(w, "  is drawn; a square slab inside it, level with it, collides (group 3, not drawn).");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  Set when the scene is loaded (qvec_scene::config::SceneConfig::for_arms), not here: the joint-2 soft");
    let _ = writeln!(w, "  limit ({} rad) and the grip force, {} N per finger instead of the arm file's 30 N (the 2F-85's force", f(N_ARM_MAX_TRAVEL), f(N_ARM_GRIP_FORCE));
    let _ = writeln!(w, "  is a command setting, 20-235 N): at 30 N a lone lifter's pad left its bar for two control steps in");
    let _ = writeln!(w, "  4 of 3,000 lone lifts (docs/three-arms.md). Opened directly in MuJoCo, the fingers grip with 30 N.");
    let _ = writeln!(w, "-->");
}

/// The solver options, the assets, the visual settings and the pot's default classes.
fn options_assets_defaults(w: &mut String, n: usize, pot: &Pot) {
    let density = pot.density;
    let _ = writeln!(w, "<mujoco model=\"{}\">", scene_name(n));
    let _ = writeln!(w, "  <compiler angle=\"radian\" autolimits=\"true\"/>");
    let _ = writeln!(w, "  <!-- The two-arm scene's solver settings (see its comment). -->");
    let _ = writeln!(w, "  <option timestep=\"0.002\" iterations=\"100\" ls_iterations=\"50\" integrator=\"implicitfast\"");
    let _ = writeln!(w, "          cone=\"elliptic\" impratio=\"10\"/>");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  <asset>");
    let _ = writeln!(w, "    <model name=\"arm\" file=\"ur5e_2f85.xml\"/>");
    let _ = writeln!(w, "    <texture name=\"grid\" type=\"2d\" builtin=\"checker\" width=\"256\" height=\"256\"");
    let _ = writeln!(w, "             rgb1=\"0.3 0.33 0.36\" rgb2=\"0.25 0.28 0.31\"/>");
    let _ = writeln!(w, "    <material name=\"floor\" texture=\"grid\" texrepeat=\"8 8\"/>");
    let _ = writeln!(w, "  </asset>");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  <visual>");
    let _ = writeln!(w, "    <headlight ambient=\"0.4 0.4 0.4\" diffuse=\"0.6 0.6 0.6\"/>");
    let _ = writeln!(w, "    <global offwidth=\"1280\" offheight=\"960\"/>");
    let _ = writeln!(w, "  </visual>");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "  <default>");
    let _ = writeln!(w, "    <default class=\"pot\">");
    let _ = writeln!(w, "      <geom type=\"box\" density=\"{}\" contype=\"0\" conaffinity=\"0\" rgba=\"0.75 0.45 0.2 1\"", f(density.round()));
    let _ = writeln!(w, "            friction=\"1 0.005 0.0001\"/>");
    let _ = writeln!(w, "      <default class=\"handle\">");
    let _ = writeln!(w, "        <geom type=\"box\" size=\"{}\" contype=\"0\" conaffinity=\"2\" condim=\"3\"", v3(BAR_HALF_LEN, BAR_HALF, BAR_HALF));
    let _ = writeln!(w, "              solref=\"0.004 1\" solimp=\"0.95 0.99 0.001\" rgba=\"0.3 0.5 0.8 1\"/>");
    let _ = writeln!(w, "      </default>");
    let _ = writeln!(w, "      <default class=\"pot_visual\">");
    let _ = writeln!(w, "        <geom type=\"cylinder\" mass=\"0\" contype=\"0\" conaffinity=\"0\"/>");
    let _ = writeln!(w, "      </default>");
    let _ = writeln!(w, "    </default>");
    let _ = writeln!(w, "  </default>");
    let _ = writeln!(w, "");
}

/// Light, cameras, floor and table.
fn world_fixed(w: &mut String, n: usize) {
    let _ = writeln!(w, "  <worldbody>");
    let _ = writeln!(w, "    <light pos=\"0 0 3\" dir=\"0 0 -1\" directional=\"true\"/>");
    let _ = writeln!(w, "    <!-- Cameras draw only. front: as the two-arm scene's; close: the pot and the grippers from 1 m,");
    let _ = writeln!(w, "         as the two-arm scene's close camera but from between arm0 and arm1, where no arm is in");
    let _ = writeln!(w, "         the way; top: straight down from 2.6 m, every arm in view (arm0 at the bottom of the");
    let _ = writeln!(w, "         image); side: from a corner, shows the tilt. -->");
    let _ = writeln!(w, "    <camera name=\"front\" pos=\"2.1 0 1.75\" xyaxes=\"0 1 0 -0.45 0 1\"/>");
    let theta = arm_angle(n, 0) + PI / n as f64;
    let (st, ct) = theta.sin_cos();
    let _ = writeln!(
        w,
        "    <camera name=\"close\" pos=\"{:.6} {:.6} 1.22\" xyaxes=\"{:.6} {:.6} 0 {:.6} {:.6} 1\"/>",
        CLOSE_CAMERA_DISTANCE * ct,
        CLOSE_CAMERA_DISTANCE * st,
        -st,
        ct,
        -0.25 * ct,
        -0.25 * st
    );
    let _ = writeln!(w, "    <camera name=\"top\" pos=\"0 0 2.6\" xyaxes=\"1 0 0 0 1 0\"/>");
    let _ = writeln!(w, "    <camera name=\"side\" pos=\"1.1 -1.3 1.4\" xyaxes=\"0.76 0.65 0 -0.3 0.35 1\"/>");
    let _ = writeln!(w, "    <geom name=\"floor\" type=\"plane\" size=\"3 3 0.1\" material=\"floor\" contype=\"1\" conaffinity=\"0\"/>");
    let _ = writeln!(w, "");
    let _ = writeln!(w, "    <!-- Table: round top of radius 0.4 m at 0.80 m (the two-arm table's half side); the square slab");
    let _ = writeln!(w, "         inside it is what the pot base rests on. -->");
    let _ = writeln!(w, "    <body name=\"table\">");
    let _ = writeln!(w, "      <geom name=\"table_top\" type=\"box\" size=\"0.28 0.28 0.025\" pos=\"0 0 0.775\" contype=\"1\"");
    let _ = writeln!(w, "            conaffinity=\"0\" friction=\"1 0.005 0.0001\" group=\"3\" rgba=\"0.55 0.4 0.3 1\"/>");
    let _ = writeln!(w, "      <geom type=\"cylinder\" size=\"0.4 0.025\" pos=\"0 0 0.775\" contype=\"0\" conaffinity=\"0\" rgba=\"0.55 0.4 0.3 1\"/>");
    let _ = writeln!(w, "      <geom type=\"cylinder\" size=\"0.04 0.375\" pos=\"0 0 0.375\" contype=\"0\" conaffinity=\"0\"/>");
    let _ = writeln!(w, "    </body>");
    let _ = writeln!(w, "");
}

/// The pot: base, walls and one handle loop per arm.
fn pot_body(w: &mut String, n: usize, pot: &Pot) {
    let (r, base_half, wall_half_w, side_half, side_mid) = (pot.radius, pot.base_half, pot.wall_half_w, pot.side_half, pot.side_mid);
    let names = arm_names(n);
    let _ = writeln!(w, "    <!-- Pot: centre 0.07 m above the table; walls {WALLS} segments. -->");
    let _ = writeln!(w, "    <body name=\"pot\" pos=\"0 0 0.87\" childclass=\"pot\">");
    let _ = writeln!(w, "      <freejoint name=\"pot\"/>");
    let _ = writeln!(w, "      <geom name=\"pot_base\" size=\"{}\" pos=\"0 0 -0.065\" conaffinity=\"1\"/>", v3(base_half, base_half, BASE_HALF_THICK));
    let _ = writeln!(w, "      <geom class=\"pot_visual\" size=\"{} {}\" pos=\"0 0 -0.065\"/>", f(r), f(BASE_HALF_THICK));
    for k in 0..WALLS {
        let a = 2.0 * PI * (k as f64 + 0.5) / WALLS as f64;
        let rr = r - WALL_HALF_THICK;
        let _ = writeln!(
            w,
            "      <geom size=\"{}\" pos=\"{}\" euler=\"0 0 {}\" conaffinity=\"1\"/>",
            v3(wall_half_w, WALL_HALF_THICK, WALL_HALF_HEIGHT),
            v3(rr * a.cos(), rr * a.sin(), 0.005),
            f(a + PI / 2.0)
        );
    }
    let _ = writeln!(w, "      <!-- Handle loops: gripped bar at {} m, side bars from the wall out to {} m, top level with the rim. -->", f(HANDLE_RADIUS), f(LOOP_OUTER));
    for (k, name) in names.iter().enumerate() {
        let phi = arm_angle(n, k);
        let (c, sn) = (phi.cos(), phi.sin());
        let yaw = f(phi + PI / 2.0);
        let _ = writeln!(w, "      <geom name=\"handle_{name}\" class=\"handle\" pos=\"{}\" euler=\"0 0 {yaw}\"/>", v3(HANDLE_RADIUS * c, HANDLE_RADIUS * sn, HANDLE_Z));
        for side in [1.0, -1.0] {
            // Tangential offset: the bar's long axis, (-sin phi, cos phi).
            let (x, y) = (side_mid * c - side * SIDE_OFFSET * sn, side_mid * sn + side * SIDE_OFFSET * c);
            let _ = writeln!(w, "      <geom size=\"{}\" pos=\"{}\" euler=\"0 0 {yaw}\"/>", v3(BAR_HALF, side_half, BAR_HALF), v3(x, y, HANDLE_Z));
        }
        let _ = writeln!(w, "      <site name=\"handle_{name}\" pos=\"{}\" size=\"0.006\" rgba=\"0 1 0 0.6\"/>", v3(0.155 * c, 0.155 * sn, HANDLE_Z));
    }
    let _ = writeln!(w, "    </body>");
    let _ = writeln!(w, "");
}

/// Every arm's mount, the arm file attached under its prefix.
fn arm_mounts(w: &mut String, n: usize) {
    let names = arm_names(n);
    for (k, name) in names.iter().enumerate() {
        let phi = arm_angle(n, k);
        let _ = writeln!(
            w,
            "    <body name=\"{name}_mount\" pos=\"{}\" euler=\"0 0 {}\">",
            v3(ARM_RADIUS * phi.cos(), ARM_RADIUS * phi.sin(), ARM_BASE_Z),
            f(phi + PI)
        );
        let _ = writeln!(w, "      <attach model=\"arm\" body=\"base\" prefix=\"{name}_\"/>");
        let _ = writeln!(w, "    </body>");
    }
    let _ = writeln!(w, "  </worldbody>");
    let _ = writeln!(w, "");
}

/// The "grasp" keyframe.
fn keyframe(w: &mut String, n: usize) {
    let _ = writeln!(w, "  <keyframe>");
    let _ = writeln!(w, "    <!-- \"grasp\": pot at rest on the table, every arm at the two-arm scene's grasp angles, fingers on");
    let _ = writeln!(w, "         the bars, finger servos commanded past closed. qpos: pot, then per arm pan, lift, elbow,");
    let _ = writeln!(w, "         wrist 1-3, finger a, b. -->");
    let arm_q = GRASP_ANGLES.iter().map(|&x| f(x)).chain([f(GRASP_FINGER), f(GRASP_FINGER)]).collect::<Vec<_>>().join(" ");
    let _ = writeln!(w, "    <key name=\"grasp\"");
    let _ = write!(w, "         qpos=\"0 0 0.87 1 0 0 0");
    for _ in 0..n {
        let _ = write!(w, "\n               {arm_q}");
    }
    let _ = writeln!(w, "\"");
    let ctrl = vec!["0 0 0 0 0 0 0.1 0.1"; n].join(" ");
    let _ = writeln!(w, "         ctrl=\"{ctrl}\"/>");
    let _ = writeln!(w, "  </keyframe>");
    let _ = writeln!(w, "</mujoco>");
}
