//! `hsne-volume phantom`.

use super::data::parse_dims;
use crate::volume::{nifti_io, phantom};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `phantom`.
#[derive(Debug, clap::Args)]
pub struct PhantomArgs {
    /// Output folder (created if missing); gets phantom_attributes.nii.gz,
    /// phantom_labels.nii.gz and phantom.json (parameters and class names).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Grid size X,Y,Z.
    #[arg(long, value_parser = parse_dims, default_value = "48,48,48")]
    dims: [usize; 3],
    /// Attributes per voxel.
    #[arg(long, default_value_t = phantom::PhantomParams::DEFAULT_CHANNELS)]
    channels: usize,
    /// Random seed.
    #[arg(long, default_value_t = phantom::PhantomParams::DEFAULT_SEED)]
    seed: u64,
}

/// Generates the phantom and writes it; nothing is written when generation fails.
pub fn run(args: &PhantomArgs) -> Result<()> {
    let params = phantom::PhantomParams {
        dims: args.dims,
        channels: args.channels,
        seed: args.seed,
    };
    let volume = phantom::generate(&params).context("generating the phantom")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let attributes = args.out.join("phantom_attributes.nii.gz");
    let labels = args.out.join("phantom_labels.nii.gz");
    let bar = indicatif::ProgressBar::new(2).with_message("writing NIfTI");
    nifti_io::write_attributes(&volume, &attributes)?;
    bar.inc(1);
    nifti_io::write_labels(
        &volume,
        volume.labels().expect("phantom is labelled"),
        &labels,
    )?;
    bar.finish_and_clear();
    let meta = serde_json::json!({
        "dims": params.dims,
        "channels": params.channels,
        "seed": params.seed,
        "classes": phantom::CLASS_NAMES,
        "attributes": "phantom_attributes.nii.gz",
        "labels": "phantom_labels.nii.gz",
    });
    std::fs::write(
        args.out.join("phantom.json"),
        serde_json::to_string_pretty(&meta)?,
    )?;
    eprintln!(
        "wrote {} and {} ({}×{}×{} voxels, {} channels)",
        attributes.display(),
        labels.display(),
        params.dims[0],
        params.dims[1],
        params.dims[2],
        params.channels
    );
    Ok(())
}
