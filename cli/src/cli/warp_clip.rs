//! `viswarp warp-clip`: warps a whole clip offline (WarpClip) and writes the warped
//! animation (.glb, .bvh), the per-frame features (.csv) and their curves (.png).
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use viswarp_client::spec::describe_target;
use viswarp_client::{pb, Client};

use super::common::{scene_with_clip, CameraArgs, ControlArgs};
use super::output::{clip_csv, clip_curves, print_table, spinner, Curves};
use super::plot::plot_png;

pub const EXAMPLES: &str = "\
Examples:
  # The hand behind the pillar: maximize what the observer sees of it.
  viswarp warp-clip --scene pillar --clip wave_right --units right_arm \\
      --maximize coverage:hand_r,head --rate 20 --raster 96 --out out/

  # Observer 60° to the character's left, both arms and the spine, two targets.
  viswarp warp-clip --scene open_room --clip wave_both --units arms,spine --yaw 60 \\
      --maximize coverage:head,hand_l,hand_r --target h_extension:hand_l,hand_r=x1.2@0.5

  # A camera track from a TOML file (keys of time_s, position, target).
  viswarp warp-clip --scene open_room --clip talk --units upper_body \\
      --minimize h_extension:forearm_l,forearm_r,hand_l,hand_r --camera-track track.toml

  # A local BVH clip, uploaded and applied to the scene's character.
  viswarp warp-clip --scene open_room --clip-file walk.bvh --maximize coverage:hand_r

Outputs in --out: <name>.glb and <name>.bvh (the warped clip), <name>_features.csv
(frame, time_s, then <feature>_unwarped/_warped/_target per target and omega_<unit>
per unit) and <name>_features.png (the curves).";

#[derive(Args)]
#[command(after_long_help = EXAMPLES)]
pub struct WarpClipArgs {
    /// Scene id (built-in: open_room, pillar, fence, dim_room, office, show_tablet).
    #[arg(long)]
    pub scene: String,
    /// Clip of the scene's character (see `viswarp builtins`).
    #[arg(
        long,
        required_unless_present = "clip_file",
        conflicts_with = "clip_file"
    )]
    pub clip: Option<String>,
    /// Local clip file (.glb, .gltf or .bvh): uploaded, then passed as clip_asset_id.
    #[arg(long, value_name = "FILE")]
    pub clip_file: Option<PathBuf>,
    /// Clip inside --clip-file (default: its first clip).
    #[arg(long, requires = "clip_file")]
    pub clip_name: Option<String>,
    #[command(flatten)]
    pub control: ControlArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Output frame rate, Hz (0 = the clip's native rate).
    #[arg(long, default_value_t = 0.0)]
    pub rate: f32,
    /// Start time, seconds.
    #[arg(long, default_value_t = 0.0)]
    pub start: f32,
    /// End time, seconds (0 = the clip's end).
    #[arg(long, default_value_t = 0.0)]
    pub end: f32,
    /// Deadline of the WarpClip call, seconds.
    #[arg(long, default_value_t = 600.0)]
    pub clip_timeout: f64,
    /// Output directory (created).
    #[arg(long, default_value = "warp_out")]
    pub out: PathBuf,
    /// File name stem (default: <clip>_warped).
    #[arg(long)]
    pub name: Option<String>,
}

/// What a finished warp wrote.
pub struct Written {
    pub glb: PathBuf,
    pub bvh: PathBuf,
    pub csv: PathBuf,
    pub png: PathBuf,
}

/// `maximize` / `minimize` for direction targets (their s* is s(θ) ± ds_max, a step
/// rather than a level, so plots and means leave it out).
pub fn direction_of(t: &pb::FeatureTarget) -> Option<&'static str> {
    match t.target {
        Some(pb::feature_target::Target::Direction(d)) => {
            Some(if d == pb::TargetDirection::Minimize as i32 {
                "minimize"
            } else {
                "maximize"
            })
        }
        _ => None,
    }
}

/// The reply's curves, with the target line blanked for direction targets.
pub fn plotted_curves(reply: &pb::WarpClipResponse, targets: &[pb::FeatureTarget]) -> Vec<Curves> {
    let mut curves = clip_curves(reply);
    for (c, t) in curves.iter_mut().zip(targets) {
        if direction_of(t).is_some() {
            c.target.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }
    curves
}

/// Writes the reply's four files into `dir` as `<stem>.*` (`targets`: the request's,
/// for the plot).
pub fn write_outputs(
    dir: &Path,
    stem: &str,
    title: &str,
    reply: &pb::WarpClipResponse,
    targets: &[pb::FeatureTarget],
) -> Result<Written> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let w = Written {
        glb: dir.join(format!("{stem}.glb")),
        bvh: dir.join(format!("{stem}.bvh")),
        csv: dir.join(format!("{stem}_features.csv")),
        png: dir.join(format!("{stem}_features.png")),
    };
    let write = |p: &Path, b: &[u8]| {
        std::fs::write(p, b).with_context(|| format!("writing {}", p.display()))
    };
    write(&w.glb, &reply.gltf)?;
    write(&w.bvh, &reply.bvh)?;
    write(&w.csv, clip_csv(reply).as_bytes())?;
    let (png, labelled) = plot_png(title, &plotted_curves(reply, targets), "target s*", 960)?;
    if !labelled {
        eprintln!("warning: the plot has no text (the embedded font could not be loaded)");
    }
    write(&w.png, &png)?;
    Ok(w)
}

