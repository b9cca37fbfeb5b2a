//! The viswarp-server test harness (one binary): the in-process `serve` lifecycle. The
//! RPCs themselves are exercised against a real server process by `tests/` (viswarp-e2e).
mod serve;

/// The request-validation fuzz corpus (`fuzz/corpus/request_validation`) parsed again:
/// never a panic.
#[test]
fn fuzz_corpus_requests_never_panic() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/request_validation");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let bytes = std::fs::read(e.path()).unwrap();
        viswarp_server::service::fuzz::validate(&bytes);
        n += 1;
    }
    assert!(n > 0, "the request corpus is committed");
    println!("{n} request inputs parsed");
}
