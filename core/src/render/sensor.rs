//! Sensor model: optical blur, exposure and gain, sRGB-like encoding, Gaussian read noise,
//! 8-bit quantisation.
//!
//! Order: the scene radiance (linear) is blurred by a Gaussian of `blur` px (optics), scaled
//! by `exposure × gain`, encoded with the sRGB curve to [0, 255], then noise of standard
//! deviation `noise × gain` DN is added and the result rounded and clamped. Noise is a
//! deterministic function of the seed and the pixel index, so renders are reproducible.

use wide::f32x8;

/// Sensor settings. The defaults are a clean but realistic helmet camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Linear scale on scene radiance (shutter × aperture).
    pub exposure: f32,
    /// Analogue gain: scales the signal and the noise.
    pub gain: f32,
    /// Read-noise standard deviation at unit gain, in 8-bit DN.
    pub noise: f32,
    /// Optical blur, Gaussian standard deviation in pixels (0 = none).
    pub blur: f32,
}

impl Default for Sensor {
    fn default() -> Self {
        Sensor {
            exposure: 0.55,
            gain: 1.0,
            noise: 1.5,
            blur: 0.6,
        }
    }
}

/// Inverse-CDF table of the standard normal, for fast deterministic Gaussian noise.
fn normal_table() -> &'static [f32; 4096] {
    static TABLE: std::sync::OnceLock<[f32; 4096]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [0f32; 4096];
        for (i, v) in t.iter_mut().enumerate() {
            *v = inverse_normal_cdf((i as f64 + 0.5) / 4096.0) as f32;
        }
        t
    })
}

/// Acklam's rational approximation of the inverse normal CDF (relative error < 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -inverse_normal_cdf(1.0 - p)
    }
}

/// sRGB encoding table from linear [0, 1] (4096 steps) to DN [0, 255] as float.
fn encode_table() -> &'static [f32; 4097] {
    static TABLE: std::sync::OnceLock<[f32; 4097]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [0f32; 4097];
        for (i, v) in t.iter_mut().enumerate() {
            let c = i as f32 / 4096.0;
            let s = if c <= 0.003_130_8 {
                12.92 * c
            } else {
                1.055 * c.powf(1.0 / 2.4) - 0.055
            };
            *v = s * 255.0;
        }
        t
    })
}

#[inline]
fn hash(seed: u64, i: u64) -> u64 {
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Normalised 1-D Gaussian taps for `sigma`, dropping taps below 1 % of the centre.
pub(crate) fn gaussian_taps(sigma: f32) -> Vec<f32> {
    if sigma <= 0.05 {
        return vec![1.0];
    }
    let r = (sigma * (2.0f32 * 100f32.ln()).sqrt())
        .floor()
        .clamp(1.0, 8.0) as i32;
    let mut t: Vec<f32> = (-r..=r)
        .map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = t.iter().sum();
    t.iter_mut().for_each(|v| *v /= s);
    t
}

/// Separable blur of `img` (`w × h`) restricted to the rectangle `[x0, x1) × [y0, y1)` (the
/// rest is assumed constant, so it is unchanged by blurring). `tmp` is scratch. The inner
/// loops run over contiguous rows and vectorise.
pub(crate) fn blur_region(
    img: &mut [f32],
    tmp: &mut Vec<f32>,
    w: usize,
    h: usize,
    rect: (usize, usize, usize, usize),
    taps: &[f32],
) {
    let r = taps.len() / 2;
    if r == 0 {
        return;
    }
    // Output rectangle, and the rows the vertical pass reads.
    let (x0, y0, x1, y1) = (
        rect.0.saturating_sub(r),
        rect.1.saturating_sub(r),
        (rect.2 + r).min(w),
        (rect.3 + r).min(h),
    );
    let (ry0, ry1) = (y0.saturating_sub(r), (y1 + r).min(h));
    let rw = x1 - x0;
    tmp.resize(rw * (ry1 - ry0), 0.0);
    // Horizontal pass into tmp. Columns near the image border clamp.
    for y in ry0..ry1 {
        let row = &img[y * w..(y + 1) * w];
        let out = &mut tmp[(y - ry0) * rw..(y - ry0 + 1) * rw];
        let interior = x0 >= r && x1 + r <= w;
        if interior {
            out.fill(0.0);
            for (t, &wt) in taps.iter().enumerate() {
                let src = &row[x0 + t - r..x1 + t - r];
                for (o, &v) in out.iter_mut().zip(src) {
                    *o += wt * v;
                }
            }
        } else {
            for (k, o) in out.iter_mut().enumerate() {
                let x = x0 + k;
                *o = taps
                    .iter()
                    .enumerate()
                    .map(|(t, &wt)| wt * row[(x + t).saturating_sub(r).min(w - 1)])
                    .sum();
            }
        }
    }
    // Vertical pass from tmp into img; rows outside [ry0, ry1) clamp to its edge rows, which
    // is exact at the image border and within the constant background elsewhere.
    for y in y0..y1 {
        let out = &mut img[y * w + x0..y * w + x1];
        out.fill(0.0);
        for (t, &wt) in taps.iter().enumerate() {
            let yy = (y + t).saturating_sub(r).clamp(ry0, ry1 - 1);
            let src = &tmp[(yy - ry0) * rw..(yy - ry0 + 1) * rw];
            for (o, &v) in out.iter_mut().zip(src) {
                *o += wt * v;
            }
        }
    }
}

/// 2²⁰ pre-drawn N(0, 1) samples; a render reads them sequentially from a seed-dependent
/// offset, so noise is fast, reproducible and does not repeat within a 1280×720 view.
fn noise_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let nt = normal_table();
        (0..NOISE_LEN as u64)
            .map(|i| nt[(hash(0x5eed, i) >> 52) as usize])
            .collect()
    })
}

