//! `hsne-volume info`.

use super::DataArgs;
use anyhow::Result;

/// Arguments of `info`.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Print JSON with the keys dims, voxels, channels, spacing, spacing_unit,
    /// channel_names, ranges.
    #[arg(long)]
    json: bool,
}

/// Runs `info`: ranges are of the values as stored (after NIfTI scaling), not normalised.
pub fn run(args: &InfoArgs) -> Result<()> {
    let volume = args.data.load_raw()?;
    let ranges = volume.channel_ranges();
    if args.json {
        let doc = serde_json::json!({
            "dims": volume.dims(),
            "voxels": volume.voxel_count(),
            "channels": volume.channel_count(),
            "spacing": volume.spacing(),
            "spacing_unit": volume.spacing_unit(),
            "channel_names": volume.channel_names(),
            "ranges": ranges,
            "labelled": volume.labels().is_some(),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    let [x, y, z] = volume.dims();
    let s = volume.spacing();
    println!("dims      {x} × {y} × {z}");
    println!("voxels    {}", volume.voxel_count());
    println!("channels  {}", volume.channel_count());
    // "0.5 × 0.5 × 2 µm"; a unitless spacing has no unit after it.
    let unit = volume.spacing_unit().symbol();
    let spacing = format!("{} × {} × {} {unit}", s[0], s[1], s[2]);
    println!("spacing   {}", spacing.trim_end());
    println!(
        "labels    {}",
        if volume.labels().is_some() {
            "yes"
        } else {
            "no"
        }
    );
    println!("{:>4}  {:<24} {:>14} {:>14}", "#", "channel", "min", "max");
    for (c, (name, [lo, hi])) in volume.channel_names().iter().zip(&ranges).enumerate() {
        println!("{c:>4}  {name:<24} {lo:>14.6} {hi:>14.6}");
    }
    Ok(())
}
