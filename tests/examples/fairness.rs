//! Fairness between tenants, measured through the real binary: a cheap request of one
//! tenant (bob: EstimateFeatures at 64², 30 per second) while another tenant (alice)
//! runs the most expensive requests its quota allows — EstimateFeatures at the largest
//! raster (1024², lighting and shadow rays on) on every evaluation slot it may hold,
//! plus cheap requests back to back to contest the fast lane too.
//!
//! ```text
//! cargo build --release -p viswarp-server
//! cargo run --release -p viswarp-e2e --example fairness -- [SECONDS]
//! ```
//! Prints bob's latency percentiles alone and under alice's load, and what alice got
//! done meanwhile. Uses `target/release/viswarp-server` (or `VISWARP_SERVER_BIN`).
use std::time::{Duration, Instant};
use viswarp_client::{camera_look_at, clip_pose, feature, pb, Client};
use viswarp_e2e::ServerProcess;

const ALICE: &str = "alice-fairness-token-0123";
const BOB: &str = "bob-fairness-token-4567";

fn estimate(side: u32) -> pb::EstimateFeaturesRequest {
    pb::EstimateFeaturesRequest {
        scene_id: "open_room".into(),
        pose: Some(clip_pose("wave_right", 0.5, true)),
        camera: Some(camera_look_at(
            [0.0, 1.5, 3.2],
            [0.0, 1.1, 0.0],
            50.0,
            side,
            side,
        )),
        features: vec![
            feature(pb::FeatureKind::Coverage, &["head"]),
            feature(pb::FeatureKind::Coverage, &["hand_r"]),
        ],
        ..Default::default()
    }
}

/// Bob's paced cheap requests for `seconds`: latencies in µs, and errors.
async fn bob(client: Client, seconds: f64) -> (Vec<u64>, u64) {
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / 30.0));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut lat, mut errors) = (Vec::new(), 0);
    while Instant::now() < end {
        tick.tick().await;
        let t0 = Instant::now();
        match client.estimate_features(estimate(64)).await {
            Ok(_) => lat.push(t0.elapsed().as_micros() as u64),
            Err(_) => errors += 1,
        }
    }
    (lat, errors)
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[k] as f64 / 1e3
}

fn row(label: &str, mut lat: Vec<u64>, errors: u64) {
    lat.sort_unstable();
    println!(
        "| {label} | {} | {errors} | {:.1} | {:.1} | {:.1} | {:.1} |",
        lat.len(),
        percentile(&lat, 0.5),
        percentile(&lat, 0.9),
        percentile(&lat, 0.99),
        lat.last().map_or(f64::NAN, |&m| m as f64 / 1e3),
    );
}

fn main() -> anyhow::Result<()> {
    let seconds: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(15.0);
    let dir = std::env::temp_dir().join(format!("viswarp-fairness-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let tokens = dir.join("tokens.txt");
    std::fs::write(&tokens, format!("alice {ALICE}\nbob {BOB}\n"))?;
    let server = ServerProcess::start_with(&["--auth-token-file", tokens.to_str().unwrap()])?;
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let bob_client = server.client_with_token(BOB).await?;
        // Warm up: the first requests build caches and start threads.
        for _ in 0..10 {
            bob_client.estimate_features(estimate(64)).await?;
        }
        println!("| bob's EstimateFeatures 64² at 30 Hz | requests | errors | p50 ms | p90 ms | p99 ms | max ms |");
        println!("|---|---|---|---|---|---|---|");
        let (lat, err) = bob(bob_client.clone(), seconds).await;
        row("alone", lat, err);

        // Alice: more 1024² lit frames than her quota lets run at once (her slots are
        // never free for long), and two
        // loops of cheap ones.
        let alice = server.client_with_token(ALICE).await?;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut heavy = Vec::new();
        for k in 0..8 {
            let (c, stop) = (alice.clone(), stop.clone());
            heavy.push(tokio::spawn(async move {
                let side = if k < 6 { 1024 } else { 64 };
                let (mut done, mut ms) = (0u64, 0.0f64);
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let t0 = Instant::now();
                    if c.estimate_features(estimate(side)).await.is_ok() {
                        done += 1;
                        ms += t0.elapsed().as_secs_f64() * 1e3;
                    }
                }
                (side, done, ms)
            }));
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (lat, err) = bob(bob_client, seconds).await;
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        row("alice at her limits", lat, err);
        println!();
        println!("| alice's requests meanwhile | done | mean ms |");
        println!("|---|---|---|");
        let mut by_side = std::collections::BTreeMap::new();
        for h in heavy {
            let (side, done, ms) = h.await?;
            let e = by_side.entry(side).or_insert((0u64, 0.0f64));
            e.0 += done;
            e.1 += ms;
        }
        for (side, (done, ms)) in by_side.iter().rev() {
            println!(
                "| EstimateFeatures {side}² | {done} | {:.1} |",
                ms / (*done).max(1) as f64
            );
        }
        anyhow::Ok(())
    })?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
