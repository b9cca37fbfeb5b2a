//! `viswarp load`: N concurrent WarpSessions at F frames per second for D seconds,
//! bounded by frame count and time; reports throughput, latency percentiles
//! (HdrHistogram) and errors by status code, optionally as JSON.
//!
//! Each session keeps exactly one frame in flight (the library's backpressure): a
//! frame is sent on its tick, and a tick that comes while the previous frame is
//! still out is skipped (counted as `skipped_ticks`), so the offered rate never
//! exceeds F and a slow server shows as a lower achieved rate, not as a queue.
//! Latency is the round trip of each frame (send to result).
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use hdrhistogram::Histogram;
use serde_json::json;
use viswarp_client::{clip_pose, pb, Client, SessionOptions};

use super::common::{parse_seconds, scene_with_clip, CameraArgs, ControlArgs};
use super::output::{bar, print_table};

pub const EXAMPLES: &str = "\
Examples:
  # 16 sessions at 30 Hz for 20 s on the pillar scene, 64² rasters, right arm.
  viswarp load --sessions 16 --rate 30 --duration 20 --scene pillar --raster 64

  # Against another server, all 22 units, results as JSON.
  viswarp --addr http://127.0.0.1:7000 load --units all --json load.json

  # Two targets and a tight per-frame deadline (frames over 50 ms count as errors).
  viswarp load --maximize coverage:hand_r --target coverage:head=+0@4 --frame-deadline 0.05

Defaults: clip = the scene's first clip, units = right_arm, target = maximize
coverage:hand_r,head, camera = the scene's default camera. Sessions start spread over
one frame period and play the clip from different phases.";

