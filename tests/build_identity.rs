//! The binary the tests run was built from the sources beside them: with a shared
//! CARGO_TARGET_DIR, another checkout's `hsne-volume` could otherwise stand in for this one.

include!("../build/source_hash.rs");

mod common;

#[test]
fn the_binary_under_test_is_built_from_these_sources() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let here = format!("{:016x}", source_hash(root));
    assert_eq!(
        env!("HSNE_VOLUME_SOURCE_HASH"),
        here,
        "this test binary was built from other sources than {}",
        root.display()
    );
    let out = common::run(&["--version"]);
    assert!(out.status.success());
    let version = String::from_utf8_lossy(&out.stdout);
    assert!(
        version.contains(&format!("(sources {here})")),
        "`hsne-volume --version` says {version:?}, but the sources here hash to {here}: the \
         binary was built from other sources"
    );
}
