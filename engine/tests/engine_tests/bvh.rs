//! BVH (Biovision Hierarchy) import: hand-written files with hand-computed poses, odd
//! number formats, every malformed case, and the two CMU files from `shared/data`.
use glam::{Mat4, Quat, Vec3, Vec4};
use viswarp_engine::rig::{local_to_model, TrackValues, Transform};
use viswarp_engine::scene::bvh::*;

const EPS: f32 = 1e-5;

fn close(a: Vec3, b: Vec3) -> bool {
    (a - b).abs().max_element() < EPS
}

fn assert_close(a: Vec3, b: Vec3, what: &str) {
    assert!(close(a, b), "{what}: got {a}, want {b}");
}

/// Same rotation (q or −q) within `eps` per component.
fn same_rotation(a: Quat, b: Quat, eps: f32) -> bool {
    let (a, b) = (Vec4::from(a), Vec4::from(b));
    (a - b).abs().max_element() < eps || (a + b).abs().max_element() < eps
}

/// Model matrices of one frame (translations scaled by `unit`).
fn fk(m: &BvhMotion, frame: usize, unit: f32) -> Vec<Mat4> {
    let locals = m.frame_locals(frame, unit);
    let mut model = vec![Mat4::IDENTITY; m.skeleton.len()];
    local_to_model(&m.skeleton, Mat4::IDENTITY, &locals, 0, &mut model);
    model
}

fn origin(m: &Mat4) -> Vec3 {
    m.w_axis.truncate()
}

/// Three joints, six channels each: Hips ZXY, Spine ZYX, Head ZXY; CRLF lines.
/// Frame 1: Hips at (10,0,0) with Zrot 90; Spine at (1,0,0) with Yrot 90, Xrot 90;
/// Head at (0,0,2) with Zrot 90, Xrot 90.
const TINY: &str = "HIERARCHY\r\n\
ROOT Hips\r\n\
{\r\n\
\tOFFSET 0.0 0.0 0.0\r\n\
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n\
\tJOINT Spine\r\n\
\t{\r\n\
\t\tOFFSET 1.0 0.0 0.0\r\n\
\t\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\r\n\
\t\tJOINT Head\r\n\
\t\t{\r\n\
\t\t\tOFFSET 0 0 2\r\n\
\t\t\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n\
\t\t\tEnd Site\r\n\
\t\t\t{\r\n\
\t\t\t\tOFFSET 0 0.5 0\r\n\
\t\t\t}\r\n\
\t\t}\r\n\
\t}\r\n\
}\r\n\
MOTION\r\n\
Frames: 2\r\n\
Frame Time: 0.04\r\n\
0 0 0 0 0 0 1 0 0 0 0 0 0 0 2 0 0 0\r\n\
10 0 0 90 0 0 1 0 0 0 90 90 0 0 2 90 90 0\r\n";

