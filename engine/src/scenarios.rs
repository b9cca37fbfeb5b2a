//! The paper's case studies (Jovane et al. 2022) on the built-in scenes, as data, and a
//! runner that plays one through [`WarpSession`] in any controller [`Mode`].
//!
//! Enters: a [`Scenario`] — scene, clip and clip times, observer placement and raster,
//! warping units, feature targets, controller parameters, the features to measure and
//! the controlled feature with what the case study asks of it ([`Goal`]) — the scenes,
//! a [`Mode`] and optionally another raster side.
//!
//! Leaves: a [`ScenarioRun`]: per frame ω, the measured features of the warped pose θ
//! and of the unwarped pose m(t), the requested value of the controlled feature, and per
//! reported feature a [`Summary`] (means over the last frames, the fraction of the
//! requested change closed, the frame from which the change holds). Every value is
//! measured by an independent [`evaluate`] call on the pose the session returned, never
//! taken from the controller's own s, so unwarped, SF_adaptation and viswarp runs are
//! measured the same way.
//!
//! Users: the engine tests (`server/tests/engine_tests/scenarios.rs`, which assert the
//! case studies' margins on these definitions) and the `viswarp-scenarios` binary (the
//! unwarped / SF_adaptation / viswarp table of the README).
pub mod mocap;
pub mod occluder;

use crate::control::{ControllerParams, TargetKind};
use crate::error::{EngineError, Input, Result};
use crate::eval::{evaluate, Evaluation, FeatureQuery};
use crate::features::FeatureKind;
use crate::rig::roles::Side;
use crate::rig::{standard_unit, StandardUnit, Transform, WarpUnit};
use crate::scene::{Scene, PART_VOCABULARY};
use crate::session::offline::{FrameLoop, OfflineFrame};
use crate::session::{FrameResult, Mode, SessionConfig, TargetFeature, WarpSession};
use crate::trace::{Camera, CameraPath, PartMask};
use glam::{Quat, Vec3};
use std::time::Instant;

use FeatureKind::{CentroidX, Coverage, HExtension};
use Side::{Left, Right};
use StandardUnit::*;

/// A feature over a set of named parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureDef {
    /// Short label for reports, e.g. `cov(head+hands)`.
    pub label: &'static str,
    pub kind: FeatureKind,
    pub parts: &'static [&'static str],
}

impl FeatureDef {
    pub const fn new(
        label: &'static str,
        kind: FeatureKind,
        parts: &'static [&'static str],
    ) -> FeatureDef {
        FeatureDef { label, kind, parts }
    }

    /// The query on `scene`'s part table (part ids differ between scenes).
    pub fn query(&self, scene: &Scene) -> Result<FeatureQuery> {
        Ok(FeatureQuery {
            kind: self.kind,
            mask: part_mask(scene, self.parts)?,
        })
    }
}

fn part_mask(scene: &Scene, parts: &[&str]) -> Result<PartMask> {
    parts
        .iter()
        .map(|p| {
            scene.part_id(p).ok_or_else(|| {
                EngineError::not_found(
                    Input::Scenario.field("parts"),
                    format!("scene '{}' has no part '{p}'", scene.id),
                )
            })
        })
        .collect()
}

/// A feature with its target, as in a session configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetDef {
    pub feature: FeatureDef,
    pub kind: TargetKind,
    /// Row weight (0 ⇒ 1).
    pub weight: f64,
}

impl TargetDef {
    pub const fn new(feature: FeatureDef, kind: TargetKind, weight: f64) -> TargetDef {
        TargetDef {
            feature,
            kind,
            weight,
        }
    }

    pub fn resolve(&self, scene: &Scene) -> Result<TargetFeature> {
        Ok(TargetFeature {
            query: self.feature.query(scene)?,
            target: crate::control::Target::with_weight(self.kind, self.weight),
        })
    }
}

