//! Warping units (rig::units): the 22 standard units on the built-in character and on
//! the third-party rigs (CesiumMan, Z-up; RobotExpressive), their signs checked by
//! forward kinematics in the body frame, exactness at ω = 0, locality (partial FK), and
//! custom-unit validation. Every test prints its numbers.
use glam::{Mat4, Quat, Vec3};
use std::sync::Arc;
use viswarp_engine::error::EngineError;
use viswarp_engine::rig::roles::{BodyFrame, RoleMap, Side};
use viswarp_engine::rig::{
    affected_from, apply_units, custom_unit, local_to_model, model_positions, model_rotations,
    standard_unit, standard_units, try_apply_units, AxisFrame, DofFrame, Skeleton, StandardUnit,
    Transform, WarpUnit,
};
use viswarp_engine::scene::builtin::FILES;
use viswarp_engine::scene::library::import_asset;
use viswarp_engine::scene::CharacterModel;

fn builtin() -> Arc<CharacterModel> {
    let f = FILES.iter().find(|f| f.name == "character.glb").unwrap();
    import_asset(f.name, f.bytes, true)
        .unwrap()
        .character
        .unwrap()
}

fn shared(rel: &str) -> Option<(String, Arc<CharacterModel>)> {
    let b = crate::shared(rel)?;
    let name = rel.rsplit('/').next().unwrap().to_string();
    let ch = import_asset(&name, &b, false).unwrap().character.unwrap();
    Some((name, ch))
}

/// The built-in character and every third-party rig present.
fn rigs() -> Vec<(String, Arc<CharacterModel>)> {
    let mut v = vec![("character.glb".to_string(), builtin())];
    for rel in [
        "cesiumman-khronos-ccby/CesiumMan.glb",
        "robotexpressive-quaternius-cc0/RobotExpressive.glb",
    ] {
        v.extend(shared(rel));
    }
    v
}

fn fk(s: &Skeleton, locals: &[Transform]) -> Vec<Mat4> {
    let mut m = vec![Mat4::IDENTITY; s.len()];
    local_to_model(s, Mat4::IDENTITY, locals, 0, &mut m);
    m
}

fn omega_for(list: &[(StandardUnit, f64)]) -> Vec<f64> {
    StandardUnit::ALL
        .iter()
        .map(|u| list.iter().find(|(v, _)| v == u).map_or(0.0, |x| x.1))
        .collect()
}

/// Model-space vector in body coordinates (L, U, F).
fn in_body(b: &BodyFrame, v: Vec3) -> Vec3 {
    Vec3::new(v.dot(b.left), v.dot(b.up), v.dot(b.forward))
}

/// The rest pose with both arms turned to hang straight down (upper arm and forearm
/// along −U), so the anatomical sign conventions apply whatever the rig's rest pose.
fn arms_down(s: &Skeleton, roles: &RoleMap) -> Vec<Transform> {
    let up = roles.body_frame(s).up;
    let mut locals = s.rest.clone();
    for arm in &roles.arms {
        for (j, c) in [(arm.upper_arm, arm.forearm), (arm.forearm, arm.hand)] {
            let g = model_rotations(s, &locals);
            let p = model_positions(s, &locals);
            let d = (p[c] - p[j]).normalize();
            let gp = s.parents[j].map_or(Quat::IDENTITY, |p| g[p]);
            let q = Quat::from_rotation_arc(d, -up);
            locals[j].rotation = (gp.conjugate() * q * gp * locals[j].rotation).normalize();
        }
    }
    locals
}

/// The angle between two rotations, ≈ 2·|a ∓ b| (precise near 0, unlike an acos).
fn angle(a: Quat, b: Quat) -> f32 {
    2.0 * (a - b).length().min((a + b).length())
}

fn bits(t: &Transform) -> [u32; 10] {
    let (a, q, c) = (t.translation, t.rotation, t.scale);
    [a.x, a.y, a.z, q.x, q.y, q.z, q.w, c.x, c.y, c.z].map(f32::to_bits)
}

fn mat_bits(m: &Mat4) -> [u32; 16] {
    m.to_cols_array().map(f32::to_bits)
}

