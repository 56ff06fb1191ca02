//! `hsne-volume bench --size tiny`, CI's smoke run of the benchmark: every table, CSV and chart
//! is written and holds measurements that make sense; bad options fail cleanly.

mod common;

use std::path::Path;

fn csv(dir: &Path, name: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join(format!("{name}.csv")))
        .unwrap_or_else(|e| panic!("{name}.csv: {e}"));
    let rows: Vec<Vec<String>> = text.lines().map(split_csv_line).collect();
    assert!(rows.len() >= 2, "{name}.csv has no data rows");
    let width = rows[0].len();
    for r in &rows {
        assert_eq!(r.len(), width, "{name}.csv row {r:?}");
    }
    rows
}

/// One CSV line (RFC 4180 quoting, no line breaks inside fields) into its fields.
fn split_csv_line(line: &str) -> Vec<String> {
    let (mut fields, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    fields.push(field);
    fields
}

fn column(rows: &[Vec<String>], name: &str) -> usize {
    rows[0]
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name:?} in {:?}", rows[0]))
}

/// The leading number of a cell such as "0.123 (1 run)".
fn number(cell: &str) -> f64 {
    cell.split_whitespace()
        .next()
        .and_then(|v| v.trim_end_matches('×').parse().ok())
        .unwrap_or_else(|| panic!("no number in {cell:?}"))
}

