//! Fixtures shared by the workspace's tests, benchmarks and examples: "render a small design,
//! train a small model" in one place. Not part of the tracking API.

use crate::Result;
use crate::camera::CameraRig;
use crate::dataset::design::{Design, DesignKind, TrainingSet, render_training_set};
use crate::imgproc::{PyramidScratch, Views};
use crate::regress::train::train;
use crate::regress::{Model, TrainSettings};
use crate::render::{Lighting, RenderSettings, Renderer};
use crate::rig::Rig;
use crate::state::FaceState;

/// The basic design with `viewpoints` sampled rig transforms (NV) and every other setting
/// its default.
pub fn basic_design(viewpoints: usize) -> Design {
    let mut d = Design::new(DesignKind::Basic);
    d.viewpoints = viewpoints;
    d
}

/// `design` rendered through `cams` with the default render settings at `settings`'
/// sampling level, and the model `settings` train on it for the design's shake range.
pub fn train_small(
    rig: &Rig,
    cams: &CameraRig,
    design: &Design,
    settings: &TrainSettings,
) -> Result<(TrainingSet, Model)> {
    let set = render_training_set(
        rig,
        cams,
        design,
        &RenderSettings::default(),
        settings.sampling(),
        &|_, _| {},
    )?;
    let model = train(rig, cams, &set, settings, design.shake(), &|_| {})?;
    Ok((set, model))
}

/// `state` rendered through `model`'s cameras under `light` with the default render settings
/// and sensor-noise seed `seed`: the stacked 8-bit frame (views top to bottom, in camera
/// order) and its views at the model's sampling level, as the tracker reads them.
pub fn render_for_model(
    model: &Model,
    rig: &Rig,
    state: &FaceState,
    light: &Lighting,
    seed: u64,
) -> (Vec<u8>, Views) {
    let cams = &model.cameras;
    let (w, h) = cams.view_size();
    let mut frame = vec![0u8; (w * h) as usize * cams.len()];
    Renderer::new().render(
        rig,
        &rig.deformed(&state.weights),
        &state.pose(),
        cams,
        light,
        &RenderSettings::default(),
        seed,
        &mut frame,
    );
    let mut views = Views::default();
    views.downsample_from(
        &frame,
        w as usize,
        h as usize,
        cams.len(),
        model.settings.sampling(),
        &mut PyramidScratch::default(),
    );
    (frame, views)
}
