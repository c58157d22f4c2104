//! The renderer's options beyond Lambertian skin and the paper's sensor: what real capture
//! adds (specular skin, subsurface softening, makeup, lens and sensor effects, compression,
//! occluders). Every option is off by default, and a render with all of them off is the
//! render ferncap always made, bit for bit.
//!
//! They are written as `key=value` items separated by commas (the `render-options` of
//! `ferncap render`, `train`, `eval` and `rigrender`); [`RenderSettings`] parses and prints
//! this form. Keys, in the order a frame meets them:
//!
//! | key | unit, range | what |
//! |---|---|---|
//! | `specular` | F0 in (0, 1] | a GGX specular lobe with Schlick Fresnel (F0 = 0.028 is skin): a sharp highlight of the environment's dominant direction and of the key light, and the environment's SH radiance in the mirror direction (blurred by the lobe), per vertex and per view |
//! | `roughness` | (0.02, 1], default 0.35 | the lobe's perceptual roughness (GGX α = roughness²) |
//! | `subsurface` | degrees, [0, 90] | subsurface-like softening: the irradiance convolved with a spherical Gaussian of this width (SH band l damped by exp(−l(l+1)σ²/2)) |
//! | `albedo-gain` | > 0 | albedo × gain (makeup, a tint in grey) |
//! | `albedo-contrast` | ≥ 0 | albedo contrast about the texture's mean: μ + c (a − μ) (foundation < 1 < contouring) |
//! | `occluder` | `hand`, `microphone`, `hair` | an occluder in front of the face ([`super::occluder`]) |
//! | `occluder-scale` | (0, 4], default 1 | its size |
//! | `blur` | px, [0, 8] | the sensor's Gaussian optical blur σ (default 0.6) |
//! | `defocus` | px, [0, 32] | defocus: a uniform disc PSF of this radius |
//! | `motion` | px, [0, 64] | motion blur: a uniform line PSF of this length |
//! | `motion-angle` | degrees | its direction in the image (0: along x, 90: along y, down) |
//! | `vignetting` | [0, 1) | the relative light loss at the image corner farthest from the principal point, with a cos⁴-law profile |
//! | `exposure` | > 0 | linear scale on radiance (default 0.55; ×2 is one stop more) |
//! | `gain` | > 0 | analogue gain: signal and read noise (default 1) |
//! | `noise` | DN, [0, 64] | read-noise standard deviation at unit gain (default 1.5) |
//! | `gamma` | [0.2, 5] | camera response: DN = 255 x^(1/γ) instead of the sRGB curve |
//! | `jpeg` | quality 1–100 | each view JPEG-compressed and decoded (baseline, 4:0:0, libjpeg's quality scaling) |
//! | `background` | linear, ≥ 0 | radiance of empty pixels (default 0.04) |

use std::fmt;
use std::str::FromStr;

use super::RenderSettings;
use super::occluder::OccluderKind;
use crate::{Error, Result};

/// A specular lobe (GGX distribution, Schlick Fresnel, Smith–Schlick shadowing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Specular {
    /// Fresnel reflectance at normal incidence (skin: 0.028).
    pub f0: f32,
    /// Perceptual roughness; GGX α = roughness².
    pub roughness: f32,
}

/// The roughness of `specular=F0` when none is given.
pub const DEFAULT_ROUGHNESS: f32 = 0.35;

/// An albedo change: `a' = gain · (μ + contrast · (a − μ))`, μ the texture's mean.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Albedo {
    pub gain: f32,
    pub contrast: f32,
}

/// A linear motion-blur PSF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionBlur {
    /// Length of the line, pixels.
    pub length_px: f32,
    /// Direction in the image, degrees (0: +x, 90: +y).
    pub angle_deg: f32,
}

/// An occluder in front of the face.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occluder {
    pub kind: OccluderKind,
    /// Size multiplier (1: a typical hand, microphone or lock of hair).
    pub scale: f32,
}

impl RenderSettings {
    /// Whether the radiance goes through the image-space optics (defocus, motion blur,
    /// vignetting) before the sensor.
    pub fn has_optics(&self) -> bool {
        self.defocus_px > 0.0 || self.motion_blur.is_some() || self.vignetting > 0.0
    }

