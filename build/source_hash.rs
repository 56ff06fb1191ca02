// The fingerprint of the sources a binary is built from, shared by `build.rs` (which bakes it
// into the binary) and `tests/build_identity.rs` (which recomputes it from the checkout), so a
// binary built from other sources, e.g. another checkout sharing CARGO_TARGET_DIR, is caught.

/// FNV-1a (64 bit) over every file under `src/` and `shaders/` and `Cargo.toml` of `root`, in
/// sorted path order, each as its relative path, a zero byte and its bytes.
#[allow(dead_code)]
fn source_hash(root: &std::path::Path) -> u64 {
    fn walk(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else {
                out.push(p);
            }
        }
    }
    let mut files = vec![root.join("Cargo.toml")];
    walk(&root.join("src"), &mut files);
    walk(&root.join("shaders"), &mut files);
    let mut named: Vec<(String, std::path::PathBuf)> = files
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(root).unwrap_or(&p).to_string_lossy().replace('\\', "/");
            (rel, p)
        })
        .collect();
    named.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for (rel, p) in named {
        eat(rel.as_bytes());
        eat(&[0]);
        eat(&std::fs::read(&p).unwrap_or_default());
    }
    h
}