#[test]
fn tiny_benchmark_writes_a_complete_report() {
    let dir = common::tempdir();
    let out = dir.path().join("report");
    let cache = dir.path().join("cache");
    let run = common::run(&[
        "bench",
        "--size",
        "tiny",
        "--trade-image",
        "40x36",
        "--headline-image",
        "32x24",
        "--out",
        out.to_str().unwrap(),
        "--cache",
        cache.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");

    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for heading in [
        "Hierarchy build",
        "Points per embedding",
        "Index construction",
        "Frame time per scale",
        "Speed–accuracy trade",
        "Preprocessing against voxel count",
        "threads: ",
        "machine: ",
    ] {
        assert!(report.contains(heading), "report lacks {heading:?}");
    }
    for chart in ["points", "index", "frames", "trade", "scaling"] {
        let img = image::open(out.join(format!("{chart}.png")))
            .unwrap_or_else(|e| panic!("{chart}.png: {e}"))
            .to_rgb8();
        let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(inked > 2000, "{chart}.png is nearly blank ({inked} pixels)");
        assert!(report.contains(&format!("({chart}.png)")));
    }

    // Hierarchy: positive stage times, a total, and a memory reading.
    let h = csv(&out, "hierarchy");
    let total = h.iter().find(|r| r[0] == "total").expect("total row");
    assert!(number(&total[1]) > 0.0);
    assert!(number(&total[2]) > 0.0, "peak memory {total:?}");

    // Points: the flat baseline has every voxel (20³) and levels shrink.
    let e = csv(&out, "embeddings");
    let points: Vec<f64> = e[1..].iter().map(|r| number(&r[1])).collect();
    assert_eq!(points[0], 8000.0, "{e:?}");
    assert!(points.windows(2).all(|w| w[1] < w[0]), "{points:?}");

    // Index: every level's maps say how they were searched (brute force at this size).
    let i = csv(&out, "index");
    let search = column(&i, "maps search");
    assert_eq!(i[1][search], "—", "the flat baseline has no maps: {i:?}");
    assert!(i[2..].iter().all(|r| r[search] == "exact"), "{i:?}");
    // ... how long each stage took, and how long their cached copy takes to load.
    let (stages, load) = (
        column(&i, "maps stages (s): chain / graphs / nearest"),
        column(&i, "maps cached load (s)"),
    );
    let positions = column(&i, "2D-position maps from the stored chain (s)");
    assert_eq!((i[1][stages].as_str(), i[1][load].as_str()), ("—", "—"));
    assert_eq!(i[1][positions], "—");
    for r in &i[2..] {
        let parts: Vec<f64> = r[stages].split(" / ").map(number).collect();
        assert_eq!(parts.len(), 3, "{r:?}");
        assert!(parts.iter().all(|&t| t >= 0.0), "{r:?}");
        assert!(number(&r[load]) >= 0.0, "{r:?}");
        // "S (N voxels without a chain)": brute force answers them at this size.
        let seconds = r[positions].split(' ').next().map(number).unwrap();
        assert!(seconds >= 0.0, "{r:?}");
        assert!(r[positions].contains("voxels without a chain"), "{r:?}");
    }
    assert!(
        std::fs::read_dir(&out).unwrap().all(|e| {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            !name.starts_with("maps-") && !name.starts_with("chain-")
        }),
        "the cached copies are removed"
    );
    assert!(
        report.contains("40×36 pixels"),
        "trade frames at --trade-image"
    );

    // Trade: exact is identical to itself; every full-data agreement is a share; the
    // cell backend agrees with exact on most samples; position mode is fastest.
    let t = csv(&out, "trade");
    let (mode, backend, agree, vs_exact) = (
        column(&t, "mode"),
        column(&t, "backend"),
        column(&t, "sample agreement vs exact"),
        column(&t, "PSNR vs exact (dB)"),
    );
    let exact: Vec<&Vec<String>> = t.iter().filter(|r| r[backend] == "exact").collect();
    assert_eq!(exact.len(), 3, "one exact row per level: {t:?}");
    assert!(exact.iter().all(|r| r[vs_exact].starts_with('∞')));
    for r in t[1..]
        .iter()
        .filter(|r| r[mode] == "full" && r[agree] != "—")
    {
        let a = number(&r[agree]);
        assert!((0.0..=1.0).contains(&a), "{r:?}");
    }
    let cell: Vec<f64> = t
        .iter()
        .filter(|r| r[backend].starts_with("cell beam"))
        .map(|r| number(&r[agree]))
        .collect();
    assert_eq!(cell.len(), 6, "beams 8 and 24 on three levels: {t:?}");
    assert!(cell.iter().all(|&a| a > 0.9), "cell agreement {cell:?}");
    // cell-list alone and with descents of 1 and 4 on three levels; a descent starts from
    // the list, so it agrees at least as often.
    let agreement_of = |name: &str| -> Vec<f64> {
        t.iter()
            .filter(|r| r[backend] == name)
            .map(|r| number(&r[agree]))
            .collect()
    };
    let (list, descent) = (
        agreement_of("cell-list"),
        agreement_of("cell-list descent 4"),
    );
    assert_eq!((list.len(), descent.len()), (3, 3), "{t:?}");
    assert_eq!(agreement_of("cell-list descent 1").len(), 3, "{t:?}");
    assert!(
        list.iter().zip(&descent).all(|(l, d)| d >= l),
        "list {list:?} vs descent {descent:?}"
    );
    let lists = column(&i, "cell lists (s, mean landmarks per list)");
    assert!(i[2..].iter().all(|r| r[lists] != "—"), "{i:?}");

    // The thesis's timing at --headline-image: the cell-list variants, cell at the first
    // beam and position mode at every scale that has them (the flat one: position only).
    let hl = csv(&out, "headline");
    let (pixels, samples) = (column(&hl, "pixels"), column(&hl, "samples"));
    assert_eq!(hl.len(), 1 + 1 + 3 * 5, "{hl:?}");
    assert!(hl[1..].iter().all(|r| r[pixels] == "32×24"), "{hl:?}");
    assert!(hl[1..].iter().all(|r| number(&r[samples]) > 0.0), "{hl:?}");

    // Scaling: three sizes and a fitted exponent per stage.
    let s = csv(&out, "scaling");
    assert_eq!(s.len(), 1 + 3 + 1, "{s:?}");
    let fit = s.last().unwrap();
    assert_eq!(fit[0], "fitted exponent");
    assert!(fit[1].starts_with("e = "), "{fit:?}");
}

#[test]
fn bad_benchmark_options_fail_cleanly() {
    let dir = common::tempdir();
    let out = dir.path().join("r");
    let o = out.to_str().unwrap();
    common::assert_clean_failure(
        &common::run(&["bench", "--size", "tiny", "--runs", "0", "--out", o]),
        "--runs must be at least 1",
    );
    common::assert_clean_failure(
        &common::run(&["bench", "--size", "tiny", "--ef", "0", "--out", o]),
        "--ef",
    );
    common::assert_clean_failure(
        &common::run(&["bench", "--size", "tiny", "--cell-beam", "65", "--out", o]),
        "--cell-beam values must lie in 1..=64",
    );
    common::assert_clean_failure(
        &common::run(&["bench", "--size", "tiny", "--scaling", "big", "--out", o]),
        "--scaling takes cube edges",
    );
    common::assert_clean_failure(
        &common::run(&[
            "bench",
            "--size",
            "tiny",
            "--cell-list-beam",
            "0,70",
            "--out",
            o,
        ]),
        "--cell-list-beam takes list lengths 0..=64",
    );
    common::assert_clean_failure(
        &common::run(&["bench", "--size", "tiny", "--scales", "1,9", "--out", o]),
        "--scales 9: the hierarchy is built with at most",
    );
}

/// The tiny benchmark of the flat scale alone with `--flat MODE`: its temporary folder (kept
/// alive by the caller) and report folder. The flat baseline is never embedded in these modes.
fn flat_scale_only(mode: &str) -> (common::TempDir, std::path::PathBuf) {
    let dir = common::tempdir();
    let out = dir.path().join("report");
    let cache = dir.path().join("cache");
    let run = common::run(&[
        "bench",
        "--size",
        "tiny",
        "--flat",
        mode,
        "--scales",
        "0",
        "--scaling",
        "none",
        "--out",
        out.to_str().unwrap(),
        "--cache",
        cache.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(!stderr.contains("embedding scale 0"), "{stderr}");
    (dir, out)
}

#[test]
fn flat_index_measures_the_baseline_without_its_embedding() {
    let (_dir, out) = flat_scale_only("index");

    let e = csv(&out, "embeddings");
    let flat = e.iter().find(|r| r[0].starts_with("0 ")).expect("flat row");
    assert!(flat[3].contains("--flat index"), "{flat:?}");
    // --scales 0 embeds no level.
    let levels: Vec<&Vec<String>> = e[1..]
        .iter()
        .filter(|r| r[0].starts_with("level"))
        .collect();
    assert!(!levels.is_empty());
    assert!(levels.iter().all(|r| r[3] == "not run (--scales)"), "{e:?}");
    // Its index is timed, and only the full-data hnsw frames render it.
    let i = csv(&out, "index");
    assert_eq!(i.len(), 2, "only the flat scale: {i:?}");
    assert_eq!(i[1][0], "flat t-SNE");
    assert!(number(&i[1][column(&i, "HNSW over the points (s)")]) > 0.0);
    let f = csv(&out, "frames");
    let (mode, backend) = (column(&f, "mode"), column(&f, "backend"));
    assert!(f.len() > 1);
    assert!(f[1..]
        .iter()
        .all(|r| r[0] == "flat t-SNE" && r[mode] == "full" && r[backend].starts_with("hnsw ef")));
    // No level, so no exact reference: no trade chart, and the report does not link one.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(!out.join("trade.png").exists() && !report.contains("(trade.png)"));
    assert!(report.contains("(frames.png)"));
}

#[test]
fn flat_graph_searches_the_baseline_over_the_knn_graph_without_an_index() {
    let (_dir, out) = flat_scale_only("graph");

    // No HNSW index; the maps are the kNN graph's.
    let i = csv(&out, "index");
    assert_eq!(i.len(), 2, "only the flat scale: {i:?}");
    assert!(i[1][column(&i, "HNSW over the points (s)")].contains("not built"));
    assert!(i[1][column(&i, "maps search")].contains("kNN graph"));
    let f = csv(&out, "frames");
    let backend = column(&f, "backend");
    assert!(f.len() > 1);
    assert!(f[1..]
        .iter()
        .all(|r| r[0] == "flat t-SNE"
            && (r[backend] == "exact" || r[backend].starts_with("cell beam"))));
    assert!(f[1..].iter().any(|r| r[backend].starts_with("cell beam")));
    // Brute force over every voxel is the reference; the graph search comes close to it.
    let t = csv(&out, "trade");
    let (b, agree) = (
        column(&t, "backend"),
        column(&t, "sample agreement vs exact"),
    );
    let share = |name: &str| {
        let row = t[1..]
            .iter()
            .find(|r| r[0] == "flat t-SNE" && r[b] == name)
            .unwrap_or_else(|| panic!("no {name} row in {t:?}"));
        number(&row[agree])
    };
    assert_eq!(share("exact"), 1.0);
    let searched = share("cell beam 8");
    assert!((0.9..=1.0).contains(&searched), "cell beam 8: {searched}");
    assert!(out.join("trade.png").exists());
}

#[test]
fn cell_exact_rows_agree_with_exact_and_report_their_sets() {
    let dir = common::tempdir();
    let out = dir.path().join("report");
    let run = common::run(&[
        "bench",
        "--size",
        "tiny",
        "--cell-exact",
        "--scales",
        "2",
        "--sections",
        "hierarchy,rendering",
        "--scaling",
        "none",
        "--image",
        "24x24",
        "--out",
        out.to_str().unwrap(),
        "--cache",
        dir.path().join("cache").to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let f = csv(&out, "cell_exact_frames");
    let (frame, agree, differ) = (
        column(&f, "frame"),
        column(&f, "sample agreement vs exact"),
        column(&f, "pixels differing from exact"),
    );
    let frames: Vec<&str> = f[1..].iter().map(|r| r[frame].as_str()).collect();
    assert_eq!(
        frames,
        [
            "empty TF, first frame",
            "empty TF, sets built",
            "labels TF, skipping",
            "labels TF, recorded",
            "random TF, recorded"
        ]
    );
    assert!(f[1..].iter().all(|r| r[0] == "level 2"));
    // Exact by construction, under the TF that hides wrong answers and the one that shows
    // every one.
    for row in &f[4..] {
        assert_eq!(number(&row[agree]), 1.0, "{row:?}");
        assert_eq!(number(&row[differ]), 0.0, "{row:?}");
    }
    let s = csv(&out, "cell_exact_sets");
    assert_eq!(s.len(), 2, "{s:?}");
    let row = &s[1];
    let landmarks = number(&row[column(&s, "landmarks")]);
    let built = number(&row[column(&s, "sets built")]);
    let mean = number(&row[column(&s, "mean length")]);
    assert!(built > 0.0, "{row:?}");
    assert!((1.0..=landmarks).contains(&mean), "{row:?}");
    let showing: Vec<f64> = row[column(&s, "sets showing under the labels TF")]
        .split(" of ")
        .map(number)
        .collect();
    assert_eq!(showing[1], built, "{row:?}");
    assert!(showing[0] <= built, "{row:?}");
    // The tree backend, exact too, joins the trade's rows.
    let t = csv(&out, "trade");
    let (backend, agree) = (
        column(&t, "backend"),
        column(&t, "sample agreement vs exact"),
    );
    let tree: Vec<&Vec<String>> = t[1..].iter().filter(|r| r[backend] == "tree").collect();
    assert_eq!(tree.len(), 1, "{t:?}");
    assert_eq!(number(&tree[0][agree]), 1.0, "{:?}", tree[0]);
}

#[test]
fn flat_graph_uses_a_cached_flat_embedding_for_position_mode() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let bench = |flat: &str, sections: &str, out: &str| {
        let run = common::run(&[
            "bench",
            "--size",
            "tiny",
            "--flat",
            flat,
            "--scales",
            "0",
            "--sections",
            sections,
            "--scaling",
            "none",
            "--image",
            "16x16",
            "--out",
            dir.path().join(out).to_str().unwrap(),
            "--cache",
            cache.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&run.stderr).to_string();
        assert!(run.status.success(), "{stderr}");
        stderr
    };
    // Without a cached flat embedding, --flat graph computes none and has no position row.
    let stderr = bench("graph", "embeddings,rendering", "before");
    assert!(!stderr.contains("embedding scale 0"), "{stderr}");
    let f = csv(&dir.path().join("before"), "frames");
    assert!(
        f[1..].iter().all(|r| r[column(&f, "mode")] == "full"),
        "{f:?}"
    );
    // --flat on embeds it (and caches it); --flat graph then loads it, still computing none.
    bench("on", "embeddings", "embed");
    let stderr = bench("graph", "embeddings,rendering", "after");
    assert!(!stderr.contains("embedding scale 0"), "{stderr}");
    let out = dir.path().join("after");
    let e = csv(&out, "embeddings");
    let flat = e.iter().find(|r| r[0].starts_with("0 ")).expect("flat row");
    assert_eq!(flat[3], "cached", "{e:?}");
    let f = csv(&out, "frames");
    assert!(
        f[1..]
            .iter()
            .any(|r| r[0] == "flat t-SNE" && r[column(&f, "mode")] == "position"),
        "{f:?}"
    );
    let t = csv(&out, "trade");
    assert!(
        t[1..].iter().any(|r| r[column(&t, "mode")] == "position"),
        "{t:?}"
    );
}
