//! WarpService: `WarpSession` (bidirectional stream) and its unary twin `WarpStep`.
//! A session's state lives in [`State::sessions`] until its stream ends, it is closed,
//! or it idles past its timeout; a frame's `targets_set` replaces its targets from that
//! frame on. `WarpClip` warps a whole clip offline with a private session — a clip of
//! the scene, or of an uploaded clip asset retargeted onto the scene's character — and
//! exports the result as GLB and BVH ([`crate::export`]).
use super::convert::{self, ResolvedFeature};
use super::perception::{camera_or_default, run_blocking, with_changes};
use super::state::{SessionSlot, State};
use crate::control::{ControllerParams, Target, TargetKind};
use crate::error::{EngineError, Result};
use crate::eval::evaluate;
use crate::rig::{
    custom_unit, standard_unit, standard_units, AxisFrame, Clip, StandardUnit, WarpUnit,
};
use crate::scene::library::AssetRecord;
use crate::scene::{clip_asset_roles, retarget_asset_clip, Scene};
use crate::session::{Mode, SessionConfig, TargetFeature, WarpSession};
use crate::trace::Camera;
use glam::{Quat, Vec3};
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::warp_service_server::WarpService;

pub struct Warp {
    pub state: Arc<State>,
}

/// Default and largest idle timeout of a session.
const DEFAULT_IDLE: Duration = Duration::from_secs(60);
const MAX_IDLE_S: f32 = 3600.0;
const MAX_TARGETS: usize = 64;
const MAX_UNITS: usize = 22 + 64;

fn units(scene: &Scene, specs: &[pb::WarpUnitSpec]) -> Result<Vec<WarpUnit>> {
    let skel = &scene.character.skeleton;
    let roles = scene.roles.as_ref();
    let need_roles = || {
        roles.ok_or_else(|| {
            EngineError::invalid(
                "config.units",
                "the character has no humanoid role map: use custom units",
            )
        })
    };
    if specs.is_empty() {
        return standard_units(skel, need_roles()?);
    }
    if specs.len() > MAX_UNITS {
        return Err(EngineError::invalid(
            "config.units",
            format!("at most {MAX_UNITS} units"),
        ));
    }
    specs
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let f = format!("config.units[{k}]");
            let mut unit = match &s.unit {
                Some(pb::warp_unit_spec::Unit::Standard(n)) => {
                    let std = StandardUnit::from_number(*n).ok_or_else(|| {
                        EngineError::invalid(
                            format!("{f}.standard"),
                            format!("unknown standard unit {n}"),
                        )
                    })?;
                    standard_unit(skel, need_roles()?, std)?
                }
                Some(pb::warp_unit_spec::Unit::Custom(c)) => {
                    let dofs: Vec<(String, Vec3, f32)> = c
                        .dofs
                        .iter()
                        .map(|d| {
                            let a = d.axis.unwrap_or_default();
                            (
                                d.joint.clone(),
                                Vec3::new(a.x, a.y, a.z),
                                if d.weight == 0.0 { 1.0 } else { d.weight },
                            )
                        })
                        .collect();
                    let frame = if c.frame == pb::AxisFrame::Anatomical as i32 {
                        AxisFrame::Anatomical
                    } else {
                        AxisFrame::JointLocal
                    };
                    custom_unit(
                        skel,
                        &c.name,
                        &dofs,
                        frame,
                        roles,
                        s.min_rad.unwrap_or(crate::rig::CUSTOM_MIN_RAD),
                        s.max_rad.unwrap_or(crate::rig::CUSTOM_MAX_RAD),
                        s.stiffness.unwrap_or(1.0),
                    )
                    .map_err(|e| prefix(e, &f))?
                }
                None => {
                    return Err(EngineError::invalid(
                        format!("{f}.unit"),
                        "set standard or custom",
                    ))
                }
            };
            unit.override_limits(s.min_rad, s.max_rad, s.stiffness)
                .map_err(|e| prefix(e, &f))?;
            Ok(unit)
        })
        .collect()
}

fn prefix(e: EngineError, f: &str) -> EngineError {
    match e {
        EngineError::InvalidArgument { field, message } => EngineError::InvalidArgument {
            field: format!("{f}.{field}"),
            message,
        },
        other => other,
    }
}