    /// Checks every option's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |k: &str, m: &str| Err(Error::invalid(format!("render option {k}"), m));
        let s = &self.sensor;
        if !(s.exposure > 0.0 && s.exposure.is_finite()) {
            return bad("exposure", "must be > 0");
        }
        if !(s.gain > 0.0 && s.gain.is_finite()) {
            return bad("gain", "must be > 0");
        }
        if !(0.0..=64.0).contains(&s.noise) {
            return bad("noise", "must be in [0, 64] DN");
        }
        if !(0.0..=8.0).contains(&s.blur) {
            return bad("blur", "must be in [0, 8] px");
        }
        if !(self.background >= 0.0 && self.background.is_finite()) {
            return bad("background", "must be ≥ 0");
        }
        if let Some(sp) = self.specular {
            if !(sp.f0 > 0.0 && sp.f0 <= 1.0) {
                return bad("specular", "F0 must be in (0, 1]");
            }
            if !(sp.roughness > 0.02 && sp.roughness <= 1.0) {
                return bad("roughness", "must be in (0.02, 1]");
            }
        }
        if !(0.0..=90.0).contains(&self.subsurface_deg) {
            return bad("subsurface", "must be in [0, 90] degrees");
        }
        if let Some(a) = self.albedo {
            if !(a.gain > 0.0 && a.gain.is_finite()) {
                return bad("albedo-gain", "must be > 0");
            }
            if !(a.contrast >= 0.0 && a.contrast.is_finite()) {
                return bad("albedo-contrast", "must be ≥ 0");
            }
        }
        if let Some(o) = self.occluder
            && !(o.scale > 0.0 && o.scale <= 4.0)
        {
            return bad("occluder-scale", "must be in (0, 4]");
        }
        if !(0.0..=32.0).contains(&self.defocus_px) {
            return bad("defocus", "must be in [0, 32] px");
        }
        if let Some(m) = self.motion_blur {
            if !(0.0..=64.0).contains(&m.length_px) {
                return bad("motion", "must be in [0, 64] px");
            }
            if !m.angle_deg.is_finite() {
                return bad("motion-angle", "must be finite");
            }
        }
        if !(0.0..1.0).contains(&self.vignetting) {
            return bad("vignetting", "must be in [0, 1)");
        }
        if let Some(g) = self.gamma
            && !(0.2..=5.0).contains(&g)
        {
            return bad("gamma", "must be in [0.2, 5]");
        }
        if let Some(q) = self.jpeg_quality
            && !(1..=100).contains(&q)
        {
            return bad("jpeg", "quality must be in 1–100");
        }
        Ok(())
    }
}

/// The keys of the textual form, for messages.
const KEYS: &str = "specular, roughness, subsurface, albedo-gain, albedo-contrast, occluder, \
                    occluder-scale, blur, defocus, motion, motion-angle, vignetting, exposure, \
                    gain, noise, gamma, jpeg, background";

impl FromStr for RenderSettings {
    type Err = Error;

    /// `key=value,…` on top of the defaults (see the module documentation); empty: the
    /// defaults.
    fn from_str(spec: &str) -> Result<Self> {
        let mut s = RenderSettings::default();
        let mut roughness = None;
        let mut albedo_gain = None;
        let mut albedo_contrast = None;
        let mut occ_scale = None;
        let mut motion_angle = None;
        for item in spec.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let (k, v) = item.split_once('=').ok_or_else(|| {
                Error::invalid("render options", format!("{item:?} is not key=value"))
            })?;
            let (k, v) = (k.trim(), v.trim());
            let num = || -> Result<f32> {
                v.parse::<f32>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        Error::invalid(
                            format!("render option {k}"),
                            format!("{v:?} is not a number"),
                        )
                    })
            };
            match k {
                "specular" => {
                    s.specular = Some(Specular {
                        f0: num()?,
                        roughness: DEFAULT_ROUGHNESS,
                    })
                }
                "roughness" => roughness = Some(num()?),
                "subsurface" => s.subsurface_deg = num()?,
                "albedo-gain" => albedo_gain = Some(num()?),
                "albedo-contrast" => albedo_contrast = Some(num()?),
                "occluder" => {
                    s.occluder = Some(Occluder {
                        kind: v.parse()?,
                        scale: 1.0,
                    })
                }
                "occluder-scale" => occ_scale = Some(num()?),
                "blur" => s.sensor.blur = num()?,
                "defocus" => s.defocus_px = num()?,
                "motion" => {
                    s.motion_blur = Some(MotionBlur {
                        length_px: num()?,
                        angle_deg: 0.0,
                    })
                }
                "motion-angle" => motion_angle = Some(num()?),
                "vignetting" => s.vignetting = num()?,
                "exposure" => s.sensor.exposure = num()?,
                "gain" => s.sensor.gain = num()?,
                "noise" => s.sensor.noise = num()?,
                "gamma" => s.gamma = Some(num()?),
                "jpeg" => {
                    s.jpeg_quality = Some(v.parse::<u8>().map_err(|_| {
                        Error::invalid(
                            "render option jpeg",
                            format!("{v:?} is not a quality 1–100"),
                        )
                    })?)
                }
                "background" => s.background = num()?,
                _ => {
                    return Err(Error::invalid(
                        "render options",
                        format!("unknown key {k:?} (keys: {KEYS})"),
                    ));
                }
            }
        }
        let needs = |k: &str, of: &str| {
            Err(Error::invalid(
                format!("render option {k}"),
                format!("needs {of} as well"),
            ))
        };
        match (roughness, &mut s.specular) {
            (Some(r), Some(sp)) => sp.roughness = r,
            (Some(_), None) => return needs("roughness", "specular=F0"),
            _ => {}
        }
        if albedo_gain.is_some() || albedo_contrast.is_some() {
            s.albedo = Some(Albedo {
                gain: albedo_gain.unwrap_or(1.0),
                contrast: albedo_contrast.unwrap_or(1.0),
            });
        }
        match (occ_scale, &mut s.occluder) {
            (Some(x), Some(o)) => o.scale = x,
            (Some(_), None) => return needs("occluder-scale", "occluder=KIND"),
            _ => {}
        }
        match (motion_angle, &mut s.motion_blur) {
            (Some(a), Some(m)) => m.angle_deg = a,
            (Some(_), None) => return needs("motion-angle", "motion=PX"),
            _ => {}
        }
        s.validate()?;
        Ok(s)
    }
}

