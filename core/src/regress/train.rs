//! Training the cascade (§4.1): Eqs. 1–7.
//!
//! For each stage t:
//! 1. draw U sample points ([`super::points`]);
//! 2. sample the appearance g of every training sample m at its current state S_m^{t−1};
//! 3. train F ferns in sequence on the residuals δŜ_m − δS_m^{f−1} (Eq. 3): each fern picks D
//!    features by correlation ([`super::select`], [`super::Selection`]), a hyperplane per
//!    feature ([`super::Split`]: through |C′| random samples as in Eq. 5, or along the
//!    correlated direction through one), and its bin outputs with shrinkage (Eq. 6); the
//!    residuals are updated after every fern (Eq. 4);
//! 4. update every sample's state (Eq. 2) and renormalise its quaternion.
//!
//! Residuals of the quaternion are taken after aligning the target's sign with the current
//! estimate (q and −q are the same rotation). Weights are never clamped mid-cascade.

use std::ops::ControlFlow;
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use super::cascade::{appearance, normalize_quat};
use super::hyperplane;
use super::points::{StagePoints, SurfaceSampler, balanced_beta};
use super::select::{
    Candidate, PairInverses, QuantizedRows, Rows, best, best_multi, center, covariances,
    pair_inverses, pair_variances,
};
use super::{
    Feature, FeatureKind, Model, Selection, ShakeRange, Split, Stage, TrainReport, TrainSettings,
};
use crate::camera::CameraRig;
use crate::dataset::ShapeMetric;
use crate::dataset::augment::{Sample, augment, distinct_expressions};
use crate::dataset::design::TrainingSet;
use crate::rig::Rig;
use crate::rng::Rng;
use crate::state::{FaceState, Flat, flat_quat_mut};
use crate::{Error, Result};

/// The revision of what training writes beyond the model format and the settings: raised
/// when the same set and settings train a different model under the same format, so that
/// caches keyed on it (`ferncap demo`'s built-in actor model) are retrained. 1 (stop 26): the
/// appearance check's templates average the stage-light renders alone. 2 (stop 29): a share
/// of the samples' initial expressions is drawn from the seed expressions alone
/// ([`crate::dataset::augment::SEED_EXPRESSION_SHARE`]). 3 (stop 30): feature selection
/// reads 16-bit rows ([`QuantizedRows`]). 4 (stop 34): the noise floors are measured with
/// tracking's second pass from the second stage ([`crate::track::LATER_PASSES_FROM`]).
pub const TRAINING_REVISION: u32 = 4;

/// Where training is, for progress reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainProgress {
    /// Stage being trained (0-based).
    pub stage: usize,
    pub stages: usize,
    /// Ferns done in this stage.
    pub fern: usize,
    pub ferns: usize,
}

impl TrainProgress {
    /// Fraction of all ferns done, in [0, 1].
    pub fn fraction(&self) -> f64 {
        (self.stage * self.ferns + self.fern) as f64 / (self.stages * self.ferns).max(1) as f64
    }
}