#[test]
fn bvh_tiny_hierarchy_and_fk() {
    let m = parse_bvh(TINY).unwrap();
    assert_eq!(m.skeleton.names, ["Hips", "Spine", "Head"]);
    assert_eq!(m.skeleton.parents, [None, Some(0), Some(1)]);
    let offsets: Vec<Vec3> = m.skeleton.rest.iter().map(|t| t.translation).collect();
    assert_eq!(
        offsets,
        [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 2.0)
        ]
    );
    assert!(m.skeleton.rest.iter().all(|t| t.rotation == Quat::IDENTITY));
    use Channel::*;
    assert_eq!(
        m.channels[0],
        [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]
    );
    assert_eq!(
        m.channels[1],
        [Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation]
    );
    assert_eq!(m.channel_count(), 18);
    assert_eq!(m.frames.len(), 2);
    assert_eq!(m.frame_time_s, 0.04);
    assert!((m.duration_s() - 0.04).abs() < 1e-7);
    assert_eq!(m.end_sites, [(2, Vec3::new(0.0, 0.5, 0.0))]);

    // Frame 0: rest pose.
    let model = fk(&m, 0, 1.0);
    assert_close(origin(&model[2]), Vec3::new(1.0, 0.0, 2.0), "frame 0 head");

    // Frame 1, by hand:
    //   Spine = (10,0,0) + Rz90·(1,0,0) = (10,1,0)                    (+X → +Y)
    //   Spine rotation ZYX = Ry90·Rx90: (0,0,2) → Rx90 → (0,−2,0) → Ry90 → (0,−2,0)
    //   Head  = (10,1,0) + Rz90·(0,−2,0) = (10,1,0) + (2,0,0) = (12,1,0)
    //   End site: Head ZXY = Rz90·Rx90: (0,.5,0) → (0,0,.5); Spine: → (0,−.5,0);
    //   Hips Rz90: → (.5,0,0); so (12.5,1,0).
    let model = fk(&m, 1, 1.0);
    assert_close(origin(&model[0]), Vec3::new(10.0, 0.0, 0.0), "frame 1 hips");
    assert_close(
        origin(&model[1]),
        Vec3::new(10.0, 1.0, 0.0),
        "frame 1 spine",
    );
    assert_close(origin(&model[2]), Vec3::new(12.0, 1.0, 0.0), "frame 1 head");
    let end = model[2].transform_point3(m.end_sites[0].1);
    assert_close(end, Vec3::new(12.5, 1.0, 0.0), "frame 1 end site");

    // Order matters: ZYX on the spine is Ry·Rx, not Rx·Ry.
    let locals = m.frame_locals(1, 1.0);
    let zyx = Quat::from_rotation_y(90f32.to_radians()) * Quat::from_rotation_x(90f32.to_radians());
    assert!(same_rotation(locals[1].rotation, zyx, EPS));
    let wrong =
        Quat::from_rotation_x(90f32.to_radians()) * Quat::from_rotation_y(90f32.to_radians());
    assert!(!same_rotation(locals[1].rotation, wrong, 1e-2));

    // Scaled: 2 cm per unit.
    let model = fk(&m, 1, 0.02);
    assert_close(origin(&model[2]), Vec3::new(0.24, 0.02, 0.0), "scaled head");
    let sk = m.skeleton_scaled(0.02);
    assert_close(
        sk.rest[1].translation,
        Vec3::new(0.02, 0.0, 0.0),
        "scaled rest",
    );
}

#[test]
fn bvh_tiny_clip_matches_frames() {
    let m = parse_bvh(TINY).unwrap();
    let clip = m.to_clip("tiny", 0.5);
    assert_eq!(clip.name, "tiny");
    assert!((clip.duration - 0.04).abs() < 1e-7);
    // Every joint: a translation and a rotation track.
    assert_eq!(clip.tracks.len(), 6);
    for tr in &clip.tracks {
        assert_eq!(tr.times, [0.0, 0.04]);
    }
    let sk = m.skeleton_scaled(0.5);
    for frame in 0..2 {
        let mut locals = sk.rest.clone();
        clip.sample(frame as f32 * m.frame_time_s, &mut locals);
        let want = m.frame_locals(frame, 0.5);
        for j in 0..3 {
            assert_close(
                locals[j].translation,
                want[j].translation,
                "clip translation",
            );
            assert!(same_rotation(locals[j].rotation, want[j].rotation, EPS));
        }
    }
    // Halfway: the root translation is interpolated.
    let mut locals = sk.rest.clone();
    clip.sample(0.02, &mut locals);
    assert_close(
        locals[0].translation,
        Vec3::new(2.5, 0.0, 0.0),
        "halfway root",
    );
}

/// 3-channel root, odd numbers, tabs, spaces, LF, a subset of channels, a joint without
/// channels, trailing blank lines.
const ODD: &str = "  HIERARCHY  \n\
ROOT\tpelvis\n\
{\n\
   OFFSET\t.5  -.5\t+3\n\
   CHANNELS 3 Zrotation Yrotation Xrotation   \n\
   JOINT knee {\n\
      OFFSET 1e-3 1.E+2 -0\n\
      CHANNELS 2 Yposition Xrotation\n\
      End Site\n\
      {\n\
         OFFSET 0 -2.5e+1 0\n\
      }\n\
   }\n\
   JOINT tail\n\
   {\n\
      OFFSET 0 0 -1\n\
      CHANNELS 0\n\
      End Site {\n\
         OFFSET 0 0 -.25\n\
      }\n\
   }\n\
}\n\
MOTION\n\
Frames:\t3\n\
Frame Time: .0083333\n\
0 0 0 0 0\n\
\t-.5 1e1 +2\t7.5 1.E+1  \n\
90 0 0 -3 -90\n\
\n\
\n";

