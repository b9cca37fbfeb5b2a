//! Operations: Prometheus metrics, graceful shutdown on SIGTERM, gRPC-Web with CORS —
//! all through the real binary, with its flags.
use super::{arm_units, estimate_req, maximize, rt, CAM_POS, CAM_TARGET, FOV};
use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::header::{HeaderMap, HeaderValue};
use hyper::{Method, Request, StatusCode};
use prost::Message;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tonic::Code;
use viswarp_client::{camera_look_at, clip_pose, pb, ServingStatus};
use viswarp_e2e::ServerProcess;

/// One HTTP/1.1 exchange on a fresh connection: status, headers, whole body.
async fn http1(
    addr: &str,
    req: Request<Full<Bytes>>,
) -> anyhow::Result<(StatusCode, HeaderMap, Bytes)> {
    let stream = tokio::net::TcpStream::connect(addr).await?;
    let (mut send, conn) =
        hyper::client::conn::http1::handshake(hyper_util::rt::TokioIo::new(stream)).await?;
    let driver = tokio::spawn(conn);
    let resp = tokio::time::timeout(Duration::from_secs(10), send.send_request(req)).await??;
    let (parts, body) = resp.into_parts();
    let body = tokio::time::timeout(Duration::from_secs(10), body.collect())
        .await??
        .to_bytes();
    driver.abort();
    Ok((parts.status, parts.headers, body))
}

pub(super) async fn scrape(addr: &str) -> String {
    let req = Request::get(format!("http://{addr}/metrics"))
        .header("host", addr)
        .body(Full::new(Bytes::new()))
        .unwrap();
    let (status, headers, body) = http1(addr, req).await.expect("GET /metrics");
    assert_eq!(status, StatusCode::OK);
    assert!(
        headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4"),
        "{headers:?}"
    );
    String::from_utf8(body.to_vec()).unwrap()
}

/// A sample's labels and value.
type Sample = (BTreeMap<String, String>, f64);

/// Every sample of a text exposition: `name` → [(labels, value)].
fn parse_exposition(text: &str) -> BTreeMap<String, Vec<Sample>> {
    let mut out: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let (series, value) = line
            .rsplit_once(' ')
            .unwrap_or_else(|| panic!("bad line {line:?}"));
        let value: f64 = value
            .parse()
            .unwrap_or_else(|_| panic!("bad value in {line:?}"));
        let (name, labels) = match series.split_once('{') {
            None => (series.to_string(), BTreeMap::new()),
            Some((name, rest)) => {
                let rest = rest.strip_suffix('}').unwrap();
                let labels = rest
                    .split(',')
                    .filter(|p| !p.is_empty())
                    .map(|p| {
                        let (k, v) = p.split_once('=').unwrap();
                        (k.to_string(), v.trim_matches('"').to_string())
                    })
                    .collect();
                (name.to_string(), labels)
            }
        };
        out.entry(name).or_default().push((labels, value));
    }
    out
}

/// The value of the sample `name` whose labels include all of `want`, if exactly one does.
pub(super) fn sample(text: &str, name: &str, want: &[(&str, &str)]) -> Option<f64> {
    let all = parse_exposition(text);
    let matching: Vec<f64> = all
        .get(name)?
        .iter()
        .filter(|(labels, _)| {
            want.iter()
                .all(|(k, v)| labels.get(*k).map(String::as_str) == Some(*v))
        })
        .map(|(_, v)| *v)
        .collect();
    assert!(
        matching.len() <= 1,
        "{name} {want:?} matches {} samples",
        matching.len()
    );
    matching.first().copied()
}

fn rpc(
    kind: &'static str,
    service: &'static str,
    method: &'static str,
) -> [(&'static str, &'static str); 3] {
    [
        ("grpc_type", kind),
        ("grpc_service", service),
        ("grpc_method", method),
    ]
}

fn handled(text: &str, labels: [(&str, &str); 3], code: &str) -> f64 {
    let mut want = labels.to_vec();
    want.push(("grpc_code", code));
    sample(text, "grpc_server_handled_total", &want).unwrap_or(0.0)
}

fn frame(k: u64) -> pb::WarpFrame {
    pb::WarpFrame {
        frame_index: k,
        pose: Some(clip_pose("wave_right", 0.5, true)),
        camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, 48, 48)),
        ..Default::default()
    }
}

