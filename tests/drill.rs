//! Drill-down: a selection of level s's landmarks opens the level s − 1 landmarks it
//! influences as a new embedding.

use hsne_volume::dr::drill::{drill_down, influenced_landmarks, DrillError};
use hsne_volume::dr::tsne::TsneParams;
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;

#[test]
fn drilling_into_one_class_keeps_to_that_class() {
    let mut v = generate(&PhantomParams {
        dims: [16, 16, 16],
        channels: 12,
        seed: 4,
    })
    .unwrap();
    v.normalise(Normalisation::MinMax);
    let mut hp = HierarchyParams::default();
    hp.knn.k = 30;
    hp.hsne.scales = 3;
    let (h, _) = build_hierarchy(
        v.attributes_slice(),
        v.channel_count(),
        Some(v.dims()),
        &hp,
        &NoProgress,
    )
    .unwrap();
    assert!(
        h.levels.len() >= 2,
        "the 16³ phantom needs two landmark levels"
    );
    let labels = v.labels().unwrap();
    let own =
        |level: usize, l: u32| labels[h.levels[level - 1].original_voxel[l as usize] as usize];
    // Select every level-2 landmark of the most common non-background class.
    let mut counts = std::collections::HashMap::new();
    for l in 0..h.levels[1].len() as u32 {
        *counts.entry(own(2, l)).or_insert(0usize) += 1;
    }
    let (&class, _) = counts
        .iter()
        .filter(|(c, _)| **c != 0)
        .max_by_key(|(c, n)| (**n, std::cmp::Reverse(**c)))
        .unwrap();
    let selected: Vec<u32> = (0..h.levels[1].len() as u32)
        .filter(|&l| own(2, l) == class)
        .collect();
    let params = TsneParams {
        exaggeration_iterations: 50,
        iterations: 100,
        ..TsneParams::default()
    };
    let d = drill_down(&h, v.attributes_slice(), 2, &selected, &params, &NoProgress).unwrap();
    assert_eq!(d.level, 1);
    assert_eq!(d.embedding.positions.len(), d.landmarks.len());
    assert!(d.landmarks.windows(2).all(|w| w[0] < w[1]));
    assert!(
        d.landmarks.len() > selected.len(),
        "a finer level has more landmarks"
    );
    assert!(
        d.landmarks.len() < h.levels[0].len(),
        "only part of level 1"
    );
    let same = d.landmarks.iter().filter(|&&l| own(1, l) == class).count();
    let purity = same as f64 / d.landmarks.len() as f64;
    eprintln!(
        "drill-down: {} of {} level-2 landmarks (class {class}) open {} of {} level-1 landmarks, \
         {:.1} % of them of that class",
        selected.len(),
        h.levels[1].len(),
        d.landmarks.len(),
        h.levels[0].len(),
        100.0 * purity
    );
    assert!(purity > 0.9, "purity {purity}");
    assert!(d
        .embedding
        .positions
        .iter()
        .all(|p| p[0].is_finite() && p[1].is_finite()));
    // Deterministic.
    let again = drill_down(&h, v.attributes_slice(), 2, &selected, &params, &NoProgress).unwrap();
    assert_eq!(again.landmarks, d.landmarks);
    assert_eq!(again.embedding.positions, d.embedding.positions);
    // Errors name the problem.
    assert!(matches!(
        influenced_landmarks(&h, 1, &selected),
        Err(DrillError::NoLevelBelow { .. })
    ));
    assert!(matches!(
        influenced_landmarks(&h, 9, &selected),
        Err(DrillError::NoLevelBelow { .. })
    ));
    assert!(matches!(
        influenced_landmarks(&h, 2, &[]),
        Err(DrillError::EmptySelection { .. })
    ));
    assert!(matches!(
        influenced_landmarks(&h, 2, &[u32::MAX]),
        Err(DrillError::EmptySelection { .. })
    ));
}
