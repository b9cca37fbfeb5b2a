//! The client library against an in-process mock `WarpService` on a loopback port:
//! one frame in flight, per-frame deadlines and cancellation, retries of unary calls
//! on UNAVAILABLE, and sessions that re-open (re-sending the configuration and the
//! implicit pose) when the server drops them.
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pb::warp_service_server::{WarpService, WarpServiceServer};
use tokio::sync::mpsc;
use tokio_stream::wrappers::{ReceiverStream, TcpListenerStream};
use tonic::{Request, Response, Status, Streaming};
use viswarp_client::{
    clip_pose, pb, Client, ClientError, ConnectOptions, RetryPolicy, SessionOptions,
};

#[derive(Default)]
struct MockState {
    /// Session configs received, in order.
    configs: Mutex<Vec<pb::WarpConfig>>,
    /// (session number, frame) for every frame received.
    frames: Mutex<Vec<(u32, pb::WarpFrame)>>,
    received: AtomicU32,
    replied: AtomicU32,
    max_outstanding: AtomicU32,
    /// End session 1 with UNAVAILABLE when it receives this many frames (0 = never).
    kill_session_1_at: AtomicU32,
    /// Delay the reply to this frame index by 2 s (u32::MAX = none).
    slow_frame: AtomicU32,
    /// Set when a session's inbound stream ended while a reply was pending.
    client_went_away: AtomicBool,
    /// Answer this many unary calls with UNAVAILABLE first.
    unavailable_calls: AtomicU32,
    step_calls: AtomicU32,
    clip_calls: AtomicU32,
}

#[derive(Clone)]
struct Mock(Arc<MockState>);

fn frame_result(index: u64, omega: f64) -> pb::WarpSessionResponse {
    pb::WarpSessionResponse {
        msg: Some(pb::warp_session_response::Msg::Result(
            pb::WarpFrameResult {
                frame_index: index,
                omega: vec![omega],
                delta_omega: vec![1.0],
                ..Default::default()
            },
        )),
    }
}

#[tonic::async_trait]
impl WarpService for Mock {
    type WarpSessionStream = ReceiverStream<Result<pb::WarpSessionResponse, Status>>;

