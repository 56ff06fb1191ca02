//! The DATA arguments shared by every subcommand.

use crate::volume::phantom::PhantomParams;
use crate::volume::region::{prepare_grid, CropSpec};
use crate::volume::{
    load_sources, ClipPercentiles, Cofactor, DataSource, GridOptions, LoadOptions, MaskSource,
    Normalisation, Volume,
};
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
    /// Names (and colours) of the labels: a JSON object {"1": "grey matter", ...} or list
    /// ["background", "grey matter", ...] (the i-th names label i), or an ITK-SNAP label
    /// description (lines `IDX R G B A VIS MSH "LABEL"`, whose R,G,B colour the labels TF).
    /// Needs labelled data.
    #[arg(long, value_name = "FILE")]
    pub label_names: Option<PathBuf>,
    /// The label drawn transparent as background (default 0), or `none` to draw every label.
    /// Needs labelled data; the label must occur in it.
    #[arg(long, value_name = "N|none", value_parser = parse_background_label, allow_hyphen_values = true)]
    pub background_label: Option<BackgroundLabel>,
    /// Channel names instead of the file's, comma-separated (CD3,CD20,...): one per channel,
    /// none empty, no two alike.
    #[arg(long, value_name = "A,B,...", value_parser = parse_channel_names, allow_hyphen_values = true)]
    pub channel_names: Option<ChannelNames>,
    /// Clip every channel to its own LO-th and HI-th percentile (0 <= LO < HI <= 100, e.g.
    /// 0.5,99.5) before --normalise; percentiles interpolate linearly between ranks (NumPy's
    /// default). 0,100 changes nothing.
    #[arg(long, value_name = "LO,HI", value_parser = ClipPercentiles::parse, allow_hyphen_values = true)]
    pub clip_percentile: Option<ClipPercentiles>,
    /// Per-channel normalisation applied before any analysis (after --clip-percentile):
    /// `minmax` (to [0, 1]; constant channels become 0), `zscore` (zero mean, unit standard
    /// deviation), `asinh:C` (arcsinh(x / C) with cofactor C > 0, the cytometry transform,
    /// e.g. asinh:5 for mass cytometry; then min-max to [0, 1], so that channels stay
    /// comparable), or `none` (the values as stored, after NIfTI scl_slope/scl_inter).
    #[arg(
        long,
        value_name = "HOW",
        value_parser = parse_normalise,
        default_value = "minmax",
        allow_hyphen_values = true
    )]
    pub normalise: NormaliseArg,
    /// Model only the foreground: `auto` (background = voxels with every attribute at its
    /// channel's minimum, e.g. a scan's zero fill), `otsu` (background = attribute norm at or
    /// below Otsu's threshold, for noisy backgrounds), or a 3D NIfTI on the data's grid whose
    /// nonzero voxels are inside. Only foreground voxels enter the kNN graph, hierarchy,
    /// embeddings, level maps and GPU buffers; the rest is empty space in both renderers.
    #[arg(long, value_name = "FILE|auto|otsu")]
    pub mask: Option<String>,
    /// Keep only this box of voxels, half-open ranges per axis (an empty bound is the grid's
    /// edge: `:,20:80,` crops y only). Applied first, then --downsample, then --mask.
    #[arg(long, value_name = "X0:X1,Y0:Y1,Z0:Z1", value_parser = parse_crop)]
    pub crop: Option<CropSpec>,
    /// Average blocks of F×F×F voxels into one (spacing × F; labels take the block's most
    /// common label; a mask file keeps a block when half of it is inside).
    #[arg(long, value_name = "F", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub downsample: u32,
}

fn parse_crop(s: &str) -> Result<CropSpec, String> {
    crate::volume::region::parse_crop(s)
}

/// `--clip`: the box of voxels the renderer shows, on the grid it renders.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct ClipArg {
    /// Show only the voxels of this box, X0:X1,Y0:Y1,Z0:Z1 (half-open voxel ranges on the grid
    /// as rendered, after --crop and --downsample; an empty side is the grid's edge: `:,:,40:`
    /// cuts away z below 40). Unlike --crop the whole volume stays loaded and modelled.
    #[arg(long, value_name = "X0:X1,Y0:Y1,Z0:Z1", value_parser = parse_crop)]
    pub clip: Option<CropSpec>,
}

impl ClipArg {
    /// The box on the grid `dims`, checked.
    pub fn clip_box(&self, dims: [usize; 3]) -> Result<Option<crate::render::cpu::ClipBox>> {
        let Some(spec) = &self.clip else {
            return Ok(None);
        };
        let clip = crate::render::cpu::ClipBox::resolve(spec, dims)
            .map_err(|e| anyhow::anyhow!("--clip: {e}"))?;
        Ok(Some(clip))
    }
}