/// An observer relative to the scene's default camera: its position turned by
/// `yaw_deg` about the vertical through the origin (where the character stands; +
/// toward the character's left) and its distance to the look-at target scaled by
/// `distance`. Field of view and up vector are the default camera's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observer {
    pub yaw_deg: f32,
    pub distance: f32,
}

impl Observer {
    /// The scene's default camera.
    pub const FRONT: Observer = Observer {
        yaw_deg: 0.0,
        distance: 1.0,
    };

    /// The observer's camera with a `raster` × `raster` estimator raster.
    pub fn camera(&self, scene: &Scene, raster: u32) -> Result<Camera> {
        let c = &scene.default_camera;
        let (p, t) = (Vec3::from(c.position), Vec3::from(c.target));
        let p = Quat::from_rotation_y(self.yaw_deg.to_radians()) * p;
        let p = t + (p - t) * self.distance;
        Camera::try_look_at(p, t, Vec3::from(c.up), c.fov_y_deg, raster, raster)
            .map_err(|e| EngineError::invalid(Input::Scenario.field("raster"), e.to_string()))
    }
}

/// What a case study asks of a reported feature, per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Goal {
    /// This value.
    Absolute(f64),
    /// `factor` × its unwarped value.
    FactorOfUnwarped(f64),
    /// Its unwarped value (keep it).
    Unwarped,
    /// Its value for the unwarped pose seen by this observer (e.g. from the front).
    SeenFrom(Observer),
    /// Its value for the unwarped pose in this scene, same camera (e.g. the same room
    /// without the occluder).
    InScene(&'static str),
    /// As large as possible (no value: a direction only).
    Increase,
    /// As small as possible (no value: a direction only).
    Decrease,
}

/// The direction of a requested change.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    Up,
    Down,
    Hold,
}

impl Direction {
    pub fn arrow(self) -> &'static str {
        match self {
            Direction::Up => "↑",
            Direction::Down => "↓",
            Direction::Hold => "=",
        }
    }
}

/// A measured feature with what is asked of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    /// Index into [`Scenario::measures`].
    pub measure: usize,
    pub goal: Goal,
}

/// One case study: everything needed to replay it, as data.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Stable id, e.g. `2.1-pillar`.
    pub id: &'static str,
    /// The paper's case-study section, e.g. `2.1`.
    pub section: &'static str,
    pub title: &'static str,
    pub scene: &'static str,
    pub clip: &'static str,
    /// Clip time of frame 0, seconds (the clip loops).
    pub start_s: f32,
    /// Clip time between frames, seconds.
    pub step_s: f32,
    pub frames: usize,
    pub observer: Observer,
    /// Raster side, pixels.
    pub raster: u32,
    pub units: Vec<StandardUnit>,
    pub targets: Vec<TargetDef>,
    pub params: ControllerParams,
    /// Features measured on θ and m(t) every frame.
    pub measures: Vec<FeatureDef>,
    /// The reported features; `reports[0]` is the controlled feature.
    pub reports: Vec<Report>,
    /// Summaries average frames `summary_from..frames` (the controller has settled).
    pub summary_from: usize,
}

/// Controller parameters of the case studies: the given step sizes, no null-space pull
/// (the targets hold for the whole run), defaults otherwise.
pub fn controller(ds_max: f64, h_rad: f64, max_step_rad: f64, iterations: u32) -> ControllerParams {
    ControllerParams {
        ds_max,
        h_rad,
        max_step_rad,
        iterations_per_frame: iterations,
        null_space_gain: 0.0,
        ..ControllerParams::default()
    }
}

pub const SPINE: [StandardUnit; 3] = [SpineBendForward, SpineBendSide, SpineRotate];
pub const NECK: [StandardUnit; 3] = [NeckBendForward, NeckBendSide, NeckRotate];

/// Shoulder (3) and elbow (2) units of one arm.
pub const fn arm(side: Side) -> [StandardUnit; 5] {
    [
        ShoulderFlexion(side),
        ShoulderAbduction(side),
        ShoulderRotation(side),
        ElbowFlexion(side),
        ElbowTwist(side),
    ]
}