fn session_config() -> pb::WarpConfig {
    pb::WarpConfig {
        scene_id: "open_room".into(),
        units: arm_units("right"),
        targets: vec![maximize(&["hand_r"])],
        ..Default::default()
    }
}

/// A raw WarpSession stream: the sender of requests (config already sent) and the replies.
async fn raw_session(
    client: &viswarp_client::Client,
) -> (
    tokio::sync::mpsc::Sender<pb::WarpSessionRequest>,
    tonic::Streaming<pb::WarpSessionResponse>,
) {
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(pb::WarpSessionRequest {
        msg: Some(pb::warp_session_request::Msg::Config(session_config())),
    })
    .await
    .unwrap();
    let mut stream = client
        .warp()
        .warp_session(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let first = tokio::time::timeout(Duration::from_secs(10), stream.message())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert!(matches!(
        first.msg,
        Some(pb::warp_session_response::Msg::Started(_))
    ));
    (tx, stream)
}

async fn raw_frame(
    tx: &tokio::sync::mpsc::Sender<pb::WarpSessionRequest>,
    stream: &mut tonic::Streaming<pb::WarpSessionResponse>,
    k: u64,
) -> pb::WarpFrameResult {
    tx.send(pb::WarpSessionRequest {
        msg: Some(pb::warp_session_request::Msg::Frame(frame(k))),
    })
    .await
    .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(10), stream.message())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    match reply.msg {
        Some(pb::warp_session_response::Msg::Result(r)) => r,
        other => panic!("expected a frame result, got {other:?}"),
    }
}

