//! End-to-end regressor tests on the built-in default actor: training, the model file, the
//! fast runtime against the reference cascade, and tracking accuracy against the rest pose.

use std::sync::{Arc, OnceLock};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::Design;
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::evaluate;
use ferncap_core::filter::FilterSettings;
use ferncap_core::imgproc::Views;
use ferncap_core::regress::cascade::{Compiled, Scratch, feature_value, fern_bin, normalize_quat};
use ferncap_core::regress::runtime::FastModel;
use ferncap_core::regress::{Model, TrainSettings, model_file};
use ferncap_core::render::{Lighting, Occluder, OccluderKind, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::state::FaceState;
use ferncap_core::test_support::{basic_design, render_for_model, train_small};
use ferncap_core::track::TrackSettings;

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(Rig::default_actor)
}

/// The basic design with the default 72 viewpoints: at sampling level 2, 24 viewpoints
/// left this small model 0.73 mm on `seed=7` and 5 frames lost to 1.5–2 mm errors, where
/// 72 give 0.40 mm and none lost (level 3: 0.49 and 0.34 mm).
fn small_design() -> Design {
    basic_design(72)
}

fn small_settings() -> TrainSettings {
    TrainSettings {
        stages: 5,
        ferns: 60,
        points: 500,
        ..TrainSettings::default()
    }
}

/// A small stereo model of the default actor, trained once for all tests.
fn model() -> Arc<Model> {
    static MODEL: OnceLock<Arc<Model>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let rig = rig();
            let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
            let d = small_design();
            let s = small_settings();
            Arc::new(train_small(rig, &cams, &d, &s).unwrap().1)
        })
        .clone()
}

#[test]
fn training_reduces_the_error_every_stage_and_counts_match() {
    let m = model();
    let e = &m.report.stage_error_mm;
    assert_eq!(e.len(), m.settings.stages + 1);
    assert!(
        e.windows(2).all(|w| w[1] < w[0]),
        "training error must fall every stage: {e:?}"
    );
    assert!(e.last().unwrap() < &(0.5 * e[0]));
    // M = (me + 6 mr + 6 mt) · N with the paper's me = 20, mr = mt = 2
    assert_eq!(m.report.samples, (20 + 12 + 12) * m.report.pairs);
    // the neutral, every blendshape at 1 and at 0.5 (the default steps), 72 viewpoints
    assert_eq!(m.report.pairs, 2 * rig().blendshape_count() + 1 + 72);
}

#[test]
fn model_file_round_trip_and_rejection() {
    let m = model();
    let bytes = model_file::to_bytes(&m).unwrap();
    let back = model_file::from_bytes(&bytes, "t").unwrap();
    assert_eq!(*m, back);
    // truncated
    for cut in [0, 5, 20, bytes.len() / 2, bytes.len() - 1] {
        let e = model_file::from_bytes(&bytes[..cut], "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("truncated") || e.contains("not a ferncap model"),
            "{cut}: {e}"
        );
    }
    // corrupt payload
    let mut c = bytes.clone();
    let k = c.len() / 3;
    c[k] ^= 0xff;
    assert!(
        model_file::from_bytes(&c, "t")
            .unwrap_err()
            .to_string()
            .contains("corrupt")
    );
    // foreign file
    assert!(
        model_file::from_bytes(b"PK\x03\x04 this is a zip file, not a model", "t")
            .unwrap_err()
            .to_string()
            .contains("not a ferncap model")
    );
    // newer version
    let mut n = bytes.clone();
    n[8..12].copy_from_slice(&99u32.to_le_bytes());
    assert!(
        model_file::from_bytes(&n, "t")
            .unwrap_err()
            .to_string()
            .contains("newer")
    );
    // older version (format 1, before the selection and split rules were stored)
    let mut o = bytes.clone();
    o[8..12].copy_from_slice(&1u32.to_le_bytes());
    let e = model_file::from_bytes(&o, "t").unwrap_err().to_string();
    assert!(e.contains("older") && e.contains("retrain"), "{e}");
    // save and load through a file
    let p = std::env::temp_dir().join(format!("ferncap-test-{}.ferns", std::process::id()));
    model_file::save(&m, &p).unwrap();
    assert_eq!(model_file::load(&p).unwrap(), *m);
    std::fs::remove_file(&p).ok();
}