/// Both arms (right first) and the spine.
pub const BOTH_ARMS_SPINE: [StandardUnit; 13] = [
    ShoulderFlexion(Right),
    ShoulderAbduction(Right),
    ShoulderRotation(Right),
    ElbowFlexion(Right),
    ElbowTwist(Right),
    ShoulderFlexion(Left),
    ShoulderAbduction(Left),
    ShoulderRotation(Left),
    ElbowFlexion(Left),
    ElbowTwist(Left),
    SpineBendForward,
    SpineBendSide,
    SpineRotate,
];

/// Head, torso, arms and hands: the humanoid parts before the legs.
pub const UPPER_BODY: &[&str] = PART_VOCABULARY.split_at(8).0;
const UPPER_BODY_BUT_HEAD: &[&str] = UPPER_BODY.split_at(1).1;
const HEAD_HANDS: [&str; 3] = ["head", "hand_l", "hand_r"];
const ARMS_HANDS: [&str; 4] = ["forearm_l", "forearm_r", "hand_l", "hand_r"];
const HAND_HEAD_TORSO: [&str; 3] = ["hand_r", "head", "torso"];

const COV_HEAD_HANDS: FeatureDef = FeatureDef::new("cov(head+hands)", Coverage, &HEAD_HANDS);
const HEXT_ARMS: FeatureDef = FeatureDef::new("hext(forearms+hands)", HExtension, &ARMS_HANDS);
const HEXT_HANDS: FeatureDef = FeatureDef::new("hext(hands)", HExtension, &["hand_l", "hand_r"]);
const COV_TABLET_HEAD: FeatureDef =
    FeatureDef::new("cov(tablet+head)", Coverage, &["tablet", "head"]);
const CX_TABLET: FeatureDef = FeatureDef::new("cx(tablet)", CentroidX, &["tablet"]);
const COV_TABLET: FeatureDef = FeatureDef::new("cov(tablet)", Coverage, &["tablet"]);
const COV_HAND_HEAD_TORSO: FeatureDef =
    FeatureDef::new("cov(hand_r+head+torso)", Coverage, &HAND_HEAD_TORSO);
const COV_HAND_R: FeatureDef = FeatureDef::new("cov(hand_r)", Coverage, &["hand_r"]);
const COV_UPPER: FeatureDef = FeatureDef::new("cov(upper body)", Coverage, UPPER_BODY);
const COV_HEAD: FeatureDef = FeatureDef::new("cov(head)", Coverage, &["head"]);
const COV_TORSO: FeatureDef = FeatureDef::new("cov(torso)", Coverage, &["torso"]);

fn two_hand_wave_side() -> Scenario {
    Scenario {
        id: "1.1-side",
        section: "1.1",
        title: "two-hand wave, observer 60° to the side",
        scene: "open_room",
        clip: "wave_both",
        start_s: 0.0,
        step_s: 0.05,
        frames: 20,
        observer: Observer {
            yaw_deg: 60.0,
            distance: 1.0,
        },
        raster: 96,
        units: BOTH_ARMS_SPINE.to_vec(),
        targets: vec![TargetDef::new(COV_HEAD_HANDS, TargetKind::Maximize, 1.0)],
        params: controller(0.004, 0.04, 0.15, 2),
        measures: vec![COV_HEAD_HANDS],
        // The side observer should see the wave as well as one in front does.
        reports: vec![Report {
            measure: 0,
            goal: Goal::SeenFrom(Observer::FRONT),
        }],
        summary_from: 10,
    }
}

fn two_hand_wave_far() -> Scenario {
    Scenario {
        id: "1.1-far",
        section: "1.1",
        title: "two-hand wave, far observer: amplitude grows",
        observer: Observer {
            yaw_deg: 0.0,
            distance: 2.0,
        },
        targets: vec![TargetDef::new(
            HEXT_ARMS,
            TargetKind::FactorOfUnwarped(1.3),
            1.0,
        )],
        params: controller(0.02, 0.04, 0.15, 1),
        measures: vec![HEXT_HANDS, HEXT_ARMS],
        reports: vec![Report {
            measure: 1,
            goal: Goal::FactorOfUnwarped(1.3),
        }],
        ..two_hand_wave_side()
    }
}

