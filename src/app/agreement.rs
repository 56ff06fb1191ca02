//! What the GPU's search setting costs in accuracy, shown where it is chosen: the share of a
//! view's samples for which the cell search (the GPU's, run by its CPU twin) finds the exact
//! nearest landmark. Measured in the background on a small frame of the current view whenever
//! the level or the setting changes in full-data mode.

use super::intent::ViewerSet;
use super::level::{Levels, RenderMode, RendererMode};
use super::material::{MarchSettings, NnSettings};
use super::tf::TfColours;
use super::volume::LoadedVolume;
use crate::mapping::CellParams;
use crate::render::metrics::sample_agreement;
use crate::render::{render, Mode, RenderSettings};
use bevy::prelude::*;
use bevy::tasks::{block_on, futures_lite::future, AsyncComputeTaskPool, Task};

/// The CPU twin's frame: small, so that a measurement takes a fraction of a second on the
/// coarse levels and seconds on a fine one.
const TWIN_SIZE: (u32, u32) = (64, 48);

/// One measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The level measured.
    pub level: usize,
    /// The search setting measured.
    pub params: CellParams,
    /// Share of samples whose landmark is the exact one.
    pub agreement: f64,
    /// Samples compared.
    pub samples: usize,
}

/// The latest measurement, and the one under way.
#[derive(Resource, Default)]
pub struct SearchAgreement {
    /// The last finished measurement.
    pub measured: Option<Measured>,
    /// What is being measured now.
    pub running: Option<(usize, CellParams)>,
    /// Why the last measurement failed, if it did.
    pub error: Option<String>,
    task: Option<Task<Result<Measured, String>>>,
}

impl SearchAgreement {
    /// The measurement for `level` and `params`, once it is there.
    pub fn for_setting(&self, level: usize, params: CellParams) -> Option<Measured> {
        self.measured
            .filter(|m| m.level == level && m.params == params)
    }
}

/// Measures the search agreement in the background.
pub struct AgreementPlugin;

impl Plugin for AgreementPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SearchAgreement>()
            .add_systems(Update, measure_agreement.in_set(ViewerSet::Upload));
    }
}

#[allow(clippy::too_many_arguments)]
fn measure_agreement(
    mut state: ResMut<SearchAgreement>,
    renderer: Res<RendererMode>,
    nn: Res<NnSettings>,
    levels: Res<Levels>,
    colours: Res<TfColours>,
    volume: Res<LoadedVolume>,
    march: Res<MarchSettings>,
    cameras: Query<(&GlobalTransform, &Projection), With<Camera3d>>,
) {
    if let Some(task) = state.task.as_mut() {
        let Some(result) = block_on(future::poll_once(task)) else {
            return;
        };
        state.task = None;
        state.running = None;
        match result {
            Ok(m) => {
                info!(
                    "search agreement: level {}, list {}: {:.4} of {} samples match exact",
                    m.level, m.params.beam, m.agreement, m.samples
                );
                state.measured = Some(m);
                state.error = None;
            }
            Err(e) => {
                warn!("search agreement: {e}");
                state.error = Some(e);
            }
        }
    }
    let (level, params) = (renderer.level, nn.0);
    if renderer.mode != RenderMode::Full
        || state.for_setting(level, params).is_some()
        || state.error.is_some() && !nn.is_changed() && !renderer.is_changed()
    {
        return;
    }
    let (Some(data), Ok((transform, projection))) = (levels.get(level), cameras.single()) else {
        return;
    };
    // The cell search needs the full maps, which full-data mode is building.
    if !data.maps.is_full() {
        return;
    }
    let camera = super::camera::cpu_camera_of(transform, projection);
    // The shown TF decides where rays stop early, so the twin composites with it.
    let landmark_colours = if colours.level == level {
        colours.landmark_colours.clone()
    } else {
        data.landmark_colours.clone()
    };
    let settings = RenderSettings {
        width: TWIN_SIZE.0,
        height: TWIN_SIZE.1,
        step: march.step,
        early_termination: march.early_termination,
        background: march.background,
        record_samples: true,
        clip: march.clip,
    };
    let volume = volume.0.clone();
    state.running = Some((level, params));
    state.task = Some(AsyncComputeTaskPool::get().spawn(async move {
        let frame = |backend: &dyn crate::mapping::NearestLandmark| {
            render(
                &volume,
                &camera,
                &Mode::Full {
                    backend,
                    colours: &landmark_colours,
                },
                &settings,
            )
            .map_err(|e| e.to_string())
        };
        let cell = data.maps.cell(params).map_err(|e| e.to_string())?;
        let (searched, exact) = (frame(&cell)?, frame(&data.maps.exact())?);
        let (Some(a), Some(b)) = (&exact.samples, &searched.samples) else {
            return Err("the twin recorded no samples".into());
        };
        let agreement = sample_agreement(a, b).map_err(|e| e.to_string())?;
        Ok(Measured {
            level,
            params,
            agreement: agreement.share(),
            samples: a.ids.len(),
        })
    }));
}