#[test]
fn bvh_odd_numbers_and_three_channel_root() {
    let m = parse_bvh(ODD).unwrap();
    assert_eq!(m.skeleton.names, ["pelvis", "knee", "tail"]);
    assert_eq!(m.skeleton.parents, [None, Some(0), Some(0)]);
    assert_eq!(m.skeleton.rest[0].translation, Vec3::new(0.5, -0.5, 3.0));
    assert_eq!(m.skeleton.rest[1].translation, Vec3::new(1e-3, 100.0, 0.0));
    assert_eq!(m.channels[1], [Channel::Yposition, Channel::Xrotation]);
    assert!(m.channels[2].is_empty());
    assert_eq!(
        m.end_sites,
        [
            (1, Vec3::new(0.0, -25.0, 0.0)),
            (2, Vec3::new(0.0, 0.0, -0.25))
        ]
    );
    assert_eq!(m.frames.len(), 3);
    assert_eq!(m.frame_time_s, 0.0083333);
    assert_eq!(m.frames[1], [-0.5, 10.0, 2.0, 7.5, 10.0]);

    // Root without position channels keeps its OFFSET; knee's Yposition replaces only y.
    let l = m.frame_locals(1, 1.0);
    assert_eq!(l[0].translation, Vec3::new(0.5, -0.5, 3.0));
    assert_eq!(l[1].translation, Vec3::new(1e-3, 7.5, 0.0));
    let want = Quat::from_rotation_z((-0.5f32).to_radians())
        * Quat::from_rotation_y(10f32.to_radians())
        * Quat::from_rotation_x(2f32.to_radians());
    assert!(same_rotation(l[0].rotation, want, EPS));
    assert_eq!(
        l[2],
        Transform {
            translation: Vec3::new(0.0, 0.0, -1.0),
            ..Transform::IDENTITY
        }
    );

    // Frame 2: root Zrot 90 maps the knee's +X offset (1e-3) to +Y, Yposition -3.
    let model = fk(&m, 2, 1.0);
    assert_close(
        origin(&model[1]),
        Vec3::new(0.5 + 3.0, -0.5 + 1e-3, 3.0),
        "odd knee",
    );

    let clip = m.to_clip("odd", 1.0);
    let kinds: Vec<(usize, &str)> = clip
        .tracks
        .iter()
        .map(|t| {
            let k = match t.values {
                TrackValues::Translation(_) => "T",
                TrackValues::Rotation(_) => "R",
                TrackValues::Scale(_) => "S",
                TrackValues::Weights(_) => "W",
            };
            (t.joint, k)
        })
        .collect();
    assert_eq!(kinds, [(0, "R"), (1, "T"), (1, "R")]);
    assert!((clip.duration - 2.0 * 0.0083333).abs() < 1e-7);
}

#[test]
fn bvh_several_roots_and_lenient_layout() {
    let text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n}\n\
ROOT b\n{\nOFFSET 1 2 3\nCHANNELS 1 Yrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n\
MOTION\nFrames: 1\nFrame Time: 1\n4 5 6 30";
    let m = parse_bvh(text).unwrap();
    assert_eq!(m.skeleton.parents, [None, None]);
    assert_eq!(m.frames, [vec![4.0, 5.0, 6.0, 30.0]]);
    assert_eq!(m.duration_s(), 0.0);
    let model = fk(&m, 0, 1.0);
    assert_close(origin(&model[0]), Vec3::new(4.0, 5.0, 6.0), "root a");
    assert_close(origin(&model[1]), Vec3::new(1.0, 2.0, 3.0), "root b");
    // A one-frame clip: keys at 0 only.
    let clip = m.to_clip("one", 1.0);
    assert_eq!(clip.duration, 0.0);
    assert!(clip.tracks.iter().all(|t| t.times == [0.0]));

    // Zero frames: parses, no tracks.
    let text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n\n";
    let m = parse_bvh(text).unwrap();
    assert!(m.frames.is_empty());
    assert!(m.to_clip("none", 1.0).tracks.is_empty());
}