fn show_tablet() -> Scenario {
    Scenario {
        id: "1.2-tablet",
        section: "1.2",
        title: "show a tablet to an observer on its side",
        scene: "show_tablet",
        clip: "show_object",
        start_s: 0.0,
        step_s: 0.1,
        frames: 20,
        // On the character's right, the tablet's side.
        observer: Observer {
            yaw_deg: -60.0,
            distance: 1.0,
        },
        raster: 96,
        units: [&arm(Right)[..], &[SpineRotate][..]].concat(),
        targets: vec![
            TargetDef::new(COV_TABLET_HEAD, TargetKind::Maximize, 1.0),
            TargetDef::new(CX_TABLET, TargetKind::Absolute(0.5), 1.0),
        ],
        params: controller(0.01, 0.04, 0.15, 1),
        measures: vec![COV_TABLET_HEAD, CX_TABLET, COV_TABLET],
        reports: vec![
            Report {
                measure: 1,
                goal: Goal::Absolute(0.5),
            },
            Report {
                measure: 0,
                goal: Goal::Increase,
            },
        ],
        summary_from: 10,
    }
}

/// The hand passes behind the occluder around t = 0.5 (the wave's inner extreme):
/// frames at t = 0.40 … 0.59. The reference is the same pose in the open room (same
/// camera and lighting, no occluder).
fn wave_behind(
    id: &'static str,
    scene: &'static str,
    title: &'static str,
    params: ControllerParams,
) -> Scenario {
    Scenario {
        id,
        section: "2.1",
        title,
        scene,
        clip: "wave_right",
        start_s: 0.40,
        step_s: 0.01,
        frames: 20,
        observer: Observer::FRONT,
        raster: 96,
        units: arm(Right).to_vec(),
        targets: vec![TargetDef::new(
            COV_HAND_HEAD_TORSO,
            TargetKind::Maximize,
            1.0,
        )],
        params,
        measures: vec![COV_HAND_HEAD_TORSO, COV_HAND_R],
        reports: vec![Report {
            measure: 1,
            goal: Goal::InScene("open_room"),
        }],
        summary_from: 0,
    }
}

/// The clerk crouches behind the desks, frames around the lowest point t = 1.5.
fn crouch(
    id: &'static str,
    title: &'static str,
    targets: Vec<TargetDef>,
    params: ControllerParams,
    reports: Vec<Report>,
) -> Scenario {
    Scenario {
        id,
        section: "2.2",
        title,
        scene: "office",
        clip: "crouch",
        start_s: 1.3,
        step_s: 0.02,
        frames: 20,
        observer: Observer::FRONT,
        raster: 96,
        units: [&SPINE[..], &NECK[..], &arm(Right)[..], &arm(Left)[..]].concat(),
        targets,
        params,
        measures: vec![COV_UPPER, COV_HEAD, COV_TORSO],
        reports,
        summary_from: 10,
    }
}

fn talk(id: &'static str, title: &'static str, kind: TargetKind, goal: Goal) -> Scenario {
    Scenario {
        id,
        section: "3",
        title,
        scene: "open_room",
        clip: "talk",
        start_s: 0.0,
        step_s: 0.1,
        frames: 20,
        observer: Observer::FRONT,
        raster: 96,
        units: BOTH_ARMS_SPINE.to_vec(),
        targets: vec![TargetDef::new(HEXT_ARMS, kind, 1.0)],
        params: controller(0.02, 0.04, 0.15, 1),
        measures: vec![HEXT_ARMS],
        reports: vec![Report { measure: 0, goal }],
        summary_from: 10,
    }
}

