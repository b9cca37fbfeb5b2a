//! PerceptionService: EstimateFeatures and Render.
use super::convert;
use super::state::State;
use crate::error::{EngineError, Result};
use crate::eval::{evaluate, Evaluation};
use crate::scene::{Scene, SceneChanges};
use crate::trace::{
    trace_samples, Camera, PartMask, SampleBuffer, PART_BACKGROUND, PART_ENVIRONMENT, PART_FIRST,
};
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::perception_service_server::PerceptionService;

pub struct Perception {
    pub state: Arc<State>,
}

/// The request's camera, or the scene's default observer at the default raster.
pub(super) fn camera_or_default(scene: &Scene, c: Option<&pb::Camera>) -> Result<Camera> {
    match c {
        Some(_) => convert::camera(c, "camera"),
        None => {
            let d = &scene.default_camera;
            Camera::try_look_at(
                d.position.into(),
                d.target.into(),
                d.up.into(),
                d.fov_y_deg,
                super::DEFAULT_RASTER,
                super::DEFAULT_RASTER,
            )
            .map_err(|e| EngineError::invalid("camera", format!("scene default camera: {e}")))
        }
    }
}

fn timings(e: &Evaluation) -> pb::StageTimings {
    convert::evaluation_timings(&e.times)
}

/// Runs CPU-bound work off the async runtime, bounded by the evaluation semaphore.
pub(super) async fn run_blocking<T: Send + 'static>(
    state: &State,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Status> {
    let _permit = state
        .evaluations
        .clone()
        .acquire_owned()
        .await
        .map_err(|_| Status::unavailable("server is shutting down"))?;
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("evaluation task failed: {e}")))
}

/// The stored scene with a request's changes laid over it (for that request only).
pub(super) fn with_changes(scene: Arc<Scene>, changes: &SceneChanges) -> Result<Arc<Scene>> {
    if changes.is_empty() {
        Ok(scene)
    } else {
        Ok(Arc::new(scene.with_changes(changes, "scene_changes")?))
    }
}

/// A distinct, stable colour per part index (golden-ratio hue walk).
pub fn part_colour(k: usize) -> [u8; 3] {
    let h = (k as f32 * 0.618_034).fract() * 6.0;
    let (s, v) = (0.75f32, 0.95f32);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [
        ((r + m) * 255.0) as u8,
        ((g + m) * 255.0) as u8,
        ((b + m) * 255.0) as u8,
    ]
}

fn encode_png(width: u32, height: u32, colour: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(colour);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("png header to memory");
        w.write_image_data(data).expect("png data to memory");
    }
    out
}

/// The PNG layers of one sample buffer.
pub fn render_layers(
    samples: &SampleBuffer,
    mask: &PartMask,
    layers: &[pb::RenderLayer],
) -> Vec<pb::RenderedImage> {
    let (w, h) = (samples.width, samples.height);
    layers
        .iter()
        .map(|&layer| {
            let png = match layer {
                pb::RenderLayer::PartIds => {
                    let mut rgb = Vec::with_capacity(samples.part.len() * 3);
                    for &p in &samples.part {
                        rgb.extend_from_slice(&match p {
                            PART_BACKGROUND => [0, 0, 0],
                            PART_ENVIRONMENT => [64, 64, 64],
                            p => part_colour((p - PART_FIRST) as usize),
                        });
                    }
                    encode_png(w, h, png::ColorType::Rgb, &rgb)
                }
                pb::RenderLayer::PerceivedMask => {
                    let g: Vec<u8> = (0..samples.part.len())
                        .map(|k| if samples.perceived(k, mask) { 255 } else { 0 })
                        .collect();
                    encode_png(w, h, png::ColorType::Grayscale, &g)
                }
                _ => {
                    let g: Vec<u8> = samples
                        .luminance
                        .iter()
                        .map(|l| (l.clamp(0.0, 1.0) * 255.0).round() as u8)
                        .collect();
                    encode_png(w, h, png::ColorType::Grayscale, &g)
                }
            };
            pb::RenderedImage {
                layer: layer as i32,
                png,
                width_px: w,
                height_px: h,
            }
        })
        .collect()
}

