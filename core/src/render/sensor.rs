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

/// The encoding table of a camera response `DN = 255 x^(1/γ)` (see [`encode_table`]).
pub(crate) fn gamma_table(gamma: f32) -> Box<[f32; 4097]> {
    let mut t = Box::new([0f32; 4097]);
    for (i, v) in t.iter_mut().enumerate() {
        *v = (i as f32 / 4096.0).powf(1.0 / gamma) * 255.0;
    }
    t
}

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
        self.encode_region_with(encode_table(), radiance, region, seed, out);
    }

    /// [`Self::encode_region`] through the response table `enc` (4097 steps of linear
    /// [0, 1] to DN).
    #[inline(always)]
    pub(crate) fn encode_region_with(
        &self,
        enc: &[f32; 4097],
        radiance: &[f32],
        region: Option<(usize, usize, usize, usize, usize, f32)>,
        seed: u64,
        out: &mut [u8],
    ) {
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

/// Uniform-disc blur (defocus) of radius `radius` px over `rect` (x0, y0, x1, y1, grown by
/// the radius) of `img` (`w × h`): every output pixel is the mean of the input pixels whose
/// centres lie within the radius (image borders clamp). Rows are summed with prefix sums, so
/// a pixel costs 2r + 1 differences, in loops over contiguous rows. `tmp` is scratch.
pub(crate) fn disc_blur(
    img: &mut [f32],
    tmp: &mut Vec<f64>,
    w: usize,
    h: usize,
    rect: (usize, usize, usize, usize),
    radius: f32,
) {
    let r = radius.floor() as usize;
    if r == 0 || w == 0 || h == 0 {
        return;
    }
    let (x0, y0) = (rect.0.saturating_sub(r), rect.1.saturating_sub(r));
    let (x1, y1) = ((rect.2 + r).min(w), (rect.3 + r).min(h));
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    // half-widths of the disc's rows, and its pixel count
    let rr = radius * radius;
    let half: Vec<usize> = (0..=r)
        .map(|dy| ((rr - (dy * dy) as f32).max(0.0)).sqrt().floor() as usize)
        .collect();
    let count: usize = (0..=2 * r).map(|k| 2 * half[k.abs_diff(r)] + 1).sum();
    // prefix sums of the rows read, columns x0 − r .. x1 + r clamped to the image; then one
    // accumulator row
    let (ry0, ry1) = (y0.saturating_sub(r), (y1 + r).min(h));
    let rw = x1 - x0;
    let pw = rw + 2 * r + 1;
    tmp.clear();
    tmp.resize(pw * (ry1 - ry0) + rw, 0.0);
    let (pre, acc) = tmp.split_at_mut(pw * (ry1 - ry0));
    for y in ry0..ry1 {
        let row = &img[y * w..(y + 1) * w];
        let p = &mut pre[(y - ry0) * pw..(y - ry0 + 1) * pw];
        let mut sum = 0.0f64;
        for (k, v) in p.iter_mut().enumerate().skip(1) {
            let x = (x0 + k - 1).saturating_sub(r).min(w - 1);
            sum += row[x] as f64;
            *v = sum;
        }
    }
    let inv = 1.0 / count as f64;
    for y in y0..y1 {
        acc.fill(0.0);
        for k in 0..=2 * r {
            let hw = half[k.abs_diff(r)];
            let yy = (y + k).saturating_sub(r).clamp(ry0, ry1 - 1);
            let p = &pre[(yy - ry0) * pw..(yy - ry0 + 1) * pw];
            // output column i sums prefix entries (i + r − hw, i + r + hw + 1]
            let (lo, hi) = (&p[r - hw..r - hw + rw], &p[r + hw + 1..r + hw + 1 + rw]);
            for ((a, l), h) in acc.iter_mut().zip(lo).zip(hi) {
                *a += h - l;
            }
        }
        for (o, a) in img[y * w + x0..y * w + x1].iter_mut().zip(acc.iter()) {
            *o = (a * inv) as f32;
        }
    }
}

/// Linear motion blur over `rect` (grown by half the length): every output pixel is the
/// mean of `n = ⌈length⌉ + 1` bilinear samples evenly spaced on a segment of `length` px
/// through it, along `angle` (radians; 0 = +x, π/2 = +y). The samples sit at the same
/// sub-pixel offsets for every pixel, so the PSF is a fixed kernel of at most 4n taps,
/// applied row by row to a clamped copy of the region. `tmp` is scratch.
pub(crate) fn motion_blur(
    img: &mut [f32],
    tmp: &mut Vec<f32>,
    w: usize,
    h: usize,
    rect: (usize, usize, usize, usize),
    length: f32,
    angle: f32,
) {
    if length <= 0.0 || w == 0 || h == 0 {
        return;
    }
    let m = (length / 2.0).ceil() as usize + 1;
    let (x0, y0) = (rect.0.saturating_sub(m), rect.1.saturating_sub(m));
    let (x1, y1) = ((rect.2 + m).min(w), (rect.3 + m).min(h));
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    // the kernel: (dx, dy, weight), taps merged
    let n = length.ceil() as usize + 1;
    let (cx, cy) = (angle.cos(), angle.sin());
    let mut taps: Vec<(i32, i32, f32)> = Vec::with_capacity(4 * n);
    for k in 0..n {
        let o = (k as f32 / (n - 1) as f32 - 0.5) * length;
        let (px, py) = (o * cx, o * cy);
        let (ix, iy) = (px.floor(), py.floor());
        let (fx, fy) = (px - ix, py - iy);
        for (dx, dy, wt) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            if wt <= 1e-7 {
                continue;
            }
            let t = (ix as i32 + dx, iy as i32 + dy);
            match taps.iter_mut().find(|(a, b, _)| (*a, *b) == t) {
                Some(e) => e.2 += wt / n as f32,
                None => taps.push((t.0, t.1, wt / n as f32)),
            }
        }
    }
    let reach = taps
        .iter()
        .map(|t| t.0.unsigned_abs().max(t.1.unsigned_abs()) as usize)
        .max()
        .unwrap_or(0);
    // the region grown by the reach, borders clamped
    let pw = x1 - x0 + 2 * reach;
    let ph = y1 - y0 + 2 * reach;
    tmp.clear();
    tmp.resize(pw * ph, 0.0);
    for py in 0..ph {
        let y = (y0 + py).saturating_sub(reach).min(h - 1);
        let row = &img[y * w..(y + 1) * w];
        for (px, v) in tmp[py * pw..(py + 1) * pw].iter_mut().enumerate() {
            *v = row[(x0 + px).saturating_sub(reach).min(w - 1)];
        }
    }
    let rw = x1 - x0;
    for y in y0..y1 {
        let out = &mut img[y * w + x0..y * w + x1];
        out.fill(0.0);
        for &(dx, dy, wt) in &taps {
            let py = (y - y0 + reach) as i32 + dy;
            let px = reach as i32 + dx;
            let src = &tmp[py as usize * pw + px as usize..][..rw];
            for (o, &v) in out.iter_mut().zip(src) {
                *o += wt * v;
            }
        }
    }
}