/// `--normalise` values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NormaliseArg {
    /// Min–max to [0, 1] per channel.
    Minmax,
    /// Zero mean, unit standard deviation per channel.
    Zscore,
    /// arcsinh(x / cofactor), then min–max to [0, 1] per channel.
    Asinh(Cofactor),
    /// Keep the values as stored (after NIfTI scl_slope/scl_inter).
    None,
}

impl NormaliseArg {
    /// Applies the normalisation to `volume`.
    pub fn apply(self, volume: &mut Volume) {
        match self {
            Self::Minmax => volume.normalise(Normalisation::MinMax),
            Self::Zscore => volume.normalise(Normalisation::ZScore),
            Self::Asinh(c) => {
                volume.asinh(c);
                volume.normalise(Normalisation::MinMax);
            }
            Self::None => {}
        }
    }
}

/// Parses `minmax`, `zscore`, `none` or `asinh:C`.
pub fn parse_normalise(s: &str) -> Result<NormaliseArg, String> {
    match s {
        "minmax" => Ok(NormaliseArg::Minmax),
        "zscore" => Ok(NormaliseArg::Zscore),
        "none" => Ok(NormaliseArg::None),
        "asinh" => Err("asinh needs a cofactor: asinh:C, e.g. asinh:5".into()),
        _ => match s.strip_prefix("asinh:") {
            Some(c) => {
                let c = c.trim();
                let value = c
                    .parse::<f64>()
                    .map_err(|_| format!("the arcsinh cofactor {c:?} is not a number"))?;
                Ok(NormaliseArg::Asinh(Cofactor::new(value)?))
            }
            None => Err(format!(
                "{s:?} is not a normalisation: give minmax, zscore, asinh:C (e.g. asinh:5) or none"
            )),
        },
    }
}

/// `--channel-names` values: validated names, in channel order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelNames(pub Vec<String>);

/// Parses `A,B,...`: names trimmed, none empty, no two alike.
pub fn parse_channel_names(s: &str) -> Result<ChannelNames, String> {
    let names: Vec<String> = s.split(',').map(|n| n.trim().to_string()).collect();
    if let Some(i) = names.iter().position(String::is_empty) {
        return Err(format!(
            "name {} of {} is empty; give one non-empty name per channel",
            i + 1,
            names.len()
        ));
    }
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(format!("{n:?} is given twice; channel names must differ"));
        }
    }
    Ok(ChannelNames(names))
}

/// `--background-label` values: a label, or none (every label drawn).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackgroundLabel(pub Option<u32>);

