//! AssetService: chunked upload (header, then ≤ 64 KiB chunks), list, get, delete.
use super::info::{asset_info, asset_infos, format_code};
use super::state::{State, MAX_USER_ASSETS};
use crate::error::EngineError;
use crate::scene::library::{import_asset_with, sha256_hex, AssetFormat, ImportOptions};
use std::sync::Arc;
use tokio_stream::StreamExt;
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::asset_service_server::AssetService;

/// Bytes per upload chunk.
pub const MAX_CHUNK_BYTES: usize = 64 * 1024;
/// Bytes per asset.
pub const MAX_ASSET_BYTES: u64 = 64 * 1024 * 1024;

pub struct Assets {
    pub state: Arc<State>,
}

fn header_of(h: &pb::UploadAssetHeader) -> Result<(AssetFormat, ImportOptions), EngineError> {
    if h.name.is_empty() {
        return Err(EngineError::invalid("header.name", "is required"));
    }
    super::convert::name_field(&h.name, "header.name")?;
    let format = match pb::AssetFormat::try_from(h.format) {
        Ok(pb::AssetFormat::Glb) => AssetFormat::Glb,
        Ok(pb::AssetFormat::Gltf) => AssetFormat::Gltf,
        Ok(pb::AssetFormat::Bvh) => AssetFormat::Bvh,
        _ => {
            return Err(EngineError::invalid(
                "header.format",
                "set GLB, GLTF or BVH",
            ))
        }
    };
    if h.total_size_bytes == 0 {
        return Err(EngineError::invalid(
            "header.total_size_bytes",
            "must be ≥ 1",
        ));
    }
    if h.total_size_bytes > MAX_ASSET_BYTES {
        return Err(EngineError::ResourceExhausted(format!(
            "header.total_size_bytes: {} exceeds the {MAX_ASSET_BYTES}-byte asset limit",
            h.total_size_bytes
        )));
    }
    if let Some(sha) = &h.sha256 {
        if sha.len() != 64 || !sha.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(EngineError::invalid(
                "header.sha256",
                "must be 64 hex digits",
            ));
        }
    }
    let options = h.options.as_ref().map(|o| ImportOptions {
        unit_scale_m: o.unit_scale_m,
        z_up: o.up_axis == pb::UpAxis::Z as i32,
    });
    Ok((format, options.unwrap_or_default()))
}

#[tonic::async_trait]
impl AssetService for Assets {
    async fn upload_asset(
        &self,
        request: Request<Streaming<pb::UploadAssetRequest>>,
    ) -> Result<Response<pb::UploadAssetResponse>, Status> {
        let mut stream = request.into_inner();
        let header = match stream.next().await {
            Some(Ok(pb::UploadAssetRequest {
                msg: Some(pb::upload_asset_request::Msg::Header(h)),
            })) => h,
            Some(Ok(_)) => {
                return Err(EngineError::FailedPrecondition(
                    "the first upload message must be a header".into(),
                )
                .into())
            }
            Some(Err(e)) => return Err(e),
            None => {
                return Err(EngineError::invalid("header", "the upload stream was empty").into())
            }
        };
        let (format, options) = header_of(&header)?;
        let total = header.total_size_bytes as usize;
        let mut bytes = Vec::with_capacity(total);
        let mut k = 0usize;
        while let Some(msg) = stream.next().await {
            k += 1;
            match msg?.msg {
                Some(pb::upload_asset_request::Msg::Chunk(c)) => {
                    if c.is_empty() || c.len() > MAX_CHUNK_BYTES {
                        return Err(EngineError::invalid(
                            format!("chunk[{k}]"),
                            format!("must hold 1..={MAX_CHUNK_BYTES} bytes, got {}", c.len()),
                        )
                        .into());
                    }
                    if bytes.len() + c.len() > total {
                        return Err(EngineError::invalid(
                            format!("chunk[{k}]"),
                            format!("the chunks exceed header.total_size_bytes = {total}"),
                        )
                        .into());
                    }
                    bytes.extend_from_slice(&c);
                }
                Some(pb::upload_asset_request::Msg::Header(_)) => {
                    return Err(EngineError::FailedPrecondition(format!(
                        "message {k}: only the first message may be a header"
                    ))
                    .into())
                }
                None => {
                    return Err(
                        EngineError::invalid(format!("message {k}"), "set header or chunk").into(),
                    )
                }
            }
        }
        if bytes.len() != total {
            return Err(EngineError::invalid(
                "header.total_size_bytes",
                format!(
                    "announced {total} bytes but the stream carried {}",
                    bytes.len()
                ),
            )
            .into());
        }
        let sha = sha256_hex(&bytes);
        if let Some(want) = &header.sha256 {
            if !want.eq_ignore_ascii_case(&sha) {
                return Err(EngineError::invalid(
                    "header.sha256",
                    format!("mismatch: the bytes hash to {sha}"),
                )
                .into());
            }
        }
        if let Some(existing) = self
            .state
            .assets
            .read()
            .expect("asset lock")
            .get(&format!("sha256:{sha}"))
        {
            return Ok(Response::new(pb::UploadAssetResponse {
                asset: Some(asset_info(existing)),
                already_existed: true,
            }));
        }
        let name = header.name.clone();
        let record = tokio::task::spawn_blocking(move || {
            import_asset_with(&name, &bytes, false, format, options)
        })
        .await
        .map_err(|e| Status::internal(format!("import task failed: {e}")))??;
        let mut lib = self.state.assets.write().expect("asset lock");
        if lib.assets.iter().filter(|a| !a.built_in).count() >= MAX_USER_ASSETS {
            return Err(EngineError::ResourceExhausted(format!(
                "at most {MAX_USER_ASSETS} uploaded assets; delete one first"
            ))
            .into());
        }
        let already = lib.get(&record.id).is_some();
        let rec = lib.insert(record);
        Ok(Response::new(pb::UploadAssetResponse {
            asset: Some(asset_info(&rec)),
            already_existed: already,
        }))
    }