const NOISE_LEN: usize = 1 << 20;

impl Sensor {
    /// Converts linear radiance to GRAY8: encoding, noise, quantisation. Blur must already
    /// have been applied (see [`blur_region`]). Outside `region` (x0, y0, x1, y1 of a `width`-wide image) the
    /// radiance is the constant `background`, which skips the table lookup there.
    pub(crate) fn encode_region(
        &self,
        radiance: &[f32],
        region: Option<(usize, usize, usize, usize, usize, f32)>,
        seed: u64,
        out: &mut [u8],
    ) {
        let enc = encode_table();
        let noise = noise_table();
        let scale = self.exposure * self.gain * 4096.0;
        let sigma = self.noise * self.gain;
        let lookup = |l: f32| enc[((l * scale).clamp(0.0, 4096.0) as usize).min(4096)];
        let mut offset = (hash(seed, 0x0ff5e7) as usize) % NOISE_LEN;
        let mut noise_for = |n: usize| {
            if offset + n > NOISE_LEN {
                offset = 0;
            }
            let z = &noise[offset..offset + n];
            offset += n;
            z
        };
        let flat = |o: &mut [u8], dn: f32, z: &[f32]| {
            for (o, &z) in o.iter_mut().zip(z) {
                *o = (dn + sigma * z + 0.5).clamp(0.0, 255.0) as u8;
            }
        };
        // 8 pixels at a time: table indices in SIMD, the table read per lane.
        let mapped = |o: &mut [u8], r: &[f32], z: &[f32]| {
            let n8 = o.len() / 8 * 8;
            let (sc, hi, half, top) = (
                f32x8::splat(scale),
                f32x8::splat(4096.0),
                f32x8::splat(0.5),
                f32x8::splat(255.0),
            );
            let (zero, sg) = (f32x8::splat(0.0), f32x8::splat(sigma));
            for k in (0..n8).step_by(8) {
                let l = f32x8::new(r[k..k + 8].try_into().unwrap_or([0.0; 8]));
                let idx = (l * sc).max(zero).min(hi).trunc_int().to_array();
                let mut e = [0f32; 8];
                for (ev, &i) in e.iter_mut().zip(&idx) {
                    *ev = enc[(i as usize).min(4096)];
                }
                let zz = f32x8::new(z[k..k + 8].try_into().unwrap_or([0.0; 8]));
                let v = sg.mul_add(zz, f32x8::new(e)) + half;
                let v = v.max(zero).min(top).trunc_int().to_array();
                for (ov, &x) in o[k..k + 8].iter_mut().zip(&v) {
                    *ov = x as u8;
                }
            }
            for ((o, &l), &z) in o[n8..].iter_mut().zip(&r[n8..]).zip(&z[n8..]) {
                *o = (lookup(l) + sigma * z + 0.5).clamp(0.0, 255.0) as u8;
            }
        };
        match region {
            None => {
                for (o, r) in out.chunks_mut(4096).zip(radiance.chunks(4096)) {
                    mapped(o, r, noise_for(o.len()));
                }
            }
            Some((x0, y0, x1, y1, w, background)) => {
                let bg = lookup(background);
                for (y, (o, r)) in out.chunks_mut(w).zip(radiance.chunks(w)).enumerate() {
                    let z = noise_for(o.len());
                    if y < y0 || y >= y1 || x0 >= x1 {
                        flat(o, bg, z);
                    } else {
                        flat(&mut o[..x0], bg, &z[..x0]);
                        mapped(&mut o[x0..x1], &r[x0..x1], &z[x0..x1]);
                        flat(&mut o[x1..], bg, &z[x1..]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_requested_sigma() {
        let s = Sensor {
            exposure: 1.0,
            gain: 2.0,
            noise: 3.0,
            blur: 0.0,
        };
        let rad = vec![0.2f32; 100_000];
        let mut out = vec![0u8; rad.len()];
        s.encode_region(&rad, None, 7, &mut out);
        let mean = out.iter().map(|&v| v as f64).sum::<f64>() / out.len() as f64;
        let var = out.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / out.len() as f64;
        assert!((var.sqrt() - 6.0).abs() < 0.3, "sigma {}", var.sqrt());
        // sRGB: linear 0.4 (0.2 × gain 2) encodes to ~170
        assert!((mean - 170.0).abs() < 2.0, "mean {mean}");
        let mut again = vec![0u8; rad.len()];
        s.encode_region(&rad, None, 7, &mut again);
        assert_eq!(out, again, "deterministic");
    }

    #[test]
    fn blur_preserves_mean_and_spreads_an_impulse() {
        let (w, h) = (16, 16);
        let mut img = vec![0f32; w * h];
        img[8 * w + 8] = 1.0;
        let mut tmp = Vec::new();
        let taps = gaussian_taps(1.0);
        blur_region(&mut img, &mut tmp, w, h, (6, 6, 11, 11), &taps);
        let s: f32 = img.iter().sum();
        assert!((s - 1.0).abs() < 1e-5);
        assert!(img[8 * w + 8] < 0.3 && img[8 * w + 9] > 0.05 && img[9 * w + 9] > 0.02);
    }
}