/// The model's views of jawOpen 0.5 at 1 mm lateral, under `studio`, and four regression
/// starts at the first training expressions, a little off that pose (flat states).
fn jaw_open_views_and_starts(m: &Model) -> (Views, Vec<Vec<f32>>) {
    let rig = rig();
    let mut truth = FaceState::neutral(rig.blendshape_count());
    truth.weights[rig.blendshape_index("jawOpen").unwrap()] = 0.5;
    truth.translation.x = 1.0;
    let (_, views) = render_for_model(m, rig, &truth, &Lighting::load("studio").unwrap(), 3);
    let states = m
        .expressions
        .iter()
        .take(4)
        .map(|e| {
            let mut s = vec![0.0; m.dim()];
            FaceState {
                weights: e.clone(),
                rotation: glam::Quat::from_rotation_y(0.01),
                translation: glam::Vec3::new(0.5, 0.0, -1.0),
            }
            .to_flat(&mut s);
            s
        })
        .collect();
    (views, states)
}

#[test]
fn fast_runtime_matches_the_reference_cascade() {
    let m = model();
    let (views, mut states) = jaw_open_views_and_starts(&m);
    let comp = Compiled::new(&m);
    let fast = FastModel::new(&m);
    let states0 = states.clone();
    // Stage by stage, both runtimes start from the same state (the fast runtime's result of
    // the stages before), so a difference cannot compound. The fast runtime stores bin outputs as i16 (1/32767 of the
    // largest output per variable) and computes feature values in another order (fused
    // multiply-adds, intrinsics scaled to the level), so a feature within rounding of its
    // threshold may land in the other bin: a difference is accepted only where it is exactly
    // such a flip of a feature whose reference value is within `NEAR` of 0.
    const NEAR: f32 = 5e-3;
    const TOL: f32 = 5e-4;
    let nc = comp.cams;
    let nbins = 1usize << comp.depth;
    let (mut flips, mut near_total) = (0, 0);
    let mut scratch = Scratch::default();
    let mut g = Vec::new();
    for (k, stage) in m.stages.iter().enumerate() {
        let mut one = (*m).clone();
        one.stages = vec![stage.clone()];
        one.settings.stages = 1;
        let fast1 = FastModel::new(&one);
        let cs = &comp.stages[k];
        let mut fast_states = states.clone();
        let mut work = fast1.work_for(states.len());
        fast1.run_batch(&views, &mut fast_states, &mut work);
        for (s, fast_s) in states.iter_mut().zip(&fast_states) {
            g.resize(stage.points * nc, 0.0);
            ferncap_core::regress::cascade::appearance(
                stage,
                &m.cameras.cameras,
                comp.level,
                comp.intensity,
                s,
                &views,
                &mut scratch.pos,
                &mut g,
            );
            // the reference bins, and the features near their thresholds
            let mut bins = Vec::with_capacity(comp.ferns);
            let mut near = Vec::new();
            for f in 0..comp.ferns {
                bins.push(fern_bin(cs, f, comp.depth, nc, &g));
                for d in 0..comp.depth {
                    if feature_value(cs, f * comp.depth + d, nc, &g).abs() < NEAR {
                        near.push((f, d));
                    }
                }
            }
            near_total += near.len();
            let apply = |bins: &[usize]| {
                let mut out = s.clone();
                for (f, &b) in bins.iter().enumerate() {
                    let o = &stage.bins[(f * nbins + b) * m.dim()..(f * nbins + b + 1) * m.dim()];
                    for (x, &y) in out.iter_mut().zip(o) {
                        *x += y;
                    }
                }
                normalize_quat(&mut out);
                out
            };
            let max_diff = |a: &[f32]| {
                a.iter()
                    .zip(fast_s)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f32::max)
            };
            let reference = apply(&bins);
            let mut best = max_diff(&reference);
            // no difference beyond the quantisation, or one or two flips of near features
            if best >= TOL {
                let mut candidates: Vec<Vec<(usize, usize)>> =
                    near.iter().map(|&n| vec![n]).collect();
                for (i, &a) in near.iter().enumerate() {
                    for &b in &near[i + 1..] {
                        candidates.push(vec![a, b]);
                    }
                }
                for c in candidates {
                    let mut alt = bins.clone();
                    for &(f, d) in &c {
                        alt[f] ^= 1 << d;
                    }
                    let e = max_diff(&apply(&alt));
                    if e < best {
                        best = e;
                    }
                }
                flips += 1;
            }
            assert!(
                best < TOL,
                "stage {k}: the fast runtime differs from the reference by {best}, \
                 not explained by a flip of the {} features within {NEAR} of their thresholds",
                near.len()
            );
            *s = fast_s.clone();
        }
    }
    println!(
        "fast vs reference: {flips} stage runs explained by bin flips, {near_total} near features"
    );
    // the rounding flips are rare, or the comparison would not test much
    assert!(flips * 4 <= m.stages.len() * states.len(), "{flips} flips");
    // the regressions did something
    assert!(
        states
            .iter()
            .zip(&states0)
            .all(|(a, b)| a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-3))
    );
    // the whole cascade in one call is the stages chained
    let mut whole = states0;
    let mut work = fast.work_for(whole.len());
    fast.run_batch(&views, &mut whole, &mut work);
    for (a, b) in whole.iter().zip(&states) {
        let max = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(max < 1e-5, "whole cascade against chained stages: {max}");
    }
}