#[test]
fn metrics_count_rpcs_by_code_and_control_stages() {
    let server = ServerProcess::start_with(&["--metrics-listen", "127.0.0.1:0"]).unwrap();
    let maddr = server
        .metrics_addr
        .clone()
        .expect("metrics on ADDR printed");
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let estimate = rpc("unary", "viswarp.v1.PerceptionService", "EstimateFeatures");
        let session = rpc("bidi_stream", "viswarp.v1.WarpService", "WarpSession");
        let health = rpc("unary", "grpc.health.v1.Health", "Check");

        let before = scrape(&maddr).await;
        // Pre-initialised, as go-grpc-prometheus does: present with 0.
        assert_eq!(
            sample(&before, "grpc_server_started_total", &estimate),
            Some(0.0)
        );
        assert_eq!(sample(&before, "viswarp_evaluations_total", &[]), Some(0.0));
        assert_eq!(sample(&before, "viswarp_active_sessions", &[]), Some(0.0));

        assert_eq!(client.health("").await.unwrap(), ServingStatus::Serving);
        let ok = client
            .estimate_features(estimate_req(
                "open_room",
                &["head"],
                &[pb::FeatureKind::Coverage],
            ))
            .await
            .unwrap();
        assert!(ok.values[0].value > 0.0);
        let bad = client
            .estimate_features(estimate_req("", &["head"], &[pb::FeatureKind::Coverage]))
            .await
            .unwrap_err();
        assert_eq!(bad.code(), Some(Code::InvalidArgument), "{bad}");

        // A short session: 3 frames, then half-close and read to the end (status OK).
        let (tx, mut stream) = raw_session(&client).await;
        let mut results = Vec::new();
        for k in 0..3 {
            results.push(raw_frame(&tx, &mut stream, k).await);
        }
        let during = scrape(&maddr).await;
        assert_eq!(sample(&during, "viswarp_active_sessions", &[]), Some(1.0));
        assert_eq!(
            sample(&during, "grpc_server_started_total", &session),
            Some(1.0)
        );
        assert_eq!(
            handled(&during, session, "OK"),
            0.0,
            "a stream is counted when it ends, not when it starts"
        );
        drop(tx);
        let end = tokio::time::timeout(Duration::from_secs(10), stream.message())
            .await
            .unwrap();
        assert!(matches!(end, Ok(None)), "{end:?}");

        let after = scrape(&maddr).await;
        println!(
            "{}",
            after
                .lines()
                .filter(|l| !l.starts_with('#')
                    && (l.contains("EstimateFeatures")
                        || l.contains("WarpSession")
                        || l.starts_with("viswarp_")))
                .collect::<Vec<_>>()
                .join("\n")
        );
        assert_eq!(
            sample(&after, "grpc_server_started_total", &estimate),
            Some(2.0)
        );
        assert_eq!(handled(&after, estimate, "OK"), 1.0);
        assert_eq!(handled(&after, estimate, "InvalidArgument"), 1.0);
        assert_eq!(
            sample(&after, "grpc_server_handling_seconds_count", &estimate),
            Some(2.0)
        );
        assert_eq!(handled(&after, session, "OK"), 1.0);
        assert_eq!(
            sample(&after, "grpc_server_handling_seconds_count", &session),
            Some(1.0)
        );
        assert_eq!(handled(&after, health, "OK"), 1.0);
        // The handling time of the session covers its three frames.
        let frames_s: f64 = results
            .iter()
            .map(|r| r.timings.as_ref().unwrap().total_ms)
            .sum::<f64>()
            / 1e3;
        let session_s = sample(&after, "grpc_server_handling_seconds_sum", &session).unwrap();
        assert!(
            session_s >= frames_s,
            "stream {session_s} s ≥ its frames {frames_s} s"
        );

        // Stage histograms: one observation per frame and stage; sums are the frames' own timings.
        for stage in ["pose", "skin", "bvh", "trace", "features", "solve", "total"] {
            let n = sample(
                &after,
                "viswarp_control_step_seconds_count",
                &[("stage", stage)],
            );
            assert_eq!(n, Some(3.0), "stage {stage}");
            let inf = sample(
                &after,
                "viswarp_control_step_seconds_bucket",
                &[("stage", stage), ("le", "+Inf")],
            );
            assert_eq!(inf, Some(3.0), "stage {stage}");
        }
        let total_sum = sample(
            &after,
            "viswarp_control_step_seconds_sum",
            &[("stage", "total")],
        )
        .unwrap();
        assert!(
            (total_sum - frames_s).abs() <= 1e-6 * frames_s.max(1.0),
            "{total_sum} vs {frames_s}"
        );
        let trace_sum = sample(
            &after,
            "viswarp_control_step_seconds_sum",
            &[("stage", "trace")],
        )
        .unwrap();
        let trace_ms: f64 = results
            .iter()
            .map(|r| r.timings.as_ref().unwrap().trace_ms)
            .sum();
        assert!(
            (trace_sum - trace_ms / 1e3).abs() <= 1e-6,
            "{trace_sum} vs {trace_ms} ms"
        );

        // Evaluations: one for the good EstimateFeatures (the bad one never traced) and
        // each frame's own count (the default controller: the unwarped pose, 2·5 probes
        // + 1 for 5 units, at most 3 line-search candidates).
        let frame_evals: u64 = results
            .iter()
            .map(|r| r.timings.as_ref().unwrap().evaluations as u64)
            .sum();
        assert!((3 * 12..=3 * 15).contains(&frame_evals), "{frame_evals}");
        assert_eq!(
            sample(&after, "viswarp_evaluations_total", &[]),
            Some(1.0 + frame_evals as f64)
        );
        assert_eq!(sample(&after, "viswarp_active_sessions", &[]), Some(0.0));

        // A stream the client drops mid-session is counted as Canceled, and its session freed.
        let (tx, mut stream) = raw_session(&client).await;
        raw_frame(&tx, &mut stream, 0).await;
        drop(stream);
        drop(tx);
        let t0 = Instant::now();
        loop {
            let m = scrape(&maddr).await;
            if handled(&m, session, "Canceled") == 1.0
                && sample(&m, "viswarp_active_sessions", &[]) == Some(0.0)
            {
                assert_eq!(handled(&m, session, "OK"), 1.0);
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "dropped stream not counted as Canceled"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }

        // The endpoint serves only /metrics.
        let (status, _, _) = http1(
            &maddr,
            Request::get(format!("http://{maddr}/nope"))
                .header("host", &maddr)
                .body(Full::new(Bytes::new()))
                .unwrap(),
        )
        .await
        .unwrap();
        assert_eq!(status, StatusCode::NOT_FOUND);

        // Without --grpc-web the gRPC port speaks HTTP/2 only: an HTTP/1.1 call gets no 200.
        let h1 = http1(
            &server.addr,
            grpc_web_post(&server.addr, "/viswarp.v1.SceneService/ListBuiltins", &[]),
        )
        .await;
        assert!(!matches!(h1, Ok((StatusCode::OK, _, _))), "{h1:?}");
    });
}