/// The hand's finger point: the mean of its children, `None` without children.
fn finger(s: &Skeleton, hand: usize, pos: &[Vec3]) -> Option<Vec3> {
    let kids: Vec<usize> = (0..s.len())
        .filter(|&c| s.parents[c] == Some(hand))
        .collect();
    (!kids.is_empty()).then(|| kids.iter().map(|&c| pos[c]).sum::<Vec3>() / kids.len() as f32)
}

#[test]
fn standard_units_are_22_with_unit_axes_and_positive_weights() {
    for (name, ch) in rigs() {
        let s = &ch.skeleton;
        let roles = ch.roles.as_ref().expect("humanoid roles");
        let b = roles.body_frame(s);
        let units = standard_units(s, roles).unwrap();
        assert_eq!(units.len(), 22);
        let g = model_rotations(s, &s.rest);
        println!(
            "{name}: body frame up {} left {} forward {}",
            b.up, b.left, b.forward
        );
        for (i, (u, std)) in units.iter().zip(StandardUnit::ALL).enumerate() {
            assert_eq!(u.standard, Some(std));
            assert_eq!(u.name, std.name());
            assert_eq!(std.number(), i as i32 + 1);
            assert_eq!(StandardUnit::from_number(i as i32 + 1), Some(std));
            assert_eq!(StandardUnit::from_name(&u.name), Some(std));
            assert_eq!((u.min_rad, u.max_rad), std.default_limits());
            assert!(u.min_rad < 0.0 && u.max_rad > 0.0 && u.stiffness == 1.0);
            assert!(!u.dofs.is_empty());
            for d in &u.dofs {
                assert!(
                    (d.axis.length() - 1.0).abs() < 1e-5,
                    "{}: {}",
                    u.name,
                    d.axis
                );
                assert!(d.weight > 0.0);
                assert!(d.joint < s.len());
            }
            let sum: f32 = u.dofs.iter().map(|d| d.weight).sum();
            assert!((sum - 1.0).abs() < 1e-6, "{}: weights sum to {sum}", u.name);
            // The model-space axis at rest, in body coordinates (L, U, F).
            let axes: Vec<String> = u
                .dofs
                .iter()
                .map(|d| {
                    let frame = match d.frame {
                        DofFrame::ParentRest => s.parents[d.joint].map_or(Quat::IDENTITY, |p| g[p]),
                        DofFrame::JointLocal => g[d.joint],
                    };
                    let a = in_body(&b, frame * d.axis);
                    format!(
                        "{}{:?} ({:+.3} {:+.3} {:+.3}) w {:.3}",
                        s.names[d.joint], d.frame, a.x, a.y, a.z, d.weight
                    )
                })
                .collect();
            println!(
                "  {:2} {:26} [{:+.2}, {:+.2}] {}",
                std.number(),
                u.name,
                u.min_rad,
                u.max_rad,
                axes.join("; ")
            );
        }
        assert_eq!(StandardUnit::from_number(0), None);
        assert_eq!(StandardUnit::from_number(23), None);
        // Joints by role.
        let joints = |u: &WarpUnit| u.dofs.iter().map(|d| d.joint).collect::<Vec<_>>();
        let mut neck = roles.neck.clone();
        neck.push(roles.head);
        for k in 0..3 {
            assert_eq!(joints(&units[k]), roles.spine);
            assert_eq!(joints(&units[3 + k]), neck);
        }
        for side in Side::BOTH {
            let a = &roles.arms[side.index()];
            let base = 6 + 8 * side.index();
            let expect = [
                a.upper_arm,
                a.upper_arm,
                a.upper_arm,
                a.forearm,
                a.forearm,
                a.hand,
                a.hand,
                a.hand,
            ];
            for (k, &j) in expect.iter().enumerate() {
                assert_eq!(
                    joints(&units[base + k]),
                    vec![j],
                    "{}",
                    units[base + k].name
                );
                assert_eq!(units[base + k].standard.unwrap().side(), Some(side));
            }
        }
        // standard_unit agrees with standard_units.
        for (u, std) in units.iter().zip(StandardUnit::ALL) {
            assert_eq!(&standard_unit(s, roles, std).unwrap(), u);
        }
    }
}