/// `m` tracking the first 150 frames of `seed=7` under the training light, scored.
fn eval_seed7(m: &Arc<Model>) -> ferncap_core::eval::EvalReport {
    eval_seed7_with(m, TrackSettings::default())
}

fn eval_seed7_with(m: &Arc<Model>, settings: TrackSettings) -> ferncap_core::eval::EvalReport {
    eval_seed7_rendered(m, settings, &RenderSettings::default())
}

fn eval_seed7_rendered(
    m: &Arc<Model>,
    settings: TrackSettings,
    render: &RenderSettings,
) -> ferncap_core::eval::EvalReport {
    let mut spec = PerformanceSpec::parse("seed=7").unwrap();
    spec.frames = 150;
    let perf = Performance::generate(
        &spec,
        &rig().blendshape_names(),
        &small_design(),
        m.cameras.depth_axis(),
    );
    evaluate(
        m.clone(),
        rig(),
        &perf,
        &Lighting::load("studio").unwrap(),
        render,
        settings,
        FilterSettings::default(),
        &|_, _| {},
    )
    .unwrap()
}

#[test]
fn regressor_beats_the_rest_pose_on_a_test_performance() {
    let r = eval_seed7(&model());
    println!(
        "raw {:.3} mm, rest {:.3} mm, ratio {:.3}, filtered {:.3}, jitter {:.3} → {:.3}",
        r.raw.mean_mm,
        r.rest_mean_mm,
        r.ratio_to_rest,
        r.filtered.mean_mm,
        r.raw.jitter_mm,
        r.filtered.jitter_mm
    );
    assert_eq!(r.raw.frames, 150);
    assert!(
        r.ratio_to_rest < 0.6,
        "the regressor must beat the rest pose clearly: ratio {}",
        r.ratio_to_rest
    );
    assert!(
        r.filtered.jitter_mm < r.raw.jitter_mm,
        "the temporal filter must lower jitter"
    );
    assert_eq!(r.lost_frames, 0);
    // A clean render's view that fits below 0.9 can be scored over its visible part (this
    // small model: 1 frame of 150); it is rare.
    assert!(
        r.occluded_frames <= 7,
        "{} partly scored",
        r.occluded_frames
    );
    assert_eq!(r.per_frame.len(), 150);
}

