//! The humanoid role map on real files and on synthetic rigs of the conventions in
//! docs/design.md §3. Every test asserts joints by name and prints the map.
use glam::{Quat, Vec3};
use viswarp_engine::rig::roles::{find_roles, Role, RoleError, RoleMap, Side};
use viswarp_engine::rig::{Skeleton, Transform};
use viswarp_engine::scene::builtin::FILES;
use viswarp_engine::scene::import::import_gltf;

const L: Side = Side::Left;
const R: Side = Side::Right;

fn name_of(skel: &Skeleton, j: Option<usize>) -> Option<&str> {
    j.map(|j| skel.names[j].as_str())
}

/// Asserts that `role` is held by the joint named `expected` (`None`: by no joint), and
/// that `role_of` agrees.
fn check(skel: &Skeleton, map: &RoleMap, role: Role, expected: Option<&str>) {
    let got = map.joint(role);
    assert_eq!(name_of(skel, got), expected, "{role}");
    if let Some(j) = got {
        if !matches!(role, Role::Spine | Role::Neck) {
            assert_eq!(map.role_of(j), Some(role), "role_of({})", skel.names[j]);
        }
    }
}

fn chain<'a>(skel: &'a Skeleton, js: &[usize]) -> Vec<&'a str> {
    js.iter().map(|&j| skel.names[j].as_str()).collect()
}