    async fn list_assets(
        &self,
        request: Request<pb::ListAssetsRequest>,
    ) -> Result<Response<pb::ListAssetsResponse>, Status> {
        let want = request.get_ref().format;
        let assets = asset_infos(&self.state, |a| want == 0 || format_code(a.format) == want);
        Ok(Response::new(pb::ListAssetsResponse {
            assets,
            next_page_token: String::new(),
        }))
    }

    async fn get_asset(
        &self,
        request: Request<pb::GetAssetRequest>,
    ) -> Result<Response<pb::GetAssetResponse>, Status> {
        let id = &request.get_ref().asset_id;
        if id.is_empty() {
            return Err(EngineError::invalid("asset_id", "is required").into());
        }
        let lib = self.state.assets.read().expect("asset lock");
        let a = lib
            .get(id)
            .ok_or_else(|| EngineError::not_found("asset_id", format!("asset '{id}' not found")))?;
        Ok(Response::new(pb::GetAssetResponse {
            asset: Some(asset_info(a)),
        }))
    }

    async fn delete_asset(
        &self,
        request: Request<pb::DeleteAssetRequest>,
    ) -> Result<Response<pb::DeleteAssetResponse>, Status> {
        let id = request.get_ref().asset_id.clone();
        let record = {
            let lib = self.state.assets.read().expect("asset lock");
            lib.get(&id).cloned().ok_or_else(|| {
                EngineError::not_found("asset_id", format!("asset '{id}' not found"))
            })?
        };
        if record.built_in {
            return Err(EngineError::FailedPrecondition(format!(
                "asset '{id}' is built in and cannot be deleted"
            ))
            .into());
        }
        let users: Vec<String> = self
            .state
            .scenes
            .read()
            .expect("scene lock")
            .iter()
            .filter(|s| {
                let sp = &s.spec;
                sp.character.id == record.id
                    || sp.environments.iter().any(|e| e.id == record.id)
                    || sp.props.iter().any(|p| p.asset.id == record.id)
            })
            .map(|s| s.id.clone())
            .collect();
        if !users.is_empty() {
            return Err(EngineError::FailedPrecondition(format!(
                "asset '{id}' is used by scenes {}",
                users.join(", ")
            ))
            .into());
        }
        self.state
            .assets
            .write()
            .expect("asset lock")
            .assets
            .retain(|a| a.id != record.id);
        Ok(Response::new(pb::DeleteAssetResponse {}))
    }
}