/// A hand over one camera's view (the robustness suite's `occlusion hand`) is a face partly
/// hidden: the appearance check scores that view over its visible part, which raises the
/// appearance score of exactly the frames it calls occluded, leaves the tracked states as
/// they are, and keeps the confidence below a clean run's. (On ict-actor-b every frame of
/// the suite's hand was lost when the view was scored whole; this small model of the
/// built-in actor keeps the hand's frames above the loss threshold either way.)
#[test]
fn a_hand_over_one_view_is_scored_over_the_visible_part() {
    let m = model();
    let hand = RenderSettings {
        occluder: Some(Occluder {
            kind: OccluderKind::Hand,
            scale: 1.0,
        }),
        ..RenderSettings::default()
    };
    let with = |partial: bool| {
        eval_seed7_rendered(
            &m,
            TrackSettings {
                partial_occlusion: partial,
                // no restarts from neutral, which depend on the lost frames
                reseed_frames: 0,
                ..TrackSettings::default()
            },
            &hand,
        )
    };
    let (whole, part) = (with(false), with(true));
    let clean = eval_seed7(&m);
    println!(
        "scored whole: lost {} of 150, appearance {:.3}; partial: lost {}, occluded {}, \
         confidence {:.3} (clean {:.3}); {:.3} mm (clean {:.3})",
        whole.lost_frames,
        whole.per_frame.iter().map(|f| f.appearance).sum::<f32>() / 150.0,
        part.lost_frames,
        part.occluded_frames,
        part.confidence.mean,
        clean.confidence.mean,
        part.raw.mean_mm,
        clean.raw.mean_mm
    );
    assert_eq!(whole.occluded_frames, 0);
    assert!(
        part.occluded_frames >= 60,
        "{} occluded",
        part.occluded_frames
    );
    assert_eq!(whole.raw.mean_mm, part.raw.mean_mm, "the same states");
    for (w, p) in whole.per_frame.iter().zip(&part.per_frame) {
        if p.occluded > 0.0 {
            assert!(
                p.occluded <= 0.5 && p.appearance > w.appearance,
                "{w:?} {p:?}"
            );
        } else {
            assert_eq!(p.appearance, w.appearance);
        }
    }
    assert!(part.lost_frames <= whole.lost_frames);
    // The hand lowers the confidence. On this small model (5 stages of 60 ferns) it fell by
    // 0.105 with the whole cascade as the second pass and by 0.072 with the second pass from
    // the second stage (the default since stop 34; the regressions agree more on the covered
    // frames, and the hand's error rose from 0.79 to 0.87 mm); on the production design's
    // robustness suite the hand row's confidence is the same either way (README).
    assert!(
        part.confidence.mean < clean.confidence.mean - 0.05,
        "{} against clean {}",
        part.confidence.mean,
        clean.confidence.mean
    );
}

/// The rig transform taken from the expression seeds (which start at the previous pose:
/// the transform seeds take their mean pose after the first pass) against the paper's
/// fusion over every regression: the pose is closer to the truth, and so is the vertex
/// error, while the weights read at least about as well.
#[test]
fn the_pose_from_the_expression_seeds_is_closer() {
    let m = model();
    let with = |expr: bool| {
        eval_seed7_with(
            &m,
            TrackSettings {
                pose_from_expression_seeds: expr,
                ..TrackSettings::default()
            },
        )
    };
    let (all, expr) = (with(false), with(true));
    println!(
        "all seeds: {:.3} mm, rotation {:.4}°, lateral {:.4} mm, depth {:.4} mm, MAE {:.4}; \
         expression seeds: {:.3} mm, rotation {:.4}°, lateral {:.4} mm, depth {:.4} mm, MAE {:.4}",
        all.raw.mean_mm,
        all.raw.rotation_deg,
        all.raw.lateral_mm,
        all.raw.depth_mm,
        all.raw.weight_mae,
        expr.raw.mean_mm,
        expr.raw.rotation_deg,
        expr.raw.lateral_mm,
        expr.raw.depth_mm,
        expr.raw.weight_mae,
    );
    assert_ne!(
        all.raw.mean_mm, expr.raw.mean_mm,
        "the setting must change the fusion"
    );
    assert!(expr.raw.rotation_deg < all.raw.rotation_deg);
    assert!(expr.raw.mean_mm < all.raw.mean_mm);
    assert!(expr.raw.weight_mae < all.raw.weight_mae * 1.1);
}