#[test]
fn sigterm_drains_open_streams_then_ends_them_with_unavailable() {
    const GRACE: Duration = Duration::from_millis(1500);
    let mut server = ServerProcess::start_with(&["--shutdown-grace-ms", "1500"]).unwrap();
    let runtime = rt();
    let client = runtime.block_on(server.client()).unwrap();
    // Two open sessions: `busy` keeps sending frames through the drain, `idle` waits.
    let (busy_tx, mut busy) = runtime.block_on(raw_session(&client));
    let (idle_tx, mut idle) = runtime.block_on(raw_session(&client));
    runtime.block_on(async {
        raw_frame(&busy_tx, &mut busy, 0).await;
        raw_frame(&idle_tx, &mut idle, 0).await;
    });
    let mut watch = runtime.block_on(async {
        let mut w = client
            .health_client()
            .watch(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap()
            .into_inner();
        let first = w.message().await.unwrap().unwrap();
        assert_eq!(first.status, ServingStatus::Serving as i32);
        w
    });

    let t0 = Instant::now();
    server.terminate().unwrap();
    let (after_sigterm, busy_err, idle_err, watch_seen) = runtime.block_on(async {
        // Health flips first.
        let next = tokio::time::timeout(Duration::from_secs(1), watch.message())
            .await
            .expect("health watch update within 1 s of SIGTERM")
            .unwrap()
            .unwrap();
        assert_eq!(next.status, ServingStatus::NotServing as i32);
        let watch_seen = t0.elapsed();

        let idle_end = tokio::spawn(async move {
            let r = tokio::time::timeout(GRACE + Duration::from_secs(3), idle.message()).await;
            drop(idle_tx);
            r
        });
        // The busy stream keeps being served during the grace period, until it is cut off.
        let mut k = 1;
        let busy_err = loop {
            busy_tx
                .send(pb::WarpSessionRequest {
                    msg: Some(pb::warp_session_request::Msg::Frame(frame(k))),
                })
                .await
                .expect("the request stream stays open");
            match tokio::time::timeout(GRACE + Duration::from_secs(3), busy.message()).await {
                Err(_) => panic!("busy stream hung after SIGTERM"),
                Ok(Ok(Some(_))) => k += 1,
                Ok(Ok(None)) => panic!("busy stream ended without a status"),
                Ok(Err(status)) => break status,
            }
        };
        let idle_err = match idle_end.await.unwrap() {
            Err(_) => panic!("idle stream hung after SIGTERM"),
            Ok(r) => r.expect_err("the idle stream ends with an error"),
        };
        (k - 1, busy_err, idle_err, watch_seen)
    });
    let exited = server.wait_exit(GRACE + Duration::from_secs(1));
    let took = t0.elapsed();
    println!(
        "SIGTERM: NOT_SERVING seen after {watch_seen:?}; {after_sigterm} frames served during the drain; \
         busy: {:?} {:?}; idle: {:?}; exit {exited:?} after {took:?}",
        busy_err.code(),
        busy_err.message(),
        idle_err.code()
    );
    let status = exited.expect("the process exits within grace + 1 s");
    assert!(status.success(), "{status:?}");
    assert!(
        took >= GRACE,
        "open streams were allowed the whole grace period: {took:?}"
    );
    assert!(
        after_sigterm >= 1,
        "the open stream was served during the drain"
    );
    assert_eq!(busy_err.code(), Code::Unavailable, "{busy_err:?}");
    assert_eq!(idle_err.code(), Code::Unavailable, "{idle_err:?}");
    // Nothing new is accepted any more.
    let late = runtime.block_on(async {
        tokio::time::timeout(Duration::from_secs(5), client.list_builtins()).await
    });
    assert!(matches!(late, Ok(Err(_))), "{late:?}");
}

/// An HTTP/1.1 gRPC-Web POST of one length-prefixed message.
fn grpc_web_post(addr: &str, path: &str, message: &[u8]) -> Request<Full<Bytes>> {
    let mut body = Vec::with_capacity(5 + message.len());
    body.push(0u8);
    body.extend_from_slice(&(message.len() as u32).to_be_bytes());
    body.extend_from_slice(message);
    Request::post(format!("http://{addr}{path}"))
        .header("host", addr)
        .header("content-type", "application/grpc-web+proto")
        .header("accept", "application/grpc-web+proto")
        .header("x-grpc-web", "1")
        .header("origin", "http://game.example")
        .body(Full::new(Bytes::from(body)))
        .unwrap()
}

/// The messages and trailers of a gRPC-Web response body (headers may hold a
/// trailers-only status instead).
fn grpc_web_frames(body: &[u8]) -> (Vec<Vec<u8>>, BTreeMap<String, String>) {
    let (mut messages, mut trailers) = (Vec::new(), BTreeMap::new());
    let mut rest = body;
    while !rest.is_empty() {
        assert!(rest.len() >= 5, "truncated frame header");
        let flag = rest[0];
        let len = u32::from_be_bytes(rest[1..5].try_into().unwrap()) as usize;
        let payload = &rest[5..5 + len];
        if flag & 0x80 != 0 {
            for line in std::str::from_utf8(payload)
                .unwrap()
                .split("\r\n")
                .filter(|l| !l.is_empty())
            {
                let (k, v) = line.split_once(':').unwrap();
                trailers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
            }
        } else {
            assert_eq!(flag, 0, "uncompressed message");
            messages.push(payload.to_vec());
        }
        rest = &rest[5 + len..];
    }
    (messages, trailers)
}

fn header<'a>(h: &'a HeaderMap, name: &str) -> &'a str {
    h.get(name)
        .map(HeaderValue::to_str)
        .and_then(Result::ok)
        .unwrap_or("")
}

