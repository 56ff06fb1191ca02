//! The DATA arguments shared by every subcommand.

use crate::volume::phantom::PhantomParams;
use crate::volume::{load_sources, DataSource, LoadOptions, Normalisation, Volume};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Duration;

/// Where the data comes from and how it is prepared.
#[derive(Debug, Clone, clap::Args)]
pub struct DataArgs {
    /// NIfTI files (.nii, .nii.gz), TIFF files (.tif, .tiff, .btf, .tf8: multi-page z-stacks,
    /// OME-TIFF, ImageJ hyperstacks) whose grids match, a raw file with its JSON sidecar
    /// (.json/.raw), or `phantom`. Several files are channels of one volume; a TIFF with C
    /// channels adds C. Default: phantom.
    #[arg(value_name = "DATA")]
    pub data: Vec<String>,
    /// Phantom grid size X,Y,Z.
    #[arg(long, value_parser = parse_dims, default_value = "48,48,48")]
    pub dims: [usize; 3],
    /// Phantom attributes per voxel.
    #[arg(long, default_value_t = PhantomParams::DEFAULT_CHANNELS)]
    pub channels: usize,
    /// Random seed of the phantom; `preprocess` also seeds its random walks with it unless
    /// --hsne-seed is given.
    #[arg(long, default_value_t = PhantomParams::DEFAULT_SEED)]
    pub seed: u64,
    /// Replace NaN and infinite voxel values with 0 instead of refusing the file.
    #[arg(long)]
    pub replace_non_finite: bool,
    /// Ground-truth labels for the data, a 3D integer NIfTI on the same grid.
    #[arg(long, value_name = "FILE")]
    pub label_file: Option<PathBuf>,
    /// Per-channel normalisation applied before any analysis.
    #[arg(long, value_enum, default_value_t = NormaliseArg::Minmax)]
    pub normalise: NormaliseArg,
}

/// `--normalise` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum NormaliseArg {
    /// Min–max to [0, 1] per channel.
    Minmax,
    /// Zero mean, unit standard deviation per channel.
    Zscore,
    /// Keep the values as stored (after NIfTI scl_slope/scl_inter).
    None,
}

impl From<NormaliseArg> for Normalisation {
    fn from(a: NormaliseArg) -> Self {
        match a {
            NormaliseArg::Minmax => Normalisation::MinMax,
            NormaliseArg::Zscore => Normalisation::ZScore,
            NormaliseArg::None => Normalisation::None,
        }
    }
}

impl DataArgs {
    /// The sources named on the command line (the phantom when none are).
    pub fn sources(&self) -> Vec<DataSource> {
        if self.data.is_empty() {
            vec![DataSource::Phantom]
        } else {
            self.data.iter().map(|a| DataSource::parse(a)).collect()
        }
    }

    fn options(&self) -> LoadOptions {
        LoadOptions {
            phantom: PhantomParams {
                dims: self.dims,
                channels: self.channels,
                seed: self.seed,
            },
            replace_non_finite: self.replace_non_finite,
            labels: self.label_file.clone(),
        }
    }

    /// Loads the data as stored (no normalisation), with a spinner while it reads.
    pub fn load_raw(&self) -> Result<Volume> {
        let sources = self.sources();
        let names: Vec<String> = sources.iter().map(DataSource::describe).collect();
        let spinner = indicatif::ProgressBar::new_spinner()
            .with_message(format!("loading {}", names.join(", ")));
        spinner.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg} [{elapsed}]")
                .expect("valid template"),
        );
        spinner.enable_steady_tick(Duration::from_millis(120));
        let result = load_sources(&sources, &self.options());
        spinner.finish_and_clear();
        result.with_context(|| format!("loading {}", names.join(", ")))
    }

    /// Loads the data and applies `--normalise`.
    pub fn load_normalised(&self) -> Result<Volume> {
        let mut volume = self.load_raw()?;
        volume.normalise(self.normalise.into());
        Ok(volume)
    }
}

/// Parses `X,Y,Z`.
pub fn parse_dims(s: &str) -> Result<[usize; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts[..] else {
        return Err(format!("expected X,Y,Z (three numbers), got {s:?}"));
    };
    let num = |p: &str| {
        p.parse::<usize>()
            .map_err(|_| format!("{p:?} is not a whole number"))
    };
    Ok([num(x)?, num(y)?, num(z)?])
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, got {s:?}"))?;
    let num = |p: &str| match p.trim().parse::<u32>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(format!("{p:?} is not a positive whole number")),
    };
    Ok((num(w)?, num(h)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Probe {
        #[command(flatten)]
        data: DataArgs,
    }

    #[test]
    fn cli_defaults_are_the_phantom_defaults() {
        let p = Probe::parse_from(["probe"]);
        assert_eq!(p.data.dims, PhantomParams::DEFAULT_DIMS);
        assert_eq!(p.data.channels, PhantomParams::DEFAULT_CHANNELS);
        assert_eq!(p.data.seed, PhantomParams::DEFAULT_SEED);
    }

    #[test]
    fn parses_dims_and_sizes() {
        assert_eq!(parse_dims("3, 4,5"), Ok([3, 4, 5]));
        assert!(parse_dims("3,4").is_err() && parse_dims("a,b,c").is_err());
        assert_eq!(parse_size("800x600"), Ok((800, 600)));
        assert!(parse_size("0x600").is_err() && parse_size("800").is_err());
    }
}