#[test]
fn zero_omega_reproduces_the_pose_bit_for_bit() {
    for (name, ch) in rigs() {
        let s = &ch.skeleton;
        let roles = ch.roles.as_ref().unwrap();
        let units = standard_units(s, roles).unwrap();
        let mut poses = vec![s.rest.clone(), arms_down(s, roles)];
        if let Some(c) = ch.clips.first() {
            let mut l = s.rest.clone();
            c.sample(c.duration * 0.37, &mut l);
            poses.push(l);
        }
        let mut out = vec![Transform::IDENTITY; s.len()];
        for pose in &poses {
            apply_units(pose, &units, &[0.0; 22], &mut out);
            for j in 0..s.len() {
                assert_eq!(bits(&out[j]), bits(&pose[j]), "{name}: joint {j}");
            }
            // −0.0 too.
            try_apply_units(pose, &units, &[-0.0; 22], &mut out).unwrap();
            assert!(out.iter().zip(pose).all(|(a, b)| bits(a) == bits(b)));
        }
        // A warp and its opposite (one unit at a time) come back to the pose.
        let pose = poses.last().unwrap();
        let mut back = vec![Transform::IDENTITY; s.len()];
        let mut worst = 0.0f32;
        for k in 0..22 {
            let mut w = [0.0; 22];
            w[k] = 0.4;
            apply_units(pose, &units, &w, &mut out);
            w[k] = -0.4;
            apply_units(&out, &units, &w, &mut back);
            for j in 0..s.len() {
                worst = worst.max(angle(back[j].rotation, pose[j].rotation));
            }
        }
        println!(
            "{name}: ω = 0 bit-identical on {} poses; ±0.4 round trip worst {worst:.2e} rad",
            poses.len()
        );
        assert!(worst < 1e-5);
    }
}

