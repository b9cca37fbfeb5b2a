//! The viswarp v1 gRPC contract.
//!
//! The `.proto` files under `proto/viswarp/v1/` are the source of truth; this crate
//! compiles them at build time (protox, no system `protoc`) into prost messages and
//! tonic clients/servers, and exposes the encoded descriptor set for reflection.
//!
//! ```
//! use viswarp_proto::v1::Vec3;
//! let v = Vec3 { x: 1.0, y: 2.0, z: 3.0 };
//! assert_eq!(v.y, 2.0);
//! assert!(!viswarp_proto::FILE_DESCRIPTOR_SET.is_empty());
//! ```

/// Generated code for package `viswarp.v1`.
pub mod v1 {
    #![allow(clippy::all, missing_docs)]
    tonic::include_proto!("viswarp.v1");
}

/// Encoded `google.protobuf.FileDescriptorSet` of every `viswarp.v1` file, for reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("viswarp_descriptor");
