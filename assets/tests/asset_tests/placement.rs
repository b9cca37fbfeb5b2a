//! Self-checks of the poses and the scene placements, with the crate's own
//! forward kinematics and skinning.

use glam::Vec3;
use viswarp_assets::character;
use viswarp_assets::environments::*;
use viswarp_assets::skeleton::*;

#[test]
fn wave_right_hand_is_raised_and_pillar_hides_part_of_it() {
    let ch = character::build();
    let clip = ch.clips.iter().find(|c| c.name == "wave_right").unwrap();
    let pose = clip.pose(&ch.skeleton, 0.5);
    // skinned hand joint: the joint's global position
    let g = ch.skeleton.globals(&pose);
    let hand = g[HAND_R].w_axis.truncate();
    let shoulder = g[UPPER_ARM_R].w_axis.truncate();
    println!("wave_right t=0.5: hand_r joint {hand:?}, shoulder {shoulder:?}");
    assert!(hand.y > 1.5 && hand.y > shoulder.y + 0.2, "hand {hand:?}");
    assert!(hand.x < -0.2, "right hand must be on -X: {hand:?}");
    let verts = ch.skinned("hand_r", &pose);
    let c = verts.iter().copied().sum::<Vec3>() / verts.len() as f32;
    assert!(c.y > 1.6, "hand mesh centre {c:?}");

    let (lo, hi) = pillar_box(&ch);
    println!("pillar box {lo:?} .. {hi:?}");
    assert!((hi - lo - Vec3::new(0.35, 2.6, 0.35)).abs().max_element() < 1e-4);
    assert!(lo.y.abs() < 1e-6);
    let centre = wave_right_hand_centre(&ch);
    assert!(
        segment_hits_box(CAMERA_POS, centre, lo, hi) || occluded_fraction(&[centre], lo, hi) == 0.0
    );
    let frac = occluded_fraction(&verts, lo, hi);
    println!("hand vertices hidden by the pillar: {frac}");
    assert!((0.3..=0.7).contains(&frac), "{frac}");
    // the segment camera -> hand joint region crosses the pillar for some hand points
    assert!(verts
        .iter()
        .any(|v| segment_hits_box(CAMERA_POS, *v, lo, hi)));
    // the head is never hidden during the whole clip
    for k in 0..clip.frames() {
        let pose = clip.pose(&ch.skeleton, k as f32 / 30.0);
        let head = ch.skinned("head", &pose);
        assert_eq!(occluded_fraction(&head, lo, hi), 0.0, "frame {k}");
    }
}

#[test]
fn show_object_palm_up_and_tablet_flat() {
    let ch = character::build();
    let clip = ch.clips.iter().find(|c| c.name == "show_object").unwrap();
    let (t, r) = viswarp_assets::props::tablet_offset(&ch.skeleton);
    let off = glam::Mat4::from_rotation_translation(r, t);
    for k in 0..clip.frames() {
        let pose = clip.pose(&ch.skeleton, k as f32 / 30.0);
        let g = ch.skeleton.globals(&pose);
        let tab = g[HAND_R] * off;
        let up = tab.transform_vector3(Vec3::Y).normalize();
        assert!(up.y > 0.98, "tablet normal {up:?}");
        let origin = tab.w_axis.truncate();
        let centre = tab.transform_point3(Vec3::new(0.0, 0.006, 0.09));
        assert!(
            origin.z > 0.25 && centre.y > 1.1 && centre.y < 1.4,
            "tablet at {centre:?}"
        );
        // forearm roughly horizontal
        let fa = (g[HAND_R].w_axis - g[FOREARM_R].w_axis)
            .truncate()
            .normalize();
        assert!(fa.y.abs() < 0.2 && fa.z > 0.9, "forearm {fa:?}");
    }
    // the tablet rests just above the palm surface at rest: no hand vertex inside the tablet box
    let rest = ch.skeleton.rest_pose();
    let g = ch.skeleton.globals(&rest);
    let inv = (g[HAND_R] * off).inverse();
    for v in &ch.part("hand_r").mesh.positions {
        let p = inv.transform_point3(*v);
        let inside = p.x.abs() < 0.125 && p.y > 0.0 && p.y < 0.012 && p.z > 0.0 && p.z < 0.18;
        assert!(!inside, "hand vertex inside the tablet: {p:?}");
    }
}

#[test]
fn crouch_keeps_feet_planted() {
    let ch = character::build();
    let clip = ch.clips.iter().find(|c| c.name == "crouch").unwrap();
    let pose = clip.pose(&ch.skeleton, 1.5);
    let g = ch.skeleton.globals(&pose);
    let hips = g[HIPS].w_axis.truncate();
    assert!((hips.y - 0.50).abs() < 1e-4, "{hips:?}");
    for f in [FOOT_L, FOOT_R] {
        let p = g[f].w_axis.truncate();
        assert!((p - ch.skeleton.rest_pos[f]).length() < 0.01, "{p:?}");
    }
    let knee = g[CALF_L].w_axis.truncate();
    assert!(knee.z > 0.2, "knee forward {knee:?}");
    let legs = ch.skinned("leg_l", &pose);
    let min_y = legs.iter().map(|v| v.y).fold(f32::INFINITY, f32::min);
    assert!(min_y > -0.02, "{min_y}");
}

#[test]
fn limbs_stay_out_of_the_torso() {
    // hand and forearm vertices never enter the torso's rough ellipsoid core
    let ch = character::build();
    for clip in &ch.clips {
        for k in (0..clip.frames()).step_by(5) {
            let pose = clip.pose(&ch.skeleton, k as f32 / 30.0);
            let g = ch.skeleton.globals(&pose);
            let chest = g[SPINE_03];
            let inv = chest.inverse();
            for tag in ["hand_l", "hand_r", "forearm_l", "forearm_r"] {
                for v in ch.skinned(tag, &pose) {
                    let p = inv.transform_point3(v); // chest frame (identity rest rotation)
                    let q = Vec3::new(p.x / 0.14, (p.y + 0.1) / 0.3, p.z / 0.09);
                    assert!(
                        q.length() > 1.0,
                        "{} frame {k}: {tag} vertex inside the torso {p:?}",
                        clip.name
                    );
                }
            }
        }
    }
}
