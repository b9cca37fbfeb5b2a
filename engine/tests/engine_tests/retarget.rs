//! Retargeting by humanoid role (rig::retarget_clip): a synthetic T-pose → A-pose case
//! with different joint frames, bone lengths and up axis, and the CMU BVH files onto
//! RobotExpressive and the built-in character. Every test prints its numbers.
use glam::{Quat, Vec3, Vec4};
use viswarp_engine::rig::roles::{find_roles, RoleMap, Side};
use viswarp_engine::rig::{
    model_positions, retarget_clip, Clip, Interpolation, Skeleton, Track, TrackValues, Transform,
};
use viswarp_engine::scene::builtin::FILES;
use viswarp_engine::scene::bvh::parse_bvh;
use viswarp_engine::scene::import::import_gltf;

const R: usize = 1; // Side::Right.index()

/// A skeleton from model-space joint positions and model-space joint orientations (any
/// frames), under an optional root node transform.
fn build(joints: &[(&str, Option<&str>, Vec3, Quat)], root: Option<(Vec3, Quat)>) -> Skeleton {
    let mut s = Skeleton::default();
    let mut pos: Vec<Vec3> = Vec::new();
    let mut rot: Vec<Quat> = Vec::new();
    if let Some((t, q)) = root {
        s.names.push("Armature".into());
        s.parents.push(None);
        s.rest.push(Transform {
            translation: t,
            rotation: q,
            scale: Vec3::ONE,
        });
        pos.push(t);
        rot.push(q);
    }
    let (rt, rq) = root.unwrap_or((Vec3::ZERO, Quat::IDENTITY));
    for &(name, parent, p, q) in joints {
        // Designed in the character's own space; the root node moves it into model space.
        let (p, q) = (rt + rq * p, rq * q);
        let parent = match parent {
            Some(n) => Some(s.find(n).unwrap_or_else(|| panic!("no parent {n}"))),
            None if root.is_some() => Some(0),
            None => None,
        };
        let (pp, pq) = parent.map_or((Vec3::ZERO, Quat::IDENTITY), |i| (pos[i], rot[i]));
        s.names.push(name.into());
        s.parents.push(parent);
        s.rest.push(Transform {
            translation: pq.conjugate() * (p - pp),
            rotation: (pq.conjugate() * q).normalize(),
            scale: Vec3::ONE,
        });
        pos.push(p);
        rot.push(q);
    }
    s
}

/// A Mixamo-named humanoid facing +Z, left = +X: arms at `arm_down` radians below the
/// horizontal, bone lengths scaled by `k`, joint frames from `frame(j)`.
fn humanoid(
    arm_down: f32,
    k: f32,
    frame: &dyn Fn(usize) -> Quat,
    root: Option<(Vec3, Quat)>,
) -> Skeleton {
    let mut j: Vec<(String, Option<String>, Vec3)> = vec![
        ("Hips".into(), None, Vec3::new(0.0, 1.0 * k, 0.0)),
        (
            "Spine".into(),
            Some("Hips".into()),
            Vec3::new(0.0, 1.1 * k, 0.0),
        ),
        (
            "Spine1".into(),
            Some("Spine".into()),
            Vec3::new(0.0, 1.25 * k, 0.0),
        ),
        (
            "Spine2".into(),
            Some("Spine1".into()),
            Vec3::new(0.0, 1.4 * k, 0.0),
        ),
        (
            "Neck".into(),
            Some("Spine2".into()),
            Vec3::new(0.0, 1.55 * k, 0.0),
        ),
        (
            "Head".into(),
            Some("Neck".into()),
            Vec3::new(0.0, 1.65 * k, 0.0),
        ),
        (
            "HeadTop_End".into(),
            Some("Head".into()),
            Vec3::new(0.0, 1.85 * k, 0.0),
        ),
    ];
    let dir = Vec3::new(arm_down.cos(), -arm_down.sin(), 0.0);
    for (side, sx) in [("Left", 1.0f32), ("Right", -1.0)] {
        let m = Vec3::new(sx, 1.0, 1.0);
        let sh = Vec3::new(0.18 * k, 1.45 * k, 0.0);
        let ua = sh + dir * (0.1 * k);
        let fa = ua + dir * (0.3 * k * (1.0 + 0.2 * (k - 1.0)));
        let ha = fa + dir * (0.27 * k);
        let fi = ha + dir * (0.1 * k);
        let n = |s: &str| format!("{side}{s}");
        j.push((n("Shoulder"), Some("Spine2".into()), sh * m));
        j.push((n("Arm"), Some(n("Shoulder")), ua * m));
        j.push((n("ForeArm"), Some(n("Arm")), fa * m));
        j.push((n("Hand"), Some(n("ForeArm")), ha * m));
        j.push((n("HandIndex1"), Some(n("Hand")), fi * m));
        j.push((
            n("UpLeg"),
            Some("Hips".into()),
            Vec3::new(0.1 * k, 0.95 * k, 0.0) * m,
        ));
        j.push((
            n("Leg"),
            Some(n("UpLeg")),
            Vec3::new(0.1 * k, 0.5 * k, 0.0) * m,
        ));
        j.push((
            n("Foot"),
            Some(n("Leg")),
            Vec3::new(0.1 * k, 0.08 * k, 0.0) * m,
        ));
        j.push((
            n("ToeBase"),
            Some(n("Foot")),
            Vec3::new(0.1 * k, 0.0, 0.12 * k) * m,
        ));
    }
    let joints: Vec<(&str, Option<&str>, Vec3, Quat)> = j
        .iter()
        .enumerate()
        .map(|(i, (n, p, x))| (n.as_str(), p.as_deref(), *x, frame(i)))
        .collect();
    build(&joints, root)
}

