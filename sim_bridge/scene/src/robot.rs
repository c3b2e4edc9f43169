//! The scene as ROS tools see a robot: its URDF, generated from the compiled MuJoCo model, the
//! frames that never move, and per state the joint states and the moving frames (tf).
//!
//! One URDF link per MuJoCo body, named as the body ("world" is the root), and one URDF joint
//! per body: `revolute` (or `continuous` when unlimited) for a hinge, `prismatic` for a slide,
//! `floating` for a free joint (the pot; ROS's robot_state_publisher leaves those to tf, and so
//! do we: its pose is on `/tf`), `fixed` for a body welded to its parent (`{body}_fixed`). The
//! moving joints keep their MuJoCo names, which are the names on `/joint_states`.
//!
//! Geometry is MuJoCo's primitives: boxes, spheres and cylinders as themselves, a capsule as a
//! cylinder and two spheres, the floor plane as a thin box. The geoms MuJoCo draws by default
//! (groups 0-2) are `<visual>`, the geoms that collide `<collision>`. Colours are the geoms'
//! (or their materials'). Masses and inertias are the bodies'. Nothing refers to a file, so the
//! model resolves without a ROS install.
//!
//! The frames come from MuJoCo itself: `/tf` holds each moving body's pose in its parent's, from
//! the body poses (`xpos`, `xquat`) MuJoCo's kinematics computes for the state's joint angles.
//! The URDF is checked against that independently (tests/robot.rs: forward kinematics of the
//! recorded joint angles through the parsed URDF against the recorded tf).

use std::fmt::Write;

use mujoco_rs::prelude::*;
use qvec_core::env::{EnvError, FramePose, RobotState};

/// Joint speed limits for the URDF's `<limit velocity>`, which MJCF does not hold: the UR5e's
/// rating (Universal Robots UR5e technical specification: every joint 180 deg/s) and the
/// Robotiq 2F-85's fastest closing (150 mm/s, over two fingers: 0.075 m/s each).
pub const HINGE_SPEED_LIMIT: f64 = std::f64::consts::PI;
pub const SLIDE_SPEED_LIMIT: f64 = 0.075;

/// A plane MJCF gives size 0 (infinite) is drawn this wide, m.
const INFINITE_PLANE: f64 = 10.0;

fn body_name(model: &MjModel, b: usize) -> String {
    model.id_to_name(MjtObjBase::mjOBJ_BODY, b).filter(|n| !n.is_empty()).map(str::to_string).unwrap_or_else(|| format!("body{b}"))
}

fn joint_name(model: &MjModel, j: usize) -> String {
    model.id_to_name(MjtObjBase::mjOBJ_JOINT, j).filter(|n| !n.is_empty()).map(str::to_string).unwrap_or_else(|| format!("joint{j}"))
}

/// The one joint of body `b`, if any. A body with a ball joint or several joints has no URDF
/// joint that moves it as MuJoCo does: an error naming the body.
fn only_joint(model: &MjModel, b: usize) -> Result<Option<usize>, EnvError> {
    let n = model.body_jntnum()[b];
    if n == 0 {
        return Ok(None);
    }
    let j = model.body_jntadr()[b] as usize;
    if n > 1 {
        return Err(EnvError::new(format!(
            "URDF export: body {:?} has {n} joints; expected at most one (hinge, slide or free) per body",
            body_name(model, b)
        )));
    }
    match model.jnt_type()[j] {
        MjtJoint::mjJNT_BALL => Err(EnvError::new(format!(
            "URDF export: body {:?} has a ball joint {:?}; URDF has none (expected hinge, slide or free)",
            body_name(model, b),
            joint_name(model, j)
        ))),
        MjtJoint::mjJNT_HINGE if model.jnt_pos()[j] != [0.0; 3] => Err(EnvError::new(format!(
            "URDF export: hinge {:?} sits at {:?} in its body's frame; expected the body's origin (pos 0 0 0), where a URDF joint turns its link",
            joint_name(model, j),
            model.jnt_pos()[j]
        ))),
        _ => Ok(Some(j)),
    }
}