/// Every case study, in the paper's order.
pub fn all() -> Vec<Scenario> {
    vec![
        two_hand_wave_side(),
        two_hand_wave_far(),
        show_tablet(),
        wave_behind(
            "2.1-pillar",
            "pillar",
            "one-hand wave behind a pillar",
            controller(0.004, 0.06, 0.15, 2),
        ),
        // Bars 1.3 px wide, 3.9 px apart at 96²: h = 0.15 rad moves the hand across a
        // bar spacing, so the central difference sees the bars' average rather than one
        // edge (h ≤ 0.06 gives no useful gradient and no gain).
        wave_behind(
            "2.1-fence",
            "fence",
            "one-hand wave behind a fence",
            controller(0.002, 0.15, 0.15, 2),
        ),
        crouch(
            "2.2-hide",
            "crouch behind a desk: hide the upper body",
            vec![TargetDef::new(COV_UPPER, TargetKind::Minimize, 1.0)],
            controller(0.01, 0.04, 0.15, 1),
            vec![Report {
                measure: 0,
                goal: Goal::Absolute(0.0),
            }],
        ),
        crouch(
            "2.2-peek",
            "crouch behind a desk: hide the body, keep the head",
            vec![
                TargetDef::new(COV_HEAD, TargetKind::DeltaFromUnwarped(0.0), 4.0),
                TargetDef::new(
                    FeatureDef::new("cov(upper body but head)", Coverage, UPPER_BODY_BUT_HEAD),
                    TargetKind::Minimize,
                    1.0,
                ),
            ],
            // h = 0.08: the head is ~25 px at 96², smaller steps rarely cross a pixel
            // edge; a gentler ds_max leaves the head row room to pull back.
            controller(0.005, 0.08, 0.15, 2),
            vec![
                Report {
                    measure: 2,
                    goal: Goal::Absolute(0.0),
                },
                Report {
                    measure: 1,
                    goal: Goal::Unwarped,
                },
            ],
        ),
        talk(
            "3-extravert",
            "conversation, extravert: wider gestures",
            TargetKind::Maximize,
            Goal::Increase,
        ),
        talk(
            "3-introvert",
            "conversation, introvert: narrower gestures",
            TargetKind::Minimize,
            Goal::Decrease,
        ),
    ]
}

/// The case study with this id.
pub fn find(id: &str) -> Option<Scenario> {
    all().into_iter().find(|s| s.id == id)
}

/// A display name of a controller mode: `unwarped`, `SF_adaptation`, `viswarp`.
pub fn mode_label(mode: Mode) -> &'static str {
    match mode {
        Mode::None => "unwarped",
        Mode::SfAdaptation => "SF_adaptation",
        Mode::Viswarp => "viswarp",
        Mode::Paper => "paper",
    }
}

/// The scene with this id.
pub fn scene<'a>(scenes: &'a [Scene], id: &str) -> Result<&'a Scene> {
    scenes.iter().find(|s| s.id == id).ok_or_else(|| {
        EngineError::not_found(Input::Scenario.field("scene"), format!("no scene '{id}'"))
    })
}

/// The standard units on `scene`'s character.
pub fn units(scene: &Scene, list: &[StandardUnit]) -> Result<Vec<WarpUnit>> {
    let roles = scene.roles.as_ref().ok_or_else(|| {
        EngineError::invalid(
            Input::Scenario.field("units"),
            format!("scene '{}' has no humanoid role map", scene.id),
        )
    })?;
    list.iter()
        .map(|&u| standard_unit(&scene.character.skeleton, roles, u))
        .collect()
}

/// m(t) of `clip` at each of `times` (looping), joint transforms: the case studies'
/// built-in character has no morph targets.
pub fn clip_poses(scene: &Scene, clip: &str, times: &[f32]) -> Result<Vec<Vec<Transform>>> {
    let c = scene.clip(clip).ok_or_else(|| {
        EngineError::not_found(
            Input::Scenario.field("clip"),
            format!("scene '{}' has no clip '{clip}'", scene.id),
        )
    })?;
    Ok(times
        .iter()
        .map(|&t| {
            let mut locals = scene.rest_pose();
            c.sample(c.clip_time(t, true), &mut locals);
            locals
        })
        .collect())
}

