//! What every frame of the rendering section shares (the volume, camera, settings and the
//! ground truth), and the scale being rendered.

use super::Plan;
use crate::mapping::NearestLandmark;
use crate::render::metrics::ground_truth;
use crate::render::{render, Camera, Frame, Mode, RenderSettings};
use crate::tf::labels::LabelTf;
use crate::tf::{RasterFilter, Rgba, TfRaster};
use crate::volume::Volume;
use anyhow::{Context, Result};

/// What every frame of the section shares.
pub(super) struct Scene<'a> {
    pub(super) plan: &'a Plan<'a>,
    pub(super) volume: &'a Volume,
    camera: Camera,
    /// Empty TF, no early ray termination, at --image.
    pub(super) empty: RenderSettings,
    /// The labels TF with early ray termination, at --trade-image.
    pub(super) tf: RenderSettings,
    /// The true label of every voxel.
    pub(super) labels: &'a [u32],
    /// Every sample coloured by the true label of its nearest voxel, at --trade-image.
    pub(super) truth: Frame,
}

impl<'a> Scene<'a> {
    pub(super) fn new(plan: &'a Plan<'a>, volume: &'a Volume) -> Result<Self> {
        let (dims, (w, h), (tw, th)) = (plan.dims, plan.image, plan.trade_image);
        let world: [f32; 3] = std::array::from_fn(|i| dims[i] as f32 * volume.spacing()[i]);
        let camera = Camera::orbit(world, 35.0, 25.0, 35.0, 0.9);
        let empty = RenderSettings {
            width: w,
            height: h,
            step: plan.args.step,
            early_termination: 1.0,
            background: [0.0; 3],
            record_samples: false,
            clip: None,
        };
        let tf = RenderSettings {
            width: tw,
            height: th,
            early_termination: crate::render::cpu::DEFAULT_EARLY_TERMINATION,
            ..empty
        };
        let labels = volume.labels().context("the phantom has labels")?;
        let truth = ground_truth(volume, &camera, &LabelTf::phantom(), &tf)?;
        Ok(Self {
            plan,
            volume,
            camera,
            empty,
            tf,
            labels,
            truth,
        })
    }

    /// A full-data frame with `nn` and one colour per landmark.
    pub(super) fn full(
        &self,
        nn: &dyn NearestLandmark,
        colours: &[Rgba],
        s: &RenderSettings,
    ) -> Result<Frame> {
        Ok(render(
            self.volume,
            &self.camera,
            &Mode::Full {
                backend: nn,
                colours,
            },
            s,
        )?)
    }

    /// A position-mode frame: per-voxel embedding positions `p` looked up in `raster`.
    pub(super) fn position(
        &self,
        p: &[[f32; 2]],
        raster: &TfRaster,
        s: &RenderSettings,
    ) -> Result<Frame> {
        let mode = Mode::Position {
            positions: p,
            raster,
            filter: RasterFilter::Nearest,
            skip: None,
        };
        Ok(render(self.volume, &self.camera, &mode, s)?)
    }
}

/// One scale being rendered.
pub(super) struct Level<'a> {
    /// 0 = the flat baseline, 1.. = levels.
    pub(super) scale: usize,
    pub(super) name: String,
    pub(super) points: usize,
    /// The voxel of each point.
    pub(super) original: Vec<u32>,
    /// Its embedding, when the embeddings section made one.
    pub(super) embedding: Option<&'a [[f32; 2]]>,
}