impl fmt::Display for RenderSettings {
    /// The options that differ from the defaults, in the textual form (empty for the
    /// defaults); parsing it gives these settings back.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = RenderSettings::default();
        let mut items: Vec<String> = Vec::new();
        if let Some(sp) = self.specular {
            items.push(format!("specular={}", sp.f0));
            items.push(format!("roughness={}", sp.roughness));
        }
        if self.subsurface_deg != d.subsurface_deg {
            items.push(format!("subsurface={}", self.subsurface_deg));
        }
        if let Some(a) = self.albedo {
            items.push(format!("albedo-gain={}", a.gain));
            items.push(format!("albedo-contrast={}", a.contrast));
        }
        if let Some(o) = self.occluder {
            items.push(format!("occluder={}", o.kind));
            items.push(format!("occluder-scale={}", o.scale));
        }
        if self.sensor.blur != d.sensor.blur {
            items.push(format!("blur={}", self.sensor.blur));
        }
        if self.defocus_px != d.defocus_px {
            items.push(format!("defocus={}", self.defocus_px));
        }
        if let Some(m) = self.motion_blur {
            items.push(format!("motion={}", m.length_px));
            items.push(format!("motion-angle={}", m.angle_deg));
        }
        if self.vignetting != d.vignetting {
            items.push(format!("vignetting={}", self.vignetting));
        }
        if self.sensor.exposure != d.sensor.exposure {
            items.push(format!("exposure={}", self.sensor.exposure));
        }
        if self.sensor.gain != d.sensor.gain {
            items.push(format!("gain={}", self.sensor.gain));
        }
        if self.sensor.noise != d.sensor.noise {
            items.push(format!("noise={}", self.sensor.noise));
        }
        if let Some(g) = self.gamma {
            items.push(format!("gamma={g}"));
        }
        if let Some(q) = self.jpeg_quality {
            items.push(format!("jpeg={q}"));
        }
        if self.background != d.background {
            items.push(format!("background={}", self.background));
        }
        f.write_str(&items.join(","))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_parse_print_and_round_trip() {
        let d: RenderSettings = "".parse().unwrap();
        assert_eq!(d, RenderSettings::default());
        assert_eq!(d.to_string(), "");
        let spec = "specular=0.03,roughness=0.25,subsurface=20,albedo-gain=0.8,\
                    albedo-contrast=1.5,occluder=hair,occluder-scale=1.5,blur=0.8,defocus=3,\
                    motion=8,motion-angle=90,vignetting=0.3,exposure=1.1,gain=2,noise=4,\
                    gamma=1.8,jpeg=80,background=0.1";
        let s: RenderSettings = spec.parse().unwrap();
        assert_eq!(s.specular.unwrap().roughness, 0.25);
        assert_eq!(s.jpeg_quality, Some(80));
        assert_eq!(s.occluder.unwrap().kind, OccluderKind::Hair);
        assert_eq!(s.to_string().parse::<RenderSettings>().unwrap(), s);
        assert_eq!(s.to_string(), spec.replace(char::is_whitespace, ""));
        let m: RenderSettings = "specular=0.028".parse().unwrap();
        assert_eq!(m.specular.unwrap().roughness, DEFAULT_ROUGHNESS);
        let a: RenderSettings = "albedo-contrast=0.5".parse().unwrap();
        assert_eq!(
            a.albedo,
            Some(Albedo {
                gain: 1.0,
                contrast: 0.5
            })
        );
        for bad in [
            "specular",
            "shiny=1",
            "jpeg=0",
            "jpeg=101",
            "jpeg=high",
            "roughness=0.3",
            "vignetting=1",
            "gamma=nan",
            "occluder=cat",
            "occluder-scale=2",
            "exposure=-1",
            "defocus=40",
        ] {
            let e = bad.parse::<RenderSettings>();
            assert!(e.is_err(), "{bad} parsed");
        }
        let e = "shiny=1".parse::<RenderSettings>().unwrap_err().to_string();
        assert!(e.contains("shiny") && e.contains("specular"), "{e}");
    }
}
