//! The fuzz corpus as a regression suite: every input the cargo-fuzz targets kept
//! (`fuzz/corpus/gltf_import`, `fuzz/corpus/bvh_import`) goes through the importers
//! again on every CI run — an asset or an error, never a panic.
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use viswarp_engine::scene::library::{import_asset_with, AssetFormat, ImportOptions};

fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

fn run(target: &str, format: impl Fn(&[u8]) -> AssetFormat) {
    let inputs = corpus(target);
    assert!(!inputs.is_empty(), "the {target} corpus is committed");
    let (mut ok, mut err) = (0, 0);
    for (name, bytes) in &inputs {
        let r = catch_unwind(AssertUnwindSafe(|| {
            import_asset_with(name, bytes, false, format(bytes), ImportOptions::default())
        }));
        match r {
            Ok(Ok(_)) => ok += 1,
            Ok(Err(_)) => err += 1,
            Err(_) => panic!("{target}/{name}: the importer panicked"),
        }
    }
    println!(
        "{target}: {} inputs, {ok} imported, {err} refused",
        inputs.len()
    );
}

#[test]
fn fuzz_corpus_gltf_inputs_never_panic() {
    run("gltf_import", |b| {
        if b.starts_with(b"glTF") {
            AssetFormat::Glb
        } else {
            AssetFormat::Gltf
        }
    });
}

#[test]
fn fuzz_corpus_bvh_inputs_never_panic() {
    run("bvh_import", |_| AssetFormat::Bvh);
}