/// Hamilton product, quaternions (w, x, y, z).
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn quat_conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// v rotated by the unit quaternion q.
pub fn quat_rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let p = quat_mul(quat_mul(q, [0.0, v[0], v[1], v[2]]), quat_conj(q));
    [p[1], p[2], p[3]]
}

fn axis_angle(axis: [f64; 3], angle: f64) -> [f64; 4] {
    let (s, c) = (angle / 2.0).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

/// URDF's roll, pitch, yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) of a unit
/// quaternion (w, x, y, z), through the rotation matrix so that pitch is exact near +-90 deg.
pub fn quat_to_rpy(q: [f64; 4]) -> [f64; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
    let r00 = 1.0 - 2.0 * (y * y + z * z);
    let r10 = 2.0 * (x * y + w * z);
    let r20 = 2.0 * (x * z - w * y);
    let r21 = 2.0 * (y * z + w * x);
    let r22 = 1.0 - 2.0 * (x * x + y * y);
    let r11 = 1.0 - 2.0 * (x * x + z * z);
    let r12 = 2.0 * (y * z - w * x);
    let pitch = (-r20).atan2((r00 * r00 + r10 * r10).sqrt());
    if (r00 * r00 + r10 * r10).sqrt() > 1e-12 {
        [r21.atan2(r22), pitch, r10.atan2(r00)]
    } else {
        // Gimbal lock: yaw and roll turn about the same axis; all of it goes to roll.
        [(-r12).atan2(r11), pitch, 0.0]
    }
}

fn origin(xyz: [f64; 3], quat: [f64; 4]) -> String {
    let rpy = quat_to_rpy(quat);
    format!(r#"<origin xyz="{} {} {}" rpy="{} {} {}"/>"#, xyz[0], xyz[1], xyz[2], rpy[0], rpy[1], rpy[2])
}

/// The URDF shapes of one geom, each with its pose in the geom's frame.
fn shapes(model: &MjModel, g: usize) -> Result<Vec<([f64; 3], String)>, EnvError> {
    let s = model.geom_size()[g];
    Ok(match model.geom_type()[g] {
        MjtGeomBase::mjGEOM_BOX => vec![([0.0; 3], format!(r#"<box size="{} {} {}"/>"#, 2.0 * s[0], 2.0 * s[1], 2.0 * s[2]))],
        MjtGeomBase::mjGEOM_SPHERE => vec![([0.0; 3], format!(r#"<sphere radius="{}"/>"#, s[0]))],
        MjtGeomBase::mjGEOM_CYLINDER => vec![([0.0; 3], format!(r#"<cylinder radius="{}" length="{}"/>"#, s[0], 2.0 * s[1]))],
        MjtGeomBase::mjGEOM_CAPSULE => vec![
            ([0.0; 3], format!(r#"<cylinder radius="{}" length="{}"/>"#, s[0], 2.0 * s[1])),
            ([0.0, 0.0, s[1]], format!(r#"<sphere radius="{}"/>"#, s[0])),
            ([0.0, 0.0, -s[1]], format!(r#"<sphere radius="{}"/>"#, s[0])),
        ],
        MjtGeomBase::mjGEOM_PLANE => {
            let half = |h: f64| if h > 0.0 { h } else { INFINITE_PLANE / 2.0 };
            vec![([0.0, 0.0, -0.0005], format!(r#"<box size="{} {} 0.001"/>"#, 2.0 * half(s[0]), 2.0 * half(s[1])))]
        }
        other => {
            let name = model.id_to_name(MjtObjBase::mjOBJ_GEOM, g).unwrap_or("");
            return Err(EnvError::new(format!(
                "URDF export: geom {g} {name:?} is a {other:?}; expected a box, sphere, cylinder, capsule or plane"
            )));
        }
    })
}

fn rgba(model: &MjModel, g: usize) -> [f32; 4] {
    match model.geom_matid()[g] {
        m if m >= 0 => model.mat_rgba()[m as usize],
        _ => model.geom_rgba()[g],
    }
}

/// The body's geoms as `<visual>` (drawn by default: groups 0-2) and `<collision>` (colliding)
/// elements.
fn geometry(model: &MjModel, b: usize, out: &mut String) -> Result<(), EnvError> {
    let first = model.body_geomadr()[b];
    if first < 0 {
        return Ok(());
    }
    for g in first as usize..first as usize + model.body_geomnum()[b] as usize {
        let (gp, gq) = (model.geom_pos()[g], model.geom_quat()[g]);
        let visual = model.geom_group()[g] <= 2 && rgba(model, g)[3] > 0.0;
        let collides = model.geom_contype()[g] != 0 || model.geom_conaffinity()[g] != 0;
        for (offset, shape) in shapes(model, g)? {
            let d = quat_rotate(gq, offset);
            let o = origin([gp[0] + d[0], gp[1] + d[1], gp[2] + d[2]], gq);
            if visual {
                let c = rgba(model, g);
                let _ = writeln!(
                    out,
                    r#"    <visual>{o}<geometry>{shape}</geometry><material name="geom{g}"><color rgba="{} {} {} {}"/></material></visual>"#,
                    c[0], c[1], c[2], c[3]
                );
            }
            if collides {
                let _ = writeln!(out, r#"    <collision>{o}<geometry>{shape}</geometry></collision>"#);
            }
        }
    }
    Ok(())
}

/// The force or torque limit of the actuators driving joint `j` (their summed force range, or
/// control range times gear for a limited motor), if any.
fn effort_limit(model: &MjModel, j: usize) -> f64 {
    let mut limit = 0.0;
    for a in 0..model.ffi().nu as usize {
        if model.actuator_trntype()[a] != MjtTrn::mjTRN_JOINT || model.actuator_trnid()[a][0] as usize != j {
            continue;
        }
        let gear = model.actuator_gear()[a][0].abs();
        if model.actuator_forcelimited()[a] {
            let [lo, hi] = model.actuator_forcerange()[a];
            limit += lo.abs().max(hi.abs());
        } else if model.actuator_ctrllimited()[a] {
            let [lo, hi] = model.actuator_ctrlrange()[a];
            limit += gear * lo.abs().max(hi.abs());
        }
    }
    limit
}

/// The URDF of the compiled model, robot name `name`.
pub fn urdf(model: &MjModel, name: &str) -> Result<String, EnvError> {
    let nbody = model.ffi().nbody as usize;
    let mut out = String::new();
    let _ = writeln!(out, r#"<?xml version="1.0"?>"#);
    let _ = writeln!(out, "<!-- Generated by qvec-arms (qvec_scene::robot) from the compiled MuJoCo model {name}. Units m, kg, s, rad. -->");
    let _ = writeln!(out, r#"<robot name="{name}">"#);
    for b in 0..nbody {
        let _ = writeln!(out, r#"  <link name="{}">"#, body_name(model, b));
        let mass = model.body_mass()[b];
        if b > 0 && mass > 0.0 {
            let i = model.body_inertia()[b];
            let _ = writeln!(
                out,
                r#"    <inertial>{}<mass value="{mass}"/><inertia ixx="{}" ixy="0" ixz="0" iyy="{}" iyz="0" izz="{}"/></inertial>"#,
                origin(model.body_ipos()[b], model.body_iquat()[b]),
                i[0],
                i[1],
                i[2]
            );
        }
        geometry(model, b, &mut out)?;
        let _ = writeln!(out, "  </link>");
    }
    for b in 1..nbody {
        let parent = body_name(model, model.body_parentid()[b] as usize);
        let child = body_name(model, b);
        let (p0, q0) = (model.body_pos()[b], model.body_quat()[b]);
        let joint = only_joint(model, b)?;
        let Some(j) = joint else {
            let _ = writeln!(out, r#"  <joint name="{child}_fixed" type="fixed"><parent link="{parent}"/><child link="{child}"/>{}</joint>"#, origin(p0, q0));
            continue;
        };
        let jname = joint_name(model, j);
        let axis = model.jnt_axis()[j];
        let reference = model.qpos0()[model.jnt_qposadr()[j] as usize];
        let limited = model.jnt_limited()[j];
        let [lo, hi] = model.jnt_range()[j];
        let effort = effort_limit(model, j);
        let axis_el = format!(r#"<axis xyz="{} {} {}"/>"#, axis[0], axis[1], axis[2]);
        // MuJoCo moves a body by (q - qpos0) from its model pose; URDF by q from the joint's
        // origin, so the origin takes the model pose moved back by qpos0.
        let line = match model.jnt_type()[j] {
            MjtJoint::mjJNT_HINGE => {
                let o = origin(p0, quat_mul(q0, axis_angle(axis, -reference)));
                if limited {
                    format!(r#"type="revolute">{o}{axis_el}<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{HINGE_SPEED_LIMIT}"/>"#)
                } else {
                    format!(r#"type="continuous">{o}{axis_el}<limit effort="{effort}" velocity="{HINGE_SPEED_LIMIT}"/>"#)
                }
            }
            MjtJoint::mjJNT_SLIDE => {
                let d = quat_rotate(q0, [-axis[0] * reference, -axis[1] * reference, -axis[2] * reference]);
                let o = origin([p0[0] + d[0], p0[1] + d[1], p0[2] + d[2]], q0);
                let (lo, hi) = if limited { (lo, hi) } else { (-1e3, 1e3) };
                format!(r#"type="prismatic">{o}{axis_el}<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{SLIDE_SPEED_LIMIT}"/>"#)
            }
            _ => format!(r#"type="floating">{}"#, origin(p0, q0)),
        };
        let _ = writeln!(out, r#"  <joint name="{jname}" {line}<parent link="{parent}"/><child link="{child}"/></joint>"#);
    }
    let _ = writeln!(out, "</robot>");
    Ok(out)
}

/// The frames welded to their parent (`/tf_static`): each joint-less body in its parent's.
pub fn fixed_frames(model: &MjModel) -> Result<Vec<FramePose>, EnvError> {
    let mut v = Vec::new();
    for b in 1..model.ffi().nbody as usize {
        if only_joint(model, b)?.is_none() {
            v.push(FramePose {
                parent: body_name(model, model.body_parentid()[b] as usize),
                child: body_name(model, b),
                translation: model.body_pos()[b],
                rotation: model.body_quat()[b],
            });
        }
    }
    Ok(v)
}

/// The state of `kin`, whose body poses MuJoCo's kinematics computed for its joint angles:
/// every hinge and slide (position and velocity) and every moving body's pose in its parent's.
pub fn state(kin: &MjData<std::sync::Arc<MjModel>>) -> RobotState {
    let model = kin.model();
    let mut s = RobotState::default();
    for j in 0..model.ffi().njnt as usize {
        if matches!(model.jnt_type()[j], MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE) {
            s.joint_names.push(joint_name(model, j));
            s.position.push(kin.qpos()[model.jnt_qposadr()[j] as usize]);
            s.velocity.push(kin.qvel()[model.jnt_dofadr()[j] as usize]);
        }
    }
    let (xpos, xquat) = (kin.xpos(), kin.xquat());
    for b in 1..model.ffi().nbody as usize {
        if model.body_jntnum()[b] == 0 {
            continue;
        }
        let p = model.body_parentid()[b] as usize;
        let inv = quat_conj(xquat[p]);
        let d = [xpos[b][0] - xpos[p][0], xpos[b][1] - xpos[p][1], xpos[b][2] - xpos[p][2]];
        s.frames.push(FramePose {
            parent: body_name(model, p),
            child: body_name(model, b),
            translation: quat_rotate(inv, d),
            rotation: quat_mul(inv, xquat[b]),
        });
    }
    s
}
