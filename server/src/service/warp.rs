//! WarpService: `WarpSession` (bidirectional stream) and its unary twin `WarpStep`.
//! A session's state lives in [`State::sessions`] until its stream ends, it is closed,
//! or it idles past its timeout. `WarpClip` arrives with the offline-warping work.
use super::convert::{self, ResolvedFeature};
use super::perception::{camera_or_default, run_blocking, with_changes};
use super::state::{SessionSlot, State};
use super::status::unimplemented;
use crate::control::{
    ControllerParams, Mode, SessionConfig, Target, TargetFeature, TargetKind, WarpSession,
};
use crate::error::{EngineError, Result};
use crate::rig::{custom_unit, standard_unit, standard_units, AxisFrame, StandardUnit, WarpUnit};
use crate::scene::Scene;
use glam::Vec3;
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

fn targets(
    scene: &Scene,
    list: &[pb::FeatureTarget],
) -> Result<(Vec<TargetFeature>, Vec<ResolvedFeature>)> {
    if list.is_empty() || list.len() > MAX_TARGETS {
        return Err(EngineError::invalid(
            "config.targets",
            format!("must hold 1..={MAX_TARGETS} targets"),
        ));
    }
    let specs: Vec<pb::FeatureSpec> = list
        .iter()
        .map(|t| t.feature.clone().unwrap_or_default())
        .collect();
    let resolved = convert::features(scene, &specs, "config.targets[].feature")?;
    let tf = list
        .iter()
        .zip(&resolved)
        .enumerate()
        .map(|(k, (t, r))| {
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
                _ => {
                    return Err(EngineError::invalid(
                        format!("config.targets[{k}].target"),
                        "set absolute, a relative target or a direction",
                    ))
                }
            };
            Ok(TargetFeature {
                query: r.query,
                target: Target {
                    kind,
                    weight: t.weight,
                },
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((tf, resolved))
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
        Ok(pb::ControllerMode::SfAdaptation) => {
            return Err(EngineError::Unimplemented(
                "controller.mode: SF_ADAPTATION is not implemented yet (controller issue)".into(),
            ))
        }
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
    let scene = state.scene(&c.scene_id, "config.scene_id")?;
    let units = units(&scene, &c.units)?;
    let (targets, resolved) = targets(&scene, &c.targets)?;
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
            mode: if mode == Mode::None {
                pb::ControllerMode::None
            } else {
                pb::ControllerMode::Viswarp
            } as i32,
        }),
        idle_timeout_s: idle.as_secs_f32(),
    };
    let session = WarpSession::new(SessionConfig {
        units,
        targets,
        params,
        mode,
        report_unwarped: c.report_unwarped,
    })?;
    let (id, slot) = state.open_session(SessionSlot::new(session, scene, resolved, idle))?;
    Ok((
        id.clone(),
        slot,
        pb::WarpSessionStarted {
            session_id: id,
            ..started
        },
    ))
}

/// Runs one frame of a session (blocking: the evaluations are CPU work).
fn frame(slot: &SessionSlot, f: &pb::WarpFrame) -> Result<pb::WarpFrameResult> {
    let mut st = slot.inner.lock().expect("session lock");
    st.last_used = Instant::now();
    if !f.targets_set.is_empty() {
        return Err(EngineError::Unimplemented(
            "frame.targets_set is not implemented yet (controller issue)".into(),
        ));
    }
    if f.reset {
        st.session.reset();
    }
    let stored = st.scene.clone();
    let camera = camera_or_default(&stored, f.camera.as_ref()).map_err(|e| prefix(e, "frame"))?;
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
    if let Some(pb::Pose {
        source: Some(pb::pose::Source::Clip(c)),
    }) = &pose
    {
        st.clip = Some(c.clone());
    }
    let m = convert::pose(&stored, pose.as_ref(), "frame.pose")?;
    let changes = convert::scene_changes(f.scene_changes.as_ref(), "frame.scene_changes")?;
    let scene = with_changes(stored, &changes)?;
    let r = st.session.frame(&scene, &m, &camera)?;
    let skel = &scene.character.skeleton;
    let mut joints: Vec<usize> = st
        .session
        .config
        .units
        .iter()
        .flat_map(|u| u.dofs.iter().map(|d| d.joint))
        .collect();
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
        diagnostics: Some(pb::Diagnostics {
            sigma_min: d.sigma_min,
            sigma_max: d.sigma_max,
            rank: d.rank,
            lambda: d.lambda,
            error_capped: d.error_capped,
            step_clamped: d.step_clamped,
            limit_hit_units: d.limit_hit_units.clone(),
            iterations: r.iterations,
            error_norm: d.error_norm,
        }),
        timings: Some(pb::StageTimings {
            total_ms: r.times.total_ms,
            pose_ms: r.times.pose_ms,
            skin_ms: r.times.skin_ms,
            bvh_ms: r.times.bvh_ms,
            trace_ms: r.times.trace_ms,
            features_ms: r.times.features_ms,
            solve_ms: r.times.solve_ms,
            evaluations: r.times.evaluations,
        }),
        unwarped_features: r.unwarped.as_ref().map_or_else(Vec::new, |u| {
            u.iter().enumerate().map(|(k, &v)| value(k, v, 0)).collect()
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
        _: Request<pb::WarpClipRequest>,
    ) -> Result<Response<pb::WarpClipResponse>, Status> {
        Err(unimplemented(
            "WarpClip",
            "warping-units and controller issue",
        ))
    }
}