/// `TINY` with `from` replaced by `to` (exactly once).
fn tiny_with(from: &str, to: &str) -> String {
    assert_eq!(TINY.matches(from).count(), 1, "{from:?} must occur once");
    TINY.replacen(from, to, 1)
}

fn expect_err(text: &str, words: &[&str]) {
    let e = match parse_bvh(text) {
        Ok(_) => panic!("expected an error containing {words:?}"),
        Err(e) => e.to_string(),
    };
    for w in words {
        assert!(
            e.to_lowercase().contains(&w.to_lowercase()),
            "error {e:?} should mention {w:?}"
        );
    }
}

#[test]
fn bvh_malformed_inputs_are_errors() {
    // Truncated inside the hierarchy, inside MOTION's header, inside the rows.
    let cut = TINY.find("JOINT Head").unwrap();
    expect_err(&TINY[..cut], &["end of file", "line"]);
    let cut = TINY.find("Frame Time").unwrap();
    expect_err(&TINY[..cut], &["Frame Time"]);
    let cut = TINY.rfind("10 0 0 90").unwrap();
    expect_err(&TINY[..cut], &["Frames", "line 22"]);
    let cut = TINY.rfind("90 90 0").unwrap();
    expect_err(&TINY[..cut], &["values", "line 25"]);
    // Missing MOTION.
    let cut = TINY.find("MOTION").unwrap();
    expect_err(&TINY[..cut], &["MOTION"]);
    // Frames: count vs rows.
    expect_err(
        &tiny_with("Frames: 2", "Frames: 3"),
        &["Frames: 3", "2 frame rows"],
    );
    expect_err(
        &tiny_with("Frames: 2", "Frames: 1"),
        &["more frame rows", "line 25"],
    );
    expect_err(&tiny_with("Frames: 2", "Frames: two"), &["Frames"]);
    expect_err(&tiny_with("Frames: 2", "Frames: -2"), &["Frames"]);
    expect_err(&tiny_with("Frames: 2", "Frame: 2"), &["Frames"]);
    parse_bvh(&format!("{TINY}\r\n\r\n  \r\n\t\n")).expect("trailing blank lines are fine");
    // Row lengths.
    expect_err(
        &tiny_with("2 90 90 0\r\n", "2 90 90\r\n"),
        &["17 values", "18 channels", "line 25"],
    );
    expect_err(
        &tiny_with("2 90 90 0\r\n", "2 90 90 0 1\r\n"),
        &["19 values", "line 25"],
    );
    // Non-finite and non-numeric values.
    for bad in ["NaN", "nan", "inf", "-inf", "infinity", "1e39"] {
        expect_err(
            &tiny_with("2 90 90 0\r\n", &format!("2 90 90 {bad}\r\n")),
            &["finite", "line 25"],
        );
    }
    expect_err(
        &tiny_with("2 90 90 0\r\n", "2 90 90 0,5\r\n"),
        &["not a number", "line 25"],
    );
    expect_err(
        &tiny_with("OFFSET 0 0 2", "OFFSET 0 nan 2"),
        &["finite", "line 12"],
    );
    expect_err(
        &tiny_with("OFFSET 0 0 2", "OFFSET 0 0"),
        &["OFFSET", "line 12"],
    );
    expect_err(
        &tiny_with("OFFSET 0 0 2", "OFFSET 0 0 2 3"),
        &["OFFSET", "line 12"],
    );
    // Frame time.
    for bad in ["0", "-0.04", "NaN", "inf", "1e-50", "x"] {
        expect_err(
            &tiny_with("Frame Time: 0.04", &format!("Frame Time: {bad}")),
            &["Frame Time", "line 23"],
        );
    }
    // Channels.
    expect_err(
        &tiny_with("Zrotation Yrotation Xrotation", "Zrotation Yrotation Xrot"),
        &["channel", "Xrot", "line 9"],
    );
    expect_err(
        &tiny_with(
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation",
            "CHANNELS 5 Xposition Yposition Zposition Zrotation Yrotation",
        ),
        &["CHANNELS", "5", "6", "line 9"],
    );
    expect_err(
        &tiny_with(
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation",
            "CHANNELS 7 Xposition Yposition Zposition Zrotation Yrotation",
        ),
        &["CHANNELS", "line 9"],
    );
    expect_err(
        &tiny_with(
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation",
            "CHANNELS six Xposition Yposition Zposition Zrotation Yrotation",
        ),
        &["CHANNELS", "line 9"],
    );
    // Braces.
    expect_err(
        &tiny_with("\t\t}\r\n\t}\r\n}\r\n", "\t\t}\r\n\t}\r\n}\r\n}\r\n"),
        &["brace", "line 21"],
    );
    expect_err(
        &tiny_with("\t\t}\r\n\t}\r\n}\r\n", "\t\t}\r\n\t}\r\n"),
        &["brace", "MOTION"],
    );
    expect_err(
        &tiny_with("\t\tJOINT Head\r\n\t\t{\r\n", "\t\tJOINT Head\r\n"),
        &["'{'", "JOINT Head"],
    );
    expect_err(
        &tiny_with("\t{\r\n\t\tOFFSET 1.0", "\t{\r\n\t{\r\n\t\tOFFSET 1.0"),
        &["'{'"],
    );
    // Structure.
    expect_err("", &["HIERARCHY"]);
    expect_err("   \n\r\n", &["HIERARCHY"]);
    expect_err(
        "MOTION\nFrames: 0\nFrame Time: 1\n",
        &["HIERARCHY", "line 1"],
    );
    expect_err("HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 1\n", &["ROOT"]);
    expect_err(&tiny_with("JOINT Spine", "JOINT"), &["name", "line 6"]);
    expect_err(&tiny_with("JOINT Spine", "BONE Spine"), &["BONE", "line 6"]);
    expect_err(
        &tiny_with("End Site", "End Sight"),
        &["End Site", "line 14"],
    );
}

