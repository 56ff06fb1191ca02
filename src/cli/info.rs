//! `hsne-volume info`.

use super::DataArgs;
use anyhow::Result;

/// Arguments of `info`.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Print JSON with the keys dims, voxels (modelled: the foreground's when masked),
    /// grid_voxels, masked, channels, spacing, spacing_unit, channel_names, ranges, labelled.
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
            "grid_voxels": volume.grid_voxel_count(),
            "masked": volume.foreground().is_some(),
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
    println!(
        "spacing   {} × {} × {} ({:?})",
        s[0],
        s[1],
        s[2],
        volume.spacing_unit()
    );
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
