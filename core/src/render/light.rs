//! Lighting: second-order spherical-harmonic (SH9) irradiance from light probes or built-in
//! presets, plus an optional directional key light. Lambertian only.
//!
//! Directions are in rig space (+Y up, the face looks toward +Z). Light probes are
//! equirectangular (lat-long) images: image row 0 is straight up (+Y); the image centre
//! (u = 0.5, v = 0.5) is the direction +Z, so light from the probe's centre falls on the face;
//! u increases toward +X (the subject's left) at u = 0.75.
//!
//! Irradiance follows Ramamoorthi and Hanrahan (2001): radiance is projected onto the nine real
//! SH basis functions and convolved with the clamped cosine (Â0 = π, Â1 = 2π/3, Â2 = π/4).
//! Probes are normalised so that their mean irradiance over all normals is 1; `intensity`
//! scales from there.

use std::path::Path;

use glam::{Quat, Vec3};

use crate::{Error, Result};

/// The nine real SH basis functions at unit direction `d`.
#[inline]
pub fn sh9_basis(d: Vec3) -> [f32; 9] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// The 12 unit vertices of an icosahedron (0, ±1, ±φ) and their cyclic permutations: a
/// spherical 5-design (the mean of any polynomial of degree ≤ 5 over them is its mean over
/// the sphere).
fn icosahedron() -> [Vec3; 12] {
    let phi = (1.0 + 5f32.sqrt()) / 2.0;
    let mut out = [Vec3::ZERO; 12];
    let mut k = 0;
    for (a, b) in [(1.0, phi), (1.0, -phi), (-1.0, phi), (-1.0, -phi)] {
        for v in [
            Vec3::new(0.0, a, b),
            Vec3::new(a, b, 0.0),
            Vec3::new(b, 0.0, a),
        ] {
            out[k] = v.normalize();
            k += 1;
        }
    }
    out
}

/// Clamped-cosine convolution weights per coefficient.
const A_HAT: [f32; 9] = [
    std::f32::consts::PI,
    2.0 * std::f32::consts::PI / 3.0,
    2.0 * std::f32::consts::PI / 3.0,
    2.0 * std::f32::consts::PI / 3.0,
    std::f32::consts::FRAC_PI_4,
    std::f32::consts::FRAC_PI_4,
    std::f32::consts::FRAC_PI_4,
    std::f32::consts::FRAC_PI_4,
    std::f32::consts::FRAC_PI_4,
];

/// SH9 projection of an environment's luminance radiance, normalised to mean irradiance 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Environment {
    pub name: String,
    /// Radiance SH coefficients L_lm (luminance).
    pub sh: [f32; 9],
}

impl Environment {
    /// Irradiance at unit normal `n` (environment frame).
    #[inline]
    pub fn irradiance(&self, n: Vec3) -> f32 {
        let y = sh9_basis(n);
        let mut e = 0.0;
        for i in 0..9 {
            e += A_HAT[i] * self.sh[i] * y[i];
        }
        e.max(0.0)
    }

    /// The mean irradiance over all normals: π·L00·Y00 (1 for a normalised environment).
    pub fn mean_irradiance(&self) -> f32 {
        std::f32::consts::PI * self.sh[0] * 0.282_095
    }

    /// Normalises so that the mean irradiance over all normals is 1
    /// ([`Self::mean_irradiance`]).
    fn normalised(mut self) -> Result<Self> {
        let mean = self.mean_irradiance();
        if !(mean.is_finite() && mean > 1e-12) {
            return Err(Error::image(&self.name, "environment has no light"));
        }
        for c in &mut self.sh {
            *c /= mean;
        }
        Ok(self)
    }

    /// This environment turned by `rotation` (environment → new frame): the SH9 of
    /// L(R⁻¹ d), so that `rotated(R).irradiance(n)` is `irradiance(R⁻¹ n)`. Exact: a band-≤2
    /// function turned is band-≤2 again, and its coefficients are averages of products of
    /// two such functions (degree ≤ 4), which the icosahedron's 12 vertices, a spherical
    /// 5-design, average exactly.
    pub fn rotated(&self, rotation: Quat) -> Environment {
        let inv = rotation.inverse();
        let mut sh = [0f32; 9];
        for v in icosahedron() {
            let radiance: f32 = sh9_basis(inv * v)
                .iter()
                .zip(&self.sh)
                .map(|(y, c)| y * c)
                .sum();
            for (o, y) in sh.iter_mut().zip(sh9_basis(v)) {
                *o += radiance * y * (4.0 * std::f32::consts::PI / 12.0);
            }
        }
        Environment {
            name: self.name.clone(),
            sh,
        }
    }

