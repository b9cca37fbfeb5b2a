//! Warp sessions over the bidirectional `WarpSession` stream.
//!
//! In: a [`pb::WarpConfig`], then one [`pb::WarpFrame`] per call. Out: the
//! [`pb::WarpSessionStarted`] reply, then one [`pb::WarpFrameResult`] per frame.
//!
//! * Backpressure: [`WarpSession::frame`] sends a frame and waits for its result
//!   before it returns, and takes `&mut self`, so exactly one frame is in flight.
//! * Deadlines: tonic's request timeout does not bound a stream body, so every frame
//!   is bounded here by [`SessionOptions::frame_deadline`] (send and reply). A missed
//!   deadline is [`ClientError::FrameDeadline`]; the stream is then ended (frames
//!   half-closed, the response dropped, so the server ends the session after the
//!   frame it is computing) and the session takes no more frames
//!   ([`ClientError::SessionClosed`]), because a late reply could otherwise be taken
//!   for the next frame's.
//! * Reconnects: [`ReconnectingSession`] re-opens the stream (re-sending the
//!   configuration) when the connection fails (UNAVAILABLE, reset connection), with
//!   the client's retry policy, and re-sends the frame that failed.
//!
//! What a reconnect means for the warp: the server's session state is gone, so **ω
//! restarts at 0** (the motion jumps back to the unwarped one and the controller
//! converges again from there), the previous mask M_{t−1} is empty (the first
//! frame's motion_coverage equals its coverage), and the session id changes. The
//! client carries over what it knows: the configuration (with the targets of the
//! last accepted `targets_set`), and for the first frame on the new stream the pose
//! and camera the old session would have used (an implicit clip pose advanced by
//! `dt_s`, the last camera).
use std::time::Duration;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Streaming;

use crate::connection::Client;
use crate::error::{ClientError, Result};
use crate::pb;
use crate::retry::{is_retryable, RetryPolicy};

/// Deadlines of a session.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionOptions {
    /// Bound on opening the stream and receiving `WarpSessionStarted`.
    pub open_deadline: Duration,
    /// Bound on each frame: sending it and receiving its result.
    pub frame_deadline: Duration,
}

impl Client {
    /// Session deadlines equal to the client's request deadline.
    pub fn session_options(&self) -> SessionOptions {
        SessionOptions {
            open_deadline: self.request_timeout(),
            frame_deadline: self.request_timeout(),
        }
    }

    /// Opens a warp session: sends `config`, waits for `WarpSessionStarted`
    /// (deadlines: [`Client::session_options`]).
    pub async fn warp_session(&self, config: pb::WarpConfig) -> Result<WarpSession> {
        self.warp_session_with(config, self.session_options()).await
    }

    /// Opens a warp session with explicit deadlines; opening is retried per the
    /// client's retry policy while it fails with UNAVAILABLE.
    pub async fn warp_session_with(
        &self,
        config: pb::WarpConfig,
        options: SessionOptions,
    ) -> Result<WarpSession> {
        self.retry_policy()
            .run(is_retryable, || {
                open_once(self, config.clone(), options.clone())
            })
            .await
    }

    /// Opens a session that re-opens itself when the connection fails (see the
    /// module docs for what that means for ω).
    pub async fn reconnecting_session(
        &self,
        config: pb::WarpConfig,
        options: SessionOptions,
    ) -> Result<ReconnectingSession> {
        let session = self
            .warp_session_with(config.clone(), options.clone())
            .await?;
        Ok(ReconnectingSession {
            client: self.clone(),
            config,
            options,
            policy: self.retry_policy().clone(),
            session: Some(session),
            fresh: true,
            continuity: Continuity::default(),
            reconnects: 0,
            last_reopened: false,
        })
    }
}

