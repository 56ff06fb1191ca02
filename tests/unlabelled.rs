//! Data without labels through `render` and `compare`: the default TF (`auto`) colours every
//! landmark by its place in the embedding, and `--tf labels` says what it needs.

mod common;

#[test]
fn render_and_compare_work_on_unlabelled_data() {
    let dir = common::tempdir();
    let data = common::write_phantom_attributes(dir.path(), "14,14,14", "6");
    let data = data.to_str().unwrap();
    let cache = dir.path().join("cache");
    let cache = cache.to_str().unwrap();
    let png = dir.path().join("f.png");
    let grid = dir.path().join("grid.png");
    let common_args = [
        "--levels",
        "2",
        "--cache",
        cache,
        "--size",
        "40x32",
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
    ];
    for mode in ["full", "position"] {
        let mut args = vec!["render", data, "--mode", mode, "--json", "--out"];
        args.push(png.to_str().unwrap());
        args.extend_from_slice(&common_args);
        let out = common::run(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let img = image::open(&png).unwrap().to_rgb8();
        let lit = img.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert!(lit > 40, "{mode}: only {lit} pixels drawn");
    }
    let mut args = vec!["compare", data, "--out", grid.to_str().unwrap()];
    args.extend_from_slice(&common_args);
    let out = common::run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(grid.exists());
    let mut args = vec![
        "render",
        data,
        "--tf",
        "labels",
        "--out",
        png.to_str().unwrap(),
    ];
    args.extend_from_slice(&common_args);
    common::assert_clean_failure(&common::run(&args), "needs labelled data");
}