/// FK sign checks in the body frame, on the arms-down pose, with numbers.
fn check_signs(name: &str, ch: &CharacterModel) {
    let s = &ch.skeleton;
    let roles = ch.roles.as_ref().unwrap();
    let b = roles.body_frame(s);
    let units = standard_units(s, roles).unwrap();
    let base = arms_down(s, roles);
    let p0 = model_positions(s, &base);
    let g0 = model_rotations(s, &base);
    let mut out = vec![Transform::IDENTITY; s.len()];
    let mut warp = |list: &[(StandardUnit, f64)]| -> (Vec<Vec3>, Vec<Quat>) {
        apply_units(&base, &units, &omega_for(list), &mut out);
        (model_positions(s, &out), model_rotations(s, &out))
    };
    let height = (p0[roles.head] - p0[roles.hips]).length();
    let eps = 1e-3 * height;
    use Side::{Left, Right};
    use StandardUnit::*;
    println!("{name}: hips→head {height:.3}; displacements in body coordinates (L, U, F)");

    for side in [Right, Left] {
        let sg = if side == Left { 1.0 } else { -1.0 };
        let arm = &roles.arms[side.index()];
        let (sh, hand) = (arm.upper_arm, arm.hand);
        let arm_len = (p0[hand] - p0[sh]).length();
        let tag = if side == Left { "left" } else { "right" };
        // Shoulder flexion: the hand turns about −L through the shoulder, forward and up.
        let (p, _) = warp(&[(ShoulderFlexion(side), 0.5)]);
        let d = in_body(&b, p[hand] - p0[hand]);
        let predicted = p0[sh] + Quat::from_axis_angle(-b.left, 0.5) * (p0[hand] - p0[sh]);
        let err = (p[hand] - predicted).length();
        println!(
            "  +{tag}_shoulder_flexion 0.5: hand Δ ({:+.4} {:+.4} {:+.4}), arm {arm_len:.3}: expected F {:+.4} U {:+.4}, error {err:.1e}",
            d.x, d.y, d.z, arm_len * 0.5f32.sin(), arm_len * (1.0 - 0.5f32.cos())
        );
        assert!(d.z > 0.3 * arm_len && d.y > 0.05 * arm_len && d.x.abs() < 0.02 * arm_len);
        assert!(err < eps, "{err}");
        // Abduction: outward (s·L) and up, about s·F.
        let (p, _) = warp(&[(ShoulderAbduction(side), 0.5)]);
        let d = in_body(&b, p[hand] - p0[hand]);
        let predicted = p0[sh] + Quat::from_axis_angle(sg * b.forward, 0.5) * (p0[hand] - p0[sh]);
        let err = (p[hand] - predicted).length();
        println!(
            "  +{tag}_shoulder_abduction 0.5: hand Δ ({:+.4} {:+.4} {:+.4}), error {err:.1e}",
            d.x, d.y, d.z
        );
        assert!(sg * d.x > 0.3 * arm_len && d.y > 0.05 * arm_len && d.z.abs() < 0.02 * arm_len);
        assert!(err < eps);
        // Elbow flexion: the hand comes toward the shoulder, forward and up.
        let (p, _) = warp(&[(ElbowFlexion(side), 0.5)]);
        let d = in_body(&b, p[hand] - p0[hand]);
        let (r0, r1) = ((p0[hand] - p0[sh]).length(), (p[hand] - p[sh]).length());
        println!(
            "  +{tag}_elbow_flexion 0.5: hand Δ ({:+.4} {:+.4} {:+.4}), shoulder–hand {r0:.4} → {r1:.4}",
            d.x, d.y, d.z
        );
        assert!(r1 < r0 - 0.01 * arm_len && d.z > 0.1 * arm_len && d.y > 0.0);
        let (p, _) = warp(&[(ElbowFlexion(side), -0.2)]);
        assert!(
            in_body(&b, p[hand] - p0[hand]).z < 0.0,
            "extension goes backward"
        );
        // Shoulder medial rotation: with the elbow bent forward, the hand swings toward
        // the midline (−s·L).
        let (pf, _) = warp(&[(ElbowFlexion(side), 1.2)]);
        let (p, _) = warp(&[(ElbowFlexion(side), 1.2), (ShoulderRotation(side), 0.5)]);
        let d = in_body(&b, p[hand] - pf[hand]);
        println!(
            "  +{tag}_shoulder_rotation 0.5 (elbow at 1.2): hand Δ ({:+.4} {:+.4} {:+.4})",
            d.x, d.y, d.z
        );
        assert!(-sg * d.x > 0.05 * arm_len, "medial");
        // Twists, by a vector fixed to the twisting bone that points forward in the
        // arms-down pose: medial rotation turns it toward the midline (−s·L). The upper
        // arm and forearm hang exactly down, so it turns by exactly ω about −U·s.
        for (twist, j, exact) in [
            (ShoulderRotation(side), arm.upper_arm, true),
            (ElbowTwist(side), arm.forearm, true),
            (WristPronation(side), hand, false),
        ] {
            let (p, g) = warp(&[(twist, 0.5)]);
            let v = in_body(&b, g[j] * g0[j].conjugate() * b.forward);
            // A twist turns about the bone's CURRENT direction: the bone keeps pointing
            // where the pose put it (the next joint stays), although the arms-down pose
            // is far from the rest direction the axis was taken from.
            if exact {
                let next = if j == arm.upper_arm {
                    arm.forearm
                } else {
                    hand
                };
                let moved = (p[next] - p0[next]).length();
                assert!(
                    moved < 1e-5 * arm_len,
                    "{twist} moved the next joint by {moved}"
                );
            }
            println!(
                "  +{twist} 0.5: bone-fixed forward → ({:+.4} {:+.4} {:+.4})",
                v.x, v.y, v.z
            );
            assert!(-sg * v.x > 0.2, "{twist}: medial");
            if exact {
                let e = (v - Vec3::new(-sg * 0.5f32.sin(), 0.0, 0.5f32.cos())).length();
                assert!(e < 1e-3, "{twist}: {e}");
            }
        }
        // Wrist flexion and deviation, by the hand-fixed vector that points down in the
        // arms-down pose (along the hand for a straight wrist) and, when the hand has
        // children, by its finger point.
        let (_, gf) = warp(&[(WristFlexion(side), 0.5)]);
        let (_, gd) = warp(&[(WristDeviation(side), 0.5)]);
        let down = |g: &[Quat]| in_body(&b, g[hand] * g0[hand].conjugate() * -b.up);
        let (vf, vd) = (down(&gf), down(&gd));
        println!(
            "  +{tag}_wrist_flexion 0.5: hand-fixed down → ({:+.4} {:+.4} {:+.4}); +{tag}_wrist_deviation 0.5: ({:+.4} {:+.4} {:+.4})",
            vf.x, vf.y, vf.z, vd.x, vd.y, vd.z
        );
        assert!(vf.z > 0.2, "wrist flexion: forward");
        assert!(-sg * vd.x > 0.2, "ulnar deviation: toward the midline");
        let Some(f0) = finger(s, hand, &p0) else {
            println!("  {tag} hand has no children: finger-point checks skipped");
            continue;
        };
        let hand_len = (f0 - p0[hand]).length();
        let (p, _) = warp(&[(WristFlexion(side), 0.5)]);
        let dflex = in_body(&b, finger(s, hand, &p).unwrap() - f0);
        let (p, _) = warp(&[(WristDeviation(side), 0.5)]);
        let ddev = in_body(&b, finger(s, hand, &p).unwrap() - f0);
        println!(
            "  fingers Δ: flexion ({:+.4} {:+.4} {:+.4}), deviation ({:+.4} {:+.4} {:+.4}); hand {hand_len:.4}",
            dflex.x, dflex.y, dflex.z, ddev.x, ddev.y, ddev.z
        );
        assert!(
            dflex.z > 0.1 * hand_len,
            "wrist flexion moves the fingers forward"
        );
        assert!(
            -sg * ddev.x > 0.1 * hand_len,
            "ulnar deviation: toward the midline"
        );
    }
    // Mirror: left and right flexion move their hands alike.
    let (pr, _) = warp(&[(ShoulderFlexion(Right), 0.5)]);
    let (pl, _) = warp(&[(ShoulderFlexion(Left), 0.5)]);
    let (hr, hl) = (roles.arms[1].hand, roles.arms[0].hand);
    let (dr, dl) = (in_body(&b, pr[hr] - p0[hr]), in_body(&b, pl[hl] - p0[hl]));
    println!(
        "  flexion mirror: right ({:+.4} {:+.4} {:+.4}) left ({:+.4} {:+.4} {:+.4})",
        dr.x, dr.y, dr.z, dl.x, dl.y, dl.z
    );
    assert!((dr.y - dl.y).abs() < 0.1 * dr.y.abs().max(eps));
    assert!((dr.z - dl.z).abs() < 0.05 * dr.z.abs());

    // Spine.
    let head = roles.head;
    let (p, _) = warp(&[(SpineBendForward, 0.3)]);
    let d = in_body(&b, p[head] - p0[head]);
    println!(
        "  +spine_bend_forward 0.3: head Δ ({:+.4} {:+.4} {:+.4})",
        d.x, d.y, d.z
    );
    assert!(d.z > 0.02 * height && d.y < 0.0 && d.x.abs() < 0.2 * d.z);
    let (p, _) = warp(&[(SpineBendSide, 0.3)]);
    let d = in_body(&b, p[head] - p0[head]);
    println!(
        "  +spine_bend_side 0.3: head Δ ({:+.4} {:+.4} {:+.4})",
        d.x, d.y, d.z
    );
    assert!(d.x > 0.02 * height && d.y < 0.0 && d.z.abs() < 0.2 * d.x);
    let (p, g) = warp(&[(SpineRotate, 0.3)]);
    let (ur, ul) = (roles.arms[1].upper_arm, roles.arms[0].upper_arm);
    let (dr, dl) = (in_body(&b, p[ur] - p0[ur]), in_body(&b, p[ul] - p0[ul]));
    let chest = roles.chest();
    let front = in_body(&b, g[chest] * g0[chest].conjugate() * b.forward);
    println!(
        "  +spine_rotate 0.3: right shoulder Δ ({:+.4} {:+.4} {:+.4}), left ({:+.4} {:+.4} {:+.4}), chest front ({:+.4} {:+.4} {:+.4})",
        dr.x, dr.y, dr.z, dl.x, dl.y, dl.z, front.x, front.y, front.z
    );
    assert!(dr.z > 0.0 && dl.z < 0.0 && front.x > 0.25);
    assert!(
        (front.x - 0.3f32.sin()).abs() < 1e-3,
        "the chest turns by ω in total"
    );

    // Neck-head: directions fixed to the head.
    let turn = |g: &[Quat], v: Vec3| in_body(&b, g[head] * g0[head].conjugate() * v);
    let (_, g) = warp(&[(NeckBendForward, 0.4)]);
    let (hu, hf) = (turn(&g, b.up), turn(&g, b.forward));
    println!(
        "  +neck_bend_forward 0.4: head up ({:+.4} {:+.4} {:+.4}), face ({:+.4} {:+.4} {:+.4})",
        hu.x, hu.y, hu.z, hf.x, hf.y, hf.z
    );
    assert!((hu.z - 0.4f32.sin()).abs() < 1e-3 && hf.y < -0.35);
    let (_, g) = warp(&[(NeckBendSide, 0.4)]);
    let hu = turn(&g, b.up);
    println!(
        "  +neck_bend_side 0.4: head up ({:+.4} {:+.4} {:+.4})",
        hu.x, hu.y, hu.z
    );
    assert!((hu.x - 0.4f32.sin()).abs() < 1e-3);
    let (_, g) = warp(&[(NeckRotate, 0.4)]);
    let hf = turn(&g, b.forward);
    println!(
        "  +neck_rotate 0.4: face ({:+.4} {:+.4} {:+.4})",
        hf.x, hf.y, hf.z
    );
    assert!((hf.x - 0.4f32.sin()).abs() < 1e-3 && hf.y.abs() < 1e-3);
}

