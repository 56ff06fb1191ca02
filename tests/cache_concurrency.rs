//! One cache folder used by several writers at once, and by a writer that dies mid-write: no
//! save fails for it, and no later run trusts a file that is not whole.

mod common;

use hsne_volume::dr::cache::{self, CacheError};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// The files in `dir`, by name.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn concurrent_saves_of_one_key_all_succeed_and_readers_never_see_a_partial_file() {
    let h = common::phantom_hierarchy([10, 9, 8], 4, 12);
    let dir = common::tempdir();
    let path = cache::path_for(dir.path(), 99);
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        let writers: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    (0..25)
                        .filter_map(|_| cache::save(&h, 99, &path).err())
                        .map(|e| e.to_string())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        let reader = s.spawn(|| {
            let mut bad = Vec::new();
            let mut loaded = 0;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                match cache::load(&path, 99) {
                    Ok(got) => {
                        assert!(got == h, "a load returned another hierarchy");
                        loaded += 1;
                    }
                    Err(CacheError::Missing(_)) => {}
                    Err(e) => bad.push(e.to_string()),
                }
            }
            (bad, loaded)
        });
        let failed: Vec<String> = writers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect();
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let (bad, loaded) = reader.join().unwrap();
        assert!(failed.is_empty(), "saves failed: {failed:?}");
        assert!(bad.is_empty(), "a reader saw a partial file: {bad:?}");
        eprintln!("{loaded} whole loads while 4 writers saved 25 times each");
    });
    assert_eq!(cache::load(&path, 99).unwrap(), h);
    // Every writer renamed its own temporary file: nothing else is left.
    assert_eq!(
        names(dir.path()),
        vec![path.file_name().unwrap().to_string_lossy().into_owned()]
    );
}