/// One measured feature.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub value: f64,
    /// |M(P)|.
    pub pixels: u64,
}

/// `queries` on `pose` seen by `camera`, by an independent evaluation.
pub fn measure(
    scene: &Scene,
    pose: &[Transform],
    camera: &Camera,
    queries: &[FeatureQuery],
) -> Vec<Measured> {
    measured(&evaluate(scene, pose, camera, queries, None))
}

fn measured(e: &Evaluation) -> Vec<Measured> {
    e.values
        .iter()
        .map(|v| Measured {
            value: v.value,
            pixels: v.perceived_pixels,
        })
        .collect()
}

/// What [`drive`] hands its inspector after each frame.
pub struct FrameView<'a> {
    pub index: usize,
    pub session: &'a WarpSession,
    /// m(t).
    pub m: &'a [Transform],
    pub result: &'a FrameResult,
    /// The measures on `result.warped`.
    pub warped: &'a [Measured],
    /// The measures on `m`.
    pub unwarped: &'a [Measured],
}

/// What one run measured, per frame.
#[derive(Clone, Debug, Default)]
pub struct Run {
    /// ω after each frame.
    pub omega: Vec<Vec<f64>>,
    /// The controller's own s(θ) (measured before its last step).
    pub s: Vec<Vec<f64>>,
    /// The measures on the returned warped pose θ.
    pub warped: Vec<Vec<Measured>>,
    /// The measures on m(t).
    pub unwarped: Vec<Vec<Measured>>,
    /// Wall time of the frames and measurements.
    pub seconds: f64,
}

impl Run {
    pub fn frames(&self) -> usize {
        self.omega.len()
    }

    /// Means of measure `i` over frames `from..` of the warped and of the unwarped motion.
    pub fn mean(&self, i: usize, from: usize) -> (f64, f64) {
        let n = self.frames().saturating_sub(from).max(1) as f64;
        let w = self.warped[from..].iter().map(|v| v[i].value).sum::<f64>() / n;
        let u = self.unwarped[from..]
            .iter()
            .map(|v| v[i].value)
            .sum::<f64>()
            / n;
        (w, u)
    }

    /// The first frame from which warped − unwarped of measure `i` stays, on every later
    /// frame, at least `fraction` of its mean over frames `from..` (same sign); the frame
    /// count when it never does (or the mean change is 0).
    pub fn frames_to(&self, i: usize, from: usize, fraction: f64) -> usize {
        let (w, u) = self.mean(i, from);
        let goal = (w - u) * fraction;
        let d: Vec<f64> = (0..self.frames())
            .map(|f| self.warped[f][i].value - self.unwarped[f][i].value)
            .collect();
        (0..d.len())
            .find(|&f| d[f..].iter().all(|x| x / goal >= 1.0))
            .unwrap_or(d.len())
    }
}

/// Runs one frame of `session` per pose, measures `measures` on the warped pose the
/// session returns and on m(t), and hands every frame to `inspect`.
pub fn drive(
    scene: &Scene,
    session: &mut WarpSession,
    poses: &[Vec<Transform>],
    camera: &Camera,
    measures: &[FeatureQuery],
    mut inspect: impl FnMut(&FrameView),
) -> Result<Run> {
    let t0 = Instant::now();
    let mut run = Run::default();
    let path = CameraPath::Fixed(*camera);
    let mut frames = FrameLoop::new(scene, &path, measures);
    for (index, m) in poses.iter().enumerate() {
        let OfflineFrame { result, warped, .. } = frames.frame(session, index as f32, m)?;
        let warped = measured(&warped);
        let unwarped = measure(scene, m, camera, measures);
        inspect(&FrameView {
            index,
            session,
            m,
            result: &result,
            warped: &warped,
            unwarped: &unwarped,
        });
        run.omega.push(result.omega);
        run.s.push(result.s);
        run.warped.push(warped);
        run.unwarped.push(unwarped);
    }
    run.seconds = t0.elapsed().as_secs_f64();
    Ok(run)
}

