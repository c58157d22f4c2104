//! Albedo textures, reduced to what a grayscale renderer needs: linear luminance, optional
//! alpha (for glTF `alphaMode: MASK`), and a box-filtered mip chain.

use crate::{Error, Result};

/// Rec. 709 luminance weights for linear RGB.
pub const LUMA: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// sRGB transfer function, decoded to linear in [0, 1].
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// One mip level: `width × height` texels, row-major, texel (0,0) at the image's top-left
/// (glTF UV (0,0)). Values are 16-bit fixed point ([`TEXEL_SCALE`] = 1.0): half the memory
/// traffic of f32 in the renderer's texture fetches, and far finer than 8-bit input.
#[derive(Clone, Debug)]
pub struct TextureLevel {
    pub width: u32,
    pub height: u32,
    /// Linear luminance (albedo), [0, 1] × [`TEXEL_SCALE`].
    pub luma: Vec<u16>,
    /// Alpha, [0, 1] × [`TEXEL_SCALE`], present only when the texture has a non-opaque alpha
    /// channel.
    pub alpha: Option<Vec<u16>>,
}

/// The texel value that stands for 1.0.
pub const TEXEL_SCALE: f32 = 65535.0;

/// A level while the mip chain is built, in f32.
struct LevelF32 {
    width: u32,
    height: u32,
    luma: Vec<f32>,
    alpha: Option<Vec<f32>>,
}

impl LevelF32 {
    fn quantise(&self) -> TextureLevel {
        let q = |v: &Vec<f32>| {
            v.iter()
                .map(|&x| (x.clamp(0.0, 1.0) * TEXEL_SCALE + 0.5) as u16)
                .collect()
        };
        TextureLevel {
            width: self.width,
            height: self.height,
            luma: q(&self.luma),
            alpha: self.alpha.as_ref().map(q),
        }
    }
}

impl TextureLevel {
    /// Luminance of texel `i` in [0, 1].
    #[inline]
    pub fn luma_at(&self, i: usize) -> f32 {
        self.luma[i] as f32 / TEXEL_SCALE
    }
}

/// A mip-mapped luminance (+ alpha) texture. Level 0 is full resolution.
#[derive(Clone, Debug)]
pub struct Texture {
    pub name: String,
    pub levels: Vec<TextureLevel>,
}

impl Texture {
    /// Builds a texture from 8-bit RGBA texels. `srgb` says whether the colour channels are
    /// sRGB-encoded (glTF `baseColorTexture` is); alpha is always linear.
    pub fn from_rgba8(
        name: &str,
        width: u32,
        height: u32,
        rgba: &[u8],
        srgb: bool,
    ) -> Result<Self> {
        let n = width as usize * height as usize;
        if width == 0 || height == 0 {
            return Err(Error::image(name, "texture has zero size"));
        }
        if rgba.len() != n * 4 {
            return Err(Error::image(
                name,
                format!(
                    "expected {} bytes of RGBA for {width}×{height}, got {}",
                    n * 4,
                    rgba.len()
                ),
            ));
        }
        let mut lut = [0f32; 256];
        for (i, v) in lut.iter_mut().enumerate() {
            let c = i as f32 / 255.0;
            *v = if srgb { srgb_to_linear(c) } else { c };
        }
        let mut luma = Vec::with_capacity(n);
        let mut alpha = Vec::with_capacity(n);
        let mut translucent = false;
        for px in rgba.chunks_exact(4) {
            luma.push(
                LUMA[0] * lut[px[0] as usize]
                    + LUMA[1] * lut[px[1] as usize]
                    + LUMA[2] * lut[px[2] as usize],
            );
            alpha.push(px[3] as f32 / 255.0);
            translucent |= px[3] != 255;
        }
        let base = LevelF32 {
            width,
            height,
            luma,
            alpha: translucent.then_some(alpha),
        };
        Ok(Self::from_level(name, base))
    }

    /// Builds a texture from linear luminance (and optional alpha) texels.
    pub fn from_luma(
        name: &str,
        width: u32,
        height: u32,
        luma: Vec<f32>,
        alpha: Option<Vec<f32>>,
    ) -> Result<Self> {
        let n = width as usize * height as usize;
        if width == 0
            || height == 0
            || luma.len() != n
            || alpha.as_ref().is_some_and(|a| a.len() != n)
        {
            return Err(Error::image(
                name,
                format!("texel count does not match {width}×{height}"),
            ));
        }
        if luma
            .iter()
            .chain(alpha.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return Err(Error::image(name, "texture has non-finite texels"));
        }
        Ok(Self::from_level(
            name,
            LevelF32 {
                width,
                height,
                luma,
                alpha,
            },
        ))
    }

    fn from_level(name: &str, base: LevelF32) -> Self {
        let mut levels = vec![base.quantise()];
        let mut prev = base;
        while prev.width > 1 || prev.height > 1 {
            prev = downsample(&prev);
            levels.push(prev.quantise());
        }
        Texture {
            name: name.to_string(),
            levels,
        }
    }

    pub fn width(&self) -> u32 {
        self.levels[0].width
    }
    pub fn height(&self) -> u32 {
        self.levels[0].height
    }
    pub fn has_alpha(&self) -> bool {
        self.levels[0].alpha.is_some()
    }
}

/// 2×2 box filter (odd sizes clamp the last row/column).
fn downsample(src: &LevelF32) -> LevelF32 {
    let w = (src.width / 2).max(1);
    let h = (src.height / 2).max(1);
    let sw = src.width as usize;
    let sample = |buf: &[f32], x: usize, y: usize| -> f32 {
        let x0 = (2 * x).min(sw - 1);
        let x1 = (2 * x + 1).min(sw - 1);
        let y0 = (2 * y).min(src.height as usize - 1);
        let y1 = (2 * y + 1).min(src.height as usize - 1);
        0.25 * (buf[y0 * sw + x0] + buf[y0 * sw + x1] + buf[y1 * sw + x0] + buf[y1 * sw + x1])
    };
    let mut luma = Vec::with_capacity(w as usize * h as usize);
    let mut alpha = src
        .alpha
        .as_ref()
        .map(|_| Vec::with_capacity(w as usize * h as usize));
    for y in 0..h as usize {
        for x in 0..w as usize {
            luma.push(sample(&src.luma, x, y));
            if let (Some(a), Some(sa)) = (alpha.as_mut(), src.alpha.as_ref()) {
                a.push(sample(sa, x, y));
            }
        }
    }
    LevelF32 {
        width: w,
        height: h,
        luma,
        alpha,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mip_chain_preserves_mean() {
        let luma: Vec<f32> = (0..64).map(|i| (i % 7) as f32 / 7.0).collect();
        let mean = luma.iter().sum::<f32>() / 64.0;
        let t = Texture::from_luma("t", 8, 8, luma, None).unwrap();
        assert_eq!(t.levels.len(), 4);
        let last = t.levels.last().unwrap();
        assert_eq!((last.width, last.height), (1, 1));
        assert!((last.luma_at(0) - mean).abs() < 1e-4);
    }

    #[test]
    fn rgba_rejects_wrong_length() {
        assert!(Texture::from_rgba8("t", 4, 4, &[0u8; 10], true).is_err());
        let t = Texture::from_rgba8("t", 1, 1, &[255, 255, 255, 255], true).unwrap();
        assert!((t.levels[0].luma_at(0) - 1.0).abs() < 1e-5);
        assert!(!t.has_alpha());
    }
}