#[test]
fn bvh_limits() {
    // 1025 joints (a root with 1024 children) → error; 1024 → fine.
    let many = |n_children: usize| {
        let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
        for i in 0..n_children {
            s.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\n}}\n"));
        }
        s.push_str("}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n");
        s
    };
    let ok = parse_bvh(&many(1023)).unwrap();
    assert_eq!(ok.skeleton.len(), 1024);
    assert_eq!(ok.frames, [Vec::<f32>::new()]);
    expect_err(&many(1024), &["1024 joints"]);
    // Deep nesting: a chain of 1100 joints → error, not a stack overflow.
    let mut deep = String::from("HIERARCHY\n");
    for i in 0..1100 {
        deep.push_str(&format!(
            "{} j{i}\n{{\nOFFSET 0 1 0\n",
            if i == 0 { "ROOT" } else { "JOINT" }
        ));
    }
    expect_err(&deep, &["1024 joints"]);
    // Frames limit.
    expect_err(&tiny_with("Frames: 2", "Frames: 1000001"), &["1000000"]);
    expect_err(
        &tiny_with("Frames: 2", "Frames: 99999999999999999999999"),
        &["Frames"],
    );
}

#[test]
fn bvh_never_panics_on_prefixes() {
    // Every prefix of the hand-written files parses or fails cleanly.
    for text in [TINY, ODD] {
        for (i, _) in text.char_indices() {
            let _ = parse_bvh(&text[..i]);
        }
    }
}

fn read_data(rel: &str) -> Option<String> {
    crate::shared(rel).map(|b| String::from_utf8(b).expect("the CMU BVH files are UTF-8"))
}

const CMU_131: &str = "cmu-mocap-131_01-via-bvh11/131_01.bvh";
const CMU_13: &str = "cmu-mocap-13_26-via-gz-common/13_26.bvh";

