//! `render --nn cell-exact --reference`: the cell-exact backend gives the exact backend's
//! answer for every sample, at every level of the phantom and on a masked volume.

mod common;

use common::json_stdout as json;

/// `render` of `data` in full mode with the cell-exact backend against exact, at `level`.
fn cell_exact(data: &[&str], cache: &str, level: &str, out: &str, tf: &str) -> serde_json::Value {
    json(&common::run(&cell_exact_args(
        data, cache, level, out, tf, "0/48/0",
    )))
}

/// The arguments of [`cell_exact`], with the set builder's effort.
fn cell_exact_args<'a>(
    data: &[&'a str],
    cache: &'a str,
    level: &'a str,
    out: &'a str,
    tf: &'a str,
    effort: &'a str,
) -> Vec<&'a str> {
    let mut args = vec!["render"];
    args.extend_from_slice(data);
    args.extend_from_slice(&[
        "--cache",
        cache,
        "--level",
        level,
        "--nn",
        "cell-exact",
        "--tf",
        tf,
        "--reference",
        "--json",
        "--size",
        "32x24",
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
        "--out",
        out,
        "--cell-exact",
        effort,
    ]);
    args
}

fn assert_exact(r: &serde_json::Value, what: &str) {
    assert_eq!(r["nn"], "cell-exact", "{what}");
    assert!(r["samples"].as_u64().unwrap() > 1000, "{what}: {r}");
    assert_eq!(r["sample_agreement"].as_f64(), Some(1.0), "{what}: {r}");
    assert_eq!(
        r["differing_pixel_share_vs_exact"].as_f64(),
        Some(0.0),
        "{what}: {r}"
    );
    let sets = &r["cell_exact_sets"];
    assert!(sets["built"].as_u64().unwrap() > 0, "{what}: {sets}");
    let mean = sets["mean"].as_f64().unwrap();
    assert!(mean >= 1.0, "{what}: {sets}");
    assert!(
        sets["p99"].as_u64().unwrap() <= sets["max"].as_u64().unwrap(),
        "{what}: {sets}"
    );
    eprintln!("{what}: sets {sets}");
}

#[test]
fn every_sample_is_exact_at_every_level_of_the_phantom() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let data = ["phantom", "--dims", "24,24,24", "--levels", "3"];
    for level in ["1", "2", "3"] {
        let r = cell_exact(&data, &cache, level, &out, "labels");
        assert_exact(&r, &format!("level {level}"));
    }
    // The labels TF hides wrong answers of the same class; every landmark its own colour
    // does not.
    let r = cell_exact(&data, &cache, "1", &out, "random");
    assert_exact(&r, "level 1, random TF");
}

#[test]
fn every_sample_is_exact_on_a_masked_volume() {
    let dir = common::tempdir();
    let data = dir.path().join("padded.nii.gz");
    hsne_volume::volume::nifti_io::write_attributes(&common::padded_phantom(), &data).unwrap();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let args = [data.to_str().unwrap(), "--mask", "auto"];
    let r = cell_exact(&args, &cache, "1", &out, "random");
    assert_exact(&r, "masked, level 1");
}

#[test]
fn more_effort_changes_the_sets_not_the_answers() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let data = ["phantom", "--dims", "16,16,16", "--levels", "2"];
    let mut means = Vec::new();
    for effort in ["0/48/0", "2/32/64"] {
        let args = cell_exact_args(&data, &cache, "2", &out, "random", effort);
        let r = json(&common::run(&args));
        assert_exact(&r, &format!("effort {effort}"));
        means.push(r["cell_exact_sets"]["mean"].as_f64().unwrap());
        let echoed = &r["cell_exact_effort"];
        assert_eq!(
            format!(
                "{}/{}/{}",
                echoed["refine_rounds"], echoed["max_references"], echoed["certificate_iterations"]
            ),
            effort
        );
    }
    // Refinement and the certificate only ever drop landmarks the single-reference pass kept.
    assert!(means[1] <= means[0], "sets {means:?}");
    for bad in ["0/0/0", "1/2", "a/b/c"] {
        let args = cell_exact_args(&data, &cache, "2", &out, "random", bad);
        // A value clap refuses: its usage error, exit code 2.
        let out = common::run(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(
            stderr.contains("ROUNDS/REFERENCES/PIVOTS"),
            "{bad}: {stderr}"
        );
    }
}