#[derive(Args)]
#[command(after_long_help = EXAMPLES)]
pub struct LoadArgs {
    /// Concurrent sessions, 1..=64 (the server's session limit).
    #[arg(long, default_value_t = 16)]
    pub sessions: u32,
    /// Frames per second per session.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Seconds to run.
    #[arg(long, default_value_t = 20.0, value_parser = parse_seconds)]
    pub duration: f64,
    /// Scene id.
    #[arg(long, default_value = "pillar")]
    pub scene: String,
    /// Clip (default: the scene's first clip).
    #[arg(long)]
    pub clip: Option<String>,
    #[command(flatten)]
    pub control: ControlArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Per-frame deadline, seconds (a frame over it counts as DEADLINE_EXCEEDED and
    /// its session is re-opened).
    #[arg(long, default_value_t = 10.0, value_parser = parse_seconds)]
    pub frame_deadline: f64,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// What one session measured.
struct SessionStats {
    latency_us: Histogram<u64>,
    open_us: Histogram<u64>,
    server_ms: f64,
    evaluations: u64,
    ok: u64,
    sent: u64,
    skipped: u64,
    opens: u64,
    errors: BTreeMap<String, u64>,
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 3_600_000_000, 3).expect("valid histogram bounds")
}

#[allow(clippy::too_many_arguments)]
async fn run_session(
    client: Client,
    config: pb::WarpConfig,
    clip: String,
    clip_len: f32,
    camera: pb::Camera,
    index: u32,
    sessions: u32,
    rate: f64,
    start: tokio::time::Instant,
    end: tokio::time::Instant,
    max_frames: u64,
    frame_deadline: Duration,
    progress: indicatif::ProgressBar,
) -> SessionStats {
    let period = Duration::from_secs_f64(1.0 / rate);
    let mut st = SessionStats {
        latency_us: histogram(),
        open_us: histogram(),
        server_ms: 0.0,
        evaluations: 0,
        ok: 0,
        sent: 0,
        skipped: 0,
        opens: 0,
        errors: BTreeMap::new(),
    };
    let options = SessionOptions {
        open_deadline: client.request_timeout(),
        frame_deadline,
    };
    let phase = clip_len * index as f32 / sessions as f32;
    // Spread the sessions' ticks over one period.
    let first = start + period.mul_f64(index as f64 / sessions as f64);
    let mut ticks = tokio::time::interval_at(first, period);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut session = None;
    let mut last_tick: Option<tokio::time::Instant> = None;
    while st.sent < max_frames {
        let tick = ticks.tick().await;
        if tick >= end {
            break;
        }
        if let Some(prev) = last_tick {
            let missed = (tick - prev).as_secs_f64() / period.as_secs_f64() - 1.0;
            st.skipped += missed.round().max(0.0) as u64;
        }
        last_tick = Some(tick);
        if session.is_none() {
            let t0 = Instant::now();
            st.opens += 1;
            match client
                .warp_session_with(config.clone(), options.clone())
                .await
            {
                Ok(s) => {
                    let _ = st.open_us.record(t0.elapsed().as_micros().max(1) as u64);
                    session = Some(s);
                }
                Err(e) => {
                    *st.errors.entry(format!("open: {}", e.label())).or_default() += 1;
                    continue;
                }
            }
        }
        let s = session.as_mut().expect("opened above");
        let k = st.sent;
        let t = phase + (k as f64 / rate) as f32;
        let frame = pb::WarpFrame {
            frame_index: k,
            pose: Some(clip_pose(&clip, t, true)),
            camera: Some(camera),
            dt_s: period.as_secs_f32(),
            ..Default::default()
        };
        st.sent += 1;
        let t0 = Instant::now();
        match s.frame(frame).await {
            Ok(r) => {
                let _ = st.latency_us.record(t0.elapsed().as_micros().max(1) as u64);
                st.ok += 1;
                if let Some(t) = r.timings {
                    st.server_ms += t.total_ms;
                    st.evaluations += t.evaluations as u64;
                }
            }
            Err(e) => {
                *st.errors.entry(e.label()).or_default() += 1;
                session = None;
            }
        }
        progress.inc(1);
    }
    if let Some(s) = session {
        if let Err(e) = s.close().await {
            *st.errors
                .entry(format!("close: {}", e.label()))
                .or_default() += 1;
        }
    }
    st
}

fn ms(us: u64) -> f64 {
    us as f64 / 1e3
}

pub async fn run(client: &Client, a: LoadArgs) -> Result<()> {
    if !(1..=64).contains(&a.sessions) {
        bail!("--sessions must lie in 1..=64 (the server's open-session limit)");
    }
    if !(a.rate.is_finite() && a.rate > 0.0 && a.rate <= 1000.0) {
        bail!("--rate must lie in (0, 1000] Hz");
    }
    let info = scene_with_clip(client, &a.scene, a.clip.as_deref()).await?;
    let clip = match &a.clip {
        Some(c) => info.clips.iter().find(|k| &k.name == c),
        None => info.clips.first(),
    }
    .with_context(|| format!("scene {:?} has no clips", a.scene))?
    .clone();
    let camera = a.camera.resolve(&info)?.at(0.0);
    let config = a.control.config(&a.scene, Some("coverage:hand_r,head"))?;
    let max_frames = (a.rate * a.duration).ceil() as u64;
    let deadline = Duration::from_secs_f64(a.frame_deadline);
    let units = if config.units.is_empty() {
        22
    } else {
        config.units.len()
    };
    println!(
        "load: {} sessions × {} Hz × {} s on {} (clip {}, {} units, {} target(s), raster {}×{}, frame deadline {:?})",
        a.sessions, a.rate, a.duration, a.scene, clip.name, units, config.targets.len(),
        camera.width_px, camera.height_px, deadline
    );
    let progress = bar(max_frames * a.sessions as u64, "frames");
    let start = tokio::time::Instant::now() + Duration::from_millis(50);
    let end = start + Duration::from_secs_f64(a.duration);
    let wall0 = Instant::now();
    let cpu0 = process_cpu_s();
    let mut tasks = Vec::new();
    for i in 0..a.sessions {
        tasks.push(tokio::spawn(run_session(
            client.clone(),
            config.clone(),
            clip.name.clone(),
            clip.duration_s,
            camera,
            i,
            a.sessions,
            a.rate,
            start,
            end,
            max_frames,
            deadline,
            progress.clone(),
        )));
    }
    // Every session stops by `end` plus one frame (bounded by the deadline) and a
    // close; this is the hard stop in case something hangs anyway.
    let hard_stop = Duration::from_secs_f64(a.duration) + deadline * 2 + client.request_timeout();
    let mut all = Vec::new();
    let joined = tokio::time::timeout(hard_stop, async {
        for t in tasks {
            all.push(t.await);
        }
    })
    .await;
    progress.finish_and_clear();
    if joined.is_err() {
        bail!("sessions did not stop within {hard_stop:?}");
    }
    let wall = wall0
        .elapsed()
        .as_secs_f64()
        .min(a.duration + 0.05)
        .max(1e-9);
    let mut lat = histogram();
    let mut open = histogram();
    let (mut ok, mut sent, mut skipped, mut opens, mut server_ms, mut evals) = (0, 0, 0, 0, 0.0, 0);
    let mut errors: BTreeMap<String, u64> = BTreeMap::new();
    for r in all {
        let s = r.context("a session task panicked")?;
        lat.add(&s.latency_us).expect("same bounds");
        open.add(&s.open_us).expect("same bounds");
        ok += s.ok;
        sent += s.sent;
        skipped += s.skipped;
        opens += s.opens;
        server_ms += s.server_ms;
        evals += s.evaluations;
        for (k, v) in s.errors {
            *errors.entry(k).or_default() += v;
        }
    }
    let throughput = ok as f64 / wall;
    // What the generator itself took from the machine the server shares.
    let cpu = process_cpu_s().zip(cpu0).map(|(b, a)| b - a);
    let offered = a.rate * a.sessions as f64;
    let q = |h: &Histogram<u64>, p: f64| {
        if h.is_empty() {
            0.0
        } else {
            ms(h.value_at_quantile(p))
        }
    };
    let rows = vec![
        vec!["frames ok / sent".into(), format!("{ok} / {sent}")],
        vec![
            "throughput".into(),
            format!(
                "{throughput:.1} frames/s ({:.1}% of the offered {offered:.0})",
                100.0 * throughput / offered
            ),
        ],
        vec![
            "per session".into(),
            format!(
                "{:.2} frames/s (target {})",
                throughput / a.sessions as f64,
                a.rate
            ),
        ],
        vec!["skipped ticks".into(), skipped.to_string()],
        vec![
            "latency p50 / p90 / p99 / max".into(),
            format!(
                "{:.1} / {:.1} / {:.1} / {:.1} ms",
                q(&lat, 0.5),
                q(&lat, 0.9),
                q(&lat, 0.99),
                if lat.is_empty() { 0.0 } else { ms(lat.max()) }
            ),
        ],
        vec![
            "latency mean".into(),
            format!(
                "{:.1} ms",
                if lat.is_empty() {
                    0.0
                } else {
                    lat.mean() / 1e3
                }
            ),
        ],
        vec![
            "server time per frame (mean)".into(),
            format!(
                "{:.1} ms, {:.1} evaluations",
                server_ms / ok.max(1) as f64,
                evals as f64 / ok.max(1) as f64
            ),
        ],
        vec![
            "load generator CPU".into(),
            match cpu {
                Some(c) => format!(
                    "{:.2} core-s over {wall:.1} s ({:.0}% of one core, {:.2} ms per frame)",
                    c,
                    100.0 * c / wall,
                    1e3 * c / sent.max(1) as f64
                ),
                None => "n/a".into(),
            },
        ],
        vec![
            "session opens (p50 / max)".into(),
            format!(
                "{opens} ({:.1} / {:.1} ms)",
                q(&open, 0.5),
                if open.is_empty() { 0.0 } else { ms(open.max()) }
            ),
        ],
        vec![
            "errors".into(),
            if errors.is_empty() {
                "none".into()
            } else {
                errors
                    .iter()
                    .map(|(k, v)| format!("{k}: {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        ],
    ];
    print_table(&["measure", "value"], &rows);
    if let Some(path) = &a.json {
        let out = json!({
            "scene": a.scene, "clip": clip.name, "sessions": a.sessions, "rate_hz": a.rate,
            "duration_s": a.duration, "raster": [camera.width_px, camera.height_px],
            "units": units, "targets": config.targets.len(),
            "frame_deadline_s": a.frame_deadline,
            "frames_ok": ok, "frames_sent": sent, "skipped_ticks": skipped,
            "wall_s": wall, "throughput_fps": throughput, "offered_fps": offered,
            "latency_ms": {
                "p50": q(&lat, 0.5), "p90": q(&lat, 0.9), "p99": q(&lat, 0.99),
                "max": if lat.is_empty() { 0.0 } else { ms(lat.max()) },
                "mean": if lat.is_empty() { 0.0 } else { lat.mean() / 1e3 },
                "min": if lat.is_empty() { 0.0 } else { ms(lat.min()) },
            },
            "server_ms_per_frame": server_ms / ok.max(1) as f64,
            "evaluations_per_frame": evals as f64 / ok.max(1) as f64,
            "session_opens": opens,
            "generator_cpu_s": cpu,
            "open_latency_ms": {"p50": q(&open, 0.5), "max": if open.is_empty() { 0.0 } else { ms(open.max()) }},
            "errors": errors,
        });
        std::fs::write(path, serde_json::to_string_pretty(&out)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// User + system CPU seconds this process has used (`None` where getrusage fails).
#[cfg(not(unix))]
fn process_cpu_s() -> Option<f64> {
    None
}

/// User + system CPU seconds this process has used (`None` where getrusage fails).
#[cfg(unix)]
fn process_cpu_s() -> Option<f64> {
    let mut u = std::mem::MaybeUninit::<libc::rusage>::uninit();
    // SAFETY: getrusage writes a whole rusage on success.
    let r = unsafe { libc::getrusage(libc::RUSAGE_SELF, u.as_mut_ptr()) };
    if r != 0 {
        return None;
    }
    // SAFETY: initialised by the successful call above.
    let u = unsafe { u.assume_init() };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Some(s(u.ru_utime) + s(u.ru_stime))
}