fn same_rotation(a: Quat, b: Quat, eps: f32) -> bool {
    let (a, b) = (Vec4::from(a), Vec4::from(b));
    (a - b).abs().max_element() < eps || (a + b).abs().max_element() < eps
}

fn pose(skel: &Skeleton, clip: &Clip, t: f32) -> Vec<Vec3> {
    let mut locals = skel.rest.clone();
    clip.sample(t, &mut locals);
    model_positions(skel, &locals)
}

/// Angle between two directions, degrees (atan2: precise near 0°).
fn deg(a: Vec3, b: Vec3) -> f32 {
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

#[test]
fn retarget_t_pose_source_onto_a_pose_target() {
    // Source: BVH-like (identity joint frames), T-pose, Y-up.
    let src = humanoid(0.0, 1.0, &|_| Quat::IDENTITY, None);
    // Target: arms 45° down, 1.3× bigger with longer forearms, every joint with its own
    // frame, under a Z-up root node (the character stands along model +Z).
    let frame = |i: usize| {
        Quat::from_euler(
            glam::EulerRot::XYZ,
            0.3 * i as f32,
            -0.7 + 0.11 * i as f32,
            0.2 * (i % 5) as f32,
        )
    };
    let z_up = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    let tgt = humanoid(
        45f32.to_radians(),
        1.3,
        &frame,
        Some((Vec3::new(0.5, -0.2, 0.0), z_up)),
    );
    let sr = find_roles(&src, None, &[]).unwrap();
    let tr = find_roles(&tgt, None, &[]).unwrap();
    println!(
        "source:\n{}target:\n{}",
        sr.describe(&src),
        tr.describe(&tgt)
    );
    let bt = tr.body_frame(&tgt);
    println!("target body frame {bt:?}");
    assert!(bt.up.abs_diff_eq(Vec3::Z, 1e-4));

    // Clip: rest at t = 0, right upper arm straight up (−X → +Y: −90° about Z) at t = 1.
    let ua = src.find("RightArm").unwrap();
    let clip = Clip {
        name: "raise".into(),
        duration: 1.0,
        tracks: vec![Track {
            joint: ua,
            times: vec![0.0, 1.0],
            values: TrackValues::Rotation(vec![
                Quat::IDENTITY,
                Quat::from_rotation_z(-90f32.to_radians()),
            ]),
            interpolation: Interpolation::Linear,
        }],
    };
    let sp = pose(&src, &clip, 1.0);
    let fa = src.find("RightForeArm").unwrap();
    println!(
        "source right upper arm at t=1: {}",
        (sp[fa] - sp[ua]).normalize()
    );

    let out = retarget_clip(&src, &sr, &clip, &tgt, &tr, "raise", 10.0).unwrap();
    // Morph weights animate the source's own meshes: the retargeted clip has none.
    let mut with_weights = clip.clone();
    with_weights.tracks.push(Track {
        joint: ua,
        times: vec![0.0, 1.0],
        values: TrackValues::Weights(vec![0.0, 1.0]),
        interpolation: Interpolation::Linear,
    });
    let dropped = retarget_clip(&src, &sr, &with_weights, &tgt, &tr, "raise", 10.0).unwrap();
    assert_eq!(dropped.tracks.len(), out.tracks.len());
    assert!(!dropped
        .tracks
        .iter()
        .any(|t| matches!(t.values, TrackValues::Weights(_))));
    let keys = out.tracks[0].times.len();
    println!(
        "output: {} tracks, {keys} keys, duration {}",
        out.tracks.len(),
        out.duration
    );
    assert_eq!(keys, 11);
    assert!(out.tracks.iter().all(|t| t.joint < tgt.len()));
    let hips_t = tr.hips;
    assert!(out
        .tracks
        .iter()
        .any(|t| t.joint == hips_t && matches!(t.values, TrackValues::Translation(_))));

    // t = 0: the target stays at its own rest (A-pose).
    let mut locals = tgt.rest.clone();
    out.sample(0.0, &mut locals);
    let mut worst_rot = 0f32;
    let mut worst_pos = 0f32;
    for ((l, r), name) in locals.iter().zip(&tgt.rest).zip(&tgt.names) {
        let (a, b) = (Vec4::from(l.rotation), Vec4::from(r.rotation));
        worst_rot = worst_rot.max((a - b).abs().max_element().min((a + b).abs().max_element()));
        worst_pos = worst_pos.max((l.translation - r.translation).abs().max_element());
        assert!(
            same_rotation(l.rotation, r.rotation, 1e-4),
            "t=0 joint {name}: {} vs rest {}",
            l.rotation,
            r.rotation
        );
    }
    println!("t=0: max |Δq| vs rest {worst_rot:.2e}, max |Δt| {worst_pos:.2e}");
    assert!(worst_pos < 1e-4);

    // t = 1: the target's right upper arm points along its up axis.
    let (tua, tfa) = (tr.arms[R].upper_arm, tr.arms[R].forearm);
    let p = pose(&tgt, &out, 1.0);
    let d = (p[tfa] - p[tua]).normalize();
    let err = deg(d, bt.up);
    println!(
        "t=1: target right upper arm direction {d} (body up {}), {err:.3}° off",
        bt.up
    );
    assert!(err < 2.0, "{err}°");
    // The rest of the body did not move: left arm and spine keep their rest directions.
    let rest = model_positions(&tgt, &tgt.rest);
    let (lua, lfa) = (tr.arms[0].upper_arm, tr.arms[0].forearm);
    let e_left = deg(p[lfa] - p[lua], rest[lfa] - rest[lua]);
    let e_head = (p[tr.head] - rest[tr.head]).length();
    // The forearm keeps its rest bend relative to the upper arm: straight.
    let (th, tf) = (tr.arms[R].hand, tr.arms[R].forearm);
    let e_fore = deg(p[th] - p[tf], d);
    println!("t=1: left upper arm moved {e_left:.4}°, head moved {e_head:.2e}, right forearm vs upper arm {e_fore:.4}°");
    assert!(e_left < 0.01 && e_head < 1e-4 && e_fore < 0.05);
    // Halfway (45° raise, i.e. arm 45° above the horizontal): between rest and up.
    let p = pose(&tgt, &out, 0.5);
    let d = (p[tfa] - p[tua]).normalize();
    let elev = 90.0 - deg(d, bt.up);
    println!("t=0.5: target right upper arm elevation {elev:.2}° (source: 45° up from horizontal; target rest −45°)");
    assert!(elev > 0.0 && elev < 45.0 + 1e-3);

    // Sweep: the source right arm from straight down to straight up in the frontal plane
    // (elevation −90° → +90°); the target's elevation rises monotonically, from straight
    // down to its rest (−45°) at the source rest (0°) to straight up.
    let n = 180;
    let sweep = Clip {
        name: "sweep".into(),
        duration: 1.0,
        tracks: vec![Track {
            joint: ua,
            times: (0..=n).map(|k| k as f32 / n as f32).collect(),
            values: TrackValues::Rotation(
                (0..=n)
                    .map(|k| Quat::from_rotation_z((90.0 - k as f32).to_radians()))
                    .collect(),
            ),
            interpolation: Interpolation::Linear,
        }],
    };
    let out = retarget_clip(&src, &sr, &sweep, &tgt, &tr, "sweep", n as f32).unwrap();
    let elevs: Vec<f32> = (0..=n)
        .map(|k| {
            let p = pose(&tgt, &out, k as f32 / n as f32);
            90.0 - deg(p[tfa] - p[tua], bt.up)
        })
        .collect();
    let min_step = elevs
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f32::INFINITY, f32::min);
    println!(
        "sweep: source elevation −90, −45, 0, 20, 45, 90 → target {:.2}, {:.2}, {:.2}, {:.2}, {:.2}, {:.2}; min step {min_step:.3}°/°",
        elevs[0], elevs[45], elevs[90], elevs[110], elevs[135], elevs[180]
    );
    assert!(min_step > 0.0);
    assert!((elevs[90] + 45.0).abs() < 0.01);
    assert!((elevs[180] - 90.0).abs() < 0.01 && (elevs[0] + 90.0).abs() < 0.01);
}