/// The vignetting gain at squared distance `r2` from the principal point, for a corner at
/// squared distance `rc2` losing `v` of its light: the cos⁴ law `(1 + k r²/rc²)⁻²` with
/// `k = (1 − v)^(−1/2) − 1`, so the gain is 1 at the centre and 1 − v at the corner.
#[inline]
pub fn vignetting_gain(v: f32, r2: f32, rc2: f32) -> f32 {
    let k = 1.0 / (1.0 - v).sqrt() - 1.0;
    let q = 1.0 + k * r2 / rc2;
    1.0 / (q * q)
}

/// Vignetting over the whole of `img` (`w × h`, principal point `(cx, cy)`).
pub(crate) fn vignette(img: &mut [f32], w: usize, h: usize, cx: f32, cy: f32, v: f32) {
    let corners = [(0.0, 0.0), (w as f32 - 1.0, 0.0), (0.0, h as f32 - 1.0)];
    let rc2 = corners
        .iter()
        .chain(&[(w as f32 - 1.0, h as f32 - 1.0)])
        .map(|(x, y)| (x - cx).powi(2) + (y - cy).powi(2))
        .fold(1.0f32, f32::max);
    for (y, row) in img.chunks_mut(w).enumerate().take(h) {
        let dy2 = (y as f32 - cy).powi(2);
        for (x, p) in row.iter_mut().enumerate() {
            *p *= vignetting_gain(v, (x as f32 - cx).powi(2) + dy2, rc2);
        }
    }
}

/// JPEG-compresses one GRAY8 view (`w × h`) at `quality` (1–100, libjpeg's table scaling)
/// into `bytes`.
pub fn jpeg_compress(
    view: &[u8],
    w: usize,
    h: usize,
    quality: u8,
    bytes: &mut Vec<u8>,
) -> crate::Result<()> {
    use image::codecs::jpeg::JpegEncoder;
    bytes.clear();
    JpegEncoder::new_with_quality(&mut *bytes, quality)
        .encode(view, w as u32, h as u32, image::ExtendedColorType::L8)
        .map_err(|e| crate::Error::image("jpeg", e.to_string()))
}