#[test]
fn signs_by_forward_kinematics_on_the_builtin_character() {
    check_signs("character.glb", &builtin());
}

#[test]
fn signs_by_forward_kinematics_on_cesium_man_z_up() {
    if let Some((name, ch)) = shared("cesiumman-khronos-ccby/CesiumMan.glb") {
        let b = ch.roles.as_ref().unwrap().body_frame(&ch.skeleton);
        println!("{name}: model up {}", b.up);
        check_signs(&name, &ch);
    }
}

#[test]
fn signs_by_forward_kinematics_on_robot_expressive() {
    if let Some((name, ch)) = shared("robotexpressive-quaternius-cc0/RobotExpressive.glb") {
        check_signs(&name, &ch);
    }
}

#[test]
fn a_unit_moves_only_joints_below_it_and_affected_from_is_exact() {
    for (name, ch) in rigs() {
        let s = &ch.skeleton;
        let roles = ch.roles.as_ref().unwrap();
        let units = standard_units(s, roles).unwrap();
        let base = arms_down(s, roles);
        let m0 = fk(s, &base);
        let mut out = vec![Transform::IDENTITY; s.len()];
        let mut counts = Vec::new();
        for (k, u) in units.iter().enumerate() {
            let mut w = [0.0; 22];
            w[k] = 0.3;
            apply_units(&base, &units, &w, &mut out);
            let m = fk(s, &out);
            let below = |j: usize| u.dofs.iter().any(|d| s.is_descendant(j, d.joint));
            let mut moved = 0;
            for j in 0..s.len() {
                if below(j) {
                    moved += usize::from(mat_bits(&m[j]) != mat_bits(&m0[j]));
                } else {
                    assert_eq!(
                        mat_bits(&m[j]),
                        mat_bits(&m0[j]),
                        "{name} {}: {}",
                        u.name,
                        s.names[j]
                    );
                    assert_eq!(bits(&out[j]), bits(&base[j]));
                }
            }
            assert!(moved > 0, "{}", u.name);
            // Partial FK from affected_from gives the full FK bit for bit.
            let from = affected_from(std::slice::from_ref(u));
            assert_eq!(from, u.dofs.iter().map(|d| d.joint).min().unwrap());
            let mut partial = m0.clone();
            local_to_model(s, Mat4::IDENTITY, &out, from, &mut partial);
            assert!(partial
                .iter()
                .zip(&m)
                .all(|(a, b)| mat_bits(a) == mat_bits(b)));
            counts.push(format!("{} {moved} from {from}", u.name));
        }
        let all_from = affected_from(&units);
        let min = units
            .iter()
            .flat_map(|u| &u.dofs)
            .map(|d| d.joint)
            .min()
            .unwrap();
        assert_eq!(all_from, min);
        assert_eq!(affected_from(&[]), usize::MAX);
        println!(
            "{name} ({} joints): moved joints per unit: {}",
            s.len(),
            counts.join(", ")
        );
    }
}