async fn open_once(
    client: &Client,
    config: pb::WarpConfig,
    options: SessionOptions,
) -> Result<WarpSession> {
    let (tx, rx) = mpsc::channel(1);
    tx.try_send(pb::WarpSessionRequest {
        msg: Some(pb::warp_session_request::Msg::Config(config)),
    })
    .map_err(|_| ClientError::Protocol("session channel closed".into()))?;
    let mut warp = client.warp();
    let deadline = options.open_deadline;
    let open = async move {
        // No grpc-timeout: it would bound the whole stream.
        let mut stream = warp
            .warp_session(client.request_without_deadline(ReceiverStream::new(rx)))
            .await?
            .into_inner();
        let first = stream.message().await?;
        Ok::<_, ClientError>((stream, first))
    };
    let (stream, first) = match tokio::time::timeout(deadline, open).await {
        Err(_) => return Err(ClientError::Timeout(deadline)),
        Ok(r) => r?,
    };
    match first.and_then(|m| m.msg) {
        Some(pb::warp_session_response::Msg::Started(started)) => Ok(WarpSession {
            link: Some(Link { stream, tx }),
            started,
            frame_deadline: options.frame_deadline,
            in_flight: None,
            closed: None,
        }),
        other => Err(ClientError::Protocol(format!(
            "expected WarpSessionStarted, got {other:?}"
        ))),
    }
}

#[derive(Debug)]
struct Link {
    stream: Streaming<pb::WarpSessionResponse>,
    tx: mpsc::Sender<pb::WarpSessionRequest>,
}

/// An open `WarpSession` stream. Dropping it cancels the stream and ends the
/// session; [`WarpSession::close`] ends it cleanly.
#[derive(Debug)]
pub struct WarpSession {
    link: Option<Link>,
    started: pb::WarpSessionStarted,
    frame_deadline: Duration,
    /// `frame_index` of a frame sent whose result has not been read.
    in_flight: Option<u64>,
    /// Why the session takes no more frames.
    closed: Option<String>,
}

impl WarpSession {
    /// The server's reply to the config (session id, resolved units, …).
    pub fn started(&self) -> &pb::WarpSessionStarted {
        &self.started
    }

    /// The per-frame deadline.
    pub fn frame_deadline(&self) -> Duration {
        self.frame_deadline
    }

    /// Changes the per-frame deadline for later frames.
    pub fn set_frame_deadline(&mut self, deadline: Duration) {
        self.frame_deadline = deadline;
    }

    /// Whether the session still takes frames.
    pub fn is_open(&self) -> bool {
        self.link.is_some()
    }

    /// Sends one frame and waits, within the per-frame deadline, for its result.
    /// Any error ends the session (the server ends the stream on errors too).
    pub async fn frame(&mut self, frame: pb::WarpFrame) -> Result<pb::WarpFrameResult> {
        if let Some(k) = self.in_flight.take() {
            self.fail(format!(
                "the call for frame {k} was dropped before its result arrived"
            ));
        }
        let Some(link) = self.link.as_mut() else {
            let why = self.closed.clone().unwrap_or_else(|| "closed".into());
            return Err(ClientError::SessionClosed(why));
        };
        let index = frame.frame_index;
        let deadline = self.frame_deadline;
        self.in_flight = Some(index);
        let outcome = tokio::time::timeout(deadline, exchange(link, frame)).await;
        self.in_flight = None;
        match outcome {
            Err(_) => {
                self.fail(format!("frame {index} missed its deadline of {deadline:?}"));
                Err(ClientError::FrameDeadline {
                    frame_index: index,
                    deadline,
                })
            }
            Ok(Err(e)) => {
                self.fail(e.to_string());
                Err(e)
            }
            Ok(Ok(r)) if r.frame_index != index => {
                let e = ClientError::Protocol(format!(
                    "result for frame {} while waiting for frame {index}",
                    r.frame_index
                ));
                self.fail(e.to_string());
                Err(e)
            }
            Ok(Ok(r)) => Ok(r),
        }
    }

