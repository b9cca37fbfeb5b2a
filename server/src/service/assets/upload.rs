//! UploadAsset (client stream): a header, then chunks of at most [`MAX_CHUNK_BYTES`];
//! the bytes are checked against the header (size, SHA-256), imported off the async
//! threads and stored content-addressed (`sha256:<hex>`).
use super::super::auth::Tenant;
use super::super::parse;
use super::super::state::State;
use super::super::status::{engine_status, invalid, Fields, Result};
use super::super::store::AssetMeta;
use super::{MAX_ASSET_BYTES, MAX_CHUNK_BYTES, UPLOAD_STALL};
use std::sync::Arc;
use tokio_stream::StreamExt;
use tonic::{Request, Response, Status, Streaming};
use viswarp_engine::error::Input;
use viswarp_engine::scene::library::{import_asset_with, sha256_hex, AssetFormat, ImportOptions};
use viswarp_proto::v1 as pb;

/// The upload header's format and import options, checked.
fn header_of(h: &pb::UploadAssetHeader) -> Result<(AssetFormat, ImportOptions)> {
    if h.name.is_empty() {
        return Err(invalid("header.name", "is required"));
    }
    parse::name_field(&h.name, "header.name")?;
    let format = match pb::AssetFormat::try_from(h.format) {
        Ok(pb::AssetFormat::Glb) => AssetFormat::Glb,
        Ok(pb::AssetFormat::Gltf) => AssetFormat::Gltf,
        Ok(pb::AssetFormat::Bvh) => AssetFormat::Bvh,
        _ => return Err(invalid("header.format", "set GLB, GLTF or BVH")),
    };
    if h.total_size_bytes == 0 {
        return Err(invalid("header.total_size_bytes", "must be ≥ 1"));
    }
    if h.total_size_bytes > MAX_ASSET_BYTES {
        return Err(Status::resource_exhausted(format!(
            "header.total_size_bytes: {} exceeds the {MAX_ASSET_BYTES}-byte asset limit",
            h.total_size_bytes
        )));
    }
    if let Some(sha) = &h.sha256 {
        if sha.len() != 64 || !sha.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(invalid("header.sha256", "must be 64 hex digits"));
        }
    }
    let options = h.options.as_ref().map(|o| ImportOptions {
        unit_scale_m: o.unit_scale_m,
        z_up: o.up_axis == pb::UpAxis::Z as i32,
    });
    Ok((format, options.unwrap_or_default()))
}

pub(super) async fn upload_asset(
    state: &Arc<State>,
    request: Request<Streaming<pb::UploadAssetRequest>>,
) -> Result<Response<pb::UploadAssetResponse>> {
    let tenant = Tenant::of(&request);
    let mut stream = request.into_inner();
    let header = match stream.next().await {
        Some(Ok(pb::UploadAssetRequest {
            msg: Some(pb::upload_asset_request::Msg::Header(h)),
        })) => h,
        Some(Ok(_)) => {
            return Err(Status::failed_precondition(
                "the first upload message must be a header",
            ))
        }
        Some(Err(e)) => return Err(e),
        None => return Err(invalid("header", "the upload stream was empty")),
    };
    let (format, options) = header_of(&header)?;
    let total = header.total_size_bytes as usize;
    // The buffer grows with the bytes received, never with the declared size, and every
    // byte held counts against the server's in-flight upload budget until the upload
    // ends.
    let mut bytes = Vec::new();
    let mut budget = Vec::new();
    let mut k = 0usize;
    loop {
        let msg = match tokio::time::timeout(UPLOAD_STALL, stream.next()).await {
            Ok(Some(m)) => m,
            Ok(None) => break,
            Err(_) => {
                return Err(Status::deadline_exceeded(format!(
                    "upload stalled: no message for {} s after {} of {total} bytes",
                    UPLOAD_STALL.as_secs(),
                    bytes.len()
                )))
            }
        };
        k += 1;
        match msg?.msg {
            Some(pb::upload_asset_request::Msg::Chunk(c)) => {
                if c.is_empty() || c.len() > MAX_CHUNK_BYTES {
                    return Err(invalid(
                        format!("chunk[{k}]"),
                        format!("must hold 1..={MAX_CHUNK_BYTES} bytes, got {}", c.len()),
                    ));
                }
                if bytes.len() + c.len() > total {
                    return Err(invalid(
                        format!("chunk[{k}]"),
                        format!("the chunks exceed header.total_size_bytes = {total}"),
                    ));
                }
                budget.push(state.reserve_upload_bytes(c.len())?);
                bytes.extend_from_slice(&c);
            }
            Some(pb::upload_asset_request::Msg::Header(_)) => {
                return Err(Status::failed_precondition(format!(
                    "message {k}: only the first message may be a header"
                )))
            }
            None => return Err(invalid(format!("message {k}"), "set header or chunk")),
        }
    }
    if bytes.len() != total {
        return Err(invalid(
            "header.total_size_bytes",
            format!(
                "announced {total} bytes but the stream carried {}",
                bytes.len()
            ),
        ));
    }
    let sha = sha256_hex(&bytes);
    if let Some(want) = &header.sha256 {
        if !want.eq_ignore_ascii_case(&sha) {
            return Err(invalid(
                "header.sha256",
                format!("mismatch: the bytes hash to {sha}"),
            ));
        }
    }
    // De-duplication is keyed on the bytes *and* how they are imported.
    let meta = AssetMeta::new(&header.name, format, options, &sha);
    let id = format!("sha256:{sha}");
    if let Some(existing) = state.existing_asset(&tenant, &id, bytes.len() as u64, &meta)? {
        return Ok(Response::new(pb::UploadAssetResponse {
            asset: Some(existing),
            already_existed: true,
        }));
    }
    let name = header.name.clone();
    let st = state.clone();
    let (rec, already) = tokio::task::spawn_blocking(move || {
        let record = import_asset_with(&name, &bytes, false, format, options).map_err(|e| {
            engine_status(e, &Fields::new().at(Input::ImportOptions, "header.options"))
        })?;
        // Stored (fsynced) before it is acknowledged.
        st.insert_asset(&tenant, record, meta, &bytes)
    })
    .await
    .map_err(|e| Status::internal(format!("import task failed: {e}")))??;
    Ok(Response::new(pb::UploadAssetResponse {
        asset: Some(rec),
        already_existed: already,
    }))
}