    /// Several environments at once, each turned by its rotation and weighted (weights ≥ 0,
    /// not all 0), normalised: the light of a stage lit by several sources, such as a key
    /// and a fill from opposite sides, which no single probe shows.
    pub fn mix(name: &str, parts: &[(&Environment, Quat, f32)]) -> Result<Self> {
        if parts.iter().any(|p| !(p.2.is_finite() && p.2 >= 0.0)) {
            return Err(Error::invalid(
                "light mix",
                "weights must be finite and ≥ 0".to_string(),
            ));
        }
        let mut sh = [0f32; 9];
        for &(env, rotation, w) in parts {
            for (o, c) in sh.iter_mut().zip(env.rotated(rotation).sh) {
                *o += w * c;
            }
        }
        Environment {
            name: name.to_string(),
            sh,
        }
        .normalised()
    }

    /// From directional lights `(direction toward the light, irradiance)` plus uniform
    /// ambient radiance, normalised.
    pub fn from_lights(name: &str, lights: &[(Vec3, f32)], ambient: f32) -> Result<Self> {
        let mut sh = [0f32; 9];
        sh[0] = ambient * 4.0 * std::f32::consts::PI * 0.282_095;
        for &(d, e) in lights {
            let y = sh9_basis(d.normalize_or(Vec3::Y));
            for i in 0..9 {
                sh[i] += e * y[i];
            }
        }
        Environment {
            name: name.to_string(),
            sh,
        }
        .normalised()
    }

    /// Projects an equirectangular luminance image (`width × height`, row-major) onto SH9.
    pub fn from_latlong(name: &str, width: usize, height: usize, luma: &[f32]) -> Result<Self> {
        if width < 2 || height < 2 || luma.len() != width * height {
            return Err(Error::image(
                name,
                "light probe must be an equirectangular image of at least 2×2",
            ));
        }
        if luma.iter().any(|v| !v.is_finite()) {
            return Err(Error::image(
                name,
                "light probe has non-finite (NaN or infinite) pixels",
            ));
        }
        let mut sh = [0f64; 9];
        let dphi = 2.0 * std::f64::consts::PI / width as f64;
        let dtheta = std::f64::consts::PI / height as f64;
        for j in 0..height {
            let theta = (j as f64 + 0.5) * dtheta;
            let w = theta.sin() * dtheta * dphi;
            for i in 0..width {
                let phi = (i as f64 + 0.5) * dphi - std::f64::consts::PI;
                let d = Vec3::new(
                    (theta.sin() * phi.sin()) as f32,
                    theta.cos() as f32,
                    (theta.sin() * phi.cos()) as f32,
                );
                let y = sh9_basis(d);
                let l = luma[j * width + i].max(0.0) as f64 * w;
                for k in 0..9 {
                    sh[k] += l * y[k] as f64;
                }
            }
        }
        Environment {
            name: name.to_string(),
            sh: sh.map(|v| v as f32),
        }
        .normalised()
    }

    /// Loads an `.exr` or `.hdr` equirectangular light probe (a regular file of at most
    /// [`crate::limits::MAX_IMAGE_FILE_BYTES`], at most
    /// [`crate::limits::MAX_PROBE_PIXELS`] pixels).
    pub fn load_probe(path: &Path) -> Result<Self> {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let what = path.display().to_string();
        let bytes =
            crate::limits::read_file(path, crate::limits::MAX_IMAGE_FILE_BYTES, "light probe")?;
        let img = crate::limits::decode_image(&bytes, &what, crate::limits::MAX_PROBE_PIXELS)
            .map_err(|e| Error::image(&what, format!("cannot decode light probe: {e}")))?;
        let rgb = img.to_rgb32f();
        // Downsample to at most 256 columns: SH9 needs no more.
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let step = (w / 256).max(1);
        let (sw, sh) = (w / step, h / step);
        let mut luma = vec![0f32; sw * sh];
        for y in 0..sh {
            for x in 0..sw {
                let mut acc = 0.0;
                for yy in 0..step {
                    for xx in 0..step {
                        let p = rgb.get_pixel((x * step + xx) as u32, (y * step + yy) as u32);
                        acc += 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2];
                    }
                }
                luma[y * sw + x] = acc / (step * step) as f32;
            }
        }
        Self::from_latlong(&name, sw, sh, &luma).map_err(|e| Error::image(&what, e.to_string()))
    }
}