    /// Half-closes the stream and waits (within the frame deadline) for the server
    /// to end the session.
    pub async fn close(mut self) -> Result<()> {
        let Some(Link { mut stream, tx }) = self.link.take() else {
            return Ok(());
        };
        drop(tx);
        match tokio::time::timeout(self.frame_deadline, stream.message()).await {
            Err(_) => Err(ClientError::Timeout(self.frame_deadline)),
            Ok(Ok(None)) => Ok(()),
            Ok(Ok(Some(m))) => Err(ClientError::Protocol(format!(
                "unexpected message after close: {m:?}"
            ))),
            Ok(Err(s)) => Err(s.into()),
        }
    }

    /// Drops the stream (ending the session on the server) and records why.
    fn fail(&mut self, why: String) {
        self.link = None;
        self.closed.get_or_insert(why);
    }
}

async fn exchange(link: &mut Link, frame: pb::WarpFrame) -> Result<pb::WarpFrameResult> {
    let msg = pb::WarpSessionRequest {
        msg: Some(pb::warp_session_request::Msg::Frame(frame)),
    };
    if link.tx.send(msg).await.is_err() {
        // The request stream is gone: the call ended; its status says why.
        return match link.stream.message().await {
            Err(s) => Err(s.into()),
            Ok(_) => Err(ClientError::Protocol(
                "the server stopped reading the session's frames".into(),
            )),
        };
    }
    match link.stream.message().await? {
        None => Err(ClientError::Protocol(
            "the server ended the session stream without a status".into(),
        )),
        Some(pb::WarpSessionResponse {
            msg: Some(pb::warp_session_response::Msg::Result(r)),
        }) => Ok(r),
        Some(other) => Err(ClientError::Protocol(format!(
            "expected WarpFrameResult, got {other:?}"
        ))),
    }
}

/// What the server would use for a frame that leaves pose or camera unset: the
/// previous frame's clip advanced by `dt_s` (else the rest pose), the previous camera
/// (else the scene's default camera).
#[derive(Clone, Debug, Default, PartialEq)]
struct Continuity {
    pose: Option<pb::Pose>,
    camera: Option<pb::Camera>,
}

impl Continuity {
    /// The explicit pose and camera equivalent to `frame`'s after the frames seen so far.
    fn resolve(&self, frame: &pb::WarpFrame) -> Continuity {
        let pose = match (&frame.pose, &self.pose) {
            (Some(p), _) => Some(p.clone()),
            (
                None,
                Some(pb::Pose {
                    source: Some(pb::pose::Source::Clip(c)),
                }),
            ) => Some(pb::Pose {
                source: Some(pb::pose::Source::Clip(pb::ClipTime {
                    time_s: c.time_s + frame.dt_s,
                    ..c.clone()
                })),
            }),
            (None, _) => None,
        };
        Continuity {
            pose,
            camera: frame.camera.or(self.camera),
        }
    }
}

/// A warp session that survives server restarts and broken connections: on a
/// connection failure it re-opens the stream with the same configuration and
/// re-sends the frame (bounded by the client's retry policy). See the module docs:
/// after a reconnect ω restarts at 0.
#[derive(Debug)]
pub struct ReconnectingSession {
    client: Client,
    config: pb::WarpConfig,
    options: SessionOptions,
    policy: RetryPolicy,
    session: Option<WarpSession>,
    /// No frame has succeeded on `session` yet.
    fresh: bool,
    continuity: Continuity,
    reconnects: u32,
    last_reopened: bool,
}

impl ReconnectingSession {
    /// The current stream's `WarpSessionStarted` (`None` between a failure and the
    /// next frame).
    pub fn started(&self) -> Option<&pb::WarpSessionStarted> {
        self.session.as_ref().map(|s| s.started())
    }

    /// Times the session was re-opened.
    pub fn reconnects(&self) -> u32 {
        self.reconnects
    }

    /// Whether the last successful frame was the first on a re-opened stream (its ω
    /// started from 0).
    pub fn last_frame_reopened(&self) -> bool {
        self.last_reopened
    }