/// A reported feature over the summary frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub label: &'static str,
    pub goal: Goal,
    /// Frames averaged (a centroid counts only frames where the warped and the unwarped
    /// part set are both seen: the centroid of nothing is undefined).
    pub frames: usize,
    pub warped: f64,
    pub unwarped: f64,
    /// Mean requested value; `None` for a direction-only goal.
    pub requested: Option<f64>,
    pub direction: Direction,
    /// (warped − unwarped) / (requested − unwarped): 1 = the requested change is
    /// closed. `None` for direction-only goals and when nothing is requested.
    pub closed: Option<f64>,
    /// warped / unwarped − 1; `None` when unwarped is 0.
    pub change: Option<f64>,
    /// The first frame from which warped − unwarped stays at ≥ half its mean over the
    /// summary frames (same sign) on every later frame; `None` when it never does or
    /// nothing is requested.
    pub holds_from: Option<usize>,
}

/// A scenario played in one mode.
#[derive(Clone, Debug)]
pub struct ScenarioRun {
    pub mode: Mode,
    pub camera: Camera,
    /// Clip time of every frame.
    pub times: Vec<f32>,
    pub run: Run,
    /// Per report, per frame: the requested value (`None` for direction-only goals).
    pub requested: Vec<Vec<Option<f64>>>,
    /// Per report.
    pub summaries: Vec<Summary>,
}

impl ScenarioRun {
    /// The controlled feature's summary.
    pub fn controlled(&self) -> &Summary {
        &self.summaries[0]
    }
}

impl Scenario {
    /// Clip time of every frame.
    pub fn times(&self) -> Vec<f32> {
        (0..self.frames)
            .map(|k| self.start_s + self.step_s * k as f32)
            .collect()
    }

    /// The observer's camera, at the scenario's raster unless `raster` overrides it.
    pub fn camera(&self, scene: &Scene, raster: Option<u32>) -> Result<Camera> {
        self.observer.camera(scene, raster.unwrap_or(self.raster))
    }

    pub fn poses(&self, scene: &Scene) -> Result<Vec<Vec<Transform>>> {
        clip_poses(scene, self.clip, &self.times())
    }

    pub fn queries(&self, scene: &Scene) -> Result<Vec<FeatureQuery>> {
        self.measures.iter().map(|m| m.query(scene)).collect()
    }

    /// A session of the scenario's units, targets and parameters in `mode` (reporting
    /// s(m(t)) every frame).
    pub fn session(&self, scene: &Scene, mode: Mode) -> Result<WarpSession> {
        WarpSession::new(SessionConfig {
            units: units(scene, &self.units)?,
            targets: self
                .targets
                .iter()
                .map(|t| t.resolve(scene))
                .collect::<Result<_>>()?,
            params: self.params,
            mode,
            report_unwarped: true,
        })
    }

    /// Plays the scenario in `mode`.
    pub fn run(&self, scenes: &[Scene], mode: Mode, raster: Option<u32>) -> Result<ScenarioRun> {
        self.run_with(scenes, mode, raster, |_| {})
    }