/// Feature targets; `field` is their path (`config.targets`, `frame.targets_set`) and
/// every error names an element below it (`config.targets[2].feature.parts[0]`).
/// Value ranges are checked by [`WarpSession`] (see [`rebase`]).
fn targets(
    scene: &Scene,
    list: &[pb::FeatureTarget],
    field: &str,
) -> Result<(Vec<TargetFeature>, Vec<ResolvedFeature>)> {
    if list.is_empty() || list.len() > MAX_TARGETS {
        return Err(EngineError::invalid(
            field,
            format!("must hold 1..={MAX_TARGETS} targets, got {}", list.len()),
        ));
    }
    list.iter()
        .enumerate()
        .map(|(k, t)| {
            let f = format!("{field}[{k}]");
            let spec = t
                .feature
                .as_ref()
                .ok_or_else(|| EngineError::invalid(format!("{f}.feature"), "is required"))?;
            let r = convert::feature(scene, spec, &format!("{f}.feature"))?;
            use pb::feature_target::Target as T;
            let kind = match &t.target {
                Some(T::Absolute(v)) => TargetKind::Absolute(*v),
                Some(T::DeltaFromUnwarped(v)) => TargetKind::DeltaFromUnwarped(*v),
                Some(T::FactorOfUnwarped(v)) => TargetKind::FactorOfUnwarped(*v),
                Some(T::Direction(d)) if *d == pb::TargetDirection::Maximize as i32 => {
                    TargetKind::Maximize
                }
                Some(T::Direction(d)) if *d == pb::TargetDirection::Minimize as i32 => {
                    TargetKind::Minimize
                }
                Some(T::Direction(d)) => {
                    return Err(EngineError::invalid(
                        format!("{f}.direction"),
                        format!("must be MAXIMIZE or MINIMIZE, got {d}"),
                    ))
                }
                None => {
                    return Err(EngineError::invalid(
                        format!("{f}.target"),
                        "set absolute, a relative target or a direction",
                    ))
                }
            };
            let target = TargetFeature {
                query: r.query,
                target: Target {
                    kind,
                    weight: t.weight,
                },
            };
            Ok((target, r))
        })
        .collect::<Result<Vec<_>>>()
        .map(|v| v.into_iter().unzip())
}

/// The engine names targets `targets` / `targets[k].…`; in a request they live at
/// `field` (`config.targets`, `frame.targets_set`).
fn rebase(e: EngineError, field: &str) -> EngineError {
    match e {
        EngineError::InvalidArgument { field: f, message } if f.starts_with("targets") => {
            EngineError::InvalidArgument {
                field: format!("{field}{}", &f["targets".len()..]),
                message,
            }
        }
        other => other,
    }
}

fn params(p: Option<&pb::ControllerParams>) -> Result<(ControllerParams, Mode)> {
    let d = ControllerParams::default();
    let Some(p) = p else {
        return Ok((d, Mode::Viswarp));
    };
    let params = ControllerParams {
        gain: p.gain.unwrap_or(d.gain),
        ds_max: p.ds_max.unwrap_or(d.ds_max),
        h_rad: p.h_rad.unwrap_or(d.h_rad),
        max_step_rad: p.max_step_rad.unwrap_or(d.max_step_rad),
        lambda_max: p.lambda_max.unwrap_or(d.lambda_max),
        sigma_threshold: p.sigma_threshold.unwrap_or(d.sigma_threshold),
        null_space_gain: p.null_space_gain.unwrap_or(d.null_space_gain),
        iterations_per_frame: p.iterations_per_frame.unwrap_or(d.iterations_per_frame),
    };
    params.validate()?;
    let mode = match pb::ControllerMode::try_from(p.mode) {
        Ok(pb::ControllerMode::Unspecified | pb::ControllerMode::Viswarp) => Mode::Viswarp,
        Ok(pb::ControllerMode::None) => Mode::None,
        Ok(pb::ControllerMode::SfAdaptation) => Mode::SfAdaptation,
        Ok(pb::ControllerMode::Paper) => Mode::Paper,
        Err(_) => {
            return Err(EngineError::invalid(
                "controller.mode",
                format!("unknown mode {}", p.mode),
            ))
        }
    };
    Ok((params, mode))
}

/// Validates a configuration and opens a session.
fn open(
    state: &State,
    c: &pb::WarpConfig,
) -> Result<(String, Arc<SessionSlot>, pb::WarpSessionStarted)> {
    let p = prepare(state, c)?;
    let session = WarpSession::new(p.config).map_err(|e| rebase(e, "config.targets"))?;
    let (id, slot) = state.open_session(SessionSlot::new(session, p.scene, p.resolved, p.idle))?;
    Ok((
        id.clone(),
        slot,
        pb::WarpSessionStarted {
            session_id: id,
            ..p.started
        },
    ))
}