#[test]
fn concurrent_embedding_saves_all_succeed() {
    use hsne_volume::dr::tsne::{Embedding, Repulsion, TsneParams};
    let e = Embedding {
        positions: (0..500).map(|i| [i as f32, -(i as f32) * 0.5]).collect(),
        kl_divergence: 0.75,
        kl_trace: vec![(50, 1.5), (100, 0.75)],
        repulsion: Repulsion::BarnesHut,
        iterations: 100,
    };
    let params = TsneParams::default();
    let dir = common::tempdir();
    let key = cache::embedding_key(7, 1, &params);
    let path = cache::embedding_path_for(dir.path(), 1, key);
    let failed: Vec<String> = std::thread::scope(|s| {
        let writers: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    (0..25)
                        .filter_map(|_| cache::save_embedding(&e, &params, key, &path).err())
                        .map(|e| e.to_string())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        writers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    assert!(failed.is_empty(), "saves failed: {failed:?}");
    assert_eq!(cache::load_embedding(&path, key).unwrap(), e);
    assert_eq!(names(dir.path()).len(), 1, "{:?}", names(dir.path()));
}

/// `preprocess` of a small phantom into `cache`, building the hierarchy only.
fn preprocess_args(cache: &Path) -> Vec<String> {
    [
        "preprocess",
        "phantom",
        "--dims",
        "14,12,10",
        "--channels",
        "5",
        "--knn",
        "15",
        "--no-embed",
        "--json",
        "--cache",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([cache.to_str().unwrap().to_string()])
    .collect()
}

fn spawn(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts")
}

/// The JSON summary of a finished `preprocess --json`, after checking that it succeeded.
fn summary(out: &std::process::Output) -> Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The levels of a summary without their build times, which a loaded hierarchy lacks.
fn levels_without_times(j: &Value) -> Value {
    let mut levels = j["levels"].clone();
    for l in levels.as_array_mut().unwrap() {
        l["seconds"] = Value::Null;
    }
    levels
}

#[test]
fn two_preprocess_runs_at_once_both_succeed_and_a_third_loads_their_cache() {
    for round in 0..3 {
        let dir = common::tempdir();
        let args = preprocess_args(dir.path());
        let (a, b) = (spawn(&args), spawn(&args));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let (a, b) = (summary(&a), summary(&b));
        assert_eq!(a["cached"], false, "round {round}");
        assert_eq!(levels_without_times(&a), levels_without_times(&b));
        let third = common::run(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let stderr = String::from_utf8_lossy(&third.stderr).into_owned();
        let c = summary(&third);
        assert_eq!(c["cached"], true, "round {round}: {stderr}");
        assert!(!stderr.contains("warning"), "{stderr}");
        assert_eq!(c["cache_file"], a["cache_file"]);
        assert_eq!(levels_without_times(&c), levels_without_times(&a));
        // Only the hierarchy and one chain per level are left: each writer renamed its own
        // temporary files.
        let left = names(dir.path());
        let levels = a["levels"].as_array().unwrap().len() - 1;
        let count = |prefix: &str| left.iter().filter(|n| n.starts_with(prefix)).count();
        assert_eq!(count("hierarchy-"), 1, "{left:?}");
        assert_eq!(count("chain-level"), levels, "{left:?}");
        assert_eq!(left.len(), 1 + levels, "{left:?}");
        // The folder's one hierarchy, found by its name, with the key the name gives.
        let file = PathBuf::from(a["cache_file"].as_str().unwrap());
        let name = file.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            cache::hierarchies_in(dir.path()).unwrap(),
            vec![(file.clone(), key_of(name).unwrap())]
        );
        let loaded = hsne_volume::pipeline::hierarchy::load_cached_in(dir.path()).unwrap();
        assert_eq!((&loaded.path, loaded.key), (&file, key_of(name).unwrap()));
    }
}

#[test]
fn a_killed_writers_leftovers_are_ignored_or_rebuilt_with_a_warning() {
    let dir = common::tempdir();
    let args = preprocess_args(dir.path());
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let first = summary(&common::run(&argv));
    let file = PathBuf::from(first["cache_file"].as_str().unwrap());
    let whole = std::fs::read(&file).unwrap();
    let name = file.file_name().unwrap().to_string_lossy().into_owned();
    // What a writer killed mid-write could leave: a temporary file of any length (this
    // version's unique names and the fixed name older versions used), and, had it written in
    // place, a final file cut anywhere or filled with garbage.
    let leftovers = [
        dir.path().join(format!(
            ".partial-{}-4242-0-123456789",
            name.replace('.', "_")
        )),
        file.with_extension("partial"),
    ];
    let damaged: [Vec<u8>; 5] = [
        Vec::new(),
        whole[..10].to_vec(),
        whole[..whole.len() / 2].to_vec(),
        whole[..whole.len() - 1].to_vec(),
        whole
            .iter()
            .enumerate()
            .map(|(i, b)| b ^ (i as u8))
            .collect(),
    ];
    for (i, bytes) in damaged.iter().enumerate() {
        for t in &leftovers {
            std::fs::write(t, &whole[..whole.len() / 3]).unwrap();
        }
        std::fs::write(&file, bytes).unwrap();
        let out = common::run(&argv);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        let j = summary(&out);
        assert_eq!(j["cached"], false, "damage {i} was trusted: {stderr}");
        assert!(
            stderr.contains("warning") && stderr.contains("rebuilding"),
            "damage {i}: {stderr}"
        );
        assert_eq!(levels_without_times(&j), levels_without_times(&first));
        assert_eq!(std::fs::read(&file).unwrap(), whole, "damage {i}");
    }
    // Leftover temporary files beside a whole cache file change nothing.
    let out = common::run(&argv);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(summary(&out)["cached"], true, "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
}

/// The key a cache file's name carries.
fn key_of(name: &str) -> Option<u64> {
    let hex = name.strip_prefix("hierarchy-")?.strip_suffix(".hsne")?;
    u64::from_str_radix(hex, 16).ok()
}

#[test]
fn a_writer_killed_mid_write_leaves_no_file_that_a_later_run_trusts() {
    let dir = common::tempdir();
    let mut args = preprocess_args(dir.path());
    args[3] = "28,26,24".into();
    let reference = summary(&spawn(&args).wait_with_output().unwrap());
    let file = PathBuf::from(reference["cache_file"].as_str().unwrap());
    let whole = std::fs::read(&file).unwrap();
    let rounds = 4;
    let mut mid_write = 0;
    let mut checkpoints = 0;
    for round in 0..rounds {
        std::fs::remove_dir_all(dir.path()).unwrap();
        std::fs::create_dir_all(dir.path()).unwrap();
        // Kill (SIGKILL: no destructor, no cleanup) as soon as the temporary file appears,
        // that is, while a stage's checkpoint (even rounds) or the hierarchy (odd rounds) is
        // being written.
        let target = if round % 2 == 0 {
            ".partial-checkpoint-"
        } else {
            ".partial-hierarchy-"
        };
        let mut child = spawn(&args);
        let clock = Instant::now();
        while clock.elapsed().as_secs() < 60 {
            if names(dir.path()).iter().any(|n| n.starts_with(target)) {
                let _ = child.kill();
                break;
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
        }
        let _ = child.wait();
        for name in names(dir.path()) {
            if name.starts_with(".partial-") {
                mid_write += 1;
            } else if let Some(key) = key_of(&name) {
                // The rename came first: the file under the final name is whole.
                assert_eq!(std::fs::read(dir.path().join(&name)).unwrap(), whole);
                cache::load(&dir.path().join(&name), key).expect("a whole file loads");
            } else if name.starts_with("chain-level") && name.ends_with(".hsne") {
                // The run finished before the kill and chained every level: the chains are
                // written the same atomic way, and a later run checks them on load.
            } else if name.starts_with("checkpoint-") && name.ends_with(".hsck") {
                // A stage finished before the kill (the kill may also have come while a
                // stage's checkpoint was written): the later run below resumes from it and
                // must still give the reference hierarchy.
                checkpoints += 1;
            } else {
                panic!("unexpected file {name}");
            }
        }
        // A later run loads a whole file or builds anew; it never finds a damaged one.
        let out = spawn(&args).wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!stderr.contains("corrupt"), "round {round}: {stderr}");
        assert_eq!(
            levels_without_times(&summary(&out)),
            levels_without_times(&reference)
        );
        assert_eq!(std::fs::read(&file).unwrap(), whole);
    }
    eprintln!(
        "{mid_write} of {rounds} kills left a temporary file ({} bytes when whole); \
         {checkpoints} stage checkpoints were left for the next run",
        whole.len()
    );
}