#[test]
fn retarget_rejects_bad_input() {
    let src = humanoid(0.0, 1.0, &|_| Quat::IDENTITY, None);
    let sr = find_roles(&src, None, &[]).unwrap();
    let good = Clip {
        name: "c".into(),
        duration: 1.0,
        tracks: vec![],
    };
    let bad_track = |joint: usize, times: Vec<f32>, n: usize| Clip {
        name: "c".into(),
        duration: 1.0,
        tracks: vec![Track {
            joint,
            times,
            values: TrackValues::Rotation(vec![Quat::IDENTITY; n]),
            interpolation: Interpolation::Linear,
        }],
    };
    let run = |c: &Clip, rate: f32| retarget_clip(&src, &sr, c, &src, &sr, "x", rate);
    assert!(run(&good, 30.0).is_ok());
    for (what, c, rate) in [
        ("joint out of range", bad_track(999, vec![0.0], 1), 30.0),
        ("no keys", bad_track(0, vec![], 0), 30.0),
        ("unsorted", bad_track(0, vec![0.5, 0.1], 2), 30.0),
        ("count mismatch", bad_track(0, vec![0.0, 1.0], 1), 30.0),
        ("zero rate", good.clone(), 0.0),
        ("nan rate", good.clone(), f32::NAN),
        ("too many keys", good.clone(), 1e9),
    ] {
        let e = run(&c, rate).unwrap_err();
        println!("{what}: {e}");
    }
    let mut bad_roles = sr.clone();
    bad_roles.head = 500;
    let e = retarget_clip(&src, &bad_roles, &good, &src, &sr, "x", 30.0).unwrap_err();
    println!("bad roles: {e}");
    let mut nan = good.clone();
    nan.duration = f32::NAN;
    println!("nan duration: {}", run(&nan, 30.0).unwrap_err());
    // Identity retarget (same rig both sides) reproduces the source pose.
    let ua = src.find("RightArm").unwrap();
    let q = Quat::from_euler(glam::EulerRot::ZYX, -1.0, 0.4, 0.3);
    let c = Clip {
        name: "c".into(),
        duration: 0.5,
        tracks: vec![Track {
            joint: ua,
            times: vec![0.0],
            values: TrackValues::Rotation(vec![q]),
            interpolation: Interpolation::Linear,
        }],
    };
    let out = run(&c, 30.0).unwrap();
    let (a, b) = (pose(&src, &c, 0.25), pose(&src, &out, 0.25));
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f32::max);
    println!("self-retarget: max joint position difference {worst:.2e}");
    assert!(worst < 1e-4);
}