    /// [`Scenario::run`], handing every frame to `inspect`.
    pub fn run_with(
        &self,
        scenes: &[Scene],
        mode: Mode,
        raster: Option<u32>,
        inspect: impl FnMut(&FrameView),
    ) -> Result<ScenarioRun> {
        if self.frames == 0 || self.summary_from >= self.frames {
            return Err(EngineError::invalid(
                Input::Scenario.field("summary_from"),
                format!(
                    "must be < frames ({}), got {}",
                    self.frames, self.summary_from
                ),
            ));
        }
        let sc = scene(scenes, self.scene)?;
        let camera = self.camera(sc, raster)?;
        let poses = self.poses(sc)?;
        let queries = self.queries(sc)?;
        let mut session = self.session(sc, mode)?;
        let run = drive(sc, &mut session, &poses, &camera, &queries, inspect)?;
        let requested = self
            .reports
            .iter()
            .map(|r| self.requested(scenes, sc, r, &poses, &camera, &run))
            .collect::<Result<Vec<_>>>()?;
        let summaries = self
            .reports
            .iter()
            .zip(&requested)
            .map(|(r, g)| self.summary(r, g, &run))
            .collect();
        Ok(ScenarioRun {
            mode,
            camera,
            times: self.times(),
            run,
            requested,
            summaries,
        })
    }

    /// The requested value of a report's feature, per frame.
    fn requested(
        &self,
        scenes: &[Scene],
        sc: &Scene,
        report: &Report,
        poses: &[Vec<Transform>],
        camera: &Camera,
        run: &Run,
    ) -> Result<Vec<Option<f64>>> {
        let i = report.measure;
        let unwarped = |f: usize| run.unwarped[f][i].value;
        let elsewhere = |scene: &Scene, camera: &Camera| -> Result<Vec<Option<f64>>> {
            let q = [self.measures[i].query(scene)?];
            Ok(poses
                .iter()
                .map(|m| Some(measure(scene, m, camera, &q)[0].value))
                .collect())
        };
        let n = run.frames();
        Ok(match report.goal {
            Goal::Absolute(v) => vec![Some(v); n],
            Goal::FactorOfUnwarped(k) => (0..n).map(|f| Some(k * unwarped(f))).collect(),
            Goal::Unwarped => (0..n).map(|f| Some(unwarped(f))).collect(),
            Goal::Increase | Goal::Decrease => vec![None; n],
            Goal::SeenFrom(o) => elsewhere(sc, &o.camera(sc, camera.width)?)?,
            Goal::InScene(id) => elsewhere(scene(scenes, id)?, camera)?,
        })
    }

    fn summary(&self, report: &Report, requested: &[Option<f64>], run: &Run) -> Summary {
        let i = report.measure;
        let centroid = matches!(
            self.measures[i].kind,
            FeatureKind::CentroidX | FeatureKind::CentroidY
        );
        let frames: Vec<usize> = (self.summary_from..run.frames())
            .filter(|&f| {
                !centroid || (run.warped[f][i].pixels > 0 && run.unwarped[f][i].pixels > 0)
            })
            .collect();
        let n = frames.len().max(1) as f64;
        let mean = |v: &dyn Fn(usize) -> f64| frames.iter().map(|&f| v(f)).sum::<f64>() / n;
        let warped = mean(&|f| run.warped[f][i].value);
        let unwarped = mean(&|f| run.unwarped[f][i].value);
        let requested = requested
            .iter()
            .all(Option::is_some)
            .then(|| mean(&|f| requested[f].unwrap_or_default()));
        let asked = requested.map(|g| g - unwarped);
        // Less than a hundredth of a pixel's coverage is no request.
        let tiny = 1e-2 / (self.raster as f64 * self.raster as f64);
        let direction = match (report.goal, asked) {
            (Goal::Increase, _) => Direction::Up,
            (Goal::Decrease, _) => Direction::Down,
            (_, Some(a)) if a > tiny => Direction::Up,
            (_, Some(a)) if a < -tiny => Direction::Down,
            _ => Direction::Hold,
        };
        let closed = asked
            .filter(|_| direction != Direction::Hold)
            .map(|a| (warped - unwarped) / a);
        let holds = run.frames_to(i, self.summary_from, 0.5);
        Summary {
            label: self.measures[i].label,
            goal: report.goal,
            frames: frames.len(),
            warped,
            unwarped,
            requested,
            direction,
            closed,
            change: (unwarped != 0.0).then(|| warped / unwarped - 1.0),
            holds_from: (direction != Direction::Hold && holds < run.frames()).then_some(holds),
        }
    }
}