/// Built-in light presets that need no files: `(name, description)`.
pub const LIGHT_PRESETS: &[(&str, &str)] = &[
    (
        "studio",
        "key light from the upper subject's right, soft fill, rim and ambient",
    ),
    ("flat", "uniform ambient light"),
    ("overhead", "strong top light with dim ambient"),
    ("side-left", "hard light from the subject's left"),
    ("side-right", "hard light from the subject's right"),
    ("dim", "low-key front light"),
];

/// The built-in environment called `name`.
pub fn preset_environment(name: &str) -> Option<Environment> {
    let lights: (&[(Vec3, f32)], f32) = match name {
        "studio" => (
            &[
                (Vec3::new(-0.6, 0.6, 0.8), 2.2),
                (Vec3::new(0.8, 0.1, 0.6), 0.7),
                (Vec3::new(0.0, 0.4, -1.0), 0.5),
            ],
            0.12,
        ),
        "flat" => (&[], 1.0),
        "overhead" => (&[(Vec3::new(0.0, 1.0, 0.25), 2.5)], 0.1),
        "side-left" => (&[(Vec3::new(1.0, 0.2, 0.3), 2.5)], 0.12),
        "side-right" => (&[(Vec3::new(-1.0, 0.2, 0.3), 2.5)], 0.12),
        "dim" => (&[(Vec3::new(0.0, 0.2, 1.0), 1.0)], 0.05),
        _ => return None,
    };
    Environment::from_lights(name, lights.0, lights.1).ok()
}

/// A directional key light, in addition to the environment: Lambert `max(0, n·l)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyLight {
    /// Unit direction toward the light, rig space.
    pub direction: Vec3,
    /// Irradiance at normal incidence (the environment's mean irradiance is 1).
    pub intensity: f32,
}

/// A complete lighting condition: an environment under a rotation and intensity, and an
/// optional key light. Brightness is linear scene radiance before the sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    pub environment: Environment,
    /// Environment → rig rotation.
    pub rotation: Quat,
    pub intensity: f32,
    pub key: Option<KeyLight>,
}

impl Lighting {
    pub fn new(environment: Environment) -> Self {
        Lighting {
            environment,
            rotation: Quat::IDENTITY,
            intensity: 1.0,
            key: None,
        }
    }

    /// A preset name, or an `.exr`/`.hdr` probe file.
    pub fn load(spec: &str) -> Result<Self> {
        if let Some(env) = preset_environment(spec) {
            return Ok(Lighting::new(env));
        }
        let path = Path::new(spec);
        if !path.exists() {
            let names: Vec<&str> = LIGHT_PRESETS.iter().map(|p| p.0).collect();
            return Err(Error::invalid(
                "light",
                format!(
                    "{spec:?} is neither a preset ({}) nor a file",
                    names.join(", ")
                ),
            ));
        }
        Ok(Lighting::new(Environment::load_probe(path)?))
    }

    /// Total irradiance at a rig-space unit normal.
    #[inline]
    pub fn irradiance(&self, n: Vec3) -> f32 {
        self.irradiance_with(glam::Mat3::from_quat(self.rotation.inverse()), n)
    }

    /// [`Self::irradiance`] with the environment's inverse rotation precomputed.
    #[inline]
    pub fn irradiance_with(&self, inv_rotation: glam::Mat3, n: Vec3) -> f32 {
        let mut e = self.intensity * self.environment.irradiance(inv_rotation * n);
        if let Some(k) = self.key {
            e += k.intensity * n.dot(k.direction).max(0.0);
        }
        e
    }
}

