//! The embeddings section: t-SNE of every level (and the flat baseline), the points per
//! embedding and their chart.

use super::util::{scale_name, secs};
use super::{Chart, FlatArg, Plan};
use crate::cli::preprocess::load_or_embed;
use crate::cli::progress::Bars;
use crate::pipeline::{cached_embedding, Loaded};
use crate::report::{chart, Table};
use crate::volume::Volume;
use anyhow::Result;

/// An embedding per scale (0 = the flat baseline; `None` where not embedded).
pub(super) type Embeddings = Vec<Option<Vec<[f32; 2]>>>;

/// Embeds every scale (cached between runs of the benchmark; their time is reported when
/// built) when the section runs, and writes the "embeddings" table and the points chart.
// Scales index the hierarchy, its levels and the embeddings alike.
#[allow(clippy::needless_range_loop)]
pub(super) fn section(
    plan: &Plan,
    volume: &Volume,
    loaded: &Loaded,
    flat: bool,
) -> Result<(Embeddings, Table, Chart)> {
    let (args, embed) = (plan.args, plan.embed);
    let hierarchy = &loaded.hierarchy;
    let levels = hierarchy.levels.len();
    let voxels = volume.voxel_count();
    let wanted = |scale: usize| args.scales.as_ref().is_none_or(|s| s.contains(&scale));
    let row = |scale: usize, seconds: String| {
        let points = hierarchy.points(scale);
        vec![
            if scale == 0 {
                "0 (flat t-SNE)".into()
            } else {
                format!("level {scale}")
            },
            points.to_string(),
            format!("{:.4}", points as f64 / voxels as f64),
            seconds,
        ]
    };
    let mut t = Table::new(
        "embeddings",
        "Points per embedding and embedding time (Fig 5.4 right)",
        &["scale", "points", "share of voxels", "t-SNE seconds"],
    );
    t.note = "Scale 0 is the flat t-SNE baseline over every voxel. t-SNE seconds are those of \
              this run, or 'cached' when an earlier run's embedding was loaded."
        .into();
    let mut embeddings: Embeddings = vec![None; levels + 1];
    let flat_embedding = flat && matches!(args.flat, FlatArg::On | FlatArg::Auto);
    // `--flat index` and `graph` never compute the flat t-SNE (hours at millions of voxels)
    // but use one that an earlier run cached, for the flat baseline's position-mode rows.
    let flat_cached = flat && !flat_embedding && embed && wanted(0);
    let cached = if flat_cached {
        cached_embedding(loaded, 0, &plan.tsne, &Bars::default())
    } else {
        None
    };
    let flat_was_cached = cached.is_some();
    if let Some(e) = cached {
        embeddings[0] = Some(e.embedding.positions);
        t.push(row(0, "cached".into()));
    }
    for scale in (if flat_embedding { 0 } else { 1 })..=levels {
        if !embed {
            break;
        }
        if !wanted(scale) {
            t.push(row(scale, "not run (--scales)".into()));
            continue;
        }
        eprintln!("bench: embedding scale {scale}");
        let e = load_or_embed(volume, loaded, scale, &plan.tsne)?;
        let seconds = e
            .built_seconds
            .map_or("cached".into(), |s| secs(s.affinities + s.optimisation));
        embeddings[scale] = Some(e.embedding.positions);
        t.push(row(scale, seconds));
    }
    if !embed {
        t.note = "Embeddings were not part of this run (--sections); points per scale only.".into();
        for scale in 0..=levels {
            t.push(vec![
                scale_name(scale),
                hierarchy.points(scale).to_string(),
                format!("{:.4}", hierarchy.points(scale) as f64 / voxels as f64),
                "not run".into(),
            ]);
        }
    } else if !flat_embedding && !flat_was_cached {
        t.push(vec![
            "0 (flat t-SNE)".into(),
            voxels.to_string(),
            "1".into(),
            if flat && !wanted(0) {
                "not run (--scales)".into()
            } else if flat {
                "not run (--flat index or graph computes no flat t-SNE, and none was cached)".into()
            } else {
                "not run (--flat off, or auto above 300,000 voxels)".into()
            },
        ]);
    }
    let points_chart = (
        "points.png".into(),
        "Points per embedding (log scale)".into(),
    );
    chart::bars(
        &args.out.join("points.png"),
        "Points per embedding",
        "points",
        &(0..=levels)
            .map(|s| (scale_name(s), hierarchy.points(s) as f64))
            .collect::<Vec<_>>(),
    )?;
    Ok((embeddings, t, points_chart))
}
