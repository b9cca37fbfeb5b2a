//! Asset upload: a client stream of one header (name, format, size, SHA-256) and the
//! bytes in chunks of at most [`UPLOAD_CHUNK_BYTES`].
//!
//! In: file bytes (or a path; the format follows from the extension). Out: the
//! stored asset's description. Uploads are content-addressed (identical bytes give
//! the same id), so an upload that failed with UNAVAILABLE is simply sent again.
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::connection::Client;
use crate::error::{ClientError, Result};
use crate::pb;

/// Chunk size of [`Client::upload_asset`] (the server's limit per message).
pub const UPLOAD_CHUNK_BYTES: usize = 64 * 1024;

/// The asset format a file name's extension names (`.glb`, `.gltf`, `.bvh`,
/// case-insensitive).
pub fn asset_format_for(path: &Path) -> Option<pb::AssetFormat> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "glb" => Some(pb::AssetFormat::Glb),
        "gltf" => Some(pb::AssetFormat::Gltf),
        "bvh" => Some(pb::AssetFormat::Bvh),
        _ => None,
    }
}

/// The upload stream's messages: the header, then the chunks.
pub fn upload_messages(
    name: &str,
    format: pb::AssetFormat,
    bytes: &[u8],
    options: Option<pb::ImportOptions>,
) -> Vec<pb::UploadAssetRequest> {
    use pb::upload_asset_request::Msg;
    let sha256: String = Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let mut msgs = vec![pb::UploadAssetRequest {
        msg: Some(Msg::Header(pb::UploadAssetHeader {
            name: name.to_string(),
            format: format as i32,
            total_size_bytes: bytes.len() as u64,
            sha256: Some(sha256),
            options,
        })),
    }];
    msgs.extend(
        bytes
            .chunks(UPLOAD_CHUNK_BYTES)
            .map(|c| pb::UploadAssetRequest {
                msg: Some(Msg::Chunk(c.to_vec())),
            }),
    );
    msgs
}

impl Client {
    /// Uploads an asset as a header plus 64 KiB chunks (the server verifies the
    /// SHA-256 the header carries).
    pub async fn upload_asset(
        &self,
        name: &str,
        format: pb::AssetFormat,
        bytes: Vec<u8>,
    ) -> Result<pb::UploadAssetResponse> {
        self.upload_asset_with(name, format, &bytes, None).await
    }

    /// Uploads an asset with import options (unit scale, up axis).
    pub async fn upload_asset_with(
        &self,
        name: &str,
        format: pb::AssetFormat,
        bytes: &[u8],
        options: Option<pb::ImportOptions>,
    ) -> Result<pb::UploadAssetResponse> {
        let msgs = upload_messages(name, format, bytes, options);
        self.unary(true, |c| {
            let req = c.request(tokio_stream::iter(msgs.clone()));
            let mut a = c.assets();
            async move { a.upload_asset(req).await }
        })
        .await
    }

    /// Reads and uploads a `.glb`, `.gltf` or `.bvh` file, named after its file name.
    pub async fn upload_file(&self, path: &Path) -> Result<pb::UploadAssetResponse> {
        let format = asset_format_for(path).ok_or_else(|| {
            ClientError::Input(format!(
                "{}: unknown asset format (expected .glb, .gltf or .bvh)",
                path.display()
            ))
        })?;
        let bytes = std::fs::read(path)
            .map_err(|e| ClientError::Input(format!("reading {}: {e}", path.display())))?;
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("asset")
            .to_string();
        self.upload_asset_with(&name, format, &bytes, None).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_a_header_and_bounded_chunks() {
        let bytes: Vec<u8> = (0..(2 * UPLOAD_CHUNK_BYTES + 10))
            .map(|i| i as u8)
            .collect();
        let msgs = upload_messages("a.bvh", pb::AssetFormat::Bvh, &bytes, None);
        assert_eq!(msgs.len(), 4);
        let Some(pb::upload_asset_request::Msg::Header(h)) = &msgs[0].msg else {
            panic!("header first")
        };
        assert_eq!(h.total_size_bytes, bytes.len() as u64);
        assert_eq!(h.sha256.as_deref().map(str::len), Some(64));
        let sizes: Vec<usize> = msgs[1..]
            .iter()
            .map(|m| match &m.msg {
                Some(pb::upload_asset_request::Msg::Chunk(c)) => c.len(),
                _ => panic!("chunks after the header"),
            })
            .collect();
        assert_eq!(sizes, [UPLOAD_CHUNK_BYTES, UPLOAD_CHUNK_BYTES, 10]);
        // SHA-256 of "abc".
        let Some(pb::upload_asset_request::Msg::Header(h)) =
            upload_messages("x", pb::AssetFormat::Glb, b"abc", None)[0]
                .msg
                .clone()
        else {
            panic!()
        };
        assert_eq!(
            h.sha256.unwrap(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn formats_follow_the_extension() {
        assert_eq!(
            asset_format_for(Path::new("x/Walk.BVH")),
            Some(pb::AssetFormat::Bvh)
        );
        assert_eq!(
            asset_format_for(Path::new("a.glb")),
            Some(pb::AssetFormat::Glb)
        );
        assert_eq!(
            asset_format_for(Path::new("a.gltf")),
            Some(pb::AssetFormat::Gltf)
        );
        assert_eq!(asset_format_for(Path::new("a.fbx")), None);
    }
}