impl Lighting {
    /// The lighting after a subsurface-like softening: the irradiance convolved with a
    /// spherical Gaussian of width `sigma` radians, that is SH band l damped by
    /// `exp(−l(l+1)σ²/2)`. A key light is first folded into the environment as the SH9
    /// projection of a directional light (its irradiance `max(0, n·l)` to second order), so
    /// it softens alike.
    pub fn softened(&self, sigma: f32) -> Lighting {
        let mut env = self.environment.clone();
        if let Some(k) = self.key
            && self.intensity > 0.0
        {
            let d = self.rotation.inverse() * k.direction.normalize_or(Vec3::Y);
            let y = sh9_basis(d);
            for (c, y) in env.sh.iter_mut().zip(y) {
                *c += k.intensity / self.intensity * y;
            }
        }
        let g = |l: f32| (-l * (l + 1.0) * sigma * sigma / 2.0).exp();
        let (g1, g2) = (g(1.0), g(2.0));
        for (i, c) in env.sh.iter_mut().enumerate() {
            *c *= match i {
                0 => 1.0,
                1..=3 => g1,
                _ => g2,
            };
        }
        Lighting {
            environment: env,
            rotation: self.rotation,
            intensity: self.intensity,
            key: if self.intensity > 0.0 { None } else { self.key },
        }
    }