/// Passes after the first may start at a later stage (`TrackSettings::later_passes_from`):
/// the fast runtime from stage 0 is the whole cascade, from past the last stage it leaves a
/// state alone, so a second pass that skips every stage tracks as one pass; skipping the
/// first stage changes what is tracked.
#[test]
fn later_passes_can_skip_the_first_stages() {
    let m = model();
    let (views, states) = jaw_open_views_and_starts(&m);
    let fast = FastModel::new(&m);
    let mut work = fast.work_for(states.len());
    let (mut whole, mut from0, mut past) = (states.clone(), states.clone(), states.clone());
    fast.run_batch(&views, &mut whole, &mut work);
    fast.run_batch_from(&views, &mut from0, &mut work, 0);
    assert_eq!(whole, from0);
    assert_ne!(whole, states, "the cascade must move the starts");
    fast.run_batch_from(&views, &mut past, &mut work, m.stages.len());
    assert_eq!(past, states);
    // the paper's fusion, so that nothing happens between the passes
    let paper = |passes: usize, later_passes_from: usize| {
        eval_seed7_with(
            &m,
            TrackSettings {
                passes,
                later_passes_from,
                pose_from_expression_seeds: false,
                ..TrackSettings::default()
            },
        )
    };
    let (one, skip_all) = (paper(1, 0), paper(2, m.stages.len()));
    assert_eq!(one.raw.mean_mm, skip_all.raw.mean_mm);
    assert_eq!(one.raw.weight_mae, skip_all.raw.weight_mae);
    let with = |later_passes_from: usize| {
        eval_seed7_with(
            &m,
            TrackSettings {
                later_passes_from,
                ..TrackSettings::default()
            },
        )
    };
    let (whole, skip1) = (with(0), with(1));
    println!(
        "second pass whole: {:.4} mm, MAE {:.5}; from stage 1: {:.4} mm, MAE {:.5}",
        whole.raw.mean_mm, whole.raw.weight_mae, skip1.raw.mean_mm, skip1.raw.weight_mae
    );
    assert_ne!(whole.raw.mean_mm, skip1.raw.mean_mm);
    assert!(skip1.lost_frames == 0 && whole.lost_frames == 0);
}

/// Local normalisation (`ferncap train --local-norm`): a model trained with it tracks as the
/// plain model does, and its appearance check reads the views before normalisation, so
/// clean frames score as high as the plain model's and none is lost.
#[test]
fn a_locally_normalised_model_tracks_and_keeps_its_appearance_check() {
    let rig = rig();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let s = TrainSettings {
        local_norm: 16,
        ..small_settings()
    };
    let normed = Arc::new(train_small(rig, &cams, &small_design(), &s).unwrap().1);
    assert_eq!(normed.settings.sampling().local_norm, 16);
    let mean_appearance = |r: &ferncap_core::eval::EvalReport| {
        r.per_frame.iter().map(|f| f.appearance).sum::<f32>() / r.per_frame.len() as f32
    };
    let (normed, plain) = (eval_seed7(&normed), eval_seed7(&model()));
    println!(
        "normalised: {:.3} mm (ratio {:.3}), appearance {:.3}, lost {}; plain: {:.3} mm, \
         appearance {:.3}",
        normed.raw.mean_mm,
        normed.ratio_to_rest,
        mean_appearance(&normed),
        normed.lost_frames,
        plain.raw.mean_mm,
        mean_appearance(&plain),
    );
    assert!(normed.ratio_to_rest < 0.6, "ratio {}", normed.ratio_to_rest);
    assert_eq!(normed.lost_frames, 0);
    assert!(mean_appearance(&normed) > mean_appearance(&plain) - 0.05);
}