/// Runs one frame of a session (blocking: the evaluations are CPU work). The frame is
/// validated in full before it changes the session, so a rejected WarpStep frame leaves
/// the session as it was.
fn frame(slot: &SessionSlot, f: &pb::WarpFrame) -> Result<pb::WarpFrameResult> {
    let mut st = slot.inner.lock().expect("session lock");
    st.last_used = Instant::now();
    let stored = st.scene.clone();
    let new_targets = if f.targets_set.is_empty() {
        None
    } else {
        Some(targets(&stored, &f.targets_set, "frame.targets_set")?)
    };
    // Unset: the previous frame's camera (the scene's default on the first frame).
    let camera = match (&f.camera, st.camera) {
        (None, Some(previous)) => previous,
        (given, _) => camera_or_default(&stored, given.as_ref()).map_err(|e| prefix(e, "frame"))?,
    };
    if !(f.dt_s.is_finite() && f.dt_s >= 0.0) {
        return Err(EngineError::invalid(
            "frame.dt_s",
            format!("must be finite and >= 0 seconds, got {}", f.dt_s),
        ));
    }
    let pose = match (&f.pose, &st.clip) {
        (None, Some(c)) => {
            // Continue the previous clip by dt_s.
            let mut c = c.clone();
            c.time_s += f.dt_s;
            Some(pb::Pose {
                source: Some(pb::pose::Source::Clip(c)),
            })
        }
        (p, _) => p.clone(),
    };
    let m = convert::pose(&stored, pose.as_ref(), "frame.pose")?;
    let changes = convert::scene_changes(f.scene_changes.as_ref(), "frame.scene_changes")?;
    let scene = with_changes(stored, &changes)?;
    if let Some((tf, resolved)) = new_targets {
        st.session
            .set_targets(tf)
            .map_err(|e| rebase(e, "frame.targets_set"))?;
        st.features = resolved;
    }
    if let Some(pb::Pose {
        source: Some(pb::pose::Source::Clip(c)),
    }) = &pose
    {
        st.clip = Some(c.clone());
    }
    if f.reset {
        st.session.reset();
    }
    let r = st.session.frame(&scene, &m, &camera)?;
    st.camera = Some(camera);
    super::metrics::record_frame(&r.times);
    let skel = &scene.character.skeleton;
    let mut joints: Vec<usize> = st
        .session
        .config
        .units
        .iter()
        .flat_map(|u| u.dofs.iter().map(|d| d.joint))
        .collect();
    if st.session.config.mode == Mode::SfAdaptation {
        joints = scene
            .roles
            .as_ref()
            .map(|r| vec![r.hips])
            .unwrap_or_default();
    }
    joints.sort_unstable();
    joints.dedup();
    let value = |k: usize, v: f64, px: u64| {
        let rf = &st.features[k];
        pb::FeatureValue {
            name: rf.name.clone(),
            kind: rf.kind,
            parts: rf.parts.clone(),
            value: v,
            perceived_pixels: px,
            unoccluded_pixels: 0,
        }
    };
    let d = &r.diagnostics;
    Ok(pb::WarpFrameResult {
        frame_index: f.frame_index,
        omega: r.omega.clone(),
        warped_rotations: joints
            .iter()
            .map(|&j| {
                let q = r.warped[j].rotation;
                pb::JointRotation {
                    joint: skel.names[j].clone(),
                    rotation: Some(pb::Quat {
                        x: q.x,
                        y: q.y,
                        z: q.z,
                        w: q.w,
                    }),
                }
            })
            .collect(),
        features: r
            .s
            .iter()
            .zip(&r.perceived_pixels)
            .enumerate()
            .map(|(k, (&v, &px))| value(k, v, px))
            .collect(),
        targets: r.s_star.clone(),
        diagnostics: Some(pb_diagnostics(d, r.iterations)),
        timings: Some(convert::stage_timings(&r.times)),
        unwarped_features: r.unwarped.as_ref().map_or_else(Vec::new, |u| {
            u.iter()
                .enumerate()
                .map(|(k, &v)| {
                    let px = r.unwarped_pixels.as_ref().map_or(0, |p| p[k]);
                    value(k, v, px)
                })
                .collect()
        }),
        delta_omega: r.delta_omega.clone(),
        primary_rays: r.primary_rays,
        shadow_rays: r.shadow_rays,
    })
}

async fn run_frame(
    state: &Arc<State>,
    slot: Arc<SessionSlot>,
    f: pb::WarpFrame,
) -> Result<pb::WarpFrameResult, Status> {
    Ok(run_blocking(state, move || frame(&slot, &f)).await??)
}

type ResponseStream = Pin<Box<dyn Stream<Item = Result<pb::WarpSessionResponse, Status>> + Send>>;

#[tonic::async_trait]
impl WarpService for Warp {
    type WarpSessionStream = ResponseStream;