struct Expect<'a> {
    hips: &'a str,
    spine: &'a [&'a str],
    neck: &'a [&'a str],
    head: &'a str,
    /// clavicle, upper arm, forearm, hand per side.
    arms: [(Option<&'a str>, &'a str, &'a str, &'a str); 2],
    /// upper leg, lower leg, foot per side.
    legs: [Option<(&'a str, &'a str, Option<&'a str>)>; 2],
}

fn check_all(skel: &Skeleton, map: &RoleMap, e: &Expect) {
    check(skel, map, Role::Hips, Some(e.hips));
    assert_eq!(chain(skel, &map.spine), e.spine, "spine");
    assert_eq!(chain(skel, &map.neck), e.neck, "neck");
    check(skel, map, Role::Head, Some(e.head));
    for side in [L, R] {
        let (c, u, f, h) = e.arms[side.index()];
        check(skel, map, Role::Clavicle(side), c);
        check(skel, map, Role::UpperArm(side), Some(u));
        check(skel, map, Role::Forearm(side), Some(f));
        check(skel, map, Role::Hand(side), Some(h));
        match e.legs[side.index()] {
            Some((u, l, f)) => {
                check(skel, map, Role::UpperLeg(side), Some(u));
                check(skel, map, Role::LowerLeg(side), Some(l));
                check(skel, map, Role::Foot(side), f);
            }
            None => assert_eq!(map.legs[side.index()], None, "{side:?} leg"),
        }
    }
    for &j in &map.spine {
        assert_eq!(map.role_of(j), Some(Role::Spine));
    }
    for &j in &map.neck {
        assert_eq!(map.role_of(j), Some(Role::Neck));
    }
    // No joint holds two roles.
    let mut js: Vec<usize> = map.assignments().iter().map(|&(j, _)| j).collect();
    let n = js.len();
    js.sort_unstable();
    js.dedup();
    assert_eq!(js.len(), n, "a joint holds two roles");
}

use crate::shared;

#[test]
fn roles_builtin_character() {
    let file = FILES.iter().find(|f| f.name == "character.glb").unwrap();
    let asset = import_gltf(file.bytes).unwrap();
    let skel = &asset.skeleton;
    let map = find_roles(skel, Some(&asset.skin_joints), &[]).unwrap();
    println!("{}", map.describe(skel));
    check_all(
        skel,
        &map,
        &Expect {
            hips: "hips",
            spine: &["spine_01", "spine_02", "spine_03"],
            neck: &["neck"],
            head: "head",
            arms: [
                (Some("clavicle_l"), "upper_arm_l", "forearm_l", "hand_l"),
                (Some("clavicle_r"), "upper_arm_r", "forearm_r", "hand_r"),
            ],
            legs: [
                Some(("thigh_l", "calf_l", Some("foot_l"))),
                Some(("thigh_r", "calf_r", Some("foot_r"))),
            ],
        },
    );
    assert_eq!(map.chest(), skel.find("spine_03").unwrap());
    // The glTF convention: up +Y, left +X, facing +Z.
    let frame = map.body_frame(skel);
    assert!(frame.up.abs_diff_eq(Vec3::Y, 1e-4), "{frame:?}");
    assert!(frame.left.abs_diff_eq(Vec3::X, 1e-4), "{frame:?}");
    assert!(frame.forward.abs_diff_eq(Vec3::Z, 1e-4), "{frame:?}");
    // Without candidates the mesh nodes and the `character` root take no role.
    let all = find_roles(skel, None, &[]).unwrap();
    assert_eq!(all, map);
}

#[test]
fn roles_robot_expressive() {
    let Some(bytes) = shared("robotexpressive-quaternius-cc0/RobotExpressive.glb") else {
        return;
    };
    let asset = import_gltf(&bytes).unwrap();
    let skel = &asset.skeleton;
    let map = find_roles(skel, Some(&asset.skin_joints), &[]).unwrap();
    println!("skin joints:\n{}", map.describe(skel));
    // Body carries the legs and a rigid `Torso` node, Hips → Abdomen → Torso_1 carries the
    // arms and head; the three palm bones share the wrist (the middle one is the hand);
    // the feet are IK targets hanging off the root, so the legs end at the knee chain.
    let expect = Expect {
        hips: "Hips",
        spine: &["Abdomen", "Torso_1"],
        neck: &["Neck"],
        head: "Head",
        arms: [
            (Some("ShoulderL"), "UpperArmL", "LowerArmL", "Palm2L"),
            (Some("ShoulderR"), "UpperArmR", "LowerArmR", "Palm2R"),
        ],
        legs: [
            Some(("UpperLegL", "LowerLegL", None)),
            Some(("UpperLegR", "LowerLegR", None)),
        ],
    };
    check_all(skel, &map, &expect);
    // Left is +X in the glTF frame.
    let frame = map.body_frame(skel);
    assert!(frame.left.x > 0.9, "{frame:?}");

    // Every node as a candidate: the rigid mesh nodes (`ArmL`, `Torso_2`, `HandL_1`…)
    // and the helper leaves change nothing above the knees.
    let all = find_roles(skel, None, &[]).unwrap();
    println!("all nodes:\n{}", all.describe(skel));
    assert_eq!(all.hips, map.hips);
    assert_eq!(all.spine, map.spine);
    assert_eq!(all.neck, map.neck);
    assert_eq!(all.head, map.head);
    assert_eq!(all.arms, map.arms);
    for side in [L, R] {
        let (a, b) = (
            all.legs[side.index()].unwrap(),
            map.legs[side.index()].unwrap(),
        );
        assert_eq!((a.upper_leg, a.lower_leg), (b.upper_leg, b.lower_leg));
    }
}

#[test]
fn roles_cesium_man() {
    let Some(bytes) = shared("cesiumman-khronos-ccby/CesiumMan.glb") else {
        return;
    };
    let asset = import_gltf(&bytes).unwrap();
    let skel = &asset.skeleton;
    let map = find_roles(skel, Some(&asset.skin_joints), &[]).unwrap();
    println!("{}", map.describe(skel));
    check_all(
        skel,
        &map,
        &Expect {
            hips: "Skeleton_torso_joint_1",
            spine: &["Skeleton_torso_joint_2", "torso_joint_3"],
            neck: &["Skeleton_neck_joint_1"],
            head: "Skeleton_neck_joint_2",
            arms: [
                (
                    None,
                    "Skeleton_arm_joint_L__4_",
                    "Skeleton_arm_joint_L__3_",
                    "Skeleton_arm_joint_L__2_",
                ),
                (
                    None,
                    "Skeleton_arm_joint_R",
                    "Skeleton_arm_joint_R__2_",
                    "Skeleton_arm_joint_R__3_",
                ),
            ],
            legs: [
                Some(("leg_joint_L_1", "leg_joint_L_2", Some("leg_joint_L_3"))),
                Some(("leg_joint_R_1", "leg_joint_R_2", Some("leg_joint_R_3"))),
            ],
        },
    );
    // The Z_UP root rotates the rig: the body frame is measured after it.
    let frame = map.body_frame(skel);
    assert!(frame.up.y > 0.95 && frame.left.x > 0.9, "{frame:?}");
}

// ---------------------------------------------------------------------------------
// Synthetic rigs (centimetres, Y-up, T-pose, facing +Z: the character's left is +X)

/// (name, parent, offset from the parent); right-side joints are generated by mirroring
/// every joint whose name holds `{S}` / `{s}` (`Left`/`L` on +X, `Right`/`R` on −X).
fn rig(joints: &[(&str, Option<&str>, [f32; 3])]) -> Skeleton {
    let mut skel = Skeleton::default();
    let mut add = |name: String, parent: Option<String>, off: Vec3| {
        let p = parent.map(|p| skel.find(&p).unwrap_or_else(|| panic!("no parent {p}")));
        skel.names.push(name);
        skel.parents.push(p);
        skel.rest.push(Transform {
            translation: off,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        });
    };
    let sided = |s: &str, left: bool| {
        s.replace("{S}", if left { "Left" } else { "Right" })
            .replace("{s}", if left { "L" } else { "R" })
    };
    for &(name, parent, off) in joints {
        let off = Vec3::from(off);
        if name.contains('{') {
            for left in [true, false] {
                let o = if left {
                    off
                } else {
                    off * Vec3::new(-1.0, 1.0, 1.0)
                };
                add(sided(name, left), parent.map(|p| sided(p, left)), o);
            }
        } else {
            add(name.to_owned(), parent.map(str::to_owned), off);
        }
    }
    skel
}

fn mixamo() -> Skeleton {
    rig(&[
        ("mixamorig:Hips", None, [0.0, 100.0, 0.0]),
        ("mixamorig:Spine", Some("mixamorig:Hips"), [0.0, 10.0, 0.0]),
        (
            "mixamorig:Spine1",
            Some("mixamorig:Spine"),
            [0.0, 12.0, 0.0],
        ),
        (
            "mixamorig:Spine2",
            Some("mixamorig:Spine1"),
            [0.0, 13.0, 0.0],
        ),
        ("mixamorig:Neck", Some("mixamorig:Spine2"), [0.0, 16.0, 0.0]),
        ("mixamorig:Head", Some("mixamorig:Neck"), [0.0, 10.0, 2.0]),
        (
            "mixamorig:HeadTop_End",
            Some("mixamorig:Head"),
            [0.0, 18.0, 0.0],
        ),
        (
            "mixamorig:{S}Shoulder",
            Some("mixamorig:Spine2"),
            [6.0, 10.0, 0.0],
        ),
        (
            "mixamorig:{S}Arm",
            Some("mixamorig:{S}Shoulder"),
            [12.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}ForeArm",
            Some("mixamorig:{S}Arm"),
            [28.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}Hand",
            Some("mixamorig:{S}ForeArm"),
            [26.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandThumb1",
            Some("mixamorig:{S}Hand"),
            [3.0, -1.0, 3.0],
        ),
        (
            "mixamorig:{S}HandThumb2",
            Some("mixamorig:{S}HandThumb1"),
            [3.0, 0.0, 1.0],
        ),
        (
            "mixamorig:{S}HandThumb3",
            Some("mixamorig:{S}HandThumb2"),
            [2.5, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandIndex1",
            Some("mixamorig:{S}Hand"),
            [9.0, 0.0, 2.0],
        ),
        (
            "mixamorig:{S}HandIndex2",
            Some("mixamorig:{S}HandIndex1"),
            [3.5, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandIndex3",
            Some("mixamorig:{S}HandIndex2"),
            [2.5, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandIndex4",
            Some("mixamorig:{S}HandIndex3"),
            [2.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandMiddle1",
            Some("mixamorig:{S}Hand"),
            [9.5, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandMiddle2",
            Some("mixamorig:{S}HandMiddle1"),
            [4.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandMiddle3",
            Some("mixamorig:{S}HandMiddle2"),
            [3.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}HandMiddle4",
            Some("mixamorig:{S}HandMiddle3"),
            [2.0, 0.0, 0.0],
        ),
        (
            "mixamorig:{S}UpLeg",
            Some("mixamorig:Hips"),
            [9.0, -5.0, 0.0],
        ),
        (
            "mixamorig:{S}Leg",
            Some("mixamorig:{S}UpLeg"),
            [0.0, -42.0, 0.0],
        ),
        (
            "mixamorig:{S}Foot",
            Some("mixamorig:{S}Leg"),
            [0.0, -41.0, 0.0],
        ),
        (
            "mixamorig:{S}ToeBase",
            Some("mixamorig:{S}Foot"),
            [0.0, -7.0, 12.0],
        ),
        (
            "mixamorig:{S}Toe_End",
            Some("mixamorig:{S}ToeBase"),
            [0.0, 0.0, 8.0],
        ),
    ])
}

#[test]
fn roles_mixamo() {
    let skel = mixamo();
    let map = find_roles(&skel, None, &[]).unwrap();
    println!("{}", map.describe(&skel));
    let arm = |s: &str| {
        (
            Some(format!("mixamorig:{s}Shoulder")),
            format!("mixamorig:{s}Arm"),
            format!("mixamorig:{s}ForeArm"),
            format!("mixamorig:{s}Hand"),
        )
    };
    let leg = |s: &str| {
        (
            format!("mixamorig:{s}UpLeg"),
            format!("mixamorig:{s}Leg"),
            Some(format!("mixamorig:{s}Foot")),
        )
    };
    let (la, ra, ll, rl) = (arm("Left"), arm("Right"), leg("Left"), leg("Right"));
    check_all(
        &skel,
        &map,
        &Expect {
            hips: "mixamorig:Hips",
            spine: &["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
            neck: &["mixamorig:Neck"],
            head: "mixamorig:Head",
            arms: [
                (la.0.as_deref(), &la.1, &la.2, &la.3),
                (ra.0.as_deref(), &ra.1, &ra.2, &ra.3),
            ],
            legs: [
                Some((&ll.0, &ll.1, ll.2.as_deref())),
                Some((&rl.0, &rl.1, rl.2.as_deref())),
            ],
        },
    );
}

#[test]
fn roles_cmu_motionbuilder() {
    let skel = rig(&[
        ("Hips", None, [0.0, 95.0, 0.0]),
        ("{s}HipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
        ("{S}UpLeg", Some("{s}HipJoint"), [9.0, -6.0, 3.0]),
        ("{S}Leg", Some("{S}UpLeg"), [0.0, -42.0, 0.0]),
        ("{S}Foot", Some("{S}Leg"), [0.0, -41.0, 0.0]),
        ("{S}ToeBase", Some("{S}Foot"), [0.0, -4.0, 12.0]),
        ("LowerBack", Some("Hips"), [0.0, 5.0, 0.0]),
        ("Spine", Some("LowerBack"), [0.0, 10.0, 0.0]),
        ("Spine1", Some("Spine"), [0.0, 10.0, 0.0]),
        ("Neck", Some("Spine1"), [0.0, 12.0, 0.0]),
        ("Neck1", Some("Neck"), [0.0, 5.0, 0.0]),
        ("Head", Some("Neck1"), [0.0, 6.0, 0.0]),
        ("{S}Shoulder", Some("Spine1"), [4.0, 8.0, 0.0]),
        ("{S}Arm", Some("{S}Shoulder"), [14.0, 0.0, 0.0]),
        ("{S}ForeArm", Some("{S}Arm"), [28.0, 0.0, 0.0]),
        ("{S}Hand", Some("{S}ForeArm"), [25.0, 0.0, 0.0]),
        ("{S}FingerBase", Some("{S}Hand"), [5.0, 0.0, 0.0]),
        ("{S}HandIndex1", Some("{S}FingerBase"), [4.0, 0.0, 0.0]),
        ("{s}Thumb", Some("{S}Hand"), [3.0, 0.0, 3.0]),
    ]);
    let map = find_roles(&skel, None, &[]).unwrap();
    println!("{}", map.describe(&skel));
    check_all(
        &skel,
        &map,
        &Expect {
            hips: "Hips",
            spine: &["LowerBack", "Spine", "Spine1"],
            neck: &["Neck", "Neck1"],
            head: "Head",
            arms: [
                (Some("LeftShoulder"), "LeftArm", "LeftForeArm", "LeftHand"),
                (
                    Some("RightShoulder"),
                    "RightArm",
                    "RightForeArm",
                    "RightHand",
                ),
            ],
            legs: [
                Some(("LeftUpLeg", "LeftLeg", Some("LeftFoot"))),
                Some(("RightUpLeg", "RightLeg", Some("RightFoot"))),
            ],
        },
    );
}

#[test]
fn roles_cmu_3ds_max() {
    let skel = rig(&[
        ("Hips", None, [0.0, 95.0, 0.0]),
        ("{s}HipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
        ("{S}Hip", Some("{s}HipJoint"), [9.0, -6.0, 3.0]),
        ("{S}Knee", Some("{S}Hip"), [0.0, -42.0, 0.0]),
        ("{S}Ankle", Some("{S}Knee"), [0.0, -41.0, 0.0]),
        ("{S}Toe", Some("{S}Ankle"), [0.0, -4.0, 12.0]),
        ("lowerback", Some("Hips"), [0.0, 5.0, 0.0]),
        ("Chest", Some("lowerback"), [0.0, 10.0, 0.0]),
        ("Chest2", Some("Chest"), [0.0, 10.0, 0.0]),
        ("lowerneck", Some("Chest2"), [0.0, 12.0, 0.0]),
        ("Neck", Some("lowerneck"), [0.0, 5.0, 0.0]),
        ("Head", Some("Neck"), [0.0, 6.0, 0.0]),
        ("{S}Collar", Some("Chest2"), [4.0, 8.0, 0.0]),
        ("{S}Shoulder", Some("{S}Collar"), [14.0, 0.0, 0.0]),
        ("{S}Elbow", Some("{S}Shoulder"), [28.0, 0.0, 0.0]),
        ("{S}Wrist", Some("{S}Elbow"), [25.0, 0.0, 0.0]),
    ]);
    // The real files' lower-case glued sides: lhand, LFingers, LThumb.
    let mut skel = skel;
    for (name, parent, off) in [
        ("lhand", "LeftWrist", [5.0, 0.0, 0.0]),
        ("LFingers", "lhand", [4.0, 0.0, 0.0]),
        ("LThumb", "LeftWrist", [3.0, 0.0, 3.0]),
        ("rhand", "RightWrist", [-5.0, 0.0, 0.0]),
        ("RFingers", "rhand", [-4.0, 0.0, 0.0]),
        ("RThumb", "RightWrist", [-3.0, 0.0, 3.0]),
    ] {
        let p = skel.find(parent).unwrap();
        skel.names.push(name.into());
        skel.parents.push(Some(p));
        skel.rest.push(Transform {
            translation: Vec3::from(off),
            ..Transform::IDENTITY
        });
    }
    let map = find_roles(&skel, None, &[]).unwrap();
    println!("{}", map.describe(&skel));
    check_all(
        &skel,
        &map,
        &Expect {
            hips: "Hips",
            spine: &["lowerback", "Chest", "Chest2"],
            neck: &["lowerneck", "Neck"],
            head: "Head",
            arms: [
                (Some("LeftCollar"), "LeftShoulder", "LeftElbow", "LeftWrist"),
                (
                    Some("RightCollar"),
                    "RightShoulder",
                    "RightElbow",
                    "RightWrist",
                ),
            ],
            legs: [
                Some(("LeftHip", "LeftKnee", Some("LeftAnkle"))),
                Some(("RightHip", "RightKnee", Some("RightAnkle"))),
            ],
        },
    );
}

/// No semantic names at all: hierarchy and geometry alone, the left side on +X.
#[test]
fn roles_unnamed_rig() {
    let mut skel = rig(&[
        ("j_root", None, [0.0, 95.0, 0.0]),
        ("j_a", Some("j_root"), [0.0, 12.0, 0.0]),
        ("j_b", Some("j_a"), [0.0, 14.0, 0.0]),
        ("j_c", Some("j_b"), [0.0, 16.0, 0.0]),
        ("j_d", Some("j_c"), [0.0, 10.0, 0.0]),
    ]);
    let mut add = |name: &str, parent: &str, off: [f32; 3]| {
        let p = skel.find(parent).unwrap();
        skel.names.push(name.into());
        skel.parents.push(Some(p));
        skel.rest.push(Transform {
            translation: Vec3::from(off),
            ..Transform::IDENTITY
        });
    };
    for (tag, x) in [("p", 1.0f32), ("q", -1.0)] {
        // A clavicle-less arm with a two-finger hand, and a leg.
        add(&format!("a1{tag}"), "j_b", [x * 17.0, 10.0, 0.0]);
        add(
            &format!("a2{tag}"),
            &format!("a1{tag}"),
            [x * 28.0, 0.0, 0.0],
        );
        add(
            &format!("a3{tag}"),
            &format!("a2{tag}"),
            [x * 26.0, 0.0, 0.0],
        );
        add(
            &format!("a4{tag}"),
            &format!("a3{tag}"),
            [x * 9.0, 0.0, 2.0],
        );
        add(
            &format!("a5{tag}"),
            &format!("a4{tag}"),
            [x * 4.0, 0.0, 0.0],
        );
        add(
            &format!("a6{tag}"),
            &format!("a3{tag}"),
            [x * 9.0, 0.0, -2.0],
        );
        add(&format!("g1{tag}"), "j_root", [x * 9.0, -5.0, 0.0]);
        add(&format!("g2{tag}"), &format!("g1{tag}"), [0.0, -42.0, 0.0]);
        add(&format!("g3{tag}"), &format!("g2{tag}"), [0.0, -41.0, 0.0]);
        add(&format!("g4{tag}"), &format!("g3{tag}"), [0.0, -6.0, 12.0]);
    }
    let map = find_roles(&skel, None, &[]).unwrap();
    println!("{}", map.describe(&skel));
    check_all(
        &skel,
        &map,
        &Expect {
            hips: "j_root",
            spine: &["j_a", "j_b"],
            neck: &["j_c"],
            head: "j_d",
            arms: [(None, "a1p", "a2p", "a3p"), (None, "a1q", "a2q", "a3q")],
            legs: [
                Some(("g1p", "g2p", Some("g3p"))),
                Some(("g1q", "g2q", Some("g3q"))),
            ],
        },
    );
    // Turned to face −Z (a yaw of 180° on the root), the sides swap.
    skel.rest[0].rotation = Quat::from_rotation_y(std::f32::consts::PI);
    let turned = find_roles(&skel, None, &[]).unwrap();
    check(&skel, &turned, Role::Hand(L), Some("a3q"));
    check(&skel, &turned, Role::Hand(R), Some("a3p"));
}

#[test]
fn roles_overrides_win() {
    let skel = mixamo();
    let ov = |r: Role, n: &str| (r, n.to_owned());
    let map = find_roles(
        &skel,
        None,
        &[
            ov(Role::Hand(L), "mixamorig:LeftHandMiddle1"),
            ov(Role::Neck, "mixamorig:Spine2"),
            ov(Role::Neck, "mixamorig:Neck"),
        ],
    )
    .unwrap();
    println!("{}", map.describe(&skel));
    check(
        &skel,
        &map,
        Role::Hand(L),
        Some("mixamorig:LeftHandMiddle1"),
    );
    check(&skel, &map, Role::Hand(R), Some("mixamorig:RightHand"));
    assert_eq!(
        chain(&skel, &map.neck),
        ["mixamorig:Spine2", "mixamorig:Neck"]
    );
    assert_eq!(
        chain(&skel, &map.spine),
        ["mixamorig:Spine", "mixamorig:Spine1"]
    );
    assert_eq!(map.role_of(skel.find("mixamorig:LeftHand").unwrap()), None);

    let err = find_roles(&skel, None, &[ov(Role::Head, "Kopf")]).unwrap_err();
    println!("{err}");
    assert!(matches!(err, RoleError::UnknownOverride { .. }));
    assert!(err.to_string().contains("Kopf"));

    // Overrides rescue a rig whose arms detection rejects (a stump of a right arm, not
    // symmetric): naming the chest and the upper arms is enough, the rest is found.
    let stump = rig(&[
        ("root", None, [0.0, 100.0, 0.0]),
        ("chest", Some("root"), [0.0, 30.0, 0.0]),
        ("head", Some("chest"), [0.0, 20.0, 0.0]),
        ("L_up", Some("chest"), [15.0, 0.0, 0.0]),
        ("L_lo", Some("L_up"), [28.0, 0.0, 0.0]),
        ("L_hand", Some("L_lo"), [26.0, 0.0, 0.0]),
        ("R_up", Some("chest"), [-15.0, 0.0, 0.0]),
        ("R_lo", Some("R_up"), [-12.0, 0.0, 0.0]),
        ("R_hand", Some("R_lo"), [-10.0, 0.0, 0.0]),
    ]);
    let err = find_roles(&stump, None, &[]).unwrap_err();
    println!("{err}");
    assert!(matches!(err, RoleError::NoArms(_)));
    let ovs = [
        ov(Role::Spine, "chest"),
        ov(Role::UpperArm(L), "L_up"),
        ov(Role::UpperArm(R), "R_up"),
    ];
    let map = find_roles(&stump, None, &ovs).unwrap();
    println!("{}", map.describe(&stump));
    check_all(
        &stump,
        &map,
        &Expect {
            hips: "root",
            spine: &["chest"],
            neck: &[],
            head: "head",
            arms: [
                (None, "L_up", "L_lo", "L_hand"),
                (None, "R_up", "R_lo", "R_hand"),
            ],
            legs: [None, None],
        },
    );
}

#[test]
fn roles_errors() {
    // Empty.
    let err = find_roles(&Skeleton::default(), None, &[]).unwrap_err();
    println!("{err}");
    assert_eq!(err, RoleError::Empty);

    // An armless chain, with and without legs.
    let chain = rig(&[
        ("Hips", None, [0.0, 100.0, 0.0]),
        ("Spine", Some("Hips"), [0.0, 15.0, 0.0]),
        ("Spine1", Some("Spine"), [0.0, 15.0, 0.0]),
        ("Neck", Some("Spine1"), [0.0, 15.0, 0.0]),
        ("Head", Some("Neck"), [0.0, 10.0, 0.0]),
    ]);
    let err = find_roles(&chain, None, &[]).unwrap_err();
    println!("{err}");
    assert!(matches!(err, RoleError::NoArms(_)));
    assert!(err.to_string().contains("arms"), "{err}");
    let mut legged = chain.clone();
    for (i, x) in [(0, 9.0f32), (1, -9.0)] {
        let mut parent = 0;
        for (k, off) in [[x, -5.0, 0.0], [0.0, -42.0, 0.0], [0.0, -41.0, 0.0]]
            .into_iter()
            .enumerate()
        {
            legged.names.push(format!("leg{i}_{k}"));
            legged.parents.push(Some(parent));
            legged.rest.push(Transform {
                translation: Vec3::from(off),
                ..Transform::IDENTITY
            });
            parent = legged.len() - 1;
        }
    }
    let err = find_roles(&legged, None, &[]).unwrap_err();
    println!("{err}");
    assert!(
        matches!(err, RoleError::NoArms(_)),
        "legs are not arms: {err}"
    );

    // Degenerate: one joint; every joint at the same point; a bad parent order; a bad
    // candidate; only helper joints.
    let one = rig(&[("Hips", None, [0.0, 0.0, 0.0])]);
    let err = find_roles(&one, None, &[]).unwrap_err();
    println!("{err}");
    let mut flat = mixamo();
    for t in &mut flat.rest {
        t.translation = Vec3::ZERO;
    }
    let err = find_roles(&flat, None, &[]).unwrap_err();
    println!("{err}");
    assert!(matches!(err, RoleError::Degenerate(_)));
    let mut bad = mixamo();
    bad.parents[1] = Some(5);
    let err = find_roles(&bad, None, &[]).unwrap_err();
    println!("{err}");
    assert!(matches!(err, RoleError::Malformed(_)));
    let mut nan = mixamo();
    nan.rest[3].translation.x = f32::NAN;
    assert!(matches!(
        find_roles(&nan, None, &[]).unwrap_err(),
        RoleError::Degenerate(_)
    ));
    let mut short = mixamo();
    short.rest.pop();
    assert!(matches!(
        find_roles(&short, None, &[]).unwrap_err(),
        RoleError::Malformed(_)
    ));
    let err = find_roles(&mixamo(), Some(&[0, 999]), &[]).unwrap_err();
    println!("{err}");
    assert!(matches!(
        err,
        RoleError::CandidateOutOfRange { index: 999, .. }
    ));
    let ends = rig(&[
        ("a_end", None, [0.0, 0.0, 0.0]),
        ("b_end", Some("a_end"), [0.0, 1.0, 0.0]),
    ]);
    assert_eq!(
        find_roles(&ends, None, &[]).unwrap_err(),
        RoleError::NoCandidates
    );
    assert_eq!(
        find_roles(&mixamo(), Some(&[]), &[]).unwrap_err(),
        RoleError::NoCandidates
    );
}

/// The real CMU BVH hierarchies (both conventions), through the BVH importer.
#[test]
fn roles_cmu_bvh_files() {
    use viswarp_engine::scene::bvh::parse_bvh;
    for (rel, expect) in [
        (
            "cmu-mocap-131_01-via-bvh11/131_01.bvh",
            Expect {
                hips: "Hips",
                spine: &["lowerback", "Chest", "Chest2"],
                neck: &["lowerneck", "Neck"],
                head: "Head",
                arms: [
                    (Some("LeftCollar"), "LeftShoulder", "LeftElbow", "LeftWrist"),
                    (
                        Some("RightCollar"),
                        "RightShoulder",
                        "RightElbow",
                        "RightWrist",
                    ),
                ],
                legs: [
                    Some(("LeftHip", "LeftKnee", Some("LeftAnkle"))),
                    Some(("RightHip", "RightKnee", Some("RightAnkle"))),
                ],
            },
        ),
        (
            "cmu-mocap-13_26-via-gz-common/13_26.bvh",
            Expect {
                hips: "Hips",
                spine: &["LowerBack", "Spine", "Spine1"],
                neck: &["Neck", "Neck1"],
                head: "Head",
                arms: [
                    (Some("LeftShoulder"), "LeftArm", "LeftForeArm", "LeftHand"),
                    (
                        Some("RightShoulder"),
                        "RightArm",
                        "RightForeArm",
                        "RightHand",
                    ),
                ],
                legs: [
                    Some(("LeftUpLeg", "LeftLeg", Some("LeftFoot"))),
                    Some(("RightUpLeg", "RightLeg", Some("RightFoot"))),
                ],
            },
        ),
    ] {
        let Some(bytes) = shared(rel) else { continue };
        let motion = parse_bvh(&String::from_utf8_lossy(&bytes)).unwrap();
        let skel = &motion.skeleton;
        let map = find_roles(skel, None, &[]).unwrap();
        println!("{rel}:\n{}", map.describe(skel));
        check_all(skel, &map, &expect);
    }
}

/// Names only confirm: with every joint renamed `n0, n1, …` the real rigs map the same
/// (hierarchy, segment lengths and the rest pose's +X = left decide).
#[test]
fn roles_names_only_confirm() {
    use viswarp_engine::scene::bvh::parse_bvh;
    let mut rigs: Vec<(String, Skeleton, Option<Vec<usize>>)> = Vec::new();
    let builtin = FILES.iter().find(|f| f.name == "character.glb").unwrap();
    let a = import_gltf(builtin.bytes).unwrap();
    rigs.push(("character.glb".into(), a.skeleton, Some(a.skin_joints)));
    for rel in [
        "cmu-mocap-131_01-via-bvh11/131_01.bvh",
        "cmu-mocap-13_26-via-gz-common/13_26.bvh",
    ] {
        if let Some(bytes) = shared(rel) {
            let m = parse_bvh(&String::from_utf8_lossy(&bytes)).unwrap();
            rigs.push((rel.into(), m.skeleton, None));
        }
    }
    if let Some(bytes) = shared("cesiumman-khronos-ccby/CesiumMan.glb") {
        let a = import_gltf(&bytes).unwrap();
        rigs.push(("CesiumMan.glb".into(), a.skeleton, Some(a.skin_joints)));
    }
    for (what, skel, cand) in rigs {
        let named = find_roles(&skel, cand.as_deref(), &[]).unwrap();
        let mut anon = skel.clone();
        for (i, n) in anon.names.iter_mut().enumerate() {
            *n = format!("n{i}");
        }
        let map = find_roles(&anon, cand.as_deref(), &[]).unwrap();
        println!("{what}, names removed:\n{}", map.describe(&skel));
        assert_eq!(map, named, "{what}");
    }
}