#[test]
fn sampled_combinations_neither_seed_tracking_nor_get_an_appearance_template() {
    use ferncap_core::dataset::design::DesignKind;
    let rig = rig();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let mut d = Design::new(DesignKind::Lit);
    d.illuminations = 2;
    d.viewpoints = 8;
    d.light_pool = vec!["overhead".into(), "side-left".into()];
    d.combination_share = 1.0;
    let exprs = d.expressions(rig).unwrap();
    let s = TrainSettings {
        stages: 2,
        ferns: 20,
        points: 200,
        ..TrainSettings::default()
    };
    let (mut set, m) = train_small(rig, &cams, &d, &s).unwrap();
    // the second block is all combinations under drawn lights: training expressions ...
    assert_eq!(m.expressions.len(), 2 * exprs.len());
    assert_eq!(m.expressions[..exprs.len()], exprs[..]);
    // ... but only the expressions shown under the stage light have a template and seed
    let want: Vec<u32> = (0..exprs.len() as u32).collect();
    assert_eq!(m.check.expressions, want);
    m.validate().unwrap();
    // seeds come from E alone: asked for more expression seeds than E holds, a tracker runs
    // |E| of them (the combinations would make it up to 2·|E|)
    let settings = TrackSettings {
        le: exprs.len() + 10,
        lt: 1,
        ..TrackSettings::default()
    };
    let tracker = ferncap_core::track::Tracker::new(Arc::new(m.clone()), settings).unwrap();
    assert_eq!(tracker.regressions(), exprs.len() + 1);
    // a stream that marks no pair as under the stage light: every expression has one
    set.stage_light.iter_mut().for_each(|s| *s = false);
    let all =
        ferncap_core::regress::train::train(rig, &cams, &set, &s, d.shake(), &|_| {}).unwrap();
    let every: Vec<u32> = (0..all.expressions.len() as u32).collect();
    assert_eq!(all.check.expressions, every);
    // a model whose template names an expression it does not have is refused
    let mut bad = m.clone();
    bad.check.expressions[0] = m.expressions.len() as u32;
    assert!(bad.validate().is_err());
}

#[test]
fn appearance_templates_average_the_stage_light_renders_alone() {
    use ferncap_core::dataset::design::DesignKind;
    use ferncap_core::regress::check::AppearanceCheck;
    let rig = rig();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let mut d = Design::new(DesignKind::Lit);
    d.illuminations = 2;
    d.viewpoints = 8;
    d.light_pool = vec!["overhead".into()];
    d.combination_share = 0.0;
    let s = TrainSettings {
        stages: 1,
        ferns: 10,
        points: 100,
        ..TrainSettings::default()
    };
    let (set, m) = train_small(rig, &cams, &d, &s).unwrap();
    // every expression is shown under the stage light and once more under the drawn one
    assert!(set.stage_light.iter().any(|&l| l) && set.stage_light.iter().any(|&l| !l));
    let dim = FaceState::dim(m.blendshapes.len());
    let pairs: Vec<(usize, Vec<f32>)> = set
        .states
        .iter()
        .map(|st| {
            let e = m.expressions.iter().position(|e| *e == st.weights).unwrap();
            let mut v = vec![0f32; dim];
            st.to_flat(&mut v);
            (e, v)
        })
        .collect();
    let build = |stage_only: bool| {
        AppearanceCheck::build(
            m.check.points.clone(),
            m.check.normals.clone(),
            &m.cameras.cameras,
            m.settings.sample_level,
            m.settings.intensity,
            m.check.expressions.clone(),
            (0..set.len())
                .filter(|&i| !stage_only || set.stage_light[i])
                .map(|i| (pairs[i].0, pairs[i].1.as_slice(), &set.images[i])),
        )
    };
    let (stage, all) = (build(true), build(false));
    assert_eq!(m.check.templates, stage.templates);
    // the drawn light's renders would have moved them
    let moved = stage
        .templates
        .iter()
        .zip(&all.templates)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(moved > 5.0, "largest change {moved}");
}