/// The candidate feature pool of a stage (§4.1.2): point pairs within `radius` mm on the
/// neutral whose two points have the same (non-empty) visibility. Multi-view: one candidate
/// per pair using all those cameras (rows are points). Stacked: one candidate per pair and
/// camera that sees it (rows are `u·C + c`).
///
/// Both kinds draw from the same point pairs, so the features experiment compares only the
/// feature type (a |C′|-dimensional difference split by a hyperplane, against |C′| separate
/// 1-D differences), as the paper's comparison in §4.1.1 does. The stacked pool is |C′|
/// times larger per pair, which is why it trains slower.
pub fn candidates(
    pos: &[Vec3],
    vis: &[u8],
    kind: FeatureKind,
    radius: f32,
    nc: usize,
) -> Vec<Candidate> {
    let r2 = radius * radius;
    let mut out = Vec::new();
    for u in 0..pos.len() {
        for s in u + 1..pos.len() {
            if (pos[u] - pos[s]).length_squared() >= r2 {
                continue;
            }
            match kind {
                FeatureKind::Multiview => {
                    if vis[u] == vis[s] && vis[u] != 0 {
                        out.push(Candidate {
                            ru: u as u32,
                            rs: s as u32,
                            u: u as u16,
                            s: s as u16,
                            cams: vis[u],
                        });
                    }
                }
                FeatureKind::Stacked => {
                    if vis[u] != vis[s] {
                        continue;
                    }
                    for c in 0..nc {
                        if vis[u] & (1 << c) != 0 {
                            out.push(Candidate {
                                ru: (u * nc + c) as u32,
                                rs: (s * nc + c) as u32,
                                u: u as u16,
                                s: s as u16,
                                cams: 1 << c,
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

/// A stage (no ferns yet) holding sampled points: SoA positions, `[j][axis][u]` deltas.
fn stage_points(pts: &StagePoints, nb: usize) -> Stage {
    let u_count = pts.pos0.len();
    Stage {
        points: u_count,
        pos0: (0..3)
            .flat_map(|a| pts.pos0.iter().map(move |p| p[a]))
            .collect(),
        deltas: {
            let mut d = Vec::with_capacity(nb * 3 * u_count);
            for j in 0..nb {
                for a in 0..3 {
                    d.extend(pts.deltas.iter().map(|pd| pd[j][a]));
                }
            }
            d
        },
        visibility: pts.visibility.clone(),
        foreshortening: pts.foreshortening.clone(),
        features: Vec::new(),
        bins: Vec::new(),
    }
}

/// Bin outputs (Eq. 6): the sum of the residuals in each bin divided by (ω + |Ω_b|).
pub fn bin_outputs(
    residuals: &[f32],
    dim: usize,
    bins: &[u16],
    nbins: usize,
    omega: f32,
) -> Vec<f32> {
    let mut sum = vec![0f64; nbins * dim];
    let mut count = vec![0usize; nbins];
    for (m, &b) in bins.iter().enumerate() {
        count[b as usize] += 1;
        let r = &residuals[m * dim..(m + 1) * dim];
        for (s, &v) in sum[b as usize * dim..(b as usize + 1) * dim]
            .iter_mut()
            .zip(r)
        {
            *s += v as f64;
        }
    }
    let mut out = vec![0f32; nbins * dim];
    for b in 0..nbins {
        let den = omega as f64 + count[b] as f64;
        if den > 0.0 {
            for k in 0..dim {
                out[b * dim + k] = (sum[b * dim + k] / den) as f32;
            }
        }
    }
    out
}

/// Aligns the target quaternion's sign with the current one (both flat states).
fn align_target(target: &mut [f32], current: &[f32]) {
    let c = Flat(current).quat();
    let t = flat_quat_mut(target);
    let dot: f32 = (0..4).map(|i| t[i] * c[i]).sum();
    if dot < 0.0 {
        for v in t {
            *v = -*v;
        }
    }
}

/// Trains a regressor on a rendered training set. `progress` is called when each stage
/// starts, after every tenth fern of a stage, and once at the end (`stage == stages`).
pub fn train(
    rig: &Rig,
    cams: &CameraRig,
    set: &TrainingSet,
    settings: &TrainSettings,
    shake: ShakeRange,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<Model> {
    train_cancellable(rig, cams, set, settings, shake, &|p| {
        if p.fern % 10 == 0 {
            progress(p);
        }
        ControlFlow::Continue(())
    })
}

/// [`train`] that can be stopped: `progress` is called when each stage starts, after every
/// fern, and once at the end (`stage == stages`), and training stops with
/// [`Error::Cancelled`] as soon as it answers `Break` (within one fern: a few milliseconds at
/// the paper's settings). The answers change nothing else: a run that is never cancelled
/// gives the same model as [`train`].
///
/// The steps: [`validate_set`]; the augmented samples and their flat states
/// ([`Samples::new`]); per stage, its points, the appearance rows ([`stage_rows`]), the
/// candidate pool ([`stage_pool`]), F ferns ([`train_fern`], each fitting its splits with
/// [`fit_splits`]) and the state update ([`advance_states`]); last, the appearance check and
/// the model ([`finish_model`]).
pub fn train_cancellable(
    rig: &Rig,
    cams: &CameraRig,
    set: &TrainingSet,
    settings: &TrainSettings,
    shake: ShakeRange,
    progress: &(dyn Fn(TrainProgress) -> ControlFlow<()> + Sync),
) -> Result<Model> {
    let report_progress = |stage: usize, fern: usize| match progress(TrainProgress {
        stage,
        stages: settings.stages,
        fern,
        ferns: settings.ferns,
    }) {
        ControlFlow::Continue(()) => Ok(()),
        ControlFlow::Break(()) => Err(Error::Cancelled),
    };
    let start = Instant::now();
    validate_set(rig, cams, set, settings)?;
    let nc = cams.len();
    let nb = rig.blendshape_count();
    let rng = Rng::new(settings.seed);
    let mut samples = Samples::new(rig, set, settings);
    let m = samples.len();
    let sampler = SurfaceSampler::new(rig, cams);
    let nbins = 1usize << settings.depth;
    let omega = settings.shrinkage * m as f32 / nbins as f32;
    let beta = {
        let resid = residuals(&samples.target, &samples.cur, samples.dim);
        balanced_beta(rig, &resid, samples.dim, settings.beta_balance)
    };
    let mut report = TrainReport {
        pairs: set.len(),
        samples: m,
        stage_error_mm: vec![samples.error_mm(set)],
        ..Default::default()
    };

    let mut stages = Vec::with_capacity(settings.stages);
    for t in 0..settings.stages {
        report_progress(t, 0)?;
        let mut srng = rng.fork(t as u64);
        let pts = sampler.sample(
            cams,
            settings.points,
            (settings.points as f32 * settings.eye_fraction).round() as usize,
            (settings.points as f32 * settings.motion_fraction).round() as usize,
            settings.min_foreshortening,
            &mut srng,
        )?;
        let mut stage = stage_points(&pts, nb);
        stage.features.reserve(settings.ferns * settings.depth);
        stage.bins.reserve(settings.ferns * nbins * samples.dim);
        let rows = stage_rows(&stage, cams, set, settings, &samples);
        let pool = stage_pool(t, &pts, &rows, settings, nc)?;
        report.pool_sizes.push(pool.cands.len());

        // Residuals δŜ_m = Ŝ_m − S_m^{t−1}.
        let mut resid = residuals(&samples.target, &samples.cur, samples.dim);
        let fit = FernFit {
            rows: &rows,
            pool: &pool,
            beta: &beta,
            settings,
            nc,
            dim: samples.dim,
            nbins,
            omega,
        };
        let mut scratch = FernScratch::new(settings.depth, m);
        for f in 0..settings.ferns {
            train_fern(&fit, &mut scratch, &mut resid, &mut srng, &mut stage);
            report_progress(t, f + 1)?;
        }
        advance_states(&mut samples.cur, &samples.target, &resid, samples.dim);
        report.stage_error_mm.push(samples.error_mm(set));
        stages.push(stage);
    }
    report_progress(settings.stages, 0)?;
    finish_model(
        rig,
        cams,
        set,
        settings,
        shake,
        &rng,
        &sampler,
        Trained {
            beta,
            metric: samples.metric,
            stages,
            report,
            start,
        },
    )
}

/// Checks the settings, the cameras and the training set against each other: the set's
/// level, view size, weight and view counts.
fn validate_set(
    rig: &Rig,
    cams: &CameraRig,
    set: &TrainingSet,
    settings: &TrainSettings,
) -> Result<()> {
    settings.validate()?;
    cams.validate()?;
    let nc = cams.len();
    let nb = rig.blendshape_count();
    if nc > 8 {
        return Err(Error::invalid("cameras", "at most 8 cameras are supported"));
    }
    if set.is_empty() {
        return Err(Error::invalid("training set", "is empty"));
    }
    if set.sampling != settings.sampling() {
        return Err(Error::invalid(
            "training set",
            format!(
                "is at level {} smoothed at radius {} and normalised at radius {}, but the settings sample level {} with smoothing {} and local normalisation {}",
                set.sampling.level,
                set.sampling.smoothing,
                set.sampling.local_norm,
                settings.sample_level,
                settings.smoothing,
                settings.local_norm
            ),
        ));
    }
    let (vw, vh) = cams.view_size();
    if (set.full_width, set.full_height) != (vw as usize, vh as usize) {
        return Err(Error::invalid(
            "training set",
            "view size does not match the cameras",
        ));
    }
    for (i, (s, img)) in set.states.iter().zip(&set.images).enumerate() {
        if s.weights.len() != nb {
            return Err(Error::invalid(
                "training set",
                format!(
                    "pair {i} has {} weights, the rig has {nb} blendshapes",
                    s.weights.len()
                ),
            ));
        }
        if img.count != nc {
            return Err(Error::invalid(
                "training set",
                format!("pair {i} has {} views, the camera rig has {nc}", img.count),
            ));
        }
    }
    Ok(())
}

/// The M augmented training samples (§4.1.3) and their flat states, `[m][dim]`.
struct Samples {
    metric: ShapeMetric,
    samples: Vec<Sample>,
    dim: usize,
    /// Current states S_m, updated after every stage.
    cur: Vec<f32>,
    /// Target states Ŝ_m.
    target: Vec<f32>,
}

impl Samples {
    fn new(rig: &Rig, set: &TrainingSet, settings: &TrainSettings) -> Self {
        let dim = FaceState::dim(rig.blendshape_count());
        let metric = ShapeMetric::new(rig, settings.metric_points, settings.seed ^ 0x3E7);
        let samples = augment(
            &set.states,
            &set.seed_expressions(),
            &metric,
            &settings.augmentation,
            settings.seed,
        );
        let m = samples.len();
        let mut cur = vec![0f32; m * dim];
        let mut target = vec![0f32; m * dim];
        for (i, s) in samples.iter().enumerate() {
            s.init.to_flat(&mut cur[i * dim..(i + 1) * dim]);
            set.states[s.pair].to_flat(&mut target[i * dim..(i + 1) * dim]);
        }
        Samples {
            metric,
            samples,
            dim,
            cur,
            target,
        }
    }

    fn len(&self) -> usize {
        self.samples.len()
    }

    /// Mean sparse-point distance of (at most about 2000 of) the current states to their
    /// pairs' true states, mm.
    fn error_mm(&self, set: &TrainingSet) -> f32 {
        let (m, dim) = (self.len(), self.dim);
        let step = (m / 2000).max(1);
        let picks: Vec<usize> = (0..m).step_by(step).collect();
        picks
            .iter()
            .map(|&i| {
                self.metric.state_distance(
                    &FaceState::from_flat(&self.cur[i * dim..(i + 1) * dim]),
                    &set.states[self.samples[i].pair],
                )
            })
            .sum::<f32>()
            / picks.len() as f32
    }
}

/// δŜ = Ŝ − S for every sample, the target's quaternion sign aligned with the current one.
fn residuals(target: &[f32], cur: &[f32], dim: usize) -> Vec<f32> {
    let mut resid = target.to_vec();
    resid
        .par_chunks_mut(dim)
        .zip(cur.par_chunks(dim))
        .for_each(|(r, c)| {
            align_target(r, c);
            for (a, b) in r.iter_mut().zip(c) {
                *a -= b;
            }
        });
    resid
}

/// A stage's appearance rows over the M samples.
struct StageRows {
    /// g: one row per point and camera (`u·C + c`).
    g: Vec<f32>,
    /// The paper's foreshortening projection, one row per point, ρ_u = α_u · g_u; empty
    /// unless `foreshortening`.
    rho: Vec<f32>,
    foreshortening: bool,
    /// Per-camera rows only matter where the camera sees the point (`None` for ρ rows).
    used: Option<Vec<bool>>,
    /// The selection rows in 16 bits, which the covariances read.
    quantized: QuantizedRows,
    m: usize,
}

impl StageRows {
    /// The rows features are selected on: ρ for the foreshortening selection, else g.
    fn selection(&self) -> Rows<'_> {
        let data = if self.foreshortening {
            &self.rho
        } else {
            &self.g
        };
        Rows { data, m: self.m }
    }
}

/// Samples the appearance of every sample at its current state at the stage's points, and
/// transposes it to rows over the samples ([`StageRows`]).
fn stage_rows(
    stage: &Stage,
    cams: &CameraRig,
    set: &TrainingSet,
    settings: &TrainSettings,
    samples: &Samples,
) -> StageRows {
    let (m, nc, u_count) = (samples.len(), cams.len(), stage.points);
    let gw = u_count * nc;
    let mut by_sample = vec![0f32; m * gw];
    by_sample
        .par_chunks_mut(gw)
        .zip(samples.cur.par_chunks(samples.dim))
        .zip(samples.samples.par_iter())
        .for_each_init(Vec::new, |pos, ((g, s), sample)| {
            appearance(
                stage,
                &cams.cameras,
                settings.sample_level,
                settings.intensity,
                s,
                &set.images[sample.pair],
                pos,
                g,
            )
        });
    // the transpose, in tiles of 16 rows (one cache line of a sample's values) × 256
    // samples, so that each line read is used whole
    const TILE_ROWS: usize = 16;
    const TILE_SAMPLES: usize = 256;
    let mut g_rows = vec![0f32; gw * m];
    g_rows
        .par_chunks_mut(TILE_ROWS * m)
        .enumerate()
        .for_each(|(t, tile)| {
            let r0 = t * TILE_ROWS;
            let nr = tile.len() / m;
            for k0 in (0..m).step_by(TILE_SAMPLES) {
                for k in k0..(k0 + TILE_SAMPLES).min(m) {
                    let src = &by_sample[k * gw + r0..k * gw + r0 + nr];
                    for (i, &v) in src.iter().enumerate() {
                        tile[i * m + k] = v;
                    }
                }
            }
        });
    drop(by_sample);
    let foreshortening = settings.features == FeatureKind::Multiview
        && settings.selection == Selection::Foreshortening;
    let rho: Vec<f32> = if foreshortening {
        let mut rho = vec![0f32; u_count * m];
        rho.par_chunks_mut(m).enumerate().for_each(|(u, row)| {
            for c in 0..nc {
                let a = stage.foreshortening[u * nc + c];
                if a != 0.0 {
                    for (r, &g) in row
                        .iter_mut()
                        .zip(&g_rows[(u * nc + c) * m..(u * nc + c + 1) * m])
                    {
                        *r += a * g;
                    }
                }
            }
        });
        rho
    } else {
        Vec::new()
    };
    let used: Option<Vec<bool>> = (!foreshortening).then(|| {
        (0..u_count * nc)
            .map(|r| stage.visibility[r / nc] & (1 << (r % nc)) != 0)
            .collect()
    });
    let quantized = QuantizedRows::new(
        Rows {
            data: if foreshortening { &rho } else { &g_rows },
            m,
        },
        used.as_deref(),
    );
    StageRows {
        g: g_rows,
        rho,
        foreshortening,
        used,
        quantized,
        m,
    }
}

/// A stage's candidate features with the statistics selection needs of them.
struct Pool {
    cands: Vec<Candidate>,
    /// Var(ρ_u − ρ_s) per candidate (1-D scoring); empty with `inverses`.
    var_pair: Vec<f32>,
    /// Per-pair inverse covariances (the multiple correlation of multi-view features).
    inverses: Option<PairInverses>,
}

/// The candidate pool of stage `t` ([`candidates`]) and its statistics; no pair within the
/// radius is an error.
fn stage_pool(
    t: usize,
    pts: &StagePoints,
    rows: &StageRows,
    settings: &TrainSettings,
    nc: usize,
) -> Result<Pool> {
    let cands = candidates(
        &pts.pos0,
        &pts.visibility,
        settings.features,
        settings.pair_radius_mm,
        nc,
    );
    if cands.is_empty() {
        return Err(Error::invalid(
            "features",
            format!(
                "stage {t} found no point pairs within {} mm",
                settings.pair_radius_mm
            ),
        ));
    }
    let sel = rows.selection();
    let (var_pair, inverses) =
        if settings.features == FeatureKind::Multiview && !rows.foreshortening {
            (Vec::new(), Some(pair_inverses(sel, &cands, nc)))
        } else {
            (pair_variances(sel, &cands), None)
        };
    Ok(Pool {
        cands,
        var_pair,
        inverses,
    })
}

/// What every fern of a stage is fitted on.
struct FernFit<'a> {
    rows: &'a StageRows,
    pool: &'a Pool,
    beta: &'a [f32],
    settings: &'a TrainSettings,
    nc: usize,
    dim: usize,
    nbins: usize,
    omega: f32,
}

/// Buffers reused from fern to fern.
struct FernScratch {
    /// The D residual projections y, centred, `[d][m]`.
    ys: Vec<Vec<f32>>,
    cov: Vec<f32>,
    /// Every sample's bin.
    bins: Vec<u16>,
    /// δ′ of the feature being split, `[m][k]`.
    values: Vec<f32>,
}

impl FernScratch {
    fn new(depth: usize, m: usize) -> Self {
        FernScratch {
            ys: vec![vec![0f32; m]; depth],
            cov: Vec::new(),
            bins: vec![0u16; m],
            values: Vec::new(),
        }
    }
}

/// Trains one fern on the residuals: D random projections of them, the features and splits
/// ([`fit_splits`]), the bin outputs (Eq. 6), and the residuals' update (Eq. 4). The fern's
/// features and bins are appended to `stage`.
fn train_fern(
    fit: &FernFit<'_>,
    scratch: &mut FernScratch,
    resid: &mut [f32],
    srng: &mut Rng,
    stage: &mut Stage,
) {
    let (depth, dim) = (fit.settings.depth, fit.dim);
    // D random projections of the residuals.
    let dirs: Vec<Vec<f32>> = (0..depth)
        .map(|_| fit.beta.iter().map(|&b| b * srng.symmetric(1.0)).collect())
        .collect();
    let r_all: &[f32] = resid;
    scratch
        .ys
        .par_iter_mut()
        .zip(dirs.par_iter())
        .for_each(|(y, v)| {
            for (k, yk) in y.iter_mut().enumerate() {
                let r = &r_all[k * dim..(k + 1) * dim];
                *yk = r.iter().zip(v).map(|(a, b)| a * b).sum();
            }
        });
    let var_y = center(&mut scratch.ys);
    covariances(
        &fit.rows.quantized,
        &scratch.ys,
        fit.rows.used.as_deref(),
        &mut scratch.cov,
    );
    scratch.bins.iter_mut().for_each(|b| *b = 0);
    fit_splits(fit, scratch, &var_y, srng, &mut stage.features);
    let out = bin_outputs(resid, dim, &scratch.bins, fit.nbins, fit.omega);
    resid
        .par_chunks_mut(dim)
        .zip(scratch.bins.par_iter())
        .for_each(|(r, &b)| {
            for (a, o) in r
                .iter_mut()
                .zip(&out[b as usize * dim..(b as usize + 1) * dim])
            {
                *a -= o;
            }
        });
    stage.bins.extend_from_slice(&out);
}

/// Picks a fern's D features by correlation with the projections and a split hyperplane for
/// each, and sets every sample's bin bits in `scratch.bins`.
fn fit_splits(
    fit: &FernFit<'_>,
    scratch: &mut FernScratch,
    var_y: &[f32],
    srng: &mut Rng,
    features: &mut Vec<Feature>,
) {
    let (depth, nc, m) = (fit.settings.depth, fit.nc, fit.rows.m);
    let (pool, g_rows) = (fit.pool, &fit.rows.g);
    let mut chosen: Vec<usize> = Vec::with_capacity(depth);
    for (d, &vy) in var_y.iter().enumerate() {
        let ci = match &pool.inverses {
            Some(inv) => best_multi(inv, &scratch.cov, d, depth, vy, &chosen),
            None => best(
                &pool.cands,
                &pool.var_pair,
                &scratch.cov,
                d,
                depth,
                vy,
                &chosen,
            ),
        }
        .unwrap_or_else(|| srng.below(pool.cands.len()));
        chosen.push(ci);
        let c = pool.cands[ci];
        let cam_list: Vec<usize> = (0..nc).filter(|&k| c.cams & (1 << k) != 0).collect();
        let k = cam_list.len();
        // δ′ for every sample, [m][k]
        let values = &mut scratch.values;
        values.resize(m * k, 0.0);
        for (i, &cam) in cam_list.iter().enumerate() {
            let gu = &g_rows[(c.u as usize * nc + cam) * m..(c.u as usize * nc + cam + 1) * m];
            let gs = &g_rows[(c.s as usize * nc + cam) * m..(c.s as usize * nc + cam + 1) * m];
            for j in 0..m {
                values[j * k + i] = gu[j] - gs[j];
            }
        }
        let plane = split_plane(values, k, &scratch.ys[d], fit.settings.split, srng);
        for (j, b) in scratch.bins.iter_mut().enumerate() {
            if hyperplane::side(&plane, &values[j * k..(j + 1) * k]) {
                *b |= 1 << d;
            }
        }
        features.push(Feature {
            u: c.u,
            s: c.s,
            cams: c.cams,
            plane,
        });
    }
}

/// The split of a k-dimensional feature whose values are `values` (`[m][k]`): for k > 1
/// with the correlated rule, the least-squares direction of the projection `y` through one
/// random sample; otherwise Eq. 5, a hyperplane through k random samples (for k = 1 a random
/// sample's value), retried while degenerate; a degenerate feature (e.g. constant) splits its
/// first dimension at its mean.
fn split_plane(values: &[f32], k: usize, y: &[f32], split: Split, srng: &mut Rng) -> Vec<f32> {
    let m = values.len() / k;
    let mut plane = None;
    if k > 1 && split == Split::Correlated {
        plane = hyperplane::correlated(values, k, y, srng.below(m));
    }
    for _ in 0..64 {
        if plane.is_some() {
            break;
        }
        let picks = srng.distinct(m, k);
        let pr: Vec<&[f32]> = picks.iter().map(|&p| &values[p * k..(p + 1) * k]).collect();
        plane = hyperplane::through_points(&pr);
    }
    plane.unwrap_or_else(|| {
        let mean = (0..m).map(|j| values[j * k]).sum::<f32>() / m as f32;
        let mut h = vec![0.0; k + 1];
        h[0] = 1.0;
        h[k] = -mean;
        h
    })
}

/// Eq. 2: S^t = S^{t−1} + R^t = Ŝ − (remaining residual), quaternions renormalised.
fn advance_states(cur: &mut [f32], target: &[f32], resid: &[f32], dim: usize) {
    cur.par_chunks_mut(dim)
        .zip(target.par_chunks(dim))
        .zip(resid.par_chunks(dim))
        .for_each(|((c, tg), r)| {
            let mut tg = tg.to_vec();
            align_target(&mut tg, c);
            for ((cv, &t), &rv) in c.iter_mut().zip(&tg).zip(r) {
                *cv = t - rv;
            }
            normalize_quat(c);
        });
}

/// What the cascade's training produced, for [`finish_model`].
struct Trained {
    beta: Vec<f32>,
    metric: ShapeMetric,
    stages: Vec<Stage>,
    report: TrainReport,
    start: Instant,
}

/// The model: the trained stages with the set's distinct expressions and transforms, and the
/// appearance check (points of its own, templates per training expression).
#[allow(clippy::too_many_arguments)]
fn finish_model(
    rig: &Rig,
    cams: &CameraRig,
    set: &TrainingSet,
    settings: &TrainSettings,
    shake: ShakeRange,
    rng: &Rng,
    sampler: &SurfaceSampler<'_>,
    trained: Trained,
) -> Result<Model> {
    let Trained {
        beta,
        metric,
        stages,
        mut report,
        start,
    } = trained;
    let nb = rig.blendshape_count();
    let dim = FaceState::dim(nb);
    let expressions = distinct_expressions(&set.states);
    let mut transforms: Vec<([f32; 4], [f32; 3])> = Vec::new();
    for s in &set.states {
        let tr = (s.rotation.to_array(), s.translation.to_array());
        if !transforms.contains(&tr) {
            transforms.push(tr);
        }
    }
    let mut crng = rng.fork(0xC4EC);
    let check_pts = sampler.sample(
        cams,
        super::check::CHECK_POINTS,
        0,
        0,
        settings.min_foreshortening,
        &mut crng,
    )?;
    let expr_of: Vec<usize> = set
        .states
        .iter()
        .map(|s| {
            expressions
                .iter()
                .position(|e| *e == s.weights)
                .unwrap_or(0)
        })
        .collect();
    let truths: Vec<Vec<f32>> = set
        .states
        .iter()
        .map(|s| {
            let mut v = vec![0f32; dim];
            s.to_flat(&mut v);
            v
        })
        .collect();
    // Templates for the expressions shown under the stage light, from those renders alone
    // (every pair when none is marked: a stream that does not say).
    let template_pair = |i: usize| set.is_seed_pair(i);
    let mut templated = vec![false; expressions.len()];
    for (i, &e) in expr_of.iter().enumerate() {
        if template_pair(i) {
            templated[e] = true;
        }
    }
    let check_expressions: Vec<u32> = (0..expressions.len())
        .filter(|&e| templated[e])
        .map(|e| e as u32)
        .collect();
    let check_normals: Vec<f32> = check_expressions
        .par_iter()
        .map(|&e| &expressions[e as usize])
        .flat_map_iter(|e| {
            check_pts
                .normals(rig, e)
                .into_iter()
                .flat_map(|n| n.to_array())
        })
        .collect();
    let check = super::check::AppearanceCheck::build(
        stage_points(&check_pts, nb),
        check_normals,
        &cams.cameras,
        settings.sample_level,
        settings.intensity,
        check_expressions,
        (0..set.len())
            .filter(|&i| template_pair(i))
            .map(|i| (expr_of[i], truths[i].as_slice(), &set.images[i])),
    );
    report.seconds = start.elapsed().as_secs_f64();
    Ok(Model {
        rig_name: rig.name().to_string(),
        rig_source: rig.source().to_string(),
        blendshapes: rig.blendshape_names(),
        cameras: cams.clone(),
        settings: settings.clone(),
        shake,
        beta,
        metric,
        expressions,
        transforms,
        stages,
        report,
        observability: Vec::new(),
        check,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shrinkage_follows_eq6() {
        // two bins; bin 0 holds residuals 1, 3 (sum 4), bin 1 holds 10 (sum 10); ω = 2
        let resid = [1.0, 3.0, 10.0];
        let out = bin_outputs(&resid, 1, &[0, 0, 1], 2, 2.0);
        assert!((out[0] - 4.0 / (2.0 + 2.0)).abs() < 1e-6);
        assert!((out[1] - 10.0 / (2.0 + 1.0)).abs() < 1e-6);
        // ω = 0 gives the plain mean
        let out = bin_outputs(&resid, 1, &[0, 0, 1], 2, 0.0);
        assert!((out[0] - 2.0).abs() < 1e-6 && (out[1] - 10.0).abs() < 1e-6);
        // an empty bin outputs zero
        let out = bin_outputs(&resid, 1, &[0, 0, 0], 2, 1.0);
        assert_eq!(out[1], 0.0);
    }

    #[test]
    fn candidate_pools() {
        let pos = vec![
            Vec3::ZERO,
            Vec3::new(5.0, 0.0, 0.0),
            Vec3::new(20.0, 0.0, 0.0),
            Vec3::new(0.0, 3.0, 0.0),
        ];
        let vis = vec![0b11, 0b11, 0b11, 0b01];
        let md = candidates(&pos, &vis, FeatureKind::Multiview, 10.0, 2);
        // (0,1) same visibility and close; (0,3),(1,3) differ in visibility; 2 is far
        assert_eq!(md.len(), 1);
        assert_eq!((md[0].u, md[0].s, md[0].cams), (0, 1, 0b11));
        let st = candidates(&pos, &vis, FeatureKind::Stacked, 10.0, 2);
        // the same pair (0,1), once per camera
        assert_eq!(st.len(), 2);
        assert!(st.iter().all(|c| c.cams.count_ones() == 1));
        assert!(st.iter().any(|c| c.u == 0
            && c.s == 1
            && c.cams == 0b10
            && c.ru == 1
            && c.rs == 3));
    }
}