#[tonic::async_trait]
impl PerceptionService for Perception {
    async fn estimate_features(
        &self,
        request: Request<pb::EstimateFeaturesRequest>,
    ) -> Result<Response<pb::EstimateFeaturesResponse>, Status> {
        let req = request.into_inner();
        let scene = self.state.scene(&req.scene_id, "scene_id")?;
        let camera = camera_or_default(&scene, req.camera.as_ref())?;
        let locals = convert::pose(&scene, req.pose.as_ref(), "pose")?;
        let features = convert::features(&scene, &req.features, "features")?;
        let changes = convert::scene_changes(req.scene_changes.as_ref(), "scene_changes")?;
        let previous = convert::previous_mask(
            &scene,
            &req.previous_mask,
            &req.previous_mask_parts,
            &camera,
        )?;
        let queries: Vec<_> = features.iter().map(|f| f.query).collect();
        let return_mask = req.return_mask;
        let parts = scene.parts.clone();
        let (eval, mask) = run_blocking(&self.state, move || {
            let scene = with_changes(scene, &changes)?;
            let eval = evaluate(&scene, &locals, &camera, &queries, previous.as_deref());
            let mask = return_mask.then(|| convert::label_mask(&eval.samples.perceived_parts()));
            Ok::<_, EngineError>((eval, mask))
        })
        .await??;
        super::metrics::record_evaluations(1);
        let values = features
            .into_iter()
            .zip(&eval.values)
            .map(|(f, v)| pb::FeatureValue {
                name: f.name,
                kind: f.kind,
                parts: f.parts,
                value: v.value,
                perceived_pixels: v.perceived_pixels,
                unoccluded_pixels: v.unoccluded_pixels,
            })
            .collect();
        Ok(Response::new(pb::EstimateFeaturesResponse {
            values,
            timings: Some(timings(&eval)),
            primary_rays: eval.stats.primary_rays,
            shadow_rays: eval.stats.shadow_rays,
            width_px: camera.width,
            height_px: camera.height,
            mask_parts: if mask.is_some() { parts } else { Vec::new() },
            perceived_mask: mask.unwrap_or_default(),
        }))
    }

    async fn render(
        &self,
        request: Request<pb::RenderRequest>,
    ) -> Result<Response<pb::RenderResponse>, Status> {
        let req = request.into_inner();
        let scene = self.state.scene(&req.scene_id, "scene_id")?;
        let camera = camera_or_default(&scene, req.camera.as_ref())?;
        let locals = convert::pose(&scene, req.pose.as_ref(), "pose")?;
        let changes = convert::scene_changes(req.scene_changes.as_ref(), "scene_changes")?;
        let mask = if req.parts.is_empty() {
            (0..scene.parts.len())
                .map(|k| PART_FIRST + k as u16)
                .collect()
        } else {
            convert::part_mask(&scene, &req.parts, "parts")?
        };
        let mut layers = Vec::new();
        for (k, &l) in req.layers.iter().enumerate() {
            match pb::RenderLayer::try_from(l) {
                Ok(pb::RenderLayer::Unspecified) | Err(_) => {
                    return Err(EngineError::invalid(
                        format!("layers[{k}]"),
                        format!("unknown render layer {l}"),
                    )
                    .into())
                }
                Ok(layer) => {
                    if !layers.contains(&layer) {
                        layers.push(layer)
                    }
                }
            }
        }
        if layers.is_empty() {
            layers = vec![
                pb::RenderLayer::PartIds,
                pb::RenderLayer::PerceivedMask,
                pb::RenderLayer::Luminance,
            ];
        }
        let legend = scene
            .parts
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let c = part_colour(k);
                pb::PartColor {
                    part: p.clone(),
                    rgb: (c[0] as u32) << 16 | (c[1] as u32) << 8 | c[2] as u32,
                }
            })
            .collect();
        let (images, ms) = run_blocking(&self.state, move || {
            let t0 = std::time::Instant::now();
            let scene = with_changes(scene, &changes)?;
            let character = scene.pose_character(&locals);
            let mut samples = SampleBuffer::default();
            trace_samples(
                &scene.environment,
                &character,
                &scene.lights,
                &scene.perception,
                &camera,
                true,
                &mut samples,
            );
            Ok::<_, EngineError>((
                render_layers(&samples, &mask, &layers),
                t0.elapsed().as_secs_f64() * 1e3,
            ))
        })
        .await??;
        Ok(Response::new(pb::RenderResponse {
            images,
            legend,
            timings: Some(pb::StageTimings {
                total_ms: ms,
                ..Default::default()
            }),
        }))
    }
}