fn field_of(e: EngineError) -> String {
    match e {
        EngineError::InvalidInput { at, message } => {
            println!("  {at}: {message}");
            at.to_string()
        }
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn custom_units_are_validated_and_applied() {
    let ch = builtin();
    let s = &ch.skeleton;
    let roles = ch.roles.as_ref().unwrap();
    let ra = roles.arms[1].upper_arm;
    let arm = s.names[ra].clone();
    let fore = s.names[roles.arms[1].forearm].clone();
    let dof = |j: &str, a: Vec3, w: f32| (j.to_string(), a, w);
    let ok = [
        dof(&arm, Vec3::new(0.0, 0.0, 2.0), 0.5),
        dof(&fore, Vec3::X, 1.0),
    ];
    let make = |name: &str, dofs: &[(String, Vec3, f32)], frame, roles, min, max, k| {
        custom_unit(s, name, dofs, frame, roles, min, max, k)
    };
    let jl = AxisFrame::JointLocal;
    println!("custom unit errors:");
    let cases: Vec<(&str, EngineError)> = vec![
        (
            "unit.dofs[1].joint",
            make(
                "u",
                &[ok[0].clone(), dof("nope", Vec3::X, 1.0)],
                jl,
                None,
                -1.0,
                1.0,
                1.0,
            )
            .unwrap_err(),
        ),
        (
            "unit.dofs[0].axis",
            make("u", &[dof(&arm, Vec3::ZERO, 1.0)], jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "unit.dofs[0].axis",
            make(
                "u",
                &[dof(&arm, Vec3::new(f32::NAN, 1.0, 0.0), 1.0)],
                jl,
                None,
                -1.0,
                1.0,
                1.0,
            )
            .unwrap_err(),
        ),
        (
            "unit.dofs[0].axis",
            make(
                "u",
                &[dof(&arm, Vec3::new(f32::INFINITY, 0.0, 0.0), 1.0)],
                jl,
                None,
                -1.0,
                1.0,
                1.0,
            )
            .unwrap_err(),
        ),
        (
            "unit.dofs[0].weight",
            make("u", &[dof(&arm, Vec3::X, 0.0)], jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "unit.dofs[0].weight",
            make(
                "u",
                &[dof(&arm, Vec3::X, f32::NAN)],
                jl,
                None,
                -1.0,
                1.0,
                1.0,
            )
            .unwrap_err(),
        ),
        (
            "unit.dofs[1].joint",
            make(
                "u",
                &[ok[0].clone(), dof(&arm, Vec3::X, 1.0)],
                jl,
                None,
                -1.0,
                1.0,
                1.0,
            )
            .unwrap_err(),
        ),
        (
            "unit.dofs",
            make("u", &[], jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "unit.dofs",
            make("u", &vec![ok[0].clone(); 33], jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "limits.max_rad",
            make("u", &ok, jl, None, 0.0, 0.0, 1.0).unwrap_err(),
        ),
        (
            "limits.max_rad",
            make("u", &ok, jl, None, -0.5, -0.7, 1.0).unwrap_err(),
        ),
        (
            "limits.min_rad",
            make("u", &ok, jl, None, 0.5, 1.0, 1.0).unwrap_err(),
        ),
        (
            "limits.min_rad",
            make("u", &ok, jl, None, f32::NAN, 1.0, 1.0).unwrap_err(),
        ),
        (
            "limits.stiffness",
            make("u", &ok, jl, None, -1.0, 1.0, 0.0).unwrap_err(),
        ),
        (
            "unit.name",
            make("Bad Name", &ok, jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "unit.name",
            make("", &ok, jl, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
        (
            "unit.frame",
            make("u", &ok, AxisFrame::Anatomical, None, -1.0, 1.0, 1.0).unwrap_err(),
        ),
    ];
    for (want, e) in cases {
        assert_eq!(field_of(e), want);
    }
    // 32 distinct joints are accepted (a 40-joint chain), 33 are not.
    let chain = Skeleton {
        names: (0..40).map(|i| format!("j{i}")).collect(),
        parents: (0..40usize).map(|i| i.checked_sub(1)).collect(),
        rest: vec![Transform::IDENTITY; 40],
    };
    let many: Vec<_> = chain.names.iter().map(|n| dof(n, Vec3::Y, 1.0)).collect();
    let u32_ = custom_unit(&chain, "many", &many[..32], jl, None, -1.0, 1.0, 1.0).unwrap();
    assert_eq!(u32_.dofs.len(), 32);
    let e = custom_unit(&chain, "many", &many[..33], jl, None, -1.0, 1.0, 1.0).unwrap_err();
    assert_eq!(field_of(e), "unit.dofs");

    // Joint-local: R ← R · q(a, ω w), axes normalised.
    let u = make("reach_2", &ok, jl, None, -1.0, 1.0, 2.0).unwrap();
    assert_eq!(u.dofs[0].axis, Vec3::Z);
    assert_eq!((u.standard, u.stiffness), (None, 2.0));
    let base = arms_down(s, roles);
    let mut out = vec![Transform::IDENTITY; s.len()];
    apply_units(&base, std::slice::from_ref(&u), &[0.4], &mut out);
    let want = base[ra].rotation * Quat::from_axis_angle(Vec3::Z, 0.2);
    let err = angle(out[ra].rotation, want);
    println!("joint-local custom unit: error {err:.1e} rad");
    assert!(err < 1e-6);

    // Anatomical: axis −X (= −L) on the right upper arm is right_shoulder_flexion.
    let a = make(
        "flex",
        &[dof(&arm, Vec3::NEG_X, 1.0)],
        AxisFrame::Anatomical,
        Some(roles),
        -1.2,
        1.2,
        1.0,
    )
    .unwrap();
    let std = standard_unit(s, roles, StandardUnit::ShoulderFlexion(Side::Right)).unwrap();
    let diff = (a.dofs[0].axis - std.dofs[0].axis).length();
    println!("anatomical (−1, 0, 0) vs right_shoulder_flexion axis: {diff:.1e}");
    assert!(diff < 1e-6 && a.dofs[0].frame == DofFrame::ParentRest);

    // try_apply_units reports instead of panicking.
    let units = [u.clone()];
    assert_eq!(
        field_of(try_apply_units(&base, &units, &[], &mut out).unwrap_err()),
        "omega"
    );
    assert_eq!(
        field_of(try_apply_units(&base, &units, &[f64::NAN], &mut out).unwrap_err()),
        "omega[0]"
    );
    let mut short = vec![Transform::IDENTITY; 3];
    assert_eq!(
        field_of(try_apply_units(&base, &units, &[0.1], &mut short).unwrap_err()),
        "pose"
    );
    let mut far = u.clone();
    far.dofs[1].joint = s.len();
    assert_eq!(
        field_of(try_apply_units(&base, &[far], &[0.1], &mut out).unwrap_err()),
        "units[0].dofs[1].joint"
    );

    // Limit overrides.
    let mut v = std.clone();
    assert_eq!(
        field_of(v.override_limits(Some(0.1), None, None).unwrap_err()),
        "limits.min_rad"
    );
    assert_eq!(
        field_of(v.override_limits(None, None, Some(-1.0)).unwrap_err()),
        "limits.stiffness"
    );
    assert_eq!(v, std);
    v.override_limits(Some(-0.2), Some(0.8), Some(3.0)).unwrap();
    assert_eq!((v.min_rad, v.max_rad, v.stiffness), (-0.2, 0.8, 3.0));
}

#[test]
fn joint_local_axes_reproduce_every_unit_at_rest() {
    for (name, ch) in rigs() {
        let s = &ch.skeleton;
        let units = standard_units(s, ch.roles.as_ref().unwrap()).unwrap();
        let mut out = vec![Transform::IDENTITY; s.len()];
        let mut worst = 0.0f32;
        for (k, u) in units.iter().enumerate() {
            let mut w = [0.0; 22];
            w[k] = 0.7;
            apply_units(&s.rest, &units, &w, &mut out);
            for d in &u.dofs {
                let want = s.rest[d.joint].rotation
                    * Quat::from_axis_angle(d.joint_local_axis(s), 0.7 * d.weight);
                worst = worst.max(angle(out[d.joint].rotation, want));
            }
        }
        println!("{name}: joint-local axes at rest, worst {worst:.1e} rad");
        assert!(worst < 1e-5);
    }
}
