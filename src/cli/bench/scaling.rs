//! The scaling section: fresh hierarchy builds at smaller sizes, the benchmark's own build as
//! the last point, and the growth exponents fitted to them.

use super::hierarchy::{timed_build, TimedBuild, GROUPS};
use super::util::{gib, phantom, secs};
use super::{Chart, Plan};
use crate::report::{chart, power_law, PowerLaw, Table};
use anyhow::Result;

/// A timed build of each smaller cube of the study (without its hierarchy), smallest first;
/// none without the section.
pub(super) fn builds(plan: &Plan) -> Result<Vec<TimedBuild>> {
    let args = plan.args;
    let mut builds = Vec::new();
    for &edge in &plan.scaling {
        eprintln!("bench: scaling: hierarchy of {edge}³");
        let v = phantom([edge; 3], args.channels, args.seed)?;
        let mut b = timed_build(&v, &plan.params, &args.hierarchy.store().dir)?;
        b.hierarchy = None;
        builds.push(b);
    }
    Ok(builds)
}

/// The "scaling" table over `builds` and `main_build`, with a fitted exponent per stage, and
/// its chart; none without the section.
pub(super) fn section(
    plan: &Plan,
    builds: &[TimedBuild],
    main_build: Option<&TimedBuild>,
) -> Result<Option<(Table, Chart)>> {
    if plan.scaling.is_empty() {
        return Ok(None);
    }
    let mut all: Vec<&TimedBuild> = builds.iter().collect();
    all.extend(main_build);
    all.sort_by_key(|b| b.voxels);
    let mut t = Table::new(
        "scaling",
        "Preprocessing against voxel count",
        &[
            "voxels",
            "kNN graph (s)",
            "Markov chain (s)",
            "landmark walks (s)",
            "influence + transition (s)",
            "total (s)",
            "peak memory above the build's start (GiB)",
            "kNN recall",
        ],
    );
    t.note = "One fresh build per size (phantom, same parameters). The last row of fits is \
              t ∝ voxels^e by least squares in log–log space, with R²; predict a volume of \
              n voxels as t(n) = t(n₀)·(n/n₀)^e."
        .into();
    for b in &all {
        let mut row = vec![b.voxels.to_string()];
        row.extend(b.group_seconds.iter().map(|&s| secs(s)));
        row.push(secs(b.total_seconds));
        row.push(gib(b.peak_above_start()));
        row.push(format!("{:.3}", b.recall));
        t.push(row);
    }
    let fit = |f: &dyn Fn(&TimedBuild) -> f64| {
        power_law(
            &all.iter()
                .map(|b| (b.voxels as f64, f(b)))
                .collect::<Vec<_>>(),
        )
    };
    let describe = |p: Option<PowerLaw>| {
        p.map_or("—".into(), |p| {
            format!("e = {:.2} (R² {:.3})", p.exponent, p.r_squared)
        })
    };
    let mut row = vec!["fitted exponent".into()];
    for g in 0..4 {
        row.push(describe(fit(&|b| b.group_seconds[g])));
    }
    row.push(describe(fit(&|b| b.total_seconds)));
    row.push(describe(fit(&|b| b.peak_above_start().unwrap_or(0) as f64)));
    t.push(row);
    let series: Vec<(String, Vec<(f64, f64)>)> = (0..4)
        .map(|g| {
            (
                GROUPS[g].to_string(),
                all.iter()
                    .map(|b| (b.voxels as f64, b.group_seconds[g]))
                    .collect(),
            )
        })
        .chain(std::iter::once((
            "total".to_string(),
            all.iter()
                .map(|b| (b.voxels as f64, b.total_seconds))
                .collect(),
        )))
        .collect();
    chart::scaling(
        &plan.args.out.join("scaling.png"),
        "Preprocessing time against voxel count",
        "voxels",
        "seconds",
        &series,
    )?;
    let scaling_chart = (
        "scaling.png".into(),
        "Preprocessing seconds per stage against voxels, fits dashed".into(),
    );
    Ok(Some((t, scaling_chart)))
}