    /// The configuration sent when (re-)opening.
    pub fn config(&self) -> &pb::WarpConfig {
        &self.config
    }

    /// Sends one frame and waits for its result, re-opening the session and
    /// re-sending the frame when the connection fails. Other errors (a bad frame, a
    /// missed deadline) are returned; the next call then opens a new session.
    pub async fn frame(&mut self, frame: pb::WarpFrame) -> Result<pb::WarpFrameResult> {
        let resolved = self.continuity.resolve(&frame);
        let max = self.policy.max_attempts.max(1);
        let mut attempt = 1;
        loop {
            if self.session.is_none() {
                let s = self
                    .client
                    .warp_session_with(self.config.clone(), self.options.clone())
                    .await?;
                self.session = Some(s);
                self.fresh = true;
                self.reconnects += 1;
            }
            let mut f = frame.clone();
            if self.fresh {
                f.pose = resolved.pose.clone();
                f.camera = resolved.camera;
            }
            let session = self.session.as_mut().expect("opened above");
            match session.frame(f).await {
                Ok(r) => {
                    self.last_reopened = self.fresh && self.reconnects > 0;
                    self.fresh = false;
                    self.continuity = resolved;
                    if !frame.targets_set.is_empty() {
                        self.config.targets = frame.targets_set.clone();
                    }
                    return Ok(r);
                }
                Err(e) => {
                    self.session = None;
                    if !is_retryable(&e) {
                        return Err(e);
                    }
                    if attempt >= max {
                        return Err(ClientError::RetriesExhausted {
                            attempts: attempt,
                            last: Box::new(e),
                        });
                    }
                    tokio::time::sleep(self.policy.delay(attempt)).await;
                    attempt += 1;
                }
            }
        }
    }

    /// Ends the current stream cleanly.
    pub async fn close(mut self) -> Result<()> {
        match self.session.take() {
            Some(s) => s.close().await,
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip_frame(t: Option<f32>, dt: f32, cam_x: Option<f32>) -> pb::WarpFrame {
        pb::WarpFrame {
            pose: t.map(|t| crate::clip_pose("talk", t, true)),
            camera: cam_x
                .map(|x| crate::camera_look_at([x, 1.5, 3.0], [0.0, 1.0, 0.0], 50.0, 8, 8)),
            dt_s: dt,
            ..Default::default()
        }
    }

    fn clip_time(c: &Continuity) -> Option<f32> {
        match c.pose.as_ref()?.source.as_ref()? {
            pb::pose::Source::Clip(c) => Some(c.time_s),
            _ => None,
        }
    }

    #[test]
    fn implicit_poses_advance_the_last_clip_and_cameras_hold() {
        let mut c = Continuity::default();
        // First frame without a pose: the rest pose, the default camera.
        let r = c.resolve(&clip_frame(None, 0.1, None));
        assert_eq!(r, Continuity::default());
        c = c.resolve(&clip_frame(Some(1.0), 0.0, Some(0.5)));
        assert_eq!(clip_time(&c), Some(1.0));
        for _ in 0..3 {
            c = c.resolve(&clip_frame(None, 0.25, None));
        }
        assert_eq!(clip_time(&c), Some(1.75));
        let pos = c.camera.as_ref().unwrap().position.unwrap();
        assert_eq!(pos.x, 0.5, "the last camera holds");
        // An explicit joint pose: later implicit frames are the rest pose.
        let joints = pb::WarpFrame {
            pose: Some(pb::Pose {
                source: Some(pb::pose::Source::Joints(pb::JointPose::default())),
            }),
            ..Default::default()
        };
        c = c.resolve(&joints);
        assert!(matches!(
            c.pose.as_ref().unwrap().source,
            Some(pb::pose::Source::Joints(_))
        ));
        assert_eq!(c.resolve(&clip_frame(None, 0.1, None)).pose, None);
    }
}
