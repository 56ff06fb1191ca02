//! Bakes the fingerprint of the sources into the binary (`hsne-volume --version` prints it),
//! so tests can tell that the binary they run was built from the sources beside them.

include!("build/source_hash.rs");

fn main() {
    let root = std::path::PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    println!("cargo:rerun-if-changed=src");
    println!("cargo:rerun-if-changed=shaders");
    println!("cargo:rerun-if-changed=Cargo.toml");
    println!("cargo:rerun-if-changed=build/source_hash.rs");
    println!(
        "cargo:rustc-env=HSNE_VOLUME_SOURCE_HASH={:016x}",
        source_hash(&root)
    );
}
