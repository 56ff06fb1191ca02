//! `hsne-volume info`.

use super::DataArgs;
use crate::volume::labels::label_counts;
use crate::volume::Volume;
use anyhow::Result;

/// Arguments of `info`.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Print JSON with the keys dims, voxels (modelled: the foreground's when masked),
    /// grid_voxels, masked, channels, spacing, spacing_unit, channel_names, ranges, labelled,
    /// and on labelled data background_label and labels (every label present: label,
    /// voxels, name or null).
    #[arg(long)]
    json: bool,
}

/// Labels listed in the text output; `--json` lists all.
const LISTED_LABELS: usize = 64;

/// Runs `info`: ranges are of the values as stored (after NIfTI scaling), not normalised.
pub fn run(args: &InfoArgs) -> Result<()> {
    let volume = args.data.load_raw()?;
    let ranges = volume.channel_ranges();
    let counts = volume.labels().map(label_counts);
    let table = volume.label_table();
    if args.json {
        let mut doc = serde_json::json!({
            "dims": volume.dims(),
            "voxels": volume.voxel_count(),
            "grid_voxels": volume.grid_voxel_count(),
            "masked": volume.foreground().is_some(),
            "channels": volume.channel_count(),
            "spacing": volume.spacing(),
            "spacing_unit": volume.spacing_unit(),
            "channel_names": volume.channel_names(),
            "ranges": ranges,
            "labelled": volume.labels().is_some(),
        });
        if let Some(counts) = &counts {
            let labels: Vec<_> = counts
                .iter()
                .map(|&(l, n)| serde_json::json!({"label": l, "voxels": n, "name": table.name(l)}))
                .collect();
            doc["background_label"] = serde_json::json!(table.background());
            doc["labels"] = serde_json::json!(labels);
        }
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    let [x, y, z] = volume.dims();
    let s = volume.spacing();
    println!("dims      {x} × {y} × {z}");
    if volume.foreground().is_some() {
        println!(
            "voxels    {} modelled of {} (masked)",
            volume.voxel_count(),
            volume.grid_voxel_count()
        );
    } else {
        println!("voxels    {}", volume.voxel_count());
    }
    println!("channels  {}", volume.channel_count());
    // "0.5 × 0.5 × 2 µm"; a unitless spacing has no unit after it.
    let unit = volume.spacing_unit().symbol();
    let spacing = format!("{} × {} × {} {unit}", s[0], s[1], s[2]);
    println!("spacing   {}", spacing.trim_end());
    match &counts {
        Some(counts) => println!(
            "labels    {} present, background {}",
            counts.len(),
            table
                .background()
                .map_or_else(|| "none".to_string(), |b| b.to_string())
        ),
        None => println!("labels    no"),
    }
    println!("{:>4}  {:<24} {:>14} {:>14}", "#", "channel", "min", "max");
    for (c, (name, [lo, hi])) in volume.channel_names().iter().zip(&ranges).enumerate() {
        println!("{c:>4}  {name:<24} {lo:>14.6} {hi:>14.6}");
    }
    if let Some(counts) = &counts {
        print_labels(&volume, counts);
    }
    Ok(())
}

/// The labels present, with their voxel counts and names, at most [`LISTED_LABELS`]; the
/// background label is marked `*`.
fn print_labels(volume: &Volume, counts: &[(u32, usize)]) {
    let table = volume.label_table();
    println!("{:>10}  {:>12}  name", "label", "voxels");
    for &(l, n) in counts.iter().take(LISTED_LABELS) {
        let mark = if table.background() == Some(l) {
            '*'
        } else {
            ' '
        };
        let name = table.name(l).unwrap_or("");
        println!("{l:>10}{mark} {n:>12}  {name}");
    }
    if counts.len() > LISTED_LABELS {
        println!(
            "… and {} more labels (info --json lists them all)",
            counts.len() - LISTED_LABELS
        );
    }
    if let Some(b) = table.background() {
        println!("* background (transparent): label {b}");
    }
}