    /// The directional lights a specular lobe reflects, rig space: the environment's
    /// dominant direction (that of its l = 1 band, with the irradiance of the directional
    /// light that has this band) and the key light; `(unit direction toward the light,
    /// irradiance at normal incidence)`, zero irradiance where there is none.
    pub fn specular_lights(&self) -> [(Vec3, f32); 2] {
        let sh = &self.environment.sh;
        // Y_1m = 0.488603 (y, z, x): a directional light E from d has L_1 = 0.488603 E d.
        let l1 = Vec3::new(sh[3], sh[1], sh[2]);
        let env = if l1.length() > 1e-9 {
            (
                self.rotation * l1.normalize(),
                self.intensity * l1.length() / 0.488_603,
            )
        } else {
            (Vec3::Y, 0.0)
        };
        let key = self
            .key
            .map(|k| (k.direction.normalize_or(Vec3::Y), k.intensity))
            .unwrap_or((Vec3::Y, 0.0));
        [env, key]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turned_environment_lights_as_the_lighting_rotation_does() {
        let env = preset_environment("side-left").unwrap();
        let mut rng = crate::rng::Rng::new(7);
        for _ in 0..20 {
            let q = Quat::from_euler(
                glam::EulerRot::YXZ,
                rng.symmetric(3.1),
                rng.symmetric(1.5),
                rng.symmetric(3.1),
            );
            let turned = env.rotated(q);
            let mut lit = Lighting::new(env.clone());
            lit.rotation = q;
            for _ in 0..20 {
                let n = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
                let (a, b) = (turned.irradiance(n), lit.irradiance(n));
                assert!((a - b).abs() < 1e-4, "{a} against {b} at {n} under {q}");
            }
        }
        // identity keeps the coefficients
        for (a, b) in env.rotated(Quat::IDENTITY).sh.iter().zip(&env.sh) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn a_mix_of_opposite_lights_keeps_band_2_and_cancels_band_1() {
        let left = preset_environment("side-left").unwrap();
        // side-left turned half a turn about the vertical: light from the other side
        let half = Quat::from_rotation_y(std::f32::consts::PI);
        let m =
            Environment::mix("both", &[(&left, Quat::IDENTITY, 1.0), (&left, half, 1.0)]).unwrap();
        let band = |e: &Environment, r: std::ops::Range<usize>| {
            e.sh[r].iter().map(|v| v * v).sum::<f32>().sqrt() / e.sh[0]
        };
        // mean irradiance 1, as every environment
        assert!((m.mean_irradiance() - 1.0).abs() < 1e-5);
        assert!(band(&m, 1..4) < 0.5 * band(&left, 1..4), "{m:?}");
        assert!(band(&m, 4..9) > 0.5 * band(&left, 4..9), "{m:?}");
        // both sides lit alike
        let (a, b) = (m.irradiance(Vec3::X), m.irradiance(Vec3::NEG_X));
        assert!((a - b).abs() < 1e-4 * a.abs().max(1.0), "{a} {b}");
        // one part at weight 1 is that part, turned
        let one =
            Environment::mix("one", &[(&left, half, 2.0), (&left, Quat::IDENTITY, 0.0)]).unwrap();
        for (a, b) in one.sh.iter().zip(left.rotated(half).sh) {
            assert!((a - b).abs() < 1e-5);
        }
        assert!(Environment::mix("bad", &[(&left, half, -1.0)]).is_err());
        assert!(Environment::mix("none", &[(&left, half, 0.0)]).is_err());
    }

    #[test]
    fn softening_damps_each_band_by_its_gaussian() {
        let sigma = 30f32.to_radians();
        let mut l = Lighting::new(preset_environment("side-left").unwrap());
        l.rotation = Quat::from_rotation_y(0.4);
        l.intensity = 1.3;
        let s = l.softened(sigma);
        let g1 = (-sigma * sigma).exp();
        let g2 = (-3.0 * sigma * sigma).exp();
        for i in 0..9 {
            let g = [1.0, g1, g1, g1, g2, g2, g2, g2, g2][i];
            assert!((s.environment.sh[i] - g * l.environment.sh[i]).abs() < 1e-6);
        }
        // the mean irradiance (band 0) is kept, the contrast between sides falls
        let (a, b) = (l.irradiance(Vec3::X), l.irradiance(Vec3::NEG_X));
        let (sa, sb) = (s.irradiance(Vec3::X), s.irradiance(Vec3::NEG_X));
        assert!(sa - sb < a - b && sa - sb > 0.0);
        // zero width changes nothing
        assert_eq!(l.softened(0.0), l);
        // a key light is folded in: its irradiance, to second order, then softened
        let mut k = Lighting::new(preset_environment("flat").unwrap());
        k.key = Some(KeyLight {
            direction: Vec3::Z,
            intensity: 2.0,
        });
        let ks = k.softened(0.0);
        assert!(ks.key.is_none());
        assert!((ks.irradiance(Vec3::Z) - k.irradiance(Vec3::Z)).abs() < 0.15);
        assert!(ks.irradiance(Vec3::Z) > ks.irradiance(Vec3::X));
    }

    #[test]
    fn specular_lights_point_at_the_dominant_light() {
        let l = Lighting::new(preset_environment("side-left").unwrap());
        let [(d, e), (_, k)] = l.specular_lights();
        assert!(d.dot(Vec3::new(1.0, 0.2, 0.3).normalize()) > 0.99, "{d}");
        assert!(e > 0.5 && k == 0.0, "{e} {k}");
        let mut r = l.clone();
        r.rotation = Quat::from_rotation_y(std::f32::consts::PI);
        assert!(r.specular_lights()[0].0.x < -0.9);
        let [(_, flat), _] = Lighting::new(preset_environment("flat").unwrap()).specular_lights();
        assert_eq!(flat, 0.0);
    }

    #[test]
    fn uniform_environment_gives_uniform_irradiance() {
        let env = preset_environment("flat").unwrap();
        for d in [
            Vec3::X,
            Vec3::Y,
            Vec3::NEG_Z,
            Vec3::new(1.0, 1.0, 1.0).normalize(),
        ] {
            assert!((env.irradiance(d) - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn directional_light_is_a_clamped_cosine() {
        // A lat-long image that is bright only near +Z approximates a directional light.
        let (w, h) = (256, 128);
        let mut luma = vec![0.0f32; w * h];
        luma[(h / 2) * w + w / 2] = 1.0;
        let env = Environment::from_latlong("spot", w, h, &luma).unwrap();
        let front = env.irradiance(Vec3::Z);
        let side = env.irradiance(Vec3::X);
        let back = env.irradiance(Vec3::NEG_Z);
        assert!(front > side && side > back, "{front} {side} {back}");
        // Order-2 SH of a delta light: E(θ) ∝ 1/4 + cos θ/2 + 5/16 P2(cos θ), so
        // E(90°)/E(0°) = (1/4 − 5/32) / (1/4 + 1/2 + 5/16) ≈ 0.088.
        assert!((side / front - 0.088).abs() < 0.02, "{}", side / front);
    }

    #[test]
    fn rotation_moves_the_light() {
        let mut l = Lighting::new(preset_environment("side-left").unwrap());
        let left = l.irradiance(Vec3::X);
        l.rotation = Quat::from_rotation_y(std::f32::consts::PI);
        assert!(l.irradiance(Vec3::NEG_X) > 0.99 * left);
        assert!(l.irradiance(Vec3::X) < 0.5 * left);
    }

    #[test]
    fn bad_probes_are_errors() {
        assert!(Environment::from_latlong("x", 4, 2, &[0.0; 8]).is_err());
        assert!(Environment::from_latlong("x", 4, 2, &[f32::NAN; 8]).is_err());
        assert!(Environment::from_latlong("x", 4, 2, &[1.0; 3]).is_err());
        assert!(Lighting::load("/no/such/probe.exr").is_err());
    }
}
