//! Regenerates the built-in assets: `cargo run -p viswarp-assets [-- OUTDIR]`
//! (default: `<crate dir>/builtin/`).

use anyhow::Context;
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let out: PathBuf = match std::env::args_os().nth(1) {
        Some(dir) => dir.into(),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("builtin"),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    for (name, bytes) in viswarp_assets::generate() {
        let path = out.join(&name);
        std::fs::write(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        println!("{:>9} bytes  {}", bytes.len(), path.display());
    }
    Ok(())
}