/// The appearance check keeps the best score over the templates of the nearest expressions
/// (`check_templates`): a performance's combinations score at least as high as against the
/// nearest template alone, higher on some frames, and tracking itself does not change.
#[test]
fn the_appearance_check_keeps_the_best_of_the_nearest_templates() {
    let m = model();
    let with = |k: usize| {
        eval_seed7_with(
            &m,
            TrackSettings {
                check_templates: k,
                // no restarts from neutral, which depend on the lost frames
                reseed_frames: 0,
                ..TrackSettings::default()
            },
        )
    };
    let (one, three) = (with(1), with(3));
    assert_eq!(one.raw.mean_mm, three.raw.mean_mm);
    let (mut higher, mut gain) = (0, 0f32);
    for (a, b) in one.per_frame.iter().zip(&three.per_frame) {
        assert!(
            b.appearance >= a.appearance,
            "{} < {}",
            b.appearance,
            a.appearance
        );
        if b.appearance > a.appearance + 1e-4 {
            higher += 1;
        }
        gain = gain.max(b.appearance - a.appearance);
    }
    println!("higher on {higher} of 150 frames, by up to {gain:.3}");
    assert!(
        higher > 0 && gain > 0.005,
        "higher on {higher}, by up to {gain}"
    );
}

#[test]
fn the_noise_floor_scale_sets_the_gate_and_is_checked() {
    // the small model measures no observability: give every blendshape a floor of 0.05
    let mut m = (*model()).clone();
    m.observability = m
        .blendshapes
        .iter()
        .map(|name| ferncap_core::regress::observe::Observability {
            name: name.clone(),
            response: 1.0,
            pearson: 1.0,
            observed: true,
            floor: 0.05,
        })
        .collect();
    let m = Arc::new(m);
    let with = |noise_floor: bool, noise_floor_scale: f32| {
        eval_seed7_with(
            &m,
            TrackSettings {
                noise_floor,
                noise_floor_scale,
                ..TrackSettings::default()
            },
        )
    };
    // a scale of 0 gates nothing: the raw weights
    let (raw, zero) = (with(false, 1.0), with(true, 0.0));
    assert_eq!(raw.raw.mean_mm, zero.raw.mean_mm);
    assert_eq!(raw.weights.spurious, zero.weights.spurious);
    // a higher gate streams less of what the performance does not hold
    let (one, default, two) = (
        with(true, 1.0),
        with(true, TrackSettings::DEFAULT.noise_floor_scale),
        with(true, 2.0),
    );
    let s = [
        zero.weights.spurious,
        one.weights.spurious,
        default.weights.spurious,
        two.weights.spurious,
    ];
    println!("spurious at scales 0, 1, default, 2: {s:?}");
    assert!(s.windows(2).all(|w| w[1] <= w[0]), "{s:?}");
    assert!(s[3] < s[0], "{s:?}");
    // a negative or non-finite scale is refused
    for bad in [-0.5, f32::NAN, f32::INFINITY] {
        let settings = TrackSettings {
            noise_floor_scale: bad,
            ..TrackSettings::default()
        };
        let err = ferncap_core::track::Tracker::new(m.clone(), settings).err();
        assert!(
            err.is_some_and(|e| e.to_string().contains("noise-floor scale")),
            "{bad}"
        );
    }
}