// ---------------------------------------------------------------------------------
// Real files

use crate::shared;

struct Rig {
    name: String,
    skel: Skeleton,
    roles: RoleMap,
}

/// Heights along the rig's rest body up axis of (right hand, head, hips) per time.
fn heights(rig: &Rig, clip: &Clip, times: &[f32]) -> Vec<(f32, f32, f32)> {
    let up = rig.roles.body_frame(&rig.skel).up;
    let hand = rig.roles.arms[Side::Right.index()].hand;
    times
        .iter()
        .map(|&t| {
            let p = pose(&rig.skel, clip, t);
            (
                p[hand].dot(up),
                p[rig.roles.head].dot(up),
                p[rig.roles.hips].dot(up),
            )
        })
        .collect()
}

#[test]
fn retarget_cmu_onto_robot_and_builtin() {
    let mut targets: Vec<Rig> = Vec::new();
    let builtin = FILES.iter().find(|f| f.name == "character.glb").unwrap();
    let mut add_target = |name: &str, bytes: &[u8]| {
        let a = import_gltf(bytes).unwrap();
        let roles = find_roles(&a.skeleton, Some(&a.skin_joints), &[]).unwrap();
        targets.push(Rig {
            name: name.into(),
            skel: a.skeleton,
            roles,
        });
    };
    add_target("character.glb", builtin.bytes);
    if let Some(b) = shared("robotexpressive-quaternius-cc0/RobotExpressive.glb") {
        add_target("RobotExpressive.glb", &b);
    }
    let mut any_above = false;
    let mut found = false;
    for rel in [
        "cmu-mocap-13_26-via-gz-common/13_26.bvh",
        "cmu-mocap-131_01-via-bvh11/131_01.bvh",
    ] {
        let Some(bytes) = shared(rel) else { continue };
        found = true;
        let m = parse_bvh(&String::from_utf8_lossy(&bytes)).unwrap();
        let unit = m.guess_unit_scale();
        let skel = m.skeleton_scaled(unit);
        let roles = find_roles(&skel, None, &[]).unwrap();
        let clip = m.to_clip(rel, unit);
        let src = Rig {
            name: rel.into(),
            skel,
            roles,
        };
        let rate = 1.0 / m.frame_time_s;
        let t0 = std::time::Instant::now();
        let mut outs = Vec::new();
        for tg in &targets {
            let out = retarget_clip(&src.skel, &src.roles, &clip, &tg.skel, &tg.roles, rel, rate)
                .unwrap_or_else(|e| panic!("{rel} → {}: {e}", tg.name));
            outs.push(out);
        }
        let times = outs[0].tracks[0].times.clone();
        println!(
            "{rel}: {} frames, {} output keys per target at {rate:.1} Hz, retargeted onto {} targets in {:.2?}",
            m.frames.len(),
            times.len(),
            targets.len(),
            t0.elapsed()
        );
        let hs = heights(&src, &clip, &times);
        let rest_len = {
            let p = model_positions(&src.skel, &src.skel.rest);
            (p[src.roles.head] - p[src.roles.hips]).length()
        };
        let above: Vec<usize> = (0..times.len()).filter(|&k| hs[k].0 > hs[k].1).collect();
        let below: Vec<usize> = (0..times.len())
            .filter(|&k| hs[k].0 < hs[k].2 - 0.1 * rest_len)
            .collect();
        let runs = frame_runs(&above);
        println!(
            "  source frames with the right hand above the head: {} of {} ({runs}); clearly below the hips: {}",
            above.len(),
            times.len(),
            below.len()
        );
        any_above |= !above.is_empty();
        for (tg, out) in targets.iter().zip(&outs) {
            assert!(out.tracks.iter().all(|t| t.joint < tg.skel.len()));
            let ht = heights(tg, out, &times);
            let agree_above = above.iter().filter(|&&k| ht[k].0 > ht[k].1).count();
            let agree_below = below.iter().filter(|&&k| ht[k].0 < ht[k].1).count();
            let ratio = |a: usize, n: usize| if n == 0 { 1.0 } else { a as f32 / n as f32 };
            let (ra, rb) = (
                ratio(agree_above, above.len()),
                ratio(agree_below, below.len()),
            );
            // Hips height sanity (standing rig stays on its feet: hips within the rest
            // hips height ± 60 %).
            let rest = model_positions(&tg.skel, &tg.skel.rest);
            let up = tg.roles.body_frame(&tg.skel).up;
            let min_foot = rest.iter().map(|p| p.dot(up)).fold(f32::INFINITY, f32::min);
            let hips_rest = rest[tg.roles.hips].dot(up) - min_foot;
            let hips_mean = ht.iter().map(|h| h.2 - min_foot).sum::<f32>() / ht.len() as f32;
            println!(
                "  → {}: hand above head in {agree_above}/{} source-above frames ({:.1} %), \
                 below head in {agree_below}/{} source-below-hips frames ({:.1} %); \
                 hips height mean {hips_mean:.3} vs rest {hips_rest:.3}",
                tg.name,
                above.len(),
                100.0 * ra,
                below.len(),
                100.0 * rb,
            );
            assert!(ra >= 0.9, "{rel} → {}: above-head agreement {ra}", tg.name);
            assert!(rb >= 0.9, "{rel} → {}: below agreement {rb}", tg.name);
            assert!(
                (hips_mean - hips_rest).abs() < 0.6 * hips_rest,
                "{rel} → {}: hips height {hips_mean} vs rest {hips_rest}",
                tg.name
            );
        }
    }
    if found {
        assert!(
            any_above,
            "no source file raises the right hand above the head"
        );
    }
}

/// `a..b` runs of consecutive frame indices, e.g. `120..180, 400..410`.
fn frame_runs(frames: &[usize]) -> String {
    let mut runs: Vec<String> = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let start = frames[i];
        let mut end = start;
        while i + 1 < frames.len() && frames[i + 1] == end + 1 {
            i += 1;
            end = frames[i];
        }
        runs.push(if start == end {
            format!("{start}")
        } else {
            format!("{start}..={end}")
        });
        i += 1;
    }
    if runs.is_empty() {
        "none".into()
    } else {
        runs.join(", ")
    }
}