fn describe(name: &str, m: &BvhMotion) {
    let unit = m.guess_unit_scale();
    println!(
        "{name}: {} joints, {} channels, {} frames, frame time {} s ({:.1} fps), duration {:.3} s, \
         rest height {:.3} units, guessed unit scale {unit:.5} m → height {:.3} m, {} end sites",
        m.skeleton.len(),
        m.channel_count(),
        m.frames.len(),
        m.frame_time_s,
        1.0 / m.frame_time_s,
        m.duration_s(),
        m.rest_height(),
        m.rest_height() * unit,
        m.end_sites.len(),
    );
    let model = fk(m, 0, 1.0);
    let ys = model.iter().map(|mm| origin(mm).y).chain(
        m.end_sites
            .iter()
            .map(|(j, o)| model[*j].transform_point3(*o).y),
    );
    let (lo, hi) = ys.fold((f32::MAX, f32::MIN), |(l, h), y| (l.min(y), h.max(y)));
    println!(
        "  frame-0 Y extent {:.3} units = {:.3} m",
        hi - lo,
        (hi - lo) * unit
    );
    for (j, o) in &m.end_sites {
        println!(
            "  end site under {:<16} {:>8.4?}",
            m.skeleton.names[*j],
            o.to_array()
        );
    }
    for j in 0..m.skeleton.len() {
        let parent = m.skeleton.parents[j].map_or("-", |p| m.skeleton.names[p].as_str());
        let chans: Vec<String> = m.channels[j].iter().map(|c| format!("{c:?}")).collect();
        println!(
            "  {j:2} {:<16} parent {:<14} offset {:>8.4?} {}",
            m.skeleton.names[j],
            parent,
            m.skeleton.rest[j].translation.to_array(),
            chans.join(" ")
        );
    }
}

/// Euler composition computed here, independent of the importer: the product of the
/// elementary rotations in channel order, f32.
fn euler(m: &BvhMotion, frame: usize) -> Vec<Quat> {
    let row = &m.frames[frame];
    let mut k = 0;
    m.channels
        .iter()
        .map(|chans| {
            let mut q = Quat::IDENTITY;
            for c in chans {
                let a = row[k].to_radians();
                k += 1;
                q *= match c {
                    Channel::Xrotation => Quat::from_rotation_x(a),
                    Channel::Yrotation => Quat::from_rotation_y(a),
                    Channel::Zrotation => Quat::from_rotation_z(a),
                    _ => Quat::IDENTITY,
                };
            }
            q
        })
        .collect()
}

fn check_cmu(rel: &str, names: &[&str], frames: usize) -> Option<BvhMotion> {
    let text = read_data(rel)?;
    let m = parse_bvh(&text).unwrap_or_else(|e| panic!("{rel}: {e}"));
    describe(rel, &m);
    assert!(m.skeleton.len() >= 20);
    assert_eq!(m.skeleton.len(), 31);
    assert_eq!(m.channel_count(), 96);
    assert_eq!(m.frames.len(), frames);
    assert!(m.frames.len() > 100);
    assert!(m.frame_time_s > 0.0 && m.frame_time_s < 0.1);
    assert!((m.frame_time_s - 1.0 / 120.0).abs() < 1e-6);
    for n in names {
        assert!(m.skeleton.find(n).is_some(), "{rel}: no joint {n}");
    }
    let unit = m.guess_unit_scale();
    let h = m.rest_height() * unit;
    assert!((1.3..2.1).contains(&h), "{rel}: height {h} m");
    assert!(
        (unit - CMU_UNIT_M).abs() < 1e-6,
        "{rel}: CMU units expected, got {unit}"
    );

    // Clip keys reproduce the Euler composition of the frame.
    let clip = m.to_clip(rel, unit);
    let sk = m.skeleton_scaled(unit);
    for frame in [0, 1, frames / 2, frames - 2, frames - 1] {
        let mut locals = sk.rest.clone();
        clip.sample(frame as f32 * m.frame_time_s, &mut locals);
        let want = euler(&m, frame);
        for j in 0..sk.len() {
            assert!(
                same_rotation(locals[j].rotation, want[j], EPS),
                "{rel} frame {frame} joint {}: {} vs {}",
                sk.names[j],
                locals[j].rotation,
                want[j]
            );
        }
        let row = &m.frames[frame];
        assert_close(
            locals[0].translation,
            Vec3::new(row[0], row[1], row[2]) * unit,
            "root translation",
        );
    }
    // Truncations fail cleanly.
    for frac in [0.01, 0.05, 0.08, 0.5, 0.999] {
        let mut cut = (text.len() as f64 * frac) as usize;
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        assert!(parse_bvh(&text[..cut]).is_err(), "{rel} cut at {cut}");
    }
    Some(m)
}