/// Rows of per-feature means: feature, unwarped, warped, target (or the direction),
/// warped / unwarped.
pub fn summary_rows(curves: &[Curves], targets: &[pb::FeatureTarget]) -> Vec<Vec<String>> {
    curves
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (u, w, t) = (
                Curves::mean(&c.unwarped),
                Curves::mean(&c.warped),
                Curves::mean(&c.target),
            );
            vec![
                c.name.clone(),
                format!("{u:.5}"),
                format!("{w:.5}"),
                match targets.get(i).and_then(direction_of) {
                    Some(d) => d.to_string(),
                    None => format!("{t:.5}"),
                },
                if u > 0.0 {
                    format!("{:.3}", w / u)
                } else {
                    "-".into()
                },
            ]
        })
        .collect()
}

pub async fn run(client: &Client, a: WarpClipArgs) -> Result<()> {
    let info = scene_with_clip(client, &a.scene, a.clip.as_deref()).await?;
    let observer = a.camera.resolve(&info)?;
    let config = a.control.config(&a.scene, None)?;
    let (clip, clip_asset_id, label) = match (&a.clip, &a.clip_file) {
        (Some(c), _) => (c.clone(), String::new(), c.clone()),
        (None, Some(path)) => {
            let pb = spinner(format!("uploading {}", path.display()));
            let up = client.upload_file(path).await;
            pb.finish_and_clear();
            let asset = up
                .with_context(|| format!("uploading {}", path.display()))?
                .asset
                .context("UploadAssetResponse.asset missing")?;
            println!(
                "uploaded {} as {} ({} bytes; clips: {})",
                path.display(),
                asset.id,
                asset.size_bytes,
                asset
                    .clips
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            let name = a.clip_name.clone().unwrap_or_default();
            let label = if name.is_empty() {
                asset
                    .clips
                    .first()
                    .map(|c| c.name.clone())
                    .unwrap_or_else(|| "clip".into())
            } else {
                name.clone()
            };
            (name, asset.id, label)
        }
        (None, None) => bail!("give --clip or --clip-file"),
    };
    let duration = info
        .clips
        .iter()
        .find(|c| c.name == clip)
        .map(|c| c.duration_s);
    let req = pb::WarpClipRequest {
        config: Some(config.clone()),
        clip: clip.clone(),
        clip_asset_id: clip_asset_id.clone(),
        frame_rate_hz: a.rate,
        camera_source: Some(observer.camera_source()),
        iterations_per_frame: None,
        start_s: a.start,
        end_s: a.end,
        scene_changes: None,
    };
    let (w, h) = observer.raster();
    let frames = match (duration, a.rate) {
        (Some(d), r) if r > 0.0 => {
            let end = if a.end > 0.0 { a.end } else { d };
            format!("~{} frames", ((end - a.start) * r).ceil() as i64 + 1)
        }
        _ => "all frames".into(),
    };
    println!(
        "warping {label} in scene {}: {} units, {} target(s), {}",
        a.scene,
        if config.units.is_empty() {
            22
        } else {
            config.units.len()
        },
        config.targets.len(),
        observer.describe()
    );
    for t in &config.targets {
        println!("  target: {}", describe_target(t));
    }
    let slow = client
        .clone()
        .with_request_timeout(Duration::from_secs_f64(a.clip_timeout));
    let pb = spinner(format!("WarpClip: {frames} at {w}×{h} px"));
    let reply = slow.warp_clip(req).await;
    pb.finish_and_clear();
    let reply = match reply {
        Ok(r) => r,
        Err(e) if e.code() == Some(tonic::Code::Unimplemented) && !clip_asset_id.is_empty() => {
            bail!(
                "the server does not support WarpClipRequest.clip_asset_id yet ({e}); \
                 the clip was uploaded as {clip_asset_id}, and this command will work \
                 unchanged against a server that supports it"
            )
        }
        Err(e) => return Err(e).context("WarpClip"),
    };
    let stem = a.name.clone().unwrap_or_else(|| format!("{label}_warped"));
    let title = format!("{label} in {} — unwarped vs warped", a.scene);
    let out = write_outputs(&a.out, &stem, &title, &reply, &config.targets)?;
    let t = reply.timings.unwrap_or_default();
    println!(
        "{} frames at {} Hz in {:.2} s ({} evaluations)",
        reply.frames.len(),
        reply.frame_rate_hz,
        t.total_ms / 1e3,
        t.evaluations
    );
    print_table(
        &[
            "feature",
            "mean unwarped",
            "mean warped",
            "mean target",
            "warped/unwarped",
        ],
        &summary_rows(&clip_curves(&reply), &config.targets),
    );
    for p in [&out.glb, &out.bvh, &out.csv, &out.png] {
        println!("wrote {}", p.display());
    }
    Ok(())
}
