//! Fixtures shared by the workspace's tests, benchmarks and examples: "render a small design,
//! train a small model" in one place. Not part of the tracking API.

use crate::Result;
use crate::camera::CameraRig;
use crate::dataset::design::{Design, DesignKind, TrainingSet, render_training_set};
use crate::regress::train::train;
use crate::regress::{Model, TrainSettings};
use crate::render::RenderSettings;
use crate::rig::Rig;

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