/// Decodes a greyscale JPEG of exactly `view.len()` pixels into `view`.
pub fn jpeg_decompress(bytes: &[u8], view: &mut [u8]) -> crate::Result<()> {
    use image::ImageDecoder;
    use image::codecs::jpeg::JpegDecoder;
    let err = |m: String| crate::Error::image("jpeg", m);
    let d = JpegDecoder::new(std::io::Cursor::new(bytes)).map_err(|e| err(e.to_string()))?;
    if d.color_type() != image::ColorType::L8 || d.total_bytes() != view.len() as u64 {
        return Err(err(format!(
            "decoded {:?} of {} bytes, expected L8 of {}",
            d.color_type(),
            d.total_bytes(),
            view.len()
        )));
    }
    d.read_image(view).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_disc_psf_is_a_uniform_disc_of_the_radius() {
        let (w, h) = (41, 41);
        let mut img = vec![0f32; w * h];
        img[20 * w + 20] = 1.0;
        let mut tmp = Vec::new();
        disc_blur(&mut img, &mut tmp, w, h, (20, 20, 21, 21), 4.0);
        let nz: Vec<(i32, i32, f32)> = (0..w * h)
            .filter(|&i| img[i] > 1e-7)
            .map(|i| ((i % w) as i32 - 20, (i / w) as i32 - 20, img[i]))
            .collect();
        // every pixel centre within the radius, and no other, with equal weights
        let inside = (-4..=4i32)
            .flat_map(|y| (-4..=4i32).map(move |x| (x, y)))
            .filter(|(x, y)| x * x + y * y <= 16)
            .count();
        assert_eq!(nz.len(), inside);
        assert!(nz.iter().all(|(x, y, _)| x * x + y * y <= 16));
        let v0 = nz[0].2;
        assert!(nz.iter().all(|p| (p.2 - v0).abs() < 1e-6));
        let sum: f32 = img.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        // a constant image stays constant (borders clamp)
        let mut flat = vec![0.3f32; w * h];
        disc_blur(&mut flat, &mut tmp, w, h, (0, 0, w, h), 3.0);
        assert!(flat.iter().all(|v| (v - 0.3).abs() < 1e-6));
    }

    #[test]
    fn the_motion_psf_is_a_line_of_the_length() {
        let (w, h) = (41, 41);
        let moments = |angle: f32, len: f32| {
            let mut img = vec![0f32; w * h];
            img[20 * w + 20] = 1.0;
            let mut tmp = Vec::new();
            motion_blur(&mut img, &mut tmp, w, h, (20, 20, 21, 21), len, angle);
            let (mut s, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0);
            for (i, &v) in img.iter().enumerate() {
                let (x, y) = ((i % w) as f32 - 20.0, (i / w) as f32 - 20.0);
                s += v;
                sxx += v * x * x;
                syy += v * y * y;
                sxy += v * x * y;
            }
            (s, sxx / s, syy / s, sxy / s)
        };
        // horizontal, 8 px: 9 samples at integer offsets −4..4, variance L(L+2)/12
        let (s, vx, vy, _) = moments(0.0, 8.0);
        assert!((s - 1.0).abs() < 1e-5);
        assert!(
            (vx - 8.0 * 10.0 / 12.0).abs() < 1e-4 && vy < 1e-6,
            "{vx} {vy}"
        );
        // vertical
        let (_, vx, vy, _) = moments(std::f32::consts::FRAC_PI_2, 8.0);
        assert!(
            (vy - 8.0 * 10.0 / 12.0).abs() < 1e-3 && vx < 1e-3,
            "{vx} {vy}"
        );
        // 45°: spread along the diagonal, equally in x and y, correlated
        let (_, vx, vy, cxy) = moments(std::f32::consts::FRAC_PI_4, 10.0);
        assert!((vx - vy).abs() < 1e-3 && cxy > 0.9 * vx, "{vx} {vy} {cxy}");
    }

    #[test]
    fn vignetting_falls_to_its_corner_value() {
        let (w, h) = (65, 33);
        let mut img = vec![1.0f32; w * h];
        vignette(&mut img, w, h, 32.0, 16.0, 0.4);
        assert!((img[16 * w + 32] - 1.0).abs() < 1e-6);
        for i in [0, w - 1, (h - 1) * w, h * w - 1] {
            assert!((img[i] - 0.6).abs() < 1e-5, "{}", img[i]);
        }
        // the cos⁴ profile in between: at half the corner distance (1 + k/4)⁻²
        let k = 1.0 / 0.6f32.sqrt() - 1.0;
        let half = img[8 * w + 16];
        assert!(
            (half - 1.0 / (1.0 + k / 4.0).powi(2)).abs() < 1e-5,
            "{half}"
        );
        assert!(img[16 * w + 48] > half && img[16 * w + 48] < 1.0);
    }

    #[test]
    fn the_gamma_response_is_a_power_curve() {
        let t = gamma_table(1.8);
        assert_eq!(t[0], 0.0);
        assert!((t[4096] - 255.0).abs() < 1e-3);
        assert!((t[1024] - 255.0 * 0.25f32.powf(1.0 / 1.8)).abs() < 1e-3);
        let s = Sensor {
            exposure: 1.0,
            gain: 1.0,
            noise: 0.0,
            blur: 0.0,
        };
        let mut out = vec![0u8; 4];
        s.encode_region_with(&t, &[0.0, 0.1, 0.5, 1.0], None, 1, &mut out);
        let expect = [0.0f32, 0.1, 0.5, 1.0].map(|x| (255.0 * x.powf(1.0 / 1.8)).round() as u8);
        assert_eq!(out, expect);
    }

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