/// Parses a label (0 to 2³¹ − 1) or `none`.
pub fn parse_background_label(s: &str) -> Result<BackgroundLabel, String> {
    use crate::volume::nifti_io::MAX_LABEL;
    if s == "none" {
        return Ok(BackgroundLabel(None));
    }
    match s.parse::<u32>() {
        Ok(l) if l <= MAX_LABEL && !s.starts_with('+') => Ok(BackgroundLabel(Some(l))),
        _ => Err(format!(
            "{s:?} is neither a label (a whole number from 0 to {MAX_LABEL}) nor `none`"
        )),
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

    /// Loads the data as stored (no normalisation), cropped, downsampled and masked, with a
    /// spinner while it reads.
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
        let volume = result.with_context(|| format!("loading {}", names.join(", ")))?;
        let (volume, mask) = prepare_grid(volume, &self.grid_options())
            .context("cropping, downsampling or masking the data")?;
        if let Some(mask) = mask {
            eprintln!("{mask}");
        }
        self.annotate(volume)
    }

    /// `--crop`, `--downsample` and `--mask` as the volume module takes them.
    pub fn grid_options(&self) -> GridOptions {
        GridOptions {
            crop: self.crop,
            downsample: self.downsample as usize,
            mask: self
                .mask
                .as_deref()
                .map_or(MaskSource::None, MaskSource::parse),
        }
    }

    /// Applies `--channel-names`, `--label-names` and `--background-label` to `volume`.
    fn annotate(&self, mut volume: Volume) -> Result<Volume> {
        if let Some(ChannelNames(names)) = &self.channel_names {
            let (given, have) = (names.len(), volume.channel_count());
            anyhow::ensure!(
                given == have,
                "--channel-names gives {given} name(s) but the data has {have} channel(s)"
            );
            volume = volume
                .with_channel_names(names.clone())
                .context("--channel-names")?;
        }
        if self.label_names.is_none() && self.background_label.is_none() {
            return Ok(volume);
        }
        let Some(labels) = volume.labels() else {
            anyhow::bail!(
                "--label-names and --background-label need labelled data (the phantom, or \
                 --label-file FILE); this data has none"
            );
        };
        let mut table = volume.label_table().clone();
        if let Some(path) = &self.label_names {
            let entries = crate::volume::labels::read_label_names(path)
                .with_context(|| format!("--label-names {}", path.display()))?;
            table = table.with_entries(entries);
        }
        if let Some(BackgroundLabel(background)) = self.background_label {
            if let Some(b) = background {
                anyhow::ensure!(
                    labels.contains(&b),
                    "--background-label {b}: no voxel has label {b}"
                );
            }
            table = table.with_background(background);
        }
        Ok(volume.with_label_table(table))
    }

    /// [`Self::load_normalised`] for a command that builds a hierarchy with `k` neighbours: a
    /// phantom whose build would not fit in memory is refused before it is generated (a
    /// file's is checked once it is read and masked, before the build).
    pub fn load_for_hierarchy(&self, k: usize) -> Result<Volume> {
        let phantom_only = self
            .sources()
            .iter()
            .all(|s| matches!(s, DataSource::Phantom));
        if phantom_only && self.mask.is_none() {
            let mut dims = self.dims;
            if let Some(spec) = &self.crop {
                let crop = crate::volume::region::crop_box(spec, dims)?;
                dims = crop.map(|r| r.len());
            }
            let factor = (self.downsample as usize).max(1);
            let voxels = dims.iter().map(|d| d.div_ceil(factor)).product();
            crate::pipeline::memory::check_build_memory(crate::pipeline::memory::BuildSize {
                voxels,
                channels: self.channels,
                k,
                masked: false,
            })
            .with_context(|| format!("the phantom of {}×{}×{}", dims[0], dims[1], dims[2]))?;
        }
        self.load_normalised()
    }

    /// Loads the data and applies `--clip-percentile`, then `--normalise`.
    pub fn load_normalised(&self) -> Result<Volume> {
        let mut volume = self.load_raw()?;
        if let Some(clip) = &self.clip_percentile {
            volume.clip_percentiles(clip);
        }
        self.normalise.apply(&mut volume);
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
    fn the_whole_command_line_passes_clap_s_checks() {
        use clap::CommandFactory;
        crate::cli::Cli::command().debug_assert();
    }

    #[test]
    fn cli_defaults_are_the_phantom_defaults() {
        let p = Probe::parse_from(["probe"]);
        assert_eq!(p.data.dims, PhantomParams::DEFAULT_DIMS);
        assert_eq!(p.data.channels, PhantomParams::DEFAULT_CHANNELS);
        assert_eq!(p.data.seed, PhantomParams::DEFAULT_SEED);
    }

    #[test]
    fn parses_normalisations_and_refuses_bad_cofactors() {
        assert_eq!(parse_normalise("minmax"), Ok(NormaliseArg::Minmax));
        assert_eq!(parse_normalise("zscore"), Ok(NormaliseArg::Zscore));
        assert_eq!(parse_normalise("none"), Ok(NormaliseArg::None));
        assert_eq!(
            parse_normalise("asinh:5"),
            Ok(NormaliseArg::Asinh(Cofactor::new(5.0).unwrap()))
        );
        assert_eq!(
            parse_normalise("asinh: 0.5"),
            Ok(NormaliseArg::Asinh(Cofactor::new(0.5).unwrap()))
        );
        for (bad, needle) in [
            ("asinh", "needs a cofactor"),
            ("asinh:", "not a number"),
            ("asinh:x", "not a number"),
            ("asinh:0", "positive and finite"),
            ("asinh:-5", "positive and finite"),
            ("asinh:nan", "positive and finite"),
            ("asinh:inf", "positive and finite"),
            ("asinh:5:6", "not a number"),
            ("asinh5", "not a normalisation"),
            ("MinMax", "not a normalisation"),
            ("", "not a normalisation"),
        ] {
            let err = parse_normalise(bad).expect_err(bad);
            assert!(err.contains(needle), "{bad:?}: {err}");
        }
        assert_eq!(
            Probe::parse_from(["probe"]).data.normalise,
            NormaliseArg::Minmax
        );
    }

    #[test]
    fn parses_channel_names_and_background_labels() {
        assert_eq!(
            parse_channel_names(" CD3, CD20 ,x"),
            Ok(ChannelNames(vec!["CD3".into(), "CD20".into(), "x".into()]))
        );
        assert!(parse_channel_names("a,,b")
            .unwrap_err()
            .contains("name 2 of 3 is empty"));
        assert!(parse_channel_names("").is_err() && parse_channel_names("a, ").is_err());
        assert!(parse_channel_names("a,b,a").unwrap_err().contains("twice"));
        assert_eq!(parse_background_label("none"), Ok(BackgroundLabel(None)));
        assert_eq!(parse_background_label("7"), Ok(BackgroundLabel(Some(7))));
        assert_eq!(
            parse_background_label("2147483647"),
            Ok(BackgroundLabel(Some(i32::MAX as u32)))
        );
        for bad in ["2147483648", "-1", "+1", "1.5", "None", ""] {
            assert!(parse_background_label(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn parses_dims_and_sizes() {
        assert_eq!(parse_dims("3, 4,5"), Ok([3, 4, 5]));
        assert!(parse_dims("3,4").is_err() && parse_dims("a,b,c").is_err());
        assert_eq!(parse_size("800x600"), Ok((800, 600)));
        assert!(parse_size("0x600").is_err() && parse_size("800").is_err());
    }
}