#[test]
fn grpc_web_over_http1_with_cors() {
    let server =
        ServerProcess::start_with(&["--grpc-web", "--cors-origin", "http://game.example"]).unwrap();
    let addr = server.addr.clone();
    rt().block_on(async {
        let (status, headers, body) = http1(
            &addr,
            grpc_web_post(
                &addr,
                "/viswarp.v1.SceneService/ListBuiltins",
                &pb::ListBuiltinsRequest {}.encode_to_vec(),
            ),
        )
        .await
        .unwrap();
        assert_eq!(status, StatusCode::OK);
        assert!(
            header(&headers, "content-type").starts_with("application/grpc-web"),
            "{headers:?}"
        );
        assert_eq!(
            header(&headers, "access-control-allow-origin"),
            "http://game.example"
        );
        let expose = header(&headers, "access-control-expose-headers");
        assert!(
            expose.contains("grpc-status") && expose.contains("grpc-message"),
            "{expose}"
        );
        let (messages, trailers) = grpc_web_frames(&body);
        assert_eq!(messages.len(), 1);
        assert_eq!(
            trailers.get("grpc-status").map(String::as_str),
            Some("0"),
            "{trailers:?}"
        );
        let reply = pb::ListBuiltinsResponse::decode(messages[0].as_slice()).unwrap();
        assert_eq!(super::builtin_scene_ids(&reply), super::BUILTIN_SCENES);

        // Health over gRPC-Web, as a WebGL client's readiness probe.
        let (status, _, body) = http1(
            &addr,
            grpc_web_post(
                &addr,
                "/grpc.health.v1.Health/Check",
                &tonic_health::pb::HealthCheckRequest {
                    service: "viswarp.v1.WarpService".into(),
                }
                .encode_to_vec(),
            ),
        )
        .await
        .unwrap();
        assert_eq!(status, StatusCode::OK);
        let (messages, trailers) = grpc_web_frames(&body);
        assert_eq!(trailers.get("grpc-status").map(String::as_str), Some("0"));
        let health = tonic_health::pb::HealthCheckResponse::decode(messages[0].as_slice()).unwrap();
        assert_eq!(health.status, ServingStatus::Serving as i32);

        // An error arrives as a status (trailers-only: in the headers), not as a message.
        let (status, headers, body) = http1(
            &addr,
            grpc_web_post(
                &addr,
                "/viswarp.v1.SceneService/GetScene",
                &pb::GetSceneRequest {
                    scene_id: "nope".into(),
                }
                .encode_to_vec(),
            ),
        )
        .await
        .unwrap();
        assert_eq!(status, StatusCode::OK);
        let (messages, trailers) = grpc_web_frames(&body);
        assert!(messages.is_empty());
        let code = trailers
            .get("grpc-status")
            .map(String::as_str)
            .unwrap_or(header(&headers, "grpc-status"));
        assert_eq!(
            code,
            (Code::NotFound as i32).to_string(),
            "{headers:?} {trailers:?}"
        );

        // CORS preflight.
        let preflight = Request::builder()
            .method(Method::OPTIONS)
            .uri(format!("http://{addr}/viswarp.v1.WarpService/WarpStep"))
            .header("host", &addr)
            .header("origin", "http://game.example")
            .header("access-control-request-method", "POST")
            .header(
                "access-control-request-headers",
                "content-type,x-grpc-web,x-user-agent",
            )
            .body(Full::new(Bytes::new()))
            .unwrap();
        let (status, headers, _) = http1(&addr, preflight).await.unwrap();
        println!("preflight {status}: {headers:?}");
        assert_eq!(status, StatusCode::OK);
        assert_eq!(
            header(&headers, "access-control-allow-origin"),
            "http://game.example"
        );
        assert!(header(&headers, "access-control-allow-methods").contains("POST"));
        let allow = header(&headers, "access-control-allow-headers");
        for h in ["content-type", "x-grpc-web", "x-user-agent"] {
            assert!(allow.contains(h), "{h} in {allow}");
        }
        assert_eq!(header(&headers, "access-control-max-age"), "86400");

        // Any other origin is not allowed: a page there cannot call the server.
        let foreign = Request::builder()
            .method(Method::OPTIONS)
            .uri(format!("http://{addr}/viswarp.v1.SceneService/DeleteScene"))
            .header("host", &addr)
            .header("origin", "http://evil.example")
            .header("access-control-request-method", "POST")
            .header("access-control-request-headers", "content-type,x-grpc-web")
            .body(Full::new(Bytes::new()))
            .unwrap();
        let (_, headers, _) = http1(&addr, foreign).await.unwrap();
        assert_eq!(
            header(&headers, "access-control-allow-origin"),
            "",
            "no CORS grant for an origin not listed: {headers:?}"
        );

        // Native gRPC over HTTP/2 is unaffected.
        let client = server.client().await.unwrap();
        assert_eq!(client.list_builtins().await.unwrap().scenes.len(), 6);
    });
}