#[test]
fn bvh_cmu_131_01_max_style() {
    let Some(m) = check_cmu(
        CMU_131,
        &[
            "Hips",
            "lowerback",
            "Chest",
            "Chest2",
            "lowerneck",
            "Neck",
            "Head",
            "LeftCollar",
            "LeftShoulder",
            "LeftElbow",
            "LeftWrist",
        ],
        994,
    ) else {
        return;
    };
    use Channel::*;
    let j = |n| m.skeleton.find(n).unwrap();
    assert_eq!(
        m.channels[0],
        [Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation]
    );
    assert_eq!(
        m.channels[j("LeftElbow")],
        [Zrotation, Xrotation, Yrotation]
    );
    assert_eq!(m.channels[j("LeftHip")], [Zrotation, Yrotation, Xrotation]);
    // 3ds Max style: LeftShoulder is the upper arm, a child of LeftCollar.
    assert_eq!(m.skeleton.parents[j("LeftShoulder")], Some(j("LeftCollar")));
    assert_eq!(m.skeleton.parents[j("LeftElbow")], Some(j("LeftShoulder")));
}

#[test]
fn bvh_cmu_13_26_motionbuilder_style() {
    let Some(m) = check_cmu(
        CMU_13,
        &[
            "Hips",
            "LowerBack",
            "Spine",
            "Spine1",
            "Neck",
            "Neck1",
            "Head",
            "LeftShoulder",
            "LeftArm",
            "LeftForeArm",
            "LeftHand",
        ],
        3029,
    ) else {
        return;
    };
    use Channel::*;
    let j = |n| m.skeleton.find(n).unwrap();
    assert_eq!(
        m.channels[0],
        [Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation]
    );
    assert!(m.channels[1..]
        .iter()
        .all(|c| c == &[Zrotation, Yrotation, Xrotation]));
    // MotionBuilder style: LeftShoulder is the clavicle, LeftArm the upper arm.
    assert_eq!(m.skeleton.parents[j("LeftArm")], Some(j("LeftShoulder")));
    // Frame 0 is the converter's T-pose: all joint rotations zero.
    let max_rot = m.frames[0][3..].iter().fold(0f32, |a, v| a.max(v.abs()));
    println!("13_26 frame 0 max |rotation| = {max_rot} deg");
}

#[test]
fn bvh_guess_unit_scale_bands() {
    // A root with a "head" end site `h` up along `axis` (Y, or Z for a Z-up file).
    let file = |h: f32, z_up: bool| {
        let (x, y, z) = if z_up { (0.0, 0.0, h) } else { (0.0, h, 0.0) };
        format!(
            "HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n\
             End Site\n{{\nOFFSET {x} {y} {z}\n}}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n"
        )
    };
    let cases = [
        (1.7, 1.0),
        (2.4, 1.0),
        (30.0, CMU_UNIT_M),
        (24.0, CMU_UNIT_M),
        (170.0, 0.01),
        (1700.0, 0.001),
        (69.0, 1.75 / 69.0),
        (5.0, 0.35),
    ];
    for (h, want) in cases {
        for z_up in [false, true] {
            let m = parse_bvh(&file(h, z_up)).unwrap();
            assert!((m.rest_height() - h).abs() < 1e-4, "height {h}");
            let got = m.guess_unit_scale();
            assert!(
                (got - want).abs() < 1e-6,
                "h {h} z_up {z_up}: {got} vs {want}"
            );
        }
    }
    assert!((CMU_UNIT_M - 0.056444).abs() < 1e-6);
}
