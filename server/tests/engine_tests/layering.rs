//! The import order of the engine's modules (DESIGN.md §4: data flows one way). Every
//! `crate::<module>` reference in `server/src` must point to a module of a lower layer
//! than its own; a new edge against the order fails this test. Known exceptions would
//! be listed with their reason, and fail the test when they disappear so the list stays
//! true.
use std::collections::BTreeSet;
use std::path::Path;

/// Modules from the bottom layer up; a module may import only modules listed before it.
const LAYERS: &[&str] = &[
    "error",
    "ms",
    "trace",
    "features",
    "control",
    "rig",
    "scene",
    "eval",
    "session",
    "export",
    "shared_data",
    "scenarios",
    "service",
];

/// Known edges against the order, with why they are still here (none: the role map
/// moved from `scene` into `rig`).
const KNOWN: &[(&str, &str, &str)] = &[];

fn rs_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn layering_engine_modules_import_only_lower_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rs_files(&src, &mut files);
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut edges = BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_str()
            .unwrap();
        // Binaries and the crate root may use everything.
        if first == "bin" || first == "main.rs" || first == "lib.rs" {
            continue;
        }
        let module = first.trim_end_matches(".rs");
        let Some(own) = rank(module) else {
            panic!(
                "{}: module '{module}' has no layer in LAYERS",
                rel.display()
            );
        };
        let text = std::fs::read_to_string(f).unwrap();
        for (i, _) in text.match_indices("crate::") {
            let name: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let Some(theirs) = rank(&name) else {
                panic!("{}: crate::{name} has no layer in LAYERS", rel.display());
            };
            if theirs > own {
                edges.insert((module.to_string(), name));
            }
        }
    }
    let known: BTreeSet<(String, String)> = KNOWN
        .iter()
        .map(|(a, b, _)| (a.to_string(), b.to_string()))
        .collect();
    let new: Vec<_> = edges.difference(&known).collect();
    assert!(
        new.is_empty(),
        "imports against the layer order (importer → imported): {new:?}"
    );
    let gone: Vec<_> = known.difference(&edges).collect();
    assert!(gone.is_empty(), "fixed, remove from KNOWN: {gone:?}");
    println!(
        "{} files, layers {LAYERS:?}, known exceptions: {:?}",
        files.len(),
        KNOWN.iter().map(|k| k.2).collect::<Vec<_>>()
    );
}