#[test]
fn a_deadline_stops_the_server_work_it_started() {
    let server = ServerProcess::start_with(&["--metrics-listen", "127.0.0.1:0"]).unwrap();
    let metrics = server.metrics_addr.clone().unwrap();
    rt().block_on(async {
        let cancelled = |text: &str| sample(text, "viswarp_cancelled_total", &[]).unwrap_or(0.0);
        let before = cancelled(&scrape(&metrics).await);
        let client = server
            .client()
            .await
            .unwrap()
            .with_request_timeout(Duration::from_millis(300));
        // 481 frames at 256² (2 s at 240 Hz): seconds of work against a 300 ms deadline.
        let request = pb::WarpClipRequest {
            config: Some(session_config()),
            clip: "wave_right".into(),
            frame_rate_hz: 240.0,
            camera_source: Some(pb::warp_clip_request::CameraSource::FixedCamera(
                camera_look_at(CAM_POS, CAM_TARGET, FOV, 256, 256),
            )),
            ..Default::default()
        };
        let t0 = Instant::now();
        let err = client.warp_clip(request).await.unwrap_err();
        println!(
            "WarpClip under a 300 ms deadline: {err} after {:?}",
            t0.elapsed()
        );
        // The server stops the clip and counts it (between frames, well before it would
        // have finished); the count is the engine's own, not a wall-clock guess.
        let mut after = before;
        for _ in 0..100 {
            after = cancelled(&scrape(&metrics).await);
            if after > before {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert!(after > before, "viswarp_cancelled_total {before} → {after}");
        // And it serves on.
        let fresh = server.client().await.unwrap();
        fresh
            .estimate_features(estimate_req(
                "open_room",
                &["head"],
                &[pb::FeatureKind::Coverage],
            ))
            .await
            .unwrap();
    });
}