    async fn warp_session(
        &self,
        request: Request<Streaming<pb::WarpSessionRequest>>,
    ) -> Result<Response<Self::WarpSessionStream>, Status> {
        let mut inbound = request.into_inner();
        let (out, rx) = mpsc::channel(4);
        let st = self.0.clone();
        tokio::spawn(async move {
            let config = match inbound.message().await {
                Ok(Some(pb::WarpSessionRequest {
                    msg: Some(pb::warp_session_request::Msg::Config(c)),
                })) => c,
                _ => return,
            };
            let session = {
                let mut c = st.configs.lock().unwrap();
                c.push(config);
                c.len() as u32
            };
            let started = pb::WarpSessionResponse {
                msg: Some(pb::warp_session_response::Msg::Started(
                    pb::WarpSessionStarted {
                        session_id: format!("s{session}"),
                        ..Default::default()
                    },
                )),
            };
            if out.send(Ok(started)).await.is_err() {
                return;
            }
            // Frames are read by this task and answered by another, so a client that
            // sent a second frame before the first result would show up as 2 outstanding.
            let (work_tx, mut work_rx) = mpsc::channel::<pb::WarpFrame>(8);
            let replier = {
                let st = st.clone();
                let out = out.clone();
                tokio::spawn(async move {
                    let mut n = 0u32;
                    while let Some(f) = work_rx.recv().await {
                        n += 1;
                        let kill = st.kill_session_1_at.load(SeqCst);
                        if session == 1 && kill != 0 && n >= kill {
                            let _ = out
                                .send(Err(Status::unavailable("server restarting")))
                                .await;
                            return;
                        }
                        let delay = if f.frame_index == st.slow_frame.load(SeqCst) as u64 {
                            Duration::from_secs(2)
                        } else {
                            Duration::from_millis(5)
                        };
                        tokio::time::sleep(delay).await;
                        st.replied.fetch_add(1, SeqCst);
                        if out
                            .send(Ok(frame_result(f.frame_index, n as f64)))
                            .await
                            .is_err()
                        {
                            return;
                        }
                    }
                })
            };
            loop {
                match inbound.message().await {
                    Ok(Some(pb::WarpSessionRequest {
                        msg: Some(pb::warp_session_request::Msg::Frame(f)),
                    })) => {
                        let got = st.received.fetch_add(1, SeqCst) + 1;
                        let outstanding = got - st.replied.load(SeqCst);
                        st.max_outstanding.fetch_max(outstanding, SeqCst);
                        st.frames.lock().unwrap().push((session, f.clone()));
                        if work_tx.send(f).await.is_err() {
                            break;
                        }
                    }
                    _ => {
                        // The client ended the stream (half-close or reset) while a
                        // result was pending.
                        if st.received.load(SeqCst) > st.replied.load(SeqCst) {
                            st.client_went_away.store(true, SeqCst);
                        }
                        replier.abort();
                        break;
                    }
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn warp_step(
        &self,
        request: Request<pb::WarpStepRequest>,
    ) -> Result<Response<pb::WarpStepResponse>, Status> {
        self.0.step_calls.fetch_add(1, SeqCst);
        if self
            .0
            .unavailable_calls
            .fetch_update(SeqCst, SeqCst, |n| n.checked_sub(1))
            .is_ok()
        {
            return Err(Status::unavailable("shutting down"));
        }
        let r = request.into_inner();
        Ok(Response::new(pb::WarpStepResponse {
            session_id: "step".into(),
            result: r.frame.map(|f| pb::WarpFrameResult {
                frame_index: f.frame_index,
                ..Default::default()
            }),
            started: None,
        }))
    }

    async fn warp_clip(
        &self,
        _request: Request<pb::WarpClipRequest>,
    ) -> Result<Response<pb::WarpClipResponse>, Status> {
        self.0.clip_calls.fetch_add(1, SeqCst);
        if self
            .0
            .unavailable_calls
            .fetch_update(SeqCst, SeqCst, |n| n.checked_sub(1))
            .is_ok()
        {
            return Err(Status::unavailable("shutting down"));
        }
        Ok(Response::new(pb::WarpClipResponse {
            frame_rate_hz: 10.0,
            ..Default::default()
        }))
    }
}

async fn serve() -> (String, Arc<MockState>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let state = Arc::new(MockState {
        slow_frame: AtomicU32::new(u32::MAX),
        ..Default::default()
    });
    let svc = WarpServiceServer::new(Mock(state.clone()));
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(svc)
            .serve_with_incoming(TcpListenerStream::new(listener))
            .await
            .unwrap();
    });
    (format!("http://{addr}"), state)
}

fn fast_retry(max_attempts: u32) -> RetryPolicy {
    RetryPolicy {
        max_attempts,
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(40),
        multiplier: 2.0,
        jitter: false,
    }
}

async fn client(addr: &str, max_attempts: u32) -> Client {
    Client::connect_with(
        addr,
        ConnectOptions {
            retry: fast_retry(max_attempts),
            ..ConnectOptions::default()
        },
    )
    .await
    .unwrap()
}

fn config() -> pb::WarpConfig {
    pb::WarpConfig {
        scene_id: "pillar".into(),
        ..Default::default()
    }
}

fn options(frame_deadline: Duration) -> SessionOptions {
    SessionOptions {
        open_deadline: Duration::from_secs(5),
        frame_deadline,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_frame_in_flight_and_results_in_order() {
    let (addr, st) = serve().await;
    let c = client(&addr, 1).await;
    let mut s = c
        .warp_session_with(config(), options(Duration::from_secs(5)))
        .await
        .unwrap();
    assert_eq!(s.started().session_id, "s1");
    for k in 0..20u64 {
        let r = s
            .frame(pb::WarpFrame {
                frame_index: 100 + k,
                ..Default::default()
            })
            .await
            .unwrap();
        assert_eq!(r.frame_index, 100 + k);
        assert_eq!(r.omega, [(k + 1) as f64]);
    }
    assert_eq!(st.received.load(SeqCst), 20);
    assert_eq!(
        st.max_outstanding.load(SeqCst),
        1,
        "never two frames in flight"
    );
    s.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missed_frame_deadline_is_a_clear_error_and_ends_the_stream() {
    let (addr, st) = serve().await;
    st.slow_frame.store(1, SeqCst);
    let c = client(&addr, 1).await;
    let mut s = c
        .warp_session_with(config(), options(Duration::from_millis(200)))
        .await
        .unwrap();
    let frame = |k| pb::WarpFrame {
        frame_index: k,
        ..Default::default()
    };
    s.frame(frame(0)).await.unwrap();
    let t0 = Instant::now();
    let e = s.frame(frame(1)).await.unwrap_err();
    let waited = t0.elapsed();
    assert!(
        matches!(e, ClientError::FrameDeadline { frame_index: 1, deadline } if deadline == Duration::from_millis(200)),
        "{e}"
    );
    assert!(
        waited >= Duration::from_millis(200) && waited < Duration::from_millis(1500),
        "{waited:?}"
    );
    assert_eq!(e.code(), Some(tonic::Code::DeadlineExceeded));
    assert!(
        e.to_string().contains("frame 1") && e.to_string().contains("200ms"),
        "{e}"
    );
    assert!(!s.is_open());
    let again = s.frame(frame(2)).await.unwrap_err();
    assert!(
        matches!(again, ClientError::SessionClosed(ref why) if why.contains("frame 1 missed its deadline")),
        "{again}"
    );
    // The server sees the stream end while frame 1 is pending.
    let t0 = Instant::now();
    while !st.client_went_away.load(SeqCst) {
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "the server saw the session end"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(st.received.load(SeqCst), 2, "frame 2 was never sent");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unary_calls_retry_on_unavailable_within_the_policy() {
    let (addr, st) = serve().await;
    let c = client(&addr, 4).await;
    st.unavailable_calls.store(2, SeqCst);
    let r = c.warp_clip(pb::WarpClipRequest::default()).await.unwrap();
    assert_eq!(r.frame_rate_hz, 10.0);
    assert_eq!(
        st.clip_calls.load(SeqCst),
        3,
        "two UNAVAILABLE, then success"
    );

    st.unavailable_calls.store(10, SeqCst);
    let t0 = Instant::now();
    let e = c
        .warp_clip(pb::WarpClipRequest::default())
        .await
        .unwrap_err();
    assert!(
        matches!(e, ClientError::RetriesExhausted { attempts: 4, .. }),
        "{e}"
    );
    assert_eq!(e.code(), Some(tonic::Code::Unavailable));
    // Backoff 10 + 20 + 40 ms between the 4 attempts.
    assert!(
        t0.elapsed() >= Duration::from_millis(70),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(st.clip_calls.load(SeqCst), 3 + 4);

    // WarpStep continuing a session is not retried (a repeat would advance ω twice);
    // opening one is.
    st.unavailable_calls.store(1, SeqCst);
    let cont = pb::WarpStepRequest {
        session: Some(pb::warp_step_request::Session::SessionId("x".into())),
        frame: Some(pb::WarpFrame::default()),
        close_session: false,
    };
    let e = c.warp_step(cont.clone()).await.unwrap_err();
    assert_eq!(e.code(), Some(tonic::Code::Unavailable));
    assert_eq!(st.step_calls.load(SeqCst), 1);
    st.unavailable_calls.store(1, SeqCst);
    let open = pb::WarpStepRequest {
        session: Some(pb::warp_step_request::Session::Config(config())),
        ..cont
    };
    c.warp_step(open).await.unwrap();
    assert_eq!(st.step_calls.load(SeqCst), 3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_session_reopens_with_the_config_and_the_implicit_pose() {
    let (addr, st) = serve().await;
    st.kill_session_1_at.store(4, SeqCst);
    let c = client(&addr, 3).await;
    let cfg = config();
    let mut s = c
        .reconnecting_session(cfg.clone(), options(Duration::from_secs(5)))
        .await
        .unwrap();
    let camera = viswarp_client::camera_look_at([1.0, 1.5, 3.0], [0.0, 1.0, 0.0], 50.0, 16, 16);
    let mut omegas = Vec::new();
    for k in 0..6u64 {
        // Frame 0 names the clip time and camera; later frames advance implicitly.
        let f = if k == 0 {
            pb::WarpFrame {
                frame_index: k,
                pose: Some(clip_pose("wave_right", 1.0, true)),
                camera: Some(camera),
                ..Default::default()
            }
        } else {
            pb::WarpFrame {
                frame_index: k,
                dt_s: 0.25,
                ..Default::default()
            }
        };
        let r = s.frame(f).await.unwrap();
        assert_eq!(r.frame_index, k);
        omegas.push(r.omega[0]);
        assert_eq!(s.last_frame_reopened(), k == 3, "frame {k}");
    }
    // ω (the mock's per-session frame count) restarts on the new session.
    assert_eq!(omegas, [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
    assert_eq!(s.reconnects(), 1);
    assert_eq!(s.started().unwrap().session_id, "s2");
    let configs = st.configs.lock().unwrap().clone();
    assert_eq!(configs, [cfg.clone(), cfg]);
    let frames = st.frames.lock().unwrap().clone();
    let (n, resent) = &frames[4];
    assert_eq!(
        (*n, resent.frame_index),
        (2, 3),
        "frame 3 re-sent on session 2"
    );
    match resent.pose.as_ref().and_then(|p| p.source.as_ref()) {
        Some(pb::pose::Source::Clip(t)) => {
            assert_eq!(
                (t.clip.as_str(), t.time_s, t.r#loop),
                ("wave_right", 1.75, true)
            )
        }
        other => panic!("the re-sent frame carries the implicit clip time: {other:?}"),
    }
    assert_eq!(resent.camera.as_ref(), Some(&camera), "and the last camera");
    assert!(frames[5].1.pose.is_none(), "later frames stay implicit");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connecting_to_a_closed_port_fails_after_the_bounded_attempts() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let t0 = Instant::now();
    let e = Client::connect_with(
        &format!("127.0.0.1:{port}"),
        ConnectOptions {
            retry: fast_retry(3),
            ..ConnectOptions::default()
        },
    )
    .await
    .unwrap_err();
    assert!(
        matches!(e, ClientError::RetriesExhausted { attempts: 3, .. }),
        "{e}"
    );
    assert!(t0.elapsed() < Duration::from_secs(3));
    let e = Client::connect("not a uri").await.unwrap_err();
    assert!(matches!(e, ClientError::InvalidAddress { .. }), "{e}");
}