    async fn warp_session(
        &self,
        request: Request<Streaming<pb::WarpSessionRequest>>,
    ) -> Result<Response<Self::WarpSessionStream>, Status> {
        let mut inbound = request.into_inner();
        let config = match inbound.next().await {
            Some(Ok(pb::WarpSessionRequest {
                msg: Some(pb::warp_session_request::Msg::Config(c)),
            })) => c,
            Some(Ok(_)) => {
                return Err(EngineError::FailedPrecondition(
                    "the first WarpSession message must be a config".into(),
                )
                .into())
            }
            Some(Err(e)) => return Err(e),
            None => {
                return Err(
                    EngineError::invalid("config", "the stream ended before a config").into(),
                )
            }
        };
        let state = self.state.clone();
        let (id, slot, started) = open(&state, &config)?;
        let (tx, rx) = tokio::sync::mpsc::channel::<Result<pb::WarpSessionResponse, Status>>(1);
        tokio::spawn(async move {
            let msg = pb::WarpSessionResponse {
                msg: Some(pb::warp_session_response::Msg::Started(started)),
            };
            if tx.send(Ok(msg)).await.is_ok() {
                while let Some(m) = inbound.next().await {
                    let reply = match m {
                        Ok(pb::WarpSessionRequest {
                            msg: Some(pb::warp_session_request::Msg::Frame(f)),
                        }) => run_frame(&state, slot.clone(), f).await.map(|r| {
                            pb::WarpSessionResponse {
                                msg: Some(pb::warp_session_response::Msg::Result(r)),
                            }
                        }),
                        Ok(_) => Err(EngineError::FailedPrecondition(
                            "only the first message may be a config".into(),
                        )
                        .into()),
                        Err(e) => Err(e),
                    };
                    let failed = reply.is_err();
                    if tx.send(reply).await.is_err() || failed {
                        break;
                    }
                }
            }
            state.close_session(&id);
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn warp_step(
        &self,
        request: Request<pb::WarpStepRequest>,
    ) -> Result<Response<pb::WarpStepResponse>, Status> {
        let req = request.into_inner();
        let (id, slot, started) = match &req.session {
            Some(pb::warp_step_request::Session::Config(c)) => {
                let (id, slot, started) = open(&self.state, c)?;
                (id, slot, Some(started))
            }
            Some(pb::warp_step_request::Session::SessionId(id)) => {
                (id.clone(), self.state.session(id)?, None)
            }
            None => return Err(EngineError::invalid("session", "set session_id or config").into()),
        };
        let result = match req.frame {
            Some(f) => Some(run_frame(&self.state, slot, f).await?),
            None => None,
        };
        if req.close_session {
            self.state.close_session(&id);
        }
        Ok(Response::new(pb::WarpStepResponse {
            session_id: id,
            result,
            started,
        }))
    }

    async fn warp_clip(
        &self,
        request: Request<pb::WarpClipRequest>,
    ) -> Result<Response<pb::WarpClipResponse>, Status> {
        let t0 = Instant::now();
        let req = request.into_inner();
        let mut reply = if req.clip_asset_id.is_empty() {
            let plan = clip_plan(&self.state, &req)?;
            run_blocking(&self.state, move || run_clip(plan)).await??
        } else {
            // Retargeting the asset's clip is CPU work too: keep it off the async threads.
            let state = self.state.clone();
            run_blocking(&self.state, move || {
                clip_plan(&state, &req).and_then(run_clip)
            })
            .await??
        };
        if let Some(t) = reply.timings.as_mut() {
            t.total_ms = t0.elapsed().as_secs_f64() * 1e3;
            super::metrics::record_evaluations(t.evaluations as u64);
        }
        Ok(Response::new(reply))
    }
}

/// A validated configuration: everything a session needs, not yet registered.
struct Prepared {
    scene: Arc<Scene>,
    config: SessionConfig,
    resolved: Vec<ResolvedFeature>,
    idle: Duration,
    /// The started message without a session id.
    started: pb::WarpSessionStarted,
}

/// Validates a configuration (scene, units, targets, controller, idle timeout) and
/// resolves it, without opening a session: [`open`] registers one, `WarpClip` runs one
/// privately.
fn prepare(state: &State, c: &pb::WarpConfig) -> Result<Prepared> {
    let scene = state.scene(&c.scene_id, "config.scene_id")?;
    let units = units(&scene, &c.units)?;
    let (targets, resolved) = targets(&scene, &c.targets, "config.targets")?;
    let (params, mode) = params(c.controller.as_ref())?;
    let idle = if c.idle_timeout_s == 0.0 {
        DEFAULT_IDLE
    } else if c.idle_timeout_s.is_finite()
        && c.idle_timeout_s > 0.0
        && c.idle_timeout_s <= MAX_IDLE_S
    {
        Duration::from_secs_f32(c.idle_timeout_s)
    } else {
        return Err(EngineError::invalid(
            "config.idle_timeout_s",
            format!("must be in (0, {MAX_IDLE_S}] seconds"),
        ));
    };
    let started = pb::WarpSessionStarted {
        session_id: String::new(),
        units: units
            .iter()
            .enumerate()
            .map(|(k, u)| pb::ResolvedUnit {
                index: k as u32,
                name: u.name.clone(),
                standard: u.standard.map_or(0, |s| s.number()),
                dofs: u
                    .dofs
                    .iter()
                    .map(|d| {
                        let a = d.joint_local_axis(&scene.character.skeleton);
                        pb::JointAxisWeight {
                            joint: scene.character.skeleton.names[d.joint].clone(),
                            axis: Some(pb::Vec3 {
                                x: a.x,
                                y: a.y,
                                z: a.z,
                            }),
                            weight: d.weight,
                        }
                    })
                    .collect(),
                min_rad: u.min_rad,
                max_rad: u.max_rad,
                stiffness: u.stiffness,
            })
            .collect(),
        target_names: resolved.iter().map(|r| r.name.clone()).collect(),
        controller: Some(pb::ControllerParams {
            gain: Some(params.gain),
            ds_max: Some(params.ds_max),
            h_rad: Some(params.h_rad),
            max_step_rad: Some(params.max_step_rad),
            lambda_max: Some(params.lambda_max),
            sigma_threshold: Some(params.sigma_threshold),
            null_space_gain: Some(params.null_space_gain),
            iterations_per_frame: Some(params.iterations_per_frame),
            mode: match mode {
                Mode::None => pb::ControllerMode::None,
                Mode::SfAdaptation => pb::ControllerMode::SfAdaptation,
                Mode::Viswarp => pb::ControllerMode::Viswarp,
                Mode::Paper => pb::ControllerMode::Paper,
            } as i32,
        }),
        idle_timeout_s: idle.as_secs_f32(),
    };
    Ok(Prepared {
        config: SessionConfig {
            units,
            targets,
            params,
            mode,
            report_unwarped: c.report_unwarped,
        },
        scene,
        resolved,
        idle,
        started,
    })
}

/// Most output frames of one `WarpClip`.
const MAX_CLIP_FRAMES: usize = 10_000;
/// Most keys of a `WarpClip` camera track.
const MAX_CAMERA_KEYS: usize = 10_000;
/// Highest `WarpClip` output rate, Hz.
const MAX_CLIP_RATE_HZ: f64 = 240.0;

/// How a camera-track key is oriented.
#[derive(Clone, Copy)]
enum KeyView {
    LookAt {
        target: Vec3,
        up: Vec3,
    },
    /// A rotation (slerped via the key's camera).
    Rotation,
}

/// One validated camera-track key.
struct CameraKey {
    time_s: f32,
    position: Vec3,
    view: KeyView,
    fov_y_deg: f32,
    camera: Camera,
}

/// The observer of a `WarpClip`.
enum ClipCamera {
    Fixed(Camera),
    Track(Vec<CameraKey>),
}

/// A validated `WarpClip` request.
struct ClipPlan {
    prepared: Prepared,
    /// The clip to warp, on the scene's character.
    clip: Clip,
    changes: crate::scene::SceneChanges,
    /// None: the scene's default camera.
    camera: Option<ClipCamera>,
    rate_hz: f64,
    /// Clip time of every output frame, seconds.
    times: Vec<f64>,
    start_s: f64,
}

/// The clip's key rate: (keys − 1) / duration of its densest track, 30 Hz when unknown,
/// at most 240 Hz.
fn native_rate_hz(clip: &crate::rig::Clip) -> f64 {
    let keys = clip.tracks.iter().map(|t| t.times.len()).max().unwrap_or(0);
    if clip.duration > 0.0 && keys > 1 {
        ((keys - 1) as f64 / clip.duration as f64).min(MAX_CLIP_RATE_HZ)
    } else {
        30.0
    }
}

/// A camera's camera-to-world rotation (looks along local −Z, +Y up).
fn camera_rotation(c: &Camera) -> Quat {
    Quat::from_mat3(&glam::Mat3::from_cols(c.right, c.up, -c.forward)).normalize()
}

/// Validates a camera track: keys strictly increasing in time, one raster.
fn camera_track(track: &pb::CameraTrack) -> Result<Vec<CameraKey>> {
    if track.keys.is_empty() || track.keys.len() > MAX_CAMERA_KEYS {
        return Err(EngineError::invalid(
            "camera_track.keys",
            format!(
                "must hold 1..={MAX_CAMERA_KEYS} keys, got {}",
                track.keys.len()
            ),
        ));
    }
    let mut keys: Vec<CameraKey> = Vec::with_capacity(track.keys.len());
    for (k, key) in track.keys.iter().enumerate() {
        let f = format!("camera_track.keys[{k}]");
        if !key.time_s.is_finite() {
            return Err(EngineError::invalid(
                format!("{f}.time_s"),
                "must be finite",
            ));
        }
        if let Some(prev) = keys.last() {
            if key.time_s <= prev.time_s {
                return Err(EngineError::invalid(
                    format!("{f}.time_s"),
                    format!(
                        "keys must be strictly increasing in time: {} s follows {} s",
                        key.time_s, prev.time_s
                    ),
                ));
            }
        }
        let c = key
            .camera
            .as_ref()
            .ok_or_else(|| EngineError::invalid(format!("{f}.camera"), "is required"))?;
        let camera = convert::camera(Some(c), &format!("{f}.camera"))?;
        if let Some(first) = keys.first() {
            if (camera.width, camera.height) != (first.camera.width, first.camera.height) {
                return Err(EngineError::invalid(
                    format!("{f}.camera.width_px"),
                    format!(
                        "all keys must share width_px × height_px: {}×{} here, {}×{} at key 0",
                        camera.width, camera.height, first.camera.width, first.camera.height
                    ),
                ));
            }
        }
        let position = c
            .position
            .as_ref()
            .map_or(Vec3::ZERO, |v| Vec3::new(v.x, v.y, v.z));
        let view = match &c.orientation {
            Some(pb::camera::Orientation::LookAt(la)) => KeyView::LookAt {
                target: la
                    .target
                    .as_ref()
                    .map_or(Vec3::ZERO, |v| Vec3::new(v.x, v.y, v.z)),
                up: la.up.as_ref().map_or(Vec3::Y, |v| Vec3::new(v.x, v.y, v.z)),
            },
            _ => KeyView::Rotation,
        };
        keys.push(CameraKey {
            time_s: key.time_s,
            position,
            view,
            fov_y_deg: c.fov_y_deg,
            camera,
        });
    }
    Ok(keys)
}

/// The track's camera at clip time `t`: the end keys hold outside the track; between
/// keys position, fov and (both keys look_at) target and up are lerped, else the
/// orientations (look_at converted to a rotation) are slerped.
fn track_camera(keys: &[CameraKey], t: f32) -> Result<Camera> {
    let last = keys.len() - 1;
    if t <= keys[0].time_s {
        return Ok(keys[0].camera);
    }
    if t >= keys[last].time_s {
        return Ok(keys[last].camera);
    }
    let i1 = keys.partition_point(|k| k.time_s <= t);
    let (k0, k1) = (&keys[i1 - 1], &keys[i1]);
    let a = (t - k0.time_s) / (k1.time_s - k0.time_s);
    let position = k0.position.lerp(k1.position, a);
    let fov = k0.fov_y_deg + (k1.fov_y_deg - k0.fov_y_deg) * a;
    let (w, h) = (k0.camera.width, k0.camera.height);
    let r = match (k0.view, k1.view) {
        (KeyView::LookAt { target: t0, up: u0 }, KeyView::LookAt { target: t1, up: u1 }) => {
            Camera::try_look_at(position, t0.lerp(t1, a), u0.lerp(u1, a), fov, w, h)
        }
        _ => {
            let q = camera_rotation(&k0.camera).slerp(camera_rotation(&k1.camera), a);
            Camera::try_from_rotation(position, q, fov, w, h)
        }
    };
    r.map_err(|e| {
        EngineError::invalid(
            "camera_track",
            format!(
                "the camera between keys {} and {i1} at {t} s is degenerate: {e}",
                i1 - 1
            ),
        )
    })
}

/// The clip `name` (empty: the first) of a clip asset, retargeted by role onto the
/// scene's character as a scene's `clip_asset_ids` are: the source's roles found from
/// its skinned joints, its own key rate kept (at most 240 Hz).
fn asset_clip(scene: &Scene, asset: &AssetRecord, name: &str) -> Result<Clip> {
    let src = &asset.imported;
    let known = || {
        src.clips
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if src.clips.is_empty() {
        return Err(EngineError::invalid(
            "clip_asset_id",
            format!("asset '{}' has no clips", asset.id),
        ));
    }
    let clip = if name.is_empty() {
        &src.clips[0]
    } else {
        src.clips.iter().find(|c| c.name == name).ok_or_else(|| {
            EngineError::invalid(
                "clip",
                format!(
                    "unknown clip '{name}' in asset '{}' (known: {})",
                    asset.id,
                    known()
                ),
            )
        })?
    };
    let target_roles = scene.roles.as_ref().ok_or_else(|| {
        EngineError::invalid(
            "clip_asset_id",
            format!(
                "the character of scene '{}' has no humanoid role map to retarget onto",
                scene.id
            ),
        )
    })?;
    let source_roles = clip_asset_roles(asset, "clip_asset_id")?;
    retarget_asset_clip(
        asset,
        &source_roles,
        clip,
        &scene.character.skeleton,
        target_roles,
        "clip_asset_id",
    )
}

/// Validates a `WarpClip` request (cheap checks, before any evaluation; retargeting a
/// clip asset's clip is the one costly step).
fn clip_plan(state: &State, req: &pb::WarpClipRequest) -> Result<ClipPlan> {
    // An unknown asset is NOT_FOUND whatever else the request holds.
    let asset = if req.clip_asset_id.is_empty() {
        None
    } else {
        convert::name_field(&req.clip_asset_id, "clip_asset_id")?;
        let found = state
            .assets
            .read()
            .expect("asset lock")
            .get(&req.clip_asset_id)
            .cloned();
        Some(found.ok_or_else(|| {
            EngineError::not_found(
                "clip_asset_id",
                format!("asset '{}' not found", req.clip_asset_id),
            )
        })?)
    };
    let c = req
        .config
        .as_ref()
        .ok_or_else(|| EngineError::invalid("config", "is required"))?;
    let mut prepared = prepare(state, c)?;
    convert::name_field(&req.clip, "clip")?;
    let scene = &prepared.scene;
    let clip = match &asset {
        Some(a) => asset_clip(scene, a, &req.clip)?,
        None => {
            let known = || {
                scene
                    .clips
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            if req.clip.is_empty() {
                return Err(EngineError::invalid(
                    "clip",
                    format!(
                        "is required without clip_asset_id (clips of scene '{}': {})",
                        scene.id,
                        known()
                    ),
                ));
            }
            scene
                .clip(&req.clip)
                .ok_or_else(|| {
                    EngineError::invalid(
                        "clip",
                        format!(
                            "unknown clip '{}' in scene '{}' (known: {})",
                            req.clip,
                            scene.id,
                            known()
                        ),
                    )
                })?
                .clone()
        }
    };
    let rate_hz = if req.frame_rate_hz == 0.0 {
        native_rate_hz(&clip)
    } else if req.frame_rate_hz.is_finite()
        && req.frame_rate_hz > 0.0
        && req.frame_rate_hz as f64 <= MAX_CLIP_RATE_HZ
    {
        req.frame_rate_hz as f64
    } else {
        return Err(EngineError::invalid(
            "frame_rate_hz",
            format!(
                "must be in (0, {MAX_CLIP_RATE_HZ}] Hz (0 = the clip's rate), got {}",
                req.frame_rate_hz
            ),
        ));
    };
    for (v, f) in [(req.start_s, "start_s"), (req.end_s, "end_s")] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(EngineError::invalid(
                f,
                format!("must be finite and >= 0 seconds, got {v}"),
            ));
        }
    }
    if req.end_s != 0.0 && req.end_s <= req.start_s {
        return Err(EngineError::invalid(
            "end_s",
            format!(
                "must be > start_s ({} s), got {} s (0 = the clip's end)",
                req.start_s, req.end_s
            ),
        ));
    }
    let duration = clip.duration.max(0.0) as f64;
    let start_s = req.start_s as f64;
    let end_s = if req.end_s == 0.0 {
        duration
    } else {
        (req.end_s as f64).min(duration)
    };
    let span = end_s - start_s;
    if span <= 0.0 && !(duration == 0.0 && start_s == 0.0) {
        return Err(EngineError::invalid(
            "start_s",
            format!(
                "must be before the end of clip '{}' ({duration} s), got {start_s} s",
                clip.name
            ),
        ));
    }
    // A range within a thousandth of a frame of a whole number of frames counts as whole.
    let frames = if span > 0.0 {
        (span * rate_hz - 1e-3).ceil().max(0.0) + 1.0
    } else {
        1.0
    };
    if frames > MAX_CLIP_FRAMES as f64 {
        return Err(EngineError::invalid(
            "frame_rate_hz",
            format!(
                "{frames} output frames (ceil((end_s − start_s) · frame_rate_hz) + 1) exceed \
                 the limit of {MAX_CLIP_FRAMES}: lower the rate or shorten [start_s, end_s]"
            ),
        ));
    }
    let times: Vec<f64> = (0..frames as usize)
        .map(|i| (start_s + i as f64 / rate_hz).min(end_s))
        .collect();
    let camera = match &req.camera_source {
        Some(pb::warp_clip_request::CameraSource::FixedCamera(c)) => {
            Some(ClipCamera::Fixed(convert::camera(Some(c), "fixed_camera")?))
        }
        Some(pb::warp_clip_request::CameraSource::CameraTrack(t)) => {
            Some(ClipCamera::Track(camera_track(t)?))
        }
        None => None,
    };
    if let Some(n) = req.iterations_per_frame {
        if !(1..=16).contains(&n) {
            return Err(EngineError::invalid(
                "iterations_per_frame",
                format!("must be in 1..=16, got {n}"),
            ));
        }
        prepared.config.params.iterations_per_frame = n;
        if let Some(c) = prepared.started.controller.as_mut() {
            c.iterations_per_frame = Some(n);
        }
    }
    // Every frame reports s(m(t)).
    prepared.config.report_unwarped = true;
    let changes = convert::scene_changes(req.scene_changes.as_ref(), "scene_changes")?;
    Ok(ClipPlan {
        prepared,
        clip,
        changes,
        camera,
        rate_hz,
        times,
        start_s,
    })
}

fn pb_diagnostics(d: &crate::control::Diagnostics, iterations: u32) -> pb::Diagnostics {
    pb::Diagnostics {
        sigma_min: d.sigma_min,
        sigma_max: d.sigma_max,
        rank: d.rank,
        lambda: d.lambda,
        error_capped: d.error_capped,
        step_clamped: d.step_clamped,
        limit_hit_units: d.limit_hit_units.clone(),
        iterations,
        error_norm: d.error_norm,
    }
}

/// Warps every frame of the clip with a private session (blocking: CPU work) and
/// exports the warped motion. `warped` features are measured on the exported pose θ
/// (one extra evaluation per frame), `unwarped` on m(t).
fn run_clip(plan: ClipPlan) -> Result<pb::WarpClipResponse> {
    let ClipPlan {
        prepared,
        clip,
        changes,
        camera,
        rate_hz,
        times,
        start_s,
    } = plan;
    let scene = with_changes(prepared.scene, &changes)?;
    let anim = &clip;
    let camera = match camera {
        Some(c) => c,
        None => ClipCamera::Fixed(camera_or_default(&scene, None)?),
    };
    let mut session = WarpSession::new(prepared.config).map_err(|e| rebase(e, "config.targets"))?;
    let queries: Vec<crate::eval::FeatureQuery> =
        session.config.targets.iter().map(|t| t.query).collect();
    let motion = queries
        .iter()
        .any(|q| q.kind == crate::features::FeatureKind::MotionCoverage);
    let features = &prepared.resolved;
    let value = |k: usize, v: f64, px: u64, unoccluded: u64| {
        let rf = &features[k];
        pb::FeatureValue {
            name: rf.name.clone(),
            kind: rf.kind,
            parts: rf.parts.clone(),
            value: v,
            perceived_pixels: px,
            unoccluded_pixels: unoccluded,
        }
    };
    let mut timings = crate::session::FrameTimes::default();
    let mut previous: Option<Vec<crate::trace::PartId>> = None;
    let mut frames = Vec::with_capacity(times.len());
    let mut warped_poses = Vec::with_capacity(times.len());
    let mut key_times: Vec<f32> = Vec::with_capacity(times.len());
    for (i, &t) in times.iter().enumerate() {
        let t = t as f32;
        let cam = match &camera {
            ClipCamera::Fixed(c) => *c,
            ClipCamera::Track(keys) => track_camera(keys, t)?,
        };
        let mut m = scene.rest_pose();
        anim.sample(anim.clip_time(t, false), &mut m);
        let r = session.frame(&scene, &m, &cam)?;
        let e = evaluate(&scene, &r.warped, &cam, &queries, previous.as_deref());
        if motion {
            previous = Some(e.samples.perceived_parts());
        }
        // The frame, and the evaluation of the pose it exports.
        timings.add_frame(&r.times);
        timings.add_evaluation(&e.times);
        timings.evaluations = timings.evaluations.saturating_add(1);
        frames.push(pb::ClipFrameFeatures {
            frame: i as u32,
            time_s: t,
            unwarped: r.unwarped.as_ref().map_or_else(Vec::new, |u| {
                u.iter()
                    .enumerate()
                    .map(|(k, &v)| {
                        let px = r.unwarped_pixels.as_ref().map_or(0, |p| p[k]);
                        value(k, v, px, 0)
                    })
                    .collect()
            }),
            warped: e
                .values
                .iter()
                .enumerate()
                .map(|(k, v)| value(k, v.value, v.perceived_pixels, v.unoccluded_pixels))
                .collect(),
            targets: r.s_star.clone(),
            omega: r.omega.clone(),
            diagnostics: Some(pb_diagnostics(&r.diagnostics, r.iterations)),
        });
        // Keys from 0, strictly increasing even when the clamped last frame lies
        // closer to its predecessor than f32 resolves.
        let mut key = (t as f64 - start_s) as f32;
        if let Some(&prev) = key_times.last() {
            if key <= prev {
                key = f32::from_bits(prev.to_bits() + 1);
            }
        }
        key_times.push(key.max(0.0));
        warped_poses.push(r.warped);
    }
    let skeleton = &scene.character.skeleton;
    let gltf = crate::export::clip_to_glb(
        skeleton,
        &format!("{}_warped", clip.name),
        &key_times,
        &warped_poses,
    );
    let bvh = crate::export::clip_to_bvh(skeleton, (1.0 / rate_hz) as f32, &warped_poses, 1.0);
    Ok(pb::WarpClipResponse {
        gltf,
        bvh: bvh.into_bytes(),
        frames,
        units: prepared.started.units,
        // total_ms is the RPC's wall time, set by the handler.
        timings: Some(convert::stage_timings(&crate::session::FrameTimes {
            total_ms: 0.0,
            ..timings
        })),
        frame_rate_hz: rate_hz as f32,
    })
}
